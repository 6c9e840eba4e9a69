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
a Matplotlib figure per map cost the demo most of its time; the report's plots are SVG
written from the numbers (:mod:`lingonav.report.plots`).

``--workers N`` spreads the work over N processes (:class:`lingonav.parallel.Executor`): the
houses of the dataset, then the six (task, agent) evaluations with their maps, then the three
reports. Every job writes its own files and the results come back in job order, so the
outputs are the same bytes whatever the number of workers, and the demo prints the same lines
in the same order (each stage's line when its job is done; the progress bars then count
jobs). The default is one process: on the project's shared 2-core machine two workers were
slower (``benchmarks/demo_bench.py``, ``demo_workers`` against ``demo``: 1.11x the wall time
and 1.19x the CPU time, median of 3 interleaved trials at a load average of 7-8; each worker
loads the compiled kernels and the modules' caches again, and the jobs are small and uneven).
Where cores are idle the dataset's houses do scale (``benchmarks/scale_bench.py``).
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


def make_dataset(
    data_dir: Path, houses: int, episodes: int, seed: int, advance: Callable[[int], None] | None = None, executor: Any = None,
) -> None:
    """Generate the demo's dataset (``houses`` procedural houses, ``episodes`` per house and
    split, for each of :data:`DEMO_TASKS`) in ``data_dir``; ``advance(1)`` after each house.
    ``executor`` (a :class:`lingonav.parallel.Executor`) generates the houses; in this process
    by default. The dataset is the same bytes either way."""
    from lingonav.datasets.generate import DatasetSpec, generate_dataset

    spec = DatasetSpec(tasks=DEMO_TASKS, houses=houses, episodes=episodes, seed=seed, rooms=(5, 9))
    generate_dataset(spec, data_dir, progress=(lambda _s: advance(1)) if advance is not None else None, executor=executor)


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


def task_episodes(root: Path, task: str) -> tuple[list[Any], dict[str, Any]]:
    """The demo's episodes of ``task`` (the val_unseen split of ``root/data``) and their scenes."""
    from lingonav.datasets.generate import Dataset

    ds = Dataset(root / "data")
    eps = ds.episodes(task, "val_unseen")
    return eps, ds.scenes_for(eps)


def evaluate_and_map(root: Path, task: str, agent_name: str, seed: int, maps: int, episodes: tuple[list[Any], dict[str, Any]] | None = None,
                     advance: Callable[[int], None] | None = None) -> tuple[dict[str, Any], int, int]:
    """One (task, agent) of the demo: :func:`evaluate_run` on the task's val_unseen episodes
    (``episodes``: those of :func:`task_episodes`, loaded here when not given), then the maps
    of the first ``maps`` results; returns ``(summary, episodes, maps)``."""
    data_dir = root / "data"
    eps, scenes = episodes if episodes is not None else task_episodes(root, task)
    run_dir = root / "runs" / f"{task}_{agent_name}"
    res = evaluate_run(task, agent_name, eps, scenes, run_dir, data_dir, seed, advance)
    jobs = map_jobs(task, agent_name, res.results[:maps], {e.episode_id: e for e in eps}, scenes, run_dir)
    write_maps(jobs)
    return res.summary, len(eps), len(jobs)


def _evaluate_job(job: tuple[str, str, str, int, int]) -> tuple[dict[str, Any], int, int, float]:
    """:func:`evaluate_and_map` in a worker; also returns its seconds."""
    root, task, agent_name, seed, maps = job
    t0 = time.perf_counter()
    summary, n_eps, n_maps = evaluate_and_map(Path(root), task, agent_name, seed, maps)
    return summary, n_eps, n_maps, time.perf_counter() - t0


def _report_job(job: tuple[str, str]) -> tuple[str, float]:
    """:func:`write_report` in a worker; returns the page's name and the seconds it took."""
    root, task = job
    t0 = time.perf_counter()
    return write_report(Path(root), task).name, time.perf_counter() - t0


def _eval_line(task: str, agent_name: str, summary: dict[str, Any], n_eps: int, n_maps: int) -> str:
    sr = summary.get("success", {}).get("mean", float("nan"))
    return f"{task} / {agent_name}: {n_eps} episodes, success {sr:.2f}, {n_maps} maps"


def run_demo(out: str, houses: int = 20, episodes: int = 15, seed: int = 0, maps: int = 3, workers: int = 1) -> dict[str, Any]:
    """Run the whole demo; returns the summaries by run name. ``workers``: processes to share
    the work (1, the default: everything in this process; see the module docstring)."""
    from lingonav.evaluation.runner import metrics_table
    from lingonav.parallel import Executor
    from lingonav.ui import console as make_console

    console = make_console()
    start = time.perf_counter()
    root = Path(out)
    data_dir = root / "data"
    n_workers = max(1, int(workers))
    console.print(f"lingonav demo: {len(DEMO_TASKS)} tasks x {len(DEMO_AGENTS)} agents on unseen houses, writing {root}/",
                  highlight=False)
    runs = [(task, agent_name) for task in DEMO_TASKS for agent_name in DEMO_AGENTS]
    summaries: dict[str, Any] = {}
    pages: list[str] = []
    with Executor("local", workers=n_workers) as ex:
        parallel = ex.workers > 1
        if parallel:
            # What every job needs is imported once here and inherited by the forked workers
            # (the task registry imports every task module), and the workers are forked now,
            # before a progress bar's refresh thread runs.
            import lingonav.evaluation.runner
            import lingonav.report.build
            import lingonav.world.house
            import lingonav.world.io  # noqa: F401
            from lingonav.tasks.registry import tasks

            tasks()
            ex.map(abs, [0] * ex.workers)
        if not (data_dir / "dataset.json").exists():
            t0 = time.perf_counter()
            with _stage(console, "generating houses and episodes", houses) as advance:
                make_dataset(data_dir, houses, episodes, seed, advance, executor=ex if parallel else None)
            _done(console, f"dataset: {houses} houses, {episodes} episodes per house and task in {data_dir}/", t0)
        else:
            console.print(f"[green]\u2713[/green] dataset: reusing {data_dir}/", highlight=False)
        if parallel:
            # Each job's line is printed once it and every job before it are done (the serial order).
            done: dict[int, tuple[dict[str, Any], int, int, float]] = {}
            shown = [0]

            def show(i: int, r: tuple[dict[str, Any], int, int, float]) -> None:
                done[i] = r
                while shown[0] in done:
                    k = shown[0]
                    summary, n_eps, n_maps, secs = done[k]
                    console.print(f"[green]\u2713[/green] {_eval_line(*runs[k], summary, n_eps, n_maps)} [dim]({secs:.1f} s)[/dim]",
                                  highlight=False)
                    shown[0] += 1
                advance(1)

            with _stage(console, f"{len(runs)} evaluations and their maps ({ex.workers} workers)", len(runs)) as advance:
                results = ex.map(_evaluate_job, [(str(root), t, a, seed, maps) for t, a in runs], on_done=show)
            for (task, agent_name), (summary, _n, _m, _s) in zip(runs, results):
                summaries[f"{task} / {agent_name}"] = summary
        else:
            loaded: dict[str, tuple[list[Any], dict[str, Any]]] = {}
            for task, agent_name in runs:
                t0 = time.perf_counter()
                if task not in loaded:  # both agents of a task share its scenes (and their caches)
                    loaded = {task: task_episodes(root, task)}
                with _stage(console, f"{agent_name} on {task}", len(loaded[task][0])) as advance:
                    summary, n_eps, n_maps = evaluate_and_map(root, task, agent_name, seed, maps, loaded[task], advance)
                summaries[f"{task} / {agent_name}"] = summary
                _done(console, _eval_line(task, agent_name, summary, n_eps, n_maps), t0)
        console.print(metrics_table(summaries, title="lingonav demo: val_unseen houses"))
        (root / "summary.json").write_text(json.dumps(summaries, indent=2) + "\n")
        if parallel:
            order: dict[int, tuple[str, float]] = {}
            next_page = [0]

            def show_page(i: int, r: tuple[str, float]) -> None:
                order[i] = r
                while next_page[0] in order:
                    name, secs = order[next_page[0]]
                    console.print(f"[green]\u2713[/green] report: {root}/{name} [dim]({secs:.1f} s)[/dim]", highlight=False)
                    next_page[0] += 1
                advance(1)

            with _stage(console, f"{len(DEMO_TASKS)} reports ({ex.workers} workers)", len(DEMO_TASKS)) as advance:
                pages = [name for name, _s in ex.map(_report_job, [(str(root), t) for t in DEMO_TASKS], on_done=show_page)]
        else:
            from lingonav.datasets.generate import Dataset

            ds = Dataset(data_dir)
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
    run_demo(args.out, houses=args.houses, episodes=args.episodes, seed=args.seed, workers=args.workers)
    return 0


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out/demo", help="report folder (default out/demo)")
    p.add_argument("--houses", type=int, default=20, help="houses in the demo dataset (default 20)")
    p.add_argument("--episodes", type=int, default=15, help="episodes per house and split (default 15)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1,
                   help="processes sharing the work (default 1: all in this process; more help where cores are idle)")
    p.set_defaults(func=_run)
