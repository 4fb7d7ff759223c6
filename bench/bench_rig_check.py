"""Time of `tpmgen rig check` on the default rig, as a user runs it (a fresh process each
time), beside `python -c pass` in the same run, so that the interpreter's own start-up is seen.
Wall time and the child's CPU time (user + system, from getrusage): on a shared machine the
wall time grows with the load, the CPU time much less.

    .venv/bin/python bench/bench_rig_check.py [--runs N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

RIG = Path(__file__).resolve().parents[1] / "tpmgen" / "rigs" / "default.toml"


def timed(argv: list[str]) -> tuple[float, float]:
    """(wall s, CPU s of the child) of one run."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    check = [sys.executable, "-m", "tpmgen.cli", "rig", "check", str(RIG)]
    bare = [sys.executable, "-c", "pass"]
    rig, bare_runs = [], []
    for _ in range(args.runs):      # alternated, so that load changes hit both alike
        rig.append(timed(check))
        bare_runs.append(timed(bare))
    rig_s, rig_cpu = [w for w, _ in rig], [c for _, c in rig]
    out = {"runs": args.runs, "rig_check_median_s": statistics.median(rig_s), "rig_check_min_s": min(rig_s),
           "rig_check_cpu_median_s": statistics.median(rig_cpu),
           "python_start_median_s": statistics.median([w for w, _ in bare_runs]),
           "python_start_cpu_median_s": statistics.median([c for _, c in bare_runs]),
           "load_1min": os.getloadavg()[0], "target_s": 0.5}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"tpmgen rig check: median {out['rig_check_median_s']:.3f} s wall, min {out['rig_check_min_s']:.3f} s, "
              f"CPU median {out['rig_check_cpu_median_s']:.3f} s (python -c pass: median "
              f"{out['python_start_median_s']:.3f} s wall, {out['python_start_cpu_median_s']:.3f} s CPU; "
              f"load {out['load_1min']:.1f}); target < 0.5 s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
