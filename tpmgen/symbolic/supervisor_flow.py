"""The supervisor's chamber-model check (docs/safety.md, "The flow check").

eq 20 read backwards: for chamber a of volume A (x + Delta),

    (x + Delta) / k dP_a/dt + x' P_a = (R T_s C_d C_0 w / A) f^_a(P_a) u,

and for chamber b of volume A (l - x + Delta) the same with the opposite sign of u:

    (l - x + Delta) / k dP_b/dt - x' P_b = -(R T_s C_d C_0 w / A) f^_b(P_b) u,

with f^ of eq 22-23 (f~ of eq 21) on the valve branch the sign of u selects. The left sides
need only what the supervisor measures: the position, its rate and the two pressures with
their rates. Both chambers see one spool, so their difference gives the valve opening the
pressures imply,

    u^ = (n_a - n_b) / (G (f^_a + f^_b)),   G = R T_s C_d C_0 w / A,

(the branch is the sign of n_a - n_b: air into a and out of b means u > 0). The command
says what u can be: the valve sees one of the last FLOW_WINDOW commands (the sample's own
period, the loop latency and the spool's response), each with a dead zone between none and
twice the rig's, so u lies in [u_lo, u_hi], the range of their openings. The deviation of
u^ from that range, low-passed, is judged against what the pressure sensors' noise alone
gives it (the bound below); every other model error of the envelope shrinks the range's
margin only. A deviation beyond the bound for FLOW_STEPS samples in a row is a flow that
does not follow the command: a stuck or offset spool, a cut cable, a leak or burst tube, a
lost supply, a pressure sensor or an encoder that contradicts the chambers' volumes.

The formulas are here once; tpmgen.reference.supervisor and templates/tpm_supervisor.c.j2
evaluate them in the same order (printed C, lambdified reference).
"""

from __future__ import annotations

import math

import sympy as sp

from tpmgen.symbolic import controller as sc
from tpmgen.symbolic import pneumatics as pn


def _sym(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


FLOW_WINDOW = 5      # commands the valve may be acting on: the sample's own, two of latency, two of spool
FLOW_STEPS = 3       # samples in a row beyond the bound
FLOW_SIGMAS = 5.0    # the bound in standard deviations of the low-passed noise
NOISE_FACTOR = 3.0   # pressure noise allowed, in multiples of the rig's (the envelope reaches 1500 Pa at 500)
DEAD_LENGTH_FACTOR = 1.5   # dead volume allowed, in multiples of the rig's (the envelope's 0.8-1.5)
DEAD_ZONE_FACTOR = 2.0     # dead zone allowed, in multiples of the rig's (the envelope's 0.05-0.30 V at 0.15)
FLOW_TAU_S = 0.01    # low-pass time constant of the deviation
FLOW_GAIN_ERROR = 0.5  # the valve's flow per opening may be 1.5 times the model's or 1/1.5 of it: the supply
                       # +-30 % (the robustness study's spread) and the chambers' dead volume +-30 %
PHI_FLOOR = 0.1      # the two paths' flow functions together count as at least this share of the choked supply's
# The volume check (a piston that moves while the encoder does not): the same opening's signed
# deviation over a longer low-pass, latched the first sample it passes its bound.
VOLUME_TAU_S = 0.05  # low-pass time constant of the signed deviation
LEAK_FACTOR = 2.0    # leakage allowed, in multiples of the rig's (the seals' and lands' figures are estimates)

# Inputs.
x_meas, x_prev = sc.x_meas, sc.x_prev
p_a, p_b = _sym("P_a"), _sym("P_b")
p_a_prev, p_b_prev = _sym("P_a_prev"), _sym("P_b_prev")
u_lo, u_hi = _sym("u_lo"), _sym("u_hi")
dev_prev = _sym("flow_dev_prev")
vol_prev = _sym("vol_dev_prev")
volts = _sym("V_cmd")

# Intermediates and outputs.
x_mid, v_mid = _sym("x_mid"), _sym("v_mid")
pa_mid, pb_mid = _sym("P_a_mid"), _sym("P_b_mid")
n_a, n_b = _sym("n_a"), _sym("n_b")
p_fill, p_exh = _sym("P_fill"), _sym("P_exh")
phi_fill, phi_exh = _sym("phi_fill"), _sym("phi_exh")
u_hat = _sym("u_hat")
lo_wide, hi_wide = _sym("u_lo_wide"), _sym("u_hi_wide")
phi_sum = _sym("phi_sum")
dev = _sym("flow_dev")
dev_next = _sym("flow_dev_next")
dev_bound = _sym("flow_bound")
spool_cmd = _sym("s_cmd")
open_narrow = _sym("u_open_narrow")
o_lo, o_hi = _sym("u_open_lo"), _sym("u_open_hi")
vol_dev = _sym("vol_dev")
vol_next = _sym("vol_dev_next")
vol_bound = _sym("vol_bound")

# Rig constants (named in the printed C, values attached per rig).
dead_length = sp.Symbol("Delta_rig", positive=True)
stroke = sp.Symbol("l_stroke", positive=True)
kappa = sp.Symbol("k_heat", positive=True)
gain_full = sp.Symbol("G_valve", positive=True)      # R T_s C_d C_0 w / A, (Pa m/s) per (Pa / sqrt(K))
p_supply = sp.Symbol("P_s_rig", positive=True)
p_exhaust = sp.Symbol("P_e_rig", positive=True)
t_supply = sp.Symbol("T_s_rig", positive=True)
t_chamber = sp.Symbol("T_c_rig", positive=True)
lam_f = sp.Symbol("lam_flow", positive=True)
noise_flow = sp.Symbol("N_flow", positive=True)       # the bound's numerator, Pa m/s
dz_wide = sp.Symbol("dz_flow", positive=True)         # the largest dead zone allowed, fraction of the half-span
flow_gain = sp.Symbol("c_gain", positive=True)        # FLOW_GAIN_ERROR
phi_floor = sp.Symbol("phi_floor", positive=True)     # PHI_FLOOR of the choked supply flow P_s / sqrt(T_s)
lam_v = sp.Symbol("lam_volume", positive=True)        # the volume check's low-pass pole
noise_volume = sp.Symbol("N_volume", positive=True)   # its bound's numerator: noise and leakage, Pa m/s
volume_ratio = sp.Symbol("c_volume", positive=True)   # N_volume / N_flow


def noise_flow_expr() -> sp.Expr:
    """The low-passed noise of n_a - n_b, FLOW_SIGMAS standard deviations of it, in Pa m/s.

    A reading is the pressure plus white noise of std sigma; one sample's n carries
    V / (k T) (e_k - e_(k-1)) with V the chamber's volume per area, at most l + c_D Delta.
    The low-pass y_k = lam y_(k-1) + (1 - lam) d_k of such differences has the variance
    (1 - lam)^2 sigma^2 2 / (1 + lam) (the sum of the geometric series of the weights'
    differences). n_a - n_b adds two independent chambers: sqrt 2."""
    sigma, lam, T, V, k = sp.symbols("sigma lam T V k", positive=True)
    one = V / (k * T) * sigma * (1 - lam) * sp.sqrt(2 / (1 + lam))
    return FLOW_SIGMAS * sp.sqrt(2) * one, (sigma, lam, T, V, k)


def supervisor_flow(k_value: float = 1.4) -> sc.Formula:
    """One actuator's pressures against the chamber model (eq 20-23): the opening u^ they
    imply, its low-passed deviation from the command's range [u_lo, u_hi] and its bound.
    ``k_value``: the rig's ratio of specific heats, a number (eq 21's constants then are numbers too)."""
    kk = sp.Float(k_value)

    def _flow(ratio):
        # The subsonic branch as the call of the plant's own block (tpm__flow_subsonic_expr):
        # one expm1 and one log1p per evaluation, where the inline expression prints each twice.
        return pn.opaque_subsonic(pn.flow_function(ratio, kk), kk)

    steps = (
        (x_mid, (x_meas + x_prev) / 2),
        (v_mid, (x_meas - x_prev) / sc.T),
        (pa_mid, (p_a + p_a_prev) / 2),
        (pb_mid, (p_b + p_b_prev) / 2),
        (n_a, (x_mid + dead_length) / kappa * (p_a - p_a_prev) / sc.T + v_mid * pa_mid),
        (n_b, (stroke - x_mid + dead_length) / kappa * (p_b - p_b_prev) / sc.T - v_mid * pb_mid),
        # eq 22-23: u > 0 fills a from the supply and exhausts b, u < 0 the reverse: the
        # filling chamber's f^ is the supply's flow into it, the exhausting one's its flow out.
        (p_fill, sp.Piecewise((pa_mid, n_a - n_b >= 0), (pb_mid, True))),
        (p_exh, sp.Piecewise((pb_mid, n_a - n_b >= 0), (pa_mid, True))),
        (phi_fill, p_supply * _flow(p_fill / p_supply) / sp.sqrt(t_supply)),
        (phi_exh, p_exh * _flow(p_exhaust / p_exh) / sp.sqrt(t_chamber)),
        # Where neither path can pass air (a chamber above the supply, the other at the exhaust)
        # the floor keeps u^ finite and widens the bound: the check is blind there.
        (phi_sum, sp.Max(phi_fill + phi_exh, phi_floor)),
        (u_hat, (n_a - n_b) / (gain_full * phi_sum)),
        # The flow's gain is known within a factor 1 + c_gain (the supply, the chambers' dead
        # volume): the range of g u over g in [1 / (1 + c), 1 + c].
        (lo_wide, sp.Min(u_lo * (1 + flow_gain), u_lo / (1 + flow_gain))),
        (hi_wide, sp.Max(u_hi * (1 + flow_gain), u_hi / (1 + flow_gain))),
        # The signed distance of u^ outside the range (negative inside it). The flow check takes
        # its positive part. The volume check takes it signed, so that the noise averages out in
        # its longer low-pass: a piston moving at v while the encoder reads it still leaves
        # -v (P_a + P_b) out of n_a - n_b, which moves u^ out of the range (where the valve
        # drives it, v has the opening's sign: u^ falls short of the range on the side of zero);
        # it runs while the encoder reading has not changed and restarts at 0 when it does (a
        # moving encoder carries its own v in n_a, n_b).
        (vol_dev, sp.Max(u_hat - hi_wide, lo_wide - u_hat)),
        (dev, sp.Max(vol_dev, 0)),
        (dev_next, lam_f * dev_prev + (1 - lam_f) * dev),
        (dev_bound, noise_flow / (gain_full * phi_sum)),
        (vol_next, sp.Piecewise((lam_v * vol_prev + (1 - lam_v) * vol_dev, sp.Eq(x_meas, x_prev)), (0, True))),
        # N_volume / (G phi_sum), as the flow bound's multiple (one division fewer).
        (vol_bound, dev_bound * volume_ratio),
    )
    return sc.Formula("supervisor_flow", (x_meas, x_prev, p_a, p_b, p_a_prev, p_b_prev, u_lo, u_hi, dev_prev,
                                          vol_prev), (),
                      steps, (u_hat, dev_next, dev_bound, vol_next, vol_bound), "eq 20-23 (docs/safety.md)",
                      "the valve opening the pressures imply, its low-passed deviation from the commands' range, "
                      "the bound the sensors' noise gives it, and the volume check's one-sided deviation (longer "
                      "low-pass) with its bound (noise and leakage)")


def supervisor_opening() -> sc.Formula:
    """The range of openings one command voltage can give: the spool command (saturated) with
    no dead zone, and with the widest dead zone allowed (tpmgen.symbolic.pneumatics.valve_opening)."""
    narrow = sp.sign(spool_cmd) * sp.Min(1, sp.Max(0, sp.Abs(spool_cmd) - dz_wide) / (1 - dz_wide))
    steps = (
        (spool_cmd, pn.spool_command(volts).subs({pn.V_c: sc.V_c, pn.V_max: sc.V_max, pn.V_min: sc.V_min})),
        (open_narrow, narrow),
        (o_lo, sp.Min(spool_cmd, open_narrow)),
        (o_hi, sp.Max(spool_cmd, open_narrow)),
    )
    return sc.Formula("supervisor_opening", (volts,), (), steps, (o_lo, o_hi), "eq 20 (valve opening; docs/safety.md)",
                      "the lowest and highest valve opening a command voltage can give (dead zone 0 to the widest "
                      "allowed)")


def leak_flow_bound(rig) -> float:
    """The most the rig's leakage moves n_a - n_b (Pa m/s), LEAK_FACTOR times: a mass flow m into
    a chamber adds R T m / A to its n; across the piston K_ab (P_a - P_b) leaves a and enters b
    (twice in the difference), each chamber loses K_e (P - P_e) to the atmosphere and
    K_n (2 P - P_s - P_e) through the valve's lands (tpmgen.symbolic.twin), every pressure
    difference at most P_s - P_e."""
    cyl, va, pm = rig.cylinder, rig.valve, rig.pneumatics
    k_sum = 2.0 * cyl.piston_leak_kg_per_s_pa + cyl.atmosphere_leak_kg_per_s_pa + 2.0 * va.null_leakage_kg_per_s_pa
    span = pm.supply_pressure_pa - pm.exhaust_pressure_pa
    return LEAK_FACTOR * pm.gas_constant_j_per_kg_k * pm.chamber_temperature_k * k_sum * span / rig.piston_area_m2


def volume_noise(rig) -> float:
    """The volume check's bound numerator (Pa m/s): FLOW_SIGMAS standard deviations of the noise
    of n_a - n_b low-passed at VOLUME_TAU_S (noise_flow_expr), plus leak_flow_bound."""
    pn_c = pn.constants(rig)
    T = rig.control_period_s
    expr, (sigma, lam_s, T_s, V_s, k_s) = noise_flow_expr()
    V = rig.geometry.stroke_m + DEAD_LENGTH_FACTOR * rig.pneumatics.dead_length_m
    noise = float(expr.subs({sigma: NOISE_FACTOR * rig.sensors.pressure_noise_std_pa,
                             lam_s: math.exp(-T / VOLUME_TAU_S), T_s: T, V_s: V, k_s: pn_c[pn.k]}))
    return noise + leak_flow_bound(rig)


def constants(rig) -> dict[sp.Symbol, float]:
    pn_c = pn.constants(rig)
    T = rig.control_period_s
    lam = math.exp(-T / FLOW_TAU_S)
    expr, (sigma, lam_s, T_s, V_s, k_s) = noise_flow_expr()
    V = rig.geometry.stroke_m + DEAD_LENGTH_FACTOR * rig.pneumatics.dead_length_m
    noise = float(expr.subs({sigma: NOISE_FACTOR * rig.sensors.pressure_noise_std_pa, lam_s: lam, T_s: T,
                             V_s: V, k_s: pn_c[pn.k]}))
    G = float((pn.R_gas * pn.T_s * pn.C_d * pn.C0_SYMBOL * pn.w / pn.A).subs(pn_c))
    va = rig.valve
    half = min(va.voltage_max_v - va.voltage_centre_v, va.voltage_centre_v - va.voltage_min_v)
    return {sc.T: T, dead_length: rig.pneumatics.dead_length_m, stroke: rig.geometry.stroke_m,
            kappa: pn_c[pn.k], gain_full: G, p_supply: pn_c[pn.P_s], p_exhaust: pn_c[pn.P_e],
            t_supply: pn_c[pn.T_s], t_chamber: pn_c[pn.T_a], lam_f: lam, noise_flow: max(noise, 1e-30),
            flow_gain: FLOW_GAIN_ERROR, lam_v: math.exp(-T / VOLUME_TAU_S), noise_volume: max(volume_noise(rig), 1e-30),
            volume_ratio: max(volume_noise(rig), 1e-30) / max(noise, 1e-30),
            phi_floor: PHI_FLOOR * pn_c[pn.P_s] / math.sqrt(pn_c[pn.T_s]),
            dz_wide: min(0.9, DEAD_ZONE_FACTOR * va.dead_zone_v / half),
            sc.V_c: va.voltage_centre_v, sc.V_max: va.voltage_max_v, sc.V_min: va.voltage_min_v}


def formulas(rig) -> dict[str, sc.Formula]:
    consts = constants(rig)
    out = {}
    for make in (lambda: supervisor_flow(rig.pneumatics.specific_heat_ratio), supervisor_opening):
        f = make()
        used = set().union(*(ex.free_symbols for _, ex in f.steps))
        pairs = tuple((c, float(v)) for c, v in consts.items() if c in used)
        out[f.name] = sc.Formula(f.name, f.inputs, f.gains, f.steps, f.outputs, f.equation, f.doc, pairs)
    return out
