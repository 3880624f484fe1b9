"""SB3 on the batched env: the same transitions as SB3's DummyVecEnv of separate envs; PPO runs."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

import amigo_env  # noqa: F401  (registers the environments)
from agents.sb3_vec import AmigoSB3VecEnv, make_sb3_vec_env
from agents.train import default_vec, train
from amigo_env.envs.vector import AmigoVectorEnv


@pytest.mark.parametrize("workers", [1, 2])
def test_adapter_matches_dummy_vec_env_with_terminal_observations(workers: int) -> None:
    kwargs = {"max_episode_steps": 25}
    batched = make_sb3_vec_env("amigo_env/GoalNav-v0", 3, workers=workers, **kwargs)
    separate = DummyVecEnv([partial(gymnasium.make, "amigo_env/GoalNav-v0", **kwargs)] * 3)
    try:
        batched.seed(7)
        separate.seed(7)
        np.testing.assert_array_equal(batched.reset(), separate.reset())
        rng = np.random.default_rng(1)
        done_rows = 0
        for _ in range(60):
            actions = rng.uniform(-0.3, 1.0, (3, 2)).astype(np.float32)
            obs, rewards, dones, infos = batched.step(actions)
            want_obs, want_rewards, want_dones, want_infos = separate.step(actions)
            np.testing.assert_array_equal(obs, want_obs)
            np.testing.assert_array_equal(rewards, want_rewards)
            np.testing.assert_array_equal(dones, want_dones)
            for got, want in zip(infos, want_infos, strict=True):
                if "terminal_observation" in want:
                    done_rows += 1
                    np.testing.assert_array_equal(
                        got["terminal_observation"], want["terminal_observation"]
                    )
                    assert got["TimeLimit.truncated"] == want["TimeLimit.truncated"]
                    assert "episode" in got  # VecMonitor's episode record
        assert done_rows >= 3
    finally:
        batched.close()
        separate.close()


def test_adapter_needs_same_step_autoreset() -> None:
    venv = AmigoVectorEnv(2)
    try:
        with pytest.raises(ValueError, match="SAME_STEP"):
            AmigoSB3VecEnv(venv)
    finally:
        venv.close()


@pytest.mark.parametrize("workers", [1, 2])
def test_adapter_reaches_the_sub_envs(workers: int) -> None:
    venv = make_sb3_vec_env(
        "amigo_env/Wander-v0", 2, workers=workers, render_mode="rgb_array", render_size=64
    )
    try:
        venv.reset()
        assert venv.get_attr("dt") == [0.1, 0.1]
        venv.set_attr("render_size", 32, indices=[1])
        assert venv.get_attr("render_size") == [64, 32]
        assert venv.env_method("render", indices=0)[0].shape == (64, 64, 3)
        assert len(venv.get_images()) == 2
    finally:
        venv.close()


@pytest.mark.slow
def test_ppo_trains_on_the_batched_env() -> None:
    venv = make_sb3_vec_env("amigo_env/Wander-v0", 8, world="box", max_episode_steps=100)
    try:
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.learn(total_timesteps=512)
        assert model.num_timesteps == 512
    finally:
        venv.close()


@pytest.mark.slow
def test_amigo_train_uses_the_batched_env_for_several_robots(tmp_path: Path) -> None:
    metrics = train(
        "amigo_env/Wander-v0",
        steps=256,
        out=tmp_path,
        num_envs=4,
        workers=2,
        eval_every=0,
        eval_episodes=1,
        env_kwargs={"world": "box", "max_episode_steps": 50},
        algo_kwargs={"n_steps": 32, "batch_size": 64, "n_epochs": 1},
        progress=False,
    )
    assert metrics["vec"] == "batched" and metrics["workers"] == 2
    assert metrics["steps_done"] == 256
    with pytest.raises(ValueError, match="--vec dummy takes no --workers"):
        train("amigo_env/Wander-v0", steps=8, out=tmp_path, num_envs=2, vec="dummy", workers=2)
    assert default_vec("amigo_env/WanderReal-v0", 4) == "subproc"
    assert default_vec("amigo_env/Wander-v0", 1) == "dummy"
