"""Vector envs: Gymnasium's sync and async vector envs and SB3's SubprocVecEnv, seeded."""

from __future__ import annotations

from functools import partial

import gymnasium
import numpy as np
import pytest
from stable_baselines3.common.vec_env import SubprocVecEnv

import amigo_env  # noqa: F401  (registers the environments)


def run_vector(mode: str, seed: int, steps: int = 20) -> list[np.ndarray]:
    envs = gymnasium.make_vec("amigo_env/Wander-v0", num_envs=2, vectorization_mode=mode)
    try:
        obs, infos = envs.reset(seed=seed)
        envs.action_space.seed(seed)
        trace = [obs]
        for _ in range(steps):
            obs, rewards, _terminated, _truncated, infos = envs.step(envs.action_space.sample())
            trace += [obs, rewards]
        assert "odometry_pose" in infos and "sonar_mm" in infos
        return trace
    finally:
        envs.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_env_is_reproducible(mode: str) -> None:
    first, again = run_vector(mode, 3), run_vector(mode, 3)
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    # The sub-envs get different seeds, so they differ from each other.
    assert not np.array_equal(first[0][0], first[0][1])


def test_sync_and_async_agree() -> None:
    sync, asynchronous = run_vector("sync", 8, steps=5), run_vector("async", 8, steps=5)
    assert all(np.array_equal(a, b) for a, b in zip(sync, asynchronous, strict=True))


def test_sb3_subproc_vec_env_is_reproducible() -> None:
    # The "module:" prefix lets a fresh worker import amigo_env (forked ones have it already;
    # fork keeps this test quick, the training tests start fresh processes).
    make = partial(gymnasium.make, "amigo_env:amigo_env/Wander-v0")
    venv = SubprocVecEnv([make, make], start_method="fork")
    try:
        traces = []
        for _ in range(2):
            venv.seed(21)
            trace = [venv.reset()]
            actions = np.tile([0.3, 0.5], (2, 1)).astype(np.float32)
            for _ in range(10):
                obs, rewards, _dones, infos = venv.step(actions)
                trace += [obs, rewards]
            assert "true_pose" in infos[0]
            traces.append(trace)
    finally:
        venv.close()
    assert all(np.array_equal(a, b) for a, b in zip(*traces, strict=True))
    assert not np.array_equal(traces[0][0][0], traces[0][0][1])
