"""Stable-Baselines3 trains on the native vector env through lingonav.envs.sb3.NavVecEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")

import lingonav.envs  # noqa: E402,F401
from lingonav.envs.sb3 import NavVecEnv  # noqa: E402

SMALL = {"houses": 2, "episodes_per_house": 4, "rooms": (4, 5), "sensors": ()}


def test_same_step_autoreset_and_terminal_observation() -> None:
    venv = NavVecEnv(gym.make_vec("lingonav/PointNav-v0", num_envs=3, seed=0, **SMALL))
    obs = venv.reset()
    assert set(obs) == {"pointgoal"} and obs["pointgoal"].shape == (3, 2)
    # STOP ends every episode at once: SB3 wants the next episode's first observation back now.
    venv.step_async(np.zeros(3, dtype=np.int64))
    obs2, rewards, dones, infos = venv.step_wait()
    assert dones.all() and rewards.dtype == np.float32
    for i in range(3):
        assert infos[i]["TimeLimit.truncated"] is False
        np.testing.assert_array_equal(infos[i]["terminal_observation"]["pointgoal"], obs["pointgoal"][i])
        assert "success" in infos[i]["metrics"] and "episode_id" in infos[i]
    # The returned observation is the new episode's start: the inner env reports it as such.
    inner = venv.venv
    np.testing.assert_array_equal(obs2["pointgoal"], inner._observe()["pointgoal"])
    assert not inner._autoreset.any()
    # A step after that is an ordinary step of the new episodes (no swallowed action).
    venv.step_async(np.ones(3, dtype=np.int64))
    _, _, dones, _ = venv.step_wait()
    assert not dones.any()


def test_truncation_is_flagged_for_value_bootstrap() -> None:
    venv = NavVecEnv(gym.make_vec("lingonav/PointNav-v0", num_envs=2, seed=1, max_steps=3, **SMALL))
    venv.reset()
    for _ in range(3):
        venv.step_async(np.full(2, 2, dtype=np.int64))  # turning never stops
        _, _, dones, infos = venv.step_wait()
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)


def test_sb3_ppo_learns_a_few_steps() -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(NavVecEnv(gym.make_vec("lingonav/PointNav-v0", num_envs=4, seed=0, max_steps=40, **SMALL)))
    model = PPO("MultiInputPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(512)
    assert model.num_timesteps >= 512
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (4,)


def test_rejects_other_envs() -> None:
    with pytest.raises(TypeError, match="lingonav vector env"):
        NavVecEnv(gym.make_vec("CartPole-v1", num_envs=2))
