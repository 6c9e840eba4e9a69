"""Rebuild the README's benchmark section from the JSON files in ``benchmarks/results/``.

    .venv/bin/python benchmarks/readme_tables.py          # print the markdown
    .venv/bin/python benchmarks/readme_tables.py --write  # replace it in README.md

Every number in that section comes from a result file written by a benchmark script; this
script only formats them, so the README cannot drift from the measurements.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

HERE = Path(__file__).parent
RESULTS = HERE / "results"
README = HERE.parent / "README.md"
START, END = "<!-- bench:start -->", "<!-- bench:end -->"


def _load(name: str) -> dict | None:
    p = RESULTS / f"{name}.json"
    return json.loads(p.read_text()) if p.exists() else None


def _machine(d: dict) -> str:
    m = d.get("machine", {})
    return f"{m.get('cpus', m.get('cpu_count', '?'))} cores"


def world() -> list[str]:
    d = _load("world_bench")
    if d is None:
        return []
    out = ["### World (`benchmarks/world_bench.py`, one core)", "", "| measurement | value | baseline / target |", "|---|---|---|"]
    for r in d["houses"]:
        target = " (target 100/s)" if r["rooms"] == 8 else ""
        out.append(f"| {r['rooms']}-room houses per second, with navigation graph | {r['houses_per_s']:.0f} | {target} |")
    a = d["apsp"]
    out.append(
        f"| all-pairs shortest paths, 90 MP3D graphs ({a['nodes_total']} nodes) | {a['scipy_seconds'] * 1000:.0f} ms "
        f"| networkx {a['networkx_seconds'] * 1000:.0f} ms: **{a['speedup']:.1f}x** (target 20x) |"
    )
    return out + [""]


def sim() -> list[str]:
    r = _load("render_bench")
    g = _load("graphsim_bench")
    out = []
    if r is not None:
        out += ["### Renderer (`benchmarks/render_bench.py`; numba raycaster, per-column fast path)", "",
                "| output | best frames/s | target |", "|---|---|---|"]
        for k, v in r["best_fps"].items():
            out.append(f"| {k} | {v:,.0f} | {r['targets_fps'][k]:,.0f} |")
        mem = r["memory"]
        out.append(f"| extra memory, batch {mem['batch']} at 128x128 | {mem['tracemalloc_peak_mib']:.0f} MiB | < 1024 MiB |")
        out.append("")
        if r.get("tilted") or r.get("bound"):
            out += ["Frames/s are absolute and move with the state of the shared host from run to run; the ratios below are "
                    f"measured interleaved within one run (size {r.get('size', 'default')}, 1 thread):", "",
                    "| | resolution | median | best | target |", "|---|---|---|---|---|"]
            for t in r.get("tilted", []):
                out.append(f"| tilted view cost / level view cost | {t['config']} | {t['tilted_over_level']['median']:.2f}x "
                           f"| {t['tilted_over_level']['best']:.2f}x | <= {t['target_tilted_over_level']:.0f}x |")
            for t in r.get("tilted", []):
                if "exact_over_level" in t:
                    out.append(f"| the same, `tilt=\"exact\"` (one ray per pixel's image) | {t['config']} | "
                               f"{t['exact_over_level']['median']:.2f}x | {t['exact_over_level']['best']:.2f}x | |")
            for b in r.get("baseline") or []:
                out.append(f"| level view cost / the same in {r['settings'].get('baseline_src', 'the baseline tree')} | {b['config']} "
                           f"| {b['level_cost_over_baseline']['median']:.2f}x | {b['level_cost_over_baseline']['best']:.2f}x | |")
            for b in r.get("bound", []):
                out.append(f"| renderer time / minimal textured raycaster | {b['resolution']} | {b['renderer_over_bound']['median']:.2f}x "
                           f"| {b['renderer_over_bound']['best']:.2f}x | <= {b['target_renderer_over_bound']:.0f}x |")
            out.append("")
        out += _threads_table(r.get("threads", []))
    if g is not None:
        out += ["### GraphSim and GridSim (`benchmarks/graphsim_bench.py`, real MP3D graphs)", "",
                "GraphSim against a plain Python loop over precomputed neighbour tables (the fair baseline) and the "
                "networkx loop, best of interleaved trials.", "",
                "| batch | GraphSim agent-steps/s | vs table loop: step | step + observations | vs networkx loop | GridSim agent-steps/s |",
                "|---|---|---|---|---|---|"]
        grid = {row["batch"]: row for row in g["gridsim"]["rows"]}
        for row in g["graphsim"]["rows"]:
            gs = grid.get(row["batch"], {}).get("gridsim_agent_steps_per_s")
            out.append(
                f"| {row['batch']} | {row['graphsim_agent_steps_per_s']:,.0f} | {row.get('speedup_vs_table_loop', float('nan')):.1f}x "
                f"| {row.get('step_obs_speedup_vs_table_loop', float('nan')):.1f}x | {row['speedup']:.0f}x "
                f"| {'' if gs is None else f'{gs:,.0f}'} |"
            )
        out.append("")
    return out


def _threads_table(rows: list[dict]) -> list[str]:
    """Frames/s with ``RenderConfig(threads=2)`` (the policy) and forced onto 2 threads, over 1
    thread, per configuration, view and batch (medians of interleaved trials, wall clock)."""
    if not rows:
        return []
    batches = sorted({r["batch"] for r in rows})
    out = ["Two threads against one (medians of interleaved trials, wall clock): `RenderConfig(threads=2)`, the renderer's "
           "policy, over 1 thread (target >= 1: never slower), and in brackets the same forced onto 2 threads.", "",
           "| output | view | " + " | ".join(f"batch {b}" for b in batches) + " |", "|---|---|" + "---|" * len(batches)]
    keys = list(dict.fromkeys((r["config"], r["view"]) for r in rows))  # the benchmark's order
    for config, view in keys:
        cells = {r["batch"]: r for r in rows if r["config"] == config and r["view"] == view}
        out.append(f"| {config} | {view} | " + " | ".join(
            f"{cells[b]['policy_over_one']['median']:.2f}x ({cells[b]['forced_over_one']['median']:.2f}x)" if b in cells else ""
            for b in batches) + " |")
    return out + [""]


def evaluation() -> list[str]:
    d = _load("eval_bench")
    if d is None:
        return []
    s, x = d["seconds"], d["speedup"]
    return [
        "### R2R evaluation (`benchmarks/eval_bench.py`, 2,349 real val_unseen trajectories)", "",
        "| | lingonav | networkx (official method) | speed-up |", "|---|---|---|---|",
        f"| R2R metrics, compute | {s['lingonav_compute_r2r']:.3f} s | {s['networkx_compute_r2r']:.3f} s | {x['compute_r2r']:.1f}x |",
        f"| all metrics + nDTW/SDTW/CLS (+ 95% CIs for lingonav) | {s['lingonav_compute_all_with_ci']:.3f} s | {s['networkx_compute_all']:.3f} s | {x['compute_all']:.1f}x |",
        f"| end to end incl. reading files, all metrics | {s['lingonav_compute_all_with_ci'] + s['lingonav_io']:.3f} s | {s['networkx_compute_all'] + s['networkx_io']:.3f} s | {x['end_to_end_all']:.1f}x |",
        "",
    ]


def _load_note(d: dict) -> str:
    m = d.get("machine", {})
    before = m.get("load_before")
    one = before.get("1min") if isinstance(before, dict) else (before[0] if isinstance(before, list) and before else None)
    if m.get("loaded") and one is not None:
        return f" Measured while the machine was loaded (load average {one:.1f} on {m.get('cpu_count', '?')} cores)."
    return ""


def evaluation_process() -> list[str]:
    d = _load("eval_process_bench")
    if d is None:
        return []
    load = d.get("load", {})
    note = (f" Measured while the machine was loaded (load average {load['before'][0]:.1f} on {load.get('cpu_count', '?')} cores)."
            if load.get("loaded") else "")
    out = ["### `lingonav eval r2r` as a whole process (`benchmarks/eval_process_bench.py`)", "",
           "Whole processes (imports, reading, scoring with 95% intervals, writing) against a plain networkx script of "
           "the official evaluation, interleaved." + note, "",
           "| trajectories | lingonav, median (best) | networkx script, median (best) | ratio | peak RSS lingonav / networkx |",
           "|---|---|---|---|---|"]
    for key in ("real", "large"):
        row = d.get(key)
        if not row:
            continue
        ours, nx_ = row["lingonav"], row["networkx"]
        what = f"{row['trajectories']:,}" + (" (real val_unseen)" if key == "real" else " (synthetic)")
        out.append(f"| {what} | {ours['wall_s']['median']:.2f} s ({ours['wall_s']['best']:.2f}) "
                   f"| {nx_['wall_s']['median']:.2f} s ({nx_['wall_s']['best']:.2f}) "
                   f"| {ours['wall_s']['median'] / nx_['wall_s']['median']:.2f}x "
                   f"| {ours['maxrss_mib']['median']:.0f} / {nx_['maxrss_mib']['median']:.0f} MiB |")
    return out + [""]


def cold_start() -> list[str]:
    d = _load("cold_start_bench")
    if d is None:
        return []
    out = [f"### Cold start (`benchmarks/cold_start_bench.py`, first `reset()` + `step()` of `{d['settings']['env']}`)", "",
           "A fresh install has no compiled kernels on disk; a warm one reuses numba's cache." + _load_note(d), "",
           "| numba cache | CPU s, median (best) | wall s, median (best) | of which compiling, CPU s |", "|---|---|---|---|"]
    base = "the baseline tree (`--baseline-src`, HEAD before the change measured)"
    names = {"cold": "cold (first run)", "warm": "warm", "cold_baseline": f"cold, {base}", "warm_baseline": f"warm, {base}"}
    for key, label in names.items():
        r = d["rows"].get(key)
        if r:
            out.append(f"| {label} | {r['cpu_s']['median']:.1f} ({r['cpu_s']['best']:.1f}) | {r['wall_s']['median']:.1f} "
                       f"({r['wall_s']['best']:.1f}) | {r.get('compile_cpu_s_median', 0):.1f} |")
    up = _load("cold_start_bench_look_up")
    if up is not None:
        out += ["", f"The same with LOOK_UP (action {up['settings']['action']}) as the first step, which also compiles the "
                "tilted-camera kernels (`cold_start_bench_look_up.json`)." + _load_note(up), "",
                "| numba cache | CPU s, median (best) | wall s, median (best) | of which compiling, CPU s |", "|---|---|---|---|"]
        for key, label in names.items():
            r = up["rows"].get(key)
            if r:
                out.append(f"| {label} | {r['cpu_s']['median']:.1f} ({r['cpu_s']['best']:.1f}) | {r['wall_s']['median']:.1f} "
                           f"({r['wall_s']['best']:.1f}) | {r.get('compile_cpu_s_median', 0):.1f} |")
    return out + [""]


def demo() -> list[str]:
    d = _load("demo_bench")
    if d is None:
        return []
    e = d["end_to_end"]
    out = ["### The demo (`benchmarks/demo_bench.py`, `lingonav demo` end to end, warm cache)", "",
           "Against the same demo with the previous Matplotlib maps and plots, interleaved." + _load_note(d), "",
           "| | now, median | before, median | speed-up |", "|---|---|---|---|",
           f"| wall time | {e['demo']['median_s']:.1f} s | {e['demo_baseline']['median_s']:.1f} s | {d['speedups']['end_to_end']['median']:.2f}x |",
           f"| CPU time | {e['demo']['cpu']['median_s']:.1f} s | {e['demo_baseline']['cpu']['median_s']:.1f} s | {d['speedups']['end_to_end_cpu']['median']:.2f}x |"]
    for name, key, label in (("demo_workers", "end_to_end_vs_workers", "the same with `--workers <cores>`"),
                             ("demo_src_baseline", "end_to_end_vs_src_baseline", "the baseline tree (`--baseline-src`)")):
        if name in e and key in d["speedups"]:
            out += [f"| wall time vs {label} | {e['demo']['median_s']:.1f} s | {e[name]['median_s']:.1f} s | {d['speedups'][key]['median']:.2f}x |",
                    (f"| CPU time vs {label} | {e['demo']['cpu']['median_s']:.1f} s | {e[name]['cpu']['median_s']:.1f} s | "
                     f"{d['speedups'][key + '_cpu']['median']:.2f}x |")]
    st = d["stages"]
    for k in ("maps", "plots", "reports"):
        if k in st and f"{k}_baseline" in st:
            out.append(f"| {k} stage | {st[k]['median_s']:.2f} s | {st[k + '_baseline']['median_s']:.2f} s | {d['speedups'][k]['median']:.2f}x |")
    return out + [""]


def env() -> list[str]:
    d = _load("env_bench")
    if d is None:
        return []
    m = d.get("machine", {})
    note = " The machine was loaded while it ran." if m.get("loaded") else ""
    out = ["### Task layer cost (`benchmarks/env_bench.py`, Gymnasium vector env vs the raw simulator)", "",
           "Env and raw blocks alternate; the ratio is the median of the per-trial ratios." + note, "",
           "| task | batch | env agent-steps/s | raw simulator | env / raw (target 0.5) |", "|---|---|---|---|---|"]
    for r in d["rows"]:
        out.append(f"| {r['task']} | {r['batch']} | {r['env_steps_per_s']:,.0f} | {r['raw_steps_per_s']:,.0f} | {r['ratio']:.2f} |")
    return out + [""]


def scale() -> list[str]:
    d = _load("scale_bench")
    if d is None:
        return []
    out = [f"### Scaling on one machine (`benchmarks/scale_bench.py`, {d['houses']} houses)", "",
           "| backend | workers | episodes generated/s | speed-up | episodes evaluated/s | speed-up | same metrics |",
           "|---|---|---|---|---|---|---|"]
    for r in d["rows"]:
        out.append(
            f"| {r['backend']} | {r['workers']} | {r['generated_per_s']:.0f} | {r['generation_speedup']:.2f}x "
            f"| {r['evaluated_per_s']:.0f} | {r['evaluation_speedup']:.2f}x | {r['same_metrics_as_1_worker']} |"
        )
    return out + [""]


def _first_table(md: str) -> list[str]:
    """The first markdown table whose header names an agent (else the first table)."""
    lines = md.splitlines()
    tables, i = [], 0
    while i < len(lines):
        if lines[i].startswith("|"):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            tables.append(lines[i:j])
            i = j
        else:
            i += 1
    with_agent = [t for t in tables if "agent" in t[0].lower()]
    return (with_agent or tables or [[]])[0]


def families() -> list[str]:
    out = ["### Task families (`lingonav bench <family>`)", "",
           "The first agent table of each suite's report; the reports hold the rest (ablations, per-split and "
           "per-difficulty tables, training curves, wall times).", ""]
    for fam in ("pointnav", "roomnav", "street", "street_cities2/street", "street_touchdown", "navnf"):
        md = RESULTS / f"{fam}.md"
        if md.exists():
            text = md.read_text()
            first = next((ln for ln in text.splitlines() if ln.startswith("# ")), f"# {fam}")[2:]
            size = (_load(fam) or {}).get("size")  # the run's own record, not a mention in the prose
            if size not in (None, "default") and str(size) not in first:
                first += f" (`--size {size}`, a reduced run)"
            out += [f"**[{first}](benchmarks/results/{fam}.md)**", "", *_first_table(text), ""]
    return out


def build() -> str:
    lines = ["Measured on this project's 2-core CPU machine; each script prints its table and writes the JSON beside it.", ""]
    for part in (world, sim, evaluation, evaluation_process, env, cold_start, demo, scale, families):
        lines += part()
    return "\n".join(lines).rstrip() + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="replace the section in README.md")
    args = ap.parse_args()
    text = build()
    if not args.write:
        print(text)
        return
    readme = README.read_text()
    block = f"{START}\n{text}{END}"
    if START in readme:
        readme = re.sub(re.escape(START) + ".*?" + re.escape(END), lambda _m: block, readme, flags=re.S)
    else:
        readme = readme.rstrip() + "\n\n" + block + "\n"
    README.write_text(readme)
    print(f"updated {README}")


if __name__ == "__main__":
    main()
