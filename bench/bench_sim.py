"""Closed-loop experiments: accuracy per controller and path, speed of each backend side by side.

    .venv/bin/python bench/bench_sim.py [--paths square star] [--controllers ...]
        [--backends reference firmware] [--repeat N] [--robustness-runs N] [--rig FILE] [--json]

For every path and controller, every backend runs the same closed loop (same seed) one after
the other in this process; the table gives per-axis RMSE, the max end-effector error, wall
time, the real-time factor and the firmware/reference speed ratio. The firmware loop (tens of
milliseconds) runs --repeat times and its fastest run is the figure, the runs' spread being the
shared machine's load; the reference runs once (its ratio is then a little in the firmware's
favour; all runs are in the JSON). A backend that cannot run
(the firmware closed loop not built) is reported as such, not skipped silently.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from tpmgen import config, trajectory  # noqa: E402
from tpmgen.benchmark import machine_info  # noqa: E402
from tpmgen.errors import TpmError  # noqa: E402
from tpmgen.sim import loop, metrics  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", nargs="+", default=["square", "star"])
    ap.add_argument("--controllers", nargs="+", default=list(loop.CONTROLLERS))
    ap.add_argument("--backends", nargs="+", default=["reference", "firmware"])
    ap.add_argument("--robustness-runs", type=int, default=0, help="also run the Monte Carlo (firmware)")
    ap.add_argument("--robustness-backend", default="firmware")
    ap.add_argument("--cvodes", action="store_true",
                    help="also replay each path's first reference run open loop through CVODES")
    ap.add_argument("--repeat", type=int, default=5,
                    help="firmware runs per path and controller; the fastest wall time is reported (the "
                         "runs are identical, the spread is the machine's load)")
    ap.add_argument("--rig", default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rig = config.load_rig(args.rig)
    rows = []
    kept = {}
    for name in args.paths:
        path = trajectory.load(name)
        path.check(rig)
        for ctrl in args.controllers:
            by_backend = {}
            for backend in args.backends:
                try:
                    r = loop.run(path, rig, controller=ctrl, backend=backend, seed=0, check=False)
                    walls = [r.wall_s]
                    for _ in range(args.repeat - 1 if backend == "firmware" else 0):
                        again = loop.run(path, rig, controller=ctrl, backend=backend, seed=0, check=False)
                        if not np.array_equal(again.state, r.state):
                            raise TpmError(f"{name} {ctrl} {backend}: a repeated run differs")
                        walls.append(again.wall_s)
                except TpmError as exc:
                    by_backend[backend] = {"error": str(exc)}
                    print(f"{name:7s} {ctrl:14s} {backend:9s} cannot run: {exc}", file=sys.stderr)
                    continue
                m = metrics.compute(r, rig)
                if backend == "reference":
                    kept.setdefault(name, r)
                by_backend[backend] = {
                    "rmse_axis_m": m.rmse_axis_m.tolist(), "max_axis_m": m.max_axis_m.tolist(),
                    "max_ee_error_m": m.max_ee_error_m, "t_max_ee_error_s": m.t_max_ee_error_s,
                    "command_step_rms_v": m.command_step_rms_v.tolist(),
                    "command_reversals_per_s": m.command_reversals_per_s.tolist(),
                    "wall_s": min(walls), "wall_runs_s": walls, "real_time_factor": r.duration_s / min(walls),
                    "duration_s": r.duration_s}
                b = by_backend[backend]
                print(f"{name:7s} {ctrl:14s} {backend:9s} RMSE cm " +
                      " ".join(f"{v * 100:.4f}" for v in b["rmse_axis_m"]) +
                      f"  max EE {b['max_ee_error_m'] * 100:.4f} cm at {b['t_max_ee_error_s']:.3f} s"
                      "  command step RMS " + " ".join(f"{v:.3f}" for v in b["command_step_rms_v"]) + " V"
                      f"  wall {b['wall_s']:.3f} s ({b['real_time_factor']:.1f}x real time"
                      + (f", fastest of {len(walls)}, median {float(np.median(walls)):.3f} s" if len(walls) > 1 else "")
                      + ")", file=sys.stderr)
            row = {"path": name, "controller": ctrl, "backends": by_backend}
            ok = [b for b in ("reference", "firmware") if "wall_s" in by_backend.get(b, {})]
            if len(ok) == 2:
                row["firmware_speedup"] = by_backend["reference"]["wall_s"] / by_backend["firmware"]["wall_s"]
                print(f"{'':7s} {'':14s} firmware/reference speed ratio {row['firmware_speedup']:.1f}x",
                      file=sys.stderr)
            rows.append(row)
    out = {"machine": machine_info(), "rig": rig.name, "rig_hash": rig.hash, "rows": rows,
           "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])])}
    if args.cvodes:
        from tpmgen.sim import cvodes

        out["cvodes"] = {}
        for name, r in kept.items():
            t0 = time.perf_counter()
            cv, events, calls = cvodes.integrate_profile(rig, r.volts[:-1], r.state[0])
            d = np.abs(cv[:, :, 0] - r.state[:, :, 0])
            inside = bool(np.all((r.state[:, :, 0] > 0) & (r.state[:, :, 0] < rig.geometry.stroke_m)))
            out["cvodes"][name] = {"controller": r.controller, "max_abs_x1_diff_m": float(d.max()),
                                   "max_abs_x1_diff_axis_m": d.max(axis=0).tolist(), "events": len(events),
                                   "inside_stroke": inside, "cvodes_calls": calls,
                                   "wall_s": time.perf_counter() - t0}
            print(f"cvodes {name} ({r.controller} voltages): max |x1 fixed-step - CVODES| = {d.max():.3g} m "
                  f"(per axis {', '.join(f'{v:.3g}' for v in d.max(axis=0))}), {len(events)} eq 24 events, "
                  f"inside stroke: {inside}", file=sys.stderr)
    if args.robustness_runs:
        from tpmgen.sim import robustness

        try:
            res = robustness.sweep(rig, trajectory.load("square"), runs=args.robustness_runs, spread=0.3,
                                   seed=0, backend=args.robustness_backend)
            out["robustness"] = {k: v for k, v in res.items() if k != "runs_detail"}
            print(f"robustness square +-30 % x{args.robustness_runs}: RMSE median "
                  f"{res['rmse_m']['median'] * 100:.4f} cm, p95 {res['rmse_m']['p95'] * 100:.4f} cm, "
                  f"worst {res['rmse_m']['worst'] * 100:.4f} cm, {res['wall_s']:.1f} s", file=sys.stderr)
        except TpmError as exc:
            out["robustness"] = {"error": str(exc)}
            print(f"robustness cannot run: {exc}", file=sys.stderr)
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
