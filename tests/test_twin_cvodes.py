"""The default rig's plant, every effect of its integrator on, against CVODES.

CVODES integrates the whole twin as one system (tpmgen/sim/cvodes_twin.py: the friction map with
its Stribeck curve and seal load per axis, its stick and breakaway events located by regula
falsi, the cylinder's and valve's leakage, the supply droop as a continuous ODE, the pressure
sensors' lag, the loop latency, the platform coupled through the Jacobian with gravity). The
tolerance is derived from how the fixed-step plant's error falls with its sub-step h
(docs/verification.md, "The twin against CVODES"): the supply held over a sub-step (and the
sensors' lag advanced with the pressure at the sub-step's end) is a first-order splitting, so
e(h) = c1 h + c2 h^2 + ...; the plant at h, h/2 and h/4 must converge to CVODES at first order,
and its Richardson extrapolation 2 x(h/2) - x(h) must reach CVODES within its own second-order
error estimate. A model difference M (an effect missing or different in either) does not
fall with h and fails both. The longer runs, with the tubes, with a payload and with an
effect removed: bench/bench_twin_cvodes.py.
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


@pytest.mark.oracle("b:plant_mode_rates_expr", "b:plant_supply_update_expr", "b:plant_sensor_filter_expr",
                    "b:plant_leak_rates_expr", by="CVODES on the twin typed from docs/twin.md, every effect on")
def test_every_effect_converges_to_cvodes_at_first_order(runs):
    """Measured: x1 off CVODES by 2.8e-5 / 1.4e-5 / 6.8e-6 m at h = 0.5 / 0.25 / 0.125 ms
    (the supply's splitting; without the droop 1.7e-7 m over 0.5 s, at RK4's order: bench)."""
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
        order = np.log2(e[coarse] / e[fine])
        assert 0.8 <= order <= 1.3, (e, order)
        # first-order Richardson: e(h) ~ 2 |x(h) - x(h/2)|, with a quarter's safety
        assert e[coarse] <= 1.25 * 2.0 * _err(x[coarse], x[fine]) + CVODES_ERROR_M, e
    # the rate of the supply and sensor states, the same order (they carry the splitting)
    for cols in ([ct.SUPPLY], list(range(ct.SENSED, ct.N_STATES))):
        assert 0.8 <= np.log2(_err(x[10], cv, cols) / _err(x[20], cv, cols)) <= 1.3


def test_extrapolated_plant_meets_cvodes_within_its_second_order_error(runs):
    """2 x(h/2) - x(h) cancels the first-order term: the extrapolations from (h, h/2) and
    (h/2, h/4) differ by 2.8e-7 m, so the finer one's error estimate is a third of that
    (second order); measured 6.7e-8 m off CVODES."""
    _, refs, cv, _ = runs
    x = {n: refs[n][0] for n in refs}
    coarse, fine = 2 * x[20] - x[10], 2 * x[40] - x[20]
    estimate = _err(coarse, fine) / 3.0
    assert _err(fine, cv) <= 2.0 * estimate + CVODES_ERROR_M, (_err(fine, cv), estimate)
    assert _err(fine, cv) < _err(x[40], cv) / 20          # the splitting really was the difference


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
