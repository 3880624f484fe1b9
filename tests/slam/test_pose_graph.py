"""Pose-graph SLAM with loop closure (``--method graph``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from amigo_env.recording import Log, read_log
from slam.carmen import import_carmen
from slam.localization import apply_correction
from slam.mapping import map_log, start_transform
from slam.offline import METHODS, method_config
from slam.pose_graph import PoseGraph, PoseGraphConfig
from slam.record import record_sim
from slam.sensor_model import SonarModel

EXCERPT = Path(__file__).resolve().parents[1] / "data" / "intel-excerpt.log.gz"


def _with_odometry(log: Log, odometry: np.ndarray) -> Log:
    return dataclasses.replace(log, poses=odometry)


def _truth_as_odometry(log: Log) -> np.ndarray:
    """The true path seen from the start pose: odometry that makes no error."""
    assert log.true_poses is not None
    x0, y0, th0 = start_transform(log)
    return apply_correction(log.true_poses - [x0, y0, 0.0], np.array([0.0, 0.0, -th0]), np.zeros(2))


def _drifting(odometry: np.ndarray, deg_per_m: float) -> np.ndarray:
    """Odometry integrated again with a steady heading drift (deg per metre travelled): the
    error a wheel-diameter mismatch makes."""
    steps = np.diff(odometry, axis=0)
    heading = np.radians(odometry[:-1, 2])
    c, s = np.cos(heading), np.sin(heading)
    forward = c * steps[:, 0] + s * steps[:, 1]
    left = -s * steps[:, 0] + c * steps[:, 1]
    turn = (steps[:, 2] + 180.0) % 360.0 - 180.0
    added = deg_per_m * np.hypot(forward, left) / 1000.0
    th = np.concatenate([[odometry[0, 2]], odometry[0, 2] + np.cumsum(turn + added)])
    a = np.radians(th[:-1])
    x = np.concatenate([[0.0], np.cumsum(np.cos(a) * forward - np.sin(a) * left)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(a) * forward + np.cos(a) * left)])
    return np.column_stack([x + odometry[0, 0], y + odometry[0, 1], th])


@pytest.fixture(scope="module")
def exact_room(room1_log: Log) -> Log:
    """Room1's first 1,900 sweeps (8 minutes, several passes) with odometry that makes no
    error."""
    n = 1900
    log = dataclasses.replace(
        room1_log,
        poses=room1_log.poses[:n],
        sonar=room1_log.sonar[:n],
        times=room1_log.times[:n],
        true_poses=room1_log.true_poses[:n],
    )
    return _with_odometry(log, _truth_as_odometry(log))


def test_a_loop_closure_corrects_injected_heading_drift(exact_room: Log) -> None:
    """Odometry turned by a steady 0.8 deg/m (as the real logs' simulated odometry drifts):
    the graph closes loops, learns the drift and recovers the trajectory far better than the
    odometry."""
    log = _with_odometry(exact_room, _drifting(exact_room.poses, 0.8))
    result = map_log(log, config=PoseGraphConfig())
    m = result.metrics
    assert m["odometry_ate_rmse_mm"] > 300.0
    assert m["ate_ratio"] < 0.3
    assert m["accepted_registrations"] >= 5
    assert m["heading_drift_deg_per_m"] == pytest.approx(-0.8, abs=0.3)


def test_a_known_trajectory_is_recovered_from_the_simulator_s_noisy_odometry(
    room1_log: Log,
) -> None:
    """The simulated recording's own odometry error (the default preset): the graph's estimate
    is much nearer the true path than the odometry."""
    result = map_log(room1_log, config=PoseGraphConfig())
    assert result.metrics["ate_ratio"] < 0.5
    assert result.position_errors().max() < result.position_errors(result.odometry).max()


def test_never_worse_from_perfect_odometry(exact_room: Log) -> None:
    """Not told that the odometry is exact (the default odometry model), the graph stays within
    100 mm of the truth; told, it follows the odometry exactly."""
    assert map_log(exact_room, config=PoseGraphConfig()).metrics["ate_rmse_mm"] <= 100.0
    told, _ = method_config("graph", exact_room, "none")
    assert isinstance(told, PoseGraphConfig) and told.exact_odometry
    assert map_log(exact_room, config=told).metrics["ate_rmse_mm"] < 1.0


@pytest.mark.slow
def test_an_early_wrong_drift_does_not_lock_the_windows(tmp_path: Path) -> None:
    """Room2 seed 12: the first few matches set the drift with the wrong sign; the windows
    stay wide enough for the later matches to undo it, so the map ends nearer the truth than
    the odometry (without the drift-uncertainty floor: 1.9 times worse after 12 minutes)."""
    log = read_log(record_sim(tmp_path / "room2.jsonl", world="room2", minutes=12.0, seed=12))
    m = map_log(log, config=PoseGraphConfig()).metrics
    assert m["ate_ratio"] < 0.6
    assert m["heading_drift_deg_per_m"] > 0.0


def test_the_intel_excerpt_imports_and_maps(tmp_path: Path) -> None:
    # The preset the 1.1 bound was set at; at labmate-borenstein1996 seed 1 the graph is 1.11.
    log = read_log(
        import_carmen(EXCERPT, tmp_path / "excerpt.jsonl", odometry_noise="default", seed=1)
    )
    config, options = method_config("graph", log)
    result = map_log(log, config=config, sensor=SonarModel(log.sonar_poses, **options))
    m = result.metrics
    assert m["sweeps"] == len(log) == len(result.poses)
    assert m["graph_nodes"] >= 10 and result.grid.known_count() > 1000
    assert np.isfinite(m["ate_rmse_mm"]) and m["ate_ratio"] <= 1.1


def test_the_incremental_estimate_follows_the_sweeps(room1_log: Log) -> None:
    """Sweep by sweep, as the wrapper drives it: a node closes every ``node_mm`` of travel,
    the current estimate is finite, and the poses cover every sweep."""
    sensor = SonarModel(room1_log.sonar_poses)
    graph = PoseGraph(sensor, PoseGraphConfig(node_mm=1000.0))
    closed = sum(graph.add_sweep(room1_log.poses[i], room1_log.sonar[i]) for i in range(600))
    assert closed == len(graph.nodes) - 1 >= 5
    assert np.isfinite(graph.estimate(room1_log.poses[599])).all()
    assert graph.long_term.known_count() > 0
    graph.finish()
    assert len(graph.fused_poses) == 600
    with pytest.raises(ValueError, match="finished"):
        graph.add_sweep(room1_log.poses[600], room1_log.sonar[600])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"node_mm": 0.0}, "node_mm"),
        ({"query_nodes": 0}, "query_nodes"),
        ({"reference_nodes": -1}, "reference_nodes"),
        ({"temperature": -1.0}, "temperature"),
        ({"max_search_deg": 1.0}, "max_search_deg"),
        ({"heading_deg_per_sqrt_m": float("nan")}, "heading_deg_per_sqrt_m"),
        ({"drift_prior_deg_per_m": -0.5}, "drift_prior_deg_per_m"),
        ({"max_readings": 0}, "max_readings"),
    ],
)
def test_bad_parameters_raise_naming_them(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        PoseGraphConfig(**kwargs)


def test_the_method_is_selectable() -> None:
    assert "graph" in METHODS
    config, _ = method_config("graph")
    assert isinstance(config, PoseGraphConfig) and not config.exact_odometry
