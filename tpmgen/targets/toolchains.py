"""The targets' compilers and emulators on this machine: which are present, which are
missing and from which Debian package (the table itself: tpmgen.codegen.target_table)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from tpmgen.codegen.target_table import TOOLCHAINS, Requirement, Toolchain
from tpmgen.errors import ToolchainError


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
