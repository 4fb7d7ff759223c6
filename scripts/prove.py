"""`make prove`: Frama-C Eva over every analysis entry point of generated_c/proof/, in double
and in float; fails (exit 1) on any alarm that docs/proof.md does not accept, naming it.

    python scripts/prove.py [--eva-precision N] [--precision double|float|both] [--entry NAME]...
                            [--jobs N] [--generated DIR] [--record FILE.json]
    python scripts/prove.py --proven     # the entry points proven at 0 alarms, one analysis per precision
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tpmgen.errors import TpmError  # noqa: E402
from tpmgen.targets import prove  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--eva-precision", type=int, default=prove.DEFAULT_EVA_PRECISION)
    ap.add_argument("--precision", default="both", choices=("double", "float", "both"))
    ap.add_argument("--entry", action="append",
                    help=f"an entry point (default: {prove.ALL_ENTRY}, every entry point in one analysis)")
    ap.add_argument("--each", action="store_true", help="every entry point in its own analysis")
    ap.add_argument("--proven", action="store_true",
                    help="only the entry points proven free of alarms (prove.PROVEN_ENTRIES), in one analysis "
                         "per precision; fails on any alarm in them")
    ap.add_argument("--wp", action="store_true",
                    help="the WP properties instead (tpmgen.codegen.contracts.PROVEN_WP_GROUPS); fails on any "
                         "goal not proven")
    ap.add_argument("--all-groups", action="store_true", help="with --wp: every WP group, the unproven too")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=prove.DEFAULT_TIMEOUT_S,
                    help="CPU seconds per analysis (wall: 8 times that at most); one that does not finish is an alarm")
    ap.add_argument("--generated", type=Path, default=REPO / "generated_c")
    ap.add_argument("--doc", type=Path, default=REPO / "docs" / "proof.md")
    ap.add_argument("--open-alarms", type=Path, default=REPO / "docs" / "proof-open-alarms.txt",
                    help="alarms known and still open (neither fixed nor proven false)")
    ap.add_argument("--update-open", action="store_true",
                    help="rewrite --open-alarms with every alarm not accepted in --doc (for the entries run)")
    ap.add_argument("--record", type=Path, help="write the per-entry counts and times as JSON")
    ap.add_argument("--replay", type=Path, metavar="RECORD.json", action="append",
                    help="judge the alarms of recorded runs (--record; repeatable) against the lists, without "
                         "running Eva")
    args = ap.parse_args(argv)
    if not 0 <= args.eva_precision <= 11:
        print(f"prove: --eva-precision: got {args.eva_precision}; expected 0 to 11", file=sys.stderr)
        return 2
    names = prove.entry_names() + [prove.ALL_ENTRY]
    if args.each:
        args.entry = prove.entry_names()
    for e in args.entry or ():
        if e not in names:
            print(f"prove: --entry: got {e!r}; expected one of {', '.join(names)}", file=sys.stderr)
            return 2
    precisions = ("double", "float") if args.precision == "both" else (args.precision,)
    if args.proven:
        return _proven(args, precisions)
    if args.wp:
        return _wp(args, precisions)
    try:
        accepted = prove.accepted_alarms(args.doc)
        known_open = prove.open_alarms(args.open_alarms)
        start = time.monotonic()
        if args.replay:
            results = [r for path in args.replay for r in prove.load_record(path)]
        else:
            results = prove.run_all(args.generated, precisions, args.entry, args.eva_precision, args.jobs,
                                    args.timeout)
        wall = time.monotonic() - start
    except TpmError as exc:
        print(f"prove: {exc}", file=sys.stderr)
        return 2
    not_accepted = prove.unexplained(results, accepted)
    if args.update_open:
        ran = {(r.precision, r.entry) for r in results}
        kept = {k for k in known_open if (k[0], k[1]) not in ran}
        prove.write_open_alarms(args.open_alarms, [prove.Alarm(*k) for k in kept] + not_accepted)
        known_open = prove.open_alarms(args.open_alarms)
    v = prove.verdict(results, accepted, known_open)
    bad = list(v.new)
    print(f"Eva -eva-precision {args.eva_precision}: alarms per entry point "
          f"(accepted: proven false in {args.doc.name}; open: listed in {args.open_alarms.name})")
    for r in results:
        n_ok = sum(1 for a in r.alarms if a.key() in accepted)
        n_open = sum(1 for a in r.alarms if a.key() in known_open)
        print(f"  {r.precision:6s} {r.entry:40s} {len(r.alarms):4d} alarms ({n_ok} accepted, {n_open} open, "
              f"{len(r.alarms) - n_ok - n_open} new)  {r.seconds:6.1f} s ({r.cpu_seconds:.1f} s CPU)")
    print(f"  total {sum(len(r.alarms) for r in results)} alarms, {len(bad)} new; {wall:.1f} s wall")
    if v.gone:
        print(f"  {len(v.gone)} open alarm(s) no longer raised: remove them with --update-open")
    if args.record:
        args.record.parent.mkdir(parents=True, exist_ok=True)
        args.record.write_text(json.dumps({
            "eva_precision": args.eva_precision, "wall_s": round(wall, 1),
            "entries": [{"precision": r.precision, "entry": r.entry, "seconds": round(r.seconds, 1),
                         "cpu_seconds": round(r.cpu_seconds, 1),
                         "alarms": [a.row() for a in r.alarms]} for r in results]}, indent=1) + "\n")
    if bad:
        print(f"prove: {len(bad)} new alarm(s), neither accepted in {args.doc} nor open in {args.open_alarms}: "
              "fix the code, or prove each false and add it to docs/proof.md as a row "
              "`| precision | entry | file | function | kind | property | why it is false |`:", file=sys.stderr)
        for a in bad:
            print(f"  | {a.row()} |", file=sys.stderr)
        return 1
    return 0


def _proven(args, precisions) -> int:
    bad = 0
    for precision in precisions:
        try:
            r = prove.run_together(args.generated, precision, prove.PROVEN_ENTRIES, args.eva_precision, args.timeout)
        except TpmError as exc:
            print(f"prove: {exc}", file=sys.stderr)
            return 2
        print(f"  {precision:6s} {len(prove.PROVEN_ENTRIES)} proven entry points together: {len(r.alarms)} alarms  "
              f"{r.seconds:6.1f} s ({r.cpu_seconds:.1f} s CPU)")
        for a in r.alarms:
            print(f"  | {a.row()} |", file=sys.stderr)
        bad += len(r.alarms)
    return 1 if bad else 0


def _wp(args, precisions) -> int:
    from tpmgen.codegen.contracts import PROVEN_WP_GROUPS, WP_GROUPS
    from tpmgen.targets import wp
    groups = list(WP_GROUPS) if args.all_groups else list(PROVEN_WP_GROUPS)
    bad = 0
    rows = []
    for precision in precisions:
        for group in groups:
            try:
                r = wp.run_group(args.generated, precision, group)
            except TpmError as exc:
                print(f"prove: {exc}", file=sys.stderr)
                return 2
            print(f"  {precision:6s} WP {group:40s} {r.proved:4d} / {r.total:4d} goals proven  "
                  f"{r.seconds:6.1f} s ({r.cpu_seconds:.1f} s CPU)")
            for g in r.not_proved:
                print(f"    not proven: {g}", file=sys.stderr)
            rows.append({"precision": precision, "group": group, "proved": r.proved, "total": r.total,
                         "seconds": round(r.seconds, 1), "cpu_seconds": round(r.cpu_seconds, 1),
                         "not_proved": list(r.not_proved)})
            if group in PROVEN_WP_GROUPS and r.proved != r.total:
                bad += 1
    if args.record:
        args.record.parent.mkdir(parents=True, exist_ok=True)
        args.record.write_text(json.dumps({"provers": wp.WP_PROVERS, "timeout_s": wp.WP_TIMEOUT_S,
                                           "groups": rows}, indent=1) + "\n")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
