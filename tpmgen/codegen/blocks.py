"""Formula blocks: named groups of sympy expressions printed as one C function each.

A block is the unit of "every formula comes from the symbolic layer": its inputs are
named scalars, its outputs a list of expressions, and one common-subexpression pass runs
over all outputs. Templates call blocks; they never contain formulas themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from tpmgen.codegen.printer import FirmwarePrinter, Precision

MAX_LINE = 160


@dataclass(frozen=True)
class Block:
    name: str                       # C function tpm__<name>
    equation: str                   # which equations of the paper it implements
    doc: str
    inputs: tuple[sp.Symbol, ...]
    outputs: tuple[sp.Expr, ...]
    output_names: tuple[str, ...] = field(default=())
    # False: a function of its own in tpm_formulas.c, not inlined into its caller (for large
    # blocks called in sequence, whose inlined temporaries would share one big stack frame).
    inline: bool = True
    # False: no common-subexpression pass, so that C's lazy ternaries evaluate only the
    # selected branch (CSE would hoist every branch's transcendental calls out of them).
    cse: bool = True
    # True: one output, returned (tpm_real tpm__<name>(...)), so that other blocks' printed
    # expressions can call it; sympy's undefined function <name without _expr> prints as the call.
    returns: bool = False

    def __post_init__(self):
        free = set().union(*(sp.sympify(e).free_symbols for e in self.outputs))
        missing = free - set(self.inputs)
        if self.returns and len(self.outputs) != 1:
            raise ValueError(f"block {self.name}: a returning block has one output")
        if missing:
            raise ValueError(f"block {self.name}: outputs use symbols that are not inputs: {sorted(map(str, missing))}")


@dataclass(frozen=True)
class PrintedBlock:
    name: str
    equation: str
    doc: str
    params: tuple[str, ...]
    temporaries: tuple[tuple[str, str, str], ...]   # (C type, name, code)
    outputs: tuple[tuple[int, str, str], ...]   # (index, name, code)
    n_outputs: int
    inline: bool = True
    returns: bool = False


def _wrap(code: str, indent: int) -> str:
    """Breaks a long expression after operators so that no line is unreadably long."""
    if len(code) + indent <= MAX_LINE:
        return code
    pieces, line, depth = [], "", 0
    for ch in code:
        line += ch
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
        if ch == " " and len(line) > MAX_LINE - indent - 20 and line.rstrip()[-1:] in "+-*/?:":
            pieces.append(line.rstrip())
            line = ""
    if line:
        pieces.append(line)
    return ("\n" + " " * (indent + 4)).join(pieces)


def block_cse(exprs) -> tuple[list, list]:
    """The common-subexpression pass of a block (temporaries t0, t1, ...): the printed C's,
    and the reference's when it evaluates a block (tpmgen.symbolic.numeric.block_function)."""
    return sp.cse(list(exprs), symbols=sp.numbered_symbols("t"), order="canonical")


def print_block(block: Block, precision: Precision) -> PrintedBlock:
    printer = FirmwarePrinter(precision)
    if block.cse:
        temps, reduced = block_cse(block.outputs)
    else:
        temps, reduced = [], list(block.outputs)
    # A temporary that holds a condition (CSE shares conditions of Piecewise) is an int.
    temporaries = tuple(
        ("int" if isinstance(expr, sp.logic.boolalg.Boolean) else "tpm_real", str(sym),
         _wrap(printer.doprint(expr), 4))
        for sym, expr in temps)
    names = block.output_names or tuple(f"out{i}" for i in range(len(block.outputs)))
    outs = tuple((i, names[i], _wrap(printer.doprint(expr), 4)) for i, expr in enumerate(reduced))
    return PrintedBlock(block.name, block.equation, block.doc, tuple(str(s) for s in block.inputs),
                        temporaries, outs, len(block.outputs), block.inline, block.returns)


@dataclass(frozen=True)
class StepBlock:
    """A controller Formula printed step by step (no CSE), so that the C evaluates the same
    operations in the same order as the reference, which lambdifies each step on its own.
    Runtime gains are read from the gain struct ``g``; rig constants are baked in."""
    name: str
    equation: str
    doc: str
    inputs: tuple[sp.Symbol, ...]
    gains: tuple[sp.Symbol, ...]
    steps: tuple[tuple[sp.Symbol, sp.Expr], ...]
    outputs: tuple[sp.Symbol, ...]
    constants: tuple[tuple[sp.Symbol, float], ...]
    # Gain-only sub-expressions (name, expression) whose values the firmware computes once
    # (tpm_gains_derived, filled by tpm_controller_init): printed as d-><name>.
    derived: tuple[tuple[str, sp.Expr], ...] = ()


def print_step_block(block: StepBlock, precision: Precision) -> dict:
    names = {g.name: f"g->{g.name}" for g in block.gains}
    names.update({c.name: precision.literal(v) for c, v in block.constants})
    # Matched on the expressions as written (rig constants still symbols, as in the steps).
    hoisted = {expr: f"d->{n}" for n, expr in block.derived}
    lines = []
    used: set[str] = set()
    for i, (name, expr) in enumerate(block.steps):
        cname = f"s{i}_{name.name}"
        printer = FirmwarePrinter(precision, names, hoisted)
        ctype = "int" if isinstance(expr, sp.logic.boolalg.Boolean) else "tpm_real"
        lines.append((ctype, cname, _wrap(printer.doprint(expr), 4)))
        used |= printer.hoisted_used
        names[name.name] = cname
    outs = tuple((i, o.name, names[o.name]) for i, o in enumerate(block.outputs))
    return {"name": block.name, "equation": block.equation, "doc": block.doc,
            "params": tuple(s.name for s in block.inputs), "steps": tuple(lines), "outputs": outs,
            "n_outputs": len(block.outputs), "uses_derived": bool(used)}
