"""Error budget of the nominal closed loop: what limits AIT2FC-STFSMC, SMC and PID tracking.

    .venv/bin/python bench/bench_error_budget.py [--paths square star] [--jobs 2]
        [--rig-dir DIR] [--only NAME ...] [--json]

What it measures (firmware closed loop, seed 0, per-actuator RMSE of reference minus
encoder reading, as tpmgen.sim.metrics):

1. The nominal default rig: RMSE per actuator for every controller and path.
2. Each non-ideality of the rig removed on its own (the large ones also halved, to show
   the trend), then all of them together, through a variant of the default rig file
   (written to --rig-dir, so each row can be re-run with `tpmgen simulate PATH
   --controller C --rig FILE`). The tuned gains are the default rig's in every variant,
   not retuned. A variant rig is a whole rig: the controller's model constants that come
   from the rig follow it (the pressure-based acceleration estimate subtracts the
   variant's friction, the dead-zone compensation inverts the variant's dead zone, the
   SMC's eq 33 uses the variant's friction), as they would for an engineer who measured
   the better hardware. The controllers read none of the sensor or spool-lag values.
3. The anatomy of the error on the nominal rig and on the rig with everything removed:
   the share of the squared error (pooled over the three actuators) and of the time
   spent within --boundary-window of a segment boundary (every segment starts and ends
   at rest), at a slow reference joint velocity elsewhere (|x_d'| < --slow-speed, the
   joint-space reversals inside a segment), and in motion; the share of the error power
   in the frequency bands split at --band-edges (power spectrum of the whole run, so the
   shares add up to 1); and the share a least-squares fit of the
   error on the reference's x_d', x_d'' and x_d''' explains (the part that is a lag or a
   gain error along the reference).
4. The ratio of AIT2FC-STFSMC's RMSE to the SMC's for every row (the target is <= 0.5).
5. The nominal rig over --seeds pressure-noise seeds, as the yardstick for the rows above:
   a change smaller than this scatter is not a finding.

Every variant rig needs its own rendering and build of the firmware (cached by rig hash
under the tpmgen cache); --jobs runs the variants in that many processes. On 2 cores the
first run takes 2-3 minutes (rendering 15 firmware variants), later runs about 15 s.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from tpmgen import config, trajectory  # noqa: E402
from tpmgen.benchmark import machine_info  # noqa: E402
from tpmgen.errors import TpmError  # noqa: E402
from tpmgen.sim import loop, metrics  # noqa: E402

OURS, SMC, PID = "ait2fc-stfsmc", "smc", "pid"
CONTROLLERS = (OURS, SMC, PID)

# The smallest spool lag the rig accepts is one plant step (config: RK4 on the lag needs it):
# 1 / (200 Hz x 10 substeps) = 0.5 ms on the default rig.
MIN_VALVE_TIME_CONSTANT_S = 5.0e-4
TINY_PRESSURE_STEP_PA = 1.0e-3     # must be > 0; 1 mPa is 1e-8 of the 1e5 Pa span that matters
TINY_ENCODER_STEP_M = 1.0e-9       # must be > 0; 1 nm against ~100 um of tracking error

# (name, what is removed, {"section.key": ideal value}); "nominal" is the default rig itself.
FRICTION_ZERO = {"pneumatics.viscous_friction_n_s_per_m": 0.0, "pneumatics.coulomb_friction_n": 0.0,
                 "pneumatics.static_friction_n": 0.0}
SENSORS_IDEAL = {"sensors.pressure_noise_std_pa": 0.0, "sensors.pressure_resolution_pa": TINY_PRESSURE_STEP_PA,
                 "sensors.encoder_resolution_m": TINY_ENCODER_STEP_M}
VALVE_IDEAL = {"valve.time_constant_s": MIN_VALVE_TIME_CONSTANT_S, "valve.dead_zone_v": 0.0}
VARIANTS = (
    ("nominal", "default rig", {}),
    ("no-pressure-noise", "pressure noise 500 -> 0 Pa", {"sensors.pressure_noise_std_pa": 0.0}),
    ("fine-pressure-step", "pressure step 15.26 -> 0.001 Pa",
     {"sensors.pressure_resolution_pa": TINY_PRESSURE_STEP_PA}),
    ("fine-encoder", "encoder 1 um -> 1 nm", {"sensors.encoder_resolution_m": TINY_ENCODER_STEP_M}),
    ("half-valve-lag", "spool lag 3 -> 1.5 ms", {"valve.time_constant_s": 1.5e-3}),
    ("fast-valve", "spool lag 3 -> 0.5 ms (smallest valid)", {"valve.time_constant_s": MIN_VALVE_TIME_CONSTANT_S}),
    ("half-dead-zone", "dead zone 0.15 -> 0.075 V", {"valve.dead_zone_v": 0.075}),
    ("no-dead-zone", "dead zone 0.15 -> 0 V", {"valve.dead_zone_v": 0.0}),
    ("half-viscous", "viscous friction 50 -> 25 N s/m", {"pneumatics.viscous_friction_n_s_per_m": 25.0}),
    ("no-viscous", "viscous friction 50 -> 0 N s/m", {"pneumatics.viscous_friction_n_s_per_m": 0.0}),
    ("half-stick-slip", "Coulomb 25 -> 12.5 N, static 35 -> 17.5 N",
     {"pneumatics.coulomb_friction_n": 12.5, "pneumatics.static_friction_n": 17.5}),
    ("no-stick-slip", "Coulomb 25 and static 35 -> 0 N",
     {"pneumatics.coulomb_friction_n": 0.0, "pneumatics.static_friction_n": 0.0}),
    ("no-friction", "all friction -> 0", FRICTION_ZERO),
    ("ideal-sensors", "noise 0, pressure step 1 mPa, encoder 1 nm", SENSORS_IDEAL),
    ("ideal-valve", "spool lag 0.5 ms, dead zone 0", VALVE_IDEAL),
    ("all-removed", "every removal above together", {**SENSORS_IDEAL, **VALVE_IDEAL, **FRICTION_ZERO}),
)
ANATOMY_VARIANTS = ("nominal", "all-removed")


def variant_rig_text(overrides: dict[str, float | str]) -> str:
    """The default rig file with the given keys' values replaced (comments and layout kept)."""
    lines = config.default_rig_text().splitlines(keepends=True)
    section = ""
    done = set()
    for i, line in enumerate(lines):
        head = re.match(r"\s*\[([^\]]+)\]", line)
        if head:
            section = head.group(1).strip()
            continue
        kv = re.match(r"(\s*)([A-Za-z0-9_]+)(\s*=\s*)([^#\n]*?)(\s*(#.*)?)$", line.rstrip("\n"))
        if not kv:
            continue
        key = f"{section}.{kv.group(2)}"
        if key in overrides:
            note = f"  # error budget variant; default rig: {kv.group(4).strip()}"
            lines[i] = f"{kv.group(1)}{kv.group(2)}{kv.group(3)}{overrides[key]!r}{note}\n"
            done.add(key)
    missing = set(overrides) - done
    if missing:
        raise TpmError(f"default rig: no key {', '.join(sorted(missing))}")
    return "".join(lines)


def write_variant_rig(name: str, overrides: dict[str, float], rig_dir: Path) -> Path:
    """Writes the variant rig file and checks that it parses to exactly the requested values."""
    path = rig_dir / f"{name}.toml"
    # Its own rig name, so that `tpmgen simulate --rig FILE --json` says which variant ran.
    path.write_text(variant_rig_text({"rig.name": f"default-{name}", **overrides}), encoding="utf-8")
    rig = config.load_rig(path)
    for key, want in overrides.items():
        section, field = key.split(".")
        got = getattr(getattr(rig, section), field)
        if got != want:
            raise TpmError(f"{path}: {key} = {got!r}, expected {want!r}")
    return path


def anatomy(run, path, boundary_window_s: float, slow_speed_m_per_s: float, band_edges_hz: list[float]) -> dict:
    """Where and at which frequencies the squared tracking error of one run lies."""
    err = run.ref[:, :, 0] - run.x_meas                 # (N+1, 3) m, as tpmgen.sim.metrics
    t = run.t
    boundaries = path.segment_start_times_s             # every segment starts and ends at rest
    near_boundary = np.min(np.abs(t[:, None] - boundaries[None, :]), axis=1) <= boundary_window_s
    near_boundary = np.repeat(near_boundary[:, None], 3, axis=1)
    slow = ~near_boundary & (np.abs(run.ref[:, :, 1]) < slow_speed_m_per_s)
    moving = ~near_boundary & ~slow
    sq = err**2
    total = float(sq.sum())
    classes = {}
    for label, mask in (("boundary", near_boundary), ("slow", slow), ("moving", moving)):
        classes[label] = {
            "time_share": float(mask.mean()),
            "sq_error_share": float(sq[mask].sum() / total),
            "rms_m": float(math.sqrt(sq[mask].mean())) if mask.any() else 0.0,
            "sq_error_share_axis": ((sq * mask).sum(axis=0) / sq.sum(axis=0)).tolist()}
    # Power spectrum per axis (Parseval: the bands' shares add up to 1). The edges put the
    # 8-15 Hz stick-slip hunting of docs/controller.md in the top band.
    dt = float(t[1] - t[0])
    spectrum = np.abs(np.fft.rfft(err, axis=0)) ** 2
    spectrum[1:] *= 2.0                               # one-sided: every bin but DC (and Nyquist) twice
    if err.shape[0] % 2 == 0:
        spectrum[-1] /= 2.0
    freq_hz = np.fft.rfftfreq(err.shape[0], dt)
    edges = [0.0, *band_edges_hz, math.inf]
    bands = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (freq_hz >= lo) & (freq_hz < hi)
        bands.append({"from_hz": lo, "to_hz": None if math.isinf(hi) else hi,
                      "sq_error_share": float(spectrum[inside].sum() / spectrum.sum()),
                      "sq_error_share_axis": (spectrum[inside].sum(axis=0) / spectrum.sum(axis=0)).tolist()})
    # Least squares of e on the reference's rates per axis: a lag tau gives e ~ tau x_d'.
    explained = []
    coefficients = []
    for i in range(3):
        basis = run.ref[:, i, 1:4]
        scale = np.abs(basis).max(axis=0)
        scale[scale == 0] = 1.0
        beta, *_ = np.linalg.lstsq(basis / scale, err[:, i], rcond=None)
        resid = err[:, i] - (basis / scale) @ beta
        explained.append(1.0 - float((resid**2).sum() / (err[:, i] ** 2).sum()))
        coefficients.append((beta / scale).tolist())
    return {
        "classes": classes,
        "frequency_bands": bands,
        "reference_fit": {"explained_share_axis": explained,
                          "explained_share": 1.0 - sum((1.0 - s) * float((err[:, i] ** 2).sum())
                                                       for i, s in enumerate(explained)) / total,
                          "coefficients_axis": coefficients,
                          "basis": ["x_d' (s)", "x_d'' (s^2)", "x_d''' (s^3)"]},
    }


def evaluate_variant(name: str, rig_file: str | None, paths: list[str], with_anatomy: bool, opts: dict) -> dict:
    """All controllers on all paths for one rig (run in a worker process)."""
    start = time.perf_counter()
    rig = config.load_rig(rig_file)
    out = {"variant": name, "rig_file": rig_file, "rig_hash": rig.hash, "runs": {}}
    for path_name in paths:
        path = trajectory.load(path_name)
        path.check(rig)
        for ctrl in CONTROLLERS:
            key = f"{path_name}/{ctrl}"
            try:
                run = loop.run(path, rig, controller=ctrl, backend="firmware", seed=0, check=False)
            except TpmError as exc:
                out["runs"][key] = {"error": str(exc)}
                continue
            m = metrics.compute(run, rig)
            entry = {"rmse_axis_m": m.rmse_axis_m.tolist(), "rmse_mean_m": float(m.rmse_axis_m.mean()),
                     "max_axis_m": m.max_axis_m.tolist(), "max_ee_error_m": m.max_ee_error_m,
                     "finite": bool(np.all(np.isfinite(run.state)))}
            if with_anatomy:
                entry["anatomy"] = anatomy(run, path, opts["boundary_window_s"], opts["slow_speed_m_per_s"],
                                           opts["band_edges_hz"])
            out["runs"][key] = entry
    out["wall_s"] = time.perf_counter() - start
    return out


def seed_scatter(paths: list[str], seeds: list[int]) -> dict:
    """The nominal rig over several pressure-noise seeds: how large a change has to be to
    mean something (the encoder is deterministic, the noise is the only random input)."""
    rig = config.load_rig()
    out = {}
    for path_name in paths:
        path = trajectory.load(path_name)
        by_ctrl = {}
        for ctrl in CONTROLLERS:
            by_ctrl[ctrl] = [float(metrics.compute(loop.run(path, rig, controller=ctrl, backend="firmware",
                                                            seed=seed, check=False), rig).rmse_axis_m.mean())
                             for seed in seeds]
        ratios = [o / s for o, s in zip(by_ctrl[OURS], by_ctrl[SMC])]
        out[path_name] = {"seeds": seeds, "rmse_mean_m": by_ctrl, "ours_over_smc": ratios}
    return out


def _cm(v: float) -> str:
    return f"{v * 100:.4f}"


def _rmse(res: dict, key: str, axis: bool = False) -> str:
    r = res["runs"].get(key, {})
    if "error" in r or not r:
        return "fails"
    return " / ".join(_cm(v) for v in r["rmse_axis_m"]) if axis else _cm(r["rmse_mean_m"])


def _ratio(res: dict, path_name: str) -> float | None:
    ours, smc = res["runs"].get(f"{path_name}/{OURS}", {}), res["runs"].get(f"{path_name}/{SMC}", {})
    if "rmse_mean_m" not in ours or "rmse_mean_m" not in smc:
        return None
    return ours["rmse_mean_m"] / smc["rmse_mean_m"]


def print_tables(results: list[dict], paths: list[str], descriptions: dict[str, str], out) -> None:
    print("### RMSE, mean of the three actuators (cm); ours = AIT2FC-STFSMC\n", file=out)
    head = "| variant | removed |" + "".join(f" {p} ours | {p} SMC | {p} PID | {p} ours/SMC |" for p in paths)
    print(head, file=out)
    print("|" + "---|" * (2 + 4 * len(paths)), file=out)
    for res in results:
        cells = [res["variant"], descriptions[res["variant"]]]
        for p in paths:
            ratio = _ratio(res, p)
            cells += [_rmse(res, f"{p}/{OURS}"), _rmse(res, f"{p}/{SMC}"), _rmse(res, f"{p}/{PID}"),
                      "n/a" if ratio is None else f"{ratio:.2f}"]
        print("| " + " | ".join(cells) + " |", file=out)
    print("\n### RMSE per actuator A / B / C (cm)\n", file=out)
    head = "| variant |" + "".join(f" {p} ours | {p} SMC | {p} PID |" for p in paths)
    print(head, file=out)
    print("|" + "---|" * (1 + 3 * len(paths)), file=out)
    for res in results:
        cells = [res["variant"]]
        for p in paths:
            cells += [_rmse(res, f"{p}/{c}", axis=True) for c in CONTROLLERS]
        print("| " + " | ".join(cells) + " |", file=out)
    for res in results:
        if res["variant"] not in ANATOMY_VARIANTS:
            continue
        print(f"\n### Error anatomy, {res['variant']} rig: share of the squared error (share of the time)\n",
              file=out)
        bands = next(r["anatomy"]["frequency_bands"] for r in res["runs"].values() if "anatomy" in r)
        band_heads = [f"{b['from_hz']:g}-{b['to_hz']:g} Hz" if b["to_hz"] is not None else f">= {b['from_hz']:g} Hz"
                      for b in bands]
        print("| path | controller | RMSE cm | near segment boundary | slow reference | in motion | "
              + " | ".join(band_heads) + " | fit on x_d', x_d'', x_d''' |", file=out)
        print("|" + "---|" * (7 + len(bands)), file=out)
        for p in paths:
            for c in CONTROLLERS:
                r = res["runs"].get(f"{p}/{c}", {})
                if "anatomy" not in r:
                    continue
                a = r["anatomy"]
                cls = a["classes"]
                cells = [p, c, _cm(r["rmse_mean_m"])]
                cells += [f"{cls[k]['sq_error_share'] * 100:.0f} % ({cls[k]['time_share'] * 100:.0f} %)"
                          for k in ("boundary", "slow", "moving")]
                cells += [f"{b['sq_error_share'] * 100:.0f} %" for b in a["frequency_bands"]]
                cells += [f"{a['reference_fit']['explained_share'] * 100:.0f} %"]
                print("| " + " | ".join(cells) + " |", file=out)



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", nargs="+", default=["square", "star"])
    ap.add_argument("--only", nargs="+", default=None, help="variant names to run (default: all)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (one variant rig each)")
    ap.add_argument("--rig-dir", default=None, help="where the variant rig files go (default: a temporary folder)")
    ap.add_argument("--boundary-window", type=float, default=0.05, help="s either side of a segment boundary")
    ap.add_argument("--slow-speed", type=float, default=0.02, help="m/s: |x_d'| below it counts as slow")
    ap.add_argument("--band-edges", type=float, nargs="+", default=[2.0, 8.0],
                    help="Hz: edges of the frequency bands the error power is split into")
    ap.add_argument("--seeds", type=int, default=10, help="pressure-noise seeds 0..N-1 for the nominal scatter")
    ap.add_argument("--json", action="store_true", help="JSON on stdout; the tables go to stderr")
    args = ap.parse_args(argv)
    wall_start = time.perf_counter()
    variants = [v for v in VARIANTS if args.only is None or v[0] in args.only]
    unknown = set(args.only or ()) - {v[0] for v in VARIANTS}
    if unknown:
        ap.error(f"--only: unknown variant {', '.join(sorted(unknown))}; expected {', '.join(v[0] for v in VARIANTS)}")
    rig_dir = Path(args.rig_dir) if args.rig_dir else Path(tempfile.mkdtemp(prefix="tpmgen-error-budget-"))
    rig_dir.mkdir(parents=True, exist_ok=True)
    opts = {"boundary_window_s": args.boundary_window, "slow_speed_m_per_s": args.slow_speed,
            "band_edges_hz": sorted(args.band_edges)}
    jobs = []
    for name, _, overrides in variants:
        rig_file = None if not overrides else str(write_variant_rig(name, overrides, rig_dir))
        jobs.append((name, rig_file, args.paths, name in ANATOMY_VARIANTS, opts))
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(evaluate_variant, *zip(*jobs)))
    scatter = seed_scatter(args.paths, list(range(args.seeds))) if args.seeds > 1 else {}
    descriptions = {name: what for name, what, _ in VARIANTS}
    stream = sys.stderr if args.json else sys.stdout
    print_tables(results, args.paths, descriptions, stream)
    if scatter:
        print(f"\n### Nominal rig over pressure-noise seeds 0-{args.seeds - 1}: RMSE mean of the actuators, "
              "min - max (cm)\n", file=stream)
        print("| path | ours | SMC | PID | ours/SMC |", file=stream)
        print("|---|---|---|---|---|", file=stream)
        for p, sc in scatter.items():
            cells = [p] + [f"{_cm(min(sc['rmse_mean_m'][c]))} - {_cm(max(sc['rmse_mean_m'][c]))}"
                           for c in CONTROLLERS]
            cells.append(f"{min(sc['ours_over_smc']):.2f} - {max(sc['ours_over_smc']):.2f}")
            print("| " + " | ".join(cells) + " |", file=stream)
    ratios = {r["variant"]: {p: _ratio(r, p) for p in args.paths} for r in results}
    wall = time.perf_counter() - wall_start
    print(f"\n{len(results)} rigs x {len(args.paths)} paths x {len(CONTROLLERS)} controllers in {wall:.1f} s; "
          f"rig files in {rig_dir}", file=sys.stderr if args.json else sys.stdout)
    if args.json:
        out = {"machine": machine_info(), "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
               "backend": "firmware", "seed": 0, "gains": "default rig's, not retuned",
               "variants": [{"name": n, "removed": w, "overrides": o} for n, w, o in variants],
               "options": opts, "results": results, "ours_over_smc_rmse_mean": ratios,
               "nominal_seed_scatter": scatter, "wall_s": wall}
        json.dump(out, sys.stdout, indent=1)
        sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
