"""Template patterns: a grey ROI cut from an image, its features, and their storage.

Features (computed from the grey template, eq 50):
- kind "object": an object stands out from its background inside the ROI (Otsu split,
  the class that touches the ROI border less, one connected blob clear of the border).
  The reference point is the object's sub-pixel centroid (coverage-weighted), the support
  (the pixels matching uses) is the object plus a 3-pixel band around its outline.
- kind "patch": anything else (texture, a photograph). The reference point is the ROI
  centre, the support the largest disc inside the ROI.
- symmetry order n: the largest n in (12, 8, 6, 5, 4, 3, 2) such that the template matches
  itself rotated by every multiple of 360/n deg (1 if none); angles are reported mod 360/n.

Storage: a directory holding ``template.png`` (the grey ROI, lossless), ``support.png``
(the support mask) and ``template.json`` (format "tpmgen-vision-template", version 1:
ROI, source image, reference point, kind, symmetry). See docs/vision.md.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import cv2
import numpy as np

from tpmgen.vision.errors import VisionError, VisionInputError
from tpmgen.vision.grayscale import to_gray

FORMAT = "tpmgen-vision-template"
VERSION = 1
SYMMETRY_CANDIDATES = (12, 8, 6, 5, 4, 3, 2)
SUPPORT_BAND_PX = 3
MIN_SIZE_PX = 12


@dataclass
class TemplateFeatures:
    kind: str  # "object" or "patch"
    reference_px: tuple[float, float]  # (x, y) in template pixel coordinates
    support: np.ndarray = field(repr=False)  # uint8 0/255, template shape
    symmetry: int
    polarity: int  # +1: object brighter than background, -1 darker, 0 for a patch
    radius_px: float  # farthest support pixel from the reference point

    @property
    def period_deg(self) -> float:
        return 360.0 / self.symmetry


def _masked_ncc(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    x = a[mask].astype(np.float64)
    y = b[mask].astype(np.float64)
    if x.size < 8:
        return -1.0
    x -= x.mean()
    y -= y.mean()
    den = math.sqrt(float(x @ x) * float(y @ y))
    return float(x @ y) / den if den > 0 else -1.0


def rotate_about(image: np.ndarray, centre, angle_deg: float, out_size=None, out_centre=None, interp=cv2.INTER_LINEAR):
    """Rotates ``image`` by ``angle_deg`` (from +x towards +y of the pixel grid) about ``centre``,
    placing ``centre`` at ``out_centre`` of an ``out_size`` (w, h) canvas."""
    h, w = image.shape[:2]
    out_size = out_size or (w, h)
    out_centre = out_centre if out_centre is not None else centre
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    # dst = R (src - centre) + out_centre
    m = np.array([[c, -s, out_centre[0] - c * centre[0] + s * centre[1]],
                  [s, c, out_centre[1] - s * centre[0] - c * centre[1]]])
    return cv2.warpAffine(image, m, out_size, flags=interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def symmetry_order(image: np.ndarray, support: np.ndarray, reference) -> int:
    """The largest n for which the support region matches itself rotated by k*360/n."""
    img = image.astype(np.float32)
    mask = (support > 0).astype(np.uint8)
    ys, xs = np.nonzero(mask)
    radius = float(np.max(np.hypot(xs - reference[0], ys - reference[1]))) if xs.size else 0.0
    scale = min(1.0, 32.0 / max(radius, 1.0))
    if scale < 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        mask = cv2.resize(mask, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_NEAREST)
    ref = ((reference[0] + 0.5) * scale - 0.5, (reference[1] + 0.5) * scale - 0.5)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    inner = cv2.erode(mask, np.ones((3, 3), np.uint8)) > 0

    def score(angle):
        rot = rotate_about(img, ref, angle)
        rmask = rotate_about(inner.astype(np.uint8), ref, angle, interp=cv2.INTER_NEAREST) > 0
        return _masked_ncc(img, rot, inner & rmask)

    angles = np.arange(0, 360, 3)
    profile = np.array([score(a) for a in angles])
    floor = float(profile.min())
    if 1.0 - floor < 0.02:  # looks the same at every angle (a disc)
        return 12
    best = 1
    for n in SYMMETRY_CANDIDATES:
        rel = [(score(k * 360.0 / n) - floor) / (1.0 - floor) for k in range(1, n)]
        if min(rel) >= 0.8:
            best = n
            break
    return best


def _plane_fit(values, xx, yy):
    a = np.column_stack([np.ones(values.size), xx, yy])
    return np.linalg.lstsq(a, values, rcond=None)[0]


def _coverage(img, blob, valid, xx, yy) -> np.ndarray:
    """Sub-pixel object coverage (0..1): 1 well inside, 0 well outside, and across the outline
    the grey level normalized between planes fitted to the object's and the background's
    light, so that uneven lighting does not pull the centroid."""
    k5 = np.ones((5, 5), np.uint8)
    core = cv2.erode(blob.astype(np.uint8), k5) > 0
    near = cv2.dilate(blob.astype(np.uint8), k5) > 0
    ring = (cv2.dilate(blob.astype(np.uint8), np.ones((11, 11), np.uint8)) > 0) & ~near & valid
    inner = cv2.erode(core.astype(np.uint8), k5) > 0
    if np.count_nonzero(inner) < 10 or np.count_nonzero(ring) < 10:
        return blob.astype(np.float64)
    f = _plane_fit(img[inner].astype(np.float64), xx[inner], yy[inner])
    b = _plane_fit(img[ring].astype(np.float64), xx[ring], yy[ring])
    fg = f[0] + f[1] * xx + f[2] * yy
    bg = b[0] + b[1] * xx + b[2] * yy
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = np.clip((img - bg) / (fg - bg), 0.0, 1.0)
    alpha = np.where(core, 1.0, np.where(near, np.nan_to_num(alpha), 0.0))
    return alpha


def analyze(image: np.ndarray, valid: np.ndarray | None = None, symmetry: int | None = None) -> TemplateFeatures:
    """Features of a grey template (see the module docstring); ``valid`` masks usable pixels."""
    img = image.astype(np.float32)
    h, w = img.shape
    valid = np.ones((h, w), bool) if valid is None else valid.astype(bool)
    smooth = cv2.GaussianBlur(img, (0, 0), 1.0)
    u8 = np.clip(smooth, 0, 255).astype(np.uint8)
    vals = u8[valid]
    kind, polarity, reference, support = "patch", 0, None, None
    if vals.size >= 64 and float(vals.std()) > 3.0:
        thr, _ = cv2.threshold(vals.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        bright = (smooth > thr) & valid
        dark = (smooth <= thr) & valid
        border = np.zeros((h, w), bool)
        border[:2, :] = border[-2:, :] = border[:, :2] = border[:, -2:] = True
        border |= cv2.dilate((~valid).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        for cls, pol in sorted(((bright, 1), (dark, -1)), key=lambda c: np.count_nonzero(c[0] & border)):
            n, labels, stats, _ = cv2.connectedComponentsWithStats(cls.astype(np.uint8), connectivity=8)
            if n < 2:
                continue
            comp = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            blob = labels == comp
            frac = np.count_nonzero(blob) / float(np.count_nonzero(valid))
            if np.any(blob & border) or not 0.03 <= frac <= 0.9:
                break  # the less border-touching class is not a clean object: a patch
            # fill holes: everything not reachable from the border through the background
            inv = (~blob).astype(np.uint8)
            n2, lab2 = cv2.connectedComponents(inv, connectivity=4)
            outside = set(np.unique(lab2[border & ~blob]).tolist())
            holes = (inv > 0) & ~np.isin(lab2, list(outside))
            blob |= holes
            fg = float(np.median(img[blob]))
            ring = (cv2.dilate(blob.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0) & ~blob & valid
            bg = float(np.median(img[ring])) if np.any(ring) else float(np.median(img[~blob & valid]))
            if abs(fg - bg) < 5.0:
                break
            yy, xx = np.mgrid[0:h, 0:w]
            alpha = _coverage(img, blob, valid, xx, yy)
            total = float(alpha.sum())
            reference = (float((alpha * xx).sum() / total), float((alpha * yy).sum() / total))
            band = 2 * SUPPORT_BAND_PX + 1
            support = (cv2.dilate(blob.astype(np.uint8), np.ones((band, band), np.uint8)) > 0) & valid
            kind, polarity = "object", pol
            break
    if kind == "patch":
        reference = ((w - 1) / 2.0, (h - 1) / 2.0)
        yy, xx = np.mgrid[0:h, 0:w]
        rad = min(w, h) / 2.0 - 1.0
        support = ((xx - reference[0]) ** 2 + (yy - reference[1]) ** 2 <= rad * rad) & valid
    support_u8 = support.astype(np.uint8) * 255
    if np.count_nonzero(support) < 50:
        raise VisionInputError("template has too few usable pixels (make the ROI larger)")
    if symmetry is None:
        symmetry = symmetry_order(img, support_u8, reference)
    elif int(symmetry) < 1 or 360 % int(symmetry):
        raise VisionInputError(f"symmetry must be a positive divisor of 360, got {symmetry}")
    ys, xs = np.nonzero(support)
    radius = float(np.max(np.hypot(xs - reference[0], ys - reference[1])))
    return TemplateFeatures(kind, reference, support_u8, int(symmetry), polarity, radius)


def parse_roi(text: str) -> tuple[int, int, int, int]:
    parts = text.split(",")
    try:
        x, y, w, h = (int(p) for p in parts)
    except ValueError:
        raise VisionInputError(f"--roi must be X,Y,W,H (four integers in pixels), got {text!r}") from None
    return (x, y, w, h)


@dataclass
class Template:
    """A grey template cut from a source image, with its features."""

    image: np.ndarray  # uint8 grey (eq 50), the ROI
    roi: tuple[int, int, int, int]  # x, y, w, h in the source image
    features: TemplateFeatures
    source: str | None = None
    source_size: tuple[int, int] | None = None  # (w, h) of the source image

    @classmethod
    def from_image(cls, image, roi, source: str | None = None, symmetry: int | None = None) -> "Template":
        """Cuts the template at ``roi`` = (x, y, w, h) from a colour or grey image."""
        gray = to_gray(image)
        ih, iw = gray.shape
        try:
            x, y, w, h = (int(v) for v in roi)
        except (TypeError, ValueError):
            raise VisionInputError(f"roi must be (x, y, w, h), got {roi!r}") from None
        if w < MIN_SIZE_PX or h < MIN_SIZE_PX:
            raise VisionInputError(f"roi {x},{y},{w},{h} is smaller than {MIN_SIZE_PX}x{MIN_SIZE_PX} px")
        if x < 0 or y < 0 or x + w > iw or y + h > ih:
            raise VisionInputError(f"roi {x},{y},{w},{h} is not inside the {iw}x{ih} image")
        patch = gray[y : y + h, x : x + w].copy()
        if float(patch.std()) < 2.0:
            raise VisionInputError(f"roi {x},{y},{w},{h} is flat (no pattern to match)")
        return cls(patch, (x, y, w, h), analyze(patch, symmetry=symmetry), source, (iw, ih))

    def summary(self) -> dict:
        f = self.features
        return {"kind": f.kind, "roi": list(self.roi), "size_px": [self.image.shape[1], self.image.shape[0]],
                "reference_px": list(f.reference_px),
                "reference_in_source_px": [self.roi[0] + f.reference_px[0], self.roi[1] + f.reference_px[1]],
                "symmetry": f.symmetry, "period_deg": f.period_deg, "polarity": f.polarity,
                "radius_px": f.radius_px, "source": self.source}

    def save(self, path) -> str:
        path = os.fspath(path)
        try:
            os.makedirs(path, exist_ok=True)
            for name, img in (("template.png", self.image), ("support.png", self.features.support)):
                if not cv2.imwrite(os.path.join(path, name), img):
                    raise VisionError(f"{path}: cannot write {name}")
            meta = {"format": FORMAT, "version": VERSION, "source_size": list(self.source_size or []),
                    **self.summary()}
            with open(os.path.join(path, "template.json"), "w", encoding="utf-8") as fh:
                json.dump(meta, fh, indent=2, sort_keys=True)
                fh.write("\n")
        except OSError as exc:
            raise VisionError(f"{path}: cannot write template: {exc.strerror}") from None
        return path

    @classmethod
    def load(cls, path) -> "Template":
        path = os.fspath(path)
        meta_path = os.path.join(path, "template.json")
        if not os.path.isdir(path):
            raise VisionInputError(f"{path}: template not found (expected a directory made by 'vision template')")
        from tpmgen.inputs import read_image_file, read_json

        meta = read_json(meta_path, "template metadata (JSON) made by 'vision template'", error=VisionInputError)
        if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("version") != VERSION:
            raise VisionInputError(f"{meta_path}: not a tpmgen vision template (format {FORMAT!r} v{VERSION})")
        image = read_image_file(os.path.join(path, "template.png"), cv2.IMREAD_GRAYSCALE, error=VisionInputError)
        support = read_image_file(os.path.join(path, "support.png"), cv2.IMREAD_GRAYSCALE, error=VisionInputError)
        if image is None or support is None or image.shape != support.shape:
            raise VisionInputError(f"{path}: template.png or support.png missing or unreadable")
        try:
            feats = TemplateFeatures(str(meta["kind"]), tuple(float(v) for v in meta["reference_px"]), support,
                                     int(meta["symmetry"]), int(meta["polarity"]), float(meta["radius_px"]))
            roi = tuple(int(v) for v in meta["roi"])
            size = tuple(int(v) for v in meta.get("source_size") or []) or None
        except (KeyError, TypeError, ValueError) as exc:
            raise VisionInputError(f"{meta_path}: template metadata incomplete: {exc}") from None
        return cls(image, roi, feats, meta.get("source"), size)
