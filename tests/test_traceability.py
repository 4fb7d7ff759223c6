"""The traceability matrix: docs/traceability.md is current and every row is covered
(scripts/traceability.py --check), and the check fails on what it is meant to catch."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "traceability.py"


@pytest.fixture(scope="module")
def trace():
    spec = importlib.util.spec_from_file_location("traceability_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod      # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_the_committed_matrix_is_current_and_complete():
    run = subprocess.run([sys.executable, str(SCRIPT), "--check"], capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0, run.stderr


def test_equation_references_are_parsed(trace):
    assert trace.equations_in("eq 20, 24 (estimate)") == {20, 24}
    assert trace.equations_in("eq 37, 39-40") == {37, 39, 40}
    assert trace.equations_in("eq 45-46") == {45, 46}
    assert trace.equations_in("eq 38, 48, 49, 53 and others") == {38, 48, 49, 53}
    assert trace.equations_in("section 6, no equation") == set()


def test_a_formula_checked_only_by_the_equivalence_fails(trace, monkeypatch):
    real = trace.oracle_tests

    def without_eq48():
        oracles, errors = real()
        kept = [o for o in oracles if "f:compensation_gain" not in o.refs]
        return kept, errors

    monkeypatch.setattr(trace, "oracle_tests", without_eq48)
    _, errors = trace.build()
    assert any(e.startswith("f:compensation_gain") and "unchecked" in e for e in errors), errors


def test_an_equation_without_an_oracle_or_implementation_fails(trace, monkeypatch):
    real = trace.oracle_tests

    def without(ref):
        def fn():
            oracles, errors = real()
            return [trace.Oracle(o.test, tuple(r for r in o.refs if r != ref), o.by) for o in oracles], errors
        return fn

    monkeypatch.setattr(trace, "oracle_tests", without("eq 50"))
    _, errors = trace.build()
    assert any(e.startswith("eq 50: no independent oracle") for e in errors), errors
    monkeypatch.setattr(trace, "oracle_tests", real)
    monkeypatch.setattr(trace, "NOT_IMPLEMENTED", {})
    _, errors = trace.build()
    assert "eq 51: no implementation cites it" in errors


def test_an_oracle_marker_in_the_equivalence_tests_is_rejected(trace, tmp_path, monkeypatch):
    eq_dir = tmp_path / "firmware_tests"
    eq_dir.mkdir()
    (eq_dir / "test_fake.py").write_text(
        "import pytest\n\n@pytest.mark.oracle('f:feedforward', by='C against the reference')\ndef test_x():\n    pass\n")
    monkeypatch.setattr(trace, "EQUIVALENCE_DIRS", (str(eq_dir),))
    _, errors = trace.oracle_tests()
    assert any("is not an independent oracle" in e for e in errors), errors


def test_a_marker_naming_an_unknown_formula_is_an_error(trace, monkeypatch):
    real = trace.oracle_tests

    def with_typo():
        oracles, errors = real()
        return oracles + [trace.Oracle("tests/x.py::test_y", ("f:feedforwrd",), "typo")], errors

    monkeypatch.setattr(trace, "oracle_tests", with_typo)
    _, errors = trace.build()
    assert any("'f:feedforwrd'" in e for e in errors), errors
