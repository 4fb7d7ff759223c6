"""Static rules on the cross-compiled firmware objects: heap, double symbols, stack, MISRA, warnings."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from tpmgen.targets import static_analysis as sa
from tpmgen.targets import toolchains
from tpmgen.codegen.target_table import STRICT_FLAGS

REPO = Path(__file__).resolve().parents[1]
GENERATED = REPO / "generated_c"
STACK_LIMIT = 512   # bytes per function frame (the target)
CROSS = [("crio", "double"), ("crio", "float"), ("cortex-m4f", "float"), ("cortex-m4f", "double")]


def need(target: str) -> None:
    reason = toolchains.unavailable(target, run=False)
    if reason:
        pytest.skip(reason)


@pytest.fixture(scope="module")
def objects(tmp_path_factory):
    """Each target's firmware objects, built once with -fstack-usage and the call-graph info."""
    cache = {}

    def get(target: str, precision: str) -> list[Path]:
        need(target)
        if (target, precision) not in cache:
            out = tmp_path_factory.mktemp(f"{target}-{precision}")
            cache[target, precision] = sa.compile_objects(target, GENERATED / precision, out,
                                                          extra=("-fstack-usage", "-fcallgraph-info=su"))
        return cache[target, precision]

    return get


@pytest.mark.toolchain
@pytest.mark.parametrize("target,precision", CROSS)
def test_no_heap_in_any_cross_object(objects, target, precision):
    syms = sa.undefined_symbols(target, objects(target, precision))
    assert syms, "nm found no objects"
    assert not sa.heap_symbols(syms)


@pytest.mark.toolchain
def test_single_precision_m4f_object_has_no_double_symbol(objects):
    syms = sa.undefined_symbols("cortex-m4f", objects("cortex-m4f", "float"))
    assert not sa.double_symbols(syms), sa.double_symbols(syms)
    assert set().union(*syms.values()) & {"sqrtf", "powf", "expf", "logf", "sinf", "cosf"}


@pytest.mark.toolchain
def test_the_double_check_detects_software_double(objects):
    """Control: the double build on the M4F does call libgcc's soft-float and double libm."""
    found = sa.double_symbols(sa.undefined_symbols("cortex-m4f", objects("cortex-m4f", "double")))
    names = set().union(*found.values())
    assert any(n.startswith("__aeabi_d") for n in names) and names & sa.DOUBLE_LIBM


@pytest.mark.toolchain
@pytest.mark.parametrize("target,precision", [("cortex-m4f", "float"), ("crio", "double")])
def test_stack_per_function_within_limit_and_static(objects, target, precision):
    objs = objects(target, precision)
    frames = sa.stack_frames(objs[0].parent)
    defined = {f.function for f in frames}
    assert {"tpm_controller_step", "tpm_plant_step", "tpm_ik"} <= defined
    dynamic = [f for f in frames if f.qualifier != "static"]
    assert not dynamic, dynamic          # no VLA, no alloca: the frame size is the worst case
    worst = max(frames, key=lambda f: f.bytes)
    assert worst.bytes <= STACK_LIMIT, worst


@pytest.mark.toolchain
def test_call_graph_has_no_recursion(objects):
    own, calls = sa.call_graph(objects("cortex-m4f", "float")[0].parent)
    worst = sa.worst_stack(own, calls)         # raises RecursionFound on a cycle
    public = {fn: w for fn, w in worst.items() if fn.startswith("tpm_") and not fn.startswith("tpm__")}
    assert "tpm_sim_run" in public
    # The libm calls are the only callees without a frame record.
    external = set().union(*(w[2] for w in public.values()))
    assert all(not e.startswith("tpm_") for e in external), external


def test_worst_stack_finds_the_deepest_path_and_recursion():
    own = {"a": 10, "b": 20, "c": 5}
    calls = {"a": {"b", "c"}, "b": {"sqrtf"}}
    worst = sa.worst_stack(own, calls)
    assert worst["a"][0] == 30 and worst["a"][1] == ["a", "b", "sqrtf"] and worst["a"][2] == {"sqrtf"}
    with pytest.raises(sa.RecursionFound):
        sa.worst_stack({"x": 1, "y": 1}, {"x": {"y"}, "y": {"x"}})


# ---------------------------------------------------------------- cppcheck and the MISRA addon
def need_cppcheck():
    if shutil.which("cppcheck") is None:
        reason = toolchains.unavailable("host", run=False)
        pytest.skip("cppcheck (Debian package cppcheck) not installed" + (f"; {reason}" if reason else ""))


@pytest.mark.toolchain
@pytest.mark.parametrize("precision", ["double", "float"])
def test_cppcheck_with_misra_reports_no_error_or_warning(precision):
    need_cppcheck()
    findings = sa.cppcheck(sorted((GENERATED / precision).glob("*.c")), GENERATED / precision)
    bad = [f for f in findings if f.severity in ("error", "warning")]
    assert not bad, bad
    # The addon ran: its rule ids appear.
    assert any(f.misra for f in findings)
    # Every MISRA finding is a recorded deviation (docs/misra-deviations.md): its rule has a
    # reason there, and no file has more findings of a rule than recorded.
    from tpmgen.targets import misra_record

    problems = misra_record.not_in_record(misra_record.counts({precision: findings}),
                                          (REPO / "docs" / "misra-deviations.md").read_text())
    assert not problems, "not in docs/misra-deviations.md:\n" + "\n".join(problems)


def test_misra_record_catches_a_new_finding():
    """The record's check itself: a finding of an unrecorded rule, and one more of a recorded
    rule in a file, are both reported; the recorded ones are not."""
    from tpmgen.targets import misra_record

    text = (REPO / "docs" / "misra-deviations.md").read_text()
    reasons, recorded = misra_record.parse(text)
    assert reasons and recorded
    (key, n), = list(recorded.items())[:1]
    assert misra_record.not_in_record(misra_record.Counter({key: n}), text) == []
    assert misra_record.not_in_record(misra_record.Counter({key: n + 1}), text)
    assert misra_record.not_in_record(misra_record.Counter({("double", "tpm_supervisor.c", "21.3"): 1}), text)


@pytest.mark.toolchain
def test_cppcheck_control_finds_an_error_and_a_misra_violation(tmp_path):
    need_cppcheck()
    src = tmp_path / "bad.c"
    src.write_text("int f(int i)\n{\n    int a[2];\n    a[3] = i;\n    goto out;\nout:\n    return a[0];\n}\n")
    findings = sa.cppcheck([src], tmp_path)
    assert any(f.severity == "error" for f in findings), findings
    assert any(f.id == "misra-c2012-15.1" for f in findings), findings   # goto


# ---------------------------------------------------------------- warning-free cross compilers
ROOT_SOURCES = {   # generated C outside the precision folders: (file, extra flags, targets)
    "pil/tpm_vector_runner.c": ("host", "crio", "cortex-m4f"),
    "examples/tpm_rt_loop.c": ("host", "crio"),
    "examples/tpm_hw_sim.c": ("host", "crio", "cortex-m4f"),
    "cortex-m4f/startup_mps2_an386.c": ("cortex-m4f",),
    "examples/tpm_m4f_loop.c": ("cortex-m4f",),
}


def _clang_cross(target: str) -> list[str] | None:
    clang = shutil.which("clang-14") or shutil.which("clang")
    if clang is None:
        return None
    if target == "crio":
        return [clang, "--target=arm-linux-gnueabi", "-mcpu=cortex-a9", "-mfpu=vfpv3", "-mfloat-abi=softfp",
                "--sysroot=/usr/arm-linux-gnueabi", "-isystem", "/usr/arm-linux-gnueabi/include"]
    if target == "cortex-m4f":
        return [clang, "--target=thumbv7em-none-eabihf", "-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard",
                "-isystem", "/usr/lib/arm-none-eabi/include"]
    return [clang]


@pytest.mark.toolchain
@pytest.mark.parametrize("target", ["crio", "cortex-m4f"])
@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_cross_compilers_warning_free(target, compiler, tmp_path):
    need(target)
    tc = toolchains.toolchain(target)
    cmd = [tc.cc, *tc.flags] if compiler == "gcc" else _clang_cross(target)
    if cmd is None:
        pytest.skip("clang not installed")
    precisions = ["float"] if target == "cortex-m4f" else ["double", "float"]
    jobs = [(GENERATED / p / c.name, GENERATED / p) for p in precisions for c in sorted((GENERATED / p).glob("*.c"))]
    jobs += [(GENERATED / rel, GENERATED / precisions[0]) for rel, ts in ROOT_SOURCES.items() if target in ts]
    for src, inc in jobs:
        extra = ["-DTPM_SEMIHOSTING=1"] if target == "cortex-m4f" else []
        proc = subprocess.run([*cmd, *STRICT_FLAGS, *extra, "-O2", "-I", str(inc), "-I", str(GENERATED / "examples"),
                               "-c", str(src), "-o", str(tmp_path / "x.o")], capture_output=True, text=True)
        assert proc.returncode == 0 and not proc.stderr, f"{' '.join(cmd[:2])} {src}: {proc.stderr}"


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_host_compilers_warning_free_on_runner_and_examples(cc, tmp_path):
    cmd = _clang_cross("host") if cc == "clang" else [shutil.which("gcc")]
    if not cmd or cmd[0] is None:
        pytest.skip(f"{cc} not installed")
    for rel, ts in ROOT_SOURCES.items():
        if "host" not in ts:
            continue
        for precision in ("double", "float"):
            proc = subprocess.run([*cmd, *STRICT_FLAGS, "-O2", "-I", str(GENERATED / precision), "-I",
                                   str(GENERATED / "examples"), "-c", str(GENERATED / rel), "-o", str(tmp_path / "x.o")],
                                  capture_output=True, text=True)
            assert proc.returncode == 0 and not proc.stderr, f"{cc} {rel} ({precision}): {proc.stderr}"
