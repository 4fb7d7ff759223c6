"""The STFSMC compensator's fuzzy sets (tpmgen.symbolic.compensator.FuzzySet) against the
membership functions typed here from their definitions (docs/controller.md, the
compensator's sets): a triangle 1 - |x - c| / w on its support, a trapezoid 1 on its top
|x - c| <= t and (w - |x - c|) / (w - t) on its flanks, 0 outside. Both the exact value
(fractions, which derives the closed form u_fs) and the sympy expression the firmware
evaluates are checked, on random sets and points, the support's ends and the top's edges
included."""

from __future__ import annotations

from fractions import Fraction

import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from tpmgen.symbolic.compensator import FuzzySet

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)


def triangle(x, c, w):
    d = abs(x - c)
    return 1 - d / w if d < w else Fraction(0)


def trapezoid(x, c, w, t):
    d = abs(x - c)
    if d <= t:
        return Fraction(1)
    return (w - d) / (w - t) if d < w else Fraction(0)


frac = st.fractions(min_value=-2, max_value=2, max_denominator=64)
width = st.fractions(min_value=Fraction(1, 16), max_value=2, max_denominator=64)


@pytest.mark.oracle("eq 42", "f:stfsmc_ufs", by="exact transcription of the set definitions")
@SETTINGS
@given(c=frac, w=width, u=st.fractions(min_value=-1, max_value=1, max_denominator=64))
def test_triangle_value_and_expression(c, w, u):
    s = FuzzySet("triangular", c, w)
    x = c + u * w * Fraction(5, 4)          # inside and outside the support
    want = triangle(x, c, w)
    assert s.value(x) == want
    assert sp.nsimplify(s.expr(sp.Rational(x.numerator, x.denominator))) == sp.Rational(want.numerator,
                                                                                          want.denominator)
    # the support's ends and the peak exactly
    assert s.value(c - w) == 0 and s.value(c + w) == 0 and s.value(c) == 1


@pytest.mark.oracle("eq 42", "f:stfsmc_ufs", by="exact transcription of the set definitions")
@SETTINGS
@given(c=frac, w=width, top=st.fractions(min_value=0, max_value=Fraction(15, 16), max_denominator=64),
       u=st.fractions(min_value=-1, max_value=1, max_denominator=64))
def test_trapezoid_value_and_expression(c, w, top, u):
    t = top * w                               # 0 <= t < w
    s = FuzzySet("trapezoidal", c, w, t)
    x = c + u * w * Fraction(5, 4)
    want = trapezoid(x, c, w, t)
    assert s.value(x) == want
    assert sp.nsimplify(s.expr(sp.Rational(x.numerator, x.denominator))) == sp.Rational(want.numerator,
                                                                                          want.denominator)
    for edge in (c - t, c + t):
        assert s.value(edge) == 1
    for foot in (c - w, c + w):
        assert s.value(foot) == 0
    # the flanks: rising left of the top, falling right of it, symmetric about c
    mid = (w + t) / 2
    assert s.value(c - mid) == s.value(c + mid) == Fraction(1, 2)
