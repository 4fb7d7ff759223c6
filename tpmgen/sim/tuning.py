"""Gain tuning on the generated closed loop: the objective the rig's defaults were tuned with.

Every evaluation runs the whole loop in the generated C with runtime gains
(``Firmware.simulate``): the square and the star on the nominal plant, the square on
``draws`` perturbed plants (+-30 %, as ``tpmgen robustness`` but from seed 7, so the
benchmark's 200 draws of seed 0 are not tuned on) and on nine corner plants at the bounds of that spread.
The nominal runs use the pressure-noise seeds ``nominal_seeds`` (default 0, the benchmark's; the
defaults were tuned on 101-105, held out from the benchmark's 0-9): per
experiment, the RMS over the seeds of each seed's worst-axis RMSE and worst-axis command step
(at least the worst axis of the pooled runs), and the worst end-effector error. The score is a soft maximum (log-sum-exp, weight 8) of
  worst-axis RMSE / 0.5 mm and max end-effector error / 2 mm, per experiment;
  the 95th percentile of the draws' worst-axis RMSE / 1 mm;
  the worst corner's RMSE / 1.5 mm;
plus ``nominal_weight`` (default 0; the PID's search uses 0.5) times the mean
of the four nominal terms (worst-axis RMSE and max end-effector error, both experiments), so that
nominal accuracy counts where a robustness term binds the soft maximum;
plus, with a command limit L > 0, 10 (a / L - 1) when the worst-axis RMS change of the valve
command per control step a (nominal experiments) exceeds L.
``objective="accuracy"`` scores instead the mean over the two experiments of the nominal
worst-axis RMSE / 0.5 mm, with the other terms as constraints (ACCURACY_LIMITS): 10 (v / limit - 1)
for each that exceeds its limit, v / limit capped at 50 like the terms (a value that is not
finite counts as the cap), and the command limit as above; it needs draws >= 1. This is the targets'
comparison (nominal RMSE) with the robustness and end-effector targets as constraints; the
defaults of AIT2FC-STFSMC and the SMC were tuned with it (the PID's with the soft maximum and
nominal_weight 0.5).
The search moves 1-3 gains at a time by log-uniform factors from the best point, the moves
halved after half the budget, seeded; a preload gain that starts at 0 (off) moves from
``ZERO_ENTRY``, and any other gain at 0 is refused.
"""

from __future__ import annotations

import numbers

import numpy as np

from tpmgen.errors import TpmError
from tpmgen.sim.metrics import command_activity

# Plant factors at the +-30 % bounds that the draws rarely reach together: less friction,
# lower supply and a slower valve; a light actuator with a slow valve and a large dead
# volume; and mixtures (docs/controller.md, "Tuning").
CORNERS = (
    dict(moving_mass=1.0, viscous_friction=0.7, coulomb_static_friction=0.7, dead_volume=1.0, supply_pressure=0.7, valve_lag=1.3),
    dict(moving_mass=1.3, viscous_friction=0.7, coulomb_static_friction=0.7, dead_volume=1.3, supply_pressure=0.7, valve_lag=1.3),
    dict(moving_mass=0.7, viscous_friction=0.7, coulomb_static_friction=0.7, dead_volume=0.7, supply_pressure=1.3, valve_lag=1.3),
    dict(moving_mass=1.3, viscous_friction=1.3, coulomb_static_friction=1.3, dead_volume=1.3, supply_pressure=0.7, valve_lag=0.7),
    dict(moving_mass=0.7, viscous_friction=1.3, coulomb_static_friction=1.3, dead_volume=0.7, supply_pressure=1.3, valve_lag=1.0),
    dict(moving_mass=1.3, viscous_friction=0.7, coulomb_static_friction=0.7, dead_volume=0.7, supply_pressure=1.3, valve_lag=1.3),
    dict(moving_mass=0.7, viscous_friction=0.8, coulomb_static_friction=1.0, dead_volume=1.3, supply_pressure=0.75, valve_lag=1.3),
    dict(moving_mass=0.7, viscous_friction=0.8, coulomb_static_friction=1.25, dead_volume=1.15, supply_pressure=0.95, valve_lag=1.25),
    dict(moving_mass=0.7, viscous_friction=1.0, coulomb_static_friction=1.0, dead_volume=1.0, supply_pressure=0.7, valve_lag=1.3),
)
DRAW_SEED = 7

OBJECTIVES = ("soft-max", "accuracy")
# Constraints of the "accuracy" objective: the targets (max end-effector error 2 mm,
# 95th percentile over 200 draws 1 mm) with a 20 % margin, since the objective sees other
# draws (20, from DRAW_SEED) and other noise seeds than the benchmark; the corners keep the
# soft maximum's 1.5 mm scale as a guard against losing stability at the spread's bounds.
ACCURACY_LIMITS = {"max_ee_error_m": 1.6e-3, "draws_p95_m": 0.8e-3, "corners_worst_m": 1.5e-3}

# Gains each law's search moves, with the factor of its widest log-uniform move. The
# acceleration estimate's four are AIT2FC-STFSMC's (and the PID's preload reads kappa_pa);
# the SMC has its own (ESTIMATE_SMC).
ESTIMATE = {"lam_pa": 1.0, "k_pa": 2.0, "v_stick": 2.0, "kappa_pa": 1.2}
ESTIMATE_SMC = {f"{k}_smc": v for k, v in ESTIMATE.items()}
POLES = ("lam_pa", "lam_pa_smc")      # poles in [0, 1): moved additively
_ESTIMATE_BOUNDS = {"lam_pa": (0.0, 0.98), "kappa_pa": (0.0, 1.5), "k_pa": (0.0, 2.0)}
SEARCH = {
    "ait2fc-stfsmc": {"u_blend": 3.0, "c1": 2.0, "c2": 2.0, "phi": 2.0, "g_s": 2.0, "w_u": 1.3, "alpha_slope": 2.0,
                      "eta1": 10.0, "eta2": 4.0, "rho_max": 4.0, "M2": 4.0, "k_ffv": 1.5, "k_ffa": 3.0,
                      "tau_ff": 3.0, "k_st": 3.0, **ESTIMATE},
    "smc": {"u_blend_smc": 3.0, "eta": 2.0, "k_switch": 2.0, "c1_smc": 2.0, "c2_smc": 2.0, "phi_smc": 2.0,
            "k_st_smc": 3.0, **ESTIMATE_SMC},
    "pid": {"u_blend_pid": 3.0, "kp": 2.0, "ki": 2.0, "kd": 2.0, "kff": 2.0, "i_max": 2.0, "k_st_pid": 3.0},
}
BOUNDS = {**_ESTIMATE_BOUNDS, **{f"{k}_smc": b for k, b in _ESTIMATE_BOUNDS.items()},
          "u_blend": (1e-4, 1.0), "u_blend_smc": (1e-4, 1.0), "u_blend_pid": (1e-4, 1.0)}
# A log-uniform move cannot leave 0. The preload gains are 0 when the preload is off (the
# PID's default), so a search that starts there moves them from this value (1/N, the order
# of the tuned gains) instead; any other gain that starts at 0 is refused by search().
ZERO_ENTRY = {"k_st": 1e-3, "k_st_pid": 1e-3, "k_st_smc": 1e-3}


class ClosedLoop:
    """The generated rig's firmware loop with runtime gains, on the experiments of the objective."""

    def __init__(self, rig, draws: int = 20, precision: str = "double", nominal_seeds=(0,),
                 rig_digits: int | None = None, nominal_weight: float = 0.0, objective: str = "soft-max"):
        from tpmgen.firmware import Firmware, generated_dir_for
        from tpmgen.sim import robustness
        from tpmgen.sim.loop import sample_times
        from tpmgen.sim.metrics import forward
        from tpmgen.trajectory import builtin

        self.rig = rig
        # With rig_digits, every gain is evaluated as the rig file would hold it (rounded to
        # that many significant digits): the objective is noisy enough in the gains that a
        # search's best point and its rounded lines can differ (bench/results/tuning-round3/README.md).
        if rig_digits is not None and (isinstance(rig_digits, bool) or not isinstance(rig_digits, int)
                                       or not 1 <= rig_digits <= 17):
            raise TpmError(f"tuning: rig_digits: expected None or 1-17 significant digits, got {rig_digits!r}")
        self.rig_digits = rig_digits
        if (isinstance(nominal_weight, (bool, np.bool_)) or not isinstance(nominal_weight, numbers.Real)
                or not 0.0 <= nominal_weight < float("inf")):
            raise TpmError(f"tuning: nominal_weight: expected a finite number >= 0, got {nominal_weight!r}")
        self.nominal_weight = float(nominal_weight)
        if objective not in OBJECTIVES:
            raise TpmError(f"tuning: objective: expected one of {', '.join(OBJECTIVES)}, got {objective!r}")
        if objective == "accuracy" and draws < 1:
            raise TpmError("tuning: objective: the accuracy objective constrains the draws' 95th percentile; "
                           f"give draws >= 1, got {draws!r}")
        if objective == "accuracy" and self.nominal_weight != 0.0:
            raise TpmError("tuning: nominal_weight belongs to the soft-max objective; the accuracy objective "
                           "scores the nominal RMSE alone")
        self.objective = objective
        if isinstance(nominal_seeds, (str, bytes)) or not all(
                isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in nominal_seeds):
            raise TpmError(f"tuning: nominal_seeds: expected non-negative integer seeds, got {nominal_seeds!r}")
        self.nominal_seeds = tuple(int(v) for v in nominal_seeds)
        if not self.nominal_seeds:
            raise TpmError("tuning: nominal_seeds is empty; give at least one pressure-noise seed")
        self.fw = Firmware.load(precision=precision, source_dir=generated_dir_for(rig) / precision)
        self.defaults = self.fw.default_gains()
        self.refs, self.p_ref = {}, {}
        for name in ("square", "star"):
            path = builtin(name)
            t = sample_times(path, rig)
            self.refs[name] = path.joint_references(rig, t)
            self.p_ref[name] = path.cartesian(t)[0]
        self._forward = forward
        self.draws = []
        for i in range(draws):
            factors, noise_seed = robustness.draw(DRAW_SEED, i, 0.3)
            self.draws.append((noise_seed, self.fw.plant_params(robustness.perturbed_rig(rig, factors))))
        self.corners = [self.fw.plant_params(robustness.perturbed_rig(rig, f)) for f in CORNERS]
        self.runs = 0

    def gains(self, values: dict):
        g = self.fw.default_gains()
        if self.rig_digits is not None:
            values = rounded(values, self.rig_digits)
        for k, v in values.items():
            setattr(g, k, float(v))
        if "w_u" in values:        # the footprint of uncertainty keeps the rig's ratio
            g.w_l = float(values["w_u"]) * self.defaults.w_l / self.defaults.w_u
            if self.rig_digits is not None:
                g.w_l = rounded({"w_l": g.w_l}, self.rig_digits)["w_l"]
        return g

    def run(self, law: str, values: dict, name: str = "square", seed: int = 0, plant=None,
            end_effector: bool = False) -> dict:
        """Worst-axis RMSE (m), worst-axis command step RMS (V) and, if asked, max EE error (m)."""
        refs = self.refs[name]
        self.runs += 1
        logs = self.fw.simulate(refs, seed=seed, law=law, gains=self.gains(values), plant_params=plant)
        x = np.asarray(logs["meas"])[:, :, 0]
        e = refs[:, :, 0] - x
        step_rms, _ = command_activity(logs["volts"], (refs.shape[0] - 1) * self.rig.control_period_s)
        out = {"rmse_m": float(np.max(np.sqrt(np.mean(e**2, axis=0)))),
               "command_step_rms_v": float(np.max(step_rms))}
        if end_effector:
            ee = np.linalg.norm(self._forward(self.rig, x) - self.p_ref[name], axis=1)
            out["max_ee_error_m"] = float(np.max(np.where(np.isfinite(ee), ee, np.inf)))
        return out

    def nominal(self, law: str, values: dict, name: str) -> dict:
        """:meth:`run` on the nominal plant over the nominal seeds (RMS over them; worst EE)."""
        runs = [self.run(law, values, name, seed, end_effector=True) for seed in self.nominal_seeds]
        def pooled(key):
            return float(np.sqrt(np.mean([r[key] ** 2 for r in runs])))
        return {"rmse_m": pooled("rmse_m"), "command_step_rms_v": pooled("command_step_rms_v"),
                "max_ee_error_m": max(r["max_ee_error_m"] for r in runs)}

    def evaluate(self, law: str, values: dict, command_limit_v: float = 0.0) -> dict:
        """Every experiment of the objective, and the score (lower is better; inf: refused gains)."""
        try:
            nominal = {n: self.nominal(law, values, n) for n in self.refs}
            draws = [self.run(law, values, "square", s, p)["rmse_m"] for s, p in self.draws]
            corners = [self.run(law, values, "square", 11 + j, p)["rmse_m"] for j, p in enumerate(self.corners)]
        except TpmError:
            return {"score": np.inf}
        terms = [r["rmse_m"] / 0.5e-3 for r in nominal.values()] + [r["max_ee_error_m"] / 2e-3 for r in nominal.values()]
        draws_p95 = float(np.percentile(draws, 95)) if draws else None
        if draws:
            terms.append(draws_p95 / 1e-3)
        terms.append(max(corners) / 1.5e-3)
        t = np.minimum(np.array(terms), 50.0)
        if self.objective == "accuracy":
            score = float(np.mean(t[:2]))
            measured = {"max_ee_error_m": max(r["max_ee_error_m"] for r in nominal.values()),
                        "draws_p95_m": draws_p95, "corners_worst_m": max(corners)}
            for key, limit in ACCURACY_LIMITS.items():
                ratio = measured[key] / limit
                score += 10.0 * (min(ratio, 50.0) - 1.0 if ratio > 1.0 or not np.isfinite(ratio) else 0.0)
        else:
            score = float(np.log(np.sum(np.exp(8.0 * t))) / 8.0)
            # The soft maximum follows the binding term alone: the nominal terms (the first four)
            # would be left free wherever another term binds. nominal_weight adds their mean.
            score += self.nominal_weight * float(np.mean(t[:4]))
        activity = max(r["command_step_rms_v"] for r in nominal.values())
        if command_limit_v > 0.0 and activity > command_limit_v:
            score += 10.0 * (activity / command_limit_v - 1.0)
        return {"score": score, "nominal": nominal, "draws_p95_m": draws_p95,
                "corners_worst_m": max(corners), "command_step_rms_v": activity}


def search(loop: ClosedLoop, law: str, start: dict, evaluations: int, seed: int = 0,
           command_limit_v: float = 0.0, keys=None, log=None) -> tuple[dict, dict]:
    """Random search from ``start`` (gain name -> value); returns the best gains and their evaluation."""
    spans = {k: v for k, v in SEARCH[law].items() if keys is None or k in keys}
    names = list(spans)
    if not names:
        raise TpmError(f"tuning: none of {sorted(keys)} is a gain of the {law} search ({', '.join(SEARCH[law])})")
    stuck = [k for k in names if k not in POLES and k not in ZERO_ENTRY and start.get(k) == 0.0]
    if stuck:
        raise TpmError(f"tuning: {', '.join(stuck)} start at 0, which a log-uniform move cannot leave; "
                       "give a nonzero start or leave them out of the keys")
    rng = np.random.default_rng([int(seed), len(names)])
    best = dict(start)
    best_ev = loop.evaluate(law, best, command_limit_v)
    for it in range(evaluations):
        cand = dict(best)
        shrink = 1.0 if it < evaluations // 2 else 0.5
        for k in rng.choice(names, size=int(rng.integers(1, min(3, len(names)) + 1)), replace=False):
            s = np.log(spans[k]) * shrink
            lo, hi = BOUNDS.get(k, (0.0, np.inf))
            if k in POLES:             # a pole in [0, 1): moved additively
                v = best[k] + rng.uniform(-0.15, 0.15) * shrink
            else:
                v = (best[k] or ZERO_ENTRY.get(k, 0.0)) * float(np.exp(rng.uniform(-s, s)))
            cand[k] = float(np.clip(v, lo, hi))
        ev = loop.evaluate(law, cand, command_limit_v)
        if ev["score"] < best_ev["score"]:
            best, best_ev = cand, ev
            if log is not None:
                log(it, best_ev)
    return best, best_ev


def rounded(values: dict, digits: int = 5) -> dict:
    """The gains rounded to ``digits`` significant digits (5: as the rig file holds them)."""
    return {k: float(f"{v:.{digits}g}") for k, v in values.items()}


def rig_lines(values: dict, digits: int = 5) -> list[str]:
    """``table.key = value`` lines for the rig file (:func:`rounded`)."""
    from tpmgen.symbolic.controller import GAIN_KEYS

    return [f"{GAIN_KEYS[k]} = {v:.{digits}g}" for k, v in rounded(values, digits).items()]
