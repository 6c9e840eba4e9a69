"""RoomNav training end to end on a tiny configuration: the panorama sensor, the observation-only
agent, labels, IL, PPO, SIL, embeddings, the appearance probe and the bench."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from lingonav.agents.roomnav_models import END_TOKEN, IGNORE, MODULES, RoomNavModelConfig, RoomNavNavigator, parse_modules
from lingonav.agents.visual_encoder import FrozenVisualEncoder, PanoramaFeaturizer, PretrainConfig, RoomObjectCNN, VisualEncoderConfig, pretrain_visual_encoder
from lingonav.errors import OptionError
from lingonav.evaluation.embeddings import align_to_layout, embedding_correlation, embedding_report, plot_embeddings, room_layout
from lingonav.tasks.loop import agent_actions, describe_agent, is_privileged, run_episodes
from lingonav.tasks.roomnav import PanoramaSensorConfig, RoomNavBatch, RoomNavConfig, sample_roomnav_episodes
from lingonav.training import roomnav_trainer as RT
from lingonav.world.house import generate_house
from lingonav.world.vocab import ROOM_TYPE_INDEX

ENC = VisualEncoderConfig(resolution=16, channels=(8, 16), feature_dim=16)
TASK = RoomNavConfig(max_steps=120)


@pytest.fixture(scope="module")
def world():
    torch.manual_seed(0)
    houses = [generate_house(k, rooms=(5, 6)) for k in range(3)]
    scenes = {h.id: h for h in houses}
    train_eps = [e for h in houses[:2] for e in sample_roomnav_episodes(h, 3, seed=1, config=TASK)]
    unseen_eps = sample_roomnav_episodes(houses[2], 3, seed=2, config=TASK, split="val_unseen")
    feat = PanoramaFeaturizer(FrozenVisualEncoder(RoomObjectCNN(ENC)), ENC)
    records = RT.rollout(train_eps, scenes, feat, RT.ExpertController(), task_config=TASK, num_slots=6)
    return houses, scenes, train_eps, unseen_eps, feat, records


def test_expert_records_and_labels(world) -> None:
    houses, scenes, train_eps, _, feat, records = world
    assert [r.episode.episode_id for r in records] == [e.episode_id for e in train_eps]
    for r in records:
        assert r.result["metrics"]["success"] == 1.0  # the expert reaches the nearest target room
        assert r.features.shape == (len(r), 3, feat.dim)
        assert r.actions[-1] == 0 and np.array_equal(r.labels, r.actions)  # no noise: labels = taken
        lab = RT.make_labels(r, scenes[r.episode.scene_id])
        target = ROOM_TYPE_INDEX[r.episode.target_room_type]
        assert lab.target == target
        # CS_RS: the route's rooms backwards, ending with END; the start room comes last.
        seq = lab.sequence.tolist()
        n = seq.index(END_TOKEN)
        scene = scenes[r.episode.scene_id]
        route = RT.route_rooms(r.room_ids)
        types = [ROOM_TYPE_INDEX[scene.room(i).type] for i in route]
        assert seq[:n] == list(reversed(types[:-1]))[:n]
        assert all(v == IGNORE for v in seq[n + 1 :])
        # CS_Nxt: the target type once inside the target room, and at the last step.
        inside = np.isin(r.room_ids, r.episode.target_rooms)
        assert np.all(lab.next_room[inside] == target) and lab.next_room[-1] == target
        # SU_PN: one question seen on the way, one not.
        seen = set(lab.detection.ravel().tolist()) | set(lab.current_room.tolist())
        assert lab.questions[0] in seen and lab.questions[1] not in seen
        assert lab.answers.tolist() == [1.0, 0.0]


def test_noisy_expert_keeps_expert_labels(world) -> None:
    _, scenes, train_eps, _, feat, _ = world
    recs = RT.rollout(train_eps[:3], scenes, feat, RT.ExpertController(noise=0.5, seed=3), task_config=TASK, num_slots=3)
    assert any(not np.array_equal(r.labels, r.actions) for r in recs)
    for r in recs:
        s = RT.make_samples([r], scenes)
        if s:
            np.testing.assert_array_equal(s[0].labels.actions, r.labels)
            np.testing.assert_array_equal(s[0].labels.taken, r.actions)


def test_il_ppo_sil_end_to_end(world) -> None:
    _, scenes, train_eps, unseen_eps, feat, records = world
    samples = RT.make_samples(records, scenes)
    cfg = RT.ILConfig(model=RoomNavModelConfig(modules=parse_modules("+".join(MODULES)), feature_dim=feat.dim, hidden=16, visual_dim=16, room_embed=8), epochs=3, batch_size=4)
    model, logs = RT.train_il(samples, cfg)
    assert len(logs) == 3 and logs[-1].total < logs[0].total
    for k in ("action", *MODULES):
        assert np.isfinite(getattr(logs[-1], k))
    res = RT.evaluate_navigator(model, feat, unseen_eps, scenes, task_config=TASK)
    assert len(res) == len(unseen_eps) and all("non_stop_spl" in r["metrics"] for r in res)
    summary = RT.summarize_roomnav(res)
    assert set(summary["overall"]) == set(RT.REPORT_METRICS)

    frozen_before = {n: p.detach().clone() for n, p in model.named_parameters()}
    frozen_ids = {id(p) for p in model.module_parameters(MODULES)} | {id(model.room_embedding.weight)}
    plogs = RT.train_ppo(model, feat, train_eps, scenes, RT.PPOConfig(total_steps=2 * 3 * 8, num_envs=3, rollout_steps=8, value_warmup=0), task_config=TASK)
    assert [p.update for p in plogs] == [0, 1] and plogs[-1].env_steps == 48
    for n, p in model.named_parameters():
        if id(p) in frozen_ids:
            torch.testing.assert_close(p, frozen_before[n], msg=f"{n} changed during PPO")
    assert not torch.equal(model.actor.weight, frozen_before["actor.weight"])
    assert all(p.requires_grad for p in model.parameters())

    emb_before = model.room_embedding.weight.detach().clone()
    rd_before = {n: p.detach().clone() for n, p in model.su_rd.named_parameters()}
    slogs = RT.train_sil(model, feat, unseen_eps, scenes, RT.SILConfig(rounds=2, episodes_per_round=3, updates_per_round=2), anchor_samples=samples, task_config=TASK)
    assert len(slogs) == 2 and all(np.isfinite(s.su_cr) and np.isfinite(s.su_pn) for s in slogs)
    assert not torch.equal(model.room_embedding.weight, emb_before)
    for n, p in model.su_rd.named_parameters():
        torch.testing.assert_close(p, rd_before[n])  # SU_RD makes the labels: frozen


def test_il_on_a_handful_of_episodes_reproduces_their_stop(world) -> None:
    """The sanity check of the STOP pipeline: labels (one STOP, at the last step), loss, the
    navigator's inputs and the evaluation's action indexing. A model fitted to three expert
    episodes calls STOP exactly where they do, teacher-forced and closed loop; one epoch does not."""
    _, scenes, train_eps, _, feat, records = world
    samples = RT.make_samples(records[:3], scenes)
    assert len(samples) == 3 and all(s.labels.actions[-1] == 0 and (s.labels.actions[:-1] != 0).all() for s in samples)
    mcfg = RoomNavModelConfig(feature_dim=feat.dim, hidden=32, visual_dim=32)
    cfg = RT.ILConfig(model=mcfg, epochs=1, batch_size=3, learning_rate=1e-2, prev_action_dropout=0.0, seed=0)

    def stops_where_the_expert_does(m: RoomNavNavigator) -> bool:
        return all(p[-1] == 0 and (p[:-1] != 0).all() for p in RT.teacher_forced_actions(m, samples))

    underfitted, logs = RT.train_il(samples, cfg)
    assert not stops_where_the_expert_does(underfitted) and logs[0].stop_precision < 0.5  # the check can fail
    model, logs = RT.train_il(samples, replace(cfg, epochs=80))
    assert logs[-1].stop_recall == 1.0 and logs[-1].stop_precision == 1.0
    assert stops_where_the_expert_does(model)  # STOP at each episode's last step, nowhere else
    res = RT.evaluate_navigator(model, feat, train_eps[:3], scenes, task_config=TASK)
    for s, r in zip(samples, res):
        assert r["metrics"]["success"] == 1.0 and r["actions"] == s.labels.actions.tolist()


def test_bucketed_il_batches_cover_every_sample_once() -> None:
    gen = torch.Generator().manual_seed(0)
    lengths = [int(v) for v in np.random.default_rng(0).integers(5, 200, 100)]
    plain = RT._epoch_batches(100, 8, torch.Generator().manual_seed(0))
    bucketed = RT._epoch_batches(100, 8, gen, lengths, pool=4)
    for batches in (plain, bucketed):
        assert sorted(i for b in batches for i in b) == list(range(100))
    def spread(bs: list[list[int]]) -> float:
        return float(np.mean([max(lengths[i] for i in b) - min(lengths[i] for i in b) for b in bs]))

    assert spread(bucketed) < 0.5 * spread(plain)  # similar lengths share a batch: fewer padded LSTM steps
    assert bucketed == RT._epoch_batches(100, 8, torch.Generator().manual_seed(0), lengths, pool=4)  # deterministic


def test_step_limit_is_a_multiple_of_the_expert_lengths() -> None:
    from lingonav.bench.roomnav import step_limit

    steps = list(range(1, 101))  # 95th percentile 95.05
    assert step_limit(steps, 2.0, 0.95) == 200 and step_limit(steps, 1.0, 0.5) == 60 and step_limit([3], 1.0) == 10
    with pytest.raises(OptionError, match="expert"):
        step_limit([])


def test_sil_needs_room_detection(world) -> None:
    _, scenes, _, unseen_eps, feat, _ = world
    model = RoomNavNavigator(RoomNavModelConfig(modules=("su_cr",), feature_dim=feat.dim, hidden=8))
    with pytest.raises(OptionError, match="SU_RD"):
        RT.train_sil(model, feat, unseen_eps, scenes)


def test_ppo_reward_is_progress_plus_success_bonus() -> None:
    cfg = RT.ppo_task_config(RoomNavConfig(max_steps=77))
    assert cfg.max_steps == 77
    assert (cfg.rewards.progress_scale, cfg.rewards.slack, cfg.rewards.collision, cfg.rewards.success_bonus) == (1.0, 0.0, 0.0, 10.0)


def test_pretraining_learns_room_types() -> None:
    houses = [generate_house(k, rooms=(5, 6)) for k in range(2)]
    res = pretrain_visual_encoder(houses, PretrainConfig(encoder=ENC, views_per_scene=60, epochs=3, batch_size=32))
    assert len(res.log) == 3 and res.log[-1].train_loss < res.log[0].train_loss
    assert all(not p.requires_grad for p in res.encoder.module.parameters())
    assert res.encoder.encode(np.zeros((2, 3, 16, 16, 3), dtype=np.uint8)).shape == (2, 3, 16)


def test_embedding_alignment_and_correlation() -> None:
    rng = np.random.default_rng(0)
    layout = rng.normal(size=(6, 2)) * 5
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    vectors = np.concatenate([2.0 * layout @ rot, np.zeros((6, 3))], axis=1)  # rotated, scaled, padded
    al = align_to_layout(vectors, layout)
    np.testing.assert_allclose(al.points, layout, atol=1e-8)
    assert al.disparity < 1e-12 and al.explained_variance == pytest.approx(1.0)
    dist = np.linalg.norm(layout[:, None] - layout[None], axis=-1)
    c = embedding_correlation(vectors, dist)
    assert c["pearson"] == pytest.approx(1.0) and c["spearman"] == pytest.approx(1.0) and c["pairs"] == 15
    c_rand = embedding_correlation(rng.normal(size=(6, 4)), dist)
    assert c_rand["spearman"] < 0.9


def test_room_layout_and_plot(tmp_path: Path) -> None:
    house = generate_house(4, rooms=(5, 6))
    lay = room_layout(house)
    assert lay.distances.shape == (len(lay.types),) * 2
    assert np.allclose(lay.distances, lay.distances.T) and np.all(np.diag(lay.distances) == 0)
    assert np.all(lay.distances[~np.eye(len(lay.types), dtype=bool)] > 0)
    table = np.random.default_rng(1).normal(size=(len(ROOM_TYPE_INDEX), 8))
    rep = embedding_report(house, {"a": table, "b": table * 2})
    assert rep["a"]["spearman"] == pytest.approx(rep["b"]["spearman"])  # scale-free
    p = plot_embeddings(house, {"before": table, "after": table + 0.1}, tmp_path / "emb.png")
    assert p.stat().st_size > 10_000


def test_bench_tiny_writes_table(tmp_path: Path) -> None:
    from lingonav.bench.roomnav import CI_METHOD, EXPERT_ROW, POSE_CAMERA_ROW, SIZES, run_bench

    report = run_bench(SIZES["tiny"], tmp_path, presets=("paper",), only=("baseline", "SU_PN+SU_RD"), log=lambda s: None, size_name="tiny")
    md = (tmp_path / "roomnav.md").read_text()
    data = json.loads((tmp_path / "roomnav.json").read_text())
    assert data["size"] == "tiny" and data["test_houses"] == SIZES["tiny"].unseen_houses and data["ci_method"] == CI_METHOD
    probe = data["appearance_probe"]
    assert 0.0 <= probe["accuracy"] <= 1.0 and 0.0 < probe["chance"] <= 1.0 and probe["test_items"] > 0
    summaries = data["results"]["paper"]["summaries"]
    for row in ("random", "forward-only", "baseline", "baseline (IL)", "SU_PN+SU_RD", "SU_PN+SU_RD (IL)", "SU_PN+SU_RD + SIL", POSE_CAMERA_ROW):
        assert f"| {row} |" in md and row in summaries
    findings = data["findings"]["paper"]
    assert set(findings) >= {"cs_helps_long_routes", "su_helps_stopping", "su_reduces_steps", "combined_generalises_best",
                             "sil_improves_unseen", "embeddings_mimic_layout_after_sil", "privileged_camera_effect"}
    for fd in findings.values():
        d = fd["difference"]
        assert d is None or (d["verdict"] in ("holds", "reversed", "undecided") and d["clusters"] >= 2)
    assert findings["cs_helps_long_routes"]["difference"] is None  # no CS model ran
    assert (tmp_path / "roomnav_ppo.png").exists() and (tmp_path / "roomnav_embeddings.png").exists()
    assert summaries["forward-only"]["overall"]["success"]["mean"] == 0.0  # never stops
    # The step limit comes from the expert's training-episode lengths (tiny: 1 x their 95th percentile).
    lim = data["results"]["paper"]["step_limit"]
    assert lim["max_steps"] == data["results"]["paper"]["task"]["max_steps"] == max(10, math.ceil(lim["expert_steps_train"]["p95"] / 10) * 10)
    assert f"| {EXPERT_ROW} |" in md and summaries[EXPERT_ROW]["overall"]["success"]["mean"] == lim["expert_success_eval"] > 0.5
    assert f"Step limit {lim['max_steps']}:" in md
    assert report["results"]["paper"]["task"]["turn_angle_deg"] == 10.0 and len(report["results"]["paper"]["task"]["target_types"]) == 27


def test_verdicts_and_cluster_intervals() -> None:
    from lingonav.bench.roomnav import _paired, _verdict

    assert _verdict(0.1, 0.3) == "holds" and _verdict(-0.3, -0.1) == "reversed" and _verdict(-0.1, 0.2) == "undecided"
    assert _verdict(0.0, 0.0) == "undecided" and _verdict(float("nan"), 1.0) == "undecided"
    houses = np.repeat(np.arange(10), 6)
    rng = np.random.default_rng(0)
    a = rng.random(60) < 0.8
    b = rng.random(60) < 0.2
    d = _paired(a.astype(float), b.astype(float), houses, seed=0)
    assert d["verdict"] == "holds" and d["clusters"] == 10 and d["lo"] < d["mean"] < d["hi"]
    # One house carrying the whole effect: the cluster interval is far wider than an episode-level one.
    c = np.zeros(60)
    c[houses == 3] = 1.0
    wide = _paired(c, np.zeros(60), houses, seed=0)
    assert wide["lo"] <= 0.0 and wide["verdict"] == "undecided"


def test_appearance_probe_near_chance_and_able_to_fail() -> None:
    from lingonav.bench.roomnav import appearance_probe, appearance_statistics, probe_accuracy
    from lingonav.sim.render import scene_tables

    train = [generate_house(k, rooms=(6, 8)) for k in range(10)]
    test = [generate_house(500 + k, rooms=(6, 8)) for k in range(6)]
    x, y = appearance_statistics(train[0])
    assert x.shape == (len(train[0].rooms), 15) and y.tolist() == [ROOM_TYPE_INDEX[r.type] for r in train[0].rooms]
    p = appearance_probe(train, test)
    assert p["test_items"] == sum(len(h.rooms) for h in test)
    assert p["accuracy"] <= p["chance"] + 0.12, p  # colours do not give the room type away
    # Positive control: paint each room type its own wall colour and the same probe reads it off.
    for h in train + test:
        t = scene_tables(h)
        for i, room in enumerate(h.rooms):
            t.wall_tex[i] = np.random.default_rng(ROOM_TYPE_INDEX[room.type]).integers(0, 255, 3).astype(np.uint8)
    q = appearance_probe(train, test)
    assert q["accuracy"] > q["chance"] + 0.4, q
    # The classifier itself: separable synthetic data.
    rng = np.random.default_rng(1)
    yy = rng.integers(0, 3, 200)
    xx = np.eye(3)[yy] * 4 + rng.normal(size=(200, 3))
    assert probe_accuracy(xx[:150], yy[:150], xx[150:], yy[150:])["accuracy"] > 0.9


def test_panorama_sensor_equals_rendering_at_the_agent_pose() -> None:
    from gymnasium import spaces

    from lingonav.sim.render import Renderer

    house = generate_house(7, rooms=(5, 6))
    cam = PanoramaSensorConfig(width=16, height=12, depth=True)
    cfg = RoomNavConfig(max_steps=30, panorama=cam)
    eps = sample_roomnav_episodes(house, 3, seed=4, config=cfg)
    batch = RoomNavBatch({house.id: house}, 3, config=cfg)
    batch.load(0, eps[0])
    batch.load(1, eps[1])  # slot 2 stays empty
    space = spaces.Dict(batch.goal_observation_space())
    ref = Renderer(house, cam.render_config())
    for actions in ([1, 2, 0], [3, 1, 0], [1, 1, 0], [0, 2, 0]):
        obs = batch.observe()
        pos, hd, _ = batch.poses()
        want = ref.render_panorama(pos[:2], hd[:2], 3, outputs=("rgb", "depth"))
        np.testing.assert_array_equal(obs["panorama_rgb"][:2], want["rgb"])
        np.testing.assert_array_equal(obs["panorama_depth"][:2, ..., 0], want["depth"])
        assert obs["panorama_rgb"].shape == (3, 3, 12, 16, 3) and not obs["panorama_rgb"][2].any()  # empty slot: zeros
        assert space.contains({k: v[0] for k, v in obs.items()})
        # left, front, right at 90 degrees: the front view is the plain camera at the pose
        front = Renderer(house, cam.render_config()).render(pos[:2], hd[:2])["rgb"]
        np.testing.assert_array_equal(obs["panorama_rgb"][:2, 1], front)
        batch.step(np.array(actions))
    assert "panorama_rgb" not in RoomNavBatch({house.id: house}, 1, config=RoomNavConfig()).goal_observation_space()
    with pytest.raises(ValueError, match="panorama"):
        RoomNavBatch({house.id: house}, 1).panorama_observation()


class _NoBatch:
    def __getattr__(self, name: str):
        raise AssertionError(f"an observation-only agent read batch.{name}")


def test_roomnav_agent_runs_on_observations_only(world) -> None:
    _, scenes, train_eps, unseen_eps, feat, records = world
    model = RoomNavNavigator(RoomNavModelConfig(modules=("su_rd", "cs_nxt"), feature_dim=feat.dim, hidden=8, visual_dim=8, room_embed=4))
    agent = RT.RoomNavAgent(model, feat)
    assert not is_privileged(agent) and describe_agent(agent)["privileged_inputs"] == []
    batch = RoomNavBatch(scenes, 2, config=RT.sensor_task_config(TASK, feat))
    seen: list[set[str]] = []
    real = agent.act

    def act(observations):  # the loop hands the observations and nothing else
        seen.append(set(observations))
        return real(observations)

    agent.act = act  # type: ignore[method-assign]
    results = [r for _, _, r in run_episodes(batch, agent, unseen_eps)]
    assert len(results) == len(unseen_eps) and seen and all(s == {"target_room", "panorama_rgb"} for s in seen)
    agent.reset(np.ones(2, dtype=bool), [None, None])
    assert agent_actions(agent, batch.observe(), _NoBatch()).shape == (2,)
    # evaluate_navigator is this agent through the same loop: the same results.
    again = RT.evaluate_navigator(model, feat, unseen_eps, scenes, task_config=TASK, num_slots=2)
    assert [r["actions"] for r in again] == [r["actions"] for r in sorted(results, key=lambda r: [e.episode_id for e in unseen_eps].index(r["episode_id"]))]
    with pytest.raises(OptionError, match="panorama_rgb"):
        agent.act({"target_room": np.zeros(2, dtype=np.int64)})


def test_training_features_are_the_sensor_features(world) -> None:
    # What IL trains on is what the agent computes from its sensor at the same poses.
    _, scenes, train_eps, _, feat, _ = world

    class Recording(RT.ExpertController):
        poses: list = []

        def act(self, obs, batch, live):
            pos, hd, _ = batch.poses()
            self.poses.append((pos[0].copy(), float(hd[0])))
            return super().act(obs, batch, live)

    ctrl = Recording()
    (r,) = RT.rollout(train_eps[:1], scenes, feat, ctrl, task_config=TASK, num_slots=1)
    scene = scenes[r.episode.scene_id]
    pos = np.array([p for p, _ in ctrl.poses])
    hd = np.array([h for _, h in ctrl.poses])
    assert len(pos) == len(r)
    obs = feat.render_sensor(scene, pos, hd)
    np.testing.assert_allclose(r.features, feat.observation_features(obs), rtol=1e-5, atol=1e-6)
    rooms, current = feat.labels(scene, pos, hd)
    np.testing.assert_array_equal(r.view_rooms, rooms)
    np.testing.assert_array_equal(r.current_room, current)


def test_dagger_labels_learner_states_with_the_expert(world) -> None:
    _, scenes, train_eps, _, feat, records = world
    samples = RT.make_samples(records, scenes)
    il = RT.ILConfig(model=RoomNavModelConfig(modules=("cs_nxt",), feature_dim=feat.dim, hidden=16, visual_dim=16, room_embed=8), epochs=1, batch_size=4)
    model, _ = RT.train_il(samples, il)
    # beta = 0: the learner alone acts, the labels are still the expert's actions in its states.
    ctrl = RT.MixtureController(model, 3, beta=0.0, seed=1)
    recs = RT.rollout(train_eps[:3], scenes, feat, ctrl, task_config=TASK, num_slots=3)
    learner = RT.rollout(train_eps[:3], scenes, feat, RT.NavigatorController(model, 3), task_config=TASK, num_slots=3)
    for r, g in zip(recs, learner):
        np.testing.assert_array_equal(r.actions, g.actions)  # same states and actions as the greedy learner
        assert r.labels is not None and len(r.labels) == len(r)
    assert any(not np.array_equal(r.labels, r.actions) for r in recs)
    ds = RT.dagger_samples(recs, scenes)
    assert all(np.all(s.labels.next_room == IGNORE) and np.all(s.labels.sequence == IGNORE) for s in ds)
    # beta = 1: the expert acts, so the rollouts succeed.
    expert = RT.rollout(train_eps[:3], scenes, feat, RT.MixtureController(model, 3, beta=1.0), task_config=TASK, num_slots=3)
    assert all(r.result["metrics"]["success"] == 1.0 and np.array_equal(r.labels, r.actions) for r in expert)

    seen: list[RT.DAggerLog] = []
    model, logs = RT.train_dagger(model, feat, samples, train_eps, scenes, RT.DAggerConfig(iterations=2, episodes_per_iteration=3, epochs_per_iteration=1),
                                  il=il, task_config=TASK, num_slots=3, progress=seen.append)  # fmt: skip
    assert [x.iteration for x in logs] == [1, 2] and [x.beta for x in logs] == [0.5, 0.25]
    assert [x.aggregate_episodes for x in logs] == [len(samples) + 3, len(samples) + 6] and seen == logs
    assert all(0.0 <= x.label_turn_fraction <= 1.0 and x.steps > 0 for x in logs)


def test_forward_class_weight_changes_the_action_loss(world) -> None:
    _, scenes, _, _, feat, records = world
    batch = RT.collate(RT.make_samples(records, scenes))
    model = RoomNavNavigator(RoomNavModelConfig(feature_dim=feat.dim, hidden=8, visual_dim=8, room_embed=4))
    a = RT.roomnav_losses(model, batch, RT.LossWeights())["action"]
    b = RT.roomnav_losses(model, batch, RT.LossWeights(forward_weight=3.0))["action"]
    assert not torch.isclose(a, b)


def _explicit_rollout(episodes, scenes, feat, ctrl, num_slots, task):
    """What RT.rollout must collect, by a plain loop over the batch (no run_episodes)."""
    batch = RoomNavBatch(scenes, num_slots, config=RT.sensor_task_config(task, feat))
    queue, bufs, out = list(episodes)[::-1], {}, {}

    def start(slots):
        started = []
        for s in slots:
            if queue:
                ep = queue.pop()
                batch.load(s, ep)
                bufs[s] = {"ep": ep, "f": [], "vr": [], "cr": [], "a": [], "y": []}
                started.append(int(s))
        if started:
            ctrl.reset(started)

    start(range(num_slots))
    while not batch.done.all():
        live = np.flatnonzero(~batch.done)
        raw = batch.observe()
        obs = RT.panorama_features(feat, raw, live)
        proposed = np.asarray(ctrl.act(obs, batch if ctrl.privileged else None, live), dtype=np.int64)
        taken = ctrl.choose(raw, proposed, batch) if hasattr(ctrl, "choose") else proposed
        if hasattr(ctrl, "record_taken"):
            ctrl.record_taken(taken)
        pos, hd, _ = batch.poses()
        for s in live:
            scene = batch.scenes[batch.scene_of[s]]
            rooms, cur = feat.labels(scene, pos[s : s + 1], hd[s : s + 1])
            b = bufs[s]
            b["f"].append(obs.features[s])
            b["vr"].append(rooms[0])
            b["cr"].append(int(cur[0]))
            b["a"].append(int(taken[s]))
            b["y"].append(int(ctrl.labels[s]))
        _, ended, _ = batch.step(taken)
        for s in np.flatnonzero(ended):
            out[bufs[s]["ep"].episode_id] = (bufs[s], batch.result(int(s)))
        start(np.flatnonzero(ended))
    return [out[e.episode_id] for e in episodes]


@pytest.mark.parametrize("kind", ["mixture", "noisy_expert"])
def test_rollout_is_the_episode_loop_and_collects_what_a_plain_loop_does(world, monkeypatch, kind) -> None:
    _, scenes, train_eps, _, feat, _ = world
    task = RoomNavConfig(max_steps=25)
    model = RoomNavNavigator(RoomNavModelConfig(modules=("cs_nxt",), feature_dim=feat.dim, hidden=8, visual_dim=8, room_embed=4))

    def make():  # DAgger's expert/learner mix, or DART noise on the expert (both pick the executed action in choose)
        return RT.MixtureController(model, 2, beta=0.5, seed=9) if kind == "mixture" else RT.ExpertController(noise=0.4, seed=3)

    calls = []
    real = RT.run_episodes

    def counting(*a, **k):
        calls.append(k)
        yield from real(*a, **k)

    monkeypatch.setattr(RT, "run_episodes", counting)
    eps = train_eps[:3]  # 3 episodes in 2 slots: a slot is refilled
    records = RT.rollout(eps, scenes, feat, make(), task_config=task, num_slots=2)
    assert len(calls) == 1 and calls[0]["choose"] is not None and calls[0]["on_step"] is not None
    want = _explicit_rollout(eps, scenes, feat, make(), 2, task)
    assert [r.episode.episode_id for r in records] == [e.episode_id for e in eps]
    for r, (b, result) in zip(records, want):
        np.testing.assert_array_equal(r.features, np.stack(b["f"]))
        np.testing.assert_array_equal(r.view_rooms, np.stack(b["vr"]))
        np.testing.assert_array_equal(r.current_room, b["cr"])
        np.testing.assert_array_equal(r.actions, b["a"])
        np.testing.assert_array_equal(r.labels, b["y"])
        assert r.result["actions"] == result["actions"] and r.result["metrics"] == result["metrics"]
    assert any(not np.array_equal(r.labels, r.actions) for r in records)  # the executed actions are not all the expert's


def test_trainer_configs_share_one_naming_scheme_and_document_every_field() -> None:
    import ast
    import inspect

    from lingonav.bench import roomnav as bench
    from lingonav.training import bc

    for cls in (RT.ILConfig, RT.PPOConfig, RT.SILConfig, RT.DAggerConfig, RT.LossWeights, bench.BenchSize, bc.BCConfig, bc.DAggerConfig):
        body = ast.parse(inspect.getsource(cls)).body[0].body
        fields = [(n.target.id, body[i + 1] if i + 1 < len(body) else None) for i, n in enumerate(body) if isinstance(n, ast.AnnAssign)]
        assert [f for f, _ in fields] == list(cls.__dataclass_fields__), cls
        for name, nxt in fields:
            assert isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str), f"{cls.__name__}.{name} has no docstring"
        assert not {"lr", "updates", "steps"} & set(cls.__dataclass_fields__), cls  # learning_rate, total_steps, rounds
    assert RT.PPOConfig(total_steps=2 * 3 * 8, num_envs=3, rollout_steps=8).num_updates() == 2
    assert RT.PPOConfig(total_steps=10, num_envs=3, rollout_steps=8).num_updates() == 1  # at least one update
