"""Mapping whole recordings: localization beats odometry in room1, metrics, frames, map score."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from amigo_env.recording import Log
from backends.sim.worlds import load_world
from slam.localization import LocalizationConfig, apply_correction
from slam.mapping import map_log, map_metrics, relative_pose_error, start_transform, true_walls
from slam.sensor_model import SonarModel

ROOM1 = load_world("room1").geometry


@pytest.fixture(scope="module")
def mapped(room1_log: Log):
    return (
        map_log(room1_log, config=LocalizationConfig(enabled=False), truth_map=ROOM1),
        map_log(room1_log, truth_map=ROOM1),
    )


def test_localization_ate_is_well_below_odometry_in_room1(mapped) -> None:
    odometry_only, localized = mapped
    m = localized.metrics
    assert m["odometry_ate_rmse_mm"] > 150.0  # the default noise does distort the map
    assert m["ate_rmse_mm"] < 0.5 * m["odometry_ate_rmse_mm"]
    assert m["ate_ratio"] == pytest.approx(m["ate_rmse_mm"] / m["odometry_ate_rmse_mm"])
    # Most short-term maps are corrected; the echo check leaves the rest as they are.
    assert m["accepted_registrations"] > 0.5 * m["registrations"]
    assert m["map_score"] > odometry_only.metrics["map_score"]


def test_odometry_only_mapping_reproduces_odometry(mapped) -> None:
    odometry_only, localized = mapped
    m = odometry_only.metrics
    assert m["accepted_registrations"] == 0
    assert m["ate_rmse_mm"] == pytest.approx(m["odometry_ate_rmse_mm"])
    assert m["final_error_mm"] == pytest.approx(m["odometry_final_error_mm"])
    assert m["heading_rmse_deg"] == pytest.approx(m["odometry_heading_rmse_deg"])
    assert np.allclose(odometry_only.poses, odometry_only.odometry)
    for key in ("odometry_ate_rmse_mm", "odometry_final_error_mm", "odometry_heading_rmse_deg"):
        assert localized.metrics[key] == pytest.approx(m[key])
    for key in ("seconds", "sweeps", "map_score", "final_error_mm", "heading_rmse_deg"):
        assert key in localized.metrics
    assert localized.metrics["sweeps"] == len(localized.poses) == len(localized.times)


def test_the_start_pose_puts_odometry_in_the_world_frame(room1_log: Log) -> None:
    start = start_transform(room1_log)
    assert start == tuple(room1_log.header["start_pose"])
    # Without the header key, the first true pose says the same.
    header = dict(room1_log.header, start_pose=None)
    implied = start_transform(dataclasses.replace(room1_log, header=header))
    assert implied == pytest.approx(start, abs=0.5)
    # Without either, the map frame is the odometry frame.
    bare = dataclasses.replace(room1_log, header=header, true_poses=None)
    assert start_transform(bare) is None
    result = map_log(bare, config=LocalizationConfig(enabled=False))
    assert np.allclose(result.poses, bare.poses)
    assert "ate_rmse_mm" not in result.metrics and result.metrics["sweeps"] == len(bare)


def test_the_map_score_rewards_the_true_map(room1_log: Log) -> None:
    x0, y0, th0 = start_transform(room1_log)
    # Perfect odometry: the true poses seen from the start pose.
    perfect_odometry = apply_correction(
        room1_log.true_poses - [x0, y0, 0.0], np.array([0.0, 0.0, -th0]), np.zeros(2)
    )
    perfect = map_log(
        dataclasses.replace(room1_log, poses=perfect_odometry),
        config=LocalizationConfig(enabled=False),
        truth_map=ROOM1,
    )
    odometry = map_log(room1_log, config=LocalizationConfig(enabled=False), truth_map=ROOM1)
    assert perfect.metrics["ate_rmse_mm"] == pytest.approx(0.0, abs=1e-6)
    assert perfect.metrics["map_score"] > 0.9
    assert perfect.metrics["map_score"] > odometry.metrics["map_score"] + 0.1
    # The same map against walls shifted by 10 cells scores worse.
    walls = true_walls(ROOM1, perfect.grid)
    shifted = map_metrics(perfect.grid, np.roll(walls, 10, axis=1), (x0, y0))
    assert shifted["map_score"] < perfect.metrics["map_score"] - 0.2
    assert 0.0 <= shifted["map_occupied_precision"] <= 1.0


def test_a_sensor_model_for_another_robot_is_refused(room1_log: Log) -> None:
    with pytest.raises(ValueError, match="sonars"):
        map_log(room1_log, sensor=SonarModel(np.zeros((16, 3))))


def test_relative_pose_error_per_metre() -> None:
    x = np.arange(0.0, 10_001.0, 100.0)
    truth = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    # A rigid displacement of the whole path has an ATE but no relative error.
    moved = apply_correction(truth, np.array([500.0, -300.0, 20.0]), np.zeros(2))
    rigid = relative_pose_error(moved, truth)
    assert rigid["rpe_translation_mm_per_m"] == pytest.approx(0.0, abs=1e-9)
    assert rigid["rpe_rotation_deg_per_m"] == pytest.approx(0.0, abs=1e-9)
    # 1 % too long: 10 mm per metre; a heading drift of 0.5 deg per metre.
    scaled = truth * [1.01, 1.0, 1.0]
    assert relative_pose_error(scaled, truth)["rpe_translation_mm_per_m"] == pytest.approx(10.0)
    turning = truth + np.column_stack([0 * x, 0 * x, 0.5 * x / 1000.0])
    rpe = relative_pose_error(turning, truth, "odometry_")
    assert rpe["odometry_rpe_rotation_deg_per_m"] == pytest.approx(0.5)
    assert relative_pose_error(truth[:5], truth[:5]) == {}  # shorter than one segment
