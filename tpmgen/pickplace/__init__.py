"""Vision-guided pick-and-place of moving objects (the paper's Experiment 3, section 6.3.2)."""

from tpmgen.pickplace.cell import CellConfig, Gripper, PickPlaceError
from tpmgen.pickplace.plan import Plan, PlanError, plan_pick_place
from tpmgen.pickplace.run import build, run_many, run_once

__all__ = ["CellConfig", "Gripper", "PickPlaceError", "Plan", "PlanError", "plan_pick_place", "build",
           "run_many", "run_once"]
