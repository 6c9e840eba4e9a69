"""Matterport3D connectivity graphs (the Matterport3DSimulator ``connectivity/*.json`` files).

Each file is a JSON array with one entry per viewpoint: ``image_id``, ``pose`` (4x4 row-major,
z-up; the position is ``pose[3], pose[7], pose[11]``), ``included``, ``visible`` and
``unobstructed`` (boolean lists indexed like the array) and ``height``. Navigable edges are
the ``unobstructed`` pairs between ``included`` viewpoints, weighted by the Euclidean distance
between their positions, exactly as the R2R tools build their graphs.
"""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.datasets.formats.records import read_json
from lingonav.errors import FormatError
from lingonav.world.navgraph import NavGraph
from lingonav.world.scene import Scene


_read_json = read_json  # the one gzip-aware reader (datasets.formats.records)


def parse_connectivity(data: Any, *, source: str = "<memory>", scan: str | None = None) -> NavGraph:
    """Build a :class:`NavGraph` from the parsed content of a connectivity file.

    Raises:
        FormatError: naming ``source``, the record index and the field when an entry is
            malformed (missing field, wrong length, asymmetric ``unobstructed``).
    """
    if not isinstance(data, list) or not data:
        raise FormatError("expected a non-empty JSON array of viewpoints", path=source)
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
    keep = np.flatnonzero(included)
    remap = -np.ones(n, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    ii, jj = np.nonzero(both)
    edges = np.stack([remap[ii], remap[jj]], axis=1)
    return NavGraph(
        [ids[k] for k in keep],
        pos[keep],
        edges,
        meta={"source": source, "scan": scan, "format": "mp3d_connectivity"},
    )


def load_connectivity(path: str | PathLike[str]) -> NavGraph:
    """Load one ``<scan>_connectivity.json`` file as a :class:`NavGraph`.

    Only ``included`` viewpoints become nodes; edges are the ``unobstructed`` pairs, weighted
    by the Euclidean distance of the pose translations.
    """
    p = Path(path)
    scan = p.name.removesuffix("_connectivity.json") if p.name.endswith("_connectivity.json") else p.stem
    return parse_connectivity(_read_json(p), source=str(p), scan=scan)


def load_connectivity_dir(directory: str | PathLike[str], scans: list[str] | None = None) -> dict[str, NavGraph]:
    """Load every ``*_connectivity.json`` in ``directory`` (or just ``scans``), keyed by scan id."""
    d = Path(directory)
    if not d.is_dir():
        raise FormatError("not a directory of connectivity files", path=d)
    if scans is None:
        files = sorted(d.glob("*_connectivity.json"))
        if not files:
            raise FormatError("no *_connectivity.json files here", path=d)
    else:
        files = [d / f"{s}_connectivity.json" for s in scans]
    return {f.name.removesuffix("_connectivity.json"): load_connectivity(f) for f in files}


# --- graphs as scenes, and writing connectivity files -------------------------------------
def scene_from_graph(graph: NavGraph, scene_id: str | None = None) -> Scene:
    """A graph-only :class:`Scene` (empty grids) so graph tasks run on a real scan.

    ``GraphTaskBatch`` and ``GraphSim`` only need ``scene.navgraph``; the grids of a
    Matterport3D house are not part of the connectivity data.
    """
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
