"""The float C plant with every effect of the twin on, against the double C plant, over 2 s
of sinusoidal commands from home (the drive of test_twin_friction_plant.py, 400 periods):
the bound and where it is lost (docs/twin.md, "The float plant with every effect on").

Measured here (the default rig 0acf597387b3, seed 3): away from the end stops the pistons
agree within 0.39 um decoupled and 0.66 um on the default's coupling (a 1.5 kg platform on
2.3 kg sliders); with a 0.5 kg payload added 1.21 um, over the one-count bound, whose
derivation for the coupled plant is open (the case is an expected failure). With the full
drive, which pins actuators against the end stops, 0.40 um (coupled with the payload
0.82 um): the end-stop contact is a located event, so a pinned actuator stays on its stop
exactly (x1 = 0 or l, x2 = 0) in both precisions and its position error is reset there. What
remains is float's resolution of the states between stops: a stuck piston's chamber pressure
difference drifts 0.05-1.7 Pa from the double's while it sticks (pressure ulp 0.03 Pa at
3.5 bar), which moves its breakaway instant, and the position then drifts; coupled, an axis's
breakaway moves the others' through the mass matrix. bench/bench_float_plant_bound.py
(record bench/results/float-plant-bound/) removes the effects one at a time; the stated bound
with contact, 2 counts, covers its class with a margin of 1.2 over its worst member.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from tpmgen import config
from tpmgen.reference.kinematics import kinematics

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from rigtext import TWIN_EFFECTS, default_with_only  # noqa: E402

COUNT_M = 1e-6


def every_effect(rig, coupled=False, payload_kg=0.5):
    """Every effect of the C plant on: the default rig's twin (latency, second-order spool, null
    and seal leakage, the friction map, the supply droop, the pressure sensors' 200 Hz lag,
    sample and encoder jitter, the pressure offset) plus the 0.5 m tubes, which the default
    leaves off. ``coupled`` False: without the coupling, each actuator a fixed 3.0 kg
    (tests/rigtext.py); True: the default rig's coupling, its 1.5 kg platform reflected onto
    the 2.3 kg sliders, with ``payload_kg`` at the platform's centre. ``rig``: the default."""
    if not coupled:
        rig = config.parse_rig(default_with_only(*(e for e in TWIN_EFFECTS if e not in ("coupling", "tubes"))),
                               "every-effect-decoupled.toml")
    else:
        rig = dataclasses.replace(rig, payload=dataclasses.replace(rig.payload, mass_kg=payload_kg))
    return dataclasses.replace(rig, tubes=dataclasses.replace(rig.tubes, length_m=0.5, inner_diameter_m=0.004))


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


@pytest.mark.parametrize("coupled, payload_kg", [
    (False, 0.0), (True, 0.0),
    pytest.param(True, 0.5, marks=pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
        "measured 1.21 um against the 1-count bound: the coupled plant with a 0.5 kg payload on the "
        "default's 2.3 kg sliders; its bound is not derived yet (docs/twin.md)")))])
def test_float_plant_every_effect_within_a_count_away_from_the_end_stops(fw_double, fw_float, rig, coupled, payload_kg):
    """Away from the stops (the drive at 0.4 of its amplitude). Measured: 0.39 um decoupled,
    0.66 um on the default's coupling; with a 0.5 kg payload 1.21 um, over the count."""
    worst, contacts = _worst(fw_double, fw_float, every_effect(rig, coupled, payload_kg), amplitude=0.4)
    assert contacts == 0
    assert worst < COUNT_M, worst


@pytest.mark.parametrize("coupled", [False, True])
def test_float_plant_every_effect_bound_with_end_stop_contact(fw_double, fw_float, rig, coupled):
    """The full drive pins actuators against the end stops (148 actuator-periods of contact;
    coupled, with the 0.5 kg payload, 132): with every effect on the float plant is 0.40 um off
    the double at most (coupled 0.82 um; measured, the bound 2 counts), and with the latency a
    whole number of sub-steps (the tubes' 1.46 ms delay rounded away: 6.5 ms) within one count."""
    other = every_effect(rig, coupled)
    worst, contacts = _worst(fw_double, fw_float, other, amplitude=1.0)
    assert contacts > 0
    assert worst < 2 * COUNT_M, worst
    if not coupled:
        whole, _ = _worst(fw_double, fw_float, other, amplitude=1.0, latency_s=0.0065)
        assert whole < COUNT_M, whole


def test_a_pinned_actuator_stays_exactly_on_its_stop_in_float(fw_double, fw_float, rig):
    """The contact located in both precisions: every actuator-period at a stop in the double
    plant is one at the same stop in the float plant, at rest on it exactly."""
    other = every_effect(rig)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    a, b = (fw.plant(q0, seed=3, params=fw.plant_params(other)) for fw in (fw_double, fw_float))
    t = np.arange(400) * rig.control_period_s
    volts = 5.0 + np.column_stack([1.5 * np.sin(6 * t), -0.9 * np.sin(6 * t + 1), 0.7 * np.sin(3 * t)])
    pinned = 0
    for v in volts:
        a.step(v)
        b.step(v)
        on_stop = (a.state[:, 0] == 0.0) | (a.state[:, 0] == rig.geometry.stroke_m)
        at_rest = on_stop & (a.state[:, 1] == 0.0)
        np.testing.assert_array_equal(b.state[at_rest, 0], a.state[at_rest, 0])
        pinned += int(np.sum(at_rest & (b.state[:, 1] == 0.0)))
    assert pinned > 100
