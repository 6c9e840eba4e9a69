"""``lingonav world ...``: generate procedural houses and look at them."""

from __future__ import annotations

import argparse
from pathlib import Path

from lingonav.errors import OptionError


def parse_range(text: str, option: str = "--rooms") -> tuple[int, int]:
    """Parse ``"A-B"`` or ``"A"`` into ``(A, B)``; for ``--rooms`` also within the supported house sizes."""
    try:
        if "-" in text[1:]:
            k = text.index("-", 1)
            lo, hi = int(text[:k]), int(text[k + 1 :])
        else:
            lo = hi = int(text)
    except ValueError:
        raise OptionError(option, f"expected A-B or A with integers, got {text!r}") from None
    if lo > hi:
        raise OptionError(option, f"the minimum {lo} is above the maximum {hi}")
    if option == "--rooms":
        from lingonav.world.priors import MAX_ROOMS, MIN_ROOMS

        if lo < MIN_ROOMS or hi > MAX_ROOMS:
            raise OptionError(option, f"rooms must be within {MIN_ROOMS}-{MAX_ROOMS}, got {text!r}")
    return lo, hi


def _rooms(text: str) -> tuple[int, int]:
    """``--rooms`` as an argparse type."""
    try:
        return parse_range(text)
    except OptionError as e:
        raise argparse.ArgumentTypeError(e.message) from None


def summary_table(scenes: list) -> "object":
    """A Rich table with one row per scene."""
    from rich.table import Table

    table = Table(title="Generated houses")
    for col in ("id", "rooms", "doors", "objects", "names", "viewpoints", "size (m)", "room types"):
        table.add_column(col, justify="left" if col in ("id", "room types") else "right")
    for s in scenes:
        d = s.summary()
        types = ", ".join(f"{t}x{n}" if n > 1 else t for t, n in sorted(d["room_types"].items()))
        table.add_row(
            d["id"], str(d["rooms"]), str(d["doors"]), str(d["objects"]), str(d["object_names"]),
            str(d["viewpoints"]), f"{d['size_m'][0]} x {d['size_m'][1]}", types,
        )
    return table


def generate_houses(seed: int, count: int, rooms: tuple[int, int], out: Path, png: bool) -> list:
    """Generate ``count`` houses with seeds ``seed .. seed+count-1``, save them (and maps) under ``out``."""
    from rich.progress import Progress

    from lingonav.world.house import generate_house
    from lingonav.world.io import save_scene
    from lingonav.world.topdown import save_topdown

    from lingonav.outdir import check_output_dir

    if count < 1:
        raise OptionError("--count", f"must be at least 1, got {count}")
    scenes = []
    check_output_dir(out)
    with Progress(transient=True) as progress:
        task = progress.add_task("generating houses", total=count)
        for k in range(count):
            scene = generate_house(seed + k, rooms=rooms)
            save_scene(scene, out / f"{scene.id}.json")
            if png:
                save_topdown(scene, out / f"{scene.id}.png")
            scenes.append(scene)
            progress.advance(task)
    return scenes


def _generate(args: argparse.Namespace) -> int:
    from lingonav.ui import console as make_console

    rooms = args.rooms if isinstance(args.rooms, tuple) else parse_range(args.rooms)
    scenes = generate_houses(args.seed, args.count, rooms, Path(args.out), png=not args.no_png)
    console = make_console()
    console.print(summary_table(scenes))
    console.print(f"wrote {len(scenes)} scene(s) to {args.out}/ (.json + .npz" + ("" if args.no_png else " + .png") + ")")
    return 0


def _show(args: argparse.Namespace) -> int:
    from lingonav.ui import console as make_console

    from lingonav.world.io import load_scene
    from lingonav.world.topdown import save_topdown

    scene = load_scene(args.scene)
    png = Path(args.png) if args.png else Path(args.scene).with_suffix(".png")
    save_topdown(scene, png, show_graph=not args.no_graph)
    console = make_console()
    console.print(summary_table([scene]))
    console.print(f"wrote {png}")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Register ``world generate`` and ``world show``."""
    p = subparsers.add_parser(
        "generate",
        help="generate procedural houses",
        description="Generate procedural houses (scene JSON + grids .npz, and a top-down PNG each).",
    )
    from lingonav.argtypes import MAX_SEED, existing_file, integer, output_dir, output_file_of

    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0, help="seed of the first house; house k uses seed+k (default 0)")
    p.add_argument("--rooms", type=_rooms, default="5-10", help="room count or range A-B, within 3-32 (default 5-10)")
    p.add_argument("--count", type=integer(1, 10_000), default=1, help="number of houses (default 1)")
    p.add_argument("--out", type=output_dir, default="out/houses", help="output directory (default out/houses)")
    p.add_argument("--no-png", action="store_true", help="skip the top-down maps")
    p.set_defaults(func=_generate)

    s = subparsers.add_parser("show", help="draw a scene's top-down map", description="Draw a saved scene's top-down map to PNG.")
    s.add_argument("scene", type=existing_file, help="scene .json written by `lingonav world generate`")
    s.add_argument("--png", type=output_file_of(".png"), help="output PNG (default: beside the scene)")
    s.add_argument("--no-graph", action="store_true", help="hide the navigation graph")
    s.set_defaults(func=_show)
