"""STOP as a planned stop (tpmgen.symbolic.stop_ramp, docs/protocol.md): from the point,
velocity and acceleration the executing segment has reached, along its line, to rest, the
joint references within the supervisor's on-target limits all the way."""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen import protocol as pr
from tpmgen.symbolic.supervisor import limits

START = (0.0, 0.0, -0.60)
EPOCH = 0x5EED


def quartic(sigma, D, t):
    """sigma(t) and its three rates, the two top coefficients from sigma'(D) = sigma''(D) = 0
    solved here with numpy (not from the symbolic layer)."""
    s0, s1, s2 = sigma
    A = np.array([[3 * D**2, 4 * D**3], [6 * D, 12 * D**2]])
    c3, c4 = np.linalg.solve(A, [-s1 - s2 * D, -s2])
    p = s0 + s1 * t + s2 * t**2 / 2 + c3 * t**3 + c4 * t**4
    v = s1 + s2 * t + 3 * c3 * t**2 + 4 * c4 * t**3
    a = s2 + 6 * c3 * t + 12 * c4 * t**2
    j = 6 * c3 + 24 * c4 * t
    return p, v, a, j


@pytest.mark.parametrize("target,duration,steps", [((0.02, 0.0, -0.60), 0.5, 37),      # slow, decelerating
                                                   ((0.12, -0.05, -0.62), 0.35, 20)])  # fast, near peak speed
def test_stop_is_a_planned_stop_within_the_limits(fw, rig, target, duration, steps):
    T = rig.control_period_s
    lim = {x.name: float(x.value) for x in limits(rig)}
    scale = np.array([lim["REF_V_MAX"], lim["REF_A_MAX"], lim["REF_J_MAX"]])
    motion = fw.motion(START, epoch=EPOCH)
    assert motion.submit(pr.encode_move(0, target, duration, False, epoch=EPOCH)) == "TPM_OK"
    assert motion.submit(pr.encode_move(1, START, duration, False, epoch=EPOCH)) == "TPM_OK"
    for _ in range(steps):
        motion.step()
    d = np.subtract(target, START)
    seg = fw.segment_eval(START, d, duration, float(motion.t_in_segment_s))   # where the next step would be
    assert motion.submit(pr.encode_stop(2, epoch=EPOCH)) == "TPM_OK"
    assert motion.ramp_active == 1 and motion.count == 0
    D = float(motion.ramp_duration_s)
    n = int(round(D / T))
    tol = 1e-9 if fw.precision == "double" else 1e-4
    assert n >= 1 and abs(n * T - D) <= 1e-12 + tol * D
    carts = []
    for k in range(n + 3):
        cart, ref, _ = motion.step()
        carts.append(cart)
        assert np.all(np.abs(ref[:, 1:]) <= scale * (1 + 1e-9)), (k, ref)
    # Continuous with the segment in position, velocity and acceleration at the STOP.
    assert np.allclose(carts[0][:3], seg[:3], atol=tol, rtol=tol)
    # The ramp is the quartic along the segment's line (numpy's own coefficients).
    sigma = np.asarray(motion.ramp_sigma)
    for k in range(n):                 # step n is the rest (the ramp's end jerk then drops to 0)
        rates = quartic(sigma, D, k * T)
        want = np.array([np.asarray(START) + rates[0] * d] + [r * d for r in rates[1:]])
        assert np.allclose(carts[k], want, atol=tol * 10, rtol=tol), k
    # It comes to rest where the tail says, and stays.
    rest = np.asarray(START) + quartic(sigma, D, D)[0] * d
    assert np.allclose(motion.tail_m, rest, atol=tol)
    for cart in carts[n:]:
        assert np.array_equal(cart[0], motion.tail_m) and not np.any(cart[1:])
    # The link model plans the same stop (its own numpy quartic and the reference kinematics).
    model = pr.LinkModel(START, T, rig=rig, epoch=EPOCH)
    D_model, rest_model = model.plan_stop(START, d, sigma)
    assert int(round(D_model / T)) == n
    assert np.allclose(rest_model, motion.tail_m, atol=tol)
    # The shortest in whole periods: one period less breaks a limit (dense numpy check).
    if n > 1:
        from tpmgen.trajectory import _joint_rates

        tt = np.linspace(0.0, (n - 1) * T, 2001)
        s, ds, dds, ddds = quartic(sigma, (n - 1) * T, tt)
        refs = _joint_rates(rig)(np.asarray(START)[None, :] + s[:, None] * d, ds[:, None] * d, dds[:, None] * d,
                                 ddds[:, None] * d)
        assert np.max(np.abs(refs[..., 1:]) / scale) > 0.98
