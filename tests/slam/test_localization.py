"""Continuous localization: the pose generator, registration, the overlap guard, search growth."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from amigo_env.recording import Log, read_log
from slam.grid import OccupancyGrid
from slam.localization import (
    ContinuousLocalizer,
    LocalizationConfig,
    Registration,
    apply_correction,
    candidate_poses,
    echo_evidence,
    echo_misses,
    keep_overlap,
    register,
    soft_correction,
)
from slam.mapping import map_log, start_transform
from slam.record import record_sim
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


def test_the_odometry_model_bounds_the_search() -> None:
    config = LocalizationConfig(odometry_deg_per_m=1.0, odometry_mm_per_m=35.0)
    assert config.search_space(0.0) == (0, 0.0)
    assert config.search_space(2000.0) == (2, 2.0)
    assert config.search_space(1e6) == LocalizationConfig().search_space(1e6)
    assert config.search_space(2000.0, cell_mm=50.0) == (1, 2.0)
    turning = LocalizationConfig(odometry_deg_per_m=1.0, odometry_deg_per_turn=2.0)
    assert turning.search_space(3000.0) == (3, 3.0)
    assert turning.search_space(3000.0, turned_deg=360.0) == (3, 5.0)
    # Once corrected, a registration's own error joins the odometry's.
    assert config.search_space(0.0, corrected=True) == (1, 3.0)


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
        best, overlap, scores, _ = register(short_term, long_term, anchor, candidates, 40)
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
    best, _, scores, _ = register(short_term, long_term, anchor, candidates, min_overlap=40)
    assert best == -1 and np.isinf(scores).all()
    # The thesis's rule (summed difference, any overlap counts) moves the map anyway: the
    # candidates that push it off the known cells score best.
    thesis_best, thesis_overlap, _, _ = register(
        short_term, long_term, anchor, candidates, min_overlap=0, score="sum"
    )
    assert thesis_best > 0 and thesis_overlap < 40


def test_the_localizer_does_not_correct_without_overlap() -> None:
    sensor = SonarModel(np.array([[0.0, 0.0, 0.0]]))
    config = LocalizationConfig(maturity=5, min_readings=1, reference_delay=0)
    localizer = ContinuousLocalizer(sensor, config)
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
    # where the short-term map sees little); the error must stay small (about 40 mm here).
    log = room1_log
    localizer = ContinuousLocalizer(SonarModel(log.sonar_poses), LocalizationConfig())
    for pose, ranges in zip(_true_odometry(log), log.sonar, strict=True):
        localizer.add_sweep(pose, ranges)
    localizer.flush()
    start = np.array(start_transform(log))
    estimate = apply_correction(np.array(localizer.fused_poses), start, np.zeros(2))
    error = np.hypot(*(estimate[:, :2] - log.true_poses[:, :2]).T)
    assert np.sqrt(np.mean(error**2)) < 100.0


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
        ({"min_readings": -1}, "min_readings"),
        ({"max_gap_sweeps": 0}, "max_gap_sweeps"),
        ({"reference_delay": -1}, "reference_delay"),
        ({"temperature": -0.1}, "temperature"),
        ({"drift_prior_mm": 0.0}, "drift_prior_mm"),
    ],
)
def test_bad_parameters_raise_naming_them(kwargs, name) -> None:
    with pytest.raises(ValueError, match=name):
        LocalizationConfig(**kwargs)


def test_soft_correction_weights_candidates_by_score() -> None:
    candidates = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 2.0]])
    scores = np.array([0.20, 0.10, np.inf])
    # Temperature 0: the best candidate; the excluded (inf) one never counts.
    assert soft_correction(candidates, scores, 0.0).tolist() == [1.0, 0.0, 0.0]
    # Equal scores share the vote equally.
    tie = soft_correction(candidates, np.array([0.1, 0.1, np.inf]), 0.01)
    np.testing.assert_allclose(tie, [0.5, 0.0, 0.0])
    # A clear winner (10 temperatures better) takes nearly all of it.
    clear = soft_correction(candidates, scores, 0.01)
    np.testing.assert_allclose(clear, [1.0, 0.0, 0.0], atol=1e-4)
    assert 0.5 < soft_correction(candidates, scores, 0.1)[0] < 1.0


def test_a_weak_match_in_an_open_area_barely_moves_the_pose() -> None:
    # Open floor: the long-term map is free everywhere but for a few scattered specks; the
    # short-term map sees free floor with specks of its own. No candidate fits clearly better,
    # so the best one is an accident of noise; the weighted correction stays near zero.
    rng = np.random.default_rng(3)
    candidates = candidate_poses(1, 3.0, 1.0)
    anchor = np.array([30 * 35.0, 30 * 35.0])
    hard, soft = [], []
    for _ in range(8):
        long_term, short_term = OccupancyGrid(), OccupancyGrid()
        for grid, area in ((long_term, 60), (short_term, 30)):
            ix, iy = np.meshgrid(np.arange(15, 15 + area), np.arange(15, 15 + area))
            grid.fuse_probability(ix, iy, np.full(ix.shape, 0.2))
            specks = rng.integers(15, 15 + area, size=(2, area // 3))
            grid.fuse_probability(specks[0], specks[1], np.full(specks.shape[1], 0.95))
        best, _, scores, _ = register(short_term, long_term, anchor, candidates, 40)
        assert best >= 0
        hard.append(np.abs(candidates[best]).sum())
        soft.append(np.abs(soft_correction(candidates, scores, 0.01)).sum())
    assert max(hard) >= 1.0  # the best candidate alone would move the pose
    assert np.median(soft) < 0.5 * np.median(hard)


def _wall_sweeps(localizer: ContinuousLocalizer, n: int, x0: float = 0.0) -> None:
    """``n`` sweeps facing a wall 600 mm ahead, creeping forward 10 mm a sweep."""
    for i in range(n):
        localizer.add_sweep(np.array([x0 + i * 10.0, 0.0, 0.0]), np.array([600.0 - i * 10.0]))


def test_registration_ignores_the_newest_short_term_maps() -> None:
    sensor = SonarModel(np.array([[0.0, 0.0, 0.0]]))
    for delay, registered in ((0, True), (1, False)):
        config = LocalizationConfig(maturity=5, min_readings=1, reference_delay=delay)
        localizer = ContinuousLocalizer(sensor, config)
        _wall_sweeps(localizer, 10)
        # The second short-term map overlaps only the first, which a delay of 1 leaves out.
        assert len(localizer.registrations) == 2
        assert (localizer.registrations[1].overlap > 0) is registered
        # Either way the long-term map holds both.
        assert localizer.long_term.known_count() > 0


def test_a_gap_without_echoes_closes_the_short_term_map() -> None:
    sensor = SonarModel(np.array([[0.0, 0.0, 0.0]]))
    config = LocalizationConfig(maturity=1000, max_gap_sweeps=3, min_readings=4)
    localizer = ContinuousLocalizer(sensor, config)
    _wall_sweeps(localizer, 5)
    nothing = np.array([5000.0])  # out of range
    assert localizer.add_sweep(np.array([50.0, 0.0, 0.0]), nothing) is None
    assert localizer.add_sweep(np.array([60.0, 0.0, 0.0]), nothing) is None
    closed = localizer.add_sweep(np.array([70.0, 0.0, 0.0]), nothing)
    assert closed is not None and closed.readings == 5 and localizer.pending_sweeps == 0
    # Too few readings to register: fused as it is.
    _wall_sweeps(localizer, 2, x0=80.0)
    for x in (100.0, 110.0, 120.0):
        closed = localizer.add_sweep(np.array([x, 0.0, 0.0]), nothing)
    assert closed is not None and closed.readings == 2 and closed.candidates == 0
    assert not closed.accepted


def test_the_systematic_heading_drift_is_learned(room1_log: Log) -> None:
    # The recording's odometry curves at a steady rate (wheel mismatch); after mapping, the
    # learned rate turns the estimate the same way the truth turns away from odometry.
    log = room1_log
    odometry = ContinuousLocalizer(SonarModel(log.sonar_poses)).estimate(log.poses)
    distance = np.hypot(*np.diff(odometry[:, :2], axis=0).T).sum()
    true_turn = np.unwrap(np.radians(log.true_poses[:, 2] - log.poses[:, 2]))
    true_rate = math.degrees(true_turn[-1] - true_turn[0]) / distance
    localizer = ContinuousLocalizer(SonarModel(log.sonar_poses), LocalizationConfig())
    for pose, ranges in zip(log.poses, log.sonar, strict=True):
        localizer.add_sweep(pose, ranges)
    assert np.sign(localizer.drift_deg_per_mm) == np.sign(true_rate)
    assert 0.5 < localizer.drift_deg_per_mm / true_rate < 2.0


def test_a_candidate_may_not_win_by_leaving_the_known_map() -> None:
    # Both maps know the same 40 x 20 cells, all free in the long-term map; the short-term map
    # wrongly marks its first 6 columns occupied. Shifting it 6 cells left moves those columns
    # off the known map: a perfect score over a smaller overlap, and no better alignment.
    long_term, short_term = OccupancyGrid(), OccupancyGrid()
    iy, ix = np.mgrid[0:20, 0:40]
    long_term.fuse(ix, iy, np.full(ix.shape, -3.0))
    short_term.fuse(ix, iy, np.where(ix < 6, 3.0, -3.0))
    candidates = candidate_poses(8, 0.0, 1.0)
    best, _, scores, overlaps = register(short_term, long_term, np.zeros(2), candidates, 40)
    assert candidates[best].tolist() == [-6.0, 0.0, 0.0] and scores[best] == 0.0
    kept = keep_overlap(scores, overlaps, 0.9)
    assert np.isfinite(kept[0]) and kept[0] == scores[0]
    assert (overlaps[np.isfinite(kept)] >= 0.9 * overlaps[0]).all()
    assert abs(candidates[int(np.argmin(kept))][0]) <= 4
    assert keep_overlap(scores, overlaps, 0.0) is scores


def test_told_the_odometry_is_exact_nothing_is_corrected(room1_log: Log) -> None:
    log = room1_log
    exact = LocalizationConfig(odometry_deg_per_m=0.0, odometry_mm_per_m=0.0)
    localizer = ContinuousLocalizer(SonarModel(log.sonar_poses), exact)
    odometry = _true_odometry(log)
    for pose, ranges in zip(odometry, log.sonar, strict=True):
        localizer.add_sweep(pose, ranges)
    localizer.flush()
    assert sum(r.accepted for r in localizer.registrations) > 0  # zero corrections, accepted
    np.testing.assert_allclose(np.array(localizer.fused_poses), odometry, atol=1e-6)


def test_a_short_term_map_mostly_over_new_ground_is_not_corrected(room1_log: Log) -> None:
    """From perfect odometry, short-term maps that meet the known map only at its edge are fused
    as they are; told to register them anyway (and with no echo check), the localizer moves some
    of them."""
    odometry = _true_odometry(room1_log)

    def registrations(share: float) -> list[Registration]:
        config = LocalizationConfig(min_known_share=share, max_echo_contradiction=None)
        localizer = ContinuousLocalizer(SonarModel(room1_log.sonar_poses), config)
        for pose, ranges in zip(odometry, room1_log.sonar, strict=True):
            localizer.add_sweep(pose, ranges)
        return localizer.registrations

    guarded = registrations(0.25)
    edge = [i for i, r in enumerate(guarded) if r.overlap and 0 < r.known_share < 0.25]
    assert edge, "no short-term map met the known map at its edge"
    assert all(not guarded[i].accepted for i in edge)
    assert all(r.known_share >= 0.25 for r in guarded if r.accepted)
    unguarded = registrations(0.0)
    assert any(unguarded[i].accepted and np.any(unguarded[i].correction) for i in edge)


def test_a_reading_agrees_where_its_arc_meets_an_occupied_cell() -> None:
    """One sonar at the origin facing +x, a wall of occupied cells at x = 700 mm with free cells
    before it: a reading at the wall's range agrees, one short of it misses, one beyond it has
    the wall inside its cone; moved 310 mm on, the short reading meets the wall."""
    sensor = SonarModel(np.array([[0.0, 0.0, 0.0]]))
    reference = OccupancyGrid(sensor.cell_mm)
    iy = np.arange(-20, 21)
    for ix in range(0, 20):
        reference.fuse(np.full(iy.shape, ix), iy, np.full(iy.shape, -3.0))
    reference.fuse(np.full(iy.shape, 20), iy, np.full(iy.shape, 3.0))  # x 700-735 mm
    poses = np.zeros((3, 3))
    ranges = np.array([[710.0], [400.0], [900.0]])
    corrections = np.array([[0.0, 0.0, 0.0], [310.0, 0.0, 0.0]])
    misses = echo_misses(sensor, poses, ranges, reference, np.zeros(2), corrections, 0.5)
    assert misses[0].tolist() == [0.0, 1.0, 0.5]
    assert misses[1, :2].tolist() == [0.5, 0.0]  # the wall is now short of the first echo
    assert echo_evidence(misses[:, [1]]) == pytest.approx(1.0)
    assert echo_evidence(misses[:, [0]]) == pytest.approx(-1.0)
    assert echo_evidence(misses[:, [2]]) == 0.0


def test_the_default_mapping_keeps_perfect_odometry_in_room2(tmp_path: Path) -> None:
    """From perfect odometry in room2 (seed 11, eight minutes), the default mapping (ours after
    the heading prior) stays within 100 mm: the cell score alone once turned a short-term map
    whose arcs lie on known free ground by 2.5 deg (147 mm), which its echoes do not support."""
    log = read_log(record_sim(tmp_path / "room2.jsonl", world="room2", minutes=8.0, seed=11))
    perfect = map_log(dataclasses.replace(log, poses=_true_odometry(log)))
    assert perfect.metrics["ate_rmse_mm"] < 100.0
    # Some correction the cell score chose was refused: its echoes spoke against it.
    assert any(not r.accepted and r.echo_evidence < -2.0 for r in perfect.registrations)
