"""Env construction benchmark: how long ``gym.make(id)`` takes with the default dataset, and a render frame.

Run: ``.venv/bin/python benchmarks/env_make_bench.py [--repeats 3]``. Prints a table and writes
``benchmarks/results/env_make_bench.json``.

- ``gym.make(id)`` with no arguments (the default in-memory dataset: 32 houses x 32 episodes
  for the house tasks, 16 houses x 8 pairs for NAV-NF), each in a fresh interpreter as a new
  user's first call is (numba's on-disk cache warm, as after one earlier run), median over
  ``--repeats`` interpreters; ``import lingonav.envs`` is timed separately. The target is
  under 3 s per id on this 2-core machine (shared with other work; the median damps that).
- ``render()`` per frame on the built env: the top-down map (graph tasks, and grid tasks
  with ``render_view="topdown"``) and the egocentric RGB (grid tasks' camera, 64 x 64: a copy
  of the frame the step already rendered for the observation), mean over 200 steps with
  random actions.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 3.0

_CHILD = """
import json, time
t0 = time.perf_counter()
import gymnasium as gym
import lingonav.envs  # noqa: F401
t1 = time.perf_counter()
env = gym.make({env_id!r})
t2 = time.perf_counter()
u = env.unwrapped
print(json.dumps({{"import_s": t1 - t0, "make_s": t2 - t1, "episodes": len(u.episodes), "houses": len(u.scenes)}}))
"""


def time_make(env_id: str, repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        out = subprocess.run([sys.executable, "-c", _CHILD.format(env_id=env_id)], capture_output=True, text=True, check=True)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    return {
        "env_id": env_id,
        "make_s_median": statistics.median(r["make_s"] for r in runs),
        "make_s_runs": [r["make_s"] for r in runs],
        "import_s_median": statistics.median(r["import_s"] for r in runs),
        "episodes": runs[0]["episodes"],
        "houses": runs[0]["houses"],
    }


def time_render(env_id: str, view: str, frames: int = 200) -> float:
    import gymnasium as gym

    env = gym.make(env_id, render_mode="rgb_array", render_view=view, seed=0, houses=4, episodes_per_house=8).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    total = 0.0
    for _ in range(frames):
        _, _, term, trunc, _ = env.step(int(rng.integers(1, env.action_space.n)))
        t = time.perf_counter()
        env.render()
        total += time.perf_counter() - t
        if term or trunc:
            env.reset()
    return 1000 * total / frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    import lingonav.envs
    from lingonav.tasks.registry import get_task

    ids = sorted(lingonav.envs.ENV_IDS)
    rows = []
    for env_id in ids:
        row = time_make(env_id, args.repeats)
        grid = get_task(lingonav.envs.ENV_IDS[env_id]).kind == "grid"
        row["render_topdown_ms"] = time_render(env_id, "topdown")
        row["render_egocentric_ms"] = time_render(env_id, "egocentric") if grid else None
        row["under_target"] = row["make_s_median"] < TARGET_S
        rows.append(row)
    table = Table(title="gym.make(id) with the default dataset (fresh interpreter, median)")
    for col in ("id", "episodes", "houses", "make s", "import s", "top-down ms/frame", "egocentric ms/frame"):
        table.add_column(col, justify="right" if col != "id" else "left", no_wrap=True)
    for r in rows:
        ego = "-" if r["render_egocentric_ms"] is None else f"{r['render_egocentric_ms']:.2f}"
        table.add_row(r["env_id"], str(r["episodes"]), str(r["houses"]), f"{r['make_s_median']:.2f}",
                      f"{r['import_s_median']:.2f}", f"{r['render_topdown_ms']:.2f}", ego)  # fmt: skip
    Console(width=130).print(table)
    out = ROOT / "benchmarks" / "results" / "env_make_bench.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "benchmark": "env_make_bench",
        "target_make_s": TARGET_S,
        "repeats": args.repeats,
        "machine": {"python": platform.python_version(), "platform": platform.platform(), "processor": platform.processor()},
        "results": rows,
    }, indent=2) + "\n")  # fmt: skip
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
