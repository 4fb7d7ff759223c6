"""Quintic time scaling of a straight segment (the paper's "fifth-order polynomial", section 6).

s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / T: the unique quintic with s(0) = 0, s(1) = 1
and zero velocity and acceleration at both ends. A segment from p0 by d is p(t) = p0 + s(t/T) d;
its velocity, acceleration and jerk are the time derivatives, taken here by sympy.

These expressions are the source of the firmware's on-target trajectory generator (formula
block ``quintic_segment_expr``); ``tpmgen.trajectory.quintic`` evaluates the same polynomial with
numpy and is tested against them.
"""

from __future__ import annotations

import sympy as sp

tau = sp.Symbol("tau", real=True)
t, T = sp.symbols("t T", positive=True)
P0 = sp.symbols("p0_x p0_y p0_z", real=True)
DELTA = sp.symbols("d_x d_y d_z", real=True)


def scaling() -> sp.Expr:
    """s(tau)."""
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def scaling_derivatives() -> tuple[sp.Expr, sp.Expr, sp.Expr, sp.Expr]:
    """s, ds/dtau, d2s/dtau2, d3s/dtau3 as polynomials in tau."""
    s = scaling()
    return s, sp.diff(s, tau), sp.diff(s, tau, 2), sp.diff(s, tau, 3)


def boundary_conditions() -> dict[str, sp.Expr]:
    """The conditions that define the quintic; each value is 0 when it holds."""
    s, ds, dds, _ = scaling_derivatives()
    return {"s(0)": s.subs(tau, 0), "s(1) - 1": s.subs(tau, 1) - 1, "s'(0)": ds.subs(tau, 0),
            "s'(1)": ds.subs(tau, 1), "s''(0)": dds.subs(tau, 0), "s''(1)": dds.subs(tau, 1)}


def segment_state() -> tuple[sp.Expr, ...]:
    """p, v, a, j (x, y, z each: 12 expressions) of the segment at time t in [0, T]."""
    s = scaling().subs(tau, t / T)
    rates = [s, sp.diff(s, t), sp.diff(s, t, 2), sp.diff(s, t, 3)]
    out = []
    for k, r in enumerate(rates):
        for c in range(3):
            base = P0[c] if k == 0 else 0
            out.append(base + sp.horner(sp.expand(r)) * DELTA[c])
    return tuple(out)


SEGMENT_INPUTS = (t, T, *P0, *DELTA)
