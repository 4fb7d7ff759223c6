"""The float C plant with every effect of the twin on, against the double C plant, over 2 s
of sinusoidal commands from home (the drive of test_twin_friction_plant.py, 400 periods):
the bound and where it is lost (docs/twin.md, "The float plant with every effect on").

Measured here (the default rig 0acf597387b3, seed 3): away from the end stops the pistons
agree within 0.39 um decoupled and 0.66 um on the default's coupling (a 1.5 kg platform on
2.3 kg sliders); with a 0.5 kg payload added 1.21 um, over one count and within the
breakaway bound derived for it (breakaway_bound, docs/verification.md): 2.10 um. With the full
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


@pytest.mark.parametrize("coupled", [False, True])
def test_float_plant_every_effect_within_a_count_away_from_the_end_stops(fw_double, fw_float, rig, coupled):
    """Away from the stops (the drive at 0.4 of its amplitude). Measured: 0.39 um decoupled,
    0.66 um on the default's coupling (with a payload: the breakaway bound below)."""
    worst, contacts = _worst(fw_double, fw_float, every_effect(rig, coupled, 0.0), amplitude=0.4)
    assert contacts == 0
    assert worst < COUNT_M, worst


def breakaway_bound(rig, double_states, float_states):
    """The float plant's position bound from its breakaways (docs/verification.md, "The float
    plant's breakaway bound"): a slider stuck away from a stop breaks away when its stick margin
    m = F_S - |F_hold| falls through 0; float carries the margin m_f - m_d off the double's, so
    it breaks away dt = |m_f - m_d| / |dm/dt| earlier or later, and until the slider sticks
    again its float trajectory is the double's shifted by dt, |dx| <= v_max dt. Each breakaway
    adds its shift (the worst case, one sign); coupled, another slider's breakaway moves this
    one through the mass matrix by at most that slider's own shift (|M_ij| < M_jj at these
    poses). So max |x_f - x_d| <= sum over every breakaway k of v_max,k |dm_k| / |dm/dt|_k, the
    margins from the reference's coupled holding force at the two plants' states (the double C
    plant is the reference bit for bit), dm/dt over the period before the breakaway.
    Returns (bound m, [(axis, period, dm N, dm/dt N/s, dt s, v_max m/s)])."""
    from tpmgen.reference.plant import Plant

    ref = Plant(rig, noise=False)
    period = rig.control_period_s

    def margin(S, i):
        S = S.tolist()
        if ref.coupling is None:          # decoupled: F_hold = A (P_a - P_b), the axis's own map
            ref._use_axis(i)
            return float(ref._stick_fn(S[i][2], S[i][3])[0])
        sigmas = [0.0 if s[1] == 0.0 else float(np.sign(s[1])) for s in S]
        hold = ref.coupling._evaluate(S, [0.0] * 3, sigmas)[1]
        return ref.coupling._margin(S, i, hold[i])[0]

    total, rows = 0.0, []
    n = len(double_states)
    for i in range(3):
        for k in range(1, n - 1):
            if double_states[k, i, 1] == 0.0 and double_states[k + 1, i, 1] != 0.0:
                assert 0.0 < double_states[k, i, 0] < rig.geometry.stroke_m     # away from the stops
                m_d = margin(double_states[k], i)
                rate = (m_d - margin(double_states[k - 1], i)) / period
                dm = margin(float_states[k], i) - m_d
                j = k + 1
                while j < n and double_states[j, i, 1] != 0.0:
                    j += 1
                v_max = float(np.abs(double_states[k + 1:j, i, 1]).max())
                dt = abs(dm / rate)
                rows.append((i, k, dm, rate, dt, v_max))
                total += v_max * dt
    return total, rows


def test_coupled_float_plant_with_a_payload_within_its_breakaway_bound(fw_double, fw_float, rig):
    """The coupled plant with a 0.5 kg payload, away from the stops: 1.21 um measured (axis C),
    over one count, within the breakaway bound, 2.10 um: ten breakaways, the margins 0.009-0.91 mN
    apart, shifting them 0.017-3.3 us at 0.22-0.60 m/s (axis C's own two give 0.92 um, the
    coupled rest the remainder). The bound is that of the mechanism (the time shift of a
    located event), not of a fixed number of counts."""
    other = every_effect(rig, True, 0.5)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    a, b = (fw.plant(q0, seed=3, params=fw.plant_params(other)) for fw in (fw_double, fw_float))
    t = np.arange(400) * rig.control_period_s
    volts = 5.0 + 0.4 * np.column_stack([1.5 * np.sin(6 * t), -0.9 * np.sin(6 * t + 1), 0.7 * np.sin(3 * t)])
    xa, xb = [], []
    for v in volts:
        a.step(v)
        b.step(v)
        xa.append(a.state.copy())
        xb.append(b.state.copy())
    xa, xb = np.array(xa), np.array(xb)
    assert not np.any((xa[:, :, 0] <= 0.0) | (xa[:, :, 0] >= rig.geometry.stroke_m))
    worst = float(np.abs(xa[:, :, 0] - xb[:, :, 0]).max())
    bound, rows = breakaway_bound(other, xa, xb)
    assert len(rows) >= 9 and {r[0] for r in rows} == {0, 1, 2}
    assert worst <= bound, (worst, bound, rows)
    assert bound < 5 * COUNT_M, rows     # the stated figure for this drive (docs/verification.md)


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
