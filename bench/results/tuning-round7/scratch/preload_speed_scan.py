"""One law's nominal runs (tuning seeds 101-105) at its defaults over a grid of the preload's
shared reference speed v_st and velocity window v_win; per point: worst-axis RMSE, command
step and max end-effector error, square then star.

    .venv/bin/python bench/results/tuning-round7/scratch/preload_speed_scan.py ait2fc-stfsmc
    .venv/bin/python bench/results/tuning-round7/scratch/preload_speed_scan.py smc
"""
import itertools
import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[4]))
from tpmgen import config
from tpmgen.sim import tuning

law = sys.argv[1]
rig = config.load_rig()
L = tuning.ClosedLoop(rig, draws=0, nominal_seeds=(101, 102, 103, 104, 105))
g = L.fw.default_gains()
print(law, "defaults v_st", g.v_st, "v_win", g.v_win, flush=True)
for vst, vwin in itertools.product((0.0015, 0.003, 0.006, 0.012), (0.00025, 0.0005, 0.001, 0.002)):
    r = {n: L.nominal(law, {"v_st": vst, "v_win": vwin}, n) for n in ("square", "star")}
    print(f"{vst:.4f} {vwin:.5f} " + " ".join(
        f"{n}: {r[n]['rmse_m']*1e3:.4f} mm {r[n]['command_step_rms_v']:.3f} V ee {r[n]['max_ee_error_m']*1e3:.3f}"
        for n in r), flush=True)
