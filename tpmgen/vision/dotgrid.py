"""Circular-dot calibration boards and rendered calibration views from a camera.

The board's own frame: ``a`` along its rows (the grid's first direction, ``cols`` dots),
``b`` along its columns (``rows`` dots), normal ``n = a x b``. Dot (i, j) (row i, column j)
sits at (margin + j pitch, margin + i pitch).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tpmgen.vision.camera import Camera
from tpmgen.vision.errors import VisionError, VisionInputError
from tpmgen.vision.render import Lighting, Sensor, Surface, bbox_from_points, composite
from tpmgen.vision.scene import Belt, belt_radiance


@dataclass(frozen=True)
class DotGrid:
    """A symmetric grid of dark dots on a light board."""

    cols: int = 11
    rows: int = 8
    pitch_m: float = 0.03
    dot_radius_m: float | None = None  # default 0.3 pitch
    margin_m: float | None = None  # default 0.8 pitch

    def __post_init__(self):
        if self.cols < 2 or self.rows < 2:
            raise VisionInputError(f"a dot grid needs at least 2x2 dots, got {self.cols}x{self.rows}")
        if not self.pitch_m > 0:
            raise VisionInputError(f"grid pitch must be positive, got {self.pitch_m}")
        if self.radius >= 0.5 * self.pitch_m:
            raise VisionInputError("dot radius must be below half the pitch (dots would touch)")

    @property
    def radius(self) -> float:
        return 0.3 * self.pitch_m if self.dot_radius_m is None else self.dot_radius_m

    @property
    def margin(self) -> float:
        return 0.8 * self.pitch_m if self.margin_m is None else self.margin_m

    @property
    def size_m(self) -> tuple[float, float]:
        return ((self.cols - 1) * self.pitch_m + 2 * self.margin, (self.rows - 1) * self.pitch_m + 2 * self.margin)

    def dot_coords(self) -> np.ndarray:
        """Board-frame (a, b) of every dot, row by row, shape (rows*cols, 2)."""
        j, i = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        return np.stack([self.margin + j.ravel() * self.pitch_m, self.margin + i.ravel() * self.pitch_m], axis=1)


@dataclass(frozen=True)
class BoardPose:
    """Where a board lies in the world: origin of its frame and its axes (columns a, b, n)."""

    origin_m: np.ndarray
    axes: np.ndarray

    def to_world(self, ab: np.ndarray) -> np.ndarray:
        ab = np.asarray(ab, dtype=np.float64)
        return self.origin_m + ab[:, :1] * self.axes[:, 0] + ab[:, 1:2] * self.axes[:, 1]


class DotBoardSurface(Surface):
    """The board (class 1) and its dots (class 2)."""

    def __init__(self, grid: DotGrid, pose: BoardPose, board_bgr=(225.0, 228.0, 226.0), dot_bgr=(28.0, 30.0, 30.0)):
        self.grid, self.pose = grid, pose
        self.colors = np.array([board_bgr, dot_bgr], dtype=np.float64)

    def pixel_bbox(self, camera):
        w, h = self.grid.size_m
        return bbox_from_points(camera, self.pose.to_world(np.array([[0, 0], [w, 0], [0, h], [w, h]])))

    def _board_coords(self, camera, rays):
        c = camera.center_m
        n = self.pose.axes[:, 2]
        den = rays @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = ((self.pose.origin_m - c) @ n) / den
        p = c + s[..., None] * rays - self.pose.origin_m
        a = p @ self.pose.axes[:, 0]
        b = p @ self.pose.axes[:, 1]
        bad = ~(s > 0)
        a[bad] = np.nan
        return a, b, s, den

    def _distances(self, a, b):
        g = self.grid
        j = np.clip(np.rint((np.nan_to_num(a) - g.margin) / g.pitch_m), 0, g.cols - 1)
        i = np.clip(np.rint((np.nan_to_num(b) - g.margin) / g.pitch_m), 0, g.rows - 1)
        dot = np.hypot(a - (g.margin + j * g.pitch_m), b - (g.margin + i * g.pitch_m)) - g.radius
        w, h = g.size_m
        rect = np.maximum(np.maximum(-a, a - w), np.maximum(-b, b - h))
        return dot, rect

    def classify(self, camera, rays):
        a, b, _, _ = self._board_coords(camera, rays)
        dot, rect = self._distances(a, b)
        cls = np.zeros(a.shape, dtype=np.intp)
        on = rect <= 0
        cls[on] = 1
        cls[on & (dot <= 0)] = 2
        return cls

    # Dots and the board edge are convex with radii of many pixels: a boundary inside a pixel
    # always separates two of its five probe rays (the base class's test), so no extra test.


@dataclass
class CalibrationViews:
    """Rendered views of a dot grid: images (BGR uint8), the board poses and the grid."""

    images: list
    poses: list
    grid: DotGrid
    camera: Camera = field(repr=False)

    def dot_world(self, view: int) -> np.ndarray:
        """World positions (N, 3) of view ``view``'s dots, in the board's row-by-row order."""
        return self.poses[view].to_world(self.grid.dot_coords())


def _flat_pose(grid: DotGrid, centre_xy, yaw_rad: float) -> BoardPose:
    ca, sa = np.cos(yaw_rad), np.sin(yaw_rad)
    axes = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    w, h = grid.size_m
    origin = np.array([centre_xy[0], centre_xy[1], 0.0]) - axes[:, 0] * w / 2 - axes[:, 1] * h / 2
    return BoardPose(origin, axes)


def _tilted_pose(grid: DotGrid, rng: np.random.Generator, camera: Camera) -> BoardPose:
    w, h = grid.size_m
    cx, cy = camera.pixel_to_world((camera.width - 1) / 2, (camera.height - 1) / 2, 0.0)
    tilt = np.radians(rng.uniform(18.0, 40.0))
    axis_dir = rng.uniform(0, np.pi)
    yaw = np.radians(rng.uniform(-25.0, 25.0))
    # yaw about z, then tilt about an in-plane axis
    ca, sa = np.cos(yaw), np.sin(yaw)
    yaw_m = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    k = np.array([np.cos(axis_dir), np.sin(axis_dir), 0.0])
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    tilt_m = np.eye(3) + np.sin(tilt) * kx + (1 - np.cos(tilt)) * kx @ kx
    axes = tilt_m @ yaw_m
    lift = 0.5 * np.hypot(w, h) * np.sin(tilt) + rng.uniform(0.01, 0.15)
    centre = np.array([cx + rng.uniform(-0.12, 0.12), cy + rng.uniform(-0.06, 0.06), lift])
    origin = centre - axes[:, 0] * w / 2 - axes[:, 1] * h / 2
    return BoardPose(origin, axes)


def _pose_fits(camera: Camera, grid: DotGrid, pose: BoardPose, margin_px: float = 25.0,
               min_z_m: float = 0.002) -> bool:
    w, h = grid.size_m
    corners = pose.to_world(np.array([[0, 0], [w, 0], [0, h], [w, h]]))
    if np.any(corners[:, 2] < min_z_m):
        return False
    if (camera.center_m - pose.origin_m) @ pose.axes[:, 2] <= 0:
        return False
    uv = camera.project(corners)
    return bool(np.all(uv >= margin_px) and np.all(uv[:, 0] <= camera.width - 1 - margin_px)
                and np.all(uv[:, 1] <= camera.height - 1 - margin_px))


def render_calibration_views(camera: Camera, grid: DotGrid | None = None, n_views: int = 8, seed: int = 0,
                             sensor: Sensor | None = None, belt: Belt | None = None,
                             lighting: Lighting | None = None, supersample: int = 10) -> CalibrationViews:
    """Renders ``n_views`` images of a dot grid seen by ``camera``.

    View 0 shows the board lying flat on the belt (the working plane, which it defines);
    the others hold it tilted by 18-40 deg at random places and heights, for the lens model.
    """
    grid = grid or DotGrid()
    if n_views < 1:
        raise VisionInputError(f"n_views must be at least 1, got {n_views}")
    rng = np.random.default_rng(seed)
    sensor = sensor or Sensor()
    belt = belt or Belt()
    lighting = lighting or Lighting(gradient_per_m=(0.2, -0.15))
    cx, cy = camera.pixel_to_world((camera.width - 1) / 2, (camera.height - 1) / 2, 0.0)
    poses = [_flat_pose(grid, (cx + rng.uniform(-0.02, 0.02), cy + rng.uniform(-0.02, 0.02)),
                        np.radians(rng.uniform(-6.0, 6.0)))]
    if not _pose_fits(camera, grid, poses[0], margin_px=5.0, min_z_m=0.0):
        raise VisionInputError("the dot grid does not fit in the camera's view of the belt; use a smaller grid")
    for _ in range(n_views - 1):
        for _attempt in range(500):
            pose = _tilted_pose(grid, rng, camera)
            if _pose_fits(camera, grid, pose):
                poses.append(pose)
                break
        else:
            raise VisionError("could not place a tilted board inside the view; use a smaller grid")
    images = []
    for pose in poses:
        radiance = belt_radiance(camera, belt, 0.0)
        composite(camera, radiance, [DotBoardSurface(grid, pose)], supersample)
        radiance *= lighting.gain(camera)[..., None]
        images.append(sensor.apply(radiance, rng))
    return CalibrationViews(images, poses, grid, camera)


@dataclass(frozen=True)
class GridFrame:
    """The world frame a calibration defines (grid on the working plane), in belt coordinates.

    Used by simulations to express ground truth where a calibration reports positions.
    """

    origin_m: np.ndarray  # belt (x, y) of the grid frame's origin
    x_axis: np.ndarray  # belt direction of grid x (unit, 2D)
    y_axis: np.ndarray  # belt direction of grid y (unit, 2D)

    def from_belt(self, x, y):
        d = np.stack([np.asarray(x, float) - self.origin_m[0], np.asarray(y, float) - self.origin_m[1]], axis=-1)
        return d @ self.x_axis, d @ self.y_axis

    def angle_from_belt(self, angle_deg):
        a = np.radians(angle_deg)
        v = np.stack([np.cos(a), np.sin(a)], axis=-1)
        return np.degrees(np.arctan2(v @ self.y_axis, v @ self.x_axis))


def grid_frame(views: CalibrationViews, first_view_points: np.ndarray) -> GridFrame:
    """The grid frame of view 0 as OpenCV ordered its dots (``first_view_points``, N x 2 px)."""
    g = views.grid
    truth_px = views.camera.project(views.dot_world(0))
    d = np.linalg.norm(np.asarray(first_view_points)[:, None, :] - truth_px[None], axis=2)
    idx = d.argmin(axis=1)
    if len(set(idx.tolist())) != len(idx):
        raise VisionError("detected dots do not match the rendered grid one to one")
    world = views.dot_world(0)[:, :2]
    origin = world[idx[0]]
    x_axis = world[idx[1]] - origin
    y_axis = world[idx[g.cols]] - origin
    return GridFrame(origin, x_axis / np.linalg.norm(x_axis), y_axis / np.linalg.norm(y_axis))
