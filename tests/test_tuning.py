"""The tuning objective (tpmgen.sim.tuning) measures what tpmgen.sim measures."""

import numpy as np
import pytest

from tpmgen import trajectory as tr
from tpmgen.sim import loop, metrics, tuning
from tpmgen.symbolic.controller import GAIN_KEYS


@pytest.fixture(scope="module")
def closed_loop(rig):
    return tuning.ClosedLoop(rig, draws=2)


def test_objective_experiments_match_the_simulation(rig, closed_loop):
    """The default gains through the objective give the same RMSE, end-effector error and
    command activity as `tpmgen simulate` on the same experiment."""
    got = closed_loop.run("ait2fc-stfsmc", {}, "square", end_effector=True)
    m = metrics.compute(loop.run(tr.builtin("square"), rig, backend="firmware", seed=0), rig)
    assert got["rmse_m"] == pytest.approx(float(np.max(m.rmse_axis_m)), rel=1e-12)
    assert got["max_ee_error_m"] == pytest.approx(m.max_ee_error_m, rel=1e-12)
    assert got["command_step_rms_v"] == pytest.approx(float(np.max(m.command_step_rms_v)), rel=1e-12)


def test_command_limit_penalises_only_above_it(closed_loop):
    free = closed_loop.evaluate("pid", {})
    assert np.isfinite(free["score"]) and free["corners_worst_m"] > 0.0
    a = free["command_step_rms_v"]
    assert closed_loop.evaluate("pid", {}, command_limit_v=2.0 * a)["score"] == pytest.approx(free["score"])
    tight = closed_loop.evaluate("pid", {}, command_limit_v=0.5 * a)
    assert tight["score"] == pytest.approx(free["score"] + 10.0)


def test_refused_gains_score_infinite(closed_loop):
    assert closed_loop.evaluate("smc", {"phi_smc": -1.0})["score"] == np.inf


def test_search_never_returns_worse_than_its_start(closed_loop):
    start = {k: getattr(closed_loop.defaults, k) for k in tuning.SEARCH["pid"]}
    first = closed_loop.evaluate("pid", start)["score"]
    best, ev = tuning.search(closed_loop, "pid", start, evaluations=3, seed=0)
    assert ev["score"] <= first
    assert set(best) == set(start)


def test_rig_lines_name_rig_keys():
    lines = tuning.rig_lines({"c1": 2579.9, "eta": 730.12})
    assert lines == [f"{GAIN_KEYS['c1']} = 2579.9", f"{GAIN_KEYS['eta']} = 730.12"]
