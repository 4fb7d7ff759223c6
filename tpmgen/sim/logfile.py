"""The closed-loop log as CSV: what a real rig's logger records, one row per control sample.

Columns (SI units, a header line naming them):
  t_s                       sample time t_k
  then for each axis i = 1, 2, 3 (actuators A, B, C):
  x_ref_<i>_m               joint reference x_d (piston position)
  x_<i>_m                   measured piston position (encoder reading)
  pa_<i>_pa, pb_<i>_pa      measured chamber pressures, absolute (sensor readings, noise included)
  volts_<i>_v               valve command computed from that sample
  fault                     the supervisor's fault code as latched at that sample (0: none yet;
                            from the latching sample on, the code: the valve command on those
                            rows is the safe state, not the controller's law)
Numbers are written with 17 significant digits (doubles round-trip exactly).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tpmgen.errors import InputError
from tpmgen.output import atomic_text_file

AXES = 3


def columns() -> list[str]:
    cols = ["t_s"]
    for i in range(1, AXES + 1):
        cols += [f"x_ref_{i}_m", f"x_{i}_m", f"pa_{i}_pa", f"pb_{i}_pa", f"volts_{i}_v"]
    return cols + ["fault"]


def table(run) -> np.ndarray:
    """(N+1, 17) rows of a tpmgen.sim.loop.Run in the order of columns()."""
    n = run.t.size
    out = np.empty((n, len(columns())))
    out[:, 0] = run.t
    for i in range(AXES):
        c = 1 + 5 * i
        out[:, c] = run.ref[:, i, 0]
        out[:, c + 1] = run.meas[:, i, 0]
        out[:, c + 2] = run.meas[:, i, 1]
        out[:, c + 3] = run.meas[:, i, 2]
        out[:, c + 4] = run.volts[:, i]
    out[:, -1] = fault_per_row(run)
    return out


def fault_per_row(run) -> np.ndarray:
    """(N+1,) the supervisor's latched fault at each sample: 0 before the step that latched
    it (run.fault_step), the code from that step on (a latch holds until a reset)."""
    n = run.t.size
    fault = int(getattr(run, "fault", 0) or 0)
    step = int(getattr(run, "fault_step", -1))
    out = np.zeros(n)
    if fault and step >= 0:
        out[min(step, n):] = float(fault)
    return out


def write(run, path) -> Path:
    """Writes the log (atomically: a partial file never takes the name)."""
    path = Path(path)
    data = table(run)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"--log: {path}: the directory {parent} does not exist")
    with atomic_text_file(path, prefix=".tpmgen-log-", suffix=".csv") as fh:
        fh.write(",".join(columns()) + "\n")
        for row in data:
            fh.write(",".join(f"{v:.17g}" for v in row[:-1]) + f",{int(row[-1])}\n")
    return path


def read(path) -> dict[str, np.ndarray]:
    """A log written by write() (or by a rig with the same columns): column name -> values."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the log ({exc.strerror})") from None
    if not lines or lines[0].strip().split(",") != columns():
        raise InputError(f"{path}: line 1: expected the header {','.join(columns())}")
    try:
        data = np.array([[float(x) for x in line.split(",")] for line in lines[1:] if line.strip()])
    except ValueError as exc:
        raise InputError(f"{path}: not a number ({exc})") from None
    if data.ndim != 2 or data.shape[1] != len(columns()):
        raise InputError(f"{path}: expected {len(columns())} columns in every row")
    return {name: data[:, j] for j, name in enumerate(columns())}
