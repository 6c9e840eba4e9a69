"""Self-describing checkpoints of the street, RoomNav and NAV-NF agents (issue 22, item 4): each
kind trained tiny, saved, reloaded with ``load_agent`` and run on the same episodes as the
in-memory agent (the same actions); the street one through ``lingonav evaluate``; and the
TensorBoard logs of those trainers."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from lingonav.agents.checkpoint import (
    load_agent,
    read_checkpoint,
    reuse_checkpoint,
    settings_differences,
    task_config_from,
)
from lingonav.errors import FormatError, OptionError
from lingonav.tasks.loop import Step, run_episodes


def _actions_by_episode(batch_factory, agent, episodes) -> dict[str, list[int]]:
    """Per episode, the actions ``agent`` proposed at every step (run through the one loop)."""
    batch = batch_factory()
    live_eps: dict[int, str] = {}
    out: dict[str, list[int]] = {e.episode_id: [] for e in episodes}

    def on_step(step: Step) -> None:
        for s in np.flatnonzero(step.live):
            out[live_eps[int(s)]].append(int(step.proposed[s]))

    class Tracking:
        """The agent, noting which episode each slot plays."""

        name = getattr(agent, "name", "agent")
        privileged = ()

        def reset(self, mask, episode_ids):
            for s in np.flatnonzero(mask):
                live_eps[int(s)] = str(episode_ids[s])
            agent.reset(mask, episode_ids)

        def act(self, observations):
            return agent.act(observations)

        def record_taken(self, actions):
            if hasattr(agent, "record_taken"):
                agent.record_taken(actions)

    results = {ep.episode_id: r for _, ep, r in run_episodes(batch, Tracking(), episodes, on_step=on_step)}
    assert set(results) == set(out) and all(out.values())
    return out


# --- street ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def street(tmp_path_factory):
    from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
    from lingonav.tasks.street import FeatureTable
    from lingonav.training.street_trainer import StreetTrainConfig, train_street_agent

    data = tmp_path_factory.mktemp("city")
    generate_dataset(DatasetSpec.city(regions=5, episodes=6, seed=1, region_size=400.0), data)
    ds = Dataset(data)
    train = ds.episodes("street", "train")
    regions = list(ds.scenes_for(train).values())
    cfg = StreetTrainConfig(epochs=2, batch_size=4, word_dim=16, hidden=16, seed=3, select_on_dev=False)
    trained = train_street_agent(regions, train, FeatureTable(regions), cfg)
    return {"data": data, "ds": ds, "trained": trained, "cfg": cfg}


def test_street_checkpoint_round_trip_same_actions(street, tmp_path) -> None:
    from lingonav.tasks.street import StreetConfig, StreetTaskBatch, ViewConfig

    trained = street["trained"]
    path = trained.save(tmp_path / "s2s.pt", meta={"note": "tiny"})
    ck = read_checkpoint(path)
    assert ck["kind"] == "street_seq2seq" and ck["task"] == "street" and ck["visual"] == {}
    assert ck["config"]["vocab"] == trained.vocab.words and len(ck["config"]["vocab"]) == trained.model.config.vocab_size
    assert ck["task_config"]["views"] == {**ViewConfig().__dict__} and list(ck["task_config"]["parts"]) == list(street["cfg"].parts)
    assert ck["meta"]["note"] == "tiny" and ck["meta"]["log"] == trained.log
    assert task_config_from("street", ck["task_config"]) == trained.task_config() == StreetConfig()
    loaded = load_agent(path)
    assert loaded.agent.name == "seq2seq" and loaded.task_config == ck["task_config"]
    assert loaded.agent.required_task_config == ck["task_config"]
    ds = street["ds"]
    eps = ds.episodes("street", "test")
    scenes = ds.scenes_for(eps)
    make = lambda: StreetTaskBatch(dict(scenes), 3)
    same = _actions_by_episode(make, trained.policy(), eps)
    assert _actions_by_episode(make, loaded.agent, eps) == same
    # A model whose weights differ acts differently on the same observations: the comparison can fail.
    other = load_agent(path).agent
    with torch.no_grad():
        other.model.bilinear.weight.mul_(-1.0)
    assert _actions_by_episode(make, other, eps) != same


def test_street_checkpoint_through_lingonav_evaluate(street, tmp_path) -> None:
    from lingonav.cli import main
    from lingonav.training.street_trainer import evaluate_street_agent

    path = street["trained"].save(tmp_path / "agent.pt")
    out = tmp_path / "run"
    assert main(["evaluate", "--data", str(street["data"]), "--task", "street", "--agent", str(path), "--split", "test",
                 "--out", str(out), "--batch-size", "4"]) == 0  # fmt: skip
    meta = json.loads((out / "metrics.json").read_text())["meta"]
    assert meta["agent"] == str(path) and meta["privileged"] is False
    with open(out / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    ds = street["ds"]
    eps = ds.episodes("street", "test")
    expected = evaluate_street_agent(street["trained"].policy(), ds.scenes_for(eps), eps, batch_size=4)
    assert [r["episode_id"] for r in rows] == [e.episode_id for e in eps]
    for row, m in zip(rows, expected):
        for k in ("success", "spd", "ndtw", "steps", "error_distance"):
            assert float(row[k]) == pytest.approx(m[k])


def test_street_checkpoint_refuses_other_view_features(street, tmp_path) -> None:
    from lingonav.tasks.street import StreetConfig, StreetTaskBatch, ViewConfig

    loaded = load_agent(street["trained"].save(tmp_path / "a.pt"))
    ds = street["ds"]
    eps = ds.episodes("street", "test")[:1]
    batch = StreetTaskBatch(dict(ds.scenes_for(eps)), 1, config=StreetConfig(views=ViewConfig(ocr_dim=32)))
    with pytest.raises(ValueError, match="features per view"):
        list(run_episodes(batch, loaded.agent, eps))


def test_street_tensorboard_has_every_logged_number(street, tmp_path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from lingonav.tasks.street import FeatureTable
    from lingonav.training.street_trainer import StreetTrainConfig, train_street_agent
    from lingonav.training.tensorboard import TensorBoardLog

    ds = street["ds"]
    train = ds.episodes("street", "train")
    dev = ds.episodes("street", "val_unseen")
    regions = {**ds.scenes_for(train), **ds.scenes_for(dev)}
    cfg = StreetTrainConfig(epochs=2, batch_size=4, word_dim=8, hidden=8)
    with TensorBoardLog(tmp_path / "tb", prefix="street", step_field="epoch") as tb:
        res = train_street_agent(list(regions.values()), train, FeatureTable(list(regions.values())), cfg, dev_episodes=dev, log_fn=tb)
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert tags == {f"street/{k}" for k in res.log[0] if k != "epoch"}
    assert {"street/loss", "street/action_accuracy", "street/dev_success", "street/dev_action_accuracy"} <= tags
    loss = acc.Scalars("street/loss")
    assert [e.step for e in loss] == [1, 2]
    np.testing.assert_allclose([e.value for e in loss], [r["loss"] for r in res.log], rtol=1e-6)


# --- RoomNav --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def roomnav():
    from lingonav.agents.roomnav_models import RoomNavModelConfig
    from lingonav.agents.visual_encoder import (
        PanoramaFeaturizer,
        PretrainConfig,
        VisualEncoderConfig,
        pretrain_visual_encoder,
    )
    from lingonav.tasks.roomnav import RoomNavConfig, sample_roomnav_episodes
    from lingonav.training import roomnav_trainer as RT
    from lingonav.world.house import generate_house

    houses = [generate_house(s, rooms=(4, 5)) for s in (5, 6)]
    task = RoomNavConfig(max_steps=25, turn_angle_deg=30.0)
    scenes = {h.id: h for h in houses}
    eps = [e for h in houses for e in sample_roomnav_episodes(h, 3, seed=1, config=task)]
    enc_cfg = VisualEncoderConfig(channels=(8, 8), feature_dim=16)
    pre = pretrain_visual_encoder(houses, PretrainConfig(encoder=enc_cfg, views_per_scene=12, epochs=1))
    featurizer = PanoramaFeaturizer(pre.encoder, enc_cfg, depth_bins=4)
    records = RT.rollout(eps, scenes, featurizer, RT.ExpertController(), task_config=task, num_slots=6)
    samples = RT.make_samples(records, scenes)
    mcfg = RoomNavModelConfig(modules=("cs_nxt", "su_pn"), feature_dim=featurizer.dim, hidden=16, visual_dim=16)
    model, log = RT.train_il(samples, RT.ILConfig(model=mcfg, epochs=2, batch_size=4))
    return {"model": model, "featurizer": featurizer, "task": task, "scenes": scenes, "eps": eps, "samples": samples, "log": log}


def test_roomnav_checkpoint_round_trip_same_actions(roomnav, tmp_path) -> None:
    from lingonav.tasks.roomnav import RoomNavBatch
    from lingonav.training import roomnav_trainer as RT

    path = RT.save_roomnav_checkpoint(tmp_path / "rn.pt", roomnav["model"], roomnav["featurizer"], task_config=roomnav["task"],
                                      name="CS_Nxt+SU_PN")  # fmt: skip
    ck = read_checkpoint(path)
    assert ck["kind"] == "roomnav" and ck["task"] == "roomnav"
    assert tuple(ck["config"]["model"]["modules"]) == ("cs_nxt", "su_pn") and ck["config"]["depth_bins"] == 4
    assert ck["config"]["encoder"]["channels"] == (8, 8) and ck["task_config"]["panorama"]["depth"] is True
    cfg = RT.roomnav_task_config(ck)
    assert cfg == RT.sensor_task_config(roomnav["task"], roomnav["featurizer"])  # turn angle, step limit, camera
    loaded = load_agent(path)
    assert loaded.agent.name == "CS_Nxt+SU_PN" and loaded.agent.model.config == roomnav["model"].config
    make = lambda: RoomNavBatch(roomnav["scenes"], 4, config=cfg)
    same = _actions_by_episode(make, RT.RoomNavAgent(roomnav["model"], roomnav["featurizer"]), roomnav["eps"])
    assert _actions_by_episode(make, loaded.agent, roomnav["eps"]) == same
    # Another encoder gives other features, so other actions: the encoder's weights are in the file.
    other = load_agent(path).agent
    with torch.no_grad():
        for p in other.featurizer.encoder.module.fc.parameters():
            p.normal_()
    assert _actions_by_episode(make, other, roomnav["eps"]) != same


def test_roomnav_checkpoint_needs_its_panorama_sensor(roomnav, tmp_path) -> None:
    """Run on a RoomNav batch built without the checkpoint's task settings (no panorama sensor),
    the loaded agent stops with the setting it needs."""
    from lingonav.tasks.roomnav import RoomNavBatch
    from lingonav.training import roomnav_trainer as RT

    loaded = load_agent(RT.save_roomnav_checkpoint(tmp_path / "rn.pt", roomnav["model"], roomnav["featurizer"], task_config=roomnav["task"]))
    batch = RoomNavBatch(roomnav["scenes"], 1, config=roomnav["task"])
    with pytest.raises(OptionError, match="panorama"):
        list(run_episodes(batch, loaded.agent, roomnav["eps"][:1]))


def test_roomnav_tensorboard_il_and_ppo(roomnav, tmp_path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from lingonav.training import roomnav_trainer as RT
    from lingonav.training.tensorboard import TensorBoardLog

    mcfg = roomnav["model"].config
    with TensorBoardLog(tmp_path / "tb", prefix="il", step_field="epoch") as tb:
        model, ilog = RT.train_il(roomnav["samples"], RT.ILConfig(model=mcfg, epochs=2, batch_size=4), log=tb)
    with TensorBoardLog(tmp_path / "tb", prefix="ppo") as tb:
        plog = RT.train_ppo(model, roomnav["featurizer"], roomnav["eps"], roomnav["scenes"],
                            RT.PPOConfig(total_steps=2 * 2 * 8, num_envs=2, rollout_steps=8, minibatches=1), task_config=roomnav["task"],
                            progress=tb)  # fmt: skip
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    # Every number of the rows, except modules the model lacks (NaN: cs_rs, su_rd, su_cr) and the step counters.
    assert {f"il/{k}" for k in ("total", "action", "cs_nxt", "su_pn", "action_accuracy", "seconds")} <= tags
    assert not {"il/epoch", "il/cs_rs", "il/su_rd", "ppo/env_steps", "ppo/update"} & tags
    assert {f"ppo/{k}" for k in ("episodes", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "seconds")} <= tags
    assert [e.step for e in acc.Scalars("il/action")] == [0, 1]
    np.testing.assert_allclose([e.value for e in acc.Scalars("il/action")], [r.action for r in ilog], rtol=1e-6)
    assert [e.step for e in acc.Scalars("ppo/value_loss")] == [r.env_steps for r in plog]


# --- NAV-NF ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def navnf():
    from lingonav.datasets.navnf import NavNFDatasetSpec, generate_navnf
    from lingonav.tasks.navnf_sensors import (
        NavNFSensorConfig,
        RoomRecognizer,
        RoomRecognizerConfig,
    )
    from lingonav.training.navnf_trainer import (
        NavNFTrainConfig,
        collect_demonstrations,
        train_scorer,
    )

    splits, scenes, _ = generate_navnf(NavNFDatasetSpec(houses=3, pairs_per_house=3, val_seen_pairs=1, seed=3))
    train_scenes = [scenes[s] for s in sorted({e.scene_id for e in splits["train"]})]
    sensors = NavNFSensorConfig(recognizer=RoomRecognizer.train(train_scenes, RoomRecognizerConfig(epochs=5)))
    demos = collect_demonstrations(splits["train"], scenes, stage="full", sensors=sensors)
    model, log = train_scorer(demos, NavNFTrainConfig(epochs=2, batch_size=32))
    return {"splits": splits, "scenes": scenes, "sensors": sensors, "demos": demos, "model": model, "log": log}


@pytest.mark.parametrize("agent", ["supervised", "roam"])
def test_navnf_checkpoint_round_trip_same_actions(navnf, agent, tmp_path) -> None:
    """``lingonav evaluate`` does not run NAV-NF yet (its registration is being added): the
    checkpoint runs through load_agent and the one episode loop."""
    from lingonav.agents.navnf_agents import ROAMAgent, SupervisedNavNFAgent
    from lingonav.tasks.navnf import NavNFTaskBatch
    from lingonav.training.navnf_trainer import save_scorer_checkpoint

    settings = {"use_free": False} if agent == "roam" else {"max_steps": 30}
    path = save_scorer_checkpoint(tmp_path / f"{agent}.pt", navnf["model"], agent, agent_settings=settings,
                                  sensors=navnf["sensors"], log=navnf["log"])  # fmt: skip
    ck = read_checkpoint(path)
    assert ck["kind"] == f"navnf_{agent}" and ck["task"] == "navnf" and ck["config"]["agent"] == settings
    assert ck["task_config"] == {}  # the task's own config is the default; the sensors it was trained on are named in meta
    sensors = ck["meta"]["sensors"]
    assert sensors["recognizer"]["trained_on"] == list(navnf["sensors"].recognizer.trained_on)
    assert sensors["detector"]["seed"] == navnf["sensors"].detector.seed
    assert [r["epoch"] for r in ck["meta"]["log"]] == [1, 2]
    loaded = load_agent(path, seed=2)
    if agent == "roam":
        assert isinstance(loaded.agent, ROAMAgent) and loaded.agent.name == "roam" and loaded.agent.explorer.use_free is False
        fresh = ROAMAgent(navnf["model"], seed=2, use_free=False)
    else:
        assert isinstance(loaded.agent, SupervisedNavNFAgent) and loaded.agent.max_steps == 30
        fresh = SupervisedNavNFAgent(navnf["model"], seed=2, max_steps=30)
    eps = navnf["splits"]["val_unseen"]
    make = lambda: NavNFTaskBatch(navnf["scenes"], 4, sensors=navnf["sensors"])
    assert _actions_by_episode(make, loaded.agent, eps) == _actions_by_episode(make, fresh, eps)


@pytest.mark.slow  # ~10 s: a NAV-NF dataset, the task's default room recogniser, one epoch
def test_navnf_checkpoint_through_lingonav_evaluate(tmp_path) -> None:
    """``lingonav evaluate --task navnf`` builds the task's default sensors (the default room
    recogniser): a checkpoint trained on those runs there as the in-memory agent does."""
    from lingonav.agents.navnf_agents import SupervisedNavNFAgent
    from lingonav.cli import main
    from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
    from lingonav.training.navnf_trainer import (
        NavNFTrainConfig,
        collect_demonstrations,
        rollout,
        save_scorer_checkpoint,
        train_scorer,
    )

    data = tmp_path / "data"
    generate_dataset(DatasetSpec(tasks=("navnf",), houses=4, episodes=3, seed=0, rooms=(4, 5)), data)
    ds = Dataset(data)
    train = ds.episodes("navnf", "train")
    model, log = train_scorer(collect_demonstrations(train, ds.scenes_for(train), stage="full"), NavNFTrainConfig(epochs=1))
    path = save_scorer_checkpoint(tmp_path / "sup.pt", model, "supervised", log=log)
    out = tmp_path / "run"
    assert main(["evaluate", "--data", str(data), "--task", "navnf", "--agent", str(path), "--split", "val_unseen",
                 "--out", str(out)]) == 0  # fmt: skip
    got = {r["episode_id"]: r for r in map(json.loads, (out / "trajectories.jsonl").read_text().splitlines())}
    eps = ds.episodes("navnf", "val_unseen")
    expected = rollout(SupervisedNavNFAgent(model, seed=0), eps, ds.scenes_for(eps))
    assert set(got) == {e.episode_id for e in eps}
    for e, rec in zip(eps, expected):
        assert got[e.episode_id]["trajectory"] == rec["trajectory"]
        assert got[e.episode_id]["metrics"]["steps"] == rec["metrics"]["steps"]


def test_navnf_tensorboard_has_every_logged_number(navnf, tmp_path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from lingonav.training.navnf_trainer import NavNFTrainConfig, train_scorer
    from lingonav.training.tensorboard import TensorBoardLog

    with TensorBoardLog(tmp_path / "tb", prefix="navnf", step_field="epoch") as tb:
        _, rows = train_scorer(navnf["demos"], NavNFTrainConfig(epochs=2, batch_size=64), validate=lambda m: 0.25, log=tb)
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    assert set(acc.Tags()["scalars"]) == {"navnf/train_loss", "navnf/train_accuracy", "navnf/val_metric", "navnf/seconds"}
    assert [e.step for e in acc.Scalars("navnf/train_loss")] == [1, 2]
    np.testing.assert_allclose([e.value for e in acc.Scalars("navnf/train_accuracy")], [r.train_accuracy for r in rows], rtol=1e-6)


# --- settings for reuse ---------------------------------------------------------------------
def test_reuse_checkpoint_compares_settings(street, tmp_path) -> None:
    assert reuse_checkpoint(tmp_path / "missing.pt", {"a": 1}) is None
    path = street["trained"].save(tmp_path / "s.pt", meta={"settings": {"epochs": 2, "data": {"routes": 5, "style": "google"}}})
    assert reuse_checkpoint(path, {"epochs": 2, "data": {"routes": 5, "style": "google"}})["kind"] == "street_seq2seq"
    with pytest.raises(OptionError, match=r"data\.routes: checkpoint 5, this run 6; epochs: checkpoint 2, this run 3") as e:
        reuse_checkpoint(path, {"epochs": 3, "data": {"routes": 6, "style": "google"}})
    assert e.value.option == "--reuse-checkpoints" and str(path) in str(e.value)
    assert settings_differences({"parts": ("a", "b")}, {"parts": ["a", "b"]}) == []  # tuples and lists alike
    assert settings_differences({"a": 1}, {"b": 1}) == ["a: checkpoint 1, this run '(absent)'", "b: checkpoint '(absent)', this run 1"]
    bare = street["trained"].save(tmp_path / "bare.pt")
    with pytest.raises(FormatError, match="meta.settings"):
        reuse_checkpoint(bare, {"epochs": 2})


# --- the benches reuse their checkpoints ----------------------------------------------------
def _street_args(tmp_path: Path, out: str, *extra: str):
    import argparse

    from lingonav.bench import street as bench

    parser = argparse.ArgumentParser()
    bench.configure(parser)
    return parser.parse_args([
        "--cities", "1", "--region-size", "400", "--train-routes", "2", "--dev-routes", "1", "--test-routes", "2",
        "--epochs", "1", "--no-cross-city", "--size", "tiny", "--out", str(tmp_path / out), *extra,
    ])  # fmt: skip


@pytest.mark.slow  # ~25 s: the tiny street bench twice
def test_bench_street_saves_and_reuses_checkpoints(tmp_path) -> None:
    args = _street_args(tmp_path, "first", "--tensorboard", str(tmp_path / "tb"))
    assert args.func(args) == 0
    first = json.loads((tmp_path / "first" / "street.json").read_text())
    names = ["gridport_orientation+route+goal.pt", "gridport_blind.pt"]
    assert first["checkpoints"]["trained"] == names and first["checkpoints"]["reused"] == []
    for n in names:  # every trained agent is a checkpoint that load_agent runs, with what it was trained with
        ck = read_checkpoint(tmp_path / "first" / "checkpoints" / "street" / n)
        assert ck["meta"]["settings"]["train"]["epochs"] == 1 and ck["meta"]["log"] == first["training_logs"]["gridport"][
            "seq2seq" if "blind" not in n else "seq2seq_blind"]
        assert (tmp_path / "tb" / n[:-3]).is_dir()
    again = _street_args(tmp_path, "second", "--reuse-checkpoints", str(tmp_path / "first"))
    assert again.func(again) == 0
    second = json.loads((tmp_path / "second" / "street.json").read_text())
    assert second["checkpoints"]["reused"] == names and second["checkpoints"]["trained"] == []
    for key in ("results", "baselines", "findings", "ablation", "training_logs", "beyond_seed"):
        assert second[key] == first[key], key  # the reused agents are the trained ones
    assert (tmp_path / "second" / "checkpoints" / "street" / names[0]).is_file()
    other = _street_args(tmp_path, "third", "--epochs", "2", "--reuse-checkpoints", str(tmp_path / "first" / "checkpoints"))
    with pytest.raises(OptionError, match=r"train\.epochs: checkpoint 1, this run 2"):
        other.func(other)


@pytest.mark.slow  # ~30 s: the tiny RoomNav bench (baseline and SU_PN+SU_RD) twice, the second run training nothing
def test_bench_roomnav_saves_and_reuses_checkpoints(tmp_path) -> None:
    pytest.importorskip("tensorboard")
    from lingonav.bench.roomnav import SIZES, run_bench
    from lingonav.training.roomnav_trainer import roomnav_task_config

    kw = {"presets": ("paper",), "only": ("baseline", "SU_PN+SU_RD"), "log": lambda s: None, "size_name": "tiny"}
    first = run_bench(SIZES["tiny"], tmp_path / "first", tensorboard=tmp_path / "tb", **kw)
    ck = first["checkpoints"]["paper"]
    stages = ["encoder.pt", "baseline_seed0_il.pt", "baseline_seed0_ppo.pt", "SU_PN+SU_RD_seed0_il.pt", "SU_PN+SU_RD_seed0_ppo.pt",
              "SU_PN+SU_RD_seed0_sil.pt"]  # fmt: skip
    assert ck["trained"] == stages and ck["reused"] == []
    folder = tmp_path / "first" / "checkpoints" / "roomnav" / "paper"
    sil = read_checkpoint(folder / "SU_PN+SU_RD_seed0_sil.pt")
    assert sil["kind"] == "roomnav" and tuple(sil["config"]["model"]["modules"]) == ("su_rd", "su_pn")
    assert roomnav_task_config(sil).turn_angle_deg == 10.0 and roomnav_task_config(sil).panorama is not None
    assert load_agent(folder / "baseline_seed0_ppo.pt").agent.name == "baseline"
    assert {p.name for p in (tmp_path / "tb" / "paper").iterdir()} == {"encoder", "baseline_seed0", "SU_PN+SU_RD_seed0"}

    second = run_bench(SIZES["tiny"], tmp_path / "second", reuse_checkpoints=tmp_path / "first", **kw)
    assert second["checkpoints"]["paper"]["reused"] == stages and second["checkpoints"]["paper"]["trained"] == []
    for key in ("summaries", "findings", "ppo_curves", "il_logs", "sil_logs", "encoder", "embeddings"):
        a, b = (json.dumps(r["results"]["paper"][key], sort_keys=True, default=float) for r in (first, second))
        assert a == b, key  # compared as JSON text: NaN (a module the model lacks) equals NaN
    with pytest.raises(OptionError, match=r"il\.epochs: checkpoint 1, this run 2"):
        from dataclasses import replace

        run_bench(replace(SIZES["tiny"], il_epochs=2), tmp_path / "third", reuse_checkpoints=tmp_path / "first" / "checkpoints", **kw)


def test_roomnav_checkpoint_runs_through_the_runner(roomnav, tmp_path) -> None:
    """The runner builds the batch with the checkpoint's task settings (its panorama camera), so
    a RoomNav checkpoint runs through `lingonav evaluate`'s path and acts as in memory."""
    from lingonav.evaluation.runner import evaluate
    from lingonav.training import roomnav_trainer as RT

    loaded = load_agent(RT.save_roomnav_checkpoint(tmp_path / "rn.pt", roomnav["model"], roomnav["featurizer"],
                                                   task_config=roomnav["task"]))  # fmt: skip
    res = evaluate(loaded.agent, "roomnav", roomnav["eps"], roomnav["scenes"], batch_size=2)
    assert len(res.results) == len(roomnav["eps"])
    again = evaluate(load_agent(tmp_path / "rn.pt").agent, "roomnav", roomnav["eps"], roomnav["scenes"], batch_size=2)
    assert [r["actions"] for r in again.results] == [r["actions"] for r in res.results]
