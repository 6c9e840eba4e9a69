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
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.datasets.formats.records import Skipped, parse_records
from lingonav.datasets.formats.records import read_json
from lingonav.errors import FormatError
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
    seen: dict[int, int] = {}
    known = {"distance", "scan", "path_id", "path", "heading", "instructions"}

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


def parse_r2r_results(data: Any, *, source: str = "<memory>") -> list[R2RResult]:
    """Validate parsed R2R results JSON and return :class:`R2RResult` objects.

    Each record needs ``instr_id`` (``"<path_id>_<k>"``) and a non-empty ``trajectory`` of
    ``[viewpoint_id, heading, elevation]`` steps. A repeated ``instr_id`` is an error:
    which of the two trajectories counts would otherwise be arbitrary.
    """
    if not isinstance(data, list):
        raise FormatError("expected a JSON array of results", path=source)
    results: list[R2RResult] = []
    seen: dict[str, int] = {}
    for k, item in enumerate(data):
        if not isinstance(item, dict):
            raise FormatError("expected an object", path=source, record=k)
        for key in ("instr_id", "trajectory"):
            if key not in item:
                raise FormatError("missing field", path=source, record=k, field=key)
        iid = item["instr_id"]
        if not isinstance(iid, str):
            raise FormatError(f"expected a string, got {iid!r}", path=source, record=k, field="instr_id")
        try:
            parse_instr_id(iid)
        except ValueError as e:
            raise FormatError(str(e), path=source, record=k, field="instr_id") from None
        if iid in seen:
            raise FormatError(f"duplicate instr_id {iid!r} (first at record {seen[iid]})", path=source, record=k, field="instr_id")
        seen[iid] = k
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
    return parse_r2r_episodes(_read_json(p), source=str(p), skip_bad=skip_bad, skipped=skipped)


def load_r2r_results(path: str | PathLike[str]) -> list[R2RResult]:
    """Read an R2R results (submission) file (optionally ``.gz``)."""
    p = Path(path)
    return parse_r2r_results(_read_json(p), source=str(p))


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
    graphs: Mapping[str, NavGraph],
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
