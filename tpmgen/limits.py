"""Documented limits on sizes a command is asked for, checked before anything is allocated.

Each limit bounds memory or time of one command to what a workstation has; docs/cli.md lists
them. The argparse types below turn a value outside its limit into a usage error (exit 2,
one line naming the flag), before a handler runs.
"""

from __future__ import annotations

import argparse
import math

MAX_VERIFY_CASES = 1_000_000          # random vectors per function: ~100 MB of vectors
MAX_RUNS = 100_000                    # robustness / pick-place runs
MAX_TRIALS = 100_000                  # vision repeatability trials
MAX_JOBS = 256                        # worker processes
MAX_SEED = 2**63 - 1                  # numpy's SeedSequence accepts any int >= 0; keep it in 64 bits
MAX_TRAJECTORY_SEGMENTS = 10_000
MAX_TRAJECTORY_DURATION_S = 3600.0    # whole path; at 200 Hz x 10 substeps: 7.2 M plant steps
MIN_SEGMENT_DURATION_S = 1e-3         # one segment; below a few control periods a quintic is a jump


def int_range(lo: int, hi: int, what: str = "a whole number"):
    """An argparse type: an integer in [lo, hi]."""
    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"got {text!r}; expected {what} in [{lo}, {hi}]") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"got {value}; expected {what} in [{lo}, {hi}]")
        return value

    parse.__name__ = "integer"
    return parse


def float_range(lo: float, hi: float, what: str = "a number", lo_open: bool = False):
    """An argparse type: a finite number in [lo, hi] (or (lo, hi] with lo_open)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"got {text!r}; expected {what}") from None
        ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
        if not ok:
            raise argparse.ArgumentTypeError(f"got {text!r}; expected {what} in {'(' if lo_open else '['}{lo}, {hi}]")
        return value

    parse.__name__ = "number"
    return parse


seed = int_range(0, MAX_SEED, "a seed (a whole number)")
jobs = int_range(1, MAX_JOBS, "a number of processes")
runs = int_range(1, MAX_RUNS, "a number of runs")
trials = int_range(1, MAX_TRIALS, "a number of trials")
verify_cases = int_range(1, MAX_VERIFY_CASES, "a number of cases")
