"""Chatter of the valve command: how hard the controller works the spool (docs/simulation.md).

All metrics are per actuator axis, from the command voltages V(t_k) sent at the control rate
(one sample per control period Ts), over the run's duration T = N Ts:

- ``reversals_per_s``: direction reversals of the command counting only swings of at least
  ``SWING_V`` (50 mV): a zig-zag with hysteresis, a reversal when V has come back by >= 50 mV
  from its latest extreme; divided by T.
- ``total_variation_v_per_s``: sum_k |V(t_k+1) - V(t_k)| / T.
- ``rms_above_20hz_v``: the RMS of the command's part above 20 Hz (its discrete Fourier
  transform with the bins at or below 20 Hz removed, Parseval).
- ``power_share_above_20hz``: that part's power over the power of V minus its mean (0 for a
  constant command).
- ``longest_saturation_s``: the longest run of consecutive samples with |V - V_c| >= 4.5 V
  (V_c the valve's centre, 5 V), times Ts.
- ``limit_cycle``: a sustained periodic oscillation, True when some window of
  ``LIMIT_CYCLE_WINDOW_S`` (1 s) holds one of at least ``LIMIT_CYCLE_PP_V`` (1 V) peak to
  peak. In each window (hop 0.1 s) the command minus a fitted quadratic (the slow part that
  follows the path) is autocorrelated; its normalised autocorrelation's highest peak after
  its first zero crossing, at a lag P of at most a third of the window (three periods or
  more, >= 3 Hz), must reach ``LIMIT_CYCLE_CORRELATION`` (0.5: at least half of the
  window's remaining power repeats with period P), and the periodic part's sine-equivalent
  peak to peak, 2 sqrt(2 c(P)) with c the autocovariance, must reach 1 V. Noise does not
  repeat (its autocorrelation at any lag is ~ 1 / sqrt(samples)); a single move is removed
  by the quadratic or does not repeat.
"""

from __future__ import annotations

import numpy as np

SWING_V = 0.05
HIGH_FREQUENCY_HZ = 20.0
SATURATION_V = 4.5
LIMIT_CYCLE_WINDOW_S = 1.0
LIMIT_CYCLE_HOP_S = 0.1
LIMIT_CYCLE_PP_V = 1.0
LIMIT_CYCLE_CORRELATION = 0.5
LIMIT_CYCLE_MIN_PERIODS = 3

# A draw's command is "chatter OK" (robustness's share_chatter_ok) when no axis has a limit
# cycle, saturates for longer than CHATTER_OK_SATURATION_S at a stretch, or has more than
# CHATTER_OK_RMS_ABOVE_20HZ_V of RMS above 20 Hz: a command a proportional valve can follow
# without wearing out (a project choice, docs/simulation.md).
CHATTER_OK_SATURATION_S = 0.1
CHATTER_OK_RMS_ABOVE_20HZ_V = 0.25

KEYS = ("reversals_per_s", "total_variation_v_per_s", "rms_above_20hz_v", "power_share_above_20hz",
        "longest_saturation_s", "limit_cycle")


def reversals(v: np.ndarray, swing_v: float = SWING_V) -> int:
    """Direction reversals of a signal, counting swings of at least ``swing_v``."""
    v = np.asarray(v, dtype=float)
    if v.size < 2:
        return 0
    direction = 0
    low = high = extreme = v[0]
    count = 0
    for x in v[1:]:
        if direction == 0:       # until the first swing: from the lowest or highest so far
            low, high = min(low, x), max(high, x)
            if x - low >= swing_v:
                direction, extreme = 1, x
            elif high - x >= swing_v:
                direction, extreme = -1, x
            continue
        if direction > 0:
            if x > extreme:
                extreme = x
            elif extreme - x >= swing_v:
                direction, extreme, count = -1, x, count + 1
        else:
            if x < extreme:
                extreme = x
            elif x - extreme >= swing_v:
                direction, extreme, count = 1, x, count + 1
    return count


def high_frequency(v: np.ndarray, sample_period_s: float, cutoff_hz: float = HIGH_FREQUENCY_HZ) -> tuple[float, float]:
    """(RMS of the part above cutoff_hz, its share of the power of v minus its mean)."""
    v = np.asarray(v, dtype=float)
    n = v.size
    if n < 2:
        return 0.0, 0.0
    x = v - np.mean(v)
    spectrum = np.fft.rfft(x)
    freqs = np.fft.rfftfreq(n, sample_period_s)
    weights = np.full(freqs.size, 2.0)
    weights[0] = 1.0
    if n % 2 == 0:
        weights[-1] = 1.0
    power = weights * np.abs(spectrum) ** 2 / n**2      # Parseval: sum = mean(x^2)
    total = float(np.sum(power))
    above = float(np.sum(power[freqs > cutoff_hz]))
    return float(np.sqrt(above)), (above / total if total > 0.0 else 0.0)


def longest_run(mask: np.ndarray) -> int:
    best = run = 0
    for m in np.asarray(mask, dtype=bool):
        run = run + 1 if m else 0
        best = max(best, run)
    return best


def periodic_part(window: np.ndarray) -> tuple[float, int, float]:
    """(peak normalised autocorrelation after the first zero crossing, its lag in samples,
    sine-equivalent peak to peak of the periodic part) of a window minus a fitted quadratic."""
    n = window.size
    t = np.arange(n, dtype=float)
    x = window - np.polyval(np.polyfit(t, window, 2), t)
    c0 = float(np.dot(x, x)) / n
    if c0 <= 1e-18:
        return 0.0, 0, 0.0
    max_lag = n // LIMIT_CYCLE_MIN_PERIODS
    acov = np.array([np.dot(x[:n - lag], x[lag:]) / n for lag in range(max_lag + 1)])
    r = acov / c0
    below = np.nonzero(r[1:] < 0.0)[0]
    if below.size == 0:
        return 0.0, 0, 0.0
    start = int(below[0]) + 1
    if start >= max_lag:
        return 0.0, 0, 0.0
    lag = start + int(np.argmax(r[start:max_lag + 1]))
    # acov at lag P counts n - P products over n: rescale to the periodic part's power.
    power = max(float(acov[lag]) * n / (n - lag), 0.0)
    return float(r[lag]), lag, float(2.0 * np.sqrt(2.0 * power))


def _present_throughout(window: np.ndarray, lag: int) -> bool:
    """Every period of the window (lag + 1 samples, from its start by steps of lag) swings by
    LIMIT_CYCLE_PP_V or more about the fitted quadratic."""
    t = np.arange(window.size, dtype=float)
    x = window - np.polyval(np.polyfit(t, window, 2), t)
    starts = range(0, window.size - lag, lag)
    return all(float(np.ptp(x[a:a + lag + 1])) >= LIMIT_CYCLE_PP_V for a in starts)


def limit_cycle(v: np.ndarray, sample_period_s: float) -> bool:
    """A sustained periodic oscillation (see the module's docstring)."""
    v = np.asarray(v, dtype=float)
    width = int(round(LIMIT_CYCLE_WINDOW_S / sample_period_s))
    hop = max(1, int(round(LIMIT_CYCLE_HOP_S / sample_period_s)))
    if width < 4 * LIMIT_CYCLE_MIN_PERIODS or v.size < width:
        return False
    for start in range(0, v.size - width + 1, hop):
        window = v[start:start + width]
        corr, lag, pp = periodic_part(window)
        if corr >= LIMIT_CYCLE_CORRELATION and pp >= LIMIT_CYCLE_PP_V and _present_throughout(window, lag):
            return True
    return False


def chatter(volts: np.ndarray, sample_period_s: float, centre_v: float = 5.0) -> dict[str, list]:
    """The chatter metrics of commands (N+1, axes), per axis lists (KEYS)."""
    volts = np.asarray(volts, dtype=float)
    if volts.ndim == 1:
        volts = volts[:, None]
    duration = (volts.shape[0] - 1) * sample_period_s
    out: dict[str, list] = {k: [] for k in KEYS}
    for i in range(volts.shape[1]):
        v = volts[:, i]
        rms_hf, share = high_frequency(v, sample_period_s)
        out["reversals_per_s"].append(reversals(v) / duration if duration > 0 else 0.0)
        out["total_variation_v_per_s"].append(float(np.sum(np.abs(np.diff(v)))) / duration if duration > 0 else 0.0)
        out["rms_above_20hz_v"].append(rms_hf)
        out["power_share_above_20hz"].append(share)
        out["longest_saturation_s"].append(longest_run(np.abs(v - centre_v) >= SATURATION_V) * sample_period_s)
        out["limit_cycle"].append(bool(limit_cycle(v, sample_period_s)))
    return out


def chatter_ok(c: dict) -> bool:
    """No limit cycle, no long saturation, little power above 20 Hz on every axis."""
    return (not any(c["limit_cycle"]) and max(c["longest_saturation_s"]) <= CHATTER_OK_SATURATION_S
            and max(c["rms_above_20hz_v"]) <= CHATTER_OK_RMS_ABOVE_20HZ_V)
