"""tpmgen build --target ..., the generated CMake project, and the example 200 Hz loop."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tpmgen.targets import build as targets, toolchains
from tpmgen.errors import ToolchainError

REPO = Path(__file__).resolve().parents[1]
GENERATED = REPO / "generated_c"


def need(target: str) -> None:
    reason = toolchains.unavailable(target, run=True)
    if reason:
        pytest.skip(reason)


def loop_report(text: str) -> dict:
    out = {}
    for line in text.splitlines():
        key, _, rest = line.partition(" ")
        out[key] = [float(v) for v in re.findall(r"[-+0-9.e]+", rest)]
    return out


def test_missing_toolchain_names_program_and_package(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(ToolchainError) as err:
        toolchains.require("cortex-m4f", run=True)
    msg = str(err.value)
    for word in ("arm-none-eabi-gcc", "gcc-arm-none-eabi", "qemu-system-arm", "cmake"):
        assert word in msg, msg
    proc = subprocess.run([sys.executable, "-m", "tpmgen.cli", "build", "--target", "crio", "--precision", "double"],
                          capture_output=True, text=True, cwd=REPO, env={"PATH": str(tmp_path)})
    assert proc.returncode == 2 and "gcc-arm-linux-gnueabi" in proc.stderr and "Traceback" not in proc.stderr


def test_bad_target_and_precision_are_usage_errors():
    from tpmgen.errors import TpmError

    with pytest.raises(TpmError, match="--target"):
        targets.build("arduino", GENERATED, "double", None)
    with pytest.raises(TpmError, match="--precision"):
        targets.build("crio", GENERATED, "half", None)


@pytest.mark.toolchain
def test_cli_build_crio_gives_arm_softfp_static_artifacts(tmp_path):
    need("crio")
    proc = subprocess.run([sys.executable, "-m", "tpmgen.cli", "build", "--target", "crio", "--precision", "double",
                           "--out", str(tmp_path), "--json"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    (build,) = json.loads(proc.stdout)["builds"]
    names = {Path(p).name for p in build["artifacts"]}
    assert {"libtpm_double.a", "libtpm_double.so", "tpm_rt_loop_double", "tpm_vector_runner_double"} <= names
    attrs = subprocess.run(["readelf", "-A", str(tmp_path / "libtpm_double.so")], capture_output=True, text=True).stdout
    assert "Tag_CPU_arch: v7" in attrs and "Tag_FP_arch: VFPv3" in attrs
    assert "Tag_ABI_VFP_args" not in attrs        # softfp: floating-point arguments in core registers
    header = subprocess.run(["readelf", "-lh", str(tmp_path / "tpm_rt_loop_double")], capture_output=True, text=True).stdout
    assert "ARM" in header and "INTERP" not in header                                     # statically linked


@pytest.mark.toolchain
def test_cmake_alone_builds_the_m4f_firmware(tmp_path):
    """The generated folder builds with plain cmake and the shipped toolchain file, no Python."""
    need("cortex-m4f")
    build = tmp_path / "b"
    for cmd in (["cmake", "-S", str(GENERATED), "-B", str(build), "-DTPM_PRECISIONS=float",
                 f"-DCMAKE_TOOLCHAIN_FILE={GENERATED / 'toolchains' / 'cortex-m4f.cmake'}"],
                ["cmake", "--build", str(build), "-j", "2"]):
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    elf = build / "tpm_vector_runner_float.elf"
    attrs = subprocess.run(["arm-none-eabi-readelf", "-A", str(elf)], capture_output=True, text=True).stdout
    assert "Tag_CPU_arch: v7E-M" in attrs and "Tag_THUMB_ISA_use: Thumb-2" in attrs
    assert "Tag_ABI_HardFP_use: SP only" in attrs and "Tag_ABI_VFP_args: VFP registers" in attrs
    assert not (build / "libtpm_float.so").exists()


@pytest.fixture(scope="module")
def host_loop():
    need("host")
    return targets.cross_build("host", GENERATED, "double").rt_loop


def test_rt_loop_tracks_the_circle_on_the_simulated_rig(host_loop):
    proc = subprocess.run([str(host_loop), "--fast", "--seconds", "6"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rep = loop_report(proc.stdout)
    assert rep["steps"] == [1200.0, 1200.0]
    errors = rep["max_piston_error_m"]
    assert len(errors) == 3 and all(0.0 < e < 0.02 for e in errors), errors


def test_rt_loop_keeps_absolute_time(host_loop):
    """100 periods of 5 ms on absolute deadlines take at least 0.5 s, however fast a step is."""
    t0 = time.perf_counter()
    proc = subprocess.run([str(host_loop), "--seconds", "0.5"], capture_output=True, text=True, timeout=60)
    wall = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr
    assert loop_report(proc.stdout)["steps"] == [100.0, 100.0]
    assert wall >= 0.5 - 0.005


def test_rt_loop_rejects_bad_options(host_loop):
    proc = subprocess.run([str(host_loop), "--seconds", "abc"], capture_output=True, text=True)
    assert proc.returncode == 2 and "not a number" in proc.stderr
    proc = subprocess.run([str(host_loop), "--radius", "0.5"], capture_output=True, text=True)
    assert proc.returncode == 2 and "--radius" in proc.stderr


@pytest.mark.toolchain
def test_rt_loop_on_the_crio_matches_the_host(host_loop):
    """The same loop, cross-built for the cRIO and run under qemu-arm: the same numbers."""
    need("crio")
    crio = targets.cross_build("crio", GENERATED, "double").rt_loop
    emu = toolchains.toolchain("crio").emulator
    got = subprocess.run([*emu, str(crio), "--fast", "--seconds", "2"], capture_output=True, text=True, timeout=600)
    ref = subprocess.run([str(host_loop), "--fast", "--seconds", "2"], capture_output=True, text=True, timeout=300)
    assert got.returncode == 0 and ref.returncode == 0, got.stderr + ref.stderr
    assert loop_report(got.stdout)["max_piston_error_m"] == loop_report(ref.stdout)["max_piston_error_m"]
