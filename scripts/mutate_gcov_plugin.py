"""pytest plugin of the per-test firmware map (scripts/mutate_firmware.py): after each test,
the gcov counters of the instrumented host libraries are written out and zeroed, and the
lines each test executed go to one JSON line per test.

    TPMGEN_GCOV_LIBS   os.pathsep-separated precision=library=objdir triples
    TPMGEN_GCOV_OUT    the JSON-lines file (appended)

A library the test process has not loaded executed nothing (dlopen with RTLD_NOLOAD). The
flush entry point (tpm__gcov_flush: __gcov_dump then __gcov_reset) is linked into the
instrumented library, because __gcov_dump is not exported from a shared library.
"""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import time
from pathlib import Path

import pytest


def _targets():
    out = []
    for entry in filter(None, os.environ.get("TPMGEN_GCOV_LIBS", "").split(os.pathsep)):
        precision, lib, objdir = entry.split("=")
        out.append((precision, lib, Path(objdir)))
    return out


def executed_lines(objdir: Path) -> dict[str, list[int]]:
    """generated file name -> executed lines, from the .gcda files of objdir (one gcov run)."""
    gcdas = sorted(p.name for p in objdir.glob("*.gcda"))
    if not gcdas:
        return {}
    proc = subprocess.run(["gcov", "-j", "-t", "-o", str(objdir), *gcdas], cwd=objdir, capture_output=True, text=True)
    out: dict[str, set[int]] = {}
    text, i, dec = proc.stdout, 0, json.JSONDecoder()
    while True:
        while i < len(text) and text[i].isspace():
            i += 1
        if i >= len(text):
            break
        doc, i = dec.raw_decode(text, i)
        for f in doc["files"]:
            hit = {ln["line_number"] for ln in f["lines"] if ln["count"] > 0}
            if hit:     # a header's inline functions appear under every object that includes it
                out.setdefault(Path(f["file"]).name, set()).update(hit)
    return {name: sorted(lines) for name, lines in out.items()}


class _PerTestGcov:
    def __init__(self):
        self.targets = _targets()
        self.out = Path(os.environ["TPMGEN_GCOV_OUT"])
        self.outcome: dict[str, str] = {}

    def _flush(self) -> dict:
        lines = {}
        for precision, lib, objdir in self.targets:
            try:
                handle = ctypes.CDLL(lib, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
            except OSError:
                continue            # not loaded by this process: nothing executed
            handle.tpm__gcov_flush()
            lines[precision] = executed_lines(objdir)
            for gcda in objdir.glob("*.gcda"):
                gcda.unlink()
        return lines

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item, nextitem):
        self._flush()               # what ran between tests (collection, a previous teardown) is no test's
        cpu0, wall0 = time.process_time(), time.perf_counter()
        yield
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        entry = {"node": item.nodeid, "cpu_s": round(cpu, 3), "wall_s": round(wall, 3),
                 "outcome": self.outcome.get(item.nodeid, "passed"), "lines": self._flush()}
        with self.out.open("a") as fh:
            fh.write(json.dumps(entry) + "\n")

    def pytest_runtest_logreport(self, report):
        if report.failed:
            self.outcome[report.nodeid] = "failed"
        elif report.skipped and report.when in ("setup", "call") and report.nodeid not in self.outcome:
            self.outcome[report.nodeid] = "skipped"


def pytest_configure(config):
    if os.environ.get("TPMGEN_GCOV_OUT"):
        config.pluginmanager.register(_PerTestGcov(), "tpmgen-per-test-gcov")
