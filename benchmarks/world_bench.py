"""World benchmark: procedural house throughput, and all-pairs shortest paths on real graphs.

Run: ``.venv/bin/python benchmarks/world_bench.py [--quick]``. Prints a table and writes
``benchmarks/results/world_bench.json``.

- Houses per second on one core (BLAS/OpenMP/Numba pinned to one thread below) for 4-, 8- and
  16-room houses, navigation graph included, against the 100 houses/s target for 8 rooms;
  the same without the graph shows what the graph costs.
- All-pairs shortest paths (``NavGraph.distances``, SciPy Dijkstra) over the 90 Matterport3D
  connectivity graphs, on fresh graphs (no cache), against
  ``networkx.all_pairs_dijkstra_path_length`` on the same graphs in the same run (best of
  three for each), with a check that both give the same distances.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from lingonav.datasets.formats.mp3d import load_connectivity_dir  # noqa: E402
from lingonav.world.house import generate_house  # noqa: E402
from lingonav.world.navgraph import NavGraph  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONNECTIVITY = Path(os.environ.get("LINGONAV_MP3D_CONNECTIVITY", str(Path(__file__).resolve().parents[2] / "shared" / "data" / "mp3d" / "connectivity")))
HOUSE_TARGET = 100.0  # houses/s for 8-room houses, one core
APSP_TARGET = 20.0  # speed-up over networkx


def bench_houses(rooms: int, n: int, navgraph: bool = True) -> dict:
    for s in range(3):  # warm-up (imports, caches)
        generate_house(10_000 + s, rooms=rooms, navgraph=navgraph)
    objects = viewpoints = 0
    t0 = time.perf_counter()
    for s in range(n):
        sc = generate_house(s, rooms=rooms, navgraph=navgraph)
        objects += len(sc.objects)
        viewpoints += 0 if sc.navgraph is None else len(sc.navgraph)
    dt = time.perf_counter() - t0
    return {
        "rooms": rooms,
        "navgraph": navgraph,
        "houses": n,
        "seconds": dt,
        "houses_per_s": n / dt,
        "ms_per_house": 1000 * dt / n,
        "mean_objects": objects / n,
        "mean_viewpoints": viewpoints / n,
    }


def _fresh(graphs: dict[str, NavGraph]) -> list[NavGraph]:
    """Copies without cached shortest paths (built outside the timed region)."""
    out = []
    for g in graphs.values():
        coo = g.adjacency.tocoo()
        out.append(NavGraph(g.node_ids, g.positions, np.stack([coo.row, coo.col], 1), coo.data))
    return out


def bench_apsp(repeats: int) -> dict:
    import networkx as nx

    graphs = load_connectivity_dir(CONNECTIVITY)
    nx_graphs = [g.to_networkx() for g in graphs.values()]
    scipy_times, nx_times = [], []
    for _ in range(repeats):
        fresh = _fresh(graphs)
        t0 = time.perf_counter()
        dists = [g.distances for g in fresh]
        scipy_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = [dict(nx.all_pairs_dijkstra_path_length(h)) for h in nx_graphs]
        nx_times.append(time.perf_counter() - t0)
    # Same answers (unreachable pairs are absent from networkx's dicts, inf in ours).
    worst = 0.0
    for g, d, r in zip(graphs.values(), dists, ref):
        for i, a in enumerate(g.node_ids):
            row = np.array([r[a].get(b, np.inf) for b in g.node_ids])
            same_inf = np.isinf(row) == np.isinf(d[i])
            assert same_inf.all(), f"reachability differs in {g.meta.get('scan')}"
            fin = np.isfinite(row)
            if fin.any():
                worst = max(worst, float(np.abs(row[fin] - d[i][fin]).max()))
    nodes = [len(g) for g in graphs.values()]
    best_sp, best_nx = min(scipy_times), min(nx_times)
    return {
        "graphs": len(graphs),
        "nodes_total": int(sum(nodes)),
        "nodes_max": int(max(nodes)),
        "edges_total": int(sum(g.num_edges for g in graphs.values())),
        "scipy_seconds": best_sp,
        "networkx_seconds": best_nx,
        "speedup": best_nx / best_sp,
        "repeats": repeats,
        "max_abs_difference_m": worst,
        "networkx_version": nx.__version__,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer houses (a smoke run)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "world_bench.json")
    args = ap.parse_args(argv)
    scale = 0.2 if args.quick else 1.0
    counts = {4: 400, 8: 300, 16: 100}
    houses = [bench_houses(r, max(10, int(n * scale))) for r, n in counts.items()]
    no_graph = bench_houses(8, max(10, int(300 * scale)), navgraph=False)
    apsp = bench_apsp(repeats=1 if args.quick else 3)

    console = Console()
    t = Table(title="lingonav world benchmark (one core)")
    for col in ("measurement", "value", "baseline", "ratio"):
        t.add_column(col, justify="right" if col != "measurement" else "left")
    eight = next(h for h in houses if h["rooms"] == 8)
    for h in houses:
        ratio = f"{h['houses_per_s'] / HOUSE_TARGET:.2f}x target" if h["rooms"] == 8 else ""
        t.add_row(
            f"{h['rooms']}-room houses/s (with navgraph; {h['mean_objects']:.0f} objects, {h['mean_viewpoints']:.0f} viewpoints)",
            f"{h['houses_per_s']:.1f}  ({h['ms_per_house']:.2f} ms)",
            f"{HOUSE_TARGET:.0f}/s target" if h["rooms"] == 8 else "",
            ratio,
        )
    t.add_row(
        "8-room houses/s without navgraph",
        f"{no_graph['houses_per_s']:.1f}  ({no_graph['ms_per_house']:.2f} ms)",
        f"{eight['houses_per_s']:.1f}/s with",
        f"navgraph = {100 * (1 - no_graph['ms_per_house'] / eight['ms_per_house']):.0f}% of time",
    )
    t.add_row(
        f"APSP over {apsp['graphs']} MP3D graphs ({apsp['nodes_total']} nodes), NavGraph.distances",
        f"{1000 * apsp['scipy_seconds']:.1f} ms",
        f"networkx {1000 * apsp['networkx_seconds']:.1f} ms",
        f"{apsp['speedup']:.1f}x (target {APSP_TARGET:.0f}x)",
    )
    console.print(t)
    console.print(f"max |scipy - networkx| = {apsp['max_abs_difference_m']:.2e} m")

    result = {
        "benchmark": "world_bench",
        "machine": {
            "cpu_count": os.cpu_count(),
            "threads": {v: os.environ[v] for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")},
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "scipy": scipy.__version__,
        },
        "quick": args.quick,
        "houses": houses,
        "houses_without_navgraph": no_graph,
        "house_target_per_s": HOUSE_TARGET,
        "house_target_met": eight["houses_per_s"] >= HOUSE_TARGET,
        "apsp": apsp,
        "apsp_target_speedup": APSP_TARGET,
        "apsp_target_met": apsp["speedup"] >= APSP_TARGET,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    console.print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
