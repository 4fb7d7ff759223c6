"""ACSL contracts of the firmware proven by WP (docs/proof.md, "Functional properties").

The predicates compare reals as IEEE numbers of the firmware's precision (\\le_double or
\\le_float: false for a NaN, as the C comparisons are), so that a property says exactly what
the code's checks establish. The ranges are the rig's macros (TPM_VOLTAGE_*: the one rig table)
and the gains' fields (the projection bounds), named here and valued in tpm.h.
"""

from __future__ import annotations


def acsl_real_predicates(precision: str) -> list[str]:
    """tpm_le, tpm_eq, tpm_abs over tpm_real in the firmware's precision."""
    kind = "float" if precision == "float" else "double"
    return [
        f"predicate tpm_le(tpm_real a, tpm_real b) = \\le_{kind}(a, b);",
        f"predicate tpm_eq(tpm_real a, tpm_real b) = \\eq_{kind}(a, b);",
    ]


def _all_volts(pred: str, below: str = "TPM_N_ACTUATORS") -> str:
    return f"\\forall integer k; 0 <= k < {below} ==> {pred.format(v='volts[k]')}"


_VOLT_IN_RANGE = "tpm_le((tpm_real)TPM_VOLTAGE_MIN_V, {v}) && tpm_le({v}, (tpm_real)TPM_VOLTAGE_MAX_V)"
VOLTS_IN_RANGE = _all_volts(_VOLT_IN_RANGE)
# The supervisor's loop invariant: the volts checked so far (below the loop index i).
VOLTS_IN_RANGE_BELOW_I = _all_volts(_VOLT_IN_RANGE, "i")
VOLTS_SAFE = _all_volts("tpm_eq({v}, (tpm_real)TPM_VOLTAGE_CENTRE_V)")
# The valve class's reaction: the fault codes of tpmgen.symbolic.supervisor_reaction.BRAKE_FAULTS
# (typed again to keep this module free of sympy; tests/test_contract_brake_class.py holds them equal).
BRAKE_FAULT_NAMES = ("TPM_FAULT_FLOW_INCONSISTENT", "TPM_FAULT_SUPPLY_LOW", "TPM_FAULT_VOLUME_INCONSISTENT")


def brake_class(fault: str) -> str:
    """The ACSL predicate: the fault lvalue is one of the valve class's codes."""
    return "(" + " || ".join(f"{fault} == {name}" for name in BRAKE_FAULT_NAMES) + ")"


BRAKE_CLASS = brake_class("ctrl->supervisor.fault")
VOLTS_REACTION = _all_volts("(tpm_eq({v}, (tpm_real)TPM_VOLTAGE_CENTRE_V) || (" + BRAKE_CLASS
                            + " && tpm_le((tpm_real)TPM_SUP_BRAKE_V_LO, {v}) && tpm_le({v}, (tpm_real)TPM_SUP_BRAKE_V_HI)))")
# Proven: outside the valve class the reaction is the centre voltage. The valve class's band
# (VOLTS_REACTION) is not proven (Z3 fails on the clamps' goals); the controller fuzz harness
# checks it instead.
VOLTS_CENTRE_CLASS = f"!{BRAKE_CLASS} ==> ({VOLTS_SAFE})"
FAULT_KEPT = "ctrl->supervisor.fault == \\old(ctrl->supervisor.fault)"
LATCHED_BEFORE = "\\old(ctrl->supervisor.fault) != TPM_FAULT_NONE"
ADAPTIVE_LAWS = "(ctrl->law == TPM_LAW_AIT2FC_STFSMC || ctrl->law == TPM_LAW_AIT2FC_STFSMC_SMOOTH)"
# An adaptive parameter inside its projection, in the supervisor's IEEE comparisons (a NaN is
# outside): rho in [0, rho_max]; each consequent alpha not above alpha_max. Not a WP goal: the
# projections are proven where the parameters are written, the update formulas'
# projection_ensures below (docs/proof.md); in WP's float model the lower bound -alpha_max
# needs a real negation that is out of reach of the provers.
ALPHA_ONE = ("tpm_le(ctrl->alpha_l[{k}][{r}], ctrl->gains.alpha_max) && "
             "tpm_le(ctrl->alpha_r[{k}][{r}], ctrl->gains.alpha_max)")
ADAPTIVE_ONE = ("tpm_le((tpm_real)0.0, ctrl->rho[{k}]) && tpm_le(ctrl->rho[{k}], ctrl->gains.rho_max) && "
                "(\\forall integer r; 0 <= r < TPM_N_RULES ==> " + ALPHA_ONE.format(k="{k}", r="r") + ")")
ADAPTIVE_IN_BOUNDS = "\\forall integer k; 0 <= k < TPM_N_ACTUATORS ==> " + ADAPTIVE_ONE.format(k="k")

# The four functional properties (docs/proof.md), as ensures of the public functions, each
# named so that WP reports it by name; the extra requires they need of the caller.
ENSURES: dict[str, tuple[tuple[str, str], ...]] = {
    "tpm_controller_step": (
        ("latched_fault_holds_safe_state", f"{LATCHED_BEFORE} ==> \\result != TPM_OK && {FAULT_KEPT} && ({VOLTS_CENTRE_CLASS})"),
    ),
    "tpm_controller_link_alive": (
        ("latched_fault_kept", FAULT_KEPT),
    ),
}
REQUIRES: dict[str, tuple[str, ...]] = {
    "tpm_controller_step": ("\\separated(ctrl, volts + (0 .. 2))",),
}

# What WP proves (docs/proof.md, "Proven by WP"): per property, the functions whose goals it
# needs (the property's function and the callees whose contracts it uses), the kernel's
# inlined static helpers, and whether the run-time checks (RTE) are goals.
WP_GROUPS = {
    "decoder_reads_within_n": {"files": ("tpm_command.c", "tpm_util.c"), "rte": True, "inline": (),
                               "functions": ("tpm_command_decode", "read_u32", "read_i32", "crc32_update",
                                             "tpm__zero")},
    "latched_fault_holds_safe_state": {"files": ("tpm_controller.c", "tpm_supervisor.c"), "rte": False,
                                       "inline": ("inputs_finite", "brake_class", "magnitude"),
                                       "functions": ("tpm_controller_step", "tpm__latch_fault", "tpm__safe_output", "tpm__safe_reaction", "brake",
                                                     "tpm_controller_link_alive"),
                                       "properties": ("latched_fault_holds_safe_state", "latched_fault_kept",
                                                      "kept", "latched", "safe", "centre", "@assigns")},
    # Every goal of the supervisor's state check: its ensures (volts_in_range and kept), loop
    # invariants, assigns and its call's requires.
    "supervisor_volts_in_range": {"files": ("tpm_supervisor.c",), "rte": False, "inline": ("magnitude",),
                                  "functions": ("tpm__supervise_state", "volts_in_range")},
    # The projections of the printed formulas (projection_ensures), in WP's real model
    # (docs/proof.md: the bounds and the comparisons are exact in IEEE arithmetic): the
    # adaptive laws' updates and initial consequents, then every other formula that projects.
    "adaptive_parameters_within_projection": {
        "files": ("tpm_controller.c",), "rte": False, "inline": ("tpm__min", "tpm__max"), "model": "typed+real",
        "functions": ("tpm__f_alpha_update", "tpm__f_rho_update", "tpm__f_initial_consequents")},
    "formula_outputs_within_projection": {
        "files": ("tpm_controller.c",), "rte": False, "inline": ("tpm__min", "tpm__max"), "model": "typed+real",
        "functions": ("tpm__f_control_sum", "tpm__f_fuzzy_input", "tpm__f_integral_surface",
                      "tpm__f_membership_window_triangular", "tpm__f_pid_law", "tpm__f_smc_law",
                      "tpm__f_valve_voltage")},
}

PROVEN_WP_GROUPS = ("decoder_reads_within_n", "latched_fault_holds_safe_state", "supervisor_volts_in_range",
                    "adaptive_parameters_within_projection", "formula_outputs_within_projection")


def ensures(name: str) -> list[str]:
    return [f"ensures {label}: {acsl}" for label, acsl in ENSURES.get(name, ())]


def extra_requires(name: str) -> list[str]:
    return list(REQUIRES.get(name, ()))


def _is_bound(expr, allowed: set) -> bool:
    """A gain, a rig constant or a number, or its negation: exact in IEEE arithmetic, so the
    bound the contract names is the value the firmware compares with."""
    import sympy as sp
    if isinstance(expr, sp.Mul) and len(expr.args) == 2 and expr.args[0] == -1:
        expr = expr.args[1]
    return (expr.is_Number and expr.is_finite) or (isinstance(expr, sp.Symbol) and expr in allowed)


def _projection(expr, allowed: set):
    """(lo, hi) when expr is a projection of a value onto [lo, hi] (Min(hi, Max(lo, v)) or
    Max(lo, Min(hi, v)), in either argument order) with bounds as _is_bound admits; else None."""
    import sympy as sp
    for outer, inner in ((sp.Min, sp.Max), (sp.Max, sp.Min)):
        if expr.func is not outer or len(expr.args) != 2:
            continue
        for b_out, nested in (expr.args, expr.args[::-1]):
            if not (_is_bound(b_out, allowed) and nested.func is inner and len(nested.args) == 2):
                continue
            for b_in, value in (nested.args, nested.args[::-1]):
                if _is_bound(b_in, allowed) and not _is_bound(value, allowed):
                    return (b_in, b_out) if outer is sp.Min else (b_out, b_in)
    return None


def projection_ensures(block, print_bound) -> tuple[str, ...]:
    """The ensures of a formula block whose outputs are projections onto an interval (the
    adaptive laws' rho and alpha updates: docs/proof.md, "Proven by WP"), one per such output,
    named projection_<output>: the output is at most hi and, when lo <= hi, at least lo.
    Stated in ACSL's reals and proven in WP's real model: the proof needs nothing of the value
    projected, and the bounds are exact in IEEE arithmetic (_is_bound), so only the comparisons
    are modelled, and they are exact too. ``print_bound`` prints a bound as the block's C."""
    allowed = set(block.gains) | {c for c, _ in block.constants}
    step_of = dict(block.steps)
    out = []
    for i, o in enumerate(block.outputs):
        bounds = _projection(step_of.get(o), allowed) if o in step_of else None
        if bounds is None:
            continue
        # The bounds as the call found them: an output may share memory with the gains.
        lo, hi = (f"\\old({print_bound(b)})" for b in bounds)
        out.append(f"ensures projection_{o.name}: out[{i}] <= {hi} && ({lo} <= {hi} ==> {lo} <= out[{i}])")
    return tuple(out)
