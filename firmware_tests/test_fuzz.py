"""A short libFuzzer run of each harness (firmware_tests/fuzz/) under ASan and UBSan, both
precisions: no crash, no sanitizer finding, no broken invariant (the harnesses abort on one)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

spec = importlib.util.spec_from_file_location("run_fuzz", Path(__file__).parent / "fuzz" / "run_fuzz.py")
run_fuzz = importlib.util.module_from_spec(spec)
spec.loader.exec_module(run_fuzz)


@pytest.mark.skipif(run_fuzz.compiler() is None, reason="clang with libFuzzer not installed")
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("harness", run_fuzz.HARNESSES)
def test_fuzz_harness_short_run(tmp_path, harness, precision):
    exe = run_fuzz.build(harness, precision, tmp_path)
    res = run_fuzz.run(exe, harness, runs=3000, seconds=None, workdir=tmp_path)
    assert res["returncode"] == 0, res["tail"]
    assert res["runs"] == 3000
    assert not list(tmp_path.glob("crash-*"))
