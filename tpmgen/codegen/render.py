"""Rendering the templates into a self-contained C folder, atomically and deterministically."""

from __future__ import annotations

import errno
import filecmp
import functools
import hashlib
import json
import os
import re
import shutil
import tempfile
from importlib import resources
from pathlib import Path

import jinja2

from tpmgen.codegen.format import format_c_files
from tpmgen.codegen.printer import PRECISIONS, minmax_c
from tpmgen.codegen.proof import entry_points as proof_entry_points
from tpmgen.codegen.root_files import root_context
from tpmgen.codegen.spec import build_spec
from tpmgen.errors import TpmError

# Per-precision sources: template -> output name.
PRECISION_FILES = (
    ("tpm.h.j2", "tpm.h"),
    ("tpm_internal.h.j2", "tpm_internal.h"),
    ("tpm_km.h.j2", "tpm_km.h"),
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
    ("examples/tpm_m4f_loop.c.j2", "examples/tpm_m4f_loop.c"),
    ("proof/tpm_proof.c.j2", "proof/tpm_proof.c"),
)


def template_dir() -> Path:
    return Path(str(resources.files("tpmgen._templates")))


def environment(precision: str) -> jinja2.Environment:
    """The jinja2 environment of ``precision``, one per process and template folder, so that
    the templates are compiled once (jinja2 reloads a template whose file changed)."""
    return _environment(precision, str(template_dir()))


@functools.lru_cache(maxsize=8)
def _environment(precision: str, template_root: str) -> jinja2.Environment:
    prec = PRECISIONS[precision]
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(template_root),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=False,
        lstrip_blocks=False,
        autoescape=False,
    )
    env.filters["lit"] = prec.literal
    env.globals["fsuffix"] = "f" if prec.name == "float" else ""
    env.globals["minmax_c"] = minmax_c("tpm_real")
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
            _step()
            path.write_text(_normalise(text), encoding="utf-8")
            written.append(path)
    env = environment("double")
    extra = root_context(rig, specs, PRECISION_FILES)
    extra["proof"] = proof_entry_points()
    for template, name in ROOT_FILES:
        text = env.get_template(template).render(specs=specs, spec=next(iter(specs.values())), **extra)
        path = dest / name
        path.parent.mkdir(parents=True, exist_ok=True)
        _step()
        path.write_text(_normalise(text), encoding="utf-8")
        written.append(path)
    format_c_files(written)
    return written


def _normalise(text: str) -> str:
    """No trailing spaces, exactly one final newline: stable bytes."""
    lines = [line.rstrip() for line in text.splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    return "\n".join(lines) + "\n"


MANIFEST_NAME = ".tpmgen-manifest.json"
MANIFEST_FORMAT = "tpmgen-generate-manifest"
_TEMP_RE = re.compile(r"^\.(?P<name>.+)\.tpmgen-(?P<kind>new|old)-(?P<pid>\d+)-[^/]*$")
_RENAME_EXCHANGE = 2            # renameat2 flag (Linux >= 3.15)

# Called with a step counter before every change generate makes to the file system (tests
# stop the process at chosen steps); None in normal use.
_STEP_HOOK = None
_steps = 0


def _step() -> None:
    global _steps
    _steps += 1
    if _STEP_HOOK is not None:
        _STEP_HOOK(_steps)


def generated_paths() -> set[Path]:
    """Every path (relative to the output folder) that generate can write, for any precision."""
    paths = {Path(prec) / name for prec in PRECISIONS for _, name in PRECISION_FILES}
    return paths | {Path(name) for _, name in ROOT_FILES}


def _in_scope(rel: Path, precisions: tuple[str, ...]) -> bool:
    """Whether a generated file belongs to a run for ``precisions`` (its folder, or the root files)."""
    return rel.parts[0] in precisions or rel.parts[0] not in PRECISIONS


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_manifest(out_dir: Path) -> set[Path] | None:
    """The files a previous generate wrote into out_dir, or None when it has no manifest."""
    path = Path(out_dir) / MANIFEST_NAME
    if not path.is_file() or path.is_symlink():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        files = data["files"] if data.get("format") == MANIFEST_FORMAT else None
        rels = {Path(rel) for rel in files}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        raise TpmError(f"{path}: unreadable generate manifest; move it away (and the files it listed) "
                       "or choose another --out") from None
    if any(r.is_absolute() or ".." in r.parts or not r.parts for r in rels):
        raise TpmError(f"{path}: the generate manifest lists a path outside its folder; refusing to use it")
    return rels


def _legacy_owned(out_dir: Path) -> set[Path]:
    """A folder from before manifests: generated paths whose file says it came from tpmgen."""
    owned = set()
    for rel in generated_paths():
        path = out_dir / rel
        try:
            if path.is_file() and not path.is_symlink():
                with open(path, "rb") as fh:
                    if b"tpmgen" in fh.read(600):
                        owned.add(rel)
        except OSError:
            continue
    return owned


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(out_dir: Path) -> list[Path]:
    """Removes temporary folders of earlier runs for out_dir whose process is gone; returns them.

    An old tree left by a run killed between its two renames (only where the atomic exchange
    is unavailable) is put back in place when out_dir is missing."""
    out_dir = Path(out_dir)
    parent = out_dir.parent
    removed = []
    try:
        entries = list(parent.iterdir())
    except OSError:
        return removed
    for entry in sorted(entries):
        m = _TEMP_RE.match(entry.name)
        if not m or m["name"] != out_dir.name or not entry.is_dir() or entry.is_symlink():
            continue
        if _pid_alive(int(m["pid"])) and int(m["pid"]) != os.getpid():
            continue
        if m["kind"] == "old" and not out_dir.exists():
            os.rename(entry, out_dir)
            continue
        _remove_tree(entry)
        removed.append(entry)
    return removed


def _remove_tree(path: Path) -> None:
    """rmtree with a step before each removal (removes only what is inside ``path``)."""
    for root, dirs, files in os.walk(path, topdown=False):
        for name in files:
            _step()
            os.unlink(os.path.join(root, name))
        for name in dirs:
            full = os.path.join(root, name)
            _step()
            if os.path.islink(full):
                os.unlink(full)
            else:
                os.rmdir(full)
    _step()
    os.rmdir(path)


def _exchange(a: Path, b: Path) -> bool:
    """Swaps two paths in one step (renameat2 RENAME_EXCHANGE); False where unsupported."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(a), None, str(b))


def _carry(src: Path, dst: Path) -> None:
    """Puts an existing entry into the new tree: a hard link (the same file), else a copy."""
    if src.is_dir() and not src.is_symlink():
        dst.mkdir(exist_ok=True)
        shutil.copystat(src, dst)
        return
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)


def _output_folder(out_dir: Path) -> Path:
    """out_dir made absolute (through a symlink to its folder), checked to be usable."""
    out = Path(os.path.abspath(out_dir))
    if out.is_symlink() and out.is_dir():
        out = out.resolve()
    if out.exists() and not out.is_dir():
        raise TpmError(f"--out: {out} is a file, not a folder; expected a folder (or a path that does not exist)")
    probe = out.parent
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        raise TpmError(f"--out: {probe} is a file, so {out} cannot be created; expected a folder path")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TpmError(f"--out: cannot create {out.parent} ({exc.strerror}); expected a writable folder") from None
    for folder in ([out.parent, out] if out.is_dir() else [out.parent]):
        try:                      # read-only, immutable, /proc: refused before rendering
            os.rmdir(tempfile.mkdtemp(prefix=".tpmgen-probe-", dir=folder))
        except OSError as exc:
            raise TpmError(f"--out: cannot write in {folder} ({exc.strerror}); expected a writable folder") from None
    return out


def generate(rig, out_dir: Path, precision_option: str = "both") -> list[Path]:
    """Renders into a temporary sibling folder, then swaps it in with one atomic exchange.

    A kill at any moment leaves either the old folder or the new one whole. The new folder
    holds the fresh files, every entry of the old one that this run does not own (a user's
    files, the other precision's folder) as the same files (hard links), and a manifest
    (``.tpmgen-manifest.json``) of the files generate wrote. Only files in the previous
    manifest are ever replaced or dropped; a foreign file where a generated one belongs is
    refused. Temporary folders of killed runs are removed by the next run.
    """
    precisions = precisions_for(precision_option)
    out = _output_folder(Path(out_dir))
    parent = out.parent
    clean_stale(out)
    owned_old: set[Path] = set()
    if out.is_dir():
        manifest = read_manifest(out)
        owned_old = manifest if manifest is not None else _legacy_owned(out)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tpmgen-new-{os.getpid()}-", dir=parent))
    except OSError as exc:
        raise TpmError(f"--out: cannot write in {parent} ({exc.strerror}); expected a writable folder") from None
    swapped = False
    try:
        written = render_tree(rig, precision_option, tmp)
        fresh = {p.relative_to(tmp) for p in written}
        kept: set[Path] = set()
        if out.is_dir():
            for rel in sorted(fresh):
                target = out / rel
                if (target.exists() or target.is_symlink()) and rel not in owned_old:
                    raise TpmError(f"--out: {target} exists and was not written by tpmgen generate (it is not in "
                                   f"{MANIFEST_NAME}); move it away or choose another --out")
                for anc in rel.parents:
                    a = out / anc
                    if anc != Path(".") and (a.is_symlink() or (a.exists() and not a.is_dir())):
                        raise TpmError(f"--out: {a} is not a folder, but generate writes {rel} under it; "
                                       "move it away or choose another --out")
            for root, dirs, files in os.walk(out):
                for name in sorted(dirs) + sorted(files):
                    src = Path(root) / name
                    rel = src.relative_to(out)
                    if rel == Path(MANIFEST_NAME) or rel in fresh:
                        continue
                    if rel in owned_old:
                        if _in_scope(rel, precisions):
                            continue          # a file an earlier run generated that this one no longer does
                        kept.add(rel)         # the other precision's generated files stay, and stay owned
                    _step()
                    _carry(src, tmp / rel)
                dirs[:] = [d for d in dirs if not (Path(root) / d).is_symlink()]
        files = {str(rel.as_posix()): _sha256(tmp / rel) for rel in sorted(fresh | kept)}
        _step()
        (tmp / MANIFEST_NAME).write_text(json.dumps(
            {"format": MANIFEST_FORMAT, "version": 1, "rig": rig.name, "rig_hash": rig.hash,
             "precisions": list(precisions), "files": dict(sorted(files.items()))},
            indent=1, sort_keys=True) + "\n", encoding="utf-8")
        mode = (out.stat().st_mode & 0o7777) if out.is_dir() else (0o777 & ~_umask())
        os.chmod(tmp, mode)
        _step()
        if out.is_dir():
            if not _exchange(tmp, out):
                # No atomic exchange here: two renames, and clean_stale puts the old tree back
                # if a kill falls between them.
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.tpmgen-old-{os.getpid()}-", dir=parent))
                os.rmdir(old)
                os.rename(out, old)
                _step()
                os.rename(tmp, out)
                tmp = old
        else:
            os.rename(tmp, out)
        swapped = True
        if tmp.exists():
            _remove_tree(tmp)        # the old tree; the foreign files in it live on in out (same files)
    except BaseException:
        if not swapped and tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    return sorted(out / rel for rel in fresh)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check(rig, out_dir: Path, precision_option: str = "both") -> list[str]:
    """Differences between out_dir and what would be generated (empty when current)."""
    out_dir = Path(out_dir)
    with tempfile.TemporaryDirectory(prefix="tpmgen-check-") as tmp:
        fresh = Path(tmp)
        render_tree(rig, precision_option, fresh)
        problems = []
        fresh_files = {p.relative_to(fresh) for p in fresh.rglob("*") if p.is_file()}
        have_files = {p.relative_to(out_dir) for p in out_dir.rglob("*") if p.is_file()} if out_dir.exists() else set()
        have_files.discard(Path(MANIFEST_NAME))
        for rel in sorted(fresh_files - have_files):
            problems.append(f"missing: {out_dir / rel}")
        for rel in sorted(have_files - fresh_files):
            if rel.parts[0] in precisions_for(precision_option) or len(rel.parts) == 1:
                problems.append(f"not generated (stale or foreign): {out_dir / rel}")
        for rel in sorted(fresh_files & have_files):
            if not filecmp.cmp(fresh / rel, out_dir / rel, shallow=False):
                problems.append(f"differs: {out_dir / rel}")
        return problems
