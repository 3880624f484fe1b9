"""Gymnasium environments (registered on ``import amigo_env``).

Every task id runs ``amigo_env.envs.core:AmigoEnv``; tasks and robots are registrations with
different kwargs (``Explore-v0`` wraps it in the SLAM observation, see ``slam.wrapper``). The
simulator ids leave the backend to the config (``AMIGO_BACKEND``, a config file, or a
``backend=`` argument), so the same script can drive the real robot; the ``...Real`` ids select
the ``aria`` backend explicitly and are marked nondeterministic.
"""

from __future__ import annotations

from typing import Any

ENTRY_POINT = "amigo_env.envs.core:AmigoEnv"

VECTOR_ENTRY_POINT = "amigo_env.envs.vector:make_vector_env"
"""The native batched vector env of the simulator tasks (``vectorization_mode=
"vector_entry_point"``; ``workers=K`` splits it across K processes)."""

ENVS: dict[str, dict[str, Any]] = {
    "amigo_env/Wander-v0": {
        "kwargs": {"task": "wander"},
        "max_episode_steps": 1000,
        "vector_entry_point": VECTOR_ENTRY_POINT,
    },
    "amigo_env/GoalNav-v0": {
        "kwargs": {"task": "goalnav"},
        "max_episode_steps": 600,
        "vector_entry_point": VECTOR_ENTRY_POINT,
    },
    "amigo_env/WanderReal-v0": {
        "kwargs": {"task": "wander", "backend": "aria"},
        "max_episode_steps": 1000,
        "nondeterministic": True,
    },
    "amigo_env/GoalNavReal-v0": {
        "kwargs": {"task": "goalnav", "backend": "aria"},
        "max_episode_steps": 600,
        "nondeterministic": True,
    },
    "amigo_env/Explore-v0": {
        "entry_point": "slam.wrapper:make_explore_env",
        "max_episode_steps": 1000,
    },
}
"""Environment id -> ``gymnasium.register`` arguments."""

SIM_ENV_IDS = ("amigo_env/Wander-v0", "amigo_env/GoalNav-v0")
"""The task ids of ``AmigoEnv`` that run in the simulator by default (``Explore-v0`` is tested
with the SLAM wrapper)."""


def register_envs() -> None:
    """Register every amigo_env environment id with Gymnasium (idempotent)."""
    import gymnasium

    for env_id, spec in ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, **{"entry_point": ENTRY_POINT, **spec})
