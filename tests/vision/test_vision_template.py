import numpy as np
import pytest
from skimage import data

from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.scene import Hexagon, Scene, render_scene
from tpmgen.vision.template import Template


@pytest.fixture(scope="module")
def hexagon_frame(camera):
    hexagon = Hexagon(0.0, -0.077, 20.0, 0.045, 0.0)
    image = render_scene(camera, Scene(objects=(hexagon,)), rng=3)
    uv = camera.project(np.c_[hexagon.vertices(), np.zeros(6)])
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 10
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 10
    # the centroid of the projected outline (perspective moves it off the projected centre)
    v = hexagon.vertices()
    t = np.linspace(0, 1, 200, endpoint=False)[:, None]
    outline = np.vstack([v[k] + t * (v[(k + 1) % 6] - v[k]) for k in range(6)])
    p = camera.project(np.c_[outline, np.zeros(len(outline))])
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    c = x * yn - xn * y
    a = c.sum() / 2
    centroid = (((x + xn) * c).sum() / (6 * a), ((y + yn) * c).sum() / (6 * a))
    return image, (int(x0), int(y0), int(x1 - x0), int(y1 - y0)), centroid


def test_hexagon_features(hexagon_frame):
    image, roi, (u, v) = hexagon_frame
    tpl = Template.from_image(image, roi)
    f = tpl.features
    assert f.kind == "object" and f.polarity == 1
    assert f.symmetry == 6 and f.period_deg == 60.0
    # the reference point is the object's image centroid (to a small fraction of a pixel)
    assert np.hypot(roi[0] + f.reference_px[0] - u, roi[1] + f.reference_px[1] - v) < 0.1


def test_photo_patch_is_a_patch_without_symmetry():
    tpl = Template.from_image(data.camera(), (180, 60, 120, 120))
    assert tpl.features.kind == "patch" and tpl.features.symmetry == 1
    assert tpl.features.reference_px == (59.5, 59.5)


def test_save_load_round_trip(hexagon_frame, tmp_path):
    image, roi, _ = hexagon_frame
    tpl = Template.from_image(image, roi, source="frame.png")
    tpl.save(tmp_path / "hex.template")
    back = Template.load(tmp_path / "hex.template")
    np.testing.assert_array_equal(back.image, tpl.image)
    assert back.roi == tpl.roi and back.features.symmetry == 6
    assert back.features.reference_px == pytest.approx(tpl.features.reference_px)
    with pytest.raises(VisionInputError, match="not found"):
        Template.load(tmp_path / "nothing")


@pytest.mark.parametrize("roi, match", [((1200, 600, 200, 200), "not inside"), ((10, 10, 5, 50), "smaller"),
                                        ((0, 0, 40, 40), "flat")])
def test_bad_rois(roi, match):
    image = np.zeros((720, 1280, 3), np.uint8)
    image[300:, :] = 200
    with pytest.raises(VisionInputError, match=match):
        Template.from_image(image, roi)
