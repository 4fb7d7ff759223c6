"""The volume check's margin (docs/safety.md, "The volume check"): how close the fault-free runs
come to its bound, and when the frozen encoder passes it.

The campaign's fault-free runs (tpmgen.sim.faults.false_trips: square and star with each law,
N parameter draws and N draws of the shipped envelope) and the frozen-encoder scenario run in
the firmware's closed loop; each is replayed through the reference controller (its volts are
checked equal to the firmware's until a fault) with the volume check observed: per sample,
while the encoder is unchanged, the ratio of the low-passed one-sided deviation to its bound,
(the check latches above 1), and how many actuator-samples the
check judged (the encoder unchanged and the command's range of one sign: elsewhere its
deviation is 0). ``--tau`` replays with another
low-pass time constant (the firmware's run is the shipped one; a fault-free run's samples do not
depend on the check, the frozen encoder's only until the firmware latches).

    nice -n 10 .venv/bin/python bench/supervisor_volume_margin.py --draws 8 --json bench/results/volume-check/margin.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def logged_run(fw, rig, law, refs, injection=None, k0=0, plant_rig=None, seed=0):
    from tpmgen.sim import faults as fl

    n = refs.shape[0]
    metas, rfs, volts = np.empty((n, 3, 3)), np.empty((n, 3, 4)), np.empty((n, 3))

    def log(k, meas, ref, v, ctrl):
        metas[k], rfs[k], volts[k] = meas, ref, v

    logs = fl.run_loop(fw, rig, law, refs, injection, k0, plant_rig=plant_rig, seed=seed, on_step=log)
    return metas, rfs, volts, logs["first_fault_k"]


def ratios(rig, law, metas, rfs, volts, fw_fault_k, check_volts=True):
    """Per sample the volume check's ratio (max over the actuators; -inf where the encoder
    changed or the check did not run)."""
    from tpmgen.reference.controller import Controller
    ctrl = Controller(rig, law=law)
    sup = ctrl.supervisor
    flow = sup._flow
    seen = {}

    def flow_obs(*a):
        out = flow(*a)
        seen["out"] = [np.asarray(o, dtype=float) for o in out]
        seen["still"] = np.asarray(a[0]) == np.asarray(a[1])
        seen["one_signed"] = (np.asarray(a[7]) < 0.0) | (np.asarray(a[6]) > 0.0)
        return out

    sup._flow = flow_obs
    n = metas.shape[0]
    ratio = np.full((n, 3), -np.inf)
    active = 0
    for k in range(n):
        seen.clear()
        v = np.asarray(ctrl.step(rfs[k], metas[k]), dtype=float)
        if check_volts and (fw_fault_k < 0 or k < fw_fault_k):
            assert np.array_equal(v, volts[k]), f"the reference left the firmware at step {k}"
        if "out" in seen:
            _, _, _, vol, bound = seen["out"]
            ratio[k] = np.where(seen["still"], vol / bound, -np.inf)
            active += int(np.sum(seen["still"] & seen["one_signed"]))
        if ctrl.fault:
            break
    return np.max(ratio, axis=1), active


def _summary(ratio_active) -> dict:
    ratio, active = ratio_active
    return {"max_ratio": float(np.max(ratio)), "judged_still_samples": int(active)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--tau", type=float, default=None, help="replay with this low-pass time constant (s)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    from tpmgen.config import load_rig
    from tpmgen.controller_config import LAWS
    from tpmgen.firmware import Firmware, generated_dir_for
    from tpmgen.sim import envelope as ev
    from tpmgen.sim import faults as fl
    from tpmgen.sim import robustness
    from tpmgen.symbolic import supervisor_flow as sf

    rig = load_rig(None)
    fw = Firmware.load("double", source_dir=generated_dir_for(rig) / "double")
    shipped = sf.VOLUME_TAU_S
    if args.tau is not None:
        sf.VOLUME_TAU_S = args.tau
    same = sf.VOLUME_TAU_S == shipped
    T = rig.control_period_s
    t0 = time.time()
    runs = {}
    for path in ("square", "star"):
        _, refs = fl._path_references(rig, path)
        for law in LAWS:
            m, r, v, fk = logged_run(fw, rig, law, refs)
            runs[f"{path}/{law}"] = _summary(ratios(rig, law, m, r, v, fk, same))
    _, refs = fl._path_references(rig, "square")
    for i in range(args.draws):
        factors, noise_seed = robustness.draw(0, i, 0.3)
        prig = fw.plant_params(robustness.perturbed_rig(rig, factors))
        m, r, v, fk = logged_run(fw, rig, "ait2fc-stfsmc", refs, plant_rig=prig, seed=noise_seed)
        runs[f"draw/{i}"] = _summary(ratios(rig, "ait2fc-stfsmc", m, r, v, fk, same))
    env = ev.load(None, rig)
    for i, stream in enumerate(ev.streams(0, args.draws)):
        values, noise_seed = ev.draw(env, rig, stream)
        prig = fw.plant_params(ev.plant_rig(rig, values, env.source))
        m, r, v, fk = logged_run(fw, rig, "ait2fc-stfsmc", refs, plant_rig=prig, seed=noise_seed)
        runs[f"envelope.toml/{i}"] = _summary(ratios(rig, "ait2fc-stfsmc", m, r, v, fk, same))
    k0 = int(round(fl.ONSET_S / T))
    _, refs = fl._path_references(rig, "square", fl.ONSET_S + fl.AFTER_S)
    by = {s.name: s for s in fl.SCENARIOS}
    m, r, v, fk = logged_run(fw, rig, "ait2fc-stfsmc", refs, by["encoder_frozen"].make(), k0)
    held, _ = ratios(rig, "ait2fc-stfsmc", m, r, v, fk, same)
    over = np.flatnonzero(held[k0:] > 1.0)
    first = None if over.size == 0 else float(over[0] * T)
    valid = first is not None and (fk < 0 or k0 + over[0] <= fk)
    for name, x in runs.items():
        print(f"{name:28s} ratio {x['max_ratio']:7.3f}, actuator-samples judged {x['judged_still_samples']}")
    largest = max(x["max_ratio"] for x in runs.values())
    print(f"largest ratio, fault-free: {largest:.3f} ({len(runs)} runs)")
    print(f"encoder_frozen: first ratio above 1 at {first} s after the onset"
          + ("" if valid or first is None else " (after the firmware's latch: not comparable)"))
    rec = {"volume_tau_s": sf.VOLUME_TAU_S, "draws": args.draws, "fault_free_max_ratio": runs,
           "largest": largest, "encoder_frozen_first_above_1_s": first,
           "encoder_frozen_comparable": bool(valid), "wall_s": round(time.time() - t0, 1)}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rec, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
