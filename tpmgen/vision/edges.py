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
fit, on the template itself, defines the template's edges, so a common bias of the step
model cancels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

MIN_EDGE_PX = 20.0  # shorter outline segments carry little angle information
TRIM = 0.03  # fraction of an edge left out at each end (the corners)
OUT_PX = 3.0  # pixels used outside the step (the side wall's far edge lies further out)
IN_PX = 5.0  # and inside it (the uniform face)
ITERATIONS = 4  # from the eq 52 pose the step fit converges in a few iterations
TEMPLATE_ITERATIONS = 12  # the template starts from a pixel polygon
MAX_BEND_RAD = math.radians(1.0)  # direction change between an edge's halves: not straight
MAX_CORRECTION_RAD = math.radians(0.5)  # a larger change means the fit went wrong: keep eq 52's


def _erfc(x: np.ndarray) -> np.ndarray:
    """erfc (Abramowitz-Stegun 7.1.26, |error| < 1.5e-7): no scipy at run time."""
    z = np.abs(x)
    t = 1.0 / (1.0 + 0.3275911 * z)
    y = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))))
    r = y * np.exp(-z * z)
    return np.where(x >= 0, r, 2.0 - r)


@dataclass
class EdgeFit:
    e: float  # offset of the fitted line from the expected one along the outward normal (px)
    m: float  # its slope along the edge (tan of the rotation)
    var_m: float
    sigma: float  # fitted blur (px)
    rms: float  # weighted residual rms (grey levels)
    contrast: float  # inside minus outside level at the edge's middle
    n: int


def _gram(a, b):
    return np.matmul(a.transpose(0, 2, 1), b)  # batched A^T B (einsum does not use a fast kernel here)


def _tdot(a, v):
    return np.matmul(a.transpose(0, 2, 1), v[..., None])[..., 0]


def _apply(a, x):
    return np.matmul(a, x[..., None])[..., 0]


def _edge_pixels(image, centre, tangent, normal, length, valid):
    """(s, d, values) of the pixels near one edge segment, or None if too few are usable."""
    h, w = image.shape
    p, t, n = (np.asarray(a, float) for a in (centre, tangent, normal))
    half = 0.5 * length * (1.0 - 2.0 * TRIM)
    ends = np.array([p - half * t, p + half * t])
    pad = max(IN_PX, OUT_PX) + 1.0
    lo = np.maximum(np.floor(ends.min(axis=0) - pad).astype(int), 0)
    hi = np.minimum(np.ceil(ends.max(axis=0) + pad).astype(int), [w - 1, h - 1])
    if np.any(hi - lo < 2):
        return None
    yy, xx = np.mgrid[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
    xx, yy = xx.ravel(), yy.ravel()
    rx, ry = xx - p[0], yy - p[1]
    s = rx * t[0] + ry * t[1]
    d = rx * n[0] + ry * n[1]
    sel = (np.abs(s) <= half) & (d <= OUT_PX) & (d >= -IN_PX)
    if valid is not None:
        sel &= valid[yy, xx] > 0
    if np.count_nonzero(sel) < 0.5 * (IN_PX + OUT_PX) * (2 * half):
        return None  # edge mostly outside the image
    return s[sel], d[sel], image[yy[sel], xx[sel]].astype(np.float64), half


def fit_edges(image: np.ndarray, segments, valid: np.ndarray | None = None, sigma0: float = 1.2,
              iterations: int = ITERATIONS) -> list:
    """Fits the blurred step along each segment (centre, tangent, outward normal, length) on the
    pixels of ``image``, all segments at once; an ``EdgeFit`` per segment, None where there are
    too few pixels or the fit fails."""
    data = [_edge_pixels(image, *seg, valid) for seg in segments]
    idx = [k for k, dd in enumerate(data) if dd is not None]
    out: list = [None] * len(data)
    if not idx:
        return out
    kn = len(idx)
    pn = max(len(data[k][0]) for k in idx)
    s = np.zeros((kn, pn))
    d = np.zeros((kn, pn))
    v = np.zeros((kn, pn))
    used = np.zeros((kn, pn))  # padding has zero weight
    halves = np.array([data[k][3] for k in idx])
    for i, k in enumerate(idx):
        sk, dk, vk, _ = data[k]
        s[i, : len(sk)], d[i, : len(sk)], v[i, : len(sk)], used[i, : len(sk)] = sk, dk, vk, 1.0
    sh = s / halves[:, None]
    e = np.zeros(kn)
    m = np.zeros(kn)
    sig = np.full(kn, float(sigma0))
    rt2pi = math.sqrt(2.0 * math.pi)

    def parts(e, m, sig):
        c = 1.0 / np.sqrt(1.0 + m * m)
        x = (d - e[:, None] - m[:, None] * s) * (c / sig)[:, None]
        return c, x, 0.5 * _erfc(x / math.sqrt(2.0)), np.exp(-0.5 * x * x) / rt2pi

    def basis(S):
        return np.stack([S, sh * S, 1.0 - S, sh * (1.0 - S)], axis=2)

    def solve(a, b):
        reg = a + 1e-9 * np.einsum("kii->ki", a)[:, :, None] * np.eye(a.shape[1])
        return np.linalg.solve(reg, b[..., None])[..., 0]

    _, x, S, _ = parts(e, m, sig)
    b = basis(S) * used[..., None]
    ph = solve(_gram(b, b), _tdot(b, v))
    wts = used.copy()
    ok = np.ones(kn, bool)
    jtj = None
    try:
        for it in range(iterations):
            c, x, S, pdf = parts(e, m, sig)
            b = basis(S)
            r = (v - _apply(b, ph)) * used
            if it == 2:
                # heteroscedastic weights: texture outside, a uniform face inside
                inside, outside = (x < -1.5) * used, (x > 1.5) * used
                total = (r * r).sum(1) / used.sum(1) + 1e-6
                n_in, n_out = inside.sum(1), outside.sum(1)
                vin = np.where(n_in > 20, (r * r * inside).sum(1) / np.maximum(n_in, 1), total)
                vout = np.where(n_out > 20, (r * r * outside).sum(1) / np.maximum(n_out, 1), total)
                wts = used / (S * np.maximum(vin, 1e-6)[:, None] + (1.0 - S) * np.maximum(vout, 1e-6)[:, None])
                wts /= (wts.sum(1) / used.sum(1))[:, None]
            amp = ph[:, :1] + ph[:, 1:2] * sh - ph[:, 2:3] - ph[:, 3:4] * sh
            g = -amp * pdf / sig[:, None]  # dI / d delta
            jac = np.concatenate([b, (-g * c[:, None])[..., None], (-g * s * c[:, None])[..., None],
                                  (amp * pdf * x / sig[:, None])[..., None]], axis=2)
            jw = jac * wts[..., None]
            jtj = _gram(jw, jac)
            step = solve(jtj, _tdot(jw, r))
            ph = ph + step[:, :4]
            e = e + step[:, 4]
            m = m + step[:, 5]
            sig = np.clip(sig + step[:, 6], 0.3, 4.0)
            ok &= np.isfinite(e) & np.isfinite(m) & (np.abs(e) <= OUT_PX)
            e, m = np.where(ok, e, 0.0), np.where(ok, m, 0.0)
        c, x, S, _ = parts(e, m, sig)
        r = (v - _apply(basis(S), ph)) * used
        var = (wts * r * r).sum(1) / np.maximum(used.sum(1) - 7, 1)
        cov = np.linalg.inv(jtj) * var[:, None, None]
    except np.linalg.LinAlgError:
        return out
    for i, k in enumerate(idx):
        if ok[i] and cov[i, 5, 5] > 0:
            out[k] = EdgeFit(float(e[i]), float(m[i]), float(cov[i, 5, 5]), float(sig[i]), math.sqrt(var[i]),
                             float(ph[i, 0] - ph[i, 2]), int(used[i].sum()))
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


@dataclass
class _Edge:
    centre: np.ndarray  # relative to the reference point, template pixels
    tangent: np.ndarray
    normal: np.ndarray
    length: float


class EdgeModel:
    """The straight edges of a template's outline, for angle refinement."""

    def __init__(self, edges: list):
        self.edges = edges

    @classmethod
    def from_template(cls, image: np.ndarray, feats) -> "EdgeModel | None":
        """Edges of an object template with at least 3 clean straight edges, else None."""
        if feats.kind != "object" or feats.polarity == 0:
            return None
        ref = np.asarray(feats.reference_px, float)
        img = image.astype(np.float32)
        edges = []
        segments = outline_segments(img, feats.support, feats.polarity, ref)
        fits = fit_edges(img, segments, iterations=TEMPLATE_ITERATIONS)
        # each half on its own: a curved outline's halves point in different directions
        halves = [(mid + sgn * 0.25 * length * t, t, nrm, 0.5 * length) for mid, t, nrm, length in segments
                  for sgn in (-1.0, 1.0)]
        half_fits = fit_edges(img, halves, iterations=TEMPLATE_ITERATIONS)
        for k, ((mid, t, nrm, length), fit) in enumerate(zip(segments, fits)):
            h1, h2 = half_fits[2 * k], half_fits[2 * k + 1]
            if fit is None or h1 is None or h2 is None or abs(fit.contrast) < max(8.0, 10.0 * fit.rms):
                continue  # not a clean step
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
        return cls(edges)

    def angle_correction(self, image: np.ndarray, angle_rad: float, x: float, y: float,
                         valid: np.ndarray | None = None) -> float | None:
        """Rotation (rad) to add to ``angle_rad`` so the template's edges, placed at the pose
        (angle, reference point at x, y in ``image`` pixels), fit the image's edges; None if
        fewer than 2 edges could be fitted or the change is implausibly large."""
        c, s = math.cos(angle_rad), math.sin(angle_rad)
        rot = np.array([[c, -s], [s, c]])
        pos = np.array([x, y], float)
        ms, ws = [], []
        segments = [(rot @ e.centre + pos, rot @ e.tangent, rot @ e.normal, e.length) for e in self.edges]
        for edge, fit in zip(self.edges, fit_edges(image, segments, valid)):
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
