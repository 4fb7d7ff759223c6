"""Pick-and-place runs end to end: rendered frames -> locate -> track -> intercept -> plan ->
command messages -> firmware (queue, on-target references, controller, plant) -> grip check.

One run, on the shared simulated cell (camera calibrated once from rendered grid views):
1. An object of random radius (35-65 mm), across-belt position and angle rides the belt.
   Its template is taught from a frame of it under the camera (one teach per object type).
2. ``track_frames`` frames at ``fps`` are rendered and located (tracking mode after the
   first); the tracker fits the velocity by least squares.
3. The commands reach the firmware ``host_latency_s`` after the last frame; the firmware
   starts them on its next control tick. The plan aims at the tracker's prediction.
4. tpm_cell_run steps the firmware: the queue's quintic segments and IK give the references,
   the controller drives the simulated plant (stick-slip friction, valve lag, sensor noise).
5. The grip is judged on the tick where the gripper command turns on: the true grip point
   (forward kinematics of the plant's true pistons, minus the tool) against the object's
   true position at that instant.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from tpmgen import config
from tpmgen.pickplace.cell import CellConfig, Registration, registration_from_grid_frame
from tpmgen.pickplace.plan import PlanError, plan_pick_place
from tpmgen.sim.chatter import KEYS as CHATTER_KEYS
from tpmgen.sim.chatter import chatter

TARGETS = {"success_rate": 1.0, "grip_error_p95_m": 0.003}
TAIL_S = 0.5   # simulated after the plan ends


@dataclass
class Cell:
    cfg: CellConfig
    rig: object
    vision: object          # tpmgen.vision.SimulatedCell: camera, calibration, grid frame
    registration: Registration
    firmware: object
    kinematics: object
    view_edge_y_m: float    # belt y of the image's upstream edge (its first row, at the centre)


def build(cfg: CellConfig | None = None, seed: int = 0, rig=None, progress=None) -> Cell:
    """Calibrates the camera from rendered grid views and loads the firmware."""
    from tpmgen.firmware import Firmware, generated_dir_for
    from tpmgen.reference.kinematics import kinematics
    from tpmgen.vision import build_cell, default_camera

    cfg = cfg or CellConfig()
    rig = rig or config.load_rig()
    camera = default_camera(width=cfg.camera_width_px, height=cfg.camera_height_px)
    vision = build_cell(seed, radius_m=0.05, height_m=cfg.object_height_m, n_views=cfg.calibration_views,
                        camera=camera, progress=progress)
    fw = Firmware.load(cfg.precision, source_dir=generated_dir_for(rig) / cfg.precision)
    u = np.linspace(0, camera.width - 1, 33)
    edge = float(np.max(camera.pixel_to_world(u, np.zeros_like(u), cfg.object_height_m)[1]))
    return Cell(cfg, rig, vision, registration_from_grid_frame(cfg, vision.frame), fw, kinematics(rig), edge)


@dataclass
class RunResult:
    index: int
    radius_m: float
    success: bool
    reason: str
    grip_error_m: float = float("nan")      # horizontal: grip point vs object centre at the grip
    grip_error_z_m: float = float("nan")    # grip point z minus the object's mid-height
    grip_offset_m: tuple = ()               # (dx, dy) grip point minus object centre
    strict_ok: bool = False                 # within the object's own contact band as well
    t_grip_s: float = float("nan")
    cycle_time_s: float = float("nan")      # first frame -> robot back at the ready point
    prediction_error_m: float = float("nan")  # vision's predicted grip point vs truth
    velocity_m_s: tuple = ()
    rejected: int = 0
    skipped: bool = False                   # vision refused the object (ambiguous, implausible, uncertain)
    chatter: dict = field(default_factory=dict)   # the valve commands' (tpmgen.sim.chatter), once the robot ran
    trace: dict = field(default_factory=dict, repr=False)

    def summary(self) -> dict:
        return {"run": self.index, "radius_m": self.radius_m, "success": self.success, "reason": self.reason,
                "grip_error_m": self.grip_error_m, "grip_error_z_m": self.grip_error_z_m,
                "strict_ok": self.strict_ok, "t_grip_s": self.t_grip_s, "cycle_time_s": self.cycle_time_s,
                "prediction_error_m": self.prediction_error_m, "velocity_m_s": list(self.velocity_m_s),
                "rejected_commands": self.rejected, "skipped": self.skipped, "chatter": self.chatter}


def _teach(cell: Cell, radius_m: float, rng):
    """A template of this object type, taught under the camera (as build_cell teaches)."""
    from tpmgen.vision import Hexagon, Matcher, Template

    cam = cell.vision.camera
    h = cell.cfg.object_height_m
    c = cam.center_m
    teach = Hexagon(float(c[0]), float(c[1]), float(rng.uniform(0, 60)), radius_m, h)
    image = cell.vision.render([teach], rng=rng)
    uv = cam.project(np.array([[x, y, h] for x, y in teach.vertices()]))
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 12
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 12
    template = Template.from_image(image, (int(x0), int(y0), int(x1 - x0), int(y1 - y0)), source="teach frame")
    return Matcher(template, cell.vision.calibration, height_m=h)


def run_once(cell: Cell, index: int, rng: np.random.Generator, keep_trace: bool = False,
             radius_m: float | None = None) -> RunResult:
    """One object end to end; ``radius_m`` overrides the random radius (tests)."""
    from tpmgen.vision import Hexagon, Tracker

    cfg, rig = cell.cfg, cell.rig
    ts = rig.control_period_s
    radius = float(rng.uniform(*cfg.radius_range_m))
    radius = radius if radius_m is None else float(radius_m)
    x0 = float(rng.uniform(*cfg.object_x_range_m))
    # Tracking starts when the whole object has come into view.
    entry_y = cell.view_edge_y_m + radius + cfg.entry_margin_m
    obj = Hexagon(x0, entry_y, float(rng.uniform(0, 360)), radius, cfg.object_height_m,
                  velocity_m_s=(0.0, cfg.belt_speed_m_s))
    result = RunResult(index, radius, False, "")
    matcher = _teach(cell, radius, rng)

    def truth_robot(t):
        t = np.asarray(t, float)
        return cfg.belt_to_robot(obj.x_m + 0.0 * t, obj.y_m + cfg.belt_speed_m_s * t, 0.5 * cfg.object_height_m)

    # Vision: frames over the tracking window.
    tracker = Tracker(window=cfg.track_frames)
    t_frame = 0.0
    for k in range(cfg.track_frames):
        t_frame = k / cfg.fps
        image = cell.vision.render([obj.at(t_frame)], t_s=t_frame, rng=rng, belt_speed_m_s=cfg.belt_speed_m_s)
        stamp = t_frame + float(rng.normal(0.0, cfg.timestamp_jitter_s))
        det = matcher.locate(image, predicted=tracker.predict(stamp) if len(tracker) else None)
        if not det.found and getattr(det, "quality", "weak") in ("ambiguous", "implausible", "uncertain"):
            # a refused match is never acted on: the object is left on the belt, and logged
            result.skipped = True
            result.reason = f"skipped: vision refused the object at frame {k}: {det.reason}"
            logging.getLogger(__name__).warning("run %d: %s", index, result.reason)
            return result
        if not det.found:
            result.reason = f"vision lost the object at frame {k} (score {det.score:.3f})"
            return result
        det.t_s = stamp
        tracker.add(det)
    vel = tracker.velocity()
    result.velocity_m_s = tuple(cell.registration.velocity_to_robot(vel.vx, vel.vy).tolist())

    def predict_xy(t):
        p = tracker.predict(t)
        return cell.registration.to_robot(p.x_m, p.y_m)

    # Plan from the first control tick after the commands arrive.
    k_start = math.ceil((t_frame + cfg.host_latency_s) / ts - 1e-9)
    try:
        plan = plan_pick_place(predict_xy, k_start * ts, cfg, rig)
    except PlanError as exc:
        result.reason = str(exc)
        return result

    # Firmware: idle at the ready point until the commands arrive, then the plan.
    fw, kin = cell.firmware, cell.kinematics
    start_platform = cfg.platform(plan.start_tcp_m)
    ctrl = fw.controller()
    plant = fw.plant(kin.ik(start_platform), seed=int(rng.integers(2**31)))
    motion = fw.motion(start_platform)
    logs = [fw.cell_run(ctrl, plant, motion, k_start)]
    for seq, msg in enumerate(plan.messages(cfg)):
        status = motion.submit(msg)
        if status != "TPM_OK":
            result.rejected += 1
            result.reason = f"firmware rejected command {seq} ({plan.moves[seq].name}): {status}"
            return result
    n_rest = math.ceil((plan.end_s + TAIL_S) / ts) - k_start
    logs.append(fw.cell_run(ctrl, plant, motion, n_rest))
    log = {k: np.concatenate([part[k] for part in logs]) for k in logs[0]}
    t = np.arange(log["gripper"].size) * ts
    result.chatter = chatter(log["volts"], ts, rig.valve.voltage_centre_v)

    closed = np.flatnonzero(log["gripper"] == 1)
    if closed.size == 0:
        result.reason = "the gripper never closed"
        return result
    k_grip = int(closed[0])
    t_grip = float(t[k_grip])
    tcp = cfg.tcp(kin.fk(log["state"][k_grip, :, 0]))
    obj_at_grip = truth_robot(t_grip)
    err = tcp - obj_at_grip
    result.t_grip_s = t_grip
    result.grip_error_m = float(np.hypot(err[0], err[1]))
    result.grip_error_z_m = float(err[2])
    result.grip_offset_m = (float(err[0]), float(err[1]))
    result.prediction_error_m = float(np.linalg.norm(plan.intercept_tcp_m[:2] - obj_at_grip[:2]))
    result.cycle_time_s = plan.end_s
    tol = cfg.gripper.capture_tolerance_m
    ztol = cfg.gripper.vertical_tolerance_m(cfg.object_height_m)
    result.strict_ok = result.grip_error_m <= cfg.gripper.strict_tolerance_m(radius)
    if abs(t_grip - plan.t_grip_s) > 1.5 * ts:
        result.reason = f"gripper closed at {t_grip:.3f} s, planned {plan.t_grip_s:.3f} s"
    elif result.grip_error_m > tol:
        result.reason = f"grip point {result.grip_error_m * 1e3:.2f} mm from the object, tolerance {tol * 1e3:.0f} mm"
    elif abs(result.grip_error_z_m) > ztol:
        result.reason = f"grip point {result.grip_error_z_m * 1e3:+.2f} mm off the object's mid-height " \
                        f"(tolerance {ztol * 1e3:.1f} mm)"
    else:
        result.success = True
        result.reason = "gripped"
    if keep_trace:
        tcp_all = cfg.tcp(kin.fk(log["state"][:, :, 0]))
        carried = truth_robot(t)
        if result.success:   # held from the grip to the release, then left on the table
            opened = np.flatnonzero((log["gripper"] == 0) & (np.arange(t.size) > k_grip))
            k_rel = int(opened[0]) if opened.size else t.size
            carried[k_grip:k_rel] = tcp_all[k_grip:k_rel] - err
            carried[k_rel:] = carried[k_rel - 1]
        result.trace = {"t": t, "tcp": tcp_all, "tcp_ref": cfg.tcp(log["pose"]), "gripper": log["gripper"],
                        "object": carried, "plan": plan, "k_grip": k_grip, "radius_m": radius,
                        "angle_deg": obj.angle_deg, "frames_t": np.arange(cfg.track_frames) / cfg.fps}
    return result


def run_many(runs: int, seed: int = 0, cfg: CellConfig | None = None, progress=None, keep_traces: int = 1,
             cell: Cell | None = None) -> dict:
    """``runs`` randomized runs; the statistics the CLI and the benchmark report."""
    from tpmgen.pickplace.cell import PickPlaceError

    if int(runs) < 1:
        raise PickPlaceError(f"--runs: got {runs}; expected at least 1")
    t0 = time.perf_counter()
    cell = cell or build(cfg, seed, progress=progress)
    cfg = cell.cfg
    rng = np.random.default_rng(seed + 1)
    results = []
    for i in range(int(runs)):
        r = run_once(cell, i, rng, keep_trace=i < keep_traces)
        results.append(r)
        if progress:
            progress(f"run {i + 1}/{runs}: r = {r.radius_m * 1e3:.1f} mm, {r.reason}"
                     + (f", grip error {r.grip_error_m * 1e3:.2f} mm" if math.isfinite(r.grip_error_m) else ""))
    return summarize(results, cfg, seed, time.perf_counter() - t0)


def worst_chatter(per_run: list[dict]) -> dict:
    """Per axis, the worst of the runs' chatter metrics (each metric's maximum, limit_cycle
    in any run); empty lists when no run reached the robot."""
    out = {}
    for key in CHATTER_KEYS:
        columns = list(zip(*(c[key] for c in per_run))) if per_run else []
        out[key] = [any(col) if key == "limit_cycle" else float(max(col)) for col in columns]
    return out


def summarize(results: list[RunResult], cfg: CellConfig, seed: int, wall_s: float) -> dict:
    errors = np.array([r.grip_error_m for r in results if math.isfinite(r.grip_error_m)])
    zerr = np.array([abs(r.grip_error_z_m) for r in results if math.isfinite(r.grip_error_z_m)])
    cycles = np.array([r.cycle_time_s for r in results if math.isfinite(r.cycle_time_s)])
    pred = np.array([r.prediction_error_m for r in results if math.isfinite(r.prediction_error_m)])
    successes = sum(r.success for r in results)

    def pct(a, q):
        return float(np.percentile(a, q)) if a.size else float("nan")

    out = {
        "runs": len(results), "successes": successes, "success_rate": successes / len(results),
        "grip_error_p95_m": pct(errors, 95), "grip_error_mean_m": float(errors.mean()) if errors.size else None,
        "grip_error_median_m": pct(errors, 50), "grip_error_max_m": float(errors.max()) if errors.size else None,
        "grip_error_z_p95_m": pct(zerr, 95), "grip_error_z_max_m": float(zerr.max()) if zerr.size else None,
        "prediction_error_p95_m": pct(pred, 95),
        "cycle_time_s": float(cycles.mean()) if cycles.size else None,
        "cycle_time_max_s": float(cycles.max()) if cycles.size else None,
        "strict_successes": sum(r.strict_ok and r.success for r in results),
        "skipped": sum(r.skipped for r in results),
        "capture_tolerance_m": cfg.gripper.capture_tolerance_m,
        "vertical_tolerance_m": cfg.gripper.vertical_tolerance_m(cfg.object_height_m),
        "belt_speed_m_s": cfg.belt_speed_m_s, "seed": seed, "precision": cfg.precision,
        "targets": TARGETS, "per_run": [r.summary() for r in results], "wall_s": wall_s,
        "chatter": worst_chatter([r.chatter for r in results if r.chatter]),
    }
    out["targets_met"] = bool(out["success_rate"] >= TARGETS["success_rate"] and errors.size
                              and out["grip_error_p95_m"] <= TARGETS["grip_error_p95_m"])
    out["_results"] = results
    return out
