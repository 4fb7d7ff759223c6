"""The ``export`` sub-commands (registered by tpmgen.cli): ``tpmgen export fmu``."""

from __future__ import annotations

import argparse
import sys
import types

from tpmgen.controller_config import LAWS
from tpmgen.export import WHATS


def _one_line_error(self: argparse.ArgumentParser, message: str):
    """Bad usage: one line on stderr, exit 2 (no usage block)."""
    self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _OneLineParser(argparse.ArgumentParser):
    error = _one_line_error

    def parse_known_args(self, args=None, namespace=None):
        # Left-over arguments are this command's error, not the top-level parser's.
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace, extras


def _cmd_export_fmu(args: argparse.Namespace) -> int:
    from tpmgen.export.fmu import export_fmu
    from tpmgen.output import emit_json

    res = export_fmu(args.what, args.out, rig_path=args.rig, fmi=args.fmi, trajectory=args.trajectory,
                     law=args.controller)
    if args.json:
        emit_json(res)
    else:
        extra = f", paths {', '.join(res['paths'])}" if res["paths"] else ""
        print(f"wrote {res['out']}: FMI {res['fmi']} co-simulation, {res['what']} of rig '{res['rig']}', "
              f"{res['variables']} variables{extra}, GUID {res['guid']}, {res['export_s']:.1f} s")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    export = sub.add_parser("export", help="package the firmware for other tools (FMI co-simulation units)")
    export.error = types.MethodType(_one_line_error, export)
    export_sub = export.add_subparsers(dest="export_command", required=True, metavar="{fmu}",
                                       parser_class=_OneLineParser)
    fmu = export_sub.add_parser(
        "fmu", help="an FMI 2.0 or 3.0 co-simulation FMU (linux binary and C sources)",
        description="An FMI 2.0 (or, with --fmi 3, 3.0) co-simulation FMU holding the generated firmware C (generated_c/, or a "
        "rendering for --rig) and a wrapper that calls it: the controller (references and measurements in, "
        "command volts and fault code out, gains tunable), the simulated plant (command volts in, positions, "
        "velocities, pressures and readings out), or the closed loop (built-in paths as a parameter; tracking "
        "errors and command out). docs/fmu.md shows their use in FMPy, OpenModelica and Simulink.")
    fmu.add_argument("--what", required=True, choices=WHATS, help="which unit to export")
    fmu.add_argument("--rig", metavar="FILE", help="rig file (default: the embedded default rig)")
    fmu.add_argument("--fmi", default="2", metavar="2|3", help="FMI version: 2 (default) or 3")
    fmu.add_argument("--trajectory", metavar="TRAJECTORY", default=None,
                     help="closed-loop: the default path, square | star | a trajectory file (default square; "
                          "square and star are always built in)")
    fmu.add_argument("--controller", choices=LAWS, default="ait2fc-stfsmc",
                     help="the control law the FMU starts with (its 'law' parameter; default ait2fc-stfsmc)")
    fmu.add_argument("--out", required=True, metavar="FILE.fmu", help="the FMU to write")
    fmu.add_argument("--json", action="store_true", help="print one JSON object")
    fmu.add_argument("--quiet", action="store_true", help="no progress on stderr")
    fmu.set_defaults(handler=_cmd_export_fmu)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run as: tpmgen export fmu ...")
