"""The proof of the generated firmware: Frama-C Eva over every entry point of
generated_c/proof/tpm_proof.c, in double and in float, and the check of the alarms against the
ones docs/proof.md accepts (docs/proof.md says what is proven and under which assumptions).

An alarm is everything the analysis could not prove: a run-time error it could not exclude
(uninitialised read, out-of-bounds access, overflow, invalid conversion...), a precondition
of a called function (the firmware's ACSL requires, the C library's), or an assertion of the
entry points. It is identified without its line number (precision, entry point, file,
function, kind, property), so that unrelated edits do not move it.
"""

from __future__ import annotations

import csv
import os
import re
import shutil
import subprocess
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tpmgen.codegen.proof import entry_points
from tpmgen.errors import ToolchainError

# Eva's settings (docs/proof.md, "Settings"). Double is analysed on a 64-bit machine, float
# on a 32-bit one (the Cortex-M4F: 32-bit int, long and pointers; IEEE binary32 operations,
# each rounded to float, no FMA: the firmware is compiled with -ffp-contract=off).
MACHDEPS = {"double": "x86_64", "float": "x86_32"}
DEFAULT_EVA_PRECISION = 1
DEFAULT_TIMEOUT_S = 600.0     # CPU s per analysis; one that does not finish is an alarm
EVA_OPTIONS = (
    "-warn-special-float", "non-finite",  # a NaN or an infinity made by an operation is an alarm
    "-eva-no-alloc-returns-null",         # the entry points' message buffers (malloc) exist
    "-eva-alloc-builtin", "fresh",        # ... each of exactly its length
    "-eva-split-return", "full",          # each status of a call keeps its own state
    "-eva-split-limit", "400",            # a message length: each value its own state (one buffer size)
    # The gains check stops at the first gain out of range: one state per path, which the check
    # and its callers keep apart (the default slevel joins them, and the gains' bounds with
    # them) so that after a successful check every gain is known inside its range.
    "-eva-slevel-function", "gains_valid:1000,tpm_controller_init:1000,tpm_controller_set_gains:1000",
    "-eva-msg-key=-summary",
)
# Entry points whose analysis reaches the command decoder: after Eva, WP proves in the same
# session the decoder's loop invariants and the alarms Eva emitted there (docs/proof.md, "Proven
# by WP"), so that the report's consolidated status counts what either proved.
_DECODER_ENTRIES = {"tpm_proof_command_decode", "tpm_proof_motion_submit", "tpm_proof_motion_step", "tpm_proof_all"}


def _wp_after_eva(entry: str, together=()) -> list[str]:
    if entry not in _DECODER_ENTRIES and not _DECODER_ENTRIES & set(together):
        return []
    from tpmgen.codegen.contracts import WP_GROUPS
    return ["-then", "-wp", "-wp-fct", ",".join(WP_GROUPS["decoder_reads_within_n"]["functions"]),
            "-wp-prover", "qed,z3", "-wp-timeout", "20", "-wp-par", "2", "-wp-msg-key=-pedantic-assigns"]


# Kinds of the report's rows that are not checks of the code analysed (the C library's
# own assigns/from clauses; a function's preconditions are counted at each call site).
_NOT_CHECKS = {"assigns clause", "from clause", "precondition", "postcondition", "behavior"}


@dataclass(frozen=True, order=True)
class Alarm:
    precision: str
    entry: str
    file: str
    function: str
    kind: str
    property: str

    def key(self) -> tuple[str, ...]:
        return (self.precision, self.entry, self.file, self.function, self.kind, self.property)

    def row(self) -> str:
        return " | ".join(self.key())


@dataclass(frozen=True)
class EntryResult:
    precision: str
    entry: str
    seconds: float
    alarms: tuple[Alarm, ...]
    cpu_seconds: float = 0.0


def frama_c() -> str | None:
    return shutil.which("frama-c")


ALL_ENTRY = "tpm_proof_all"      # every entry point in one analysis (the histories analysed once)

# Entry points proven free of alarms in double and float (docs/proof.md, "Status"): the test
# suite analyses them together, once per precision (firmware_tests/test_prove.py), so that a
# change that adds an alarm to one of them fails there as well as in `make prove`.
PROVEN_ENTRIES = ("tpm_proof_ik", "tpm_proof_ik_rates", "tpm_proof_fk", "tpm_proof_motion_init", "tpm_proof_stfsmc_ufs",
                  "tpm_proof_flow_function", "tpm_proof_gains_default", "tpm_proof_rpa_deriv", "tpm_proof_rpa_FG",
                  "tpm_proof_it2_reduce", "tpm_proof_segment_eval", "tpm_proof_command_decode",
                  "tpm_proof_motion_submit", "tpm_proof_motion_step")
# The entry points that reach the decoder are proven by Eva and then WP in one session (the
# decoder's about 45 s of CPU per precision, the motion queue's history some 200 s more); the
# suite runs the others together, and the decoder's WP goals on their own
# (firmware_tests/test_prove.py), `make prove` all of them.
SUITE_PROVEN_ENTRIES = tuple(e for e in PROVEN_ENTRIES if e not in _DECODER_ENTRIES)


def entry_names() -> list[str]:
    return [e["name"] for e in entry_points()["entries"]]


def _normalise(prop: str) -> str:
    return re.sub(r"\s+", " ", prop).strip()


def run_together(generated: Path, precision: str, entries, eva_precision: int = DEFAULT_EVA_PRECISION,
                 timeout_s: float = DEFAULT_TIMEOUT_S) -> EntryResult:
    """Eva on several entry points in one analysis (one parse): a main that calls any one of
    them (a nondeterministic choice), so the alarms are those of their union."""
    entries = list(entries)
    unknown = sorted(set(entries) - set(entry_names()))
    if unknown:
        raise ToolchainError(f"not entry points of tpm_proof.c: {', '.join(unknown)}")
    cases = "".join(f"    case {i}:\n        {e}();\n        break;\n" for i, e in enumerate(entries))
    main = ('#include "__fc_builtin.h"\n' + "".join(f"void {e}(void);\n" for e in entries)
            + "void tpm_proof_together(void)\n{\n"
            + f"    switch (Frama_C_interval(0, {len(entries) - 1})) {{\n{cases}    default:\n        break;\n    }}\n}}\n")
    with tempfile.TemporaryDirectory(prefix="tpmgen-prove-main-") as tmp:
        src = Path(tmp) / "tpm_proof_together.c"
        src.write_text(main, encoding="utf-8")
        result = run_entry(generated, precision, "tpm_proof_together", eva_precision, timeout_s, (src,),
                           together=entries)
    return result


def run_entry(generated: Path, precision: str, entry: str, eva_precision: int = DEFAULT_EVA_PRECISION,
              timeout_s: float = DEFAULT_TIMEOUT_S, extra_sources=(), together=()) -> EntryResult:
    """Eva on one entry point over the sources of generated/<precision> (and extra_sources)."""
    exe = frama_c()
    if exe is None:
        raise ToolchainError("frama-c not found; install the Debian package frama-c-base "
                             "(scripts/install-system-deps.sh)")
    generated = Path(generated).resolve()
    src = generated / precision
    sources = sorted(str(p) for p in src.glob("*.c"))
    harness = generated / "proof" / "tpm_proof.c"
    if not sources or not harness.is_file():
        raise ToolchainError(f"{generated}: no {precision}/*.c or proof/tpm_proof.c; run tpmgen generate")
    with tempfile.TemporaryDirectory(prefix="tpmgen-prove-") as tmp:
        report = Path(tmp) / "report.csv"
        cmd = [exe, "-machdep", MACHDEPS[precision], f"-cpp-extra-args=-I{src}", *sources, str(harness),
               *(str(p) for p in extra_sources),
               "-eva", "-main", entry, "-eva-precision", str(eva_precision), *EVA_OPTIONS,
               *_wp_after_eva(entry, together),
               "-then", "-report-csv", str(report), "-report-no-proven"]
        start = time.monotonic()
        proc, cpu = _run_timed(cmd, tmp, timeout_s)
        if proc is None:
            # Not finished is not proven: one alarm that names the entry point.
            return EntryResult(precision, entry, time.monotonic() - start, (
                Alarm(precision, entry, "tpm_proof.c", entry, "analysis",
                      f"did not finish within {timeout_s:.0f} s of CPU (-eva-precision {eva_precision})"),), cpu)
        seconds = time.monotonic() - start
        if proc.returncode != 0 or not report.is_file():
            tail = (proc.stdout + proc.stderr).strip().splitlines()[-15:]
            raise ToolchainError(f"frama-c on {precision} {entry} failed ({proc.returncode}):\n" + "\n".join(tail))
        alarms = parse_report(report, precision, entry)
    return EntryResult(precision, entry, seconds, alarms, cpu)


def parse_report(report: Path, precision: str, entry: str) -> tuple[Alarm, ...]:
    """The alarms of an Eva session's `-report-csv` file (tab-separated, one property a row):
    every property not proven (any status but Valid) that is a check of the code analysed."""
    alarms = []
    with open(report, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh, delimiter="\t"):
            if row["status"] == "Valid" or row["property kind"] in _NOT_CHECKS:
                continue
            alarms.append(Alarm(precision, entry, Path(row["file"]).name, row["function"],
                                row["property kind"], _normalise(row["property"])))
    return tuple(sorted(set(alarms)))


@dataclass(frozen=True)
class Verdict:
    """A run's alarms against the two lists: `new` fails the check; `gone` are open alarms
    of the entry points run that were not raised (to remove from the open list)."""
    new: tuple[Alarm, ...]
    accepted: tuple[Alarm, ...]
    known_open: tuple[Alarm, ...]
    gone: tuple[tuple[str, ...], ...]

    @property
    def passed(self) -> bool:
        return not self.new


def verdict(results: list[EntryResult], accepted: dict, known_open: set) -> Verdict:
    raised = [a for r in results for a in r.alarms]
    ran = {(r.precision, r.entry) for r in results}
    keys = {a.key() for a in raised}
    return Verdict(new=tuple(a for a in raised if a.key() not in accepted and a.key() not in known_open),
                   accepted=tuple(a for a in raised if a.key() in accepted),
                   known_open=tuple(a for a in raised if a.key() in known_open and a.key() not in accepted),
                   gone=tuple(sorted(k for k in known_open if (k[0], k[1]) in ran and k not in keys)))


# The timeout counts the analysis' CPU seconds (on CI's own machine its wall time; on a shared
# machine the wall time is several times more), with a wall-clock guard of this many times it.
WALL_GUARD = 8.0


def _cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


def _run_timed(cmd, cwd, timeout_s):
    """(the completed process, or None once it used timeout_s of CPU, or WALL_GUARD times that
    in wall time; the CPU seconds it used, user + system)."""
    with tempfile.TemporaryFile() as out:
        child = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=cwd,
                                 env=dict(os.environ, LC_ALL="C.UTF-8"))
        deadline = time.monotonic() + WALL_GUARD * timeout_s
        while True:
            pid, status, usage = os.wait4(child.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > deadline or _cpu_seconds(child.pid) > timeout_s:
                child.kill()
                _, status, usage = os.wait4(child.pid, 0)
                return None, usage.ru_utime + usage.ru_stime
            time.sleep(0.2)
        child.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        text = out.read().decode("utf-8", "replace")
    return subprocess.CompletedProcess(cmd, child.returncode, text, ""), usage.ru_utime + usage.ru_stime


def load_record(path: Path) -> list[EntryResult]:
    """The results of a run written by `scripts/prove.py --record`."""
    import json
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        out = []
        for e in data["entries"]:
            alarms = []
            for row in e["alarms"]:
                cells = tuple(c.strip() for c in row.split(" | "))
                if len(cells) != 6:
                    raise ValueError(f"alarm {row!r}: expected 6 cells")
                alarms.append(Alarm(*cells))
            out.append(EntryResult(e["precision"], e["entry"], float(e["seconds"]), tuple(alarms),
                                   float(e.get("cpu_seconds", 0.0))))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ToolchainError(f"{path}: not a record of scripts/prove.py --record: {exc}") from None
    return out


def run_all(generated: Path, precisions=("double", "float"), entries=None,
            eva_precision: int = DEFAULT_EVA_PRECISION, jobs: int = 2,
            timeout_s: float = DEFAULT_TIMEOUT_S) -> list[EntryResult]:
    entries = list(entries) if entries else [ALL_ENTRY]
    jobs_list = [(p, e) for p in precisions for e in entries]
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        return list(pool.map(lambda pe: run_entry(generated, pe[0], pe[1], eva_precision, timeout_s), jobs_list))


_ROW = re.compile(r"^\|\s*(double|float)\s*\|")


def accepted_alarms(doc: Path) -> dict[tuple[str, ...], str]:
    """The alarms docs/proof.md accepts, each with its argument: the rows of its table
    `| precision | entry | file | function | kind | property | why it is false |`."""
    out = {}
    for line in Path(doc).read_text(encoding="utf-8").splitlines():
        if not _ROW.match(line):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 7 or not cells[6]:
            raise ToolchainError(f"{doc}: an accepted alarm needs 7 cells, the last its argument: {line}")
        out[tuple(cells[:6])] = cells[6]
    return out


def unexplained(results: list[EntryResult], accepted: dict) -> list[Alarm]:
    return [a for r in results for a in r.alarms if a.key() not in accepted]


def open_alarms(path: Path) -> set[tuple[str, ...]]:
    """The alarms the analysis still raises that are neither fixed nor proven false (one
    `precision | entry | file | function | kind | property` a line; # comments): known, so
    that only a new one fails the check."""
    path = Path(path)
    if not path.is_file():
        return set()
    out = set()
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        cells = tuple(c.strip() for c in line.split(" | "))
        if len(cells) != 6:
            raise ToolchainError(f"{path}:{n}: expected `precision | entry | file | function | kind | property`, "
                                 f"got {line!r}")
        out.add(cells)
    return out


def write_open_alarms(path: Path, alarms) -> None:
    rows = sorted({a.row() for a in alarms})
    header = ("# Alarms Frama-C Eva still raises on the generated firmware that are neither fixed nor proven\n"
              "# false (docs/proof.md). `make prove` fails on any alarm not listed here or accepted in\n"
              "# docs/proof.md. Rewritten by `python scripts/prove.py --update-open`; the goal is an empty file.\n")
    Path(path).write_text(header + "".join(r + "\n" for r in rows), encoding="utf-8")
