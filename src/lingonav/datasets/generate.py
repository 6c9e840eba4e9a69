"""Episode datasets on procedural houses, split by scene.

Layout of a dataset directory::

    dataset.json                  manifest: seed, tasks, options, scene ids per split, counts
    scenes/<scene_id>.json|.npz   the houses
    <task>/<split>.jsonl.gz       episodes

Splits: ``train`` and ``val_seen`` use the training houses (different episodes),
``val_unseen`` and ``test`` use houses never seen in training. The same arguments give the
same bytes.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.datasets.episodes import read_episodes, write_episodes
from lingonav.errors import FormatError, OptionError
from lingonav.tasks.episode import Episode
from lingonav.world.scene import Scene

SPLITS = ("train", "val_seen", "val_unseen", "test")


def dataset_tasks() -> tuple[str, ...]:
    """The tasks ``--task all`` generates: every registered task with a per-house sampler."""
    from lingonav.tasks.registry import task_names

    return task_names(in_datasets=True)


def split_scenes(n_houses: int) -> dict[str, list[int]]:
    """House indices per split: about 70% train, 10% val_unseen, 20% test (at least one each when n >= 3)."""
    if n_houses < 3:
        raise OptionError("--houses", f"need at least 3 houses (train, val_unseen, test), got {n_houses}")
    n_val = max(1, round(0.1 * n_houses))
    n_test = max(1, round(0.2 * n_houses))
    n_train = n_houses - n_val - n_test
    idx = list(range(n_houses))
    return {"train": idx[:n_train], "val_unseen": idx[n_train : n_train + n_val], "test": idx[n_train + n_val :]}


def derived_seed(*parts: object) -> int:
    """A stable 31-bit seed from any parts (CRC32 of their text)."""
    return zlib.crc32("/".join(map(str, parts)).encode("utf-8")) & 0x7FFFFFFF


def sample_episodes(task: str, scene: Scene, count: int, *, seed: int, split: str) -> list[Episode]:
    """``count`` episodes of ``task`` in ``scene`` (the task's registered sampler)."""
    from lingonav.tasks.registry import task_names, tasks

    spec = tasks().get(task)
    if spec is None or spec.sample is None:
        raise OptionError("--task", f"unknown task {task!r}; choose from {', '.join(task_names(sampled=True))}")
    return list(spec.sample(scene, count, seed=seed, split=split))


@dataclass(frozen=True)
class DatasetSpec:
    """What to generate."""

    tasks: tuple[str, ...]
    houses: int
    episodes: int  # per house for train / val_unseen / test; val_seen gets a fifth
    seed: int = 0
    rooms: tuple[int, int] = (5, 10)
    house_options: dict[str, Any] = field(default_factory=dict, hash=False)


@dataclass(frozen=True)
class HouseJob:
    """One shard of a dataset: house ``index`` of ``split``, generated under ``root``."""

    spec: DatasetSpec
    index: int
    split: str
    root: str


def house_seed(spec: DatasetSpec, index: int) -> int:
    return spec.seed * 1_000_003 + index


def run_house_job(job: HouseJob) -> str:
    """Generate one house and its episodes for every task; write ``shards/<scene>.json`` atomically.

    Returns the scene id. Skips the work when the shard is already there (a rerun after a
    crash does only what is missing).
    """
    from lingonav.parallel import atomic_write_bytes
    from lingonav.world.house import generate_house
    from lingonav.world.io import save_scene

    spec, root = job.spec, Path(job.root)
    scene_id = house_id(house_seed(spec, job.index))
    shard = root / "shards" / f"{scene_id}.json"
    if shard.exists():
        return scene_id
    scene = generate_house(house_seed(spec, job.index), rooms=spec.rooms, **spec.house_options)
    assert scene.id == scene_id, (scene.id, scene_id)
    save_scene(scene, root / "scenes" / f"{scene.id}.json")
    episodes: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for task in spec.tasks:
        eps = {job.split: sample_episodes(task, scene, spec.episodes, seed=derived_seed(spec.seed, task, scene.id, job.split), split=job.split)}
        if job.split == "train":
            vs = sample_episodes(
                task, scene, max(1, spec.episodes // 5), seed=derived_seed(spec.seed, task, scene.id, "val_seen"), split="val_seen"
            )
            for e in vs:  # episode ids stay unique within the dataset
                e.episode_id += "_vs"
            eps["val_seen"] = vs
        episodes[task] = {split: [e.to_dict() for e in v] for split, v in eps.items()}
    atomic_write_bytes(shard, json.dumps({"scene_id": scene.id, "split": job.split, "episodes": episodes}).encode())
    return scene.id


def house_id(seed: int) -> str:
    """The scene id ``generate_house`` gives the house of ``seed``."""
    return f"house_{seed:06d}"


def generate_dataset(
    spec: DatasetSpec,
    out: str | PathLike[str],
    progress: Callable[[str], None] | None = None,
    executor: Any = None,
) -> dict[str, Any]:
    """Generate houses and episodes for every task in ``spec`` under ``out``; returns the manifest.

    Each house is one shard (``shards/<scene>.json``), generated by ``executor``
    (:class:`lingonav.parallel.Executor`; in-process by default) and then merged in house
    order, so every backend and worker count gives the same bytes. Shards already present
    are reused: rerunning after a crash finishes the rest.
    """
    from lingonav.parallel import Executor
    from lingonav.tasks.episode import episode_from_dict
    from lingonav.tasks.registry import task_names

    for t in spec.tasks:
        if t not in task_names(sampled=True):
            raise OptionError("--task", f"unknown task {t!r}; choose from {', '.join(task_names(sampled=True))}")
    if spec.episodes < 1:
        raise OptionError("--episodes", f"must be at least 1, got {spec.episodes}")
    root = Path(out)
    splits = split_scenes(spec.houses)
    jobs = [HouseJob(spec, k, split, str(root)) for split, idxs in splits.items() for k in idxs]
    ex = executor or Executor("inprocess")
    scene_list = ex.map(run_house_job, jobs, on_done=(lambda _i, sid: progress(sid)) if progress else None)
    scene_ids: dict[str, list[str]] = {s: [] for s in SPLITS}
    per_split: dict[str, dict[str, list[Episode]]] = {t: {s: [] for s in SPLITS} for t in spec.tasks}
    for job, sid in zip(jobs, scene_list):
        scene_ids[job.split].append(sid)
        shard_path = root / "shards" / f"{sid}.json"
        shard = json.loads(shard_path.read_text())
        for task in spec.tasks:
            for split, dicts in shard["episodes"][task].items():
                per_split[task][split] += [episode_from_dict(d, path=str(shard_path), record=i) for i, d in enumerate(dicts)]
    scene_ids["val_seen"] = list(scene_ids["train"])
    counts: dict[str, dict[str, int]] = {}
    from lingonav.tasks.registry import get_task

    for task in spec.tasks:
        finalize = get_task(task).finalize
        if finalize is not None:
            for split in SPLITS:
                finalize(per_split[task][split])
        counts[task] = {}
        for split in SPLITS:
            write_episodes(root / task / f"{split}.jsonl.gz", per_split[task][split])
            counts[task][split] = len(per_split[task][split])
    from lingonav.language.speaker import instruction_stats

    language = {
        task: instruction_stats([e.instruction for s in SPLITS for e in per_split[task][s]])  # type: ignore[attr-defined]
        for task in spec.tasks
        if any(getattr(e, "instruction", "") for s in SPLITS for e in per_split[task][s]) and get_task(task).kind == "graph"
    }
    manifest = {
        "format": "lingonav.dataset",
        "version": 1,
        "seed": spec.seed,
        "tasks": list(spec.tasks),
        "houses": spec.houses,
        "episodes_per_house": spec.episodes,
        "rooms": list(spec.rooms),
        "house_options": spec.house_options,
        "scenes": {s: scene_ids[s] for s in SPLITS},
        "episodes": counts,
        "instructions": language,
    }
    (root / "dataset.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


class Dataset:
    """A generated dataset directory: manifest, scenes (loaded on demand, cached) and episodes."""

    def __init__(self, root: str | PathLike[str]) -> None:
        self.root = Path(root)
        mpath = self.root / "dataset.json"
        try:
            self.manifest: dict[str, Any] = json.loads(mpath.read_text())
        except FileNotFoundError:
            raise FormatError(
                "no dataset.json here", path=mpath, hint="create one with `lingonav dataset generate --out DIR`"
            ) from None
        except json.JSONDecodeError as e:
            raise FormatError(f"not valid JSON ({e.msg})", path=mpath) from None
        if self.manifest.get("format") != "lingonav.dataset":
            raise FormatError("not a lingonav dataset manifest", path=mpath, field="format")
        self._scenes: dict[str, Scene] = {}

    @property
    def tasks(self) -> list[str]:
        return list(self.manifest["tasks"])

    def episodes(self, task: str, split: str) -> list[Episode]:
        if task not in self.tasks:
            raise OptionError("--task", f"dataset {self.root} has tasks {self.tasks}, not {task!r}")
        if split not in SPLITS:
            raise OptionError("--split", f"unknown split {split!r}; choose from {', '.join(SPLITS)}")
        return read_episodes(self.root / task / f"{split}.jsonl.gz")

    def scene(self, scene_id: str) -> Scene:
        if scene_id not in self._scenes:
            from lingonav.world.io import load_scene

            self._scenes[scene_id] = load_scene(self.root / "scenes" / f"{scene_id}.json")
        return self._scenes[scene_id]

    def scenes_for(self, episodes: Sequence[Episode]) -> dict[str, Scene]:
        return {sid: self.scene(sid) for sid in sorted({e.scene_id for e in episodes})}
