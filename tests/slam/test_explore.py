"""Exploring a simulated world and measuring it: the simulator's odometry and the localization
chosen by the caller."""

from __future__ import annotations

import numpy as np
import pytest

from slam.explore import explore_world
from slam.localization import LocalizationConfig


def test_odometry_without_noise_and_no_localization_map_from_the_true_pose() -> None:
    run = explore_world(
        "room1",
        minutes=0.5,
        seed=4,
        odometry="none",
        localization=LocalizationConfig(enabled=False),
    )
    estimate, truth = run.paths[0], run.true_paths[0]
    n = min(len(estimate), len(truth))
    error = np.hypot(*(estimate[:n, 1:3] - truth[:n, 1:3]).T)
    assert run.distance_m() > 1.0  # it explored
    assert error.max() < 20.0  # mm: no odometry error, and nothing corrected it away


def test_default_odometry_drifts_from_the_true_pose() -> None:
    run = explore_world(
        "room1", minutes=1.0, seed=4, localization=LocalizationConfig(enabled=False)
    )
    estimate, truth = run.paths[0], run.true_paths[0]
    n = min(len(estimate), len(truth))
    assert run.distance_m() > 2.0
    assert np.hypot(*(estimate[n - 1, 1:3] - truth[n - 1, 1:3])) > 20.0


def test_a_bad_odometry_preset_is_named() -> None:
    with pytest.raises(ValueError, match="perfect"):
        explore_world("room1", minutes=0.1, odometry="perfect")
