"""CPU time of locating printed cards (regression scenes): 3 frames per class, 5 repeats, full
search and tracking (prediction 0.7 mm and 0.5 deg off). With ``--baseline DIR`` the tpmgen
package in DIR (e.g. ``git archive`` of another commit) is timed on the same frames, interleaved,
from the same template; without it, this version with and without the robust polish of eq 52.

    .venv/bin/python bench/bench_vision_cards_timing.py [--baseline DIR] [--repeats N] [--classes a,b|all]

``--classes all``: every regression scene class. A refusal without a position (the texture-only
class's full search) counts as NaN in the pose difference, which is taken over the others.
"""

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(__file__))
import cv2  # noqa: E402
import numpy as np  # noqa: E402
cv2.setNumThreads(1)
from bench_vision import load_baseline  # noqa: E402
from tpmgen.vision import matching as M  # noqa: E402
from tpmgen.vision import regression as R  # noqa: E402
from tpmgen.vision.matching import Prediction  # noqa: E402
from tpmgen.vision.repeatability import build_cell  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--baseline", metavar="DIR", help="time the tpmgen package in DIR beside this one")
ap.add_argument("--repeats", type=int, default=5)
ap.add_argument("--classes", default="photo-card,striped-belt,photo-bleed")
args = ap.parse_args()
names = list(R.SCENE_CLASSES) if args.classes == "all" else args.classes.split(",")
unknown = [n for n in names if n not in R.ALL_CLASSES]
if unknown:
    sys.exit(f"--classes: unknown scene class {unknown[0]!r}")
base = load_baseline(args.baseline) if args.baseline else None

cell = build_cell(seed=5, n_views=6)
real = M.robust_align


def off(level, sm, valid, a, x, y, iterations=4):  # no polish: the eq 52 pose as it is
    return a, x, y


for name in names:
    sc = R.ALL_CLASSES[name]
    rng = np.random.default_rng(7)
    t = R.teach(cell, sc, rng)
    frames = []
    for k in range(3):
        obj = sc.make(float(rng.uniform(-R.REACH_X_M, R.REACH_X_M)), float(rng.uniform(*R.REACH_Y_M)), float(rng.uniform(0, 360)))
        frames.append((R.render(cell, sc, obj, rng), t.truth(cell, obj.obj)))
    if base is not None:
        other = base.Matcher(t.template, cell.calibration, height_m=t.placed.obj.height_m)  # the same taught template
        runs = (("base", other, real), ("this", t.matcher, real))
    else:
        runs = (("off", t.matcher, off), ("on", t.matcher, real))
    res = {key: ([], [], []) for key, _, _ in runs}
    for rep in range(args.repeats):
        for key, matcher, fn in runs:  # interleaved
            M.robust_align = fn
            for img, (xt, yt, at) in frames:
                t0 = time.process_time(); d = matcher.locate(img); res[key][0].append(time.process_time() - t0)
                res[key][2].append((d.x_m, d.y_m, d.angle_deg))
                pred = Prediction(x_m=xt + 0.0005, y_m=yt - 0.0005, angle_deg=at + 0.5)
                t0 = time.process_time(); d = matcher.locate(img, pred); res[key][1].append(time.process_time() - t0)
                assert (d.found or d.quality == "uncertain") and d.mode == "track", (d.quality, d.mode)
                res[key][2].append((d.x_m, d.y_m, d.angle_deg))
    M.robust_align = real
    (a, b) = (k for k, _, _ in runs)
    line = (f"{name}: median CPU ms full search {a} / {b} {np.median(res[a][0])*1e3:.1f} / {np.median(res[b][0])*1e3:.1f}, "
            f"tracking {np.median(res[a][1])*1e3:.1f} / {np.median(res[b][1])*1e3:.1f}")
    if base is not None:
        pa, pb = (np.array([[np.nan if v is None else v for v in p] for p in res[k][2]]) for k in (a, b))
        both = ~(np.isnan(pa).any(axis=1) | np.isnan(pb).any(axis=1))
        dif = np.abs(pa[both] - pb[both])
        if both.any():
            line += f"; largest pose difference {dif[:, :2].max()*1e6:.3f} um, {dif[:, 2].max():.2e} deg"
        line += f" (over {int(both.sum())} of {len(both)} results; without a position: {a} {int(np.isnan(pa).any(axis=1).sum())}, {b} {int(np.isnan(pb).any(axis=1).sum())})"
    print(line, flush=True)
