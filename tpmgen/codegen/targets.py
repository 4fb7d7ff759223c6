"""Build and verification targets: the host now; cross targets are added here."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

from tpmgen.errors import TpmError, ToolchainError

TARGETS = ("host", "crio", "cortex-m4f")


def build(target: str, src_root: Path, precision: str, out_dir: Path | None) -> dict:
    from tpmgen.codegen.build import compile_shared

    if target != "host":
        raise ToolchainError(f"--target {target}: cross builds are not available in this version")
    lib = compile_shared(Path(src_root) / precision, f"tpm_{precision}")
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        dest = out_dir / lib.name
        shutil.copy2(lib, dest)
        lib = dest
    return {"target": target, "precision": precision, "artifact": str(lib)}


def verify(target: str, rig, precision: str, cases: int = 10000) -> dict:
    from tpmgen.codegen.verify import verify_host
    from tpmgen.firmware import Firmware

    if cases < 1:
        raise TpmError(f"--cases: got {cases}; expected at least 1")
    if target != "host":
        raise ToolchainError(f"--target {target}: emulated verification is not available in this version")
    fw = Firmware.load(precision)
    results = verify_host(rig, fw, cases=cases)
    return {
        "target": target, "precision": precision,
        "cases": sum(r.cases for r in results),
        "max_abs_err": max(r.max_abs_err for r in results),
        "max_rel_err": max(r.max_rel_err for r in results),
        "passed": all(r.passed for r in results),
        "signals": [dataclasses.asdict(r) for r in results],
    }
