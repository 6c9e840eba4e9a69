"""``lingonav data ...``: validate files in the real formats, and export lingonav worlds to them."""

from __future__ import annotations

import argparse
from pathlib import Path

from lingonav.errors import OptionError


def _check(args: argparse.Namespace) -> int:
    from lingonav.datasets.formats.check import check_file, print_summary

    result = check_file(args.path, kind=args.kind, connectivity=args.connectivity, skip_bad=args.skip_bad)
    print_summary(result)
    return 0


def _export(args: argparse.Namespace) -> int:
    from rich.table import Table

    from lingonav.datasets.formats.export import export_dataset
    from lingonav.ui import console as make_console

    if (args.dataset is None) == (args.houses is None):
        raise OptionError("--dataset/--houses", "give exactly one: an existing dataset directory, or a number of houses to generate")
    if args.dataset is not None:
        from lingonav.datasets.generate import SPLITS, Dataset

        ds = Dataset(args.dataset)
        episodes = [e for t in ds.tasks() for s in SPLITS for e in ds.episodes(t, s)]
        scenes = ds.scenes_for(episodes)
    else:
        from lingonav.datasets.generate import sample_episodes
        from lingonav.world.cli import parse_range
        from lingonav.world.house import generate_house

        if args.houses < 1:
            raise OptionError("--houses", f"must be >= 1, got {args.houses}")
        rooms = parse_range(args.rooms)
        scenes = {}
        episodes = []
        for k in range(args.houses):
            scene = generate_house(args.seed + k, rooms=rooms)
            scenes[scene.id] = scene
            for t, task in enumerate(("vln", "objectnav", "pointnav")):
                episodes += sample_episodes(task, scene, args.episodes, seed=(args.seed + k) * 10 + t, split="train")
    features = None if args.features == "none" else args.features
    manifest = export_dataset(
        scenes, episodes, Path(args.out), features=features, feature_dim=args.feature_dim, feature_format=args.feature_format
    )
    table = Table(title=f"Exported to {args.out}")
    table.add_column("file")
    table.add_column("records", justify="right")
    table.add_row("connectivity/*_connectivity.json", str(len(manifest["scan_of"])))
    table.add_row("BBoxes/*.json", str(manifest["box_files"]))
    for name, n in manifest["episode_files"].items():
        table.add_row(name, str(n))
    if manifest["features"]:
        f = manifest["features"]
        table.add_row(f["file"], f"{manifest['viewpoints']} x {f['views']} x {f['dim']}")
    for name, n in manifest["not_exported"].items():
        table.add_row(f"{name} (no real format; not exported)", str(n))
    make_console().print(table)
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "check",
        help="validate a dataset file and print a summary",
        description="Detect the kind of file (MP3D connectivity, R2R / REVERIE episodes or results, REVERIE BBoxes, "
        "Habitat PointNav, view features, lingonav episodes), validate it and print a summary, or the first error "
        "with its file, record and field.",
    )
    p.add_argument("path", help="a file, or a directory of connectivity or REVERIE box files")
    p.add_argument("--kind", default=None, help="skip detection: connectivity, r2r, r2r_results, reverie, reverie_results, "
                   "reverie_bboxes, habitat_pointnav, features, lingonav_episodes")
    p.add_argument("--connectivity", default=None, help="directory of *_connectivity.json to check episode viewpoints against")
    p.add_argument("--skip-bad", action="store_true", help="count bad records instead of stopping at the first")
    p.set_defaults(func=_check)

    e = subparsers.add_parser(
        "export",
        help="export lingonav houses and episodes as MP3D / R2R / REVERIE / Habitat files",
        description="Write connectivity graphs, R2R and REVERIE episode files, REVERIE object boxes, Habitat PointNav "
        "episodes and a view-feature file, so an R2R or REVERIE codebase trains on lingonav worlds unchanged.",
    )
    e.add_argument("--dataset", default=None, help="a dataset directory from 'lingonav dataset generate'")
    e.add_argument("--houses", type=int, default=None, help="or: generate this many houses")
    e.add_argument("--episodes", type=int, default=5, help="with --houses: episodes per task and house (default 5)")
    e.add_argument("--rooms", default="5-8", help="with --houses: rooms per house, A-B (default 5-8)")
    e.add_argument("--seed", type=int, default=0, help="with --houses: seed of the first house (default 0)")
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--features", default="render", choices=("render", "zeros", "none"),
                   help="view features: rendered and pooled (48 per view, default), zeros, or none")
    e.add_argument("--feature-dim", type=int, default=None, help="zero-pad features to this size (2048 for ResNet-152 readers)")
    e.add_argument("--feature-format", default="tsv", choices=("tsv", "hdf5"), help="feature file format (default tsv)")
    e.set_defaults(func=_export)
