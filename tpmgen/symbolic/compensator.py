"""u_fs(k) of the STFSMC (eq 42-46) derived for any compensator layout of the rig
(``[controller.stfsmc.compensator]``).

eq 44: u_fs(k) = int_U u F(u; k) du / int_U F(u; k) du, with F the aggregation over the rules
l of the output set f_u^{r(l)} clipped by the input degree d_l(k) = f_s^l(sat(k)), U the
output support. Three cases (docs/controller.md, "The STFSMC compensator layout"):

* piecewise-linear sets (triangular, trapezoidal), min clipping, max aggregation: F is
  piecewise linear in u with breakpoints linear in k, so eq 44 is integrated exactly, region
  by region (:func:`derive_pl_pieces`), to rational functions of k on intervals with rational
  ends. The paper's layout gives eq 45-46 (corrected) exactly; its firmware keeps the compact
  form of :mod:`tpmgen.symbolic.fuzzy` (the same function, shown symbolically).
* product clipping, sum aggregation (any shape): F = sum_l d_l(k) f^{r(l)}(u), so
  u_fs = sum_l d_l M_{r(l)} / sum_l d_l A_{r(l)} with A, M the area and first moment of each
  output set on U: exact (erf terms for Gaussian outputs, evaluated at generation time).
* Gaussian sets, min clipping, max aggregation: the u-breakpoints are transcendental in k, so
  no closed form in k exists. At each k, eq 44 is integrated exactly region by region (each
  region is a plateau d_l or a Gaussian; erf terms, :func:`gaussian_centroid`), and the
  firmware gets the piecewise-linear interpolant of those values on knots refined until a
  proven error bound (:func:`interpolation_bound`) is below the rig's
  ``approximation_bound``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from itertools import combinations

import sympy as sp

from tpmgen.errors import ConfigError

k_sym = sp.Symbol("k", real=True)
u_sym = sp.Symbol("u", real=True)


# --------------------------------------------------------------------------- the layout


def _exact(x: float) -> Fraction:
    """A rig number as a fraction: the short fraction (denominator at most 10^6: up to six
    decimals, -2/3, 1/7) it is the double of, else the double's exact value."""
    f = Fraction(x).limit_denominator(10**6)
    return f if float(f) == x else Fraction(x)


@dataclass(frozen=True)
class FuzzySet:
    shape: str
    centre: Fraction
    width: Fraction          # half-width of the support, or sigma (gaussian)
    top: Fraction = Fraction(0)   # half-width of a trapezoid's top

    def vertices(self) -> tuple[tuple[Fraction, Fraction], ...]:
        c, w, t = self.centre, self.width, self.top
        if self.shape == "triangular":
            return ((c - w, Fraction(0)), (c, Fraction(1)), (c + w, Fraction(0)))
        if self.shape == "trapezoidal":
            return ((c - w, Fraction(0)), (c - t, Fraction(1)), (c + t, Fraction(1)), (c + w, Fraction(0)))
        raise ValueError(f"{self.shape} has no vertices")

    def value(self, x: Fraction) -> Fraction:
        """Exact value of a piecewise-linear set."""
        vs = self.vertices()
        if x <= vs[0][0] or x >= vs[-1][0]:
            return Fraction(0)
        for (xa, ya), (xb, yb) in zip(vs, vs[1:]):
            if xa <= x <= xb:
                return ya + (yb - ya) * (x - xa) / (xb - xa)
        raise AssertionError("unreachable")

    def expr(self, x: sp.Expr) -> sp.Expr:
        """The membership as a sympy expression (what the firmware evaluates)."""
        c, w, t = _q(self.centre), _q(self.width), _q(self.top)
        if self.shape == "triangular":
            return sp.Max(0, 1 - sp.Abs(x - c) / w)
        if self.shape == "trapezoidal":
            return sp.Min(1, sp.Max(0, (w - sp.Abs(x - c)) / (w - t)))
        return sp.exp(-((x - c) ** 2) / (2 * w**2))


@dataclass(frozen=True)
class Layout:
    shape: str
    inputs: tuple[FuzzySet, ...]
    outputs: tuple[FuzzySet, ...]
    rule_map: tuple[int, ...]
    clipping: str
    aggregation: str
    support: tuple[Fraction, Fraction]
    bound: float = 0.01      # approximation bound (Gaussian min/max only)

    @property
    def piecewise_linear(self) -> bool:
        return self.shape in ("triangular", "trapezoidal")


def layout_from_config(comp) -> Layout:
    """The Layout of a controller_config.Compensator (already validated)."""
    tops_in = comp.input_tops if comp.shape == "trapezoidal" else (0.0,) * comp.sets
    tops_out = comp.output_tops if comp.shape == "trapezoidal" else (0.0,) * comp.output_sets
    ins = tuple(FuzzySet(comp.shape, _exact(c), _exact(w), _exact(t))
                for c, w, t in zip(comp.input_centres, comp.input_widths, tops_in))
    outs = tuple(FuzzySet(comp.shape, _exact(c), _exact(w), _exact(t))
                 for c, w, t in zip(comp.output_centres, comp.output_widths, tops_out))
    lo, hi = comp.output_support
    return Layout(comp.shape, ins, outs, tuple(comp.rule_map), comp.clipping, comp.aggregation,
                  (_exact(lo), _exact(hi)), float(comp.approximation_bound))


def paper_layout() -> Layout:
    """Figure 6: 7 triangles at -1, -2/3, ..., 1, half-width 1/3, on k and u_fs; l -> 8 - l."""
    cs = [Fraction(-1) + Fraction(j, 3) for j in range(7)]
    third = Fraction(1, 3)
    sets = tuple(FuzzySet("triangular", c, third) for c in cs)
    return Layout("triangular", sets, sets, tuple(6 - j for j in range(7)), "min", "max",
                  (Fraction(-4, 3), Fraction(4, 3)))


def is_paper(layout: Layout) -> bool:
    p = paper_layout()
    return (layout.shape, layout.inputs, layout.outputs, layout.rule_map, layout.clipping, layout.aggregation,
            layout.support) == (p.shape, p.inputs, p.outputs, p.rule_map, p.clipping, p.aggregation, p.support)


def kind(layout: Layout) -> str:
    """'paper', 'exact-piecewise' (rational in k), 'exact-sum' (product/sum) or 'approximation'."""
    if is_paper(layout):
        return "paper"
    if layout.clipping == "product":
        return "exact-sum"
    if layout.piecewise_linear:
        return "exact-piecewise"
    return "approximation"


def _q(v: Fraction) -> sp.Rational:
    return sp.Rational(v.numerator, v.denominator)


def _as_fraction(e: sp.Expr) -> Fraction:
    r = sp.Rational(e)
    return Fraction(int(r.p), int(r.q))


# --------------------------------------------------------------------------- exact, piecewise linear


def _input_breakpoints(layout: Layout) -> list[Fraction]:
    pts = {Fraction(-1), Fraction(1)}
    for s in layout.inputs:
        pts.update(x for x, _ in s.vertices() if -1 < x < 1)
    return sorted(pts)


# A linear form c0 + ck k + cu u (exact rationals): an input degree on a k-interval, a clip
# level, an edge of an output set. A u-breakpoint is u = c0 + ck k, the pair (c0, ck). A
# polynomial in k is its coefficients, lowest first. The derivation is exact rational
# arithmetic on these; sympy only shapes the result.
Lin = tuple[Fraction, Fraction, Fraction]
_ZERO = Fraction(0)


def _degrees_on(layout: Layout, k_lo: Fraction, k_hi: Fraction) -> list[Lin]:
    """Each input degree on [k_lo, k_hi], linear in k there (no vertex inside)."""
    out = []
    for s in layout.inputs:
        a, b = s.value(k_lo), s.value(k_hi)
        slope = (b - a) / (k_hi - k_lo)
        out.append((a - slope * k_lo, slope, _ZERO))
    return out


def _aggregated_exact(layout: Layout, k: Fraction, u: Fraction) -> Fraction:
    best = Fraction(0)
    for l, s in enumerate(layout.inputs):
        best = max(best, min(s.value(k), layout.outputs[layout.rule_map[l]].value(u)))
    return best


def _atoms(layout: Layout, degrees: list[Lin]) -> list[Lin]:
    """The linear pieces F(u) can take on a k-interval: 0, a clip level, an edge of a fired set."""
    atoms: list[Lin] = [(_ZERO, _ZERO, _ZERO)]
    for l, deg in enumerate(degrees):
        if deg == (_ZERO, _ZERO, _ZERO):
            continue
        atoms.append(deg)
        vs = layout.outputs[layout.rule_map[l]].vertices()
        for (xa, ya), (xb, yb) in zip(vs, vs[1:]):
            if ya != yb:
                m = (yb - ya) / (xb - xa)
                atoms.append((ya - m * xa, _ZERO, m))
        atoms.append((Fraction(1), _ZERO, _ZERO))
    uniq: list[Lin] = []
    for a in atoms:
        if a not in uniq:
            uniq.append(a)
    return uniq


def _poly_add(a: list, b: list) -> list:
    n = max(len(a), len(b))
    return [(a[i] if i < len(a) else _ZERO) + (b[i] if i < len(b) else _ZERO) for i in range(n)]


def _poly_mul(a: list, b: list) -> list:
    out = [_ZERO] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] += x * y
    return out


def _poly_scale(a: list, c: Fraction) -> list:
    return [c * x for x in a]


def _poly_expr(a: list) -> sp.Expr:
    return sp.Add(*(_q(c) * k_sym**i for i, c in enumerate(a) if c != 0))


def _piece_integrals(active: Lin, ea: tuple, eb: tuple) -> tuple[list, list]:
    """(int u F du, int F du) from u = ea(k) to eb(k) with F = active, as polynomials in k."""
    alpha, beta = [active[0], active[1]], active[2]
    a, b = [ea[0], ea[1]], [eb[0], eb[1]]
    a2, b2 = _poly_mul(a, a), _poly_mul(b, b)
    d1 = _poly_add(b, _poly_scale(a, Fraction(-1)))
    d2 = _poly_add(b2, _poly_scale(a2, Fraction(-1)))
    d3 = _poly_add(_poly_mul(b2, b), _poly_scale(_poly_mul(a2, a), Fraction(-1)))
    area = _poly_add(_poly_mul(alpha, d1), _poly_scale(d2, beta / 2))
    moment = _poly_add(_poly_scale(_poly_mul(alpha, d2), Fraction(1, 2)), _poly_scale(d3, beta / 3))
    return moment, area


def _centroid_on(layout: Layout, degrees: list[Lin], k_lo: Fraction, k_hi: Fraction):
    """Exact centroid as rational functions of k on [k_lo, k_hi]: split wherever the order of
    the u-breakpoints changes, then integrate each linear piece of F(u). Each piece:
    (k_a, k_b, numerator, denominator), polynomials in k."""
    lo, hi = layout.support
    atoms = _atoms(layout, degrees)
    cands: list[tuple[Fraction, Fraction]] = [(lo, _ZERO), (hi, _ZERO)]
    for a, b in combinations(atoms, 2):
        d0, dk, du = a[0] - b[0], a[1] - b[1], a[2] - b[2]
        if du != 0:
            cands.append((-d0 / du, -dk / du))
    uniq: list[tuple[Fraction, Fraction]] = []
    for c in cands:
        if c not in uniq:
            uniq.append(c)
    cands = uniq
    cuts = {k_lo, k_hi}
    for a, b in combinations(cands, 2):
        d0, dk = a[0] - b[0], a[1] - b[1]
        if dk != 0:
            kk = -d0 / dk
            if k_lo < kk < k_hi:
                cuts.add(kk)
    cuts_sorted = sorted(cuts)
    pieces = []
    for ka, kb in zip(cuts_sorted, cuts_sorted[1:]):
        km = (ka + kb) / 2
        pts = sorted({c[0] + c[1] * km: c for c in cands}.items())
        pts = [(v, e) for v, e in pts if lo <= v <= hi]
        num: list = [_ZERO]
        den: list = [_ZERO]
        for (va, ea), (vb, eb) in zip(pts, pts[1:]):
            if vb == va:
                continue
            probes = [va + (vb - va) / 3, va + 2 * (vb - va) / 3]
            want = [_aggregated_exact(layout, km, p) for p in probes]
            active = None
            for atom in atoms:
                if all(atom[0] + atom[1] * km + atom[2] * p == w for p, w in zip(probes, want)):
                    active = atom
                    break
            if active is None:  # pragma: no cover - the atom set would be incomplete
                raise AssertionError("no linear piece matches F(u)")
            moment, area = _piece_integrals(active, ea, eb)
            num = _poly_add(num, moment)
            den = _poly_add(den, area)
        pieces.append((ka, kb, num, den))
    return pieces


def _same_ratio(n1: list, d1: list, n2: list, d2: list) -> bool:
    diff = _poly_add(_poly_mul(n1, d2), _poly_scale(_poly_mul(n2, d1), Fraction(-1)))
    return all(c == 0 for c in diff)


@lru_cache(maxsize=16)
def derive_pl_pieces(layout: Layout) -> tuple[tuple[sp.Rational, sp.Rational, sp.Expr], ...]:
    """u_fs on each k-interval of [-1, 1] as an exact rational function of k (piecewise-linear
    sets, min clipping, max aggregation); neighbouring intervals with one function merged."""
    if not layout.piecewise_linear or (layout.clipping, layout.aggregation) != ("min", "max"):
        raise ValueError("derive_pl_pieces takes piecewise-linear sets with min/max")
    bps = _input_breakpoints(layout)
    out: list[tuple[Fraction, Fraction, list, list]] = []
    for k_lo, k_hi in zip(bps, bps[1:]):
        for a, b, num, den in _centroid_on(layout, _degrees_on(layout, k_lo, k_hi), k_lo, k_hi):
            if out and out[-1][1] == a and _same_ratio(out[-1][2], out[-1][3], num, den):
                out[-1] = (out[-1][0], b, out[-1][2], out[-1][3])
            else:
                out.append((a, b, num, den))
    return tuple((_q(a), _q(b), sp.factor(sp.cancel(_poly_expr(num) / _poly_expr(den)))) for a, b, num, den in out)


# --------------------------------------------------------------------------- exact, product / sum


@lru_cache(maxsize=32)
def output_area_moment(s: FuzzySet, support: tuple[Fraction, Fraction]) -> tuple[sp.Expr, sp.Expr]:
    """(A, M) = (int_U f du, int_U u f du) of one output set over the support, exactly (sympy
    integrates the membership; a Gaussian gives erf terms)."""
    a, b = _q(support[0]), _q(support[1])
    u = sp.Symbol("u", real=True)
    if s.shape == "gaussian":
        f = s.expr(u)
        area = sp.integrate(f, (u, a, b))
        return area, sp.integrate((u - _q(s.centre)) * f, (u, a, b)) + _q(s.centre) * area
    area = sp.Integer(0)
    moment = sp.Integer(0)
    vs = s.vertices()
    for (xa, ya), (xb, yb) in zip(vs, vs[1:]):
        lo, hi = max(_q(xa), a), min(_q(xb), b)
        if lo >= hi:
            continue
        line = _q(ya) + _q((yb - ya) / (xb - xa)) * (u - _q(xa))
        area += sp.integrate(line, (u, lo, hi))
        moment += sp.integrate(u * line, (u, lo, hi))
    return area, moment


def sum_form(layout: Layout, k: sp.Expr) -> tuple[list[sp.Expr], sp.Expr, sp.Expr]:
    """(degrees, numerator, denominator) of u_fs = sum d_l M_{r(l)} / sum d_l A_{r(l)} as
    expressions in the saturated k (product clipping, sum aggregation)."""
    degrees = [s.expr(k) for s in layout.inputs]
    num = sp.Integer(0)
    den = sp.Integer(0)
    for l, d in enumerate(degrees):
        area, moment = output_area_moment(layout.outputs[layout.rule_map[l]], layout.support)
        num += d * moment
        den += d * area
    return degrees, num, den


# --------------------------------------------------------------------------- Gaussian min / max


def _gaussian_integrals():
    """int_a^b g du and int_a^b u g du of g = exp(-(u - o)^2 / (2 s^2)), derived by sympy (erf
    terms), as math functions of (a, b, o, s)."""
    a, b, o = sp.symbols("a b o", real=True)
    s = sp.Symbol("s", positive=True)
    u = sp.Symbol("u", real=True)
    g = sp.exp(-((u - o) ** 2) / (2 * s**2))
    area = sp.integrate(g, (u, a, b))
    # u g = (u - o) g + o g: sympy integrates the first part in closed form on its own.
    moment = sp.integrate((u - o) * g, (u, a, b)) + o * area
    return sp.lambdify((a, b, o, s), area, "math"), sp.lambdify((a, b, o, s), moment, "math")


_GAUSS = None


def _gauss():
    global _GAUSS
    if _GAUSS is None:
        _GAUSS = _gaussian_integrals()
    return _GAUSS


def gaussian_degrees(layout: Layout, k: float) -> list[float]:
    kk = min(1.0, max(-1.0, k))
    return [math.exp(-((kk - float(s.centre)) ** 2) / (2 * float(s.width) ** 2)) for s in layout.inputs]


def _level_crossings(d: float, o: float, s: float) -> list[float]:
    if d <= 0.0:            # an underflowed degree: its plateau is empty
        return []
    if d >= 1.0:
        return [o]
    r = s * math.sqrt(-2.0 * math.log(d))
    return [o - r, o + r]


def _gauss_crossings(o1: float, s1: float, o2: float, s2: float) -> list[float]:
    """u where two unit Gaussians are equal: (u - o1)^2 / s1^2 = (u - o2)^2 / s2^2."""
    if s1 == s2:
        return [] if o1 == o2 else [(o1 + o2) / 2]
    # (u - o1) / s1 = +-(u - o2) / s2, two linear equations.
    out = []
    for sign in (1.0, -1.0):
        den = 1 / s1 - sign / s2
        if den != 0:
            out.append((o1 / s1 - sign * o2 / s2) / den)
    return out


def gaussian_centroid(layout: Layout, k: float) -> tuple[float, float, float]:
    """(u_fs, N, D) of eq 44 at one k for Gaussian sets with min clipping and max aggregation,
    integrated region by region: between consecutive breakpoints (plateau ends, crossings of
    the clipped sets) F is either one plateau d_l or one Gaussian, whose integrals are closed
    forms (erf)."""
    area_fn, moment_fn = _gauss()
    degs = gaussian_degrees(layout, k)
    terms = [(d, float(layout.outputs[r].centre), float(layout.outputs[r].width))
             for d, r in zip(degs, layout.rule_map)]
    lo, hi = float(layout.support[0]), float(layout.support[1])
    pts = {lo, hi}
    for i, (d, o, s) in enumerate(terms):
        pts.update(_level_crossings(d, o, s))
        for j, (d2, o2, s2) in enumerate(terms):
            if j == i:
                continue
            pts.update(_level_crossings(d, o2, s2))
            if j > i:
                pts.update(_gauss_crossings(o, s, o2, s2))
    xs = sorted(p for p in pts if lo <= p <= hi and math.isfinite(p))
    num = 0.0
    den = 0.0
    for a, b in zip(xs, xs[1:]):
        if b <= a:
            continue
        m = 0.5 * (a + b)
        best, piece = -1.0, None
        for d, o, s in terms:
            g = math.exp(-((m - o) ** 2) / (2 * s * s))
            v = min(d, g)
            if v > best:
                best, piece = v, (("level", d) if d <= g else ("gauss", o, s))
        if piece[0] == "level":
            den += piece[1] * (b - a)
            num += piece[1] * (b * b - a * a) / 2
        else:
            den += area_fn(a, b, piece[1], piece[2])
            num += moment_fn(a, b, piece[1], piece[2])
    return num / den, num, den


def _max_slope_on(s: FuzzySet, ka: float, kb: float) -> float:
    """max |d'(k)| over [ka, kb] of a Gaussian input set: |x| e^{-x^2/2s^2} / s^2 with x = k - c
    rises up to |x| = s and falls beyond."""
    c, w = float(s.centre), float(s.width)
    xs = [ka - c, kb - c] + [x for x in (-w, w) if ka - c < x < kb - c]
    return max(abs(x) * math.exp(-x * x / (2 * w * w)) / (w * w) for x in xs)


def _min_degree_on(s: FuzzySet, ka: float, kb: float) -> float:
    c, w = float(s.centre), float(s.width)
    x = max(abs(ka - c), abs(kb - c))
    return math.exp(-x * x / (2 * w * w))


def interpolation_bound(layout: Layout, ka: float, kb: float, va: float, vb: float, da: float, db: float) -> float:
    """A proven bound of |u_fs(k) - p(k)| on [ka, kb] for p the linear interpolant of the
    values va, vb of u_fs at ka, kb (D = da, db there); Gaussian sets, min clipping, max
    aggregation.

    u_fs is Lipschitz: F(u; k) is a max of mins of Lipschitz functions, and where F equals the
    plateau d_l(k) its k-derivative is d_l'(k), elsewhere 0, so (almost everywhere)
        du_fs/dk = int_U (u - u_fs) dF/dk du / D,  |du_fs/dk| <= L = sum_l S_l J_l / D_min,
    with S_l = max |d_l'| on the interval and J_l = max over the centroids c possible there of
    int_{I_l} |u - c| du, I_l = U intersected with {f_{r(l)} >= min d_l} = [o - r, o + r],
    r = s sqrt(-2 ln min d_l) (the plateau of rule l lies there). D is Lipschitz with constant
    L_D = sum_l S_l |I_l|, so D >= D_min = min(da, db) - L_D (kb - ka) / 2 there. The possible
    centroids: first all of U (L_0), then [min(va, vb) - L_i h / 2, max(va, vb) + L_i h / 2],
    which each L_i proves, giving L_{i+1} <= L_i (three rounds). The interpolation error of
    an L-Lipschitz function is 2 L theta (1 - theta) h <= L h / 2, h = kb - ka."""
    lo, hi = float(layout.support[0]), float(layout.support[1])
    h = kb - ka
    rules = []
    length_sum = 0.0
    for s, r_idx in zip(layout.inputs, layout.rule_map):
        out = layout.outputs[r_idx]
        o, w = float(out.centre), float(out.width)
        sl = _max_slope_on(s, ka, kb)
        dmin = _min_degree_on(s, ka, kb)
        r = (w * math.sqrt(-2.0 * math.log(dmin)) if dmin > 0.0 else math.inf) if dmin < 1.0 else 0.0
        a, b = max(lo, o - r), min(hi, o + r)
        if b <= a:
            continue
        rules.append((sl, a, b))
        length_sum += sl * (b - a)
    d_min = min(da, db) - length_sum * h / 2
    if d_min <= 0:
        return math.inf

    def spread(a: float, b: float, c: float) -> float:    # int_a^b |u - c| du
        if c <= a:
            return (b - a) * ((a + b) / 2 - c)
        if c >= b:
            return (b - a) * (c - (a + b) / 2)
        return ((c - a) ** 2 + (b - c) ** 2) / 2

    c_lo, c_hi = lo, hi
    lip = math.inf
    for _ in range(3):
        # int |u - c| over I_l is convex in c: its max over [c_lo, c_hi] is at an end.
        total = sum(sl * max(spread(a, b, c_lo), spread(a, b, c_hi)) for sl, a, b in rules)
        lip = min(lip, total / d_min)
        c_lo = max(lo, min(va, vb) - lip * h / 2)
        c_hi = min(hi, max(va, vb) + lip * h / 2)
    return lip * h / 2


@dataclass(frozen=True)
class Approximation:
    knots: tuple[float, ...]
    values: tuple[float, ...]
    bounds: tuple[float, ...]     # proven bound per interval

    @property
    def bound(self) -> float:
        return max(self.bounds)


MAX_INTERVALS = 256   # the C of a deeper search tree is slow to format (clang-format)


@lru_cache(maxsize=8)
def approximate(layout: Layout) -> Approximation:
    """Knots on [-1, 1], bisected until every interval's proven bound is below layout.bound
    (at most MAX_INTERVALS intervals: a layout needing more is refused)."""
    def at(k):
        v, _, d = gaussian_centroid(layout, k)
        return (k, v, d)
    pts = [at(-1.0 + 2.0 * i / 32) for i in range(33)]
    while True:
        out = [pts[0]]
        bounds = []
        split = False
        for a, b in zip(pts, pts[1:]):
            e = interpolation_bound(layout, a[0], b[0], a[1], b[1], a[2], b[2])
            if e > layout.bound:
                out.append(at(0.5 * (a[0] + b[0])))
                split = True
            else:
                bounds.append(e)
            out.append(b)
        pts = out
        if len(pts) - 1 > MAX_INTERVALS:
            raise ConfigError(f"got {layout.bound!r}; expected a bound this layout meets with at most "
                              f"{MAX_INTERVALS} linear pieces (raise it, or widen the sets)",
                              key="controller.stfsmc.compensator.approximation_bound")
        if not split:
            return Approximation(tuple(p[0] for p in pts), tuple(p[1] for p in pts), tuple(bounds))


def _tree(knots, values, lo: int, hi: int, k: sp.Expr) -> sp.Expr:
    """Binary search over the intervals [lo, hi) as nested Piecewise: log2(n) comparisons."""
    if hi - lo == 1:
        ka, kb = knots[lo], knots[lo + 1]
        va, vb = values[lo], values[lo + 1]
        slope = (vb - va) / (kb - ka)
        return sp.Float(va, 17) + sp.Float(slope, 17) * (k - sp.Float(ka, 17))
    mid = (lo + hi) // 2
    return sp.Piecewise((_tree(knots, values, lo, mid, k), k < sp.Float(knots[mid], 17)),
                        (_tree(knots, values, mid, hi, k), True))


# --------------------------------------------------------------------------- the firmware's steps


def _pieces_tree(pieces, lo: int, hi: int, k: sp.Expr) -> sp.Expr:
    if hi - lo == 1:
        return pieces[lo][2].subs(k_sym, k)
    mid = (lo + hi) // 2
    return sp.Piecewise((_pieces_tree(pieces, lo, mid, k), k < pieces[mid][0]),
                        (_pieces_tree(pieces, mid, hi, k), True))


def ufs_steps(layout: Layout, k: sp.Expr, u_out: sp.Symbol) -> tuple[tuple[tuple[sp.Symbol, sp.Expr], ...], str]:
    """The assignments computing u_fs from k for a non-paper layout, and a one-line account."""
    k_sat = sp.Symbol("k_sat", real=True)
    sat = (k_sat, sp.Min(1, sp.Max(-1, k)))
    what = kind(layout)
    if what == "exact-piecewise":
        pieces = derive_pl_pieces(layout)
        return ((sat, (u_out, _pieces_tree(pieces, 0, len(pieces), k_sat))),
                f"exact: {len(pieces)} rational pieces of eq 44 integrated region by region")
    if what == "exact-sum":
        # u_fs = sum d_l M_{r(l)} / sum d_l A_{r(l)} (sum_form), each degree a named step.
        ds = [sp.Symbol(f"d_{l}", real=True) for l in range(len(layout.inputs))]
        steps = [sat] + [(dsym, s.expr(k_sat)) for dsym, s in zip(ds, layout.inputs)]
        consts = [output_area_moment(layout.outputs[r], layout.support) for r in layout.rule_map]
        num_s, den_s = sp.Symbol("N_fs", real=True), sp.Symbol("D_fs", real=True)
        num_e = sp.Add(*[dsym * sp.Float(sp.N(m, 30), 17) for dsym, (_, m) in zip(ds, consts)])
        den_e = sp.Add(*[dsym * sp.Float(sp.N(a, 30), 17) for dsym, (a, _) in zip(ds, consts)])
        steps += [(num_s, num_e), (den_s, den_e), (u_out, num_s / den_s)]
        return tuple(steps), "exact: product clipping, sum aggregation, sum d_l M_l / sum d_l A_l"
    if what == "approximation":
        ap = approximate(layout)
        n = len(ap.knots) - 1
        return ((sat, (u_out, _tree(ap.knots, ap.values, 0, n, k_sat))),
                f"piecewise-linear approximation, {n} intervals, proven error bound {ap.bound:.3g}")
    raise ValueError(f"no steps for the {what} layout")
