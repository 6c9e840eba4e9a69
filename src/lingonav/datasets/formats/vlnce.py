"""VLN-CE episode files (R2R-CE, RxR-CE): instruction following in continuous Habitat scenes.

A VLN-CE split file (``R2R_VLNCE_v1-3_preprocessed/<split>/<split>.json.gz``) is::

    {"episodes": [{"episode_id": 1, "trajectory_id": 4, "scene_id": "mp3d/<scan>/<scan>.glb",
                   "start_position": [X, Y, Z], "start_rotation": [x, y, z, w],
                   "goals": [{"position": [X, Y, Z], "radius": 3.0}],
                   "instruction": {"instruction_text": "...", "instruction_tokens": [ids]},
                   "reference_path": [[X, Y, Z], ...],
                   "info": {"geodesic_distance": 9.9}}, ...],
     "instruction_vocab": {"word_list": [...], ...}}

RxR-CE (``RxR_VLNCE_v0/<split>/<split>_guide.json.gz``) has no ``instruction_vocab``, and its
``instruction`` carries ``instruction_id``, ``language``, ``annotator_id``, ``edit_distance``
and ``timed_instruction`` instead of tokens. The same fields as VLN-CE's own loader
(``VLNCEDatasetV1`` / ``RxRVLNCEDatasetV1``) are read; positions are Habitat's (y-up, see
:mod:`lingonav.datasets.formats.habitat`).

Into lingonav: lingonav's VLN task runs on viewpoint graphs, not in continuous space, so a
VLN-CE episode becomes

* a :class:`~lingonav.tasks.episode.PointNavEpisode` towards its goal
  (:func:`pointnav_from_vlnce`; the instruction is dropped), or
* a graph :class:`~lingonav.tasks.episode.VLNEpisode` (:func:`vln_episodes_from_vlnce`) by
  joining on ``trajectory_id``, which is the R2R ``path_id`` of the path R2R-CE ported, with
  the R2R episodes of the same split (their viewpoint path, heading and distance; the
  VLN-CE instruction text).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.datasets.episodes import read_text
from lingonav.datasets.formats.records import Skipped, habitat_kind, parse_records
from lingonav.datasets.formats.habitat import _episode_head, _vec, from_habitat_position, quaternion_to_heading, scene_name
from lingonav.datasets.formats.r2r import R2REpisode
from lingonav.errors import FormatError
from lingonav.tasks.episode import PointNavEpisode, VLNEpisode


@dataclass
class VLNCEEpisode:
    """One VLN-CE episode, in Habitat's coordinates.

    Attributes:
        episode_id, scene_id: as in the file (``episode_id`` as a string).
        trajectory_id: the R2R ``path_id`` of the source path (``None`` when absent).
        start_position, start_rotation: ``[X, Y, Z]``, ``[x, y, z, w]``.
        goals: ``[{"position": [X, Y, Z], "radius": r}, ...]`` (empty in test splits).
        instruction_text: the instruction.
        instruction_tokens: R2R-CE's token ids into ``instruction_vocab`` (``None`` in RxR-CE).
        language: RxR-CE's language tag (``"en-US"``...; ``None`` in R2R-CE).
        reference_path: ``[[X, Y, Z], ...]`` (empty when absent).
        geodesic_distance: ``info["geodesic_distance"]`` (0 when absent).
        instruction: the whole ``instruction`` object (RxR-CE's ``instruction_id``, ``timed_instruction``...).
        extra: every other episode field.
    """

    episode_id: str
    scene_id: str
    start_position: list[float]
    start_rotation: list[float]
    instruction_text: str
    trajectory_id: int | str | None = None
    goals: list[dict[str, Any]] = field(default_factory=list)
    instruction_tokens: list[int] | None = None
    language: str | None = None
    reference_path: list[list[float]] = field(default_factory=list)
    geodesic_distance: float = 0.0
    instruction: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def scan(self) -> str:
        """The scene name (``"mp3d/7y3sRwLe3Va/7y3sRwLe3Va.glb"`` -> ``"7y3sRwLe3Va"``)."""
        return scene_name(self.scene_id)


@dataclass
class VLNCEData:
    """A VLN-CE file: its episodes and, for R2R-CE, the instruction vocabulary's ``word_list``."""

    episodes: list[VLNCEEpisode]
    word_list: list[str] | None = None

    @property
    def languages(self) -> dict[str, int]:
        """Episodes per language (RxR-CE; ``{}`` when no episode has one)."""
        out: dict[str, int] = {}
        for e in self.episodes:
            if e.language is not None:
                out[e.language] = out.get(e.language, 0) + 1
        return dict(sorted(out.items()))


_KNOWN = ("episode_id", "trajectory_id", "scene_id", "start_position", "start_rotation", "goals", "instruction", "reference_path", "info")


def parse_vlnce_episodes(
    data: Any, *, source: str = "<memory>", skip_bad: bool = False, skipped: Skipped | None = None
) -> VLNCEData:
    """Validate a parsed VLN-CE file and return its episodes.

    Required per episode: ``episode_id`` (str or int), ``scene_id`` (str), ``start_position``
    (3 numbers), ``start_rotation`` (4), ``instruction.instruction_text`` (str). Checked when
    present: ``goals`` (``position`` 3 numbers), ``reference_path`` (points of 3 numbers),
    ``instruction_tokens`` (integers), ``language`` (str), ``info.geodesic_distance``.
    """
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise FormatError("expected an object with an 'episodes' list", path=source, field="episodes")
    words = None
    if "instruction_vocab" in data:
        vocab = data["instruction_vocab"]
        wl = vocab.get("word_list") if isinstance(vocab, dict) else None
        if not isinstance(wl, list) or not all(isinstance(w, str) for w in wl):
            raise FormatError("expected a list of strings", path=source, field="instruction_vocab.word_list")
        words = list(wl)

    def one(k: int, item: Any) -> VLNCEEpisode:
        eid, start, rot = _episode_head(item, k, ("instruction",), source=source)
        ins = item["instruction"]
        if not isinstance(ins, dict) or not isinstance(ins.get("instruction_text"), str):
            raise FormatError("expected {'instruction_text': str, ...}", path=source, record=k, field="instruction.instruction_text")
        tokens = ins.get("instruction_tokens")
        if tokens is not None and (not isinstance(tokens, list) or not all(type(t) is int for t in tokens)):
            raise FormatError("expected a list of integer token ids", path=source, record=k, field="instruction.instruction_tokens")
        lang = ins.get("language")
        if lang is not None and not isinstance(lang, str):
            raise FormatError("expected a language tag string", path=source, record=k, field="instruction.language")
        goals = item.get("goals") or []
        if not isinstance(goals, list):
            raise FormatError("expected a list", path=source, record=k, field="goals")
        parsed_goals = []
        for t, g in enumerate(goals):
            if not isinstance(g, dict) or "position" not in g:
                raise FormatError("expected an object with 'position'", path=source, record=k, field=f"goals[{t}]")
            parsed_goals.append({**g, "position": _vec(g["position"], 3, source=source, record=k, fld=f"goals[{t}].position")})
        ref = item.get("reference_path") or []
        if not isinstance(ref, list):
            raise FormatError("expected a list of points", path=source, record=k, field="reference_path")
        ref_path = [_vec(pt, 3, source=source, record=k, fld=f"reference_path[{t}]") for t, pt in enumerate(ref)]
        info = item.get("info") or {}
        if not isinstance(info, dict):
            raise FormatError("expected an object", path=source, record=k, field="info")
        geo = _vec([info.get("geodesic_distance", 0.0)], 1, source=source, record=k, fld="info.geodesic_distance")[0]
        tid = item.get("trajectory_id")
        if tid is not None and (isinstance(tid, bool) or not isinstance(tid, (int, str))):
            raise FormatError(f"expected an integer or string, got {tid!r}", path=source, record=k, field="trajectory_id")
        extra = {key: v for key, v in item.items() if key not in _KNOWN}
        rest = {key: v for key, v in info.items() if key != "geodesic_distance"}
        if rest:
            extra["info"] = rest
        return VLNCEEpisode(
            episode_id=str(eid), scene_id=item["scene_id"], start_position=start, start_rotation=rot,
            instruction_text=ins["instruction_text"], trajectory_id=tid, goals=parsed_goals,
            instruction_tokens=None if tokens is None else list(tokens), language=lang, reference_path=ref_path,
            geodesic_distance=geo, instruction=dict(ins), extra=extra,
        )

    return VLNCEData(parse_records(data["episodes"], one, skip_bad=skip_bad, skipped=skipped), words)


def load_vlnce_episodes(path: str | PathLike[str], *, skip_bad: bool = False, skipped: Skipped | None = None) -> VLNCEData:
    """Read a VLN-CE ``.json.gz`` (or ``.json``) episode file; a Habitat PointNav / ObjectNav file is refused."""
    p = Path(path)
    try:
        data = json.loads(read_text(p))
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None
    kind = habitat_kind(data, p) if isinstance(data, dict) else None
    if kind is not None and kind != "vlnce":
        raise FormatError(f"this is a {kind.replace('_', ' ')} file, not VLN-CE", path=p, hint="check it with `lingonav data check`")
    return parse_vlnce_episodes(data, source=str(p), skip_bad=skip_bad, skipped=skipped)


def pointnav_from_vlnce(episodes: Iterable[VLNCEEpisode], *, split: str = "train") -> list[PointNavEpisode]:
    """PointNav episodes to each VLN-CE episode's goal (its first goal, else the reference path's end).

    ``geodesic_distance`` is the file's; ``euclidean_distance`` the floor-plane distance.
    """
    out = []
    for e in episodes:
        if e.goals:
            goal = e.goals[0]["position"]
        elif e.reference_path:
            goal = e.reference_path[-1]
        else:
            raise FormatError("no goal and no reference path", record=e.episode_id, field="goals")
        sx, sy, _ = from_habitat_position(e.start_position)
        gx, gy, _ = from_habitat_position(goal)
        try:
            heading = quaternion_to_heading(e.start_rotation)
        except ValueError as err:
            raise FormatError(str(err), record=e.episode_id, field="start_rotation") from None
        out.append(PointNavEpisode(
            episode_id=e.episode_id, scene_id=e.scan, split=split, start_position=(sx, sy), start_heading=heading,
            goal_position=(gx, gy), geodesic_distance=e.geodesic_distance, euclidean_distance=float(math.hypot(gx - sx, gy - sy)),
        ))  # fmt: skip
    return out


def vln_episodes_from_vlnce(
    episodes: Iterable[VLNCEEpisode], r2r_episodes: Iterable[R2REpisode], *, split: str = "train"
) -> list[VLNEpisode]:
    """Graph VLN episodes of VLN-CE episodes: the R2R path with ``path_id == trajectory_id``.

    The episode keeps the VLN-CE ``episode_id`` and instruction text; ``start_node``, ``path``,
    ``start_heading`` and ``distance`` come from the R2R record, whose scan must be the
    VLN-CE scene's name. An episode without a ``trajectory_id``, or whose path is not in
    ``r2r_episodes``, is an error naming it.
    """
    by_pid: Mapping[int, R2REpisode] = {r.path_id: r for r in r2r_episodes}
    out = []
    for e in episodes:
        if e.trajectory_id is None:
            raise FormatError("no trajectory_id to join with the R2R paths", record=e.episode_id, field="trajectory_id")
        try:
            r = by_pid[int(e.trajectory_id)]
        except (KeyError, ValueError):
            raise FormatError(f"no R2R path with path_id {e.trajectory_id!r}", record=e.episode_id, field="trajectory_id",
                              hint="give the R2R file of the same split") from None  # fmt: skip
        if r.scan != e.scan:
            raise FormatError(f"R2R path {r.path_id} is in scan {r.scan!r}, the episode in {e.scan!r}", record=e.episode_id, field="scene_id")
        out.append(VLNEpisode(
            episode_id=e.episode_id, scene_id=r.scan, split=split, start_node=r.path[0], start_heading=r.heading,
            path=list(r.path), instruction=e.instruction_text, distance=r.distance,
        ))  # fmt: skip
    return out
