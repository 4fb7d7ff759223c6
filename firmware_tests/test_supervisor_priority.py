"""The supervisor's priority when several checks fail in one step (docs/safety.md, "What is
checked, every sample"): actuator by actuator, the first failing check names the fault, a
range check before the plausibility checks of its sample; the step stops at that fault, so the
plausibility checks run only on samples in range. The C (double) and the reference agree on
the fault, the actuator and every counter the step left."""

from __future__ import annotations

import numpy as np
import pytest

from test_equivalence_controller import sine_reference
from test_supervisor import _warm

# The documented codes (docs/safety.md's table), not the symbolic layer's table.
PRESSURE_RANGE, POSITION_RANGE, MOTION_RANGE, REFERENCE_RANGE = 3, 2, 4, 5

COUNTERS = ("frozen_steps", "p_frozen_steps", "p_stale_steps", "sat_steps", "residual", "p_prev", "u_lo_hist",
            "u_hi_hist", "flow_dev", "flow_steps", "vol_dev", "stall_anchor", "stall_steps")


def _jump(meas, a):
    meas[a, 0] += 0.010           # a 10 mm encoder step: in range, beyond what the motion allows


def _pressure_out(meas, a):
    meas[a, 1] = 2.0e6            # 20 bar: beyond P_MAX


def _position_out(meas, a):
    meas[a, 0] = -0.05            # beyond X_MIN


# (what is done to which actuator's sample, the fault and actuator expected)
CASES = {
    "plausibility of 0 before the range of 1": ([(_jump, 0), (_pressure_out, 1)], MOTION_RANGE, 0),
    "range of 0 before the plausibility of 1": ([(_pressure_out, 0), (_jump, 1)], PRESSURE_RANGE, 0),
    "plausibility of 1 before the range of 2": ([(_jump, 1), (_position_out, 2)], MOTION_RANGE, 1),
    "position before pressure in one sample": ([(_pressure_out, 2), (_position_out, 2)], POSITION_RANGE, 2),
    "range of 2 alone": ([(_pressure_out, 2)], PRESSURE_RANGE, 2),
}


def _counters_c(fw_ctrl):
    sup = fw_ctrl.struct.supervisor
    return {name: np.ctypeslib.as_array(getattr(sup, name)).copy() for name in COUNTERS}


def _counters_ref(ref_ctrl):
    sup = ref_ctrl.supervisor
    return {name: np.asarray(getattr(sup, name)).copy() for name in COUNTERS}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_first_failing_check_names_the_fault_and_the_step_stops_there(fw_double, rig, case):
    edits, fault, actuator = CASES[case]
    ref_ctrl, fw_ctrl, plant, q0 = _warm(fw_double, rig)
    before = _counters_c(fw_ctrl)
    assert all(np.array_equal(before[n], v) for n, v in _counters_ref(ref_ctrl).items())
    ref = sine_reference(q0, 30 * rig.control_period_s, amplitude_m=0.01, omega=1.0)
    meas = plant.measure()
    for edit, a in edits:
        edit(meas, a)
    ref_ctrl.step(ref, meas)
    fw_ctrl.step(ref, meas)
    assert (fw_ctrl.fault, fw_ctrl.fault_actuator) == (fault, actuator)
    assert (ref_ctrl.fault, ref_ctrl.fault_actuator, ref_ctrl.fault_step) == \
        (fw_ctrl.fault, fw_ctrl.fault_actuator, fw_ctrl.fault_step)
    after_c, after_ref = _counters_c(fw_ctrl), _counters_ref(ref_ctrl)
    for name in COUNTERS:
        assert np.array_equal(after_c[name], after_ref[name]), name
    # What the C did not reach kept its state: the actuators after the faulting one, the
    # faulting one too when its range check failed, the stall check and the previous pressures.
    untouched = range(actuator + (0 if fault in (PRESSURE_RANGE, POSITION_RANGE, REFERENCE_RANGE) else 1), 3)
    for name in ("frozen_steps", "sat_steps", "residual", "u_lo_hist", "u_hi_hist", "flow_dev", "vol_dev"):
        for a in untouched:
            assert np.array_equal(after_c[name][a], before[name][a]), (name, a)
    for name in ("p_prev", "stall_anchor", "stall_steps"):
        assert np.array_equal(after_c[name], before[name]), name
    # The actuators before the faulting one ran their checks: their command window moved on.
    for a in range(actuator):
        assert np.array_equal(after_c["u_lo_hist"][a][1:], before["u_lo_hist"][a][:-1]), a
