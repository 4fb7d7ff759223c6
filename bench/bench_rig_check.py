"""Time of `tpmgen rig check` on the default rig, as a user runs it (a fresh process each
time), beside `python -c pass` in the same run, so that the interpreter's own start-up is seen.

    .venv/bin/python bench/bench_rig_check.py [--runs N] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

RIG = Path(__file__).resolve().parents[1] / "tpmgen" / "rigs" / "default.toml"


def timed(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    check = [sys.executable, "-m", "tpmgen.cli", "rig", "check", str(RIG)]
    bare = [sys.executable, "-c", "pass"]
    rig_s, bare_s = [], []
    for _ in range(args.runs):      # alternated, so that load changes hit both alike
        rig_s.append(timed(check))
        bare_s.append(timed(bare))
    out = {"runs": args.runs, "rig_check_median_s": statistics.median(rig_s), "rig_check_min_s": min(rig_s),
           "python_start_median_s": statistics.median(bare_s), "target_s": 0.5}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"tpmgen rig check: median {out['rig_check_median_s']:.3f} s, min {out['rig_check_min_s']:.3f} s "
              f"(python -c pass: median {out['python_start_median_s']:.3f} s); target < 0.5 s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
