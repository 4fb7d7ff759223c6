"""A pinhole camera with OpenCV's lens distortion model and a pose over the working plane.

World points are in metres. The camera's pose maps world to camera coordinates,
``X_c = R X_w + t``; the camera looks along its +z axis, image u to the right, v down.
The distortion model is OpenCV's (k1, k2, p1, p2, k3), so a ``Camera`` and
``cv2.projectPoints`` agree, and a calibration result is itself a ``Camera``.

"Height" always means distance from the world plane z = 0 towards the camera, whichever
side of the plane the camera is on (a calibration grid's z axis may point either way).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tpmgen.vision.errors import VisionInputError


def _as_matrix3(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise VisionInputError(f"{name} must be a finite 3x3 matrix, got shape {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class Camera:
    """Intrinsics, distortion and pose of one camera; all lengths in metres, image in pixels."""

    width: int
    height: int
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray = field(default_factory=lambda: np.zeros(5))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        if int(self.width) < 8 or int(self.height) < 8:
            raise VisionInputError(f"image size must be at least 8x8, got {self.width}x{self.height}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        k = _as_matrix3(self.camera_matrix, "camera_matrix")
        if k[0, 0] <= 0 or k[1, 1] <= 0:
            raise VisionInputError(f"focal lengths must be positive, got fx={k[0, 0]}, fy={k[1, 1]}")
        object.__setattr__(self, "camera_matrix", k)
        d = np.zeros(5)
        given = np.asarray(self.dist_coeffs, dtype=np.float64).ravel()
        if given.size > 5 or not np.all(np.isfinite(given)):
            raise VisionInputError("dist_coeffs must be up to 5 finite numbers (k1, k2, p1, p2, k3)")
        d[: given.size] = given
        object.__setattr__(self, "dist_coeffs", d)
        r = _as_matrix3(self.rotation, "rotation")
        if abs(np.linalg.det(r) - 1.0) > 1e-6 or np.abs(r @ r.T - np.eye(3)).max() > 1e-6:
            raise VisionInputError("rotation must be a proper rotation matrix")
        object.__setattr__(self, "rotation", r)
        t = np.asarray(self.translation, dtype=np.float64).ravel()
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise VisionInputError("translation must be 3 finite numbers (m)")
        object.__setattr__(self, "translation", t)

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def look_at(cls, width, height, camera_matrix, dist_coeffs, center_m, target_m, down_hint):
        """A camera at ``center_m`` looking at ``target_m``; image v (down) points along
        ``down_hint`` projected onto the image plane."""
        c = np.asarray(center_m, dtype=np.float64)
        z = np.asarray(target_m, dtype=np.float64) - c
        z /= np.linalg.norm(z)
        down = np.asarray(down_hint, dtype=np.float64)
        y = down - z * (down @ z)
        if np.linalg.norm(y) < 1e-9:
            raise VisionInputError("down_hint must not be parallel to the viewing direction")
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        rot = np.vstack([x, y, z])
        return cls(width, height, camera_matrix, dist_coeffs, rot, -rot @ c)

    @property
    def center_m(self) -> np.ndarray:
        """Camera centre in world coordinates."""
        return -self.rotation.T @ self.translation

    @property
    def up_sign(self) -> float:
        """+1 if the camera is on the +z side of the world plane, -1 otherwise."""
        return 1.0 if self.center_m[2] >= 0 else -1.0

    @property
    def rvec(self) -> np.ndarray:
        import cv2

        return cv2.Rodrigues(self.rotation)[0].ravel()

    def key(self) -> tuple:
        """A hashable identity used to cache per-camera precomputations."""
        return (self.width, self.height, self.camera_matrix.tobytes(), self.dist_coeffs.tobytes(),
                self.rotation.tobytes(), self.translation.tobytes())

    # -- lens model -----------------------------------------------------------------------
    def distort_normalized(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Undistorted normalized coordinates -> distorted normalized coordinates (OpenCV model)."""
        k1, k2, p1, p2, k3 = self.dist_coeffs
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return xd, yd

    def normalized_to_pixel(self, x, y):
        k = self.camera_matrix
        xd, yd = self.distort_normalized(np.asarray(x, float), np.asarray(y, float))
        return k[0, 0] * xd + k[0, 1] * yd + k[0, 2], k[1, 1] * yd + k[1, 2]

    def pixel_to_normalized(self, u, v, iterations: int = 60, tol: float = 1e-13):
        """Distorted pixels -> undistorted normalized coordinates, by fixed-point iteration.

        Iterates until the correction falls below ``tol`` (about 1e-10 px), which the
        renderer relies on for exact ground truth; raises if the lens model does not converge.
        """
        k = self.camera_matrix
        v = np.asarray(v, dtype=np.float64)
        yd = (v - k[1, 2]) / k[1, 1]
        xd = (np.asarray(u, dtype=np.float64) - k[0, 2] - k[0, 1] * yd) / k[0, 0]
        k1, k2, p1, p2, k3 = self.dist_coeffs
        if not np.any(self.dist_coeffs):
            return xd, yd
        x, y = xd.copy(), yd.copy()
        for _ in range(iterations):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            xn = (xd - dx) / radial
            yn = (yd - dy) / radial
            step = max(float(np.max(np.abs(xn - x), initial=0.0)), float(np.max(np.abs(yn - y), initial=0.0)))
            x, y = xn, yn
            if step < tol:
                return x, y
        from tpmgen.vision.errors import VisionError

        raise VisionError("lens distortion could not be inverted (distortion too strong for this image)")

    # -- geometry -------------------------------------------------------------------------
    def project(self, points_m) -> np.ndarray:
        """World points (N, 3) in metres -> distorted pixel coordinates (N, 2)."""
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        pc = p @ self.rotation.T + self.translation
        if np.any(pc[:, 2] <= 0):
            raise VisionInputError("a point to project lies behind the camera")
        u, v = self.normalized_to_pixel(pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2])
        return np.stack([u, v], axis=1)

    def pixel_rays(self, u, v) -> np.ndarray:
        """Pixels -> world ray directions (..., 3), not normalized (camera z component 1)."""
        x, y = self.pixel_to_normalized(u, v)
        return self.normalized_rays(x, y)

    def normalized_rays(self, x, y) -> np.ndarray:
        d = np.stack([x, y, np.ones_like(x)], axis=-1)
        return d @ self.rotation  # R^T d for row vectors

    def pixel_to_world(self, u, v, height_m: float = 0.0):
        """Pixels -> (x, y) in metres on the plane ``height_m`` above the world plane.

        Undistorts, then intersects the viewing ray with the plane; scalars give floats.
        """
        scalar = np.isscalar(u) and np.isscalar(v)
        d = self.pixel_rays(np.atleast_1d(u), np.atleast_1d(v))
        x, y = self.rays_to_plane(d, height_m)
        if scalar:
            return float(x[0]), float(y[0])
        return x, y

    def rays_to_plane(self, rays: np.ndarray, height_m: float = 0.0):
        c = self.center_m
        z = self.up_sign * float(height_m)
        dz = rays[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (z - c[2]) / dz
        s = np.where(s > 0, s, np.nan)  # rays that never reach the plane
        return c[0] + s * rays[..., 0], c[1] + s * rays[..., 1]

    def world_to_pixel(self, x, y, height_m: float = 0.0):
        """(x, y) on the plane ``height_m`` above the world plane -> distorted pixels."""
        scalar = np.isscalar(x) and np.isscalar(y)
        xa, ya = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        pts = np.stack([xa.ravel(), ya.ravel(), np.full(xa.size, self.up_sign * float(height_m))], axis=1)
        uv = self.project(pts)
        if scalar:
            return float(uv[0, 0]), float(uv[0, 1])
        return uv[:, 0].reshape(xa.shape), uv[:, 1].reshape(xa.shape)

    def footprint_m(self, height_m: float = 0.0) -> float:
        """Size of one pixel on the plane at the image centre (m/px)."""
        u0, v0 = (self.width - 1) / 2.0, (self.height - 1) / 2.0
        x0, y0 = self.pixel_to_world(u0, v0, height_m)
        x1, y1 = self.pixel_to_world(u0 + 1.0, v0, height_m)
        x2, y2 = self.pixel_to_world(u0, v0 + 1.0, height_m)
        return float(np.sqrt(abs((x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0))))

    # -- serialisation --------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "image_size": [self.width, self.height],
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.tolist(),
            "rotation": self.rotation.tolist(),
            "translation_m": self.translation.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Camera":
        try:
            w, h = data["image_size"]
            return cls(w, h, data["camera_matrix"], data["dist_coeffs"], data["rotation"], data["translation_m"])
        except (KeyError, TypeError, ValueError) as exc:
            raise VisionInputError(f"camera description is incomplete or malformed: {exc}") from None


def default_camera(height_m: float = 0.55, tilt_deg: float = 8.0, width: int = 1280, height: int = 720) -> Camera:
    """A Logitech C920-like webcam at 1280x720 over the belt plane (z = 0, z up).

    Belt frame: x across the belt, y along it (the conveyor's direction of travel), which
    appears along the image's v axis. The camera is pitched by ``tilt_deg`` so the plane is
    seen in true perspective; its optical axis meets the belt at the origin.
    """
    if not 0.1 <= height_m <= 5.0:
        raise VisionInputError(f"camera height must be within 0.1-5 m, got {height_m}")
    if not 0.0 <= tilt_deg < 45.0:
        raise VisionInputError(f"camera tilt must be within 0-45 deg, got {tilt_deg}")
    scale = width / 1280.0
    k = np.array([[930.0 * scale, 0.0, 646.0 * scale], [0.0, 930.0 * scale, 356.0 * scale], [0.0, 0.0, 1.0]])
    dist = np.array([0.085, -0.21, 0.0006, -0.0004, 0.0])
    tilt = np.radians(tilt_deg)
    center = np.array([0.0, -height_m * np.tan(tilt), height_m])
    return Camera.look_at(width, height, k, dist, center, [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
