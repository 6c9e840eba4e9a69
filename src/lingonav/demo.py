"""``lingonav demo``: the main job on the embedded world.

Builds a small dataset of procedural houses (PointNav, RoomNav and ObjectNav episodes),
runs the expert and the random agent on the unseen-house split of each task, prints one
metrics table with 95% bootstrap intervals, and writes a report folder: the dataset, one run
directory per (task, agent) with its trajectory log, ``summary.json`` and top-down maps of a
few episodes with the agent's path against the reference, and one HTML report per task
comparing the two agents episode by episode.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


from lingonav.tasks.registry import get_task
from lingonav.tasks.routes import reference_points, trajectory_points

DEMO_TASKS = ("pointnav", "roomnav", "objectnav")
DEMO_AGENTS = ("expert", "random")


def run_demo(out: str, houses: int = 20, episodes: int = 15, seed: int = 0, maps: int = 3) -> dict[str, Any]:
    """Run the whole demo; returns the summaries by run name."""
    from lingonav.ui import console as make_console
    from rich.progress import Progress

    from lingonav.agents.baselines import make_agent
    from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
    from lingonav.evaluation.runner import evaluate, metrics_table, write_outputs
    from lingonav.world.topdown import save_topdown

    console = make_console()
    root = Path(out)
    data_dir = root / "data"
    if not (data_dir / "dataset.json").exists():
        spec = DatasetSpec(tasks=DEMO_TASKS, houses=houses, episodes=episodes, seed=seed, rooms=(5, 9))
        with Progress(transient=True) as progress:
            bar = progress.add_task("generating houses and episodes", total=houses)
            generate_dataset(spec, data_dir, progress=lambda _s: progress.advance(bar))
    ds = Dataset(data_dir)
    summaries: dict[str, Any] = {}
    for task in DEMO_TASKS:
        eps = ds.episodes(task, "val_unseen")
        scenes = ds.scenes_for(eps)
        by_id = {e.episode_id: e for e in eps}
        for agent_name in DEMO_AGENTS:
            run_dir = root / "runs" / f"{task}_{agent_name}"
            run_dir.mkdir(parents=True, exist_ok=True)
            with Progress(transient=True) as progress:
                bar = progress.add_task(f"{agent_name} on {task}", total=len(eps))
                res = evaluate(
                    make_agent(agent_name, seed=seed), task, eps, scenes, batch_size=16,
                    log_path=run_dir / "trajectories.jsonl", seed=seed, progress=lambda n: progress.advance(bar, n),
                )
            write_outputs(res, run_dir, {"task": task, "agent": agent_name, "split": "val_unseen", "data": str(data_dir)})
            summaries[f"{task} / {agent_name}"] = res.summary
            for rec in res.results[:maps]:
                ep = by_id[rec["episode_id"]]
                scene = scenes[ep.scene_id]
                ref, goal = reference_points(scene, ep)
                ok = "success" if rec["metrics"]["success"] else "failure"
                save_topdown(
                    scene, run_dir / "maps" / f"{rec['episode_id']}.png", trajectory=trajectory_points(scene, rec),
                    reference=ref, goal=goal, show_graph=get_task(task).kind == "graph",
                    title=f"{task} / {agent_name}: {rec['episode_id']} ({ok}, SPL {rec['metrics']['spl']:.2f})",
                )
    console.print(metrics_table(summaries, title="lingonav demo: val_unseen houses"))
    (root / "summary.json").write_text(json.dumps(summaries, indent=2) + "\n")
    from lingonav.report import ReportOptions, build_report

    pages = []
    for task in DEMO_TASKS:
        page = root / f"report_{task}.html"
        build_report([root / "runs" / f"{task}_{a}" for a in DEMO_AGENTS], page, ReportOptions(details=20))
        pages.append(page.name)
    console.print(f"report: open {root}/{pages[0]} (also {', '.join(pages[1:])}); "
                  f"runs in {root}/runs/<task>_<agent>/ (metrics.json, episodes.csv, maps/*.png)")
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
