"""Template matching by normalized cross-correlation (eq 52), coarse to fine over position and
rotation, with sub-pixel, sub-degree refinement.

Full search: at the top level of an image pyramid (the template about 7+ px in radius there)
the template, rotated in steps that move its rim by about one pixel over one symmetry
period, is correlated with the whole frame by eq 52 as ``cv2.matchTemplate`` (TM_CCOEFF_NORMED)
computes it, by the DFT with the rotations' spectra kept (``tpmgen.vision.sweep``). The best
peaks are refined level by level down to full resolution by Gauss-Newton maximization of eq 52
over (x, y, angle) (``tpmgen.vision.align``).
Tracking: with a predicted pose, only a window around it and the angles near it are searched.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import cv2
import numpy as np

from tpmgen.vision.align import AlignLevel, _sample, align, robust_align, smooth
from tpmgen.vision.edges import EdgeModel
from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.grayscale import LazyGray
from tpmgen.vision.space import ImageSpace, PlaneSpace, level0_coord, level_coord, pyr_down
from tpmgen.vision.sweep import SpectralSweep
from tpmgen.vision.template import Template, rotate_about

MIN_TOP_RADIUS_PX = 7.0  # template radius at the top pyramid level
MAX_LEVELS = 4
TEXTURE_MAX_LEVEL = 1  # the top level for an object told from the background by texture only
ABANDON_SCORE = 0.5  # a candidate correlating less than this at a coarse level is dropped
COARSE_MARGIN = 0.12  # refine coarse peaks within this of the best coarse score
AMBIGUITY_MARGIN = 0.05  # a distinct second match within this of the best's score: ambiguous
DISTINCT_ANGLE_DEG = 3.0  # matches this far apart in angle (mod the period) are distinct...
DISTINCT_FRACTION = 0.25  # ...or this far apart in position (times the template's radius)
SCALE_PROBE = 0.04  # the scale check evaluates eq 52 at 1 + k this (k = -1, 0, 1 and on to the best)
SCALE_POINTS = 3000  # support points it uses (an even subset)
SCALE_TOLERANCE = 0.03  # a match whose best scale is further than this from 1 is implausible
# locate polishes only the candidates within this of the best eq 52 score; the others can be
# neither the best nor a second within AMBIGUITY_MARGIN of it, as long as the polish lowers no
# polished candidate's score by more than POLISH_MARGIN - AMBIGUITY_MARGIN - 0.01 (else all are)
POLISH_MARGIN = 0.1


def symmetrized(image: np.ndarray, feats):
    """The template averaged over its symmetry rotations (about the reference point).

    One taught frame carries its own noise, belt texture and pixel phase, and every match
    inherits them as a fixed bias; averaging the n rotations of a symmetric object keeps the
    object and divides those by about sqrt(n).
    """
    from dataclasses import replace

    n = feats.symmetry
    ref = feats.reference_px
    acc = np.zeros(image.shape, np.float64)
    support = feats.support > 0
    inside = np.ones(image.shape, bool)
    h, w = image.shape
    for k in range(n):
        a = 360.0 * k / n
        acc += rotate_about(image.astype(np.float32), ref, a, interp=cv2.INTER_CUBIC)
        ok = rotate_about(np.ones((h, w), np.float32), ref, a, interp=cv2.INTER_LINEAR) > 0.999
        inside &= ok
        support &= rotate_about((feats.support > 0).astype(np.uint8), ref, a, interp=cv2.INTER_NEAREST) > 0
    support &= inside
    if np.count_nonzero(support) < 0.8 * np.count_nonzero(feats.support):
        return image, feats  # the rotations leave the template: keep it as it is
    return (acc / n).astype(np.float32), replace(feats, support=support.astype(np.uint8) * 255)


@dataclass
class Detection:
    """One located object. Pixels are in the camera image; metres and degrees in the calibrated
    plane's grid frame (None without a calibration, where the angle is in the image)."""

    found: bool
    u_px: float | None
    v_px: float | None
    x_m: float | None
    y_m: float | None
    angle_deg: float | None  # mod the template's symmetry period, in [0, period)
    score: float  # eq 52 at the refined pose (best candidate's, also when not found)
    mode: str = "full"  # "full" search or "track" (near a prediction)
    t_s: float | None = None  # the frame's capture time
    period_deg: float = 360.0
    quality: str = "ok"  # "ok", "weak" (score below min_score), "ambiguous", "implausible", "uncertain"
    reason: str = ""  # why it was not found (empty when found)
    second_score: float | None = None  # eq 52 of the best distinct other match (full search)
    scale: float | None = None  # the template scale that fits best (1: as the calibration predicts)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Prediction:
    """Where an object is expected: metres on the plane (calibrated) or pixels, and an angle."""

    x_m: float | None = None
    y_m: float | None = None
    angle_deg: float | None = None
    u_px: float | None = None
    v_px: float | None = None
    t_s: float | None = None


@dataclass
class _Candidate:
    x: float  # level-0 matching coordinates of the reference point
    y: float
    angle: float  # rad
    score: float
    window: tuple | None = field(default=None, repr=False)  # level-0 (image, valid, origin) it was refined in
    alt_angle: float | None = None  # a second angle the coarse sweep found at this place (rad)
    local: tuple | None = field(default=None, repr=False)  # (x, y) in the window, as refined


class Matcher:
    """Locates a template in frames.

    ``calibration`` (a ``tpmgen.vision.calibration.Calibration``) makes the matcher work on
    the plane ``height_m`` above the working plane and report metres; without it, pixels.
    """

    def __init__(self, template: Template, calibration=None, *, height_m: float = 0.0, min_score: float = 0.8,
                 track_radius_px: float = 24.0, track_angle_deg: float = 6.0, max_candidates: int = 3,
                 fallback: bool = True, image_size: tuple[int, int] | None = None, resolution_m: float | None = None,
                 symmetrize: bool = True, edge_refine: bool = True):
        if not 0.0 < min_score < 1.0:
            raise VisionInputError(f"min_score must be between 0 and 1, got {min_score}")
        self.template = template
        self.calibration = calibration
        if calibration is not None:
            self.space = PlaneSpace(calibration.camera, height_m, resolution_m)
        else:
            size = image_size or template.source_size
            self.space = ImageSpace(*(size or (0, 0)))
        self.min_score = float(min_score)
        self.track_radius_px = float(track_radius_px)
        self.track_angle_rad = math.radians(track_angle_deg)
        self.max_candidates = int(max_candidates)
        self.fallback = bool(fallback)

        image, feats = self.space.prepare_template(template)
        taught_image, taught_feats = image, feats
        if symmetrize and feats.kind == "object" and feats.symmetry > 1:
            image, feats = symmetrized(image, feats)
        self.features = feats
        # straight outline edges refine the angle (None: not an object with straight edges)
        self.edges = None
        if edge_refine and feats.uniform:
            self.edges = self._edge_model(image, feats, taught_image, taught_feats)
        self.period = 2 * math.pi / feats.symmetry
        self.radius = feats.radius_px
        top = 0
        # an object of the background's grey stands out by its texture alone, which the coarse
        # levels average away: its sweep stays at a level that keeps the texture
        max_levels = MAX_LEVELS if feats.kind != "object" or feats.polarity != 0 else TEXTURE_MAX_LEVEL
        while top < max_levels and self.radius / (1 << (top + 1)) >= MIN_TOP_RADIUS_PX:
            top += 1
        self.top = top
        ref = feats.reference_px
        support = feats.support
        self.levels = []
        img_l, sup_l = image.astype(np.float32), (support > 0).astype(np.float32)
        for lv in range(top + 1):
            if lv:
                img_l, sup_l = cv2.pyrDown(img_l), cv2.pyrDown(sup_l)
            ref_l = (level_coord(ref[0], lv), level_coord(ref[1], lv))
            self.levels.append(AlignLevel.build(img_l, sup_l > 0.75, ref_l))
        self._build_rotations(image, feats)

    @staticmethod
    def _edge_model(image, feats, taught_image, taught_feats):
        """The outline's edges for the angle. A plain face: those of the (symmetrized) template,
        the averaging lessens the taught frame's noise. A face with a highlight: those of the
        taught template, fitted with a face level that may vary along and across them, an edge
        along which the light changes (the highlight's) left out, the rest made exactly one
        symmetry period apart; averaging the rotations would spread the highlight onto every edge."""
        if not taught_feats.highlight:
            return EdgeModel.from_template(image, feats, drop_unevenly_lit=False)
        taught = EdgeModel.from_template(taught_image, taught_feats, face_shading=True)
        if taught is None:
            return EdgeModel.from_template(image, feats, drop_unevenly_lit=False)
        return taught.symmetric(2 * math.pi / feats.symmetry) if feats.symmetry > 1 else taught

    def _build_rotations(self, image: np.ndarray, feats) -> None:
        """Rotated templates at the top level over one symmetry period."""
        r_top = self.radius / (1 << self.top)
        step = min(math.radians(10.0), 1.0 / max(r_top, 1.0))
        n = max(1, int(math.ceil(self.period / step)))
        self.angles = np.arange(n) * (self.period / n)
        half = int(math.ceil(self.radius)) + 2
        size = (2 * half + 1, 2 * half + 1)
        support = (feats.support > 0).astype(np.float32)
        sup_vals = image[feats.support > 0]
        fill = float(np.median(sup_vals))
        band_out = None if feats.coverage is None else (feats.support > 0) & (feats.coverage < 0.05)
        if feats.kind == "object" and band_out is not None and np.any(band_out):
            # background level: the support's band outside the object
            fill = float(np.median(image[band_out]))
        elif feats.kind == "object":
            band = cv2.dilate(feats.support, np.ones((3, 3), np.uint8)) > 0
            outline = band & ~(cv2.erode(feats.support, np.ones((7, 7), np.uint8)) > 0)
            vals = image[outline]
            # background level: the outline pixels on the background's side of the threshold
            fill = float(np.median(vals[vals < np.median(vals)] if feats.polarity > 0 else vals[vals > np.median(vals)]))
        self.rotated = []
        for a in self.angles:
            rot = rotate_about(image, feats.reference_px, math.degrees(a), size, (half, half))
            msk = rotate_about(support, feats.reference_px, math.degrees(a), size, (half, half))
            rot = rot * msk + fill * (1.0 - msk)
            rot_l = pyr_down(rot.astype(np.float32), self.top)
            c = level_coord(half, self.top)
            self.rotated.append((rot_l, c))
        # the full search's sweep: the rotations' spectra are kept, the frame is transformed once
        self.sweep = SpectralSweep([r for r, _ in self.rotated])
        if self.space.width > 0 and self.space.height > 0 and not feats.ragged:  # locate does not sweep a ragged one
            f = 1 << self.top
            shape = (-(-self.space.height // f), -(-self.space.width // f))
            if shape[0] >= self.sweep.th and shape[1] >= self.sweep.tw:
                self.sweep.prepare(shape)

    # -- public API -----------------------------------------------------------------------
    def locate(self, frame, predicted=None) -> Detection:
        """The best match in ``frame`` (BGR/grey array or a Frame); near ``predicted`` if given."""
        gray, t_s = self._gray(frame)
        if predicted is not None:
            guess = self._guess(predicted)
            cand = self._track(gray, guess)
            if cand is not None and cand.score >= self.min_score:
                return self._checked(self._edge_refined(cand, gray), "track", t_s, gray)
            if not self.fallback:
                return self._detection(cand, "track", t_s, found=False)
        if self.features.ragged:
            # every match would be refused: decided by the template, so the (slow: level 1 for a
            # texture-only object) sweep is not run
            det = self._detection(None, "full", t_s)
            det.quality, det.reason = "uncertain", self._ragged_reason() + "; refused without a search"
            return det
        cands = self._refined_candidates(gray, self.max_candidates, polish_all=False)
        best = max(cands, key=lambda c: c.score) if cands else None
        second = self._second(best, cands)
        return self._checked(self._edge_refined(best, gray), "full", t_s, gray, second)

    def locate_all(self, frame, max_count: int = 10) -> list[Detection]:
        """Every match scoring at least ``min_score``, best first (distinct objects); each refused
        as ``uncertain`` (found False) if the template's outline is ragged."""
        gray, t_s = self._gray(frame)
        cands = sorted(self._refined_candidates(gray, 2 * max_count), key=lambda c: -c.score)
        kept: list[_Candidate] = []
        for c in cands:
            if c.score < self.min_score:
                break
            if all(math.hypot(c.x - k.x, c.y - k.y) > self.radius for k in kept):
                kept.append(c)
            if len(kept) == max_count:
                break
        dets = [self._detection(self._edge_refined(c, gray), "full", t_s) for c in kept]
        if self.features.ragged:  # where each one is, but none is a confident position
            for det in dets:
                det.found, det.quality, det.reason = False, "uncertain", self._ragged_reason()
        return dets

    # -- confidence -----------------------------------------------------------------------
    def _distinct(self, a: _Candidate, b: _Candidate) -> bool:
        d_ang = abs((b.angle - a.angle + self.period / 2) % self.period - self.period / 2)
        return (math.hypot(a.x - b.x, a.y - b.y) > DISTINCT_FRACTION * self.radius
                or d_ang > math.radians(DISTINCT_ANGLE_DEG))

    def _second(self, best: _Candidate | None, cands: list) -> _Candidate | None:
        """The best refined candidate distinct from ``best`` (another place or angle)."""
        if best is None:
            return None
        others = [c for c in cands if c is not best and self._distinct(best, c)]
        return max(others, key=lambda c: c.score) if others else None

    def scale_fit(self, cand: _Candidate) -> float | None:
        """The template scale that fits the match best: eq 52 over (an even subset of) the support
        at scales 1 + k SCALE_PROBE about the reference point, k = -1, 0, 1 and on towards the
        best, and the peak of the parabola through the best and its neighbours. On the
        calibrated plane it should be 1; None if not measurable."""
        if cand is None or cand.window is None:
            return None
        win, valid, (x0, y0) = cand.window
        lv = self.levels[0]
        if getattr(self, "_scale_points", None) is None:  # an even subset of the support, for speed
            m = lv.score_rel.shape[0]
            idx = np.unique(np.linspace(0, m - 1, min(m, SCALE_POINTS)).astype(int))
            self._scale_points = (lv.score_rel[idx], lv.score_values[idx])
        rel, tv = self._scale_points
        c, s = math.cos(cand.angle), math.sin(cand.angle)
        rx, ry = c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]
        cache = {}

        def score(k: int):  # eq 52 at scale 1 + k SCALE_PROBE
            if k not in cache:
                xs, ys = (cand.x - x0) + (1 + k * SCALE_PROBE) * rx, (cand.y - y0) + (1 + k * SCALE_PROBE) * ry
                vals = _sample(win, xs, ys, cv2.INTER_LINEAR)
                ok = _sample(valid, xs, ys, cv2.INTER_NEAREST) > 0.5
                if np.count_nonzero(ok) < 0.8 * ok.size:
                    cache[k] = None
                else:
                    a, b = vals[ok] - vals[ok].mean(), tv[ok] - tv[ok].mean()
                    den = math.sqrt(float(a @ a) * float(b @ b))
                    cache[k] = float(a @ b) / den if den > 0 else 0.0
            return cache[k]

        k = 0
        for _ in range(4):  # climb to the best probe (rarely more than one step from 1)
            lo, mid, hi = score(k - 1), score(k), score(k + 1)
            if lo is None or mid is None or hi is None:
                return None
            if mid >= lo and mid >= hi:
                curv = lo - 2.0 * mid + hi
                return 1.0 + SCALE_PROBE * (k + (0.5 * (lo - hi) / curv if curv < 0 else 0.0))
            k += 1 if hi > lo else -1
        return 1.0 + SCALE_PROBE * k  # at least this far off

    def _ragged_reason(self) -> str:
        return (f"uncertain: the template's outline is ragged (a mean gap of "
                f"{self.features.outline_gap_px:.1f} px to its convex hull, where the object looks like "
                f"the background), so its reference point is not known to 0.2 mm; teach it with an ROI "
                f"on a distinct feature (--kind patch), or on a background it stands out from")

    def _checked(self, cand, mode, t_s, gray, second: _Candidate | None = None) -> Detection:
        """The detection of ``cand``, refused (found False, with a quality and a reason) if the
        score is weak, a distinct second match scores nearly as well, or its scale does not fit
        the calibration."""
        det = self._detection(cand, mode, t_s)
        if cand is None:
            det.quality, det.reason = "weak", "no candidate match in the frame"
            return det
        if second is not None:
            det.second_score = float(second.score)
        if cand.score < self.min_score:
            det.quality, det.reason = "weak", f"best score {cand.score:.4f} is below {self.min_score}"
            return det
        if self.features.ragged:
            det.found, det.quality, det.reason = False, "uncertain", self._ragged_reason()
            return det
        if second is not None and second.score >= self.min_score and second.score >= cand.score - AMBIGUITY_MARGIN:
            u2, v2 = self.space.to_pixel(second.x, second.y)
            det.found, det.quality = False, "ambiguous"
            det.reason = (f"ambiguous: a second match at image ({float(u2):.1f}, {float(v2):.1f}) px, angle "
                          f"{math.degrees(second.angle) % det.period_deg:.2f} deg scores {second.score:.4f}, within "
                          f"{AMBIGUITY_MARGIN} of the best {cand.score:.4f}")
            return det
        if self.space.calibrated:
            scale = self.scale_fit(cand)
            det.scale = scale
            if scale is not None and abs(scale - 1.0) > SCALE_TOLERANCE:
                det.found, det.quality = False, "implausible"
                det.reason = (f"implausible: the object appears {100 * abs(scale - 1):.1f} % "
                              f"{'larger' if scale > 1 else 'smaller'} than the template on the calibrated plane "
                              f"(tolerance {100 * SCALE_TOLERANCE:g} %): another object, or a wrong object height")
        return det

    # -- internals ------------------------------------------------------------------------
    def _gray(self, frame):
        t_s = getattr(frame, "timestamp_s", None)
        image = getattr(frame, "image", frame)
        if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or min(image.shape[:2]) < 8:
            raise VisionInputError("frame must be an image array (HxW grey or HxWx3 BGR) or a Frame")
        gray = LazyGray(image)  # a tracking search converts only the window it reads
        self.space.check_frame(gray)
        th, tw = self.template.image.shape
        if isinstance(self.space, ImageSpace) and (gray.shape[0] < th or gray.shape[1] < tw):
            raise VisionInputError(f"frame {gray.shape[1]}x{gray.shape[0]} is smaller than the template {tw}x{th}")
        return gray, t_s

    def _guess(self, predicted) -> tuple[float, float, float | None]:
        ang = getattr(predicted, "angle_deg", None)
        xm, ym = getattr(predicted, "x_m", None), getattr(predicted, "y_m", None)
        if xm is not None and ym is not None and self.space.calibrated:
            x, y = self.space.from_world(xm, ym)
        else:
            u, v = getattr(predicted, "u_px", None), getattr(predicted, "v_px", None)
            if u is None or v is None:
                raise VisionInputError("a prediction needs x_m, y_m (calibrated matcher) or u_px, v_px")
            x, y = self.space.from_pixel(u, v)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise VisionInputError("predicted position is not finite")
        return x, y, (None if ang is None else math.radians(ang))

    def _coarse_peaks(self, image_l: np.ndarray, angle_idx, count: int, origin=(0.0, 0.0),
                      alternatives: bool = False, spectral: bool = False) -> list[_Candidate]:
        """The best ``count`` peaks over position (each at its best angle). ``alternatives``: a
        peak whose angle profile has a second maximum, distinct and within COARSE_MARGIN of
        its best, is followed by a candidate at the same place with that angle. ``spectral``:
        the score maps by ``SpectralSweep`` (a whole frame), else by ``cv2.matchTemplate`` (a
        small tracking window, where that is cheaper)."""
        # every rotated template has one size: the score maps are written into one stack, and the
        # best angle per position is one reduction over it (the first of equal scores; a NaN
        # counts only in the first map)
        th, tw = self.rotated[0][0].shape
        if th > image_l.shape[0] or tw > image_l.shape[1]:
            return []
        ks = np.fromiter(angle_idx, int)
        if len(ks) == 0:
            return []
        stack = np.empty((len(ks), image_l.shape[0] - th + 1, image_l.shape[1] - tw + 1), np.float32)
        if spectral:
            self.sweep.scores(image_l, ks, stack)
        else:
            for i, k in enumerate(ks):
                res = cv2.matchTemplate(image_l, self.rotated[k][0], cv2.TM_CCOEFF_NORMED, stack[i])
                if not np.shares_memory(res, stack):  # OpenCV chose its own buffer
                    stack[i] = res
        best = stack.max(axis=0)
        if np.isnan(best).any():
            clean = np.where(np.isnan(stack), -np.inf, stack)
            at = clean.argmax(axis=0)
            best = clean.max(axis=0)
            first_nan = np.isnan(stack[0])
            best[first_nan] = np.nan
            at[first_nan] = 0
        else:  # argmax over the first axis is strided: the last k equal to the best, from the top
            at = np.zeros(best.shape, np.intp)
            for i in range(len(stack) - 1, -1, -1):
                at[stack[i] == best] = i
        best_idx = ks[at]
        if alternatives:  # the angle profile wants the maps in angle order
            order_k = np.argsort(ks, kind="stable")
            ks_sorted, stack_sorted = ks[order_k], stack[order_k] if np.any(np.diff(order_k) != 1) else stack
        best = np.nan_to_num(best, nan=-1.0)
        r = max(1, int(self.radius / (1 << self.top)))
        peaks = (best >= cv2.dilate(best, np.ones((2 * r + 1, 2 * r + 1), np.uint8))) & (best > 0.2)
        ys, xs = np.nonzero(peaks)
        order = np.argsort(-best[ys, xs])[:count]
        out = []
        for i in order:
            y, x = int(ys[i]), int(xs[i])
            _, c = self.rotated[best_idx[y, x]]
            # parabolic sub-pixel peak, for a better start
            dx = dy = 0.0
            if 0 < x < best.shape[1] - 1:
                a, b0, cc = best[y, x - 1], best[y, x], best[y, x + 1]
                den = a - 2 * b0 + cc
                dx = 0.5 * (a - cc) / den if den < 0 else 0.0
            if 0 < y < best.shape[0] - 1:
                a, b0, cc = best[y - 1, x], best[y, x], best[y + 1, x]
                den = a - 2 * b0 + cc
                dy = 0.5 * (a - cc) / den if den < 0 else 0.0
            xl, yl = x + c + dx + origin[0], y + c + dy + origin[1]
            out.append(_Candidate(level0_coord(xl, self.top), level0_coord(yl, self.top),
                                  float(self.angles[best_idx[y, x]]), float(best[y, x])))
            if alternatives and len(ks) >= 4:
                alt = self._alternative_angle(ks_sorted, stack_sorted, y, x, int(best_idx[y, x]), float(best[y, x]))
                if alt is not None:
                    out.append(_Candidate(out[-1].x, out[-1].y, float(self.angles[alt[0]]), alt[1]))
        return out

    def _alternative_angle(self, ks, stack: np.ndarray, y: int, x: int, k_best: int, s_best: float):
        """(angle index, score) of the best other local maximum of the angle profile at (x, y),
        if it is at least DISTINCT_ANGLE_DEG from the best and within COARSE_MARGIN of it.
        ``stack`` holds the score maps of the angle indices ``ks`` (ascending)."""
        ks = [int(k) for k in ks]
        y0, y1, x0, x1 = max(y - 1, 0), y + 2, max(x - 1, 0), x + 2
        prof = stack[:, y0:y1, x0:x1].max(axis=(1, 2)).astype(np.float64)
        n = len(ks)
        step = self.period / len(self.angles)
        far = max(2, int(math.ceil(math.radians(DISTINCT_ANGLE_DEG) / step)))
        ib = ks.index(k_best)
        best = None
        for i in range(n):
            dist = min((i - ib) % n, (ib - i) % n)
            if dist < far or prof[i] < prof[(i - 1) % n] or prof[i] < prof[(i + 1) % n]:
                continue
            if prof[i] >= s_best - COARSE_MARGIN and (best is None or prof[i] > best[1]):
                best = (ks[i], float(prof[i]))
        return best

    def _refine(self, gray: np.ndarray, cand: _Candidate, window=None, start_level: int | None = None,
                polish: bool = True) -> _Candidate:
        """Aligns ``cand`` level by level from ``start_level`` (default: the top) to full resolution.
        ``window`` = (image, valid, (x0, y0)) is an already resampled region to take it from.
        ``polish``: the robust polish too (``_polished``), where the template wants it."""
        start_level = self.top if start_level is None else start_level
        margin = 3 * (1 << start_level) + 4
        half = int(math.ceil(self.radius)) + margin
        size = 2 * half + 1
        x0, y0 = int(round(cand.x)) - half, int(round(cand.y)) - half
        if window is not None:
            wimg, wvalid, (wx0, wy0) = window
            inside = (x0 >= wx0 and y0 >= wy0 and x0 + size <= wx0 + wimg.shape[1]
                      and y0 + size <= wy0 + wimg.shape[0])
            window = (wimg, wvalid, (wx0, wy0)) if inside else None
        if window is None:
            win, valid = self.space.window(gray, x0, y0, size, size)
        else:
            win = wimg[y0 - wy0 : y0 - wy0 + size, x0 - wx0 : x0 - wx0 + size]
            valid = wvalid[y0 - wy0 : y0 - wy0 + size, x0 - wx0 : x0 - wx0 + size]
        wins, valids = [win], [valid]
        for _ in range(start_level):
            wins.append(cv2.pyrDown(wins[-1]))
            valids.append((cv2.pyrDown(valids[-1]) > 0.999).astype(np.float32))
        angle = cand.angle
        px, py = cand.x - x0, cand.y - y0
        res = None
        for lv in range(start_level, -1, -1):
            xl, yl = level_coord(px, lv), level_coord(py, lv)
            valid_l = None if bool(np.all(valids[lv] > 0)) else valids[lv]
            res = align(self.levels[lv], smooth(wins[lv]), valid_l, angle, xl, yl,
                        max_iter=20 if lv == 0 else 12, image_raw=wins[lv] if lv == 0 else None)
            if res.inside < 0.5 or not math.isfinite(res.x):
                return _Candidate(cand.x, cand.y, cand.angle, 0.0)
            if lv > 0 and res.score < ABANDON_SCORE:  # not the object: stop refining
                return _Candidate(x0 + level0_coord(res.x, lv), y0 + level0_coord(res.y, lv), res.angle_rad,
                                  res.score)
            angle = res.angle_rad
            px, py = level0_coord(res.x, lv), level0_coord(res.y, lv)
        out = _Candidate(x0 + px, y0 + py, angle, res.score)
        out.window = (wins[0], valids[0], (x0, y0))
        out.local = (px, py)
        return self._polished(out) if polish else out

    def _polished(self, cand: _Candidate) -> _Candidate:
        """``cand`` (refined at full resolution) after the robust polish, for a face that is not
        plain (a print, a texture, a patch): eq 52 gives the angle, and pixels the template does
        not explain (the belt in a patch, stripes, parts like the belt) stop pulling it."""
        if self.features.uniform or cand.window is None or cand.local is None or cand.score < ABANDON_SCORE:
            return cand
        win, valid, (x0, y0) = cand.window
        px, py = cand.local
        valid0 = None if bool(np.all(valid > 0)) else valid
        sm0 = smooth(win)
        angle, px, py = robust_align(self.levels[0], sm0, valid0, cand.angle, px, py)
        res = align(self.levels[0], sm0, valid0, angle, px, py, max_iter=0, image_raw=win)
        return _Candidate(x0 + px, y0 + py, angle, res.score, cand.window, cand.alt_angle)

    def _polished_near_best(self, cands: list) -> list:
        """The candidates, those within POLISH_MARGIN of the best score polished (all of them if
        the polish lowered a score by more than POLISH_MARGIN - AMBIGUITY_MARGIN - 0.01). The
        order is kept."""
        if not cands:
            return cands
        top = max(c.score for c in cands)
        near = [c.score >= top - POLISH_MARGIN for c in cands]
        out = [self._polished(c) if n else c for c, n in zip(cands, near)]
        guard = POLISH_MARGIN - AMBIGUITY_MARGIN - 0.01
        if any(n and c.score - o.score > guard for c, o, n in zip(cands, out, near)):
            out = [o if n else self._polished(c) for c, o, n in zip(cands, out, near)]
        return out

    def _edge_refined(self, cand: _Candidate | None, gray) -> _Candidate | None:
        """The candidate with its angle refined from the outline's straight edges (if any). The
        edge band's pixels are resampled from ``gray`` with Lanczos (``PlaneSpace.sampler``)."""
        if cand is None or self.edges is None or cand.window is None or cand.score < ABANDON_SCORE:
            return cand
        win, valid, (x0, y0) = cand.window
        corr = self.edges.angle_correction(win, cand.angle, cand.x - x0, cand.y - y0,
                                           None if bool(np.all(valid > 0)) else valid,
                                           sampler=self.space.sampler(gray, x0, y0))
        if corr is None:
            return cand
        return _Candidate(cand.x, cand.y, cand.angle + corr, cand.score, cand.window)

    def _refined_candidates(self, gray: np.ndarray, count: int, polish_all: bool = True) -> list[_Candidate]:
        """The coarse sweep's peaks refined to full resolution. ``polish_all`` False: only those
        near the best get the robust polish (``_polished_near_best``; locate, which reports the
        best alone)."""
        image_l = self.space.coarse(gray, self.top)
        peaks = self._coarse_peaks(image_l, range(len(self.angles)), count, alternatives=True, spectral=True)
        if peaks and count <= self.max_candidates:
            peaks = [p for p in peaks if p.score >= peaks[0].score - COARSE_MARGIN]
        if polish_all:
            return [self._refine(gray, c) for c in peaks]
        return self._polished_near_best([self._refine(gray, c, polish=False) for c in peaks])

    def _track(self, gray: np.ndarray, guess) -> _Candidate | None:
        """Search near a predicted pose: align straight from it, else sweep a window around it."""
        x, y, ang = guess
        if ang is not None:
            # a good prediction is inside the basin of the mid pyramid levels: no sweep needed
            cand = self._refine(gray, _Candidate(x, y, ang, 0.0), start_level=min(self.top, 2))
            if cand.score >= self.min_score and math.hypot(cand.x - x, cand.y - y) <= self.track_radius_px:
                return cand
        f = 1 << self.top
        half = int(math.ceil(self.radius + self.track_radius_px)) + 3 * f + 4
        x0, y0 = int(round(x)) - half, int(round(y)) - half
        win, valid = self.space.window(gray, x0, y0, 2 * half + 1, 2 * half + 1)
        window = (win, valid, (x0, y0))
        if ang is not None:
            d = (self.angles - ang + self.period / 2) % self.period - self.period / 2
            idx = [k for k in np.argsort(np.abs(d)) if abs(d[k]) <= self.track_angle_rad] or [int(np.argmin(np.abs(d)))]
        else:
            idx = range(len(self.angles))
        peaks = self._coarse_peaks(pyr_down(win, self.top), idx, 1)
        if not peaks:
            return None
        p = peaks[0]
        return self._refine(gray, _Candidate(x0 + p.x, y0 + p.y, p.angle, p.score), window)

    def _detection(self, cand: _Candidate | None, mode: str, t_s, found: bool | None = None) -> Detection:
        period_deg = 360.0 / self.features.symmetry
        if cand is None:
            return Detection(False, None, None, None, None, None, 0.0, mode, t_s, period_deg)
        ok = cand.score >= self.min_score if found is None else found
        u, v = self.space.to_pixel(cand.x, cand.y)
        xm, ym = self.space.to_world(cand.x, cand.y)
        angle = math.degrees(cand.angle) % period_deg
        if angle >= period_deg - 1e-9:
            angle = 0.0
        det = Detection(bool(ok), float(u), float(v), xm, ym, angle, float(cand.score), mode, t_s, period_deg)
        if not ok:
            det.quality = "weak"
            det.reason = f"best score {cand.score:.4f} is below {self.min_score}"
        return det
