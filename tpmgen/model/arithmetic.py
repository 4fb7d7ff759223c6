"""The operations both printers of a formula follow, the C printer
(tpmgen.codegen.printer) and the reference's numpy printer (tpmgen.model.numeric), so that
the double firmware and the reference evaluate the same operations in the same order."""

from __future__ import annotations

import sympy as sp

# x^n for 0 < |n| <= this is printed as a product (or its reciprocal); beyond it, pow().
MAX_MULTIPLY_POWER = 4


def print_power(printer, expr, one: str, sqrt: str, pow_: str, max_multiply: int) -> str:
    """x**e as the firmware evaluates it, for this printer and for the reference's
    (tpmgen.model.numeric): 0 < e <= max_multiply as (x*x*...), left to right; a
    negative integer e down to -max_multiply as (one/(x*x...)); e = 1/2 as sqrt(x), -1/2 as
    (one/sqrt(x)); any other e as pow(x, e). ``one``, ``sqrt``, ``pow_``: the printer's own
    spellings of the literal 1 and of the two functions."""
    base, exp = expr.base, expr.exp
    b = printer.parenthesize(base, sp.printing.precedence.PRECEDENCE["Mul"] + 1)
    if exp.is_Integer and 0 < int(exp) <= max_multiply:
        return "(" + "*".join([b] * int(exp)) + ")"
    if exp.is_Integer and -max_multiply <= int(exp) < 0:
        return f"({one}/(" + "*".join([b] * -int(exp)) + "))"
    if exp == sp.Rational(1, 2):
        return f"{sqrt}({printer._print(base)})"
    if exp == sp.Rational(-1, 2):
        return f"({one}/{sqrt}({printer._print(base)}))"
    return f"{pow_}({printer._print(base)}, {printer._print(exp)})"
