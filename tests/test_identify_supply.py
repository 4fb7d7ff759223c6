"""The supply droop as a known term of the fit (tpmgen.identify.supply_terms): the supply pressure
at the valves predicted from a log's commands and chamber pressures against the plant's own
supply state (tpmgen.reference.plant.Plant.supply_pa), which the log does not carry."""

import numpy as np
import pytest

from tpmgen import config
from tpmgen.identify import supply_terms
from tpmgen.identify.logs import Log
from tpmgen.reference.plant import Plant


@pytest.fixture(scope="module")
def default_run():
    """160 periods of the default rig's plant (every effect, noise off) under commands held 8
    periods each, drawn over +-3 V: the chamber pressures at every sample and the supply there."""
    rig = config.parse_rig(config.default_rig_text(), "default.toml")
    plant = Plant(rig, seed=0, noise=False)
    rng = np.random.default_rng(1)
    n = 160
    volts, pa, pb, ps = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n)
    v = np.full(3, rig.valve.voltage_centre_v)
    for k in range(n):
        pa[k], pb[k], ps[k] = plant.state[:, 2], plant.state[:, 3], plant.supply_pa
        if k % 8 == 0:
            v = rig.valve.voltage_centre_v + rng.uniform(-3.0, 3.0, 3)
        volts[k] = v
        plant.step(v)
    lg = Log("plant", np.arange(n) * rig.control_period_s, volts, np.zeros((n, 3)), pa, pb)
    return rig, lg, ps


def test_predicted_supply_follows_the_plants(default_run):
    rig, lg, ps = default_run
    v = rig.valve
    pred = supply_terms.line_pressure(rig, lg, v.full_open_area_m2, v.natural_frequency_hz, v.damping_ratio,
                                      rig.plant.latency_s)
    assert pred.shape == (lg.t.size, rig.sampling.plant_substeps)
    droop = rig.pneumatics.supply_pressure_pa - ps
    err = pred[:, 0] - ps                         # a sub-step's start at each sample: the plant's state there
    assert np.sqrt(np.mean(droop**2)) > 1.5e4     # the run draws tens of kPa: a test of the droop, not of none
    # Measured 2.9 % (the chamber pressures linear between samples, the spool's stroke on the
    # position only); the set pressure in its place would be 100 % off.
    assert np.sqrt(np.mean(err**2)) < 0.06 * np.sqrt(np.mean(droop**2))
    # A wrong latency moves the draw's onsets: the prediction sees it (3.8 times the error above).
    late = supply_terms.line_pressure(rig, lg, v.full_open_area_m2, v.natural_frequency_hz, v.damping_ratio,
                                      rig.plant.latency_s + rig.control_period_s)
    assert np.sqrt(np.mean((late[:, 0] - ps) ** 2)) > 2.0 * np.sqrt(np.mean(err**2))


def test_no_droop_without_the_regulator_key(default_run):
    rig, lg, _ = default_run
    import dataclasses

    ideal = dataclasses.replace(rig, supply=dataclasses.replace(rig.supply, regulator_conductance_kg_per_s_pa=0.0))
    assert not supply_terms.active(ideal) and supply_terms.describe(ideal) == ""
    out = supply_terms.line_pressure(ideal, lg, 1.45e-5, 100.0, 0.7, 0.005)
    assert np.all(out == ideal.pneumatics.supply_pressure_pa)
