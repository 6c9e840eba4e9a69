"""NAV-NF datasets: procedural houses split by house, pairs per split, and their directory.

The episodes themselves (:class:`~lingonav.tasks.navnf.NavNFEpisode`) and the pipeline that
builds a scene's feasible/infeasible pairs (:func:`~lingonav.tasks.navnf.build_navnf_pairs`)
are the task's (:mod:`lingonav.tasks.navnf`); this module generates houses, assigns them to
splits and writes and reads a dataset directory::

    navnf.json                    manifest: format, version, scene ids, counts per split, meta
    scenes/<scene_id>.json        the houses
    navnf/<split>.jsonl.gz        episodes (train, val_seen, val_unseen)

``train`` and ``val_seen`` share houses (different episodes), ``val_unseen`` houses are never
trained on. ``python -m lingonav.datasets.navnf audit DATA_DIR`` runs the verifier's audit
(:func:`lingonav.language.verifier.audit`) on a directory written here.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.datasets.episodes import read_episodes, write_episodes
from lingonav.datasets.generate import derived_seed
from lingonav.errors import FormatError, OptionError
from lingonav.language.rewriter import Rewriter
from lingonav.language.verifier import DetectorConfig, Verifier, audit
from lingonav.tasks.navnf import NAVNF_SPLITS, BuildStats, NavNFConfig, NavNFEpisode, build_navnf_pairs
from lingonav.world.scene import Scene


@dataclass
class NavNFDatasetSpec:
    """A NAV-NF dataset: houses, pairs per house, seed."""

    houses: int = 10
    pairs_per_house: int = 8
    val_seen_pairs: int = 2  # per training house
    seed: int = 0
    rooms: tuple[int, int] = (5, 8)
    unseen_fraction: float = 0.3


def split_houses(n: int, unseen_fraction: float) -> tuple[list[int], list[int]]:
    """House indices for training (train + val_seen) and for val_unseen."""
    if n < 2:
        raise OptionError("--houses", f"need at least 2 houses (train and val_unseen), got {n}")
    n_unseen = min(n - 1, max(1, int(round(unseen_fraction * n))))
    return list(range(n - n_unseen)), list(range(n - n_unseen, n))


def generate_navnf(
    spec: NavNFDatasetSpec, *, rewriter: Rewriter | None = None, verifier: Verifier | None = None,
    config: NavNFConfig | None = None, progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, list[NavNFEpisode]], dict[str, Scene], BuildStats]:
    """Generate houses and NAV-NF episodes per split (deterministic in ``spec.seed``)."""
    from lingonav.world.house import generate_house

    train, unseen = split_houses(spec.houses, spec.unseen_fraction)
    splits: dict[str, list[NavNFEpisode]] = {s: [] for s in NAVNF_SPLITS}
    scenes: dict[str, Scene] = {}
    stats = BuildStats()
    for k in range(spec.houses):
        scene = generate_house(spec.seed * 1_000_003 + k, rooms=spec.rooms)
        scenes[scene.id] = scene
        jobs = [("train", spec.pairs_per_house), ("val_seen", spec.val_seen_pairs)] if k in train else [("val_unseen", spec.pairs_per_house)]
        for split, n in jobs:
            if n <= 0:
                continue
            eps, st = build_navnf_pairs(
                scene, n, seed=derived_seed(spec.seed, "navnf", scene.id, split), split=split,
                rewriter=rewriter, verifier=verifier, config=config,
            )  # fmt: skip
            if split == "val_seen":
                for e in eps:
                    e.episode_id += "_vs"
                    e.pair_id += "_vs"
            splits[split] += eps
            stats.add(st)
        if progress is not None:
            progress(scene.id)
    return splits, scenes, stats


def write_navnf_dataset(out: str | PathLike[str], splits: dict[str, list[NavNFEpisode]], scenes: dict[str, Scene], meta: dict[str, Any]) -> Path:
    """Write ``navnf/<split>.jsonl.gz``, ``scenes/`` and ``navnf.json`` (the manifest) under ``out``."""
    from lingonav.world.io import save_scene

    root = Path(out)
    for sid, scene in scenes.items():
        save_scene(scene, root / "scenes" / f"{sid}.json")
    for split, eps in splits.items():
        write_episodes(root / "navnf" / f"{split}.jsonl.gz", eps)
    manifest = {"format": "lingonav.navnf", "version": 1, "scenes": sorted(scenes), "counts": {s: len(e) for s, e in splits.items()}, **meta}
    (root / "navnf.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return root


def read_navnf_dataset(root: str | PathLike[str]) -> tuple[dict[str, list[NavNFEpisode]], dict[str, Scene]]:
    """Episodes per split and the scenes of a directory written by :func:`write_navnf_dataset`."""
    from lingonav.world.io import load_scene

    r = Path(root)
    mpath = r / "navnf.json"
    if not mpath.exists():
        raise FormatError("no navnf.json here", path=mpath, hint="write one with `lingonav bench navnf --work DIR`")
    manifest = json.loads(mpath.read_text())
    scenes = {sid: load_scene(r / "scenes" / f"{sid}.json") for sid in manifest["scenes"]}
    splits = {}
    for s in NAVNF_SPLITS:
        p = r / "navnf" / f"{s}.jsonl.gz"
        eps = read_episodes(p) if p.exists() else []
        for k, e in enumerate(eps):
            if not isinstance(e, NavNFEpisode):
                raise FormatError(f"expected a navnf episode, got {e.task!r}", path=p, record=k, field="task")
        splits[s] = eps  # type: ignore[assignment]
    return splits, scenes


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m lingonav.datasets.navnf audit DATA_DIR [--fraction 0.05] [--seed 0] [--threshold 0.7]``."""
    p = argparse.ArgumentParser(prog="python -m lingonav.datasets.navnf", description="NAV-NF dataset tools")
    sub = p.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("audit", help="sample generated infeasible episodes and report the verifier's error rate")
    a.add_argument("data", help="a NAV-NF dataset directory (lingonav bench navnf writes one under --work)")
    a.add_argument("--fraction", type=float, default=0.05)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--threshold", type=float, default=0.7)
    args = p.parse_args(argv)
    episodes, scenes = read_navnf_dataset(args.data)
    rep = audit([e for split in episodes.values() for e in split], scenes, fraction=args.fraction, seed=args.seed,
                config=DetectorConfig(threshold=args.threshold))  # fmt: skip
    print(json.dumps(rep.to_dict() | {"sampled_ids": rep.sampled_ids[:10]}, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
