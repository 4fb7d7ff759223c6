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
The plant holds P_s over a sub-step and, after it, advances P_s by the exact solution of this
linear ODE with m_tot frozen at the sub-step's start (supply_update).
"""

from __future__ import annotations

import sympy as sp

from tpmgen.symbolic import pneumatics as pn
from tpmgen.symbolic import twin as tw

conductance = sp.Symbol("G_reg", nonnegative=True)    # kg/(s Pa), regulator and line (0: ideal supply)
line_volume = sp.Symbol("V_line", nonnegative=True)   # m^3
line_pressure = sp.Symbol("P_line", positive=True)    # Pa, the supply pressure at the valves
draw = sp.Symbol("m_tot", real=True)                   # kg/s, the three valves' supply flows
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


def supply_update() -> sp.Expr:
    """P_line after a step h at the draw m_tot: the exact solution of the supply ODE
    (P_s here the regulator's set pressure)."""
    settled = droop(draw)
    return settled + (line_pressure - settled) * sp.exp(-step / time_constant())
