"""Fixtures: a simulated robot served over real loopback TCP."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from amigo_env.models import AMIGO_SH, RobotModel
from backends.aria.server import RobotServer
from backends.sim.backend import SimBackend, SimWorld
from backends.sim.sonar import SonarConfig


@dataclass
class Served:
    """A realtime world, one robot in it, and the TCP server that serves the robot."""

    world: SimWorld
    robot: SimBackend
    server: RobotServer

    @property
    def url(self) -> str:
        return self.server.url

    def close(self) -> None:
        self.server.close()
        self.world.close()


def serve(model: RobotModel = AMIGO_SH, **server_options: Any) -> Served:
    """A served robot in ``box`` with exact odometry and noise-free sonar (close it after use)."""
    quiet = SonarConfig(noise_std_mm=0.0, noise_rel=0.0)
    world = SimWorld("box", seed=3, clock="realtime", odometry="none", sonar=quiet)
    try:
        robot = world.add_robot(model, keepalive=False)
        server = RobotServer(robot, "127.0.0.1", 0, **server_options)
    except BaseException:
        world.close()
        raise
    return Served(world, robot, server)


@pytest.fixture
def served() -> Iterator[Served]:
    """The default served AmigoBot."""
    s = serve()
    yield s
    s.close()


@pytest.fixture
def serve_robot() -> Iterator[Callable[..., Served]]:
    """A factory of served robots (``serve_robot(model, idle_timeout=...)``), closed after the
    test."""
    made: list[Served] = []

    def make(model: RobotModel = AMIGO_SH, **server_options: Any) -> Served:
        made.append(serve(model, **server_options))
        return made[-1]

    yield make
    for s in made:
        s.close()
