"""Pick-and-place benchmark: the paper's Experiment 3 over randomized runs with the default cell.

    .venv/bin/python bench/bench_pickplace.py [--runs 100] [--seed 0] [--precision double] [--json]
                                             [--plot DIR] [--out FILE]

Each run: rendered 1280x720 frames -> locate -> track -> intercept -> plan -> command messages ->
firmware queue, on-target references, controller and simulated plant -> grip check against
the exact truth (tpmgen.pickplace.run). Targets: 100 % success, p95 grip position
error <= 3 mm. Prints the numbers docs/benchmarks.md quotes; --out writes the full JSON.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, also for numpy

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from tpmgen.output import _jsonable  # noqa: E402
from tpmgen.pickplace.cell import CellConfig  # noqa: E402
from tpmgen.pickplace.commands import format_report  # noqa: E402
from tpmgen.pickplace.run import run_many  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--precision", choices=("double", "float"), default="double")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plot", metavar="DIR")
    ap.add_argument("--out", metavar="FILE", help="write the full result as JSON")
    args = ap.parse_args()
    cfg = CellConfig(precision=args.precision)
    t0 = time.perf_counter()
    c0 = time.process_time()
    out = run_many(args.runs, args.seed, cfg, progress=lambda m: print(m, file=sys.stderr, flush=True),
                   keep_traces=1 if args.plot else 0)
    results = out.pop("_results")
    if args.plot:
        from tpmgen.pickplace.plots import write_figures

        out["plots"] = [str(p) for p in write_figures(results, cfg, args.plot)]
    errors = np.array([r["grip_error_m"] for r in out["per_run"]])
    out["grip_error_percentiles_m"] = {q: float(np.nanpercentile(errors, q)) for q in (50, 90, 95, 99, 100)}
    out["bench"] = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                    "python": platform.python_version(), "machine": platform.machine()}
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(_jsonable(out), fh, indent=1)
    if args.json:
        print(json.dumps(_jsonable(out)))
    else:
        print(format_report(out))
        print(f"percentiles (mm): " + ", ".join(f"p{q} {v * 1e3:.3f}" for q, v in out["grip_error_percentiles_m"].items()))
        print(f"wall {out['bench']['wall_s']:.0f} s, cpu {out['bench']['cpu_s']:.0f} s")
    return 0 if out["targets_met"] else 1


if __name__ == "__main__":
    sys.exit(main())
