"""The plant's formulas as casadi functions for the fit: nothing retyped.

- pneumatic_rates: (P_a', P_b', s_v', ds_v') of tpmgen.symbolic.twin.plant_derivative (eq 20
  with the valve, its spool dynamics, the cylinder's and the valve's leakage), with the piston's
  position and velocity as inputs (measured), converted by tpmgen.sim.cvodes.to_casadi;
- mechanical_rate: x2' of tpmgen.model.plant.mode_derivative in a moving mode sigma = +-1
  (eq 20's force balance with eq 24's Coulomb friction), with the chamber pressures as inputs.

Parameters to fit enter as symbols; every other symbol takes the base rig's value.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import sympy as sp

from tpmgen.model import plant as mp
from tpmgen.sim.cvodes import to_casadi
from tpmgen.symbolic import friction
from tpmgen.symbolic import pneumatics as pn
from tpmgen.symbolic import twin

# Parameter key -> sympy symbol of the formulas.
SYMBOLS = {
    "pneumatics.moving_mass_kg": pn.M,
    "pneumatics.viscous_friction_n_s_per_m": pn.K_f,
    "pneumatics.coulomb_friction_n": pn.K_c,
    "valve.full_open_area_m2": pn.w,
    "valve.natural_frequency_hz": pn.f_v,
    "valve.damping_ratio": pn.zeta_v,
    "valve.null_leakage_kg_per_s_pa": twin.leak_null,
    "pneumatics.dead_length_m": pn.Delta,
}
MECHANICAL_KEYS = ("pneumatics.moving_mass_kg", "pneumatics.viscous_friction_n_s_per_m", "pneumatics.coulomb_friction_n")


def _constants(rig, free) -> dict:
    # The friction map's Stribeck velocity and seal load (tpmgen.symbolic.friction) are per axis:
    # the mechanics take them as inputs (mechanical_rate); the pressure rates do not use them.
    values = {**pn.constants(rig), **twin.constants(rig)}
    values.pop(friction.v_stribeck, None)
    values.pop(friction.seal_load, None)
    return {s: ca.SX(float(v)) for s, v in values.items() if s not in free}


def axis_friction(rig, axis: int) -> np.ndarray:
    """[v_s, K_seal, factor] of one axis (tpmgen.symbolic.friction.axis_constants): the inputs
    of mechanical_rate for that axis."""
    c = friction.axis_constants(rig, axis)
    return np.array([c["v_s"], c["K_seal"], float(rig.friction.axis_factor[axis])])


def pneumatic_rates(rig, keys, supply_input=False) -> ca.Function:
    """f(state [P_a, P_b, s_v, ds_v], x1, x2, V, params[keys][, P_s]) -> rates (4,); with
    ``supply_input`` the supply pressure at the valve (P_s of eq 22-23 and the lands' leakage) is
    the last input (the supply droop), else the rig's set pressure."""
    free = [SYMBOLS[k] for k in keys] + ([pn.P_s] if supply_input else [])
    st = ca.SX.sym("state", 4)
    x1, x2, v = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("V")
    th = ca.SX.sym("theta", len(keys))
    ps = ca.SX.sym("P_s")
    symbols = _constants(rig, free)
    symbols.update({pn.x1: x1, pn.x2: x2, pn.x3: st[0], pn.x4: st[1], pn.spool: st[2], pn.spool_velocity: st[3],
                    pn.volts: v})
    symbols.update({SYMBOLS[k]: th[i] for i, k in enumerate(keys)})
    if supply_input:
        symbols[pn.P_s] = ps
    exprs = twin.plant_derivative()[2:6]
    memo: dict = {}
    rates = ca.vertcat(*[to_casadi(e, symbols, memo) for e in exprs])
    return ca.Function("pneumatic_rates", [st, x1, x2, v, th, *([ps] if supply_input else [])], [rates])


def spool_target(rig, volts) -> np.ndarray:
    """The spool position a held voltage settles to (spool_command), numerically."""
    f = sp.lambdify(pn.volts, pn.spool_command().subs(pn.constants(rig)), "numpy")
    return np.vectorize(lambda x: float(f(x)))(np.asarray(volts, dtype=float))


def mechanical_rate(rig) -> ca.Function:
    """f(x2, P_a, P_b, sigma, [M, K_f, K_c], [v_s, K_seal, factor]) -> x2' in the moving mode
    sigma, with one axis's friction map (axis_friction): K_c, K_s and K_f times the axis's
    factor, as the twin's plant sets them per actuator (K_s at the base rig's value: it enters
    only through the Stribeck term, off by default)."""
    free = [SYMBOLS[k] for k in MECHANICAL_KEYS]
    x2, pa, pb, sigma = ca.SX.sym("x2"), ca.SX.sym("pa"), ca.SX.sym("pb"), ca.SX.sym("sigma")
    th = ca.SX.sym("theta", 3)
    fm = ca.SX.sym("friction_map", 3)
    symbols = _constants(rig, free + [pn.K_s])
    symbols.update({pn.x1: ca.SX(0.0), pn.x2: x2, pn.x3: pa, pn.x4: pb, mp.SIGMA: sigma})
    symbols.update({pn.M: th[0], pn.K_f: th[1] * fm[2], pn.K_c: th[2] * fm[2],
                    pn.K_s: ca.SX(float(rig.pneumatics.static_friction_n)) * fm[2],
                    friction.v_stribeck: fm[0], friction.seal_load: fm[1]})
    expr = mp.mode_derivative()[1]
    return ca.Function("mechanical_rate", [x2, pa, pb, sigma, th, fm], [to_casadi(expr, symbols, {})])


def gauge_load(rig, pa, pb, axis: int) -> np.ndarray:
    """K_seal (P_a + P_b - 2 P_e) of one axis (N): the friction the seals' load adds."""
    c = friction.axis_constants(rig, axis)
    return c["K_seal"] * (np.asarray(pa) + np.asarray(pb) - 2.0 * float(rig.pneumatics.exhaust_pressure_pa))


def applied_force(rig):
    """A (P_a - P_b) as a numpy function of the pressures (eq 24's applied force)."""
    f = sp.lambdify((pn.x3, pn.x4), pn.applied_force().subs(pn.constants(rig)), "numpy")
    return lambda pa, pb: np.asarray(f(np.asarray(pa), np.asarray(pb)), dtype=float)


def coupled_mechanical_rate(rig) -> ca.Function:
    """f(x2, P_a, P_b, sigma, [m, K_f, K_c], [v_s, K_seal, factor], m_r, f_e) -> x2': the row of
    the coupled mechanism (tpmgen.identify.coupling_terms), (net force - f_e) / (m + m_r), the net
    force mechanical_rate's with a unit mass (as tpmgen.reference.coupling takes it). On a rig
    without the coupling, mechanical_rate itself (m_r and f_e unused)."""
    from tpmgen.symbolic import coupling as cp

    base = mechanical_rate(rig)
    x2, pa, pb, sigma = ca.SX.sym("x2"), ca.SX.sym("pa"), ca.SX.sym("pb"), ca.SX.sym("sigma")
    th, fm, m_r, f_e = ca.SX.sym("theta", 3), ca.SX.sym("friction_map", 3), ca.SX.sym("m_r"), ca.SX.sym("f_e")
    if cp.coupled(rig):
        out = (base(x2, pa, pb, sigma, ca.vertcat(1.0, th[1], th[2]), fm) - f_e) / (th[0] + m_r)
    else:
        out = base(x2, pa, pb, sigma, th, fm)
    return ca.Function("coupled_mechanical_rate", [x2, pa, pb, sigma, th, fm, m_r, f_e], [out])
