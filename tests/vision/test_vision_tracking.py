import numpy as np
import pytest

from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.matching import Detection
from tpmgen.vision.tracking import Tracker


def _det(t, x, y, angle=10.0, found=True):
    return Detection(found, 0.0, 0.0, x, y, angle, 0.99, "full", t, 60.0)


def test_least_squares_velocity_and_prediction():
    rng = np.random.default_rng(0)
    tr = Tracker(window=50)
    for k in range(40):
        t = 0.1 * k
        tr.add(_det(t, 0.01 + 0.0001 * t + rng.normal(0, 2e-5), -0.13 + 0.021 * t + rng.normal(0, 2e-5)))
    vel = tr.velocity()
    assert vel.vy == pytest.approx(0.021, abs=4 * vel.sigma_vy + 1e-9)
    assert vel.sigma_vy < 2e-5
    p = tr.predict(9.5238)
    assert p.y_m == pytest.approx(-0.13 + 0.2, abs=5e-4)
    assert p.angle_deg == pytest.approx(10.0)


def test_angle_mean_wraps_on_the_period():
    tr = Tracker()
    tr.add(_det(0.0, 0, 0, angle=59.9))
    tr.add(_det(0.1, 0, 0, angle=0.1))
    assert min(tr.predict(0.2).angle_deg, 60 - tr.predict(0.2).angle_deg) < 1e-6


def test_tracker_input_errors():
    tr = Tracker()
    with pytest.raises(VisionInputError):
        tr.add(_det(0.0, 0, 0, found=False))
    tr.add(_det(1.0, 0, 0))
    with pytest.raises(VisionInputError, match="increase"):
        tr.add(_det(1.0, 0, 0))
    with pytest.raises(VisionInputError, match="at least 2"):
        tr.velocity()
    with pytest.raises(VisionInputError):
        Tracker(window=1)
