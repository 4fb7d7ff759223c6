"""The generated C plant with the mechanism coupled (platform.mass_kg, payload.mass_kg > 0)
against the reference coupled plant (tpmgen.reference.coupling): bit for bit in double, every
other effect of the twin on with it; the closed loop with a payload; the float plant within a
bound. The coupled mathematics itself is checked independently in tests/test_twin_coupling.py
(the Lagrangian, CVODES on the coupled right-hand side, the energy balance)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from tpmgen import config
from tpmgen.reference.kinematics import kinematics

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from rigtext import default_with_only  # noqa: E402


def coupled_variant(rig, platform_kg, payload_kg, every_effect=True):
    """The rig with the coupling at these masses: with ``every_effect`` the twin's other effects
    on at their documented estimates' scale (latency with a fraction of a step, second-order
    spool, dead zone, leakage, the friction map per axis, the supply droop, tubes, sensor lag)
    over the default rig's; without, the coupling alone on the paper's plant (the default's
    2.3 kg sliders, every other twin effect off: tests/rigtext.py)."""
    if not every_effect:
        rig = config.parse_rig(default_with_only("coupling"), "coupling-alone.toml")
    out = dataclasses.replace(rig, platform=dataclasses.replace(rig.platform, mass_kg=platform_kg),
                              payload=dataclasses.replace(rig.payload, mass_kg=payload_kg))
    if every_effect:
        out = dataclasses.replace(
            out, plant=dataclasses.replace(rig.plant, latency_s=0.0063),
            valve=dataclasses.replace(rig.valve, natural_frequency_hz=100.0, damping_ratio=0.7, dead_zone_v=0.12,
                                      null_leakage_kg_per_s_pa=2e-11),
            cylinder=dataclasses.replace(rig.cylinder, piston_leak_kg_per_s_pa=4e-11, atmosphere_leak_kg_per_s_pa=4e-12),
            friction=dataclasses.replace(rig.friction, stribeck_velocity_m_per_s=(0.01, 0.02, 0.015),
                                         seal_load_n_per_pa=(1e-5, 2e-5, 0.0), axis_factor=(1.0, 1.3, 0.8)),
            supply=dataclasses.replace(rig.supply, regulator_conductance_kg_per_s_pa=4e-8, line_volume_m3=3e-4),
            tubes=dataclasses.replace(rig.tubes, length_m=0.8),
            sensors=dataclasses.replace(rig.sensors, pressure_bandwidth_hz=150.0))
    return out


def _commands(rig, n):
    t = np.arange(n) * rig.control_period_s
    return 5.0 + np.column_stack([1.5 * np.sin(6 * t), -0.9 * np.sin(6 * t + 1), 0.7 * np.sin(3 * t)])


@pytest.mark.parametrize("platform_kg, payload_kg, every_effect, stuck_start", [
    (1.5, 0.5, True, False), (2.0, 0.0, False, False), (0.8, 3.0, True, True)])
def test_c_coupled_plant_is_the_reference(fw_double, rig, platform_kg, payload_kg, every_effect, stuck_start):
    """States, readings, supply and located events, bit for bit, with commands that reverse the
    sliders and (stuck_start: a weak command first) let the weight and friction hold them."""
    from tpmgen.reference.plant import Plant

    other = coupled_variant(rig, platform_kg, payload_kg, every_effect)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    ref, c = Plant(other, seed=3, pistons_m=q0), fw_double.plant(q0, seed=3, params=other)
    volts = _commands(rig, 36)
    if stuck_start:
        volts[:15] = 5.0 + 0.02 * np.sin(np.arange(15))[:, None]
    for v in volts:
        ref.step(v)
        c.step(v)
        np.testing.assert_array_equal(c.measure(), ref.measure())
        np.testing.assert_array_equal(c.state, ref.state)
        assert c.struct.supply_pa == ref.supply_pa
    assert c.events == ref.events and ref.events["friction"] > 0
    assert ref.coupling is not None


def test_scratch_fields_never_reach_a_steps_outputs(fw_double, rig):
    """The plant struct's scratch (abi.SCRATCH_FIELDS: the per-axis and coupled params, the
    coupled work states, the holding forces) is written before it is read in every step: a
    copy whose scratch is all NaN before each step ends it with the same bytes in every other
    field and the same readings, through stick, breakaway, reversal and valve-edge events (why
    the cross-target agreement need not compare them)."""
    import ctypes

    from tpmgen.codegen import abi
    from tpmgen.targets import pil

    dtypes = {"real": np.float64, "u32": np.uint32, "u64": np.uint64, "i32": np.int32}
    scratch = abi.SCRATCH_FIELDS["tpm_plant"]
    other = coupled_variant(rig, 0.8, 3.0)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    c = fw_double.plant(q0, seed=3, params=other)
    volts = _commands(rig, 36)
    volts[:15] = 5.0 + 0.02 * np.sin(np.arange(15))[:, None]
    twin = fw_double.plant(q0, seed=3, params=other)
    for v in volts:
        ctypes.memmove(ctypes.addressof(twin.struct), ctypes.addressof(c.struct), ctypes.sizeof(c.struct))
        for name in scratch:
            field = getattr(type(twin.struct), name)
            ctypes.memmove(ctypes.addressof(twin.struct) + field.offset,
                           np.full(field.size // 8, np.nan).tobytes(), field.size)
        c.step(v)
        twin.step(v)
        assert c.measure().tobytes() == twin.measure().tobytes()
        a, b = pil.compared_arrays(c.struct, dtypes.get), pil.compared_arrays(twin.struct, dtypes.get)
        assert set(a) == set(b) and not any(k.split(".")[0].split("[")[0] in scratch for k in a)
        assert all(a[k].tobytes() == b[k].tobytes() for k in a), [k for k in a if a[k].tobytes() != b[k].tobytes()]
    assert c.events["friction"] > 0 and c.events["valve"] > 0


def test_firmware_loop_with_a_payload_is_the_reference_loop(rig):
    """The firmware closed loop (controller and coupled C plant in one C call) against the
    reference loop, every effect on with a payload: states and commands bit for bit."""
    from tpmgen import trajectory as tr
    from tpmgen.sim import loop

    path = tr.Path.from_dict({"start": [0.0, 0.0, -0.666],
                              "segment": [{"to": [0.0, 0.02, -0.655], "duration_s": 0.15}]}, "short")
    other = coupled_variant(rig, 1.2, 0.6)
    f = loop.run(path, rig, backend="firmware", seed=5, plant_rig=other)
    r = loop.run(path, rig, backend="reference", seed=5, plant_rig=other)
    np.testing.assert_array_equal(f.state, r.state)
    np.testing.assert_array_equal(f.volts, r.volts)


def test_float_coupled_plant_within_its_bound(fw_float, rig):
    """The float C plant, coupled with every effect on, against the double reference: the
    pistons within 2 um over 0.25 s of reversing commands (the open-loop plant, no controller
    to pull it back; measured 0.20 um)."""
    from tpmgen.reference.plant import Plant

    other = coupled_variant(rig, 1.5, 0.5)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    ref, c = Plant(other, seed=3, pistons_m=q0), fw_float.plant(q0, seed=3, params=other)
    worst = 0.0
    for v in _commands(rig, 50):
        ref.step(v)
        c.step(v)
        worst = max(worst, float(np.max(np.abs(c.state[:, 0] - ref.state[:, 0]))))
    assert worst < 2e-6, worst


def test_firmware_refuses_a_coupled_plant_of_another_geometry(rig):
    from tpmgen import trajectory as tr
    from tpmgen.sim import loop

    path = tr.Path.from_dict({"start": [0.0, 0.0, -0.666],
                              "segment": [{"to": [0.0, 0.01, -0.66], "duration_s": 0.05}]}, "short")
    other = coupled_variant(rig, 1.0, 0.0, every_effect=False)
    other = dataclasses.replace(other, geometry=dataclasses.replace(other.geometry,
                                                                    link_length_m=other.geometry.link_length_m * 1.01))
    with pytest.raises(loop.FirmwareLoopMissing, match="geometry.link_length_m"):
        loop.run(path, rig, backend="firmware", seed=5, plant_rig=other)


def test_c_plant_rejects_a_negative_carried_mass(fw, rig):
    from tpmgen.errors import InputError

    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    params = fw.plant_params()
    params.m_carried = -0.1
    with pytest.raises(InputError):
        fw.plant(q0, params=params)
