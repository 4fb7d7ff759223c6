"""Processor-in-the-loop: the generated vector runner, on the host and on emulated targets."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from emulated import emulated_params

from tpmgen.model.plant import N_PLANT_STATES
from tpmgen.targets import build as targets, pil, toolchains
from tpmgen.targets.verify import TARGET_TOLERANCES, verify_host
from tpmgen.errors import TpmError

REPO = Path(__file__).resolve().parents[1]
GENERATED = REPO / "generated_c"


def need(target: str) -> None:
    reason = toolchains.unavailable(target, run=True)
    if reason:
        pytest.skip(reason)


def host_runner(precision: str, max_n: int = 2000) -> Path:
    need("host")
    return targets.cross_build("host", GENERATED, precision, runner_max_n=max_n).runner


def open_host(precision: str, argv=None, **kw) -> pil.TargetFirmware:
    from tpmgen.hostbuild import compile_shared
    from tpmgen.firmware import _read_int_macros

    header = GENERATED / precision / "tpm.h"
    lib = compile_shared(GENERATED / precision, f"tpm_{precision}")
    argv = argv or [str(host_runner(precision))]
    return pil.TargetFirmware(lib, precision, _read_int_macros(header), argv, targets._spec_hash(header), **kw)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_host_runner_is_bit_identical_to_the_ctypes_binding(rig, precision):
    """Same compiler, same flags: every output of every call must be equal to the last bit,
    which checks the wire format, argument order and struct (de)serialisation."""
    with open_host(precision) as fw:
        results = verify_host(rig, fw, cases=200, seed=3)
        sim = fw.simulate(np.tile(fw.ik_rates(np.asarray(rig.geometry.home_m), [0.01, 0, 0], [0, 0, 0], [0, 0, 0]),
                                  (40, 1, 1)), seed=2)
        report = fw.agreement_report()
        assert fw.close() == 0
    assert len(results) > 5    # every signal of verify_host went through the runner
    assert sim["state"].shape == (40, 3, N_PLANT_STATES)
    names = {a["name"].split(".")[0] for a in report}
    assert {"tpm_ik", "tpm_fk", "tpm_plant_step", "tpm_sim_run"} <= names
    differing = [a for a in report if a["identical"] != a["values"] or a["status_mismatches"]]
    assert not differing, differing


def test_struct_state_comes_back_from_the_target(rig):
    with open_host("double") as fw:
        plant = fw.plant(fw.ik(np.asarray(rig.geometry.home_m)), seed=5)
        plant.step([6.0, 4.0, 5.5])
        assert plant.time_s == pytest.approx(rig.control_period_s)
        assert plant.struct.rng_state != 0
        ctrl = fw.controller()
        assert ctrl.struct.gains.c1 != 0.0   # tpm_gains_default ran on the runner


def test_error_status_travels_like_on_the_host(rig):
    from tpmgen.errors import UnreachableError

    with open_host("double") as fw:
        with pytest.raises(UnreachableError):
            fw.ik([0.6, 0.0, -0.6])
        assert fw.agreement["tpm_ik.status"].status_mismatches == 0


def test_runner_from_other_sources_is_refused(monkeypatch):
    monkeypatch.setattr(pil, "abi_signature", lambda *a: "0" * 16)
    with pytest.raises(pil.TargetError, match="regenerate"):
        open_host("double")


def test_malformed_request_stops_the_runner_with_its_exit_code():
    runner = pil.RunnerProcess([str(host_runner("double"))], timeout_s=30)
    pil.read_greeting(runner)
    runner.send(struct.pack("<I", 9999))
    with pytest.raises(pil.TargetError, match="exit code 3"):
        runner.recv(4)
    assert "malformed request" in runner.stderr_text()


def test_caller_sized_array_beyond_capacity_is_refused_before_sending(rig):
    small = targets.cross_build("host", GENERATED, "double", runner_max_n=8).runner
    with open_host("double", argv=[str(small)]) as fw:
        assert fw.greeting.max_n == 8
        refs = np.tile(fw.ik_rates(np.asarray(rig.geometry.home_m), [0, 0, 0], [0, 0, 0], [0, 0, 0]), (9, 1, 1))
        with pytest.raises(TpmError, match="TPM_RUNNER_MAX_N = 8"):
            fw.simulate(refs)
        assert fw.simulate(refs[:8])["volts"].shape == (8, 3)


def test_ulp_distance_counts_representable_numbers():
    one = np.float32(1.0)
    assert pil.ulp_distance(np.array([one]), np.array([np.nextafter(one, np.float32(2))]))[0] == 1
    assert pil.ulp_distance(np.array([np.float32(-0.0)]), np.array([np.float32(0.0)]))[0] == 0
    tiny = np.float64(5e-324)
    assert pil.ulp_distance(np.array([-tiny]), np.array([tiny]))[0] == 2


# ---------------------------------------------------------------- emulated targets


@pytest.mark.toolchain
@pytest.mark.parametrize("target,precision", emulated_params())
def test_emulated_target_passes_the_host_vectors(emulated_verify, target, precision):
    """1000 random vectors per function and the 2 s plant run, on the emulator: within the
    reference tolerances, and within TARGET_TOLERANCES of the host build call by call."""
    need(target)
    summary = emulated_verify(target, precision)
    failing = [s for s in summary["signals"] if not s["passed"]]
    assert not failing, failing
    disagreeing = [a for a in summary["host_agreement"] if not a["passed"]]
    assert not disagreeing, disagreeing
    assert summary["passed"] and summary["runner_exit_code"] == 0
    assert summary["target_calls"] > 5000
    if (target, precision) == ("crio", "double"):
        bound = TARGET_TOLERANCES["crio"]["double"]
        assert all(a["identical"] == a["values"] or a["max_rel"] <= bound.max_rel for a in summary["host_agreement"])


@pytest.mark.toolchain
def test_emulated_closed_loop_matches_the_host():
    """The whole closed loop (tpm_sim_run, 1 s) on the Cortex-M4F against the host float build,
    on the ideal plant: on the twin the law limit-cycles, and a loop that amplifies every ulp
    of libm's difference between the two builds says nothing about the ports' agreement."""
    from tpmgen import config

    rig = config.load_rig("ideal")
    need("cortex-m4f")
    with targets.open_target("cortex-m4f", rig, "float") as fw:
        home = np.asarray(rig.geometry.home_m)
        refs = np.array([fw.ik_rates(home + [0.02 * np.sin(2 * k * rig.control_period_s), 0, 0],
                                     [0.04 * np.cos(2 * k * rig.control_period_s), 0, 0], [0, 0, 0], [0, 0, 0])
                         for k in range(200)])
        out = fw.simulate(refs, seed=4)
        report = {a["name"]: a for a in fw.agreement_report()}
    assert np.all(np.isfinite(out["state"]))
    bound = TARGET_TOLERANCES["cortex-m4f"]["float"]
    for key in ("tpm_sim_run.state_log", "tpm_sim_run.volts_log", "tpm_sim_run.meas_log"):
        assert bound.admits(report[key]), report[key]


@pytest.mark.toolchain
@pytest.mark.xdist_group("emulated-verify-crio-double")
def test_cli_verify_target_json(capsys):
    """The command line's entry point in this process (the same parsing, JSON and exit code as
    the console script), beside the crio double verify, whose reference runs it shares."""
    from tpmgen.cli import main

    need("crio")
    code = main(["verify", "--target", "crio", "--precision", "double", "--cases", "200", "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    out = json.loads(captured.out)
    assert out["target"] == "crio" and out["precision"] == "double" and out["passed"] is True
    assert {"cases", "max_abs_err", "max_rel_err", "signals", "host_agreement"} <= set(out)


@pytest.mark.toolchain
def test_emulated_closed_loop_of_the_smooth_law_matches_the_host_on_the_twin():
    """The smooth law's closed loop (tpm_sim_run, 1 s) on the Cortex-M4F against the host
    float build, on the default rig (the twin, every effect on but the tubes), where it does not
    limit-cycle. The float arithmetic is the same on both (IEEE single, no contraction); the
    libms are not: newlib's and glibc's expf differ by an ulp at some arguments (within
    TARGET_TOLERANCES' per-call bound, which `tpmgen verify` checks function by function), and
    the twin's plant calls expf at every RK4 stage of a moving piston, in the friction map's
    Stribeck curve. So: with that curve off in the simulated plant (stribeck_velocity_m_per_s =
    0, the controller unchanged) the whole second is bit-identical, every other effect
    included; with it on, the first difference is an ulp or two in a piston's velocity (the
    state expf enters; the position moves by v h, far below its own ulp), the measurements and
    commands stay identical until the encoder rounds one piston's position to the other side
    of a count, and from there the two closed loops are different runs of the same law
    (measured: a velocity 3 ulps apart at its first difference, within the bound below)."""
    import dataclasses

    from tpmgen import config
    from tpmgen.firmware import Firmware

    rig = config.load_rig("default")
    need("cortex-m4f")
    no_stribeck = dataclasses.replace(rig, friction=dataclasses.replace(
        rig.friction, stribeck_velocity_m_per_s=(0.0,) * 3))
    host = Firmware.load("float")
    with targets.open_target("cortex-m4f", rig, "float") as fw:
        home = np.asarray(rig.geometry.home_m)
        refs = np.array([fw.ik_rates(home + [0.02 * np.sin(2 * k * rig.control_period_s), 0, 0],
                                     [0.04 * np.cos(2 * k * rig.control_period_s), 0, 0], [0, 0, 0], [0, 0, 0])
                         for k in range(200)])
        runs = {name: (fw.simulate(refs, seed=4, law="ait2fc-stfsmc-smooth", plant_params=plant),
                       host.simulate(refs, seed=4, law="ait2fc-stfsmc-smooth", plant_params=plant))
                for name, plant in (("twin", rig), ("no_stribeck", no_stribeck))}
    for emulated, on_host in runs.values():
        assert np.all(np.isfinite(emulated["state"]))
    emulated, on_host = runs["no_stribeck"]
    for key in ("state", "meas", "volts"):
        np.testing.assert_array_equal(emulated[key], on_host[key], err_msg=key)
    emulated, on_host = runs["twin"]

    def first_difference(key):
        rows = np.nonzero((emulated[key] != on_host[key]).reshape(len(refs), -1).any(axis=1))[0]
        return int(rows[0]) if rows.size else len(refs)

    k_state, k_meas, k_volts = first_difference("state"), first_difference("meas"), first_difference("volts")
    assert k_state < k_meas <= k_volts, (k_state, k_meas, k_volts)
    diff = emulated["state"][k_state] != on_host["state"][k_state]
    assert np.all(np.nonzero(diff)[1] == 1), np.argwhere(diff)          # velocities alone
    # The bound of that first difference. The period starts from equal states, so only the
    # Stribeck weights e = expf(-(v/v_s)^2) differ: each libm within an ulp of exp, so by two
    # ulps of 1 (2^-22) at most. The force (F_S - F_C) e, F_S - F_C = (K_s - K_c) x the axis
    # factor (the seal load cancels), reaches the accelerations through the coupled mass
    # matrix (M >= m_slider I: |M^-1 dF| <= |dF|_2 / m_slider, three sliders) over the period
    # T; each sub-step's velocity sum, rounded in both builds, adds at most an ulp of v.
    pn = rig.pneumatics
    d_force = (pn.static_friction_n - pn.coulomb_friction_n) * max(rig.friction.axis_factor) * 2.0**-22
    ulp = np.spacing(np.abs(on_host["state"][k_state][diff]).astype(np.float32)).astype(float)
    bound = rig.control_period_s * np.sqrt(3) * d_force / pn.moving_mass_kg + rig.sampling.plant_substeps * ulp
    dv = np.abs(emulated["state"][k_state][diff] - on_host["state"][k_state][diff])
    assert np.all(dv <= bound), (dv, bound)
    if k_meas < len(refs):
        delta = emulated["meas"][k_meas] - on_host["meas"][k_meas]
        count = rig.sensors.encoder_resolution_m
        flipped = np.abs(delta[:, 0])
        # a position reading a count apart: two float readings of about 0.2 m, each rounded to
        # within half its ulp (1.5e-8 m)
        assert np.sum(flipped > 0) >= 1 and np.all(np.abs(flipped[flipped > 0] - count) <= 3e-8), delta
