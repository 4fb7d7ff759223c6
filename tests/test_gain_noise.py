"""The sensors' noise propagated into S and the command (tpmgen.sim.gain_noise): the impulse
responses' first samples typed from docs/controller.md's steps 1-3, the band power against the
chatter metric's own spectrum of a white-noise run, and the floor's parts."""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen import config
from tpmgen.sim import chatter, gain_noise
from tpmgen.sim import gain_derive as gd


@pytest.fixture(scope="module")
def rig():
    return config.load_rig("default")


@pytest.fixture(scope="module")
def gains(rig):
    return gain_noise._shared(rig) | gd._smooth_gains(rig)


def test_first_samples_follow_the_measurement_path(rig, gains):
    h_e, h_p = gain_noise.s_responses(rig, gains)
    T, g = rig.control_period_s, gains
    A, M, lam, k = g["area_est"], g["m_est"], g["lam_pa"], g["k_pa"]
    assert g["w_pa"] == 1.0 and g["filter_pole"] == 0.0      # the default's path, typed below
    # One Pa on P_a: a_model = A / M, a_corr = (1 - lam)(0 - A / M), e'' = -(a_model + k a_corr).
    assert h_p[0] == pytest.approx(-(A / M) * (1 - k * (1 - lam)), rel=1e-12)
    # One metre on the encoder: v = (1/T) / 2 (eq 53 with pole 0), acc53 = v / T / 2,
    # a_model = -K_f v / M, S = -c1 - c2 v - (a_model + k (1 - lam)(acc53 - a_model)) - 0 + T c0 (-1).
    v = 0.5 / T
    acc53 = 0.5 * v / T
    a_model = -g["fv_est"] * v / M
    acc = a_model + k * (1 - lam) * (acc53 - a_model)
    assert h_e[0] == pytest.approx(-g["c1_sm"] - g["c2_sm"] * v - acc - T * g["c0_sm"], rel=1e-12)


def test_band_power_matches_the_chatter_metric_on_white_noise(rig, gains):
    _, h_p = gain_noise.s_responses(rig, gains)
    T = rig.control_period_s
    rng = np.random.default_rng(7)
    w = rng.standard_normal(40000)
    s = np.convolve(w, h_p)[: w.size]
    rms_above, _ = chatter.high_frequency(s, T)
    assert rms_above == pytest.approx(np.sqrt(gain_noise.power_above(h_p, T)), rel=0.03)


def test_floor_parts(rig, gains):
    f = gain_noise.linear_floor(rig, gains, 0.04)      # any fuzzy slope: the floor is a product
    assert f["s_total_m_per_s2"] == pytest.approx(np.hypot(f["s_encoder_m_per_s2"], f["s_pressure_m_per_s2"]))
    d = 0.15 / 5.0
    assert f["inversion_slope"] == pytest.approx((1 - d) + d / gains["u_blend_sm"], rel=1e-12)
    assert f["v_noise_v"] == pytest.approx(5.0 * f["inversion_slope"] * f["du_dS_s2_per_m"] * f["s_total_m_per_s2"])
    # The pressure noise dominates S's: A sigma_p / M per chamber, sqrt(2) for two, less the blend.
    reach = gains["area_est"] * rig.sensors.pressure_noise_std_pa / gains["m_est"]
    assert 0.5 * np.sqrt(2) * reach < f["s_pressure_m_per_s2"] < np.sqrt(2) * reach
