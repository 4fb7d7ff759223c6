import sys, time, json
import numpy as np
from tpmgen.config import load_rig
from tpmgen.sim import tuning
from tpmgen.sim.tuning import ClosedLoop, search
rig = load_rig()
loop = ClosedLoop(rig, nominal_seeds=(101,102,103,104,105), rig_digits=5)
law, mode, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
g = loop.fw.default_gains()
start = {k: getattr(g, k) for k in tuning.SEARCH[law]}
if mode == "fixed":
    start["u_blend"] = float(sys.argv[4])
else:
    tuning.SEARCH[law]["u_blend"] = 3.0
    start["u_blend"] = g.u_blend
t = time.time()
def log(it, ev):
    print(it, round(ev["score"],4), {k: (round(r["rmse_m"]*1e5,2), round(r["command_step_rms_v"],3)) for k,r in ev["nominal"].items()},
          round(ev["draws_p95_m"]*1e5,2), round(ev["corners_worst_m"]*1e5,2), round(time.time()-t), flush=True)
best, ev = search(loop, law, start, n, seed=1, command_limit_v=0.2, log=log)
log(-1, ev)
print(json.dumps(best))
