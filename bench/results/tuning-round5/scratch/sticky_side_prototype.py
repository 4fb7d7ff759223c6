"""Prototype: dead-zone compensation with a sticky side (hysteresis) instead of the blend."""
import sys, numpy as np
import tpmgen.reference.controller as rc
from tpmgen.config import load_rig
from tpmgen.sim import loop, metrics
from tpmgen.trajectory import builtin
from tpmgen.symbolic.controller import dead_zone_fraction

MODE, H = sys.argv[1], float(sys.argv[2])
LAW = sys.argv[3] if len(sys.argv) > 3 else "ait2fc-stfsmc"
rig = load_rig()
d = dead_zone_fraction(rig)
va = rig.valve
orig_init = rc.Controller.__init__

def volts_of(s):
    v = np.where(s >= 0, va.voltage_centre_v + s * (va.voltage_max_v - va.voltage_centre_v),
                 va.voltage_centre_v + s * (va.voltage_centre_v - va.voltage_min_v))
    return np.clip(v, va.voltage_min_v, va.voltage_max_v)

def patched_init(self, *a, **k):
    orig_init(self, *a, **k)
    if MODE == "blend":
        return
    self._side = np.zeros(3)
    def voltage(u, blend):
        u = np.asarray(u, dtype=float)
        flip = np.abs(u) > H
        self._side = np.where(flip, np.sign(u), self._side)
        s = (1 - d) * u + d * self._side
        return volts_of(s)
    self._voltage = voltage
rc.Controller.__init__ = patched_init

for name in ("square", "star"):
    res = []
    for seed in (101, 102):
        r = loop.run(builtin(name), rig, controller=LAW, backend="reference", seed=seed)
        m = metrics.compute(r, rig)
        res.append((np.max(m.rmse_axis_m), np.max(m.command_step_rms_v), m.max_ee_error_m))
    res = np.array(res)
    print(MODE, H, LAW, name, "worst-axis RMSE mm %.4f  step V %.3f  EE mm %.3f" % (np.sqrt(np.mean(res[:,0]**2))*1e3, np.sqrt(np.mean(res[:,1]**2)), res[:,2].max()*1e3), flush=True)
