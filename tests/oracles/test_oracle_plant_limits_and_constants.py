"""The spool's stroke limit (tpmgen/model/plant.py) and the rig constants the firmware's header
takes from tpmgen/model/formulas.py, against their documented definitions typed here: a
spool past +-1 is put on the limit and its outward velocity stops, inside it is left alone,
and the limit is mirror-symmetric (also on the limit itself); the reach bound is
2 (D + l + R1 + R2), the plant's RK4 step the control period over the sub-steps."""

from __future__ import annotations

import itertools
import math

import pytest

from tpmgen.config import load_rig
from tpmgen.model import formulas
from tpmgen.model.plant import spool_stroke_limit

POSITIONS = (-1.5, -1.0 - 2**-52, -1.0, -1.0 + 2**-53, -0.3, 0.0, 0.3, 1.0 - 2**-53, 1.0, 1.0 + 2**-52, 1.5)
VELOCITIES = (-2.0, -1e-9, 0.0, 1e-9, 2.0)


def documented(position, velocity):
    if position > 1.0:
        return 1.0, min(velocity, 0.0)
    if position < -1.0:
        return -1.0, max(velocity, 0.0)
    return position, velocity


def test_stroke_limit_is_the_documented_one_and_mirror_symmetric():
    for p, v in itertools.product(POSITIONS, VELOCITIES):
        got = spool_stroke_limit(p, v)
        assert got == documented(p, v), (p, v)
        mp, mv = spool_stroke_limit(-p, -v)
        assert (mp, mv) == (-got[0], -got[1]), (p, v)


def test_header_constants_are_their_definitions():
    rig = load_rig()
    g = rig.geometry
    want_reach = 2.0 * (g.joint_offset_m + g.stroke_m + g.link_length_m + g.platform_radius_m)
    assert formulas.reach_bound_m(rig) == pytest.approx(want_reach, rel=1e-15)
    values = {macro: value for macro, value, _, _ in formulas.constants_for_header(rig)}
    assert values["TPM_REACH_M"] == pytest.approx(want_reach, rel=1e-15)
    assert values["TPM_PLANT_STEP_S"] == pytest.approx(rig.control_period_s / rig.sampling.plant_substeps, rel=1e-15)
    assert rig.sampling.plant_substeps > 1        # a step multiplied by the sub-steps would differ
    assert values["TPM_CONTROL_PERIOD_S"] == pytest.approx(1.0 / rig.sampling.control_rate_hz, rel=1e-12)
    assert math.isfinite(values["TPM_CONSEQUENT_MAX"]) and values["TPM_CONSEQUENT_MAX"] > 0


def test_command_queue_holds_the_whole_periods_of_the_longest_latency():
    """floor(MAX_LATENCY_S rate) whole periods, plus the command being replaced and the one
    replacing it; counted in exact arithmetic (0.1 s at 200 Hz is 20 periods, though the
    double product may round either way)."""
    import dataclasses
    from fractions import Fraction

    rig = load_rig()
    latency = Fraction(str(formulas.MAX_LATENCY_S))
    for rate in (200.0, 1000.0, 50.0, 30.0, 333.0):
        r = dataclasses.replace(rig, sampling=dataclasses.replace(rig.sampling, control_rate_hz=rate))
        want = math.floor(latency * Fraction(str(rate))) + 2
        assert formulas.command_queue_length(r) == want, rate
