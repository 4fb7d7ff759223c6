"""Firmware figures for docs/benchmarks.md: M4F size, stack, MISRA findings, host instructions per call.

    .venv/bin/python bench/bench_firmware_size.py [--steps N] [--json]

Builds from generated_c/ with the toolchain files (as `tpmgen build --target ...` does),
links a probe program that calls only the controller API on the Cortex-M4F (so that
--gc-sections keeps what the controller needs and nothing else), and counts instructions
with callgrind (deterministic) around single firmware functions in the host vector runner.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
GENERATED = REPO / "generated_c"
sys.path.insert(0, str(REPO))

from tpmgen import config  # noqa: E402
from tpmgen.targets import static_analysis as sa  # noqa: E402
from tpmgen.targets import build as targets, toolchains  # noqa: E402
from tpmgen.codegen.target_table import STRICT_FLAGS, release_optimisation  # noqa: E402

PROBE = r"""
#include "tpm.h"
volatile tpm_real sink;
volatile tpm_real source = (tpm_real)0.1;
static tpm_controller ctrl;
int main(void)
{
    tpm_gains g;
    tpm_real ref[TPM_N_ACTUATORS][4] = {{0}};
    tpm_real meas[TPM_N_ACTUATORS][3] = {{0}};
    tpm_real volts[3];
    int i;
    (void)tpm_gains_default(&g);
    (void)tpm_controller_init(&ctrl, &g, TPM_LAW_AIT2FC_STFSMC);
    for (i = 0; i < TPM_N_ACTUATORS; ++i) {
        ref[i][0] = source;
        meas[i][0] = source;
        meas[i][1] = (tpm_real)3e5;
        meas[i][2] = (tpm_real)3e5;
    }
    (void)tpm_controller_step(&ctrl, (const tpm_real (*)[4])ref, (const tpm_real (*)[3])meas, volts);
    sink = volts[0];
    return 0;
}
"""


def m4f_sizes(work: Path) -> dict:
    cb = targets.cross_build("cortex-m4f", GENERATED, "float")
    size = subprocess.run([sa.cross_tool("cortex-m4f", "size"), str(cb.static_library)], capture_output=True,
                          text=True, check=True).stdout
    modules = {}
    for line in size.splitlines()[1:]:
        parts = line.split()
        modules[re.sub(r"\.c\.obj.*", "", parts[5])] = {"text": int(parts[0]), "data": int(parts[1]), "bss": int(parts[2])}
    probe_c = work / "probe.c"
    probe_c.write_text(PROBE)
    elf, mapfile = work / "probe.elf", work / "probe.map"
    tc = toolchains.toolchain("cortex-m4f")
    cmd = [tc.cc, *tc.flags, *STRICT_FLAGS, release_optimisation("cortex-m4f"), "-ffunction-sections", "-fdata-sections", "-nostartfiles",
           "-I", str(GENERATED / "float"), str(probe_c), str(GENERATED / "cortex-m4f" / "startup_mps2_an386.c"),
           str(cb.static_library), "-lm", f"-T{GENERATED / 'cortex-m4f' / 'mps2_an386.ld'}",
           "-Wl,--gc-sections", f"-Wl,-Map={mapfile}", "-o", str(elf)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    contrib = sa.map_contributions(mapfile)
    firmware = {"text": 0, "data": 0, "bss": 0}
    libc = {"text": 0, "data": 0, "bss": 0}
    for origin, sizes in contrib.items():
        dest = firmware if "libtpm_float.a" in origin else (libc if re.search(r"lib(m|c|gcc|c_nano)\.a", origin) else None)
        if dest is not None:
            for k in dest:
                dest[k] += sizes[k]
    return {"modules": modules, "library_total": {k: sum(m[k] for m in modules.values()) for k in ("text", "data", "bss")},
            "controller_firmware": firmware, "controller_libm_libc": libc}


def stack_and_misra(work: Path) -> dict:
    out = {}
    for target, precision in (("cortex-m4f", "float"), ("crio", "double")):
        d = work / f"su-{target}-{precision}"
        sa.compile_objects(target, GENERATED / precision, d, extra=("-fstack-usage", "-fcallgraph-info=su"))
        frames = sorted(sa.stack_frames(d), key=lambda f: -f.bytes)
        own, calls = sa.call_graph(d)
        chains = sa.worst_stack(own, calls)
        public = sorted(((v[0], k, v[1]) for k, v in chains.items() if k.startswith("tpm_") and not k.startswith("tpm__")),
                        reverse=True)
        out[f"{target}/{precision}"] = {
            "worst_frames": [(f.function, f.bytes) for f in frames[:5]],
            "worst_chain": {"bytes": public[0][0], "function": public[0][1], "path": [p.split(":")[-1] for p in public[0][2]]},
            "controller_step_chain": chains.get("tpm_controller_step", (None,))[0],
            "all_static": all(f.qualifier == "static" for f in frames),
        }
    for precision in ("double", "float"):
        findings = sa.cppcheck(sorted((GENERATED / precision).glob("*.c")), GENERATED / precision)
        misra = [f for f in findings if f.misra]
        out[f"misra/{precision}"] = {"findings": len(misra), "other_style": len(findings) - len(misra),
                                     "errors": sum(f.severity == "error" for f in findings),
                                     "by_rule": Counter(f.id.replace("misra-c2012-", "") for f in misra).most_common()}
    return out


def instructions(steps: int, work: Path, laws=()) -> dict:
    """Callgrind Ir per call of a few functions, the closed loop driven through the host runner."""
    from tpmgen.hostbuild import compile_shared
    from tpmgen.targets.pil import TargetFirmware
    from tpmgen.firmware import _read_int_macros

    rig = config.load_rig()
    home = np.asarray(rig.geometry.home_m)
    out = {}
    for precision in ("double", "float"):
        runner = targets.cross_build("host", GENERATED, precision).runner
        header = GENERATED / precision / "tpm.h"
        lib = compile_shared(GENERATED / precision, f"tpm_{precision}")
        cases = [(fn, None) for fn in ("tpm_controller_step", "tpm_plant_step", "tpm_ik_rates", "tpm_ik", "tpm_fk")]
        cases += [("tpm_controller_step", law) for law in laws]
        for fn, law in cases:
            cg = work / f"cg-{precision}-{fn}-{law}.out"
            argv = ["valgrind", "--tool=callgrind", f"--toggle-collect={fn}", f"--callgrind-out-file={cg}", str(runner)]
            with TargetFirmware(lib, precision, _read_int_macros(header), argv, targets._spec_hash(header),
                                timeout_s=600, compare_host=False) as fw:
                ctrl = fw.controller() if law is None else fw.controller(law)
                plant = fw.plant(fw.ik(home), seed=1)
                for k in range(steps):
                    t = k * rig.control_period_s
                    p = home + [0.03 * np.sin(t), 0.03 * (1 - np.cos(t)), 0.0]
                    v = [0.03 * np.cos(t), 0.03 * np.sin(t), 0.0]
                    a = [-0.03 * np.sin(t), 0.03 * np.cos(t), 0.0]
                    j = [-0.03 * np.cos(t), -0.03 * np.sin(t), 0.0]
                    ref = fw.ik_rates(p, v, a, j)
                    q = fw.ik(p)
                    fw.fk(q)
                    plant.step(ctrl.step(ref, plant.measure()))
                fw.close()
            summary = re.search(r"^summary:\s+(\d+)", cg.read_text(), re.M) or re.search(r"^totals:\s+(\d+)", cg.read_text(), re.M)
            out[f"{precision}/{fn}" + ("" if law is None else f"/{law}")] = int(summary.group(1)) / steps
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--laws", nargs="*", default=[], help="also count tpm_controller_step with each of these laws")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        result = {"m4f": m4f_sizes(work), "static": stack_and_misra(work), "host_instructions_per_call": instructions(args.steps, work, args.laws)}
    if args.json:
        print(json.dumps(result, indent=1, sort_keys=True))
    else:
        m = result["m4f"]
        print("M4F controller (firmware objects):", m["controller_firmware"], " libm/libc:", m["controller_libm_libc"])
        print("M4F whole library:", m["library_total"])
        for k, v in result["static"].items():
            print(k, v)
        for k, v in result["host_instructions_per_call"].items():
            print(f"{k}: {v:.0f} instructions per call")
    return 0


if __name__ == "__main__":
    sys.exit(main())
