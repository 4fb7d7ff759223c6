"""Template patterns: a grey ROI cut from an image, its features, and their storage.

What a template is gets decided once, here, and recorded (``locate`` never decides it again):
- kind "object": the whole object in the ROI (``segment``): everything that does not look
  like the background at the ROI's border, in grey level or texture, both polarities as one
  class, its largest part with holes filled; accepted only if the border is one background,
  the part is clear of the border, fills 2-90 % of the ROI and 93 % of its convex hull, and
  the ring around it looks like the border's background. The reference point is its sub-pixel
  area centroid (coverage-weighted), the support the object plus a 3-pixel band.
- kind "patch": anything else (a texture, a photograph, an object cut by the ROI, or asked
  for). The reference point is the ROI centre, the support the largest disc inside the ROI.
- symmetry order n: the largest n in (12, 8, 6, 5, 4, 3, 2) such that the template matches
  itself rotated by every multiple of 360/n deg (1 if none); angles are reported mod 360/n.

Storage: a directory holding ``template.png`` (the grey ROI, lossless), ``support.png``
(the support mask), for an object ``coverage.png`` (16-bit coverage) and ``template.json``
(format "tpmgen-vision-template", version 2, version 1 read too: ROI, source image, kind and
why, reference point, symmetry, and the plane mapping if recorded). See docs/vision.md.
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
VERSION = 2
READABLE_VERSIONS = (1, 2)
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
    reason: str = ""  # why this kind (what the segmentation found)
    coverage: np.ndarray | None = field(default=None, repr=False)  # object: sub-pixel coverage 0..1
    uniform: bool = True  # object: a plain face, perhaps with a highlight (its outline's edges are clean steps)
    outline_gap_px: float | None = None  # object: mean gap between its outline and its convex hull
    highlight: bool = False  # object: a plain face but for a bright or dark spot (a specular highlight)

    @property
    def ragged(self) -> bool:
        """An object whose outline is notched where its face looks like the background: its
        reference point is not known to the targets' accuracy, and locate refuses its matches."""
        return self.kind == "object" and self.outline_gap_px is not None and self.outline_gap_px > RAGGED_GAP_PX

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


def _trimmed_ncc(a: np.ndarray, b: np.ndarray, mask: np.ndarray, trim: float = 0.1) -> float:
    """``_masked_ncc`` without the ``trim`` share of pixels that differ most: a highlight or
    a small mark that does not turn with the object does not hide the shape's symmetry."""
    x = a[mask].astype(np.float64)
    y = b[mask].astype(np.float64)
    if x.size < 8:
        return -1.0
    sx, sy = x.std(), y.std()
    if sx <= 0 or sy <= 0:
        return -1.0
    d = np.abs((x - x.mean()) / sx - (y - y.mean()) / sy)
    keep = d <= np.quantile(d, 1.0 - trim)
    return _masked_ncc(x[keep], y[keep], np.ones(int(keep.sum()), bool))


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
        return _trimmed_ncc(img, rot, inner & rmask)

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


BORDER_MIN_PX = 3
BORDER_FRAC = 0.04  # border strip width as a fraction of the ROI's smaller side
RING_BACKGROUND_MIN = 0.9  # share of the ring around an object that must look like the border
MIN_OBJECT_FRAC, MAX_OBJECT_FRAC = 0.02, 0.9
MIN_SOLIDITY = 0.93  # an object's area over its convex hull's: below, the outline is not trusted
MAX_LIGHT_CHANGE = 0.6  # the most the border's light may change across the ROI (share of its level)
KINDS = ("auto", "object", "patch")


@dataclass
class Segmentation:
    """The outcome of looking for an object in a template: a mask, or why there is none."""

    blob: np.ndarray | None  # bool, template shape: the object (holes filled), None if none
    reason: str
    polarity: int = 0  # +1 brighter than the background, -1 darker, 0 about the same grey
    background: np.ndarray | None = field(default=None, repr=False)  # bool: pixels like the border


def _border_strip(h: int, w: int, valid: np.ndarray, width: int) -> np.ndarray:
    strip = np.zeros((h, w), bool)
    strip[:width, :] = strip[-width:, :] = strip[:, :width] = strip[:, -width:] = True
    # pixels next to invalid ones (outside the camera image) count as border as well
    strip |= cv2.dilate((~valid).astype(np.uint8), np.ones((2 * width + 1, 2 * width + 1), np.uint8)) > 0
    return strip


def _outside_range(values: np.ndarray, ref: np.ndarray, floor: float) -> np.ndarray:
    """True where ``values`` lie outside the 0.5-99.5 % range of ``ref`` widened by a margin."""
    lo, hi = np.quantile(ref, [0.005, 0.995])
    margin = max(floor, 0.2 * float(hi - lo))
    return (values < lo - margin) | (values > hi + margin)


def _uneven_border(resid: np.ndarray, strip: np.ndarray, segments: int = 8) -> str:
    """Why the border strip is not one background (empty if it is): its parts along the
    perimeter differ in grey level by more than three times their own spread (a photograph's
    edge, several surfaces), with the light's gradient removed."""
    h, w = resid.shape
    ys, xs = np.nonzero(strip)
    ang = np.arctan2(ys - (h - 1) / 2.0, xs - (w - 1) / 2.0)
    part = ((ang + np.pi) / (2 * np.pi) * segments).astype(int) % segments
    vals = resid[ys, xs]
    meds, iqrs = [], []
    for k in range(segments):
        v = vals[part == k]
        if v.size < 16:
            continue
        q1, q2, q3 = np.quantile(v, [0.25, 0.5, 0.75])
        meds.append(q2)
        iqrs.append(q3 - q1)
    if len(meds) < 4:
        return ""
    spread = float(max(meds) - min(meds))
    limit = 3.0 * float(np.mean(iqrs)) + 6.0
    return "" if spread <= limit else f"its parts differ by {spread:.0f} grey levels, their own spread allows {limit:.0f}"


def segment(image: np.ndarray, valid: np.ndarray | None = None) -> Segmentation:
    """Looks for the whole object in a template: everything that does not look like the
    background at the ROI's border, in grey level (relative to a plane fitted to the border,
    so that a light gradient does not count) or in texture (local high-pass energy). The
    foreground of both polarities is one class; its largest connected part, with its holes
    filled, is the object if it is clear of the border, fills 2-90 % of the ROI, and the ring
    around it looks like the border (at least 90 % of the ring's pixels in the border's range).
    Otherwise there is no object, and the reason says why."""
    img = image.astype(np.float32)
    h, w = img.shape
    valid = np.ones((h, w), bool) if valid is None else valid.astype(bool)
    bw = max(BORDER_MIN_PX, int(round(BORDER_FRAC * min(h, w))))
    strip = _border_strip(h, w, valid, bw) & valid
    if np.count_nonzero(strip) < 64 or np.count_nonzero(valid) < 256:
        return Segmentation(None, "the ROI is too small to tell an object from its background")
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    g = cv2.GaussianBlur(img, (0, 0), 1.2).astype(np.float64)
    keep = strip.copy()
    for _ in range(3):  # a plane for the background's light, fitted robustly to the border
        coef = _plane_fit(g[keep], xx[keep], yy[keep])
        resid = g - (coef[0] + coef[1] * xx + coef[2] * yy)
        r = resid[strip]
        mad = 1.4826 * float(np.median(np.abs(r - np.median(r)))) + 0.5
        keep = strip & (np.abs(resid - np.median(r)) < 3.0 * mad)
    level = max(float(coef[0] + coef[1] * (w - 1) / 2.0 + coef[2] * (h - 1) / 2.0), 20.0)
    change = abs(float(coef[1])) * (w - 1) + abs(float(coef[2])) * (h - 1)
    if change > MAX_LIGHT_CHANGE * level:  # light does not change this much across an ROI; surfaces do
        return Segmentation(None, f"the ROI's border is not one background (its grey level changes by "
                            f"{change:.0f} across the ROI, {100 * change / level:.0f} % of its level)")
    uneven = _uneven_border(resid, strip)
    if uneven:
        return Segmentation(None, f"the ROI's border is not one background ({uneven})")
    hp = img - cv2.GaussianBlur(img, (0, 0), 2.0)
    energy = np.log(np.sqrt(cv2.GaussianBlur(hp * hp, (0, 0), 3.0)) + 1.0).astype(np.float64)
    # the energy is a 3-px blur of a high-pass: an edge of any kind raises it for about 5 px on
    # either side, so a texture flag is trimmed by that much (it marks textured faces, not edges)
    textured = _outside_range(energy, energy[strip], 0.15).astype(np.uint8)
    textured = cv2.erode(textured, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (11, 11))) > 0
    fg = (_outside_range(resid, resid[strip], 4.0) | textured) & valid
    background = ~fg & valid
    fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    k = max(5, int(0.03 * min(h, w)) | 1)
    fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))) > 0
    fg &= valid
    n, labels, stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
    if n < 2:
        return Segmentation(None, "nothing in the ROI differs from the background at its border", 0, background)
    comp = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    blob = labels == comp
    edge = np.zeros((h, w), bool)
    edge[:2, :] = edge[-2:, :] = edge[:, :2] = edge[:, -2:] = True
    edge |= cv2.dilate((~valid).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    if np.any(blob & edge):
        return Segmentation(None, "the region that differs from the background reaches the ROI border "
                            "(the object is cut by the ROI, or the border is not background)", 0, background)
    inv = (~blob).astype(np.uint8)  # fill holes: what the border cannot reach through the background
    _, lab2 = cv2.connectedComponents(inv, connectivity=4)
    outside = np.unique(lab2[edge & ~blob])
    blob |= (inv > 0) & ~np.isin(lab2, outside)
    frac = np.count_nonzero(blob) / float(np.count_nonzero(valid))
    if not MIN_OBJECT_FRAC <= frac <= MAX_OBJECT_FRAC:
        return Segmentation(None, f"the region that differs from the background fills {100 * frac:.1f} % of "
                            f"the ROI (an object fills {100 * MIN_OBJECT_FRAC:g}-{100 * MAX_OBJECT_FRAC:g} %)",
                            0, background)
    cnts, _ = cv2.findContours(blob.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    hull_area = cv2.contourArea(cv2.convexHull(max(cnts, key=cv2.contourArea)))
    solidity = np.count_nonzero(blob) / max(hull_area, 1.0)
    if solidity < MIN_SOLIDITY:
        return Segmentation(None, f"the outline is not closed: the region fills only {100 * solidity:.0f} % of its "
                            f"convex hull (parts of the object look like the background, or the object is "
                            f"concave)", 0, background)
    rw = max(4, bw)
    ring = (cv2.dilate(blob.astype(np.uint8), np.ones((2 * rw + 5, 2 * rw + 5), np.uint8)) > 0)
    ring &= ~(cv2.dilate(blob.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0) & valid
    if np.count_nonzero(ring) < 32:
        return Segmentation(None, "no background left around the object in the ROI", 0, background)
    ring_bg = np.count_nonzero(ring & background) / float(np.count_nonzero(ring))
    if ring_bg < RING_BACKGROUND_MIN:
        return Segmentation(None, f"only {100 * ring_bg:.0f} % of the ring around the candidate object looks like "
                            f"the background at the ROI border (needs {100 * RING_BACKGROUND_MIN:g} %)",
                            0, background)
    inner = cv2.erode(blob.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    d = float(np.median(resid[inner])) - float(np.median(resid[ring]))
    lo, hi = np.quantile(resid[strip], [0.005, 0.995])
    polarity = 1 if d > 0.5 * (hi - lo) + 4.0 else (-1 if d < -(0.5 * (hi - lo) + 4.0) else 0)
    return Segmentation(blob, f"an object clear of the ROI border fills {100 * frac:.1f} % of the ROI, "
                        f"{100 * ring_bg:.0f} % of the ring around it looks like the border's background",
                        polarity, background)


def _local_coverage(img: np.ndarray, blob: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Sub-pixel coverage for an object whose face is not uniform (a print, a texture): across
    the outline, the grey level between the face's and the background's local levels, measured
    3-5 px inside and outside; where the two are too alike to tell, the mask itself."""
    b8 = blob.astype(np.uint8)
    disc = lambda d: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))  # noqa: E731
    near = (cv2.dilate(b8, disc(7)) > 0) & ~(cv2.erode(b8, disc(7)) > 0)
    # the levels just beyond the blurred step (a print's margin may be only a few pixels wide)
    ib = (cv2.erode(b8, disc(7)) > 0) & ~(cv2.erode(b8, disc(11)) > 0)
    ob = (cv2.dilate(b8, disc(11)) > 0) & ~(cv2.dilate(b8, disc(7)) > 0) & valid

    def local(mask, sigma):
        m = mask.astype(np.float32)
        num = cv2.GaussianBlur(img * m, (0, 0), sigma)
        den = cv2.GaussianBlur(m, (0, 0), sigma)
        with np.errstate(divide="ignore", invalid="ignore"):
            return num / den, den

    out = blob.astype(np.float64)
    done = ~near
    # levels averaged along 4 px of the edge; where they are alike (a fine print whose mean is
    # the background's grey), the levels of the face's pattern right next to each pixel
    for sigma in (4.0, 1.5):
        fg, fden = local(ib, sigma)
        bg, bden = local(ob, sigma)
        with np.errstate(divide="ignore", invalid="ignore"):
            alpha = np.clip((img - bg) / (fg - bg), 0.0, 1.0)
        usable = ~done & (fden > 0.02) & (bden > 0.02) & (np.abs(fg - bg) > 12.0)
        out[usable] = np.nan_to_num(alpha[usable])
        done |= usable
    return out


RAGGED_GAP_PX = 1.0  # mean gap (px) between an object's outline and its convex hull: ragged above


def outline_gap_px(coverage: np.ndarray) -> float:
    """The mean gap between an object's outline (coverage 0.5) and its convex hull, in pixels:
    the hull's area less the object's, over the hull's perimeter. A straight-sided or smoothly
    curved outline gives a fraction of a pixel; one notched wherever the face looks like the
    background (a texture about the belt's grey) a pixel or more."""
    blob = (coverage > 0.5).astype(np.uint8)
    cnts, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cnts:
        return 0.0
    hull = cv2.convexHull(max(cnts, key=cv2.contourArea))
    return float((cv2.contourArea(hull) - cv2.contourArea(max(cnts, key=cv2.contourArea)))
                 / max(cv2.arcLength(hull, True), 1.0))


def _filled(mask: np.ndarray) -> np.ndarray:
    """The largest connected part of ``mask`` with its holes filled."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n < 2:
        return mask.astype(bool)
    blob = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    inv = (~blob).astype(np.uint8)
    _, lab = cv2.connectedComponents(inv, connectivity=4)
    h, w = mask.shape
    edge_labels = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    return blob | ((inv > 0) & ~np.isin(lab, edge_labels))


def _mid_level_blob(img: np.ndarray, blob: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """A plain object's mask at the level half way between its face and its surroundings (the
    segmentation's mask runs out to where the background's range ends, beyond the edge)."""
    b8 = blob.astype(np.uint8)
    face = cv2.erode(b8, np.ones((9, 9), np.uint8)) > 0
    ring = (cv2.dilate(b8, np.ones((15, 15), np.uint8)) > 0) & ~(cv2.dilate(b8, np.ones((5, 5), np.uint8)) > 0) & valid
    if np.count_nonzero(face) < 10 or np.count_nonzero(ring) < 10:
        return blob
    fg, bg = float(np.median(img[face])), float(np.median(img[ring]))
    sm = cv2.GaussianBlur(img, (0, 0), 1.0)
    mid = (sm > 0.5 * (fg + bg)) if fg > bg else (sm < 0.5 * (fg + bg))
    return _filled(mid & (cv2.dilate(b8, np.ones((5, 5), np.uint8)) > 0) & valid)


def _uniform_face(img: np.ndarray, blob: np.ndarray, xx, yy) -> bool:
    """True if the object's face is one grey level up to a light gradient (a plain object)."""
    core = cv2.erode(blob.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0  # clear of the blurred edge
    if np.count_nonzero(core) < 30:
        return False
    v = img[core].astype(np.float64)
    coef = _plane_fit(v, xx[core], yy[core])
    resid = v - (coef[0] + coef[1] * xx[core] + coef[2] * yy[core])
    return float(resid.std()) < 4.0


def _plain_but_for_highlights(img: np.ndarray, coverage: np.ndarray | None) -> bool:
    """True if at least 85 % of the object's face lies within 4 MAD (+3 grey levels) of a
    plane fitted robustly to it: one grey under a light gradient, except for bright or dark
    spots such as a specular highlight (which stays with the lamp, not with the object)."""
    if coverage is None:
        return False
    face = coverage > 0.99
    if np.count_nonzero(face) < 50:
        return False
    h, w = img.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    keep = face.copy()
    for _ in range(3):
        coef = _plane_fit(img[keep].astype(np.float64), xx[keep], yy[keep])
        resid = img - (coef[0] + coef[1] * xx + coef[2] * yy)
        r = resid[face]
        mad = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        keep = face & (np.abs(resid) <= 4.0 * mad + 3.0)
    return mad <= 6.0 and np.count_nonzero(keep) >= 0.85 * np.count_nonzero(face)


def analyze(image: np.ndarray, valid: np.ndarray | None = None, symmetry: int | None = None,
            kind: str = "auto") -> TemplateFeatures:
    """Features of a grey template (see the module docstring); ``valid`` masks usable pixels.

    ``kind``: "auto" takes an object if ``segment`` finds one and a patch otherwise; "object"
    insists on an object (an error with the reason if there is none); "patch" takes a patch."""
    if kind not in KINDS:
        raise VisionInputError(f"template kind must be one of {', '.join(KINDS)}, got {kind!r}")
    img = image.astype(np.float32)
    h, w = img.shape
    valid = np.ones((h, w), bool) if valid is None else valid.astype(bool)
    yy, xx = np.mgrid[0:h, 0:w]
    coverage, uniform, polarity = None, True, 0
    gap = None
    if kind == "patch":
        seg = Segmentation(None, "a patch was asked for (--kind patch)")
    else:
        seg = segment(img, valid)
        if seg.blob is None and kind == "object":
            raise VisionInputError(f"no object in the template: {seg.reason}; use --kind patch or auto")
    if seg.blob is not None:
        blob = seg.blob
        uniform = _uniform_face(img, blob, xx, yy)
        if uniform:
            coverage = _coverage(img, _mid_level_blob(img, blob, valid), valid, xx, yy)
        else:
            coverage = _local_coverage(img, blob, valid)
            coverage = _local_coverage(img, _filled(coverage > 0.5), valid)  # bands about the half level
        total = float(coverage.sum())
        reference = (float((coverage * xx).sum() / total), float((coverage * yy).sum() / total))
        band = 2 * SUPPORT_BAND_PX + 1
        support = (cv2.dilate(blob.astype(np.uint8), np.ones((band, band), np.uint8)) > 0) & valid
        kind_used, polarity = "object", seg.polarity
        reason = seg.reason + (", a plain face" if uniform else ", a printed or textured face")
        gap = outline_gap_px(coverage)
        if gap > RAGGED_GAP_PX:
            ragged = (f"its outline is ragged (a mean gap of {gap:.1f} px to its convex hull, where the face "
                      f"looks like the background), so its centroid is uncertain by up to a pixel")
            if kind == "auto" and seg.polarity != 0:
                # it stands out by its grey level: the ROI's pattern locates it as a patch
                seg = Segmentation(None, ragged)
                coverage, uniform, polarity, gap = None, True, 0, None
            else:  # told from the background by its texture alone, or asked for as an object
                reason += f"; but {ragged}, and locate refuses its matches"
    if seg.blob is None:
        kind_used = "patch"
        reason = seg.reason if kind == "patch" else f"a patch (reference: the ROI centre), because {seg.reason}"
        reference = ((w - 1) / 2.0, (h - 1) / 2.0)
        rad = min(w, h) / 2.0 - 1.0
        support = ((xx - reference[0]) ** 2 + (yy - reference[1]) ** 2 <= rad * rad) & valid
    support_u8 = support.astype(np.uint8) * 255
    if np.count_nonzero(support) < 50:
        raise VisionInputError("template has too few usable pixels (make the ROI larger)")
    # a plain face's symmetry is its outline's: a highlight on it does not turn with it
    plain = kind_used == "object" and (uniform or _plain_but_for_highlights(img, coverage))
    if symmetry is None:
        symmetry = symmetry_order(coverage.astype(np.float32) * 255.0 if plain else img, support_u8, reference)
    elif int(symmetry) < 1 or 360 % int(symmetry):
        raise VisionInputError(f"symmetry must be a positive divisor of 360, got {symmetry}")
    ys, xs = np.nonzero(support)
    radius = float(np.max(np.hypot(xs - reference[0], ys - reference[1])))
    if plain and not uniform:
        reason = reason.replace("a printed or textured face", "a plain face with a highlight")
    return TemplateFeatures(kind_used, reference, support_u8, int(symmetry), polarity, radius, reason,
                            None if coverage is None else coverage.astype(np.float32), bool(plain), gap,
                            bool(plain and not uniform))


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
    plane_view: dict | None = None  # the mapping onto a calibrated plane, if recorded (``record_plane_view``)

    def record_plane_view(self, calibration, height_m: float = 0.0) -> dict:
        """Records how this template maps onto the calibrated plane at ``height_m``: the
        reference point in metres, the resolution, the template's origin on the plane.
        ``locate`` reports it beside its own, which it computes the same way."""
        from tpmgen.vision.space import PlaneSpace

        space = PlaneSpace(calibration.camera, height_m)
        space.prepare_template(self)
        self.plane_view = dict(space.template_mapping)
        return self.plane_view

    @classmethod
    def from_image(cls, image, roi, source: str | None = None, symmetry: int | None = None,
                   kind: str = "auto") -> "Template":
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
        return cls(patch, (x, y, w, h), analyze(patch, symmetry=symmetry, kind=kind), source, (iw, ih))

    def summary(self) -> dict:
        f = self.features
        out = {"kind": f.kind, "kind_reason": f.reason, "plain_face": f.uniform, "roi": list(self.roi),
               "size_px": [self.image.shape[1], self.image.shape[0]],
               "reference_px": list(f.reference_px),
               "reference_in_source_px": [self.roi[0] + f.reference_px[0], self.roi[1] + f.reference_px[1]],
               "symmetry": f.symmetry, "period_deg": f.period_deg, "polarity": f.polarity,
               "radius_px": f.radius_px, "source": self.source, "outline_gap_px": f.outline_gap_px,
               "reference_uncertain": f.ragged, "highlight": f.highlight}
        if self.plane_view is not None:
            out["plane_view"] = self.plane_view
        return out

    def save(self, path) -> str:
        path = os.fspath(path)
        try:
            os.makedirs(path, exist_ok=True)
            files = [("template.png", self.image), ("support.png", self.features.support)]
            if self.features.coverage is not None:  # 16 bits: the centroid needs more than 8
                files.append(("coverage.png", np.rint(np.clip(self.features.coverage, 0, 1) * 65535).astype(np.uint16)))
            for name, img in files:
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
        if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("version") not in READABLE_VERSIONS:
            raise VisionInputError(f"{meta_path}: not a tpmgen vision template (format {FORMAT!r} v{VERSION})")
        image = read_image_file(os.path.join(path, "template.png"), cv2.IMREAD_GRAYSCALE, error=VisionInputError)
        support = read_image_file(os.path.join(path, "support.png"), cv2.IMREAD_GRAYSCALE, error=VisionInputError)
        if image is None or support is None or image.shape != support.shape:
            raise VisionInputError(f"{path}: template.png or support.png missing or unreadable")
        coverage = None
        if os.path.exists(os.path.join(path, "coverage.png")):
            cov = read_image_file(os.path.join(path, "coverage.png"), cv2.IMREAD_UNCHANGED, error=VisionInputError)
            if cov is None or cov.shape != image.shape or cov.dtype != np.uint16:
                raise VisionInputError(f"{path}: coverage.png unreadable or not a 16-bit {image.shape[1]}x"
                                       f"{image.shape[0]} image")
            coverage = cov.astype(np.float32) / 65535.0
        try:
            kind = str(meta["kind"])
            if kind not in ("object", "patch"):
                raise ValueError(f"kind {kind!r} is neither 'object' nor 'patch'")
            feats = TemplateFeatures(kind, tuple(float(v) for v in meta["reference_px"]), support,
                                     int(meta["symmetry"]), int(meta["polarity"]), float(meta["radius_px"]),
                                     str(meta.get("kind_reason", "")), coverage, bool(meta.get("plain_face", True)),
                                     None if meta.get("outline_gap_px") is None else float(meta["outline_gap_px"]),
                                     bool(meta.get("highlight", False)))
            roi = tuple(int(v) for v in meta["roi"])
            size = tuple(int(v) for v in meta.get("source_size") or []) or None
        except (KeyError, TypeError, ValueError) as exc:
            raise VisionInputError(f"{meta_path}: template metadata incomplete: {exc}") from None
        plane_view = meta.get("plane_view") if isinstance(meta.get("plane_view"), dict) else None
        return cls(image, roi, feats, meta.get("source"), size, plane_view)
