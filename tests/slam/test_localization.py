"""Continuous localization: the pose generator, registration, the overlap guard, search growth."""

from __future__ import annotations

import numpy as np
import pytest

from slam.grid import OccupancyGrid
from slam.localization import (
    ContinuousLocalizer,
    LocalizationConfig,
    apply_correction,
    candidate_poses,
    register,
)
from slam.log import Log
from slam.mapping import start_transform
from slam.sensor_model import SonarModel


def test_the_default_pose_generator_yields_the_thesis_63_poses() -> None:
    config = LocalizationConfig()
    poses = candidate_poses(config.search_cells, config.search_deg, config.step_deg)
    assert poses.shape == (63, 3)
    assert poses[0].tolist() == [0.0, 0.0, 0.0]
    assert len({tuple(p) for p in poses}) == 63
    assert set(poses[:, 2]) == {-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0}
    assert candidate_poses(0, 0, 1).tolist() == [[0.0, 0.0, 0.0]]
    assert candidate_poses(2, 6, 1).shape == (25 * 13, 3)


def test_the_search_grows_with_unregistered_distance() -> None:
    config = LocalizationConfig(grow_every_mm=1000.0, max_search_cells=3, max_search_deg=5.0)
    assert config.search_space(0.0) == (1, 3.0)
    assert config.search_space(999.0) == (1, 3.0)
    assert config.search_space(2500.0) == (3, 5.0)
    assert config.search_space(1e6) == (3, 5.0)
    assert LocalizationConfig(grow_every_mm=None).search_space(1e6) == (1, 3.0)


def _true_odometry(log: Log) -> np.ndarray:
    """The true trajectory in the odometry frame: perfect odometry."""
    x0, y0, th0 = start_transform(log)
    return apply_correction(log.true_poses - [x0, y0, 0.0], np.array([0.0, 0.0, -th0]), [0, 0])


def test_registration_recovers_known_shifts_and_rotations(room1_log: Log) -> None:
    sensor = SonarModel(room1_log.sonar_poses)
    truth, sonar = room1_log.true_poses, room1_log.sonar
    candidates = candidate_poses(2, 5.0, 1.0)
    rng = np.random.default_rng(0)
    before, after, improved = [], [], 0
    for _ in range(16):
        start = int(rng.integers(400, len(truth) - 300))
        long_term = OccupancyGrid()
        long_term.fuse(*sensor.evidence(truth[:start], sonar[:start]))
        # A short-term map of 180 in-range readings, misplaced by a known rigid motion.
        readings = np.cumsum(sensor.in_range(sonar[start:]).sum(axis=1))
        end = start + int(np.searchsorted(readings, 180)) + 1
        offset = candidates[rng.integers(1, len(candidates))] * [35.0, 35.0, 1.0]
        anchor = truth[start, :2]
        moved = apply_correction(truth[start:end], offset, anchor)
        short_term = OccupancyGrid()
        short_term.fuse(*sensor.evidence(moved, sonar[start:end]))
        best, overlap, scores = register(short_term, long_term, anchor, candidates, 40)
        assert best >= 0 and overlap >= 40
        restored = apply_correction(moved, candidates[best] * [35.0, 35.0, 1.0], anchor)
        before.append(np.hypot(*(moved[:, :2] - truth[start:end, :2]).T).max())
        after.append(np.hypot(*(restored[:, :2] - truth[start:end, :2]).T).max())
        improved += scores[best] < scores[0]
    before, after = np.array(before), np.array(after)
    # Mostly undone to within a cell and a half along the whole short-term map (a rotation is
    # observable only as well as the map's lever arm allows, so not always).
    assert np.mean(after < 1.5 * 35.0) >= 0.75
    assert np.median(after) <= 35.0
    assert np.median(after) < 0.5 * np.median(before)
    assert improved >= 14


def _wall_grid(cells_x: range, row: int, p: float) -> OccupancyGrid:
    grid = OccupancyGrid()
    xs = np.array(list(cells_x))
    grid.fuse_probability(xs, np.full(xs.size, row), np.full(xs.size, p))
    # Free space in front of the wall.
    for r in range(row - 6, row):
        grid.fuse_probability(xs, np.full(xs.size, r), np.full(xs.size, 0.2))
    return grid


def test_too_little_overlap_corrects_nothing() -> None:
    long_term = _wall_grid(range(0, 40), 20, 0.95)
    # The short-term map lies mostly beyond the long-term map's edge: the two share a corner.
    short_term = _wall_grid(range(38, 80), 21, 0.9)
    candidates = candidate_poses(1, 3.0, 1.0)
    anchor = np.array([50 * 35.0, 18 * 35.0])
    best, _, scores = register(short_term, long_term, anchor, candidates, min_overlap=40)
    assert best == -1 and np.isinf(scores).all()
    # The thesis's rule (summed difference, any overlap counts) moves the map anyway: the
    # candidates that push it off the known cells score best.
    thesis_best, thesis_overlap, _ = register(
        short_term, long_term, anchor, candidates, min_overlap=0, score="sum"
    )
    assert thesis_best > 0 and thesis_overlap < 40


def test_the_localizer_does_not_correct_without_overlap() -> None:
    sensor = SonarModel(np.array([[0.0, 0.0, 0.0]]))
    localizer = ContinuousLocalizer(sensor, LocalizationConfig(maturity=5))
    # Facing a wall 600 mm ahead, then driving far away to face a different wall.
    for x in range(5):
        localizer.add_sweep(np.array([x * 10.0, 0.0, 0.0]), np.array([600.0 - x * 10]))
    for x in range(5):
        localizer.add_sweep(np.array([20_000.0 + x * 10, 0.0, 90.0]), np.array([500.0]))
    assert len(localizer.registrations) == 2
    assert not localizer.registrations[1].accepted
    assert localizer.registrations[1].correction.tolist() == [0.0, 0.0, 0.0]
    assert localizer.estimate(np.array([1.0, 2.0, 3.0])).tolist() == [[1.0, 2.0, 3.0]]


def test_perfect_odometry_does_not_run_away(room1_log: Log) -> None:
    # Registration noise moves even a perfect estimate now and then (a cell or a degree, more
    # where the short-term map sees little); the error must stay bounded.
    log = room1_log
    localizer = ContinuousLocalizer(SonarModel(log.sonar_poses), LocalizationConfig())
    for pose, ranges in zip(_true_odometry(log), log.sonar, strict=True):
        localizer.add_sweep(pose, ranges)
    localizer.flush()
    start = np.array(start_transform(log))
    estimate = apply_correction(np.array(localizer.fused_poses), start, np.zeros(2))
    error = np.hypot(*(estimate[:, :2] - log.true_poses[:, :2]).T)
    assert np.sqrt(np.mean(error**2)) < 250.0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"maturity": 0}, "maturity"),
        ({"search_cells": -1}, "search_cells"),
        ({"search_deg": -1.0}, "search_deg"),
        ({"step_deg": 0.0}, "step_deg"),
        ({"score": "median"}, "score"),
        ({"grow_every_mm": 0.0}, "grow_every_mm"),
        ({"min_overlap": -3}, "min_overlap"),
    ],
)
def test_bad_parameters_raise_naming_them(kwargs, name) -> None:
    with pytest.raises(ValueError, match=name):
        LocalizationConfig(**kwargs)
