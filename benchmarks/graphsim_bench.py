"""Throughput of the batched simulators.

GraphSim: agent-steps per second for B = 1, 64, 1024 agents on real Matterport3D connectivity
graphs, random candidate moves (the random draws are precomputed; each step maps them onto
the agents' candidate counts), against a per-agent Python loop over a networkx graph doing
exactly the same thing (same candidate order, heading and path-length updates) in the same
run. Both walks must end on the same nodes; the script checks that.

GridSim: agent-steps per second for B = 1, 64, 1024 on a house scene (no rendering), random
FORWARD / TURN actions with sliding collisions, with the ratio to B = 1.

Run: ``.venv/bin/python benchmarks/graphsim_bench.py``; writes
``benchmarks/results/graphsim_bench.json``.
"""

from __future__ import annotations

import json
import math
import os
import platform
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
from lingonav.sim.graph_sim import BEHIND_TOLERANCE, GraphSim
from lingonav.sim.grid_sim import GridAction, GridSim, GridSimConfig
from lingonav.world.geodesic import traversable_mask
from lingonav.world.navgraph import NavGraph
from lingonav.world.scene import FREE, WALL, Scene

CONNECTIVITY = Path(str(Path(__file__).resolve().parents[2] / "shared" / "data" / "mp3d" / "connectivity"))
RESULTS = Path(__file__).resolve().parent / "results" / "graphsim_bench.json"
NUM_SCANS = 10
BATCHES = (1, 64, 1024)
SEED = 0


# --- GraphSim ------------------------------------------------------------------------------
def networkx_walk(
    g: nx.DiGraph, pos: dict[str, np.ndarray], starts: list[str], headings: np.ndarray, draws: np.ndarray
) -> tuple[list[str], float]:
    """The baseline: one agent at a time, neighbours from networkx, candidates sorted by
    relative heading then id, move to candidate ``draw % degree``. Returns the final nodes
    and the seconds spent stepping (mapping the draws onto candidate indices is not timed,
    as for GraphSim)."""
    nodes = list(starts)
    head = [float(h) for h in headings]
    length = [0.0] * len(nodes)
    two_pi = 2.0 * math.pi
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
                absolute = math.atan2(q[0] - p[0], q[1] - p[1]) % two_pi
                rel = math.pi - (math.pi - (absolute - head[i])) % two_pi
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


def graphsim_walk(
    graph: NavGraph, starts: np.ndarray, headings: np.ndarray, draws: np.ndarray
) -> tuple[list[str], float]:
    """GraphSim doing the same walk; returns the final node ids and the seconds in ``step``."""
    sim = GraphSim(graph, len(starts))
    sim.reset(starts, headings)
    elapsed = 0.0
    for row in draws:
        actions = row % sim.num_candidates
        t0 = time.perf_counter()
        sim.step(actions)
        elapsed += time.perf_counter() - t0
    return sim.node_ids, elapsed


def bench_graphsim(graphs: dict[str, NavGraph], console: Console) -> list[dict]:
    rows = []
    rng = np.random.default_rng(SEED)
    first = next(iter(graphs.values()))
    graphsim_walk(first, np.zeros(4, dtype=np.int64), np.zeros(4), np.zeros((3, 4), dtype=np.int64))  # JIT warm-up
    for b in BATCHES:
        # Enough steps for stable timings, few enough that the Python baseline stays short.
        steps_sim = {1: 2000, 64: 400, 1024: 100}[b]
        steps_base = {1: 2000, 64: 100, 1024: 10}[b]
        sim_steps = sim_time = base_steps = base_time = 0.0
        identical = True
        for graph in graphs.values():
            starts = rng.integers(0, len(graph), b)
            heads = rng.uniform(0, 2 * np.pi, b)
            draws = rng.integers(0, 1 << 30, (steps_sim, b))
            GraphSim(graph, 1)  # build the per-graph tables outside the timing
            end_sim, t_sim = graphsim_walk(graph, starts, heads, draws)
            sim_steps += steps_sim * b
            sim_time += t_sim
            g = graph.to_networkx()
            pos = {nid: graph.positions[i] for i, nid in enumerate(graph.node_ids)}
            ids = [graph.node_ids[i] for i in starts]
            end_base, t_base = networkx_walk(g, pos, ids, heads, draws[:steps_base])
            base_steps += steps_base * b
            base_time += t_base
            # Same walk: the baseline's end nodes equal GraphSim's after the same draws.
            end_check, _ = graphsim_walk(graph, starts, heads, draws[:steps_base])
            identical &= end_check == end_base
        sim_rate = sim_steps / sim_time
        base_rate = base_steps / base_time
        rows.append(
            {
                "batch": b,
                "graphsim_agent_steps_per_s": sim_rate,
                "networkx_loop_agent_steps_per_s": base_rate,
                "speedup": sim_rate / base_rate,
                "graphsim_agent_steps": int(sim_steps),
                "baseline_agent_steps": int(base_steps),
                "same_end_nodes": bool(identical),
            }
        )
        console.log(f"GraphSim B={b}: {sim_rate:,.0f} agent-steps/s, {sim_rate / base_rate:.1f}x networkx loop")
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


def bench_gridsim(scene: Scene, console: Console) -> list[dict]:
    cfg = GridSimConfig(collision="slide")
    mask = traversable_mask(scene, cfg.agent_radius)
    rr, cc = np.nonzero(mask)
    rng = np.random.default_rng(SEED)
    # Warm up (numba compilation) outside the timing.
    warm = GridSim(scene, 1, cfg)
    x, y = scene.cell_to_world(rr[0], cc[0])
    warm.reset([[x, y]], [0.0])
    warm.step(np.array([GridAction.FORWARD]))
    rows = []
    base_rate = None
    for b in BATCHES:
        steps = {1: 5000, 64: 1000, 1024: 200}[b]
        k = rng.choice(len(rr), size=b)
        x, y = scene.cell_to_world(rr[k], cc[k])
        sim = GridSim(scene, b, cfg)
        sim.reset(np.stack([x, y], axis=1), rng.uniform(0, 2 * np.pi, b))
        actions = rng.choice(
            [GridAction.FORWARD, GridAction.TURN_LEFT, GridAction.TURN_RIGHT], p=[0.7, 0.15, 0.15], size=(steps, b)
        ).astype(np.int64)
        collided = 0
        t0 = time.perf_counter()
        for a in actions:
            collided += int(sim.step(a).collided.sum())
        elapsed = time.perf_counter() - t0  # includes the small collided.sum() per step
        rate = steps * b / elapsed
        base_rate = rate if base_rate is None else base_rate
        rows.append(
            {
                "batch": b,
                "gridsim_agent_steps_per_s": rate,
                "ratio_to_batch_1": rate / base_rate,
                "agent_steps": steps * b,
                "collision_fraction": collided / (steps * b),
            }
        )
        console.log(f"GridSim B={b}: {rate:,.0f} agent-steps/s")
    return rows


def main() -> None:
    console = Console()
    files = sorted(CONNECTIVITY.glob("*_connectivity.json"))[:NUM_SCANS]
    graphs = {f.name.removesuffix("_connectivity.json"): load_connectivity(f) for f in files}
    graph_rows = bench_graphsim(graphs, console)
    scene = bench_house()
    grid_rows = bench_gridsim(scene, console)

    table = Table(title=f"GraphSim vs per-agent networkx loop ({len(graphs)} MP3D scans, random candidate moves)")
    for col in ("B", "GraphSim agent-steps/s", "networkx loop agent-steps/s", "speed-up", "same walk"):
        table.add_column(col, justify="right")
    for r in graph_rows:
        table.add_row(
            str(r["batch"]),
            f"{r['graphsim_agent_steps_per_s']:,.0f}",
            f"{r['networkx_loop_agent_steps_per_s']:,.0f}",
            f"{r['speedup']:.1f}x",
            "yes" if r["same_end_nodes"] else "NO",
        )
    console.print(table)
    gtable = Table(title=f"GridSim on {scene.id} ({scene.shape[1]}x{scene.shape[0]} cells, slide collisions)")
    for col in ("B", "agent-steps/s", "vs B=1", "collided"):
        gtable.add_column(col, justify="right")
    for r in grid_rows:
        gtable.add_row(
            str(r["batch"]),
            f"{r['gridsim_agent_steps_per_s']:,.0f}",
            f"{r['ratio_to_batch_1']:.1f}x",
            f"{100 * r['collision_fraction']:.1f}%",
        )
    console.print(gtable)

    result = {
        "benchmark": "graphsim_bench",
        "graphsim": {"scans": list(graphs), "rows": graph_rows, "target": ">= 2e6 agent-steps/s and >= 50x at B=1024"},
        "gridsim": {"scene": scene.id, "grid_shape": list(scene.shape), "rows": grid_rows},
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "numba": numba.__version__,
            "networkx": nx.__version__,
        },
        "seed": SEED,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    console.log(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
