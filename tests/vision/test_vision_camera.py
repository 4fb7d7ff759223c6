import cv2
import numpy as np
import pytest

from tpmgen.vision.camera import Camera, default_camera
from tpmgen.vision.errors import VisionInputError


def test_projection_matches_opencv(camera, rng):
    pts = np.c_[rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.2, 0.2, 50), rng.uniform(0, 0.05, 50)]
    ref = cv2.projectPoints(pts, camera.rvec, camera.translation, camera.camera_matrix, camera.dist_coeffs)[0]
    np.testing.assert_allclose(camera.project(pts), ref.reshape(-1, 2), atol=1e-9)


def test_undistortion_inverts_the_lens_model(camera, rng):
    u = rng.uniform(0, camera.width - 1, 1000)
    v = rng.uniform(0, camera.height - 1, 1000)
    x, y = camera.pixel_to_normalized(u, v)
    u2, v2 = camera.normalized_to_pixel(x, y)
    assert np.max(np.hypot(u2 - u, v2 - v)) < 1e-8


def test_pixel_world_round_trip_with_height(camera):
    for h in (0.0, 0.02):
        u, v = camera.world_to_pixel(0.12, -0.07, h)
        x, y = camera.pixel_to_world(u, v, h)
        assert abs(x - 0.12) < 1e-10 and abs(y + 0.07) < 1e-10
    # the same pixel seen on a plane 20 mm higher is a different ground point: height matters
    u, v = camera.world_to_pixel(0.12, -0.07, 0.02)
    x0, y0 = camera.pixel_to_world(u, v, 0.0)
    assert np.hypot(x0 - 0.12, y0 + 0.07) > 0.003


def test_default_camera_looks_down_the_belt(camera):
    # belt +y (direction of travel) runs down the image (+v)
    _, v0 = camera.world_to_pixel(0.0, 0.0)
    _, v1 = camera.world_to_pixel(0.0, 0.05)
    assert v1 > v0 + 50
    assert camera.center_m[2] == pytest.approx(0.55)


def test_bad_camera_parameters_are_errors():
    k = np.diag([900.0, 900.0, 1.0])
    with pytest.raises(VisionInputError):
        Camera(640, 480, k, rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(VisionInputError):
        Camera(640, 480, np.diag([-1.0, 900.0, 1.0]))
    with pytest.raises(VisionInputError):
        default_camera(height_m=0.0)
