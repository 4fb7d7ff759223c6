"""The rodless actuator (eq 20-24): flow function, f-hat units, friction, valve, sanity."""

import math
import warnings

import numpy as np
import pytest
import sympy as sp
from scipy.optimize import fsolve
from sympy.physics import units as un

from tpmgen import rigreport
from tpmgen.errors import InputError
from tpmgen.reference.pneumatics import pneumatics
from tpmgen.symbolic import pneumatics as pn


@pytest.fixture(scope="module")
def model(rig):
    return pneumatics(rig)


def _params(rig):
    p, v = rig.pneumatics, rig.valve
    return dict(k=p.specific_heat_ratio, R=p.gas_constant_j_per_kg_k, Ts=p.supply_temperature_k,
                Tc=p.chamber_temperature_k, Cd=p.discharge_coefficient, w=v.full_open_area_m2,
                Ps=p.supply_pressure_pa, Pe=p.exhaust_pressure_pa, A=rig.piston_area_m2, M=p.moving_mass_kg,
                Kf=p.viscous_friction_n_s_per_m, Kc=p.coulomb_friction_n, Ks=p.static_friction_n,
                l=rig.geometry.stroke_m, dead=p.dead_length_m)


def _flow(pr, k):
    Cr = (2 / (k + 1)) ** (k / (k - 1))
    Ck = math.sqrt(2 / (k - 1) * ((k + 1) / 2) ** ((k + 1) / (k - 1)))
    inner = np.clip(pr ** (2 / k) - pr ** ((k + 1) / k), 0.0, None)
    return np.where(pr <= Cr, 1.0, np.where(pr < 1.0, Ck * np.sqrt(inner), 0.0))


def _eq20(rig, X, u):
    """eq 20-24 typed from the paper (with the documented corrections), in plain numpy."""
    c = _params(rig)
    k = c["k"]
    C0 = math.sqrt(k / c["R"] * (2 / (k + 1)) ** ((k + 1) / (k - 1)))
    x1, x2, pa, pb = X.T
    pos = u >= 0
    fa = np.where(pos, c["Ps"] * _flow(pa / c["Ps"], k) / math.sqrt(c["Ts"]),
                  pa * _flow(c["Pe"] / pa, k) / math.sqrt(c["Tc"]))               # eq 22
    fb = np.where(pos, pb * _flow(c["Pe"] / pb, k) / math.sqrt(c["Tc"]),
                  c["Ps"] * _flow(pb / c["Ps"], k) / math.sqrt(c["Ts"]))          # eq 23
    F = c["A"] * (pa - pb)
    stuck = (x2 == 0) & (np.abs(F) <= c["Ks"])
    breakaway = (x2 == 0) & ~stuck
    acc = np.where(stuck, 0.0, np.where(breakaway, (F - c["Kc"] * np.sign(F)) / c["M"],
                                        (-c["Kf"] * x2 - c["Kc"] * np.sign(x2) + F) / c["M"]))  # eq 24
    gain = c["R"] * c["Ts"] / c["A"] * c["Cd"] * C0 * c["w"]
    dpa = -k * (x2 * pa - gain * fa * u) / (x1 + c["dead"])
    dpb = k * (x2 * pb - gain * fb * u) / (c["l"] - x1 + c["dead"])
    return np.column_stack([x2, acc, dpa, dpb])


def _random_states(rig, n, seed, lo=1.05e5, hi=5.95e5):
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(0, rig.geometry.stroke_m, n), rng.uniform(-2, 2, n),
                         rng.uniform(lo, hi, n), rng.uniform(lo, hi, n)])
    return X, rng.uniform(-1, 1, n)


def test_flow_constants_match_the_paper(rig):
    C0, Cr, Ck = (float(e.subs({pn.k: 1.4, pn.R_gas: 287.0})) for e in pn.flow_constants(sp.Float(1.4)))
    assert round(C0, 4) == 0.0404 and round(Cr, 3) == 0.528 and round(Ck, 3) == 3.864
    assert pn.constants(rig)[pn.C0_SYMBOL] == pytest.approx(C0, rel=1e-14)


@pytest.mark.oracle("eq 21", by="sympy exact")
def test_printed_cr_ck_formulas_are_misprints():
    """Next to eq 21 the paper prints Cr = (2/k + 1)^(k/(k+1)), Ck = sqrt(2/(k-1) (k + 1/2)^...):
    they evaluate to 1.68 and 15.3, not the 0.528 and 3.864 it quotes; the corrected ones do."""
    k = sp.Rational(7, 5)
    Cr_p, Ck_p = (float(v) for v in pn.flow_constants_printed(k))
    assert Cr_p == pytest.approx(1.678, abs=1e-3) and Ck_p == pytest.approx(15.34, abs=1e-2)
    _, Cr, Ck = pn.flow_constants(k)
    assert round(float(Cr), 3) == 0.528 and round(float(Ck), 3) == 3.864
    # Only the corrected pair makes f~ continuous at Cr (value 1) with zero slope (eq 21's claim).
    p = sp.Symbol("p", positive=True)
    sub = Ck * sp.sqrt(p ** (2 / k) - p ** ((k + 1) / k))
    assert sp.simplify(sub.subs(p, Cr) - 1) == 0
    assert sp.simplify(sp.diff(sub, p).subs(p, Cr)) == 0
    sub_p = Ck_p * sp.sqrt(p ** (2 / k) - p ** ((k + 1) / k))
    assert Cr_p > 1 or abs(float(sub_p.subs(p, Cr_p)) - 1) > 0.1


@pytest.mark.parametrize("k", [1.3, 1.4, 1.67])
def test_flow_function_continuous_in_value_and_slope_at_cr(k):
    f = sp.lambdify(pn.pr, pn.flow_function(pn.pr, sp.Float(k)), "numpy")
    Cr = (2 / (k + 1)) ** (k / (k - 1))
    h = 1e-6
    left, right = float(f(Cr - h)), float(f(Cr + h))
    assert left == 1.0 and abs(right - 1.0) < 1e-10          # value: 1 on both sides
    slope_right = (float(f(Cr + 2 * h)) - right) / h
    assert abs(slope_right) < 1e-4                           # slope: 0 on both sides (choked side is flat)


@pytest.mark.oracle("eq 21", "b:flow_expr", "b:flow_subsonic_expr", by="numpy transcription (eq 21 as printed)")
def test_flow_function_on_zero_one_and_beyond(model):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pr = np.linspace(0.0, 1.0, 100001)
        f = model.flow_function(pr)
        assert np.all(np.isfinite(f)) and f[0] == 1.0 and f[-1] == 0.0
        assert np.all((f >= 0) & (f <= 1)) and np.all(np.diff(f) <= 1e-15)   # non-increasing
        assert model.flow_function(1.0) == 0.0 and model.flow_function(0.0) == 1.0
        assert np.all(model.flow_function(np.array([1.0 + 1e-12, 1.5, 10.0])) == 0.0)  # pr > 1: no flow
        # Near pr = 1 the slope Ck / (2 sqrt(inner)) amplifies rounding of the inner difference.
        inner = np.clip(pr ** (2 / 1.4) - pr ** (2.4 / 1.4), 1e-300, None)
        assert np.all(np.abs(f - _flow(pr, 1.4)) <= 1e-15 + 4e-16 * 3.864 / np.sqrt(inner))


@pytest.mark.oracle("eq 20", "eq 22", "eq 23", by="sympy.physics.units")
def test_f_hat_units_make_mass_flow_in_kg_per_s():
    """Cd C0 w f-hat with f-hat = P f~ / sqrt(T) (eq 22-23) is a mass flow; eq 20 then gives Pa/s.
    Without the 1/sqrt(T) the flow is in kg sqrt(K)/s: the correction is dimensional."""
    R = 287 * un.joule / (un.kilogram * un.kelvin)
    C0 = sp.sqrt(sp.Rational(7, 5) / R * sp.Float(0.3)) * 1  # numeric factor irrelevant to units
    w, P, T, A = un.meter**2, 6e5 * un.pascal, 293 * un.kelvin, 4.9e-4 * un.meter**2
    length, speed = 0.28 * un.meter, 1 * un.meter / un.second
    base = [un.kilogram, un.meter, un.second, un.kelvin]

    def dims(q):
        q = un.convert_to(q, base)
        return {s for s in q.atoms(un.Quantity)}, q

    mass_flow = 0.8 * C0 * w * P / sp.sqrt(T)
    per = un.convert_to(mass_flow / (un.kilogram / un.second), base)
    assert per.atoms(un.Quantity) == set()
    bad = un.convert_to(0.8 * C0 * w * P / (un.kilogram / un.second), base)
    assert un.kelvin in bad.atoms(un.Quantity)
    rate = sp.Float(1.4) * R * T / A * mass_flow / length        # eq 20's supply term
    compress = sp.Float(1.4) * speed * P / length                # eq 20's x2 x3 term
    for term in (rate, compress):
        ratio = un.convert_to(term / (un.pascal / un.second), base)
        assert ratio.atoms(un.Quantity) == set()
    assert float(un.convert_to(rate, base).as_coeff_Mul()[0]) > 0


@pytest.mark.oracle("eq 20-23", by="datasheet flow")
def test_valve_reproduces_its_nominal_flow(rig):
    """MPYE-5-1/8-HF: 700 L/min (ANR) at 7 -> 6 bar abs. The model's mass flow through the
    fully open valve there, as litres of air at 1.185 kg/m^3, lands within 5 %."""
    c = _params(rig)
    C0 = float(pn.constants(rig)[pn.C0_SYMBOL])
    up, down = 7e5, 6e5
    m_dot = c["Cd"] * C0 * c["w"] * up * float(_flow(np.array(down / up), c["k"])) / math.sqrt(c["Ts"])
    litres_per_min = m_dot / 1.185 * 1000 * 60
    assert litres_per_min == pytest.approx(700, rel=0.05)


@pytest.mark.oracle("eq 20-24", "b:rpa_deriv_expr", by="numpy transcription")
def test_rpa_deriv_matches_the_paper_equations(rig, model):
    X, u = _random_states(rig, 5000, seed=11)
    X[:500, 1] = 0.0                                   # stuck and breakaway cases of eq 24
    X[500:1000, 2:] = np.random.default_rng(1).uniform(0.8e5, 6.5e5, (500, 2))  # past both guards
    u[:100] = 0.0
    got = model.rpa_deriv(X, u)
    want = _eq20(rig, X, u)
    # Relative to the size of each equation's terms (their sum can cancel).
    c = _params(rig)
    Va, Vb = X[:, 0] + c["dead"], c["l"] - X[:, 0] + c["dead"]
    flow_scale = c["k"] * c["R"] * c["Ts"] / c["A"] * 0.8 * 0.0404 * c["w"] * c["Ps"] / math.sqrt(c["Ts"])
    scale = np.column_stack([np.abs(X[:, 1]) + 1e-300,
                             (c["Kf"] * np.abs(X[:, 1]) + c["Kc"] + c["A"] * (X[:, 2] + X[:, 3])) / c["M"],
                             (c["k"] * np.abs(X[:, 1]) * X[:, 2] + flow_scale) / Va,
                             (c["k"] * np.abs(X[:, 1]) * X[:, 3] + flow_scale) / Vb])
    assert np.max(np.abs(got - want) / scale) < 1e-13


def test_reverse_flow_is_blocked(rig, model):
    """Beyond the guards (P_a > P_s on the supply path, P_b < P_e on the exhaust path) the valve
    passes nothing: only the piston's motion changes the pressure."""
    c = _params(rig)
    x = np.array([0.25, 0.0, 6.2e5, 0.9e5])
    d = model.rpa_deriv(x, 1.0)
    assert d[2] == 0.0 and d[3] == 0.0
    x[1] = 0.3
    d = model.rpa_deriv(x, 1.0)
    assert d[2] == pytest.approx(-c["k"] * 0.3 * 6.2e5 / (0.25 + c["dead"]), rel=1e-14)
    assert d[3] == pytest.approx(c["k"] * 0.3 * 0.9e5 / (c["l"] - 0.25 + c["dead"]), rel=1e-14)


@pytest.mark.oracle("eq 24", by="invariant (stick and breakaway)")
def test_stick_slip_friction(rig, model):
    c = _params(rig)
    p0 = 3.5e5
    hold = c["Ks"] * 0.99 / c["A"]
    assert model.rpa_deriv([0.2, 0.0, p0 + hold, p0], 0.0)[1] == 0.0           # sticks
    assert model.rpa_deriv([0.2, 0.0, p0 - hold, p0], 0.0)[1] == 0.0
    push = c["Ks"] * 1.2 / c["A"]
    acc = model.rpa_deriv([0.2, 0.0, p0 + push, p0], 0.0)[1]
    assert acc == pytest.approx((1.2 * c["Ks"] - c["Kc"]) / c["M"], rel=1e-12)    # breaks away
    acc = model.rpa_deriv([0.2, 0.0, p0 - push, p0], 0.0)[1]
    assert acc == pytest.approx(-(1.2 * c["Ks"] - c["Kc"]) / c["M"], rel=1e-12)
    acc = model.rpa_deriv([0.2, 0.1, p0, p0], 0.0)[1]                              # slides
    assert acc == pytest.approx((-c["Kf"] * 0.1 - c["Kc"]) / c["M"], rel=1e-12)
    assert bool(model.sticks(np.array([[0.2, 0.0, p0 + hold, p0]]))[0])
    assert not bool(model.sticks(np.array([[0.2, 0.0, p0 + push, p0]]))[0])


def test_invalid_states_raise(model):
    for x, u in (([0.2, 0.0, -1.0, 1e5], 0.0), ([0.6, 0.0, 3e5, 3e5], 0.0), ([0.2, 0.0, 3e5, 3e5], 1.5),
                 ([0.2, np.nan, 3e5, 3e5], 0.0), ([0.2, 0.0, 3e5], 0.0)):
        with pytest.raises(InputError):
            model.rpa_deriv(x, u)


def test_valve_voltage_to_opening(rig):
    consts = pn.constants(rig)
    cmd = sp.lambdify(pn.volts, pn.spool_command().subs(consts), "numpy")
    opening = sp.lambdify(pn.spool, pn.valve_opening().subs(consts), "numpy")
    assert [float(cmd(v)) for v in (0.0, 2.5, 5.0, 7.5, 10.0, 12.0, -3.0)] == [-1.0, -0.5, 0.0, 0.5, 1.0, 1.0, -1.0]
    d = rig.valve.dead_zone_v / 5.0
    assert float(opening(d * 0.99)) == 0.0 and float(opening(-d * 0.99)) == 0.0
    # sympy keeps (|s| - d) / (1 - d) as (|s| - d) * (1 / (1 - d)): at |s| = 1 that rounds to
    # 1 + 3.6e-15 with d = 0.03, a few ulp above the nominal range (harmless; see docs/model.md).
    assert abs(float(opening(1.0)) - 1.0) <= 16 * np.finfo(float).eps
    assert abs(float(opening(-1.0)) + 1.0) <= 16 * np.finfo(float).eps
    assert float(opening(0.5)) == pytest.approx((0.5 - d) / (1 - d), rel=1e-15)


def test_full_open_speed_is_physical(rig):
    speed = rigreport.full_open_speed_m_per_s(rig)
    c = _params(rig)
    x1 = c["l"] / 2

    def steady(z):
        d = _eq20(rig, np.array([[x1, z[0], z[1] * 1e5, z[2] * 1e5]]), np.array([1.0]))[0]
        return [d[1], d[2] / 1e5, d[3] / 1e5]

    v, pa, pb = fsolve(steady, [2.0, 4.0, 2.0], xtol=1e-13)
    assert abs(max(map(abs, steady([v, pa, pb])))) < 1e-8
    print(f"full-open no-load speed {speed:.4f} m/s (fsolve {v:.4f}), P_a {pa:.3f} bar, P_b {pb:.3f} bar")
    assert speed == pytest.approx(v, rel=1e-6)
    assert 2.0 <= speed <= 5.0


def test_natural_frequency_is_physical(rig):
    c = _params(rig)
    p0 = (c["Ps"] + c["Pe"]) / 2
    va = vb = c["l"] / 2 + c["dead"]
    omega = math.sqrt(c["k"] * c["A"] * p0 / c["M"] * (1 / va + 1 / vb))  # pneumatic spring k A^2 P / V
    hz = rigreport.natural_frequency_hz(rig)
    print(f"natural frequency at mid-stroke {hz:.4f} Hz (closed form {omega / 2 / math.pi:.4f} Hz)")
    assert hz == pytest.approx(omega / (2 * math.pi), rel=1e-9)
    assert 2.0 <= hz <= 10.0


def test_subsonic_branch_called_is_the_same_model(rig):
    """The plant's rates with the subsonic flow as a called function (opaque_subsonic, how the
    C prints them so that each branch's expm1 is evaluated once and only when taken) are the
    inline rates, value for value, on states in every flow regime."""
    from sympy.codegen.cfunctions import expm1

    from tpmgen.model import plant as rp

    from tpmgen.symbolic import friction as fr

    values = {s: sp.Float(v, 17) for s, v in pn.constants(rig).items()}
    axis = fr.axis_constants(rig, 0)      # the friction map's per-axis symbols, axis A's values
    values.update({fr.v_stribeck: sp.Float(axis['v_s'], 17), fr.seal_load: sp.Float(axis['K_seal'], 17)})
    args = (*pn.PLANT_STATE, pn.volts, rp.SIGMA)
    inline = sp.lambdify(args, [e.xreplace(values) for e in rp.mode_derivative()], "math")
    called_exprs = [pn.opaque_subsonic(e) for e in rp.mode_derivative()]
    assert sum(e.count(pn.flow_subsonic_fn) for e in called_exprs) == 8 and not any(e.has(expm1) for e in called_exprs)
    subsonic = sp.lambdify(pn.pr, pn.flow_subsonic(pn.pr).xreplace(values), "math")
    called = sp.lambdify(args, [e.xreplace(values) for e in called_exprs], [{"flow_subsonic": subsonic}, "math"])
    rng = np.random.default_rng(2)
    for _ in range(500):
        x = (0.25, rng.normal(0, 0.2), rng.uniform(1e5, 7e5), rng.uniform(1e5, 7e5), rng.uniform(-1, 1),
             rng.normal(0, 200.0), rng.uniform(0, 10), float(rng.choice([-1.0, 0.0, 1.0])))
        a, b = inline(*x), called(*x)
        assert all(v == pytest.approx(w, rel=1e-14, abs=1e-9) for v, w in zip(a, b)), (x, a, b)
    with pytest.raises(ValueError, match="not recognised"):
        pn.opaque_subsonic(sp.sqrt(-expm1(pn.pr - 1)))


def test_a_returning_block_is_printed_as_a_call():
    from tpmgen.codegen.blocks import print_block
    from tpmgen.model.block import Block
    from tpmgen.codegen.printer import PRECISIONS

    blk = Block("flow_expr", "eq 21", "", (pn.pr,), (pn.opaque_subsonic(pn.flow_function(pn.pr)).subs(pn.k, 1.4),))
    code = print_block(blk, PRECISIONS["double"]).outputs[0][2]
    assert "tpm__flow_subsonic_expr(p_r)" in code and "expm1" not in code and "log1p" not in code
    with pytest.raises(ValueError, match="one output"):
        Block("two", "", "", (pn.pr,), (pn.pr, pn.pr), returns=True)
