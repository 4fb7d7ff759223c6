"""Camera calibration from views of a circular-dot grid, and the plane mapping it yields.

The first view shows the grid lying on the working plane and defines the world frame:
origin at the first dot in OpenCV's grid order, x along the grid's first direction (along a
row of COLS dots), y along its second, z = x cross y. All views feed the lens model
(intrinsics and distortion k1, k2, p1, p2; k3 is held at 0). Pixel -> world undistorts the
pixel, then intersects its ray with the plane at the object's height above the working plane.

The file is JSON (format "tpmgen-vision-calibration", version 1); see docs/vision.md.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import cv2
import numpy as np

from tpmgen.vision.camera import Camera
from tpmgen.vision.errors import GridNotFoundError, VisionError, VisionInputError
from tpmgen.vision.grayscale import to_gray

FORMAT = "tpmgen-vision-calibration"
VERSION = 1
MIN_VIEWS = 3


def _blob_detector(image_area: int):
    p = cv2.SimpleBlobDetector_Params()
    p.minThreshold, p.maxThreshold, p.thresholdStep = 20, 220, 10
    p.filterByArea, p.minArea, p.maxArea = True, 12.0, max(5000.0, image_area / 50.0)
    p.filterByCircularity = False
    p.filterByInertia, p.minInertiaRatio = True, 0.05
    p.filterByConvexity, p.minConvexity = True, 0.8
    p.minDistBetweenBlobs = 4.0
    return cv2.SimpleBlobDetector_create(p)


def refine_dot_centres(gray: np.ndarray, centres: np.ndarray, cols: int, rows: int, iterations: int = 3):
    """Sub-pixel dot centroids (darkness-weighted, in a disc around each estimate) and each
    dot's radius relative to the local grid spacing.

    The blob detector's centres come from thresholded contours; the weighted centroid of the
    blurred, anti-aliased dot uses every grey level.
    """
    img = gray.astype(np.float32)
    pts = centres.reshape(rows, cols, 2).astype(np.float64)
    # local spacing: distance to the nearest grid neighbour
    d_row = np.linalg.norm(np.diff(pts, axis=1), axis=2)
    d_col = np.linalg.norm(np.diff(pts, axis=0), axis=2)
    spacing = np.full((rows, cols), np.inf)
    spacing[:, :-1] = np.minimum(spacing[:, :-1], d_row)
    spacing[:, 1:] = np.minimum(spacing[:, 1:], d_row)
    spacing[:-1, :] = np.minimum(spacing[:-1, :], d_col)
    spacing[1:, :] = np.minimum(spacing[1:, :], d_col)
    out = pts.reshape(-1, 2).copy()
    rel_radius = np.full(len(out), np.nan)
    h, w = img.shape
    for k, (cx, cy) in enumerate(out):
        half = 0.5 * spacing.ravel()[k]
        r = int(math.ceil(half))
        x0, y0 = int(round(cx)) - r, int(round(cy)) - r
        if x0 < 0 or y0 < 0 or x0 + 2 * r + 1 > w or y0 + 2 * r + 1 > h:
            continue
        win = img[y0 : y0 + 2 * r + 1, x0 : x0 + 2 * r + 1]
        yy, xx = np.mgrid[y0 : y0 + 2 * r + 1, x0 : x0 + 2 * r + 1].astype(np.float64)
        bright, dark = np.percentile(win, 90), np.percentile(win, 3)
        if bright - dark < 10:
            continue
        # first guess of the dot's radius from its dark area
        r_dot = math.sqrt(np.count_nonzero(win < 0.5 * (bright + dark)) / math.pi)
        x, y = cx, cy
        wsum = 0.0
        for _ in range(iterations):
            dist2 = (xx - x) ** 2 + (yy - y) ** 2
            ring = (dist2 >= (1.3 * r_dot) ** 2) & (dist2 <= (0.95 * half) ** 2)
            if np.count_nonzero(ring) < 12:
                break
            # the board's light level as a plane through the ring around the dot (light varies)
            a = np.column_stack([np.ones(np.count_nonzero(ring)), xx[ring] - x, yy[ring] - y])
            coef = np.linalg.lstsq(a, win[ring].astype(np.float64), rcond=None)[0]
            bg = coef[0] + coef[1] * (xx - x) + coef[2] * (yy - y)
            disc = dist2 <= (1.2 * r_dot) ** 2
            weight = np.clip((bg - win) / max(coef[0] - dark, 1.0), 0.0, 1.0)[disc]
            wsum = float(np.sum(weight))
            if wsum <= 0:
                break
            x = float(np.sum(weight * xx[disc]) / wsum)
            y = float(np.sum(weight * yy[disc]) / wsum)
        out[k] = (x, y)
        rel_radius[k] = math.sqrt(wsum / math.pi) / spacing.ravel()[k]
    return out.astype(np.float32), rel_radius


def find_dot_grid(image: np.ndarray, cols: int, rows: int, refine: bool = True):
    """Dot centroids (cols*rows, 2) in OpenCV's order and the dots' radius/spacing ratios,
    or None if the grid is not in the image."""
    gray = to_gray(image)
    ok, centres = cv2.findCirclesGrid(gray, (cols, rows), flags=cv2.CALIB_CB_SYMMETRIC_GRID,
                                      blobDetector=_blob_detector(gray.size))
    if not ok or centres is None:
        return None
    centres = centres.reshape(-1, 2)
    if not refine:
        return centres, np.full(len(centres), np.nan)
    return refine_dot_centres(gray, centres, cols, rows)


def disc_centroid_offsets(obj: np.ndarray, radius_m: float, rvec, tvec, k, dist, n: int = 96) -> np.ndarray:
    """Image centroid of each projected dot minus the projection of its centre (N, 2) px.

    Perspective moves the centroid of a projected disc off the projected centre (by a few
    tenths of a pixel for tilted views); calibration subtracts this predicted offset.
    """
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1) * radius_m
    pts = (obj[:, None, :] + ring[None]).reshape(-1, 3).astype(np.float64)
    proj = cv2.projectPoints(pts, rvec, tvec, k, dist)[0].reshape(len(obj), n, 2)
    x, y = proj[..., 0], proj[..., 1]
    xn, yn = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum(axis=1)
    cx = ((x + xn) * cross).sum(axis=1) / (6 * area)
    cy = ((y + yn) * cross).sum(axis=1) / (6 * area)
    centre = cv2.projectPoints(obj.astype(np.float64), rvec, tvec, k, dist)[0].reshape(-1, 2)
    return np.stack([cx, cy], axis=1) - centre


def grid_object_points(cols: int, rows: int, pitch_m: float) -> np.ndarray:
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.stack([j.ravel() * pitch_m, i.ravel() * pitch_m, np.zeros(cols * rows)], axis=1).astype(np.float32)


@dataclass
class Calibration:
    """A calibrated camera whose world frame is the grid on the working plane (first view)."""

    camera: Camera
    grid: tuple[int, int]
    pitch_m: float
    rms_reprojection_px: float
    per_view_rms_px: list = field(default_factory=list)
    images: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    image_points: list = field(default_factory=list, repr=False)

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.camera.width, self.camera.height)

    def pixel_to_world(self, u, v, height_m: float = 0.0):
        """Distorted pixel(s) -> (x, y) m in the grid frame, on the plane ``height_m`` above it."""
        return self.camera.pixel_to_world(u, v, height_m)

    def world_to_pixel(self, x, y, height_m: float = 0.0):
        return self.camera.world_to_pixel(x, y, height_m)

    @property
    def plane_homography(self) -> np.ndarray:
        """3x3 map from undistorted pixels to (x, y) on the working plane (height 0)."""
        r, t, k = self.camera.rotation, self.camera.translation, self.camera.camera_matrix
        h = k @ np.column_stack([r[:, 0], r[:, 1], t])
        h = np.linalg.inv(h)
        return h / h[2, 2]

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "grid": list(self.grid),
            "pitch_m": self.pitch_m,
            "rms_reprojection_px": self.rms_reprojection_px,
            "per_view_rms_px": list(self.per_view_rms_px),
            "images": list(self.images),
            "skipped": list(self.skipped),
            "camera": self.camera.to_dict(),
            "plane_homography": self.plane_homography.tolist(),
        }

    def save(self, path) -> None:
        path = os.fspath(path)
        try:
            with open(path, "w", encoding="utf-8") as fh:
                json.dump(self.to_dict(), fh, indent=2, sort_keys=True)
                fh.write("\n")
        except OSError as exc:
            raise VisionError(f"{path}: cannot write calibration: {exc.strerror}") from None

    @classmethod
    def load(cls, path) -> "Calibration":
        path = os.fspath(path)
        from tpmgen.inputs import check_calibration_data, read_json

        data = read_json(path, "a calibration file from 'vision calibrate' (JSON)", error=VisionInputError)
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise VisionInputError(f"{path}: not a tpmgen vision calibration (format must be {FORMAT!r})")
        if data.get("version") != VERSION:
            raise VisionInputError(f"{path}: calibration version {data.get('version')!r} is not supported")
        check_calibration_data(data, path, error=VisionInputError)
        try:
            camera = Camera.from_dict(data["camera"])
            return cls(camera=camera, grid=tuple(data["grid"]), pitch_m=float(data["pitch_m"]),
                       rms_reprojection_px=float(data["rms_reprojection_px"]),
                       per_view_rms_px=list(data.get("per_view_rms_px", [])),
                       images=list(data.get("images", [])), skipped=list(data.get("skipped", [])))
        except (KeyError, TypeError, ValueError, VisionInputError) as exc:
            raise VisionInputError(f"{path}: calibration is incomplete or malformed: {exc}") from None


def _load_image(item, name: str) -> np.ndarray:
    if isinstance(item, np.ndarray):
        return item
    from tpmgen.inputs import read_image_file

    return read_image_file(item, error=VisionInputError)      # size- and header-checked


def calibrate(images, grid, pitch_m: float, names=None, progress=None, min_views: int = MIN_VIEWS) -> Calibration:
    """Calibrates from ``images`` (arrays or paths) of a ``grid`` = (cols, rows) dot grid.

    The first image must show the grid on the working plane. Images where the grid is not
    found are skipped (listed in ``Calibration.skipped``), except the first, which is an error.
    """
    try:
        cols, rows = (int(grid[0]), int(grid[1]))
    except (TypeError, ValueError, IndexError):
        raise VisionInputError(f"grid must be (cols, rows), got {grid!r}") from None
    if cols < 2 or rows < 2 or cols * rows < 6:
        raise VisionInputError(f"grid must have at least 2 dots each way and 6 in all, got {cols}x{rows}")
    if not (isinstance(pitch_m, (int, float)) and math.isfinite(pitch_m) and pitch_m > 0):
        raise VisionInputError(f"grid pitch must be a positive length in metres, got {pitch_m!r}")
    images = list(images)
    if not images:
        raise VisionInputError("no calibration images given")
    if names is None:
        names = [item if isinstance(item, (str, os.PathLike)) else f"image {i}" for i, item in enumerate(images)]
    names = [os.fspath(n) for n in names]
    size = None
    obj = grid_object_points(cols, rows, pitch_m)
    used_names, img_points, skipped = [], [], []
    for i, (item, name) in enumerate(zip(images, names)):
        img = _load_image(item, name)
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise VisionInputError(f"{name}: image is {w}x{h}, the first image is {size[0]}x{size[1]}")
        found = find_dot_grid(img, cols, rows)
        if found is None:
            if i == 0:
                raise GridNotFoundError(
                    f"{name}: {cols}x{rows} dot grid not found (the first image defines the working plane)")
            skipped.append(name)
            if progress:
                progress(f"{name}: {cols}x{rows} dot grid not found, skipped")
            continue
        pts, rel_radius = found
        if i == 0:
            first_rel_radius = float(np.nanmedian(rel_radius))
        used_names.append(name)
        img_points.append(pts.reshape(-1, 1, 2).astype(np.float64))
        if progress:
            progress(f"{name}: grid found")
    if len(img_points) < min_views:
        missing = f"; not found in: {', '.join(skipped)}" if skipped else ""
        raise GridNotFoundError(
            f"calibration needs the grid in at least {min_views} views, found it in {len(img_points)}{missing}")
    flags = cv2.CALIB_FIX_K3
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    measured = img_points
    radius_m = first_rel_radius * pitch_m  # the first view is near fronto-parallel
    for _ in range(3):
        rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(
            [obj] * len(img_points), [p.astype(np.float32) for p in img_points], size, None, None,
            flags=flags, criteria=criteria)
        if not math.isfinite(radius_m) or radius_m <= 0:
            break
        # re-estimate with centroids moved onto the projected dot centres
        img_points = [m - disc_centroid_offsets(obj, radius_m, rv, tv, k, dist).reshape(-1, 1, 2)
                      for m, rv, tv in zip(measured, rvecs, tvecs)]
    per_view = []
    for pts, rv, tv in zip(img_points, rvecs, tvecs):
        proj, _ = cv2.projectPoints(obj, rv, tv, k, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((proj - pts) ** 2, axis=2)))))
    rot = cv2.Rodrigues(rvecs[0])[0]
    camera = Camera(size[0], size[1], k, dist.ravel()[:5], rot, tvecs[0].ravel())
    return Calibration(camera=camera, grid=(cols, rows), pitch_m=float(pitch_m), rms_reprojection_px=float(rms),
                       per_view_rms_px=per_view, images=used_names, skipped=skipped,
                       image_points=[p.reshape(-1, 2) for p in img_points])
