"""The valve command's chatter metrics on synthetic signals whose answers are known."""

import numpy as np
import pytest

from tpmgen.sim import chatter as ch

TS = 0.005                      # 200 Hz, the control rate
T = np.arange(0, 4.0 + TS / 2, TS)


def axis(v, key):
    return ch.chatter(v[:, None], TS)[key][0]


def test_reversals_count_only_swings_of_50_mv():
    tri = 5.0 + 0.5 * (2 * np.abs((T * 4) % 1 - 0.5) * 2 - 1)       # 4 Hz triangle, 1 V pp: 8 turns per s
    assert axis(tri, "reversals_per_s") == pytest.approx(8.0, abs=0.3)
    small = 5.0 + 0.02 * np.sign(np.sin(2 * np.pi * 40 * T))        # 40 mV pp: below the swing threshold
    assert axis(small, "reversals_per_s") == 0.0
    assert ch.reversals([0.0, -0.04, 0.02, 0.0, 0.07, 0.0]) == 1     # -0.04 -> 0.07 up, 0.07 -> 0.0 down


def test_total_variation():
    ramp = 5.0 + 0.5 * T                         # 0.5 V/s monotone
    assert axis(ramp, "total_variation_v_per_s") == pytest.approx(0.5, rel=1e-9)


def test_power_above_20_hz_by_parseval():
    n = 800                                      # 4 s: whole periods of both tones
    t = np.arange(n) * TS
    low, high = 2.0 * np.sin(2 * np.pi * 5 * t), 0.3 * np.sin(2 * np.pi * 40 * t)
    v = 5.0 + low + high
    rms, share = ch.high_frequency(v, TS)
    assert rms == pytest.approx(0.3 / np.sqrt(2), rel=1e-9)
    assert share == pytest.approx(0.045 / (2.0 + 0.045), rel=1e-9)
    assert ch.high_frequency(np.full(n, 7.0), TS) == (0.0, 0.0)


def test_longest_saturation():
    v = np.full(T.size, 5.0)
    v[100:160] = 9.6            # 60 samples at >= 4.5 V above the centre
    v[300:310] = 0.2
    assert axis(v, "longest_saturation_s") == pytest.approx(60 * TS)
    v[100:160] = 9.4            # 4.4 V: not saturated
    assert axis(v, "longest_saturation_s") == pytest.approx(10 * TS)


@pytest.mark.parametrize("freq_hz", [4.0, 11.0, 23.7, 60.0])
def test_sustained_oscillation_is_a_limit_cycle(freq_hz):
    rng = np.random.default_rng(1)
    v = 5.0 + 0.6 * np.sin(2 * np.pi * freq_hz * T) + 0.1 * rng.standard_normal(T.size)   # 1.2 V pp
    assert axis(v, "limit_cycle") is True
    bang = 5.0 + 5.0 * np.sign(np.sin(2 * np.pi * freq_hz * T))                           # 0-10 V bang-bang
    assert axis(np.clip(bang, 0, 10), "limit_cycle") is True


def test_what_is_not_a_limit_cycle():
    rng = np.random.default_rng(2)
    assert axis(5.0 + 0.4 * np.sin(2 * np.pi * 15 * T), "limit_cycle") is False          # 0.8 V pp: too small
    assert axis(5.0 + 2.0 * rng.standard_normal(T.size), "limit_cycle") is False         # noise does not repeat
    burst = np.full(T.size, 5.0)
    burst[200:320] += 1.0 * np.sin(2 * np.pi * 15 * T[200:320])                          # 0.6 s only
    assert axis(burst, "limit_cycle") is False
    s = np.clip(T / 2.0, 0, 1)
    move = 5.0 + 3.0 * (10 * s**3 - 15 * s**4 + 6 * s**5)                                # one quintic move
    assert axis(move, "limit_cycle") is False
    square_path = 5.0 + 2.0 * np.sign(np.sin(2 * np.pi * 0.5 * T))                      # 0.5 Hz: too slow
    assert axis(square_path, "limit_cycle") is False


def test_chatter_ok_summary():
    quiet = ch.chatter(np.full((T.size, 3), 5.0), TS)
    assert ch.chatter_ok(quiet)
    loud = ch.chatter(5.0 + 5.0 * np.sign(np.sin(2 * np.pi * 13 * T))[:, None].repeat(3, 1), TS)
    assert not ch.chatter_ok(loud) and all(loud["limit_cycle"])
    assert set(quiet) == set(ch.KEYS) and all(len(v) == 3 for v in quiet.values())
