"""The plant's and the sensors' formula blocks against transcriptions typed from
docs/model.md and the paper: the blocks are evaluated as the reference evaluates them (the
C's blocks, tpmgen.model.numeric.block_function), the expected values are plain numpy."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from tpmgen.model import formulas as model_blocks
from tpmgen.config import load_rig, parse_rig
from tpmgen.reference.plant import Plant, initial_state
from tpmgen.model import numeric

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_pneumatics import _eq20, _random_states  # noqa: E402  (eq 20-24 typed from the paper)
from rigtext import default_with_only  # noqa: E402

RIG = load_rig()
VA = RIG.valve
# eq 20-24 with the default rig's valve (second-order spool, null leakage) and seal leakage:
# the plant the eq 20 check below describes (tests/rigtext.py names the effects).
EQ20_RIG = parse_rig(default_with_only("latency", "spool", "null_leakage", "cylinder_leakage"), "eq20-valve-leakage.toml")


def _blocks():
    return {b.name: b for b in model_blocks.all_blocks(RIG)}


def _half_span(volts, va=VA):
    return (va.voltage_max_v - va.voltage_centre_v) if volts >= va.voltage_centre_v else (va.voltage_centre_v - va.voltage_min_v)


def _dead_zone_fraction(va=VA):
    return va.dead_zone_v / min(va.voltage_max_v - va.voltage_centre_v, va.voltage_centre_v - va.voltage_min_v)


def _opening(spool, va=VA):
    """docs/model.md: zero inside the overlap |s| <= d, then linear to +-1."""
    d = _dead_zone_fraction(va)
    return math.copysign(max(0.0, abs(spool) - d) / (1.0 - d), spool)


@pytest.mark.oracle("eq 20", "eq 21", "eq 22", "eq 23", "eq 24", "b:plant_mode_rates_expr", by="numpy transcription")
def test_plant_rates_are_eq20_through_the_valve_and_the_spool_lag():
    """The simulated actuator's five rates in its own friction mode: eq 20-24 (typed from the
    paper in tests/test_pneumatics.py) at the opening the spool gives through the dead zone,
    and the spool's first-order lag (s_cmd(V) - s)/tau or the twin's second-order spool. Run on
    the rig with exactly the effects this describes: the default rig's valve (spool, null
    leakage) and seal leakage on eq 20-24, with eq 24's constant friction (the default's friction
    map is checked in tests/test_twin_friction.py) and a fixed moving mass."""
    rig = EQ20_RIG
    va = rig.valve
    plant = Plant(rig, noise=False)
    X, _ = _random_states(rig, 600, seed=41)
    rng = np.random.default_rng(4)
    X[:60, 1] = 0.0                                     # stuck and breakaway states
    spools = rng.uniform(-1.0, 1.0, len(X))
    spools[:40] = rng.uniform(-1, 1, 40) * _dead_zone_fraction(va)   # inside the overlap
    volts = rng.uniform(-0.5, 10.5, len(X))
    worst = 0.0
    for x, s, v in zip(X, spools, volts):
        rate = float(np.random.default_rng(len(x) + int(1e6 * abs(s))).normal(0, 200.0))
        state = [*x, s, rate]
        got = np.array(plant._rates(state, v, plant.mode(state)))
        # The twin's leakage (cylinder and valve null leakage, checked against their formulas in
        # tests/test_twin_leakage.py and tests/test_twin_null_leakage.py) is added after eq 20.
        got[2:4] -= np.array([float(r) for r in plant._leak_fn(x[0], x[2], x[3], plant.supply_pa)])
        u = _opening(s, va)
        want = _eq20(rig, x[None, :], np.array([u]))[0]
        s_cmd = min(1.0, max(-1.0, (v - va.voltage_centre_v) / _half_span(v, va)))
        scale = np.array([abs(x[1]) + 1e-300, 1e3, 1e8, 1e8])
        worst = max(worst, float(np.max(np.abs(got[:4] - want) / scale)))
        if va.natural_frequency_hz > 0.0:     # the second-order spool, typed from docs/twin.md
            w = 2 * np.pi * va.natural_frequency_hz
            assert got[4] == rate
            assert got[5] == pytest.approx(w**2 * (s_cmd - s) - 2 * va.damping_ratio * w * rate, rel=1e-13, abs=1e-8)
        else:
            assert got[4] == pytest.approx((s_cmd - s) / va.time_constant_s, rel=1e-13, abs=1e-10)
    assert worst < 1e-12, worst


@pytest.mark.oracle("b:plant_dead_zone_edges_expr", by="numpy transcription")
def test_dead_zone_edges_are_the_spool_minus_and_plus_the_overlap():
    plant = Plant(RIG, noise=False)
    d = _dead_zone_fraction()
    for s in (-0.7, -0.02, 0.0, 0.013, 0.5):
        lo, hi = (float(e) for e in plant._edges_fn(s))
        assert lo == pytest.approx(s - d, abs=1e-15) and hi == pytest.approx(s + d, abs=1e-15)


@pytest.mark.oracle("b:plant_rest_pressure_expr", by="numpy transcription")
def test_rest_pressure_is_the_mean_of_supply_and_exhaust():
    fn = numeric.block_function(_blocks()["plant_rest_pressure_expr"])
    p = RIG.pneumatics
    for ps, pe in ((p.supply_pressure_pa, p.exhaust_pressure_pa), (7e5, 1.2e5)):
        (rest,) = fn(ps, pe)
        assert float(rest) == 0.5 * (ps + pe)
    assert np.all(initial_state(RIG)[:, 2:4] == 0.5 * (p.supply_pressure_pa + p.exhaust_pressure_pa))


@pytest.mark.oracle("b:plant_stick_expr", "eq 24", by="numpy transcription")
def test_stick_margin_and_breakaway_direction():
    fn = numeric.block_function(_blocks()["plant_stick_expr"])
    area, ks = RIG.piston_area_m2, RIG.pneumatics.static_friction_n
    for pa, pb in ((3e5, 3e5), (3.2e5, 3e5), (3e5, 4.5e5), (5.9e5, 1.1e5)):
        margin, direction = (float(v) for v in fn(pa, pb, area, ks, 0.0, RIG.pneumatics.exhaust_pressure_pa))
        force = area * (pa - pb)
        assert margin == pytest.approx(ks - abs(force), rel=1e-13, abs=1e-12)
        assert direction == (np.sign(force) if force != 0 else direction)


@pytest.mark.oracle("b:pressure_expr", "b:encoder_expr", by="analytic (rounding to the step)")
def test_sensor_readings_round_to_their_steps():
    b = _blocks()
    enc = numeric.block_function(b["encoder_expr"])
    prs = numeric.block_function(b["pressure_expr"])
    res_x, res_p = RIG.sensors.encoder_resolution_m, RIG.sensors.pressure_resolution_pa
    rng = np.random.default_rng(8)
    for x in rng.uniform(0.0, 0.5, 200):
        (r,) = enc(x)
        assert abs(float(r) - x) <= res_x / 2 * (1 + 1e-9) and float(r) == pytest.approx(round(x / res_x) * res_x, abs=1e-15)
    for p in rng.uniform(1e5, 6e5, 200):
        (r,) = prs(p)
        assert abs(float(r) - p) <= res_p / 2 * (1 + 1e-9)
        assert float(r) / res_p == pytest.approx(round(float(r) / res_p), abs=1e-6)


@pytest.mark.oracle("b:normal_pair_expr", by="numpy transcription (Box-Muller)")
def test_normal_pair_is_box_muller():
    fn = numeric.block_function(_blocks()["normal_pair_expr"])
    for u1, u2 in ((0.3, 0.7), (1e-9, 0.25), (0.999, 0.5)):
        z0, z1 = (float(v) for v in fn(u1, u2))
        r = math.sqrt(-2.0 * math.log(u1))
        assert z0 == pytest.approx(r * math.cos(2 * math.pi * u2), rel=1e-13, abs=1e-15)
        assert z1 == pytest.approx(r * math.sin(2 * math.pi * u2), rel=1e-13, abs=1e-15)


@pytest.mark.oracle("b:quintic_segment_expr", by="numpy transcription (10 s^3 - 15 s^4 + 6 s^5)")
def test_quintic_segment():
    fn = numeric.block_function(_blocks()["quintic_segment_expr"])
    p0, d, T = np.array([0.01, -0.02, -0.6]), np.array([0.1, 0.05, -0.03]), 1.7
    for t in (0.0, 0.3, 0.85, 1.2, 1.7):
        out = np.array([float(v) for v in fn(t, T, *p0, *d)]).reshape(4, 3)
        s = t / T
        want = (p0 + (10 * s**3 - 15 * s**4 + 6 * s**5) * d,
                (30 * s**2 - 60 * s**3 + 30 * s**4) / T * d,
                (60 * s - 180 * s**2 + 120 * s**3) / T**2 * d,
                (60 - 360 * s + 360 * s**2) / T**3 * d)
        np.testing.assert_allclose(out, np.array(want), rtol=1e-12, atol=1e-14)


@pytest.mark.oracle("eq 13-19", "b:fk_expr", by="numpy transcription (eq 17-19 as printed, the singularity scale)")
def test_forward_kinematics_block_outputs():
    """fk_expr's six outputs: S = Q1 Q2 + Q2 Q3 + Q1 Q3, the scale |S| is compared with
    (Q1^2 + Q2^2 + Q3^2 + R1^2, docs/paper-corrections.md), eq 19's radicand and x_p, y_p,
    z_p from eq 17-19 as printed (x_p through y_p), Q_i = joint offset + x1_i - R2."""
    g = RIG.geometry
    fn = numeric.block_function(_blocks()["fk_expr"])
    R1, R2 = g.link_length_m, g.platform_radius_m
    rng = np.random.default_rng(19)
    for q in rng.uniform(0.0, g.stroke_m, (50, 3)):
        S_, scale, radicand, x, y, z = (float(v) for v in fn(*q))
        Q1, Q2, Q3 = g.joint_offset_m + q - R2
        S = Q1 * Q2 + Q2 * Q3 + Q1 * Q3
        yp = -((Q3**2 - Q1**2) * (2 * Q1 + Q2) + (Q1**2 - Q2**2) * (2 * Q1 + Q3)) / (2 * math.sqrt(3) * S)
        xp = (yp * math.sqrt(3) * Q2 + Q1**2 - Q2**2) / (2 * Q1 + Q2)
        rad = R1**2 - (xp - Q1) ** 2 - yp**2
        assert S_ == pytest.approx(S, rel=1e-13)
        assert scale == pytest.approx(Q1**2 + Q2**2 + Q3**2 + R1**2, rel=1e-13)
        assert radicand == pytest.approx(rad, rel=1e-11, abs=1e-14)
        assert (x, y) == (pytest.approx(xp, abs=1e-13), pytest.approx(yp, abs=1e-13))
        assert z == pytest.approx(-math.sqrt(rad), abs=1e-13)
