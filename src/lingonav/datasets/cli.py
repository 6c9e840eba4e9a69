"""``lingonav dataset ...``: build episode datasets on procedural houses or city regions.

``lingonav dataset generate --task street --regions 10 --episodes 20 --out D`` makes a street
dataset: regions of one procedural city (``--city``, ``--region-size``) split train /
val_unseen / test like houses, and routes with ``--instructions`` style directions.

``lingonav dataset generate --task navnf --houses 10 --episodes 8 --out D`` makes a NAV-NF
dataset: feasible/infeasible pairs per house (``--episodes`` counts episodes, two per pair), the
infeasible instructions by the offline rewriter and checked by the verifier; ``lingonav evaluate
--data D --task navnf`` runs it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def _generate(args: argparse.Namespace) -> int:
    from rich.progress import Progress
    from rich.table import Table

    from lingonav.datasets.generate import (
        DatasetSpec,
        dataset_tasks,
        generate_dataset,
        split_scenes,
        task_world,
    )
    from lingonav.errors import OptionError
    from lingonav.ui import console as make_console
    from lingonav.ui import duration
    from lingonav.world.cli import parse_range

    tasks = dataset_tasks() if args.task == "all" else tuple(t.strip() for t in args.task.split(",") if t.strip())
    world = task_world(tasks) if tasks else "house"
    city_flags = {"--regions": args.regions, "--city": args.city, "--region-size": args.region_size,
                  "--instructions": args.instructions}  # fmt: skip
    if world == "city":
        for flag, v in (("--houses", args.houses), ("--rooms", args.rooms)):
            if v is not None:
                raise OptionError(flag, f"{flag} is for house tasks; {', '.join(tasks)} play on city regions "
                                  "(--regions, --city, --region-size, --instructions)")  # fmt: skip
        opts = {k: v for k, v in (("city", args.city), ("region_size", args.region_size), ("instructions", args.instructions))
                if v is not None}  # fmt: skip
        spec = DatasetSpec.city(tasks, regions=10 if args.regions is None else args.regions, episodes=args.episodes,
                                seed=args.seed, **opts)  # fmt: skip
    else:
        for flag, v in city_flags.items():
            if v is not None:
                raise OptionError(flag, f"{flag} is for city tasks (street), not {', '.join(tasks)}")
        rooms = (5, 10) if args.rooms is None else args.rooms if isinstance(args.rooms, tuple) else parse_range(args.rooms)
        spec = DatasetSpec(tasks=tasks, houses=10 if args.houses is None else args.houses, episodes=args.episodes,
                           seed=args.seed, rooms=rooms)  # fmt: skip
    spec.validate()  # before starting any work
    split_scenes(spec.houses)
    from lingonav.datasets.generate import estimate_seconds
    from lingonav.parallel import Executor

    executor = Executor(args.backend, args.workers, args.address)
    con = make_console()
    eta = estimate_seconds(spec, executor.workers if executor.backend != "inprocess" else 1)
    scenes = "regions" if world == "city" else "houses"
    if eta > LARGE_RUN_S:
        con.print(f"[yellow]a large run: {spec.houses} {scenes} x {spec.episodes} episodes x {len(tasks)} task(s), "
                  f"roughly {duration(eta)} on {executor.workers if executor.backend != 'inprocess' else 1} worker(s); "
                  "finished houses are kept (Ctrl-C and rerun the same command to resume)[/yellow]")
    with Progress(transient=True) as progress:
        bar = progress.add_task(f"{scenes} ({executor.backend}, {executor.workers} workers)", total=spec.houses)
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


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "generate",
        help="generate houses (or city regions) and episodes",
        description="Generate procedural houses and episodes for one or more tasks, split by house "
        "(train / val_seen in training houses; val_unseen / test in unseen houses); for street route "
        "following (--task street), regions of a procedural city, split the same way. NAV-NF "
        "(--task navnf, not in --task all) makes feasible/infeasible pairs with the offline rewriter "
        "and the verifier.",
    )
    from lingonav.argtypes import MAX_SEED, choice, int_range, integer, output_dir
    from lingonav.datasets.generate import (
        CITY_DEFAULTS,
        MAX_EPISODES,
        MAX_HOUSES,
        MAX_REGION_SIZE,
        MIN_REGION_SIZE,
    )
    from lingonav.language.route_instructions import STYLES
    from lingonav.tasks.registry import tasks
    from lingonav.world.city import CITY_STYLES
    from lingonav.world.priors import MAX_ROOMS, MIN_ROOMS

    house_tasks = ", ".join(n for n, s in tasks().items() if s.sample is not None and s.world == "house")
    city_tasks = ", ".join(n for n, s in tasks().items() if s.sample is not None and s.world == "city")
    p.add_argument("--task", default="all",
                   help=f"house tasks: {house_tasks}, a comma list, or all (default: those but navnf); city tasks: {city_tasks}")
    p.add_argument("--houses", type=integer(3, MAX_HOUSES), default=None,
                   help=f"number of houses, 3..{MAX_HOUSES} (train, val_unseen and test need one each; default 10)")
    p.add_argument("--episodes", type=integer(1, MAX_EPISODES), default=10,
                   help="episodes per house (or region) and split (default 10; navnf: two per feasible/infeasible pair)")
    p.add_argument("--rooms", type=int_range(MIN_ROOMS, MAX_ROOMS, what="rooms"), default=None,
                   help=f"rooms per house, A-B within {MIN_ROOMS}-{MAX_ROOMS} (default 5-10)")
    p.add_argument("--regions", type=integer(3, MAX_HOUSES), default=None,
                   help="city tasks: number of city regions, split like houses (default 10)")
    p.add_argument("--city", type=choice("city style", CITY_STYLES), default=None,
                   help=f"city tasks: the city style, one of {', '.join(CITY_STYLES)} (default {CITY_DEFAULTS['city']})")
    p.add_argument("--region-size", type=_metres(MIN_REGION_SIZE, MAX_REGION_SIZE), default=None,
                   help=f"city tasks: region side in metres, {MIN_REGION_SIZE:g}..{MAX_REGION_SIZE:g} "
                   f"(default {CITY_DEFAULTS['region_size']:g})")
    p.add_argument("--instructions", type=choice("instruction style", STYLES), default=None,
                   help=f"city tasks: the route instruction style, {' or '.join(STYLES)} (default {CITY_DEFAULTS['instructions']})")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0, help="dataset seed (default 0)")
    p.add_argument("--out", type=output_dir, required=True,
                   help="output directory (rerun the same command to finish an interrupted run)")
    p.add_argument("--force", action="store_true",
                   help="--out holds a dataset made with other settings: delete it and start clean (default: refuse)")
    add_executor_args(p)
    p.set_defaults(func=_generate)



def _metres(lo: float, hi: float) -> Any:
    """An argparse type accepting a finite number of metres within ``lo..hi``."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number of metres, got {text!r}") from None
        if not lo <= v <= hi:  # also refuses nan
            raise argparse.ArgumentTypeError(f"must be within {lo:g}..{hi:g} m, got {text!r}")
        return v

    parse.__name__ = "metres"
    return parse


def add_executor_args(p: argparse.ArgumentParser, default_backend: str = "local") -> None:
    """``--backend``, ``--workers`` and ``--address`` for commands that spread work over scenes."""
    from lingonav.argtypes import integer

    p.add_argument("--backend", default=default_backend, choices=("inprocess", "local", "ray"),
                   help=f"inprocess, local processes or a Ray cluster (default {default_backend})")
    p.add_argument("--workers", type=integer(1, 1024), default=None, help="worker processes (default: one per core)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
