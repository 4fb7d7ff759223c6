"""eq 52 of many rotated templates over one image, by the discrete Fourier transform.

The coarse sweep of a full search correlates the same image with 30-80 rotated templates of
one size. ``cv2.matchTemplate`` (TM_CCOEFF_NORMED) transforms the image again for every
template and recomputes the image's window sums. Here the image is transformed once per frame,
each template's spectrum once per transform size (kept), and the window sums once per frame
(integral images); a template then costs one spectrum product and one inverse transform.

The score is eq 52 as OpenCV computes it: with T' = T - mean(T) and N the template's pixel count,

    R(x, y) = sum T'(i, j) I(x + i, y + j) / (|T'| sqrt(sum I^2 - (sum I)^2 / N)),

the sums over the window at (x, y). A window whose grey level is constant (standard deviation
below ``FLAT_SD``) scores 0, as in OpenCV; a flat template scores 0 everywhere (OpenCV: 1;
``Template.from_image`` refuses a flat ROI). Values agree with ``cv2.matchTemplate`` to a few
1e-5 (single-precision transforms).
"""

from __future__ import annotations

import cv2
import numpy as np

FLAT_SD = 1e-3  # grey levels: a window this uniform has no correlation (0, as OpenCV gives)
CACHE_BYTES = 64 << 20  # spectra kept per sweep at most; beyond, a spectrum is computed when used


class SpectralSweep:
    """eq 52 of a stack of same-size templates (``templates``: 2-D arrays) over images."""

    def __init__(self, templates, cache_bytes: int = CACHE_BYTES):
        stack = np.array([np.asarray(t, np.float64) for t in templates])
        if stack.ndim != 3 or len(stack) == 0:
            raise ValueError("templates must be a non-empty list of 2-D arrays of one size")
        self.th, self.tw = stack.shape[1:]
        zero_mean = stack - stack.mean(axis=(1, 2), keepdims=True)
        norms = np.sqrt((zero_mean * zero_mean).sum(axis=(1, 2)))
        self._zero_mean = zero_mean.astype(np.float32)
        # a flat template has no correlation (0, as OpenCV gives)
        self._inv_norm = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 0.0)
        self._spectra: dict = {}  # (dft rows, dft cols) -> [spectrum or None per template]
        self.cache_bytes = int(cache_bytes)
        self._cached_bytes = 0
        self.evaluations = 0  # template maps computed so far (a measure of the work done)

    def __len__(self) -> int:
        return len(self._zero_mean)

    def _spectrum(self, k: int, size: tuple[int, int]) -> np.ndarray:
        cache = self._spectra.get(size)
        if cache is not None and cache[k] is not None:
            return cache[k]
        pad = np.zeros(size, np.float32)
        pad[: self.th, : self.tw] = self._zero_mean[k]
        spec = cv2.dft(pad)
        if self._cached_bytes + spec.nbytes <= self.cache_bytes:
            self._spectra.setdefault(size, [None] * len(self))[k] = spec
            self._cached_bytes += spec.nbytes
        return spec

    def prepare(self, image_shape: tuple[int, int], ks=None) -> None:
        """Computes (and keeps, within ``cache_bytes``) the spectra an image of ``image_shape``
        needs now, not at its first sweep."""
        size = self.dft_size(image_shape)
        ks = range(len(self)) if ks is None else ks
        if self._cached_bytes + len(ks) * size[0] * size[1] * 4 > self.cache_bytes:
            return  # they would not all be kept
        for k in ks:
            self._spectrum(int(k), size)

    @staticmethod
    def dft_size(image_shape: tuple[int, int]) -> tuple[int, int]:
        # a circular correlation of this size wraps only into positions beyond the valid ones
        return cv2.getOptimalDFTSize(int(image_shape[0])), cv2.getOptimalDFTSize(int(image_shape[1]))

    def scores(self, image: np.ndarray, ks, out: np.ndarray | None = None) -> np.ndarray:
        """eq 52 maps of templates ``ks`` over ``image`` (valid positions only, as
        ``cv2.matchTemplate`` gives them), one per template, in ``out`` (len(ks), H - th + 1,
        W - tw + 1) float32 if given."""
        h, w = image.shape
        oh, ow = h - self.th + 1, w - self.tw + 1
        if oh < 1 or ow < 1:
            raise ValueError(f"image {w}x{h} is smaller than the templates {self.tw}x{self.th}")
        ks = [int(k) for k in ks]
        if out is None:
            out = np.empty((len(ks), oh, ow), np.float32)
        size = self.dft_size(image.shape)
        img = np.asarray(image, np.float64)
        img = img - img.mean()  # the correlation with a zero-mean template ignores it; precision
        pad = np.zeros(size, np.float32)
        pad[:h, :w] = img
        spectrum = cv2.dft(pad)
        s1, s2 = cv2.integral2(img, sdepth=cv2.CV_64F, sqdepth=cv2.CV_64F)
        th, tw = self.th, self.tw
        win1 = s1[th:, tw:] - s1[:-th, tw:] - s1[th:, :-tw] + s1[:-th, :-tw]
        win2 = s2[th:, tw:] - s2[:-th, tw:] - s2[th:, :-tw] + s2[:-th, :-tw]
        n = th * tw
        sd = np.sqrt(np.maximum(win2 - win1 * win1 / n, 0.0))  # sqrt(n) times the window's deviation
        flat = sd <= FLAT_SD * np.sqrt(n)
        inv_sd = np.where(flat, 0.0, 1.0 / np.where(flat, 1.0, sd)).astype(np.float32)
        flags = cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE
        self.evaluations += len(ks)
        for i, k in enumerate(ks):
            corr = cv2.idft(cv2.mulSpectrums(spectrum, self._spectrum(k, size), 0, conjB=True), flags=flags)
            np.multiply(corr[:oh, :ow], inv_sd, out=out[i])
            out[i] *= np.float32(self._inv_norm[k])
        np.clip(out, -1.0, 1.0, out=out)  # rounding at a perfect match (OpenCV: +-1 there too)
        return out
