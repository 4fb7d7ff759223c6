"""The record of MISRA C:2012 deviations kept in the generated firmware (docs/misra-deviations.md).

The record has two parts: a table of the rules deviated from, each with its category and
reason (written by hand), and, between markers, the count of cppcheck misra-addon findings
per precision, source file and rule (written by scripts/update-misra-record.py). A finding is
"in the record" when its rule has a reason and its file does not have more findings of that
rule than recorded; firmware_tests/test_static_targets.py fails on any other.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

BEGIN = "<!-- misra-counts: begin (scripts/update-misra-record.py) -->"
END = "<!-- misra-counts: end -->"
_REASON_ROW = re.compile(r"^\|\s*(\d+\.\d+)\s*\|\s*(required|advisory|mandatory)\s*\|(.+)\|\s*$", re.M)
_COUNT_ROW = re.compile(r"^\|\s*(double|float)\s*\|\s*([\w.]+)\s*\|\s*(\d+\.\d+)\s*\|\s*(\d+)\s*\|\s*$", re.M)


def rule_of(finding_id: str) -> str:
    return finding_id.replace("misra-c2012-", "")


def counts(findings_by_precision: dict) -> Counter:
    """(precision, file, rule) -> number of misra findings."""
    out: Counter = Counter()
    for precision, findings in findings_by_precision.items():
        for f in findings:
            if f.misra:
                out[(precision, f.file, rule_of(f.id))] += 1
    return out


def parse(text: str) -> tuple[dict[str, tuple[str, str]], Counter]:
    """(rule -> (category, reason), recorded counts) of the record's text."""
    reasons = {m.group(1): (m.group(2), m.group(3).strip()) for m in _REASON_ROW.finditer(text)}
    if BEGIN not in text or END not in text:
        raise ValueError("docs/misra-deviations.md: no count section (its begin and end markers)")
    section = text[text.index(BEGIN):text.index(END)]
    recorded: Counter = Counter()
    for m in _COUNT_ROW.finditer(section):
        recorded[(m.group(1), m.group(2), m.group(3))] = int(m.group(4))
    return reasons, recorded


def not_in_record(found: Counter, text: str) -> list[str]:
    """Findings the record does not cover, one line each (empty: all recorded)."""
    reasons, recorded = parse(text)
    problems = []
    for key, n in sorted(found.items()):
        precision, file, rule = key
        if rule not in reasons:
            problems.append(f"rule {rule}: {n} finding(s) in {precision}/{file}, and the rule has no recorded reason")
        elif n > recorded.get(key, 0):
            problems.append(f"rule {rule}: {n} finding(s) in {precision}/{file}, {recorded.get(key, 0)} recorded")
    return problems


def count_section(found: Counter) -> str:
    lines = [BEGIN, "", "| precision | file | rule | findings |", "|---|---|---|---|"]
    lines += [f"| {p} | {f} | {r} | {n} |" for (p, f, r), n in
              sorted(found.items(), key=lambda kv: (kv[0][0], kv[0][1], tuple(int(x) for x in kv[0][2].split("."))))]
    totals = Counter()
    for (p, _, _), n in found.items():
        totals[p] += n
    lines += ["", "Totals: " + ", ".join(f"{p} {n}" for p, n in sorted(totals.items())) + ".", "", END]
    return "\n".join(lines)


def update(path: Path, found: Counter) -> None:
    text = path.read_text()
    start, stop = text.index(BEGIN), text.index(END) + len(END)
    path.write_text(text[:start] + count_section(found) + text[stop:])
