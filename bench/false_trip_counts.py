"""False trips of the supervisor over the nominal runs and the envelope draws, for every law.

For each law: the nominal square and star on the rig (`tpmgen simulate`'s closed loop, the
firmware's tpm_sim_run in double) and `tpmgen robustness --envelope` (the shipped envelope,
--draws draws, seed 0, firmware backend) on the rig; a run is a false trip when its fault is
not 0. Writes one JSON with each run's fault and the counts.

    nice -n 10 .venv/bin/python bench/false_trip_counts.py --rig bench/rigs/twin-every-effect.toml \
        --draws 8 --json bench/results/twin-false-trips/counts_after_twin.json
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", default=None)
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--json", required=True)
    a = ap.parse_args(argv)
    from tpmgen import config
    from tpmgen.cli import main as cli
    from tpmgen.controller_config import LAWS
    from tpmgen.firmware import Firmware, generated_dir_for
    from tpmgen.sim.faults import _path_references
    from tpmgen.symbolic.supervisor import FAULT_NAMES

    rig = config.load_rig(a.rig)
    fw = Firmware.load("double", source_dir=generated_dir_for(rig) / "double")
    out = {"command": " ".join(sys.argv), "rig": a.rig or "default", "draws": a.draws, "laws": {}}
    for law in LAWS:
        runs = []
        for path in ("square", "star"):
            _, refs = _path_references(rig, path)
            ctrl = fw.simulate(refs, seed=0, law=law)["controller"]
            runs.append({"run": f"nominal/{path}", "fault": FAULT_NAMES[ctrl.fault],
                         "t_s": ctrl.fault_step * rig.control_period_s if ctrl.fault else None})
        args = ["robustness", "--envelope", "tpmgen/rigs/envelope.toml", "--runs", str(a.draws), "--jobs", "1",
                "--controller", law, "--json", "--quiet"] + (["--rig", a.rig] if a.rig else [])
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = cli(args)
        rob = json.loads(buf.getvalue())
        for d in rob["draws"]:
            runs.append({"run": f"envelope/{d['index']}", "fault": FAULT_NAMES[d["fault"]],
                         "t_s": d["fault_step"] * rig.control_period_s if d["fault"] else None})
        trips = sum(1 for r in runs if r["fault"] != "TPM_FAULT_NONE")
        out["laws"][law] = {"false_trips": trips, "runs": len(runs), "robustness_rc": rc, "detail": runs}
        tripped = [r["run"] + " " + r["fault"].removeprefix("TPM_FAULT_")
                   for r in runs if r["fault"] != "TPM_FAULT_NONE"]
        print(f"{law:22s} false trips {trips} of {len(runs)} ({', '.join(tripped)})", flush=True)
    with open(a.json, "w") as fh:
        json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
