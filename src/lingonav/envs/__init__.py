"""Gymnasium environments; importing this package registers them.

    import gymnasium as gym
    import lingonav.envs  # noqa: F401  (registers the ids)
    env = gym.make("lingonav/PointNav-v0")
    vec = gym.make_vec("lingonav/PointNav-v0", num_envs=16)  # native batched vector env

``gym.make("lingonav.envs:lingonav/PointNav-v0")`` imports and registers in one go. Every id
comes from the task registry (:mod:`lingonav.tasks.registry`): a task with an ``env_id`` has
an environment. Each registration's ``max_episode_steps`` is the ``max_steps`` of the config
its env uses by default (``default_config`` of the entry point's class), so Gymnasium's
``TimeLimit`` and the task truncate on the same step. The environments are documented in
:mod:`lingonav.envs.nav_env`, :mod:`lingonav.envs.street_env` and :mod:`lingonav.envs.navnf_env`.

A trained checkpoint runs in its task's env (:mod:`lingonav.envs.checkpoints`)::

    env = lingonav.envs.make_for_checkpoint("agent.pt", seed=0)  # the settings it was trained with
    policy = lingonav.envs.CheckpointPolicy("agent.pt", env=env)
    run = policy.run_episode(env, seed=0)                         # actions, rewards, info["metrics"]

(A NAV-NF checkpoint's env observes the task's own sensors, ``task_sensors=...``, off by
default: :mod:`lingonav.envs.navnf_env`.)
"""

from __future__ import annotations

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator

from lingonav.tasks.registry import TaskSpec, tasks


def env_ids() -> dict[str, str]:
    """Gymnasium id -> task name, for every registered task that has an environment."""
    return {s.env_id: s.name for s in tasks().values() if s.env_id is not None}


def default_max_steps(spec: TaskSpec) -> int | None:
    """The step limit of ``spec``'s env when given no settings (its ``spec.max_episode_steps``).

    The entry point's class says which config it uses by default (``default_config(spec)``;
    NAV-NF's is not the registry's plain ``GraphTaskConfig``); without one, the task's config
    type. An entry point that cannot be imported falls back to the task's config here, and
    ``gym.make`` then reports the import error itself.
    """
    try:
        env_class = load_env_creator(spec.env_entry_point)
    except (ImportError, AttributeError):
        env_class = None
    make_config = getattr(env_class, "default_config", None)
    config = make_config(spec) if make_config is not None else spec.config_type()
    steps = getattr(config, "max_steps", None)
    return int(steps) if steps is not None else None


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
            max_episode_steps=default_max_steps(spec),
        )


register_envs()

#: Gymnasium id -> task name (as registered above).
ENV_IDS: dict[str, str] = env_ids()

from lingonav.envs.checkpoints import CheckpointPolicy, checkpoint_env_kwargs, make_for_checkpoint  # noqa: I001

__all__ = ["ENV_IDS", "CheckpointPolicy", "checkpoint_env_kwargs", "default_max_steps", "env_ids", "make_for_checkpoint",
           "register_envs"]  # fmt: skip
