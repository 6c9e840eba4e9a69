"""Demo benchmark: ``lingonav demo`` end to end against its stages, and against the demo as it was.

Run: ``.venv/bin/python benchmarks/demo_bench.py [--quick] [--trials N] [--baseline-src DIR]``. Prints a table and
writes ``benchmarks/results/demo_bench.json`` (issue 21, target 4: the demo in <= 15 s on 2 cores).

- **End to end**: ``python -m lingonav.cli demo --out <fresh dir>`` as a subprocess (dataset
  generation included, as on a user's first run), numba's on-disk cache warm (one untimed
  run first), wall and CPU seconds (the process and its workers). Variants: ``demo`` (as it
  is), ``demo_workers`` (``--workers <cores>``), ``demo_baseline`` (the same demo with the
  previous drawing code patched back in, ``--baseline-demo``: every map a Matplotlib figure
  through :func:`lingonav.world.topdown.save_topdown`, the report's plots with pyplot and
  ``tight_layout``, copied below as :func:`old_success_by_length` / :func:`old_histograms`)
  and, with ``--baseline-src DIR``, ``demo_src_baseline`` (the demo of another source tree,
  e.g. a snapshot of HEAD, with its own warm-up run). They alternate (A, B, C, ..., then
  reversed); each row gives the best and the median.
- **Stages**, in this process on the warm-up run's dataset and runs, interleaved the same
  way, wall and CPU seconds: dataset generation (in this process, and over one worker per
  core: ``dataset_workers``), the six evaluations, the 18 maps (Pillow vs the Matplotlib
  ``save_topdown`` on the same maps, each trial with the scenes' map caches cleared, as in a
  fresh demo process), the report plots (new vs old functions on the same runs) and the
  three reports whole (new vs old plots). The demo's own per-stage lines (``(x.y s)``) of
  the end-to-end runs are recorded as well.
- A trial during which numba's on-disk cache of lingonav's kernels changed (this process
  compiled after an edit to a kernel, or another process in the same checkout did) is not a
  warm-cache trial on a quiet machine: it is run again (at most twice); the JSON counts the
  discarded trials and the kept ones that still overlapped a compile.

The machine is shared: the load average before and after is recorded and a loaded machine
(load > 1.5 per core) is said so; compare the ratios, which come from interleaved trials.
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "demo_bench.json"
TARGET_S = 15.0
LOADED_PER_CORE = 1.5


# --- the previous plot functions (the baseline), as they were before issue 21 -----------------

def _old_png(fig: object) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)  # type: ignore[attr-defined]
    plt.close(fig)  # type: ignore[arg-type]
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def old_success_by_length(lengths: np.ndarray, success: Sequence[np.ndarray], labels: Sequence[str], seed: int = 0) -> tuple[str, list[dict[str, object]]]:
    """The report's success-by-length plot before issue 21 (pyplot, ``tight_layout``)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from lingonav.evaluation.metrics import summarize
    from lingonav.report.plots import RUN_COLORS, length_bins

    edges = length_bins(lengths)
    which = np.clip(np.searchsorted(edges, lengths, side="right") - 1, 0, len(edges) - 2)
    centres = 0.5 * (edges[:-1] + edges[1:])
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    table: list[dict[str, object]] = []
    dodge = 0.08 * float(np.min(np.diff(edges)))
    for r, (s, label) in enumerate(zip(success, labels)):
        means, lo, hi, xs = [], [], [], []
        for b in range(len(edges) - 1):
            v = s[(which == b) & np.isfinite(lengths)]
            if v.size == 0:
                continue
            m = summarize(v, seed=seed)
            means.append(m.mean)
            lo.append(m.lo)
            hi.append(m.hi)
            xs.append(centres[b] + (r - (len(labels) - 1) / 2) * dodge)
            table.append({"run": label, "lo_m": float(edges[b]), "hi_m": float(edges[b + 1]), "n": int(v.size),
                          "mean": m.mean, "ci_lo": m.lo, "ci_hi": m.hi})
        err = np.array([np.subtract(means, lo), np.subtract(hi, means)])
        ax.errorbar(xs, means, yerr=err, marker="o", capsize=3, color=RUN_COLORS[r % len(RUN_COLORS)], label=label)
    for e in edges:
        ax.axvline(e, color="#ddd", lw=0.8, zorder=0)
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("shortest path length (m), quantile bins")
    ax.set_ylabel("success rate")
    ax.set_title("Success by shortest path length (95% Wilson CI)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _old_png(fig), table


def old_histograms(values: dict[str, Sequence[np.ndarray]], labels: Sequence[str]) -> str:
    """The report's histograms before issue 21 (pyplot, ``tight_layout``)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from lingonav.report.plots import RUN_COLORS

    names = list(values)
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(3.2 * max(1, len(names)), 2.8), squeeze=False)
    for ax, name in zip(axes[0], names):
        runs = [np.asarray(v, dtype=float) for v in values[name]]
        both = np.concatenate([v[np.isfinite(v)] for v in runs]) if runs else np.array([])
        bins = np.histogram_bin_edges(both, bins=20) if both.size else 10
        for r, (v, label) in enumerate(zip(runs, labels)):
            ax.hist(v[np.isfinite(v)], bins=bins, histtype="step", lw=1.6, color=RUN_COLORS[r % len(RUN_COLORS)], label=label)
        ax.set_title(name.replace("_", " "), fontsize=10)
        ax.set_ylabel("episodes", fontsize=8)
        ax.tick_params(labelsize=8)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return _old_png(fig)


def use_old_plots() -> Callable[[], None]:
    """Patch the report to draw its plots with the old functions; returns the undo."""
    from lingonav.report import build

    saved = (build.success_by_length, build.histograms)
    build.success_by_length, build.histograms = old_success_by_length, old_histograms  # type: ignore[assignment]

    def undo() -> None:
        build.success_by_length, build.histograms = saved  # type: ignore[assignment]

    return undo


def baseline_demo(argv: list[str]) -> int:
    """The demo with the previous drawing code: Matplotlib maps (``save_topdown``) and old plots."""
    from lingonav import demo
    from lingonav.cli import main
    from lingonav.world.topdown import save_topdown

    demo.write_map = save_topdown
    use_old_plots()
    return main(["demo", *argv])


# --- measuring ----------------------------------------------------------------------------------

def stats(times: list[float]) -> dict[str, Any]:
    return {"best_s": min(times), "median_s": statistics.median(times), "trials_s": [round(t, 4) for t in times]}


def load() -> dict[str, float]:
    one, five, fifteen = os.getloadavg()
    return {"1min": one, "5min": five, "15min": fifteen}


def numba_cache_stamp() -> tuple[int, float]:
    """(files, newest mtime) of numba's on-disk cache of lingonav's kernels: a change during a
    trial means a process compiled kernels meanwhile (this one after an edit to a kernel, or
    another in the same checkout), so the trial was not a warm-cache one on a quiet machine."""
    files = list((ROOT / "src" / "lingonav").glob("**/__pycache__/*.nb[ic]"))
    return len(files), max((f.stat().st_mtime for f in files), default=0.0)


def cpu_seconds() -> float:
    """User + system seconds of this process (all threads) and of its finished child processes."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def with_cpu(fn: Callable[[], float]) -> Callable[[], tuple[float, float]]:
    """``fn`` (returning its wall seconds) returning ``(wall, CPU seconds)``; the CPU time counts
    worker processes too (a stage's pool is shut down, so its workers are reaped, before it returns)."""
    def run() -> tuple[float, float]:
        c0 = cpu_seconds()
        wall = fn()
        return wall, cpu_seconds() - c0
    return run


def warm_trial(fn: Callable[[], Any], redo: int = 2) -> tuple[Any, int, bool]:
    """``fn()`` again (up to ``redo`` times) while kernels were compiled during it; returns
    (result, discarded trials, whether the kept trial was clean)."""
    for k in range(redo + 1):
        before = numba_cache_stamp()
        out = fn()
        clean = numba_cache_stamp() == before
        if clean or k == redo:
            return out, k, clean
    raise AssertionError("unreachable")


STAGE_LINE = re.compile(r"^\u2713 (?P<what>.*?) \((?P<s>[0-9.]+) s\)\s*$")
TOTAL_LINE = re.compile(r"demo took (?P<s>[0-9.]+) s")


def run_demo_process(out: Path, demo_args: list[str], baseline: bool, src: str | None = None) -> tuple[float, dict[str, float], float | None, float]:
    """Wall seconds of one demo process, its per-stage lines, its own total and its CPU seconds
    (user + system of the process and its workers: less sensitive than wall time to what else
    the machine runs). ``src``: import lingonav from this source folder (a snapshot of another tree)."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = ([sys.executable, str(Path(__file__).resolve()), "--baseline-demo", "--out", str(out), *demo_args] if baseline
           else [sys.executable, "-m", "lingonav.cli", "demo", "--out", str(out), *demo_args])
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, check=False, cwd=ROOT, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if p.returncode != 0:
        raise SystemExit(f"demo failed ({' '.join(cmd)}):\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")
    stages, total = {}, None
    for line in p.stdout.splitlines():
        m = STAGE_LINE.match(line.strip())
        if m:
            what = m.group("what").split(":")[0]
            stages[what] = stages.get(what, 0.0) + float(m.group("s"))
        t = TOTAL_LINE.search(line)
        if t:
            total = float(t.group("s"))
    return wall, stages, total, cpu


def _clear_map_caches(scenes: Sequence[Any]) -> None:
    for sc in scenes:
        for k in [k for k in sc.cache if isinstance(k, tuple) and k and k[0] == "topdown_image"]:
            del sc.cache[k]


def bench_stages(root: Path, houses: int, episodes: int, trials: int, work: Path, quick: bool = False) -> dict[str, Any]:
    """Interleaved stage timings on the demo output in ``root`` (written by a demo run).

    ``quick``: PointNav only (its runs are all ``root`` needs), the first two maps, no warm-up round."""
    from lingonav import demo
    from lingonav.datasets.generate import Dataset
    from lingonav.evaluation.runner import read_log
    from lingonav.report import Report, ReportOptions
    from lingonav.world.topdown import save_topdown, save_topdown_image

    ds = Dataset(root / "data")
    tasks = demo.DEMO_TASKS[:1] if quick else demo.DEMO_TASKS
    per_task = {}
    for task in tasks:
        eps = ds.episodes(task, "val_unseen")
        per_task[task] = (eps, ds.scenes_for(eps), {e.episode_id: e for e in eps})
    jobs = []
    for task, (eps, scenes, by_id) in per_task.items():
        for agent in demo.DEMO_AGENTS:
            run_dir = root / "runs" / f"{task}_{agent}"
            by_order = {r["episode_id"]: r for r in read_log(run_dir / "trajectories.jsonl")}
            recs = [by_order[e.episode_id] for e in eps if e.episode_id in by_order][:3]
            jobs += [(s, work / "maps" / p.relative_to(root), o) for s, p, o in demo.map_jobs(task, agent, recs, by_id, scenes, run_dir)]
    if quick:
        jobs = jobs[:2]
    report_tasks = tasks
    all_scenes = [s for _eps, scenes, _ in per_task.values() for s in scenes.values()]

    def t_dataset() -> float:
        d = work / "data"
        shutil.rmtree(d, ignore_errors=True)
        t0 = time.perf_counter()
        demo.make_dataset(d, houses, episodes, 0)
        return time.perf_counter() - t0

    def t_dataset_workers() -> float:
        from lingonav.parallel import Executor

        d = work / "data_workers"
        shutil.rmtree(d, ignore_errors=True)
        t0 = time.perf_counter()
        with Executor("local", workers=_default_workers()) as ex:
            demo.make_dataset(d, houses, episodes, 0, executor=ex if ex.workers > 1 else None)
        return time.perf_counter() - t0

    def t_evaluate() -> float:
        shutil.rmtree(work / "runs", ignore_errors=True)  # evaluate() resumes from an existing log
        t0 = time.perf_counter()
        for task, (eps, scenes, _) in per_task.items():
            for agent in demo.DEMO_AGENTS:
                demo.evaluate_run(task, agent, eps, scenes, work / "runs" / f"{task}_{agent}", root / "data", 0)
        return time.perf_counter() - t0

    def t_maps(writer: Callable[..., Path]) -> Callable[[], float]:
        def run() -> float:
            _clear_map_caches(all_scenes)
            t0 = time.perf_counter()
            for scene, path, options in jobs:
                writer(scene, path, **options)
            return time.perf_counter() - t0
        return run

    reports = {task: Report([root / "runs" / f"{task}_{a}" for a in demo.DEMO_AGENTS], ReportOptions(details=demo.REPORT_DETAILS))
               for task in report_tasks}

    def t_plots(old: bool) -> Callable[[], float]:
        def run() -> float:
            undo = use_old_plots() if old else (lambda: None)
            try:
                t0 = time.perf_counter()
                for rep in reports.values():
                    rep._plots()
                return time.perf_counter() - t0
            finally:
                undo()
        return run

    def t_reports(old: bool) -> Callable[[], float]:
        def run() -> float:
            undo = use_old_plots() if old else (lambda: None)
            try:
                t0 = time.perf_counter()
                for task in report_tasks:
                    Report([root / "runs" / f"{task}_{a}" for a in demo.DEMO_AGENTS],
                           ReportOptions(details=demo.REPORT_DETAILS)).write(work / f"report_{task}.html")
                return time.perf_counter() - t0
            finally:
                undo()
        return run

    cases: dict[str, Callable[[], float]] = {
        "dataset": t_dataset, "dataset_workers": t_dataset_workers, "evaluate": t_evaluate,
        "maps": t_maps(save_topdown_image), "maps_baseline": t_maps(save_topdown),
        "plots": t_plots(False), "plots_baseline": t_plots(True),
        "reports": t_reports(False), "reports_baseline": t_reports(True),
    }
    if not quick:
        for f in cases.values():
            f()  # warm-up round: imports, fonts, numba kernels, file caches
    times: dict[str, list[float]] = {k: [] for k in cases}
    cpu_times: dict[str, list[float]] = {k: [] for k in cases}
    discarded: dict[str, int] = {k: 0 for k in cases}
    unclean: dict[str, int] = {k: 0 for k in cases}
    order = list(cases)
    for r in range(trials):
        # Interleaved: every case once per round, each pair (new, baseline) adjacent, the
        # order reversed on odd rounds so that neither side always runs first.
        for k in (order if r % 2 == 0 else order[::-1]):
            (t, cpu), n, clean = warm_trial(with_cpu(cases[k]))
            times[k].append(t)
            cpu_times[k].append(cpu)
            discarded[k] += n
            unclean[k] += not clean
    out = {k: stats(v) | {"cpu": stats(cpu_times[k]), "discarded_compiling_trials": discarded[k],
                          "kept_trials_during_compiles": unclean[k]}
           for k, v in times.items()}
    out["maps"]["maps"] = len(jobs)
    out["dataset_workers"]["workers"] = _default_workers()
    out["reports"]["reports"] = len(report_tasks)
    return out


#: End-to-end variants, in trial order (reversed on odd trials); ``demo_src_baseline`` is added with --baseline-src.
E2E_VARIANTS: tuple[str, ...] = ("demo", "demo_workers", "demo_baseline")


def _default_workers() -> int:
    """Workers of the ``demo_workers`` variant and the ``dataset_workers`` stage: one per core."""
    from lingonav.parallel import default_workers

    return default_workers()


def ratio(base: dict[str, Any], new: dict[str, Any]) -> dict[str, float]:
    return {"median": base["median_s"] / new["median_s"], "best": base["best_s"] / new["best_s"]}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "--baseline-demo":
        return baseline_demo(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run for the tests: a tiny demo (3 houses, 2 episodes) built in this process, one "
                         "trial of each stage on two maps and one report, no end-to-end subprocesses")
    ap.add_argument("--trials", type=int, default=None, help="interleaved trials (default 3; 1 with --quick)")
    ap.add_argument("--src", default=None,
                    help="run the end-to-end demo variants (demo, demo_workers) importing lingonav from this source folder "
                         "instead of the installed one (a snapshot of a tree that others are editing)")
    ap.add_argument("--baseline-src", default=None,
                    help="also time the demo end to end importing lingonav from this source folder (holding lingonav/), "
                         "e.g. a snapshot of HEAD: git archive HEAD src | tar -x -C /tmp/base; --baseline-src /tmp/base/src")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    from rich.console import Console
    from rich.table import Table

    console = Console()
    houses, episodes = (3, 2) if args.quick else (20, 15)
    trials = args.trials or (1 if args.quick else 3)
    demo_args = ["--houses", str(houses), "--episodes", str(episodes)]
    load_before = load()
    work = Path(tempfile.mkdtemp(prefix="demo_bench_"))
    end_to_end: dict[str, Any] = {}
    try:
        if args.quick:
            from lingonav import demo

            from lingonav.datasets.generate import Dataset

            root = work / "warm"
            demo.make_dataset(root / "data", houses, episodes, 0)
            eps = Dataset(root / "data").episodes("pointnav", "val_unseen")
            scenes = Dataset(root / "data").scenes_for(eps)
            for agent in demo.DEMO_AGENTS:
                demo.evaluate_run("pointnav", agent, eps, scenes, root / "runs" / f"pointnav_{agent}", root / "data", 0)
        else:
            console.print(f"warm-up demo run (fills numba's cache; {houses} houses, {episodes} episodes per house)")
            run_demo_process(work / "warm", demo_args, baseline=False)
            if args.src:
                console.print(f"warm-up demo run of {args.src} (its own numba cache)")
                run_demo_process(work / "warm_own", demo_args, baseline=False, src=args.src)
            if args.baseline_src:
                console.print(f"warm-up demo run of {args.baseline_src} (its own numba cache)")
                run_demo_process(work / "warm_src", demo_args, baseline=False, src=args.baseline_src)
            variants = E2E_VARIANTS + (("demo_src_baseline",) if args.baseline_src else ())
            e2e: dict[str, list[float]] = {v: [] for v in variants}
            cpu_s: dict[str, list[float]] = {v: [] for v in variants}
            own: dict[str, list[Any]] = {v: [] for v in variants}
            for k in range(trials):
                for name in (variants if k % 2 == 0 else variants[::-1]):
                    extra = ["--workers", str(_default_workers())] if name == "demo_workers" else []
                    src = args.baseline_src if name == "demo_src_baseline" else args.src if name in ("demo", "demo_workers") else None
                    (wall, lines, total, cpu), n, clean = warm_trial(
                        lambda name=name, k=k, extra=extra, src=src: run_demo_process(
                            work / f"{name}_{k}", demo_args + extra, baseline=name == "demo_baseline", src=src))
                    e2e[name].append(wall)
                    cpu_s[name].append(cpu)
                    own[name].append({"stages_s": lines, "demo_total_s": total, "discarded_compiling_trials": n,
                                      "kept_trial_during_compiles": not clean})
                    console.print(f"  trial {k + 1}/{trials} {name}: {wall:.1f} s ({cpu:.1f} s CPU)")
            end_to_end = {n: stats(v) | {"cpu": stats(cpu_s[n]), "demo_lines": own[n]} for n, v in e2e.items()}
        console.print("stages (interleaved, in-process)")
        stages = bench_stages(work / "warm", houses, episodes, trials, work / "stages", quick=args.quick)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    load_after = load()
    cpus = os.cpu_count() or 1
    peak = max(load_before["1min"], load_after["1min"])
    loaded = peak > LOADED_PER_CORE * cpus

    comparisons = {k: ratio(stages[k + "_baseline"], stages[k]) for k in ("maps", "plots", "reports")}
    t = Table(title=f"lingonav demo ({houses} houses, {episodes} episodes/house; {trials} interleaved trial(s))")
    for col in ("measurement", "best s", "median s", "baseline best s", "baseline median s", "speed-up (median)"):
        t.add_column(col, justify="left" if col == "measurement" else "right")
    share: dict[str, float] = {}
    meets = None
    if end_to_end:
        new = end_to_end["demo"]
        for base_name, key, label in (("demo_baseline", "end_to_end", "vs Matplotlib drawing"),
                                      ("demo_workers", "end_to_end_vs_workers", f"vs --workers {_default_workers()}"),
                                      ("demo_src_baseline", "end_to_end_vs_src_baseline", "vs --baseline-src")):
            if base_name not in end_to_end:
                continue
            old = end_to_end[base_name]
            comparisons[key] = ratio(old, new)
            comparisons[key + "_cpu"] = ratio(old["cpu"], new["cpu"])
            t.add_row(f"demo end to end, {label} (subprocess, warm numba cache)", f"{new['best_s']:.2f}", f"{new['median_s']:.2f}",
                      f"{old['best_s']:.2f}", f"{old['median_s']:.2f}", f"{comparisons[key]['median']:.2f}x")
            t.add_row("  the same, CPU seconds (user + system, workers included)", f"{new['cpu']['best_s']:.2f}",
                      f"{new['cpu']['median_s']:.2f}", f"{old['cpu']['best_s']:.2f}", f"{old['cpu']['median_s']:.2f}",
                      f"{comparisons[key + '_cpu']['median']:.2f}x")
        share = {k: stages[k]["median_s"] / new["median_s"] for k in ("dataset", "evaluate", "maps", "reports")}
        meets = new["median_s"] <= TARGET_S
    for k, label in (("maps", f"{stages['maps']['maps']} top-down maps (Pillow vs Matplotlib)"),
                     ("plots", f"report plots, {stages['reports']['reports']} report(s)"),
                     ("reports", f"{stages['reports']['reports']} report(s) whole")):
        b = stages[k + "_baseline"]
        t.add_row(label, f"{stages[k]['best_s']:.2f}", f"{stages[k]['median_s']:.2f}", f"{b['best_s']:.2f}", f"{b['median_s']:.2f}",
                  f"{comparisons[k]['median']:.2f}x")
    for k in ("dataset", "evaluate"):
        pct = f" ({100 * share[k]:.0f}% of the demo)" if share else ""
        t.add_row(f"{k}{pct}", f"{stages[k]['best_s']:.2f}", f"{stages[k]['median_s']:.2f}", "", "", "")
    dw = stages["dataset_workers"]
    t.add_row(f"dataset, {stages['dataset_workers']['workers']} worker(s) vs in-process", f"{dw['best_s']:.2f}", f"{dw['median_s']:.2f}",
              f"{stages['dataset']['best_s']:.2f}", f"{stages['dataset']['median_s']:.2f}",
              f"{stages['dataset']['median_s'] / dw['median_s']:.2f}x")
    console.print(t)
    if end_to_end:
        new = end_to_end["demo"]
        console.print(f"target: demo <= {TARGET_S:.0f} s on 2 cores: median {new['median_s']:.1f} s "
                      f"({'met' if meets else 'not met'}; best {new['best_s']:.1f} s); its CPU time (user + system) "
                      f"median {new['cpu']['median_s']:.1f} s, about its wall time on idle cores (it runs mostly on one)")
    if loaded:
        console.print(f"machine was loaded (load avg {peak:.2f} on {cpus} cores)")

    result = {
        "benchmark": "demo_bench",
        "size": "quick" if args.quick else "default",
        "settings": {"houses": houses, "episodes_per_house": episodes, "trials": trials, "interleaved": True,
                     "demo_command": "python -m lingonav.cli demo --out <fresh dir> " + " ".join(demo_args),
                     "baseline": "the same demo with Matplotlib maps (save_topdown) and the pre-issue-21 report plots "
                                 "(pyplot + tight_layout), via demo_bench.py --baseline-demo",
                     "end_to_end_variants": {"demo": "the demo as it is (default: one process)",
                                             "demo_workers": "the same with --workers <cores> (speedups.end_to_end_vs_workers: "
                                                             "its time over the default's; above 1 means the workers lose)",
                                             "demo_baseline": "the demo with the Matplotlib drawing patched back in",
                                             "demo_src_baseline": "the demo of --baseline-src (if given)"},
                     "src": args.src, "baseline_src": args.baseline_src, "workers": None if args.quick else _default_workers(),
                     "numba_cache": "warm (one untimed demo run first)" if not args.quick else "as found (quick)",
                     "end_to_end": "skipped in --quick" if args.quick else "subprocess per trial, fresh --out"},
        "machine": {"cpu_count": cpus, "load_before": load_before, "load_after": load_after, "loaded": loaded,
                    "platform": platform.platform(), "python": sys.version.split()[0]},
        "target_s": TARGET_S,
        "target_met": meets,
        "target_note": "target_met compares the median wall time, which a loaded machine inflates (see machine.loaded); "
                       "end_to_end.demo.cpu is the demo's CPU time, about its wall time on idle cores",
        "end_to_end": end_to_end or None,
        "stages": stages,
        "stage_share_of_demo_median": share or None,
        "speedups": comparisons,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    console.print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
