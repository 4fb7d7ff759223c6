"""Sensor models of the simulated rig: the encoder's rounding, Gaussian pressure noise and
the pressure reading's conversion step."""

from __future__ import annotations

import sympy as sp

position = sp.Symbol("x_true", real=True)
resolution = sp.Symbol("encoder_resolution", positive=True)
uniform_1, uniform_2 = sp.symbols("uniform_1 uniform_2", positive=True)
pressure = sp.Symbol("p_sensed", real=True)
pressure_resolution = sp.Symbol("pressure_resolution", positive=True)


def encoder_reading(x=position, res=resolution) -> sp.Expr:
    """The encoder's count times its resolution: x rounded to the nearest count (halves up)."""
    return res * sp.floor(x / res + sp.Rational(1, 2))


def pressure_reading(p=pressure, res=pressure_resolution) -> sp.Expr:
    """The converted pressure (noise included): rounded to the analog input's step."""
    return res * sp.floor(p / res + sp.Rational(1, 2))


def box_muller(u1=uniform_1, u2=uniform_2) -> tuple[sp.Expr, sp.Expr]:
    """Two independent standard normal samples from two uniforms in (0, 1)."""
    r = sp.sqrt(-2 * sp.log(u1))
    return r * sp.cos(2 * sp.pi * u2), r * sp.sin(2 * sp.pi * u2)


def constants(rig) -> dict[sp.Symbol, float]:
    return {resolution: rig.sensors.encoder_resolution_m,
            pressure_resolution: rig.sensors.pressure_resolution_pa}
