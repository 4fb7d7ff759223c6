"""The twin's fixed-step plant against CVODES over a longer drive, every effect on, and variants.

    nice -n 10 .venv/bin/python bench/bench_twin_cvodes.py [--seconds 0.5] [--out bench/results/twin-cvodes]

Per row: CVODES on the whole twin (tpmgen/sim/cvodes_twin.py) and the reference plant at 10, 20
and 40 sub-steps per period; the position error max |x1 - x1_cvodes| at each, its observed
order, the second-order Richardson estimate 4/3 |x(h) - x(h/2)| (the plant couples the supply and
the sensors' lag at second order), and the extrapolation (4 x(h/4) - x(h/2)) / 3 against CVODES
with its estimate |R(h) - R(h/2)| / 3; for the default rig also the plant at 80 sub-steps.
Rows: the default rig; without the supply droop (the RK4 part alone); with 0.5 m tubes;
with a 0.5 kg payload; CVODES tightened (rtol 1e-11, detection grid halved) against CVODES
(its own error); and two planted model differences in CVODES's rig only (no Stribeck curve,
0.1 kg less payload) to show the comparison sees them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time
from pathlib import Path

import numpy as np

from tpmgen import config
from tpmgen.sim import cvodes_twin as ct

X = [0, 6, 12]


def err(a, b, cols=X):
    return float(np.abs(a[:, cols] - b[:, cols]).max())


def variant(rig, name):
    if name == "default":
        return rig
    if name == "no supply droop":
        return dataclasses.replace(rig, supply=dataclasses.replace(rig.supply, regulator_conductance_kg_per_s_pa=0.0))
    if name == "tubes 0.5 m":
        return dataclasses.replace(rig, tubes=dataclasses.replace(rig.tubes, length_m=0.5, inner_diameter_m=0.004))
    if name.startswith("payload"):
        return dataclasses.replace(rig, payload=dataclasses.replace(rig.payload, mass_kg=float(name.split()[1])))
    raise ValueError(name)


def row(rig, cv_rig, volts, refs=None):
    t0 = time.process_time()
    refs = refs or {n: ct.reference_profile(rig, volts, n) for n in (10, 20, 40)}
    t1 = time.process_time()
    cv, events, calls = ct.integrate_profile(cv_rig, volts, refs[10][0][0])
    t2 = time.process_time()
    x = {n: refs[n][0] for n in refs}
    e = {n: err(x[n], cv) for n in x}
    r1, r2 = (4 * x[20] - x[10]) / 3, (4 * x[40] - x[20]) / 3
    return {
        "x1_error_m": {str(n): e[n] for n in e},
        "order": [float(np.log2(e[10] / e[20])), float(np.log2(e[20] / e[40]))],
        "richardson_estimate_h_m": 4.0 / 3.0 * err(x[10], x[20]),
        "extrapolated_error_m": err(r2, cv), "extrapolated_estimate_m": err(r1, r2) / 3.0,
        "supply_error_pa": {str(n): err(x[n], cv, [ct.SUPPLY]) for n in x},
        "sensed_error_pa": {str(n): err(x[n], cv, list(range(ct.SENSED, ct.N_STATES))) for n in x},
        "chamber_error_pa": {str(n): err(x[n], cv, [2, 3, 8, 9, 14, 15]) for n in x},
        "events_cvodes": len(events), "events_reference": {str(n): refs[n][1] for n in refs},
        "event_kinds": sorted({e[2] for e in events}),
        "x1_range_m": [float(x[10][:, X].min()), float(x[10][:, X].max())],
        "cpu_s": {"reference": t1 - t0, "cvodes": t2 - t1, "cvodes_calls": calls},
    }, refs, cv


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=0.5)
    ap.add_argument("--out", default="bench/results/twin-cvodes")
    args = ap.parse_args()
    base = config.load_rig("default")
    volts = ct.sine_profile(base, args.seconds)
    out = {"command": f"nice -n 10 .venv/bin/python bench/bench_twin_cvodes.py --seconds {args.seconds}",
           "machine": f"{platform.machine()} {platform.processor() or ''} {platform.node()}".strip(),
           "profile": "tpmgen.sim.cvodes_twin.sine_profile: 5 V + 1.5 V sin(2 pi f t), f = 8, 10.4, 5.6 Hz",
           "seconds": args.seconds, "rows": {}}
    default_refs = None
    for name in ("default", "no supply droop", "tubes 0.5 m", "payload 0.5"):
        rig = variant(base, name)
        res, refs, cv = row(rig, rig, volts)
        if name == "default":
            default_refs, default_cv = refs, cv
            # the retimed plant is the plant of a rig with that many sub-steps, bit for bit
            rig20 = dataclasses.replace(rig, sampling=dataclasses.replace(rig.sampling, plant_substeps=20))
            res["retimed_equals_rig_20"] = bool(np.array_equal(ct.reference_profile(rig20, volts)[0], refs[20][0]))
            x80 = ct.reference_profile(rig, volts, 80)[0]
            res["x1_error_m"]["80"] = err(x80, cv)
            res["order_80"] = float(np.log2(res["x1_error_m"]["40"] / res["x1_error_m"]["80"]))
        out["rows"][name] = res
        print(name, json.dumps(res))
    tight, _, _ = ct.integrate_profile(base, volts, default_refs[10][0][0], detect_s=base.control_period_s / 20,
                                       rtol=1e-11)
    out["cvodes_own_error_m"] = err(tight, default_cv)
    print("cvodes tightened", out["cvodes_own_error_m"])
    no_stribeck = dataclasses.replace(
        base, friction=dataclasses.replace(base.friction, stribeck_velocity_m_per_s=(0.0,) * 3))
    for name, cv_rig in (("planted: CVODES without the Stribeck curve", no_stribeck),
                         ("planted: CVODES with 0.1 kg of payload", variant(base, "payload 0.1"))):
        res, _, _ = row(base, cv_rig, volts, default_refs)
        out["rows"][name] = res
        print(name, json.dumps(res))
    path = Path(args.out)
    path.mkdir(parents=True, exist_ok=True)
    (path / "record.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
