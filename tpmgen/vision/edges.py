"""Angle refinement from an object's straight outline edges (top face).

After the eq 52 alignment, the angle of an object with straight edges is refined from those
edges alone. Each edge of the template's outline is fitted, in the matching view, by a
blurred step on the pixel grid (no interpolation of the image):

    I(s, d) = A(s) S(delta / sigma) + B(s) (1 - S(delta / sigma)),   S(x) = erfc(x / sqrt 2) / 2

where ``s`` runs along the edge, ``d`` across it (outward), ``delta`` is the distance to the
fitted line d = e + m s, and A, B (inside and outside level) vary linearly along the edge
(light gradient). Pixels are weighted by the inverse of their class's residual variance, so
the textured belt on the outside counts less than the uniform face. Only pixels within a few
pixels of the step on the outside are used: a prism's side wall, seen off the nadir, lies
beyond the top face's edge on the side away from the nadir and does not move that step.

Each edge k yields a rotation m_k (its slope relative to the template's edge, mapped by the
current pose) and a variance; the angle correction is their inverse-variance mean. The same
fit, on the template itself and with the band centred on each edge as it is in a frame,
defines the template's edges: placed on the template at zero rotation they measure none, so
a common bias of the step model cancels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

MIN_EDGE_PX = 20.0  # shorter outline segments carry little angle information
TRIM = 0.015  # fraction of an edge left out at each end (the corners)
OUT_PX = 2.5  # pixels used outside the step (the side wall's far edge lies further out)
IN_PX = 5.0  # and inside it (the uniform face)
LOCATE_BAND_PX = (5.0, 3.0)  # inside, outside: the template's first fit, from the pixel polygon
ITERATIONS = 4  # from the eq 52 pose the step fit converges in a few iterations
TEMPLATE_ITERATIONS = 12  # the template starts from a pixel polygon
MAX_BEND_RAD = math.radians(1.0)  # direction change between an edge's halves: not straight
MAX_HALF_CONTRAST_CHANGE = 0.1  # an edge whose halves' contrasts differ more is not evenly lit
MAX_CORRECTION_RAD = math.radians(0.5)  # a larger change means the fit went wrong: keep eq 52's


@dataclass
class EdgeFit:
    e: float  # offset of the fitted line from the expected one along the outward normal (px)
    m: float  # its slope along the edge (tan of the rotation)
    var_m: float
    sigma: float  # fitted blur (px)
    rms: float  # weighted residual rms (grey levels)
    contrast: float  # inside minus outside level at the edge's middle
    n: int


def _sf(x: np.ndarray):
    """S(x) = erfc(x / sqrt 2) / 2 (the normal survival function) and exp(-x^2 / 2), which is also
    the density up to 1/sqrt(2 pi): erfc by Abramowitz-Stegun 7.1.26 (|error| < 1.5e-7), so that
    there is no scipy at run time and the exponential is computed once for both."""
    ex = np.exp(-0.5 * x * x)
    t = 1.0 / (1.0 + (0.3275911 / math.sqrt(2.0)) * np.abs(x))
    half = ex * t * (0.127414796 + t * (-0.142248368 + t * (0.7107068705 + t * (-0.7265760135 + t * 0.5307027145))))
    return np.where(x >= 0, half, 1.0 - half), ex


def _band_pixels(image: np.ndarray, segments, valid, in_px: float, out_px: float, sampler=None):
    """The pixels near each edge segment (centre, tangent, outward normal, length): those with
    |s| <= half (the segment less TRIM at each end) and -in_px <= d <= out_px, where s runs
    along the segment and d along its outward normal. Returns the segment index, s, d and the
    image value of each pixel (grouped by segment, rows in order), and each segment's half
    length. All segments at once: the band is walked row by row, each row's x range being the
    intersection of the two slabs widened by a pixel, and every candidate is then tested
    exactly, so hardly a pixel off the band is visited. ``sampler(xs, ys)``, if given, supplies
    the values at those pixels instead of ``image`` (whose shape still bounds the band)."""
    h, w = image.shape
    k = len(segments)
    p = np.array([seg[0] for seg in segments], float).reshape(k, 2)
    t = np.array([seg[1] for seg in segments], float).reshape(k, 2)
    n = np.array([seg[2] for seg in segments], float).reshape(k, 2)
    half = 0.5 * np.array([seg[3] for seg in segments], float) * (1.0 - 2.0 * TRIM)
    cy = np.stack([p[:, 1] + a * half * t[:, 1] + b * n[:, 1] for a in (-1.0, 1.0) for b in (-in_px, out_px)], axis=1)
    y_lo = np.maximum(np.floor(cy.min(axis=1)).astype(np.int64) - 1, 0)
    y_hi = np.minimum(np.ceil(cy.max(axis=1)).astype(np.int64) + 1, h - 1)
    rows = np.where(y_hi - y_lo >= 2, y_hi - y_lo + 1, 0)
    seg_r = np.repeat(np.arange(k), rows)
    ys = np.arange(int(rows.sum())) - np.repeat(np.cumsum(rows) - rows - y_lo, rows)
    ry = ys - p[seg_r, 1]
    lo = np.zeros(len(ys))
    hi = np.full(len(ys), w - 1.0)
    for axis, b_lo, b_hi in ((t, -half[seg_r], half[seg_r]), (n, -in_px, out_px)):
        # b_lo <= rx a0 + ry a1 <= b_hi, for a pixel at x = p0 + rx
        a0, a1 = axis[seg_r, 0], axis[seg_r, 1]
        slanted = np.abs(a0) > 1e-9
        a0s = np.where(slanted, a0, 1.0)
        x1 = p[seg_r, 0] + (b_lo - ry * a1) / a0s
        x2 = p[seg_r, 0] + (b_hi - ry * a1) / a0s
        lo = np.where(slanted, np.maximum(lo, np.minimum(x1, x2) - 1.0), lo)
        off = (ry * a1 < b_lo - 1.0) | (ry * a1 > b_hi + 1.0)  # a slab parallel to x: whole rows in or out
        hi = np.where(slanted, np.minimum(hi, np.maximum(x1, x2) + 1.0), np.where(off, -1.0, hi))
    x_lo = np.maximum(np.ceil(lo), 0).astype(np.int64)
    counts = np.maximum(np.minimum(np.floor(hi), w - 1).astype(np.int64) - x_lo + 1, 0)
    xx = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts - x_lo, counts)
    yy = np.repeat(ys, counts)
    seg = np.repeat(seg_r, counts)
    rx, ry = xx - p[seg, 0], yy - p[seg, 1]
    s = rx * t[seg, 0] + ry * t[seg, 1]
    d = rx * n[seg, 0] + ry * n[seg, 1]
    sel = (np.abs(s) <= half[seg]) & (d <= out_px) & (d >= -in_px)
    if valid is not None:
        sel &= valid[yy, xx] > 0
    xs, ys = xx[sel], yy[sel]
    values = (image[ys, xs] if sampler is None else sampler(xs, ys)).astype(np.float64)
    return seg[sel], s[sel], d[sel], values, half


def fit_edges(image: np.ndarray, segments, valid: np.ndarray | None = None, sigma0: float = 1.2,
              iterations: int = ITERATIONS, band: tuple[float, float] | None = None, sampler=None,
              face_shading: bool = False) -> list:
    """Fits the blurred step along each segment (centre, tangent, outward normal, length) on the
    pixels of ``image``, all segments at once; an ``EdgeFit`` per segment, None where there are
    too few pixels or the fit fails. ``band`` = (inside, outside) extent of the pixels used
    across the segment (default IN_PX, OUT_PX). ``sampler(xs, ys)`` gives the values at the band's
    pixels when they should not be read from ``image`` (see ``_band_pixels``)."""
    out: list = [None] * len(segments)
    if not segments:
        return out
    in_px, out_px = band if band is not None else (IN_PX, OUT_PX)
    seg, s_all, d_all, v_all, halves = _band_pixels(image, segments, valid, in_px, out_px, sampler)
    counts = np.bincount(seg, minlength=len(segments))
    # an edge mostly outside the image (or the valid pixels) is left out
    idx = [k for k in range(len(segments)) if counts[k] >= 0.5 * (in_px + out_px) * (2 * halves[k])]
    if not idx:
        return out
    kn = len(idx)
    pn = int(counts[idx].max())
    rank = np.full(len(segments), -1)
    rank[idx] = np.arange(kn)
    col = np.arange(len(seg)) - (np.cumsum(counts) - counts)[seg]  # place within its segment
    keep = rank[seg] >= 0
    row, col, s_all, d_all, v_all = rank[seg[keep]], col[keep], s_all[keep], d_all[keep], v_all[keep]
    s = np.zeros((kn, pn))
    d = np.zeros((kn, pn))
    v = np.zeros((kn, pn))
    used = np.zeros((kn, pn))  # padding has zero weight
    s[row, col], d[row, col], v[row, col], used[row, col] = s_all, d_all, v_all, 1.0
    sh = s / halves[idx][:, None]
    n_used = used.sum(1)
    e = np.zeros(kn)
    m = np.zeros(kn)
    sig = np.full(kn, float(sigma0))
    rt2pi = math.sqrt(2.0 * math.pi)
    # Jacobian columns: the photometric basis 1, s (the outside level B(s) = P0 + P1 s) and S f_j
    # (the inside level A = B + sum_j P_{2+j} f_j: f = 1, s; with ``face_shading`` also s^2,
    # d and d s, for a face whose light is not linear along the edge, such as a highlight), then
    # the line's offset e, slope m, and the blur.
    dn = d / max(in_px, 1.0)
    face = [np.ones_like(sh), sh] + ([sh * sh, dn, dn * sh] if face_shading else [])
    npho = 2 + len(face)
    ie, im, isg = npho, npho + 1, npho + 2
    jac = np.empty((kn, npho + 3, pn))
    jac[:, 0] = used
    jac[:, 1] = sh * used

    def solve(a, b):
        reg = a + 1e-9 * np.einsum("kii->ki", a)[:, :, None] * np.eye(a.shape[1])
        return np.linalg.solve(reg, b[..., None])[..., 0]

    def step_fn(e, m, sig):
        c = 1.0 / np.sqrt(1.0 + m * m)
        x = (d - e[:, None] - m[:, None] * s) * (c / sig)[:, None]
        S, ex = _sf(x)
        return c, x, S, ex

    def amplitude(ph):
        return sum(ph[:, 2 + j : 3 + j] * f for j, f in enumerate(face))

    c, x, S, _ = step_fn(e, m, sig)
    for j, f in enumerate(face):
        jac[:, 2 + j] = S * f * used
    bp = jac[:, :npho]
    ph = solve(np.matmul(bp, bp.transpose(0, 2, 1)), np.matmul(bp, v[..., None])[..., 0])
    wts = used
    ok = np.ones(kn, bool)
    jtj = None
    try:
        for it in range(iterations):
            c, x, S, ex = step_fn(e, m, sig)
            amp = amplitude(ph)
            r = (v - (ph[:, :1] + ph[:, 1:2] * sh + S * amp)) * used
            if it == 2:
                # heteroscedastic weights: texture outside, a uniform face inside. A pixel on the
                # blurred step mixes the two, S of the face and 1 - S of the belt, so the belt's
                # texture adds (1 - S)^2 of its variance to the face's noise
                inside, outside = (x < -1.5) * used, (x > 1.5) * used
                r2 = r * r
                total = r2.sum(1) / n_used + 1e-6
                n_in, n_out = inside.sum(1), outside.sum(1)
                vin = np.where(n_in > 20, (r2 * inside).sum(1) / np.maximum(n_in, 1), total)
                vout = np.where(n_out > 20, (r2 * outside).sum(1) / np.maximum(n_out, 1), total)
                vin, vout = np.maximum(vin, 1e-6)[:, None], np.maximum(vout, 1e-6)[:, None]
                wts = used / (vin + (1.0 - S) ** 2 * np.maximum(vout - vin, 0.0))
                wts *= (n_used / wts.sum(1))[:, None]
            k = amp * ex * (1.0 / rt2pi) / sig[:, None]  # -dI / d delta
            for j, f in enumerate(face):
                jac[:, 2 + j] = S * f
            jac[:, ie] = k * c[:, None]
            jac[:, im] = jac[:, ie] * s
            jac[:, isg] = k * x
            jw = jac * wts[:, None, :]
            jtj = np.matmul(jw, jac.transpose(0, 2, 1))
            step = solve(jtj, np.matmul(jw, r[..., None])[..., 0])
            ph = ph + step[:, :npho]
            e = e + step[:, ie]
            m = m + step[:, im]
            sig = np.clip(sig + step[:, isg], 0.3, 4.0)
            ok &= np.isfinite(e) & np.isfinite(m) & (np.abs(e) <= out_px)
            e, m = np.where(ok, e, 0.0), np.where(ok, m, 0.0)
        c, x, S, _ = step_fn(e, m, sig)
        r = (v - (ph[:, :1] + ph[:, 1:2] * sh + S * amplitude(ph))) * used
        var = (wts * r * r).sum(1) / np.maximum(n_used - (npho + 3), 1)
        cov = np.linalg.inv(jtj) * var[:, None, None]
    except np.linalg.LinAlgError:
        return out
    for i, k in enumerate(idx):
        if ok[i] and cov[i, im, im] > 0:
            out[k] = EdgeFit(float(e[i]), float(m[i]), float(cov[i, im, im]), float(sig[i]), math.sqrt(var[i]),
                             float(ph[i, 2]), int(n_used[i]))
    return out


def outline_segments(image: np.ndarray, support: np.ndarray, polarity: int, reference):
    """Straight segments of the object's outline: (centre, tangent, outward normal, length)."""
    sup = support > 0
    sm = cv2.GaussianBlur(image.astype(np.float32), (0, 0), 1.0)
    vals = sm[sup]
    if vals.size < 50:
        return []
    thr = 0.5 * (float(np.percentile(vals, 5)) + float(np.percentile(vals, 95)))
    blob = ((sm > thr) if polarity >= 0 else (sm < thr)) & sup
    count, labels, stats, _ = cv2.connectedComponentsWithStats(blob.astype(np.uint8), connectivity=8)
    if count < 2:
        return []
    blob = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    poly = cv2.approxPolyDP(max(contours, key=cv2.contourArea), 1.5, True).reshape(-1, 2).astype(float)
    ref = np.asarray(reference, float)
    out = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        length = float(np.hypot(*(b - a)))
        if length < MIN_EDGE_PX:
            continue
        t = (b - a) / length
        nrm = np.array([t[1], -t[0]])
        mid = 0.5 * (a + b)
        if nrm @ (mid - ref) < 0:
            nrm = -nrm
        out.append((mid, t, nrm, length))
    return out


def _centred(segments, fits):
    """Each segment moved onto its fitted line (offset and direction); a segment without a fit is
    moved out by the median offset of the others."""
    offsets = [f.e for f in fits if f is not None]
    shift = float(np.median(offsets)) if offsets else 0.0
    out = []
    for (mid, t, nrm, length), fit in zip(segments, fits):
        e, a = (fit.e, math.atan(fit.m)) if fit is not None else (shift, 0.0)
        t2 = math.cos(a) * t + math.sin(a) * nrm
        n2 = np.array([t2[1], -t2[0]])
        if n2 @ nrm < 0:
            n2 = -n2
        out.append((mid + e * nrm, t2, n2, length))
    return out


@dataclass
class _Edge:
    centre: np.ndarray  # relative to the reference point, template pixels
    tangent: np.ndarray
    normal: np.ndarray
    length: float


class EdgeModel:
    """The straight edges of a template's outline, for angle refinement."""

    def __init__(self, edges: list, face_shading: bool = False):
        self.edges = edges
        self.face_shading = face_shading
        self.unevenly_lit = 0  # outline edges left out because the face's light changes along them

    @classmethod
    def from_template(cls, image: np.ndarray, feats, face_shading: bool = False,
                      drop_unevenly_lit: bool = True) -> "EdgeModel | None":
        """Edges of an object template with at least 3 clean straight edges, else None."""
        if feats.kind != "object" or feats.polarity == 0:
            return None
        ref = np.asarray(feats.reference_px, float)
        img = image.astype(np.float32)
        edges = []
        segments = outline_segments(img, feats.support, feats.polarity, ref)
        # The pixel polygon runs about a pixel inside the edge. A first fit in a wide band finds
        # each edge; the fit that defines it is then made with the band centred on that line, as
        # the frame's fit will be (the template's edge placed by the pose), so that the band
        # reaches as far beyond the edge in both and the step model's bias cancels.
        fits = fit_edges(img, segments, iterations=TEMPLATE_ITERATIONS, band=LOCATE_BAND_PX,
                         face_shading=face_shading)
        for _ in range(2):  # twice: the second centres the band on the line it defines, to ~1e-4 deg
            segments = _centred(segments, fits)
            fits = fit_edges(img, segments, iterations=TEMPLATE_ITERATIONS, face_shading=face_shading)
        # each half on its own: a curved outline's halves point in different directions
        halves = [(mid + sgn * 0.25 * length * t, t, nrm, 0.5 * length) for mid, t, nrm, length in segments
                  for sgn in (-1.0, 1.0)]
        unevenly_lit = 0
        self_ratios = []
        half_fits = fit_edges(img, halves, iterations=TEMPLATE_ITERATIONS, face_shading=face_shading)
        for k, ((mid, t, nrm, length), fit) in enumerate(zip(segments, fits)):
            h1, h2 = half_fits[2 * k], half_fits[2 * k + 1]
            if fit is not None and h1 is not None and h2 is not None:
                self_ratios.append(abs(h1.contrast - h2.contrast) / max(abs(fit.contrast), 1e-9))
            if fit is None or h1 is None or h2 is None or abs(fit.contrast) < max(8.0, 10.0 * fit.rms):
                continue  # not a clean step
            if drop_unevenly_lit and abs(h1.contrast - h2.contrast) > MAX_HALF_CONTRAST_CHANGE * abs(fit.contrast):
                unevenly_lit += 1
                continue  # the face's light changes along it (a highlight, a shadow): its step is skewed
            if abs(math.atan(h1.m) - math.atan(h2.m)) > MAX_BEND_RAD:
                continue  # not straight
            a = math.atan(fit.m)
            t2 = math.cos(a) * t + math.sin(a) * nrm
            n2 = np.array([t2[1], -t2[0]])
            if n2 @ nrm < 0:
                n2 = -n2
            edges.append(_Edge(mid + fit.e * nrm - ref, t2, n2, length))
        if len(edges) < 3:
            return None
        dirs = np.array([math.atan2(e.tangent[1], e.tangent[0]) % math.pi for e in edges])
        if np.ptp(np.sort(dirs)) < math.radians(20.0):
            return None  # all edges nearly parallel: no rotation information beyond one line
        model = cls(edges, face_shading)
        model.unevenly_lit = unevenly_lit
        model.half_contrast_changes = self_ratios
        return model

    def symmetric(self, period_rad: float, tolerance_rad: float = math.radians(0.5)) -> "EdgeModel":
        """The edges with their directions made exactly ``period_rad`` apart (the object's symmetry):
        each edge's direction mod the period is replaced by their mean, which averages the taught
        frame's noise over the edges. Unchanged if the directions do not agree within ``tolerance_rad``."""
        dirs = np.array([math.atan2(e.tangent[1], e.tangent[0]) for e in self.edges])
        phase = np.exp(1j * dirs * (2 * math.pi / period_rad))
        mean = float(np.angle(phase.mean())) * period_rad / (2 * math.pi)
        dev = (dirs - mean + period_rad / 2) % period_rad - period_rad / 2
        if np.max(np.abs(dev)) > tolerance_rad:
            return self
        edges = []
        for e, dv in zip(self.edges, dev):
            c, s = math.cos(-dv), math.sin(-dv)
            rot = np.array([[c, -s], [s, c]])
            edges.append(_Edge(e.centre, rot @ e.tangent, rot @ e.normal, e.length))
        model = EdgeModel(edges, self.face_shading)
        model.unevenly_lit = self.unevenly_lit
        return model

    def angle_correction(self, image: np.ndarray, angle_rad: float, x: float, y: float,
                         valid: np.ndarray | None = None, sampler=None) -> float | None:
        """Rotation (rad) to add to ``angle_rad`` so the template's edges, placed at the pose
        (angle, reference point at x, y in ``image`` pixels), fit the image's edges; None if
        fewer than 2 edges could be fitted or the change is implausibly large. ``sampler(xs, ys)``
        supplies the image's values at its integer pixels (xs, ys) if ``image`` is only an
        approximation of them (the matcher's plane view: see ``PlaneSpace.sampler``)."""
        c, s = math.cos(angle_rad), math.sin(angle_rad)
        rot = np.array([[c, -s], [s, c]])
        pos = np.array([x, y], float)
        ms, ws = [], []
        segments = [(rot @ e.centre + pos, rot @ e.tangent, rot @ e.normal, e.length) for e in self.edges]
        for edge, fit in zip(self.edges, fit_edges(image, segments, valid, sampler=sampler,
                                                         face_shading=self.face_shading)):
            if fit is None:
                continue
            # the line's direction is t + m n: a rotation by atan(m) towards n
            turn = 1.0 if edge.normal @ np.array([-edge.tangent[1], edge.tangent[0]]) > 0 else -1.0
            ms.append(turn * math.atan(fit.m))
            ws.append(1.0 / fit.var_m)
        if len(ms) < 2:
            return None
        ws = np.asarray(ws)
        corr = float(np.dot(ws, ms) / ws.sum())
        if not math.isfinite(corr) or abs(corr) > MAX_CORRECTION_RAD:
            return None
        return corr
