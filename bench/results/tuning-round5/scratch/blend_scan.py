import sys, time, json
import numpy as np
from tpmgen.config import load_rig
from tpmgen.sim.tuning import ClosedLoop
rig = load_rig()
loop = ClosedLoop(rig, nominal_seeds=(101,102,103,104,105), rig_digits=5)
law = sys.argv[1]
for b in [float(v) for v in sys.argv[2:]]:
    t=time.time()
    ev = loop.evaluate(law, {"u_blend": b}, 0.2)
    print(law, b, round(ev["score"],3), {n: (round(r["rmse_m"]*1e5,3), round(r["command_step_rms_v"],3)) for n,r in ev["nominal"].items()},
          round(ev["draws_p95_m"]*1e5,2), round(ev["corners_worst_m"]*1e5,2), round(time.time()-t,1), flush=True)
