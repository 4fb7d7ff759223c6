"""The latched fault's reaction per fault class (docs/safety.md, "The safe state and why"): the
centre voltage, or for the valve class (a flow the command cannot explain, a lost supply) the
brake of tpmgen.symbolic.supervisor_reaction, in the C and the reference alike."""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen.reference.controller import Controller
from tpmgen.reference.kinematics import kinematics
from tpmgen.symbolic import supervisor as ss
from tpmgen.symbolic import supervisor_reaction as sr

from test_equivalence_controller import sine_reference
from test_supervisor_flow import latched_by_a_stuck_spool


def test_the_brake_is_the_hold_and_damping_law(rig):
    """The printed formula against the law typed from its docstring."""
    from tpmgen.model.numeric import formula_function

    brake = formula_function(ss.supervisor_formulas(rig)["supervisor_brake"])
    T, vc = rig.control_period_s, rig.valve.voltage_centre_v
    x, prev, hold = np.array([0.10, 0.2, 0.31]), np.array([0.1005, 0.2, 0.30]), np.array([0.12, 0.2, 0.3])
    volts, v = (np.asarray(o, dtype=float) for o in brake(x, prev, hold))
    typed = vc + sr.HOLD_GAIN_V_PER_M * (hold - x) - sr.DAMPING_V_S_PER_M * (x - prev) / T
    assert np.allclose(volts, typed, rtol=0, atol=1e-12)
    assert np.allclose(v, (x - prev) / T, rtol=0, atol=1e-12)
    lo, hi = sr.brake_band(rig)
    assert lo < vc < hi and hi - vc == pytest.approx(sr.BRAKE_AUTHORITY * (rig.valve.voltage_max_v - vc))


def test_the_valve_class_brakes_bit_for_bit_in_the_c_and_the_reference(fw_double, rig):
    """After the flow fault the step puts out the brake: the same volts in the C and the
    reference at every step, inside the brake band, not the centre while the slide moves."""
    ref_ctrl, fw_ctrl, plant, q0, k = latched_by_a_stuck_spool(fw_double, rig)
    assert ss.FAULT_NAMES[fw_ctrl.fault] == "TPM_FAULT_FLOW_INCONSISTENT"
    lo, hi = sr.brake_band(rig)
    rng = np.random.default_rng(5)
    off_centre = 0
    for j in range(40):
        ref = sine_reference(q0, (k + j) * rig.control_period_s, amplitude_m=0.03, omega=6.0)
        meas = plant.measure()
        meas[:, 0] += rng.normal(0.0, 2e-4, 3)      # a slide moving under the stuck spools
        v_ref = np.asarray(ref_ctrl.step(ref, meas), dtype=float)
        status, v_fw = fw_ctrl.step_status(ref, meas)
        assert status == "TPM_E_FAULT"
        assert np.array_equal(v_ref, np.asarray(v_fw, dtype=float)), j
        assert np.all((v_ref >= lo) & (v_ref <= hi)), v_ref
        off_centre += int(np.any(v_ref != rig.valve.voltage_centre_v))
        plant.step(v_fw)
    assert off_centre >= 30
    assert fw_ctrl.struct.supervisor.brake_state == ref_ctrl.supervisor.brake_state == 1


def test_a_refused_encoder_sample_ends_the_brake_for_good(fw_double, rig):
    """An encoder reading the range checks refuse (outside the stroke) puts the centre out
    from then on, also when the readings come back."""
    ref_ctrl, fw_ctrl, plant, q0, k = latched_by_a_stuck_spool(fw_double, rig)
    ref = sine_reference(q0, k * rig.control_period_s, amplitude_m=0.03, omega=6.0)
    meas = plant.measure()
    for x_first in (1.0, None, None):
        m = meas.copy()
        m[:, 0] += 0.01
        if x_first is not None:
            m[0, 0] = x_first
        v_ref = np.asarray(ref_ctrl.step(ref, m), dtype=float)
        v_fw = np.asarray(fw_ctrl.step_status(ref, m)[1], dtype=float)
        assert np.array_equal(v_ref, v_fw)
        assert np.all(v_fw == rig.valve.voltage_centre_v)
    assert fw_ctrl.struct.supervisor.brake_state == ref_ctrl.supervisor.brake_state == 2


def test_a_sensor_fault_keeps_the_centre(fw_double, rig):
    """A fault outside the valve class (here the encoder's range) holds the centre voltage
    whatever the later samples say."""
    ref_ctrl = Controller(rig)
    fw_ctrl = fw_double.controller("ait2fc-stfsmc")
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    ref = sine_reference(q0, 0.0, amplitude_m=0.0, omega=1.0)
    meas = np.column_stack([q0, np.full(3, 3.0e5), np.full(3, 3.0e5)])
    for j, dx in enumerate((0.0, 0.0, 1.0, 0.01, -0.01, 0.02)):
        m = meas.copy()
        m[0, 0] += dx
        v_ref = np.asarray(ref_ctrl.step(ref, m), dtype=float)
        v_fw = np.asarray(fw_ctrl.step_status(ref, m)[1], dtype=float)
        assert np.array_equal(v_ref, v_fw), j
        if j >= 2:
            assert ss.FAULT_NAMES[fw_ctrl.fault] == "TPM_FAULT_POSITION_RANGE"
            assert np.all(v_fw == rig.valve.voltage_centre_v)


@pytest.mark.parametrize("name", ["encoder_frozen", "spool_offset"])
def test_the_volume_check_brakes_and_a_frozen_encoder_gets_the_centre(fw_double, rig, name):
    """The volume check (pressures that imply a volume change the still encoder does not show)
    cannot tell a frozen encoder from a valve passing air the command does not ask for; its
    fault is of the valve class. The brake reads the encoder alone, so on the frozen actuator
    it puts out exactly the centre voltage (x = x_hold, x' = 0): the sensor fault's reaction;
    on the offset spool it holds the slide away from the end stop, where the centre would
    leave the spool open by its offset (the campaign's loop, noise seed 0)."""
    from tpmgen.sim import faults

    scenario = {s.name: s for s in faults.SCENARIOS}[name]
    k0, refs, logs = faults.scenario_logs(fw_double, rig, scenario)
    assert logs["fault_name"] == "TPM_FAULT_VOLUME_INCONSISTENT", logs["fault_name"]
    assert "TPM_FAULT_VOLUME_INCONSISTENT" in sr.BRAKE_FAULTS
    k = logs["first_fault_k"]
    assert k0 <= k <= k0 + 70
    after = logs["volts"][k + 1:]
    lo, hi = sr.brake_band(rig)
    assert np.all((after >= lo) & (after <= hi))
    if name == "encoder_frozen":
        # actuator 1's encoder is the frozen one (the scenario's _on_axis default)
        assert np.all(after[:, 0] == rig.valve.voltage_centre_v)
    else:
        assert np.any(after[:, 0] != rig.valve.voltage_centre_v)
    r = faults.summarise_scenario(rig, scenario, k0, refs, logs)
    assert r["safe_state"] and r["max_end_stop_speed_m_s"] <= 0.05, r
