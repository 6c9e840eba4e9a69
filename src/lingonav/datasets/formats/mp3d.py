"""Matterport3D connectivity graphs (the Matterport3DSimulator ``connectivity/*.json`` files).

Each file is a JSON array with one entry per viewpoint: ``image_id``, ``pose`` (4x4 row-major,
z-up; the position is ``pose[3], pose[7], pose[11]``), ``included``, ``visible`` and
``unobstructed`` (boolean lists indexed like the array) and ``height``. Navigable edges are
the ``unobstructed`` pairs between ``included`` viewpoints, weighted by the Euclidean distance
between their positions, exactly as the R2R tools build their graphs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from itertools import chain, pairwise
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lingonav.datasets.formats.records import read_json
from lingonav.errors import FormatError

if TYPE_CHECKING:  # NavGraph and Scene load numba and SciPy: imported where a graph is built
    from lingonav.world.navgraph import NavGraph
    from lingonav.world.scene import Scene


_read_json = read_json  # the one gzip-aware reader (datasets.formats.records)


@dataclass
class Connectivity:
    """A connectivity file as plain arrays: what :class:`~lingonav.world.navgraph.NavGraph` is built from.

    Attributes:
        node_ids: the ``included`` viewpoints, in file order.
        positions: ``(N, 3)`` pose translations ``pose[3], pose[7], pose[11]`` in metres.
        edges: ``(E, 2)`` directed index pairs, both directions of every ``unobstructed``
            pair between included viewpoints, sorted, without self-loops.
        meta: ``source``, ``scan`` and ``format``, as the graph's ``meta``.
    """

    node_ids: list[str]
    positions: np.ndarray
    edges: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.node_ids)

    def edge_lengths(self) -> np.ndarray:
        """Euclidean length of every edge, computed as :class:`NavGraph` computes its weights
        (``numpy.linalg.norm`` of the position difference, floored at 1e-9 m), so the same numbers."""
        if not len(self.edges):
            return np.zeros(0)
        w = np.linalg.norm(self.positions[self.edges[:, 0]] - self.positions[self.edges[:, 1]], axis=1)
        return np.maximum(w, 1e-9)

    @cached_property
    def _edge_lookup(self) -> tuple[dict[str, int], dict[tuple[int, int], float]]:
        index = {v: i for i, v in enumerate(self.node_ids)}
        return index, dict(zip(map(tuple, self.edges.tolist()), self.edge_lengths().tolist()))

    def path_length(self, path: list[str]) -> float:
        """Length in metres of a walk of viewpoint ids, as :meth:`NavGraph.path_length` sums it
        (the same edge lengths in the same order, turns in place adding nothing).

        Raises:
            ValueError: consecutive viewpoints that are not joined by an edge (or an unknown id).
        """
        index, lengths = self._edge_lookup
        total = 0.0
        for a, b in pairwise(path):
            if a == b:
                continue
            w = lengths.get((index.get(a, -1), index.get(b, -1)))
            if w is None:
                raise ValueError(f"{a!r} -> {b!r} is not an edge")
            total += w
        return total

    def to_navgraph(self) -> NavGraph:
        """The :class:`NavGraph` of these arrays (imports numba and SciPy)."""
        from lingonav.world.navgraph import NavGraph

        return NavGraph(self.node_ids, self.positions, self.edges, meta=dict(self.meta))


def _parse_viewpoints_fast(data: list[Any]) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray] | None:
    """``(ids, positions, included, unobstructed)`` with whole-file checks, or ``None`` when any
    check fails (the record-by-record parser then names the first bad record and field)."""
    n = len(data)
    if set(map(type, data)) != {dict}:
        return None
    try:
        ids = [item["image_id"] for item in data]
        poses = [item["pose"] for item in data]
        included = [item["included"] for item in data]
        rows = [item["unobstructed"] for item in data]
    except KeyError:
        return None
    if (set(map(type, ids)) != {str} or set(map(type, poses)) != {list} or set(map(len, poses)) != {16}
            or set(map(type, rows)) != {list} or set(map(len, rows)) != {n}):
        return None
    try:
        pos = np.array([(p[3], p[7], p[11]) for p in poses], dtype=np.float64).reshape(n, 3)
    except (TypeError, ValueError):
        return None
    if not np.all(np.isfinite(pos)):
        return None
    inc = np.array([bool(v) for v in included], dtype=bool)
    # fromiter(dtype=bool) takes each value's truth, as bool(v) does in the record-by-record parser.
    return ids, pos, inc, np.fromiter(chain.from_iterable(rows), dtype=bool, count=n * n).reshape(n, n)


def _parse_viewpoints(data: list[Any], source: str) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Record by record, raising :class:`FormatError` at the first bad record and field."""
    n = len(data)
    ids: list[str] = []
    pos = np.zeros((n, 3))
    included = np.zeros(n, dtype=bool)
    unob = np.zeros((n, n), dtype=bool)
    for k, item in enumerate(data):
        if not isinstance(item, dict):
            raise FormatError("expected an object", path=source, record=k)
        for key in ("image_id", "pose", "included", "unobstructed"):
            if key not in item:
                raise FormatError("missing field", path=source, record=k, field=key)
        if not isinstance(item["image_id"], str):
            raise FormatError("expected a string", path=source, record=k, field="image_id")
        pose = item["pose"]
        if not isinstance(pose, list) or len(pose) != 16:
            raise FormatError("expected 16 numbers (4x4 row-major)", path=source, record=k, field="pose")
        try:
            pos[k] = [float(pose[3]), float(pose[7]), float(pose[11])]
        except (TypeError, ValueError):
            raise FormatError("pose entries must be numbers", path=source, record=k, field="pose") from None
        if not np.all(np.isfinite(pos[k])):
            raise FormatError("pose translation is not finite", path=source, record=k, field="pose")
        row = item["unobstructed"]
        if not isinstance(row, list) or len(row) != n:
            raise FormatError(f"expected {n} booleans, one per viewpoint", path=source, record=k, field="unobstructed")
        unob[k] = [bool(v) for v in row]
        included[k] = bool(item["included"])
        ids.append(item["image_id"])
    return ids, pos, included, unob


def parse_connectivity_arrays(data: Any, *, source: str = "<memory>", scan: str | None = None) -> Connectivity:
    """Validate the parsed content of a connectivity file into :class:`Connectivity` arrays.

    Only NumPy is needed (no graph library): the evaluation reads files this way. A
    well-formed file is checked as a whole (types, lengths, finite poses) and converted in
    NumPy; a file that fails any check is parsed record by record to name the problem.

    Raises:
        FormatError: naming ``source``, the record index and the field when an entry is
            malformed (missing field, wrong length, asymmetric ``unobstructed``).
    """
    if not isinstance(data, list) or not data:
        raise FormatError("expected a non-empty JSON array of viewpoints", path=source)
    n = len(data)
    ids, pos, included, unob = _parse_viewpoints_fast(data) or _parse_viewpoints(data, source)
    if len(set(ids)) != n:
        dup = next(i for i in ids if ids.count(i) > 1)
        raise FormatError(f"duplicate viewpoint {dup!r}", path=source, field="image_id")
    mask = np.outer(included, included)
    both = unob & mask
    asym = np.argwhere(both != both.T)
    if len(asym):
        i, j = asym[0]
        raise FormatError(
            f"asymmetric 'unobstructed': {ids[i]} -> {ids[j]} is {bool(both[i, j])} but the reverse is {bool(both[j, i])}",
            path=source,
            record=int(i),
            field="unobstructed",
        )
    np.fill_diagonal(both, False)  # a viewpoint is no edge to itself (NavGraph drops self-loops too)
    keep = np.flatnonzero(included)
    remap = -np.ones(n, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    ii, jj = np.nonzero(both)
    edges = np.stack([remap[ii], remap[jj]], axis=1)
    return Connectivity([ids[k] for k in keep], pos[keep], edges,
                        meta={"source": source, "scan": scan, "format": "mp3d_connectivity"})


def parse_connectivity(data: Any, *, source: str = "<memory>", scan: str | None = None) -> NavGraph:
    """Build a :class:`NavGraph` from the parsed content of a connectivity file.

    Raises:
        FormatError: naming ``source``, the record index and the field when an entry is
            malformed (missing field, wrong length, asymmetric ``unobstructed``).
    """
    return parse_connectivity_arrays(data, source=source, scan=scan).to_navgraph()


def _scan_of(p: Path) -> str:
    return p.name.removesuffix("_connectivity.json") if p.name.endswith("_connectivity.json") else p.stem


def _connectivity_files(directory: str | PathLike[str], scans: list[str] | None) -> list[Path]:
    d = Path(directory)
    if not d.is_dir():
        raise FormatError("not a directory of connectivity files", path=d)
    if scans is None:
        files = sorted(d.glob("*_connectivity.json"))
        if not files:
            raise FormatError("no *_connectivity.json files here", path=d)
        return files
    return [d / f"{s}_connectivity.json" for s in scans]


def load_connectivity_arrays(path: str | PathLike[str]) -> Connectivity:
    """Read one ``<scan>_connectivity.json`` file as :class:`Connectivity` arrays (NumPy only)."""
    p = Path(path)
    return parse_connectivity_arrays(_read_json(p), source=str(p), scan=_scan_of(p))


def load_connectivity(path: str | PathLike[str]) -> NavGraph:
    """Load one ``<scan>_connectivity.json`` file as a :class:`NavGraph`.

    Only ``included`` viewpoints become nodes; edges are the ``unobstructed`` pairs, weighted
    by the Euclidean distance of the pose translations.
    """
    return load_connectivity_arrays(path).to_navgraph()


def load_connectivity_arrays_dir(directory: str | PathLike[str], scans: list[str] | None = None) -> dict[str, Connectivity]:
    """:func:`load_connectivity_arrays` of every ``*_connectivity.json`` in ``directory`` (or just ``scans``)."""
    return {f.name.removesuffix("_connectivity.json"): load_connectivity_arrays(f) for f in _connectivity_files(directory, scans)}


def load_connectivity_dir(directory: str | PathLike[str], scans: list[str] | None = None) -> dict[str, NavGraph]:
    """Load every ``*_connectivity.json`` in ``directory`` (or just ``scans``), keyed by scan id."""
    return {f.name.removesuffix("_connectivity.json"): load_connectivity(f) for f in _connectivity_files(directory, scans)}


# --- graphs as scenes, and writing connectivity files -------------------------------------
def scene_from_graph(graph: NavGraph, scene_id: str | None = None) -> Scene:
    """A graph-only :class:`Scene` (empty grids) so graph tasks run on a real scan.

    ``GraphTaskBatch`` and ``GraphSim`` only need ``scene.navgraph``; the grids of a
    Matterport3D house are not part of the connectivity data.
    """
    from lingonav.world.scene import Scene

    sid = scene_id or graph.meta.get("scan") or "scan"
    return Scene(
        id=str(sid), kind="mp3d", resolution=1.0, origin=(0.0, 0.0),
        occupancy=np.zeros((0, 0), dtype=np.uint8), room_ids=np.zeros((0, 0), dtype=np.int16),
        navgraph=graph, meta={"source": graph.meta.get("source")},
    )


def connectivity_records(
    graph: NavGraph, *, visible: np.ndarray | None = None, floor_height: float = 0.0
) -> list[dict[str, Any]]:
    """The connectivity-file entries of ``graph`` (every node ``included``).

    ``pose`` is the identity rotation with the node position as translation (``pose[3]``,
    ``pose[7]``, ``pose[11]``); ``height`` is the camera height above ``floor_height``;
    ``unobstructed`` marks the graph's edges (made symmetric, as the format requires);
    ``visible`` is the given ``(N, N)`` line-of-sight matrix, or ``unobstructed`` when ``None``.
    """
    n = len(graph)
    adj = graph.adjacency.toarray() > 0
    unob = adj | adj.T
    vis = unob.copy() if visible is None else np.asarray(visible, dtype=bool).reshape(n, n)
    out = []
    for i, nid in enumerate(graph.node_ids):
        x, y, z = (float(v) for v in graph.positions[i])
        pose = [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0]
        out.append({
            "image_id": nid, "pose": pose, "included": True,
            "visible": [bool(v) for v in vis[i]], "unobstructed": [bool(v) for v in unob[i]],
            "height": z - float(floor_height),
        })
    return out


def write_connectivity(
    graph: NavGraph, path: str | PathLike[str], *, visible: np.ndarray | None = None, floor_height: float = 0.0
) -> Path:
    """Write ``graph`` as a Matterport3D ``<scan>_connectivity.json`` (readable by R2R tools)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    records = connectivity_records(graph, visible=visible, floor_height=floor_height)
    p.write_text(json.dumps(records, separators=(",", ":")) + "\n", encoding="utf-8")
    return p
