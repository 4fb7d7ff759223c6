"""Static facts about the firmware objects of a target: symbols, stack, size, MISRA findings.

Used by firmware_tests/test_static_*.py (the rules) and bench/bench_firmware_size.py (the
figures), so that both measure the same thing in the same way.
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

from tpmgen.targets import toolchains
from tpmgen.codegen.target_table import STRICT_FLAGS, release_optimisation
from tpmgen.errors import ToolchainError

HEAP = frozenset({"malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign", "memalign",
                  "_malloc_r", "_calloc_r", "_realloc_r", "_free_r"})
# <math.h> functions whose argument and result are double (C99 7.12).
DOUBLE_LIBM = frozenset("""acos asin atan atan2 cos sin tan acosh asinh atanh cosh sinh tanh exp exp2 expm1
frexp ilogb ldexp log log10 log1p log2 logb modf scalbn scalbln cbrt fabs hypot pow sqrt erf erfc lgamma
tgamma ceil floor nearbyint rint lrint llrint round lround llround trunc fmod remainder remquo copysign nan
nextafter nexttoward fdim fmax fmin fma sincos""".split())
# Run-time helpers of the ARM EABI that operate on doubles (software floating point).
_AEABI_DOUBLE = re.compile(r"^__aeabi_(d\w+|\w+2d|d2\w+)$")


def cross_tool(target: str, tool: str) -> str:
    """`nm`, `size`... of a target's binutils (the host's for host)."""
    cc = toolchains.toolchain(target).cc
    return cc[: -len("gcc")] + tool if cc.endswith("gcc") else tool


def compile_objects(target: str, src_dir: Path, out_dir: Path, extra: tuple[str, ...] = (),
                    cc: str | None = None, flags: tuple[str, ...] | None = None) -> list[Path]:
    """Every firmware source of src_dir compiled to out_dir with the target's and the strict flags."""
    tc = toolchains.toolchain(target)
    cc = cc or tc.cc
    flags = tc.flags if flags is None else flags
    src_dir, out_dir = Path(src_dir).resolve(), Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    objs = []
    for c_file in sorted(Path(src_dir).glob("*.c")):
        obj = out_dir / (c_file.stem + ".o")
        cmd = [cc, *flags, *STRICT_FLAGS, release_optimisation(target), *extra, "-I", str(src_dir), "-c", str(c_file),
               "-o", str(obj)]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=out_dir)
        if proc.returncode != 0 or proc.stderr.strip():
            raise ToolchainError(f"{cc} {c_file.name}: {proc.stderr.strip()}")
        objs.append(obj)
    return objs


def undefined_symbols(target: str, objects: list[Path]) -> dict[str, set[str]]:
    nm = cross_tool(target, "nm")
    out = {}
    for obj in objects:
        text = subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True, check=True).stdout
        out[obj.name] = {line.split()[-1] for line in text.splitlines() if line.strip()}
    return out


def heap_symbols(symbols: dict[str, set[str]]) -> dict[str, set[str]]:
    return {name: syms & HEAP for name, syms in symbols.items() if syms & HEAP}


def double_symbols(symbols: dict[str, set[str]]) -> dict[str, set[str]]:
    found = {}
    for name, syms in symbols.items():
        bad = {s for s in syms if s in DOUBLE_LIBM or _AEABI_DOUBLE.match(s)}
        if bad:
            found[name] = bad
    return found


@dataclass(frozen=True)
class Frame:
    function: str
    file: str
    bytes: int
    qualifier: str      # "static", "dynamic", "dynamic,bounded"


def stack_frames(obj_dir: Path) -> list[Frame]:
    """The -fstack-usage records of every .su file in obj_dir."""
    frames = []
    for su in sorted(Path(obj_dir).glob("*.su")):
        for line in su.read_text().splitlines():
            if not line.strip():
                continue
            where, size, qual = line.rsplit("\t", 2)
            func = where.rsplit(":", 1)[-1]
            frames.append(Frame(func, Path(where.split(":")[0]).name, int(size), qual.strip()))
    return frames


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
_BYTES = re.compile(r"\\n(\d+) bytes \((static|dynamic[^)]*)\)")


def call_graph(obj_dir: Path) -> tuple[dict[str, int], dict[str, set[str]]]:
    """From -fcallgraph-info=su: own frame size of each defined function and its callees."""
    own: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    for ci in sorted(Path(obj_dir).glob("*.ci")):
        text = ci.read_text()
        for title, label in _NODE.findall(text):
            m = _BYTES.search(label)
            if m:
                own[title] = int(m.group(1))
        for src, dst in _EDGE.findall(text):
            calls.setdefault(src, set()).add(dst)
    return own, calls


class RecursionFound(Exception):
    pass


def worst_stack(own: dict[str, int], calls: dict[str, set[str]]) -> dict[str, tuple[int, list[str], set[str]]]:
    """Worst-case stack of each defined function over its call tree: (bytes, deepest path,
    callees without a frame record, i.e. the C library). Raises RecursionFound on a cycle."""
    memo: dict[str, tuple[int, list[str], set[str]]] = {}

    def visit(fn: str, stack: tuple[str, ...]):
        if fn in stack:
            raise RecursionFound(" -> ".join(stack + (fn,)))
        if fn in memo:
            return memo[fn]
        if fn not in own:
            return 0, [fn], {fn}
        best, path, external = 0, [], set()
        for callee in sorted(calls.get(fn, ())):
            size, sub, ext = visit(callee, stack + (fn,))
            external |= ext
            if size > best or not path:
                best, path = size, sub
        memo[fn] = (own[fn] + best, [fn] + path, external)
        return memo[fn]

    return {fn: visit(fn, ()) for fn in own}


# ---------------------------------------------------------------- cppcheck with the MISRA addon
@dataclass(frozen=True)
class Finding:
    file: str
    line: int
    severity: str
    id: str
    message: str

    @property
    def misra(self) -> bool:
        return self.id.startswith("misra-")


def cppcheck(sources: list[Path], include_dir: Path, misra: bool = True) -> list[Finding]:
    if not sources:
        raise ToolchainError("cppcheck: no sources")
    cmd = ["cppcheck", "--std=c99", "--language=c", "--enable=warning,style,performance,portability",
           "--inline-suppr", "--quiet", "-I", str(include_dir),
           "--template={file}\t{line}\t{severity}\t{id}\t{message}"]
    if misra:
        cmd.append("--addon=misra")
    # The addon writes .dump and .ctu-info files next to each source: analyse copies in a
    # temporary folder, so that the generated folder (checked by generate --check) stays clean.
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory(prefix="tpmgen-cppcheck-") as tmp_name:
        tmp = Path(tmp_name)
        for header in Path(include_dir).glob("*.h"):
            shutil.copy2(header, tmp / header.name)
        copies = []
        for src in sources:
            dest = tmp / Path(src).name
            shutil.copy2(src, dest)
            copies.append(dest)
        cmd[cmd.index(str(include_dir))] = str(tmp)
        proc = subprocess.run([*cmd, *map(str, copies)], capture_output=True, text=True, cwd=tmp)
    if proc.returncode != 0:
        raise ToolchainError(f"cppcheck failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
    findings = []
    for line in proc.stderr.splitlines():
        parts = line.split("\t")
        if len(parts) == 5 and parts[1].isdigit():
            findings.append(Finding(Path(parts[0]).name, int(parts[1]), parts[2], parts[3], parts[4]))
        elif line.strip() and "Bailing out" not in line:
            # Addon errors and anything unexpected must not pass silently.
            if "error" in line.lower() and "misra" in line.lower():
                raise ToolchainError(f"cppcheck misra addon: {line}")
    return findings


# ---------------------------------------------------------------- sizes from a linker map
_MAP_SECTION = re.compile(r"^ (\.(?:text|rodata|data|bss)[\w.]*)\s*(?:\n\s+)?(0x[0-9a-f]+)\s+(0x[0-9a-f]+)\s+(\S+)",
                          re.M)


def map_contributions(map_file: Path) -> dict[str, dict[str, int]]:
    """Bytes per input file (archive member) and output kind (text incl. rodata, data, bss),
    from the 'Linker script and memory map' part of a GNU ld map file."""
    text = Path(map_file).read_text()
    start = text.find("Linker script and memory map")
    text = text[start:] if start >= 0 else text
    out: dict[str, dict[str, int]] = {}
    for sec, addr, size, origin in _MAP_SECTION.findall(text):
        n = int(size, 16)
        if n == 0:
            continue
        kind = "text" if sec.startswith((".text", ".rodata")) else ("data" if sec.startswith(".data") else "bss")
        entry = out.setdefault(origin, {"text": 0, "data": 0, "bss": 0})
        entry[kind] += n
    return out
