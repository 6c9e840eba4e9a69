"""The task registry: every task is one unit, and every reader comes from the registry."""

from __future__ import annotations

import pickle
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import lingonav.envs  # noqa: F401  (registers the ids)
from lingonav.envs import env_ids
from lingonav.tasks.registry import TASK_MODULES, TaskSpec, get_task, make_batch, task_names, tasks
from lingonav.world.house import generate_house

SRC = Path(__file__).resolve().parents[1] / "src" / "lingonav"
SMALL = {"houses": 1, "episodes_per_house": 3, "rooms": (4, 5), "resolution": 32}


def test_all_six_families_are_registered() -> None:
    assert set(task_names()) >= {"pointnav", "roomnav", "vln", "objectnav", "navnf", "street", "imagenav"}
    for name, spec in tasks().items():
        assert spec.name == name == spec.episode_type.task
        assert spec.kind in ("grid", "graph")
        assert spec.success, f"{name}: no success rule text"
        assert spec.actions, f"{name}: no action names"
        spec.config_type()  # every config has defaults


def test_episode_types_parse_without_importing_task_modules() -> None:
    # A fresh interpreter that imports only the episode module must read every task's episodes
    # (NAV-NF's once failed unless lingonav.tasks.navnf happened to be imported).
    code = (
        "from lingonav.tasks.episode import episode_from_dict\n"
        "ep = episode_from_dict({'task': 'navnf', 'episode_id': 'e', 'scene_id': 's', 'feasible': False})\n"
        "assert type(ep).__name__ == 'NavNFEpisode', type(ep)\n"
        "ep = episode_from_dict({'task': 'street', 'episode_id': 'e', 'scene_id': 's', 'city': 'c'})\n"
        "assert type(ep).__name__ == 'StreetEpisode'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_episode_round_trip_for_every_task() -> None:
    from lingonav.tasks.episode import episode_from_dict

    for spec in tasks().values():
        ep = spec.episode_type(episode_id="e0", scene_id="s0")
        back = episode_from_dict(ep.to_dict())
        assert type(back) is spec.episode_type and back == ep


def test_unknown_task_is_a_clear_error() -> None:
    with pytest.raises(KeyError, match="registered tasks: pointnav"):
        get_task("imagenet")
    with pytest.raises(ValueError, match="kind must be"):
        TaskSpec(name="pointnav", episode_type=get_task("pointnav").episode_type, config_type=object,
                 make_batch=None, sample=None, kind="mesh")  # fmt: skip


@pytest.mark.parametrize("task", task_names(sampled=True))
def test_sampler_and_expert_for_every_task(task: str) -> None:
    """Each task's sampler gives valid episodes and its batch's expert solves them all."""
    spec = get_task(task)
    if spec.world == "city":  # a city region (street routes)
        from lingonav.world.city import CityStyle, generate_region

        scene = generate_region(CityStyle("tiny", size=400.0), 3, 0)
    else:
        scene = generate_house(3, rooms=(5, 7))
    episodes = spec.sample(scene, 4, seed=1, split="train")
    assert len(episodes) == 4 and all(e.task == task and e.scene_id == scene.id for e in episodes)
    assert spec.sample(scene, 4, seed=1, split="train") == episodes  # deterministic in the seed
    batch = make_batch(task, {scene.id: scene}, len(episodes))
    for slot, ep in enumerate(episodes):
        batch.load(slot, ep)
    for _ in range(batch.config.max_steps + 1):
        if batch.done.all():
            break
        batch.step(batch.expert_actions())
    results = [batch.result(b) for b in range(len(episodes))]
    assert [r["metrics"]["success"] for r in results] == [1.0] * len(episodes), task
    route = spec.reference_route
    assert route is not None
    points, _goal = route(scene, episodes[0])
    assert np.asarray(points).shape[1] == 2


@pytest.mark.parametrize("env_id", sorted(env_ids()))
def test_env_rejects_unknown_keywords(env_id: str) -> None:
    with pytest.raises(TypeError, match="typo"):
        gym.make(env_id, typo=1, **SMALL)
    with pytest.raises(TypeError, match="typo"):
        gym.make_vec(env_id, num_envs=2, typo=1, **SMALL)


def test_env_takes_task_and_reward_settings() -> None:
    vec = gym.make_vec("lingonav/PointNav-v0", num_envs=2, success_distance=0.2, success_bonus=10.0, max_steps=77, **SMALL)
    cfg = vec.unwrapped.batch.config
    assert (cfg.success_distance, cfg.rewards.success_bonus, cfg.max_steps) == (0.2, 10.0, 77)
    env = gym.make("lingonav/VLN-v0", success_distance=1.5, **SMALL)
    assert env.unwrapped.batch.config.success_distance == 1.5
    with pytest.raises(TypeError, match="pointgoal_convention"):
        gym.make("lingonav/RoomNav-v0", pointgoal_convention="habitat", **SMALL)  # a PointNav setting


@pytest.mark.parametrize("env_id", sorted(env_ids()))
def test_env_determinism_and_pickling(env_id: str) -> None:
    def run(env: gym.Env) -> list:
        obs, _ = env.reset(seed=3)
        out = [obs]
        rng = np.random.default_rng(0)
        for _ in range(6):
            obs, r, term, trunc, _ = env.step(int(rng.integers(1, 3)))
            out.append((obs, r))
            if term or trunc:
                obs, _ = env.reset()
        return out

    a = run(gym.make(env_id, **SMALL).unwrapped)
    env = gym.make(env_id, **SMALL).unwrapped
    clone = pickle.loads(pickle.dumps(env))
    for x, y in zip(a, run(clone)):
        assert repr(x) == repr(y)


#: Comparisons against a task's name (``task == "vln"``, ``in ("vln", "objectnav")``).
_BRANCH = re.compile(r"""(==|!=|\bin)\s*\(?\s*["'](pointnav|roomnav|vln|objectnav|navnf|street)["']""")


def test_no_task_name_branches_outside_task_modules() -> None:
    """Adding a task touches its module: nothing else may branch on a task's name."""
    own = {m.rsplit(".", 1)[1] + ".py" for m in TASK_MODULES}
    # Benchmark suites and format converters are about one family/format each by design.
    exempt_dirs = {"bench"}
    exempt_files = {"export.py"}  # R2R <- VLN, REVERIE <- ObjectNav, Habitat <- PointNav: the formats' own mapping
    hits = []
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC)
        if (rel.parts[0] == "tasks" and rel.name in own) or rel.parts[0] in exempt_dirs or rel.name in exempt_files:
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if _BRANCH.search(line) and not line.lstrip().startswith("#"):
                hits.append(f"{rel}:{n}: {line.strip()}")
    assert not hits, "task-name branches outside the task modules:\n" + "\n".join(hits)


def test_sampling_settings_reach_the_in_memory_episodes() -> None:
    env = gym.make("lingonav/PointNav-v0", max_geodesic=3.0, min_geodesic=2.0, **SMALL).unwrapped
    d = [e.geodesic_distance for e in env.episodes]
    assert d and all(2.0 <= x <= 3.0 for x in d)
