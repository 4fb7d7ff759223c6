"""The sensors' noise propagated through the smooth law into S, u and the valve voltage, from
the rig and the gains alone (docs/controller.md, "Gains derived from the rig", "The noise
floor"): the linear part of the command's chatter, which no gain of the loop's shape removes,
only its loop gain and dead-zone blend scale.

The chain (docs/controller.md, steps 1-3 and 5a, 6): eq 53's differences of the encoder
reading, the pressure acceleration A (P_a - P_b) / M (its moving branch) and its correction
blend, S = c1 e + c2 e' + e'' + z; u = (du/dS) S with the law's small-signal slope inside the
adaptation dead band (the fuzzy part's and the switching term's; eq 48 adds nothing there);
V = (V_max - V_c) ((1 - d) + d / b) u inside the dead-zone blend |u| < b. White noise of the
sensors' variance: sigma_p^2 + q_p^2 / 12 on each chamber, q_e^2 / 12 on the encoder (plus
the jitter's counts^2 q_e^2 when the rig draws encoder jitter)."""

from __future__ import annotations

import math
from collections.abc import Mapping

HIGH_FREQUENCY_HZ = 20.0     # the chatter metric's band (tpmgen.sim.chatter.HIGH_FREQUENCY_HZ)
RESPONSE_SAMPLES = 256


def _shared(rig) -> dict[str, float]:
    from tpmgen.symbolic.controller import gain_values

    return {str(k): float(v) for k, v in gain_values(rig).items()}


def _gain(gains, name: str) -> float:
    return float(gains[name] if isinstance(gains, Mapping) else getattr(gains, name))


def surface_impulse_responses(gains, law: str, T: float, n: int) -> dict:
    """Impulse responses (n samples) of S to the encoder reading (per m) and to P_a (per Pa),
    from the gains alone (a mapping, or a struct with the gains as attributes): eq 53's
    difference filter, the pressure acceleration (its moving branch, |v| >= v_stick) and its
    correction blend, e = x_d - x, S = c1 e + c2 e' + e'' (+ the smooth law's integral z,
    unclamped), with the surface gains of ``law``. A transcription of docs/controller.md, steps
    1-3, independent of the generated C; P_b's response is P_a's with the sign changed."""
    import numpy as np

    def g(name):
        return _gain(gains, name)

    a = g("filter_pole")
    b = (1.0 - a) / 2.0
    c0 = 0.0
    if law == "smc":
        c1, c2, w, lam, k = g("c1_smc"), g("c2_smc"), g("w_pa_smc"), g("lam_pa_smc"), g("k_pa_smc")
    elif law == "ait2fc-stfsmc-smooth":
        c1, c2, w, lam, k, c0 = g("c1_sm"), g("c2_sm"), g("w_pa"), g("lam_pa"), g("k_pa"), g("c0_sm")
    else:
        c1, c2, w, lam, k = g("c1"), g("c2"), g("w_pa"), g("lam_pa"), g("k_pa")
    A, M, Kf = g("area_est"), g("m_est"), g("fv_est")
    out = {}
    for source in ("encoder", "P_a"):
        x, p = np.zeros(n), np.zeros(n)
        (x if source == "encoder" else p)[0] = 1.0
        s = np.zeros(n)
        x_prev = v_raw_prev = v_prev = a_raw_prev = a_prev = a_corr = z = 0.0
        for i in range(n):
            v_raw = (x[i] - x_prev) / T
            v = a * v_prev + b * (v_raw + v_raw_prev)
            a_raw = (v - v_prev) / T
            acc53 = a * a_prev + b * (a_raw + a_raw_prev)
            x_prev, v_raw_prev, v_prev, a_raw_prev, a_prev = x[i], v_raw, v, a_raw, acc53
            a_model = (A * p[i] - Kf * v) / M
            a_corr = lam * a_corr + (1.0 - lam) * (acc53 - a_model)
            acc = (1.0 - w) * acc53 + w * (a_model + k * a_corr)
            z = z + T * c0 * (-x[i])
            s[i] = c1 * (-x[i]) + c2 * (-v) + (-acc) + z
        out["S_per_encoder" if source == "encoder" else "S_per_pa"] = s
    out["gains"] = {"c1": c1, "c2": c2, "c0": c0, "pole": a, "w_pa": w, "lam_pa": lam, "k_pa": k,
                    "A": A, "M": M, "Kf": Kf}
    return out


def s_responses(rig, gains: dict[str, float]):
    """Impulse responses of the smooth law's S (RESPONSE_SAMPLES samples) to the encoder
    reading (per m) and to P_a (per Pa); P_b's is P_a's with the sign changed."""
    chain = surface_impulse_responses(_shared(rig) | dict(gains), "ait2fc-stfsmc-smooth",
                                      rig.control_period_s, RESPONSE_SAMPLES)
    return chain["S_per_encoder"], chain["S_per_pa"]


def power_above(h, T: float) -> float:
    """Sum of h^2's share above HIGH_FREQUENCY_HZ (white input of unit variance per sample:
    the output's variance in that band)."""
    import numpy as np

    H = np.fft.rfft(h)
    f = np.fft.rfftfreq(h.size, T)
    weight = np.where((f == 0) | (np.isclose(f, 0.5 / T)), 1.0, 2.0)
    return float(np.sum(weight[f > HIGH_FREQUENCY_HZ] * np.abs(H[f > HIGH_FREQUENCY_HZ]) ** 2) / h.size)


def sensor_variances(rig) -> tuple[float, float]:
    """(encoder m^2, each chamber Pa^2): white noise of the sensors' quantisation and noise."""
    se = rig.sensors
    q_e = se.encoder_resolution_m
    jitter = getattr(se, "encoder_jitter_counts", 0.0) or 0.0
    var_e = q_e**2 / 12 + (jitter * q_e) ** 2
    var_p = se.pressure_noise_std_pa**2 + se.pressure_resolution_pa**2 / 12
    return var_e, var_p


def s_noise(rig, gains: dict[str, float]) -> dict[str, float]:
    """RMS of S above 20 Hz from the encoder and from both chambers (m/s^2)."""
    h_e, h_p = s_responses(rig, gains)
    var_e, var_p = sensor_variances(rig)
    T = rig.control_period_s
    enc = math.sqrt(power_above(h_e, T) * var_e)
    prs = math.sqrt(2.0 * power_above(h_p, T) * var_p)
    return {"s_encoder_m_per_s2": enc, "s_pressure_m_per_s2": prs, "s_total_m_per_s2": math.hypot(enc, prs)}


def small_signal_slope(rig, gains: dict[str, float], fuzzy_slope: float) -> float:
    """du/dS inside the adaptation dead band: the fuzzy part's g_u sigma and the switching
    term's rho_max / Phi_sw (s^2/m)."""
    return gains["g_u_sm"] * fuzzy_slope + gains.get("rho_max_sm", rig.controller.smooth.rho_max) / gains["phi_sw_sm"]


def inversion_slope(rig, blend: float) -> float:
    """The dead-zone inversion's slope inside its blend, (1 - d) + d / b (1 without it)."""
    from tpmgen.controller_config import dead_zone_fraction

    d = dead_zone_fraction(rig) if rig.controller.output.dead_zone_compensation else 0.0
    return (1.0 - d) + d / blend


def linear_floor(rig, gains: dict[str, float], fuzzy_slope: float) -> dict[str, float]:
    """The chain's figures: S's noise above 20 Hz, du/dS, u's noise, the inversion's slope and
    the command's RMS above 20 Hz in volts inside the blend (the slow parts of a path).
    ``fuzzy_slope``: the rule layout's small-signal slope (tpmgen.sim.gain_derive.fuzzy_slope)."""
    g = dict(gains)
    g.setdefault("rho_max_sm", rig.controller.smooth.rho_max)
    sn = s_noise(rig, g)
    k = small_signal_slope(rig, g, fuzzy_slope)
    u = k * sn["s_total_m_per_s2"]
    inv = inversion_slope(rig, g["u_blend_sm"])
    va = rig.valve
    span = va.voltage_max_v - va.voltage_centre_v
    return sn | {"du_dS_s2_per_m": k, "u_noise": u, "inversion_slope": inv, "v_noise_v": span * inv * u}
