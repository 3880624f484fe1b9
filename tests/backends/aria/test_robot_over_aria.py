"""The Robot API on the ``aria`` backend, against the served simulator."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
import pytest

from amigo_env import Robot
from amigo_env.errors import BackendClosed

if TYPE_CHECKING:
    from conftest import Served


def test_robot_by_address_drives_reads_and_disconnects(served: Served) -> None:
    robot = Robot(served.url, connect_timeout=5.0)
    try:
        assert robot.backend.name == "aria"
        robot.move_to(0.0, 0.0, 0.0)
        assert robot.get_pose().x == pytest.approx(0.0)
        sonar = robot.read_sonar()
        assert sonar.shape == (8,) and np.all(sonar > 0)
        robot.set_vel(200)
        deadline = time.monotonic() + 5.0
        while robot.get_pose().x < 100:
            assert time.monotonic() < deadline
            robot.sleep(100)
        robot.stop()
    finally:
        robot.disconnect()
    with pytest.raises(BackendClosed):
        robot.get_pose()
    deadline = time.monotonic() + 5.0
    while served.robot.read().vel > 0.5:
        assert time.monotonic() < deadline, "the robot was not stopped on disconnect"
        time.sleep(0.05)
