"""Two `tpmgen faults --json` records side by side (a markdown table): per scenario, detected,
the detection latency and the fault, before and after; then the false trips.

    .venv/bin/python bench/compare_faults.py BEFORE.json AFTER.json
"""

from __future__ import annotations

import json
import sys


def main(argv=None) -> int:
    before_path, after_path = (argv or sys.argv[1:])[:2]
    with open(before_path) as fh:
        before = json.load(fh)
    with open(after_path) as fh:
        after = json.load(fh)
    old = {s["name"]: s for s in before["scenarios"]}

    def cell(s):
        if not s["detected"]:
            return "not detected"
        return f"{s['detection_latency_s'] * 1e3:.0f} ms {s['fault_name'].removeprefix('TPM_FAULT_')}"

    print("| scenario | before | after |")
    print("|---|---|---|")
    for s in after["scenarios"]:
        o = old.get(s["name"])
        print(f"| {s['name']} | {cell(o) if o else '-'} | {cell(s)} |")
    print(f"\nfalse trips: before {before['false_trips']} of {len(before['nominal_runs'])}, "
          f"after {after['false_trips']} of {len(after['nominal_runs'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
