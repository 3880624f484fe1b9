"""Dead reckoning from simulated wheel encoders, with the errors a real AmigoBot's odometry has.

Each step the true travel of each wheel (mm, from the physics) picks up random slip, becomes whole
encoder ticks (the fractional remainder carries over to the next step), and is converted back to mm
with the wheel diameters and wheel base the robot *believes*, which differ from the true ones by the
systematic errors of ``OdometryNoise``. The pose is integrated from those believed wheel travels, so
it drifts away from the true pose the way real odometry does (the thesis's figure 5.4).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from amigo_env.errors import ConfigError
from amigo_env.models import RobotModel


@dataclass(frozen=True, slots=True)
class OdometryNoise:
    """Systematic and random odometry error.

    Attributes:
        wheel_diameter_error: believed / true wheel diameter - 1 (fraction), both wheels: scales
            every distance.
        wheel_base_error: believed / true wheel base - 1 (fraction): scales every turn by
            1 / (1 + error).
        wheel_mismatch: left minus right believed diameter error (fraction). The believed left
            wheel is ``1 + wheel_mismatch / 2`` too large and the right one too small, so a straight
            path is believed to curve clockwise (positive) or counter-clockwise (negative).
        slip_per_mm: variance of each wheel's travel error per mm of that wheel's travel (mm^2/mm):
            the error grows as the square root of the distance.
        slip_per_rad: variance of the extra heading error per radian turned (rad^2/rad): slip when
            turning.
    """

    wheel_diameter_error: float = 0.0
    wheel_base_error: float = 0.0
    wheel_mismatch: float = 0.0
    slip_per_mm: float = 0.0
    slip_per_rad: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ConfigError(f"odometry noise {f.name} must be finite, got {value}")
        for name in ("slip_per_mm", "slip_per_rad"):
            if getattr(self, name) < 0:
                raise ConfigError(
                    f"odometry noise {name} is a variance >= 0, got {getattr(self, name)}"
                )
        for name in ("wheel_diameter_error", "wheel_base_error"):
            if getattr(self, name) <= -1.0:
                raise ConfigError(f"odometry noise {name} must be > -1, got {getattr(self, name)}")
        if abs(self.wheel_mismatch) >= 2.0:
            raise ConfigError(
                f"odometry noise wheel_mismatch must be in (-2, 2), got {self.wheel_mismatch}"
            )

    @property
    def is_zero(self) -> bool:
        return all(getattr(self, f.name) == 0.0 for f in fields(self))


ODOMETRY_PRESETS: dict[str, OdometryNoise] = {
    "none": OdometryNoise(),
    # About 3 deg/min of systematic heading drift at 80 mm/s from the wheel mismatch, 1 % turn error
    # from the wheel base, and a random heading walk of a degree or two per minute.
    "default": OdometryNoise(
        wheel_diameter_error=0.005,
        wheel_base_error=0.01,
        wheel_mismatch=0.002,
        slip_per_mm=0.005,
        slip_per_rad=5e-5,
    ),
    "high": OdometryNoise(
        wheel_diameter_error=0.015,
        wheel_base_error=0.03,
        wheel_mismatch=0.006,
        slip_per_mm=0.02,
        slip_per_rad=2e-4,
    ),
}
"""Named odometry error levels."""


def get_odometry_noise(noise: str | OdometryNoise) -> OdometryNoise:
    """Resolve a preset name (``none``, ``default``, ``high``); an ``OdometryNoise`` passes."""
    if isinstance(noise, OdometryNoise):
        return noise
    try:
        return ODOMETRY_PRESETS[noise]
    except (KeyError, TypeError):
        raise ConfigError(
            f"unknown odometry noise {noise!r}; valid presets: {sorted(ODOMETRY_PRESETS)}"
        ) from None


_NORMAL_BLOCK = 256


class Odometry:
    """Encoder counting and dead reckoning for one robot.

    Attributes:
        x, y: believed position (mm) in the raw odometry frame.
        th: believed heading (rad, unwrapped).
        left_ticks, right_ticks: encoder counters.
    """

    def __init__(self, model: RobotModel, noise: OdometryNoise, rng: np.random.Generator) -> None:
        self.noise = noise
        self.rng = rng
        self._ticks_per_mm = model.ticks_per_mm
        scale = 1.0 + noise.wheel_diameter_error
        # Believed mm per tick of each wheel.
        self._left_mm = scale * (1.0 + noise.wheel_mismatch / 2.0) / self._ticks_per_mm
        self._right_mm = scale * (1.0 - noise.wheel_mismatch / 2.0) / self._ticks_per_mm
        self._base = model.wheel_base * (1.0 + noise.wheel_base_error)
        self._slip_mm = noise.slip_per_mm > 0.0
        self._slip_rad = noise.slip_per_rad > 0.0
        # Normal draws are taken from ``rng`` in blocks (one call per block, not per step).
        self._normals: list[float] = []
        self._next = 0
        self.reset()

    def reset(self) -> None:
        """Pose and counters to zero (SETO)."""
        self.x = 0.0
        self.y = 0.0
        self.th = 0.0
        self.left_ticks = 0
        self.right_ticks = 0
        self._left_rest = 0.0
        self._right_rest = 0.0

    def update(self, left_mm: float, right_mm: float) -> None:
        """Count one step's true wheel travel (mm, signed) and integrate the believed pose."""
        self.count(((left_mm, right_mm),))

    def count(self, travel: Sequence[tuple[float, float]]) -> None:
        """``update`` for each step's (left, right) travel (mm) in turn, in one call."""
        noise = self.noise
        slip_mm, slip_rad = noise.slip_per_mm, noise.slip_per_rad
        ticks_per_mm = self._ticks_per_mm
        left_rest, right_rest = self._left_rest, self._right_rest
        x, y, th = self.x, self.y, self.th
        for left_mm, right_mm in travel:
            if self._slip_mm:
                left_mm += self._normal() * math.sqrt(slip_mm * abs(left_mm))
                right_mm += self._normal() * math.sqrt(slip_mm * abs(right_mm))
            left = left_rest + left_mm * ticks_per_mm
            right = right_rest + right_mm * ticks_per_mm
            left_ticks = round(left)
            right_ticks = round(right)
            left_rest = left - left_ticks
            right_rest = right - right_ticks
            self.left_ticks += left_ticks
            self.right_ticks += right_ticks
            dl = left_ticks * self._left_mm
            dr = right_ticks * self._right_mm
            ds = (dl + dr) / 2.0
            dth = (dr - dl) / self._base
            if self._slip_rad and dth != 0.0:
                dth += self._normal() * math.sqrt(slip_rad * abs(dth))
            mid = th + dth / 2.0
            x += ds * math.cos(mid)
            y += ds * math.sin(mid)
            th += dth
        self._left_rest, self._right_rest = left_rest, right_rest
        self.x, self.y, self.th = x, y, th

    def _normal(self) -> float:
        if self._next == len(self._normals):
            self._normals = self.rng.standard_normal(_NORMAL_BLOCK).tolist()
            self._next = 0
        value = self._normals[self._next]
        self._next += 1
        return value

    def reseed(self, rng: np.random.Generator) -> None:
        """Draw from ``rng`` from now on, dropping any draws buffered from the old generator."""
        self.rng = rng
        self._normals = []
        self._next = 0

    @property
    def th_deg(self) -> float:
        """Believed heading in degrees, in [-180, 180)."""
        return (math.degrees(self.th) + 180.0) % 360.0 - 180.0
