"""Vision benchmark: tpmgen's matcher beside a naive full-resolution rotation sweep, one core.

    .venv/bin/python bench/bench_vision.py [--frames N] [--baseline DIR] [--json]

Renders 1280x720 frames of a hexagon (radius 35, 50 and 65 mm) from the simulated cell,
then for each frame times
  - full search   (Matcher.locate(frame): eq 50 grey, plane view, pyramid sweep, refinement)
  - tracking mode (Matcher.locate(frame, predicted=...), prediction 0.5 mm / 1 deg off)
  - naive         (cv2.matchTemplate TM_CCOEFF_NORMED at full resolution on the grey frame,
                   template rotated in 1 deg steps over the 60 deg symmetry period, best peak)
and the world-frame errors of each against the exact ground truth. OpenCV and BLAS run on
one thread. Wall and CPU time are both reported: the machine is shared, so CPU time is the
steadier figure.

``--baseline DIR`` also times another version of tpmgen on the same frames in the same
process, its calls interleaved with this version's so that both see the same load: DIR holds
its ``tpmgen`` package, e.g. ``git archive <commit> tpmgen | tar -x -C DIR``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, also for numpy

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from tpmgen.vision.grayscale import to_gray  # noqa: E402
from tpmgen.vision.matching import Matcher, Prediction  # noqa: E402
from tpmgen.vision.repeatability import build_cell  # noqa: E402
from tpmgen.vision.scene import Hexagon, Scene, render_scene  # noqa: E402
from tpmgen.vision.template import Template, rotate_about  # noqa: E402


def load_baseline(path: str):
    """The ``tpmgen.vision.matching`` module of the tpmgen package in ``path``, loaded beside the
    one in use (its modules are kept apart from this version's in ``sys.modules``)."""
    import importlib

    def ours():
        return {k: m for k, m in sys.modules.items() if k == "tpmgen" or k.startswith("tpmgen.")}

    current = ours()
    for k in current:
        del sys.modules[k]
    sys.path.insert(0, os.path.abspath(path))
    try:
        matching = importlib.import_module("tpmgen.vision.matching")
        if not os.path.abspath(matching.__file__).startswith(os.path.abspath(path)):
            raise SystemExit(f"--baseline {path}: no tpmgen package there")
    finally:
        sys.path.pop(0)
        for k in ours():
            del sys.modules[k]
        sys.modules.update(current)
    return matching


def timed(fn, repeats: int):
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        cpus.append(time.process_time() - c0)
        walls.append(time.perf_counter() - w0)
    return out, float(np.median(walls)), float(np.median(cpus))


def naive_locate(gray: np.ndarray, template: Template, step_deg: float = 1.0, period_deg: float = 60.0):
    """Best TM_CCOEFF_NORMED peak over template rotations at full resolution (integer px, 1 deg)."""
    f = template.features
    half = int(math.ceil(f.radius_px)) + 2
    size = (2 * half + 1, 2 * half + 1)
    img = template.image.astype(np.float32)
    best = (-2.0, 0.0, 0.0, 0.0)
    for a in np.arange(0.0, period_deg, step_deg):
        rot = rotate_about(img, f.reference_px, a, size, (half, half))
        res = cv2.matchTemplate(gray, rot.astype(np.uint8), cv2.TM_CCOEFF_NORMED)
        _, score, _, loc = cv2.minMaxLoc(res)
        if score > best[0]:
            best = (score, loc[0] + half, loc[1] + half, a)
    return best


def teach(cell, radius_m: float, rng):
    c = cell.camera.center_m
    obj = Hexagon(float(c[0]), float(c[1]), 0.0, radius_m, cell.teach.height_m)
    image = render_scene(cell.camera, Scene(objects=(obj,)), 0.0, rng)
    uv = cell.camera.project(np.array([[x, y, obj.height_m] for x, y in obj.vertices()]))
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 12
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 12
    tpl = Template.from_image(image, (int(x0), int(y0), int(x1 - x0), int(y1 - y0)))
    return obj, tpl, Matcher(tpl, cell.calibration, height_m=obj.height_m)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--baseline", metavar="DIR", help="also time the tpmgen package in DIR, interleaved")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    base = load_baseline(args.baseline) if args.baseline else None
    rng = np.random.default_rng(2024)
    cell = build_cell(seed=0)
    results = []
    for radius in (0.035, 0.05, 0.065):
        taught, tpl, matcher = teach(cell, radius, rng)
        cell.teach = taught
        base_matcher = base.Matcher(tpl, cell.calibration, height_m=taught.height_m) if base else None
        for k in range(args.frames):
            obj = Hexagon(float(rng.uniform(-0.15, 0.15)), float(rng.uniform(-0.1, 0.1)), float(rng.uniform(0, 360)),
                          radius, taught.height_m)
            frame = render_scene(cell.camera, Scene(objects=(obj,)), 0.0, rng)
            xt, yt, at = cell.truth(obj)
            guess = Prediction(x_m=xt + 0.0005, y_m=yt - 0.0005, angle_deg=at + 1.0)
            matcher.locate(frame)  # warm caches (plane maps)
            row = {}
            if base_matcher is None:
                det, full_wall, full_cpu = timed(lambda: matcher.locate(frame), args.repeats)
                trk, trk_wall, trk_cpu = timed(lambda: matcher.locate(frame, predicted=guess), args.repeats)
            else:
                bguess = base.Prediction(x_m=guess.x_m, y_m=guess.y_m, angle_deg=guess.angle_deg)
                base_matcher.locate(frame)
                t = {name: ([], []) for name in ("full", "track", "base_full", "base_track")}
                calls = {"full": lambda: matcher.locate(frame), "track": lambda: matcher.locate(frame, predicted=guess),
                         "base_full": lambda: base_matcher.locate(frame),
                         "base_track": lambda: base_matcher.locate(frame, predicted=bguess)}
                out = {}
                for _ in range(args.repeats):  # interleaved: both versions see the same load
                    for name, fn in calls.items():
                        out[name], w, c = timed(fn, 1)
                        t[name][0].append(w)
                        t[name][1].append(c)
                med = {name: (float(np.median(v[0])), float(np.median(v[1]))) for name, v in t.items()}
                det, (full_wall, full_cpu) = out["full"], med["full"]
                trk, (trk_wall, trk_cpu) = out["track"], med["track"]
                bdet, btrk = out["base_full"], out["base_track"]
                row = {"base_full_wall_ms": 1e3 * med["base_full"][0], "base_full_cpu_ms": 1e3 * med["base_full"][1],
                       "base_track_wall_ms": 1e3 * med["base_track"][0],
                       "base_track_cpu_ms": 1e3 * med["base_track"][1],
                       "base_err_xy_m": math.hypot(bdet.x_m - xt, bdet.y_m - yt),
                       "base_err_angle_deg": abs((bdet.angle_deg - at + 30.0) % 60.0 - 30.0),
                       "base_tracked": btrk.mode == "track"}

            def naive():
                return naive_locate(to_gray(frame), tpl)

            (nscore, nu, nv, na), nv_wall, nv_cpu = timed(naive, 1)
            nx, ny = cell.calibration.pixel_to_world(float(nu), float(nv), taught.height_m)
            wrap = lambda d: abs((d + 30.0) % 60.0 - 30.0)  # noqa: E731
            results.append({
                "radius_m": radius, "found": det.found, "tracked": trk.mode == "track",
                "full_wall_ms": 1e3 * full_wall, "full_cpu_ms": 1e3 * full_cpu,
                "track_wall_ms": 1e3 * trk_wall, "track_cpu_ms": 1e3 * trk_cpu,
                "naive_wall_ms": 1e3 * nv_wall, "naive_cpu_ms": 1e3 * nv_cpu,
                "err_xy_m": math.hypot(det.x_m - xt, det.y_m - yt), "err_angle_deg": wrap(det.angle_deg - at),
                "track_err_xy_m": math.hypot(trk.x_m - xt, trk.y_m - yt),
                "naive_err_xy_m": math.hypot(nx - xt, ny - yt), "naive_err_angle_deg": wrap(na - at),
                "track_err_angle_deg": wrap(trk.angle_deg - at), **row,
            })
            print(f"r {radius * 1e3:.0f} mm frame {k}: full {full_cpu * 1e3:.1f} ms cpu, track {trk_cpu * 1e3:.1f}, "
                  f"naive {nv_cpu * 1e3:.0f}", file=sys.stderr)
    machine = {"platform": platform.platform(), "processor": platform.processor(), "nproc": os.cpu_count(),
               "opencv": cv2.__version__, "numpy": np.__version__, "cv2_threads": cv2.getNumThreads()}
    summary = {}
    for key in ("full_wall_ms", "full_cpu_ms", "track_wall_ms", "track_cpu_ms", "naive_wall_ms", "naive_cpu_ms",
                "base_full_cpu_ms", "base_track_cpu_ms"):
        vals = [r[key] for r in results if key in r]
        if not vals:
            continue
        summary[key] = {"median": float(np.median(vals)), "max": float(np.max(vals))}
    for key in ("err_xy_m", "err_angle_deg", "naive_err_xy_m", "naive_err_angle_deg", "track_err_xy_m",
                "track_err_angle_deg", "base_err_xy_m", "base_err_angle_deg"):
        if key in results[0]:
            summary[key + "_max"] = float(np.max([r[key] for r in results]))
    summary["speedup_full_vs_naive_cpu"] = summary["naive_cpu_ms"]["median"] / summary["full_cpu_ms"]["median"]
    summary["speedup_track_vs_naive_cpu"] = summary["naive_cpu_ms"]["median"] / summary["track_cpu_ms"]["median"]
    summary["all_found"] = all(r["found"] for r in results)
    summary["all_tracked"] = all(r["tracked"] for r in results)
    if args.json:
        print(json.dumps({"machine": machine, "summary": summary, "frames": results}, indent=1, sort_keys=True))
        return 0
    print("| radius | full search ms (cpu / wall) | tracking ms (cpu / wall) | naive sweep ms (cpu / wall) "
          "| err xy mm (full / naive) | err angle deg (full / naive) |")
    print("|---|---|---|---|---|---|")
    for radius in (0.035, 0.05, 0.065):
        rs = [r for r in results if r["radius_m"] == radius]
        med = lambda k: float(np.median([r[k] for r in rs]))  # noqa: E731
        mx = lambda k: float(np.max([r[k] for r in rs]))  # noqa: E731
        print(f"| {radius * 1e3:.0f} mm | {med('full_cpu_ms'):.1f} / {med('full_wall_ms'):.1f} "
              f"| {med('track_cpu_ms'):.1f} / {med('track_wall_ms'):.1f} "
              f"| {med('naive_cpu_ms'):.0f} / {med('naive_wall_ms'):.0f} "
              f"| {mx('err_xy_m') * 1e3:.3f} / {mx('naive_err_xy_m') * 1e3:.3f} "
              f"| {mx('err_angle_deg'):.3f} / {mx('naive_err_angle_deg'):.3f} |")
    if base:
        print("\nside by side with the baseline (--baseline), median CPU ms, interleaved calls, "
              "max angle error deg over the frames:\n")
        print("| radius | tracking ms (baseline / this) | full search ms (baseline / this) "
              "| err angle deg full (baseline / this) |")
        print("|---|---|---|---|")
        for radius in (0.035, 0.05, 0.065):
            rs = [r for r in results if r["radius_m"] == radius]
            med = lambda k: float(np.median([r[k] for r in rs]))  # noqa: E731
            mx = lambda k: float(np.max([r[k] for r in rs]))  # noqa: E731
            print(f"| {radius * 1e3:.0f} mm | {med('base_track_cpu_ms'):.1f} / {med('track_cpu_ms'):.1f} "
                  f"| {med('base_full_cpu_ms'):.1f} / {med('full_cpu_ms'):.1f} "
                  f"| {mx('base_err_angle_deg'):.3f} / {mx('err_angle_deg'):.3f} |")
    print(f"\nspeed-up (median cpu): full search {summary['speedup_full_vs_naive_cpu']:.0f}x, "
          f"tracking {summary['speedup_track_vs_naive_cpu']:.0f}x over the naive sweep; "
          f"all found: {summary['all_found']}, all tracked: {summary['all_tracked']}")
    print(f"machine: {machine}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
