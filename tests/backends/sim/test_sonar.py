"""The sonar beam model against walls at known distances and angles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from amigo_env.models import AMIGO_SH, P3DX_SH, SonarPose
from backends.sim.geometry import Geometry
from backends.sim.odometry import Draws
from backends.sim.sonar import SonarArray, SonarConfig
from backends.sim.worlds import load_world

EXACT = SonarConfig(noise_std_mm=0.0, noise_rel=0.0)
ONE_SONAR = AMIGO_SH.with_changes(sonars=(SonarPose(0.0, 0.0, 0.0),))


def wall_at(distance: float, normal_deg: float, length: float = 20_000.0) -> Geometry:
    """A long wall whose nearest point to the origin is ``distance`` away along ``normal_deg``."""
    n = np.array([math.cos(math.radians(normal_deg)), math.sin(math.radians(normal_deg))])
    centre = distance * n
    along = np.array([-n[1], n[0]]) * length / 2
    return Geometry(np.concatenate([centre - along, centre + along])[None, :])


def read(geometry: Geometry, pose=(0.0, 0.0, 0.0), config=EXACT, model=ONE_SONAR, seed=0):
    sonar = SonarArray(model, geometry, config)
    return sonar.measure(np.array([pose]), np.random.default_rng(seed))[0]


def test_head_on_wall_gives_its_distance() -> None:
    assert read(wall_at(1234.0, 0.0))[0] == pytest.approx(1234.0)
    # The robot turned 90 degrees faces a wall to its north.
    assert read(wall_at(800.0, 90.0), pose=(0.0, 0.0, math.pi / 2))[0] == pytest.approx(800.0)


def test_nearest_echo_across_the_cone() -> None:
    # The wall's normal is 10 deg off the beam axis, inside the 30 deg cone: the ray along the
    # normal returns the perpendicular distance, shorter than the axis ray's 1000 / cos 10.
    assert read(wall_at(1000.0, 10.0))[0] == pytest.approx(1000.0)
    # With the axis ray alone the reading is the axis distance.
    axis_only = SonarConfig(rays_per_cone=1, noise_std_mm=0.0, noise_rel=0.0)
    expected = 1000.0 / math.cos(math.radians(10.0))
    assert read(wall_at(1000.0, 10.0), config=axis_only)[0] == pytest.approx(expected)
    # Normal outside the cone (25 deg): the nearest echo comes from the cone's edge ray at 15.
    expected = 1000.0 / math.cos(math.radians(10.0))
    assert read(wall_at(1000.0, 25.0))[0] == pytest.approx(expected)


def test_specular_cut_off() -> None:
    max_range = ONE_SONAR.sonar_max_range
    # Grazing: every ray of the cone meets the wall at 65-95 deg from its normal: no echo.
    assert read(wall_at(600.0, 80.0))[0] == max_range
    # The edge ray meets the wall at 54 deg (normal at 69 deg, edge ray at 15): beyond 40.
    assert read(wall_at(600.0, 69.0))[0] == max_range
    # Normal at 54 deg: the edge ray's incidence is 39 deg, an echo at 600 / cos 39.
    assert read(wall_at(600.0, 54.0))[0] == pytest.approx(600.0 / math.cos(math.radians(39.0)))
    # A wider specular limit hears the 54 deg case too.
    wide = SonarConfig(specular_deg=60.0, noise_std_mm=0.0, noise_rel=0.0)
    assert read(wall_at(600.0, 69.0), config=wide)[0] == pytest.approx(
        600.0 / math.cos(math.radians(54.0))
    )


def test_no_echo_and_clipping() -> None:
    max_range = ONE_SONAR.sonar_max_range
    assert read(wall_at(6000.0, 0.0))[0] == max_range
    assert read(wall_at(1000.0, 180.0))[0] == max_range  # the wall is behind the transducer
    assert read(wall_at(40.0, 0.0))[0] == ONE_SONAR.sonar_min_range
    noisy = SonarConfig(noise_std_mm=500.0)
    readings = [read(wall_at(4900.0, 0.0), config=noisy, seed=s)[0] for s in range(50)]
    assert max(readings) == max_range and min(readings) < 4900.0


def test_noise_statistics() -> None:
    config = SonarConfig(noise_std_mm=10.0, noise_rel=0.01)
    sonar = SonarArray(ONE_SONAR, wall_at(2000.0, 0.0), config)
    rng = np.random.default_rng(5)
    readings = sonar.measure(np.zeros((4000, 3)), rng)[:, 0]
    assert readings.mean() == pytest.approx(2000.0, abs=2.0)
    assert readings.std() == pytest.approx(10.0 + 0.01 * 2000.0, rel=0.06)


def test_same_seed_same_readings() -> None:
    world = load_world("room1")
    sonar = SonarArray(AMIGO_SH, world.geometry)
    pose = world.start_pose
    poses = np.array([[pose.x, pose.y, math.radians(pose.th)]] * 3)
    first = sonar.measure(poses, np.random.default_rng(42))
    again = sonar.measure(poses, np.random.default_rng(42))
    other = sonar.measure(poses, np.random.default_rng(43))
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    # Dropout draws come from the same generator, too.
    lossy = SonarArray(AMIGO_SH, world.geometry, SonarConfig(dropout=0.3))
    np.testing.assert_array_equal(
        lossy.measure(poses, np.random.default_rng(1)),
        lossy.measure(poses, np.random.default_rng(1)),
    )


def test_dropout() -> None:
    deaf = SonarConfig(dropout=1.0)
    assert read(wall_at(1000.0, 0.0), config=deaf)[0] == ONE_SONAR.sonar_max_range


def test_amigobot_in_room1_hand_checked() -> None:
    world = load_world("room1")
    start = world.start_pose
    assert (start.x, start.y, start.th) == (900.0, 450.0, 90.0)
    readings = read(world.geometry, pose=(start.x, start.y, math.radians(start.th)), model=AMIGO_SH)
    assert readings.shape == (8,)
    # Facing north, sonar 0 (mounted at x 70, y 100, pointing left) looks west from
    # (800, 520) at the west wall x = 0; sonar 5 looks east from (1000, 520) at the box on the
    # south wall (x 1700, y 0-800); the back sonars 6 and 7 see the south wall y = 0 obliquely,
    # the nearest echo from their cones' edges.
    assert readings[0] == pytest.approx(800.0)
    assert readings[5] == pytest.approx(700.0)
    # They sit at y = 450 - 146 and point 145 deg off the heading, 35 deg from the wall's normal;
    # the cone edge nearest the normal is at 20 deg.
    y_back = start.y - 146.0
    np.testing.assert_allclose(readings[6:], y_back / math.cos(math.radians(20.0)))


def test_other_robots_are_seen_and_the_own_body_is_not() -> None:
    geometry = wall_at(3000.0, 0.0)
    sonar = SonarArray(ONE_SONAR, geometry, EXACT)
    poses = np.array([[0.0, 0.0, 0.0], [1000.0, 0.0, math.pi]])
    circles = np.array([[0.0, 0.0, 180.0], [1000.0, 0.0, 180.0]])
    readings = sonar.measure(poses, np.random.default_rng(0), circles, exclude=np.arange(2))
    # Each sees the other's body, 1000 - 180 mm away, and not its own.
    np.testing.assert_allclose(readings[:, 0], [820.0, 820.0])
    # Without the other robot, the first sees the wall.
    alone = sonar.measure(poses[:1], np.random.default_rng(0), circles[:1], exclude=np.array([0]))
    assert alone[0, 0] == pytest.approx(3000.0)


def test_exclude_hides_a_body_the_transducer_is_outside_of() -> None:
    # A transducer mounted outside the body circle and aimed back at it (a contrived model):
    # only ``exclude`` keeps it from seeing its own robot.
    model = AMIGO_SH.with_changes(sonars=(SonarPose(300.0, 0.0, 180.0),))
    sonar = SonarArray(model, wall_at(5000.0, 180.0), EXACT)
    pose = np.zeros((1, 3))
    own = np.array([[0.0, 0.0, 180.0]])
    seen = sonar.measure(pose, np.random.default_rng(0), own)
    hidden = sonar.measure(pose, np.random.default_rng(0), own, exclude=np.array([0]))
    assert seen[0, 0] == pytest.approx(120.0)
    assert hidden[0, 0] == model.sonar_max_range


def test_batched_equals_one_by_one() -> None:
    world = load_world("room2")
    sonar = SonarArray(P3DX_SH, world.geometry, EXACT)
    rng = np.random.default_rng(9)
    poses = [world.sample_free_pose(rng, 300.0) for _ in range(32)]
    array = np.array([[p.x, p.y, math.radians(p.th)] for p in poses])
    circles = np.column_stack([array[:, :2], np.full(32, P3DX_SH.radius)])
    batched = sonar.measure(array, rng, circles, exclude=np.arange(32))
    for i in range(32):
        others = np.delete(circles, i, axis=0)
        single = sonar.measure(array[i], rng, others)
        np.testing.assert_array_equal(batched[i], single[0])
    assert batched.shape == (32, 16)


@pytest.mark.parametrize("dropout", [0.0, 0.3])
def test_measure_alone_equals_cast(dropout: float) -> None:
    world = load_world("room1")
    sonar = SonarArray(AMIGO_SH, world.geometry, SonarConfig(dropout=dropout))
    places = np.random.default_rng(3)
    draws, twin = Draws(np.random.default_rng(4)), Draws(np.random.default_rng(4))
    missed = 0
    for _ in range(200):
        pose = world.sample_free_pose(places, 250.0)
        xy_th = (pose.x, pose.y, math.radians(pose.th))
        alone = sonar.measure_alone(xy_th, draws)
        noise = sonar.draw_noise(twin)
        missed += int(np.isnan(noise).sum())
        np.testing.assert_array_equal(alone, sonar.cast(np.array([xy_th]), noise[None])[0])
        assert not alone.flags.writeable
    assert missed == pytest.approx(dropout * 200 * sonar.count, abs=60)
    with pytest.raises(ValueError, match="finite"):
        sonar.measure_alone((0.0, math.nan, 0.0), draws)


def test_bad_arguments() -> None:
    sonar = SonarArray(ONE_SONAR, wall_at(1000.0, 0.0))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="poses"):
        sonar.measure(np.zeros((2, 2)), rng)
    with pytest.raises(ValueError, match="row 1"):
        sonar.measure(np.array([[0.0, 0.0, 0.0], [0.0, np.nan, 0.0]]), rng)
    with pytest.raises(ValueError, match="exclude"):
        sonar.measure(np.zeros((2, 3)), rng, np.zeros((1, 3)), exclude=np.array([0, 1]))
    with pytest.raises(ValueError, match="exclude"):
        sonar.measure(np.zeros((2, 3)), rng, np.zeros((1, 3)), exclude=np.array([0]))
    for bad in (
        {"rays_per_cone": 0},
        {"specular_deg": 95.0},
        {"noise_std_mm": -1.0},
        {"dropout": 1.5},
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            SonarConfig(**bad)


def test_cone_culling_and_grid_index_give_the_same_readings() -> None:
    # Without the grid each cone tests only the segments it may meet; with the grid, the cells
    # along each ray. Both must hear exactly what testing every segment hears.
    rng = np.random.default_rng(17)
    start = rng.uniform(0, 8000, (30, 2))
    segments = np.hstack([start, start + rng.uniform(-2000, 2000, (30, 2))])
    culled = Geometry(segments)
    indexed = Geometry(segments, cell_mm=400.0)
    indexed.use_index = True
    assert not culled.use_index
    poses = np.column_stack([rng.uniform(0, 8000, (300, 2)), rng.uniform(-4, 4, 300)])
    for model in (AMIGO_SH, P3DX_SH):
        a = SonarArray(model, culled, EXACT).measure(poses, np.random.default_rng(0))
        b = SonarArray(model, indexed, EXACT).measure(poses, np.random.default_rng(0))
        np.testing.assert_array_equal(a, b)
        # The readings plain ray casts against every segment give, cone by cone.
        mounts = model.sonar_array()
        offsets = np.radians(np.linspace(-15, 15, 7))
        for pose, reading in zip(poses[:40], a[:40], strict=True):
            c, s = math.cos(pose[2]), math.sin(pose[2])
            for (mx, my, mth), value in zip(mounts, reading, strict=True):
                origin = pose[:2] + np.array([c * mx - s * my, s * mx + c * my])
                ranges, cos_inc = culled.cast(
                    origin, pose[2] + math.radians(mth) + offsets, 5000.0, use_index=False
                )
                heard = ranges[cos_inc >= math.cos(math.radians(40.0))]
                expected = min(max(heard.min(initial=5000.0), 100.0), 5000.0)
                # Equal up to rounding: the kernel turns precomputed ray directions instead.
                assert value == pytest.approx(expected, rel=1e-12)


def test_crowd_of_circles_matches_plain_casts() -> None:
    # Each cone keeps only the circles it may meet; plain casts test every circle.
    rng = np.random.default_rng(23)
    world = load_world("room2")
    circles = np.column_stack([rng.uniform(0, 6000, (80, 2)), rng.uniform(50, 300, 80)])
    poses = np.column_stack([rng.uniform(0, 6000, (60, 2)), rng.uniform(-4, 4, 60)])
    readings = SonarArray(AMIGO_SH, world.geometry, EXACT).measure(
        poses, np.random.default_rng(0), circles
    )
    offsets = np.radians(np.linspace(-15, 15, 7))
    for pose, reading in zip(poses, readings, strict=True):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        for (mx, my, mth), value in zip(AMIGO_SH.sonar_array(), reading, strict=True):
            origin = pose[:2] + np.array([c * mx - s * my, s * mx + c * my])
            ranges, cos_inc = world.geometry.cast(
                origin, pose[2] + math.radians(mth) + offsets, 5000.0, circles
            )
            heard = ranges[cos_inc >= math.cos(math.radians(40.0))]
            expected = min(max(heard.min(initial=5000.0), 100.0), 5000.0)
            assert value == pytest.approx(expected, rel=1e-12)
