"""The data of the files at the top of generated_c/ (CMake project, runner, examples)."""

from __future__ import annotations

from tpmgen.codegen.runner import runner_context
from tpmgen.codegen.target_table import STRICT_FLAGS, TOOLCHAINS, release_optimisation


def root_context(rig, specs: dict, precision_files) -> dict:
    """Extra data for the files at the top of generated_c/ (CMake project, runner, examples)."""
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
