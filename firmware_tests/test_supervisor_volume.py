"""The supervisor's volume check (docs/safety.md, "The volume check"): a piston that moves while
the encoder reads it still leaves -v (P_a + P_b) out of the chambers' inflows, so the opening
the pressures imply falls short of the command's on the side of zero."""

from __future__ import annotations

import math

import pytest

from tpmgen.reference.supervisor import flow_check_functions
from tpmgen.symbolic import supervisor_flow as sf

from test_supervisor_flow import _flow_fn


def _chambers_over_one_period(rig, u, v, x=0.2, pa=3.2e5, pb=4.1e5, n=2000):
    """eq 20 (a numpy transcription, fine Euler steps over one period) at opening u and piston
    speed v: the pressures at the start and the end, and G, the flow functions at the midpoint."""
    pn_, va = rig.pneumatics, rig.valve
    k, Ps, Pe, Ts, D, l = (pn_.specific_heat_ratio, pn_.supply_pressure_pa, pn_.exhaust_pressure_pa,
                           pn_.supply_temperature_k, pn_.dead_length_m, rig.geometry.stroke_m)
    c0 = math.sqrt(k / pn_.gas_constant_j_per_kg_k * (2 / (k + 1)) ** ((k + 1) / (k - 1)))
    G = pn_.gas_constant_j_per_kg_k * Ts * pn_.discharge_coefficient * c0 * va.full_open_area_m2 / rig.piston_area_m2
    T = rig.control_period_s

    def flows(pa, pb):
        if u >= 0:
            return Ps * _flow_fn(pa / Ps, k) / math.sqrt(Ts), pb * _flow_fn(Pe / pb, k) / math.sqrt(Ts)
        return pa * _flow_fn(Pe / pa, k) / math.sqrt(Ts), Ps * _flow_fn(pb / Ps, k) / math.sqrt(Ts)

    pa0, pb0 = pa, pb
    for _ in range(n):
        fa, fb = flows(pa, pb)
        dpa = -k * (v * pa - G * fa * u) / (x + D)
        dpb = k * (v * pb - G * fb * u) / (l - x + D)
        pa, pb, x = pa + dpa * T / n, pb + dpb * T / n, x + v * T / n
    fa, fb = flows((pa + pa0) / 2, (pb + pb0) / 2)
    return (pa0, pb0, pa, pb), G, fa + fb


@pytest.mark.parametrize("u,v", [(-0.1, -0.3), (0.12, 0.4)])
def test_an_unseen_stroke_falls_short_on_the_side_of_zero(rig, u, v):
    """The piston moves at v (the valve's direction) while the encoder reads 0.2 m twice: u^ is
    u - v (P_a + P_b) / (G (f_a + f_b)) (to the discretisation), the volume check's one-sided
    deviation from the command's range [u, u] (widened by the gain error to [u / 1.5, 1.5 u]) is
    (1 - lam) (|u / 1.5| - |u^|) > 0; with the piston still it is negative (no latch)."""
    flow, _ = flow_check_functions(rig)
    lam = math.exp(-rig.control_period_s / sf.VOLUME_TAU_S)
    c = 1.0 + sf.FLOW_GAIN_ERROR
    for speed in (v, 0.0):
        (pa0, pb0, pa, pb), G, phi = _chambers_over_one_period(rig, u, speed)
        u_hat, _, _, vol, vol_bound = (float(o) for o in flow(0.2, 0.2, pa, pb, pa0, pb0, u, u, 0.0, 0.0))
        expected = u - speed * (pa + pa0 + pb + pb0) / 2 / (G * phi)
        assert u_hat == pytest.approx(expected, abs=0.01 * abs(u) + 1e-3)
        near = u / c                     # the range's end on the side of zero
        assert vol == pytest.approx((1 - lam) * (abs(near) - abs(u_hat)), rel=1e-9)
        assert vol_bound > 0.0
        if speed == 0.0:
            assert vol < 0.0
        else:
            assert vol > 0.0
    # Inside a range that spans zero the deviation is negative (the command may ask for no flow:
    # nothing to fall short of); the flow check's deviation is its positive part; an encoder that
    # changed restarts the low-pass at 0.
    (pa0, pb0, pa, pb), _, _ = _chambers_over_one_period(rig, u, v)
    out = [float(o) for o in flow(0.2, 0.2, pa, pb, pa0, pb0, -abs(u), abs(u), 0.0, 0.0)]
    assert out[3] < 0.0 and out[1] == 0.0
    assert float(flow(0.2 + 1e-6, 0.2, pa, pb, pa0, pb0, u, u, 0.0, 0.5)[3]) == 0.0


def test_the_volume_bound_is_the_noise_and_the_leakage(rig):
    """N_volume, typed from its derivation: FLOW_SIGMAS standard deviations of the low-passed
    (VOLUME_TAU_S) noise of n_a - n_b at three times the rig's pressure noise, plus twice the
    rig's leakage at the full pressure span (piston twice, atmosphere, the valve's lands twice)."""
    pn_, cyl, va = rig.pneumatics, rig.cylinder, rig.valve
    T = rig.control_period_s
    lam = math.exp(-T / sf.VOLUME_TAU_S)
    V = rig.geometry.stroke_m + 1.5 * pn_.dead_length_m
    sigma = 3.0 * rig.sensors.pressure_noise_std_pa
    noise = 5.0 * math.sqrt(2.0) * V / (pn_.specific_heat_ratio * T) * sigma * (1 - lam) * math.sqrt(2 / (1 + lam))
    leak = 2.0 * pn_.gas_constant_j_per_kg_k * pn_.chamber_temperature_k * (
        2 * cyl.piston_leak_kg_per_s_pa + cyl.atmosphere_leak_kg_per_s_pa + 2 * va.null_leakage_kg_per_s_pa) * (
        pn_.supply_pressure_pa - pn_.exhaust_pressure_pa) / rig.piston_area_m2
    consts = sf.constants(rig)
    assert consts[sf.noise_volume] == pytest.approx(noise + leak, rel=1e-12)
    assert consts[sf.volume_ratio] == pytest.approx((noise + leak) / consts[sf.noise_flow], rel=1e-12)
    assert consts[sf.lam_v] == pytest.approx(lam, rel=1e-15)
