"""The spool lag against its analytic first-order step response, the valve's dead zone as
an invariant (no flow inside the overlap), and the controller's feed-forward path switched
on in the reference controller and checked against a transcription of docs/controller.md
step 5a.8 and against the model inversion it stands for (F + G u_ff = x_d''')."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from tpmgen.config import load_rig, parse_rig
from tpmgen.reference.controller import Controller
from tpmgen.reference.plant import Plant, initial_state
from tpmgen.reference.pneumatics import pneumatics
from tpmgen.symbolic import controller as sc

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from rigtext import default_with_only  # noqa: E402

RIG = load_rig()
VA = RIG.valve
# The first-order lag's checks run on the rig with the lag (the twin's second-order spool off:
# tests/test_twin_spool.py checks that one).
LAG_RIG = dataclasses.replace(RIG, valve=dataclasses.replace(VA, natural_frequency_hz=0.0, damping_ratio=0.0),
                              hash=f"{RIG.hash}-lag")
# The valve alone on the paper's plant: the default rig's loop latency and null leakage, the
# first-order spool lag, every other twin effect off (tests/rigtext.py names them).
DEAD_ZONE_RIG = parse_rig(default_with_only("latency", "null_leakage"), "valve-alone.toml")


def spool_command(volts):
    """docs/model.md: the spool settles to (V - V_c) over the half span of its side, in [-1, 1]."""
    span = (VA.voltage_max_v - VA.voltage_centre_v) if volts >= VA.voltage_centre_v else (VA.voltage_centre_v - VA.voltage_min_v)
    return min(1.0, max(-1.0, (volts - VA.voltage_centre_v) / span))


@pytest.mark.oracle("b:plant_mode_rates_expr", by="analytic first-order step response")
@pytest.mark.parametrize("volts", [7.5, 2.0, 10.0, 0.0, 5.6, 12.0])
def test_spool_follows_the_first_order_step_response(volts):
    """s(t) = s_cmd (1 - exp(-t / tau_v)) from a centred spool, at every control period.
    The bound is RK4's truncation on this linear ODE, z^5/120 per sub-step of z = h/tau
    (the Taylor remainder of exp), summed over the sub-steps: 1.1e-6 per sub-step on the
    default rig's 0.5 ms sub-step and 3 ms lag, where a time constant 10 % off moves s(tau)
    by 3 %. On the ideal rig: the twin's loop latency would hold the valve centred first."""
    plant = Plant(load_rig("ideal"), noise=False)
    tau, s_cmd = VA.time_constant_s, spool_command(volts)
    z = plant.dt_s / tau
    for n in range(1, 16):
        plant.step(np.full(3, volts))
        t = n * RIG.control_period_s
        want = s_cmd * (1.0 - math.exp(-t / tau))
        bound = abs(s_cmd) * n * plant.substeps * z**5 / 120 * 1.01
        assert np.all(np.abs(plant.state[:, 4] - want) <= bound + 1e-15), (plant.state[:, 4], want, bound)


@pytest.mark.oracle("b:plant_mode_rates_expr", by="analytic first-order step response")
def test_spool_time_constant_from_one_substep():
    """Over one RK4 sub-step h the spool moves by s_cmd (1 - exp(-h/tau)) to RK4's order:
    the time constant itself, not only its long-run effect."""
    plant = Plant(LAG_RIG, noise=False)
    plant.substep(np.full(3, 8.0))
    h, tau = plant.dt_s, VA.time_constant_s
    got = plant.state[0, 4]
    want = spool_command(8.0) * (1.0 - math.exp(-h / tau))
    assert abs(got - want) <= abs(spool_command(8.0)) * (h / tau) ** 5 / 120 * 1.01
    # the recovered time constant
    assert -h / math.log(1.0 - got / spool_command(8.0)) == pytest.approx(tau, rel=1e-4)


@pytest.mark.oracle("b:plant_mode_rates_expr", by="invariant (no flow inside the overlap)")
def test_no_flow_inside_the_dead_zone():
    """A spool held inside the overlap (|s| <= V_dz / half span) passes no air: the piston at
    rest keeps its chamber pressures exactly, while a spool just outside changes them. On the
    valve alone (DEAD_ZONE_RIG): its null leakage, through both lands, balances at the rest
    pressure from an ideal supply; the seal leakage and the supply droop (checked in
    tests/test_twin_leakage.py and tests/test_twin_supply.py) would move the chambers."""
    half = VA.voltage_max_v - VA.voltage_centre_v
    inside = VA.voltage_centre_v + 0.9 * VA.dead_zone_v
    plant = Plant(DEAD_ZONE_RIG, noise=False)
    before = plant.state.copy()
    for _ in range(10):
        plant.step(np.full(3, inside))
    assert np.all(np.abs(plant.state[:, 4]) <= VA.dead_zone_v / half)
    assert np.array_equal(plant.state[:, 2:4], before[:, 2:4]) and np.array_equal(plant.state[:, :2], before[:, :2])
    outside = VA.voltage_centre_v + 1.5 * VA.dead_zone_v
    plant = Plant(DEAD_ZONE_RIG, noise=False)
    for _ in range(10):
        plant.step(np.full(3, outside))
    assert np.all(plant.state[:, 2] > before[:, 2])            # u > 0 fills chamber a from supply
    assert np.all(plant.state[:, 3] < before[:, 3])            # and exhausts chamber b


# --------------------------------------------------------------- feed-forward in the controller


FF_GAINS = {sc.w_ff: 1.0, sc.w_fric: 0.6, sc.v_fric: 0.02, sc.tau_ff: 0.004, sc.k_ffv: 0.25, sc.k_ffa: 0.002}


def _reference(n, rng):
    ref = np.zeros((3, 4))
    ref[:, 0] = rng.uniform(0.08, 0.35, 3)
    ref[:, 1] = rng.uniform(-0.05, 0.05, 3)
    ref[:, 2] = rng.uniform(-2.0, 2.0, 3)
    ref[:, 3] = rng.uniform(-80.0, 80.0, 3)
    return ref


def _meas(rng):
    return np.column_stack([rng.uniform(0.1, 0.3, 3), rng.uniform(1.5e5, 5.5e5, 3), rng.uniform(1.5e5, 5.5e5, 3)])


@pytest.mark.oracle("eq 33", "f:feedforward", "f:feedforward_lead", "f:feedforward_kinematic", by="numpy transcription in the running controller")
def test_feedforward_in_the_running_controller_is_the_documented_one():
    """The reference controller with every feed-forward gain nonzero: the recorded u_ff is
    step 5a.8 transcribed here, with the lead, F and G of the model at the lead reference and
    the measured pressures, the branch the numerator's sign selects, and the kinematic part."""
    ctrl = Controller(RIG, "ait2fc-stfsmc", record=True, supervised=False)
    ctrl.set_gains(FF_GAINS)
    g = ctrl.gains
    model = pneumatics(RIG)
    rng = np.random.default_rng(17)
    for n in range(40):
        ref, meas = _reference(n, rng), _meas(rng)
        ctrl.step(ref, meas)
        tau = g[sc.tau_ff]
        xl, vl, al = ref[:, 0] + tau * ref[:, 1], ref[:, 1] + tau * ref[:, 2], ref[:, 2] + tau * ref[:, 3]
        X = np.column_stack([np.clip(xl, 0.0, RIG.geometry.stroke_m), vl, meas[:, 1], meas[:, 2]])
        F, Gp = model.rpa_FG(X, np.ones(3))
        _, Gn = model.rpa_FG(X, -np.ones(3))
        a_fric = RIG.pneumatics.coulomb_friction_n / RIG.pneumatics.moving_mass_kg
        for i in range(3):
            dsat = al[i] / g[sc.v_fric] if abs(vl[i]) < g[sc.v_fric] else 0.0
            num = g[sc.w_ff] * (ref[i, 3] - F[i]) + g[sc.w_fric] * a_fric * dsat
            G = max(g[sc.M0], Gp[i] if num >= 0 else Gn[i])
            want = num / G + g[sc.k_ffv] * vl[i] + g[sc.k_ffa] * al[i]
            assert ctrl.last["u_ff"][i] == pytest.approx(want, rel=1e-12, abs=1e-15)


@pytest.mark.oracle("eq 28", "eq 33", "f:feedforward", by="invariant (F + G u_ff = x_d''')")
def test_model_feedforward_makes_the_model_follow_the_reference_jerk():
    """With only the model weight on (w_ff = 1, no lead, no friction or kinematic part), u_ff
    inverts eq 28: F + G u_ff = x_d''' at the reference and the measured pressures. A sign
    error in F (x_d''' + F) or the wrong valve branch fails this by far more than rounding."""
    ctrl = Controller(RIG, "ait2fc-stfsmc", record=True, supervised=False)
    ctrl.set_gains({sc.w_ff: 1.0, sc.w_fric: 0.0, sc.tau_ff: 0.0, sc.k_ffv: 0.0, sc.k_ffa: 0.0})
    model = pneumatics(RIG)
    rng = np.random.default_rng(23)
    for n in range(30):
        ref, meas = _reference(n, rng), _meas(rng)
        ctrl.step(ref, meas)
        u_ff = ctrl.last["u_ff"]
        X = np.column_stack([ref[:, 0], ref[:, 1], meas[:, 1], meas[:, 2]])
        F, G = model.rpa_FG(X, np.where(u_ff >= 0, 1.0, -1.0))
        assert np.all(G > ctrl.gains[sc.M0])           # not floored here, so the inversion is exact
        np.testing.assert_allclose(F + G * u_ff, ref[:, 3], rtol=1e-9, atol=1e-9 * np.abs(F).max())
        assert np.all(np.sign(u_ff) == np.sign(ref[:, 3] - F))


def test_feedforward_off_is_exactly_zero():
    ctrl = Controller(RIG, "ait2fc-stfsmc", record=True, supervised=False)
    ctrl.set_gains({sc.w_ff: 0.0, sc.w_fric: 0.0, sc.k_ffv: 0.0, sc.k_ffa: 0.0})
    rng = np.random.default_rng(2)
    ctrl.step(_reference(0, rng), _meas(rng))
    assert np.all(ctrl.last["u_ff"] == 0.0)
