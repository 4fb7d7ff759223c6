"""Fixtures of the firmware tests: the default rig and the host builds of generated_c/."""

from __future__ import annotations

import pytest

from tpmgen import config
from tpmgen.firmware import Firmware


@pytest.fixture(scope="session")
def rig():
    return config.load_rig()


@pytest.fixture(scope="session", params=["double", "float"])
def fw(request):
    return Firmware.load(request.param)


@pytest.fixture(scope="session")
def fw_double():
    return Firmware.load("double")


@pytest.fixture(scope="session")
def fw_float():
    return Firmware.load("float")


@pytest.fixture(scope="session")
def emulated_verify(rig):
    """``run(target, precision)``: targets.verify's summary on the emulated target, with
    EMULATED_CASES random vectors per function, computed once per session and worker
    (firmware_tests/emulated.py)."""
    from emulated import EMULATED_CASES

    from tpmgen.targets import build as targets

    summaries = {}

    def run(target: str, precision: str) -> dict:
        if (target, precision) not in summaries:
            summaries[target, precision] = targets.verify(target, rig, precision, cases=EMULATED_CASES)
        return summaries[target, precision]

    return run


@pytest.fixture(scope="session")
def rig_text_singular():
    """The default rig with the joint offset equal to the platform radius (Q_i = x1_i)."""
    text = config.default_rig_text()
    return text.replace("joint_offset_m = 0.30", "joint_offset_m = 0.10").replace(
        "home_m = [0.0, 0.0, -0.666]", "home_m = [0.0, 0.0, -0.70]")
