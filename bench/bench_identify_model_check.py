"""identify fit's model check and its known terms, case by case: the plan at --scale (ramps and
chirp) run on a plant rig, the fit of those logs with a base rig, one JSON line per case with the
model check's signals, the estimates and the plant's values.

Cases (the rig text of tests/rigtext.py; "drawn": tests/test_identify.py's _drawn_rig, seed 7):
- ideal: the identified model's twin, drawn; base the same undrawn (the model describes it);
- coupled-unknown: the drawn twin with the default's 1.5 kg platform; base without a platform;
- coupled-known: the same logs; base with the 1.5 kg platform (slider 2.3 kg to start from);
- default: the shipped default rig (every effect, coupled) as plant and base.
--sim-seed sets the twin's noise seed (held-out logs); --no-sensor-terms fits the pressure
readings as the chamber pressures; --no-supply-terms leaves the supply droop out of the fit's
model; --no-free-start starts each valve window at the lag's inverse of its reading.

    nice -n 10 .venv/bin/python bench/bench_identify_model_check.py --case default --sim-seed 11 \\
        --windows 40 >> bench/results/identify/model-check.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from rigtext import edit_rig, identified_model_twin_text  # noqa: E402
from test_identify import _drawn_rig  # noqa: E402


def rigs(case):
    from tpmgen import config

    if case == "default":
        rig = config.parse_rig(config.default_rig_text(), "default.toml")
        return rig, rig
    ideal = config.parse_rig(identified_model_twin_text(), "ideal.toml")
    if case == "ideal":
        return ideal, _drawn_rig(ideal, 7)
    coupled = edit_rig(edit_rig(identified_model_twin_text(), "platform", "mass_kg", "1.5"), "payload", "mass_kg", "0.0")
    plant = _drawn_rig(config.parse_rig(coupled, "coupled.toml"), 7)
    if case == "coupled-unknown":
        return ideal, plant
    return config.parse_rig(edit_rig(coupled, "pneumatics", "moving_mass_kg", "2.3"), "coupled-base.toml"), plant


def main() -> int:
    from tpmgen import trajectory
    from tpmgen.identify import estimate, logs, plan
    from tpmgen.sim import logfile, loop

    ap = argparse.ArgumentParser()
    ap.add_argument("--case", choices=("ideal", "coupled-unknown", "coupled-known", "default"), required=True)
    ap.add_argument("--sim-seed", type=int, default=7)
    ap.add_argument("--scale", type=float, default=0.3)
    ap.add_argument("--max-samples", type=int, default=1000)
    ap.add_argument("--windows", type=int, default=40)
    ap.add_argument("--no-sensor-terms", action="store_true")
    ap.add_argument("--no-supply-terms", action="store_true")
    ap.add_argument("--no-free-start", action="store_true")
    args = ap.parse_args()
    base, plant = rigs(args.case)
    out = Path(tempfile.mkdtemp(prefix="tpm-model-check-"))
    files = plan.write(base, out / "plan", scale=args.scale)
    paths, faults = [], {}
    for name in ("ramps", "chirp"):
        spec = next(p for p in files if p.name == f"{name}.toml")
        # The firmware is the base rig's (its geometry is the plant's in every case).
        run = loop.run(trajectory.load(str(spec)), base, plant_rig=plant, backend="firmware", seed=args.sim_seed)
        faults[name] = int(run.fault)
        paths.append(logfile.write(run, out / f"{name}.csv"))
    t0 = time.process_time()
    res = estimate.fit(base, [logs.read(p, base.control_period_s) for p in paths], max_samples=args.max_samples,
                       valve_windows=args.windows, sensor_terms=not args.no_sensor_terms,
                       supply_terms=not args.no_supply_terms, free_start=not args.no_free_start)
    cpu = time.process_time() - t0
    truth = {"pneumatics.moving_mass_kg": plant.pneumatics.moving_mass_kg,
             "pneumatics.viscous_friction_n_s_per_m": plant.pneumatics.viscous_friction_n_s_per_m,
             "pneumatics.coulomb_friction_n": plant.pneumatics.coulomb_friction_n,
             "pneumatics.static_friction_n": plant.pneumatics.static_friction_n,
             "valve.full_open_area_m2": plant.valve.full_open_area_m2,
             "valve.natural_frequency_hz": plant.valve.natural_frequency_hz,
             "valve.damping_ratio": plant.valve.damping_ratio, "plant.latency_s": plant.plant.latency_s}
    est = {k: {"value": v[0].value, "ci95": list(v[0].ci95), "identified": v[0].identified, "truth": truth[k]}
           for k, v in res.parameters.items() if k in truth}
    print(json.dumps({"case": args.case, "sim_seed": args.sim_seed, "scale": args.scale, "windows": args.windows,
                      "max_samples": args.max_samples, "sensor_terms": not args.no_sensor_terms,
                      "supply_terms": not args.no_supply_terms, "free_start": not args.no_free_start,
                      "code": "supply droop known, free window start", "faults": faults,
                      "fit_cpu_s": cpu, "fit_nrmse": res.fit_nrmse, "validation_nrmse": res.validation_nrmse,
                      "model_check": res.model_check, "estimates": est,
                      "valve_rms_residual_pa": res.nrmse_detail.get("valve", {}).get("rms_residual_pa")},
                     default=float), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
