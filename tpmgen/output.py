"""Shared conventions for command output: JSON on stdout, progress and tables on stderr/stdout."""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Iterator, TextIO


def _jsonable(value: Any) -> Any:
    """Converts numpy scalars/arrays and non-finite floats to plain JSON values."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover - numpy is a runtime dependency
        np = None
    if np is not None:
        if isinstance(value, np.ndarray):
            return [_jsonable(v) for v in value.tolist()]
        if isinstance(value, np.generic):
            value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def emit_json(obj: dict) -> None:
    """Prints one JSON object on stdout and nothing else there."""
    sys.stdout.write(json.dumps(_jsonable(obj), sort_keys=True) + "\n")
    sys.stdout.flush()


def progress(message: str) -> None:
    """Progress for long runs goes to stderr, so that --json keeps stdout clean."""
    sys.stderr.write(message + "\n")
    sys.stderr.flush()


def table(headers: list[str], rows: list[list[Any]], floatfmt: str = "{:.4g}") -> str:
    """A plain fixed-width text table."""
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return floatfmt.format(v)
        return str(v)

    cells = [[cell(v) for v in row] for row in rows]
    numeric = [all(isinstance(row[i], (int, float)) for row in rows) for i in range(len(headers))]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths))
    sep = "  ".join("-" * w for w in widths)
    body = ["  ".join(c.rjust(w) if num else c.ljust(w) for c, w, num in zip(r, widths, numeric))
            for r in cells]
    return "\n".join([line, sep, *body])


@contextlib.contextmanager
def atomic_text_file(path, prefix: str | None = None, suffix: str = "") -> Iterator[TextIO]:
    """A text file written under a temporary name beside ``path`` and renamed onto it when the
    block ends without an error: a partial file never takes the name; on an error it is removed."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=prefix if prefix is not None else f".{path.name}.", suffix=suffix, dir=parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
