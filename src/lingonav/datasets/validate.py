"""One validation layer for lingonav's own formats: episodes, dataset manifests, run directories.

Scenes are checked where they are read (:func:`lingonav.world.io.load_scene` and
:func:`lingonav.world.io.check_scene`); this module adds what needs the other formats:

* :func:`check_episode` - one episode record on its own: ids are non-empty strings, every
  number is finite (distances and lengths not negative), positions lie within
  :data:`~lingonav.world.io.MAX_COORDINATE`, graph episodes have a non-empty ``path`` of
  viewpoint ids. Called by :func:`lingonav.datasets.episodes.read_episodes` for every record.
* :func:`check_unique_ids` - no ``episode_id`` twice in a file.
* :func:`check_episodes_in_scenes` - an episode against its scene: the scene exists; a grid
  episode starts on a cell the task's agent can stand on and its goal lies in the scene;
  room ids, target room types and target objects exist; a graph episode's start node and
  every viewpoint it names are in the scene's graph and its ``path`` follows graph edges.
  A scene may be a :class:`~lingonav.world.city.CityRegion` (street episodes), checked
  through its Scene, and a street episode's ``city`` must be the region's.
* :func:`check_manifest` - a ``dataset.json``: tasks are registered task names of the
  manifest's world (``"house"``, or ``"city"`` for street datasets), scene lists per split
  hold unique ids and no house or region is in two of train / val_unseen / test (no
  train/test leakage), counts are non-negative integers. NAV-NF directories carry the same
  manifest (:func:`lingonav.datasets.navnf.dataset_manifest`), splits they lack left out.
* :func:`check_dataset` and :func:`check_run_dir` - a whole dataset or run directory (what
  ``lingonav data check DIR`` prints).

Every problem is a :class:`~lingonav.errors.FormatError` naming the file, the record and the field.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import FormatError
from lingonav.tasks.episode import Episode
from lingonav.world.scene import Scene

#: Fields an episode record must have whenever its task's episode declares them: a default
#: would silently change the problem (a goal at (0, 0), an empty path, a feasible NAV-NF pair).
REQUIRED_FIELDS = ("episode_id", "scene_id", "start_position", "goal_position", "start_node", "path",
                   "target_room_type", "target_rooms", "target_object", "goal_nodes", "feasible")
#: Fields holding viewpoint ids of the episode's scene graph (checked to exist).
NODE_LIST_FIELDS = ("path", "goal_nodes", "reach_path", "explore_path", "room_nodes")
#: Fields holding room ids of the episode's scene (``-1`` allowed where it means "none").
ROOM_FIELDS = ("start_room", "target_room")
ROOM_LIST_FIELDS = ("target_rooms",)
#: Fields holding object ids of the episode's scene (``-1`` = none).
OBJECT_FIELDS = ("target_object", "landmark_object")
OBJECT_LIST_FIELDS: tuple[str, ...] = ()
#: Fields holding indices into the scene's object list (NAV-NF's ``room_objects``, the columns of
#: the visibility annotation coverage is measured on; ids and indices differ on real scans).
OBJECT_INDEX_LIST_FIELDS = ("room_objects",)


def _where(path: str | PathLike[str] | None) -> str | None:
    return None if path is None else str(path)


def check_episode_record(d: Any, *, path: str | PathLike[str] | None = None, record: int | str | None = None) -> dict[str, Any]:
    """Types of a raw episode record (JSON) before it is built: ``task`` a registered task name,
    and every field of that task's episode of the JSON type its default has (numbers are
    numbers, not strings or booleans; coordinates are lists of numbers; lists are lists)."""
    from lingonav.tasks.registry import episode_types

    src = _where(path)
    if not isinstance(d, dict):
        raise FormatError(f"expected a JSON object, got {type(d).__name__}", path=src, record=record)
    types = episode_types()
    task = d.get("task")
    if not isinstance(task, str) or task not in types:
        raise FormatError(f"unknown task {task!r}; expected one of {sorted(types)}", path=src, record=record, field="task")
    for f in dataclasses.fields(types[task]):
        if f.name not in d:
            if f.name in REQUIRED_FIELDS:
                raise FormatError("missing field (it has no safe default)", path=src, record=record, field=f.name)
            continue
        v = d[f.name]
        default = f.default if f.default is not dataclasses.MISSING else None
        number = isinstance(v, (int, float)) and not isinstance(v, bool)
        if isinstance(default, bool):
            ok, want = isinstance(v, bool), "true or false"
        elif isinstance(default, tuple):
            ok = isinstance(v, list) and len(v) == len(default) and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
            want = f"a list of {len(default)} numbers"
        elif isinstance(default, float):
            ok, want = number, "a number"
        elif isinstance(default, int):
            ok, want = number and float(v).is_integer() and abs(v) < 2**62, "an integer"
        elif isinstance(default, str) or f.name in ("episode_id", "scene_id"):
            ok, want = isinstance(v, str), "a string"
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            ok, want = isinstance(v, list), "a list"
        else:
            ok, want = True, ""
        if not ok:
            raise FormatError(f"expected {want}, got {json.dumps(v)[:60] if _jsonable(v) else type(v).__name__}",
                              path=src, record=record, field=f.name)
    return d


def _jsonable(v: Any) -> bool:
    try:
        json.dumps(v)
    except (TypeError, ValueError):
        return False
    return True


def check_episode(ep: Episode, *, path: str | PathLike[str] | None = None, record: int | str | None = None) -> Episode:
    """Checks of one episode that need nothing else (see the module docstring); returns it."""
    from lingonav.world.io import MAX_COORDINATE

    src = _where(path)
    rec = record if record is not None else getattr(ep, "episode_id", None)
    for name in ("episode_id", "scene_id", "split"):
        v = getattr(ep, name, "")
        if not isinstance(v, str) or not v.strip():
            raise FormatError(f"expected a non-empty string, got {v!r}", path=src, record=rec, field=name)
    for f in dataclasses.fields(ep):
        v = getattr(ep, f.name)
        if isinstance(v, bool):
            continue
        if isinstance(v, float):
            if not math.isfinite(v):
                raise FormatError(f"expected a finite number, got {v!r}", path=src, record=rec, field=f.name)
            if ("distance" in f.name or "length" in f.name) and v < 0:
                raise FormatError(f"a distance cannot be negative, got {v!r}", path=src, record=rec, field=f.name)
            if f.name.endswith("coverage") and not 0.0 <= v <= 1.0:
                raise FormatError(f"a fraction must be within 0..1, got {v!r}", path=src, record=rec, field=f.name)
        elif isinstance(v, tuple) and all(isinstance(x, (int, float)) for x in v):
            if not all(math.isfinite(x) and abs(x) <= MAX_COORDINATE for x in v):
                raise FormatError(f"expected finite coordinates within +-{MAX_COORDINATE:g} m, got {list(v)}",
                                  path=src, record=rec, field=f.name)
        elif isinstance(v, list):
            if f.name in NODE_LIST_FIELDS:
                bad = [x for x in v if not isinstance(x, str) or not x]
                if bad:
                    raise FormatError(f"expected viewpoint ids (strings), got {bad[0]!r}", path=src, record=rec, field=f.name)
            elif f.name in ROOM_LIST_FIELDS + OBJECT_LIST_FIELDS + OBJECT_INDEX_LIST_FIELDS:
                bad = [x for x in v if isinstance(x, bool) or not isinstance(x, int)]
                if bad:
                    raise FormatError(f"expected integer ids, got {bad[0]!r}", path=src, record=rec, field=f.name)
    if hasattr(ep, "start_node"):
        start = ep.start_node  # type: ignore[attr-defined]
        if not isinstance(start, str) or not start:
            raise FormatError("expected the id of the start viewpoint", path=src, record=rec, field="start_node")
        p = getattr(ep, "path", None)
        if isinstance(p, list) and not p:
            raise FormatError("the reference path is empty (it needs at least the start viewpoint)", path=src, record=rec,
                              field="path")
    return ep


def check_unique_ids(episodes: Iterable[Episode], *, path: str | PathLike[str] | None = None) -> None:
    """:class:`FormatError` at the second record of an ``episode_id`` seen before."""
    first: dict[str, int] = {}
    for k, e in enumerate(episodes):
        if e.episode_id in first:
            raise FormatError(f"duplicate episode_id {e.episode_id!r} (first at record {first[e.episode_id]})",
                              path=_where(path), record=k, field="episode_id")
        first[e.episode_id] = k


def _agent_radius(task: str) -> float:
    from lingonav.tasks.registry import tasks

    spec = tasks().get(task)
    if spec is None:
        return 0.0
    try:
        return float(getattr(spec.config_type(), "agent_radius", 0.0))
    except Exception:  # noqa: BLE001 - a config that needs arguments: no radius to check with
        return 0.0


class _GraphIndex:
    """Node ids and neighbour sets of a scene graph, built once per check."""

    def __init__(self, scene: Scene) -> None:
        g = scene.navgraph
        assert g is not None
        self.index = {n: i for i, n in enumerate(g.node_ids)}
        adj = g.adjacency.tocsr()
        self.indptr, self.indices = adj.indptr, adj.indices

    def adjacent(self, a: str, b: str) -> bool:
        i, j = self.index[a], self.index[b]
        return i == j or bool(np.any(self.indices[self.indptr[i] : self.indptr[i + 1]] == j)) or bool(
            np.any(self.indices[self.indptr[j] : self.indptr[j + 1]] == i)
        )


def check_episodes_in_scenes(
    episodes: Sequence[Episode], scenes: Mapping[str, Any], *, path: str | PathLike[str] | None = None,
) -> None:
    """Checks of each episode against its scene (see the module docstring).

    Raises:
        FormatError: the first episode that does not fit its scene (file, record, field).
    """
    from lingonav.world.city import CityRegion
    from lingonav.world.geodesic import traversable_mask
    from lingonav.world.vocab import ROOM_TYPES

    src = _where(path)
    graphs: dict[str, _GraphIndex] = {}
    for k, ep in enumerate(episodes):
        scene = scenes.get(ep.scene_id)
        if scene is None:
            raise FormatError(f"unknown scene {ep.scene_id!r}", path=src, record=k, field="scene_id")
        if isinstance(scene, CityRegion):
            city = getattr(ep, "city", "")
            if city and city != scene.city:
                raise FormatError(f"episode says city {city!r}, its region {scene.id} is in {scene.city!r}", path=src,
                                  record=k, field="city")  # fmt: skip
            scene = scene.scene
        rooms = {r.id: r for r in scene.rooms}
        objects = {o.id for o in scene.objects}
        if hasattr(ep, "start_position") and scene.shape[0] > 0:
            x, y = ep.start_position  # type: ignore[attr-defined]
            radius = _agent_radius(ep.task)
            mask = traversable_mask(scene, radius)
            r, c = scene.world_to_cell(x, y)
            r, c = int(r), int(c)
            inside = 0 <= r < mask.shape[0] and 0 <= c < mask.shape[1]
            if not inside or not mask[r, c]:
                where = "outside the scene" if not inside else "not free space for the agent"
                raise FormatError(f"start ({x:g}, {y:g}) is {where} (agent radius {radius:g} m)", path=src, record=k,
                                  field="start_position", hint="a PointNav / RoomNav start must be traversable")
        if hasattr(ep, "goal_position") and scene.shape[0] > 0:
            gx, gy = ep.goal_position  # type: ignore[attr-defined]
            x0, y0, x1, y1 = scene.extent
            if not (x0 <= gx <= x1 and y0 <= gy <= y1):
                raise FormatError(f"goal ({gx:g}, {gy:g}) is outside the scene ({x0:g}..{x1:g}, {y0:g}..{y1:g})",
                                  path=src, record=k, field="goal_position")
        if rooms:
            for name in ROOM_FIELDS:
                rid = getattr(ep, name, -1)
                if isinstance(rid, int) and rid != -1 and rid not in rooms:
                    raise FormatError(f"room {rid} does not exist in {scene.id}", path=src, record=k, field=name)
            for name in ROOM_LIST_FIELDS:
                for rid in getattr(ep, name, ()):
                    if rid not in rooms:
                        raise FormatError(f"room {rid} does not exist in {scene.id}", path=src, record=k, field=name)
            rtype = getattr(ep, "target_room_type", "")
            if hasattr(ep, "target_rooms") and not rtype:  # the room type is the goal (RoomNav-like episodes)
                raise FormatError("no target room type", path=src, record=k, field="target_room_type")
            if rtype:
                if scene.kind == "house" and rtype not in ROOM_TYPES:
                    raise FormatError(f"unknown room type {rtype!r}", path=src, record=k, field="target_room_type")
                if not any(r.type == rtype for r in rooms.values()):
                    raise FormatError(f"{scene.id} has no room of type {rtype!r}", path=src, record=k, field="target_room_type")
        if objects or scene.kind == "house":
            for name in OBJECT_FIELDS:
                oid = getattr(ep, name, -1)
                if isinstance(oid, int) and oid >= 0 and oid not in objects and not _absent_on_purpose(ep, name):
                    raise FormatError(f"object {oid} does not exist in {scene.id}", path=src, record=k, field=name)
            for name in OBJECT_LIST_FIELDS:
                for oid in getattr(ep, name, ()):
                    if oid not in objects:
                        raise FormatError(f"object {oid} does not exist in {scene.id}", path=src, record=k, field=name)
            for name in OBJECT_INDEX_LIST_FIELDS:
                for t, idx in enumerate(getattr(ep, name, ())):
                    if not 0 <= idx < len(scene.objects):
                        raise FormatError(f"object index {idx} is outside the {len(scene.objects)} objects of {scene.id}",
                                          path=src, record=k, field=f"{name}[{t}]")
        if hasattr(ep, "start_node"):
            if scene.navgraph is None:
                raise FormatError(f"{scene.id} has no navigation graph for a graph episode", path=src, record=k, field="scene_id")
            gi = graphs.get(scene.id) or graphs.setdefault(scene.id, _GraphIndex(scene))
            start = ep.start_node  # type: ignore[attr-defined]
            if start not in gi.index:
                raise FormatError(f"start viewpoint {start!r} is not in the graph of {scene.id}", path=src, record=k,
                                  field="start_node")
            for name in NODE_LIST_FIELDS:
                for t, vp in enumerate(getattr(ep, name, ()) or ()):
                    if vp not in gi.index:
                        raise FormatError(f"viewpoint {vp!r} is not in the graph of {scene.id}", path=src, record=k,
                                          field=f"{name}[{t}]")
            p = list(getattr(ep, "path", ()) or ())
            for t in range(1, len(p)):
                if not gi.adjacent(p[t - 1], p[t]):
                    raise FormatError(f"the path is not connected in the graph: no edge {p[t - 1]!r} -> {p[t]!r}",
                                      path=src, record=k, field=f"path[{t}]")


def _absent_on_purpose(ep: Episode, name: str) -> bool:
    """An infeasible NAV-NF episode names an object that is not there on purpose."""
    return name == "target_object" and getattr(ep, "feasible", True) is False


# --- dataset manifests ---------------------------------------------------------------------
def _int(v: Any, *, lo: int = 0) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= lo


def check_manifest(m: Any, path: str | PathLike[str] | None = None) -> dict[str, Any]:
    """Checks of a dataset manifest (``dataset.json``; see the module docstring); returns it."""
    from lingonav.datasets.generate import SPLITS
    from lingonav.tasks.registry import task_names

    src = _where(path)
    if not isinstance(m, dict):
        raise FormatError("expected a JSON object", path=src)
    if m.get("format") != "lingonav.dataset":
        raise FormatError("not a lingonav dataset manifest (expected \"format\": \"lingonav.dataset\")", path=src, field="format")
    if m.get("version", 1) != 1:
        raise FormatError(f"unknown version {m.get('version')!r}; this lingonav reads version 1", path=src, field="version")
    tasks = m.get("tasks")
    if not isinstance(tasks, list) or not tasks or not all(isinstance(t, str) for t in tasks):
        raise FormatError(f"expected a non-empty list of task names, got {json.dumps(tasks)[:60]}", path=src, field="tasks")
    known = task_names()
    for t in tasks:
        if t not in known:
            raise FormatError(f"unknown task {t!r}; registered tasks: {', '.join(known)}", path=src, field="tasks")
    if len(set(tasks)) != len(tasks):
        raise FormatError("a task is listed twice", path=src, field="tasks")
    world = m.get("world", "house")
    if world not in ("house", "city"):
        raise FormatError(f"unknown world {world!r}; expected 'house' or 'city'", path=src, field="world")
    from lingonav.tasks.registry import get_task

    for t in tasks:
        if get_task(t).world != world:
            raise FormatError(f"task {t!r} plays on {get_task(t).world} scenes, this is a {world} dataset", path=src,
                              field="tasks", hint="a dataset holds scenes of one world; regenerate it (--force)")  # fmt: skip
    if world == "city" and not isinstance(m.get("city_options", {}), dict):
        raise FormatError("expected an object (city, region_size, instructions)", path=src, field="city_options")
    for key in ("seed", "houses", "episodes_per_house", "regions", "episodes_per_region"):
        if key in m and not _int(m[key]):
            raise FormatError(f"expected a non-negative integer, got {m[key]!r}", path=src, field=key)
    scenes = m.get("scenes")
    if not isinstance(scenes, dict):
        raise FormatError("expected an object of scene ids per split", path=src, field="scenes")
    owner: dict[str, str] = {}
    for split, ids in scenes.items():
        if split not in SPLITS:
            raise FormatError(f"unknown split {split!r}; expected {', '.join(SPLITS)}", path=src, field="scenes")
        if not isinstance(ids, list) or not all(isinstance(i, str) and i for i in ids):
            raise FormatError("expected a list of scene ids", path=src, field=f"scenes.{split}")
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise FormatError(f"scene {dup!r} is listed twice", path=src, field=f"scenes.{split}")
        if split == "val_seen":
            continue  # val_seen uses the training houses by design
        for i in ids:
            if i in owner:
                raise FormatError(f"scene {i!r} is in both {owner[i]} and {split} (train/test leakage)",
                                  path=src, field=f"scenes.{split}")
            owner[i] = split
    counts = m.get("episodes", {})
    if not isinstance(counts, dict):
        raise FormatError("expected an object of episode counts per task and split", path=src, field="episodes")
    for task, per in counts.items():
        if task not in tasks:
            raise FormatError(f"counts for task {task!r}, which is not in 'tasks'", path=src, field=f"episodes.{task}")
        if not isinstance(per, dict) or not all(s in SPLITS and _int(n) for s, n in per.items()):
            raise FormatError("expected non-negative counts per split", path=src, field=f"episodes.{task}")
    return m


def check_split_membership(
    episodes: Sequence[Episode], manifest: Mapping[str, Any], split: str, *, path: str | PathLike[str] | None = None,
    task: str | None = None,
) -> None:
    """Every episode of ``split`` is in one of that split's scenes, says its split, and the count matches the manifest."""
    src = _where(path)
    allowed = set(manifest.get("scenes", {}).get(split, ()))
    for k, e in enumerate(episodes):
        if e.scene_id not in allowed:
            raise FormatError(f"scene {e.scene_id!r} is not a {split} scene of this dataset (mixed splits: train/test "
                              "leakage)", path=src, record=k, field="scene_id", hint="regenerate the dataset (--force)")
        if e.split != split:
            raise FormatError(f"episode says split {e.split!r} in the {split} file", path=src, record=k, field="split")
        if task is not None and e.task != task:
            raise FormatError(f"a {e.task!r} episode in the {task} file", path=src, record=k, field="task")
    want = manifest.get("episodes", {}).get(task, {}).get(split) if task is not None else None
    if isinstance(want, int) and want != len(episodes):
        raise FormatError(f"holds {len(episodes)} episodes, the manifest says {want} (an interrupted or mixed write?)",
                          path=src, hint="regenerate the dataset (--force)")


def check_dataset(root: str | PathLike[str], *, scenes: bool = True) -> dict[str, Any]:
    """Check a whole dataset directory: manifest, every episode file, (with ``scenes``) every scene and
    every episode against its scene. Returns a summary for ``lingonav data check``."""
    from lingonav.datasets.generate import Dataset

    ds = Dataset(root)
    m = ds.manifest
    summary: dict[str, Any] = {"tasks": ", ".join(ds.tasks)}
    all_ids: dict[str, str] = {}
    n_eps = 0
    for task in ds.tasks:
        for split in ds.splits:  # a NAV-NF directory of write_navnf_dataset has no test split
            f = ds.root / task / f"{split}.jsonl.gz"
            eps = ds.episodes(task, split)
            for k, e in enumerate(eps):
                key = f"{task}/{e.episode_id}"
                if key in all_ids:
                    raise FormatError(f"episode_id {e.episode_id!r} is also in {all_ids[key]}", path=f, record=k, field="episode_id")
                all_ids[key] = split
            if scenes and eps:
                check_episodes_in_scenes(eps, ds.scenes_for(eps), path=f)
            n_eps += len(eps)
            summary[f"{task} {split}"] = len(eps)
    summary["episodes"] = n_eps
    scene_ids = sorted({s for ids in m["scenes"].values() for s in ids})
    if scenes:
        for sid in scene_ids:
            ds.scene(sid)  # load_scene checks it
    summary["scenes"] = len(scene_ids)
    summary["scenes checked"] = len(scene_ids) if scenes else 0
    return summary


# --- run directories -------------------------------------------------------------------------
def check_run_dir(root: str | PathLike[str], *, counts: bool = True) -> dict[str, Any]:
    """Check a run directory of ``lingonav evaluate``: ``metrics.json``, ``settings.json``,
    ``trajectories.jsonl`` (records with unique episode ids and, with ``counts``, as many as
    the summary counts).

    A cut-off last line is reported in the summary (``notes``), not repaired."""
    from lingonav.outdir import read_log, read_settings

    d = Path(root)
    mpath, tpath = d / "metrics.json", d / "trajectories.jsonl"
    if not d.is_dir():
        raise FormatError("not a directory (expected the --out folder of `lingonav evaluate`)", path=d)
    if not mpath.exists():
        raise FormatError("missing", path=mpath, hint="a run directory is written by `lingonav evaluate --out DIR`")
    try:
        metrics = json.loads(mpath.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise FormatError(f"not valid JSON ({e})", path=mpath) from None
    if not isinstance(metrics, dict) or not isinstance(metrics.get("meta"), dict) or not isinstance(metrics.get("summary"), dict):
        raise FormatError("expected an object with 'meta' and 'summary' objects", path=mpath)
    meta = metrics["meta"]
    if not isinstance(metrics.get("by_difficulty", {}), dict) or not all(
            isinstance(v, dict) and all(isinstance(x, dict) for x in v.values()) for v in metrics.get("by_difficulty", {}).values()):
        raise FormatError("expected an object of summaries per difficulty", path=mpath, field="by_difficulty")
    for key in ("task", "agent", "split"):
        if not isinstance(meta.get(key), str):
            raise FormatError("missing or not a string", path=mpath, field=f"meta.{key}")
    ns = set()
    for name, s in metrics["summary"].items():
        if not isinstance(s, dict) or not all(isinstance(s.get(k), (int, float)) for k in ("mean", "lo", "hi", "n")):
            raise FormatError("expected {mean, lo, hi, n} numbers", path=mpath, field=f"summary.{name}")
        ns.add(int(s["n"]))
    settings = read_settings(d)
    if settings is not None:
        got = settings["settings"]
        for key in ("task", "agent", "split"):
            if key in got and got[key] != meta[key]:
                raise FormatError(f"settings.json says {key} {got[key]!r}, metrics.json says {meta[key]!r} (mixed runs)",
                                  path=mpath, field=f"meta.{key}")
    if not tpath.exists():
        raise FormatError("missing", path=tpath, hint="rerun `lingonav evaluate` with this --out to write it")
    notes: list[str] = []
    records = read_log(tpath, repair=False, notes=notes)
    seen: dict[str, int] = {}
    for k, r in enumerate(records):
        for field in ("episode_id", "scene_id", "metrics", "trajectory"):
            if field not in r:
                raise FormatError("missing field", path=tpath, record=k, field=field)
        if not isinstance(r["metrics"], dict):
            raise FormatError("expected an object of metrics", path=tpath, record=k, field="metrics")
        if not isinstance(r["scene_id"], str) or not isinstance(r["trajectory"], list):
            raise FormatError("expected a string scene_id and a list trajectory", path=tpath, record=k,
                              field="scene_id" if not isinstance(r["scene_id"], str) else "trajectory")
        if r["episode_id"] in seen:
            raise FormatError(f"episode {r['episode_id']!r} is logged twice (first at record {seen[r['episode_id']]}; "
                              "two runs wrote this directory?)", path=tpath, record=k, field="episode_id")
        seen[r["episode_id"]] = k
    if counts and ns and ns != {len(records)}:
        why = f" ({notes[0]})" if notes else ""
        raise FormatError(f"the summary counts n={sorted(ns)} episodes, the log holds {len(records)}{why}", path=mpath,
                          field="summary", hint="rerun `lingonav evaluate` with this --out to repair the log and rewrite the metrics")
    out: dict[str, Any] = {"task": meta["task"], "agent": meta["agent"], "split": meta["split"], "episodes": len(records),
                           "settings.json": "yes" if settings is not None else "no (written before settings files)"}
    if notes:
        out["notes"] = "; ".join(notes)
    return out
