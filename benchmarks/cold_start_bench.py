"""Cold start: a new user's first ``gym.make`` + ``reset()`` + ``step()``, with numba's cache empty and warm.

Each trial is a fresh interpreter running::

    import gymnasium as gym; import lingonav.envs
    env = gym.make(ENV_ID, **KWARGS); env.reset(seed=0); env.step(ACTION)

* **cold**: ``NUMBA_CACHE_DIR`` is a new empty folder, as on a fresh install (every kernel the
  task uses is compiled); this is the number issue #21's target (<= 15 s) is about;
* **warm**: the same folder again right after, so the kernels load from numba's on-disk cache
  (the second and later runs);
* **cold_baseline**, **warm_baseline** (with ``--baseline-src DIR``): the same two, importing
  lingonav from ``DIR`` (e.g. ``git archive HEAD src | tar -x -C /tmp/base`` then
  ``--baseline-src /tmp/base/src``), to compare two trees in one run.

``--src DIR`` makes cold and warm import lingonav from ``DIR`` instead of the installed package
(a snapshot of a tree that others are editing).

Trials alternate: each trial runs the pair (cold, warm) and, with a baseline, the pair
(cold_baseline, warm_baseline), the pairs' order swapped on odd trials. Per trial: wall time of the
whole process, its CPU time (``resource.getrusage(RUSAGE_CHILDREN)``, user + system: on a shared
machine the wall time grows with the load, the CPU time much less), the phases (import, make,
reset, step) and, from numba's ``numba:compile`` events, the CPU seconds each lingonav function
spent compiling (self time, nested compilations subtracted) and how many times it was compiled.
Also whether the one-line "compiling kernels" notice (``lingonav.jit``) was printed: it must be
in every cold run and in no warm one. Best and median per variant, the load average before and
after, and ratios cold / warm.

Run: ``.venv/bin/python benchmarks/cold_start_bench.py [--trials 3] [--env lingonav/PointNav-v0]
[--kwargs JSON]`` (``--kwargs``: ``gym.make`` keyword arguments, e.g. ``'{"sensors": []}'`` for
the simulator and task kernels without the renderer); ``--quick`` runs one pair on a tiny blind
env (``houses=1, sensors=()``: no renderer), a few seconds. Writes
``benchmarks/results/cold_start_bench.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 15.0
LOADED_PER_CORE = 1.5
NOTICE = "lingonav: compiling kernels (first run only"

_CHILD = r"""
import json, sys, time
w0 = time.perf_counter(); c0 = time.process_time()
from numba.core import event

class Compiles(event.Listener):
    def __init__(self):
        self.stack, self.rows = [], {}
    def on_start(self, ev):
        self.stack.append([time.process_time(), 0.0])
    def on_end(self, ev):
        t0, child = self.stack.pop()
        total = time.process_time() - t0
        if self.stack:
            self.stack[-1][1] += total
        f = ev.data["dispatcher"].py_func
        if f.__module__.startswith("lingonav"):
            row = self.rows.setdefault(f.__module__ + "." + f.__qualname__, [0, 0.0])
            row[0] += 1
            row[1] += total - child

rec = Compiles()
event.register("numba:compile", rec)
import gymnasium as gym
import lingonav.envs  # noqa: F401
init_cpu = None
if len(sys.argv) > 4 and sys.argv[4] == "preinit":  # numba's one-time set-up, paid by a first compile
    import numba, numpy
    t = time.process_time()
    numba.njit(lambda a: a[0] + 1)(numpy.zeros(2))
    init_cpu = time.process_time() - t
w1 = time.perf_counter(); c1 = time.process_time()
env = gym.make(sys.argv[1], **json.loads(sys.argv[2]))
w2 = time.perf_counter(); c2 = time.process_time()
env.reset(seed=0)
w3 = time.perf_counter(); c3 = time.process_time()
env.step(int(sys.argv[3]))
w4 = time.perf_counter(); c4 = time.process_time()
import numba
try:
    layer = numba.threading_layer()
except ValueError:
    layer = None
print(json.dumps({
    "wall": {"import": w1 - w0, "make": w2 - w1, "reset": w3 - w2, "step": w4 - w3},
    "cpu": {"import": c1 - c0, "make": c2 - c1, "reset": c3 - c2, "step": c4 - c3},
    "compiles": {k: {"count": v[0], "self_cpu_s": v[1]} for k, v in rec.rows.items()},
    "threading_layer": layer,
    "numba_init_cpu_s": init_cpu,
}))
"""


def run_child(env_id: str, kwargs: dict[str, Any], action: int, cache_dir: Path, src: str | None,
              preinit: bool = False) -> dict[str, Any]:
    """One fresh interpreter; returns its wall / CPU seconds, phases, compiles and notice.
    ``preinit``: compile a trivial function first, so numba's one-time set-up is not charged
    to the first lingonav kernel (``numba_init_cpu_s``; for comparing kernels' compile times)."""
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = str(cache_dir)
    env.pop("LINGONAV_JIT_NOTICE", None)
    if src is not None:
        env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, env_id, json.dumps(kwargs), str(action), "preinit" if preinit else "-"],
        capture_output=True, text=True, env=env, cwd=ROOT, check=False,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"cold-start child failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["wall_s"] = wall
    out["cpu_s"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    out["notice_lines"] = [ln for ln in proc.stderr.splitlines() if ln.startswith(NOTICE)]
    return out


def paired(new: list[dict[str, Any]], base: list[dict[str, Any]]) -> dict[str, Any]:
    """CPU seconds of ``new`` minus ``base``, trial by trial: median, range and how many are below 0."""
    d = [a["cpu_s"] - b["cpu_s"] for a, b in zip(new, base)]
    return {"median": statistics.median(d), "min": min(d), "max": max(d), "negative": sum(x < 0 for x in d), "trials": d}


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    walls = [r["wall_s"] for r in runs]
    cpus = [r["cpu_s"] for r in runs]
    phases = {p: statistics.median(r["wall"][p] for r in runs) for p in ("import", "make", "reset", "step")}
    phases_cpu = {p: statistics.median(r["cpu"][p] for r in runs) for p in ("import", "make", "reset", "step")}
    names = sorted({k for r in runs for k in r["compiles"]})
    compiles = {}
    for k in names:
        rows = [r["compiles"].get(k, {"count": 0, "self_cpu_s": 0.0}) for r in runs]
        compiles[k] = {"count": max(x["count"] for x in rows), "self_cpu_s_median": statistics.median(x["self_cpu_s"] for x in rows)}
    compiles = dict(sorted(compiles.items(), key=lambda kv: -kv[1]["self_cpu_s_median"]))
    return {
        "wall_s": {"best": min(walls), "median": statistics.median(walls), "trials": walls},
        "cpu_s": {"best": min(cpus), "median": statistics.median(cpus), "trials": cpus},
        "phases_wall_s_median": phases,
        "phases_cpu_s_median": phases_cpu,
        "compile_cpu_s_median": statistics.median(sum(c["self_cpu_s"] for c in r["compiles"].values()) for r in runs),
        "compiles": compiles,
        "notice_printed": [len(r["notice_lines"]) for r in runs],
        "notice": next((r["notice_lines"][0] for r in runs if r["notice_lines"]), None),
        "threading_layer": runs[0]["threading_layer"],
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="lingonav/PointNav-v0")
    ap.add_argument("--action", type=int, default=1, help="the first step's action (default 1, FORWARD)")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--src", default=None, help="import lingonav from this source folder (holding lingonav/) instead of the installed one")
    ap.add_argument("--baseline-src", default=None, help="a lingonav source folder (holding lingonav/) to time cold as well")
    ap.add_argument("--kwargs", default=None, help="gym.make keyword arguments as JSON (default: none, the env's defaults)")
    ap.add_argument("--kernel-trials", type=int, default=0,
                    help="also compare the simulator's and task's kernels alone: this many cold runs of a tiny blind env "
                         "per tree (interleaved with --baseline-src), numba's one-time set-up compiled first and left out")
    ap.add_argument("--quick", action="store_true", help="one cold/warm pair of a tiny blind env (a few seconds)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "cold_start_bench.json"))
    args = ap.parse_args(argv)
    kwargs: dict[str, Any] = {"houses": 1, "episodes_per_house": 2, "sensors": []} if args.quick else {}
    if args.kwargs:
        kwargs = json.loads(args.kwargs)
    trials = 1 if args.quick else max(1, args.trials)
    pairs = [("cold", "warm")] + ([("cold_baseline", "warm_baseline")] if args.baseline_src else [])
    variants = [v for pair in pairs for v in pair]
    console = Console()
    cpus = os.cpu_count() or 1
    load_before = list(os.getloadavg())
    runs: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
    tmp = Path(tempfile.mkdtemp(prefix="lingonav-cold-"))
    try:
        for t in range(trials):
            for cold_name, warm_name in (pairs if t % 2 == 0 else pairs[::-1]):
                src = args.baseline_src if cold_name == "cold_baseline" else args.src
                cache = tmp / f"{cold_name}{t}"
                cache.mkdir()
                runs[cold_name].append(run_child(args.env, kwargs, args.action, cache, src))
                runs[warm_name].append(run_child(args.env, kwargs, args.action, cache, src))
            console.print(f"trial {t + 1}/{trials}: " + ", ".join(
                f"{v} {runs[v][-1]['wall_s']:.1f} s ({runs[v][-1]['cpu_s']:.1f} s CPU)" for v in variants))
        kernel_runs: dict[str, list[dict[str, Any]]] = {}
        if args.kernel_trials > 0:
            blind = {"houses": 1, "episodes_per_house": 2, "sensors": []}
            trees = [("kernels", args.src)] + ([("kernels_baseline", args.baseline_src)] if args.baseline_src else [])
            kernel_runs = {name: [] for name, _ in trees}
            for t in range(args.kernel_trials):
                for name, src in (trees if t % 2 == 0 else trees[::-1]):
                    cache = tmp / f"{name}{t}"
                    cache.mkdir()
                    kernel_runs[name].append(run_child(args.env, blind, args.action, cache, src, preinit=True))
            console.print("kernel trials: " + ", ".join(
                f"{n} compile {statistics.median(sum(c['self_cpu_s'] for c in r['compiles'].values()) for r in v):.2f} s CPU (median)"
                for n, v in kernel_runs.items()))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load_after = list(os.getloadavg())
    peak = max(load_before[0], load_after[0])
    loaded = peak > LOADED_PER_CORE * cpus
    rows = {v: summarise(runs[v]) for v in variants}
    cold, warm = rows["cold"], rows["warm"]
    kernels: dict[str, Any] = {}
    for name, v in kernel_runs.items():
        totals = [sum(c["self_cpu_s"] for c in r["compiles"].values()) for r in v]
        per_fn = sorted({k for r in v for k in r["compiles"]})
        kernels[name] = {
            "compile_cpu_s": {"best": min(totals), "median": statistics.median(totals), "trials": totals},
            "numba_init_cpu_s_median": statistics.median(r["numba_init_cpu_s"] for r in v),
            "per_function_self_cpu_s_median": {k: statistics.median(r["compiles"].get(k, {"self_cpu_s": 0.0})["self_cpu_s"] for r in v)
                                               for k in per_fn},
        }
    if "kernels_baseline" in kernels:
        kb, kn = kernels["kernels_baseline"]["compile_cpu_s"], kernels["kernels"]["compile_cpu_s"]
        kernels["baseline_over_new_median"] = kb["median"] / kn["median"]
        kernels["baseline_over_new_best"] = kb["best"] / kn["best"]
        diffs = [a - b for a, b in zip(kn["trials"], kb["trials"])]
        kernels["new_minus_baseline_paired_s"] = {"median": statistics.median(diffs), "negative": sum(x < 0 for x in diffs),
                                                  "trials": diffs}
    result: dict[str, Any] = {
        "benchmark": "cold_start",
        "size": "quick" if args.quick else "default",
        "settings": {"env": args.env, "kwargs": kwargs, "action": args.action, "trials": trials,
                     "src": args.src, "baseline_src": args.baseline_src, "kernel_trials": args.kernel_trials,
                     "order": "per trial: " + "; ".join(", ".join(p) for p in pairs) + (" (pairs swapped on odd trials)" if len(pairs) > 1 else "")},
        "target_s": TARGET_S,
        "machine": {"cpu_count": cpus, "load_before": load_before, "load_after": load_after, "loaded": loaded,
                    "platform": platform.platform(), "python": platform.python_version()},
        "rows": rows,
        "kernels": kernels or None,
        "kernels_note": ("--kernel-trials: cold runs of a tiny blind env (houses=1, sensors=[]) per tree, a trivial "
                         "function compiled first so numba's one-time set-up is not charged to the first kernel; "
                         "compile_cpu_s sums the self CPU of every lingonav function compiled") if kernels else None,
        "ratios": {
            "cold_over_warm_wall_median": cold["wall_s"]["median"] / warm["wall_s"]["median"],
            "cold_over_warm_cpu_median": cold["cpu_s"]["median"] / warm["cpu_s"]["median"],
            **({"baseline_over_cold_wall_median": rows["cold_baseline"]["wall_s"]["median"] / cold["wall_s"]["median"],
                "baseline_over_cold_cpu_median": rows["cold_baseline"]["cpu_s"]["median"] / cold["cpu_s"]["median"],
                "baseline_over_cold_cpu_best": rows["cold_baseline"]["cpu_s"]["best"] / cold["cpu_s"]["best"],
                "baseline_over_warm_wall_median": rows["warm_baseline"]["wall_s"]["median"] / warm["wall_s"]["median"],
                "baseline_over_warm_cpu_median": rows["warm_baseline"]["cpu_s"]["median"] / warm["cpu_s"]["median"],
                "baseline_over_warm_cpu_best": rows["warm_baseline"]["cpu_s"]["best"] / warm["cpu_s"]["best"],
                # Trial k of a variant and of its baseline ran back to back: their differences
                # cancel much of the load's drift (negative: the tree measured is cheaper).
                **{f"{v}_minus_baseline_cpu_s_paired": paired(runs[v], runs[v + "_baseline"]) for v in ("cold", "warm")}}
               if args.baseline_src else {}),
        },
        "meets_target": {"wall_best": cold["wall_s"]["best"] <= TARGET_S, "wall_median": cold["wall_s"]["median"] <= TARGET_S,
                         "cpu_median": cold["cpu_s"]["median"] <= TARGET_S},
    }  # fmt: skip
    table = Table(title=f"cold start: {args.env} first reset() + step({args.action})")
    for col in ("variant", "wall best s", "wall median s", "cpu best s", "cpu median s", "compile cpu s",
                "import / make / reset+step cpu s", "notice"):
        table.add_column(col, justify="right" if col != "variant" else "left")
    for v, r in rows.items():
        ph = r["phases_cpu_s_median"]
        table.add_row(v, f"{r['wall_s']['best']:.1f}", f"{r['wall_s']['median']:.1f}", f"{r['cpu_s']['best']:.1f}",
                      f"{r['cpu_s']['median']:.1f}", f"{r['compile_cpu_s_median']:.1f}",
                      f"{ph['import']:.2f} / {ph['make']:.2f} / {ph['reset'] + ph['step']:.2f}", str(r["notice_printed"]))  # fmt: skip
    console.print(table)
    top = Table(title="cold: compile CPU s per lingonav function (median, self)")
    top.add_column("function")
    top.add_column("compiled", justify="right")
    top.add_column("cpu s", justify="right")
    for k, c in list(cold["compiles"].items())[:12]:
        top.add_row(k, str(c["count"]), f"{c['self_cpu_s_median']:.2f}")
    console.print(top)
    console.print(f"cold / warm: {result['ratios']['cold_over_warm_wall_median']:.2f}x wall; target <= {TARGET_S:.0f} s cold: "
                  f"best {'met' if result['meets_target']['wall_best'] else 'NOT met'}, median "
                  f"{'met' if result['meets_target']['wall_median'] else 'NOT met'}")  # fmt: skip
    if loaded:
        console.print(f"machine was loaded (load avg {peak:.2f} on {cpus} cores)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    console.print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
