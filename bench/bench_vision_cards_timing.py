"""CPU time of locating printed cards (regression scenes) with and without the robust polish
of eq 52, interleaved in one run: 3 frames per class, 5 repeats, full search and tracking.

    .venv/bin/python bench/bench_vision_cards_timing.py
"""

import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
import cv2  # noqa: E402
import numpy as np  # noqa: E402
cv2.setNumThreads(1)
from tpmgen.vision import matching as M  # noqa: E402
from tpmgen.vision import regression as R  # noqa: E402
from tpmgen.vision.matching import Prediction  # noqa: E402
from tpmgen.vision.repeatability import build_cell  # noqa: E402

cell = build_cell(seed=5, n_views=6)
real = M.robust_align


def off(level, sm, valid, a, x, y, iterations=4):  # no polish: the eq 52 pose as it is
    return a, x, y


for name in ("photo-card", "striped-belt", "photo-bleed"):
    sc = R.ALL_CLASSES[name]
    rng = np.random.default_rng(7)
    t = R.teach(cell, sc, rng)
    frames = []
    for k in range(3):
        obj = sc.make(float(rng.uniform(-R.REACH_X_M, R.REACH_X_M)), float(rng.uniform(*R.REACH_Y_M)), float(rng.uniform(0, 360)))
        frames.append((R.render(cell, sc, obj, rng), t.truth(cell, obj.obj)))
    res = {"on": ([], []), "off": ([], [])}
    for rep in range(5):
        for key, fn in (("on", real), ("off", off)):  # interleaved
            M.robust_align = fn
            for img, (xt, yt, at) in frames:
                t0 = time.process_time(); t.matcher.locate(img); res[key][0].append(time.process_time() - t0)
                pred = Prediction(x_m=xt + 0.0005, y_m=yt - 0.0005, angle_deg=at + 0.5)
                t0 = time.process_time(); d = t.matcher.locate(img, pred); res[key][1].append(time.process_time() - t0)
                assert d.found and d.mode == "track", (d.quality, d.mode)
    M.robust_align = real
    print(f"{name}: median CPU ms full search without / with the polish {np.median(res['off'][0])*1e3:.1f} / {np.median(res['on'][0])*1e3:.1f}, "
          f"tracking {np.median(res['off'][1])*1e3:.1f} / {np.median(res['on'][1])*1e3:.1f}", flush=True)
