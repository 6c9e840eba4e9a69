"""Gymnasium environments: check_env on every id, and the native vector env against single envs."""

from __future__ import annotations

import itertools
import warnings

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
    check_env(env)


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


# --- documentation --------------------------------------------------------------------------
OUTLINE = ("Description", "Action Space", "Observation Space", "Rewards", "Starting State", "Episode End",
           "Arguments", "Version History")  # fmt: skip


def test_env_modules_have_gymnasium_docstring_outline():
    import importlib

    from lingonav.tasks.registry import get_task

    by_module: dict[str, list[str]] = {}
    for env_id, task in ENV_IDS.items():
        by_module.setdefault(get_task(task).env_entry_point.split(":")[0], []).append(env_id)
    assert set(by_module) >= {"lingonav.envs.nav_env", "lingonav.envs.navnf_env"}
    for module, ids in by_module.items():
        doc = importlib.import_module(module).__doc__
        positions = [doc.find(f"## {h}\n") for h in OUTLINE]
        assert all(p >= 0 for p in positions) and positions == sorted(positions), (module, positions)
        for env_id in ids:
            assert env_id in doc, (module, env_id)
    assert "pointgoal_convention" in importlib.import_module("lingonav.envs.nav_env").__doc__


# --- rendering ------------------------------------------------------------------------------
_AGENT, _GOAL = (214, 39, 40), (255, 200, 0)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_render_returns_rgb_frames_single_and_vector(env_id):
    env = gym.make(env_id, render_mode="rgb_array", seed=0, **SMALL).unwrapped
    assert "rgb_array" in env.metadata["render_modes"] and env.metadata["render_fps"] > 0
    assert env.render().dtype == np.uint8  # before any reset: a blank frame of the right kind
    obs, _ = env.reset(seed=4)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    if "rgb" in obs:  # the egocentric camera where the task renders one
        np.testing.assert_array_equal(frame, obs["rgb"])
    else:
        assert frame.shape == (256, 256, 3) and (frame == _AGENT).all(axis=2).any()
    vec = gym.make_vec(env_id, num_envs=3, render_mode="rgb_array", seed=0, **SMALL)
    assert vec.metadata["render_modes"] == ["rgb_array"] and vec.render_mode == "rgb_array"
    vec.reset(seed=4)
    frames = vec.render()
    assert isinstance(frames, tuple) and len(frames) == 3
    np.testing.assert_array_equal(frames[0], frame)  # sub-env 0 reset with seed 4 = the single env reset with 4
    with pytest.warns(UserWarning, match="render mode"):
        assert gym.make(env_id, **SMALL).unwrapped.render() is None  # no render mode: Gymnasium's None


def _goal_pixels(frame):
    return (frame == _GOAL).all(axis=2)


def test_topdown_map_draws_agent_and_goal_where_they_are():
    from lingonav.envs.render import TopDownMap

    env = gym.make("lingonav/PointNav-v0", render_mode="rgb_array", sensors=(), seed=0, **SMALL).unwrapped
    env.reset(seed=1)
    first = env.render()
    assert first.shape == (256, 256, 3)
    ep, scene = env.batch.episodes[0], env.scenes[env.batch.episodes[0].scene_id]
    tm = env._topdown
    assert isinstance(tm, TopDownMap)
    (gc, gr), (ac, ar) = tm.to_pixels(scene, np.array([ep.goal_position, ep.start_position])).round().astype(int)
    assert tuple(first[gr, gc]) == _GOAL and tuple(first[ar, ac]) == _AGENT
    for a in (1, 1, 1, 3, 1, 1):
        env.step(a)
    moved = env.render()
    xy, _, _ = env.batch.pose(0)
    (c, r), = tm.to_pixels(scene, xy[None]).round().astype(int)
    assert tuple(moved[r, c]) == _AGENT and not np.array_equal(first, moved)
    # The same view asked for explicitly, and the egocentric view needs a camera.
    assert gym.make("lingonav/PointNav-v0", render_mode="rgb_array", render_view="topdown", **SMALL).unwrapped.render().shape == (256, 256, 3)
    with pytest.raises(ValueError, match="egocentric"):
        gym.make("lingonav/VLN-v0", render_view="egocentric", **SMALL)
    # Graph tasks: ObjectNav's goal viewpoints are starred.
    env = gym.make("lingonav/ObjectNav-v0", render_mode="rgb_array", seed=0, **SMALL).unwrapped
    env.reset(seed=2)
    frame, ep = env.render(), env.batch.episodes[0]
    g = env.scenes[ep.scene_id].navgraph
    for c, r in env._topdown.to_pixels(env.scenes[ep.scene_id], g.positions[[g.index(n) for n in ep.goal_nodes], :2]).round().astype(int):
        assert tuple(frame[r, c]) == _GOAL


# --- vector info ----------------------------------------------------------------------------
def _same_info(native, sync, where):
    assert set(native) == set(sync), (where, sorted(native), sorted(sync))
    for key, value in sync.items():
        if isinstance(value, dict):
            _same_info(native[key], value, f"{where}.{key}")
        elif key.startswith("_"):
            np.testing.assert_array_equal(native[key], value, err_msg=f"{where}.{key}")
        else:
            mask = sync[f"_{key}"]
            assert native[key].dtype == value.dtype, (where, key)
            np.testing.assert_array_equal(native[key][mask], value[mask], err_msg=f"{where}.{key}")


@pytest.mark.parametrize("env_id", ["lingonav/PointNav-v0", "lingonav/ObjectNav-v0", "lingonav/VLN-v0", "lingonav/NavNF-v0"])
def test_vector_info_follows_gymnasium_masks_like_sync_vector_env(env_id):
    n, steps = 3, 24
    kw = dict(SMALL, seed=0, max_steps=6)
    native = gym.make_vec(env_id, num_envs=n, **kw)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **kw)
    assert type(native).__name__.endswith("VectorEnv") and type(sync).__name__ == "SyncVectorEnv"
    _, ni = native.reset(seed=10)
    _, si = sync.reset(seed=10)
    _same_info(ni, si, "reset")
    assert ni["_episode_id"].all() and isinstance(ni["episode_id"][0], str)
    rng = np.random.default_rng(1)
    actions = rng.integers(0, native.single_action_space.n, size=(steps, n))
    actions[actions == 0] = 1
    actions[::5, 0] = 0  # some answers; the rest end by the step limit
    pending, ended_total, restarts = np.zeros(n, dtype=bool), 0, 0
    for t in range(steps):
        _, r, term, trunc, ni = native.step(actions[t])
        _, r2, term2, trunc2, si = sync.step(actions[t])
        np.testing.assert_array_equal(term, term2)
        np.testing.assert_array_equal(trunc, trunc2)
        np.testing.assert_allclose(r, r2)
        _same_info(ni, si, f"step {t}")
        done = term | trunc
        # metrics exactly on the step an episode ends, episode ids exactly on autoreset steps
        np.testing.assert_array_equal(ni.get("_metrics", np.zeros(n, bool)), done)
        np.testing.assert_array_equal(ni.get("_episode_id", np.zeros(n, bool)), pending)
        np.testing.assert_array_equal(ni.get("_success", np.zeros(n, bool)), ~pending)
        if done.any():
            assert set(ni["metrics"]) >= {"success", "steps", "_success", "_steps"}
            np.testing.assert_array_equal(ni["metrics"]["_steps"], done)
            assert (ni["metrics"]["steps"][done] <= 6).all()
        ended_total += int(done.sum())
        restarts += int(pending.sum())
        pending = done
    assert ended_total >= n and restarts >= n  # the test saw ends and autoresets in every sub-env on average


# --- default dataset ------------------------------------------------------------------------
def test_default_env_has_enough_episodes_to_train_on():
    env = gym.make("lingonav/VLN-v0").unwrapped  # the house tasks share NavEnv's defaults
    assert len(env.episodes) >= 1000 and len(env.scenes) >= 32
    assert len({e.episode_id for e in env.episodes}) == len(env.episodes)
    nf = gym.make("lingonav/NavNF-v0").unwrapped
    assert len(nf.episodes) >= 120 and len(nf.scenes) >= 8
    assert {e.feasible for e in nf.episodes} == {True, False}


# --- step limits ----------------------------------------------------------------------------
def _never_answer(env) -> int:
    """An action that neither answers nor (for graph tasks) needs a candidate: a turn, or a no-op move."""
    return 2 if env.unwrapped.task_spec.kind == "grid" else env.action_space.n - 1


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_spec_max_episode_steps_and_time_limit_agree_with_the_task(env_id):
    spec = gym.spec(env_id)
    env = gym.make(env_id, sensors=(), **SMALL)
    assert spec.max_episode_steps == env.unwrapped.max_steps == env.unwrapped.batch.config.max_steps
    assert env.spec.max_episode_steps == spec.max_episode_steps  # gym.make wrapped it in TimeLimit
    env.reset(seed=0)
    a = _never_answer(env)
    for t in range(1, spec.max_episode_steps + 1):
        _, _, term, trunc, info = env.step(a)
        assert not term
        if trunc:
            break
    # The wrapper and the task truncate on the same step: the task's own end (its metrics) comes with it.
    assert t == spec.max_episode_steps and trunc and "metrics" in info
    assert info["metrics"]["steps"] == t and env.unwrapped.batch.done[0]


def test_max_steps_keyword_is_honoured_through_make_and_make_vec():
    def steps_to_truncation(env, limit=100):
        env.reset(seed=0)
        for t in range(1, limit):
            *_, trunc, info = env.step(env.action_space.n - 1)
            if trunc:
                return t, "metrics" in info
        return None, False

    vln = "lingonav/VLN-v0"  # registered max_episode_steps = 30
    assert steps_to_truncation(gym.make(vln, max_steps=7, **SMALL)) == (7, True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert steps_to_truncation(gym.make(vln, max_steps=45, max_episode_steps=45, **SMALL)) == (45, True)
    # Without max_episode_steps, gym.make's TimeLimit(30) cuts it short (the env cannot see it): it says so.
    env = gym.make(vln, max_steps=45, **SMALL)
    assert steps_to_truncation(env) == (30, False)
    with pytest.warns(UserWarning, match="max_episode_steps=45"):
        env.reset()
    # make_vec passes the registration's max_episode_steps to the vector env: max_steps wins over it.
    assert gym.make_vec(vln, num_envs=2, max_steps=7, **SMALL).unwrapped.max_steps == 7
    assert gym.make_vec(vln, num_envs=2, max_steps=45, **SMALL).unwrapped.max_steps == 45
    assert gym.make_vec(vln, num_envs=2, max_episode_steps=9, **SMALL).unwrapped.max_steps == 9
    assert gym.make_vec(vln, num_envs=2, **SMALL).unwrapped.max_steps == 30
    with pytest.raises(TypeError, match="disagree"):
        gym.make_vec(vln, num_envs=2, max_steps=7, max_episode_steps=9, **SMALL)
    vec = gym.make_vec("lingonav/PointNav-v0", num_envs=2, sensors=(), max_steps=5, **SMALL)
    vec.reset(seed=0)
    for t in range(1, 6):
        _, _, term, trunc, info = vec.step(np.array([2, 2]))
    assert trunc.all() and not term.any() and info["_metrics"].all()


# --- seeding --------------------------------------------------------------------------------
def _episode_sequence(env, resets: int = 16) -> list[str]:
    return [env.reset()[1]["episode_id"] for _ in range(resets)]


def test_unseeded_envs_draw_fresh_entropy_and_seeded_ones_are_unchanged():
    from lingonav.envs.nav_env import SlotDraws

    a = gym.make("lingonav/ObjectNav-v0", **SMALL).unwrapped
    b = gym.make("lingonav/ObjectNav-v0", **SMALL).unwrapped
    assert a.draw_seed != b.draw_seed
    assert _episode_sequence(a) != _episode_sequence(b)  # 3 episodes, 16 draws: equal with p = 3**-16
    # ... over the default world (seed 0's houses and episodes), like a dataset on disk
    seeded = gym.make("lingonav/ObjectNav-v0", seed=0, **SMALL).unwrapped
    assert [e.episode_id for e in a.episodes] == [e.episode_id for e in seeded.episodes]
    # Unseeded sub-envs of a SyncVectorEnv no longer play the same episodes.
    sync = gym.make_vec("lingonav/ObjectNav-v0", num_envs=3, vectorization_mode="sync", **SMALL)
    ids = [sync.reset()[1]["episode_id"].tolist() for _ in range(12)]
    assert len({tuple(col) for col in zip(*ids)}) == 3
    # A seed gives what it always gave: the draws of default_rng(seed) (+ i for sub-env i).
    for env in (gym.make("lingonav/ObjectNav-v0", seed=5, **SMALL).unwrapped, seeded):
        seed = env.draw_seed
        want = np.random.default_rng(seed).integers(len(env.episodes), size=SlotDraws.BLOCK)[:16]
        assert _episode_sequence(env) == [env.episodes[i].episode_id for i in want]
    vec = gym.make_vec("lingonav/ObjectNav-v0", num_envs=2, seed=5, **SMALL).unwrapped
    first = vec.reset()[1]["episode_id"]
    for i in range(2):
        k = np.random.default_rng(5 + i).integers(len(vec.episodes), size=SlotDraws.BLOCK)[0]
        assert first[i] == vec.episodes[k].episode_id


# --- observation buffers --------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ["lingonav/ObjectNav-v0", "lingonav/VLN-v0", "lingonav/NavNF-v0", "lingonav/PointNav-v0"])
def test_observations_are_fresh_arrays_that_later_steps_leave_alone(env_id):
    """The envs reuse internal buffers, never the arrays they hand out: an observation kept
    from one step is not changed by the next steps (autoresets included) and shares no memory
    with them."""
    kw = dict(SMALL, seed=0, max_steps=4, sensors=())
    vec = gym.make_vec(env_id, num_envs=3, **kw)
    single = gym.make(env_id, **kw).unwrapped
    rng = np.random.default_rng(2)
    kept = [vec.reset(seed=1)[0]]
    kept_single = [single.reset(seed=1)[0]]
    for t in range(10):  # ends every 4 steps at the latest: autoresets too
        kept.append(vec.step(rng.integers(0, vec.single_action_space.n, 3))[0])
        kept_single.append(single.step(int(rng.integers(0, single.action_space.n)))[0])
    copies = [{k: v.copy() for k, v in o.items()} for o in kept + kept_single]
    for t in range(4):
        vec.step(rng.integers(0, vec.single_action_space.n, 3))
        single.step(int(rng.integers(0, single.action_space.n)))
    for obs, snapshot in zip(kept + kept_single, copies):
        for key in obs:
            np.testing.assert_array_equal(obs[key], snapshot[key], err_msg=key)
    for group in (kept, kept_single):
        for a, b in itertools.pairwise(group):
            assert not any(np.shares_memory(a[key], b[key]) for key in a)


def test_env_bench_quick_writes_every_row(tmp_path):
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        import env_bench
    finally:
        sys.path.pop(0)
    out = tmp_path / "env_bench.json"
    env_bench.run(quick=True, out=out)
    doc = json.loads(out.read_text())
    assert doc["size"] == "quick" and {"load_avg_before", "load_avg_after", "cpus", "loaded"} <= set(doc["machine"])
    rows = doc["rows"]
    assert [(r["row"], r["batch"]) for r in rows] == [(n, b) for n in env_bench.ROWS for b in doc["settings"]["batches"]]
    for r in rows:
        assert len(r["trials"]) == doc["settings"]["trials"]
        for key in ("env_steps_per_s", "env_steps_per_s_median", "raw_steps_per_s", "raw_steps_per_s_median", "ratio",
                    "ratio_of_best", "cpu_ratio", "meets_target"):  # fmt: skip
            assert key in r
        assert r["env_steps_per_s"] >= r["env_steps_per_s_median"] > 0


# --- RoomNav's panorama, settings in their JSON form, and reset to a chosen episode -----------
def test_roomnav_panorama_keys_are_declared_and_settings_take_their_json_form():
    from lingonav.tasks.roomnav import PanoramaSensorConfig

    kw = {**SMALL, "sensors": ()}
    env = gym.make("lingonav/RoomNav-v0", seed=0, panorama={"depth": True, "width": 16, "height": 16}, **kw)
    inner = env.unwrapped
    assert inner.batch.config.panorama == PanoramaSensorConfig(depth=True, width=16, height=16)
    space = env.observation_space
    assert set(space) == {"target_room", "panorama_rgb", "panorama_depth"}
    assert space["panorama_rgb"].shape == (3, 16, 16, 3) and space["panorama_depth"].shape == (3, 16, 16, 1)
    check_env(inner)
    obs, _ = env.reset(seed=1)
    raw = inner.batch.observe()
    for key in ("panorama_rgb", "panorama_depth"):
        np.testing.assert_array_equal(obs[key], raw[key][0])
    assert obs["panorama_rgb"].any()  # rendered, not the zeros of an empty slot
    assert "panorama_rgb" not in gym.make("lingonav/RoomNav-v0", **kw).observation_space.spaces  # off by default
    # A whole config as a dict (a checkpoint's task_config), nested dicts and lists included.
    whole = gym.make("lingonav/RoomNav-v0", config={"turn_angle_deg": 30.0, "target_types": ["kitchen", "bedroom"],
                                                    "panorama": {"views": 3}}, **kw).unwrapped.batch.config  # fmt: skip
    assert whole.turn_angle_deg == 30.0 and whole.target_types == ("kitchen", "bedroom") and whole.panorama == PanoramaSensorConfig()
    with pytest.raises(TypeError, match="config: RoomNavConfig has no field"):
        gym.make("lingonav/RoomNav-v0", config={"turn_angel_deg": 30.0}, **kw)
    with pytest.raises(TypeError, match="PanoramaSensorConfig has no field"):
        gym.make("lingonav/RoomNav-v0", panorama={"colour": True}, **kw)


def test_reset_options_play_the_episode_asked_for():
    env = gym.make("lingonav/PointNav-v0", seed=0, **SMALL)
    ids = [e.episode_id for e in env.unwrapped.episodes]
    fresh = gym.make("lingonav/PointNav-v0", seed=0, **SMALL)
    drawn = [fresh.reset(seed=5)[1]["episode_id"], fresh.reset()[1]["episode_id"]]
    for want in ids:
        _, info = env.reset(seed=5, options={"episode_id": want})
        assert info["episode_id"] == want == env.unwrapped.batch.episodes[0].episode_id
    assert env.reset()[1]["episode_id"] == drawn[0]  # asking for an episode draws none
    assert env.reset(options={"episode_id": None})[1]["episode_id"] == drawn[1]
    with pytest.raises(ValueError, match="'nope' is not one of this env's 3 episodes"):
        env.reset(options={"episode_id": "nope"})
    with pytest.raises(ValueError, match="unknown option.*'episode'"):
        env.reset(options={"episode": ids[0]})
