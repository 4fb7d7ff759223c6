"""The pressure sensors' bandwidth (docs/twin.md, "Sensors"): each chamber's transducer is a
first-order lag of cut-off frequency f_p (sensors.pressure_bandwidth_hz; 0: off, the reading
is the chamber pressure itself), y' = 2 pi f_p (P - y). The plant advances y after each
sub-step of length h by the exact solution with P held at the sub-step's end value:
y + (P - y) (1 - exp(-2 pi f_p h)), and the reading is taken from y.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.cfunctions import expm1

bandwidth = sp.Symbol("f_p", nonnegative=True)    # Hz
filtered = sp.Symbol("y_p", real=True)            # the sensor's state, Pa
chamber = sp.Symbol("P_ch", real=True)            # the chamber pressure, Pa
step = sp.Symbol("h", positive=True)


def gain() -> sp.Expr:
    """1 - exp(-2 pi f_p h), written with expm1 (no cancellation at small f_p h)."""
    return -expm1(-2 * sp.pi * bandwidth * step)


def filter_update() -> sp.Expr:
    return filtered + (chamber - filtered) * gain()


# Sample-timing jitter (sensors.sample_jitter_s): the sensors are read a random time early,
# tau = |n| sigma_t for a standard normal n, taken to the nearest plant sub-step end inside the
# last control period: the reading is of the state `lag` sub-steps before the period's end.
normal = sp.Symbol("n", real=True)
jitter = sp.Symbol("sample_jitter_s", nonnegative=True)     # s (its tpm_plant_params field)
substeps = sp.Symbol("N_sub", positive=True)        # plant sub-steps per control period


def sample_lag() -> sp.Expr:
    """Whole sub-steps the sample comes early: min(floor(|n| sigma_t / h + 1/2), N_sub - 1)."""
    return sp.Min(sp.floor(sp.Abs(normal) * jitter / step + sp.Rational(1, 2)), substeps - 1)
