"""The float C plant against the double C plant (and the reference), with every twin effect on
and with the cylinder's seal leakage on the default rig: the figures behind docs/twin.md, "The
float plant with every effect on" and "Leakage".

    .venv/bin/python bench/bench_float_plant_bound.py [--out DIR]

Part 1: firmware_tests/test_twin_float_plant.py's drive (400 periods of sinusoidal commands
from home, seed 3) with every effect on: the full drive (end-stop contact) and the drive at
0.4 (none), decoupled and coupled, at the fractional latency the tubes give (12.91 sub-steps)
and at whole-step latencies, then with each effect removed in turn. Part 2: the 2 s plant run of
`tpmgen verify` (tpmgen.targets.verify._plant_runs) on the default rig with the leakage
estimates of tpmgen/rigs/default.toml (piston 4.0e-11, atmosphere 4.0e-12 kg/(s Pa)), each
alone, and at 0.5x, 2x and 5x, float C against the reference, against verify's float bounds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "firmware_tests"))

from test_twin_float_plant import _worst, every_effect  # noqa: E402

from tpmgen import config  # noqa: E402
from tpmgen.firmware import Firmware  # noqa: E402
from tpmgen.reference.kinematics import kinematics  # noqa: E402
from tpmgen.targets.verify import TOLERANCES, _plant_runs  # noqa: E402

LEAK_AB, LEAK_E = 4.0e-11, 4.0e-12      # tpmgen/rigs/default.toml's estimates


def without(rig, effect):
    """The rig with one effect of every_effect() removed."""
    r = rig
    if effect == "tubes":
        return dataclasses.replace(r, tubes=dataclasses.replace(r.tubes, length_m=0.0))
    if effect == "friction map":
        return dataclasses.replace(r, friction=dataclasses.replace(r.friction, stribeck_velocity_m_per_s=(0.0,) * 3,
                                                                   seal_load_n_per_pa=(0.0,) * 3))
    if effect == "cylinder leakage":
        return dataclasses.replace(r, cylinder=dataclasses.replace(r.cylinder, piston_leak_kg_per_s_pa=0.0,
                                                                   atmosphere_leak_kg_per_s_pa=0.0))
    if effect == "supply droop":
        return dataclasses.replace(r, supply=dataclasses.replace(r.supply, regulator_conductance_kg_per_s_pa=0.0))
    if effect == "pressure sensor lag":
        return dataclasses.replace(r, sensors=dataclasses.replace(r.sensors, pressure_bandwidth_hz=0.0))
    raise ValueError(effect)


def leaky(rig, piston, atmosphere):
    return dataclasses.replace(rig, cylinder=dataclasses.replace(rig.cylinder, piston_leak_kg_per_s_pa=piston,
                                                                 atmosphere_leak_kg_per_s_pa=atmosphere))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    start = time.perf_counter()
    rig = config.load_rig()
    fd, ff = Firmware.load(precision="double"), Firmware.load(precision="float")
    drive = []
    for coupled in (False, True):
        full = every_effect(rig, coupled)
        cases = [("every effect", full, 1.0, None), ("every effect, drive 0.4", full, 0.4, None)]
        cases += [(f"every effect, latency {lat * 1e3:.1f} ms", full, 1.0, lat)
                  for lat in (0.0055, 0.006, 0.0065, 0.007)]
        cases += [(f"without {e}", without(full, e), 1.0, None)
                  for e in ("tubes", "friction map", "cylinder leakage", "supply droop", "pressure sensor lag")]
        for name, r, amplitude, latency in cases:
            worst, contacts = _worst(fd, ff, r, amplitude=amplitude, latency_s=latency)
            drive.append({"case": name, "coupled": coupled, "worst_position_m": worst, "contact_periods": contacts})
            print(f"{'coupled ' if coupled else ''}{name:36s} {worst * 1e6:7.3f} um  ({contacts} actuator-periods "
                  f"at a stop)", flush=True)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    tol = TOLERANCES["float"]
    bounds = {"position_m": tol["plant_position_m"].abs_tol, "velocity_m_s": tol["plant_velocity_m_s"].abs_tol,
              "pressure_pa": tol["plant_pressure_pa"].abs_tol, "encoder_m": tol["encoder_m"].abs_tol}
    verify = []
    for name, piston, atmosphere in [("default rig", 0.0, 0.0), ("leakage", LEAK_AB, LEAK_E),
                                     ("piston leak alone", LEAK_AB, 0.0), ("atmosphere leak alone", 0.0, LEAK_E),
                                     ("leakage x0.5", LEAK_AB / 2, LEAK_E / 2), ("leakage x2", 2 * LEAK_AB, 2 * LEAK_E),
                                     ("leakage x5", 5 * LEAK_AB, 5 * LEAK_E)]:
        r = leaky(rig, piston, atmosphere)
        sr, sf, mr, mf = _plant_runs(r, 7, ff.plant(q0, seed=7, params=r), 2.0)
        got = {"position_m": float(np.abs(sr[..., 0] - sf[..., 0]).max()),
               "velocity_m_s": float(np.abs(sr[..., 1] - sf[..., 1]).max()),
               "pressure_pa": float(np.abs(sr[..., 2:4] - sf[..., 2:4]).max()),
               "encoder_m": float(np.abs(mr[..., 0] - mf[..., 0]).max())}
        ok = all(got[k] <= bounds[k] for k in got)
        verify.append({"case": name, "piston_leak_kg_per_s_pa": piston, "atmosphere_leak_kg_per_s_pa": atmosphere,
                       **got, "within_verify_bounds": ok})
        print(f"verify plant run, {name:24s} position {got['position_m']:.2e} m, velocity {got['velocity_m_s']:.2e} "
              f"m/s, pressure {got['pressure_pa']:.1f} Pa, encoder {got['encoder_m']:.2e} m: "
              f"{'within' if ok else 'OUTSIDE'} verify's float bounds", flush=True)
    out = {"command": "python bench/bench_float_plant_bound.py " + " ".join(argv or sys.argv[1:]),
           "load_average_1_5_15": os.getloadavg(), "wall_s": time.perf_counter() - start,
           "every_effect_drive": drive, "verify_bounds": bounds, "verify_plant_run_with_leakage": verify}
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "record.json").write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
