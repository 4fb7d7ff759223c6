"""The paper's vision experiments (section 6.3) on rendered frames, with exact ground truth.

A simulated cell: the default C920-like camera over the belt, calibrated from rendered
dot-grid views (the first lying on the belt); a template taught from a frame with the
hexagon under the camera. Then:
- stationary (Table 1): each trial places the hexagon at a random position and angle
  within the manipulator's reach, renders a fresh frame (new noise) and locates it; errors
  are detection minus truth in the calibration's grid frame;
- moving (6.3.2): the belt carries the hexagon at 2.1 cm/s along the image's y axis;
  frames every 1/fps s for ``window_s`` are located (tracking mode after the first), the
  velocity is fitted by least squares, and the position is predicted for the moment the
  object has travelled 20 cm, where it is compared with the truth.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from tpmgen.vision.calibration import Calibration, calibrate
from tpmgen.vision.camera import Camera, default_camera
from tpmgen.vision.dotgrid import DotGrid, GridFrame, grid_frame, render_calibration_views
from tpmgen.vision.errors import VisionError, VisionInputError
from tpmgen.vision.matching import Matcher
from tpmgen.vision.scene import Hexagon, Scene, render_scene
from tpmgen.vision.template import Template
from tpmgen.vision.tracking import Tracker

#: Table 1 of the paper (cm, deg; the variances as printed).
PAPER_TABLE1 = {"max_err_x_cm": 0.051186, "max_err_y_cm": 0.078865, "max_err_angle_deg": 0.085908,
                "var_err_x": 0.014741, "var_err_y": 0.022723, "var_err_angle": 0.024787}
#: Section 6.3.2: belt speed, travel, and the error of the predicted position.
PAPER_MOVING = {"speed_cm_s": 2.1, "travel_cm": 20.0, "pred_err_cm": 0.1}
#: tpmgen's targets.
TARGETS = {"max_err_xy_m": 0.0002, "max_err_angle_deg": 0.05, "moving_pred_err_m": 0.0005}

REACH_M = 0.15  # trials stay within the manipulator's +-15 cm (the paper's 30 cm square)


@dataclass
class SimulatedCell:
    """A camera over a belt, calibrated, with a taught hexagon template and a matcher."""

    camera: Camera  # the true camera (renders frames)
    calibration: Calibration  # what calibration recovered
    frame: GridFrame  # the calibration's world frame, in belt coordinates (ground truth)
    template: Template
    matcher: Matcher
    teach: Hexagon  # the object as taught (its angle is the template's zero)
    scene: Scene = field(default_factory=Scene)

    def truth(self, hexagon: Hexagon) -> tuple[float, float, float]:
        """(x_m, y_m, angle_deg) of ``hexagon`` as the matcher should report it."""
        x, y = self.frame.from_belt(hexagon.x_m, hexagon.y_m)
        a = float(self.frame.angle_from_belt(hexagon.angle_deg) - self.frame.angle_from_belt(self.teach.angle_deg))
        period = self.matcher.features.period_deg
        return float(x), float(y), a % period

    def render(self, objects, t_s: float = 0.0, rng=None, belt_speed_m_s: float = 0.0) -> np.ndarray:
        scene = Scene(objects=tuple(objects), belt=self.scene.belt, belt_speed_m_s=belt_speed_m_s,
                      lighting=self.scene.lighting, sensor=self.scene.sensor, supersample=self.scene.supersample)
        return render_scene(self.camera, scene, t_s, rng)


def build_cell(seed: int = 0, radius_m: float = 0.05, height_m: float = 0.008, n_views: int = 8,
               camera: Camera | None = None, grid: DotGrid | None = None, progress=None) -> SimulatedCell:
    """Renders calibration views, calibrates, teaches a template: the cell the experiments use."""
    rng = np.random.default_rng(seed)
    camera = camera or default_camera()
    grid = grid or DotGrid(11, 8, 0.03)
    if progress:
        progress(f"rendering {n_views} calibration views")
    views = render_calibration_views(camera, grid, n_views=n_views, seed=int(rng.integers(1 << 30)))
    calib = calibrate(views.images, (grid.cols, grid.rows), grid.pitch_m, progress=None)
    if progress:
        progress(f"calibrated: reprojection rms {calib.rms_reprojection_px:.3f} px over {len(calib.images)} views")
    frame = grid_frame(views, calib.image_points[0])
    c = camera.center_m
    teach = Hexagon(float(c[0]), float(c[1]), float(rng.uniform(0, 60)), radius_m, height_m)
    image = render_scene(camera, Scene(objects=(teach,)), 0.0, rng)
    uv = camera.project(np.array([[x, y, height_m] for x, y in teach.vertices()]))
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 12
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 12
    template = Template.from_image(image, (int(x0), int(y0), int(x1 - x0), int(y1 - y0)), source="teach frame")
    matcher = Matcher(template, calib, height_m=height_m)
    return SimulatedCell(camera, calib, frame, template, matcher, teach)


def _stats(errors: np.ndarray) -> dict:
    return {"max": float(np.max(np.abs(errors))), "var": float(np.var(errors)), "mean": float(np.mean(errors)),
            "rms": float(np.sqrt(np.mean(errors**2)))}


def run_stationary(cell: SimulatedCell, trials: int, rng: np.random.Generator, progress=None) -> dict:
    rows = []
    for k in range(trials):
        margin = cell.teach.radius_m
        hexagon = Hexagon(float(rng.uniform(-REACH_M, REACH_M)), float(rng.uniform(-REACH_M + margin, 0.12)),
                          float(rng.uniform(0, 360)), cell.teach.radius_m, cell.teach.height_m)
        image = cell.render([hexagon], rng=rng)
        det = cell.matcher.locate(image)
        xt, yt, at = cell.truth(hexagon)
        row = {"trial": k, "found": det.found, "score": det.score, "truth_x_m": xt, "truth_y_m": yt,
               "truth_angle_deg": at}
        if det.found:
            period = det.period_deg
            row.update(err_x_m=det.x_m - xt, err_y_m=det.y_m - yt,
                       err_angle_deg=(det.angle_deg - at + period / 2) % period - period / 2)
        rows.append(row)
        if progress:
            msg = (f"trial {k + 1}/{trials}: err x {row['err_x_m'] * 1e3:+.3f} mm, y {row['err_y_m'] * 1e3:+.3f} mm, "
                   f"angle {row['err_angle_deg']:+.4f} deg, score {det.score:.3f}") if det.found else \
                f"trial {k + 1}/{trials}: not found (score {det.score:.3f})"
            progress(msg)
    found = [r for r in rows if r["found"]]
    out = {"trials": trials, "found": len(found), "per_trial": rows}
    if found:
        for key in ("x_m", "y_m", "angle_deg"):
            st = _stats(np.array([r["err_" + key] for r in found]))
            out[f"max_err_{key}"] = st["max"]
            out[f"var_err_{key}"] = st["var"]
            out[f"mean_err_{key}"] = st["mean"]
            out[f"rms_err_{key}"] = st["rms"]
    return out


def run_moving(cell: SimulatedCell, rng: np.random.Generator, speed_m_s: float = 0.021, travel_m: float = 0.20,
               fps: float = 10.0, window_s: float = 3.0, timestamp_jitter_s: float = 0.0005, progress=None) -> dict:
    """Tracks a hexagon riding the belt for ``window_s``, predicts where it is after ``travel_m``."""
    if not (speed_m_s > 0 and travel_m > 0 and fps > 0 and window_s > 0):
        raise VisionInputError("speed, travel, fps and window must be positive")
    start = Hexagon(float(rng.uniform(-0.08, 0.08)), -0.13, float(rng.uniform(0, 360)), cell.teach.radius_m,
                    cell.teach.height_m, velocity_m_s=(0.0, speed_m_s))
    tracker = Tracker(window=max(2, int(round(window_s * fps)) + 1))
    n = int(math.floor(window_s * fps)) + 1
    modes = []
    t_wall = time.perf_counter()
    for k in range(n):
        t_true = k / fps
        image = cell.render([start.at(t_true)], t_s=t_true, rng=rng, belt_speed_m_s=speed_m_s)
        t_stamp = t_true + float(rng.normal(0.0, timestamp_jitter_s)) if timestamp_jitter_s else t_true
        predicted = tracker.predict(t_stamp) if len(tracker) else None
        det = cell.matcher.locate(image, predicted=predicted)
        if not det.found:
            raise VisionError(f"moving object lost at t = {t_true:.2f} s (score {det.score:.3f})")
        det.t_s = t_stamp
        tracker.add(det)
        modes.append(det.mode)
    vel = tracker.velocity()
    t_travel = travel_m / speed_m_s
    pred = tracker.predict(t_travel)
    xt, yt, _ = cell.truth(start.at(t_travel))
    vx_true, vy_true = (np.array(cell.frame.from_belt(0.0, speed_m_s)) - np.array(cell.frame.from_belt(0.0, 0.0)))
    # for comparison, a detection of the frame at that moment
    image = cell.render([start.at(t_travel)], t_s=t_travel, rng=rng, belt_speed_m_s=speed_m_s)
    det_end = cell.matcher.locate(image, predicted=pred)
    if progress:
        progress(f"moving: {n} frames at {fps:g} fps, velocity ({vel.vx * 1e3:+.4f}, {vel.vy * 1e3:+.4f}) mm/s, "
                 f"prediction error after {travel_m * 100:g} cm {math.hypot(pred.x_m - xt, pred.y_m - yt) * 1e3:.3f} mm")
    return {
        "speed_m_s": speed_m_s, "travel_m": travel_m, "fps": fps, "window_s": window_s, "frames": n,
        "tracked_frames": modes.count("track"),
        "velocity_m_s": [vel.vx, vel.vy], "velocity_true_m_s": [float(vx_true), float(vy_true)],
        "velocity_sigma_m_s": [vel.sigma_vx, vel.sigma_vy],
        "t_predict_s": t_travel, "pred_err_x_m": pred.x_m - xt, "pred_err_y_m": pred.y_m - yt,
        "pred_err_m": math.hypot(pred.x_m - xt, pred.y_m - yt),
        "detection_err_at_end_m": (math.hypot(det_end.x_m - xt, det_end.y_m - yt) if det_end.found else None),
        "wall_s": time.perf_counter() - t_wall,
    }


def run_repeatability(trials: int = 10, seed: int = 0, moving: bool = True, radius_m: float = 0.05,
                      progress=None, moving_window_s: float = 3.0) -> dict:
    """Both experiments; the result is JSON-ready (SI units, and the paper's figures beside)."""
    if int(trials) < 1:
        raise VisionInputError(f"--trials must be at least 1, got {trials}")
    t0 = time.perf_counter()
    cell = build_cell(seed, radius_m=radius_m, progress=progress)
    rng = np.random.default_rng(seed + 1)
    out = run_stationary(cell, int(trials), rng, progress)
    out.update(seed=seed, radius_m=radius_m, height_m=cell.teach.height_m,
               calibration_rms_px=cell.calibration.rms_reprojection_px,
               paper_table1=PAPER_TABLE1, paper_moving=PAPER_MOVING, targets=TARGETS)
    if moving:
        out["moving"] = run_moving(cell, rng, window_s=moving_window_s, progress=progress)
    met = out["found"] == out["trials"]
    if out["found"]:
        met &= max(out["max_err_x_m"], out["max_err_y_m"]) <= TARGETS["max_err_xy_m"]
        met &= out["max_err_angle_deg"] <= TARGETS["max_err_angle_deg"]
    if moving:
        met &= out["moving"]["pred_err_m"] <= TARGETS["moving_pred_err_m"]
    out["targets_met"] = bool(met)
    out["wall_s"] = time.perf_counter() - t0
    return out
