"""The planned stop of the on-target trajectory (docs/protocol.md, STOP).

A STOP arrives while a straight quintic segment p(t) = p0 + s(t / T) d executes. The stop
keeps the path and changes its time law: the path fraction sigma(t) of d starts where the
segment is (sigma_0, its rate sigma_1 and acceleration sigma_2 there, so that position,
velocity and acceleration are continuous) and comes to rest at t = D with zero rate and
acceleration. The lowest-degree polynomial with these five conditions is the quartic

    sigma(t) = sigma_0 + sigma_1 t + sigma_2 t^2 / 2 + c_3 t^3 + c_4 t^4,

c_3 and c_4 solved here from sigma'(D) = 0 and sigma''(D) = 0. Its jerk is linear in t, so
its joint speed, acceleration and jerk are checked, as a move's, at evenly spaced times
(tpm_command.c picks the shortest D that passes). The platform comes to rest at
p0 + sigma(D) d.
"""

from __future__ import annotations

import sympy as sp

t, D = sp.symbols("t D", positive=True)
SIGMA = sp.symbols("sigma_0 sigma_1 sigma_2", real=True)
P0 = sp.symbols("p0_x p0_y p0_z", real=True)
DELTA = sp.symbols("d_x d_y d_z", real=True)


def coefficients() -> tuple[sp.Expr, sp.Expr]:
    """(c_3, c_4) of the quartic from sigma'(D) = 0, sigma''(D) = 0."""
    c3, c4 = sp.symbols("c_3 c_4", real=True)
    s0, s1, s2 = SIGMA
    sig = s0 + s1 * t + s2 * t**2 / 2 + c3 * t**3 + c4 * t**4
    sol = sp.solve([sp.diff(sig, t).subs(t, D), sp.diff(sig, t, 2).subs(t, D)], [c3, c4], dict=True)[0]
    return sp.simplify(sol[c3]), sp.simplify(sol[c4])


def sigma() -> sp.Expr:
    c3, c4 = coefficients()
    s0, s1, s2 = SIGMA
    return s0 + s1 * t + s2 * t**2 / 2 + c3 * t**3 + c4 * t**4


def ramp_state() -> tuple[sp.Expr, ...]:
    """p, v, a, j (x, y, z each: 12 expressions) of the stop ramp at t in [0, D]."""
    sg = sigma()
    rates = [sg, sp.diff(sg, t), sp.diff(sg, t, 2), sp.diff(sg, t, 3)]
    out = []
    for k, r in enumerate(rates):
        r = sp.horner(sp.expand(r), t)
        for c in range(3):
            base = P0[c] if k == 0 else 0
            out.append(base + r * DELTA[c])
    return tuple(out)


RAMP_INPUTS = (t, D, *SIGMA, *P0, *DELTA)
