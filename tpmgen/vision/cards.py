"""Flat printed objects, glossy prisms and belt variants for regression scenes, with exact
ground truth.

- ``Card``: a flat rectangle lying on the belt (a printed card, a label, a plain dark plate,
  a textured sheet), its top face at ``height_m``; its face is an image in the card's own
  frame (``Face``), so a print turns and moves with the card. Side walls are not drawn
  (cards are 0.5 mm thick: their wall is under 0.2 px wide anywhere in the field).
- ``GlossyHexPrismSurface``: the hexagonal prism of ``tpmgen.vision.scene`` with a specular
  highlight on its top face. The highlight is fixed in the world (it is the lamp's
  reflection), so it moves over the face as the object moves.
- ``StripedBelt``: the textured belt with stripes at an angle, moving with the belt.

A card's centre (``x_m``, ``y_m``) is its area centroid; ``angle_deg`` turns its width axis
from the belt's x axis towards y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import cv2
import numpy as np

from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.render import Surface, bbox_from_points
from tpmgen.vision.scene import Belt, HexPrismSurface

FACE_TEXEL_M = 0.0004  # printed faces are sampled at 0.4 mm (about 1.5 texels per camera pixel)


def _bilinear(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``image`` (H, W, 3) sampled at texel coordinates (u, v), edges clamped."""
    h, w = image.shape[:2]
    u = np.clip(u, 0.0, w - 1.0)
    v = np.clip(v, 0.0, h - 1.0)
    u0 = np.minimum(np.floor(u).astype(np.intp), w - 2)
    v0 = np.minimum(np.floor(v).astype(np.intp), h - 2)
    fu = (u - u0)[..., None]
    fv = (v - v0)[..., None]
    return ((1 - fu) * (1 - fv) * image[v0, u0] + fu * (1 - fv) * image[v0, u0 + 1]
            + (1 - fu) * fv * image[v0 + 1, u0] + fu * fv * image[v0 + 1, u0 + 1])


@lru_cache(maxsize=16)
def face_image(kind: str, width_m: float, length_m: float, seed: int = 0) -> np.ndarray:
    """The face of a card as a BGR float image at ``FACE_TEXEL_M`` (rows along the length).

    kinds: "photo" (a photograph with a 3 mm white margin), "photo-bleed" (a photograph to
    the edge), "label" (printed text and a logo on a white label), "dark" (a plain dark
    plate), "checker" (a 5 mm grey checker whose mean is the default belt's grey). The image is
    blurred by one texel (about half a camera pixel), as a lens and a pixel's area would."""
    w = max(8, int(round(width_m / FACE_TEXEL_M)))
    h = max(8, int(round(length_m / FACE_TEXEL_M)))
    if kind in ("photo", "photo-bleed"):
        from skimage import data

        photo = [data.astronaut, data.coffee, data.chelsea, data.rocket][seed % 4]()[..., ::-1].astype(np.float32)
        margin = 0 if kind == "photo-bleed" else int(round(0.003 / FACE_TEXEL_M))
        face = np.full((h, w, 3), 235.0, np.float32)
        inner = cv2.resize(photo, (w - 2 * margin, h - 2 * margin), interpolation=cv2.INTER_AREA)
        face[margin : h - margin, margin : w - margin] = inner
    elif kind == "label":
        face = np.full((h, w, 3), (200, 235, 240), np.uint8)  # a cream label (OpenCV draws text on 8 bits)
        rng = np.random.default_rng(seed)
        words = ["TPMGEN", "LOT 4471", "FRAGILE", "12 x 0.5 L", "BEST BEFORE", "SERIAL 0093"]
        scale = h / 260.0
        for k in range(4):
            text = words[int(rng.integers(len(words)))]
            cv2.putText(face, text, (int(0.38 * w), int((0.22 + 0.2 * k) * h)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.9 * scale, (20, 20, 20), max(1, int(2 * scale)), cv2.LINE_AA)
        cx, cy, r = int(0.18 * w), int(0.45 * h), int(0.13 * min(w, h) * 1.6)
        cv2.circle(face, (cx, cy), r, (40, 40, 200), -1, cv2.LINE_AA)  # a red logo
        tri = np.array([[cx - r // 2, cy + r // 3], [cx + r // 2, cy + r // 3], [cx, cy - r // 2]], np.int32)
        cv2.fillPoly(face, [tri], (240, 240, 240), cv2.LINE_AA)
        cv2.rectangle(face, (int(0.05 * w), int(0.85 * h)), (int(0.95 * w), int(0.92 * h)), (150, 60, 20), -1)
        face = face.astype(np.float32)
    elif kind == "dark":
        face = np.full((h, w, 3), (28.0, 30.0, 34.0), np.float32)
    elif kind == "checker":
        yy, xx = np.mgrid[0:h, 0:w]
        period = max(2, int(round(0.005 / FACE_TEXEL_M)))
        check = (((xx // period) + (yy // period)) % 2).astype(np.float32) * 2 - 1
        face = np.repeat((64.0 + 38.0 * check)[..., None], 3, axis=2).astype(np.float32)
    else:
        raise VisionInputError(f"unknown card face {kind!r}")
    return cv2.GaussianBlur(face, (0, 0), 1.0)


@dataclass(frozen=True)
class Card:
    """A flat rectangular object on the belt, its face printed (``face``: see ``face_image``)."""

    x_m: float
    y_m: float
    angle_deg: float = 0.0
    width_m: float = 0.086
    length_m: float = 0.054
    height_m: float = 0.0005
    face: str = "photo"
    seed: int = 0
    velocity_m_s: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        for name in ("x_m", "y_m", "angle_deg", "width_m", "length_m", "height_m"):
            if not math.isfinite(getattr(self, name)):
                raise VisionInputError(f"card {name} must be finite")
        if not (0.01 <= self.width_m <= 0.3 and 0.01 <= self.length_m <= 0.3):
            raise VisionInputError("card sides must be within 10-300 mm")

    def at(self, t_s: float) -> "Card":
        vx, vy = self.velocity_m_s
        return replace(self, x_m=self.x_m + vx * t_s, y_m=self.y_m + vy * t_s, velocity_m_s=(0.0, 0.0))

    def to_card(self, x, y):
        """Belt (x, y) -> the card's own frame (s along its width, t along its length)."""
        a = math.radians(self.angle_deg)
        c, s = math.cos(a), math.sin(a)
        dx, dy = x - self.x_m, y - self.y_m
        return c * dx + s * dy, -s * dx + c * dy

    def from_card(self, s_m, t_m):
        a = math.radians(self.angle_deg)
        c, s = math.cos(a), math.sin(a)
        return self.x_m + c * s_m - s * t_m, self.y_m + s * s_m + c * t_m

    def corners(self) -> np.ndarray:
        hw, hl = self.width_m / 2, self.length_m / 2
        return np.array([self.from_card(sx * hw, sy * hl) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


class CardSurface(Surface):
    """The top face of a ``Card`` (class 1), its colour read from the face image."""

    def __init__(self, card: Card, highlight=None, lighting_gain: float = 1.0):
        self.card = card
        self.image = face_image(card.face, card.width_m, card.length_m, card.seed)
        self.colors = np.array([self.image.reshape(-1, 3).mean(axis=0)], dtype=np.float64)
        self.highlight = highlight

    def pixel_bbox(self, camera):
        return bbox_from_points(camera, np.c_[self.card.corners(), np.full(4, self.card.height_m)])

    def _sd(self, x, y):
        s, t = self.card.to_card(x, y)
        return np.maximum(np.abs(s) - self.card.width_m / 2, np.abs(t) - self.card.length_m / 2)

    def classify(self, camera, rays):
        x, y = camera.rays_to_plane(rays, self.card.height_m)
        cls = (self._sd(x, y) <= 0).astype(np.intp)
        cls[~np.isfinite(x)] = 0
        return cls

    def near_boundary(self, camera, rays):
        fp = 2.0 * camera.footprint_m(self.card.height_m)
        x, y = camera.rays_to_plane(rays, self.card.height_m)
        return np.abs(self._sd(x, y)) < fp

    def shade(self, camera, rays, cls):
        x, y = camera.rays_to_plane(rays, self.card.height_m)
        s, t = self.card.to_card(x, y)
        h, w = self.image.shape[:2]
        u = (s + self.card.width_m / 2) / self.card.width_m * w - 0.5
        v = (t + self.card.length_m / 2) / self.card.length_m * h - 0.5
        col = _bilinear(self.image, u, v).astype(np.float64)
        if self.highlight is not None:
            col = col + self.highlight.add(x, y)[..., None]
        return col


@dataclass(frozen=True)
class Highlight:
    """A specular highlight: the lamp's reflection, a Gaussian spot fixed on the plane."""

    x_m: float = 0.02
    y_m: float = -0.03
    sigma_m: float = 0.012
    gain: float = 120.0  # grey levels added at its centre (clipped by the sensor)

    def add(self, x, y):
        r2 = (np.nan_to_num(x) - self.x_m) ** 2 + (np.nan_to_num(y) - self.y_m) ** 2
        return self.gain * np.exp(-0.5 * r2 / self.sigma_m**2)


class GlossyHexPrismSurface(HexPrismSurface):
    """A hexagonal prism whose top face shows a fixed specular highlight."""

    def __init__(self, hexagon, highlight: Highlight):
        super().__init__(hexagon)
        self.highlight = highlight

    def shade(self, camera, rays, cls):
        col = self.colors[cls - 1].copy()
        top = cls == 1
        if np.any(top):
            x, y = camera.rays_to_plane(rays[top], self.hex.height_m)
            col[top] += self.highlight.add(x, y)[:, None]
        return col


@dataclass(frozen=True)
class StripedBelt(Belt):
    """The textured belt with stripes (period ``stripe_period_m``, turned ``stripe_angle_deg``
    from the belt's x axis), which move with the belt."""

    stripe_period_m: float = 0.008
    stripe_angle_deg: float = 30.0
    stripe_contrast: float = 0.35

    def shade(self, x, y, travel_m):
        base = super().shade(x, y, travel_m)
        a = math.radians(self.stripe_angle_deg)
        phase = (np.nan_to_num(x) * -math.sin(a) + (np.nan_to_num(y) - travel_m) * math.cos(a)) / self.stripe_period_m
        stripe = np.tanh(4.0 * np.sin(2 * np.pi * phase))  # soft-edged square wave
        return base * (1.0 + self.stripe_contrast * stripe)[..., None]


@dataclass(frozen=True)
class Placed:
    """An object of a regression scene as the renderer and the ground truth see it."""

    obj: object  # a Card or a Hexagon
    highlight: Highlight | None = None
    extra: dict = field(default_factory=dict)

    def surface(self):
        from tpmgen.vision.scene import Hexagon

        if isinstance(self.obj, Hexagon):
            return GlossyHexPrismSurface(self.obj, self.highlight) if self.highlight else HexPrismSurface(self.obj)
        return CardSurface(self.obj, self.highlight)
