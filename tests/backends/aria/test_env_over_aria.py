"""The Gymnasium env on the ``aria`` backend completes an episode against the served simulator."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import gymnasium
import numpy as np

import amigo_env  # noqa: F401  (registers the envs)

if TYPE_CHECKING:
    from conftest import Served


def test_an_episode_on_aria_one_sip_per_step(served: Served) -> None:
    env = gymnasium.make(
        "amigo_env/Wander-v0", backend="aria", port=served.url, max_episode_steps=12
    )
    try:
        obs, _ = env.reset(seed=1)
        assert env.observation_space.contains(obs)
        steps = 0
        start = time.monotonic()
        truncated = terminated = False
        while not (terminated or truncated):
            action = np.full(env.action_space.shape, 0.3, dtype=np.float32)
            obs, reward, terminated, truncated, _ = env.step(action)
            assert env.observation_space.contains(obs)
            assert np.isfinite(reward)
            steps += 1
        elapsed = time.monotonic() - start
        assert steps == 12 and truncated
        # One robot cycle (100 ms SIP) per step, in real time.
        assert 12 * 0.1 * 0.7 < elapsed < 12 * 0.1 * 3.0
        assert served.robot.read().vel > 0  # the actions reached the robot
    finally:
        env.close()
    deadline = time.monotonic() + 5.0
    while served.server.session is not None:
        assert time.monotonic() < deadline, "closing the env did not end the robot session"
        time.sleep(0.02)
