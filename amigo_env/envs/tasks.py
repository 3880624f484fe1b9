"""Tasks: what an episode asks of the robot (extra observations, reward, termination).

One environment class (``amigo_env.envs.core.AmigoEnv``) runs every task; a task only sees robot
states (odometry, sonar, stall flags), so the same reward is computed in the simulator and on the
real robot. Rewards are sums of named terms, reported in ``info["reward_terms"]``.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar, NamedTuple

import numpy as np

from amigo_env.errors import ConfigError
from amigo_env.models import RobotModel
from amigo_env.state import Pose, RobotState, normalize_deg


class Transition(NamedTuple):
    """What happened during one env step, as a task needs it.

    Attributes:
        before / after: robot states at the start and the end of the step.
        dt: robot time of the step (s).
        collided: a motor stalled during the step (the robot pushed against something).
        model: the robot.
    """

    before: RobotState
    after: RobotState
    dt: float
    collided: bool
    model: RobotModel

    @property
    def forward_mm(self) -> float:
        """Displacement along the starting heading (mm, by odometry; negative when reversing)."""
        rad = math.radians(self.before.pose.th)
        dx = self.after.pose.x - self.before.pose.x
        dy = self.after.pose.y - self.before.pose.y
        return math.cos(rad) * dx + math.sin(rad) * dy

    @property
    def turn_deg(self) -> float:
        """Heading change (deg, by odometry)."""
        return normalize_deg(self.after.pose.th - self.before.pose.th)


@dataclass(frozen=True)
class Feature:
    """One observation entry: its name, physical unit, scaling and bounds (for the docs)."""

    name: str
    unit: str
    scaling: str
    low: float
    high: float


@dataclass
class Task(abc.ABC):
    """Base of the tasks; subclasses are dataclasses whose fields are the task's options."""

    name: ClassVar[str]

    @classmethod
    def from_options(cls, options: Mapping[str, Any] | None) -> Task:
        """Build the task from its options, naming any unknown key."""
        options = dict(options or {})
        valid = [f.name for f in fields(cls)]
        unknown = sorted(set(options) - set(valid))
        if unknown:
            raise ConfigError(
                f"unknown option {unknown[0]!r} for task {cls.name!r}; valid options: {valid}"
            )
        return cls(**options)

    def features(self, model: RobotModel) -> list[Feature]:
        """The task's observation entries, appended after the common ones."""
        return []

    def reset(  # noqa: B027  (tasks without episode state keep this)
        self, rng: np.random.Generator, state: RobotState, model: RobotModel, world: Any | None
    ) -> None:
        """Start an episode from ``state``; ``world`` is the simulator world where known."""

    def observe(self, state: RobotState, model: RobotModel) -> tuple[float, ...]:
        """The task's observation entries for ``state``."""
        return ()

    @abc.abstractmethod
    def evaluate(self, step: Transition) -> tuple[dict[str, float], bool]:
        """The step's reward terms and whether the episode terminated."""

    def info(self, state: RobotState) -> dict[str, Any]:
        """Task-specific ``info`` entries."""
        return {}

    def evaluate_rows(
        self, motion: np.ndarray, collided: np.ndarray, dt: float, model: RobotModel
    ) -> tuple[dict[str, np.ndarray], np.ndarray] | None:
        """``evaluate`` for many robots at once, where the task can: ``motion`` holds each
        robot's ``(forward_mm, turn_deg)`` of the step; returns per-row reward terms and
        terminations (equal to ``evaluate``'s), or None for a task that needs the states."""
        return None


def _check_non_negative(task: Task, *names: str) -> None:
    for name in names:
        value = getattr(task, name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{task.name} option {name} must be finite and >= 0, got {value!r}")


@dataclass
class Wander(Task):
    """Drive as far and as smoothly as possible without hitting anything.

    Reward per step (``v_max`` the model's ``vel_max``, ``w_max`` its ``rot_vel_max``, ``dt`` the
    step time)::

        progress  = progress_weight * forward_mm / (v_max * dt)      (-1..1; reversing costs)
        turning   = -turn_weight * |turn_deg| / (w_max * dt)          (0..-turn_weight)
        collision = -collision_penalty if a motor stalled this step

    Attributes:
        progress_weight: weight of the forward progress term.
        turn_weight: weight of the rotation penalty (smooth driving).
        collision_penalty: charged once per step with a collision.
        terminate_on_collision: end the episode at the first collision (the thesis's programs
            run until a motor stalls).
    """

    name: ClassVar[str] = "wander"
    progress_weight: float = 1.0
    turn_weight: float = 0.1
    collision_penalty: float = 10.0
    terminate_on_collision: bool = True

    def __post_init__(self) -> None:
        _check_non_negative(self, "progress_weight", "turn_weight", "collision_penalty")

    def evaluate(self, step: Transition) -> tuple[dict[str, float], bool]:
        model = step.model
        terms = {
            "progress": self.progress_weight * step.forward_mm / (model.vel_max * step.dt),
            "turning": -self.turn_weight * abs(step.turn_deg) / (model.rot_vel_max * step.dt),
            "collision": -self.collision_penalty if step.collided else 0.0,
        }
        return terms, step.collided and self.terminate_on_collision

    def evaluate_rows(
        self, motion: np.ndarray, collided: np.ndarray, dt: float, model: RobotModel
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        terms = {
            "progress": self.progress_weight * motion[:, 0] / (model.vel_max * dt),
            "turning": -self.turn_weight * np.abs(motion[:, 1]) / (model.rot_vel_max * dt),
            "collision": np.where(collided, -self.collision_penalty, 0.0),
        }
        return terms, collided & self.terminate_on_collision


GOAL_TRIES = 200
"""Free poses drawn to find a goal in the distance range (known worlds)."""

GOAL_CLEARANCE = 1.5
"""Goal clearance from walls, in robot radii."""


@dataclass
class GoalNav(Task):
    """Reach a goal position given in the robot's odometry frame, using sonar and odometry.

    The goal is drawn at the start of each episode at a distance in
    ``[goal_min_mm, goal_max_mm]`` and any bearing from the start pose (in the simulator, only
    where the robot fits). Reward per step::

        progress  = progress_weight * (d_before - d_after) / (v_max * dt)
        turning   = -turn_weight * |turn_deg| / (w_max * dt)
        collision = -collision_penalty if a motor stalled this step
        success   = success_bonus when the odometry distance to the goal <= goal_tolerance_mm

    Attributes:
        goal_min_mm / goal_max_mm: range of goal distances from the start (mm). Only the goal's
            position counts; its heading is 0.
        goal_tolerance_mm: reaching distance (mm, by odometry).
        progress_weight, turn_weight, collision_penalty: as in :class:`Wander`.
        success_bonus: paid once, when the goal is reached (the episode terminates).
        terminate_on_collision: end the episode at the first collision.
    """

    name: ClassVar[str] = "goalnav"
    goal_min_mm: float = 500.0
    goal_max_mm: float = 3000.0
    goal_tolerance_mm: float = 200.0
    progress_weight: float = 1.0
    turn_weight: float = 0.05
    collision_penalty: float = 10.0
    success_bonus: float = 10.0
    terminate_on_collision: bool = True

    def __post_init__(self) -> None:
        _check_non_negative(
            self,
            "goal_min_mm",
            "goal_tolerance_mm",
            "progress_weight",
            "turn_weight",
            "collision_penalty",
            "success_bonus",
        )
        if not (math.isfinite(self.goal_max_mm) and self.goal_max_mm >= self.goal_min_mm):
            raise ValueError(
                f"goalnav goal_max_mm must be finite and >= goal_min_mm ({self.goal_min_mm}), "
                f"got {self.goal_max_mm!r}"
            )
        self.goal = Pose()
        self.goal_world: Pose | None = None

    def features(self, model: RobotModel) -> list[Feature]:
        return [
            Feature("goal_distance", "mm", f"/ {self.goal_max_mm:g}, clipped", 0.0, 1.0),
            Feature("goal_bearing_sin", "-", "sin of the goal bearing (CCW from heading)", -1, 1),
            Feature("goal_bearing_cos", "-", "cos of the goal bearing", -1.0, 1.0),
        ]

    def reset(
        self, rng: np.random.Generator, state: RobotState, model: RobotModel, world: Any | None
    ) -> None:
        start_true = state.true_pose
        if world is None or start_true is None:
            distance = rng.uniform(self.goal_min_mm, self.goal_max_mm)
            bearing = rng.uniform(-math.pi, math.pi)
            local = Pose(distance * math.cos(bearing), distance * math.sin(bearing), 0.0)
            goal = state.pose.compose(local)
            self.goal = Pose(goal.x, goal.y, 0.0)
            self.goal_world = None
            return
        # In a known world, draw goals in the free space the robot can reach and keep the first
        # in the distance range (else the draw nearest to it).
        best: tuple[float, Pose] | None = None
        for _ in range(GOAL_TRIES):
            candidate = world.sample_free_pose(rng, GOAL_CLEARANCE * model.radius)
            distance = start_true.distance_to(candidate)
            miss = max(self.goal_min_mm - distance, distance - self.goal_max_mm, 0.0)
            if best is None or miss < best[0]:
                best = (miss, Pose(candidate.x, candidate.y, 0.0))
            if miss == 0.0:
                break
        assert best is not None
        self.goal_world = best[1]
        goal = state.pose.compose(self.goal_world.relative_to(start_true))
        self.goal = Pose(goal.x, goal.y, 0.0)

    def _polar(self, state: RobotState) -> tuple[float, float]:
        local = self.goal.relative_to(state.pose)
        return math.hypot(local.x, local.y), math.atan2(local.y, local.x)

    def observe(self, state: RobotState, model: RobotModel) -> tuple[float, ...]:
        distance, bearing = self._polar(state)
        return min(distance / self.goal_max_mm, 1.0), math.sin(bearing), math.cos(bearing)

    def evaluate(self, step: Transition) -> tuple[dict[str, float], bool]:
        model = step.model
        before, _ = self._polar(step.before)
        after, _ = self._polar(step.after)
        reached = after <= self.goal_tolerance_mm
        terms = {
            "progress": self.progress_weight * (before - after) / (model.vel_max * step.dt),
            "turning": -self.turn_weight * abs(step.turn_deg) / (model.rot_vel_max * step.dt),
            "collision": -self.collision_penalty if step.collided else 0.0,
            "success": self.success_bonus if reached else 0.0,
        }
        return terms, reached or (step.collided and self.terminate_on_collision)

    def info(self, state: RobotState) -> dict[str, Any]:
        distance, bearing = self._polar(state)
        info: dict[str, Any] = {
            "goal_pose": self.goal,
            "goal_distance_mm": distance,
            "goal_bearing_deg": math.degrees(bearing),
            "is_success": distance <= self.goal_tolerance_mm,
        }
        if self.goal_world is not None and state.true_pose is not None:
            info["goal_true_pose"] = self.goal_world
            info["goal_true_distance_mm"] = state.true_pose.distance_to(self.goal_world)
        return info


TASKS: dict[str, type[Task]] = {task.name: task for task in (Wander, GoalNav)}
"""Task name -> class."""


def make_task(name: str, options: Mapping[str, Any] | None = None) -> Task:
    """The task registered as ``name``, built from its options."""
    try:
        cls = TASKS[name]
    except KeyError:
        raise ConfigError(f"unknown task {name!r}; valid tasks: {sorted(TASKS)}") from None
    return cls.from_options(options)
