"""The batched vector env split across worker processes: same rows as one process, errors, close."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import amigo_env  # noqa: F401  (registers the environments)
from amigo_env.envs.parallel import ParallelVectorEnv
from amigo_env.envs.vector import AmigoVectorEnv
from amigo_env.errors import BackendClosed, ConfigError, UnknownWorldError

ENV_ID = "amigo_env/Wander-v0"


def make(num_envs: int, workers: int, **kwargs: object):
    return gymnasium.make_vec(
        ENV_ID,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        workers=workers,
        **{"world": "box", **kwargs},
    )


def rollout(env, steps: int, seed: int = 7) -> list:
    """Everything a seeded run returns, with actions that drive into walls (ends, resets)."""
    rng = np.random.default_rng(0)
    trace: list = [env.reset(seed=seed)]
    for _ in range(steps):
        trace.append(env.step(rng.uniform(-0.3, 1.0, (env.num_envs, 2)).astype(np.float32)))
    return trace


def assert_same(a: object, b: object) -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for key in a:
            assert_same(a[key], b[key])
    elif isinstance(a, tuple | list):
        assert isinstance(b, tuple | list) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


@pytest.mark.parametrize(
    ("mode", "full_info"),
    [(AutoresetMode.NEXT_STEP, False), (AutoresetMode.SAME_STEP, True)],
)
def test_rows_are_those_of_one_process(mode: AutoresetMode, full_info: bool) -> None:
    one = make(5, 1, autoreset_mode=mode, full_info=full_info, max_episode_steps=40)
    split = make(5, 2, autoreset_mode=mode, full_info=full_info, max_episode_steps=40)
    try:
        assert isinstance(one, AmigoVectorEnv) and isinstance(split, ParallelVectorEnv)
        assert split.sizes == [3, 2]
        assert split.observation_space == one.observation_space
        first, second = rollout(one, 90), rollout(split, 90)
        # Episodes ended and restarted on both shards.
        ended = np.array([step[2] | step[3] for step in first[1:]])
        assert ended[:, :3].any() and ended[:, 3:].any()
        assert_same(first, second)
    finally:
        one.close()
        split.close()


def test_partial_reset_per_shard_and_sub_env_access() -> None:
    env = make(3, 3, autoreset_mode=AutoresetMode.DISABLED, render_mode="rgb_array")
    single = make(3, 1, autoreset_mode=AutoresetMode.DISABLED, render_mode="rgb_array")
    try:
        for venv in (env, single):
            venv.reset(seed=1)
            venv.step(np.full((3, 2), 0.5, dtype=np.float32))
        mask = np.array([False, True, False])
        assert_same(
            env.reset(seed=4, options={"reset_mask": mask}),
            single.reset(seed=4, options={"reset_mask": mask}),
        )
        np.testing.assert_array_equal(env.render_env(2), single.render_env(2))
        assert env.env_attr(1, "dt") == 0.1
        env.set_env_attr(1, "render_size", 64)
        assert env.env_attr(1, "render_size") == 64 and env.env_attr(0, "render_size") == 600
        assert env.call_env(2, "render").shape == single.render_env(2).shape
        with pytest.raises(ValueError, match=r"index must be in \[0, 3\)"):
            env.render_env(3)
        # Rows of shard 0 live in this process; what cannot travel from a worker is an error,
        # and the worker carries on.
        assert env.env_attr(0, "backend") is env._local.envs[0].backend
        with pytest.raises(TypeError, match="pickle"):
            env.env_attr(2, "backend")
        assert env.env_attr(2, "dt") == 0.1
        # A worker's exception is raised here, with the worker's traceback.
        with pytest.raises(ValueError, match="action must be finite") as raised:
            env.call_env(2, "step", np.array([np.nan, 0.0], dtype=np.float32))
        assert any("in vector env worker 2" in note for note in raised.value.__notes__)
    finally:
        env.close()
        single.close()


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="workers must be an integer in"):
        make(2, 3)
    with pytest.raises(ValueError, match="workers must be an integer in"):
        make(2, 0)
    # A shard's own error, and the workers started for the others are joined.
    with pytest.raises(ConfigError, match="unknown task"):
        make(2, 2, task="dance")
    assert not [p for p in multiprocessing.active_children() if p.name == "amigo-vector-worker"]
    with pytest.raises(UnknownWorldError, match="no such file"):
        make(2, 2, world="no/such/room.map")


def test_bad_actions_name_the_row_and_the_env_keeps_working() -> None:
    env = make(4, 2)
    try:
        env.reset(seed=0)
        actions = np.zeros((4, 2), dtype=np.float32)
        actions[3, 1] = np.nan
        with pytest.raises(ValueError, match="actions row 3 must be finite"):
            env.step(actions)
        with pytest.raises(ValueError, match=r"shape \(4, 2\)"):
            env.step(np.zeros((3, 2), dtype=np.float32))
        with pytest.raises(ConfigError, match="unknown reset options"):
            env.reset(options={"teleport": True})
        observations, *_ = env.step(np.zeros((4, 2), dtype=np.float32))
        assert observations.shape == (4, 12)
    finally:
        env.close()


def test_a_dead_worker_is_reported_and_close_still_works() -> None:
    env = make(2, 2)
    env.reset(seed=0)
    victim = env._processes[0]  # shard 1's
    os.kill(victim.pid, signal.SIGKILL)
    victim.join(5)
    with pytest.raises(BackendClosed, match="worker 1 exited"):
        env.step(np.zeros((2, 2), dtype=np.float32))
    env.close()
    env.close()
    assert not any(process.is_alive() for process in env._processes)
    with pytest.raises(ConfigError, match="closed"):
        env.reset()


def test_ctrl_c_while_workers_answer_breaks_the_env_cleanly() -> None:
    env = make(2, 2)

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    try:
        env.reset(seed=0)
        env.set_env_attr(1, "pause", time.sleep)  # a sub-env "method" that keeps worker 1 busy
        signal.setitimer(signal.ITIMER_REAL, 0.1)
        with pytest.raises(KeyboardInterrupt):
            env.call_env(1, "pause", 1.0)
        # Worker 1's late reply must not pass for the answer to the next request.
        with pytest.raises(BackendClosed, match="interrupted"):
            env.step(np.zeros((2, 2), dtype=np.float32))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        env.close()
    assert not any(process.is_alive() for process in env._processes)
