"""Measured coverage of `tpmgen identify fit`'s 95 % intervals: for each of N seeded rigs drawn as
the tests draw them (tests/test_identify.py: each parameter 15-40 % up or down from the default
rig), the plan (at --scale of its length) run on the twin with its noise and latency, the full
fit (mechanics, breakaways, valve and latency), and per parameter: does the interval hold the
drawn value? Written one JSON line per rig as it goes (a long run can be read while it runs).

    nice -n 19 .venv/bin/python bench/bench_identify_coverage.py --scale 0.3 --seeds 20 \\
        --max-samples 1000 --windows 80 --out bench/results/identify/coverage-short.jsonl
    nice -n 19 .venv/bin/python bench/bench_identify_coverage.py --scale 1 --seeds 20 \\
        --out bench/results/identify/coverage-planned.jsonl
    .venv/bin/python bench/bench_identify_coverage.py --summary bench/results/identify/coverage-short.jsonl

A parameter flagged as not identified counts as covered when its (wide) interval holds the
drawn value; the summary also gives the coverage of the identified ones alone, and of the
Fisher and the cluster-robust intervals each on their own."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_identify import _drawn_rig  # noqa: E402  the tests' draw: the same class of rig


def run_one(seed, scale, windows, max_samples):
    from tpmgen import config, trajectory
    from tpmgen.identify import estimate, logs, plan
    from tpmgen.sim import logfile, loop

    base = config.load_rig()
    true = _drawn_rig(base, seed)
    with tempfile.TemporaryDirectory() as tmp:
        files = plan.write(base, Path(tmp) / "plan", scale=scale)
        loaded, faults, log_s = [], {}, 0.0
        t0 = time.perf_counter()
        for spec in files:
            r = loop.run(trajectory.load(str(spec)), base, plant_rig=true, backend="firmware", seed=seed)
            faults[spec.stem] = [r.fault, r.fault_step]
            log_s += r.duration_s
            loaded.append(logs.read(logfile.write(r, Path(tmp) / f"{spec.stem}.csv"), base.control_period_s))
        sim_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = estimate.fit(base, loaded, valve_windows=windows,
                           max_samples=max_samples or estimate.MAX_MECHANICS_SAMPLES)
        fit_s = time.perf_counter() - t0
    d = res.nrmse_detail
    mech = d.get("mechanics_half_widths", {})
    valve = d.get("valve", {})
    out = {"seed": seed, "scale": scale, "max_samples": max_samples, "windows_asked": windows, "log_s": log_s, "sim_s": sim_s, "fit_s": fit_s, "faults": faults,
           "runs": mech.get("runs"), "windows": valve.get("windows"), "warnings": res.warnings, "parameters": {}}
    for key, ests in res.parameters.items():
        e = ests[0]
        truth = estimate._nominal(true, key)
        half = {}
        if key in mech.get("fisher", {}):
            half = {"fisher": mech["fisher"][key][0], "clusters": mech["clusters"][key][0],
                    "jackknife": mech["jackknife"][key][0]}
        elif key in valve.get("half_width_fisher", {}):
            half = {"fisher": valve["half_width_fisher"][key], "clusters": valve["half_width_windows"][key],
                    "jackknife": valve["half_width_jackknife"][key]}
        out["parameters"][key] = {"value": e.value, "ci95": list(e.ci95), "identified": e.identified,
                                  "note": e.note, "true": truth, "relative_error": (e.value - truth) / truth if truth else None,
                                  "covered": bool(e.ci95[0] <= truth <= e.ci95[1]),
                                  **{f"covered_{m}": bool(abs(e.value - truth) <= h) for m, h in half.items()},
                                  "half_widths": half}
    return out


# The tolerances: masses and areas 5 %, friction and the valve's frequency 10 %
# (relative), the latency 0.5 ms (absolute, s).
TOLERANCES = {"pneumatics.moving_mass_kg": ("relative", 0.05), "valve.full_open_area_m2": ("relative", 0.05),
              "pneumatics.viscous_friction_n_s_per_m": ("relative", 0.10), "pneumatics.coulomb_friction_n": ("relative", 0.10),
              "pneumatics.static_friction_n": ("relative", 0.10), "valve.natural_frequency_hz": ("relative", 0.10),
              "plant.latency_s": ("absolute", 0.5e-3)}


def within_tolerance(key, p):
    kind, tol = TOLERANCES[key]
    if kind == "absolute":
        return abs(p["value"] - p["true"]) <= tol
    return p["relative_error"] is not None and abs(p["relative_error"]) <= tol


def summary(paths):
    rows = [json.loads(ln) for p in paths for ln in Path(p).read_text().splitlines() if ln.strip()]
    table = {}
    for r in rows:
        for key, p in r["parameters"].items():
            t = table.setdefault(key, {"n": 0, "covered": 0, "identified": 0, "covered_identified": 0,
                                       "fisher": 0, "clusters": 0, "jackknife": 0, "max_abs_rel_error_identified": 0.0,
                                       "max_abs_rel_error": 0.0})
            t["n"] += 1
            t["covered"] += p["covered"]
            if key in TOLERANCES:     # the fit's value; a flagged key's rig file keeps the base rig's (15-40 % off)
                t["within_tolerance"] = t.get("within_tolerance", 0) + within_tolerance(key, p)
                t["tolerance"] = list(TOLERANCES[key])
                if p["identified"]:
                    t["within_tolerance_identified"] = t.get("within_tolerance_identified", 0) + within_tolerance(key, p)
            t["fisher"] += p.get("covered_fisher", False)
            t["clusters"] += p.get("covered_clusters", False)
            t["jackknife"] += p.get("covered_jackknife", False)
            if p["relative_error"] is not None:
                t["max_abs_rel_error"] = max(t["max_abs_rel_error"], abs(p["relative_error"]))
            if p["identified"] and p["relative_error"] is not None:
                t["identified"] += 1
                t["covered_identified"] += p["covered"]
                t["max_abs_rel_error_identified"] = max(t["max_abs_rel_error_identified"], abs(p["relative_error"]))
    return {"rigs": len(rows), "seeds": [r["seed"] for r in rows], "scale": sorted({r["scale"] for r in rows}),
            "fit_s_mean": sum(r["fit_s"] for r in rows) / max(len(rows), 1),
            "log_s_mean": sum(r["log_s"] for r in rows) / max(len(rows), 1), "parameters": table}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--scale", type=float, default=0.3, help="the plan's length (1: as planned)")
    ap.add_argument("--windows", type=int, default=None, help="valve windows (default: the fit's)")
    ap.add_argument("--max-samples", type=int, default=None, help="mechanics samples (default: the fit's)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--summary", nargs="*", default=None, help="summarise these JSON-lines records")
    args = ap.parse_args()
    if args.summary is not None:
        print(json.dumps(summary(args.summary), indent=1))
        return 0
    out = Path(args.out) if args.out else None
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        row = run_one(seed, args.scale, args.windows, args.max_samples)
        line = json.dumps(row, default=float)
        print(f"seed {seed}: fit {row['fit_s']:.1f} s, covered "
              f"{sum(p['covered'] for p in row['parameters'].values())}/{len(row['parameters'])}", file=sys.stderr)
        if out:
            with out.open("a") as f:
                f.write(line + "\n")
        else:
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
