"""The generated C of u_fs for compensator layouts other than the paper's: bit-identical to
the reference in double, within the float bound, and (Gaussian min/max) within the proven
bound of eq 44's exact centroid; a closed-loop step sequence of the controller matches too."""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen import config
from tpmgen.firmware import Firmware
from tpmgen.reference import Reference
from tpmgen.symbolic import compensator as cm

GAUSS5 = """
[controller.stfsmc.compensator]
sets = 5
output_sets = 5
shape = "gaussian"
input_centres = [-1.0, -0.5, 0.0, 0.5, 1.0]
input_widths = [0.22, 0.22, 0.22, 0.22, 0.22]
output_centres = [-1.0, -0.5, 0.0, 0.5, 1.0]
output_widths = [0.22, 0.22, 0.22, 0.22, 0.22]
rule_map = [4, 3, 2, 1, 0]
output_support = [-1.5, 1.5]
"""

TRI5 = """
[controller.stfsmc.compensator]
sets = 5
output_sets = 5
input_centres = [-1.0, -0.4, 0.0, 0.3, 1.0]
input_widths = [0.7, 0.5, 0.45, 0.8, 0.75]
output_centres = [-1.0, -0.45, 0.0, 0.5, 1.0]
output_widths = [0.5, 0.5, 0.3, 0.6, 0.5]
rule_map = [4, 3, 2, 1, 0]
output_support = [-1.5, 1.5]
"""

# u_fs is O(1) with bounded slope; float evaluation of a degree <= 6 rational function or a
# linear piece with constants rounded to float stays within a few hundred float ulps of 1.
FLOAT_TOL = 2e-5


# Each rig also has an AIT2FC rule base of its own (docs/controller.md, "The AIT2FC rule
# base"), so the controller sequence below checks its generated memberships too: 5 Gaussian
# rules with their own centres, widths and footprint, and 6 trapezoidal ones.
AIT2FC_OWN = {
    "gauss5": {"rules": "5", "membership": '"gaussian"', "upper_width": "0.3", "lower_width": "0.2",
               "centres": "[-1.0, -0.45, 0.0, 0.5, 1.0]", "upper_width_factors": "[1.2, 0.9, 0.8, 1.0, 1.1]",
               "lower_width_factors": "[1.0, 0.8, 0.7, 0.9, 1.0]",
               "lower_height_factors": "[1.0, 0.9, 0.7, 0.9, 1.0]"},
    "tri5": {"rules": "6", "membership": '"trapezoidal"', "upper_width": "0.3", "lower_width": "0.2",
             "top_fraction": "0.4", "centres": "[-1.0, -0.6, -0.25, 0.15, 0.55, 1.0]",
             "upper_width_factors": "[1.1, 1.0, 1.3, 1.2, 1.0, 1.4]",
             "lower_width_factors": "[0.9, 1.0, 1.0, 0.8, 1.0, 1.2]",
             "lower_height_factors": "[1.0, 0.8, 0.9, 0.6, 0.8, 1.0]"},
}


def _with_ait2fc(text: str, edits: dict[str, str]) -> str:
    """The rig text with these keys of [controller.ait2fc] set (replaced, or added after the
    table's header)."""
    lines, out, in_table = text.splitlines(), [], False
    todo = dict(edits)
    for line in lines:
        stripped = line.strip()
        if stripped.startswith("["):
            in_table = stripped.split("#")[0].strip() == "[controller.ait2fc]"
            out.append(line)
            if in_table:
                out += [f"{k} = {v}" for k, v in edits.items()]
            continue
        if in_table and "=" in stripped and stripped.split("=")[0].strip() in todo:
            continue
        out.append(line)
    return "\n".join(out) + "\n"


@pytest.fixture(scope="module", params=["gauss5", "tri5"])
def layout_rig(request, tmp_path_factory):
    text = _with_ait2fc(config.default_rig_text(), AIT2FC_OWN[request.param]) + {"gauss5": GAUSS5, "tri5": TRI5}[request.param]
    path = tmp_path_factory.mktemp(request.param) / "rig.toml"
    path.write_text(text)
    return config.load_rig(path)


def _ks():
    return np.unique(np.concatenate([np.linspace(-1.3, 1.3, 4001), [-1.0, 1.0, 0.0, -0.4, 0.3]]))


def test_ufs_double_bit_identical_and_float_bounded(layout_rig):
    ref = Reference(layout_rig)
    fw = Firmware.load("double", rig=layout_rig)
    fw32 = Firmware.load("float", rig=layout_rig)
    ks = _ks()
    r = np.array([ref.stfsmc_ufs(k) for k in ks])
    d = np.array([fw.stfsmc_ufs(k) for k in ks])
    f = np.array([fw32.stfsmc_ufs(k) for k in ks])
    assert np.array_equal(r, d)
    assert np.max(np.abs(f - r)) <= FLOAT_TOL
    paper = Reference()
    assert max(abs(paper.stfsmc_ufs(k) - v) for k, v in zip(ks, r)) > 0.05


def test_gaussian_firmware_within_the_proven_bound(layout_rig):
    layout = cm.layout_from_config(layout_rig.controller.stfsmc.compensator)
    if cm.kind(layout) != "approximation":
        assert cm.kind(layout) in ("exact-piecewise", "exact-sum")   # a closed form: no bound to prove
        return
    bound = cm.approximate(layout).bound
    fw = Firmware.load("double", rig=layout_rig)
    err = max(abs(fw.stfsmc_ufs(k) - cm.gaussian_centroid(layout, k)[0]) for k in np.linspace(-1, 1, 2001))
    assert err <= bound


def test_controller_sequence_matches(layout_rig):
    """400 steps of AIT2FC-STFSMC with S sweeping through the boundary layer: the firmware's
    voltages, and its fuzzy signals (the type-reduced ends of the rig's own AIT2FC rule
    base), equal the reference's bit for bit."""
    from tpmgen.controller_config import rule_base

    assert rule_base(layout_rig.controller.ait2fc).own
    ref = Reference(layout_rig).controller()
    fw = Firmware.load("double", rig=layout_rig).controller()
    rng = np.random.default_rng(3)
    home, w = 0.1449, 2 * np.pi * 0.5
    seen_x = []
    for i in range(400):
        t = i * layout_rig.control_period_s
        a = 0.01 * np.array([1.0, 0.7, -0.5])
        target = np.stack([home + a * np.sin(w * t), a * w * np.cos(w * t), -a * w**2 * np.sin(w * t),
                           -a * w**3 * np.cos(w * t)], axis=1)
        x = home + 0.9 * a * np.sin(w * (t - 0.03)) + rng.normal(0, 2e-5, 3)
        meas = np.stack([x, np.full(3, 3.6e5) + rng.normal(0, 1e3, 3), np.full(3, 3.2e5)], axis=1)
        vr = np.asarray(ref.step(target, meas))
        vf = np.asarray(fw.step(target, meas))
        assert np.array_equal(vr, vf), i
        for name in ("x_fz", "y_l", "y_r", "xi_l", "xi_r"):
            assert np.array_equal(np.asarray(ref.last[name], dtype=float), fw.last[name]), (i, name)
        seen_x.append(fw.last["x_fz"])
    seen_x = np.concatenate(seen_x)
    assert np.ptp(seen_x) > 1.0     # the sequence crosses several rules
