"""Tune one law's gains with the objective of tpmgen.sim.tuning (the rig defaults' method).

    .venv/bin/python bench/tune_gains.py --law ait2fc-stfsmc [--evaluations N] [--seed S]
        [--command-limit V] [--start GAINS.json] [--keys k ...] [--draws 20]
        [--nominal-seeds 0 ...] [--rig-digits 5] [--nominal-weight W] [--objective soft-max|accuracy]
        [--out FILE.json]

Starts from the rig's gains (or GAINS.json: gain name -> value, or a bench_command_activity
row's "gains"; gains in it that the law's search does not move, such as the acceleration
estimate's for the SMC, are held at their given values), runs the seeded random search on the generated closed loop and prints the
best point's experiments and the lines to put in the rig file. Progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tpmgen import config  # noqa: E402
from tpmgen.benchmark import machine_info  # noqa: E402
from tpmgen.errors import TpmError  # noqa: E402
from tpmgen.sim import tuning  # noqa: E402
from tpmgen.symbolic.controller import GAIN_KEYS  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", choices=sorted(tuning.SEARCH), required=True)
    ap.add_argument("--evaluations", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--command-limit", type=float, default=0.0,
                    help="limit on the worst-axis RMS valve command change per step, V (0: none)")
    ap.add_argument("--start", default=None, help="JSON file of starting gains (default: the rig's)")
    ap.add_argument("--keys", nargs="+", default=None, help="move only these gains")
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--nominal-seeds", type=int, nargs="+", default=[0],
                    help="pressure-noise seeds of the nominal runs (default 0, the benchmark's)")
    ap.add_argument("--rig-digits", type=int, default=None,
                    help="evaluate every candidate rounded to this many significant digits (5: the rig file's)")
    ap.add_argument("--nominal-weight", type=float, default=0.0,
                    help="weight of the mean nominal term added to the soft maximum (0: the soft maximum alone)")
    ap.add_argument("--objective", choices=tuning.OBJECTIVES, default="soft-max",
                    help="soft-max (the PID's) or accuracy (nominal RMSE; robustness and "
                         "end-effector error as constraints, tuning.ACCURACY_LIMITS)")
    ap.add_argument("--rig", default=None)
    ap.add_argument("--out", default=None, help="write the best gains and their evaluation here")
    args = ap.parse_args(argv)
    if args.evaluations < 0 or args.draws < 0 or args.command_limit < 0.0:
        ap.error("--evaluations, --draws and --command-limit must be >= 0")
    if not 0.0 <= args.nominal_weight < float("inf"):
        ap.error(f"--nominal-weight: expected a finite number >= 0, got {args.nominal_weight}")
    if args.objective == "accuracy" and args.draws < 1:
        ap.error("--objective accuracy constrains the draws' 95th percentile: give --draws >= 1")
    if args.objective == "accuracy" and args.nominal_weight != 0.0:
        ap.error("--nominal-weight belongs to the soft-max objective; the accuracy objective scores the nominal RMSE alone")
    if args.rig_digits is not None and not 1 <= args.rig_digits <= 17:
        ap.error(f"--rig-digits: expected 1-17 significant digits, got {args.rig_digits}")
    names = list(tuning.SEARCH[args.law])
    if args.keys is not None and (not args.keys or set(args.keys) - set(names)):
        ap.error(f"--keys: expected some of the {args.law} search's gains ({', '.join(names)}), got {args.keys}")
    rig = config.load_rig(args.rig)
    loop = tuning.ClosedLoop(rig, draws=args.draws, nominal_seeds=args.nominal_seeds,
                              rig_digits=args.rig_digits, nominal_weight=args.nominal_weight,
                              objective=args.objective)
    start = {k: getattr(loop.defaults, k) for k in names}
    if args.start:
        given = json.loads(Path(args.start).read_text(encoding="utf-8"))
        unknown = sorted(set(given) - set(GAIN_KEYS))
        if unknown:
            ap.error(f"--start: {', '.join(unknown)} are not controller gains (tpm_gains)")
        start.update({k: float(v) for k, v in given.items()})
    t0 = time.perf_counter()

    def log(it, ev):
        nom = " ".join(f"{n} {r['rmse_m'] * 1e3:.3f}/{r['max_ee_error_m'] * 1e3:.3f} mm" for n, r in ev["nominal"].items())
        p95 = "-" if ev["draws_p95_m"] is None else f"{ev['draws_p95_m'] * 1e3:.3f}"
        print(f"{it} {time.perf_counter() - t0:.0f}s score {ev['score']:.3f} {nom} p95 {p95} "
              f"corners {ev['corners_worst_m'] * 1e3:.3f} mm step {ev['command_step_rms_v']:.3f} V",
              file=sys.stderr, flush=True)

    try:
        best, ev = tuning.search(loop, args.law, start, args.evaluations, args.seed, args.command_limit,
                                 args.keys, log)
    except TpmError as err:
        ap.error(str(err))
    if "w_u" in best:            # the search keeps the rig's ratio of the lower to the upper width
        best["w_l"] = loop.gains(best).w_l
    # The rig file holds 5 significant digits, and the objective is sensitive to them: what
    # the rounded lines give is evaluated and reported too.
    digits = 5 if args.rig_digits is None else args.rig_digits
    rounded = tuning.rounded(best, digits)
    ev_rounded = loop.evaluate(args.law, rounded, args.command_limit)
    out = {"machine": machine_info(), "law": args.law, "seed": args.seed, "evaluations": args.evaluations,
           "command_limit_v": args.command_limit, "draws": args.draws,
           "nominal_seeds": args.nominal_seeds, "rig_digits": args.rig_digits,
           "nominal_weight": args.nominal_weight, "objective": args.objective,
           "accuracy_limits": dict(tuning.ACCURACY_LIMITS) if args.objective == "accuracy" else None, "start": start, "gains": best,
           "evaluation": ev, "rounded_gains": rounded, "rounded_evaluation": ev_rounded,
           "closed_loop_runs": loop.runs,
           "wall_s": time.perf_counter() - t0,
           "command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])])}
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1), encoding="utf-8")
    print(json.dumps({"evaluation": ev, "rounded_evaluation": ev_rounded}, indent=1))
    print("\n".join(tuning.rig_lines(best, digits)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
