"""How the experiments' figures move with the pressure-noise seed: AIT2FC-STFSMC against the SMC.

    .venv/bin/python bench/bench_seed_scatter.py [--seeds N] [--json]

The tables of docs/benchmarks.md are for seed 0, which the tuning holds out (it tunes on
seeds 101-105, tpmgen.sim.tuning). This runs the square and the star on seeds 0..N-1 (firmware loop,
default rig) and prints, per path and seed, the SMC / AIT2FC-STFSMC RMSE ratio per axis,
how many axes reach 2, the ratio of the worst axes, the SMC's best axis over ours' worst,
and each law's worst-axis RMS command change per step.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from tpmgen import config, trajectory  # noqa: E402
from tpmgen.benchmark import machine_info  # noqa: E402
from tpmgen.sim import loop, metrics  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    rig = config.load_rig()
    rows = []
    for name in ("square", "star"):
        path = trajectory.builtin(name)
        for seed in range(args.seeds):
            m = {law: metrics.compute(loop.run(path, rig, controller=law, backend="firmware", seed=seed), rig)
                 for law in ("ait2fc-stfsmc", "smc")}
            ours, smc = m["ait2fc-stfsmc"], m["smc"]
            ratio = smc.rmse_axis_m / ours.rmse_axis_m
            rows.append({"path": name, "seed": seed, "ratio_axis": ratio.tolist(),
                         "axes_at_2": int(np.sum(ratio >= 2.0)),
                         "worst_over_worst": float(np.max(smc.rmse_axis_m) / np.max(ours.rmse_axis_m)),
                         "best_over_worst": float(np.min(smc.rmse_axis_m) / np.max(ours.rmse_axis_m)),
                         "ours_rmse_m": ours.rmse_axis_m.tolist(), "smc_rmse_m": smc.rmse_axis_m.tolist(),
                         "ours_command_step_v": float(np.max(ours.command_step_rms_v)),
                         "smc_command_step_v": float(np.max(smc.command_step_rms_v))})
    out = {"machine": machine_info(), "rig_hash": rig.hash, "seeds": args.seeds, "rows": rows,
           "command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])])}
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print("| path | seed | SMC / ours per axis | axes >= 2 | worst / worst | SMC best / ours worst | command step V, ours / SMC |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['path']} | {r['seed']} | {' / '.join(f'{v:.2f}' for v in r['ratio_axis'])} | {r['axes_at_2']} | "
              f"{r['worst_over_worst']:.2f} | {r['best_over_worst']:.2f} | "
              f"{r['ours_command_step_v']:.3f} / {r['smc_command_step_v']:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
