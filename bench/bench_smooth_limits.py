"""Where the tuned laws' limits come from, measured: the chatter floor, the delay margin and
the envelope failures.

    .venv/bin/python bench/bench_smooth_limits.py [--parts floor gain frontier latency envelope]
        [--laws LAW ...] [--draws 40] [--seed 0] --out DIR

Every run is the firmware closed loop (``Firmware.simulate``, the default rig's generated C,
as `tpmgen simulate`), except where a run needs a plant quantity the firmware has compiled in
(the encoder and pressure quanta) or the law without its supervisor: those run the reference
loop (tpmgen.reference, bit-identical to the double firmware; the script checks it on the
nominal run of each law). Parts (each writes DIR/<part>.json):

- ``floor``: the square on the twin with each sensor effect switched off in turn (pressure
  noise, encoder quantum, pressure quantum), all of them, latency 0, all and latency 0, and the
  envelope's largest encoder jitter; the chatter of the worst axis and the RMSE.
- ``gain``: the linear noise-to-command gain of each law along its own nominal square. The
  controller alone is replayed on the run's measurements (check: the replayed voltages equal
  the loop's), and an impulse of one input (encoder, P_a or P_b of actuator A) at instants
  spread over the run gives the response of S, u and V over the next samples; with white
  noise of the sensors' variance (quantum^2 / 12 for the encoder, sigma^2 + quantum^2 / 12 for
  each pressure) that predicts the RMS of V above 20 Hz each source causes. The surface's
  response is also computed from the gains (the derivative chain: eq 53's difference filter,
  the pressure acceleration and its correction blend, c1 and c2), an independent check of the
  replay.
- ``frontier``: the gains of every recorded trial of each law's tuning
  (bench/results/tune/<law>/record.json) on the nominal square: RMSE against chatter.
- ``latency``: plant.latency_s from 0 to 10 ms on the nominal twin, square and star; the
  loop's crossover from the replay's small-signal gain du/dS and the model's G.
- ``deadzone``: the valve overlap's share: its inversion off (the overlap kept), the
  inversion's blend widened x2 and x4, a zero-lap valve.
- ``report``: DIR/smooth_limits.md, the tables, from the parts' records.
- ``envelope``: the held-out envelope draws (`tpmgen robustness --envelope`, the shipped
  envelope, seed); each failing draw (a latched fault, a limit cycle or a worst-axis RMSE
  over 1 mm) classified by its parameters and by what happened, with the same plant run by the
  reference loop without the supervisor (the law alone) to tell a trip of a healthy loop
  from one of a loop that failed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from tpmgen import config, trajectory  # noqa: E402
from tpmgen.benchmark import machine_info  # noqa: E402
from tpmgen.firmware import Firmware  # noqa: E402
from tpmgen.sim import chatter as ch  # noqa: E402
from tpmgen.sim import gain_noise  # noqa: E402
from tpmgen.sim import envelope as ev  # noqa: E402
from tpmgen.sim import loop, metrics, robustness, tune  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
LAWS = ("ait2fc-stfsmc", "ait2fc-stfsmc-smooth", "smc", "pid")
HF = ch.HIGH_FREQUENCY_HZ
FAIL_RMSE_M = 1e-3          # the envelope target's p95 worst-axis RMSE
END_STOP_M = 1e-3           # a true piston position this close to a stroke end: at the end stop
SLOW_M_PER_S = 0.05         # a reference slower than this: the slow parts of a path


def summary(r, rig) -> dict:
    m = metrics.compute(r, rig)
    c = m.chatter
    return {"worst_axis_rmse_m": float(np.max(m.rmse_axis_m)), "rmse_axis_m": m.rmse_axis_m.tolist(),
            "max_ee_error_m": float(m.max_ee_error_m),
            "reversals_per_s": float(max(c["reversals_per_s"])),
            "total_variation_v_per_s": float(max(c["total_variation_v_per_s"])),
            "rms_above_20hz_v": float(max(c["rms_above_20hz_v"])),
            "rms_above_20hz_axis_v": [float(v) for v in c["rms_above_20hz_v"]],
            "longest_saturation_s": float(max(c["longest_saturation_s"])),
            "limit_cycle": bool(any(c["limit_cycle"])), "fault": int(r.fault), "fault_step": int(r.fault_step)}


def with_plant(rig, values: dict):
    return ev.plant_rig(rig, values, "bench_smooth_limits")


def reference_run(path, rig, plant_rig, law, seed, supervised=True):
    """The reference loop (tpmgen.sim.loop's) with the supervisor on or off."""
    from tpmgen.reference.controller import Controller
    from tpmgen.reference.plant import Plant

    t = loop.sample_times(path, rig)
    ref = path.joint_references(rig, t)
    n = ref.shape[0]
    ctrl = Controller(rig, law=law, supervised=supervised)
    plant = Plant(plant_rig, seed=seed, pistons_m=ref[0, :, 0])
    meas, state, volts = np.empty((n, 3, 3)), np.empty((n, 3, 6)), np.empty((n, 3))
    start = time.perf_counter()
    for k in range(n):
        state[k] = plant.state
        meas[k] = plant.measure()
        volts[k] = ctrl.step(ref[k], meas[k])
        if k + 1 < n:
            plant.step(volts[k])
    return loop.Run(path.name, law, "reference", int(seed), t, ref, path.cartesian(t)[0], meas, state, volts,
                    time.perf_counter() - start, {}, ctrl.fault, ctrl.fault_step if ctrl.fault else -1)


# ------------------------------------------------------------------ floor


def _speed_split(r, rig) -> dict:
    """RMS of the command above 20 Hz while the reference is slow (|x_d'| < SLOW_M_PER_S)
    and while it is fast, worst axis, and the share of the time it is slow."""
    v = r.volts - r.volts.mean(axis=0)
    V = np.fft.rfft(v, axis=0)
    V[np.fft.rfftfreq(v.shape[0], rig.control_period_s) <= HF] = 0.0
    hp = np.fft.irfft(V, n=v.shape[0], axis=0)
    slow = np.abs(r.ref[:, :, 1]) < SLOW_M_PER_S
    rms = lambda mask: float(max(np.sqrt(np.mean(hp[mask[:, i], i] ** 2)) if mask[:, i].any() else 0.0
                                 for i in range(3)))
    return {"rms_above_20hz_slow_v": rms(slow), "rms_above_20hz_fast_v": rms(~slow),
            "share_slow": float(slow.mean())}


def _firmware_with_gains(fw, path, rig, law, gains: dict, plant_values: dict, seed: int = 0):
    """The firmware loop with some gains of the rig's changed (a diagnosis, not a tuning)."""
    t = loop.sample_times(path, rig)
    refs = path.joint_references(rig, t)
    g = fw.default_gains()
    for name, value in gains.items():
        setattr(g, name, value)
    pp = fw.plant_params(with_plant(rig, plant_values)) if plant_values else None
    logs = fw.simulate(refs, seed=seed, law=law, gains=g, plant_params=pp)
    c = logs["controller"]
    return loop.Run(path.name, law, "firmware", seed, t, refs, path.cartesian(t)[0], np.asarray(logs["meas"]),
                    np.asarray(logs["state"]), np.asarray(logs["volts"]), 0.0, {}, c.fault,
                    c.fault_step if c.fault else -1)


def part_floor(rig, laws, reference_laws) -> dict:
    fw = Firmware.load("double")
    sq = trajectory.builtin("square")
    off = {"sensors.pressure_noise_std_pa": 0.0}
    quanta = {"sensors.encoder_resolution_m": 1e-10, "sensors.pressure_resolution_pa": 1e-6}
    # (name, plant values, gains changed, backend): the quanta are compiled into the
    # firmware's plant, so those run the reference loop
    variants = [
        ("nominal", {}, {}, "firmware"),
        ("nominal (reference loop)", {}, {}, "reference"),
        ("pressure noise 0", off, {}, "firmware"),
        ("encoder quantum 1e-10 m", {"sensors.encoder_resolution_m": 1e-10}, {}, "reference"),
        ("pressure quantum 1e-6 Pa", {"sensors.pressure_resolution_pa": 1e-6}, {}, "reference"),
        ("all sensor effects off", off | quanta, {}, "reference"),
        ("latency 0", {"plant.latency_s": 0.0}, {}, "firmware"),
        ("all sensor effects off, latency 0", off | quanta | {"plant.latency_s": 0.0}, {}, "reference"),
        ("encoder jitter 0.5 counts (the envelope's edge)", {"sensors.encoder_jitter_counts": 0.5}, {}, "firmware"),
        ("valve dead zone 0 (plant and compensation)", {"valve.dead_zone_v": 0.0}, {"dz_frac": 0.0}, "firmware"),
        ("breakaway preload off (k_st = 0)", {}, {"k_st": 0.0, "k_st_pid": 0.0, "k_st_smc": 0.0}, "firmware"),
        ("dead zone 0, latency 0, pressure noise 0", off | {"valve.dead_zone_v": 0.0, "plant.latency_s": 0.0},
         {"dz_frac": 0.0}, "firmware"),
    ]
    out = {}
    for law in laws:
        rows = {}
        for name, values, gains, backend in variants:
            if backend == "reference" and law not in reference_laws:
                continue
            plant = with_plant(rig, values) if values else rig
            if gains:
                r = _firmware_with_gains(fw, sq, rig, law, gains, values)
            elif backend == "firmware":
                r = loop.run(sq, rig, controller=law, backend="firmware", seed=0, plant_rig=plant, check=False)
            else:
                r = reference_run(sq, rig, plant, law, 0)
            rows[name] = summary(r, rig) | _speed_split(r, rig) | {"values": values, "gains": gains,
                                                                    "backend": backend}
            if name == "nominal":
                nominal_volts = r.volts
            if name == "nominal (reference loop)":
                rows[name]["max_abs_volts_difference_to_firmware_v"] = float(np.max(np.abs(r.volts - nominal_volts)))
            print(f"floor {law} {name}: {rows[name]['worst_axis_rmse_m'] * 1e3:.3f} mm, "
                  f"{rows[name]['reversals_per_s']:.1f} rev/s, {rows[name]['rms_above_20hz_v']:.4f} V "
                  f"(slow {rows[name]['rms_above_20hz_slow_v']:.4f}, fast {rows[name]['rms_above_20hz_fast_v']:.4f})",
                  file=sys.stderr)
        out[law] = rows
    return out


# ------------------------------------------------------------------ gain


def chain_from_gains(gains, law: str, T: float, n: int) -> dict:
    """The surface's impulse responses from the gains alone (tpmgen.sim.gain_noise)."""
    return gain_noise.surface_impulse_responses(gains, law, T, n)


def part_gain(rig, laws, horizon: int = 128, instants: int = 24) -> dict:
    fw = Firmware.load("double")
    sq = trajectory.builtin("square")
    ts = rig.control_period_s
    t = loop.sample_times(sq, rig)
    refs = sq.joint_references(rig, t)
    n = refs.shape[0]
    q = rig.sensors.encoder_resolution_m
    var = {"encoder": q * q / 12.0,
           "P_a": rig.sensors.pressure_noise_std_pa ** 2 + rig.sensors.pressure_resolution_pa ** 2 / 12.0}
    var["P_b"] = var["P_a"]
    delta = {"encoder": 1e-9, "P_a": 1e-2, "P_b": 1e-2}
    channel = {"encoder": 0, "P_a": 1, "P_b": 2}
    out = {}
    for law in laws:
        logs = fw.simulate(refs, seed=0, law=law)
        meas, volts, state = np.asarray(logs["meas"]), np.asarray(logs["volts"]), np.asarray(logs["state"])
        ctrl = fw.controller(law)

        def replay(stop, k0=None, ch_i=None, d=0.0):
            ctrl.reset()
            sig = {"S": [], "u": [], "V": [], "u_fz": [], "u_comp": [], "u_ff": []}
            for k in range(stop):
                m = meas[k].copy()
                if k == k0:
                    m[0, ch_i] += d
                ctrl.step(refs[k], m)
                if k0 is not None and k >= k0:
                    last = ctrl.last
                    for s in sig:
                        sig[s].append(last[s][0])
            return {s: np.array(v) for s, v in sig.items()}

        ctrl.reset()
        vr = np.array([ctrl.step(refs[k], meas[k]) for k in range(n)])
        replay_equal = bool(np.array_equal(vr, volts))
        k0s = np.linspace(100, n - horizon - 1, instants).astype(int)
        parts = ("S", "u", "V", "u_fz", "u_comp", "u_ff")
        resp = {c: {s: [] for s in parts} for c in channel}
        slopes, g_model = [], []
        for k0 in k0s:
            base = replay(k0 + horizon, k0)
            g_model.append(fw.rpa_FG(state[k0, 0, :4], base["u"][0])[1])
            for c, ci in channel.items():
                p = replay(k0 + horizon, k0, ci, delta[c])
                for s in parts:
                    resp[c][s].append((p[s] - base[s]) / delta[c])
                if c == "encoder":
                    dS, du = p["S"][0] - base["S"][0], p["u"][0] - base["u"][0]
                    if dS != 0.0:
                        slopes.append(du / dS)
        chain = chain_from_gains(fw.default_gains(), law, ts, horizon) if law != "pid" else None
        row = {"replay_equals_loop": replay_equal, "instants": k0s.tolist(), "horizon": horizon,
               "variance": var, "sources": {}}
        for c in channel:
            src = {}
            for s in parts:
                h = np.array(resp[c][s])
                above = np.array([gain_noise.power_above(hi, ts) for hi in h])
                total = np.sum(h ** 2, axis=1)
                src[f"{s}_rms_above_20hz"] = float(math.sqrt(var[c] * np.mean(above)))
                src[f"{s}_rms"] = float(math.sqrt(var[c] * np.mean(total)))
            if chain is not None and c != "P_b":
                hc = chain["S_per_encoder" if c == "encoder" else "S_per_pa"]
                src["S_rms_above_20hz_from_gains"] = float(math.sqrt(var[c] * gain_noise.power_above(hc, ts)))
                src["S_rms_from_gains"] = float(math.sqrt(var[c] * np.sum(hc ** 2)))
            row["sources"][c] = src
        v_all = math.sqrt(sum(row["sources"][c]["V_rms_above_20hz"] ** 2 for c in channel))
        row["V_rms_above_20hz_predicted"] = v_all
        row["du_dS_median"] = float(np.median(np.abs(slopes))) if slopes else None
        row["G_median_m_per_s3"] = float(np.median(g_model))
        row["G_range_m_per_s3"] = [float(np.min(g_model)), float(np.max(g_model))]
        if row["du_dS_median"] is not None:
            row["crossover_rad_per_s"] = row["du_dS_median"] * row["G_median_m_per_s3"]
        if chain is not None:
            row["chain_gains"] = chain["gains"]
        out[law] = row
        print(f"gain {law}: replay equal {replay_equal}; V>20 Hz predicted {v_all:.4f} V "
              + ", ".join(f"{c} {row['sources'][c]['V_rms_above_20hz']:.4f}" for c in channel)
              + f"; du/dS {row['du_dS_median']}", file=sys.stderr)
    return out


# ------------------------------------------------------------------ frontier


def part_frontier(rig, laws) -> dict:
    fw = Firmware.load("double")
    sq = trajectory.builtin("square")
    refs = sq.joint_references(rig, loop.sample_times(sq, rig))
    p_ref = sq.cartesian(loop.sample_times(sq, rig))[0]
    out = {}
    for law in laws:
        rec = json.loads((REPO / "bench" / "results" / "tune" / law / "record.json").read_text())
        rows = []
        for trial in rec["trials_detail"]:
            g = fw.default_gains()
            for name, value in trial["gains"].items():
                setattr(g, name, value)
            try:
                logs = fw.simulate(refs, seed=0, law=law, gains=g)
            except Exception as exc:    # noqa: BLE001  a trial whose loop fails: recorded as such
                rows.append({"number": trial["number"], "error": str(exc)})
                continue
            x = np.asarray(logs["meas"])[:, :, 0]
            rmse = np.sqrt(np.mean((refs[:, :, 0] - x) ** 2, axis=0))
            ee = np.linalg.norm(metrics.forward(rig, x) - p_ref, axis=1)
            c = ch.chatter(logs["volts"], rig.control_period_s, rig.valve.voltage_centre_v)
            rows.append({"number": trial["number"], "worst_axis_rmse_m": float(np.max(rmse)),
                         "max_ee_error_m": float(np.nanmax(ee)),
                         "reversals_per_s": float(max(c["reversals_per_s"])),
                         "total_variation_v_per_s": float(max(c["total_variation_v_per_s"])),
                         "rms_above_20hz_v": float(max(c["rms_above_20hz_v"])),
                         "limit_cycle": bool(any(c["limit_cycle"])), "fault": int(logs["controller"].fault),
                         "score": trial.get("value"), "accuracy": trial.get("accuracy")})
        ok = [r for r in rows if "error" not in r and not r["fault"] and not r["limit_cycle"]]
        pareto = []
        for r in sorted(ok, key=lambda r: r["rms_above_20hz_v"]):
            if not pareto or r["worst_axis_rmse_m"] < pareto[-1]["worst_axis_rmse_m"]:
                pareto.append(r)
        best = {}
        for lim_v in (0.03, 0.04, 0.05):
            within = [r for r in ok if r["rms_above_20hz_v"] <= lim_v]
            best[f"rms_above_20hz<={lim_v}"] = min(within, key=lambda r: r["worst_axis_rmse_m"]) if within else None
        for lim_r in (10.0, 15.0, 20.0):
            within = [r for r in ok if r["reversals_per_s"] <= lim_r]
            best[f"reversals<={lim_r}"] = min(within, key=lambda r: r["worst_axis_rmse_m"]) if within else None
        within = [r for r in ok if r["reversals_per_s"] <= 10.0 and r["rms_above_20hz_v"] <= 0.03
                  and r["total_variation_v_per_s"] <= 10.0]
        best["all chatter limits"] = min(within, key=lambda r: r["worst_axis_rmse_m"]) if within else None
        out[law] = {"trials": rows, "pareto_rms_above_20hz": pareto, "best_within": best,
                    "trials_without_fault_or_limit_cycle": len(ok)}
        print(f"frontier {law}: {len(ok)} of {len(rows)} trials clean; pareto "
              + "; ".join(f"{r['rms_above_20hz_v']:.3f} V {r['worst_axis_rmse_m'] * 1e3:.2f} mm" for r in pareto),
              file=sys.stderr)
    return out


# ------------------------------------------------------------------ latency


def part_latency(rig, laws) -> dict:
    fw = Firmware.load("double")
    lat = [round(0.0005 * i, 4) for i in range(21)]
    out = {}
    for law in laws:
        rows = []
        for L in lat:
            plant = with_plant(rig, {"plant.latency_s": L})
            row = {"latency_s": L}
            for name in ("square", "star"):
                r = loop.run(trajectory.builtin(name), rig, controller=law, backend="firmware", seed=0,
                             plant_rig=plant, check=False)
                row[name] = summary(r, rig)
            rows.append(row)
        first_lc = next((r["latency_s"] for r in rows if r["square"]["limit_cycle"] or r["star"]["limit_cycle"]), None)
        first_bad = next((r["latency_s"] for r in rows if any(
            r[n]["limit_cycle"] or r[n]["fault"] or r[n]["longest_saturation_s"] > 0.05 for n in ("square", "star"))),
            None)
        out[law] = {"rows": rows, "first_limit_cycle_latency_s": first_lc, "first_failure_latency_s": first_bad}
        print(f"latency {law}: first limit cycle at {first_lc}, first failure at {first_bad}", file=sys.stderr)
        if law in LOOP_GAINS:
            out[law]["gain_scale"] = _gain_scale(fw, rig, law)
    return out


# The gains that set an AIT2FC law's small-signal slope du/dS (eq 38's output scale, eq 47's
# switching bound and eq 48's M2): scaled together by f, the crossover G du/dS scales by f.
LOOP_GAINS = {"ait2fc-stfsmc": ("g_u", "rho_max", "M2"), "ait2fc-stfsmc-smooth": ("g_u_sm", "rho_max_sm", "M2_sm")}
SCALES = (1.0, 0.8, 0.65, 0.5, 0.4, 0.3)


def _gain_scale(fw, rig, law) -> list:
    """The law's loop gains scaled by f at 5 and 7.5 ms of latency, square and star: the
    accuracy a lower crossover leaves, and where the limit cycle stops."""
    base = fw.default_gains()
    rows = []
    for f in SCALES:
        gains = {name: getattr(base, name) * f for name in LOOP_GAINS[law]}
        for L in (0.005, 0.0075):
            row = {"scale": f, "latency_s": L, "gains": gains}
            for name in ("square", "star"):
                r = _firmware_with_gains(fw, trajectory.builtin(name), rig, law, gains, {"plant.latency_s": L})
                row[name] = summary(r, rig)
            rows.append(row)
            print(f"latency {law} scale {f} at {L * 1e3} ms: " + ", ".join(
                f"{n} {row[n]['worst_axis_rmse_m'] * 1e3:.3f} mm lc {row[n]['limit_cycle']} "
                f"hf {row[n]['rms_above_20hz_v']:.3f} rev {row[n]['reversals_per_s']:.1f}" for n in ("square", "star")),
                file=sys.stderr)
    return rows


# ------------------------------------------------------------------ envelope


def _what_happened(r, rig, fault_step: int) -> dict:
    """Classification of one run: the true positions at a stroke end, saturation, a limit
    cycle and the tracking before the fault (or over the run)."""
    stroke = rig.geometry.stroke_m
    x_true = r.state[:, :, 0]
    stop = fault_step if fault_step > 0 else len(r.t)
    at_end = bool(np.any((x_true[:stop] < END_STOP_M) | (x_true[:stop] > stroke - END_STOP_M)))
    volts = r.volts[:stop]
    c = ch.chatter(volts, rig.control_period_s, rig.valve.voltage_centre_v) if stop > 400 else None
    e = r.ref[:stop, :, 0] - r.meas[:stop, :, 0]
    return {"end_stop_before": at_end,
            "limit_cycle_before": bool(any(c["limit_cycle"])) if c else None,
            "longest_saturation_before_s": float(max(c["longest_saturation_s"])) if c else None,
            "rms_above_20hz_before_v": float(max(c["rms_above_20hz_v"])) if c else None,
            "worst_axis_rmse_before_m": float(np.max(np.sqrt(np.mean(e ** 2, axis=0)))) if stop > 1 else None,
            "abs_error_at_stop_m": float(np.max(np.abs(e[-1]))) if stop > 1 else None}


def part_envelope(rig, laws, draws: int, seed: int, reference_laws) -> dict:
    from tpmgen.symbolic.supervisor import FAULT_NAMES

    sq = trajectory.builtin("square")
    env = ev.load(None, rig)
    ts = rig.control_period_s
    out = {}
    for law in laws:
        sweep = robustness.sweep_envelope(rig, sq, env, runs=draws, jobs=1, seed=seed, controller=law)
        nominal = summary(loop.run(sq, rig, controller=law, backend="firmware", seed=0), rig)
        # a loop is healthy when it tracks within the target or within twice its own nominal RMSE
        healthy_rmse = max(FAIL_RMSE_M, 2.0 * nominal["worst_axis_rmse_m"])
        rows = []
        for d in sweep["draws"]:
            lc = bool(any(d["chatter"]["limit_cycle"]))
            failing = bool(d["fault"]) or lc or d["worst_axis_rmse_m"] > FAIL_RMSE_M
            row = {"index": d["index"], "params": d["params"], "noise_seed": d["noise_seed"],
                   "worst_axis_rmse_m": d["worst_axis_rmse_m"], "limit_cycle": lc,
                   "fault": FAULT_NAMES.get(d["fault"], str(d["fault"])) if d["fault"] else None,
                   "fault_time_s": d["fault_step"] * ts if d["fault"] else None,
                   "chatter_ok": d["chatter_ok"], "failing": failing,
                   "within_tune_limits": bool(not lc and all(max(d["chatter"][k]) <= v
                                                             for k, v in tune.CHATTER_LIMITS.items()))}
            if failing:
                plant = ev.plant_rig(rig, d["params"], env.source)
                fwr = loop.run(sq, rig, controller=law, backend="firmware", seed=d["noise_seed"], plant_rig=plant,
                               check=False)
                row["firmware"] = _what_happened(fwr, rig, fwr.fault_step)
            if d["fault"] and law not in reference_laws:
                row["class"] = "trip (law alone not run)"
            elif d["fault"]:
                # the same plant and noise, the law without its supervisor (reference loop)
                alone = reference_run(sq, rig, plant, law, d["noise_seed"], supervised=False)
                s = summary(alone, rig)
                row["law_alone"] = {k: s[k] for k in ("worst_axis_rmse_m", "max_ee_error_m", "reversals_per_s",
                                                      "rms_above_20hz_v", "longest_saturation_s", "limit_cycle")}
                row["law_alone"] |= _what_happened(alone, rig, -1)
                k = fwr.fault_step
                row["law_alone"]["differs_from_firmware_before_fault_v"] = float(
                    np.max(np.abs(alone.volts[:k] - fwr.volts[:k]))) if k > 0 else 0.0
                healthy = (not s["limit_cycle"] and s["worst_axis_rmse_m"] <= healthy_rmse
                           and s["longest_saturation_s"] <= 0.05 and not row["law_alone"]["end_stop_before"])
                row["class"] = ("trip, law alone healthy (false trip)" if healthy
                                else "trip, law alone fails too")
            elif failing:
                if lc:
                    row["class"] = "limit cycle (no trip)"
                else:
                    row["class"] = "RMSE over 1 mm (no trip, no limit cycle)"
            if failing:
                alone_txt = (f"alone {row['law_alone']['worst_axis_rmse_m'] * 1e3:.3f} mm lc "
                             f"{row['law_alone']['limit_cycle']}" if "law_alone" in row else "")
                print(f"envelope {law} draw {d['index']}: {row['class']}; fault {row['fault']} at "
                      f"{row['fault_time_s']}; {alone_txt}; "
                      f"latency {d['params']['plant.latency_s'] * 1e3:.2f} ms wn "
                      f"{d['params']['valve.natural_frequency_hz']:.0f} Hz", file=sys.stderr)
            rows.append(row)
        out[law] = {"p95_worst_axis_rmse_m": sweep["p95_worst_axis_rmse_m"], "draws": rows,
                    "classes": {c: sum(1 for r in rows if r.get("class") == c) for c in sorted(
                        {r["class"] for r in rows if "class" in r})}}
        healthy_trips = [r for r in rows if r.get("class", "").endswith("(false trip)")]
        out[law]["healthy_rmse_m"] = healthy_rmse
        # p95 if no false trip had latched: the law-alone RMSE in its place
        if rows:
            worst = [r["law_alone"]["worst_axis_rmse_m"] if r in healthy_trips else r["worst_axis_rmse_m"]
                     for r in rows]
            out[law]["p95_worst_axis_rmse_without_false_trips_m"] = float(np.percentile(worst, 95))
            out[law]["p95_worst_axis_rmse_law_alone_m"] = float(np.percentile(
                [r["law_alone"]["worst_axis_rmse_m"] if "law_alone" in r else r["worst_axis_rmse_m"] for r in rows],
                95))
    return out


# ------------------------------------------------------------------ deadzone

BLEND_GAIN = {"ait2fc-stfsmc": "u_blend", "ait2fc-stfsmc-smooth": "u_blend_sm", "smc": "u_blend_smc",
              "pid": "u_blend_pid"}


def part_deadzone(rig, laws) -> dict:
    """The valve overlap's share: its inversion off with the overlap kept, the inversion's
    blend widened, and a zero-lap valve (square, twin, firmware)."""
    fw = Firmware.load("double")
    sq = trajectory.builtin("square")
    out = {}
    for law in laws:
        base = fw.default_gains()
        b = getattr(base, BLEND_GAIN[law])
        variants = [("nominal", {}, {}),
                    ("inversion off (dz_frac = 0), overlap kept", {"dz_frac": 0.0}, {}),
                    ("inversion's blend x 2", {BLEND_GAIN[law]: 2 * b}, {}),
                    ("inversion's blend x 4", {BLEND_GAIN[law]: 4 * b}, {}),
                    ("zero-lap valve (overlap 0, inversion off)", {"dz_frac": 0.0}, {"valve.dead_zone_v": 0.0})]
        rows = {}
        for name, gains, plant in variants:
            r = _firmware_with_gains(fw, sq, rig, law, gains, plant)
            rows[name] = summary(r, rig) | _speed_split(r, rig) | {"gains": gains, "values": plant}
            print(f"deadzone {law} {name}: {rows[name]['worst_axis_rmse_m'] * 1e3:.3f} mm, "
                  f"{rows[name]['reversals_per_s']:.1f} rev/s, {rows[name]['rms_above_20hz_v']:.4f} V", file=sys.stderr)
        out[law] = rows
    return out


# ------------------------------------------------------------------ report


def _mm(x) -> str:
    return f"{x * 1e3:.3f}"


def write_report(out: Path) -> str:
    """The tables of docs/controller.md ("The limits") from DIR/<part>.json."""
    lines = []
    load = lambda name: json.loads((out / f"{name}.json").read_text())["laws"] if (out / f"{name}.json").exists() else None
    floor, gain, frontier, latency, envelope = (load(n) for n in ("floor", "gain", "frontier", "latency", "envelope"))
    if floor:
        lines += ["## Chatter floor: the square on the twin, one effect switched off at a time", "",
                  "| law | variant | worst-axis RMSE mm | reversals /s | TV V/s | RMS > 20 Hz V (slow / fast parts) |",
                  "|---|---|---|---|---|---|"]
        for law, rows in floor.items():
            for name, r in rows.items():
                lines.append(f"| {law} | {name} | {_mm(r['worst_axis_rmse_m'])} | {r['reversals_per_s']:.1f} | "
                             f"{r['total_variation_v_per_s']:.1f} | {r['rms_above_20hz_v']:.4f} "
                             f"({r['rms_above_20hz_slow_v']:.4f} / {r['rms_above_20hz_fast_v']:.4f})"
                             f"{', limit cycle' if r['limit_cycle'] else ''}{', fault' if r['fault'] else ''} |")
        lines.append("")
    dz = load("deadzone")
    if dz:
        lines += ["## The valve overlap: square on the twin", "",
                  "| law | variant | worst-axis RMSE mm | reversals /s | TV V/s | RMS > 20 Hz V (slow / fast parts) |",
                  "|---|---|---|---|---|---|"]
        for law, rows in dz.items():
            for name, r in rows.items():
                lines.append(f"| {law} | {name} | {_mm(r['worst_axis_rmse_m'])} | {r['reversals_per_s']:.1f} | "
                             f"{r['total_variation_v_per_s']:.1f} | {r['rms_above_20hz_v']:.4f} "
                             f"({r['rms_above_20hz_slow_v']:.4f} / {r['rms_above_20hz_fast_v']:.4f})"
                             f"{', limit cycle' if r['limit_cycle'] else ''}{', fault' if r['fault'] else ''} |")
        lines.append("")
    if gain:
        lines += ["## Linear noise-to-command gain (replay of the controller on its nominal square)", "",
                  "| law | du/dS s^2/m | G m/s^3 (median, range) | crossover G du/dS rad/s | S RMS > 20 Hz from "
                  "encoder / P_a, m/s^2 (from the gains) | V RMS > 20 Hz from encoder / P_a / P_b, V | "
                  "predicted V RMS > 20 Hz, V |", "|---|---|---|---|---|---|---|"]
        for law, r in gain.items():
            src = r["sources"]
            fg = lambda c: (f" ({src[c]['S_rms_above_20hz_from_gains']:.4f})"
                            if "S_rms_above_20hz_from_gains" in src[c] else "")
            lines.append(f"| {law} | {r['du_dS_median']:.4f} | {r['G_median_m_per_s3']:.0f} ({r['G_range_m_per_s3'][0]:.0f}-"
                         f"{r['G_range_m_per_s3'][1]:.0f}) | {r.get('crossover_rad_per_s', float('nan')):.0f} | "
                         f"{src['encoder']['S_rms_above_20hz']:.4f}{fg('encoder')} / {src['P_a']['S_rms_above_20hz']:.4f}"
                         f"{fg('P_a')} | {src['encoder']['V_rms_above_20hz']:.4f} / {src['P_a']['V_rms_above_20hz']:.4f} / "
                         f"{src['P_b']['V_rms_above_20hz']:.4f} | {r['V_rms_above_20hz_predicted']:.4f} |")
        lines.append("")
    if frontier:
        lines += ["## Frontier: every recorded tuning trial on the nominal square", "",
                  "| law | trials without fault or limit cycle | Pareto front (RMS > 20 Hz V: worst-axis RMSE mm) | "
                  "best RMSE with RMS > 20 Hz <= 0.03 V | with reversals <= 10 /s | with every limit |",
                  "|---|---|---|---|---|---|"]
        for law, r in frontier.items():
            front = "; ".join(f"{p['rms_above_20hz_v']:.3f}: {_mm(p['worst_axis_rmse_m'])}" for p in r["pareto_rms_above_20hz"])
            b = r["best_within"]
            cell = lambda x: (f"{_mm(x['worst_axis_rmse_m'])} (trial {x['number']}, {x['reversals_per_s']:.1f} /s, "
                              f"{x['rms_above_20hz_v']:.3f} V)" if x else "none")
            lines.append(f"| {law} | {r['trials_without_fault_or_limit_cycle']} of {len(r['trials'])} | {front} | "
                         f"{cell(b['rms_above_20hz<=0.03'])} | {cell(b['reversals<=10.0'])} | {cell(b['all chatter limits'])} |")
        lines.append("")
    if latency:
        lines += ["## Latency sweep (nominal twin, square and star)", "",
                  "| law | first latency with a limit cycle | first latency with a limit cycle, fault or saturation run > 50 ms "
                  "| RMSE square / star at 0, 5, 7.5 ms, mm |", "|---|---|---|---|"]
        for law, r in latency.items():
            at = {row["latency_s"]: row for row in r["rows"]}
            cells = ", ".join(f"{_mm(at[L]['square']['worst_axis_rmse_m'])} / {_mm(at[L]['star']['worst_axis_rmse_m'])}"
                              for L in (0.0, 0.005, 0.0075))
            ms = lambda x: f"{x * 1e3:.1f} ms" if x is not None else "none up to 10 ms"
            lines.append(f"| {law} | {ms(r['first_limit_cycle_latency_s'])} | {ms(r['first_failure_latency_s'])} | {cells} |")
        lines.append("")
        for law, r in latency.items():
            if "gain_scale" not in r:
                continue
            lines += [f"{law}, loop gains ({', '.join(LOOP_GAINS[law])}) x f:", "",
                      "| f | latency ms | square RMSE mm, rev /s, RMS > 20 Hz V | star RMSE mm, rev /s, RMS > 20 Hz V |",
                      "|---|---|---|---|"]
            for row in r["gain_scale"]:
                c = lambda x: (f"{_mm(x['worst_axis_rmse_m'])}, {x['reversals_per_s']:.1f}, {x['rms_above_20hz_v']:.3f}"
                               f"{', limit cycle' if x['limit_cycle'] else ''}")
                lines.append(f"| {row['scale']} | {row['latency_s'] * 1e3:.1f} | {c(row['square'])} | {c(row['star'])} |")
            lines.append("")
    if envelope:
        lines += ["## Envelope draws that fail (square, held-out draws)", "",
                  "| law | p95 worst-axis RMSE mm | classes | p95 with the false trips' law-alone RMSE | p95 law alone |",
                  "|---|---|---|---|---|"]
        for law, r in envelope.items():
            cls = "; ".join(f"{k}: {v}" for k, v in r["classes"].items())
            lines.append(f"| {law} | {_mm(r['p95_worst_axis_rmse_m'])} | {cls} | "
                         f"{_mm(r['p95_worst_axis_rmse_without_false_trips_m'])} | {_mm(r['p95_worst_axis_rmse_law_alone_m'])} |")
        # which parameters the RMSE of the draws without a fault follows (Spearman's rank correlation)
        keys = sorted(next(iter(envelope.values()))["draws"][0]["params"])
        lines += ["", "Rank correlation (Spearman) of the worst-axis RMSE with each drawn parameter, over the draws "
                  "without a latched fault:", "",
                  "| law | " + " | ".join(k.split(".")[1] for k in keys) + " |", "|---|" + "---|" * len(keys)]
        rank = lambda v: np.argsort(np.argsort(np.asarray(v)))
        for law, r in envelope.items():
            ok = [d for d in r["draws"] if not d["fault"]]
            y = rank([d["worst_axis_rmse_m"] for d in ok])
            cells = [f"{np.corrcoef(rank([d['params'][k] for d in ok]), y)[0, 1]:+.2f}" for k in keys]
            lines.append(f"| {law} | " + " | ".join(cells) + " |")
        lines += ["", "| law | draw | class | fault at s | latency ms | valve Hz / damping | mass kg | static N | "
                  "dead zone V | noise Pa | jitter counts | RMSE mm (law alone) |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for law, r in envelope.items():
            for d in r["draws"]:
                if "class" not in d:
                    continue
                p = d["params"]
                alone = f" ({_mm(d['law_alone']['worst_axis_rmse_m'])})" if "law_alone" in d else ""
                fault = f"{d['fault']} {d['fault_time_s']:.3f}" if d["fault"] else ""
                lines.append(f"| {law} | {d['index']} | {d['class']} | {fault} | {p['plant.latency_s'] * 1e3:.2f} | "
                             f"{p['valve.natural_frequency_hz']:.0f} / {p['valve.damping_ratio']:.2f} | "
                             f"{p['pneumatics.moving_mass_kg']:.2f} | {p['pneumatics.static_friction_n']:.1f} | "
                             f"{p['valve.dead_zone_v']:.2f} | {p['sensors.pressure_noise_std_pa']:.0f} | "
                             f"{p['sensors.encoder_jitter_counts']:.2f} | {_mm(d['worst_axis_rmse_m'])}{alone} |")
        lines.append("")
    text = "\n".join(lines)
    (out / "smooth_limits.md").write_text(text, encoding="utf-8")
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", default=["floor", "gain", "frontier", "latency", "envelope", "deadzone",
                                                   "report"])
    ap.add_argument("--laws", nargs="+", default=list(LAWS))
    ap.add_argument("--draws", type=int, default=40)
    ap.add_argument("--reference-laws", nargs="*", default=["ait2fc-stfsmc", "ait2fc-stfsmc-smooth"],
                    help="laws whose runs that need the reference loop (the floor's quanta, the envelope's law "
                         "without its supervisor) are run; the reference loop is ~200x slower than the firmware's")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rig = config.load_rig()
    for part in args.parts:
        t0 = time.perf_counter()
        if part == "floor":
            data = part_floor(rig, args.laws, args.reference_laws)
        elif part == "gain":
            data = part_gain(rig, args.laws)
        elif part == "frontier":
            data = part_frontier(rig, args.laws)
        elif part == "latency":
            data = part_latency(rig, args.laws)
        elif part == "envelope":
            data = part_envelope(rig, args.laws, args.draws, args.seed, args.reference_laws)
        elif part == "deadzone":
            data = part_deadzone(rig, args.laws)
        elif part == "report":
            print(write_report(out))
            continue
        else:
            ap.error(f"--parts: unknown part {part!r}")
        record = {"part": part, "command": " ".join(["bench/bench_smooth_limits.py", *(argv or sys.argv[1:])]),
                  "rig_hash": rig.hash, "machine": machine_info(), "wall_s": time.perf_counter() - t0,
                  "utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()), "laws": data}
        (out / f"{part}.json").write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
        print(f"{part}: {record['wall_s']:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
