"""Mutation testing of the model: does the suite catch a wrong formula?

    python scripts/mutate.py --list                      every mutant, by id
    python scripts/mutate.py                             the full campaign (make mutate)
    python scripts/mutate.py --sample 4 --seed 1         a seeded sample (the CI test)
    python scripts/mutate.py --only ID [--only ID ...]   chosen mutants

Each mutant changes one token of one file in MUTABLE (the symbolic layer, the model blocks
and the C templates): an arithmetic or comparison operator, a number, a unary minus, Min
for Max, an index.

- a Python mutant (symbolic/, model/) changes the reference and the C alike, so only the
  independent tests can kill it: it runs in a forked child of one worker
  (scripts/mutate_worker.py), which imports the mutated file from memory and runs
  ORACLE_TESTS and the module's EXTRA_TESTS (or --tests, or with --map the test modules a
  traced baseline saw execute its statement) until one fails; no regeneration, no firmware;
- a template mutant changes only the C: a temporary copy of the tree re-renders
  generated_c/ from its templates (the printed formulas, which templates cannot change, are
  computed once per campaign) and the firmware tests run on it.

A mutant is killed when a test fails (a Python kill is confirmed by running that test on
the unmutated text), survives when all pass, is "broken" when it cannot be imported or
generated (also a detection: nothing would ship), and "undecided" when its run hit a
timeout or pytest could not run (no verdict). EQUIVALENT
lists the mutants that are equivalent by construction, each with the reason; the score is
(killed + broken) / (mutants - equivalent - undecided). Results go to a JSON record (--record).
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# What is mutated: the symbolic layer, the model layer and the templates (globs, relative to
# the repository).
MUTABLE = (
    "tpmgen/symbolic/*.py",
    "tpmgen/model/*.py",
    "templates/*.c.j2",
    "templates/*.h.j2",
    "templates/tpm_km.j2",
)
# Functions of the Python files that hold no formula (docs, caches, printing helpers): not mutated.
SKIP_FUNCTIONS = {"_fixed_factor_rng", "function", "formula_function", "expressions", "__post_init__"}

PYTHON_TESTS = (
    "tests/oracles",
    "tests/test_kinematics.py",
    "tests/test_pneumatics.py",
    "tests/test_linearization.py",
    "tests/test_fuzzy_stfsmc.py",
    "tests/test_fuzzy_type_reduction.py",
    "tests/test_controller_reference.py",
    "tests/test_plant.py",
    "tests/test_trajectory.py",
    "tests/test_controller_closed_loop.py",
)
# The tests a Python mutant runs by default (no baseline line map, --map): the independent
# oracles and the model's fast tests. Each mutant runs them in the order of
# _tests_for(), those that name its module first, until one fails.
ORACLE_TESTS = (
    "tests/oracles/test_oracle_controller_formulas.py",
    "tests/oracles/test_oracle_valve_and_feedforward.py",
    "tests/oracles/test_oracle_model_blocks.py",
    "tests/test_kinematics.py",
    "tests/test_pneumatics.py",
    "tests/test_trajectory.py",
    "tests/test_fuzzy_type_reduction.py",
    "tests/test_fuzzy_stfsmc.py",
    "tests/test_linearization.py",
    "tests/test_plant.py",
)
# The pool of the per-mutant selection (--select coverage, the default): the Python-only test
# modules of the model, each run once unmutated under coverage.py; a mutant then runs those
# that execute its statement, fastest first, until one fails.
POOL_EXTRA = (
    "tests/test_compensator.py",
    "tests/test_smooth_law.py",
    "tests/test_twin_spool.py",
    "tests/test_twin_leakage.py",
    "tests/test_twin_null_leakage.py",
    "tests/test_twin_latency.py",
    "tests/test_twin_sensors.py",
    "tests/test_twin_coupling.py",
    "tests/test_twin_friction.py",
    "tests/test_twin_supply.py",
    "tests/test_twin_tubes.py",
)


def selection_pool(leave_out=()) -> list[str]:
    """tests/oracles/ and tests/test_oracle_*.py (but vision's, which reach no mutable file),
    PYTHON_TESTS' modules, POOL_EXTRA: every test module that exists, once, in a fixed order."""
    out: list[str] = []
    for entry in (*sorted(str(p.relative_to(REPO)) for p in (REPO / "tests" / "oracles").glob("test_*.py")),
                  *sorted(str(p.relative_to(REPO)) for p in (REPO / "tests").glob("test_oracle_*.py")),
                  *(t for t in PYTHON_TESTS if t.endswith(".py")), *POOL_EXTRA):
        if (REPO / entry).is_file() and entry not in out and "vision" not in entry \
                and entry not in leave_out:     # vision's reach no model line
            out.append(entry)
    return out


# The one test of these that compares with the C (stale in phase one): left out there. The
# compensator's random piecewise-linear layouts: each example is an exact sympy derivation of a
# new layout (more than 190 s of CPU for its 3 examples, untraced); the fixed layouts of
# test_exact_forms_* (uneven triangles, trapezoids, the sum aggregations) stay in the pool.
PYTHON_DESELECT = ("tests/test_plant.py::test_a_velocity_passing_zero_inside_a_step_is_located",
                   "tests/test_compensator.py::test_random_piecewise_linear_layouts_are_exact")
FIRMWARE_TESTS = (
    "firmware_tests/test_equivalence_model.py",
    "firmware_tests/test_equivalence_controller.py",
    "firmware_tests/test_trajectory_c.py",
    "firmware_tests/test_gaussian_membership.py",
)
# The slowest firmware tests repeat what the step-level ones check (the closed-loop
# experiments: every step of the square and star, 2 min; a second rig generated for the
# singular FK): left out of a mutant's run.
FIRMWARE_DESELECT = (
    "firmware_tests/test_equivalence_controller.py::test_closed_loop_experiment_matches_reference",
    "firmware_tests/test_equivalence_model.py::test_fk_singular_where_all_q_vanish",
)

# Hand-written mutants of the classes an operator swap does not make (a factor, a swapped
# argument, a seed): (path, exact old text, new text, name). Located by their text, so they
# follow the code as it moves; one that no longer matches is reported and skipped.
HANDWRITTEN = (
    ("tpmgen/symbolic/controller.py", "w_ff * (xd3 - F_model)", "w_ff * (xd3 + F_model)", "feed-forward sign of F"),
    ("tpmgen/symbolic/pneumatics.py", "(spool_command(voltage) - position) / tau_v",
     "(spool_command(voltage) - position) / (2 * tau_v)", "spool time constant doubled"),
    ("tpmgen/symbolic/controller.py", "(G_sel, sp.Max(M0, sp.Piecewise((G_pos, N_ff >= 0), (G_neg, True))))",
     "(G_sel, sp.Max(M0, sp.Piecewise((G_neg, N_ff >= 0), (G_pos, True))))", "feed-forward valve branches swapped"),
    ("tpmgen/symbolic/controller.py", "(xl, xd + tau_ff * xd1), (vl, xd1 + tau_ff * xd2), (al, xd2 + tau_ff * xd3)",
     "(xl, xd + tau_ff * xd1), (vl, xd1 + tau_ff * xd2), (al, xd2 + tau_ff * xd2)", "lead: x_d'' advanced by x_d''"),
    ("tpmgen/symbolic/controller.py", "(k_c, M2 * sp.Abs(S_delta) / (2 * M0**2))", "(k_c, M2 * sp.Abs(S_delta) / (2 * M0))",
     "eq 48: M0 instead of M0^2"),
    ("tpmgen/symbolic/controller.py", "(f_t, fs_est * kappa_pa * _sat(xd1 / v_st, 1))", "(f_t, fs_est * _sat(xd1 / v_st, 1))",
     "preload: friction scale dropped"),
    ("tpmgen/symbolic/controller.py", "(a_used, (1 - w_pa) * acc + w_pa * (a_model + k_pa * c_next))",
     "(a_used, (1 - w_pa) * acc + w_pa * (a_model + k_pa * c_prev))", "acceleration blend: previous correction"),
    ("tpmgen/symbolic/controller.py", "(u_ff, u_model + k_ffv * vl + k_ffa * al)", "(u_ff, u_model + k_ffv * al + k_ffa * vl)",
     "kinematic feed-forward: gains swapped"),
    ("tpmgen/symbolic/controller.py", "(u_unsat, kp * e + integ + kd * e1 + kff * xd1)", "(u_unsat, kp * e + integ + kd * e1 + kff * e1)",
     "PID: feed-forward on e' instead of x_d'"),
    ("tpmgen/symbolic/controller.py", "num = eta_smc * Sd_s + c1_smc * e1 + c2_smc * e2 - F_model + xd3",
     "num = eta_smc * Sd_s + c1_smc * e1 + c2_smc * e2 - F_model - xd3", "SMC: reference jerk sign"),
    ("tpmgen/symbolic/controller.py", "s_cmd = (1 - dz_frac) * u + dz_frac * _sat(u / blend, 1)",
     "s_cmd = (1 - dz_frac) * u + dz_frac * _sat(u * blend, 1)", "valve: blend multiplied"),
    ("tpmgen/symbolic/pneumatics.py", "sp.Max(0, sp.Abs(position) - d) / (1 - d))", "sp.Max(0, sp.Abs(position) - d) / (1 + d))",
     "valve opening: dead-zone scale"),
)

# Mutants equivalent by construction: id -> reason. Filled from campaigns (docs/mutation.md).
EQUIVALENT: dict[str, str] = {
    "tpmgen/symbolic/supervisor.py:114:67:1.0->2.0":
        "stale-reading count with no pressure noise: p = 1.0 as 2.0 when sigma is 0, and the next line returns "
        "STALE_NEVER for any p >= 0.5, so both give STALE_NEVER",
    "tpmgen/model/plant.py:110:38:<-><=":
        "spool_stroke_limit below -1: the velocity kept unless outward, with velocity <= 0 for < 0: the two differ "
        "only at velocity == 0, where the original returns the velocity (0.0 or -0.0) and the mutant 0.0: equal "
        "values (at most the sign of a zero, which the plant's sums and products never turn into another value)",
    "tpmgen/symbolic/linearization.py:179:50:1->2":
        "_extremes_1d's golden-section bracket [x[i-1], x[i+2]] for [x[i-1], x[i+1]] around the grid's best point: "
        "both hold the same local extremum of the smooth function (a 2001-point grid; the extra cell is 1/2000 of "
        "the range), 60 golden steps shrink either bracket to 0.618^60 = 3e-13 of its width, and the result is "
        "min(grid best, search): it differs at most in rounding, far below the bounds' widening (1e-12 relative). "
        "Measured (bench/bench_mutation_golden_bracket.py): gain_bounds of the default and the ideal rig on three "
        "envelopes bit-identical but M2 on one envelope, one ulp apart (1.4e-16 relative); the 1-d search on five "
        "functions and three grids bit-identical; the bounds reach no firmware (gain derivation and the rig report)",
    "tpmgen/symbolic/compensator.py:68:13:<=-><":
        "FuzzySet.value's support guard x <= left foot as x < left foot: at x = the foot the first "
        "linear piece gives ya + (yb - ya) (x - xa) / (xb - xa) = 0 exactly (fractions), as the guard "
        "does; the piece is never degenerate (the rig check requires top < width)",
    "templates/tpm_fuzzy.c.j2:41:35:>->>=":
        "tpm_it2_reduce's window end: with hi >= lo the scan also steps past lo when no rule fires "
        "(hi = lo - 1 instead of lo), and tpm__km_karnik_mendel reads hi only in (hi - lo) < KM_WINDOW, "
        "true for both; when a rule fires, upper[lo] > 0 stops both scans at the same hi",
    "templates/tpm_command.c.j2:429:104:0->1":
        "the motion queue's capacity sizeof(seg_duration_s) / sizeof(seg_duration_s[1]) instead of [0]: "
        "sizeof does not evaluate its operand and every element has the same type, so the quotient is "
        "the same constant (the rendered C differs only in that index)",
    "templates/tpm_fuzzy.c.j2:37:14:<-><=":
        "tpm_it2_reduce's window start: with lo <= N - 1 the scan ends at lo = N instead of N - 1 only "
        "when no rule fires (short-circuit: upper[N] is never read); fuzzy_window_first clamps both to "
        "N - KM_WINDOW and every membership in the window is 0, so every output is the same",
}


@dataclass(frozen=True)
class Mutant:
    id: str           # file:line:col:operator
    path: str
    line: int
    col: int
    old: str
    new: str
    kind: str         # "python" or "template"

    def apply(self, text: str) -> str:
        lines = text.splitlines(keepends=True)
        ln = lines[self.line - 1]
        if ln[self.col:self.col + len(self.old)] != self.old:
            raise ValueError(f"{self.id}: {self.old!r} not at {self.line}:{self.col}")
        lines[self.line - 1] = ln[:self.col] + self.new + ln[self.col + len(self.old):]
        return "".join(lines)


# --------------------------------------------------------------------------- mutant generation

PY_BINOP = {ast.Add: ("+", "-"), ast.Sub: ("-", "+"), ast.Mult: ("*", "/"), ast.Div: ("/", "*"), ast.Pow: ("**", "*")}
PY_CMP = {ast.Lt: ("<", "<="), ast.LtE: ("<=", "<"), ast.Gt: (">", ">="), ast.GtE: (">=", ">")}
PY_NAMES = {"Min": "Max", "Max": "Min", "floor": "ceiling", "expm1": "exp", "log1p": "log"}


def _number_variant(value) -> str | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return str(value + 1)
    if isinstance(value, float):
        return repr(value * 2 if value != 0 else 1.0)
    return None


def _functions_with_formulas(tree: ast.Module):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.Lambda)) and getattr(node, "name", "") not in SKIP_FUNCTIONS:
            yield node


def _docstring_nodes(tree) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.ClassDef, ast.Module)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                out.add(id(first.value))
    return out


def python_mutants(rel: str, text: str) -> list[Mutant]:
    tree = ast.parse(text)
    lines = text.splitlines(keepends=True)
    out: dict[tuple, Mutant] = {}

    def add(line, col, old, new, op):
        if lines[line - 1][col:col + len(old)] != old:
            return
        m = Mutant(f"{rel}:{line}:{col}:{op}", rel, line, col, old, new, "python")
        out.setdefault((line, col), m)

    def op_position(left: ast.AST, right: ast.AST, token: str):
        """The operator token between two operands (same line only)."""
        if left.end_lineno != right.lineno:
            return None
        seg = lines[left.end_lineno - 1][left.end_col_offset:right.col_offset]
        i = seg.find(token)
        # "*" must not be half of "**"
        while i >= 0 and token == "*" and (seg[i + 1:i + 2] == "*" or seg[i - 1:i] == "*"):
            i = seg.find(token, i + 2)
        return None if i < 0 else (left.end_lineno, left.end_col_offset + i)

    for fn in _functions_with_formulas(tree):
        for node in ast.walk(fn):
            if isinstance(node, ast.BinOp) and type(node.op) in PY_BINOP:
                old, new = PY_BINOP[type(node.op)]
                pos = op_position(node.left, node.right, old)
                if pos:
                    add(pos[0], pos[1], old, new, f"{old}->{new}")
            elif isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in PY_CMP:
                old, new = PY_CMP[type(node.ops[0])]
                pos = op_position(node.left, node.comparators[0], old)
                if pos:
                    add(pos[0], pos[1], old, new, f"{old}->{new}")
            elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
                add(node.lineno, node.col_offset, "-", "", "drop-minus")
            elif isinstance(node, ast.Constant) and _number_variant(node.value) is not None:
                src = lines[node.lineno - 1][node.col_offset:node.end_col_offset]
                if node.lineno == node.end_lineno and src:
                    add(node.lineno, node.col_offset, src, _number_variant(node.value), f"{src}->{_number_variant(node.value)}")
            elif isinstance(node, ast.Attribute) and node.attr in PY_NAMES and isinstance(node.value, ast.Name):
                col = node.end_col_offset - len(node.attr)
                add(node.end_lineno, col, node.attr, PY_NAMES[node.attr], f"{node.attr}->{PY_NAMES[node.attr]}")
            elif isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, int) \
                    and not isinstance(node.slice.value, bool):
                s = node.slice
                add(s.lineno, s.col_offset, str(s.value), str(s.value + 1), f"index {s.value}->{s.value + 1}")
    return sorted(out.values(), key=lambda m: (m.line, m.col))


# C text of a template outside jinja tags and C comments: binary operators with spaces
# around them (the project's style), comparisons, logic, small integer literals.
C_OPS = ((" + ", " - "), (" - ", " + "), (" * ", " / "), (" / ", " * "), (" < ", " <= "), (" <= ", " < "),
         (" > ", " >= "), (" >= ", " > "), (" == ", " != "), (" != ", " == "), (" && ", " || "), (" || ", " && "))
C_NUMBER = re.compile(r"(?<![\w.])([0-9]+)(?![\w.])")


def _template_code_mask(text: str) -> list[bool]:
    """True for characters that are C code (not a jinja tag, expression or comment, and not a C comment)."""
    mask = [True] * len(text)
    for pat in (r"\{\{.*?\}\}", r"\{%.*?%\}", r"\{#.*?#\}", r"/\*.*?\*/", r"//[^\n]*", r'"(?:\\.|[^"\\])*"',
                r"^\s*#[^\n]*"):
        for m in re.finditer(pat, text, re.DOTALL | re.MULTILINE):
            for i in range(m.start(), m.end()):
                mask[i] = False
    return mask


def template_mutants(rel: str, text: str) -> list[Mutant]:
    mask = _template_code_mask(text)
    starts = [0]
    for i, ch in enumerate(text):
        if ch == "\n":
            starts.append(i + 1)

    def pos(i):
        import bisect
        ln = bisect.bisect_right(starts, i) - 1
        return ln + 1, i - starts[ln]

    out: dict[tuple, Mutant] = {}
    for old, new in C_OPS:
        for m in re.finditer(re.escape(old), text):
            i = m.start()
            if all(mask[i:m.end()]) and "\n" not in old:
                line, col = pos(i)
                key = (line, col)
                out.setdefault(key, Mutant(f"{rel}:{line}:{col}:{old.strip()}->{new.strip()}", rel, line, col, old, new,
                                           "template"))
    for m in C_NUMBER.finditer(text):
        i = m.start(1)
        if mask[i] and int(m.group(1)) < 100:
            line, col = pos(i)
            new = str(int(m.group(1)) + 1)
            out.setdefault((line, col), Mutant(f"{rel}:{line}:{col}:{m.group(1)}->{new}", rel, line, col, m.group(1), new,
                                               "template"))
    return sorted(out.values(), key=lambda m: (m.line, m.col))


def handwritten_mutants() -> list[Mutant]:
    out = []
    for rel, old, new, name in HANDWRITTEN:
        p = REPO / rel
        text = p.read_text() if p.is_file() else ""
        for n, line in enumerate(text.splitlines(keepends=True), 1):
            col = line.find(old)
            if col >= 0:
                out.append(Mutant(f"{rel}:{n}:{col}:{name}", rel, n, col, old, new, "python"))
                break
        else:
            print(f"mutate: hand-written mutant {name!r} no longer matches {rel}; update HANDWRITTEN", file=sys.stderr)
    return out


def mutable_files() -> list[str]:
    return sorted({str(p.relative_to(REPO)) for g in MUTABLE for p in REPO.glob(g)
                   if p.is_file() and p.name != "__init__.py"})


def all_mutants() -> list[Mutant]:
    out = []
    for rel in mutable_files():
        text = (REPO / rel).read_text()
        out += template_mutants(rel, text) if rel.endswith(".j2") else python_mutants(rel, text)
    return handwritten_mutants() + out


# --------------------------------------------------------------------------- running


def _tracked_files() -> list[str]:
    run = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True, check=True)
    return [f for f in run.stdout.split("\0") if f]


class Workspace:
    """A copy of the tree in which mutants are applied one at a time (and undone)."""

    def __init__(self, root: Path):
        self.root = root
        for rel in _tracked_files():
            src, dst = REPO / rel, root / rel
            if src.is_file():
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst)
        # The templates are the package tpmgen._templates (pyproject's package-dir): the same
        # layout in the copy, so that the copy renders its own templates.
        (root / "tpmgen" / "_templates").symlink_to(root / "templates", target_is_directory=True)
        self.env = dict(os.environ, PYTHONPATH=str(root), TPMGEN_CACHE_DIR=str(root / ".cache"),
                        OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg", PYTHONHASHSEED="0",
                        TPMGEN_ORACLE_EXAMPLES="40")
        self.env.pop("TPMGEN_NO_SKIP", None)
        # The printed formulas (the symbolic layer's, which template mutants leave alone), kept
        # per package digest across campaigns: rendering them is the first mutant's main cost.
        package = hashlib.sha256()
        for rel in sorted(r for r in _tracked_files() if r.startswith("tpmgen/")):
            package.update(rel.encode())
            package.update((REPO / rel).read_bytes())
        self._spec_cache = REPO / "build" / "mutation" / f"spec-{package.hexdigest()[:16]}.pickle"
        self._spec_cache.parent.mkdir(parents=True, exist_ok=True)
        self.firmware_map = None      # scripts/mutate_firmware.py's per-test gcov map, for template mutants
        self.firmware_granularity = "test"      # select tests ("test") or whole modules ("module")
        self.firmware_tests = ()      # --firmware-tests: these modules for every template mutant, no map
        check = self.python("-c", "import tpmgen, tpmgen._templates as t; print(tpmgen.__file__); print(t.__file__)")
        if check.returncode != 0 or str(root) not in check.stdout.split("\n")[0] or str(root) not in check.stdout.split("\n")[1]:
            raise SystemExit(f"mutate: the copy does not import its own tpmgen: {check.stdout} {check.stderr}")

    def python(self, *args, timeout=None) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, *args], cwd=self.root, env=self.env, capture_output=True, text=True,
                              timeout=timeout)

    timeout_s = 900.0   # one test run of one mutant; longer counts as killed ("timeout")

    def pytest(self, paths, deselect=(), timeout=None) -> subprocess.CompletedProcess:
        timeout = timeout or self.timeout_s
        args = ["-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", *paths]
        for d in deselect:
            args += ["--deselect", d]
        return self.python(*args, timeout=timeout)

    def regenerate(self, templates_only: bool) -> subprocess.CompletedProcess:
        """generated_c/ of the copy from its (mutated) sources. With templates_only the printed
        formulas come from the campaign's cache (templates cannot change them)."""
        code = RENDER_SNIPPET.format(cache=str(self._spec_cache), use_cache=templates_only)
        return self.python("-c", code, timeout=1800)


RENDER_SNIPPET = """
import pickle, os, pathlib
from tpmgen.config import load_rig
from tpmgen.codegen import render
rig = load_rig()
cache = pathlib.Path({cache!r})
if {use_cache}:
    if cache.exists():
        specs = pickle.loads(cache.read_bytes())
    else:
        specs = {{p: render.build_spec(rig, p) for p in ("double", "float")}}
        part = cache.with_suffix(".%d.part" % os.getpid())
        part.write_bytes(pickle.dumps(specs))
        os.replace(part, cache)     # whole, for a campaign running beside this one
    render.build_spec = lambda rig, precision: specs[precision]
render.generate(rig, pathlib.Path("generated_c"), "both")
"""


def _tail(proc: subprocess.CompletedProcess, n=6) -> str:
    text = (proc.stdout or "") + (proc.stderr or "")
    keep = [ln for ln in text.splitlines() if ln.startswith(("FAILED", "ERROR", "E "))]
    return "\n".join((keep or text.splitlines())[-n:])


def run_mutant(ws: Workspace, m: Mutant) -> dict:
    path = ws.root / m.path
    original = path.read_text()
    t0 = time.time()
    import resource
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        path.write_text(m.apply(original))
        status, by = _outcome(ws, m)
    except subprocess.TimeoutExpired:       # wall time on a shared machine: no verdict
        status, by = "undecided", "wall-time timeout"
    finally:
        path.write_text(original)
        # generated_c/ back to the committed one when this mutant regenerated it
        committed, gen_dir = REPO / "generated_c", ws.root / "generated_c"
        if _tree_digest(gen_dir) != _tree_digest(committed):
            shutil.rmtree(gen_dir)
            shutil.copytree(committed, gen_dir)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)     # rendering, builds and tests: the child processes
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"id": m.id, "kind": m.kind, "old": m.old, "new": m.new, "status": status, "by": by,
            "seconds": round(time.time() - t0, 1), "cpu_s": round(cpu, 1)}


def _outcome(ws: Workspace, m: Mutant) -> tuple[str, str]:
    """A template mutant: re-render generated_c/ (the printed formulas from the campaign's
    cache), then the firmware tests: with --select coverage those of the gcov map
    (scripts/mutate_firmware.py) that execute a changed line of the generated C, fastest
    first, until one fails; with --select lists FIRMWARE_TESTS. Python mutants go to
    run_python_mutants."""
    gen = ws.regenerate(templates_only=True)
    if gen.returncode != 0:
        return "broken", "generate: " + _tail(gen, 3)
    if _tree_digest(ws.root / "generated_c") == _committed_digest():
        return "survived", "not rendered: the default rig's generated C is unchanged"
    if ws.firmware_map is None:
        proc = ws.pytest(ws.firmware_tests or FIRMWARE_TESTS, FIRMWARE_DESELECT)
        if proc.returncode != 0:
            return ("broken" if "compiling" in (proc.stdout or "") and "failed" in (proc.stdout or "") else "killed"), \
                _tail(proc)
        return "survived", ""
    import mutate_firmware as mf
    changed = mf.changed_lines(REPO / "generated_c", ws.root / "generated_c")
    if ws.firmware_granularity == "test":
        # the tests that executed a changed line, by node id (those failing unmutated left out)
        tests, how = mf.select_tests(ws.firmware_map, changed)
        modules = sorted({t.split("::")[0] for t in tests})
        deselect = FIRMWARE_DESELECT
        what = f"{len(tests)} firmware tests of {len(modules)} modules"
    else:
        modules_map = mf.module_map(ws.firmware_map)
        tests, how = mf.select(modules_map, changed)
        modules = tests
        deselect = (*FIRMWARE_DESELECT, *[n for t in tests for n in modules_map[t]["failed"]])
        what = f"{len(tests)} firmware modules"
    if not tests:
        return "survived", "no firmware test of the pool executes the changed files"
    # One pytest run of the selected tests in their order (fastest first), -x: the first
    # failure decides, as one run per module did, without an interpreter, its imports and the
    # firmware's binding per module.
    proc = ws.pytest(tests, deselect, timeout=ws.timeout_s * len(modules))
    out = (proc.stdout or "") + (proc.stderr or "")
    if proc.returncode != 0:
        if "ToolchainError" in out or ("compiling " in out and " failed" in out):
            return "broken", "the generated C does not compile: " + _tail(proc, 3)
        return "killed", _tail(proc)
    return "survived", f"{what} ({how}): " + " ".join(Path(t).name for t in modules)


# The Python-only tests of a module's own feature, run after ORACLE_TESTS on its mutants.
EXTRA_TESTS = {
    "compensator": ("tests/test_compensator.py",),
    "controller": ("tests/test_controller_reference.py", "tests/test_smooth_law.py"),
    "supervisor": ("tests/test_controller_reference.py",),
    "twin": ("tests/test_twin_spool.py", "tests/test_twin_leakage.py", "tests/test_twin_latency.py",
             "tests/test_twin_sensors.py"),
    "coupling": ("tests/test_twin_coupling.py",),
    "sensors": ("tests/test_twin_sensors.py",),
    "plant": ("tests/test_twin_spool.py", "tests/test_twin_leakage.py"),
}


def _tests_for(rel: str) -> list[str]:
    """ORACLE_TESTS, those that name the mutated module (its file stem) first, then the
    module's own tests (EXTRA_TESTS)."""
    stem = Path(rel).stem
    names = lambda t: stem in (REPO / t).read_text()   # noqa: E731
    first = sorted(ORACLE_TESTS, key=lambda t: (not names(t), ORACLE_TESTS.index(t)))
    return first + [t for t in EXTRA_TESTS.get(stem, ()) if t not in first]


def _map_cache_path(ws: Workspace) -> Path:
    """Where the baseline's line map is kept (build/, not tracked), named by the digest of
    what it depends on: the mutable files, the tests, the package."""
    h = hashlib.sha256()
    for pattern in ("tpmgen/**/*.py", "tests/**/*.py", "conftest.py", "scripts/mutate_worker.py"):
        for p in sorted(ws.root.glob(pattern)):
            h.update(str(p.relative_to(ws.root)).encode())
            h.update(p.read_bytes())
    h.update(json.dumps([PYTHON_TESTS, PYTHON_DESELECT]).encode())
    return REPO / "build" / "mutation" / f"linemap-{h.hexdigest()[:16]}.json"


_COMMITTED: list[str] = []


def _coverage_cache_path(ws: Workspace) -> Path:
    """The coverage map's cache (build/, not tracked), named by the digest of what every test
    module's run depends on: the package, the conftests and test helpers (not the test
    modules: each entry carries its own module's digest), the worker, the deselected tests."""
    h = hashlib.sha256()
    for pattern in ("tpmgen/**/*.py", "tests/**/*.py", "conftest.py", "scripts/mutate_worker.py", "pyproject.toml"):
        for p in sorted(ws.root.glob(pattern)):
            if p.name.startswith("test_"):
                continue
            h.update(str(p.relative_to(ws.root)).encode())
            h.update(p.read_bytes())
    h.update(json.dumps(PYTHON_DESELECT).encode())
    return REPO / "build" / "mutation" / f"covmap-{h.hexdigest()[:16]}.json"


def _committed_digest() -> str:
    if not _COMMITTED:
        _COMMITTED.append(_tree_digest(REPO / "generated_c"))
    return _COMMITTED[0]


def run_python_mutants(ws: Workspace, mutants: list[Mutant], args, started: float, record) -> None:
    """The Python mutants in one worker process (scripts/mutate_worker.py): the independent
    tests' dependencies imported once, a baseline run that maps test modules to the lines
    they execute, then one forked child per mutant (``--jobs`` side by side)."""
    coverage = args.select == "coverage" and not args.map and not args.tests
    job = {
        "mutable_files": [f for f in mutable_files() if f.endswith(".py")],
        "tests": list(args.tests or (PYTHON_TESTS if args.map else ORACLE_TESTS)), "deselect": list(PYTHON_DESELECT),
        "jobs": args.jobs, "map": bool(args.map and not args.tests), "map_cache": str(_map_cache_path(ws)),
        "control": "kills", "timeout_cpu_s": 400.0,
        "timeout_factor": 3.0, "timeout_floor_s": 60.0,
        "mutants": [],
    }
    if coverage:
        job.update(select="coverage", pool=selection_pool(args.leave_out), cov_cache=str(_coverage_cache_path(ws)),
                   map=False)
    for m in mutants:
        text = (ws.root / m.path).read_text()
        entry = {"id": m.id, "path": m.path, "line": m.line, "source": m.apply(text)}
        if not args.map and not args.tests and not coverage:
            entry["tests"] = _tests_for(m.path)
        job["mutants"].append(entry)
    job_path, out_path = ws.root / ".mutate-job.json", ws.root / ".mutate-results.jsonl"
    job_path.write_text(json.dumps(job))
    out_path.write_text("")
    by_id = {m.id: m for m in mutants}
    log = open(ws.root / ".mutate-worker.log", "w")
    proc = subprocess.Popen([sys.executable, str(REPO / "scripts" / "mutate_worker.py"), str(job_path), str(out_path)],
                            cwd=ws.root, env=ws.env, stdout=log, stderr=subprocess.STDOUT)
    seen = 0
    try:
        while True:
            alive = proc.poll() is None
            lines = out_path.read_text().splitlines()
            for line in lines[seen:]:
                if not line.endswith("}"):
                    break
                seen += 1
                r = json.loads(line)
                if r.get("baseline"):
                    print(f"mutate: baseline of the independent tests: {r}"[:400], flush=True)
                    if r["exit"] != 0 and "control" not in r:
                        raise SystemExit(f"mutate: the independent tests fail unmutated: {r['failed'][:5]}")
                    if r.get("test_exit") not in (None, 0, 1):
                        print(f"mutate: WARNING: pool module {r.get('coverage')} ended with pytest exit "
                              f"{r['test_exit']} (not a test result): no mutant will run it", flush=True)
                    continue
                m = by_id[r["id"]]
                r = {"id": m.id, "kind": m.kind, "old": m.old, "new": m.new, "status": r["status"], "by": r["by"],
                     "seconds": r["seconds"], **{k: r[k] for k in ("cpu_s", "note") if k in r}}
                record(r)
            if not alive:
                break
            if args.budget_s and time.time() - started > args.budget_s:
                print(f"mutate: budget of {args.budget_s:.0f} s spent", file=sys.stderr)
                break
            time.sleep(0.5)
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()
    if proc.returncode not in (0, None, -15) and seen == 0:
        raise SystemExit("mutate: the worker failed: " + (ws.root / ".mutate-worker.log").read_text()[-3000:])


def _module(rel: str) -> str:
    return rel[:-3].replace("/", ".")


def _tree_digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _status(r: dict) -> str:
    """A result's class: killed, broken, survived, equivalent (a survivor EQUIVALENT
    explains), or undecided (a template mutant's test run that hit its wall-time timeout:
    the shared machine's load, not a verdict; records before the class counted it killed)."""
    if r["status"] == "survived" and r["id"] in EQUIVALENT:
        return "equivalent"
    if r["kind"] == "template" and (r["status"] == "undecided" or r.get("by") == "timeout"):
        return "undecided"
    return r["status"]


STATUSES = ("mutants", "killed", "broken", "survived", "equivalent", "undecided")


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float] | None:
    """The 95 % Wilson score interval of a binomial proportion k / n (None for n = 0)."""
    if n <= 0:
        return None
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5
    # at k = 0 (k = n) the bound is 0 (1) exactly; the subtraction leaves a rounding residue
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def stratified_order(mutants: list, counts: dict[str, int], seed: int) -> list:
    """A seeded stratified sample: each package's mutants shuffled with Random(seed, package)
    and the first ``counts[package]`` taken, so a larger count extends a smaller one (a
    resumed campaign grows the same sample). The Python strata interleaved in proportion (the
    k-th of n at (k + 1/2) / n), so a campaign stopped early has run a stratified prefix; the
    templates' after them (one worker runs the Python mutants, then the firmware runs)."""
    keyed = []
    for package in sorted(counts):
        members = [m for m in mutants if package_of(m.id) == package]
        random.Random(f"{seed}:{package}").shuffle(members)
        members = members[:counts[package]]
        keyed += [((package == "templates", (k + 0.5) / len(members), package), m) for k, m in enumerate(members)]
    return [m for _, m in sorted(keyed, key=lambda km: km[0])]


def summarise(results: list[dict]) -> dict:
    """Per package: the counts and the score (killed + broken) / (mutants - equivalent -
    undecided)."""
    by_package: dict[str, dict] = {}
    for r in results:
        s = by_package.setdefault(package_of(r["id"]), dict.fromkeys(STATUSES, 0))
        s["mutants"] += 1
        s[_status(r)] += 1
    total = {k: sum(s[k] for s in by_package.values()) for k in STATUSES}
    for s in (*by_package.values(), total):
        relevant = s["mutants"] - s["equivalent"] - s["undecided"]
        s["score"] = round((s["killed"] + s["broken"]) / relevant, 4) if relevant else None
        ci = wilson_interval(s["killed"] + s["broken"], relevant)
        s["wilson95"] = [round(ci[0], 4), round(ci[1], 4)] if ci else None
    return {"packages": by_package, "total": total}


def package_of(mutant_id: str) -> str:
    path = mutant_id.split(":")[0]
    if path.startswith("templates/"):
        return "templates"
    if path.startswith("tpmgen/symbolic/"):
        return "symbolic"
    return "model"


def _write_record(args, results: list[dict]) -> None:
    args.record.parent.mkdir(parents=True, exist_ok=True)
    args.record.write_text(json.dumps({"command": " ".join(sys.argv), "seed": args.seed, "summary": summarise(results),
                                       "results": results}, indent=1) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Mutation testing of symbolic/, the model blocks and templates/.")
    ap.add_argument("--list", action="store_true", help="print every mutant id and exit")
    ap.add_argument("--sample", type=int, default=0, metavar="N", help="run N mutants drawn with --seed (0: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", action="append", default=[], metavar="ID", help="run this mutant (repeatable)")
    ap.add_argument("--kind", choices=("python", "template"), help="only mutants of this kind")
    ap.add_argument("--handwritten", action="store_true", help="only the hand-written mutants (HANDWRITTEN)")
    ap.add_argument("--path", action="append", default=[], help="only mutants of files whose path contains this")
    ap.add_argument("--budget-s", type=float, default=0.0, help="stop starting mutants after this many seconds")
    ap.add_argument("--record", type=Path, help="write the results here (JSON)")
    ap.add_argument("--timeout-s", type=float, default=900.0, help="per test run of a template mutant (longer: killed)")
    ap.add_argument("--jobs", type=int, default=1, help="Python mutants run side by side (forked children)")
    ap.add_argument("--map", action="store_true",
                    help="Python mutants: a baseline run of PYTHON_TESTS maps each line to the test modules that execute "
                         "it (a traced run, slow on a loaded machine; cached in build/mutation/)")
    ap.add_argument("--select", choices=("coverage", "lists"), default="coverage",
                    help="Python mutants: coverage (default) runs the pool's test modules that execute the mutated "
                         "statement (coverage.py, computed once per tree and cached in build/mutation/), fastest first; "
                         "lists runs ORACLE_TESTS and the module's EXTRA_TESTS")
    ap.add_argument("--leave-out", action="append", default=[], metavar="PATH",
                    help="--select coverage: leave this test module out of the pool (repeatable)")
    ap.add_argument("--firmware-pool", action="append", default=[], metavar="PATH",
                    help="--select coverage, template mutants: the firmware test modules of the gcov map (repeatable; "
                         "default scripts/mutate_firmware.py's FIRMWARE_POOL)")
    ap.add_argument("--firmware-tests", action="append", default=[], metavar="PATH",
                    help="template mutants: run these firmware test modules on every mutant, in this order (no gcov "
                         "map; for tests that build rigs of their own, which the default library's map cannot see)")
    ap.add_argument("--firmware-map-timeout-s", type=float, default=1800.0,
                    help="wall-time bound of one module's run for the per-test gcov map (the tests it finished are kept)")
    ap.add_argument("--firmware-select", choices=("test", "module"), default="test",
                    help="--select coverage, template mutants: run the tests (default) or the whole modules of the "
                         "per-test gcov map that executed a changed line")
    ap.add_argument("--tests", action="append", default=[], metavar="PATH",
                    help="run these tests on every Python mutant, in this order (no baseline, no line map)")
    ap.add_argument("--stratify", action="append", default=[], metavar="PACKAGE:N",
                    help="a stratified sample drawn with --seed: N mutants of PACKAGE (symbolic, model, templates; "
                         "repeatable); a larger N extends the sample of a smaller one")
    ap.add_argument("--shuffle", action="store_true", help="run the mutants in an order drawn with --seed")
    ap.add_argument("--reverse", action="store_true", help="run the (shuffled) list from its end")
    ap.add_argument("--resume", type=Path, metavar="RECORD", help="keep this record's results, run only the rest")
    args = ap.parse_args(argv)
    # SIGTERM as an exit, so that the worker and the temporary copy are cleaned up
    import signal
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))

    mutants = handwritten_mutants() if args.handwritten else all_mutants()
    if args.kind:
        mutants = [m for m in mutants if m.kind == args.kind]
    if args.path:
        mutants = [m for m in mutants if any(p in m.path for p in args.path)]
    if args.list:
        for m in mutants:
            print(m.id)
        print(f"{len(mutants)} mutants", file=sys.stderr)
        return 0
    if args.only:
        known = {m.id: m for m in mutants}
        missing = [i for i in args.only if i not in known]
        if missing:
            print(f"mutate: --only: no mutant {missing[0]!r} (see --list)", file=sys.stderr)
            return 2
        mutants = [known[i] for i in args.only]
    elif args.stratify:
        counts = {}
        for entry in args.stratify:
            package, _, n = entry.partition(":")
            if package not in ("symbolic", "model", "templates") or not n.isdigit():
                print(f"mutate: --stratify: got {entry!r}; expected PACKAGE:N with PACKAGE symbolic, model or templates",
                      file=sys.stderr)
                return 2
            counts[package] = int(n)
        mutants = stratified_order(mutants, counts, args.seed)
    elif args.sample:
        mutants = random.Random(args.seed).sample(mutants, min(args.sample, len(mutants)))
    elif args.shuffle:          # any prefix of the campaign is then a uniform sample of it
        random.Random(args.seed).shuffle(mutants)
    if args.reverse:            # a second runner from the other end: disjoint, still uniform
        mutants.reverse()
    started = time.time()
    results: list[dict] = []
    if args.resume and args.resume.is_file():
        results = json.loads(args.resume.read_text())["results"]
        done = {r["id"] for r in results}
        print(f"mutate: {len(done)} mutants already in {args.resume}", file=sys.stderr)
        mutants = [m for m in mutants if m.id not in done]
    python_mutants_, template_mutants_ = [m for m in mutants if m.kind == "python"], \
        [m for m in mutants if m.kind == "template"]
    with tempfile.TemporaryDirectory(prefix="tpmgen-mutate-") as tmp:
        ws = Workspace(Path(tmp) / "tree")
        ws.timeout_s = args.timeout_s
        counter = [0]

        def record(r):
            results.append(r)
            counter[0] += 1
            if args.record:      # after every mutant, so that a stopped campaign keeps its results
                _write_record(args, results)
            print(f"[{counter[0]}/{len(mutants)}] {r['status']:9s} {r['seconds']:7.1f} s  {r['id']}  {r.get('by', '')[:120]}",
                  flush=True)

        if python_mutants_:
            run_python_mutants(ws, python_mutants_, args, started, record)
        ws.firmware_tests = tuple(args.firmware_tests)
        if template_mutants_ and args.select == "coverage" and not args.firmware_tests:
            sys.path.insert(0, str(REPO / "scripts"))
            import mutate_firmware as mf
            ws.firmware_map = mf.per_test_map(ws, REPO, FIRMWARE_DESELECT, timeout_s=args.firmware_map_timeout_s,
                                              log=lambda msg: print(msg, flush=True),
                                              pool=tuple(args.firmware_pool) or mf.FIRMWARE_POOL)
            ws.firmware_granularity = args.firmware_select
        for m in template_mutants_:
            if args.budget_s and time.time() - started > args.budget_s:
                print(f"mutate: budget of {args.budget_s:.0f} s spent after {counter[0]} of {len(mutants)} mutants",
                      file=sys.stderr)
                break
            record(run_mutant(ws, m))
    summary = summarise(results)
    survivors = [r for r in results if _status(r) in ("survived", "equivalent")]
    for r in survivors:
        note = EQUIVALENT.get(r["id"])
        print(f"survived: {r['id']}" + (f"  (equivalent: {note})" if note else "  (NOT EXPLAINED)"))
    t = summary["total"]
    print(f"{t['mutants']} mutants: {t['killed']} killed, {t['broken']} broken, {t['survived']} survived, "
          f"{t['equivalent']} equivalent, {t['undecided']} undecided; score {t['score']}  ({time.time() - started:.0f} s)")
    for pkg, s in sorted(summary["packages"].items()):
        print(f"  {pkg}: {s}")
    if args.record:
        _write_record(args, results)
    unexplained = [r for r in survivors if r["id"] not in EQUIVALENT]
    return 1 if unexplained else 0


if __name__ == "__main__":
    sys.exit(main())
