"""Back-to-back: the generated C against the numpy reference (kinematics, pneumatics, plant)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpmgen.targets.verify import TOLERANCES, verify_host
from tpmgen.errors import InputError, SingularError, UnreachableError
from tpmgen.reference.kinematics import kinematics
from tpmgen.reference.pneumatics import pneumatics


@pytest.fixture(scope="module", params=["double", "float"])
def results(request, rig):
    from tpmgen.firmware import Firmware

    fw = Firmware.load(request.param)
    return request.param, {r.signal: r for r in verify_host(rig, fw, cases=10000, seed=7)}


def test_every_signal_within_its_tolerance(results):
    precision, by_signal = results
    assert set(by_signal) == set(TOLERANCES[precision]) | {"measured_pressure_pa"}
    failing = {name: r for name, r in by_signal.items() if not r.passed}
    assert not failing, f"{precision}: {failing}"
    assert by_signal["ik_m"].cases == 10000


def test_double_kinematics_to_the_last_bits(results):
    """The reference evaluates the firmware's kinematics, actuator and plant blocks with its
    operations (tpmgen.model.numeric), the plant's parameters passed at run time as the
    C passes them: the same bits in double, plant events and noise included."""
    precision, by_signal = results
    signals = ("ik_m", "fk_m", "flow", "rpa_deriv", "rpa_F", "rpa_G", "plant_position_m",
               "plant_velocity_m_s", "plant_pressure_pa", "plant_spool", "plant_perturbed_position_m",
               "measured_pressure_pa", "encoder_m")
    if precision == "double":
        for signal in signals:
            assert by_signal[signal].max_abs_err == 0.0, signal
    else:
        # The float build really computes in single precision (a build that fell back to
        # double would be bit-identical here) and stays inside its bounds.
        for signal in ("ik_m", "fk_m", "rpa_deriv", "rpa_F", "rpa_G", "plant_position_m", "plant_pressure_pa"):
            assert by_signal[signal].max_abs_err > 0.0, signal
        for signal in signals:
            assert by_signal[signal].worst_ratio <= 1.0, signal


UNREACHABLE_POSES = [
    [0.0, 0.0, -0.80],        # links too short
    [0.0, 0.0, -0.10],        # pistons beyond the stroke end (x1 = 0.543 m)
    [0.6, 0.0, -0.60],        # far outside
]


@pytest.mark.parametrize("pose", UNREACHABLE_POSES)
def test_unreachable_pose_raises_in_both(fw, rig, pose):
    with pytest.raises(UnreachableError):
        kinematics(rig).ik(pose)
    with pytest.raises(UnreachableError):
        fw.ik(pose)


@pytest.mark.parametrize("bad", [[math.nan, 0, -0.6], [0, math.inf, -0.6]])
def test_nonfinite_input_is_an_input_error(fw, bad):
    with pytest.raises(InputError):
        fw.ik(bad)
    with pytest.raises(InputError):
        fw.fk(bad)


def test_fk_outside_stroke(fw):
    with pytest.raises(UnreachableError):
        fw.fk([0.1, 0.2, 0.6])
    with pytest.raises(UnreachableError):
        fw.fk([-0.01, 0.2, 0.3])


def test_fk_singular_where_all_q_vanish(tmp_path, rig_text_singular):
    """S = Q1Q2 + Q2Q3 + Q1Q3 = 0 at Q = 0: a rig whose joint offset equals R2 reaches it at x1 = 0."""
    from tpmgen import config
    from tpmgen.codegen.render import generate
    from tpmgen.firmware import Firmware

    rig = config.parse_rig(rig_text_singular)
    generate(rig, tmp_path / "c", "double")
    fw = Firmware.load("double", source_dir=tmp_path / "c" / "double")
    with pytest.raises(SingularError):
        fw.fk([0.0, 0.0, 0.0])
    with pytest.raises(SingularError):
        kinematics(rig).fk([0.0, 0.0, 0.0])


def test_flow_function_guards(fw, rig):
    """Double: the reference's value bit for bit (verify holds 1e-12 and sees 0). Float: its
    bound from TOLERANCES, wide only near pr = 1 where eq 21's square root amplifies rounding."""
    pnm = pneumatics(rig)
    tol = TOLERANCES[fw.precision]["flow"]
    for pr in (0.0, 0.3, 0.5282817877171742, 0.6, 0.9, 0.99, 0.999999, 1.0, 1.5):
        want = float(pnm.flow_function(pr))
        if fw.precision == "double":
            assert fw.flow_function(pr) == want, pr
        else:
            assert abs(fw.flow_function(pr) - want) <= tol.abs_tol + tol.rel_tol * abs(want), pr
            if pr <= 0.9:      # away from pr = 1 single precision's rounding, not the bound
                assert fw.flow_function(pr) == pytest.approx(want, rel=1e-6, abs=1e-7), pr
    assert fw.flow_function(1.0) == 0.0
    assert fw.flow_function(7.0) == 0.0
    assert fw.flow_function(0.0) == 1.0
    with pytest.raises(InputError):
        fw.flow_function(-0.1)


def test_actuator_functions_reject_bad_states(fw):
    with pytest.raises(InputError):
        fw.rpa_deriv([0.2, 0.0, -1.0, 2e5], 0.1)      # negative pressure
    with pytest.raises(InputError):
        fw.rpa_deriv([0.2, 0.0, 3e5, 2e5], 1.5)       # opening beyond full
    with pytest.raises(InputError):
        fw.rpa_FG([0.7, 0.0, 3e5, 2e5], 0.1)          # outside the stroke
    with pytest.raises(InputError):
        fw.rpa_FG([0.2, math.nan, 3e5, 2e5], 0.1)


def test_actuator_functions_reject_implausible_states_as_the_reference_does(fw, rig):
    """Beyond the supervisor's plausibility limits (speed, chamber pressures) both reject the
    state before the arithmetic (no overflow on a finite input: docs/proof.md); just inside them
    both compute."""
    from tpmgen.reference import Reference
    from tpmgen.symbolic.supervisor import limit_values

    lim = limit_values(rig)
    ref = Reference(rig)
    bad = ([0.2, 1.01 * lim["V_MAX"], 3e5, 2e5], [0.2, 0.0, 1.01 * lim["P_MAX"], 2e5],
           [0.2, 0.0, 3e5, 0.99 * lim["P_MIN"]], [0.2, 0.0, 1e-300, 2e5], [0.2, -1e300, 3e5, 2e5])
    for x in bad:
        for impl in (fw, ref):
            with pytest.raises(InputError):
                impl.rpa_deriv(x, 0.1)
            with pytest.raises(InputError):
                impl.rpa_FG(x, 0.1)
    edge = [0.2, -lim["V_MAX"], lim["P_MAX"], lim["P_MIN"]]
    assert np.all(np.isfinite(fw.rpa_deriv(edge, 0.1)))
    ref_d = np.asarray(ref.rpa_deriv(edge, 0.1))
    if fw.precision == "double":
        assert np.array_equal(np.asarray(fw.rpa_deriv(edge, 0.1)), ref_d)


def test_plant_rejects_nonfinite_voltage(fw, rig):
    plant = fw.plant(kinematics(rig).ik(np.asarray(rig.geometry.home_m)), seed=1)
    before = plant.state
    with pytest.raises(InputError):
        plant.step([5.0, math.nan, 5.0])
    assert np.array_equal(plant.state, before)


# The plant with runtime parameters (tpm_plant_params) ---------------------------------------

def test_plant_params_default_are_the_rigs(fw, rig):
    from tpmgen.model.formulas import plant_parameter_values

    got = fw.plant(kinematics(rig).ik(np.asarray(rig.geometry.home_m))).params
    want = plant_parameter_values(rig)
    assert set(got) == set(want)
    for name, value in want.items():
        assert got[name] == pytest.approx(value, rel=1e-7 if fw.precision == "float" else 0.0), name


def test_perturbed_plant_equals_the_reference_of_the_perturbed_rig(fw_double, rig):
    """One firmware, another plant: the C plant with a perturbed rig's parameters is the
    reference plant of that rig bit for bit, events included, and far from the nominal plant."""
    from tpmgen.targets.verify import perturbed_plant_rig
    from tpmgen.reference.plant import Plant

    other = perturbed_plant_rig(rig)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    ref, c, nominal = Plant(other, seed=3, pistons_m=q0), fw_double.plant(q0, seed=3, params=other), Plant(rig, seed=3)
    t = np.arange(200) * rig.control_period_s
    volts = 5.0 + np.column_stack([1.5 * np.sin(4 * t), -1.0 * np.sin(6 * t + 1), 0.8 * np.sin(3 * t)])
    for v in volts:
        ref.step(v)
        c.step(v)
        nominal.step(v)
        np.testing.assert_array_equal(c.measure(), ref.measure())
        np.testing.assert_array_equal(c.state, ref.state)
    assert c.events == ref.events and c.events["friction"] >= 3 and c.events["valve"] >= 3
    assert c.edge_fallbacks == ref.edge_fallbacks
    assert np.abs(nominal.state[:, 0] - ref.state[:, 0]).max() > 1e-3


def test_plant_rejects_parameters_out_of_range(fw, rig):
    from tpmgen.errors import InputError as Err

    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    for name, value in [("M", 0.0), ("P_s", 0.9e5), ("V_dz", 6.0), ("tau_v", -1.0), ("restitution", 1.5),
                        ("A", math.nan)]:
        params = fw.plant_params()
        setattr(params, name, value)
        with pytest.raises(Err):
            fw.plant(q0, params=params)
    params = fw.plant_params()
    params.l = 0.1                       # a shorter stroke: the pistons at home (0.145 m) are beyond it
    with pytest.raises(Err):
        fw.plant(q0, params=params)


def test_firmware_loop_runs_a_perturbed_plant(rig):
    """tpmgen.sim.loop's firmware backend with plant_rig: the nominal controller against the
    perturbed plant, as the reference backend computes it, bit for bit."""
    from tpmgen import trajectory as tr
    from tpmgen.targets.verify import perturbed_plant_rig
    from tpmgen.sim import loop

    path = tr.Path((0.0, 0.0, -0.666), (tr.Segment((0.02, -0.01, -0.65), 0.4),), name="short")
    other = perturbed_plant_rig(rig)
    f = loop.run(path, rig, backend="firmware", seed=5, plant_rig=other)
    r = loop.run(path, rig, backend="reference", seed=5, plant_rig=other)
    nominal = loop.run(path, rig, backend="firmware", seed=5)
    np.testing.assert_array_equal(f.state, r.state)
    np.testing.assert_array_equal(f.volts, r.volts)
    assert np.abs(nominal.state[:, :, 0] - f.state[:, :, 0]).max() > 1e-5
    import dataclasses

    gas = dataclasses.replace(other, pneumatics=dataclasses.replace(other.pneumatics, specific_heat_ratio=1.3))
    with pytest.raises(loop.FirmwareLoopMissing, match="specific_heat_ratio"):
        loop.run(path, rig, backend="firmware", plant_rig=gas)
    # the pressure reading's step is compiled into the plant as well (it was once let through)
    adc = dataclasses.replace(other, sensors=dataclasses.replace(other.sensors, pressure_resolution_pa=1.0))
    with pytest.raises(loop.FirmwareLoopMissing, match="pressure_resolution_pa"):
        loop.run(path, rig, backend="firmware", plant_rig=adc)


def test_edge_roots_need_no_fallback_in_either_precision(fw, rig):
    """The point just past each dead-zone edge's Newton root is past the edge in the C plant
    of both precisions (the float build's event tolerance is resolvable: with 1e-12 of the
    step, half the crossings of this profile fell back to regula falsi)."""
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plant = fw.plant(q0, seed=0)
    for k in range(400):
        plant.step(5.0 + np.array([1.5 * np.sin(k / 7), 0.4 * np.sin(k / 3), 0.2 * np.cos(k / 2)]))
    assert plant.events["valve"] >= 200 and plant.edge_fallbacks == 0
