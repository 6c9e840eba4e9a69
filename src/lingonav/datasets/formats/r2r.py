"""Room-to-Room (R2R) episode and results files (Anderson et al., 2018, Matterport3DSimulator).

Episode files (``R2R_<split>.json``) are a JSON array of paths::

    {"distance": 9.89, "scan": "yqstnuAEVhm", "path_id": 4332, "heading": 3.14,
     "path": ["<viewpoint>", ...], "instructions": ["Walk past ...", ...]}

Each path carries several instructions; instruction ``k`` of path ``p`` is ``instr_id``
``"<p>_<k>"``. Results (submission) files are a JSON array of::

    {"instr_id": "4332_0", "trajectory": [["<viewpoint>", heading_rad, elevation_rad], ...]}

where the trajectory starts at the episode's start viewpoint and repeats a viewpoint while
the agent turns in place. Readers validate everything and raise :class:`FormatError` naming
the file, the record index and the field; ``.gz`` files are read transparently. Writers give
byte-deterministic output.
"""

from __future__ import annotations

import gzip
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import chain
from operator import itemgetter
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lingonav.datasets.formats.records import Skipped, parse_records, paused_gc
from lingonav.datasets.formats.records import read_json
from lingonav.errors import FormatError

if TYPE_CHECKING:  # imported where used: the readers need neither the task layer nor numba/SciPy
    from lingonav.datasets.formats.mp3d import Connectivity
    from lingonav.tasks.episode import VLNEpisode
    from lingonav.world.navgraph import NavGraph

TrajectoryStep = tuple[str, float, float]

# Exact types json.load gives numbers (bool is excluded on purpose: true is no angle).
_JSON_NUMBERS = (int, float)


@dataclass
class R2REpisode:
    """One R2R path with its instructions.

    Attributes:
        path_id: the integer id shared by the path's instructions.
        scan: Matterport3D scan id (selects the connectivity graph).
        path: reference viewpoint ids, start first, goal last.
        heading: start heading in radians (0 = north/+y, clockwise).
        distance: length of ``path`` in metres as given in the file.
        instructions: the instruction texts; instruction ``k`` has ``instr_id`` ``f"{path_id}_{k}"``.
        extra: any other fields of the record, kept so a round trip loses nothing.
    """

    path_id: int
    scan: str
    path: list[str]
    heading: float = 0.0
    distance: float = 0.0
    instructions: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def instr_ids(self) -> list[str]:
        """The ``instr_id`` of every instruction of this path."""
        return [f"{self.path_id}_{k}" for k in range(len(self.instructions))]

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "distance": self.distance,
            "scan": self.scan,
            "path_id": self.path_id,
            "path": list(self.path),
            "heading": self.heading,
            "instructions": list(self.instructions),
        }
        d.update(self.extra)
        return d


@dataclass
class R2RResult:
    """One submitted trajectory: ``instr_id`` and ``(viewpoint, heading, elevation)`` steps."""

    instr_id: str
    trajectory: list[TrajectoryStep]

    @property
    def viewpoints(self) -> list[str]:
        """The viewpoint of every step, repeats (turns in place) included."""
        return [step[0] for step in self.trajectory]

    def to_dict(self) -> dict[str, Any]:
        return {"instr_id": self.instr_id, "trajectory": [list(s) for s in self.trajectory]}


def _own(text: str) -> str:
    """A new string equal to ``text`` (``str(text)`` and ``text[:]`` give ``text`` itself).

    The columns keep their own copies of the few strings they need, so that once the parsed
    JSON is dropped none of its objects survive and Python can return its memory.
    """
    return text[:1] + text[1:]


@dataclass
class R2RResultColumns:
    """A results file as columns, trajectories concatenated: what the evaluation reads.

    No object per trajectory or step: :func:`load_r2r_result_columns` validates the parsed
    JSON as a whole and keeps each distinct viewpoint id once (``vocabulary``), every step as
    an index into it (``codes``).

    Attributes:
        instr_ids: one per trajectory, in file order.
        lengths: ``(n,)`` steps of each trajectory (at least one).
        vocabulary: the distinct viewpoint ids, in order of first appearance.
        codes: ``(sum lengths,)`` every step's viewpoint as an index into ``vocabulary``,
            the trajectories one after another.
        headings: ``(sum lengths,)`` every step's heading in radians.
        elevations: ``(sum lengths,)`` every step's elevation in radians.
    """

    instr_ids: list[str]
    lengths: np.ndarray
    vocabulary: list[str]
    codes: np.ndarray
    headings: np.ndarray
    elevations: np.ndarray

    def __len__(self) -> int:
        return len(self.instr_ids)

    @property
    def starts(self) -> np.ndarray:
        """Index of every trajectory's first step in the concatenated columns."""
        return np.cumsum(self.lengths) - self.lengths

    @property
    def viewpoints(self) -> list[str]:
        """Every step's viewpoint id, the trajectories one after another."""
        return [self.vocabulary[c] for c in self.codes.tolist()]

    def result(self, k: int) -> R2RResult:
        """Trajectory ``k`` as an :class:`R2RResult`."""
        a = int(self.lengths[:k].sum())
        b = a + int(self.lengths[k])
        vps = [self.vocabulary[c] for c in self.codes[a:b].tolist()]
        return R2RResult(self.instr_ids[k], list(zip(vps, self.headings[a:b].tolist(), self.elevations[a:b].tolist())))

    def to_results(self) -> list[R2RResult]:
        """Every trajectory as an :class:`R2RResult`, in file order."""
        steps = list(zip(self.viewpoints, self.headings.tolist(), self.elevations.tolist()))
        ends = np.cumsum(self.lengths).tolist()
        return [R2RResult(iid, steps[b - n : b]) for iid, n, b in zip(self.instr_ids, self.lengths.tolist(), ends)]

    @classmethod
    def from_results(cls, results: Sequence[Any]) -> R2RResultColumns:
        """Columns of results that have ``instr_id`` and ``trajectory`` (``[(viewpoint, heading, elevation), ...]``)."""
        steps = [s for r in results for s in r.trajectory]
        vocabulary, codes = _encode(list(map(itemgetter(0), steps)))
        return cls(
            [r.instr_id for r in results],
            np.fromiter((len(r.trajectory) for r in results), dtype=np.int64, count=len(results)),
            vocabulary,
            codes,
            np.fromiter((s[1] for s in steps), dtype=np.float64, count=len(steps)),
            np.fromiter((s[2] for s in steps), dtype=np.float64, count=len(steps)),
        )


def _encode(values: Sequence[str]) -> tuple[list[str], np.ndarray]:
    """``(vocabulary, codes)``: the distinct values in order of first appearance and each value's index."""
    index = {v: i for i, v in enumerate(dict.fromkeys(values))}
    codes = np.fromiter(map(index.__getitem__, values), dtype=np.int64, count=len(values))
    return list(index), codes


def parse_instr_id(instr_id: str) -> tuple[int, int]:
    """Split ``"<path_id>_<k>"`` into ``(path_id, k)``; ``ValueError`` when malformed."""
    head, sep, tail = instr_id.rpartition("_")
    if not sep or not head.lstrip("-").isdigit() or not tail.isdigit():
        raise ValueError(f"instr_id {instr_id!r} is not '<path_id>_<k>'")
    return int(head), int(tail)


# --- reading -------------------------------------------------------------------------
_read_json = read_json  # the one gzip-aware reader (datasets.formats.records)


def _number(value: Any, *, path: str, record: int | str, fld: str) -> float:
    # bool is an int subclass; a JSON true/false is never a valid coordinate.
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise FormatError(f"expected a finite number, got {value!r}", path=path, record=record, field=fld)
    return float(value)


_EPISODE_KEYS = frozenset({"distance", "scan", "path_id", "path", "heading", "instructions"})


def _finite_numbers(values: list[Any]) -> bool:
    """Every value an ``int`` or ``float`` (not ``bool``) and finite."""
    if not set(map(type, values)) <= {int, float}:
        return False
    try:
        return bool(np.isfinite(np.fromiter(values, dtype=np.float64, count=len(values))).all())
    except OverflowError:
        return False


def _episodes_fast(data: list[Any]) -> list[R2REpisode] | None:
    """The episodes of a well-formed array, checked as a whole; ``None`` when any check fails
    (the record-by-record parser then names the first bad record and field, or skips it)."""
    if not data:
        return []
    if set(map(type, data)) != {dict}:
        return None
    try:
        scans = list(map(itemgetter("scan"), data))
        pids = list(map(itemgetter("path_id"), data))
        paths = list(map(itemgetter("path"), data))
        texts = list(map(itemgetter("instructions"), data))
    except KeyError:
        return None
    headings = [item.get("heading", 0.0) for item in data]
    distances = [item.get("distance", 0.0) for item in data]
    if (set(map(type, scans)) != {str} or not all(scans) or set(map(type, pids)) != {int}
            or len(set(pids)) != len(pids) or set(map(type, paths)) != {list} or not all(paths)
            or not set(map(type, chain.from_iterable(paths))) <= {str} or set(map(type, texts)) != {list}
            or not set(map(type, chain.from_iterable(texts))) <= {str}
            or not _finite_numbers(headings) or not _finite_numbers(distances)):
        return None
    extras = [{} if _EPISODE_KEYS.issuperset(item) else {k: v for k, v in item.items() if k not in _EPISODE_KEYS}
              for item in data]
    return [R2REpisode(pid, scan, list(vp_path), float(h), float(d), list(t), extra)
            for pid, scan, vp_path, h, d, t, extra in zip(pids, scans, paths, headings, distances, texts, extras)]


def parse_r2r_episodes(
    data: Any, *, source: str = "<memory>", skip_bad: bool = False, skipped: Skipped | None = None
) -> list[R2REpisode]:
    """Validate parsed R2R episode JSON and return :class:`R2REpisode` objects.

    Required per record: ``scan`` (str), ``path_id`` (int), ``path`` (non-empty list of str),
    ``instructions`` (list of str). Optional: ``heading`` and ``distance`` (finite numbers).
    Duplicate ``path_id`` values are an error (their ``instr_id``\\ s would collide).
    With ``skip_bad``, malformed records are left out and their errors added to ``skipped``.
    """
    if not isinstance(data, list):
        raise FormatError("expected a JSON array of R2R episodes", path=source)
    fast = _episodes_fast(data)
    if fast is not None:
        return fast
    seen: dict[int, int] = {}
    known = _EPISODE_KEYS

    def one(k: int, item: Any) -> R2REpisode:
        if not isinstance(item, dict):
            raise FormatError("expected an object", path=source, record=k)
        for key in ("scan", "path_id", "path", "instructions"):
            if key not in item:
                raise FormatError("missing field", path=source, record=k, field=key)
        scan = item["scan"]
        if not isinstance(scan, str) or not scan:
            raise FormatError("expected a non-empty string", path=source, record=k, field="scan")
        pid = item["path_id"]
        if isinstance(pid, bool) or not isinstance(pid, int):
            raise FormatError(f"expected an integer, got {pid!r}", path=source, record=k, field="path_id")
        if pid in seen:
            raise FormatError(f"duplicate path_id {pid} (first at record {seen[pid]})", path=source, record=k, field="path_id")
        vp_path = item["path"]
        if not isinstance(vp_path, list) or not vp_path or not all(isinstance(v, str) for v in vp_path):
            raise FormatError("expected a non-empty list of viewpoint ids", path=source, record=k, field="path")
        instructions = item["instructions"]
        if not isinstance(instructions, list) or not all(isinstance(t, str) for t in instructions):
            raise FormatError("expected a list of strings", path=source, record=k, field="instructions")
        heading = _number(item.get("heading", 0.0), path=source, record=k, fld="heading")
        distance = _number(item.get("distance", 0.0), path=source, record=k, fld="distance")
        extra = {key: value for key, value in item.items() if key not in known}
        seen[pid] = k
        return R2REpisode(pid, scan, list(vp_path), heading, distance, list(instructions), extra)

    return parse_records(data, one, skip_bad=skip_bad, skipped=skipped)


#: ``"<path_id>_<k>"`` in ASCII digits: every id it matches, :func:`parse_instr_id` accepts.
_INSTR_ID = re.compile(r"-?[0-9]+_[0-9]+")


def _result_columns_fast(data: Any) -> R2RResultColumns | None:
    """The columns of a well-formed results array, checked as a whole; ``None`` when any
    check fails (the record-by-record parser then names the first bad record and field).

    Accepts exactly what the record-by-record parser accepts from JSON: objects with a
    string ``instr_id`` that :func:`parse_instr_id` reads, all distinct, and a non-empty
    list ``trajectory`` of ``[str, number, number]`` steps with finite numbers (``true`` and
    ``false`` are no numbers).
    """
    if type(data) is not list:
        return None
    if not data:
        return R2RResultColumns([], np.zeros(0, dtype=np.int64), [], np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0))
    if set(map(type, data)) != {dict}:
        return None
    try:
        ids = list(map(itemgetter("instr_id"), data))
        trajs = list(map(itemgetter("trajectory"), data))
    except KeyError:
        return None
    if set(map(type, ids)) != {str} or len(set(ids)) != len(ids):
        return None
    if not all(map(_INSTR_ID.fullmatch, ids)):
        try:  # ids the pattern does not match may still be read (non-ASCII digits that str.isdigit() accepts)
            for iid in ids:
                if not _INSTR_ID.fullmatch(iid):
                    parse_instr_id(iid)
        except ValueError:
            return None
    if set(map(type, trajs)) != {list}:
        return None
    lengths = np.fromiter(map(len, trajs), dtype=np.int64, count=len(trajs))
    if not lengths.all():
        return None
    steps = list(chain.from_iterable(trajs))
    if set(map(type, steps)) != {list} or set(map(len, steps)) != {3}:
        return None
    first, second, third = itemgetter(0), itemgetter(1), itemgetter(2)
    try:
        distinct = dict.fromkeys(map(first, steps))  # the viewpoints, each once
    except TypeError:  # an unhashable "viewpoint"
        return None
    if set(map(type, distinct)) != {str} or not set(map(type, map(second, steps))) | set(map(type, map(third, steps))) <= {int, float}:
        return None
    try:
        h = np.fromiter(map(second, steps), dtype=np.float64, count=len(steps))
        e = np.fromiter(map(third, steps), dtype=np.float64, count=len(steps))
    except OverflowError:
        return None
    if not (np.isfinite(h).all() and np.isfinite(e).all()):
        return None
    vocabulary = [_own(v) for v in distinct]
    index = {v: i for i, v in enumerate(distinct)}
    codes = np.fromiter(map(index.__getitem__, map(first, steps)), dtype=np.int64, count=len(steps))
    return R2RResultColumns([_own(i) for i in ids], lengths, vocabulary, codes, h, e)


def parse_r2r_result_columns(data: Any, *, source: str = "<memory>") -> R2RResultColumns:
    """Validate parsed R2R results JSON into :class:`R2RResultColumns` (the rules of :func:`parse_r2r_results`).

    A well-formed array is checked as a whole (a few passes in C over the records and
    steps, then NumPy); one that fails any check is parsed record by record, which raises
    the :class:`FormatError` naming the first bad record and field.
    """
    cols = _result_columns_fast(data)
    return cols if cols is not None else R2RResultColumns.from_results(_parse_r2r_results_records(data, source=source))


def parse_r2r_results(data: Any, *, source: str = "<memory>") -> list[R2RResult]:
    """Validate parsed R2R results JSON and return :class:`R2RResult` objects.

    Each record needs ``instr_id`` (``"<path_id>_<k>"``) and a non-empty ``trajectory`` of
    ``[viewpoint_id, heading, elevation]`` steps. A repeated ``instr_id`` is an error:
    which of the two trajectories counts would otherwise be arbitrary.
    """
    cols = _result_columns_fast(data)
    return cols.to_results() if cols is not None else _parse_r2r_results_records(data, source=source)


def result_record_id(
    item: Any, k: int, seen: dict[str, int], parse_id: Callable[[str], object], *, source: str
) -> str:
    """The ``instr_id`` of results record ``k`` (an object with ``instr_id`` and ``trajectory``),
    checked with ``parse_id`` (which raises ``ValueError``) and against the ids already in
    ``seen`` (id -> record; updated). Every error names ``source``, the record and the field."""
    if not isinstance(item, dict):
        raise FormatError("expected an object", path=source, record=k)
    for key in ("instr_id", "trajectory"):
        if key not in item:
            raise FormatError("missing field", path=source, record=k, field=key)
    iid = item["instr_id"]
    if not isinstance(iid, str):
        raise FormatError(f"expected a string, got {iid!r}", path=source, record=k, field="instr_id")
    try:
        parse_id(iid)
    except ValueError as e:
        raise FormatError(str(e), path=source, record=k, field="instr_id") from None
    if iid in seen:
        raise FormatError(f"duplicate instr_id {iid!r} (first at record {seen[iid]})", path=source, record=k, field="instr_id")
    seen[iid] = k
    return iid


def _parse_r2r_results_records(data: Any, *, source: str) -> list[R2RResult]:
    """:func:`parse_r2r_results` record by record: raises at the first bad record and field."""
    if not isinstance(data, list):
        raise FormatError("expected a JSON array of results", path=source)
    results: list[R2RResult] = []
    seen: dict[str, int] = {}
    for k, item in enumerate(data):
        iid = result_record_id(item, k, seen, parse_instr_id, source=source)
        traj = item["trajectory"]
        if not isinstance(traj, list) or not traj:
            raise FormatError("expected a non-empty list of [viewpoint, heading, elevation] steps", path=source, record=k, field="trajectory")
        # Fast path: one pass of exact type checks; the slow loop below only runs to name the bad step.
        if all(type(s) is list and len(s) == 3 and type(s[0]) is str and type(s[1]) in _JSON_NUMBERS
               and type(s[2]) in _JSON_NUMBERS and math.isfinite(s[1]) and math.isfinite(s[2]) for s in traj):
            steps = [(s[0], float(s[1]), float(s[2])) for s in traj]
        else:
            steps = []
            for t, step in enumerate(traj):
                fld = f"trajectory[{t}]"
                if not isinstance(step, (list, tuple)) or len(step) != 3 or not isinstance(step[0], str):
                    raise FormatError(f"expected [viewpoint_id, heading, elevation], got {step!r}", path=source, record=k, field=fld)
                steps.append((step[0], _number(step[1], path=source, record=k, fld=fld), _number(step[2], path=source, record=k, fld=fld)))
        results.append(R2RResult(iid, steps))
    return results


def load_r2r_episodes(
    path: str | PathLike[str], *, skip_bad: bool = False, skipped: Skipped | None = None
) -> list[R2REpisode]:
    """Read an official R2R episode file (``R2R_<split>.json``, optionally ``.gz``).

    With ``skip_bad``, malformed records are left out and their errors added to ``skipped``.
    """
    p = Path(path)
    with paused_gc():  # the parsed JSON is dropped before the collector runs again
        return parse_r2r_episodes(_read_json(p), source=str(p), skip_bad=skip_bad, skipped=skipped)


def load_r2r_results(path: str | PathLike[str]) -> list[R2RResult]:
    """Read an R2R results (submission) file (optionally ``.gz``)."""
    p = Path(path)
    with paused_gc():
        return parse_r2r_results(_read_json(p), source=str(p))


def load_r2r_result_columns(path: str | PathLike[str]) -> R2RResultColumns:
    """Read an R2R results file (optionally ``.gz``) as :class:`R2RResultColumns`: ``json.load``
    plus whole-array checks, no object per step (what ``lingonav eval r2r`` reads)."""
    p = Path(path)
    with paused_gc():  # the parsed JSON is dropped before the collector runs again
        return parse_r2r_result_columns(_read_json(p), source=str(p))


# --- writing -------------------------------------------------------------------------
def _write_json(path: Path, data: Any) -> None:
    text = json.dumps(data, indent=None, separators=(",", ":"), ensure_ascii=False) + "\n"
    if path.suffix == ".gz":
        # mtime=0 so the same content always gives the same bytes.
        with open(path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0, filename="") as f:
            f.write(text.encode("utf-8"))
    else:
        path.write_text(text, encoding="utf-8")


def write_r2r_episodes(episodes: Iterable[R2REpisode], path: str | PathLike[str]) -> None:
    """Write episodes in the official R2R format (readable by :func:`load_r2r_episodes`)."""
    _write_json(Path(path), [e.to_dict() for e in episodes])


def write_r2r_results(results: Iterable[R2RResult], path: str | PathLike[str]) -> None:
    """Write trajectories in the official R2R submission format."""
    _write_json(Path(path), [r.to_dict() for r in results])


# --- test / benchmark utility ------------------------------------------------------------
def collapse_viewpoints(viewpoints: Sequence[str]) -> list[str]:
    """Drop consecutive repeats (turns in place): ``a a b b a`` -> ``a b a``."""
    return [v for t, v in enumerate(viewpoints) if t == 0 or v != viewpoints[t - 1]]


def episodes_from_trajectories(
    results: Sequence[R2RResult],
    graphs: Mapping[str, NavGraph | Connectivity],
    *,
    num_instructions: int = 3,
) -> list[R2REpisode]:
    """Build R2R episodes whose reference paths are the given trajectories.

    A test and benchmark utility: the R2R val_unseen episodes are not shipped, but the
    shortest-path agent's results are; its trajectories *are* the reference paths. For each
    ``path_id`` the trajectory of its lowest instruction index is used: ``path`` = its
    collapsed viewpoint sequence, ``heading`` = its first heading, ``scan`` = the one graph
    in ``graphs`` that contains every viewpoint, ``distance`` = the path's length on that
    graph, and ``num_instructions`` placeholder instructions.

    Raises:
        FormatError: when no graph, or more than one, contains a path's viewpoints, or
            consecutive viewpoints are not adjacent.
    """
    first: dict[int, tuple[int, R2RResult]] = {}
    for r in results:
        pid, k = parse_instr_id(r.instr_id)
        if pid not in first or k < first[pid][0]:
            first[pid] = (k, r)
    # Index every viewpoint once so finding a path's scan is a dict lookup, not a scan of all graphs.
    scans_of: dict[str, list[str]] = {}
    for scan, g in graphs.items():
        for vp in g.node_ids:
            scans_of.setdefault(vp, []).append(scan)
    episodes = []
    for pid in sorted(first):
        _, r = first[pid]
        vp_path = collapse_viewpoints(r.viewpoints)
        candidates = set(scans_of.get(vp_path[0], []))
        for vp in vp_path[1:]:
            candidates &= set(scans_of.get(vp, []))
        if len(candidates) != 1:
            found = "no graph" if not candidates else f"several graphs ({', '.join(sorted(candidates))})"
            raise FormatError(f"{found} contains every viewpoint of this trajectory", record=r.instr_id, field="trajectory")
        scan = candidates.pop()
        try:
            distance = graphs[scan].path_length(vp_path)
        except ValueError as e:
            raise FormatError(str(e), record=r.instr_id, field="trajectory") from None
        instructions = [f"placeholder instruction {k} of path {pid}" for k in range(num_instructions)]
        episodes.append(R2REpisode(pid, scan, vp_path, r.trajectory[0][1], distance, instructions))
    return episodes


# --- lingonav episodes ---------------------------------------------------------------------
#: Extra record key where lingonav keeps what the R2R format has no field for (episode ids,
#: split). R2R codebases copy or ignore unknown keys, so the files stay readable by them.
LINGONAV_KEY = "lingonav"


def vln_episodes_from_r2r(episodes: Iterable[R2REpisode], *, split: str = "train") -> list[VLNEpisode]:
    """One :class:`VLNEpisode` per instruction, with ``scene_id`` = the scan.

    ``episode_id`` is the ``instr_id`` (``"<path_id>_<k>"``) unless the record carries
    lingonav's own ids (files written by :func:`r2r_from_vln_episodes`); a path without
    instructions gives one episode with an empty instruction.
    """
    from lingonav.tasks.episode import VLNEpisode

    out: list[VLNEpisode] = []
    for e in episodes:
        meta = e.extra.get(LINGONAV_KEY) if isinstance(e.extra.get(LINGONAV_KEY), dict) else {}
        ids = meta.get("episode_ids") if isinstance(meta.get("episode_ids"), list) else None
        texts = e.instructions or [""]
        for k, text in enumerate(texts):
            eid = str(ids[k]) if ids is not None and k < len(ids) else f"{e.path_id}_{k}"
            out.append(
                VLNEpisode(
                    episode_id=eid, scene_id=str(meta.get("scene_id", e.scan)), split=str(meta.get("split", split)),
                    start_node=e.path[0], start_heading=e.heading, path=list(e.path),
                    instruction=text, distance=e.distance,
                )
            )
    return out


def r2r_from_vln_episodes(
    episodes: Iterable[VLNEpisode], *, first_path_id: int = 0, scan_of: Mapping[str, str] | None = None
) -> list[R2REpisode]:
    """R2R records of lingonav graph episodes: one path per episode, ``path_id`` counting up.

    ``scan_of`` renames scene ids to scan ids (identity by default). The record's
    ``lingonav`` key keeps the episode id, scene id and split so that
    :func:`vln_episodes_from_r2r` gives back equal episodes.
    """
    out = []
    for k, e in enumerate(episodes):
        out.append(
            R2REpisode(
                path_id=first_path_id + k, scan=(scan_of or {}).get(e.scene_id, e.scene_id), path=list(e.path), heading=float(e.start_heading),
                distance=float(e.distance), instructions=[e.instruction],
                extra={LINGONAV_KEY: {"episode_ids": [e.episode_id], "scene_id": e.scene_id, "split": e.split}},
            )
        )
    return out
