"""Reading a rig's log for identification: the CSV that ``tpmgen simulate --log`` writes
(tpmgen.sim.logfile), or a real rig's logger with the same column names.

Required columns: ``t_s`` and, per axis i = 1, 2, 3, ``volts_<i>_v`` (the valve command sent
at that sample) and ``x_<i>_m`` (the encoder position). Optional: ``pa_<i>_pa`` and
``pb_<i>_pa`` (absolute chamber pressures; without them the fit estimates a reduced set),
``fault`` (the supervisor's fault code as latched at each sample, 0 = none: the fit uses only the
rows before the first nonzero one, the rest being the safe state), ``x_ref_<i>_m`` (ignored). Columns may come in any order; others are
ignored. Rows are one per control sample, at the rig's rate (sampling.control_rate_hz).

A bad log raises InputError with one line naming the file, the row (1 = the header line) and
the column.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tpmgen.errors import InputError

AXES = 3
MAX_LOG_BYTES = 512 * 1024 * 1024
RATE_TOLERANCE = 0.01          # sample interval within 1 % of the rig's control period
MIN_ROWS = 20


def required_columns() -> list[str]:
    return ["t_s"] + [f"{c}_{i}_{u}" for i in range(1, AXES + 1) for c, u in (("volts", "v"), ("x", "m"))]


def pressure_columns() -> list[str]:
    return [f"{c}_{i}_pa" for i in range(1, AXES + 1) for c in ("pa", "pb")]


@dataclass
class Log:
    path: str
    t: np.ndarray              # (N,) s
    volts: np.ndarray          # (N, 3) V
    x: np.ndarray              # (N, 3) m
    pa: np.ndarray | None      # (N, 3) Pa, or None without pressure columns
    pb: np.ndarray | None
    fault: np.ndarray | None = None    # (N,) latched fault code per row, or None without the column

    @property
    def has_pressures(self) -> bool:
        return self.pa is not None

    @property
    def period_s(self) -> float:
        return float(np.median(np.diff(self.t)))

    def slice(self, start: int, stop: int) -> "Log":
        cut = (lambda a: None if a is None else a[start:stop])
        return Log(self.path, self.t[start:stop], self.volts[start:stop], self.x[start:stop], cut(self.pa),
                   cut(self.pb), cut(self.fault))

    def first_fault_row(self) -> int:
        """Index of the first sample with a nonzero fault code (-1: none, or no fault column)."""
        if self.fault is None:
            return -1
        hit = np.flatnonzero(self.fault != 0)
        return int(hit[0]) if hit.size else -1


def read(path, control_period_s: float) -> Log:
    """The log at ``path``, checked: every required column present, every value a finite
    number, time strictly increasing at the rig's control period."""
    from tpmgen.inputs import read_text

    p = Path(path)
    text = read_text(p, "a log CSV file", limit=MAX_LOG_BYTES, error=InputError)
    lines = text.splitlines()
    if not lines:
        raise InputError(f"{p}: row 1: empty file; expected a header line naming the columns {','.join(required_columns())}")
    header = [h.strip() for h in lines[0].split(",")]
    for col in required_columns():
        if col not in header:
            raise InputError(f"{p}: row 1, column {col}: missing; expected the columns {','.join(required_columns())} "
                             "(and pa_<i>_pa, pb_<i>_pa for the full set)")
    pcols = pressure_columns()
    present = [c in header for c in pcols]
    if any(present) and not all(present):
        missing = pcols[present.index(False)]
        raise InputError(f"{p}: row 1, column {missing}: missing; give all six pressure columns or none")
    wanted = required_columns() + (pcols if all(present) else []) + (["fault"] if "fault" in header else [])
    index = {c: header.index(c) for c in wanted}
    rows = [ln for ln in lines[1:]]
    data = np.empty((len(rows), len(wanted)))
    for r, line in enumerate(rows):
        fields = line.split(",")
        if len(fields) != len(header):
            if not line.strip() and r == len(rows) - 1:
                data = data[:r]
                break
            raise InputError(f"{p}: row {r + 2}: {len(fields)} fields; expected {len(header)} (as the header)")
        for j, c in enumerate(wanted):
            s = fields[index[c]].strip()
            try:
                v = float(s)
            except ValueError:
                raise InputError(f"{p}: row {r + 2}, column {c}: {s[:40]!r} is not a number") from None
            if not np.isfinite(v):
                raise InputError(f"{p}: row {r + 2}, column {c}: {s[:40]!r}; expected a finite number")
            data[r, j] = v
    if data.shape[0] < MIN_ROWS:
        raise InputError(f"{p}: row {data.shape[0] + 1}: {data.shape[0]} data rows; expected at least {MIN_ROWS}")
    t = data[:, 0]
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        r = int(bad[0]) + 1
        raise InputError(f"{p}: row {r + 2}, column t_s: {t[r]!r} s after {t[r - 1]!r} s; time must increase")
    off = np.flatnonzero(np.abs(dt - control_period_s) > RATE_TOLERANCE * control_period_s)
    if off.size:
        r = int(off[0]) + 1
        raise InputError(f"{p}: row {r + 2}, column t_s: step {dt[r - 1]:.6g} s; expected the rig's control period "
                         f"{control_period_s:.6g} s (sampling.control_rate_hz {1.0 / control_period_s:.6g})")
    col = {c: data[:, j] for j, c in enumerate(wanted)}
    stack = (lambda name, unit: np.column_stack([col[f"{name}_{i}_{unit}"] for i in range(1, AXES + 1)]))
    has_p = all(present)
    return Log(str(p), t, stack("volts", "v"), stack("x", "m"), stack("pa", "pa") if has_p else None,
               stack("pb", "pa") if has_p else None, col.get("fault"))
