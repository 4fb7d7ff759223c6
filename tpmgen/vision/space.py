"""Where matching happens: the camera image itself, or a top-down view of the working plane.

``ImageSpace``: matching coordinates are image pixels (no calibration).
``PlaneSpace``: the frame is resampled onto the plane at the object's height, in the
calibration's world frame, at a fixed resolution (metres per pixel). Lens distortion,
perspective and the object's height then no longer change its appearance across the
field (only rotation and translation remain), and a match position converts to metres by
a scale and an offset. Only the parts of the frame a search needs are resampled.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from tpmgen.vision.camera import Camera
from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.grayscale import LazyGray


def pyr_down(image: np.ndarray, levels: int) -> np.ndarray:
    for _ in range(levels):
        image = cv2.pyrDown(image)
    return image


def _full(gray) -> np.ndarray:
    """The whole grey frame (an array, or a ``LazyGray`` converted now)."""
    return gray.full() if isinstance(gray, LazyGray) else gray


def _region(gray, v0: int, v1: int, u0: int, u1: int) -> np.ndarray:
    """Rows v0:v1, columns u0:u1 of the grey frame (a ``LazyGray`` converts only those)."""
    return gray.region(v0, v1, u0, u1) if isinstance(gray, LazyGray) else gray[v0:v1, u0:u1]


def level_coord(x0: float, level: int) -> float:
    """Level-0 pixel coordinate -> the same point in pyramid level ``level`` (pyrDown halves)."""
    return (x0 + 0.5) / (1 << level) - 0.5


def level0_coord(xl: float, level: int) -> float:
    return (xl + 0.5) * (1 << level) - 0.5


class ImageSpace:
    """Matching in image pixels."""

    calibrated = False

    def __init__(self, width: int, height: int):
        self.width, self.height = int(width), int(height)

    def check_frame(self, gray: np.ndarray) -> None:
        pass

    def coarse(self, gray, level: int) -> np.ndarray:
        return pyr_down(_full(gray), level).astype(np.float32)

    def window(self, gray: np.ndarray, x0: int, y0: int, w: int, h: int):
        """Level-0 float32 window [x0, x0+w) x [y0, y0+h) and its 0/1 validity mask."""
        ih, iw = gray.shape
        out = np.zeros((h, w), np.float32)
        valid = np.zeros((h, w), np.float32)
        sx0, sy0 = max(x0, 0), max(y0, 0)
        sx1, sy1 = min(x0 + w, iw), min(y0 + h, ih)
        if sx0 < sx1 and sy0 < sy1:
            out[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = _region(gray, sy0, sy1, sx0, sx1)
            valid[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = 1.0
        return out, valid

    def sampler(self, gray, x0: int, y0: int):
        """None: an image-space window is the frame's own pixels, read as they are."""
        return None

    def to_pixel(self, x: float, y: float):
        return float(x), float(y)

    def from_pixel(self, u: float, v: float):
        return float(u), float(v)

    def to_world(self, x: float, y: float):
        return None, None

    def from_world(self, x_m: float, y_m: float):
        raise VisionInputError("a prediction in metres needs a calibrated matcher")

    def prepare_template(self, template):
        return template.image.astype(np.float32), template.features


class PlaneSpace:
    """Matching on the plane ``height_m`` above the calibrated working plane."""

    calibrated = True

    def __init__(self, camera: Camera, height_m: float = 0.0, resolution_m: float | None = None):
        if not (math.isfinite(height_m) and 0.0 <= height_m < 0.5):
            raise VisionInputError(f"object height must be within 0-500 mm, got {height_m * 1e3:.1f} mm")
        self.camera = camera
        self.height_m = float(height_m)
        self.res = float(resolution_m) if resolution_m else camera.footprint_m(height_m)
        if not self.res > 0:
            raise VisionInputError(f"plane resolution must be positive, got {resolution_m}")
        w, h = camera.width, camera.height
        edge = np.linspace(0, 1, 64)
        us = np.concatenate([edge * (w - 1), np.full(64, w - 1.0), edge * (w - 1), np.zeros(64)])
        vs = np.concatenate([np.zeros(64), edge * (h - 1), np.full(64, h - 1.0), edge * (h - 1)])
        xb, yb = camera.pixel_to_world(us, vs, height_m)
        if not (np.all(np.isfinite(xb)) and np.all(np.isfinite(yb))):
            raise VisionInputError("the camera does not see the whole working plane (horizon in view)")
        self.x0, self.y0 = float(xb.min()), float(yb.min())
        self.width = int(math.ceil((xb.max() - self.x0) / self.res)) + 1
        self.height = int(math.ceil((yb.max() - self.y0) / self.res)) + 1
        if self.width * self.height > 16_000_000:
            raise VisionInputError("plane view would exceed 16 Mpx; choose a coarser resolution")
        gx = self.x0 + self.res * np.arange(self.width)
        gy = self.y0 + self.res * np.arange(self.height)
        xx, yy = np.meshgrid(gx, gy)
        u, v = camera.world_to_pixel(xx, yy, height_m)
        self.map_u = u.astype(np.float32)
        self.map_v = v.astype(np.float32)
        self._coarse_maps: dict = {}

    def check_frame(self, gray: np.ndarray) -> None:
        if gray.shape != (self.camera.height, self.camera.width):
            raise VisionInputError(
                f"frame is {gray.shape[1]}x{gray.shape[0]}, the calibration is for "
                f"{self.camera.width}x{self.camera.height}")

    def _coarse_map(self, level: int):
        if level not in self._coarse_maps:
            f = 1 << level
            wl, hl = -(-self.width // f), -(-self.height // f)
            gx = self.x0 + self.res * ((np.arange(wl) + 0.5) * f - 0.5)
            gy = self.y0 + self.res * ((np.arange(hl) + 0.5) * f - 0.5)
            xx, yy = np.meshgrid(gx, gy)
            u, v = self.camera.world_to_pixel(xx, yy, self.height_m)
            self._coarse_maps[level] = (((u + 0.5) / f - 0.5).astype(np.float32),
                                        ((v + 0.5) / f - 0.5).astype(np.float32))
        return self._coarse_maps[level]

    def coarse(self, gray, level: int) -> np.ndarray:
        mu, mv = self._coarse_map(level)
        small = pyr_down(_full(gray), level)
        return cv2.remap(small, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)

    def window(self, gray, x0: int, y0: int, w: int, h: int):
        """Level-0 float32 window [x0, x0+w) x [y0, y0+h) of the plane view, resampled from the
        part of the frame it needs, and its 0/1 validity mask."""
        sx0, sy0 = max(x0, 0), max(y0, 0)
        sx1, sy1 = min(x0 + w, self.width), min(y0 + h, self.height)
        if (sx0, sy0, sx1, sy1) == (x0, y0, x0 + w, y0 + h):
            mu, mv = self.map_u[y0 : y0 + h, x0 : x0 + w], self.map_v[y0 : y0 + h, x0 : x0 + w]
        else:
            mu = np.full((h, w), -100.0, np.float32)
            mv = np.full((h, w), -100.0, np.float32)
            if sx0 < sx1 and sy0 < sy1:
                mu[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = self.map_u[sy0:sy1, sx0:sx1]
                mv[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = self.map_v[sy0:sy1, sx0:sx1]
        ih, iw = gray.shape
        u_min, u_max, v_min, v_max = float(mu.min()), float(mu.max()), float(mv.min()), float(mv.max())
        all_in = u_min >= 1 and v_min >= 1 and u_max <= iw - 2 and v_max <= ih - 2
        inb = None
        if not all_in:
            inb = (mu >= 1) & (mv >= 1) & (mu <= iw - 2) & (mv <= ih - 2)
            if not np.any(inb):
                return np.zeros((h, w), np.float32), inb.astype(np.float32)
        # the part of the frame the window needs: clip the map's range to the image
        u0 = min(max(int(np.floor(u_min)) - 3, 0), iw - 1)
        v0 = min(max(int(np.floor(v_min)) - 3, 0), ih - 1)
        u1 = max(min(int(np.ceil(u_max)) + 4, iw), u0 + 1)
        v1 = max(min(int(np.ceil(v_max)) + 4, ih), v0 + 1)
        crop = _region(gray, v0, v1, u0, u1).astype(np.float32)
        out = cv2.remap(crop, mu - u0, mv - v0, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
        if inb is None:
            return out, np.ones((h, w), np.float32)
        valid = inb.astype(np.float32)
        return out * valid, valid

    def sampler(self, gray, x0: int, y0: int):
        """Values of the plane view at integer pixels of a window whose corner is (x0, y0),
        resampled from the frame with Lanczos interpolation (8 x 8 taps), for the edge fit.

        The windows (``window``) are resampled with cubic interpolation, which is good enough
        for eq 52 but not for the edges' directions: its error varies along an edge with the
        edge's phase against the camera's pixels and turned the fitted lines by up to 0.02 deg,
        by an amount that depends on the object's place and orientation. Lanczos over a whole
        window cost 1.3-3.4 ms more per tracked frame, so only the band's pixels are resampled
        with it. Pixels whose map falls off the frame get 0 (the window marks them invalid)."""

        def sample(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
            xs, ys = np.asarray(xs) + x0, np.asarray(ys) + y0
            out = np.zeros(xs.shape, np.float64)
            on = (xs >= 0) & (ys >= 0) & (xs < self.width) & (ys < self.height)
            mu = self.map_u[ys[on], xs[on]]
            mv = self.map_v[ys[on], xs[on]]
            ih, iw = gray.shape
            ok = (mu >= 1) & (mv >= 1) & (mu <= iw - 2) & (mv <= ih - 2)
            if not np.any(ok):
                return out
            mu, mv = mu[ok], mv[ok]
            u0, v0 = max(int(np.floor(mu.min())) - 4, 0), max(int(np.floor(mv.min())) - 4, 0)
            u1, v1 = min(int(np.ceil(mu.max())) + 5, iw), min(int(np.ceil(mv.max())) + 5, ih)
            crop = _region(gray, v0, v1, u0, u1).astype(np.float32)
            n = mu.size
            cols = 1024  # remap's maps are kept well inside its size limits
            rows = -(-n // cols)
            mx = np.zeros(rows * cols, np.float32)
            my = np.zeros(rows * cols, np.float32)
            mx[:n], my[:n] = mu - u0, mv - v0
            vals = cv2.remap(crop, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LANCZOS4,
                             borderMode=cv2.BORDER_REPLICATE).reshape(-1)[:n]
            idx = np.flatnonzero(on)[ok]
            out[idx] = vals
            return out

        return sample

    def to_world(self, x: float, y: float):
        return self.x0 + self.res * x, self.y0 + self.res * y

    def from_world(self, x_m: float, y_m: float):
        return (x_m - self.x0) / self.res, (y_m - self.y0) / self.res

    def to_pixel(self, x: float, y: float):
        xm, ym = self.to_world(x, y)
        return self.camera.world_to_pixel(xm, ym, self.height_m)

    def from_pixel(self, u: float, v: float):
        xm, ym = self.camera.pixel_to_world(u, v, self.height_m)
        return self.from_world(xm, ym)

    def template_reference_m(self, template) -> tuple[float, float]:
        """The template's reference point on this plane (metres, grid frame), from what the
        template records: a patch's is the plane point of its reference pixel (the ROI centre);
        an object's is its area centroid on the plane, its coverage weighted by each pixel's
        area on the plane (perspective and lens distortion change that area across the
        object, so the image centroid does not map to the plane centroid)."""
        f = template.features
        rx, ry, rw, rh = template.roi
        if f.kind != "object" or f.coverage is None:
            return self.camera.pixel_to_world(rx + float(f.reference_px[0]), ry + float(f.reference_px[1]),
                                              self.height_m)
        us, vs = np.meshgrid(rx - 0.5 + np.arange(rw + 1, dtype=np.float64),
                             ry - 0.5 + np.arange(rh + 1, dtype=np.float64))
        x, y = self.camera.pixel_to_world(us.ravel(), vs.ravel(), self.height_m)
        x, y = x.reshape(us.shape), y.reshape(us.shape)
        # each pixel's quadrilateral on the plane: area from its diagonals, centre from its corners
        area = 0.5 * np.abs((x[1:, 1:] - x[:-1, :-1]) * (y[1:, :-1] - y[:-1, 1:])
                            - (x[1:, :-1] - x[:-1, 1:]) * (y[1:, 1:] - y[:-1, :-1]))
        cx = 0.25 * (x[:-1, :-1] + x[:-1, 1:] + x[1:, :-1] + x[1:, 1:])
        cy = 0.25 * (y[:-1, :-1] + y[:-1, 1:] + y[1:, :-1] + y[1:, 1:])
        wgt = f.coverage.astype(np.float64) * area
        total = float(wgt.sum())
        return float((wgt * cx).sum() / total), float((wgt * cy).sum() / total)

    def prepare_template(self, template):
        """The template resampled onto this plane (it was cut from a camera image), with its
        features carried over: the kind, polarity and symmetry as recorded, the support and
        coverage resampled, and the reference point mapped (``template_reference_m``). Nothing
        is decided again here. Also sets ``self.template_mapping`` (what the mapping was)."""
        from dataclasses import replace

        if template.source_size and tuple(template.source_size) != (self.camera.width, self.camera.height):
            raise VisionInputError(
                f"template was cut from a {template.source_size[0]}x{template.source_size[1]} image, "
                f"the calibration is for {self.camera.width}x{self.camera.height}")
        rx, ry, rw, rh = template.roi
        cu = np.array([rx, rx + rw - 1, rx, rx + rw - 1], float)
        cv = np.array([ry, ry, ry + rh - 1, ry + rh - 1], float)
        xs, ys = self.camera.pixel_to_world(cu, cv, self.height_m)
        px, py = (xs - self.x0) / self.res, (ys - self.y0) / self.res
        i0, j0 = int(np.floor(px.min())), int(np.floor(py.min()))
        i1, j1 = int(np.ceil(px.max())), int(np.ceil(py.max()))
        gx = self.x0 + self.res * np.arange(i0, i1 + 1)
        gy = self.y0 + self.res * np.arange(j0, j1 + 1)
        xx, yy = np.meshgrid(gx, gy)
        u, v = self.camera.world_to_pixel(xx, yy, self.height_m)
        mu, mv = (u - rx).astype(np.float32), (v - ry).astype(np.float32)
        img = cv2.remap(template.image.astype(np.float32), mu, mv, cv2.INTER_LANCZOS4, borderMode=cv2.BORDER_REPLICATE)
        valid = (mu >= 1) & (mv >= 1) & (mu <= rw - 2) & (mv <= rh - 2)
        f = template.features
        support = cv2.remap((f.support > 0).astype(np.float32), mu, mv, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0.5
        support &= valid
        coverage = None
        if f.coverage is not None:
            coverage = cv2.remap(f.coverage.astype(np.float32), mu, mv, cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_CONSTANT, borderValue=0) * valid
        xm, ym = self.template_reference_m(template)
        ref = ((xm - self.x0) / self.res - i0, (ym - self.y0) / self.res - j0)
        if np.count_nonzero(support) < 50:
            raise VisionInputError("template has too few usable pixels on the plane (make the ROI larger)")
        sy, sx = np.nonzero(support)
        radius = float(np.max(np.hypot(sx - ref[0], sy - ref[1])))
        feats = replace(f, reference_px=(float(ref[0]), float(ref[1])), support=support.astype(np.uint8) * 255,
                        radius_px=radius, coverage=coverage)
        self.template_mapping = {"height_m": self.height_m, "resolution_m": self.res,
                                 "reference_m": [float(xm), float(ym)],
                                 "template_origin_m": [self.x0 + self.res * i0, self.y0 + self.res * j0],
                                 "size_px": [int(img.shape[1]), int(img.shape[0])]}
        return img * valid, feats
