"""The float firmware against the double reference on firmware_tests' compare_steps sine:
the largest differences of u, of the output stage on the firmware's own u and of the volts,
per law, beside the test's bounds.

    .venv/bin/python bench/bench_float_agreement.py

Its output at each round's defaults is kept beside that round's records
(bench/results/round*-defaults/float_agreement.txt).
"""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "firmware_tests"))

import numpy as np  # noqa: E402

import test_equivalence_controller as t  # noqa: E402
from tpmgen.config import load_rig  # noqa: E402
from tpmgen.firmware import Firmware  # noqa: E402
from tpmgen.reference.controller import BLEND_GAIN, Controller  # noqa: E402
from tpmgen.reference.kinematics import kinematics  # noqa: E402
from tpmgen.reference.plant import Plant  # noqa: E402

rig = load_rig()
fw = Firmware.load("float")
q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
for law in ("ait2fc-stfsmc", "pid", "smc"):
    ref_ctrl, fw_ctrl, plant = Controller(rig, law), fw.controller(law), Plant(rig, seed=5)
    du = dmap = dv = 0.0
    for k in range(200):
        ref = t.sine_reference(q0, k * rig.control_period_s)
        meas = plant.measure()
        v_ref, v_fw = ref_ctrl.step(ref, meas), fw_ctrl.step(ref, meas)
        u_fw = np.asarray(fw_ctrl.last["u"], dtype=float)
        v_map = np.asarray(ref_ctrl._voltage(u_fw, ref_ctrl.gains[BLEND_GAIN[law]]), dtype=float)
        du = max(du, float(np.max(np.abs(u_fw - ref_ctrl.last["u"]))))
        dmap = max(dmap, float(np.max(np.abs(v_fw - v_map))))
        dv = max(dv, float(np.max(np.abs(v_fw - v_ref))))
        plant.step(v_ref)
    print(f"{law}: u {du:.2e} (bound {t.float_u_bound(rig, law):.2e}), output stage on the firmware's u "
          f"{dmap:.2e} V (bound {t.FLOAT_MAP_BOUND_V:.0e}), volts {dv:.2e} V (bound {t.float_volts_bound(rig, law):.3g})")
