"""System identification (tpmgen.identify): the plan's files, the log checks, and the fit of a
twin's logs with a rig drawn at random (tens of percent from the base), noise and latency on."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from rigtext import identified_model_twin_text

from tpmgen import config, trajectory
from tpmgen.identify import estimate, logs, plan

SEED = 7


def identify_base():
    return config.parse_rig(identified_model_twin_text(), "identify-base.toml")


def _drawn_rig(base, seed):
    rng = np.random.default_rng(seed)
    f = (lambda: float(rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.4)))
    pn, va, pl = base.pneumatics, base.valve, base.plant
    # Static friction below the base firmware's frozen-sensor threshold (1.5 K_s of the base rig,
    # docs/safety.md): above it the base supervisor trips while the piston sticks, on a real
    # rig too; and above Coulomb friction (redrawn until so).
    while True:
        kc, ks = pn.coulomb_friction_n * (1 + f()), pn.static_friction_n * (1 + f())
        if 1.05 * kc < ks < 1.5 * pn.static_friction_n:
            break
    pn2 = dataclasses.replace(pn, moving_mass_kg=pn.moving_mass_kg * (1 + f()),
                              viscous_friction_n_s_per_m=pn.viscous_friction_n_s_per_m * (1 + f()),
                              coulomb_friction_n=kc, static_friction_n=ks)
    va2 = dataclasses.replace(va, full_open_area_m2=va.full_open_area_m2 * (1 + f()),
                              natural_frequency_hz=va.natural_frequency_hz * (1 + f()),
                              damping_ratio=va.damping_ratio * (1 + f()))
    pl2 = dataclasses.replace(pl, latency_s=pl.latency_s * (1 + f()))
    return dataclasses.replace(base, pneumatics=pn2, valve=va2, plant=pl2)


@pytest.fixture(scope="module")
def twin_logs(tmp_path_factory):
    from tpmgen.sim import logfile, loop

    base = identify_base()
    true = _drawn_rig(base, SEED)
    out = tmp_path_factory.mktemp("identify")
    files = plan.write(base, out / "plan", scale=0.3)
    paths = []
    for name in ("ramps", "chirp"):
        spec = next(p for p in files if p.name == f"{name}.toml")
        run = loop.run(trajectory.load(str(spec)), base, plant_rig=true, backend="firmware", seed=SEED)
        assert run.fault == 0, (name, run.fault, run.fault_step)    # the plan never trips the supervisor
        paths.append(logfile.write(run, out / f"{name}.csv"))
    return base, true, paths


@pytest.fixture(scope="module")
def twin_log(twin_logs):
    base, true, paths = twin_logs
    return base, true, paths[0]


def test_plan_files_are_trajectories_within_the_stroke(twin_log, tmp_path):
    base, _, path = twin_log
    names = sorted(p.name for p in (path.parent / "plan").iterdir())
    assert names == ["chirp.toml", "ramps.toml", "steps.toml"]
    for name in names:
        p = trajectory.load(str(path.parent / "plan" / name))
        p.check(base)       # raises outside the stroke or the workspace
        plan._check_speed(p, base, name)


@pytest.fixture(scope="module")
def fitted(twin_logs):
    base, true, paths = twin_logs
    # The valve and latency fit has its own test (tests/test_identify_valve.py): left out here.
    return estimate.fit(base, [logs.read(p, base.control_period_s) for p in paths], max_samples=1000,
                        valve_windows=0)


def test_fit_recovers_the_drawn_rigs_mass(twin_logs, fitted):
    base, true, _ = twin_logs
    p = fitted.parameters["pneumatics.moving_mass_kg"][0]
    assert abs(p.value - true.pneumatics.moving_mass_kg) <= 0.05 * true.pneumatics.moving_mass_kg


def test_fit_recovers_the_drawn_rigs_friction(twin_logs, fitted):
    base, true, path = twin_logs
    res = fitted
    p = {k: v[0] for k, v in res.parameters.items()}
    tp = true.pneumatics
    for key, truth, tol in (("pneumatics.moving_mass_kg", tp.moving_mass_kg, 0.05),
                            ("pneumatics.viscous_friction_n_s_per_m", tp.viscous_friction_n_s_per_m, 0.10),
                            ("pneumatics.coulomb_friction_n", tp.coulomb_friction_n, 0.10),
                            ("pneumatics.static_friction_n", tp.static_friction_n, 0.10)):
        assert p[key].identified, key
        assert abs(p[key].value - truth) <= tol * truth, (key, p[key].value, truth)
    # The drawn rig differs from the base by tens of percent: the fit moved away from the start.
    assert abs(p["pneumatics.moving_mass_kg"].value - base.pneumatics.moving_mass_kg) > 0.1 * base.pneumatics.moving_mass_kg
    # Not asked for here (valve_windows=0): flagged, the base value kept, a wide interval around it.
    for key in ("valve.full_open_area_m2", "valve.natural_frequency_hz", "plant.latency_s"):
        assert not p[key].identified and p[key].ci95[1] >= 5 * p[key].value
    assert res.validation_nrmse < 0.1
    # The model describes this twin: the model check passes, each signal within its limit.
    check = res.model_check
    assert check["explained"], check["message"]
    assert set(check["signals"]) == {"mechanics_residual", "validation_nrmse"}
    assert not any("does not explain" in w for w in res.warnings)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "tpmgen.cli", *args], capture_output=True, text=True)


def _bad(tmp_path, good, edit, name):
    lines = good.read_text().splitlines()
    lines = edit(lines)
    p = tmp_path / name
    p.write_text("\n".join(lines[:60]) + "\n")
    return p


@pytest.mark.parametrize("case, column, row", [
    ("missing", "pa_2_pa", 1), ("time", "t_s", 11), ("nan", "x_3_m", 21), ("rate", "t_s", 3)])
def test_bad_logs_exit_2_naming_file_row_column(twin_log, tmp_path, case, column, row):
    _, _, good = twin_log
    header = good.read_text().splitlines()[0].split(",")

    def edit(lines):
        if case == "missing":
            j = header.index(column)
            return [",".join(f for i, f in enumerate(ln.split(",")) if i != j) for ln in lines]
        if case == "time":
            f = lines[row - 1].split(",")
            f[0] = "0.001"
            lines[row - 1] = ",".join(f)
        if case == "nan":
            f = lines[row - 1].split(",")
            f[header.index(column)] = "nan"
            lines[row - 1] = ",".join(f)
        if case == "rate":
            lines = [lines[0]] + [",".join([f"{0.01 * k:.6g}"] + ln.split(",")[1:]) for k, ln in enumerate(lines[1:])]
        return lines

    p = _bad(tmp_path, good, edit, f"{case}.csv")
    r = _cli("identify", "fit", str(p), "--rig", "default", "--out", str(tmp_path / "out.toml"))
    assert r.returncode == 2, r.stderr
    msg = r.stderr.strip()
    assert "\n" not in msg and "Traceback" not in msg
    assert str(p) in msg and f"row {row}" in msg and column in msg, msg
    assert not (tmp_path / "out.toml").exists()


def test_cli_json_shape_and_rig_check(twin_log, tmp_path, capsys, monkeypatch):
    from tpmgen.cli import main
    from tpmgen.identify import misfit, valve

    # The shape here, not the valve's accuracy (tests/test_identify_valve.py): too few windows
    # for the valve fit, which then keeps the base rig's values with a warning.
    monkeypatch.setattr(valve, "MIN_WINDOWS", 10**6)
    # And the plumbing of the model check's verdict (whether a log misfits:
    # tests/test_identify_misfit.py): with every limit at 0 every signal exceeds it.
    monkeypatch.setattr(misfit, "LIMITS", {k: 0.0 for k in misfit.LIMITS})
    _, _, good = twin_log
    short = tmp_path / "short.csv"
    short.write_text("\n".join(good.read_text().splitlines()[:900]) + "\n")
    out = tmp_path / "identified.toml"
    rc = main(["identify", "fit", str(short), "--rig", "default", "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    data = json.loads(captured.out)
    assert set(data) >= {"parameters", "fit_nrmse", "validation_nrmse"}
    assert "the valve and plant.latency_s are not identified" in captured.err
    assert data["parameters"]["plant.latency_s"]["identified"] is False
    for key in estimate.ALL_KEYS:
        entry = data["parameters"][key]
        assert set(entry) >= {"value", "ci95", "unit"} and len(entry["ci95"]) == 2
    assert _cli("rig", "check", str(out)).returncode == 0
    text = out.read_text()
    assert "identified" in text and "[controller.sliding]" in text
    check = data["model_check"]
    assert set(check) == {"explained", "signals", "message"} and check["explained"] is False
    sig = check["signals"]["mechanics_residual"]
    assert sig["exceeds"] and sig["ratio"] > 0 and sig["floor"] > 0 and sig["limit"] == 0.0
    said = [ln for ln in captured.err.splitlines() if "the model does not explain these logs" in ln]
    assert len(said) == 1 and "mechanics_residual" in said[0] and "floor" in said[0]
    assert check["message"] in data["warnings"]
    assert text.startswith("# MODEL MISFIT: tpmgen identify fit: the model does not explain these logs")
    assert "MODEL MISFIT (see the top of this file)" in text


def test_without_pressures_a_reduced_set_and_a_warning(twin_log, tmp_path, capsys):
    from tpmgen.cli import main

    _, _, good = twin_log
    lines = good.read_text().splitlines()[:900]
    header = lines[0].split(",")
    keep = [j for j, c in enumerate(header) if not (c.startswith("pa_") or c.startswith("pb_"))]
    p = tmp_path / "no-pressures.csv"
    p.write_text("\n".join(",".join(ln.split(",")[j] for j in keep) for ln in lines) + "\n")
    out = tmp_path / "reduced.toml"
    rc = main(["identify", "fit", str(p), "--rig", "default", "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    data = json.loads(captured.out)
    assert data["reduced"] is True and "no pressure columns" in captured.err
    for key in ("pneumatics.moving_mass_kg", "pneumatics.static_friction_n", "valve.full_open_area_m2"):
        assert data["parameters"][key]["identified"] is False
    assert main(["rig", "check", str(out)]) == 0


@pytest.fixture(scope="module")
def coupled_chirp(twin_logs):
    # The drawn rig with a 1.5 kg platform carried by the three links (the default rig's
    # coupling): the sliders are coupled through the Jacobian, the platform's weight on them.
    from tpmgen.sim import logfile, loop

    base, true, paths = twin_logs
    coupled = dataclasses.replace(true, platform=dataclasses.replace(true.platform, mass_kg=1.5))
    spec = paths[0].parent / "plan" / "chirp.toml"
    run = loop.run(trajectory.load(str(spec)), base, plant_rig=coupled, backend="firmware", seed=SEED)
    assert run.fault == 0, (run.fault, run.fault_step)
    lg = logs.read(logfile.write(run, paths[0].parent / "coupled-chirp.csv"), base.control_period_s)
    return base, coupled, lg


def test_a_model_without_the_coupling_is_said_not_to_fit_a_coupled_rig(coupled_chirp):
    base, _, lg = coupled_chirp
    res = estimate.fit(base, [lg], max_samples=200, valve_windows=0)
    check = res.model_check
    assert not check["explained"]
    assert check["signals"]["mechanics_residual"]["exceeds"], check["signals"]
    assert check["message"] in res.warnings and "mechanics_residual" in check["message"]


def test_the_fit_with_the_coupling_known_explains_it_and_finds_the_sliders_mass(coupled_chirp):
    base, coupled, lg = coupled_chirp
    knows = dataclasses.replace(base, platform=dataclasses.replace(base.platform, mass_kg=1.5))
    res = estimate.fit(knows, [lg], max_samples=1000, valve_windows=0)
    assert res.model_check["explained"], res.model_check["message"]
    p = res.parameters["pneumatics.moving_mass_kg"][0]
    assert p.identified
    assert abs(p.value - coupled.pneumatics.moving_mass_kg) <= 0.05 * coupled.pneumatics.moving_mass_kg
