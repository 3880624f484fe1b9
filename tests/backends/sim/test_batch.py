"""BatchSim: robots stepped together equal robots stepped alone; only the given rows move."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from amigo_env.state import Pose, RobotState
from backends.commands import vel2
from backends.sim.backend import SimBackend, SimWorld
from backends.sim.batch import BatchSim, RowStreams
from backends.sim.worlds import load_world


def robots(n: int, seed: int) -> list[SimBackend]:
    world = load_world("room1")
    backends = [SimBackend(world=world) for _ in range(n)]
    for i, backend in enumerate(backends):
        backend.reset(seed=seed + i, options={"random_pose": True})
    return backends


def assert_same_state(a: RobotState, b: RobotState) -> None:
    np.testing.assert_array_equal(a.sonar, b.sonar)
    for field in fields(RobotState):
        if field.name != "sonar":
            assert getattr(a, field.name) == getattr(b, field.name), field.name


def test_batched_cycles_equal_cycles_alone() -> None:
    batched, alone = robots(4, seed=3), robots(4, seed=3)
    try:
        batch = BatchSim(batched)
        for k in range(60):
            for i in range(4):
                left, right = 300.0 + 50 * i, 350.0 - 40 * (k % 5)
                batched[i].command(vel2(left, right))
                alone[i].command(vel2(left, right))
            batch.step_cycle(range(4))
            for a, b in zip(batched, alone, strict=True):
                assert_same_state(a.read(), b.next_cycle())
    finally:
        for backend in batched + alone:
            backend.close()


def test_only_the_given_rows_advance() -> None:
    backends = robots(3, seed=0)
    try:
        before = [b.read() for b in backends]
        BatchSim(backends).step_cycle([1])
        after = [b.read() for b in backends]
        assert after[0] is before[0] and after[2] is before[2]
        assert after[1].cycle == before[1].cycle + 1
    finally:
        for backend in backends:
            backend.close()


def test_robots_must_be_alone_in_lockstep_worlds() -> None:
    with SimWorld("box") as world:
        first = world.add_robot()
        world.add_robot(pose=Pose(1000, 1000, 0))
        with pytest.raises(ValueError, match="backend 0 must be alone in a lockstep world"):
            BatchSim([first])
    realtime = SimBackend(world="box", clock="realtime")
    try:
        with pytest.raises(ValueError, match="'realtime' clock"):
            BatchSim([realtime])
    finally:
        realtime.close()


def test_row_streams_draw_each_row_from_its_own_generator() -> None:
    streams = RowStreams([np.random.default_rng(1), np.random.default_rng(2)])
    draws = streams.standard_normal((2, 3))
    np.testing.assert_array_equal(draws[1], np.random.default_rng(2).standard_normal(3))
    with pytest.raises(ValueError, match="2 generators cannot draw 3 rows"):
        streams.random((3, 3))
