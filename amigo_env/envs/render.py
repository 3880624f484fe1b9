"""Drawing an ``AmigoEnv`` with pygame: walls, robot, sonar cones, true and odometry paths.

Imported only by ``AmigoEnv.render``. ``rgb_array`` draws on an off-screen surface and needs no
display; ``human`` opens a window. Extra layers (the SLAM map, for example) are callables in
``env.render_layers``, called as ``layer(surface, view)`` after the walls and before the robot.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING, Any

import numpy as np

from amigo_env.errors import NotAvailableError
from amigo_env.state import Pose

if TYPE_CHECKING:
    from amigo_env.envs.core import AmigoEnv

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
try:
    import pygame
except ImportError as err:  # pragma: no cover - depends on the installed extras
    raise NotAvailableError("rendering", "render") from err

BACKGROUND = (250, 250, 250)
WALL = (30, 30, 30)
TRUE_PATH = (40, 90, 220)
ODOMETRY_PATH = (240, 140, 20)
ROBOT = (200, 40, 40)
ECHO = (60, 170, 60, 90)
NO_ECHO = (150, 150, 150, 40)
GOAL = (150, 40, 200)
TEXT = (20, 20, 20)

MARGIN_MM = 300.0
"""Space around the drawn area (mm)."""

NO_WORLD_SPAN_MM = 4000.0
"""Half-width of the area drawn around the path when the world is unknown (a real robot)."""


class View:
    """Maps world millimetres to pixels (y up in the world, down on the screen).

    Attributes:
        scale: pixels per mm.
    """

    def __init__(self, bounds: tuple[float, float, float, float], size: int) -> None:
        x0, y0, x1, y1 = bounds
        span = max(x1 - x0, y1 - y0, 1.0)
        self.scale = size / span
        # Centre the drawn area on the square canvas.
        self._x0 = x0 - (span - (x1 - x0)) / 2.0
        self._y1 = y1 + (span - (y1 - y0)) / 2.0
        self.size = size

    def to_px(self, x: float, y: float) -> tuple[int, int]:
        """Pixel of the world point (x, y) in mm."""
        return round((x - self._x0) * self.scale), round((self._y1 - y) * self.scale)

    def points(self, xy: np.ndarray) -> list[tuple[int, int]]:
        """Pixels of an (n, 2) array of world points (mm)."""
        px = np.rint((xy[:, 0] - self._x0) * self.scale).astype(int)
        py = np.rint((self._y1 - xy[:, 1]) * self.scale).astype(int)
        return list(zip(px.tolist(), py.tolist(), strict=True))


class Renderer:
    """Draws an env onto a square canvas of ``size`` pixels; ``human`` also shows a window."""

    def __init__(self, size: int, *, human: bool, fps: float) -> None:
        self.size = size
        self.human = human
        self.fps = fps
        self._window: Any = None
        self._clock: Any = None
        self._font: Any = None
        if not pygame.font.get_init():
            pygame.font.init()
        self._font = pygame.font.Font(None, max(14, size // 36))

    def draw(self, env: AmigoEnv) -> np.ndarray | None:
        surface = pygame.Surface((self.size, self.size))
        surface.fill(BACKGROUND)
        odometry = _odometry_in_world(env)
        view = View(_bounds(env, odometry), self.size)
        if env.world is not None:
            width = max(1, round(20 * view.scale))
            for x0, y0, x1, y1 in env.world.geometry.segments:
                pygame.draw.line(surface, WALL, view.to_px(x0, y0), view.to_px(x1, y1), width)
        for layer in env.render_layers:
            layer(surface, view)
        if len(env.true_path) > 1:
            path = np.array([(p.x, p.y) for p in env.true_path])
            pygame.draw.lines(surface, TRUE_PATH, False, view.points(path), 2)
        if len(odometry) > 1:
            path = np.array([(p.x, p.y) for p in odometry])
            pygame.draw.lines(surface, ODOMETRY_PATH, False, view.points(path), 2)
        state = env.state
        if state is not None:
            pose = state.true_pose if state.true_pose is not None else state.pose
            self._draw_goal(surface, view, env)
            self._draw_sonar(surface, view, env, pose, np.asarray(state.sonar))
            self._draw_robot(surface, view, env, pose)
            self._draw_text(surface, env)
        if self.human:
            self._show(surface)
            return None
        return np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2)).copy()

    def _draw_sonar(
        self, surface: Any, view: View, env: AmigoEnv, pose: Pose, ranges: np.ndarray
    ) -> None:
        model = env.model
        overlay = pygame.Surface(surface.get_size(), pygame.SRCALPHA)
        half = math.radians(model.sonar_cone / 2.0)
        for mount, reading in zip(model.sonars, ranges, strict=True):
            origin = pose.compose(Pose(mount.x, mount.y, mount.th))
            axis = math.radians(origin.th)
            angles = np.linspace(axis - half, axis + half, 7)
            arc = np.stack(
                [origin.x + reading * np.cos(angles), origin.y + reading * np.sin(angles)], axis=1
            )
            polygon = [view.to_px(origin.x, origin.y), *view.points(arc)]
            colour = NO_ECHO if reading >= model.sonar_max_range else ECHO
            pygame.draw.polygon(overlay, colour, polygon)
        surface.blit(overlay, (0, 0))

    def _draw_robot(self, surface: Any, view: View, env: AmigoEnv, pose: Pose) -> None:
        centre = view.to_px(pose.x, pose.y)
        radius = max(3, round(env.model.radius * view.scale))
        pygame.draw.circle(surface, ROBOT, centre, radius, 2)
        nose = pose.compose(Pose(env.model.radius, 0.0, 0.0))
        pygame.draw.line(surface, ROBOT, centre, view.to_px(nose.x, nose.y), 2)

    def _draw_goal(self, surface: Any, view: View, env: AmigoEnv) -> None:
        goal = getattr(env.task, "goal_world", None)
        if goal is None:
            return
        radius = max(3, round(getattr(env.task, "goal_tolerance_mm", 200.0) * view.scale))
        pygame.draw.circle(surface, GOAL, view.to_px(goal.x, goal.y), radius, 2)

    def _draw_text(self, surface: Any, env: AmigoEnv) -> None:
        state = env.state
        assert state is not None
        line = (
            f"t {state.time:6.1f} s   distance {env.distance_mm / 1000:5.2f} m   "
            f"collisions {env.collisions}"
        )
        surface.blit(self._font.render(line, True, TEXT), (6, 6))

    def _show(self, surface: Any) -> None:
        if self._window is None:
            pygame.display.init()
            pygame.display.set_caption("amigo_env")
            self._window = pygame.display.set_mode((self.size, self.size))
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        self._window.blit(surface, (0, 0))
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._window is not None:
            pygame.display.quit()
            self._window = None


def _odometry_in_world(env: AmigoEnv) -> list[Pose]:
    """The odometry path drawn from the episode's true start (so its drift shows), or in the
    odometry frame when the true pose is unknown."""
    path = env.odometry_path
    if not path or not env.true_path:
        return list(path)
    start_true, start_odometry = env.true_path[0], path[0]
    return [start_true.compose(p.relative_to(start_odometry)) for p in path]


def _bounds(env: AmigoEnv, odometry: list[Pose]) -> tuple[float, float, float, float]:
    """The world area to draw (mm): the walls, or the path's surroundings."""
    if env.world is not None and len(env.world.geometry.segments):
        seg = np.asarray(env.world.geometry.segments)
        xs, ys = np.concatenate([seg[:, 0], seg[:, 2]]), np.concatenate([seg[:, 1], seg[:, 3]])
        return (
            xs.min() - MARGIN_MM,
            ys.min() - MARGIN_MM,
            xs.max() + MARGIN_MM,
            ys.max() + MARGIN_MM,
        )
    points = np.array([(p.x, p.y) for p in odometry] or [(0.0, 0.0)])
    cx, cy = points.mean(axis=0)
    span = max(NO_WORLD_SPAN_MM, float(np.abs(points - (cx, cy)).max()) + MARGIN_MM)
    return cx - span, cy - span, cx + span, cy + span
