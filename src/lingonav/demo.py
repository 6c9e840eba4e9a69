"""``lingonav demo``: the main job on the embedded world.

Builds a small dataset of procedural houses (PointNav, RoomNav and ObjectNav episodes),
runs the expert and the random agent on the unseen-house split of each task, prints one
metrics table with 95% bootstrap intervals, and writes a report folder: the dataset, one run
directory per (task, agent) with its trajectory log, ``summary.json`` and top-down maps of a
few episodes with the agent's path against the reference, and one HTML report per task
comparing the two agents episode by episode.

Each stage shows a progress bar while it runs and prints one line when it is done (what it
wrote and how long it took), so a log of the demo says where its time went. The stages are
functions of their own (:func:`make_dataset`, :func:`evaluate_run`, :func:`write_maps`,
:func:`write_report`), which ``benchmarks/demo_bench.py`` times one by one.

The top-down maps are drawn straight from the scene's arrays with Pillow
(:func:`lingonav.world.topdown.save_topdown_image`): a map is an image, not a chart, and
a Matplotlib figure per map cost the demo most of its time.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from lingonav.tasks.registry import get_task
from lingonav.tasks.routes import reference_points, trajectory_points
from lingonav.world.topdown import save_topdown_image

DEMO_TASKS = ("pointnav", "roomnav", "objectnav")
DEMO_AGENTS = ("expert", "random")
#: Episode details (maps, frames) each report pre-renders.
REPORT_DETAILS = 20

#: What draws one map: ``write_map(scene, path, **options)`` (see :func:`write_maps`).
write_map: Callable[..., Path] = save_topdown_image


@contextmanager
def _stage(console: Any, what: str, total: int) -> Iterator[Callable[[int], None]]:
    """A transient progress bar for one stage (on a terminal; a log gets only the stage's
    line from :func:`_done`); yields ``advance(n)``."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    if not console.is_terminal:
        yield lambda n=1: None
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, transient=True) as progress:
        bar = progress.add_task(what, total=total)
        yield lambda n=1: progress.advance(bar, n)


def _done(console: Any, what: str, t0: float) -> None:
    console.print(f"[green]\u2713[/green] {what} [dim]({time.perf_counter() - t0:.1f} s)[/dim]", highlight=False)


def make_dataset(data_dir: Path, houses: int, episodes: int, seed: int, advance: Callable[[int], None] | None = None) -> None:
    """Generate the demo's dataset (``houses`` procedural houses, ``episodes`` per house and
    split, for each of :data:`DEMO_TASKS`) in ``data_dir``; ``advance(1)`` after each house."""
    from lingonav.datasets.generate import DatasetSpec, generate_dataset

    spec = DatasetSpec(tasks=DEMO_TASKS, houses=houses, episodes=episodes, seed=seed, rooms=(5, 9))
    generate_dataset(spec, data_dir, progress=(lambda _s: advance(1)) if advance is not None else None)


def evaluate_run(
    task: str, agent_name: str, eps: list[Any], scenes: dict[str, Any], run_dir: Path, data_dir: Path, seed: int,
    advance: Callable[[int], None] | None = None,
) -> Any:
    """Run ``agent_name`` on ``eps`` and write its run directory (log, metrics, summary); returns the result."""
    from lingonav.agents.baselines import make_agent
    from lingonav.evaluation.runner import evaluate, write_outputs

    run_dir.mkdir(parents=True, exist_ok=True)
    res = evaluate(make_agent(agent_name, seed=seed), task, eps, scenes, batch_size=16,
                   log_path=run_dir / "trajectories.jsonl", seed=seed, progress=advance)
    write_outputs(res, run_dir, {"task": task, "agent": agent_name, "split": "val_unseen", "data": str(data_dir)})
    return res


def map_jobs(task: str, agent_name: str, results: list[dict[str, Any]], episodes: dict[str, Any], scenes: dict[str, Any],
             run_dir: Path) -> list[tuple[Any, Path, dict[str, Any]]]:
    """``(scene, path, options)`` of the top-down map of each result in ``results``: the agent's
    path against the reference, the goal, and a title with the outcome and SPL."""
    jobs = []
    for rec in results:
        ep = episodes[rec["episode_id"]]
        scene = scenes[ep.scene_id]
        ref, goal = reference_points(scene, ep)
        ok = "success" if rec["metrics"]["success"] else "failure"
        options = {
            "trajectory": trajectory_points(scene, rec), "reference": ref, "goal": goal,
            "show_graph": get_task(task).kind == "graph",
            "title": f"{task} / {agent_name}: {rec['episode_id']} ({ok}, SPL {rec['metrics']['spl']:.2f})",
        }
        jobs.append((scene, run_dir / "maps" / f"{rec['episode_id']}.png", options))
    return jobs


def write_maps(jobs: list[tuple[Any, Path, dict[str, Any]]], advance: Callable[[int], None] | None = None) -> list[Path]:
    """Draw each ``(scene, path, options)`` of :func:`map_jobs` with :data:`write_map`."""
    out = []
    for scene, path, options in jobs:
        out.append(write_map(scene, path, **options))
        if advance is not None:
            advance(1)
    return out


def write_report(root: Path, task: str, advance: Callable[[int], None] | None = None) -> Path:
    """``report_<task>.html`` comparing :data:`DEMO_AGENTS` on ``task`` (the first
    :data:`REPORT_DETAILS` episodes pre-rendered); ``advance(1)`` after each episode detail."""
    from lingonav.report import Report, ReportOptions

    page = root / f"report_{task}.html"
    Report([root / "runs" / f"{task}_{a}" for a in DEMO_AGENTS], ReportOptions(details=REPORT_DETAILS)).write(page, progress=advance)
    return page


def run_demo(out: str, houses: int = 20, episodes: int = 15, seed: int = 0, maps: int = 3) -> dict[str, Any]:
    """Run the whole demo; returns the summaries by run name."""
    from lingonav.datasets.generate import Dataset
    from lingonav.evaluation.runner import metrics_table
    from lingonav.ui import console as make_console

    console = make_console()
    start = time.perf_counter()
    root = Path(out)
    data_dir = root / "data"
    console.print(f"lingonav demo: {len(DEMO_TASKS)} tasks x {len(DEMO_AGENTS)} agents on unseen houses, writing {root}/",
                  highlight=False)
    if not (data_dir / "dataset.json").exists():
        t0 = time.perf_counter()
        with _stage(console, "generating houses and episodes", houses) as advance:
            make_dataset(data_dir, houses, episodes, seed, advance)
        _done(console, f"dataset: {houses} houses, {episodes} episodes per house and task in {data_dir}/", t0)
    else:
        console.print(f"[green]\u2713[/green] dataset: reusing {data_dir}/", highlight=False)
    ds = Dataset(data_dir)
    summaries: dict[str, Any] = {}
    for task in DEMO_TASKS:
        eps = ds.episodes(task, "val_unseen")
        scenes = ds.scenes_for(eps)
        by_id = {e.episode_id: e for e in eps}
        for agent_name in DEMO_AGENTS:
            run_dir = root / "runs" / f"{task}_{agent_name}"
            t0 = time.perf_counter()
            with _stage(console, f"{agent_name} on {task}", len(eps)) as advance:
                res = evaluate_run(task, agent_name, eps, scenes, run_dir, data_dir, seed, advance)
            jobs = map_jobs(task, agent_name, res.results[:maps], by_id, scenes, run_dir)
            with _stage(console, f"maps of {task} / {agent_name}", len(jobs)) as advance:
                write_maps(jobs, advance)
            summaries[f"{task} / {agent_name}"] = res.summary
            sr = res.summary.get("success", {}).get("mean", float("nan"))
            _done(console, f"{task} / {agent_name}: {len(eps)} episodes, success {sr:.2f}, {len(jobs)} maps", t0)
    console.print(metrics_table(summaries, title="lingonav demo: val_unseen houses"))
    (root / "summary.json").write_text(json.dumps(summaries, indent=2) + "\n")
    pages = []
    for task in DEMO_TASKS:
        t0 = time.perf_counter()
        n = min(REPORT_DETAILS, len(ds.episodes(task, "val_unseen")))
        with _stage(console, f"report of {task}", n) as advance:
            pages.append(write_report(root, task, advance).name)
        _done(console, f"report: {root}/{pages[-1]}", t0)
    console.print(f"report: open {root}/{pages[0]} (also {', '.join(pages[1:])}); "
                  f"runs in {root}/runs/<task>_<agent>/ (metrics.json, episodes.csv, maps/*.png) "
                  f"[dim](demo took {time.perf_counter() - start:.1f} s)[/dim]", highlight=False)
    return summaries


def _run(args: argparse.Namespace) -> int:
    run_demo(args.out, houses=args.houses, episodes=args.episodes, seed=args.seed)
    return 0


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out/demo", help="report folder (default out/demo)")
    p.add_argument("--houses", type=int, default=20, help="houses in the demo dataset (default 20)")
    p.add_argument("--episodes", type=int, default=15, help="episodes per house and split (default 15)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_run)
