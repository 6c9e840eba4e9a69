"""How much the task layer costs: Gymnasium vector-env steps/s against the raw simulators.

Rows (each at batch 1 and 64, on one procedural house, random actions, after a warm-up that
excludes numba compilation):

- ``pointnav``: PointNav 64x64 RGB-D with the level moves only (actions 1-3: FORWARD,
  TURN_LEFT, TURN_RIGHT; no STOP, so episodes stay long). Raw: ``GridSim.step`` plus
  ``Renderer.render`` (rgb + depth) of the batch.
- ``pointnav_full``: the same with PointNav's full action set, uniform over 0-5 (STOP,
  FORWARD, TURN_LEFT, TURN_RIGHT, LOOK_UP, LOOK_DOWN): tilted cameras, and an episode ends at
  every STOP (about one step in six) and autoresets. Raw: the same, with the agents that sent
  STOP put back on their start pose (``GridSim.reset`` of those agents, camera level), the
  least a bare-simulator user does to start over.
- ``objectnav``: ObjectNav on the navigation graph, random candidate moves (an index beyond
  the viewpoint's candidates stays put), episodes end at the 30-step limit and autoreset.
  Raw: ``GraphSim.step`` plus ``GraphSim.candidate_arrays`` into preallocated buffers.

Env and raw blocks of ``steps`` calls alternate (env, raw, env, raw, ...) ``trials`` times in
one run; each row reports the best and the median rate of each, the ratio of the best rates
and the median of the per-trial ratios (``ratio``), by wall clock and by process CPU time
(CPU time is steadier on a loaded machine; with numba threads it sums the threads). The
machine's load average is recorded before and after. Target: env / raw >= 0.5 on every row.

    .venv/bin/python benchmarks/env_bench.py [--quick] [--rows pointnav,objectnav] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import lingonav.envs  # noqa: F401  (registers the ids)

RESULTS = Path(__file__).parent / "results" / "env_bench.json"
ROWS = ("pointnav", "pointnav_full", "objectnav")
TITLES = {
    "pointnav": "PointNav 64x64 RGB-D, moves (actions 1-3)",
    "pointnav_full": "PointNav 64x64 RGB-D, full action set (0-5, LOOK_UP/DOWN, STOP)",
    "objectnav": "ObjectNav graph",
}
#: Steps per timed block, by (row, batch); --quick divides them by QUICK_DIVISOR.
STEPS = {
    ("pointnav", 1): 300, ("pointnav", 64): 24,
    ("pointnav_full", 1): 200, ("pointnav_full", 64): 12,
    ("objectnav", 1): 4000, ("objectnav", 64): 1200,
}  # fmt: skip
QUICK_DIVISOR = 40
WORLD = {"houses": 1, "episodes_per_house": 16, "rooms": (6, 8)}
QUICK_WORLD = {"houses": 1, "episodes_per_house": 4, "rooms": (4, 5)}
TARGET = 0.5
SEED = 0


def _trials(env_fn: Callable[[], None], raw_fn: Callable[[], None], steps: int, trials: int) -> list[dict]:
    """``trials`` pairs of timed blocks of ``steps`` calls, env then raw, interleaved so that a
    background load slows both alike; wall-clock and process CPU seconds of each block."""
    for _ in range(max(2, steps // 10)):  # warm-up: numba compilation, first renders, caches
        env_fn()
        raw_fn()
    out = []
    for _ in range(trials):
        rec = {}
        for name, fn in (("env", env_fn), ("raw", raw_fn)):
            c0, t0 = time.process_time(), time.perf_counter()
            for _ in range(steps):
                fn()
            rec[f"{name}_s"] = time.perf_counter() - t0
            rec[f"{name}_cpu_s"] = time.process_time() - c0
        out.append(rec)
    return out


def _summary(name: str, batch: int, steps: int, trials: list[dict], actions: str) -> dict:
    n = steps * batch
    env = [n / t["env_s"] for t in trials]
    raw = [n / t["raw_s"] for t in trials]
    ratios = [e / r for e, r in zip(env, raw)]
    cpu_ratios = [t["raw_cpu_s"] / t["env_cpu_s"] for t in trials]
    return {
        "row": name, "task": TITLES[name], "actions": actions, "batch": batch, "steps_per_trial": steps,
        "env_steps_per_s": max(env), "raw_steps_per_s": max(raw),
        "env_steps_per_s_median": statistics.median(env), "raw_steps_per_s_median": statistics.median(raw),
        "ratio": statistics.median(ratios), "ratio_of_best": max(env) / max(raw),
        "ratio_min": min(ratios), "ratio_max": max(ratios),
        "cpu_ratio": statistics.median(cpu_ratios), "cpu_ratio_of_best": min(t["raw_cpu_s"] for t in trials) / min(t["env_cpu_s"] for t in trials),
        "meets_target": statistics.median(ratios) >= TARGET,
        "trials": trials,
    }  # fmt: skip


def bench_pointnav(batch: int, steps: int, trials: int, full: bool, world: dict) -> dict:
    import gymnasium as gym

    from lingonav.sim.grid_sim import GridSim
    from lingonav.sim.render import RenderConfig, Renderer
    from lingonav.tasks.pointnav import PointNavConfig

    env = gym.make_vec("lingonav/PointNav-v0", num_envs=batch, seed=SEED, sensors=("rgb", "depth"), resolution=64, **world)
    env.reset(seed=SEED)
    rng = np.random.default_rng(SEED)
    total = (trials + 1) * steps + max(2, steps // 10) + 1
    # Full set: uniform over all six actions; level moves: FORWARD / TURN only (no STOP: long episodes).
    acts = rng.integers(0, 6, size=(total, batch)) if full else rng.integers(1, 4, size=(total, batch))
    it = iter(acts)

    core = env.unwrapped
    scene = next(iter(core.scenes.values()))
    sim = GridSim(scene, batch, PointNavConfig().sim_config())
    starts = np.array([core.batch.pose(b)[0] for b in range(batch)])
    start_heads = np.array([core.batch.pose(b)[1] for b in range(batch)])
    sim.reset(starts, start_heads)
    renderer = Renderer(scene, RenderConfig(width=64, height=64, camera_height=0.88, outputs=("rgb", "depth")))
    it2 = iter(acts)

    def raw() -> None:
        a = next(it2)
        sim.step(a)
        if full:
            stop = np.flatnonzero(a == 0)
            if len(stop):  # start over: back to the start pose, camera level
                sim.reset(starts[stop], start_heads[stop], np.zeros(len(stop)), agents=stop)
        renderer.render(sim.positions, sim.headings, sim.pitches)

    trials_out = _trials(lambda: env.step(next(it)), raw, steps, trials)
    env.close()
    name = "pointnav_full" if full else "pointnav"
    return _summary(name, batch, steps, trials_out, "uniform 0-5" if full else "uniform 1-3")


def bench_objectnav(batch: int, steps: int, trials: int, world: dict) -> dict:
    import gymnasium as gym

    from lingonav.sim.graph_sim import GraphSim

    env = gym.make_vec("lingonav/ObjectNav-v0", num_envs=batch, seed=SEED, **world)
    env.reset(seed=SEED)
    rng = np.random.default_rng(SEED)
    k = env.single_action_space.n
    total = (trials + 1) * steps + max(2, steps // 10) + 1
    acts = rng.integers(1, k, size=(total, batch))  # moves only: episodes end at the step limit
    it = iter(acts)

    core = env.unwrapped
    scene = next(iter(core.scenes.values()))
    sim = GraphSim(scene.navgraph, batch)
    sim.reset(np.zeros(batch, dtype=np.int64), np.zeros(batch))
    buffers = sim.candidate_buffers()
    it2 = iter(acts)

    def raw() -> None:
        n = sim.num_candidates
        a = np.minimum(next(it2) - 1, n - 1)
        sim.done[:] = False
        sim.step(a)
        sim.candidate_arrays(out=buffers)

    trials_out = _trials(lambda: env.step(next(it)), raw, steps, trials)
    env.close()
    return _summary("objectnav", batch, steps, trials_out, f"uniform 1-{k - 1} (STOP never)")


def run(quick: bool = False, rows: tuple[str, ...] = ROWS, trials: int | None = None, out: Path = RESULTS) -> dict:
    """Run the rows, print the table and write the JSON (returned)."""
    import numba

    trials = trials or (2 if quick else 15)
    batches = (1, 4) if quick else (1, 64)
    world = QUICK_WORLD if quick else WORLD
    load_before = os.getloadavg()
    results = []
    for name in rows:
        for b in batches:
            base = STEPS[(name, b if b in (1, 64) else 64)]
            steps = max(2, base // QUICK_DIVISOR) if quick else base
            if name == "objectnav":
                results.append(bench_objectnav(b, steps, trials, world))
            else:
                results.append(bench_pointnav(b, steps, trials, name == "pointnav_full", world))
    load_after = os.getloadavg()
    cpus = os.cpu_count() or 1
    load = max(load_before[0], load_after[0])
    loaded = load > 1.5 * cpus

    from rich.table import Table

    from lingonav.ui import console

    t = Table(title=f"Gymnasium vector env vs raw simulator (agent-steps/s, {trials} interleaved trials)")
    for c in ("task", "batch", "env best", "env median", "raw best", "raw median", "env/raw median", "of best",
              "min..max", "CPU-time ratio"):  # fmt: skip
        t.add_column(c, justify="right" if c != "task" else "left")
    for r in results:
        t.add_row(
            r["task"], str(r["batch"]), f"{r['env_steps_per_s']:,.0f}", f"{r['env_steps_per_s_median']:,.0f}",
            f"{r['raw_steps_per_s']:,.0f}", f"{r['raw_steps_per_s_median']:,.0f}", f"{r['ratio']:.2f}",
            f"{r['ratio_of_best']:.2f}", f"{r['ratio_min']:.2f}..{r['ratio_max']:.2f}", f"{r['cpu_ratio']:.2f}",
        )  # fmt: skip
    console().print(t)
    if loaded:
        console().print(f"machine was loaded (load avg {load:.2f} on {cpus} cores)")
    doc = {
        "benchmark": "env_bench",
        "size": "quick" if quick else "default",
        "settings": {
            "quick": quick, "trials": trials, "batches": list(batches), "rows": list(rows), "world": {**world, "rooms": list(world["rooms"])},
            "resolution": 64, "sensors": ["rgb", "depth"], "seed": SEED, "target": f"env/raw >= {TARGET} on every row (median of trials)",
            "steps_per_trial": "per row, see rows[].steps_per_trial",
        },
        "machine": {
            "cpus": cpus, "python": platform.python_version(), "platform": platform.platform(), "numpy": np.__version__,
            "numba": numba.__version__, "numba_threads": numba.get_num_threads(),
            "load_avg_before": list(load_before), "load_avg_after": list(load_after), "loaded": loaded,
        },
        "all_rows_meet_target": all(r["meets_target"] for r in results),
        "rows": results,
    }  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    console().print(f"wrote {out}")
    return doc


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a smoke run of a few seconds (batch 1 and 4, tiny blocks)")
    ap.add_argument("--rows", default=",".join(ROWS), help=f"comma-separated subset of {', '.join(ROWS)}")
    ap.add_argument("--trials", type=int, default=None, help="interleaved env/raw trial pairs (default 15; quick 2)")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)
    rows = tuple(r for r in args.rows.split(",") if r)
    unknown = sorted(set(rows) - set(ROWS))
    if unknown:
        sys.exit(f"unknown rows {unknown}; choose from {', '.join(ROWS)}")
    run(args.quick, rows, args.trials, Path(args.out))


if __name__ == "__main__":
    main()
