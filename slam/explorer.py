"""Frontier-based exploration (Yamauchi 1997) on the live sonar SLAM map, as a robot behaviour.

``FrontierExplorer`` is a behaviour for ``Robot.run_behaviour`` (``robot.explore()`` starts one):
each robot cycle it feeds the sweep and the odometry pose to a ``ContinuousLocalizer`` (the same
live SLAM ``SlamObservation`` runs) and drives towards the nearest frontier it can reach on the
long-term map, from the estimated pose:

- the live SLAM (``ExplorerSlam``) holds the estimate's heading to the building's axes from the
  walls the sonars trace (``wall_compass``: ``slam.rectilinear.AxisCompass``) and marks the
  cones of beams that heard no echo within reach empty
  (``silent_range_mm``, ``map_silent_beams``), which clears the arcs that echoes from wall ends
  and door posts at the edge of other cones drew across doors and corridors, where the
  thesis's sensor model, which learns nothing from such a beam, leaves them for good;
- planning runs on a coarser copy of the map (``plan_cell_mm``): a block is an obstacle if any
  of its cells is likely occupied, free if at least half of its cells are known free, unknown
  otherwise, so that single cells the sonar cones missed do not make frontiers of their own;
- blocks along sonar beams that heard no echo count as free for planning (in an open area no
  reading is in range and the map would never grow), and so do the blocks the robot stood on;
- the goals are the traversable blocks (``clearance_mm`` from every obstacle) within
  ``frontier_reach_mm`` of a frontier block (a free block beside an unknown one), and the path
  is the shortest 8-connected one to the nearest goal (``slam.frontier.path_to_nearest``);
- the path may also pass one block from obstacles through blocks that the axes of two or more
  beams crossed short of their echo, or within ``SILENT_AXIS_MM`` of a beam that heard no echo:
  a reading is the nearest echo in the cone, so its axis was clear up to it, while the cone's
  arc spreads the echo over the cone's whole width and, seen from the side, narrows a 1 m door
  to a gap that no path with the full clearance fits through; such a path is taken where no
  other reaches a goal, or where it is ``NARROW_DETOUR_MM`` shorter;
- an echo nearer than ``NEAR_ECHO_MM``, heard twice in a block, makes it an obstacle for
  planning whatever the map says (a wall seen at grazing angles is mapped with holes);
- where that fails too, obstacle blocks that the axes of ``OPEN_BEAMS`` beams crossed head-on
  (``HEAD_ON_DEG``) short of their echo are no obstacles: a wall mapped a second time from a
  wrong pose estimate, or the arc of an echo from the edge of a cone, drawn across a door or a
  corridor (an axis that crossed a wall at a grazing angle does not count: the wall reflected
  it away);
- the robot follows the path by pure pursuit (``lookahead_mm``), turning on the spot when the
  waypoint lies well off its heading, and sonar obstacle avoidance (``amigo_env.behaviours.Avoid``
  with one near layer, ``avoid_mm``) overrides the planner when an echo comes that close ahead;
- a stalled robot backs off for ``BACK_OFF_S``; a goal reached, one the robot stalled on the
  way to, or one it makes no progress towards for ``stuck_s``, is set aside:
  frontiers and goals within ``give_up_radius_mm`` of it are no longer goals (a frontier the
  sonar cannot resolve, behind a specular wall say, would otherwise hold the robot forever), and
  one given up for want of progress sends the robot wandering for ``stuck_wander_s``;
- where no frontier can be reached (or all are set aside), the robot recovers: it wanders with
  the avoid behaviour (ARIA's wander), planning again every ``replan_s``, and after
  ``recovery_s`` the goals set aside are tried again from wherever it has got to.

Exploration ends (``done``) when no frontier is left, or none has been reachable for
``unreachable_s``; the robot then stands still.

Several robots explore together through a ``Team``: each keeps its own localizer (its start pose
in the team's frame known, as ``initial_correction``), all plan on the merged map (their
long-term maps fused), a robot takes a goal near one another robot is heading for, or nearer
to another robot than to itself, only when no other is reachable, its path keeps clear of the
others, and echoes of the others stay out of the map.

Units: mm, degrees, seconds. The map frame is the localizer's (by default the odometry frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from amigo_env import commands as cmd
from amigo_env.behaviours import Avoid, AvoidFront
from amigo_env.models import RobotModel
from amigo_env.state import Pose, RobotState
from slam.frontier import (
    FREE_BELOW,
    OCCUPIED_ABOVE,
    frontier_mask,
    grow,
    path_to_nearest,
    shifted,
    traversable,
)
from slam.grid import OccupancyGrid, check_positive
from slam.localization import ContinuousLocalizer, LocalizationConfig
from slam.rectilinear import AxisCompass, AxisCompassConfig
from slam.sensor_model import SonarModel

SIMULATED_SONAR: dict[str, float] = {
    "in_range_mm": 3000.0,
    "model_range_mm": 3000.0,
    "half_angle_deg": 7.5,
}
"""The explorer's default sonar model options: a 3 m reach. The simulated sonar is reliable
to 5 m, and with the thesis's 1000 mm (the real AmigoBot's, ``SonarModel``'s default) free
space farther than 1 m from every wall is never mapped (a third of room2). On a real AmigoBot
pass ``sensor_options={}`` for the thesis's model."""


def live_localizer(
    model: RobotModel,
    sensor_options: dict[str, float],
    *,
    start_pose: Pose | None = None,
    cell_mm: float = 35.0,
    localization: LocalizationConfig | None = None,
) -> ContinuousLocalizer:
    """The live SLAM of an exploring robot: continuous localization with ``model``'s sonar
    (``SonarModel`` options ``sensor_options``), mapping from ``start_pose`` (mm, mm, deg; the
    odometry frame's origin by default) in cells of ``cell_mm`` (mm), with ``localization``
    (``LocalizationConfig()`` by default)."""
    start = Pose() if start_pose is None else start_pose
    return ContinuousLocalizer(
        SonarModel.from_robot(model, cell_mm=cell_mm, **sensor_options),
        LocalizationConfig() if localization is None else localization,
        initial_correction=(start.x, start.y, start.th),
    )


class ExplorerSlam:
    """The live SLAM of an exploring robot, as ``ExplorerConfig`` sets it up: continuous
    localization (``live_localizer``), its heading held to the building's axes
    (``wall_compass``: ``slam.rectilinear.AxisCompass`` turns the estimate whenever a wall is
    traced), and silent beams mapped (``silent_range_mm``).

    Args:
        model: the robot.
        config: the explorer's parameters.
        sensor_options: the ``SonarModel`` options.
        start_pose: where odometry's origin lies in the map frame (mm, mm, deg).
        cell_mm: the map's cell size (mm).
        localization: the localization's parameters (``LocalizationConfig()`` by default).
    """

    def __init__(
        self,
        model: RobotModel,
        config: ExplorerConfig,
        sensor_options: dict[str, float],
        *,
        start_pose: Pose | None = None,
        cell_mm: float = 35.0,
        localization: LocalizationConfig | None = None,
    ) -> None:
        self.config = config
        self.localizer = live_localizer(
            model,
            sensor_options,
            start_pose=start_pose,
            cell_mm=cell_mm,
            localization=localization,
        )
        held = config.wall_compass and self.localizer.config.enabled
        self.compass = AxisCompass(self.localizer.sensor, config.compass) if held else None
        """Holds the estimate's heading to the building's axes (``config.wall_compass``; not
        with the localization off, which maps from odometry alone)."""

    @property
    def grid(self) -> OccupancyGrid:
        """The long-term map (map frame)."""
        return self.localizer.long_term

    def update(self, odometry: np.ndarray, sonar_mm: np.ndarray) -> Pose:
        """Map one sweep (ranges in mm) taken at the odometry pose ``odometry`` (mm, mm, deg);
        the estimated pose (map frame)."""
        self.localizer.add_sweep(odometry, sonar_mm)
        x, y, th = self.localizer.estimate(odometry)[0]
        if self.compass is not None:
            turn = self.compass.observe(np.array([x, y, th]), sonar_mm)
            if turn:
                self.localizer.turn(turn, (float(x), float(y)))
                x, y, th = self.localizer.estimate(odometry)[0]
        pose = Pose(float(x), float(y), float(th))
        map_silent_beams(self.localizer, pose, sonar_mm, self.config)
        return pose


def map_silent_beams(
    localizer: ContinuousLocalizer, pose: Pose, sonar_mm: np.ndarray, config: ExplorerConfig
) -> None:
    """Fuse the empty cones of a sweep's silent beams (``config.silent_range_mm``), taken at
    ``pose`` (map frame), into ``localizer``'s long-term map. Registration never sees them: it
    compares short-term maps of echoes with the long-term map as it was ``reference_delay``
    maps ago, kept apart (with ``reference_delay=0`` it would)."""
    if config.silent_range_mm == 0.0:
        return
    localizer.long_term.fuse(
        *localizer.sensor.silent_evidence(
            pose.as_array(),
            sonar_mm,
            range_mm=config.silent_range_mm,
            half_angle_deg=config.silent_half_angle_deg,
        )
    )


CLEAR_BEAM_MM = 1500.0
"""A beam that heard no echo counts as clear ground this far (mm), for planning only."""
ECHO_MARGIN_MM = 200.0
"""The axis of a beam that heard an echo counts as clear ground up to this short of the echo
(mm), for planning only: range noise and the block the echo lies in."""
SILENT_AXIS_MM = 1000.0
"""The axis of a beam that heard no echo counts as crossed this far (mm), for planning only: a
door seen from the corridor lies about a metre from the side sonar, and the beams through it
hear nothing within reach (a beam meeting a wall at a grazing angle, reflected away, hears
nothing either, so not farther)."""
NARROW_DETOUR_MM = 2000.0
"""A path through gaps the cones' arcs narrowed (see ``FrontierExplorer``) is taken instead of
one with the full clearance when it is at least this much shorter (mm): a door closed on the map
to the next room is worth a try before a frontier across the building."""
NEAR_ECHO_MM = 500.0
"""An echo nearer than this (mm from the transducer) is an obstacle for planning whatever the
map says, once heard twice: at that range the cone is narrower than a planning block, and a
wall the sonar saw only at grazing angles (reflected away, so mapped with free cones through
it) must not hold the robot, turned back by sonar avoidance, in front of a goal behind it."""
OPEN_BEAMS = 4
"""Where no frontier can be reached otherwise, an obstacle block that the axes of this many
beams crossed head-on (``HEAD_ON_DEG``) short of their echo is no obstacle for planning."""
HEAD_ON_DEG = 25.0
"""A beam whose axis lies within this of a wall's normal (deg) meets the wall within 40 deg of
its normal with every ray of its 30 deg cone, where the simulated sonar always echoes (its
specular cut-off): so where such an axis crossed an obstacle block short of its echo, or a
silent one within ``SILENT_AXIS_MM``, no wall of that direction stands there. An axis that
crossed a wall at a grazing angle (reflected away, its echo from farther) says nothing of it:
counted, it opened the outer walls to the free wedges that grazing cones paint beyond them."""
BACK_OFF_S = 1.5
"""A stalled robot backs off for this long (s), turning, before it plans again."""
BACK_OFF_VEL = 100.0
"""The speed it backs off at (mm/s)."""
TEAMMATE_MARGIN_MM = 300.0
"""In a team, an echo this close (mm) to another member's body, by the estimated poses, is that
robot, not a wall: the reading is left out of the map."""


@dataclass(frozen=True)
class ExplorerConfig:
    """Parameters of frontier exploration.

    Attributes:
        velocity: cruise speed (mm/s).
        turn_rate: the fastest turn (deg/s).
        plan_cell_mm: planning cell (mm), rounded to a whole number of map cells.
        clearance_mm: the planned path keeps this far from every obstacle cell (mm, from the
            robot's centre).
        frontier_reach_mm: a goal lies within this of a frontier (mm).
        goal_reach_mm: a goal this close (mm) is reached.
        lookahead_mm: pure pursuit steers at the path point this far ahead (mm).
        replan_s: plan again at least this often (s of robot time).
        stuck_s: give a goal up after this long without getting nearer to it (s).
        give_up_radius_mm: frontiers this close to a goal reached or given up are no goals
            any more (mm).
        min_goal_mm: take the nearest goal farther than this (mm) where there is one.
        avoid_mm: sonar avoidance takes over at this clearance ahead (mm beyond the robot's
            radius).
        claim_radius_mm: in a team, a goal within this of another robot's goal (mm) is taken
            only when no other goal is reachable.
        min_frontier_blocks: a frontier block counts only with this many frontier blocks in
            the 5 x 5 blocks around it (itself included).
        keep_goal: keep to the goal while it remains one, instead of taking the nearest
            goal at every plan.
        unknown_clearance_blocks: the path also keeps this many blocks from unknown ground
            (which may hide a wall).
        unreachable_s: exploration ends when frontiers are left but none has been reachable
            for this long (s); meanwhile the robot recovers (``recovery_s``).
        recovery_s: where no frontier can be reached (a door the map has closed, every
            frontier set aside), the robot wanders with the avoid behaviour, planning again
            every ``replan_s``; after this long (s) the goals set aside are forgotten, to be
            tried again from wherever the robot now is.
        stuck_wander_s: a goal given up for want of progress (``stuck_s``) sends the robot
            wandering with the avoid behaviour for this long (s) before it plans again, so that
            it tries the next goal from elsewhere.
        wall_compass: hold the estimate's heading to the building's axes from the walls the
            sonars trace (``slam.rectilinear.AxisCompass``, for buildings whose walls meet at
            right angles): without it the office's heading error grew 8 deg a minute, one way
            (the odometry's wheel mismatch), and the localization did not hold it.
        compass: the wall compass's parameters (its axes learnt from the first wall by
            default).
        silent_range_mm: a beam that heard no echo within reach marks its cone empty this far
            on the map (mm; ``SonarModel.silent_evidence``), clearing the arcs that echoes from
            the edges of other cones drew across doors and corridors; 0 adds no such evidence.
        silent_half_angle_deg: half the width of a silent beam's empty cone (deg), at most the
            sensor model's ``half_angle_deg``.
    """

    velocity: float = 300.0
    turn_rate: float = 60.0
    plan_cell_mm: float = 105.0
    clearance_mm: float = 300.0
    frontier_reach_mm: float = 350.0
    goal_reach_mm: float = 250.0
    lookahead_mm: float = 400.0
    replan_s: float = 1.0
    stuck_s: float = 8.0
    give_up_radius_mm: float = 500.0
    min_goal_mm: float = 600.0
    avoid_mm: float = 120.0
    claim_radius_mm: float = 1500.0
    unreachable_s: float = 120.0
    recovery_s: float = 20.0
    stuck_wander_s: float = 5.0
    min_frontier_blocks: int = 3
    keep_goal: bool = False
    unknown_clearance_blocks: int = 0
    wall_compass: bool = True
    compass: AxisCompassConfig = field(default_factory=AxisCompassConfig)
    silent_range_mm: float = 2000.0
    silent_half_angle_deg: float = 7.5

    def __post_init__(self) -> None:
        for name in (
            "velocity",
            "turn_rate",
            "plan_cell_mm",
            "clearance_mm",
            "frontier_reach_mm",
            "goal_reach_mm",
            "lookahead_mm",
            "replan_s",
            "stuck_s",
            "give_up_radius_mm",
            "min_goal_mm",
            "avoid_mm",
            "unreachable_s",
            "recovery_s",
            "stuck_wander_s",
            "silent_half_angle_deg",
        ):
            check_positive(getattr(self, name), name)
        if not (isinstance(self.min_frontier_blocks, int) and self.min_frontier_blocks >= 1):
            raise ValueError(
                f"min_frontier_blocks must be an integer >= 1, got {self.min_frontier_blocks!r}"
            )
        if not (
            isinstance(self.unknown_clearance_blocks, int) and self.unknown_clearance_blocks >= 0
        ):
            raise ValueError(
                "unknown_clearance_blocks must be an integer >= 0, "
                f"got {self.unknown_clearance_blocks!r}"
            )
        if not (math.isfinite(self.silent_range_mm) and self.silent_range_mm >= 0):
            raise ValueError(f"silent_range_mm must be a number >= 0, got {self.silent_range_mm!r}")
        if not (math.isfinite(self.claim_radius_mm) and self.claim_radius_mm >= 0):
            raise ValueError(f"claim_radius_mm must be a number >= 0, got {self.claim_radius_mm!r}")


@dataclass
class Plan:
    """A path to a goal: waypoints (n, 2) in mm of the map frame, the last one the goal."""

    waypoints: np.ndarray
    made_at: float
    best_distance: float = math.inf
    progress_at: float = 0.0
    index: int = 0

    @property
    def goal(self) -> np.ndarray:
        return self.waypoints[-1]


def coarse_map(p: np.ndarray, known: np.ndarray, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """The map in blocks of ``factor`` x ``factor`` cells: ``(p, known)`` of the blocks.

    A block with any likely occupied cell is an obstacle (p 1), one with at least half of its
    cells known free is free (p 0), any other is unknown. The window is padded with unknown
    cells to whole blocks at its top and right.
    """
    rows, cols = p.shape
    n_rows, n_cols = -(-rows // factor), -(-cols // factor)
    free = np.zeros((n_rows * factor, n_cols * factor), dtype=bool)
    occupied = np.zeros_like(free)
    free[:rows, :cols] = known & (p < FREE_BELOW)
    occupied[:rows, :cols] = known & (p > OCCUPIED_ABOVE)
    shape = (n_rows, factor, n_cols, factor)
    free_share = free.reshape(shape).mean(axis=(1, 3))
    blocked = occupied.reshape(shape).any(axis=(1, 3))
    block_free = ~blocked & (free_share >= 0.5)
    block_p = np.where(blocked, 1.0, np.where(block_free, 0.0, 0.5))
    return block_p, blocked | block_free


class Team:
    """Robots exploring together: one merged map of their long-term maps, and their goals.

    Coordination after Burgard et al. (2005), "Coordinated multi-robot exploration": a robot
    takes the nearest frontier not within ``claim_radius_mm`` of a goal another member is
    heading for (a claimed frontier is likely seen by that robot on its way) nor nearer, in a
    straight line, to another member than to itself (that member is better placed for it: the
    frontiers are split as by a Voronoi partition of the members, after Wurm et al. 2008), and
    a claimed one only when no other is reachable; its path keeps clear of the other members
    where they stand; and echoes of the other members are left out of the map
    (``without_teammates``), so that a robot seen in a passage does not close it on the merged
    map.

    Every member's localizer must map in the team's frame (its start pose as
    ``initial_correction``) with the same cell size.
    """

    def __init__(self) -> None:
        self.members: list[FrontierExplorer] = []
        self._merged: OccupancyGrid | None = None
        self._version: tuple[int, ...] = ()

    def join(self, explorer: FrontierExplorer) -> None:
        """Add an explorer (``FrontierExplorer(team=...)`` does this)."""
        cells = {m.localizer.sensor.cell_mm for m in self.members}
        if cells and explorer.localizer.sensor.cell_mm not in cells:
            raise ValueError(
                f"a team maps on one cell size; {explorer.localizer.sensor.cell_mm} mm differs "
                f"from {cells.pop()} mm"
            )
        self.members.append(explorer)

    @property
    def grid(self) -> OccupancyGrid:
        """The members' long-term maps fused into one (rebuilt when any of them changed)."""
        version = tuple(len(m.localizer.registrations) for m in self.members)
        if self._merged is None or version != self._version:
            merged = OccupancyGrid(self.members[0].localizer.sensor.cell_mm)
            for member in self.members:
                merged.fuse_grid(member.localizer.long_term)
            self._merged, self._version = merged, version
        return self._merged

    def goals_of_others(self, explorer: FrontierExplorer) -> list[np.ndarray]:
        """The goals the other members are heading for (mm, map frame)."""
        return [m.plan.goal for m in self.members if m is not explorer and m.plan is not None]

    def poses_of_others(self, explorer: FrontierExplorer) -> list[Pose]:
        """Where the other members are (their latest estimated poses, map frame)."""
        return [m.pose for m in self.members if m is not explorer]

    def without_teammates(self, explorer: FrontierExplorer, sonar_mm: np.ndarray) -> np.ndarray:
        """``sonar_mm`` with NaN (no reading: neither an echo nor a silent beam) for every
        reading whose echo, on the beam's axis from ``explorer``'s estimated pose, lies within
        ``TEAMMATE_MARGIN_MM`` of another member's body."""
        ranges = np.array(sonar_mm, dtype=np.float64)
        others = self.poses_of_others(explorer)
        if not others:
            return ranges
        poses = explorer.localizer.sensor.sonar_world_poses(explorer.pose.as_array())[0]
        rad = np.radians(poses[:, 2])
        ex = poses[:, 0] + np.cos(rad) * ranges
        ey = poses[:, 1] + np.sin(rad) * ranges
        reach = explorer.model.radius + TEAMMATE_MARGIN_MM
        for other in others:
            ranges[np.hypot(ex - other.x, ey - other.y) < reach] = np.nan
        return ranges


class FrontierExplorer:
    """Drive to the nearest reachable frontier of the live SLAM map (Yamauchi 1997).

    Args:
        model: the robot (sonar poses, radius, speed limits).
        config: exploration parameters (``ExplorerConfig()`` by default).
        localization: the live SLAM's parameters (``LocalizationConfig()`` by default).
        start_pose: where odometry's origin lies in the map frame (mm, mm, deg): the robot's
            start pose, where it is known (a team's members need it), else the odometry frame.
        cell_mm: the map's cell size (mm).
        sensor_options: keyword arguments of the live SLAM's ``SonarModel``
            (``SIMULATED_SONAR`` by default: a 3 m reach).
        team: explore together with the team's other members on their merged map.

    Calling the explorer with a ``RobotState`` maps the sweep and returns the velocity and
    rotation commands for that cycle (a ``Robot`` behaviour); ``drive`` is the planner alone,
    on any map and pose.
    """

    def __init__(
        self,
        model: RobotModel,
        config: ExplorerConfig | None = None,
        *,
        localization: LocalizationConfig | None = None,
        start_pose: Pose | None = None,
        cell_mm: float = 35.0,
        sensor_options: dict[str, float] | None = None,
        team: Team | None = None,
    ) -> None:
        self.model = model
        self.config = ExplorerConfig() if config is None else config
        c = self.config
        self.slam = ExplorerSlam(
            model,
            c,
            SIMULATED_SONAR if sensor_options is None else sensor_options,
            start_pose=start_pose,
            cell_mm=cell_mm,
            localization=localization,
        )
        self.factor = max(1, round(c.plan_cell_mm / cell_mm))
        self.turn_rate = min(c.turn_rate, model.rot_vel_max)
        self.velocity = min(c.velocity, model.vel_max)
        self._avoid = Avoid(
            model,
            velocity=self.velocity,
            turn_rate=self.turn_rate,
            layers=(AvoidFront(c.avoid_mm, 0.0),),
        )
        # Recovery: the thesis's avoid behaviour (ARIA's wander), which explores by itself.
        self._wander = Avoid(model, velocity=self.velocity, turn_rate=min(40.0, self.turn_rate))
        self.team = team
        if team is not None:
            team.join(self)
        self.plan: Plan | None = None
        self.set_aside: list[np.ndarray] = []
        """Goals reached or given up (mm, map frame): frontiers near them are no goals."""
        self.done = False
        """No frontier is left to reach."""
        self.pose = Pose() if start_pose is None else start_pose
        """The latest estimated pose (map frame)."""
        self.path: list[Pose] = []
        """The estimated pose of every cycle the explorer was called for."""
        self._next_plan = -math.inf
        self._avoiding = False
        self._unreachable_since: float | None = None
        self._backing_until: float | None = None
        self._wander_until = -math.inf
        self.clear = OccupancyGrid(self.factor * cell_mm)
        """Planning only: ground along beams that heard no echo (see ``CLEAR_BEAM_MM``)."""
        self.near = OccupancyGrid(self.factor * cell_mm)
        """Planning only: where near echoes were heard (see ``NEAR_ECHO_MM``), +1 log-odds
        each."""
        self.passed = OccupancyGrid(self.factor * cell_mm)
        """Planning only: ground the axes of beams crossed short of their echo (see
        ``ECHO_MARGIN_MM``)."""
        self.passed_silent = OccupancyGrid(self.factor * cell_mm)
        """Planning only: ground the axes of silent beams crossed (see ``SILENT_AXIS_MM``);
        it narrows no gap, since a silent beam may have met a wall at a grazing angle and been
        reflected away."""
        self.head_on = (OccupancyGrid(self.factor * cell_mm), OccupancyGrid(self.factor * cell_mm))
        """Planning only: ground the axes of beams crossed within ``HEAD_ON_DEG`` of the
        building's first and second axis, short of their echo or silent (``SILENT_AXIS_MM``):
        no wall across that axis stands there. Kept once the wall compass knows the axes."""

    @property
    def localizer(self) -> ContinuousLocalizer:
        """The live SLAM's localizer (``slam``), whose long-term map is the robot's own."""
        return self.slam.localizer

    @property
    def grid(self) -> OccupancyGrid:
        """The map the explorer plans on: the merged map of its team, or its own."""
        return self.team.grid if self.team is not None else self.localizer.long_term

    def reset(self) -> None:
        """Forget the plan and the goals set aside (not the map)."""
        self.plan, self.set_aside, self.done = None, [], False
        self._next_plan = -math.inf
        self._wander_until = -math.inf
        self._unreachable_since = None
        self._avoid.reset()
        self._wander.reset()

    def __call__(self, state: RobotState) -> tuple[cmd.Command, ...]:
        odometry = state.pose.as_array()
        sonar = np.asarray(state.sonar, dtype=np.float64)
        if self.team is not None:
            sonar = self.team.without_teammates(self, sonar)
        self.pose = self.slam.update(odometry, sonar)
        self.path.append(self.pose)
        self.note_beams(self.pose, sonar)
        if state.stalled and self._backing_until is None:
            # Pushing against something the sonar missed: back off, and not to the same goal.
            self._backing_until = state.time + BACK_OFF_S
            if self.plan is not None:
                self._give_up(self.plan)
        if self._backing_until is not None:
            if state.time < self._backing_until:
                return cmd.vel(-BACK_OFF_VEL), cmd.rot_vel(self.turn_rate / 2.0)
            self._backing_until = None
        vel, rot_vel = self.drive(self.grid, self.pose, state.sonar, state.time)
        return cmd.vel(vel), cmd.rot_vel(rot_vel)

    # -- planning ------------------------------------------------------------------------------

    def drive(
        self, grid: OccupancyGrid, pose: Pose, sonar_mm: np.ndarray, time_s: float
    ) -> tuple[float, float]:
        """``(vel mm/s, rot_vel deg/s)`` towards the nearest reachable frontier of ``grid`` from
        ``pose`` (map frame), with sonar avoidance, at robot time ``time_s``."""
        sonar_mm = np.asarray(sonar_mm, dtype=np.float64)
        vel, rot_vel = self._avoid(sonar_mm)
        if rot_vel != 0.0:
            self._avoiding = True
            return vel, rot_vel
        if self._avoiding:  # the way ahead was blocked: plan again from here
            self._avoiding = False
            self._next_plan = -math.inf
        here = np.array([pose.x, pose.y])
        plan = self.plan
        if plan is not None:
            distance = float(np.hypot(*(plan.goal - here)))
            if distance < self.config.goal_reach_mm:
                self._give_up(plan)
                plan = None
            elif distance < plan.best_distance - 50.0:
                plan.best_distance, plan.progress_at = distance, time_s
            elif time_s - plan.progress_at > self.config.stuck_s:
                self._give_up(plan)
                plan = None
                # Turned back again and again (by sonar avoidance, say, at a wall the map has
                # holes in): wander off before planning again, rather than try the next goal
                # behind the same wall from the same spot.
                self._wander_until = time_s + self.config.stuck_wander_s
                self._wander.reset()
        if time_s < self._wander_until:
            return self._wander(sonar_mm)
        if time_s >= self._next_plan:
            plan = self._replan(grid, here, time_s)
        if plan is None:
            if self.done:
                return 0.0, 0.0
            if grid.shape[0] == 0:
                return 0.0, self.turn_rate  # nothing mapped yet: look around on the spot
            # Nothing reachable from here: leave by wandering, planning again as it goes.
            return self._wander(sonar_mm)
        return self._pursue(plan, pose)

    def _give_up(self, plan: Plan) -> None:
        self.set_aside.append(plan.goal.copy())
        self.plan = None
        self._next_plan = -math.inf

    def _replan(self, grid: OccupancyGrid, here: np.ndarray, time_s: float) -> Plan | None:
        self._next_plan = time_s + self.config.replan_s
        previous, self.plan = self.plan, None
        last = previous
        if grid.shape[0] == 0:
            return None  # nothing mapped yet
        k = self.factor
        block_mm = k * grid.cell_mm
        block_p, block_known = coarse_map(grid.probabilities(), grid.known(), k)
        self._mark_footprint(block_p, block_known, grid)
        # Block centres (mm) of the coarse map.
        xs = (grid.ix0 + (np.arange(block_p.shape[1]) + 0.5) * k) * grid.cell_mm
        ys = (grid.iy0 + (np.arange(block_p.shape[0]) + 0.5) * k) * grid.cell_mm
        self._mark_clear(block_p, block_known, xs, ys)
        self._mark_near(block_p, block_known, xs, ys)
        frontier = frontier_mask(block_p, block_known)
        # Frontiers of a block or two are gaps in a wall the sonar saw at a grazing angle.
        frontier &= _neighbours(frontier) >= self.config.min_frontier_blocks
        if not frontier.any():
            self.done = True  # nothing left to explore
            return None
        radius = self.config.give_up_radius_mm
        # Nor are goals near them: a goal lies up to ``frontier_reach_mm`` from its frontier,
        # and without this each new goal along a frontier it cannot resolve (a wall with gaps
        # on the map) would lie only a block or two beyond the last.
        set_aside = np.zeros_like(frontier)
        for point in self.set_aside:
            if (np.abs(xs - point[0]) <= radius).any() and (np.abs(ys - point[1]) <= radius).any():
                set_aside |= np.hypot(xs[None, :] - point[0], ys[:, None] - point[1]) <= radius
        frontier &= ~set_aside
        if not frontier.any():
            self._unreachable(time_s)  # every frontier set aside
            return None
        # The frontiers to try in turn: in a team, first those no other member is heading for.
        choices = [frontier]
        if self.team is not None:
            claimed = np.zeros_like(frontier)
            for point in self.team.goals_of_others(self):
                distance = np.hypot(xs[None, :] - point[0], ys[:, None] - point[1])
                claimed |= distance <= self.config.claim_radius_mm
            # And those nearer to another member than to this one: left to that member.
            mine = np.hypot(xs[None, :] - here[0], ys[:, None] - here[1])
            for other in self.team.poses_of_others(self):
                claimed |= np.hypot(xs[None, :] - other.x, ys[:, None] - other.y) < mine
            if (frontier & claimed).any():
                choices.insert(0, frontier & ~claimed)

        def block_of(point: np.ndarray) -> tuple[int, int]:
            return (
                int(np.clip((point[1] / grid.cell_mm - grid.iy0) // k, 0, len(ys) - 1)),
                int(np.clip((point[0] / grid.cell_mm - grid.ix0) // k, 0, len(xs) - 1)),
            )

        start = block_of(here)
        clearance = max(1, round(self.config.clearance_mm / block_mm))
        # Unknown ground may hide a wall.
        unknown = ~block_known
        for _ in range(self.config.unknown_clearance_blocks):
            unknown = grow(unknown)
        reach = max(0, round(self.config.frontier_reach_mm / block_mm))
        # A frontier right beside the robot that its sonar has not resolved will not resolve
        # by standing there: the nearest goal farther than ``min_goal_mm``, if there is one.
        away = np.hypot(xs[None, :] - here[0], ys[:, None] - here[1]) > self.config.min_goal_mm
        strict = traversable(block_p, block_known, clearance) & ~unknown
        passable = strict.copy()
        # Near the robot a tighter clearance, so that it can leave a spot closer to an obstacle
        # than the clearance (and only there: elsewhere it would open gaps in walls).
        escape = np.zeros_like(passable)
        escape[start] = True
        for _ in range(clearance + 1):
            escape = grow(escape)
        passable |= escape & traversable(block_p, block_known, 1) & ~unknown
        crossed = self._crossed(xs, ys, 2, silent=True)
        if self.team is not None:
            # No path through the other members where they stand, no goal beside them.
            for other in self.team.poses_of_others(self):
                beside = np.hypot(xs[None, :] - other.x, ys[:, None] - other.y)
                beside_other = beside < 2.0 * self.model.radius + TEAMMATE_MARGIN_MM
                passable &= ~beside_other
                strict &= ~beside_other
                crossed &= ~beside_other
        narrow = traversable(block_p, block_known, 1) & ~unknown & crossed
        path = None
        for candidates in choices:
            near_frontier = candidates.copy()
            for _ in range(reach):
                near_frontier = grow(near_frontier)
            goals = near_frontier & strict & ~set_aside
            if (goals & away).any():
                goals &= away
            if self.config.keep_goal and previous is not None and goals[block_of(previous.goal)]:
                # Keep to the goal while it is one, rather than swing between two near ones.
                only = np.zeros_like(goals)
                only[block_of(previous.goal)] = True
                path = path_to_nearest(passable, only, start)
            if path is None:
                previous = None
                path = _shorter_of(passable, narrow, goals, start, NARROW_DETOUR_MM / block_mm)
            if path is not None:
                break
        if path is None:
            # Through obstacles that beam axes crossed head-on again and again: a wall mapped a
            # second time from a wrong pose estimate, or the arc of an echo from the cone's edge.
            opened = np.where(self._opened(block_p, xs, ys), 0.0, block_p)
            narrow = traversable(opened, block_known, 1) & ~unknown & crossed
            path = path_to_nearest(passable | narrow, goals, start)
        if path is None:
            self._unreachable(time_s)
            return None
        self._unreachable_since = None
        self.done = False
        waypoints = np.array([[xs[c], ys[r]] for r, c in path])
        if previous is not None:
            previous.waypoints, previous.index = waypoints, 0
            self.plan = previous
        else:
            distance = float(np.hypot(*(waypoints[-1] - here)))
            self.plan = Plan(waypoints, time_s, distance, progress_at=time_s)
            if (
                last is not None
                and np.hypot(*(last.goal - waypoints[-1])) < self.config.give_up_radius_mm
            ):
                # Much the same goal: it keeps its record of progress, so that a robot
                # swinging between two plans to it gives it up after ``stuck_s``.
                self.plan.best_distance = min(distance, last.best_distance)
                self.plan.progress_at = last.progress_at
        return self.plan

    def _unreachable(self, time_s: float) -> None:
        """No frontier can be reached: the robot recovers (``drive``), and exploration ends
        once that has lasted ``unreachable_s``."""
        if self._unreachable_since is None:
            self._unreachable_since = time_s
            self._wander.reset()
        elif self.set_aside and time_s - self._unreachable_since >= self.config.recovery_s:
            # Wandered long enough to see the set-aside frontiers from elsewhere: retry them.
            self.set_aside = []
        # Frontiers left, none reachable for this long: the rest cannot be explored.
        self.done = time_s - self._unreachable_since >= self.config.unreachable_s

    def note_beams(self, pose: Pose, sonar_mm: np.ndarray) -> None:
        """Remember, for planning only, the beams of a sweep (mm) taken at ``pose`` (map
        frame): the ground along beams that heard no echo (``clear``: in an open area no
        reading is in range, so the map never grows there, and without this the robot would
        stop at the frontier instead of driving into the open; sonar avoidance keeps it safe
        if the beam missed an obstacle) and the axes of beams short of their echo
        (``passed``). Calling the explorer with a state does this."""
        sensor = self.localizer.sensor
        poses = sensor.sonar_world_poses(pose.as_array())[0]
        silent = ~sensor.in_range(sonar_mm) & (sonar_mm >= sensor.in_range_mm)
        _fuse_axes(self.clear, poses[silent], np.full(int(silent.sum()), CLEAR_BEAM_MM))
        echo = sensor.in_range(sonar_mm) & (sonar_mm > ECHO_MARGIN_MM)
        _fuse_axes(self.passed, poses[echo], sonar_mm[echo] - ECHO_MARGIN_MM)
        _fuse_axes(self.passed_silent, poses[silent], np.full(int(silent.sum()), SILENT_AXIS_MM))
        axes = self._axes_deg()
        if axes is not None:
            off = (poses[:, 2] - axes) % 180.0  # each axis's direction off the first axis
            families = (
                np.minimum(off, 180.0 - off) <= HEAD_ON_DEG,
                np.abs(off - 90.0) <= HEAD_ON_DEG,
            )
            lengths = np.where(echo, sonar_mm - ECHO_MARGIN_MM, SILENT_AXIS_MM)
            for grid, along in zip(self.head_on, families, strict=True):
                crossed = (echo | silent) & along
                _fuse_axes(grid, poses[crossed], lengths[crossed])
        near = sensor.in_range(sonar_mm) & (sonar_mm < NEAR_ECHO_MM)
        if near.any():
            th = np.radians(poses[near, 2])
            ix, iy = self.near.cell_of(
                poses[near, 0] + np.cos(th) * sonar_mm[near],
                poses[near, 1] + np.sin(th) * sonar_mm[near],
            )
            self.near.fuse(ix, iy, np.ones(len(ix)))

    def _mark_clear(
        self, block_p: np.ndarray, block_known: np.ndarray, xs: np.ndarray, ys: np.ndarray
    ) -> None:
        """Unknown blocks along silent beams count as free for planning."""
        if self.clear.shape[0] == 0:
            return
        ix, iy = self.clear.cell_of(xs[None, :], ys[:, None])
        p, known = self.clear.lookup(*np.broadcast_arrays(ix, iy))
        clear = known & (p < 0.3) & ~block_known
        block_p[clear] = 0.0
        block_known[clear] = True

    def _mark_near(
        self, block_p: np.ndarray, block_known: np.ndarray, xs: np.ndarray, ys: np.ndarray
    ) -> None:
        """Blocks where near echoes were heard twice or more are obstacles for planning."""
        heard = _block_logodds(self.near, xs, ys) >= 2.0 - 1e-9
        block_p[heard] = 1.0
        block_known[heard] = True

    def _crossed(
        self, xs: np.ndarray, ys: np.ndarray, beams: int, silent: bool = False
    ) -> np.ndarray:
        """Mask of the blocks (centres ``xs``, ``ys`` in mm) that the axes of at least
        ``beams`` beams crossed short of their echo, and with ``silent`` the axes of silent
        beams too (``_fuse_axes`` adds -0.5 log-odds per beam)."""
        logodds = _block_logodds(self.passed, xs, ys)
        if silent:
            logodds = logodds + _block_logodds(self.passed_silent, xs, ys)
        return logodds <= -0.5 * beams + 1e-9

    def _axes_deg(self) -> float | None:
        """The building's axes in the map frame (deg), once the wall compass knows them."""
        compass = self.slam.compass
        return None if compass is None else compass.axes_deg

    def _opened(self, block_p: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Mask of the obstacle blocks (centres ``xs``, ``ys`` in mm) that ``OPEN_BEAMS`` beam
        axes crossed head-on: across the wall that the obstacle blocks around each run along,
        by the building's axes (``head_on``). With the axes unknown, any ``OPEN_BEAMS`` axes
        crossing a block open it."""
        axes = self._axes_deg()
        if axes is None:
            return self._crossed(xs, ys, OPEN_BEAMS)
        obstacle = block_p >= 1.0
        run_along = []
        for direction in (axes, axes + 90.0):
            dc, dr = math.cos(math.radians(direction)), math.sin(math.radians(direction))
            count = np.zeros(obstacle.shape, dtype=np.int64)
            for step in (-2, -1, 1, 2):
                count += shifted(obstacle, round(step * dr), round(step * dc))
            run_along.append(count)
        crossed = [_block_logodds(g, xs, ys) <= -0.5 * OPEN_BEAMS + 1e-9 for g in self.head_on]
        # A wall along the first axis is crossed head-on by beams along the second, and so on.
        along_first = run_along[0] >= run_along[1]
        along_second = run_along[1] >= run_along[0]
        return obstacle & ((along_first & crossed[1]) | (along_second & crossed[0]))

    def _mark_footprint(
        self, block_p: np.ndarray, block_known: np.ndarray, grid: OccupancyGrid
    ) -> None:
        """Mark free the blocks the robot's body has stood on: the sonar never sees under the
        robot, and the hole it leaves where the robot turned on the spot would be a frontier
        no driving can resolve."""
        team = self.team.members if self.team is not None else [self]
        points = [np.array([(p.x, p.y) for p in m.path[::5]]) for m in team if m.path]
        if not points:
            return
        xy = np.concatenate(points)
        k, cell = self.factor, grid.cell_mm
        rows = np.floor((xy[:, 1] / cell - grid.iy0) / k).astype(np.int64)
        cols = np.floor((xy[:, 0] / cell - grid.ix0) / k).astype(np.int64)
        n_rows, n_cols = block_p.shape
        footprint = np.zeros((n_rows, n_cols), dtype=bool)
        inside = (rows >= 0) & (rows < n_rows) & (cols >= 0) & (cols < n_cols)
        footprint[rows[inside], cols[inside]] = True
        for _ in range(max(1, math.floor(self.model.radius / (k * cell)))):
            footprint = grow(footprint)
        footprint &= block_p < 1.0
        block_p[footprint] = 0.0
        block_known[footprint] = True

    def _pursue(self, plan: Plan, pose: Pose) -> tuple[float, float]:
        here = np.array([pose.x, pose.y])
        waypoints = plan.waypoints
        while (
            plan.index < len(waypoints) - 1
            and np.hypot(*(waypoints[plan.index] - here)) < self.config.lookahead_mm
        ):
            plan.index += 1
        dx, dy = waypoints[plan.index] - here
        error = (math.degrees(math.atan2(dy, dx)) - pose.th + 180.0) % 360.0 - 180.0
        rot_vel = float(np.clip(3.0 * error, -self.turn_rate, self.turn_rate))
        if abs(error) > 30.0:
            return 0.0, rot_vel
        # Slower near the goal, so that it is reached rather than circled.
        near = min(1.0, float(np.hypot(*(plan.goal - here))) / (2.0 * self.config.lookahead_mm))
        return self.velocity * math.cos(math.radians(error)) ** 2 * max(near, 0.3), rot_vel


def _block_logodds(grid: OccupancyGrid, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The log-odds of ``grid``'s cells at the block centres ``xs``, ``ys`` (mm), (len(ys),
    len(xs)); 0 outside its window."""
    if grid.shape[0] == 0:
        return np.zeros((len(ys), len(xs)))
    ix, iy = grid.cell_of(xs[None, :], ys[:, None])
    r, c = iy - grid.iy0, ix - grid.ix0
    rows, cols = grid.shape
    inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    return np.where(inside, grid.logodds[np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)], 0.0)


def _fuse_axes(grid: OccupancyGrid, poses: np.ndarray, lengths_mm: np.ndarray) -> None:
    """Fuse free evidence (-0.5 log-odds, once per beam and cell) into ``grid`` along the axes
    of beams from transducer ``poses`` (k, 3: x mm, y mm, th deg), each ``lengths_mm`` long."""
    if len(poses) == 0:
        return
    steps = np.arange(0.0, float(lengths_mm.max()), grid.cell_mm / 2.0)
    th = np.radians(poses[:, 2:3])
    xs = poses[:, 0:1] + np.cos(th) * steps
    ys = poses[:, 1:2] + np.sin(th) * steps
    within = np.broadcast_to(steps < lengths_mm[:, None], xs.shape)
    beam = np.broadcast_to(np.arange(len(poses))[:, None], xs.shape)
    ix, iy = grid.cell_of(xs[within], ys[within])
    cells = np.unique(np.stack([beam[within], ix, iy]), axis=1)
    grid.fuse(cells[1], cells[2], np.full(cells.shape[1], -0.5))


def _shorter_of(
    passable: np.ndarray,
    narrow: np.ndarray,
    goals: np.ndarray,
    start: tuple[int, int],
    detour_blocks: float,
) -> list[tuple[int, int]] | None:
    """The path to the nearest goal over ``passable`` blocks, or over ``passable | narrow``
    where that is at least ``detour_blocks`` steps shorter (or the only one)."""
    wide = path_to_nearest(passable, goals, start)
    limit = None if wide is None else len(wide) - 1 - math.ceil(detour_blocks)
    if limit is not None and limit < 1:
        return wide
    tight = path_to_nearest(passable | narrow, goals, start, max_steps=limit)
    return wide if tight is None else tight


def _neighbours(mask: np.ndarray) -> np.ndarray:
    """Per cell, the True cells of ``mask`` in the 5 x 5 square around it (itself included)."""
    count = np.zeros(mask.shape, dtype=np.int64)
    for dr in range(-2, 3):
        for dc in range(-2, 3):
            count += shifted(mask, dr, dc)
    return count
