"""Dataset generation, the evaluation runner and its resumption, and the CLI errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lingonav.cli import main
from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    generate_dataset(DatasetSpec(tasks=("pointnav", "roomnav", "objectnav"), houses=4, episodes=6, seed=3, rooms=(4, 7)), out)
    return out


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_dataset_is_split_by_house_and_deterministic(dataset, tmp_path):
    ds = Dataset(dataset)
    m = ds.manifest
    train, unseen, test = set(m["scenes"]["train"]), set(m["scenes"]["val_unseen"]), set(m["scenes"]["test"])
    assert train and unseen and test and not (train & unseen) and not (train & test) and not (unseen & test)
    assert set(m["scenes"]["val_seen"]) == train
    for task in ds.tasks:
        for split in ("train", "val_seen", "val_unseen", "test"):
            eps = ds.episodes(task, split)
            assert eps and {e.scene_id for e in eps} <= set(m["scenes"][split])
        ids = [e.episode_id for s in ("train", "val_seen") for e in ds.episodes(task, s)]
        assert len(ids) == len(set(ids))
    again = tmp_path / "again"
    generate_dataset(DatasetSpec(tasks=("pointnav", "roomnav", "objectnav"), houses=4, episodes=6, seed=3, rooms=(4, 7)), again)
    assert _tree_bytes(dataset) == _tree_bytes(again)


@pytest.fixture(scope="module")
def roomnav_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("roomnav")
    generate_dataset(DatasetSpec(tasks=("roomnav",), houses=3, episodes=60, seed=4, rooms=(5, 8)), out)
    return out


def _log_ids(path: Path) -> list[str]:
    return [json.loads(line)["episode_id"] for line in path.read_text().splitlines() if line.strip()]


def test_evaluation_resumes_after_the_process_is_killed(roomnav_data, tmp_path):
    dataset = roomnav_data
    full = tmp_path / "full"
    assert main(["evaluate", "--data", str(dataset), "--task", "roomnav", "--agent", "random", "--split", "train",
                 "--out", str(full), "--batch-size", "1"]) == 0
    reference = json.loads((full / "metrics.json").read_text())["summary"]
    n = len(_log_ids(full / "trajectories.jsonl"))

    run = tmp_path / "killed"
    cmd = [sys.executable, "-m", "lingonav.cli", "evaluate", "--data", str(dataset), "--task", "roomnav",
           "--agent", "random", "--split", "train", "--out", str(run), "--batch-size", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = run / "trajectories.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and (not log.exists() or len(log.read_text().splitlines()) < 3):
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = _log_ids(log) if log.read_text().strip() else []
    assert 0 < len(partial) < n, "the process should have been killed mid-run"
    # Simulate a write cut off by the crash.
    with open(log, "a") as f:
        f.write('{"episode_id": "cut-off')
    assert main(cmd[3:]) == 0
    ids = _log_ids(log)
    assert len(ids) == n and len(set(ids)) == n
    assert json.loads((run / "metrics.json").read_text())["summary"] == reference
    assert json.loads((run / "metrics.json").read_text())["meta"]["resumed_from"] == len(partial)


def test_unknown_agent_task_and_split_are_clear_errors(dataset, capsys):
    assert main(["evaluate", "--data", str(dataset), "--task", "roomnav", "--agent", "oracle"]) == 2
    assert "unknown agent 'oracle'" in capsys.readouterr().err
    assert main(["evaluate", "--data", str(dataset), "--task", "teleport"]) == 2
    assert "teleport" in capsys.readouterr().err
    assert main(["evaluate", "--data", str(dataset), "--task", "roomnav", "--split", "holdout"]) == 2
    assert "holdout" in capsys.readouterr().err
    assert main(["evaluate", "--data", str(dataset / "nope"), "--task", "roomnav"]) == 2
    assert "no such directory" in capsys.readouterr().err


def test_evaluate_writes_json_and_csv(dataset, tmp_path):
    out = tmp_path / "run"
    assert main(["evaluate", "--data", str(dataset), "--task", "objectnav", "--agent", "expert", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["summary"]["success"]["mean"] == 1.0
    rows = (out / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith("episode_id,scene_id,difficulty") and len(rows) == 1 + m["meta"]["episodes"]


def test_a_large_evaluation_says_how_long_it_will_take(tmp_path, monkeypatch, capsys):
    """An evaluation measured to need more than LARGE_RUN_S prints its estimate early, once."""
    from lingonav.datasets.generate import DatasetSpec, generate_dataset
    from lingonav.evaluation import evaluate_cli
    from lingonav.evaluation.evaluate_cli import RunEstimate, run_evaluation

    said: list[str] = []
    est = RunEstimate(1000, 10, say=said.append, what="random on pointnav/test", threshold=60.0)
    est._clock = iter([5.0]).__next__  # 10 episodes in 5 s -> 1,000 in 500 s
    est.t0 = 0.0
    for _ in range(9):
        est(1)
    assert said == []  # not before the first 10
    est(1)
    est(1)
    assert len(said) == 1 and "about 8 min" in said[0] and "1,000 episodes" in said[0] and "2.0 episodes/s" in said[0]
    quick = RunEstimate(1000, 10, say=said.append, what="x", threshold=1e9)
    for _ in range(10):
        quick(1)
    assert quick.message is None and len(said) == 1  # a normal run says nothing

    data = tmp_path / "data"
    generate_dataset(DatasetSpec(tasks=("pointnav",), houses=3, episodes=4, seed=0, rooms=(4, 5)), data)
    monkeypatch.setattr(evaluate_cli, "LARGE_RUN_S", 0.0)  # every run is "large"
    run_evaluation(str(data), "pointnav", "random", "test", str(tmp_path / "run"), batch_size=2)
    assert "a large run:" in capsys.readouterr().out
