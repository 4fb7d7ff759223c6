"""Rewrites the count section of docs/misra-deviations.md from cppcheck's misra addon on
generated_c/ (both precisions). The reasons table is written by hand: a rule without a
reason there still fails firmware_tests/test_static_targets.py."""

from pathlib import Path

from tpmgen.targets import misra_record, static_analysis as sa

REPO = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    found = {}
    for precision in ("double", "float"):
        src = REPO / "generated_c" / precision
        found[precision] = sa.cppcheck(sorted(src.glob("*.c")), src)
    counts = misra_record.counts(found)
    misra_record.update(REPO / "docs" / "misra-deviations.md", counts)
    print(f"docs/misra-deviations.md: {sum(counts.values())} findings over {len(counts)} (precision, file, rule)")
