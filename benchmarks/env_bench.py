"""How much the task layer costs: Gymnasium vector-env steps/s against the raw simulators.

For PointNav with 64x64 RGB-D the raw baseline is what an env step must do at minimum:
``GridSim.step`` plus ``Renderer.render`` (rgb + depth) for the batch. For ObjectNav (graph,
no images) it is ``GraphSim.step`` plus ``candidate_arrays``. Both are measured in the same
run, on the same houses, with random actions, after a warm-up (numba compilation excluded);
each rate is the best of 5 blocks, env and raw blocks interleaved.
Target: the env at least half the raw throughput (ratio >= 0.5).

    .venv/bin/python benchmarks/env_bench.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

import lingonav.envs  # noqa: F401  (registers the ids)


REPEATS = 5


def _rates(env_fn, raw_fn, steps: int, batch: int) -> tuple[float, float]:
    """Best of :data:`REPEATS` timed blocks of ``steps`` calls each, env and raw interleaved so
    that a background load slows both alike (the best block is the least disturbed one)."""
    env_fn()  # warm-up (numba compilation, first renders)
    raw_fn()
    best = [float("inf"), float("inf")]
    for _ in range(REPEATS):
        for k, fn in enumerate((env_fn, raw_fn)):
            t0 = time.perf_counter()
            for _ in range(steps):
                fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    return steps * batch / best[0], steps * batch / best[1]


def bench_pointnav(batch: int, steps: int) -> dict:
    import gymnasium as gym

    from lingonav.sim.grid_sim import GridSim
    from lingonav.sim.render import RenderConfig, Renderer
    from lingonav.tasks.pointnav import PointNavConfig

    env = gym.make_vec("lingonav/PointNav-v0", num_envs=batch, seed=0, houses=1, episodes_per_house=16,
                       rooms=(6, 8), sensors=("rgb", "depth"), resolution=64)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.integers(1, 4, size=(REPEATS * steps + 1, batch))  # move and turn (no STOP: episodes stay long)
    it = iter(acts)

    core = env.unwrapped if hasattr(env, "unwrapped") else env
    scene = next(iter(core.scenes.values()))
    sim = GridSim(scene, batch, PointNavConfig().sim_config())
    starts = np.array([core.batch.pose(b)[0] for b in range(batch)])
    sim.reset(starts, np.zeros(batch))
    renderer = Renderer(scene, RenderConfig(width=64, height=64, camera_height=0.88, outputs=("rgb", "depth")))
    it2 = iter(acts)

    def raw() -> None:
        sim.step(next(it2))
        renderer.render(sim.positions, sim.headings, sim.pitches)

    env_rate, raw_rate = _rates(lambda: env.step(next(it)), raw, steps, batch)
    env.close()
    return {"task": "PointNav 64x64 RGB-D", "batch": batch, "env_steps_per_s": env_rate, "raw_steps_per_s": raw_rate,
            "ratio": env_rate / raw_rate}


def bench_objectnav(batch: int, steps: int) -> dict:
    import gymnasium as gym

    from lingonav.sim.graph_sim import GraphSim

    env = gym.make_vec("lingonav/ObjectNav-v0", num_envs=batch, seed=0, houses=1, episodes_per_house=16, rooms=(6, 8))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    k = env.single_action_space.n
    acts = rng.integers(1, k, size=(REPEATS * steps + 1, batch))
    it = iter(acts)

    core = env.unwrapped if hasattr(env, "unwrapped") else env
    scene = next(iter(core.scenes.values()))
    sim = GraphSim(scene.navgraph, batch)
    sim.reset(np.zeros(batch, dtype=np.int64), np.zeros(batch))
    it2 = iter(acts)

    def raw() -> None:
        n = sim.num_candidates
        a = np.minimum(next(it2) - 1, n - 1)
        sim.done[:] = False
        sim.step(a)
        sim.candidate_arrays()

    env_rate, raw_rate = _rates(lambda: env.step(next(it)), raw, steps, batch)
    env.close()
    return {"task": "ObjectNav graph", "batch": batch, "env_steps_per_s": env_rate, "raw_steps_per_s": raw_rate,
            "ratio": env_rate / raw_rate}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "env_bench.json"))
    args = ap.parse_args()
    steps = 20 if args.quick else 200
    rows = []
    for b in (1, 64):
        rows.append(bench_pointnav(b, steps if b > 1 else steps * 4))
        rows.append(bench_objectnav(b, steps if b > 1 else steps * 4))
    from rich.table import Table

    from lingonav.ui import console

    t = Table(title="Gymnasium vector env vs raw simulator (agent-steps/s, same run)")
    for c in ("task", "batch", "env steps/s", "raw sim steps/s", "env / raw"):
        t.add_column(c, justify="right" if c != "task" else "left")
    for r in rows:
        t.add_row(r["task"], str(r["batch"]), f"{r['env_steps_per_s']:,.0f}", f"{r['raw_steps_per_s']:,.0f}", f"{r['ratio']:.2f}")
    console().print(t)
    import numba

    out = {
        "benchmark": "env_bench",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
                    "numba": numba.__version__, "numba_threads": numba.get_num_threads()},
        "steps": steps,
        "rows": rows,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    console().print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
