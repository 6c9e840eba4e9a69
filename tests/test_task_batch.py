"""The task batches' compiled step against plain references built from the simulators."""

from __future__ import annotations

import numpy as np
import pytest

from lingonav.tasks.registry import make_batch

from lingonav.datasets.generate import sample_episodes
from lingonav.envs.nav_env import SlotDraws
from lingonav.sim.graph_sim import GraphSim
from lingonav.sim.grid_sim import GridSim
from lingonav.tasks.batch import GraphTaskBatch
from lingonav.tasks.episode import ObjectNavEpisode
from lingonav.tasks.pointnav import goal_field
from lingonav.tasks.rewards import step_reward
from lingonav.world.house import generate_house


@pytest.fixture(scope="module")
def scenes():
    return {s.id: s for s in (generate_house(seed, rooms=(5, 7)) for seed in (301, 302))}


class _GraphReference:
    """One episode on its own GraphSim, scored the way GraphTaskBatch documents it."""

    def __init__(self, scene, episode, max_steps: int, success_distance: float) -> None:
        g = scene.navgraph
        self.g, self.max_steps = g, max_steps
        self.sim = GraphSim(g, 1)
        self.sim.reset([episode.start_node], np.array([episode.start_heading]))
        goal_ids = episode.goal_nodes if isinstance(episode, ObjectNavEpisode) else [episode.goal_node]
        goals = [g.index(n) for n in goal_ids]
        self.dist = g.distances[:, goals].min(axis=1)
        self.is_goal = np.zeros(len(g), bool)
        if isinstance(episode, ObjectNavEpisode):
            self.is_goal[goals] = True
        else:
            self.is_goal = self.dist < success_distance
        self.path = [int(self.sim.nodes[0])]
        self.steps, self.done, self.success = 0, False, False

    def step(self, a: int) -> tuple[float, bool, bool]:
        before = int(self.sim.nodes[0])
        if a != GraphTaskBatch.NOOP:
            self.sim.step(np.array([a]))
        after = int(self.sim.nodes[0])
        if after != before:
            self.path.append(after)
        self.steps += 1
        stopped = a == GraphSim.STOP
        hit = stopped and bool(self.is_goal[after])
        r = self.dist[before] - self.dist[after] + 2.5 * hit
        ended = stopped or self.steps >= self.max_steps
        if ended:
            self.done, self.success = True, hit
        return r, ended, hit and ended


@pytest.mark.parametrize("task", ["objectnav", "vln"])
def test_graph_batch_step_matches_a_graphsim_reference(scenes, task):
    eps = [e for sid, s in scenes.items() for e in sample_episodes(task, s, 6, seed=5, split="val")]
    b = 5
    batch = make_batch(task, scenes, b)
    cfg = batch.config
    rng = np.random.default_rng(0)
    queue = list(eps)
    refs: list[_GraphReference | None] = [None] * b
    for slot in range(b):
        ep = queue.pop(0) if slot % 2 == 0 else queue.pop()  # slots in both scenes
        batch.load(slot, ep)
        refs[slot] = _GraphReference(scenes[ep.scene_id], ep, cfg.max_steps, cfg.success_distance)
    finished = 0
    for _ in range(400):
        n = batch.num_candidates()
        mask = rng.random(b) < 0.8
        acts = np.empty(b, dtype=np.int64)
        for i in range(b):
            u = rng.random()
            acts[i] = GraphSim.STOP if u < 0.05 else GraphTaskBatch.NOOP if u < 0.1 else int(rng.integers(max(1, n[i])))
        rewards, ended, success = batch.step(acts, mask)
        for i, ref in enumerate(refs):
            if ref is None or ref.done or not mask[i]:
                assert rewards[i] == 0.0 and not ended[i]
                continue
            r, e, s = ref.step(int(acts[i]))
            assert rewards[i] == pytest.approx(r) and ended[i] == e and success[i] == s
        for i in np.flatnonzero(ended):
            res = batch.result(int(i))
            ref = refs[i]
            assert res["trajectory"] == [ref.g.node_ids[k] for k in ref.path]
            assert res["metrics"]["steps"] == ref.steps and res["metrics"]["success"] == float(ref.success)
            finished += 1
            if queue:
                ep = queue.pop()
                batch.load(int(i), ep)
                refs[i] = _GraphReference(scenes[ep.scene_id], ep, cfg.max_steps, cfg.success_distance)
            else:
                refs[i] = None
        if all(r is None for r in refs):
            break
    assert finished == len(eps)


def test_graph_batch_rejects_bad_actions_before_moving(scenes):
    ep = sample_episodes("objectnav", next(iter(scenes.values())), 2, seed=1, split="val")
    batch = make_batch("objectnav", scenes, 2)
    batch.load(0, ep[0])
    batch.load(1, ep[1])
    nodes = [batch.path(0), batch.path(1)]
    deg = int(batch.num_candidates()[1])
    with pytest.raises(ValueError, match=rf"slot 1: candidate k={deg} out of range"):
        batch.step(np.array([0, deg]))
    with pytest.raises(ValueError, match="slot 0: NOT_FOUND"):
        batch.step(np.array([GraphSim.NOT_FOUND, 0]))
    with pytest.raises(ValueError, match="slot 1: action -4 is negative"):
        batch.step(np.array([1, -4]), gym_actions=True)
    assert [batch.path(0), batch.path(1)] == nodes and batch.steps.tolist() == [0, 0]
    # Gymnasium convention: 0 = STOP, k + 1 = candidate k, beyond the candidates = stay put.
    _, ended, _ = batch.step(np.array([0, deg + 1]), gym_actions=True)
    assert ended.tolist() == [True, False] and batch.path(1) == nodes[1] and batch.steps.tolist() == [1, 1]


def test_grid_batch_rewards_match_step_reward(scenes):
    scene = next(iter(scenes.values()))
    ep = sample_episodes("pointnav", scene, 3, seed=2, split="val")[0]
    batch = make_batch("pointnav", scenes, 2, seed=4)
    batch.load(0, ep)
    batch.load(1, sample_episodes("pointnav", list(scenes.values())[1], 1, seed=3, split="val")[0])
    cfg = batch.config
    ref = GridSim(scene, 2, cfg.sim_config(4))  # same width and seed: the same noise stream
    ref.reset(np.array([ep.start_position, ep.start_position]), np.array([ep.start_heading] * 2))
    field = goal_field(scene, ep, cfg)
    prev = float(field.at(*ep.start_position))
    rng = np.random.default_rng(1)
    for t in range(60):
        a = int(rng.integers(1, 4)) if t < 59 else 0
        rewards, ended, success = batch.step(np.array([a, 1]), mask=np.array([True, t % 2 == 0]))
        res = ref.step(np.array([a, 0]))
        d = float(field.at(*ref.positions[0]))
        hit = a == 0 and d < cfg.success_distance
        want = step_reward(cfg.rewards, np.array([prev]), np.array([d]), res.collided[:1], np.array([hit]))[0]
        assert rewards[0] == pytest.approx(want)
        np.testing.assert_allclose(batch.pose(0)[0], ref.positions[0])
        prev = d
    assert ended[0] and success[0] == hit
    assert batch.result(0)["metrics"]["steps"] == 60 and batch.steps[1] == 30


def test_slot_draws_are_per_slot_and_seeded():
    a, b = SlotDraws([3, 4], 10), SlotDraws([3, 4], 10)
    seq = [[a.next(s) for _ in range(150)] for s in (0, 1)]
    assert seq == [[b.next(s) for _ in range(150)] for s in (0, 1)]
    assert seq[0] != seq[1] and all(0 <= x < 10 for x in seq[0] + seq[1])
    alone = SlotDraws([4], 10)
    assert [alone.next(0) for _ in range(150)] == seq[1]  # slot i of seeds s.. = a single env seeded s+i
