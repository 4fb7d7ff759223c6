"""Exact Karnik-Mendel type reduction (eq 38-40) against pyit2fls, and eq 40 as printed."""

from __future__ import annotations

import numpy as np
import pytest
from pyit2fls import EIASC_algorithm, KM_algorithm

from tpmgen.errors import InputError
from tpmgen.reference.fuzzy import it2_reduce, karnik_mendel

N_CASES = 10_000


def random_case(rng: np.random.Generator, n: int):
    """Random rule bases with the awkward cases mixed in: all-zero lower memberships, rules
    that do not fire, lower == upper, and tied consequents."""
    m = int(rng.integers(1, 10))
    upper = rng.random(m)
    lower = upper * rng.random(m)
    if n % 5 == 0:
        lower[:] = 0.0
    if n % 7 == 0:
        off = rng.random(m) < 0.4
        upper[off] = 0.0
        lower[off] = 0.0
    if n % 3 == 0:
        same = rng.random(m) < 0.3
        lower[same] = upper[same]
    left = rng.normal(size=m)
    right = left + rng.random(m) * 0.5
    if n % 4 == 0:  # coarse grid: many ties among the consequents
        left = np.round(left, 1)
        right = left + np.round(rng.random(m), 1)
    return lower, upper, left, right


@pytest.mark.oracle("eq 38-40", by="pyit2fls KM and EIASC")
def test_exact_km_equals_pyit2fls_km_and_eiasc():
    rng = np.random.default_rng(20240601)
    worst_km = worst_eiasc = 0.0
    fired_cases = zero_lower_cases = 0
    for n in range(N_CASES):
        lower, upper, left, right = random_case(rng, n)
        intervals = np.column_stack([left, right, lower, upper])
        y_l, y_r = it2_reduce(lower, upper, np.column_stack([left, right]))
        km = KM_algorithm(intervals.copy())
        ei = EIASC_algorithm(intervals.copy())
        worst_km = max(worst_km, abs(km[0] - y_l), abs(km[1] - y_r))
        worst_eiasc = max(worst_eiasc, abs(ei[0] - y_l), abs(ei[1] - y_r))
        fired_cases += bool(np.any(upper > 0))
        zero_lower_cases += bool(np.all(lower == 0) and np.any(upper > 0))
    assert worst_km <= 1e-12
    assert worst_eiasc <= 1e-12
    assert zero_lower_cases > 1000 and fired_cases > 9000   # the awkward cases were exercised


def brute_force(lower, upper, values, left: bool) -> float:
    """Extreme centroid over every vertex of the weight box (the definition of y_l, y_r)."""
    m = len(values)
    best = None
    for mask in range(1 << m):
        w = np.array([upper[i] if mask >> i & 1 else lower[i] for i in range(m)])
        if w.sum() > 0:
            y = float(w @ values / w.sum())
            best = y if best is None else (min(best, y) if left else max(best, y))
    return best


@pytest.mark.oracle("eq 39", "eq 40", by="brute force over the weight vertices")
def test_equals_the_definition_on_small_rule_bases():
    rng = np.random.default_rng(7)
    for n in range(300):
        lower, upper, left, right = random_case(rng, n)
        if not np.any(upper > 0):
            continue
        y_l, y_r = it2_reduce(lower, upper, np.column_stack([left, right]))
        assert abs(y_l - brute_force(lower, upper, left, True)) <= 1e-12
        assert abs(y_r - brute_force(lower, upper, right, False)) <= 1e-12


def test_regressors_reproduce_the_end_points_in_rule_order():
    rng = np.random.default_rng(3)
    for n in range(500):
        lower, upper, left, right = random_case(rng, n)
        r = karnik_mendel(lower, upper, left, right)
        if not r.fired:
            assert r.y_l == r.y_r == 0.0 and not r.xi_l.any() and not r.xi_r.any()
            continue
        assert abs(r.xi_l @ left - r.y_l) <= 1e-12          # eq 39: y_l = alpha_l . xi_l
        assert abs(r.xi_r @ right - r.y_r) <= 1e-12         # eq 40: y_r = alpha_r . xi_r
        assert abs(r.xi_l.sum() - 1) <= 1e-12 and abs(r.xi_r.sum() - 1) <= 1e-12
        assert np.all(r.xi_l >= 0) and np.all(r.xi_r >= 0)


def printed_eq40(lower, upper, right):
    """eq 40 exactly as printed: upper memberships on the first R sorted rules, lower on
    the rest, and the R found by the usual KM fixed point (not the maximum)."""
    order = np.argsort(right, kind="stable")
    v, lo, up = right[order], lower[order], upper[order]
    ys = []
    for R in range(len(v) + 1):
        w = np.concatenate([up[:R], lo[R:]])
        if w.sum() > 0:
            ys.append(float(w @ v / w.sum()))
    return ys


def test_eq40_as_printed_is_wrong():
    # Two rules, consequents 0 and 1, both with membership interval [0.2, 1]. The right
    # end point of the type-reduced set is reached by weighting the larger consequent with
    # its upper membership: y_r = (0.2*0 + 1*1)/(0.2 + 1) = 5/6.
    lower = np.array([0.2, 0.2])
    upper = np.array([1.0, 1.0])
    right = np.array([0.0, 1.0])
    y_l, y_r = it2_reduce(lower, upper, np.column_stack([right, right]))
    assert y_r == pytest.approx(5 / 6, abs=1e-15)
    assert y_l == pytest.approx(1 / 6, abs=1e-15)
    # eq 40 as printed (upper for i <= R, lower for i > R) can only produce these values:
    printed = printed_eq40(lower, upper, right)
    # R = 0: lower everywhere -> 1/2; R = 1: (1*0 + 0.2*1)/1.2 = 1/6; R = 2: upper everywhere -> 1/2.
    assert sorted(printed) == pytest.approx([1 / 6, 0.5, 0.5])
    # Its largest value is 1/2, not the true y_r = 5/6; and what it gives at its switch
    # point (1/6) is the LEFT end point: the printed upper/lower assignment is reversed.
    assert max(printed) < y_r - 0.3
    assert min(printed) == pytest.approx(y_l, abs=1e-15)
    # pyit2fls agrees with the corrected form.
    km = KM_algorithm(np.array([[0.0, 0.0, 0.2, 1.0], [1.0, 1.0, 0.2, 1.0]]))
    assert km[1] == pytest.approx(5 / 6, abs=1e-12)


def test_nothing_fires_gives_the_safe_output():
    r = karnik_mendel(np.zeros(7), np.zeros(7), np.linspace(-1, 1, 7), np.linspace(-1, 1, 7) + 0.1)
    assert (r.y_l, r.y_r, r.fired) == (0.0, 0.0, False)
    assert not r.xi_l.any() and not r.xi_r.any()


def test_all_lower_zero_no_garbage():
    # Only the upper memberships carry weight: both ends are plain weighted averages of the
    # firing rules; nothing is divided by a zero denominator.
    upper = np.array([0.0, 0.5, 1.0, 0.0])
    r = karnik_mendel(np.zeros(4), upper, np.array([-1.0, 0.0, 1.0, 2.0]), np.array([-1.0, 0.0, 1.0, 2.0]))
    assert r.y_l == 0.0 and r.y_r == 1.0    # lower = 0 lets a single rule dominate each end
    assert np.isfinite(r.xi_l).all() and np.isfinite(r.xi_r).all()


def test_crisp_consequents_and_ties_are_deterministic():
    lower = np.array([0.1, 0.3, 0.3, 0.2])
    upper = np.array([0.5, 0.9, 0.9, 0.4])
    alpha = np.array([0.2, 0.2, -0.4, 0.2])
    a = it2_reduce(lower, upper, alpha)
    b = it2_reduce(lower, upper, np.column_stack([alpha, alpha]))
    assert a == b
    # Same values in a different rule order: same set, same result up to rounding.
    perm = [2, 0, 3, 1]
    c = it2_reduce(lower[perm], upper[perm], alpha[perm])
    assert c == pytest.approx(a, abs=1e-15)
    # Bit-identical on repetition.
    assert all(it2_reduce(lower, upper, alpha) == a for _ in range(5))


@pytest.mark.parametrize("bad", [
    dict(lower=[0.1, np.nan], upper=[1.0, 1.0], alpha=[0.0, 1.0]),
    dict(lower=[0.1, 0.2], upper=[1.0, 1.0, 1.0], alpha=[0.0, 1.0]),
    dict(lower=[0.1, 0.2], upper=[1.0, 1.0], alpha=[[0.0, 1.0, 2.0], [0.0, 1.0, 2.0]]),
    dict(lower=[0.5, 0.2], upper=[0.4, 1.0], alpha=[0.0, 1.0]),
    dict(lower=[-0.1, 0.2], upper=[0.4, 1.0], alpha=[0.0, 1.0]),
    dict(lower=[], upper=[], alpha=[]),
    dict(lower=[0.1, 0.2], upper=[1.0, 1.0], alpha=[0.0, np.inf]),
    dict(lower="abc", upper=[1.0, 1.0], alpha=[0.0, 1.0]),
])
def test_bad_input_raises_input_error(bad):
    with pytest.raises(InputError):
        it2_reduce(**bad)
