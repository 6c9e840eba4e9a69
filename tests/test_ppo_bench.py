"""benchmarks/ppo_bench.py --quick: the fair PPO comparison runs end to end and writes its rows."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "ppo_bench.py"


def test_ppo_bench_quick_writes_every_trainer(tmp_path):
    out = tmp_path / "ppo_bench.json"
    subprocess.run([sys.executable, str(BENCH), "--quick", "--out", str(out)], check=True, capture_output=True, timeout=600)
    doc = json.loads(out.read_text())
    names = [r["trainer"] for r in doc["rows"]]
    assert names[:2] == ["lingonav PPO (LSTM)", "SB3 PPO (MLP heads)"]
    try:
        import sb3_contrib  # noqa: F401

        assert "SB3 RecurrentPPO (LSTM)" in names
    except ImportError:
        assert "SB3 RecurrentPPO (LSTM)" in doc["skipped"]
    for r in doc["rows"]:
        assert r["env_steps"] == doc["config"]["steps"] and r["steps_per_s"] > 0 and r["steps_per_cpu_s"] > 0
        assert 0.0 <= r["success_lo"] <= r["success"] <= r["success_hi"] <= 1.0 and r["parameters"] > 0
    for r in doc["rows"][1:]:
        assert r["success_minus_ours"]["method"] == "cluster bootstrap over houses"
    assert [b["agent"] for b in doc["baselines"]] == ["random actions", "forward only"]
    assert all(0.0 <= b["success_lo"] <= b["success"] <= b["success_hi"] <= 1.0 for b in doc["baselines"])
    assert doc["dataset"]["eval_houses"] >= 2 and out.with_suffix(".png").is_file()
