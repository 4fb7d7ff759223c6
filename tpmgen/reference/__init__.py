"""The numpy oracle: the same methods and semantics as tpmgen.firmware.Firmware.

``Reference(rig)`` evaluates the symbolic layer's expressions with numpy (lambdified, not
retyped) and the controller's orchestration written plainly, equation by equation.
"""

from __future__ import annotations

import numpy as np

from tpmgen.errors import InputError


class Reference:
    """The reference implementation of one rig (default: the embedded default rig)."""

    def __init__(self, rig=None):
        from tpmgen import config

        self.rig = config.load_rig() if rig is None else rig

    # Kinematics (eq 1-19) ----------------------------------------------------
    def ik(self, p) -> np.ndarray:
        from tpmgen.reference.kinematics import kinematics

        return kinematics(self.rig).ik(p)

    def fk(self, q) -> np.ndarray:
        from tpmgen.reference.kinematics import kinematics

        return kinematics(self.rig).fk(q)

    # Actuator (eq 20-30) -----------------------------------------------------
    def flow_function(self, pressure_ratio) -> float:
        from tpmgen.reference.pneumatics import pneumatics

        if not np.isfinite(pressure_ratio) or pressure_ratio < 0:
            raise InputError(f"pressure_ratio: expected a finite number >= 0, got {pressure_ratio!r}")
        return float(pneumatics(self.rig).flow_function(float(pressure_ratio)))

    def rpa_deriv(self, x, u) -> np.ndarray:
        from tpmgen.reference.pneumatics import pneumatics

        return pneumatics(self.rig).rpa_deriv(x, u)

    def rpa_FG(self, x, u) -> tuple[float, float]:
        from tpmgen.reference.pneumatics import pneumatics

        return pneumatics(self.rig).rpa_FG(x, u)

    # Fuzzy (eq 38-46) --------------------------------------------------------
    def stfsmc_ufs(self, k) -> float:
        from tpmgen.reference.fuzzy import stfsmc_ufs

        return stfsmc_ufs(k)

    def it2_reduce(self, lower, upper, alpha) -> tuple[float, float]:
        from tpmgen.reference.fuzzy import it2_reduce

        return it2_reduce(lower, upper, alpha)

    # Controller and plant ----------------------------------------------------
    def controller(self, law: str = "ait2fc-stfsmc", record: bool = False):
        from tpmgen.reference.controller import Controller

        return Controller(self.rig, law=law, record=record)

    def plant(self, pistons_m=None, seed: int = 0):
        from tpmgen.reference.plant import Plant

        return Plant(self.rig, seed=seed, pistons_m=pistons_m)


__all__ = ["Reference"]
