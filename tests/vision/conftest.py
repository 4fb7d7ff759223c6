"""Shared, session-wide fixtures for the vision tests (rendering is the slow part)."""

import numpy as np
import pytest

from tpmgen.vision.calibration import calibrate
from tpmgen.vision.camera import default_camera
from tpmgen.vision.dotgrid import DotGrid, grid_frame, render_calibration_views
from tpmgen.vision.repeatability import build_cell


@pytest.fixture(scope="session")
def camera():
    return default_camera()


@pytest.fixture(scope="session")
def grid():
    return DotGrid(11, 8, 0.03)


@pytest.fixture(scope="session")
def cal_views(camera, grid):
    return render_calibration_views(camera, grid, n_views=6, seed=11)


@pytest.fixture(scope="session")
def calibration(cal_views, grid):
    return calibrate(cal_views.images, (grid.cols, grid.rows), grid.pitch_m)


@pytest.fixture(scope="session")
def truth_frame(cal_views, calibration):
    return grid_frame(cal_views, calibration.image_points[0])


@pytest.fixture(scope="session")
def cell():
    return build_cell(seed=5, n_views=6)


@pytest.fixture()
def rng():
    return np.random.default_rng(1234)
