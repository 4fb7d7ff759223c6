"""Cartesian paths for the platform centre and the joint references they imply.

A path is a start point and straight segments. Each segment is traversed with quintic time
scaling, s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 with tau = (t - t_k) / T_k, so velocity and
acceleration are zero at both ends of every segment (the platform stops at every corner).
Because dq/dt = J(p) dp/dt and d2q/dt2 = J dp2/dt2 + (dJ/dt) dp/dt, the joint references
then also start and end each segment at rest with zero acceleration, as section 6 of the
paper asks of "each RPA". Jerk is not continuous at the segment joints.

Joint references come from the symbolic layer's differentiated inverse kinematics
(``tpmgen.symbolic.kinematics.inverse_rates_from_root``) with the rig's constants, as the firmware's
tpm_ik_rates with its checks and blocks (``tpmgen.reference.ik_rates``) evaluated with the
printed C's operations (``tpmgen.model.numeric.block_function``): the double firmware's
values to the last bit.

Times before 0 hold the start; times after ``duration_s`` hold the final point (rates 0).
At a joint between segments the later segment is used (right-continuous).

Trajectory files (TOML) have exactly the keys ``start`` and ``[[segment]]`` tables with
``to`` and ``duration_s``; segments are numbered from 1 in messages (``segment[2]`` is the
second ``[[segment]]`` table), as the paper numbers them.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np

from tpmgen.errors import TrajectoryError
from tpmgen.symbolic import kinematics as sk
from tpmgen.model import numeric

# Check density: Cartesian spacing between samples at the segment's fastest point. The
# piston position as a function of distance along a line has |d2q/dlambda2| of order
# 1 / R1 (a few per metre for the default rig), so a stroke excursion between two samples
# is at most h^2/8 |q''| ~ 0.1 um: far below the encoder's resolution.
CHECK_SPACING_M = 0.5e-3
CHECK_MIN_SAMPLES = 200
# Peak of ds/dtau for the quintic: 15/8 at tau = 1/2.
QUINTIC_PEAK_RATE = 15.0 / 8.0
# FK(IK(p)) must return p to this tolerance on every check sample.
ROUND_TRIP_TOLERANCE_M = 1e-9

BUILTIN_NAMES = ("square", "star")
AXES = "xyz"


# --------------------------------------------------------------------------- quintic


def quintic(tau):
    """s(tau) and its first three derivatives with respect to tau, tau clipped to [0, 1]."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    ddds = 60.0 * (1.0 - 6.0 * tau + 6.0 * t2)
    return s, ds, dds, ddds


# --------------------------------------------------------------------------- path


@dataclass(frozen=True)
class Segment:
    to: tuple[float, float, float]
    duration_s: float


@dataclass(frozen=True)
class Margins:
    """Closest approach of each actuator to its stroke ends over a path (m), and when (s)."""
    to_zero_m: np.ndarray        # (3,) min x1
    to_end_m: np.ndarray         # (3,) min (stroke - x1)
    t_to_zero_s: np.ndarray      # (3,)
    t_to_end_s: np.ndarray       # (3,)
    samples: int

    @property
    def min_m(self) -> np.ndarray:
        """(3,) the smaller of the two margins per actuator."""
        return np.minimum(self.to_zero_m, self.to_end_m)

    def as_dict(self) -> dict:
        return {
            "to_zero_m": self.to_zero_m.tolist(), "to_end_m": self.to_end_m.tolist(),
            "t_to_zero_s": self.t_to_zero_s.tolist(), "t_to_end_s": self.t_to_end_s.tolist(),
            "min_m": self.min_m.tolist(), "samples": self.samples,
        }


@dataclass(frozen=True)
class Path:
    """A start point and straight segments with quintic time scaling (SI units)."""
    start: tuple[float, float, float]
    segments: tuple[Segment, ...]
    name: str = field(default="<path>", compare=False)

    def __post_init__(self):
        start = _vector3(self.start, self.name, "start")
        if not self.segments:
            raise TrajectoryError(f"{self.name}: segment: no segments; expected at least one")
        from tpmgen.limits import MAX_TRAJECTORY_DURATION_S, MAX_TRAJECTORY_SEGMENTS

        if len(self.segments) > MAX_TRAJECTORY_SEGMENTS:
            raise TrajectoryError(f"{self.name}: segment: {len(self.segments)} segments; expected at most "
                                  f"{MAX_TRAJECTORY_SEGMENTS}")
        segs = []
        for i, seg in enumerate(self.segments, start=1):
            to = _vector3(seg.to, self.name, f"segment[{i}].to")
            d = _duration(seg.duration_s, self.name, f"segment[{i}].duration_s")
            segs.append(Segment(to, d))
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "segments", tuple(segs))
        pts = np.array([start] + [s.to for s in segs], dtype=float)
        object.__setattr__(self, "_points", pts)
        object.__setattr__(self, "_t0", np.concatenate([[0.0], np.cumsum([s.duration_s for s in segs])]))
        if self._t0[-1] > MAX_TRAJECTORY_DURATION_S:
            raise TrajectoryError(f"{self.name}: segment: the durations add up to {self._t0[-1]:.6g} s; expected "
                                  f"at most {MAX_TRAJECTORY_DURATION_S} s in all")

    # ---------------------------------------------------------------- construction

    @classmethod
    def from_file(cls, path) -> "Path":
        """Reads and validates a trajectory file; TrajectoryError names the file, key and value."""
        from tpmgen.inputs import read_bytes

        name = str(path)
        text = read_bytes(FsPath(path), f"a trajectory TOML file (or one of {', '.join(BUILTIN_NAMES)})",
                          error=TrajectoryError)      # size-capped; no FIFO or device
        try:
            data = tomllib.loads(text.decode("utf-8"))
        except UnicodeDecodeError as exc:
            raise TrajectoryError(f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except tomllib.TOMLDecodeError as exc:
            raise TrajectoryError(f"{name}: TOML syntax error: {exc}") from None
        return cls.from_dict(data, name)

    @classmethod
    def from_dict(cls, data: dict, name: str = "<trajectory>") -> "Path":
        """A path from parsed TOML data with the file's schema."""
        unknown = sorted(set(data) - {"start", "segment"})
        if unknown:
            raise TrajectoryError(f"{name}: {unknown[0]}: unknown key (value {data[unknown[0]]!r}); "
                                  "expected only 'start' and [[segment]] tables")
        if "start" not in data:
            raise TrajectoryError(f"{name}: start: missing; expected start = [x, y, z] in m")
        if "segment" not in data:
            raise TrajectoryError(f"{name}: segment: missing; expected at least one [[segment]] table")
        raw = data["segment"]
        if not isinstance(raw, list) or not all(isinstance(s, dict) for s in raw):
            raise TrajectoryError(f"{name}: segment: got {raw!r}; expected [[segment]] tables")
        if not raw:
            raise TrajectoryError(f"{name}: segment: no segments; expected at least one [[segment]] table")
        from tpmgen.limits import MAX_TRAJECTORY_SEGMENTS

        if len(raw) > MAX_TRAJECTORY_SEGMENTS:
            raise TrajectoryError(f"{name}: segment: {len(raw)} segments; expected at most {MAX_TRAJECTORY_SEGMENTS}")
        segs = []
        for i, s in enumerate(raw, start=1):
            key = f"segment[{i}]"
            extra = sorted(set(s) - {"to", "duration_s"})
            if extra:
                raise TrajectoryError(f"{name}: {key}.{extra[0]}: unknown key (value {s[extra[0]]!r}); "
                                      "expected only 'to' and 'duration_s'")
            for k in ("to", "duration_s"):
                if k not in s:
                    what = "to = [x, y, z] in m" if k == "to" else "duration_s = a number of seconds > 0"
                    raise TrajectoryError(f"{name}: {key}.{k}: missing; expected {what}")
            segs.append(Segment(_vector3(s["to"], name, f"{key}.to"),
                                _duration(s["duration_s"], name, f"{key}.duration_s")))
        return cls(_vector3(data["start"], name, "start"), tuple(segs), name=name)

    # ---------------------------------------------------------------- evaluation

    @property
    def duration_s(self) -> float:
        return float(self._t0[-1])

    @property
    def corners(self) -> np.ndarray:
        """(n_segments + 1, 3): the start and every segment's end point."""
        return self._points.copy()

    @property
    def segment_start_times_s(self) -> np.ndarray:
        """(n_segments + 1,): when each segment starts, then the path's end."""
        return self._t0.copy()

    def cartesian(self, t):
        """Position, velocity, acceleration, jerk of the platform centre at t (scalar or array).

        Each is an array of shape t.shape + (3,) in m, m/s, m/s^2, m/s^3."""
        t = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t)):
            raise TrajectoryError(f"{self.name}: times must be finite")
        k = np.clip(np.searchsorted(self._t0, t, side="right") - 1, 0, len(self.segments) - 1)
        T = np.array([s.duration_s for s in self.segments])[k]
        tau = (t - self._t0[k]) / T
        s, ds, dds, ddds = quintic(tau)
        # Outside [0, duration] the path holds: no motion.
        moving = (t >= 0.0) & (t <= self.duration_s)
        ds, dds, ddds = (np.where(moving, x, 0.0) for x in (ds, dds, ddds))
        a, b = self._points[k], self._points[k + 1]
        d = b - a
        p = a + s[..., None] * d
        v = (ds / T)[..., None] * d
        acc = (dds / T**2)[..., None] * d
        jerk = (ddds / T**3)[..., None] * d
        return p, v, acc, jerk

    def joint_references(self, rig, t) -> np.ndarray:
        """Per actuator [x_d, x_d', x_d'', x_d'''] (m, m/s, m/s^2, m/s^3) at times t.

        Shape t.shape + (3, 4): (N, 3, 4) for N times. Raises TrajectoryError where the path
        is unreachable."""
        t = np.asarray(t, dtype=float)
        p, v, a, j = self.cartesian(t)
        refs = _joint_rates(rig)(p, v, a, j)
        if not np.all(np.isfinite(refs)):
            bad = ~np.all(np.isfinite(refs), axis=(-2, -1))
            tb = float(np.atleast_1d(t)[np.atleast_1d(bad)][0])
            raise TrajectoryError(f"{self.name}: t = {tb:.4f} s: pose {self.cartesian(tb)[0].tolist()} m "
                                  "is unreachable (inverse kinematics has no real solution)")
        return refs

    # ---------------------------------------------------------------- checks

    def check_samples(self):
        """Times and segment numbers (from 1) at which check() evaluates the path.

        Per segment: uniform in time, spaced so that consecutive samples are at most
        CHECK_SPACING_M apart in Cartesian space even at peak speed, and at least
        CHECK_MIN_SAMPLES; both end points included."""
        times, seg_ids = [], []
        for i, seg in enumerate(self.segments):
            length = float(np.linalg.norm(self._points[i + 1] - self._points[i]))
            n = max(CHECK_MIN_SAMPLES, math.ceil(QUINTIC_PEAK_RATE * length / CHECK_SPACING_M))
            tau = np.linspace(0.0, 1.0, n + 1)
            ts = self._t0[i] + tau * seg.duration_s
            ts[-1] = self._t0[i + 1] - 1e-12 * max(1.0, self._t0[i + 1])  # stay on segment i
            times.append(ts)
            seg_ids.append(np.full(n + 1, i + 1))
        return np.concatenate(times), np.concatenate(seg_ids)

    def _evaluate_check(self, rig):
        from tpmgen.reference.kinematics import kinematics

        kin = kinematics(rig)
        t, seg = self.check_samples()
        p = self.cartesian(t)[0]
        stroke = rig.geometry.stroke_m
        below = p[:, 2] >= 0.0
        if np.any(below):
            i = int(np.argmax(below))
            raise TrajectoryError(
                f"{self.name}: segment[{seg[i]}] at t = {t[i]:.4f} s: pose {_fmt(p[i])} m has z >= 0; "
                "expected the platform below the base (z < 0, eq 19)")
        disc = np.array(np.broadcast_arrays(*kin._disc(p[:, 0], p[:, 1], p[:, 2]))).T
        if np.any(disc < 0):
            i = int(np.argmax(np.any(disc < 0, axis=1)))
            a = int(np.argmax(disc[i] < 0))
            raise TrajectoryError(
                f"{self.name}: segment[{seg[i]}] at t = {t[i]:.4f} s: pose {_fmt(p[i])} m is out of reach "
                f"of actuator {a + 1}'s link (U^2 - V = {disc[i, a]:.3g} m^2 < 0, eq 9)")
        with np.errstate(invalid="ignore"):
            q = np.array(np.broadcast_arrays(*kin._x1(p[:, 0], p[:, 1], p[:, 2]))).T
        return t, seg, p, q, stroke, kin

    def check(self, rig) -> Margins:
        """Raises TrajectoryError unless every point of the path is reachable, inside every
        actuator's stroke and recovered by forward kinematics; returns the margins."""
        t, seg, p, q, stroke, kin = self._evaluate_check(rig)
        over = np.maximum(-q, q - stroke)   # > 0: outside the stroke by that much
        if np.any(over > 0):
            i = int(np.argmax(np.any(over > 0, axis=1)))
            a = int(np.argmax(over[i]))
            same = seg == seg[i]
            w = int(np.flatnonzero(same)[np.argmax(over[same, a])])  # worst sample on that segment
            end = "below 0" if q[w, a] < 0 else f"beyond the {stroke * 1e3:.0f} mm stroke"
            raise TrajectoryError(
                f"{self.name}: segment[{seg[i]}] leaves actuator {a + 1}'s stroke from t = {t[i]:.4f} s: "
                f"by up to {over[w, a] * 1e3:.2f} mm {end} (x1 = {q[w, a] * 1e3:.2f} mm at t = {t[w]:.4f} s, "
                f"pose {_fmt(p[w])} m); expected 0 <= x1 <= {stroke * 1e3:.0f} mm")
        from tpmgen.errors import InputError

        try:
            back = kin.fk(q)
        except InputError as exc:
            raise TrajectoryError(f"{self.name}: forward kinematics fails on the path: {exc}") from None
        err = np.linalg.norm(back - p, axis=1)
        if np.any(err > ROUND_TRIP_TOLERANCE_M):
            i = int(np.argmax(err))
            raise TrajectoryError(
                f"{self.name}: segment[{seg[i]}] at t = {t[i]:.4f} s: forward kinematics of the pistons "
                f"gives a pose {err[i]:.3g} m away from {_fmt(p[i])} m (singular or another branch)")
        return _margins(t, q, stroke)

    def margins(self, rig) -> Margins:
        """Minimum distance of each actuator to each stroke end over the path (after check())."""
        return self.check(rig)


def _margins(t, q, stroke) -> Margins:
    lo, hi = q.min(axis=0), (stroke - q).min(axis=0)
    return Margins(lo, hi, t[q.argmin(axis=0)], t[q.argmax(axis=0)], len(t))


def _fmt(p) -> str:
    return "(" + ", ".join(f"{v:.4f}" for v in p) + ")"


def _vector3(value, file: str, key: str) -> tuple[float, float, float]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise TrajectoryError(f"{file}: {key}: got {value!r}; expected an array of 3 numbers [x, y, z] in m")
    if len(value) != 3:
        raise TrajectoryError(f"{file}: {key}: got {len(value)} elements {value!r}; expected exactly 3 [x, y, z] in m")
    out = []
    for axis, v in zip(AXES, value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TrajectoryError(f"{file}: {key}: {axis} = {v!r}; expected a number (m)")
        if not math.isfinite(v):
            raise TrajectoryError(f"{file}: {key}: {axis} = {v!r}; expected a finite number (m)")
        out.append(float(v))
    return tuple(out)


def _duration(value, file: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TrajectoryError(f"{file}: {key}: got {value!r}; expected a number of seconds > 0")
    if not math.isfinite(value):
        raise TrajectoryError(f"{file}: {key}: got {value!r}; expected a finite number of seconds > 0")
    if value <= 0:
        raise TrajectoryError(f"{file}: {key}: got {value!r}; expected a duration > 0 s")
    from tpmgen.limits import MAX_TRAJECTORY_DURATION_S, MIN_SEGMENT_DURATION_S

    if not MIN_SEGMENT_DURATION_S <= value <= MAX_TRAJECTORY_DURATION_S:
        raise TrajectoryError(f"{file}: {key}: got {value!r} s; expected a duration in "
                              f"[{MIN_SEGMENT_DURATION_S}, {MAX_TRAJECTORY_DURATION_S}] s")
    return float(value)


# --------------------------------------------------------------------------- joint rates


def _joint_rates(rig):
    """tpm_ik_rates of the rig, vectorised (tpmgen.reference.ik_rates): per pose x1 and its first
    three rates per actuator, the double firmware's values to the last bit; NaN where the
    firmware refuses the pose for its reach, its rates or the margin to the workspace's edge."""
    from tpmgen.reference.ik_rates import ik_rates

    fn = ik_rates(rig)

    def evaluate(p, v, a, j):
        return fn.evaluate(p, v, a, j)[1]

    return evaluate


# --------------------------------------------------------------------------- built-ins

HOME = (0.0, 0.0, -0.666)
PLANE_Z = -0.60


def _square() -> Path:
    # Paper section 6.1: home -> (-15, 15, -60) cm in 3 s, then the 30 cm square in 6 s.
    corners = [(-0.15, 0.15), (0.15, 0.15), (0.15, -0.15), (-0.15, -0.15), (-0.15, 0.15)]
    segs = [Segment((-0.15, 0.15, PLANE_Z), 3.0)]
    segs += [Segment((x, y, PLANE_Z), 1.5) for x, y in corners[1:]]
    return Path(HOME, tuple(segs), name="square")


def _star() -> Path:
    # Paper section 6.2: home -> P1 in 3 s, then P1 -> P2 -> P3 -> P4 -> P5 -> P1, 2 s each.
    pts = [(0.10, 0.0), (-0.081, 0.059), (0.031, -0.095), (0.031, 0.095), (-0.081, -0.059), (0.10, 0.0)]
    segs = [Segment((0.10, 0.0, PLANE_Z), 3.0)]
    segs += [Segment((x, y, PLANE_Z), 2.0) for x, y in pts[1:]]
    return Path(HOME, tuple(segs), name="star")


def builtin(name: str) -> Path:
    """The paper's experiment paths: "square" (section 6.1) or "star" (section 6.2)."""
    if name == "square":
        return _square()
    if name == "star":
        return _star()
    raise TrajectoryError(f"{name!r}: unknown built-in path; expected one of {', '.join(BUILTIN_NAMES)}")


def load(spec) -> Path:
    """A built-in path by name, else a trajectory file."""
    if str(spec) in BUILTIN_NAMES:
        return builtin(str(spec))
    return Path.from_file(spec)
