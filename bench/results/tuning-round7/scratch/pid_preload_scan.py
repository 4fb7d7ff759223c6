"""The PID's nominal runs (tuning seeds 101-105) at its fifth-round gains with a few preload gains.

    .venv/bin/python bench/results/tuning-round7/scratch/pid_preload_scan.py
"""
import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[4]))
from tpmgen import config
from tpmgen.sim import tuning
rig=config.load_rig()
L=tuning.ClosedLoop(rig,draws=0,nominal_seeds=(101,102,103,104,105))
for k in (0.0,0.001,0.002,0.0044,0.01):
    print(k,{n:{kk:round(vv*1e3,4) if kk!='command_step_rms_v' else round(vv,3) for kk,vv in L.nominal('pid',{'k_st_pid':k},n).items()} for n in ('square','star')},flush=True)
