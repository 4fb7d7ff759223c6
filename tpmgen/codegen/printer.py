"""A sympy C printer for the firmware, in double or true single precision.

Differences from sympy's C99 printer, each for a rule of the firmware:
- literals carry the precision's suffix and are printed exactly (repr digits), rationals
  as one correctly rounded literal; pi and E as literals, and no math macros (``M_PI``,
  ``M_2_PI``, ``M_LN2``... are not C99, and double in float code);
- small integer powers are multiplications, x^(1/2) is sqrt, x^-1 a division
  (no ``pow(x, 2)``);
- sign() is a ternary on real literals (sympy prints an int expression, which
  -Wconversion rejects in a real context); Min/Max are ternaries, not library calls;
- float precision uses sqrtf/powf/fabsf... through sympy's type aliases, so the float
  object has no double symbol.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp
from sympy.codegen.ast import float32, float64, real
from sympy.printing.c import C99CodePrinter

from tpmgen.model.arithmetic import MAX_MULTIPLY_POWER, print_power


@dataclass(frozen=True)
class Precision:
    name: str            # "double" or "float"
    ctype: str           # C type of tpm_real
    suffix: str          # literal suffix
    digits: int          # significant digits that round-trip

    def literal(self, value: float) -> str:
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise ValueError(f"non-finite literal {value!r}")
        if self.name == "float":
            import numpy as np

            text = str(np.float32(value))  # shortest digits that round-trip in float
        else:
            text = repr(value)
        if "e" not in text and "." not in text:
            text += ".0"
        return text + self.suffix


DOUBLE = Precision("double", "double", "", 17)
FLOAT = Precision("float", "float", "F", 9)
PRECISIONS = {"double": DOUBLE, "float": FLOAT}


class FirmwarePrinter(C99CodePrinter):
    """Prints real-valued sympy expressions as C for one precision."""

    MAX_MULTIPLY_POWER = MAX_MULTIPLY_POWER

    def __init__(self, precision: Precision, symbol_names: dict[str, str] | None = None,
                 hoisted: dict[sp.Expr, str] | None = None):
        alias = float32 if precision.name == "float" else float64
        # No math macros: sympy would print 2/pi as M_2_PI, which is neither C99 nor float.
        super().__init__(settings={"type_aliases": {real: alias}, "math_macros": {}})
        self.precision = precision
        # ACSL `split` annotations the statement printed needs before it (docs/proof.md): one per
        # truncation of a named value, so that Frama-C Eva analyses each integer part on its own
        # and keeps the fraction x - floor(x) in [0, 1) (an analysis hint, no code).
        self.splits: list[str] = []
        # C text for symbols, applied only when printing so that sympy's term order (which
        # depends on names) stays the one the reference evaluates.
        self.symbol_names = symbol_names or {}
        # Sub-expressions computed elsewhere (the controller's derived gains): C text for each,
        # printed in place of a node equal to it or of the leading factors of a product whose
        # product it is (C evaluates a*b*c as (a*b)*c). The order of everything else stays.
        self.hoisted = hoisted or {}
        self.hoisted_used: set[str] = set()

    def _print(self, expr, **kwargs):
        if self.hoisted and isinstance(expr, sp.Basic):
            name = self.hoisted.get(expr)
            if name is not None:
                self.hoisted_used.add(name)
                return name
        return super()._print(expr, **kwargs)

    def _print_Mul(self, expr):
        if self.hoisted:
            text = self._hoisted_prefix_Mul(expr)
            if text is not None:
                return text
        return super()._print_Mul(expr)

    def _hoisted_prefix_Mul(self, expr):
        # sympy's CodePrinter._print_Mul with its leading numerator factors replaced by the
        # hoisted value of their product (the longest such prefix, two factors or more).
        from sympy.core.mul import _keep_coeff
        from sympy.printing.precedence import precedence

        prec = precedence(expr)
        c, e = expr.as_coeff_Mul()
        sign = ""
        if c < 0:
            expr = _keep_coeff(-c, e)
            sign = "-"
        num, den = [], []
        for item in expr.as_ordered_factors():
            if item.is_commutative and item.is_Pow and item.exp.is_Rational and item.exp.is_negative:
                if item.exp != -1:
                    den.append(sp.Pow(item.base, -item.exp, evaluate=False))
                elif isinstance(item.base, sp.Mul):
                    return None   # the general printer's parenthesised case
                else:
                    den.append(sp.Pow(item.base, -item.exp))
            else:
                num.append(item)
        for k in range(len(num) if den else len(num) - 1, 1, -1):
            name = self.hoisted.get(sp.Mul(*num[:k]))
            if name is None:
                continue
            self.hoisted_used.add(name)
            a_str = [name] + [self.parenthesize(x, prec) for x in num[k:]]
            b_str = [self.parenthesize(x, prec) for x in den]
            if not den:
                return sign + "*".join(a_str)
            if len(den) == 1:
                return sign + "*".join(a_str) + "/" + b_str[0]
            return sign + "*".join(a_str) + "/(%s)" % "*".join(b_str)
        return None

    # Literals ---------------------------------------------------------------
    def _print_Float(self, expr):
        return self.precision.literal(float(expr))

    def _print_Integer(self, expr):
        return self.precision.literal(int(expr))

    def _print_Rational(self, expr):
        return self.precision.literal(float(expr))

    def _print_Pi(self, expr):
        return self.precision.literal(float(sp.pi))

    def _print_Exp1(self, expr):
        return self.precision.literal(float(sp.E))

    def _print_NegativeOne(self, expr):
        return self.precision.literal(-1.0)

    def _print_Half(self, expr):
        return self.precision.literal(0.5)

    def _print_One(self, expr):
        return self.precision.literal(1.0)

    def _print_Zero(self, expr):
        return self.precision.literal(0.0)

    def _print_BooleanTrue(self, expr):
        return "1"

    def _print_BooleanFalse(self, expr):
        return "0"

    # Powers -----------------------------------------------------------------
    def _fn(self, name: str) -> str:
        return name + ("f" if self.precision.name == "float" else "")

    def _print_Pow(self, expr):
        return print_power(self, expr, self.precision.literal(1.0), self._fn("sqrt"), self._fn("pow"),
                           self.MAX_MULTIPLY_POWER)

    def _print_sign(self, expr):
        a = self._print(expr.args[0])
        one, zero = self.precision.literal(1.0), self.precision.literal(0.0)
        return f"(({a}) > {zero} ? {one} : (({a}) < {zero} ? -{one} : {zero}))"

    def _print_Function(self, expr):
        # An undefined function f(...) is the call of the returning block tpm__f_expr
        # (tpmgen.model.block.Block.returns), defined earlier in tpm_formulas.h.
        if isinstance(expr.func, sp.core.function.UndefinedFunction):
            return f"tpm__{expr.func.__name__}_expr({', '.join(self._print(a) for a in expr.args)})"
        return super()._print_Function(expr)

    def _print_floor_small(self, expr):
        # floor of a value known to lie in [0, 2^31) (tpmgen.symbolic.fuzzy.floor_small):
        # truncation towards zero is floor there.
        arg = self._print(expr.args[0])
        if expr.args[0].is_Symbol:
            self.splits.append(f"split (int32_t)({arg});")
        return f"(({self.precision.ctype})(int32_t)({arg}))"

    def _print_Piecewise(self, expr):
        if expr.args[-1].cond != True:  # noqa: E712 - sympy's true
            raise ValueError("Piecewise without a default branch cannot be printed")
        out = self._print(expr.args[-1].expr)
        for e, c in reversed(expr.args[:-1]):
            out = f"(({self._print(c)}) ? ({self._print(e)}) : ({out}))"
        return out

    def _minmax(self, expr, op: str) -> str:
        # A ternary (in tpm__max/tpm__min, MINMAX_C), not fmin/fmax: those are library calls on
        # most targets, and every input of the firmware is checked finite, so NaN semantics do
        # not matter. A function rather than the ternary written out: each argument evaluated
        # once, and an analyser (Frama-C Eva, docs/proof.md) knows the result is the argument
        # that won the comparison.
        fn = "tpm__max" if op == ">" else "tpm__min"
        args = [self._print(a) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = f"{fn}({a}, {out})"
        return out

    def _print_Max(self, expr):
        return self._minmax(expr, ">")

    def _print_Min(self, expr):
        return self._minmax(expr, "<")

    def _print_Relational(self, expr):
        return f"{self._print(expr.lhs)} {expr.rel_op} {self._print(expr.rhs)}"

    def _print_Symbol(self, expr):
        return self.symbol_names.get(expr.name, expr.name)


def minmax_c(ctype: str) -> str:
    """The C of tpm__max/tpm__min as the printed Max/Min call them: a wins only when it
    compares greater (less), so a tie or a NaN b keeps b, a NaN a gives b."""
    return (f"static inline {ctype} tpm__max({ctype} a, {ctype} b)\n{{\n    return (a > b) ? a : b;\n}}\n"
            f"static inline {ctype} tpm__min({ctype} a, {ctype} b)\n{{\n    return (a < b) ? a : b;\n}}\n")


def print_expr(expr: sp.Expr, precision: Precision) -> str:
    return FirmwarePrinter(precision).doprint(expr)
