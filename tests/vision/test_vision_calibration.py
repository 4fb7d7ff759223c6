import numpy as np
import pytest

from tpmgen.vision.calibration import Calibration, calibrate
from tpmgen.vision.errors import GridNotFoundError, VisionInputError


def test_lens_model_is_recovered(calibration, camera):
    assert calibration.rms_reprojection_px < 0.1
    np.testing.assert_allclose(np.diag(calibration.camera.camera_matrix)[:2], np.diag(camera.camera_matrix)[:2],
                               rtol=3e-3)
    np.testing.assert_allclose(calibration.camera.camera_matrix[:2, 2], camera.camera_matrix[:2, 2], atol=2.0)
    np.testing.assert_allclose(calibration.camera.dist_coeffs[:2], camera.dist_coeffs[:2], atol=0.01)


@pytest.mark.parametrize("height_m", [0.0, 0.01])
def test_pixel_to_world_on_the_working_plane(calibration, camera, truth_frame, height_m):
    """Pixels of points across the reach map back to the grid frame within 0.1 mm."""
    xs, ys = np.meshgrid(np.linspace(-0.15, 0.15, 7), np.linspace(-0.12, 0.12, 5))
    u, v = camera.world_to_pixel(xs.ravel(), ys.ravel(), height_m)
    x, y = calibration.pixel_to_world(u, v, height_m)
    xt, yt = truth_frame.from_belt(xs.ravel(), ys.ravel())
    assert np.max(np.hypot(x - xt, y - yt)) < 1e-4
    if height_m:
        # ignoring the height would be wrong by millimetres off the nadir
        x0, y0 = calibration.pixel_to_world(u, v, 0.0)
        assert np.max(np.hypot(x0 - xt, y0 - yt)) > 2e-3


def test_world_frame_is_the_first_views_grid(calibration, truth_frame, cal_views):
    # the first dot in OpenCV's order is the origin, the next one is 30 mm along +x
    u, v = calibration.image_points[0][:2].T
    x, y = calibration.pixel_to_world(u, v)
    np.testing.assert_allclose([x[0], y[0]], [0.0, 0.0], atol=1e-4)
    np.testing.assert_allclose([x[1], y[1]], [0.03, 0.0], atol=1e-4)


def test_save_and_load(calibration, tmp_path):
    path = tmp_path / "cal.json"
    calibration.save(path)
    back = Calibration.load(path)
    np.testing.assert_allclose(back.camera.camera_matrix, calibration.camera.camera_matrix)
    assert back.pixel_to_world(640.0, 360.0, 0.005) == pytest.approx(calibration.pixel_to_world(640.0, 360.0, 0.005))
    (tmp_path / "bad.json").write_text("{\"format\": \"other\"}")
    with pytest.raises(VisionInputError, match="bad.json"):
        Calibration.load(tmp_path / "bad.json")
    with pytest.raises(VisionInputError, match="not found"):
        Calibration.load(tmp_path / "missing.json")


def test_grid_not_found_and_too_few_views(cal_views):
    blank = np.full_like(cal_views.images[0], 128)
    with pytest.raises(GridNotFoundError, match="first image"):
        calibrate([blank] + cal_views.images[1:3], (11, 8), 0.03)
    with pytest.raises(GridNotFoundError, match="at least 3 views"):
        calibrate([cal_views.images[0], blank, blank], (11, 8), 0.03, names=["a.png", "b.png", "c.png"])
    with pytest.raises(GridNotFoundError, match="b.png"):
        calibrate([cal_views.images[0], blank, blank], (11, 8), 0.03, names=["a.png", "b.png", "c.png"])
    with pytest.raises(VisionInputError, match="pitch"):
        calibrate(cal_views.images, (11, 8), -1.0)
