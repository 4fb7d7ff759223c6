"""The traceability matrix (docs/traceability.md), generated from markers in the code and tests.

    python scripts/traceability.py            write docs/traceability.md
    python scripts/traceability.py --check    exit 1 if it is stale or a row is uncovered

Markers, read from the source (nothing is imported or run):
- the symbolic layer: every top-level function of tpmgen/symbolic/*.py whose docstring or
  string literals cite "eq N" implements eq N there;
- the firmware's formulas: each ``Formula("name", ..., "eq ...")`` of
  tpmgen/symbolic/controller.py and each ``Block("name", "eq ...")`` of the model blocks
  (MODEL_FILES), printed as the C functions tpm__f_<name> and tpm__<name>;
- the generated C: a comment citing "eq N" directly above a function definition in
  generated_c/double (the template's or the block's), and a file's header comment;
- other implementations (Python only, no firmware): OTHER_GLOBS, function docstrings;
- the tests: ``@pytest.mark.oracle("eq 48", "f:compensation_gain", by="...")`` on a test
  in tests/ (an independent check: a transcription, an analytic solution, an invariant or
  another tool). firmware_tests/ compares the C with the reference; an oracle marker there
  is an error, so a formula whose only check is that equivalence stays unchecked;
- the paper corrections: each "- **... eq N ...**" item of docs/paper-corrections.md.

A paper equation fails the check (unless NOT_IMPLEMENTED gives the reason) when it has no implementation, no oracle test, or no C
function without a reason in NOT_IN_FIRMWARE; a firmware formula or block fails when it
has no oracle test, unless EXEMPT gives the reason.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUTPUT = "docs/traceability.md"
N_EQUATIONS = 53

SYMBOLIC_DIR = "tpmgen/symbolic"
FORMULA_FILE = "tpmgen/symbolic/controller.py"
# The files that declare the firmware's model blocks (Block(...) calls).
MODEL_FILES = ("tpmgen/model/formulas.py",)
C_DIR = "generated_c/double"
OTHER_GLOBS = ("tpmgen/vision/*.py", "tpmgen/reference/fuzzy.py", "tpmgen/trajectory.py")
TEST_DIRS = ("tests",)
EQUIVALENCE_DIRS = ("firmware_tests",)
CORRECTIONS = "docs/paper-corrections.md"

# Equations that have no C function, each with the reason.
NOT_IN_FIRMWARE = {
    1: "defines the link lengths R1, R2 (rig geometry); used by eq 6-9",
    2: "a frame definition (base joints); folded into eq 5-9",
    3: "a frame definition (platform joints); folded into eq 5-9",
    4: "the loop-closure constraint; the C solves it through eq 5-9",
    10: "a frame definition for the forward kinematics; folded into eq 13-19",
    11: "a frame definition for the forward kinematics; folded into eq 13-19",
    12: "the forward loop closure; the C solves it through eq 13-19",
    22: "f-hat of chamber a, printed inside eq 20's blocks (tpm__rpa_deriv_expr)",
    23: "f-hat of chamber b, printed inside eq 20's blocks (tpm__rpa_deriv_expr)",
    25: "the affine form x' = f + g u: the derivation of eq 28-30, not a runtime formula",
    26: "the drift field f: the derivation of eq 28-30, not a runtime formula",
    27: "the input field g: the derivation of eq 28-30, not a runtime formula",
    28: "the input-output form y''' = F + G u: its F and G are eq 29-30",
    34: "S' along the system: the design of the law, checked as an identity, not computed",
    35: "the reaching condition S' + eta S_delta = 0: the design of the law, not computed",
    39: "y_l of the type reduction: the firmware's Karnik-Mendel (tpm_fuzzy.c), no formula block",
    40: "y_r of the type reduction: the firmware's Karnik-Mendel (tpm_fuzzy.c), no formula block",
    42: "the STFSMC's linguistic sets: compiled into the closed form eq 45-46",
    43: "the STFSMC's rule base: compiled into the closed form eq 45-46",
    44: "the STFSMC's centroid: compiled into the closed form eq 45-46",
    50: "vision (grayscale), host-side Python: no firmware",
    52: "vision (normalised cross-correlation), host-side Python: no firmware",
}
# Equations implemented nowhere, each with the reason (they need no test either).
NOT_IMPLEMENTED = {
    51: "the unnormalised correlation; template matching uses its normalised form, eq 52, "
        "whose score does not change with the lighting's gain and offset (docs/vision.md)",
}
# Firmware formulas or blocks with no oracle test, each with the reason.
EXEMPT: dict[str, str] = {}

EQ_RE = re.compile(r"\beqs?\.?\s+(\d+(?:\s*-\s*\d+)?(?:\s*(?:,|and)\s*\d+(?:\s*-\s*\d+)?)*)", re.IGNORECASE)


def equations_in(text: str) -> set[int]:
    """Equation numbers a text cites: "eq 20, 24", "eq 37, 39-40", "eq 45-46"."""
    out: set[int] = set()
    for m in EQ_RE.finditer(text):
        for part in re.split(r"\s*(?:,|and)\s*", m.group(1)):
            if "-" in part:
                a, b = (int(p) for p in part.split("-"))
                if a <= b and b - a < 20:
                    out.update(range(a, b + 1))
            elif part.strip():
                out.add(int(part))
    return {n for n in out if 1 <= n <= N_EQUATIONS}


def _strings(node: ast.AST) -> str:
    return " ".join(n.value for n in ast.walk(node) if isinstance(n, ast.Constant) and isinstance(n.value, str))


def _rel(path: Path) -> str:
    try:
        return str(path.relative_to(REPO))
    except ValueError:
        return str(path)


def _read(rel: str) -> str | None:
    p = REPO / rel
    return p.read_text() if p.is_file() else None


@dataclass
class Row:
    refs_symbolic: set[str] = field(default_factory=set)
    refs_c: set[str] = field(default_factory=set)
    refs_other: set[str] = field(default_factory=set)
    oracles: set[str] = field(default_factory=set)
    corrections: set[str] = field(default_factory=set)


@dataclass
class Unit:
    """A firmware formula (f:name) or block (b:name)."""
    kind: str
    name: str
    equation: str
    source: str
    c_function: str
    c_found: bool
    oracles: set[str] = field(default_factory=set)


def symbolic_functions() -> dict[int, set[str]]:
    out: dict[int, set[str]] = {}
    for path in sorted((REPO / SYMBOLIC_DIR).glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in tree.body:
            if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
                for n in equations_in(_strings(node)):
                    out.setdefault(n, set()).add(f"`{path.relative_to(REPO)}:{node.name}`")
    return out


def other_functions() -> dict[int, set[str]]:
    out: dict[int, set[str]] = {}
    for rel in sorted({str(p.relative_to(REPO)) for g in OTHER_GLOBS for p in REPO.glob(g)}):
        text = _read(rel)
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
                doc = ast.get_docstring(node) or ""
                for n in equations_in(doc):
                    out.setdefault(n, set()).add(f"`{rel}:{node.name}`")
    return out


def _c_text() -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted((REPO / C_DIR).glob("*.[ch]"))}


C_FUNC_RE = re.compile(r"/\*((?:(?!\*/).)*)\*/\s*\n(?:static\s+)?(?:inline\s+)?(?:const\s+)?[A-Za-z_][\w ]*?\b(\w+)\s*\(",
                       re.DOTALL)
C_HEADER_RE = re.compile(r"\A\s*/\*((?:(?!\*/).)*)\*/", re.DOTALL)


def c_functions() -> tuple[dict[int, set[str]], set[str]]:
    """eq -> C functions whose comment cites it (and files whose header cites it); every
    function name defined in the generated C."""
    out: dict[int, set[str]] = {}
    names: set[str] = set()
    for fname, text in _c_text().items():
        names.update(re.findall(r"\b(tpm_\w+)\s*\(", text))
        for m in C_FUNC_RE.finditer(text):
            comment, func = m.group(1), m.group(2)
            if func in ("if", "for", "while", "return", "sizeof", "switch"):
                continue
            for n in equations_in(comment):
                out.setdefault(n, set()).add(f"`{fname}:{func}`")
        h = C_HEADER_RE.match(text)
        if h:
            for n in equations_in(h.group(1)):
                out.setdefault(n, set()).add(f"`{fname}`")
    return out, names


def firmware_units(c_names: set[str]) -> list[Unit]:
    units: list[Unit] = []
    tree = ast.parse((REPO / FORMULA_FILE).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Formula" and len(node.args) >= 6:
            name_node, eq_node = node.args[0], node.args[5]
            if isinstance(name_node, ast.Constant):
                names = [name_node.value]
            elif isinstance(name_node, ast.JoinedStr):       # memberships_{shape}
                prefix = "".join(v.value for v in name_node.values if isinstance(v, ast.Constant))
                names = sorted({n[len("tpm__f_"):] for n in c_names if n.startswith("tpm__f_" + prefix)}) or [prefix + "*"]
            else:
                continue
            eq = eq_node.value if isinstance(eq_node, ast.Constant) else ""
            for name in names:
                cf = f"tpm__f_{name}"
                units.append(Unit("f", name, eq, FORMULA_FILE, cf, cf in c_names))
    for rel in MODEL_FILES:
        text = _read(rel)
        if text is None:
            continue
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Block" and len(node.args) >= 2:
                name_node, eq_node = node.args[0], node.args[1]
                if isinstance(name_node, ast.Constant):
                    names = [name_node.value]
                elif isinstance(name_node, ast.JoinedStr):   # ik_rates_expr_{i + 1}
                    prefix = "".join(v.value for v in name_node.values if isinstance(v, ast.Constant))
                    names = sorted({n[len("tpm__"):] for n in c_names if n.startswith("tpm__" + prefix)}) or [prefix + "*"]
                else:
                    continue
                eq = eq_node.value if isinstance(eq_node, ast.Constant) else ""
                for name in names:
                    cf = f"tpm__{name}"
                    units.append(Unit("b", name, eq, rel, cf, cf in c_names))
    return sorted(units, key=lambda u: (u.kind, u.name))


@dataclass
class Oracle:
    test: str
    refs: tuple[str, ...]
    by: str


def _oracle_markers(path: Path) -> list[tuple[str, tuple[str, ...], str]]:
    out = []
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) or not node.name.startswith("test"):
            continue
        for dec in node.decorator_list:
            if isinstance(dec, ast.Call) and isinstance(dec.func, ast.Attribute) and dec.func.attr == "oracle":
                refs = tuple(a.value for a in dec.args if isinstance(a, ast.Constant))
                by = next((k.value.value for k in dec.keywords if k.arg == "by" and isinstance(k.value, ast.Constant)), "")
                out.append((node.name, refs, by))
    return out


def oracle_tests() -> tuple[list[Oracle], list[str]]:
    oracles, errors = [], []
    for d in TEST_DIRS:
        for path in sorted((REPO / d).rglob("test_*.py")):
            for name, refs, by in _oracle_markers(path):
                test = f"{_rel(path)}::{name}"
                if not by:
                    errors.append(f"{test}: an oracle marker names its kind (by=...)")
                if not refs:
                    errors.append(f"{test}: an oracle marker names what it checks")
                oracles.append(Oracle(test, refs, by))
    for d in EQUIVALENCE_DIRS:
        for path in sorted((REPO / d).rglob("test_*.py")):
            for name, _, _ in _oracle_markers(path):
                errors.append(f"{_rel(path)}::{name}: an equivalence test (C against the reference) "
                              "is not an independent oracle")
    return oracles, errors


def corrections() -> dict[int, set[str]]:
    out: dict[int, set[str]] = {}
    text = _read(CORRECTIONS) or ""
    for m in re.finditer(r"^- \*\*(.+?)\*\*", text, re.MULTILINE):
        title = m.group(1).rstrip(".")
        for n in equations_in(title):
            out.setdefault(n, set()).add(title)
    return out


def build() -> tuple[str, list[str]]:
    sym, other, (cfun, c_names) = symbolic_functions(), other_functions(), c_functions()
    units = firmware_units(c_names)
    oracles, errors = oracle_tests()
    corr = corrections()
    by_unit = {f"{u.kind}:{u.name}": u for u in units}
    rows = {n: Row() for n in range(1, N_EQUATIONS + 1)}
    for n in rows:
        rows[n].refs_symbolic = sym.get(n, set())
        rows[n].refs_other = other.get(n, set())
        rows[n].refs_c = set(cfun.get(n, set()))
        rows[n].corrections = corr.get(n, set())
    for u in units:
        if u.c_found:
            for n in equations_in(u.equation):
                rows[n].refs_c.add(f"`{u.c_function}`")
    for o in oracles:
        for ref in o.refs:
            if ref.startswith(("f:", "b:")):
                if ref not in by_unit:
                    errors.append(f"{o.test}: marker names {ref!r}, which is no firmware formula or block")
                    continue
                by_unit[ref].oracles.add(f"`{o.test}` ({o.by})")
            else:
                ns = equations_in(ref)
                if not ns:
                    errors.append(f"{o.test}: marker {ref!r} is neither 'eq N' nor 'f:name' / 'b:name'")
                for n in ns:
                    rows[n].oracles.add(f"`{o.test}` ({o.by})")

    for n, r in rows.items():
        if n in NOT_IMPLEMENTED:
            if r.refs_symbolic or r.refs_c or r.refs_other:
                errors.append(f"eq {n}: NOT_IMPLEMENTED lists it, but it is implemented; drop the entry")
            continue
        if not (r.refs_symbolic or r.refs_c or r.refs_other):
            errors.append(f"eq {n}: no implementation cites it")
        if not r.oracles:
            errors.append(f"eq {n}: no independent oracle test (@pytest.mark.oracle('eq {n}', by=...))")
        if not r.refs_c and n not in NOT_IN_FIRMWARE:
            errors.append(f"eq {n}: no C function cites it and NOT_IN_FIRMWARE gives no reason")
    for key, u in by_unit.items():
        if not u.c_found:
            errors.append(f"{key}: its C function {u.c_function} is not in {C_DIR}")
        if not u.oracles and key not in EXEMPT:
            errors.append(f"{key} ({u.equation or 'no equation'}): unchecked, only the reference-vs-C equivalence")
    for key in EXEMPT:
        if key not in by_unit:
            errors.append(f"EXEMPT names {key}, which is no firmware formula or block")

    def cell(items):
        return "<br>".join(sorted(items)) if items else "—"

    lines = [
        "# Traceability: paper equations and firmware formulas to their independent checks",
        "",
        "Generated by `python scripts/traceability.py` from markers in the code and tests "
        "(the script's docstring lists them); `python scripts/traceability.py --check` "
        "(run by `tests/test_traceability.py`) fails when this file is stale, when an "
        "equation has no implementation or no oracle test, when an equation has no C "
        "function without a reason, or when a firmware formula or block is checked only by "
        "the reference-vs-C equivalence (firmware_tests/). Do not edit by hand.",
        "",
        f"Oracle tests are marked `@pytest.mark.oracle(...)` in tests/ and name their kind: a numpy "
        "transcription typed from the documented equation, an analytic solution, an invariant, "
        "or an independent tool (scipy, casadi, pyit2fls, scikit-fuzzy).",
        "",
        "## Paper equations (1-53)",
        "",
        "| eq | symbolic (tpmgen.symbolic) | C (generated_c/double) | other implementation | independent tests | paper correction |",
        "|---|---|---|---|---|---|",
    ]
    for n, r in rows.items():
        if n in NOT_IMPLEMENTED:
            lines.append(f"| {n} | not implemented: {NOT_IMPLEMENTED[n]} | — | — | — | {cell(r.corrections)} |")
            continue
        c = cell(r.refs_c) if r.refs_c else f"— ({NOT_IN_FIRMWARE.get(n, 'NO REASON GIVEN')})"
        lines.append(f"| {n} | {cell(r.refs_symbolic)} | {c} | {cell(r.refs_other)} | {cell(r.oracles)} | "
                     f"{cell(r.corrections)} |")
    lines += [
        "",
        "## Firmware formulas and blocks",
        "",
        "Each formula of `tpmgen.symbolic.controller` (printed as `tpm__f_<name>`) and each model "
        "block (printed as `tpm__<name>`), with the tests that check it independently.",
        "",
        "| formula or block | equation | declared in | C | independent tests |",
        "|---|---|---|---|---|",
    ]
    for key, u in sorted(by_unit.items()):
        tests = cell(u.oracles) if u.oracles else (f"exempt: {EXEMPT[key]}" if key in EXEMPT else "**UNCHECKED**")
        lines.append(f"| `{key}` | {u.equation or '—'} | `{u.source}` | `{u.c_function}` | {tests} |")
    covered = sum(1 for u in by_unit.values() if u.oracles)
    eq_covered = sum(1 for r in rows.values() if r.oracles)
    lines += ["", f"Summary: {eq_covered} of {N_EQUATIONS} equations and {covered} of {len(by_unit)} firmware "
              "formulas and blocks have an independent oracle test.", ""]
    return "\n".join(lines), errors


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Generate or check docs/traceability.md.")
    ap.add_argument("--check", action="store_true", help="exit 1 if the file is stale or a row is uncovered")
    args = ap.parse_args(argv)
    text, errors = build()
    target = REPO / OUTPUT
    if args.check:
        stale = not target.is_file() or target.read_text() != text
        for e in errors:
            print(f"traceability: {e}", file=sys.stderr)
        if stale:
            print(f"traceability: {OUTPUT} is stale; run python scripts/traceability.py", file=sys.stderr)
        return 1 if (errors or stale) else 0
    target.write_text(text)
    for e in errors:
        print(f"traceability: {e}", file=sys.stderr)
    print(f"wrote {OUTPUT} ({len(errors)} problem{'s' if len(errors) != 1 else ''})")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
