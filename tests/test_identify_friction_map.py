"""The mechanics model of the fit takes each axis's friction map (docs/twin.md, "Friction map"),
checked against the map's equation typed from the docs: per axis the Stribeck velocity, the
seal load, and the factor on K_c, K_s and K_f."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tpmgen import config
from tpmgen.identify import models


def test_mechanical_rate_uses_each_axis_friction_map():
    base = config.load_rig()
    rig = dataclasses.replace(base, friction=dataclasses.replace(
        base.friction, stribeck_velocity_m_per_s=(0.01, 0.02, 0.005), seal_load_n_per_pa=(1e-5, 0.0, 2e-5),
        axis_factor=(1.0, 1.15, 0.9)))
    f = models.mechanical_rate(rig)
    pn = rig.pneumatics
    area = rig.piston_area_m2
    theta = np.array([3.3, 45.0, 22.0])                  # M, K_f, K_c being fitted
    pe = pn.exhaust_pressure_pa
    got = []
    for a in range(3):
        vs, kseal, factor = (rig.friction.stribeck_velocity_m_per_s[a], rig.friction.seal_load_n_per_pa[a],
                             rig.friction.axis_factor[a])
        for x2, pa, pb, sigma in ((0.02, 4.2e5, 3.1e5, 1.0), (-0.05, 3.0e5, 4.4e5, -1.0), (0.004, 5e5, 2e5, 1.0)):
            load = kseal * (pa + pb - 2 * pe)
            fc = theta[2] * factor + load
            fs = pn.static_friction_n * factor + load
            fr = sigma * (fc + (fs - fc) * math.exp(-(x2 / vs) ** 2)) + theta[1] * factor * x2
            want = (area * (pa - pb) - fr) / theta[0]
            value = float(f(x2, pa, pb, sigma, theta, models.axis_friction(rig, a)))
            assert math.isclose(value, want, rel_tol=1e-12, abs_tol=1e-9), (a, x2, value, want)
            got.append(value)
    # the axes differ (axis 1's map used for all would make the three rows equal)
    rows = np.array(got).reshape(3, 3)
    assert not np.allclose(rows[0], rows[1]) and not np.allclose(rows[0], rows[2])
