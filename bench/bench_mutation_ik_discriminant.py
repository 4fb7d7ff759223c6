"""The template mutant tpm_kinematics.c.j2:42:32:0->1 (tpm_ik checks the discriminants
out[1..3] instead of out[0..2]: actuator 1's eq 9 discriminant is never tested, and its
piston q1 is tested as a discriminant too) differs from the committed C only on a pose
inside the reach bound where actuator 1's discriminant is negative while the other two are
not and all three pistons (q1 with its square root clamped at 0, as tpm__ik_expr prints it)
lie in the stroke. This counts such poses among uniform draws over the reach box and a
box around home, in the reference's own discriminant and piston formulas.

    .venv/bin/python bench/bench_mutation_ik_discriminant.py
"""

from __future__ import annotations

import time

import numpy as np

from tpmgen import config
from tpmgen.reference.kinematics import kinematics


def count(k, P):
    disc = np.array(np.broadcast_arrays(*k._disc(P[:, 0], P[:, 1], P[:, 2]))).T
    with np.errstate(invalid="ignore"):
        q = np.array(np.broadcast_arrays(*k._x1(P[:, 0], P[:, 1], P[:, 2]))).T
    q0 = P[:, 0] + np.sqrt(np.maximum(disc[:, 0], 0.0)) - 0.2      # tpm__ik_expr's out[3], default rig
    inside = lambda v: (v >= 0.0) & (v <= k.stroke_m)
    differ = (disc[:, 0] < 0) & (disc[:, 1] >= 0) & (disc[:, 2] >= 0) & (q0 >= 0) & inside(q0) \
        & inside(q[:, 1]) & inside(q[:, 2])
    return int((disc[:, 0] < 0).sum()), int(differ.sum())


def main() -> None:
    rig = config.load_rig()
    k = kinematics(rig)
    rng = np.random.default_rng(2412)
    home = np.asarray(rig.geometry.home_m)
    t0 = time.time()
    for name, lo, hi in (("reach box", -3.3, 3.3), ("home +- 0.6 m", home - 0.6, home + 0.6),
                         ("home +- 0.2 m", home - 0.2, home + 0.2)):
        neg, differ = 0, 0
        for _ in range(10):
            a, b = count(k, rng.uniform(lo, hi, size=(200_000, 3)))
            neg, differ = neg + a, differ + b
        print(f"{name}: 2000000 poses, actuator 1's discriminant < 0 at {neg}, mutant differs at {differ}")
    print(f"{time.time() - t0:.1f} s")


if __name__ == "__main__":
    main()
