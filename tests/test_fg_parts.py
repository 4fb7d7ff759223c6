"""F alone, G alone and the laws' numerators: the controller's model F and G of one valve
branch give rpa_FG_expr's numbers bit for bit, and the numerators are the laws' own steps."""

import numpy as np
import pytest

from tpmgen import config
from tpmgen.model import numeric
from tpmgen.model.formulas import actuator_blocks
from tpmgen.symbolic import controller as sc


@pytest.fixture(scope="module")
def blocks():
    return {b.name: b for b in actuator_blocks(config.load_rig("default"))}


def _states(n=400, seed=3):
    """Positions over and past the stroke, velocities of both signs, pressures from below the
    exhaust to the supply (choked, subsonic and reversed flow on both chambers)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.01, 0.51, n)
    v = rng.uniform(-1.0, 1.0, n)
    pa = rng.uniform(0.5e5, 6.5e5, n)
    pb = rng.uniform(0.5e5, 6.5e5, n)
    return x, v, pa, pb


def test_f_and_g_alone_are_rpa_FG_bit_for_bit(blocks):
    fg = numeric.block_function(blocks["rpa_FG_expr"])
    f_only = numeric.block_function(blocks["rpa_F_expr"])
    g_only = numeric.block_function(blocks["rpa_G_expr"])
    x, v, pa, pb = _states()
    for sign in (1.0, -1.0):
        u = np.full_like(x, sign)
        F, G = (np.asarray(a, dtype=float) for a in fg(x, v, pa, pb, u))
        (F1,) = f_only(x, v, pa, pb)
        (G1,) = g_only(x, pa, pb, u)
        assert np.array_equal(np.asarray(F1, dtype=float).view(np.int64), F.view(np.int64))
        assert np.array_equal(np.asarray(G1, dtype=float).view(np.int64), G.view(np.int64))
    # The two branches differ (so the test tells them apart), and G does not read v.
    assert not np.array_equal(fg(x, v, pa, pb, np.ones_like(x))[1], fg(x, v, pa, pb, -np.ones_like(x))[1])
    assert [s.name for s in blocks["rpa_G_expr"].inputs] == ["x1", "x3", "x4", "u"]


@pytest.mark.parametrize("law, numerator", [(sc.smc_law, sc.smc_numerator),
                                            (sc.feedforward, sc.feedforward_numerator)])
def test_numerators_are_the_laws_own_steps(law, numerator):
    full, part = law(), numerator()
    (n_sym,) = part.outputs
    k = [name for name, _ in full.steps].index(n_sym) + 1
    assert part.steps == full.steps[:k]
    assert set(part.gains) <= set(full.gains) and set(part.inputs) <= set(full.inputs)
