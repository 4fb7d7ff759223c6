"""The on-target trajectory in C: quintic segments (tpm_segment_eval), the queue's references
(tpm_motion_step) and the cell's closed loop (tpm_cell_run), against the Python trajectory
module and the existing closed loop (tpm_sim_run)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tpmgen import protocol as pr
from tpmgen import trajectory
from tpmgen.trajectory import Path, Segment

HS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
START = (0.0, 0.0, -0.60)
POINTS = [((0.10, 0.05, -0.62), 0.8, False), ((0.10, 0.05, -0.62), 0.3, True), ((-0.12, -0.04, -0.57), 1.45, True),
          ((-0.12, -0.04, -0.57), 0.2, False), (START, 1.0, False)]


def tolerance(fw, scale=1.0):
    return (1e-12 if fw.precision == "double" else 3e-6) * scale


@given(p0=st.tuples(*[st.floats(-0.3, 0.3)] * 3), d=st.tuples(*[st.floats(-0.3, 0.3)] * 3),
       T=st.floats(0.01, 20.0), frac=st.floats(-0.2, 1.2))
@HS
def test_segment_eval_matches_the_python_quintic(fw, p0, d, T, frac):
    end = tuple(a + b for a, b in zip(p0, d))
    path = Path(p0, (Segment(end, T),))
    t = frac * T
    want = np.array(path.cartesian(min(max(t, 0.0), T)))         # held at the ends
    got = fw.segment_eval(p0, d, T, t)
    for row, scale in zip(range(4), (1.0, 1.0 / T, 1.0 / T**2, 1.0 / T**3)):
        assert np.allclose(got[row], want[row], atol=tolerance(fw, 10 * max(1.0, scale)), rtol=tolerance(fw, 10)), row


def test_segment_eval_rejects_bad_input(fw):
    from tpmgen.errors import InputError

    with pytest.raises(InputError):
        fw.segment_eval((0, 0, 0), (1, 0, 0), 0.0, 0.1)
    with pytest.raises(InputError):
        fw.segment_eval((0, 0, float("nan")), (1, 0, 0), 1.0, 0.1)


def assert_ik_rates_match(fw, got, want):
    """tpm_ik_rates' [x1, x1', x1'', x1'''] per actuator against the reference's: equal in
    double; in float within the queue test's tolerances (2e-5 m, x10 per derivative)."""
    if fw.precision == "double":
        np.testing.assert_array_equal(got, want)
        return
    for k in range(4):
        assert np.allclose(got[..., k], want[..., k], atol=2e-5 * 10**k, rtol=0), k


@pytest.mark.parametrize("name", ["square", "star"])
def test_ik_rates_are_the_reference_joint_rates(fw, rig, name):
    """tpm_ik_rates at every sample of a built-in path against Path.joint_references: bit for
    bit in double (the reference evaluates the firmware's ik_rates blocks, numeric.py)."""
    from tpmgen.sim.loop import sample_times

    path = trajectory.builtin(name)
    t = sample_times(path, rig)
    p, v, a, j = path.cartesian(t)
    got = np.array([fw.ik_rates(p[k], v[k], a[k], j[k]) for k in range(len(t))])
    assert_ik_rates_match(fw, got, path.joint_references(rig, t))


def test_ik_rates_at_random_states_are_the_reference_joint_rates(fw, rig):
    """The same at random reachable poses with large random rates (every term of the jerk)."""
    rng = np.random.default_rng(11)
    n = 600
    p = np.array(rig.geometry.home_m) + rng.uniform(-1, 1, (n, 3)) * [0.12, 0.12, 0.06]
    v, a, j = (rng.normal(0.0, s, (n, 3)) for s in (0.2, 2.0, 20.0))
    want = trajectory._joint_rates(rig)(p, v, a, j)
    stroke = rig.geometry.stroke_m
    inside = np.all(np.isfinite(want), axis=(1, 2)) & np.all((want[..., 0] >= 0) & (want[..., 0] <= stroke), axis=1)
    assert inside.sum() > n // 2
    got = np.array([fw.ik_rates(p[k], v[k], a[k], j[k]) for k in np.nonzero(inside)[0]])
    assert_ik_rates_match(fw, got, want[inside])


def queued(fw, points=POINTS):
    motion = fw.motion(START)
    for i, (target, duration, grip) in enumerate(points):
        assert motion.submit(pr.encode_move(i, target, duration, grip)) == "TPM_OK"
    return motion


def test_queue_references_match_the_python_path(fw, rig):
    """Stepping the queue gives Path.cartesian and Path.joint_references at every tick."""
    ts = rig.control_period_s
    path = Path(START, tuple(Segment(t, d) for t, d, _ in POINTS))
    motion = queued(fw)
    n = int(round(path.duration_s / ts)) + 20
    times = np.arange(n) * ts
    cart = np.empty((n, 4, 3))
    refs = np.empty((n, 3, 4))
    grip = np.empty(n, dtype=int)
    for k in range(n):
        cart[k], refs[k], grip[k] = motion.step()
    p, v, a, j = path.cartesian(times)
    want_refs = path.joint_references(rig, times)
    # Segment boundaries: the firmware's clock accumulates the period, so a boundary tick may
    # fall on either side; compare away from them (rates are discontinuous only in jerk).
    starts = path.segment_start_times_s
    away = np.min(np.abs(times[:, None] - starts[None, :]), axis=1) > 0.5 * ts
    tol = 1e-9 if fw.precision == "double" else 2e-5
    assert np.allclose(cart[away, 0], p[away], atol=tol)
    assert np.allclose(cart[away, 1], v[away], atol=10 * tol)
    assert np.allclose(cart[away, 2], a[away], atol=100 * tol)
    assert np.allclose(refs[away, :, 0], want_refs[away, :, 0], atol=tol)
    assert np.allclose(refs[away, :, 1], want_refs[away, :, 1], atol=10 * tol)
    assert np.allclose(refs[away, :, 2], want_refs[away, :, 2], atol=100 * tol)
    # tpm_ik_rates of the queue's own p, v, a, j (every tick, boundaries included): the
    # reference's joint rates evaluate its blocks with its operations, so in double the same
    # bits (the comparison above is to the C clock's and quintic's rounding, ~1e-15 in p).
    at_cart = trajectory._joint_rates(rig)(cart[:, 0], cart[:, 1], cart[:, 2], cart[:, 3])
    assert_ik_rates_match(fw, refs, at_cart)
    # The gripper follows the segment being executed, and holds after the queue empties.
    seg = np.clip(np.searchsorted(starts, times + 1e-9, side="right") - 1, 0, len(POINTS) - 1)
    want_grip = np.array([int(POINTS[s][2]) for s in seg])
    assert np.array_equal(grip[away], want_grip[away])
    assert motion.count == 0 and motion.completed == len(POINTS)
    assert np.allclose(cart[-1, 0], START, atol=tol) and np.all(cart[-1, 1:] == 0)


def test_cell_run_continues_across_calls_and_matches_sim_run(fw_double, rig):
    """tpm_cell_run in chunks (with commands arriving between them) equals one call, and equals
    tpm_sim_run fed with the references the queue produced."""
    fw = fw_double
    q0 = fw.ik(START)

    def run(chunks):
        ctrl, plant = fw.controller(), fw.plant(q0, seed=3)
        motion = fw.motion(START)
        logs = []
        for n, submit in chunks:
            for i, (target, duration, grip) in submit:
                assert motion.submit(pr.encode_move(i, target, duration, grip)) == "TPM_OK"
            logs.append(fw.cell_run(ctrl, plant, motion, n))
        return {k: np.concatenate([g[k] for g in logs]) for k in logs[0]}

    items = list(enumerate(POINTS))
    whole = run([(40, []), (800, items)])
    parts = run([(40, []), (100, items[:2]), (250, items[2:]), (450, [])])
    for key in whole:
        assert np.array_equal(whole[key], parts[key]), key
    # The same references through tpm_sim_run: identical closed loop.
    motion = fw.motion(START)
    refs = []
    for k in range(840):
        if k == 40:
            for i, (target, duration, grip) in items:
                motion.submit(pr.encode_move(i, target, duration, grip))
        refs.append(motion.step()[1])
    sim = fw.simulate(np.array(refs), seed=3, pistons_m=q0)
    assert np.allclose(sim["state"], whole["state"], atol=1e-12, rtol=0)
    assert np.allclose(sim["volts"], whole["volts"], atol=1e-9, rtol=0)
    # It moved and tracked: the end point is reached to within a few millimetres.
    end = fw.fk(whole["state"][-1, :, 0])
    assert np.linalg.norm(end - np.array(START)) < 0.005
    assert np.linalg.norm(fw.fk(whole["state"][0, :, 0]) - np.array(START)) < 1e-9


def test_the_clock_counts_periods_and_does_not_drift_over_600_s(fw, rig):
    """The queue's clock is an integer count of periods, and the times are products of it,
    not sums: stepped 2000 periods, time_s is exactly ticks times the period (a float sum of
    periods is not); set 600 s into a 600 s segment (the longest a message carries), the
    segment ends on its own tick and time_s is 600 s within one rounding, in float as in
    double (a float sum of periods drifted by 0.4 s there)."""
    ts = rig.control_period_s
    real = np.float64 if fw.precision == "double" else np.float32
    motion = queued(fw, [((0.0, 0.0, -0.61), 600.0, False)])
    s = motion.struct
    for k in range(1, 2001):
        motion.step()
    assert s.ticks == 2000 and s.segment_ticks == 2000
    assert s.time_s == float(real(2000) * real(ts))
    assert s.t_in_segment_s == float(real(0.0) + real(2000) * real(ts))
    n = int(round(600.0 / ts))
    s.ticks = s.segment_ticks = n - 2
    motion.step()
    assert motion.count == 1 and s.completed == 0
    motion.step()
    assert s.ticks == n and motion.count == 0 and s.completed == 1
    assert s.time_s == float(real(n) * real(ts))
    assert abs(s.time_s - 600.0) <= (1e-12 if fw.precision == "double" else 1e-4)
