"""NAV-NF: episodes, rewriter, verifier, batch, env, agents and a tiny training run."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lingonav.agents.baselines import ExpertAgent
from lingonav.agents.navnf_agents import (
    AlwaysNotFoundAgent,
    LLMNavNFAgent,
    ObservedPlanner,
    OracleROAMAgent,
    RandomNavNFAgent,
    ROAMAgent,
    RoomExplorer,
    SupervisedNavNFAgent,
    closeness,
    describe_observation,
    new_memory,
    parse_instruction,
    plan_from_text,
    slot_view,
    step_features,
    update_memory,
)
from lingonav.datasets.episodes import read_episodes, write_episodes
from lingonav.datasets.navnf import (
    NavNFDatasetSpec,
    generate_navnf,
    read_navnf_dataset,
    write_navnf_dataset,
)
from lingonav.errors import OptionError
from lingonav.evaluation.navnf_metrics import navnf_metrics
from lingonav.language.rewriter import (
    OfflineRewriter,
    RewriteError,
    RewriteRequest,
    excluded_names,
    extract_target,
)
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
from lingonav.tasks.loop import (
    agent_actions,
    describe_agent,
    is_privileged,
    run_episodes,
)
from lingonav.tasks.navnf import NavNFEpisode, NavNFTaskBatch
from lingonav.tasks.navnf_sensors import (
    OBSERVATION_KEYS,
    NavNFSensorConfig,
    RoomRecognizer,
    RoomRecognizerConfig,
    node_room_types,
    verifier_detections,
)
from lingonav.training.navnf_trainer import (
    NavNFTrainConfig,
    collect_demonstrations,
    rollout,
    rollout_metric,
    train_scorer,
)
from lingonav.world.priors import OBJECTS


@pytest.fixture(scope="module")
def data():
    splits, scenes, stats = generate_navnf(NavNFDatasetSpec(houses=4, pairs_per_house=4, val_seen_pairs=1, seed=3))
    return splits, scenes, stats


@pytest.fixture(scope="module")
def sensors(data):
    """The task's sensors with a room recogniser trained on the fixture's training houses."""
    pytest.importorskip("torch")
    splits, scenes, _ = data
    train = [scenes[s] for s in sorted({e.scene_id for e in splits["train"]})]
    return NavNFSensorConfig(recognizer=RoomRecognizer.train(train, RoomRecognizerConfig(epochs=10)))


@pytest.fixture(scope="module")
def trained(data, sensors):
    """Tiny navigator (reach demonstrations) and supervised agent (full ones), two epochs each."""
    splits, scenes, _ = data
    reach = collect_demonstrations(splits["train"], scenes, stage="reach", sensors=sensors)
    full = collect_demonstrations(splits["train"], scenes, stage="full", sensors=sensors)
    cfg = NavNFTrainConfig(epochs=2, batch_size=32)
    nav, log = train_scorer(reach, cfg, rollout_metric(lambda m: ROAMAgent(m), splits["val_seen"], scenes, "reach_sr", sensors=sensors))
    sup, _ = train_scorer(full, cfg)
    return {"reach": reach, "full": full, "nav": nav, "log": log, "sup": sup}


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


def test_paper_protocol_explore_options(data):
    """Algorithm 1 (``explore_targets="original_object"``): the landmark tour visits every room
    viewpoint that sees the original object; the default tours the landmark's. Algorithm 3
    (``explore_start="path_end"``): the explore path walks the reference path's in-room part,
    then searches from its end; the infeasible path is the whole reference path plus that search."""
    from lingonav.tasks.navnf import NavNFConfig, build_navnf_pairs
    from lingonav.world.visibility import object_visibility

    _, scenes, _ = data
    assert NavNFConfig().explore_targets == "landmark" and NavNFConfig().explore_start == "reach_end"
    with pytest.raises(OptionError, match="explore_targets"):
        NavNFConfig(explore_targets="both")
    with pytest.raises(OptionError, match="explore_start"):
        NavNFConfig(explore_start="middle")
    missed = {"landmark": 0, "original_object": 0}  # tours that miss the other object's viewpoints
    for scene in list(scenes.values())[1:3]:
        g = scene.navgraph
        vis, _ = object_visibility(scene)
        idx = {o.id: k for k, o in enumerate(scene.objects)}
        for targets in ("landmark", "original_object"):
            eps, st = build_navnf_pairs(scene, 4, seed=5, config=NavNFConfig(landmark_rate=1.0, explore_targets=targets))
            assert st.tsp_tours > 0
            for e in eps[::2]:
                if not e.has_landmark:
                    continue
                walk = {g.index(n) for n in e.explore_path}
                room = [g.index(n) for n in e.room_nodes]
                sees = {k: {n for n in room if vis[n, idx[o]]} for k, o in (("landmark", e.landmark_object), ("original_object", e.target_object))}
                assert sees[targets] <= walk
                other = "original_object" if targets == "landmark" else "landmark"
                missed[targets] += not sees[other] <= walk
    assert missed["landmark"] > 0 and missed["original_object"] > 0  # the option changes the tours
    scene = next(iter(scenes.values()))
    eps, _ = build_navnf_pairs(scene, 4, seed=5, config=NavNFConfig(explore_start="path_end"))
    assert eps
    tails = 0
    for f, i in zip(eps[::2], eps[1::2]):
        tail = f.path[len(f.reach_path) - 1 :]
        assert f.explore_path[: len(tail)] == tail and f.explore_path[0] == f.reach_path[-1]
        assert i.path == f.path + f.explore_path[len(tail) :] and i.explore_path == f.explore_path
        assert i.explore_length == pytest.approx(scene.navgraph.path_length(f.explore_path))
        tails += len(tail) > 1
    assert tails > 0  # some reference paths go on inside the room after entering it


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


def test_verifier_matches_names_not_strings(data):
    """An LLM's "antique sofa" is there when a sofa is; "fridge" names a refrigerator; "bed" is not
    a "bedside table" (whole words only)."""
    from lingonav.language.verifier import object_names_match

    assert object_names_match("antique sofa", "sofa") and object_names_match("fridge", "refrigerator")
    assert object_names_match("Lamp.", "floor lamp") and not object_names_match("bed", "bedside table")
    splits, scenes, _ = data
    e = next(x for x in _all(splits) if x.feasible)
    scene = scenes[e.scene_id]
    for v in (Verifier(use_detector=False), Verifier(use_annotations=False)):
        exact = v.check(scene, e.target_room, e.object_name)
        if exact.present:  # the annotations always see it; the detector only when it fires on it
            assert v.check(scene, e.target_room, f"antique {e.object_name}").present


def test_audit_samples_five_percent(data):
    splits, scenes, _ = data
    rep = audit(_all(splits), scenes, fraction=0.05, seed=0)
    n_inf = sum(not e.feasible for e in _all(splits))
    assert rep.population == n_inf and rep.sampled == max(1, round(0.05 * n_inf))
    assert rep.error_rate == 0.0  # the shipped pipeline checks the annotations
    full = audit(_all(splits), scenes, fraction=1.0, seed=0)
    assert full.sampled == n_inf and full.errors == 0


def test_audit_command_reads_a_written_dataset(data, tmp_path, capsys):
    """``python -m lingonav.datasets.navnf audit DIR`` (the dataset layer reads the directory, the verifier audits)."""
    import json

    from lingonav.datasets.navnf import main as navnf_main

    splits, scenes, _ = data
    write_navnf_dataset(tmp_path / "ds", splits, scenes, {})
    assert navnf_main(["audit", str(tmp_path / "ds"), "--fraction", "1.0"]) == 0
    rep = json.loads(capsys.readouterr().out)
    n_inf = sum(not e.feasible for e in _all(splits))
    assert rep["population"] == rep["sampled"] == n_inf and rep["errors"] == 0
    assert len(rep["sampled_ids"]) == min(10, n_inf)


# --- batch, env, sensors in the batch -------------------------------------------------------
def test_batch_not_found_and_expert(data, sensors):
    splits, scenes, _ = data
    eps = splits["val_unseen"]
    recs = rollout(ExpertAgent(), eps, scenes, batch_size=4, sensors=sensors)
    m = navnf_metrics([r["terms"] for r in recs])
    assert m["reach_sr"] == m["reach_found_sr"] == m["reach_found_spl"] == m["found_f1"] == 1.0
    assert {r["answer"] for r in recs if not r["feasible"]} == {"not_found"}
    assert all(r["metrics"]["success"] == 1.0 for r in recs)
    # NOT_FOUND on the first step: an answer, but no Reach&Found success.
    b = NavNFTaskBatch(scenes, 1, sensors=sensors)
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


def test_observations_are_the_sensors(data, sensors):
    splits, scenes, _ = data
    e = splits["val_unseen"][0]
    b = NavNFTaskBatch(scenes, 2, sensors=sensors)
    b.load(1, e)
    obs = b.observe()
    assert set(obs) == set(OBSERVATION_KEYS)
    assert all(isinstance(v, np.ndarray) and len(v) == 2 for v in obs.values())
    assert list(obs["active"]) == [False, True] and obs["instruction"][1] == e.instruction
    sim = b.sim(e.scene_id)
    assert obs["viewpoint_id"][1] == e.start_node and obs["viewpoint"][1] == sim.graph.index(e.start_node)
    cands = sim.candidates(1)
    assert list(obs["candidate_id"][1][: len(cands)]) == [c.node_id for c in cands]
    assert list(obs["candidate_node"][1][: len(cands)]) == [c.index for c in cands]
    assert np.allclose(obs["room_probs"][1].sum(), 1.0, atol=1e-4) and obs["room_type"][1] == obs["room_probs"][1].argmax()
    m = obs["detection_mask"][1]
    assert m.any() and (np.abs(obs["detection_heading"][1][m]) <= np.pi + 1e-6).all()
    assert list(obs["detection_score"][1][m]) == sorted(obs["detection_score"][1][m], reverse=True)
    assert (obs["detection_score"][1][m] >= 0.75).all() and obs["sensors_available"][1]


def test_detections_are_seeded_per_episode_not_by_batching(data, sensors):
    splits, scenes, _ = data
    eps = splits["val_unseen"][:3]
    one = NavNFTaskBatch(scenes, 1, sensors=sensors)
    three = NavNFTaskBatch(scenes, 3, sensors=sensors)
    one.load(0, eps[2])
    for s, e in enumerate(eps):
        three.load(s, e)
    for _ in range(3):
        a, c = one.observe(), three.observe()
        for k in ("detection_name", "detection_score", "detection_depth", "room_type", "candidate_free"):
            assert np.array_equal(a[k][0], c[k][2]), k
        one.step(np.array([0]))
        three.step(np.array([0, 0, 0]))
    # Another episode at the same viewpoint draws its own detections.
    twin = next(x for x in splits["val_unseen"] if x.pair_id == eps[2].pair_id and x.episode_id != eps[2].episode_id)
    det = NavNFTaskBatch(scenes, 1, sensors=sensors).sensors.detector
    g = scenes[twin.scene_id].navgraph
    draws = [det.detect(scenes[twin.scene_id], g.index(n), key).scores.tolist() for n in twin.room_nodes for key in (twin.episode_id, eps[2].episode_id)]
    assert any(draws[i] != draws[i + 1] for i in range(0, len(draws), 2))


def test_observed_room_types_are_estimates_not_labels(data, sensors):
    _, scenes, _ = data
    hits = total = 0
    for scene in scenes.values():
        node_p, _ = sensors.recognizer.probabilities(scene)
        truth = node_room_types(scene)
        hits += int((node_p.argmax(axis=1) == truth).sum())
        total += len(truth)
    assert 0.3 < hits / total < 1.0


# --- agents ---------------------------------------------------------------------------------
class _NoBatch:
    """Stands in for the batch where an observation-only agent must never look."""

    def __getattr__(self, name: str):
        raise AssertionError(f"a non-privileged agent read batch.{name}")


def _honest_agents(trained):
    return [RandomNavNFAgent(seed=1), AlwaysNotFoundAgent(), LLMNavNFAgent(), SupervisedNavNFAgent(trained["sup"]),
            ROAMAgent(trained["nav"]), ROAMAgent(trained["nav"], use_free=False)]  # fmt: skip


def test_navnf_rollout_passes_only_observations(data, sensors, trained):
    """Every non-privileged NAV-NF agent runs the whole loop on observations alone."""
    splits, scenes, _ = data
    eps = splits["val_unseen"]
    for agent in _honest_agents(trained):
        assert not is_privileged(agent) and describe_agent(agent)["privileged"] is False
        real = agent.act
        calls = []

        def act(*args, _real=real, _calls=calls):
            assert len(args) == 1, "the loop handed a non-privileged agent more than its observations"
            obs = args[0]
            assert set(obs) == set(OBSERVATION_KEYS) and all(isinstance(v, np.ndarray) for v in obs.values())
            _calls.append(1)
            return _real(obs)

        agent.act = act
        batch = NavNFTaskBatch(scenes, 3, sensors=sensors)
        recs = [r for _, _, r in run_episodes(batch, agent, eps)]
        assert len(recs) == len(eps) and calls
        assert {r["answer"] for r in recs} <= {"stop", "not_found", "none"}
        assert agent_actions(agent, batch.observe(), _NoBatch()).shape == (3,)


def test_agents_run_and_shortcut_agents_behave(data, sensors):
    splits, scenes, _ = data
    eps = splits["val_unseen"]
    m = navnf_metrics([r["terms"] for r in rollout(AlwaysNotFoundAgent(), eps, scenes, sensors=sensors)])
    assert m["found_sr"] == 1.0 and m["reach_found_spl"] == 0.0 and m["reach_sr"] == 0.0
    for agent in (RandomNavNFAgent(seed=1), LLMNavNFAgent()):
        recs = rollout(agent, eps, scenes, sensors=sensors)
        assert len(recs) == len(eps) and all(r["metrics"]["steps"] <= 40 for r in recs)
    assert LLMNavNFAgent().llm == "rule planner (no LLM)" and RandomNavNFAgent().llm == "none"


def test_roam_plans_only_on_viewpoints_it_has_seen(data, sensors, trained, monkeypatch):
    """Every path ROAM plans goes to a viewpoint it saw before, through viewpoints it saw."""
    splits, scenes, _ = data
    eps = [e for v in splits.values() for e in v]
    routes = []
    real = ObservedPlanner.route

    def route(self, mem, source, target):
        path = real(self, mem, source, target)
        routes.append((target in mem.seen, path is None or set(path) <= mem.seen))
        return path

    monkeypatch.setattr(ObservedPlanner, "route", route)
    agent = ROAMAgent(trained["nav"])
    agent.keep_memories = True
    rollout(agent, eps, scenes, sensors=sensors)
    mems = agent.memories + list(agent.mem.values())
    plans = [p for m in mems for p in m.plans]
    assert plans and routes and all(seen for _, _, seen in plans)
    assert all(a and b for a, b in routes)
    # The memory is the observed subgraph: every remembered edge joins two seen viewpoints.
    for m in mems:
        assert set(m.edges) <= m.seen and all(set(v) <= m.seen for v in m.edges.values())
        assert m.visited <= m.seen


def test_oracle_roam_is_privileged_with_perfect_perception(data, sensors, trained):
    splits, scenes, _ = data
    agent = OracleROAMAgent(trained["nav"])
    d = describe_agent(agent)
    assert d["name"] == "roam (oracle perception)" and d["privileged"] and "verifier_detector" in d["privileged_inputs"]
    from lingonav.tasks.navnf_sensors import oracle_observations

    e = splits["val_unseen"][1]
    b = NavNFTaskBatch(scenes, 1, sensors=sensors)
    b.load(0, e)
    obs = oracle_observations(b, b.observe())
    scene = scenes[e.scene_id]
    here = int(obs["viewpoint"][0])
    assert obs["room_type"][0] == node_room_types(scene)[here]
    names = [n for n, ok in zip(obs["detection_name"][0], obs["detection_mask"][0]) if ok]
    assert set(names) == ObjectDetector(scene).detected_names(here) == set(verifier_detections(scene, here).names)
    recs = rollout(agent, splits["val_unseen"], scenes, sensors=sensors)
    assert len(recs) == len(splits["val_unseen"])


def test_tiny_training_end_to_end(data, sensors, trained):
    """Both learned agents train (tiny configuration) from observation features and run."""
    splits, scenes, _ = data
    reach, full, log = trained["reach"], trained["full"], trained["log"]
    assert 0 < len(reach) < len(full)
    assert GraphSim.NOT_FOUND in full.actions and GraphSim.STOP in full.actions
    assert GraphSim.NOT_FOUND not in reach.actions and GraphSim.STOP not in reach.actions
    assert len(log) == 2 and all(np.isfinite(r.train_loss) for r in log) and log[1].train_loss < log[0].train_loss
    # The demonstrations carry the test-time features: the same ones an agent computes from the observations.
    b = NavNFTaskBatch(scenes, 1, sensors=sensors)
    e = splits["train"][0]
    b.load(0, e)
    mem = new_memory(e.instruction)
    v = slot_view(b.observe(), 0)
    update_memory(v, mem)
    f = step_features(v, mem)
    first = full.features[0]
    assert all(np.array_equal(f[k], first[k]) for k in f)


def test_shared_features_carry_detections_toward_candidates(data, sensors):
    splits, scenes, _ = data
    e = next(x for x in splits["train"] if x.feasible)
    b = NavNFTaskBatch(scenes, 1, sensors=sensors)
    b.load(0, e)
    inside = None
    for n in e.room_nodes:
        b.sim(e.scene_id).reset([n], np.zeros(1), agents=np.array([0]))
        v = slot_view(b.observe(), 0)
        if closeness(v, e.object_name) > 0:
            inside = v
            break
    assert inside is not None, "the target is detected from some viewpoint of its room"
    mem = new_memory(e.instruction)
    update_memory(inside, mem)
    f = step_features(inside, mem)
    assert f["cand"].shape == (len(inside.candidates), 11) and f["glob"].shape == (9,)
    tgt = mem.target_type
    for i, c in enumerate(inside.candidates):
        want = closeness(inside, e.object_name, toward=c.j) if c.room_type == tgt else 0.0
        assert f["cand"][i, 9] == pytest.approx(want)
    assert f["glob"][1] == 1.0
    assert f["glob"][6] == pytest.approx(closeness(inside, e.object_name) if inside.room_type == tgt else 0.0)
    assert all(d.toward in {c.j for c in inside.candidates} | {-1} for d in inside.detections)


def test_parse_and_text_planner():
    p = parse_instruction("Exit the den, turn left down the hall and enter the kitchen and open the fridge next to the stove.")
    assert p.target_room_type == "kitchen" and p.object_name == "refrigerator" and p.landmark_name == "stove"
    assert {"family room", "hallway", "kitchen"} <= p.mentioned_types
    assert parse_instruction("Go into the kitchen and open the fridge.").landmark_name == ""
    go = "Go into the kitchen and open the fridge."
    text = ("You are in a kitchen.\nObjects seen here: refrigerator (1.2 m), stove (2.0 m).\nNavigable viewpoints:\n"
            "  0: -90 degrees (left), 1.5 m, hallway")  # fmt: skip
    assert plan_from_text(go, text) == {"action": "stop"}
    # Seen far from here, toward a kitchen viewpoint: go that way first.
    text = ("You are in a kitchen.\nObjects seen here: refrigerator (3.9 m).\nNavigable viewpoints:\n"
            "  0: -90 degrees (left), 1.5 m, hallway\n"
            "  1: 20 degrees (right), 1.2 m, kitchen, you see: refrigerator (3.9 m), visited")  # fmt: skip
    assert plan_from_text(go, text) == {"action": "move", "candidate": 1}
    text = "You are in a kitchen.\nObjects seen here: stove (1.0 m).\nNavigable viewpoints:\n  0: 10 degrees (ahead), 1.5 m, kitchen, visited"
    assert plan_from_text(go, text) == {"action": "not_found"}
    text = "You are in a hallway.\nObjects seen here: none.\nNavigable viewpoints:\n  0: 10 degrees (ahead), 1.5 m, hallway\n  1: 80 degrees (right), 2.0 m, kitchen"
    assert plan_from_text(go, text) == {"action": "move", "candidate": 1}


def test_text_observation_lists_candidates(data, sensors):
    splits, scenes, _ = data
    e = splits["val_unseen"][0]
    b = NavNFTaskBatch(scenes, 1, sensors=sensors)
    b.load(0, e)
    v = slot_view(b.observe(), 0)
    text = describe_observation(v, new_memory(e.instruction))
    n = len(b.sim(e.scene_id).candidates(0))
    assert text.count(" m, ") == n and "You are in a" in text and "Objects seen here: " in text
    plan = plan_from_text(e.instruction, text)
    assert plan["action"] in ("move", "stop", "not_found")


class _ReachThenExplore:
    """The expert's reach path, then ROAM's stage 2 on the observations (isolates the explorer)."""

    name = "reach expert + explorer"
    privileged = ("expert_actions", "room_labels")

    def __init__(self) -> None:
        self.explorer = RoomExplorer()
        self.mem = {}
        self.done = []

    def reset(self, mask, episode_ids) -> None:
        for s in np.flatnonzero(mask):
            if int(s) in self.mem:
                self.done.append(self.mem.pop(int(s)))

    def act(self, observations, batch):
        expert = batch.expert_actions()
        out = np.full(batch.num_slots, GraphSim.STOP, dtype=np.int64)
        for b in np.flatnonzero(observations["active"]):
            mem = self.mem.setdefault(int(b), new_memory(str(observations["instruction"][b])))
            v = slot_view(observations, int(b))
            update_memory(v, mem)
            if node_room_types(batch.scenes[batch.scene_of[b]])[v.here] == mem.target_type:
                mem.stage = 2
            out[b] = self.explorer.act(v, mem, ObservedPlanner()) if mem.stage == 2 else expert[b]
            mem.steps += 1
        return out


def test_room_explorer_stops_where_it_detected_the_object_and_answers_not_found_otherwise(data, sensors):
    splits, scenes, _ = data
    eps = [e for v in splits.values() for e in v]
    agent = _ReachThenExplore()
    recs = rollout(agent, eps, scenes, batch_size=3, sensors=sensors)
    det = NavNFTaskBatch(scenes, 1, sensors=sensors).sensors.detector
    nf_on_infeasible, stop_where_seen = [], []
    for e, r in zip(eps, recs):
        scene = scenes[e.scene_id]
        g = scene.navgraph
        walk = [g.index(n) for n in r["trajectory"]]
        assert r["terms"]["reached"]  # the expert's reach path enters the room
        seen_on_walk = [n for n in walk if e.object_name in det.detect(scene, n, e.episode_id).names]
        if r["answer"] == "stop":
            # It stops only where its own detector reported the object, on this episode's draws.
            assert walk[-1] in seen_on_walk
            stop_where_seen.append(True)
        if not e.feasible:
            nf_on_infeasible.append(r["answer"] == "not_found")
        elif not seen_on_walk:
            assert r["answer"] != "stop"
    assert np.mean(nf_on_infeasible) >= 0.7 and stop_where_seen
    correct_feasible = [r["terms"]["correct"] for e, r in zip(eps, recs) if e.feasible]
    assert np.mean(correct_feasible) >= 0.4
