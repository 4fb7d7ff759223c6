"""Every per-step controller formula against a plain numpy transcription typed from
docs/controller.md ("Per-step algorithm") and the paper (eq 31-49, 53).

The transcriptions below are written from the documented equations, not lambdified from
tpmgen.symbolic: a formula that changes (a sign, a factor, a swapped argument, a wrong
branch) fails here even though the reference and the C, which both evaluate it, still
agree. Inputs are random (Hypothesis) with every gain of the formula nonzero, including
the features that are off in the default rig (model and kinematic feed-forward, lead,
pressure acceleration, dead-zone compensation). Values and signs are asserted, not only
magnitudes.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tpmgen.config import load_rig
from tpmgen.model.numeric import formula_function
from tpmgen.symbolic import controller as sc

RIG = load_rig()
FORMULAS = sc.controller_formulas(RIG)
T = RIG.control_period_s
V_MIN, V_MAX, V_C = RIG.valve.voltage_min_v, RIG.valve.voltage_max_v, RIG.valve.voltage_centre_v
RTOL = 1e-12          # double: the transcription and the formula differ only in the order of operations

# TPMGEN_ORACLE_EXAMPLES: fewer examples for the mutation runner's many runs (scripts/mutate.py).
settings.register_profile("oracles", max_examples=int(os.environ.get("TPMGEN_ORACLE_EXAMPLES", "150")), deadline=None,
                          derandomize=True)
PROFILE = settings.get_profile("oracles")


def evaluate(name: str, inputs: dict, gains: dict) -> tuple[float, ...]:
    """The symbolic layer's formula ``name`` (the function the reference and the C evaluate),
    called by symbol name so that a test cannot pass arguments in the wrong order."""
    f = FORMULAS[name]
    ins = [inputs[s.name] for s in f.inputs]
    gs = [gains[s.name] for s in f.gains]
    assert set(inputs) == {s.name for s in f.inputs}, f"{name}: inputs {sorted(inputs)}"
    assert set(gains) == {s.name for s in f.gains}, f"{name}: gains {sorted(gains)}"
    return tuple(float(v) for v in formula_function(f)(*ins, *gs))


def close(got, want, scale=1.0):
    assert got == pytest.approx(want, rel=RTOL, abs=RTOL * scale), (got, want)


def sat(x, lim):
    return min(lim, max(-lim, x))


real = st.floats(-10.0, 10.0, allow_nan=False)
small = st.floats(-1.0, 1.0, allow_nan=False)
pos = st.floats(0.05, 5.0, allow_nan=False)
pressure = st.floats(1.05e5, 5.95e5, allow_nan=False)


# ----------------------------------------------------------------- measurement path (sec 6, eq 53)


@pytest.mark.oracle("f:difference", by="numpy transcription")
@PROFILE
@given(y=real, y_prev=real)
def test_difference_is_the_backward_difference(y, y_prev):
    (d,) = evaluate("difference", {"y_in": y, "y_in_prev": y_prev}, {})
    close(d, (y - y_prev) / T, scale=1 / T)


@pytest.mark.oracle("eq 53", "f:filter53", by="numpy transcription")
@PROFILE
@given(x=real, x_prev=real, y_prev=real, a=st.floats(0.01, 0.99))
def test_filter53(x, x_prev, y_prev, a):
    (y,) = evaluate("filter53", {"y_in": x, "y_in_prev": x_prev, "y_out_prev": y_prev}, {"filter_pole": a})
    close(y, a * y_prev + (1 - a) / 2 * (x + x_prev), scale=10)


@pytest.mark.oracle("eq 53", "f:filter53", by="analytic (DC gain, the paper's b)")
def test_filter53_has_unit_dc_gain_and_the_papers_coefficients():
    (y,) = evaluate("filter53", {"y_in": 2.0, "y_in_prev": 2.0, "y_out_prev": 2.0}, {"filter_pole": 0.7})
    assert y == pytest.approx(2.0, rel=1e-15)
    (b,) = evaluate("filter53", {"y_in": 1.0, "y_in_prev": 0.0, "y_out_prev": 0.0}, {"filter_pole": 0.7})
    assert b == pytest.approx(0.15, rel=1e-14)       # the paper's b = 0.15 for a = 0.7


ESTIMATE = dict(area_est=RIG.piston_area_m2, m_est=2.3, fv_est=45.0, fc_est=12.0, fs_est=20.0,
                kappa_pa=0.7, v_stick=0.002)


@PROFILE
@given(pa=pressure, pb=pressure, v=st.floats(-1.0, 1.0), kappa=st.floats(0.1, 1.0),
       v_stick=st.floats(1e-4, 0.01))
@pytest.mark.oracle("f:pressure_acceleration", by="numpy transcription")
def test_pressure_acceleration(pa, pb, v, kappa, v_stick):
    g = dict(ESTIMATE, kappa_pa=kappa, v_stick=v_stick)
    (a,) = evaluate("pressure_acceleration", {"P_a": pa, "P_b": pb, "v": v}, g)
    force = g["area_est"] * (pa - pb)
    if abs(v) >= v_stick:                      # sliding: eq 20 second row with eq 24
        want = (force - g["fv_est"] * v - kappa * g["fc_est"] * math.copysign(1.0, v)) / g["m_est"]
    elif abs(force) <= kappa * g["fs_est"]:    # stuck
        want = 0.0
    else:                                      # breaking away against Coulomb friction
        want = (force - kappa * g["fc_est"] * math.copysign(1.0, force)) / g["m_est"]
    close(a, want, scale=abs(force) / g["m_est"] + 1)


@PROFILE
@given(acc=real, a_model=real, c_prev=real, w=st.floats(0.05, 1.0), lam=st.floats(0.0, 0.99),
       k=st.floats(0.05, 2.0))
@pytest.mark.oracle("f:acceleration_blend", by="numpy transcription")
def test_acceleration_blend(acc, a_model, c_prev, w, lam, k):
    c_next, a_used = evaluate("acceleration_blend", {"a": acc, "a_model": a_model, "c_prev": c_prev},
                              {"w_pa": w, "lam_pa": lam, "k_pa": k})
    want_c = lam * c_prev + (1 - lam) * (acc - a_model)
    close(c_next, want_c, scale=20)
    close(a_used, (1 - w) * acc + w * (a_model + k * want_c), scale=60)


# ----------------------------------------------------------------- errors, surface, layer (eq 31-33)


@pytest.mark.oracle("eq 31", "f:tracking_errors", by="numpy transcription")
@PROFILE
@given(xd=small, xd1=small, xd2=real, x=small, v=small, a=real)
def test_tracking_errors(xd, xd1, xd2, x, v, a):
    e, e1, e2 = evaluate("tracking_errors", {"x_d": xd, "xd_1": xd1, "xd_2": xd2, "x": x, "v": v, "a": a}, {})
    assert (e, e1, e2) == (xd - x, xd1 - v, xd2 - a)


@pytest.mark.oracle("eq 32", "f:sliding_surface", by="numpy transcription")
@PROFILE
@given(e=small, e1=small, e2=real, c1=st.floats(1.0, 1e4), c2=st.floats(1.0, 300.0))
def test_sliding_surface(e, e1, e2, c1, c2):
    (S,) = evaluate("sliding_surface", {"e": e, "e_1": e1, "e_2": e2}, {"c1": c1, "c2": c2})
    close(S, c1 * e + c2 * e1 + e2, scale=c1 + c2 + 10)


@pytest.mark.oracle("eq 33", "f:boundary_layer", by="numpy transcription and Properties 1-2")
@PROFILE
@given(S=real, phi=pos)
def test_boundary_layer_is_s_minus_phi_sat(S, phi):
    (Sd,) = evaluate("boundary_layer", {"S": S}, {"phi": phi})
    close(Sd, S - phi * sat(S / phi, 1.0), scale=10)
    assert np.sign(Sd) in (0.0, np.sign(S))                      # Property 1: same sign as S
    assert (Sd == 0.0) == (abs(S) <= phi)                         # Property 2: zero inside


# ----------------------------------------------------------------- AIT2FC (eq 37-41)


@pytest.mark.oracle("eq 37", "f:fuzzy_input", by="numpy transcription")
@PROFILE
@given(S=real, g_s=st.floats(0.01, 5.0))
def test_fuzzy_input(S, g_s):
    (x,) = evaluate("fuzzy_input", {"S": S}, {"g_s": g_s})
    close(x, sat(g_s * S, 1.0))


@pytest.mark.oracle("eq 38", "f:fuzzy_output", by="numpy transcription")
@PROFILE
@given(yl=real, yr=real, g_u=pos)
def test_fuzzy_output(yl, yr, g_u):
    (u,) = evaluate("fuzzy_output", {"y_l": yl, "y_r": yr}, {"g_u": g_u})
    close(u, g_u * (yl + yr) / 2, scale=50)


@pytest.mark.oracle("eq 37", "f:initial_consequents", by="numpy transcription")
@PROFILE
@given(c=st.floats(-1.0, 1.0), slope=st.floats(-2.0, 2.0), spread=st.floats(0.0, 0.5), amax=st.floats(0.1, 2.0))
def test_initial_consequents(c, slope, spread, amax):
    al, ar = evaluate("initial_consequents", {"c": c}, {"alpha_slope": slope, "alpha_spread": spread,
                                                        "alpha_max": amax})
    close(al, sat(slope * c - spread, amax), scale=3)
    close(ar, sat(slope * c + spread, amax), scale=3)
    assert al <= ar


@PROFILE
@given(alpha=st.floats(-1.0, 1.0), xi=st.floats(0.0, 1.0), Sd=real, eta1=st.floats(1.0, 1e4),
       amax=st.floats(0.5, 2.0))
@pytest.mark.oracle("eq 41", "f:alpha_update", by="numpy transcription and the sign of the adaptation")
def test_alpha_update_is_euler_of_eq41_and_projection(alpha, xi, Sd, eta1, amax):
    (a,) = evaluate("alpha_update", {"alpha": alpha, "xi": xi, "S_delta": Sd}, {"eta1": eta1, "alpha_max": amax})
    close(a, sat(alpha + T * eta1 * Sd * xi / 2, amax), scale=3)
    if a != alpha and abs(a) < amax:
        assert np.sign(a - alpha) == np.sign(Sd)      # alpha' = eta1 S_delta xi: the sign of S_delta


def triangle(x, centre, half_width, height=1.0):
    return height * max(0.0, 1.0 - abs(x - centre) / half_width)


@PROFILE
@given(x=st.floats(-1.0, 1.0), c=st.sampled_from([-1.0, -0.5, 0.0, 0.5, 1.0]), wu=st.floats(0.3, 1.5),
       frac=st.floats(0.2, 1.0), h=st.floats(0.2, 1.0))
@pytest.mark.oracle("eq 37", "eq 39", "eq 40", "f:memberships_triangular", by="numpy transcription")
def test_triangular_memberships(x, c, wu, frac, h):
    wl = wu * frac
    mu_u, mu_l = evaluate("memberships_triangular", {"x": x, "c": c}, {"w_u": wu, "w_l": wl, "h_l": h})
    close(mu_u, triangle(x, c, wu))
    close(mu_l, triangle(x, c, wl, h))
    assert 0.0 <= mu_l <= mu_u <= 1.0                 # the footprint of uncertainty is a band


@PROFILE
@given(x=st.floats(-1.0, 1.0), c=st.sampled_from([-1.0, 0.0, 0.25, 1.0]), wu=st.floats(0.1, 1.0),
       frac=st.floats(0.2, 1.0), h=st.floats(0.2, 1.0))
@pytest.mark.oracle("eq 37", "f:memberships_gaussian", by="numpy transcription")
def test_gaussian_memberships(x, c, wu, frac, h):
    wl = wu * frac
    mu_u, mu_l = evaluate("memberships_gaussian", {"x": x, "c": c}, {"w_u": wu, "w_l": wl, "h_l": h})
    close(mu_u, math.exp(-0.5 * ((x - c) / wu) ** 2), scale=1e-3)
    close(mu_l, h * math.exp(-0.5 * ((x - c) / wl) ** 2), scale=1e-3)


# ----------------------------------------------------------------- STFSMC (eq 45-49)


@pytest.mark.oracle("eq 45", "eq 46", "f:stfsmc_ratio", by="numpy transcription")
@PROFILE
@given(S=real, phi=pos)
def test_stfsmc_ratio(S, phi):
    (k,) = evaluate("stfsmc_ratio", {"S": S}, {"phi": phi})
    close(k, S / phi, scale=100)


@pytest.mark.oracle("f:switching_ratio", by="numpy transcription")
@PROFILE
@given(S=real, phi=pos)
def test_switching_ratio_is_s_over_its_own_layer(S, phi):
    (k,) = evaluate("switching_ratio", {"S": S}, {"phi_sw_sm": phi})
    close(k, S / phi, scale=100)


@pytest.mark.oracle("eq 32", "f:integral_surface", by="numpy transcription")
@PROFILE
@given(S=real, e=st.floats(-0.05, 0.05), z=real, c0=st.floats(0.0, 5e4), zmax=pos)
def test_integral_surface_is_a_clamped_euler_integral(S, e, z, c0, zmax):
    """z_next = sat(z + T c0 e, z_max) (docs/controller.md, "The smooth law"), S_i = S + z_next."""
    z_next, S_i = evaluate("integral_surface", {"S": S, "e": e, "z": z}, {"c0_sm": c0, "z_max_sm": zmax})
    want = min(zmax, max(-zmax, z + T * c0 * e))
    close(z_next, want, scale=10)
    close(S_i, S + want, scale=10)
    assert abs(z_next) <= zmax


@pytest.mark.oracle("eq 48", "f:compensation_gain", by="numpy transcription")
@PROFILE
@given(Sd=real, m0=st.floats(0.5, 50.0), m2=st.floats(0.1, 100.0))
def test_compensation_gain_is_eq48(Sd, m0, m2):
    (kc,) = evaluate("compensation_gain", {"S_delta": Sd}, {"M0": m0, "M2": m2})
    close(kc, m2 * abs(Sd) / (2 * m0 * m0), scale=100)
    assert kc >= 0.0


@pytest.mark.oracle("eq 48", "f:compensation_gain", by="hand-computed value")
def test_compensation_gain_numbers():
    (kc,) = evaluate("compensation_gain", {"S_delta": -3.0}, {"M0": 2.0, "M2": 5.0})
    assert kc == 5.0 * 3.0 / 8.0


@pytest.mark.oracle("eq 49", "f:rho_update", by="numpy transcription")
@PROFILE
@given(rho=st.floats(0.0, 1.0), Sd=real, eta2=st.floats(0.1, 1e3), rmax=st.floats(0.1, 2.0))
def test_rho_update_is_euler_of_eq49_and_projection(rho, Sd, eta2, rmax):
    (r,) = evaluate("rho_update", {"rho": rho, "S_delta": Sd}, {"eta2": eta2, "rho_max": rmax})
    close(r, min(rmax, max(0.0, rho + T * eta2 * abs(Sd))), scale=3)
    assert r >= min(rho, rmax)                         # rho' >= 0: it never decreases below the bound


@pytest.mark.oracle("eq 47", "f:stfsmc_output", by="numpy transcription")
@PROFILE
@given(kc=st.floats(0.0, 2.0), rho=st.floats(0.0, 2.0), ufs=st.floats(-1.0, 1.0))
def test_stfsmc_output_is_eq47(kc, rho, ufs):
    (uc,) = evaluate("stfsmc_output", {"k_c": kc, "rho": rho, "u_fs": ufs}, {})
    close(uc, -(kc + rho) * ufs, scale=4)


# ----------------------------------------------------------------- feed-forward (docs/controller.md 5a.8)


@pytest.mark.oracle("f:feedforward_lead", by="numpy transcription")
@PROFILE
@given(xd=small, v=small, a=real, j=real, tau=st.floats(1e-4, 0.05))
def test_feedforward_lead_is_one_taylor_step(xd, v, a, j, tau):
    xl, vl, al = evaluate("feedforward_lead", {"x_d": xd, "xd_1": v, "xd_2": a, "xd_3": j}, {"tau_ff": tau})
    close(xl, xd + tau * v, scale=2)
    close(vl, v + tau * a, scale=2)
    close(al, a + tau * j, scale=20)


def feedforward_oracle(vl, al, jerk, F, G_pos, G_neg, w_ff, w_fric, v_fric, a_fric, m0):
    dsat = al / v_fric if abs(vl) < v_fric else 0.0       # d/dt sat(x_d'/v_fric) along the reference
    num = w_ff * (jerk - F) + w_fric * a_fric * dsat
    G = max(m0, G_pos if num >= 0 else G_neg)
    return num / G


@PROFILE
@given(vl=st.floats(-0.5, 0.5), al=st.floats(-5.0, 5.0), jerk=st.floats(-200.0, 200.0),
       F=st.floats(-2000.0, 2000.0), G_pos=st.floats(1.0, 3000.0), G_neg=st.floats(1.0, 3000.0),
       w_ff=st.floats(0.1, 1.0), w_fric=st.floats(0.1, 1.0), v_fric=st.floats(1e-3, 0.05),
       m0=st.floats(0.5, 500.0))
@pytest.mark.oracle("eq 33", "f:feedforward", by="numpy transcription")
def test_model_feedforward(vl, al, jerk, F, G_pos, G_neg, w_ff, w_fric, v_fric, m0):
    a_fric = 5.0
    g = {"w_ff": w_ff, "w_fric": w_fric, "v_fric": v_fric, "a_fric": a_fric, "M0": m0}
    (uff,) = evaluate("feedforward", {"xd_1": vl, "xd_2": al, "xd_3": jerk, "F": F, "G_pos": G_pos, "G_neg": G_neg}, g)
    want = feedforward_oracle(vl, al, jerk, F, G_pos, G_neg, w_ff, w_fric, v_fric, a_fric, m0)
    close(uff, want, scale=abs(want) + 1e-9)


@pytest.mark.oracle("eq 28", "eq 33", "f:feedforward", by="invariant (F + G u_ff = x_d''')")
def test_model_feedforward_inverts_the_model():
    """The defining property (eq 28, 33): with w_ff = 1 and no friction term, F + G u_ff is
    the reference jerk, so u_ff has the sign of x_d''' - F (a positive jerk demand with F = 0
    opens the valve towards +)."""
    g = {"w_ff": 1.0, "w_fric": 0.0, "v_fric": 0.01, "a_fric": 5.0, "M0": 1.0}
    for jerk, F, Gp, Gn in ((50.0, 0.0, 800.0, 600.0), (-50.0, 0.0, 800.0, 600.0), (0.0, 120.0, 800.0, 600.0),
                            (30.0, -40.0, 900.0, 300.0)):
        (uff,) = evaluate("feedforward", {"xd_1": 0.1, "xd_2": 0.0, "xd_3": jerk, "F": F, "G_pos": Gp,
                                          "G_neg": Gn}, g)
        G = Gp if uff >= 0 else Gn
        assert F + G * uff == pytest.approx(jerk, rel=1e-12, abs=1e-9)
        assert np.sign(uff) == np.sign(jerk - F)


@pytest.mark.oracle("f:feedforward", by="hand-computed values and signs")
def test_friction_feedforward_sign_follows_the_reference_acceleration():
    """The friction term is the rate of Fc sat(x_d'/v_fric): positive while the reference
    accelerates inside the friction velocity, zero outside it."""
    g = {"w_ff": 0.0, "w_fric": 1.0, "v_fric": 0.01, "a_fric": 5.0, "M0": 1.0}
    ins = {"xd_1": 0.002, "xd_2": 0.3, "xd_3": 0.0, "F": 0.0, "G_pos": 500.0, "G_neg": 400.0}
    (uff,) = evaluate("feedforward", ins, g)
    assert uff == pytest.approx(5.0 * 0.3 / 0.01 / 500.0, rel=1e-14)
    (uff,) = evaluate("feedforward", dict(ins, xd_2=-0.3), g)
    assert uff == pytest.approx(-5.0 * 0.3 / 0.01 / 400.0, rel=1e-14)
    (uff,) = evaluate("feedforward", dict(ins, xd_1=0.02), g)
    assert uff == 0.0


@pytest.mark.oracle("f:feedforward_kinematic", by="numpy transcription")
@PROFILE
@given(um=small, vl=small, al=real, kv=st.floats(0.01, 5.0), ka=st.floats(0.001, 0.5))
def test_kinematic_feedforward(um, vl, al, kv, ka):
    (uff,) = evaluate("feedforward_kinematic", {"u_model": um, "v_lead": vl, "a_lead": al}, {"k_ffv": kv, "k_ffa": ka})
    close(uff, um + kv * vl + ka * al, scale=10)


@pytest.mark.oracle("eq 36", "f:control_sum", by="numpy transcription")
@PROFILE
@given(ufz=small, uc=small, uff=small, umax=st.floats(0.1, 1.0))
def test_control_sum_is_eq36_saturated(ufz, uc, uff, umax):
    (u,) = evaluate("control_sum", {"u_fz": ufz, "u_comp": uc, "u_ff": uff}, {"u_max": umax})
    close(u, sat(ufz + uc + uff, umax), scale=3)


# ----------------------------------------------------------------- breakaway preload (5d)


@PROFILE
@given(u=st.floats(-0.5, 0.5), xd1=st.floats(-0.05, 0.05), v=st.floats(-0.002, 0.002), pa=pressure, pb=pressure,
       k=st.floats(1e-4, 0.05), v_st=st.floats(1e-3, 0.01), v_win=st.floats(1e-4, 1e-3), kappa=st.floats(0.2, 1.0))
@pytest.mark.oracle("f:stiction_preload", by="numpy transcription and its sign")
def test_stiction_preload(u, xd1, v, pa, pb, k, v_st, v_win, kappa):
    area, fs, umax = RIG.piston_area_m2, 20.0, 0.8
    (out,) = evaluate("stiction_preload", {"u": u, "xd_1": xd1, "v": v, "P_a": pa, "P_b": pb, "st_gain": k},
                      {"v_st": v_st, "v_win": v_win, "fs_est": fs, "kappa_pa": kappa, "area_est": area, "u_max": umax})
    f_t = kappa * fs * sat(xd1 / v_st, 1.0)
    f_e = f_t - area * (pa - pb)
    w = max(0.0, 1.0 - abs(v) / v_win)
    want = sat(u + k * w * f_e, umax) if f_e * f_t > 0 else u
    close(out, want, scale=abs(k * f_e) + 1)
    if out != u:
        assert np.sign(out - u) == np.sign(f_t)          # it pushes towards the reference's direction


# ----------------------------------------------------------------- valve voltage (sec 2, 6)


def voltage_oracle(u, blend, d):
    s = (1 - d) * u + d * sat(u / blend, 1.0)
    v = V_C + s * (V_MAX - V_C) if s >= 0 else V_C + s * (V_C - V_MIN)
    return min(V_MAX, max(V_MIN, v))


@pytest.mark.oracle("f:valve_voltage", by="numpy transcription")
@PROFILE
@given(u=st.floats(-1.2, 1.2), blend=st.floats(1e-3, 0.3), d=st.floats(0.0, 0.2))
def test_valve_voltage_and_dead_zone_compensation(u, blend, d):
    (v,) = evaluate("valve_voltage", {"u": u, "blend": blend}, {"dz_frac": d})
    close(v, voltage_oracle(u, blend, d), scale=10)
    assert np.sign(v - V_C) == np.sign(u) or v == V_C        # u > 0 raises the voltage above the centre


@pytest.mark.oracle("f:valve_voltage", by="invariant (inverts the transcribed dead zone)")
def test_dead_zone_compensation_lands_on_the_valves_dead_zone_edge():
    """Beyond the blend the compensated spool command is d + (1 - d)|u|: through the valve's
    own dead zone (opening (|s| - d)/(1 - d), docs/model.md) it gives back u exactly. Typed
    from the valve model, not taken from tpmgen.symbolic.pneumatics."""
    d = 0.03
    for u in (-0.9, -0.2, 0.05, 0.4, 1.0):
        (v,) = evaluate("valve_voltage", {"u": u, "blend": 0.01}, {"dz_frac": d})
        s = (v - V_C) / ((V_MAX - V_C) if v >= V_C else (V_C - V_MIN))
        opening = math.copysign(max(0.0, abs(s) - d) / (1 - d), s)
        assert opening == pytest.approx(u, rel=1e-12, abs=1e-15)


# ----------------------------------------------------------------- baselines


@PROFILE
@given(e=st.floats(-0.05, 0.05), e1=st.floats(-0.5, 0.5), xd1=st.floats(-0.5, 0.5), I=st.floats(-0.3, 0.3),
       kp=st.floats(0.1, 50.0), ki=st.floats(0.1, 200.0), kd=st.floats(0.01, 2.0), kff=st.floats(0.01, 3.0),
       imax=st.floats(0.05, 0.5), umax=st.floats(0.2, 1.0))
@pytest.mark.oracle("f:pid_law", by="numpy transcription")
def test_pid_law(e, e1, xd1, I, kp, ki, kd, kff, imax, umax):
    u, I_next = evaluate("pid_law", {"e": e, "e_1": e1, "xd_1": xd1, "I": I},
                         {"kp": kp, "ki": ki, "kd": kd, "kff": kff, "i_max": imax, "u_max": umax})
    u_unsat = kp * e + I + kd * e1 + kff * xd1
    close(u, sat(u_unsat, umax), scale=5)
    winding_up = abs(u_unsat) >= umax and e * u_unsat > 0
    close(I_next, I if winding_up else sat(I + T * ki * e, imax), scale=1)


SMC_GAINS = dict(eta=30.0, c1_smc=900.0, c2_smc=60.0, k_switch=20.0, phi_smc=2.0, u_max=0.8, M0=5.0)


@PROFILE
@given(e=st.floats(-0.01, 0.01), e1=st.floats(-0.1, 0.1), e2=st.floats(-5.0, 5.0), j=st.floats(-100.0, 100.0),
       F=st.floats(-2000.0, 2000.0), Gp=st.floats(1.0, 3e4), Gn=st.floats(1.0, 3e4), eta=st.floats(1.0, 100.0),
       ksw=st.floats(0.1, 100.0), phi=st.floats(0.1, 10.0))
@pytest.mark.oracle("eq 33", "f:smc_law", by="numpy transcription")
def test_smc_law_is_eq33_with_the_model(e, e1, e2, j, F, Gp, Gn, eta, ksw, phi):
    g = dict(SMC_GAINS, eta=eta, k_switch=ksw, phi_smc=phi)
    (u,) = evaluate("smc_law", {"e": e, "e_1": e1, "e_2": e2, "xd_3": j, "F": F, "G_pos": Gp, "G_neg": Gn}, g)
    S = g["c1_smc"] * e + g["c2_smc"] * e1 + e2
    Sd = S - phi * sat(S / phi, 1.0)
    num = eta * Sd + g["c1_smc"] * e1 + g["c2_smc"] * e2 - F + j + ksw * sat(S / phi, 1.0)
    G = max(g["M0"], Gp if num >= 0 else Gn)
    want = sat(num / G, g["u_max"])
    close(u, want, scale=1e-9 + abs(want))
    assert np.sign(u) == np.sign(num) or u == 0.0


@PROFILE
@given(e=st.floats(-0.01, 0.01), e1=st.floats(-0.1, 0.1), e2=st.floats(-5.0, 5.0), j=st.floats(-100.0, 100.0),
       F=st.floats(-2000.0, 2000.0), eta=st.floats(1.0, 100.0), ksw=st.floats(0.1, 100.0), phi=st.floats(0.1, 10.0))
@pytest.mark.oracle("eq 33", "f:smc_numerator", by="numpy transcription")
def test_smc_numerator_is_eq33s_numerator(e, e1, e2, j, F, eta, ksw, phi):
    """The numerator whose sign selects G's branch (the firmware evaluates that branch only)."""
    g = {k: v for k, v in dict(SMC_GAINS, eta=eta, k_switch=ksw, phi_smc=phi).items() if k not in ("u_max", "M0")}
    (n,) = evaluate("smc_numerator", {"e": e, "e_1": e1, "e_2": e2, "xd_3": j, "F": F}, g)
    S = g["c1_smc"] * e + g["c2_smc"] * e1 + e2
    Sd = S - phi * sat(S / phi, 1.0)
    want = eta * Sd + g["c1_smc"] * e1 + g["c2_smc"] * e2 - F + j + ksw * sat(S / phi, 1.0)
    close(n, want, scale=1e-9 + abs(want))


@PROFILE
@given(vl=st.floats(-0.5, 0.5), al=st.floats(-5.0, 5.0), jerk=st.floats(-200.0, 200.0),
       F=st.floats(-2000.0, 2000.0), w_ff=st.floats(0.1, 1.0), w_fric=st.floats(0.1, 1.0),
       v_fric=st.floats(1e-3, 0.05))
@pytest.mark.oracle("eq 33", "f:feedforward_numerator", by="numpy transcription")
def test_feedforward_numerator(vl, al, jerk, F, w_ff, w_fric, v_fric):
    a_fric = 5.0
    g = {"w_ff": w_ff, "w_fric": w_fric, "v_fric": v_fric, "a_fric": a_fric}
    (n,) = evaluate("feedforward_numerator", {"xd_1": vl, "xd_2": al, "xd_3": jerk, "F": F}, g)
    dsat = al / v_fric if abs(vl) < v_fric else 0.0
    want = w_ff * (jerk - F) + w_fric * a_fric * dsat
    close(n, want, scale=abs(want) + 1e-9)


def test_every_controller_formula_has_an_oracle_here():
    """A new formula fails this until it gets its transcription above (the traceability
    matrix lists these tests as each formula's independent check)."""
    import sys

    tested = {name for name in dir(sys.modules[__name__]) if name.startswith("test_")}
    covered = {
        "difference", "filter53", "pressure_acceleration", "acceleration_blend", "tracking_errors",
        "sliding_surface", "boundary_layer", "fuzzy_input", "fuzzy_output", "initial_consequents",
        "alpha_update", "memberships_triangular", "memberships_gaussian", "stfsmc_ratio",
        "compensation_gain", "rho_update", "stfsmc_output", "feedforward_lead", "feedforward",
        "feedforward_kinematic", "control_sum", "stiction_preload", "valve_voltage", "pid_law", "smc_law",
        "switching_ratio", "integral_surface", "smc_numerator", "feedforward_numerator",
    }
    # Checked elsewhere by independent means: the STFSMC closed form against scikit-fuzzy and
    # quadrature (tests/test_fuzzy_stfsmc.py), the membership window against brute force
    # (tests/test_controller_reference.py::test_membership_window_holds_every_rule_that_fires).
    elsewhere = {"stfsmc_ufs", "membership_window_triangular"}
    assert set(FORMULAS) == covered | elsewhere, sorted(set(FORMULAS) ^ (covered | elsewhere))
    assert len(tested) >= len(covered)
