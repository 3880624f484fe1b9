"""Many independent simulated robots stepped together, with one batched sonar cast per cycle.

A ``BatchSim`` drives N ``SimBackend`` robots, each alone in its own private ``SimWorld`` (its own
clock, physics space and noise generator), all sharing one static ``World`` (walls and ray-cast
index), so robot ``i`` behaves exactly as it would on its own. Each cycle every robot's firmware,
physics and encoders run as in ``SimWorld.step_cycle``; then the sonars of all robots that share
the walls fire in one ``SonarArray.measure`` call over all their poses, each row's noise drawn
from that robot's own generator, exactly the draws its world would have made. The two halves of
the cycle are the world's own ``SimWorld.move_robots`` and ``SimWorld.finish_cycle``.

Units: mm, radians for true poses, seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np

from amigo_env.models import RobotModel
from backends.sim.backend import SimBackend, SimRobot
from backends.sim.sonar import SonarConfig


class RowStreams:
    """Random draws of shape ``(n, k)`` whose row ``i`` comes from generator ``i``.

    ``SonarArray.measure`` takes one generator for a batch of poses; this hands it each robot's
    own, so a batched reading equals the one each robot's world would have taken alone.
    """

    def __init__(self, generators: Sequence[np.random.Generator]) -> None:
        self.generators = generators

    def _rows(self, draw: str, size: tuple[int, int]) -> np.ndarray:
        rows, cols = size
        if rows != len(self.generators):
            raise ValueError(f"{len(self.generators)} generators cannot draw {rows} rows")
        out = np.empty(size)
        for i, rng in enumerate(self.generators):
            out[i] = getattr(rng, draw)(cols)
        return out

    def standard_normal(self, size: tuple[int, int]) -> np.ndarray:
        return self._rows("standard_normal", size)

    def random(self, size: tuple[int, int]) -> np.ndarray:
        return self._rows("random", size)


class BatchSim:
    """Steps N single-robot simulator backends together.

    Args:
        backends: lock-step ``SimBackend`` handles, each the only robot of its own world. Worlds
            may share a ``World``; robots sharing its walls, model and sonar model fire their
            sonars in one batch.

    Raises:
        ValueError: a backend shares its world with another robot or runs the realtime clock.
    """

    def __init__(self, backends: Sequence[SimBackend]) -> None:
        for i, backend in enumerate(backends):
            if len(backend.sim.robots) != 1 or backend.sim.clock != "lockstep":
                raise ValueError(
                    f"backend {i} must be alone in a lockstep world, got "
                    f"{len(backend.sim.robots)} robots on the {backend.sim.clock!r} clock"
                )
        self.backends = list(backends)
        # Robots with the same walls, model and beam model cast their sonars in one batch.
        kinds: dict[tuple[int, RobotModel, SonarConfig], int] = {}
        self._kind = [
            kinds.setdefault((id(array.geometry), array.model, array.config), len(kinds))
            for array in (backend.robot.sonar_array for backend in self.backends)
        ]

    def __len__(self) -> int:
        return len(self.backends)

    def step_cycle(self, rows: Sequence[int] | np.ndarray) -> None:
        """Advance the worlds of ``rows`` by one robot cycle each (the others stand still)."""
        groups: dict[int, list[SimRobot]] = {}
        for i in rows:
            sim = self.backends[i].sim
            with sim.lock:
                sim._check_open()
                sim.move_robots()
            robot = self.backends[i].robot
            if robot.firmware.sonar_enabled:
                groups.setdefault(self._kind[i], []).append(robot)
        for group in groups.values():
            fire_sonars(group)
        for i in rows:
            sim = self.backends[i].sim
            with sim.lock:
                sim.finish_cycle()


def fire_sonars(robots: Sequence[SimRobot]) -> None:
    """New sonar readings for robots that share one ``SonarArray`` setup, in one cast."""
    array = robots[0].sonar_array
    poses = np.array([robot.body.pose for robot in robots])
    streams = cast(np.random.Generator, RowStreams([robot.rng for robot in robots]))
    readings = array.measure(poses, streams)
    readings.flags.writeable = False
    for robot, ranges in zip(robots, readings, strict=True):
        robot.sonar = ranges
