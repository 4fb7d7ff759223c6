"""The compensator's Gaussian and set-integral blocks (tpmgen/symbolic/compensator.py) against
independent oracles, without printing the layout's firmware steps (tests/test_compensator.py
does that, at minutes of CPU): a Gaussian set's expression against exp(-(x - c)^2 / (2 w^2))
typed here, an output set's area and first moment against scipy's quadrature of the
membership typed here, and eq 44's centroid for Gaussian sets with min clipping and max
aggregation against scipy's quadrature of max_l min(d_l, g_l(u))."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from tpmgen.controller_config import Compensator
from tpmgen.symbolic import compensator as cm

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True)
FRAC = st.fractions(min_value=Fraction(-3, 2), max_value=Fraction(3, 2), max_denominator=64)
WIDTH = st.fractions(min_value=Fraction(1, 8), max_value=Fraction(1), max_denominator=64)


def membership(shape, u, c, w, top=0.0):
    u = np.asarray(u, dtype=float)
    if shape == "triangular":
        return np.maximum(0.0, 1.0 - np.abs(u - c) / w)
    if shape == "trapezoidal":
        return np.clip((w - np.abs(u - c)) / (w - top), 0.0, 1.0)
    return np.exp(-((u - c) ** 2) / (2.0 * w * w))


@SETTINGS
@given(c=FRAC, w=WIDTH, x=st.floats(-2.0, 2.0))
def test_gaussian_set_expression_is_the_gaussian(c, w, x):
    s = cm.FuzzySet("gaussian", c, w)
    got = float(s.expr(sp.Float(x, 30)).evalf(30))
    want = math.exp(-((x - float(c)) ** 2) / (2.0 * float(w) ** 2))
    assert math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-300)


@SETTINGS
@given(shape=st.sampled_from(["gaussian", "triangular", "trapezoidal"]), c=FRAC, w=WIDTH,
       top_share=st.fractions(min_value=Fraction(0), max_value=Fraction(3, 4), max_denominator=8),
       a=st.fractions(min_value=Fraction(-2), max_value=Fraction(0), max_denominator=16),
       length=st.fractions(min_value=Fraction(1, 4), max_value=Fraction(3), max_denominator=16))
def test_output_set_area_and_moment_are_the_quadrature(shape, c, w, top_share, a, length):
    top = w * top_share if shape == "trapezoidal" else Fraction(0)
    s = cm.FuzzySet(shape, c, w, top)
    b = a + length
    area, moment = cm.output_area_moment(s, (a, b))
    cf, wf, tf = float(c), float(w), float(top)
    pts = [p for p in (cf - wf, cf - tf, cf, cf + tf, cf + wf) if float(a) < p < float(b)]
    kw = dict(points=pts or None, limit=200, epsabs=1e-13, epsrel=1e-12)
    want_area = integrate.quad(lambda u: float(membership(shape, u, cf, wf, tf)), float(a), float(b), **kw)[0]
    want_moment = integrate.quad(lambda u: u * float(membership(shape, u, cf, wf, tf)), float(a), float(b), **kw)[0]
    assert math.isclose(float(area), want_area, rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(float(moment), want_moment, rel_tol=1e-9, abs_tol=1e-12)


# Two Gaussian layouts: even sets (the crossings of equal widths) and uneven widths and
# centres (the two crossings of unequal widths), each with a reversed rule map.
EVEN = Compensator(
    sets=5, output_sets=5, shape="gaussian", input_centres=(-1.0, -0.5, 0.0, 0.5, 1.0), input_widths=(0.22,) * 5,
    output_centres=(-1.0, -0.5, 0.0, 0.5, 1.0), output_widths=(0.22,) * 5, rule_map=(4, 3, 2, 1, 0),
    output_support=(-1.5, 1.5), approximation_bound=0.01)
UNEVEN = Compensator(
    sets=4, output_sets=4, shape="gaussian", input_centres=(-1.0, -0.3, 0.4, 1.0), input_widths=(0.3, 0.2, 0.35, 0.25),
    output_centres=(-0.9, -0.2, 0.3, 1.1), output_widths=(0.25, 0.4, 0.15, 0.3), rule_map=(3, 2, 1, 0),
    output_support=(-1.4, 1.6), approximation_bound=0.01)
# Equal output widths at uneven centres: the one crossing of two equal Gaussians, midway, is
# no other breakpoint here (the even layout's symmetry makes every midpoint one), and wide
# inputs fire two neighbours above the outputs' crossing level, so the crossing shapes F.
EQUAL_UNEVEN = Compensator(
    sets=4, output_sets=4, shape="gaussian", input_centres=(-1.0, -0.35, 0.2, 0.9), input_widths=(0.6,) * 4,
    output_centres=(-1.0, -0.35, 0.2, 0.9), output_widths=(0.45,) * 4, rule_map=(3, 2, 1, 0),
    output_support=(-1.4, 1.4), approximation_bound=0.01)


def centroid_quad(comp: Compensator, k: float) -> float:
    kk = min(1.0, max(-1.0, k))
    d = [math.exp(-((kk - c) ** 2) / (2.0 * w * w)) for c, w in zip(comp.input_centres, comp.input_widths)]

    def agg(u):
        return max(min(d[l], math.exp(-((u - comp.output_centres[r]) ** 2) / (2.0 * comp.output_widths[r] ** 2)))
                   for l, r in enumerate(comp.rule_map))
    lo, hi = comp.output_support
    pts = sorted({p for c, w in zip(comp.output_centres, comp.output_widths) for p in (c - w, c, c + w) if lo < p < hi})
    kw = dict(points=pts, limit=400, epsabs=1e-13, epsrel=1e-12)
    return integrate.quad(lambda u: u * agg(u), lo, hi, **kw)[0] / integrate.quad(agg, lo, hi, **kw)[0]


def test_gaussian_centroid_is_the_quadrature_of_max_min():
    for comp in (EVEN, UNEVEN, EQUAL_UNEVEN):
        layout = cm.layout_from_config(comp)
        for k in np.linspace(-1.1, 1.1, 23):
            got = cm.gaussian_centroid(layout, float(k))[0]
            assert abs(got - centroid_quad(comp, float(k))) <= 1e-9, (comp.input_widths, k)
