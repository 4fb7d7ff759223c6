"""`tpmgen rig show` / `rig check`: malformed rig files give one line on stderr, exit 2."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rigtext import drop_table, edit_rig
from tpmgen.cli import main

TPMGEN = Path(sys.executable).with_name("tpmgen")


def _set(table, key, value):
    return lambda text: edit_rig(text, table, key, value)


def _drop(table, key):
    return lambda text: edit_rig(text, table, key, None)


# (id, edit of the default text, key path the message must name, fragments it must contain)
MALFORMED = [
    ("syntax", lambda t: t.replace("stroke_m = 0.50", "stroke_m = = 0.50"), None, ["not valid TOML", "line"]),
    ("unknown-key", _set("geometry", "stroke_mm", "0.5"), "geometry.stroke_mm", ["unknown key", "stroke_m"]),
    ("unknown-table", lambda t: t + "\n[sensor]\nnoise = 1.0\n", "sensor", ["unknown key"]),
    ("missing-key", _drop("pneumatics", "moving_mass_kg"), "pneumatics.moving_mass_kg", ["missing key", "kg"]),
    ("missing-table", lambda t: drop_table(t, "sensors"), "sensors", ["missing key", "a table"]),
    ("string-for-number", _set("geometry", "stroke_m", '"0.5"'), "geometry.stroke_m", ["'0.5'", "a number"]),
    ("bool-for-number", _set("pneumatics", "moving_mass_kg", "true"), "pneumatics.moving_mass_kg",
     ["True", "a number"]),
    ("float-for-int", _set("sampling", "plant_substeps", "10.5"), "sampling.plant_substeps",
     ["10.5", "an integer"]),
    ("table-for-number", _set("valve", "dead_zone_v", "{ a = 1 }"), "valve.dead_zone_v", ["a number"]),
    ("array-length", _set("geometry", "home_m", "[0.0, -0.666]"), "geometry.home_m", ["2 elements", "exactly 3"]),
    ("number-for-table", lambda t: "sampling = 200.0\n" + drop_table(t, "sampling"), "sampling",
     ["200.0", "a table"]),
    ("nan", _set("geometry", "link_length_m", "nan"), "geometry.link_length_m", ["nan", "finite"]),
    ("inf", _set("pneumatics", "supply_pressure_pa", "inf"), "pneumatics.supply_pressure_pa", ["inf", "finite"]),
    ("mass-zero", _set("pneumatics", "moving_mass_kg", "0.0"), "pneumatics.moving_mass_kg", ["0.0", "expected a value in"]),
    ("mass-negative", _set("pneumatics", "moving_mass_kg", "-3.0"), "pneumatics.moving_mass_kg", ["-3.0", "expected a value in"]),
    ("stroke-zero", _set("geometry", "stroke_m", "0.0"), "geometry.stroke_m", ["0.0", "expected a value in"]),
    ("bore-negative", _set("pneumatics", "bore_m", "-0.025"), "pneumatics.bore_m", ["-0.025", "expected a value in"]),
    ("dead-length-zero", _set("pneumatics", "dead_length_m", "0.0"), "pneumatics.dead_length_m", ["expected a value in"]),
    ("friction-negative", _set("pneumatics", "viscous_friction_n_s_per_m", "-1.0"),
     "pneumatics.viscous_friction_n_s_per_m", ["-1.0", "expected a value in [0"]),
    ("static-below-coulomb", _set("pneumatics", "static_friction_n", "20.0"), "pneumatics.static_friction_n",
     ["20.0", "coulomb_friction_n"]),
    ("exhaust-above-supply", _set("pneumatics", "supply_pressure_pa", "0.9e5"), "pneumatics.supply_pressure_pa",
     ["90000.0", "exhaust_pressure_pa"]),
    ("temperature-zero", _set("pneumatics", "supply_temperature_k", "0.0"), "pneumatics.supply_temperature_k",
     ["0.0", "expected a value in"]),
    ("discharge-above-one", _set("pneumatics", "discharge_coefficient", "1.5"), "pneumatics.discharge_coefficient",
     ["1.5", "(0.0, 1.0]"]),
    ("heat-ratio-one", _set("pneumatics", "specific_heat_ratio", "1.0"), "pneumatics.specific_heat_ratio",
     ["1.0", "(1.0, 2.0]"]),
    ("valve-area-zero", _set("valve", "full_open_area_m2", "0.0"), "valve.full_open_area_m2", ["expected a value in"]),
    ("valve-lag-below-step", _set("valve", "time_constant_s", "1.0e-5"), "valve.time_constant_s",
     ["1e-05", "plant step"]),
    ("dead-zone-too-wide", _set("valve", "dead_zone_v", "6.0"), "valve.dead_zone_v", ["6.0", "half voltage span"]),
    ("voltage-order", _set("valve", "voltage_min_v", "6.0"), "valve.voltage_centre_v", ["6.0", "min < centre < max"]),
    ("encoder-zero", _set("sensors", "encoder_resolution_m", "0.0"), "sensors.encoder_resolution_m", ["expected a value in"]),
    ("noise-negative", _set("sensors", "pressure_noise_std_pa", "-1.0"), "sensors.pressure_noise_std_pa", ["expected a value in [0"]),
    ("rate-zero", _set("sampling", "control_rate_hz", "0.0"), "sampling.control_rate_hz", ["expected a value in"]),
    ("substeps-few", _set("sampling", "plant_substeps", "5"), "sampling.plant_substeps", ["5", "[10, 10000]"]),
    ("boundary-layer-zero", _set("controller.sliding", "boundary_layer_m_per_s2", "0.0"),
     "controller.sliding", ["0.0", "expected a value in"]),
    ("boundary-layer-negative", _set("controller.sliding", "boundary_layer_m_per_s2", "-0.05"),
     "controller.sliding", ["-0.05", "expected a value in"]),
    ("non-hurwitz-c2", _set("controller.sliding", "c2_per_s", "-40.0"), "controller.sliding", ["-40.0", "expected a value in"]),
    ("non-hurwitz-c1", _set("controller.sliding", "c1_per_s2", "-400.0"), "controller.sliding", ["-400.0", "expected a value in"]),
    ("radius-above-link", _set("geometry", "platform_radius_m", "0.8"), "geometry.platform_radius_m",
     ["0.8", "link_length_m"]),
    ("angles-not-120", _set("geometry", "actuator_angles_deg", "[0.0, 90.0, 240.0]"),
     "geometry.actuator_angles_deg", ["90.0", "120 deg apart"]),
    ("home-above-base", _set("geometry", "home_m", "[0.0, 0.0, 0.1]"), "geometry.home_m", ["0.1", "z < 0"]),
    ("home-unreachable", _set("geometry", "home_m", "[0.0, 0.0, -0.80]"), "geometry.home_m",
     ["-0.8", "outside the workspace", "U^2 - V"]),
    ("home-outside-stroke", _set("geometry", "home_m", "[0.0, 0.0, -0.74]"), "geometry.home_m",
     ["-0.74", "outside its stroke"]),
    ("home-far-sideways", _set("geometry", "home_m", "[0.4, 0.0, -0.60]"), "geometry.home_m",
     ["0.4", "stroke"]),
]


def _run(argv, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _assert_one_line_error(code, out, err, path, key, fragments):
    assert code == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("tpmgen: error: ")
    assert "Traceback" not in err
    assert str(path) in line
    if key is not None:
        assert f": {key}" in line, line
    for fragment in fragments:
        assert fragment in line, (fragment, line)
    assert "expected" in line or "not valid TOML" in line


def test_at_least_fifteen_kinds():
    assert len({case[0] for case in MALFORMED}) == len(MALFORMED) >= 15


@pytest.mark.filterwarnings("error")  # a stray warning would be a second stderr line on the CLI
@pytest.mark.parametrize("name,edit,key,fragments", MALFORMED, ids=[c[0] for c in MALFORMED])
def test_rig_check_rejects(name, edit, key, fragments, rig_text, tmp_path, capsys):
    bad = edit(rig_text)
    assert bad != rig_text
    path = tmp_path / f"{name}.toml"
    path.write_text(bad, encoding="utf-8")
    code, out, err = _run(["rig", "check", str(path)], capsys)
    _assert_one_line_error(code, out, err, path, key, fragments)


@pytest.mark.parametrize("name", ["mass-zero", "home-unreachable", "syntax"])
def test_rig_show_rejects_too(name, rig_text, tmp_path, capsys):
    _, edit, key, fragments = next(c for c in MALFORMED if c[0] == name)
    path = tmp_path / "bad.toml"
    path.write_text(edit(rig_text), encoding="utf-8")
    code, out, err = _run(["rig", "show", "--rig", str(path), "--json"], capsys)
    _assert_one_line_error(code, out, err, path, key, fragments)


def test_unreadable_files(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    code, out, err = _run(["rig", "check", str(missing)], capsys)
    _assert_one_line_error(code, out, err, missing, None, ["no such file", "expected"])
    code, out, err = _run(["rig", "check", str(tmp_path)], capsys)
    _assert_one_line_error(code, out, err, tmp_path, None, ["directory", "expected"])
    binary = tmp_path / "latin1.toml"
    binary.write_bytes("name = 'caf\u00e9'\n".encode("latin-1"))
    code, out, err = _run(["rig", "check", str(binary)], capsys)
    _assert_one_line_error(code, out, err, binary, None, ["UTF-8", "expected"])


def test_rig_check_accepts_default_copy(rig_text, tmp_path, capsys):
    path = tmp_path / "copy.toml"
    path.write_text(rig_text, encoding="utf-8")
    code, out, err = _run(["rig", "check", str(path)], capsys)
    assert code == 0 and err == ""
    assert out.startswith(f"{path}: ok (rig 'default'")


def test_rig_show_text_has_units_and_derived(capsys):
    code, out, err = _run(["rig", "show"], capsys)
    assert code == 0 and err == ""
    assert "geometry.link_length_m" in out and "pneumatics.moving_mass_kg" in out
    for name in ("piston_area_m2", "flow_constant_C0_s_sqrtK_per_m", "natural_frequency_mid_stroke_hz",
                 "full_open_no_load_speed_m_per_s", "home_pistons_m", "gain_bound_M0", "gain_bound_M1",
                 "gain_bound_M2"):
        assert name in out
    # Units column: the link length row carries "m", the mass row "kg".
    row = next(line for line in out.splitlines() if line.startswith("pneumatics.moving_mass_kg"))
    assert row.split()[1:3] == ["2.3", "kg"]


def _env():
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    return env


def test_console_script_end_to_end(tmp_path, rig_text):
    """The installed console script, in a subprocess: help, one-line error, JSON."""
    assert TPMGEN.exists(), TPMGEN
    run = dict(capture_output=True, text=True, cwd=tmp_path, env=_env(), timeout=120)
    helped = subprocess.run([str(TPMGEN), "--help"], **run)
    assert helped.returncode == 0 and "rig" in helped.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(edit_rig(rig_text, "geometry", "home_m", "[0.0, 0.0, -0.80]"), encoding="utf-8")
    checked = subprocess.run([str(TPMGEN), "rig", "check", str(bad)], **run)
    assert checked.returncode == 2 and checked.stdout == ""
    assert len(checked.stderr.splitlines()) == 1 and "Traceback" not in checked.stderr
    assert "geometry.home_m" in checked.stderr
    usage = subprocess.run([str(TPMGEN), "rig", "frobnicate"], **run)
    assert usage.returncode == 2 and "Traceback" not in usage.stderr


def test_rig_show_json(capsys):
    code, out, err = _run(["rig", "show", "--json"], capsys)
    assert code == 0 and err == ""
    data = json.loads(out)  # one JSON object and nothing else on stdout
    assert data["name"] == "default" and len(data["hash"]) == 64
    d = data["derived"]
    assert d["piston_area_m2"] == pytest.approx(4.908738521234052e-4, rel=1e-12)
    assert round(d["flow_constant_C0_s_sqrtK_per_m"], 4) == 0.0404
    assert 2.0 <= d["full_open_no_load_speed_m_per_s"] <= 5.0
    assert 2.0 <= d["natural_frequency_mid_stroke_hz"] <= 10.0
    assert 0 < d["gain_bound_M0"] < d["gain_bound_M1"]
    assert data["values"]["geometry"]["stroke_m"] == 0.5
