"""The proof of the generated firmware (docs/proof.md): the entry points cover every target
function of the ABI table, the header carries the ACSL contracts, and Frama-C Eva raises no
alarm that docs/proof.md does not accept or list as open."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tpmgen.codegen import abi
from tpmgen.codegen.proof import entry_points
from tpmgen.codegen.contracts import PROVEN_WP_GROUPS, WP_GROUPS
from tpmgen.targets import prove, wp

REPO = Path(__file__).resolve().parents[1]
GENERATED = REPO / "generated_c"
NEED_WP = pytest.mark.skipif(not wp.why3_ready() and not os.environ.get("TPMGEN_NO_SKIP"),
                             reason="frama-c, why3 or z3 not installed (scripts/install-system-deps.sh)")
NEED_FRAMA_C = pytest.mark.skipif(shutil.which("frama-c") is None and not os.environ.get("TPMGEN_NO_SKIP"),
                                  reason="frama-c not installed (scripts/install-system-deps.sh)")


def test_every_target_function_has_an_entry_point_and_no_host_function_has_one():
    names = {e["function"] for e in entry_points()["entries"]}
    target = {f.name for f in abi.FUNCTIONS if abi.runs_on_target(f)}
    assert names == target
    for must in ("tpm_controller_init", "tpm_controller_step", "tpm_controller_set_gains", "tpm_command_decode",
                 "tpm_motion_submit", "tpm_motion_step", "tpm_ik", "tpm_fk", "tpm_ik_rates", "tpm_stfsmc_ufs",
                 "tpm_it2_reduce"):
        assert must in names
    assert not names & {"tpm_sim_run", "tpm_cell_run", "tpm_plant_step"}


def test_a_new_function_gets_an_entry_point_and_its_state_a_prepared_history():
    extra = abi.Function("tpm_controller_probe", "", "test", (abi.Arg("ctrl", "tpm_controller", (), "inout"),
                                                              abi.Arg("gain", "real")), "controller")
    data = entry_points(abi.FUNCTIONS + (extra,))
    entry = next(e for e in data["entries"] if e["function"] == "tpm_controller_probe")
    assert entry["prepared"] == [{"struct": "tpm_controller", "name": "ctrl"}]
    ctrl = next(s for s in data["states"] if s["struct"] == "tpm_controller")
    assert "tpm_controller_probe" in [c["name"] for c in ctrl["cases"]]


def test_header_carries_the_requires_of_the_abi_table():
    for precision in ("double", "float"):
        header = (GENERATED / precision / "tpm.h").read_text()
        assert "predicate tpm_controller_initialized(tpm_controller *p)" in header
        for fn in abi.FUNCTIONS:
            for req in abi.acsl_requires(fn):
                assert f"requires {req};" in header, (precision, fn.name, req)


def test_an_alarm_in_neither_list_is_reported_as_new(tmp_path):
    doc = tmp_path / "proof.md"
    doc.write_text("| precision | entry | file | function | kind | property | why it is false |\n|---|---|---|---|---|---|---|\n"
                   "| double | e | f.c | g | mem_access | \\valid(p) | the loop bound is n (proven by WP: ...) |\n")
    accepted = prove.accepted_alarms(doc)
    known = prove.Alarm("double", "e", "f.c", "g", "mem_access", "\\valid(p)")
    new = prove.Alarm("double", "e", "f.c", "g", "index_bound", "i < 7")
    result = prove.EntryResult("double", "e", 1.0, (known, new))
    assert prove.unexplained([result], accepted) == [new]
    doc.write_text("| double | e | f.c | g | mem_access | \\valid(p) |  |\n")
    with pytest.raises(Exception, match="7 cells"):
        prove.accepted_alarms(doc)


@NEED_FRAMA_C
def test_eva_finds_an_alarm_in_a_broken_copy(tmp_path):
    """The check can fail: an out-of-bounds write put into a copy of the firmware is an alarm."""
    copy = tmp_path / "generated_c"
    shutil.copytree(GENERATED / "double", copy / "double")
    shutil.copytree(GENERATED / "proof", copy / "proof")
    src = copy / "double" / "tpm_fuzzy.c"
    text = src.read_text()
    marker = "tpm_status tpm_stfsmc_ufs(tpm_real k, tpm_real *ufs)\n{"
    assert marker in text
    src.write_text(text.replace(marker, marker + "\n    int spoil[2];\n    spoil[(int)(k > 0.0) * 2] = 0;\n"
                                "    (void)spoil;"))
    result = prove.run_entry(copy, "double", "tpm_proof_stfsmc_ufs")
    assert any(a.kind == "index_bound" and a.function == "tpm_stfsmc_ufs" for a in result.alarms), result.alarms


@NEED_FRAMA_C
@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_proven_entry_points_have_no_alarm(precision):
    """The entry points docs/proof.md lists as proven (IK, the IK rates, FK, the motion queue's
    init, u_fs, the flow function, the default gains...), all in one analysis per precision: no
    alarm at all, neither accepted nor open ones."""
    result = prove.run_together(GENERATED, precision, prove.SUITE_PROVEN_ENTRIES)
    assert result.alarms == (), "\n".join(a.row() for a in result.alarms)


@NEED_FRAMA_C
@pytest.mark.xfail(not os.environ.get("TPMGEN_PROVE"), run=False, strict=True,
                   reason="`make prove` takes minutes of CPU (docs/proof.md, CI): its own CI step, .ci/prove; "
                          "TPMGEN_PROVE=1 to run it here")
def test_make_prove_passes():
    """`make prove`'s check, every entry point in double and float (docs/proof.md)."""
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "prove.py")], capture_output=True, text=True,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]


@NEED_WP
@pytest.mark.parametrize("group", PROVEN_WP_GROUPS)
def test_the_wp_properties_stay_proven(group):
    """WP (Qed and Z3 through Why3) proves every goal of each proven property, in double: the
    decoder's reads all below n (every memory access of tpm_command_decode and its helpers,
    from the loop invariants of its parser), a latched fault holding the safe state through
    tpm_controller_step (and tpm_controller_link_alive keeping it), the supervisor passing a
    step only with every volt in [0, 10], the adaptive laws' updates and initial consequents
    inside their projections, and every other clamped formula output (the valve voltage in
    [0, 10]) inside its bounds (the last two in WP's real model). A change that breaks one (an
    invariant, a contract, the code) leaves a goal unproven."""
    result = wp.run_group(GENERATED, "double", group)
    assert result.total > 0
    assert result.proved == result.total, "\n".join(result.not_proved)


def test_every_projection_contract_is_in_a_proven_group():
    """Each formula the printer gives a projection ensures (a Min/Max clamp onto bounds of
    gains or constants) is proven by a group of PROVEN_WP_GROUPS, and the adaptive laws'
    updates have theirs."""
    proven = {f for g in PROVEN_WP_GROUPS for f in WP_GROUPS[g]["functions"]}
    for precision in ("double", "float"):
        text = (GENERATED / precision / "tpm_formulas.h").read_text()
        with_contract = set(re.findall(r"ensures projection_[^;]*;[^{]*?static inline void (tpm__f_\w+)\(", text))
        assert {"tpm__f_alpha_update", "tpm__f_rho_update", "tpm__f_initial_consequents",
                "tpm__f_valve_voltage"} <= with_contract, (precision, with_contract)
        assert with_contract <= proven, (precision, with_contract - proven)
        assert "tpm__f_sliding_surface" not in with_contract


@NEED_WP
def test_wp_finds_a_volt_the_supervisor_no_longer_checks(tmp_path):
    """The proof can fail: with the supervisor's upper volt check removed from a copy of the
    firmware, its ensures volts_in_range is no longer proven."""
    copy = tmp_path / "generated_c"
    shutil.copytree(GENERATED / "double", copy / "double")
    src = copy / "double" / "tpm_supervisor.c"
    text = src.read_text()
    check = " || !(volts[i] <= TPM_VOLTAGE_MAX_V)"
    assert text.count(check) == 1
    src.write_text(text.replace(check, ""))
    result = wp.run_group(copy, "double", "supervisor_volts_in_range")
    assert result.proved < result.total
    assert any("volts_in_range" in g or "invariant" in g for g in result.not_proved), result.not_proved
