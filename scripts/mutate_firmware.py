"""Which firmware tests a template mutant runs: a gcov map of the default rig's host firmware.

Once per tree, the committed generated_c/ (double and float) is compiled with gcov's
instrumentation (-O0 --coverage, one object per source so the .gcno/.gcda names are fixed)
and put into the copy's host build cache under the key the normal build of the same sources
has, so that Firmware.load binds it unchanged. Each module of FIRMWARE_POOL then runs once
unmutated; gcov gives, per module, the lines of each generated C file it executed, and its
wall and CPU seconds. The instrumented libraries are removed afterwards (mutants and every
later run use the normal -O2 build).

A template mutant re-renders generated_c/; the lines of the committed files that its
rendering changed (difflib) select the modules that executed one of them, fastest first. A
change on no executed line (a declaration, a macro, an array size, a header) selects every
module that executed a line of that file (of any file for a header).

Cached in build/mutation/fwcov-<digest>.json, named by the digest of generated_c/, the
firmware tests, the package, this script and the compiler.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

# Host firmware tests of the default rig's library (ctypes): the candidates. Left out: the
# emulated targets (qemu), the FMU export, CMake, the fuzzers and the static checks, which
# build their own trees, and the Gaussian membership's and the compensator's firmware tests,
# which build rigs of their own: the default library's gcov map sees none of their lines
# (measured: test_gaussian_membership.py 0 lines in 31 s of CPU), so they were never selected.
FIRMWARE_POOL = (
    "firmware_tests/test_equivalence_model.py",
    "firmware_tests/test_equivalence_controller.py",
    "firmware_tests/test_trajectory_c.py",
    "firmware_tests/test_command.py",
    "firmware_tests/test_command_v2.py",
    "firmware_tests/test_stop_ramp.py",
    "firmware_tests/test_struct_layout.py",
    "firmware_tests/test_supervisor_flow.py",
    "firmware_tests/test_twin_plant.py",
    "firmware_tests/test_twin_coupled_plant.py",
    "firmware_tests/test_twin_float_plant.py",
    "firmware_tests/test_twin_friction_plant.py",
    "firmware_tests/test_twin_sensors_plant.py",
    "firmware_tests/test_pressure_guard_boundary.py",
    "firmware_tests/test_output_bounds.py",
    # last: under gcov at -O0 its run is the longest (it did not finish in 25 minutes of a
    # loaded machine); the tests it finishes before the map's timeout are kept and selected
    "firmware_tests/test_supervisor.py",
)
PRECISIONS = ("double", "float")


def _cc() -> str:
    return os.environ.get("CC", "gcc")


def map_cache_path(root: Path, repo: Path, pool=FIRMWARE_POOL) -> Path:
    """build/mutation/fwtests-<digest>.json: the digest of the compiler, this script and the
    plugin, generated_c/, the firmware tests, the package and the pool."""
    from tpmgen.hostbuild import compiler_identity

    h = hashlib.sha256(compiler_identity(_cc()).encode())
    h.update(Path(__file__).read_bytes())
    h.update(PLUGIN.read_bytes())
    for pattern in ("generated_c/double/*", "generated_c/float/*", "firmware_tests/*.py", "tpmgen/**/*.py"):
        for p in sorted(root.glob(pattern)):
            if p.is_file():
                h.update(str(p.relative_to(root)).encode())
                h.update(p.read_bytes())
    h.update(json.dumps(list(pool)).encode())
    return repo / "build" / "mutation" / f"fwtests-{h.hexdigest()[:16]}.json"


PLUGIN = Path(__file__).with_name("mutate_gcov_plugin.py")
# Linked into the instrumented library (not instrumented itself): the plugin calls it after
# every test. __gcov_dump writes the counters, __gcov_reset zeroes them and re-arms the dump.
FLUSH_C = """extern void __gcov_dump(void);
extern void __gcov_reset(void);
void tpm__gcov_flush(void);
void tpm__gcov_flush(void) { __gcov_dump(); __gcov_reset(); }
"""


def _build_instrumented(root: Path, cache_dir: Path) -> tuple[dict[str, tuple[Path, Path]], list[Path]]:
    """The committed sources of each precision compiled with --coverage into root/.fwcov/P,
    with the flush entry point, the library placed where compile_shared looks for the normal
    build of those sources. precision -> (library, objdir)."""
    from tpmgen.codegen.target_table import STRICT_FLAGS
    from tpmgen.hostbuild import HOST_FLAGS, content_key, sources

    built, placed = {}, []
    for precision in PRECISIONS:
        src = root / "generated_c" / precision
        objdir = root / ".fwcov" / precision
        shutil.rmtree(objdir, ignore_errors=True)
        objdir.mkdir(parents=True)
        for c in sources(src):
            subprocess.run([_cc(), *STRICT_FLAGS, "-O0", "-fPIC", "--coverage", "-I", str(src), "-c", str(c),
                            "-o", str(objdir / (c.stem + ".o"))], check=True, capture_output=True, text=True)
        flush = root / ".fwcov" / "gcov_flush.c"
        flush.write_text(FLUSH_C)
        subprocess.run([_cc(), "-O0", "-fPIC", "-c", str(flush), "-o", str(objdir / "gcov_flush.o")], check=True,
                       capture_output=True, text=True)
        key = content_key(src, _cc(), (*STRICT_FLAGS, *HOST_FLAGS))
        dest = cache_dir / "host" / key
        dest.mkdir(parents=True, exist_ok=True)
        lib = dest / f"libtpm_{precision}.so"
        subprocess.run([_cc(), "-shared", "--coverage", "-o", str(lib), *map(str, sorted(objdir.glob("*.o"))), "-lm"],
                       check=True, capture_output=True, text=True)
        built[precision] = (lib, objdir)
        placed.append(dest)
    return built, placed


def _failed_nodes(text: str) -> list[str]:
    return [ln.split()[1] for ln in text.splitlines() if ln.startswith(("FAILED ", "ERROR ")) and len(ln.split()) > 1]


def per_test_map(ws, repo: Path, deselect=(), timeout_s: float = 1800.0, log=print, pool=FIRMWARE_POOL) -> dict:
    """module -> {wall_s, cpu_s, exit, tests: [{node, cpu_s, wall_s, outcome, lines: {precision: {file:
    [line, ...]}}}, ...]}: each module of the pool run once unmutated on the instrumented build,
    the counters written and zeroed after every test (scripts/mutate_gcov_plugin.py)."""
    cache = map_cache_path(ws.root, repo, pool)
    out: dict[str, dict] = {}
    if cache.is_file():      # written after every module: a stopped map run continues
        out = json.loads(cache.read_text())["modules"]
        log(f"mutate: per-test firmware map from {cache.relative_to(repo)}: {len(out)} of {len(pool)} modules")
    missing = [t for t in pool if not (ws.root / t).is_file()]
    if missing:     # the copy holds the tracked files only
        raise SystemExit(f"mutate: --firmware-pool: {missing[0]} is not a tracked test module of the tree")
    todo = [t for t in pool if t not in out]
    if not todo:
        return out
    built, placed = _build_instrumented(ws.root, Path(ws.env["TPMGEN_CACHE_DIR"]))
    cache.parent.mkdir(parents=True, exist_ok=True)
    jsonl = ws.root / ".fwcov" / "tests.jsonl"
    env = dict(ws.env, TPMGEN_GCOV_OUT=str(jsonl),
               TPMGEN_GCOV_LIBS=os.pathsep.join(f"{p}={lib}={objdir}" for p, (lib, objdir) in built.items()),
               PYTHONPATH=os.pathsep.join((ws.env["PYTHONPATH"], str(PLUGIN.parent))))
    try:
        for test in todo:
            for _, objdir in built.values():
                for gcda in objdir.glob("*.gcda"):
                    gcda.unlink()
            jsonl.write_text("")
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.time()
            try:
                proc = subprocess.run(
                    [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                     "-p", "mutate_gcov_plugin", "-rfE", test, *[a for d in deselect for a in ("--deselect", d)]],
                    cwd=ws.root, env=env, capture_output=True, text=True, timeout=timeout_s)
                rc, text = proc.returncode, (proc.stdout or "") + (proc.stderr or "")
            except subprocess.TimeoutExpired:
                rc, text = -1, ""
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            tests = [json.loads(ln) for ln in jsonl.read_text().splitlines() if ln.endswith("}")]
            failed = set(_failed_nodes(text)) | {t["node"] for t in tests if t["outcome"] == "failed"}
            for t in tests:
                if t["node"] in failed:
                    t["outcome"] = "failed"
            out[test] = {"wall_s": round(time.time() - t0, 1), "cpu_s": round(cpu, 1), "exit": rc,
                         "failed": sorted(failed), "tests": tests}
            nlines = sum(len(v) for t in tests for p in t["lines"].values() for v in p.values())
            log(f"mutate: per-test firmware map {test}: exit {rc}, {len(tests)} tests, {out[test]['cpu_s']} s CPU, "
                f"{out[test]['wall_s']} s wall, {nlines} test-lines, failed {sorted(failed)[:3]}")
            cache.write_text(json.dumps({"pool": list(pool), "modules": out}))
    finally:
        for dest in placed:
            shutil.rmtree(dest, ignore_errors=True)
    return out


def module_map(tests_map: dict) -> dict:
    """The per-module map of a per-test one (module -> {cpu_s, exit, failed, lines}: the union
    of its tests' lines), for select(): what a mutant ran before the per-test selection."""
    out = {}
    for module, entry in tests_map.items():
        lines: dict[str, dict[str, set[int]]] = {p: {} for p in PRECISIONS}
        for t in entry["tests"]:
            for p, files in t["lines"].items():
                for name, ls in files.items():
                    lines[p].setdefault(name, set()).update(ls)
        # a module stopped by its timeout (exit -1) is not selected, as before the per-test map
        out[module] = {"cpu_s": entry["cpu_s"], "exit": entry["exit"], "failed": entry["failed"],
                       "lines": {p: {n: sorted(v) for n, v in files.items()} for p, files in lines.items()}}
    return out


def coverage_map(ws, repo: Path, deselect=(), timeout_s: float = 1800.0, log=print, pool=FIRMWARE_POOL) -> dict:
    """module -> {cpu_s, exit, failed, lines: {precision: {file: [line, ...]}}}, from the per-test map."""
    return module_map(per_test_map(ws, repo, deselect, timeout_s, log, pool))


def changed_lines(committed: Path, mutated: Path) -> dict[tuple[str, str], set[int]]:
    """(precision, file) -> the committed file's lines that the mutated rendering changed."""
    out: dict[tuple[str, str], set[int]] = {}
    for precision in PRECISIONS:
        for path in sorted((committed / precision).glob("*.[ch]")):
            other = mutated / precision / path.name
            a = path.read_text().splitlines()
            b = other.read_text().splitlines() if other.is_file() else []
            if a == b:
                continue
            changed: set[int] = set()
            for tag, i1, i2, _, _ in difflib.SequenceMatcher(None, a, b, autojunk=False).get_opcodes():
                if tag != "equal":
                    changed.update(range(i1 + 1, max(i2, i1 + 1) + 1))
            out[(precision, path.name)] = changed
        for path in sorted((mutated / precision).glob("*.[ch]")):
            if not (committed / precision / path.name).is_file():
                out[(precision, path.name)] = set()
    return out


def select(fwmap: dict, changed: dict[tuple[str, str], set[int]]) -> tuple[list[str], str]:
    """The modules that executed a changed line, fastest first; else (no changed line is
    executed) those that executed a line of a changed file (any file for a header)."""
    def hits(entry, precision, name, lines=None):
        executed = entry["lines"].get(precision, {})
        if name.endswith(".h") and lines is None:
            return any(executed.values())
        got = executed.get(name, ())
        return bool(got) if lines is None else bool(lines.intersection(got))

    usable = {t: e for t, e in fwmap.items() if e["exit"] in (0, 1)}
    direct = [t for t, e in usable.items() if any(hits(e, p, n, ls) for (p, n), ls in changed.items())]
    how = "executed a changed line"
    if not direct:
        direct = [t for t, e in usable.items() if any(hits(e, p, n) for (p, n) in changed)]
        how = "no changed line is executed: the modules that execute the changed files"
    return sorted(direct, key=lambda t: fwmap[t]["cpu_s"]), how


def select_tests(tests_map: dict, changed: dict[tuple[str, str], set[int]]) -> tuple[list[str], str]:
    """The tests (node ids) that executed a changed line; else (no changed line is executed)
    those that executed a line of a changed file (any file for a header). A test that failed
    unmutated is left out. Ordered by module, the modules by the CPU of their selected tests,
    the tests of a module by their own CPU: fastest first, each module's fixtures set up once."""
    def hits(t, precision, name, lines=None):
        executed = t["lines"].get(precision, {})
        if name.endswith(".h") and lines is None:
            return any(executed.values())
        got = executed.get(name, ())
        return bool(got) if lines is None else bool(lines.intersection(got))

    def chosen(test_hits):
        by_module = {}
        for module, entry in tests_map.items():
            picked = [t for t in entry["tests"] if t["outcome"] == "passed" and test_hits(t)]
            if picked:
                by_module[module] = sorted(picked, key=lambda t: t["cpu_s"])
        order = sorted(by_module, key=lambda m: sum(t["cpu_s"] for t in by_module[m]))
        return [t["node"] for m in order for t in by_module[m]]

    direct = chosen(lambda t: any(hits(t, p, n, ls) for (p, n), ls in changed.items()))
    if direct:
        return direct, "executed a changed line"
    return chosen(lambda t: any(hits(t, p, n) for (p, n) in changed)), \
        "no changed line is executed: the tests that execute the changed files"
