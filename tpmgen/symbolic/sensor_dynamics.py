"""The pressure sensors' bandwidth (docs/twin.md, "Sensors"): each chamber's transducer is a
first-order lag of cut-off frequency f_p (sensors.pressure_bandwidth_hz; 0: off, the reading
is the chamber pressure itself), y' = 2 pi f_p (P - y). The plant advances y after each
sub-step of length h by the exact solution with P linear over the sub-step from its start's
value P_0 to its end's P_1 (a first-order hold; second order in h, where holding P at one end
would be first order): y + (P_0 - y) g + (P_1 - P_0) (1 - g / (2 pi f_p h)),
g = 1 - exp(-2 pi f_p h), and the reading is taken from y.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.cfunctions import expm1

bandwidth = sp.Symbol("f_p", nonnegative=True)    # Hz
filtered = sp.Symbol("y_p", real=True)            # the sensor's state, Pa
chamber = sp.Symbol("P_ch", real=True)            # the chamber pressure at the sub-step's end, Pa
chamber_start = sp.Symbol("P_ch0", real=True)     # the chamber pressure at the sub-step's start, Pa
step = sp.Symbol("h", positive=True)


def gain() -> sp.Expr:
    """1 - exp(-2 pi f_p h), written with expm1 (no cancellation at small f_p h)."""
    return -expm1(-2 * sp.pi * bandwidth * step)


def filter_update() -> sp.Expr:
    """y after a sub-step h with the chamber pressure linear from P_ch0 to P_ch: the ramp's
    particular solution P(t) - (P_ch - P_ch0) / (2 pi f_p h) plus the homogeneous decay."""
    g = gain()
    return filtered + (chamber_start - filtered) * g + (chamber - chamber_start) * (1 - g / (2 * sp.pi * bandwidth * step))


# Sample-timing jitter (sensors.sample_jitter_s): the sensors are read a random time early,
# tau = |n| sigma_t for a standard normal n, taken to the nearest plant sub-step end inside the
# last control period: the reading is of the state `lag` sub-steps before the period's end.
normal = sp.Symbol("n", real=True)
jitter = sp.Symbol("sample_jitter_s", nonnegative=True)     # s (its tpm_plant_params field)
substeps = sp.Symbol("N_sub", positive=True)        # plant sub-steps per control period


def sample_lag() -> sp.Expr:
    """Whole sub-steps the sample comes early: min(floor(|n| sigma_t / h + 1/2), N_sub - 1)."""
    return sp.Min(sp.floor(sp.Abs(normal) * jitter / step + sp.Rational(1, 2)), substeps - 1)
