"""Ray-cast rendering with exact sub-pixel coverage, and the camera's sensor effects.

Each pixel is the mean radiance over its square footprint. Pixels whose five probe rays
(four corners and centre) all see the same surface class, and that are not close to a
boundary by the surfaces' own distance test, take the centre's value; every other pixel is
supersampled on an S x S grid of rays (16 x 16 by default). A sample's ray comes from
bilinear interpolation of the exactly undistorted corner rays, which over one pixel is
exact to far below 1e-4 px. Edges therefore land where the geometry puts them, not on a
fixed-point grid as with ``fillPoly``'s shift bits.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from tpmgen.vision.camera import Camera
from tpmgen.vision.errors import VisionInputError

_corner_cache: dict = {}


def corner_normalized(camera: Camera) -> np.ndarray:
    """Undistorted normalized coordinates of every pixel corner, shape (H+1, W+1, 2), cached."""
    key = camera.key()
    hit = _corner_cache.get(key)
    if hit is None:
        us = np.arange(camera.width + 1, dtype=np.float64) - 0.5
        vs = np.arange(camera.height + 1, dtype=np.float64) - 0.5
        uu, vv = np.meshgrid(us, vs)
        x, y = camera.pixel_to_normalized(uu, vv)
        hit = np.stack([x, y], axis=-1)
        if len(_corner_cache) >= 4:
            _corner_cache.pop(next(iter(_corner_cache)))
        _corner_cache[key] = hit
    return hit


def centre_normalized(corners: np.ndarray) -> np.ndarray:
    return 0.25 * (corners[:-1, :-1] + corners[:-1, 1:] + corners[1:, :-1] + corners[1:, 1:])


_ground_cache: dict = {}


def centre_ground(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, y) on the plane z = 0 seen by each pixel centre, and the centres' normalized radius^2."""
    key = camera.key()
    hit = _ground_cache.get(key)
    if hit is None:
        ce = centre_normalized(corner_normalized(camera))
        x, y = camera.rays_to_plane(camera.normalized_rays(ce[..., 0], ce[..., 1]), 0.0)
        hit = (x, y, ce[..., 0] ** 2 + ce[..., 1] ** 2)
        if len(_ground_cache) >= 4:
            _ground_cache.pop(next(iter(_ground_cache)))
        _ground_cache[key] = hit
    return hit


@lru_cache(maxsize=8)
def _subpixel_weights(s: int) -> np.ndarray:
    """Bilinear weights of the s*s sample points for the four corners (00, 01, 10, 11)."""
    f = (np.arange(s) + 0.5) / s
    fy, fx = np.meshgrid(f, f, indexing="ij")
    fx, fy = fx.ravel(), fy.ravel()
    return np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)


class Surface:
    """Something the camera can see: classifies rays into classes 1..K (0 = not hit)."""

    colors: np.ndarray  # (K, 3) BGR radiance, 0..255

    def pixel_bbox(self, camera: Camera) -> tuple[int, int, int, int] | None:
        raise NotImplementedError

    def classify(self, camera: Camera, rays: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def near_boundary(self, camera: Camera, rays: np.ndarray) -> np.ndarray:
        """True where a ray is within about a pixel of a boundary (conservative)."""
        return np.zeros(rays.shape[:-1], dtype=bool)


def bbox_from_points(camera: Camera, points_m: np.ndarray, margin_px: int = 3):
    pc = points_m @ camera.rotation.T + camera.translation
    if np.any(pc[:, 2] <= 0):
        return (0, 0, camera.width, camera.height)
    uv = camera.project(points_m)
    u0 = int(np.floor(uv[:, 0].min())) - margin_px
    v0 = int(np.floor(uv[:, 1].min())) - margin_px
    u1 = int(np.ceil(uv[:, 0].max())) + margin_px + 1
    v1 = int(np.ceil(uv[:, 1].max())) + margin_px + 1
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, camera.width), min(v1, camera.height)
    if u0 >= u1 or v0 >= v1:
        return None
    return (u0, v0, u1, v1)


def composite(camera: Camera, radiance: np.ndarray, surfaces, supersample: int = 16) -> np.ndarray:
    """Draws ``surfaces`` (back to front) over ``radiance`` (H, W, 3 float) in place."""
    if supersample < 1:
        raise VisionInputError(f"supersample must be >= 1, got {supersample}")
    corners = corner_normalized(camera)
    weights = _subpixel_weights(supersample)
    for surf in surfaces:
        box = surf.pixel_bbox(camera)
        if box is None:
            continue
        u0, v0, u1, v1 = box
        cn = corners[v0 : v1 + 1, u0 : u1 + 1]
        ce = centre_normalized(cn)
        corner_cls = surf.classify(camera, camera.normalized_rays(cn[..., 0], cn[..., 1]))
        centre_rays = camera.normalized_rays(ce[..., 0], ce[..., 1])
        centre_cls = surf.classify(camera, centre_rays)
        edge = (
            (corner_cls[:-1, :-1] != centre_cls)
            | (corner_cls[:-1, 1:] != centre_cls)
            | (corner_cls[1:, :-1] != centre_cls)
            | (corner_cls[1:, 1:] != centre_cls)
            | surf.near_boundary(camera, centre_rays)
        )
        region = radiance[v0:v1, u0:u1]
        colors = np.asarray(surf.colors, dtype=np.float64)
        shade = getattr(surf, "shade", None)  # a surface whose colour varies over it (a print)
        solid = (~edge) & (centre_cls > 0)
        if shade is None:
            region[solid] = colors[centre_cls[solid] - 1]
        elif np.any(solid):
            region[solid] = shade(camera, centre_rays[solid], centre_cls[solid])
        ey, ex = np.nonzero(edge)
        if ey.size == 0:
            continue
        c4 = np.stack([cn[ey, ex], cn[ey, ex + 1], cn[ey + 1, ex], cn[ey + 1, ex + 1]], axis=1)  # (N,4,2)
        # chunks keep the sample arrays to a few tens of MB
        chunk = max(1, 200000 // weights.shape[0])
        for start in range(0, ey.size, chunk):
            sl = slice(start, start + chunk)
            samples = np.einsum("sk,nkd->nsd", weights, c4[sl])  # (n, S*S, 2)
            cls = surf.classify(camera, camera.normalized_rays(samples[..., 0], samples[..., 1]))
            behind = region[ey[sl], ex[sl]]  # what the surface does not cover
            if shade is None:
                table = np.vstack([np.zeros((1, 3)), colors])
                col = table[cls]  # (n, S*S, 3)
            else:
                rays = camera.normalized_rays(samples[..., 0], samples[..., 1])
                col = np.zeros(cls.shape + (3,))
                hit = cls > 0
                if np.any(hit):
                    col[hit] = shade(camera, rays[hit], cls[hit])
            miss = (cls == 0).mean(axis=1)[:, None]
            region[ey[sl], ex[sl]] = col.sum(axis=1) / cls.shape[1] + miss * behind
    return radiance


@dataclass(frozen=True)
class Lighting:
    """Illumination: a linear gradient over the world plane and lens vignetting."""

    level: float = 1.0
    gradient_per_m: tuple[float, float] = (0.35, -0.25)  # relative change of light per metre in x, y
    vignetting: float = 0.3  # gain = (1 + vignetting r^2)^-2, r = normalized image radius

    def gain(self, camera: Camera) -> np.ndarray:
        x, y, r2 = centre_ground(camera)
        x = np.nan_to_num(x)
        y = np.nan_to_num(y)
        g = self.level * (1.0 + self.gradient_per_m[0] * x + self.gradient_per_m[1] * y)
        g = g / (1.0 + self.vignetting * r2) ** 2
        return np.clip(g, 0.05, None)


@dataclass(frozen=True)
class Sensor:
    """What the camera does to the light: optical blur, noise, 8-bit quantization, JPEG."""

    blur_sigma_px: float = 0.8
    read_noise: float = 1.2  # grey levels, standard deviation
    shot_noise: float = 0.08  # variance per grey level of signal (photon noise)
    jpeg_quality: int | None = 92  # None: no compression

    def __post_init__(self):
        if self.blur_sigma_px < 0 or self.read_noise < 0 or self.shot_noise < 0:
            raise VisionInputError("sensor blur and noise must be non-negative")
        if self.jpeg_quality is not None and not 1 <= int(self.jpeg_quality) <= 100:
            raise VisionInputError(f"jpeg_quality must be 1-100 or None, got {self.jpeg_quality}")

    def apply(self, radiance: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        img = radiance.astype(np.float32)
        if self.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        if self.read_noise > 0 or self.shot_noise > 0:
            sigma = np.sqrt(self.read_noise**2 + self.shot_noise * np.clip(img, 0, None))
            img = img + sigma * rng.standard_normal(img.shape).astype(np.float32)
        out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        if self.jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(self.jpeg_quality)])
            out = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
        return out


IDEAL_SENSOR = Sensor(blur_sigma_px=0.0, read_noise=0.0, shot_noise=0.0, jpeg_quality=None)
