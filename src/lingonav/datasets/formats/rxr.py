"""RxR (Room-Across-Room) guide annotations: multilingual R2R-style instructions on Matterport3D graphs.

The guide files ``rxr_<split>_guide.jsonl.gz`` (and ``rxr_test_standard_public_guide.jsonl.gz``)
hold one JSON object per line::

    {"instruction_id": 26, "path_id": 11, "split": "val_seen", "scan": "2n8kARJN3HM",
     "path": ["d38a4c...", ...], "heading": 3.105, "annotator_id": 19, "language": "en-IN",
     "instruction": "Okay, now you are in a room ...",
     "timed_instruction": [{"word": "Okay,", "start_time": 0.4, "end_time": 1.0}, ...],
     "edit_distance": 0.111}

``heading`` follows R2R (0 facing +y, z-up, increasing clockwise), as lingonav's does. Only the
guide fields are read (the pose-free part, enough for the standard VLN setup); the follower
annotations, pose traces (``*_guide_pose_trace.npz``) and text features are not, and
``lingonav data check`` says so when given one. Unlike R2R, each record is one instruction
(``instruction_id``), several records share a ``path_id``, and paths are not shortest paths.

:func:`vln_episodes_from_rxr` gives lingonav :class:`~lingonav.tasks.episode.VLNEpisode` s
(``episode_id`` = ``instruction_id``); the language stays on the :class:`RxREpisode` (filter
with ``languages=``), since lingonav's VLN episodes have no language field.
"""

from __future__ import annotations

import json
import math
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.datasets.episodes import read_text
from lingonav.datasets.formats.records import Skipped, parse_records
from lingonav.errors import FormatError
from lingonav.tasks.episode import VLNEpisode
from lingonav.world.navgraph import NavGraph

#: The RxR languages (IETF BCP 47 tags).
RXR_LANGUAGES = ("en-IN", "en-US", "hi-IN", "te-IN")


@dataclass
class RxREpisode:
    """One RxR guide annotation.

    Attributes:
        instruction_id: unique id of the annotation.
        path_id, scan, path, heading: the path (as in R2R).
        instruction: the instruction text.
        language: ``"en-IN"``, ``"en-US"``, ``"hi-IN"`` or ``"te-IN"``.
        annotator_id, split, edit_distance: as in the file (``None`` when absent).
        timed_instruction: the time-aligned words (``[]`` when absent).
        extra: every other field.
    """

    instruction_id: int
    path_id: int
    scan: str
    path: list[str]
    heading: float
    instruction: str
    language: str
    annotator_id: int | None = None
    split: str | None = None
    edit_distance: float | None = None
    timed_instruction: list[dict[str, Any]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def instructions(self) -> list[str]:
        """The one instruction, as a list (R2R episodes have several per path)."""
        return [self.instruction]


def _int(value: Any, *, source: str, record: int, fld: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise FormatError(f"expected an integer, got {value!r}", path=source, record=record, field=fld)
    return value


def _finite(value: Any, *, source: str, record: int, fld: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise FormatError(f"expected a finite number, got {value!r}", path=source, record=record, field=fld)
    return float(value)


_KNOWN = ("instruction_id", "path_id", "scan", "path", "heading", "instruction", "language", "annotator_id", "split",
          "edit_distance", "timed_instruction")  # fmt: skip


def parse_rxr_guide(
    records: Any, *, source: str = "<memory>", skip_bad: bool = False, skipped: Skipped | None = None
) -> list[RxREpisode]:
    """Validate parsed guide records (a list of objects) and return them.

    Required: ``instruction_id`` and ``path_id`` (integers), ``scan`` (non-empty string),
    ``path`` (non-empty list of viewpoint ids), ``heading`` (finite number), ``instruction``
    and ``language`` (strings). ``annotator_id``, ``split``, ``edit_distance`` and
    ``timed_instruction`` are checked when present.
    """
    if not isinstance(records, list):
        raise FormatError("expected a list of guide records", path=source)

    def one(k: int, item: Any) -> RxREpisode:
        if not isinstance(item, dict):
            raise FormatError("expected an object", path=source, record=k)
        for key in ("instruction_id", "path_id", "scan", "path", "heading", "instruction", "language"):
            if key not in item:
                raise FormatError("missing field", path=source, record=k, field=key)
        iid = _int(item["instruction_id"], source=source, record=k, fld="instruction_id")
        pid = _int(item["path_id"], source=source, record=k, fld="path_id")
        if not isinstance(item["scan"], str) or not item["scan"]:
            raise FormatError("expected a non-empty string", path=source, record=k, field="scan")
        path = item["path"]
        if not isinstance(path, list) or not path or not all(isinstance(v, str) and v for v in path):
            raise FormatError("expected a non-empty list of viewpoint ids", path=source, record=k, field="path")
        heading = _finite(item["heading"], source=source, record=k, fld="heading")
        for key in ("instruction", "language"):
            if not isinstance(item[key], str):
                raise FormatError("expected a string", path=source, record=k, field=key)
        ann = item.get("annotator_id")
        if ann is not None:
            ann = _int(ann, source=source, record=k, fld="annotator_id")
        split = item.get("split")
        if split is not None and not isinstance(split, str):
            raise FormatError("expected a string", path=source, record=k, field="split")
        ed = item.get("edit_distance")
        if ed is not None:
            ed = _finite(ed, source=source, record=k, fld="edit_distance")
        timed = item.get("timed_instruction") or []
        if not isinstance(timed, list) or not all(isinstance(w, dict) and "word" in w for w in timed):
            raise FormatError("expected a list of {'word', 'start_time', 'end_time'}", path=source, record=k, field="timed_instruction")
        return RxREpisode(
            instruction_id=iid, path_id=pid, scan=item["scan"], path=list(path), heading=heading,
            instruction=item["instruction"], language=item["language"], annotator_id=ann, split=split,
            edit_distance=ed, timed_instruction=list(timed), extra={key: v for key, v in item.items() if key not in _KNOWN},
        )

    return parse_records(records, one, skip_bad=skip_bad, skipped=skipped)


def load_rxr_guide(
    path: str | PathLike[str], *, languages: Collection[str] | None = None, skip_bad: bool = False, skipped: Skipped | None = None
) -> list[RxREpisode]:
    """Read an RxR guide file: JSON Lines (``.jsonl`` / ``.jsonl.gz``) or a JSON array.

    ``languages``: keep only these (e.g. ``{"en-US", "en-IN"}``). A line that is not JSON is
    a :class:`FormatError` naming its line number (record = line index from 0).
    """
    p = Path(path)
    text = read_text(p)
    name = p.name.lower()
    if name.endswith((".jsonl", ".jsonl.gz")):
        records: list[Any] = []
        for n, line in enumerate(text.splitlines()):
            if not line.strip():
                continue
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError as e:
                if not skip_bad:
                    raise FormatError(f"not valid JSON ({e.msg} at column {e.colno})", path=p, record=n) from None
                if skipped is not None:
                    skipped.add(FormatError(f"not valid JSON ({e.msg})", path=p, record=n))
    else:
        try:
            records = json.loads(text)
        except json.JSONDecodeError as e:
            raise FormatError(f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None
    eps = parse_rxr_guide(records, source=str(p), skip_bad=skip_bad, skipped=skipped)
    if languages is not None:
        unknown = set(languages) - {e.language for e in eps} - set(RXR_LANGUAGES)
        if unknown:
            raise FormatError(f"unknown language(s) {sorted(unknown)}; RxR has {', '.join(RXR_LANGUAGES)}", path=p, field="language")
        eps = [e for e in eps if e.language in languages]
    return eps


def vln_episodes_from_rxr(
    episodes: Iterable[RxREpisode],
    *,
    graphs: Mapping[str, NavGraph] | None = None,
    split: str | None = None,
    languages: Collection[str] | None = None,
) -> list[VLNEpisode]:
    """lingonav VLN episodes of RxR guide annotations (``episode_id`` = ``str(instruction_id)``).

    ``split`` defaults to each record's own ``split`` (``"train"`` when absent). ``distance``
    is the reference path's length in ``graphs[scan]`` when graphs are given (as R2R's
    ``distance``), else 0. ``languages`` keeps only those languages.
    """
    out = []
    for e in episodes:
        if languages is not None and e.language not in languages:
            continue
        distance = 0.0
        if graphs is not None:
            g = graphs.get(e.scan)
            if g is None:
                raise FormatError(f"scan {e.scan!r} has no connectivity graph", record=e.instruction_id, field="scan")
            try:
                distance = g.path_length(e.path)
            except (KeyError, ValueError) as err:
                raise FormatError(str(err), record=e.instruction_id, field="path") from None
        out.append(VLNEpisode(
            episode_id=str(e.instruction_id), scene_id=e.scan, split=split or e.split or "train", start_node=e.path[0],
            start_heading=e.heading, path=list(e.path), instruction=e.instruction, distance=distance,
        ))  # fmt: skip
    return out
