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

    tasks = dataset_tasks() if args.task == "all" else tuple(t.strip() for t in args.task.split(",") if t.strip())
    rooms = args.rooms if isinstance(args.rooms, tuple) else parse_range(args.rooms)
    spec = DatasetSpec(tasks=tasks, houses=args.houses, episodes=args.episodes, seed=args.seed, rooms=rooms)
    spec.validate()  # before starting any work
    split_scenes(spec.houses)
    from lingonav.datasets.generate import estimate_seconds
    from lingonav.parallel import Executor

    executor = Executor(args.backend, args.workers, args.address)
    con = make_console()
    eta = estimate_seconds(spec, executor.workers if executor.backend != "inprocess" else 1)
    if eta > LARGE_RUN_S:
        con.print(f"[yellow]a large run: {spec.houses} houses x {spec.episodes} episodes x {len(tasks)} task(s), "
                  f"roughly {_duration(eta)} on {executor.workers if executor.backend != 'inprocess' else 1} worker(s); "
                  "finished houses are kept (Ctrl-C and rerun the same command to resume)[/yellow]")
    with Progress(transient=True) as progress:
        bar = progress.add_task(f"houses ({executor.backend}, {executor.workers} workers)", total=spec.houses)
        manifest = generate_dataset(spec, Path(args.out), progress=lambda _sid: progress.advance(bar), executor=executor,
                                    force=args.force, notice=con.print)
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


#: Runs estimated to take longer than this (seconds) print their estimate before starting.
LARGE_RUN_S = 600.0


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "generate",
        help="generate houses and episodes",
        description="Generate procedural houses and episodes for one or more tasks, split by house "
        "(train / val_seen in training houses; val_unseen / test in unseen houses).",
    )
    from lingonav.argtypes import MAX_SEED, int_range, integer, output_dir
    from lingonav.datasets.generate import MAX_EPISODES, MAX_HOUSES
    from lingonav.world.priors import MAX_ROOMS, MIN_ROOMS

    p.add_argument("--task", default="all", help="pointnav, roomnav, vln, objectnav, a comma list, or all (default)")
    p.add_argument("--houses", type=integer(3, MAX_HOUSES), default=10,
                   help=f"number of houses, 3..{MAX_HOUSES} (train, val_unseen and test need one each; default 10)")
    p.add_argument("--episodes", type=integer(1, MAX_EPISODES), default=10, help="episodes per house and split (default 10)")
    p.add_argument("--rooms", type=int_range(MIN_ROOMS, MAX_ROOMS, what="rooms"), default="5-10",
                   help=f"rooms per house, A-B within {MIN_ROOMS}-{MAX_ROOMS} (default 5-10)")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0, help="dataset seed (default 0)")
    p.add_argument("--out", type=output_dir, required=True,
                   help="output directory (rerun the same command to finish an interrupted run)")
    p.add_argument("--force", action="store_true",
                   help="--out holds a dataset made with other settings: delete it and start clean (default: refuse)")
    add_executor_args(p)
    p.set_defaults(func=_generate)


def add_executor_args(p: argparse.ArgumentParser, default_backend: str = "local") -> None:
    """``--backend``, ``--workers`` and ``--address`` for commands that spread work over scenes."""
    from lingonav.argtypes import integer

    p.add_argument("--backend", default=default_backend, choices=("inprocess", "local", "ray"),
                   help=f"inprocess, local processes or a Ray cluster (default {default_backend})")
    p.add_argument("--workers", type=integer(1, 1024), default=None, help="worker processes (default: one per core)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
