"""`tpmgen generate` is crash-atomic and never touches what it did not write.

The kill test regenerates a folder (new rig, double only) over an old one that holds both
precisions and a user's files, and stops the process at 100 points spread over all the
changes generate makes to the file system (SIGKILL at most, SIGTERM through the command
line's handler at every fourth). After each stop the folder is exactly the old tree or
exactly the new one, the user's files are there, and the next run finishes the job and
removes the temporary folders. The symbolic specs are computed once in the parent (memoised
before the forks), so each child spends its time in the file phase.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest

from tests.rigtext import edit_rig
from tpmgen.codegen import render
from tpmgen.config import default_rig_text, parse_rig

USER_FILES = {"notes.txt": b"my notes\n", "double/my_driver.c": b"int my_driver;\n",
              "float/keep.md": b"keep me\n", "data/log.csv": b"t,x\n0,1\n"}


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def temp_dirs(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if ".tpmgen-" in p.name)


@pytest.fixture(scope="module")
def rigs():
    text = default_rig_text()
    old = parse_rig(text, "old.toml")
    new = parse_rig(edit_rig(text, "sensors", "pressure_noise_std_pa", "400.0"), "new.toml")
    return old, new


@pytest.fixture(scope="module")
def memo_specs():
    """build_spec memoised for the module: the children of fork() inherit the warm cache."""
    original = render.build_spec
    cached = functools.lru_cache(maxsize=None)(lambda rig, precision: original(rig, precision))
    render.build_spec = lambda rig, precision: cached(rig, precision)
    yield
    render.build_spec = original


def _old_tree(folder: Path, rig) -> None:
    render.generate(rig, folder, "both")
    for rel, data in USER_FILES.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(data)


def _count_steps(rig, folder: Path) -> int:
    seen = []
    render._STEP_HOOK = seen.append
    render._steps = 0
    try:
        render.generate(rig, folder, "double")
    finally:
        render._STEP_HOOK = None
    return len(seen)


def _run_child(folder: Path, rig_file: Path, kill_at: int, sig: int) -> int:
    """Forks; the child runs `tpmgen generate` and signals itself at step ``kill_at``."""
    pid = os.fork()
    if pid == 0:    # child
        code = 99
        try:
            from tpmgen.cli import main

            def hook(n):
                if n == kill_at:
                    os.kill(os.getpid(), sig)

            render._STEP_HOOK = hook
            render._steps = 0
            code = main(["generate", "--rig", str(rig_file), "--precision", "double", "--out", str(folder)])
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return status


def test_kill_at_100_points_leaves_a_whole_tree(tmp_path, rigs, memo_specs):
    old_rig, new_rig = rigs
    rig_file = tmp_path / "new.toml"
    rig_file.write_text(edit_rig(default_rig_text(), "sensors", "pressure_noise_std_pa", "400.0"))
    template = tmp_path / "template" / "out"
    _old_tree(template, old_rig)
    old = snapshot(template)
    reference = tmp_path / "reference" / "out"
    shutil.copytree(template, reference, copy_function=shutil.copy2)
    steps = _count_steps(new_rig, reference)
    new = snapshot(reference)
    assert old != new and steps >= 60
    for rel, data in USER_FILES.items():       # a whole run keeps the user's files and the float folder
        assert new[rel] == data
    assert {k: v for k, v in old.items() if k.startswith("float/")} == \
        {k: v for k, v in new.items() if k.startswith("float/")}
    manifest = json.loads(new[".tpmgen-manifest.json"])
    assert not set(USER_FILES) & set(manifest["files"])
    points = np.unique(np.linspace(1, steps, 100).round().astype(int))
    assert len(points) == min(100, steps)
    outcomes = {"old": 0, "new": 0}
    for i, k in enumerate(points):
        case = tmp_path / f"k{k}"
        folder = case / "out"
        shutil.copytree(template, folder, copy_function=shutil.copy2)
        sig = signal.SIGTERM if i % 4 == 3 else signal.SIGKILL
        status = _run_child(folder, rig_file, int(k), sig)
        if sig == signal.SIGKILL:
            assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL, (k, status)
        else:
            assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 143, (k, status)
        state = snapshot(folder)
        assert state in (old, new), f"kill at step {k}/{steps}: the tree is neither the old nor the new one"
        outcomes["old" if state == old else "new"] += 1
        if sig == signal.SIGTERM and state == old:
            assert not temp_dirs(case), f"SIGTERM at step {k}: temporary folder left {temp_dirs(case)}"
        # the next run completes the job and cleans up after the killed one
        status = _run_child(folder, rig_file, -1, signal.SIGKILL)
        assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
        assert snapshot(folder) == new and temp_dirs(case) == [], k
        shutil.rmtree(case)
    assert outcomes["old"] > 0 and outcomes["new"] > 0, outcomes


def test_a_foreign_file_where_a_generated_one_belongs_is_refused(tmp_path, rigs, memo_specs, capsys):
    from tpmgen.cli import main

    old_rig, _ = rigs
    out = tmp_path / "out"
    (out / "double").mkdir(parents=True)
    (out / "double" / "tpm.h").write_text("/* my own header */\n")
    (out / "mine.txt").write_text("mine\n")
    before = snapshot(out)
    assert main(["generate", "--precision", "double", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tpm.h" in err[0] and "not written by tpmgen" in err[0]
    assert snapshot(out) == before and temp_dirs(tmp_path) == []


def test_an_older_tree_without_manifest_is_taken_over(tmp_path, rigs, memo_specs):
    old_rig, new_rig = rigs
    out = tmp_path / "out"
    render.generate(old_rig, out, "both")
    (out / ".tpmgen-manifest.json").unlink()
    (out / "mine.txt").write_text("mine\n")
    render.generate(new_rig, out, "double")
    files = json.loads((out / ".tpmgen-manifest.json").read_text())["files"]
    assert "double/tpm.h" in files and "float/tpm.h" in files and "mine.txt" not in files
    assert (out / "mine.txt").read_text() == "mine\n"


def test_a_stale_generated_file_is_dropped_a_user_file_kept(tmp_path, rigs, memo_specs):
    old_rig, _ = rigs
    out = tmp_path / "out"
    render.generate(old_rig, out, "double")
    manifest = json.loads((out / ".tpmgen-manifest.json").read_text())
    manifest["files"]["double/tpm_removed.c"] = "0"          # as if an earlier version generated it
    (out / ".tpmgen-manifest.json").write_text(json.dumps(manifest))
    (out / "double" / "tpm_removed.c").write_text("old\n")
    (out / "double" / "tpm_mine.c").write_text("mine\n")
    render.generate(old_rig, out, "double")
    assert not (out / "double" / "tpm_removed.c").exists()
    assert (out / "double" / "tpm_mine.c").read_text() == "mine\n"


def test_stale_temporary_folders_are_removed(tmp_path, rigs, memo_specs):
    old_rig, _ = rigs
    out = tmp_path / "out"
    dead = 2**22 + 12345                          # above pid_max's default: no such process
    (tmp_path / f".out.tpmgen-new-{dead}-abc").mkdir()
    (tmp_path / f".out.tpmgen-new-{dead}-abc" / "x.c").write_text("x\n")
    (tmp_path / ".out.tpmgen-new-1-live").mkdir()   # pid 1 is alive: left alone
    render.generate(old_rig, out, "double")
    assert temp_dirs(tmp_path) == [".out.tpmgen-new-1-live"]


def test_old_tree_put_back_after_a_kill_between_two_renames(tmp_path, rigs, memo_specs):
    old_rig, _ = rigs
    out = tmp_path / "out"
    render.generate(old_rig, out, "double")
    before = snapshot(out)
    dead = 2**22 + 54321
    os.rename(out, tmp_path / f".out.tpmgen-old-{dead}-xyz")
    render.clean_stale(out)
    assert snapshot(out) == before


@pytest.mark.parametrize("make", ["file", "parent-file", "proc"])
def test_unwritable_out_is_exit_2_before_rendering(tmp_path, make, capsys, monkeypatch):
    from tpmgen.cli import main

    def no_render(*a, **k):
        raise AssertionError("rendered before checking --out")

    monkeypatch.setattr(render, "build_spec", no_render)
    (tmp_path / "f").write_text("a file\n")
    out = {"file": tmp_path / "f", "parent-file": tmp_path / "f" / "sub", "proc": Path("/proc/1/tpmgen-out")}[make]
    assert main(["generate", "--precision", "double", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0]
    assert (tmp_path / "f").read_text() == "a file\n"
