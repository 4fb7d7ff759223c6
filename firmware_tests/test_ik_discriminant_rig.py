"""tpm_ik refuses a pose by each actuator's own eq 9 discriminant, on a rig where the other
checks do not cover it.

With c = joint_offset - platform_radius >= 0 (the default rig: c = 0.2 m) a negative
discriminant of actuator 1 always comes with a piston below 0 elsewhere (docs/mutation.md),
so the pistons' stroke check refuses the pose too. With c < 0 (the rig check allows it) it
does not: here R2 = 0.30 m, joint offset 0.10 m (c = -0.2 m), and at p = (0.10, -0.22,
-0.72) m actuator 1's link cannot reach (R1^2 - y^2 - z^2 = 0.5625 - 0.0484 - 0.5184 =
-0.0043 m^2) while actuators 2 and 3 reach, and all three pistons computed with the square
root clamped at 0 lie in the stroke (0.30, 0.168, 0.414 m): only actuator 1's discriminant
refuses it. The tpm_ik under test is the tree's (generated_c/double/tpm_kinematics.c) with
that rig's IK block."""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tpmgen import config
from tpmgen.errors import UnreachableError
from tpmgen.reference.kinematics import kinematics

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from rigtext import edit_rig  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
POSE = (0.10, -0.22, -0.72)
TPM_OK, TPM_E_UNREACHABLE = 0, 3      # tpm.h
R1, R2, OFFSET, STROKE = 0.75, 0.30, 0.10, 0.50


def typed_ik(p):
    """eq 5-9 typed here (actuators at 0, 120, 240 deg): the discriminants and the pistons
    with the square root clamped at 0."""
    x, y, z = p
    disc, q = [], []
    for beta in np.radians([0.0, 120.0, 240.0]):
        along = x * np.cos(beta) + y * np.sin(beta)
        across = -x * np.sin(beta) + y * np.cos(beta)
        d = R1**2 - z**2 - across**2
        disc.append(d)
        q.append(along + R2 + np.sqrt(max(d, 0.0)) - OFFSET)
    return np.array(disc), np.array(q)


def other_rig():
    text = config.shipped_rig_text("ideal")
    for key, value in (("platform_radius_m", str(R2)), ("joint_offset_m", str(OFFSET)),
                       ("home_m", "[0.0, 0.0, -0.70]")):
        text = edit_rig(text, "geometry", key, value)
    rig = config.parse_rig(text)
    assert (rig.geometry.link_length_m, rig.geometry.stroke_m) == (R1, STROKE)
    assert tuple(rig.geometry.actuator_angles_deg) == (0.0, 120.0, 240.0)
    return rig


@pytest.fixture(scope="module")
def rig_and_ik(tmp_path_factory):
    """tpm_ik of generated_c/double (the tree's tpm_kinematics.c as rendered from its template)
    with the other rig's IK block: its tpm__ik_expr printed by the firmware printer from the
    symbolic layer and put in place of the default rig's in a copy of tpm_formulas.h (the
    rest of tpm_ik reads only the stroke and the reach bound, the same for both rigs: the
    pose is inside either bound). Generating the whole firmware of the rig costs 10 s of CPU;
    this, one block and three objects."""
    from tpmgen.codegen.blocks import print_block
    from tpmgen.codegen.printer import PRECISIONS
    from tpmgen.codegen.render import environment
    from tpmgen.model.formulas import position_kinematics_blocks

    rig = other_rig()
    ik_block, _ = position_kinematics_blocks(rig)
    printed = print_block(ik_block, PRECISIONS["double"])
    function = environment("double").from_string('{% import "macros.j2" as m %}{{ m.block_function(b) }}').render(
        b=printed)
    out = tmp_path_factory.mktemp("ik-rig")
    src = REPO / "generated_c" / "double"
    for path in src.glob("*.[ch]"):
        shutil.copy2(path, out / path.name)
    header = (out / "tpm_formulas.h").read_text()
    found = re.search(r"/\*[^\n]*\*/\nstatic inline void tpm__ik_expr\(.*?\n\}\n", header, re.DOTALL)
    assert found, "tpm__ik_expr not found in tpm_formulas.h"
    (out / "tpm_formulas.h").write_text(header[:found.start()] + function.strip() + "\n" + header[found.end():])
    lib = out / "libik.so"
    subprocess.run(["gcc", "-O0", "-fPIC", "-shared", "-ffp-contract=off", "-I", str(out), "-o", str(lib),
                    *(str(out / n) for n in ("tpm_kinematics.c", "tpm_util.c", "tpm_formulas.c")), "-lm"],
                   check=True, capture_output=True, text=True)
    handle = ctypes.CDLL(str(lib))
    handle.tpm_ik.argtypes = (ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double))
    handle.tpm_ik.restype = ctypes.c_int

    def ik(p):
        q = (ctypes.c_double * 3)()
        status = handle.tpm_ik((ctypes.c_double * 3)(*p), q)
        return status, list(q)
    return rig, ik


def test_the_pose_fails_only_actuator_1s_discriminant():
    disc, q = typed_ik(POSE)
    assert disc[0] < 0 and disc[1] >= 0 and disc[2] >= 0
    assert np.all((q >= 0) & (q <= STROKE))
    assert q == pytest.approx([0.30, 0.168, 0.414], abs=1e-3)


def test_firmware_refuses_a_pose_only_actuator_1s_link_cannot_reach(rig_and_ik):
    rig, ik = rig_and_ik
    with pytest.raises(UnreachableError):
        kinematics(rig).ik(POSE)
    assert ik(POSE) == (TPM_E_UNREACHABLE, [0.0, 0.0, 0.0])
    # a step inside actuator 1's reach (y = -0.20 m: R1^2 - y^2 - z^2 = +0.0041 m^2): answered, as typed
    near = (0.10, -0.20, -0.72)
    disc, q = typed_ik(near)
    assert np.all(disc >= 0) and np.all((q >= 0) & (q <= STROKE))
    status, got = ik(near)
    assert status == TPM_OK
    assert got == pytest.approx(q, abs=1e-12)
    assert got == pytest.approx(kinematics(rig).ik(near), abs=1e-12)
