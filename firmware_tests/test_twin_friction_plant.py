"""The generated C plant with the twin's friction map (Stribeck, seal load, per axis) against
the reference plant, bit for bit in double; the C plant's checks of the per-axis parameters."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tpmgen.reference.kinematics import kinematics


def friction_variant(rig, stribeck, seal, factor, tube_m, conductance=0.0, bandwidth_hz=0.0, jitter_s=0.0):
    return dataclasses.replace(
        rig, friction=dataclasses.replace(rig.friction, stribeck_velocity_m_per_s=stribeck,
                                          seal_load_n_per_pa=seal, axis_factor=factor),
        tubes=dataclasses.replace(rig.tubes, length_m=tube_m),
        supply=dataclasses.replace(rig.supply, regulator_conductance_kg_per_s_pa=conductance, line_volume_m3=3e-4),
        sensors=dataclasses.replace(rig.sensors, pressure_bandwidth_hz=bandwidth_hz, sample_jitter_s=jitter_s))


@pytest.mark.parametrize("stribeck, seal, factor, tube_m, conductance, bandwidth_hz, jitter_s", [
    ((0.01, 0.02, 0.0), (1e-5, 2e-5, 0.0), (1.0, 1.3, 0.8), 0.8, 4e-8, 150.0, 0.0),
    ((0.005, 0.005, 0.005), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 0.0, 0.0, 0.0, 0.0015),
])
def test_c_plant_friction_map_is_the_reference(fw_double, rig, stribeck, seal, factor, tube_m, conductance,
                                               bandwidth_hz, jitter_s):
    """Commands that reverse the pistons and let them stick (stick-slip with the Stribeck
    drop), on the twin's latency and spool, with and without the tubes (their volume and
    transport delay), the supply droop, the pressure sensors' lag and the sample-timing jitter:
    states, supply, readings and located events."""
    from tpmgen.reference.plant import Plant

    other = friction_variant(rig, stribeck, seal, factor, tube_m, conductance, bandwidth_hz, jitter_s)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    ref, c = Plant(other, seed=3, pistons_m=q0), fw_double.plant(q0, seed=3, params=other)
    t = np.arange(60) * rig.control_period_s
    volts = 5.0 + np.column_stack([1.5 * np.sin(6 * t), -0.9 * np.sin(6 * t + 1), 0.7 * np.sin(3 * t)])
    for v in volts:
        ref.step(v)
        c.step(v)
        np.testing.assert_array_equal(c.measure(), ref.measure())
        np.testing.assert_array_equal(c.state, ref.state)
        assert c.struct.supply_pa == ref.supply_pa
    assert c.events == ref.events and ref.events["friction"] > 0
    assert (ref.supply_pa < rig.pneumatics.supply_pressure_pa) == (conductance > 0.0)


def test_c_plant_rejects_bad_friction_parameters(fw, rig):
    from tpmgen.errors import InputError

    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    for name, value in [("v_s_a", -0.01), ("K_seal_c", -1e-6), ("friction_factor_b", 0.0),
                        ("friction_factor_a", float("nan")), ("G_reg", -1e-9), ("V_line", 0.0), ("f_p", -1.0), ("sample_jitter_s", -1e-3)]:
        params = fw.plant_params()
        setattr(params, name, value)
        with pytest.raises(InputError):
            fw.plant(q0, params=params)
