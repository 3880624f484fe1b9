"""Exploring a simulated world and measuring it (``amigo explore``, ``benchmarks/exploration.py``).

``explore_world`` runs robots in a lock-step ``SimWorld`` through the Robot API (``Robot.explore``
for frontier exploration, the thesis's avoid behaviour with the same live SLAM as the baseline,
or a policy trained on ``ExploreOdometry-v0``, ``slam.odometry_explore.PolicyExplorer``) and
samples the coverage (``slam.coverage``) over robot time. Units: mm, degrees, seconds.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from amigo_env import commands as cmd
from amigo_env.behaviours import Avoid
from amigo_env.models import RobotModel, get_model
from amigo_env.robot import Robot
from amigo_env.state import Pose, RobotState
from backends.sim.backend import SimWorld
from backends.sim.world import World
from backends.sim.worlds import load_world
from slam.coverage import CoverageMeter
from slam.explorer import (
    SIMULATED_SONAR,
    ExplorerConfig,
    ExplorerSlam,
    FrontierExplorer,
    Team,
)
from slam.frontier import FREE_BELOW
from slam.grid import OccupancyGrid
from slam.localization import LocalizationConfig
from slam.odometry_explore import PolicyExplorer
from slam.offline import show_grid

if TYPE_CHECKING:
    from slam.odometry_explore import Policy

log = logging.getLogger(__name__)

BEHAVIOURS = ("frontier", "avoid", "policy")
"""What ``explore_world`` can run: frontier exploration, the avoid behaviour (the baseline), or a
learnt policy (``policy=``)."""


class MappedAvoid:
    """The avoid behaviour (``amigo_env.behaviours.Avoid``) with the same live SLAM as the
    explorer (``slam.explorer.ExplorerSlam``, as ``config`` sets it up): the baseline exploration
    is measured against."""

    def __init__(
        self,
        model: RobotModel,
        velocity: float,
        *,
        start_pose: Pose | None = None,
        cell_mm: float = 35.0,
        localization: LocalizationConfig | None = None,
        sensor_options: dict[str, float] | None = None,
        config: ExplorerConfig | None = None,
    ) -> None:
        self.config = ExplorerConfig() if config is None else config
        self.slam = ExplorerSlam(
            model,
            self.config,
            sensor_options or {},
            start_pose=start_pose,
            cell_mm=cell_mm,
            localization=localization,
        )
        self._avoid = Avoid(model, velocity=velocity, turn_rate=min(40.0, model.rot_vel_max))
        self.path: list[Pose] = []
        self.done = False

    @property
    def grid(self) -> OccupancyGrid:
        return self.slam.grid

    def __call__(self, state: RobotState) -> tuple[cmd.Command, ...]:
        odometry = state.pose.as_array()
        self.path.append(self.slam.update(odometry, np.asarray(state.sonar, dtype=np.float64)))
        vel, rot_vel = self._avoid(state.sonar)
        return cmd.vel(vel), cmd.rot_vel(rot_vel)


@dataclass
class ExplorationRun:
    """One exploration of a simulated world.

    Attributes:
        world: the world.
        behaviour: ``frontier`` or ``avoid``.
        grid: the map at the end (the merged map of several robots), in the world frame.
        times: robot time of every coverage sample (s).
        coverage: the coverage at those times (fractions).
        paths: per robot, ``(n, 4)`` estimated poses a cycle: time (s), x, y (mm), th (deg).
        true_paths: per robot, the true poses of the same cycles, ``(n, 4)``.
        finished_s: the robot time at which every robot had finished exploring, or None.
        seconds: wall time of the run (s).
        truth: the coverage meter, whose cells are the free space counted.
    """

    world: World
    behaviour: str
    grid: OccupancyGrid
    times: np.ndarray
    coverage: np.ndarray
    paths: list[np.ndarray]
    true_paths: list[np.ndarray]
    finished_s: float | None
    seconds: float
    truth: CoverageMeter = field(repr=False)

    @property
    def final_coverage(self) -> float:
        return float(self.coverage[-1])

    def time_to(self, fraction: float) -> float | None:
        """The first sampled robot time (s) the coverage reached ``fraction``, or None."""
        hit = np.nonzero(self.coverage >= fraction)[0]
        return float(self.times[hit[0]]) if len(hit) else None

    def distance_m(self) -> float:
        """The distance the robots drove in all (m, true paths)."""
        return float(
            sum(np.hypot(*np.diff(p[:, 1:3], axis=0).T).sum() for p in self.true_paths) / 1000.0
        )

    def pose_error(self) -> dict[str, float]:
        """The estimate's error over every cycle of every robot: the median and the largest
        position error (mm) and heading error (deg)."""
        position, heading = [], []
        for estimate, truth in zip(self.paths, self.true_paths, strict=True):
            n = min(len(estimate), len(truth))
            position.append(np.hypot(*(estimate[:n, 1:3] - truth[:n, 1:3]).T))
            heading.append(np.abs((estimate[:n, 3] - truth[:n, 3] + 180.0) % 360.0 - 180.0))
        mm, deg = np.concatenate(position), np.concatenate(heading)
        return {
            "position_mm_median": float(np.median(mm)),
            "position_mm_max": float(mm.max()),
            "heading_deg_median": float(np.median(deg)),
            "heading_deg_max": float(deg.max()),
        }

    def metrics(self) -> dict[str, Any]:
        """The run's figures, for ``metrics.json``."""
        return {
            "world": self.world.name,
            "behaviour": self.behaviour,
            "robots": len(self.paths),
            "robot_time_s": float(self.times[-1]),
            "coverage": self.final_coverage,
            "coverage_curve": {
                "time_s": [round(float(t), 3) for t in self.times],
                "coverage": [round(float(c), 5) for c in self.coverage],
            },
            "time_to_coverage_s": {f"{f:.2f}": self.time_to(f) for f in (0.5, 0.8, 0.9, 0.95)},
            "free_precision": self.truth.free_precision(self.grid),
            "pose_error": self.pose_error(),
            "finished_s": self.finished_s,
            "distance_m": self.distance_m(),
            "free_cells": self.truth.cells,
            "cell_mm": self.truth.cell_mm,
            "wall_seconds": self.seconds,
        }


def start_poses(
    world: World, count: int, model: RobotModel, spacing_mm: float = 800.0
) -> list[Pose]:
    """``count`` start poses: the world's own, then free ones about ``spacing_mm`` from it.

    Raises:
        ValueError: no free pose near the start for every robot.
    """
    poses = [world.start_pose]
    home = world.start_pose
    need = model.radius + 200.0
    for ring in (1.0, 1.5, 2.0, 3.0):
        for k in range(12):
            if len(poses) == count:
                return poses
            angle = math.radians(home.th + 180.0 + 30.0 * k)
            x = home.x + ring * spacing_mm * math.cos(angle)
            y = home.y + ring * spacing_mm * math.sin(angle)
            candidate = Pose(x, y, home.th)
            apart = all(candidate.distance_to(p) >= spacing_mm * 0.9 for p in poses)
            if apart and world.geometry.clearance((x, y)) >= need:
                poses.append(candidate)
    if len(poses) < count:
        raise ValueError(f"world {world.name!r}: no room for {count} robots near its start")
    return poses


def explore_world(
    world: str | World,
    *,
    behaviour: str = "frontier",
    robots: int = 1,
    minutes: float = 10.0,
    seed: int = 0,
    model: str = "amigo-sh",
    config: ExplorerConfig | None = None,
    velocity: float | None = None,
    sample_s: float = 5.0,
    stop_at: float | None = None,
    sensor_reach_mm: float = 3000.0,
    policy: Policy | None = None,
    odometry: str = "default",
    localization: LocalizationConfig | None = None,
) -> ExplorationRun:
    """Explore a simulated world for ``minutes`` of robot time (lock-step, as fast as it runs).

    Args:
        world: a built-in world name, a map file or a ``World``.
        behaviour: ``frontier`` (``Robot.explore``), ``avoid`` (the baseline) or ``policy``
            (``policy`` on ``ExploreOdometry-v0``'s observation).
        robots: how many robots explore (frontier only); their start poses are known, so their
            maps merge into one (``slam.explorer.Team``).
        minutes: robot time (min).
        seed: seeds the simulator's noise.
        model: the robot model.
        config: the explorer's parameters (``ExplorerConfig()``); the avoid behaviour maps
            silent beams as its ``silent_range_mm`` and ``silent_half_angle_deg`` say.
        velocity: cruise speed (mm/s); the explorer's by default, for avoid too.
        sample_s: coverage sample period (s of robot time).
        stop_at: end early once the coverage reaches this fraction.
        sensor_reach_mm: the live SLAM's sonar reach (``SonarModel``'s ``in_range_mm`` and
            ``model_range_mm``). The thesis's 1000 mm suits the real AmigoBot's sonar; with it
            free space farther than 1 m from every wall is never seen (a third of room2).
        policy: the policy of ``behaviour="policy"`` (``slam.odometry_explore.Policy``).
        odometry: the simulator's odometry noise preset (a key of
            ``backends.sim.odometry.ODOMETRY_PRESETS``).
        localization: the live SLAM's parameters (``LocalizationConfig()`` by default);
            ``LocalizationConfig(enabled=False)`` maps from odometry alone (with
            ``odometry="none"`` nearly the true pose: the wheels still slip where a robot
            scrapes a wall).

    Raises:
        ValueError: a bad behaviour, robot count, time or sample period, or a policy missing
            or given for another behaviour.
    """
    if behaviour not in BEHAVIOURS:
        raise ValueError(f"behaviour must be one of {BEHAVIOURS}, got {behaviour!r}")
    if not (isinstance(robots, int) and robots >= 1):
        raise ValueError(f"robots must be an integer >= 1, got {robots!r}")
    if behaviour != "frontier" and robots != 1:
        raise ValueError(f"behaviour {behaviour!r} runs one robot, got robots={robots}")
    if (policy is None) == (behaviour == "policy"):
        raise ValueError(f"a policy goes with behaviour='policy' only, got {behaviour!r}")
    if not (math.isfinite(minutes) and minutes > 0):
        raise ValueError(f"minutes must be a positive number, got {minutes!r}")
    if not (math.isfinite(sample_s) and sample_s > 0):
        raise ValueError(f"sample_s must be a positive number, got {sample_s!r}")
    config = ExplorerConfig() if config is None else config
    if velocity is not None:
        config = ExplorerConfig(**{**config.__dict__, "velocity": velocity})
    world = load_world(world, seed=seed)
    sensor = {**SIMULATED_SONAR, "in_range_mm": sensor_reach_mm, "model_range_mm": sensor_reach_mm}
    meter = CoverageMeter(world)
    started = time.perf_counter()
    with SimWorld(world, seed=seed, odometry=odometry) as sim:
        poses = start_poses(world, robots, get_model(model))
        fleet = [Robot(sim.add_robot(model, pose=pose)) for pose in poses]
        team = Team() if robots > 1 else None
        agents: list[FrontierExplorer | MappedAvoid | PolicyExplorer] = []
        for robot, pose in zip(fleet, poses, strict=True):
            if behaviour == "frontier":
                explorer = FrontierExplorer(
                    robot.model,
                    config,
                    localization=localization,
                    start_pose=pose,
                    sensor_options=sensor,
                    team=team,
                )
                robot.run_behaviour(explorer)
                agents.append(explorer)
            elif policy is not None:
                learnt = PolicyExplorer(robot.model, policy, start_pose=pose, sensor_options=sensor)
                robot.run_behaviour(learnt)
                agents.append(learnt)
            else:
                agent = MappedAvoid(
                    robot.model,
                    config.velocity,
                    start_pose=pose,
                    localization=localization,
                    sensor_options=sensor,
                    config=config,
                )
                robot.run_behaviour(agent)
                agents.append(agent)
        grid_of = (lambda: team.grid) if team is not None else (lambda: agents[0].grid)
        times, values = [0.0], [0.0]
        true_paths: list[list[tuple[float, ...]]] = [[] for _ in fleet]
        finished: float | None = None
        cycle = fleet[0].model.sip_cycle
        steps = max(1, round(sample_s / cycle))
        total = round(minutes * 60.0 / cycle)
        done_cycles = 0
        while done_cycles < total:
            for _ in range(min(steps, total - done_cycles)):
                fleet[0].sleep(cycle * 1000.0)
                for robot, path in zip(fleet, true_paths, strict=True):
                    state = robot.snapshot()
                    assert state.true_pose is not None
                    path.append((state.time, *state.true_pose))
            done_cycles += min(steps, total - done_cycles)
            times.append(done_cycles * cycle)
            values.append(meter(grid_of()))
            if finished is None and all(a.done for a in agents):
                finished = times[-1]
                log.info("%s: exploration finished at %.0f s", world.name, finished)
            if stop_at is not None and values[-1] >= stop_at:
                break
            if finished is not None and times[-1] - finished >= 30.0:
                break  # every robot stands still: the map changes no more
        for robot in fleet:
            robot.disconnect()
    paths = [
        np.array([(t, *pose) for (t, *_), pose in zip(truth, agent.path, strict=False)])
        for truth, agent in zip(true_paths, agents, strict=True)
    ]
    return ExplorationRun(
        world=world,
        behaviour=behaviour,
        grid=grid_of(),
        times=np.array(times),
        coverage=np.array(values),
        paths=paths,
        true_paths=[np.array(p) for p in true_paths],
        finished_s=finished,
        seconds=time.perf_counter() - started,
        truth=meter,
    )


def plot_map(run: ExplorationRun, out: Path, title: str | None = None) -> Path:
    """Write the final map as a PNG: axes in metres (world frame), the estimated and true paths
    of every robot, the free space not mapped as free shaded, and a legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from amigo_env.colours import ESTIMATE, GOAL, OTHER_ROBOTS, TRUE_PATH, mpl

    grid = run.grid
    fig, ax = plt.subplots(figsize=(7, 7), dpi=120)
    extent = show_grid(ax, grid)
    # The true free space the map does not know as free.
    p, known = grid.lookup(run.truth.ix, run.truth.iy)
    missed = ~(known & (p < FREE_BELOW))
    missing = np.zeros(grid.shape, dtype=bool)
    r, c = run.truth.iy[missed] - grid.iy0, run.truth.ix[missed] - grid.ix0
    ok = (r >= 0) & (r < grid.shape[0]) & (c >= 0) & (c < grid.shape[1])
    missing[r[ok], c[ok]] = True
    ax.imshow(
        np.flipud(np.ma.masked_where(~missing, missing)),
        cmap=ListedColormap([mpl(GOAL)]),
        alpha=0.35,
        extent=extent,
        origin="upper",
        interpolation="nearest",
    )
    shade = mpl(GOAL)
    handles: list[Any] = [
        Patch(facecolor=(shade[0], shade[1], shade[2], 0.35), label="free space not mapped")
    ]
    for k, (estimate, truth) in enumerate(zip(run.paths, run.true_paths, strict=True)):
        colour = ESTIMATE if k == 0 else OTHER_ROBOTS[(k - 1) % len(OTHER_ROBOTS)]
        name = f"robot {k + 1} " if len(run.paths) > 1 else ""
        if len(truth):
            (line,) = ax.plot(
                truth[:, 1] / 1000.0,
                truth[:, 2] / 1000.0,
                "-",
                color=mpl(TRUE_PATH),
                lw=0.8,
                alpha=0.6,
                label=f"{name}true path",
            )
            handles.append(line)
        if len(estimate):
            (line,) = ax.plot(
                estimate[:, 1] / 1000.0,
                estimate[:, 2] / 1000.0,
                "-",
                color=mpl(colour),
                lw=1.0,
                label=f"{name}estimated path",
            )
            handles.append(line)
    wx0, wy0, wx1, wy1 = (v / 1000.0 for v in run.world.geometry.bounds)
    ax.set_xlim(wx0 - 0.3, wx1 + 0.3)
    ax.set_ylim(wy0 - 0.3, wy1 + 0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        title
        or f"{run.world.name}, {run.behaviour}: coverage {run.final_coverage:.0%} "
        f"after {run.times[-1] / 60:.1f} min"
    )
    ax.legend(
        handles=handles,
        loc="upper right",
        fontsize=7,
        title="black occupied, white free, grey unknown",
        title_fontsize=7,
    )
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


class CoverageCurve(Protocol):
    """Coverage over robot time: an ``ExplorationRun``, or one read back from a benchmark's
    JSON."""

    times: np.ndarray
    coverage: np.ndarray


def plot_coverage(
    curves: Mapping[str, Sequence[CoverageCurve]],
    out: Path,
    title: str,
    target: float | None = None,
) -> Path:
    """Write coverage over robot time as a PNG: per label the median of its runs (a line) and
    their range (shaded), and the ``target`` coverage as a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from amigo_env.colours import ESTIMATE, GOAL, ODOMETRY_PATH, OTHER_ROBOTS, TEXT, mpl

    colours = [ESTIMATE, ODOMETRY_PATH, GOAL, *OTHER_ROBOTS]
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    for (label, runs), colour in zip(curves.items(), colours, strict=False):
        end = min(run.times[-1] for run in runs)
        grid_s = np.linspace(0.0, end, 200)
        values = np.array([np.interp(grid_s, run.times, run.coverage) for run in runs])
        ax.plot(grid_s / 60.0, np.median(values, axis=0) * 100.0, color=mpl(colour), label=label)
        if len(runs) > 1:
            ax.fill_between(
                grid_s / 60.0,
                values.min(axis=0) * 100.0,
                values.max(axis=0) * 100.0,
                color=mpl(colour),
                alpha=0.2,
            )
    if target is not None:
        ax.axhline(target * 100.0, color=mpl(TEXT), ls="--", lw=0.8, label=f"{target:.0%} target")
    ax.set_xlabel("robot time (min)")
    ax.set_ylabel("coverage (% of the reachable free space)")
    ax.set_ylim(0, 100)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out
