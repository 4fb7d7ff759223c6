"""Every per-step formula of the three controllers, as sympy expressions (eq 31-49, 53).

Each formula is a small named function of named symbols: ``inputs`` are signals and state
of one actuator, ``gains`` are runtime gains (the firmware keeps them in a gain struct whose
defaults come from the rig file, see :func:`gain_values`), and rig constants (the control
period T, the voltage range) stay named symbols whose values :func:`controller_formulas`
attaches (``Formula.constants``). A formula is an ordered list of assignments, so a
multi-step formula (u_fs, the PID) keeps readable, named intermediates that the C printer
can reproduce.

The structure around these formulas (the loop over rules, the sort and switch-point
evaluation of Karnik-Mendel, the order of state updates) is not a formula; it is written in
tpmgen.reference.controller and tpmgen.reference.fuzzy and mirrored by the C templates.
docs/controller.md gives the per-step algorithm.
"""

from __future__ import annotations


from dataclasses import dataclass, field

import sympy as sp

from tpmgen.controller_config import gain_values as cc_gain_values
from tpmgen.controller_config import gains_table
from tpmgen.controller_config import rule_base as cc_rule_base
from tpmgen.symbolic import compensator as comp
from tpmgen.symbolic import fuzzy as sf
from tpmgen.symbolic import pneumatics as pn

# --------------------------------------------------------------------------- symbols

def _sym(name: str, **assumptions) -> sp.Symbol:
    return sp.Symbol(name, real=True, **assumptions)


def _gain(name: str) -> sp.Symbol:
    """A runtime gain's symbol, its sign assumption taken from the gains table's range."""
    lo, _, lo_open, _ = gains_table()[name].range
    if lo > 0 or (lo == 0 and lo_open):
        return _sym(name, positive=True)
    return _sym(name, nonnegative=True) if lo >= 0 else _sym(name)


def gain_symbols() -> dict[str, sp.Symbol]:
    """Every runtime gain's symbol, by name (equal to the ones the formulas use)."""
    return {n: _gain(n) for n in gains_table()}


# Signals and state (one actuator).
x_meas = _sym("x")                 # encoder position, m
x_prev = _sym("x_prev")            # previous encoder position, m
sig_in = _sym("y_in")              # filter input (eq 53)
sig_in_prev = _sym("y_in_prev")
sig_out_prev = _sym("y_out_prev")
vel = _sym("v")                    # filtered velocity, m/s
acc = _sym("a")                    # filtered acceleration, m/s^2
xd, xd1, xd2, xd3 = _sym("x_d"), _sym("xd_1"), _sym("xd_2"), _sym("xd_3")  # reference and its rates
e, e1, e2 = _sym("e"), _sym("e_1"), _sym("e_2")      # e, e', e'' (eq 31)
S = _sym("S")                      # sliding surface (eq 32), m/s^2
S_delta = _sym("S_delta")          # boundary-layer distance (eq 33, Properties 1-2)
x_fz = _sym("x_fz")                # scaled fuzzy input
y_l, y_r = _sym("y_l"), _sym("y_r")
u_fz = _sym("u_fz")
alpha = _sym("alpha")              # one consequent end point
xi = _sym("xi")                    # its KM weight (xi_l or xi_r entry, eq 39-40)
k_ratio = sf.k_sym                 # k = S / Phi
u_fs = _sym("u_fs")
k_c = _sym("k_c")
rho = _sym("rho")
u_comp = _sym("u_comp")
u_raw = _sym("u_raw")
u = _sym("u")                      # normalised valve opening command in [-1, 1]
volts = _sym("V")
spool = _sym("s_cmd")              # spool command after dead-zone compensation
integ = _sym("I")                  # PID integral state (its contribution to u)
F_model, G_pos, G_neg = _sym("F"), _sym("G_pos", positive=True), _sym("G_neg", positive=True)
smc_num = _sym("N")
u_ff = _sym("u_ff")                # model feed-forward (interpretation of eq 33, optional)

# Runtime gains. Name -> rig key (``derived:`` marks values computed from the rig).
c1, c2 = _gain("c1"), _gain("c2")
phi = _gain("phi")
filter_pole = _gain("filter_pole")
g_s, g_u = _gain("g_s"), _gain("g_u")
eta1, alpha_max = _gain("eta1"), _gain("alpha_max")
alpha_slope, alpha_spread = _gain("alpha_slope"), _gain("alpha_spread")
eta2, rho_max = _gain("eta2"), _gain("rho_max")
M0, M2 = _gain("M0"), _gain("M2")
u_max = _gain("u_max")
dz_frac, u_blend = _gain("dz_frac"), _gain("u_blend")
u_blend_pid, u_blend_smc = _gain("u_blend_pid"), _gain("u_blend_smc")
blend = _sym("blend", positive=True)   # the running law's u_blend, u_blend_pid or u_blend_smc
kp, ki, kd, kff = (_gain(n) for n in ("kp", "ki", "kd", "kff"))
i_max = _gain("i_max")
eta_smc, k_switch = _gain("eta"), _gain("k_switch")
c1_smc, c2_smc, phi_smc = _gain("c1_smc"), _gain("c2_smc"), _gain("phi_smc")
w_ff, w_fric = _gain("w_ff"), _gain("w_fric")
v_fric, a_fric = _gain("v_fric"), _gain("a_fric")
tau_ff = _gain("tau_ff")
k_ffv, k_ffa = _gain("k_ffv"), _gain("k_ffa")
# Pressure-based acceleration estimate (docs/controller.md, step 1.7): its weight, the pole
# and gain of its slow correction towards the encoder estimate, the friction scale and the
# stick velocity; the model values are the rig's (derived gains, adjustable on the target).
w_pa, lam_pa, k_pa = _gain("w_pa"), _gain("lam_pa"), _gain("k_pa")
kappa_pa, v_stick = _gain("kappa_pa"), _gain("v_stick")
# The SMC's own estimate gains (``[controller.smc.acceleration]``; the shared ones when the
# table is absent): applied in place of the shared five while the SMC runs, as each law has
# its own blend (SMC_ESTIMATE maps each shared gain to the SMC's).
w_pa_smc, lam_pa_smc, k_pa_smc, kappa_pa_smc, v_stick_smc = (
    _gain(n) for n in ("w_pa_smc", "lam_pa_smc", "k_pa_smc", "kappa_pa_smc", "v_stick_smc"))
SMC_ESTIMATE = {w_pa: w_pa_smc, lam_pa: lam_pa_smc, k_pa: k_pa_smc, kappa_pa: kappa_pa_smc, v_stick: v_stick_smc}
area_est, m_est = _gain("area_est"), _gain("m_est")
fv_est, fc_est, fs_est = (_gain(n) for n in ("fv_est", "fc_est", "fs_est"))
p_a_meas, p_b_meas = _sym("P_a", positive=True), _sym("P_b", positive=True)
# Breakaway preload (docs/controller.md, step 5d): each law's gain, as with the blend; the
# target's reference speed scale and the velocity window are shared.
k_st, k_st_pid, k_st_smc = (_gain(n) for n in ("k_st", "k_st_pid", "k_st_smc"))
st_gain = _sym("st_gain", nonnegative=True)   # the running law's k_st, k_st_pid or k_st_smc
v_st, v_win = _gain("v_st"), _gain("v_win")
# The smooth, latency-tolerant AIT2FC-STFSMC (``[controller.smooth]``, docs/controller.md
# "The smooth law"): its own surface, boundary layer, output scale, eq 48 and eq 49 bounds and
# dead-zone blend (applied in place of the shared ones while it runs, SMOOTH_OWN), an integral
# term z of the surface with its clamp, and the switching term's own boundary layer.
c1_sm, c2_sm, phi_sm = _gain("c1_sm"), _gain("c2_sm"), _gain("phi_sm")
g_u_sm, M2_sm, rho_max_sm = _gain("g_u_sm"), _gain("M2_sm"), _gain("rho_max_sm")
u_blend_sm = _gain("u_blend_sm")
c0_sm, z_max_sm, phi_sw_sm = _gain("c0_sm"), _gain("z_max_sm"), _gain("phi_sw_sm")
SMOOTH_OWN = {c1: c1_sm, c2: c2_sm, phi: phi_sm, g_u: g_u_sm, M2: M2_sm, rho_max: rho_max_sm, u_blend: u_blend_sm}
s_int = _sym("z")                  # the smooth law's integral term of the surface, m/s^2


# The gains table (tpmgen.controller_config.gains_table: each gain's rig key and valid range,
# declared once with its rig field) as the maps the symbolic layer and the printers read.
GAIN_KEYS: dict[str, str] = {n: g.key for n, g in gains_table().items()}

# Every runtime gain's valid range: (low, high, low open, high open). The firmware's
# tpm_controller_init and tpm_controller_set_gains reject a gain outside it (TPM_E_GAINS), the
# reference's set_gains too, and `rig check` refuses a rig whose gains leave it. The bounds hold
# every tuned and envelope value with room; upper bounds keep every product of the step finite
# in float, and M0 >= 1 keeps M0^2 (a divisor) away from 0.
GAIN_RANGES: dict[str, tuple[float, float, bool, bool]] = {n: g.range for n, g in gains_table().items()}


def gain_in_range(name: str, value: float) -> bool:
    """Whether one gain's value lies inside its GAIN_RANGES entry (NaN never does)."""
    lo, hi, lo_open, hi_open = GAIN_RANGES[name]
    above = value > lo if lo_open else value >= lo
    below = value < hi if hi_open else value <= hi
    return bool(above and below)


def gain_range_text(name: str) -> str:
    lo, hi, lo_open, hi_open = GAIN_RANGES[name]
    return f"{'(' if lo_open else '['}{lo!r}, {hi!r}{')' if hi_open else ']'}"


def gains_problems(values: dict) -> list[str]:
    """Every gain (symbol or name -> value) outside its range, and the cross-field condition
    w_l <= w_u (the lower membership inside the upper), as messages."""
    named = {str(k): float(v) for k, v in values.items()}
    out = [f"{n} = {v!r}: expected in {gain_range_text(n)} ({GAIN_KEYS[n]})"
           for n, v in named.items() if n in GAIN_RANGES and not gain_in_range(n, v)]
    if "w_l" in named and "w_u" in named and not named["w_l"] <= named["w_u"]:
        out.append(f"w_l = {named['w_l']!r}: expected <= w_u = {named['w_u']!r}")
    return out


# Rig constants; controller_formulas(rig) attaches their values.
T = sp.Symbol("T", positive=True)                      # control period, s
V_min, V_max, V_c = sp.symbols("V_min V_max V_c", real=True)


# --------------------------------------------------------------------------- Formula


@dataclass(frozen=True)
class Formula:
    """Ordered assignments ``steps`` computing ``outputs`` from ``inputs`` and ``gains``."""
    name: str
    inputs: tuple[sp.Symbol, ...]
    gains: tuple[sp.Symbol, ...]
    steps: tuple[tuple[sp.Symbol, sp.Expr], ...]
    outputs: tuple[sp.Symbol, ...]
    equation: str
    doc: str
    # Rig constants used by the steps, with their values (kept as symbols in the expressions
    # so that the printed C names them; see controller_formulas).
    constants: tuple[tuple[sp.Symbol, float], ...] = ()
    _fns: list = field(default_factory=list, compare=False, repr=False)

    def expressions(self, bake: bool = False) -> dict[sp.Symbol, sp.Expr]:
        """Each output as one expression in inputs and gains (intermediates substituted;
        with ``bake`` the rig constants too)."""
        env: dict[sp.Symbol, sp.Expr] = {}
        for name, expr in self.steps:
            env[name] = expr.subs(env)
        out = {o: env[o] for o in self.outputs}
        if bake:
            out = {o: ex.subs(dict(self.constants)) for o, ex in out.items()}
        return out


def _sat(v: sp.Expr, lim: sp.Expr) -> sp.Expr:
    return sp.Min(lim, sp.Max(-lim, v))


# --------------------------------------------------------------------------- measurement path


def difference() -> Formula:
    d = _sym("d")
    return Formula("difference", (sig_in, sig_in_prev), (), ((d, (sig_in - sig_in_prev) / T),), (d,), "sec 6",
                   "backward difference over one control period (velocity from position, "
                   "acceleration from filtered velocity)")


def filter53() -> Formula:
    y = _sym("y_out")
    b = (1 - filter_pole) / 2
    return Formula("filter53", (sig_in, sig_in_prev, sig_out_prev), (filter_pole,),
                   ((y, filter_pole * sig_out_prev + b * (sig_in + sig_in_prev)),), (y,), "eq 53",
                   "y(i) = a y(i-1) + b [x(i) + x(i-1)], b = (1 - a)/2 for unit DC gain (paper: a = 0.7, b = 0.15)")


def pressure_acceleration() -> Formula:
    """The piston's acceleration from the measured chamber pressures (eq 20, second row, with
    eq 24's friction): no differencing, so no lag. Friction is the rig's, scaled by kappa
    (kappa < 1 keeps the estimate from subtracting more friction than a lighter-running
    actuator has). Below the stick velocity the piston is taken as stuck while the pressure
    force stays within the static friction, else as breaking away against Coulomb friction."""
    f_p, a_model = _sym("F_p"), _sym("a_model")
    return Formula(
        "pressure_acceleration", (p_a_meas, p_b_meas, vel),
        (area_est, m_est, fv_est, fc_est, fs_est, kappa_pa, v_stick),
        ((f_p, pn.applied_force().xreplace({pn.A: area_est, pn.x3: p_a_meas, pn.x4: p_b_meas})),
         # One expression, so that the C evaluates only the branch it takes (the same
         # arithmetic in each branch as two separate steps would have).
         (a_model, sp.Piecewise(
             (sp.Piecewise((0, sp.Abs(f_p) <= kappa_pa * fs_est),
                           ((f_p - kappa_pa * fc_est * sp.sign(f_p)) / m_est, True)), sp.Abs(vel) < v_stick),
             ((f_p - fv_est * vel - kappa_pa * fc_est * sp.sign(vel)) / m_est, True)))),
        (a_model,), "eq 20, 24 (estimate)",
        "a_model = (A (P_a - P_b) - K_f v - kappa K_c sgn v) / M sliding; 0 or breakaway below v_stick")


def acceleration_blend() -> Formula:
    """The acceleration used in e'': the pressure estimate plus a slow correction c (a
    first-order low-pass, pole lam, of the encoder estimate minus the pressure estimate), so
    the pressure estimate's bias from model error fades; mixed with the eq 53 estimate by
    w_pa. w_pa = 0 gives the eq 53 estimate exactly (the paper)."""
    a_model, c_prev, c_next, a_used = _sym("a_model"), _sym("c_prev"), _sym("c_next"), _sym("a_used")
    return Formula(
        "acceleration_blend", (acc, a_model, c_prev), (w_pa, lam_pa, k_pa),
        ((c_next, lam_pa * c_prev + (1 - lam_pa) * (acc - a_model)),
         (a_used, (1 - w_pa) * acc + w_pa * (a_model + k_pa * c_next))),
        (c_next, a_used), "sec 6 (estimate)",
        "c = lam c + (1 - lam)(a_enc - a_model); a = (1 - w_pa) a_enc + w_pa (a_model + k_pa c)")


def tracking_errors() -> Formula:
    return Formula("tracking_errors", (xd, xd1, xd2, x_meas, vel, acc), (),
                   ((e, xd - x_meas), (e1, xd1 - vel), (e2, xd2 - acc)), (e, e1, e2), "eq 31",
                   "e = x_d - x and its first two derivatives from the filtered rates")


def sliding_surface() -> Formula:
    return Formula("sliding_surface", (e, e1, e2), (c1, c2), ((S, c1 * e + c2 * e1 + e2),), (S,), "eq 32",
                   "S = c1 e + c2 e' + e'' (n = 3); s^2 + c2 s + c1 Hurwitz for c1, c2 > 0")


def integral_surface() -> Formula:
    """The smooth law's integral term (docs/controller.md, "The smooth law"): z = sat(z + T c0
    e) on [-z_max, z_max], added to eq 32's surface, S_i = c1 e + c2 e' + e'' + z. With the
    surface's poles placed below the latency-limited bandwidth, a steady error no longer
    needs a large S to hold the opening that friction and the flow gain's spread ask for; the
    clamp bounds z's share of S (anti-windup). c0 = 0 leaves S unchanged."""
    z_next, S_i = _sym("z_next"), _sym("S_i")
    return Formula("integral_surface", (S, e, s_int), (c0_sm, z_max_sm),
                   ((z_next, _sat(s_int + T * c0_sm * e, z_max_sm)), (S_i, S + z_next)),
                   (z_next, S_i), "eq 32 (extension)",
                   "z = sat(z + T c0 e) on [-z_max, z_max]; S_i = S + z")


def boundary_layer() -> Formula:
    # S - Phi above the layer, S + Phi below it, exactly 0 inside (Property 2). The same value
    # as max(S - Phi, 0) + min(S + Phi, 0) for every finite S (the other term is an exact
    # +0 there, and the taken one is nonzero), with one subtraction or addition and no sum.
    return Formula("boundary_layer", (S,), (phi,),
                   ((S_delta, sp.Piecewise((S - phi, S > phi), (S + phi, S < -phi), (0, True))),), (S_delta,),
                   "eq 33, Properties 1-2",
                   "S_delta = S - Phi sat(S / Phi)")


# --------------------------------------------------------------------------- AIT2FC


def fuzzy_input() -> Formula:
    return Formula("fuzzy_input", (S,), (g_s,), ((x_fz, sf.scaled_input(S, g_s)),), (x_fz,), "eq 37",
                   "scaled, saturated fuzzy input x = sat(g_s S)")


def memberships(shape: str) -> Formula:
    upper, lower = sf.membership_pair(shape)
    mu_u, mu_l = _sym("mu_upper"), _sym("mu_lower")
    return Formula(f"memberships_{shape}", (sf.x_in, sf.centre), (sf.width_upper, sf.width_lower, sf.height_lower),
                   ((mu_u, upper), (mu_l, lower)), (mu_u, mu_l), "eq 37, 39-40",
                   f"upper and lower {shape} membership of the rule centred on c")


# Per-rule factors of a rule base of its own (tpmgen.controller_config.rule_base).
factor_upper = _sym("f_u", positive=True)     # upper half-width (sigma) = w_u f_u
factor_lower = _sym("f_l", positive=True)     # lower half-width (sigma) = w_l f_l
factor_height = _sym("f_h", positive=True)    # lower height = h_l f_h


def _exact_fraction(v: float) -> sp.Rational:
    """A rig number as the short fraction it is the double of (1/2, 1/3), else exactly."""
    from fractions import Fraction

    f = Fraction(v).limit_denominator(10**6)
    if float(f) != v:
        f = Fraction(v)
    return sp.Rational(f.numerator, f.denominator)


# The formula of a rule base of its own. It is in the firmware of such a rig only, not in the
# default rig's that docs/traceability.md covers (scripts/traceability.py lists the Formula
# calls with a literal name); its oracle is tests/test_ait2fc_layout.py, its equivalence
# firmware_tests/test_compensator_firmware.py.
MEMBERSHIPS_LAYOUT = "memberships_layout"


def memberships_layout(rb) -> Formula:
    """Upper and lower membership of one rule of a rule base of its own: centre c, upper
    half-width (sigma) w_u f_u, lower w_l f_l with height h_l f_h, in the rule base's shape.
    f_l <= f_u and f_h <= 1 (rig check) with w_l <= w_u and h_l <= 1 (the gains' checks)
    keep the lower membership inside the upper."""
    mu_u, mu_l = _sym("mu_upper"), _sym("mu_lower")
    x, c = sf.x_in, sf.centre
    wu, wl, hl = sf.width_upper * factor_upper, sf.width_lower * factor_lower, sf.height_lower * factor_height
    if rb.shape == "trapezoidal":
        top = _exact_fraction(rb.top_fraction)
        upper, lower = sf.trapezoidal(x, c, wu, top=top), sf.trapezoidal(x, c, wl, hl, top=top)
        what = f"trapezoidal (top {rb.top_fraction!r} of the half-width)"
    elif rb.shape == "triangular":
        upper, lower, what = sf.triangular(x, c, wu), sf.triangular(x, c, wl, hl), "triangular"
    else:
        upper, lower, what = sf.gaussian(x, c, wu), sf.gaussian(x, c, wl, hl), "gaussian"
    return Formula(MEMBERSHIPS_LAYOUT, (x, c, factor_upper, factor_lower, factor_height),
                   (sf.width_upper, sf.width_lower, sf.height_lower),
                   ((mu_u, upper), (mu_l, lower)), (mu_u, mu_l), "eq 37, 39-40",
                   f"upper and lower {what} membership of the rule centred on c, widths w_u f_u and w_l f_l, "
                   "lower height h_l f_h")


def membership_window(n_rules: int) -> Formula:
    """The rules whose triangular upper membership can be nonzero at x (a superset of those
    that fire; the lower membership lies inside the upper, w_l <= w_u and h_l <= 1, so it
    holds those of the lower ones too): the controller evaluates the memberships, type
    reduction and adaptation of these rules only. A rule outside has zero upper and lower
    membership, so it adds exact zeros to every sum of type reduction, gets xi = 0 and is
    not adapted (alpha + 0, already inside its bound): the results are those of the
    reference's loops over all rules (docs/codegen.md)."""
    lo, hi = _sym("r_first"), _sym("r_last")
    first, last = sf.triangular_window(sf.x_in, sf.width_upper, n_rules)
    return Formula("membership_window_triangular", (sf.x_in,), (sf.width_upper,),
                   ((lo, first), (hi, last)), (lo, hi), "eq 37, 39-40",
                   "first and last rule (truncated to integers) that can fire at x, triangular memberships")


def fuzzy_output() -> Formula:
    return Formula("fuzzy_output", (y_l, y_r), (g_u,), ((u_fz, g_u * (y_l + y_r) / 2),), (u_fz,), "eq 38",
                   "u_fz = g_u (y_l + y_r) / 2")


def initial_consequents() -> Formula:
    a_l, a_r = _sym("alpha_l0"), _sym("alpha_r0")
    return Formula("initial_consequents", (sf.centre,), (alpha_slope, alpha_spread, alpha_max),
                   ((a_l, _sat(alpha_slope * sf.centre - alpha_spread, alpha_max)),
                    (a_r, _sat(alpha_slope * sf.centre + alpha_spread, alpha_max))),
                   (a_l, a_r), "eq 37",
                   "initial consequent interval of the rule centred on c: slope c -+ spread, within the bound")


def alpha_update() -> Formula:
    a_new = _sym("alpha_next")
    # eq 38: u_fz = (alpha_l . xi_l + alpha_r . xi_r) / 2, so xi of eq 41 is half a KM weight.
    return Formula("alpha_update", (alpha, xi, S_delta), (eta1, alpha_max),
                   ((a_new, _sat(alpha + T * eta1 * S_delta * xi / 2, alpha_max)),), (a_new,), "eq 41",
                   "explicit Euler step of alpha' = eta1 S_delta xi, then projection onto [-alpha_max, alpha_max]")


# --------------------------------------------------------------------------- STFSMC


def stfsmc_ufs() -> Formula:
    k_sat, s, j, t = _sym("k_sat"), _sym("s_k"), _sym("j_k"), _sym("t_k")
    return Formula("stfsmc_ufs", (k_ratio,), (),
                   ((k_sat, sp.Min(1, sp.Max(-1, k_ratio))),
                    (s, 3 * (k_sat + 1)),
                    # s = 3 (sat(k) + 1) is in [0, 6] (sat(k) >= -1 exactly in floating point)
                    (j, sp.Min(sf.floor_small(s), 5)),
                    (t, s - j),
                    (u_fs, sf.ufs_firmware_in_t(k_sat, t))),
                   (u_fs,), "eq 44-46",
                   "closed form of eq 44 (= eq 45-46 corrected): s = 3 (sat(k) + 1), j = min(floor(s), 5), "
                   "t = s - j, u_fs = -sat(k) - t (t - 1)(2t - 1) / (6 (1 + t - t^2))")


def stfsmc_ufs_for(layout: "comp.Layout | None" = None) -> Formula:
    """u_fs for a rig's compensator layout: the paper's closed form above for the paper's
    layout (the same function as the general derivation gives, tests/test_compensator.py),
    else the steps tpmgen.symbolic.compensator derives for the layout."""
    if layout is None or comp.is_paper(layout):
        return stfsmc_ufs()
    steps, account = comp.ufs_steps(layout, k_ratio, u_fs)
    return Formula("stfsmc_ufs", (k_ratio,), (), steps, (u_fs,), "eq 44-46", f"u_fs(k) of eq 44 for the rig's layout; {account}")


def stfsmc_ratio() -> Formula:
    return Formula("stfsmc_ratio", (S,), (phi,), ((k_ratio, S / phi),), (k_ratio,), "eq 45-46", "k = S / Phi")


def switching_ratio() -> Formula:
    return Formula("switching_ratio", (S,), (phi_sw_sm,), ((k_ratio, S / phi_sw_sm),), (k_ratio,),
                   "eq 45-46 (smooth law)",
                   "k = S / Phi_sw: the switching term's own boundary layer (the smooth law)")


def compensation_gain() -> Formula:
    return Formula("compensation_gain", (S_delta,), (M0, M2),
                   ((k_c, M2 * sp.Abs(S_delta) / (2 * M0**2)),), (k_c,), "eq 48",
                   "k_c = M2 |S_delta| / (2 M0^2)")


def rho_update() -> Formula:
    r_new = _sym("rho_next")
    return Formula("rho_update", (rho, S_delta), (eta2, rho_max),
                   ((r_new, sp.Min(rho_max, sp.Max(0, rho + T * eta2 * sp.Abs(S_delta)))),), (r_new,), "eq 49",
                   "explicit Euler step of rho' = eta2 |S_delta|, then projection onto [0, rho_max]")


def stfsmc_output() -> Formula:
    return Formula("stfsmc_output", (k_c, rho, u_fs), (), ((u_comp, -(k_c + rho) * u_fs),), (u_comp,), "eq 47",
                   "u_comp = -(k_c + rho) u_fs")


def feedforward_lead() -> Formula:
    """The reference a lead time tau_ff ahead (first-order Taylor step), for the feed-forward
    only: it makes up for the half period of zero-order hold and the valve's spool lag that
    delay the flow u_ff asks for. tau_ff = 0 leaves the reference unchanged."""
    xl, vl, al = _sym("x_lead"), _sym("v_lead"), _sym("a_lead")
    return Formula("feedforward_lead", (xd, xd1, xd2, xd3), (tau_ff,),
                   ((xl, xd + tau_ff * xd1), (vl, xd1 + tau_ff * xd2), (al, xd2 + tau_ff * xd3)),
                   (xl, vl, al), "eq 33 (interpretation)",
                   "x_d, x_d', x_d'' a lead time tau_ff ahead, by one Taylor step")


N_ff = _sym("N_ff")


def _feedforward_numerator_steps():
    """The feed-forward's numerator N_ff, whose sign selects the valve branch of G: the steps
    of ``feedforward`` and ``feedforward_numerator`` alike (the same expressions)."""
    dsat = sp.Piecewise((xd2 / v_fric, sp.Abs(xd1) < v_fric), (0, True))
    return ((N_ff, w_ff * (xd3 - F_model) + w_fric * a_fric * dsat),)


def feedforward_numerator() -> Formula:
    """N_ff of ``feedforward`` alone, computed by the same steps: its sign says which valve
    branch's G the feed-forward divides by, so that the firmware evaluates that branch's G
    only (the other's flow functions are never used)."""
    return Formula("feedforward_numerator", (xd1, xd2, xd3, F_model), (w_ff, w_fric, v_fric, a_fric),
                   _feedforward_numerator_steps(), (N_ff,), "eq 33 (interpretation)",
                   "the reference feed-forward's numerator N_ff (its sign selects G's valve branch)")


def feedforward() -> Formula:
    """The part of u* (eq 33) that the nominal model and the reference give without
    feedback: u_ff = [w_ff (x_d''' - F) + w_fric a_fric d/dt sat(x_d'/v_fric)] / G, F and G
    of eq 29-30 evaluated at the reference (x_d, x_d') and the measured pressures. The second
    term is the known part of d(x): the rate of a Coulomb friction force Fc sat(x'/v_fric)
    along the reference, a_fric = Fc / M. G is that of the valve branch the numerator's sign
    selects, floored at M0 (as in the SMC baseline). w_ff = w_fric = 0 gives u_ff = 0: the
    paper's plain form."""
    G_sel = _sym("G_ff")
    return Formula("feedforward", (xd1, xd2, xd3, F_model, G_pos, G_neg), (w_ff, w_fric, v_fric, a_fric, M0),
                   (*_feedforward_numerator_steps(),
                    (G_sel, sp.Max(M0, sp.Piecewise((G_pos, N_ff >= 0), (G_neg, True)))),
                    (u_ff, N_ff / G_sel)),
                   (u_ff,), "eq 33 (interpretation)",
                   "reference feed-forward from the nominal model: [w_ff (x_d''' - F) + w_fric (Fc/M) "
                   "d/dt sat(x_d'/v_fric)] / G")


def feedforward_kinematic() -> Formula:
    """Adds the opening a motion along the reference needs, proportional to its velocity and
    acceleration: u_ff = u_model + k_ffv x_d' + k_ffa x_d'' (at the lead). A steady motion at
    v needs a flow ~ v/v_full of the full-open flow, which the single-input AIT2FC can only
    give from a nonzero S, i.e. a tracking error proportional to v. All gains 0 give 0."""
    u_model, vl, al = _sym("u_model"), _sym("v_lead"), _sym("a_lead")
    return Formula("feedforward_kinematic", (u_model, vl, al), (k_ffv, k_ffa),
                   ((u_ff, u_model + k_ffv * vl + k_ffa * al),), (u_ff,), "eq 33 (interpretation)",
                   "u_ff = u_model + k_ffv x_d' + k_ffa x_d'' (velocity and acceleration feed-forward)")


def control_sum() -> Formula:
    # (u_fz + u_comp) + u_ff: with u_ff = 0 this is the paper's sum, bit for bit.
    return Formula("control_sum", (u_fz, u_comp, u_ff), (u_max,), ((u, _sat(u_fz + u_comp + u_ff, u_max)),), (u,),
                   "eq 36", "u = sat(u_fz + u_comp + u_ff) on [-u_max, u_max] (u_ff = 0: eq 36 as printed)")


def stiction_preload() -> Formula:
    """Breakaway preload, after any law: while the piston is at rest (v within v_win) and
    the reference moves, the opening grows with the pressure force still missing to the
    breakaway force in the reference's direction, F_t = kappa K_s sat(x_d' / v_st). A piston
    held by static friction does not move until |A (P_a - P_b)| passes K_s, and the law's
    own output, driven by a tracking error that the slow reference builds up slowly, takes
    long to build that force (docs/controller.md). It acts only while the pressure force
    falls short of F_t in the target's direction; it fades out as the piston moves; and
    st_gain = 0 leaves u unchanged (the C then evaluates nothing of it)."""
    f_p, f_t, f_e, w_v, u_out = _sym("F_p"), _sym("F_t"), _sym("F_e"), _sym("w_v"), _sym("u_st")
    return Formula(
        "stiction_preload", (u, xd1, vel, p_a_meas, p_b_meas, st_gain), (v_st, v_win, fs_est, kappa_pa, area_est, u_max),
        ((f_p, pn.applied_force().xreplace({pn.A: area_est, pn.x3: p_a_meas, pn.x4: p_b_meas})),
         (f_t, fs_est * kappa_pa * _sat(xd1 / v_st, 1)),
         (f_e, f_t - f_p),
         (w_v, sp.Max(0, 1 - sp.Abs(vel) / v_win)),
         (u_out, sp.Piecewise((_sat(u + st_gain * w_v * f_e, u_max), f_e * f_t > 0), (u, True)))),
        (u_out,), "friction (eq 24), output stage",
        "u + k_st max(0, 1 - |v|/v_win) (F_t - A (P_a - P_b)) while that pushes towards "
        "F_t = kappa K_s sat(x_d'/v_st), saturated; else u")


# --------------------------------------------------------------------------- output stage


def valve_voltage() -> Formula:
    """Opening u -> spool command (inverse of the valve's dead zone, blended in over
    |u| < blend so the command stays continuous) -> voltage, then clamped to the range.
    blend is an input: each law has its own (u_blend, u_blend_pid, u_blend_smc)."""
    s_cmd = (1 - dz_frac) * u + dz_frac * _sat(u / blend, 1)
    v_raw = _sym("V_raw")
    return Formula("valve_voltage", (u, blend), (dz_frac,),
                   ((spool, s_cmd),
                    (v_raw, sp.Piecewise((V_c + spool * (V_max - V_c), spool >= 0), (V_c + spool * (V_c - V_min), True))),
                    (volts, sp.Min(V_max, sp.Max(V_min, v_raw)))),
                   (volts,), "sec 2, 6",
                   "valve voltage for the opening u: centre +- spool command times the half span, "
                   "with dead-zone compensation dz_frac (0 when off)")


# --------------------------------------------------------------------------- baselines


def pid_law() -> Formula:
    """PID on e with the derivative e' from the shared eq 53 path, a reference-velocity
    feed-forward, and anti-windup: the integral is clamped to +-i_max and frozen while the
    output is saturated in the direction the error would push it."""
    u_unsat, i_next = _sym("u_unsat"), _sym("I_next")
    windup = sp.And(sp.Abs(u_unsat) >= u_max, e * u_unsat > 0)
    return Formula("pid_law", (e, e1, xd1, integ), (kp, ki, kd, kff, i_max, u_max),
                   ((u_unsat, kp * e + integ + kd * e1 + kff * xd1),
                    (u, _sat(u_unsat, u_max)),
                    (i_next, sp.Piecewise((integ, windup), (_sat(integ + T * ki * e, i_max), True)))),
                   (u, i_next), "baseline",
                   "u = sat(kp e + I + kd e' + kff x_d'); I += T ki e unless winding up, clamped to +-i_max")


def _smc_numerator_steps():
    """eq 33's numerator N (with the SMC's own surface), whose sign selects the valve branch
    of G: the steps of ``smc_law`` and ``smc_numerator`` alike (the same expressions)."""
    S_s, Sd_s = _sym("S_smc"), _sym("S_delta_smc")
    num = eta_smc * Sd_s + c1_smc * e1 + c2_smc * e2 - F_model + xd3 + k_switch * _sat(S_s / phi_smc, 1)
    return ((S_s, c1_smc * e + c2_smc * e1 + e2),
            (Sd_s, sp.Max(S_s - phi_smc, 0) + sp.Min(S_s + phi_smc, 0)),
            (smc_num, num))


def smc_numerator() -> Formula:
    """N of ``smc_law`` alone, computed by the same steps: its sign says which valve branch's
    G the law divides by, so that the firmware evaluates that branch's G only (the other's
    flow functions are never used)."""
    return Formula("smc_numerator", (e, e1, e2, xd3, F_model), (eta_smc, c1_smc, c2_smc, k_switch, phi_smc),
                   _smc_numerator_steps(), (smc_num,), "eq 33",
                   "the SMC's numerator N (its sign selects G's valve branch)")


def smc_law() -> Formula:
    """eq 33 with the nominal model: u = [eta S_delta + c1 e' + c2 e'' - F + x_d''' +
    k_switch sat(S / Phi)] / G, where G is that of the valve branch the numerator's sign
    selects (G > 0 on both, so sign(u) = sign(N)), floored at M0 (Assumption 3: G >= M0;
    measured pressures at the supply or exhaust level can make the model's G vanish). d(x)
    of eq 33 is not measurable and is left to the switching term. The SMC has its own
    sliding surface (c1_smc, c2_smc, phi_smc), so that it is tuned as freely as the paper's
    controller; the recorded S and S_delta are those of the shared surface."""
    G_sel = _sym("G_sel")
    return Formula("smc_law", (e, e1, e2, xd3, F_model, G_pos, G_neg),
                   (eta_smc, c1_smc, c2_smc, k_switch, phi_smc, u_max, M0),
                   (*_smc_numerator_steps(),
                    (G_sel, sp.Max(M0, sp.Piecewise((G_pos, smc_num >= 0), (G_neg, True)))),
                    (u, _sat(smc_num / G_sel, u_max))),
                   (u,), "eq 33",
                   "conventional sliding-mode law with the model's F and G (Lambda_s = [0, c1, c2])")


# --------------------------------------------------------------------------- derived gains


def derived_gains(n_rules: int) -> tuple[tuple[str, sp.Expr], ...]:
    """Sub-expressions of the step formulas that depend on the runtime gains (and rig
    constants) only, each with the name of the value the firmware computes once, in
    tpm_controller_init (struct tpm_gains_derived), instead of in every step.

    The formulas themselves are unchanged: the C printer emits ``d-><name>`` wherever it
    would print the sub-expression (a whole node, or the leading factors of a product, which
    C evaluates left to right first), and the init prints the same sub-expression with the
    same printer, so the step uses the value it would have computed; the reference evaluates
    the sub-expression in place, the same operations (tpmgen.codegen.blocks)."""
    inv_h = sp.Rational(n_rules - 1, 2)
    return (
        ("filter_b", (1 - filter_pole) / 2),                   # eq 53: b = (1 - a)/2
        ("kc_num", M2 / 2),                                     # eq 48: M2 |S_delta| / (2 M0^2)
        ("kc_den", M0**2),
        ("rho_rate", T * eta2),                                 # eq 49: T eta2 |S_delta|
        ("u_fz_scale", g_u / 2),                                # eq 38: g_u (y_l + y_r) / 2
        ("win_lo_w", -inv_h * sf.width_upper),                  # the membership window's ends
        ("win_hi_w", inv_h * sf.width_upper),
        ("dz_keep", 1 - dz_frac),                               # the valve's (1 - dz_frac) u
        ("pa_corr_keep", 1 - lam_pa),                           # the acceleration blend
        ("pa_enc_weight", 1 - w_pa),
        ("pa_static", fs_est * kappa_pa),                       # the pressure estimate's friction
        ("pa_coulomb", fc_est * kappa_pa),
        ("ff_friction", a_fric * w_fric),                       # the feed-forward's friction term
    )


# --------------------------------------------------------------------------- collection


ALL = (difference, filter53, pressure_acceleration, acceleration_blend, tracking_errors, sliding_surface, integral_surface,
       boundary_layer, fuzzy_input,
       fuzzy_output, initial_consequents, alpha_update, stfsmc_ratio, switching_ratio, stfsmc_ufs, compensation_gain,
       rho_update, stfsmc_output, feedforward_lead, feedforward, feedforward_numerator, feedforward_kinematic, control_sum, stiction_preload, valve_voltage, pid_law, smc_law,
       smc_numerator)


def rig_constants(rig) -> dict[sp.Symbol, float]:
    va = rig.valve
    return {T: rig.control_period_s, V_min: va.voltage_min_v, V_max: va.voltage_max_v, V_c: va.voltage_centre_v}


def _with_constants(f: Formula, consts: dict) -> Formula:
    used = set().union(*(ex.free_symbols for _, ex in f.steps))
    pairs = tuple((c, float(v)) for c, v in consts.items() if c in used)
    return Formula(f.name, f.inputs, f.gains, f.steps, f.outputs, f.equation, f.doc, pairs)


# controller_formulas per (constants, rule base, compensator layout): building the formulas
# is sympy work of seconds, and each Formula caches its numpy functions.
_FORMULAS: dict = {}
_FORMULAS_KEPT = 8


def controller_formulas(rig) -> dict[str, Formula]:
    """All per-step formulas with the rig's constants attached (``Formula.constants``: the
    control period T and the voltage range, to be printed as named constants); gains stay
    symbols."""
    consts = rig_constants(rig)
    key = (tuple((str(c), float(v)) for c, v in consts.items()), repr(rig.controller.ait2fc),
           repr(rig.controller.stfsmc.compensator))
    if key not in _FORMULAS:
        if len(_FORMULAS) >= _FORMULAS_KEPT:
            _FORMULAS.pop(next(iter(_FORMULAS)))
        _FORMULAS[key] = _controller_formulas(rig, consts)
    return dict(_FORMULAS[key])


def _controller_formulas(rig, consts) -> dict[str, Formula]:
    out = {}
    for make in ALL:
        f = _with_constants(make(), consts)
        out[f.name] = f
    for shape in sf.SHAPES:
        f = memberships(shape)
        out[f.name] = f
    f = membership_window(rig.controller.ait2fc.rules)
    out[f.name] = f
    rb = cc_rule_base(rig.controller.ait2fc)
    if rb.own:
        f = memberships_layout(rb)
        out[f.name] = f
    layout = comp.layout_from_config(rig.controller.stfsmc.compensator)
    if not comp.is_paper(layout):
        out["stfsmc_ufs"] = _with_constants(stfsmc_ufs_for(layout), consts)
    return out


def gain_values(rig) -> dict[sp.Symbol, float]:
    """Default value of every runtime gain symbol for a rig (the gains table's values)."""
    symbols = gain_symbols()
    return {symbols[n]: v for n, v in cc_gain_values(rig).items()}
