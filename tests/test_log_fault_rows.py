"""The log's fault column per row (the supervisor's fault as latched at that sample), and the
fit leaving out the rows from a latched fault on (the safe state, not the rig's response)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tpmgen import cli, config, trajectory as tr
from tpmgen.identify import estimate, logs
from tpmgen.sim import logfile, loop

MOVE = """start = [0.0, 0.0, -0.666]
[[segment]]
to = [0.0, 0.02, -0.655]
duration_s = 0.15
[[segment]]
to = [0.0, 0.0, -0.666]
duration_s = 0.3
"""


@pytest.fixture(scope="module")
def tripped(tmp_path_factory):
    """A plant whose friction is 3 times the firmware's rig, on a move whose first leg is
    fast: the pistons stick and the supervisor latches (the tracking bound) within the first
    rows of the log."""
    out = tmp_path_factory.mktemp("faultlog")
    (out / "move.toml").write_text(MOVE)
    base = config.load_rig()
    pn = base.pneumatics
    sticky = dataclasses.replace(base, pneumatics=dataclasses.replace(
        pn, static_friction_n=3 * pn.static_friction_n, coulomb_friction_n=3 * pn.coulomb_friction_n))
    run = loop.run(tr.load(str(out / "move.toml")), base, plant_rig=sticky, backend="firmware", seed=3)
    return base, run, logfile.write(run, out / "tripped.csv")


def test_fault_column_is_zero_before_the_latch_and_the_code_after(tripped):
    base, run, path = tripped
    assert run.fault != 0 and 0 < run.fault_step < run.t.size - 1
    fault = logfile.read(path)["fault"]
    k = run.fault_step
    assert np.all(fault[:k] == 0) and np.all(fault[k:] == run.fault)
    # From the latching row on the valves get the safe state (the centre), before it the law.
    assert np.all(run.volts[k:] == base.valve.voltage_centre_v)
    assert np.any(run.volts[:k] != base.valve.voltage_centre_v)
    lg = logs.read(path, base.control_period_s)
    assert lg.first_fault_row() == k


def test_fit_leaves_out_rows_from_a_fault_on(tripped):
    base, _, path = tripped
    lg = logs.read(path, base.control_period_s)
    n = lg.t.size
    late = dataclasses.replace(lg, fault=np.where(np.arange(n) >= 60, 8.0, 0.0))
    clean = dataclasses.replace(lg, path="clean.csv", fault=np.zeros(n))
    warnings: list[str] = []
    kept = estimate.before_faults([late, clean], warnings)
    assert [k.t.size for k in kept] == [60, n]
    assert np.array_equal(kept[0].x, lg.x[:60]) and np.array_equal(kept[0].pa, lg.pa[:60])
    assert len(warnings) == 1 and "row 62" in warnings[0] and "fault 8" in warnings[0]
    # A fault within the first rows: the log is left out, with a warning.
    warnings = []
    early = dataclasses.replace(lg, fault=np.where(np.arange(n) >= 5, 8.0, 0.0))
    assert [k.path for k in estimate.before_faults([early, clean], warnings)] == ["clean.csv"]
    assert "left out" in warnings[0]


def test_fit_of_a_log_that_faults_at_once_exits_2(tripped, tmp_path, capsys):
    _, run, path = tripped
    assert run.fault_step < logs.MIN_ROWS
    rc = cli.main(["identify", "fit", str(path), "--rig", "default", "--out", str(tmp_path / "rig.toml")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "fault" in err, err
    assert not (tmp_path / "rig.toml").exists()
