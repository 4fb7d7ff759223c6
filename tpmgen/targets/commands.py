"""`tpmgen generate`, `tpmgen build` and `tpmgen verify`."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tpmgen import limits

DEFAULT_OUT = "generated_c"


def _default_out() -> Path:
    from tpmgen.firmware import repo_generated_dir

    root = repo_generated_dir()
    return root if root is not None else Path(DEFAULT_OUT)


def _cmd_generate(args: argparse.Namespace) -> int:
    from tpmgen import config
    from tpmgen.codegen import render
    from tpmgen.output import emit_json, progress

    rig = config.load_rig(args.rig)
    out = Path(args.out) if args.out else _default_out()
    render.precisions_for(args.precision)
    if args.check:
        problems = render.check(rig, out, args.precision)
        if args.json:
            emit_json({"out": str(out), "current": not problems, "problems": problems})
        elif problems:
            print(f"{out} is stale: regenerate with `tpmgen generate`", file=sys.stderr)
            for p in problems:
                print(f"  {p}", file=sys.stderr)
        else:
            print(f"{out} is current (rig '{rig.name}', hash {rig.hash[:12]})")
        return 1 if problems else 0
    t0 = time.perf_counter()
    files = render.generate(rig, out, args.precision)
    if args.precision == "both":
        from tpmgen.firmware import seed_generated_cache

        seed_generated_cache(rig, out, files)
    wall = time.perf_counter() - t0
    if args.json:
        emit_json({"out": str(out), "files": [str(f) for f in files], "wall_s": wall})
    else:
        progress(f"generated {len(files)} files in {out} for rig '{rig.name}' in {wall:.1f} s")
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    from tpmgen.codegen import render
    from tpmgen.targets import build as targets
    from tpmgen.output import emit_json

    src = Path(args.source) if args.source else _default_out()
    if args.out:
        from tpmgen.inputs import writable_dir

        writable_dir(args.out, "--out")
    results = []
    for precision in render.precisions_for(args.precision):
        results.append(targets.build(args.target, src, precision, Path(args.out) if args.out else None))
    if args.json:
        emit_json({"target": args.target, "builds": results})
    else:
        for r in results:
            print(f"{r['target']} {r['precision']}: {r['artifact']}")
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from tpmgen import config
    from tpmgen.codegen import render
    from tpmgen.targets import build as targets
    from tpmgen.output import emit_json, table

    from tpmgen.output import progress

    rig = config.load_rig(args.rig)
    summaries = []
    for precision in render.precisions_for(args.precision):
        label = f"verify {args.target} {precision}"
        if not args.json:
            progress(f"{label}: building and loading the firmware, then {args.cases} vectors per function")
        t0 = time.perf_counter()

        def step(done, total, stage, label=label, t0=t0):
            progress(f"{label}: {stage} ({done}/{total} stages, {time.perf_counter() - t0:.1f} s)")

        summaries.append(targets.verify(args.target, rig, precision, cases=args.cases,
                                        progress=None if args.json else step,
                                        **({"source": args.source} if args.source else {})))
    ok = all(s["passed"] for s in summaries)
    if args.json:
        if len(summaries) == 1:
            emit_json(summaries[0])
        else:
            emit_json({"target": args.target, "precision": args.precision, "passed": ok,
                       "cases": sum(s["cases"] for s in summaries),
                       "max_abs_err": max(s["max_abs_err"] for s in summaries),
                       "max_rel_err": max(s["max_rel_err"] for s in summaries), "results": summaries})
    else:
        for s in summaries:
            rows = [[r["signal"], r["cases"], r["max_abs_err"], r["max_rel_err"], r["worst_ratio"],
                     "pass" if r["passed"] else "FAIL"] for r in s["signals"]]
            print(f"verify {s['target']} {s['precision']}: {'PASSED' if s['passed'] else 'FAILED'}")
            print(table(["signal", "cases", "max abs err", "max rel err", "err/tol", "result"], rows))
            print()
    return 0 if ok else 1


def register(sub: argparse._SubParsersAction) -> None:
    gen = sub.add_parser("generate", help="render the firmware's C from the rig and the symbolic model")
    gen.add_argument("--rig", metavar="FILE", help="rig file (default: the embedded default rig)")
    gen.add_argument("--precision", default="both", choices=("double", "float", "both"))
    gen.add_argument("--out", metavar="DIR", help="output folder (default: generated_c/ of this checkout)")
    gen.add_argument("--check", action="store_true", help="exit 1 if DIR differs from what would be generated")
    gen.add_argument("--json", action="store_true")
    gen.set_defaults(handler=_cmd_generate)

    build = sub.add_parser("build", help="compile the generated C for a target")
    build.add_argument("--target", default="host", choices=("host", "crio", "cortex-m4f"))
    build.add_argument("--precision", default="both", choices=("double", "float", "both"))
    build.add_argument("--source", metavar="DIR", help="generated folder (default: generated_c/)")
    build.add_argument("--out", metavar="DIR", help="where the libraries go (default: a cache)")
    build.add_argument("--json", action="store_true")
    build.set_defaults(handler=_cmd_build)

    ver = sub.add_parser("verify", help="compare the firmware with the reference on the same vectors")
    ver.add_argument("--target", default="host", choices=("host", "crio", "cortex-m4f"))
    ver.add_argument("--precision", default="both", choices=("double", "float", "both"))
    ver.add_argument("--rig", metavar="FILE")
    ver.add_argument("--source", metavar="DIR", help="verify this generated folder (tpmgen generate --rig "
                     "FILE --out DIR; it must be that rig's) instead of the checkout's or the cache's rendering; "
                     "on crio and cortex-m4f its cross build (the one tpmgen build --source DIR made)")
    ver.add_argument("--cases", type=limits.verify_cases, default=10000,
                     help=f"random vectors per function (default 10000, at most {limits.MAX_VERIFY_CASES})")
    ver.add_argument("--json", action="store_true")
    ver.set_defaults(handler=_cmd_verify)
