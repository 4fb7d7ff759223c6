"""The matcher's coarse sub-pixel peak (a parabola through the correlation's peak and its
two neighbours on each axis: vertex at (a - c) / (2 (a - 2b + c))) against the known
position of an embedded template. The later alignment converges from a start half a coarse
pixel off either way, so only the coarse start shows whether the parabola's sign is right."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from skimage import data

from tpmgen.vision.matching import Matcher
from tpmgen.vision.template import Template

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "vision"))
from test_vision_matching import _embed_rotated  # noqa: E402


SHIFTS = [(13.37, -21.61), (-40.25, 17.9), (5.6, 33.3), (0.8, -0.7), (-7.3, -12.6), (22.45, 3.15)]


@pytest.mark.oracle("eq 52", by="numpy transcription of the parabolic vertex; known embedding positions")
def test_coarse_peak_is_the_parabola_vertex_and_moves_towards_the_truth():
    errors = np.array([_coarse_errors(shift) for shift in SHIFTS])
    # On a textured photograph the coarse correlation's peak is not symmetric, so a single
    # start can land farther than the integer peak (one of these six by 0.1 px); over the
    # set the parabola's starts are nearer the embedded positions.
    assert errors[:, 0].sum() < 0.8 * errors[:, 1].sum(), errors


def _coarse_errors(shift):
    photo = data.camera()
    roi = (200, 70, 110, 110)
    tpl = Template.from_image(photo, roi)
    image, m = _embed_rotated(photo, 0.0, shift)
    matcher = Matcher(tpl, image_size=(image.shape[1], image.shape[0]))
    image_l = matcher.space.coarse(image, matcher.top)
    ref = np.array([roi[0] + tpl.features.reference_px[0], roi[1] + tpl.features.reference_px[1]])
    true = m[:, :2] @ ref + m[:, 2]
    (peak,) = matcher._coarse_peaks(image_l, [0], 1)
    start = np.array([peak.x, peak.y])
    # the same correlation, its integer peak and the parabola through its neighbours, typed here
    import cv2

    tpl_l, c = matcher.rotated[0]
    res = np.nan_to_num(cv2.matchTemplate(image_l, tpl_l, cv2.TM_CCOEFF_NORMED), nan=-1.0)
    y, x = np.unravel_index(np.argmax(res), res.shape)

    def vertex(a, b, cc):
        return (a - cc) / (2.0 * (a - 2.0 * b + cc))

    dx = vertex(res[y, x - 1], res[y, x], res[y, x + 1])
    dy = vertex(res[y - 1, x], res[y, x], res[y + 1, x])
    scale = 1 << matcher.top
    want = (np.array([x + c + dx, y + c + dy]) + 0.5) * scale - 0.5
    integer = (np.array([x + c, y + c]) + 0.5) * scale - 0.5
    np.testing.assert_allclose(start, want, atol=1e-3 * scale)
    return math.hypot(*(start - true)), math.hypot(*(integer - true))
