"""tune's random streams (tpmgen/sim/tune.py) never coincide with robustness's, nor with each
other's: draw i of tune seed s is child i of SeedSequence([s mod 2^32, s div 2^32, 72026]),
robustness --envelope's draw j of seed s' is child j of SeedSequence(s'). numpy concatenates
an entropy list's 32-bit words and pads the pool with zeros, so an entropy list whose width
depends on the seed (the former [72026, s]) made tune's seed s draw robustness's seed
72026 + 2^32 s; the grid below holds those pairs."""

from __future__ import annotations

import itertools

import numpy as np

from tpmgen.sim import envelope as ev
from tpmgen.sim import tune

T = 72026
SEEDS = [0, 1, 3, 5, 2**32 - 1, 2**32, T, T + 2**32 * 3, 5 + 2**32 * 9, 2**63 - 1]


def _state(ss: np.random.SeedSequence) -> tuple:
    return tuple(int(w) for w in ss.generate_state(8))


def test_the_tune_stream_tag_is_the_documented_one():
    assert tune.TUNE_STREAM == T and tune.SAMPLER_STREAM != tune.TUNE_STREAM
    assert tune.seed_entropy(5 + 2**32 * 9, T) == [5, 9, T]
    assert tune.seed_entropy(0, T) == [0, 0, T]


def test_no_tune_draw_is_a_robustness_draw_or_another_tune_draw():
    seen: dict[tuple, tuple] = {}
    for seed in SEEDS:
        rob = ev.streams(seed, 3)
        tun = np.random.SeedSequence(tune.seed_entropy(seed, tune.TUNE_STREAM)).spawn(3)
        for i in range(3):
            for name, ss in (("robustness", rob[i]), ("tune", tun[i])):
                key = _state(ss)
                assert key not in seen, f"{name} (seed {seed}, draw {i}) is {seen[key]}'s stream"
                seen[key] = (name, seed, i)
    # the TPE sampler's seeds: distinct over (seed, trial count), and never a draw's state
    for seed, n in itertools.product(SEEDS, (0, 1, 9, 2**31)):
        key = _state(np.random.SeedSequence([*tune.seed_entropy(seed, tune.SAMPLER_STREAM), n]))
        assert key not in seen, f"sampler (seed {seed}, n {n}) is {seen[key]}'s stream"
        seen[key] = ("sampler", seed, n)


def test_tune_cases_draw_from_the_fixed_width_stream_and_not_robustness(rig):
    env = ev.load(None, rig)
    seed = 3
    cases = tune.cases(env, rig, seed, 2)
    root = np.random.SeedSequence([seed, 0, T])
    want_nominal = root.generate_state(2, dtype=np.uint64) % (2**62)
    assert [c.noise_seed for c in cases[:2]] == [int(w) for w in want_nominal]
    for i, stream in enumerate(root.spawn(2)):
        values, noise = ev.draw(env, rig, stream)
        assert cases[2 + i].plant_values == values and cases[2 + i].noise_seed == noise
    # the seed whose words the former entropy [72026, 3] shared: its robustness draws differ
    for i, stream in enumerate(ev.streams(T + 2**32 * seed, 2)):
        values, noise = ev.draw(env, rig, stream)
        assert cases[2 + i].plant_values != values and cases[2 + i].noise_seed != noise
