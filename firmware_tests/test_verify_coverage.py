"""`verify` covers every public function of the ABI: each one is named by at least one
signal (with its max error) on every target, and a function without one fails verify."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from emulated import emulated_params

from tpmgen.codegen import abi
from tpmgen.targets import build as targets, toolchains
from tpmgen.targets.verify_functions import by_function, unverified_functions

TPMGEN = Path(sys.executable).with_name("tpmgen")
PUBLIC = [fn.name for fn in abi.FUNCTIONS]


def assert_covers_everything(summary: dict) -> None:
    assert summary["unverified_functions"] == [], summary["unverified_functions"]
    assert list(summary["functions"]) == PUBLIC          # every one, in the ABI table's order
    failing = [s for s in summary["signals"] if not s["passed"]]
    assert not failing, failing
    for name, entry in summary["functions"].items():
        assert entry["signals"] and entry["max_abs_err"] >= 0 and entry["passed"], name
    assert summary["passed"]


@pytest.mark.parametrize("precision", ["double", "float"])
def test_every_public_function_has_a_verify_signal_on_the_host(rig, precision):
    summary = targets.verify("host", rig, precision, cases=100)
    assert_covers_everything(summary)
    names = {s["signal"] for s in summary["signals"]}
    # The controller on single steps and on whole closed-loop sequences, for every law; the
    # command link; the closed loop in one call.
    for law in ("ait2fc-stfsmc", "pid", "smc"):
        assert {f"controller_single_step_{law}_v", f"controller_sequence_{law}_v",
                f"controller_set_gains_{law}_v"} <= names
    assert {"command_decode_status", "motion_submit_status", "sim_run_vs_steps", "cell_run_vs_sim_run"} <= names
    if precision == "double":
        # Bit-identical where the reference evaluates the firmware's blocks with its operations.
        exact = {s["signal"]: s["max_abs_err"] for s in summary["signals"] if s["function"] in (
            "tpm_controller_step", "tpm_controller_set_gains", "tpm_sim_run", "tpm_ik_rates", "tpm_stfsmc_ufs",
            "tpm_gains_default", "tpm_controller_tick", "tpm_controller_link_alive")}
        assert all(v == 0.0 for v in exact.values()), exact


def test_a_function_without_a_signal_is_reported_and_fails(rig):
    summary = targets.verify("host", rig, "double", cases=20)
    signals = [s for s in summary["signals"] if s["function"] != "tpm_motion_submit"]
    assert unverified_functions(signals) == ["tpm_motion_submit"]
    assert "tpm_motion_submit" not in by_function(signals)
    # A signal that names no function does not count for any.
    assert unverified_functions([dict(s, function="") for s in summary["signals"]]) == PUBLIC


def test_verify_fails_when_a_function_loses_its_signals(rig, monkeypatch, capsys):
    """The whole path: verify_functions without tpm_motion_submit's signals, and `tpmgen
    verify --json` reports the function unverified, fails and exits 1, every signal passing."""
    from tpmgen import cli
    from tpmgen.targets import verify_functions as vf

    full = vf.verify_functions

    def without_submit(*a, **kw):
        return [r for r in full(*a, **kw) if r.function != "tpm_motion_submit"]

    monkeypatch.setattr(vf, "verify_functions", without_submit)
    code = cli.main(["verify", "--precision", "double", "--cases", "20", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert all(s["passed"] for s in out["signals"])
    assert out["unverified_functions"] == ["tpm_motion_submit"] and "tpm_motion_submit" not in out["functions"]
    assert out["passed"] is False and code == 1


def test_a_failing_signal_fails_its_function(rig):
    summary = targets.verify("host", rig, "float", cases=20)
    signals = [dict(s, passed=False) if s["signal"] == "motion_init" else s for s in summary["signals"]]
    assert by_function(signals)["tpm_motion_init"]["passed"] is False
    assert by_function(signals)["tpm_ik"]["passed"] is True


def test_verify_json_lists_every_function(tmp_path):
    proc = subprocess.run([str(TPMGEN), "verify", "--precision", "float", "--cases", "50", "--json"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert {"target", "precision", "cases", "max_abs_err", "max_rel_err", "passed"} <= set(out)
    assert {s["function"] for s in out["signals"]} == set(PUBLIC)


@pytest.mark.toolchain
@pytest.mark.parametrize("target,precision", emulated_params())
def test_every_public_function_has_a_verify_signal_on_the_emulated_targets(emulated_verify, target, precision):
    reason = toolchains.unavailable(target, run=True)
    if reason:
        pytest.skip(reason)
    summary = emulated_verify(target, precision)
    assert_covers_everything(summary)
    disagreeing = [a for a in summary["host_agreement"] if not a["passed"]]
    assert not disagreeing, disagreeing
    called = {a["name"].split(".")[0] for a in summary["host_agreement"]}
    # Every function ran on the target and was compared with the host build, except the closed
    # loops in one call, which verify checks on the target against their parts there
    # (verify_functions._without_host_comparison says why).
    assert set(PUBLIC) - {"tpm_cell_run", "tpm_sim_run"} <= called
