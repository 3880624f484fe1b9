"""Rigid-body dynamics of differential-drive robots among static walls (pymunk).

Each robot is a dynamic polygon of its model's footprint, driven the way pymunk's "tank" example
drives a top-down vehicle: a kinematic *control body* moves at the wheel setpoints' body velocity,
and a pivot joint and a gear joint with limited force and torque drag the robot along with it. The
joints model the motors' traction: walls (static, infinitely strong) stop the robot, and a weak
pair of joints to the ground models rolling friction, so a robot whose motors hold still cannot be
pushed by an equal one, while one whose motors are off can. After each step the *actual* wheel
travel is derived from the body's real motion; a wheel that turns much slower than commanded for
a while is stalled, as a blocked motor is on the real robot.

Each robot cycle the wheel setpoints ramp linearly from the previous cycle's to this cycle's. A
cycle in which no robot can touch a wall or another robot (a conservative bound from the wall
clearance and the speeds) is one exact kinematic step: with nothing to collide with, pymunk would
follow the setpoints exactly, so the dynamics are skipped. Otherwise the cycle is made of physics
substeps at the configured rate, small enough that no robot passes through a wall at top speed.

Units: mm, kg, seconds, radians (pymunk works in whatever units it is given).
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

# The property wrappers of pymunk's Body and Space cost several times what the C calls they wrap
# do; the per-step calls go to the C library directly.
from pymunk._chipmunk import lib as _cp

from amigo_env.errors import PlacementError
from amigo_env.models import RobotModel
from backends.sim.geometry import Geometry

WALL_RADIUS = 1.0
"""Half-thickness of the physical walls (mm); the sonar sees the segment's centre line."""

TRACTION_ACCEL = 10_000.0
"""Largest linear acceleration the motors can give the robot's own mass (mm/s^2): their push."""

TRACTION_ROT_ACCEL = 100.0
"""Largest angular acceleration the motors can give the robot's own inertia (rad/s^2)."""

FRICTION_ACCEL = 300.0
"""Rolling friction (mm/s^2): slows a robot whose motors are off, and opposes being pushed."""

FRICTION_ROT_ACCEL = 3.0
"""Rotational rolling friction (rad/s^2)."""

STALL_RATIO = 0.5
"""A wheel turning slower than this fraction of its commanded speed is being held back."""

STALL_MIN_SPEED = 20.0
"""Commanded wheel speeds below this (mm/s) never count as a stall."""

STALL_TIME = 0.2
"""How long a wheel must be held back before its stall flag is set (s)."""

FREE_MARGIN = 20.0
"""Distance (mm) a kinematic cycle keeps from walls and robots beyond the worst-case reach."""

_CORNER = 0.35
"""Fraction of the half-width cut off each footprint corner (the AmigoBot's body is rounded)."""


def footprint(model: RobotModel) -> list[tuple[float, float]]:
    """The body outline as a convex octagon in the robot frame (mm, x forward, axle at 0)."""
    front, rear, half = model.length_front, -model.length_rear, model.width / 2.0
    cut = _CORNER * half
    return [
        (front, -half + cut),
        (front, half - cut),
        (front - cut, half),
        (rear + cut, half),
        (rear, half - cut),
        (rear, -half + cut),
        (rear + cut, -half),
        (front - cut, -half),
    ]


def sonar_circle(model: RobotModel) -> tuple[float, float]:
    """How other robots' sonar see this one: (centre's forward offset from the axle, radius), mm.

    A circle halfway between the half-width and the half-length of the body.
    """
    offset = (model.length_front - model.length_rear) / 2.0
    radius = (model.width / 2.0 + model.length / 2.0) / 2.0
    return offset, radius


class RobotBody:
    """One robot in the physics world.

    Its true pose is kept here (``pose``) and pushed to the pymunk body only when a cycle needs the
    dynamics, so kinematic cycles cost no pymunk calls at all.

    Attributes:
        model: the robot description.
        reach_radius: radius (mm) of the circle around the axle that holds the whole footprint.
        left_vel / right_vel: actual wheel speeds over the last step (mm/s).
        travel: the actual (left, right) wheel travel (mm) of each step of the last cycle.
        left_stalled / right_stalled: the wheel has been held back for ``STALL_TIME``.
    """

    def __init__(self, space: pymunk.Space, model: RobotModel) -> None:
        self.model = model
        self._half_base = model.wheel_base / 2.0
        vertices = footprint(model)
        self.reach_radius = max(math.hypot(x, y) for x, y in vertices)
        moment = pymunk.moment_for_poly(model.mass, vertices)
        self.body = pymunk.Body(model.mass, moment)
        self.shape = pymunk.Poly(self.body, vertices)
        self.shape.friction = 0.3
        self.control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self._pivot = pymunk.PivotJoint(self.control, self.body, (0.0, 0.0), (0.0, 0.0))
        self._pivot.max_bias = 0.0  # velocity matching only: no pull back to the control body
        self._gear = pymunk.GearJoint(self.control, self.body, 0.0, 1.0)
        self._gear.max_bias = 0.0
        # Friction: the same velocity constraints toward the ground (at rest), but weak.
        ground = space.static_body
        friction = pymunk.PivotJoint(ground, self.body, (0.0, 0.0), (0.0, 0.0))
        friction.max_bias = 0.0
        friction.max_force = model.mass * FRICTION_ACCEL
        rot_friction = pymunk.GearJoint(ground, self.body, 0.0, 1.0)
        rot_friction.max_bias = 0.0
        rot_friction.max_force = moment * FRICTION_ROT_ACCEL
        self.parts: tuple[pymunk.Body | pymunk.Shape | pymunk.Constraint, ...] = (
            self.body,
            self.shape,
            self.control,
            self._pivot,
            self._gear,
            friction,
            rot_friction,
        )
        self._drive_force = model.mass * TRACTION_ACCEL
        self._drive_torque = moment * TRACTION_ROT_ACCEL
        self._body_ptr = self.body._body
        self._control_ptr = self.control._body
        self.enabled = True
        self._set_traction(True)
        self._clear_x = self._clear_y = math.nan  # where the wall clearance was last measured
        self._clearance = 0.0
        self.place(0.0, 0.0, 0.0)

    def _set_traction(self, enabled: bool) -> None:
        self.enabled = enabled
        # Motors off: the wheels roll freely, only friction acts.
        self._pivot.max_force = self._drive_force if enabled else 0.0
        self._gear.max_force = self._drive_torque if enabled else 0.0

    @property
    def pose(self) -> tuple[float, float, float]:
        """True pose (x mm, y mm, th rad unwrapped) at the end of the last cycle."""
        return self._x, self._y, self._th

    def place(self, x: float, y: float, th: float) -> None:
        """Put the robot at rest at (x mm, y mm, th rad); clears setpoints and stall state."""
        self._x, self._y, self._th = x, y, th
        self._left_from = self._right_from = 0.0
        self._left_to = self._right_to = 0.0
        self.travel: list[tuple[float, float]] = []
        self.left_vel = self.right_vel = 0.0
        self.left_stalled = self.right_stalled = False
        self._left_held = self._right_held = 0.0
        self._left_cmd = self._right_cmd = 0.0
        self._w_next = 0.0
        self._pending = (0.0, 0.0)
        self.sync()

    def sync(self) -> None:
        """Push the true pose and the motion about to happen to the pymunk bodies."""
        body, control = self._body_ptr, self._control_ptr
        _cp.cpBodySetPosition(body, (self._x, self._y))
        _cp.cpBodySetAngle(body, self._th)
        # pymunk moves a body with the velocity solved in the previous step: give it the velocity
        # of the first substep's setpoint, as if it had been driving in substeps all along.
        v = (self._left_from + self._right_from) / 2.0
        w = (self._right_from - self._left_from) / (2.0 * self._half_base)
        velocity = (v * math.cos(self._th), v * math.sin(self._th))
        _cp.cpBodySetVelocity(body, velocity)
        _cp.cpBodySetAngularVelocity(body, w)
        _cp.cpBodySetVelocity(control, velocity)
        _cp.cpBodySetAngularVelocity(control, w)
        self._left_cmd, self._right_cmd = self._left_from, self._right_from
        self._w_next = w

    def set_setpoints(self, left: float, right: float, enabled: bool) -> None:
        """The wheel speeds (mm/s) the firmware asks for at the end of the coming cycle."""
        self._left_from, self._right_from = self._left_to, self._right_to
        self._left_to, self._right_to = left, right
        if enabled != self.enabled:
            self._set_traction(enabled)

    def reach(self, cycle: float) -> float:
        """The farthest (mm) any point of the body can travel in the coming cycle."""
        speed = max(
            abs(self._left_from), abs(self._right_from), abs(self._left_to), abs(self._right_to)
        )
        return speed * cycle

    def moving_freely(self) -> bool:
        """The robot follows its setpoints without dynamics: motors on, or off and at rest."""
        if self.enabled:
            return True
        # Motors off, it coasts until friction stops it (exactly: the joint's impulse is clamped).
        return self.left_vel == self.right_vel == 0.0

    def clear_of_walls(self, geometry: Geometry, cycle: float) -> bool:
        """No wall within reach in the coming cycle (measuring the clearance only when needed)."""
        need = self.reach_radius + self.reach(cycle) + FREE_MARGIN + WALL_RADIUS
        moved = math.hypot(self._x - self._clear_x, self._y - self._clear_y)
        if not self._clearance - moved >= need:  # also true for a NaN distance
            self._clearance = geometry.clearance((self._x, self._y))
            self._clear_x, self._clear_y = self._x, self._y
            moved = 0.0
        return self._clearance - moved >= need

    def kinematic_cycle(self, cycle: float) -> None:
        """Follow the ramped setpoints exactly for one cycle (nothing within reach).

        A robot with its motors off is at rest here (see ``moving_freely``) and stays so.
        """
        left = right = 0.0
        if self.enabled:
            left = (self._left_from + self._left_to) / 2.0 * cycle
            right = (self._right_from + self._right_to) / 2.0 * cycle
        ds = (left + right) / 2.0
        dth = (right - left) / (2.0 * self._half_base)
        mid = self._th + dth / 2.0
        self._x += ds * math.cos(mid)
        self._y += ds * math.sin(mid)
        self._th += dth
        self.travel = [(left, right)]
        self.left_vel, self.right_vel = left / cycle, right / cycle
        self._left_held = self._right_held = 0.0
        self.left_stalled = self.right_stalled = False

    def drive(self, fraction: float, dt: float) -> None:
        """Set the control body for the substep centred at ``fraction`` of the cycle."""
        left = self._left_from + (self._left_to - self._left_from) * fraction
        right = self._right_from + (self._right_to - self._right_from) * fraction
        v = (left + right) / 2.0
        w = (right - left) / (2.0 * self._half_base)
        # These velocities move the robot in the step after the coming one (see ``sync``); head
        # along that step's mid heading, so its chord matches the arc the wheels drive.
        mid = self._th + self._w_next * dt + w * dt / 2.0
        self._w_next = w
        _cp.cpBodySetVelocity(self._control_ptr, (v * math.cos(mid), v * math.sin(mid)))
        _cp.cpBodySetAngularVelocity(self._control_ptr, w)
        self._pending = (left, right)

    def measure(self, dt: float) -> None:
        """Read the body's motion over the step just taken: wheel travel, speeds, stall flags."""
        position = _cp.cpBodyGetPosition(self._body_ptr)
        x, y = position.x, position.y
        th = _cp.cpBodyGetAngle(self._body_ptr)
        dx, dy, dth = x - self._x, y - self._y, th - self._th
        self._x, self._y, self._th = x, y, th
        mid = th - dth / 2.0
        ds = dx * math.cos(mid) + dy * math.sin(mid)
        turn = dth * self._half_base
        left = ds - turn
        right = ds + turn
        self.travel.append((left, right))
        self.left_vel, self.right_vel = left / dt, right / dt
        # This step moved with the setpoints of the previous ``drive``.
        self._left_held = _held(self._left_cmd, self.left_vel, self._left_held, dt)
        self._right_held = _held(self._right_cmd, self.right_vel, self._right_held, dt)
        self._left_cmd, self._right_cmd = self._pending
        self.left_stalled = self._left_held >= STALL_TIME
        self.right_stalled = self._right_held >= STALL_TIME


def _held(command: float, actual: float, held: float, dt: float) -> float:
    """Time (s) a wheel has been held back, after one more step."""
    if abs(command) < STALL_MIN_SPEED:
        return 0.0
    if actual * math.copysign(1.0, command) < STALL_RATIO * abs(command):
        return held + dt
    return 0.0


class Physics:
    """A pymunk space with the world's walls and any number of robots.

    Args:
        geometry: the static walls.
        substeps: physics steps per robot cycle when a cycle needs the dynamics.
    """

    def __init__(self, geometry: Geometry, substeps: int) -> None:
        self.geometry = geometry
        self.substeps = substeps
        self.space = pymunk.Space()
        self.space.iterations = 10
        static = self.space.static_body
        walls = [
            pymunk.Segment(static, (s[0], s[1]), (s[2], s[3]), WALL_RADIUS)
            for s in geometry.segments
        ]
        for wall in walls:
            wall.friction = 0.3
        self.space.add(*walls)
        self.robots: list[RobotBody] = []
        self._synced = True
        self.dynamic_cycles = 0
        """Cycles that needed the dynamics (the rest were kinematic)."""

    def add_robot(self, model: RobotModel, x: float, y: float, th: float) -> RobotBody:
        """Add a robot at (x mm, y mm, th rad).

        Raises:
            PlacementError: the pose is outside the walls' bounds or the body overlaps a wall or
                another robot.
        """
        robot = RobotBody(self.space, model)
        self.space.add(*robot.parts)
        self.robots.append(robot)
        try:
            self.place(robot, x, y, th)
        except PlacementError:
            self.remove_robot(robot)
            raise
        return robot

    def remove_robot(self, robot: RobotBody) -> None:
        self.space.remove(*robot.parts)
        self.robots.remove(robot)

    def place(self, robot: RobotBody, x: float, y: float, th: float) -> None:
        """Move a robot to (x mm, y mm, th rad), at rest.

        Raises:
            PlacementError: as for ``add_robot``; the robot then stays where it was.
        """
        if not all(math.isfinite(v) for v in (x, y, th)):
            raise PlacementError(f"robot pose must be finite, got ({x}, {y}, {th})")
        xmin, ymin, xmax, ymax = self.geometry.bounds
        if len(self.geometry.segments) and not (xmin <= x <= xmax and ymin <= y <= ymax):
            raise PlacementError(
                f"robot pose ({x:.0f}, {y:.0f}) mm is outside the world "
                f"[{xmin:.0f}, {xmax:.0f}] x [{ymin:.0f}, {ymax:.0f}] mm"
            )
        self._sync()
        old = robot.pose
        robot.place(x, y, th)
        self.space.reindex_shapes_for_body(robot.body)
        hits = [h for h in self.space.shape_query(robot.shape) if h.shape is not robot.shape]
        if hits:
            robot.place(*old)
            self.space.reindex_shapes_for_body(robot.body)
            on_robot = any(h.shape.body is not self.space.static_body for h in hits)
            raise PlacementError(
                f"a {robot.model.name} at ({x:.0f} mm, {y:.0f} mm, {math.degrees(th):.0f} deg) "
                f"would overlap {'another robot' if on_robot else 'a wall'}"
            )

    def _sync(self) -> None:
        if not self._synced:
            for robot in self.robots:
                robot.sync()
            self._synced = True

    def _free(self, cycle: float) -> bool:
        """No robot can touch a wall or another robot in the coming cycle."""
        robots = self.robots
        for robot in robots:
            if not (robot.moving_freely() and robot.clear_of_walls(self.geometry, cycle)):
                return False
        if len(robots) == 1:
            return True
        for i, a in enumerate(robots):
            ax, ay, _ = a.pose
            reach_a = a.reach_radius + a.reach(cycle) + FREE_MARGIN
            for b in robots[i + 1 :]:
                bx, by, _ = b.pose
                if math.hypot(ax - bx, ay - by) < reach_a + b.reach_radius + b.reach(cycle):
                    return False
        return True

    def cycle(self, cycle: float) -> None:
        """Advance one robot cycle of ``cycle`` seconds, with each robot's setpoints set."""
        if self._free(cycle):
            for robot in self.robots:
                robot.kinematic_cycle(cycle)
            self._synced = False
            return
        self._sync()
        self.dynamic_cycles += 1
        n = self.substeps
        dt = cycle / n
        robots = self.robots
        space = self.space._space
        for robot in robots:
            robot.travel = []
        for k in range(n):
            fraction = (k + 0.5) / n
            for robot in robots:
                robot.drive(fraction, dt)
            _cp.cpSpaceStep(space, dt)
            for robot in robots:
                robot.measure(dt)

    @staticmethod
    def circles(robots: list[RobotBody]) -> np.ndarray:
        """Robots as sonar circles, in the order given: ``(n, 3)`` x mm, y mm, radius mm."""
        out = np.empty((len(robots), 3))
        for i, robot in enumerate(robots):
            offset, radius = sonar_circle(robot.model)
            x, y, th = robot.pose
            out[i] = (x + offset * math.cos(th), y + offset * math.sin(th), radius)
        return out
