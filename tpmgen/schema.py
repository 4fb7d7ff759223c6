"""Field declarations and value checks for the rig schema (used by config and controller_config)."""

from __future__ import annotations

from dataclasses import MISSING, field
from typing import Any, Callable

Check = Callable[[Any], "str | None"]


def spec(unit: str, doc: str, *checks: Check, length: int | None = None, default: Any = MISSING) -> Any:
    """A rig field with its unit, a one-line description and value checks; required unless it
    has a ``default`` (for keys added after rig files were written: those files keep loading,
    with the value they ran with before the key existed)."""
    return field(default=default, metadata={"unit": unit, "doc": doc, "checks": checks, "length": length})


def positive(v: Any) -> str | None:
    vals = v if isinstance(v, tuple) else (v,)
    return None if all(x > 0 for x in vals) else "a value > 0"


def nonnegative(v: Any) -> str | None:
    vals = v if isinstance(v, tuple) else (v,)
    return None if all(x >= 0 for x in vals) else "a value >= 0"


def in_range(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> Check:
    def check(v: Any) -> str | None:
        vals = v if isinstance(v, tuple) else (v,)
        ok = all((x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi) for x in vals)
        if ok:
            return None
        return f"a value in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"

    return check


def nonempty(v: Any) -> str | None:
    return None if str(v).strip() else "a non-empty string"


def one_of(*options: str) -> Check:
    def check(v: Any) -> str | None:
        return None if v in options else "one of " + ", ".join(repr(o) for o in options)

    return check
