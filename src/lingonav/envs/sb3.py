"""Stable-Baselines3 on lingonav: :class:`NavVecEnv`, an SB3 ``VecEnv`` over the native vector env.

SB3 rejects a Gymnasium ``VectorEnv`` and expects its own ``VecEnv`` protocol, whose
autoreset happens on the *same* step (the returned observation of a finished sub-env is
the first of its next episode; the last one is in ``infos[i]["terminal_observation"]``),
while :class:`~lingonav.envs.nav_env.NavVectorEnv` resets on the next step, Gymnasium's
default. This adapter keeps the batched, single-process simulator (no ``DummyVecEnv`` of
single envs, no subprocesses) and translates::

    import gymnasium as gym
    from stable_baselines3 import PPO
    from lingonav.envs.sb3 import NavVecEnv

    venv = NavVecEnv(gym.make_vec("lingonav/PointNav-v0", num_envs=16, sensors=(), seed=0))
    PPO("MultiInputPolicy", venv, n_steps=128).learn(50_000)

``infos[i]`` carries ``"TimeLimit.truncated"`` (SB3 bootstraps the value of truncated
episodes), ``"terminal_observation"``, and on the last step of an episode its ``"metrics"``
(success, SPL, ...) and ``"success"``. Wrap it in SB3's ``VecMonitor`` for episode returns.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as e:  # pragma: no cover - exercised only without the extra
    raise ImportError("lingonav.envs.sb3 needs stable-baselines3: pip install 'lingonav[sb3]'") from e


class NavVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a lingonav ``NavVectorEnv`` (same-step autoreset; see the module docstring).

    Args:
        venv: a lingonav native vector env (``gym.make_vec("lingonav/...", num_envs=N)``, or the
            class itself); its ``num_envs`` sub-envs become SB3's.
    """

    def __init__(self, venv: Any) -> None:
        inner = getattr(venv, "unwrapped", venv)
        if not hasattr(inner, "_load") or not hasattr(inner, "batch"):
            raise TypeError(f"NavVecEnv wraps a lingonav vector env (gym.make_vec('lingonav/...')), not {type(venv).__name__}")
        self.venv = inner
        super().__init__(inner.num_envs, inner.single_observation_space, inner.single_action_space)
        self._actions: np.ndarray | None = None

    # --- the VecEnv protocol -------------------------------------------------------------
    def reset(self) -> dict[str, np.ndarray]:
        seeds = [s for s in self._seeds if s is not None]
        seed = [int(s) for s in self._seeds] if len(seeds) == self.num_envs else None  # type: ignore[arg-type]
        obs, info = self.venv.reset(seed=seed)
        self._reset_seeds()
        ids = info.get("episode_id")
        self.reset_infos = [{"episode_id": ids[i]} if ids is not None else {} for i in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)

    def step_wait(self) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None, "step_async first"
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = np.asarray(terminated | truncated, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for key in ("metrics", "success"):
            vals, mask = info.get(key), info.get(f"_{key}")
            if vals is None or mask is None:
                continue
            for i in np.flatnonzero(mask & dones):
                infos[i][key] = (
                    {k: v[i].item() for k, v in vals.items() if not k.startswith("_")} if isinstance(vals, dict) else vals[i].item()
                )
        ended = np.flatnonzero(dones).tolist()
        for i in ended:
            infos[i]["terminal_observation"] = {k: np.array(v[i]) for k, v in obs.items()}
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if ended:
            # Same-step autoreset: start the next episodes now, so the next step acts in them.
            for i in ended:
                infos[i]["episode_id"] = self.venv._load(i).episode_id
            self.venv._autoreset[ended] = False
            fresh = self.venv._observe()
            obs = {k: v.copy() for k, v in obs.items()}
            for k in obs:
                obs[k][ended] = fresh[k][ended]
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render() if getattr(self.venv, "render_mode", None) else None
        return list(frames) if frames is not None else [None] * self.num_envs

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        out = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [out for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]
