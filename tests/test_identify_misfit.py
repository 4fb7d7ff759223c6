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


def test_noise_floors_against_a_simulated_double_integrator():
    # The floors' formula against Monte Carlo: white accelerations (the pressures' noise in the
    # force) integrated twice plus the encoder's noise, each run's start fitted (residual) or
    # read from the encoder (free run).
    rig = config.load_rig(None)
    mass, sigma_p, n = 3.0, 500.0, 40
    s_a = misfit._force_accel_noise(rig, mass, sigma_p)
    s_x = misfit.encoder_noise_m(rig)
    T = rig.control_period_s
    rng = np.random.default_rng(1)
    K = misfit._force_noise_kernel(n)
    B = np.vstack([np.ones(n), np.arange(n, dtype=float)]).T
    res = []
    for _ in range(400):
        x = T**2 * K @ rng.normal(0, s_a, n) + rng.normal(0, s_x, n)
        coef, *_ = np.linalg.lstsq(B, x, rcond=None)
        res.append(x - B @ coef)
    mc = math.sqrt(np.mean(np.square(res)))
    floor = misfit.residual_floor(rig, [(0, n)] * 5, lambda a: mass, sigma_p)
    assert abs(mc / floor - 1.0) < 0.08, (mc, floor)
