"""Numerical functions of the symbolic layer's expressions that evaluate the operations the
generated C evaluates (the reference's lambdify: :func:`lambdify`, :func:`block_function`).

sympy's own lambdify prints x**2 as a power (libm's pow, which is not always correctly
rounded: pow(w, 2) != w*w for about 1 w in 1200), calls numpy's exp, expm1, log1p, log,
power..., which are numpy's own SIMD loops, up to an ulp away from the C library's on a few
percent of inputs, and prints a Float with its decimal precision. The printed C
(tpmgen.codegen.printer.FirmwarePrinter) has:

- x^n for 0 < n <= MAX_MULTIPLY_POWER as (x*x*...) left to right, x^-n as (1.0/(x*x...)),
  x^(1/2) as sqrt(x), x^(-1/2) as (1.0/sqrt(x)), any other power as pow(x, e);
- every Float and Rational as the double nearest to it (repr digits);
- the C library's exp, log, expm1, log1p, pow, sin, cos, ...;
- Min/Max as ternaries, a > b ? a : b from the first argument on (ties keep the earlier).

The printers here print the same operations: products and quotients in the same order
(sympy's CodePrinter._print_Mul and StrPrinter._print_Add, shared with the C printer),
powers by the rules above (one function for both, tpmgen.model.arithmetic.print_power), numbers as the same doubles, transcendental functions through
Python's math module (the platform's libm, as the C links), applied element by element to
arrays. Exact operations stay numpy's: sqrt (correctly rounded, IEEE), abs, floor, sign
(numpy.sign(-0.0) is +0.0, as the C's ternary), comparisons and select. A C function without
a libm-identical Python counterpart (hypot, lgamma, tgamma, erf, erfc, fma; Mod, sinc) is refused rather
than evaluated differently.

Two printers: :class:`ArrayPrinter` (numpy arrays, the controller's formulas over the three
actuators; a Piecewise evaluates every branch and selects) and :class:`ScalarPrinter` (Python
floats, math's functions called directly, only the taken branch of a Piecewise evaluated:
the plant's right-hand sides).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import sympy as sp
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.pycode import PythonCodePrinter, _print_known_func

from tpmgen.model.arithmetic import MAX_MULTIPLY_POWER, print_power


# sympy function (class name) -> the C library function the firmware calls, through math.
# exp2 and cbrt are in math from Python 3.11 on.
_LIBM_NAMES = {
    "exp": "exp", "exp2": "exp2", "expm1": "expm1", "log": "log", "log2": "log2", "log10": "log10",
    "log1p": "log1p", "sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos",
    "atan": "atan", "atan2": "atan2", "sinh": "sinh", "cosh": "cosh", "tanh": "tanh",
    "asinh": "asinh", "acosh": "acosh", "atanh": "atanh", "Cbrt": "cbrt",
}
_LIBM_NAMES = {k: v for k, v in _LIBM_NAMES.items() if hasattr(math, v)}
# C99 functions the C printer can print whose Python versions are not libm's (math.hypot,
# math.lgamma, math.gamma are CPython's own; math.fma is 3.13+): refused.
_REFUSED = ("hypot", "loggamma", "gamma", "erf", "erfc", "fma",
            # Mod: C's fmod truncates, Python's % and numpy.mod floor; sinc: numpy.sinc is
            # sin(pi x) / (pi x), not the C printer's sin(x) / x.
            "Mod", "sinc")


def _scalar_libm(fn, fallback):
    """fn (math's, the C library's) on floats; where Python raises instead of returning an
    IEEE special value (overflow, a pole, a domain error), numpy's value: inf, -inf or nan,
    as the C function returns (with numpy's floating-point warning)."""
    def call(*args):
        try:
            return fn(*args)
        except (ValueError, OverflowError):
            return float(fallback(*args))
    return call


def _elementwise(fn, fallback):
    """A numpy-style function of numbers or arrays (broadcast) that evaluates libm's ``fn``
    on every element: a float for float arguments, an array of the broadcast shape else."""
    scalar = _scalar_libm(fn, fallback)

    def libm(*args):
        if not any(isinstance(a, np.ndarray) for a in args):
            return scalar(*(float(a) for a in args))
        arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in args))
        shape = arrays[0].shape
        if len(arrays) == 1:
            values = [scalar(v) for v in arrays[0].ravel().tolist()]
        else:
            values = [scalar(*v) for v in zip(*(a.ravel().tolist() for a in arrays))]
        return np.array(values, dtype=np.float64).reshape(shape) if shape else np.float64(values[0])

    libm.__name__ = f"libm_{fn.__name__}"
    libm.__doc__ = f"math.{fn.__name__} (the C library's) element by element."
    return libm


_NUMPY_FALLBACK = {"asin": np.arcsin, "acos": np.arccos, "atan": np.arctan, "atan2": np.arctan2,
                   "asinh": np.arcsinh, "acosh": np.arccosh, "atanh": np.arctanh, "pow": np.power}

# The functions the array printer's code calls, by printed name.
LIBM_FUNCTIONS: dict[str, object] = {
    f"libm_{c}": _elementwise(getattr(math, c), _NUMPY_FALLBACK.get(c) or getattr(np, c))
    for c in (*_LIBM_NAMES.values(), "pow")
}
libm_exp = LIBM_FUNCTIONS["libm_exp"]


def c_max(*args):
    """Max as FirmwarePrinter prints it: out = a0, then out = (a > out ? a : out) for each
    further a, so that a tie keeps the earlier argument (the sign of a zero, and NaN, as in
    the C; numpy.maximum keeps the later of +0 and -0). Python's max makes the same
    comparisons; arrays go through numpy.where."""
    out = args[0]
    for a in args[1:]:
        if isinstance(a, np.ndarray) or isinstance(out, np.ndarray):
            out = np.where(a > out, a, out)
        elif a > out:
            out = a
    return out if isinstance(out, np.ndarray) else float(out)   # a double, as in the C


def c_min(*args):
    """Min as FirmwarePrinter prints it: out = (a < out ? a : out) from the first argument
    on (see c_max)."""
    out = args[0]
    for a in args[1:]:
        if isinstance(a, np.ndarray) or isinstance(out, np.ndarray):
            out = np.where(a < out, a, out)
        elif a < out:
            out = a
    return out if isinstance(out, np.ndarray) else float(out)


NAMESPACE: dict[str, object] = {**LIBM_FUNCTIONS, "c_max": c_max, "c_min": c_min}


def _refuse(self, expr):
    raise NotImplementedError(f"{type(expr).__name__}: no evaluation identical to the C library's "
                              "(tpmgen.model.numeric)")


class _FirmwareArithmetic:
    """Powers and numbers as tpmgen.codegen.printer.FirmwarePrinter prints them (the rest of
    the arithmetic, Mul's numerator/denominator split and Add's term order, is sympy's
    CodePrinter's in both)."""

    _sqrt = "math.sqrt"
    _pow = "math.pow"
    _libm_prefix = "math."       # how the printed code names the C library's functions

    def __init__(self, settings=None):
        super().__init__(settings)
        user = (settings or {}).get("user_functions", {})
        for name, c in _LIBM_NAMES.items():
            if name not in user:
                self.known_functions[name] = self._libm_prefix + c

    def _print_Pow(self, expr, rational=False):
        return print_power(self, expr, "1.0", self._module_format(self._sqrt),
                           self._module_format(self._pow), MAX_MULTIPLY_POWER)

    def _print_Float(self, expr):
        value = float(expr)
        if not math.isfinite(value):
            return super()._print_Float(expr)
        return repr(value)

    def _print_Rational(self, expr):
        return repr(float(expr))


class ArrayPrinter(_FirmwareArithmetic, NumPyPrinter):
    """numpy code with the firmware's operations (module docstring); transcendental
    functions are NAMESPACE's libm_* (element by element), Min/Max its c_min/c_max."""

    _sqrt = "numpy.sqrt"
    _pow = "libm_pow"
    _libm_prefix = "libm_"

    def _print_Min(self, expr):
        return f"c_min({', '.join(self._print(a) for a in expr.args)})"

    def _print_Max(self, expr):
        return f"c_max({', '.join(self._print(a) for a in expr.args)})"


class ScalarPrinter(_FirmwareArithmetic, PythonCodePrinter):
    """Python code on floats with the firmware's operations: math's functions (the C
    library's, raising on a domain error as Python does), Python's min/max (the C's
    ternaries: ties keep the earlier argument), a Piecewise as a conditional expression."""


for _cls in (ArrayPrinter, ScalarPrinter):
    for _name in _LIBM_NAMES:
        setattr(_cls, f"_print_{_name}", _print_known_func)
    for _name in _REFUSED:
        setattr(_cls, f"_print_{_name}", _refuse)
del _cls, _name


def lambdify(args, expr, *, scalar: bool = False, functions: dict | None = None, cse=False):
    """sympy.lambdify with the firmware's operations: ArrayPrinter's numpy code, or with
    ``scalar`` ScalarPrinter's Python code for float arguments. ``functions``: further names
    the code calls (an undefined function f(...) prints as f(...)); ``cse`` as lambdify's."""
    functions = dict(functions or {})
    settings = {"fully_qualified_modules": False, "inline": True, "allow_unknown_functions": True,
                "user_functions": {k: k for k in functions}}
    printer = ScalarPrinter(settings) if scalar else ArrayPrinter(settings)
    modules = [functions, NAMESPACE, "math" if scalar else "numpy"]
    return sp.lambdify(args, expr, modules, printer=printer, cse=cse)


def block_function(block, *, scalar: bool = False, functions: dict | None = None, bound: dict | None = None):
    """A tpmgen.model.block.Block's outputs as one function of its inputs, evaluating the
    printed C's operations: the same common-subexpression pass (blocks.block_cse) when the
    block has one. Returns a list of outputs. ``bound`` (input name -> value): those inputs
    are fixed (the C's run-time parameters), and the function takes the others, in order."""
    import functools

    from tpmgen.model.block import block_temporaries

    bound = {**{c.name: v for c, v in block.constants}, **(bound or {})}
    names = (*(c for c, _ in block.constants), *block.inputs)
    fixed = tuple(sym for sym in names if sym.name in bound)
    free = tuple(sym for sym in block.inputs if sym.name not in bound)
    f = lambdify((*fixed, *free), list(block.outputs), scalar=scalar, functions=functions,
                 cse=block_temporaries(block) or False)
    return functools.partial(f, *(bound[sym.name] for sym in fixed)) if fixed else f


def formula_function(formula, functions: dict | None = None) -> Callable[..., tuple[float, ...]]:
    """A tpmgen.symbolic.controller.Formula as a numpy function f(*inputs, *gains) -> outputs,
    evaluating the steps in order (each step lambdified on its own, so the intermediates are
    the printed ones) with the printed C's operations. Cached on the formula. ``functions``:
    the undefined functions the steps call (name -> numpy function), as lambdify's."""
    if not formula._fns:
        known = list(formula.inputs) + list(formula.gains) + [c for c, _ in formula.constants]
        for name, expr in formula.steps:
            free = expr.free_symbols - set(known)
            if free:  # pragma: no cover - a formula definition bug
                raise AssertionError(f"{formula.name}: {name} uses undefined {free}")
            formula._fns.append((name, tuple(known), lambdify(tuple(known), expr, functions=functions)))
            known.append(name)
    fns = formula._fns
    n_in = len(formula.inputs) + len(formula.gains)
    all_names = list(formula.inputs) + list(formula.gains)
    outputs = formula.outputs
    consts = dict(formula.constants)

    def evaluate(*args):
        if len(args) != n_in:
            raise TypeError(f"{formula.name}: expected {n_in} arguments, got {len(args)}")
        env = dict(zip(all_names, args))
        env.update(consts)
        for name, known, fn in fns:
            env[name] = fn(*(env[s] for s in known))
        return tuple(env[o] for o in outputs)

    return evaluate
