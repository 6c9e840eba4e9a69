"""``lingonav bench navnf`` end to end on a tiny size: the result file has every field issue 17 asks for."""

from __future__ import annotations

import json

import pytest

from lingonav.cli import main


def test_bench_navnf_tiny_writes_the_honest_perception_results(tmp_path):
    pytest.importorskip("torch")
    out = tmp_path / "results"
    rc = main(["bench", "navnf", "--houses", "6", "--pairs", "2", "--epochs", "1", "--boot", "20",
               "--out", str(out), "--work", str(tmp_path / "work")])  # fmt: skip
    assert rc == 0
    p = json.loads((out / "navnf.json").read_text())
    assert p["size"] == "custom" and p["config"]["houses"] == 6
    d = p["detector"]
    assert d["threshold"] == 0.75 and d["same_as_verifier"] is False and d["verifier"]["threshold"] == 0.7
    assert 0.0 <= d["false_positive_rate"] <= 1.0 and 0.0 < d["false_negative_rate"] < 1.0
    assert 0.0 <= p["infeasible_detectable_rate"] <= 1.0 and p["infeasible_detectable"]["episodes"] > 0
    assert 0.0 < p["room_recognizer"]["viewpoint_accuracy"] <= 1.0
    agents = p["agents"]
    assert {k for k, a in agents.items() if a["privileged"]} == {"roam_oracle", "expert"}
    # No server given: no LLM agent runs, and every rule-based text planner says so.
    assert agents["llm_only"]["llm"] == "rule planner (no LLM)" and agents["roam"]["llm"] == "rule planner (no LLM)"
    assert agents["supervised"]["llm"] == "none" and "llm_only_server" not in agents and "roam_llm" not in agents
    assert p["llm"]["enabled"] is False and p["llm"]["agents"] == []
    assert agents["roam_oracle"]["name"] == "roam (oracle perception)"
    f = p["findings"]
    assert set(f) == {"roam_best_rf_sr", "roam_best_rf_spl", "llm_only_fails_to_reach", "supervised_under_explores", "free_improves_coverage"}
    for v in f.values():
        assert v["verdict"] in ("holds", "reversed", "undecided") and len(v["interval"]) == 2
        assert v["comparisons"] and all(c["a"] == v["a"] for c in v["comparisons"])
    assert "reach_found_spl_over_all" in p["val_unseen"]["roam"]
    md = (out / "navnf.md").read_text()
    assert "rule planner (no LLM)" in md and "No LLM server was given" in md
    assert "oracle perception" in md and "same detector as the verifier: **false**" in md.lower() and "| finding |" in md
