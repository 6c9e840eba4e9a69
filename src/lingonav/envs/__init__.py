"""Gymnasium environments; importing this package registers them.

    import gymnasium as gym
    import lingonav.envs  # noqa: F401  (registers the ids)
    env = gym.make("lingonav/PointNav-v0")
    vec = gym.make_vec("lingonav/PointNav-v0", num_envs=16)  # native batched vector env

``gym.make("lingonav.envs:lingonav/PointNav-v0")`` imports and registers in one go. Every id
comes from the task registry (:mod:`lingonav.tasks.registry`): a task with an ``env_id`` has
an environment.
"""

from __future__ import annotations

import gymnasium as gym

from lingonav.tasks.registry import tasks


def env_ids() -> dict[str, str]:
    """Gymnasium id -> task name, for every registered task that has an environment."""
    return {s.env_id: s.name for s in tasks().values() if s.env_id is not None}


def register_envs() -> None:
    """Register every lingonav environment id with Gymnasium (idempotent)."""
    for spec in tasks().values():
        if spec.env_id is None or spec.env_id in gym.registry:
            continue
        gym.register(
            id=spec.env_id,
            entry_point=spec.env_entry_point,
            vector_entry_point=spec.vector_entry_point,
            kwargs={"task": spec.name, **spec.env_kwargs},
            max_episode_steps=None,
        )


register_envs()

#: Gymnasium id -> task name (as registered above).
ENV_IDS: dict[str, str] = env_ids()
