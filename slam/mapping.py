"""Mapping a whole recording, with or without continuous localization, and scoring the result.

The map frame is the world frame when the log says where odometry started (``start_pose``, or the
first true pose): the start pose is known, so trajectories are compared with the truth without any
re-alignment. Without that, the map frame is the odometry frame.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from amigo_env.recording import Log
from slam.grid import MAX_CELLS, MapTooLargeError, OccupancyGrid
from slam.localization import ContinuousLocalizer, LocalizationConfig, Registration
from slam.particle_filter import ParticleFilter, ParticleFilterConfig
from slam.pose_graph import PoseGraph, PoseGraphConfig
from slam.rectilinear import DEFAULT_RECTILINEAR, RectilinearConfig, correct_log
from slam.sensor_model import SonarModel

OCCUPIED_THRESHOLD = 0.7
"""Cells at least this likely occupied count as occupied (the thesis's final map, Appendix C)."""
FREE_THRESHOLD = 0.3
"""Cells at most this likely occupied count as free."""
RATIO_FLOOR_MM = 1.0
"""``ate_ratio`` is None (null in metrics.json) when odometry's ATE is below this (mm): with
perfect odometry the ratio would divide by rounding error."""
MAP_TOLERANCE_CELLS = 2
"""An occupied cell this close (cells) to a true wall is correct: sonar places echoes within about
a cell of the surface, and wall cells of the true map are where a wall passes through a cell."""


@dataclass
class MappingResult:
    """A mapped recording.

    Attributes:
        grid: the long-term map.
        poses: (n, 3) estimated poses in the map frame, each the pose its sweep was fused at.
        odometry: (n, 3) odometry in the map frame (start pose applied, nothing corrected).
        true_poses: (n, 3) true poses in the map frame, or None.
        times: (n,) record times (s).
        registrations: one per short-term map.
        seconds: wall time of the mapping (s).
        metrics: see ``trajectory_metrics`` and ``map_metrics``.
    """

    grid: OccupancyGrid
    poses: np.ndarray
    odometry: np.ndarray
    true_poses: np.ndarray | None
    times: np.ndarray
    registrations: list[Registration]
    seconds: float
    metrics: dict[str, Any] = field(default_factory=dict)

    def position_errors(self, poses: np.ndarray | None = None) -> np.ndarray:
        """Per-sweep position error (mm) of ``poses`` (default the estimate) against the truth."""
        if self.true_poses is None:
            raise ValueError("the recording has no true poses")
        poses = self.poses if poses is None else poses
        return np.hypot(*(poses[:, :2] - self.true_poses[:, :2]).T)


def start_transform(log: Log) -> tuple[float, float, float] | None:
    """Where odometry's origin lies in the world (mm, mm, deg), if the log says or implies it."""
    start = log.start_pose
    if start is not None:
        return (start.x, start.y, start.th)
    if log.true_poses is not None and len(log) and np.isfinite(log.true_poses[0]).all():
        # At the first record odometry and truth describe the same pose: origin o with
        # o.compose(odometry) == truth.
        truth, odom = log.true_poses[0], log.poses[0]
        th = truth[2] - odom[2]
        c, s = math.cos(math.radians(th)), math.sin(math.radians(th))
        return (
            float(truth[0] - (c * odom[0] - s * odom[1])),
            float(truth[1] - (s * odom[0] + c * odom[1])),
            float(th),
        )
    return None


def trajectory_metrics(
    estimate: np.ndarray, truth: np.ndarray, prefix: str = ""
) -> dict[str, float]:
    """ATE (RMSE of position error, no re-alignment), final position error, heading RMSE.

    Rows where the truth is NaN are skipped.
    """
    ok = np.isfinite(truth).all(axis=1)
    if not ok.any():
        return {}
    est, ref = estimate[ok], truth[ok]
    err = np.hypot(*(est[:, :2] - ref[:, :2]).T)
    dth = (est[:, 2] - ref[:, 2] + 180.0) % 360.0 - 180.0
    return {
        f"{prefix}ate_rmse_mm": float(np.sqrt(np.mean(err**2))),
        f"{prefix}final_error_mm": float(err[-1]),
        f"{prefix}heading_rmse_deg": float(np.sqrt(np.mean(dth**2))),
    }


RPE_SEGMENT_MM = 2000.0
"""Path length of the segments the relative pose error is measured over (mm): longer than the
step between two scans of the sparsest real log, short enough for a room."""


def _relative(poses: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Pose ``j`` in the frame of pose ``i`` (rows; mm, mm, deg)."""
    a = np.radians(poses[i, 2])
    dx, dy = (poses[j, :2] - poses[i, :2]).T
    c, s = np.cos(a), np.sin(a)
    dth = (poses[j, 2] - poses[i, 2] + 180.0) % 360.0 - 180.0
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, dth])


def relative_pose_error(
    estimate: np.ndarray, truth: np.ndarray, prefix: str = "", segment_mm: float = RPE_SEGMENT_MM
) -> dict[str, float]:
    """Relative pose error per metre travelled, so that sparse and dense logs compare.

    From every sweep ``i``, the segment ends at the first sweep ``j`` at least ``segment_mm``
    further along the true path; the error is the difference of the estimated and the true motion
    from ``i`` to ``j`` (in ``i``'s frame), divided by the segment's true path length.

    Returns:
        ``rpe_translation_mm_per_m`` and ``rpe_rotation_deg_per_m`` (means over the segments),
        nothing when the path is shorter than one segment or the truth has gaps.
    """
    if len(truth) < 2 or not np.isfinite(truth).all():
        return {}
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(truth[:, :2], axis=0).T))])
    i = np.arange(len(truth))
    j = np.searchsorted(travelled, travelled + segment_mm)
    ok = j < len(truth)
    if not ok.any():
        return {}
    i, j = i[ok], j[ok]
    metres = (travelled[j] - travelled[i]) / 1000.0
    true_motion, est_motion = _relative(truth, i, j), _relative(estimate, i, j)
    # Both motions are in the frame of the segment's first pose.
    err = np.hypot(*(est_motion[:, :2] - true_motion[:, :2]).T)
    dth = np.abs((est_motion[:, 2] - true_motion[:, 2] + 180.0) % 360.0 - 180.0)
    return {
        f"{prefix}rpe_translation_mm_per_m": float(np.mean(err / metres)),
        f"{prefix}rpe_rotation_deg_per_m": float(np.mean(dth / metres)),
    }


def _dilate(mask: np.ndarray, cells: int) -> np.ndarray:
    """Binary dilation by ``cells`` in city-block distance (numpy shifts; no scipy)."""
    out = mask.copy()
    for _ in range(cells):
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        out = grown
    return out


def reachable(walls: np.ndarray, row: int, col: int) -> np.ndarray:
    """Cells 4-connected to ``(row, col)`` without crossing a wall cell."""
    seen = np.zeros_like(walls)
    if not (0 <= row < walls.shape[0] and 0 <= col < walls.shape[1]) or walls[row, col]:
        return seen
    seen[row, col] = True
    free = ~walls
    while True:
        grown = _dilate(seen, 1) & free
        if np.array_equal(grown, seen):
            return seen
        seen = grown


def map_metrics(
    grid: OccupancyGrid, walls: np.ndarray, start_xy: tuple[float, float]
) -> dict[str, float]:
    """Agreement of the map with the true one.

    Args:
        grid: the map.
        walls: the true wall cells on the grid's window (rows = y upward), same shape.
        start_xy: a free point (mm) from which the true free space is flood-filled.

    Returns:
        ``map_score`` (share of known cells labelled right: occupied within
        ``MAP_TOLERANCE_CELLS`` (city-block) of a wall, or free in the free space reachable
        from the start),
        ``map_occupied_precision``, ``map_free_precision``, ``map_known_cells``.
    """
    p = grid.probabilities()
    occupied = p >= OCCUPIED_THRESHOLD
    free = p <= FREE_THRESHOLD
    near_wall = _dilate(walls, MAP_TOLERANCE_CELLS)
    ix, iy = grid.cell_of(start_xy[0], start_xy[1])
    open_space = reachable(walls, int(iy) - grid.iy0, int(ix) - grid.ix0)
    good_occ = int(np.count_nonzero(occupied & near_wall))
    good_free = int(np.count_nonzero(free & open_space))
    n_occ, n_free = int(np.count_nonzero(occupied)), int(np.count_nonzero(free))
    return {
        "map_score": (good_occ + good_free) / max(n_occ + n_free, 1),
        "map_occupied_precision": good_occ / max(n_occ, 1),
        "map_free_precision": good_free / max(n_free, 1),
        "map_known_cells": int(np.count_nonzero(grid.known())),
    }


class TrueMap(Protocol):
    """The true walls of a world (the simulator's ``Geometry`` is one): the caller loads
    it, so that the mapping maths imports no simulator."""

    def rasterize(
        self, cell_mm: float, bounds: tuple[float, float, float, float] | None = None
    ) -> np.ndarray:
        """Boolean image of the walls (rows = y upward) over ``bounds`` (mm)."""
        ...


def true_walls(truth: TrueMap, grid: OccupancyGrid) -> np.ndarray:
    """The true walls rasterized onto the grid's window."""
    rows, cols = grid.shape
    return truth.rasterize(grid.cell_mm, grid.extent_mm)[:rows, :cols]


def check_extent(poses: np.ndarray, sensor: SonarModel, source: str = "the log") -> None:
    """Refuse, before any mapping, odometry (n, 3) whose map would not fit a grid.

    The map covers the poses plus the sonar's in-range distance around them; if that box holds
    more than ``MAX_CELLS`` cells (or a pose is not finite), the error names the record (and the
    line of a recording, one record a line after the header) farthest from the first pose.

    Raises:
        MapTooLargeError: naming ``source``, the record and its pose.
    """
    if not len(poses):
        return
    reach = 2.0 * (sensor.in_range_mm + sensor.cell_mm)
    with np.errstate(over="ignore", invalid="ignore"):
        span = np.ptp(poses[:, :2], axis=0) + reach
        cells = float(np.prod(np.ceil(span / sensor.cell_mm)))
        far = np.hypot(*(poses[:, :2] - poses[0, :2]).T)
    if np.isfinite(poses).all() and cells <= MAX_CELLS:
        return
    k = int(np.argmax(np.where(np.isfinite(far), far, np.inf)))
    x, y = poses[k, :2]
    raise MapTooLargeError(
        f"{source}: record {k + 1} (line {k + 2}) puts the robot at x {x:.6g} mm, y {y:.6g} mm, "
        f"{far[k] / 1000.0:.6g} m from the first pose: the map would need {cells:.3g} cells of "
        f"{sensor.cell_mm:g} mm, more than the {MAX_CELLS:,} a map may hold"
    )


def map_log(
    log: Log,
    *,
    config: LocalizationConfig | ParticleFilterConfig | PoseGraphConfig | None = None,
    sensor: SonarModel | None = None,
    cell_mm: float = 35.0,
    progress: Callable[[int], None] | None = None,
    truth_map: TrueMap | None = None,
    source: str = "the log",
    rectilinear: RectilinearConfig | Literal["default"] | None = "default",
) -> MappingResult:
    """Map a recording and compute its metrics.

    Args:
        log: the recording.
        config: the method and its parameters: a ``LocalizationConfig`` for continuous
            localization (``LocalizationConfig(enabled=False)`` maps with odometry alone), a
            ``ParticleFilterConfig`` for the particle filter, a ``PoseGraphConfig`` for the pose
            graph. Default: the default method, continuous localization with the thesis's
            parameters and this project's improvements (``slam.offline.DEFAULT_METHOD``), after
            the rectilinear heading prior (``slam.rectilinear.DEFAULT_RECTILINEAR``).
        sensor: the sonar model; default the thesis's, for the log's sonar poses and ``cell_mm``.
        cell_mm: grid cell size (mm) when ``sensor`` is not given.
        progress: called with the number of sweeps done, now and then.
        truth_map: the world's true walls, to score the map against (see ``map_metrics``).
        source: the log's name for error messages (its path).
        rectilinear: when given, the odometry's heading is first corrected from the walls the
            sonars trace (``slam.rectilinear.WallCompass``) and the method maps from that; the
            ``odometry_`` metrics stay those of the raw odometry. ``"default"``: with the
            default ``config``, the prior with its defaults (``DEFAULT_RECTILINEAR``); with a
            given ``config``, none.

    Raises:
        MapTooLargeError: odometry spans more than a grid may hold (see ``check_extent``).
        ValueError: a sensor model for another sonar count.

    Returns:
        The map, trajectories and ``metrics``: ``ate_rmse_mm``, ``final_error_mm``,
        ``heading_rmse_deg``, ``rpe_translation_mm_per_m``, ``rpe_rotation_deg_per_m`` (see
        ``relative_pose_error``), the same with an ``odometry_`` prefix, ``ate_ratio`` (estimate's
        ATE / odometry's; None when odometry's ATE is under ``RATIO_FLOOR_MM``) where the truth
        is known; ``map_*`` with a ``truth_map``;
        ``seconds``, ``sweeps``, ``readings_per_sweep`` (in-range readings the sensor model
        uses), ``registrations``, ``accepted_registrations`` (for the particle
        filter: multiscans and multiscans matched; for the pose graph: matches tried and
        matches kept), ``resamplings`` for the particle filter, ``graph_nodes`` and
        ``heading_drift_deg_per_m`` (the estimated calibration) for the pose graph;
        ``wall_runs`` and ``wall_runs_accepted`` (wall directions the heading prior saw and
        took) and ``wall_range_mm`` (the range of the echoes it traced them from:
        ``RectilinearConfig.sparse_range_mm`` where the walls are sparse) with ``rectilinear``.
    """
    if rectilinear == "default":
        rectilinear = RectilinearConfig() if config is None and DEFAULT_RECTILINEAR else None
    config = LocalizationConfig() if config is None else config
    sensor = SonarModel(log.sonar_poses, cell_mm=cell_mm) if sensor is None else sensor
    if sensor.sonar_count != log.sonar.shape[1]:
        raise ValueError(
            f"the sensor model has {sensor.sonar_count} sonars, the log {log.sonar.shape[1]}"
        )
    start = start_transform(log) or (0.0, 0.0, 0.0)
    odometry = ContinuousLocalizer(sensor, initial_correction=start).estimate(log.poses)
    check_extent(odometry, sensor, source)
    started = time.perf_counter()
    feed = log
    counts_rectilinear: dict[str, Any] = {}
    if rectilinear is not None:
        corrected, compass = correct_log(log.poses, log.sonar, sensor, rectilinear)
        feed = dataclasses.replace(log, poses=corrected)
        counts_rectilinear = {
            "wall_runs": len(compass.wall_runs),
            "wall_runs_accepted": sum(run.accepted for run in compass.wall_runs),
            "wall_range_mm": compass.max_range_mm,
        }
    if isinstance(config, ParticleFilterConfig):
        result, counts = _run_particle_filter(feed, config, sensor, start, odometry, progress)
    elif isinstance(config, PoseGraphConfig):
        result, counts = _run_pose_graph(feed, config, sensor, start, odometry, progress)
    else:
        result, counts = _run_localizer(feed, config, sensor, start, odometry, progress)
    counts |= counts_rectilinear
    seconds = result.seconds = time.perf_counter() - started
    if progress is not None:
        progress(len(log))
    poses = result.poses
    metrics: dict[str, Any] = {}
    if log.true_poses is not None:
        metrics |= trajectory_metrics(poses, log.true_poses)
        metrics |= trajectory_metrics(odometry, log.true_poses, "odometry_")
        metrics |= relative_pose_error(poses, log.true_poses)
        metrics |= relative_pose_error(odometry, log.true_poses, "odometry_")
        odometry_ate = metrics.get("odometry_ate_rmse_mm")
        if odometry_ate is not None:
            # Against an odometry ATE under RATIO_FLOOR_MM the ratio measures nothing but noise.
            metrics["ate_ratio"] = (
                metrics["ate_rmse_mm"] / odometry_ate if odometry_ate >= RATIO_FLOOR_MM else None
            )
    if truth_map is not None and len(log):
        metrics |= map_metrics(result.grid, true_walls(truth_map, result.grid), start[:2])
    readings = int(np.count_nonzero(sensor.in_range(log.sonar)))
    metrics |= {
        "seconds": seconds,
        "sweeps": len(log),
        "readings_per_sweep": readings / max(len(log), 1),
    } | counts
    result.metrics = metrics
    return result


class SweepMapper(Protocol):
    """A mapping method fed one sweep at a time."""

    def add_sweep(self, odometry: np.ndarray, ranges: np.ndarray, /) -> object: ...


def _feed(mapper: SweepMapper, log: Log, progress: Callable[[int], None] | None) -> None:
    """Feed every sweep of ``log`` to ``mapper``, reporting progress every 256 sweeps."""
    for i in range(len(log)):
        mapper.add_sweep(log.poses[i], log.sonar[i])
        if progress is not None and i % 256 == 255:
            progress(i + 1)


def _result(
    log: Log,
    odometry: np.ndarray,
    grid: OccupancyGrid,
    poses: Sequence[np.ndarray] | np.ndarray,
    registrations: list[Registration] | None = None,
) -> MappingResult:
    """A mapped log's result from a method's map and per-sweep poses (x mm, y mm, th deg);
    ``seconds`` is filled in by ``map_log``."""
    return MappingResult(
        grid=grid,
        poses=np.array(poses).reshape(-1, 3),
        odometry=odometry,
        true_poses=log.true_poses,
        times=log.times,
        registrations=[] if registrations is None else registrations,
        seconds=0.0,
    )


def _run_localizer(
    log: Log,
    config: LocalizationConfig,
    sensor: SonarModel,
    start: tuple[float, float, float],
    odometry: np.ndarray,
    progress: Callable[[int], None] | None,
) -> tuple[MappingResult, dict[str, int]]:
    """Continuous localization over the whole log."""
    localizer = ContinuousLocalizer(sensor, config, initial_correction=start)
    _feed(localizer, log, progress)
    localizer.flush()
    result = _result(
        log, odometry, localizer.long_term, localizer.fused_poses, localizer.registrations
    )
    counts = {
        "registrations": len(localizer.registrations),
        "accepted_registrations": sum(r.accepted for r in localizer.registrations),
    }
    return result, counts


PARTICLE_MAP_MARGIN_MM = 2000.0
"""How far beyond odometry's path (and the sonar's reach) the particles' grids reach from the
start (mm)."""


def _run_particle_filter(
    log: Log,
    config: ParticleFilterConfig,
    sensor: SonarModel,
    start: tuple[float, float, float],
    odometry: np.ndarray,
    progress: Callable[[int], None] | None,
) -> tuple[MappingResult, dict[str, int]]:
    """The particle filter over the whole log."""
    # The particles' grids cover odometry's path, the sonar's reach and a margin for the
    # corrections from the start, so that sixteen grids are not copied at every growth.
    margin = sensor.in_range_mm + PARTICLE_MAP_MARGIN_MM
    # The path the filter is fed (the raw odometry, or the rectilinear one).
    path = ContinuousLocalizer(sensor, initial_correction=start).estimate(log.poses)
    low, high = path[:, :2].min(axis=0) - margin, path[:, :2].max(axis=0) + margin
    extent = (float(low[0]), float(low[1]), float(high[0]), float(high[1]))
    pf = ParticleFilter(sensor, config, initial_correction=start, extent_mm=extent)
    _feed(pf, log, progress)
    pf.finish()
    result = _result(log, odometry, pf.long_term, pf.fused_poses)
    counts = {
        "registrations": pf.multiscans,
        "accepted_registrations": pf.matched,
        "resamplings": pf.resamplings,
    }
    return result, counts


def _run_pose_graph(
    log: Log,
    config: PoseGraphConfig,
    sensor: SonarModel,
    start: tuple[float, float, float],
    odometry: np.ndarray,
    progress: Callable[[int], None] | None,
) -> tuple[MappingResult, dict[str, Any]]:
    """The pose graph over the whole log."""
    graph = PoseGraph(sensor, config, initial_correction=start)
    _feed(graph, log, progress)
    graph.finish()
    result = _result(log, odometry, graph.long_term, graph.sweep_poses())
    counts = {
        "registrations": graph.attempts,
        "accepted_registrations": sum(m.active for m in graph.matches),
        "graph_nodes": len(graph.nodes),
        "heading_drift_deg_per_m": math.degrees(graph.calibration[0]) * 1000.0,
        "turn_scale_error": float(graph.calibration[1]),
    }
    return result, counts
