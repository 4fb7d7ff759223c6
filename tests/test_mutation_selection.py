"""The mutation runner's sampling and selection (scripts/mutate.py, scripts/mutate_worker.py):
the Wilson interval against scipy's, the stratified sample's counts and its growth by
prefix, the coverage selection on a small map."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mutate():
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import mutate
        import mutate_worker
    finally:
        sys.path.pop(0)
    mutate.worker = mutate_worker
    return mutate


@pytest.mark.parametrize("k,n", [(0, 1), (0, 12), (3, 12), (11, 12), (12, 12), (57, 60), (95, 100), (1, 2086)])
def test_wilson_interval_is_scipys(mutate, k, n):
    from scipy import stats
    want = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = mutate.wilson_interval(k, n)
    assert lo == pytest.approx(want.low, abs=1e-12) and hi == pytest.approx(want.high, abs=1e-12)
    assert lo <= k / n <= hi
    assert mutate.wilson_interval(0, 0) is None


def test_the_stratified_sample_has_the_counts_and_grows_by_prefix(mutate):
    mutants = mutate.all_mutants()
    small = mutate.stratified_order(mutants, {"symbolic": 5, "model": 3, "templates": 2}, seed=11)
    big = mutate.stratified_order(mutants, {"symbolic": 9, "model": 4, "templates": 3}, seed=11)
    other = mutate.stratified_order(mutants, {"symbolic": 5, "model": 3, "templates": 2}, seed=12)
    count = lambda ms, p: sum(mutate.package_of(m.id) == p for m in ms)   # noqa: E731
    assert [count(small, p) for p in ("symbolic", "model", "templates")] == [5, 3, 2]
    assert len({m.id for m in small}) == 10
    # the python strata first, the templates' last (one worker, then the firmware runs)
    assert [m.kind for m in small] == ["python"] * 8 + ["template"] * 2
    for p in ("symbolic", "model", "templates"):
        s = [m.id for m in small if mutate.package_of(m.id) == p]
        b = [m.id for m in big if mutate.package_of(m.id) == p]
        assert b[:len(s)] == s, p
    assert [m.id for m in other] != [m.id for m in small]


def test_coverage_selection_takes_the_modules_that_execute_the_statement_fastest_first(mutate):
    w = mutate.worker
    cmap = {
        "tests/a.py": {"exit": 0, "failed": [], "cpu_s": 9.0, "lines": {"tpmgen/symbolic/x.py": [10, 11, 12]}},
        "tests/b.py": {"exit": 1, "failed": ["tests/b.py::t"], "cpu_s": 2.0, "lines": {"tpmgen/symbolic/x.py": [12]}},
        "tests/c.py": {"exit": 0, "failed": [], "cpu_s": 1.0, "lines": {"tpmgen/symbolic/y.py": [12]}},
        "tests/d.py": {"exit": 2, "failed": ["tests/d.py"], "cpu_s": 0.5, "lines": {"tpmgen/symbolic/x.py": [12]}},
    }
    assert w.select_by_coverage(cmap, "tpmgen/symbolic/x.py", range(12, 13)) == ["tests/b.py", "tests/a.py"]
    assert w.select_by_coverage(cmap, "tpmgen/symbolic/x.py", range(10, 11)) == ["tests/a.py"]
    assert w.select_by_coverage(cmap, "tpmgen/symbolic/x.py", range(20, 22)) == []
    # a statement over several lines is selected by any of them
    spans = w._statement_lines("def f(a,\n      b):\n    return (a +\n            b)\n")
    assert spans[4] == range(3, 5)


def test_stratify_rejects_an_unknown_package(mutate, capsys):
    assert mutate.main(["--stratify", "vision:3"]) == 2
    assert "--stratify" in capsys.readouterr().err


def test_the_python_strata_are_interleaved_in_proportion(mutate):
    mutants = mutate.all_mutants()
    order = mutate.stratified_order(mutants, {"symbolic": 40, "model": 10}, seed=3)
    for prefix in (10, 25, 50):
        model = sum(mutate.package_of(m.id) == "model" for m in order[:prefix])
        assert abs(model - prefix / 5) <= 1, (prefix, model)
