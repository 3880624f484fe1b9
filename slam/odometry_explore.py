"""``ExploreOdometry-v0``: exploration as a learning problem on a map cheap enough to train on.

``Explore-v0`` runs the full live SLAM every step (continuous localization, a 35 mm map), a few
steps a second: too slow to learn from in minutes. ``ExploreOdometry-v0`` keeps its reward,
100 x the coverage gained (``slam.coverage.CoverageMeter``, the same definition), but maps
each sweep at the odometry pose into a coarse grid (``OdometryMap``: 100 mm cells, the 3 m sonar
model of ``slam.explorer.SIMULATED_SONAR``, no localization) and shows the policy that map as
range-like features along rays around the robot: how far the ground is known free, and whether
what ends it is a wall or unknown ground (a frontier).

``PolicyExplorer`` runs a policy trained on it on a robot (``Robot.run_behaviour``,
``slam.explore.explore_world(behaviour="policy")``): the same observation, built from the
robot's own state and its own odometry map, while the live SLAM maps for the measurement, as
for frontier exploration and the avoid behaviour. Units: mm, degrees, seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from amigo_env import commands as cmd
from amigo_env.envs.rows import StateRows, observe_robot
from amigo_env.models import RobotModel
from amigo_env.state import Pose, RobotState
from slam.coverage import CoverageMeter
from slam.explorer import SIMULATED_SONAR, ExplorerConfig, ExplorerSlam
from slam.frontier import FREE_BELOW, OCCUPIED_ABOVE
from slam.grid import OccupancyGrid, check_positive
from slam.localization import LocalizationConfig
from slam.sensor_model import SonarModel
from slam.wrapper import odometry_origin, robot_model_of

COLLISION_OPTIONS: dict[str, Any] = {"collision_penalty": 20.0, "terminate_on_collision": False}
"""The wander task's options in ``ExploreOdometry-v0``: a step with a collision costs 20 (a fifth
of covering the whole world), and the episode goes on."""

Policy = Callable[[np.ndarray], np.ndarray]
"""A policy: an observation of ``ExploreOdometry-v0`` in, an action (left, right in [-1, 1]) out."""


class OdometryMap:
    """A coarse occupancy grid fused from every sweep at the odometry pose, and its ray features.

    Args:
        model: the robot (sonar poses, radius).
        cell_mm: grid cell size (mm).
        rays: how many rays the features look along, evenly spaced from straight ahead
            counter-clockwise.
        reach_mm: how far a ray looks (mm from the robot's centre).
        sensor_options: keyword arguments of ``SonarModel`` (``SIMULATED_SONAR`` by default).

    Raises:
        ValueError: a non-positive cell size or reach, fewer than 4 rays, or a reach not
            beyond the robot's radius.
    """

    def __init__(
        self,
        model: RobotModel,
        *,
        cell_mm: float = 100.0,
        rays: int = 24,
        reach_mm: float = 4000.0,
        sensor_options: dict[str, float] | None = None,
    ) -> None:
        check_positive(cell_mm, "cell_mm")
        check_positive(reach_mm, "reach_mm")
        if not (isinstance(rays, int) and rays >= 4):
            raise ValueError(f"rays must be an integer >= 4, got {rays!r}")
        if reach_mm <= model.radius + cell_mm:
            raise ValueError(
                f"reach_mm must exceed the robot's radius plus a cell "
                f"({model.radius + cell_mm:g} mm), got {reach_mm!r}"
            )
        options = SIMULATED_SONAR if sensor_options is None else sensor_options
        self.sensor = SonarModel.from_robot(model, cell_mm=cell_mm, **options)
        self.cell_mm = float(cell_mm)
        self.rays, self.reach_mm = rays, float(reach_mm)
        # Samples along each ray every half cell, from just outside the robot's body.
        self._distances = np.arange(model.radius + cell_mm / 2.0, reach_mm, cell_mm / 2.0)
        self._angles = np.radians(360.0 * np.arange(rays) / rays)
        self.grid = OccupancyGrid(self.cell_mm)

    @property
    def feature_count(self) -> int:
        """Entries of ``features``: two per ray."""
        return 2 * self.rays

    def reset(self) -> None:
        """An empty map."""
        self.grid = OccupancyGrid(self.cell_mm)

    def fuse(self, pose: np.ndarray, sonar_mm: np.ndarray) -> None:
        """Fuse one sweep (ranges in mm) taken at ``pose`` (x mm, y mm, th deg)."""
        ix, iy, evidence = self.sensor.evidence(
            np.asarray(pose, dtype=np.float64)[None], np.asarray(sonar_mm, dtype=np.float64)[None]
        )
        self.grid.fuse(ix, iy, evidence)

    def features(self, pose: np.ndarray) -> np.ndarray:
        """Per ray, in the order of ``rays``: the distance to the first sample that is not known
        free, over ``reach_mm`` (1 where the whole ray is free), then whether that sample is
        unknown rather than an obstacle (1, a frontier; 0 for an obstacle or a free ray).
        ``(2 * rays,)`` float32 in [0, 1]."""
        x, y, th = (float(v) for v in pose)
        heading = self._angles + math.radians(th)
        px = x + np.cos(heading)[:, None] * self._distances
        py = y + np.sin(heading)[:, None] * self._distances
        p, known = self.grid.lookup(*self.grid.cell_of(px, py))
        free = known & (p < FREE_BELOW)
        blocked = known & (p > OCCUPIED_ABOVE)
        ended = ~free
        first = np.argmax(ended, axis=1)
        any_end = ended[np.arange(self.rays), first]
        distance = np.where(any_end, self._distances[first] / self.reach_mm, 1.0)
        unknown = any_end & ~blocked[np.arange(self.rays), first]
        return np.concatenate([distance, unknown]).astype(np.float32)


class OdometryExplore(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Exploration on an odometry map: the coverage reward, and the map as ray features.

    ## Description

    The wrapped ``amigo_env`` env (``wander`` in a simulated world) drives the robot; every
    step its sweep is fused at its odometry pose into an ``OdometryMap``, and the reward is
    ``coverage_reward`` times the share of the world's reachable free space that map learnt
    as free in the step (``CoverageMeter`` in the episode's odometry frame), plus the wrapped
    task's ``collision`` term.

    ## Action Space

    The wrapped env's: ``Box(-1, 1, (2,))``, left and right wheel speed x ``vel_max``.

    ## Observation Space

    ``Box((n + 2 * rays,), float32)``: the wrapped env's ``n`` entries (sonar / 5000, wheel
    speeds / ``vel_max``, stall flags), then ``OdometryMap.features``: per ray (ray 0 ahead,
    counter-clockwise) the distance along it to the first cell not known free / ``reach_mm``
    ([0, 1]), then per ray 1 where that cell is unknown ground, 0 for an obstacle or a ray
    free to its end ({0, 1}).

    ## Rewards

    ``explore = coverage_reward * (coverage now - coverage before)`` and ``collision`` (the
    wrapped task's, -20 in a step a motor stalls, ``COLLISION_OPTIONS``), in
    ``info["reward_terms"]``; covering the whole reachable free space earns
    ``coverage_reward``. ``info["coverage"]`` is the coverage
    so far (a fraction).

    ## Starting State, Episode End

    The wrapped env's: a random free pose; the registration's time limit (1000 steps, 100 s)
    ends the episode (a collision does not, with ``COLLISION_OPTIONS``).

    ## Arguments

    - ``env``: an ``amigo_env`` env of a simulated world (``env.unwrapped.world``).
    - ``cell_mm``, ``rays``, ``reach_mm``, ``sensor_options``: the ``OdometryMap``'s.
    - ``coverage_reward``: reward for covering all of the world's free space.

    ## Version History

    - v0: initial version.

    Raises:
        ValueError: a non-positive reward, bad map arguments, or an env without a simulated
            world or ``amigo_env`` robot model.
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        cell_mm: float = 100.0,
        rays: int = 24,
        reach_mm: float = 4000.0,
        coverage_reward: float = 100.0,
        sensor_options: dict[str, float] | None = None,
    ) -> None:
        if not (math.isfinite(coverage_reward) and coverage_reward > 0):
            raise ValueError(f"coverage_reward must be a positive number, got {coverage_reward!r}")
        model = robot_model_of(env)
        if getattr(env.unwrapped, "world", None) is None:
            raise ValueError(
                f"OdometryExplore measures coverage on the simulated world's geometry; {env} has "
                "no world (a real robot)"
            )
        gym.utils.RecordConstructorArgs.__init__(
            self,
            cell_mm=cell_mm,
            rays=rays,
            reach_mm=reach_mm,
            coverage_reward=coverage_reward,
            sensor_options=sensor_options,
        )
        gym.Wrapper.__init__(self, env)
        self.map = OdometryMap(
            model, cell_mm=cell_mm, rays=rays, reach_mm=reach_mm, sensor_options=sensor_options
        )
        self.coverage_reward = float(coverage_reward)
        inner = env.observation_space
        assert isinstance(inner, spaces.Box)
        count = self.map.feature_count
        self.observation_space = spaces.Box(
            np.concatenate([inner.low, np.zeros(count, dtype=np.float32)]),
            np.concatenate([inner.high, np.ones(count, dtype=np.float32)]),
            dtype=np.float32,
        )
        self.coverage_meter: CoverageMeter | None = None
        """The episode's coverage meter (the world in the episode's odometry frame)."""
        self._coverage = 0.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        frame = odometry_origin(info["odometry_pose"], info["true_pose"])
        # The episode's world (randomised worlds change it).
        world = self.env.unwrapped.world  # type: ignore[attr-defined]
        self.coverage_meter = CoverageMeter(world, self.map.cell_mm, frame=frame)
        self.map.reset()
        observation, self._coverage = self._update(observation, info)
        info["coverage"] = self._coverage
        return observation, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        observation, _, terminated, truncated, info = self.env.step(action)
        before = self._coverage
        observation, self._coverage = self._update(observation, info)
        terms = {
            "explore": self.coverage_reward * (self._coverage - before),
            "collision": float(info.get("reward_terms", {}).get("collision", 0.0)),
        }
        info["reward_terms"] = terms
        info["coverage"] = self._coverage
        return observation, float(sum(terms.values())), terminated, truncated, info

    def _update(self, observation: np.ndarray, info: dict[str, Any]) -> tuple[np.ndarray, float]:
        """The observation with the map features, and the coverage, after fusing the sweep."""
        if self.coverage_meter is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        pose = _as_array(info["odometry_pose"])
        self.map.fuse(pose, info["sonar_mm"])
        features = self.map.features(pose)
        coverage = self.coverage_meter(self.map.grid)
        return np.concatenate([observation, features]).astype(np.float32), coverage


def make_odometry_explore_env(
    *,
    cell_mm: float = 100.0,
    rays: int = 24,
    reach_mm: float = 4000.0,
    coverage_reward: float = 100.0,
    sensor_options: dict[str, float] | None = None,
    **env_kwargs: Any,
) -> gym.Env:
    """The ``amigo_env/ExploreOdometry-v0`` environment: the wander env (``AmigoEnv``, same
    arguments, in the simulator) in ``OdometryExplore``.

    By default (``task_options=COLLISION_OPTIONS``) a collision costs 20 a step and does not end
    the episode: the robot has to back off, as it must when it explores a world
    (``PolicyExplorer``), where no episode ends."""
    from amigo_env.envs.core import AmigoEnv

    env_kwargs.setdefault("task", "wander")
    env_kwargs.setdefault("task_options", COLLISION_OPTIONS)
    env = AmigoEnv(**env_kwargs)
    try:
        return OdometryExplore(
            env,
            cell_mm=cell_mm,
            rays=rays,
            reach_mm=reach_mm,
            coverage_reward=coverage_reward,
            sensor_options=sensor_options,
        )
    except BaseException:
        env.close()
        raise


class PolicyExplorer:
    """A policy trained on ``ExploreOdometry-v0`` as a robot behaviour, with the live SLAM.

    Each robot cycle it fuses the sweep into its own ``OdometryMap`` at the odometry pose, builds
    the env's observation from the robot's state (``amigo_env.envs.rows.observe_robot`` and the
    map features) and drives the wheels with the policy's action; a ``ContinuousLocalizer``
    maps the same sweeps, in the frame of ``start_pose``, for the coverage measured (``grid``):
    the live SLAM of frontier exploration (``slam.explorer.ExplorerSlam``).

    Args:
        model: the robot.
        policy: observation in, action out (``lambda o: sb3_model.predict(o, True)[0]``).
        start_pose: the robot's start pose in the map frame (mm, mm, deg).
        cell_mm: the live SLAM map's cell size (mm).
        localization: the live SLAM's parameters (``LocalizationConfig()`` by default).
        sensor_options: the live SLAM's ``SonarModel`` options (``SIMULATED_SONAR`` by default).
        map_options: the ``OdometryMap``'s arguments, as the policy was trained with.
    """

    def __init__(
        self,
        model: RobotModel,
        policy: Policy,
        *,
        start_pose: Pose | None = None,
        cell_mm: float = 35.0,
        localization: LocalizationConfig | None = None,
        sensor_options: dict[str, float] | None = None,
        map_options: dict[str, Any] | None = None,
    ) -> None:
        self.model = model
        self.policy = policy
        self.map = OdometryMap(model, **(map_options or {}))
        self.slam = ExplorerSlam(
            model,
            ExplorerConfig(),
            SIMULATED_SONAR if sensor_options is None else sensor_options,
            start_pose=start_pose,
            cell_mm=cell_mm,
            localization=localization,
        )
        self.path: list[Pose] = []
        """The estimated pose of every cycle (map frame)."""
        self.done = False
        """Never set: a policy explores until stopped."""
        self._common = np.zeros((1, model.sonar_count + 4))

    @property
    def grid(self) -> OccupancyGrid:
        """The live SLAM's long-term map (the map frame)."""
        return self.slam.grid

    def observation(self, state: RobotState) -> np.ndarray:
        """Fuse ``state``'s sweep into the odometry map; the env's observation of ``state``."""
        odometry = state.pose.as_array()
        self.map.fuse(odometry, state.sonar)
        observe_robot(StateRows.of(state), self.model, self._common)
        return np.concatenate([self._common[0], self.map.features(odometry)]).astype(np.float32)

    def __call__(self, state: RobotState) -> tuple[cmd.Command, ...]:
        odometry = state.pose.as_array()
        self.path.append(self.slam.update(odometry, np.asarray(state.sonar, dtype=np.float64)))
        action = np.clip(np.asarray(self.policy(self.observation(state)), dtype=np.float64), -1, 1)
        left, right = action.reshape(2) * self.model.vel_max
        return (cmd.vel2(float(left), float(right)),)


def _as_array(pose: Any) -> np.ndarray:
    return pose.as_array() if isinstance(pose, Pose) else np.asarray(pose, dtype=np.float64)
