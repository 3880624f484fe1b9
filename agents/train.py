"""``amigo train``: train a stable-baselines3 agent, evaluating it as it learns.

The output directory receives ``model.zip`` (saved at every evaluation and at the end),
``metrics.json`` (the run's settings and every evaluation) and, when TensorBoard is installed,
TensorBoard logs under ``tb/``. Ctrl-C stops training cleanly and keeps what was trained.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.evaluate import (
    ALGOS,
    METRICS_FILE,
    MODEL_FILE,
    Summary,
    add_env_arguments,
    env_kwargs,
    run_episodes,
)
from agents.rllib import add_arguments as rllib_arguments
from amigo_env.errors import NotAvailableError

HELP = "train a stable-baselines3 agent (PPO by default) on an environment, or PPO on Ray RLlib"

VEC_KINDS = ("batched", "dummy", "subproc")
"""How ``--num-envs`` envs run (see ``make_vec_env``)."""

log = logging.getLogger(__name__)


def require_sb3() -> Any:
    """The ``stable_baselines3`` module, or ``NotAvailableError`` naming the ``rl`` extra."""
    try:
        import stable_baselines3
    except ImportError as err:
        raise NotAvailableError("training and evaluating learned agents", "rl") from err
    return stable_baselines3


def make_env(env_id: str, kwargs: dict[str, Any], worker: bool = False) -> Any:
    """One monitored env; in a subprocess worker Ctrl-C is left to the training process, which
    then stops the workers itself."""
    import gymnasium
    from stable_baselines3.common.monitor import Monitor

    import amigo_env  # noqa: F401  (registers the environments in a fresh worker)

    if worker:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return Monitor(gymnasium.make(env_id, **kwargs))


def default_vec(env_id: str, num_envs: int) -> str:
    """How ``num_envs`` envs run by default: ``dummy`` for one, ``batched`` for several of an
    env with a batched simulator (``vector_entry_point``), else ``subproc``."""
    import gymnasium

    if num_envs == 1:
        return "dummy"
    # A "module:id" names the module that registers the id.
    spec = gymnasium.spec(env_id.rpartition(":")[2])
    return "batched" if spec.vector_entry_point is not None else "subproc"


def make_vec_env(
    env_id: str, kwargs: dict[str, Any], num_envs: int, vec: str, workers: int = 1
) -> Any:
    """``num_envs`` copies of the env: all robots in one batched simulator (``batched``, split
    across ``workers`` processes), or separate envs in one process (``dummy``) or one process
    each (``subproc``)."""
    from functools import partial

    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if vec == "batched":
        from agents.sb3_vec import make_sb3_vec_env

        return make_sb3_vec_env(env_id, num_envs, workers=workers, **kwargs)
    if workers != 1:
        raise ValueError(f"workers split the batched simulator; --vec {vec} takes no --workers")

    worker = vec == "subproc"
    fns: list[Callable[[], Any]] = [
        partial(make_env, env_id, kwargs, worker) for _ in range(num_envs)
    ]
    if worker:
        return SubprocVecEnv(fns, start_method="forkserver")
    return DummyVecEnv(fns)


def train(
    env_id: str,
    *,
    algo: str = "ppo",
    steps: int = 100_000,
    out: str | Path = "runs/train",
    seed: int = 0,
    num_envs: int = 1,
    vec: str | None = None,
    workers: int = 1,
    eval_every: int = 10_000,
    eval_episodes: int = 5,
    env_kwargs: dict[str, Any] | None = None,
    algo_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train ``algo`` on ``env_id`` for ``steps`` env steps; returns the metrics it saved.

    Evaluation episodes are seeded ``seed + 10_000 + i``, apart from the training seeds.
    """
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; valid: {list(ALGOS)}")
    if steps < 1 or num_envs < 1 or eval_episodes < 1 or eval_every < 0:
        raise ValueError(
            f"need steps >= 1, num_envs >= 1, eval_episodes >= 1 and eval_every >= 0; got "
            f"steps={steps}, num_envs={num_envs}, eval_episodes={eval_episodes}, "
            f"eval_every={eval_every}"
        )
    sb3 = require_sb3()
    import gymnasium
    from stable_baselines3.common.callbacks import BaseCallback

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    kwargs = dict(env_kwargs or {})
    vec = vec or default_vec(env_id, num_envs)
    metrics: dict[str, Any] = {
        "env_id": env_id,
        "algo": algo,
        "seed": seed,
        "num_envs": num_envs,
        "vec": vec,
        "workers": workers,
        "steps_requested": steps,
        "env_kwargs": kwargs,
        "evaluations": [],
    }
    eval_seed = seed + 10_000
    started = time.monotonic()

    def save(model: Any) -> None:
        model.save(out / MODEL_FILE)
        metrics["steps_done"] = int(model.num_timesteps)
        metrics["wall_time_s"] = time.monotonic() - started
        (out / METRICS_FILE).write_text(json.dumps(metrics, indent=2) + "\n")

    class Progress(BaseCallback):
        """Progress bar, periodic evaluation and checkpoints."""

        def __init__(self) -> None:
            super().__init__()
            self.bar: Any = None
            self.next_eval = eval_every

        def _on_training_start(self) -> None:
            if progress:
                from tqdm import tqdm

                self.bar = tqdm(total=steps, unit="step", desc=f"{algo} {env_id}")

        def _on_step(self) -> bool:
            if self.bar is not None:
                self.bar.update(self.model.n_envs)
            if eval_every and self.num_timesteps >= self.next_eval:
                self.next_eval += eval_every
                self.evaluate()
            return True

        def evaluate(self) -> None:
            summary = Summary.of(run_episodes(self.model, eval_env, eval_episodes, eval_seed))
            record = {"timesteps": int(self.num_timesteps), **summary.as_dict()}
            record["wall_time_s"] = time.monotonic() - started
            metrics["evaluations"].append(record)
            self.logger.record("eval/mean_return", summary.mean_return)
            self.logger.record("eval/mean_collisions", summary.mean_collisions)
            if self.bar is not None:
                self.bar.set_postfix(eval_return=f"{summary.mean_return:.1f}")
            log.info("evaluation at %d steps: %s", self.num_timesteps, summary)
            save(self.model)

        def close(self) -> None:
            if self.bar is not None:
                self.bar.close()

    venv = make_vec_env(env_id, kwargs, num_envs, vec, workers)
    eval_env = gymnasium.make(env_id, **kwargs)
    callback = Progress()
    logger = None
    try:
        model = getattr(sb3, algo.upper())(
            "MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **(algo_kwargs or {})
        )
        if importlib.util.find_spec("tensorboard"):
            from stable_baselines3.common.logger import configure

            # Our own logger, so its writer thread is closed with the run.
            logger = configure(str(out / "tb"), ["tensorboard"])
            model.set_logger(logger)
        metrics["interrupted"] = False
        try:
            model.learn(total_timesteps=steps, callback=callback)
        except KeyboardInterrupt:
            metrics["interrupted"] = True
            log.warning("training interrupted at %d steps; saving", model.num_timesteps)
        callback.close()
        if not metrics["interrupted"]:
            callback.evaluate()
        save(model)
    finally:
        callback.close()
        if logger is not None:
            logger.close()
        eval_env.close()
        venv.close()
    return metrics


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_env_arguments(parser)
    parser.add_argument("--algo", choices=ALGOS, default="ppo", help="algorithm (default ppo)")
    parser.add_argument("--steps", type=int, default=100_000, help="env steps to train for")
    parser.add_argument("--out", default="runs/train", help="output directory")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument(
        "--num-envs",
        type=int,
        default=1,
        help="parallel envs (default 1); with --engine rllib, robots per env runner",
    )
    parser.add_argument(
        "--vec",
        choices=VEC_KINDS,
        help="batched: all robots in one batched simulator (default when > 1 for simulator "
        "ids); dummy: separate envs in this process; subproc: one process each",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="with --vec batched: split the robots across this many processes (default 1)",
    )
    parser.add_argument(
        "--engine",
        choices=("sb3", "rllib"),
        default="sb3",
        help="stable-baselines3 (default) or Ray RLlib PPO (the scale extra; docs/scale.md)",
    )
    rllib_arguments(parser)
    parser.add_argument(
        "--eval-every", type=int, default=10_000, help="evaluate every N steps (0: only at the end)"
    )
    parser.add_argument("--eval-episodes", type=int, default=5, help="episodes per evaluation")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.engine == "rllib":
        from agents.rllib import run as run_rllib

        return run_rllib(args, env_kwargs(args))
    try:
        metrics = train(
            args.env,
            algo=args.algo,
            steps=args.steps,
            out=args.out,
            seed=args.seed,
            num_envs=args.num_envs,
            vec=args.vec,
            workers=args.workers,
            eval_every=args.eval_every,
            eval_episodes=args.eval_episodes,
            env_kwargs=env_kwargs(args),
            progress=not args.no_progress,
        )
    except ValueError as err:
        raise SystemExit(f"amigo train: {err}") from err
    last = metrics["evaluations"][-1] if metrics["evaluations"] else None
    state = "interrupted" if metrics["interrupted"] else "done"
    print(
        f"{state}: {metrics['steps_done']} steps in {metrics['wall_time_s']:.1f} s; "
        f"saved {Path(args.out) / MODEL_FILE} and {Path(args.out) / METRICS_FILE}"
    )
    if last is not None:
        print(
            f"last evaluation: return {last['mean_return']:.2f} +- {last['std_return']:.2f}, "
            f"collisions {last['mean_collisions']:.2f}, "
            f"distance {last['mean_distance_mm'] / 1000:.2f} m"
        )
    return 130 if metrics["interrupted"] else 0
