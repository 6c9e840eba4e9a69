"""Benchmark: ``lingonav eval r2r`` as a whole process against a plain networkx script.

What a user pays for, from ``python`` starting to the table printed: interpreter start,
imports, reading the episode, results and connectivity files, shortest paths, scoring and
(ours) nDTW, SDTW, CLS and 1,000-resample bootstrap intervals of every metric. The baseline
is ``benchmarks/r2r_eval_networkx.py``: Matterport3DSimulator's ``tasks/R2R/eval.py`` logic
(``load_nav_graphs``, ``nx.all_pairs_dijkstra_path_length`` per scan, item-by-item NE, OE,
TL, SR, OSR, SPL means, no intervals) as a standalone script.

Two workloads:

* **real**: the 2,349 val_unseen shortest-agent trajectories
  (``shared/data/mp3d/val_unseen_shortest_agent.json``) on their 11 scans, with the episode
  file built from them as ``eval_bench.py`` builds it;
* **large** (default 100,000 trajectories): the real trajectories repeated with fresh
  ``path_id``\\ s and perturbed per copy (seeded): unchanged, stopped early, overshooting the
  goal by one or two random hops, or with a detour to a random neighbour and back, turns in
  place kept, so SR, SPL, nDTW and CLS are no longer all 1; the matching episode file has the
  real reference paths under the new ids (the last path gets fewer instructions so the count
  is exact).

Every trial is a fresh subprocess on a warm page cache (one untimed run of each first),
ours and the baseline interleaved (A, B, A, B, ...). In process, the bootstrap of the large
case's size is timed with the default resample blocks against 8x larger ones (interleaved). Reported per side: best and median
wall time, user + system CPU time, and peak RSS of that child (``os.wait4``'s rusage; the
largest ``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss`` seen is recorded too), the ratios
of the medians, and the machine's load before and after. One ``python -X importtime``
run of ours records the import time and whether numba, SciPy, torch or matplotlib were
imported. Both sides' means are compared (they must agree to 1e-9). Targets: real
whole-process time below the baseline's; large: peak RSS <= 800 MiB and time <= 2x the
baseline's. Default: 5 trials of the real case, 3 of the large one; ``--quick`` (a test runs it) uses one
of each and a 2,000-trajectory large case.

Run: ``.venv/bin/python benchmarks/eval_process_bench.py [--quick] [--trials N] [--large N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("LINGONAV_DATA", str(ROOT.parent / "shared" / "data"))) / "mp3d"
if not DATA.exists():
    DATA = Path("/work/shared/data/mp3d")
CONN = DATA / "connectivity"
RESULTS = DATA / "val_unseen_shortest_agent.json"
BASELINE = Path(__file__).resolve().parent / "r2r_eval_networkx.py"
OUT = Path(__file__).resolve().parent / "results" / "eval_process_bench.json"
MIB = 1024.0  # ru_maxrss is in KiB on Linux
MEMORY_TARGET_MIB = 800.0
HEAVY = ("numba", "scipy", "torch", "matplotlib", "networkx")


# --- workloads ---------------------------------------------------------------------------------
def write_real(tmp: Path) -> tuple[Path, Path]:
    """The episode file of the real trajectories (the val_unseen episodes are not shipped)."""
    from lingonav.datasets.formats.mp3d import load_connectivity_arrays_dir
    from lingonav.datasets.formats.r2r import (
        episodes_from_trajectories,
        load_r2r_results,
        write_r2r_episodes,
    )

    episodes = tmp / "R2R_val_unseen.json"
    graphs = load_connectivity_arrays_dir(CONN)  # the same episodes as from NavGraphs, without building 90 graphs
    write_r2r_episodes(episodes_from_trajectories(load_r2r_results(RESULTS), graphs), episodes)
    return episodes, RESULTS


def _perturb(steps: list[list], neighbours, rng: np.random.Generator) -> list[list]:
    """One perturbed copy of a trajectory ``[[viewpoint, heading, elevation], ...]`` (always valid)."""
    kind = rng.choice(4, p=[0.4, 0.2, 0.2, 0.2])
    if kind == 0 or len(steps) < 2:
        return [list(s) for s in steps]
    if kind == 1:  # stop early, somewhere after the start
        return [list(s) for s in steps[: int(rng.integers(1, len(steps)))]]
    out = [list(s) for s in steps]
    if kind == 2:  # overshoot the goal by one or two hops
        for _ in range(int(rng.integers(1, 3))):
            nb = neighbours(out[-1][0])
            if nb:
                out.append([nb[int(rng.integers(len(nb)))], out[-1][1], 0.0])
        return out
    t = int(rng.integers(len(out)))  # a detour to a neighbour and back
    nb = neighbours(out[t][0])
    if not nb:
        return out
    side = nb[int(rng.integers(len(nb)))]
    return out[: t + 1] + [[side, out[t][1], 0.0], list(out[t])] + out[t + 1 :]


def write_large(tmp: Path, episodes_path: Path, n: int, seed: int = 0) -> tuple[Path, Path]:
    """``n`` trajectories: the real ones repeated under new path ids, perturbed per copy; and their episode file."""
    from lingonav.datasets.formats.mp3d import load_connectivity_arrays_dir

    real_eps = json.loads(episodes_path.read_text())
    real_res = {r["instr_id"]: r["trajectory"] for r in json.loads(RESULTS.read_text())}
    graphs = load_connectivity_arrays_dir(CONN, scans=sorted({e["scan"] for e in real_eps}))
    scan_of = {e["path_id"]: e["scan"] for e in real_eps}
    adjacency = {}
    for scan, g in graphs.items():
        nb: dict[str, list[str]] = {v: [] for v in g.node_ids}
        for i, j in g.edges.tolist():
            nb[g.node_ids[i]].append(g.node_ids[j])
        adjacency[scan] = nb

    def neighbours_in(scan: str):
        return adjacency[scan].__getitem__

    rng = np.random.default_rng(seed)
    episodes, results = [], []
    copy = 0
    while len(results) < n:
        copy += 1
        for ep in real_eps:
            left = n - len(results)
            if left <= 0:
                break
            k_max = min(len(ep["instructions"]), left)
            pid = copy * 1_000_000 + ep["path_id"]
            episodes.append({**ep, "path_id": pid, "instructions": ep["instructions"][:k_max]})
            nb = neighbours_in(scan_of[ep["path_id"]])
            for k in range(k_max):
                traj = real_res[f"{ep['path_id']}_{k}"]
                results.append({"instr_id": f"{pid}_{k}", "trajectory": _perturb(traj, nb, rng)})
    order = rng.permutation(len(results))  # results in any order, scans interleaved
    results = [results[i] for i in order]
    ep_file, res_file = tmp / f"R2R_large_{n}.json", tmp / f"results_large_{n}.json"
    ep_file.write_text(json.dumps(episodes, separators=(",", ":")))
    res_file.write_text(json.dumps(results, separators=(",", ":")))
    return ep_file, res_file


# --- running one process -----------------------------------------------------------------------
def ours_cmd(episodes: Path, results: Path, out: Path | None = None) -> list[str]:
    cmd = [sys.executable, "-m", "lingonav", "eval", "r2r", "--episodes", str(episodes), "--connectivity", str(CONN),
           "--results", str(results)]
    return cmd + (["--out", str(out)] if out else [])


def nx_cmd(episodes: Path, results: Path) -> list[str]:
    return [sys.executable, str(BASELINE), str(episodes), str(CONN), str(results)]


def run_measured(cmd: list[str]) -> dict:
    """Wall time, CPU time and peak RSS of one run of ``cmd``, its own: a small parent process starts it
    and reaps it with ``os.wait4``, whose rusage is that child's alone (the timer starts at the spawn)."""
    probe = ("import os, subprocess, sys, time, json\n"
             "t0 = time.perf_counter()\n"
             "p = subprocess.Popen(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.PIPE)\n"
             "out = p.stdout.read(); err = p.stderr.read()\n"
             "_, status, ru = os.wait4(p.pid, 0)\n"
             "wall = time.perf_counter() - t0\n"
             "sys.stderr.write(err.decode(errors='replace')[-2000:])\n"
             "print(json.dumps({'wall_s': wall, 'cpu_s': ru.ru_utime + ru.ru_stime, 'maxrss_kib': ru.ru_maxrss,"
             " 'code': os.waitstatus_to_exitcode(status), 'stdout': out.decode(errors='replace')[-4000:]}))\n")
    env = {**os.environ, "COLUMNS": "120"}
    res = subprocess.run([sys.executable, "-c", probe, *cmd], check=False, capture_output=True, text=True, env=env, cwd=ROOT)
    if res.returncode != 0:
        raise RuntimeError(f"probe failed: {res.stderr[-2000:]}")
    rec = json.loads(res.stdout.strip().splitlines()[-1])
    if rec["code"] not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} failed ({rec['code']}):\n{res.stderr[-2000:]}")
    return {"wall_s": rec["wall_s"], "cpu_s": rec["cpu_s"], "maxrss_mib": rec["maxrss_kib"] / MIB, "stdout": rec["stdout"],
            "exit": rec["code"]}


def stats(values: list[float]) -> dict:
    return {"best": min(values), "median": statistics.median(values), "all": values}


def compare(name: str, episodes: Path, results: Path, trials: int, tmp: Path) -> dict:
    """Interleaved trials of ours and the baseline on one workload, after one warm-up run of each."""
    out = tmp / f"ours_{name}.json"
    run_measured(ours_cmd(episodes, results, out))  # warm-up (page cache, .pyc), and our numbers
    nx_check = run_measured(nx_cmd(episodes, results))
    ours_means = {k: v["mean"] for k, v in json.loads(out.read_text())["summary"].items()}
    nx_means = json.loads(nx_check["stdout"].strip().splitlines()[-1])
    max_diff = max(abs(ours_means[k] - v) for k, v in nx_means.items())
    rows: dict[str, list[dict]] = {"lingonav": [], "networkx": []}
    for _ in range(trials):
        rows["lingonav"].append(run_measured(ours_cmd(episodes, results)))
        rows["networkx"].append(run_measured(nx_cmd(episodes, results)))
    side = {}
    for key, trials_ in rows.items():
        side[key] = {m: stats([t[m] for t in trials_]) for m in ("wall_s", "cpu_s", "maxrss_mib")}
        side[key]["exit"] = [t["exit"] for t in trials_]
    ratio = {
        "wall_median_ours_over_networkx": side["lingonav"]["wall_s"]["median"] / side["networkx"]["wall_s"]["median"],
        "wall_best_ours_over_networkx": side["lingonav"]["wall_s"]["best"] / side["networkx"]["wall_s"]["best"],
        "cpu_median_ours_over_networkx": side["lingonav"]["cpu_s"]["median"] / side["networkx"]["cpu_s"]["median"],
    }
    return {"episodes_file": episodes.name, "results_file": results.name, "results_bytes": results.stat().st_size,
            "trajectories": len(json.loads(results.read_text())), "trials": trials, **side, "ratio": ratio,
            "max_abs_diff_of_means": max_diff, "means_networkx": nx_means, "means_lingonav": ours_means}


def import_profile(episodes: Path, results: Path) -> dict:
    """One ``python -X importtime`` run of ours: total import time and which heavy libraries came in."""
    res = subprocess.run([sys.executable, "-X", "importtime", *ours_cmd(episodes, results)[1:]], check=False, capture_output=True,
                         text=True, cwd=ROOT, env={**os.environ, "COLUMNS": "120"})
    rows = [line.split("|") for line in res.stderr.splitlines() if line.startswith("import time:") and "|" in line]
    names = [r[2].strip() for r in rows[1:]]
    self_us = sum(int(r[0].split(":")[1]) for r in rows[1:])
    top = sorted(((int(r[1]), r[2].strip()) for r in rows[1:] if not r[2].startswith("  ")), reverse=True)[:8]
    return {"import_self_total_s": self_us / 1e6, "modules": len(names),
            "heavy_imported": {h: any(n == h or n.startswith(h + ".") for n in names) for h in HEAVY},
            "largest_top_level_s": {name: us / 1e6 for us, name in top}}


def bootstrap_blocks(n: int, rounds: int) -> dict:
    """In-process CPU time of the 1,000-resample bootstrap of 8 metrics of ``n`` episodes with the
    default block size and 8x larger blocks, interleaved, and whether both give the same intervals."""
    from lingonav.metrics import core

    rng = np.random.default_rng(1)
    values = {k: rng.gamma(2.0, 2.0, n) for k in ("TL", "steps", "NE", "OE", "SPL", "nDTW", "SDTW", "CLS")}
    sizes = {"default": core.BOOTSTRAP_BLOCK_CELLS, "8x": 8 * core.BOOTSTRAP_BLOCK_CELLS}
    times: dict[str, list[float]] = {k: [] for k in sizes}
    out = {}
    saved = (core.BOOTSTRAP_SINGLE_BLOCK_CELLS, core.BOOTSTRAP_BLOCK_CELLS)
    try:
        core.BOOTSTRAP_SINGLE_BLOCK_CELLS = 0
        for _ in range(rounds):
            for name, cells in sizes.items():
                core.BOOTSTRAP_BLOCK_CELLS = cells
                t0 = time.process_time()
                out[name] = core.summarize_many(values, n_boot=1000, seed=0)
                times[name].append(time.process_time() - t0)
    finally:
        core.BOOTSTRAP_SINGLE_BLOCK_CELLS, core.BOOTSTRAP_BLOCK_CELLS = saved
    diff = max(abs(a - b) for k in values for a, b in zip(out["default"][k], out["8x"][k]))
    return {"episodes": n, "rounds": rounds, "block_cells": sizes,
            "cpu_s": {k: stats(v) for k, v in times.items()},
            "ratio_median_default_over_8x": statistics.median(times["default"]) / statistics.median(times["8x"]),
            "max_abs_diff_of_intervals": diff}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 trial each, a 2,000-trajectory large case (for the test)")
    ap.add_argument("--trials", type=int, default=None, help="interleaved trials per side (default 5; quick 1)")
    ap.add_argument("--large", type=int, default=None, help="trajectories of the large case (default 100,000; quick 2,000)")
    ap.add_argument("--large-trials", type=int, default=None, help="interleaved trials per side of the large case (default 3; quick 1)")
    ap.add_argument("--out", type=Path, default=OUT, help="JSON output (default benchmarks/results/eval_process_bench.json)")
    args = ap.parse_args(argv)
    trials = args.trials or (1 if args.quick else 5)
    large_n = args.large or (2_000 if args.quick else 100_000)
    large_trials = args.large_trials or (1 if args.quick else 3)
    if not RESULTS.exists():
        print(f"missing {RESULTS}; set LINGONAV_DATA")
        return 1
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="eval_process_bench_") as work:
        tmp = Path(work)
        real_eps, real_res = write_real(tmp)
        large_eps, large_res = write_large(tmp, real_eps, large_n)
        imports = import_profile(real_eps, real_res)
        real = compare("real", real_eps, real_res, trials, tmp)
        large = compare("large", large_eps, large_res, large_trials, tmp)
    blocks = bootstrap_blocks(large_n, 1 if args.quick else 3)
    load_after = os.getloadavg()
    cpus = os.cpu_count() or 1
    loaded = max(load_before[0], load_after[0]) > 1.5 * cpus
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / MIB

    targets = {
        "real_whole_process_faster_than_networkx": real["ratio"]["wall_median_ours_over_networkx"] < 1.0,
        "large_peak_rss_at_most_800_mib": large["lingonav"]["maxrss_mib"]["best"] <= MEMORY_TARGET_MIB,
        "large_time_at_most_2x_networkx": large["ratio"]["wall_median_ours_over_networkx"] <= 2.0,
        "same_means_as_networkx": max(real["max_abs_diff_of_means"], large["max_abs_diff_of_means"]) < 1e-9,
    }
    for name, w in (("real", real), ("large", large)):
        o, b = w["lingonav"], w["networkx"]
        print(f"{name} ({w['trajectories']:,} trajectories, {w['trials']} trials each, interleaved):")
        print(f"  lingonav eval r2r: wall best {o['wall_s']['best']:.3f} s, median {o['wall_s']['median']:.3f} s; "
              f"cpu median {o['cpu_s']['median']:.3f} s; peak RSS {o['maxrss_mib']['best']:.0f} MiB")
        print(f"  networkx script:   wall best {b['wall_s']['best']:.3f} s, median {b['wall_s']['median']:.3f} s; "
              f"cpu median {b['cpu_s']['median']:.3f} s; peak RSS {b['maxrss_mib']['best']:.0f} MiB")
        print(f"  ours / networkx: wall median {w['ratio']['wall_median_ours_over_networkx']:.2f}x, "
              f"best {w['ratio']['wall_best_ours_over_networkx']:.2f}x, cpu {w['ratio']['cpu_median_ours_over_networkx']:.2f}x;"
              f" max |mean difference| {w['max_abs_diff_of_means']:.1e}")
    b = blocks["cpu_s"]
    print(f"bootstrap of {large_n:,} episodes (in process, cpu): default blocks median {b['default']['median']:.3f} s, "
          f"8x larger blocks {b['8x']['median']:.3f} s ({blocks['ratio_median_default_over_8x']:.2f}x); "
          f"max |interval difference| {blocks['max_abs_diff_of_intervals']:.1e}")
    print(f"imports of lingonav eval r2r: {imports['import_self_total_s']:.3f} s, heavy: "
          + ", ".join(f"{k}={'yes' if v else 'no'}" for k, v in imports["heavy_imported"].items()))
    if loaded:
        print(f"machine was loaded (load avg {max(load_before[0], load_after[0]):.2f} on {cpus} cores)")
    print("targets: " + ", ".join(f"{k} = {'met' if v else 'NOT met'}" for k, v in targets.items()))

    report = {
        "benchmark": "eval_process_bench",
        "description": __doc__.strip().splitlines()[0],
        "size": "quick" if args.quick else "full",
        "settings": {"trials": trials, "large_trials": large_trials, "large_trajectories": large_n, "n_boot": 1000, "warm_cache": True,
                     "interleaved": True, "statistic": "best and median of the trials"},
        "real": real,
        "large": large,
        "imports": imports,
        "bootstrap_blocks": blocks,
        "targets": targets,
        "largest_ru_maxrss_children_mib": children,
        "load": {"before": list(load_before), "after": list(load_after), "cpu_count": cpus, "loaded": loaded},
        "machine": {"platform": platform.platform(), "python": sys.version.split()[0], "numpy": np.__version__},
    }
    for w in (report["real"], report["large"]):
        for side in ("lingonav", "networkx"):
            w[side].pop("stdout", None)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
