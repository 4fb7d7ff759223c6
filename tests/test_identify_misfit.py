"""identify fit's model check (tpmgen.identify.misfit) and the coupled mechanism's known terms
of the mechanics fit (tpmgen.identify.coupling_terms)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from tpmgen import config
from tpmgen.identify import coupling_terms, misfit


def test_coupling_terms_are_the_row_of_the_platforms_dynamics():
    # Independent of the symbolic layer: the pose's Jacobian and acceleration by finite
    # differences of the forward kinematics along a quadratic motion q(t) = q0 + v t + a t^2 / 2.
    # Row i of the platform's dynamics, m_P [J^T (P'' + g e_z)]_i, must be m_r q_i'' + f_e.
    from tpmgen.reference.kinematics import kinematics

    rig = config.load_rig(None)
    kin = kinematics(rig)
    m_p = float(rig.platform.mass_kg) + float(rig.payload.mass_kg)
    assert m_p > 0
    q0 = kin.ik(np.array([0.04, -0.03, -0.62]))
    v, acc = np.array([0.3, -0.2, 0.1]), np.array([4.0, -6.0, 2.5])
    period = rig.control_period_s
    t = np.arange(7) * period
    q = q0 + np.outer(t, v) + 0.5 * np.outer(t**2, acc)
    m_r, f_e = coupling_terms.terms(rig, SimpleNamespace(t=t, x=q))
    k, h, d = 3, 1e-4, 1e-6
    qk = q0 + v * t[k] + 0.5 * acc * t[k] ** 2
    J = np.column_stack([(kin.fk(qk + d * e) - kin.fk(qk - d * e)) / (2 * d) for e in np.eye(3)])
    pose = (lambda s: kin.fk(q0 + v * s + 0.5 * acc * s**2))
    p_dd = (pose(t[k] + h) - 2 * pose(t[k]) + pose(t[k] - h)) / h**2
    row = m_p * J.T @ (p_dd + np.array([0.0, 0.0, 9.80665]))
    np.testing.assert_allclose(m_r[k], m_p * np.diag(J.T @ J), rtol=1e-6)
    np.testing.assert_allclose(m_r[k] * acc + f_e[k], row, rtol=1e-4, atol=1e-3)
    # Without the platform the terms vanish (the decoupled fit, bit for bit).
    from rigtext import identified_model_twin_text

    ideal = config.parse_rig(identified_model_twin_text(), "ideal.toml")
    zr, zf = coupling_terms.terms(ideal, SimpleNamespace(t=t, x=q))
    assert not zr.any() and not zf.any()


def _simulated(n, T, decay, accelerations, v0=0.0):
    """Positions of v_(m+1) = decay v_m + T a_m, x_(j+1) = x_j + T v_j from rest (or v0)."""
    x, v, out = 0.0, v0, []
    for j in range(n):
        out.append(x)
        x, v = x + T * v, decay * v + T * accelerations[j]
    return np.array(out)


def test_noise_floors_against_a_simulated_double_integrator():
    # The residual floor's formula against Monte Carlo: white accelerations (the pressures' noise
    # in the force) integrated twice, the velocity damped by the viscous friction, plus the
    # encoder's noise; each run's start (position, velocity) fitted by least squares.
    rig = config.load_rig(None)
    mass, sigma_p, n = 3.0, 500.0, 40
    s_a = misfit._force_accel_noise(rig, mass, sigma_p)
    s_x = misfit.encoder_noise_m(rig)
    T = rig.control_period_s
    rng = np.random.default_rng(1)
    for viscous in (0.0, 60.0):
        decay = math.exp(-T * viscous / mass)
        B = np.vstack([np.ones(n), _simulated(n, T, decay, np.zeros(n), v0=1.0)]).T
        res = []
        for _ in range(400):
            x = _simulated(n, T, decay, rng.normal(0, s_a, n)) + rng.normal(0, s_x, n)
            coef, *_ = np.linalg.lstsq(B, x, rcond=None)
            res.append(x - B @ coef)
        mc = math.sqrt(np.mean(np.square(res)))
        still = SimpleNamespace(x=np.zeros((n, 3)))      # at rest: the sample jitter adds nothing
        floor = misfit.residual_floor(rig, [(still, 0, np.arange(n))] * 5, lambda a: (mass, viscous), sigma_p)
        assert abs(mc / floor - 1.0) < 0.08, (viscous, mc, floor)


def test_the_sensors_lag_and_offset_come_out_of_the_readings():
    # A chamber pressure linear over each control period (random slopes), read through the
    # filter as the twin's plant runs it (exact update once a sub-step with the pressure linear
    # over the sub-step; written here from docs/twin.md) plus the offset: mapped back to within a
    # small share of the per-period change.
    from tpmgen.identify import sensor_terms
    from tpmgen.identify.logs import Log

    rig = config.load_rig(None)
    f_p, offset = float(rig.sensors.pressure_bandwidth_hz), float(rig.sensors.pressure_offset_pa)
    assert f_p > 0 and offset != 0
    T, n_sub = rig.control_period_s, rig.sampling.plant_substeps
    h = T / n_sub
    g = 1.0 - math.exp(-2.0 * math.pi * f_p * h)
    rng = np.random.default_rng(3)
    steps = rng.normal(0.0, 2e4, 200)            # Pa per period
    p = 4e5 + np.concatenate([[0.0], np.cumsum(steps)])
    y, read = p[0], [p[0] + offset]
    for k in range(1, p.size):
        for j in range(1, n_sub + 1):
            p0 = p[k - 1] + (p[k] - p[k - 1]) * (j - 1) / n_sub
            p1 = p[k - 1] + (p[k] - p[k - 1]) * j / n_sub
            y += (p0 - y) * g + (p1 - p0) * (1.0 - g / (2.0 * math.pi * f_p * h))
        read.append(y + offset)
    read = np.array(read)
    cols = np.column_stack([read] * 3)
    lg = Log("synthetic.csv", np.arange(p.size) * T, np.zeros((p.size, 3)), np.zeros((p.size, 3)), cols, cols)
    back = sensor_terms.chamber_pressures(rig, lg).pa[:, 0]
    raw_err = np.abs(read - offset - p)[5:]
    err = np.abs(back - p)[5:]
    assert err.max() < 0.01 * np.abs(steps).mean(), (err.max(), raw_err.max())
    assert raw_err.mean() > 20 * err.mean()       # the lag was there to take out
