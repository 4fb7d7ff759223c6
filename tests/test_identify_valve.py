"""The valve's full-open area, spool frequency and damping, and the loop latency from a twin's
pressure logs (tpmgen.identify.valve), on a rig drawn with a seeded generator: the valve 15-40 %
up or down from the twin the identification's model describes (tests/rigtext.py: the default
rig's latency, spool and null leakage, without the effects outside that model), the latency
anywhere in 0-10 ms (no one tuned the method for these values). On the every-effect default the
pressure sensors' 200 Hz lag, which the fit does not model, adds to the fitted latency
(docs/identify.md)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tpmgen import config, trajectory
from tpmgen.identify import logs, plan, valve

from rigtext import identified_model_twin_text

SEED = 2412
WINDOWS = 80


def _drawn(base, seed):
    rng = np.random.default_rng(seed)
    f = (lambda: float(rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.4)))
    va = dataclasses.replace(base.valve, full_open_area_m2=base.valve.full_open_area_m2 * (1 + f()),
                             natural_frequency_hz=base.valve.natural_frequency_hz * (1 + f()),
                             damping_ratio=base.valve.damping_ratio * (1 + f()))
    pl = dataclasses.replace(base.plant, latency_s=float(rng.uniform(0.0, 0.010)))
    return dataclasses.replace(base, valve=va, plant=pl)


@pytest.fixture(scope="module")
def valve_fit(tmp_path_factory):
    from tpmgen.sim import logfile, loop

    base = config.parse_rig(identified_model_twin_text(), "identify-base.toml")
    true = _drawn(base, SEED)
    out = tmp_path_factory.mktemp("valve")
    spec = next(p for p in plan.write(base, out / "plan", scale=0.3) if p.name == "steps.toml")
    run = loop.run(trajectory.load(str(spec)), base, plant_rig=true, backend="firmware", seed=SEED)
    assert run.fault == 0, (run.fault, run.fault_step)
    lg = logs.read(logfile.write(run, out / "steps.csv"), base.control_period_s)
    sigma_p = base.sensors.pressure_noise_std_pa
    est, detail = valve.fit(base, [lg], sigma_p, max_windows=WINDOWS)
    return base, true, est, detail


def test_latency_within_half_a_millisecond(valve_fit):
    base, true, est, detail = valve_fit
    value, lo, hi = est["plant.latency_s"]
    assert abs(value - true.plant.latency_s) <= 0.5e-3, (value, true.plant.latency_s, detail)
    assert lo <= true.plant.latency_s <= hi, (lo, hi, true.plant.latency_s)
    # the fit moved: the drawn latency is not the base rig's
    assert abs(true.plant.latency_s - base.plant.latency_s) > 0.5e-3 or abs(value - base.plant.latency_s) < 0.5e-3


def test_valve_area_within_5_percent_and_the_spool_within_10_or_flagged(valve_fit):
    base, true, est, detail = valve_fit
    area, _, _ = est["valve.full_open_area_m2"]
    assert abs(area - true.valve.full_open_area_m2) <= 0.05 * true.valve.full_open_area_m2, (area, detail)
    assert abs(area - base.valve.full_open_area_m2) > 0.1 * base.valve.full_open_area_m2
    for key, truth in (("valve.natural_frequency_hz", true.valve.natural_frequency_hz),
                       ("valve.damping_ratio", true.valve.damping_ratio)):
        value, lo, hi = est[key]
        wide = 0.5 * (hi - lo) > 0.25 * value       # estimate._flag_wide: reported as poorly identified
        assert abs(value - truth) <= 0.10 * truth or (wide and lo <= truth <= hi), (key, value, lo, hi, truth)
    assert not detail["at_bound"]


def test_the_spool_target_follows_each_rig_s_voltage_map_in_one_process():
    # a rig freed and another built in its place can share an id(): one object whose rig is
    # swapped stands for that case; the cached target must follow the voltages, not the object
    from rigtext import edit_rig

    from tpmgen.identify import models

    class SameObject:
        rig = None

        def __getattr__(self, name):
            return getattr(self.rig, name)

    default_text = (Path(config.__file__).parent / "rigs" / "default.toml").read_text()
    volts = np.linspace(0.0, 10.0, 41)
    holder = SameObject()
    for centre in ("4.6", "5.0", "5.4"):
        holder.rig = config.parse_rig(edit_rig(default_text, "valve", "voltage_centre_v", centre), "rig.toml")
        np.testing.assert_array_equal(valve.spool_target(holder, volts), models.spool_target(holder.rig, volts))
