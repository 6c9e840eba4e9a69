"""Renderer throughput: frames per second of the batched raycaster, and peak memory.

Measures, on procedural houses (``lingonav.world.house.generate_house``) at random valid poses:

* 64x64 RGB and 128x128 RGB + depth + semantic_room + semantic_object, batch sizes 1, 16,
  64, 256, with numba on 1 and 2 threads (``numba.set_num_threads``);
* the same at non-zero pitch (per-pixel rays) as the baseline: the naive design, one ray per
  pixel, against the per-column fast path (``ratio`` column);
* frames per CPU second of the process (``fps/cpu-s``; all threads summed), a figure that
  other work on a shared machine disturbs far less than wall-clock fps;
* extra memory of a B=256 render at 128x128 with all outputs (tracemalloc peak of NumPy
  allocations, and the resident-set growth from /proc/self/statm).

numba compile time is excluded: every configuration is rendered once before timing. Each
figure is the best of several short trials (the machine may be shared), using preallocated
output buffers (``render(..., out=)``). Writes ``benchmarks/results/render_bench.json``.

Run: ``.venv/bin/python benchmarks/render_bench.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numba
import numpy as np
from rich.console import Console
from rich.table import Table

from lingonav.sim.render import RenderConfig, Renderer
from lingonav.world.geodesic import traversable_mask
from lingonav.world.scene import Scene

TARGETS = {"64x64 rgb": 20_000.0, "128x128 rgbd+sem": 5_000.0}
MEMORY_TARGET_MIB = 1024.0
CONFIGS = {
    "64x64 rgb": dict(width=64, height=64, outputs=("rgb",)),
    "128x128 rgbd+sem": dict(width=128, height=128, outputs=("rgb", "depth", "semantic_room", "semantic_object")),
}


def make_scenes(n: int, seed: int) -> list[Scene]:
    """Procedural houses when the generator exists, else a hand-built two-room house."""
    try:
        from lingonav.world.house import generate_house
    except ImportError:
        generate_house = None
    if generate_house is not None:
        return [generate_house(seed + i, rooms=(6, 10)) for i in range(n)]
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_render import bed, two_room_scene  # the tests' hand-built scene

    return [two_room_scene(seed=seed, objects=[bed()])]


def random_poses(scene: Scene, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` positions on cells an agent of radius 0.18 m may stand on, uniform headings."""
    rows, cols = np.nonzero(traversable_mask(scene, 0.18))
    pick = rng.integers(rows.shape[0], size=n)
    x, y = scene.cell_to_world(rows[pick], cols[pick])
    jitter = rng.uniform(-0.5, 0.5, size=(n, 2)) * scene.resolution
    return np.c_[x, y] + jitter, rng.uniform(-np.pi, np.pi, size=n)


def fps(renderer: Renderer, pos: np.ndarray, hd: np.ndarray, pitch: np.ndarray | None, min_time: float, trials: int) -> tuple[float, float]:
    """Best-of-``trials`` frames per wall-clock second, each trial running at least
    ``min_time`` s, and frames per CPU second of this process (all threads together), which
    other processes on a shared machine disturb much less."""
    buf = renderer.allocate(pos.shape[0])
    renderer.render(pos, hd, pitch, out=buf)  # compile / warm up
    best, best_cpu = 0.0, 0.0
    for _ in range(trials):
        frames, t0, c0 = 0, time.perf_counter(), time.process_time()
        while True:
            renderer.render(pos, hd, pitch, out=buf)
            frames += pos.shape[0]
            elapsed = time.perf_counter() - t0
            if elapsed >= min_time:
                break
        cpu = max(time.process_time() - c0, 1e-9)
        best = max(best, frames / elapsed)
        best_cpu = max(best_cpu, frames / cpu)
    return best, best_cpu


def rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def measure_memory(scene: Scene, rng: np.random.Generator) -> dict[str, float]:
    renderer = Renderer(scene, RenderConfig(**CONFIGS["128x128 rgbd+sem"]))
    pos, hd = random_poses(scene, 256, rng)
    renderer.render(pos[:2], hd[:2])  # compile outside the measurement
    before = rss_bytes()
    tracemalloc.start()
    out = renderer.render(pos, hd)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    grown = rss_bytes() - before
    output_bytes = sum(a.nbytes for a in out.values())
    return {
        "batch": 256,
        "tracemalloc_peak_mib": peak / 2**20,
        "rss_growth_mib": grown / 2**20,
        "output_arrays_mib": output_bytes / 2**20,
        "target_mib": MEMORY_TARGET_MIB,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter trials (smoke run)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "render_bench.json"))
    args = ap.parse_args(argv)
    min_time, trials = (0.05, 2) if args.quick else (0.25, 5)
    batches = (1, 16, 64, 256)
    threads = [t for t in (1, 2) if t <= numba.config.NUMBA_NUM_THREADS]

    rng = np.random.default_rng(args.seed)
    scenes = make_scenes(3, args.seed)
    console = Console()
    rows: list[dict[str, Any]] = []
    for name, opts in CONFIGS.items():
        for nt in threads:
            numba.set_num_threads(nt)
            for b in batches:
                col, cpu, pix = [], [], []
                for scene in scenes:
                    renderer = Renderer(scene, RenderConfig(**opts))
                    pos, hd = random_poses(scene, b, rng)
                    wall_fps, cpu_fps = fps(renderer, pos, hd, None, min_time, trials)
                    col.append(wall_fps)
                    cpu.append(cpu_fps)
                    # Baseline: one ray per pixel (the general path, taken at any non-zero pitch).
                    pix.append(fps(renderer, pos, hd, np.full(b, 1e-3), min_time, max(1, trials // 2))[0])
                f_col, f_pix = float(np.mean(col)), float(np.mean(pix))
                rows.append({
                    "config": name, "threads": nt, "batch": b, "fps": f_col,
                    "fps_per_cpu_second": float(np.mean(cpu)),
                    "fps_per_pixel_rays": f_pix, "ratio_vs_per_pixel": f_col / f_pix,
                    "target_fps": TARGETS[name], "ratio_vs_target": f_col / TARGETS[name],
                })  # fmt: skip
    numba.set_num_threads(threads[-1])
    memory = measure_memory(scenes[0], rng)

    table = Table(title="lingonav renderer throughput (frames/s, numba compile excluded)")
    for col_name in ("config", "thr", "batch", "fps", "fps/cpu-s", "fps per-pixel rays", "ratio", "vs target"):
        table.add_column(col_name, justify="right")
    for r in rows:
        table.add_row(
            r["config"], str(r["threads"]), str(r["batch"]), f"{r['fps']:,.0f}", f"{r['fps_per_cpu_second']:,.0f}",
            f"{r['fps_per_pixel_rays']:,.0f}", f"{r['ratio_vs_per_pixel']:.1f}x", f"{r['ratio_vs_target']:.2f}",
        )  # fmt: skip
    console.print(table)
    best = {name: max(r["fps"] for r in rows if r["config"] == name) for name in CONFIGS}
    summary = Table(title="best over batch sizes and threads")
    for col_name in ("config", "best fps", "target", "met"):
        summary.add_column(col_name, justify="right")
    for name, value in best.items():
        summary.add_row(name, f"{value:,.0f}", f"{TARGETS[name]:,.0f}", "yes" if value >= TARGETS[name] else "no")
    summary.add_row(
        "memory B=256 128x128", f"{memory['tracemalloc_peak_mib']:.1f} MiB (rss +{memory['rss_growth_mib']:.1f})",
        f"{MEMORY_TARGET_MIB:.0f} MiB", "yes" if max(memory["tracemalloc_peak_mib"], memory["rss_growth_mib"]) < MEMORY_TARGET_MIB else "no",
    )  # fmt: skip
    console.print(summary)

    result = {
        "benchmark": "render_bench",
        "scenes": [s.id for s in scenes],
        "poses": "uniform on cells traversable by a 0.18 m agent, uniform headings",
        "timing": f"best of {trials} trials of >= {min_time} s each, preallocated outputs, compile excluded",
        "rows": rows,
        "best_fps": best,
        "targets_fps": TARGETS,
        "memory": memory,
        "machine": {
            "cpu_count": os.cpu_count(),
            "numba_threads_available": numba.config.NUMBA_NUM_THREADS,
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "numba": numba.__version__,
            "load_average_1min": os.getloadavg()[0],
        },
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    console.print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
