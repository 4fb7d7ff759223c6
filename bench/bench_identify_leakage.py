"""Measured accuracy and coverage of the leakage estimate (tpmgen.identify.leakage) and the dead
length's profile: N seeded rigs drawn as the tests draw them (tests/test_identify.py), with the
cylinder's leakage on (piston 0-4e-11, atmosphere 0-4e-12 kg/(s Pa), docs/twin.md's estimates
for trying it), the valve's null leakage and the dead length each 15-40 % up or down from the
default rig; the plan at --scale run on the twin, and the leakage fit of the logs' first three
quarters (as identify fit takes them).

    nice -n 19 .venv/bin/python bench/bench_identify_leakage.py --seeds 20 --scale 0.3 \\
        --out bench/results/identify/leakage.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_identify import _drawn_rig  # noqa: E402


def drawn(base, seed):
    rig = _drawn_rig(base, seed)
    rng = np.random.default_rng(10_000 + seed)
    f = (lambda: float(rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.4)))
    cyl = dataclasses.replace(rig.cylinder, piston_leak_kg_per_s_pa=float(rng.uniform(0.0, 4e-11)),
                              atmosphere_leak_kg_per_s_pa=float(rng.uniform(0.0, 4e-12)))
    va = dataclasses.replace(rig.valve, null_leakage_kg_per_s_pa=base.valve.null_leakage_kg_per_s_pa * (1 + f()))
    pn = dataclasses.replace(rig.pneumatics, dead_length_m=base.pneumatics.dead_length_m * (1 + f()))
    return dataclasses.replace(rig, cylinder=cyl, valve=va, pneumatics=pn)


def main() -> int:
    from tpmgen import config, trajectory
    from tpmgen.identify import estimate, leakage, logs, plan
    from tpmgen.sim import logfile, loop

    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--scale", type=float, default=0.3)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    base = config.load_rig()
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        true = drawn(base, seed)
        with tempfile.TemporaryDirectory() as tmp:
            loaded, faults = [], {}
            for spec in plan.write(base, Path(tmp) / "plan", scale=args.scale):
                r = loop.run(trajectory.load(str(spec)), base, plant_rig=true, backend="firmware", seed=seed)
                faults[spec.stem] = [r.fault, r.fault_step]
                lg = logs.read(logfile.write(r, Path(tmp) / f"{spec.stem}.csv"), base.control_period_s)
                loaded.append(lg)
        cut = estimate.before_faults(loaded, [])
        cut = [lg.slice(0, int(round(lg.t.size * (1.0 - estimate.HOLD_BACK)))) for lg in cut]
        est, detail = leakage.fit(base, cut, base.sensors.pressure_noise_std_pa)
        row = {"seed": seed, "faults": faults, "detail": detail, "parameters": {}}
        for key in leakage.KEYS:
            truth = estimate._nominal(true, key)
            if est is None:
                continue
            v, lo, hi = est[key]
            row["parameters"][key] = {"value": v, "ci95": [lo, hi], "true": truth, "covered": bool(lo <= truth <= hi),
                                      "relative_error": (v - truth) / truth if truth else None}
        rows.append(row)
        print(f"seed {seed}: " + ", ".join(f"{k.split('.')[1]} {p['value']:.3g} [{p['ci95'][0]:.3g}, "
                                            f"{p['ci95'][1]:.3g}] true {p['true']:.3g}"
                                            for k, p in row["parameters"].items()), file=sys.stderr)
    summary = {}
    for key in leakage.KEYS:
        ps = [r["parameters"][key] for r in rows if key in r["parameters"]]
        errs = [abs(p["relative_error"]) for p in ps if p["relative_error"] is not None]
        summary[key] = {"n": len(ps), "covered": sum(p["covered"] for p in ps),
                        "max_abs_relative_error": max(errs) if errs else None,
                        "median_abs_relative_error": float(np.median(errs)) if errs else None}
    out = {"command": f"python bench/bench_identify_leakage.py --seeds {args.seeds} --first-seed {args.first_seed} "
                      f"--scale {args.scale}", "summary": summary, "rows": rows}
    text = json.dumps(out, indent=1, default=float)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
