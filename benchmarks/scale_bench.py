"""Scaling on one machine: episodes generated and evaluated per second with 1 and 2 local
workers and with Ray (a local Ray started for the run), on the same work.

Targets: 2 local workers at least 1.7x one worker for generation and evaluation; Ray within
25% of the local-process backend. Numbers are only meaningful on an otherwise idle machine.

    .venv/bin/python benchmarks/scale_bench.py [--houses 16] [--episodes 20]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def _time(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
    from lingonav.evaluation.runner import evaluate_sharded
    from lingonav.parallel import Executor
    from lingonav.ui import console

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--houses", type=int, default=24)
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "scale_bench.json"))
    args = ap.parse_args()
    spec = DatasetSpec(tasks=("pointnav", "roomnav"), houses=args.houses, episodes=args.episodes, seed=11, rooms=(6, 10))
    backends = [("local", 1), ("local", 2), ("ray", 2)]
    try:
        import ray  # noqa: F401
    except ImportError:
        backends = backends[:2]
    tmp = Path(tempfile.mkdtemp(prefix="lingonav_scale_"))
    rows = []
    reference = None
    try:
        for backend, workers in backends:
            with Executor(backend, workers) as ex:
                # Warm the workers (imports, numba compilation) on a throwaway dataset first:
                # the benchmark measures throughput, not start-up.
                warm = DatasetSpec(tasks=spec.tasks, houses=max(3, 2 * workers), episodes=2, seed=99, rooms=(4, 5))
                warm_dir = tmp / f"warm_{backend}_{workers}"
                generate_dataset(warm, warm_dir, executor=ex)
                warm_eps = Dataset(warm_dir).episodes("pointnav", "train")
                evaluate_sharded(warm_dir, "pointnav", "expert", "train", warm_eps, tmp / f"warm_run_{backend}_{workers}", ex)
                data = tmp / f"data_{backend}_{workers}"
                gen_s = _time(lambda: generate_dataset(spec, data, executor=ex))
                ds = Dataset(data)
                n_gen = sum(sum(v.values()) for v in ds.manifest["episodes"].values())
                eps = ds.episodes("pointnav", "train")
                run = tmp / f"run_{backend}_{workers}"
                res = {}
                eval_s = _time(lambda: res.setdefault("r", evaluate_sharded(data, "pointnav", "expert", "train", eps, run, ex)))
            summary = res["r"].summary
            if reference is None:
                reference = summary
            rows.append({
                "backend": backend, "workers": workers,
                "generated_episodes": n_gen, "generation_s": gen_s, "generated_per_s": n_gen / gen_s,
                "evaluated_episodes": len(eps), "evaluation_s": eval_s, "evaluated_per_s": len(eps) / eval_s,
                "same_metrics_as_1_worker": summary == reference,
            })
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    base = rows[0]
    for r in rows:
        r["generation_speedup"] = r["generated_per_s"] / base["generated_per_s"]
        r["evaluation_speedup"] = r["evaluated_per_s"] / base["evaluated_per_s"]
    from rich.table import Table

    t = Table(title=f"Scaling on {os.cpu_count()} cores: {args.houses} houses, PointNav + RoomNav")
    for c in ("backend", "workers", "generated eps/s", "gen speed-up", "evaluated eps/s", "eval speed-up", "same metrics"):
        t.add_column(c, justify="right")
    for r in rows:
        t.add_row(r["backend"], str(r["workers"]), f"{r['generated_per_s']:.1f}", f"{r['generation_speedup']:.2f}x",
                  f"{r['evaluated_per_s']:.1f}", f"{r['evaluation_speedup']:.2f}x", str(r["same_metrics_as_1_worker"]))
    console().print(t)
    loadavg = os.getloadavg() if hasattr(os, "getloadavg") else None
    out = {"benchmark": "scale_bench", "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
           "numpy": np.__version__, "loadavg_at_end": loadavg}, "houses": args.houses, "episodes": args.episodes, "rows": rows}
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    console().print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
