"""The ``tpmgen`` command line.

Exit codes: 0 success; 1 a check or verification failed; 2 bad usage, bad input or
bad config. ``--json`` prints one JSON object on stdout and nothing else there.
Heavy modules are imported inside the handlers so that ``tpmgen --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys

from tpmgen import __version__
from tpmgen.errors import TpmError


def _cmd_rig_show(args: argparse.Namespace) -> int:
    from tpmgen import config, rigreport
    from tpmgen.output import emit_json

    rig = config.load_rig(args.rig)
    if args.json:
        emit_json(rigreport.rig_summary(rig))
    else:
        print(rigreport.format_rig(rig))
    return 0


def _cmd_rig_check(args: argparse.Namespace) -> int:
    from tpmgen import config

    rig = config.load_rig(args.file)
    print(f"{args.file}: ok (rig '{rig.name}', hash {rig.hash[:12]})")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from tpmgen import benchmark
    from tpmgen.output import emit_json, progress

    progress("benchmarking the controller step and the closed loop (about a minute)")
    results = benchmark.run_all()
    if args.json:
        emit_json(results)
    else:
        print(benchmark.format_results(results))
    return 0


def _add_rig_commands(sub: argparse._SubParsersAction) -> None:
    rig = sub.add_parser("rig", help="show or check a rig file")
    rig_sub = rig.add_subparsers(dest="rig_command", required=True, metavar="{show,check}")
    show = rig_sub.add_parser("show", help="the rig with units and derived quantities")
    show.add_argument("--rig", metavar="FILE", help="rig file (default: the embedded default rig)")
    show.add_argument("--json", action="store_true", help="print one JSON object")
    show.set_defaults(handler=_cmd_rig_show)
    check = rig_sub.add_parser("check", help="validate a rig file (exit 0 or 2)")
    check.add_argument("file", metavar="FILE")
    check.set_defaults(handler=_cmd_rig_check)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tpmgen",
        description="Generate, build and verify firmware for a pneumatic 3-DOF translational "
        "parallel manipulator from its symbolic model.",
    )
    parser.add_argument("--version", action="version", version=f"tpmgen {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_rig_commands(sub)
    from tpmgen.vision.commands import register as register_vision
    register_vision(sub)
    from tpmgen.targets import commands as target_commands
    target_commands.register(sub)
    bench = sub.add_parser("bench", help="firmware cost beside the reference (instructions, time, closed loop)")
    bench.add_argument("--json", action="store_true")
    bench.set_defaults(handler=_cmd_bench)
    from tpmgen.sim import commands as sim_commands
    sim_commands.register(sub)
    from tpmgen.pickplace.commands import register as register_pick_place
    register_pick_place(sub)
    from tpmgen.export.commands import register as register_export
    register_export(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args))
    except TpmError as exc:
        print(f"tpmgen: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tpmgen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
