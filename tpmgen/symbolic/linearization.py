"""Input-output feedback linearization of one actuator (eq 25-30), by Lie derivatives.

With y = h(x) = x1 and the affine model x' = f(x) + g(x) u of eq 25-27 (static friction
neglected), y''' = L_f^3 h + L_g L_f^2 h u, so F = L_f^3 h and G = L_g L_f^2 h (eq 28).
Nothing here is typed in from eq 29-30: they are derived, and the tests show that the
derivation equals the printed equations.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from tpmgen.symbolic import pneumatics as pn

h = pn.x1


def lie(field: tuple[sp.Expr, ...], scalar: sp.Expr) -> sp.Expr:
    """Lie derivative of a scalar along a vector field on the state (x1, x2, x3, x4)."""
    return sum(sp.diff(scalar, s) * fi for s, fi in zip(pn.STATE, field))


@dataclass(frozen=True)
class Linearization:
    F: sp.Expr
    G: sp.Expr
    relative_degree: int


def linearize(branch_positive: bool, coulomb: bool = False, opaque_flows: bool = False) -> Linearization:
    """F and G of eq 28 for one valve branch. With ``coulomb`` the drift keeps the
    sliding friction -K_c sgn(x2) / M (sgn(x2) held constant, away from x2 = 0).
    With ``opaque_flows`` G keeps f-hat as fhat_a(x3), fhat_b(x4)."""
    model = pn.actuator(branch_positive, opaque_flows=True)
    f = list(model.f)
    if coulomb:
        f[1] = f[1] - pn.K_c * sp.Symbol("sgn_x2") / pn.M
    f = tuple(f)
    g = model.g
    Lf1 = lie(f, h)
    Lf2 = lie(f, Lf1)
    # Relative degree 3: the input appears first in the third derivative.
    assert sp.simplify(lie(g, h)) == 0 and sp.simplify(lie(g, Lf1)) == 0
    F = sp.factor(sp.cancel(lie(f, Lf2)))
    G = sp.factor(sp.cancel(lie(g, Lf2)))
    if not opaque_flows:
        G = pn.substitute_flows(G, branch_positive)
    return Linearization(F, G, 3)


def printed_F() -> sp.Expr:
    """eq 29 exactly as printed."""
    x1, x2, x3, x4 = pn.STATE
    K_f, A, M, k, l, D = pn.K_f, pn.A, pn.M, pn.k, pn.l, pn.Delta
    return (K_f**2 * x2 - K_f * A * (x3 - x4)) / M**2 - A * k * x2 * (x3 * (l - x1 + D) + x4 * (x1 + D)) / (
        M * (x1 + D) * (l - x1 + D)
    )


def printed_G() -> sp.Expr:
    """eq 30 as printed, with f-hat (eq 22-23) as the opaque fhat_a(x3), fhat_b(x4)."""
    x1 = pn.x1
    l, D = pn.l, pn.Delta
    fa, fb = pn.fhat_a_fn(pn.x3), pn.fhat_b_fn(pn.x4)
    return pn.k * pn.R_gas * pn.T_s * pn.C_d * pn.C0_SYMBOL * pn.w * (fa * (l - x1 + D) + fb * (x1 + D)) / (
        pn.M * (x1 + D) * (l - x1 + D)
    )


def G_rate(branch_positive: bool) -> sp.Expr:
    """dG/dt along the model, G' = grad(G) . (f + g u), for Assumption 3's bound M2."""
    model = pn.actuator(branch_positive, opaque_flows=True)
    G = linearize(branch_positive, opaque_flows=True).G
    rate = sum(sp.diff(G, s) * (fi + gi * pn.u) for s, fi, gi in zip(pn.STATE, model.f, model.g))
    return pn.substitute_flows(rate, branch_positive)


@dataclass(frozen=True)
class GainBounds:
    """Assumption 3 over the operating envelope: 0 < M0 <= G <= M1, |G'| <= M2."""
    M0: float
    M1: float
    M2: float
    speed_max_m_per_s: float
    pressure_margin: float


def gain_bounds(rig, speed_max_m_per_s: float = 1.0, pressure_margin: float = 0.1,
                points_per_axis: int = 15) -> GainBounds:
    """Bounds of G and G' on a grid over the envelope: x1 in [0, l], |x2| <= speed_max,
    P_a, P_b in [P_e + m, P_s - m] with m = pressure_margin (P_s - P_e), u = +-1.

    At the envelope's corners (P_a = P_s, P_b = P_e) G is 0: the valve can no longer push,
    so a margin is needed for M0 > 0; the default keeps 10 % of the pressure span.
    """
    import numpy as np

    consts = pn.constants(rig)
    lo = rig.pneumatics.exhaust_pressure_pa + pressure_margin * (
        rig.pneumatics.supply_pressure_pa - rig.pneumatics.exhaust_pressure_pa)
    hi = rig.pneumatics.supply_pressure_pa - pressure_margin * (
        rig.pneumatics.supply_pressure_pa - rig.pneumatics.exhaust_pressure_pa)
    n = points_per_axis
    X1, X2, X3, X4 = np.meshgrid(
        np.linspace(0.0, rig.geometry.stroke_m, n),
        np.linspace(-speed_max_m_per_s, speed_max_m_per_s, n),
        np.linspace(lo, hi, n),
        np.linspace(lo, hi, n),
        indexing="ij",
    )
    g_min, g_max, rate_max = np.inf, 0.0, 0.0
    for branch, u_val in ((True, 1.0), (False, -1.0)):
        G = linearize(branch).G.subs(consts)
        Gd = G_rate(branch).subs(consts).subs(pn.u, u_val)
        G_f = sp.lambdify(pn.STATE, G, "numpy")
        Gd_f = sp.lambdify(pn.STATE, Gd, "numpy")
        gv = np.broadcast_to(G_f(X1, X2, X3, X4), X1.shape)
        gdv = np.broadcast_to(Gd_f(X1, X2, X3, X4), X1.shape)
        g_min = min(g_min, float(gv.min()))
        g_max = max(g_max, float(gv.max()))
        rate_max = max(rate_max, float(np.abs(gdv).max()))
    return GainBounds(g_min, g_max, rate_max, speed_max_m_per_s, pressure_margin)
