"""The template mutants' test selection (scripts/mutate_firmware.py) on small trees and a
small map: the changed lines of a rendering (numbered in the committed file), the modules
that executed one of them first by CPU, the file-level fallback for a change on no executed
line, any executed file for a header, and no module for a file nobody executes."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mf():
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import mutate_firmware
    finally:
        sys.path.pop(0)
    return mutate_firmware


def tree(root: Path, files: dict[str, str]) -> Path:
    for precision in ("double", "float"):
        (root / precision).mkdir(parents=True)
        for name, text in files.items():
            (root / precision / name).write_text(text)
    return root


C = "int f(int x)\n{\n    if (x > 0) {\n        return 1;\n    }\n    return 2;\n}\n"


def test_changed_lines_are_numbered_in_the_committed_file(mf, tmp_path):
    committed = tree(tmp_path / "a", {"tpm_a.c": C, "tpm.h": "#define N 3\n"})
    mutated = tree(tmp_path / "b", {"tpm_a.c": C.replace("x > 0", "x >= 0"), "tpm.h": "#define N 3\n"})
    (mutated / "float" / "tpm_a.c").write_text(C)            # only the double rendering changed
    assert mf.changed_lines(committed, mutated) == {("double", "tpm_a.c"): {3}}
    (mutated / "float" / "tpm.h").write_text("#define N 4\n")
    assert mf.changed_lines(committed, mutated)[("float", "tpm.h")] == {1}


def test_selection_by_executed_lines_then_by_file(mf):
    fwmap = {
        "slow.py": {"cpu_s": 9.0, "exit": 0, "lines": {"double": {"tpm_a.c": [3, 4, 6]}, "float": {}}},
        "fast.py": {"cpu_s": 1.0, "exit": 0, "lines": {"double": {"tpm_a.c": [3, 6]}, "float": {"tpm_b.c": [1]}}},
        "other.py": {"cpu_s": 0.5, "exit": 0, "lines": {"double": {"tpm_b.c": [2]}, "float": {}}},
        "broken.py": {"cpu_s": 0.1, "exit": 4, "lines": {"double": {"tpm_a.c": [3]}, "float": {}}},
    }
    assert mf.select(fwmap, {("double", "tpm_a.c"): {3}})[0] == ["fast.py", "slow.py"]
    assert mf.select(fwmap, {("double", "tpm_a.c"): {4}})[0] == ["slow.py"]
    tests, how = mf.select(fwmap, {("double", "tpm_a.c"): {1}})       # a declaration: nobody executes line 1
    assert tests == ["fast.py", "slow.py"] and "no changed line" in how
    assert mf.select(fwmap, {("double", "tpm.h"): {7}})[0] == ["other.py", "fast.py", "slow.py"]
    assert mf.select(fwmap, {("double", "tpm_c.c"): {1}})[0] == []


def _test(node, cpu, lines, outcome="passed"):
    return {"node": node, "cpu_s": cpu, "wall_s": cpu, "outcome": outcome, "lines": lines}


def test_per_test_selection_runs_only_the_tests_of_a_changed_line(mf):
    tmap = {
        "m_slow.py": {"cpu_s": 12.0, "exit": 0, "failed": [], "tests": [
            _test("m_slow.py::t_big", 9.0, {"double": {"tpm_a.c": [3, 4]}}),
            _test("m_slow.py::t_small", 0.5, {"double": {"tpm_a.c": [3]}}),
            _test("m_slow.py::t_other", 2.0, {"double": {"tpm_b.c": [2]}})]},
        "m_fast.py": {"cpu_s": 3.0, "exit": 0, "failed": ["m_fast.py::t_red"], "tests": [
            _test("m_fast.py::t_red", 0.1, {"double": {"tpm_a.c": [3]}}, "failed"),
            _test("m_fast.py::t_one", 1.0, {"double": {"tpm_a.c": [3]}, "float": {"tpm_a.c": [3]}})]},
        "m_cut.py": {"cpu_s": 900.0, "exit": -1, "failed": [], "tests": [     # stopped by its timeout
            _test("m_cut.py::t_done", 0.2, {"float": {"tpm_a.c": [4]}})]},
    }
    # modules by the CPU of their selected tests, tests by their own; a test failing unmutated is left out
    assert mf.select_tests(tmap, {("double", "tpm_a.c"): {3}})[0] == ["m_fast.py::t_one", "m_slow.py::t_small",
                                                                       "m_slow.py::t_big"]
    assert mf.select_tests(tmap, {("double", "tpm_a.c"): {4}})[0] == ["m_slow.py::t_big"]
    assert mf.select_tests(tmap, {("float", "tpm_a.c"): {4}})[0] == ["m_cut.py::t_done"]    # finished tests count
    tests, how = mf.select_tests(tmap, {("double", "tpm_b.c"): {9}})       # no test executes line 9
    assert tests == ["m_slow.py::t_other"] and "no changed line" in how
    assert mf.select_tests(tmap, {("double", "tpm_c.c"): {1}})[0] == []
    # the per-module map of the same run: union of lines, the timed-out module unusable as before
    mmap = mf.module_map(tmap)
    assert mmap["m_slow.py"]["lines"]["double"] == {"tpm_a.c": [3, 4], "tpm_b.c": [2]}
    assert mf.select(mmap, {("double", "tpm_a.c"): {3}})[0] == ["m_fast.py", "m_slow.py"]
    tests, how = mf.select(mmap, {("float", "tpm_a.c"): {4}})        # m_cut.py left out: the file's modules
    assert tests == ["m_fast.py"] and "no changed line" in how


def test_the_plugin_records_each_tests_own_lines(mf, tmp_path):
    """A two-function library built as the map builds it (--coverage, the flush entry linked
    in): each test's record holds the lines it executed, not its predecessor's."""
    import os
    import subprocess
    import sys

    src = tmp_path / "lib.c"
    src.write_text("int pos(int x)\n{\n    return x + 1;\n}\n\nint neg(int x)\n{\n    return x - 1;\n}\n")
    (tmp_path / "flush.c").write_text(mf.FLUSH_C)
    objdir = tmp_path / "obj"
    objdir.mkdir()
    subprocess.run(["gcc", "-O0", "-fPIC", "--coverage", "-c", str(src), "-o", str(objdir / "lib.o")], check=True)
    subprocess.run(["gcc", "-O0", "-fPIC", "-c", str(tmp_path / "flush.c"), "-o", str(objdir / "flush.o")], check=True)
    lib = tmp_path / "libt.so"
    subprocess.run(["gcc", "-shared", "--coverage", "-o", str(lib), str(objdir / "lib.o"), str(objdir / "flush.o")],
                   check=True)
    (tmp_path / "test_lib.py").write_text(
        "import ctypes\n"
        f"LIB = ctypes.CDLL({str(lib)!r})\n"
        "def test_pos():\n    assert LIB.pos(1) == 2\n"
        "def test_nothing():\n    pass\n"
        "def test_neg():\n    assert LIB.neg(1) == 0\n")
    out = tmp_path / "tests.jsonl"
    env = dict(os.environ, TPMGEN_GCOV_OUT=str(out), TPMGEN_GCOV_LIBS=f"double={lib}={objdir}",
               PYTHONPATH=str(REPO / "scripts"))
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "mutate_gcov_plugin",
                           "--rootdir", str(tmp_path), "-c", os.devnull, str(tmp_path / "test_lib.py")],
                          cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    import json
    got = {json.loads(ln)["node"].split("::")[1]: json.loads(ln)["lines"] for ln in out.read_text().splitlines()}
    assert got["test_pos"] == {"double": {"lib.c": [1, 3]}}       # the function line and its body
    assert got["test_nothing"] == {"double": {}}
    assert got["test_neg"] == {"double": {"lib.c": [6, 8]}}
