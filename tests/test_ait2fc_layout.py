"""The AIT2FC's rule base as rig data (docs/controller.md, "The AIT2FC rule base"): rule
bases of their own (centres, shape, widths, footprint of uncertainty) against an independent
numpy transcription of the memberships and of Karnik-Mendel typed from that page (type
reduction by enumerating every switch point); bad rule bases refused by `rig check` in one
line naming file and key; the default rig keeps the evenly spaced base."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rigtext import edit_rig
from tpmgen import config, rigreport
from tpmgen.controller_config import evenly_spaced_centres, rule_base
from tpmgen.reference import Reference
from tpmgen.symbolic import controller as sc
from tpmgen.symbolic import fuzzy as sf

TABLE = "controller.ait2fc"
GAUSS5 = {"rules": "5", "membership": '"gaussian"', "upper_width": "0.3", "lower_width": "0.2",
          "centres": "[-1.0, -0.45, 0.0, 0.5, 1.0]", "upper_width_factors": "[1.2, 0.9, 0.8, 1.0, 1.1]",
          "lower_width_factors": "[1.0, 0.8, 0.7, 0.9, 1.0]", "lower_height_factors": "[1.0, 0.9, 0.7, 0.9, 1.0]"}
TRAP6 = {"rules": "6", "membership": '"trapezoidal"', "upper_width": "0.3", "lower_width": "0.2",
         "top_fraction": "0.4", "centres": "[-1.0, -0.6, -0.25, 0.15, 0.55, 1.0]",
         "upper_width_factors": "[1.1, 1.0, 1.3, 1.2, 1.0, 1.4]",
         "lower_width_factors": "[0.9, 1.0, 1.0, 0.8, 1.0, 1.2]", "lower_height_factors": "[1.0, 0.8, 0.9, 0.6, 0.8, 1.0]"}
LAYOUTS = {"gauss5": GAUSS5, "trap6": TRAP6}


def rig_text(edits: dict[str, str]) -> str:
    text = config.default_rig_text()
    for key, value in edits.items():
        text = edit_rig(text, TABLE, key, value)
    return text


@pytest.fixture(scope="module", params=sorted(LAYOUTS))
def own_rig(request):
    return config.parse_rig(rig_text(LAYOUTS[request.param]), f"{request.param}.toml"), LAYOUTS[request.param]


# ------------------------------------------------------------------ the oracle (typed from the docs)


def oracle_grades(shape: str, x: float, c, wu, wl, hl, tau: float):
    """(lower, upper) of every rule: triangle h max(0, 1 - d/w); trapezoid h on d <= tau w,
    h (w - d) / (w (1 - tau)) up to w; Gaussian h exp(-d^2 / (2 w^2)); d = |x - c|."""
    d = np.abs(x - np.asarray(c))

    def one(w, h):
        w = np.asarray(w)
        if shape == "triangular":
            return h * np.where(d < w, 1.0 - d / w, 0.0)
        if shape == "trapezoidal":
            return h * np.where(d <= tau * w, 1.0, np.where(d < w, (w - d) / (w * (1.0 - tau)), 0.0))
        return h * np.exp(-d * d / (2.0 * w * w))

    return one(wl, np.asarray(hl)), one(wu, 1.0)


def oracle_km(lower, upper, a_left, a_right) -> tuple[float, float]:
    """y_l = min and y_r = max of the centroid over every switch point: rules sorted by their
    consequent, y_l weights those below the switch with the upper grade and the rest with the
    lower one, y_r the reverse; (0, 0) when no upper grade is > 0."""
    if not np.any(upper > 0):
        return 0.0, 0.0
    ends = []
    for values, left in ((np.asarray(a_left), True), (np.asarray(a_right), False)):
        order = np.argsort(values, kind="stable")
        v, lo, up = values[order], lower[order], upper[order]
        cands = []
        for s in range(len(v) + 1):
            w = np.concatenate([up[:s], lo[s:]]) if left else np.concatenate([lo[:s], up[s:]])
            if w.sum() > 0:
                cands.append(float(np.dot(w, v) / w.sum()))
        ends.append(min(cands) if left else max(cands))
    return ends[0], ends[1]


def _sequence(rig, steps: int):
    """Reference trajectories with a lagging, noisy measurement: S sweeps through the fuzzy
    input's range and the boundary layer."""
    rng = np.random.default_rng(7)
    home, w = 0.1449, 2 * np.pi * 0.5
    for i in range(steps):
        t = i * rig.control_period_s
        a = 0.02 * np.array([1.0, 0.7, -0.5])
        ref = np.stack([home + a * np.sin(w * t), a * w * np.cos(w * t), -a * w**2 * np.sin(w * t),
                        -a * w**3 * np.cos(w * t)], axis=1)
        x = home + 0.8 * a * np.sin(w * (t - 0.05)) + rng.normal(0, 2e-5, 3)
        meas = np.stack([x, np.full(3, 3.6e5) + rng.normal(0, 1e3, 3), np.full(3, 3.2e5)], axis=1)
        yield ref, meas


@pytest.mark.oracle("eq 37", "eq 38", "eq 39", "eq 40", by="numpy transcription of the IT2 memberships and an "
                    "enumerating Karnik-Mendel (rule bases of their own)")
def test_reference_rule_base_equals_the_oracle(own_rig):
    rig, edits = own_rig
    a = rig.controller.ait2fc
    rb = rule_base(a)
    assert rb.own and len(rb.centres) == a.rules
    ctrl = Reference(rig).controller()
    wu = a.upper_width * np.array(rb.upper_factors)
    wl = a.lower_width * np.array(rb.lower_factors)
    hl = a.lower_height * np.array(rb.height_factors)
    xs, fired_counts, misses = [], [], []
    for ref, meas in _sequence(rig, 300):
        al, ar = ctrl.alpha_l.copy(), ctrl.alpha_r.copy()
        ctrl.step(ref, meas)
        last = ctrl.last
        for i in range(3):
            x = float(last["x_fz"][i])
            lower, upper = oracle_grades(a.membership, x, rb.centres, wu, wl, hl, a.top_fraction)
            assert np.all(lower <= upper)
            y_l, y_r = oracle_km(lower, upper, al[i], ar[i])
            assert abs(float(last["y_l"][i]) - y_l) <= 1e-12 and abs(float(last["y_r"][i]) - y_r) <= 1e-12, (i, x)
            xs.append(x)
            fired_counts.append(int(np.sum(upper > 1e-12)))
            plain = oracle_grades(a.membership, x, evenly_spaced_centres(a.rules), [a.upper_width] * a.rules,
                                  [a.lower_width] * a.rules, [a.lower_height] * a.rules, a.top_fraction)
            misses.append(abs(oracle_km(*plain, al[i], ar[i])[0] - y_l))
    # The sequence exercises the rule base: x crosses most of [-1, 1] and several rules fire.
    assert min(xs) < -0.5 and max(xs) > 0.5
    assert max(fired_counts) >= 2
    # A rule base of its own is another function than the evenly spaced one of the same widths:
    # the oracle on evenly spaced centres and unit factors misses the recorded ends.
    assert max(misses) > 1e-3


def test_default_rig_keeps_the_evenly_spaced_base():
    rig = config.load_rig()
    rb = rule_base(rig.controller.ait2fc)
    assert not rb.own
    assert "memberships_layout" not in sc.controller_formulas(rig)
    m = rig.controller.ait2fc.rules
    assert rb.centres == tuple(float(c) for c in sf.rule_centres(m))
    assert rb.centres[0] == -1.0 and rb.centres[-1] == 1.0 and rb.centres[m // 2] == 0.0


def test_rig_show_lists_the_rule_base(own_rig):
    """rig show --json: the keys among the rig's values, the evaluated rule base among the
    derived quantities (rigreport.derived adds _rule_base; its units are in the text table)."""
    rig, _ = own_rig
    a = rig.controller.ait2fc
    values = rig.to_dict()["controller"]["ait2fc"]
    assert values["centres"] == list(a.centres) and values["upper_width_factors"] == list(a.upper_width_factors)
    assert values["lower_height_factors"] == list(a.lower_height_factors) and values["top_fraction"] == a.top_fraction
    d = rigreport._rule_base(rig)
    assert set(d) <= set(rigreport.DERIVED_UNITS)
    assert d["ait2fc_rule_centres"] == list(a.centres)
    assert d["ait2fc_upper_widths"] == [a.upper_width * f for f in a.upper_width_factors]
    assert d["ait2fc_lower_heights"] == [a.lower_height * f for f in a.lower_height_factors]
    assert all(lo <= up for lo, up in zip(d["ait2fc_lower_widths"], d["ait2fc_upper_widths"]))


BAD = [
    ({"centres": "[-1.0, 0.0, 1.0]"}, "centres", "expected 5"),
    ({"centres": "[-1.0, 0.2, 0.0, 0.5, 1.0]"}, "centres", "strictly increasing"),
    ({"lower_width_factors": "[1.0, 1.0, 1.2, 1.0, 1.0]"}, "lower_width_factors", "<= its rule's"),
    ({"lower_height_factors": "[1.0, 1.0, 1.2, 1.0, 1.0]"}, "lower_height_factors", "(0.0, 1.0]"),
    ({"membership": '"triangular"', "centres": "[-1.0, -0.9, 0.0, 0.9, 1.0]"}, "upper_width_factors",
     "cover x in [-1, 1]"),
    ({"membership": '"gaussian"', "upper_width": "0.05", "lower_width": "0.05"}, "upper_width_factors",
     "at least 0.01"),
    ({"membership": '"trapezoidal"', "top_fraction": "1.0"}, "top_fraction", "[0.0, 1.0)"),
]


@pytest.mark.parametrize("edits,key,expect", BAD)
def test_rig_check_refuses_bad_rule_bases(edits, key, expect):
    base = {"rules": "5", "membership": '"gaussian"', "upper_width": "0.3", "lower_width": "0.2",
            "centres": "[-1.0, -0.5, 0.0, 0.5, 1.0]"}
    problems = config.rig_problems(rig_text({**base, **edits}), "own.toml")
    assert problems, edits
    first = problems[0]
    assert first.key == f"{TABLE}.{key}", [str(p) for p in problems]
    text = str(first)
    assert "own.toml" in text and key in text and expect in text and "\n" not in text


def test_rig_check_command_names_the_key(tmp_path):
    path = tmp_path / "own.toml"
    path.write_text(rig_text({**GAUSS5, "lower_width_factors": "[1.0, 1.0, 1.0, 1.5, 1.0]"}))
    run = subprocess.run([str(Path(sys.executable).with_name("tpmgen")), "rig", "check", str(path)],
                         capture_output=True, text=True)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller.ait2fc.lower_width_factors" in lines[0] and str(path) in lines[0]
    assert config.rig_problems(rig_text(TRAP6), "good.toml") == []
