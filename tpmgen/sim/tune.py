"""``tpmgen tune``: a law's gains by Optuna's TPE sampler on the firmware closed loop.

Experiments of every trial (the generated rig's C loop, ``Firmware.simulate`` with the
trial's runtime gains): the square and the star on the rig's own plant, and the square on
``draws`` plants of the envelope. The draws come from SeedSequence([seed_lo, seed_hi,
TUNE_STREAM]) (the seed as two 32-bit words, a fixed width), so they are never the draws of
``tpmgen robustness --envelope`` (SeedSequence(seed), whose third word is 0); each
draw's pressure-noise seed comes with it, the nominal runs' from the same sequence.

Objective (lower is better; docs/controller.md, "Tuning"):
  accuracy = max(nominal worst-axis RMSE / 0.5 mm, nominal max end-effector error / 2 mm,
                 95th percentile of the draws' worst-axis RMSE / 1 mm)  (one not finite: 1000)
  violation of one run = sum over the chatter limits (worst axis) of ln(value / limit) where
                         it exceeds the limit (each at most 10), + 1 for a limit cycle,
                         + 3 when the supervisor latched a fault (a failed run)
  penalty = 3 (sum of the two nominal runs' violations + mean violation of the draws)
            + (nominal runs that break a limit) + (share of the draws that break one)
  score = accuracy + penalty
The accuracy is linear, so that a loop that does not move (no chatter, RMSE the path's) is
far worse than an accurate one that chatters; the logarithm makes the violation graded over
decades. The chatter limits are CHATTER_LIMITS; a trial is feasible when no run breaks
them. A trial whose gains do not make a valid rig file (its cross-checks), or whose loop
fails, scores FAILED_SCORE.

Search: each law's gains by their names in the gains table (tpmgen.symbolic.controller),
with the bounds of SEARCH_SPACE (log-uniform for scale gains), inside GAIN_RANGES. Every
sampled value is rounded to SIGNIFICANT_DIGITS before it is evaluated, so the rig file
written holds exactly the evaluated gains. Trial 0 is the base rig's gains (clipped into the
bounds): the result is never worse than the start on this objective.

Reproducible: the sampler of trial n is re-seeded from (seed, n), and the runs of a trial
are deterministic and aggregated in a fixed order, so one seed gives the same study
serially, with --jobs, on Dask, and when resumed from its storage after an interruption.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tpmgen.errors import InputError, TpmError
from tpmgen.output import atomic_text_file

TUNE_STREAM = 7_2026          # the third entropy word of the tuning's draws (robustness's is 0)
SAMPLER_STREAM = TUNE_STREAM + 1    # the third word of the TPE sampler's seed


def seed_entropy(seed: int, stream: int) -> list[int]:
    """The entropy of one of tune's streams: the seed as exactly two 32-bit words, then the
    stream's tag. A fixed width, so that no seed's words run into the tag: with
    [TUNE_STREAM, seed], tune's seed s drew robustness's draws of seed TUNE_STREAM + 2^32 s
    (numpy concatenates the words and pads the pool with zeros)."""
    return [int(seed) & 0xFFFF_FFFF, int(seed) >> 32, int(stream)]
SIGNIFICANT_DIGITS = 5
FAILED_SCORE = 1e4
TERM_NOT_FINITE = 1e3
VIOLATION_CAP = 10.0
CHATTER_WEIGHT = 3.0
FAULT_VIOLATION = 3.0         # a latched supervisor fault: as far off as 20x a limit (ln 20)
OBJECTIVE_VERSION = 3         # stored with a study: a changed objective is not resumed
STARTUP_TRIALS = 10           # TPE's random trials before it models (Optuna's default)

# The targets the accuracy terms are normalised by (m).
NOMINAL_RMSE_M = 0.5e-3
NOMINAL_EE_M = 2e-3
DRAWS_P95_RMSE_M = 1e-3

# The chatter limits, per axis, of every run (tpmgen.sim.chatter's metrics).
CHATTER_LIMITS = {
    "reversals_per_s": 10.0,
    "total_variation_v_per_s": 10.0,
    "rms_above_20hz_v": 0.03,
    "longest_saturation_s": 0.05,
}

# The search space: law -> gain name (the gains table's) -> (low, high, log-uniform). A gain
# that two laws read is not searched (the derivative filter, the fuzzy input scale and slope,
# the learning rates, the feed-forward, the acceleration estimate and the preload gain k_st,
# which the paper's law and the smooth law share), so the laws' tuned gains share one rig
# file and every law runs in it exactly as tuned. Each law moves its own: the paper's law the
# keys the smooth law replaces with its own (SMOOTH_OWN), the smooth law those and its three
# new ones, the SMC and the PID theirs. M2 is uniform from 0 (eq 48 off) upwards.
SEARCH_SPACE: dict[str, dict[str, tuple[float, float, bool]]] = {
    "ait2fc-stfsmc": {
        "c1": (50.0, 5e4, True), "c2": (1.0, 200.0, True), "phi": (0.01, 30.0, True),
        "g_u": (0.01, 3.0, True), "M2": (0.0, 1e6, False), "rho_max": (1e-4, 1.0, True),
        "u_blend": (1e-4, 0.5, True),
    },
    "ait2fc-stfsmc-smooth": {
        "c1_sm": (100.0, 4000.0, True), "c2_sm": (10.0, 150.0, True), "c0_sm": (100.0, 5e4, True),
        "z_max_sm": (0.5, 50.0, True), "phi_sm": (0.05, 10.0, True), "phi_sw_sm": (0.3, 50.0, True),
        "g_u_sm": (0.03, 1.0, True), "M2_sm": (0.0, 4e5, False), "rho_max_sm": (1e-3, 0.1, True),
        "u_blend_sm": (2e-3, 0.2, True),
    },
    "smc": {
        "eta": (5.0, 3000.0, True), "k_switch": (0.01, 1000.0, True), "c1_smc": (50.0, 5e4, True),
        "c2_smc": (1.0, 300.0, True), "phi_smc": (1e-4, 30.0, True), "u_blend_smc": (1e-4, 0.5, True),
        "k_st_smc": (1e-5, 0.05, True), "lam_pa_smc": (0.0, 0.98, False), "k_pa_smc": (0.0, 2.0, False),
        "kappa_pa_smc": (0.0, 1.5, False), "v_stick_smc": (1e-6, 1e-3, True),
    },
    "pid": {
        "kp": (0.05, 20.0, True), "ki": (0.1, 1000.0, True), "kd": (1e-3, 3.0, True),
        "kff": (0.01, 1.0, True), "i_max": (1e-4, 0.5, True), "u_blend_pid": (1e-4, 0.5, True),
        "k_st_pid": (1e-5, 0.05, True),
    },
}
# A gain the search moves together with another: the lower membership width keeps the
# rig's ratio to the upper one (w_l <= w_u is a rule of the rig).
COUPLED = {"w_u": ("w_l",)}


def space_problems(space: dict) -> list[str]:
    """Bounds outside the gains table's ranges, or not increasing, or log bounds <= 0."""
    from tpmgen.symbolic.controller import GAIN_KEYS, GAIN_RANGES, gain_in_range, gain_range_text

    out = []
    for name, (lo, hi, log) in space.items():
        if name not in GAIN_RANGES or GAIN_KEYS.get(name, "derived:").startswith("derived:"):
            out.append(f"{name}: not a tunable gain of the gains table")
        elif not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            out.append(f"{name}: bounds [{lo!r}, {hi!r}]: expected low < high, both finite")
        elif not (gain_in_range(name, lo) and gain_in_range(name, hi)):
            out.append(f"{name}: bounds [{lo!r}, {hi!r}] leave its range {gain_range_text(name)} "
                       f"({GAIN_KEYS[name]})")
        elif log and lo <= 0.0:
            out.append(f"{name}: log-uniform bounds need low > 0, got {lo!r}")
    return out


def law_space(law: str, bounds: dict | None = None, only=None) -> dict[str, tuple[float, float, bool]]:
    """The law's search space, with ``bounds`` (name -> (low, high)) overriding or adding
    gains, restricted to ``only`` (names) if given; InputError names what is wrong."""
    from tpmgen.controller_config import LAWS

    if law not in SEARCH_SPACE:
        known = [name for name in LAWS if name in SEARCH_SPACE]
        raise InputError(f"--controller: got {law!r}; expected a law with a search space: {', '.join(known)}")
    space = dict(SEARCH_SPACE[law])
    for name, (lo, hi) in (bounds or {}).items():
        log = space[name][2] if name in space else lo > 0.0   # a new gain: log-uniform if it can be
        space[name] = (float(lo), float(hi), bool(log))
    if only is not None:
        unknown = sorted(set(only) - set(space))
        if unknown:
            raise InputError(f"--gains: {', '.join(unknown)} not in the {law} search space "
                             f"({', '.join(space)}); add it with --bound NAME=LOW:HIGH")
        space = {k: v for k, v in space.items() if k in only}
    problems = space_problems(space)
    if problems:
        raise InputError(f"--bound: {problems[0]}")
    if not space:
        raise InputError(f"--gains: nothing to tune for {law}")
    return space


def rounded(value: float, digits: int = SIGNIFICANT_DIGITS) -> float:
    return float(f"{value:.{digits}g}")


# ------------------------------------------------------------------ rig text with new gains

_HEADER = re.compile(r"^\s*\[([A-Za-z0-9_.\s\"-]+)\]\s*(#.*)?$")


def _table_of(line: str) -> str | None:
    m = _HEADER.match(line)
    return None if m is None or line.lstrip().startswith("[[") else m.group(1).replace(" ", "").replace('"', "")


def _set_line(lines: list[str], table: str, key: str, new: str) -> bool:
    """Sets (or adds) ``key`` in ``[table]``; False when the table is not there."""
    current = start = last = None
    for i, line in enumerate(lines):
        t = _table_of(line)
        if t is not None:
            if current == table:
                break                  # the table ends here
            current = t
            if t == table:
                start = last = i
            continue
        if current == table:
            if re.match(rf"^\s*{re.escape(key)}\s*=", line):
                lines[i] = new
                return True
            if line.strip() and not line.lstrip().startswith("#"):
                last = i
    if start is None:
        return False
    lines.insert(last + 1, new)
    return True


def with_gains(text: str, values: dict[str, float], note: str, defaults: dict[str, float]) -> str:
    """The rig text with each gain (name -> value) set at its rig key, the line commented
    with ``note``. A key missing from its table is added to it; a missing table is added
    with every gain of the table (``defaults``: their values), so its required keys are there."""
    from tpmgen.symbolic.controller import GAIN_KEYS

    lines = text.splitlines()
    for name, value in values.items():
        table, _, key = GAIN_KEYS[name].rpartition(".")
        new = f"{f'{key} = {value!r}':<32} # {note}"
        if not _set_line(lines, table, key, new):
            lines += ["", f"[{table}]"]
            for other, other_key in GAIN_KEYS.items():
                t, _, k = other_key.rpartition(".")
                if t == table and other != name and other not in values and other in defaults:
                    lines.append(f"{k} = {defaults[other]!r}")
            lines.append(new)
    return "\n".join(lines) + "\n"


def _rig_value(rig, key: str) -> float:
    obj = rig
    for part in key.split("."):
        obj = getattr(obj, part)
    return float(obj)


def read_back_problems(rig, values: dict[str, float]) -> list[str]:
    """Gains the parsed rig does not hold at the values written."""
    from tpmgen.symbolic.controller import GAIN_KEYS

    return [f"{GAIN_KEYS[n]}: wrote {v!r}, the rig reads {_rig_value(rig, GAIN_KEYS[n])!r}"
            for n, v in values.items() if _rig_value(rig, GAIN_KEYS[n]) != v]


# ------------------------------------------------------------------ the experiments


@dataclass(frozen=True)
class Case:
    """One closed-loop run of a trial: a builtin trajectory, a plant, a pressure-noise seed."""
    label: str
    trajectory: str
    noise_seed: int
    plant_values: dict | None       # envelope draw: rig key -> value; None: the rig's plant


def cases(env, rig, seed: int, draws: int) -> list[Case]:
    from tpmgen.sim import envelope as ev

    root = np.random.SeedSequence(seed_entropy(seed, TUNE_STREAM))
    nominal_seeds = root.generate_state(2, dtype=np.uint64) % (2**62)
    out = [Case("square", "square", int(nominal_seeds[0]), None), Case("star", "star", int(nominal_seeds[1]), None)]
    for i, stream in enumerate(root.spawn(draws)):
        values, noise = ev.draw(env, rig, stream)
        out.append(Case(f"draw {i}", "square", noise, values))
    return out


_WORKER_CACHE: dict = {}


def _context(rig):
    """This process's firmware and references for a rig (kept across tasks)."""
    ctx = _WORKER_CACHE.get(rig.hash)
    if ctx is None:
        from tpmgen.firmware import Firmware, generated_dir_for

        _WORKER_CACHE.clear()
        fw = Firmware.load(precision="double", source_dir=generated_dir_for(rig) / "double")
        ctx = _WORKER_CACHE[rig.hash] = {"fw": fw, "refs": {}}
        for name in ("square", "star"):
            _references(ctx, rig, name)
        from tpmgen.sim.metrics import forward

        forward(rig, ctx["refs"]["square"][0][:1, :, 0])    # builds the kinematics once, before forks
    return ctx


def _references(ctx, rig, name: str):
    if name not in ctx["refs"]:
        from tpmgen.sim.loop import sample_times
        from tpmgen.trajectory import builtin

        path = builtin(name)
        t = sample_times(path, rig)
        ctx["refs"][name] = (np.ascontiguousarray(path.joint_references(rig, t)), path.cartesian(t)[0])
    return ctx["refs"][name]


def run_case(task) -> dict:
    """One case with one gain set (a picklable task: rig, law, gains, case, envelope source)."""
    from tpmgen.sim import chatter as ch
    from tpmgen.sim import envelope as ev
    from tpmgen.sim.metrics import forward

    rig, law, gains, case, env_source = task
    ctx = _context(rig)
    fw = ctx["fw"]
    refs, p_ref = _references(ctx, rig, case.trajectory)
    g = fw.default_gains()
    for name, value in gains.items():
        setattr(g, name, value)
    plant = None if case.plant_values is None else fw.plant_params(ev.plant_rig(rig, case.plant_values, env_source))
    try:
        logs = fw.simulate(refs, seed=case.noise_seed, law=law, gains=g, plant_params=plant)
    except TpmError as exc:
        return {"label": case.label, "error": str(exc)}
    x = np.asarray(logs["meas"])[:, :, 0]
    rmse = np.sqrt(np.mean((refs[:, :, 0] - x) ** 2, axis=0))
    ee = np.linalg.norm(forward(rig, x) - p_ref, axis=1)
    c = ch.chatter(logs["volts"], rig.control_period_s, rig.valve.voltage_centre_v)
    worst = {k: float(max(c[k])) for k in CHATTER_LIMITS}
    return {"label": case.label, "worst_axis_rmse_m": float(np.max(rmse)),
            "max_ee_error_m": float(np.max(np.where(np.isfinite(ee), ee, np.inf))),
            "chatter": worst, "limit_cycle": bool(any(c["limit_cycle"])), "fault": int(logs["controller"].fault)}


def violation(run: dict) -> float:
    """Sum of ln(value / limit) over the chatter limits a run exceeds, + 1 for a limit cycle,
    + FAULT_VIOLATION when the supervisor latched a fault (the run failed)."""
    v = 0.0
    for k, lim in CHATTER_LIMITS.items():
        x = run["chatter"][k]
        if not x <= lim:
            v += min(math.log(x / lim), VIOLATION_CAP) if math.isfinite(x) else VIOLATION_CAP
    return float(v + (1.0 if run["limit_cycle"] else 0.0) + (FAULT_VIOLATION if run.get("fault") else 0.0))


def _finite(x: float) -> float:
    return min(x, TERM_NOT_FINITE) if math.isfinite(x) else TERM_NOT_FINITE


def score(runs: list[dict]) -> dict:
    """The objective of one trial's runs (nominal square and star first, then the draws)."""
    errors = [r for r in runs if "error" in r]
    if errors:
        return {"score": FAILED_SCORE, "failed": f"{errors[0]['label']}: {errors[0]['error']}"}
    nominal, drawn = runs[:2], runs[2:]
    terms = {"nominal_rmse": max(r["worst_axis_rmse_m"] for r in nominal) / NOMINAL_RMSE_M,
             "nominal_ee": max(r["max_ee_error_m"] for r in nominal) / NOMINAL_EE_M}
    if drawn:
        terms["draws_p95_rmse"] = float(np.percentile([r["worst_axis_rmse_m"] for r in drawn], 95)) / DRAWS_P95_RMSE_M
    terms = {k: _finite(v) for k, v in terms.items()}
    accuracy = max(terms.values())
    violations = [violation(r) for r in runs]
    nominal_v, drawn_v = violations[:2], violations[2:]
    penalty = (CHATTER_WEIGHT * (sum(nominal_v) + (float(np.mean(drawn_v)) if drawn_v else 0.0))
               + sum(v > 0.0 for v in nominal_v) + (float(np.mean([v > 0.0 for v in drawn_v])) if drawn_v else 0.0))
    return {"score": accuracy + penalty, "accuracy": accuracy, "terms": terms, "penalty": float(penalty),
            "mean_violation": float(np.mean(violations)), "feasible": not any(violations),
            "runs_within_chatter_limits": int(sum(1 for v in violations if v == 0.0)), "runs": len(runs),
            "worst_chatter": {k: max(r["chatter"][k] for r in runs) for k in CHATTER_LIMITS},
            "limit_cycles": int(sum(r["limit_cycle"] for r in runs)),
            "faults": int(sum(1 for r in runs if r.get("fault"))),
            "nominal": {r["label"]: {"worst_axis_rmse_m": r["worst_axis_rmse_m"],
                                     "max_ee_error_m": r["max_ee_error_m"], "chatter": r["chatter"],
                                     "limit_cycle": r["limit_cycle"], "fault": r.get("fault", 0)} for r in nominal},
            "draws_p95_worst_axis_rmse_m": (float(np.percentile([r["worst_axis_rmse_m"] for r in drawn], 95))
                                            if drawn else None)}


# ------------------------------------------------------------------ the study


def _sampler(seed: int, n: int):
    import optuna

    trial_seed = int(np.random.SeedSequence([*seed_entropy(seed, SAMPLER_STREAM), int(n)]).generate_state(1)[0])
    return optuna.samplers.TPESampler(seed=trial_seed, n_startup_trials=STARTUP_TRIALS, multivariate=True)


def default_storage(out: Path) -> str:
    return f"sqlite:///{out.parent.resolve() / (out.stem + '.optuna.db')}"


def tune(rig, rig_text: str, law: str, env, out, trials: int = 100, draws: int = 20, seed: int = 0,
         jobs: int | None = None, scheduler: str | None = None, storage: str | None = None,
         study_name: str | None = None, bounds: dict | None = None, only=None, record_path=None,
         command: str = "", progress=None) -> dict:
    """Runs (or resumes) the study and writes the tuned rig and its record; returns the record."""
    import optuna

    from tpmgen import config
    from tpmgen.errors import ConfigError

    out = Path(out)
    if not out.parent.is_dir():
        raise InputError(f"--out: {out}: the directory {out.parent} does not exist")
    if out.suffix != ".toml":
        raise InputError(f"--out: {out}: expected a rig file name ending in .toml")
    record_path = Path(record_path) if record_path else out.with_suffix(".json")
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise InputError(f"--trials: got {trials!r}; expected at least 1")
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 0:
        raise InputError(f"--draws: got {draws!r}; expected 0 or more")
    space = law_space(law, bounds, only)
    storage = storage or default_storage(out)
    study_name = study_name or f"tune-{law}-seed{seed}"
    all_cases = cases(env, rig, seed, draws)

    struct = _context(rig)["fw"].default_gains()     # loaded here: forked workers inherit it
    defaults = {name: float(getattr(struct, name)) for name, _ in struct._fields_}
    coupled = {c: (lead, defaults[c] / defaults[lead]) for lead, cs in COUPLED.items() if lead in space
               for c in cs}
    settings = {"law": law, "seed": int(seed), "draws": draws, "rig_hash": rig.hash, "envelope": env.as_dict(),
                "space": {k: list(v) for k, v in space.items()}, "objective": OBJECTIVE_VERSION}

    def gains_of(params: dict) -> dict:
        g = {k: rounded(v) for k, v in params.items()}
        for c, (lead, ratio) in coupled.items():
            g[c] = rounded(g[lead] * ratio)
        return g

    import warnings

    from optuna.trial import TrialState

    from tpmgen.sim.executor import Runner

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    with Runner(jobs, scheduler) as runner:       # a bad --scheduler fails before the storage is made
        try:
            study = optuna.create_study(storage=storage, study_name=study_name, direction="minimize",
                                        load_if_exists=True)
        except (ValueError, ImportError, optuna.exceptions.OptunaError) as exc:
            raise InputError(f"--storage: {storage}: {exc}") from None
        stored = study.user_attrs.get("settings")
        if stored is None:
            study.set_user_attr("settings", settings)
            study.set_user_attr("command", command)
            study.enqueue_trial({k: float(min(max(defaults[k], lo), hi)) for k, (lo, hi, _) in space.items()})
        elif stored != json.loads(json.dumps(settings)):
            differ = sorted(k for k in settings if json.loads(json.dumps(settings[k])) != stored.get(k))
            raise InputError(f"--study: {study_name} in {storage} was run with other settings "
                             f"({', '.join(differ)}); give another --study or --storage, or the same settings "
                             "to resume it")
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            study.tell(t.number, state=TrialState.FAIL)        # left by an interrupted run
        t0 = time.perf_counter()
        resumed_from = done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        if progress:
            progress(done)
        while done < trials:
            study.sampler = _sampler(seed, done)
            trial = study.ask()
            try:
                params = {k: trial.suggest_float(k, lo, hi, log=log) for k, (lo, hi, log) in space.items()}
                gains = gains_of(params)
                result = evaluate(rig, rig_text, law, gains, all_cases, env.source, defaults, runner)
            except BaseException:
                study.tell(trial, state=TrialState.FAIL)
                raise
            trial.set_user_attr("gains", gains)
            trial.set_user_attr("metrics", result)
            study.tell(trial, result["score"])
            done += 1
            if progress:
                progress(done)
        where = runner.where
    wall = time.perf_counter() - t0

    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    best = min(complete, key=lambda t: (t.value, t.number))
    best_gains = best.user_attrs["gains"]
    note = f"tuned: {record_path.name} (tpmgen tune --controller {law}, trial {best.number})"
    text = with_gains(rig_text, best_gains, note, defaults)
    try:
        tuned = config.parse_rig(text, file=str(out))
    except ConfigError as exc:          # every trial's rig was checked: this is a bug
        raise TpmError(f"tune: the tuned rig does not load ({exc})") from None
    problems = read_back_problems(tuned, best_gains)
    if problems:
        raise TpmError(f"tune: the tuned rig file does not hold the tuned gains: {problems[0]}")
    from tpmgen.benchmark import machine_info

    record = {
        "command": command, "law": law, "seed": int(seed), "trials": trials, "draws": draws,
        "rig": {"base": rig.source, "name": rig.name, "hash": rig.hash, "out": str(out), "out_hash": tuned.hash},
        "envelope": {"source": env.source, "ranges": env.as_dict()},
        "objective": {"version": OBJECTIVE_VERSION, "chatter_limits": CHATTER_LIMITS,
                      "nominal_rmse_m": NOMINAL_RMSE_M, "nominal_ee_m": NOMINAL_EE_M,
                      "draws_p95_rmse_m": DRAWS_P95_RMSE_M, "chatter_weight": CHATTER_WEIGHT,
                      "cases": [{"label": c.label, "trajectory": c.trajectory, "noise_seed": c.noise_seed,
                                 "plant": c.plant_values} for c in all_cases]},
        "space": {k: {"low": lo, "high": hi, "log": log} for k, (lo, hi, log) in space.items()},
        "study": {"name": study_name, "storage": storage, "sampler": "TPESampler(multivariate, re-seeded per trial)",
                  "startup_trials": STARTUP_TRIALS, "complete": len(complete),
                  "failed": len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,))),
                  "resumed_from": resumed_from, "ran_on": where, "wall_s": wall,
                  "feasible": int(sum(1 for t in complete if t.user_attrs["metrics"].get("feasible")))},
        "start": _trial_summary(complete[0]) if complete and complete[0].number == 0 else None,
        "best_trial": _trial_summary(best),
        "trials_detail": [{"number": t.number, "value": t.value,
                           "accuracy": t.user_attrs["metrics"].get("accuracy"),
                           "mean_violation": t.user_attrs["metrics"].get("mean_violation"),
                           "feasible": t.user_attrs["metrics"].get("feasible", False),
                           "gains": t.user_attrs["gains"]} for t in complete],
        "machine": machine_info(),
    }
    _write_atomic(out, text)
    _write_atomic(record_path, json.dumps(record, indent=1) + "\n")
    record["record"] = str(record_path)
    return record



def _trial_summary(t) -> dict:
    return {"number": t.number, "value": t.value, "gains": t.user_attrs["gains"], "metrics": t.user_attrs["metrics"]}


def evaluate(rig, rig_text: str, law: str, gains: dict, all_cases: list, env_source: str, defaults: dict,
             runner) -> dict:
    """One trial: its gains as a rig file must load (the rig's rules), then every case runs."""
    from tpmgen import config
    from tpmgen.errors import ConfigError

    try:
        config.parse_rig(with_gains(rig_text, gains, "candidate", defaults), file="<candidate>")
    except ConfigError as exc:
        return {"score": FAILED_SCORE, "failed": f"not a valid rig: {exc}"}
    runs = runner.map(run_case, [(rig, law, gains, c, env_source) for c in all_cases])
    return score(runs)


def _write_atomic(path: Path, text: str) -> None:
    with atomic_text_file(path) as fh:
        fh.write(text)
