"""A rectilinear (Manhattan) heading prior from sonar wall traces.

Indoor walls mostly meet at right angles (Beevers and Huang, "Inferring and enforcing relative
constraints in SLAM", WAFR 2006, use this for sparse-sensing SLAM). A sonar fixed on a robot that
drives straight past a wall puts its echoes on a line parallel to that wall: the line's direction,
modulo 90 degrees, tells the odometry's heading error against the building's axes.

``WallCompass`` is fed one sweep at a time (``correct(odometry, ranges)``) and returns the
corrected odometry pose:

- per transducer, the echo points (the axis end at the measured range, in the odometry frame)
  of consecutive sweeps form a *run* while they stay on a line (perpendicular RMS residual at most
  ``max_residual_mm``), close together (``max_gap_mm``) and the robot turns little
  (``max_turn_deg``);
- a closed run at least ``min_length_mm`` long with ``min_points`` echoes is a wall direction;
- a Kalman filter (``HeadingFilter``) estimates the heading correction, the odometry's heading
  drift per metre and the building's axes (modulo 90 degrees); the first wall fixes the axes, as
  uncertain as the correction it was seen with;
- every later wall gives an innovation: its direction with the correction of its time minus the
  axes, wrapped to +-45 degrees; the filter takes it when the walls of the last ``window_mm`` of
  travel are rectilinear (the length-weighted mean of ``exp(4i alpha)`` has a resultant length of
  at least ``min_resultant``) and the innovation lies within ``gate_sigmas`` standard deviations
  and within ``max_innovation_deg``;
- the filter's process noise is the odometry's: a random heading walk per metre travelled and
  per radian turned, and a heading drift per metre that may itself change slowly.

A second filter assumes exact odometry (no noise, only the axes to learn). The drifting filter's
correction becomes the target only once the walls are ``min_evidence_nats`` more likely under it,
so exact odometry is left as it is; the applied correction follows the target at most
``max_slew_deg_per_m`` per metre, so that a mapping method fed the corrected odometry sees it
turn gradually, as drift does, instead of jumping. The corrected pose's heading is the
odometry's plus the applied correction, and every translation step of the odometry is rotated
by the correction at that time, so positions follow.

A whole recording (``correct_log``, what ``amigo slam --rectilinear`` maps from) is followed from
several initial drifts (``drift_hypotheses``): the first wall fixes the axes only modulo 90 deg,
and where the robot meets it late (52 m into the CSAIL log, its odometry 45 deg off by then) a
filter from no drift fixes them on the wrong side; the filter under which the walls are most
likely is kept. Where its walls decide that the odometry drifts, the path before that point is
corrected too, the correction growing in proportion to the distance travelled up to the one
asked for there (``whole_log_decision``). A compass fed sweep by sweep (the wrapper, live SLAM)
can do neither and keeps one filter from no drift.

Where walls are not at right angles the resultant test and the gate refuse them and the odometry
passes unchanged; where most walls are, the few others are refused as outliers. The sonars'
walls count only within the sensor model's range (1 m by default): longer pseudo-sonar echoes
from laser logs land off the transducer's axis often enough to fool the test against exact
odometry (docs/experiments.md). Only where those walls are sparse (``min_walls_per_m``) does
``correct_log`` trace them again within ``sparse_range_mm`` (3 m), asking stronger evidence for
drift (``sparse_min_evidence_nats``); a compass fed sweep by sweep cannot know that in advance
and keeps the sensor model's range.

``AxisCompass`` serves live exploration instead: fed the *estimated* pose, it traces walls from
foot points (a beam that meets a wall within its cone echoes from the foot of the
perpendicular), which turning on the spot does not move, and asks for heading corrections of
the estimate itself, weighed by a scalar Kalman filter.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from slam.grid import check_positive
from slam.sensor_model import SonarModel

DEFAULT_RECTILINEAR = True
"""Whether the default method (``slam.offline.DEFAULT_METHOD``, ``ours``) maps after this
heading prior unless told not to (``amigo slam --no-rectilinear``,
``SlamObservation(rectilinear=False)``, ``map_log`` given a ``config``): medians over seeds 1-3
of docs/experiments.md, ``ours`` with the prior meets the rooms' targets and every real log's at
the importer's default preset (``labmate-borenstein1996``), and at ``default`` all but Freiburg
101's (whose walls the sonars rarely trace within 1 m, and within 3 m give it 1.00, 0.11, 1.00);
``ours`` without it only the rooms'; with it no seed there of any log maps worse than odometry,
and from perfect odometry every recording stays within 74 mm. The other
methods take the prior only when asked (``--rectilinear``); ``thesis`` never does."""


@dataclass(frozen=True)
class RectilinearConfig:
    """Parameters of ``WallCompass``.

    Attributes:
        max_range_mm: echoes at or beyond this range are not wall points (mm); None uses the
            sensor model's ``in_range_mm``.
        max_residual_mm: largest RMS distance of a run's echoes from their fitted line (mm).
        max_gap_mm: largest distance between two consecutive echoes of a run (mm).
        max_turn_deg: largest change of the robot's heading over a run (deg).
        max_missing: sweeps in a row without an echo that end a transducer's run.
        min_points: fewest echoes a run needs to count.
        min_length_mm: shortest extent along its line a run needs to count (mm).
        line_sigma_deg: standard deviation of one run's direction (deg) for a run of
            ``min_length_mm``; longer runs count as more precise (inverse to their length).
        min_runs: fewest walls within ``window_mm`` (this one included) for a wall to count.
        min_resultant: smallest resultant length of ``exp(4i alpha)`` (weighted by run length)
            over the runs of the last ``window_mm``, for the evidence to count as rectilinear
            (1: all at right angles, about 0 for directions spread evenly), in [0, 1].
        window_mm: travel over which the runs' rectilinearity is judged (mm).
        gate_sigmas: innovations beyond this many standard deviations are refused.
        max_innovation_deg: innovations beyond this are refused however uncertain the
            correction (deg, at most 45). A wall fixes the axes only modulo 90 deg: once the
            gate is wider than half of that, a wall nearer the next axis is taken for this one.
            Without the cap, on CSAIL, where the sonars trace a wall every 25 m or so and the
            correction's standard deviation grows to 15-17 deg between them, one wall turned
            the correction from 44 to 12 deg at 159 m (the odometry 47 deg off): ours + prior
            0.59, 0.80, 0.65 at default noise, 1.08-1.14 (worse than odometry) at
            ``labmate-borenstein1996``'s; with it 0.28, 0.15, 0.27 and 0.17, 0.08, 0.07.
        heading_walk_deg_per_sqrt_m: random heading error of the odometry (deg per square root
            of metre travelled).
        heading_walk_deg_per_sqrt_rad: random heading error of the odometry's turns (deg per
            square root of radian turned).
        drift_sigma_deg_per_m: prior standard deviation of the odometry's heading drift
            (deg per m).
        drift_walk_deg_per_m_per_sqrt_m: how fast that drift may change (deg per m, per square
            root of metre travelled).
        outlier_share: share of runs that may be walls off the axes (or no walls), in [0, 1).
        min_evidence_nats: how much more likely (log-likelihood, nats) the runs must be under
            drifting odometry than under exact odometry before the correction is applied.
        max_slew_deg_per_m: fastest change of the applied correction (deg per m travelled),
            so that it turns the path gradually, as drift does, and continuous localization fed
            the corrected odometry can follow it; None: the correction is applied at once (the
            particle filter, whose particles draw their own drift, does better so:
            ``slam.offline.rectilinear_for``).
        drift_hypotheses: ``correct_log`` (a whole recording) runs the filters from this many
            initial drifts spread evenly over +-1.5 ``drift_sigma_deg_per_m``, each as uncertain
            as their spacing, and keeps the one under which the walls are most likely (its
            evidence plus the drift prior's log-density): the first wall fixes the axes only
            modulo 90 deg, and a robot that meets it after 50 m of 0.8 deg per m drift fixes them
            on the wrong side from no drift; 1: one filter from no drift with the prior's spread
            (odd).
        whole_log_decision: when the kept filter decides that the odometry drifts (its
            evidence reaches ``min_evidence_nats``), ``correct_log`` follows the recording once
            more with the correction growing from the start in proportion to the distance
            travelled up to the one the walls asked for at that point (a steady drift), instead
            of leaving the path before it uncorrected: on CSAIL the walls decide after 103 m, at
            a correction of 56-74 deg.
        sparse_range_mm: ``correct_log`` traces the walls again from echoes under this range
            (mm) where those under ``max_range_mm`` give fewer than ``min_walls_per_m`` wall
            directions per metre travelled (None: never). Freiburg 101's sonars trace no wall
            within 1 m, Orebro's 4 in 221 m, where CSAIL's trace one every 17 m and Intel's and
            Seattle's one every 4-8 m: on those the long echoes, which land off the
            transducer's axis, fool the test against exact odometry (CSAIL from perfect
            odometry ends 15-17 m off with walls traced to 1.5-3 m), on the sparse logs they
            do not (0 mm at 3 m, 3.5 m off at 4 m on Freiburg 101).
        min_walls_per_m: fewest wall directions per metre travelled, traced within
            ``max_range_mm``, below which the walls are traced within ``sparse_range_mm``.
        sparse_min_evidence_nats: ``min_evidence_nats`` for the walls traced within
            ``sparse_range_mm``. From perfect odometry the first 44 m of Freiburg 101 (the
            excerpt in tests/data) give 15.7 nats for drift: two runs seen at once on a wall
            13 deg off the axes; 20 is the round value above it. Against 10, ATE / odometry
            of the prior alone at ``labmate-borenstein1996``'s error, seeds 1-3: Freiburg 101
            0.14, 0.12, 0.17 (0.10, 0.23, 0.18), Orebro 0.18, 0.29, 0.73 (0.18, 0.51, 1.21); at
            ``default``'s: Freiburg 101 1.00, 0.11, 1.00 (0.05, 0.13, 0.46), Orebro 0.13, 0.07,
            0.34 (0.13, 0.32, 0.21).
    """

    max_range_mm: float | None = None
    max_residual_mm: float = 40.0
    max_gap_mm: float = 1500.0
    max_turn_deg: float = 15.0
    max_missing: int = 2
    min_points: int = 4
    min_length_mm: float = 800.0
    line_sigma_deg: float = 4.0
    min_runs: int = 1
    min_resultant: float = 0.7
    window_mm: float = 10000.0
    gate_sigmas: float = 3.0
    max_innovation_deg: float = 22.5
    heading_walk_deg_per_sqrt_m: float = 1.0
    heading_walk_deg_per_sqrt_rad: float = 1.5
    drift_sigma_deg_per_m: float = 1.0
    drift_walk_deg_per_m_per_sqrt_m: float = 0.02
    outlier_share: float = 0.2
    min_evidence_nats: float = 10.0
    max_slew_deg_per_m: float | None = 2.0
    drift_hypotheses: int = 13
    whole_log_decision: bool = True
    sparse_range_mm: float | None = 3000.0
    min_walls_per_m: float = 0.03
    sparse_min_evidence_nats: float = 20.0

    def __post_init__(self) -> None:
        counts = ("max_missing", "min_points", "min_runs", "drift_hypotheses")
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name in (
                "max_range_mm",
                "max_slew_deg_per_m",
                "sparse_range_mm",
            ):
                continue
            if f.name == "whole_log_decision":
                if not isinstance(value, bool):
                    raise ValueError(f"RectilinearConfig.{f.name} must be a bool, got {value!r}")
                continue
            kind = int if f.name in counts else int | float
            if isinstance(value, bool) or not isinstance(value, kind):
                what = "an integer" if f.name in counts else "a number"
                raise ValueError(f"RectilinearConfig.{f.name} must be {what}, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(
                    f"RectilinearConfig.{f.name} must be a finite number >= 0, got {value!r}"
                )
        positive = (
            "max_range_mm",
            "max_residual_mm",
            "max_gap_mm",
            "min_length_mm",
            "line_sigma_deg",
            "min_runs",
            "window_mm",
            "gate_sigmas",
            "max_innovation_deg",
            "max_slew_deg_per_m",
            "sparse_range_mm",
        )
        for name in positive:
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise ValueError(f"RectilinearConfig.{name} must be > 0, got {value!r}")
        if self.drift_hypotheses < 1 or self.drift_hypotheses % 2 == 0:
            raise ValueError(
                "RectilinearConfig.drift_hypotheses must be an odd integer >= 1, "
                f"got {self.drift_hypotheses!r}"
            )
        if self.max_innovation_deg > 45:
            raise ValueError(
                "RectilinearConfig.max_innovation_deg must be at most 45 (walls are known modulo "
                f"90 deg), got {self.max_innovation_deg!r}"
            )
        if self.min_points < 2:
            raise ValueError(f"RectilinearConfig.min_points must be >= 2, got {self.min_points!r}")
        if self.min_resultant > 1:
            raise ValueError(
                f"RectilinearConfig.min_resultant must be in [0, 1], got {self.min_resultant!r}"
            )
        for name, bound in (("max_turn_deg", 90), ("outlier_share", 1)):
            if getattr(self, name) >= bound:
                raise ValueError(
                    f"RectilinearConfig.{name} must be below {bound}, got {getattr(self, name)!r}"
                )


class _Run:
    """Consecutive echoes of one transducer (odometry frame, mm), with running moments so that
    adding an echo and fitting the line cost the same however long the run is."""

    def __init__(self, point: tuple[float, float], heading: float, travel: float) -> None:
        self.origin = point
        self.points = [point]
        self.first_heading = heading
        self.turn_low = self.turn_high = 0.0  # heading change since the first echo (deg)
        self.travel_first = self.travel_last = travel
        self._sums = np.zeros(5)  # x, y, xx, xy, yy about the first echo

    def _moments(self, point: tuple[float, float]) -> np.ndarray:
        x, y = point[0] - self.origin[0], point[1] - self.origin[1]
        return np.array([x, y, x * x, x * y, y * y])

    def turn_with(self, heading: float) -> float:
        """The run's heading range (deg) if the robot's next echo comes at ``heading``."""
        turn = _wrap180(heading - self.first_heading)
        return max(self.turn_high, turn) - min(self.turn_low, turn)

    def add(self, point: tuple[float, float], heading: float, travel: float) -> None:
        self.points.append(point)
        self._sums += self._moments(point)
        turn = _wrap180(heading - self.first_heading)
        self.turn_low, self.turn_high = min(self.turn_low, turn), max(self.turn_high, turn)
        self.travel_last = travel

    def fit(self) -> tuple[float, float]:
        """(direction deg in [0, 180), RMS distance of the echoes from the line mm)."""
        n = len(self.points)
        mx, my, sxx, sxy, syy = self._sums / n
        a, b, c = sxx - mx * mx, sxy - mx * my, syy - my * my
        smallest = 0.5 * (a + c) - math.hypot(0.5 * (a - c), b)
        direction = 0.5 * math.degrees(math.atan2(2.0 * b, a - c))
        return direction % 180.0, math.sqrt(max(smallest, 0.0))

    def residual_with(self, point: tuple[float, float]) -> float:
        """The fit's RMS residual (mm) if ``point`` were added."""
        self._sums += self._moments(point)
        self.points.append(point)
        residual = self.fit()[1]
        self.points.pop()
        self._sums -= self._moments(point)
        return residual

    def length(self, direction: float) -> float:
        """Extent of the echoes along ``direction`` (deg), in mm."""
        a = math.radians(direction)
        along = np.asarray(self.points) @ np.array([math.cos(a), math.sin(a)])
        return float(np.ptp(along))


@dataclass(frozen=True)
class WallRun:
    """A wall direction measured by one run.

    Attributes:
        direction_deg: the line's direction in the odometry frame (deg, in [0, 180)).
        length_mm: its extent along the line (mm).
        travel_mm: distance travelled at the run's middle (mm).
        innovation_deg: the direction, corrected, minus the axes' (wrapped to +-45 deg) as the
            drifting filter saw it (0 for the run that fixed the axes; NaN where the recent
            runs were not rectilinear).
        accepted: whether the drifting filter took it.
    """

    direction_deg: float
    length_mm: float
    travel_mm: float
    innovation_deg: float
    accepted: bool


def _wrap45(deg: float) -> float:
    return (deg + 45.0) % 90.0 - 45.0


def _wrap180(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


class HeadingFilter:
    """A Kalman filter over the heading correction (deg), the heading drift (deg per m) and,
    from the first wall on, the building's axes in the corrected frame (deg, modulo 90).

    Args:
        walk_deg_per_sqrt_m: random heading walk per square root of metre travelled (deg).
        walk_deg_per_sqrt_rad: random heading walk per square root of radian turned (deg).
        drift_sigma_deg_per_m: prior standard deviation of the drift (deg per m).
        drift_walk: change of the drift per square root of metre (deg per m).
    """

    def __init__(
        self,
        walk_deg_per_sqrt_m: float,
        walk_deg_per_sqrt_rad: float,
        drift_sigma_deg_per_m: float,
        drift_walk: float,
    ) -> None:
        self.walk_per_m = walk_deg_per_sqrt_m**2
        self.walk_per_rad = walk_deg_per_sqrt_rad**2
        self.drift_walk = drift_walk**2
        self.state = np.zeros(2)
        self.covariance = np.diag([0.0, drift_sigma_deg_per_m**2])

    @property
    def has_axes(self) -> bool:
        return len(self.state) == 3

    def predict(self, metres: float, radians: float) -> None:
        """Move on by ``metres`` travelled and ``radians`` turned (either way)."""
        # The transition adds ``metres`` times the drift to the correction: F P F^T row and
        # column operations, in place (this runs once per sweep and filter).
        self.state[0] += metres * self.state[1]
        p = self.covariance
        p[0, :] += metres * p[1, :]
        p[:, 0] += metres * p[:, 1]
        p[0, 0] += self.walk_per_m * metres + self.walk_per_rad * radians
        p[1, 1] += self.drift_walk * metres

    def corrected(self, direction: float, back: float) -> float:
        """A direction measured ``back`` metres ago (deg), with the correction of that time."""
        return direction + float(self.state[0] - back * self.state[1])

    def fix_axes(self, direction: float, back: float, sigma: float) -> None:
        """The first wall (deg, odometry frame, ``sigma`` deg) fixes the axes, as uncertain as
        the correction it was seen with."""
        h = np.array([1.0, -back])
        cross = self.covariance @ h
        grown = np.zeros((3, 3))
        grown[:2, :2] = self.covariance
        grown[2, :2] = grown[:2, 2] = cross
        grown[2, 2] = float(h @ cross) + sigma**2
        self.state = np.append(self.state, _wrap45(self.corrected(direction, back)))
        self.covariance = grown

    def innovation(self, direction: float, back: float, sigma: float) -> tuple[float, float]:
        """The corrected direction minus the axes (deg, wrapped to +-45) and its variance."""
        h = np.array([1.0, -back, -1.0])
        spread = float(h @ self.covariance @ h) + sigma**2
        return _wrap45(self.corrected(direction, back) - float(self.state[2])), spread

    def update(self, innovation: float, spread: float, back: float) -> None:
        """Take an innovation of ``innovation`` (deg) with variance ``spread``."""
        h = np.array([1.0, -back, -1.0])
        gain = self.covariance @ h / spread
        self.state = self.state - gain * innovation
        self.state[2] = _wrap45(float(self.state[2]))
        self.covariance = self.covariance - np.outer(gain, h @ self.covariance)


class WallCompass:
    """Corrects odometry's heading from wall directions seen by the sonars, one sweep at a time.

    Two filters follow the walls: one for drifting odometry (the config's noise), one for exact
    odometry (no noise, only the axes to learn). The correction is the drifting filter's once
    its innovations are at least ``min_evidence_nats`` more likely than the exact one's, so
    that exact odometry stays as it is; it turns at most ``max_slew_deg_per_m`` per metre.

    Args:
        sensor: the sonar model (transducer poses, the shortest usable range).
        config: see ``RectilinearConfig``.
        drift_deg_per_m: the drifting filter's initial heading drift (deg per m).
        drift_sigma_deg_per_m: its standard deviation (deg per m); None: the config's
            ``drift_sigma_deg_per_m``.
        ramp: ``(travel mm, correction deg)`` where this compass decides that the odometry
            drifts (``decided``, from a first pass over the same recording, ``correct_log``):
            until then the target correction grows in proportion to the distance travelled up
            to the correction of that time, as a steady drift would have it, instead of 0.

    Example:
        >>> compass = WallCompass(sensor)                    # doctest: +SKIP
        >>> corrected = compass.correct(odometry, ranges)    # per sweep, in order
    """

    def __init__(
        self,
        sensor: SonarModel,
        config: RectilinearConfig | None = None,
        drift_deg_per_m: float = 0.0,
        drift_sigma_deg_per_m: float | None = None,
        ramp: tuple[float, float] | None = None,
    ) -> None:
        self.sensor = sensor
        self.config = RectilinearConfig() if config is None else config
        self.ramp = ramp
        self.decided: tuple[float, float] | None = None
        """``(travel mm, correction deg)`` where the walls first said the odometry drifts."""
        cfg = self.config
        self._max_range = sensor.in_range_mm if cfg.max_range_mm is None else cfg.max_range_mm
        self._runs: list[_Run | None] = [None] * sensor.sonar_count
        self._missing = [0] * sensor.sonar_count
        self.drifting = HeadingFilter(
            cfg.heading_walk_deg_per_sqrt_m,
            cfg.heading_walk_deg_per_sqrt_rad,
            cfg.drift_sigma_deg_per_m if drift_sigma_deg_per_m is None else drift_sigma_deg_per_m,
            cfg.drift_walk_deg_per_m_per_sqrt_m,
        )
        self.drifting.state[1] = drift_deg_per_m
        self.exact = HeadingFilter(0.0, 0.0, 0.0, 0.0)
        self.evidence_nats = 0.0
        """Log-likelihood of the walls seen under drifting odometry minus under exact odometry."""
        self.wall_runs: list[WallRun] = []
        """Every run that counted as a wall direction, in order."""
        self.wall_directions: list[list[tuple[float, float, float]]] = []
        """Per sweep taken, the ``(direction deg, length mm, travel mm)`` of its walls."""
        self._recent: deque[WallRun] = deque()
        self._travel = 0.0
        self._last: np.ndarray | None = None
        self._pose = np.zeros(3)
        self._applied = 0.0

    @property
    def travel_mm(self) -> float:
        """Distance travelled so far (mm)."""
        return self._travel

    @property
    def max_range_mm(self) -> float:
        """Echoes at or beyond this range are not wall points (mm)."""
        return self._max_range

    @property
    def drifts(self) -> bool:
        """Whether the walls say the odometry drifts (and the correction is applied)."""
        return self.evidence_nats >= self.config.min_evidence_nats

    @property
    def correction_deg(self) -> float:
        """The heading correction applied now (deg): corrected = odometry heading + this."""
        return self._applied

    @property
    def target_deg(self) -> float:
        """The correction the walls ask for (deg): the drifting filter's once ``drifts``, else
        0 (or the ``ramp``); the applied one follows it at most ``max_slew_deg_per_m`` per
        metre."""
        if self.drifts:
            return float(self.drifting.state[0])
        if self.ramp is not None and self.ramp[0] > 0:
            return self.ramp[1] * min(self._travel / self.ramp[0], 1.0)
        return 0.0

    @property
    def drift_deg_per_m(self) -> float:
        """The drifting filter's estimate of the heading drift (deg per m travelled)."""
        return float(self.drifting.state[1])

    @property
    def reference_deg(self) -> float | None:
        """The building's axes in the corrected frame (deg, modulo 90), once a wall was seen."""
        return float(self.drifting.state[2]) if self.drifting.has_axes else None

    def correct(self, odometry: np.ndarray, ranges: np.ndarray) -> np.ndarray:
        """The corrected odometry pose of one sweep.

        Args:
            odometry: the sweep's raw odometry pose (x mm, y mm, th deg).
            ranges: its sonar ranges (mm), one per transducer.

        Returns:
            The corrected pose (x mm, y mm, th deg) in the odometry frame: the first pose
            unchanged, every later step of the odometry rotated by the heading correction.
        """
        odometry = np.asarray(odometry, dtype=np.float64).reshape(3)
        ranges = np.asarray(ranges, dtype=np.float64).reshape(self.sensor.sonar_count)
        metres = self._advance(odometry)
        return self._settle(odometry, metres, self._add_echoes(odometry, ranges))

    def take_walls(
        self, odometry: np.ndarray, walls: list[tuple[float, float, float]]
    ) -> np.ndarray:
        """``correct`` with the sweep's wall directions given (``wall_directions`` of another
        compass fed the same recording) instead of traced from its ranges: the runs do not
        depend on the filters, so a recording's walls are traced once for every filter.

        Args:
            odometry: the sweep's raw odometry pose (x mm, y mm, th deg).
            walls: the ``(direction deg, length mm, travel mm)`` of the runs this sweep closed.
        """
        odometry = np.asarray(odometry, dtype=np.float64).reshape(3)
        metres = self._advance(odometry)
        return self._settle(odometry, metres, walls)

    def _advance(self, odometry: np.ndarray) -> float | None:
        """Move the filters, the travel and the corrected position on by the odometry's step
        since the last sweep; the metres travelled (None at the first sweep)."""
        if self._last is None:
            self._pose = odometry.copy()
            return None
        x, y, th = odometry.tolist()
        last_x, last_y, last_th = self._last.tolist()
        step_x, step_y = x - last_x, y - last_y
        metres = math.hypot(step_x, step_y) / 1000.0
        turned = math.radians(abs(_wrap180(th - last_th)))
        self.drifting.predict(metres, turned)
        self.exact.predict(metres, turned)
        self._travel += 1000.0 * metres
        a = math.radians(self.correction_deg)
        c, s = math.cos(a), math.sin(a)
        self._pose[0] += c * step_x - s * step_y
        self._pose[1] += s * step_x + c * step_y
        return metres

    def _settle(
        self, odometry: np.ndarray, metres: float | None, walls: list[tuple[float, float, float]]
    ) -> np.ndarray:
        """Take the sweep's walls, turn the applied correction towards the target and return
        the corrected pose (x mm, y mm, th deg)."""
        self._measure_all(walls)
        if metres is not None:
            # Mapping methods follow a correction that turns gradually (as drift does), not in
            # jumps: the applied correction moves towards the target at a bounded rate.
            change = self.target_deg - self._applied
            if self.config.max_slew_deg_per_m is not None:
                slew = self.config.max_slew_deg_per_m * metres
                change = min(max(change, -slew), slew)
            self._applied += change
        self._last = odometry
        self._pose[2] = _wrap180(odometry[2] + self.correction_deg)
        return self._pose.copy()

    def corrected(self, odometry: np.ndarray) -> np.ndarray:
        """The corrected pose (x mm, y mm, th deg) of an odometry pose after the last sweep,
        with the current correction and without taking a sweep (between two sweeps)."""
        odometry = np.asarray(odometry, dtype=np.float64).reshape(3)
        if self._last is None:
            return odometry.copy()
        step = odometry[:2] - self._last[:2]
        a = math.radians(self.correction_deg)
        c, s = math.cos(a), math.sin(a)
        return np.array(
            [
                self._pose[0] + c * step[0] - s * step[1],
                self._pose[1] + s * step[0] + c * step[1],
                _wrap180(odometry[2] + self.correction_deg),
            ]
        )

    # -- the filters ----------------------------------------------------------------------------

    def _measure_all(self, walls: list[tuple[float, float, float]]) -> None:
        """Take the walls of one sweep and remember them (``wall_directions``)."""
        self.wall_directions.append(walls)
        for wall in walls:
            self._measure(*wall)
        if self.decided is None and self.drifts:
            self.decided = (self._travel, float(self.drifting.state[0]))

    def _measure(self, direction: float, length: float, travel: float) -> None:
        """Take one wall direction (deg, odometry frame) measured around ``travel`` (mm)."""
        cfg = self.config
        back = (self._travel - travel) / 1000.0  # metres since the run's middle
        sigma = cfg.line_sigma_deg * cfg.min_length_mm / max(length, cfg.min_length_mm)
        while self._recent and self._recent[0].travel_mm < self._travel - cfg.window_mm:
            self._recent.popleft()
        if not self.drifting.has_axes:
            self.drifting.fix_axes(direction, back, sigma)
            self.exact.fix_axes(direction, back, sigma)
            run = WallRun(direction, length, travel, 0.0, True)
        else:
            self._recent.append(WallRun(direction, length, travel, math.nan, False))
            if len(self._recent) < cfg.min_runs or self._resultant() < cfg.min_resultant:
                run = self._recent.pop()
            else:
                innovation, spread = self.drifting.innovation(direction, back, sigma)
                exact, exact_spread = self.exact.innovation(direction, back, sigma)
                self.evidence_nats += self._log_likelihood(innovation, spread)
                self.evidence_nats -= self._log_likelihood(exact, exact_spread)
                accepted = self._take(self.drifting, innovation, spread, back)
                self._take(self.exact, exact, exact_spread, back)
                self._recent.pop()
                run = WallRun(direction, length, travel, innovation, accepted)
        self._recent.append(run)
        self.wall_runs.append(run)

    def _take(self, model: HeadingFilter, innovation: float, spread: float, back: float) -> bool:
        """Update ``model`` with an innovation inside the gate; whether it was."""
        cfg = self.config
        inside = innovation**2 <= min(cfg.gate_sigmas**2 * spread, cfg.max_innovation_deg**2)
        if inside:
            model.update(innovation, spread, back)
        return inside

    def _log_likelihood(self, innovation: float, spread: float) -> float:
        """Log-density (per deg) of an innovation: a Gaussian, or an outlier anywhere in
        +-45 deg with probability ``outlier_share``."""
        share = self.config.outlier_share
        gauss = math.exp(-0.5 * innovation**2 / spread) / math.sqrt(2.0 * math.pi * spread)
        return math.log((1.0 - share) * gauss + share / 90.0)

    def _resultant(self) -> float:
        """Resultant length of the recent runs' ``exp(4i alpha)``, weighted by their length,
        each direction corrected as the drifting filter now sees its time."""
        runs = list(self._recent)
        back = (self._travel - np.array([r.travel_mm for r in runs])) / 1000.0
        state = self.drifting.state
        directions = np.array([r.direction_deg for r in runs]) + state[0] - state[1] * back
        lengths = np.array([r.length_mm for r in runs])
        vectors = np.exp(4j * np.radians(directions))
        return float(abs((lengths * vectors).sum()) / lengths.sum())

    # -- echoes and runs ------------------------------------------------------------------------

    def _add_echoes(
        self, odometry: np.ndarray, ranges: np.ndarray
    ) -> list[tuple[float, float, float]]:
        """Extend each transducer's run with its echo, closing the runs that end; the walls of
        the runs closed."""
        cfg = self.config
        walls: list[tuple[float, float, float]] = []
        sonars = self.sensor.sonar_world_poses(odometry)[0]
        echo = (ranges >= self.sensor.min_range_mm) & (ranges < self._max_range)
        heading = float(odometry[2])
        for k, run in enumerate(self._runs):
            if not echo[k]:
                self._missing[k] += 1
                if self._missing[k] > cfg.max_missing:
                    self._close(k, walls)
                continue
            self._missing[k] = 0
            sx, sy, sth = sonars[k]
            a = math.radians(sth)
            point = (sx + ranges[k] * math.cos(a), sy + ranges[k] * math.sin(a))
            if run is not None:
                last = run.points[-1]
                if (
                    math.hypot(point[0] - last[0], point[1] - last[1]) <= cfg.max_gap_mm
                    and run.turn_with(heading) <= cfg.max_turn_deg
                    and (len(run.points) < 2 or run.residual_with(point) <= cfg.max_residual_mm)
                ):
                    run.add(point, heading, self._travel)
                    continue
                self._close(k, walls)
            self._runs[k] = _Run(point, heading, self._travel)
        return walls

    def _close(self, k: int, walls: list[tuple[float, float, float]]) -> None:
        """End transducer ``k``'s run and add it to ``walls`` if it is a wall."""
        run = self._runs[k]
        self._runs[k] = None
        if run is None or len(run.points) < self.config.min_points:
            return
        direction, _ = run.fit()
        length = run.length(direction)
        if length >= self.config.min_length_mm:
            walls.append((direction, length, 0.5 * (run.travel_first + run.travel_last)))


def correct_log(
    poses: np.ndarray,
    sonar: np.ndarray,
    sensor: SonarModel,
    config: RectilinearConfig | None = None,
) -> tuple[np.ndarray, WallCompass]:
    """Corrected odometry (n, 3) for a whole recording's odometry (n, 3) and sonar (n, k).

    With ``drift_hypotheses`` above 1 the recording is followed from each initial drift and the
    compass under which the walls are most likely is kept; with ``whole_log_decision`` a kept
    compass that decided the odometry drifts is run once more with the ``ramp`` to its
    decision. Where the walls within ``max_range_mm`` are sparse (fewer than
    ``min_walls_per_m``), all this is done again with the walls traced within
    ``sparse_range_mm``. Returns the corrected odometry and the compass that made it (its
    ``max_range_mm`` the range its walls were traced within).
    """
    config = RectilinearConfig() if config is None else config
    corrected, compass = _correct_log(poses, sonar, sensor, config)
    sparse = config.sparse_range_mm
    if sparse is not None and sparse > compass.max_range_mm:
        walls_per_m = len(compass.wall_runs) / max(compass.travel_mm / 1000.0, 1e-9)
        if walls_per_m < config.min_walls_per_m:
            longer = dataclasses.replace(
                config,
                max_range_mm=sparse,
                min_evidence_nats=config.sparse_min_evidence_nats,
                sparse_range_mm=None,
            )
            corrected, compass = _correct_log(poses, sonar, sensor, longer)
    return corrected, compass


def _correct_log(
    poses: np.ndarray, sonar: np.ndarray, sensor: SonarModel, config: RectilinearConfig
) -> tuple[np.ndarray, WallCompass]:
    """``correct_log`` with the walls traced within ``config``'s range alone."""
    hypotheses = config.drift_hypotheses
    sigma = config.drift_sigma_deg_per_m
    if hypotheses == 1:
        drifts, spread = np.zeros(1), sigma
    else:
        drifts = np.linspace(-1.5 * sigma, 1.5 * sigma, hypotheses)
        spread = float(drifts[1] - drifts[0])
    best: tuple[float, float, np.ndarray, WallCompass] | None = None
    walls: list[list[tuple[float, float, float]]] | None = None
    for start in drifts.tolist():
        compass = WallCompass(sensor, config, start, spread)
        corrected = _follow(poses, sonar, compass, walls)
        walls = compass.wall_directions
        prior = -0.5 * (start / sigma) ** 2 if sigma > 0 else 0.0
        score = compass.evidence_nats + prior
        if best is None or score > best[0]:
            best = (score, start, corrected, compass)
    assert best is not None
    _, drift, corrected, compass = best
    if config.whole_log_decision and compass.decided is not None:
        compass = WallCompass(sensor, config, drift, spread, ramp=compass.decided)
        corrected = _follow(poses, sonar, compass, walls)
    return corrected, compass


def _follow(
    poses: np.ndarray,
    sonar: np.ndarray,
    compass: WallCompass,
    walls: list[list[tuple[float, float, float]]] | None,
) -> np.ndarray:
    """The corrected odometry (n, 3) of ``compass`` fed a recording, tracing its walls from the
    sonar unless ``walls`` (per sweep, from a compass fed the same recording) gives them."""
    if walls is None:
        out = [compass.correct(p, r) for p, r in zip(poses, sonar, strict=True)]
    else:
        out = [compass.take_walls(p, w) for p, w in zip(poses, walls, strict=True)]
    return np.array(out).reshape(-1, 3)


@dataclass(frozen=True)
class AxisCompassConfig:
    """Parameters of ``AxisCompass``.

    Attributes:
        axes_deg: the building's wall directions in the map frame (deg, modulo 90); None
            learns them from the first wall traced, while the estimate's heading is still good.
        max_range_mm: echoes at or beyond this range are not used (mm).
        max_beam_off_deg: a beam within this of a wall normal (an axis) may meet a wall of
            that axis: its foot point is taken (deg; the cones are 30 deg wide, and the
            estimate's heading may be off by the rest).
        cone_half_deg: half the width of the transducers' cone (deg; the AmigoBot's and the
            Pioneer's are 30 deg wide). A wall whose normal lies farther than this off the
            beam echoes from the cone's edge nearest to the normal, at its distance over the
            cosine of the angle between them. Taken for the distance, that range turned the
            wall that a robot heading 20 deg towards it measured by up to 1.4 deg; in the
            office, from perfect odometry, it held the heading 4 deg off.
        max_step_mm: a foot point joins its transducer's run if it lies within this of the
            run's last point across the wall (mm) ...
        max_gap_mm: ... and along it (mm).
        max_missing: sweeps in a row without a foot point that end a transducer's run.
        min_points: fewest foot points of a run that counts as a wall.
        min_length_mm: shortest extent of such a run along the wall (mm).
        max_residual_mm: largest RMS distance of its points from their line (mm): range noise
            is 10 mm plus 1 % of the range.
        max_error_deg: largest standard error of its direction (deg).
        max_innovation_deg: a run farther than this off the axes is no wall of the building.
        initial_sigma_deg: the heading's standard deviation at the start (deg).
        walk_deg2_per_m: the heading's variance growth per metre travelled (deg^2).
        walk_deg2_per_rad: its variance growth per radian turned (deg^2).
    """

    axes_deg: float | None = None
    max_range_mm: float = 3000.0
    max_beam_off_deg: float = 40.0
    cone_half_deg: float = 15.0
    max_step_mm: float = 100.0
    max_gap_mm: float = 400.0
    max_missing: int = 6
    min_points: int = 8
    min_length_mm: float = 500.0
    max_residual_mm: float = 60.0
    max_error_deg: float = 2.5
    max_innovation_deg: float = 30.0
    initial_sigma_deg: float = 2.0
    walk_deg2_per_m: float = 0.5
    walk_deg2_per_rad: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.max_missing, int) and self.max_missing >= 0):
            raise ValueError(f"max_missing must be an integer >= 0, got {self.max_missing!r}")
        if not (isinstance(self.min_points, int) and self.min_points >= 3):
            raise ValueError(f"min_points must be an integer >= 3, got {self.min_points!r}")
        if self.axes_deg is not None and not math.isfinite(self.axes_deg):
            raise ValueError(f"axes_deg must be finite or None, got {self.axes_deg!r}")
        for name in (
            "max_range_mm",
            "max_step_mm",
            "max_gap_mm",
            "min_length_mm",
            "max_residual_mm",
            "max_error_deg",
            "initial_sigma_deg",
            "walk_deg2_per_m",
            "walk_deg2_per_rad",
        ):
            check_positive(getattr(self, name), name)
        if not (math.isfinite(self.cone_half_deg) and 0.0 <= self.cone_half_deg < 90.0):
            raise ValueError(f"cone_half_deg must be in [0, 90), got {self.cone_half_deg!r}")
        for name in ("max_beam_off_deg", "max_innovation_deg"):
            value = check_positive(getattr(self, name), name)
            if value >= 45.0:
                raise ValueError(f"{name} must be below 45 deg (the axes repeat), got {value}")


class _FootRun:
    """Consecutive foot points of one transducer on one axis: ``u`` along the wall, ``w``
    across it (mm), the axes taken at ``axes`` deg."""

    def __init__(self, axes: float, normal: int, u: float, w: float) -> None:
        self.axes = axes
        self.normal = normal
        self.u = [u]
        self.w = [w]
        self.missing = 0


class AxisCompass:
    """Holds a live pose estimate's heading to the axes of a building whose walls meet at
    right angles, from the walls the sonars see.

    A sonar reports the nearest echo in its cone, and a flat wall whose normal lies inside the
    cone echoes from the foot of the perpendicular: the range is the wall's distance, whatever
    the beam's angle within the cone. Where the normal lies ``a`` beyond the cone's edge
    (``cone_half_deg``), the edge's ray is the nearest and the range is the distance over
    ``cos(a)``. A beam pointing within ``max_beam_off_deg`` of one of the building's wall
    normals ``n`` therefore puts its *foot point* ``transducer + range * cos(a) * n`` on the
    wall. As the robot drives along a wall, a transducer's foot points, placed at the
    estimated poses, lie on a line parallel to the wall as the estimate has it: turned from the
    axis by the estimate's heading error, which the line's fitted direction measures. Turning on
    the spot moves no foot point, so it measures nothing (echoes placed on the beam's axis draw
    an arc there, which ``WallCompass`` must refuse by the turn). A scalar Kalman filter weighs
    each measurement (its standard error from the fit) against the heading's variance, which
    grows with the distance travelled and the angle turned.

    ``observe`` returns the heading correction to apply to the estimate (deg), turning it about
    the robot's position (``ContinuousLocalizer.turn``).

    Args:
        sensor: the sonar model (transducer poses, the shortest usable range).
        config: see ``AxisCompassConfig``.
    """

    def __init__(self, sensor: SonarModel, config: AxisCompassConfig | None = None) -> None:
        self.sensor = sensor
        self.config = AxisCompassConfig() if config is None else config
        self.axes_deg: float | None = self.config.axes_deg
        """The building's axes in the map frame (deg, in [-45, 45)), once known."""
        self.variance = self.config.initial_sigma_deg**2
        """The estimate's heading variance as the compass sees it (deg^2)."""
        self.measurements: list[tuple[float, float, float]] = []
        """Every wall taken: its direction off the axes (deg), the fit's standard error (deg)
        and the correction applied (deg)."""
        self._runs: list[_FootRun | None] = [None] * sensor.sonar_count
        self._last: np.ndarray | None = None

    def observe(self, pose: np.ndarray, ranges: np.ndarray) -> float:
        """Take one sweep (ranges in mm, one per transducer) at the estimated ``pose`` (x mm,
        y mm, th deg, map frame); the heading correction (deg) to apply now, 0 unless a wall
        was taken."""
        cfg = self.config
        pose = np.asarray(pose, dtype=np.float64).reshape(3)
        ranges = np.asarray(ranges, dtype=np.float64).reshape(self.sensor.sonar_count)
        if self._last is not None:
            metres = math.hypot(*(pose[:2] - self._last[:2])) / 1000.0
            radians = math.radians(abs(_wrap180(pose[2] - self._last[2])))
            self.variance += cfg.walk_deg2_per_m * metres + cfg.walk_deg2_per_rad * radians
        self._last = pose
        axes = 0.0 if self.axes_deg is None else self.axes_deg
        sonars = self.sensor.sonar_world_poses(pose)[0]
        usable = (ranges >= self.sensor.min_range_mm) & (ranges < cfg.max_range_mm)
        correction = 0.0
        for k, (sx, sy, sth) in enumerate(sonars):
            normal = round((sth - axes) / 90.0) % 4
            off = _wrap180(sth - axes - 90.0 * normal)
            run = self._runs[k]
            if not (usable[k] and abs(off) <= cfg.max_beam_off_deg):
                if run is not None:
                    run.missing += 1
                    if run.missing > cfg.max_missing:
                        correction += self._close(k)
                continue
            a = math.radians(axes + 90.0 * normal)
            nx, ny = math.cos(a), math.sin(a)
            # The wall's distance: the echo came from the cone's ray nearest to the normal.
            slant = math.radians(max(0.0, abs(off) - cfg.cone_half_deg))
            distance = ranges[k] * math.cos(slant)
            fx, fy = sx + distance * nx, sy + distance * ny
            u, w = -ny * fx + nx * fy, nx * fx + ny * fy
            if (
                run is not None
                and run.axes == axes
                and run.normal == normal
                and abs(w - run.w[-1]) <= cfg.max_step_mm
                and abs(u - run.u[-1]) <= cfg.max_gap_mm
            ):
                run.u.append(u)
                run.w.append(w)
                run.missing = 0
                continue
            correction += self._close(k)
            self._runs[k] = _FootRun(axes, normal, u, w)
        return correction

    def _close(self, k: int) -> float:
        """End transducer ``k``'s run; the heading correction (deg) if it was a wall."""
        cfg = self.config
        run = self._runs[k]
        self._runs[k] = None
        if run is None or len(run.u) < cfg.min_points:
            return 0.0
        u, w = np.array(run.u), np.array(run.w)
        if float(u.max() - u.min()) < cfg.min_length_mm:
            return 0.0
        du = u - u.mean()
        slope = float(du @ (w - w.mean()) / (du @ du))
        residual = math.sqrt(float(np.sum((w - w.mean() - slope * du) ** 2)) / (len(u) - 2))
        if residual > cfg.max_residual_mm:
            return 0.0
        error = math.degrees(residual / math.sqrt(float(du @ du)))
        if error > cfg.max_error_deg:
            return 0.0
        # u runs along the normal turned +90 deg, so a line turned +a has dw/du = -tan(a).
        direction = run.axes - math.degrees(math.atan(slope))
        if self.axes_deg is None:
            self.axes_deg = _wrap45(direction)
            self.measurements.append((0.0, error, 0.0))
            return 0.0
        direction = _wrap45(direction - self.axes_deg)
        if abs(direction) > cfg.max_innovation_deg:
            return 0.0
        gain = self.variance / (self.variance + error**2)
        self.variance *= 1.0 - gain
        self.measurements.append((direction, error, -gain * direction))
        return -gain * direction
