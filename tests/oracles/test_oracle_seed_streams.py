"""Monte Carlo streams: run i of seed s is child i of SeedSequence(s), and no (s, i) shares a
stream with another (s', j)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tpmgen.errors import TpmError
from tpmgen.sim import robustness


def _stream(seed, index, n=4):
    """The first raw words of run (seed, index)'s generator, as draw() builds it."""
    ss = np.random.SeedSequence(seed, spawn_key=(index,))
    return tuple(np.random.default_rng(ss).integers(0, 2**63, n))


def test_run_i_is_child_i_of_the_seeds_spawn():
    for seed in (0, 7, 2**40 + 3):
        children = np.random.SeedSequence(seed).spawn(5)
        for i, child in enumerate(children):
            want_rng = np.random.default_rng(child)
            want = {name: float(1.0 + 0.3 * want_rng.uniform(-1.0, 1.0)) for name, _, _ in robustness.PARAMETERS}
            factors, noise_seed = robustness.draw(seed, i, 0.3)
            assert factors == want and noise_seed == int(want_rng.integers(0, 2**62))


def test_no_two_seed_index_pairs_share_a_stream():
    """Every pair over a grid that includes the pairs a seed-plus-index or a [seed, index]
    entropy list makes collide: (s + i) collides (0, 1) with (1, 0); [s, i] collides
    (5 + 2^32 7, 3) with (5, 7 + 2^32 3) (the words of a big seed run into the index's)."""
    seeds = [0, 1, 2, 3, 5, 7, 2**32 - 1, 2**32, 5 + 2**32 * 7, 2**63 - 1]
    indices = [0, 1, 2, 3, 7, 199, 2**32 - 1, 2**32, 7 + 2**32 * 3]
    seen = {}
    for seed, index in itertools.product(seeds, indices):
        key = _stream(seed, index)
        assert key not in seen, f"(seed {seed}, index {index}) shares its stream with {seen[key]}"
        seen[key] = (seed, index)
    # the assembled entropy differs, not only the first draws
    entropy = {tuple(np.random.SeedSequence(s, spawn_key=(i,)).generate_state(8)) for s, i in seen.values()}
    assert len(entropy) == len(seen)


def test_draws_differ_across_seeds_for_the_same_index():
    a, sa = robustness.draw(0, 1, 0.3)
    b, sb = robustness.draw(1, 0, 0.3)
    c, sc = robustness.draw(1, 1, 0.3)
    assert a != b and a != c and b != c and len({sa, sb, sc}) == 3


def test_negative_seed_or_index_is_an_error():
    with pytest.raises(TpmError, match="seed and run index"):
        robustness.draw(-1, 0, 0.3)
    with pytest.raises(TpmError, match="seed and run index"):
        robustness.draw(0, -2, 0.3)
