"""Numpy evaluation of the actuator model (eq 20-24) and its linearization (eq 28-30)."""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp

from tpmgen.errors import InputError
from tpmgen.model import numeric
from tpmgen.symbolic import pneumatics as sp_pn


def _as_state(x, n: int, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected numbers, got {x!r}") from None
    if arr.shape[-1:] != (n,):
        raise InputError(f"{name}: expected shape ({n},) or (N, {n}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains NaN or Inf")
    return arr


def check_actuator_state(rig, x: np.ndarray, name: str = "x") -> None:
    """Pressures must be positive and the piston inside its stroke for eq 20 to apply."""
    X = np.atleast_2d(x)
    if np.any(X[:, 2:4] <= 0):
        raise InputError(f"{name}: chamber pressures must be > 0 Pa (absolute), got {X[:, 2:4].tolist()}")
    if np.any((X[:, 0] < 0) | (X[:, 0] > rig.geometry.stroke_m)):
        raise InputError(f"{name}: piston position must be in [0, {rig.geometry.stroke_m}] m, got {X[:, 0].tolist()}")


def check_plausible_state(rig, x) -> None:
    """tpm_rpa_deriv's and tpm_rpa_FG's check beyond eq 20's domain (check_actuator_state): the
    speed and both chamber pressures within the supervisor's plausibility limits (V_MAX, P_MIN,
    P_MAX), so that no operation of eq 20-30 overflows (docs/proof.md)."""
    from tpmgen.symbolic.supervisor import limit_values

    X = np.atleast_2d(_as_state(x, 4, "x"))
    lim = limit_values(rig)
    if np.any(np.abs(X[:, 1]) > lim["V_MAX"]):
        raise InputError(f"x: piston speed must be within +-{lim['V_MAX']} m/s (the supervisor's V_MAX), "
                         f"got {X[:, 1].tolist()}")
    P = X[:, 2:4]
    if np.any((P < lim["P_MIN"]) | (P > lim["P_MAX"])):
        raise InputError(f"x: chamber pressures must be in [{lim['P_MIN']}, {lim['P_MAX']}] Pa (the supervisor's "
                         f"P_MIN, P_MAX), got {P.tolist()}")


def _unused_branches():
    """numpy evaluates every branch of a lambdified Piecewise and then selects; the subsonic
    branch of eq 21 is sqrt of a negative number where it is not selected (pr > 1), and
    log1p(-1) = -inf at pr = 0. Those values are discarded, so their warnings are noise."""
    return np.errstate(invalid="ignore", divide="ignore")


def _as_opening(u) -> np.ndarray:
    arr = np.asarray(u, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > 1):
        raise InputError(f"u: expected a valve opening in [-1, 1], got {u!r}")
    return arr


class Pneumatics:
    """eq 20-30 of one rig, lambdified from the symbolic layer."""

    def __init__(self, rig):
        from tpmgen.model.formulas import actuator_blocks

        self.rig = rig
        consts = sp_pn.constants(rig)
        self.constants = consts
        # The flow function, eq 20 and F, G: the firmware's blocks of these formulas (the same
        # expressions, constants and common subexpressions), with its operations
        # (tpmgen.model.numeric): tpm_flow_function, tpm_rpa_deriv, tpm_rpa_FG and the
        # controller's model F, G give the same numbers in double.
        blocks = {b.name: b for b in actuator_blocks(rig)}
        subsonic = numeric.block_function(blocks["flow_subsonic_expr"])
        called = {sp_pn.flow_subsonic_fn.__name__: lambda p: subsonic(p)[0]}
        self._flow = numeric.block_function(blocks["flow_expr"], functions=called)
        self._deriv = numeric.block_function(blocks["rpa_deriv_expr"])
        self._FG = numeric.block_function(blocks["rpa_FG_expr"])
        # xreplace, not subs: the same numbers in, without subs' slow matching on Piecewise.
        # 17 digits: the default 15 would round derived constants (2/k, Ck, C0) to ~1e-15
        # relative. (The host-only rates of tpmgen.sim.cvodes; no C mirrors them.)
        values = {sym: sp.Float(v, 17) for sym, v in consts.items()}

        def num(e):
            return e.xreplace(values)

        self._plant = sp.lambdify((*sp_pn.PLANT_STATE, sp_pn.volts),
                                  [num(e) for e in sp_pn.plant_derivative()], "numpy")
        self._stick = sp.lambdify(sp_pn.STATE, num(sp_pn.stick_condition()), "numpy")

    def flow_function(self, pressure_ratio):
        """f~(pr) of eq 21 with its guards."""
        r = np.asarray(pressure_ratio, dtype=float)
        with _unused_branches():
            value = self._flow(r)[0]
        return np.broadcast_to(np.asarray(value, dtype=float), r.shape).copy() if r.ndim else float(value)

    def rpa_deriv(self, x, u) -> np.ndarray:
        """eq 20 with eq 24: x = [x1, x2, Pa, Pb] (m, m/s, Pa, Pa), u in [-1, 1] -> x'."""
        x = _as_state(x, 4, "x")
        check_actuator_state(self.rig, x)
        uu = _as_opening(u)
        X = np.atleast_2d(x)
        with _unused_branches():
            rates = self._deriv(X[:, 0], X[:, 1], X[:, 2], X[:, 3], uu)
        out = np.array(np.broadcast_arrays(*rates), dtype=float).T
        return out.reshape(x.shape)

    def rpa_FG(self, x, u) -> tuple:
        """F and G of eq 28-30 for the valve branch of sign(u) (u = 0: the u >= 0 branch)."""
        x = _as_state(x, 4, "x")
        check_actuator_state(self.rig, x)
        uu = _as_opening(u)
        X = np.atleast_2d(x)
        with _unused_branches():
            FG = self._FG(X[:, 0], X[:, 1], X[:, 2], X[:, 3], uu)
        F, G = (np.broadcast_to(np.asarray(v, dtype=float), X.shape[:1]) for v in FG)
        if x.ndim == 1:
            return float(F[0]), float(G[0])
        return F.copy(), G.copy()

    def plant_rates(self, state: np.ndarray, volts: np.ndarray) -> np.ndarray:
        """Time derivative of the simulated actuators' states (N, 6) at held voltages (N,)."""
        s = state
        with _unused_branches():
            rates = self._plant(s[:, 0], s[:, 1], s[:, 2], s[:, 3], s[:, 4], s[:, 5], volts)
        return np.array(np.broadcast_arrays(*rates), dtype=float).T

    def sticks(self, state: np.ndarray) -> np.ndarray:
        s = state
        return np.asarray(self._stick(s[:, 0], s[:, 1], s[:, 2], s[:, 3]), dtype=bool)


@functools.lru_cache(maxsize=16)
def _cached(rig) -> Pneumatics:
    return Pneumatics(rig)


def pneumatics(rig) -> Pneumatics:
    # Keyed by the rig without its controller (eq 20-30 do not read it): rigs that differ in
    # their controller alone share one lambdified model.
    import dataclasses

    return _cached(dataclasses.replace(rig, controller=None))
