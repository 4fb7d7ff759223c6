"""Why a fault-free run latches: the signal, its bound and the plant at the latching sample.

Runs the firmware closed loop (tpm_sim_run, double) of the square (and the star) for every law
on a rig (--rig, default the shipped one) and on N draws of the shipped robustness envelope
(seed 0, the draws of `tpmgen robustness --envelope`), optionally with a payload or a sample
jitter on the simulated plant only. For each latched SENSOR_FROZEN it prints, over the samples
the breakaway count counted, the measured net pressure force against the supervisor's bound,
the plant's true speed and its breakaway force F_S (the friction map at the true pressures,
the draw's friction) and the gravity force the slider holds; for PRESSURE_INCONSISTENT the
one-sample residual against its bound, the speed and the residual the same loop would have had
without the sampling-time jitter (the true positions at the nominal instants).

    .venv/bin/python bench/diagnose_false_trips.py --rig bench/rigs/twin-every-effect.toml --draws 4
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", default=None)
    ap.add_argument("--draws", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--laws", nargs="*", default=None)
    ap.add_argument("--payload-kg", type=float, default=None, help="the simulated plant's payload")
    ap.add_argument("--sample-jitter-s", type=float, default=None, help="the simulated plant's sample jitter")
    ap.add_argument("--paths", nargs="*", default=["square", "star"])
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    from dataclasses import replace

    from tpmgen import config
    from tpmgen.controller_config import LAWS
    from tpmgen.firmware import Firmware, generated_dir_for
    from tpmgen.sim import envelope as ev
    from tpmgen.sim.faults import _path_references
    from tpmgen.symbolic import supervisor as ss
    from tpmgen.reference.supervisor import Supervisor

    rig = config.load_rig(a.rig)
    fw = Firmware.load("double", source_dir=generated_dir_for(rig) / "double")
    sup = Supervisor(rig)
    L = sup.lim
    T = rig.control_period_s
    laws = a.laws or list(LAWS)
    env = ev.load(None, rig)
    draws = [ev.draw(env, rig, s) for s in ev.streams(a.seed, a.draws)]

    def sim_rig(values):
        r = ev.plant_rig(rig, values, env.source) if values else rig
        if a.payload_kg is not None:
            r = replace(r, payload=replace(r.payload, mass_kg=a.payload_kg))
        if a.sample_jitter_s is not None:
            r = replace(r, sensors=replace(r.sensors, sample_jitter_s=a.sample_jitter_s))
        return r

    rows = []
    for law in laws:
        cases = [("nominal", p, None, 0) for p in a.paths]
        cases += [(f"envelope/{i}", "square", d, i) for i, d in enumerate(draws)]
        for run, path, d, i in cases:
            _, refs = _path_references(rig, path)
            values, seed = (d if d is not None else ({}, 0))
            prig = sim_rig(values)
            logs = fw.simulate(refs, seed=seed, law=law, plant_params=fw.plant_params(prig))
            ctrl = logs["controller"]
            fault = ss.FAULT_NAMES[ctrl.fault]
            row = {"law": law, "run": run, "path": path, "fault": fault, "params": values}
            rows.append(row)
            if not ctrl.fault:
                continue
            k, ax = ctrl.fault_step, ctrl.fault_actuator
            meas, state = np.asarray(logs["meas"]), np.asarray(logs["state"])
            pn = prig.pneumatics
            fac = prig.friction.axis_factor[ax] if len(prig.friction.axis_factor) > 1 else prig.friction.axis_factor[0]
            kseal = prig.friction.seal_load_n_per_pa
            kseal = kseal[ax] if len(kseal) > 1 else kseal[0]
            A = rig.piston_area_m2
            row.update({"actuator": ax, "t_s": k * T, "step": k})
            head = (f"{law:21s} {run:11s} {path:6s} {fault:31s} axis {'ABC'[ax]} t {k * T:6.3f} s "
                    f"lat {values.get('plant.latency_s', rig.plant.latency_s) * 1e3:4.1f} ms")
            if fault == "TPM_FAULT_SENSOR_FROZEN":
                # The samples since the encoder last changed.
                x = meas[:, ax, 0]
                k0 = k
                while k0 > 0 and x[k0] == x[k0 - 1]:
                    k0 -= 1
                seg = range(max(k0, k - 40), k + 1)
                fp = A * (meas[seg, ax, 1] - meas[seg, ax, 2])
                fp_true = A * (state[seg, ax, 2] - state[seg, ax, 3])
                gauge = state[seg, ax, 2] + state[seg, ax, 3] - 2 * pn.exhaust_pressure_pa
                fs = fac * pn.static_friction_n + kseal * gauge
                vt = state[seg, ax, 1]
                over = np.abs(fp) > L["FROZEN_FORCE"]
                row.update({"still_from_step": k0, "force_meas_n": fp.tolist(), "force_true_n": fp_true.tolist(),
                            "breakaway_true_n": fs.tolist(), "v_true_m_s": vt.tolist(),
                            "frozen_force_n": L["FROZEN_FORCE"], "counted": over.tolist()})
                print(head + f" | encoder still {k - k0} samples; |F_p| > {L['FROZEN_FORCE']:.1f} N at "
                      f"{int(over.sum())}: F_p meas {np.abs(fp[over]).min() if over.any() else 0:.1f}-"
                      f"{np.abs(fp).max():.1f} N, true {np.abs(fp_true).max():.1f} N, F_S true "
                      f"{fs.min():.1f}-{fs.max():.1f} N, |v| true max {np.abs(vt).max() * 1e3:.3f} mm/s", flush=True)
            elif fault == "TPM_FAULT_PRESSURE_INCONSISTENT":
                x = meas[:, ax, 0]
                v = (x[k] - x[k - 1]) / T
                acc = (x[k] - 2 * x[k - 1] + x[k - 2]) / T**2
                ap_ = A * (meas[k - 1, ax, 1] - meas[k - 1, ax, 2]) / pn.moving_mass_kg
                xt = state[:, ax, 0]
                acc_t = (xt[k] - 2 * xt[k - 1] + xt[k - 2]) / T**2
                _, _, _, _, r_next, r_inst, r_bound = (np.asarray(o)[0] for o in sup._motion(
                    np.array([x[k]]), np.array([x[k - 1]]), np.array([(x[k - 1] - x[k - 2]) / T]),
                    meas[k:k + 1, ax, 1], meas[k:k + 1, ax, 2], np.zeros(1),
                    meas[k - 1:k, ax, 1], meas[k - 1:k, ax, 2]))
                row.update({"v_m_s": v, "r_inst": float(r_inst), "r_bound": float(r_bound),
                            "a_meas": acc, "a_true_nominal_instants": acc_t, "a_force_prev": ap_})
                print(head + f" | r = {r_inst:+.1f} vs bound {r_bound:.1f} m/s^2 at v {v:+.3f} m/s; a meas {acc:+.1f}, "
                      f"a of the true positions {acc_t:+.1f}, A dP/M {ap_:+.1f} m/s^2", flush=True)
            else:
                print(head, flush=True)
    for law in laws:
        mine = [r for r in rows if r["law"] == law]
        print(f"{law}: {sum(1 for r in mine if r['fault'] != 'TPM_FAULT_NONE')} of {len(mine)} runs latched")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"command": " ".join(sys.argv), "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
