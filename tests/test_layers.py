"""The package's layers import one way (ARCHITECTURE.md): config -> symbolic -> model ->
{reference, codegen} -> firmware -> targets -> applications -> cli.

Every import counts, module level or inside a function: an import inside a function is still
an edge of the design, only a later one at run time. The walk reads the source (ast), so it
sees imports that a run would not reach.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "tpmgen"

# (layer, module prefixes). A module may import its own layer and the layers before it;
# layers that share a rank are siblings and may not import each other.
LAYERS = (
    (0, "config", ("tpmgen", "tpmgen.errors", "tpmgen.schema", "tpmgen.controller_config",
                   "tpmgen.config", "tpmgen.output", "tpmgen.limits", "tpmgen.inputs", "tpmgen.riginit",
                   "tpmgen.gain_stamp")),
    (1, "symbolic", ("tpmgen.symbolic",)),
    (2, "model", ("tpmgen.model",)),
    (3, "reference", ("tpmgen.reference", "tpmgen.trajectory", "tpmgen.protocol")),
    (3, "codegen", ("tpmgen.codegen",)),
    (4, "firmware", ("tpmgen.hostbuild", "tpmgen.firmware")),
    (5, "targets", ("tpmgen.targets",)),
    (6, "applications", ("tpmgen.sim", "tpmgen.identify", "tpmgen.export", "tpmgen.pickplace",
                         "tpmgen.vision", "tpmgen.rigreport", "tpmgen.benchmark",
                         "tpmgen.traceability")),
    (7, "cli", ("tpmgen.cli",)),
)
# Host vision imports only the config layer and itself (it never needs the firmware).
VISION_ALLOWED = ("tpmgen.vision", "tpmgen.errors", "tpmgen.output", "tpmgen.limits", "tpmgen.inputs")


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The tpmgen modules a module imports anywhere in its source, resolved to modules."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in known else module for a in node.names]
        for target in targets:
            if not target.startswith("tpmgen"):
                continue
            while target not in known and "." in target:
                target = target.rpartition(".")[0]
            if target != name:
                found.add(target)
    return found


def layer_of(name: str) -> tuple[int, str] | None:
    best = None
    for rank, layer, prefixes in LAYERS:
        for prefix in prefixes:
            # "tpmgen" is the package's own __init__ only, not a catch-all.
            if name == prefix or (prefix != "tpmgen" and name.startswith(prefix + ".")):
                if best is None or len(prefix) > best[0]:
                    best = (len(prefix), (rank, layer))
    return best[1] if best else None


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports_of(name, path, known) for name, path in known.items()}


def test_every_module_has_a_layer():
    unplaced = [name for name in modules() if layer_of(name) is None]
    assert not unplaced, f"modules in no layer (add them to LAYERS): {unplaced}"


def test_imports_run_one_way():
    back_edges = []
    for source, targets in graph().items():
        src_rank, src_layer = layer_of(source)
        for target in targets:
            dst_rank, dst_layer = layer_of(target)
            if dst_layer == src_layer:
                continue
            if dst_rank >= src_rank:
                back_edges.append(f"{source} ({src_layer}) imports {target} ({dst_layer})")
    assert not back_edges, "imports against the layers:\n" + "\n".join(sorted(back_edges))


def test_vision_stays_host_only():
    bad = [f"{s} imports {t}" for s, ts in graph().items() if s.startswith("tpmgen.vision")
           for t in ts if t != "tpmgen" and not any(t == p or t.startswith(p + ".") for p in VISION_ALLOWED)]
    assert not bad, bad


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(g.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(g):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_no_import_cycles():
    cycle = find_cycle(graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_checks_catch_what_they_look_for():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    assert layer_of("tpmgen.reference.plant") == (3, "reference")
    assert layer_of("tpmgen.codegen.abi") == (3, "codegen")
    assert layer_of("tpmgen.config") == (0, "config")
    assert layer_of("tpmgen.unplaced_module") is None


def test_rig_check_loads_neither_sympy_nor_codegen():
    """Nor numpy or jinja2: registering the sub-commands loads none of their heavy modules."""
    argv = ["rig", "check", str(PACKAGE / "rigs" / "default.toml")]
    code = ("import sys\nfrom tpmgen import cli\nrc = cli.main(%r)\n"
            "heavy = sorted(m for m in sys.modules if m in ('sympy', 'numpy', 'jinja2') or m.startswith('tpmgen.codegen'))\n"
            "print(rc, heavy)\n" % (argv,))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "0 []"
