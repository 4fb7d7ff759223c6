"""The latency apart from the spool's lag: the valve and latency fit alone
(tpmgen.identify.valve.fit, with its profile) on held-out rigs (seeds no one tuned the method
on), from the plan's logs without and with a fourth experiment, ``dither`` (small back-and-forth
moves of 40 ms down to 10 ms around each operating point, each at 0.8 of the longest move the
plan's speed, acceleration and jerk limits allow: a command with power up to the control rate's
Nyquist frequency, where the spool's gain roll-off and phase curvature part from a pure
delay's; docs/identify.md), the same window budget. Per seed and
case one JSON line: the four estimates, intervals and drawn values, and the Fisher standard
deviation of the latency at the drawn rig (the window model's Jacobian there, the other three
free) for the case's windows.

    nice -n 10 .venv/bin/python bench/bench_identify_latency_split.py --scale 0.3 --windows 80 \\
        --out bench/results/identify/latency-split.jsonl 300 301 302 303 304 305 306 307
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_identify import _drawn_rig  # noqa: E402  the tests' draw: the same class of rig

from tpmgen import config, trajectory  # noqa: E402
from tpmgen.identify import estimate, logs, plan, valve  # noqa: E402
from tpmgen.sim import logfile, loop  # noqa: E402

DITHER_DURATIONS_S = (0.04, 0.025, 0.015, 0.01)     # half-periods: 12.5-50 Hz fundamentals


def dither_segments(rig, scale):
    # The plan's generator after its three experiments' draws (as a fourth experiment of
    # plan.experiments would draw: the record was made so)
    rng = np.random.default_rng(plan.PLAN_SEED)
    q_ops = plan._operating_points(rig)
    n = max(1, int(round(6 * scale)))
    plan._segments_chirp(q_ops, rng, np.geomspace(1.0, 0.08, max(3, int(round(12 * scale)))),
                         min(0.03, 0.5 * plan.STROKE_MARGIN_M))
    plan._segments_ramps(q_ops, rng, moves=max(2, n // 2 + 1), span_m=0.008, speed_m_s=0.004, hold_s=0.5)
    plan._segments_steps(q_ops, rng, steps=n, size_m=0.012, move_s=0.1, hold_s=0.35)
    cycles = max(8, int(round(24 * scale)))
    segs = []
    for q0 in plan._operating_points(rig):
        segs.append((q0, 0.6))
        for T in DITHER_DURATIONS_S:
            a = 0.8 * plan._max_move(T) / 2.0
            for _ in range(cycles):
                d = rng.choice([-1.0, 1.0], size=3) * rng.uniform(0.6, 1.0, size=3)
                segs.append((q0 + a * d, T))
                segs.append((q0 - a * d, T))
            segs.append((q0, 0.3))
    return segs


def write_dither(rig, out_dir, scale):
    """dither.toml in out_dir, checked as the plan checks its files."""
    p = Path(out_dir) / "dither.toml"
    p.write_text(plan.render("dither", rig, dither_segments(rig, scale)), encoding="utf-8")
    path = trajectory.load(str(p))
    path.check(rig)
    plan._check_speed(path, rig, "dither")
    return p


CASES = {"without_dither": ("chirp", "ramps", "steps"), "with_dither": ("chirp", "ramps", "steps", "dither")}


def fisher_sd_latency(true, lgs, sigma_p, windows):
    """The latency's standard deviation (s) from the window model's Fisher information at the
    drawn rig's values, the area, frequency and damping free (log scale), unit-variance noise."""
    win = valve.Windows(true, lgs, windows)
    T = true.control_period_s
    th = np.array([true.valve.full_open_area_m2, true.valve.natural_frequency_hz, true.valve.damping_ratio])
    z0 = np.array([0.0, 0.0, 0.0, true.plant.latency_s / T])
    step = np.array([1e-3, 1e-3, 1e-3, 2e-3])

    def res(z):
        return win.residual(*(th * np.exp(z[:3])), z[3] * T, sigma_p)
    jac = np.stack([(res(z0 + step[i] * np.eye(4)[i]) - res(z0 - step[i] * np.eye(4)[i])) / (2 * step[i])
                    for i in range(4)], 1)
    info = jac.T @ jac
    cov = np.linalg.inv(info)
    return {"sd_latency_s": float(math.sqrt(cov[3, 3]) * T), "sd_latency_spool_known_s": float(T / math.sqrt(info[3, 3])),
            "corr_latency_frequency": float(cov[3, 1] / math.sqrt(cov[3, 3] * cov[1, 1])), "windows": win.size}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("seeds", type=int, nargs="+")
    ap.add_argument("--scale", type=float, default=0.3)
    ap.add_argument("--windows", type=int, default=80)
    ap.add_argument("--logs", default="/tmp/tpmgen-identify-split-logs", help="where the logs are made (reused)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    base = config.load_rig()
    sigma_p = max(base.sensors.pressure_noise_std_pa, base.sensors.pressure_resolution_pa / math.sqrt(12), 50.0)
    for seed in args.seeds:
        true = _drawn_rig(base, seed)
        d = Path(args.logs) / f"s{seed}_{args.scale}"
        d.mkdir(parents=True, exist_ok=True)
        faults = {}
        if not (d / "dither.csv").exists():
            for spec in [*plan.write(base, d / "plan", scale=args.scale), write_dither(base, d / "plan", args.scale)]:
                r = loop.run(trajectory.load(str(spec)), base, plant_rig=true, backend="firmware", seed=seed)
                faults[spec.stem] = [r.fault, r.fault_step]
                logfile.write(r, d / f"{spec.stem}.csv")
        all_logs = {e: logs.read(str(d / f"{e}.csv"), base.control_period_s) for e in CASES["with_dither"]}
        truth = {k: estimate._nominal(true, k) for k in valve.KEYS}
        for case, names in CASES.items():
            lgs = estimate.before_faults([all_logs[e] for e in names], [])
            lgs = [lg.slice(0, int(round(lg.t.size * (1.0 - estimate.HOLD_BACK)))) for lg in lgs]
            t0 = time.process_time()
            est, det = valve.fit(base, lgs, sigma_p, None, args.windows)
            cpu = time.process_time() - t0
            row = {"seed": seed, "case": case, "logs": list(names), "scale": args.scale, "windows": det["windows"],
                   "cpu_s": cpu, "faults": faults, "fisher_at_truth": fisher_sd_latency(true, lgs, sigma_p, args.windows),
                   "parameters": {}}
            for k, (v, lo, hi) in est.items():
                row["parameters"][k] = {"value": v, "ci95": [lo, hi], "true": truth[k], "error": v - truth[k],
                                        "relative_error": (v - truth[k]) / truth[k], "covered": lo <= truth[k] <= hi}
            with open(args.out, "a") as f:
                f.write(json.dumps(row, default=lambda o: o.item()) + "\n")
            lat = row["parameters"]["plant.latency_s"]
            print(f"seed {seed} {case}: latency error {lat['error'] * 1e3:+.2f} ms, ci95 "
                  f"[{lat['ci95'][0] * 1e3:.2f}, {lat['ci95'][1] * 1e3:.2f}] ms, drawn {lat['true'] * 1e3:.2f} ms, "
                  f"Fisher sd {row['fisher_at_truth']['sd_latency_s'] * 1e3:.3f} ms, cpu {cpu:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
