"""The ``pick-place`` sub-command (registered by tpmgen.cli)."""

from __future__ import annotations

import argparse
import sys

from tpmgen import limits


def _cmd_pick_place(args: argparse.Namespace) -> int:
    from tpmgen.output import emit_json
    from tpmgen.pickplace.cell import CellConfig
    from tpmgen.pickplace.run import run_many

    if args.plot:
        from tpmgen.inputs import writable_dir

        writable_dir(args.plot, "--plot")
    cfg = CellConfig(belt_speed_m_s=args.belt_speed, precision=args.precision)
    say = None if args.quiet else (lambda msg: print(f"pick-place: {msg}", file=sys.stderr, flush=True))
    out = run_many(args.runs, args.seed, cfg, progress=say, keep_traces=1 if args.plot else 0)
    results = out.pop("_results")
    if args.plot:
        from tpmgen.pickplace.plots import write_figures

        out["plots"] = [str(p) for p in write_figures(results, cfg, args.plot)]
    if args.json:
        emit_json(out)
    else:
        print(format_report(out))
    return 0 if out["targets_met"] else 1


def format_report(out: dict) -> str:
    def mm(v):
        return "n/a" if v is None or v != v else f"{v * 1e3:.2f} mm"

    lines = [
        f"pick-place: {out['successes']}/{out['runs']} objects gripped ({out['success_rate'] * 100:.0f} %), "
        f"belt {out['belt_speed_m_s'] * 100:.1f} cm/s, capture tolerance {out['capture_tolerance_m'] * 1e3:.0f} mm",
        f"  grip position error: median {mm(out['grip_error_median_m'])}, p95 {mm(out['grip_error_p95_m'])}, "
        f"max {mm(out['grip_error_max_m'])} (target p95 <= {out['targets']['grip_error_p95_m'] * 1e3:.1f} mm)",
        f"  grip height error: p95 {mm(out['grip_error_z_p95_m'])}; vision prediction error p95 "
        f"{mm(out['prediction_error_p95_m'])}",
        f"  cycle time per object: mean {out['cycle_time_s']:.2f} s, max {out['cycle_time_max_s']:.2f} s"
        if out["cycle_time_s"] is not None else "  cycle time: n/a",
    ]
    failed = [r for r in out["per_run"] if not r["success"]]
    for r in failed[:10]:
        lines.append(f"  run {r['run']}: {r['reason']}")
    for p in out.get("plots", []):
        lines.append(f"  wrote {p}")
    lines.append("targets met" if out["targets_met"] else "targets NOT met")
    return "\n".join(lines)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pick-place", help="vision-guided pick-and-place of moving objects (Experiment 3)")
    p.add_argument("--runs", type=limits.runs, default=10, help="randomized objects (default 10)")
    p.add_argument("--seed", type=limits.seed, default=0, help="seed of the cell and the objects")
    p.add_argument("--belt-speed", type=limits.float_range(0.0, 1.0, "a speed in m/s"), default=0.021, metavar="M_S",
                   help="conveyor speed in m/s (default 0.021, the paper's 2.1 cm/s)")
    p.add_argument("--precision", choices=("double", "float"), default="double", help="firmware build")
    p.add_argument("--plot", metavar="DIR", help="write a top-view figure and an animated GIF of the first run")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(handler=_cmd_pick_place)
