"""``lingonav bench street`` end to end at a tiny size: the result file's sections and its size record."""

from __future__ import annotations

import argparse
import json

import pytest

from lingonav.bench import street as bench
from lingonav.world.city import CITY_STYLES


@pytest.mark.slow  # ~15 s idle (10 regions to build and render, torch import, 2 trainings): run with -m slow
def test_bench_street_tiny_path(tmp_path) -> None:
    parser = argparse.ArgumentParser()
    bench.configure(parser)
    args = parser.parse_args([
        "--cities", "1", "--region-size", "400", "--train-routes", "2", "--dev-routes", "1", "--test-routes", "2",
        "--epochs", "1", "--workers", "1", "--size", "tiny", "--out", str(tmp_path),
    ])  # fmt: skip
    assert args.func(args) == 0
    res = json.loads((tmp_path / "street.json").read_text())
    assert res["size"] == "tiny" and res["options"]["train_routes"] == 2
    # The defaults are issue 18's scale: 10 cities (one per style), >= 5k training routes per city, early stopping.
    d = res["defaults"]
    assert d["cities"] == 10 == len(CITY_STYLES) and 7 * d["train_routes"] >= 5000 and d["patience"] > 0
    assert d == bench.DEFAULTS and res["options"]["ablation"] is False
    est = res["timings"]["default_estimate"]
    for clock in ("cpu", "wall"):
        e = est[clock]
        assert e["at_the_epoch_cap"]["epochs_per_training"] == d["epochs"] and e["at_this_runs_mean_epochs"]["epochs_per_training"] == 1
        assert e["at_the_seeds_epochs"]["epochs_per_training"] == bench.SEED_EPOCHS == 50
        assert e["at_the_seeds_epochs"]["total_s"] > e["at_the_epoch_cap"]["total_s"] > e["at_this_runs_mean_epochs"]["total_s"] > 0
        assert e["at_the_epoch_cap"]["total_s_with_workers"] == pytest.approx(e["at_the_epoch_cap"]["total_s"] / e["workers"])
        assert e["at_the_epoch_cap"]["not_in_total_with_ablation_s"] > 0
        assert e["seconds_per_route_epoch"]["seq2seq"] > 0 and e["unmeasured"] == ["cross_city_s"]  # one city: no pairs
    assert "cpu_timings" in res and res["machine"]["cpu_count"] >= 1
    city = "gridport"
    assert set(res["baselines"][city]) == {"go straight, stop at mean length", "instruction-blind seq2seq", "random walk"}
    assert res["baselines"][city]["instruction-blind seq2seq"]["agent"]["privileged"] is False
    assert res["results"][city]["expert (privileged)"]["agent"]["privileged"] is True
    assert "action_accuracy" in res["baselines"][city]["go straight, stop at mean length"]
    assert "action_accuracy" in res["results"][city]["seq2seq"]
    beyond = res["beyond_seed"][city]
    assert {"success", "oracle_success", "spd", "ndtw"} <= set(beyond) and beyond["success"]["method"] == "wilson"
    f = res["findings"]["seq2seq_vs_instruction_blind"][city]
    assert f["success_verdict"] in ("holds", "reversed", "undecided") and {"mean", "lo", "hi"} <= set(f["success_difference"])
    assert res["pattern_coverage"]["styles"]["google"]["target_patterns_total"] == len(bench.TARGET_PATTERNS)
    assert res["cross_city"][city][city]["success"] == res["results"][city]["seq2seq"]["success"]
    # The program ablation's "all" is the "directions program" row (same agent, same parts: StreetConfig's default).
    from lingonav.tasks.street import StreetConfig

    assert bench.PART_VARIANTS["all"] == StreetConfig().parts
    assert res["ablation"]["directions program"][city]["all"]["success"] == res["results"][city]["directions program"]["success"]
    md = (tmp_path / "street.md").read_text()
    assert "Size **tiny**" in md and "directions program" in md and "instruction-blind" in md


@pytest.mark.slow  # ~15 s idle (torch import, a 500 m region, every stage once): run with -m slow
def test_street_train_bench_quick(tmp_path) -> None:
    """benchmarks/street_train_bench.py --quick writes every stage, old against new, and the new paths agree with the old."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "street_train_bench.py"
    spec = importlib.util.spec_from_file_location("street_train_bench", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "street_train_bench.json").read_text())
    assert res["size"] == "quick" and len(res["machine"]["load_avg_before"]) == 3
    stages = res["stages"]
    assert set(stages) == {"train_epoch", "teacher_forced_accuracy", "greedy_evaluation", "teacher_steps", "place_search"}
    for s in stages.values():
        assert s["old_cpu_s"]["best"] > 0 and s["new_cpu_s"]["best"] > 0 and len(s["trials"]) == 1
    assert stages["teacher_forced_accuracy"]["equal"] and stages["teacher_steps"]["equal"] and stages["place_search"]["equal"]
    assert stages["greedy_evaluation"]["same_success_and_steps_fraction"] >= 0.95
    t = stages["train_epoch"]["trials"][0]
    assert t["old_loss"] == pytest.approx(t["new_loss"], rel=0.05)  # same model, same data, another batch order


@pytest.mark.slow  # ~60 s idle: two cities built, trained and evaluated twice
def test_bench_street_workers_give_the_same_results(tmp_path) -> None:
    """Cities, trainings and evaluations run as jobs --workers at a time: two workers give the
    numbers one gives, the cross-city matrix included (every job seeds itself)."""
    out = {}
    for workers in (1, 2):
        parser = argparse.ArgumentParser()
        bench.configure(parser)
        args = parser.parse_args([
            "--cities", "2", "--region-size", "300", "--train-routes", "2", "--dev-routes", "1", "--test-routes", "2",
            "--epochs", "1", "--workers", str(workers), "--size", "tiny", "--out", str(tmp_path / str(workers)),
        ])  # fmt: skip
        assert args.func(args) == 0
        out[workers] = json.loads((tmp_path / str(workers) / "street.json").read_text())
    one, two = out[1], out[2]
    assert set(one["cross_city"]) == {"gridport", "oakvale"} and set(one["cross_city"]["gridport"]) == {"gridport", "oakvale"}
    for key in ("stats", "results", "findings", "ablation", "cross_city", "pattern_coverage"):
        assert one[key] == two[key], key
    t = two["timings"]
    assert t["prepare_cities_elapsed_s"] > 0 and t["evaluate_elapsed_s"] > 0 and t["cross_city_s"] > 0
