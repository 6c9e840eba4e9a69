"""``lingonav bench street`` end to end at a tiny size: the result file's sections and its size record."""

from __future__ import annotations

import argparse
import json

import pytest

from lingonav.bench import street as bench


@pytest.mark.slow  # ~15 s idle (10 regions to build and render, torch import, 2 trainings): run with -m slow
def test_bench_street_tiny_path(tmp_path) -> None:
    parser = argparse.ArgumentParser()
    bench.configure(parser)
    args = parser.parse_args([
        "--cities", "1", "--region-size", "400", "--train-routes", "2", "--dev-routes", "1", "--test-routes", "2",
        "--epochs", "1", "--no-ablation", "--size", "tiny", "--out", str(tmp_path),
    ])  # fmt: skip
    assert args.func(args) == 0
    res = json.loads((tmp_path / "street.json").read_text())
    assert res["size"] == "tiny" and res["options"]["train_routes"] == 2 and res["defaults"]["train_routes"] == 250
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
    md = (tmp_path / "street.md").read_text()
    assert "Size **tiny**" in md and "directions program" in md and "instruction-blind" in md
