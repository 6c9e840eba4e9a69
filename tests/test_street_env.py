"""``lingonav/Street-v0``: Gymnasium's checker, its observations against the task batch's, the
vector env against single envs, and its keywords."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lingonav.envs
from lingonav.envs.street_env import MAX_INSTRUCTION_TOKENS, StreetEnv, StreetVectorEnv

ID = "lingonav/Street-v0"
SMALL = {"houses": 1, "episodes_per_house": 6}


def test_street_env_passes_check_env_and_is_registered() -> None:
    assert ID in lingonav.envs.ENV_IDS and gym.spec(ID).max_episode_steps == 80
    env = gym.make(ID, seed=0, **SMALL)
    assert isinstance(env.unwrapped, StreetEnv)
    check_env(env.unwrapped)
    obs, _info = env.reset(seed=1)
    assert set(obs) == {"instruction", "panorama", "compass", "candidate_heading", "candidate_distance", "candidate_mask",
                        "candidate_features"}  # fmt: skip
    assert obs["instruction"].shape == (MAX_INSTRUCTION_TOKENS,) and obs["panorama"].shape == (8, 104)
    assert env.action_space.n == env.unwrapped.k + 1 and env.unwrapped.k >= 8


def test_observations_and_steps_are_the_task_batch_ones() -> None:
    env = gym.make(ID, seed=0, **SMALL).unwrapped
    obs, info = env.reset(seed=2)
    batch = env.batch
    ep = batch.episodes[0]
    assert info["episode_id"] == ep.episode_id
    words = [env.vocab.itos[i] for i in obs["instruction"] if i > 0]
    from lingonav.language.speaker import tokenize

    assert words == tokenize(ep.text(batch.config.parts))[:MAX_INSTRUCTION_TOKENS]
    raw = batch.observe()
    for key in ("panorama", "candidate_heading", "candidate_distance", "candidate_features"):
        np.testing.assert_array_equal(obs[key], raw[key][0])
    np.testing.assert_array_equal(obs["candidate_mask"], raw["candidate_mask"][0].astype(np.int8))
    # Action k + 1 moves to candidate k: replay the reference route, then STOP (action 0) succeeds.
    g = env.batch.street_scenes[ep.scene_id].navgraph
    total = 0.0
    for nxt in ep.path[1:]:
        k = int(np.flatnonzero(env.batch.candidate_arrays(env.k)["node"][0] == g.index(nxt))[0])
        obs, r, term, trunc, info = env.step(k + 1)
        total += r
        assert not term and not trunc
    obs, r, term, trunc, info = env.step(0)
    assert term and not trunc and info["success"] and info["metrics"]["success"] == 1.0
    assert total + r == pytest.approx(ep.distance + batch.config.success_bonus)
    assert {"oracle_success", "spl", "ndtw", "tc", "spd", "sed", "error_distance", "moves"} <= set(info["metrics"])
    # An index beyond the candidates stays put for a step.
    env.reset(seed=2)
    before = env.batch.path(0)
    _, r, term, trunc, _ = env.step(env.action_space.n - 1)
    assert env.batch.path(0) == before and r == 0.0 and not term


def test_vector_env_equals_single_envs() -> None:
    n, steps = 2, 12
    vec = gym.make_vec(ID, num_envs=n, seed=0, **SMALL)
    assert isinstance(vec.unwrapped, StreetVectorEnv)
    rng = np.random.default_rng(0)
    actions = rng.integers(1, 3, size=(steps, n))
    obs, info = vec.reset(seed=10)
    singles = [gym.make(ID, seed=0, **SMALL).unwrapped for _ in range(n)]
    s_obs = [s.reset(seed=10 + i)[0] for i, s in enumerate(singles)]
    for i in range(n):
        assert info["episode_id"][i] == singles[i].batch.episodes[0].episode_id
        for key in obs:
            np.testing.assert_array_equal(obs[key][i], s_obs[i][key])
    for t in range(steps):
        obs, r, term, trunc, info = vec.step(actions[t])
        for i in range(n):
            o, rs, te, tr, _ = singles[i].step(int(actions[t, i]))
            assert rs == pytest.approx(r[i]) and te == term[i] and tr == trunc[i]
            for key in obs:
                np.testing.assert_array_equal(obs[key][i], o[key])
            assert not (te or tr)  # no ends within 12 moves of 200+ m routes: no autoreset to align


def test_street_keywords() -> None:
    env = gym.make(ID, seed=0, instructions="classic", success_distance=20.0, parts=("route",), **SMALL).unwrapped
    assert env.batch.config.success_distance == 20.0 and env.batch.config.parts == ("route",)
    assert all(e.city == "gridport" and e.route_text.startswith("Continue for") for e in env.episodes)
    with pytest.raises(gym.error.Error, match="city"):
        gym.make(ID, city="atlantis", **SMALL)
    with pytest.raises(gym.error.Error, match="1..2 regions"):
        gym.make(ID, split="test", houses=3, episodes_per_house=2)
    with pytest.raises(TypeError, match="typo"):
        gym.make(ID, typo=1, **SMALL)
    with pytest.raises(gym.error.Error, match="instructions"):
        gym.make(ID, instructions="poetry", **SMALL)
    with pytest.raises(gym.error.Error, match="data="):
        gym.make(ID, data="somewhere", **SMALL)
    with pytest.raises(gym.error.Error, match="1..1 regions"):
        gym.make(ID, split="dev", houses=2, episodes_per_house=2)


def test_instruction_text_is_observed_when_asked() -> None:
    env = gym.make(ID, seed=0, instruction_text=True, **SMALL)
    check_env(env.unwrapped)
    space = env.observation_space["instruction_text"]
    assert isinstance(space, gym.spaces.Text) and space.max_length >= 2048
    obs, _ = env.reset(seed=3)
    batch = env.unwrapped.batch
    assert obs["instruction_text"] == batch.episodes[0].text(batch.config.parts) and space.contains(obs["instruction_text"])
    obs, *_ = env.step(1)
    assert obs["instruction_text"] == batch.episodes[0].text(batch.config.parts)  # the whole episode long
    assert "instruction_text" not in gym.make(ID, seed=0, **SMALL).observation_space.spaces  # off by default
    vec = gym.make_vec(ID, num_envs=2, seed=0, instruction_text=True, parts=("goal",), **SMALL)
    obs, _ = vec.reset(seed=0)
    assert vec.observation_space.contains(obs)
    assert list(obs["instruction_text"]) == [e.text(("goal",)) for e in vec.unwrapped.batch.episodes]
    with pytest.raises(TypeError, match="instruction_text"):
        gym.make(ID, instruction_text="yes", **SMALL)
