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
