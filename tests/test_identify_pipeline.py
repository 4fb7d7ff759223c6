"""The identification pipeline through the command line, as a user runs it (docs/identify.md,
"The pipeline"): identify plan (short) -> simulate --log on the twin (the default rig) ->
identify fit from a base rig that is off by tens of percent (--json, --plot, the smallest
budgets) -> rig check.
The rest of the chain (tune -> generate -> build -> verify of the identified rig) compiles the
firmware of a new rig, minutes of CPU: bench/pipeline_identify.sh runs it (its record in
bench/results/identify/README.md)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from tpmgen import config
from tpmgen.cli import main

SCALE = "0.15"
OFF = {("pneumatics", "moving_mass_kg"): 1.3, ("pneumatics", "viscous_friction_n_s_per_m"): 0.75,
       ("pneumatics", "coulomb_friction_n"): 1.25}


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from rigtext import edit_rig

    w = tmp_path_factory.mktemp("pipeline")
    true = config.load_rig()
    text = config.default_rig_text()
    for (table, key), factor in OFF.items():
        text = edit_rig(text, table, key, repr(getattr(getattr(true, table), key) * factor))
    (w / "base.toml").write_text(text)
    assert main(["identify", "plan", "--out", str(w / "plan"), "--scale", SCALE]) == 0
    logs = []
    for e in ("chirp", "ramps", "steps"):
        logs.append(str(w / f"{e}.csv"))
        assert main(["simulate", str(w / "plan" / f"{e}.toml"), "--log", logs[-1], "--json", "--quiet"]) == 0
    return w, true, logs


def test_plan_twin_fit_and_rig_check_through_the_cli(pipeline, capsys):
    w, true, logs = pipeline
    capsys.readouterr()
    # The smallest budgets a user can ask for (--max-samples, --windows): the suite's CPU time.
    rc = main(["identify", "fit", *logs, "--rig", str(w / "base.toml"), "--out", str(w / "rig.toml"), "--json",
               "--plot", str(w / "figures"), "--max-samples", "600", "--windows", "40"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    data = json.loads(cap.out)
    p = data["parameters"]
    # The twin is the default rig; the base was off by 25-30 %: the fit came back to the twin's values.
    for (table, key), _ in OFF.items():
        est, truth = p[f"{table}.{key}"], getattr(getattr(true, table), key)
        assert est["identified"], (key, est)
        assert abs(est["value"] - truth) <= 0.10 * truth, (key, est, truth)
        assert est["ci95"][0] <= est["value"] <= est["ci95"][1]
    assert sorted(Path(q).name for q in data["plots"]) == ["identify_axis_A.png", "identify_axis_B.png",
                                                           "identify_axis_C.png"]
    assert all(Path(q).stat().st_size > 10_000 for q in data["plots"])
    assert main(["rig", "check", str(w / "rig.toml")]) == 0
    identified = config.load_rig(str(w / "rig.toml"))
    assert abs(identified.pneumatics.moving_mass_kg - true.pneumatics.moving_mass_kg) <= \
        0.10 * true.pneumatics.moving_mass_kg

