"""Ray RLlib: one real PPO training iteration on a local Ray instance with two env runners."""

from __future__ import annotations

from pathlib import Path

import pytest

from amigo_env.cli import main

pytest.importorskip("ray.rllib")


@pytest.mark.slow
def test_amigo_train_runs_one_rllib_iteration_on_two_env_runners(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Two runners of two robots each; the train_batch_size env steps of the iteration are
    # sampled by them. train_rllib starts a local Ray instance and shuts it down at the end
    # (the suite's fixture then checks that no thread or socket is left behind).
    code = main(
        [
            "train",
            "--engine",
            "rllib",
            "--env",
            "amigo_env/Wander-v0",
            "--world",
            "box",
            "--num-env-runners",
            "2",
            "--num-envs",
            "2",
            "--iterations",
            "1",
            "--train-batch-size",
            "200",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "iteration 1:" in out
    steps = int(out.split("iteration 1: ")[1].split(" env steps")[0])
    assert steps >= 200
    assert any(tmp_path.iterdir())  # the checkpoint
