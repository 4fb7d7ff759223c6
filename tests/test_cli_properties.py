"""Property tests over the command line's inputs: whatever a user gives, tpmgen answers with
an exit code of the contract (0, 1, 2; 70 only for a bug) and never a traceback.

Rig files and images go through the command line in-process; trajectory and calibration
files through the readers the commands use (a valid trajectory would start a simulation),
where the property is the same: a TpmError (exit 2) or a value, nothing else. Flags are
checked at the parser: a value outside its documented limit is a usage error (exit 2).
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.rigtext import edit_rig
from tpmgen import limits
from tpmgen.cli import build_parser, main
from tpmgen.config import default_rig_text, iter_fields, load_rig
from tpmgen.errors import TpmError

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                           HealthCheck.function_scoped_fixture])
KEYS = [path for path, *_ in iter_fields(load_rig())]
WORK = Path(tempfile.mkdtemp(prefix="tpmgen-props-"))


def _toml_value():
    scalars = st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).map(lambda v: "nan" if math.isnan(v) else
                                                           ("inf" if v == math.inf else ("-inf" if v == -math.inf
                                                                                         else repr(v)))),
        st.integers(min_value=-10**30, max_value=10**30).map(str),
        st.sampled_from(["true", "false", '""', '"x"', "[]", "{}", "1e308", "-1e308", "1e-320", "0", "-0.0"]),
        st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=20).map(json.dumps),
    )
    return st.one_of(scalars, st.lists(scalars, max_size=5).map(lambda xs: "[" + ", ".join(xs) + "]"))


def _run(argv, capsys):
    try:
        rc = main(argv)                 # any other exception escaping here fails the test: a traceback
    except SystemExit as exc:           # argparse: usage, then one error line
        rc = exc.code
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def _assert_contract(rc, out, err, allowed=(0, 1, 2)):
    assert rc in allowed, (rc, err)
    assert "Traceback" not in err
    if rc == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        errors = [ln for ln in lines if "error:" in ln]
        assert len(errors) == 1 and errors[0] == lines[-1], err
        assert lines[0].startswith("tpmgen: error: ") or lines[0].startswith("usage:"), err


@SETTINGS
@given(edits=st.lists(st.tuples(st.sampled_from(KEYS), st.one_of(st.none(), _toml_value())), min_size=1, max_size=4))
def test_rig_check_keeps_the_contract(edits, capsys):
    text = default_rig_text()
    for key, value in edits:
        table, name = key.rsplit(".", 1)
        text = edit_rig(text, table, name, value)
    path = WORK / "prop_rig.toml"
    path.write_text(text)
    rc, out, err = _run(["rig", "check", str(path)], capsys)
    _assert_contract(rc, out, err, allowed=(0, 2))
    rc_json, out_json, err_json = _run(["rig", "check", "--json", str(path)], capsys)
    report = json.loads(out_json)
    assert rc_json == rc and report["ok"] == (rc == 0) and (len(report["problems"]) > 0) == (rc == 2)
    assert "Traceback" not in err_json


@SETTINGS
@given(text=st.one_of(st.text(max_size=300), st.binary(max_size=300).map(lambda b: b.decode("latin-1"))))
def test_rig_check_of_any_text(text, capsys):
    path = WORK / "prop_any.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    rc, out, err = _run(["rig", "check", str(path)], capsys)
    _assert_contract(rc, out, err, allowed=(2,))


def _literal(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(_literal(x) for x in v) + "]"


def _toml(data: dict) -> str:
    """TOML text of a trajectory-like dict: scalars and arrays, and arrays of tables."""
    head, tables = [], []
    for key, value in data.items():
        if isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
            for table in value:
                tables.append(f"[[{key}]]")
                tables.extend(f"{k} = {_literal(v)}" for k, v in table.items())
        else:
            head.append(f"{key} = {_literal(value) if not (isinstance(value, list) and not value) else '[]'}")
    return "\n".join(head + tables) + "\n"


_number = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20),
                    st.sampled_from([1e308, -1e308, 1e-300, 0.0, -0.666, 0.15]), st.booleans(), st.text(max_size=3))
_vector = st.one_of(st.lists(_number, min_size=0, max_size=4), _number)
_segment = st.dictionaries(st.sampled_from(["to", "duration_s", "extra"]),
                           st.one_of(_vector, _number), min_size=0, max_size=3)


@SETTINGS
@given(data=st.dictionaries(st.sampled_from(["start", "segment", "other"]),
                            st.one_of(_vector, st.lists(_segment, max_size=4)), max_size=3))
def test_trajectory_files_give_a_path_or_a_tpm_error(data):
    from tpmgen import trajectory

    path = WORK / "prop_traj.toml"
    path.write_text(_toml(data))
    try:
        p = trajectory.load(str(path))
        p.check(load_rig())
    except TpmError:
        pass


def _good_cal() -> dict:
    from tpmgen.vision.calibration import Calibration
    from tpmgen.vision.camera import default_camera

    return Calibration(camera=default_camera(), grid=(11, 8), pitch_m=0.03, rms_reprojection_px=0.05).to_dict()


_json_value = st.recursive(st.one_of(st.none(), st.booleans(), st.floats(allow_nan=False), st.integers(-10**12, 10**12),
                                     st.text(max_size=5)),
                           lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                   st.dictionaries(st.text(max_size=4), inner, max_size=3)),
                           max_leaves=10)
CAL_KEYS = ["grid", "pitch_m", "rms_reprojection_px", "per_view_rms_px", "images", "skipped", "camera",
            "camera.image_size", "camera.camera_matrix", "camera.dist_coeffs", "camera.rotation", "camera.translation_m"]


@SETTINGS
@given(edits=st.lists(st.tuples(st.sampled_from(CAL_KEYS), st.one_of(st.just("<delete>"), _json_value)),
                      min_size=1, max_size=3))
def test_calibration_files_give_a_calibration_or_a_tpm_error(edits):
    from tpmgen.vision.calibration import Calibration

    cal = _good_cal()
    for key, value in edits:
        holder, name = (cal.get("camera"), key.split(".")[1]) if key.startswith("camera.") else (cal, key)
        if not isinstance(holder, dict):
            continue
        if value == "<delete>":
            holder.pop(name, None)
        else:
            holder[name] = value
    path = WORK / "prop_cal.json"
    path.write_text(json.dumps(cal))
    try:
        loaded = Calibration.load(path)
    except TpmError:
        return
    # accepted: then it must be usable
    u, v = loaded.world_to_pixel(0.0, 0.0)
    assert math.isfinite(u) and math.isfinite(v)


@pytest.fixture(scope="module")
def good_png() -> bytes:
    import cv2
    import numpy as np

    img = np.zeros((90, 90, 3), np.uint8)
    img[30:60, 30:60] = 255
    return cv2.imencode(".png", img)[1].tobytes()


@SETTINGS
@given(cut=st.integers(0, 2000), flips=st.lists(st.tuples(st.integers(0, 2000), st.integers(0, 255)), max_size=6),
       roi=st.tuples(st.integers(-100, 200), st.integers(-100, 200), st.integers(-10, 200), st.integers(-10, 200)))
def test_vision_template_on_damaged_images(good_png, cut, flips, roi, capsys):
    data = bytearray(good_png[:cut] if cut < len(good_png) else good_png)
    for pos, byte in flips:
        if pos < len(data):
            data[pos] = byte
    path = WORK / "prop.png"
    path.write_bytes(bytes(data))
    rc, out, err = _run(["vision", "template", str(path), "--roi=" + ",".join(map(str, roi)),
                         "--out", str(WORK / "prop.template")], capsys)
    _assert_contract(rc, out, err, allowed=(0, 2))


FLAGS = {
    ("robustness",): {"--runs": limits.MAX_RUNS, "--jobs": limits.MAX_JOBS, "--seed": limits.MAX_SEED,
                      "--spread": 0.95},
    ("verify",): {"--cases": limits.MAX_VERIFY_CASES},
    ("simulate", "square"): {"--seed": limits.MAX_SEED},
    ("pick-place",): {"--runs": limits.MAX_RUNS, "--seed": limits.MAX_SEED, "--belt-speed": 1.0},
    ("vision", "repeatability"): {"--seed": limits.MAX_SEED},
}


@SETTINGS
@given(cmd=st.sampled_from(sorted(FLAGS)), data=st.data())
def test_flags_outside_their_limits_are_usage_errors(cmd, data, capsys):
    flag = data.draw(st.sampled_from(sorted(FLAGS[cmd])))
    text = data.draw(st.one_of(st.integers(-10**25, 10**25).map(str), st.floats().map(repr),
                               st.sampled_from(["nan", "inf", "-1", "0", "1e12", "", "x", "0x10"])))
    parser = build_parser()
    try:
        args = parser.parse_args([*cmd, flag, text])
    except SystemExit as exc:
        assert exc.code == 2
        err = capsys.readouterr().err
        assert "error:" in err.splitlines()[-1] and flag in err.splitlines()[-1]
        return
    value = getattr(args, flag.lstrip("-").replace("-", "_"))
    assert isinstance(value, (int, float)) and math.isfinite(value)
    assert value <= FLAGS[cmd][flag]
    assert value >= 0 and not (flag in ("--runs", "--jobs", "--cases") and value < 1)
