"""Feedback linearization (eq 25-30): derived F, G vs the printed equations and vs finite
differences of the plant; Assumption 3's bounds over the envelope."""

import functools

import numpy as np
import pytest
import sympy as sp

from tpmgen.reference.pneumatics import pneumatics
from tpmgen.symbolic import linearization as sl
from tpmgen.symbolic import pneumatics as pn


@pytest.fixture(scope="module")
def model(rig):
    return pneumatics(rig)


@functools.lru_cache(maxsize=4)
def _rate(rig, branch):
    """Numpy G' = dG/dt(x, u) of one branch (xreplace: subs is slow on the Piecewise flows)."""
    values = {k: sp.Float(v, 17) for k, v in pn.constants(rig).items()}
    return sp.lambdify((*pn.STATE, pn.u), sl.G_rate(branch).xreplace(values), "numpy")


@pytest.mark.oracle("eq 25-30", by="sympy: Lie derivatives equal the printed eq 29-30")
@pytest.mark.parametrize("branch", [True, False])
def test_derived_F_G_equal_eq_29_30(branch):
    lin = sl.linearize(branch, opaque_flows=True)
    assert lin.relative_degree == 3
    assert sp.simplify(lin.F - sl.printed_F()) == 0
    assert sp.simplify(lin.G - sl.printed_G()) == 0


@pytest.mark.oracle("eq 25-28", by="sympy")
def test_relative_degree_three():
    m = pn.actuator(True, opaque_flows=True)
    h = pn.x1
    Lf = sl.lie(m.f, h)
    assert sl.lie(m.g, h) == 0 and sp.simplify(sl.lie(m.g, Lf)) == 0
    assert sp.simplify(sl.lie(m.g, sl.lie(m.f, Lf))) != 0


def test_coulomb_adds_kf_kc_sgn_over_m2():
    sgn = sp.Symbol("sgn_x2")
    diff = sl.linearize(True, coulomb=True).F - sl.linearize(True).F
    assert sp.simplify(diff - pn.K_f * pn.K_c * sgn / pn.M**2) == 0


def _states(rig, n, seed):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.05, 2.0, n) * rng.choice([-1.0, 1.0], n)
    X = np.column_stack([rng.uniform(0.0, rig.geometry.stroke_m, n), v,
                         rng.uniform(1.2e5, 5.8e5, n), rng.uniform(1.2e5, 5.8e5, n)])
    u = rng.uniform(0.05, 1.0, n) * rng.choice([-1.0, 1.0], n)
    return X, u


@pytest.mark.oracle("eq 28-30", "b:rpa_FG_expr", by="finite differences of the transcribed plant")
def test_F_G_agree_with_finite_differences_of_the_plant(rig, model):
    """y''' = d/dt x2' along the plant's flow, by a central difference in time, at 4000 states;
    the plant keeps Coulomb friction, so F gains K_f K_c sgn(x2) / M^2 (derived above)."""
    X, u = _states(rig, 4000, seed=21)
    h = 1e-7
    xdot = model.rpa_deriv(X, u)
    ahead = model.rpa_deriv(X + h * xdot, u)[:, 1]
    behind = model.rpa_deriv(X - h * xdot, u)[:, 1]
    jerk = (ahead - behind) / (2 * h)
    F, G = model.rpa_FG(X, u)
    p = rig.pneumatics
    coulomb = p.viscous_friction_n_s_per_m * p.coulomb_friction_n * np.sign(X[:, 1]) / p.moving_mass_kg**2
    predicted = F + G * u + coulomb
    scale = np.abs(F) + np.abs(G * u) + np.abs(coulomb)
    err = np.max(np.abs(jerk - predicted) / scale)
    assert err < 1e-6, err


def test_G_positive_on_both_branches(rig, model):
    X, _ = _states(rig, 20000, seed=22)
    for u in (1.0, -1.0):
        _, G = model.rpa_FG(X, np.full(len(X), u))
        assert np.all(G > 0)


def test_G_rate_matches_finite_differences(rig, model):
    X, u = _states(rig, 1000, seed=23)
    pos = u > 0
    h = 1e-7
    for branch, mask in ((True, pos), (False, ~pos)):
        rate = _rate(rig, branch)
        Xb, ub = X[mask], u[mask]
        xdot = model.rpa_deriv(Xb, ub) * np.array([1, 0, 1, 1])  # G does not depend on x2
        _, Ga = model.rpa_FG(Xb + h * xdot, ub)
        _, Gb = model.rpa_FG(Xb - h * xdot, ub)
        fd = (Ga - Gb) / (2 * h)
        want = rate(*Xb.T, ub)
        assert np.max(np.abs(fd - want) / (np.abs(want) + 1e3)) < 1e-5


@pytest.fixture(scope="module")
def bounds(rig):
    return sl.gain_bounds(rig)


def _envelope(rig, n, seed, bounds):
    p = rig.pneumatics
    lo = p.exhaust_pressure_pa + bounds.pressure_margin * (p.supply_pressure_pa - p.exhaust_pressure_pa)
    hi = p.supply_pressure_pa - bounds.pressure_margin * (p.supply_pressure_pa - p.exhaust_pressure_pa)
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(0.0, rig.geometry.stroke_m, n),
                         rng.uniform(-bounds.speed_max_m_per_s, bounds.speed_max_m_per_s, n),
                         rng.uniform(lo, hi, n), rng.uniform(lo, hi, n)])
    return X, lo, hi


def test_gain_bounds_hold_over_the_envelope(rig, model, bounds):
    X, lo, hi = _envelope(rig, 100000, seed=24, bounds=bounds)
    u = np.random.default_rng(25).uniform(-1.0, 1.0, len(X))
    _, G = model.rpa_FG(X, u)
    assert np.all(G >= bounds.M0) and np.all(G <= bounds.M1)
    for branch, mask in ((True, u >= 0), (False, u < 0)):
        rate = _rate(rig, branch)
        assert np.all(np.abs(rate(*X[mask].T, u[mask])) <= bounds.M2)


def test_gain_bounds_are_tight(rig, model, bounds):
    """The bounds are attained, not merely safe: M0 at the worst pressures with x1 scanned
    densely (the old 15-point grid gave M0 = 1783.66, above this true minimum), M1 and M2 at
    envelope corners."""
    p = rig.pneumatics
    _, lo, hi = _envelope(rig, 1, 0, bounds)
    x1 = np.linspace(0.0, rig.geometry.stroke_m, 200001)
    ones = np.ones_like(x1)
    best = np.inf
    for u, pa, pb in ((1.0, hi, lo), (-1.0, lo, hi)):
        _, G = model.rpa_FG(np.column_stack([x1, 0 * ones, pa * ones, pb * ones]), u * ones)
        best = min(best, G.min())
    assert bounds.M0 <= best <= bounds.M0 * (1 + 1e-9)
    corners = np.array([[0.0, 0.0, lo, hi], [rig.geometry.stroke_m, 0.0, hi, lo]])
    _, G = model.rpa_FG(corners, np.array([1.0, -1.0]))
    # M1 is the corner maximum widened by BOUND_WIDENING (1e-12 relative): compared with the
    # maximum itself, to rounding (against M1 at rel=1e-12 a G an ulp low would fail).
    assert G.max() <= bounds.M1
    assert G.max() == pytest.approx(bounds.M1 / (1 + sl.BOUND_WIDENING), rel=1e-14)
    rates = []
    for branch, us in ((True, (0.0, 1.0)), (False, (-1.0, 0.0))):
        rate = _rate(rig, branch)
        P = np.linspace(lo, hi, 201)
        A, B = np.meshgrid(P, P, indexing="ij")
        for end in (0.0, rig.geometry.stroke_m):
            for v in (-bounds.speed_max_m_per_s, bounds.speed_max_m_per_s):
                for uu in us:
                    rates.append(np.abs(rate(end, v, A, B, uu)).max())
    assert max(rates) == pytest.approx(bounds.M2, rel=1e-9)
    assert max(rates) <= bounds.M2
    print(f"M0 {bounds.M0:.6g} m/s^3, M1 {bounds.M1:.6g} m/s^3, M2 {bounds.M2:.6g} m/s^4 "
          f"(|x2| <= {bounds.speed_max_m_per_s} m/s, pressure margin {bounds.pressure_margin})")
    del p
