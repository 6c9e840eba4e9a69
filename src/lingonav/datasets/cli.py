"""``lingonav dataset ...``: build episode datasets on procedural houses."""

from __future__ import annotations

import argparse
from pathlib import Path


def _generate(args: argparse.Namespace) -> int:
    from lingonav.ui import console as make_console
    from rich.progress import Progress
    from rich.table import Table

    from lingonav.datasets.generate import DatasetSpec, dataset_tasks, generate_dataset, split_scenes
    from lingonav.world.cli import parse_range

    tasks = dataset_tasks() if args.task == "all" else tuple(t.strip() for t in args.task.split(","))
    spec = DatasetSpec(tasks=tasks, houses=args.houses, episodes=args.episodes, seed=args.seed, rooms=parse_range(args.rooms))
    split_scenes(spec.houses)  # validate before starting work
    from lingonav.parallel import Executor

    executor = Executor(args.backend, args.workers, args.address)
    with Progress(transient=True) as progress:
        bar = progress.add_task(f"houses ({executor.backend}, {executor.workers} workers)", total=spec.houses)
        manifest = generate_dataset(spec, Path(args.out), progress=lambda _sid: progress.advance(bar), executor=executor)
    table = Table(title=f"Dataset {args.out}")
    table.add_column("task")
    for split in manifest["episodes"][tasks[0]]:
        table.add_column(split, justify="right")
    for task, counts in manifest["episodes"].items():
        table.add_row(task, *[str(v) for v in counts.values()])
    make_console().print(table)
    if manifest.get("instructions"):
        lang = Table(title="Instructions (tokens)")
        for c in ("task", "instructions", "distinct", "vocabulary", "mean length", "min", "max"):
            lang.add_column(c, justify="right" if c != "task" else "left")
        for task, st in manifest["instructions"].items():
            lang.add_row(task, str(st["instructions"]), str(st["distinct"]), str(st["vocabulary"]),
                         f"{st['mean_length']:.1f}", str(st["min_length"]), str(st["max_length"]))
        make_console().print(lang)
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "generate",
        help="generate houses and episodes",
        description="Generate procedural houses and episodes for one or more tasks, split by house "
        "(train / val_seen in training houses; val_unseen / test in unseen houses).",
    )
    p.add_argument("--task", default="all", help="pointnav, roomnav, vln, objectnav, a comma list, or all (default)")
    p.add_argument("--houses", type=int, default=10, help="number of houses (default 10)")
    p.add_argument("--episodes", type=int, default=10, help="episodes per house and split (default 10)")
    p.add_argument("--rooms", default="5-10", help="rooms per house, A-B (default 5-10)")
    p.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    p.add_argument("--out", required=True, help="output directory (rerun to finish an interrupted run)")
    add_executor_args(p)
    p.set_defaults(func=_generate)


def add_executor_args(p: argparse.ArgumentParser, default_backend: str = "local") -> None:
    """``--backend``, ``--workers`` and ``--address`` for commands that spread work over scenes."""
    p.add_argument("--backend", default=default_backend, choices=("inprocess", "local", "ray"),
                   help=f"inprocess, local processes or a Ray cluster (default {default_backend})")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
