"""The valve and latency fit alone (tpmgen.identify.valve.fit) on the default twin's logs with
effects of the plant turned off and the fit's supply droop term and window start switched, one
JSON line per case: the error of each of the four and whether its 95 % interval holds the plant's
value. The plan at --scale (--files, default ramps and chirp), run by the default rig's firmware on the plant rig
(the default with --plant edits) with noise seed --sim-seed; the base rig is the default with the
plant's [sensors] edits (the sensors are known terms: the base must carry the plant's).

    nice -n 10 .venv/bin/python bench/bench_identify_supply_start.py --sim-seed 12 \\
        >> bench/results/identify/supply-start.jsonl
    nice -n 10 .venv/bin/python bench/bench_identify_supply_start.py --sim-seed 12 --no-supply --no-free-start \\
        --plant supply.regulator_conductance_kg_per_s_pa=0.0 --plant sensors.pressure_bandwidth_hz=0.0
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from rigtext import edit_rig  # noqa: E402


def main() -> int:
    from tpmgen import config, trajectory
    from tpmgen.identify import logs, plan, sensor_terms, valve
    from tpmgen.sim import logfile, loop

    ap = argparse.ArgumentParser()
    ap.add_argument("--sim-seed", type=int, default=12)
    ap.add_argument("--scale", type=float, default=0.3)
    ap.add_argument("--windows", type=int, default=40)
    ap.add_argument("--plant", action="append", default=[], help="TABLE.KEY=VALUE edits of the plant rig")
    ap.add_argument("--files", default="ramps,chirp", help="the plan's files run and fitted, comma-separated")
    ap.add_argument("--no-supply", action="store_true", help="the fit without the supply droop term")
    ap.add_argument("--no-free-start", action="store_true", help="windows started at the lag's inverse")
    args = ap.parse_args()
    plant_text = base_text = config.default_rig_text()
    for edit in args.plant:
        path, value = edit.split("=", 1)
        table, key = path.rsplit(".", 1)
        plant_text = edit_rig(plant_text, table, key, value)
        if table == "sensors":
            base_text = edit_rig(base_text, table, key, value)
    plant = config.parse_rig(plant_text, "plant.toml")
    base = config.parse_rig(base_text, "base.toml")
    out = Path(tempfile.mkdtemp(prefix="tpm-supply-start-"))
    files = plan.write(config.parse_rig(config.default_rig_text(), "default.toml"), out / "plan", scale=args.scale)
    loaded = []
    for name in args.files.split(","):
        spec = next(p for p in files if p.name == f"{name}.toml")
        run = loop.run(trajectory.load(str(spec)), config.parse_rig(config.default_rig_text(), "default.toml"),
                       plant_rig=plant, backend="firmware", seed=args.sim_seed)
        loaded.append(logs.read(logfile.write(run, out / f"{name}.csv"), base.control_period_s))
    readings = [sensor_terms.chamber_pressures(base, lg, lag=False) for lg in loaded]
    readings = [lg.slice(0, int(round(lg.t.size * 0.75))) for lg in readings]     # the fit's three quarters
    sigma_p = max(base.sensors.pressure_noise_std_pa, base.sensors.pressure_resolution_pa / 12**0.5, 50.0)
    t0 = time.process_time()
    est, detail = valve.fit(base, readings, sigma_p, None, args.windows, supply=not args.no_supply,
                            free_start=not args.no_free_start)
    cpu = time.process_time() - t0
    truth = {"valve.full_open_area_m2": plant.valve.full_open_area_m2,
             "valve.natural_frequency_hz": plant.valve.natural_frequency_hz,
             "valve.damping_ratio": plant.valve.damping_ratio, "plant.latency_s": plant.plant.latency_s}
    row = {"sim_seed": args.sim_seed, "scale": args.scale, "files": args.files, "windows": detail["windows"], "plant_edits": args.plant,
           "supply_term": not args.no_supply, "free_start": not args.no_free_start, "fit_cpu_s": cpu,
           "rms_residual_pa": detail["rms_residual_pa"], "supply_droop_rms_pa": detail["supply_droop_rms_pa"],
           "estimates": {}}
    for key, (v, lo, hi) in est.items():
        t = truth[key]
        err = (v - t) * 1e3 if key == "plant.latency_s" else 100.0 * (v / t - 1.0)
        row["estimates"][key] = {"value": v, "ci95": [lo, hi], "truth": t,
                                 "error": err, "error_unit": "ms" if key == "plant.latency_s" else "%",
                                 "holds": bool(lo <= t <= hi)}
    print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
