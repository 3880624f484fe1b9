"""The robot's onboard motion controller (ARCOS/AmigoSH semantics), independent of any simulator.

A ``Firmware`` is fed ``Command``s and advanced in time steps (the simulator uses one robot cycle)
with the robot's odometry pose; each step it returns the wheel-speed setpoints the motors should
reach by the end of the step, ramping linearly from the previous ones. Translation and
rotation are separate channels, as on the robot: VEL and MOVE drive the translation channel, RVEL,
HEAD and DHEAD the rotation channel, VEL2 both (until VEL or RVEL takes one back). Speeds are
clamped by the current maxima (SETV/SETRV, bounded by the model's absolute maxima) and changed no
faster than the configured acceleration and deceleration (SETA/SETRA).

The simulator and the served simulator both use this class, so every command's meaning lives here.
Units: mm, mm/s, mm/s^2, degrees, deg/s, deg/s^2, seconds.
"""

from __future__ import annotations

import math

from amigo_env.models import RobotModel
from amigo_env.state import normalize_deg
from backends.commands import Command, Op

ESTOP_DECEL = 5000.0
"""Translational deceleration of an emergency stop (mm/s^2): a halt within a cycle or two."""

ESTOP_ROT_DECEL = 2000.0
"""Rotational deceleration of an emergency stop (deg/s^2)."""

MOVE_DONE_MM = 1.0
"""A MOVE is done once the remaining distance is below this (mm)."""

HEADING_DONE_DEG = 1.0
"""A HEAD/DHEAD is done once the heading error is below this (deg)."""

_MOTION_OPS = frozenset({Op.VEL, Op.RVEL, Op.VEL2, Op.MOVE, Op.HEAD, Op.DHEAD, Op.STOP})


def _ramp(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """Move ``current`` toward ``target`` by at most ``accel*dt`` when speeding up, ``decel*dt``
    when slowing down; a change of sign first slows down to zero."""
    if current == target:
        return target
    if current * target < 0.0 or abs(target) < abs(current):
        step = decel * dt
        if current > target:
            new = current - step
            floor = target if current * target >= 0.0 else 0.0
            return max(new, floor)
        new = current + step
        ceiling = target if current * target >= 0.0 else 0.0
        return min(new, ceiling)
    step = accel * dt
    if target > current:
        return min(current + step, target)
    return max(current - step, target)


def _approach_speed(remaining: float, decel: float, dt: float) -> float:
    """The highest speed (>= 0) from which the robot can still stop within ``remaining`` (> 0).

    Discrete braking: one more step at speed v, then decelerating at ``decel`` one step at a time,
    covers about ``1.5 v dt + v^2 / (2 decel)``; solved for v. Near the target this tends to
    ``remaining / (1.5 dt)``, so the robot creeps in without overshooting.
    """
    lead = 1.5 * dt
    return decel * (math.sqrt(lead * lead + 2.0 * remaining / decel) - lead)


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


class Firmware:
    """Motion controller of one robot.

    Attributes:
        model: the robot description (limits, wheel base, watchdog time).
        vel_max / rot_vel_max: current maximum speeds (mm/s, deg/s), set by SETV/SETRV.
        accel / decel: translational acceleration and deceleration (mm/s^2), set by SETA.
        rot_accel / rot_decel: rotational acceleration and deceleration (deg/s^2), set by SETRA.
        motors_enabled: ENABLE state; disabled motors coast to a stop and follow no setpoint.
        sonar_enabled: SONAR state.
        vel / rot_vel: the current (acceleration-limited) setpoints (mm/s, deg/s).
        watchdog_tripped: no command arrived for ``model.watchdog`` seconds; the robot stops and
            resumes toward its setpoints on the next command.
        estopped: an ESTOP holds the robot until the next motion command.
    """

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self._half_base_rad = model.wheel_base / 2.0 * math.pi / 180.0  # mm per deg of rotation
        self.reset()

    def reset(self) -> None:
        """Power-on state: stopped, enabled, FLASH default limits, odometry reference at 0."""
        model = self.model
        self.vel_max = model.vel_max
        self.rot_vel_max = model.rot_vel_max
        self.accel = model.accel
        self.decel = model.decel
        self.rot_accel = model.rot_accel
        self.rot_decel = model.rot_decel
        self.motors_enabled = True
        self.sonar_enabled = True
        self.vel = 0.0
        self.rot_vel = 0.0
        self.watchdog_tripped = False
        self.estopped = False
        self._since_command = 0.0
        # Translation channel: "vel" (hold _vel_target) or "move" (_move_left mm to go).
        self._trans_mode = "vel"
        self._vel_target = 0.0
        self._move_left = 0.0
        self._move_fresh = False  # the travel up to the next update came before the MOVE
        # Rotation channel: "vel" (hold _rot_target) or "head" (servo to _heading_target deg).
        self._rot_mode = "vel"
        self._rot_target = 0.0
        self._heading_target = 0.0
        self._heading_pending: float | None = None  # DHEAD waits for the next pose
        self.move_done = True
        self.heading_done = True
        self._last_pose = (0.0, 0.0, 0.0)

    # ----------------------------------------------------------------- commands
    def command(self, cmd: Command) -> None:
        """Accept one command; its effect starts at the next ``update``."""
        op = cmd.op
        self._since_command = 0.0
        self.watchdog_tripped = False
        if op in _MOTION_OPS:
            self.estopped = False
        if op is Op.VEL:
            self._set_translation(_clamp(cmd.arg, self.vel_max))
        elif op is Op.RVEL:
            self._set_rotation(_clamp(cmd.arg, self.rot_vel_max))
        elif op is Op.VEL2:
            left = _clamp(cmd.args[0], self.vel_max)
            right = _clamp(cmd.args[1], self.vel_max)
            self._set_translation((left + right) / 2.0)
            self._set_rotation((right - left) / 2.0 / self._half_base_rad)
        elif op is Op.MOVE:
            self._trans_mode = "move"
            self._move_left = cmd.arg
            self._move_fresh = True
            self.move_done = False
        elif op is Op.HEAD:
            self._start_heading(normalize_deg(cmd.arg))
        elif op is Op.DHEAD:
            self._start_heading(None)
            self._heading_pending = cmd.arg
        elif op is Op.STOP:
            self._set_translation(0.0)
            self._set_rotation(0.0)
        elif op is Op.ESTOP:
            self._set_translation(0.0)
            self._set_rotation(0.0)
            self.estopped = True
        elif op is Op.SETV:
            self.vel_max = min(cmd.arg, self.model.top_vel)
        elif op is Op.SETRV:
            self.rot_vel_max = min(cmd.arg, self.model.top_rot_vel)
        elif op is Op.SETA:
            if cmd.arg > 0:
                self.accel = cmd.arg
            else:
                self.decel = -cmd.arg
        elif op is Op.SETRA:
            if cmd.arg > 0:
                self.rot_accel = cmd.arg
            else:
                self.rot_decel = -cmd.arg
        elif op is Op.ENABLE:
            self.motors_enabled = cmd.arg == 1.0
        elif op is Op.SONAR:
            self.sonar_enabled = cmd.arg == 1.0
        elif op is Op.SETO:
            self._last_pose = (0.0, 0.0, 0.0)
            if self._rot_mode == "head":
                self.heading_done = True
                self._rot_mode = "vel"
                self._rot_target = 0.0
        # PULSE only feeds the watchdog.

    def keep_alive(self) -> None:
        """Feed the watchdog without a command (a client that pulses every cycle, as ARIA does)."""
        self._since_command = 0.0

    def _set_translation(self, target: float) -> None:
        self._trans_mode = "vel"
        self._vel_target = target
        self.move_done = True

    def _set_rotation(self, target: float) -> None:
        self._rot_mode = "vel"
        self._rot_target = target
        self._heading_pending = None
        self.heading_done = True

    def _start_heading(self, target: float | None) -> None:
        self._rot_mode = "head"
        self._heading_pending = None
        if target is not None:
            self._heading_target = target
        self.heading_done = False

    # ----------------------------------------------------------------- control loop
    def update(self, dt: float, pose: tuple[float, float, float]) -> tuple[float, float]:
        """Advance the controller by ``dt`` seconds.

        Args:
            dt: time step (s).
            pose: the robot's raw odometry pose (x mm, y mm, th deg), measured at the step's start.

        Returns:
            (left, right) wheel-speed setpoints (mm/s) for this step.
        """
        x, y, th = pose
        last_x, last_y, _ = self._last_pose
        self._last_pose = pose
        self._since_command += dt
        if self._since_command > self.model.watchdog:
            self.watchdog_tripped = True

        # Translation target.
        if self._trans_mode == "move":
            if self._move_fresh:
                self._move_fresh = False
            else:
                rad = math.radians(th)
                self._move_left -= (x - last_x) * math.cos(rad) + (y - last_y) * math.sin(rad)
            left = self._move_left
            if abs(left) < MOVE_DONE_MM:
                self.move_done = True
            # The position servo stays on after the move is done, holding the robot there.
            speed = min(self.vel_max, _approach_speed(abs(left), self.decel, dt))
            vel_target = math.copysign(speed, left)
        else:
            vel_target = self._vel_target

        # Rotation target.
        if self._heading_pending is not None:
            self._heading_target = normalize_deg(th + self._heading_pending)
            self._heading_pending = None
        if self._rot_mode == "head":
            error = normalize_deg(self._heading_target - th)
            if abs(error) < HEADING_DONE_DEG:
                self.heading_done = True
            speed = min(self.rot_vel_max, _approach_speed(abs(error), self.rot_decel, dt))
            rot_target = math.copysign(speed, error)
        else:
            rot_target = self._rot_target

        decel, rot_decel = self.decel, self.rot_decel
        if self.estopped:
            decel, rot_decel = max(decel, ESTOP_DECEL), max(rot_decel, ESTOP_ROT_DECEL)
        if self.watchdog_tripped or self.estopped or not self.motors_enabled:
            vel_target = rot_target = 0.0
        self.vel = _ramp(self.vel, vel_target, self.accel, decel, dt)
        self.rot_vel = _ramp(self.rot_vel, rot_target, self.rot_accel, rot_decel, dt)
        diff = self.rot_vel * self._half_base_rad
        return self.vel - diff, self.vel + diff
