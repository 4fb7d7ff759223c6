"""The targets the generated folder is built for, as data: one table (TOOLCHAINS) names,
per target, the CMake toolchain file in generated_c/toolchains/, the programs it needs and
the Debian package of each, and how a built executable runs (natively, under qemu-arm, or on
the emulated MPS2-AN386 board with semihosting). The renderer writes the CMake files from it;
tpmgen.targets.toolchains probes this machine for it."""

from __future__ import annotations

from dataclasses import dataclass

# The firmware's warning policy (ARCHITECTURE.md); -ffp-contract=off keeps a*b+c unfused,
# as the numpy reference computes it.
STRICT_FLAGS = (
    "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wdouble-promotion",
    "-Wfloat-conversion", "-Werror", "-ffp-contract=off",
)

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


def release_optimisation(target: str) -> str:
    """The release build's optimisation level: bare metal (the Cortex-M4F) for size, as
    flash-limited MCU firmware usually is; the others -O2. The generated CMakeLists.txt and
    the static analysis both take it from here."""
    return "-Os" if target == "cortex-m4f" else "-O2"
