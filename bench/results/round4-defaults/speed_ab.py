"""The firmware closed loop's speed with the fourth and the third round's AIT2FC-STFSMC gains,
side by side in one process (15 alternated runs of the square each, runtime gains).

    .venv/bin/python bench/results/round4-defaults/speed_ab.py
"""
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve()
sys.path.insert(0, str(HERE.parents[3]))

from tpmgen import config  # noqa: E402
from tpmgen.sim import tuning  # noqa: E402

rig = config.load_rig()
loop = tuning.ClosedLoop(rig, draws=0)
round3 = json.loads((HERE.parents[1] / "tuning-round3" / "tune_ours02b.json").read_text())["gains"]
round3 = {k: v for k, v in round3.items() if k != "w_l"}     # the rig's lower / upper ratio is kept
refs = loop.refs["square"]
duration_s = (refs.shape[0] - 1) * rig.control_period_s
times = {"round4": [], "round3": []}
for _ in range(15):
    for name, values in (("round4", {}), ("round3", round3)):
        gains = loop.gains(values)
        t0 = time.perf_counter()
        loop.fw.simulate(refs, seed=0, law="ait2fc-stfsmc", gains=gains)
        times[name].append(time.perf_counter() - t0)
for name, t in times.items():
    print(f"{name}: fastest {min(t):.4f} s ({duration_s / min(t):.0f}x real time), median {np.median(t):.4f} s")
