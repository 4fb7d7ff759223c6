"""The STOP's planned stop (stop_ramp_expr) against the quartic solved numerically from its
five conditions (docs/protocol.md, STOP): sigma, sigma' and sigma'' at the STOP equal the
segment's, and sigma' = sigma'' = 0 at t = D. A 5x5 linear solve in numpy, not the symbolic
layer's closed form."""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen import config
from tpmgen.model import numeric
from tpmgen.model.formulas import trajectory_blocks


def _quartic(s0, s1, s2, D):
    """Coefficients a_0..a_4 of sigma(t) = sum a_k t^k from the five conditions."""
    rows = [[1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 2, 0, 0],
            [0, 1, 2 * D, 3 * D**2, 4 * D**3], [0, 0, 2, 6 * D, 12 * D**2]]
    return np.linalg.solve(np.array(rows, dtype=float), np.array([s0, s1, s2, 0.0, 0.0]))


@pytest.mark.oracle("b:stop_ramp_expr", by="numpy solve of the quartic's five boundary conditions")
def test_stop_ramp_is_the_quartic_of_its_boundary_conditions():
    block = next(b for b in trajectory_blocks(config.load_rig("default")) if b.name == "stop_ramp_expr")
    fn = numeric.block_function(block)
    rng = np.random.default_rng(2412)
    for _ in range(40):
        D = rng.uniform(0.02, 2.0)
        s0, s1, s2 = rng.uniform(0.0, 1.0), rng.uniform(-2.0, 2.0), rng.uniform(-20.0, 20.0)
        p0, d = rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.1, 0.1, 3)
        a = _quartic(s0, s1, s2, D)
        for t in (0.0, 0.37 * D, D):
            powers = np.array([t**k for k in range(5)])
            sig = a @ powers
            rate = a[1:] @ (np.arange(1, 5) * np.array([t**k for k in range(4)]))
            acc = a[2:] @ (np.array([2.0, 6.0, 12.0]) * np.array([1.0, t, t * t]))
            jerk = a[3:] @ np.array([6.0, 24.0 * t])
            want = np.array([p0 + sig * d, rate * d, acc * d, jerk * d])
            out = np.array([float(v) for v in fn(t, D, s0, s1, s2, *p0, *d)]).reshape(4, 3)
            scale = 1.0 + np.abs(want)
            assert np.all(np.abs(out - want) <= 1e-9 * scale), (t, D, out, want)
        # at rest at D, with the start continuous
        end = np.array([float(v) for v in fn(D, D, s0, s1, s2, *p0, *d)]).reshape(4, 3)
        assert np.allclose(end[1:3], 0.0, atol=1e-9 * (1 + abs(s1) + abs(s2)))
        start = np.array([float(v) for v in fn(0.0, D, s0, s1, s2, *p0, *d)]).reshape(4, 3)
        np.testing.assert_allclose(start[:3], [p0 + s0 * d, s1 * d, s2 * d], rtol=1e-12, atol=1e-15)
