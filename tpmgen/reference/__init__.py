"""The numpy oracle: the same methods and semantics as tpmgen.firmware.Firmware.

``Reference(rig)`` evaluates the symbolic layer's expressions with numpy (lambdified, not
retyped) and the controller's orchestration written plainly, equation by equation.
"""

from __future__ import annotations

import numpy as np

from tpmgen.errors import InputError


class Reference:
    """The reference implementation of one rig.

    ``rig``: a loaded ``tpmgen.config.Rig``, the path of a rig TOML file, or None for the
    embedded default rig (as ``Firmware.load(rig=...)``). A bad path or file raises
    ``tpmgen.ConfigError``."""

    def __init__(self, rig=None):
        from tpmgen import config

        self.rig = config.as_rig(rig)

    # Kinematics (eq 1-19) ----------------------------------------------------
    def ik(self, p) -> np.ndarray:
        """Platform centre p (3,) or (N, 3) in m -> piston positions (m); raises
        UnreachableError outside the workspace or the stroke."""
        from tpmgen.reference.kinematics import kinematics

        return kinematics(self.rig).ik(p)

    def fk(self, q) -> np.ndarray:
        """Piston positions q (3,) or (N, 3) in m -> platform centre (m); raises SingularError
        or UnreachableError."""
        from tpmgen.reference.kinematics import kinematics

        return kinematics(self.rig).fk(q)

    # Actuator (eq 20-30) -----------------------------------------------------
    def flow_function(self, pressure_ratio) -> float:
        """f~(pr) of eq 21 for a pressure ratio pr >= 0 (dimensionless)."""
        from tpmgen.reference.pneumatics import pneumatics

        if not np.isfinite(pressure_ratio) or pressure_ratio < 0:
            raise InputError(f"pressure_ratio: expected a finite number >= 0, got {pressure_ratio!r}")
        return float(pneumatics(self.rig).flow_function(float(pressure_ratio)))

    def rpa_deriv(self, x, u) -> np.ndarray:
        """eq 20, 24 of one actuator: x = [x1 (m), x2 (m/s), Pa (Pa), Pb (Pa)], u in [-1, 1]
        (spool opening) -> [x1', x2', Pa', Pb'] in m/s, m/s^2, Pa/s, Pa/s."""
        from tpmgen.reference.pneumatics import check_plausible_state, pneumatics

        check_plausible_state(self.rig, x)
        return pneumatics(self.rig).rpa_deriv(x, u)

    def rpa_FG(self, x, u) -> tuple[float, float]:
        """eq 29-30: F (m/s^3) and G (m/s^3 per unit opening) of x''' = F + G u at state x."""
        from tpmgen.reference.pneumatics import check_plausible_state, pneumatics

        check_plausible_state(self.rig, x)
        return pneumatics(self.rig).rpa_FG(x, u)

    # Fuzzy (eq 38-46) --------------------------------------------------------
    def stfsmc_ufs(self, k) -> float:
        """u_fs(k) of eq 44-46 for the rig's compensator layout (dimensionless; k is saturated
        to [-1, 1])."""
        from tpmgen.reference.fuzzy import stfsmc_ufs

        return stfsmc_ufs(k, self.rig)

    def it2_reduce(self, lower, upper, alpha) -> tuple[float, float]:
        """Exact Karnik-Mendel type reduction (eq 40) of the rig's M rule firings ``lower`` <=
        ``upper`` (M each, as the firmware's TPM_N_RULES) with consequents ``alpha`` (M, 2)
        or (M,): (y_l, y_r); another count raises InputError, as Firmware.it2_reduce does."""
        from tpmgen.reference.fuzzy import it2_reduce

        m = self.rig.controller.ait2fc.rules
        for name, value in (("lower", lower), ("upper", upper)):
            if np.shape(value) != (m,):
                raise InputError(f"{name}: expected {m} rule grades (the rig's rules), got shape {np.shape(value)}")
        if np.shape(alpha) not in ((m,), (m, 2)):
            raise InputError(f"alpha: expected shape ({m}, 2) or ({m},), got {np.shape(alpha)}")
        return it2_reduce(lower, upper, alpha)

    # Controller and plant ----------------------------------------------------
    def controller(self, law: str = "ait2fc-stfsmc", record: bool = False):
        """A controller of ``law`` (ait2fc-stfsmc, pid, smc) with the rig's gains;
        ``.step(ref (3, 4), meas (3, 3)) -> volts (3,)``."""
        from tpmgen.reference.controller import Controller

        return Controller(self.rig, law=law, record=record)

    def plant(self, pistons_m=None, seed: int = 0):
        """The simulated manipulator, starting at rest at ``pistons_m`` (m; default: home),
        with sensor noise seeded by ``seed``."""
        from tpmgen.reference.plant import Plant

        return Plant(self.rig, seed=seed, pistons_m=pistons_m)


__all__ = ["Reference"]
