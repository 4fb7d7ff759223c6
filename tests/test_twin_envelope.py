"""Robustness over an envelope file: parsing and its errors, independent draws, the records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tpmgen import cli, config, trajectory as tr
from tpmgen.errors import ConfigError
from tpmgen.sim import envelope as ev
from tpmgen.sim import robustness


@pytest.fixture(scope="module")
def short_path():
    return tr.Path.from_dict({"start": [0.0, 0.0, -0.666],
                              "segment": [{"to": [0.0, 0.02, -0.655], "duration_s": 0.3}]}, "short")


def parse(text, rig):
    return ev.parse(text, "env.toml", rig)


def test_default_envelope_loads_and_draws_inside_its_ranges(rig):
    env = ev.load(None, rig)
    keys = {r.key for r in env.ranges}
    assert {"plant.latency_s", "pneumatics.moving_mass_kg", "valve.time_constant_s",
            "pneumatics.supply_pressure_pa", "sensors.pressure_noise_std_pa",
            "valve.natural_frequency_hz", "valve.damping_ratio"} <= keys
    for stream in ev.streams(3, 50):
        values, noise_seed = ev.draw(env, rig, stream)
        for r in env.ranges:
            nominal = ev._get(rig, r.key)
            lo, hi = (nominal * r.low, nominal * r.high) if r.scale else (r.low, r.high)
            assert lo <= values[r.key] <= hi
        plant = ev.plant_rig(rig, values, env.source)
        assert plant.pneumatics.static_friction_n >= plant.pneumatics.coulomb_friction_n
        assert plant.controller == rig.controller and plant.geometry == rig.geometry


def test_draws_are_independent_streams(rig):
    env = ev.load(None, rig)
    a = [ev.draw(env, rig, s) for s in ev.streams(7, 5)]
    b = [ev.draw(env, rig, s) for s in ev.streams(7, 8)[:5]]      # more draws: the first ones unchanged
    assert a == b
    assert len({json.dumps(v, sort_keys=True) for v, _ in a}) == 5
    lat = np.array([ev.draw(env, rig, s)[0]["plant.latency_s"] for s in ev.streams(0, 400)])
    assert 0.0 <= lat.min() < 0.001 and 0.009 < lat.max() <= 0.010     # uniform over [0, 10 ms]
    assert abs(np.mean(lat) - 0.005) < 0.0005


@pytest.mark.parametrize("text, words", [
    ('[ranges]\n"valve.spool_mass_kg" = [1, 2]\n', ["ranges.valve.spool_mass_kg", "unknown key"]),
    ('[ranges]\n"plant.latency_s" = [0.0, 0.5]\n', ["ranges.plant.latency_s", "[0.0, 0.5]", "[0.0, 0.1]"]),
    ('[ranges]\n"plant.latency_s" = [0.01, 0.0]\n', ["ranges.plant.latency_s", "low <= high"]),
    ('[ranges]\n"valve.dead_zone_v" = ["a", 1]\n', ["ranges.valve.dead_zone_v", "'a'"]),
    ('[ranges]\n"valve.natural_frequency_hz" = [50.0, 2000.0]\n', ["ranges.valve.natural_frequency_hz", "[0.0, 1000.0]"]),
    ('[ranges]\n"valve.damping_ratio" = [0.5, true]\n', ["ranges.valve.damping_ratio", "True"]),
    ('[ranges]\n"valve.null_leakage_kg_per_s_pa" = [0.0, 1.0]\n', ["ranges.valve.null_leakage_kg_per_s_pa", "[0.0, 1e-08]"]),
    ('[ranges]\n"pneumatics.moving_mass_kg" = { scale = [0.0, 1.2] }\n', ["moving_mass_kg", "factors > 0"]),
    ('[ranges]\n"pneumatics.moving_mass_kg" = { scale = [0.9, 1.2], per_axis = true }\n', ["per_axis"]),
    ('[ranges]\n"pneumatics.moving_mass_kg" = { scale = [0.9, 1.2], axis = 1 }\n', ["unknown field"]),
    ('[ranges]\n"pneumatics.coulomb_friction_n" = { scale = [1.0, 2.0] }\n', []),   # a draw breaks a rule
    ('[range]\n', ["unknown table"]),
    ('[ranges\n', ["not valid TOML"]),
])
def test_bad_envelopes_name_file_key_and_range(rig, text, words):
    with pytest.raises(ConfigError) as exc:
        env = parse(text, rig)
        for s in ev.streams(0, 20):           # the friction rule: static >= Coulomb
            ev.plant_rig(rig, ev.draw(env, rig, s)[0], env.source)
    assert "env.toml" in str(exc.value)
    for w in words:
        assert w in str(exc.value)


def test_robustness_cli_bad_envelope_exits_2_with_one_line(tmp_path, capsys):
    f = tmp_path / "env.toml"
    f.write_text('[ranges]\n"plant.latency_s" = [0.0, 0.2]\n')
    assert cli.main(["robustness", "--envelope", str(f), "--runs", "2", "--quiet"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and str(f) in err and "plant.latency_s" in err and "[0.0, 0.1]" in err


def test_envelope_sweep_records(rig, short_path):
    """Each draw: params, RMSE, EE error, chatter, fault; jobs do not change the results."""
    env = parse('[ranges]\n"plant.latency_s" = [0.0, 0.01]\n"pneumatics.moving_mass_kg" = { scale = [0.8, 1.5] }\n',
                rig)
    a = robustness.sweep_envelope(rig, short_path, env, runs=3, jobs=1, seed=4, controller="pid")
    b = robustness.sweep_envelope(rig, short_path, env, runs=3, jobs=2, seed=4, controller="pid")
    assert [d["rmse_axis_m"] for d in a["draws"]] == [d["rmse_axis_m"] for d in b["draws"]]
    assert a["backend"] == "firmware" and len(a["draws"]) == 3
    for d in a["draws"]:
        assert set(d["params"]) == {"plant.latency_s", "pneumatics.moving_mass_kg"}
        assert len(d["rmse_axis_m"]) == 3 and d["max_ee_error_m"] > 0 and d["fault"] == 0
        assert set(d["chatter"]) >= {"reversals_per_s", "total_variation_v_per_s", "rms_above_20hz_v",
                                     "power_share_above_20hz", "longest_saturation_s", "limit_cycle"}
    worst = [d["worst_axis_rmse_m"] for d in a["draws"]]
    assert a["p95_worst_axis_rmse_m"] == pytest.approx(np.percentile(worst, 95))
    assert 0.0 <= a["share_chatter_ok"] <= 1.0
    # the firmware backend is the reference loop on each draw's plant (same bits in double)
    from tpmgen.sim import loop

    d = a["draws"][1]
    plant = ev.plant_rig(rig, d["params"], env.source)
    r = loop.run(short_path, rig, controller="pid", backend="reference", seed=d["noise_seed"], plant_rig=plant)
    from tpmgen.sim import metrics

    assert metrics.compute(r, rig).rmse_axis_m.tolist() == d["rmse_axis_m"]


@pytest.mark.parametrize("make", ["fifo", "device", "huge", "nested"])
def test_envelope_files_that_never_end_or_nest_too_deep_exit_2(tmp_path, capsys, make):
    """The envelope is read as every input file is (tpmgen.inputs): a regular file, size-capped."""
    import os

    if make == "fifo":
        path = tmp_path / "env.fifo"
        os.mkfifo(path)
    elif make == "device":
        path = "/dev/zero"
    elif make == "huge":
        path = tmp_path / "huge.toml"
        path.write_text("[ranges]\n" + "# padding\n" * 200_000)
    else:
        path = tmp_path / "nested.toml"
        path.write_text("[ranges]\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    assert cli.main(["robustness", "--envelope", str(path), "--runs", "2", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0]


def test_a_draw_reports_the_fault_the_supervisor_latched(short_path):
    """A plant the supervisor trips on (a supply barely above the exhaust: the pistons cannot
    follow) shows as a fault in the draw's record and the sweep's count, and the same fault
    comes back from the reference backend. On the ideal rig: the twin's coupled reference
    plant costs 3x the time and the record's path is the same."""
    rig = config.load_rig("ideal")
    env = parse('[ranges]\n"pneumatics.supply_pressure_pa" = [1.05e5, 1.06e5]\n', rig)
    res = robustness.sweep_envelope(rig, short_path, env, runs=1, jobs=1, seed=0, controller="pid")
    d = res["draws"][0]
    assert d["fault"] != 0 and d["fault_step"] >= 0, d
    assert res["faults"] == 1
    from tpmgen.sim import loop

    plant = ev.plant_rig(rig, d["params"], env.source)
    r = loop.run(short_path, rig, controller="pid", backend="reference", seed=d["noise_seed"], plant_rig=plant)
    assert (r.fault, r.fault_step) == (d["fault"], d["fault_step"])
