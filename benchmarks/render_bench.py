"""Renderer throughput: level and tilted views, a minimal raycaster as the bound, threads, memory.

Every comparison is measured **interleaved in one run** (trial 1 of A, trial 1 of B, trial 2 of
A, ...) and reported as ratios, with the best and the median over the trials, because the
machine this project runs on is shared and absolute timings drift. On procedural houses
(``lingonav.world.house.generate_house``) at random valid poses, 64x64 RGB and 128x128 RGB +
depth + semantic_room + semantic_object:

* ``tilted``: the same poses rendered level and pitched by +-30 degrees (PointNav's LOOK_UP /
  LOOK_DOWN), 1 thread, four ways: level, tilted by columns (``RenderConfig(tilt="columns")``,
  the default), tilted exactly (``tilt="exact"``) and with one ray per pixel.
  ``tilted_over_level`` is the default's cost ratio (target <= 2), next to ``exact_over_level``
  and the speed-ups over the per-pixel path. The columns image is checked against its
  definition (``difference_vs_snapped_rays``: the per-pixel path cast through each pixel's
  snapped point, identical by design), its rays' shift on the image plane is measured
  (``ray_shift_px``, at most half a pixel by design), and its difference from the exact image is
  reported (``difference_vs_exact``: per output the fraction of differing pixels and the
  max / mean absolute difference, depth's median and 99th percentile, object labels found within
  one pixel along the row). The exact image is compared with the per-pixel path (identical by
  design), with the share of its pixels drawn from shared sample rays, partly, or by their own
  ray (see ``lingonav.sim.render``, "Tilted cameras").
* ``bound``: the renderer's level path against a minimal textured numba raycaster written
  here (:func:`bound_render`: one DDA per column without empty-space skipping, textured walls
  and floor, flat ceiling, distance shading, RGB only; no objects, semantics, door frames or
  sky), same poses, same resolution, same textures, 1 thread: ``renderer_over_bound`` (target
  <= 2).
* ``threads``: batch sizes 1..256 on 1 thread, with ``RenderConfig(threads=2)`` (the
  renderer's policy: one thread for small jobs, the faster count by measurement for large
  ones) and forced onto 2 threads (no policy): ``policy_over_one`` (target >= 1: never slower).
* memory of a B=256 render at 128x128 with all outputs.
* ``baseline`` (with ``--baseline-src DIR``, e.g. ``git archive HEAD src | tar -x -C /tmp/base``
  then ``--baseline-src /tmp/base/src``): this tree's renderer against ``DIR``'s
  ``lingonav/sim/render.py``, level and tilted, interleaved in one run, 1 thread:
  ``level_cost_over_baseline`` and ``tilted_cost_over_baseline`` (< 1: this tree is faster),
  with the images of both compared (``level_images_equal``, ``tilted_images_equal``).

numba compile time is excluded (every configuration renders once first); outputs are
preallocated (``render(..., out=)``). The machine's load average (before and after) and CPU
count are recorded, and the run says when the machine was loaded (load > 1.5 per core).
Writes ``benchmarks/results/render_bench.json``.

Run: ``.venv/bin/python benchmarks/render_bench.py [--size small|default] [--quick]
[--baseline-src DIR]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import platform
import sys
import time
import tracemalloc
from collections.abc import Callable
from functools import partial
from pathlib import Path
from types import ModuleType
from typing import Any

import numba
import numpy as np
from numba import njit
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
PITCH = math.radians(30.0)  # PointNav's LOOK_UP / LOOK_DOWN step
# size -> (scenes, trials, seconds per trial, batch of the tilted/bound sections, thread batches)
SIZES: dict[str, tuple[int, int, float, int, tuple[int, ...]]] = {
    "quick": (1, 2, 0.005, 2, (1, 8)),
    "small": (2, 5, 0.12, 16, (1, 16, 64)),
    "default": (3, 9, 0.25, 32, (1, 16, 64, 256)),
}


# --------------------------------------------------------------------------------------------
# The bound: a minimal textured raycaster
# --------------------------------------------------------------------------------------------
@njit  # not cached: the benchmark is imported by path too, and numba's cache would tie it to one module name
def bound_render(px, py, heading, xn, yn, s_fc, zc, wall_h, far, ox, oy, res, code, room, wall_tex, floor_tex, ceil_rgb, light_lut, out_rgb):  # type: ignore[no-untyped-def]
    """Minimal textured raycaster (Wolfenstein-style): per column one DDA (no empty-space
    skipping) to the first wall cell (codes 1, 2); its wall texture column, the floor by floor
    casting with the floor texture of each floor cell's room, a flat ceiling, shading from the
    renderer's distance table. RGB only; no objects, semantics, door frames or sky. Same
    camera model, tables and textures as the renderer's level path."""
    nb = px.shape[0]
    h = yn.shape[0]
    w = xn.shape[0]
    gh, gw = code.shape
    inv_res = 1.0 / res
    n_light = light_lut.shape[0]
    tz = 64.0 / wall_h
    for b in range(nb):
        sh = math.sin(heading[b])
        ch = math.cos(heading[b])
        gx = (px[b] - ox) * inv_res
        gy = (py[b] - oy) * inv_res
        for c in range(w):
            dxw = sh + xn[c] * ch
            dyw = ch - xn[c] * sh
            ddx = dxw * inv_res
            ddy = dyw * inv_res
            ix = int(math.floor(gx))
            iy = int(math.floor(gy))
            stx = 1 if ddx > 0 else -1
            sty = 1 if ddy > 0 else -1
            dsx = abs(1.0 / ddx) if ddx != 0.0 else 1e30
            dsy = abs(1.0 / ddy) if ddy != 0.0 else 1e30
            nsx = ((ix + 1 - gx) if ddx > 0 else (gx - ix)) * dsx
            nsy = ((iy + 1 - gy) if ddy > 0 else (gy - iy)) * dsy
            s = 0.0
            side = 0
            prev = room[min(max(iy, 0), gh - 1), min(max(ix, 0), gw - 1)]
            hit = False
            while s < far:
                if nsx < nsy:
                    s = nsx
                    nsx += dsx
                    ix += stx
                    side = 0
                else:
                    s = nsy
                    nsy += dsy
                    iy += sty
                    side = 1
                if ix < 0 or iy < 0 or ix >= gw or iy >= gh:
                    break
                cc = code[iy, ix]
                if cc == 1 or cc == 2:
                    hit = True
                    break
                prev = room[iy, ix]
            if not hit:
                s = far
            wu = py[b] + s * dyw if side == 0 else px[b] + s * dxw
            iu = min(max(int((wu - math.floor(wu)) * 64), 0), 63)
            wl = light_lut[min(int(s * 32.0), n_light - 1)] * (0.8 if side == 0 else 1.0)
            for r in range(h):
                sf = s_fc[r]
                if sf < s:
                    fx = px[b] + sf * dxw
                    fy = py[b] + sf * dyw
                    fix = int(math.floor((fx - ox) * inv_res))
                    fiy = int(math.floor((fy - oy) * inv_res))
                    if fix < 0 or fiy < 0 or fix >= gw or fiy >= gh:
                        continue
                    rr = room[fiy, fix]
                    lf = light_lut[min(int(sf * 32.0), n_light - 1)]
                    if yn[r] < 0.0:
                        tx = min(max(int((fx - math.floor(fx)) * 64), 0), 63)
                        ty = min(max(int((fy - math.floor(fy)) * 64), 0), 63)
                        lf *= 0.9
                        for k in range(3):
                            out_rgb[b, r, c, k] = np.uint8(min(255.0, floor_tex[rr, ty, tx, k] * lf + 0.5))
                    else:
                        lf *= 0.85
                        for k in range(3):
                            out_rgb[b, r, c, k] = np.uint8(min(255.0, ceil_rgb[rr, k] * lf + 0.5))
                elif hit:
                    iz = min(max(int((zc + yn[r] * s) * tz), 0), 63)
                    for k in range(3):
                        out_rgb[b, r, c, k] = np.uint8(min(255.0, wall_tex[prev, iz, iu, k] * wl + 0.5))
                else:
                    for k in range(3):
                        out_rgb[b, r, c, k] = 0


def bound_call(renderer: Renderer, pos: np.ndarray, hd: np.ndarray, out_rgb: np.ndarray) -> Callable[[], None]:
    """A closure rendering ``pos, hd`` with :func:`bound_render` into ``out_rgb``."""
    sc, t, cfg = renderer.scene, renderer.tables, renderer.config
    args = (
        np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1]), np.ascontiguousarray(hd),
        renderer._xn, renderer._yn, renderer._s_fc, float(cfg.camera_height), float(sc.wall_height), float(cfg.far),
        float(sc.origin[0]), float(sc.origin[1]), float(sc.resolution), t.code, t.room, t.wall_tex, t.floor_tex, t.ceil,
        renderer._light_lut, out_rgb,
    )  # fmt: skip
    return lambda: bound_render(*args)


# --------------------------------------------------------------------------------------------
# Scenes, poses, timing
# --------------------------------------------------------------------------------------------
def make_scenes(n: int, seed: int) -> list[Scene]:
    """``n`` procedural houses of 6-10 rooms."""
    from lingonav.world.house import generate_house

    return [generate_house(seed + i, rooms=(6, 10)) for i in range(n)]


def random_poses(scene: Scene, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` positions on cells an agent of radius 0.18 m may stand on, uniform headings."""
    rows, cols = np.nonzero(traversable_mask(scene, 0.18))
    pick = rng.integers(rows.shape[0], size=n)
    x, y = scene.cell_to_world(rows[pick], cols[pick])
    jitter = rng.uniform(-0.5, 0.5, size=(n, 2)) * scene.resolution
    return np.c_[x, y] + jitter, rng.uniform(-np.pi, np.pi, size=n)


def interleaved(variants: dict[str, tuple[Callable[[], None], int]], trials: int, min_time: float, cpu: bool = False) -> dict[str, np.ndarray]:
    """Frames per second of each variant (``name -> (render one batch, frames per batch)``),
    trial by trial with the variants alternating; each trial runs a variant for at least
    ``min_time`` s. ``cpu``: per second of this process's CPU time (one-thread comparisons,
    which other processes on a shared machine disturb less) instead of wall-clock time."""
    clock = time.process_time if cpu else time.perf_counter
    for fn, _ in variants.values():
        fn()  # compile / warm up
    out: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(trials):
        for name, (fn, frames) in variants.items():
            n, t0, w0 = 0, clock(), time.perf_counter()
            while True:
                fn()
                n += frames
                if time.perf_counter() - w0 >= min_time:
                    break
            out[name].append(n / max(clock() - t0, 1e-9))
    return {k: np.array(v) for k, v in out.items()}


def ratio_stats(num: np.ndarray, den: np.ndarray) -> dict[str, float]:
    """Cost ratio num/den from frames per second ``den`` over ``num`` (so > 1 means ``num``
    costs more): of the best trials, and the median of the per-trial ratios."""
    return {"best": float(den.max() / num.max()), "median": float(np.median(den / num))}


def image_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per output: max and mean absolute difference and the fraction of differing pixels."""
    res = {}
    for name, arr in a.items():
        x, y = arr.astype(np.float64), b[name].astype(np.float64)
        d = np.abs(x - y)
        differ = d.reshape(d.shape[0], d.shape[1], d.shape[2], -1).max(-1) > 0
        res[name] = {"max_abs": float(d.max()), "mean_abs": float(d.mean()), "fraction_differing": float(differ.mean())}
    return res


def rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def measure_memory(scene: Scene, rng: np.random.Generator, batch: int) -> dict[str, float]:
    renderer = Renderer(scene, RenderConfig(**CONFIGS["128x128 rgbd+sem"]))
    pos, hd = random_poses(scene, batch, rng)
    renderer.render(pos[:2], hd[:2])  # compile outside the measurement
    before = rss_bytes()
    tracemalloc.start()
    out = renderer.render(pos, hd)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    grown = rss_bytes() - before
    return {
        "batch": batch,
        "tracemalloc_peak_mib": peak / 2**20,
        "rss_growth_mib": grown / 2**20,
        "output_arrays_mib": sum(a.nbytes for a in out.values()) / 2**20,
        "target_mib": MEMORY_TARGET_MIB,
    }


# --------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------
def column_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, Any]:
    """How the columns image ``a`` differs from the exact image ``b``, beyond
    :func:`image_difference`: depth's absolute difference (median, 99th percentile) and the share
    of ``semantic_object`` labels found in ``b`` at the same pixel or a neighbour along the row."""
    res: dict[str, Any] = dict(image_difference(a, b))
    if "depth" in a:
        d = np.abs(a["depth"].astype(np.float64) - b["depth"].astype(np.float64))
        res["depth"] = {**res["depth"], "median_abs": float(np.median(d)), "p99_abs": float(np.quantile(d, 0.99))}
    if "semantic_object" in a:
        sa, sb = a["semantic_object"], b["semantic_object"]
        near = (sa == sb) | (sa == np.roll(sb, 1, axis=2)) | (sa == np.roll(sb, -1, axis=2))
        res["semantic_object"] = {**res["semantic_object"], "label_within_1px_along_row": float(near[:, :, 1:-1].mean())}
    return res


def tilted_section(scenes: list[Scene], rng: np.random.Generator, batch: int, trials: int, min_time: float) -> list[dict[str, Any]]:
    rows = []
    for name, opts in CONFIGS.items():
        fps: dict[str, list[np.ndarray]] = {k: [] for k in ("level", "columns", "exact", "per_pixel")}
        diffs, snapped, exact_diffs, tallies, shifts = [], [], [], [], []
        for scene in scenes:
            r = Renderer(scene, RenderConfig(**opts, threads=1))  # tilt="columns", the default
            rx = Renderer(scene, RenderConfig(**opts, threads=1, tilt="exact"))
            pos, hd = random_poses(scene, batch, rng)
            pt = np.where(rng.random(batch) < 0.5, PITCH, -PITCH)
            bufs = [r.allocate(batch) for _ in range(4)]
            got = interleaved(
                {
                    "level": (partial(r.render, pos, hd, out=bufs[0]), batch),
                    "columns": (partial(r.render, pos, hd, pt, out=bufs[1]), batch),
                    "exact": (partial(rx.render, pos, hd, pt, out=bufs[2]), batch),
                    "per_pixel": (partial(r._launch, pos, hd, pt, bufs[3], force_pixels=True), batch),
                },
                trials, min_time, cpu=True,
            )  # fmt: skip
            for k, v in got.items():
                fps[k].append(v)
            diffs.append(column_difference(bufs[1], bufs[2]))
            exact_diffs.append(image_difference(bufs[2], bufs[3]))
            ref = r.allocate(batch)
            for p in (PITCH, -PITCH):  # the columns' reference: one ray per pixel through its snapped point
                sel = np.flatnonzero(pt == p)
                part = r.allocate(sel.shape[0])
                r._launch_snapped(pos[sel], hd[sel], p, part)
                for k in ref:
                    ref[k][sel] = part[k]
                dx = (r._xn[-1] - r._xn[0]) / (r._xn.shape[0] - 1)
                shifts.append(np.abs(r.snapped_x(p) - r._xn[None, :]) / dx)
            snapped.append(image_difference(bufs[1], ref))
            rx._tilt_tally = np.zeros((batch * 64, 4), np.int64)
            rx.render(pos, hd, pt, out=bufs[2])
            tallies.append(rx._tilt_tally.sum(0))
        m = {k: np.mean(v, axis=0) for k, v in fps.items()}  # mean over scenes, per trial
        tally = np.sum(tallies, axis=0)
        n_pix = float(tally[0] + tally[1] + tally[3])

        def pooled(ds: list[dict[str, Any]]) -> dict[str, Any]:
            return {k: {s: max(d[k][s] for d in ds) if s == "max_abs" else float(np.mean([d[k][s] for d in ds])) for s in ds[0][k]} for k in ds[0]}

        shift = np.concatenate([x.ravel() for x in shifts])
        rows.append({
            "config": name, "batch": batch, "threads": 1, "pitch_deg": [-30.0, 30.0],
            **{f"{k}_fps": {"best": float(v.max()), "median": float(np.median(v))} for k, v in m.items()},
            "tilted_over_level": ratio_stats(m["columns"], m["level"]),
            "target_tilted_over_level": 2.0,
            "exact_over_level": ratio_stats(m["exact"], m["level"]),
            "columns_over_exact": ratio_stats(m["columns"], m["exact"]),
            "speedup_vs_per_pixel": ratio_stats(m["per_pixel"], m["columns"]),
            "exact_speedup_vs_per_pixel": ratio_stats(m["per_pixel"], m["exact"]),
            "ray_shift_px": {"max": float(shift.max()), "mean": float(shift.mean()), "bound": 0.5},
            "difference_vs_snapped_rays": pooled(snapped),
            "difference_vs_exact": pooled(diffs),
            "exact_difference_vs_per_pixel": pooled(exact_diffs),
            "exact_pixels": {
                "from_samples": float(tally[0]) / n_pix, "partly_own_ray": float(tally[3]) / n_pix,
                "own_ray": float(tally[1]) / n_pix, "sample_rays_per_frame": float(tally[2]) / (batch * len(scenes)),
            },
        })  # fmt: skip
    return rows


def bound_section(scenes: list[Scene], rng: np.random.Generator, batch: int, trials: int, min_time: float) -> list[dict[str, Any]]:
    rows = []
    for opts in CONFIGS.values():
        w = int(opts["width"])
        ren, bnd = [], []
        for scene in scenes:
            r = Renderer(scene, RenderConfig(width=w, height=w, outputs=("rgb",), threads=1))
            pos, hd = random_poses(scene, batch, rng)
            buf = r.allocate(batch)
            out = np.zeros_like(buf["rgb"])
            fps = interleaved({"renderer": (partial(r.render, pos, hd, out=buf), batch), "bound": (bound_call(r, pos, hd, out), batch)}, trials, min_time, cpu=True)
            ren.append(fps["renderer"])
            bnd.append(fps["bound"])
        rv, bv = np.mean(ren, axis=0), np.mean(bnd, axis=0)
        rows.append({
            "resolution": f"{w}x{w} rgb", "batch": batch, "threads": 1,
            "renderer_fps": {"best": float(rv.max()), "median": float(np.median(rv))},
            "bound_fps": {"best": float(bv.max()), "median": float(np.median(bv))},
            "renderer_over_bound": ratio_stats(rv, bv), "target_renderer_over_bound": 2.0,
        })  # fmt: skip
    return rows


def threads_section(scenes: list[Scene], rng: np.random.Generator, batches: tuple[int, ...], trials: int, min_time: float) -> list[dict[str, Any]]:
    rows = []
    two = min(2, numba.config.NUMBA_NUM_THREADS)
    for name, opts in CONFIGS.items():
        for view in ("level", "tilted"):
            for b in batches:
                one, pol, forced, used = [], [], [], []
                for scene in scenes:
                    r1 = Renderer(scene, RenderConfig(**opts, threads=1))
                    r2 = Renderer(scene, RenderConfig(**opts, threads=two))
                    r3 = Renderer(scene, RenderConfig(**opts, threads=two))
                    r3._threads.force = True  # always `two` threads, whatever the job
                    pos, hd = random_poses(scene, b, rng)
                    pt = None if view == "level" else np.where(rng.random(b) < 0.5, PITCH, -PITCH)
                    b1, b2, b3 = r1.allocate(b), r2.allocate(b), r3.allocate(b)
                    fps = interleaved(
                        {
                            "one": (partial(r1.render, pos, hd, pt, out=b1), b),
                            "policy": (partial(r2.render, pos, hd, pt, out=b2), b),
                            "forced": (partial(r3.render, pos, hd, pt, out=b3), b),
                        },
                        trials, min_time,
                    )  # fmt: skip
                    one.append(fps["one"])
                    pol.append(fps["policy"])
                    forced.append(fps["forced"])
                    used.append(r2.last_threads)
                ov, pv, fv = (np.mean(x, axis=0) for x in (one, pol, forced))
                rows.append({
                    "config": name, "view": view, "batch": b,
                    "fps_1_thread": {"best": float(ov.max()), "median": float(np.median(ov))},
                    "fps_policy_2": {"best": float(pv.max()), "median": float(np.median(pv))},
                    "fps_forced_2": {"best": float(fv.max()), "median": float(np.median(fv))},
                    "policy_over_one": {"best": float(pv.max() / ov.max()), "median": float(np.median(pv / ov))},
                    "forced_over_one": {"best": float(fv.max() / ov.max()), "median": float(np.median(fv / ov))},
                    "policy_threads_last_used": int(max(used)),
                })  # fmt: skip
    return rows


def load_baseline(src: str) -> ModuleType:
    """``lingonav/sim/render.py`` of another source tree, imported under a module name of its own
    (its numba cache lives next to that file); it imports the rest of lingonav from this tree."""
    path = Path(src) / "lingonav" / "sim" / "render.py"
    spec = importlib.util.spec_from_file_location("render_bench_baseline_render", path)
    if spec is None or spec.loader is None:
        raise FileNotFoundError(path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def baseline_section(base: ModuleType, scenes: list[Scene], rng: np.random.Generator, batch: int, trials: int, min_time: float) -> list[dict[str, Any]]:
    rows = []
    for name, opts in CONFIGS.items():
        fps: dict[str, list[np.ndarray]] = {k: [] for k in ("level", "level_baseline", "tilted", "tilted_baseline")}
        equal = {"level": True, "tilted": True}
        for scene in scenes:
            r = Renderer(scene, RenderConfig(**opts, threads=1))
            rb = base.Renderer(scene, base.RenderConfig(**opts, threads=1))
            pos, hd = random_poses(scene, batch, rng)
            pt = np.where(rng.random(batch) < 0.5, PITCH, -PITCH)
            bufs = [r.allocate(batch), rb.allocate(batch), r.allocate(batch), rb.allocate(batch)]
            got = interleaved(
                {
                    "level": (partial(r.render, pos, hd, out=bufs[0]), batch),
                    "level_baseline": (partial(rb.render, pos, hd, out=bufs[1]), batch),
                    "tilted": (partial(r.render, pos, hd, pt, out=bufs[2]), batch),
                    "tilted_baseline": (partial(rb.render, pos, hd, pt, out=bufs[3]), batch),
                },
                trials, min_time, cpu=True,
            )  # fmt: skip
            for k, v in got.items():
                fps[k].append(v)
            equal["level"] &= all(np.array_equal(bufs[0][k], bufs[1][k]) for k in bufs[0])
            equal["tilted"] &= all(np.array_equal(bufs[2][k], bufs[3][k]) for k in bufs[0])
        m = {k: np.mean(v, axis=0) for k, v in fps.items()}
        rows.append({
            "config": name, "batch": batch, "threads": 1,
            **{f"{k}_fps": {"best": float(v.max()), "median": float(np.median(v))} for k, v in m.items()},
            "level_cost_over_baseline": ratio_stats(m["level"], m["level_baseline"]),
            "tilted_cost_over_baseline": ratio_stats(m["tilted"], m["tilted_baseline"]),
            "tilted_over_level": ratio_stats(m["tilted"], m["level"]),
            "baseline_tilted_over_level": ratio_stats(m["tilted_baseline"], m["level_baseline"]),
            "images_equal": bool(equal["level"] and equal["tilted"]),
            "level_images_equal": bool(equal["level"]),
            "tilted_images_equal": bool(equal["tilted"]),
        })  # fmt: skip
    return rows


# --------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", choices=("small", "default"), default="default", help="scenes, trials and batches (see SIZES)")
    ap.add_argument("--quick", action="store_true", help="a smoke run of a few seconds (size 'quick')")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "render_bench.json"))
    ap.add_argument("--baseline-src", default=None, help="a lingonav source folder (holding lingonav/) whose renderer to time beside this one")
    args = ap.parse_args(argv)
    size = "quick" if args.quick else args.size
    n_scenes, trials, min_time, batch, thread_batches = SIZES[size]
    cpus = os.cpu_count() or 1
    load_before = os.getloadavg()
    rng = np.random.default_rng(args.seed)
    scenes = make_scenes(n_scenes, args.seed)
    console = Console()

    tilted = tilted_section(scenes, rng, batch, trials, min_time)
    bound = bound_section(scenes, rng, batch, trials, min_time)
    threads = threads_section(scenes, rng, thread_batches, trials, min_time)
    memory = measure_memory(scenes[0], rng, 16 if size == "quick" else 256)
    baseline = baseline_section(load_baseline(args.baseline_src), scenes, rng, batch, trials, min_time) if args.baseline_src else None
    load_after = os.getloadavg()

    t = Table(title="tilted (pitch +-30 deg) vs level, 1 thread, interleaved: columns (default) and exact")
    for c in ("config", "columns/level best", "median", "target", "exact/level median", "ray shift max", "vs snapped rays", "vs exact: px differing"):
        t.add_column(c, justify="right")
    for r in tilted:
        snap = max(v["fraction_differing"] for v in r["difference_vs_snapped_rays"].values())
        vs_exact = ", ".join(f"{k} {v['fraction_differing']:.1%}" for k, v in r["difference_vs_exact"].items())
        t.add_row(
            r["config"], f"{r['tilted_over_level']['best']:.2f}", f"{r['tilted_over_level']['median']:.2f}", "<= 2",
            f"{r['exact_over_level']['median']:.2f}", f"{r['ray_shift_px']['max']:.3f} px", f"{snap:.2%} differ", vs_exact,
        )  # fmt: skip
    console.print(t)
    t = Table(title="renderer (level) vs minimal textured raycaster, RGB, 1 thread, interleaved")
    for c in ("resolution", "renderer fps", "bound fps", "renderer/bound best", "median", "target"):
        t.add_column(c, justify="right")
    for r in bound:
        t.add_row(r["resolution"], f"{r['renderer_fps']['best']:,.0f}", f"{r['bound_fps']['best']:,.0f}",
                  f"{r['renderer_over_bound']['best']:.2f}", f"{r['renderer_over_bound']['median']:.2f}", "<= 2")  # fmt: skip
    console.print(t)
    t = Table(title="threads: 1 thread vs RenderConfig(threads=2) (policy) vs forced 2, interleaved, wall clock")
    for c in ("config", "view", "batch", "fps 1 thr", "fps policy", "policy/1 best", "median", "forced 2/1 median", "policy used"):
        t.add_column(c, justify="right")
    for r in threads:
        t.add_row(r["config"], r["view"], str(r["batch"]), f"{r['fps_1_thread']['best']:,.0f}", f"{r['fps_policy_2']['best']:,.0f}",
                  f"{r['policy_over_one']['best']:.2f}", f"{r['policy_over_one']['median']:.2f}",
                  f"{r['forced_over_one']['median']:.2f}", str(r["policy_threads_last_used"]))  # fmt: skip
    console.print(t)

    if baseline:
        t = Table(title=f"this tree vs {args.baseline_src}, 1 thread, interleaved (cost ratios: < 1 is faster)")
        for c in ("config", "level cost best", "median", "tilted cost best", "median", "tilted/level now", "before", "images equal"):
            t.add_column(c, justify="right")
        for r in baseline:
            t.add_row(r["config"], f"{r['level_cost_over_baseline']['best']:.3f}", f"{r['level_cost_over_baseline']['median']:.3f}",
                      f"{r['tilted_cost_over_baseline']['best']:.3f}", f"{r['tilted_cost_over_baseline']['median']:.3f}",
                      f"{r['tilted_over_level']['median']:.2f}", f"{r['baseline_tilted_over_level']['median']:.2f}", str(r["images_equal"]))  # fmt: skip
        console.print(t)

    best = {name: max(max(r["fps_1_thread"]["best"], r["fps_policy_2"]["best"]) for r in threads if r["config"] == name and r["view"] == "level") for name in CONFIGS}
    load = max(load_before[0], load_after[0])
    result = {
        "benchmark": "render_bench",
        "size": size,
        "settings": {
            "scenes": [s.id for s in scenes], "trials": trials, "seconds_per_trial": min_time, "batch": batch,
            "thread_batches": list(thread_batches), "pitch_deg": 30.0, "seed": args.seed, "baseline_src": args.baseline_src,
            "poses": "uniform on cells traversable by a 0.18 m agent, uniform headings; tilted: pitch +30 or -30 deg at random",
            "timing": "variants interleaved trial by trial; best and median over trials; 1-thread sections per CPU second of "
                      "the process, thread section per wall-clock second; compile excluded; preallocated outputs",
        },
        "tilted": tilted,
        "bound": bound,
        "threads": threads,
        "rows": threads,
        "best_fps": best,
        "targets_fps": TARGETS,
        "memory": memory,
        **({"baseline": baseline} if baseline is not None else {}),
        "machine": {
            "cpu_count": cpus,
            "numba_threads_available": numba.config.NUMBA_NUM_THREADS,
            "threading_layer": numba.threading_layer(),
            "load_avg_before": list(load_before),
            "load_avg_after": list(load_after),
            "loaded": load > 1.5 * cpus,
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "numba": numba.__version__,
        },
    }
    if load > 1.5 * cpus:
        console.print(f"machine was loaded (load avg {load:.2f} on {cpus} cores)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    console.print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
