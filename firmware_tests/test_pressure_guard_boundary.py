"""The chamber-pressure guard of tpm_controller_step at its boundary (docs/safety.md: a
pressure <= 0 is refused with TPM_E_RANGE and PRESSURE_RANGE latched, before the
supervisor; eq 20 divides by the pressure). Zero and minus zero are refused by the guard
itself; the smallest positive normal pressure of the precision passes it and is the supervisor's (below P_MIN:
TPM_E_FAULT, the same fault, latched for its actuator)."""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen.reference.kinematics import kinematics


@pytest.fixture(scope="module")
def home(rig):
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    ref = np.zeros((3, 4))
    ref[:, 0] = q0
    meas = np.column_stack([q0, np.full(3, 3.0e5), np.full(3, 3.0e5)])
    return ref, meas


@pytest.mark.parametrize("chamber", (1, 2))
@pytest.mark.parametrize("actuator", (0, 1, 2))
def test_a_pressure_of_zero_is_refused_by_the_guard(fw, rig, home, actuator, chamber):
    ref, meas = home
    centre = rig.valve.voltage_centre_v
    for value, expected in ((0.0, "TPM_E_RANGE"), (-0.0, "TPM_E_RANGE"), (-1.0, "TPM_E_RANGE"),
                            (float(np.finfo(fw.np_real).tiny), "TPM_E_FAULT"), (1.0, "TPM_E_FAULT")):
        ctrl = fw.controller("ait2fc-stfsmc")
        bad = meas.copy()
        bad[actuator, chamber] = value
        status, volts = ctrl.step_status(ref, bad)
        assert status == expected, (value, status)
        assert ctrl.fault_name == "TPM_FAULT_PRESSURE_RANGE", (value, ctrl.fault_name)
        # the guard latches no actuator; the supervisor's range check names it
        assert ctrl.fault_actuator == (-1 if expected == "TPM_E_RANGE" else actuator), value
        assert np.all(np.asarray(volts) == centre)
