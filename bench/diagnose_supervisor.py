"""Which supervisor check trips in which fault-free run, and what the run did before it.

Runs the firmware closed loop (tpm_sim_run, double) of the square (and the star) for every
law on the nominal twin and on N draws of the shipped robustness envelope (seed 0, the draws
of `tpmgen robustness --envelope`), and reports per latched fault: the check, the actuator,
the time, the draw's latency, valve bandwidth and dead zone, and what the slide did in the
0.5 s before (largest speed, nearest approach to an end, the reversals of the command: a
limit cycle shows as a fast, large oscillation). Also the longest run of an unchanged
encoder reading while the reference moves, and of an unchanged pressure reading, over the
fault-free samples (the margins of the stale-sensor checks).

    .venv/bin/python bench/diagnose_supervisor.py --draws 40 --json bench/results/false-trips/diagnosis.json
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def runs_of(cond: np.ndarray) -> np.ndarray:
    """Per column, the longest run of True."""
    best = np.zeros(cond.shape[1], dtype=int)
    cur = np.zeros(cond.shape[1], dtype=int)
    for row in cond:
        cur = np.where(row, cur + 1, 0)
        best = np.maximum(best, cur)
    return best


def analyse(rig, refs, logs, fault, fault_step, T, v_move):
    meas, state, volts = np.asarray(logs["meas"]), np.asarray(logs["state"]), np.asarray(logs["volts"])
    end = fault_step if fault else meas.shape[0]
    x = meas[:end, :, 0]
    still = np.zeros_like(x, dtype=bool)
    still[1:] = x[1:] == x[:-1]
    moving_ref = np.abs(refs[:end, :, 1]) > v_move
    out = {"enc_still_moving_ref_max_samples": runs_of(still & moving_ref).tolist(),
           "enc_still_max_samples": runs_of(still).tolist()}
    for j, name in ((1, "pa"), (2, "pb")):
        p = meas[:end, :, j]
        same = np.zeros_like(p, dtype=bool)
        same[1:] = p[1:] == p[:-1]
        out[f"{name}_same_max_samples"] = runs_of(same).tolist()
    if fault:
        k0 = max(0, fault_step - int(0.5 / T))
        xs, vs = state[k0:fault_step + 1, :, 0], state[k0:fault_step + 1, :, 1]
        stroke = rig.geometry.stroke_m
        dv = np.diff(volts[k0:fault_step + 1] - rig.valve.voltage_centre_v, axis=0)
        rev = np.sum(np.diff(np.sign(dv), axis=0) != 0, axis=0)
        out.update({"max_speed_m_s_before": float(np.max(np.abs(vs))),
                    "min_end_distance_m_before": float(np.min(np.minimum(xs, stroke - xs))),
                    "max_tracking_error_m_before": float(np.max(np.abs(refs[k0:fault_step + 1, :, 0] - xs))),
                    "volts_p2p_before": float(np.max(np.ptp(volts[k0:fault_step], axis=0))),
                    "reversals_per_s_before": float(np.max(rev) / 0.5)})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--laws", nargs="*", default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    from tpmgen import config
    from tpmgen.controller_config import LAWS
    from tpmgen.firmware import Firmware, generated_dir_for
    from tpmgen.sim import envelope as ev
    from tpmgen.sim.faults import _path_references
    from tpmgen.symbolic.supervisor import FAULT_NAMES

    rig = config.load_rig(None) if hasattr(config, "load_rig") else config.load(None)
    fw = Firmware.load("double", source_dir=generated_dir_for(rig) / "double")
    T = rig.control_period_s
    laws = a.laws or list(LAWS)
    env = ev.load(None, rig)
    draws = [ev.draw(env, rig, s) for s in ev.streams(a.seed, a.draws)]
    rows = []
    for law in laws:
        cases = [("nominal", path, None, 0) for path in ("square", "star")]
        cases += [(f"envelope/{i}", "square", d, i) for i, d in enumerate(draws)]
        for run, path, d, i in cases:
            _, refs = _path_references(rig, path)
            if d is None:
                logs = fw.simulate(refs, seed=0, law=law)
                values = {}
            else:
                values, noise_seed = d
                logs = fw.simulate(refs, seed=noise_seed, law=law,
                                   plant_params=fw.plant_params(ev.plant_rig(rig, values, env.source)))
            ctrl = logs["controller"]
            row = {"law": law, "run": run, "path": path, "fault": FAULT_NAMES[ctrl.fault],
                   "actuator": ctrl.fault_actuator if ctrl.fault else None,
                   "t_s": ctrl.fault_step * T if ctrl.fault else None,
                   "latency_s": values.get("plant.latency_s"), "valve_hz": values.get("valve.natural_frequency_hz"),
                   "dead_zone_v": values.get("valve.dead_zone_v"), "noise_pa": values.get("sensors.pressure_noise_std_pa"),
                   "jitter": values.get("sensors.encoder_jitter_counts"), "params": values}
            row.update(analyse(rig, refs, logs, ctrl.fault, ctrl.fault_step, T, 0.02))
            rows.append(row)
            if ctrl.fault:
                print(f"{law:22s} {run:12s} {row['fault']:32s} act {row['actuator']} t {row['t_s']:.3f} s "
                      f"lat {values.get('plant.latency_s', 0) * 1e3:4.1f} ms fn {values.get('valve.natural_frequency_hz', 0):5.1f} Hz "
                      f"dz {values.get('valve.dead_zone_v', 0):.2f} V | v_max {row['max_speed_m_s_before']:.2f} "
                      f"d_end {row['min_end_distance_m_before'] * 1e3:5.1f} mm e {row['max_tracking_error_m_before'] * 1e3:5.1f} mm "
                      f"Vp2p {row['volts_p2p_before']:.2f} rev {row['reversals_per_s_before']:.0f}/s", flush=True)
    for law in laws:
        mine = [r for r in rows if r["law"] == law]
        print(f"{law}: {sum(1 for r in mine if r['t_s'] is not None)} of {len(mine)} runs latched; "
              f"longest still encoder under a moving reference {max(max(r['enc_still_moving_ref_max_samples']) for r in mine)} samples; "
              f"longest identical pressure {max(max(r['pa_same_max_samples'] + r['pb_same_max_samples']) for r in mine)} samples")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"command": " ".join(sys.argv), "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
