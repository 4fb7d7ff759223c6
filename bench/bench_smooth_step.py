"""Instructions per 3-actuator controller step of each law (both AIT2FC-STFSMC laws, the SMC, the PID) (callgrind, x86-64,
gcc -O2 -ffp-contract=off, the driver of `tpmgen bench` with the law's code), each on the
measurements of its own firmware closed loop along the square (default rig).

    .venv/bin/python bench/bench_smooth_step.py
"""

import os
import re
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from tpmgen import config
from tpmgen.firmware import Firmware
from tpmgen.sim.loop import sample_times
from tpmgen.trajectory import builtin

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "generated_c" / "double"
LAWS = (("ait2fc-stfsmc", "TPM_LAW_AIT2FC_STFSMC"), ("ait2fc-stfsmc-smooth", "TPM_LAW_AIT2FC_STFSMC_SMOOTH"),
        ("smc", "TPM_LAW_SMC"), ("pid", "TPM_LAW_PID"))

if __name__ == "__main__":
    rig = config.load_rig("default")
    fw = Firmware.load("double")
    path = builtin("square")
    refs = path.joint_references(rig, sample_times(path, rig)[:1800])
    driver = (REPO / "tpmgen" / "data" / "controller_step_driver.c").read_text()
    with tempfile.TemporaryDirectory(prefix="tpmgen-smooth-step-") as tmp_name:
        tmp = Path(tmp_name)
        for law, code in LAWS:
            meas = fw.simulate(refs, seed=0, law=law)["meas"]
            inputs = tmp / f"{law}.bin"
            with inputs.open("wb") as f:
                for r, m in zip(refs, meas):
                    f.write(np.ascontiguousarray(r, dtype=np.float64).tobytes())
                    f.write(np.ascontiguousarray(m, dtype=np.float64).tobytes())
            src = tmp / f"{law}.c"
            src.write_text(driver.replace("TPM_LAW_AIT2FC_STFSMC)", code + ")"))
            exe = tmp / law
            subprocess.run(["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-I", str(SRC), "-o", str(exe), str(src),
                            *map(str, sorted(SRC.glob("*.c"))), "-lm"], check=True)
            out = tmp / f"{law}.callgrind"
            subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                            "--toggle-collect=tpm_controller_step", str(exe), str(inputs), "1"],
                           check=True, capture_output=True, env=dict(os.environ, LD_BIND_NOW="1"))
            total = int(re.search(r"^summary:\s+(\d+)", out.read_text(), re.M).group(1))
            print(f"{law}: {total / len(refs):.0f} instructions per 3-actuator step ({len(refs)} steps)")
