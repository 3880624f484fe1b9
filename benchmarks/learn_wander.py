"""Does learning pay? PPO on Wander-v0 against the thesis's hand-written behaviours.

Trains stable-baselines3's PPO (default hyperparameters, 4 envs in one process, 512 steps each
per update) on ``amigo_env/Wander-v0`` in room1 for ``--steps`` env steps (default 300,000:
a few minutes of wall time on a quiet 2-core machine), then scores it and the hand-written agents
on the same 20 seeded evaluation episodes (seeds 100,000 onwards, never used in training):

- Braitenberg: the thesis's Example 1 (weights ``[1 1.5 2 -2 -1.5 -1 0 0]``, 70 mm/s);
- avoid: ARIA's wander (constant 80 mm/s plus avoid-front), as the thesis recorded with;
- the same two at 300 mm/s, since Wander rewards speed and the thesis's speeds cap their
  returns (about 93 and 107 per 1000-step episode);
- random: uniform actions, for scale.

Prints training wall time and each agent's mean return, collisions, distance and mean speed.
Target: PPO's mean return above Braitenberg's.

    .venv/bin/python benchmarks/learn_wander.py [--steps N] [--seed S] [--out DIR]
    .venv/bin/python benchmarks/learn_wander.py --model DIR   # score a model trained before
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import gymnasium

import amigo_env  # noqa: F401  (registers the environments)
from agents.evaluate import METRICS_FILE, Summary, load_model, run_episodes
from agents.policies import AvoidAgent, BraitenbergAgent, RandomAgent, layout_of
from agents.train import train

ENV_ID = "amigo_env/Wander-v0"
EVAL_SEED = 100_000
EVAL_EPISODES = 20


MATCHED_SPEED = 300.0
"""mm/s for the faster hand-written agents."""


def report(name: str, summary: Summary) -> None:
    speed = summary.mean_distance_mm / (summary.mean_length * 0.1)
    print(
        f"  {name:<20} {summary.mean_return:8.1f} +- {summary.std_return:6.1f}"
        f"   collisions {summary.mean_collisions:4.2f}"
        f"   distance {summary.mean_distance_mm / 1000:6.1f} m"
        f"   length {summary.mean_length:5.0f}   speed {speed:4.0f} mm/s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300_000, help="PPO training budget")
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--out", help="keep the trained model here (default: a temporary dir)")
    parser.add_argument("--model", help="skip training: score the model amigo train saved here")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        if args.model:
            out = Path(args.model)
            metrics = json.loads((out / METRICS_FILE).read_text())
            wall = metrics["wall_time_s"]
        else:
            out = Path(args.out or tmp)
            start = time.monotonic()
            metrics = train(
                ENV_ID,
                steps=args.steps,
                out=out,
                seed=args.seed,
                num_envs=4,
                vec="dummy",
                eval_every=max(args.steps // 5, 1),
                eval_episodes=5,
                algo_kwargs={"n_steps": 512},
                progress=False,
            )
            wall = time.monotonic() - start
        env = gymnasium.make(ENV_ID)
        try:
            layout = layout_of(env)
            agents = {
                "ppo": load_model(out),
                "braitenberg": BraitenbergAgent(layout),
                "avoid": AvoidAgent(layout),
                "braitenberg 300mm/s": BraitenbergAgent(layout, base_speed=MATCHED_SPEED),
                "avoid 300mm/s": AvoidAgent(layout, velocity=MATCHED_SPEED),
                "random": RandomAgent(layout, seed=args.seed),
            }
            summaries = {
                name: Summary.of(run_episodes(agent, env, EVAL_EPISODES, EVAL_SEED))
                for name, agent in agents.items()
            }
        finally:
            env.close()

    print(
        f"PPO on {ENV_ID}: {metrics['steps_done']} steps in {wall:.0f} s "
        f"({metrics['steps_done'] / wall:.0f} steps/s including evaluations)"
    )
    for record in metrics["evaluations"]:
        print(f"  after {record['timesteps']:>7} steps: return {record['mean_return']:7.1f}")
    print(f"mean return over the same {EVAL_EPISODES} episodes (seeds {EVAL_SEED}...):")
    for name, summary in summaries.items():
        report(name, summary)
    ppo, braitenberg = summaries["ppo"].mean_return, summaries["braitenberg"].mean_return
    verdict = "beats" if ppo > braitenberg else "does not beat"
    print(f"PPO {verdict} Braitenberg ({ppo:.1f} vs {braitenberg:.1f})")


if __name__ == "__main__":
    main()
