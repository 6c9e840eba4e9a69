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
        episodes = [e for t in ds.tasks for s in SPLITS for e in ds.episodes(t, s)]
        scenes = ds.scenes_for(episodes)
    else:
        from lingonav.datasets.formats.export import sample_export_episodes
        from lingonav.world.cli import parse_range
        from lingonav.world.house import generate_house

        if args.houses < 1:
            raise OptionError("--houses", f"must be >= 1, got {args.houses}")
        rooms = parse_range(args.rooms)
        houses = [generate_house(args.seed + k, rooms=rooms) for k in range(args.houses)]
        scenes = {h.id: h for h in houses}
        episodes = sample_export_episodes(houses, args.episodes, seed=args.seed)
    features = None if args.features == "none" else args.features
    manifest = export_dataset(
        scenes, episodes, Path(args.out), features=features, feature_dim=args.feature_dim, feature_format=args.feature_format,
        force=args.force,
    )
    if manifest["replaced"]:
        make_console().print(f"replaced the earlier export in {args.out} (removed {', '.join(manifest['replaced'])})")
    table = Table(title=f"Exported to {args.out}")
    table.add_column("file")
    table.add_column("records", justify="right")
    table.add_row("connectivity/*_connectivity.json", str(len(manifest["scan_of"])))
    table.add_row("BBoxes/*.json", str(manifest["box_files"]))
    table.add_row(manifest["bboxes_json"], str(manifest["box_files"]))
    for name, n in manifest["episode_files"].items():
        table.add_row(name, str(n))
    if manifest["features"]:
        f = manifest["features"]
        table.add_row(f["file"], f"{manifest['viewpoints']} x {f['views']} x {f['dim']}")
    for name, n in manifest["not_exported"].items():
        table.add_row(f"{name} (no real format; not exported)", str(n))
    con = make_console()
    con.print(table)
    if args.houses == 1:
        con.print("[yellow]one house: val_unseen is empty (it needs a house never used in train); give --houses 2 or more[/yellow]")
    if any(name.startswith("habitat/") for name in manifest["episode_files"]):
        con.print("Habitat files have no scene asset: scene_id names the lingonav scene; no .glb/.navmesh is written.")
    return 0


def _reverie_navnf(args: argparse.Namespace) -> int:
    import json

    from rich.table import Table

    from lingonav.datasets.formats.mp3d import load_connectivity_dir
    from lingonav.datasets.formats.mp3d_regions import load_regions
    from lingonav.datasets.formats.reverie import load_bboxes, load_reverie_episodes
    from lingonav.datasets.formats.reverie_navnf import build_reverie_navnf, split_of_file
    from lingonav.datasets.navnf import write_navnf_dataset
    from lingonav.language.rewriter import make_rewriter
    from lingonav.tasks.navnf import NAVNF_SPLITS, NavNFConfig
    from lingonav.ui import console as make_console

    if args.split is not None and len(args.episodes) != 1:
        raise OptionError("--split", "give it with exactly one --episodes file (otherwise the split comes from each file name)")
    by_split: dict = {}
    for f in args.episodes:
        split = args.split or split_of_file(Path(f).name)
        if split is None:
            raise OptionError("--split", f"cannot tell the split of {f!r} from its name; give --split ({', '.join(NAVNF_SPLITS)})")
        if split not in NAVNF_SPLITS:
            raise OptionError("--split", f"unknown NAV-NF split {split!r}; choose from {', '.join(NAVNF_SPLITS)}")
        by_split.setdefault(split, []).extend(load_reverie_episodes(f))
    scans = sorted({e.scan for eps in by_split.values() for e in eps})
    conn = Path(args.connectivity)
    have_graph = [s for s in scans if (conn / f"{s}_connectivity.json").exists()] if args.skip_missing else scans
    graphs = load_connectivity_dir(conn, have_graph)
    if args.skip_missing and Path(args.regions).is_dir():
        have = {p.name.removesuffix(".house") for p in Path(args.regions).rglob("*.house")}
        regions = load_regions(args.regions, [s for s in scans if s in have])
    else:
        regions = load_regions(args.regions, scans if Path(args.regions).is_dir() else None)
    objects = load_bboxes(args.bboxes, scans=scans)
    if not 0.0 <= args.landmark_rate <= 1.0:
        raise OptionError("--landmark-rate", f"must be in [0, 1], got {args.landmark_rate}")
    config = NavNFConfig(landmark_rate=args.landmark_rate, min_coverage=args.min_coverage)
    rewriter = None if args.rewriter == "offline" else make_rewriter(args.rewriter)
    splits, scenes, stats = build_reverie_navnf(
        by_split, graphs, regions, objects, seed=args.seed, rewriter=rewriter, config=config,
        max_pairs_per_scan=args.max_pairs, skip_missing=args.skip_missing,
    )  # fmt: skip
    meta = {
        "source": "reverie", "seed": args.seed, "stats": stats.to_dict(),
        "inputs": {"episodes": [str(f) for f in args.episodes], "bboxes": str(args.bboxes), "regions": str(args.regions),
                   "connectivity": str(args.connectivity)},
    }  # fmt: skip
    if rewriter is not None and hasattr(rewriter, "report"):
        from lingonav.datasets.navnf_audit import audit_rewrites, check_rewrites

        meta["llm"] = rewriter.report()  # server, failures by kind, counters: saved with the dataset
        # The independent audit of the LLM's rewrites (lingonav data audit-navnf writes the rating sample).
        meta["rewrite_audit"] = audit_rewrites(check_rewrites([e for v in splits.values() for e in v], scenes, meta), meta)
    write_navnf_dataset(args.out, splits, scenes, meta)
    con = make_console()
    if rewriter is not None and hasattr(rewriter, "summary_line"):
        con.print(rewriter.summary_line())
        ra = meta["rewrite_audit"]
        r, la = ra["by_backend"].get("llm", ra["all"]), ra.get("llm_answers", {})
        con.print(f"rewrite audit (LLM rewrites, independent checks): {r['present']} of {r['rewrites']} name an object the room's "
                  f"annotations hold, {r['unreadable']} unreadable, {r['verb_misfit']} of {r['verb_judged']} with a verb that does "
                  f"not fit; {la.get('unparsable', 0)} of {la.get('answers', 0)} answers unparsable "
                  f"(lingonav data audit-navnf {args.out} --out DIR writes a sample for human rating)")  # fmt: skip
    table = Table(title=f"NAV-NF from REVERIE: {args.out}")
    table.add_column("split")
    table.add_column("scans", justify="right")
    table.add_column("pairs", justify="right")
    for split in NAVNF_SPLITS:
        eps = splits[split]
        table.add_row(split, str(len({e.scene_id for e in eps})), str(len(eps) // 2))
    con.print(table)
    drops = Table(title="REVERIE instructions left out")
    drops.add_column("reason")
    drops.add_column("count", justify="right")
    d = stats.to_dict()
    build = d.pop("build")
    for k in ("path_not_in_graph", "target_not_seen", "end_not_seeing_target", "goal_room_unknown", "scans_skipped"):
        drops.add_row(k.replace("_", " "), str(d[k]))
    for k in ("goal_outside_room", "low_coverage", "trivial_explore", "rewrite_failed"):
        drops.add_row(k.replace("_", " "), str(build[k]))
    con.print(drops)
    if args.json:
        print(json.dumps({"counts": {s: len(e) for s, e in splits.items()}, "stats": stats.to_dict()}))
    return 0


def _audit_navnf(args: argparse.Namespace) -> int:
    import json
    import math

    from rich.table import Table

    from lingonav.datasets.navnf import read_navnf_dataset
    from lingonav.datasets.navnf_audit import write_audit_sample
    from lingonav.ui import console as make_console

    if args.views < 0:
        raise OptionError("--views", f"must be >= 0, got {args.views}")
    splits, scenes = read_navnf_dataset(args.data)
    meta = json.loads((Path(args.data) / "navnf.json").read_text())
    episodes = [e for s in (args.split or list(splits)) for e in splits.get(s, [])]
    payload = write_audit_sample(episodes, scenes, args.out, fraction=args.fraction, seed=args.seed, views=args.views, meta=meta)
    s = payload["summary"]

    def pct(x: float) -> str:
        return f"{100 * x:.1f}%" if math.isfinite(x) else "-"

    table = Table(title=f"NAV-NF rewrite audit of {args.data} (independent checks, every infeasible rewrite)")
    for col in ("backend", "rewrites", "object in the room's annotations", "unreadable", "verb does not fit (judged)"):
        table.add_column(col, justify="left" if col == "backend" else "right")
    for name, r in [("all", s["all"]), *s["by_backend"].items()]:
        table.add_row(name, str(r["rewrites"]), f"{r['present']} ({pct(r['present_rate'])})", f"{r['unreadable']} ({pct(r['unreadable_rate'])})",
                      f"{r['verb_misfit']} of {r['verb_judged']} ({pct(r['verb_misfit_rate'])})")  # fmt: skip
    con = make_console()
    con.print(table)
    if "llm_answers" in s:
        la = s["llm_answers"]
        con.print(f"LLM rewriter {la['model']} ({la['server']}): {la['unparsable']} of {la['answers']} answers unparsable "
                  f"({pct(la['unparsable_rate'])}), {la['fallbacks']} offline fallbacks")  # fmt: skip
    smp = payload["sample"]
    con.print(f"sample for human rating: {smp['size']} of {smp['population']} (fraction {smp['fraction']}, seed {smp['seed']}), "
              f"{payload['files']['images']} images: {Path(args.out) / 'audit.html'}, {Path(args.out) / 'audit.csv'}")  # fmt: skip
    if args.json:
        print(json.dumps(payload))
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "check",
        help="validate a dataset file and print a summary",
        description="Detect the kind of file (MP3D connectivity, R2R / REVERIE episodes or results, REVERIE BBoxes "
        "(per viewpoint or merged BBoxes.json), Habitat PointNav / ObjectNav, VLN-CE (R2R-CE, RxR-CE), RxR guide "
        "annotations, view features, lingonav episodes, scenes, dataset and run directories), validate it and print a "
        "summary, or the first error with its "
        "file, record and field. Known formats lingonav does not read (RxR follower files and pose traces, VLN-CE "
        "ground-truth actions, Habitat EQA / ImageNav / rearrangement) are named and refused.",
    )
    p.add_argument("path", help="a file, or a directory of connectivity or REVERIE box files")
    p.add_argument("--kind", default=None, help="skip detection: connectivity, r2r, r2r_results, reverie, reverie_results, "
                   "reverie_bboxes, habitat_pointnav, habitat_objectnav, vlnce, rxr, features, lingonav_episodes, mp3d_regions, "
                   "lingonav_scene, lingonav_dataset (a dataset directory), lingonav_run (a run directory)")
    p.add_argument("--connectivity", default=None, help="directory of *_connectivity.json to check episode viewpoints against")
    p.add_argument("--skip-bad", action="store_true", help="count bad records instead of stopping at the first")
    p.set_defaults(func=_check)

    e = subparsers.add_parser(
        "export",
        help="export lingonav houses and episodes as MP3D / R2R / REVERIE / Habitat files",
        description="Write connectivity graphs, R2R and REVERIE episode files (train, val_seen, val_unseen), REVERIE "
        "object boxes (per viewpoint and merged BBoxes.json), Habitat PointNav episodes (no scene asset) and a view-feature "
        "file, so an R2R / REVERIE codebase (DUET, HAMT) trains on lingonav worlds. Scan and viewpoint ids have no '_'. "
        "With --houses N the last max(1, round(N/5)) houses give val_unseen, the others train and val_seen.",
    )
    e.add_argument("--dataset", default=None, help="a dataset directory from 'lingonav dataset generate'")
    e.add_argument("--houses", type=int, default=None, help="or: generate this many houses")
    e.add_argument("--episodes", type=int, default=5, help="with --houses: train / val_unseen episodes per task and house; val_seen gets a fifth (default 5)")
    e.add_argument("--rooms", default="5-8", help="with --houses: rooms per house, A-B (default 5-8)")
    e.add_argument("--seed", type=int, default=0, help="with --houses: seed of the first house (default 0)")
    e.add_argument("--out", required=True,
                   help="output directory: new, empty, or an earlier export (which is replaced, never mixed with)")
    e.add_argument("--force", action="store_true", help="write into a non-empty --out that is not an earlier export")
    e.add_argument("--features", default="render", choices=("render", "zeros", "none"),
                   help="view features: rendered and pooled (48 per view, default), zeros, or none")
    e.add_argument("--feature-dim", type=int, default=None, help="zero-pad features to this size (2048 for ResNet-152 readers)")
    e.add_argument("--feature-format", default="tsv", choices=("tsv", "hdf5"), help="feature file format (default tsv)")
    e.set_defaults(func=_export)

    r = subparsers.add_parser(
        "reverie-navnf",
        help="build a NAV-NF dataset from REVERIE episodes and boxes on Matterport3D scans",
        description="Turn REVERIE episode files, REVERIE BBoxes, Matterport3D house segmentations (or a "
        "{scan: {viewpoint: region label}} JSON file) and connectivity graphs into NAV-NF feasible/infeasible pairs, "
        "written as a NAV-NF dataset directory (navnf.json, navnf/<split>.jsonl.gz, scenes/) that read_navnf_dataset reads.",
    )
    r.add_argument("--episodes", action="append", required=True,
                   help="a REVERIE_<split>.json file (repeat for more splits; the split comes from the name)")
    r.add_argument("--split", default=None, help="the split of a single --episodes file: train, val_seen or val_unseen")
    r.add_argument("--bboxes", required=True, help="REVERIE's BBoxes/ directory (<scan>_<viewpoint>.json files)")
    r.add_argument("--regions", required=True,
                   help="a directory of <scan>.house files (any depth, e.g. v1/scans), one .house file, or a region JSON file")
    r.add_argument("--connectivity", required=True, help="directory of <scan>_connectivity.json files")
    r.add_argument("--out", required=True, help="output dataset directory")
    r.add_argument("--seed", type=int, default=0, help="seed of the rewrites (default 0)")
    r.add_argument("--max-pairs", type=int, default=None, help="at most this many pairs per scan and split (default all)")
    r.add_argument("--landmark-rate", type=float, default=0.0, help="fraction of instructions given an extra landmark (default 0)")
    r.add_argument("--min-coverage", type=float, default=0.85, help="drop pairs whose search sees less of the room (default 0.85)")
    r.add_argument("--rewriter", default="offline", choices=("offline", "llm"), help="rewriter backend (default offline)")
    r.add_argument("--skip-missing", action="store_true", help="leave out scans without a connectivity or house file")
    r.add_argument("--json", action="store_true", help="also print the counts as one JSON line")
    r.set_defaults(func=_reverie_navnf)

    a = subparsers.add_parser(
        "audit-navnf",
        help="audit a NAV-NF dataset's rewrites independently and write a sample (HTML + CSV + views) for human rating",
        description="Check every infeasible instruction of a NAV-NF dataset directory against the target room's object "
        "annotations (is the new object there after all?), whether its verb phrase can be read back, and whether the verb "
        "fits the object (lingonav.language.lexicon.verb_fits); with an LLM rewriter also the share of its answers that "
        "could not be parsed. Writes a seeded sample (default 5%%) to --out: audit.csv (with empty rating columns), "
        "audit.html (the room's rendered views inline), images/*.png and audit.json (the summary).",
    )
    a.add_argument("data", help="a NAV-NF dataset directory (navnf.json; lingonav bench navnf --work, lingonav data reverie-navnf)")
    a.add_argument("--out", required=True, help="output directory")
    a.add_argument("--fraction", type=float, default=0.05, help="share of the infeasible rewrites sampled for rating (default 0.05)")
    a.add_argument("--seed", type=int, default=0, help="seed of the sample (default 0)")
    a.add_argument("--views", type=int, default=3, help="viewpoints of the target room rendered per sampled rewrite (default 3)")
    a.add_argument("--split", action="append", default=None, help="only this split (repeatable; default all)")
    a.add_argument("--json", action="store_true", help="also print audit.json as one JSON line")
    a.set_defaults(func=_audit_navnf)
