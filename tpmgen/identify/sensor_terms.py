"""The pressure sensors' known effects taken out of the logged pressures before the fit.

The rig file gives the transducers' zero-point offset (`sensors.pressure_offset_pa`, added to
every reading) and their first-order lag (`sensors.pressure_bandwidth_hz`, f_p: the reading y
follows the chamber pressure P by y' = 2 pi f_p (P - y), tpmgen.symbolic.sensor_dynamics). Both
are known terms: the fit's models take the chamber pressure, so the logs' readings are mapped
back (chamber_pressures). A rig file without them (0) leaves the logs as they are.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tpmgen.errors import InputError


def describe(rig) -> str:
    offset = float(rig.sensors.pressure_offset_pa)
    f_p = float(rig.sensors.pressure_bandwidth_hz)
    parts = ([f"the offset {offset:g} Pa"] if offset else []) + ([f"the {f_p:g} Hz lag"] if f_p > 0 else [])
    return " and ".join(parts)


def substep_gain(rig) -> float:
    """g of the plant's filter update y + (P - y) g once a sub-step
    (tpmgen.symbolic.sensor_dynamics.gain); 0 without the lag."""
    from tpmgen.symbolic import sensor_dynamics as sd

    f_p = float(rig.sensors.pressure_bandwidth_hz)
    if f_p <= 0.0:
        return 0.0
    h = rig.control_period_s / rig.sampling.plant_substeps
    return float(sd.gain().subs({sd.bandwidth: f_p, sd.step: h}).evalf())


def substep_update(rig) -> tuple[float, float, float]:
    """(c_y, c_0, c_1) of the plant's filter update y' = c_y y + c_0 P_0 + c_1 P_1 once a sub-step,
    P_0 and P_1 the chamber pressure at the sub-step's start and end
    (tpmgen.symbolic.sensor_dynamics.filter_update, linear in the three); (1, 0, 0) without the lag."""
    import sympy as sp

    from tpmgen.symbolic import sensor_dynamics as sd

    f_p = float(rig.sensors.pressure_bandwidth_hz)
    if f_p <= 0.0:
        return 1.0, 0.0, 0.0
    h = rig.control_period_s / rig.sampling.plant_substeps
    update = sd.filter_update()
    return tuple(float(sp.diff(update, x).subs({sd.bandwidth: f_p, sd.step: h}).evalf())
                 for x in (sd.filtered, sd.chamber_start, sd.chamber))


def ramp_lag_s(rig) -> float:
    """The lag of the sensor's reading behind a pressure ramp, as the plant runs the filter: the
    L for which the plant's update (tpmgen.symbolic.sensor_dynamics.filter_update) maps the
    reading P - L r of a ramp of rate r to P + r h - L r one sub-step h later; 0 without the lag."""
    import sympy as sp

    from tpmgen.symbolic import sensor_dynamics as sd

    f_p = float(rig.sensors.pressure_bandwidth_hz)
    if f_p <= 0.0:
        return 0.0
    h = rig.control_period_s / rig.sampling.plant_substeps
    lag, rate, start = sp.symbols("L r P0", real=True)
    balance = sd.filter_update().subs({sd.filtered: start - lag * rate, sd.chamber_start: start,
                                       sd.chamber: start + rate * sd.step}) - (start + rate * sd.step - lag * rate)
    (solution,) = sp.solve(sp.expand(balance / rate), lag)
    return float(solution.subs({sd.bandwidth: f_p, sd.step: h}).evalf())


def unlag(rig, y) -> np.ndarray:
    """Readings (offset already off) mapped back through the lag's inverse (chamber_pressures)."""
    y = np.asarray(y, dtype=float)
    r = ramp_lag_s(rig) / rig.control_period_s
    if r <= 0.0:
        return y
    if r >= 0.5:
        raise InputError(f"sensors.pressure_bandwidth_hz: {rig.sensors.pressure_bandwidth_hz} Hz lags the readings "
                         f"by {r * rig.control_period_s:.3g} s, half a control period or more: the fit cannot take "
                         "the lag out")
    p = np.empty_like(y)
    p[0] = y[0]
    for k in range(1, y.shape[0]):
        p[k] = (y[k] - r * p[k - 1]) / (1.0 - r)
    return p


def chamber_pressures(rig, lg, lag=True):
    """The log with its pressure readings mapped back to the chamber pressures (the rig's offset
    and, with ``lag``, its lag taken out); the log itself when there is nothing to take out or
    the log has no pressures.
    The lag's inverse takes the chamber pressure as linear over each control period T and the
    filter as settled at its end (its transient decays by exp(-T 2 pi f_p), 0.002 at 200 Hz and
    200 Hz): y_k = P_k - tau (P_k - P_(k-1)) / T, so P_k = (y_k - r P_(k-1)) / (1 - r),
    r = tau / T, tau the ramp lag (ramp_lag_s); a recursion that forgets its start by r / (1 - r)
    a period (stable for r < 1/2) and raises the readings' noise by 1 / sqrt(1 - 2 r)."""
    offset = float(rig.sensors.pressure_offset_pa)
    do_lag = lag and ramp_lag_s(rig) > 0.0
    if not lg.has_pressures or (offset == 0.0 and not do_lag):
        return lg

    def back(y):
        y = np.asarray(y, dtype=float) - offset
        return unlag(rig, y) if do_lag else y

    return dataclasses.replace(lg, pa=back(lg.pa), pb=back(lg.pb))
