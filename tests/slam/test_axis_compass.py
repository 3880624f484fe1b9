"""The wall compass of live exploration (``slam.rectilinear.AxisCompass``): the heading error of
a path turned off the building's axes measured from the simulated sonar's echoes of a wall,
nothing measured while turning on the spot, the axes learnt from the first wall, the estimate
turned by the localizer, and bad settings refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from amigo_env.models import AMIGO_SH
from amigo_env.state import Pose
from backends.sim.sonar import SonarArray
from backends.sim.worlds import load_world
from slam.explorer import SIMULATED_SONAR, live_localizer
from slam.rectilinear import AxisCompass, AxisCompassConfig
from slam.sensor_model import SonarModel

CORRIDOR_MAP = """2D-Map
LineMinPos: 0 0
LineMaxPos: 10000 2000
NumLines: 4
Resolution: 0
Cairn: RobotHome 1000 1000 0 "" ICON "start"
LINES
0 0 10000 0
10000 0 10000 2000
10000 2000 0 2000
0 2000 0 0
DATA
"""
"""A 10 m corridor 2 m wide along x."""


def _sweeps(tmp_path: Path, true_poses: np.ndarray) -> np.ndarray:
    """The simulated sonar's ranges (mm) at true poses (x mm, y mm, th deg) in the corridor."""
    path = tmp_path / "corridor.map"
    path.write_text(CORRIDOR_MAP)
    sonar = SonarArray(AMIGO_SH, load_world(path).geometry)
    rng = np.random.default_rng(0)
    radians = true_poses * np.array([1.0, 1.0, np.pi / 180.0])
    return np.array([sonar.measure(pose[None, :], rng)[0] for pose in radians])


def _turned(poses: np.ndarray, degrees: float) -> np.ndarray:
    """``poses`` turned by ``degrees`` about the first one: an estimate with that heading
    error."""
    a = np.radians(degrees)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    out = poses.copy()
    out[:, :2] = (poses[:, :2] - poses[0, :2]) @ rot.T + poses[0, :2]
    out[:, 2] += degrees
    return out


def _feed(compass: AxisCompass, poses: np.ndarray, ranges: np.ndarray) -> list[float]:
    """Feed the sweeps, then silent ones until every run has ended; the corrections."""
    out = [compass.observe(p, r) for p, r in zip(poses, ranges, strict=True)]
    silent = np.full(AMIGO_SH.sonar_count, np.nan)
    for _ in range(compass.config.max_missing + 1):
        out.append(compass.observe(poses[-1], silent))
    return out


def _along_the_corridor() -> np.ndarray:
    """Driving 6 m along the corridor's centre line at 30 mm a sweep (300 mm/s)."""
    x = np.arange(1000.0, 7000.0, 30.0)
    return np.column_stack([x, np.full_like(x, 1000.0), np.zeros_like(x)])


def test_a_wall_beside_the_path_measures_the_heading_error(tmp_path: Path) -> None:
    truth = _along_the_corridor()
    ranges = _sweeps(tmp_path, truth)
    sensor = SonarModel.from_robot(AMIGO_SH, **SIMULATED_SONAR)
    for error in (-6.0, 4.0):
        compass = AxisCompass(sensor, AxisCompassConfig(axes_deg=0.0))
        corrections = _feed(compass, _turned(truth, error), ranges)
        # Both side sonars traced their wall, each run measuring the error ...
        assert len(compass.measurements) >= 2
        directions = np.array([m[0] for m in compass.measurements])
        np.testing.assert_allclose(directions, error, atol=0.6)
        # ... and the compass asks to turn the estimate back, by less than all of it.
        total = sum(corrections)
        assert np.sign(total) == -np.sign(error) and abs(total) < 2.0 * abs(error)
    # The estimate at the true heading: nothing to correct.
    compass = AxisCompass(sensor, AxisCompassConfig(axes_deg=0.0))
    assert abs(sum(_feed(compass, truth, ranges))) < 0.5


def test_a_wall_approached_at_an_angle_measures_the_heading_error(tmp_path: Path) -> None:
    # Heading 20 deg towards the far wall for 1.6 m: the left front-side sonar (41 deg) meets
    # it 29 deg off its normal, beyond its cone's edge, from ever nearer.
    along = np.arange(0.0, 1600.0, 30.0)
    heading = np.radians(20.0)
    truth = np.column_stack(
        [
            1000.0 + along * np.cos(heading),
            500.0 + along * np.sin(heading),
            np.full_like(along, 20.0),
        ]
    )
    ranges = _sweeps(tmp_path, truth)
    sensor = SonarModel.from_robot(AMIGO_SH, **SIMULATED_SONAR)
    for error in (0.0, 3.0):
        compass = AxisCompass(sensor, AxisCompassConfig(axes_deg=0.0))
        _feed(compass, _turned(truth, error), ranges)
        assert compass.measurements
        directions = np.array([m[0] for m in compass.measurements])
        np.testing.assert_allclose(directions, error, atol=0.5)
    # The range taken for the distance (a cone as wide as the beams taken), the wall measured
    # is turned.
    straight = AxisCompass(sensor, AxisCompassConfig(axes_deg=0.0, cone_half_deg=40.0))
    _feed(straight, truth, ranges)
    assert max(abs(m[0]) for m in straight.measurements) > 1.0


def test_turning_on_the_spot_measures_nothing(tmp_path: Path) -> None:
    headings = np.arange(0.0, 720.0, 6.0)  # two turns at 60 deg/s
    here = np.ones_like(headings)
    truth = np.column_stack([3000.0 * here, 1000.0 * here, headings])
    ranges = _sweeps(tmp_path, truth)
    compass = AxisCompass(SonarModel.from_robot(AMIGO_SH, **SIMULATED_SONAR))
    assert sum(_feed(compass, _turned(truth, 5.0), ranges)) == 0.0
    assert compass.measurements == [] and compass.axes_deg is None


def test_the_first_wall_fixes_the_axes(tmp_path: Path) -> None:
    truth = _along_the_corridor()
    ranges = _sweeps(tmp_path, truth)
    compass = AxisCompass(SonarModel.from_robot(AMIGO_SH, **SIMULATED_SONAR))
    _feed(compass, _turned(truth, 3.0), ranges)
    # The axes learnt from the first wall (the path turned 3 deg): later walls agree with them.
    assert compass.axes_deg == pytest.approx(3.0, abs=0.6)
    assert compass.measurements[0][2] == 0.0  # the first wall corrects nothing
    assert all(abs(direction) < 0.8 for direction, _, _ in compass.measurements[1:])


def test_the_localizer_turns_its_estimate_and_learns_the_turn_as_drift() -> None:
    localizer = live_localizer(AMIGO_SH, SIMULATED_SONAR, start_pose=Pose(1000.0, 0.0, 0.0))
    odometry = np.array([2000.0, 0.0, 0.0])
    localizer.add_sweep(np.zeros(3), np.full(AMIGO_SH.sonar_count, 5000.0))
    localizer.add_sweep(odometry, np.full(AMIGO_SH.sonar_count, 5000.0))
    x, y, _ = localizer.estimate(odometry)[0]
    localizer.turn(-3.0, (x, y))
    turned = localizer.estimate(odometry)[0]
    # Turned about the robot: it stands where it stood, its heading 3 deg less.
    np.testing.assert_allclose(turned, [x, y, -3.0], atol=1e-9)
    ahead = localizer.estimate(odometry + np.array([1000.0, 0.0, 0.0]))[0]
    assert ahead[1] == pytest.approx(-1000.0 * np.sin(np.radians(3.0)))
    assert localizer.drift_deg_per_mm < 0.0  # the turn counts as drift to learn


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("max_beam_off_deg", 45.0, "below 45"),
        ("max_innovation_deg", 50.0, "below 45"),
        ("min_points", 2, "min_points"),
        ("max_missing", -1, "max_missing"),
        ("max_range_mm", 0.0, "max_range_mm"),
        ("axes_deg", float("nan"), "axes_deg"),
        ("cone_half_deg", -1.0, "cone_half_deg"),
    ],
)
def test_bad_compass_settings_are_refused(field: str, value: float, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        AxisCompassConfig(**{field: value})
