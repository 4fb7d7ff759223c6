"""Controller step cost: instructions per 3-actuator step (callgrind) and time per step of the
firmware (C, -O2) beside the reference (numpy), measured in one run on the same inputs.

    .venv/bin/python bench/bench_firmware.py [--json]

Inputs are the controller's real inputs along the square experiment (references and
measurements logged from the firmware closed loop), so every branch runs as in use.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FLAGS = ["-std=c99", "-O2", "-ffp-contract=off"]


def record_inputs(n_steps: int = 1800):
    from tpmgen import config
    from tpmgen.firmware import Firmware
    from tpmgen.sim.loop import sample_times
    from tpmgen.trajectory import builtin

    rig = config.load_rig()
    path = builtin("square")
    t = sample_times(path, rig)[:n_steps]
    refs = path.joint_references(rig, t)
    logs = Firmware.load("double").simulate(refs, seed=0)
    return rig, refs, logs["meas"]


def build_driver(tmp: Path) -> Path:
    src = REPO / "generated_c" / "double"
    exe = tmp / "driver"
    cmd = ["gcc", *FLAGS, "-I", str(src), "-o", str(exe), str(REPO / "bench" / "controller_step_driver.c"),
           *map(str, sorted(src.glob("*.c"))), "-lm"]
    subprocess.run(cmd, check=True)
    return exe


def callgrind_instructions(exe: Path, inputs: Path, tmp: Path) -> tuple[int, int]:
    """(instructions inside tpm_controller_step, calls) for one pass over the inputs."""
    if shutil.which("valgrind") is None:
        raise SystemExit("valgrind not found (Debian package valgrind)")
    out = tmp / "callgrind.out"
    env = dict(os.environ, LD_BIND_NOW="1")
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                    "--toggle-collect=tpm_controller_step", str(exe), str(inputs), "1"],
                   check=True, capture_output=True, env=env)
    text = out.read_text()
    total = int(re.search(r"^summary:\s+(\d+)", text, re.M).group(1))
    n = int(subprocess.run([str(exe), str(inputs), "1"], capture_output=True, text=True, check=True).stdout.split()[0])
    return total, n


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rig, refs, meas = record_inputs()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        inputs = tmp / "inputs.bin"
        with inputs.open("wb") as f:
            for r, m in zip(refs, meas):
                f.write(np.ascontiguousarray(r, dtype=np.float64).tobytes())
                f.write(np.ascontiguousarray(m, dtype=np.float64).tobytes())
        exe = build_driver(tmp)
        instr, calls = callgrind_instructions(exe, inputs, tmp)
        # Side by side: C time per step (many passes), then the reference on the same inputs.
        out = subprocess.run([str(exe), str(inputs), "50"], capture_output=True, text=True, check=True).stdout.split()
        c_steps, c_seconds = int(out[0]), float(out[1])
    from tpmgen.reference.controller import Controller

    ctrl = Controller(rig)
    n_ref = 300
    start = time.perf_counter()
    for k in range(n_ref):
        ctrl.step(refs[k], meas[k])
    ref_seconds = time.perf_counter() - start
    c_per_step = c_seconds / c_steps
    ref_per_step = ref_seconds / n_ref
    result = {
        "instructions_per_step": instr / calls,
        "steps_profiled": calls,
        "firmware_s_per_step": c_per_step,
        "reference_s_per_step": ref_per_step,
        "speedup": ref_per_step / c_per_step,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
        "compiler": subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0],
        "flags": " ".join(FLAGS),
    }
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        print(f"instructions per 3-actuator step (callgrind, gcc -O2): {result['instructions_per_step']:.0f} "
              f"over {calls} steps")
        print(f"time per step: firmware {c_per_step * 1e6:.3f} us, reference {ref_per_step * 1e6:.1f} us, "
              f"ratio {result['speedup']:.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
