"""The pymunk world: placement, contact, stall detection, and the kinematic shortcut."""

from __future__ import annotations

import math

import numpy as np
import pytest

from amigo_env.errors import PlacementError
from amigo_env.models import AMIGO_SH, P3DX_SH
from backends.sim.physics import (
    FREE_MARGIN,
    STALL_TIME,
    WALL_RADIUS,
    Physics,
    RobotBody,
    footprint,
    sonar_circle,
)
from backends.sim.worlds import load_world

CYCLE = 0.1


@pytest.fixture
def physics() -> Physics:
    return Physics(load_world("box").geometry, substeps=5)


def drive(physics: Physics, robot: RobotBody, left: float, right: float, cycles: int) -> None:
    for _ in range(cycles):
        robot.set_setpoints(left, right, True)
        physics.cycle(CYCLE)


@pytest.mark.parametrize("model", [AMIGO_SH, P3DX_SH])
def test_footprint_matches_the_model(model) -> None:
    xs, ys = zip(*footprint(model), strict=True)
    assert max(xs) == model.length_front
    assert min(xs) == -model.length_rear
    assert max(ys) - min(ys) == model.width
    offset, radius = sonar_circle(model)
    assert model.width / 2 < radius < model.length / 2
    assert abs(offset) < model.length / 2


def test_placement_errors_name_the_obstacle(physics: Physics) -> None:
    robot = physics.add_robot(AMIGO_SH, 2000, 2000, 0)
    with pytest.raises(PlacementError, match="another robot"):
        physics.add_robot(AMIGO_SH, 2200, 2100, 1.0)
    with pytest.raises(PlacementError, match="a wall"):
        physics.add_robot(AMIGO_SH, 3900, 1000, 0)
    with pytest.raises(PlacementError, match="outside"):
        physics.add_robot(AMIGO_SH, 5000, 1000, 0)
    with pytest.raises(PlacementError, match="finite"):
        physics.place(robot, math.nan, 0, 0)
    # A failed move leaves the robot where it was.
    with pytest.raises(PlacementError):
        physics.place(robot, 50, 50, 0)
    assert robot.pose == (2000, 2000, 0)
    assert len(physics.robots) == 1
    # Just clear of a wall is fine.
    physics.add_robot(AMIGO_SH, 4000 - WALL_RADIUS - AMIGO_SH.length_front - 1, 1000, 0)


def test_a_free_cycle_is_exact_kinematics_without_the_dynamics(physics: Physics) -> None:
    robot = physics.add_robot(AMIGO_SH, 2000, 2000, 0)
    drive(physics, robot, 100, 200, 20)
    assert physics.dynamic_cycles == 0
    x, y, th = robot.pose
    # Setpoints ramp linearly from 0 over the first cycle, then hold: the arc is exact.
    radius = AMIGO_SH.wheel_base / 2 * 3
    w = 100 / AMIGO_SH.wheel_base
    turned = w * (20 * CYCLE - CYCLE / 2)
    assert th == pytest.approx(turned)
    assert x == pytest.approx(2000 + radius * math.sin(turned), abs=0.5)
    assert y == pytest.approx(2000 + radius * (1 - math.cos(turned)), abs=0.5)


def test_near_a_wall_the_dynamics_take_over_and_agree_with_kinematics(physics: Physics) -> None:
    # Two robots driving the same arc, one close to a wall (but never touching it): both follow
    # the same path to well within a millimetre.
    free = physics.add_robot(AMIGO_SH, 1500, 1500, 0)
    near = physics.add_robot(AMIGO_SH, 1500, 3800, math.pi)
    for _ in range(30):
        free.set_setpoints(150, 150, True)
        near.set_setpoints(150, 150, True)
        physics.cycle(CYCLE)
    assert physics.dynamic_cycles == 30  # the near robot needs the dynamics for the whole world
    assert 1500 - near.pose[0] == pytest.approx(free.pose[0] - 1500, abs=0.5)
    assert near.pose[1] == pytest.approx(3800, abs=0.5)
    assert not near.left_stalled


def test_robot_stops_at_the_wall_with_both_wheels_stalled(physics: Physics) -> None:
    robot = physics.add_robot(AMIGO_SH, 3500, 2000, 0)
    drive(physics, robot, 300, 300, 20)
    assert physics.dynamic_cycles > 0
    front = robot.pose[0] + AMIGO_SH.length_front
    assert front == pytest.approx(4000 - WALL_RADIUS, abs=1.0)
    assert robot.left_stalled and robot.right_stalled
    assert abs(robot.left_vel) < 5 and abs(robot.right_vel) < 5


def test_stall_needs_the_wheel_held_for_the_stall_time(physics: Physics) -> None:
    start = 4000 - WALL_RADIUS - AMIGO_SH.length_front - 0.5
    robot = physics.add_robot(AMIGO_SH, start, 2000, 0)
    robot.set_setpoints(200, 200, True)
    held = 0.0
    while not robot.left_stalled:
        robot.set_setpoints(200, 200, True)
        physics.cycle(CYCLE)
        held += CYCLE
    assert held == pytest.approx(STALL_TIME + CYCLE, abs=CYCLE + 1e-9)


def test_turning_in_place_next_to_a_wall_is_not_a_stall(physics: Physics) -> None:
    robot = physics.add_robot(AMIGO_SH, 2000, 4000 - AMIGO_SH.width / 2 - 25, 0)
    drive(physics, robot, -100, 100, 20)
    assert physics.dynamic_cycles > 0
    assert not (robot.left_stalled or robot.right_stalled)


def test_a_robot_holding_still_is_not_pushed_by_an_equal_one(physics: Physics) -> None:
    pusher = physics.add_robot(AMIGO_SH, 1000, 2000, 0)
    holder = physics.add_robot(AMIGO_SH, 1500, 2000, 0)
    for _ in range(50):
        pusher.set_setpoints(200, 200, True)
        holder.set_setpoints(0, 0, True)
        physics.cycle(CYCLE)
    assert holder.pose[0] == pytest.approx(1500, abs=20)
    assert pusher.left_stalled and pusher.right_stalled


def test_fast_robot_never_passes_through_a_thin_wall() -> None:
    physics = Physics(load_world("room1").geometry, substeps=5)
    # The island (1500..2500 x 1800..3200) lies ahead; drive at the top speed into it.
    robot = physics.add_robot(AMIGO_SH, 900, 2500, 0)
    drive(physics, robot, AMIGO_SH.top_vel, AMIGO_SH.top_vel, 30)
    assert robot.pose[0] + AMIGO_SH.length_front <= 1500 + AMIGO_SH.top_vel * CYCLE / 5


def test_motors_off_coast_to_a_stop_by_friction(physics: Physics) -> None:
    robot = physics.add_robot(AMIGO_SH, 1000, 2000, 0)
    drive(physics, robot, 300, 300, 20)
    x0 = robot.pose[0]
    for _ in range(20):
        robot.set_setpoints(300, 300, False)
        physics.cycle(CYCLE)
    assert robot.pose[0] > x0 + 50  # it rolls on a little
    assert abs(robot.left_vel) < 1e-6  # and stops


def test_circles_follow_the_robots(physics: Physics) -> None:
    a = physics.add_robot(AMIGO_SH, 1000, 1000, 0)
    b = physics.add_robot(AMIGO_SH, 3000, 3000, math.pi / 2)
    circles = Physics.circles([b, a])
    offset, radius = sonar_circle(AMIGO_SH)
    assert np.allclose(circles[0], (3000, 3000 + offset, radius))
    assert np.allclose(circles[1], (1000 + offset, 1000, radius))


def test_free_margin_is_kept_from_other_robots(physics: Physics) -> None:
    a = physics.add_robot(AMIGO_SH, 1000, 2000, 0)
    gap = 2 * a.reach_radius + FREE_MARGIN + 150
    b = physics.add_robot(AMIGO_SH, 1000 + gap, 2000, math.pi)
    a.set_setpoints(0, 0, True)
    b.set_setpoints(0, 0, True)
    physics.cycle(CYCLE)
    assert physics.dynamic_cycles == 0
    # Driving toward each other at 1000 mm/s, 100 mm each a cycle: too close for a free cycle.
    a.set_setpoints(1000, 1000, True)
    b.set_setpoints(1000, 1000, True)
    physics.cycle(CYCLE)
    assert physics.dynamic_cycles == 1


def test_random_driving_never_sinks_into_a_wall() -> None:
    # Kinematic cycles rely on the wall clearance being a true lower bound; dynamic ones on the
    # contact solver. Either way a body may overlap a wall by at most one physics step's travel.
    physics = Physics(load_world("room1").geometry, substeps=5)
    robot = physics.add_robot(AMIGO_SH, 900, 450, math.pi / 2)
    rng = np.random.default_rng(1)
    deepest = 0.0
    for cycle in range(400):
        if cycle % 10 == 0:
            left, right = rng.uniform(-600, 600, 2)
        robot.set_setpoints(left, right, True)
        physics.cycle(CYCLE)
        physics._sync()
        physics.space.reindex_shapes_for_body(robot.body)
        for hit in physics.space.shape_query(robot.shape):
            # pymunk reports an overlap's depth as the contact points' distance.
            depth = max(abs(p.distance) for p in hit.contact_point_set.points)
            deepest = max(deepest, depth)
    assert physics.dynamic_cycles > 20  # it did meet walls
    assert deepest <= 600 * CYCLE / 5 + 1.0
