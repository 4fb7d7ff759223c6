"""Intercept and motion plan: where and when to meet a moving object, and the moves to get it there.

The robot waits at the ready point. Given the object's predicted position p(t) (from the
tracker's least-squares velocity), the grip time t_g must satisfy

    t_g = t_start + T_approach(|p(t_g) - ready|) + T_descend + T_settle

(the approach takes longer the farther the object is when it is met). The fixed point is found
by iteration: it contracts, since dT/dt_g = (15/8) |v_belt| / v_max << 1. Every duration is then
rounded up to whole control periods and the intercept recomputed at the rounded t_g, so the
gripper closes exactly on a control tick.

The moves (grip point, robot frame), each one firmware segment (straight line, quintic timing):
approach (to above the intercept), descend, settle (hold), grip (hold while the fingers close),
lift, move (to above the place), lower, release (hold while the fingers open), rise, return.
The whole platform path is checked for reach and stroke before anything is sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tpmgen import protocol
from tpmgen.errors import TpmError, TrajectoryError
from tpmgen.pickplace.cell import CellConfig
from tpmgen.trajectory import QUINTIC_PEAK_RATE, Path, Segment

MAX_ITERATIONS = 50
TIME_TOLERANCE_S = 1e-9


class PlanError(TpmError):
    """No feasible intercept or plan (unreachable, not converged)."""


@dataclass(frozen=True)
class Move:
    name: str
    target_tcp_m: tuple[float, float, float]
    duration_s: float
    gripper: bool


@dataclass
class Plan:
    start_s: float                  # the firmware starts the first move at this control tick
    start_tcp_m: np.ndarray
    moves: list[Move]
    t_grip_s: float                 # the gripper closes at the start of "grip"
    intercept_tcp_m: np.ndarray     # the predicted object grip point at t_grip
    iterations: int

    def start_times_s(self) -> np.ndarray:
        return self.start_s + np.concatenate([[0.0], np.cumsum([m.duration_s for m in self.moves])])

    @property
    def end_s(self) -> float:
        return float(self.start_times_s()[-1])

    def move_start_s(self, name: str) -> float:
        times = self.start_times_s()
        for m, t in zip(self.moves, times):
            if m.name == name:
                return float(t)
        raise KeyError(name)

    def platform_path(self, cfg: CellConfig) -> Path:
        segs = tuple(Segment(tuple(cfg.platform(m.target_tcp_m).tolist()), m.duration_s) for m in self.moves)
        return Path(tuple(cfg.platform(self.start_tcp_m).tolist()), segs, name="pick-place plan")

    def messages(self, cfg: CellConfig, first_seq: int = 0) -> list[bytes]:
        return [protocol.encode_move(first_seq + i, cfg.platform(m.target_tcp_m), m.duration_s, m.gripper)
                for i, m in enumerate(self.moves)]


def ticks(duration_s: float, period_s: float) -> float:
    """The duration rounded up to whole control periods."""
    return math.ceil(duration_s / period_s - 1e-9) * period_s


def transfer_time_s(distance_m: float, cfg: CellConfig) -> float:
    """A quintic move's duration so that its peak speed (15/8 d/T) stays at max_speed_m_s."""
    return max(cfg.min_move_s, QUINTIC_PEAK_RATE * distance_m / cfg.max_speed_m_s)


def intercept(predict_xy, start_s: float, cfg: CellConfig) -> tuple[float, np.ndarray, int]:
    """(t_grip, grip point, iterations) for ``predict_xy(t)`` -> robot (x, y) of the object."""
    ready = cfg.ready_tcp
    fixed = cfg.descend_s + cfg.settle_s
    t = start_s + cfg.min_move_s + fixed
    for k in range(1, MAX_ITERATIONS + 1):
        xy = np.asarray(predict_xy(t), float)
        d = float(np.linalg.norm(np.array([*xy, cfg.approach_z_m]) - ready))
        t_next = start_s + transfer_time_s(d, cfg) + fixed
        if abs(t_next - t) < TIME_TOLERANCE_S:
            return t_next, np.array([*np.asarray(predict_xy(t_next), float), cfg.grip_z_m]), k
        t = t_next
    raise PlanError(f"intercept did not converge in {MAX_ITERATIONS} iterations (last change "
                    f"{abs(t_next - t):.3g} s)")


def plan_pick_place(predict_xy, start_s: float, cfg: CellConfig, rig) -> Plan:
    """The moves for one object; PlanError if the intercept or any point of the path is infeasible."""
    ts = rig.control_period_s
    t_cont, _, iterations = intercept(predict_xy, start_s, cfg)
    ready = cfg.ready_tcp
    # Round the approach up to whole periods, then aim where the object will be at that tick.
    t_approach = ticks(t_cont - start_s - cfg.descend_s - cfg.settle_s, ts)
    descend, settle, lift = ticks(cfg.descend_s, ts), ticks(cfg.settle_s, ts), ticks(cfg.lift_s, ts)
    close, release = ticks(cfg.gripper.close_s, ts), ticks(cfg.gripper.release_s, ts)
    t_grip = start_s + t_approach + descend + settle
    xy = np.asarray(predict_xy(t_grip), float)
    grip = np.array([xy[0], xy[1], cfg.grip_z_m])
    above = np.array([xy[0], xy[1], cfg.approach_z_m])
    place = cfg.place_tcp
    place_above = place + np.array([0.0, 0.0, cfg.approach_clearance_m])
    t_transfer = ticks(transfer_time_s(float(np.linalg.norm(place_above - above)), cfg), ts)
    t_return = ticks(transfer_time_s(float(np.linalg.norm(ready - place_above)), cfg), ts)
    moves = [
        Move("approach", tuple(above), t_approach, False),
        Move("descend", tuple(grip), descend, False),
        Move("settle", tuple(grip), settle, False),
        Move("grip", tuple(grip), close, True),
        Move("lift", tuple(above), lift, True),
        Move("transfer", tuple(place_above), t_transfer, True),
        Move("lower", tuple(place), descend, True),
        Move("release", tuple(place), release, False),
        Move("rise", tuple(place_above), lift, False),
        Move("return", tuple(ready), t_return, False),
    ]
    plan = Plan(start_s, ready.copy(), moves, t_grip, grip, iterations)
    try:
        plan.platform_path(cfg).check(rig)
    except TrajectoryError as exc:
        raise PlanError(f"plan for the intercept at {np.round(grip, 4).tolist()} m is infeasible: {exc}") from None
    return plan
