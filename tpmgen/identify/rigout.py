"""The identified rig file: the base rig's text with the fitted values put in (comments, order and
every other value kept), checked by tpmgen.config before it takes its name."""

from __future__ import annotations

import re
from pathlib import Path

from tpmgen.errors import InputError
from tpmgen.output import atomic_text_file


def _format(values) -> str:
    if len(values) == 1:
        return f"{values[0]:.6g}"
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


def render(base_text: str, parameters: dict, note: str, misfit: str = "") -> str:
    """``parameters``: key path -> list of Estimates (one shared value or three per axis).
    ``misfit``: the model check's message when the model does not explain the logs: a comment
    block at the top, and each identified value's comment flagged."""
    lines = base_text.splitlines()
    if misfit:
        note = f"{note}; MODEL MISFIT (see the top of this file)"
    section = None
    done = set()
    for i, line in enumerate(lines):
        m = re.match(r"\s*\[([^\]]+)\]\s*(#.*)?$", line)
        if m:
            section = m.group(1).strip()
            continue
        m = re.match(r"(\s*)([A-Za-z0-9_]+)(\s*=\s*)([^#]*?)(\s*)(#.*)?$", line)
        if not m or section is None:
            continue
        key = f"{section}.{m.group(2)}"
        if key in parameters and parameters[key] and all(e.identified for e in parameters[key]):
            comment = f"# identified: {note}"
            lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{_format([e.value for e in parameters[key]])} {comment}"
            done.add(key)
    missing = [k for k, v in parameters.items() if k not in done and v and all(e.identified for e in v)]
    # A key the base rig does not give: into its table where the text has it (after the table's
    # header line), else into a new table at the end, one per section.
    new_tables: dict[str, list[str]] = {}
    for key in missing:
        sec, name = key.split(".")
        entry = f"{name} = {_format([e.value for e in parameters[key]])} # identified: {note}"
        at = next((i for i, ln in enumerate(lines) if re.match(rf"\s*\[{re.escape(sec)}\]\s*(#.*)?$", ln)), None)
        if at is None:
            new_tables.setdefault(sec, []).append(entry)
        else:
            lines.insert(at + 1, entry)
    for sec, entries in new_tables.items():
        lines += ["", f"[{sec}]", *entries]
    if misfit:
        lines = [f"# MODEL MISFIT: tpmgen identify fit: {misfit}", "#", *lines]
    return "\n".join(lines) + "\n"


def write(path, text: str) -> Path:
    from tpmgen import config

    problems = config.rig_problems(text, file=str(path))
    if problems:
        raise InputError(f"--out: {path}: the identified rig does not pass the rig check: {problems[0]}")
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"--out: {path}: the directory {parent} does not exist")
    with atomic_text_file(p, prefix=".tpmgen-rig-", suffix=".toml") as fh:
        fh.write(text)
    return p
