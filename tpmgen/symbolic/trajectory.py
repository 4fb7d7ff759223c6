"""Quintic time scaling of a straight segment (the paper's "fifth-order polynomial", section 6).

s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / T: the unique quintic with s(0) = 0, s(1) = 1
and zero velocity and acceleration at both ends. A segment from p0 by d is p(t) = p0 + s(t/T) d;
its velocity, acceleration and jerk are the time derivatives, taken here by sympy.

These expressions are the source of the firmware's on-target trajectory generator (formula
block ``quintic_segment_expr``); ``tpmgen.trajectory.quintic`` evaluates the same polynomial with
numpy and is tested against them.

The firmware evaluates them in the normalised time (``segment_steps``): tau = t / T, s and its
tau-derivatives in Horner form in tau (integer coefficients, tau in [0, 1]), divided by T, T^2
and T^3. That is IEEE arithmetic only, with no libm call, so every target computes the host's
bits. (As a polynomial in t its coefficients are T^-3 to T^-5, and pow(T, -5) rounds differently
in newlib and glibc; the polynomial's cancellation near tau = 1 made that ulp up to 25 eps of the
output in float.) The rates are also exactly zero at both ends.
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


TAU_N = sp.Symbol("tau_n", real=True)
SCALED = sp.symbols("seg_s seg_v seg_a seg_j", real=True)


def segment_steps() -> tuple[tuple[tuple[sp.Symbol, sp.Expr], ...], tuple[sp.Expr, ...]]:
    """(steps, outputs): segment_state as the firmware evaluates it. The steps are tau = t / T,
    then s, s'/T, s''/T^2, s'''/T^3 (the derivatives with respect to tau, each in Horner form in
    tau); the 12 outputs are p0 + s d and the three rates times d."""
    steps = [(TAU_N, t / T)]
    for k, (name, deriv) in enumerate(zip(SCALED, scaling_derivatives())):
        poly = sp.horner(sp.expand(deriv).subs(tau, TAU_N), TAU_N)
        steps.append((name, poly / T**k))
    out = []
    for k, name in enumerate(SCALED):
        for c in range(3):
            out.append((P0[c] if k == 0 else 0) + name * DELTA[c])
    return tuple(steps), tuple(out)


SEGMENT_INPUTS = (t, T, *P0, *DELTA)
