"""REVERIE (Qi et al., CVPR 2020): remote object-goal episodes, object boxes, and the evaluation.

Episode files (``REVERIE_<split>.json``) are a JSON array of R2R paths with a target object::

    {"distance": 11.65, "ix": 208, "scan": "qoiz87JEwZ2", "heading": 4.59, "path_id": 1357,
     "objId": 66, "id": "1357_66", "instructions": ["Go to the entryway and clean ...", ...],
     "path": ["<viewpoint>", ...], "instructions_l": ["<the R2R instructions>", ...]}

Instruction ``k`` of record ``id`` has ``instr_id`` ``"<id>_<k>"`` (``"1357_66_0"``). Later
releases and the preprocessed files of the HAMT / DUET codebases carry more fields
(``instr_encodings``, ``end_vps``, ...): every field that is not listed above is kept in
``extra``, and a record may give one ``instruction`` string (with its ``instr_id``) instead of
the ``instructions`` list.

Object boxes (``BBoxes/<scan>_<viewpoint>.json``, one file per viewpoint) list the objects
within 3 m of that viewpoint::

    {"<viewpoint>": {"<objId>": {"name": "toilet", "visible_pos": [6, 7, 8],
                                 "bbox2d": [[x, y, w, h], ...]}}}

``visible_pos`` are indices (0-35) of the discretised views (see
:mod:`lingonav.datasets.formats.views`) that contain the object and ``bbox2d`` its box in each
of them, in pixels of the 640 x 480 view. Results files are R2R results plus ``predObjId``,
with the official ``instr_id`` ``"<path_id>_<objId>_<k>"`` (the short ``"<path_id>_<k>"`` is
read where the path has one target object; see :func:`resolve_reverie_instr_ids`).

REVERIE's success rule: the final viewpoint is one whose box file lists the target object
(it is visible within 3 m). See :func:`evaluate_reverie` for SR, OSR, SPL, RGS and RGSPL, and
:mod:`lingonav.evaluation.reverie_eval` (``lingonav eval reverie``) for the full evaluation.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.datasets.formats.records import Skipped, parse_records
from lingonav.datasets.formats.r2r import LINGONAV_KEY, R2RResult, _read_json, _write_json, parse_r2r_results, result_record_id
from lingonav.datasets.formats.views import NUM_VIEWS
from lingonav.errors import FormatError
from lingonav.tasks.episode import ObjectNavEpisode
from lingonav.world.navgraph import NavGraph

#: REVERIE's radius: an object counts as seen from viewpoints within this distance (metres).
REVERIE_VISIBLE_DISTANCE = 3.0


@dataclass
class ReverieEpisode:
    """One REVERIE task: an R2R path to a viewpoint that sees object ``obj_id``.

    Attributes:
        id: the task id, ``"<path_id>_<objId>"`` in the official files.
        path_id: the R2R path id it comes from.
        obj_id: the target object's id in its building (the house segmentation's object index).
        scan, path, heading, distance, instructions: as in R2R.
        extra: every other field of the record (``ix``, ``instructions_l``, v2 fields).
    """

    id: str
    path_id: int
    obj_id: int
    scan: str
    path: list[str]
    heading: float = 0.0
    distance: float = 0.0
    instructions: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def instr_ids(self) -> list[str]:
        """``"<id>_<k>"`` for every instruction, as the official evaluation indexes them.

        A one-instruction record that carries its own ``instr_id`` (the per-instruction
        files of the HAMT / DUET codebases) keeps it.
        """
        own = self.extra.get("instr_id")
        if len(self.instructions) == 1 and isinstance(own, str):
            return [own]
        return [f"{self.id}_{k}" for k in range(len(self.instructions))]

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "distance": self.distance, "scan": self.scan, "heading": self.heading, "path_id": self.path_id,
            "objId": self.obj_id, "id": self.id, "instructions": list(self.instructions), "path": list(self.path),
        }
        d.update(self.extra)
        return d


@dataclass
class ReverieResult(R2RResult):
    """An R2R trajectory plus the predicted object (``predObjId``; ``None`` when absent)."""

    pred_obj_id: int | None = None

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        if self.pred_obj_id is not None:
            d["predObjId"] = self.pred_obj_id
        return d


@dataclass
class ObjectBox:
    """One object seen from one viewpoint: its name, the views containing it and its boxes."""

    name: str
    visible_pos: list[int]
    bbox2d: list[list[float]]
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "visible_pos": list(self.visible_pos), "bbox2d": [list(b) for b in self.bbox2d]}
        d.update(self.extra)
        return d


# --- validation helpers -------------------------------------------------------------------
def _finite(value: Any, *, source: str, record: int | str, fld: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise FormatError(f"expected a finite number, got {value!r}", path=source, record=record, field=fld)
    return float(value)


def _int_id(value: Any, *, source: str, record: int | str, fld: str) -> int:
    # objId is an int in the episode files and a decimal string as a box-file key.
    if isinstance(value, bool):
        raise FormatError(f"expected an integer id, got {value!r}", path=source, record=record, field=fld)
    if isinstance(value, int):
        return value
    if isinstance(value, str) and value.lstrip("-").isdigit():
        return int(value)
    raise FormatError(f"expected an integer id, got {value!r}", path=source, record=record, field=fld)


# --- episodes ------------------------------------------------------------------------------
_KNOWN = {"distance", "scan", "heading", "path_id", "objId", "id", "instructions", "path"}


def parse_reverie_episodes(
    data: Any, *, source: str = "<memory>", skip_bad: bool = False, skipped: Skipped | None = None
) -> list[ReverieEpisode]:
    """Validate parsed REVERIE episode JSON (v1 fields, v2 extras) and return the episodes.

    Required per record: ``scan`` (str), ``path`` (non-empty list of str), ``objId`` (int or
    decimal string), and ``instructions`` (list of str) or ``instruction`` (str). ``path_id``
    defaults to the part of ``id`` before ``_``; ``id`` defaults to ``"<path_id>_<objId>"``.
    A repeated ``id`` with the same instructions is an error (the ``instr_id`` s would collide).
    """
    if not isinstance(data, list):
        raise FormatError("expected a JSON array of REVERIE episodes", path=source)
    seen: dict[tuple[str, tuple[str, ...]], int] = {}

    def one(k: int, item: Any) -> ReverieEpisode:
        if not isinstance(item, dict):
            raise FormatError("expected an object", path=source, record=k)
        for key in ("scan", "path", "objId"):
            if key not in item:
                raise FormatError("missing field", path=source, record=k, field=key)
        scan = item["scan"]
        if not isinstance(scan, str) or not scan:
            raise FormatError("expected a non-empty string", path=source, record=k, field="scan")
        path = item["path"]
        if not isinstance(path, list) or not path or not all(isinstance(v, str) for v in path):
            raise FormatError("expected a non-empty list of viewpoint ids", path=source, record=k, field="path")
        obj_id = _int_id(item["objId"], source=source, record=k, fld="objId")
        extra = {key: v for key, v in item.items() if key not in _KNOWN}
        if "instructions" in item:
            instructions = item["instructions"]
            if not isinstance(instructions, list) or not all(isinstance(t, str) for t in instructions):
                raise FormatError("expected a list of strings", path=source, record=k, field="instructions")
        elif "instruction" in item:
            if not isinstance(item["instruction"], str):
                raise FormatError("expected a string", path=source, record=k, field="instruction")
            instructions = [item["instruction"]]
            extra.pop("instruction")
        else:
            raise FormatError("missing field (neither 'instructions' nor 'instruction')", path=source, record=k, field="instructions")
        rid = item.get("id")
        if rid is not None and not isinstance(rid, str):
            raise FormatError(f"expected a string, got {rid!r}", path=source, record=k, field="id")
        if "path_id" in item:
            pid = item["path_id"]
            if isinstance(pid, bool) or not isinstance(pid, int):
                raise FormatError(f"expected an integer, got {pid!r}", path=source, record=k, field="path_id")
        elif rid is not None and rid.split("_")[0].lstrip("-").isdigit():
            pid = int(rid.split("_")[0])
        else:
            raise FormatError("missing field (and no '<path_id>_...' id to take it from)", path=source, record=k, field="path_id")
        rid = rid if rid is not None else f"{pid}_{obj_id}"
        heading = _finite(item.get("heading", 0.0), source=source, record=k, fld="heading")
        distance = _finite(item.get("distance", 0.0), source=source, record=k, fld="distance")
        key = (rid, tuple(instructions))
        if key in seen:
            raise FormatError(f"duplicate id {rid!r} (first at record {seen[key]})", path=source, record=k, field="id")
        seen[key] = k
        return ReverieEpisode(rid, pid, obj_id, scan, list(path), heading, distance, list(instructions), extra)

    return parse_records(data, one, skip_bad=skip_bad, skipped=skipped)


def load_reverie_episodes(
    path: str | PathLike[str], *, skip_bad: bool = False, skipped: Skipped | None = None
) -> list[ReverieEpisode]:
    """Read a ``REVERIE_<split>.json`` file (optionally ``.gz``)."""
    p = Path(path)
    return parse_reverie_episodes(_read_json(p), source=str(p), skip_bad=skip_bad, skipped=skipped)


def write_reverie_episodes(episodes: Iterable[ReverieEpisode], path: str | PathLike[str]) -> None:
    """Write episodes in the official REVERIE format (byte-deterministic)."""
    _write_json(Path(path), [e.to_dict() for e in episodes])


def parse_reverie_instr_id(instr_id: str) -> tuple[int, int | None, int]:
    """Split a REVERIE ``instr_id`` into ``(path_id, objId, k)``.

    The official form is ``"<path_id>_<objId>_<k>"`` (``eval_release.py`` builds it as
    ``'%d_%d_%d' % (path_id, objId, k)``; :attr:`ReverieEpisode.instr_ids` gives the same);
    the short R2R form ``"<path_id>_<k>"`` gives ``objId = None`` (see
    :func:`resolve_reverie_instr_ids`). ``ValueError`` when it is neither.
    """
    parts = instr_id.split("_")
    ok = len(parts) in (2, 3) and all(q.isdigit() for q in parts[1:]) and parts[0].lstrip("-").isdigit()
    if not ok:
        raise ValueError(f"instr_id {instr_id!r} is not '<path_id>_<objId>_<k>' (or the short '<path_id>_<k>')")
    if len(parts) == 3:
        return int(parts[0]), int(parts[1]), int(parts[2])
    return int(parts[0]), None, int(parts[1])


def grounding_success(pred_obj_id: int | None, obj_id: int) -> bool:
    """REVERIE's remote grounding success: the predicted object is the target (``predObjId == objId``).

    Source: Qi et al., 2020, Sec. 5 (RGS); DUET's ``reverie/env.py`` compares the ids as
    strings, which equals integer comparison for the integer ids both sides carry. No
    prediction (``None``) is a failure.
    """
    return pred_obj_id is not None and int(pred_obj_id) == int(obj_id)


def parse_reverie_results(data: Any, *, source: str = "<memory>") -> list[ReverieResult]:
    """R2R results (``instr_id``, ``trajectory``) with an optional integer ``predObjId``.

    ``instr_id`` is the official ``"<path_id>_<objId>_<k>"`` or the short ``"<path_id>_<k>"``
    (kept as given; :func:`resolve_reverie_instr_ids` maps it to the official form where that
    is unambiguous). A repeated ``instr_id`` is an error naming the file and the id.
    """
    if not isinstance(data, list):
        raise FormatError("expected a JSON array of results", path=source)
    seen: dict[str, int] = {}
    ids: list[str] = []
    for k, item in enumerate(data):
        ids.append(result_record_id(item, k, seen, parse_reverie_instr_id, source=source))
    # The trajectories are R2R's: validate them with the R2R reader under placeholder ids
    # (record k -> "k_0"), so its errors name the same record and field.
    base = parse_r2r_results([{"instr_id": f"{k}_0", "trajectory": item["trajectory"]} for k, item in enumerate(data)],
                             source=source)
    out = []
    for k, (iid, r, item) in enumerate(zip(ids, base, data)):
        pred = item.get("predObjId")
        pred_id = None if pred is None else _int_id(pred, source=source, record=k, fld="predObjId")
        out.append(ReverieResult(iid, r.trajectory, pred_id))
    return out


def resolve_reverie_instr_ids(
    results: Sequence[ReverieResult], episodes: Sequence[ReverieEpisode], *, source: str = "<memory>"
) -> list[ReverieResult]:
    """The results with every short ``"<path_id>_<k>"`` ``instr_id`` written in the official form.

    A short id names instruction ``k`` of the path; it is unambiguous only when exactly one
    target object (``objId``) of ``episodes`` uses that ``path_id``, and then becomes that
    episode's ``"<path_id>_<objId>_<k>"``. A short id whose path has several targets is an
    error; one whose path is in no episode is left as it is (the evaluation lists it as
    unknown). Official ids are unchanged.

    Raises:
        FormatError: an ambiguous short id, or two results naming the same instruction (one
            short, one official), naming the file, the record and ``instr_id``.
    """
    by_path: dict[int, dict[int, ReverieEpisode]] = {}
    for e in episodes:
        by_path.setdefault(e.path_id, {}).setdefault(e.obj_id, e)
    out: list[ReverieResult] = []
    seen: dict[str, int] = {}
    for k, r in enumerate(results):
        iid = r.instr_id
        try:
            pid, obj, n = parse_reverie_instr_id(iid)
        except ValueError as e:
            raise FormatError(str(e), path=source, record=k, field="instr_id") from None
        targets = by_path.get(pid, {})
        if obj is None and targets:
            if len(targets) > 1:
                objs = sorted(targets)
                raise FormatError(
                    f"instr_id {iid!r} is ambiguous: path {pid} has {len(objs)} target objects "
                    f"(objId {', '.join(map(str, objs))})", path=source, record=k, field="instr_id",
                    hint=f"write the official '<path_id>_<objId>_<k>', e.g. '{pid}_{objs[0]}_{n}'")
            (ep,) = targets.values()
            iid = f"{ep.id}_{n}"
        if iid in seen:
            raise FormatError(f"duplicate instr_id {iid!r} (first at record {seen[iid]}, as {results[seen[iid]].instr_id!r})",
                              path=source, record=k, field="instr_id")
        seen[iid] = k
        out.append(r if iid == r.instr_id else ReverieResult(iid, r.trajectory, r.pred_obj_id))
    return out


def load_reverie_results(
    path: str | PathLike[str], episodes: Sequence[ReverieEpisode] | None = None
) -> list[ReverieResult]:
    """Read a REVERIE results file (optionally ``.gz``).

    With ``episodes``, short ``"<path_id>_<k>"`` ids are resolved to the official
    ``"<path_id>_<objId>_<k>"`` (:func:`resolve_reverie_instr_ids`).
    """
    p = Path(path)
    results = parse_reverie_results(_read_json(p), source=str(p))
    return results if episodes is None else resolve_reverie_instr_ids(results, episodes, source=str(p))


def write_reverie_results(results: Iterable[ReverieResult], path: str | PathLike[str]) -> None:
    _write_json(Path(path), [r.to_dict() for r in results])


# --- object boxes --------------------------------------------------------------------------
@dataclass
class ReverieObjects:
    """The box files of one or more scans: ``boxes[scan][viewpoint][objId]`` -> :class:`ObjectBox`."""

    boxes: dict[str, dict[str, dict[int, ObjectBox]]] = field(default_factory=dict)

    @property
    def scans(self) -> list[str]:
        return sorted(self.boxes)

    @property
    def num_viewpoints(self) -> int:
        return sum(len(v) for v in self.boxes.values())

    @property
    def num_objects(self) -> int:
        """Distinct ``(scan, objId)`` pairs."""
        return sum(len({o for vp in v.values() for o in vp}) for v in self.boxes.values())

    def objects_at(self, scan: str, viewpoint: str) -> dict[int, ObjectBox]:
        """Objects visible from ``viewpoint`` (empty when it has no box file)."""
        return self.boxes.get(scan, {}).get(viewpoint, {})

    def sees(self, scan: str, viewpoint: str, obj_id: int) -> bool:
        """REVERIE's success test: the object is listed, with at least one view, at the viewpoint."""
        box = self.objects_at(scan, viewpoint).get(int(obj_id))
        return box is not None and bool(box.visible_pos)

    def viewpoints_seeing(self, scan: str, obj_id: int) -> list[str]:
        """Every viewpoint of ``scan`` that sees ``obj_id`` (the goal set), sorted."""
        return sorted(vp for vp, objs in self.boxes.get(scan, {}).items() if int(obj_id) in objs and objs[int(obj_id)].visible_pos)

    def seen_from(self, scan: str) -> dict[int, list[str]]:
        """``objId -> viewpoints that see it`` for every object of ``scan`` (one pass over its box files).

        The same rule as :meth:`sees`: an object listed with an empty ``visible_pos`` is not
        seen from that viewpoint. Viewpoints are sorted.
        """
        out: dict[int, list[str]] = {}
        for vp, objs in sorted(self.boxes.get(scan, {}).items()):
            for oid, box in objs.items():
                if box.visible_pos:
                    out.setdefault(int(oid), []).append(vp)
        return out

    def name_of(self, scan: str, obj_id: int) -> str:
        """The object's name with REVERIE's ``#`` separators as spaces ("" when unknown)."""
        for objs in self.boxes.get(scan, {}).values():
            if int(obj_id) in objs:
                return objs[int(obj_id)].name.replace("#", " ")
        return ""


def parse_bbox_file(data: Any, *, source: str = "<memory>", viewpoint: str | None = None) -> dict[str, dict[int, ObjectBox]]:
    """Validate one box file's content: ``{viewpoint: {objId: {name, visible_pos, bbox2d}}}``.

    ``visible_pos`` must be view indices 0-35 and ``bbox2d`` one ``[x, y, w, h]`` per view.
    When ``viewpoint`` is given (from the file name), the file's key must be that viewpoint.
    """
    if not isinstance(data, dict) or not data:
        raise FormatError("expected an object keyed by viewpoint id", path=source)
    out: dict[str, dict[int, ObjectBox]] = {}
    for vp, objs in data.items():
        if viewpoint is not None and vp != viewpoint:
            raise FormatError(f"key {vp!r} is not the viewpoint {viewpoint!r} of the file name", path=source, record=vp)
        if not isinstance(objs, dict):
            raise FormatError("expected an object keyed by object id", path=source, record=vp)
        boxes: dict[int, ObjectBox] = {}
        for oid, info in objs.items():
            where = f"{vp}/{oid}"
            obj_id = _int_id(oid, source=source, record=where, fld="objId")
            if not isinstance(info, dict):
                raise FormatError("expected an object", path=source, record=where)
            for key in ("name", "visible_pos", "bbox2d"):
                if key not in info:
                    raise FormatError("missing field", path=source, record=where, field=key)
            if not isinstance(info["name"], str):
                raise FormatError("expected a string", path=source, record=where, field="name")
            pos = info["visible_pos"]
            if not isinstance(pos, list) or not all(type(i) is int and 0 <= i < NUM_VIEWS for i in pos):
                raise FormatError(f"expected a list of view indices 0-{NUM_VIEWS - 1}", path=source, record=where, field="visible_pos")
            bb = info["bbox2d"]
            if not isinstance(bb, list) or len(bb) != len(pos):
                raise FormatError(f"expected one box per visible view ({len(pos)})", path=source, record=where, field="bbox2d")
            for t, b in enumerate(bb):
                if not isinstance(b, list) or len(b) != 4:
                    raise FormatError("expected [x, y, w, h]", path=source, record=where, field=f"bbox2d[{t}]")
                for v in b:
                    _finite(v, source=source, record=where, fld=f"bbox2d[{t}]")
            extra = {k: v for k, v in info.items() if k not in ("name", "visible_pos", "bbox2d")}
            boxes[obj_id] = ObjectBox(info["name"], list(pos), [list(b) for b in bb], extra)
        out[vp] = boxes
    return out


def _bbox_file(p: Path) -> tuple[str, dict[str, dict[int, ObjectBox]]]:
    """Read one ``<scan>_<viewpoint>.json``; the viewpoint is the file's key, the scan the rest of the name.

    (Splitting the name at its first ``_``, as REVERIE's own loader does, is only right for
    scan ids without ``_``; reading the key works for any id.)
    """
    data = _read_json(p)
    stem = p.name.removesuffix(".json")
    if not isinstance(data, dict) or len(data) != 1:
        raise FormatError("expected an object with exactly one key, the viewpoint id", path=p)
    vp = next(iter(data))
    if not stem.endswith("_" + vp) or len(stem) == len(vp) + 1:
        raise FormatError(f"file name is not <scan>_{vp}.json for its viewpoint key {vp!r}", path=p, record=vp)
    return stem[: -len(vp) - 1], parse_bbox_file(data, source=str(p), viewpoint=vp)


def load_bboxes(
    directory: str | PathLike[str], *, scans: Sequence[str] | None = None, skip_bad: bool = False, skipped: Skipped | None = None
) -> ReverieObjects:
    """Read a REVERIE ``BBoxes/`` directory (every ``<scan>_<viewpoint>.json``, or those of ``scans``).

    With ``skip_bad``, a malformed file is left out and its error added to ``skipped``.
    """
    d = Path(directory)
    if not d.is_dir():
        raise FormatError("not a directory of REVERIE box files", path=d)
    files = sorted(d.glob("*_*.json"))
    if scans is not None:
        files = [f for f in files if any(f.name.startswith(s + "_") for s in scans)]
    objs = ReverieObjects()
    for scan, per_vp in parse_records(files, lambda _k, f: _bbox_file(f), skip_bad=skip_bad, skipped=skipped):
        if scans is not None and scan not in scans:
            continue
        objs.boxes.setdefault(scan, {}).update(per_vp)
    return objs


def write_bboxes(objects: ReverieObjects, directory: str | PathLike[str]) -> list[Path]:
    """Write one ``<scan>_<viewpoint>.json`` per viewpoint (viewpoints that see nothing get ``{}``)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    out = []
    for scan in objects.scans:
        for vp, boxes in sorted(objects.boxes[scan].items()):
            p = d / f"{scan}_{vp}.json"
            data = {vp: {str(oid): boxes[oid].to_dict() for oid in sorted(boxes)}}
            p.write_text(json.dumps(data, separators=(",", ":")) + "\n", encoding="utf-8")
            out.append(p)
    return out


# --- lingonav episodes ---------------------------------------------------------------------
def objectnav_episodes_from_reverie(
    episodes: Iterable[ReverieEpisode], objects: ReverieObjects | None = None, *, split: str = "train"
) -> list[ObjectNavEpisode]:
    """One :class:`ObjectNavEpisode` per instruction, ``scene_id`` = the scan.

    ``goal_nodes`` are the viewpoints whose box files list the target (REVERIE's success
    rule), or the path's last viewpoint when no boxes are given or none lists it;
    ``object_name`` comes from the boxes. Fields REVERIE has no place for (room, lingonav ids)
    are read back from the record's ``lingonav`` key when present.
    """
    out: list[ObjectNavEpisode] = []
    for e in episodes:
        meta = e.extra.get(LINGONAV_KEY) if isinstance(e.extra.get(LINGONAV_KEY), dict) else {}
        ids = meta.get("episode_ids") if isinstance(meta.get("episode_ids"), list) else None
        goals = objects.viewpoints_seeing(e.scan, e.obj_id) if objects is not None else []
        goals = goals or [e.path[-1]]
        name = meta.get("object_name") or (objects.name_of(e.scan, e.obj_id) if objects is not None else "")
        for k, text in enumerate(e.instructions or [""]):
            out.append(
                ObjectNavEpisode(
                    episode_id=str(ids[k]) if ids is not None and k < len(ids) else f"{e.id}_{k}",
                    scene_id=str(meta.get("scene_id", e.scan)), split=str(meta.get("split", split)),
                    start_node=e.path[0], start_heading=e.heading, path=list(e.path), instruction=text,
                    distance=e.distance, target_object=e.obj_id, object_name=str(name),
                    target_room=int(meta.get("target_room", -1)), target_room_type=str(meta.get("target_room_type", "")),
                    goal_nodes=list(meta["goal_nodes"]) if isinstance(meta.get("goal_nodes"), list) else goals,
                )
            )
    return out


def reverie_from_objectnav_episodes(
    episodes: Iterable[ObjectNavEpisode], *, first_path_id: int = 0, scan_of: Mapping[str, str] | None = None
) -> list[ReverieEpisode]:
    """REVERIE records of lingonav ObjectNav episodes (``id`` = ``"<path_id>_<objId>"``).

    ``scan_of`` renames scene ids to scan ids (REVERIE's tools split file names at ``_``, so
    exported scan ids have none). The ``lingonav`` key keeps the episode id, scene id, split,
    object name, room and goal viewpoints, so :func:`objectnav_episodes_from_reverie` gives
    back equal episodes.
    """
    out = []
    for k, e in enumerate(episodes):
        pid = first_path_id + k
        meta = {
            "episode_ids": [e.episode_id], "scene_id": e.scene_id, "split": e.split, "object_name": e.object_name,
            "target_room": e.target_room, "target_room_type": e.target_room_type, "goal_nodes": list(e.goal_nodes),
        }
        out.append(
            ReverieEpisode(
                id=f"{pid}_{e.target_object}", path_id=pid, obj_id=e.target_object,
                scan=(scan_of or {}).get(e.scene_id, e.scene_id),
                path=list(e.path), heading=float(e.start_heading), distance=float(e.distance),
                instructions=[e.instruction], extra={LINGONAV_KEY: meta},
            )
        )
    return out


# --- evaluation ----------------------------------------------------------------------------
@dataclass
class ReverieEvaluation:
    """Per-instruction scores (``per_episode[instr_id][metric]``) and their means."""

    per_episode: dict[str, dict[str, float]]
    means: dict[str, float]


def evaluate_reverie(
    episodes: Sequence[ReverieEpisode],
    results: Sequence[ReverieResult],
    graphs: Mapping[str, NavGraph],
    objects: ReverieObjects,
) -> ReverieEvaluation:
    """REVERIE's navigation and grounding metrics, as the official ``eval_release.py`` defines them.

    For instruction ``i`` with trajectory ``p_i`` (its viewpoints), target object ``o_i``,
    path length ``L_i`` (sum of shortest distances between consecutive trajectory
    viewpoints) and ``l_i`` the shortest distance from the start to the episode's last path
    viewpoint:

    * success ``S_i = 1`` when the final viewpoint's box file lists ``o_i``;
      oracle success when any trajectory viewpoint's does;
    * ``SPL = S_i * l_i / max(L_i, l_i)`` (Anderson et al., 2018);
    * remote grounding success ``RGS_i = [predObjId_i == o_i]`` and
      ``RGSPL = RGS_i * l_i / max(L_i, l_i)`` (Qi et al., 2020, Sec. 5; the official script
      scores RGS on the predicted id alone).

    Means are over every instruction of ``episodes``; a missing result is an error.

    Raises:
        FormatError: a result for an unknown ``instr_id``, a missing result, a trajectory not
            starting at the episode's start, or a viewpoint not in the graph.
    """
    by_instr: dict[str, tuple[ReverieEpisode, int]] = {}
    for e in episodes:
        for k, iid in enumerate(e.instr_ids):
            by_instr[iid] = (e, k)
    per: dict[str, dict[str, float]] = {}
    for r in results:
        if r.instr_id not in by_instr:
            raise FormatError(f"no episode has instr_id {r.instr_id!r}", record=r.instr_id, field="instr_id")
        e, _ = by_instr[r.instr_id]
        g = graphs.get(e.scan)
        if g is None:
            raise FormatError(f"scan {e.scan!r} has no connectivity graph", record=r.instr_id, field="scan")
        vps = r.viewpoints
        if vps[0] != e.path[0]:
            raise FormatError(f"trajectory starts at {vps[0]!r}, not the episode start {e.path[0]!r}", record=r.instr_id, field="trajectory")
        try:
            idx = [g.index(v) for v in vps]
            start, goal = g.index(e.path[0]), g.index(e.path[-1])
        except KeyError as err:
            raise FormatError(str(err).strip("'\""), record=r.instr_id, field="trajectory") from None
        dist = g.distances
        length = float(sum(dist[a, b] for a, b in zip(idx[:-1], idx[1:])))
        shortest = float(dist[start, goal])
        weight = shortest / max(length, shortest) if max(length, shortest) > 0 else 1.0
        success = float(objects.sees(e.scan, vps[-1], e.obj_id))
        rgs = float(grounding_success(r.pred_obj_id, e.obj_id))
        per[r.instr_id] = {
            "success": success,
            "oracle_success": float(any(objects.sees(e.scan, v, e.obj_id) for v in vps)),
            "spl": success * weight,
            "rgs": rgs,
            "rgspl": rgs * weight,
            "length": length,
            "steps": float(len(vps) - 1),
        }
    missing = sorted(set(by_instr) - set(per))
    if missing:
        raise FormatError(f"{len(missing)} of {len(by_instr)} instructions have no result (first: {missing[0]!r})", field="instr_id")
    keys = ("success", "oracle_success", "spl", "rgs", "rgspl", "length", "steps")
    means = {k: float(np.mean([p[k] for p in per.values()])) if per else 0.0 for k in keys}
    return ReverieEvaluation(per, means)
