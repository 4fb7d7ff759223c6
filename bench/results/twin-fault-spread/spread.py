"""The fault campaign's scenarios over more than one draw: the campaign's loop
(tpmgen.sim.faults.run_loop, the square, the default law, the host double firmware) with the
pressure-noise seed 0-11 at the campaign's onset (--by seeds), or seed 0 with the onset moved
by -10..+10 periods (--by onsets). Prints per scenario the detection latency of each draw, the
fault codes and how many draws reach the safe state; writes the rows as JSON.

    nice .venv/bin/python bench/results/twin-fault-spread/spread.py --by seeds OUT.json \
        tube_burst,spool_offset,supply_loss,mechanical_jam,valve_stuck
"""
import argparse
import json

import numpy as np

from tpmgen.config import load_rig
from tpmgen.firmware import Firmware, generated_dir_for
from tpmgen.sim import faults as F

ap = argparse.ArgumentParser()
ap.add_argument("--by", choices=("seeds", "onsets"), default="seeds")
ap.add_argument("out")
ap.add_argument("names")
args = ap.parse_args()
rig = load_rig()
fw = Firmware.load("double", source_dir=generated_dir_for(rig) / "double")
T = rig.control_period_s
draws = [(seed, 0) for seed in range(12)] if args.by == "seeds" else [(0, shift) for shift in range(-10, 11, 2)]
res = {}
for name in args.names.split(","):
    sc = next(s for s in F.SCENARIOS if s.name == name)
    rows = []
    for seed, shift in draws:
        k0 = int(round(F.ONSET_S / T)) + shift
        _, refs = F._path_references(rig, "square", F.ONSET_S + F.AFTER_S)
        logs = F.run_loop(fw, rig, "ait2fc-stfsmc", refs, sc.make(), k0, seed=seed)
        fk = logs["first_fault_k"]
        det = fk >= k0
        final = logs["state"][-1]
        at_rest = bool(np.all(np.abs(final[:, 1]) < F.REST_SPEED_M_S))
        end_speed = F.end_stop_speed(logs["state"], rig.geometry.stroke_m, T)
        rows.append({"seed": seed, "shift": shift, "latency": (fk - k0) * T if det else None,
                     "code": int(logs["fault"]) if det else 0,
                     "safe": bool(det and at_rest and end_speed <= F.END_SPEED_TARGET_M_S)})
    res[name] = rows
    lat = [r["latency"] for r in rows]
    print(f"{name:16s}", " ".join("  -  " if x is None else f"{x * 1000:4.0f}ms" for x in lat),
          "| codes", [r["code"] for r in rows], "| safe", sum(r["safe"] for r in rows), "/", len(rows))
json.dump(res, open(args.out, "w"), indent=1)
