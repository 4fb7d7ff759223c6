"""Formatting the generated C with the pinned clang-format, so that it reads like hand-written C.

The style is ``STYLE`` (the repository's ``.clang-format`` holds the same text, which
``firmware_tests/test_format.py`` checks); the formatter is the clang-format of the PyPI
wheel pinned in pyproject.toml (``CLANG_FORMAT_VERSION``), so the same templates and rig give
the same bytes on every machine and ``tpmgen generate --check`` stays exact. clang-format
changes only whitespace and line breaks (includes are not sorted, braces not inserted), so
the compiled code is the same.
"""

from __future__ import annotations

import functools
import hashlib
import re
import subprocess
import tempfile
from pathlib import Path

from tpmgen.errors import ToolchainError

CLANG_FORMAT_VERSION = "18.1.8"
C_SUFFIXES = (".c", ".h")
STYLE = """# The style of the generated C: `tpmgen generate` formats its output with it, using the
# clang-format pinned in pyproject.toml (tpmgen/codegen/format.py holds the same text).
BasedOnStyle: LLVM
ColumnLimit: 100
IndentWidth: 4
ContinuationIndentWidth: 4
UseTab: Never
BreakBeforeBraces: Linux
IndentCaseLabels: false
PointerAlignment: Right
AllowShortFunctionsOnASingleLine: None
AllowShortIfStatementsOnASingleLine: Never
AllowShortLoopsOnASingleLine: false
AllowShortBlocksOnASingleLine: Never
AllowShortCaseLabelsOnASingleLine: false
AlignAfterOpenBracket: Align
AlignTrailingComments: true
AlignConsecutiveMacros: None
BinPackArguments: true
BinPackParameters: true
ReflowComments: true
SortIncludes: Never
IncludeBlocks: Preserve
SpaceBeforeParens: ControlStatements
Cpp11BracedListStyle: false
MaxEmptyLinesToKeep: 1
KeepEmptyLinesAtTheStartOfBlocks: false
InsertNewlineAtEOF: true
"""


@functools.lru_cache(maxsize=None)
def executable(version: str = CLANG_FORMAT_VERSION) -> str:
    """The path of the clang-format of ``version`` (the pinned one); a missing or different
    one is a ToolchainError."""
    hint = f"install it with pip install clang-format=={version} (make setup does)"
    try:
        import clang_format
    except ImportError:
        raise ToolchainError(f"clang-format: the Python package is not installed; {hint}") from None
    path = Path(clang_format.__file__).resolve().parent / "data" / "bin" / "clang-format"
    if not path.is_file():
        raise ToolchainError(f"clang-format: {path}: no such executable; {hint}")
    out = subprocess.run([str(path), "--version"], capture_output=True, text=True, check=False).stdout
    m = re.search(r"clang-format version (\S+)", out)
    found = m.group(1) if m else out.strip() or "nothing"
    if found != version:
        raise ToolchainError(f"clang-format: {path}: got version {found}; expected {version}, "
                       f"the one the committed firmware was formatted with; {hint}")
    return str(path)


# Formatted bytes by the sha256 of the unformatted ones (and the file suffix), per process:
# clang-format is a pure function of its input and the pinned style, and regenerating an
# unchanged rig (tests, `generate --check` after `generate`) need not run it again.
_FORMATTED: dict[tuple[str, str], bytes] = {}


def format_c_files(paths) -> list[Path]:
    """Formats the .c and .h files among ``paths`` in place, in one clang-format call; returns them."""
    files = sorted(Path(p) for p in paths if Path(p).suffix in C_SUFFIXES)
    if not files:
        return []
    keys = {f: (hashlib.sha256(f.read_bytes()).hexdigest(), f.suffix) for f in files}
    todo = [f for f in files if keys[f] not in _FORMATTED]
    if todo:
        with tempfile.TemporaryDirectory(prefix="tpmgen-format-") as tmp:
            style_file = Path(tmp) / ".clang-format"
            style_file.write_text(STYLE, encoding="utf-8")
            cmd = [executable(), f"--style=file:{style_file}", "-i", *map(str, todo)]
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or [f"exit code {proc.returncode}"])[0]
            raise ToolchainError(f"clang-format: formatting the generated C failed: {first}")
        for f in todo:
            _FORMATTED[keys[f]] = f.read_bytes()
    for f in files:
        if f not in todo:
            f.write_bytes(_FORMATTED[keys[f]])
    return files
