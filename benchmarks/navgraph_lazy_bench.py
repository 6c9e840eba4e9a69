"""City-scale shortest paths: lazy (per-source) NavGraph distances on a ~30k-node street graph.

A real Touchdown Manhattan graph has 29,641 panoramas; the all-pairs tables of such a graph
take 29,641^2 x 12 bytes = 9.8 GiB. Above ``lazy_threshold`` (default 5,000 nodes) NavGraph
answers each query with one single-source Dijkstra (the same compiled kernel as the all-pairs
path) and an LRU cache of source rows.

The graph: a street-like procedural city, ``53 x 53`` jittered intersections joined by
avenue/street segments, each segment a chain of 5 intermediate panoramas about 12-16 m apart
(as Street View panoramas are), 3% of the segments deleted and 10% one-way; about 29.5k nodes.

Measured, each in a fresh subprocess so that peak RSS (``resource.getrusage(...).ru_maxrss``)
belongs to that run alone:

* ``lazy``: 50 random distance queries (50 distinct random sources) on the 30k graph, with
  the time of the first query (it loads the compiled kernel from numba's cache) and the rest;
  the same 50 queries with ``scipy.sparse.csgraph.dijkstra(indices=source)`` as a library
  cross-check (distances must agree);
* ``eager``: the all-pairs table on a ~5k-node graph from the same generator (the largest that
  default settings still compute eagerly), and the same 50 lazy queries on that graph, for the
  ratio and to check the lazy answers equal the table entries.

Targets: 50 queries in < 30 s and < 1.5 GiB peak RSS on the 30k graph.

Run: ``.venv/bin/python benchmarks/navgraph_lazy_bench.py``; writes
``benchmarks/results/navgraph_lazy_bench.json``.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "navgraph_lazy_bench.json"
SEED = 0
QUERIES = 50
BIG = 53  # intersections per side: ~29.5k nodes
SMALL = 22  # ~5k nodes
CHAIN = 5  # intermediate panoramas per segment
TARGET_SECONDS = 30.0
TARGET_RSS_GIB = 1.5


def street_city(side: int, seed: int):  # -> NavGraph
    """The benchmark's street-like graph (see the module docstring)."""
    from lingonav.world.navgraph import NavGraph

    rng = np.random.default_rng([seed, side])
    block_x, block_y = 80.0, 70.0
    gx, gy = np.meshgrid(np.arange(side) * block_x, np.arange(side) * block_y, indexing="ij")
    inter = np.stack([gx.ravel(), gy.ravel()], 1) + rng.uniform(-6, 6, (side * side, 2))
    positions = [p for p in inter]
    edges: list[tuple[int, int]] = []
    for i in range(side):
        for j in range(side):
            a = i * side + j
            for di, dj in ((1, 0), (0, 1)):
                if i + di >= side or j + dj >= side or rng.random() < 0.03:
                    continue
                b = (i + di) * side + (j + dj)
                one_way = rng.random() < 0.10
                prev = a
                for k in range(1, CHAIN + 1):
                    t = k / (CHAIN + 1)
                    p = (1 - t) * inter[a] + t * inter[b] + rng.uniform(-1.5, 1.5, 2)
                    positions.append(p)
                    cur = len(positions) - 1
                    edges.append((prev, cur))
                    if not one_way:
                        edges.append((cur, prev))
                    prev = cur
                edges.append((prev, b))
                if not one_way:
                    edges.append((b, prev))
    pos = np.zeros((len(positions), 3))
    pos[:, :2] = np.asarray(positions)
    ids = [f"pano{k:06d}" for k in range(len(positions))]
    return NavGraph(ids, pos, edges, meta={"source": f"street_city_{side}"})


def _rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux


def child_lazy() -> dict:
    from scipy.sparse.csgraph import dijkstra

    t0 = time.perf_counter()
    g = street_city(BIG, SEED)
    build_s = time.perf_counter() - t0
    rss_after_build = _rss_gib()
    rng = np.random.default_rng(SEED)
    sources = rng.choice(len(g), size=QUERIES, replace=False)
    targets = rng.integers(len(g), size=QUERIES)
    ids = g.node_ids
    times = []
    answers = []
    for s, t in zip(sources.tolist(), targets.tolist()):
        q0 = time.perf_counter()
        answers.append(g.distance(ids[s], ids[t]))
        times.append(time.perf_counter() - q0)
    assert g.is_lazy and g._dist is None, "the lazy path must not build the all-pairs table"
    t0 = time.perf_counter()
    ref = [float(dijkstra(g.adjacency, directed=True, indices=s)[t]) for s, t in zip(sources.tolist(), targets.tolist())]
    scipy_s = time.perf_counter() - t0
    a, r = np.asarray(answers), np.asarray(ref)
    same = bool(np.array_equal(np.isinf(a), np.isinf(r)) and np.allclose(a[np.isfinite(a)], r[np.isfinite(r)], rtol=1e-12, atol=1e-9))
    # The same 50 queries again: all from the LRU cache.
    t0 = time.perf_counter()
    for s, t in zip(sources.tolist(), targets.tolist()):
        g.distance(ids[s], ids[t])
    cached_s = time.perf_counter() - t0
    return {
        "nodes": len(g),
        "directed_edges": g.num_edges,
        "build_graph_s": build_s,
        "queries": QUERIES,
        "queries_total_s": float(sum(times)),
        "first_query_s": times[0],
        "median_query_s": float(np.median(times)),
        "cached_repeat_total_s": cached_s,
        "scipy_dijkstra_total_s": scipy_s,
        "same_as_scipy": same,
        "unreachable_queries": int(np.isinf(a).sum()),
        "peak_rss_after_build_gib": rss_after_build,
        "peak_rss_gib": _rss_gib(),
        "all_pairs_table_would_take_gib": len(g) ** 2 * 12 / 2**30,
    }


def child_eager() -> dict:
    t0 = time.perf_counter()
    g = street_city(SMALL, SEED)
    build_s = time.perf_counter() - t0
    rss_after_build = _rss_gib()
    assert not g.is_lazy
    rng = np.random.default_rng(SEED)
    sources = rng.choice(len(g), size=QUERIES, replace=False)
    targets = rng.integers(len(g), size=QUERIES)
    # Lazy on the same graph (threshold lowered), timed first, then the eager table.
    from lingonav.world.navgraph import NavGraph

    lazy = NavGraph(g.node_ids, g.positions, g.edge_list(), g.edge_weights(), lazy_threshold=0)
    lazy.distances_from(0)  # load the compiled kernel (numba cache), not timed
    lazy._rows.clear()
    t0 = time.perf_counter()
    lazy_answers = [float(lazy.distances_from(s)[t]) for s, t in zip(sources.tolist(), targets.tolist())]
    lazy_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    table = g.compute_all_pairs()
    eager_s = time.perf_counter() - t0
    eager_answers = [float(table[s, t]) for s, t in zip(sources.tolist(), targets.tolist())]
    return {
        "nodes": len(g),
        "directed_edges": g.num_edges,
        "build_graph_s": build_s,
        "eager_all_pairs_s": eager_s,
        "eager_table_gib": (table.nbytes + g.predecessors.nbytes) / 2**30,
        "lazy_50_queries_s": lazy_s,
        "eager_over_lazy_50": eager_s / lazy_s,
        "lazy_equals_eager": lazy_answers == eager_answers,
        "peak_rss_after_build_gib": rss_after_build,
        "peak_rss_gib": _rss_gib(),
    }


def _run_child(kind: str) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child", kind], check=True, capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "0"}
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=130)
    lazy = _run_child("lazy")
    eager = _run_child("eager")
    # Eager all-pairs Dijkstra scales as N^2 (N sources x one O(N log N) run each, near-linear
    # here): the small graph's measured time scaled by (N_big / N_small)^2, a lower bound.
    eager["eager_all_pairs_s_scaled_to_big_lower_bound"] = eager["eager_all_pairs_s"] * (lazy["nodes"] / eager["nodes"]) ** 2
    ok_time = lazy["queries_total_s"] < TARGET_SECONDS
    ok_rss = lazy["peak_rss_gib"] < TARGET_RSS_GIB
    table = Table(title="NavGraph shortest paths on street-like graphs (each row a fresh process)")
    for col in ("run", "nodes", "work", "seconds", "peak RSS GiB", "check"):
        table.add_column(col, justify="right")
    table.add_row(
        "lazy", f"{lazy['nodes']:,}", f"{QUERIES} distance queries", f"{lazy['queries_total_s']:.2f}",
        f"{lazy['peak_rss_gib']:.2f}", "same as SciPy" if lazy["same_as_scipy"] else "DIFFERS from SciPy",
    )  # fmt: skip
    table.add_row("  first query", "", "(loads the numba cache)", f"{lazy['first_query_s']:.2f}", "", "")
    table.add_row("  median query", "", "", f"{lazy['median_query_s']:.4f}", "", "")
    table.add_row("  repeat, cached", "", f"{QUERIES} queries", f"{lazy['cached_repeat_total_s']:.4f}", "", "")
    table.add_row("  SciPy dijkstra", "", f"{QUERIES} single-source runs", f"{lazy['scipy_dijkstra_total_s']:.2f}", "", "")
    table.add_row(
        "eager", f"{eager['nodes']:,}", "all-pairs table", f"{eager['eager_all_pairs_s']:.2f}", f"{eager['peak_rss_gib']:.2f}",
        f"table {eager['eager_table_gib']:.2f} GiB",
    )  # fmt: skip
    table.add_row(
        "lazy", f"{eager['nodes']:,}", f"{QUERIES} distance queries", f"{eager['lazy_50_queries_s']:.3f}", "",
        ("equals table" if eager["lazy_equals_eager"] else "DIFFERS from table") + f", eager/lazy {eager['eager_over_lazy_50']:.0f}x",
    )  # fmt: skip
    console.print(table)
    console.print(
        f"30k graph: {QUERIES} queries {lazy['queries_total_s']:.2f} s (target < {TARGET_SECONDS:.0f} s: {'met' if ok_time else 'MISSED'}), "
        f"peak RSS {lazy['peak_rss_gib']:.2f} GiB (target < {TARGET_RSS_GIB} GiB: {'met' if ok_rss else 'MISSED'}); "
        f"its all-pairs tables would take {lazy['all_pairs_table_would_take_gib']:.1f} GiB and, scaled from the "
        f"{eager['nodes']:,}-node run, at least {eager['eager_all_pairs_s_scaled_to_big_lower_bound']:.0f} s"
    )
    import numba
    import scipy

    result = {
        "benchmark": "navgraph_lazy_bench",
        "lazy_30k": lazy,
        "eager_small": eager,
        "targets": {"queries_total_s": f"< {TARGET_SECONDS}", "peak_rss_gib": f"< {TARGET_RSS_GIB}"},
        "targets_met": {"time": ok_time, "rss": ok_rss},
        "graph": {"generator": "street_city", "side_big": BIG, "side_small": SMALL, "chain": CHAIN, "seed": SEED},
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "numba": numba.__version__,
        },
        "seed": SEED,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    console.log(f"wrote {RESULTS}")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        print(json.dumps(child_lazy() if sys.argv[2] == "lazy" else child_eager()))
    else:
        main()
