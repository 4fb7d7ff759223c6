"""The supervisor's reaction to a latched fault, per fault class (docs/safety.md, "The safe
state and why").

Most faults say that a sensor, the host or the law cannot be trusted: the reaction is the
centre voltage (spool centred, chambers closed), which needs no measurement. A fault of the
valve class (BRAKE_FAULTS: the chambers' flow contradicts the command, or the supply is gone)
says the opposite: the encoder is plausible, the valve or the chambers are not. There the
centre voltage is not a closed valve (an offset spool stays open by its offset) or closing
does not hold (a vented chamber leaves the other chamber's trapped pressure pushing the slide
into its end). The reaction then holds the slide where the fault found it, from the encoder
alone:

    V = V_c + k_hold (x_hold - x) - k_damp (x - x_prev) / T,

limited to V_c +- BRAKE_AUTHORITY of the valve's half-span by comparisons (the template and
the reference), with x_hold the first reaction sample's position. At rest it puts out V_c
plus whatever opening holds the slide: an offset spool's offset is cancelled to within
k_hold times the position change, a vented chamber's partner is exhausted until the forces
balance. An encoder sample the supervisor's range checks would refuse (outside the stroke,
a step faster than TPM_SUP_V_MAX) ends the reaction for good: the centre voltage from then on.
"""

from __future__ import annotations

import sympy as sp

from tpmgen.symbolic import controller as sc

# The fault codes whose reaction is the brake (the valve class); every other fault: the centre.
BRAKE_FAULTS = ("TPM_FAULT_FLOW_INCONSISTENT", "TPM_FAULT_SUPPLY_LOW", "TPM_FAULT_VOLUME_INCONSISTENT")
HOLD_GAIN_V_PER_M = 20.0      # the hold's stiffness: a 1.5 V offset settles 75 mm away (the campaign's spool)
DAMPING_V_S_PER_M = 5.0       # 0.1 m/s gives 0.5 V against the motion
BRAKE_AUTHORITY = 0.5         # of the valve's half-span (2.5 V on the MPYE): offsets up to ~2.5 V are held


def _sym(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


x_hold = _sym("x_hold")
x_brake_prev = _sym("x_brake_prev")
v_brake = _sym("v_brake")
volts_brake = _sym("V_brake")
k_hold = sp.Symbol("k_hold", positive=True)
k_damp = sp.Symbol("k_damp", positive=True)


def supervisor_brake() -> sc.Formula:
    """The valve class's reaction before its limits: the hold and damping voltage."""
    steps = (
        (v_brake, (sc.x_meas - x_brake_prev) / sc.T),
        (volts_brake, sc.V_c + k_hold * (x_hold - sc.x_meas) - k_damp * v_brake),
    )
    return sc.Formula("supervisor_brake", (sc.x_meas, x_brake_prev, x_hold), (), steps, (volts_brake, v_brake),
                      "docs/safety.md", "the valve class's reaction to a latched fault: hold the slide where the "
                      "fault found it, damped (before its limits), and the encoder step's speed")


def brake_band(rig) -> tuple[float, float]:
    """The reaction's lowest and highest voltage (V_c -+ BRAKE_AUTHORITY of the half-span)."""
    va = rig.valve
    half = min(va.voltage_max_v - va.voltage_centre_v, va.voltage_centre_v - va.voltage_min_v)
    return va.voltage_centre_v - BRAKE_AUTHORITY * half, va.voltage_centre_v + BRAKE_AUTHORITY * half


def formulas(rig) -> dict[str, sc.Formula]:
    consts = {sc.T: rig.control_period_s, sc.V_c: rig.valve.voltage_centre_v, k_hold: HOLD_GAIN_V_PER_M,
              k_damp: DAMPING_V_S_PER_M}
    f = supervisor_brake()
    used = set().union(*(ex.free_symbols for _, ex in f.steps))
    pairs = tuple((c, float(v)) for c, v in consts.items() if c in used)
    return {f.name: sc.Formula(f.name, f.inputs, f.gains, f.steps, f.outputs, f.equation, f.doc, pairs)}
