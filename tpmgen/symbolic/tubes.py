"""The valve-to-cylinder lines of the twin (docs/twin.md, "Tubes"): each chamber is fed from
its valve port through a tube of length L and inner diameter d.

- Volume: the tube adds pi d^2 / 4 L to the chamber's dead volume, i.e. pi d^2 L / (4 A) to
  the dead length Delta of eq 20 (the chamber's volume over the piston area A).
- Transport delay: a change of the valve's flow reaches the chamber after the time sound takes
  along the line, L / c with c = sqrt(k R T_s) (the isentropic speed of sound at the supply
  temperature), which the plant adds to the loop latency (the delay of the valve's action).
"""

from __future__ import annotations

import sympy as sp

from tpmgen.symbolic import pneumatics as pn

length = sp.Symbol("L_tube", nonnegative=True)      # m
diameter = sp.Symbol("d_tube", nonnegative=True)    # m


def volume(L=length, d=diameter) -> sp.Expr:
    """Inner volume of one line (m^3)."""
    return sp.pi * d ** 2 / 4 * L


def dead_length(L=length, d=diameter) -> sp.Expr:
    """Delta of eq 20 with the line's volume added (m)."""
    return pn.Delta + volume(L, d) / pn.A


def speed_of_sound() -> sp.Expr:
    return sp.sqrt(pn.k * pn.R_gas * pn.T_s)


def transport_delay(L=length) -> sp.Expr:
    """L / c (s)."""
    return L / speed_of_sound()


def plant_values(rig) -> tuple[float, float]:
    """(Delta with the tube, the tube's transport delay) of a rig, from these formulas."""
    consts = {**pn.constants(rig), length: rig.tubes.length_m, diameter: rig.tubes.inner_diameter_m}
    return float(dead_length().subs(consts)), float(transport_delay().subs(consts))
