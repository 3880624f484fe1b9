"""Immutable records that cross the backend boundary: poses and one robot cycle's state."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


def normalize_deg(angle: float) -> float:
    """Wrap an angle in degrees to [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


_new = object.__new__
_set = object.__setattr__


@dataclass(frozen=True, slots=True)
class Pose:
    """A planar pose: x and y in mm, th in degrees counter-clockwise, in [-180, 180)."""

    x: float = 0.0
    y: float = 0.0
    th: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x) and math.isfinite(self.y) and math.isfinite(self.th)):
            raise ValueError(f"pose must be finite, got ({self.x}, {self.y}, {self.th})")
        object.__setattr__(self, "th", normalize_deg(self.th))

    @classmethod
    def from_radians(cls, x: float, y: float, th_rad: float) -> Pose:
        """``Pose(x, y, degrees(th_rad))`` (mm, mm, rad), built faster: the simulator builds two
        a cycle."""
        if not math.isfinite(x + y + th_rad):
            raise ValueError(f"pose must be finite, got ({x}, {y}, {th_rad} rad)")
        pose = _new(cls)
        _set(pose, "x", x)
        _set(pose, "y", y)
        _set(pose, "th", (math.degrees(th_rad) + 180.0) % 360.0 - 180.0)
        return pose

    def __iter__(self) -> Iterator[float]:
        """Unpack as ``x, y, th = pose``."""
        return iter((self.x, self.y, self.th))

    def as_array(self) -> np.ndarray:
        """``[x mm, y mm, th deg]`` as a float64 array."""
        return np.array([self.x, self.y, self.th], dtype=np.float64)

    def compose(self, other: Pose) -> Pose:
        """This pose followed by ``other`` expressed in this pose's frame."""
        rad = math.radians(self.th)
        c, s = math.cos(rad), math.sin(rad)
        return Pose(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.th + other.th,
        )

    def relative_to(self, origin: Pose) -> Pose:
        """This pose expressed in the frame of ``origin`` (the inverse of ``compose``)."""
        rad = math.radians(origin.th)
        c, s = math.cos(rad), math.sin(rad)
        dx, dy = self.x - origin.x, self.y - origin.y
        return Pose(c * dx + s * dy, -s * dx + c * dy, self.th - origin.th)

    def distance_to(self, other: Pose) -> float:
        """Euclidean distance between the positions (mm)."""
        return math.hypot(self.x - other.x, self.y - other.y)


@dataclass(frozen=True, slots=True)
class RobotState:
    """Everything a backend reports about one robot cycle, consistent by construction.

    Attributes:
        time: robot clock (s): simulated time, or seconds since the connection opened.
        cycle: index of the robot cycle (SIP number) this state was taken from.
        pose: pose by odometry, as the robot believes it (mm, mm, deg).
        left_vel / right_vel: measured wheel speeds (mm/s).
        vel / rot_vel: translational (mm/s) and rotational (deg/s, CCW) speed.
        sonar: latest range of every transducer (mm, read-only float64 array); no echo is
            reported as the model's ``sonar_max_range``.
        left_stalled / right_stalled: a motor pushes but its wheel does not turn.
        motors_enabled: the motors accept motion commands.
        move_done / heading_done: no MOVE, or no HEAD/DHEAD, is in progress.
        battery: battery voltage (V).
        true_pose: ground-truth pose where the backend knows it (simulator, replay), else None.
    """

    time: float
    cycle: int
    pose: Pose
    left_vel: float
    right_vel: float
    vel: float
    rot_vel: float
    sonar: np.ndarray
    left_stalled: bool
    right_stalled: bool
    motors_enabled: bool
    move_done: bool
    heading_done: bool
    battery: float
    true_pose: Pose | None = None

    @property
    def stalled(self) -> bool:
        """Either motor is stalled."""
        return self.left_stalled or self.right_stalled
