"""The twin's supply (docs/twin.md, "Supply droop"): the regulator and the supply line that
feed the three valves.

The line between the regulator and the valves holds a volume V_s of air at the supply
pressure P_s; the regulator refills it through a conductance G_r from its set pressure P_set
(pneumatics.supply_pressure_pa), and the valves draw their supply-side mass flows from it:

    P_s' = k R T_s / V_s (G_r (P_set - P_s) - m_tot),

m_tot the sum over the three valves of supply_flow: the open path's eq 22-23 flow into
whichever chamber the spool connects to the supply, plus the null leakage of the two lands
from the supply, K_n (P_s - P_a) + K_n (P_s - P_b). At a constant draw the supply settles to
P_set - m_tot / G_r (the droop) with the time constant tau = V_s / (k R T_s G_r).
The plant couples it to the actuators' RK4 sub-step of length h to second order in h: it
predicts the supply at the sub-step's middle by the exact solution of this linear ODE at the
draw m_0 of the sub-step's start (supply_update, over h / 2), holds that midpoint value in the
actuators' flows over the sub-step (the midpoint rule: its error is O(h^3) a sub-step), then
takes the draw m_1 at the sub-step's end (the actuators' end state, the supply extrapolated
linearly through the midpoint) and advances P_s over h by the exact solution with the draw
linear in time from m_0 to m_1 (supply_ramp_update, the trapezoidal rule's exponential form).
Both updates are written as P_s plus an increment that carries the factor 1 - exp(-h / tau)
(by expm1): the draws' last-bit roundings then move the result by a share h / tau of their own
size, where the same solution summed as P_set - m / G_r + ... (terms of the droop's size that
cancel) moves it by whole ulps of P_s a third of the time, and a closed loop carries that on.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.cfunctions import expm1

from tpmgen.symbolic import pneumatics as pn
from tpmgen.symbolic import twin as tw

conductance = sp.Symbol("G_reg", nonnegative=True)    # kg/(s Pa), regulator and line (0: ideal supply)
line_volume = sp.Symbol("V_line", nonnegative=True)   # m^3
line_pressure = sp.Symbol("P_line", positive=True)    # Pa, the supply pressure at the valves
draw = sp.Symbol("m_tot", real=True)                   # kg/s, the three valves' supply flows
draw_end = sp.Symbol("m_end", real=True)               # kg/s, the draw at the sub-step's end
step = sp.Symbol("h", positive=True)


def supply_flow() -> sp.Expr:
    """Mass flow (kg/s) one valve draws from the supply at its spool position and chamber
    pressures (the supply pressure P_s): eq 22 (chamber a filling) for an opening u >= 0,
    eq 23 (chamber b filling) for u < 0, plus its lands' null leakage from the supply."""
    u = pn.valve_opening(pn.spool)
    into_a = pn.C_d * pn.C0_SYMBOL * pn.w * u * pn.f_hat_a(True)
    into_b = -pn.C_d * pn.C0_SYMBOL * pn.w * u * pn.f_hat_b(False)
    return pn.branch_select(into_a, into_b, u) + tw.leak_null * (2 * pn.P_s - pn.x3 - pn.x4)


def time_constant() -> sp.Expr:
    return line_volume / (pn.k * pn.R_gas * pn.T_s * conductance)


def droop(m=draw) -> sp.Expr:
    """The steady supply pressure at a constant draw m."""
    return pn.P_s - m / conductance


def _decay() -> sp.Expr:
    """exp(-h / tau) - 1 (negative), by expm1: no cancellation at h << tau."""
    return expm1(-step / time_constant())


def supply_update() -> sp.Expr:
    """P_line after a step h at the draw m_tot: the exact solution of the supply ODE
    (P_s here the regulator's set pressure), P_line + (1 - exp(-h / tau)) (P_s - m_tot / G_r - P_line)."""
    return line_pressure - _decay() * (droop(draw) - line_pressure)


def supply_ramp_update() -> sp.Expr:
    """P_line after a step h with the draw linear in time from m_tot (start) to m_end (end):
    the exact solution of the supply ODE, P_s the set pressure. With tau the time constant,
    P(t) = P_s - m(t) / G + tau (m_end - m_tot) / (G h) + C exp(-t / tau) (its particular
    solution plus the homogeneous one), C from P(0) = P_line; at t = h, with D = 1 - exp(-h / tau):
    P_line + D (P_s - m_tot / G - P_line - q (m_end - m_tot) / G), q = 1 / D - tau / h (about
    1/2 + h / (12 tau))."""
    decay = _decay()
    q = -1 / decay - time_constant() / step
    return line_pressure - decay * (droop(draw) - line_pressure - q * (draw_end - draw) / conductance)
