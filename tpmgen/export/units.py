"""Units of FMU variables: the project's unit strings ("N s/m", "1/s^2", "m^2") as FMI unit
definitions (Modelica-style names such as "N.s/m", "1/s2", "m2", with SI base exponents)."""

from __future__ import annotations

import re
from tpmgen.errors import TpmError

BASES = ("kg", "m", "s", "A", "K")
# Derived SI units in base exponents (kg, m, s, A, K).
SYMBOLS = {
    "1": (0, 0, 0, 0, 0), "kg": (1, 0, 0, 0, 0), "m": (0, 1, 0, 0, 0), "s": (0, 0, 1, 0, 0),
    "A": (0, 0, 0, 1, 0), "K": (0, 0, 0, 0, 1), "N": (1, 1, -2, 0, 0), "Pa": (1, -1, -2, 0, 0),
    "J": (1, 2, -2, 0, 0), "W": (1, 2, -3, 0, 0), "V": (1, 2, -3, -1, 0), "Hz": (0, 0, -1, 0, 0),
}
_TOKEN = re.compile(r"\s*(?:(?P<sym>[A-Za-z]+|1)(?:\^(?P<exp>-?\d+))?|(?P<op>[/()]))")


class UnitError(TpmError):
    """A unit string this module cannot read."""


def parse(unit: str) -> tuple[int, ...]:
    """SI base exponents (kg, m, s, A, K) of a unit string: products by spaces, one '/', and
    parentheses after it, exponents with '^' ("N s/m", "1/(m s)", "m/s^2")."""
    text = unit.strip()
    if not text:
        raise UnitError("empty unit")
    total = [0] * len(BASES)
    sign, depth, pos = 1, 0, 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            raise UnitError(f"unit {unit!r}: cannot read from {text[pos:]!r}")
        pos = m.end()
        if m.group("op") == "/":
            if sign < 0:
                raise UnitError(f"unit {unit!r}: more than one '/'")
            sign = -1
        elif m.group("op") == "(":
            depth += 1
        elif m.group("op") == ")":
            depth -= 1
        else:
            sym = m.group("sym")
            if sym not in SYMBOLS:
                raise UnitError(f"unit {unit!r}: unknown symbol {sym!r}")
            exp = int(m.group("exp") or 1)
            for i, e in enumerate(SYMBOLS[sym]):
                total[i] += sign * exp * e
    if depth != 0:
        raise UnitError(f"unit {unit!r}: unbalanced parentheses")
    return tuple(total)


def fmi_name(unit: str) -> str:
    """The Modelica-style name of a unit string: '^' dropped, products with '.'."""
    parse(unit)   # rejects what cannot be read
    text = re.sub(r"\^", "", unit.strip())
    text = re.sub(r"\s*/\s*", "/", text)
    return re.sub(r"\s+", ".", text)


def definitions(units) -> list[dict]:
    """<Unit> entries, sorted by name: {"name", "base": {kg, m, s, A, K exponents != 0}}."""
    out = {}
    for unit in units:
        exps = parse(unit)
        out[fmi_name(unit)] = {b: e for b, e in zip(BASES, exps) if e}
    return [{"name": n, "base": out[n]} for n in sorted(out)]
