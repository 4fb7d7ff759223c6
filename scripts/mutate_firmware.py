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
    "firmware_tests/test_supervisor.py",
    "firmware_tests/test_supervisor_flow.py",
    "firmware_tests/test_twin_plant.py",
    "firmware_tests/test_twin_coupled_plant.py",
    "firmware_tests/test_twin_float_plant.py",
    "firmware_tests/test_twin_friction_plant.py",
    "firmware_tests/test_twin_sensors_plant.py",
)
PRECISIONS = ("double", "float")


def _cc() -> str:
    return os.environ.get("CC", "gcc")


def map_cache_path(root: Path, repo: Path, pool=FIRMWARE_POOL) -> Path:
    from tpmgen.hostbuild import compiler_identity

    h = hashlib.sha256(compiler_identity(_cc()).encode())
    h.update(Path(__file__).read_bytes())
    for pattern in ("generated_c/double/*", "generated_c/float/*", "firmware_tests/*.py", "tpmgen/**/*.py"):
        for p in sorted(root.glob(pattern)):
            if p.is_file():
                h.update(str(p.relative_to(root)).encode())
                h.update(p.read_bytes())
    h.update(json.dumps(list(pool)).encode())
    return repo / "build" / "mutation" / f"fwcov-{h.hexdigest()[:16]}.json"


def _build_instrumented(root: Path, cache_dir: Path) -> tuple[dict[str, Path], list[Path]]:
    """The committed sources of each precision compiled with --coverage into root/.fwcov/P,
    the library placed where compile_shared looks for the normal build of those sources."""
    from tpmgen.codegen.target_table import STRICT_FLAGS
    from tpmgen.hostbuild import HOST_FLAGS, content_key, sources

    objdirs, placed = {}, []
    for precision in PRECISIONS:
        src = root / "generated_c" / precision
        objdir = root / ".fwcov" / precision
        shutil.rmtree(objdir, ignore_errors=True)
        objdir.mkdir(parents=True)
        for c in sources(src):
            subprocess.run([_cc(), *STRICT_FLAGS, "-O0", "-fPIC", "--coverage", "-I", str(src), "-c", str(c),
                            "-o", str(objdir / (c.stem + ".o"))], check=True, capture_output=True, text=True)
        lib = objdir / f"libtpm_{precision}.so"
        subprocess.run([_cc(), "-shared", "--coverage", "-o", str(lib), *map(str, sorted(objdir.glob("*.o"))), "-lm"],
                       check=True, capture_output=True, text=True)
        key = content_key(src, _cc(), (*STRICT_FLAGS, *HOST_FLAGS))
        dest = cache_dir / "host" / key
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copy2(lib, dest / lib.name)
        objdirs[precision] = objdir
        placed.append(dest)
    return objdirs, placed


def _executed_lines(objdir: Path) -> dict[str, list[int]]:
    """generated file name -> the lines gcov counted executed, from every .gcda of objdir."""
    out: dict[str, set[int]] = {}
    for gcda in sorted(objdir.glob("*.gcda")):
        proc = subprocess.run(["gcov", "-j", "-t", "-o", str(objdir), str(gcda)], cwd=objdir, capture_output=True,
                              text=True)
        if proc.returncode != 0 or not proc.stdout.strip():
            continue
        for f in json.loads(proc.stdout)["files"]:
            hit = {ln["line_number"] for ln in f["lines"] if ln["count"] > 0}
            if hit:     # a header's inline functions appear under every object that includes it
                out.setdefault(Path(f["file"]).name, set()).update(hit)
    return {name: sorted(lines) for name, lines in out.items()}


def _failed_nodes(text: str) -> list[str]:
    return [ln.split()[1] for ln in text.splitlines() if ln.startswith(("FAILED ", "ERROR ")) and len(ln.split()) > 1]


def coverage_map(ws, repo: Path, deselect=(), timeout_s: float = 1800.0, log=print, pool=FIRMWARE_POOL) -> dict:
    """module -> {wall_s, cpu_s, exit, failed, lines: {precision: {file: [line, ...]}}}."""
    cache = map_cache_path(ws.root, repo, pool)
    out: dict[str, dict] = {}
    if cache.is_file():      # written after every module: a stopped map run continues
        out = json.loads(cache.read_text())["tests"]
        log(f"mutate: firmware coverage map from {cache.relative_to(repo)}: {len(out)} of {len(pool)} modules")
    missing = [t for t in pool if not (ws.root / t).is_file()]
    if missing:     # the copy holds the tracked files only
        raise SystemExit(f"mutate: --firmware-pool: {missing[0]} is not a tracked test module of the tree")
    todo = [t for t in pool if t not in out]
    if not todo:
        return out
    cache_dir = Path(ws.env["TPMGEN_CACHE_DIR"])
    objdirs, placed = _build_instrumented(ws.root, cache_dir)
    cache.parent.mkdir(parents=True, exist_ok=True)
    try:
        for test in todo:
            for objdir in objdirs.values():
                for gcda in objdir.glob("*.gcda"):
                    gcda.unlink()
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.time()
            try:
                proc = ws.python("-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", "-rfE", test,
                                 *[a for d in deselect for a in ("--deselect", d)], timeout=timeout_s)
                rc, text = proc.returncode, (proc.stdout or "") + (proc.stderr or "")
            except subprocess.TimeoutExpired:
                rc, text = -1, ""
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            lines = {p: _executed_lines(d) for p, d in objdirs.items()}
            out[test] = {"wall_s": round(time.time() - t0, 1), "cpu_s": round(cpu, 1), "exit": rc,
                         "failed": _failed_nodes(text), "lines": lines}
            log(f"mutate: firmware baseline {test}: exit {rc}, {out[test]['cpu_s']} s CPU, {out[test]['wall_s']} s wall, "
                f"{sum(len(v) for p in lines.values() for v in p.values())} lines, failed {out[test]['failed'][:3]}")
            cache.write_text(json.dumps({"pool": list(pool), "tests": out}))
    finally:
        for dest in placed:
            shutil.rmtree(dest, ignore_errors=True)
    return out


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
