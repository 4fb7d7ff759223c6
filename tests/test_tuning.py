"""The tuning objective (tpmgen.sim.tuning) measures what tpmgen.sim measures."""

import numpy as np
import pytest

from tpmgen import trajectory as tr
from tpmgen.errors import TpmError
from tpmgen.sim import loop, metrics, tuning
from tpmgen.symbolic.controller import GAIN_KEYS


@pytest.fixture(scope="module")
def rig(ideal_rig):
    """The paper's plant (the ideal rig), on which the shipped gains were tuned."""
    return ideal_rig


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


class _ScoreLoop:
    """A stand-in for ClosedLoop that records its candidates and whose score only rewards a
    larger value of one gain (``key``), or is constant (``key`` None)."""

    def __init__(self, key=None):
        self.key, self.candidates = key, []

    def evaluate(self, law, values, command_limit_v=0.0):
        self.candidates.append(dict(values))
        return {"score": 1.0 if self.key is None else -values[self.key]}


def test_search_moves_a_preload_gain_off_zero():
    """The PID's preload is off (0) on the default rig; its search must still move it."""
    fake = _ScoreLoop("k_st_pid")
    best, _ = tuning.search(fake, "pid", {"k_st_pid": 0.0}, evaluations=4, seed=0, keys=["k_st_pid"])
    moved = [c["k_st_pid"] for c in fake.candidates[1:]]
    span = tuning.SEARCH["pid"]["k_st_pid"]
    assert len(moved) == 4 and all(v > 0.0 for v in moved)
    first = moved[0]
    assert tuning.ZERO_ENTRY["k_st_pid"] / span <= first <= tuning.ZERO_ENTRY["k_st_pid"] * span
    assert best["k_st_pid"] == max(moved)


def test_search_refuses_a_gain_it_cannot_move_off_zero():
    fake = _ScoreLoop("kp")
    with pytest.raises(TpmError, match="kp start at 0"):
        tuning.search(fake, "pid", {"kp": 0.0, "ki": 1.0}, evaluations=2, keys=["kp", "ki"])
    assert fake.candidates == []


def test_search_path_from_nonzero_gains_is_the_recorded_one():
    """From a start without zeros the candidates are the seeded draws the search has always
    made (1-3 keys, a log-uniform factor each): the zero entry changes no other path. (The
    draws depend on the number of keys, so a law whose search gained keys reproduces its
    earlier records only with their --keys or at their commits.)"""
    start = {"kp": 1.3, "ki": 160.0, "kd": 0.35}
    fake = _ScoreLoop()
    tuning.search(fake, "pid", start, evaluations=6, seed=3, keys=list(start))
    rng = np.random.default_rng([3, 3])
    names = list(tuning.SEARCH["pid"])
    names = [k for k in names if k in start]
    expected = [dict(start)]
    for it in range(6):
        cand = dict(start)
        shrink = 1.0 if it < 3 else 0.5
        for k in rng.choice(names, size=int(rng.integers(1, 4)), replace=False):
            half_width = np.log(tuning.SEARCH["pid"][k]) * shrink
            cand[k] = start[k] * float(np.exp(rng.uniform(-half_width, half_width)))
        expected.append(cand)
    assert fake.candidates == expected


def test_rig_lines_name_rig_keys():
    lines = tuning.rig_lines({"c1": 2579.9, "eta": 730.12})
    assert lines == [f"{GAIN_KEYS['c1']} = 2579.9", f"{GAIN_KEYS['eta']} = 730.12"]


def test_nominal_seeds_pool_as_one_longer_run(rig, closed_loop):
    """Over several pressure-noise seeds the nominal figures are the RMS of each seed's
    (the worst end-effector error), and one seed gives the single run."""
    two = tuning.ClosedLoop(rig, draws=0, nominal_seeds=(3, 4))
    runs = [closed_loop.run("smc", {}, "star", seed, end_effector=True) for seed in (3, 4)]
    got = two.nominal("smc", {}, "star")
    for key in ("rmse_m", "command_step_rms_v"):
        assert got[key] == pytest.approx(np.sqrt((runs[0][key] ** 2 + runs[1][key] ** 2) / 2.0), rel=1e-12)
    assert got["max_ee_error_m"] == max(r["max_ee_error_m"] for r in runs)
    assert runs[0]["rmse_m"] != runs[1]["rmse_m"]          # the seeds differ (the SMC reads the pressures)
    assert closed_loop.nominal("smc", {}, "star") == closed_loop.run("smc", {}, "star", 0, end_effector=True)
    with pytest.raises(TpmError, match="nominal_seeds"):
        tuning.ClosedLoop(rig, draws=0, nominal_seeds=())


def test_rig_digits_evaluate_what_the_rig_file_holds(rig):
    """With rig_digits every gain, and the lower width derived from the upper, is set as
    the rig file's rounded line would set it."""
    exact = tuning.ClosedLoop(rig, draws=0)
    five = tuning.ClosedLoop(rig, draws=0, rig_digits=5)
    ratio = exact.defaults.w_l / exact.defaults.w_u
    values = {"c1": 2054.312345, "w_u": 0.287051}
    g = five.gains(values)
    assert g.c1 == 2054.3 and g.w_u == 0.28705
    # 0.28705 x the rig's ratio needs a sixth digit: the derived width is rounded too
    assert 0.28705 * ratio != float(f"{0.28705 * ratio:.5g}")
    assert g.w_l == float(f"{0.28705 * ratio:.5g}")
    assert exact.gains(values).c1 == 2054.312345
    want = exact.gains(tuning.rounded(values))
    want.w_l = float(f"{0.28705 * ratio:.5g}")
    assert bytes(g) == bytes(want)


@pytest.mark.parametrize("kwargs", [dict(rig_digits=0), dict(rig_digits=True), dict(rig_digits=5.0),
                                    dict(nominal_seeds="12"), dict(nominal_seeds=(1, -2)),
                                    dict(nominal_seeds=(1.5,)), dict(nominal_weight=-0.1),
                                    dict(nominal_weight=True), dict(nominal_weight=float("nan")),
                                    dict(nominal_weight=float("inf")),
                                    dict(nominal_weight="0.5")])
def test_closed_loop_refuses_bad_arguments(rig, kwargs):
    name = next(iter(kwargs))
    with pytest.raises(TpmError, match=name):
        tuning.ClosedLoop(rig, draws=0, **kwargs)


def test_nominal_weight_adds_the_mean_of_the_nominal_terms(rig, closed_loop):
    """The soft-maximum objective with nominal_weight: the soft maximum plus nominal_weight times the mean of
    the four nominal terms (worst-axis RMSE / 0.5 mm, max end-effector error / 2 mm)."""
    weighted = tuning.ClosedLoop(rig, draws=2, nominal_weight=0.5)
    plain = closed_loop.evaluate("smc", {}, command_limit_v=0.2)
    got = weighted.evaluate("smc", {}, command_limit_v=0.2)
    terms = [r["rmse_m"] / 0.5e-3 for r in plain["nominal"].values()] + \
            [r["max_ee_error_m"] / 2e-3 for r in plain["nominal"].values()]
    assert got["score"] == pytest.approx(plain["score"] + 0.5 * float(np.mean(terms)), rel=1e-12)
    assert got["nominal"] == plain["nominal"]
    assert tuning.ClosedLoop(rig, draws=0, nominal_weight=np.float64(0.5)).nominal_weight == 0.5


def test_accuracy_objective_scores_the_nominal_rmse_under_constraints(rig, closed_loop, monkeypatch):
    """objective="accuracy": the mean nominal worst-axis RMSE / 0.5 mm while every
    constraint holds; each constraint exceeded adds 10 (value / limit - 1)."""
    accuracy = tuning.ClosedLoop(rig, draws=2, objective="accuracy")
    plain = closed_loop.evaluate("ait2fc-stfsmc", {}, command_limit_v=0.0)
    got = accuracy.evaluate("ait2fc-stfsmc", {}, command_limit_v=0.0)
    assert got["nominal"] == plain["nominal"] and got["draws_p95_m"] == plain["draws_p95_m"]
    want = float(np.mean([r["rmse_m"] / 0.5e-3 for r in plain["nominal"].values()]))
    measured = {"max_ee_error_m": max(r["max_ee_error_m"] for r in got["nominal"].values()),
                "draws_p95_m": got["draws_p95_m"], "corners_worst_m": got["corners_worst_m"]}
    for key, limit in tuning.ACCURACY_LIMITS.items():
        assert measured[key] <= limit, key
    assert got["score"] == pytest.approx(want, rel=1e-12)
    # Tighten each limit in turn to half the measured value: exactly one penalty of 10 (2 - 1).
    for key in tuning.ACCURACY_LIMITS:
        with monkeypatch.context() as m:
            m.setitem(tuning.ACCURACY_LIMITS, key, 0.5 * measured[key])
            tight = accuracy.evaluate("ait2fc-stfsmc", {}, command_limit_v=0.0)
        assert tight["score"] == pytest.approx(want + 10.0, rel=1e-12), key
    # Far over a limit, the penalty stops at the cap of 50 (10 (50 - 1)).
    monkeypatch.setitem(tuning.ACCURACY_LIMITS, "corners_worst_m", measured["corners_worst_m"] / 1000.0)
    assert accuracy.evaluate("ait2fc-stfsmc", {})["score"] == pytest.approx(want + 490.0, rel=1e-12)


@pytest.mark.parametrize("kwargs", [dict(objective="softmax"), dict(objective=None),
                                    dict(objective="accuracy", nominal_weight=0.5)])
def test_closed_loop_refuses_a_bad_objective(rig, kwargs):
    with pytest.raises(TpmError, match="objective|nominal_weight"):
        tuning.ClosedLoop(rig, draws=1, **kwargs)


def test_accuracy_objective_needs_draws(rig):
    """Its p95 constraint would otherwise be dropped without a word."""
    with pytest.raises(TpmError, match="draws >= 1"):
        tuning.ClosedLoop(rig, draws=0, objective="accuracy")
