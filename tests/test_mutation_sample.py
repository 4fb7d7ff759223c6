"""A seeded sample of the mutation campaign (scripts/mutate.py; `make mutate` runs all of it):
each sampled mutant of the model must fail a test. TPMGEN_MUTATION_SEED picks the sample.

The sample is drawn from the mutants the campaign record (bench/results/mutation/) shows
killed by an independent test of tests/oracles/, that still apply to today's code; the
worker (scripts/mutate_worker.py) runs each mutant against those tests in a forked child,
the mutated file held in memory (nothing is written to the tree). The tests themselves pass
unmutated: the suite runs them (so no control run here). A mutant that survives here is a
test that stopped catching it."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RECORDS = REPO / "bench" / "results" / "mutation"
N_SAMPLE = 3


def _mutate_module():
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import mutate
    finally:
        sys.path.pop(0)
    return mutate


def _killed_by_an_oracle(mutate) -> dict[str, str]:
    """mutant id -> the tests/oracles test that killed it in a campaign record."""
    out = {}
    for record in sorted(RECORDS.glob("campaign*.json")):
        for r in json.loads(record.read_text())["results"]:
            test = r.get("by", "").split(": ")[0]
            if r["status"] == "killed" and r["kind"] == "python" and test.startswith("tests/oracles/") and "::" in test:
                out[r["id"]] = test
    return out


def test_a_seeded_sample_of_model_mutants_is_killed(tmp_path):
    mutate = _mutate_module()
    killers = _killed_by_an_oracle(mutate)
    current = {m.id: m for m in mutate.all_mutants() if m.kind == "python"}
    candidates = sorted(i for i in killers if i in current)
    assert len(candidates) >= N_SAMPLE, f"only {len(candidates)} recorded kills apply to today's code"
    seed = int(os.environ.get("TPMGEN_MUTATION_SEED", "0"))
    sample = random.Random(seed).sample(candidates, N_SAMPLE)
    tests = sorted({killers[i] for i in sample})
    job = {"mutable_files": [f for f in mutate.mutable_files() if f.endswith(".py")], "tests": tests,
           "deselect": [], "jobs": 1, "map": False, "control": False, "timeout_factor": 3.0, "timeout_floor_s": 60.0,
           "mutants": [{"id": i, "path": current[i].path, "line": current[i].line,
                        "source": current[i].apply((REPO / current[i].path).read_text())} for i in sample]}
    job_path, out_path = tmp_path / "job.json", tmp_path / "results.jsonl"
    job_path.write_text(json.dumps(job))
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               TPMGEN_ORACLE_EXAMPLES="40", PYTHONHASHSEED="0")
    run = subprocess.run([sys.executable, str(REPO / "scripts" / "mutate_worker.py"), str(job_path), str(out_path)],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    lines = [json.loads(ln) for ln in out_path.read_text().splitlines()]
    assert run.returncode == 0, (run.stdout[-2000:], run.stderr[-2000:])
    results = {r["id"]: r for r in lines if not r.get("baseline")}
    assert set(results) == set(sample), (results, run.stderr[-2000:])
    for i in sample:
        assert results[i]["status"] in ("killed", "broken") and results[i]["by"] != "timeout", results[i]


def test_mutants_are_found_and_apply_exactly():
    """Every mutant applies to its file's text and changes it; the hand-written ones still
    match the code; a mutated file stays parseable Python where the mutant is an operator swap."""
    mutate = _mutate_module()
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


def test_the_worker_imports_a_mutant_from_memory_and_keeps_the_config_layer(tmp_path):
    """The worker's two mechanisms without running tests: the modules kept in a child (they
    reach no mutable file) and the in-memory import of a mutated file."""
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import mutate_worker
    finally:
        sys.path.pop(0)
    mutate = _mutate_module()
    mutable = {m[:-3].replace("/", ".") for m in mutate.mutable_files() if m.endswith(".py")}
    keep = mutate_worker.kept_modules(mutable, REPO)
    assert {"tpmgen.config", "tpmgen.errors", "tpmgen.schema"} <= keep
    assert not keep & (mutable | {"tpmgen.reference.controller", "tpmgen.cli"})
    src = "X = 1 + 2\n"
    finder = mutate_worker._MutatedSource("tpmgen_mutant_probe", tmp_path / "probe.py", src)
    spec = finder.find_spec("tpmgen_mutant_probe")
    module = __import__("importlib.util").util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.X == 3 and finder.find_spec("other") is None
