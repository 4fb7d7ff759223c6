"""Effects of the real rig that the paper's plant leaves out (docs/twin.md): the formulas the
simulated plant's twin effects use, shared by the reference plant and the generated C plant.

Loop latency (``plant.latency_s``): the command computed from the measurement at t_k reaches
the valve at t_k + L. The plant integrates in sub-steps of h; L is split into whole sub-steps
and a fraction of one, so that the switch from one held command to the next falls inside a
sub-step, which the plant then integrates in two parts. A delay within a tolerance of a whole
number of sub-steps is taken as that number (L = 5 ms is 10 sub-steps of 0.5 ms, although
0.005 / 0.0005 is not exactly 10 in binary floating point).
"""

from __future__ import annotations

import sympy as sp

latency = sp.Symbol("latency_s", nonnegative=True)
substep = sp.Symbol("h", positive=True)
tolerance = sp.Symbol("tol", positive=True)


def latency_split(L=latency, h=substep, tol=tolerance) -> tuple[sp.Expr, sp.Expr]:
    """(whole sub-steps, fraction of a sub-step) of the delay L / h, a delay within tol (1 + L/h)
    of a whole number snapped to it."""
    d = L / h
    nearest = sp.floor(d + sp.Rational(1, 2))
    snapped = sp.Piecewise((nearest, sp.Abs(d - nearest) <= tol * (1 + d)), (d, True))
    whole = sp.floor(snapped)
    return whole, snapped - whole
