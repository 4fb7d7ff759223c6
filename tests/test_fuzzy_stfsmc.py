"""The STFSMC closed form u_fs(k) (eq 45-46) against eq 44 integrated numerically, against
scikit-fuzzy's centroid, and against eq 45-46 as printed and as corrected (sympy)."""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest
import skfuzzy
import sympy as sp
from scipy import integrate

from tpmgen.errors import InputError
from tpmgen.reference.fuzzy import stfsmc_ufs
from tpmgen.symbolic import fuzzy as sf

CENTRES = np.array([-1.0 + j / 3.0 for j in range(7)])
HALF = 1.0 / 3.0
SUPPORT = (-4.0 / 3.0, 4.0 / 3.0)
BREAKPOINTS = CENTRES            # input breakpoints of k (triangle feet and peaks coincide)


# ------------------------------------------------------------------ an independent eq 44


def input_degrees(k: float) -> np.ndarray:
    kk = min(1.0, max(-1.0, k))
    return np.maximum(0.0, 1.0 - np.abs(kk - CENTRES) / HALF)


def output_centre(rule: int) -> float:
    return CENTRES[6 - rule]      # rule l -> 8 - l (eq 43), 0-based


def aggregated(u: np.ndarray, k: float) -> np.ndarray:
    """F(u) of eq 44: max over rules of min(f_s^l(k), f_u^{8-l}(u))."""
    deg = input_degrees(k)
    out = np.zeros_like(u)
    for rule in range(7):
        tri = np.maximum(0.0, 1.0 - np.abs(u - output_centre(rule)) / HALF)
        out = np.maximum(out, np.minimum(deg[rule], tri))
    return out


def kinks(k: float) -> np.ndarray:
    """Every u where F(u) can bend: triangle feet and peaks, clip points of every level on
    every output triangle, and crossings of neighbouring edges."""
    deg = input_degrees(k)
    pts = [SUPPORT[0], SUPPORT[1]]
    for o in CENTRES:
        pts += [o - HALF, o, o + HALF, o + HALF / 2]
        for d in deg[deg > 0]:
            pts += [o - (1 - d) * HALF, o + (1 - d) * HALF]
    pts = np.array(pts)
    return np.unique(np.clip(pts, *SUPPORT))


def centroid_numeric(k: float) -> float:
    """eq 44 by Simpson's rule on each linear piece of F (exact for F and u F)."""
    x = kinks(k)
    a, b = x[:-1], x[1:]
    m = 0.5 * (a + b)
    fa, fm, fb = aggregated(a, k), aggregated(m, k), aggregated(b, k)
    w = (b - a) / 6.0
    area = np.sum(w * (fa + 4 * fm + fb))
    moment = np.sum(w * (a * fa + 4 * m * fm + b * fb))
    return moment / area


def centroid_quad(k: float) -> float:
    pts = kinks(k)[1:-1]
    num = integrate.quad(lambda u: u * aggregated(np.array([u]), k)[0], *SUPPORT, points=pts, limit=200,
                         epsabs=1e-14, epsrel=1e-13)[0]
    den = integrate.quad(lambda u: aggregated(np.array([u]), k)[0], *SUPPORT, points=pts, limit=200,
                         epsabs=1e-14, epsrel=1e-13)[0]
    return num / den


def dense_k_grid() -> np.ndarray:
    near = np.concatenate([BREAKPOINTS + d for d in (-1e-9, 0.0, 1e-9)])
    return np.unique(np.concatenate([np.linspace(-1.3, 1.3, 2601), near]))


# ------------------------------------------------------------------ numerical checks


def test_closed_form_equals_numerical_integration_of_eq44():
    ks = dense_k_grid()
    errs = np.array([abs(stfsmc_ufs(k) - centroid_numeric(k)) for k in ks])
    assert errs.max() <= 1e-12, ks[errs.argmax()]


@pytest.mark.oracle("eq 44-46", "f:stfsmc_ufs", by="scipy quadrature")
def test_closed_form_equals_adaptive_quadrature():
    for k in np.linspace(-1.1, 1.1, 23):
        assert abs(stfsmc_ufs(k) - centroid_quad(k)) <= 1e-12


@pytest.mark.oracle("eq 42-46", "f:stfsmc_ufs", by="scikit-fuzzy")
def test_closed_form_equals_scikit_fuzzy_centroid():
    for k in np.concatenate([np.linspace(-1.05, 1.05, 85), BREAKPOINTS + 1e-9, BREAKPOINTS - 1e-9]):
        grid = np.unique(np.concatenate([np.linspace(*SUPPORT, 801), kinks(k)]))
        kk = min(1.0, max(-1.0, k))
        agg = np.zeros_like(grid)
        for rule in range(7):
            in_set = skfuzzy.trimf(np.array([kk]), [CENTRES[rule] - HALF, CENTRES[rule], CENTRES[rule] + HALF])[0]
            o = output_centre(rule)
            out_set = skfuzzy.trimf(grid, [o - HALF, o, o + HALF])
            agg = np.fmax(agg, np.fmin(in_set, out_set))
        assert abs(skfuzzy.defuzz(grid, agg, "centroid") - stfsmc_ufs(k)) <= 1e-12


def test_saturation_continuity_and_odd_symmetry():
    assert stfsmc_ufs(-1.0) == 1.0 and stfsmc_ufs(1.0) == -1.0   # exact at the layer's edge
    for k in (-50.0, -1.0 - 1e-12, 1.0 + 1e-12, 3.0):
        assert stfsmc_ufs(k) == -np.sign(k)                      # u_fs = -sgn(S) for |S| >= Phi
    for b in BREAKPOINTS:
        left, right = stfsmc_ufs(b - 1e-12), stfsmc_ufs(b + 1e-12)
        assert abs(left - right) <= 1e-10                         # slope is bounded (~2)
    ks = dense_k_grid()
    vals = np.array([stfsmc_ufs(k) for k in ks])
    mirror = np.array([stfsmc_ufs(-k) for k in ks])
    assert np.max(np.abs(vals + mirror)) <= 1e-15
    assert np.all(np.diff(vals) <= 1e-15)                         # non-increasing in k


def test_bad_k_raises():
    for bad in (np.nan, np.inf, [0.1, 0.2], "x", True):
        with pytest.raises(InputError):
            stfsmc_ufs(bad)


# ------------------------------------------------------------------ symbolic checks


def test_derived_pieces_equal_eq45_46_as_corrected():
    derived = sf.derive_ufs_pieces()
    printed = sf.paper_pieces(corrected=True)
    assert len(derived) == len(printed) == 6
    for (a, b, e), (pa, pb, pe) in zip(derived, printed):
        assert (a, b) == (pa, pb)
        assert sp.cancel(e - pe) == 0


def test_eq46_first_case_as_printed_is_wrong():
    k = sf.k_sym
    printed = sf.paper_pieces(corrected=False)[3][2]       # the 0 <= k < 1/3 case
    derived = sf.derive_ufs_pieces()[3][2]
    assert sp.cancel(sp.nsimplify(printed) - derived) != 0
    # "-1.55^2 + 1.5k" breaks both continuity at k = 1/3 and odd symmetry.
    nxt = sf.paper_pieces(corrected=False)[4][2]
    assert abs(float(printed.subs(k, sp.Rational(1, 3)) - nxt.subs(k, sp.Rational(1, 3)))) > 1.0
    neg = sf.paper_pieces(corrected=False)[2][2]
    assert abs(float(printed.subs(k, sp.Rational(1, 6)) + neg.subs(k, -sp.Rational(1, 6)))) > 1.0
    # Corrected, the first case is continuous with its neighbours and odd.
    fixed = sf.paper_pieces(corrected=True)[3][2]
    assert sp.simplify(fixed.subs(k, sp.Rational(1, 3)) - nxt.subs(k, sp.Rational(1, 3))) == 0
    assert sp.simplify(fixed + neg.subs(k, -k)) == 0


def test_compact_and_firmware_forms_equal_the_derivation():
    t = sf.t_sym
    for j, (a, _, e) in enumerate(sf.derive_ufs_pieces()):
        on_piece = e.subs(sf.k_sym, a + t / 3)
        assert sp.simplify(on_piece - sf.ufs_compact_in_t(sp.Integer(j), t)) == 0
        assert sp.simplify(on_piece - sf.ufs_firmware_in_t(a + t / 3, t)) == 0
    # The compact denominator 6 (1 + t - t^2) stays in [6, 7.5] on [0, 1].
    den = 6 * (1 + t - t**2)
    assert sp.minimum(den, t, sp.Interval(0, 1)) == 6 and sp.maximum(den, t, sp.Interval(0, 1)) == sp.Rational(15, 2)


def test_piecewise_and_compact_agree_numerically():
    pw = sp.lambdify(sf.k_sym, sf.ufs_piecewise(), "numpy")
    compact = sp.lambdify(sf.k_sym, sf.ufs_compact(), "numpy")
    ks = dense_k_grid()
    assert np.max(np.abs(pw(ks) - compact(ks))) <= 1e-14
    assert np.max(np.abs(pw(ks) - np.array([stfsmc_ufs(k) for k in ks]))) <= 1e-14


def test_integrating_over_the_printed_range_does_not_give_eq45():
    # eq 44 prints the integral over [-1, 1]; that halves the end sets, and u_fs(-1) becomes
    # the centroid of the half triangle on [2/3, 1], 8/9 instead of eq 45's 1.
    layout = dataclasses.replace(sf.paper_layout(), support=(Fraction(-1), Fraction(1)))
    first = sf.derive_ufs_pieces(layout)[0]
    assert first[2].subs(sf.k_sym, -1) == sp.Rational(8, 9)
    assert sp.cancel(first[2] - sf.paper_pieces()[0][2]) != 0


def test_floor_small_is_floor_on_its_range():
    """The index of eq 44's third: floor_small is floor for numbers, in numpy and in C text,
    on [0, 6] including the integers and the doubles just below and above them."""
    from tpmgen.codegen.printer import DOUBLE, FLOAT, print_expr

    x = sp.Symbol("x")
    assert sf.floor_small(sp.Rational(17, 3)) == 5
    assert sf.floor_small(x).rewrite(sp.floor) == sp.floor(x)
    f = sp.lambdify(x, sf.floor_small(x), "numpy")
    grid = np.concatenate([np.linspace(0.0, 6.0, 6001), np.arange(7.0),
                           np.nextafter(np.arange(1.0, 7.0), 0.0), np.nextafter(np.arange(7.0), 7.0)])
    np.testing.assert_array_equal(f(grid), np.floor(grid))
    np.testing.assert_array_equal(np.trunc(grid), np.floor(grid))   # what the C cast computes
    assert print_expr(sf.floor_small(x), DOUBLE) == "((double)(int32_t)(x))"
    assert print_expr(sf.floor_small(x), FLOAT) == "((float)(int32_t)(x))"
