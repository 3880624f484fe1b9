"""Frontier exploration: the planning map, and the behaviour exploring a small simulated room."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from amigo_env.models import get_model
from amigo_env.robot import Robot
from amigo_env.state import Pose
from backends.sim.worlds import load_world
from slam.coverage import CoverageMeter
from slam.explore import explore_world
from slam.explorer import (
    SIMULATED_SONAR,
    ExplorerConfig,
    FrontierExplorer,
    Team,
    coarse_map,
    live_localizer,
    map_silent_beams,
)
from slam.frontier import FREE_BELOW
from slam.grid import OccupancyGrid
from slam.rectilinear import AxisCompassConfig


def test_coarse_blocks_are_occupied_free_or_unknown() -> None:
    p = np.full((4, 6), 0.5)
    known = np.zeros((4, 6), dtype=bool)
    p[:2, :2], known[:2, :2] = 0.1, True  # a free block
    p[0, 2:4], known[0, 2:4] = 0.1, True  # half free: free
    p[2, 0], known[2, 0] = 0.1, True  # a quarter free: unknown
    p[3, 5], known[3, 5] = 0.9, True  # one occupied cell makes an obstacle of its block
    block_p, block_known = coarse_map(p, known, 2)
    assert block_known.tolist() == [[True, True, False], [False, False, True]]
    assert block_p.tolist() == [[0.0, 0.0, 0.5], [0.5, 0.5, 1.0]]
    # A window of odd size is padded with unknown cells.
    assert coarse_map(p[:3, :5], known[:3, :5], 2)[0].shape == (2, 3)


def test_bad_parameters_are_named() -> None:
    with pytest.raises(ValueError, match="velocity"):
        ExplorerConfig(velocity=0.0)
    with pytest.raises(ValueError, match="claim_radius_mm"):
        ExplorerConfig(claim_radius_mm=-1.0)


def test_exploration_covers_room1() -> None:
    world = load_world("room1")
    meter = CoverageMeter(world)
    with Robot("sim", world=world, seed=3) as robot:
        explorer = robot.explore(start_pose=world.start_pose)
        start = robot.get_true_pose()
        coverage, farthest = 0.0, 0.0
        while robot.get_time() < 120.0 and coverage < 0.9:
            robot.sleep(2000)
            coverage = meter(explorer.grid)
            farthest = max(farthest, robot.get_true_pose().distance_to(start))
        assert coverage >= 0.9, f"{coverage:.0%} after {robot.get_time():.0f} s"
        assert farthest > 1000.0  # it drove to the frontiers, not only looked around


def test_a_team_plans_on_the_merged_map() -> None:
    from amigo_env.models import AMIGO_SH

    team = Team()
    a = FrontierExplorer(AMIGO_SH, start_pose=Pose(600, 600, 0), team=team)
    b = FrontierExplorer(AMIGO_SH, start_pose=Pose(2000, 600, 0), team=team)
    # Each maps one echo; the team's map holds both.
    a.localizer.long_term.fuse_probability(np.array([10]), np.array([10]), np.array([0.9]))
    b.localizer.long_term.fuse_probability(np.array([50]), np.array([10]), np.array([0.9]))
    assert a.grid is b.grid
    assert a.grid.known_count() == 2
    with pytest.raises(ValueError, match="cell size"):
        FrontierExplorer(AMIGO_SH, cell_mm=50.0, team=team)


def test_a_goal_the_robot_gets_no_nearer_to_is_set_aside_after_stuck_s() -> None:
    from amigo_env.models import AMIGO_SH
    from slam.grid import OccupancyGrid

    # A free 2.1 m square mapped around the robot; unknown ground beyond it is the frontier.
    grid = OccupancyGrid(35.0)
    ix, iy = np.meshgrid(np.arange(-30, 30), np.arange(-30, 30))
    for _ in range(3):
        grid.fuse_probability(ix.ravel(), iy.ravel(), np.full(ix.size, 0.2))
    explorer = FrontierExplorer(AMIGO_SH, ExplorerConfig(stuck_s=8.0, replan_s=1.0))
    silent = np.full(AMIGO_SH.sonar_count, float(AMIGO_SH.sonar_max_range))
    # The robot does not move (held by something its sonar misses) and replans every second.
    for step in range(30):
        explorer.drive(grid, Pose(0.0, 0.0, 0.0), silent, step * 0.2)
    assert explorer.set_aside == [] and explorer.plan is not None
    goal = explorer.plan.goal.copy()
    for step in range(30, 61):
        explorer.drive(grid, Pose(0.0, 0.0, 0.0), silent, step * 0.2)
    # 12 s without getting nearer: its goal was given up, though every plan was a new one.
    assert len(explorer.set_aside) >= 1
    assert np.hypot(*(explorer.set_aside[0] - goal)) < explorer.config.give_up_radius_mm


DOOR_MAP = """2D-Map
LineMinPos: 0 0
LineMaxPos: 12000 7000
NumLines: 7
Resolution: 0
Cairn: RobotHome 3000 2500 90 "" ICON "start"
LINES
0 0 12000 0
12000 0 12000 7000
12000 7000 0 7000
0 7000 0 0
0 5000 2500 5000
3500 5000 12000 5000
6000 0 6000 5000
DATA
"""
"""A 6 x 5 m room with a 1 m door (x 2.5-3.5 m) in its north wall onto a 2 m corridor."""


def _mapped_door_room(
    tmp_path: Path, error_mm: tuple[float, float]
) -> tuple[FrontierExplorer, Pose, np.ndarray]:
    """An explorer whose map of the door room came from the simulator's sonar: spins on the
    spot at five points mapped at their true poses, then three near the door mapped with a
    pose estimate ``error_mm`` off (the live localization's error in the office world). Returns
    the explorer, its estimated pose and the last sweep (mm)."""
    from amigo_env.models import AMIGO_SH
    from backends.sim.sonar import SonarArray

    path = tmp_path / "door.map"
    path.write_text(DOOR_MAP)
    world = load_world(path)
    sonar = SonarArray(AMIGO_SH, world.geometry)
    rng = np.random.default_rng(0)
    explorer = FrontierExplorer(AMIGO_SH, start_pose=world.start_pose)
    sensor, grid = explorer.localizer.sensor, explorer.localizer.long_term
    error = np.array([*error_mm, 0.0])
    mapped_true = ((3000, 2500), (1500, 1500), (4500, 1500), (1500, 3500), (4500, 3500))
    mapped_off = ((3000, 3800), (2500, 4000), (3500, 4000))
    ranges = np.zeros(AMIGO_SH.sonar_count)
    for points, off in ((mapped_true, np.zeros(3)), (mapped_off, error)):
        for x, y in points:
            for heading in range(0, 360, 15):
                ranges = sonar.measure(np.array([[x, y, np.radians(heading)]]), rng)[0]
                estimate = np.array([x, y, heading], dtype=np.float64) + off
                grid.fuse(*sensor.evidence(estimate[None, :], ranges[None, :]))
                explorer.note_beams(Pose(*estimate), ranges)
    return explorer, Pose(3500 + error[0], 4000 + error[1], 90.0), ranges


def test_a_door_in_a_wall_mapped_twice_is_passed(tmp_path: Path) -> None:
    from slam.frontier import path_to_nearest, traversable

    explorer, pose, sweep = _mapped_door_room(tmp_path, (0.0, -280.0))
    explorer.drive(explorer.grid, pose, sweep, 0.0)
    # It heads into the corridor (y > 5 m), through the door (x 2.5-3.5 m at y 5 m).
    assert explorer.plan is not None
    waypoints = explorer.plan.waypoints
    crossing = waypoints[np.argmin(np.abs(waypoints[:, 1] - 5000.0))]
    assert explorer.plan.goal[1] > 5000.0 and 2400.0 < crossing[0] < 3600.0
    # The situation is the office's: at the full clearance the doubled wall closes the door.
    grid, k = explorer.grid, explorer.factor
    block_p, block_known = coarse_map(grid.probabilities(), grid.known(), k)

    def block(x: float, y: float) -> tuple[int, int]:
        return int((y / grid.cell_mm - grid.iy0) // k), int((x / grid.cell_mm - grid.ix0) // k)

    goal = np.zeros(block_p.shape, dtype=bool)
    goal[block(*explorer.plan.goal)] = True
    clearance = round(explorer.config.clearance_mm / (k * grid.cell_mm))
    strict = traversable(block_p, block_known, clearance)
    assert path_to_nearest(strict, goal, block(pose.x, pose.y)) is None


def test_where_no_frontier_can_be_reached_the_robot_wanders_then_retries() -> None:
    from amigo_env.models import AMIGO_SH
    from slam.grid import OccupancyGrid

    # A free 2.1 m square walled in; free ground beyond the wall ends at unknown ground: the
    # frontier lies outside, out of reach.
    grid = OccupancyGrid(35.0)
    ix, iy = np.meshgrid(np.arange(-50, 50), np.arange(-50, 50))
    ring = np.maximum(np.abs(ix + 0.5), np.abs(iy + 0.5))
    inside, wall = ring < 30, (ring >= 30) & (ring < 34)
    for _ in range(3):
        grid.fuse_probability(ix[inside], iy[inside], np.full(inside.sum(), 0.2))
        grid.fuse_probability(ix[wall], iy[wall], np.full(wall.sum(), 0.9))
        grid.fuse_probability(ix[ring >= 34], iy[ring >= 34], np.full((ring >= 34).sum(), 0.2))
    config = ExplorerConfig(recovery_s=20.0, unreachable_s=60.0)
    explorer = FrontierExplorer(AMIGO_SH, config)
    explorer.set_aside.append(np.array([5000.0, 5000.0]))
    silent = np.full(AMIGO_SH.sonar_count, float(AMIGO_SH.sonar_max_range))
    commands = [explorer.drive(grid, Pose(0.0, 0.0, 0.0), silent, t) for t in np.arange(0, 59, 1.0)]
    # It wanders (the avoid behaviour drives on), neither planning nor standing still ...
    assert explorer.plan is None and not explorer.done
    assert all(vel == explorer.velocity for vel, _ in commands)
    # ... forgets the goals set aside after recovery_s, to try them again ...
    assert explorer.set_aside == []
    # ... and ends exploring after unreachable_s.
    assert explorer.drive(grid, Pose(0.0, 0.0, 0.0), silent, 61.0) == (0.0, 0.0)
    assert explorer.done


def _closed_door() -> OccupancyGrid:
    """A free room (y < 1.5 m), a wall (y 1.5 m) with a 1 m door (x -0.5..0.5 m), a corridor
    beyond it that ends at unknown ground (y > 2.5 m): the frontier. An arc across the door (an
    echo from the cone's edge) has closed it on the map."""
    grid = OccupancyGrid(35.0)
    ix, iy = (v.ravel() for v in np.meshgrid(np.arange(-43, 43), np.arange(-43, 72)))
    wall = ((iy >= 43) & (iy < 45)) | (np.abs(ix + 0.5) > 41) | (iy < -41)
    for _ in range(3):
        grid.fuse_probability(ix[~wall], iy[~wall], np.full((~wall).sum(), 0.2))
        grid.fuse_probability(ix[wall], iy[wall], np.full(wall.sum(), 0.9))
    return grid


def _plans_through_the_wall(
    explorer: FrontierExplorer, sweeps: list[tuple[Pose, np.ndarray]]
) -> bool:
    """Whether ``explorer``, shown each of ``sweeps`` (pose, ranges in mm) four times, plans
    from the room's middle to the corridor of ``_closed_door``."""
    for _ in range(4):
        for pose, ranges in sweeps:
            explorer.note_beams(pose, ranges)
    clear_ahead = np.full(explorer.model.sonar_count, 1200.0)
    explorer.drive(_closed_door(), Pose(0.0, 0.0, 90.0), clear_ahead, 0.0)
    return explorer.plan is not None and explorer.plan.goal[1] > 1570.0


@pytest.mark.parametrize("axes_deg", [None, 0.0])
def test_an_obstacle_that_beam_axes_crossed_head_on_opens_when_nothing_else_is_reachable(
    axes_deg: float | None,
) -> None:
    from amigo_env.models import AMIGO_SH

    config = ExplorerConfig(compass=AxisCompassConfig(axes_deg=axes_deg))
    # Sweeps facing the door, turned 15 degrees either way, so that a front beam's axis
    # points straight through it; their echoes come from the corridor's far side.
    sweep = np.full(AMIGO_SH.sonar_count, 1200.0)
    sweep[2:4] = 2300.0
    facing = [(Pose(x, 0.0, th), sweep) for x in (-100.0, 0.0, 100.0) for th in (75.0, 105.0)]
    assert not _plans_through_the_wall(FrontierExplorer(AMIGO_SH, config), [])  # closed
    assert _plans_through_the_wall(FrontierExplorer(AMIGO_SH, config), facing)  # open


def test_axes_that_crossed_a_wall_at_a_grazing_angle_open_it_only_with_the_axes_unknown() -> None:
    from amigo_env.models import AMIGO_SH

    # Heading 20 degrees off the wall, the outer front beam 35 degrees off it: its axis crosses
    # the wall (reflected away by it, its echo came from farther). The other beams hear the
    # wall or the room short of it. And the same turned the other way.
    left = np.full(AMIGO_SH.sonar_count, 560.0)
    left[2], left[3], left[5:] = 2300.0, 600.0, 1000.0
    right = left[[5, 4, 3, 2, 1, 0, 7, 6]]
    grazing = [
        (Pose(x, 900.0, th), ranges)
        for x in np.arange(-300.0, 301.0, 100.0)
        for th, ranges in ((20.0, left), (160.0, right))
    ]
    unknown = ExplorerConfig(compass=AxisCompassConfig(axes_deg=None))
    assert _plans_through_the_wall(FrontierExplorer(AMIGO_SH, unknown), grazing)
    known = ExplorerConfig(compass=AxisCompassConfig(axes_deg=0.0))
    assert not _plans_through_the_wall(FrontierExplorer(AMIGO_SH, known), grazing)


def _corridor(half_cells: int = 15) -> OccupancyGrid:
    """A mapped corridor 6 m long (x -3 m to 3 m) and ``2 * half_cells`` cells of 35 mm wide,
    walls along both sides; unknown ground beyond either end: two frontiers, 6 m apart."""
    grid = OccupancyGrid(35.0)
    ix, iy = np.meshgrid(np.arange(-86, 86), np.arange(-half_cells, half_cells))
    walls = (iy == -half_cells) | (iy == half_cells - 1)
    for _ in range(3):
        grid.fuse_probability(ix.ravel(), iy.ravel(), np.where(walls, 0.9, 0.2).ravel())
    return grid


def test_two_robots_of_a_team_head_for_different_frontiers() -> None:
    from amigo_env.models import AMIGO_SH

    grid = _corridor()
    silent = np.full(AMIGO_SH.sonar_count, float(AMIGO_SH.sonar_max_range))
    # Alone, both robots (west of the middle) would take the nearer, west, end.
    for x in (-1200.0, -600.0):
        alone = FrontierExplorer(AMIGO_SH)
        alone.drive(grid, Pose(x, 0.0, 0.0), silent, 0.0)
        assert alone.plan is not None and alone.plan.goal[0] < 0.0
    team = Team()
    a = FrontierExplorer(AMIGO_SH, start_pose=Pose(-1200.0, 0.0, 0.0), team=team)
    b = FrontierExplorer(AMIGO_SH, start_pose=Pose(-600.0, 0.0, 0.0), team=team)
    a.drive(grid, a.pose, silent, 0.0)
    b.drive(grid, b.pose, silent, 0.0)
    assert a.plan is not None and b.plan is not None
    assert a.plan.goal[0] < -2000.0 and b.plan.goal[0] > 2000.0
    # The path east keeps clear of robot a, and the claimed west end is left to a.
    assert np.hypot(*(b.plan.waypoints - [-1200.0, 0.0]).T).min() > AMIGO_SH.radius
    a.drive(grid, a.pose, silent, 1.5)
    assert a.plan is not None and a.plan.goal[0] < -2000.0


def test_a_robot_leaves_a_frontier_nearer_to_a_teammate_to_it() -> None:
    from amigo_env.models import AMIGO_SH

    grid = _corridor(half_cells=43)  # 3 m wide: room to pass a robot
    silent = np.full(AMIGO_SH.sonar_count, float(AMIGO_SH.sonar_max_range))
    team = Team()
    # a plans first, with nothing claimed yet: the west end is nearer to a than the east end,
    # but nearer still to b, so a takes the east end and b the west.
    a = FrontierExplorer(AMIGO_SH, start_pose=Pose(-600.0, 0.0, 0.0), team=team)
    b = FrontierExplorer(AMIGO_SH, start_pose=Pose(-1200.0, 0.0, 0.0), team=team)
    a.drive(grid, a.pose, silent, 0.0)
    assert a.plan is not None and a.plan.goal[0] > 2000.0
    b.drive(grid, b.pose, silent, 0.0)
    assert b.plan is not None and b.plan.goal[0] < -2000.0


def test_a_robot_takes_a_claimed_frontier_when_no_other_is_left() -> None:
    from amigo_env.models import AMIGO_SH

    grid = _corridor(half_cells=43)  # 3 m wide: room to pass a robot
    # Close the east end: a wall across it.
    iy = np.arange(-43, 43)
    for _ in range(3):
        grid.fuse_probability(np.full(iy.size, 85), iy, np.full(iy.size, 0.9))
    silent = np.full(AMIGO_SH.sonar_count, float(AMIGO_SH.sonar_max_range))
    team = Team()
    a = FrontierExplorer(AMIGO_SH, start_pose=Pose(-1000.0, 0.0, 0.0), team=team)
    b = FrontierExplorer(AMIGO_SH, start_pose=Pose(0.0, 0.0, 0.0), team=team)
    a.drive(grid, a.pose, silent, 0.0)
    b.drive(grid, b.pose, silent, 0.0)
    assert a.plan is not None and b.plan is not None and not b.done
    assert a.plan.goal[0] < -2000.0 and b.plan.goal[0] < -2000.0


def test_echoes_of_a_teammate_are_left_out_of_the_map() -> None:
    from amigo_env.models import AMIGO_SH

    team = Team()
    a = FrontierExplorer(AMIGO_SH, start_pose=Pose(0.0, 0.0, 0.0), team=team)
    FrontierExplorer(AMIGO_SH, start_pose=Pose(800.0, 0.0, 0.0), team=team)
    sensor = a.localizer.sensor
    poses = sensor.sonar_world_poses(a.pose.as_array())[0]
    ahead = int(np.argmin(np.abs(poses[:, 2])))  # the transducer facing the teammate
    sonar = np.full(AMIGO_SH.sonar_count, 2500.0)
    sonar[ahead] = 800.0 - AMIGO_SH.radius - poses[ahead, 0]  # the teammate's front
    kept = team.without_teammates(a, sonar)
    assert np.isnan(kept[ahead])
    others = np.arange(AMIGO_SH.sonar_count) != ahead
    assert kept[others].tolist() == sonar[others].tolist()
    assert not sensor.in_range(kept)[ahead]  # no evidence from it


def _narrowed_corridor() -> OccupancyGrid:
    """The 6 m corridor of ``_corridor`` with two obstacles at x -2.3 m that narrow it to a
    420 mm gap: too narrow for the full clearance, wide enough with one block."""
    grid = _corridor()
    ix, iy = np.meshgrid(
        np.arange(-67, -64), np.concatenate([np.arange(-12, -6), np.arange(6, 12)])
    )
    for _ in range(6):
        grid.fuse_probability(ix.ravel(), iy.ravel(), np.full(ix.size, 0.9))
    return grid


@pytest.mark.parametrize("front_mm", [1000.0, 5000.0])
def test_a_narrow_gap_beams_went_through_is_taken_when_much_shorter(front_mm: float) -> None:
    from amigo_env.models import AMIGO_SH

    grid = _narrowed_corridor()
    here = Pose(-1800.0, 0.0, 180.0)
    sweep = np.full(AMIGO_SH.sonar_count, 600.0)
    sweep[2:4] = front_mm  # the front pair: an echo 1 m off, or silent (no echo within reach)

    def goal_x(beams: int) -> float:
        explorer = FrontierExplorer(AMIGO_SH)
        for _ in range(beams):
            # Turned 15 degrees either way, so that a front beam's axis points along the gap.
            for heading in (165.0, 195.0):
                explorer.note_beams(Pose(here.x, here.y, heading), sweep)
        explorer.drive(grid, here, sweep, 0.0)
        assert explorer.plan is not None
        return float(explorer.plan.goal[0])

    # No beam went through the gap: the far, east, end at the full clearance.
    assert goal_x(0) > 2000.0
    # The front beams' axes crossed it twice: the west end through the gap, 3 m nearer.
    assert goal_x(2) < -2000.0


def test_near_echoes_heard_twice_close_the_way_on_the_planning_map() -> None:
    from amigo_env.models import AMIGO_SH

    grid = _corridor()
    here = Pose(-600.0, 0.0, 0.0)
    silent = np.full(AMIGO_SH.sonar_count, float(AMIGO_SH.sonar_max_range))
    # Something the map holds free across the corridor at x -1.5 m, heard from 400 mm.
    # One transducer, its echoes 100 mm apart: one per planning block.
    sweep = silent.copy()
    sweep[2] = 400.0
    poses = [Pose(-1000.0, y, 180.0) for y in np.arange(-400.0, 401.0, 100.0)]

    def goal_x(times: int) -> float:
        explorer = FrontierExplorer(AMIGO_SH)
        for _ in range(times):
            for pose in poses:
                explorer.note_beams(pose, sweep)
        explorer.drive(grid, here, silent, 0.0)
        assert explorer.plan is not None
        return float(explorer.plan.goal[0])

    assert goal_x(0) < -2000.0  # the nearer, west, end
    assert goal_x(1) < -2000.0  # heard once: not yet an obstacle
    assert goal_x(2) > 2000.0  # heard twice: the way west is closed, the east end is next


def test_a_goal_given_up_for_want_of_progress_sends_the_robot_wandering() -> None:
    from amigo_env.models import AMIGO_SH

    grid = _corridor()
    config = ExplorerConfig(stuck_s=8.0, stuck_wander_s=5.0)
    explorer = FrontierExplorer(AMIGO_SH, config)
    silent = np.full(AMIGO_SH.sonar_count, float(AMIGO_SH.sonar_max_range))
    here = Pose(-600.0, 0.0, 180.0)  # facing its goal, held where it stands
    times = np.arange(0.0, 8.55, 0.1)
    for t in times:
        explorer.drive(grid, here, silent, float(t))
    assert len(explorer.set_aside) == 1 and explorer.plan is None
    # Wandering: straight on at cruise speed, no plan, for stuck_wander_s ...
    wander = [explorer.drive(grid, here, silent, 8.6 + t) for t in np.arange(0.0, 4.4, 0.5)]
    assert all(command == (explorer.velocity, 0.0) for command in wander)
    assert explorer.plan is None
    # ... then it plans again, for a goal away from the one given up.
    explorer.drive(grid, here, silent, 14.0)
    assert explorer.plan is not None
    away = np.hypot(*(explorer.plan.goal - explorer.set_aside[0]))
    assert away > config.give_up_radius_mm


def test_the_wall_compass_holds_the_explored_heading() -> None:
    """Office seed 10 (default odometry noise), three minutes of exploring: without the compass
    the estimate's heading drifts with the odometry's wheel mismatch, with it it stays near
    the truth (medians of the last 90 s: 3.7 and 13.1 deg)."""
    errors = {}
    for held in (True, False):
        run = explore_world(
            "office", minutes=3.0, seed=10, config=ExplorerConfig(wall_compass=held)
        )
        estimate, truth = run.paths[0], run.true_paths[0]
        n = min(len(estimate), len(truth))
        error = np.abs((estimate[:n, 3] - truth[:n, 3] + 180.0) % 360.0 - 180.0)
        errors[held] = float(np.median(error[n // 2 :]))
    assert errors[True] < 5.0 and errors[False] > 2.0 * errors[True] + 3.0
    assert FrontierExplorer(get_model("amigo-sh")).slam.compass is not None  # on by default


def test_silent_beams_clear_a_weak_arc_from_the_map_and_keep_a_wall_seen_head_on() -> None:
    model = get_model("amigo-sh")
    localizer = live_localizer(model, SIMULATED_SONAR)
    grid = localizer.long_term
    sensor = localizer.sensor
    # The robot at the origin facing +x; the cells on the axis of its sonar nearest ahead.
    poses = sensor.sonar_world_poses(np.zeros(3))[0]
    x, y, th = poses[np.argmin(np.abs(poses[:, 2]))]

    def on_axis(distance_mm: float) -> tuple[np.ndarray, np.ndarray]:
        rad = np.radians(th)
        return grid.cell_of(
            np.array([x + distance_mm * np.cos(rad)]), np.array([y + distance_mm * np.sin(rad)])
        )

    arc, wall = on_axis(1000.0), on_axis(1800.0)
    grid.fuse(*arc, np.array([0.6]))  # a weak arc of a cone's edge
    grid.fuse(*wall, np.array([4.0]))  # a wall seen head-on many times
    silent = np.full(len(poses), 5000.0)
    map_silent_beams(localizer, Pose(0.0, 0.0, 0.0), silent, ExplorerConfig(silent_range_mm=0))
    assert grid.lookup(*arc)[0][0] > 0.5  # without silent beams the arc stays
    for _ in range(3):
        map_silent_beams(
            localizer, Pose(0.0, 0.0, 0.0), silent, ExplorerConfig(silent_range_mm=2000)
        )
    assert grid.lookup(*arc)[0][0] < FREE_BELOW  # cleared
    assert grid.lookup(*wall)[0][0] > 0.6  # an obstacle for planning still
