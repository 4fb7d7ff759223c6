"""Vision-guided pick-and-place of moving objects (the paper's Experiment 3, section 6.3.2).

The public names below are imported lazily, so that importing ``tpmgen.pickplace.commands``
(for the command line) loads neither sympy nor OpenCV.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "CellConfig": "cell", "Gripper": "cell", "PickPlaceError": "cell",
    "Plan": "plan", "PlanError": "plan", "plan_pick_place": "plan",
    "build": "run", "run_many": "run", "run_once": "run",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'tpmgen.pickplace' has no attribute {name!r}")
    return getattr(importlib.import_module(f"tpmgen.pickplace.{module}"), name)
