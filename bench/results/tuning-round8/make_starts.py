"""The eighth round's starting points: for each sliding-mode law, the better by the tuning
objective (accuracy, 0.2 V, seeds 101-105, rounded) of its defaults and its 0.2 V point of
the command-activity continuation on noise seed 101 (study_noise_seed_101.json). Ours' point
moves the shared estimate's gains, which are ours (the PID's preload reads kappa_pa too);
the SMC's point moves the SMC's own.

    .venv/bin/python bench/results/tuning-round8/make_starts.py
"""
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))
from tpmgen import config  # noqa: E402
from tpmgen.sim import tuning  # noqa: E402

rig = config.load_rig()
loop = tuning.ClosedLoop(rig, draws=20, nominal_seeds=(101, 102, 103, 104, 105), rig_digits=5, objective="accuracy")
row = [r for r in json.loads((HERE / "study_noise_seed_101.json").read_text())["rows"] if r["limit_v"] == 0.2][0]
defaults = loop.fw.default_gains()
for law, tag in (("ait2fc-stfsmc", "ours"), ("smc", "smc")):
    keys = tuning.SEARCH[law]
    start_default = {k: getattr(defaults, k) for k in keys}
    study = dict(start_default)
    for k, v in row[law]["gains"].items():
        if law == "smc" and k in tuning.ESTIMATE:      # the study moved the SMC's copy
            k = f"{k}_smc"
        if k in study:
            study[k] = v
    study = tuning.rounded(study, 5)
    scores = {name: loop.evaluate(law, values, 0.2)["score"] for name, values in
              (("defaults", start_default), ("study", study))}
    pick = min(scores, key=scores.get)
    chosen = start_default if pick == "defaults" else study
    (HERE / f"start_{tag}.json").write_text(json.dumps(chosen, indent=1) + "\n")
    print(f"{law}: defaults {scores['defaults']:.4f}, study point {scores['study']:.4f} -> start from the {pick}")
