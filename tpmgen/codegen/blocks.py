"""Printing formula blocks (tpmgen.model.block) as C for one precision."""

from __future__ import annotations

import re
from dataclasses import dataclass

import sympy as sp

from tpmgen.codegen.contracts import projection_ensures
from tpmgen.codegen.printer import FirmwarePrinter, Precision
from tpmgen.model.block import Block, StepBlock, block_temporaries
from tpmgen.model.guarded_cse import is_condition

MAX_LINE = 160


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


# A sum inside a printed statement whose C text is longer than this is computed into a
# temporary of its own first (_SplittingPrinter).
SPLIT_SUM_CHARS = 60
_PAREN_NAME = re.compile(r"\((h\d+)\)")


class _SplittingPrinter(FirmwarePrinter):
    """FirmwarePrinter that computes each long sum nested in a statement into a temporary
    (`const tpm_real h<k> = ...;` before the statement), so that no statement is one deep tree:
    Frama-C Eva's alarm on an operation is a term of its whole operand, and the rate blocks'
    nested sums made those terms (and the analysis) grow without end. The C evaluates the same
    operations in the same order (each sum was parenthesised; the firmware has no excess
    precision and no contraction), so every value is the one the unsplit statement computed,
    and the reference, which evaluates the unsplit expression, is unchanged. A sum under a
    Piecewise branch or a condition stays in place: hoisted, it would be evaluated where the
    branch does not run."""

    def __init__(self, *args, taken=(), **kwargs):
        super().__init__(*args, **kwargs)
        self.split: list[tuple[str, str]] = []
        self._barrier = 0
        self._root = True
        self._taken = set(taken)
        self._next = 0

    def statement(self, expr) -> str:
        self._root = True
        return _PAREN_NAME.sub(r"\1", self.doprint(expr))

    def _name(self) -> str:
        while f"h{self._next}" in self._taken:
            self._next += 1
        name = f"h{self._next}"
        self._taken.add(name)
        return name

    def _print(self, expr, **kwargs):
        root, self._root = self._root, False
        barrier = isinstance(expr, (sp.Piecewise, sp.logic.boolalg.Boolean)) and not expr.is_Symbol
        self._barrier += barrier
        try:
            code = super()._print(expr, **kwargs)
        finally:
            self._barrier -= barrier
        if (not root and not self._barrier and isinstance(expr, sp.Add) and len(code) > SPLIT_SUM_CHARS):
            name = self._name()
            self.split.append((name, _PAREN_NAME.sub(r"\1", code)))
            return name
        return code


def _constant_names(constants, macros: dict[str, str] | None, block_name: str) -> dict[str, str]:
    macros = macros or {}
    missing = [c.name for c, _ in constants if c.name not in macros]
    if missing:
        raise ValueError(f"block {block_name}: no macro names the constants {missing}")
    return {c.name: macros[c.name] for c, _ in constants}


def print_block(block: Block, precision: Precision, macros: dict[str, str] | None = None) -> PrintedBlock:
    """``macros``: symbol name -> the tpm.h macro of each of the block's named constants."""
    printer = FirmwarePrinter(precision, _constant_names(block.constants, macros, block.name))
    temporaries_of = block_temporaries(block)
    if temporaries_of is not None:
        temps, reduced = temporaries_of(block.outputs)
    else:
        temps, reduced = [], list(block.outputs)
    # A temporary that holds a condition (CSE shares conditions of Piecewise), guarded or not, is
    # an int (a real symbol is a sympy Boolean too: a named step that copies an input stays real).
    taken = {str(s) for s in block.inputs} | {str(sym) for sym, _ in temps} | {c.name for c, _ in block.constants}
    splitter = _SplittingPrinter(precision, printer.symbol_names, taken=taken)
    temporaries = []
    for sym, expr in temps:
        code = splitter.statement(expr)
        temporaries += [("tpm_real", n, _wrap(c, 4)) for n, c in splitter.split]
        splitter.split.clear()
        temporaries.append(("int" if is_condition(expr) else "tpm_real", str(sym), _wrap(code, 4)))
    names = block.output_names or tuple(f"out{i}" for i in range(len(block.outputs)))
    outs = []
    for i, expr in enumerate(reduced):
        code = splitter.statement(expr)
        temporaries += [("tpm_real", n, _wrap(c, 4)) for n, c in splitter.split]
        splitter.split.clear()
        outs.append((i, names[i], _wrap(code, 4)))
    temporaries, outs = tuple(temporaries), tuple(outs)
    return PrintedBlock(block.name, block.equation, block.doc, tuple(str(s) for s in block.inputs),
                        temporaries, outs, len(block.outputs), block.inline, block.returns)


def print_step_block(block: StepBlock, precision: Precision, macros: dict[str, str] | None = None) -> dict:
    """``macros``: symbol name -> a tpm.h macro; a rig constant named there prints as it, any
    other as its literal."""
    macros = macros or {}
    names = {g.name: f"g->{g.name}" for g in block.gains}
    names.update({c.name: macros.get(c.name) or precision.literal(v) for c, v in block.constants})
    # Matched on the expressions as written (rig constants still symbols, as in the steps).
    hoisted = {expr: f"d->{n}" for n, expr in block.derived}
    bound_names = dict(names)
    ensures = projection_ensures(block, lambda b: FirmwarePrinter(precision, bound_names).doprint(b))
    lines = []
    annotations: dict[str, tuple[str, ...]] = {}
    used: set[str] = set()
    for i, (name, expr) in enumerate(block.steps):
        cname = f"s{i}_{name.name}"
        printer = FirmwarePrinter(precision, names, hoisted)
        ctype = "int" if isinstance(expr, sp.logic.boolalg.Boolean) else "tpm_real"
        lines.append((ctype, cname, _wrap(printer.doprint(expr), 4)))
        if printer.splits:
            annotations[cname] = tuple(printer.splits)
        used |= printer.hoisted_used
        names[name.name] = cname
    outs = tuple((i, o.name, names[o.name]) for i, o in enumerate(block.outputs))
    return {"name": block.name, "equation": block.equation, "doc": block.doc,
            "params": tuple(s.name for s in block.inputs), "steps": tuple(lines), "annotations": annotations,
            "outputs": outs, "ensures": ensures,
            "n_outputs": len(block.outputs), "uses_derived": bool(used)}
