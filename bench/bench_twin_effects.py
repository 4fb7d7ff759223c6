"""The twin's friction map, tubes and supply droop on the closed loop, and the speed of the
firmware closed loop with every effect of the C plant on, beside the ideal plant.

    .venv/bin/python bench/bench_twin_effects.py [--repeat 5] [--draws 100] [--jobs 2] [--out DIR] [--speed-only]

Part 1: the square (9 s), each law given, seed 0, firmware closed loop of the default rig's
firmware with the plant's parameters changed at run time: the default twin, then the twin
with each new effect on at its estimate of tpmgen/rigs/default.toml (friction map, tubes,
supply droop, the pressure sensors' 200 Hz lag), then all four. Part 2: the square --repeat times on the ideal rig, the twin
and the twin with every effect of the C plant on (those four, the cylinder leakage
estimates, encoder jitter 0.3 counts and a 2 kPa pressure offset), and the same with the
mechanism coupled (the platform's 1.5 kg estimate of docs/twin.md plus a 0.5 kg payload),
alternating; the fastest run of each is the figure (--speed-only: this part alone). Part 3: --draws envelope draws of the default envelope with the
new effects added (tpmgen/rigs/envelope.toml plus the ranges below), --jobs processes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tpmgen import config, trajectory  # noqa: E402
from tpmgen.benchmark import machine_info  # noqa: E402
from tpmgen.sim import envelope, loop, metrics, robustness  # noqa: E402

EXTRA_RANGES = '''
"friction.axis_factor" = { scale = [0.8, 1.25], per_axis = true }
"friction.stribeck_velocity_m_per_s" = [0.0, 0.02]
"friction.seal_load_n_per_pa" = [0.0, 2.0e-5]
"tubes.length_m" = [0.0, 1.0]
"supply.regulator_conductance_kg_per_s_pa" = [1.4e-7, 5.6e-7]
"sensors.pressure_bandwidth_hz" = [100.0, 1000.0]
'''


def with_effects(rig, friction=False, tubes=False, supply=False, sensor=False, rest=False, coupled=False):
    out = rig
    if coupled:
        out = dataclasses.replace(out, platform=dataclasses.replace(out.platform, mass_kg=1.5),
                                  payload=dataclasses.replace(out.payload, mass_kg=0.5))
    if sensor:
        out = dataclasses.replace(out, sensors=dataclasses.replace(out.sensors, pressure_bandwidth_hz=200.0))
    if friction:
        out = dataclasses.replace(out, friction=dataclasses.replace(
            out.friction, stribeck_velocity_m_per_s=(0.01,) * 3, seal_load_n_per_pa=(1.0e-5,) * 3,
            axis_factor=(1.0, 1.15, 0.9)))
    if tubes:
        out = dataclasses.replace(out, tubes=dataclasses.replace(out.tubes, length_m=0.5, inner_diameter_m=0.004))
    if supply:
        out = dataclasses.replace(out, supply=dataclasses.replace(
            out.supply, regulator_conductance_kg_per_s_pa=2.8e-7, line_volume_m3=5e-4))
    if rest:
        out = dataclasses.replace(
            out, cylinder=dataclasses.replace(out.cylinder, piston_leak_kg_per_s_pa=4.0e-11,
                                              atmosphere_leak_kg_per_s_pa=4.0e-12),
            sensors=dataclasses.replace(out.sensors, encoder_jitter_counts=0.3, pressure_offset_pa=2000.0))
    return dataclasses.replace(out, hash=rig.hash)


def summary(r, rig) -> dict:
    m = metrics.compute(r, rig)
    c = m.chatter
    return {"rmse_axis_mm": [x * 1e3 for x in m.rmse_axis_m], "max_ee_mm": m.max_ee_error_m * 1e3,
            "rms_above_20hz_v": c["rms_above_20hz_v"], "total_variation_v_per_s": c["total_variation_v_per_s"],
            "limit_cycle": c["limit_cycle"], "fault": int(r.fault)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--draws", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--laws", default="ait2fc-stfsmc,ait2fc-stfsmc-smooth")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--speed-only", action="store_true", help="part 2 alone (the closed loop's speed)")
    args = ap.parse_args(argv)
    path = trajectory.builtin("square")
    twin = config.load_rig()
    cases = {"twin": twin, "friction map": with_effects(twin, friction=True), "tubes": with_effects(twin, tubes=True),
             "supply droop": with_effects(twin, supply=True), "pressure sensor lag": with_effects(twin, sensor=True),
             "all four": with_effects(twin, friction=True, tubes=True, supply=True, sensor=True)}
    effects = {}
    for law in ([] if args.speed_only else args.laws.split(",")):
        for name, plant in cases.items():
            r = loop.run(path, twin, controller=law, backend="firmware", seed=0, plant_rig=plant)
            effects.setdefault(law, {})[name] = summary(r, twin)
            print(law, name, json.dumps(effects[law][name]), flush=True)
    every = with_effects(twin, friction=True, tubes=True, supply=True, sensor=True, rest=True)
    coupled = with_effects(twin, friction=True, tubes=True, supply=True, sensor=True, rest=True, coupled=True)
    rigs = {"ideal": config.load_rig("ideal"), "twin": twin, "every_effect": every, "every_effect_coupled": coupled}
    builds = {"ideal": rigs["ideal"], "twin": twin, "every_effect": twin, "every_effect_coupled": twin}
    walls = {name: [] for name in rigs}
    for name, rig in rigs.items():      # warm: builds, caches
        loop.run(path, builds[name], backend="firmware", seed=0, plant_rig=rig)
    for _ in range(args.repeat):
        for name, rig in rigs.items():
            walls[name].append(loop.run(path, builds[name], backend="firmware", seed=0, plant_rig=rig).wall_s)
    speed = {name: {"best_wall_s": min(w), "real_time_factor": path.duration_s / min(w), "walls_s": w}
             for name, w in walls.items()}
    for name, s in speed.items():
        print(f"{name:20s} square {path.duration_s:.1f} s in {s['best_wall_s'] * 1e3:.1f} ms: "
              f"{s['real_time_factor']:.0f}x real time", flush=True)
    for name in ("twin", "every_effect", "every_effect_coupled"):
        print(f"{name} / ideal: {speed[name]['best_wall_s'] / speed['ideal']['best_wall_s']:.2f}x the time", flush=True)
    out = {"command": "python bench/bench_twin_effects.py " + " ".join(argv or sys.argv[1:]),
           "machine": machine_info(), "load_average_1_5_15": os.getloadavg(), "simulated_s": path.duration_s,
           "effects": effects, "closed_loop": speed}
    if args.speed_only:
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "record.json").write_text(json.dumps(out, indent=1) + "\n")
        return 0
    shipped = resources.files("tpmgen").joinpath("rigs", envelope.DEFAULT_ENVELOPE).read_text(encoding="utf-8")
    env = envelope.parse(shipped + EXTRA_RANGES, "<default envelope + new effects>", twin)
    start = time.perf_counter()
    res = robustness.sweep_envelope(twin, path, env, runs=args.draws, jobs=args.jobs, seed=0)
    sweep_s = time.perf_counter() - start
    print(f"{args.draws} envelope draws, {args.jobs} jobs: {sweep_s:.1f} s; p95 worst-axis RMSE "
          f"{res['p95_worst_axis_rmse_m'] * 1e3:.3f} mm, chatter OK {res['share_chatter_ok'] * 100:.0f} %", flush=True)
    out.update({"envelope": {"draws": args.draws, "jobs": args.jobs, "wall_s": sweep_s, "ranges_added": EXTRA_RANGES,
                        "p95_worst_axis_rmse_m": res["p95_worst_axis_rmse_m"],
                        "share_chatter_ok": res["share_chatter_ok"], "share_limit_cycle": res["share_limit_cycle"],
                        "faults": res.get("faults")}})
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "record.json").write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
