"""tpmgen generate: current, deterministic, atomic; the C compiles cleanly and honours the rules."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tpmgen.codegen import render
from tpmgen.codegen.target_table import STRICT_FLAGS

REPO = Path(__file__).resolve().parents[1]
GENERATED = REPO / "generated_c"


def run_tpmgen(*args, env=None, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "tpmgen.cli", *args], capture_output=True, text=True,
                          env=env, cwd=cwd)


def test_committed_generated_c_is_current():
    proc = run_tpmgen("generate", "--check")
    assert proc.returncode == 0, proc.stderr + proc.stdout


def test_check_notices_a_stale_file(tmp_path, rig):
    out = tmp_path / "c"
    render.generate(rig, out, "double")
    assert render.check(rig, out, "double") == []
    victim = out / "double" / "tpm_kinematics.c"
    victim.write_text(victim.read_text() + "/* edited */\n")
    (out / "double" / "extra.c").write_text("int x;\n")
    problems = render.check(rig, out, "double")
    assert any("differs" in p and "tpm_kinematics.c" in p for p in problems)
    assert any("extra.c" in p for p in problems)
    proc = run_tpmgen("generate", "--check", "--precision", "double", "--out", str(out))
    assert proc.returncode == 1


def test_byte_identical_across_hash_seeds(tmp_path):
    outs = []
    for seed in ("0", "12345"):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        out = tmp_path / f"seed{seed}"
        proc = run_tpmgen("generate", "--precision", "both", "--out", str(out), env=env)
        assert proc.returncode == 0, proc.stderr
        outs.append(out)
    files_a = sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(outs[1]) for p in outs[1].rglob("*") if p.is_file())
    assert files_a == files_b and files_a
    for rel in files_a:
        assert (outs[0] / rel).read_bytes() == (outs[1] / rel).read_bytes(), rel


def test_failed_generation_leaves_the_folder_as_it_was(tmp_path, rig, monkeypatch):
    out = tmp_path / "c"
    render.generate(rig, out, "double")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}

    def broken(*args, **kwargs):
        raise RuntimeError("template failure in the middle")

    monkeypatch.setattr(render, "build_spec", broken)
    with pytest.raises(RuntimeError):
        render.generate(rig, out, "double")
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".c.")], "temporary folder left behind"


def test_bad_rig_leaves_output_untouched(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("not = [valid\n")
    out = tmp_path / "out"
    proc = run_tpmgen("generate", "--rig", str(bad), "--out", str(out))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "bad.toml" in proc.stderr
    assert not out.exists()


def _compilers():
    found = [cc for cc in ("gcc", "clang-14", "clang") if shutil.which(cc)]
    if "clang-14" in found and "clang" in found:
        found.remove("clang")
    return found


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("cc", _compilers())
def test_compiles_warning_free_with_the_strict_flags(cc, precision, tmp_path):
    src = GENERATED / precision
    for c_file in sorted(src.glob("*.c")):
        obj = tmp_path / (c_file.stem + ".o")
        proc = subprocess.run([cc, *STRICT_FLAGS, "-O2", "-c", str(c_file), "-o", str(obj)],
                              capture_output=True, text=True)
        assert proc.returncode == 0 and not proc.stderr, f"{cc} {c_file.name}: {proc.stderr}"


def _undefined_symbols(obj_dir: Path) -> set[str]:
    out = set()
    for obj in obj_dir.glob("*.o"):
        nm = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout
        out |= {line.split()[-1] for line in nm.splitlines() if line.strip()}
    return out


def _objects(precision: str, tmp_path: Path) -> Path:
    for c_file in sorted((GENERATED / precision).glob("*.c")):
        subprocess.run(["gcc", *STRICT_FLAGS, "-O2", "-c", str(c_file), "-o", str(tmp_path / (c_file.stem + ".o"))],
                       check=True)
    return tmp_path


DOUBLE_LIBM = {"sqrt", "pow", "exp", "log", "sin", "cos", "sincos", "fabs", "floor", "fmin", "fmax", "tan",
               "atan2", "expm1", "log1p"}


def test_float_build_uses_no_double_libm(tmp_path):
    syms = _undefined_symbols(_objects("float", tmp_path))
    assert not (syms & DOUBLE_LIBM), syms & DOUBLE_LIBM
    assert syms & {"sqrtf", "powf"}, syms


def test_no_heap_in_any_object(tmp_path):
    for precision in ("double", "float"):
        d = tmp_path / precision
        d.mkdir()
        syms = _undefined_symbols(_objects(precision, d))
        assert not (syms & {"malloc", "calloc", "realloc", "free"}), syms


def test_no_mutable_globals(tmp_path):
    """Data and bss sections of every object are empty: all state lives in caller structs."""
    objs = _objects("double", tmp_path)
    for obj in objs.glob("*.o"):
        nm = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
        writable = [line for line in nm.splitlines() if re.match(r"^[0-9a-f]+ [BbDd] ", line)]
        assert not writable, f"{obj.name}: {writable}"


def test_header_carries_rig_hash_and_version(rig):
    from tpmgen import __version__

    header = (GENERATED / "double" / "tpm.h").read_text()
    assert f'#define TPM_RIG_HASH "{rig.hash}"' in header
    assert f'#define TPM_GENERATOR_VERSION "{__version__}"' in header
    assert "M_PI" not in "".join(p.read_text() for p in GENERATED.rglob("*.[ch]"))
    assert not re.search(r"\bpowf?\([^,]+, 2(\.0F?)?\)", (GENERATED / "double" / "tpm_formulas.h").read_text())


def test_derived_gains_print_in_place_of_their_sub_expressions(rig):
    """Each derived gain is used by some step formula, and replacing every d-><name> by the
    init's printed sub-expression gives back the formulas printed without derived gains
    (up to parentheses around the replaced text): the same operations in the same order."""
    from tpmgen.codegen.blocks import print_step_block
    from tpmgen.model.formulas import controller_step_blocks
    from tpmgen.codegen.printer import DOUBLE
    import dataclasses

    blocks = controller_step_blocks(rig)
    derived = next(b for b in blocks if b.name == "derived_gains")
    init = {o: code for (_, _, code), o in zip(print_step_block(derived, DOUBLE)["steps"],
                                               (s.name for s in derived.outputs))}
    used = set()
    for b in blocks:
        if b.name == "derived_gains":
            continue
        hoisted = print_step_block(b, DOUBLE)
        plain = print_step_block(dataclasses.replace(b, derived=()), DOUBLE)
        for (_, _, h), (_, _, p) in zip(hoisted["steps"], plain["steps"]):
            for name in re.findall(r"d->(\w+)", h):
                used.add(name)
            back = re.sub(r"d->(\w+)", lambda m: "(" + init[m.group(1)] + ")", h)
            strip = lambda t: re.sub(r"[()\s]", "", t)
            assert strip(back) == strip(p), (b.name, h, p)
    assert used == set(init), set(init) - used
