"""The closed loop (reference backend), its metrics, figures and the sim commands."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tpmgen import cli, config, trajectory as tr
from tpmgen.errors import TpmError
from tpmgen.reference.kinematics import kinematics
from tpmgen.sim import loop, metrics, robustness

SHORT = """start = [0.0, 0.0, -0.666]
[[segment]]
to = [0.0, 0.02, -0.655]
duration_s = 0.3
"""


@pytest.fixture(scope="module")
def rig():
    """The ideal rig: these tests hold the paper's plant to its accuracy (the twin: test_twin_*)."""
    return config.load_rig("ideal")


@pytest.fixture(scope="module")
def short_path():
    return tr.Path.from_dict({"start": [0.0, 0.0, -0.666],
                              "segment": [{"to": [0.0, 0.02, -0.655], "duration_s": 0.3}]}, "short")


@pytest.fixture(scope="module")
def short_run(rig, short_path):
    return loop.run(short_path, rig, controller="pid", seed=7, record=True)


def test_run_logs(rig, short_path, short_run):
    r = short_run
    n = int(np.ceil(short_path.duration_s / rig.control_period_s)) + 1
    assert r.t.shape == (n,) and r.ref.shape == (n, 3, 4) and r.meas.shape == (n, 3, 3)
    assert r.state.shape == (n, 3, 6) and r.volts.shape == (n, 3) and r.p_ref.shape == (n, 3)
    np.testing.assert_allclose(np.diff(r.t), rig.control_period_s)
    assert r.t[-1] >= short_path.duration_s
    # the plant starts at rest at the IK of the path's start, and the encoder is quantised
    np.testing.assert_allclose(r.state[0, :, 0], kinematics(rig).ik(np.array(short_path.start)), atol=1e-15)
    assert np.all(r.state[0, :, 1] == 0.0)
    q = rig.sensors.encoder_resolution_m
    np.testing.assert_allclose(r.x_meas / q, np.round(r.x_meas / q), atol=1e-6)
    assert np.all(np.abs(r.x_meas - r.state[:, :, 0]) <= q / 2 + 1e-15)
    # the references are the path's, sampled at t_k
    np.testing.assert_array_equal(r.ref, short_path.joint_references(rig, r.t))
    # the controller saw what was logged: its recorded voltages are the applied ones
    np.testing.assert_array_equal(r.signals["V"], r.volts)
    assert np.all((r.volts >= rig.valve.voltage_min_v) & (r.volts <= rig.valve.voltage_max_v))


def test_metrics_definitions(rig, short_run):
    m = metrics.compute(short_run, rig)
    e = short_run.ref[:, :, 0] - short_run.meas[:, :, 0]
    for i in range(3):
        assert m.rmse_axis_m[i] == pytest.approx(np.sqrt(np.sum(e[:, i] ** 2) / len(e)), rel=1e-12)
        assert m.max_axis_m[i] == pytest.approx(np.max(np.abs(e[:, i])), rel=1e-12)
    p = kinematics(rig).fk(short_run.meas[:, :, 0])
    ee = np.sqrt(np.sum((p - short_run.p_ref) ** 2, axis=1))
    k = int(np.argmax(ee))
    assert m.max_ee_error_m == pytest.approx(ee[k], rel=1e-12)
    assert m.t_max_ee_error_s == short_run.t[k]
    assert m.max_ee_error_m > 0.0
    # valve command activity from the logged voltages
    step = np.diff(short_run.volts, axis=0)
    np.testing.assert_allclose(m.command_step_rms_v, np.sqrt(np.mean(step**2, axis=0)), rtol=1e-12)
    assert np.all(m.command_reversals_per_s >= 0.0)
    assert np.all(m.command_reversals_per_s <= (len(step) - 1) / short_run.duration_s)


def test_command_activity_counts_reversals():
    t = 0.5
    # a ramp never turns; a zig-zag turns at every sample; held samples do not count as turns
    ramp = np.linspace(5.0, 6.0, 101)
    zigzag = 5.0 + 0.1 * (np.arange(101) % 2)
    held = np.array([5.0, 5.2, 5.2, 5.2, 5.4, 5.1, 5.1, 5.3] + [5.3] * 93)
    rms, rev = metrics.command_activity(np.stack([ramp, zigzag, held], axis=1), t)
    assert rms[0] == pytest.approx(0.01, rel=1e-9)
    assert rms[1] == pytest.approx(0.1, rel=1e-9)
    np.testing.assert_array_equal(rev, [0.0, 99 / t, 2 / t])


def test_seeded_noise(rig):
    tiny = tr.Path((0.0, 0.0, -0.666), (tr.Segment((0.0, 0.001, -0.666), 0.05),), name="tiny")
    a, b = (loop.run(tiny, rig, controller="pid", seed=7) for _ in range(2))
    np.testing.assert_array_equal(a.meas, b.meas)
    other = loop.run(tiny, rig, controller="pid", seed=8)
    assert not np.array_equal(other.meas[:, :, 1:], a.meas[:, :, 1:])
    noise = other.meas[:, :, 1:] - other.state[:, :, 2:4]
    assert 0.5 * rig.sensors.pressure_noise_std_pa < noise.std() < 2 * rig.sensors.pressure_noise_std_pa


def test_firmware_backend_is_real_or_says_so(rig, short_path):
    try:
        r = loop.run(short_path, rig, backend="firmware", controller="pid", seed=7)
    except loop.FirmwareLoopMissing as exc:
        assert "not built yet" in str(exc)
    else:
        ref = loop.run(short_path, rig, backend="reference", controller="pid", seed=7)
        np.testing.assert_allclose(r.state, ref.state, rtol=1e-9, atol=1e-9)


def test_bad_controller_and_backend(rig, short_path):
    with pytest.raises(TpmError, match="controller"):
        loop.run(short_path, rig, controller="lqr")
    with pytest.raises(TpmError, match="backend"):
        loop.run(short_path, rig, backend="fpga")


def test_report_table_has_paper_numbers(rig, short_run):
    import dataclasses

    r = dataclasses.replace(short_run, trajectory="square")
    text = metrics.report_table(r, metrics.compute(r, rig))
    assert "0.2140" in text and "0.2030" in text and "0.1730" in text
    assert "paper: 0.6097 cm at 3.37 s" in text


def test_figures(tmp_path, rig, short_run):
    from tpmgen.sim.plots import write_figures

    paths = write_figures(short_run, metrics.compute(short_run, rig), tmp_path / "figs")
    assert len(paths) == 5 and paths[-1].name.endswith("command_spectrum.png")
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


# --------------------------------------------------------------------------- commands


def test_simulate_json(tmp_path, capsys):
    f = tmp_path / "short.toml"
    f.write_text(SHORT)
    assert cli.main(["simulate", str(f), "--controller", "pid", "--backend", "reference", "--json"]) == 0
    out, err = capsys.readouterr()
    data = json.loads(out)
    for key in ("trajectory", "controller", "backend", "duration_s", "rmse_axis_m", "max_ee_error_m",
                "t_max_ee_error_s", "wall_s", "command_step_rms_v", "command_reversals_per_s"):
        assert key in data
    assert data["controller"] == "pid" and data["backend"] == "reference" and len(data["rmse_axis_m"]) == 3
    assert data["duration_s"] == pytest.approx(0.3)
    assert "simulate" in err      # progress went to stderr


def test_simulate_unreachable_fails_before_running(tmp_path, capsys, monkeypatch):
    f = tmp_path / "far.toml"
    f.write_text(SHORT.replace("[0.0, 0.02, -0.655]", "[0.45, 0.0, -0.60]"))

    def boom(*a, **k):
        raise AssertionError("the loop ran")

    monkeypatch.setattr(loop, "_run_reference", boom)
    assert cli.main(["simulate", str(f), "--backend", "reference"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and str(f) in err and "segment[1]" in err and "actuator" in err


def test_simulate_bad_file_and_missing_firmware(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(SHORT.replace("duration_s = 0.3", "duration_s = -1"))
    assert cli.main(["simulate", str(f)]) == 2
    err = capsys.readouterr().err
    assert "segment[1].duration_s" in err and "-1" in err
    try:
        from tpmgen.firmware import Firmware  # noqa: F401
        has_loop = hasattr(Firmware, "simulate")
    except ImportError:
        has_loop = False
    if not has_loop:
        g = tmp_path / "short.toml"
        g.write_text(SHORT)
        assert cli.main(["simulate", str(g), "--backend", "firmware", "--quiet"]) == 2
        assert "not built yet" in capsys.readouterr().err


def test_robustness_draws(rig):
    f1, s1 = robustness.draw(3, 5, 0.3)
    f2, s2 = robustness.draw(3, 5, 0.3)
    f3, _ = robustness.draw(3, 6, 0.3)
    assert f1 == f2 and s1 == s2 and f1 != f3
    assert set(f1) == {name for name, _, _ in robustness.PARAMETERS}
    assert all(0.7 <= v <= 1.3 for v in f1.values())
    p = robustness.perturbed_rig(rig, f1)
    assert p.pneumatics.moving_mass_kg == pytest.approx(rig.pneumatics.moving_mass_kg * f1["moving_mass"])
    assert p.valve.time_constant_s == pytest.approx(rig.valve.time_constant_s * f1["valve_lag"])
    assert p.pneumatics.static_friction_n >= p.pneumatics.coulomb_friction_n
    assert p.geometry == rig.geometry and p.controller == rig.controller and p != rig


@pytest.mark.slow
def test_robustness_sweep_parallel_matches_serial(rig, short_path):
    a = robustness.sweep(rig, short_path, runs=2, spread=0.3, jobs=2, seed=1, controller="pid",
                         backend="reference")
    b = robustness.sweep(rig, short_path, runs=2, spread=0.3, jobs=1, seed=1, controller="pid",
                         backend="reference")
    assert [r["rmse_axis_m"] for r in a["runs_detail"]] == [r["rmse_axis_m"] for r in b["runs_detail"]]
    assert a["rmse_m"]["worst"] >= a["rmse_m"]["median"] > 0


@pytest.mark.parametrize("name", ["square", "star"])
def test_ideal_rig_meets_the_tracking_targets(rig, name):
    """The accuracy targets on the ideal rig (the paper's plant) (firmware loop, seed 0): per-axis RMSE
    <= 0.5 mm, end-effector error <= 2 mm, at least 2x below the PID. The SMC, tuned with
    the same objective and limit, is 1.6-2.4x less accurate per axis over seeds 0-9
    (docs/benchmarks.md)."""
    path = tr.builtin(name)
    runs = {law: loop.run(path, rig, controller=law, backend="firmware", seed=0)
            for law in ("ait2fc-stfsmc", "pid")}
    m = {law: metrics.compute(r, rig) for law, r in runs.items()}
    ours = m["ait2fc-stfsmc"]
    assert np.max(ours.rmse_axis_m) <= 0.5e-3
    assert ours.max_ee_error_m <= 2.0e-3
    assert np.min(m["pid"].rmse_axis_m) >= 2.0 * np.max(ours.rmse_axis_m)


@pytest.mark.parametrize("name", ["square", "star"])
def test_ideal_plant_valve_command_keeps_the_tuning_limit_on_held_out_seeds(rig, name):
    """The gains were tuned with a 0.2 V limit on the worst-axis RMS change of the valve
    command per step, pooled over pressure-noise seeds 101-105 (bench/results/tuning/). On the
    benchmark's seeds 0-9, which the tuning did not see, the pooled figure stays within 5 %
    of it (one seed alone scatters by +-20 %: bench/bench_seed_scatter.py)."""
    path = tr.builtin(name)
    steps = [np.max(metrics.compute(loop.run(path, rig, controller="ait2fc-stfsmc", backend="firmware",
                                             seed=seed), rig).command_step_rms_v) for seed in range(10)]
    assert np.sqrt(np.mean(np.square(steps))) <= 0.21
    assert np.ptp(steps) > 0.0          # the seeds do differ


def test_firmware_backend_runs_the_rigs_own_firmware(short_path):
    """A rig with other controller values gets firmware rendered from it (cached by its
    hash), not the checkout's default build: both backends agree on it. On the ideal rig: the
    twin's coupled reference plant would cost minutes and tests nothing more here."""
    import re

    text, n = re.subn(r"^c2_per_s = \S+", "c2_per_s = 7.5", config.shipped_rig_text("ideal"), count=1, flags=re.M)
    assert n == 1
    other = config.parse_rig(text, "<other gains>")
    a = loop.run(short_path, other, controller="ait2fc-stfsmc", backend="firmware", seed=3)
    b = loop.run(short_path, other, controller="ait2fc-stfsmc", backend="reference", seed=3)
    assert np.max(np.abs(a.state[..., 0] - b.state[..., 0])) <= 1e-9
    shipped = loop.run(short_path, config.load_rig("ideal"), controller="ait2fc-stfsmc", backend="firmware", seed=3)
    assert np.max(np.abs(shipped.state[..., 0] - a.state[..., 0])) > 1e-7


def test_a_cached_rendering_belongs_to_the_generator_that_made_it(tmp_path, monkeypatch):
    """The cache key of a rig's own firmware holds a digest of the templates and sources: a
    changed template (a checkout being developed) renders afresh instead of reusing a folder
    from the generator before it (which once lacked a newly declared function)."""
    import shutil

    from tpmgen import firmware
    from tpmgen.codegen import render

    firmware._generator_fingerprint.cache_clear()
    before = firmware._generator_fingerprint()
    copy = tmp_path / "templates"
    shutil.copytree(render.template_dir(), copy)
    (copy / "tpm_sim.c.j2").write_text((copy / "tpm_sim.c.j2").read_text() + "\n")
    monkeypatch.setattr(render, "template_dir", lambda: copy)
    firmware._generator_fingerprint.cache_clear()
    try:
        assert firmware._generator_fingerprint() != before
    finally:
        monkeypatch.undo()
        firmware._generator_fingerprint.cache_clear()
    assert firmware._generator_fingerprint() == before
