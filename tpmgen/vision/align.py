"""Sub-pixel, sub-degree rigid alignment that maximizes the normalized cross-correlation (eq 52).

Inverse-compositional Gauss-Newton over (angle, tx, ty). The image is modelled as the warped
template under light that may vary linearly across it: I(W(x)) = (a + b x + c y) T(x) +
d + e x + f y. With uniform light this is eq 52's gain and offset, and minimizing the squared
residual maximizes the correlation coefficient; the gradient terms keep an illumination
gradient or vignetting from pulling the edges. The photometric terms are projected out of
the geometric step (their span is fixed per template level), so an iteration costs one
interpolation of the image at the support points and a few dot products.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

SMOOTH_SIGMA_PX = 1.0  # applied alike to template and image: widens the basin, tames interpolation


def smooth(image: np.ndarray) -> np.ndarray:
    return cv2.GaussianBlur(image.astype(np.float32), (0, 0), SMOOTH_SIGMA_PX, borderType=cv2.BORDER_REPLICATE)


@dataclass
class AlignLevel:
    """One pyramid level of a template, ready for alignment."""

    rel: np.ndarray  # (N, 2) alignment points relative to the reference point
    values: np.ndarray  # (N,) smoothed template values
    sd: np.ndarray  # (N, 3) steepest-descent images for (angle, tx, ty)
    radius: float
    photometric: np.ndarray  # (N, 6) regressors 1, x, y, T, T x, T y
    score_rel: np.ndarray  # (M, 2) every support pixel, for the reported eq 52 score
    score_values: np.ndarray  # (M,) their unsmoothed template values

    def points(self, which: str):
        """The points ``rel`` or ``score_rel`` laid out for ``_sample_at``, cached."""
        cache = self.__dict__.setdefault("_points", {})
        if which not in cache:
            cache[which] = _layout(getattr(self, which))
        return cache[which]

    def all_in(self):
        """For the iterations with every point on valid pixels, cached: the rows of the
        normal-equation right-hand side and of the correlation's sums, G = [sd_perp^T; T - mean T;
        1] (5 x N), and T's sum of squares about its mean. The photometric part of the residual
        drops out of sd_perp^T r because sd_perp is orthogonal to span(Q)."""
        if getattr(self, "_all_in", None) is None:
            _, sd_perp, hinv = self.projected(None)
            tz = self.values - self.values.mean()
            g = np.ascontiguousarray(np.vstack([sd_perp.T, tz, np.ones_like(tz)]))
            sz = self.score_values - self.score_values.mean()
            self._all_in = (g, _dot(tz, tz), hinv, sz, _dot(sz, sz))
        return self._all_in

    def projected(self, ok: np.ndarray | None):
        """Orthonormal photometric basis Q, the steepest-descent images with span(Q) removed,
        and the inverse of their Hessian, for the points ``ok`` (None: all, cached)."""
        if ok is None and getattr(self, "_cache", None) is not None:
            return self._cache
        phi = self.photometric if ok is None else self.photometric[ok]
        sd = self.sd if ok is None else self.sd[ok]
        q, _ = np.linalg.qr(phi)
        sd_perp = sd - q @ (q.T @ sd)
        hinv = np.linalg.inv(sd_perp.T @ sd_perp)
        out = (q, sd_perp, hinv)
        if ok is None:
            self._cache = out
        return out

    @classmethod
    def build(cls, image: np.ndarray, support: np.ndarray, reference) -> "AlignLevel":
        img = image.astype(np.float32)
        sm = smooth(img)
        gy, gx = np.gradient(sm.astype(np.float64))
        ys_all, xs_all = np.nonzero(support)
        score_rel = np.stack([xs_all - reference[0], ys_all - reference[1]], axis=1).astype(np.float64)
        # Alignment uses the pixels with texture or edges, and a sparse grid of the flat ones:
        # flat pixels carry no geometric information, only light level.
        mag = np.hypot(gx, gy)
        strong = mag > 0.08 * float(mag[support].max() if np.any(support) else 0.0)
        sparse = np.zeros_like(strong)
        sparse[::3, ::3] = True
        ys, xs = np.nonzero(support & (strong | sparse))
        rel = np.stack([xs - reference[0], ys - reference[1]], axis=1).astype(np.float64)
        gxs, gys = gx[ys, xs], gy[ys, xs]
        sd = np.stack([-gxs * rel[:, 1] + gys * rel[:, 0], gxs, gys], axis=1)
        radius = float(np.max(np.hypot(score_rel[:, 0], score_rel[:, 1]))) if len(score_rel) else 0.0
        t = sm[ys, xs].astype(np.float64)
        sx, sy = rel[:, 0] / max(radius, 1.0), rel[:, 1] / max(radius, 1.0)
        phi = np.stack([np.ones_like(t), sx, sy, t, t * sx, t * sy], axis=1)
        return cls(rel, t, sd, radius, phi, score_rel, img[ys_all, xs_all].astype(np.float64))


@dataclass
class AlignResult:
    angle_rad: float
    x: float
    y: float
    score: float  # eq 52 over the support, unsmoothed images
    iterations: int
    converged: bool
    inside: float  # fraction of support points that landed on valid image pixels


_ROW = 512  # cv2.remap maps are at most 32767 wide: points are laid out in rows of this many


def _layout(rel: np.ndarray) -> np.ndarray:
    """(N, 2) points as a (rows, _ROW, 2) array (padding far outside any image) for cv2.transform."""
    n = len(rel)
    rows = max(1, -(-n // _ROW))
    out = np.full((rows * _ROW, 2), -1e4)
    out[:n] = rel
    return out.reshape(rows, _ROW, 2)


def _sample_at(image: np.ndarray, points: np.ndarray, n: int, theta: float, tx: float, ty: float, interp):
    """``image`` at the first ``n`` of the laid-out ``points`` rotated by ``theta`` and moved by
    (tx, ty): the same float32 map and interpolation as ``_sample``, with the rotation done
    by cv2.transform instead of four array operations."""
    c, s = math.cos(theta), math.sin(theta)
    mp = cv2.transform(points, np.array([[c, -s, tx], [s, c, ty]])).astype(np.float32)
    out = cv2.remap(image, mp, None, interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.reshape(-1)[:n].astype(np.float64)


def _all_inside(radius: float, tx: float, ty: float, shape) -> bool:
    """Every point within ``radius`` of (tx, ty) lies on the image (what the per-point test
    of ``align`` checks when there is no validity mask)."""
    h, w = shape
    return tx - radius >= 0 and ty - radius >= 0 and tx + radius <= w - 1 and ty + radius <= h - 1


def _sample(image: np.ndarray, x: np.ndarray, y: np.ndarray, interp=cv2.INTER_LINEAR) -> np.ndarray:
    n = x.size
    width = 512
    rows = -(-n // width)
    mx = np.full(rows * width, -10.0, np.float32)
    my = np.full(rows * width, -10.0, np.float32)
    mx[:n] = x
    my[:n] = y
    out = cv2.remap(image, mx.reshape(rows, width), my.reshape(rows, width), interp,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.ravel()[:n].astype(np.float64)


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    # einsum, not BLAS: OpenBLAS threads on these small products stall on a busy machine
    return float(np.einsum("n,n->", a, b))


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """eq 52: the correlation coefficient of two equally long samples."""
    a = a - a.mean()
    b = b - b.mean()
    den = math.sqrt(_dot(a, a) * _dot(b, b))
    return _dot(a, b) / den if den > 0 else 0.0


def align(level: AlignLevel, image_smooth: np.ndarray, valid: np.ndarray | None, angle_rad: float, x: float, y: float,
          max_iter: int = 40, tol_px: float = 2e-4, image_raw: np.ndarray | None = None) -> AlignResult:
    """Refines the pose (angle, reference point position x, y in ``image`` pixels).

    ``image_smooth`` must be smoothed with ``smooth``; ``valid`` is a float32 0/1 mask of
    usable image pixels (None: all). ``image_raw`` (unsmoothed) is used for the score.
    """
    rel = level.rel
    theta, tx, ty = float(angle_rad), float(x), float(y)
    converged = False
    it = 0
    inside = 1.0
    level_score = 0.0
    n_pts = len(rel)
    for it in range(1, max_iter + 1):
        if valid is None and _all_inside(level.radius, tx, ty, image_smooth.shape):
            # the common case, every point on the image: one product per iteration
            iw = _sample_at(image_smooth, level.points("rel"), n_pts, theta, tx, ty, cv2.INTER_LINEAR)
            g, tt, hinv, _, _ = level.all_in()
            proj = np.einsum("kn,n->k", g, iw)
            inside = 1.0
            ti, mean_i = float(proj[3]), float(proj[4]) / n_pts
            ii = _dot(iw, iw) - n_pts * mean_i * mean_i
            gain = ti / tt if tt > 0 else 0.0
            level_score = ti / math.sqrt(tt * ii) if tt > 0 and ii > 0 else 0.0
            if abs(gain) < 1e-6:
                break
            dp = hinv @ proj[:3] / gain
        else:
            dp, gain, level_score, inside = _general_step(level, image_smooth, valid, theta, tx, ty)
            if dp is None:
                break
        dth, dtx, dty = (float(v) for v in dp)
        theta -= dth
        c, s = math.cos(theta), math.sin(theta)
        tx -= c * dtx - s * dty
        ty -= s * dtx + c * dty
        if not (math.isfinite(theta) and math.isfinite(tx) and math.isfinite(ty)):
            break
        if math.hypot(dtx, dty) < tol_px and abs(dth) * max(level.radius, 1.0) < tol_px:
            converged = True
            break
    score = 0.0
    if image_raw is None:
        return AlignResult(theta, tx, ty, level_score, it, converged, inside)
    if math.isfinite(theta) and math.isfinite(tx) and math.isfinite(ty):
        if valid is None and _all_inside(level.radius, tx, ty, image_raw.shape):
            n_s = len(level.score_rel)
            iw = _sample_at(image_raw, level.points("score_rel"), n_s, theta, tx, ty, cv2.INTER_CUBIC)
            _, _, _, sz, ss = level.all_in()
            inside = 1.0
            mean_i = float(iw.sum()) / n_s
            ii = _dot(iw, iw) - n_s * mean_i * mean_i
            if n_s > 8:
                den = math.sqrt(ss * ii) if ss > 0 and ii > 0 else 0.0
                score = _dot(sz, iw) / den if den > 0 else 0.0
            return AlignResult(theta, tx, ty, score, it, converged, inside)
        c, s = math.cos(theta), math.sin(theta)
        rel = level.score_rel
        px = c * rel[:, 0] - s * rel[:, 1] + tx
        py = s * rel[:, 0] + c * rel[:, 1] + ty
        vals = level.score_values
        iw = _sample(image_raw, px, py, cv2.INTER_CUBIC)
        if valid is not None:
            ok = _sample(valid, px, py) > 0.999
        else:
            h, w = image_raw.shape
            ok = (px >= 0) & (py >= 0) & (px <= w - 1) & (py <= h - 1)
        inside = float(np.count_nonzero(ok)) / len(ok)
        if np.count_nonzero(ok) > 8:
            score = correlation(vals[ok], iw[ok]) * min(1.0, inside / 0.95)
    return AlignResult(theta, tx, ty, score, it, converged, inside)


def _general_step(level: AlignLevel, image_smooth: np.ndarray, valid: np.ndarray | None, theta: float, tx: float,
                  ty: float):
    """One Gauss-Newton step on the points that land on valid pixels: (dp, gain, score, inside
    fraction); dp is None when fewer than half the points are inside or the gain vanishes."""
    rel = level.rel
    c, s = math.cos(theta), math.sin(theta)
    px = c * rel[:, 0] - s * rel[:, 1] + tx
    py = s * rel[:, 0] + c * rel[:, 1] + ty
    iw = _sample(image_smooth, px, py)
    if valid is not None:
        ok = _sample(valid, px, py) > 0.999
    else:
        h, w = image_smooth.shape
        ok = (px >= 0) & (py >= 0) & (px <= w - 1) & (py <= h - 1)
    inside = float(np.count_nonzero(ok)) / len(ok)
    if inside < 0.5:
        return None, 0.0, 0.0, inside
    all_ok = inside == 1.0
    q, sd_perp, hinv = level.projected(None if all_ok else ok)
    iw = iw if all_ok else iw[ok]
    coef = np.einsum("nk,n->k", q, iw)
    resid = iw - np.einsum("nk,k->n", q, coef)
    # the current gain, to express the residual in template grey levels
    t = level.values if all_ok else level.values[ok]
    tz = t - t.mean()
    iz = iw - iw.mean()
    tt, ii, ti = _dot(tz, tz), _dot(iz, iz), _dot(tz, iz)
    gain = ti / tt if tt > 0 else 0.0
    level_score = ti / math.sqrt(tt * ii) if tt > 0 and ii > 0 else 0.0
    if abs(gain) < 1e-6:
        return None, gain, level_score, inside
    return hinv @ np.einsum("nk,n->k", sd_perp, resid) / gain, gain, level_score, inside


ROBUST_C = 4.685  # Tukey's biweight constant (95 % efficiency on Gaussian residuals), in robust sigmas
ROBUST_POINTS = 12000  # alignment points it uses (an even subset)


_REG9 = 1e-9 * np.eye(9)


def _median(v: np.ndarray) -> float:
    """np.median of a 1-d float array, with one partition and no NaN check."""
    n = len(v)
    h = n // 2
    if n % 2:
        return float(np.partition(v, h)[h])
    p = np.partition(v, h)  # the lower middle value is the largest of the lower half
    return 0.5 * (float(p[:h].max()) + float(p[h]))


def robust_align(level: AlignLevel, image_smooth: np.ndarray, valid: np.ndarray | None, angle_rad: float,
                 x: float, y: float, iterations: int = 4) -> tuple[float, float, float]:
    """Re-weighted Gauss-Newton steps from an eq 52 pose: (angle, x, y). The residual of the
    light model is weighted by Tukey's biweight on its robust scale, so that pixels the
    template does not explain (a highlight that stays under the lamp, belt texture or stripes
    that do not move with the object, a print's part that looks like the belt) stop pulling
    the pose; pixels the template explains keep their weight."""
    cached = level.__dict__.get("_robust")
    if cached is None:  # per template level: an even subset of the alignment points, laid out for
        # cv2.transform, the regressors [phi, sd] and the light fit's normal matrix with every point in
        n = len(level.rel)
        idx = np.unique(np.linspace(0, n - 1, min(n, ROBUST_POINTS)).astype(int))
        phi = np.ascontiguousarray(level.photometric[idx])
        cached = level.__dict__["_robust"] = (_layout(level.rel[idx]), len(idx), phi,
                                               np.ascontiguousarray(np.hstack([phi, level.sd[idx]])),
                                               phi.T @ phi)
    points, n, phi, level_m, phi_gram = cached
    theta, tx, ty = float(angle_rad), float(x), float(y)
    scale = np.ones(9)
    reg = _REG9
    gain = None
    for _ in range(iterations):
        iw = _sample_at(image_smooth, points, n, theta, tx, ty, cv2.INTER_LINEAR)
        if valid is not None:
            ok = _sample_at(valid, points, n, theta, tx, ty, cv2.INTER_LINEAR) > 0.999
        elif _all_inside(level.radius, tx, ty, image_smooth.shape):
            ok = None
        else:
            c, s = math.cos(theta), math.sin(theta)
            rel = points.reshape(-1, 2)[:n]
            px = c * rel[:, 0] - s * rel[:, 1] + tx
            py = s * rel[:, 0] + c * rel[:, 1] + ty
            h, w = image_smooth.shape
            ok = (px >= 0) & (py >= 0) & (px <= w - 1) & (py <= h - 1)
        if ok is not None and np.count_nonzero(ok) < 0.5 * n:
            break
        if gain is None:  # the plain light fit, for the first weights (normal equations)
            if ok is None:
                coef = np.linalg.solve(phi_gram, phi.T @ iw)
            else:
                coef = np.linalg.lstsq(phi[ok], iw[ok], rcond=None)[0]
            gain = float(coef[3])
        resid = iw - phi @ coef  # the pose's own residual: the last step moved the pose, not the light
        r_ok = resid if ok is None else resid[ok]
        med = _median(r_ok)
        sig = 1.4826 * _median(np.abs(r_ok - med)) + 1e-6
        u = (resid - med) * (1.0 / (ROBUST_C * sig))
        wts = 1.0 - u * u
        np.maximum(wts, 0.0, out=wts)
        wts *= wts
        if ok is not None:
            wts[~ok] = 0.0
        if abs(gain) < 1e-6:
            break
        # the normal equations of [phi, gain sd] from those of [phi, sd]
        scale[6:] = gain
        mw = level_m * wts[:, None]
        sol = np.linalg.solve((mw.T @ level_m) * np.outer(scale, scale) + reg, (mw.T @ iw) * scale)
        coef, dp = sol[:6], sol[6:]
        gain = float(coef[3])
        dth, dtx, dty = (float(v) for v in dp)
        theta -= dth
        c, s = math.cos(theta), math.sin(theta)
        tx -= c * dtx - s * dty
        ty -= s * dtx + c * dty
        if math.hypot(dtx, dty) < 2e-4 and abs(dth) * max(level.radius, 1.0) < 2e-4:
            break
    return theta, tx, ty
