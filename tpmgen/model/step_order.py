"""The order of one controller step, declared once: an ordered table of the step's stages.

Both backends follow this table: the reference's ``Controller.step`` runs its rows in order
(one method ``_stage_<name>`` per row), and the C template emits ``tpm_controller_step`` by
iterating the same rows (one block per row, in ``templates/tpm_controller.c.j2``), so a change
here changes both. Each row names what enables it (the laws that run it, a gain or value that
must be nonzero) and the values it reads and writes; ``check_order`` verifies that every
value a row reads is an input, a state, or written by an earlier row.

A new stage is one ``Stage(...)`` line here, a ``_stage_<name>`` method in
tpmgen/reference/controller.py and a block of the same name in the C template (a row without
either fails the reference's construction and the render).
"""

from __future__ import annotations

from dataclasses import dataclass

from tpmgen.controller_config import LAWS

STEP = "step"           # runs once per step, for the three actuators together
ACTUATOR = "actuator"   # runs per actuator, inside the firmware's loop over the actuators

FUZZY_LAWS = ("ait2fc-stfsmc", "ait2fc-stfsmc-smooth")

# Each law's output-stage gains, by role: the dead-zone blend of the valve voltage and the
# breakaway preload's gain (docs/controller.md, "Valve voltage" and step 5d).
LAW_OUTPUT_GAINS: dict[str, dict[str, str]] = {
    "blend": {"ait2fc-stfsmc": "u_blend", "pid": "u_blend_pid", "smc": "u_blend_smc",
              "ait2fc-stfsmc-smooth": "u_blend_sm"},
    "st_gain": {"ait2fc-stfsmc": "k_st", "pid": "k_st_pid", "smc": "k_st_smc", "ait2fc-stfsmc-smooth": "k_st"},
}

# The reference feed-forward's parts (docs/controller.md, 5a.8) and the gains that switch each
# on: the model part runs when one of its weights is nonzero, the lead and the kinematic part
# when one of either part's is; with every one 0 nothing of it is evaluated.
FEEDFORWARD_MODEL_GAINS = ("w_ff", "w_fric")
FEEDFORWARD_KINEMATIC_GAINS = ("k_ffv", "k_ffa")

# The controller's per-actuator state that starts at 0 (docs/controller.md, "State and initial
# values"); the consequents start from f:initial_consequents, the step counter at 0.
ZERO_STATE = ("x_prev", "v_raw_prev", "v_prev", "a_raw_prev", "a_prev", "rho", "integral", "a_corr", "s_int")

# What a step starts from: its arguments, the controller's state and the gains.
INPUTS = ("ref", "meas")
STATE = ("steps", "x_prev", "v_raw_prev", "v_prev", "a_raw_prev", "a_prev", "a_corr", "s_int",
         "alpha_l", "alpha_r", "rho", "integral", "supervisor")


@dataclass(frozen=True)
class Stage:
    """One row of the step: ``name`` (its method and C block), ``scope`` (STEP or ACTUATOR),
    ``doc`` (what it computes, with the paper's equations), the values it ``reads`` and
    ``writes``; ``laws`` the laws that run it; ``gate`` (kind, name): it runs only when that
    gain (kind "gain") or earlier-written value (kind "value") is nonzero, and then writes 0
    to each value of ``off`` instead; ``choice``: the rows of one choice are consecutive,
    their laws partition LAWS, and exactly one of them runs."""

    name: str
    scope: str
    doc: str
    reads: tuple[str, ...]
    writes: tuple[str, ...]
    laws: tuple[str, ...] = LAWS
    gate: tuple[str, str] | None = None
    off: tuple[str, ...] = ()
    choice: str | None = None


STEP_ORDER: tuple[Stage, ...] = (
    Stage("check_inputs", STEP, "every value finite, chamber pressures > 0 and the supervisor's input checks "
          "(docs/safety.md); a failing sample latches a fault and ends the step in the safe state",
          ("ref", "meas", "supervisor"), ("supervisor",)),
    Stage("prime", STEP, "1.1 no motion before the first sample: x_prev = x at n = 0",
          ("meas", "steps"), ("x_prev",)),
    Stage("measurement", ACTUATOR, "1.2-1.6 eq 53: differentiate and filter, twice",
          ("meas", "x_prev", "v_raw_prev", "v_prev", "a_raw_prev", "a_prev"),
          ("x", "v", "acc", "x_prev", "v_raw_prev", "v_prev", "a_raw_prev", "a_prev")),
    Stage("pressure_acceleration", ACTUATOR, "1.7 pressure-based acceleration, corrected slowly towards eq 53's",
          ("meas", "v", "acc", "a_corr"), ("a_model", "acc", "a_corr"), gate=("gain", "w_pa"), off=("a_model",)),
    Stage("tracking_errors", ACTUATOR, "2 tracking errors (eq 31)", ("ref", "x", "v", "acc"), ("e", "e_dot", "e_ddot")),
    Stage("sliding_surface", ACTUATOR, "3 sliding surface (eq 32)", ("e", "e_dot", "e_ddot"), ("S",)),
    Stage("integral_surface", ACTUATOR, "the smooth law's integral term of the surface", ("S", "e", "s_int"),
          ("S", "s_int"), laws=("ait2fc-stfsmc-smooth",)),
    Stage("boundary_layer", ACTUATOR, "4 boundary layer (Properties 1-2)", ("S",), ("S_delta",)),
    Stage("shared_signals", ACTUATOR, "the signals every law records, before the law (nothing below changes them)",
          ("x", "v", "acc", "a_model", "e", "e_dot", "e_ddot", "S", "S_delta"), ("signals",)),
    Stage("ait2fc_stfsmc", ACTUATOR, "5a AIT2FC (eq 37-41), STFSMC (eq 45-49) and the reference feed-forward",
          ("ref", "meas", "S", "S_delta", "alpha_l", "alpha_r", "rho"), ("u", "alpha_l", "alpha_r", "rho", "signals"),
          laws=FUZZY_LAWS, choice="law"),
    Stage("pid", ACTUATOR, "5b PID with conditional integration", ("ref", "e", "e_dot", "integral"),
          ("u", "integral", "signals"), laws=("pid",), choice="law"),
    Stage("smc", ACTUATOR, "5c SMC (eq 33) on the model's F, G at the measured state",
          ("ref", "meas", "v", "e", "e_dot", "e_ddot"), ("u", "signals"), laws=("smc",), choice="law"),
    Stage("output_gains", ACTUATOR, "the running law's output-stage gains (LAW_OUTPUT_GAINS)", (),
          ("blend", "st_gain")),
    Stage("stiction_preload", ACTUATOR, "5d breakaway preload with the running law's gain",
          ("u", "ref", "v", "meas", "st_gain"), ("u",), gate=("value", "st_gain")),
    Stage("valve_voltage", ACTUATOR, "6 valve voltage with the running law's blend", ("u", "blend"),
          ("volts", "signals")),
    Stage("check_state", STEP, "the supervisor judges the state the law left and its output before it leaves",
          ("volts", "supervisor"), ("supervisor", "volts")),
    Stage("advance", STEP, "n = n + 1", ("steps",), ("steps",)),
)


def stages_for(law: str, order: tuple[Stage, ...] = STEP_ORDER) -> tuple[Stage, ...]:
    """The rows ``law`` runs, in order (a gated row is still listed: its gate is decided at
    run time)."""
    return tuple(s for s in order if law in s.laws)


def check_order(order: tuple[Stage, ...] = STEP_ORDER) -> list[str]:
    """What is wrong with a step table: a value read before any row writes it, an unknown
    scope, law or gate, a choice whose rows are not consecutive or do not partition LAWS.
    Empty when the table is sound."""
    problems = []
    names = [s.name for s in order]
    if len(set(names)) != len(names):
        problems.append(f"stage names repeat: {names}")
    choices: dict[str, list[int]] = {}
    for law in LAWS:
        known = set(INPUTS) | set(STATE)
        for s in stages_for(law, order):
            missing = [r for r in s.reads if r not in known]
            if missing:
                problems.append(f"stage {s.name!r} ({law}) reads {', '.join(missing)} before any stage writes it")
            if s.gate is not None and s.gate[0] == "value" and s.gate[1] not in known:
                problems.append(f"stage {s.name!r} ({law}) is gated on {s.gate[1]!r} before any stage writes it")
            known |= set(s.writes) | set(s.off)
    for k, s in enumerate(order):
        if s.scope not in (STEP, ACTUATOR):
            problems.append(f"stage {s.name!r}: scope {s.scope!r}, expected {STEP!r} or {ACTUATOR!r}")
        unknown = [law for law in s.laws if law not in LAWS]
        if unknown or not s.laws:
            problems.append(f"stage {s.name!r}: laws {list(s.laws)}, expected some of {list(LAWS)}")
        if s.gate is not None and s.gate[0] not in ("gain", "value"):
            problems.append(f"stage {s.name!r}: gate kind {s.gate[0]!r}, expected 'gain' or 'value'")
        if s.off and s.gate is None:
            problems.append(f"stage {s.name!r}: off values without a gate")
        if s.choice is not None:
            choices.setdefault(s.choice, []).append(k)
    for choice, rows in choices.items():
        if rows != list(range(rows[0], rows[-1] + 1)):
            problems.append(f"choice {choice!r}: its stages are not consecutive")
        laws = [law for k in rows for law in order[k].laws]
        if sorted(laws) != sorted(LAWS):
            problems.append(f"choice {choice!r}: its stages' laws {laws} do not partition {list(LAWS)}")
        if any(order[k].gate is not None or order[k].scope != order[rows[0]].scope for k in rows):
            problems.append(f"choice {choice!r}: its stages must share a scope and have no gate")
    return problems


def segments(order: tuple[Stage, ...] = STEP_ORDER) -> list[tuple[str, tuple[Stage, ...]]]:
    """The table as runs of consecutive rows of one scope: (scope, rows)."""
    runs: list[tuple[str, list[Stage]]] = []
    for s in order:
        if runs and runs[-1][0] == s.scope:
            runs[-1][1].append(s)
        else:
            runs.append((s.scope, [s]))
    return [(scope, tuple(rows)) for scope, rows in runs]
