"""Gaussian antecedents (``[controller.ait2fc] membership = "gaussian"``) with the model
feed-forward on: the generated C against the reference, bit for bit in double, within the
float tolerances of firmware_tests/test_equivalence_controller.py in float.

The reference evaluates the C's operations (tpmgen.model.numeric): libm's exp, not
numpy's SIMD exp (1 ulp away on a few percent of inputs); w^2 as w*w, not libm's pow (not
correctly rounded: the widths here are ones where pow(w, 2) != w*w); the feed-forward's model
F, G from the firmware's block with libm's expm1 and log1p and the same common
subexpressions."""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from tpmgen import config
from tpmgen.reference import fuzzy as rf
from tpmgen.reference.controller import Controller
from tpmgen.reference.kinematics import kinematics
from tpmgen.symbolic import controller as sc
from tpmgen.symbolic.supervisor import limits as supervisor_limits
from tpmgen.model import numeric
from tpmgen.model.numeric import formula_function

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from rigtext import edit_rig  # noqa: E402

# A sibling module of firmware_tests/ (on sys.path through its conftest): the shared
# closed-loop comparison.
from test_equivalence_controller import compare_steps, record_worst

# Sigmas in scaled-input units (centres 1/3 apart): a rule's upper grade is about 0.7 half a
# spacing away, 0.25 one spacing away, so 3-4 rules carry weight at every input. libm's
# pow(w, 2) of each is 1 ulp away from w*w (test_widths_do_not_square_exactly_with_pow).
SIGMA_UPPER, SIGMA_LOWER = 0.20156533436117424, 0.1176
RUNTIME_SIGMAS = (0.3176, 0.1588)          # wider, set on the running controllers
BOUNDARY_LAYER = 5.0                       # m/s^2

GAUSSIAN_KEYS = {
    "membership": '"gaussian"',
    "upper_width": repr(SIGMA_UPPER),
    "lower_width": repr(SIGMA_LOWER),
    # The model feed-forward on (test_equivalence_controller's "all" weights): F and G of
    # the nominal model (expm1, log1p, sqrt of eq 21) at the reference.
    "model_weight": "0.4",
    "friction_weight": "0.6",
}


@pytest.fixture(scope="module")
def gaussian_rig():
    text = config.default_rig_text()
    for key, value in GAUSSIAN_KEYS.items():
        text, n = re.subn(rf"^{key} = \S+", f"{key} = {value}", text, flags=re.M)
        assert n == 1, key
    # A boundary layer that the sine reference's sliding surface leaves (|S| peaks near
    # 19 m/s^2 there), so that the consequents adapt: inside the tuned 24.9 m/s^2, S_delta
    # stays 0 and eq 41 changes nothing.
    text = edit_rig(text, "controller.sliding", "boundary_layer_m_per_s2", repr(BOUNDARY_LAYER))
    rig = config.parse_rig(text, "<gaussian memberships>")
    assert rig.controller.sliding.boundary_layer_m_per_s2 == BOUNDARY_LAYER
    a, ff = rig.controller.ait2fc, rig.controller.feedforward
    assert a.membership == "gaussian" and (a.upper_width, a.lower_width) == (SIGMA_UPPER, SIGMA_LOWER)
    assert ff.model_weight > 0.0 and ff.friction_weight > 0.0
    return rig


@pytest.fixture(scope="module")
def gaussian_c(gaussian_rig, tmp_path_factory):
    from tpmgen.codegen.render import generate

    out = tmp_path_factory.mktemp("gaussian") / "c"
    generate(gaussian_rig, out, "both")
    return out


@pytest.fixture(scope="module", params=["double", "float"])
def fw(request, gaussian_c):
    from tpmgen.firmware import Firmware

    return Firmware.load(request.param, source_dir=gaussian_c / request.param)


def _symbols(rig):
    return {str(k): k for k in sc.gain_values(rig)}


def test_widths_do_not_square_exactly_with_pow():
    """libm's pow (Python's **) is not correctly rounded: pow(w, 2) is 1 ulp off w*w for
    about 1 width in 1200, and for each width here. The C squares with w*w; so does the
    reference (its formulas print w^2 as (w*w)), so the comparisons below are exact anyway."""
    source = _source(sc.memberships("gaussian"))
    assert "(w_u*w_u)" in source and "(w_l*w_l)" in source and "**" not in source
    exact = [w for w in (SIGMA_UPPER, SIGMA_LOWER, *RUNTIME_SIGMAS) if math.pow(w, 2) == w * w or w**2 == w * w]
    if exact:      # glibc's pow is 1 ulp off for each of them; another libm may not be
        pytest.skip(f"this platform's pow(w, 2) is w*w for {exact}")


def test_the_generated_c_evaluates_gaussian_memberships(gaussian_c):
    """Every rule's gaussian pair through libm's exp (expf in float), no window."""
    for precision, exp in (("double", "exp("), ("float", "expf(")):
        controller = (gaussian_c / precision / "tpm_controller.c").read_text()
        assert "tpm__f_memberships_gaussian(" in controller
        assert "membership_window_triangular" not in controller
        assert exp in (gaussian_c / precision / "tpm_formulas.h").read_text()


def _source(formula) -> str:
    import inspect

    formula_function(formula)
    return "\n".join(inspect.getsource(fn) for _, _, fn in formula._fns)


def test_reference_grades_use_libm_exp():
    """The reference's gaussian grades (Antecedents, the controller's formula) are libm's exp
    of the C's argument (w*w, as printed), for an array of centres; libm_exp keeps shapes and
    overflows to inf."""
    hl = 0.8
    ant = rf.Antecedents(7, "gaussian", SIGMA_UPPER, SIGMA_LOWER, hl)
    formula = formula_function(sc.memberships("gaussian"))
    for x in np.linspace(-1.0, 1.0, 301):
        lower, upper = ant.grades(x)
        want_u = [math.exp(-0.5 * ((x - c) * (x - c)) / (SIGMA_UPPER * SIGMA_UPPER)) for c in ant.centres]
        want_l = [hl * math.exp(-0.5 * ((x - c) * (x - c)) / (SIGMA_LOWER * SIGMA_LOWER)) for c in ant.centres]
        assert upper.tolist() == want_u and lower.tolist() == want_l
        mu_u, mu_l = formula(x, ant.centres, SIGMA_UPPER, SIGMA_LOWER, hl)
        assert mu_u.tolist() == want_u and mu_l.tolist() == want_l
    exp = numeric.libm_exp
    assert exp(0.5) == math.exp(0.5) and np.ndim(exp(0.5)) == 0
    assert exp(np.zeros((2, 3))).shape == (2, 3) and np.ndim(exp(np.array(0.5))) == 0
    with np.errstate(over="ignore"):        # numpy's value where math raises, with its warning
        assert exp(1000.0) == math.inf and exp(-math.inf) == 0.0
        assert exp(np.array([1000.0, 0.0])).tolist() == [math.inf, 1.0]


@pytest.mark.parametrize("sigmas", [None, RUNTIME_SIGMAS], ids=["compiled", "runtime"])
def test_every_signal_matches_across_the_input_range(fw, gaussian_rig, sigmas):
    """Open loop (as test_every_membership_window_matches_the_reference): tracking errors
    within +-4.9 mm with a moving reference take the fuzzy input across [-1, 1],
    saturation included; the memberships enter through the type-reduction weights xi_l,
    xi_r and y_l, y_r, u_fz. Several rules carry weight at every input; the model
    feed-forward acts."""
    rig = gaussian_rig
    ref_ctrl = Controller(rig, "ait2fc-stfsmc")
    fw_ctrl = fw.controller("ait2fc-stfsmc")
    if sigmas is not None:
        sym = _symbols(rig)
        g = fw.default_gains()
        g.w_u, g.w_l = sigmas
        fw_ctrl.set_gains(g)
        ref_ctrl.set_gains({sym["w_u"]: sigmas[0], sym["w_l"]: sigmas[1]})
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    meas = np.zeros((3, 3))
    ref = np.zeros((3, 4))
    ref[:, 0] = q0
    worst: dict[str, float] = {}
    x_seen, weighted, u_ff = [], [], []
    # Inside the supervisor's envelope, as test_every_membership_window_matches_the_reference:
    # errors within +-4.9 mm with a reference velocity 20 e and acceleration 1000 e, pressures
    # that change, sweeps each from a reset and shorter than the flow check's first judgement
    # that can latch (the synthetic measurements do not follow the chamber model).
    lim = {m.name: m.value for m in supervisor_limits(rig)}
    sweep = int(lim["FLOW_WINDOW"] + lim["FLOW_STEPS"] - 1)
    for k, e in enumerate(np.linspace(-0.0049, 0.0049, 241)):
        if k % sweep == 0:
            ref_ctrl.reset()
            fw_ctrl.reset()
        meas[:, 0] = q0 - e * np.array([1.0, 0.5, -0.25])
        meas[:, 1], meas[:, 2] = 2.75e5 + 40.0 * (k % 5), 2.75e5 - 40.0 * (k % 3)
        ref[:, 1] = 20.0 * e * np.array([1.0, 0.5, -0.25])
        ref[:, 2] = 1000.0 * e * np.array([1.0, 0.5, -0.25])
        v_ref = ref_ctrl.step(ref, meas)
        v_fw = fw_ctrl.step(ref, meas)
        assert ref_ctrl.fault == 0 and fw_ctrl.fault == 0, (ref_ctrl.fault_name, fw_ctrl.fault_name)
        record_worst(ref_ctrl, fw_ctrl, v_ref, v_fw, worst)
        x_seen.extend(ref_ctrl.last["x_fz"])
        weighted.extend(np.sum(ref_ctrl.last["xi_l"] > 1e-3, axis=1))
        u_ff.extend(ref_ctrl.last["u_ff"])
    assert min(x_seen) == -1.0 and max(x_seen) == 1.0        # saturated at both ends
    assert min(weighted) >= 2 and max(weighted) >= 3
    assert np.max(np.abs(u_ff)) > 1e-3                       # the model feed-forward acts
    if fw.precision == "double":
        assert not {k: v for k, v in worst.items() if v != 0.0}, "same formulas, same order: bit-identical"
    else:
        bad = {k: v for k, v in worst.items() if v > 1e-3}
        assert not bad, bad


def test_controller_step_signals_match(fw, gaussian_rig):
    """Closed on the reference plant (test_equivalence_controller's compare_steps): both
    controllers see the same measurements, adapt their consequents, and agree on every
    signal, the model feed-forward's and the consequents included, bit for bit in double."""
    u_ff, _, fw_ctrl = compare_steps(fw, gaussian_rig, "ait2fc-stfsmc")
    assert not np.array_equal(fw_ctrl.alpha_l, fw.controller("ait2fc-stfsmc").alpha_l)   # adapted
    assert np.max(np.abs(u_ff)) > 1e-3                       # the model feed-forward acts
