"""The float C plant's breakaway bound (docs/verification.md) on the three rigs of
firmware_tests/test_twin_float_plant.py: every effect on, decoupled; coupled; coupled with a
0.5 kg payload; the drive at 0.4 of its amplitude (away from the end stops), seed 3.

    .venv/bin/python bench/bench_float_breakaway_bound.py

Prints per rig the measured max |x_float - x_double|, the bound and the breakaways."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware_tests"))
sys.path.insert(0, str(ROOT / "tests"))

from tpmgen import config  # noqa: E402
from tpmgen.firmware import Firmware  # noqa: E402
from tpmgen.reference.kinematics import kinematics  # noqa: E402
from test_twin_float_plant import breakaway_bound, every_effect  # noqa: E402


def main() -> int:
    rig = config.load_rig()
    fws = Firmware.load("double"), Firmware.load("float")
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    t = np.arange(400) * rig.control_period_s
    volts = 5.0 + 0.4 * np.column_stack([1.5 * np.sin(6 * t), -0.9 * np.sin(6 * t + 1), 0.7 * np.sin(3 * t)])
    for coupled, payload in ((False, 0.0), (True, 0.0), (True, 0.5)):
        other = every_effect(rig, coupled, payload)
        a, b = (fw.plant(q0, seed=3, params=fw.plant_params(other)) for fw in fws)
        xa, xb = [], []
        for v in volts:
            a.step(v)
            b.step(v)
            xa.append(a.state.copy())
            xb.append(b.state.copy())
        xa, xb = np.array(xa), np.array(xb)
        worst = np.abs(xa[:, :, 0] - xb[:, :, 0]).max(axis=0)
        bound, rows = breakaway_bound(other, xa, xb)
        print(f"coupled={coupled} payload={payload} kg: worst {worst.max() * 1e6:.3f} um "
              f"(A/B/C {', '.join(f'{w * 1e6:.3f}' for w in worst)}), bound {bound * 1e6:.3f} um, "
              f"{len(rows)} breakaways")
        for i, k, dm, rate, dt, v_max in rows:
            print(f"  axis {'ABC'[i]} period {k}: dm {dm * 1e3:+.4f} mN, dm/dt {rate:.0f} N/s, "
                  f"dt {dt * 1e6:.3f} us, v_max {v_max:.3f} m/s, v_max dt {v_max * dt * 1e6:.3f} um")
    return 0


if __name__ == "__main__":
    sys.exit(main())
