"""The targets' compilers and emulators: what each needs, where it comes from, how it runs.

One table (TOOLCHAINS) names, per target, the CMake toolchain file in generated_c/toolchains/,
the programs it needs and the Debian package of each, and how a built executable runs
(natively, under qemu-arm, or on the emulated MPS2-AN386 board with semihosting).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from tpmgen.errors import ToolchainError


@dataclass(frozen=True)
class Requirement:
    program: str          # an executable on PATH, or a file path the compiler must find
    package: str          # the Debian package that provides it
    kind: str = "program"  # "program", "file" (absolute path) or "cc-file" (cc -print-file-name)


@dataclass(frozen=True)
class Toolchain:
    target: str
    description: str
    toolchain_file: str                    # relative to the generated folder
    cc: str
    build: tuple[Requirement, ...]         # needed to compile and link
    run: tuple[Requirement, ...]           # needed to execute a built program
    emulator: tuple[str, ...]              # prefix of the command line that runs an executable
    flags: tuple[str, ...]                 # compiler flags of the target (also in the toolchain file)
    bare_metal: bool = False


CMAKE = Requirement("cmake", "cmake")

# Cortex-A9 (Zynq-7000 in cRIO-906x): VFPv3 with the softfp calling convention of
# NI Linux Real-Time's arm-linux-gnueabi userland.
CRIO_FLAGS = ("-mcpu=cortex-a9", "-mfpu=vfpv3", "-mfloat-abi=softfp")
M4F_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")

TOOLCHAINS: dict[str, Toolchain] = {
    "host": Toolchain(
        "host", "this machine's C compiler", "toolchains/host.cmake", "gcc",
        build=(Requirement("gcc", "gcc"), CMAKE), run=(), emulator=(), flags=()),
    "crio": Toolchain(
        "crio", "NI Linux Real-Time ARM (cRIO-906x): arm-linux-gnueabi, Cortex-A9, VFPv3, softfp, static",
        "toolchains/crio.cmake", "arm-linux-gnueabi-gcc",
        build=(Requirement("arm-linux-gnueabi-gcc", "gcc-arm-linux-gnueabi"),
               Requirement("/usr/arm-linux-gnueabi/lib/libc.a", "libc6-dev-armel-cross", "file"), CMAKE),
        run=(Requirement("qemu-arm", "qemu-user"),),
        emulator=("qemu-arm", "-cpu", "cortex-a9", "-L", "/usr/arm-linux-gnueabi"),
        flags=CRIO_FLAGS),
    "cortex-m4f": Toolchain(
        "cortex-m4f", "Cortex-M4F bare metal: arm-none-eabi, Thumb-2, FPv4-SP-D16, hard float",
        "toolchains/cortex-m4f.cmake", "arm-none-eabi-gcc",
        build=(Requirement("arm-none-eabi-gcc", "gcc-arm-none-eabi"),
               Requirement("rdimon.specs", "libnewlib-arm-none-eabi", "cc-file"), CMAKE),
        run=(Requirement("qemu-system-arm", "qemu-system-arm"),),
        emulator=("qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none",
                  "-semihosting-config", "enable=on,target=native", "-kernel"),
        flags=M4F_FLAGS, bare_metal=True),
}


def toolchain(target: str) -> Toolchain:
    try:
        return TOOLCHAINS[target]
    except KeyError:
        raise ToolchainError(f"--target: got {target!r}; expected one of {', '.join(TOOLCHAINS)}") from None


def _present(req: Requirement, cc: str) -> bool:
    if req.kind == "program":
        return shutil.which(req.program) is not None
    if req.kind == "file":
        return Path(req.program).exists()
    if shutil.which(cc) is None:
        return False
    out = subprocess.run([cc, f"-print-file-name={req.program}"], capture_output=True, text=True).stdout.strip()
    return os.path.isabs(out) and Path(out).exists()


def missing(target: str, run: bool = False) -> list[Requirement]:
    tc = toolchain(target)
    reqs = tc.build + (tc.run if run else ())
    return [r for r in reqs if not _present(r, tc.cc)]


def require(target: str, run: bool = False) -> Toolchain:
    """The target's toolchain, or a ToolchainError naming each missing program and its package."""
    gone = missing(target, run)
    if gone:
        what = "; ".join(f"{r.program} (Debian package {r.package})" for r in gone)
        raise ToolchainError(f"--target {target}: missing {what}; install with "
                             f"`apt-get install {' '.join(sorted({r.package for r in gone}))}` "
                             f"or run scripts/install-system-deps.sh as root")
    return toolchain(target)


def compiler_identity(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise ToolchainError(f"C compiler {cc!r} not usable: {exc}") from None
    return out.splitlines()[0] if out else cc


def release_optimisation(target: str) -> str:
    """The release build's optimisation level: bare metal (the Cortex-M4F) for size, as
    flash-limited MCU firmware usually is; the others -O2. The generated CMakeLists.txt and
    the static analysis both take it from here."""
    return "-Os" if target == "cortex-m4f" else "-O2"


def root_context(rig, specs: dict, precision_files) -> dict:
    """Extra data for the files at the top of generated_c/ (CMake project, runner, examples)."""
    from tpmgen.codegen.build import STRICT_FLAGS
    from tpmgen.codegen.pil import runner_context

    spec = next(iter(specs.values()))
    return {
        "c_sources": [name for _, name in precision_files if name.endswith(".c")],
        "precisions": list(specs),
        "strict_flags": list(STRICT_FLAGS),
        "release_optimisation": {"bare_metal": release_optimisation("cortex-m4f"), "other": release_optimisation("crio")},
        "pil": runner_context(spec),
        "toolchains": {name: {"flags": list(tc.flags), "cc": tc.cc, "emulator": list(tc.emulator)}
                       for name, tc in TOOLCHAINS.items()},
        "function_names": [f["name"] for f in spec["functions"]],
        # Cast literals: one source for both precisions, exact in double.
        "home_m": [f"(tpm_real){float(v)!r}" for v in rig.geometry.home_m],
    }


def unavailable(target: str, run: bool = True) -> str | None:
    """Why a target cannot be used here (for tests), or None. As root the dependencies script
    should have installed everything, so a missing tool there is an error, not a reason."""
    gone = missing(target, run)
    if not gone:
        return None
    what = ", ".join(f"{r.program} ({r.package})" for r in gone)
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        raise ToolchainError(f"{target}: missing {what} although running as root "
                             f"(scripts/install-system-deps.sh should have installed it)")
    return f"{target}: missing {what}; not root, so scripts/install-system-deps.sh could not install it"
