"""The task batches' compiled step against plain references built from the simulators."""

from __future__ import annotations

import dataclasses
import itertools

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


# --- batched autoreset and metrics ------------------------------------------------------------
def _graph_state(batch):
    sims = {sid: (s.nodes.copy(), s.headings.copy(), s.path_length.copy(), s.steps.copy(), s.done.copy(),
                  s.outcome.copy(), s.forward_blocked.copy(), s._initialised.copy()) for sid, s in batch._sims.items()}  # fmt: skip
    own = (batch.steps.copy(), batch.done.copy(), batch.success.copy(), batch._goal_dist.copy(), batch._is_goal.copy(),
           batch._path[:, :1].copy(), batch._path_len.copy())  # fmt: skip
    return sims, own, list(batch.episodes), list(batch.scene_of)


def _assert_same_state(a, b):
    assert a[2] == b[2] and a[3] == b[3] and set(a[0]) == set(b[0])
    for sid in a[0]:
        for x, y in zip(a[0][sid], b[0][sid]):
            np.testing.assert_array_equal(x, y)
    for x, y in zip(a[1], b[1]):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("task", ["objectnav", "vln", "navnf"])
def test_load_many_equals_loading_one_by_one(scenes, task):
    if task == "navnf":
        from lingonav.datasets.navnf import NavNFDatasetSpec, generate_navnf

        splits, nf_scenes, _ = generate_navnf(NavNFDatasetSpec(houses=2, pairs_per_house=2, seed=0, rooms=(4, 5)))
        use, eps = nf_scenes, [e for split in splits.values() for e in split]
    else:
        use, eps = scenes, [e for s in scenes.values() for e in sample_episodes(task, s, 4, seed=7, split="val")]
    rng = np.random.default_rng(3)
    b = 6
    one, many = make_batch(task, use, b), make_batch(task, use, b)
    for round_ in range(4):
        # Slots in both scenes, a slot twice (the later episode wins, as for repeated loads), odd headings.
        slots = rng.permutation(b)[: 4] if round_ else np.arange(b)
        slots = np.append(slots, slots[0])
        picks = [eps[int(i)] for i in rng.integers(len(eps), size=len(slots))]
        picks = [dataclasses.replace(e, start_heading=h) for e, h in zip(picks, rng.uniform(-20, 20, len(picks)))]
        for s, e in zip(slots.tolist(), picks):
            one.load(s, e)
        many.load_many(slots, picks)
        _assert_same_state(_graph_state(one), _graph_state(many))
        for _ in range(3):  # a few steps (the same for both) so that the next loads overwrite a walked state
            a = np.minimum(rng.integers(0, 3, b), np.maximum(one.num_candidates() - 1, 0))
            one.step(a)
            many.step(a)
    with pytest.raises(ValueError, match="out of range"):
        many.load_many([b], [eps[0]])
    with pytest.raises(ValueError, match="not finite"):
        many.load_many([0], [dataclasses.replace(eps[0], start_heading=float("nan"))])


def _finish_random_walks(batch, eps, rng, steps=60):
    """Load ``eps`` into the slots, walk at random (STOPs and NOOPs included) and return the
    slots whose episode ended, each with ``result(slot)`` taken right then."""
    batch.load_many(np.arange(len(eps)), eps)
    ended_at = []
    for _ in range(steps):
        n = batch.num_candidates()
        u = rng.random(batch.num_slots)
        a = np.where(u < 0.08, GraphSim.STOP, np.where(u < 0.15, GraphTaskBatch.NOOP, (u * 97).astype(np.int64) % np.maximum(n, 1)))
        _, ended, _ = batch.step(a.astype(np.int64))
        if ended.any():
            slots = np.flatnonzero(ended)
            ended_at.append((slots, [batch.result(int(s))["metrics"] for s in slots], batch.metrics_table(slots),
                             batch.metrics_table(slots, by_slot=True)))  # fmt: skip
        if batch.done.all():
            break
    return ended_at


@pytest.mark.parametrize("task", ["objectnav", "vln", "pointnav"])
def test_metrics_table_equals_result_metrics(scenes, task):
    eps = [e for s in scenes.values() for e in sample_episodes(task, s, 5, seed=11, split="val")]
    if task != "pointnav":
        # Degenerate SPL cases: a shortest length of 0 (p = l = 0 on an immediate STOP) and an unreachable goal.
        eps[0] = dataclasses.replace(eps[0], distance=0.0)
        eps[1] = dataclasses.replace(eps[1], distance=float("inf"))
    batch = make_batch(task, scenes, len(eps))
    rng = np.random.default_rng(5)
    if task == "pointnav":
        from lingonav.sim.grid_sim import GridAction

        batch.load_many(np.arange(len(eps)), eps)
        for t in range(40):
            a = rng.integers(1, 4, len(eps))
            a[rng.random(len(eps)) < 0.1] = int(GridAction.STOP)
            batch.step(a)
        slots = np.flatnonzero(batch.done)
        ended_at = [(slots, [batch.result(int(s))["metrics"] for s in slots], batch.metrics_table(slots),
                     batch.metrics_table(slots, by_slot=True))]  # fmt: skip
    else:
        ended_at = _finish_random_walks(batch, eps, rng)
    checked = 0
    for slots, want, table, by_slot in ended_at:
        assert list(table) == list(want[0])  # same names, in result()'s order
        for j, s in enumerate(slots.tolist()):
            for key, value in want[j].items():
                assert table[key][j] == value and by_slot[key][s] == value, (task, key, s)
                assert table[key].dtype == np.asarray(value).dtype  # float64, int64 as the vector info's
            checked += 1
        others = np.setdiff1d(np.arange(batch.num_slots), slots)
        assert all((by_slot[key][others] == 0).all() for key in by_slot)
    assert checked >= 4
    if task == "vln":
        assert "ndtw" in table  # the task's extra metric


def test_metrics_table_is_none_where_the_task_builds_its_own_result():
    from lingonav.datasets.navnf import NavNFDatasetSpec, generate_navnf
    from lingonav.tasks.navnf import NavNFTaskBatch

    _, nf_scenes, _ = generate_navnf(NavNFDatasetSpec(houses=2, pairs_per_house=1, seed=0, rooms=(4, 5)))
    assert NavNFTaskBatch(nf_scenes, 2).metrics_table(np.array([0])) is None


@pytest.mark.parametrize("packed", [False, True])
def test_step_with_candidates_out_equals_step_then_candidate_arrays(scenes, packed):
    eps = [e for s in scenes.values() for e in sample_episodes("objectnav", s, 3, seed=2, split="val")]
    a_batch, b_batch = make_batch("objectnav", scenes, len(eps)), make_batch("objectnav", scenes, len(eps))
    for batch in (a_batch, b_batch):
        batch.load_many(np.arange(len(eps)), eps)
    rng = np.random.default_rng(0)
    b, k = len(eps), 12
    for _ in range(20):
        acts = rng.integers(0, k + 1, b)
        ra = a_batch.step(acts, gym_actions=True)
        want = a_batch.candidate_arrays(k)
        out = {"node": np.empty((b, k), np.int64), "mask": np.empty((b, k), np.int8)}
        if packed:  # one compiled call for the step and the tables
            out["heading_distance"] = np.empty((2, b, k), np.float32)
        else:
            out.update(heading=np.empty((b, k), np.float32), distance=np.empty((b, k), np.float32))
        rb = b_batch.step(acts, gym_actions=True, candidates_out=out)
        for x, y in zip(ra, rb):
            np.testing.assert_array_equal(x, y)
        got = dict(out, heading=out["heading_distance"][0], distance=out["heading_distance"][1]) if packed else out
        for key in want:
            np.testing.assert_array_equal(got[key], want[key].astype(got[key].dtype))
        np.testing.assert_array_equal(a_batch._path, b_batch._path)
    with pytest.raises(ValueError, match="arrays of one shape"):
        b_batch.step(acts, gym_actions=True, candidates_out={**out, "mask": np.empty((b, k + 1), np.int8)})


def test_compiled_metrics_spl_is_metrics_core_spl():
    """The metrics table's SPL (compiled) against lingonav.metrics.core.spl, degenerate cases included."""
    from lingonav.metrics import core as M
    from lingonav.tasks.batch import _graph_metrics_kernel

    dist = np.array([[0.0, 2.5, 4.0], [2.5, 0.0, 1.5], [4.0, 1.5, 0.0]])
    cases = [(s, l, path) for s in (False, True) for l in (0.0, 2.5, 3.0, 10.0, float("inf"))
             for path in ([0], [0, 1], [0, 1, 2, 1])]  # fmt: skip
    n = len(cases)
    path = np.zeros((n, 5), dtype=np.int64)
    path_len = np.array([len(c[2]) for c in cases])
    for i, c in enumerate(cases):
        path[i, : len(c[2])] = c[2]
    success = np.array([c[0] for c in cases])
    goal_dist = np.tile([3.0, 1.0, 0.0], (n, 1))
    is_goal = np.tile([False, False, True], (n, 1))
    out, out_steps = np.zeros((5, n)), np.zeros(n, dtype=np.int64)
    slots = np.arange(n)
    shortest = np.array([c[1] for c in cases])
    _graph_metrics_kernel(slots, slots, success, goal_dist, is_goal, path, path_len, path_len - 1, dist, shortest, out, out_steps)
    for i, (s, l, p) in enumerate(cases):
        length = float(sum(dist[a, b] for a, b in itertools.pairwise(p)))
        assert out[1, i] == float(M.spl(s, l, length)), (s, l, p)
        assert out[3, i] == length and out[2, i] == goal_dist[i, p[-1]] and out[4, i] == float(2 in p)
    assert out[1][(success) & (shortest == 0.0) & (path_len == 1)].tolist() == [1.0]  # l = p = 0: S


def test_pickled_graph_batch_steps_like_the_original(scenes):
    import pickle

    eps = [e for s in scenes.values() for e in sample_episodes("vln", s, 2, seed=4, split="val")]
    batch = make_batch("vln", scenes, len(eps))
    batch.load_many(np.arange(len(eps)), eps)
    clone = pickle.loads(pickle.dumps(batch))
    assert np.shares_memory(clone.steps, clone._counts) and np.shares_memory(clone.success, clone._flags)
    k = 12
    for _ in range(8):
        acts = np.ones(len(eps), dtype=np.int64)
        outs = []
        for bt in (batch, clone):
            out = {"node": np.empty((len(eps), k), np.int64), "heading_distance": np.empty((2, len(eps), k), np.float32),
                   "mask": np.empty((len(eps), k), np.int8)}  # fmt: skip
            outs.append((bt.step(acts, gym_actions=True, candidates_out=out), out))
        for x, y in zip(outs[0][0], outs[1][0]):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(outs[0][1]["heading_distance"], outs[1][1]["heading_distance"])
        np.testing.assert_array_equal(batch.steps, clone.steps)
