"""The template mutant tpm_kinematics.c.j2:42:32:0->1: tpm_ik checks out[1..3] as the
discriminants instead of out[0..2], so actuator 1's eq 9 discriminant is never tested (its
piston q1, with the square root clamped at 0 as tpm__ik_expr prints it, is tested as a
discriminant too, which the stroke check already does). The mutant answers a pose the
committed C refuses exactly where actuator 1's discriminant is negative while the other
two are not and all three pistons lie in the stroke.

With c = joint_offset - platform_radius and r^2 = R1^2 - z^2 (docs/mutation.md gives the
argument): for c >= 0 no pose does that (q1 >= 0 needs x >= c >= 0, and then the actuator on
the side of y, 2 or 3, has its piston below 0); for c < 0 such poses exist. This counts them
among uniform draws, in the reference's own block values (the firmware's expressions), for
the default rig (c = 0.2 m), a rig with c = 0 and two with c < 0, and checks each differing
pose against the reference's ik (which must refuse it).

    .venv/bin/python bench/bench_mutation_ik_discriminant.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from rigtext import edit_rig  # noqa: E402

from tpmgen import config  # noqa: E402
from tpmgen.errors import UnreachableError  # noqa: E402
from tpmgen.reference.kinematics import kinematics  # noqa: E402

# (name, platform_radius_m, joint_offset_m, home z): the stroke, link length and angles stay the default rig's
GEOMETRIES = (("default (c = +0.20 m)", None, None, None), ("c = 0", "0.10", "0.10", "-0.70"),
              ("c = -0.20 m", "0.30", "0.10", "-0.70"), ("c = -0.30 m", "0.60", "0.30", "-0.73"))


def rig_for(radius, offset, home_z):
    text = config.default_rig_text()
    if radius is not None:
        text = edit_rig(text, "geometry", "platform_radius_m", radius)
        text = edit_rig(text, "geometry", "joint_offset_m", offset)
        text = edit_rig(text, "geometry", "home_m", f"[0.0, 0.0, {home_z}]")
    return config.parse_rig(text)


def differing(k, P):
    """Per pose: the mutant's check passes where the committed one refuses."""
    block = np.array(np.broadcast_arrays(*k._ik(P[:, 0], P[:, 1], P[:, 2]))).T    # disc (3), x1 (3)
    disc, q = block[:, :3], block[:, 3:]
    with np.errstate(invalid="ignore"):
        inside = (q >= 0) & (q <= k.stroke_m)
    committed = np.all(disc >= 0, axis=1) & np.all(inside, axis=1)
    mutant = (disc[:, 1] >= 0) & (disc[:, 2] >= 0) & (q[:, 0] >= 0) & np.all(inside, axis=1)
    return mutant & ~committed


def main() -> None:
    t0 = time.time()
    for name, radius, offset, home_z in GEOMETRIES:
        rig = rig_for(radius, offset, home_z)
        k = kinematics(rig)
        home = np.asarray(rig.geometry.home_m)
        rng = np.random.default_rng(2412)
        first = None
        for box, lo, hi in (("reach box", -3.3, 3.3), ("home +- 0.6 m", home - 0.6, home + 0.6),
                            ("home +- 0.2 m", home - 0.2, home + 0.2)):
            count = 0
            for _ in range(10):
                P = rng.uniform(lo, hi, size=(200_000, 3))
                d = differing(k, P)
                count += int(d.sum())
                if first is None and d.any():
                    first = P[d][0]
            print(f"{name}: {box}: 2000000 poses, mutant differs at {count}")
        if first is not None:
            try:
                k.ik(first)
                refused = "answered (unexpected)"
            except UnreachableError as exc:
                refused = f"refused: {exc}"
            print(f"{name}: first differing pose {first.tolist()}; the reference's ik {refused}")
    print(f"{time.time() - t0:.1f} s")


if __name__ == "__main__":
    main()
