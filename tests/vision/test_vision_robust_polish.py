"""The robust polish of eq 52 (align.robust_align) and its median, on a synthetic textured card."""

import math

import cv2
import numpy as np
import pytest

from tpmgen.vision.align import AlignLevel, _median, robust_align, smooth


def test_median_is_numpys_for_odd_and_even_lengths():
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 4, 5, 1000, 1001, 11736):
        v = rng.normal(size=n)
        assert _median(v) == np.median(v), n
    ties = np.array([2.0, 1.0, 2.0, 1.0])
    assert _median(ties) == 1.5


@pytest.fixture(scope="module")
def card():
    rng = np.random.default_rng(5)
    size, half = 161, 80
    tex = cv2.GaussianBlur(rng.uniform(40, 220, (size, size)).astype(np.float32), (0, 0), 2.0)
    yy, xx = np.mgrid[:size, :size]
    support = np.hypot(xx - half, yy - half) < 60
    level = AlignLevel.build(tex, support, (float(half), float(half)))
    # the card turned by 3 deg about its reference and moved by (240.3, 200.6) in a 480 x 400 frame
    theta, tx, ty = math.radians(3.0), 240.3, 200.6
    c, s = math.cos(theta), math.sin(theta)
    m = np.array([[c, -s, tx - (c * half - s * half)], [s, c, ty - (s * half + c * half)]])
    frame = cv2.warpAffine(tex, m, (480, 400), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT, borderValue=128)
    return level, smooth(frame * 1.1 + 5.0), (theta, tx, ty)


def test_polish_recovers_the_pose_with_and_without_a_validity_mask(card):
    level, sm, (theta, tx, ty) = card
    start = (theta + math.radians(0.2), tx + 0.3, ty - 0.25)
    free = robust_align(level, sm, None, *start, iterations=8)
    masked = robust_align(level, sm, np.ones_like(sm), *start, iterations=8)
    assert abs(free[1] - tx) < 0.02 and abs(free[2] - ty) < 0.02
    assert abs(math.degrees(free[0] - theta)) < 0.01
    # the cached normal matrix (every point inside) and the masked least squares agree
    assert np.allclose(free, masked, rtol=0, atol=1e-6)
