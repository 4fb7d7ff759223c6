"""The supervisor's per-sample formulas and limits (docs/safety.md).

The supervisor runs before the control law in every step: it judges each sample against the
physics of the rig, and a sample that fails latches a fault and puts out the safe state
(every valve at its centre voltage) instead of reaching the controller's state. The
quantities it judges are formulas of one actuator's sample and state, written here once; the
comparisons with the limits are structure (tpmgen.reference.supervisor, templates/
tpm_supervisor.c.j2 mirror each other).

``limits(rig)`` is the one table of thresholds, each derived from the rig or fixed with its
reason; the firmware bakes them in as TPM_SUP_* macros and the reference reads the same table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp

from tpmgen.symbolic import controller as sc
from tpmgen.symbolic import supervisor_bounds as sbounds
from tpmgen.symbolic import supervisor_flow as sflow
from tpmgen.symbolic import supervisor_reaction as sreact
from tpmgen.symbolic import supervisor_stall as sstall


def _sym(name: str, **assumptions) -> sp.Symbol:
    return sp.Symbol(name, real=True, **assumptions)


# Inputs of one actuator's sample and supervisor state.
x_meas = sc.x_meas                 # encoder position, m
x_prev = sc.x_prev                 # previous encoder position, m
v_prev = _sym("v_raw_prev")        # previous raw velocity (x - x_prev) / T, m/s
p_a, p_b = _sym("P_a"), _sym("P_b")
r_prev = _sym("r_prev")            # low-passed force-balance residual, m/s^2
v_meas, a_meas = _sym("v_meas"), _sym("a_meas")
d_end = _sym("d_end")
end_margin = _sym("end_margin")
force = _sym("force")
r_next = _sym("r_next")
p_a_prev, p_b_prev = _sym("P_a_prev"), _sym("P_b_prev")   # the previous sample's pressures, Pa
r_inst = _sym("r_inst")            # one sample's force-balance residual, m/s^2
r_bound = _sym("r_bound")          # its bound at this sample, m/s^2
a_force_prev = _sym("a_force_prev")  # the previous sample's pressure force per mass, m/s^2
f_break = _sym("f_break")          # the largest force a still slider may hold at this sample, N

# Rig constants of the formulas (named in the expressions, values attached per rig).
a_brake = sp.Symbol("a_brake", positive=True)        # deceleration the closed chambers surely give, m/s^2
d_guard = sp.Symbol("d_guard", positive=True)        # the last part of the stroke, m
v_creep = sp.Symbol("v_creep", positive=True)        # speed allowed into an end stop, m/s
stroke = sp.Symbol("l_stroke", positive=True)
area = sp.Symbol("A_piston", positive=True)
mass = sp.Symbol("M_moving", positive=True)
lam_r = sp.Symbol("lam_r", positive=True)            # residual low-pass pole
k_static = sp.Symbol("K_s_rig", positive=True)       # the rig's breakaway friction, largest axis, N
k_viscous = sp.Symbol("K_f_rig", positive=True)      # the rig's viscous friction, largest axis, N s/m
k_seal = sp.Symbol("K_seal_rig", nonnegative=True)   # the friction map's largest seal load, N/Pa
p_exhaust = sp.Symbol("P_e_rig", positive=True)      # the exhaust pressure, Pa
f_gravity = sp.Symbol("F_gravity", nonnegative=True)  # the largest weight share a slider at rest holds, N
f_noise = sp.Symbol("F_noise", nonnegative=True)     # the pressure force reading's noise bound, N
tau_lag = sp.Symbol("tau_lag", nonnegative=True)     # the pressure reading's lag behind the chamber, s
tau_lead = sp.Symbol("tau_lead", nonnegative=True)   # the most a sample is read early, s
c_friction = sp.Symbol("c_friction", positive=True)  # friction allowed, in multiples of the rig's
c_mass = sp.Symbol("c_mass", positive=True)          # mass error allowed, as a fraction of F / M
a_noise = sp.Symbol("a_noise", positive=True)        # quantization, noise and sampling, m/s^2


@dataclass(frozen=True)
class Limit:
    name: str          # TPM_SUP_<NAME> in the firmware
    value: float
    unit: str
    doc: str
    integer: bool = False


# Fault codes (tpm_fault in tpm.h): value, name, what it means. 0 is no fault.
FAULT_CODES = (
    ("TPM_FAULT_NONE", 0, "no fault"),
    ("TPM_FAULT_NONFINITE", 1, "a reference or measurement value is NaN or infinite"),
    ("TPM_FAULT_POSITION_RANGE", 2, "an encoder position outside the stroke"),
    ("TPM_FAULT_PRESSURE_RANGE", 3, "a chamber pressure outside [vacuum limit, supply limit]"),
    ("TPM_FAULT_MOTION_RANGE", 4, "an encoder step implies a speed or acceleration the rig cannot reach"),
    ("TPM_FAULT_REFERENCE_RANGE", 5, "a reference outside the stroke or the speed, acceleration or jerk limits"),
    ("TPM_FAULT_PRESSURE_INCONSISTENT", 6, "the chamber pressures disagree with the motion (force balance)"),
    ("TPM_FAULT_SUPPLY_LOW", 7, "both chambers far below the supply: supply lost or a chamber vented"),
    ("TPM_FAULT_SENSOR_FROZEN", 8, "no encoder change under a force or a reference that must move it (frozen "
     "sensor or jam), or a pressure reading frozen with the valve open"),
    ("TPM_FAULT_TRACKING", 9, "tracking error beyond its bound"),
    ("TPM_FAULT_END_STOP_APPROACH", 10, "approaching an end stop faster than the chambers can brake"),
    ("TPM_FAULT_SATURATION", 11, "the valve command saturated for too long"),
    ("TPM_FAULT_STATE", 12, "the controller's state (filters, adaptive consequents, rho, integral) or output "
     "not finite or outside its bounds"),
    ("TPM_FAULT_WATCHDOG", 13, "a control tick missed, or a step without its tick (overrun)"),
    ("TPM_FAULT_LINK_TIMEOUT", 14, "no command-link activity within the timeout"),
    ("TPM_FAULT_FLOW_INCONSISTENT", 15, "the chamber pressures' rates disagree with the valve command (the chamber "
     "model of eq 20-23): a stuck or offset spool, a cut cable, a leak, a lost supply, or a sensor that contradicts "
     "the chambers' volumes"),
    ("TPM_FAULT_VOLUME_INCONSISTENT", 16, "the chamber pressures imply a volume change that the still encoder does "
     "not show (the volume check): a frozen encoder, or a valve passing air the command does not ask for"),
)
FAULT_NAMES = {value: name for name, value, _ in FAULT_CODES}
FAULT_VALUES = {name: value for name, value, _ in FAULT_CODES}


def _rig_values(rig) -> dict:
    pn = rig.pneumatics
    return {"A": rig.piston_area_m2, "M": pn.moving_mass_kg, "Ps": pn.supply_pressure_pa,
            "Pe": pn.exhaust_pressure_pa, "Ks": pn.static_friction_n, "Kc": pn.coulomb_friction_n,
            "Kf": pn.viscous_friction_n_s_per_m, "T": rig.control_period_s, "l": rig.geometry.stroke_m}


STALE_NOISE_FLOOR = 0.4      # the envelope's lowest pressure noise (200 Pa) over the default rig's (500 Pa)
STALE_RATE_PER_HOUR = 1e-6   # false stale-pressure latches allowed per hour of operation
STALE_NEVER = 2**31 - 1


def _stale_pairs(rig) -> int:
    """The length of a run of identical pressure readings that live noise makes improbable.

    A reading is the pressure plus Gaussian noise of std sigma, rounded to steps of q. Whatever
    the true pressure does, the next reading lands on a given step with probability at most
    q times the noise's largest density, p = q / (sqrt(2 pi) sigma); n successive repeats have
    at most p^n. n is the smallest with p^n below the allowed rate per sample (6 sensors at
    the control rate for an hour), sigma the noise floor."""
    sigma = STALE_NOISE_FLOOR * rig.sensors.pressure_noise_std_pa
    q = rig.sensors.pressure_resolution_pa
    p = q / (math.sqrt(2.0 * math.pi) * sigma) if sigma > 0.0 else 1.0
    if p >= 0.5:
        return STALE_NEVER
    per_sample = STALE_RATE_PER_HOUR / (6.0 * 3600.0 / rig.control_period_s)
    return int(math.ceil(math.log(per_sample) / math.log(p)))


def limits(rig) -> tuple[Limit, ...]:
    """The supervisor's thresholds for a rig (docs/safety.md gives each one's reason)."""
    r = _rig_values(rig)
    T = r["T"]
    # The largest acceleration physics allows: the full pressure force and the friction
    # together, with half again for the model's error.
    a_phys = 1.5 * (r["A"] * (r["Ps"] - r["Pe"]) + r["Ks"]) / r["M"]
    span = r["Ps"] - r["Pe"]
    steps = lambda seconds: max(1, int(round(seconds / T)))   # noqa: E731
    return (
        Limit("X_MIN", -0.002, "m", "lowest plausible encoder reading (2 mm outside the stroke)"),
        Limit("X_MAX", r["l"] + 0.002, "m", "highest plausible encoder reading (2 mm outside the stroke)"),
        Limit("P_MIN", 0.2 * r["Pe"], "Pa", "lowest plausible chamber pressure (a chamber cannot fall far "
              "below the exhaust; 0 Pa is vacuum)"),
        Limit("P_MAX", 1.35 * r["Ps"], "Pa", "highest plausible chamber pressure (the supply plus 35 %, the "
              "regulator's tolerance of the robustness envelope)"),
        Limit("V_MAX", 4.0, "m/s", "highest plausible speed (the valve's full opening moves the slide at ~3.5 m/s)"),
        Limit("A_MAX", a_phys, "m/s^2", "highest plausible acceleration: 1.5 (A (P_s - P_e) + K_s) / M"),
        Limit("REF_V_MAX", 1.0, "m/s", "reference speed limit"),
        Limit("REF_A_MAX", 20.0, "m/s^2", "reference acceleration limit"),
        Limit("REF_J_MAX", 2000.0, "m/s^3", "reference jerk limit"),
        Limit("E_MAX", 0.02, "m", "tracking-error bound |x_d - x| (the paper's plain law lags 5-10 mm on a fast sine)"),
        Limit("SUPPLY_LOW", r["Pe"] + 0.15 * span, "Pa", "both chambers below this: the supply is lost"),
        Limit("FROZEN_STEPS", 3, "samples", "samples under a force beyond what a still slider may hold (the "
              "formula's f_break) while the encoder has not changed (counted "
              "until it changes, not only in a row: the law's force chatters)", integer=True),
        Limit("P_STALE_STEPS", _stale_pairs(rig), "samples", "successive identical readings of one chamber's "
              "pressure that its noise makes improbable (below 1e-6 per hour of 6 sensors at the control rate, "
              "with the noise at 0.4 of the rig's: the envelope's lowest); counted while the slide moves or the "
              "valve is open (2^31 - 1, never: a rig whose noise floor is below the reading's step)", integer=True),
        Limit("P_FROZEN_STEPS", steps(0.05), "samples", "samples of an identical pressure reading with the valve "
              "open (and the chamber away from supply and exhaust)", integer=True),
        Limit("P_FROZEN_LO", r["Pe"] + 0.05 * span, "Pa", "a frozen pressure counts only above this (5 % of the "
              "span above the exhaust) ..."),
        Limit("P_FROZEN_HI", r["Ps"] - 0.05 * span, "Pa", "... and below this (5 % below the supply)"),
        Limit("VALVE_ACT_V", rig.valve.dead_zone_v, "V", "|V - V_c| past the valve's overlap (the rig's dead "
              "zone): the valve moves air, and a pressure reading must not hold (the stale-reading count)"),
        Limit("VALVE_OPEN_V", 0.5, "V", "|V - V_c| that counts as an open valve (beyond the dead zone)"),
        Limit("RESIDUAL_MAX", 2.0 * (r["Ks"] + r["Kf"] * 1.0) / r["M"] + 10.0, "m/s^2",
              "bound of the low-passed force-balance residual A (P_a - P_b) / M - a (friction at 1 m/s twice, "
              "plus 10 m/s^2)"),
        Limit("SAT_V", 4.5, "V", "|V - V_c| that counts as saturated (as the chatter metric)"),
        Limit("SAT_STEPS", steps(0.3), "samples", "longest saturation run allowed", integer=True),
        Limit("TICKS_MAX", 2, "ticks", "ticks without a step that trip the watchdog in tpm_controller_tick",
              integer=True),
        Limit("LINK_TIMEOUT_STEPS", steps(0.04), "samples", "steps without command-link activity (once armed)",
              integer=True),
        Limit("FLOW_WINDOW", sflow.FLOW_WINDOW, "samples", "commands the valve may be acting on (the sample's own "
              "period, two periods of loop latency, two of spool response): the flow check's range of openings",
              integer=True),
        Limit("BRAKE_V_LO", sreact.brake_band(rig)[0], "V", "lowest voltage of the valve class's reaction (the "
              "centre less half the half-span)"),
        Limit("BRAKE_V_HI", sreact.brake_band(rig)[1], "V", "highest voltage of the valve class's reaction"),
        Limit("FLOW_STEPS", sflow.FLOW_STEPS, "samples", "samples in a row of the flow deviation beyond its bound",
              integer=True),
    ) + tuple(Limit(n, v, u, d, integer=i) for n, v, u, d, i in sstall.limits(rig))


def limit_values(rig) -> dict[str, float]:
    return {lim.name: lim.value for lim in limits(rig)}


def formula_constants(rig) -> dict[sp.Symbol, float]:
    r = _rig_values(rig)
    brk = sbounds.breakaway_constants(rig)
    axis_max = brk["K_s_max"] / r["Ks"]
    return {sc.T: r["T"], a_brake: 5.0, d_guard: 0.005, v_creep: 0.05, stroke: r["l"], area: r["A"],
            mass: r["M"], lam_r: math.exp(-r["T"] / 0.02), k_static: brk["K_s_max"], k_viscous: r["Kf"] * axis_max,
            k_seal: brk["K_seal_max"], p_exhaust: r["Pe"], f_gravity: sbounds.gravity_share_n(rig),
            f_noise: sbounds.pressure_force_noise_n(rig), tau_lag: sbounds.pressure_lag_s(rig),
            tau_lead: sbounds.sample_lead_max_s(rig), c_friction: 1.5, c_mass: 0.5, a_noise: 10.0}


# The constants' reasons, for the docs (docs/safety.md).
CONSTANT_DOCS = {
    "a_brake": "5 m/s^2: a deceleration the closed chambers' air springs give at any stroke position",
    "d_guard": "5 mm: the last part of the stroke, where only creeping is allowed",
    "v_creep": "0.05 m/s: the speed allowed into an end stop",
    "lam_r": "exp(-T / 20 ms): the residual's low-pass pole",
    "K_s_rig": "the rig's static friction times its largest axis factor (friction.axis_factor)",
    "K_f_rig": "the rig's viscous friction times its largest axis factor",
    "K_seal_rig": "the friction map's largest seal load (friction.seal_load_n_per_pa; 0: off)",
    "F_gravity": "the carried mass's largest static weight share on one slider over the stroke "
                 "(tpmgen.symbolic.supervisor_bounds.gravity_share_n; 0: decoupled)",
    "F_noise": "4.5 standard deviations of A (P_a - P_b)'s noise at three times the rig's pressure noise",
    "tau_lag": "the pressure sensor's time constant 1 / (2 pi f_p) plus tau_lead",
    "tau_lead": "the most a sample is read early: the plant's jitter rule at 4.5 sigma_t (0: no jitter)",
    "c_friction": "1.5: the friction of the slide may be half again the rig's (the robustness envelope's "
                  "static friction reaches 1.4 K_s, its viscous 1.6 K_f)",
    "c_mass": "0.5: the moving mass may differ from the rig's by a factor within [1/1.5, 2] (payload, envelope "
              "0.8-1.5 M), so F / M_true differs from F / M by at most half of F / M",
    "a_noise": "10 m/s^2: the second difference's quantization (4 res / T^2 = 0.16 m/s^2), the pressure noise "
               "(A 6 sqrt 2 sigma / M = 1.4 m/s^2 at 1000 Pa), and the second difference being an average over "
               "two periods while the force is one sample's",
}


def supervisor_motion() -> sc.Formula:
    """One actuator's sample judged against the previous one: the raw velocity and
    acceleration the encoder step implies, the end-stop margin 2 a_brake max(d_end - d_guard,
    0) + v_creep^2 - v^2 (negative: too fast to brake before the end in the direction of
    motion), the net pressure force, the low-passed force-balance residual A (P_a - P_b)/M - a,
    and one sample's residual r = A (P_a,prev - P_b,prev)/M - a (the second difference a is the
    acceleration around the previous sample, where the previous pressures are) with its bound:
    what friction (c_f times the friction map's breakaway and viscous force), the weight the
    links carry, a mass error, the sampling (2 tau_lead |v| / (T (T - tau_lead)): positions
    read early) and the pressure readings' lag (tau_lag times the force's rate) can explain.
    f_break is the largest force a still slider may hold (tpmgen.symbolic.supervisor_bounds):
    c_f F_S(P_a, P_b) + the weight share + the force reading's noise and lag."""
    dforce = area * ((p_a - p_b) - (p_a_prev - p_b_prev))
    f_static = k_static + k_seal * sp.Max(p_a + p_b - 2 * p_exhaust, 0)   # the map's breakaway here
    steps = (
        (v_meas, (x_meas - x_prev) / sc.T),
        (a_meas, (v_meas - v_prev) / sc.T),
        (d_end, sp.Piecewise((stroke - x_meas, v_meas > 0), (x_meas, True))),
        (end_margin, 2 * a_brake * sp.Max(d_end - d_guard, 0) + v_creep**2 - v_meas * v_meas),
        (force, area * (p_a - p_b)),
        (r_next, lam_r * r_prev + (1 - lam_r) * (force / mass - a_meas)),
        (a_force_prev, area * (p_a_prev - p_b_prev) / mass),
        (r_inst, a_force_prev - a_meas),
        (r_bound, (c_friction * (f_static + k_viscous * sp.Max(v_meas, -v_meas)) + f_gravity) / mass
         + c_mass * sp.Max(a_force_prev, -a_force_prev) + a_noise
         + 2 * tau_lead * sp.Max(v_meas, -v_meas, v_prev, -v_prev) / (sc.T * (sc.T - tau_lead))
         + tau_lag * sp.Max(dforce, -dforce) / (sc.T * mass)),
        (f_break, c_friction * f_static + f_gravity + f_noise + tau_lag * sp.Max(dforce, -dforce) / sc.T),
    )
    return sc.Formula("supervisor_motion", (x_meas, x_prev, v_prev, p_a, p_b, r_prev, p_a_prev, p_b_prev), (),
                      steps, (v_meas, a_meas, end_margin, force, r_next, r_inst, r_bound, f_break), "docs/safety.md",
                      "raw v and a of the encoder step, end-stop margin, net pressure force, force-balance residual "
                      "(low-passed, and one sample's against its bound), the force a still slider may hold")


def supervisor_formulas(rig) -> dict[str, sc.Formula]:
    consts = formula_constants(rig)
    out = {}
    # An effect the rig does not have (a constant of 0: no seal load, no carried mass, no
    # sensor lag or jitter) leaves its term out of the printed formula.
    absent = {c: sp.Integer(0) for c, v in consts.items() if float(v) == 0.0}
    for make in (supervisor_motion,):
        f = make()
        steps = tuple((sym, ex.subs(absent)) for sym, ex in f.steps)
        used = set().union(*(ex.free_symbols for _, ex in steps))
        pairs = tuple((c, float(v)) for c, v in consts.items() if c in used)
        out[f.name] = sc.Formula(f.name, f.inputs, f.gains, steps, f.outputs, f.equation, f.doc, pairs)
    out.update(sflow.formulas(rig))
    out.update(sreact.formulas(rig))
    out.update(sstall.formulas(rig))
    return out
