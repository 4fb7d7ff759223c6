"""The float C plant with every effect of the twin on, against the double C plant, over 2 s
of sinusoidal commands from home (the drive of test_twin_friction_plant.py, 400 periods):
the bound and where it is lost (docs/twin.md, "The float plant with every effect on").

Measured: away from the end stops the pistons agree within one encoder count (1 um) with
every effect on. The precision is lost by an actuator pinned against an end stop (restitution
0: each sub-step it breaks away into the stop and is put back on it, the contact not located
as an event) while the loop latency is a fraction of a sub-step (the tubes' transport delay
makes it one): the sub-step the held command changes in is split in two at a point that float
rounds differently, the chamber pressures of the pinned actuator drift apart by tens of Pa, and
the position error appears when it leaves the stop. A whole-step latency, or no end-stop
contact, keeps it within one count."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tpmgen.reference.kinematics import kinematics

COUNT_M = 1e-6


def every_effect(rig, coupled=False):
    """The twin (latency, second-order spool, null leakage) plus the friction map, the 0.5 m
    tubes, the supply droop, the 200 Hz pressure-sensor lag, the cylinder leakage, encoder
    jitter and a pressure offset (bench/bench_twin_effects.py's "every effect"); ``coupled``:
    with a platform and payload."""
    out = dataclasses.replace(
        rig, sensors=dataclasses.replace(rig.sensors, pressure_bandwidth_hz=200.0, encoder_jitter_counts=0.3,
                                         pressure_offset_pa=2000.0),
        friction=dataclasses.replace(rig.friction, stribeck_velocity_m_per_s=(0.01,) * 3,
                                     seal_load_n_per_pa=(1.0e-5,) * 3, axis_factor=(1.0, 1.15, 0.9)),
        tubes=dataclasses.replace(rig.tubes, length_m=0.5, inner_diameter_m=0.004),
        supply=dataclasses.replace(rig.supply, regulator_conductance_kg_per_s_pa=2.8e-7, line_volume_m3=5e-4),
        cylinder=dataclasses.replace(rig.cylinder, piston_leak_kg_per_s_pa=4.0e-11, atmosphere_leak_kg_per_s_pa=4.0e-12))
    if coupled:
        out = dataclasses.replace(out, platform=dataclasses.replace(out.platform, mass_kg=1.5),
                                  payload=dataclasses.replace(out.payload, mass_kg=0.5))
    return out


def _worst(fw_double, fw_float, rig, amplitude, latency_s=None, periods=400):
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plants = []
    for fw in (fw_double, fw_float):
        params = fw.plant_params(rig)
        if latency_s is not None:
            params.latency_s = latency_s
        plants.append(fw.plant(q0, seed=3, params=params))
    a, b = plants
    t = np.arange(periods) * rig.control_period_s
    volts = 5.0 + amplitude * np.column_stack([1.5 * np.sin(6 * t), -0.9 * np.sin(6 * t + 1), 0.7 * np.sin(3 * t)])
    worst, contacts = 0.0, 0
    for v in volts:
        a.step(v)
        b.step(v)
        worst = max(worst, float(np.max(np.abs(a.state[:, 0] - b.state[:, 0]))))
        contacts += int(np.sum((a.state[:, 0] <= 0.0) | (a.state[:, 0] >= rig.geometry.stroke_m)))
    return worst, contacts


@pytest.mark.parametrize("coupled", [False, True])
def test_float_plant_every_effect_within_a_count_away_from_the_end_stops(fw_double, fw_float, rig, coupled):
    worst, contacts = _worst(fw_double, fw_float, every_effect(rig, coupled), amplitude=0.4)
    assert contacts == 0
    assert worst < COUNT_M, worst


def test_float_plant_every_effect_bound_with_end_stop_contact(fw_double, fw_float, rig):
    """The full drive pins actuators against the end stops (about 146 actuator-periods of
    contact): with every effect on the float plant is 10.4 um off the double at most
    (measured; the stated bound 15 counts), and the same drive with the latency a whole number
    of sub-steps (the tubes' 1.46 ms delay rounded away: 6.5 ms) stays within one count (0.5 um):
    the sub-step split by the fractional latency, at the stop, is what loses it."""
    other = every_effect(rig)
    worst, contacts = _worst(fw_double, fw_float, other, amplitude=1.0)
    assert contacts > 0
    assert worst < 15 * COUNT_M, worst
    whole, _ = _worst(fw_double, fw_float, other, amplitude=1.0, latency_s=0.0065)
    assert whole < COUNT_M, whole
