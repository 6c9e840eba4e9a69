"""benchmarks/eval_process_bench.py: its synthetic workload is valid, and a --quick run writes every row."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from shared_data import MP3D

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
needs_data = pytest.mark.skipif(not (MP3D / "val_unseen_shortest_agent.json").exists(), reason="shared data not present")


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(BENCH))
    try:
        import eval_process_bench

        yield eval_process_bench
    finally:
        sys.path.remove(str(BENCH))


@pytest.fixture(scope="module")
def real(bench, tmp_path_factory):
    return bench.write_real(tmp_path_factory.mktemp("real"))


@needs_data
def test_large_workload_has_unique_ids_a_matching_episode_file_and_valid_perturbations(bench, real, tmp_path):
    from lingonav.evaluation.r2r import evaluate_r2r_files

    eps_file, res_file = bench.write_large(tmp_path, real[0], 3_000)
    results = json.loads(res_file.read_text())
    ids = [r["instr_id"] for r in results]
    assert len(ids) == len(set(ids)) == 3_000
    expected = {f"{e['path_id']}_{k}" for e in json.loads(eps_file.read_text()) for k in range(len(e["instructions"]))}
    assert expected == set(ids)
    ev = evaluate_r2r_files(eps_file, bench.CONN, res_file)
    assert ev.complete and len(ev.instr_ids) == 3_000  # every perturbation is a valid walk from the start
    m = ev.means()
    assert 0.5 < m["SR"] < 1.0 and m["nDTW"] < 1.0 and m["CLS"] < 1.0


@needs_data
def test_one_measured_run_reports_its_own_time_and_peak_memory(bench, real):
    episodes, results = real
    rec = bench.run_measured(bench.nx_cmd(episodes, results))
    assert rec["exit"] == 0 and rec["wall_s"] > 0 and rec["cpu_s"] > 0 and 20 < rec["maxrss_mib"] < 2000
    assert json.loads(rec["stdout"].strip().splitlines()[-1])["SR"] == 1.0


@pytest.mark.slow
@needs_data
def test_quick_run_writes_every_row(tmp_path):
    import subprocess

    out = tmp_path / "eval_process_bench.json"
    res = subprocess.run([sys.executable, str(BENCH / "eval_process_bench.py"), "--quick", "--out", str(out)],
                         check=False, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    r = json.loads(out.read_text())
    assert r["size"] == "quick" and r["settings"]["interleaved"] and r["settings"]["warm_cache"]
    for name in ("real", "large"):
        w = r[name]
        for side in ("lingonav", "networkx"):
            for metric in ("wall_s", "cpu_s", "maxrss_mib"):
                assert {"best", "median", "all"} <= set(w[side][metric]) and w[side][metric]["best"] > 0
        assert set(w["ratio"]) == {"wall_median_ours_over_networkx", "wall_best_ours_over_networkx", "cpu_median_ours_over_networkx"}
        assert w["max_abs_diff_of_means"] < 1e-9
    assert r["real"]["trajectories"] == 2349 and r["large"]["trajectories"] == 2000
    assert r["imports"]["heavy_imported"] == {"numba": False, "scipy": False, "torch": False, "matplotlib": False, "networkx": False}
    assert set(r["load"]) == {"before", "after", "cpu_count", "loaded"} and set(r["targets"]) >= {"large_peak_rss_at_most_800_mib"}
