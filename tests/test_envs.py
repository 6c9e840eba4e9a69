"""Gymnasium environments: check_env on every id, and the native vector env against single envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lingonav.envs  # noqa: F401  (registers the ids)
from lingonav.envs import ENV_IDS

SMALL = {"houses": 1, "episodes_per_house": 3, "rooms": (4, 5), "resolution": 32}


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env(env_id):
    env = gym.make(env_id, **SMALL).unwrapped
    check_env(env, skip_render_check=True)


def _rollout_single(env_id: str, seed: int, actions: np.ndarray) -> list:
    env = gym.make(env_id, seed=0, **SMALL).unwrapped
    obs, info = env.reset(seed=seed)
    log = [(info["episode_id"], {k: np.array(v) for k, v in obs.items()})]
    for a in actions:
        obs, r, term, trunc, info = env.step(int(a))
        log.append((float(r), term, trunc, {k: np.array(v) for k, v in obs.items()}))
        if term or trunc:
            obs, info = env.reset()
            log.append((info["episode_id"], {k: np.array(v) for k, v in obs.items()}))
    return log


@pytest.mark.parametrize("env_id", ["lingonav/PointNav-v0", "lingonav/ObjectNav-v0"])
def test_vector_env_equals_single_envs(env_id):
    n, steps = 3, 25
    vec = gym.make_vec(env_id, num_envs=n, seed=0, **SMALL)
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert type(vec).__name__ == "NavVectorEnv"  # native, not a Sync/Async wrapper
    rng = np.random.default_rng(0)
    k = vec.single_action_space.n
    actions = rng.integers(1 if "Object" in env_id else 0, k, size=(steps, n))
    actions[::7] = 0  # some STOPs so that episodes end and autoreset
    obs, info = vec.reset(seed=10)
    vlog = [[(info["episode_id"][i], {key: v[i] for key, v in obs.items()})] for i in range(n)]
    pending = np.zeros(n, dtype=bool)
    for t in range(steps):
        obs, r, term, trunc, info = vec.step(actions[t])
        for i in range(n):
            if pending[i]:  # this step autoreset env i: its observation is the new episode's first
                vlog[i].append(("reset", {key: v[i] for key, v in obs.items()}))
            else:
                vlog[i].append((float(r[i]), bool(term[i]), bool(trunc[i]), {key: v[i] for key, v in obs.items()}))
        pending = term | trunc
    for i in range(n):
        # The single env sees the actions that were not swallowed by autoresets.
        single_actions, skip = [], False
        for t in range(steps):
            if skip:
                skip = False
                continue
            single_actions.append(actions[t, i])
            entry = vlog[i][1 + t]
            if entry[0] != "reset" and (entry[1] or entry[2]):
                skip = True
        slog = _rollout_single(env_id, 10 + i, np.array(single_actions))
        v = [e for e in vlog[i]]
        assert v[0][0] == slog[0][0]
        flat_v = [e[-1] for e in v]
        flat_s = [e[-1] for e in slog]
        m = min(len(flat_v), len(flat_s))
        assert m > steps // 2
        for a, b in zip(flat_v[:m], flat_s[:m]):
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
        rv = [e[0] for e in v if e[0] != "reset" and isinstance(e[0], float)]
        rs = [e[0] for e in slog if isinstance(e[0], float)]
        np.testing.assert_allclose(rv[: len(rs)], rs[: len(rv)])
