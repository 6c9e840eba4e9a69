"""Benchmark: R2R evaluation of the 2,349 real val_unseen shortest-agent trajectories.

Compares ``lingonav.evaluation.r2r.evaluate_r2r`` (SciPy all-pairs shortest paths, vectorised
scoring, compiled DTW, bootstrap intervals) with a networkx implementation of the official
evaluation run in the same process on the same inputs:

* ``networkx R2R``: Matterport3DSimulator ``tasks/R2R/eval.py`` as published: ``load_nav_graphs``
  (networkx graph from the connectivity JSON), ``nx.all_pairs_dijkstra_path_length`` per scan,
  then NE, oracle error, steps, TL, SR, OSR, SPL item by item.
* ``networkx all``: the same plus nDTW/SDTW (Ilharco et al.'s ``dtw.py`` recurrence) and CLS
  (Jain et al.'s ``cls.py``) per item on the networkx distances.

Two stages are timed apart for both sides: I/O (reading the episode, results and
connectivity files and building the graphs) and compute (all-pairs shortest paths, which the
lingonav runs recompute on fresh graphs, and the metrics). lingonav's all-metrics compute
includes 95% bootstrap intervals (1,000 resamples) for every metric. Both implementations
must agree on every mean. Targets: all metrics in under 1 s, and the R2R metrics at least
5x faster to compute than the networkx evaluation. Run: ``.venv/bin/python benchmarks/eval_bench.py``.
"""

from __future__ import annotations

import gc
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import networkx as nx
import numpy as np
import scipy
from rich.console import Console
from rich.table import Table

from lingonav.datasets.formats.mp3d import load_connectivity_dir
from r2r_eval_networkx import Evaluation, load_nav_graphs  # the same baseline the whole-process bench runs
from lingonav.datasets.formats.r2r import (
    episodes_from_trajectories,
    load_r2r_episodes,
    load_r2r_results,
    write_r2r_episodes,
)
from lingonav.evaluation import metrics as M
from lingonav.evaluation.r2r import R2REvalConfig, evaluate_r2r

DATA = Path(os.environ.get("LINGONAV_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))) / "mp3d"
CONN = DATA / "connectivity"
RESULTS = DATA / "val_unseen_shortest_agent.json"
OUT = Path(__file__).resolve().parent / "results" / "eval_bench.json"
ERROR_MARGIN = 3.0


# --- the networkx baseline, following the official scripts (benchmarks/r2r_eval_networkx.py) ---
def nx_load_nav_graphs(scans: list[str]) -> dict[str, nx.Graph]:
    """Graphs as ``tasks/R2R/utils.py`` ``load_nav_graphs`` builds them."""
    return load_nav_graphs(scans, str(CONN))


# --- timing -----------------------------------------------------------------------------------
def timed(fn, repeats: int) -> tuple[float, object]:
    """Best wall time of ``repeats`` calls (the least-disturbed run) and the last result.

    The garbage collector is paused while timing, as ``timeit`` does, for both sides alike.
    """
    best, out = math.inf, None
    for _ in range(repeats):
        gc.collect()
        gc.disable()
        try:
            t0 = time.perf_counter()
            out = fn()
            best = min(best, time.perf_counter() - t0)
        finally:
            gc.enable()
    return best, out


def main() -> int:
    console = Console()
    if not RESULTS.exists():
        console.print(f"[red]missing {RESULTS}; set LINGONAV_DATA[/]")
        return 1
    tmp = Path(tempfile.mkdtemp(prefix="eval_bench_"))
    # Build the R2R episode file the evaluation reads (the val_unseen episodes are not shipped).
    all_graphs = load_connectivity_dir(CONN)
    episodes_file = tmp / "R2R_val_unseen.json"
    write_r2r_episodes(episodes_from_trajectories(load_r2r_results(RESULTS), all_graphs), episodes_file)
    del all_graphs

    # Compile (or load from numba's cache) the DTW kernel once; reported, not in the timings.
    t0 = time.perf_counter()
    M.dtw([[0.0]])
    jit_s = time.perf_counter() - t0

    cfg = R2REvalConfig()  # official conventions, 1,000 bootstrap resamples
    reps, nx_reps = 7, 3

    # I/O: read the episode and results files and build the scans' graphs.
    def ours_io():
        episodes, results = load_r2r_episodes(episodes_file), load_r2r_results(RESULTS)
        return episodes, results, load_connectivity_dir(CONN, scans=sorted({e.scan for e in episodes}))

    def nx_io():
        with open(episodes_file) as f:
            items = json.load(f)
        with open(RESULTS) as f:
            results = json.load(f)
        return items, results, nx_load_nav_graphs(sorted({item["scan"] for item in items}))

    t_io, (episodes, results, graphs) = timed(ours_io, reps)
    t_nx_io, (items, nx_results, nx_graphs) = timed(nx_io, nx_reps)

    # Compute: all-pairs shortest paths and the metrics. Each lingonav run gets fresh graphs so
    # the cached all-pairs matrices are recomputed every time, as networkx recomputes its own.
    fresh = [load_connectivity_dir(CONN, scans=sorted(graphs)) for _ in range(2 * reps)]

    def ours_compute(intervals: bool):
        g = fresh.pop()
        for graph in g.values():
            graph.distances  # noqa: B018 - all-pairs Dijkstra (SciPy), cached on the graph
        ev = evaluate_r2r(episodes, results, g, cfg, intervals=intervals)
        return ev, ev.means()

    t_r2r, (evaluation, _) = timed(lambda: ours_compute(False), reps)
    t_all, (evaluation, _) = timed(lambda: ours_compute(True), reps)
    assert evaluation.complete and len(evaluation.instr_ids) == 2349

    def nx_compute(fidelity: bool):
        return Evaluation(items, nx_graphs, fidelity=fidelity).score(nx_results)

    t_nx_r2r, nx_summary_r2r = timed(lambda: nx_compute(False), nx_reps)
    t_nx_all, nx_summary_all = timed(lambda: nx_compute(True), nx_reps)

    # Same numbers from both implementations.
    ours_means = evaluation.means()
    max_diff = max(abs(ours_means[k] - v) for k, v in nx_summary_all.items())

    table = Table(title="R2R evaluation of 2,349 val_unseen shortest-agent trajectories (best of runs)")
    for col, just in (("stage", "left"), ("lingonav s", "right"), ("networkx official s", "right"), ("speed-up", "right")):
        table.add_column(col, justify=just)
    rows = [
        ("compute: R2R metrics, means (lingonav: all metrics, no CIs)", t_r2r, t_nx_r2r),
        ("compute: all metrics (+ nDTW, SDTW, CLS; lingonav + 95% CIs)", t_all, t_nx_all),
        ("I/O: read episodes, results, connectivity", t_io, t_nx_io),
        ("end to end: R2R metrics", t_io + t_r2r, t_nx_io + t_nx_r2r),
        ("end to end: all metrics", t_io + t_all, t_nx_io + t_nx_all),
    ]
    for name, a, b in rows:
        table.add_row(name, f"{a:.4f}", f"{b:.4f}", f"{b / a:.1f}x")
    console.print(table)
    targets = {
        "all_metrics_compute_under_1s": t_all < 1.0,
        "all_metrics_end_to_end_under_1s": t_io + t_all < 1.0,
        "r2r_metrics_compute_5x_faster_than_networkx": t_nx_r2r / t_r2r >= 5.0,
    }
    console.print(f"numba DTW kernel warm-up (excluded): {jit_s:.3f} s; "
                  f"max |lingonav - networkx| over the means: {max_diff:.2e}")
    console.print("targets: " + ", ".join(f"{k} = {'met' if v else 'NOT met'}" for k, v in targets.items()))

    report = {
        "benchmark": "eval_bench",
        "description": __doc__.strip().splitlines()[0],
        "trajectories": len(evaluation.instr_ids),
        "episodes": len(episodes),
        "scans": len(graphs),
        "nodes": sum(len(g) for g in graphs.values()),
        "seconds": {
            "lingonav_compute_r2r": t_r2r,
            "lingonav_compute_all_with_ci": t_all,
            "lingonav_io": t_io,
            "networkx_compute_r2r": t_nx_r2r,
            "networkx_compute_all": t_nx_all,
            "networkx_io": t_nx_io,
            "numba_warmup_excluded": jit_s,
        },
        "speedup": {
            "compute_r2r": t_nx_r2r / t_r2r,
            "compute_all": t_nx_all / t_all,
            "io": t_nx_io / t_io,
            "end_to_end_r2r": (t_nx_io + t_nx_r2r) / (t_io + t_r2r),
            "end_to_end_all": (t_nx_io + t_nx_all) / (t_io + t_all),
        },
        "targets": targets,
        "summary_lingonav": {k: s.to_dict() for k, s in evaluation.summary.items()},
        "summary_networkx": nx_summary_all,
        "max_abs_diff_of_means": max_diff,
        "repeats": {"lingonav": reps, "networkx": nx_reps, "statistic": "min"},
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "networkx": nx.__version__,
            "numba": __import__("numba").__version__,
        },
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=1) + "\n")
    console.print(f"wrote {OUT}")
    return 0 if all(targets.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
