"""Matcher build and one full-search locate of the texture-only class, this code beside DIR
(usage: python bench/results/vision-robust/round5_build_and_locate.py DIR), 3 repeats interleaved."""
import os, sys, time
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
import cv2, numpy as np
cv2.setNumThreads(1)
from bench_vision import load_baseline
from tpmgen.vision import matching as M, regression as R
from tpmgen.vision.repeatability import build_cell
base = load_baseline(sys.argv[1])
cell = build_cell(seed=5, n_views=6)
sc = R.ALL_CLASSES["same-grey-texture"]
rng = np.random.default_rng(7)
t = R.teach(cell, sc, rng)
img = R.render(cell, sc, sc.make(0.01, 0.0, 33.0), rng)
for rep in range(3):
    for key, mod in (("base", base), ("this", M)):
        t0 = time.process_time(); m = mod.Matcher(t.template, cell.calibration, height_m=t.placed.obj.height_m); tb = time.process_time() - t0
        t0 = time.process_time(); d = m.locate(img); tl = time.process_time() - t0
        print(f"{key}: Matcher build {tb*1e3:.1f} ms CPU, full-search locate {tl*1e3:.3f} ms CPU, {d.quality}, sweep maps {getattr(m.sweep, 'evaluations', 'n/a')}")
