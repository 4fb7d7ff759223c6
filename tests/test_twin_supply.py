"""The twin's supply droop (docs/twin.md, "Supply droop"): the valves' draw against eq 21-23
typed from the paper, the regulator's update against the analytic solution of its ODE, and
the plant's supply pressure; the pressure sensors' first-order lag."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tpmgen import config
from tpmgen.errors import ConfigError

G_REG, V_LINE = 2.8e-7, 5e-4


@pytest.fixture(scope="module")
def drooping(rig):
    return dataclasses.replace(rig, supply=dataclasses.replace(rig.supply, regulator_conductance_kg_per_s_pa=G_REG,
                                                               line_volume_m3=V_LINE))


def _flow_typed(rig, pa, pb, spool, ps):
    """eq 21-23 as printed (Cr, Ck from k), the opening from the dead zone, plus the null leakage."""
    p, v = rig.pneumatics, rig.valve
    k, R = p.specific_heat_ratio, p.gas_constant_j_per_kg_k
    cr = (2 / (k + 1)) ** (k / (k - 1))
    ck = math.sqrt(2 / (k - 1) * ((k + 1) / 2) ** ((k + 1) / (k - 1)))
    c0 = math.sqrt(k / R * (2 / (k + 1)) ** ((k + 1) / (k - 1)))

    def f(pr):
        return 1.0 if pr <= cr else (ck * math.sqrt(pr ** (2 / k) - pr ** ((k + 1) / k)) if pr < 1 else 0.0)

    d = v.dead_zone_v / min(v.voltage_max_v - v.voltage_centre_v, v.voltage_centre_v - v.voltage_min_v)
    u = math.copysign(min(1.0, max(0.0, abs(spool) - d) / (1 - d)), spool)
    chamber = pa if u >= 0 else pb
    open_path = p.discharge_coefficient * c0 * v.full_open_area_m2 * abs(u) * ps * f(chamber / ps) \
        / math.sqrt(p.supply_temperature_k)
    return open_path + v.null_leakage_kg_per_s_pa * (2 * ps - pa - pb)


@pytest.mark.oracle("eq 21", "eq 22", "eq 23", "b:plant_supply_flow_expr", by="numpy transcription")
def test_supply_flow_is_eq_22_23_from_the_supply(drooping):
    from tpmgen.reference.plant import _functions

    flow = _functions(drooping)[6]
    rng = np.random.default_rng(2)
    for _ in range(200):
        pa, pb = rng.uniform(1.0e5, 6.0e5, 2)
        spool = rng.uniform(-1.0, 1.0)
        ps = rng.uniform(4.5e5, 6.0e5)
        got = float(flow(pa, pb, spool, ps)[0])
        assert got == pytest.approx(_flow_typed(drooping, pa, pb, spool, ps), rel=1e-9, abs=1e-15)


@pytest.mark.oracle("b:plant_supply_update_expr", by="analytic solution of the linear ODE")
def test_supply_update_is_the_analytic_solution(drooping):
    """P_s' = k R T_s / V (G (P_set - P_s) - m): at a constant draw, n steps of the update are
    the exponential approach to the droop P_set - m / G with tau = V / (k R T_s G)."""
    from tpmgen.reference.plant import _functions

    update = _functions(drooping)[7]
    p = drooping.pneumatics
    tau = V_LINE / (p.specific_heat_ratio * p.gas_constant_j_per_kg_k * p.supply_temperature_k * G_REG)
    m, h, ps = 0.02, 5e-4, p.supply_pressure_pa
    settled = p.supply_pressure_pa - m / G_REG
    for n in range(1, 400):
        ps = float(update(ps, m, h)[0])
        want = settled + (p.supply_pressure_pa - settled) * math.exp(-n * h / tau)
        assert ps == pytest.approx(want, rel=1e-12)
    assert ps == pytest.approx(settled, abs=1.0)      # 400 steps = 19 tau: settled
    assert 1e-2 < tau < 2e-2


def test_plant_supply_droops_with_the_draw_and_holds_when_closed(drooping):
    from tpmgen.reference.plant import Plant

    plant = Plant(drooping, seed=1, noise=False)
    p_set = drooping.pneumatics.supply_pressure_pa
    for _ in range(4):                               # valves centred, in the dead zone: only the null leakage
        plant.step(np.full(3, 5.0))
    quiet = plant.supply_pa
    draws = []
    for _ in range(6):                               # all three fully open: chamber a fills from the supply
        draws.append(plant._supply_draw())
        plant.step(np.array([10.0, 10.0, 10.0]))
    # the lands' leak alone, 20 ms into the exponential approach to its droop
    p = drooping.pneumatics
    tau = V_LINE / (p.specific_heat_ratio * p.gas_constant_j_per_kg_k * p.supply_temperature_k * G_REG)
    leak_droop = plant._supply_flow_fn(3.5e5, 3.5e5, 0.0, p_set)[0] * 3 / G_REG
    assert p_set - quiet == pytest.approx(leak_droop * (1 - math.exp(-0.02 / tau)), rel=0.01)
    assert plant.supply_pa < p_set - 0.3e5           # a large draw: over 0.3 bar down
    assert plant.supply_pa > p_set - max(draws) / G_REG   # never below the quasi-static droop of the largest draw


def test_supply_keys_are_checked():
    """A bad value or an unknown key in [supply], set in the default rig's own table (it has
    one: the droop is on there) and in a rig that adds the table."""
    from rigtext import drop_table, edit_rig

    with_table = config.shipped_rig_text("default")
    assert "[supply]" in with_table
    for base in (with_table, drop_table(with_table, "supply")):
        for bad, key in ((("regulator_conductance_kg_per_s_pa", "-1e-7"), "supply.regulator_conductance_kg_per_s_pa"),
                         (("line_volume_m3", "0.0"), "supply.line_volume_m3"), (("volume", "1.0"), "supply.volume")):
            with pytest.raises(ConfigError) as exc:
                config.parse_rig(edit_rig(base, "supply", *bad), "rig.toml")
            assert key in str(exc.value) and "rig.toml" in str(exc.value)


@pytest.mark.oracle("b:plant_sensor_filter_expr", by="analytic first-order step response")
def test_pressure_sensor_lag_is_the_first_order_response(rig):
    """sensors.pressure_bandwidth_hz: a step of the chamber pressure reaches the reading as
    1 - exp(-2 pi f t) (noise off, the valve closed, no null leakage and no seal leakage: the
    chamber stays put); the reading adds the rig's zero-point offset to the lagged pressure."""
    from tpmgen.reference.plant import Plant

    f = 40.0
    lagged = dataclasses.replace(rig, sensors=dataclasses.replace(rig.sensors, pressure_bandwidth_hz=f),
                                 valve=dataclasses.replace(rig.valve, null_leakage_kg_per_s_pa=0.0),
                                 cylinder=dataclasses.replace(rig.cylinder, piston_leak_kg_per_s_pa=0.0,
                                                              atmosphere_leak_kg_per_s_pa=0.0),
                                 plant=dataclasses.replace(rig.plant, latency_s=0.0), hash=f"{rig.hash}-lag40")
    plant = Plant(lagged, noise=False, pistons_m=[0.25] * 3)
    rest = plant.state[0, 2]
    plant.state[:, 2] = rest + 0.5 * rig.pneumatics.static_friction_n / rig.piston_area_m2   # held by K_s
    step = plant.state[0, 2] - rest
    for n in range(1, 6):
        plant.step(np.full(3, 5.0))
        want = rest + step * (1 - math.exp(-2 * math.pi * f * n * rig.control_period_s))
        assert plant.sensed_pa[0][0] == pytest.approx(want, rel=1e-12)
        res = rig.sensors.pressure_resolution_pa
        assert abs(plant.measure()[0, 1] - (want + lagged.sensors.pressure_offset_pa)) <= res
    assert plant.state[0, 1] == 0.0                   # stuck: the chamber pressure did not move


@pytest.mark.oracle("b:plant_sample_lag_expr", by="formula typed from the docs, on a replayed noise stream")
def test_sample_timing_jitter_reads_the_state_of_an_earlier_substep(rig):
    """sensors.sample_jitter_s: each reading is of the state lag = min(floor(|n| sigma / h + 1/2),
    N - 1) sub-steps before the period's end, n the plant stream's next normal (replayed here)."""
    from tpmgen.reference.noise import GaussianNoise
    from tpmgen.reference.plant import Plant

    sigma = 1.5e-3
    jittery = dataclasses.replace(rig, sensors=dataclasses.replace(rig.sensors, sample_jitter_s=sigma))
    plant = Plant(jittery, seed=7, noise=False)
    replay = GaussianNoise(7)
    lags = []
    for k in range(40):
        plant.step(np.full(3, 5.0) + 2.0 * np.sin(0.4 * k + np.arange(3)))
        before = [list(map(list, s)) for s in plant.snapshots]
        n = replay.normal()
        for _ in range(6):            # the pressure noise's draws (their std is 0 here)
            replay.normal()
        lag = min(math.floor(abs(n) * sigma / plant.dt_s + 0.5), plant.substeps - 1)
        lags.append(lag)
        meas = plant.measure()
        seen = before[plant.substeps - 1 - lag]
        for i in range(3):
            assert meas[i, 0] == plant._encoder(seen[i][0])
            # the sub-step's sensed pressure (lagged when the rig's sensors lag) plus its zero offset
            assert meas[i, 1] == plant._pressure(seen[i][1] + jittery.sensors.pressure_offset_pa)
    assert before[-1][0][0] == plant.state[0, 0]       # the last slot is the period's end
    assert 0 < np.mean(lags) < 6 and max(lags) > 2      # |n| sigma / h: mean 2.4 sub-steps


@pytest.mark.oracle("b:plant_supply_ramp_update_expr", by="scipy solve_ivp on the supply ODE")
def test_supply_ramp_update_is_the_ode_with_a_linear_draw(drooping):
    """The plant's end-of-sub-step update: P_s' = k R T_s / V (G (P_set - P_s) - m(t)) with the
    draw m(t) linear from m_0 to m_1 over h, integrated by scipy from the ODE typed here."""
    from scipy.integrate import solve_ivp

    from tpmgen.model import numeric
    from tpmgen.model.formulas import plant_parameter_values
    from tpmgen.reference.plant_blocks import shared_blocks

    blocks, _ = shared_blocks(drooping)         # the plant's own blocks (shared by the gas)
    values = plant_parameter_values(drooping)

    def block(name):
        names = {s.name for s in blocks[name].inputs}
        return numeric.block_function(blocks[name], scalar=True,
                                      bound={k: v for k, v in values.items() if k in names})

    ramp = block("plant_supply_ramp_update_expr")
    p = drooping.pneumatics
    c = p.specific_heat_ratio * p.gas_constant_j_per_kg_k * p.supply_temperature_k / V_LINE
    rng = np.random.default_rng(4)
    for _ in range(20):
        p0 = rng.uniform(4.5e5, 6.0e5)
        m0, m1 = rng.uniform(0.0, 0.04, 2)
        h = rng.choice([5e-4, 2.5e-3, 0.02])

        def rate(t, y):
            return [c * (G_REG * (p.supply_pressure_pa - y[0]) - (m0 + (m1 - m0) * t / h))]

        want = solve_ivp(rate, (0.0, h), [p0], rtol=1e-12, atol=1e-6).y[0, -1]
        assert float(ramp(p0, m0, m1, h)[0]) == pytest.approx(want, rel=1e-10)
    # a constant draw: the constant-draw update
    update = block("plant_supply_update_expr")
    assert float(ramp(5.5e5, 0.02, 0.02, 5e-4)[0]) == pytest.approx(float(update(5.5e5, 0.02, 5e-4)[0]), rel=1e-13)


@pytest.mark.oracle("b:plant_supply_ramp_update_expr", "b:plant_supply_update_expr",
                    by="np.nextafter on each draw; the same solution summed term by term, typed here")
def test_supply_updates_absorb_a_draws_last_bit(drooping):
    """Both updates as printed (the supply plus an increment carrying 1 - exp(-h / tau)): a 1-ulp
    change of a draw changes the double result in under 1 % of random working states at the
    shipped sub-step, where the same solution summed as P_set - m_1 / G + tau (m_1 - m_0) / (G h)
    + (...) exp(-h / tau) changes it in about a third (docs/twin.md, "Supply droop"): a libm's
    last bit in a flow must not reach the supply, and through it the closed loop, that often."""
    from tpmgen.model import numeric
    from tpmgen.model.formulas import plant_parameter_values
    from tpmgen.reference.plant_blocks import shared_blocks

    blocks, _ = shared_blocks(drooping)
    values = plant_parameter_values(drooping)

    def block(name):
        names = {s.name for s in blocks[name].inputs}
        return numeric.block_function(blocks[name], scalar=True,
                                      bound={k: v for k, v in values.items() if k in names})

    ramp, update = block("plant_supply_ramp_update_expr"), block("plant_supply_update_expr")
    p = drooping.pneumatics
    p_set = p.supply_pressure_pa
    tau = V_LINE / (p.specific_heat_ratio * p.gas_constant_j_per_kg_k * p.supply_temperature_k * G_REG)
    h = drooping.control_period_s / drooping.sampling.plant_substeps
    decay = math.exp(-h / tau)

    def summed(p0, m0, m1):
        slope = tau * (m1 - m0) / (G_REG * h)
        return p_set - m1 / G_REG + slope + (p0 - (p_set - m0 / G_REG + slope)) * decay

    rng = np.random.default_rng(12)
    n = 4000
    moved = {"ramp m_0": 0, "ramp m_1": 0, "update": 0, "summed": 0}
    for _ in range(n):
        m0 = rng.uniform(2e-4, 3e-2)
        m1 = m0 * (1.0 + rng.normal(0.0, 0.02))
        p0 = p_set - m0 / G_REG * rng.uniform(0.8, 1.2)
        up0, up1 = np.nextafter(m0, 1.0), np.nextafter(m1, 1.0)
        at = float(ramp(p0, m0, m1, h)[0])
        moved["ramp m_0"] += float(ramp(p0, up0, m1, h)[0]) != at
        moved["ramp m_1"] += float(ramp(p0, m0, up1, h)[0]) != at
        moved["update"] += float(update(p0, up0, 0.5 * h)[0]) != float(update(p0, m0, 0.5 * h)[0])
        moved["summed"] += summed(p0, m0, up1) != summed(p0, m0, m1)
        assert at == pytest.approx(summed(p0, m0, m1), rel=1e-14)
    share = {k: v / n for k, v in moved.items()}
    assert max(share["ramp m_0"], share["ramp m_1"], share["update"]) < 0.01, share
    assert share["summed"] > 0.1, share     # the measure tells the two forms apart


@pytest.mark.oracle("b:plant_sensor_filter_expr", by="scipy solve_ivp on the sensor's lag")
def test_pressure_sensor_update_is_the_lag_with_a_linear_input(rig):
    """The sensor's update after a sub-step: y' = 2 pi f (P - y) with P linear from P_0 to P_1
    over h, integrated by scipy; on a steady ramp the reading lags by the continuous filter's
    1 / (2 pi f), whatever the sub-step."""
    from scipy.integrate import solve_ivp

    from tpmgen.reference.plant import _functions

    f = float(rig.sensors.pressure_bandwidth_hz)
    assert f > 0.0
    update = _functions(rig)[8]                  # the rig's bandwidth bound
    rng = np.random.default_rng(5)
    for _ in range(20):
        h = rng.choice([1e-4, 5e-4, 5e-3])
        y0, p0, p1 = rng.uniform(2e5, 5e5, 3)
        want = solve_ivp(lambda t, y: [2 * math.pi * f * (p0 + (p1 - p0) * t / h - y[0])], (0.0, h), [y0],
                         rtol=1e-12, atol=1e-6).y[0, -1]
        assert float(update(y0, p0, p1, h)[0]) == pytest.approx(want, rel=1e-10)
    h, slope = 5e-4, 1e6                         # Pa/s
    y, p = 4e5, 4e5
    for _ in range(20 * round(1.0 / (2 * math.pi * f * h))):    # 20 time constants: settled on the ramp
        y = float(update(y, p, p + slope * h, h)[0])
        p += slope * h
    assert (p - y) / slope == pytest.approx(1.0 / (2 * math.pi * f), rel=1e-9)
