"""The twin against the paper's plant: accuracy and chatter of each law, and their sensitivity.

    .venv/bin/python bench/twin_report.py [--out bench/results/twin] [--seed 0]

Every run is the generated C closed loop (firmware backend), seed 0, the controller built
from the rig as shipped (no tuning). Part 1: each law (ait2fc-stfsmc, ait2fc-stfsmc-smooth,
pid, smc) on the square and the star, on the ideal rig (the paper's plant) and on the default
rig (the twin, every effect on). Part 2, AIT2FC-STFSMC on the square: each metric against the
loop latency (0-10 ms, the rest of the plant ideal), the spool's natural frequency and the
payload (both on the twin, every other effect as shipped). Writes results.json, tables.md and
sensitivity.png into --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from tpmgen import config, trajectory  # noqa: E402
from tpmgen.benchmark import machine_info  # noqa: E402
from tpmgen.sim import chatter as ch  # noqa: E402
from tpmgen.sim import loop, metrics  # noqa: E402

LAWS = ("ait2fc-stfsmc", "ait2fc-stfsmc-smooth", "pid", "smc")
LATENCIES_S = (0.0, 0.001, 0.002, 0.0025, 0.003, 0.004, 0.005, 0.0075, 0.010)
VALVE_NATURAL_FREQUENCIES_HZ = (50.0, 75.0, 100.0, 150.0, 200.0)
PAYLOADS_KG = (0.0, 0.5, 1.0, 2.0)


def summary(rig, run) -> dict:
    m = metrics.compute(run, rig)
    c = m.chatter
    return {"rmse_axis_m": m.rmse_axis_m.tolist(), "worst_axis_rmse_m": float(np.max(m.rmse_axis_m)),
            "max_ee_error_m": m.max_ee_error_m, "chatter": c, "chatter_ok": ch.chatter_ok(c),
            "max_rms_above_20hz_v": max(c["rms_above_20hz_v"]), "max_reversals_per_s": max(c["reversals_per_s"]),
            "max_total_variation_v_per_s": max(c["total_variation_v_per_s"]),
            "max_longest_saturation_s": max(c["longest_saturation_s"]), "limit_cycle": any(c["limit_cycle"]),
            "fault": int(run.fault), "fault_time_s": run.fault_step * rig.control_period_s if run.fault else None,
            "wall_s": run.wall_s}


def with_(rig, **kw):
    out = rig
    if "latency_s" in kw:
        out = dataclasses.replace(out, plant=dataclasses.replace(out.plant, latency_s=kw["latency_s"]))
    if "natural_frequency_hz" in kw:
        out = dataclasses.replace(out, valve=dataclasses.replace(out.valve,
                                                                 natural_frequency_hz=kw["natural_frequency_hz"]))
    if "payload_kg" in kw:
        out = dataclasses.replace(out, payload=dataclasses.replace(out.payload, mass_kg=kw["payload_kg"]))
    return dataclasses.replace(out, hash=f"{rig.hash}-{sorted(kw.items())}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench/results/twin")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ideal, twin = config.load_rig("ideal"), config.load_rig()
    t0 = time.perf_counter()
    laws = []
    for law in LAWS:
        for name in ("square", "star"):
            path = trajectory.builtin(name)
            for rig in (ideal, twin):
                r = loop.run(path, rig, controller=law, backend="firmware", seed=args.seed)
                laws.append({"law": law, "trajectory": name, "rig": rig.name, **summary(rig, r)})
                print(f"{law:14s} {name:6s} {rig.name:7s} worst RMSE {laws[-1]['worst_axis_rmse_m'] * 1e3:8.3f} mm  "
                      f"RMS>20Hz {laws[-1]['max_rms_above_20hz_v']:.3f} V  limit cycle {laws[-1]['limit_cycle']}",
                      file=sys.stderr)
    square = trajectory.builtin("square")
    sens = {"latency_s": [], "valve_natural_frequency_hz": [], "payload_kg": []}
    for lat in LATENCIES_S:   # the controller is the shipped one; only the plant's latency moves
        r = loop.run(square, ideal, backend="firmware", seed=args.seed, plant_rig=with_(ideal, latency_s=lat))
        sens["latency_s"].append({"value": lat, **summary(ideal, r)})
    for f_n in VALVE_NATURAL_FREQUENCIES_HZ:
        r = loop.run(square, twin, backend="firmware", seed=args.seed,
                     plant_rig=with_(twin, natural_frequency_hz=f_n))
        sens["valve_natural_frequency_hz"].append({"value": f_n, **summary(twin, r)})
    for mass in PAYLOADS_KG:
        r = loop.run(square, twin, backend="firmware", seed=args.seed, plant_rig=with_(twin, payload_kg=mass))
        sens["payload_kg"].append({"value": mass, **summary(twin, r)})
    wall = time.perf_counter() - t0
    result = {"command": "python bench/twin_report.py --out " + args.out, "seed": args.seed,
              "machine": machine_info(), "wall_s": wall, "laws": laws, "sensitivity": sens,
              "rigs": {"ideal": ideal.hash, "default": twin.hash}}
    (out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "tables.md").write_text(tables(result))
    plot(sens, out / "sensitivity.png")
    print(tables(result))
    return 0


def fault_text(d) -> str:
    """The supervisor's latched fault and when (0: none); a latched run's RMSE counts the stop."""
    return "none" if not d["fault"] else f"{d['fault']} at {d['fault_time_s']:.3f} s"


def tables(res) -> str:
    lines = ["| law | path | rig | RMSE A / B / C mm | max EE mm | reversals/s (max axis) | TV V/s | RMS > 20 Hz V "
             "| share > 20 Hz | longest sat s | limit cycle | fault |", "|" + "---|" * 12]
    for d in res["laws"]:
        c = d["chatter"]
        lines.append(f"| {d['law']} | {d['trajectory']} | {d['rig']} | "
                     + " / ".join(f"{v * 1e3:.3f}" for v in d["rmse_axis_m"])
                     + f" | {d['max_ee_error_m'] * 1e3:.3f} | {d['max_reversals_per_s']:.1f} | "
                     f"{d['max_total_variation_v_per_s']:.1f} | {d['max_rms_above_20hz_v']:.3f} | "
                     f"{max(c['power_share_above_20hz']):.3f} | {d['max_longest_saturation_s']:.3f} | "
                     f"{'yes' if d['limit_cycle'] else 'no'} | {fault_text(d)} |")
    lines += ["", "| swept | value | worst-axis RMSE mm | max EE mm | RMS > 20 Hz V | reversals/s | TV V/s "
              "| longest sat s | limit cycle | fault |", "|" + "---|" * 10]
    labels = {"latency_s": ("latency (ideal plant otherwise)", 1e3, "ms"),
              "valve_natural_frequency_hz": ("spool natural frequency (twin)", 1.0, "Hz"),
              "payload_kg": ("payload (twin)", 1.0, "kg")}
    for key, rows in res["sensitivity"].items():
        label, scale, unit = labels[key]
        for d in rows:
            lines.append(f"| {label} | {d['value'] * scale:.3g} {unit} | {d['worst_axis_rmse_m'] * 1e3:.3f} | "
                         f"{d['max_ee_error_m'] * 1e3:.3f} | {d['max_rms_above_20hz_v']:.3f} | "
                         f"{d['max_reversals_per_s']:.1f} | {d['max_total_variation_v_per_s']:.1f} | "
                         f"{d['max_longest_saturation_s']:.3f} | {'yes' if d['limit_cycle'] else 'no'} | "
                         f"{fault_text(d)} |")
    return "\n".join(lines) + "\n"


def plot(sens, file: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    labels = {"latency_s": ("loop latency, ms (ideal plant otherwise)", 1e3),
              "valve_natural_frequency_hz": ("spool natural frequency f_n, Hz (twin)", 1.0),
              "payload_kg": ("payload at the platform centre, kg (twin)", 1.0)}
    for j, (key, rows) in enumerate(sens.items()):
        label, scale = labels[key]
        x = [d["value"] * scale for d in rows]
        axes[0, j].plot(x, [d["worst_axis_rmse_m"] * 1e3 for d in rows], "o-", label="worst-axis RMSE")
        axes[0, j].plot(x, [d["max_ee_error_m"] * 1e3 for d in rows], "s--", label="max EE error")
        axes[0, j].set_ylabel("mm")
        axes[0, j].set_yscale("log")
        axes[0, j].legend()
        axes[1, j].plot(x, [d["max_rms_above_20hz_v"] for d in rows], "o-", label="RMS above 20 Hz, V")
        axes[1, j].plot(x, [d["max_reversals_per_s"] / 100 for d in rows], "s--", label="reversals / 100 per s")
        lc = [d["value"] * scale for d in rows if d["limit_cycle"]]
        if lc:
            axes[1, j].plot(lc, [0.0] * len(lc), "rx", label="limit cycle")
        axes[1, j].set_xlabel(label)
        axes[1, j].legend()
        for ax in axes[:, j]:
            ax.grid(True, alpha=0.3)
    fig.suptitle("AIT2FC-STFSMC on the square, firmware loop, seed 0: accuracy and chatter vs plant effects")
    fig.tight_layout()
    fig.savefig(file, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
