"""How close the fault-free runs come to the supervisor's flow check (docs/safety.md, "The flow check").

Runs the firmware closed loop (tpm_sim_run, double) of the square and the star for each law
on the nominal twin, and the square on N draws of the shipped robustness envelope (seed 0,
the draws of bench/diagnose_supervisor.py), and replays each run's measurements and commands
through the check's own formulas (tpmgen.symbolic.supervisor_flow, lambdified): per run the
largest ratio of the low-passed deviation to its bound that held for FLOW_STEPS samples in a
row (the check latches above 1), and where it was.

    .venv/bin/python bench/supervisor_flow_margin.py --draws 40 --json bench/results/false-trips/flow-margin.json
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def replay(flow, opening, lim, meas, volts):
    """The check's ratio dev / bound per sample and actuator (NaN before the window is full)."""
    n = meas.shape[0]
    w, steps = int(lim["FLOW_WINDOW"]), int(lim["FLOW_STEPS"])
    lo_h = np.zeros((3, w))
    hi_h = np.zeros((3, w))
    dev = np.zeros(3)
    ratio = np.full((n, 3), np.nan)
    last = np.zeros(3)
    for k in range(1, n):
        last = volts[k - 1]
        lo_o, hi_o = (np.asarray(o, dtype=float) for o in opening(last))
        lo_h[:, 1:] = lo_h[:, :-1].copy()
        hi_h[:, 1:] = hi_h[:, :-1].copy()
        lo_h[:, 0], hi_h[:, 0] = lo_o, hi_o
        if k <= w:
            continue
        m, mp = meas[k], meas[k - 1]
        _, dev, bound, _, _ = (np.asarray(o, dtype=float) for o in flow(
            m[:, 0], mp[:, 0], m[:, 1], m[:, 2], mp[:, 1], mp[:, 2], lo_h.min(axis=1), hi_h.max(axis=1), dev,
            np.zeros(3)))
        ratio[k] = dev / bound
    # The ratio held for `steps` samples in a row: the running minimum over each window.
    held = np.full_like(ratio, np.nan)
    for k in range(steps - 1, n):
        held[k] = np.min(ratio[k - steps + 1:k + 1], axis=0)
    return held


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--laws", nargs="*", default=["ait2fc-stfsmc", "ait2fc-stfsmc-smooth", "smc", "pid"])
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    from tpmgen import config
    from tpmgen.firmware import Firmware, generated_dir_for
    from tpmgen.reference.supervisor import flow_check_functions
    from tpmgen.sim import envelope as ev
    from tpmgen.sim.faults import _path_references
    from tpmgen.symbolic import supervisor as ss

    rig = config.load_rig(None) if hasattr(config, "load_rig") else config.load(None)
    fw = Firmware.load("double", source_dir=generated_dir_for(rig) / "double")
    flow, opening = flow_check_functions(rig)
    lim = ss.limit_values(rig)
    env = ev.load(None, rig)
    draws = [ev.draw(env, rig, s) for s in ev.streams(a.seed, a.draws)]
    rows = []
    for law in a.laws:
        cases = [(f"nominal/{p}", p, None) for p in ("square", "star")]
        cases += [(f"envelope/{i}", "square", d) for i, d in enumerate(draws)]
        for run, path, d in cases:
            _, refs = _path_references(rig, path)
            if d is None:
                logs = fw.simulate(refs, seed=0, law=law)
            else:
                values, noise_seed = d
                logs = fw.simulate(refs, seed=noise_seed, law=law,
                                   plant_params=fw.plant_params(ev.plant_rig(rig, values, env.source)))
            ctrl = logs["controller"]
            meas, volts = np.asarray(logs["meas"], dtype=float), np.asarray(logs["volts"], dtype=float)
            end = ctrl.fault_step if ctrl.fault else meas.shape[0]
            with np.errstate(all="ignore"):
                held = replay(flow, opening, lim, meas[:end], volts[:end])
            k, i = np.unravel_index(np.nanargmax(held), held.shape)
            rows.append({"law": law, "run": run, "max_ratio": float(held[k, i]), "t_s": float(k * rig.control_period_s),
                         "actuator": int(i), "fault": ss.FAULT_NAMES[ctrl.fault]})
        mine = [r for r in rows if r["law"] == law]
        worst = max(mine, key=lambda r: r["max_ratio"])
        print(f"{law:22s} {len(mine)} runs: largest held ratio {worst['max_ratio']:.3f} ({worst['run']}, "
              f"actuator {worst['actuator']}, t {worst['t_s']:.3f} s)", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"command": " ".join(sys.argv), "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
