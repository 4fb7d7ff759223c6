"""`make prove`'s verdict without Frama-C: a synthetic Eva report (-report-csv) parsed into
alarms, judged against docs/proof.md's accepted rows and the open list, and the script's exit
code on a recorded run (--replay)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from tpmgen.targets import prove

REPO = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("prove_script", REPO / "scripts" / "prove.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module

# The columns Frama-C 25's -report-csv writes (tab-separated).
HEADER = "directory\tfile\tline\tfunction\tproperty kind\tstatus\tproperty\n"
REPORT = (HEADER
          + "/g/double\ttpm_fuzzy.c\t41\ttpm_it2_reduce\tis_nan_or_infinite\tUnknown\t\\is_finite((double)(a / b))\n"
          + "/g/double\ttpm_fuzzy.c\t55\ttpm_it2_reduce\tindex_bound\tValid\ti < 7\n"
          + "/g/double\ttpm_util.c\t12\ttpm__zero\tmem_access\tUnknown\t\\valid(p +   i)\n"
          + "/usr/share/frama-c/libc\tmath.h\t90\tsqrt\tprecondition\tUnknown\tx >= -0.\n"
          + "/g/proof\ttpm_proof.c\t300\ttpm_proof_e\tassertion\tInvalid\tstatus == 0 ==> \\is_finite(x)\n")
DOC_HEAD = ("| precision | entry | file | function | kind | property | why it is false |\n"
            "|---|---|---|---|---|---|---|\n")


def _results(tmp_path):
    report = tmp_path / "report.csv"
    report.write_text(REPORT, encoding="utf-8")
    return [prove.EntryResult("double", "tpm_proof_e", 1.0, prove.parse_report(report, "double", "tpm_proof_e"))]


def test_the_report_yields_every_unproven_check_once_without_lines(tmp_path):
    alarms = _results(tmp_path)[0].alarms
    assert [a.row() for a in alarms] == [
        "double | tpm_proof_e | tpm_fuzzy.c | tpm_it2_reduce | is_nan_or_infinite | \\is_finite((double)(a / b))",
        "double | tpm_proof_e | tpm_proof.c | tpm_proof_e | assertion | status == 0 ==> \\is_finite(x)",
        "double | tpm_proof_e | tpm_util.c | tpm__zero | mem_access | \\valid(p + i)",
    ]


def test_an_alarm_neither_accepted_nor_open_fails_and_listed_ones_pass(tmp_path):
    results = _results(tmp_path)
    div, assertion, zero = results[0].alarms
    doc = tmp_path / "proof.md"
    doc.write_text(DOC_HEAD + f"| {div.row()} | b > 2^-100 before the division (WP: ...) |\n", encoding="utf-8")
    accepted = prove.accepted_alarms(doc)
    v = prove.verdict(results, accepted, {zero.key()})
    assert not v.passed and v.new == (assertion,)
    assert v.accepted == (div,) and v.known_open == (zero,)
    # An open alarm of an entry point that was run but not raised is reported as gone;
    # one of an entry point not run is not judged.
    stale = ("double", "tpm_proof_e", "tpm_km.c", "f", "index_bound", "k < 3")
    other = ("float", "tpm_proof_e", "tpm_km.c", "f", "index_bound", "k < 3")
    v = prove.verdict(results, accepted, {zero.key(), assertion.key(), stale, other})
    assert v.passed and v.gone == (stale,)
    # The same property in the other precision is another alarm.
    floats = [prove.EntryResult("float", "tpm_proof_e", 1.0,
                                tuple(prove.Alarm("float", *a.key()[1:]) for a in results[0].alarms))]
    assert len(prove.verdict(floats, accepted, {zero.key(), assertion.key()}).new) == 3


def test_the_script_exits_1_on_a_new_alarm_of_a_recorded_run_and_0_once_it_is_listed(tmp_path, capsys):
    results = _results(tmp_path)
    record = tmp_path / "run.json"
    record.write_text(json.dumps({"eva_precision": 1, "wall_s": 1.0, "entries": [
        {"precision": r.precision, "entry": r.entry, "seconds": 1.0, "cpu_seconds": 1.0,
         "alarms": [a.row() for a in r.alarms]} for r in results]}), encoding="utf-8")
    doc = tmp_path / "proof.md"
    doc.write_text(DOC_HEAD, encoding="utf-8")
    open_list = tmp_path / "open.txt"
    args = ["--replay", str(record), "--doc", str(doc), "--open-alarms", str(open_list)]
    main = _script().main
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "3 new alarm(s)" in err and "| tpm__zero | mem_access | \\valid(p + i) |" in err
    open_list.write_text("# open\n" + "".join(a.row() + "\n" for a in results[0].alarms), encoding="utf-8")
    assert main(args) == 0
    record.write_text("{}", encoding="utf-8")
    assert main(args) == 2
    assert "not a record" in capsys.readouterr().err
