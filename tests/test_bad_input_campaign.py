"""A campaign of bad inputs against the command line, by class.

Each case is a command that must be rejected: exit 2, one line naming what was wrong (the
last line of stderr; argparse's usage block may precede it), nothing on stdout, no
traceback, no warning from a library, within a time limit and under 500 MB of resident
memory. Cases that could hang or allocate run in a child process with its peak RSS read
from wait4(); the rest run in-process through ``tpmgen.cli.main`` (fast).
"""

from __future__ import annotations

import json
import os
import resource
import signal
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import pytest

from tests.rigtext import edit_rig
from tpmgen.config import default_rig_text, iter_fields, load_rig

RSS_LIMIT_BYTES = 500 * 1024 * 1024
CHILD_TIMEOUT_S = 90.0
CHILD_ADDRESS_SPACE = 6 * 1024**3      # protects the machine; a case that needs more fails anyway


# --------------------------------------------------------------------------- fixtures (files)


def _png(width: int, height: int, pixels: bytes | None = None, truncate: int | None = None) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)       # 8-bit grey
    if pixels is None:
        pixels = b"".join(b"\x00" + bytes(width) for _ in range(min(height, 64)))
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(pixels)) + chunk(b"IEND", b"")
    return data[:truncate] if truncate else data


def _good_png(size: int = 120) -> bytes:
    rows = []
    for y in range(size):
        rows.append(b"\x00" + bytes(255 if size // 3 < x < 2 * size // 3 and size // 3 < y < 2 * size // 3 else 0
                                    for x in range(size)))
    return _png(size, size, b"".join(rows))


def _jpeg_header(width: int, height: int) -> bytes:
    """A JPEG whose frame header claims width x height, then nothing."""
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, height, width, 1) + b"\x01\x11\x00"
    return b"\xff\xd8" + b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00" + sof


def _good_calibration() -> dict:
    from tpmgen.vision.calibration import Calibration
    from tpmgen.vision.camera import default_camera

    cal = Calibration(camera=default_camera(), grid=(11, 8), pitch_m=0.03, rms_reprojection_px=0.05)
    return cal.to_dict()


@pytest.fixture(scope="module")
def work():
    d = Path(tempfile.mkdtemp(prefix="tpmgen-campaign-"))
    rig = default_rig_text()
    (d / "rig_ok.toml").write_text(rig)
    (d / "regular_file").write_text("not a folder\n")
    (d / "a_dir").mkdir()
    os.mkfifo(d / "fifo")
    (d / "good.png").write_bytes(_good_png())
    good = (d / "good.png").read_bytes()
    (d / "trunc.png").write_bytes(good[: len(good) // 2])
    (d / "trunc_header.png").write_bytes(good[:20])
    (d / "bomb.png").write_bytes(_png(60000, 60000))
    (d / "bomb_wide.png").write_bytes(_png(2**31 - 1, 1))
    (d / "bomb.jpg").write_bytes(_jpeg_header(60000, 60000))
    import cv2
    import numpy as np

    img = np.zeros((120, 160, 3), np.uint8)
    img[40:80, 50:110] = 255
    ok, jpg = cv2.imencode(".jpg", img)
    (d / "trunc.jpg").write_bytes(jpg.tobytes()[: len(jpg) // 2])
    (d / "empty.png").write_bytes(b"")
    (d / "text.png").write_text("hello, not an image\n")
    # 12 MB rig and trajectory files
    (d / "huge_rig.toml").write_text(rig + "\n[extra]\nv = [" + ",".join(["1"] * 6_000_000) + "]\n")
    (d / "huge_traj.toml").write_text("start = [0.0, 0.0, -0.666]\n" + "#" * 12_000_000 + "\n")
    (d / "deep.toml").write_text("a = " + "[" * 200_000 + "]" * 200_000 + "\n")
    cal = _good_calibration()
    (d / "cal_ok.json").write_text(json.dumps(cal))
    (d / "deep.json").write_text("[" * 200_000 + "]" * 200_000)
    (d / "huge.json").write_text('{"format": "' + "x" * 12_000_000 + '"}')
    # template: a folder with a metadata file of wrong types
    t = d / "bad.template"
    t.mkdir()
    cv2.imwrite(str(t / "template.png"), np.zeros((20, 20), np.uint8))
    cv2.imwrite(str(t / "support.png"), np.zeros((20, 20), np.uint8))
    (t / "template.json").write_text(json.dumps({"format": "tpmgen-vision-template", "version": 1, "kind": "x",
                                                 "reference_px": "ab", "symmetry": "six", "polarity": None,
                                                 "radius_px": [], "roi": [1, 2]}))
    from tpmgen.cli import main

    assert main(["vision", "template", str(d / "good.png"), "--roi", "30,30,60,60", "--out", str(d / "good.template")]) == 0
    (d / "immutable").mkdir()
    (d / "immutable_out").mkdir()
    (d / "immutable_out" / "x.txt").write_text("x\n")
    immutable = subprocess.run(["chattr", "+i", str(d / "immutable"), str(d / "immutable_out")],
                               capture_output=True).returncode == 0
    yield d
    if immutable:
        subprocess.run(["chattr", "-i", str(d / "immutable"), str(d / "immutable_out")], capture_output=True)


# --------------------------------------------------------------------------- cases

def _rig_numeric_keys():
    rig = load_rig()
    keys = []
    for path, value, _unit, _doc in iter_fields(rig):
        if isinstance(value, bool) or not isinstance(value, (int, float, tuple)):
            continue
        keys.append((path, value))
    return keys


def _with(text: str, path: str, literal: str) -> str:
    table, key = path.rsplit(".", 1)
    return edit_rig(text, table, key, literal)


def _absurd_literal(path: str, value) -> str:
    if isinstance(value, tuple):
        # An empty default is an absent per-rule list (the rule base's default layout): one
        # entry per rule, each absurd, so that the list is refused for its values, not its length.
        n = len(value) or load_rig().controller.ait2fc.rules
        return "[" + ", ".join(["1e308"] * n) + "]"
    if isinstance(value, int):
        return "1000000000000"
    return "1e308"


RIG_VALUE_CASES = [(p, _absurd_literal(p, v)) for p, v in _rig_numeric_keys()]
# Tiny but positive: a length, mass, pressure, temperature, area, lag or rate of 1e-300 is as
# absurd as 1e308 (keys where 0 is a valid value, such as a noise level or a gain, are not here).
RIG_TINY_CASES = ["geometry.link_length_m", "geometry.platform_radius_m", "geometry.joint_offset_m",
                  "geometry.stroke_m", "pneumatics.bore_m", "pneumatics.moving_mass_kg", "pneumatics.dead_length_m",
                  "pneumatics.supply_pressure_pa", "pneumatics.exhaust_pressure_pa",
                  "pneumatics.supply_temperature_k", "pneumatics.chamber_temperature_k",
                  "pneumatics.gas_constant_j_per_kg_k", "valve.full_open_area_m2", "valve.time_constant_s",
                  "sensors.encoder_resolution_m", "sensors.pressure_resolution_pa", "sampling.control_rate_hz"]

TRAJ_LONG = "start = [0.0, 0.0, -0.666]\n[[segment]]\nto = [0.0, 0.0, -0.6]\nduration_s = 1e9\n"
TRAJ_MANY = "start = [0.0, 0.0, -0.666]\n" + "".join(
    f"[[segment]]\nto = [0.0, 0.0, {-0.6 if i % 2 else -0.666}]\nduration_s = 1.0\n" for i in range(200_000))
TRAJ_TINY = "start = [0.0, 0.0, -0.666]\n[[segment]]\nto = [0.0, 0.0, -0.6]\nduration_s = 1e-300\n"

# (id, argv with {d} for the work folder, files to write {name: text} or None)
CHILD_CASES = [
    # output paths that cannot be written
    ("gen-out-regular-file", ["generate", "--out", "{d}/regular_file", "--precision", "double"]),
    ("gen-out-parent-file", ["generate", "--out", "{d}/regular_file/sub", "--precision", "double"]),
    ("gen-out-proc", ["generate", "--out", "/proc/1/tpmgen-out", "--precision", "double"]),
    ("gen-out-dev-null-child", ["generate", "--out", "/dev/null/x", "--precision", "float"]),
    ("build-out-regular-file", ["build", "--out", "{d}/regular_file", "--precision", "double"]),
    ("build-out-parent-file", ["build", "--out", "{d}/regular_file/x", "--precision", "double"]),
    ("build-source-fifo", ["build", "--source", "{d}/fifo", "--precision", "double"]),
    ("sim-plot-regular-file", ["simulate", "square", "--backend", "reference", "--plot", "{d}/regular_file"]),
    ("sim-plot-parent-file", ["simulate", "square", "--backend", "reference", "--plot", "{d}/regular_file/p"]),
    ("sim-plot-proc", ["simulate", "square", "--backend", "reference", "--plot", "/proc/1/plots"]),
    ("pp-plot-parent-file", ["pick-place", "--runs", "1", "--plot", "{d}/regular_file/p"]),
    ("tpl-out-parent-file", ["vision", "template", "{d}/good.png", "--roi", "30,30,60,60", "--out",
                             "{d}/regular_file/t"]),
    # immutable folders (chattr +i; the case fails if chattr is unavailable, as the folder is then writable)
    ("gen-out-in-immutable", ["generate", "--out", "{d}/immutable/out", "--precision", "double"]),
    ("gen-out-immutable-itself", ["generate", "--out", "{d}/immutable_out", "--precision", "double"]),
    ("build-out-immutable", ["build", "--out", "{d}/immutable", "--precision", "double"]),
    ("sim-plot-immutable", ["simulate", "square", "--backend", "reference", "--plot", "{d}/immutable"]),
    ("pp-plot-in-immutable", ["pick-place", "--runs", "1", "--plot", "{d}/immutable/p"]),
    ("tpl-out-in-immutable", ["vision", "template", "{d}/good.png", "--roi", "30,30,60,60", "--out",
                              "{d}/immutable/t"]),
    ("cal-out-in-immutable", ["vision", "calibrate", "{d}/good.png", "--grid", "11x8", "--pitch-mm", "30",
                              "--out", "{d}/immutable/c.json"]),
    # absurd rig values through generate and simulate
    ("gen-rig-bore-1e308", ["generate", "--rig", "{d}/rig_bore.toml", "--out", "{d}/gen1", "--precision", "double"]),
    ("gen-rig-rate-1e308", ["generate", "--rig", "{d}/rig_rate.toml", "--out", "{d}/gen2", "--precision", "double"]),
    ("sim-rig-mass-1e308", ["simulate", "square", "--backend", "reference", "--rig", "{d}/rig_mass.toml"]),
    # inputs that never end or never open
    ("rig-check-fifo", ["rig", "check", "{d}/fifo"]),
    ("rig-check-dev-zero", ["rig", "check", "/dev/zero"]),
    ("rig-check-dev-urandom", ["rig", "check", "/dev/urandom"]),
    ("rig-show-fifo", ["rig", "show", "--rig", "{d}/fifo"]),
    ("gen-rig-dev-zero", ["generate", "--rig", "/dev/zero", "--out", "{d}/gen3"]),
    ("sim-traj-fifo", ["simulate", "{d}/fifo", "--backend", "reference"]),
    ("sim-traj-dev-zero", ["simulate", "/dev/zero", "--backend", "reference"]),
    ("sim-traj-dir", ["simulate", "{d}/a_dir", "--backend", "reference"]),
    ("rob-traj-fifo", ["robustness", "--trajectory", "{d}/fifo", "--runs", "2"]),
    ("locate-calib-fifo", ["vision", "locate", "{d}/good.png", "--calib", "{d}/fifo", "--template", "{d}/t"]),
    ("locate-calib-dev-zero", ["vision", "locate", "{d}/good.png", "--calib", "/dev/zero", "--template", "{d}/t"]),
    ("tpl-image-fifo", ["vision", "template", "{d}/fifo", "--roi", "1,1,10,10", "--out", "{d}/t1"]),
    ("tpl-image-dev-zero", ["vision", "template", "/dev/zero", "--roi", "1,1,10,10", "--out", "{d}/t2"]),
    ("cal-image-fifo", ["vision", "calibrate", "{d}/fifo", "--grid", "11x8", "--pitch-mm", "30", "--out", "{d}/c.json"]),
    ("cal-image-dev-zero", ["vision", "calibrate", "/dev/zero", "--grid", "11x8", "--pitch-mm", "30",
                            "--out", "{d}/c.json"]),
    ("cal-image-dir", ["vision", "calibrate", "{d}/a_dir", "--grid", "11x8", "--pitch-mm", "30", "--out", "{d}/c.json"]),
    # sizes that would allocate without bound
    ("verify-cases-1e12", ["verify", "--cases", "1000000000000", "--precision", "double"]),
    ("verify-cases-1e9", ["verify", "--cases", "1000000000", "--precision", "double"]),
    ("verify-cases-float-text", ["verify", "--cases", "1e12"]),
    ("verify-cases-0", ["verify", "--cases", "0"]),
    ("verify-cases-neg", ["verify", "--cases", "-5"]),
    ("sim-traj-1e9-s", ["simulate", "{d}/traj_long.toml", "--backend", "reference"]),
    ("sim-traj-200k-segments", ["simulate", "{d}/traj_many.toml", "--backend", "reference"]),
    ("sim-traj-tiny-duration", ["simulate", "{d}/traj_tiny.toml", "--backend", "reference"]),
    ("sim-traj-12MB", ["simulate", "{d}/huge_traj.toml", "--backend", "reference"]),
    ("rob-traj-1e9-s", ["robustness", "--trajectory", "{d}/traj_long.toml", "--runs", "2"]),
    ("rig-check-12MB", ["rig", "check", "{d}/huge_rig.toml"]),
    ("rig-check-deep-nesting", ["rig", "check", "{d}/deep.toml"]),
    ("rob-runs-1e12", ["robustness", "--runs", "1000000000000"]),
    ("rob-runs-0", ["robustness", "--runs", "0"]),
    ("rob-runs-neg", ["robustness", "--runs", "-3"]),
    ("rob-jobs-0", ["robustness", "--runs", "2", "--jobs", "0"]),
    ("rob-jobs-neg", ["robustness", "--runs", "2", "--jobs", "-2"]),
    ("rob-jobs-1e6", ["robustness", "--runs", "2", "--jobs", "1000000"]),
    ("rob-spread-nan", ["robustness", "--runs", "2", "--spread", "nan"]),
    ("rob-spread-neg", ["robustness", "--runs", "2", "--spread", "-0.5"]),
    ("rob-spread-1e308", ["robustness", "--runs", "2", "--spread", "1e308"]),
    ("rep-trials-1e9", ["vision", "repeatability", "--trials", "1000000000"]),
    ("pp-runs-1e9", ["pick-place", "--runs", "1000000000"]),
    ("pp-belt-nan", ["pick-place", "--runs", "1", "--belt-speed", "nan"]),
    ("pp-belt-neg", ["pick-place", "--runs", "1", "--belt-speed", "-1"]),
    ("pp-belt-1e308", ["pick-place", "--runs", "1", "--belt-speed", "1e308"]),
    # seeds
    ("sim-seed-neg", ["simulate", "square", "--backend", "reference", "--seed", "-1"]),
    ("sim-seed-huge", ["simulate", "square", "--backend", "reference", "--seed", str(2**80)]),
    ("rob-seed-neg", ["robustness", "--runs", "2", "--seed", "-7"]),
    ("pp-seed-neg", ["pick-place", "--runs", "1", "--seed", "-1"]),
    ("rep-seed-neg", ["vision", "repeatability", "--trials", "1", "--seed", "-1"]),
    # images
    ("tpl-trunc-png", ["vision", "template", "{d}/trunc.png", "--roi", "30,30,60,60", "--out", "{d}/t3"]),
    ("tpl-trunc-png-header", ["vision", "template", "{d}/trunc_header.png", "--roi", "30,30,60,60", "--out", "{d}/t4"]),
    ("tpl-trunc-jpg", ["vision", "template", "{d}/trunc.jpg", "--roi", "30,30,60,60", "--out", "{d}/t5"]),
    ("tpl-bomb-png", ["vision", "template", "{d}/bomb.png", "--roi", "30,30,60,60", "--out", "{d}/t6"]),
    ("tpl-bomb-wide-png", ["vision", "template", "{d}/bomb_wide.png", "--roi", "0,0,60,1", "--out", "{d}/t7"]),
    ("tpl-bomb-jpg", ["vision", "template", "{d}/bomb.jpg", "--roi", "30,30,60,60", "--out", "{d}/t8"]),
    ("tpl-empty-image", ["vision", "template", "{d}/empty.png", "--roi", "30,30,60,60", "--out", "{d}/t9"]),
    ("tpl-text-image", ["vision", "template", "{d}/text.png", "--roi", "30,30,60,60", "--out", "{d}/t10"]),
    ("cal-trunc-png", ["vision", "calibrate", "{d}/trunc.png", "--grid", "11x8", "--pitch-mm", "30", "--out", "{d}/c.json"]),
    ("cal-bomb-png", ["vision", "calibrate", "{d}/bomb.png", "--grid", "11x8", "--pitch-mm", "30", "--out", "{d}/c.json"]),
    ("cal-trunc-jpg", ["vision", "calibrate", "{d}/trunc.jpg", "--grid", "11x8", "--pitch-mm", "30", "--out", "{d}/c.json"]),
    ("locate-bomb-png", ["vision", "locate", "{d}/bomb.png", "--calib", "{d}/cal_ok.json", "--template", "{d}/good.template"]),
    ("cal-pitch-1e308", ["vision", "calibrate", "{d}/good.png", "--grid", "11x8", "--pitch-mm", "1e308", "--out", "{d}/c.json"]),
    ("cal-pitch-nan", ["vision", "calibrate", "{d}/good.png", "--grid", "11x8", "--pitch-mm", "nan", "--out", "{d}/c.json"]),
    ("cal-pitch-inf", ["vision", "calibrate", "{d}/good.png", "--grid", "11x8", "--pitch-mm", "inf", "--out", "{d}/c.json"]),
    ("cal-pitch-tiny", ["vision", "calibrate", "{d}/good.png", "--grid", "11x8", "--pitch-mm", "1e-300", "--out", "{d}/c.json"]),
    ("cal-pitch-neg", ["vision", "calibrate", "{d}/good.png", "--grid", "11x8", "--pitch-mm", "-30", "--out", "{d}/c.json"]),
    ("cal-grid-huge", ["vision", "calibrate", "{d}/good.png", "--grid", "100000x100000", "--pitch-mm", "30",
                       "--out", "{d}/c.json"]),
    ("tpl-roi-huge", ["vision", "template", "{d}/good.png", "--roi", "0,0,1000000000,1000000000", "--out", "{d}/t11"]),
    ("tpl-roi-neg", ["vision", "template", "{d}/good.png", "--roi", "-10,-10,50,50", "--out", "{d}/t12"]),
    ("tpl-roi-zero", ["vision", "template", "{d}/good.png", "--roi", "10,10,0,0", "--out", "{d}/t13"]),
    ("tpl-symmetry-0", ["vision", "template", "{d}/good.png", "--roi", "30,30,60,60", "--symmetry", "0", "--out", "{d}/t14"]),
    ("tpl-symmetry-huge", ["vision", "template", "{d}/good.png", "--roi", "30,30,60,60", "--symmetry", "1000000000",
                           "--out", "{d}/t15"]),
    ("locate-height-nan", ["vision", "locate", "{d}/good.png", "--calib", "{d}/cal_ok.json", "--template",
                           "{d}/good.template", "--height-mm", "nan"]),
    ("locate-height-1e308", ["vision", "locate", "{d}/good.png", "--calib", "{d}/cal_ok.json", "--template",
                             "{d}/good.template", "--height-mm", "1e308"]),
    ("locate-min-score-nan", ["vision", "locate", "{d}/good.png", "--calib", "{d}/cal_ok.json", "--template",
                              "{d}/good.template", "--min-score", "nan"]),
    ("locate-min-score-2", ["vision", "locate", "{d}/good.png", "--calib", "{d}/cal_ok.json", "--template",
                            "{d}/good.template", "--min-score", "2"]),
    # calibration and template files with wrong types
    ("locate-calib-deep-json", ["vision", "locate", "{d}/good.png", "--calib", "{d}/deep.json", "--template", "{d}/t"]),
    ("locate-calib-12MB", ["vision", "locate", "{d}/good.png", "--calib", "{d}/huge.json", "--template", "{d}/t"]),
    ("locate-template-wrong-types", ["vision", "locate", "{d}/good.png", "--calib", "{d}/cal_ok.json",
                                     "--template", "{d}/bad.template"]),
]

CAL_MUTATIONS = [
    ("grid-strings", lambda c: c.update(grid=["a", "b"])),
    ("grid-huge", lambda c: c.update(grid=[10**9, 10**9])),
    ("grid-one", lambda c: c.update(grid=[1])),
    ("pitch-string", lambda c: c.update(pitch_m="thirty")),
    ("pitch-negative", lambda c: c.update(pitch_m=-0.03)),
    ("pitch-1e308", lambda c: c.update(pitch_m=1e308)),
    ("pitch-bool", lambda c: c.update(pitch_m=True)),
    ("rms-list", lambda c: c.update(rms_reprojection_px=[1, 2])),
    ("matrix-string", lambda c: c["camera"].update(camera_matrix="eye(3)")),
    ("matrix-2x2", lambda c: c["camera"].update(camera_matrix=[[1, 0], [0, 1]])),
    ("matrix-nan", lambda c: c["camera"].update(camera_matrix=[[float("nan")] * 3] * 3)),
    ("dist-strings", lambda c: c["camera"].update(dist_coeffs=["a", "b", "c", "d", "e"])),
    ("dist-empty", lambda c: c["camera"].update(dist_coeffs=[])),
    ("rotation-not-rotation", lambda c: c["camera"].update(rotation=[[2, 0, 0], [0, 2, 0], [0, 0, 2]])),
    ("translation-short", lambda c: c["camera"].update(translation_m=[0.0])),
    ("image-size-negative", lambda c: c["camera"].update(image_size=[-640, 480])),
    ("image-size-huge", lambda c: c["camera"].update(image_size=[10**9, 10**9])),
    ("image-size-floats", lambda c: c["camera"].update(image_size=[640.5, "x"])),
    ("camera-list", lambda c: c.update(camera=[1, 2, 3])),
    ("per-view-dict", lambda c: c.update(per_view_rms_px={"a": 1})),
    ("images-number", lambda c: c.update(images=3)),
    ("version-string", lambda c: c.update(version="1")),
    ("top-level-list", None),
]

IN_PROCESS_CASES = (
    [pytest.param(("rig-value", p, lit), id=f"rig-1e308-{p}") for p, lit in RIG_VALUE_CASES]
    + [pytest.param(("rig-value", p, "1e-300"), id=f"rig-tiny-{p}") for p in RIG_TINY_CASES]
    + [pytest.param(("rig-value", "pneumatics.bore_m", "-1e308"), id="rig-neg-bore"),
       pytest.param(("rig-value", "sampling.control_rate_hz", "0.000001"), id="rig-rate-1uHz"),
       pytest.param(("rig-value", "geometry.home_m", "[1e308, 0.0, -0.666]"), id="rig-home-x-1e308"),
       pytest.param(("rig-value", "rig.name", '"' + "n" * 100_000 + '"'), id="rig-name-100k")]
    + [pytest.param(("calibration", name), id=f"cal-json-{name}") for name, _ in CAL_MUTATIONS]
)


# --------------------------------------------------------------------------- running


def _limit_child():
    resource.setrlimit(resource.RLIMIT_AS, (CHILD_ADDRESS_SPACE, CHILD_ADDRESS_SPACE))


def run_child(argv: list[str], cwd: Path) -> dict:
    """Runs the CLI in a child; returns rc, stdout, stderr, peak RSS (bytes), wall, timed_out."""
    out_f = tempfile.TemporaryFile()
    err_f = tempfile.TemporaryFile()
    code = "import sys; from tpmgen.cli import main; sys.exit(main(sys.argv[1:]))"
    env = dict(os.environ, MPLBACKEND="Agg", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-c", code, *argv], stdout=out_f, stderr=err_f, stdin=subprocess.DEVNULL,
                            cwd=cwd, env=env, preexec_fn=_limit_child, start_new_session=True)
    timed_out = False
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() - t0 > CHILD_TIMEOUT_S:
            os.killpg(proc.pid, signal.SIGKILL)
            pid, status, usage = os.wait4(proc.pid, 0)
            timed_out = True
            break
        time.sleep(0.05)
    proc.returncode = os.waitstatus_to_exitcode(status)
    out_f.seek(0)
    err_f.seek(0)
    return {"rc": proc.returncode, "out": out_f.read().decode(errors="replace"),
            "err": err_f.read().decode(errors="replace"), "rss": usage.ru_maxrss * 1024,
            "wall": time.monotonic() - t0, "timed_out": timed_out}


def run_in_process(argv: list[str], capsys) -> dict:
    from tpmgen.cli import main

    try:
        rc = main(argv)
    except SystemExit as exc:        # argparse
        rc = exc.code if isinstance(exc.code, int) else 2
    except BaseException as exc:     # a traceback a user would see
        import traceback

        captured = capsys.readouterr()
        return {"rc": 1, "out": captured.out, "err": captured.err + "Traceback\n" + traceback.format_exc(),
                "rss": 0, "wall": 0.0, "timed_out": False}
    captured = capsys.readouterr()
    return {"rc": rc, "out": captured.out, "err": captured.err, "rss": 0, "wall": 0.0, "timed_out": False}


def contract_problems(r: dict) -> list[str]:
    """What is wrong with a rejected input's outcome (empty: the contract held)."""
    problems = []
    if r["timed_out"]:
        problems.append(f"did not finish in {CHILD_TIMEOUT_S} s")
    if "Traceback" in r["err"]:
        problems.append("traceback")
    if r["rc"] != 2:
        problems.append(f"exit {r['rc']} (expected 2)")
    if r["out"].strip():
        problems.append("output on stdout")
    lines = [ln for ln in r["err"].splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower()]
    if len(errors) != 1 or not lines or lines[-1] != errors[0]:
        problems.append(f"{len(errors)} error lines, stderr ends with {lines[-1][:120] if lines else ''!r}")
    if any("warn" in ln.lower() for ln in lines):
        problems.append("a library warning on stderr")
    if len(errors) == 1 and len(errors[0]) > 600:
        problems.append(f"error line of {len(errors[0])} characters")
    if r["rss"] > RSS_LIMIT_BYTES:
        problems.append(f"peak RSS {r['rss'] / 2**20:.0f} MB")
    return problems


def _log(case_id: str, r: dict, problems: list[str]) -> None:
    """With TPMGEN_CAMPAIGN_LOG set, appends one JSON line per case (for the record of a run)."""
    path = os.environ.get("TPMGEN_CAMPAIGN_LOG")
    if path:
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(json.dumps({"case": case_id, "rc": r["rc"], "rss_mb": r["rss"] / 2**20, "wall_s": r["wall"],
                                 "problems": problems, "stderr_tail": r["err"][-300:]}) + "\n")


def _prepare_child_files(d: Path) -> None:
    """(Re)writes the files the child cases name: a case that wrongly replaced one (a user's
    file turned into a folder) must not change what the next case tests."""
    import shutil

    blocker = d / "regular_file"
    if blocker.is_dir() and not blocker.is_symlink():
        shutil.rmtree(blocker)
    blocker.write_text("not a folder\n")
    rig = default_rig_text()
    (d / "rig_bore.toml").write_text(_with(rig, "pneumatics.bore_m", "1e308"))
    (d / "rig_rate.toml").write_text(_with(rig, "sampling.control_rate_hz", "1e308"))
    (d / "rig_mass.toml").write_text(_with(rig, "pneumatics.moving_mass_kg", "1e308"))
    (d / "traj_long.toml").write_text(TRAJ_LONG)
    (d / "traj_many.toml").write_text(TRAJ_MANY)
    (d / "traj_tiny.toml").write_text(TRAJ_TINY)


@pytest.mark.parametrize("case_id, argv", CHILD_CASES, ids=[c[0] for c in CHILD_CASES])
def test_rejected_in_child(work, case_id, argv):
    _prepare_child_files(work)
    r = run_child([a.replace("{d}", str(work)) for a in argv], work)
    problems = contract_problems(r)
    if (work / "regular_file").read_bytes() != b"not a folder\n" if (work / "regular_file").is_file() else True:
        problems.append("the file given as an output folder was replaced or removed")
    _log(case_id, r, problems)
    assert not problems, f"{case_id}: {problems}\nstderr:\n{r['err'][-2000:]}"


@pytest.mark.parametrize("case", IN_PROCESS_CASES)
def test_rejected_in_process(work, case, capsys):
    kind = case[0]
    if kind == "rig-value":
        _, path, literal = case
        f = work / f"rig_{abs(hash((path, literal)))}.toml"
        f.write_text(_with(default_rig_text(), path, literal))
        argv = ["rig", "check", str(f)]
    else:
        _, name = case
        cal = _good_calibration()
        mutate = dict(CAL_MUTATIONS)[name]
        data = [cal] if mutate is None else (mutate(cal) or cal)
        f = work / f"cal_{name}.json"
        f.write_text(json.dumps(data))
        argv = ["vision", "locate", str(work / "good.png"), "--calib", str(f), "--template", str(work / "bad.template")]
    r = run_in_process(argv, capsys)
    problems = contract_problems(r)
    _log(f"{kind}:{argv[-1] if kind == 'rig-value' else argv[4]}", r, problems)
    if kind == "calibration" and not problems:
        assert "cal_" in r["err"], r["err"]          # the message names the calibration file
    assert not problems, f"{problems}\nstderr:\n{r['err'][-2000:]}"
