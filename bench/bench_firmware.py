"""Controller step and closed-loop cost, firmware beside reference (see tpmgen/benchmark.py).

    .venv/bin/python bench/bench_firmware.py [--json]      (the same as `tpmgen bench`)
"""

import json
import sys

from tpmgen.benchmark import format_results, run_all

if __name__ == "__main__":
    results = run_all()
    print(json.dumps(results, sort_keys=True) if "--json" in sys.argv[1:] else format_results(results))
