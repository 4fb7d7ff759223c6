"""The ``simulate`` and ``robustness`` sub-commands (registered by tpmgen.cli)."""

from __future__ import annotations

import argparse
import sys

from tpmgen import limits
from tpmgen.controller_config import LAWS as CONTROLLERS
from tpmgen.sim import BACKENDS

DEFAULT_BACKEND = "firmware"          # simulate: the generated C closed loop
ROBUSTNESS_BACKEND = "firmware"       # the C closed loop with each draw's runtime plant parameters


def _cmd_simulate(args: argparse.Namespace) -> int:
    import time

    from tpmgen import config, trajectory
    from tpmgen.output import emit_json
    from tpmgen.sim import loop, metrics
    from tpmgen.sim.progress import Progress

    t0 = time.perf_counter()
    if args.plot:
        from tpmgen.inputs import writable_dir

        writable_dir(args.plot, "--plot")
    rig = config.load_rig(args.rig)
    path = trajectory.load(args.trajectory)
    margins = path.check(rig)          # every point, before anything runs
    if args.log:
        from pathlib import Path

        from tpmgen.errors import InputError

        parent = Path(args.log).parent
        if not parent.is_dir():
            raise InputError(f"--log: {args.log}: the directory {parent} does not exist")
    bar = Progress(f"simulate {path.name} ({args.backend})", path.duration_s, enabled=not args.quiet, unit=" s")
    r = loop.run(path, rig, controller=args.controller, backend=args.backend, seed=args.seed,
                 progress=bar.update, check=False)
    bar.close()
    m = metrics.compute(r, rig)
    log = None
    if args.log:
        from tpmgen.sim import logfile

        log = str(logfile.write(r, args.log))
    plots = []
    if args.plot:
        from tpmgen.sim.plots import write_figures

        plots = [str(p) for p in write_figures(r, m, args.plot)]
    if args.json:
        out = {
            "trajectory": r.trajectory, "controller": r.controller, "backend": r.backend,
            "duration_s": r.duration_s, "seed": r.seed, "rig": rig.name, "rig_hash": rig.hash,
            "control_rate_hz": rig.sampling.control_rate_hz, "samples": int(r.t.size),
            **m.as_dict(), "wall_s": r.wall_s, "total_wall_s": time.perf_counter() - t0,
            "real_time_factor": r.duration_s / max(r.wall_s, 1e-12),
            "stroke_margins_m": margins.as_dict(), "paper": metrics.paper_values(r.trajectory),
            "plots": plots, "log": log, "fault": r.fault, "fault_step": r.fault_step,
        }
        emit_json(out)
    else:
        print(metrics.report_table(r, m, rig.name))
        for p in plots:
            print(f"wrote {p}")
        if log:
            print(f"wrote {log}")
    return 0


def _cmd_robustness(args: argparse.Namespace) -> int:
    from tpmgen import config, trajectory
    from tpmgen.output import emit_json, table
    from tpmgen.sim import robustness
    from tpmgen.sim.progress import Progress

    rig = config.load_rig(args.rig)
    path = trajectory.load(args.trajectory)
    if args.spread is None:
        return _robustness_envelope(args, rig, path)
    if args.envelope:
        from tpmgen.errors import InputError

        raise InputError("--spread and --envelope: give one (--spread is the sweep without an envelope)")
    bar = Progress(f"robustness {path.name} ({args.backend})", args.runs, enabled=not args.quiet, unit=" runs")
    res = robustness.sweep(rig, path, runs=args.runs, spread=args.spread, jobs=args.jobs, seed=args.seed,
                           controller=args.controller, backend=args.backend, progress=bar.update,
                           scheduler=args.scheduler)
    bar.close()
    if args.json:
        if not args.details:
            res = {k: v for k, v in res.items() if k != "runs_detail"}
        emit_json(res)
        return 0
    print(f"{res['trajectory']}: {res['runs']} runs, spread +-{res['spread'] * 100:.0f} %, seed {res['seed']}, "
          f"controller {res['controller']}, backend {res['backend']}, {res['ran_on']}, {res['wall_s']:.1f} s")
    rows = []
    for key, label in (("median", "median"), ("p95", "95th percentile"), ("worst", "worst")):
        rows.append([label, res["rmse_m"][key] * 100, *(v * 100 for v in res["rmse_axis_m"][key]),
                     res["max_ee_error_m"][key] * 100])
    print(table(["", "RMSE worst axis cm", "A cm", "B cm", "C cm", "max EE error cm"], rows, floatfmt="{:.4f}"))
    w = res["worst_run"]
    print(f"worst run {w['index']}: " + ", ".join(f"{k} x{v:.3f}" for k, v in w["factors"].items()))
    return 0


def _cmd_faults(args: argparse.Namespace) -> int:
    from tpmgen import config
    from tpmgen.output import emit_json, progress
    from tpmgen.sim import faults

    rig = config.load_rig(args.rig)
    res = faults.campaign(rig, args.scenario, draws=args.draws,
                          progress=None if args.quiet else progress)
    if args.json:
        emit_json(res)
    else:
        print(faults.format_campaign(res))
    return 0


def _robustness_envelope(args, rig, path) -> int:
    from tpmgen.output import emit_json, table
    from tpmgen.sim import envelope, robustness
    from tpmgen.sim.progress import Progress

    env = envelope.load(args.envelope, rig)
    bar = Progress(f"robustness {path.name} ({args.backend})", args.runs, enabled=not args.quiet, unit=" draws")
    res = robustness.sweep_envelope(rig, path, env, runs=args.runs, jobs=args.jobs, seed=args.seed,
                                    controller=args.controller, backend=args.backend, progress=bar.update,
                                    scheduler=args.scheduler)
    bar.close()
    if args.json:
        emit_json(res)
        return 0
    print(f"{res['trajectory']}: {res['runs']} draws of {res['envelope']}, seed {res['seed']}, controller "
          f"{res['controller']}, backend {res['backend']}, {res['ran_on']}, {res['wall_s']:.1f} s")
    worst = sorted(res["draws"], key=lambda d: d["worst_axis_rmse_m"])
    rows = []
    for label, d in (("best", worst[0]), ("median", worst[len(worst) // 2]), ("worst", worst[-1])):
        c = d["chatter"]
        rows.append([f"{label} (draw {d['index']})", d["worst_axis_rmse_m"] * 100, d["max_ee_error_m"] * 100,
                     f"{max(c['rms_above_20hz_v']):.3f}", f"{max(c['reversals_per_s']):.1f}",
                     "yes" if any(c["limit_cycle"]) else "no"])
    print(table(["draw by worst-axis RMSE", "worst axis RMSE cm", "max EE error cm", "max RMS>20Hz V",
                 "max reversals/s", "limit cycle"], rows, floatfmt="{:.4f}"))
    print(f"p95 worst-axis RMSE {res['p95_worst_axis_rmse_m'] * 100:.4f} cm; chatter OK in "
          f"{res['share_chatter_ok'] * 100:.0f} % of draws; limit cycle in {res['share_limit_cycle'] * 100:.0f} %")
    return 0


class _FaultsHelp(argparse.HelpFormatter):
    """Lists the scenario names only when the help is printed: tpmgen.sim.faults loads numpy,
    which registering the sub-commands must not (`tpmgen rig check` starts in under 0.5 s)."""

    def _expand_help(self, action):
        if action.dest == "scenario":
            from tpmgen.sim.faults import SCENARIO_NAMES

            return "all (default) or one of: " + ", ".join(SCENARIO_NAMES)
        return super()._expand_help(action)


def register(sub: argparse._SubParsersAction) -> None:
    flt = sub.add_parser("faults", help="fault campaign: injected faults against the firmware's supervisor",
                         formatter_class=_FaultsHelp,
                         description="Each scenario injects one fault into the closed loop (firmware controller "
                         "with its supervisor, firmware plant) and reports detection, latency, fault code, safe "
                         "state, end-stop speed and final error; false trips are counted over the nominal runs "
                         "and envelope draws (docs/safety.md).")
    flt.add_argument("--scenario", default="all", metavar="NAME",
                     help="all (default) or one of the scenarios")    # listed by _FaultsHelp
    flt.add_argument("--rig", metavar="FILE", help="rig file (default: the embedded default rig)")
    flt.add_argument("--draws", type=int, default=8, metavar="N",
                     help="draws of the parameter spread and of the default envelope file, each, for the false-trip count (default 8)")
    flt.add_argument("--json", action="store_true", help="print one JSON object")
    flt.add_argument("--quiet", action="store_true", help="no progress on stderr")
    flt.set_defaults(handler=_cmd_faults)

    sim = sub.add_parser("simulate", help="closed-loop simulation of a trajectory (paper section 6)",
                         description="Closed-loop simulation: path -> quintic time scaling -> IK -> controller "
                         "-> plant -> FK. TRAJECTORY is 'square', 'star' or a trajectory file; every point of it "
                         "is checked for reachability and stroke before anything runs.")
    sim.add_argument("trajectory", metavar="TRAJECTORY", help="square | star | a trajectory TOML file")
    sim.add_argument("--controller", choices=CONTROLLERS, default="ait2fc-stfsmc")
    sim.add_argument("--backend", choices=BACKENDS, default=DEFAULT_BACKEND,
                     help=f"firmware: the whole loop in the generated C; reference: in Python "
                          f"(default {DEFAULT_BACKEND})")
    sim.add_argument("--rig", metavar="FILE", help="rig file, or 'ideal' (the paper's plant) or 'default' "
                     "(the twin; the default)")
    sim.add_argument("--seed", type=limits.seed, default=0, help="pressure-noise seed (default 0)")
    sim.add_argument("--plot", metavar="DIR", help="write PNG figures like the paper's Figures 9-12 / 14-17, "
                     "and the valve command's spectrum")
    sim.add_argument("--log", metavar="FILE.csv", help="write the time series (docs/simulation.md: time; per axis "
                     "reference, measured position, Pa, Pb, command volts; fault)")
    sim.add_argument("--json", action="store_true", help="print one JSON object")
    sim.add_argument("--quiet", action="store_true", help="no progress on stderr")
    sim.set_defaults(handler=_cmd_simulate)

    rob = sub.add_parser("robustness", help="Monte Carlo over the plant's parameters",
                         description="Closed-loop runs on plants drawn from an envelope file ([ranges]: rig key -> "
                         "[low, high] or {scale = [lo, hi]}; default: the shipped envelope, docs/twin.md), each with "
                         "its accuracy and chatter. With --spread F instead: mass, friction, dead volume, supply "
                         "pressure and valve lag each scaled by 1 + F U(-1, 1).")
    rob.add_argument("--runs", type=limits.runs, default=100, metavar="N", help="number of draws (default 100)")
    rob.add_argument("--envelope", metavar="FILE", help="envelope TOML (default: tpmgen/rigs/envelope.toml)")
    rob.add_argument("--spread", type=limits.float_range(0.0, 0.95, "a fraction"), default=None, metavar="F",
                     help="the older sweep: every factor in 1 +- F (no envelope)")
    rob.add_argument("--jobs", type=limits.jobs, default=None, metavar="J", help="parallel processes (default: all cores)")
    rob.add_argument("--scheduler", metavar="ADDRESS", default=None,
                     help="run the draws on Dask: 'local' starts a LocalCluster of --jobs workers (default 2), "
                          "or a scheduler's address (tcp://host:8786); results are those of a serial run")
    rob.add_argument("--seed", type=limits.seed, default=0, metavar="S", help="seed of the draws (default 0)")
    rob.add_argument("--trajectory", default="square", metavar="TRAJECTORY",
                     help="square | star | a trajectory file (default square)")
    rob.add_argument("--controller", choices=CONTROLLERS, default="ait2fc-stfsmc")
    rob.add_argument("--backend", choices=BACKENDS, default=ROBUSTNESS_BACKEND,
                     help=f"default {ROBUSTNESS_BACKEND}; firmware needs runtime plant parameters in the C loop")
    rob.add_argument("--rig", metavar="FILE", help="nominal rig file (default: the embedded default rig)")
    rob.add_argument("--details", action="store_true", help="with --json: every run's factors and RMSE")
    rob.add_argument("--json", action="store_true", help="print one JSON object")
    rob.add_argument("--quiet", action="store_true", help="no progress on stderr")
    rob.set_defaults(handler=_cmd_robustness)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run as: tpmgen simulate ... | tpmgen robustness ...")
