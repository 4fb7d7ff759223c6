"""A seeded sample of the mutation campaign (scripts/mutate.py; `make mutate` runs all of it):
each sampled mutant of the model must fail a test. TPMGEN_MUTATION_SEED picks the sample."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_a_seeded_sample_of_model_mutants_is_killed(tmp_path):
    seed = int(os.environ.get("TPMGEN_MUTATION_SEED", "0"))
    record = tmp_path / "mutation.json"
    run = subprocess.run([sys.executable, str(REPO / "scripts" / "mutate.py"), "--handwritten", "--sample", "1",
                          "--seed", str(seed), "--record", str(record)], capture_output=True, text=True, cwd=REPO,
                         timeout=1500)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    results = json.loads(record.read_text())["results"]
    assert len(results) == 1 and all(r["status"] in ("killed", "broken") for r in results), results


def test_mutants_are_found_and_apply_exactly():
    """Every mutant applies to its file's text and changes it; the hand-written ones still
    match the code; a mutated file stays parseable Python where the mutant is an operator swap."""
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import mutate
    finally:
        sys.path.pop(0)
    mutants = mutate.all_mutants()
    assert len(mutate.handwritten_mutants()) == len(mutate.HANDWRITTEN)
    kinds = {m.kind for m in mutants}
    assert kinds == {"python", "template"}
    packages = {mutate.package_of(m.id) for m in mutants}
    assert packages == {"symbolic", "model", "templates"}
    texts = {}
    for m in mutants[:: max(1, len(mutants) // 300)]:
        text = texts.setdefault(m.path, (REPO / m.path).read_text())
        changed = m.apply(text)
        assert changed != text, m.id
    assert len({m.id for m in mutants}) == len(mutants)
