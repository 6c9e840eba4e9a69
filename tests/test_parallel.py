"""The executor backends give identical datasets and metrics; killed workers lose only their shard."""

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
from lingonav.datasets.generate import DatasetSpec, generate_dataset
from lingonav.errors import OptionError
from lingonav.parallel import Executor

SPEC = DatasetSpec(tasks=("pointnav", "roomnav", "objectnav"), houses=4, episodes=4, seed=7, rooms=(4, 6))


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_datasets_are_identical_across_backends(tmp_path):
    generate_dataset(SPEC, tmp_path / "one", executor=Executor("inprocess"))
    generate_dataset(SPEC, tmp_path / "two", executor=Executor("local", workers=2))
    assert _tree(tmp_path / "one") == _tree(tmp_path / "two")


def test_ray_backend_matches(tmp_path):
    pytest.importorskip("ray")
    generate_dataset(SPEC, tmp_path / "one", executor=Executor("inprocess"))
    generate_dataset(SPEC, tmp_path / "ray", executor=Executor("ray", workers=2))
    assert _tree(tmp_path / "one") == _tree(tmp_path / "ray")


def test_metrics_are_identical_across_worker_counts(tmp_path):
    data = tmp_path / "data"
    generate_dataset(SPEC, data)
    outs = {}
    for name, extra in {"single": ["--backend", "inprocess"], "two": ["--backend", "local", "--workers", "2"]}.items():
        out = tmp_path / name
        assert main(["evaluate", "--data", str(data), "--task", "roomnav", "--agent", "random", "--split", "train",
                     "--out", str(out), *extra]) == 0
        outs[name] = json.loads((out / "metrics.json").read_text())["summary"]
        ids = [json.loads(line)["episode_id"] for line in (out / "trajectories.jsonl").read_text().splitlines()]
        assert len(ids) == len(set(ids))
    assert outs["single"] == outs["two"]


def test_killed_generation_reruns_only_what_is_missing(tmp_path):
    out = tmp_path / "data"
    spec = DatasetSpec(tasks=("pointnav",), houses=12, episodes=6, seed=1, rooms=(6, 9))
    code = (
        "import sys; from lingonav.datasets.generate import DatasetSpec, generate_dataset; "
        f"generate_dataset(DatasetSpec(tasks=('pointnav',), houses=12, episodes=6, seed=1, rooms=(6, 9)), {str(out)!r})"
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    shards = out / "shards"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(shards.glob("*.json"))) < 3:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = {p.name: p.stat().st_mtime_ns for p in shards.glob("*.json")}
    assert 0 < len(done_before) < 12
    generate_dataset(spec, out)
    after = {p.name: p.stat().st_mtime_ns for p in shards.glob("*.json")}
    assert len(after) == 12
    assert all(after[k] == v for k, v in done_before.items()), "finished shards must not be redone"
    generate_dataset(spec, tmp_path / "clean")
    assert _tree(out / "pointnav") == _tree(tmp_path / "clean" / "pointnav")


def test_bad_backend_and_workers():
    with pytest.raises(OptionError, match="backend"):
        Executor("mpi")
    with pytest.raises(OptionError, match="workers"):
        Executor("local", workers=0)
