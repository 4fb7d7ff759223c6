"""Input-output feedback linearization of one actuator (eq 25-30), by Lie derivatives.

With y = h(x) = x1 and the affine model x' = f(x) + g(x) u of eq 25-27 (static friction
neglected), y''' = L_f^3 h + L_g L_f^2 h u, so F = L_f^3 h and G = L_g L_f^2 h (eq 28).
Nothing here is typed in from eq 29-30: they are derived, and the tests show that the
derivation equals the printed equations.
"""

from __future__ import annotations

import contextlib
import functools
import math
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


@contextlib.contextmanager
def _fixed_factor_rng(seed: int = 0):
    """sympy's multivariate factoring (Wang's algorithm) draws random evaluation points from
    sympy's global generator: the result is unique, but the time is not (a process was seen
    spending 15 min in it). A fixed seed makes it the same ~1.5 s every time."""
    from sympy.core import random as sympy_random

    state = sympy_random.rng.getstate()
    sympy_random.rng.seed(seed)
    try:
        yield
    finally:
        sympy_random.rng.setstate(state)


@functools.lru_cache(maxsize=None)  # pure and slow; expressions are immutable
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
    with _fixed_factor_rng():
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


@dataclass(frozen=True)
class _Separable:
    """G = K (fa(x3)/Va + fb(x4)/Vb) and G' = K (alpha/Va^2 + beta/Vb^2) for one valve branch,
    with Va = x1 + Delta, Vb = l - x1 + Delta; alpha is a function of (x2, u, x3, fa, fa'),
    beta of (x2, u, x4, fb, fb'), where fa, fa', fb, fb' stand for f-hat and its slope."""
    K: sp.Expr
    alpha: sp.Expr
    beta: sp.Expr


FLOW, FLOW_SLOPE = sp.symbols("phi dphi", real=True)


@functools.lru_cache(maxsize=2)
def _separable(branch_positive: bool) -> _Separable:
    """Splits G and G' of the model into the parts above, and proves the split (raises if the
    model ever changes so that the split no longer holds: gain_bounds relies on it)."""
    x1, x2, x3, x4 = pn.STATE
    model = pn.actuator(branch_positive, opaque_flows=True)
    G = linearize(branch_positive, opaque_flows=True).G
    fa, fb = pn.fhat_a_fn(x3), pn.fhat_b_fn(x4)
    Va, Vb = x1 + pn.Delta, pn.l - x1 + pn.Delta
    K = pn.k * pn.R_gas * pn.T_s * pn.C_d * pn.C0_SYMBOL * pn.w / pn.M
    if sp.cancel(G - K * (fa / Va + fb / Vb)) != 0:
        raise RuntimeError("G is no longer K (fa/Va + fb/Vb); gain_bounds needs revisiting")
    parts = []
    for term, V, p, fn in ((K * fa / Va, Va, x3, fa), (K * fb / Vb, Vb, x4, fb)):
        rate = sum(sp.diff(term, s) * (fi + gi * pn.u) for s, fi, gi in zip(pn.STATE, model.f, model.g))
        part = sp.cancel(rate * V**2 / K)
        part = part.subs(sp.Derivative(fn, p), FLOW_SLOPE).subs(fn, FLOW)
        other = x4 if p is x3 else x3
        if part.has(x1) or part.has(other) or part.has(pn.fhat_a_fn) or part.has(pn.fhat_b_fn):
            raise RuntimeError("G' is no longer separable in (x3, x4); gain_bounds needs revisiting")
        # Affine in x2 and in u: extremes over the speed and opening ranges are at their ends.
        if sp.diff(part, x2, 2) != 0 or sp.diff(part, pn.u, 2) != 0:
            raise RuntimeError("G' is no longer affine in x2 and u; gain_bounds needs revisiting")
        parts.append(part)
    return _Separable(K, parts[0], parts[1])


def _chamber_functions(branch_positive: bool, consts):
    """Numpy f-hat and G' parts of one branch: ((fa, alpha), (fb, beta)); alpha(x2, u, x3)."""
    part = _separable(branch_positive)
    values = {sym: sp.Float(v, 17) for sym, v in consts.items()}
    out = []
    for p, flow, piece in ((pn.x3, pn.f_hat_a(branch_positive), part.alpha),
                           (pn.x4, pn.f_hat_b(branch_positive), part.beta)):
        flow = flow.xreplace(values)
        f_num = sp.lambdify(p, flow, "numpy")
        d_num = sp.lambdify(p, sp.diff(flow, p), "numpy")
        piece_num = sp.lambdify((pn.x2, pn.u, p, FLOW, FLOW_SLOPE), piece.xreplace(values), "numpy")

        def rate_part(v, u_val, x, f_num=f_num, d_num=d_num, piece_num=piece_num):
            return piece_num(v, u_val, x, f_num(x), d_num(x))

        out.append((f_num, rate_part))
    return out


def _extremes_1d(fn, lo: float, hi: float, n: int) -> tuple[float, float]:
    """(min, max) of a smooth scalar function on [lo, hi]: a dense grid, then a golden-section
    search in the two cells around the best grid point (never worse than the grid)."""
    import numpy as np

    x = np.linspace(lo, hi, n)
    y = np.broadcast_to(np.asarray(fn(x), dtype=float), x.shape)
    found = []
    for sign in (1.0, -1.0):
        i = int(np.argmin(sign * y))
        a, b = x[max(i - 1, 0)], x[min(i + 1, n - 1)]
        best = sign * y[i]
        ratio = (math.sqrt(5.0) - 1.0) / 2.0

        def val(t):
            return sign * float(np.asarray(fn(np.array([t])), dtype=float).reshape(-1)[0])

        c, d = b - ratio * (b - a), a + ratio * (b - a)
        fc, fd = val(c), val(d)
        for _ in range(60):
            if fc < fd:
                b, d, fd = d, c, fc
                c = b - ratio * (b - a)
                fc = val(c)
            else:
                a, c, fc = c, d, fd
                d = a + ratio * (b - a)
                fd = val(d)
        found.append(sign * min(best, fc, fd))
    return found[0], found[1]


BOUND_WIDENING = 1e-12


def gain_bounds(rig, speed_max_m_per_s: float = 1.0, pressure_margin: float = 0.1,
                points_per_axis: int = 2001) -> GainBounds:
    """Bounds of G and G' over the envelope: x1 in [0, l], |x2| <= speed_max, P_a, P_b in
    [P_e + m, P_s - m] with m = pressure_margin (P_s - P_e), |u| <= 1 on either valve branch.

    At the envelope's corners (P_a = P_s, P_b = P_e) G is 0: the valve can no longer push,
    so a margin is needed for M0 > 0; the default keeps 10 % of the pressure span.

    The bounds are exact extremes, not grid samples: G and G' split into a term in x3 over
    Va (or Va^2) and one in x4 over Vb (or Vb^2), each affine in x2 and u (checked
    symbolically in _separable). So each chamber's term is extremised alone in its pressure
    (``points_per_axis`` grid, refined), x2 and u at their ends, and x1 in closed form: the
    minimum of K (a/Va + b/Vb) with a, b >= 0 is at Va/Vb = sqrt(a/b); the other extremes lie
    at x1 = 0 or l (convex or monotone in x1). docs/model.md gives the argument.
    """
    return _gain_bounds(rig, float(speed_max_m_per_s), float(pressure_margin), int(points_per_axis))


@functools.lru_cache(maxsize=16)
def _gain_bounds(rig, speed: float, margin: float, n: int) -> GainBounds:
    import numpy as np

    consts = pn.constants(rig)
    ps, pe = rig.pneumatics.supply_pressure_pa, rig.pneumatics.exhaust_pressure_pa
    lo, hi = pe + margin * (ps - pe), ps - margin * (ps - pe)
    stroke, dead = rig.geometry.stroke_m, rig.pneumatics.dead_length_m
    ends = np.array([0.0, stroke])
    Va_end, Vb_end = ends + dead, stroke - ends + dead
    g_min, g_max, rate_max = math.inf, 0.0, 0.0
    for branch in (True, False):
        K = float(_separable(branch).K.subs(consts))
        (fa, alpha), (fb, beta) = _chamber_functions(branch, consts)
        fa_lo, fa_hi = _extremes_1d(fa, lo, hi, n)
        fb_lo, fb_hi = _extremes_1d(fb, lo, hi, n)
        if fa_lo < 0 or fb_lo < 0:
            raise RuntimeError("f-hat < 0 inside the envelope")  # G > 0 needs f-hat >= 0
        # M0: convex in x1; interior minimum where Va / Vb = sqrt(fa / fb).
        span = stroke + 2 * dead
        ra, rb = math.sqrt(fa_lo), math.sqrt(fb_lo)
        x1_star = min(max(span * ra / (ra + rb) - dead, 0.0), stroke) if ra + rb > 0 else 0.0
        cands = np.array([0.0, stroke, x1_star])
        g_min = min(g_min, float(np.min(K * (fa_lo / (cands + dead) + fb_lo / (stroke - cands + dead)))))
        g_max = max(g_max, float(np.max(K * (fa_hi / Va_end + fb_hi / Vb_end))))
        openings = (0.0, 1.0) if branch else (-1.0, 0.0)
        for v in (-speed, speed):
            for u_val in openings:
                a_lo, a_hi = _extremes_1d(functools.partial(alpha, v, u_val), lo, hi, n)
                b_lo, b_hi = _extremes_1d(functools.partial(beta, v, u_val), lo, hi, n)
                upper = K * (a_hi / Va_end**2 + b_hi / Vb_end**2)
                lower = K * (a_lo / Va_end**2 + b_lo / Vb_end**2)
                rate_max = max(rate_max, float(np.max(upper)), float(np.max(-lower)))
    # Widened outward by a relative 1e-12 so the bounds also hold for G and G' evaluated in
    # another order or with constants rounded differently (the extremes sit on corners).
    return GainBounds(g_min * (1 - BOUND_WIDENING), g_max * (1 + BOUND_WIDENING),
                      rate_max * (1 + BOUND_WIDENING), speed, margin)
