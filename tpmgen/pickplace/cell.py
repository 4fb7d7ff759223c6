"""The simulated pick-and-place cell (paper section 6.3.2): belt, camera, robot, gripper, place.

Frames. The belt frame (tpmgen.vision.scene): belt surface z = 0, x across the belt, y along it
in the direction of travel. The robot frame is the TPM's base frame (paper section 3, z up,
the platform below the base): its axes are parallel to the belt's and its origin lies
``base_height_m`` above the belt point ``base_on_belt_m``. The camera reports positions in its
calibration grid's frame; ``registration`` maps them to the robot frame. Here it is the exact
pose of the calibration board (the simulated board sits in a fixture whose place on the belt
is known), so registration adds no error; on a real cell it is measured once.

Tool. The gripper's grip point (TCP) lies ``tool_length_m`` below the platform centre. Commands
to the firmware carry platform-centre points; the host converts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from tpmgen.errors import InputError

#: Paper section 6.3: the soft gripper conforms around objects of radius 35-65 mm.
GRIPPER_RADIUS_RANGE_M = (0.035, 0.065)


class PickPlaceError(InputError):
    """A pick-and-place setting is invalid (the message names it)."""


@dataclass(frozen=True)
class Gripper:
    """The soft triangular gripper and its capture tolerance.

    The paper's gripper conforms around any object radius in [35, 65] mm: its fingers stay in
    contact anywhere over a 30 mm band of radial travel. An object held off-centre by e meets
    the fingers at radii r - e on one side and r + e on the other; the band absorbs this for a
    centred design object while |e| <= (65 - 35) / 2 = 15 mm. That half-band is the capture
    tolerance in the horizontal plane (docs/pickplace.md discusses its limits). Vertically, the
    finger tips must close on the object's side wall: the grip point within half the object's
    height of its mid-height (``vertical_tolerance_m``)."""

    radius_range_m: tuple[float, float] = GRIPPER_RADIUS_RANGE_M
    close_s: float = 0.3     # fingers close (the gripper holds still meanwhile)
    release_s: float = 0.3

    @property
    def capture_tolerance_m(self) -> float:
        lo, hi = self.radius_range_m
        return 0.5 * (hi - lo)

    @staticmethod
    def vertical_tolerance_m(object_height_m: float) -> float:
        return 0.5 * object_height_m

    def strict_tolerance_m(self, radius_m: float) -> float:
        """The contact band for this object's own radius: min(r - r_min, r_max - r)."""
        lo, hi = self.radius_range_m
        return max(0.0, min(radius_m - lo, hi - radius_m))


@dataclass(frozen=True)
class CellConfig:
    """Everything the simulated cell is made of (SI units). Defaults: the paper's Experiment 3."""

    belt_speed_m_s: float = 0.021            # paper 6.3.2: 2.1 cm/s along the image's y axis
    belt_width_m: float = 0.24
    object_x_range_m: tuple[float, float] = (-0.05, 0.05)   # belt x of arriving objects
    entry_margin_m: float = 0.012            # tracking starts once the object is this far inside the view
    object_height_m: float = 0.008
    radius_range_m: tuple[float, float] = GRIPPER_RADIUS_RANGE_M
    camera_width_px: int = 1280              # C920-like at 1280 x 720
    camera_height_px: int = 720
    calibration_views: int = 8
    fps: float = 10.0
    track_frames: int = 11                   # frames located before planning (1 s at 10 fps)
    timestamp_jitter_s: float = 0.0005
    host_latency_s: float = 0.1              # last frame -> commands arrive at the firmware
    base_on_belt_m: tuple[float, float] = (0.0, 0.0)
    base_height_m: float = 0.724             # base plane above the belt surface
    tool_length_m: float = 0.10              # platform centre -> grip point
    approach_clearance_m: float = 0.05       # grip point above the object before descending
    ready_tcp_m: tuple[float, float] = (0.0, -0.08)   # robot x, y of the waiting point
    place_tcp_m: tuple[float, float] = (-0.19, 0.0)   # robot x, y of the place location
    max_speed_m_s: float = 0.15              # peak Cartesian speed of transfer moves
    min_move_s: float = 0.6
    descend_s: float = 1.2                   # final approach: slow, so the grip is accurate
    settle_s: float = 0.3                    # hold at grip height before closing
    lift_s: float = 0.8
    gripper: Gripper = field(default_factory=Gripper)
    precision: str = "double"

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise PickPlaceError(f"{f.name}: got {v!r}; expected a finite number")
        if not 0.0 < self.belt_speed_m_s <= 0.2:
            raise PickPlaceError(f"belt_speed_m_s: got {self.belt_speed_m_s!r}; expected 0 < v <= 0.2 m/s")
        lo, hi = self.radius_range_m
        glo, ghi = self.gripper.radius_range_m
        if not (glo <= lo <= hi <= ghi):
            raise PickPlaceError(f"radius_range_m: got {self.radius_range_m!r}; expected within the gripper's "
                                 f"{glo * 1e3:.0f}-{ghi * 1e3:.0f} mm")
        if self.track_frames < 3:
            raise PickPlaceError(f"track_frames: got {self.track_frames}; expected at least 3")
        if self.fps <= 0 or self.host_latency_s < 0:
            raise PickPlaceError("fps must be > 0 and host_latency_s >= 0")
        for name in ("descend_s", "settle_s", "lift_s", "min_move_s", "max_speed_m_s"):
            if getattr(self, name) <= 0:
                raise PickPlaceError(f"{name}: got {getattr(self, name)!r}; expected > 0")
        if self.precision not in ("double", "float"):
            raise PickPlaceError(f"precision: got {self.precision!r}; expected double or float")

    def with_(self, **changes) -> "CellConfig":
        return replace(self, **changes)

    # ---------------------------------------------------------------- frames
    def belt_to_robot(self, x_belt, y_belt, height_m=0.0) -> np.ndarray:
        """Belt point (and height above the belt) -> robot-frame point (m)."""
        bx, by = self.base_on_belt_m
        return np.stack(np.broadcast_arrays(np.asarray(x_belt, float) - bx, np.asarray(y_belt, float) - by,
                                            np.asarray(height_m, float) - self.base_height_m), axis=-1)

    @property
    def grip_z_m(self) -> float:
        """Robot z of the grip point at an object's mid-height (also on the place table)."""
        return -self.base_height_m + 0.5 * self.object_height_m

    @property
    def approach_z_m(self) -> float:
        return self.grip_z_m + self.approach_clearance_m

    def platform(self, tcp) -> np.ndarray:
        """Platform centre for a grip point (robot frame)."""
        return np.asarray(tcp, float) + np.array([0.0, 0.0, self.tool_length_m])

    def tcp(self, platform) -> np.ndarray:
        return np.asarray(platform, float) - np.array([0.0, 0.0, self.tool_length_m])

    @property
    def ready_tcp(self) -> np.ndarray:
        return np.array([*self.ready_tcp_m, self.approach_z_m])

    @property
    def place_tcp(self) -> np.ndarray:
        return np.array([*self.place_tcp_m, self.grip_z_m])


@dataclass
class Registration:
    """Calibration grid frame -> robot frame (2D rigid map, possibly a reflection)."""

    origin_robot_m: np.ndarray   # robot x, y of the grid origin
    x_axis: np.ndarray           # robot direction of grid x
    y_axis: np.ndarray           # robot direction of grid y

    def to_robot(self, x_grid, y_grid) -> np.ndarray:
        return self.origin_robot_m + np.asarray(x_grid, float) * self.x_axis + np.asarray(y_grid, float) * self.y_axis

    def velocity_to_robot(self, vx_grid, vy_grid) -> np.ndarray:
        return vx_grid * self.x_axis + vy_grid * self.y_axis


def registration_from_grid_frame(cfg: CellConfig, frame) -> Registration:
    """The exact registration of a simulated cell (the board's pose in belt coordinates)."""
    bx, by = cfg.base_on_belt_m
    origin = np.asarray(frame.origin_m, float) - np.array([bx, by])
    return Registration(origin, np.asarray(frame.x_axis, float), np.asarray(frame.y_axis, float))
