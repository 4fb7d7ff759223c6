import json

import cv2
import numpy as np
import pytest

from tpmgen.cli import main
from tpmgen.vision.scene import Hexagon, Scene, render_scene


@pytest.fixture(scope="module")
def files(tmp_path_factory, cal_views, camera):
    d = tmp_path_factory.mktemp("vision_cli")
    views = []
    for i, img in enumerate(cal_views.images):
        p = d / f"grid{i}.png"
        cv2.imwrite(str(p), img)
        views.append(str(p))
    teach = Hexagon(float(camera.center_m[0]), float(camera.center_m[1]), 0.0, 0.05, 0.01)
    cv2.imwrite(str(d / "teach.png"), render_scene(camera, Scene(objects=(teach,)), rng=1))
    uv = camera.project(np.c_[teach.vertices(), np.full(6, 0.01)])
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 12
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 12
    target = Hexagon(0.08, 0.03, 21.0, 0.05, 0.01)
    cv2.imwrite(str(d / "scene.png"), render_scene(camera, Scene(objects=(target,)), rng=2))
    cv2.imwrite(str(d / "empty.png"), render_scene(camera, Scene(), rng=3))
    return {"dir": d, "views": views, "roi": f"{x0},{y0},{x1 - x0},{y1 - y0}", "target": target, "teach": teach}


def _run(capsys, argv):
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_calibrate_template_locate(files, capsys, truth_frame):
    d = files["dir"]
    rc, out, err = _run(capsys, ["vision", "calibrate", *files["views"], "--grid", "11x8", "--pitch-mm", "30",
                                 "--out", str(d / "cal.json"), "--json"])
    assert rc == 0, err
    cal = json.loads(out)
    assert cal["rms_reprojection_px"] < 0.1 and cal["views"] >= 3
    rc, out, err = _run(capsys, ["vision", "template", str(d / "teach.png"), "--roi", files["roi"],
                                 "--out", str(d / "hex.template"), "--json"])
    assert rc == 0, err
    assert json.loads(out)["symmetry"] == 6
    rc, out, err = _run(capsys, ["vision", "locate", str(d / "scene.png"), "--calib", str(d / "cal.json"),
                                 "--template", str(d / "hex.template"), "--height-mm", "10", "--json"])
    assert rc == 0, err
    det = json.loads(out)
    assert {"found", "x_m", "y_m", "angle_deg", "score", "u_px", "v_px"} <= set(det)
    xt, yt = truth_frame.from_belt(files["target"].x_m, files["target"].y_m)
    assert det["found"] and np.hypot(det["x_m"] - xt, det["y_m"] - yt) < 3e-4
    rel = truth_frame.angle_from_belt(21.0) - truth_frame.angle_from_belt(0.0)
    assert abs((det["angle_deg"] - rel + 30) % 60 - 30) < 0.2
    # nothing there: a clear result and exit 1, no traceback
    rc, out, err = _run(capsys, ["vision", "locate", str(d / "empty.png"), "--calib", str(d / "cal.json"),
                                 "--template", str(d / "hex.template"), "--json"])
    assert rc == 1 and json.loads(out)["found"] is False and "Traceback" not in err


@pytest.mark.parametrize("argv, needle", [
    (["vision", "template", "{dir}/missing.png", "--roi", "1,2,30,30"], "missing.png"),
    (["vision", "template", "{dir}/teach.png", "--roi", "1,2,30"], "--roi"),
    (["vision", "calibrate", "{dir}/empty.png", "--grid", "11x8", "--pitch-mm", "30"], "empty.png"),
    (["vision", "calibrate", "{dir}/empty.png", "--grid", "eleven", "--pitch-mm", "30"], "--grid"),
    (["vision", "locate", "{dir}/scene.png", "--calib", "{dir}/nocal.json", "--template", "x"], "nocal.json"),
    (["vision", "repeatability", "--trials", "0"], "--trials"),
])
def test_bad_input_exits_2_with_one_line(files, capsys, argv, needle):
    argv = [a.replace("{dir}", str(files["dir"])) for a in argv]
    rc, out, err = _run(capsys, argv)
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]


def test_repeatability_json(capsys):
    rc, out, err = _run(capsys, ["vision", "repeatability", "--trials", "2", "--no-moving", "--seed", "3", "--json"])
    res = json.loads(out)
    assert {"trials", "max_err_x_m", "max_err_y_m", "max_err_angle_deg", "var_err_x_m", "var_err_y_m",
            "var_err_angle_deg"} <= set(res)
    assert res["trials"] == 2 and res["found"] == 2
    assert rc == (0 if res["targets_met"] else 1)
    assert "trial 2/2" in err  # progress goes to stderr
