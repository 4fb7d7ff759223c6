from tpmgen.config import load_rig
from tpmgen.sim.tuning import ClosedLoop
rig = load_rig()
for w in (0.0, 0.5):
    loop = ClosedLoop(rig, nominal_seeds=(101,102,103,104,105), rig_digits=5, nominal_weight=w)
    for b in (0.045694, 0.02):
        ev = loop.evaluate("smc", {"u_blend_smc": b}, 0.2)
        print(w, b, round(ev["score"], 4), {k: round(r["rmse_m"]*1e3, 4) for k, r in ev["nominal"].items()}, round(ev["draws_p95_m"]*1e3, 3), round(ev["corners_worst_m"]*1e3, 3), round(ev["command_step_rms_v"], 3))
