"""Back-to-back: the generated C against the numpy reference (kinematics, pneumatics, plant)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpmgen.codegen.verify import TOLERANCES, verify_host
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
    precision, by_signal = results
    if precision != "double":
        pytest.skip("double only")
    assert by_signal["ik_m"].max_abs_err < 1e-14
    assert by_signal["fk_m"].max_abs_err < 1e-14
    assert by_signal["plant_position_m"].max_abs_err < 1e-12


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
    pnm = pneumatics(rig)
    for pr in (0.0, 0.3, 0.5282817877171742, 0.9, 0.999999, 1.0, 1.5):
        assert fw.flow_function(pr) == pytest.approx(float(pnm.flow_function(pr)), abs=2e-3)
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


def test_plant_rejects_nonfinite_voltage(fw, rig):
    plant = fw.plant(kinematics(rig).ik(np.asarray(rig.geometry.home_m)), seed=1)
    before = plant.state
    with pytest.raises(InputError):
        plant.step([5.0, math.nan, 5.0])
    assert np.array_equal(plant.state, before)
