import numpy as np

from tpmgen.vision.repeatability import TARGETS, run_moving, run_stationary


def test_stationary_trials_meet_the_position_target(cell):
    res = run_stationary(cell, 4, np.random.default_rng(7))
    assert res["found"] == 4
    assert max(res["max_err_x_m"], res["max_err_y_m"]) <= TARGETS["max_err_xy_m"]
    assert res["max_err_angle_deg"] < 0.2
    assert res["var_err_x_m"] <= res["max_err_x_m"] ** 2


def test_moving_object_prediction_after_20_cm(cell):
    res = run_moving(cell, np.random.default_rng(8), window_s=1.5)
    assert res["tracked_frames"] == res["frames"] - 1  # tracking mode after the first frame
    assert abs(res["velocity_m_s"][1] - res["velocity_true_m_s"][1]) < 5e-5
    assert res["pred_err_m"] <= TARGETS["moving_pred_err_m"]
