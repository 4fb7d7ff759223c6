"""The ``[controller]`` part of the rig schema: gains and layouts of every controller.

These values become the defaults of the firmware's runtime gain struct, so they can be
tuned on the target without regenerating (tpmgen.symbolic.controller.GAIN_KEYS maps each
gain symbol to its key here). Units: S (eq 32) is in m/s^2; u is the normalised valve
opening in [-1, 1]; the fuzzy input g_s S and the consequents are dimensionless; voltages
in V. docs/controller.md describes the controller these values parameterise.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from fractions import Fraction
from dataclasses import MISSING, dataclass
from typing import Any, Callable

from tpmgen.errors import ConfigError
from tpmgen.schema import in_range, nonnegative_upto, one_of, positive_upto, spec

# The controller laws, by the names the command line and the APIs take, in the order of their
# codes in the C (TPM_LAW_*, tpmgen.codegen.abi.LAW_CODES).
LAWS = ("ait2fc-stfsmc", "pid", "smc", "ait2fc-stfsmc-smooth")


def gain(name: str, unit: str, doc: str, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False,
         default: Any = MISSING) -> Any:
    """A rig field that is a runtime gain of the firmware, named ``name`` there (the symbol of
    tpmgen.symbolic.controller and the field of tpm_gains). This declaration is the gain's one
    entry in the gains table (gains_table): its range is the rig check's, the firmware's
    (tpm_controller_init, tpm_controller_set_gains) and the reference's set_gains'."""
    return spec(unit, doc, in_range(lo, hi, lo_open=lo_open, hi_open=hi_open), default=default, gain=name)


@dataclass(frozen=True)
class SlidingSurface:
    c1_per_s2: float = gain("c1", "1/s^2", "c1 in S = c1 e + c2 e' + e'' (eq 32); s^2 + c2 s + c1 is Hurwitz", 0.0, 1000000.0, lo_open=True)
    c2_per_s: float = gain("c2", "1/s", "c2 in S = c1 e + c2 e' + e'' (eq 32)", 0.0, 10000.0, lo_open=True)
    boundary_layer_m_per_s2: float = gain(
        "phi", "m/s^2", "Phi: boundary layer of S; no adaptation inside it (eq 33, 41, 49) and k = S / Phi (eq 45-46)",
        1e-06, 1000.0)


@dataclass(frozen=True)
class DerivativeFilter:
    pole: float = gain("filter_pole", "", "a in y(i) = a y(i-1) + b [x(i) + x(i-1)] with b = (1 - a)/2 (eq 53: a = 0.7, b = 0.15)",
                       0.0, 1.0, hi_open=True)


AIT2FC_SHAPES = ("triangular", "trapezoidal", "gaussian")
AIT2FC_LAYOUT_KEYS = ("centres", "upper_width_factors", "lower_width_factors", "lower_height_factors")
# The weakest upper membership of a Gaussian rule base of its own anywhere on [-1, 1]: below
# it some x has every rule nearly silent and type reduction's denominator nearly 0.
AIT2FC_GAUSSIAN_COVERAGE = 0.01


@dataclass(frozen=True)
class AIT2FC:
    rules: int = spec("", "M: number of rules (eq 37), centres evenly spaced on the scaled input [-1, 1] "
                      "unless centres gives them", in_range(2, 15))
    membership: str = spec("", "antecedent shape: 'triangular', 'trapezoidal' or 'gaussian' (trapezoidal: "
                           "a rule base of its own, below)", one_of(*AIT2FC_SHAPES))
    input_scale_s2_per_m: float = gain("g_s", "s^2/m", "g_s: fuzzy input x = sat(g_s S) on [-1, 1]", 1e-06, 1000.0)
    output_scale: float = gain("g_u", "", "g_u: u_fz = g_u (y_l + y_r) / 2 (eq 38)", 1e-06, 1000.0)
    upper_width: float = gain("w_u", "", "upper membership half-width (triangular) or sigma (gaussian), in input units",
                              1e-06, 10.0)
    lower_width: float = gain("w_l", "", "lower membership half-width or sigma, <= upper_width", 1e-06, 10.0)
    lower_height: float = gain("h_l", "", "height of the lower membership functions", 1e-06, 1.0)
    initial_slope: float = gain("alpha_slope", "", "initial consequent centre of rule i: initial_slope * c_i (a linear map of x)", -1000.0, 1000.0)
    consequent_spread: float = gain("alpha_spread", "", "initial half-width of each interval singleton consequent", 0.0, 1000.0)
    learning_rate_s_per_m: float = gain("eta1", "s/m", "eta1 in alpha' = eta1 S_delta xi (eq 41)", 0.0, 1000.0, lo_open=True)
    weight_bound: float = gain("alpha_max", "", "projection bound: every consequent end point stays in [-bound, bound]", 1e-06, 1000.0)
    # The rule base's own layout (docs/controller.md, "The AIT2FC rule base"): every key absent
    # (the default) is the evenly spaced base of one width pair; any of them given makes a
    # rule base of its own, evaluated rule by rule with these per-rule values.
    centres: tuple[float, ...] = spec(
        "", "centre of each rule on the scaled input x, strictly increasing; empty: evenly spaced on [-1, 1]",
        in_range(-1.0, 1.0), default=())
    upper_width_factors: tuple[float, ...] = spec(
        "", "rule i's upper half-width (sigma) is upper_width times its factor; empty: all 1",
        positive_upto(10.0), default=())
    lower_width_factors: tuple[float, ...] = spec(
        "", "rule i's lower half-width (sigma) is lower_width times its factor, <= its upper factor; empty: all 1",
        positive_upto(10.0), default=())
    lower_height_factors: tuple[float, ...] = spec(
        "", "rule i's lower height is lower_height times its factor (the footprint of uncertainty); "
        "empty: all 1", in_range(0.0, 1.0, lo_open=True), default=())
    top_fraction: float = spec(
        "", "trapezoidal sets: half-width of each set's top as a fraction of its half-width "
        "(read for 'trapezoidal' only)", in_range(0.0, 1.0, hi_open=True), default=0.5)


@dataclass(frozen=True)
class STFSMC:
    learning_rate_s_per_m: float = gain("eta2", "s/m", "eta2 in rho' = eta2 |S_delta| (eq 49)", 0.0, 10000.0, lo_open=True)
    rho_max: float = gain("rho_max", "", "projection bound: rho-hat stays in [0, rho_max] (rho-hat starts at 0)", 0.0, 1000.0, lo_open=True)
    m0_m_per_s3: float = gain(
        "M0", "m/s^3", "M0 of eq 48: lower bound of G over the operating range (Assumption 3)", 1.0, 10000000.0)
    m2_m_per_s4: float = gain(
        "M2", "m/s^4", "M2 of eq 48: bound of |G'| over the operating range (Assumption 3)", 0.0, 1000000000.0)
    compensator: "Compensator" = dataclasses.field(
        default_factory=lambda: Compensator(),
        metadata={"unit": "", "doc": "the fuzzy sets of eq 42-44 (the paper's when absent)", "checks": ()})


# The paper's compensator layout (Figure 6, eq 42-46): seven sets at -1, -2/3, ..., 1 of
# half-width 1/3 on k and on u_fs, rule l -> 8 - l, min clipping, max aggregation, centroid
# over [-4/3, 4/3] (docs/controller.md, "The STFSMC compensator layout").
_PAPER_CENTRES = (-1.0, -2.0 / 3.0, -1.0 / 3.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0)
_PAPER_WIDTHS = (1.0 / 3.0,) * 7
COMPENSATOR_SHAPES = ("triangular", "trapezoidal", "gaussian")
GAUSSIAN_COVERAGE = 0.1


@dataclass(frozen=True)
class Compensator:
    """The STFSMC's fuzzy sets (eq 42-44). The firmware's u_fs(k) is derived from these
    (tpmgen.symbolic.compensator): exactly where a closed form exists, else a piecewise-linear
    approximation whose error bound is proven and stated. Every key has the paper's value."""
    sets: int = spec("", "number of input sets f_s^l on k = S / Phi (one rule per set, eq 43)", in_range(2, 15),
                     default=7)
    output_sets: int = spec("", "number of output sets f_u on u_fs", in_range(2, 15), default=7)
    shape: str = spec("", "shape of every input and output set: 'triangular', 'trapezoidal' or 'gaussian'",
                      one_of(*COMPENSATOR_SHAPES), default="triangular")
    input_centres: tuple[float, ...] = spec(
        "", "centre of each input set on k (k is saturated to [-1, 1]); strictly increasing", in_range(-1.0, 1.0),
        default=_PAPER_CENTRES)
    input_widths: tuple[float, ...] = spec(
        "", "half-width of each input set's support (triangular, trapezoidal) or its standard deviation (gaussian)",
        positive_upto(10.0), default=_PAPER_WIDTHS)
    input_tops: tuple[float, ...] = spec(
        "", "half-width of each trapezoidal input set's top, < its width (read for 'trapezoidal' only)",
        nonnegative_upto(10.0), default=(0.0,) * 7)
    output_centres: tuple[float, ...] = spec(
        "", "centre of each output set on u_fs; strictly increasing", in_range(-10.0, 10.0), default=_PAPER_CENTRES)
    output_widths: tuple[float, ...] = spec(
        "", "half-width (triangular, trapezoidal) or standard deviation (gaussian) of each output set",
        positive_upto(10.0), default=_PAPER_WIDTHS)
    output_tops: tuple[float, ...] = spec(
        "", "half-width of each trapezoidal output set's top, < its width (read for 'trapezoidal' only)",
        nonnegative_upto(10.0), default=(0.0,) * 7)
    rule_map: tuple[int, ...] = spec(
        "", "rule map: the output set (0-based) of the rule of each input set (eq 43: l -> 8 - l)", in_range(0, 14),
        default=tuple(6 - j for j in range(7)))
    clipping: str = spec("", "implication: 'min' (clip the output set at the rule's degree, the paper) or "
                         "'product' (scale it); 'product' takes aggregation 'sum'", one_of("min", "product"),
                         default="min")
    aggregation: str = spec("", "aggregation of the clipped output sets: 'max' (the paper) or 'sum'; "
                            "'max' takes clipping 'min'", one_of("max", "sum"), default="max")
    output_support: tuple[float, ...] = spec(
        "", "low and high of the range of u_fs over which eq 44's centroid integrates", in_range(-10.0, 10.0),
        length=2, default=(-4.0 / 3.0, 4.0 / 3.0))
    approximation_bound: float = spec(
        "", "largest error of u_fs allowed where no closed form exists (Gaussian sets with min/max): the "
        "piecewise-linear approximation is refined until its proven bound is below this", in_range(1e-3, 0.1),
        default=0.01)


@dataclass(frozen=True)
class RuleBase:
    """The AIT2FC's rule base as the firmware evaluates it: per rule a centre and the factors
    of the runtime widths and height (upper half-width w_u f_u, lower w_l f_l, lower height
    h_l f_h). ``own`` is False for the evenly spaced default (every layout key absent, shape
    triangular or gaussian), which the firmware evaluates with its uniform window."""
    shape: str
    centres: tuple[float, ...]
    upper_factors: tuple[float, ...]
    lower_factors: tuple[float, ...]
    height_factors: tuple[float, ...]
    top_fraction: float
    own: bool


def evenly_spaced_centres(n_rules: int) -> tuple[float, ...]:
    """c_i = -1 + 2 i / (M - 1), each the double nearest the exact value."""
    return tuple(float(Fraction(-1) + Fraction(2 * i, n_rules - 1)) for i in range(n_rules))


def rule_base(a: "AIT2FC") -> RuleBase:
    """The rule base of a (validated) [controller.ait2fc] table."""
    m = a.rules
    own = a.membership == "trapezoidal" or any(getattr(a, k) for k in AIT2FC_LAYOUT_KEYS)
    ones = (1.0,) * m
    return RuleBase(a.membership, tuple(a.centres) or evenly_spaced_centres(m), tuple(a.upper_width_factors) or ones,
                    tuple(a.lower_width_factors) or ones, tuple(a.lower_height_factors) or ones,
                    float(a.top_fraction), own)


def ait2fc_problems(a: "AIT2FC") -> list[tuple[str, str]]:
    """(key suffix, message) for every inconsistency of the AIT2FC's rule base at the rig's
    widths: lengths, order, the lower membership inside the upper, and coverage (some upper
    membership fires on all of [-1, 1])."""
    out: list[tuple[str, str]] = []
    m = a.rules
    for key in AIT2FC_LAYOUT_KEYS:
        value = getattr(a, key)
        if value and len(value) != m:
            out.append((key, f"got {len(value)} entries; expected {m} (one per rule, rules = {m}) or none"))
    if out:
        return out
    rb = rule_base(a)
    if not rb.own:        # the evenly spaced default: validate_controller's own checks
        return out
    cs = rb.centres
    if any(b <= c for c, b in zip(cs, cs[1:])):
        out.append(("centres", f"got {list(cs)!r}; expected strictly increasing centres"))
    bad = [i for i in range(m) if not rb.lower_factors[i] * a.lower_width <= rb.upper_factors[i] * a.upper_width]
    if bad:
        i = bad[0]
        key = "lower_width_factors" if a.lower_width_factors else "upper_width_factors"
        out.append((key, f"rule {i}: lower half-width {a.lower_width!r} * {rb.lower_factors[i]!r} exceeds the upper "
                         f"{a.upper_width!r} * {rb.upper_factors[i]!r}; expected the lower membership inside the upper"))
    if out:
        return out
    bad = [i for i in range(m) if rb.lower_factors[i] > rb.upper_factors[i]]
    if bad:
        i = bad[0]
        out.append(("lower_width_factors", f"got {list(rb.lower_factors)!r}; expected each <= its rule's "
                                           f"upper_width_factors entry (rule {i}: {rb.lower_factors[i]!r} > "
                                           f"{rb.upper_factors[i]!r}), so that the lower set stays inside the "
                                           "upper one for every runtime w_l <= w_u"))
        return out
    widths = [a.upper_width * f for f in rb.upper_factors]
    if rb.shape == "gaussian":
        levels = [math.exp(-((cs[0] + 1.0) / widths[0]) ** 2 / 2), math.exp(-((1.0 - cs[-1]) / widths[-1]) ** 2 / 2)]
        levels += [math.exp(-((cs[i + 1] - cs[i]) / (widths[i] + widths[i + 1])) ** 2 / 2) for i in range(m - 1)]
        if min(levels) < AIT2FC_GAUSSIAN_COVERAGE:
            out.append(("upper_width_factors", f"got {list(rb.upper_factors)!r} (sigmas {widths!r}); expected every x "
                                               f"in [-1, 1] to fire some upper set to at least "
                                               f"{AIT2FC_GAUSSIAN_COVERAGE} (the weakest is {min(levels):.3g}: "
                                               "widen the sets)"))
        return out
    # Piecewise-linear sets: the open supports (c - w, c + w) must cover [-1, 1]. Their union
    # is open, so an uncovered point, if any, is -1 or the right end of a support.
    probes = [-1.0] + [c + w for c, w in zip(cs, widths) if -1.0 <= c + w <= 1.0]
    gaps = [p for p in probes if not any(abs(p - c) < w for c, w in zip(cs, widths))]
    if gaps:
        out.append(("upper_width_factors", f"got {list(rb.upper_factors)!r} (upper half-widths {widths!r}); expected "
                                           f"the upper supports to cover x in [-1, 1] (no rule fires at x = "
                                           f"{gaps[0]!r}: widen the sets or move the centres)"))
    return out


def compensator_problems(comp: Compensator) -> list[tuple[str, str]]:
    """(key suffix, message) for every inconsistency of a compensator layout that the field
    checks cannot see: lengths, order, tops, the rule map, the combination of clipping and
    aggregation, and coverage (some rule fires for every k in [-1, 1], and every output set
    lies inside the support)."""
    out: list[tuple[str, str]] = []
    n, m = comp.sets, comp.output_sets
    lengths = [("input_centres", comp.input_centres, n), ("input_widths", comp.input_widths, n),
               ("output_centres", comp.output_centres, m), ("output_widths", comp.output_widths, m),
               ("rule_map", comp.rule_map, n)]
    if comp.shape == "trapezoidal":
        lengths += [("input_tops", comp.input_tops, n), ("output_tops", comp.output_tops, m)]
    for key, value, want in lengths:
        if len(value) != want:
            what = "sets" if key.startswith("input") or key == "rule_map" else "output_sets"
            out.append((key, f"got {len(value)} entries; expected {want} (one per set, {what} = {want})"))
    if out:
        return out
    for key, value in (("input_centres", comp.input_centres), ("output_centres", comp.output_centres)):
        if any(b <= a for a, b in zip(value, value[1:])):
            out.append((key, f"got {list(value)!r}; expected strictly increasing centres"))
    if comp.shape == "trapezoidal":
        for key, tops, widths in (("input_tops", comp.input_tops, comp.input_widths),
                                  ("output_tops", comp.output_tops, comp.output_widths)):
            bad = [i for i, (t, w) in enumerate(zip(tops, widths)) if not t < w]
            if bad:
                out.append((key, f"got {list(tops)!r}; expected each top < the width of its set "
                                 f"(set {bad[0]}: {tops[bad[0]]!r} >= {widths[bad[0]]!r})"))
    bad_map = [r for r in comp.rule_map if not 0 <= r < m]
    if bad_map:
        out.append(("rule_map", f"got {list(comp.rule_map)!r}; expected output set indices in [0, {m - 1}]"))
    if (comp.clipping, comp.aggregation) not in (("min", "max"), ("product", "sum")):
        out.append(("aggregation", f"got clipping {comp.clipping!r} with aggregation {comp.aggregation!r}; expected "
                                   "'min' with 'max' or 'product' with 'sum'"))
    lo, hi = comp.output_support
    if not lo < hi:
        out.append(("output_support", f"got {list(comp.output_support)!r}; expected [low, high] with low < high"))
    elif any(not lo < c < hi for c in comp.output_centres):
        out.append(("output_centres", f"got {list(comp.output_centres)!r}; expected every centre inside "
                                      f"output_support ({lo!r}, {hi!r})"))
    if out:
        return out
    if comp.shape == "gaussian":
        # The weakest coverage of [-1, 1] is at the ends and where neighbours cross, at
        # exp(-((c2 - c1) / (s1 + s2))^2 / 2); a level below GAUSSIAN_COVERAGE makes eq 44's
        # denominator nearly vanish there.
        cs, ws = comp.input_centres, comp.input_widths
        levels = [math.exp(-((cs[0] + 1.0) / ws[0]) ** 2 / 2), math.exp(-((1.0 - cs[-1]) / ws[-1]) ** 2 / 2)]
        levels += [math.exp(-((cs[i + 1] - cs[i]) / (ws[i] + ws[i + 1])) ** 2 / 2) for i in range(n - 1)]
        if min(levels) < GAUSSIAN_COVERAGE:
            out.append(("input_widths", f"got {list(ws)!r}; expected every k in [-1, 1] to fire some input set to at "
                                        f"least {GAUSSIAN_COVERAGE} (the weakest is {min(levels):.3g}: widen the sets)"))
        return out
    # Piecewise-linear sets: the supports (c - w, c + w) must cover [-1, 1] with overlap.
    reach_lo = [c - w for c, w in zip(comp.input_centres, comp.input_widths)]
    reach_hi = [c + w for c, w in zip(comp.input_centres, comp.input_widths)]
    if not (reach_lo[0] < -1.0 or comp.input_centres[0] == -1.0) or not (reach_hi[-1] > 1.0 or comp.input_centres[-1] == 1.0):
        out.append(("input_widths", "expected the first and last input sets to cover k = -1 and k = 1"))
    else:
        gaps = [i for i in range(n - 1) if not reach_hi[i] > reach_lo[i + 1]]
        if gaps:
            i = gaps[0]
            out.append(("input_widths", f"got {list(comp.input_widths)!r}; expected the supports of neighbouring "
                                        f"input sets to overlap (sets {i} and {i + 1} leave k in "
                                        f"[{reach_hi[i]!r}, {reach_lo[i + 1]!r}] with no rule firing)"))
    return out


@dataclass(frozen=True)
class OutputStage:
    command_limit: float = gain("u_max", "", "u is saturated to [-limit, limit] before the voltage mapping",
                                1e-06, 1.0)
    dead_zone_compensation: bool = spec("", "add the valve's dead zone (valve.dead_zone_v) to non-zero commands")
    dead_zone_blend: float = gain("u_blend", "", "|u| over which the dead-zone compensation ramps in (keeps V continuous); "
                                  "AIT2FC-STFSMC's (the PID and SMC have their own)",
                                  1e-06, 1.0)


@dataclass(frozen=True)
class PID:
    kp_per_m: float = gain("kp", "1/m", "proportional gain, position error to u", 0.0, 1000000.0)
    ki_per_m_s: float = gain("ki", "1/(m s)", "integral gain", 0.0, 1000000.0)
    kd_s_per_m: float = gain("kd", "s/m", "derivative gain on e' = x_d' - v (v from the eq 53 path)", 0.0, 10000.0)
    kff_s_per_m: float = gain("kff", "s/m", "reference-velocity feed-forward, u per m/s of x_d'", 0.0, 10000.0)
    integrator_limit: float = gain("i_max", "", "anti-windup clamp on the integral term's contribution to u", 1e-09, 1.0)
    dead_zone_blend: float = gain("u_blend_pid", "", "the PID's own controller.output.dead_zone_blend (0.02 when absent, "
                                  "the value before the key existed)", 1e-06, 1.0, default=0.02)
    stiction_gain_per_n: float = gain("k_st_pid", "1/N", "the PID's own controller.stiction.gain_per_n (0, off, when absent)",
                                      0.0, 1.0, default=0.0)


@dataclass(frozen=True)
class SMC:
    eta_per_s: float = gain("eta", "1/s", "eta in the ideal law (eq 33) with the nominal model's F and G", 0.0, 100000.0, lo_open=True)
    switching_gain_m_per_s3: float = gain("k_switch", "m/s^3", "robust term k sat(S / Phi) against model error", 0.0, 10000000.0)
    c1_per_s2: float = gain("c1_smc", "1/s^2", "c1 of the SMC's own sliding surface", 0.0, 10000000.0, lo_open=True)
    c2_per_s: float = gain("c2_smc", "1/s", "c2 of the SMC's own sliding surface", 0.0, 100000.0, lo_open=True)
    boundary_layer_m_per_s2: float = gain("phi_smc", "m/s^2", "Phi of the SMC's own sliding surface", 1e-06, 1000.0)
    dead_zone_blend: float = gain("u_blend_smc", "", "the SMC's own controller.output.dead_zone_blend (0.02 when absent, "
                                  "the value before the key existed)", 1e-06, 1.0, default=0.02)
    stiction_gain_per_n: float = gain("k_st_smc", "1/N", "the SMC's own controller.stiction.gain_per_n (0, off, when absent)",
                                      0.0, 1.0, default=0.0)
    acceleration: AccelerationEstimate | None = spec(
        "", "the SMC's own acceleration estimate, the keys of controller.acceleration (that table's "
        "values when absent)", default=None, gain_suffix="_smc", fallback="acceleration")


@dataclass(frozen=True)
class FeedForward:
    model_weight: float = gain(
        "w_ff", "", "w_ff: weight of the reference feed-forward [x_d''' - F] / G of the nominal model (eq 33); "
        "0 = the paper's plain form", 0.0, 1.0)
    friction_weight: float = gain(
        "w_fric", "", "w_fric: weight of the Coulomb-friction feed-forward (known part of d(x) in eq 33); 0 = off",
        0.0, 1.0)
    friction_velocity_m_per_s: float = gain(
        "v_fric", "m/s", "v_fric: the friction feed-forward follows Fc sat(x_d' / v_fric)", 1e-06, 10.0)
    lead_time_s: float = gain(
        "tau_ff", "s", "tau_ff: the feed-forward uses the reference tau_ff ahead (hold and valve delay)", 0.0, 0.05)
    velocity_gain_s_per_m: float = gain(
        "k_ffv", "s/m", "k_ffv: opening per unit reference velocity (~ 1 / full-open speed); 0 = off", 0.0, 100.0)
    acceleration_gain_s2_per_m: float = gain(
        "k_ffa", "s^2/m", "k_ffa: opening per unit reference acceleration; 0 = off", 0.0, 100.0)


@dataclass(frozen=True)
class AccelerationEstimate:
    pressure_weight: float = gain(
        "w_pa", "", "w_pa: weight of the pressure-based acceleration in e'' (0 = eq 53's differenced estimate, "
        "the paper; 1 = the pressure estimate with its correction)", 0.0, 1.0)
    correction_pole: float = gain(
        "lam_pa", "", "lam: pole of the low-pass correction towards the eq 53 estimate, per control period",
        0.0, 1.0, hi_open=True)
    correction_gain: float = gain("k_pa", "", "k_pa: weight of that correction", 0.0, 2.0)
    friction_scale: float = gain(
        "kappa_pa", "", "kappa: fraction of the rig's Coulomb and static friction the estimate subtracts", 0.0, 2.0)
    stick_velocity_m_per_s: float = gain(
        "v_stick", "m/s", "v_stick: below this velocity estimate the piston may be stuck", 0.0, 1.0)


@dataclass(frozen=True)
class StictionPreload:
    """Breakaway preload (docs/controller.md, step 5d): while the piston is at rest and the
    reference moves, the valve is opened further in proportion to the pressure force still
    missing to the static friction in the reference's direction. Every key has the value a
    rig file without the table ran with (gain 0: off)."""
    gain_per_n: float = gain("k_st", "1/N", "k_st: u per newton of pressure force short of the breakaway force, "
                             "AIT2FC-STFSMC's (the PID and SMC have their own); 0 = off", 0.0, 1.0, default=0.0)
    reference_speed_m_per_s: float = gain(
        "v_st", "m/s", "v_st: the target force is kappa K_s sat(x_d' / v_st) (kappa: the running law's "
        "estimate's friction_scale, the SMC's own)", 1e-06, 10.0, default=0.003)
    velocity_window_m_per_s: float = gain(
        "v_win", "m/s", "v_win: the preload fades out as max(0, 1 - |v| / v_win) with the velocity estimate v",
        1e-06, 10.0, default=0.0005)


@dataclass(frozen=True)
class Smooth:
    """The smooth, latency-tolerant AIT2FC-STFSMC (law ``ait2fc-stfsmc-smooth``,
    docs/controller.md "The smooth law"): its own values of the keys it changes, used in place
    of the shared ones while it runs, and its three new gains. The defaults are the
    bandwidth design of docs/controller.md for the paper's rig (a rig file without the table
    runs with them)."""
    c1_per_s2: float = gain("c1_sm", "1/s^2", "c1 of its surface S = c0 int e + c1 e + c2 e' + e'' (3 w_s^2)",
                            0.0, 1e6, lo_open=True, default=972.0)
    c2_per_s: float = gain("c2_sm", "1/s", "c2 of its surface (3 w_s)", 0.0, 1e4, lo_open=True, default=54.0)
    boundary_layer_m_per_s2: float = gain(
        "phi_sm", "m/s^2", "Phi of its boundary layer: no adaptation and no eq 48 term inside it", 1e-6, 1e3,
        default=0.338)
    output_scale: float = gain("g_u_sm", "", "g_u of eq 38: sets the fuzzy part's share of the loop gain",
                               1e-6, 1e3, default=0.137)
    m2_m_per_s4: float = gain("M2_sm", "m/s^4", "M2 of eq 48: its slope M2 / (2 M0^2) is eq 48's share of the loop gain",
                              0.0, 1e9, default=15700.0)
    rho_max: float = gain("rho_max_sm", "", "bound of rho-hat (eq 49): rho_max / Phi_sw is the switching term's share of "
                          "the loop gain", 0.0, 1e3, lo_open=True, default=0.01645)
    dead_zone_blend: float = gain("u_blend_sm", "", "its controller.output.dead_zone_blend: the dead-zone inversion's "
                                  "small-signal gain is (1 - d) + d / blend", 1e-6, 1.0,
                                  default=0.03)
    c0_per_s3: float = gain("c0_sm", "1/s^3", "c0: integral gain of its surface (w_s^3); 0 = no integral term",
                            0.0, 1e7, default=5832.0)
    integral_limit_m_per_s2: float = gain("z_max_sm", "m/s^2", "z_max: clamp of the integral term's contribution to S",
                                          0.0, 1e3, default=5.0)
    switching_layer_m_per_s2: float = gain(
        "phi_sw_sm", "m/s^2", "Phi_sw: the switching term u_fs (eq 45-46) is evaluated at k = S / Phi_sw",
        1e-6, 1e3, default=6.6)


@dataclass(frozen=True)
class ControllerConfig:
    sliding: SlidingSurface
    filter: DerivativeFilter
    ait2fc: AIT2FC
    stfsmc: STFSMC
    output: OutputStage
    pid: PID
    smc: SMC
    feedforward: FeedForward
    acceleration: AccelerationEstimate
    stiction: StictionPreload = dataclasses.field(default_factory=StictionPreload)   # optional table
    smooth: Smooth = dataclasses.field(default_factory=Smooth)   # optional table


@dataclass(frozen=True)
class Gain:
    """One runtime gain: its name in the firmware, its rig key (``derived: ...`` for a value
    computed from the rig), unit, description and valid range (low, high, low open, high open)."""
    name: str
    key: str
    unit: str
    doc: str
    range: tuple[float, float, bool, bool]
    value: Callable[[Any], float]


def dead_zone_fraction(rig) -> float:
    """The valve's dead-zone half-width as a fraction of the smaller half span of the command."""
    va = rig.valve
    return va.dead_zone_v / min(va.voltage_max_v - va.voltage_centre_v, va.voltage_centre_v - va.voltage_min_v)


# The gains computed from the rig rather than read from a [controller] key (adjustable on the
# target like the others): the model's estimates of the plant and the dead-zone inversion.
_DERIVED_GAINS = (
    Gain("dz_frac", "derived: valve.dead_zone_v / half span if controller.output.dead_zone_compensation else 0",
         "1", "dead-zone inversion as a fraction of the half span (0: off)", (0.0, 1.0, False, True),
         lambda rig: dead_zone_fraction(rig) if rig.controller.output.dead_zone_compensation else 0.0),
    Gain("area_est", "derived: pi pneumatics.bore_m^2 / 4", "m^2", "the model's piston area",
         (1e-6, 1.0, False, False), lambda rig: rig.piston_area_m2),
    Gain("m_est", "derived: pneumatics.moving_mass_kg", "kg", "the model's moving mass",
         (1e-3, 1e3, False, False), lambda rig: rig.pneumatics.moving_mass_kg),
    Gain("fv_est", "derived: pneumatics.viscous_friction_n_s_per_m", "N s/m", "the model's viscous friction",
         (0.0, 1e5, False, False), lambda rig: rig.pneumatics.viscous_friction_n_s_per_m),
    Gain("fc_est", "derived: pneumatics.coulomb_friction_n", "N", "the model's Coulomb friction",
         (0.0, 1e5, False, False), lambda rig: rig.pneumatics.coulomb_friction_n),
    Gain("fs_est", "derived: pneumatics.static_friction_n", "N", "the model's static friction",
         (0.0, 1e5, False, False), lambda rig: rig.pneumatics.static_friction_n),
    Gain("a_fric", "derived: pneumatics.coulomb_friction_n / pneumatics.moving_mass_kg", "m/s^2",
         "the model's Coulomb deceleration", (0.0, 1e5, False, False),
         lambda rig: rig.pneumatics.coulomb_friction_n / rig.pneumatics.moving_mass_kg),
)


def _table_value(path: tuple[str, ...], fallback: tuple[str, ...] | None):
    def value(rig):
        obj = rig.controller
        for part in path[:-1]:
            obj = getattr(obj, part)
        if obj is None:                        # an optional table: its fallback's value
            obj = rig.controller
            for part in fallback:
                obj = getattr(obj, part)
        return getattr(obj, path[-1])
    return value


def _dataclass_of(tp: Any) -> type | None:
    """The dataclass a field holds (its own type, or the one of an ``X | None``)."""
    for t in (tp, *typing.get_args(tp)):
        if dataclasses.is_dataclass(t):
            return t
    return None


def _walk(cls: type, path: tuple[str, ...], suffix: str, fallback, out: list[Gain]) -> None:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if "gain" in meta:
            key = "controller." + ".".join((*path, f.name))
            out.append(Gain(meta["gain"] + suffix, key, meta["unit"], meta["doc"], meta["range"],
                            _table_value((*path, f.name), fallback)))
            continue
        sub = _dataclass_of(hints[f.name])
        if sub is not None:
            fb = (meta["fallback"],) if "fallback" in meta else fallback
            _walk(sub, (*path, f.name), suffix + meta.get("gain_suffix", ""), fb, out)


@functools.lru_cache(maxsize=None)
def gains_table() -> dict[str, Gain]:
    """Every runtime gain, by name, in the order of tpm_gains: the [controller] fields declared
    with ``gain`` (in the order of the schema), then the derived ones."""
    out: list[Gain] = []
    _walk(ControllerConfig, (), "", None, out)
    out.extend(_DERIVED_GAINS)
    table = {g.name: g for g in out}
    if len(table) != len(out):
        raise AssertionError("gains_table: a gain name is declared twice")
    return table


def gain_values(rig) -> dict[str, float]:
    """Every runtime gain's value for a rig, by name."""
    return {name: float(g.value(rig)) for name, g in gains_table().items()}


def _raise(exc: ConfigError) -> None:
    raise exc


def validate_controller(ctrl: ControllerConfig, file: str, report=_raise) -> None:
    """Cross-field checks of the controller section; each problem goes to ``report`` (default: raised)."""
    s = ctrl.sliding
    if not (s.c1_per_s2 > 0 and s.c2_per_s > 0):
        report(ConfigError(
            f"got c1 = {s.c1_per_s2!r} 1/s^2, c2 = {s.c2_per_s!r} 1/s; expected both > 0 so that "
            "s^2 + c2 s + c1 is Hurwitz", file=file, key="controller.sliding"))
    a = ctrl.ait2fc
    if a.lower_width > a.upper_width:
        report(ConfigError(
            f"got {a.lower_width!r}; expected <= controller.ait2fc.upper_width ({a.upper_width!r}): "
            "the lower membership lies inside the upper", file=file, key="controller.ait2fc.lower_width"))
    half_spacing = 1.0 / (a.rules - 1)
    for suffix, message in ait2fc_problems(a):
        report(ConfigError(message, file=file, key=f"controller.ait2fc.{suffix}"))
    if a.membership == "triangular" and not rule_base(a).own and a.upper_width <= half_spacing:
        report(ConfigError(
            f"got {a.upper_width!r}; expected > {half_spacing!r} (half the spacing of {a.rules} centres on "
            "[-1, 1]) so that some rule fires for every input", file=file, key="controller.ait2fc.upper_width"))
    for suffix, message in compensator_problems(ctrl.stfsmc.compensator):
        report(ConfigError(message, file=file, key=f"controller.stfsmc.compensator.{suffix}"))
    reach = abs(a.initial_slope) + a.consequent_spread
    if reach > a.weight_bound:
        report(ConfigError(
            f"got {a.weight_bound!r}; expected >= |initial_slope| + consequent_spread ({reach!r}) so that the "
            "initial consequents lie inside the projection bound", file=file, key="controller.ait2fc.weight_bound"))
