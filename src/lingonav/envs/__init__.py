"""Gymnasium environments; importing this package registers them.

    import gymnasium as gym
    import lingonav.envs  # noqa: F401  (registers the ids)
    env = gym.make("lingonav/PointNav-v0")
    vec = gym.make_vec("lingonav/PointNav-v0", num_envs=16)  # native batched vector env

``gym.make("lingonav.envs:lingonav/PointNav-v0")`` imports and registers in one go.
"""

from __future__ import annotations

import gymnasium as gym

ENV_IDS: dict[str, str] = {
    "lingonav/PointNav-v0": "pointnav",
    "lingonav/RoomNav-v0": "roomnav",
    "lingonav/VLN-v0": "vln",
    "lingonav/ObjectNav-v0": "objectnav",
}


def register_envs() -> None:
    """Register every lingonav environment id with Gymnasium (idempotent)."""
    for env_id, task in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="lingonav.envs.nav_env:NavEnv",
            vector_entry_point="lingonav.envs.nav_env:NavVectorEnv",
            kwargs={"task": task},
            max_episode_steps=None,
        )


register_envs()

from lingonav.envs import navnf_env  # noqa: E402,F401  (registers lingonav/NavNF-v0)
