import sys, json
from tpmgen.config import load_rig
from tpmgen.sim.tuning import ClosedLoop
rig = load_rig()
loop = ClosedLoop(rig, nominal_seeds=(101,102,103,104,105), rig_digits=5, nominal_weight=0.5)
best = json.load(open('bench/results/tuning-round5/tune_ours.json'))["gains"]
for spec in sys.argv[1:]:
    vals = dict(best)
    for kv in spec.split(","):
        k, v = kv.split("="); vals[k] = float(v)
    ev = loop.evaluate("ait2fc-stfsmc", vals, 0.2)
    if "nominal" not in ev: print(spec, ev); continue
    print(spec, round(ev["score"],4), {k: (round(r["rmse_m"]*1e3,4), round(r["max_ee_error_m"]*1e3,3), round(r["command_step_rms_v"],3)) for k,r in ev["nominal"].items()}, round(ev["draws_p95_m"]*1e3,3), round(ev["corners_worst_m"]*1e3,3), flush=True)
