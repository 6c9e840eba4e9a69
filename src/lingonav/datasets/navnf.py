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

One format: :func:`write_navnf_dataset` also writes ``dataset.json``, the manifest of a lingonav
dataset (:class:`lingonav.datasets.generate.Dataset`: task ``navnf``, the houses of each split,
the episode counts; :func:`dataset_manifest`), so a directory written here (``lingonav bench
navnf --work``, ``lingonav data reverie-navnf``) is what ``lingonav dataset generate --task
navnf`` writes too and ``lingonav evaluate --data DIR --task navnf`` reads; ``navnf.json`` keeps
the pipeline's record (counts of dropped pairs, the sources, an LLM rewriter's report). A
directory written before ``dataset.json`` existed (``navnf.json`` alone) is read the same way
(:func:`manifest_from_navnf_dir`). :func:`read_navnf_dataset` reads any of them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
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


def dataset_manifest(
    splits: Mapping[str, Sequence[NavNFEpisode]], scene_ids: Iterable[str], *, scene_splits: Mapping[str, Sequence[str]] | None = None,
    path: str | PathLike[str] | None = None,
) -> dict[str, Any]:
    """The ``dataset.json`` manifest (``"format": "lingonav.dataset"``) of NAV-NF ``splits`` over
    the houses ``scene_ids``: task ``navnf``, the houses of each split (``scene_splits``, else those
    of the split's episodes; ``val_seen`` also lists the training houses, as generated datasets
    do), the episode counts. Checked (:func:`lingonav.datasets.validate.check_manifest`): a house
    in two of train / val_unseen / test is a :class:`FormatError` naming ``path`` and the split.
    """
    from lingonav.datasets.generate import SPLITS
    from lingonav.datasets.validate import check_manifest

    known = set(scene_ids)
    by_split: dict[str, list[str]] = {}
    for split, eps in splits.items():
        if split not in SPLITS:
            raise FormatError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}", path=path, field="scenes")
        ids = scene_splits[split] if scene_splits is not None and split in scene_splits else [e.scene_id for e in eps]
        by_split[split] = sorted(set(ids))
    if "val_seen" in by_split:
        by_split["val_seen"] = sorted(set(by_split["val_seen"]) | set(by_split.get("train", ())))
    for split, ids in by_split.items():
        missing = [i for i in ids if i not in known]
        if missing:
            raise FormatError(f"split {split} names house {missing[0]!r}, which is not among the dataset's scenes", path=path,
                              field=f"scenes.{split}")  # fmt: skip
    manifest = {"format": "lingonav.dataset", "version": 1, "tasks": ["navnf"], "world": "house", "houses": len(known),
                "scenes": by_split, "episodes": {"navnf": {s: len(e) for s, e in splits.items()}}, "navnf_meta": "navnf.json"}
    return check_manifest(manifest, path)


def write_navnf_dataset(
    out: str | PathLike[str], splits: dict[str, list[NavNFEpisode]], scenes: dict[str, Scene], meta: dict[str, Any], *,
    scene_splits: Mapping[str, Sequence[str]] | None = None,
) -> Path:
    """Write ``navnf/<split>.jsonl.gz``, ``scenes/``, ``navnf.json`` (the pipeline's record: format,
    scene ids, counts, ``meta``) and ``dataset.json`` (:func:`dataset_manifest`, with the houses
    of each split from ``scene_splits`` or the episodes) under ``out``."""
    from lingonav.parallel import atomic_write_bytes
    from lingonav.world.io import save_scene

    root = Path(out)
    manifest_ds = dataset_manifest(splits, scenes, scene_splits=scene_splits, path=root / "dataset.json")  # checked first
    for sid, scene in scenes.items():
        save_scene(scene, root / "scenes" / f"{sid}.json")
    for split, eps in splits.items():
        write_episodes(root / "navnf" / f"{split}.jsonl.gz", eps)
    manifest = {"format": "lingonav.navnf", "version": 1, "scenes": sorted(scenes), "counts": {s: len(e) for s, e in splits.items()}, **meta}
    (root / "navnf.json").write_text(json.dumps(manifest, indent=2) + "\n")
    atomic_write_bytes(root / "dataset.json", (json.dumps(manifest_ds, indent=2) + "\n").encode())
    return root


def _read_navnf_json(mpath: Path) -> dict[str, Any]:
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise FormatError(f"not valid JSON ({e})", path=mpath) from None
    if not isinstance(manifest, dict) or manifest.get("format") != "lingonav.navnf":
        raise FormatError('not a NAV-NF manifest (expected "format": "lingonav.navnf")', path=mpath, field="format")
    ids = manifest.get("scenes")
    if not isinstance(ids, list) or not all(isinstance(i, str) and i for i in ids):
        raise FormatError("expected a list of scene ids", path=mpath, field="scenes")
    return manifest


def _navnf_split_files(r: Path) -> dict[str, list[NavNFEpisode]]:
    splits: dict[str, list[NavNFEpisode]] = {}
    for s in NAVNF_SPLITS:
        p = r / "navnf" / f"{s}.jsonl.gz"
        eps = read_episodes(p) if p.exists() else []
        for k, e in enumerate(eps):
            if not isinstance(e, NavNFEpisode):
                raise FormatError(f"expected a navnf episode, got {e.task!r}", path=p, record=k, field="task")
        splits[s] = eps  # type: ignore[assignment]
    return splits


def manifest_from_navnf_dir(root: str | PathLike[str]) -> dict[str, Any]:
    """The ``dataset.json`` manifest of a NAV-NF directory holding ``navnf.json`` alone (written
    before :func:`write_navnf_dataset` wrote ``dataset.json``): the houses of each split are
    those of its episodes (:func:`dataset_manifest`)."""
    r = Path(root)
    mpath = r / "navnf.json"
    manifest = _read_navnf_json(mpath)
    splits = {s: eps for s, eps in _navnf_split_files(r).items() if eps or (r / "navnf" / f"{s}.jsonl.gz").exists()}
    return dataset_manifest(splits, manifest["scenes"], path=mpath)


def read_navnf_dataset(root: str | PathLike[str]) -> tuple[dict[str, list[NavNFEpisode]], dict[str, Scene]]:
    """Episodes per split and the scenes of a NAV-NF directory: one :func:`write_navnf_dataset`
    wrote (``navnf.json``), or any lingonav dataset with task ``navnf`` (``dataset.json``, e.g.
    ``lingonav dataset generate --task navnf``; its splits as the manifest lists them)."""
    from lingonav.world.io import load_scene

    r = Path(root)
    mpath = r / "navnf.json"
    if not mpath.exists():
        if (r / "dataset.json").exists():
            from lingonav.datasets.generate import Dataset

            ds = Dataset(r)
            if "navnf" not in ds.tasks:
                raise FormatError(f"a dataset of {', '.join(ds.tasks)}, without navnf episodes", path=r / "dataset.json",
                                  field="tasks", hint="generate one with `lingonav dataset generate --task navnf`")  # fmt: skip
            splits = {s: ds.episodes("navnf", s) for s in ds.splits}
            ids = sorted({i for v in ds.manifest["scenes"].values() for i in v})
            return splits, {sid: ds.scene(sid) for sid in ids}  # type: ignore[return-value]
        raise FormatError("no navnf.json or dataset.json here", path=mpath,
                          hint="write one with `lingonav dataset generate --task navnf --out DIR` or `lingonav bench navnf --work DIR`")
    manifest = _read_navnf_json(mpath)
    scenes = {sid: load_scene(r / "scenes" / f"{sid}.json") for sid in manifest["scenes"]}
    return _navnf_split_files(r), scenes


def read_navnf_meta(root: str | PathLike[str]) -> dict[str, Any]:
    """The pipeline's record of a NAV-NF directory: ``navnf.json``, or for a generated dataset
    without one, its ``dataset.json`` (whose ``"sampling"`` entry says how the pairs were built)."""
    r = Path(root)
    for name in ("navnf.json", "dataset.json"):
        if (r / name).exists():
            try:
                d = json.loads((r / name).read_text(encoding="utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                raise FormatError(f"not valid JSON ({e})", path=r / name) from None
            if not isinstance(d, dict):
                raise FormatError("expected a JSON object", path=r / name)
            return d
    raise FormatError("no navnf.json or dataset.json here", path=r / "navnf.json")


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
