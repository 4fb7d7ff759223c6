"""The tubes (the one twin effect off in the default rig): what turning them on costs in speed
and changes in the closed-loop figures.

    nice -n 10 .venv/bin/python bench/bench_twin_tubes.py [--length 0.5] [--repeat 3] [--out bench/results/twin-tubes]

Firmware closed loop, pressure-noise seed 0, each law's gains as shipped; the plant is the
default rig's with `tubes.length_m` set (0.004 m bore; runtime plant parameters, the C plant
not rebuilt; the controller does not know the lines, as with the key in the rig). Speed: the
square on each plant --repeat times, alternating, the fastest run of each.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from tpmgen import config, trajectory  # noqa: E402
from tpmgen.benchmark import machine_info  # noqa: E402
from tpmgen.sim import loop, metrics  # noqa: E402

LAWS = ("ait2fc-stfsmc", "ait2fc-stfsmc-smooth", "pid", "smc")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=0.5)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="bench/results/twin-tubes")
    args = ap.parse_args(argv)
    rig = config.load_rig()
    tubes = dc.replace(rig, tubes=dc.replace(rig.tubes, length_m=args.length, inner_diameter_m=0.004),
                       hash=rig.hash + f"-tubes-{args.length}")
    plants = {"off": rig, "on": tubes}
    rows = []
    for law in LAWS:
        for traj in ("square", "star"):
            path = trajectory.builtin(traj)
            for name, plant in plants.items():
                r = loop.run(path, rig, controller=law, backend="firmware", seed=0, plant_rig=plant)
                m = metrics.compute(r, rig)
                c = m.chatter
                row = {"law": law, "path": traj, "tubes": name, "rmse_axis_m": [float(x) for x in m.rmse_axis_m],
                       "max_ee_error_m": float(m.max_ee_error_m),
                       "rms_above_20hz_v": float(max(c["rms_above_20hz_v"])),
                       "total_variation_v_per_s": float(max(c["total_variation_v_per_s"])),
                       "reversals_per_s": float(max(c["reversals_per_s"])),
                       "limit_cycle": bool(any(c["limit_cycle"])), "fault": r.fault,
                       "fault_step": r.fault_step}
                rows.append(row)
                print(json.dumps(row), flush=True)
    path = trajectory.builtin("square")
    walls = {name: [] for name in plants}
    for _ in range(args.repeat):
        for name, plant in plants.items():
            walls[name].append(loop.run(path, rig, backend="firmware", seed=0, plant_rig=plant).wall_s)
    speed = {name: {"best_wall_s": min(w), "real_time_factor": path.duration_s / min(w), "walls_s": w}
             for name, w in walls.items()}
    print(json.dumps(speed))
    out = {"command": "nice -n 10 .venv/bin/python bench/bench_twin_tubes.py " + " ".join(argv or sys.argv[1:]),
           "machine": machine_info(), "tubes_length_m": args.length, "rows": rows, "speed": speed}
    dest = Path(args.out)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "record.json").write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
