"""Editing rig TOML text in tests (a module of its own: two conftest.py files would clash on import)."""


def edit_rig(text: str, table: str, key: str, value: str | None) -> str:
    """The rig text with ``key`` of ``[table]`` set to the TOML literal ``value`` (added if
    absent, with its table if that is absent too), or removed when ``value`` is None. Line-based: the default rig is one key a line."""
    out, current, done = [], None, False
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            if current == table and not done and value is not None:
                out.append(f"{key} = {value}")
                done = True
            current = stripped.split("#")[0].strip().strip("[]")
        elif current == table and stripped.split("=")[0].strip() == key and "=" in stripped:
            done = True
            if value is not None:
                out.append(f"{key} = {value}")
            continue
        out.append(line)
    if current == table and not done and value is not None:
        out.append(f"{key} = {value}")
        done = True
    if not done and value is not None:       # a table the text does not have (an optional one)
        out += ["", f"[{table}]", f"{key} = {value}"]
    return "\n".join(out) + "\n"


def drop_table(text: str, table: str) -> str:
    """The rig text without ``[table]`` and its keys."""
    out, skipping = [], False
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            skipping = stripped.split("#")[0].strip().strip("[]") == table
        if not skipping:
            out.append(line)
    return "\n".join(out) + "\n"
