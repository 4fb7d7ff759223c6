"""simulate --log: the documented CSV columns, the run's values exactly, bad paths refused early."""

from __future__ import annotations

import json

import numpy as np

from tpmgen import cli, config, trajectory as tr
from tpmgen.sim import logfile, loop

SHORT = """start = [0.0, 0.0, -0.666]
[[segment]]
to = [0.0, 0.02, -0.655]
duration_s = 0.3
"""


def test_log_round_trips_the_run(tmp_path, capsys):
    f = tmp_path / "short.toml"
    f.write_text(SHORT)
    log = tmp_path / "run.csv"
    assert cli.main(["simulate", str(f), "--log", str(log), "--seed", "4", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["log"] == str(log) and "chatter" in out
    data = logfile.read(log)
    assert list(data) == logfile.columns() and len(logfile.columns()) == 17
    run = loop.run(tr.load(str(f)), config.load_rig(), backend="firmware", seed=4)
    assert np.array_equal(data["t_s"], run.t) and data["t_s"].size == out["samples"]
    for i in range(3):
        assert np.array_equal(data[f"x_ref_{i + 1}_m"], run.ref[:, i, 0])
        assert np.array_equal(data[f"x_{i + 1}_m"], run.meas[:, i, 0])
        assert np.array_equal(data[f"pa_{i + 1}_pa"], run.meas[:, i, 1])
        assert np.array_equal(data[f"pb_{i + 1}_pa"], run.meas[:, i, 2])
        assert np.array_equal(data[f"volts_{i + 1}_v"], run.volts[:, i])
    assert np.all(data["fault"] == 0)


def test_log_into_a_missing_directory_fails_before_running(tmp_path, capsys, monkeypatch):
    f = tmp_path / "short.toml"
    f.write_text(SHORT)

    def boom(*a, **k):
        raise AssertionError("the loop ran")

    monkeypatch.setattr(loop, "run", boom)
    assert cli.main(["simulate", str(f), "--log", str(tmp_path / "no" / "run.csv"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--log" in err and "does not exist" in err
