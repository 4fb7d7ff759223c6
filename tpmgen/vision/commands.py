"""The ``tpmgen vision`` commands: calibrate, template, locate, repeatability.

Heavy modules (OpenCV, numpy) are imported inside the handlers so ``tpmgen --help`` stays fast.
"""

from __future__ import annotations

import argparse
import math
import os

from tpmgen import limits


def _parse_grid(text: str):
    from tpmgen.vision.errors import VisionInputError

    parts = text.lower().split("x")
    try:
        cols, rows = (int(p) for p in parts)
    except ValueError:
        raise VisionInputError(f"--grid must be COLSxROWS (e.g. 11x8), got {text!r}") from None
    if cols < 2 or rows < 2 or cols > 1000 or rows > 1000:
        raise VisionInputError(f"--grid needs 2 to 1000 dots each way, got {text!r}")
    return cols, rows


def _positive(value: float, name: str) -> float:
    from tpmgen.vision.errors import VisionInputError

    if not (math.isfinite(value) and value > 0):
        raise VisionInputError(f"{name} must be a positive number, got {value}")
    return value


def _output_file(text: str) -> str:
    from tpmgen.inputs import writable_file
    from tpmgen.errors import TpmError

    try:
        writable_file(text, "--out")
    except TpmError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--out: ")) from None
    return text


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from tpmgen.output import emit_json, progress
    from tpmgen.vision.calibration import calibrate

    grid = _parse_grid(args.grid)
    pitch_m = _positive(args.pitch_mm, "--pitch-mm") / 1e3
    cal = calibrate(args.images, grid, pitch_m, progress=progress)
    cal.save(args.out)
    k = cal.camera.camera_matrix
    summary = {
        "out": args.out, "rms_reprojection_px": cal.rms_reprojection_px, "views": len(cal.images),
        "images": cal.images, "skipped": cal.skipped, "per_view_rms_px": cal.per_view_rms_px,
        "image_size": list(cal.image_size), "camera_matrix": k.tolist(),
        "dist_coeffs": cal.camera.dist_coeffs.tolist(), "grid": list(grid), "pitch_m": pitch_m,
    }
    if args.json:
        emit_json(summary)
    else:
        d = cal.camera.dist_coeffs
        print(f"calibrated from {len(cal.images)} views ({len(cal.skipped)} skipped), "
              f"reprojection rms {cal.rms_reprojection_px:.4f} px")
        print(f"fx {k[0, 0]:.2f}  fy {k[1, 1]:.2f}  cx {k[0, 2]:.2f}  cy {k[1, 2]:.2f} px")
        print(f"k1 {d[0]:.5f}  k2 {d[1]:.5f}  p1 {d[2]:.6f}  p2 {d[3]:.6f}")
        print(f"world frame: grid in {cal.images[0]}; saved to {args.out}")
    if args.max_rms_px is not None and cal.rms_reprojection_px > args.max_rms_px:
        progress(f"reprojection rms {cal.rms_reprojection_px:.4f} px exceeds --max-rms-px {args.max_rms_px}")
        return 1
    return 0


def _cmd_template(args: argparse.Namespace) -> int:
    from tpmgen.output import emit_json
    from tpmgen.vision.frames import read_image
    from tpmgen.vision.template import Template, parse_roi

    roi = parse_roi(args.roi)
    if args.out:
        from tpmgen.inputs import writable_dir

        writable_dir(os.path.dirname(os.path.abspath(args.out)), "--out")
    if args.height_mm < 0 or not math.isfinite(args.height_mm):
        from tpmgen.vision.errors import VisionInputError

        raise VisionInputError(f"--height-mm must be a non-negative number, got {args.height_mm}")
    cal = None
    if args.calib:
        from tpmgen.vision.calibration import Calibration

        cal = Calibration.load(args.calib)
    image = read_image(args.image)
    tpl = Template.from_image(image, roi, source=os.path.abspath(args.image), symmetry=args.symmetry,
                              kind=args.kind)
    if cal is not None:
        tpl.record_plane_view(cal, args.height_mm / 1e3)
        tpl.plane_view["calibration"] = os.path.abspath(args.calib)
    out = args.out or os.path.splitext(os.path.basename(args.image))[0] + ".template"
    tpl.save(out)
    info = {"out": out, **tpl.summary()}
    if args.json:
        emit_json(info)
    else:
        rx, ry = info["reference_in_source_px"]
        print(f"template {info['size_px'][0]}x{info['size_px'][1]} px ({info['kind']}), reference point "
              f"({rx:.2f}, {ry:.2f}) px, symmetry {info['symmetry']} (angles mod {info['period_deg']:g} deg)")
        print(f"kind: {info['kind']} ({info['kind_reason']})")
        print(f"saved to {out}")
    return 0


def _cmd_locate(args: argparse.Namespace) -> int:
    from tpmgen.output import emit_json
    from tpmgen.vision.calibration import Calibration
    from tpmgen.vision.frames import read_image
    from tpmgen.vision.matching import Matcher
    from tpmgen.vision.template import Template

    if args.height_mm < 0:
        from tpmgen.vision.errors import VisionInputError

        raise VisionInputError(f"--height-mm must not be negative, got {args.height_mm}")
    cal = Calibration.load(args.calib)
    tpl = Template.load(args.template)
    image = read_image(args.image)
    matcher = Matcher(tpl, cal, height_m=args.height_mm / 1e3, min_score=args.min_score)
    det = matcher.locate(image)
    mapping = matcher.space.template_mapping
    info = {"template_kind": tpl.features.kind, "template_kind_reason": tpl.features.reason,
            "reference_m": mapping["reference_m"]}
    if tpl.plane_view and abs(float(tpl.plane_view.get("height_m", -1)) - args.height_mm / 1e3) < 1e-12:
        info["recorded_reference_m"] = tpl.plane_view.get("reference_m")
    if args.json:
        emit_json({**det.to_dict(), "image": args.image, "height_m": args.height_mm / 1e3,
                   "min_score": args.min_score, **info})
    elif det.found:
        print(f"found: x {det.x_m * 1e3:.3f} mm, y {det.y_m * 1e3:.3f} mm, angle {det.angle_deg:.3f} deg "
              f"(mod {det.period_deg:g}), score {det.score:.4f}, quality {det.quality}; "
              f"image ({det.u_px:.2f}, {det.v_px:.2f}) px; {tpl.features.kind} template")
    elif det.quality == "weak":
        print(f"not found: {det.reason}")
    else:
        print(f"refused: {det.reason}")
    if not det.found and det.quality in ("ambiguous", "implausible", "uncertain"):
        from tpmgen.output import progress

        progress(f"{args.image}: refused, {det.reason}")
    return 0 if det.found else 1


def _cmd_repeatability(args: argparse.Namespace) -> int:
    from tpmgen.output import emit_json, progress, table
    from tpmgen.vision.repeatability import PAPER_TABLE1, TARGETS, run_repeatability

    if not 1 <= args.trials <= limits.MAX_TRIALS:
        from tpmgen.vision.errors import VisionInputError

        raise VisionInputError(f"--trials must be 1 to {limits.MAX_TRIALS}, got {args.trials}")
    res = run_repeatability(args.trials, args.seed, moving=not args.no_moving, progress=progress)
    if args.json:
        emit_json(res)
        return 0 if res["targets_met"] else 1
    p = PAPER_TABLE1
    if res["found"]:
        rows = [
            ["max |error|, tpmgen", res["max_err_x_m"] * 100, res["max_err_y_m"] * 100, res["max_err_angle_deg"]],
            ["max |error|, paper", p["max_err_x_cm"], p["max_err_y_cm"], p["max_err_angle_deg"]],
            ["variance, tpmgen (cm^2, deg^2)", res["var_err_x_m"] * 1e4, res["var_err_y_m"] * 1e4,
             res["var_err_angle_deg"]],
            ["variance, paper (as printed)", p["var_err_x"], p["var_err_y"], p["var_err_angle"]],
            ["target (max)", TARGETS["max_err_xy_m"] * 100, TARGETS["max_err_xy_m"] * 100,
             TARGETS["max_err_angle_deg"]],
        ]
        print(f"Table 1, stationary hexagon (radius {res['radius_m'] * 1e3:g} mm), {res['found']}/{res['trials']} "
              f"trials found, seed {res['seed']}")
        print(table(["", "x (cm)", "y (cm)", "angle (deg)"], rows, floatfmt="{:.6f}"))
    else:
        print(f"object not found in any of the {res['trials']} trials")
    if "moving" in res:
        m = res["moving"]
        print(f"\nMoving object at {m['speed_m_s'] * 100:g} cm/s: velocity fitted over {m['frames']} frames "
              f"({m['window_s']:g} s), prediction error after {m['travel_m'] * 100:g} cm of travel: "
              f"{m['pred_err_m'] * 100:.4f} cm (paper: about 0.1 cm; target "
              f"{TARGETS['moving_pred_err_m'] * 100:g} cm)")
    print(f"\ntargets {'met' if res['targets_met'] else 'NOT met'}")
    return 0 if res["targets_met"] else 1


def register(subparsers) -> None:
    """Adds ``tpmgen vision ...`` to the top-level sub-parsers."""
    vision = subparsers.add_parser("vision", help="host vision: calibration, templates, locating, Table 1")
    sub = vision.add_subparsers(dest="vision_command", required=True,
                                metavar="{calibrate,template,locate,repeatability}")

    cal = sub.add_parser("calibrate", help="camera and working-plane calibration from dot-grid images")
    cal.add_argument("images", nargs="+", metavar="IMAGE",
                     help="dot-grid images; the first shows the grid on the working plane (defines the world frame)")
    cal.add_argument("--grid", required=True, metavar="COLSxROWS", help="dots per row x dots per column, e.g. 11x8")
    cal.add_argument("--pitch-mm", required=True, type=limits.float_range(0.01, 1000.0, "a dot spacing in mm",
                                                                            lo_open=True), metavar="P", help="dot spacing in mm")
    cal.add_argument("--out", default="calibration.json", type=_output_file, metavar="FILE", help="calibration file (JSON)")
    cal.add_argument("--max-rms-px", type=float, default=None, metavar="PX",
                     help="exit 1 if the reprojection rms exceeds this")
    cal.add_argument("--json", action="store_true", help="print one JSON object")
    cal.set_defaults(handler=_cmd_calibrate)

    tpl = sub.add_parser("template", help="cut a template (and its features) from an image")
    tpl.add_argument("image", metavar="IMAGE")
    tpl.add_argument("--roi", required=True, metavar="X,Y,W,H", help="region of interest in pixels")
    tpl.add_argument("--out", metavar="PATH", help="template directory (default: IMAGE's name + .template)")
    tpl.add_argument("--symmetry", type=limits.int_range(1, 360, "a symmetry order"), default=None, metavar="N",
                     help="rotational symmetry order (default: detected)")
    tpl.add_argument("--kind", choices=("auto", "object", "patch"), default="auto",
                     help="object: the whole object in the ROI, its reference its area centroid; patch: the "
                          "ROI as it is, its reference the ROI centre; auto (default): an object if one stands "
                          "out from the background at the ROI border, else a patch")
    tpl.add_argument("--calib", metavar="FILE", default=None,
                     help="also record the template's mapping onto this calibration's plane")
    tpl.add_argument("--height-mm", type=float, default=0.0, metavar="H",
                     help="with --calib: height of the object's top above the working plane (mm)")
    tpl.add_argument("--json", action="store_true", help="print one JSON object")
    tpl.set_defaults(handler=_cmd_template)

    loc = sub.add_parser("locate", help="locate a template in an image, in the calibrated plane")
    loc.add_argument("image", metavar="IMAGE")
    loc.add_argument("--calib", required=True, metavar="FILE", help="calibration file from 'vision calibrate'")
    loc.add_argument("--template", required=True, metavar="PATH", help="template from 'vision template'")
    loc.add_argument("--height-mm", type=limits.float_range(0.0, 10000.0, "a height in mm"), default=0.0, metavar="H",
                     help="height of the object's top above the working plane (mm)")
    loc.add_argument("--min-score", type=limits.float_range(0.0, 1.0, "a score"), default=0.8, metavar="S", help="eq 52 score threshold")
    loc.add_argument("--json", action="store_true", help="print one JSON object")
    loc.set_defaults(handler=_cmd_locate)

    rep = sub.add_parser("repeatability", help="the paper's Table 1 and moving-object test on rendered frames")
    rep.add_argument("--trials", type=int, default=10, metavar="N")
    rep.add_argument("--seed", type=limits.seed, default=0, metavar="S")
    rep.add_argument("--no-moving", action="store_true", help="skip the moving-object test")
    rep.add_argument("--json", action="store_true", help="print one JSON object")
    rep.set_defaults(handler=_cmd_repeatability)
