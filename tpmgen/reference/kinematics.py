"""Numpy inverse and forward kinematics, evaluated from the symbolic layer's expressions."""

from __future__ import annotations

import functools

import numpy as np

from tpmgen.errors import InputError, SingularError, UnreachableError
from tpmgen.model import numeric
from tpmgen.config import SINGULAR_RELATIVE_TOLERANCE
from tpmgen.model.formulas import position_kinematics_blocks


def as_vector3(value, name: str) -> np.ndarray:
    """A finite float array of shape (3,) or (N, 3), or an InputError naming the argument."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected numbers, got {value!r}") from None
    if arr.shape[-1:] != (3,) or arr.ndim not in (1, 2):
        raise InputError(f"{name}: expected shape (3,) or (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains NaN or Inf: {arr!r}")
    return arr


class Kinematics:
    """IK (eq 9) and dependency-free FK (eq 17-19) of one rig, vectorised over poses."""

    def __init__(self, rig):
        self.rig = rig
        self.stroke_m = rig.geometry.stroke_m
        # The firmware's blocks (tpm_ik, tpm_fk): the same expressions and common
        # subexpressions, with its operations (tpmgen.model.numeric).
        ik_block, fk_block = position_kinematics_blocks(rig)
        self._ik = numeric.block_function(ik_block)     # U^2 - V (3), then x1 (3)
        self._fk = numeric.block_function(fk_block)     # S, scale, eq 19 radicand, x, y, z

    def _disc(self, x, y, z):
        with np.errstate(invalid="ignore"):     # the x1 of an unreachable pose: sqrt(< 0)
            return self._ik(x, y, z)[:3]

    def _x1(self, x, y, z):
        with np.errstate(invalid="ignore"):
            return self._ik(x, y, z)[3:]

    def ik(self, p) -> np.ndarray:
        """Platform centre (3,) or (N, 3) in m -> piston positions x1 in m; raises on unreachable."""
        p = as_vector3(p, "p")
        q, problem = self.ik_checked(p)
        if problem is not None:
            raise UnreachableError(problem)
        return q

    def reachable(self, p) -> np.ndarray:
        """Per pose: True when the links reach (eq 9) and every piston is inside the stroke."""
        P = np.atleast_2d(as_vector3(p, "p"))
        disc = np.array(np.broadcast_arrays(*self._disc(P[:, 0], P[:, 1], P[:, 2]))).T
        with np.errstate(invalid="ignore"):
            q = np.array(np.broadcast_arrays(*self._x1(P[:, 0], P[:, 1], P[:, 2]))).T
        return np.all(disc >= 0, axis=1) & np.all((q >= 0) & (q <= self.stroke_m), axis=1)

    def ik_checked(self, p: np.ndarray) -> tuple[np.ndarray, str | None]:
        """Like ik, but returns (q, message) with message None when every pose is reachable."""
        P = np.atleast_2d(p)
        disc = np.array(np.broadcast_arrays(*self._disc(P[:, 0], P[:, 1], P[:, 2]))).T
        if np.any(disc < 0):
            i = int(np.argmax(np.any(disc < 0, axis=1)))
            a = int(np.argmax(disc[i] < 0))
            return np.full_like(P, np.nan).reshape(p.shape), (
                f"pose {P[i].tolist()} m is outside the workspace: actuator {a + 1}'s link cannot reach "
                f"(U^2 - V = {disc[i, a]:.3g} m^2 < 0, eq 9)")
        with np.errstate(invalid="ignore"):
            q = np.array(np.broadcast_arrays(*self._x1(P[:, 0], P[:, 1], P[:, 2]))).T
        bad = (q < 0) | (q > self.stroke_m)
        if np.any(bad):
            i = int(np.argmax(np.any(bad, axis=1)))
            a = int(np.argmax(bad[i]))
            return q.reshape(p.shape), (
                f"pose {P[i].tolist()} m needs actuator {a + 1} at {q[i, a] * 1e3:.1f} mm, outside its "
                f"stroke [0, {self.stroke_m * 1e3:.0f}] mm")
        return q.reshape(p.shape), None

    def fk(self, q) -> np.ndarray:
        """Piston positions (3,) or (N, 3) in m -> platform centre in m; raises on singular or invalid."""
        q = as_vector3(q, "q")
        Q = np.atleast_2d(q)
        if np.any((Q < 0) | (Q > self.stroke_m)):
            raise UnreachableError(
                f"piston positions {Q[np.any((Q < 0) | (Q > self.stroke_m), axis=1)][0].tolist()} m "
                f"outside the stroke [0, {self.stroke_m}] m")
        with np.errstate(invalid="ignore", divide="ignore"):
            S, scale, rad, x, y, z = (np.broadcast_to(np.asarray(v, dtype=float), Q.shape[:1])
                                      for v in self._fk(Q[:, 0], Q[:, 1], Q[:, 2]))
        if np.any(np.abs(S) <= SINGULAR_RELATIVE_TOLERANCE * scale):
            raise SingularError(f"piston positions {Q.tolist()} m: S = Q1Q2 + Q2Q3 + Q1Q3 = 0 (singular)")
        if np.any(rad < 0):
            raise UnreachableError(
                f"piston positions {Q[rad < 0][0].tolist()} m: no pose closes the links "
                f"(R1^2 - (x_p - Q1)^2 - y_p^2 < 0, eq 19)")
        out = np.stack([x, y, z], axis=-1)
        return out.reshape(q.shape)


@functools.lru_cache(maxsize=16)
def _kinematics_cached(rig) -> Kinematics:
    return Kinematics(rig)


def kinematics(rig) -> Kinematics:
    """The (cached) kinematics of a rig."""
    return _kinematics_cached(rig)


def home_check(rig) -> str | None:
    """None when the rig's home pose is reachable and inside the stroke, else what is wrong."""
    kin = kinematics(rig)
    home = np.asarray(rig.geometry.home_m, dtype=float)
    q, problem = kin.ik_checked(home)
    if problem is not None:
        return problem
    try:
        back = kin.fk(q)
    except SingularError:
        return f"pose {home.tolist()} m is a singular configuration (S = Q1Q2 + Q2Q3 + Q1Q3 = 0)"
    if not np.allclose(back, home, rtol=0.0, atol=1e-9):
        return f"pose {home.tolist()} m does not come back from forward kinematics (got {back.tolist()} m)"
    return None
