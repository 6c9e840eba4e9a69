"""NAV-NF through ``lingonav dataset generate`` and ``lingonav evaluate`` and the resumable runner, like
every task: a tiny NAV-NF dataset, the NAV-NF agents by name, NAV-NF's metrics in metrics.json /
episodes.csv, resumption, determinism, one format for generated and pipeline-written directories,
and privileged agents flagged."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from counting_agent import CountingAgent

from lingonav.agents.baselines import agent_names, make_agent
from lingonav.cli import main
from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
from lingonav.datasets.navnf import (
    NavNFDatasetSpec,
    dataset_manifest,
    generate_navnf,
    read_navnf_dataset,
    write_navnf_dataset,
)
from lingonav.errors import FormatError, OptionError
from lingonav.evaluation.evaluate_cli import run_evaluation
from lingonav.evaluation.runner import dataset_agent, evaluate
from lingonav.metrics.navnf import navnf_metrics
from lingonav.tasks.navnf import NavNFEpisode

NAVNF_METRICS = {"reach_sr", "found_sr", "reach_found_sr", "reach_spl", "reach_found_spl", "found_f1", "coverage",
                 "reach_length", "explore_length"}  # fmt: skip
ARGS = ["--houses", "5", "--episodes", "4", "--rooms", "4-6", "--seed", "1"]


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("navnf")
    generate_dataset(DatasetSpec(tasks=("navnf",), houses=5, episodes=4, seed=1, rooms=(4, 6)), out)  # 3 train houses
    return out


def _log(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_dataset_generate_writes_navnf_pairs_split_by_house(data, tmp_path) -> None:
    out = tmp_path / "cli"
    assert main(["dataset", "generate", "--task", "navnf", *ARGS, "--out", str(out), "--backend", "inprocess"]) == 0
    for split in ("train", "val_seen", "val_unseen", "test"):  # the CLI and the API give the same bytes
        assert (out / "navnf" / f"{split}.jsonl.gz").read_bytes() == (data / "navnf" / f"{split}.jsonl.gz").read_bytes()
    m = json.loads((data / "dataset.json").read_text())
    assert m["tasks"] == ["navnf"] and m["sampling"]["navnf"]["rewriter"] == "offline"
    sc = m["scenes"]
    assert len(sc["train"]) == 3 and sc["val_seen"] == sc["train"]
    assert not set(sc["train"]) & set(sc["val_unseen"]) and not set(sc["train"]) & set(sc["test"])
    assert not set(sc["val_unseen"]) & set(sc["test"])
    ds = Dataset(data)
    for split in ds.splits:
        eps = ds.episodes("navnf", split)
        assert eps and all(isinstance(e, NavNFEpisode) and e.split == split for e in eps)
        assert m["episodes"]["navnf"][split] == len(eps)
        pairs: dict[str, list[bool]] = {}
        for e in eps:
            pairs.setdefault(e.pair_id, []).append(e.feasible)
        assert all(sorted(f) == [False, True] for f in pairs.values())  # whole feasible/infeasible pairs
        if split == "val_seen":
            assert all(e.episode_id.endswith("_vs") and e.pair_id.endswith("_vs") for e in eps)
    assert m["instructions"]["navnf"]["instructions"] == sum(m["episodes"]["navnf"].values())
    assert main(["data", "check", str(data)]) == 0


def test_navnf_agents_apply_to_navnf_alone(tmp_path, capsys) -> None:
    names = agent_names("navnf")
    assert {"random", "expert", "always_not_found", "llm_only", "roam", "roam_oracle"} <= set(names)
    assert "always_not_found" not in agent_names("objectnav") and "roam" not in agent_names("street")
    assert type(make_agent("random", task="navnf")).__name__ == "RandomNavNFAgent"  # NAV-NF's own random baseline
    assert type(make_agent("random", task="vln")).__name__ == "RandomAgent"
    with pytest.raises(OptionError, match="which pointnav does not observe") as e:
        make_agent("always_not_found", task="pointnav")
    assert "random, forward, expert" in str(e.value)
    with pytest.raises(OptionError, match="train split"):
        make_agent("roam", task="navnf")  # nothing to train its navigator on


def test_two_navnf_agents_through_the_cli(data, tmp_path) -> None:
    eps = Dataset(data).episodes("navnf", "val_unseen")
    share_infeasible = np.mean([not e.feasible for e in eps])
    summaries = {}
    for agent in ("always_not_found", "roam"):
        out = tmp_path / agent
        assert main(["evaluate", "--data", str(data), "--task", "navnf", "--agent", agent, "--out", str(out),
                     "--batch-size", "3"]) == 0  # fmt: skip
        m = json.loads((out / "metrics.json").read_text())
        assert (m["meta"]["task"], m["meta"]["agent"], m["meta"]["split"]) == ("navnf", agent, "val_unseen")
        assert m["meta"]["episodes"] == len(eps) and m["meta"]["privileged"] is False
        assert NAVNF_METRICS <= set(m["summary"]) and all(s["n"] == len(eps) for s in m["summary"].values())
        assert m["summary"]["found_sr"]["over"] == "infeasible" and m["summary"]["reach_sr"]["over"] == "all"
        log = _log(out / "trajectories.jsonl")
        rows = _rows(out / "episodes.csv")
        assert [r["episode_id"] for r in rows] == [e.episode_id for e in eps]
        by_id = {r["episode_id"]: r for r in log}
        for row in rows:
            rec = by_id[row["episode_id"]]
            for k in ("reach_success", "success", "correct", "p_reach", "p_explore"):
                assert float(row[k]) == pytest.approx(float(rec["metrics"][k]))
            assert float(row["success"]) == float(rec["terms"]["reached"] and rec["terms"]["correct"])  # R&F success
        want = navnf_metrics([by_id[e.episode_id]["terms"] for e in eps])  # the dataset-level metrics from the log
        for k in NAVNF_METRICS:
            assert m["summary"][k]["mean"] == pytest.approx(want[k]), k
        summaries[agent] = m
    nf = summaries["always_not_found"]["summary"]
    assert nf["found_sr"]["mean"] == 1.0 and nf["steps"]["mean"] == 1.0
    # F1 of NOT_FOUND: precision = the infeasible share, recall 1.
    assert nf["found_f1"]["mean"] == pytest.approx(2 * share_infeasible / (1 + share_infeasible))
    roam = summaries["roam"]["meta"]
    nav = roam["agent_settings"]["navigator"]
    assert nav["train_episodes"] == len(Dataset(data).episodes("navnf", "train")) and nav["seed"] == 0
    assert "train split" in nav["trained_on"] and nav["selected_by"] == "Reach SR on val_seen"
    assert roam["agent_settings"]["stage2"] == roam["llm"] == "rule planner (no LLM)"
    assert summaries["roam"]["summary"]["reach_sr"]["mean"] > nf["reach_sr"]["mean"]  # it walks; NOT_FOUND at once does not


def test_navnf_runs_resume_without_running_an_episode_twice(data, tmp_path) -> None:
    full = tmp_path / "full"
    reference = run_evaluation(str(data), "navnf", "random", "train", str(full), batch_size=4, quiet=True)
    n = len(_log(full / "trajectories.jsonl"))
    run = tmp_path / "run"
    run_evaluation(str(data), "navnf", "random", "train", str(run), batch_size=4, limit=5, quiet=True)
    assert len(_log(run / "trajectories.jsonl")) == 5
    again = run_evaluation(str(data), "navnf", "random", "train", str(run), batch_size=4, quiet=True)
    ids = [r["episode_id"] for r in _log(run / "trajectories.jsonl")]
    assert len(ids) == n and len(set(ids)) == n
    assert json.loads((run / "metrics.json").read_text())["meta"]["resumed_from"] == 5
    assert again == reference  # per-episode seeds: resuming changes nothing, NAV-NF's metrics included

    ds = Dataset(data)
    eps = ds.episodes("navnf", "val_unseen")
    scenes = ds.scenes_for(eps)

    log = tmp_path / "log.jsonl"
    first = evaluate(CountingAgent(make_agent("random", task="navnf"), []), "navnf", eps, scenes, batch_size=2, log_path=log, stop_after=3)
    assert len(first.results) == 3
    done = {r["episode_id"] for r in _log(log)}
    started: list[str] = []
    second = evaluate(CountingAgent(make_agent("random", task="navnf"), started), "navnf", eps, scenes, batch_size=2, log_path=log)
    assert second.skipped == 3 and len(second.results) == len(eps)
    assert sorted(started) == sorted({e.episode_id for e in eps} - done)  # each remaining episode once, none again
    assert "reach_found_spl" in second.summary


def test_same_seed_same_metrics_and_sharded_equals_one_process(data, tmp_path) -> None:
    from lingonav.parallel import Executor

    a = run_evaluation(str(data), "navnf", "random", "test", str(tmp_path / "a"), seed=3, quiet=True)
    b = run_evaluation(str(data), "navnf", "random", "test", str(tmp_path / "b"), seed=3, quiet=True, batch_size=1)
    assert a == b
    by_id = lambda d: sorted(_log(tmp_path / d / "trajectories.jsonl"), key=lambda r: r["episode_id"])
    assert by_id("a") == by_id("b")
    run_evaluation(str(data), "navnf", "random", "test", str(tmp_path / "c"), seed=4, quiet=True)
    assert [r["trajectory"] for r in by_id("a")] != [r["trajectory"] for r in by_id("c")]
    one = run_evaluation(str(data), "navnf", "random", "train", str(tmp_path / "one"), quiet=True)
    two = run_evaluation(str(data), "navnf", "random", "train", str(tmp_path / "two"), quiet=True, executor=Executor("local", 2))
    assert one == two
    assert len(list((tmp_path / "two" / "shards").glob("*.jsonl"))) == 3  # one shard per training house


def test_expert_is_perfect_and_privileged_agents_are_flagged(data, tmp_path) -> None:
    s = run_evaluation(str(data), "navnf", "expert", "test", str(tmp_path / "expert"), quiet=True)
    for k in ("reach_sr", "found_sr", "reach_found_sr", "reach_spl", "found_f1"):
        assert s[k]["mean"] == 1.0, k
    # Its search walks the explore path exactly: R&F SPL = F1 * coverage = the explore paths' coverage.
    eps = [e for e in Dataset(data).episodes("navnf", "test") if not e.feasible]
    assert s["reach_found_spl"]["mean"] == pytest.approx(np.mean([e.explore_coverage for e in eps]))
    meta = json.loads((tmp_path / "expert" / "metrics.json").read_text())["meta"]
    assert meta["privileged"] is True and meta["privileged_inputs"] == ["expert_actions"]

    run_evaluation(str(data), "navnf", "roam_oracle", "test", str(tmp_path / "oracle"), quiet=True)
    meta = json.loads((tmp_path / "oracle" / "metrics.json").read_text())["meta"]
    assert meta["privileged"] is True and meta["agent_name"] == "roam (oracle perception)"
    assert meta["privileged_inputs"] == ["room_labels", "verifier_detector", "global_paths"]
    roam = dataset_agent("roam", "navnf", Dataset(data))
    assert meta["agent_settings"]["navigator"] == roam.settings["navigator"]  # the same fitted navigator (seed 0)
    assert not getattr(roam, "privileged", ())


def test_a_pipeline_written_navnf_directory_evaluates_directly(tmp_path) -> None:
    splits, scenes, _ = generate_navnf(NavNFDatasetSpec(houses=3, pairs_per_house=2, val_seen_pairs=1, seed=5, rooms=(4, 6)))
    root = write_navnf_dataset(tmp_path / "nf", splits, scenes, {"note": "bench --work"})
    m = json.loads((root / "dataset.json").read_text())
    assert m["format"] == "lingonav.dataset" and set(m["scenes"]) == {"train", "val_seen", "val_unseen"}
    s1 = run_evaluation(str(root), "navnf", "always_not_found", "val_unseen", str(tmp_path / "r1"), quiet=True)
    assert s1["found_sr"]["mean"] == 1.0
    with pytest.raises(OptionError, match="no test split"):
        Dataset(root).episodes("navnf", "test")
    # A directory of before dataset.json (navnf.json alone) reads the same.
    old = tmp_path / "old"
    shutil.copytree(root, old)
    (old / "dataset.json").unlink()
    assert Dataset(old).manifest["scenes"] == m["scenes"]
    s2 = run_evaluation(str(old), "navnf", "always_not_found", "val_unseen", str(tmp_path / "r2"), quiet=True)
    assert s2 == s1
    # read_navnf_dataset reads a generated dataset too (one format).
    again, sc = read_navnf_dataset(root)
    assert [e.episode_id for e in again["val_unseen"]] == [e.episode_id for e in splits["val_unseen"]] and set(sc) == set(scenes)
    # room_objects are indices into the scene's objects (ids differ on real scans): one outside is named.
    from dataclasses import replace

    from lingonav.datasets.validate import check_episodes_in_scenes

    ep = splits["val_unseen"][0]
    check_episodes_in_scenes([ep], scenes, path="x.jsonl.gz")
    bad = replace(ep, room_objects=[len(scenes[ep.scene_id].objects)])
    with pytest.raises(FormatError, match="object index") as e:
        check_episodes_in_scenes([bad], scenes, path="x.jsonl.gz")
    assert e.value.field == "room_objects[0]" and "x.jsonl.gz" in str(e.value)
    # A house in two splits is refused, naming the manifest and the split.
    train_house = splits["train"][0].scene_id
    with pytest.raises(FormatError, match="train/test leakage") as e:
        dataset_manifest(splits, scenes, scene_splits={"val_unseen": [train_house]}, path=tmp_path / "x" / "dataset.json")
    assert e.value.field == "scenes.val_unseen" and "dataset.json" in str(e.value)


# --- NAV-NF checkpoints run on the sensors they were trained with ----------------------------
TUNED_DETECTOR = {"threshold": 0.55, "miss_rate": 0.2, "seed": 7}  # the default threshold is 0.75


@pytest.fixture(scope="module")
def scorer_checkpoints(data, tmp_path_factory):
    """A candidate scorer behaviour-cloned for two epochs on the train split, saved three times:
    with the task's default sensors; with another detector and its own small room recogniser
    trained on one train house; and with a recogniser trained on a house outside the dataset.

    The default room recogniser takes 10-20 s to train on its 10 houses: a small one trained on
    a train house (``stand_in``) takes its place while the demonstrations are collected and in
    the tests that run on the default sensors."""
    from lingonav.tasks import navnf_sensors
    from lingonav.training.navnf_trainer import (
        NavNFTrainConfig,
        collect_demonstrations,
        save_scorer_checkpoint,
        train_scorer,
    )
    from lingonav.world.house import generate_house

    ds = Dataset(data)
    train = ds.episodes("navnf", "train")
    house = ds.scene(train[0].scene_id)
    small = navnf_sensors.RoomRecognizerConfig(epochs=2, hidden=8)
    stand_in = navnf_sensors.RoomRecognizer.train([house], small)
    own = navnf_sensors.RoomRecognizer.train([house], navnf_sensors.RoomRecognizerConfig(epochs=2, hidden=8, seed=3))
    outside = navnf_sensors.RoomRecognizer.train([generate_house(424242, rooms=(4, 4))], small)
    assert outside.trained_on == ["house_424242"] and "house_424242" not in {s for v in ds.manifest["scenes"].values() for s in v}
    tuned = navnf_sensors.NavNFSensorConfig(detector=navnf_sensors.AgentDetectorConfig(**TUNED_DETECTOR), recognizer=own)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(navnf_sensors, "default_room_recognizer", lambda *args, **kwargs: stand_in)
        demos = collect_demonstrations(train, ds.scenes_for(train), stage="full")
    model, _log = train_scorer(demos, NavNFTrainConfig(epochs=2, batch_size=32))
    folder = tmp_path_factory.mktemp("scorers")
    paths = {
        "default": save_scorer_checkpoint(folder / "default.pt", model, "supervised"),
        "tuned": save_scorer_checkpoint(folder / "tuned.pt", model, "supervised", sensors=tuned),
        "outside": save_scorer_checkpoint(folder / "outside.pt", model, "supervised",
                                          sensors=navnf_sensors.NavNFSensorConfig(recognizer=outside)),
    }  # fmt: skip
    return {"paths": paths, "tuned": tuned, "own": own, "stand_in": stand_in}


def _spy_batches(monkeypatch) -> list:
    """The task batches the runner builds, in order."""
    from lingonav.evaluation import runner

    built: list = []

    def spy(*args, **kwargs):
        built.append(runner_make(*args, **kwargs))
        return built[-1]

    runner_make = runner.make_batch
    monkeypatch.setattr(runner, "make_batch", spy)
    return built


def test_a_navnf_checkpoint_evaluates_with_the_sensors_it_was_trained_with(data, tmp_path, scorer_checkpoints, monkeypatch) -> None:
    from lingonav.agents.checkpoint import load_agent
    from lingonav.tasks.navnf_sensors import NavNFSensorConfig, sensor_settings

    path, tuned = scorer_checkpoints["paths"]["tuned"], scorer_checkpoints["tuned"]
    loaded = load_agent(path)
    assert loaded.sensors == loaded.agent.required_sensors == json.loads(json.dumps(sensor_settings(tuned)))
    assert loaded.sensors["detector"]["threshold"] == 0.55 and loaded.sensors["recognizer"]["trained_on"] == tuned.recognizer.trained_on
    built = _spy_batches(monkeypatch)
    run_evaluation(str(data), "navnf", str(path), "val_unseen", str(tmp_path / "ck"), batch_size=3, quiet=True)
    meta = json.loads((tmp_path / "ck" / "metrics.json").read_text())["meta"]
    assert meta["sensors"] == loaded.sensors  # the run records what it was built with
    used = built[-1].sensors.config
    assert used.detector == tuned.detector and used.camera == tuned.camera and used.free == tuned.free
    assert used.recognizer is not tuned.recognizer and used.recognizer.trained_on == tuned.recognizer.trained_on
    assert sensor_settings(used) == sensor_settings(tuned)
    ds = Dataset(data)
    eps = ds.episodes("navnf", "val_unseen")
    scenes = ds.scenes_for(eps)
    for sid, scene in scenes.items():  # trained again on the same house: the same recogniser
        for mine, theirs in zip(used.recognizer.probabilities(scene), tuned.recognizer.probabilities(scene)):
            np.testing.assert_array_equal(mine, theirs, err_msg=sid)
    # A run built explicitly with those sensors gives the same results; the task's defaults do not
    # show the agent what it was trained on (detections below the default threshold of 0.75).
    agent = load_agent(path).agent
    explicit = evaluate(agent, "navnf", eps, scenes, batch_size=3, sensors=tuned)
    assert sorted(_log(tmp_path / "ck" / "trajectories.jsonl"), key=lambda r: r["episode_id"]) == sorted(
        explicit.results, key=lambda r: r["episode_id"])  # fmt: skip
    scores = {}
    for name, sensors in (("tuned", tuned), ("default", NavNFSensorConfig(recognizer=tuned.recognizer))):
        evaluate(agent, "navnf", eps, scenes, batch_size=3, sensors=sensors)
        assert built[-1].sensors.config is sensors
        scores[name] = np.concatenate([built[-1].sensors.detections(scene, node, eps[0].episode_id).scores
                                       for scene in scenes.values() for node in range(len(scene.navgraph))])  # fmt: skip
    assert len(scores["tuned"]) > len(scores["default"]) > 0
    assert scores["tuned"].min() < 0.75 <= scores["default"].min()
    # Sharded, every shard builds the same sensors.
    from lingonav.parallel import Executor

    a = run_evaluation(str(data), "navnf", str(path), "val_unseen", str(tmp_path / "one"), quiet=True)
    b = run_evaluation(str(data), "navnf", str(path), "val_unseen", str(tmp_path / "two"), quiet=True, executor=Executor("local", 2))
    assert a == b and json.loads((tmp_path / "two" / "metrics.json").read_text())["meta"]["sensors"] == loaded.sensors


def test_a_navnf_checkpoint_whose_recogniser_the_dataset_lacks_is_refused(data, tmp_path, scorer_checkpoints) -> None:
    path = scorer_checkpoints["paths"]["outside"]
    with pytest.raises(OptionError, match=r"meta\.sensors\.recognizer\.trained_on") as e:
        run_evaluation(str(data), "navnf", str(path), "val_unseen", str(tmp_path / "out"), quiet=True)
    msg = str(e.value)
    assert str(path) in msg and "house_424242" in msg and "evaluate on a dataset that holds them" in msg
    assert not (tmp_path / "out" / "metrics.json").exists()
    ds = Dataset(data)
    with pytest.raises(OptionError, match=r"meta\.sensors\.recognizer\.trained_on"):  # the runner alone, too
        eps = ds.episodes("navnf", "val_unseen")
        evaluate(make_agent(str(path)), "navnf", eps, ds.scenes_for(eps))


def test_a_default_sensor_navnf_checkpoint_evaluates_as_before(data, tmp_path, scorer_checkpoints, monkeypatch) -> None:
    from lingonav.agents.checkpoint import load_agent
    from lingonav.tasks import navnf_sensors

    stand_in = scorer_checkpoints["stand_in"]
    monkeypatch.setattr(navnf_sensors, "default_room_recognizer", lambda *args, **kwargs: stand_in)
    path = scorer_checkpoints["paths"]["default"]
    built = _spy_batches(monkeypatch)
    run_evaluation(str(data), "navnf", str(path), "val_unseen", str(tmp_path / "ck"), batch_size=3, quiet=True)
    meta = json.loads((tmp_path / "ck" / "metrics.json").read_text())["meta"]
    assert meta["sensors"] == json.loads(json.dumps(navnf_sensors.sensor_settings(navnf_sensors.NavNFSensorConfig())))
    assert built[-1].sensors.config == navnf_sensors.NavNFSensorConfig() and built[-1].sensors.recognizer is stand_in
    # Before: the same agent on the batch's default sensors (no recorded sensors read).
    agent = load_agent(path).agent
    del agent.required_sensors
    ds = Dataset(data)
    eps = ds.episodes("navnf", "val_unseen")
    before = evaluate(agent, "navnf", eps, ds.scenes_for(eps), batch_size=3)
    assert before.sensors is None
    assert sorted(_log(tmp_path / "ck" / "trajectories.jsonl"), key=lambda r: r["episode_id"]) == sorted(
        before.results, key=lambda r: r["episode_id"])  # fmt: skip
