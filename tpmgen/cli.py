"""The ``tpmgen`` command line.

Exit codes: 0 success; 1 a check or verification failed; 2 bad usage, bad input or
bad config (one line on stderr); 70 an internal error (one line on stderr naming the file
the traceback was saved to); 130 interrupted; 143 terminated (SIGTERM).
``--json`` prints one JSON object on stdout and nothing else there.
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
    from pathlib import Path

    from tpmgen import config, gain_stamp
    from tpmgen.output import emit_json

    problems = config.rig_file_problems(args.file)
    rig = None if problems else config.load_rig(args.file)
    # A valid rig whose [controller.smooth] gains were derived for other plant values: a warning.
    warnings = gain_stamp.warnings(Path(args.file).read_text(), rig, args.file) if rig else []
    if args.json:
        emit_json({"file": args.file, "ok": not problems,
                   "problems": [{"key": p.key, "message": p.message, "text": str(p)} for p in problems],
                   "warnings": warnings, "rig": rig.name if rig else None, "hash": rig.hash if rig else None})
        return 2 if problems else 0
    for w in warnings:
        print(f"tpmgen: warning: {w['text']}", file=sys.stderr)
    if problems:
        more = f" (and {len(problems) - 1} more: rig check --json lists every problem)" if len(problems) > 1 else ""
        print(f"tpmgen: error: {_one_line(problems[0])}{more}", file=sys.stderr)
        return 2
    print(f"{args.file}: ok (rig '{rig.name}', hash {rig.hash[:12]})")
    return 0


def _cmd_rig_init(args: argparse.Namespace) -> int:
    from tpmgen import config, riginit

    path = riginit.write(args.out, args.source, force=args.force)
    rig = config.load_rig(path)
    print(f"{path}: written from the '{args.source}' rig ({len(riginit.schema_keys())} keys, "
          f"hash {rig.hash[:12]}); edit it, then `tpmgen rig check {path}`")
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
    rig_sub = rig.add_subparsers(dest="rig_command", required=True, metavar="{show,check,init}")
    show = rig_sub.add_parser("show", help="the rig with units and derived quantities")
    show.add_argument("--rig", metavar="FILE", help="rig file (default: the embedded default rig)")
    show.add_argument("--json", action="store_true", help="print one JSON object")
    show.set_defaults(handler=_cmd_rig_show)
    check = rig_sub.add_parser(
        "check", help="validate a rig file (exit 0 or 2)",
        description="Validates a rig file: exit 0, or 2 with the first problem on one line. A valid file whose "
        "[controller.smooth] '# gains for plant:' stamp (written by `rig init` and `gains derive --out/--in-place`) "
        "names plant values other than the rig's gets one warning line on stderr and still exits 0.")
    check.add_argument("file", metavar="FILE")
    check.add_argument("--json", action="store_true", help="print one JSON object listing every problem")
    check.set_defaults(handler=_cmd_rig_check)
    init = rig_sub.add_parser("init", help="write a complete, commented rig file to edit (every key with its "
                              "unit, range and source)")
    init.add_argument("--from", dest="source", default="default", choices=("default", "ideal"),
                      help="the shipped rig whose values it starts from (default: default)")
    init.add_argument("--out", metavar="FILE", required=True, help="the rig file to write (not replaced unless --force)")
    init.add_argument("--force", action="store_true", help="replace FILE if it exists")
    init.set_defaults(handler=_cmd_rig_init)


class OneLineParser(argparse.ArgumentParser):
    """Bad usage is one line on stderr (what was wrong, and where to look) and exit 2, as
    every other bad input; sub-command parsers inherit the class."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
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
    from tpmgen.targets import layout as layout_command
    layout_command.register(sub)
    bench = sub.add_parser("bench", help="firmware cost beside the reference (instructions, time, closed loop)")
    bench.add_argument("--json", action="store_true")
    bench.set_defaults(handler=_cmd_bench)
    from tpmgen.sim import commands as sim_commands
    sim_commands.register(sub)
    from tpmgen.sim import tune_commands
    tune_commands.register(sub)
    from tpmgen.sim import gain_derive
    gain_derive.register(sub)
    from tpmgen.pickplace.commands import register as register_pick_place
    register_pick_place(sub)
    from tpmgen.export.commands import register as register_export
    register_export(sub)
    from tpmgen.identify.commands import register as register_identify
    register_identify(sub)
    return parser


EXIT_INTERNAL = 70          # EX_SOFTWARE of sysexits.h
MAX_MESSAGE_CHARS = 1000


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like KeyboardInterrupt, so that temporary files are removed."""


def _on_sigterm(signum, frame):
    raise Terminated()


def _one_line(text: str) -> str:
    text = " ".join(str(text).split())
    if len(text) > MAX_MESSAGE_CHARS:
        text = text[:MAX_MESSAGE_CHARS - 3] + "..."
    return text


def _save_traceback() -> str:
    """Writes the current exception's traceback to a file; returns its path (or why not)."""
    import os
    import tempfile
    import time
    import traceback

    text = (f"tpmgen {__version__}, argv {sys.argv!r}\n" + traceback.format_exc())
    base = os.environ.get("TPMGEN_CRASH_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "tpmgen", "crashes")
    for folder in (base, tempfile.gettempdir()):
        try:
            os.makedirs(folder, exist_ok=True)
            fd, path = tempfile.mkstemp(prefix=time.strftime("crash-%Y%m%d-%H%M%S-"), suffix=".txt", dir=folder)
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            return path
        except OSError:
            continue
    return "nowhere (no writable folder)"


def _internal_error(exc: BaseException) -> int:
    path = _save_traceback()
    print(f"tpmgen: internal error: {_one_line(f'{type(exc).__name__}: {exc}')} "
          f"(traceback saved to {path})", file=sys.stderr)
    return EXIT_INTERNAL


def main(argv: list[str] | None = None) -> int:
    import signal

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:            # not the main thread: leave SIGTERM alone
        previous = None
    try:
        return int(args.handler(args))
    except TpmError as exc:
        print(f"tpmgen: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.filename is None:
            return _internal_error(exc)
        # A path the user gave that cannot be read or written (read-only, a file where a
        # folder is needed, no space left): a bad input, not a bug.
        where = exc.filename if exc.filename2 is None else f"{exc.filename} -> {exc.filename2}"
        print(f"tpmgen: error: {_one_line(f'{where}: {exc.strerror or exc}')}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tpmgen: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("tpmgen: terminated", file=sys.stderr)
        return 143
    except Exception as exc:      # a bug: one line and where the traceback is
        return _internal_error(exc)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
