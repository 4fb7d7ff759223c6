"""Gaussian antecedents (``[controller.ait2fc] membership = "gaussian"``): the generated C
against the reference, bit for bit in double, within the float tolerances of
firmware_tests/test_equivalence_controller.py in float.

The C calls libm's exp; so does the reference (tpmgen.symbolic.controller.LAMBDIFY_MODULES),
not numpy's SIMD exp, which is 1 ulp away on a few percent of inputs."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from tpmgen import config
from tpmgen.reference import fuzzy as rf
from tpmgen.reference.controller import Controller
from tpmgen.reference.kinematics import kinematics
from tpmgen.reference.plant import Plant
from tpmgen.symbolic import controller as sc

# Sigmas in scaled-input units (centres 1/3 apart): a rule's upper grade is 0.71 half a
# spacing away, 0.25 one spacing away, so 3-4 rules carry weight at every input. Python's
# w**2 of these is w*w (libm pow is not always: see test_widths_square_exactly).
SIGMA_UPPER, SIGMA_LOWER = 0.2, 0.1
RUNTIME_SIGMAS = (0.3, 0.15)          # wider, set on the running controllers

GAUSSIAN_KEYS = {
    "membership": '"gaussian"',
    "upper_width": repr(SIGMA_UPPER),
    "lower_width": repr(SIGMA_LOWER),
    # The model feed-forward (numpy pow/log against libm's) is not bit-identical: off, as in
    # the rig's defaults, so that the double comparison below is exact.
    "model_weight": "0.0",
    "friction_weight": "0.0",
}


@pytest.fixture(scope="module")
def gaussian_rig():
    text = config.default_rig_text()
    for key, value in GAUSSIAN_KEYS.items():
        text, n = re.subn(rf"^{key} = \S+", f"{key} = {value}", text, flags=re.M)
        assert n == 1, key
    rig = config.parse_rig(text, "<gaussian memberships>")
    assert rig.controller.ait2fc.membership == "gaussian"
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


def _worst(ref_ctrl, fw_ctrl, v_ref, v_fw, worst):
    """Largest difference of every signal both record (relative above 1, as in
    test_equivalence_controller), and of the volts."""
    for name, value in ref_ctrl.last.items():
        if name in fw_ctrl.last:
            scale = max(1.0, float(np.max(np.abs(value))))
            worst[name] = max(worst.get(name, 0.0), float(np.max(np.abs(fw_ctrl.last[name] - value))) / scale)
    worst["volts"] = max(worst.get("volts", 0.0), float(np.max(np.abs(v_fw - v_ref))))


def test_widths_square_exactly():
    """The reference squares a width with Python's ** (libm pow, not correctly rounded:
    1 ulp off w*w for about 1 width in 1200), the C with w*w; the widths here are ones
    where the two agree."""
    for w in (SIGMA_UPPER, SIGMA_LOWER, *RUNTIME_SIGMAS):
        assert w**2 == w * w, w


def test_the_generated_c_evaluates_gaussian_memberships(gaussian_c):
    """Every rule's gaussian pair through libm's exp (expf in float), no window."""
    for precision, exp in (("double", "exp("), ("float", "expf(")):
        controller = (gaussian_c / precision / "tpm_controller.c").read_text()
        assert "tpm__f_memberships_gaussian(" in controller
        assert "membership_window_triangular" not in controller
        assert exp in (gaussian_c / precision / "tpm_formulas.h").read_text()


def test_reference_grades_use_libm_exp():
    """The reference's gaussian grades (Antecedents, the controller's formula) are libm's exp
    of the C's argument, for an array of centres; libm_exp keeps shapes and overflows to inf."""
    hl = 0.8
    ant = rf.Antecedents(7, "gaussian", SIGMA_UPPER, SIGMA_LOWER, hl)
    formula = sc.memberships("gaussian").function()
    for x in np.linspace(-1.0, 1.0, 301):
        lower, upper = ant.grades(x)
        want_u = [math.exp(-0.5 * ((x - c) * (x - c)) / (SIGMA_UPPER * SIGMA_UPPER)) for c in ant.centres]
        want_l = [hl * math.exp(-0.5 * ((x - c) * (x - c)) / (SIGMA_LOWER * SIGMA_LOWER)) for c in ant.centres]
        assert upper.tolist() == want_u and lower.tolist() == want_l
        mu_u, mu_l = formula(x, ant.centres, SIGMA_UPPER, SIGMA_LOWER, hl)
        assert mu_u.tolist() == want_u and mu_l.tolist() == want_l
    assert sc.libm_exp(0.5) == math.exp(0.5) and np.ndim(sc.libm_exp(0.5)) == 0
    assert sc.libm_exp(np.zeros((2, 3))).shape == (2, 3)
    with np.errstate(over="ignore"):        # math.exp sets the overflow flag, as numpy's exp
        assert sc.libm_exp(1000.0) == math.inf and sc.libm_exp(-math.inf) == 0.0


@pytest.mark.parametrize("sigmas", [None, RUNTIME_SIGMAS], ids=["compiled", "runtime"])
def test_every_signal_matches_across_the_input_range(fw, gaussian_rig, sigmas):
    """Open loop (as test_every_membership_window_matches_the_reference): tracking errors
    from -60 to +60 mm take the fuzzy input across [-1, 1], saturation included; the
    memberships enter through the type-reduction weights xi_l, xi_r and y_l, y_r, u_fz.
    Several rules carry weight at every input."""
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
    meas[:, 1], meas[:, 2] = 3.0e5, 2.5e5
    ref = np.zeros((3, 4))
    ref[:, 0] = q0
    worst: dict[str, float] = {}
    x_seen, weighted = [], []
    for e in np.linspace(-0.06, 0.06, 121):
        meas[:, 0] = q0 - e * np.array([1.0, 0.5, -0.25])
        v_ref = ref_ctrl.step(ref, meas)
        v_fw = fw_ctrl.step(ref, meas)
        _worst(ref_ctrl, fw_ctrl, v_ref, v_fw, worst)
        x_seen.extend(ref_ctrl.last["x_fz"])
        weighted.extend(np.sum(ref_ctrl.last["xi_l"] > 1e-3, axis=1))
    assert min(x_seen) == -1.0 and max(x_seen) == 1.0        # saturated at both ends
    assert min(weighted) >= 2 and max(weighted) >= 3
    if fw.precision == "double":
        assert not {k: v for k, v in worst.items() if v != 0.0}, "same formulas, same order: bit-identical"
    else:
        bad = {k: v for k, v in worst.items() if v > 1e-3}
        assert not bad, bad


def test_controller_step_signals_match(fw, gaussian_rig):
    """Closed on the reference plant (as test_controller_step_signals_match): both
    controllers see the same measurements, adapt their consequents, and agree on every
    signal, bit for bit in double."""
    rig = gaussian_rig
    ref_ctrl = Controller(rig, "ait2fc-stfsmc")
    fw_ctrl = fw.controller("ait2fc-stfsmc")
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plant = Plant(rig, seed=5)
    tols = {}
    if fw.precision == "float":
        # As in test_equivalence_controller: float positions differenced twice give S to
        # ~1e-3 m/s^2, and u_fs(S / Phi) has a slope below 2.
        tols["u_fs"] = 2 * 1e-3 / rig.controller.sliding.boundary_layer_m_per_s2
    worst: dict[str, float] = {}
    for k in range(120):
        t = k * rig.control_period_s
        ref = np.zeros((3, 4))
        ref[:, 0] = q0 + 0.03 * np.sin(2 * t) * np.array([1.0, -1.0, 0.5])
        ref[:, 1] = 0.06 * np.cos(2 * t) * np.array([1.0, -1.0, 0.5])
        ref[:, 2] = -0.12 * np.sin(2 * t) * np.array([1.0, -1.0, 0.5])
        meas = plant.measure()
        v_ref = ref_ctrl.step(ref, meas)
        v_fw = fw_ctrl.step(ref, meas)
        _worst(ref_ctrl, fw_ctrl, v_ref, v_fw, worst)
        plant.step(v_ref)
    assert not np.array_equal(ref_ctrl.alpha_l, Controller(rig, "ait2fc-stfsmc").alpha_l)   # adapted
    if fw.precision == "double":
        assert not {k: v for k, v in worst.items() if v != 0.0}, "same formulas, same order: bit-identical"
        assert np.array_equal(fw_ctrl.alpha_l, ref_ctrl.alpha_l) and np.array_equal(fw_ctrl.alpha_r, ref_ctrl.alpha_r)
    else:
        bad = {k: v for k, v in worst.items() if v > tols.get(k, 1e-3)}
        assert not bad, bad
