"""Regression scenes for templates and locating (tpmgen.vision.regression): every scene class,
its template's kind, and the errors against exact ground truth, beside the targets.

    .venv/bin/python bench/bench_vision_robust.py [--trials N] [--seed S] [--classes a,b] [--variants] [--json]

One simulated cell (build_cell(seed=5, n_views=6), as the vision tests use); per class a
template taught under the camera, then N random poses within the manipulator's reach and one
empty belt (``--variants``: the variant classes, another stripe pitch, highlight or print, which
no test uses). Errors are detection minus truth in the calibration's grid frame; a refused or
weak match counts as not found.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from tpmgen.vision.regression import ALL_CLASSES, SCENE_CLASSES, TARGETS, VARIANT_CLASSES, run_class  # noqa: E402
from tpmgen.vision.repeatability import build_cell  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--classes", default=",".join(SCENE_CLASSES))
    ap.add_argument("--variants", action="store_true", help="the variant classes instead")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.variants:
        args.classes = ",".join(VARIANT_CLASSES)
    unknown = [n for n in args.classes.split(",") if n not in ALL_CLASSES]
    if unknown:
        print(f"--classes: unknown scene class {unknown[0]!r} (known: {', '.join(ALL_CLASSES)})", file=sys.stderr)
        return 2
    cv2.setNumThreads(1)
    cell = build_cell(seed=5, n_views=6)
    rows = []
    for name in args.classes.split(","):
        t0 = time.perf_counter()
        res = run_class(cell, name, args.trials, np.random.default_rng(args.seed))
        res["wall_s"] = time.perf_counter() - t0
        rows.append(res)
        print(f"{name}: {res['found']}/{res['trials']} found, {res['refused']} refused, "
              f"max {res['max_err_xy_m'] * 1e3:.3f} mm, "
              f"{res['max_err_angle_deg']:.4f} deg ({res['wall_s']:.0f} s)", file=sys.stderr)
    if args.json:
        print(json.dumps({"targets": TARGETS, "trials": args.trials, "seed": args.seed, "classes": rows},
                         indent=1, default=float))
        return 0
    print("| scene class | template kind | found | refused | max position error (mm) | max angle error (deg) "
          "| empty belt: false finds (best score) | targets |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['name']} | {r['kind']} (symmetry {r['symmetry']}) | {r['found']}/{r['trials']} | {r['refused']} "
              f"| {r['max_err_xy_m'] * 1e3:.3f} | {r['max_err_angle_deg']:.4f} "
              f"| {r['empty_false_finds']} ({r['empty_best_score']:.3f}) | {'met' if r['targets_met'] else 'NOT met'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
