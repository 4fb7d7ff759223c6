"""Leakage from the pressures at rest (tpmgen.identify.leakage) on a twin with the cylinder's
leakage on: the plan's slow ramps (a third of their length) on a rig whose piston, atmosphere
and valve null leakage and dead length differ from the base; the estimate against the drawn
values, and the dead length kept as not identified by the fit."""

from __future__ import annotations

import dataclasses

import pytest

from tpmgen import config, trajectory
from tpmgen.identify import estimate, leakage, logs, plan

TRUE = {"piston": 2.6e-11, "atmosphere": 3.0e-12, "null": 1.12e-10, "dead": 0.022}


@pytest.fixture(scope="module")
def rest_logs(tmp_path_factory):
    from tpmgen.sim import logfile, loop

    from test_identify import identify_base   # the twin the identified model describes

    base = identify_base()
    true = dataclasses.replace(
        base, cylinder=dataclasses.replace(base.cylinder, piston_leak_kg_per_s_pa=TRUE["piston"],
                                           atmosphere_leak_kg_per_s_pa=TRUE["atmosphere"]),
        valve=dataclasses.replace(base.valve, null_leakage_kg_per_s_pa=TRUE["null"]),
        pneumatics=dataclasses.replace(base.pneumatics, dead_length_m=TRUE["dead"]))
    out = tmp_path_factory.mktemp("leak")
    spec = next(p for p in plan.write(base, out / "plan", scale=0.3) if p.name == "ramps.toml")
    run = loop.run(trajectory.load(str(spec)), base, plant_rig=true, backend="firmware", seed=5)
    assert run.fault == 0, (run.fault, run.fault_step)
    return base, [logs.read(logfile.write(run, out / "ramps.csv"), base.control_period_s)]


def test_null_and_piston_leakage_from_the_rest_windows(rest_logs):
    base, lgs = rest_logs
    est, detail = leakage.fit(base, lgs, base.sensors.pressure_noise_std_pa)
    assert est is not None, detail
    assert detail["rest_windows"] >= 20
    v, lo, hi = est["valve.null_leakage_kg_per_s_pa"]
    assert abs(v - TRUE["null"]) <= 0.10 * TRUE["null"] and lo <= TRUE["null"] <= hi, (v, lo, hi)
    v, lo, hi = est["cylinder.piston_leak_kg_per_s_pa"]
    assert abs(v - TRUE["piston"]) <= 0.5 * TRUE["piston"] and lo <= TRUE["piston"] <= hi, (v, lo, hi)
    # The base's null leakage is 30 % lower: the estimate moved away from it.
    assert abs(est["valve.null_leakage_kg_per_s_pa"][0] - base.valve.null_leakage_kg_per_s_pa) > \
        0.15 * base.valve.null_leakage_kg_per_s_pa


def test_fit_reports_the_dead_length_as_not_identified(rest_logs):
    base, lgs = rest_logs
    params, warnings = {}, []
    estimate._leakage(base, lgs, base.sensors.pressure_noise_std_pa, params, warnings)
    dead = params["pneumatics.dead_length_m"][0]
    assert not dead.identified and dead.value == base.pneumatics.dead_length_m
    assert dead.ci95[0] <= 0.1 * dead.value and dead.ci95[1] >= 10 * dead.value
    assert params["valve.null_leakage_kg_per_s_pa"][0].identified
    # Said, not kept silently: the note and a warning carry the profile's figures and the reason.
    assert dead.note.startswith("not identifiable from these logs") and "profile gives" in dead.note
    said = [w for w in warnings if w.startswith("pneumatics.dead_length_m: not identifiable")]
    assert len(said) == 1 and "x1 + Delta" in said[0]
