"""Synthetic conveyor scenes: a textured belt, hexagonal objects, light, and a camera's view.

The world (belt) frame: the belt surface is the plane z = 0, z up; x across the belt, y along
it, in the direction the conveyor moves. Objects are hexagonal prisms standing on the belt;
the camera sees their top faces at ``height_m`` and their side walls. Ground truth is exact:
each object's pose at time t is ``position + velocity * t`` and the image is its exact
coverage (see ``tpmgen.vision.render``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from tpmgen.vision.camera import Camera
from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.render import (
    Lighting,
    Sensor,
    Surface,
    bbox_from_points,
    centre_ground,
    composite,
)

GRIPPER_RADIUS_RANGE_M = (0.035, 0.065)  # the soft gripper takes objects of radius 35-65 mm

_texture_cache: dict = {}


def belt_texture(seed: int, size: int = 2048) -> np.ndarray:
    """A seamless, zero-mean, unit-variance belt texture tile (fabric-like noise at two scales)."""
    key = (seed, size)
    if key not in _texture_cache:
        rng = np.random.default_rng(seed)

        def periodic_blur(noise, sigma):
            pad = int(4 * sigma) + 1  # wrap-pad so the tile stays seamless
            big = np.pad(noise, pad, mode="wrap")
            return cv2.GaussianBlur(big, (0, 0), sigma)[pad:-pad, pad:-pad]

        fine = periodic_blur(rng.standard_normal((size, size)).astype(np.float32), 1.2)
        coarse = periodic_blur(rng.standard_normal((size, size)).astype(np.float32), 8.0)
        tex = fine / fine.std() + 0.7 * coarse / coarse.std()
        yy = np.arange(size, dtype=np.float32)[:, None]
        tex = tex + 0.4 * np.sin(2 * np.pi * yy / 6.0)  # the weave, across the belt
        tex = (tex - tex.mean()) / tex.std()
        if len(_texture_cache) > 4:
            _texture_cache.clear()
        _texture_cache[key] = tex.astype(np.float32)
    return _texture_cache[key]


@dataclass(frozen=True)
class Belt:
    """The conveyor belt surface: a base colour modulated by a texture that moves with the belt."""

    color_bgr: tuple[float, float, float] = (62.0, 66.0, 60.0)
    texture_contrast: float = 0.16  # relative standard deviation of the texture
    texel_m: float = 0.0005
    seed: int = 7

    def shade(self, x: np.ndarray, y: np.ndarray, travel_m: float) -> np.ndarray:
        tex = belt_texture(self.seed)
        n = tex.shape[0]
        mx = (np.nan_to_num(x) / self.texel_m) % n
        my = ((np.nan_to_num(y) - travel_m) / self.texel_m) % n
        t = cv2.remap(tex, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_WRAP)
        gain = 1.0 + self.texture_contrast * t
        return gain[..., None] * np.asarray(self.color_bgr, dtype=np.float64)


@dataclass(frozen=True)
class Hexagon:
    """A regular hexagonal prism on the belt. ``radius_m`` is the circumradius (centre to vertex),
    ``angle_deg`` the direction of one vertex from the x axis (towards y); pose at t = 0."""

    x_m: float
    y_m: float
    angle_deg: float = 0.0
    radius_m: float = 0.05
    height_m: float = 0.008
    velocity_m_s: tuple[float, float] = (0.0, 0.0)
    top_bgr: tuple[float, float, float] = (70.0, 165.0, 225.0)
    side_bgr: tuple[float, float, float] = (40.0, 75.0, 95.0)

    def __post_init__(self):
        lo, hi = GRIPPER_RADIUS_RANGE_M
        if not lo - 1e-12 <= self.radius_m <= hi + 1e-12:
            raise VisionInputError(
                f"hexagon radius must be within the gripper's {lo * 1e3:.0f}-{hi * 1e3:.0f} mm, "
                f"got {self.radius_m * 1e3:.1f} mm")
        if not 0.0 <= self.height_m <= 0.1:
            raise VisionInputError(f"hexagon height must be within 0-100 mm, got {self.height_m * 1e3:.1f} mm")
        for name in ("x_m", "y_m", "angle_deg"):
            if not math.isfinite(getattr(self, name)):
                raise VisionInputError(f"hexagon {name} must be finite")

    def at(self, t_s: float) -> "Hexagon":
        """The same object moved to its pose at time ``t_s``."""
        vx, vy = self.velocity_m_s
        return replace(self, x_m=self.x_m + vx * t_s, y_m=self.y_m + vy * t_s, velocity_m_s=(0.0, 0.0))

    def vertices(self) -> np.ndarray:
        a = np.radians(self.angle_deg) + np.arange(6) * np.pi / 3
        return np.stack([self.x_m + self.radius_m * np.cos(a), self.y_m + self.radius_m * np.sin(a)], axis=1)


class HexPrismSurface(Surface):
    """Top face (class 1) and side walls (class 2) of a hexagonal prism, seen by ray casting."""

    def __init__(self, hexagon: Hexagon, lighting_gain: float = 1.0):
        self.hex = hexagon
        self.colors = np.array([hexagon.top_bgr, hexagon.side_bgr], dtype=np.float64)
        verts = hexagon.vertices()
        # half-planes n_k . p <= c_k of the hexagon's six edges
        mid = 0.5 * (verts + np.roll(verts, -1, axis=0))
        n = mid - np.array([hexagon.x_m, hexagon.y_m])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        self.normals = n
        self.offsets = np.einsum("kd,kd->k", n, mid)
        self.verts = verts

    def pixel_bbox(self, camera):
        h = self.hex.height_m
        pts = np.vstack([np.c_[self.verts, np.full(6, h)], np.c_[self.verts, np.zeros(6)]])
        return bbox_from_points(camera, pts)

    def _sd(self, x, y):
        return np.max(self.normals[:, 0] * x[..., None] + self.normals[:, 1] * y[..., None] - self.offsets, axis=-1)

    def classify(self, camera, rays):
        xt, yt = camera.rays_to_plane(rays, self.hex.height_m)
        xb, yb = camera.rays_to_plane(rays, 0.0)
        top = self._sd(xt, yt) <= 0
        # Cyrus-Beck: does the segment from the top plane to the belt cross the prism?
        dx, dy = xb - xt, yb - yt
        lo = np.zeros(xt.shape)
        hi = np.ones(xt.shape)
        for (nx, ny), c in zip(self.normals, self.offsets):
            num = c - (nx * xt + ny * yt)
            den = nx * dx + ny * dy
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = num / den
            lo = np.where(den < 0, np.maximum(lo, lam), lo)
            hi = np.where(den > 0, np.minimum(hi, lam), hi)
            lo = np.where((den == 0) & (num < 0), 2.0, lo)
        side = (~top) & (lo <= hi)
        cls = np.zeros(xt.shape, dtype=np.intp)
        cls[side] = 2
        cls[top] = 1
        cls[~np.isfinite(xt)] = 0
        return cls

    def near_boundary(self, camera, rays):
        fp = 2.0 * camera.footprint_m(self.hex.height_m)
        xt, yt = camera.rays_to_plane(rays, self.hex.height_m)
        return np.abs(self._sd(xt, yt)) < fp


@dataclass(frozen=True)
class Scene:
    """A belt, the objects on it, light, and the sensor that images them.

    ``belt_speed_m_s`` moves the belt texture along +y; objects move by their own
    ``velocity_m_s`` (set it to (0, belt_speed) for objects riding the belt).
    """

    objects: tuple[Hexagon, ...] = ()
    belt: Belt = field(default_factory=Belt)
    belt_speed_m_s: float = 0.0
    lighting: Lighting = field(default_factory=Lighting)
    sensor: Sensor = field(default_factory=Sensor)
    supersample: int = 16

    def objects_at(self, t_s: float) -> tuple[Hexagon, ...]:
        return tuple(o.at(t_s) for o in self.objects)


def conveyor_scene(objects, speed_m_s: float = 0.021, **kwargs) -> Scene:
    """A scene whose objects ride a belt moving at ``speed_m_s`` along +y."""
    moving = tuple(replace(o, velocity_m_s=(0.0, speed_m_s)) for o in objects)
    return Scene(objects=moving, belt_speed_m_s=speed_m_s, **kwargs)


def belt_radiance(camera: Camera, belt: Belt, travel_m: float) -> np.ndarray:
    x, y, _ = centre_ground(camera)
    return belt.shade(x, y, travel_m)


def render_radiance(camera: Camera, scene: Scene, t_s: float = 0.0, extra_surfaces=()) -> np.ndarray:
    """Noise-free radiance image (H, W, 3 float, BGR) before the sensor."""
    radiance = belt_radiance(camera, scene.belt, scene.belt_speed_m_s * t_s)
    surfaces = [HexPrismSurface(o) for o in scene.objects_at(t_s)] + list(extra_surfaces)
    composite(camera, radiance, surfaces, scene.supersample)
    radiance *= scene.lighting.gain(camera)[..., None]
    return radiance


def render_scene(camera: Camera, scene: Scene, t_s: float = 0.0, rng=None, extra_surfaces=()) -> np.ndarray:
    """The BGR uint8 frame the camera captures at time ``t_s``.

    ``rng`` (a numpy Generator or an int seed) draws the sensor noise.
    """
    if not math.isfinite(t_s):
        raise VisionInputError("render time must be finite")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    return scene.sensor.apply(render_radiance(camera, scene, t_s, extra_surfaces), rng)
