"""The supervisor's state check at the start of a step (tpmgen.symbolic.state_bounds,
docs/safety.md): a real field of the controller's state beyond its bound (a corrupted or
runaway value) latches TPM_FAULT_STATE and the safe state before any arithmetic of the
step, in the C (double and float) and the reference alike; a nominal run stays far inside
every bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpmgen.reference.controller import Controller
from tpmgen.reference.kinematics import kinematics
from tpmgen.symbolic.state_bounds import state_bounds

from test_equivalence_controller import sine_reference

LAWS = ("ait2fc-stfsmc", "pid", "smc", "ait2fc-stfsmc-smooth")


def _c_field(fw_ctrl, path: str) -> np.ndarray:
    obj = fw_ctrl.struct
    for name in path.split("."):
        obj = getattr(obj, name)
    return np.ctypeslib.as_array(obj).reshape(-1)      # a view: writes reach the struct


def _ref_field(ref_ctrl, path: str):
    """The reference's array of a state field (None: a state its law does not keep)."""
    owner, _, name = path.rpartition(".")
    if path == "last.V":
        return ref_ctrl.supervisor.last_volts
    target = ref_ctrl.supervisor if owner == "supervisor" else ref_ctrl
    value = getattr(target, name, None)
    return None if value is None else np.asarray(value).reshape(-1)


def _run(fw, rig, law, steps, corrupt=None, reference=True):
    """C and reference controllers on the same samples of the C plant (the C's volts drive
    it); ``corrupt(fw_ctrl, ref_ctrl)`` before the last step. Returns the controllers and the
    last step's C status and volts."""
    ref_ctrl = Controller(rig, law) if reference else None
    fw_ctrl = fw.controller(law)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plant = fw.plant(q0, 5)
    status = volts = None
    for k in range(steps):
        ref = sine_reference(q0, k * rig.control_period_s, amplitude_m=0.01, omega=1.0)
        meas = plant.measure()
        if corrupt is not None and k == steps - 1:
            corrupt(fw_ctrl, ref_ctrl)
        if ref_ctrl is not None:
            ref_ctrl.step(ref, meas)
        status, volts = fw_ctrl.step_status(ref, meas)
        plant.step(volts)
    return fw_ctrl, ref_ctrl, status, volts


@pytest.mark.parametrize("law", LAWS)
def test_a_nominal_run_stays_inside_every_bound(fw_double, rig, law):
    """No false trip in a closed loop on the C plant (each law, 60 steps: the filters, the
    adaptation and the flow check's window all running), and every field inside its bound."""
    fw_ctrl, _, status, _ = _run(fw_double, rig, law, 60, reference=False)
    assert status == "TPM_OK" and fw_ctrl.fault == 0, fw_ctrl.fault_name
    for b in state_bounds(rig):
        assert np.max(np.abs(_c_field(fw_ctrl, b.field))) <= b.bound, b.field


@pytest.mark.parametrize("kind", ["beyond", "nan"])
def test_each_corrupted_field_latches_the_state_fault(fw, rig, kind):
    """Each field of the table, one element set to twice its bound (or to NaN) before a step:
    that step returns TPM_E_FAULT with TPM_FAULT_STATE latched and every valve centred, in the
    C; the reference, given the same corruption, latches the same fault (the fields it keeps
    for the law: the smooth law keeps every one but the PID's integral)."""
    bad = math.nan if kind == "nan" else None
    for b in state_bounds(rig):
        def corrupt(fw_ctrl, ref_ctrl, b=b):
            value = bad if bad is not None else 2.0 * b.bound
            view = _c_field(fw_ctrl, b.field)
            view[len(view) // 2] = value
            ref_view = _ref_field(ref_ctrl, b.field)
            if ref_view is not None:
                ref_view[len(ref_view) // 2] = value
            kept.append(ref_view is not None)
        kept = []
        fw_ctrl, ref_ctrl, status, volts = _run(fw, rig, "ait2fc-stfsmc-smooth", 4, corrupt)
        assert status == "TPM_E_FAULT" and fw_ctrl.fault_name == "TPM_FAULT_STATE", b.field
        assert fw_ctrl.fault_step == 3 and np.all(volts == rig.valve.voltage_centre_v), b.field
        if kept[0]:       # a state the reference keeps for this law
            assert ref_ctrl.fault_name == "TPM_FAULT_STATE", b.field
