"""NAV-NF: episodes, rewriter, verifier, batch, env, agents and a tiny training run."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lingonav.agents.navnf_agents import (
    AlwaysNotFoundAgent,
    LLMNavNFAgent,
    Perception,
    RandomNavNFAgent,
    ROAMAgent,
    RoomExplorer,
    SupervisedNavNFAgent,
    closeness,
    describe_observation,
    free_space,
    new_memory,
    parse_instruction,
    plan_from_text,
    step_features,
    update_memory,
)
from lingonav.agents.baselines import ExpertAgent
from lingonav.datasets.episodes import read_episodes, write_episodes
from lingonav.evaluation.navnf_metrics import navnf_metrics
from lingonav.language.rewriter import OfflineRewriter, RewriteError, RewriteRequest, excluded_names, extract_target
from lingonav.language.verifier import (
    DetectorConfig,
    ObjectDetector,
    Verifier,
    audit,
    detection_confidence,
    objects_seen_from_room,
    truly_present,
)
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.episode import episode_from_dict
from lingonav.tasks.navnf import (
    NavNFDatasetSpec,
    NavNFEpisode,
    NavNFTaskBatch,
    generate_navnf,
    read_navnf_dataset,
    write_navnf_dataset,
)
from lingonav.training.navnf_trainer import NavNFTrainConfig, collect_demonstrations, rollout, rollout_metric, train_scorer
from lingonav.world.priors import OBJECTS
from lingonav.world.vocab import ROOM_TYPE_INDEX


@pytest.fixture(scope="module")
def data():
    splits, scenes, stats = generate_navnf(NavNFDatasetSpec(houses=4, pairs_per_house=4, val_seen_pairs=1, seed=3))
    return splits, scenes, stats


def _all(splits):
    return [e for v in splits.values() for e in v]


# --- episodes -------------------------------------------------------------------------------
def test_pairs_and_splits(data):
    splits, scenes, stats = data
    assert set(splits) == {"train", "val_seen", "val_unseen"}
    assert all(len(v) > 0 for v in splits.values())
    train_houses = {e.scene_id for e in splits["train"]}
    assert {e.scene_id for e in splits["val_seen"]} <= train_houses
    assert not {e.scene_id for e in splits["val_unseen"]} & train_houses
    eps = _all(splits)
    assert sum(e.feasible for e in eps) * 2 == len(eps)  # half feasible, half infeasible
    assert stats.pairs * 2 == len(eps)
    assert len({e.episode_id for e in eps}) == len(eps)
    by_pair: dict[str, list[NavNFEpisode]] = {}
    for e in eps:
        by_pair.setdefault(e.pair_id, []).append(e)
    for pair in by_pair.values():
        f, i = sorted(pair, key=lambda e: not e.feasible)
        assert f.feasible and not i.feasible
        assert f.reach_path == i.reach_path and f.explore_path == i.explore_path and f.start_node == i.start_node
        assert i.object_name != f.object_name and i.goal_nodes == [] and i.target_object == -1


def test_reach_and_explore_paths(data):
    splits, scenes, _ = data
    from lingonav.world.visibility import object_visibility

    for e in _all(splits):
        g = scenes[e.scene_id].navgraph
        rooms = [int(g.node_rooms[g.index(n)]) for n in e.reach_path]
        assert rooms[-1] == e.target_room and e.target_room not in rooms[:-1]  # cut at the first room viewpoint
        assert e.path[: len(e.reach_path)] == e.reach_path
        assert e.explore_path[0] == e.reach_path[-1]
        assert e.explore_coverage >= 0.85 and e.explore_length > 0
        vis, _ = object_visibility(scenes[e.scene_id])
        idx = [g.index(n) for n in e.explore_path]
        assert vis[idx][:, e.room_objects].any(axis=0).mean() == pytest.approx(e.explore_coverage)
        assert e.room_objects == [k for k, o in enumerate(scenes[e.scene_id].objects) if o.room == e.target_room]
        if not e.feasible:
            assert e.path == e.reach_path + e.explore_path[1:]
            assert e.distance == pytest.approx(g.path_length(e.path))
        if e.has_landmark:
            assert any(o.id == e.landmark_object for o in scenes[e.scene_id].objects)


def test_infeasible_objects_are_truly_absent(data):
    splits, scenes, _ = data
    for e in _all(splits):
        if not e.feasible:
            assert not truly_present(scenes[e.scene_id], e.target_room, e.object_name)
            assert e.object_name in e.instruction or any(s in e.instruction for s in (e.object_name,))


def test_episode_json_round_trip(data, tmp_path):
    splits, scenes, _ = data
    eps = splits["val_unseen"]
    back = [episode_from_dict(e.to_dict()) for e in eps]
    assert back == eps
    write_episodes(tmp_path / "e.jsonl.gz", eps)
    assert read_episodes(tmp_path / "e.jsonl.gz") == eps
    write_navnf_dataset(tmp_path / "ds", splits, scenes, {"note": "test"})
    s2, sc2 = read_navnf_dataset(tmp_path / "ds")
    assert s2 == splits and set(sc2) == set(scenes)


def test_generation_is_deterministic():
    a, _, sa = generate_navnf(NavNFDatasetSpec(houses=2, pairs_per_house=2, val_seen_pairs=0, seed=5))
    b, _, sb = generate_navnf(NavNFDatasetSpec(houses=2, pairs_per_house=2, val_seen_pairs=0, seed=5))
    assert a == b and sa == sb


# --- rewriter -------------------------------------------------------------------------------
def test_extract_target_finds_the_goal_phrase():
    t = "Leave the kitchen, turn left past the sofa and enter the laundry room and turn off the tap at the laundry sink next to the dryer."
    span = extract_target(t)
    assert (span.verb, span.phrase, span.name) == ("turn off the tap at", "laundry sink", "laundry sink")
    assert extract_target("Exit the den and go into the kitchen and open the fridge.").name == "refrigerator"
    with pytest.raises(RewriteError):
        extract_target("Walk to the kitchen.")


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 10_000), st.integers(0, 6))
def test_rewriter_never_picks_avoided_and_yields_absent_object(data, k, seed, extra):
    """Property: over many episodes and seeds, with extra names on the avoid list, the offline
    rewriter's object is never avoided (by name or category) and is absent from the room."""
    splits, scenes, _ = data
    eps = [e for e in _all(splits) if e.feasible]
    e = eps[k % len(eps)]
    scene = scenes[e.scene_id]
    rng = np.random.default_rng(seed)
    room_names = sorted({scene.objects[i].name for i in objects_seen_from_room(scene, e.target_room)})
    extras = [str(n) for n in rng.choice(sorted(OBJECTS), size=extra, replace=False)]
    avoid = tuple(room_names + extras)
    try:
        rw = OfflineRewriter().rewrite(RewriteRequest(e.instruction, scene.room(e.target_room).type, avoid, seed=seed))
    except RewriteError:
        return  # everything plausible avoided: refusing is the right answer
    assert rw.new_object not in avoid
    assert rw.new_object not in excluded_names(avoid)
    assert not truly_present(scene, e.target_room, rw.new_object)
    # Only the goal phrase changed: the route before it is kept word for word.
    span = extract_target(e.instruction)
    assert rw.instruction.startswith(e.instruction[: span.start])
    assert extract_target(rw.instruction).name == rw.new_object


def test_rewriter_is_deterministic_and_adjusts_the_verb():
    req = RewriteRequest("Exit the garage and enter the laundry room and turn off the exhaust fan.", "laundry room",
                         ("washing machine", "dryer"), seed=11)  # fmt: skip
    fan = OfflineRewriter().rewrite(req)  # the example
    assert fan.old_phrase == "exhaust fan" and fan.new_object not in ("washing machine", "dryer", "exhaust fan")
    assert fan.instruction.startswith("Exit the garage and enter the laundry room and ")
    req = RewriteRequest("Exit the garage and enter the laundry room and empty the dryer.", "laundry room", ("dryer",), seed=11)
    a, b = OfflineRewriter().rewrite(req), OfflineRewriter().rewrite(req)
    assert a == b
    from lingonav.language.lexicon import verbs_for

    assert a.verb in verbs_for(a.new_object, OBJECTS[a.new_object].category)
    assert f"{a.verb} the" in a.instruction


# --- verifier -------------------------------------------------------------------------------
def test_detector_confidence_model():
    cfg = DetectorConfig()
    assert detection_confidence(0.1, 1.0, cfg) > 0.99
    assert detection_confidence(0.1, 5.0, cfg) == 0.0
    assert detection_confidence(0.0, 1.0, cfg) == 0.0
    assert detection_confidence(0.01, 3.25, cfg) == pytest.approx((1 - np.exp(-0.01 / 0.004)) * 0.5)


def test_verifier_finds_present_objects_and_detector_sees_big_ones(data):
    splits, scenes, _ = data
    e = next(x for x in _all(splits) if x.feasible)
    scene = scenes[e.scene_id]
    v = Verifier()
    present = v.check(scene, e.target_room, e.object_name)
    assert present.present and present.by_annotation
    det = ObjectDetector(scene)
    g = scene.navgraph
    big = [o for o in scene.objects if o.size[0] * o.size[2] > 1.0]
    assert big, "a house has large furniture"
    assert any(det.scores(i).get(o.id, 0.0) >= 0.7 for o in big for i in range(len(g)))
    absent = next(x for x in _all(splits) if not x.feasible)
    assert not v.check(scenes[absent.scene_id], absent.target_room, absent.object_name).present


def test_audit_samples_five_percent(data):
    splits, scenes, _ = data
    rep = audit(_all(splits), scenes, fraction=0.05, seed=0)
    n_inf = sum(not e.feasible for e in _all(splits))
    assert rep.population == n_inf and rep.sampled == max(1, round(0.05 * n_inf))
    assert rep.error_rate == 0.0  # the shipped pipeline checks the annotations
    full = audit(_all(splits), scenes, fraction=1.0, seed=0)
    assert full.sampled == n_inf and full.errors == 0


# --- batch, env, agents ---------------------------------------------------------------------
def test_batch_not_found_and_expert(data):
    splits, scenes, _ = data
    eps = splits["val_unseen"]
    recs = rollout(ExpertAgent(), eps, scenes, batch_size=4)
    m = navnf_metrics([r["terms"] for r in recs])
    assert m["reach_sr"] == m["reach_found_sr"] == m["reach_found_spl"] == m["found_f1"] == 1.0
    assert {r["answer"] for r in recs if not r["feasible"]} == {"not_found"}
    assert all(r["metrics"]["success"] == 1.0 for r in recs)
    # NOT_FOUND on the first step: an answer, but no Reach&Found success.
    b = NavNFTaskBatch(scenes, 1)
    inf = next(e for e in eps if not e.feasible)
    b.load(0, inf)
    _, ended, success = b.step(np.array([GraphSim.NOT_FOUND]))
    assert ended[0] and not success[0] and b.answers[0] == "not_found"
    assert b.terms(0).correct and not b.terms(0).reached


def test_env_registers_and_steps():
    import lingonav.envs.navnf_env  # noqa: F401

    env = gym.make("lingonav/NavNF-v0", houses=2, episodes_per_house=4)
    obs, info = env.reset(seed=0)
    assert env.action_space.n == obs["candidate_mask"].shape[0] + 2
    obs, r, term, trunc, info = env.step(1)  # NOT_FOUND
    assert term and not trunc and "metrics" in info
    vec = gym.make_vec("lingonav/NavNF-v0", num_envs=3, houses=2, episodes_per_house=4)
    vec.reset(seed=0)
    _, _, term, trunc, _ = vec.step(np.array([0, 1, 2]))
    assert term[0] and term[1] and not term[2] and not trunc.any()


def test_parse_and_text_planner():
    p = parse_instruction("Exit the den, turn left down the hall and enter the kitchen and open the fridge next to the stove.")
    assert p.target_room_type == "kitchen" and p.object_name == "refrigerator" and p.landmark_name == "stove"
    assert {"family room", "hallway", "kitchen"} <= p.mentioned_types
    assert parse_instruction("Go into the kitchen and open the fridge.").landmark_name == ""
    text = ("You are in a kitchen.\nObjects seen here: refrigerator (1.2 m), stove (2.0 m).\nNavigable viewpoints:\n"
            "  0: -90 degrees (left), 1.5 m, hallway")  # fmt: skip
    assert plan_from_text("Go into the kitchen and open the fridge.", text) == {"action": "stop"}
    # Seen nearer from a kitchen viewpoint: go there first.
    text = ("You are in a kitchen.\nObjects seen here: refrigerator (3.1 m).\nNavigable viewpoints:\n"
            "  0: -90 degrees (left), 1.5 m, hallway, you see: refrigerator (0.5 m)\n"
            "  1: 20 degrees (right), 1.2 m, kitchen, you see: refrigerator (1.4 m), stove (2.2 m), visited")  # fmt: skip
    assert plan_from_text("Go into the kitchen and open the fridge.", text) == {"action": "move", "candidate": 1}
    text = "You are in a kitchen.\nObjects seen here: stove (1.0 m).\nNavigable viewpoints:\n  0: 10 degrees (ahead), 1.5 m, kitchen, visited"
    assert plan_from_text("Go into the kitchen and open the fridge.", text) == {"action": "not_found"}


def test_text_observation_lists_candidates(data):
    splits, scenes, _ = data
    e = splits["val_unseen"][0]
    b = NavNFTaskBatch(scenes, 1)
    b.load(0, e)
    text = describe_observation(b, 0, new_memory(e))
    n = len(b.sim(e.scene_id).candidates(0))
    assert text.count(" m, ") == n and "You are in a" in text and "Objects seen here: " in text
    plan = plan_from_text(e.instruction, text)
    assert plan["action"] in ("move", "stop", "not_found")


def test_free_space_stops_at_walls(data):
    _, scenes, _ = data
    scene = next(iter(scenes.values()))
    g = scene.navgraph
    p = Perception.of(scene)
    assert all(0.0 <= f <= 15.0 for f in p.free.values())
    # From a viewpoint, FREE toward a wall is at most the distance to the nearest wall cell that way.
    room = scene.rooms[0]
    x0, y0, x1, y1 = room.bbox
    cx, cy = room.center
    f = free_space(scene, np.array([[cx, cy]]), np.array([0.0]))[0]  # facing north
    assert f <= (y1 - cy) + 0.3
    assert len(p.detected) == len(g)


def test_agents_run_and_shortcut_agents_behave(data):
    splits, scenes, _ = data
    eps = splits["val_unseen"]
    m = navnf_metrics([r["terms"] for r in rollout(AlwaysNotFoundAgent(), eps, scenes)])
    assert m["found_sr"] == 1.0 and m["reach_found_spl"] == 0.0 and m["reach_sr"] == 0.0
    for agent in (RandomNavNFAgent(seed=1), LLMNavNFAgent()):
        recs = rollout(agent, eps, scenes)
        assert len(recs) == len(eps)
        assert all(r["metrics"]["steps"] <= 40 for r in recs)


def test_tiny_training_end_to_end(data):
    """Both learned agents train (tiny configuration) and ROAM runs with and without FREE."""
    splits, scenes, _ = data
    train, val = splits["train"], splits["val_seen"]
    reach = collect_demonstrations(train, scenes, stage="reach")
    full = collect_demonstrations(train, scenes, stage="full")
    assert 0 < len(reach) < len(full)
    assert GraphSim.NOT_FOUND in full.actions and GraphSim.STOP in full.actions
    assert GraphSim.NOT_FOUND not in reach.actions and GraphSim.STOP not in reach.actions
    cfg = NavNFTrainConfig(epochs=2, batch_size=32)
    nav, log = train_scorer(reach, cfg, rollout_metric(lambda m: ROAMAgent(m), val, scenes, "reach_sr"))
    assert len(log) == 2 and all(np.isfinite(r.train_loss) for r in log)
    assert log[1].train_loss < log[0].train_loss
    sup, _ = train_scorer(full, cfg)
    for agent in (SupervisedNavNFAgent(sup), ROAMAgent(nav), ROAMAgent(nav, use_free=False)):
        recs = rollout(agent, splits["val_unseen"], scenes)
        assert len(recs) == len(splits["val_unseen"])
        assert {r["answer"] for r in recs} <= {"stop", "not_found", "none"}


def test_detector_sightings_and_the_shared_features(data):
    """Sightings list every detected name with its depths (nearest first); the features every agent gets carry them."""
    splits, scenes, _ = data
    e = next(x for x in splits["train"] if x.feasible)
    scene = scenes[e.scene_id]
    det = ObjectDetector(scene)
    per = Perception.of(scene)
    g = scene.navgraph
    for i in range(len(g)):
        assert set(det.sightings(i)) == det.detected_names(i) == per.detected[i]
        for depths in det.sightings(i).values():
            assert list(depths) == sorted(depths) and all(0.0 < d < 10.0 for d in depths)
    b = NavNFTaskBatch(scenes, 1)
    b.load(0, e)
    mem = new_memory(e)
    update_memory(b, 0, mem)
    f = step_features(b, 0, mem)
    here = int(b.sim(e.scene_id).nodes[0])
    cands = b.sim(e.scene_id).candidates(0)
    tgt = ROOM_TYPE_INDEX[e.target_room_type]
    # Sightings of the instruction's object count in rooms of the target type only (the start is outside).
    assert per.node_type[here] != tgt and f["glob"][6] == 0.0
    want = [closeness(per, c.index, e.object_name) if per.node_type[c.index] == tgt else 0.0 for c in cands]
    assert [float(x) for x in f["cand"][:, 8]] == pytest.approx(want)
    inside = next(g.index(n) for n in e.room_nodes if e.object_name in per.sightings[g.index(n)])
    b.sim(e.scene_id).reset([g.node_ids[inside]], np.zeros(1), agents=np.array([0]))
    f = step_features(b, 0, mem)
    assert f["glob"][0] == 1.0 and f["glob"][6] > 0.0
    assert f["glob"][6] == pytest.approx(closeness(per, inside, e.object_name))
    assert all(0.0 <= closeness(per, i, n) <= 1.0 for i in range(len(g)) for n in per.sightings[i])
    assert closeness(per, here, "") == 0.0


class _ReachThenExplore:
    """The expert's reach path, then ROAM's stage 2 alone (isolates the explorer from the navigator)."""

    privileged = ("expert_actions", "scene")

    def __init__(self) -> None:
        self.explorer = RoomExplorer()
        self.mem = {}
        self.pending = set()

    def reset(self, mask, episode_ids) -> None:
        self.pending |= {int(s) for s in np.flatnonzero(mask)}

    def act(self, observations, batch):
        for s in self.pending:
            self.mem[s] = new_memory(batch.episodes[s])
        self.pending.clear()
        expert = batch.expert_actions()
        out = np.full(batch.num_slots, GraphSim.STOP, dtype=np.int64)
        for b in range(batch.num_slots):
            if batch.done[b] or b not in self.mem:
                continue
            mem = self.mem[b]
            update_memory(batch, b, mem)
            per = Perception.of(batch.scenes[batch.scene_of[b]])
            if int(per.node_type[int(batch.sim(batch.scene_of[b]).nodes[b])]) == ROOM_TYPE_INDEX[mem.parsed.target_room_type]:
                mem.stage = 2
            out[b] = self.explorer.act(batch, b, mem) if mem.stage == 2 else expert[b]
            mem.steps += 1
        return out


def test_room_explorer_stops_at_a_seen_object_and_answers_not_found_after_covering_the_room(data):
    splits, scenes, _ = data
    eps = [e for v in splits.values() for e in v]
    recs = rollout(_ReachThenExplore(), eps, scenes, batch_size=3)
    found = []
    for e, r in zip(eps, recs):
        scene = scenes[e.scene_id]
        g = scene.navgraph
        per = Perception.of(scene)
        room = {g.index(n) for n in e.room_nodes}
        walk = [g.index(n) for n in r["trajectory"]]
        seen_in_room = [n for n in room if e.object_name in per.sightings[n]]
        assert r["terms"]["reached"]
        if not e.feasible:
            # Absent: the whole room is searched (small rooms: every viewpoint visited), then NOT_FOUND.
            assert r["answer"] == "not_found" and r["terms"]["correct"]
            if len(room) <= 10:
                assert room <= set(walk)
        elif seen_in_room:
            # Present and detectable: STOP at a room viewpoint where the detector sees it.
            assert r["answer"] == "stop" and walk[-1] in room and e.object_name in per.sightings[walk[-1]]
            found.append(r["terms"]["correct"])
        else:
            assert r["answer"] == "not_found"  # never detected: the explorer cannot know it is there
    assert found and np.mean(found) >= 0.75
