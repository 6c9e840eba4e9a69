"""Street route following through ``lingonav evaluate`` and the resumable runner, like every task:
a tiny city dataset, the street agents by name, metrics.json / episodes.csv, resumption,
determinism, and agents refused where they do not apply."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from counting_agent import CountingAgent

from lingonav.agents.baselines import agent_names, make_agent
from lingonav.cli import main
from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
from lingonav.errors import OptionError
from lingonav.evaluation.evaluate_cli import run_evaluation
from lingonav.evaluation.runner import dataset_agent, evaluate
from lingonav.metrics.street import STREET_SUCCESS_DISTANCE
from lingonav.tasks.registry import get_task, task_names

STREET_METRICS = {"success", "oracle_success", "spl", "distance_to_goal", "error_distance", "ndtw", "tc", "spd", "sed",
                  "path_length", "steps", "moves"}  # fmt: skip


@pytest.fixture(scope="module")
def city_data(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("street")
    generate_dataset(DatasetSpec.city(regions=5, episodes=8, seed=1, region_size=400.0), out)  # 3 train regions
    return out


def _log(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_street_is_an_evaluate_task_with_its_agents() -> None:
    assert "street" in task_names(sampled=True)
    assert get_task("street").world == "city"
    assert set(agent_names("street")) == {"random", "forward", "expert", "go_straight", "random_walk", "directions_program"}
    assert agent_names("pointnav") == ("random", "forward", "expert")  # the route followers read what PointNav lacks
    assert "directions_program" not in agent_names("vln")  # no compass or instruction text there


def test_two_street_agents_through_the_cli(city_data, tmp_path) -> None:
    ds = Dataset(city_data)
    test_eps = ds.episodes("street", "test")
    summaries = {}
    for agent in ("directions_program", "random_walk"):
        out = tmp_path / agent
        assert main(["evaluate", "--data", str(city_data), "--task", "street", "--agent", agent, "--split", "test",
                     "--out", str(out), "--batch-size", "3"]) == 0  # fmt: skip
        m = json.loads((out / "metrics.json").read_text())
        assert (m["meta"]["task"], m["meta"]["agent"], m["meta"]["split"]) == ("street", agent, "test")
        assert m["meta"]["episodes"] == len(test_eps) and m["meta"]["privileged"] is False
        assert STREET_METRICS <= set(m["summary"])
        assert all(s["n"] == len(test_eps) for s in m["summary"].values())
        log = _log(out / "trajectories.jsonl")
        rows = _rows(out / "episodes.csv")
        assert [r["episode_id"] for r in rows] == [e.episode_id for e in test_eps]  # dataset order
        assert {r["episode_id"] for r in log} == {e.episode_id for e in test_eps}
        by_id = {r["episode_id"]: r for r in log}
        for row in rows:
            rec = by_id[row["episode_id"]]["metrics"]
            assert row["scene_id"] == by_id[row["episode_id"]]["scene_id"]
            for k in STREET_METRICS:
                assert float(row[k]) == pytest.approx(float(rec[k]))
            # Touchdown's rule: success is ending (STOP or the step limit) less than 40 m from the goal.
            assert rec["success"] == float(rec["distance_to_goal"] < STREET_SUCCESS_DISTANCE)
            assert rec["oracle_success"] >= rec["success"]
        succ = np.array([float(r["success"]) for r in rows])
        assert m["summary"]["success"]["mean"] == pytest.approx(succ.mean())
        summaries[agent] = m["summary"]
    # Robust on data of this size (0.75-1.0 against 0.0 over dataset seeds 0-5): the program reads the directions.
    assert summaries["directions_program"]["success"]["mean"] >= 0.6
    assert summaries["random_walk"]["success"]["mean"] <= 0.25
    assert summaries["directions_program"]["ndtw"]["mean"] > summaries["random_walk"]["ndtw"]["mean"] + 0.3


def test_calibrated_baselines_take_the_training_routes(city_data, tmp_path) -> None:
    ds = Dataset(city_data)
    moves = np.mean([len(e.path) - 1 for e in ds.episodes("street", "train")])
    out = tmp_path / "gs"
    run_evaluation(str(city_data), "street", "go_straight", "val_unseen", str(out), quiet=True)
    m = json.loads((out / "metrics.json").read_text())
    assert m["meta"]["agent_settings"] == {"moves": round(moves)}
    steps = {r["metrics"]["steps"] for r in _log(out / "trajectories.jsonl")}
    assert steps == {round(moves) + 1}  # the moves, then STOP (routes here are shorter than the 80-step limit)
    walker = dataset_agent("random_walk", "street", ds)
    assert walker.stop_probability == pytest.approx(1.0 / moves)


def test_street_runs_resume_without_running_an_episode_twice(city_data, tmp_path) -> None:
    full = tmp_path / "full"
    reference = run_evaluation(str(city_data), "street", "random_walk", "train", str(full), batch_size=4, quiet=True)
    n = len(_log(full / "trajectories.jsonl"))
    run = tmp_path / "run"
    run_evaluation(str(city_data), "street", "random_walk", "train", str(run), batch_size=4, limit=5, quiet=True)
    assert len(_log(run / "trajectories.jsonl")) == 5
    again = run_evaluation(str(city_data), "street", "random_walk", "train", str(run), batch_size=4, quiet=True)
    ids = [r["episode_id"] for r in _log(run / "trajectories.jsonl")]
    assert len(ids) == n and len(set(ids)) == n
    assert json.loads((run / "metrics.json").read_text())["meta"]["resumed_from"] == 5
    assert again == reference  # per-episode seeds: resuming changes nothing

    # In the runner: stop after 3 episodes, rerun; the agent starts each episode exactly once.
    ds = Dataset(city_data)
    eps = ds.episodes("street", "val_unseen")
    scenes = ds.scenes_for(eps)

    log = tmp_path / "log.jsonl"
    first_started: list[str] = []
    first = evaluate(CountingAgent(make_agent("directions_program", task="street"), first_started), "street", eps, scenes, batch_size=2, log_path=log, stop_after=3)
    assert len(first.results) == 3
    done = {r["episode_id"] for r in _log(log)}
    second_started: list[str] = []
    second = evaluate(CountingAgent(make_agent("directions_program", task="street"), second_started), "street", eps, scenes, batch_size=2, log_path=log)
    assert second.skipped == 3 and len(second.results) == len(eps)
    assert sorted(second_started) == sorted({e.episode_id for e in eps} - done)  # each remaining episode once, none again
    assert sorted(r["episode_id"] for r in _log(log)) == sorted(e.episode_id for e in eps)


def test_same_seed_same_metrics_other_seed_other_walks(city_data, tmp_path) -> None:
    a = run_evaluation(str(city_data), "street", "random_walk", "test", str(tmp_path / "a"), seed=3, quiet=True)
    b = run_evaluation(str(city_data), "street", "random_walk", "test", str(tmp_path / "b"), seed=3, quiet=True, batch_size=1)
    assert a == b  # batching does not change a walk
    by_id = lambda d: sorted(_log(tmp_path / d / "trajectories.jsonl"), key=lambda r: r["episode_id"])
    assert by_id("a") == by_id("b")  # the same walks, actions and metrics (the log is in order of completion)
    run_evaluation(str(city_data), "street", "random_walk", "test", str(tmp_path / "c"), seed=4, quiet=True)
    assert [r["trajectory"] for r in by_id("a")] != [r["trajectory"] for r in by_id("c")]


def test_sharded_street_evaluation_equals_one_process(city_data, tmp_path) -> None:
    from lingonav.parallel import Executor

    one = run_evaluation(str(city_data), "street", "go_straight", "train", str(tmp_path / "one"), quiet=True)
    two = run_evaluation(str(city_data), "street", "go_straight", "train", str(tmp_path / "two"), quiet=True,
                         executor=Executor("local", 2))  # fmt: skip
    assert one == two
    assert len(list((tmp_path / "two" / "shards").glob("*.jsonl"))) == 3  # one shard per training region


def test_expert_is_privileged_and_perfect_on_street(city_data, tmp_path) -> None:
    out = tmp_path / "expert"
    s = run_evaluation(str(city_data), "street", "expert", "test", str(out), quiet=True)
    assert s["success"]["mean"] == 1.0 and s["ndtw"]["mean"] == pytest.approx(1.0)
    meta = json.loads((out / "metrics.json").read_text())["meta"]
    assert meta["privileged"] is True and meta["privileged_inputs"] == ["expert_actions"]


def test_agents_that_do_not_apply_are_refused_clearly(tmp_path, capsys) -> None:
    with pytest.raises(OptionError, match="reads instruction_text, compass") as e:
        make_agent("directions_program", task="pointnav")
    assert e.value.option == "--agent" and "random, forward, expert" in str(e.value)
    house = tmp_path / "house"
    generate_dataset(DatasetSpec(tasks=("vln",), houses=3, episodes=1, seed=0, rooms=(4, 5)), house)
    assert main(["evaluate", "--data", str(house), "--task", "vln", "--agent", "directions_program",
                 "--out", str(tmp_path / "r")]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "directions_program" in err and "vln does not observe" in err and "go_straight" in err
    assert not (tmp_path / "r" / "trajectories.jsonl").exists()


def test_report_draws_a_street_run(city_data, tmp_path) -> None:
    """`lingonav report` on a street run: the region's street map and panorama strips (a city
    region is drawn through its street scene)."""
    run = tmp_path / "run"
    assert main(["evaluate", "--data", str(city_data), "--task", "street", "--agent", "directions_program", "--split",
                 "test", "--out", str(run), "--limit", "2", "--seed", "0"]) == 0  # fmt: skip
    out = tmp_path / "report.html"
    assert main(["report", str(run), "--out", str(out)]) == 0
    assets = tmp_path / "report_assets"
    scenes, episodes = sorted((assets / "scenes").glob("*.js")), sorted((assets / "episodes").glob("*.js"))
    assert out.is_file() and scenes and len(episodes) == 2
    assert '"graph"' in scenes[0].read_text()  # the street graph over the region's map
    assert all("data:image/jpeg;base64" in p.read_text() for p in episodes)  # panorama strips along the route
