"""The in-process worker of scripts/mutate.py for the Python mutants (symbolic/, model/).

    python scripts/mutate_worker.py JOB.json RESULTS.jsonl     (cwd and PYTHONPATH: the copy)

A mutant of the symbolic layer or the model changes the reference and the C alike, so only
the independent tests (which need no C) can kill it: no regeneration, no firmware build.
This process imports the test dependencies once and runs the independent tests once with a
line tracer on the mutable files (the baseline: every test must pass, and the map of which
test module executes which line). Then, for each mutant, it forks a child that drops the
tree's modules (those the mutated file reaches; the config layer stays), imports the mutated
file from its text held in memory (nothing is written to the copy, so children run side by
side), and runs the test modules that execute the mutated statement, fastest first, until
one fails. A child whose CPU time (not wall time: the machine is shared) exceeds its timeout,
60 s + 3 times the CPU its test modules took in the baseline, is killed and the mutant
counted as killed ("timeout": a mutant that hangs a test).

A mutant whose statement no independent test executes is "survived" at once ("not
executed by any independent test").
"""

from __future__ import annotations

import ast
import functools
import gc
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path.cwd().resolve()


# --------------------------------------------------------------------------- which modules go


def _module_name(path: Path, root: Path = ROOT) -> str | None:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts) if parts else None


def _static_imports(path: Path, name: str) -> set[str]:
    """Module names a file imports anywhere (also inside functions), relative ones resolved;
    ``from a import b`` counts a.b too (b may be a submodule)."""
    out: set[str] = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[:len(parts) - node.level + 1]
                base = ".".join(p for p in (*parts, base) if p)
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


def kept_modules(mutable: set[str], root: Path = ROOT) -> set[str]:
    """The tree's modules that reach no mutable module through their imports (the config
    layer): they stay loaded in a child; every other module of the tree is imported anew."""
    graph: dict[str, set[str]] = {}
    for path in (root / "tpmgen").rglob("*.py"):
        name = _module_name(path, root)
        graph[name] = _static_imports(path, name)
    reaches: dict[str, bool] = {}

    def bad(n: str, stack=()) -> bool:
        if n in reaches:
            return reaches[n]
        if n in mutable:
            return True
        if n in stack:
            return False
        parents = [".".join(n.split(".")[:i]) for i in range(1, n.count(".") + 1)]
        deps = graph.get(n, set()) | set(parents)
        r = any(bad(d, (*stack, n)) for d in deps if d in graph or d in mutable)
        reaches[n] = r
        return r

    return {n for n in graph if not bad(n)}


class _MutatedSource(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports one module from a text held in memory (the mutant), never from its .pyc."""

    def __init__(self, name: str, path: Path, source: str):
        self.name, self.path, self.source = name, str(path), source

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.name:
            return None
        return importlib.util.spec_from_file_location(fullname, self.path, loader=self)

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        exec(compile(self.source, self.path, "exec"), module.__dict__)


def drop_tree_modules(keep: set[str]) -> None:
    """Forget every module loaded from the copy except ``keep`` (and the attributes that
    name them on kept packages), so that the next import reads the (mutated) files."""
    root = str(ROOT)
    gone = [n for n, m in list(sys.modules.items())
            if n not in keep and (getattr(m, "__file__", None) or "").startswith(root)]
    for n in gone:
        del sys.modules[n]
        parent, _, child = n.rpartition(".")
        if parent in sys.modules and hasattr(sys.modules[parent], child):
            try:
                delattr(sys.modules[parent], child)
            except AttributeError:
                pass


# --------------------------------------------------------------------------- the line map


def _clear_tree_caches() -> None:
    root = str(ROOT)
    for obj in gc.get_objects():
        if isinstance(obj, functools._lru_cache_wrapper):
            mod = sys.modules.get(getattr(obj, "__module__", "") or "")
            if mod is not None and (getattr(mod, "__file__", None) or "").startswith(root):
                obj.cache_clear()


class LineMap:
    """A pytest plugin: which test module executes which line of the mutable files, while
    collecting (module-level code) or running its tests; the tree's lru caches are cleared
    before each module so that what one module computes is not lent to the next."""

    def __init__(self, files: set[str]):
        self.files = files
        self.lines: dict[str, set[tuple[str, int]]] = {}
        self.durations: dict[str, float] = {}
        self.failed: list[str] = []
        self._current: str | None = None

    def _tracer(self, acc):
        files = self.files

        def local(frame, event, arg):
            if event == "line":
                acc.add((frame.f_code.co_filename, frame.f_lineno))
            return local

        def call(frame, event, arg):
            if frame.f_code.co_filename in files:
                acc.add((frame.f_code.co_filename, frame.f_lineno))
                return local
            return None
        return call

    def _trace(self, module: str):
        acc = self.lines.setdefault(module, set())
        sys.settrace(self._tracer(acc))

    import pytest as _pytest

    @_pytest.hookimpl(hookwrapper=True)
    def pytest_make_collect_report(self, collector):
        path = getattr(collector, "path", None)
        is_module = type(collector).__name__ == "Module"
        if is_module:
            _clear_tree_caches()
            self._trace(str(Path(path).relative_to(ROOT)))
        t0 = time.process_time()
        yield
        if is_module:
            sys.settrace(None)
            mod = str(Path(path).relative_to(ROOT))
            self.durations[mod] = self.durations.get(mod, 0.0) + time.process_time() - t0

    @_pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item, nextitem):
        mod = item.nodeid.split("::")[0]
        if mod != self._current:
            _clear_tree_caches()
            self._current = mod
        self._trace(mod)
        t0 = time.process_time()
        yield
        sys.settrace(None)
        self.durations[mod] = self.durations.get(mod, 0.0) + time.process_time() - t0

    def pytest_runtest_logreport(self, report):
        if report.failed:
            self.failed.append(report.nodeid)


class FirstFailure:
    """A pytest plugin: the first failing test and its last error line."""

    def __init__(self):
        self.by = ""

    def pytest_runtest_logreport(self, report):
        if report.failed and not self.by:
            text = str(report.longrepr or "")
            first = [ln for ln in text.splitlines() if ln.startswith("E ")][:1] or text.splitlines()[-1:]
            self.by = f"{report.nodeid}: {' '.join(first)[:300]}"

    def pytest_collectreport(self, report):
        if report.failed and not self.by:
            self.by = f"collect {report.nodeid}: {str(report.longrepr).splitlines()[-1][:300]}"


def _statement_lines(text: str) -> dict[int, range]:
    """For every line, the lines of the smallest statement that contains it."""
    out: dict[int, range] = {}
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.stmt) and not isinstance(node, (ast.FunctionDef, ast.ClassDef, ast.If, ast.For,
                                                                 ast.While, ast.With, ast.Try)):
            span = range(node.lineno, node.end_lineno + 1)
            for ln in span:
                if ln not in out or len(out[ln]) > len(span):
                    out[ln] = span
    return out


# --------------------------------------------------------------------------- the coverage map


class _NodeOutcomes:
    """A pytest plugin: the node ids that failed (or errored) in a run."""

    def __init__(self):
        self.failed: list[str] = []

    def pytest_runtest_logreport(self, report):
        if report.failed:
            self.failed.append(report.nodeid)

    def pytest_collectreport(self, report):
        if report.failed:
            self.failed.append(report.nodeid)


def _coverage_child(test: str, files: list[str], keep: set[str], deselect, out_path: str) -> None:
    """In a forked child: the unmutated tree imported anew (as a mutant's child does), one
    test module run under coverage.py's C tracer; which lines of the mutable files it
    executed, which of its nodes fail unmutated."""
    import coverage
    import pytest
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    drop_tree_modules(keep)
    cov = coverage.Coverage(data_file=None, include=files, branch=False, config_file=False)
    plugin = _NodeOutcomes()
    cov.start()
    rc = int(pytest.main(_pytest_args([test], deselect)[1:], plugins=[plugin]))     # no -x: every failure
    cov.stop()
    data = cov.get_data()
    lines = {str(Path(f).relative_to(ROOT)): sorted(data.lines(f) or ()) for f in data.measured_files()}
    Path(out_path).write_text(json.dumps({"exit": rc, "failed": plugin.failed, "lines": lines}))
    os._exit(0)


def _file_digest(rel: str) -> str:
    import hashlib
    return hashlib.sha256((ROOT / rel).read_bytes()).hexdigest()[:16]


def coverage_map(pool: list[str], files: list[str], keep: set[str], deselect, cache: Path | None, log) -> dict:
    """test module -> {cpu_s, exit, failed, lines}: computed once per tree (the cache under
    build/ is named by the digest of the package and the test helpers; an entry is reused
    while its test module's own digest matches, so a new test module costs only its own
    run), one forked child per module; the CPU seconds are the child's own (unmutated, with
    the tracer), the order in which a mutant's tests run."""
    saved: dict[str, dict] = {}
    if cache is not None and cache.is_file():
        saved = json.loads(cache.read_text()).get("tests", {})
    out: dict[str, dict] = {}
    tmp = tempfile.mkdtemp(prefix="mutate-cov-")
    for n, test in enumerate(pool):
        digest = _file_digest(test)
        if saved.get(test, {}).get("digest") == digest:
            out[test] = saved[test]
            continue
        path = os.path.join(tmp, f"{n}.json")
        pid = os.fork()
        if pid == 0:
            _coverage_child(test, files, keep, deselect, path)
        _, status, usage = os.wait4(pid, 0)
        try:
            r = json.loads(Path(path).read_text())
        except (OSError, ValueError):
            r = {"exit": -1, "failed": [f"{test}: the child died (status {status})"], "lines": {}}
        r["cpu_s"] = round(usage.ru_utime + usage.ru_stime, 2)
        r["digest"] = digest
        out[test] = r
        if cache is not None:       # after every module: a stopped run keeps what it measured
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.write_text(json.dumps({"tests": {**saved, **out}}))
        log.write(json.dumps({"baseline": True, "coverage": test, "exit": 0, "test_exit": r["exit"],
                              "failed": r["failed"][:20], "cpu_s": r["cpu_s"]}) + "\n")
    return out


def select_by_coverage(cmap: dict, rel: str, span) -> list[str]:
    """The test modules that executed a line of the mutated statement, fastest first.
    A module none of whose tests ran cleanly unmutated is left out (no verdict from it)."""
    lines = set(span)
    usable = [t for t, r in cmap.items() if r["exit"] in (0, 1) and not any("::" not in n for n in r["failed"])
              and lines & set(r["lines"].get(rel, ()))]
    return sorted(usable, key=lambda t: (cmap[t]["cpu_s"], t))


# --------------------------------------------------------------------------- running


def _pytest_args(paths, deselect):
    # xdist stays loaded (no -n: it does nothing): the root conftest marks tests with
    # xdist_group, which --strict-markers refuses without the plugin (pytest's exit 3)
    args = ["-x", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", "--no-header", *paths]
    for d in deselect:
        args += ["--deselect", d]
    return args


def _child(mutant: dict, modules: list[str], deselect, keep: set[str], out_path: str) -> None:
    """In the forked child: import the mutant, run the modules, write the outcome, exit."""
    import pytest
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    status, by = "survived", ""
    try:
        drop_tree_modules(keep)
        name = _module_name(ROOT / mutant["path"])
        sys.meta_path.insert(0, _MutatedSource(name, ROOT / mutant["path"], mutant["source"]))
        try:
            importlib.import_module(name)
        except BaseException as exc:    # noqa: BLE001 - any failure to import is "broken"
            status, by = "broken", f"import: {type(exc).__name__}: {exc}"[:300]
        else:
            plugin = FirstFailure()
            rc = int(pytest.main(_pytest_args(modules, deselect), plugins=[plugin]))
            if rc in (1, 2):        # a test failed, or collecting one did
                status, by = "killed", plugin.by or f"pytest exit {rc}"
            elif rc != 0:           # pytest's internal or usage error, no tests: no verdict
                status, by = "undecided", f"pytest exit {rc} (no verdict)"
    except BaseException as exc:        # noqa: BLE001
        status, by = "killed", f"runner: {type(exc).__name__}: {exc}"[:300]
    Path(out_path).write_text(json.dumps({"status": status, "by": by}))
    os._exit(0)


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a running process (/proc): the timeout counts the
    child's own work, not the wall time a loaded machine adds."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    job = json.loads(Path(sys.argv[1]).read_text())
    results = open(sys.argv[2], "a", buffering=1)
    files = {str(ROOT / rel) for rel in job["mutable_files"]}
    mutable_modules = {_module_name(ROOT / rel) for rel in job["mutable_files"]}
    keep = kept_modules(mutable_modules)
    import pytest       # the test dependencies, imported once for every child

    executed: dict[tuple[str, int], set[str]] = {}
    durations: dict[str, float] = {}
    spans: dict[str, dict[int, range]] = {}
    cache = Path(job["map_cache"]) if job.get("map_cache") else None
    if job.get("map", True) and cache is not None and cache.is_file():
        saved = json.loads(cache.read_text())
        for mod, lines in saved["lines"].items():
            for f, ln in lines:
                executed.setdefault((str(ROOT / f), ln), set()).add(mod)
        durations = saved["durations"]
        results.write(json.dumps({"baseline": True, "exit": 0, "failed": [], "seconds": 0.0, "cached": str(cache)}) + "\n")
    elif job.get("map", True):
        # Baseline and line map, in this process (the children inherit the imports).
        t0 = time.time()
        line_map = LineMap(files)
        rc = pytest.main(_pytest_args(job["tests"], job["deselect"])[1:], plugins=[line_map])   # no -x: every failure
        sys.settrace(None)
        baseline = {"baseline": True, "exit": int(rc), "failed": line_map.failed, "seconds": round(time.time() - t0, 1),
                    "durations": {k: round(v, 2) for k, v in sorted(line_map.durations.items())}}
        results.write(json.dumps(baseline) + "\n")
        if rc != 0:
            return 1
        for mod, lines in line_map.lines.items():
            for key in lines:
                executed.setdefault(key, set()).add(mod)
        durations = line_map.durations
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.write_text(json.dumps({
                "durations": durations,
                "lines": {mod: sorted((str(Path(f).relative_to(ROOT)), ln) for f, ln in lines)
                          for mod, lines in line_map.lines.items()}}))
    if job.get("map", True):
        spans = {rel: _statement_lines((ROOT / rel).read_text()) for rel in job["mutable_files"] if rel.endswith(".py")}

    if not job.get("map", True):
        # No baseline run to import the dependencies: import the tree's model modules once
        # (their third-party imports stay loaded in every child; the tree's are dropped).
        for path in sorted((ROOT / "tpmgen").glob("*/*.py")):
            if path.parent.name in ("symbolic", "model", "reference"):
                try:
                    importlib.import_module(_module_name(path))
                except Exception:     # noqa: BLE001 - a module that fails here fails in the child too
                    pass
    cmap: dict | None = None
    deselect = list(job["deselect"])
    if job.get("select") == "coverage":
        # Per-mutant selection: the test modules of the pool that execute the mutated
        # statement (coverage.py, once per tree, cached), fastest first; their nodes that
        # fail unmutated are deselected.
        cache_path = Path(job["cov_cache"]) if job.get("cov_cache") else None
        cmap = coverage_map(list(job["pool"]), sorted(files), keep, job["deselect"], cache_path, results)
        spans = {rel: _statement_lines((ROOT / rel).read_text()) for rel in job["mutable_files"] if rel.endswith(".py")}
        durations = {t: r["cpu_s"] for t, r in cmap.items()}
        deselect += sorted({n for r in cmap.values() for n in r["failed"] if "::" in n})
    control_cpu: dict[tuple, float] = {}
    if not job.get("map", True) and job.get("control", True) is True:
        # No baseline: each distinct test list runs once on the unmutated source first (a
        # mutant is killed only by tests that pass without it).
        for tests in {tuple(sorted(m.get("tests") or job["tests"])) for m in job["mutants"]}:
            m0 = job["mutants"][0]
            control = {"id": "control", "path": m0["path"], "source": (ROOT / m0["path"]).read_text()}
            out = os.path.join(tempfile.mkdtemp(prefix="mutate-control-"), "out.json")
            pid = os.fork()
            if pid == 0:
                _child(control, list(tests), job["deselect"], keep, out)
            _, _, usage = os.wait4(pid, 0)
            control_cpu[tests] = usage.ru_utime + usage.ru_stime
            r = json.loads(Path(out).read_text())
            results.write(json.dumps({"baseline": True, "exit": 0 if r["status"] == "survived" else 1,
                                      "failed": [r["by"]] if r["by"] else [], "tests": list(tests),
                                      "cpu_s": round(control_cpu[tests], 1)}) + "\n")
            if r["status"] != "survived":
                return 1

    jobs = max(1, int(job.get("jobs", 1)))
    factor, floor = float(job.get("timeout_factor", 3.0)), float(job.get("timeout_floor_s", 30.0))
    running: dict[int, tuple[dict, float, float, str]] = {}
    queue = list(job["mutants"])
    confirmed: dict[str, bool] = {}
    running_timeout = [0.0]
    tmp = tempfile.mkdtemp(prefix="mutate-child-")

    def finish(pid, usage, status_override=None):
        mutant, started, running_timeout[0], out = running.pop(pid)
        try:
            r = json.loads(Path(out).read_text())
        except (OSError, ValueError):
            r = {"status": "killed", "by": "the child died (signal or crash)"}
        if status_override:
            r = status_override
        if job.get("control") == "kills" and r["status"] == "killed" and "::" in r["by"].split(": ")[0]:
            # the killing test must pass unmutated (run once per test, on the original text)
            test = r["by"].split(": ")[0]
            if test not in confirmed:
                original = {"id": "control", "path": mutant["path"], "source": (ROOT / mutant["path"]).read_text()}
                cout = os.path.join(tmp, "control.json")
                cpid = os.fork()
                if cpid == 0:
                    _child(original, [test], deselect, keep, cout)
                os.waitpid(cpid, 0)
                c = json.loads(Path(cout).read_text())
                confirmed[test] = c["status"] == "survived"
                results.write(json.dumps({"baseline": True, "exit": 0 if confirmed[test] else 1, "control": test,
                                          "failed": [c["by"]] if c["by"] else []}) + "\n")
            if not confirmed[test]:
                r = {"status": "undecided", "by": f"{test} fails unmutated"}
        if r.get("by") == "timeout" and (job.get("timeout_cpu_s") or cmap is not None):
            r = {"status": "undecided", "by": f"CPU timeout ({running_timeout[0]:.0f} s) before a test failed"}
        r.update(id=mutant["id"], seconds=round(time.time() - started, 1),
                 cpu_s=round(usage.ru_utime + usage.ru_stime, 1))
        results.write(json.dumps(r) + "\n")

    def stop(signum, frame):        # the runner stopped (budget, ^C): no orphaned children
        for pid in list(running):
            os.kill(pid, signal.SIGKILL)
        os._exit(1)
    signal.signal(signal.SIGTERM, stop)

    while queue or running:
        while queue and len(running) < jobs:
            m = queue.pop(0)
            path = str(ROOT / m["path"])
            if cmap is not None:
                span = spans[m["path"]].get(m["line"], range(m["line"], m["line"] + 1))
                mods = order = select_by_coverage(cmap, m["path"], span)
            elif job.get("map", True):
                span = spans[m["path"]].get(m["line"], range(m["line"], m["line"] + 1))
                mods = set().union(*(executed.get((path, ln), set()) for ln in span))
                order = sorted(mods, key=lambda mod: (durations.get(mod, 0.0), mod))
            else:                   # the given tests, in their order (no baseline, no map)
                mods = order = list(m.get("tests") or job["tests"])
            if not mods:
                results.write(json.dumps({"id": m["id"], "status": "survived", "seconds": 0.0,
                                          "by": "", "note": "not executed by any test of the pool" if cmap is not None
                                          else "not executed by any independent test"}) + "\n")
                continue
            timeout = floor + factor * (sum(durations.get(mod, 0.0) for mod in order)
                                        + control_cpu.get(tuple(sorted(order)), 0.0))
            if job.get("timeout_cpu_s") and cmap is None:
                timeout = float(job["timeout_cpu_s"])
            out = os.path.join(tmp, f"{len(queue)}-{os.getpid()}.json")
            if os.path.exists(out):
                os.unlink(out)
            pid = os.fork()
            if pid == 0:
                _child(m, order, deselect, keep, out)
            running[pid] = (m, time.time(), timeout, out)
        time.sleep(0.05)
        for pid in list(running):
            done, _, usage = os.wait4(pid, os.WNOHANG)
            if done:
                finish(pid, usage)
            elif _cpu_seconds(pid) > running[pid][2]:
                os.kill(pid, signal.SIGKILL)
                _, _, usage = os.wait4(pid, 0)
                finish(pid, usage, {"status": "killed", "by": "timeout"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
