"""Conveyor tracking: velocity by least squares over timestamped detections, and prediction."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.matching import Prediction


@dataclass
class Velocity:
    vx: float  # per second, in the detections' units (m/s calibrated, px/s otherwise)
    vy: float
    sigma_vx: float  # standard error of the least-squares slope
    sigma_vy: float
    n: int


class Tracker:
    """Keeps the last ``window`` detections of one object and fits x(t), y(t) to straight lines.

    Uses metres when the detections have them (calibrated matcher), else pixels. The angle
    is taken as constant (objects ride the belt), averaged on the symmetry period.
    """

    def __init__(self, window: int = 30):
        if int(window) < 2:
            raise VisionInputError(f"tracker window must hold at least 2 detections, got {window}")
        self.window = int(window)
        self._obs: deque = deque(maxlen=self.window)
        self.period_deg = 360.0
        self.metric: bool | None = None

    def __len__(self) -> int:
        return len(self._obs)

    def reset(self) -> None:
        self._obs.clear()
        self.metric = None

    def add(self, detection, t_s: float | None = None) -> None:
        """Adds a found detection; ``t_s`` overrides the detection's own timestamp."""
        if not getattr(detection, "found", False):
            raise VisionInputError("only found detections can be tracked")
        t = detection.t_s if t_s is None else t_s
        if t is None or not math.isfinite(t):
            raise VisionInputError("a tracked detection needs a capture timestamp (t_s)")
        metric = detection.x_m is not None and detection.y_m is not None
        if self.metric is None:
            self.metric = metric
        elif self.metric != metric:
            raise VisionInputError("cannot mix detections in metres and in pixels")
        x, y = (detection.x_m, detection.y_m) if metric else (detection.u_px, detection.v_px)
        if self._obs and t <= self._obs[-1][0]:
            raise VisionInputError(f"timestamps must increase (got {t} after {self._obs[-1][0]})")
        self.period_deg = getattr(detection, "period_deg", 360.0) or 360.0
        self._obs.append((float(t), float(x), float(y), float(detection.angle_deg or 0.0)))

    def _fit(self):
        if len(self._obs) < 2:
            raise VisionInputError("velocity needs at least 2 detections")
        a = np.array(self._obs, dtype=np.float64)
        t = a[:, 0]
        tm = t.mean()
        dt = t - tm
        stt = float(dt @ dt)
        fits = []
        for col in (1, 2):
            v = a[:, col]
            slope = float(dt @ (v - v.mean())) / stt
            mean = float(v.mean())
            resid = v - (mean + slope * dt)
            dof = len(t) - 2
            sigma = math.sqrt(float(resid @ resid) / dof / stt) if dof > 0 else float("nan")
            fits.append((mean, slope, sigma))
        return tm, fits, a

    def velocity(self) -> Velocity:
        _, ((_, vx, sx), (_, vy, sy)), a = self._fit()
        return Velocity(vx, vy, sx, sy, len(a))

    def predict(self, t_s: float) -> Prediction:
        """Where the object will be at ``t_s`` (also for a frame's locate(predicted=...))."""
        if len(self._obs) == 1:
            t, x, y, ang = self._obs[0]
            xs, ys = x, y
        else:
            tm, ((mx, vx, _), (my, vy, _)), a = self._fit()
            xs, ys = mx + vx * (t_s - tm), my + vy * (t_s - tm)
        angles = np.radians(np.array([o[3] for o in self._obs]) * 360.0 / self.period_deg)
        mean = math.degrees(math.atan2(np.sin(angles).mean(), np.cos(angles).mean())) * self.period_deg / 360.0
        ang = mean % self.period_deg
        if self.metric:
            return Prediction(x_m=xs, y_m=ys, angle_deg=ang, t_s=t_s)
        return Prediction(u_px=xs, v_px=ys, angle_deg=ang, t_s=t_s)
