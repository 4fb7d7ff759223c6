"""The default twin with one effect off at a time: what each costs the closed loop.

    .venv/bin/python bench/twin_ablation.py LAW [EFFECT ...] > bench/results/twin/ablation_LAW.txt

Firmware closed loop of the default rig (its controller as shipped), square and star, seed 0;
the plant is the default rig's with the named effect removed (runtime plant parameters: the
C plant is not rebuilt). "coupling, M 3.0" removes the platform and gives the sliders the
ideal rig's decoupled 3.0 kg; "all sensors" removes the four sensor effects together."""
import dataclasses as dc
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from tpmgen import config, trajectory  # noqa: E402
from tpmgen.sim import loop, metrics  # noqa: E402

rig = config.load_rig()
R = dc.replace
def off(name):
    r = rig
    if name == "leakage": r = R(r, cylinder=R(r.cylinder, piston_leak_kg_per_s_pa=0.0, atmosphere_leak_kg_per_s_pa=0.0))
    if name == "coupling": r = R(r, platform=R(r.platform, mass_kg=0.0))
    if name == "coupling, M 3.0": r = R(r, platform=R(r.platform, mass_kg=0.0), pneumatics=R(r.pneumatics, moving_mass_kg=3.0))
    if name == "friction map": r = R(r, friction=R(r.friction, stribeck_velocity_m_per_s=(0.0,)*3, seal_load_n_per_pa=(0.0,)*3, axis_factor=(1.0,)*3))
    if name == "tubes": r = R(r, tubes=R(r.tubes, length_m=0.0))
    if name == "supply": r = R(r, supply=R(r.supply, regulator_conductance_kg_per_s_pa=0.0))
    if name == "pressure lag": r = R(r, sensors=R(r.sensors, pressure_bandwidth_hz=0.0))
    if name == "sample jitter": r = R(r, sensors=R(r.sensors, sample_jitter_s=0.0))
    if name == "encoder jitter": r = R(r, sensors=R(r.sensors, encoder_jitter_counts=0.0))
    if name == "pressure offset": r = R(r, sensors=R(r.sensors, pressure_offset_pa=0.0))
    if name == "all sensors": r = R(r, sensors=R(r.sensors, pressure_offset_pa=0.0, encoder_jitter_counts=0.0, sample_jitter_s=0.0, pressure_bandwidth_hz=0.0))
    return R(r, hash=rig.hash + "-" + name)

names = sys.argv[2:] or ["none", "leakage", "coupling", "coupling, M 3.0", "friction map", "supply", "pressure lag",
                         "sample jitter", "encoder jitter", "pressure offset", "all sensors"]
law = sys.argv[1]
for traj in ("square", "star"):
    path = trajectory.builtin(traj)
    for n in names:
        pr = rig if n == "none" else off(n)
        r = loop.run(path, rig, controller=law, backend="firmware", seed=0, plant_rig=pr)
        m = metrics.compute(r, rig)
        c = m.chatter
        print(f"{law} {traj} off={n:16s} fault={r.fault} step={r.fault_step} rmse={np.round(m.rmse_axis_m*1e3,3).tolist()} "
              f"rms20={max(c['rms_above_20hz_v']):.3f} lc={any(c['limit_cycle'])}", flush=True)
