"""The STFSMC table's cell lookup (tpmgen.symbolic.fuzzy.third_index_and_offset) against its
definition typed here: k saturated to [-1, 1], s = 3 (k + 1), j = min(floor(s), 5), t = s - j
(the point j + t = s of the table, t in [0, 1]);
inside and outside [-1, 1] (a |k| > 1 saturates to the table's end cells)."""

from __future__ import annotations

import math

import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from tpmgen.symbolic.fuzzy import k_sym, third_index_and_offset

J, T = third_index_and_offset(k_sym)
F = sp.lambdify(k_sym, (J, T), "math")


@pytest.mark.oracle("eq 45-46", "f:stfsmc_ufs", by="numpy transcription (the table's cell and offset)")
@settings(max_examples=80, deadline=None, derandomize=True)
@given(k=st.floats(-3.0, 3.0, allow_nan=False))
def test_cell_and_offset_of_k(k):
    s = 3 * (min(1.0, max(-1.0, k)) + 1)
    j = min(math.floor(s), 5)
    got_j, got_t = F(k)
    # the same point of the table; at a cell boundary either neighbour (sympy prints
    # floor(3 m + 3) as floor(3 m) + 3, which rounds differently for m just below 0)
    assert float(got_j) + float(got_t) == pytest.approx(s, abs=1e-12)
    assert 0 <= got_j <= 5 and 0.0 <= got_t <= 1.0
    assert int(got_j) == j or (int(got_j) == j - 1 and float(got_t) == pytest.approx(1.0, abs=1e-12))


def test_the_ends_saturate():
    assert tuple(map(float, F(1.0))) == (5.0, 1.0) == tuple(map(float, F(2.5)))
    assert tuple(map(float, F(-1.0))) == (0.0, 0.0) == tuple(map(float, F(-7.0)))
