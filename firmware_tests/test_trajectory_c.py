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


def test_segment_rates_are_exactly_zero_at_both_ends(fw):
    """In the normalised time the clamped ends are tau = 0 and tau = 1 exactly, where s', s''
    vanish without rounding (s'(1) = 1 * (1 * (30 - 60) + 30) = 0): the segment starts at p0 and
    stops at rest with no residue of cancellation, in float as in double."""
    rng = np.random.default_rng(8)
    for _ in range(50):
        p0, d = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.6, 0.6, 3)
        T = float(np.exp(rng.uniform(np.log(0.005), np.log(600.0))))
        start, end = fw.segment_eval(p0, d, T, -0.1 * T), fw.segment_eval(p0, d, T, T * 1.3)
        real = np.float64 if fw.precision == "double" else np.float32
        assert np.array_equal(start[0], np.asarray(p0, dtype=real).astype(float))
        assert not np.any(start[1:3]) and not np.any(end[1:3]), (T, start, end)
        np.testing.assert_allclose(end[0], p0 + d, rtol=0, atol=1e-12 if fw.precision == "double" else 4e-7)


def test_segment_steps_are_the_segment_state():
    """The firmware's form (normalised time, rates divided by T^k) is the segment's p0 + s(t/T) d
    and its time derivatives, exactly: the steps substituted back, minus segment_state, is 0."""
    import sympy as sp

    from tpmgen.symbolic import trajectory as strj

    steps, outputs = strj.segment_steps()
    assert len(outputs) == len(strj.segment_state()) == 12
    for got, want in zip(outputs, strj.segment_state()):
        for sym, expr in reversed(steps):
            got = got.subs(sym, expr)
        assert sp.simplify(got - want) == 0, (got, want)


def test_segment_block_calls_no_libm():
    """The printed segment is IEEE arithmetic only (division, product, sum), whose result is
    the same on every target: no libm call, whose rounding differs between libms."""
    import re
    from pathlib import Path as FilePath

    generated = FilePath(__file__).resolve().parents[1] / "generated_c"
    for precision in ("double", "float"):
        text = (generated / precision / "tpm_formulas.h").read_text()
        m = re.search(r"tpm__quintic_segment_expr\(.*?\n\{\n(.*?)\n\}\n", text, re.S)
        assert m, precision
        assert "out[11]" in m.group(1)
        assert not re.search(r"[A-Za-z_]\w*\s*\(", m.group(1)), m.group(1)


@pytest.mark.toolchain
@pytest.mark.parametrize("target", ["cortex-m4f", "crio"])
def test_emulated_segment_eval_is_bit_identical_to_the_host(rig, target):
    """tpm_segment_eval in float on the emulated target against the host float build: the same
    bits, call by call, over segments from one period to 600 s and times across the whole
    segment and past its ends, the end (tau 0.6 to 1.2, where a polynomial in t cancels its
    T^-3 .. T^-5 terms) sampled densely. With a libm call in the segment (powf(T, -5), newlib's
    against glibc's) 7 % of these values differed on the M4F, beyond the 8-eps bound."""
    from tpmgen.targets import build as targets
    from tpmgen.targets import toolchains
    from tpmgen.targets.verify import TARGET_TOLERANCES

    reason = toolchains.unavailable(target, run=True)
    if reason:
        pytest.skip(reason)
    rng = np.random.default_rng(24)
    n = 1500
    p0, d = rng.uniform(-0.3, 0.3, (n, 3)), rng.uniform(-0.6, 0.6, (n, 3))
    T = np.exp(rng.uniform(np.log(rig.control_period_s), np.log(600.0), n))
    frac = np.where(np.arange(n) % 3 == 0, rng.uniform(-0.2, 1.2, n), rng.uniform(0.6, 1.2, n))
    with targets.open_target(target, rig, "float") as fw:
        for i in range(n):
            fw.segment_eval(p0[i], d[i], float(T[i]), float(frac[i] * T[i]))
        report = {a["name"]: a for a in fw.agreement_report()}
    cart = report["tpm_segment_eval.cart"]
    assert cart["calls"] == n and cart["status_mismatches"] == 0
    assert TARGET_TOLERANCES[target]["float"].admits(cart), cart
    assert cart["identical"] == cart["values"], cart
