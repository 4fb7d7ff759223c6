"""Benchmark and accuracy record of `tpmgen identify fit` on the twin: the full plan's logs from a
rig drawn at random (another seed than the tests'), noise and latency on.

    .venv/bin/python bench/bench_identify.py [--seed S] [--out bench/results/identify/record.json]

Records the wall and CPU time of the fit (and per axis: the three axes are fitted jointly, so
the time divided by three; the CPU time is the main process's, numpy's threads included), the
machine's load average at the end, the log length, and each estimate against the drawn rig's value."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_identify import _drawn_rig  # noqa: E402  the tests' draw: the same class of rig

from tpmgen import config, trajectory  # noqa: E402
from tpmgen.identify import estimate, logs, plan  # noqa: E402
from tpmgen.sim import logfile, loop  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=2027)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "identify" / "record.json"))
    args = ap.parse_args()
    base = config.load_rig()
    true = _drawn_rig(base, args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        files = plan.write(base, Path(tmp) / "plan")
        loaded, runs = [], {}
        for spec in files:
            r = loop.run(trajectory.load(str(spec)), base, plant_rig=true, backend="firmware", seed=args.seed)
            runs[spec.stem] = {"duration_s": r.duration_s, "fault": r.fault, "fault_step": r.fault_step}
            loaded.append(logs.read(logfile.write(r, Path(tmp) / f"{spec.stem}.csv"), base.control_period_s))
        t0, c0 = time.perf_counter(), time.process_time()
        res = estimate.fit(base, loaded)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(f"fit: {wall:.1f} s wall, {cpu:.1f} s CPU", file=sys.stderr)
    log_s = sum(v["duration_s"] for v in runs.values())
    truth = {k: estimate._nominal(true, k) for k in estimate.ALL_KEYS}
    out = {
        "command": "python bench/bench_identify.py --seed %d" % args.seed, "seed": args.seed,
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
        "logs": runs, "log_seconds": log_s, "fit_wall_s": wall, "fit_wall_s_per_axis": wall / 3.0,
        "fit_wall_s_per_axis_per_60s_log": wall / 3.0 * 60.0 / log_s,
        "fit_cpu_s": cpu, "fit_cpu_s_per_axis_per_60s_log": cpu / 3.0 * 60.0 / log_s,
        "load_average_at_end": list(os.getloadavg()),
        "fit_nrmse": res.fit_nrmse, "validation_nrmse": res.validation_nrmse, "detail": res.nrmse_detail,
        "warnings": res.warnings,
        "parameters": {k: {"value": v[0].value, "ci95": list(v[0].ci95), "identified": v[0].identified,
                           "true": truth[k], "relative_error": (v[0].value - truth[k]) / truth[k] if truth[k] else None,
                           "ci_covers_truth": bool(v[0].ci95[0] <= truth[k] <= v[0].ci95[1])}
                       for k, v in res.parameters.items()},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float) + "\n")
    print(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
