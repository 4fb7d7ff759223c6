"""Quintic segments, the built-in paths, trajectory files and the reachability check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpmgen import config, trajectory as tr
from tpmgen.errors import TrajectoryError
from tpmgen.reference.kinematics import kinematics


@pytest.fixture(scope="module")
def rig():
    return config.load_rig()


# --------------------------------------------------------------------------- quintic


def test_quintic_boundary_conditions():
    s, ds, dds, ddds = tr.quintic(np.array([0.0, 1.0]))
    assert s.tolist() == [0.0, 1.0]
    assert ds.tolist() == [0.0, 0.0]
    assert dds.tolist() == [0.0, 0.0]
    # symmetric about the middle, peak rate 15/8
    s_mid, ds_mid, dds_mid, _ = tr.quintic(0.5)
    assert s_mid == pytest.approx(0.5, abs=1e-15)
    assert ds_mid == pytest.approx(tr.QUINTIC_PEAK_RATE, abs=1e-15)
    assert dds_mid == pytest.approx(0.0, abs=1e-13)


def test_quintic_derivatives_are_derivatives():
    tau = np.linspace(0.05, 0.95, 19)
    h = 1e-5
    for k in range(3):
        lo, hi, mid = tr.quintic(tau - h)[k], tr.quintic(tau + h)[k], tr.quintic(tau)[k + 1]
        np.testing.assert_allclose((hi - lo) / (2 * h), mid, atol=1e-6)


@pytest.mark.parametrize("name", ["square", "star"])
def test_path_stops_at_every_corner(name):
    path = tr.builtin(name)
    t0 = path.segment_start_times_s
    for side in (-1e-12, 0.0):   # end of one segment, start of the next
        p, v, a, _ = path.cartesian(t0 + side)
        np.testing.assert_allclose(p, path.corners, atol=1e-9)
        np.testing.assert_allclose(v, 0.0, atol=1e-9)
        np.testing.assert_allclose(a, 0.0, atol=1e-9)


def test_cartesian_derivatives_match_finite_differences():
    path = tr.builtin("square")
    t = np.linspace(0.1, 8.9, 300)
    t = t[np.min(np.abs(t[:, None] - path.segment_start_times_s[None, :]), axis=1) > 1e-3]
    h = 1e-5
    for k in range(3):
        lo, hi = path.cartesian(t - h)[k], path.cartesian(t + h)[k]
        np.testing.assert_allclose((hi - lo) / (2 * h), path.cartesian(t)[k + 1], atol=2e-6)


def test_square_and_star_geometry():
    sq = tr.builtin("square")
    assert sq.start == (0.0, 0.0, -0.666)
    assert sq.duration_s == pytest.approx(9.0)
    edges = np.diff(sq.corners[1:], axis=0)
    np.testing.assert_allclose(np.linalg.norm(edges, axis=1), 0.30, atol=1e-12)
    np.testing.assert_allclose(sq.corners[-1], sq.corners[1])
    st = tr.builtin("star")
    assert st.duration_s == pytest.approx(13.0)
    # The five star points lie on a 0.1 m circle, 144 deg apart in visiting order.
    pts = st.corners[1:6, :2]
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 0.10, atol=1e-3)
    ang = np.degrees(np.arctan2(pts[:, 1], pts[:, 0])) % 360
    np.testing.assert_allclose(np.diff(ang) % 360, 144.0, atol=0.5)
    np.testing.assert_allclose(st.corners[-1], st.corners[1])


def test_hold_after_the_end_and_before_the_start(rig):
    path = tr.builtin("star")
    p, v, a, j = path.cartesian(np.array([-1.0, path.duration_s + 0.5, 100.0]))
    np.testing.assert_allclose(p[0], path.start)
    np.testing.assert_allclose(p[1:], [path.corners[-1]] * 2)
    for x in (v, a, j):
        assert np.all(x == 0.0)
    refs = path.joint_references(rig, np.array([path.duration_s, path.duration_s + 0.5, 50.0]))
    np.testing.assert_allclose(refs[1:, :, 0], refs[:1, :, 0].repeat(2, axis=0), atol=1e-12)
    assert np.all(refs[1:, :, 1:] == 0.0)


def test_cartesian_shapes():
    path = tr.builtin("square")
    p, v, a, j = path.cartesian(1.0)
    assert p.shape == v.shape == a.shape == j.shape == (3,)
    p, *_ = path.cartesian(np.zeros((4, 5)))
    assert p.shape == (4, 5, 3)


# --------------------------------------------------------------------------- joint references


def test_joint_positions_are_inverse_kinematics(rig):
    path = tr.builtin("square")
    t = np.linspace(0.0, path.duration_s, 400)
    refs = path.joint_references(rig, t)
    assert refs.shape == (400, 3, 4)
    kin = kinematics(rig)
    np.testing.assert_allclose(refs[:, :, 0], kin.ik(path.cartesian(t)[0]), atol=1e-12)
    # and forward kinematics of them returns the Cartesian reference
    np.testing.assert_allclose(kin.fk(refs[:, :, 0]), path.cartesian(t)[0], atol=1e-10)


@pytest.mark.parametrize("name", ["square", "star"])
def test_joint_rates_match_finite_differences(rig, name):
    path = tr.builtin(name)
    t = np.linspace(0.05, path.duration_s - 0.05, 500)
    # jerk jumps at segment joints: keep the stencil inside one segment
    t = t[np.min(np.abs(t[:, None] - path.segment_start_times_s[None, :]), axis=1) > 1e-3]
    h = 1e-5
    lo, mid, hi = (path.joint_references(rig, t + d) for d in (-h, 0.0, h))
    fd = (hi - lo) / (2 * h)
    scale = np.abs(mid).max(axis=0)  # (3, 4) per actuator and derivative
    for k in range(3):
        err = np.abs(fd[:, :, k] - mid[:, :, k + 1]).max(axis=0)
        assert np.all(err <= 1e-6 * np.maximum(scale[:, k + 1], 1e-3)), (k, err, scale[:, k + 1])
    # the rates are not trivially zero
    assert np.all(scale[:, 1:] > 1e-2)


def test_joint_references_are_at_rest_at_corners(rig):
    path = tr.builtin("square")
    refs = path.joint_references(rig, path.segment_start_times_s)
    np.testing.assert_allclose(refs[:, :, 1:3], 0.0, atol=1e-9)


# --------------------------------------------------------------------------- check


@pytest.mark.parametrize("name", ["square", "star"])
def test_builtin_paths_keep_30_mm_margin(rig, name):
    m = tr.builtin(name).check(rig)
    assert np.all(m.to_zero_m >= 0.030), m.as_dict()
    assert np.all(m.to_end_m >= 0.030), m.as_dict()


def test_check_density_is_enough(rig):
    """Margins from the check's sampling agree with 20x denser sampling to well under 1 um."""
    path = tr.builtin("square")
    m = path.margins(rig)
    t = np.linspace(0.0, path.duration_s, 20 * m.samples)
    q = kinematics(rig).ik(path.cartesian(t)[0])
    dense_lo = q.min(axis=0)
    dense_hi = (rig.geometry.stroke_m - q).min(axis=0)
    assert np.all(m.to_zero_m - dense_lo <= 1e-7)
    assert np.all(m.to_end_m - dense_hi <= 1e-7)
    assert np.all(m.to_zero_m >= dense_lo - 1e-12)


def test_straight_line_leaving_the_stroke_between_inside_corners(rig):
    """Both ends in the stroke, the middle of the line out of it: corners alone would pass."""
    a, b = (-0.357, 0.03, -0.498), (0.142, -0.287, -0.486)
    kin = kinematics(rig)
    for p in (a, b):
        q = kin.ik(np.array(p))
        assert np.all((q > 0) & (q < rig.geometry.stroke_m))
    path = tr.Path(a, (tr.Segment(b, 2.0),), name="line.toml")
    with pytest.raises(TrajectoryError) as info:
        path.check(rig)
    msg = str(info.value)
    assert "line.toml" in msg and "segment[1]" in msg and "actuator 3" in msg
    assert "t = " in msg and "by up to 33.8" in msg and "beyond the 500 mm stroke" in msg


def test_unreachable_pose_is_named(rig):
    path = tr.Path((0.0, 0.0, -0.666), (tr.Segment((0.0, 0.0, -0.60), 1.0), tr.Segment((0.0, 0.0, -0.9), 2.0)),
                   name="deep.toml")
    with pytest.raises(TrajectoryError, match=r"deep.toml: segment\[2\] at t = .* s: .* out of reach"):
        path.check(rig)
    with pytest.raises(TrajectoryError, match="unreachable"):
        path.joint_references(rig, np.array([0.5, 2.9]))


def test_above_base_is_rejected(rig):
    path = tr.Path((0.0, 0.0, -0.666), (tr.Segment((0.0, 0.0, 0.1), 1.0),), name="up.toml")
    with pytest.raises(TrajectoryError, match=r"segment\[1\].*z >= 0"):
        path.check(rig)


# --------------------------------------------------------------------------- files

GOOD = """
start = [0.0, 0.0, -0.666]          # m, platform centre
[[segment]]
to = [-0.15, 0.15, -0.60]           # m
duration_s = 3.0                    # straight line, quintic time scaling
[[segment]]
to = [0.15, 0.15, -0.60]
duration_s = 1.5
"""


def write(tmp_path, text, name="traj.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def test_file_round_trip(tmp_path, rig):
    path = tr.Path.from_file(write(tmp_path, GOOD))
    assert path.start == (0.0, 0.0, -0.666)
    assert [s.to for s in path.segments] == [(-0.15, 0.15, -0.6), (0.15, 0.15, -0.6)]
    assert path.duration_s == 4.5
    # same as the first two segments of the built-in square
    sq = tr.builtin("square")
    t = np.linspace(0, 4.5, 50)
    np.testing.assert_array_equal(path.cartesian(t)[0], sq.cartesian(t)[0])
    path.check(rig)
    assert tr.load(str(tmp_path / "traj.toml")) == path
    assert tr.load("square") == sq


def _seg(to="[0.0, 0.0, -0.6]", dur="1.0", extra=""):
    return f"[[segment]]\nto = {to}\nduration_s = {dur}\n{extra}"


START = "start = [0.0, 0.0, -0.666]\n"
BAD_FILES = {
    "syntax": ("start = [0.0, 0.0\n", "TOML syntax", None),
    "unknown top key": (START + "speed = 3\n" + _seg(), "speed", "3"),
    "unknown segment key": (START + _seg(extra="velocity = 2.0\n"), "segment[1].velocity", "2.0"),
    "missing start": (_seg(), "start", "missing"),
    "missing segments": (START, "segment", "missing"),
    "no segments": (START + "segment = []\n", "segment", "no segments"),
    "segment not a table": (START + "segment = [1, 2]\n", "segment", "[1, 2]"),
    "missing to": (START + "[[segment]]\nduration_s = 1.0\n", "segment[1].to", "missing"),
    "missing duration": (START + _seg() + "[[segment]]\nto = [0.1, 0.0, -0.6]\n", "segment[2].duration_s",
                         "missing"),
    "start short": ("start = [0.0, -0.666]\n" + _seg(), "start", "[0.0, -0.666]"),
    "to long": (START + _seg(to="[0.0, 0.0, -0.6, 1.0]"), "segment[1].to", "[0.0, 0.0, -0.6, 1.0]"),
    "start not array": ("start = 0.5\n" + _seg(), "start", "0.5"),
    "to string element": (START + _seg(to='[0.0, "a", -0.6]'), "segment[1].to", "'a'"),
    "to bool element": (START + _seg(to="[0.0, true, -0.6]"), "segment[1].to", "True"),
    "to nan": (START + _seg(to="[nan, 0.0, -0.6]"), "segment[1].to", "nan"),
    "start inf": ("start = [0.0, inf, -0.666]\n" + _seg(), "start", "inf"),
    "duration zero": (START + _seg() + _seg(dur="0.0"), "segment[2].duration_s", "0.0"),
    "duration negative": (START + _seg(dur="-1.5"), "segment[1].duration_s", "-1.5"),
    "duration string": (START + _seg(dur='"3 s"'), "segment[1].duration_s", "'3 s'"),
    "duration inf": (START + _seg(dur="inf"), "segment[1].duration_s", "inf"),
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
def test_malformed_files(tmp_path, kind):
    text, key, value = BAD_FILES[kind]
    f = write(tmp_path, text, "bad.toml")
    with pytest.raises(TrajectoryError) as info:
        tr.Path.from_file(f)
    msg = str(info.value)
    assert str(f) in msg
    assert key in msg
    if value is not None:
        assert value in msg, msg
    assert "\n" not in msg.strip() or kind == "syntax"


def test_missing_file_and_unknown_builtin(tmp_path):
    with pytest.raises(TrajectoryError, match="no such file"):
        tr.load(tmp_path / "nope.toml")
    with pytest.raises(TrajectoryError, match="unknown built-in"):
        tr.builtin("circle")


def test_unreachable_file_fails_at_check(tmp_path, rig):
    text = START + _seg(to="[-0.15, 0.15, -0.60]", dur="3.0") + _seg(to="[0.40, 0.15, -0.60]", dur="2.0")
    path = tr.Path.from_file(write(tmp_path, text, "far.toml"))
    with pytest.raises(TrajectoryError, match=r"far.toml: segment\[2\].*actuator \d"):
        path.check(rig)


def test_margins_report(rig):
    m = tr.builtin("square").margins(rig)
    d = m.as_dict()
    assert set(d) >= {"to_zero_m", "to_end_m", "min_m", "t_to_zero_s", "t_to_end_s", "samples"}
    assert len(d["min_m"]) == 3
    # actuators 2 and 3 are symmetric about the x axis on the square
    assert math.isclose(d["min_m"][1], d["min_m"][2], abs_tol=1e-9)
