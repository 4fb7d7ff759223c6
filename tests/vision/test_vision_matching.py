import math

import cv2
import numpy as np
import pytest
from skimage import data

from tpmgen.vision.matching import Matcher, Prediction
from tpmgen.vision.scene import Hexagon, Scene, render_scene
from tpmgen.vision.template import Template


def _embed_rotated(photo, angle_deg, shift, canvas=(720, 640)):
    """photo rotated by angle_deg (from +u towards +v) about its centre, then shifted, on a canvas."""
    h, w = photo.shape
    c = ((w - 1) / 2.0, (h - 1) / 2.0)
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    offset = np.array([(canvas[1] - w) / 2.0, (canvas[0] - h) / 2.0]) + np.asarray(shift)
    m = np.hstack([rot, (np.array(c) + offset - rot @ np.array(c))[:, None]])
    out = cv2.warpAffine(photo.astype(np.float32), m, (canvas[1], canvas[0]), flags=cv2.INTER_CUBIC,
                         borderMode=cv2.BORDER_REFLECT)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8), m


@pytest.mark.parametrize("angle_deg, shift", [(0.0, (0.0, 0.0)), (7.3, (13.37, -21.61)), (-35.8, (-40.25, 17.9)),
                                              (161.2, (5.5, 33.33))])
def test_photograph_found_in_rotated_shifted_copies(angle_deg, shift):
    """A template cut from skimage's camera() is found within 0.1 px and 0.3 deg."""
    photo = data.camera()
    roi = (200, 70, 110, 110)
    tpl = Template.from_image(photo, roi)
    image, m = _embed_rotated(photo, angle_deg, shift)
    matcher = Matcher(tpl, image_size=(image.shape[1], image.shape[0]))
    det = matcher.locate(image)
    ref = np.array([roi[0] + tpl.features.reference_px[0], roi[1] + tpl.features.reference_px[1]])
    expected = m[:, :2] @ ref + m[:, 2]
    assert det.found and det.score > 0.95
    assert math.hypot(det.u_px - expected[0], det.v_px - expected[1]) < 0.1
    assert abs((det.angle_deg - angle_deg + 180) % 360 - 180) < 0.3
    assert det.x_m is None  # no calibration: pixels only


@pytest.fixture(scope="module")
def hex_matcher(cell):
    return cell.matcher


def test_calibrated_hexagon_in_metres_and_mod_60(cell, rng):
    hexagon = Hexagon(0.09, 0.04, 247.0, cell.teach.radius_m, cell.teach.height_m)
    det = cell.matcher.locate(cell.render([hexagon], rng=rng))
    x, y, a = cell.truth(hexagon)
    assert det.found and det.period_deg == 60.0 and 0.0 <= det.angle_deg < 60.0
    assert math.hypot(det.x_m - x, det.y_m - y) < 2e-4
    assert abs((det.angle_deg - a + 30) % 60 - 30) < 0.15
    u, v = cell.camera.world_to_pixel(hexagon.x_m, hexagon.y_m, hexagon.height_m)
    assert math.hypot(det.u_px - u, det.v_px - v) < 0.5


def test_tracking_mode_agrees_with_full_search(cell, rng):
    hexagon = Hexagon(-0.05, -0.02, 12.0, cell.teach.radius_m, cell.teach.height_m)
    frame = cell.render([hexagon], rng=rng)
    full = cell.matcher.locate(frame)
    guess = Prediction(x_m=full.x_m + 0.002, y_m=full.y_m - 0.003, angle_deg=full.angle_deg + 1.5)
    tracked = cell.matcher.locate(frame, predicted=guess)
    assert tracked.mode == "track" and tracked.found
    assert math.hypot(tracked.x_m - full.x_m, tracked.y_m - full.y_m) < 2e-6
    # a wrong prediction falls back to a full search and still finds the object
    far = cell.matcher.locate(frame, predicted=Prediction(x_m=full.x_m + 0.1, y_m=full.y_m, angle_deg=30.0))
    assert far.found and far.mode == "full"


def test_not_found_is_a_result(cell, rng):
    empty = cell.render([], rng=rng)
    det = cell.matcher.locate(empty)
    assert not det.found and det.score < cell.matcher.min_score
    assert cell.matcher.locate_all(empty) == []


def test_several_objects(cell, rng):
    objs = [Hexagon(-0.1, 0.0, 5.0, cell.teach.radius_m, cell.teach.height_m),
            Hexagon(0.1, 0.05, 40.0, cell.teach.radius_m, cell.teach.height_m)]
    dets = cell.matcher.locate_all(cell.render(objs, rng=rng))
    assert len(dets) == 2
    truths = sorted(cell.truth(o)[:2] for o in objs)
    got = sorted((d.x_m, d.y_m) for d in dets)
    assert np.max(np.abs(np.array(got) - np.array(truths))) < 3e-4


def test_alignment_fast_path_equals_the_general_one(cell, rng):
    """With every point on the image, align() takes a shortcut (one product per iteration,
    the photometric part dropped by orthogonality); an all-ones validity mask forces the
    general path, which must give the same pose and score."""
    from tpmgen.vision.align import align, smooth

    m = cell.matcher
    hexagon = Hexagon(-0.04, 0.03, 12.0, cell.teach.radius_m, cell.teach.height_m)
    frame = cell.render([hexagon], rng=rng)
    det = m.locate(frame)
    x, y = m.space.from_world(det.x_m, det.y_m)
    half = int(math.ceil(m.radius)) + 10
    x0, y0 = int(round(x)) - half, int(round(y)) - half
    win, valid = m.space.window(m._gray(frame)[0], x0, y0, 2 * half + 1, 2 * half + 1)
    assert np.all(valid == 1.0)
    start = (math.radians(det.angle_deg) + 0.01, x - x0 + 0.7, y - y0 - 0.4)
    fast = align(m.levels[0], smooth(win), None, *start, image_raw=win)
    general = align(m.levels[0], smooth(win), valid, *start, image_raw=win)
    assert fast.converged and general.converged and fast.iterations == general.iterations
    assert fast.x == pytest.approx(general.x, abs=1e-9) and fast.y == pytest.approx(general.y, abs=1e-9)
    assert fast.angle_rad == pytest.approx(general.angle_rad, abs=1e-11)
    assert fast.score == pytest.approx(general.score, abs=1e-12) and fast.score > 0.9


def test_tracking_converts_only_the_window(cell, rng):
    hexagon = Hexagon(0.05, -0.02, 40.0, cell.teach.radius_m, cell.teach.height_m)
    frame = cell.render([hexagon], rng=rng)
    x, y, a = cell.truth(hexagon)
    m = cell.matcher
    gray, _ = m._gray(frame)
    cand = m._track(gray, m._guess(Prediction(x_m=x + 3e-4, y_m=y, angle_deg=a + 0.5)))
    assert cand.score > 0.9 and gray._full is None  # the full-frame grey was never made
    det = m.locate(frame, predicted=Prediction(x_m=x + 3e-4, y_m=y, angle_deg=a + 0.5))
    full = m.locate(frame)
    assert det.mode == "track" and det.x_m == pytest.approx(full.x_m, abs=2e-6)
