"""Rendering the templates into a self-contained C folder, atomically and deterministically."""

from __future__ import annotations

import filecmp
import os
import shutil
import tempfile
from importlib import resources
from pathlib import Path

import jinja2

from tpmgen.codegen.printer import PRECISIONS
from tpmgen.codegen.spec import build_spec
from tpmgen.errors import TpmError

# Per-precision sources: template -> output name.
PRECISION_FILES = (
    ("tpm.h.j2", "tpm.h"),
    ("tpm_internal.h.j2", "tpm_internal.h"),
    ("tpm_formulas.h.j2", "tpm_formulas.h"),
    ("tpm_formulas.c.j2", "tpm_formulas.c"),
    ("tpm_util.c.j2", "tpm_util.c"),
    ("tpm_kinematics.c.j2", "tpm_kinematics.c"),
    ("tpm_pneumatics.c.j2", "tpm_pneumatics.c"),
    ("tpm_plant.c.j2", "tpm_plant.c"),
    ("tpm_fuzzy.c.j2", "tpm_fuzzy.c"),
    ("tpm_controller.c.j2", "tpm_controller.c"),
    ("tpm_supervisor.c.j2", "tpm_supervisor.c"),
    ("tpm_sim.c.j2", "tpm_sim.c"),
    # -- command link and on-target trajectory (pick-and-place): new templates below --
    ("tpm_command.c.j2", "tpm_command.c"),
    ("tpm_trajectory.c.j2", "tpm_trajectory.c"),
)
# Files at the top of the output folder, rendered once with both precisions' specs.
# The build system, toolchain files, test-vector runner, bare-metal startup and examples.
ROOT_FILES: tuple[tuple[str, str], ...] = (
    ("README.md.j2", "README.md"),
    ("CMakeLists.txt.j2", "CMakeLists.txt"),
    ("toolchains/host.cmake.j2", "toolchains/host.cmake"),
    ("toolchains/crio.cmake.j2", "toolchains/crio.cmake"),
    ("toolchains/cortex-m4f.cmake.j2", "toolchains/cortex-m4f.cmake"),
    ("pil/tpm_vector_runner.c.j2", "pil/tpm_vector_runner.c"),
    ("cortex-m4f/startup_mps2_an386.c.j2", "cortex-m4f/startup_mps2_an386.c"),
    ("cortex-m4f/mps2_an386.ld.j2", "cortex-m4f/mps2_an386.ld"),
    ("examples/tpm_hw.h.j2", "examples/tpm_hw.h"),
    ("examples/tpm_hw_sim.c.j2", "examples/tpm_hw_sim.c"),
    ("examples/tpm_rt_loop.c.j2", "examples/tpm_rt_loop.c"),
)


def template_dir() -> Path:
    return Path(str(resources.files("tpmgen._templates")))


def environment(precision: str) -> jinja2.Environment:
    prec = PRECISIONS[precision]
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(template_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=False,
        lstrip_blocks=False,
        autoescape=False,
    )
    env.filters["lit"] = prec.literal
    env.globals["fsuffix"] = "f" if prec.name == "float" else ""
    return env


def precisions_for(option: str) -> tuple[str, ...]:
    if option == "both":
        return ("double", "float")
    if option in PRECISIONS:
        return (option,)
    raise TpmError(f"--precision: got {option!r}; expected double, float or both")


def render_tree(rig, precision_option: str, dest: Path) -> list[Path]:
    """Renders everything into ``dest`` (which must be empty); returns the files written."""
    written = []
    specs = {}
    for precision in precisions_for(precision_option):
        spec = build_spec(rig, precision)
        specs[precision] = spec
        env = environment(precision)
        sub = dest / precision
        sub.mkdir(parents=True, exist_ok=True)
        for template, name in PRECISION_FILES:
            text = env.get_template(template).render(spec=spec)
            path = sub / name
            path.write_text(_normalise(text), encoding="utf-8")
            written.append(path)
    env = environment("double")
    from tpmgen.codegen.toolchains import root_context

    extra = root_context(rig, specs, PRECISION_FILES)
    for template, name in ROOT_FILES:
        text = env.get_template(template).render(specs=specs, spec=next(iter(specs.values())), **extra)
        path = dest / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(_normalise(text), encoding="utf-8")
        written.append(path)
    return written


def _normalise(text: str) -> str:
    """No trailing spaces, exactly one final newline: stable bytes."""
    lines = [line.rstrip() for line in text.splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    return "\n".join(lines) + "\n"


def generate(rig, out_dir: Path, precision_option: str = "both") -> list[Path]:
    """Renders into a temporary sibling folder, then swaps it in: an error leaves out_dir as it was."""
    out_dir = Path(out_dir)
    parent = out_dir.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=parent))
    try:
        render_tree(rig, precision_option, tmp)
        old = None
        if out_dir.exists():
            old = parent / f".{out_dir.name}.old.{os.getpid()}"
            os.replace(out_dir, old)
        os.replace(tmp, out_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return sorted(p for p in out_dir.rglob("*") if p.is_file())


def check(rig, out_dir: Path, precision_option: str = "both") -> list[str]:
    """Differences between out_dir and what would be generated (empty when current)."""
    out_dir = Path(out_dir)
    with tempfile.TemporaryDirectory(prefix="tpmgen-check-") as tmp:
        fresh = Path(tmp)
        render_tree(rig, precision_option, fresh)
        problems = []
        fresh_files = {p.relative_to(fresh) for p in fresh.rglob("*") if p.is_file()}
        have_files = {p.relative_to(out_dir) for p in out_dir.rglob("*") if p.is_file()} if out_dir.exists() else set()
        for rel in sorted(fresh_files - have_files):
            problems.append(f"missing: {out_dir / rel}")
        for rel in sorted(have_files - fresh_files):
            if rel.parts[0] in precisions_for(precision_option) or len(rel.parts) == 1:
                problems.append(f"not generated (stale or foreign): {out_dir / rel}")
        for rel in sorted(fresh_files & have_files):
            if not filecmp.cmp(fresh / rel, out_dir / rel, shallow=False):
                problems.append(f"differs: {out_dir / rel}")
        return problems
