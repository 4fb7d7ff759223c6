"""The emulated (target, precision) pairs of the verify tests. Each pair is one xdist group,
so one worker runs every test that reads its summary, and the conftest's `emulated_verify`
computes it once there (targets.verify on the emulator takes most of a minute)."""

from __future__ import annotations

import pytest

EMULATED = [("crio", "double"), ("crio", "float"), ("cortex-m4f", "float")]
EMULATED_CASES = 1000


def emulated_params() -> list:
    return [pytest.param(t, p, marks=pytest.mark.xdist_group(f"emulated-verify-{t}-{p}")) for t, p in EMULATED]
