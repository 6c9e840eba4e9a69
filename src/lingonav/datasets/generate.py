"""Episode datasets on procedural houses or city regions, split by scene.

Layout of a dataset directory::

    dataset.json                  manifest: seed, tasks, options, scene ids per split, counts
    scenes/<scene_id>.json|.npz   the houses (Scene JSON + grids, :mod:`lingonav.world.io`)
    scenes/<region_id>.json       or the city regions (:mod:`lingonav.world.city_io`)
    <task>/<split>.jsonl.gz       episodes

A dataset's scenes come from one world, the world of its tasks (:attr:`TaskSpec.world
<lingonav.tasks.registry.TaskSpec.world>`): houses for the house tasks (``--task all``);
regions of one procedural city (:mod:`lingonav.world.city`) for street route following (``DatasetSpec.city(...)``; ``lingonav dataset generate --task street
--regions N``). The manifest of a city dataset says ``"world": "city"`` and records the
region count, routes per region and the city options (style, region size, instruction style).

NAV-NF (``--task navnf``, not part of ``--task all``) samples feasible/infeasible pairs per house
with the offline rewriter and the verifier (:func:`lingonav.tasks.navnf.sample_navnf_episodes`;
``--episodes`` counts episodes, two per pair); the manifest's ``"sampling"`` entry records how
they were built (:attr:`TaskSpec.sampling <lingonav.tasks.registry.TaskSpec.sampling>`).
:func:`lingonav.datasets.navnf.write_navnf_dataset` (``lingonav bench navnf``, ``lingonav data
reverie-navnf``) writes this same layout, and :class:`Dataset` also reads a NAV-NF directory
written before it wrote ``dataset.json`` (``navnf.json`` alone).

Splits: ``train`` and ``val_seen`` use the training scenes (different episodes),
``val_unseen`` and ``test`` use scenes never seen in training (no house or region is in two
of train / val_unseen / test). The same arguments give the same bytes.

Reusing ``--out``: the directory records its spec in ``settings.json``
(:mod:`lingonav.outdir`); rerunning the same spec finishes an interrupted run, another spec
is refused (``force=True`` deletes the old dataset first), so shards of other settings are
never merged (no house listed as train while its episodes sit in val_unseen). A lock stops
two runs writing one directory; stale temporary files are removed.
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

SPLITS = ("train", "val_seen", "val_unseen", "test")


#: Options of a city dataset (``DatasetSpec.city_options``) and their defaults: the city style
#: (:data:`lingonav.world.city.CITY_STYLES`), the region side in metres and the route
#: instruction style (:data:`lingonav.language.route_instructions.STYLES`).
CITY_DEFAULTS: dict[str, Any] = {"city": "gridport", "region_size": 1000.0, "instructions": "google"}
#: Region sides (metres) a city dataset may ask for: routes are 200-1400 m long.
MIN_REGION_SIZE = 300.0
MAX_REGION_SIZE = 5000.0


def task_world(tasks: Sequence[str]) -> str:
    """The world (``"house"`` or ``"city"``) the scenes of ``tasks`` come from; every task of a
    dataset must share it (:class:`OptionError` otherwise, or for an unknown task)."""
    from lingonav.tasks.registry import task_names
    from lingonav.tasks.registry import tasks as registered

    specs = registered()
    worlds: dict[str, list[str]] = {}
    for t in tasks:
        if t not in specs or specs[t].sample is None:
            raise OptionError("--task", f"unknown task {t!r}; choose from {', '.join(task_names(sampled=True))}")
        worlds.setdefault(specs[t].world, []).append(t)
    if len(worlds) > 1:
        parts = "; ".join(f"{', '.join(ts)} on {w}s" for w, ts in worlds.items())
        raise OptionError("--task", f"one dataset holds scenes of one world ({parts}): generate them as separate datasets")
    return next(iter(worlds), "house")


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


def sample_episodes(
    task: str, scene: Any, count: int, *, seed: int, split: str, config: Any = None, **world_options: Any
) -> list[Episode]:
    """``count`` episodes of ``task`` in ``scene`` (the task's registered sampler): a house
    :class:`~lingonav.world.scene.Scene`, or a :class:`~lingonav.world.city.CityRegion` for a
    city task, whose sampler also takes ``world_options`` (``style``: the instruction style)."""
    from lingonav.tasks.registry import task_names, tasks

    spec = tasks().get(task)
    if spec is None or spec.sample is None:
        raise OptionError("--task", f"unknown task {task!r}; choose from {', '.join(task_names(sampled=True))}")
    try:
        return list(spec.sample(scene, count, seed=seed, split=split, config=config, **world_options))
    except ValueError as e:  # a sampler that cannot find `count` episodes here: the options ask too much
        if isinstance(e, (OptionError, FormatError)):
            raise
        raise OptionError("--episodes/--region-size" if spec.world == "city" else "--episodes/--rooms", f"{task} in {scene.id}: {e}") from None


@dataclass(frozen=True)
class DatasetSpec:
    """What to generate.

    Attributes:
        tasks: task names (all of one world, :func:`task_world`).
        houses: the number of scenes: houses, or for a city task (``world == "city"``) city
            regions (:meth:`city` spells it ``regions``).
        episodes: per scene for train / val_unseen / test; val_seen gets a fifth.
        seed: the dataset seed (houses, regions and episodes follow it).
        rooms: rooms per house (house tasks).
        house_options: extra keyword arguments of :func:`lingonav.world.house.generate_house`.
        city_options: city datasets: any of :data:`CITY_DEFAULTS` (city style, region size,
            instruction style); missing keys take the defaults.
    """

    tasks: tuple[str, ...]
    houses: int
    episodes: int  # per house for train / val_unseen / test; val_seen gets a fifth
    seed: int = 0
    rooms: tuple[int, int] = (5, 10)
    house_options: dict[str, Any] = field(default_factory=dict, hash=False)
    city_options: dict[str, Any] = field(default_factory=dict, hash=False)

    @classmethod
    def city(
        cls, tasks: Sequence[str] = ("street",), *, regions: int, episodes: int, seed: int = 0, city: str = CITY_DEFAULTS["city"],
        region_size: float = CITY_DEFAULTS["region_size"], instructions: str = CITY_DEFAULTS["instructions"],
    ) -> DatasetSpec:
        """A city dataset: ``regions`` regions of city style ``city``, ``episodes`` routes per region and split."""
        return cls(tasks=tuple(tasks), houses=regions, episodes=episodes, seed=seed,
                   city_options={"city": city, "region_size": region_size, "instructions": instructions})

    @property
    def world(self) -> str:
        """``"house"`` or ``"city"``: where the scenes of :attr:`tasks` come from."""
        return task_world(self.tasks)

    def city_settings(self) -> dict[str, Any]:
        """:data:`CITY_DEFAULTS` updated with :attr:`city_options` (sizes as floats)."""
        out = {**CITY_DEFAULTS, **self.city_options}
        if isinstance(out["region_size"], (int, float)) and not isinstance(out["region_size"], bool):
            out["region_size"] = float(out["region_size"])
        return out

    def validate(self) -> None:
        """:class:`OptionError` naming the option of any value no dataset can be made with."""
        from lingonav.world.priors import MAX_ROOMS, MIN_ROOMS

        if isinstance(self.tasks, str) or not self.tasks:
            raise OptionError("--task", f"expected a list of task names, got {self.tasks!r}")
        world = self.world  # unknown tasks and mixed worlds are errors
        if len(set(self.tasks)) != len(self.tasks):
            raise OptionError("--task", f"a task is named twice: {', '.join(self.tasks)}")
        scenes = "--regions" if world == "city" else "--houses"
        for name, v, lo, hi in ((scenes, self.houses, 3, MAX_HOUSES), ("--episodes", self.episodes, 1, MAX_EPISODES),
                                ("--seed", self.seed, 0, 2**31 - 1)):
            if isinstance(v, bool) or not isinstance(v, int):
                raise OptionError(name, f"expected an integer, got {v!r}")
            if not lo <= v <= hi:
                raise OptionError(name, f"must be within {lo}..{hi}, got {v}")
        r = self.rooms
        if (not isinstance(r, (tuple, list)) or len(r) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) for x in r)
                or not MIN_ROOMS <= r[0] <= r[1] <= MAX_ROOMS):
            raise OptionError("--rooms", f"expected A-B with {MIN_ROOMS} <= A <= B <= {MAX_ROOMS}, got {r!r}")
        if world == "city":
            self._validate_city()
        elif self.city_options:
            raise OptionError("--city", f"city options are for city tasks (street), not {', '.join(self.tasks)}")

    def _validate_city(self) -> None:
        from lingonav.language.route_instructions import STYLES
        from lingonav.world.city import CITY_STYLES

        unknown = sorted(set(self.city_options) - set(CITY_DEFAULTS))
        if unknown:
            raise OptionError("city_options", f"unknown option(s) {', '.join(unknown)}; known: {', '.join(CITY_DEFAULTS)}")
        if self.house_options:
            raise OptionError("house_options", "house options are for house tasks, not a city dataset")
        c = self.city_settings()
        if c["city"] not in CITY_STYLES:
            raise OptionError("--city", f"unknown city style {c['city']!r}; choose from {', '.join(CITY_STYLES)}")
        size = c["region_size"]
        if not isinstance(size, float) or not MIN_REGION_SIZE <= size <= MAX_REGION_SIZE:
            raise OptionError("--region-size", f"must be within {MIN_REGION_SIZE:g}..{MAX_REGION_SIZE:g} m "
                              f"(routes are 200-1400 m long), got {size!r}")  # fmt: skip
        if c["instructions"] not in STYLES:
            raise OptionError("--instructions", f"unknown instruction style {c['instructions']!r}; choose from {', '.join(STYLES)}")

    def settings(self) -> dict[str, Any]:
        """What decides the dataset's content (recorded in ``settings.json``)."""
        if self.world == "city":
            return {"command": "dataset generate", "world": "city", "tasks": list(self.tasks), "regions": self.houses,
                    "episodes_per_region": self.episodes, "seed": self.seed, "city_options": self.city_settings()}
        return {"command": "dataset generate", "tasks": list(self.tasks), "houses": self.houses,
                "episodes_per_house": self.episodes, "seed": self.seed, "rooms": list(self.rooms),
                "house_options": dict(self.house_options)}


#: Largest ``--houses`` and ``--episodes`` (per house) a dataset may ask for.
MAX_HOUSES = 100_000
MAX_EPISODES = 100_000


def estimate_seconds(spec: DatasetSpec, workers: int = 1) -> float:
    """A rough wall-clock estimate of :func:`generate_dataset`: per house 0.05 s, plus 0.004 s per
    room of the largest house size, plus 0.001 s per episode and task (val_seen adds a fifth);
    fitted to one uncontended core by ``benchmarks/bad_input_bench.py`` (a loaded machine is slower).
    City datasets: per region (side ``s`` km) ``2 s^4`` plus ``0.05 s^3`` per route."""
    if spec.world == "city":
        # A region of side s km: about 2 s^4 to generate (connectivity checks of the one-way
        # and removed streets grow fast with size) and 0.05 s^3 per route (single-source
        # Dijkstra rows and the directions), measured on one shared core at 0.4-1 km regions.
        side = float(spec.city_settings()["region_size"]) / 1000.0
        per_house = 2.0 * side**4 + 0.05 * side**3 * 1.2 * spec.episodes * len(spec.tasks)
    else:
        per_house = 0.05 + 0.004 * spec.rooms[1] + 0.001 * 1.2 * spec.episodes * len(spec.tasks)
    return spec.houses * per_house / max(1, min(workers, spec.houses))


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
    if shard.exists() and _shard_matches(shard, scene_id, job.split, spec.tasks):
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
            for e in vs:  # episode ids stay unique within the dataset (and NAV-NF pair ids)
                e.episode_id += "_vs"
                if getattr(e, "pair_id", ""):
                    e.pair_id += "_vs"  # type: ignore[attr-defined]
            eps["val_seen"] = vs
        episodes[task] = {split: [e.to_dict() for e in v] for split, v in eps.items()}
    atomic_write_bytes(shard, json.dumps({"scene_id": scene.id, "split": job.split, "episodes": episodes}).encode())
    return scene.id


@dataclass(frozen=True)
class RegionJob:
    """One shard of a city dataset: region ``index`` (of ``split``), generated under ``root``."""

    spec: DatasetSpec
    index: int
    split: str
    root: str


def region_id(spec: DatasetSpec, index: int) -> str:
    """The scene id of region ``index`` of a city dataset (``"<city>_r<index>"``, as
    :func:`lingonav.world.city.generate_region` names it)."""
    return f"{spec.city_settings()['city']}_r{index}"


def run_region_job(job: RegionJob) -> str:
    """Generate one city region and its routes for every task; write ``scenes/<id>.json`` and
    ``shards/<id>.json`` (atomically). Returns the region id; skips a region already done.

    Region ``k`` is :func:`~lingonav.world.city.generate_region` of the city style (its side set
    to ``region_size``) with the dataset seed and index ``k``, its ``split`` the dataset split.
    """
    from dataclasses import replace

    from lingonav.parallel import atomic_write_bytes
    from lingonav.world.city import CITY_STYLES, generate_region
    from lingonav.world.city_io import save_region

    spec, root = job.spec, Path(job.root)
    c = spec.city_settings()
    scene_id = region_id(spec, job.index)
    shard = root / "shards" / f"{scene_id}.json"
    if shard.exists() and _shard_matches(shard, scene_id, job.split, spec.tasks):
        return scene_id
    region = generate_region(replace(CITY_STYLES[c["city"]], size=float(c["region_size"])), spec.seed, job.index)
    assert region.id == scene_id, (region.id, scene_id)
    region.split = job.split
    save_region(region, root / "scenes" / f"{scene_id}.json")
    episodes: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for task in spec.tasks:
        eps = {job.split: sample_episodes(task, region, spec.episodes, seed=derived_seed(spec.seed, task, scene_id, job.split),
                                          split=job.split, style=c["instructions"])}
        if job.split == "train":
            vs = sample_episodes(task, region, max(1, spec.episodes // 5), seed=derived_seed(spec.seed, task, scene_id, "val_seen"),
                                 split="val_seen", style=c["instructions"])
            for e in vs:  # episode ids stay unique within the dataset
                e.episode_id += "_vs"
            eps["val_seen"] = vs
        episodes[task] = {split: [e.to_dict() for e in v] for split, v in eps.items()}
    atomic_write_bytes(shard, json.dumps({"scene_id": scene_id, "split": job.split, "episodes": episodes}).encode())
    return scene_id


def _shard_matches(shard: Path, scene_id: str, split: str, tasks: Sequence[str]) -> bool:
    """Whether a finished shard is this job's (same scene, split and tasks); a stranger is regenerated."""
    try:
        d = json.loads(shard.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, OSError):
        return False
    return (isinstance(d, dict) and d.get("scene_id") == scene_id and d.get("split") == split
            and isinstance(d.get("episodes"), dict) and all(isinstance(d["episodes"].get(t), dict) for t in tasks))


def house_id(seed: int) -> str:
    """The scene id ``generate_house`` gives the house of ``seed``."""
    return f"house_{seed:06d}"


def generate_dataset(
    spec: DatasetSpec,
    out: str | PathLike[str],
    progress: Callable[[str], None] | None = None,
    executor: Any = None,
    *,
    force: bool = False,
    notice: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Generate houses and episodes for every task in ``spec`` under ``out``; returns the manifest.

    Each house is one shard (``shards/<scene>.json``), generated by ``executor``
    (:class:`lingonav.parallel.Executor`; in-process by default) and then merged in house
    order, so every backend and worker count gives the same bytes. Shards already present
    are reused: rerunning after a crash finishes the rest.

    Args:
        force: ``out`` holds a dataset of other settings: delete it and start clean
            (otherwise that is an :class:`~lingonav.errors.OutputError`).
        notice: called with a line for each thing worth telling (resumed, cleaned, removed).

    Raises:
        OptionError: a value of ``spec`` no dataset can be made with.
        OutputError: ``out`` is not a writable directory, holds another dataset, or
            another run is writing it.
    """
    from lingonav.outdir import check_output_dir, lock_dir

    spec.validate()
    root = check_output_dir(out)
    with lock_dir(root):
        return _generate_locked(spec, root, progress, executor, force, notice)


def _legacy_settings(root: Path) -> dict[str, Any] | None:
    """The settings of a dataset written before ``settings.json`` existed (from its manifest)."""
    mpath = root / "dataset.json"
    if mpath.exists():
        try:
            m = json.loads(mpath.read_text(encoding="utf-8"))
            return {"command": "dataset generate", "tasks": m["tasks"], "houses": m["houses"],
                    "episodes_per_house": m["episodes_per_house"], "seed": m["seed"], "rooms": m["rooms"],
                    "house_options": m.get("house_options", {})}
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError):
            return {"command": "unknown (unreadable dataset.json)"}
    if (root / "shards").is_dir() and any((root / "shards").glob("*.json")):
        return {"command": "unknown (shards without settings.json)"}
    return None


def _generate_locked(
    spec: DatasetSpec, root: Path, progress: Callable[[str], None] | None, executor: Any, force: bool,
    notice: Callable[[str], None] | None,
) -> dict[str, Any]:
    from lingonav.outdir import claim
    from lingonav.parallel import Executor, atomic_write_bytes
    from lingonav.tasks.episode import episode_from_dict

    owned = ["dataset.json", "shards", "scenes", *sorted({*spec.tasks, *_tasks_in(root)})]
    c = claim(root, "dataset", spec.settings(), force=force, owned=owned, legacy=_legacy_settings(root),
              tmp_dirs=("shards", "scenes", *spec.tasks))
    if notice is not None:
        if c.removed:
            notice(f"--force: removed the earlier dataset in {root} ({', '.join(c.removed)})")
        if c.cleaned:
            notice(f"removed {len(c.cleaned)} temporary file(s) left by an interrupted run")
    splits = split_scenes(spec.houses)
    city = spec.world == "city"
    job_type, run_job, what = (RegionJob, run_region_job, "regions") if city else (HouseJob, run_house_job, "houses")
    jobs = [job_type(spec, k, split, str(root)) for split, idxs in splits.items() for k in idxs]
    if notice is not None and c.resumed:
        ids = [region_id(spec, j.index) if city else house_id(house_seed(spec, j.index)) for j in jobs]
        have = sum((root / "shards" / f"{sid}.json").exists() for sid in ids)
        if have:
            notice(f"resuming: {have} of {len(jobs)} {what} were already generated in {root / 'shards'}")
    ex = executor or Executor("inprocess")
    scene_list = ex.map(run_job, jobs, on_done=(lambda _i, sid: progress(sid)) if progress else None)
    scene_ids: dict[str, list[str]] = {s: [] for s in SPLITS}
    per_split: dict[str, dict[str, list[Episode]]] = {t: {s: [] for s in SPLITS} for t in spec.tasks}
    for job, sid in zip(jobs, scene_list):
        scene_ids[job.split].append(sid)
        shard_path = root / "shards" / f"{sid}.json"
        try:
            shard = json.loads(shard_path.read_text(encoding="utf-8"))
            parts = {task: shard["episodes"][task].items() for task in spec.tasks}
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, AttributeError) as e:
            raise FormatError(f"unreadable shard ({type(e).__name__}: {e})", path=shard_path,
                              hint="delete it and rerun, or rerun with --force") from None
        for task in spec.tasks:
            for split, dicts in parts[task]:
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
    if city:
        manifest: dict[str, Any] = {
            "format": "lingonav.dataset",
            "version": 1,
            "seed": spec.seed,
            "tasks": list(spec.tasks),
            "world": "city",
            "regions": spec.houses,
            "episodes_per_region": spec.episodes,
            "city_options": spec.city_settings(),
            "scenes": {s: scene_ids[s] for s in SPLITS},
            "episodes": counts,
            "instructions": language,
        }
    else:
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
        sampling = {t: get_task(t).sampling() for t in spec.tasks if get_task(t).sampling is not None}  # type: ignore[misc]
        if sampling:
            manifest["sampling"] = sampling  # how a task's sampler builds episodes (NAV-NF: the rewriter, the verifier)
    atomic_write_bytes(root / "dataset.json", (json.dumps(manifest, indent=2) + "\n").encode())
    return manifest


def _tasks_in(root: Path) -> list[str]:
    """Task folders of an earlier dataset in ``root`` (what ``--force`` removes beside the new ones)."""
    from lingonav.tasks.registry import task_names

    return [t for t in task_names() if (root / t).is_dir() and any((root / t).glob("*.jsonl*"))]


class Dataset:
    """A generated dataset directory: manifest, scenes (loaded on demand, cached) and episodes.

    The scenes of a house dataset are :class:`~lingonav.world.scene.Scene` s; those of a city
    dataset (``world == "city"``) are :class:`~lingonav.world.city.CityRegion` s (what the
    street task batch plays on; ``region.scene`` is the region's Scene).
    """

    def __init__(self, root: str | PathLike[str]) -> None:
        self.root = Path(root)
        mpath = self.root / "dataset.json"
        if not self.root.is_dir():
            raise FormatError("not a dataset directory" if self.root.exists() else "no such dataset directory",
                              path=self.root, hint="create one with `lingonav dataset generate --out DIR`")
        if not mpath.exists() and (self.root / "navnf.json").exists():
            from lingonav.datasets.navnf import manifest_from_navnf_dir

            self.manifest: dict[str, Any] = manifest_from_navnf_dir(self.root)  # a NAV-NF directory of before dataset.json
            self._scenes: dict[str, Any] = {}
            return
        try:
            self.manifest = json.loads(mpath.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FormatError(
                "no dataset.json here", path=mpath, hint="create one with `lingonav dataset generate --out DIR`"
            ) from None
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise FormatError(f"not valid JSON ({e})", path=mpath) from None
        from lingonav.datasets.validate import check_manifest

        check_manifest(self.manifest, mpath)  # tasks, splits without shared houses, counts
        self._scenes = {}

    @property
    def tasks(self) -> list[str]:
        return list(self.manifest["tasks"])

    @property
    def world(self) -> str:
        """``"house"`` or ``"city"`` (manifests written before city datasets are house datasets)."""
        return str(self.manifest.get("world", "house"))

    @property
    def splits(self) -> tuple[str, ...]:
        """The splits the manifest lists (in :data:`SPLITS` order): all four for a generated dataset;
        a NAV-NF directory of :func:`~lingonav.datasets.navnf.write_navnf_dataset` has no test split."""
        return tuple(s for s in SPLITS if s in self.manifest["scenes"])

    def episodes(self, task: str, split: str) -> list[Episode]:
        """The episodes of ``task`` in ``split`` (checked: each in one of the split's scenes, the manifest's count)."""
        if task not in self.tasks:
            raise OptionError("--task", f"dataset {self.root} has tasks {self.tasks}, not {task!r}")
        if split not in SPLITS:
            raise OptionError("--split", f"unknown split {split!r}; choose from {', '.join(SPLITS)}")
        if split not in self.splits:
            raise OptionError("--split", f"dataset {self.root} has no {split} split; it has {', '.join(self.splits)}")
        from lingonav.datasets.validate import check_split_membership

        path = self.root / task / f"{split}.jsonl.gz"
        eps = read_episodes(path)
        check_split_membership(eps, self.manifest, split, path=path, task=task)
        return eps

    def scene(self, scene_id: str) -> Any:
        """Scene ``scene_id`` (a Scene, or a CityRegion in a city dataset), loaded once and cached."""
        known = {s for ids in self.manifest["scenes"].values() for s in ids}
        if scene_id not in known:
            raise FormatError(f"scene {scene_id!r} is not in this dataset", path=self.root / "dataset.json", field="scenes")
        if scene_id not in self._scenes:
            path = self.root / "scenes" / f"{scene_id}.json"
            if self.world == "city":
                from lingonav.world.city_io import load_region

                scene: Any = load_region(path)
            else:
                from lingonav.world.io import load_scene

                scene = load_scene(path)
            if scene.id != scene_id:
                raise FormatError(f"holds scene {scene.id!r}, the dataset lists it as {scene_id!r}", path=path, field="id",
                                  hint="regenerate the dataset (--force)")
            self._scenes[scene_id] = scene
        return self._scenes[scene_id]

    def scenes_for(self, episodes: Sequence[Episode]) -> dict[str, Any]:
        """The scenes of ``episodes`` by id (see :meth:`scene`)."""
        return {sid: self.scene(sid) for sid in sorted({e.scene_id for e in episodes})}
