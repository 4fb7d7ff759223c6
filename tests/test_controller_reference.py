"""The reference controllers: API, per-step formulas, adaptation bounds, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import sympy as sp

from tpmgen.config import load_rig
from tpmgen.errors import InputError
from tpmgen.model.numeric import formula_function
from tpmgen.reference.controller import LAWS, Controller
from tpmgen.symbolic import controller as sc
from tpmgen.symbolic import pneumatics as spn


@pytest.fixture(scope="module")
def rig():
    return load_rig()


def hold_meas(x=0.145, pa=3.5e5, pb=3.5e5):
    return np.array([[x, pa, pb]] * 3)


def ref_at(x):
    r = np.zeros((3, 4))
    r[:, 0] = x
    return r


def run_sequence(ctrl, n=60, seed=5):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        meas = hold_meas() + np.array([1e-6, 300.0, 300.0]) * np.round(rng.normal(size=(3, 3)) * 20)
        ref = ref_at(0.145 + 0.002 * np.sin(0.1 * i))
        out.append(ctrl.step(ref, meas))
    return np.array(out)


# ------------------------------------------------------------------ API


@pytest.mark.parametrize("law", LAWS)
def test_step_shapes_reset_and_bit_identical_repeats(rig, law):
    # The law alone: the synthetic samples (6 kPa of pressure noise) contradict the chamber
    # model, so the supervisor's flow check latches on them (its own tests: test_supervisor*.py).
    a = Controller(rig, law, record=True, supervised=False)
    first = run_sequence(a)
    assert first.shape == (60, 3) and np.all((first >= 0.0) & (first <= 10.0))
    a.reset()
    again = run_sequence(a)
    b = Controller(rig, law, supervised=False)
    other = run_sequence(b)
    assert np.array_equal(first, again) and np.array_equal(first, other)   # bit for bit
    sig = a.signals
    for name in ("e", "e_dot", "e_ddot", "S", "S_delta", "u", "V"):
        assert sig[name].shape == (60, 3)
    assert np.array_equal(sig["V"], again)


def test_ait2fc_records_every_internal_signal(rig):
    c = Controller(rig, "ait2fc-stfsmc", record=True)
    run_sequence(c, n=10)
    sig = c.signals
    m = rig.controller.ait2fc.rules
    for name in ("e", "e_dot", "e_ddot", "S", "S_delta", "y_l", "y_r", "u_fz", "u_fs", "k_c", "rho_hat", "u", "V"):
        assert sig[name].shape == (10, 3), name
    for name in ("xi_l", "xi_r", "alpha_l", "alpha_r"):
        assert sig[name].shape == (10, 3, m)
    # eq 38: u_fz = g_u (y_l + y_r)/2 = g_u (alpha_l . xi_l + alpha_r . xi_r)/2, in rule order.
    g_u = rig.controller.ait2fc.output_scale
    via_xi = g_u * (np.sum(sig["alpha_l"] * sig["xi_l"], -1) + np.sum(sig["alpha_r"] * sig["xi_r"], -1)) / 2
    assert np.allclose(sig["u_fz"], via_xi, atol=1e-14, rtol=0)
    # eq 36, 47: u = sat(u_fz - (k_c + rho) u_fs).
    u = np.clip(sig["u_fz"] - (sig["k_c"] + sig["rho_hat"]) * sig["u_fs"], -1, 1)
    assert np.allclose(sig["u"], u, atol=1e-15, rtol=0)


@pytest.mark.parametrize("bad", [
    dict(ref=np.zeros((3, 3)), meas=hold_meas()),
    dict(ref=np.zeros((3, 4)), meas=hold_meas()[:2]),
    dict(ref=np.full((3, 4), np.nan), meas=hold_meas()),
    dict(ref=np.zeros((3, 4)), meas=hold_meas(pa=-1.0)),
    dict(ref="nope", meas=hold_meas()),
])
def test_bad_input_raises(rig, bad):
    c = Controller(rig)
    with pytest.raises(InputError):
        c.step(**bad)


def test_unknown_law_and_signals_without_record(rig):
    with pytest.raises(InputError):
        Controller(rig, "lqr")
    with pytest.raises(InputError):
        Controller(rig).signals


# ------------------------------------------------------------------ adaptation


def test_adaptive_parameters_stay_inside_their_bounds_under_sustained_error(rig):
    import dataclasses

    # eta1 raised so that 4000 steps (20 s) reach the bound; the tuned default adapts slowly.
    ctrl = rig.controller
    rig = dataclasses.replace(rig, controller=dataclasses.replace(
        ctrl, ait2fc=dataclasses.replace(ctrl.ait2fc, learning_rate_s_per_m=0.02)))
    # The law alone: a 100 mm error held for 20 s is what its projection is for, and what the
    # supervisor refuses at the first sample.
    c = Controller(rig, "ait2fc-stfsmc", record=True, supervised=False)
    bound = rig.controller.ait2fc.weight_bound
    rho_max = rig.controller.stfsmc.rho_max
    # The piston is held 100 mm behind the reference (actuator 1), ahead (actuator 2) and on
    # it (actuator 3): |S| stays far outside the boundary layer for the first two.
    meas = hold_meas()
    ref = ref_at(0.145)
    ref[0, 0] += 0.1
    ref[1, 0] -= 0.1
    for _ in range(4000):
        c.step(ref, meas)
    sig = c.signals
    for name in ("alpha_l", "alpha_r"):
        assert np.all(np.abs(sig[name]) <= bound)
    assert np.all((sig["rho_hat"] >= 0) & (sig["rho_hat"] <= rho_max))
    assert np.all(np.abs(c.alpha_l) <= bound) and np.all(np.abs(c.alpha_r) <= bound)
    # The projection is what holds them: the bounds are reached, in the right direction.
    assert c.rho[0] == rho_max and c.rho[1] == rho_max and c.rho[2] == 0.0
    assert c.alpha_l[0].max() == bound and c.alpha_r[1].min() == -bound
    assert np.array_equal(c.alpha_l[2], sig["alpha_l"][0, 2])     # S = 0: no adaptation
    assert sig["u"][-1, 0] == 1.0 and sig["u"][-1, 1] == -1.0


def test_no_adaptation_inside_the_boundary_layer(rig):
    c = Controller(rig, "ait2fc-stfsmc", record=True)
    phi = rig.controller.sliding.boundary_layer_m_per_s2
    c1 = rig.controller.sliding.c1_per_s2
    ref = ref_at(0.145)
    ref[:, 0] += 0.5 * phi / c1          # constant error: S = c1 e = Phi / 2
    for _ in range(50):
        c.step(ref, hold_meas())
    sig = c.signals
    assert np.all(sig["S_delta"] == 0.0)
    assert np.all(sig["rho_hat"] == 0.0)
    assert np.array_equal(sig["alpha_l"][0], sig["alpha_l"][-1])


# ------------------------------------------------------------------ formulas


def formulas(rig):
    return sc.controller_formulas(rig)


def gains_for(rig, f):
    g = sc.gain_values(rig)
    return [g[s] for s in f.gains]


def test_boundary_layer_properties_are_exact(rig):
    f = formulas(rig)["boundary_layer"]
    fn = formula_function(f)
    phi = rig.controller.sliding.boundary_layer_m_per_s2
    S = np.linspace(-3 * phi, 3 * phi, 601)
    (Sd,) = fn(S, phi)
    inside = np.abs(S) <= phi
    assert np.all(Sd[inside] == 0.0)                                  # Property 2
    assert np.allclose(np.abs(Sd[~inside]), np.abs(S[~inside]) - phi, atol=1e-15, rtol=0)   # Property 1
    assert np.all(np.sign(Sd[~inside]) == np.sign(S[~inside]))


def test_boundary_layer_is_max_plus_min_bit_for_bit(rig):
    """The Piecewise form gives the same doubles (sign of zero included) as
    max(S - Phi, 0) + min(S + Phi, 0), the form it replaced, at and next to both edges."""
    fn = formula_function(formulas(rig)["boundary_layer"])
    rng = np.random.default_rng(5)
    for phi in (rig.controller.sliding.boundary_layer_m_per_s2, 1e-300, 0.3, 7.0e5):
        edges = np.array([-phi, phi, 0.0, -0.0])
        S = np.concatenate([edges, np.nextafter(edges, np.inf), np.nextafter(edges, -np.inf),
                            rng.normal(0.0, 3 * phi, 2000), [1e308, -1e308, 5e-324, -5e-324]])
        (got,) = fn(S, phi)
        lo, hi = S - phi, S + phi
        want = np.where(lo > 0.0, lo, 0.0) + np.where(hi < 0.0, hi, 0.0)
        np.testing.assert_array_equal(np.signbit(got), np.signbit(want))
        np.testing.assert_array_equal(got, want)


def test_filter53_is_the_papers_filter_with_unit_dc_gain(rig):
    f = formulas(rig)["filter53"]
    y = sp.Symbol("y_out", real=True)
    expr = f.expressions()[y].subs(sc.filter_pole, sp.Rational(7, 10))
    assert sp.expand(expr - (sp.Rational(7, 10) * sc.sig_out_prev
                             + sp.Rational(15, 100) * (sc.sig_in + sc.sig_in_prev))) == 0
    # unit DC gain for any pole: a constant input c is a fixed point
    c = sp.Symbol("c")
    fixed = f.expressions()[y].subs({sc.sig_in: c, sc.sig_in_prev: c, sc.sig_out_prev: c})
    assert sp.simplify(fixed - c) == 0


@pytest.mark.oracle("eq 32-35", by="sympy identity")
def test_lambda_s_makes_s_dot_equal_eq34():
    # S = c1 e + c2 e' + e'' (n = 3); eq 33-34 need Lambda_s^T e = c1 e' + c2 e'', i.e.
    # Lambda_s = [0, c1, c2] (the paper's last entry c_{n-2} would be c1).
    t = sp.Symbol("t")
    e = sp.Function("e")(t)
    S = sc.c1 * e + sc.c2 * e.diff(t) + e.diff(t, 2)
    lam = sp.Matrix([0, sc.c1, sc.c2])
    evec = sp.Matrix([e, e.diff(t), e.diff(t, 2)])
    assert sp.simplify(S.diff(t) - ((lam.T * evec)[0] + e.diff(t, 3))) == 0
    printed = sp.Matrix([0, sc.c1, sc.c1])   # [0, c1, ..., c_{n-2}] for n = 3
    assert sp.simplify(S.diff(t) - ((printed.T * evec)[0] + e.diff(t, 3))) != 0


def test_valve_voltage_inverts_the_plants_dead_zone(rig):
    f = formulas(rig)["valve_voltage"]
    fn = formula_function(f)
    g = sc.gain_values(rig)
    dz, blend = g[sc.dz_frac], g[sc.u_blend]
    assert dz > 0   # compensation on in the default rig
    # The plant's own valve model (tpmgen.symbolic.pneumatics), independent of our formula.
    consts = spn.constants(rig)
    opening = sp.lambdify(spn.volts, spn.valve_opening(spn.spool_command(spn.volts)).subs(consts), "numpy")
    u = np.concatenate([np.linspace(-1, -blend, 200), np.linspace(blend, 1, 200)])
    (V,) = fn(u, blend, dz)
    assert np.allclose(opening(V), u, atol=1e-12, rtol=0)
    assert fn(0.0, blend, dz)[0] == rig.valve.voltage_centre_v
    assert fn(1.0, blend, dz)[0] == rig.valve.voltage_max_v and fn(-1.0, blend, dz)[0] == rig.valve.voltage_min_v
    # continuous through the blend
    uu = np.linspace(-0.05, 0.05, 10001)
    (VV,) = fn(uu, blend, dz)
    assert np.max(np.abs(np.diff(VV))) < 0.01
    # without compensation: linear, centre to the ends
    (V0,) = fn(u, blend, 0.0)
    assert np.allclose(V0, rig.valve.voltage_centre_v + 5.0 * u, atol=1e-12)


def test_pid_anti_windup_and_clamp(rig):
    f = formulas(rig)["pid_law"]
    fn = formula_function(f)
    kp, ki, kd, kff, i_max, u_max = 20.0, 10.0, 1.0, 0.0, 0.3, 1.0
    # Saturated by a large error: the integral does not grow.
    u, I_next = fn(0.2, 0.0, 0.0, 0.1, kp, ki, kd, kff, i_max, u_max)
    assert u == 1.0 and I_next == 0.1
    # Not saturated: integrates, and is clamped.
    u, I_next = fn(0.001, 0.0, 0.0, 0.299999, kp, ki, kd, kff, i_max, u_max)
    assert I_next == i_max
    u, I_next = fn(0.001, 0.0, 0.0, 0.0, kp, ki, kd, kff, i_max, u_max)
    assert I_next == pytest.approx(rig.control_period_s * ki * 0.001, rel=1e-15)


def test_smc_uses_the_branch_its_numerator_selects(rig):
    f = formulas(rig)["smc_law"]
    fn = formula_function(f)
    gains = (10.0, 400.0, 40.0, 0.0, 0.05, 1.0, 1000.0)
    (u_pos,) = fn(0.0, 0.001, 0.0, 0.0, 0.0, 4000.0, 2000.0, *gains)
    (u_neg,) = fn(0.0, -0.001, 0.0, 0.0, 0.0, 4000.0, 2000.0, *gains)
    assert u_pos == pytest.approx(0.4 / 4000.0) and u_neg == pytest.approx(-0.4 / 2000.0)
    (u_floor,) = fn(0.0, 0.001, 0.0, 0.0, 0.0, 0.0, 2000.0, *gains)   # G = 0: floored at M0
    assert u_floor == pytest.approx(0.4 / 1000.0)


def test_every_formula_names_its_equation_and_uses_only_declared_symbols(rig):
    for name, f in formulas(rig).items():
        assert f.equation and f.doc
        declared = set(f.inputs) | set(f.gains) | {c for c, _ in f.constants}
        for target, expr in f.steps:
            assert expr.free_symbols <= declared, (name, target)
            declared.add(target)
        for g in f.gains:
            assert g.name in sc.GAIN_KEYS, (name, g)


def test_gain_keys_name_real_rig_fields(rig):
    """Every rig key a gain names is a field of the rig schema, an optional table's (the
    SMC's own acceleration estimate, which a rig file may leave out) included."""
    import types
    import typing

    for key in sc.GAIN_KEYS.values():
        if key.startswith("derived:"):
            continue
        tp = type(rig)
        for part in key.split("."):
            assert dataclasses.is_dataclass(tp), key
            hints = typing.get_type_hints(tp)
            assert part in hints, key
            tp = hints[part]
            if isinstance(tp, types.UnionType):          # X | None: an optional table
                (tp,) = [t for t in typing.get_args(tp) if t is not type(None)]
        assert tp is float, key


def test_cross_field_checks(rig):
    from tpmgen.controller_config import validate_controller
    from tpmgen.errors import ConfigError

    c = rig.controller
    bad = dataclasses.replace(c, ait2fc=dataclasses.replace(c.ait2fc, lower_width=c.ait2fc.upper_width * 2))
    with pytest.raises(ConfigError, match="lower_width"):
        validate_controller(bad, "x.toml")
    bad = dataclasses.replace(c, ait2fc=dataclasses.replace(c.ait2fc, upper_width=0.1))
    with pytest.raises(ConfigError, match="upper_width"):
        validate_controller(bad, "x.toml")
    bad = dataclasses.replace(c, ait2fc=dataclasses.replace(c.ait2fc, initial_slope=5.0))
    with pytest.raises(ConfigError, match="weight_bound"):
        validate_controller(bad, "x.toml")


@pytest.mark.oracle("f:pressure_acceleration", by="the transcribed plant's acceleration")
def test_pressure_acceleration_is_the_plants_acceleration_while_sliding(rig):
    """With kappa = 1 the estimate is eq 20's x2' (with eq 24's friction) of the rig itself:
    checked against the reference plant's rates, an independent evaluation of the model."""
    from tpmgen.reference.pneumatics import pneumatics

    f = formulas(rig)["pressure_acceleration"]
    g = dict(sc.gain_values(rig))
    g[sc.kappa_pa] = 1.0
    fn = formula_function(f)
    rng = np.random.default_rng(3)
    n = 2000
    v = rng.uniform(-0.8, 0.8, n)
    v = np.where(np.abs(v) < g[sc.v_stick], np.sign(v + 1e-12) * 2 * g[sc.v_stick], v)   # sliding
    pa, pb = rng.uniform(1.2e5, 5.8e5, n), rng.uniform(1.2e5, 5.8e5, n)
    (a_model,) = fn(pa, pb, v, *[g[s] for s in f.gains])
    x = np.column_stack([rng.uniform(0.05, 0.45, n), v, pa, pb])
    truth = pneumatics(rig).rpa_deriv(x, np.zeros(n))[:, 1]
    np.testing.assert_allclose(a_model, truth, rtol=1e-12, atol=1e-9)


def test_pressure_acceleration_below_the_stick_velocity(rig):
    """Below v_stick: 0 while the pressure force stays within kappa K_s, else a breakaway
    against kappa K_c in the force's direction."""
    f = formulas(rig)["pressure_acceleration"]
    g = sc.gain_values(rig)
    fn = formula_function(f)
    pn = rig.pneumatics
    area = np.pi * pn.bore_m**2 / 4
    kappa = g[sc.kappa_pa]
    force = np.array([-1.5, -0.99, -0.5, 0.0, 0.5, 0.99, 1.5]) * kappa * pn.static_friction_n
    pb = 3e5
    pa = pb + force / area
    (a_model,) = fn(pa, np.full(pa.shape, pb), np.zeros(pa.shape), *[g[s] for s in f.gains])
    held = np.abs(force) <= kappa * pn.static_friction_n
    assert np.all(a_model[held] == 0.0)
    expect = (area * (pa - pb) - kappa * pn.coulomb_friction_n * np.sign(force)) / pn.moving_mass_kg
    np.testing.assert_allclose(a_model[~held], expect[~held], rtol=1e-12)
    assert np.all(np.sign(a_model[~held]) == np.sign(force[~held]))


def test_acceleration_blend_weight_zero_is_eq53_and_the_correction_is_unit_dc(rig):
    f = formulas(rig)["acceleration_blend"]
    ex = f.expressions()
    a_used, c_next = sp.Symbol("a_used", real=True), sp.Symbol("c_next", real=True)
    assert sp.simplify(ex[a_used].subs(sc.w_pa, 0) - sc.acc) == 0
    # steady state: c settles at a_enc - a_model, so with k_pa = 1 the output is a_enc
    a_model, c_prev = sp.Symbol("a_model", real=True), sp.Symbol("c_prev", real=True)
    fixed = ex[c_next].subs(c_prev, sc.acc - a_model)
    assert sp.simplify(fixed - (sc.acc - a_model)) == 0
    steady = ex[a_used].subs({c_prev: sc.acc - a_model, sc.k_pa: 1})
    assert sp.simplify(steady - sc.acc) == 0


@pytest.mark.oracle("f:membership_window_triangular", by="brute force over the rules")
def test_membership_window_holds_every_rule_that_fires(rig):
    """The firmware evaluates memberships, type reduction and adaptation only inside the
    window of membership_window_triangular (docs/codegen.md): every rule with a nonzero
    upper or lower membership (the reference's formula, in double and in single precision)
    is inside it, and it is at most one rule wider than the support on each side."""
    from tpmgen.symbolic import fuzzy as sf

    m = rig.controller.ait2fc.rules
    window = formula_function(formulas(rig)["membership_window_triangular"])
    grade = formula_function(formulas(rig)["memberships_triangular"])
    centres = np.array([float(c) for c in sf.rule_centres(m)])
    a = rig.controller.ait2fc
    rng = np.random.default_rng(4)
    spacing = 2.0 / (m - 1)
    widths = [(a.upper_width, a.lower_width, a.lower_height)]
    for _ in range(40):
        wu = float(rng.uniform(spacing / 2 * 1.001, 2.5))
        widths.append((wu, float(wu * rng.uniform(0.05, 1.0)), float(rng.uniform(0.05, 1.0))))
    widths.append((spacing, spacing, 1.0))            # supports ending exactly on centres
    for wu, wl, hl in widths:
        edges = np.concatenate([centres - wu, centres + wu, centres - wl, centres + wl, centres])
        near = np.concatenate([np.nextafter(edges, -np.inf), edges, np.nextafter(edges, np.inf)])
        xs = np.clip(np.concatenate([np.linspace(-1.0, 1.0, 2001), near]), -1.0, 1.0)
        for dtype in (np.float64, np.float32):
            x = xs.astype(dtype)
            lo, hi = window(x, dtype(wu))
            lo, hi = np.asarray(lo).astype(int), np.asarray(hi).astype(int)
            up, low = grade(x[:, None], centres.astype(dtype)[None, :], dtype(wu), dtype(wl), dtype(hl))
            idx = np.arange(m)[None, :]
            fires = (np.asarray(up) > 0) | (np.asarray(low) > 0)
            inside = (idx >= lo[:, None]) & (idx <= hi[:, None])
            assert not np.any(fires & ~inside), (wu, dtype)
            first = np.where(fires.any(axis=1), fires.argmax(axis=1), lo)
            last = np.where(fires.any(axis=1), m - 1 - fires[:, ::-1].argmax(axis=1), hi)
            assert np.all(first - lo <= 1) and np.all(hi - last <= 1)
            assert np.all((lo >= 0) & (hi <= m - 1) & (lo <= hi))


def test_each_blend_gain_is_its_own_rig_key(rig_text):
    """u_blend, u_blend_pid and u_blend_smc come from their own keys (the default rig has two
    of them equal, so a swap would not show there)."""
    from rigtext import edit_rig

    from tpmgen.config import parse_rig

    text = edit_rig(edit_rig(edit_rig(rig_text, "controller.output", "dead_zone_blend", "0.031"),
                             "controller.pid", "dead_zone_blend", "0.042"), "controller.smc", "dead_zone_blend", "0.053")
    g = sc.gain_values(parse_rig(text))
    assert (g[sc.u_blend], g[sc.u_blend_pid], g[sc.u_blend_smc]) == (0.031, 0.042, 0.053)
    for sym in (sc.u_blend, sc.u_blend_pid, sc.u_blend_smc):
        assert sc.GAIN_KEYS[str(sym)].endswith("dead_zone_blend")


SMC_ESTIMATE_TABLE = """
[controller.smc.acceleration]
pressure_weight = 0.9
correction_pole = 0.25
correction_gain = 0.75
friction_scale = 0.8
stick_velocity_m_per_s = 0.0003
"""


def test_the_smc_estimate_table_is_optional(rig_text):
    """Without [controller.smc.acceleration] the SMC's estimate gains are the shared ones;
    with it, its own; a partial table or a value out of range is refused, naming the key."""
    from rigtext import drop_table

    from tpmgen.config import parse_rig
    from tpmgen.errors import ConfigError

    rig_text = drop_table(rig_text, "controller.smc.acceleration")
    plain = sc.gain_values(parse_rig(rig_text))
    for shared, own in sc.SMC_ESTIMATE.items():
        assert plain[own] == plain[shared]
    g = sc.gain_values(parse_rig(rig_text + SMC_ESTIMATE_TABLE))
    assert [g[own] for own in sc.SMC_ESTIMATE.values()] == [0.9, 0.25, 0.75, 0.8, 0.0003]
    assert [g[shared] for shared in sc.SMC_ESTIMATE] == [plain[shared] for shared in sc.SMC_ESTIMATE]
    partial = SMC_ESTIMATE_TABLE.replace("correction_pole = 0.25\n", "")
    with pytest.raises(ConfigError, match="controller.smc.acceleration.correction_pole"):
        parse_rig(rig_text + partial)
    with pytest.raises(ConfigError, match="controller.smc.acceleration.correction_pole"):
        parse_rig(rig_text + SMC_ESTIMATE_TABLE.replace("correction_pole = 0.25", "correction_pole = 1.0"))
    with pytest.raises(ConfigError, match="controller.smc.acceleration"):
        parse_rig(rig_text.replace("[controller.smc]\n", "[controller.smc]\nacceleration = 3.0\n", 1))


def test_stiction_preload_formula(rig):
    """Step 5d, evaluated by the formula the C prints: the opening grows by k_st times the
    pressure force missing to kappa K_s in the reference's direction, only while the piston
    is at rest and that force falls short, fading out linearly in |v|; gain 0 or a reference
    at rest leave u unchanged bit for bit."""
    fn = formula_function(formulas(rig)["stiction_preload"])
    g = sc.gain_values(rig)
    v_st, v_win = 0.003, 0.0005
    f_b = g[sc.kappa_pa] * g[sc.fs_est]
    area = g[sc.area_est]
    u_max = g[sc.u_max]

    def pre(u, xd1, v, pa, pb, k):
        return fn(u, xd1, v, pa, pb, k, v_st, v_win, g[sc.fs_est], g[sc.kappa_pa], area, u_max)[0]

    p = 3.5e5
    k = 0.004
    assert pre(0.01, 0.02, 0.0, p, p, 0.0) == 0.01                     # gain 0
    assert pre(0.01, 0.0, 0.0, p, p, k) == 0.01                        # reference at rest
    assert pre(0.01, 0.02, v_win, p, p, k) == 0.01                     # moving: faded out
    assert pre(0.01, 0.02, -2 * v_win, p, p, k) == 0.01
    # at rest, no pressure force, the reference moving on: the whole breakaway force
    assert pre(0.01, 0.02, 0.0, p, p, k) == pytest.approx(0.01 + k * f_b, rel=1e-12)
    assert pre(0.01, -0.02, 0.0, p, p, k) == pytest.approx(0.01 - k * f_b, rel=1e-12)
    # the target scales with x_d' / v_st below v_st
    assert pre(0.0, v_st / 4, 0.0, p, p, k) == pytest.approx(k * f_b / 4, rel=1e-12)
    # half of it half-way through the velocity window
    assert pre(0.0, 0.02, v_win / 2, p, p, k) == pytest.approx(k * f_b / 2, rel=1e-12)
    # the pressure force counts: half the breakaway force already there, half is missing
    dp = 0.5 * f_b / area
    assert pre(0.0, 0.02, 0.0, p + dp, p, k) == pytest.approx(k * f_b / 2, rel=1e-9)
    # force beyond the target in its direction: nothing (the piston is about to move)
    assert pre(0.02, 0.02, 0.0, p + 2 * f_b / area, p, k) == 0.02
    # force the other way (a reversal): the whole swing is asked for
    assert pre(0.0, -0.02, 0.0, p + dp, p, k) == pytest.approx(-k * 1.5 * f_b, rel=1e-9)
    # saturated like the law's output
    assert pre(0.9, 0.02, 0.0, p, p, 1.0) == u_max and pre(-0.9, -0.02, 0.0, p, p, 1.0) == -u_max


@pytest.mark.parametrize("law", LAWS)
def test_stiction_preload_breaks_the_piston_away_sooner(rig, law):
    """Closed loop on the default plant: a reference leaving rest at 5 mm/s. With the law's
    preload gain the piston starts to move earlier than without (the law's own gains
    otherwise), and the other laws' preload gains change nothing."""
    from tpmgen.reference.kinematics import kinematics
    from tpmgen.reference.plant import Plant

    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    from tpmgen.reference.controller import STICTION_GAIN

    own = STICTION_GAIN[law]

    def first_motion(gains):
        ctrl = Controller(rig, law)
        ctrl.set_gains(gains)
        plant = Plant(rig, seed=1, pistons_m=q0)
        volts = []
        for n in range(120):
            t = n * rig.control_period_s
            ref = np.zeros((3, 4))
            ref[:, 0] = q0 + 0.005 * t
            ref[:, 1] = 0.005
            volts.append(ctrl.step(ref, plant.measure()))
            plant.step(volts[-1])
            if plant.state[0, 0] - q0[0] > 20e-6:
                return n, np.array(volts)
        return 120, np.array(volts)

    off = {sc.k_st: 0.0, sc.k_st_pid: 0.0, sc.k_st_smc: 0.0}
    n_off, v_off = first_motion(off)
    n_on, _ = first_motion({**off, own: 0.005})
    assert n_on < n_off, (n_on, n_off)
    n_others, v_others = first_motion({**{s: 0.005 for s in off}, own: 0.0})
    assert n_others == n_off and np.array_equal(v_others, v_off)
