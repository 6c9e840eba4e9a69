"""Throughput of the batched simulators.

GraphSim: agent-steps per second for B = 1, 64, 1024 agents on real Matterport3D connectivity
graphs, random candidate moves (the random draws are precomputed; each step maps them onto
the agents' candidate counts, untimed), against two per-agent plain Python loops doing
exactly the same walk (same candidate order, heading and path-length updates):

- ``table loop`` (the fair baseline): neighbour tables precomputed once per graph (each
  node's neighbours with their absolute headings, sorted, as Python lists); a step computes
  the relative headings by subtraction (no trigonometry), sorts the few candidates and moves.
- ``networkx loop`` (the earlier baseline): neighbours from a networkx graph, ``atan2`` of the
  positions recomputed every step.

Two measurements each: ``step`` alone, and ``step + observations``, where after every step
each agent's padded candidate table (node indices, relative headings, distances, mask; what
``GraphSim.candidate_arrays`` gives, here into preallocated buffers) is produced too (the
loops build padded Python lists and make the four numpy arrays from them). GraphSim and the
baselines alternate within each trial (GraphSim, table, networkx, ...), ``--trials`` times;
rows give the best and the median rate of each and the speed-ups (median of the per-trial
ratios, and the ratio of the best rates). Every walk must end on the same nodes, and the
observations must be equal; the script checks both.

GridSim: agent-steps per second for B = 1, 64, 1024 on a house scene (no rendering), random
FORWARD / TURN actions with sliding collisions, with the ratio to B = 1 (the batch sizes
alternate within each trial).

Run: ``.venv/bin/python benchmarks/graphsim_bench.py [--quick] [--trials N]``; writes
``benchmarks/results/graphsim_bench.json`` (``--out`` elsewhere).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import networkx as nx
import numba
import numpy as np
import scipy
from rich.console import Console
from rich.table import Table

from lingonav.datasets.formats.mp3d import load_connectivity
from lingonav.sim.graph_sim import BEHIND_TOLERANCE, GraphSim, wrap_to_2pi
from lingonav.sim.grid_sim import GridAction, GridSim, GridSimConfig
from lingonav.world.geodesic import traversable_mask
from lingonav.world.navgraph import NavGraph
from lingonav.world.scene import FREE, WALL, Scene

# The shared test data as tests/shared_data.py finds it: $LINGONAV_SHARED_DATA, beside the repository, /work/shared/data.
_DATA = Path(os.environ.get("LINGONAV_SHARED_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data")))
if not _DATA.is_dir():
    _DATA = Path("/work/shared/data")
CONNECTIVITY = _DATA / "mp3d" / "connectivity"
RESULTS = Path(__file__).resolve().parent / "results" / "graphsim_bench.json"
NUM_SCANS = 10
BATCHES = (1, 64, 1024)
SEED = 0
TWO_PI = 2.0 * math.pi
#: Steps per trial and scan: GraphSim, and the (slower) Python baselines.
STEPS_SIM = {1: 2000, 64: 400, 1024: 100}
STEPS_BASE = {1: 2000, 64: 100, 1024: 10}
QUICK_DIVISOR = 50


# --- GraphSim ------------------------------------------------------------------------------
class PyTables:
    """The fair baseline's precomputed neighbour tables, in plain Python: per node a list of
    ``(absolute heading, neighbour id, neighbour index, edge length)`` sorted by heading, then
    id (the headings computed once, as GraphSim's tables, with numpy's ``arctan2``)."""

    def __init__(self, graph: NavGraph) -> None:
        adj = graph.adjacency
        ids = graph.node_ids
        self.rows: list[list[tuple[float, str, int, float]]] = []
        for i in range(len(graph)):
            nbrs = adj.indices[adj.indptr[i] : adj.indptr[i + 1]]
            weights = adj.data[adj.indptr[i] : adj.indptr[i + 1]]
            delta = graph.positions[nbrs] - graph.positions[i]
            heading = wrap_to_2pi(np.arctan2(delta[:, 0], delta[:, 1]))
            self.rows.append(sorted(
                (float(h), ids[j], int(j), float(w)) for h, j, w in zip(heading, nbrs, weights)))  # fmt: skip
        self.width = max(1, max(len(r) for r in self.rows))


def _ordered(row: list[tuple[float, str, int, float]], h: float) -> list[tuple[float, str, int, float, float]]:
    """One agent's candidates, in GraphSim's order: ``(rel heading, id, index, absolute, length)``."""
    cands = []
    for absolute, nid, j, w in row:
        rel = absolute - h
        if rel > math.pi:
            rel -= TWO_PI
        elif rel <= -math.pi:
            rel += TWO_PI
        if abs(rel) >= math.pi - BEHIND_TOLERANCE:  # GraphSim's rule: behind is +pi
            rel = math.pi
        cands.append((rel, nid, j, absolute, w))
    cands.sort()
    return cands


def table_walk(tables: PyTables, starts: np.ndarray, headings: np.ndarray, draws: np.ndarray, observe: bool):
    """The fair baseline: one agent at a time over :class:`PyTables`. Returns the final node
    indices, the last observations (or ``None``) and the seconds spent stepping (and observing)."""
    rows = tables.rows
    nodes = [int(n) for n in starts]
    head = [float(h) for h in headings]
    length = [0.0] * len(nodes)
    k = tables.width
    obs = None
    elapsed = 0.0
    for row in draws:
        ks = [int(d) % len(rows[n]) for d, n in zip(row, nodes)]
        t0 = time.perf_counter()
        for i in range(len(nodes)):
            _, _, j, absolute, w = _ordered(rows[nodes[i]], head[i])[ks[i]]
            nodes[i] = j
            head[i] = absolute
            length[i] += w
        if observe:
            idx, rel, dist, mask = [], [], [], []
            for i in range(len(nodes)):
                cands = _ordered(rows[nodes[i]], head[i])
                pad = k - len(cands)
                idx.append([c[2] for c in cands] + [-1] * pad)
                rel.append([c[0] for c in cands] + [0.0] * pad)
                dist.append([c[4] for c in cands] + [0.0] * pad)
                mask.append([True] * len(cands) + [False] * pad)
            obs = (np.array(idx, dtype=np.int64), np.array(rel), np.array(dist), np.array(mask, dtype=bool))
        elapsed += time.perf_counter() - t0
    return nodes, obs, elapsed


def networkx_walk(
    g: nx.DiGraph, pos: dict[str, np.ndarray], starts: list[str], headings: np.ndarray, draws: np.ndarray
) -> tuple[list[str], float]:
    """The earlier baseline: one agent at a time, neighbours from networkx, ``atan2`` every
    step, candidates sorted by relative heading then id, move to candidate ``draw % degree``.
    Returns the final nodes and the seconds spent stepping (mapping the draws onto candidate
    indices is not timed, as for GraphSim)."""
    nodes = list(starts)
    head = [float(h) for h in headings]
    length = [0.0] * len(nodes)
    elapsed = 0.0
    for row in draws:
        ks = [int(d) % len(g[n]) for d, n in zip(row, nodes)]
        t0 = time.perf_counter()
        for i in range(len(nodes)):
            here = nodes[i]
            p = pos[here]
            cands = []
            for nb, attrs in g[here].items():
                q = pos[nb]
                absolute = math.atan2(q[0] - p[0], q[1] - p[1]) % TWO_PI
                rel = math.pi - (math.pi - (absolute - head[i])) % TWO_PI
                if abs(rel) >= math.pi - BEHIND_TOLERANCE:  # GraphSim's rule: behind is +pi
                    rel = math.pi
                cands.append((rel, nb, absolute, attrs["weight"]))
            cands.sort()
            _, nb, absolute, w = cands[ks[i]]
            nodes[i] = nb
            head[i] = absolute
            length[i] += w
        elapsed += time.perf_counter() - t0
    return nodes, elapsed


def graphsim_walk(graph: NavGraph, starts: np.ndarray, headings: np.ndarray, draws: np.ndarray, observe: bool):
    """GraphSim doing the same walk; returns the final node indices, the last observations
    (``candidate_arrays`` into buffers allocated once, or ``None``) and the seconds in ``step``
    (and ``candidate_arrays``)."""
    sim = GraphSim(graph, len(starts))
    sim.reset(starts, headings)
    buffers = sim.candidate_buffers()
    obs = None
    elapsed = 0.0
    for row in draws:
        actions = row % sim.num_candidates
        t0 = time.perf_counter()
        sim.step(actions)
        if observe:
            obs = sim.candidate_arrays(out=buffers)
        elapsed += time.perf_counter() - t0
    return sim.nodes.tolist(), obs, elapsed


def _same_obs(a, b, width: int) -> bool:
    """GraphSim's tables (K = the graph's max degree) equal the baseline's (K = ``width``)."""
    return all(np.array_equal(x[:, : width], y[:, : x.shape[1]]) for x, y in zip(a, b))


def _stats(rates: list[float]) -> dict:
    return {"best": max(rates), "median": statistics.median(rates)}


def bench_graphsim(graphs: dict[str, NavGraph], console: Console, trials: int, quick: bool) -> list[dict]:
    rows = []
    rng = np.random.default_rng(SEED)
    first = next(iter(graphs.values()))
    graphsim_walk(first, np.zeros(4, dtype=np.int64), np.zeros(4), np.zeros((3, 4), dtype=np.int64), True)  # JIT warm-up
    prepared = []
    for graph in graphs.values():
        GraphSim(graph, 1)  # build the per-graph tables outside the timing
        g = graph.to_networkx()
        pos = {nid: graph.positions[i] for i, nid in enumerate(graph.node_ids)}
        prepared.append((graph, PyTables(graph), g, pos))
    for b in BATCHES:
        # Enough steps for stable timings, few enough that the Python baselines stay short.
        steps_sim = max(2, STEPS_SIM[b] // QUICK_DIVISOR) if quick else STEPS_SIM[b]
        steps_base = max(2, STEPS_BASE[b] // QUICK_DIVISOR) if quick else STEPS_BASE[b]
        walks = []
        for graph, _, _, _ in prepared:
            starts = rng.integers(0, len(graph), b)
            heads = rng.uniform(0, 2 * np.pi, b)
            walks.append((starts, heads, rng.integers(0, 1 << 30, (steps_sim, b))))
        kinds = ("graphsim_step", "table_step", "networkx_step", "graphsim_obs", "table_obs")
        rates: dict[str, list[float]] = {k: [] for k in kinds}
        identical = same_obs = True
        for _ in range(trials):
            t = dict.fromkeys(kinds, 0.0)
            for (graph, pt, g, pos), (starts, heads, draws) in zip(prepared, walks):
                _, _, dt = graphsim_walk(graph, starts, heads, draws, False)
                t["graphsim_step"] += dt
                end_tab, _, dt = table_walk(pt, starts, heads, draws[:steps_base], False)
                t["table_step"] += dt
                ids = [graph.node_ids[i] for i in starts]
                end_nx, dt = networkx_walk(g, pos, ids, heads, draws[:steps_base])
                t["networkx_step"] += dt
                _, _, dt = graphsim_walk(graph, starts, heads, draws, True)
                t["graphsim_obs"] += dt
                end_tab_obs, obs_tab, dt = table_walk(pt, starts, heads, draws[:steps_base], True)
                t["table_obs"] += dt
                # Same walk: the baselines end where GraphSim ends after the same draws, and see the same.
                end_check, obs_check, _ = graphsim_walk(graph, starts, heads, draws[:steps_base], True)
                identical &= end_check == end_tab == end_tab_obs == [graph.index(n) for n in end_nx]
                same_obs &= _same_obs(obs_check, obs_tab, pt.width)
            for kind in kinds:
                n = steps_sim if kind.startswith("graphsim") else steps_base
                rates[kind].append(n * b * len(prepared) / t[kind])
        ratio = {
            "step_vs_table": [x / y for x, y in zip(rates["graphsim_step"], rates["table_step"])],
            "step_vs_networkx": [x / y for x, y in zip(rates["graphsim_step"], rates["networkx_step"])],
            "obs_vs_table": [x / y for x, y in zip(rates["graphsim_obs"], rates["table_obs"])],
        }
        st = {k: _stats(v) for k, v in rates.items()}
        row = {
            "batch": b,
            "graphsim_agent_steps_per_s": st["graphsim_step"]["best"],
            "networkx_loop_agent_steps_per_s": st["networkx_step"]["best"],
            "speedup": st["graphsim_step"]["best"] / st["networkx_step"]["best"],
            "table_loop_agent_steps_per_s": st["table_step"]["best"],
            "speedup_vs_table_loop": statistics.median(ratio["step_vs_table"]),
            "speedup_vs_table_loop_of_best": st["graphsim_step"]["best"] / st["table_step"]["best"],
            "speedup_vs_networkx_loop": statistics.median(ratio["step_vs_networkx"]),
            "graphsim_step_obs_agent_steps_per_s": st["graphsim_obs"]["best"],
            "table_loop_step_obs_agent_steps_per_s": st["table_obs"]["best"],
            "step_obs_speedup_vs_table_loop": statistics.median(ratio["obs_vs_table"]),
            "step_obs_speedup_vs_table_loop_of_best": st["graphsim_obs"]["best"] / st["table_obs"]["best"],
            "rates": st,
            "per_trial_rates": rates,
            "graphsim_agent_steps_per_trial": int(steps_sim * b * len(prepared)),
            "baseline_agent_steps_per_trial": int(steps_base * b * len(prepared)),
            "same_end_nodes": bool(identical),
            "same_observations": bool(same_obs),
        }
        rows.append(row)
        console.log(
            f"GraphSim B={b}: {row['graphsim_agent_steps_per_s']:,.0f} agent-steps/s; step {row['speedup_vs_table_loop']:.1f}x "
            f"the table loop ({row['speedup_vs_networkx_loop']:.1f}x networkx), step + observations "
            f"{row['step_obs_speedup_vs_table_loop']:.1f}x the table loop"
        )
    return rows


# --- GridSim -------------------------------------------------------------------------------
def bench_house() -> Scene:
    """The procedural house when the generator is available, else a hand-built 16 m x 12 m
    house of 4 x 3 rooms joined by 1 m doors (0.05 m cells)."""
    try:
        from lingonav.world.house import generate_house  # type: ignore[import-not-found]

        return generate_house(seed=SEED)
    except ImportError:
        pass
    res, rw, rh, nx_rooms, ny_rooms = 0.05, 80, 80, 4, 3
    h, w = rh * ny_rooms + 2, rw * nx_rooms + 2
    occ = np.full((h, w), FREE, dtype=np.uint8)
    room_ids = np.full((h, w), -1, dtype=np.int16)
    for j in range(ny_rooms):
        for i in range(nx_rooms):
            room_ids[1 + j * rh : 1 + (j + 1) * rh, 1 + i * rw : 1 + (i + 1) * rw] = j * nx_rooms + i
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = WALL
    for i in range(1, nx_rooms):
        occ[:, i * rw - 1 : i * rw + 2] = WALL
        for j in range(ny_rooms):
            occ[j * rh + 30 : j * rh + 50, i * rw - 1 : i * rw + 2] = FREE
    for j in range(1, ny_rooms):
        occ[j * rh - 1 : j * rh + 2, :] = WALL
        for i in range(nx_rooms):
            occ[j * rh - 1 : j * rh + 2, i * rw + 30 : i * rw + 50] = FREE
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = WALL
    room_ids[occ == WALL] = -1
    return Scene("bench_house_4x3", "house", res, (0.0, 0.0), occ, room_ids)


def bench_gridsim(scene: Scene, console: Console, trials: int, quick: bool) -> list[dict]:
    cfg = GridSimConfig(collision="slide")
    mask = traversable_mask(scene, cfg.agent_radius)
    rr, cc = np.nonzero(mask)
    rng = np.random.default_rng(SEED)
    # Warm up (numba compilation) outside the timing.
    warm = GridSim(scene, 1, cfg)
    x, y = scene.cell_to_world(rr[0], cc[0])
    warm.reset([[x, y]], [0.0])
    warm.step(np.array([GridAction.FORWARD]))
    setups = {}
    for b in BATCHES:
        steps = {1: 5000, 64: 1000, 1024: 200}[b]
        steps = max(2, steps // QUICK_DIVISOR) if quick else steps
        k = rng.choice(len(rr), size=b)
        x, y = scene.cell_to_world(rr[k], cc[k])
        start = (np.stack([x, y], axis=1), rng.uniform(0, 2 * np.pi, b))
        actions = rng.choice(
            [GridAction.FORWARD, GridAction.TURN_LEFT, GridAction.TURN_RIGHT], p=[0.7, 0.15, 0.15], size=(steps, b)
        ).astype(np.int64)
        setups[b] = (steps, start, actions)
    rates: dict[int, list[float]] = {b: [] for b in BATCHES}
    collided = dict.fromkeys(BATCHES, 0)
    for _ in range(trials):  # the batch sizes alternate within each trial
        for b in BATCHES:
            steps, start, actions = setups[b]
            sim = GridSim(scene, b, cfg)
            sim.reset(*start)
            hits = 0
            t0 = time.perf_counter()
            for a in actions:
                hits += int(sim.step(a).collided.sum())
            elapsed = time.perf_counter() - t0  # includes the small collided.sum() per step
            rates[b].append(steps * b / elapsed)
            collided[b] = hits
    rows = []
    for b in BATCHES:
        steps = setups[b][0]
        ratios = [r / r1 for r, r1 in zip(rates[b], rates[1])]
        rows.append(
            {
                "batch": b,
                "gridsim_agent_steps_per_s": max(rates[b]),
                "gridsim_agent_steps_per_s_median": statistics.median(rates[b]),
                "ratio_to_batch_1": statistics.median(ratios),
                "agent_steps_per_trial": steps * b,
                "collision_fraction": collided[b] / (steps * b),
                "per_trial_rates": rates[b],
            }
        )
        console.log(f"GridSim B={b}: {max(rates[b]):,.0f} agent-steps/s (best of {trials})")
    return rows


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a smoke run of a few seconds (2 scans, tiny blocks)")
    ap.add_argument("--trials", type=int, default=None, help="interleaved trials (default 5; quick 2)")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)
    trials = args.trials or (2 if args.quick else 5)
    console = Console(width=150)
    load_before = os.getloadavg()
    files = sorted(CONNECTIVITY.glob("*_connectivity.json"))[: 2 if args.quick else NUM_SCANS]
    graphs = {f.name.removesuffix("_connectivity.json"): load_connectivity(f) for f in files}
    if not graphs:
        raise SystemExit(f"graphsim_bench: no *_connectivity.json in {CONNECTIVITY} (set LINGONAV_SHARED_DATA)")
    graph_rows = bench_graphsim(graphs, console, trials, args.quick)
    scene = bench_house()
    grid_rows = bench_gridsim(scene, console, trials, args.quick)
    load_after = os.getloadavg()
    cpus = os.cpu_count() or 1
    load = max(load_before[0], load_after[0])
    loaded = load > 1.5 * cpus

    table = Table(title=f"GraphSim vs per-agent Python loops ({len(graphs)} MP3D scans, random candidate moves, {trials} trials)")
    for col in ("B", "GraphSim agent-steps/s", "table loop", "step: vs table loop", "vs networkx loop",
                "step+obs: GraphSim", "table loop", "vs table loop", "same walk"):  # fmt: skip
        table.add_column(col, justify="right")
    for r in graph_rows:
        table.add_row(
            str(r["batch"]),
            f"{r['graphsim_agent_steps_per_s']:,.0f}",
            f"{r['table_loop_agent_steps_per_s']:,.0f}",
            f"{r['speedup_vs_table_loop']:.1f}x",
            f"{r['speedup_vs_networkx_loop']:.1f}x",
            f"{r['graphsim_step_obs_agent_steps_per_s']:,.0f}",
            f"{r['table_loop_step_obs_agent_steps_per_s']:,.0f}",
            f"{r['step_obs_speedup_vs_table_loop']:.1f}x",
            "yes" if r["same_end_nodes"] and r["same_observations"] else "NO",
        )
    console.print(table)
    gtable = Table(title=f"GridSim on {scene.id} ({scene.shape[1]}x{scene.shape[0]} cells, slide collisions)")
    for col in ("B", "best agent-steps/s", "median", "vs B=1", "collided"):
        gtable.add_column(col, justify="right")
    for r in grid_rows:
        gtable.add_row(
            str(r["batch"]),
            f"{r['gridsim_agent_steps_per_s']:,.0f}",
            f"{r['gridsim_agent_steps_per_s_median']:,.0f}",
            f"{r['ratio_to_batch_1']:.1f}x",
            f"{100 * r['collision_fraction']:.1f}%",
        )
    console.print(gtable)
    if loaded:
        console.print(f"machine was loaded (load avg {load:.2f} on {cpus} cores)")

    result = {
        "benchmark": "graphsim_bench",
        "size": "quick" if args.quick else "default",
        "settings": {
            "quick": args.quick,
            "trials": trials,
            "batches": list(BATCHES),
            "scans": len(graphs),
            "seed": SEED,
            "speedups": "median of per-trial ratios (GraphSim and baselines alternate in each trial); "
            "*_of_best: ratio of the best rates",
        },
        "graphsim": {"scans": list(graphs), "rows": graph_rows, "target": ">= 2e6 agent-steps/s and >= 50x at B=1024"},
        "gridsim": {"scene": scene.id, "grid_shape": list(scene.shape), "rows": grid_rows},
        "machine": {
            "cpu_count": cpus,
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "numba": numba.__version__,
            "numba_threads": numba.get_num_threads(),
            "networkx": nx.__version__,
            "load_avg_before": list(load_before),
            "load_avg_after": list(load_after),
            "loaded": loaded,
        },
        "seed": SEED,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    console.log(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
