"""tpmgen.reference.Reference offers the contract's methods with the firmware's semantics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpmgen import TpmError
from tpmgen.reference import Reference


@pytest.fixture(scope="module")
def ref():
    return Reference()


def test_kinematics_round_trip(ref):
    q = ref.ik([0.05, -0.03, -0.62])
    assert q.shape == (3,)
    assert np.allclose(ref.fk(q), [0.05, -0.03, -0.62], atol=1e-12)


@pytest.mark.parametrize("call", [
    lambda r: r.ik([0.0, 0.0, -0.9]),
    lambda r: r.ik([math.nan, 0.0, -0.6]),
    lambda r: r.fk([0.1, 0.2]),
    lambda r: r.rpa_deriv([0.1, 0.0, -5.0, 2e5], 0.1),
    lambda r: r.stfsmc_ufs(math.inf),
    lambda r: r.it2_reduce([1.0], [0.5], [0.0]),
    lambda r: r.flow_function(-0.5),
])
def test_bad_input_raises_a_tpmgen_exception(ref, call):
    with pytest.raises(TpmError):
        call(ref)


def test_controller_and_plant(ref):
    ctrl = ref.controller()
    plant = ref.plant(seed=1)
    q0 = ref.ik(ref.rig.geometry.home_m)
    ref_row = np.column_stack([q0, np.zeros((3, 3))])
    for _ in range(5):
        volts = ctrl.step(ref_row, plant.measure())
        plant.step(volts)
    assert volts.shape == (3,) and np.all(np.isfinite(volts))
    assert ref.stfsmc_ufs(-2.0) == 1.0
