"""The breakaway and force-balance bounds follow the rig's physics (docs/safety.md, "Why
these bounds"): a slider held in stiction by the friction map under a moving reference is not
a frozen encoder, while an encoder that stays still under a force no healthy slider can hold
still latches SENSOR_FROZEN; positions read early by the rig's sample-time jitter are not a
pressure inconsistency, while a pressure reading the motion cannot explain still is one.

Synthetic samples through the reference controller (the twin rig of bench/rigs, the default
rig's values), and the same kind through the C (double, the default rig)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tpmgen import config
from tpmgen.reference.controller import Controller
from tpmgen.reference.supervisor import Supervisor
from tpmgen.symbolic import friction as sfr
from tpmgen.symbolic import supervisor as ss
from tpmgen.symbolic import supervisor_bounds as sb

TWIN = Path(__file__).resolve().parents[1] / "bench" / "rigs" / "twin-every-effect.toml"
X0 = 0.25                 # every slider at mid-stroke
P_REST = 3.5e5            # balanced chambers of the two still axes, Pa


@pytest.fixture(scope="module")
def twin():
    return config.load_rig(TWIN)


@pytest.fixture(scope="module")
def twin_ctrl(twin):
    return Controller(twin, "ait2fc-stfsmc")


def _stuck_samples(rig, force_n, steps=60, axis=1, seed=3):
    """A still encoder on every axis, the reference creeping away at 0.02 m/s, and axis
    ``axis`` under a net pressure force ``force_n`` (noisy readings at the rig's noise)."""
    rng = np.random.default_rng(seed)
    T, A = rig.control_period_s, rig.piston_area_m2
    sigma = rig.sensors.pressure_noise_std_pa
    q = rig.sensors.pressure_resolution_pa
    out = []
    for k in range(steps):
        ref = np.zeros((3, 4))
        ref[:, 0] = X0 + 0.02 * k * T
        ref[:, 1] = 0.02
        meas = np.zeros((3, 3))
        meas[:, 0] = X0
        meas[:, 1:] = P_REST
        meas[axis, 1] = 4.3e5
        meas[axis, 2] = 4.3e5 - force_n / A
        meas[:, 1:] = np.round((meas[:, 1:] + rng.normal(0.0, sigma, (3, 2))) / q) * q
        out.append((ref, meas))
    return out


def _run(ctrl, samples):
    ctrl.reset()
    for ref, meas in samples:
        ctrl.step(ref, meas)
    return ss.FAULT_NAMES[ctrl.fault], ctrl.fault_step


# Constant readings under an open valve are, after the flow check's window, a flow the command
# cannot explain: the stuck samples stop before it judges (FLOW_WINDOW + FLOW_STEPS samples).
STUCK_STEPS = 8


def _twin_breakaway_n(rig, axis, static_scale):
    """The friction map's breakaway force of ``axis`` at the stuck samples' pressures with the
    static friction scaled (the envelope reaches 1.4), plus the weight the link may carry."""
    consts = sfr.axis_constants(rig, axis)
    p_sum = 4.3e5 + P_REST          # the chambers of the stuck axis (P_b from the force, about P_REST)
    return (static_scale * consts["K_s"] + consts["K_seal"] * (p_sum - 2 * rig.pneumatics.exhaust_pressure_pa)
            + sb.gravity_share_n(rig))


def test_a_slider_in_stiction_is_not_a_frozen_encoder(twin, twin_ctrl):
    held = 70.0       # N: above the old fixed bound 1.5 K_s, within the twin's breakaway at the envelope's top
    assert held > 1.5 * twin.pneumatics.static_friction_n
    assert held < _twin_breakaway_n(twin, 1, 1.4)
    assert STUCK_STEPS <= ss.limit_values(twin)["FLOW_WINDOW"] + ss.limit_values(twin)["FLOW_STEPS"]
    ctrl = twin_ctrl
    ctrl.reset()
    for ref, meas in _stuck_samples(twin, held, steps=STUCK_STEPS):
        ctrl.step(ref, meas)
        assert ctrl.supervisor.frozen_steps[1] == 0      # never counted: the force is one stiction holds
    assert ss.FAULT_NAMES[ctrl.fault] == "TPM_FAULT_NONE"
    # A force no healthy slider of this rig holds: the still encoder is a fault, within 3 samples.
    stuck = 1.5 * _twin_breakaway_n(twin, 1, 1.4)
    fault, step = _run(ctrl, _stuck_samples(twin, stuck, steps=STUCK_STEPS))
    assert fault == "TPM_FAULT_SENSOR_FROZEN" and step <= 3


def test_the_c_breakaway_bound_on_the_default_rig(fw_double, rig):
    """The default rig (the twin: friction map, carried mass) in the C: a slider held by
    stiction within the envelope's breakaway passes, a still encoder under 1.5 times that
    force latches within 3 samples (the C and the reference step alike bit for bit in
    firmware_tests/test_supervisor.py)."""
    assert ss.formula_constants(rig)[ss.f_gravity] > 0.0
    held = 70.0
    assert 1.5 * rig.pneumatics.static_friction_n < held < _twin_breakaway_n(rig, 1, 1.4)
    for force, expected in ((held, "TPM_FAULT_NONE"), (1.5 * _twin_breakaway_n(rig, 1, 1.4), "TPM_FAULT_SENSOR_FROZEN")):
        fault, step = _run(fw_double.controller("ait2fc-stfsmc"), _stuck_samples(rig, force, steps=STUCK_STEPS))
        assert fault == expected and (step <= 3 or expected == "TPM_FAULT_NONE")


# Two samples, two apart, read early by 4 sigma_t (what the plant's rule gives at |n| = 4; with
# 0.5 ms at 200 Hz such an instant comes every few seconds): the second difference around the
# sample between them errs by 4 sigma_t |v| / T^2, 80 m/s^2 at 0.5 m/s.
EARLY_PAIR = (60, 62)


def _jittered_samples(rig, jitter_s, speed=0.5, steps=120, seed=11, stuck_high_from=None):
    """Axis A at a constant speed, its position read early by the plant's rule (|n| sigma_t to
    the nearest plant sub-step; |n| = 4 at EARLY_PAIR), its chambers balancing the moving friction; from step
    ``stuck_high_from`` on its P_a reads near the supply and P_b near the exhaust."""
    rng = np.random.default_rng(seed)
    T, A = rig.control_period_s, rig.piston_area_m2
    sigma, q = rig.sensors.pressure_noise_std_pa, rig.sensors.pressure_resolution_pa
    h = T / rig.sampling.plant_substeps
    consts = sfr.axis_constants(rig, 0)
    out = []
    for k in range(steps):
        n = 4.0 if k in EARLY_PAIR else rng.normal()
        lead = h * min(np.floor(abs(n) * jitter_s / h + 0.5), rig.sampling.plant_substeps - 1)
        x = 0.1 + speed * (k * T - lead)
        ref = np.zeros((3, 4))
        ref[:, 0] = X0
        ref[0, 0], ref[0, 1] = 0.1 + speed * k * T, speed
        meas = np.zeros((3, 3))
        meas[:, 0] = X0
        meas[:, 1:] = P_REST
        p_sum = 2 * P_REST
        friction = consts["K_c"] + consts["K_seal"] * (p_sum - 2e5) + consts["K_f"] * speed
        meas[0] = (x, P_REST + 0.5 * friction / A, P_REST - 0.5 * friction / A)
        if stuck_high_from is not None and k >= stuck_high_from:
            meas[0, 1:] = (6.4e5, 1.5e5)
        meas[:, 1:] = np.round((meas[:, 1:] + rng.normal(0.0, sigma, (3, 2))) / q) * q
        out.append((ref, meas))
    return out


def test_sample_jitter_is_not_a_pressure_inconsistency(twin, twin_ctrl):
    jitter = 0.0005           # a software-timed loop's sampling instants
    jittery = replace(twin, sensors=replace(twin.sensors, sample_jitter_s=jitter))
    steady = replace(twin, sensors=replace(twin.sensors, sample_jitter_s=0.0))
    assert ss.formula_constants(jittery)[ss.tau_lead] == pytest.approx(0.0025)   # 4.5 sigma to the sub-step
    assert ss.formula_constants(steady)[ss.tau_lead] == 0.0
    samples = _jittered_samples(twin, jitter)
    ctrl = twin_ctrl
    # The same readings judged as if the sampling had no jitter: the second difference's
    # error reads as a force imbalance.
    ctrl.supervisor = Supervisor(steady)
    assert _run(ctrl, samples)[0] == "TPM_FAULT_PRESSURE_INCONSISTENT"
    ctrl.supervisor = Supervisor(jittery)
    assert _run(ctrl, samples)[0] == "TPM_FAULT_NONE"
    # A pressure reading the motion cannot explain (P_a near the supply, P_b near the exhaust)
    # still latches on the jittery rig within 3 samples, fast or slow: by the flow check
    # where the one-sample balance allows for the jitter's and the sensors' lag.
    for speed in (0.5, 0.02):
        fault, step = _run(ctrl, _jittered_samples(twin, jitter, speed=speed, stuck_high_from=100))
        assert fault in ("TPM_FAULT_PRESSURE_INCONSISTENT", "TPM_FAULT_FLOW_INCONSISTENT") and 100 <= step <= 103
    ctrl.supervisor = Supervisor(twin)
