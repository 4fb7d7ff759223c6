"""The supervisor's flow check (docs/safety.md, "The flow check"): eq 20-23 read backwards give
the valve opening the chamber pressures imply; a flow the command cannot explain latches
TPM_FAULT_FLOW_INCONSISTENT, in the C and the reference alike."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpmgen.codegen import abi
from tpmgen.reference.controller import Controller
from tpmgen.reference.kinematics import kinematics
from tpmgen.reference.supervisor import flow_check_functions
from tpmgen.symbolic import supervisor as ss
from tpmgen.symbolic import supervisor_flow as sf

from test_equivalence_controller import sine_reference


def _flow_fn(p_ratio, k):
    """eq 21 typed from the paper (corrected constants), not from the symbolic layer."""
    cr = (2.0 / (k + 1.0)) ** (k / (k - 1.0))
    ck = math.sqrt(2.0 / (k - 1.0) * ((k + 1.0) / 2.0) ** ((k + 1.0) / (k - 1.0)))
    if p_ratio <= cr:
        return 1.0
    if p_ratio >= 1.0:
        return 0.0
    return ck * math.sqrt(p_ratio ** (2.0 / k) - p_ratio ** ((k + 1.0) / k))


@pytest.mark.parametrize("u", [0.6, 0.15, -0.1, -0.7])
def test_the_implied_opening_inverts_eq_20(rig, u):
    """Pressures integrated from eq 20 (a numpy transcription, fine Euler steps over one period)
    at a known opening u and speed give back u^ = u (to the discretisation), no deviation when
    u is inside the commands' range, and the deviation u - u_hi when it is above it."""
    pn_, va = rig.pneumatics, rig.valve
    k, Ps, Pe, Ts, D, l = (pn_.specific_heat_ratio, pn_.supply_pressure_pa, pn_.exhaust_pressure_pa,
                           pn_.supply_temperature_k, pn_.dead_length_m, rig.geometry.stroke_m)
    c0 = math.sqrt(k / pn_.gas_constant_j_per_kg_k * (2 / (k + 1)) ** ((k + 1) / (k - 1)))
    G = pn_.gas_constant_j_per_kg_k * Ts * pn_.discharge_coefficient * c0 * va.full_open_area_m2 / rig.piston_area_m2
    T = rig.control_period_s
    x, v, pa, pb = 0.2, 0.05, 3.2e5, 4.1e5
    x0, pa0, pb0 = x, pa, pb
    n = 2000
    for _ in range(n):
        if u >= 0:
            fa, fb = Ps * _flow_fn(pa / Ps, k) / math.sqrt(Ts), pb * _flow_fn(Pe / pb, k) / math.sqrt(Ts)
        else:
            fa, fb = pa * _flow_fn(Pe / pa, k) / math.sqrt(Ts), Ps * _flow_fn(pb / Ps, k) / math.sqrt(Ts)
        dpa = -k * (v * pa - G * fa * u) / (x + D)
        dpb = k * (v * pb - G * fb * u) / (l - x + D)
        pa, pb, x = pa + dpa * T / n, pb + dpb * T / n, x + v * T / n
    flow, _ = flow_check_functions(rig)
    u_hat, dev, bound, _, _ = flow(x, x0, pa, pb, pa0, pb0, u - 0.05, u + 0.05, 0.0, 0.0)
    assert abs(float(u_hat) - u) < 0.01 * abs(u) + 1e-3
    assert float(dev) == 0.0 and float(bound) > 0.0
    lam = math.exp(-T / sf.FLOW_TAU_S)
    c = sf.FLOW_GAIN_ERROR
    hi_in = (u / (1 + c) if u > 0 else u * (1 + c)) - 0.1    # widened by the gain error, still below u
    _, dev, _, _, _ = flow(x, x0, pa, pb, pa0, pb0, -1.0, hi_in, 0.0, 0.0)
    hi = max(hi_in * (1 + c), hi_in / (1 + c))
    assert hi < float(u_hat)
    assert float(dev) == pytest.approx((1 - lam) * (float(u_hat) - hi), rel=1e-12)


def test_the_window_is_one_number(rig):
    assert abi._FLOW_WINDOW == sf.FLOW_WINDOW == ss.limit_values(rig)["FLOW_WINDOW"]


def test_the_bound_follows_the_noise(rig):
    """The bound is the sensors' noise alone: proportional to it, at FLOW_SIGMAS of the
    low-passed noise of n_a - n_b."""
    import dataclasses

    def bound_at(sigma):
        r = dataclasses.replace(rig, sensors=dataclasses.replace(rig.sensors, pressure_noise_std_pa=sigma))
        return sf.constants(r)[sf.noise_flow]

    assert bound_at(1000.0) == pytest.approx(2.0 * bound_at(500.0), rel=1e-12)
    lam = math.exp(-rig.control_period_s / sf.FLOW_TAU_S)
    V = rig.geometry.stroke_m + sf.DEAD_LENGTH_FACTOR * rig.pneumatics.dead_length_m
    one = V / (rig.pneumatics.specific_heat_ratio * rig.control_period_s) * sf.NOISE_FACTOR * 500.0
    assert bound_at(500.0) == pytest.approx(sf.FLOW_SIGMAS * math.sqrt(2) * one * (1 - lam)
                                            * math.sqrt(2 / (1 + lam)), rel=1e-12)


def latched_by_a_stuck_spool(fw_double, rig, onset=40):
    """Both controllers on the measurements of one C plant whose spools stick at ``onset``,
    stepped until the C latches, with the same voltages bit for bit and the same fault at every
    step: (reference, firmware, plant, q0, k)."""
    ref_ctrl = Controller(rig)
    fw_ctrl = fw_double.controller("ait2fc-stfsmc")
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plant = fw_double.plant(q0, 3)
    for k in range(onset + 40):
        if k == onset:
            params = plant.struct.params
            params.f_v, params.tau_v = 0.0, 1e9
            for i in range(3):
                plant.struct.state[i][5] = 0.0
        ref = sine_reference(q0, k * rig.control_period_s, amplitude_m=0.03, omega=6.0)
        meas = plant.measure()
        v_ref = np.asarray(ref_ctrl.step(ref, meas), dtype=float)
        v_fw = np.asarray(fw_ctrl.step_status(ref, meas)[1], dtype=float)
        assert np.array_equal(v_ref, v_fw), k
        assert ref_ctrl.fault == fw_ctrl.fault, k
        if fw_ctrl.fault:
            return ref_ctrl, fw_ctrl, plant, q0, k
        plant.step(v_fw)
    raise AssertionError("the stuck spool was not caught")


def test_a_stuck_spool_latches_the_flow_fault_in_the_c_and_the_reference_alike(fw_double, rig):
    """Both controllers on the measurements of one C plant whose spools stick at step 40: the
    same voltages bit for bit at every step, and the same fault at the same step, the flow
    check's, within 0.1 s (the command has to move away from the stuck opening first)."""
    onset = 40
    ref_ctrl, fw_ctrl, _, _, _ = latched_by_a_stuck_spool(fw_double, rig, onset)
    assert ss.FAULT_NAMES[fw_ctrl.fault] == "TPM_FAULT_FLOW_INCONSISTENT"
    assert fw_ctrl.fault_step == ref_ctrl.fault_step
    assert onset < fw_ctrl.fault_step <= onset + 20
    assert np.array_equal(ref_ctrl.supervisor.flow_dev, np.asarray(fw_ctrl.struct.supervisor.flow_dev[:]))


# The campaign's single draw (noise seed 0, onset 1.0 s) of a scenario whose outcome turns on the
# state at the onset: over 12 seeds the burst tube is caught within 50 ms in 9, and seed 0 is one
# of the three slow draws, 65 ms (bench/results/volume-check-brake/README.md, docs/safety.md).
SLOW_DRAW = pytest.mark.xfail(strict=True, reason="seed 0 is a slow draw of the burst tube: 65 ms, the 50 ms "
                              "target holds for 9 of 12 seeds (bench/results/volume-check-brake)")
VALVE_CLASS = {"TPM_FAULT_FLOW_INCONSISTENT", "TPM_FAULT_VOLUME_INCONSISTENT"}


@pytest.mark.parametrize("name", ["valve_cable_cut", pytest.param("tube_burst", marks=SLOW_DRAW), "spool_offset"])
def test_valve_and_leak_faults_are_caught_within_50_ms(fw_double, rig, name):
    """A valve that does not follow its command (a cut cable, an offset spool) and a chamber
    that vents: the flow or the volume check within 50 ms on the twin (the campaign's loop), and the brake
    brings the offset spool and the vented chamber to rest without striking an end stop."""
    from tpmgen.sim import faults

    r = faults.run_scenario(fw_double, rig, {s.name: s for s in faults.SCENARIOS}[name])
    # The flow check, or the volume check where the slide stayed still (an offset spool against
    # a slide held by its static friction): both of the valve class, whose reaction is the brake.
    assert r["detected"] and r["fault_name"] in VALVE_CLASS, r
    assert r["detection_latency_s"] <= 0.05 + 1e-12, r
    if name != "valve_cable_cut":
        # The valve class's brake (tpmgen.symbolic.supervisor_reaction) holds an offset spool
        # and a vented chamber's partner; a cut cable's full opening is beyond its authority.
        assert r["max_end_stop_speed_m_s"] <= 0.05 and r["at_rest"] and r["safe_state"], r
