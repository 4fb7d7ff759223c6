"""Grayscale conversion by the paper's eq 50: Y = 0.299 R + 0.587 G + 0.114 B."""

from __future__ import annotations

import cv2
import numpy as np

from tpmgen.vision.errors import VisionInputError

#: eq 50 weights, in R, G, B order.
EQ50_WEIGHTS_RGB = (0.299, 0.587, 0.114)


def to_gray(image: np.ndarray, order: str = "bgr") -> np.ndarray:
    """Returns the eq 50 luminance of a colour image as uint8 (grey images pass through).

    ``order`` is the channel order of a 3- or 4-channel image: "bgr" (OpenCV, cameras, imread)
    or "rgb". OpenCV's BGR2GRAY uses exactly the eq 50 weights in fixed point, so the result is
    within one grey level of the formula.
    """
    image = np.asarray(image)
    if image.ndim == 2:
        if image.dtype == np.uint8:
            return image
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise VisionInputError(f"image must be HxW grey or HxWx3/4 colour, got shape {image.shape}")
    if order not in ("bgr", "rgb"):
        raise VisionInputError(f"channel order must be 'bgr' or 'rgb', got {order!r}")
    if image.dtype != np.uint8:
        image = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    if image.shape[2] == 4:
        code = cv2.COLOR_BGRA2GRAY if order == "bgr" else cv2.COLOR_RGBA2GRAY
    else:
        code = cv2.COLOR_BGR2GRAY if order == "bgr" else cv2.COLOR_RGB2GRAY
    return cv2.cvtColor(np.ascontiguousarray(image), code)


def eq50_float(image: np.ndarray, order: str = "bgr") -> np.ndarray:
    """eq 50 evaluated in floating point (the reference the fast path is tested against)."""
    image = np.asarray(image, dtype=np.float64)
    if image.ndim != 3 or image.shape[2] < 3:
        raise VisionInputError(f"eq50_float needs a colour image, got shape {image.shape}")
    r, g, b = (image[..., 2], image[..., 1], image[..., 0]) if order == "bgr" else (
        image[..., 0], image[..., 1], image[..., 2])
    wr, wg, wb = EQ50_WEIGHTS_RGB
    return wr * r + wg * g + wb * b


class LazyGray:
    """The eq 50 grey of one frame, converted where it is read.

    A tracking search reads only a window of the frame and a full search all of it. The
    conversion is per pixel, so the grey of a crop is the crop of the grey: ``region`` gives
    exactly the pixels ``to_gray(image)[v0:v1, u0:u1]`` would.
    """

    def __init__(self, image: np.ndarray, order: str = "bgr"):
        image = np.asarray(image)
        to_gray(image[:1, :1], order)  # the input checks, on one pixel
        self.image, self.order = image, order
        self.shape = image.shape[:2]
        self._full = to_gray(image, order) if image.ndim == 2 else None

    def full(self) -> np.ndarray:
        if self._full is None:
            self._full = to_gray(self.image, self.order)
        return self._full

    def region(self, v0: int, v1: int, u0: int, u1: int) -> np.ndarray:
        if self._full is not None:
            return self._full[v0:v1, u0:u1]
        return to_gray(self.image[v0:v1, u0:u1], self.order)
