"""The ``identify plan`` and ``identify fit`` sub-commands (registered by tpmgen.cli)."""

from __future__ import annotations

import argparse
import math
import sys


def _cmd_plan(args: argparse.Namespace) -> int:
    from tpmgen import config
    from tpmgen.identify import plan

    rig = config.load_rig(args.rig)
    for p in plan.write(rig, args.out, scale=args.scale):
        print(f"wrote {p}")
    return 0


def _rig_text(spec) -> str:
    from pathlib import Path

    from tpmgen import config
    from tpmgen.inputs import read_text

    if spec is None or (spec in config.SHIPPED_RIGS and not Path(spec).exists()):
        return config.default_rig_text() if spec in (None, "default") else config.shipped_rig_text(spec)
    return read_text(Path(spec), "a rig TOML file", error=config.ConfigError)


def _cmd_fit(args: argparse.Namespace) -> int:
    from tpmgen import config
    from tpmgen.identify import logs
    from tpmgen.output import emit_json

    rig = config.load_rig(args.rig)
    text = _rig_text(args.rig)
    loaded = [logs.read(p, rig.control_period_s) for p in args.logs]    # bad logs fail before the heavy imports
    if args.plot:
        from tpmgen.identify import plots

        plot_dir = plots.check_dir(args.plot)          # a bad DIR fails before the fit
    from tpmgen.identify import estimate, rigout
    progress = (lambda s: None) if args.json else (lambda s: print(s, file=sys.stderr))
    res = estimate.fit(rig, loaded, per_axis=estimate.per_axis_keys(text), progress=progress,
                       max_samples=args.max_samples, valve_windows=args.windows)
    note = f"tpmgen identify fit of {len(loaded)} log(s)"
    misfit_message = "" if res.model_check.get("explained", True) else res.model_check["message"]
    out = rigout.write(args.out, rigout.render(text, res.parameters, note, misfit_message))
    for w in res.warnings:
        print(f"tpmgen: warning: {w}", file=sys.stderr)
    figures = plots.write(res, plot_dir, rig.sensors.encoder_resolution_m) if args.plot else []
    if not args.json:
        for p in figures:
            print(f"wrote {p}")

    def num(v):
        return None if v is None or not math.isfinite(v) else float(v)

    params = {}
    for key, ests in res.parameters.items():
        one = (lambda e: {"value": num(e.value), "ci95": [num(e.ci95[0]), num(e.ci95[1])], "unit": e.unit,
                          "identified": e.identified, **({"note": e.note} if e.note else {})})
        params[key] = one(ests[0]) if len(ests) == 1 else {**one(ests[0]), "per_axis": [one(e) for e in ests],
                                                             "value": [num(e.value) for e in ests]}
    if args.json:
        emit_json({"parameters": params, "fit_nrmse": num(res.fit_nrmse), "validation_nrmse": num(res.validation_nrmse),
                   "nrmse_detail": res.nrmse_detail, "model_check": res.model_check, "warnings": res.warnings,
                   "reduced": res.reduced,
                   "rig": str(out), "logs": [str(p) for p in args.logs], "wall_s": res.wall_s,
                   **({"plots": [str(p) for p in figures]} if args.plot else {})})
        return 0
    for key, p in params.items():
        flag = "" if p["identified"] else f"  ({p['note']})" if p.get("note") else "  (not identified)"
        print(f"{key} = {p['value']} {p['unit']}  95 % [{p['ci95'][0]}, {p['ci95'][1]}]{flag}")
    print(f"fit NRMSE {res.fit_nrmse:.4g}, validation NRMSE {res.validation_nrmse:.4g}")
    for name, sig in res.model_check.get("signals", {}).items():
        print(f"model check: {name} {sig['ratio']:.3g} times its noise floor (limit {sig['limit']:g})"
              + (": EXCEEDED" if sig["exceeds"] else ""))
    print(f"wrote {out}")
    return 0


def estimate_defaults() -> tuple[int, int]:
    # The fit's defaults, without importing casadi for the parser (tpmgen.identify.estimate
    # MAX_MECHANICS_SAMPLES, tpmgen.identify.valve.MAX_WINDOWS; tests/test_identify_plot.py checks).
    return 3000, 200


def _share(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number 0 < F <= 1, got {text!r}") from None
    if not 0.0 < v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number 0 < F <= 1, got {text!r}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number > 0, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a whole number > 0, got {text!r}")
    return v


def _nonnegative_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    ident = sub.add_parser("identify", help="system identification: excitation plans and the fit of a rig's logs")
    isub = ident.add_subparsers(dest="identify_command", required=True, metavar="{plan,fit}")
    plan = isub.add_parser("plan", help="write excitation experiments (trajectory files) into DIR")
    plan.add_argument("--rig", metavar="FILE", help="rig file (default: the embedded default rig)")
    plan.add_argument("--out", metavar="DIR", required=True, help="folder for the experiment files")
    plan.add_argument("--scale", metavar="F", type=_share, default=1.0, help="the plan's length as a share of the "
                      "full one, 0 < F <= 1 (fewer moves; default 1)")
    plan.set_defaults(handler=_cmd_plan)
    fit = isub.add_parser("fit", help="estimate the rig's parameters from logs; write the identified rig")
    fit.add_argument("logs", metavar="LOG", nargs="+", help="log CSV files (the columns of simulate --log)")
    fit.add_argument("--rig", metavar="FILE", required=True, help="the base rig (start values, and what the logs "
                     "do not identify)")
    fit.add_argument("--out", metavar="RIG", required=True, help="the identified rig file to write")
    fit.add_argument("--json", action="store_true", help="print one JSON object")
    fit.add_argument("--plot", metavar="DIR", help="figures of the fit against the logs (one PNG per axis)")
    fit.add_argument("--max-samples", metavar="N", type=_positive_int, default=estimate_defaults()[0],
                     help="samples of one-way motion the mechanics fit takes, spread over the logs (default "
                     "%(default)s; fewer: faster, wider intervals)")
    fit.add_argument("--windows", metavar="N", type=_nonnegative_int, default=estimate_defaults()[1],
                     help="pressure windows the valve and latency fit takes (default %(default)s; 0: not fitted, "
                     "the base rig's values kept)")
    fit.set_defaults(handler=_cmd_fit)
