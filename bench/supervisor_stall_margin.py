"""The stall check's margin (docs/safety.md, "The stall check"): how close the fault-free runs
come to its bound, and when the jam and the frozen encoder pass it.

The campaign's fault-free runs (tpmgen.sim.faults.false_trips: square and star with each law,
N parameter draws and N draws of the shipped envelope) and the jam and frozen-encoder scenarios
run in the firmware's closed loop; each is replayed through the reference controller (its volts
are checked equal to the firmware's until a fault) with the stall check observed: per judged
actuator-sample (every encoder in its band, the slider away from its end stops) the ratio of
the excess to its bound, and the quantity the latch compares with 1: the smallest ratio over
STALL_STEPS judged samples in a row.

    nice -n 10 .venv/bin/python bench/supervisor_stall_margin.py --draws 8 --json bench/results/stall-check/margin.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from supervisor_volume_margin import logged_run


def ratios(rig, law, metas, rfs, volts, fw_fault_k, steps):
    """Per sample and actuator the excess / bound where judged (-inf elsewhere), the run's
    largest excess - bound (N) where judged, and the count of judged actuator-samples."""
    from tpmgen.reference.controller import Controller
    ctrl = Controller(rig, law=law)
    sup = ctrl.supervisor
    n = metas.shape[0]
    ratio = np.full((n, 3), -np.inf)
    worst_n = -np.inf
    judged_count = 0
    for k in range(n):
        sup.stall_signal = None
        v = np.asarray(ctrl.step(rfs[k], metas[k]), dtype=float)
        if fw_fault_k < 0 or k < fw_fault_k:
            assert np.array_equal(v, volts[k]), f"the reference left the firmware at step {k}"
        if sup.stall_signal is not None:
            judged, excess, bound = sup.stall_signal
            with np.errstate(invalid="ignore", divide="ignore"):   # 0 / 0 where not judged
                ratio[k] = np.where(judged, excess / bound, -np.inf)
            if np.any(judged):
                worst_n = max(worst_n, float(np.max((excess - bound)[judged])))
            judged_count += int(np.sum(judged))
        if ctrl.fault:
            break
    # The latch's quantity: the smallest ratio over `steps` samples in a row.
    run = np.full((n, 3), -np.inf)
    for k in range(steps - 1, n):
        run[k] = np.min(ratio[k - steps + 1: k + 1], axis=0)
    return np.max(ratio, axis=1), np.max(run, axis=1), worst_n, judged_count


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    from tpmgen.config import load_rig
    from tpmgen.controller_config import LAWS
    from tpmgen.firmware import Firmware, generated_dir_for
    from tpmgen.sim import envelope as ev
    from tpmgen.sim import faults as fl
    from tpmgen.sim import robustness
    from tpmgen.symbolic import supervisor_stall as st

    rig = load_rig(None)
    fw = Firmware.load("double", source_dir=generated_dir_for(rig) / "double")
    T = rig.control_period_s
    t0 = time.time()
    runs = {}

    def summary(law, m, r, v, fk):
        single, held, worst_n, count = ratios(rig, law, m, r, v, fk, st.STALL_STEPS)
        return {"max_ratio": float(np.max(single)), "max_ratio_held": float(np.max(held)),
                "max_excess_over_bound_n": worst_n, "judged_actuator_samples": count}

    for path in ("square", "star"):
        _, refs = fl._path_references(rig, path)
        for law in LAWS:
            runs[f"{path}/{law}"] = summary(law, *logged_run(fw, rig, law, refs))
    _, refs = fl._path_references(rig, "square")
    for i in range(args.draws):
        factors, noise_seed = robustness.draw(0, i, 0.3)
        prig = fw.plant_params(robustness.perturbed_rig(rig, factors))
        runs[f"draw/{i}"] = summary("ait2fc-stfsmc", *logged_run(fw, rig, "ait2fc-stfsmc", refs, plant_rig=prig,
                                                                  seed=noise_seed))
    env = ev.load(None, rig)
    for i, stream in enumerate(ev.streams(0, args.draws)):
        values, noise_seed = ev.draw(env, rig, stream)
        prig = fw.plant_params(ev.plant_rig(rig, values, env.source))
        runs[f"envelope.toml/{i}"] = summary("ait2fc-stfsmc", *logged_run(fw, rig, "ait2fc-stfsmc", refs,
                                                                           plant_rig=prig, seed=noise_seed))
    k0 = int(round(fl.ONSET_S / T))
    _, refs = fl._path_references(rig, "square", fl.ONSET_S + fl.AFTER_S)
    by = {s.name: s for s in fl.SCENARIOS}
    faults = {}
    for name in ("mechanical_jam", "encoder_frozen"):
        m, r, v, fk = logged_run(fw, rig, "ait2fc-stfsmc", refs, by[name].make(), k0)
        single, held, _, _ = ratios(rig, "ait2fc-stfsmc", m, r, v, fk, st.STALL_STEPS)
        over = np.flatnonzero(held[k0:] > 1.0)
        faults[name] = {"first_held_ratio_above_1_s": None if over.size == 0 else float(over[0] * T),
                        "firmware_latch_s": None if fk < 0 else float((fk - k0) * T),
                        "max_ratio_after_onset": float(np.max(single[k0:]))}
    for name, x in runs.items():
        print(f"{name:28s} ratio {x['max_ratio']:7.3f}, over 3 in a row {x['max_ratio_held']:7.3f}, "
              f"excess - bound {x['max_excess_over_bound_n']:8.2f} N, judged {x['judged_actuator_samples']}")
    largest = max(x["max_ratio"] for x in runs.values())
    largest_held = max(x["max_ratio_held"] for x in runs.values())
    print(f"largest ratio, fault-free: {largest:.3f}; over {st.STALL_STEPS} in a row {largest_held:.3f} "
          f"({len(runs)} runs)")
    for name, x in faults.items():
        print(f"{name}: {x}")
    rec = {"draws": args.draws, "stall_steps": st.STALL_STEPS, "fault_free": runs, "largest_ratio": largest,
           "largest_ratio_held": largest_held, "faults": faults, "wall_s": round(time.time() - t0, 1)}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rec, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
