"""`tpmgen bench`: the firmware's cost beside the reference's, measured in one run.

- instructions per 3-actuator controller step (callgrind, deterministic), on the
  controller's real inputs along the square experiment;
- time per controller step, C driver vs the numpy reference, on the same inputs;
- the closed loop (controller and plant) over the first seconds of the square: firmware
  (one C call) vs the Python loop, and the firmware's speed against real time.
Timings on a shared machine are noisy: quote the ratios.
"""

from __future__ import annotations

import os
import platform
import re
import shutil
import subprocess
import tempfile
import time
from importlib import resources
from pathlib import Path

import numpy as np

from tpmgen.errors import ToolchainError

DRIVER_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off")


def machine_info() -> dict:
    """CPU model, cores, Python, platform and date: the machine a figure was measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "date": time.strftime("%Y-%m-%d %H:%M:%S %z")}


def machine() -> str:
    info = machine_info()
    return f"{info['cpu']}, {info['cores']} cores, Python {info['python']}"


def controller_inputs(rig, fw, n_steps: int = 1800):
    """References and measurements along the square, from the firmware closed loop."""
    from tpmgen.sim.loop import sample_times
    from tpmgen.trajectory import builtin

    path = builtin("square")
    t = sample_times(path, rig)[:n_steps]
    refs = path.joint_references(rig, t)
    logs = fw.simulate(refs, seed=0)
    return refs, logs["meas"]


def _driver(src_dir: Path, tmp: Path) -> Path:
    driver_src = Path(str(resources.files("tpmgen").joinpath("data", "controller_step_driver.c")))
    exe = tmp / "controller_step_driver"
    cmd = ["gcc", *DRIVER_FLAGS, "-I", str(src_dir), "-o", str(exe), str(driver_src),
           *map(str, sorted(src_dir.glob("*.c"))), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ToolchainError(f"building the benchmark driver failed:\n{proc.stderr.strip()}")
    return exe


def controller_step(rig, fw, src_dir: Path) -> dict:
    refs, meas = controller_inputs(rig, fw)
    with tempfile.TemporaryDirectory(prefix="tpmgen-bench-") as tmp_name:
        tmp = Path(tmp_name)
        inputs = tmp / "inputs.bin"
        with inputs.open("wb") as f:
            for r, m in zip(refs, meas):
                f.write(np.ascontiguousarray(r, dtype=np.float64).tobytes())
                f.write(np.ascontiguousarray(m, dtype=np.float64).tobytes())
        exe = _driver(src_dir, tmp)
        instructions = None
        if shutil.which("valgrind"):
            out = tmp / "callgrind.out"
            subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                            "--toggle-collect=tpm_controller_step", str(exe), str(inputs), "1"],
                           check=True, capture_output=True, env=dict(os.environ, LD_BIND_NOW="1"))
            total = int(re.search(r"^summary:\s+(\d+)", out.read_text(), re.M).group(1))
            instructions = total / len(refs)
        run = subprocess.run([str(exe), str(inputs), "50"], capture_output=True, text=True, check=True)
        c_steps, c_seconds = run.stdout.split()[:2]
    from tpmgen.reference.controller import Controller

    ctrl = Controller(rig)
    n_ref = 300
    start = time.perf_counter()
    for k in range(n_ref):
        ctrl.step(refs[k], meas[k])
    ref_per_step = (time.perf_counter() - start) / n_ref
    c_per_step = float(c_seconds) / int(c_steps)
    return {"instructions_per_step": instructions, "steps": len(refs),
            "firmware_s_per_step": c_per_step, "reference_s_per_step": ref_per_step,
            "speedup": ref_per_step / c_per_step, "flags": " ".join(DRIVER_FLAGS)}


def closed_loop(rig, fw, seconds: float = 2.0) -> dict:
    from tpmgen.reference.controller import Controller
    from tpmgen.reference.plant import Plant
    from tpmgen.sim.loop import sample_times
    from tpmgen.trajectory import builtin

    path = builtin("square")
    t = sample_times(path, rig)
    t = t[t <= seconds + 1e-12]
    refs = path.joint_references(rig, t)
    start = time.perf_counter()
    logs = fw.simulate(refs, seed=0)
    fw_wall = time.perf_counter() - start
    ctrl, plant = Controller(rig), Plant(rig, seed=0, pistons_m=refs[0, :, 0])
    start = time.perf_counter()
    for k in range(len(refs)):
        volts = ctrl.step(refs[k], plant.measure())
        if k + 1 < len(refs):
            plant.step(volts)
    ref_wall = time.perf_counter() - start
    simulated = float(t[-1])
    agree = float(np.max(np.abs(logs["state"][-1, :, 0] - plant.state[:, 0])))
    return {"simulated_s": simulated, "firmware_wall_s": fw_wall, "reference_wall_s": ref_wall,
            "firmware_x_realtime": simulated / fw_wall, "firmware_vs_reference": ref_wall / fw_wall,
            "final_piston_difference_m": agree}


def run_all() -> dict:
    from tpmgen import config
    from tpmgen.firmware import Firmware, repo_generated_dir

    rig = config.load_rig()
    fw = Firmware.load("double")
    src = (repo_generated_dir() or fw.path.parent) / "double"
    return {"machine": machine(), "controller_step": controller_step(rig, fw, src),
            "closed_loop": closed_loop(rig, fw)}


def format_results(res: dict) -> str:
    cs, cl = res["controller_step"], res["closed_loop"]
    instr = f"{cs['instructions_per_step']:.0f}" if cs["instructions_per_step"] is not None else "n/a (no valgrind)"
    return "\n".join([
        f"machine: {res['machine']}",
        f"controller step ({cs['steps']} steps of the square, gcc {cs['flags']}):",
        f"  instructions per 3-actuator step (callgrind): {instr}",
        f"  time per step: firmware {cs['firmware_s_per_step'] * 1e6:.2f} us, reference "
        f"{cs['reference_s_per_step'] * 1e6:.0f} us: {cs['speedup']:.0f}x",
        f"closed loop ({cl['simulated_s']:.1f} s of the square):",
        f"  firmware {cl['firmware_wall_s'] * 1e3:.1f} ms ({cl['firmware_x_realtime']:.0f}x real time), "
        f"reference {cl['reference_wall_s']:.2f} s: {cl['firmware_vs_reference']:.0f}x",
        f"  final piston positions agree to {cl['final_piston_difference_m']:.1e} m",
    ])
