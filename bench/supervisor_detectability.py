"""How far the supervisor's checks are from latching in the first 50 ms of the faults it
catches late or not at all (docs/safety.md, "What the firmware cannot detect").

For each scenario of the fault campaign (tpmgen.sim.faults, the firmware's closed loop on the
twin, the fault at 1.0 s), and for the same run without the fault, the measurements and
references are replayed through the reference controller (the oracle: its volts are checked
equal to the firmware's until a fault), with the supervisor's own formulas observed: per
sample the ratio of each check's signal to its bound (the check latches above 1):

- force: one sample's force-balance residual |r| / its bound, and the low-passed residual
  |r_lp| / RESIDUAL_MAX;
- flow: the flow check's low-passed deviation / its bound;
- breakaway: |A (P_a - P_b)| / f_break (supervisor_motion) while the encoder has not changed.

Printed: the largest ratio over the three actuators within 0-50 ms of the onset, in the
fault-free run over the same window, and the first time any ratio exceeds 1.

    .venv/bin/python bench/supervisor_detectability.py --json bench/results/fault-campaign/detectability.json
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from supervisor_volume_margin import logged_run

SCENARIOS = ("supply_loss", "payload_drop", "pressure_drift", "encoder_frozen")
WINDOW_S = 0.05
LAW = "ait2fc-stfsmc"


def ratios(rig, metas, rfs, volts, fw_fault_k):
    """Replays the reference controller; per sample the checks' ratios (n, 4): force one
    sample, force low-passed, flow, breakaway (max over actuators)."""
    from tpmgen.reference.controller import Controller
    from tpmgen.symbolic.supervisor import limit_values

    lim = limit_values(rig)
    ctrl = Controller(rig, law=LAW)
    sup = ctrl.supervisor
    seen = {}
    motion, flow = sup._motion, sup._flow

    def motion_obs(*a):
        out = motion(*a)
        seen["motion"] = [np.asarray(o, dtype=float) for o in out]
        seen["still"] = a[0] == a[1]
        return out

    def flow_obs(*a):
        out = flow(*a)
        seen["flow"] = [np.asarray(o, dtype=float) for o in out]
        return out

    sup._motion, sup._flow = motion_obs, flow_obs
    n = metas.shape[0]
    out = np.zeros((n, 4))
    for k in range(n):
        seen.clear()
        v = np.asarray(ctrl.step(rfs[k], metas[k]), dtype=float)
        if fw_fault_k < 0 or k < fw_fault_k:
            assert np.array_equal(v, volts[k]), f"the reference left the firmware at step {k}"
        if "motion" in seen:
            _, _, _, force, r_next, r_inst, r_bound, f_break = seen["motion"]
            out[k, 0] = np.max(np.abs(r_inst) / r_bound) if k > 1 else 0.0
            out[k, 1] = np.max(np.abs(r_next)) / lim["RESIDUAL_MAX"]
            out[k, 3] = np.max(np.where(seen["still"], np.abs(force) / f_break, 0.0))
        if "flow" in seen:
            _, dev, bound = seen["flow"][:3]
            out[k, 2] = np.max(dev / bound)
        if ctrl.fault:
            out[k + 1:] = np.nan
            break
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the record here")
    args = ap.parse_args(argv)
    from tpmgen.config import load_rig
    from tpmgen.firmware import Firmware, generated_dir_for
    from tpmgen.sim import faults as fl

    rig = load_rig(None)
    fw = Firmware.load("double", source_dir=generated_dir_for(rig) / "double")
    T = rig.control_period_s
    k0 = int(round(fl.ONSET_S / T))
    kw = int(round(WINDOW_S / T))
    _, refs = fl._path_references(rig, "square", fl.ONSET_S + fl.AFTER_S)
    base = ratios(rig, *logged_run(fw, rig, LAW, refs, None, k0))
    names = ("force_one_sample", "force_low_passed", "flow", "breakaway")
    rec = {"window_s": WINDOW_S, "onset_s": fl.ONSET_S, "checks": names, "scenarios": {}}
    base_w = np.nanmax(base[k0:k0 + kw + 1], axis=0)
    print(f"{'scenario':16s} " + " ".join(f"{n:>18s}" for n in names) + "  first > 1")
    print(f"{'(fault-free)':16s} " + " ".join(f"{x:18.3f}" for x in base_w))
    by_name = {s.name: s for s in fl.SCENARIOS}
    for name in SCENARIOS:
        r = ratios(rig, *logged_run(fw, rig, LAW, refs, by_name[name].make(), k0))
        w = np.nanmax(r[k0:k0 + kw + 1], axis=0)
        over = np.flatnonzero(np.nanmax(np.nan_to_num(r[k0:], nan=0.0), axis=1) > 1.0)
        first = None if over.size == 0 else float(over[0] * T)
        per_ms = {f"{int(round(j * T * 1e3))}": [round(float(x), 4) for x in r[k0 + j]] for j in range(0, kw + 1, 2)}
        rec["scenarios"][name] = {"max_ratio_within_window": dict(zip(names, map(float, w))),
                                  "first_ratio_above_1_s": first, "ratios_by_ms_after_onset": per_ms}
        print(f"{name:16s} " + " ".join(f"{x:18.3f}" for x in w) + f"  {'-' if first is None else f'{first * 1e3:.0f} ms'}")
    rec["fault_free_max_ratio_within_window"] = dict(zip(names, map(float, base_w)))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rec, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
