"""cProfile of one full-search locate of the texture-only class (same-grey-texture)."""
import os, sys, time, cProfile, pstats
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import cv2, numpy as np
cv2.setNumThreads(1)
from tpmgen.vision import regression as R
from tpmgen.vision.repeatability import build_cell
cell = build_cell(seed=5, n_views=6)
sc = R.ALL_CLASSES["same-grey-texture"]
rng = np.random.default_rng(7)
t0 = time.process_time(); t = R.teach(cell, sc, rng); print("teach+matcher cpu s", time.process_time() - t0)
obj = sc.make(0.01, float(np.mean(R.REACH_Y_M)), 33.0)
img = R.render(cell, sc, obj, rng)
m = t.matcher
print("top", m.top, "rotations", len(m.angles), "ragged", m.features.ragged)
t0 = time.process_time(); d = m.locate(img); print("locate cpu ms", (time.process_time() - t0) * 1e3, d.quality, d.mode)
pr = cProfile.Profile(); pr.enable(); d = m.locate(img); pr.disable()
pstats.Stats(pr).sort_stats("cumulative").print_stats(18)
