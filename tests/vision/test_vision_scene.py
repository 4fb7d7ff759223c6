import cv2
import numpy as np
import pytest

from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.render import IDEAL_SENSOR, Lighting
from tpmgen.vision.scene import Belt, Hexagon, Scene, render_radiance


def _outline_px(camera, hexagon, n_per_edge=200):
    """Densely sampled projected outline of the top face (edges curve under lens distortion)."""
    v = hexagon.vertices()
    pts = []
    for k in range(6):
        a, b = v[k], v[(k + 1) % 6]
        t = np.linspace(0, 1, n_per_edge, endpoint=False)[:, None]
        pts.append(a + t * (b - a))
    p = np.vstack(pts)
    return camera.project(np.c_[p, np.full(len(p), hexagon.height_m)])


def _polygon_area_centroid(p):
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    c = x * yn - xn * y
    a = c.sum() / 2
    return abs(a), np.array([((x + xn) * c).sum() / (6 * a), ((y + yn) * c).sum() / (6 * a)])


def test_coverage_is_exact_subpixel(camera):
    """The rendered top face has the analytic area and centroid: edges are not snapped."""
    hexagon = Hexagon(0.031, -0.0207, 17.3, 0.04, 0.0)
    scene = Scene(objects=(hexagon,), belt=Belt(color_bgr=(0, 0, 0), texture_contrast=0.0),
                  lighting=Lighting(gradient_per_m=(0, 0), vignetting=0.0), sensor=IDEAL_SENSOR)
    alpha = render_radiance(camera, scene)[..., 2] / hexagon.top_bgr[2]
    area, centroid = _polygon_area_centroid(_outline_px(camera, hexagon))
    vv, uu = np.mgrid[0 : camera.height, 0 : camera.width]
    assert alpha.sum() == pytest.approx(area, rel=2e-4)
    got = np.array([(alpha * uu).sum(), (alpha * vv).sum()]) / alpha.sum()
    assert np.hypot(*(got - centroid)) < 0.005  # px
    # fillPoly with 4 shift bits snaps vertices to 1/16 px: its centroid is measurably off
    poly = np.round(_outline_px(camera, hexagon, 1)[::1] * 16).astype(np.int32)
    filled = np.zeros((camera.height, camera.width), np.uint8)
    cv2.fillPoly(filled, [poly], 255, lineType=cv2.LINE_8, shift=4)
    assert abs(filled.sum() / 255.0 - area) > 10 * abs(alpha.sum() - area)


def test_side_walls_appear_off_the_nadir(camera):
    far = Hexagon(-0.2, 0.1, 0.0, 0.04, 0.02)
    scene = Scene(objects=(far,), sensor=IDEAL_SENSOR)
    img = render_radiance(camera, scene)
    side = np.all(np.abs(img - np.array(far.side_bgr) * 1.0) < 25, axis=2)
    assert side.sum() > 200  # a band of side wall is seen


def test_objects_move_with_their_velocity():
    h = Hexagon(0.0, 0.0, 0.0, 0.05, velocity_m_s=(0.0, 0.021))
    assert h.at(2.0).y_m == pytest.approx(0.042)


@pytest.mark.parametrize("radius", [0.02, 0.08])
def test_radius_outside_the_gripper_range_is_an_error(radius):
    with pytest.raises(VisionInputError, match="35-65 mm"):
        Hexagon(0.0, 0.0, 0.0, radius)
