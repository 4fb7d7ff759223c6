"""The fuzzy parts of the controller in sympy: AIT2FC memberships (eq 37-40) and the
STFSMC closed form (eq 42-46), derived here from the membership layout.

AIT2FC antecedents. Rule i has an interval type-2 set on the scaled input x = sat(g_s S)
(saturated to [-1, 1]) made of an upper and a lower membership function of the same
shape and centre c_i; the lower one lies inside the upper (narrower width, height <= 1):

    triangular:  mu(x) = h max(0, 1 - |x - c| / w)
    trapezoidal: mu(x) = h min(1, max(0, (1 - |x - c| / w) / (1 - tau)))   (top half-width tau w)
    gaussian:    mu(x) = h exp(-(x - c)^2 / (2 w^2))

with h = 1 for the upper function. By default the centres are evenly spaced on [-1, 1] and
every rule has the widths w_u, w_l and height h_l; a rule base of its own
(tpmgen.controller_config.rule_base) gives each rule its centre and factors of these.

STFSMC (eq 42-44). Seven input triangles f_s^1..f_s^7 at -1, -2/3, ..., 1 with half-width
1/3 on k = S / Phi (saturated to [-1, 1]); seven output triangles f_u^1..f_u^7 with the same
centres and half-width on u_fs, the end sets being full triangles reaching +-4/3; rule
l -> 8 - l; min clipping, max aggregation, centroid over the support [-4/3, 4/3] (eq 44's
printed [-1, 1] cuts the end sets in half and does not reproduce eq 45-46; see
docs/paper-corrections.md). :func:`derive_ufs_pieces` integrates eq 44 piece by piece,
exactly, from that layout, with the general derivation of :mod:`tpmgen.symbolic.compensator`
that every rig's own layout (``[controller.stfsmc.compensator]``) takes; nothing of eq 45-46
is typed into the derivation. The firmware keeps the compact form below for this layout (the
same function, tests/test_fuzzy_stfsmc.py).
"""

from __future__ import annotations

import math

import sympy as sp

from tpmgen.symbolic import compensator

# --------------------------------------------------------------------------- AIT2FC

x_in = sp.Symbol("x", real=True)            # scaled, saturated fuzzy input g_s S
centre = sp.Symbol("c", real=True)          # rule centre on the scaled input
width_upper = sp.Symbol("w_u", positive=True)   # upper half-width (triangular) or sigma (gaussian)
width_lower = sp.Symbol("w_l", positive=True)   # lower half-width or sigma
height_lower = sp.Symbol("h_l", positive=True)  # height of the lower membership function

MEMBERSHIP_ARGS = (x_in, centre, width_upper, width_lower, height_lower)
SHAPES = ("triangular", "gaussian")


def triangular(x: sp.Expr, c: sp.Expr, w: sp.Expr, h: sp.Expr = sp.Integer(1)) -> sp.Expr:
    """Triangle of half-width w and height h centred on c."""
    return h * sp.Max(0, 1 - sp.Abs(x - c) / w)


def gaussian(x: sp.Expr, c: sp.Expr, w: sp.Expr, h: sp.Expr = sp.Integer(1)) -> sp.Expr:
    """Gaussian of standard deviation w and height h centred on c."""
    return h * sp.exp(-((x - c) ** 2) / (2 * w**2))


def trapezoidal(x: sp.Expr, c: sp.Expr, w: sp.Expr, h: sp.Expr = sp.Integer(1),
                top: sp.Expr = sp.Rational(1, 2)) -> sp.Expr:
    """Trapezoid of support half-width w, top half-width top * w (0 <= top < 1) and height h
    centred on c: h min(1, max(0, (1 - |x - c| / w) / (1 - top)))."""
    return h * sp.Min(1, sp.Max(0, (1 - sp.Abs(x - c) / w) / (1 - top)))


def membership_pair(shape: str) -> tuple[sp.Expr, sp.Expr]:
    """(upper, lower) membership of one rule as expressions in MEMBERSHIP_ARGS (eq 39-40)."""
    if shape == "triangular":
        f = triangular
    elif shape == "gaussian":
        f = gaussian
    else:
        raise ValueError(f"unknown membership shape {shape!r}")  # schema guards user input
    upper = f(x_in, centre, width_upper)
    lower = f(x_in, centre, width_lower, height_lower)
    return upper, lower


# Margin of the triangular support window (below), in rule spacings: far above the rounding
# of the window's own arithmetic (a few ulps of 4: 1e-15 in double, 2e-6 in float) and small
# enough that the window holds one rule too many only where an edge of the support falls
# within 1/1024 of a spacing of a rule centre.
WINDOW_MARGIN = sp.Rational(1, 1024)


def triangular_window(x: sp.Expr, w: sp.Expr, n_rules: int) -> tuple[sp.Expr, sp.Expr]:
    """First and last rule index, as reals whose truncation is the index, of a window that
    holds every rule whose triangular membership of half-width w can be nonzero at x (centres
    evenly spaced on [-1, 1], spacing h = 2/(M-1)).

    Rule i fires iff |c_i - x| < w, i.e. q_lo < i < q_hi with q_lo = (x - w + 1)/h and
    q_hi = (x + w + 1)/h. The window is [floor(q_lo + 1 - m), floor(q_hi + m)] clamped to
    [0, M-1] (m = WINDOW_MARGIN): for q = k + f the first index is k + 1 (f >= m) or k
    (f < m: the rule at the edge, included), the last k (f < 1 - m) or k + 1 (included), so
    a rounding error of q below m never leaves a firing rule out; a rule in the window
    that does not fire has membership exactly 0. The values are >= 0 after the clamp, so
    truncation is the floor. Memberships outside the window are 0 in floating point too:
    |c_i - x| >= w gives |c_i - x| / w >= 1 after rounding (rounding is monotone), so
    1 - |c_i - x| / w <= 0 and the max with 0 gives exactly 0."""
    inv_h = sp.Rational(n_rules - 1, 2)
    q_lo = (x - w + 1) * inv_h
    q_hi = (x + w + 1) * inv_h
    last = sp.Integer(n_rules - 1)
    lo = sp.Min(last, sp.Max(0, q_lo + 1 - WINDOW_MARGIN))
    hi = sp.Min(last, sp.Max(0, q_hi + WINDOW_MARGIN))
    return lo, hi


def triangular_window_rules(w: float, n_rules: int) -> int:
    """How many rules the window of :func:`triangular_window` can hold for half-width w: its
    ends are floors of q_lo + 1 - m and q_hi + m, q_hi - q_lo = w (M - 1), so at most
    floor(w (M - 1) + 2m) + 1 rules (at most M). The firmware unrolls type reduction over
    this many rules for the rig's width; a wider window takes the general path."""
    span = float(w) * (n_rules - 1) + 2 * float(WINDOW_MARGIN)
    return int(min(n_rules, math.floor(span) + 1))


def scaled_input(S: sp.Expr, g_s: sp.Expr) -> sp.Expr:
    """x = sat(g_s S) on [-1, 1]: the outermost rules keep firing for large |S|."""
    return sp.Min(1, sp.Max(-1, g_s * S))


def rule_centres(n_rules: int) -> list[sp.Rational]:
    """Evenly spaced rule centres c_i = -1 + 2 i / (M - 1), i = 0..M-1, exact."""
    return [sp.Integer(-1) + sp.Rational(2 * i, n_rules - 1) for i in range(n_rules)]


# --------------------------------------------------------------------------- STFSMC layout

k_sym = sp.Symbol("k", real=True)           # k = S / Phi (eq 45-46)
t_sym = sp.Symbol("t", real=True)           # position inside one third, in [0, 1]


def paper_layout() -> "compensator.Layout":
    """Figure 6's layout: 7 triangles at -1, -2/3, ..., 1 with half-width 1/3 on k and on u_fs,
    rule l -> 8 - l, min/max, support [-4/3, 4/3] (tpmgen.symbolic.compensator.paper_layout)."""
    return compensator.paper_layout()


def derive_ufs_pieces(layout: "compensator.Layout | None" = None
                      ) -> tuple[tuple[sp.Rational, sp.Rational, sp.Expr], ...]:
    """u_fs of eq 44 on each interval of k between input breakpoints, as exact rational
    functions of k, by piecewise integration: the general derivation of
    tpmgen.symbolic.compensator (:func:`~tpmgen.symbolic.compensator.derive_pl_pieces`) for
    ``layout``, the paper's by default. Returns ((k_lo, k_hi, expr), ...), in order, covering
    [-1, 1]; sub-intervals that give the same function are merged."""
    return compensator.derive_pl_pieces(layout or compensator.paper_layout())


def ufs_piecewise(layout: StfsmcLayout | None = None) -> sp.Piecewise:
    """The derived closed form as one Piecewise in k, with k saturated to the input range."""
    pieces = derive_ufs_pieces(layout)
    k_min, k_max = pieces[0][0], pieces[-1][1]
    args = [(pieces[0][2].subs(k_sym, k_min), k_sym < k_min)]
    for _, hi, e in pieces:
        args.append((e, k_sym < hi))
    args.append((pieces[-1][2].subs(k_sym, k_max), True))
    return sp.Piecewise(*args)


class floor_small(sp.Function):  # noqa: N801 - printed like a C function
    """floor(x) for an x known to lie in [0, 2^31): the same value as floor there, which the
    firmware gets by a conversion to a 32-bit integer and back (two instructions, where
    floor() is a library call on baseline x86-64 and most embedded targets). Only for
    arguments whose range is known from their construction."""

    @classmethod
    def eval(cls, x):
        if x.is_Number:
            return sp.floor(x)
        return None

    def _eval_rewrite_as_floor(self, x, **kwargs):
        return sp.floor(x)

    def _numpycode(self, printer):
        return f"{printer._module_format('numpy.floor')}({printer._print(self.args[0])})"

    def _pythoncode(self, printer):
        return f"{printer._module_format('math.floor')}({printer._print(self.args[0])})"


def third_index_and_offset(k: sp.Expr = k_sym) -> tuple[sp.Expr, sp.Expr]:
    """j = min(floor(s), 5) and t = s - j with s = 3 (sat(k) + 1): the third of [-1, 1] that k
    lies in (j = 0..5) and the position inside it (t in [0, 1])."""
    s = 3 * (sp.Min(1, sp.Max(-1, k)) + 1)
    j = sp.Min(sp.floor(s), 5)
    return j, s - j


def ufs_compact_in_t(j: sp.Expr, t: sp.Expr) -> sp.Expr:
    """u_fs = -c_j - t (3 - t) / (6 (1 + t - t^2)), c_j = -1 + j/3; 1 + t - t^2 is in [1, 5/4]."""
    c_j = -1 + j / sp.Integer(3)
    return -c_j - t * (3 - t) / (6 * (1 + t - t**2))


def ufs_compact(k: sp.Expr = k_sym) -> sp.Expr:
    """The compact closed form of u_fs(k) (paper-notes form)."""
    j, t = third_index_and_offset(k)
    return ufs_compact_in_t(j, t)


def ufs_firmware_in_t(k_sat: sp.Expr, t: sp.Expr) -> sp.Expr:
    """The same function written as -k plus a small correction that vanishes at t = 0 and
    t = 1, so that u_fs(+-1) = -+1 exactly in floating point (-c_j - 1/3 is not):
    u_fs = -sat(k) - t (t - 1)(2 t - 1) / (6 (1 + t - t^2))."""
    return -k_sat - t * (t - 1) * (2 * t - 1) / (6 * (1 + t - t**2))


def ufs_firmware(k: sp.Expr = k_sym) -> sp.Expr:
    """The closed form the firmware evaluates (one floor, one division)."""
    j, t = third_index_and_offset(k)
    return ufs_firmware_in_t(sp.Min(1, sp.Max(-1, k)), t)


def ufs_paper(corrected: bool = True) -> sp.Piecewise:
    """eq 45-46 as printed; with ``corrected`` the first case of eq 46 reads
    (-1.5 k^2 + 1.5 k) / (9 k^2 - 3 k - 1) instead of the printed "-1.55^2 + 1.5k"."""
    k = k_sym
    r = sp.Rational
    first_46_num = (-r(3, 2) * k**2 + r(3, 2) * k) if corrected else (-sp.Float("1.55") ** 2 + r(3, 2) * k)
    return sp.Piecewise(
        (sp.Integer(1), k < -1),
        ((r(15, 2) * k**2 + r(27, 2) * k + 5) / (9 * k**2 + 15 * k + 5), k < -r(2, 3)),
        ((9 * k**2 + 11 * k + 2) / (18 * k**2 + 18 * k + 2), k < -r(1, 3)),
        ((r(3, 2) * k**2 + r(3, 2) * k) / (9 * k**2 + 3 * k - 1), k < 0),
        (first_46_num / (9 * k**2 - 3 * k - 1), k < r(1, 3)),
        ((-9 * k**2 + 11 * k - 2) / (18 * k**2 - 18 * k + 2), k < r(2, 3)),
        ((-r(15, 2) * k**2 + r(27, 2) * k - 5) / (9 * k**2 - 15 * k + 5), k < 1),
        (sp.Integer(-1), True),
    )


def paper_pieces(corrected: bool = True) -> list[tuple[sp.Rational, sp.Rational, sp.Expr]]:
    """The six rational cases of eq 45-46 with their k-intervals."""
    pw = ufs_paper(corrected)
    bounds = [sp.Integer(-1)] + [sp.Rational(j, 3) - 1 for j in range(1, 6)] + [sp.Integer(1)]
    exprs = [pw.args[i].expr for i in range(1, 7)]
    return [(bounds[i], bounds[i + 1], exprs[i]) for i in range(6)]
