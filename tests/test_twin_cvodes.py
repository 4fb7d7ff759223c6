"""The default rig's plant, every effect of its integrator on, against CVODES.

CVODES integrates the whole twin as one system (tpmgen/sim/cvodes_twin.py: the friction map with
its Stribeck curve and seal load per axis, its stick and breakaway events located by regula
falsi, the cylinder's and valve's leakage, the supply droop as a continuous ODE, the pressure
sensors' lag, the loop latency, the platform coupled through the Jacobian with gravity). The
tolerance is derived from how the fixed-step plant's error falls with its sub-step h
(docs/verification.md, "The twin against CVODES"): the supply is predicted to the sub-step's
middle and held there (the midpoint rule), then advanced over the sub-step with the draw linear
from start to end, and the sensors' lag is advanced with the pressure linear over the sub-step:
a coupling of second order, so e(h) = c2 h^2 + c3 h^3 + c4 h^4 + ... (RK4's h^4 and the
located events' tolerance under it). The plant at h, h/2 and h/4 must converge to CVODES at
order >= log2(3) (an error at least 3 times smaller at half the step; first order gives 2), its
second-order Richardson estimate 4/3 |x(h) - x(h/2)| must bound e(h) (for any order p >= 2 the
error is 2^p / (2^p - 1) <= 4/3 of the difference), and its extrapolation (4 x(h/4) - x(h/2)) / 3
must reach CVODES within its own estimate. A model difference M (an effect missing or different
in either) does not fall with h and fails them. The longer runs, with the tubes, with a payload
and with an effect removed: bench/bench_twin_cvodes.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen import config
from tpmgen.sim import cvodes_twin as ct

POSITIONS = [0, 6, 12]
# CVODES's own error on x1 (bench/bench_twin_cvodes.py: rtol 1e-11 and a detection grid of
# 0.25 ms move it 8.8e-10 m over 0.5 s of this profile): an allowance, under the bounds below.
CVODES_ERROR_M = 2e-9


@pytest.fixture(scope="module")
def runs():
    """CVODES and the reference plant at 10, 20 and 40 sub-steps per period (h = 0.5, 0.25,
    0.125 ms) over 0.12 s of commands that break the three sliders away from rest, stick and
    break away again under the coupling, and reverse one (the Stribeck curve both ways)."""
    rig = config.load_rig("default")
    volts = ct.sine_profile(rig, 0.12)
    refs = {n: ct.reference_profile(rig, volts, n) for n in (10, 20, 40)}
    cv, events, _ = ct.integrate_profile(rig, volts, refs[10][0][0])
    return rig, refs, cv, events


def _err(a, b, cols=POSITIONS):
    return float(np.abs(a[:, cols] - b[:, cols]).max())


# The least error ratio at half the step: second order gives 4, RK4 16, first order 2.
MIN_RATIO = 3.0


@pytest.mark.oracle("b:plant_mode_rates_expr", "b:plant_supply_update_expr", "b:plant_supply_ramp_update_expr",
                    "b:plant_sensor_filter_expr", "b:plant_leak_rates_expr",
                    by="CVODES on the twin typed from docs/twin.md, every effect on")
def test_every_effect_converges_to_cvodes_at_second_order(runs):
    """Measured: x1 off CVODES by 1.7e-7 / 2.4e-8 / 7.2e-9 m at h = 0.5 / 0.25 / 0.125 ms
    (ratios 6.9 and 3.4: RK4's h^4 still large at 0.5 ms, the coupling's h^2 below)."""
    rig, refs, cv, events = runs
    assert {e[2] for e in events} == {"breakaway", "stick", "reversal"}
    assert len({e[1] for e in events if e[2] == "breakaway"}) == 3
    # the same friction events at every h (the reference counts those it locates inside a
    # sub-step; over this profile none falls on a sub-step's start)
    assert all(refs[n][1] == len(events) for n in refs)
    x = {n: refs[n][0] for n in refs}
    assert np.all((x[10][:, POSITIONS] > 0.0) & (x[10][:, POSITIONS] < rig.geometry.stroke_m))
    assert np.abs(x[10][:, [4, 10, 16]]).max() < 1.0           # inside the spool's stroke
    e = {n: _err(x[n], cv) for n in x}
    for coarse, fine in ((10, 20), (20, 40)):
        assert e[coarse] >= MIN_RATIO * (e[fine] - CVODES_ERROR_M), e
        # second-order Richardson: e(h) <= 4/3 |x(h) - x(h/2)| for any order >= 2, a quarter's safety
        assert e[coarse] <= 1.25 * 4.0 / 3.0 * _err(x[coarse], x[fine]) + CVODES_ERROR_M, e
    # the supply and the sensors' states, the same order (they carry the coupling's terms)
    for cols in ([ct.SUPPLY], list(range(ct.SENSED, ct.N_STATES))):
        errors = [_err(x[n], cv, cols) for n in (10, 20, 40)]
        assert errors[0] >= MIN_RATIO * errors[1] and errors[1] >= MIN_RATIO * errors[2], (cols, errors)


def test_extrapolated_plant_meets_cvodes_within_its_error_estimate(runs):
    """(4 x(h/2) - x(h)) / 3 cancels the h^2 term: the extrapolation from (h/2, h/4) is bounded
    by its difference from the one from (h, h/2) (the remainder of order >= 3 would give a
    seventh of it; a third allowed), and is closer to CVODES than x(h/4)."""
    _, refs, cv, _ = runs
    x = {n: refs[n][0] for n in refs}
    coarse, fine = (4 * x[20] - x[10]) / 3, (4 * x[40] - x[20]) / 3
    estimate = _err(coarse, fine) / 3.0
    assert _err(fine, cv) <= estimate + CVODES_ERROR_M, (_err(fine, cv), estimate)
    assert _err(fine, cv) < _err(x[40], cv) / 2          # the h^2 term was the difference


@pytest.mark.oracle("b:plant_mode_rates_expr", "b:plant_leak_rates_expr", "b:plant_coupled_accelerations_expr",
                    "b:plant_coupled_stick_expr", by="the twin's rates typed from docs/twin.md (casadi)")
def test_rates_are_the_reference_plants_at_random_states(runs):
    """The typed right-hand side against the reference plant's (its coupled accelerations,
    friction map per axis, leakage) at 60 random states of the three sliders, moving and
    stuck, and the stick margins against the reference's coupled holding force: the same
    model to rounding (relative 1e-9), so the convergence above measures the integration."""
    from tpmgen.reference.plant import Plant

    rig = runs[0]
    plant = Plant(rig, noise=False)
    system = ct.TwinSystem(rig)
    rng = np.random.default_rng(7)
    base = plant.state.copy()
    for n in range(60):
        S = base.copy()
        S[:, 0] += rng.uniform(-0.03, 0.03, 3)
        S[:, 1] = rng.uniform(-0.4, 0.4, 3) * (rng.uniform(size=3) < 0.7)
        S[:, 2:4] = rng.uniform(1.5e5, 5.5e5, (3, 2))
        S[:, 4] = rng.uniform(-0.8, 0.8, 3)
        S[:, 5] = rng.normal(0.0, 50.0, 3)
        volts = rng.uniform(1.0, 9.0, 3)
        plant.supply_pa = float(rng.uniform(5.0e5, 6.0e5))
        sigmas = [float(np.sign(v)) for v in S[:, 1]]
        want = np.array(plant.coupling.rates(S.tolist(), volts.tolist(), sigmas))
        z = np.concatenate([S.ravel(), [plant.supply_pa], S[:, 2:4].ravel()])
        got = np.asarray(system.rates(z, volts, sigmas)).ravel()[:ct.SUPPLY].reshape(3, 6)
        column = np.abs(want).max(axis=0)          # each rate's magnitude over the sliders
        bad = np.abs(got - want) > 1e-9 * (np.abs(want) + column)
        assert not np.any(bad), (n, got[bad], want[bad])
        if any(sg == 0.0 for sg in sigmas):
            hold = plant.coupling._evaluate(S.tolist(), [0.0] * 3, sigmas)[1]
            margins = system.margins(z, sigmas)
            for i in (i for i in range(3) if sigmas[i] == 0.0):
                assert margins[i] == pytest.approx(plant.coupling._margin(S.tolist(), i, hold[i])[0], rel=1e-9, abs=1e-9)
