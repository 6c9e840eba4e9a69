"""Touchdown / map2seq street graphs and route files.

Graph files (the ``graph/`` folder of the Touchdown release, also used by map2seq):

* ``nodes.txt``: one panorama per line, ``panoid,pano_yaw_angle,lat,lng`` (yaw in degrees);
* ``links.txt``: one directed link per line, ``start_panoid,heading,end_panoid`` (heading in
  degrees, clockwise from north).

:func:`load_touchdown_graph` turns them into a :class:`~lingonav.world.navgraph.NavGraph`
with positions in metres from an **equirectangular projection around the mean latitude and
longitude** of the nodes: ``x = R cos(lat0) (lng - lng0)``, ``y = R (lat - lat0)`` (angles in
radians, ``R`` = 6,371,008.8 m, the IUGG mean Earth radius), ``z = 0``; x east, y north as
everywhere in lingonav. Over a city (a few km) the error against geodesic distances is well
under 0.1%. Edge weights are the projected Euclidean lengths. Each link's own heading and each
node's yaw are kept in ``graph.meta`` (``"link_headings"``, ``"yaw"``;
:meth:`~lingonav.world.navgraph.NavGraph.link_headings` gives the per-node table). The link
headings are not the bearings between the projected positions (on the real Manhattan graph they
differ by more than 45 degrees on over a thousand links): GraphSim's heading mode navigates by
them, with Touchdown's own rules, on graphs read here (``heading_rule="touchdown"``).

Route files (Touchdown ``train.json`` / ``dev.json`` / ``test.json``): JSON Lines, one route
per line, with ``route_panoids`` (the panorama ids from start to end), ``navigation_text``,
``start_heading`` (degrees), optional ``end_heading``, ``route_id`` and ``city``. A whole-file
JSON list of the same objects is accepted too. Touchdown-derived files such as manh50 carry only
``route_panoids``, ``navigation_text``, ``start_pano`` and ``end_pano``: without
``start_heading`` the start heading is **derived from the first link**, the heading in
``links.txt`` of the link from the first panorama to the next different one on the route (so
the graph is needed), and ``start_pano`` / ``end_pano``, when present, must be the route's
first and last panoramas. :func:`load_touchdown_routes` returns
:class:`~lingonav.tasks.street.StreetEpisode` s (the text is the whole instruction: real
instructions are not split into parts) and, given the graph, checks every panorama and link.
"""

from __future__ import annotations

import json
import math
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import FormatError
from lingonav.tasks.street import StreetEpisode
from lingonav.world.navgraph import NavGraph

__all__ = [
    "EARTH_RADIUS_M",
    "load_touchdown_graph",
    "load_touchdown_routes",
    "project_equirectangular",
    "write_touchdown_graph",
]

#: IUGG mean Earth radius in metres.
EARTH_RADIUS_M = 6_371_008.8


def project_equirectangular(lat: np.ndarray, lng: np.ndarray, lat0: float | None = None, lng0: float | None = None) -> np.ndarray:
    """``(N, 2)`` metres ``(x east, y north)`` of degrees ``lat``/``lng`` around ``(lat0, lng0)``
    (default: their mean), equirectangular projection (see the module docstring)."""
    la = np.radians(np.asarray(lat, dtype=np.float64))
    lo = np.radians(np.asarray(lng, dtype=np.float64))
    la0 = float(la.mean()) if lat0 is None else math.radians(lat0)
    lo0 = float(lo.mean()) if lng0 is None else math.radians(lng0)
    x = EARTH_RADIUS_M * math.cos(la0) * (lo - lo0)
    y = EARTH_RADIUS_M * (la - la0)
    return np.stack([x, y], axis=1)


def _lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise FormatError("file not found", path=path) from None


def load_touchdown_graph(nodes_path: str | PathLike[str], links_path: str | PathLike[str]) -> NavGraph:
    """Read ``nodes.txt`` and ``links.txt`` into a NavGraph (see the module docstring).

    Raises:
        FormatError: naming the file, the line (1-based record) and the field, for a line
            with the wrong number of columns, a non-numeric value, a duplicate panorama, or a
            link to an unknown panorama.
    """
    npath, lpath = Path(nodes_path), Path(links_path)
    ids: list[str] = []
    yaw: list[float] = []
    lat: list[float] = []
    lng: list[float] = []
    seen: set[str] = set()
    for k, line in enumerate(_lines(npath), 1):
        if not line.strip():
            continue
        cols = line.strip().split(",")
        if len(cols) != 4:
            raise FormatError(f"expected 4 columns panoid,yaw,lat,lng, got {len(cols)}", path=npath, record=k)
        pid = cols[0]
        if pid in seen:
            raise FormatError(f"duplicate panorama {pid!r}", path=npath, record=k, field="panoid")
        for name, v, out in (("pano_yaw_angle", cols[1], yaw), ("lat", cols[2], lat), ("lng", cols[3], lng)):
            try:
                out.append(float(v))
            except ValueError:
                raise FormatError(f"not a number: {v!r}", path=npath, record=k, field=name) from None
        seen.add(pid)
        ids.append(pid)
    if not ids:
        raise FormatError("no nodes", path=npath)
    index = {p: i for i, p in enumerate(ids)}
    edges: list[tuple[int, int]] = []
    headings: list[float] = []
    for k, line in enumerate(_lines(lpath), 1):
        if not line.strip():
            continue
        cols = line.strip().split(",")
        if len(cols) != 3:
            raise FormatError(f"expected 3 columns start_panoid,heading,end_panoid, got {len(cols)}", path=lpath, record=k)
        a, h, b = cols
        for name, p in (("start_panoid", a), ("end_panoid", b)):
            if p not in index:
                raise FormatError(f"unknown panorama {p!r}", path=lpath, record=k, field=name, hint="every link end must be in nodes.txt")
        try:
            headings.append(float(h))
        except ValueError:
            raise FormatError(f"not a number: {h!r}", path=lpath, record=k, field="heading") from None
        edges.append((index[a], index[b]))
    xy = project_equirectangular(np.asarray(lat), np.asarray(lng))
    pos = np.zeros((len(ids), 3))
    pos[:, :2] = xy
    meta: dict[str, Any] = {
        "source": str(npath.parent),
        "kind": "street",
        "projection": "equirectangular",
        "lat0": float(np.mean(lat)),
        "lng0": float(np.mean(lng)),
        "yaw": yaw,
        "link_headings": [[ids[a], ids[b], h] for (a, b), h in zip(edges, headings)],
    }
    return NavGraph(ids, pos, edges, meta=meta)


def write_touchdown_graph(graph: NavGraph, directory: str | PathLike[str], lat0: float = 40.7484, lng0: float = -73.9857) -> tuple[Path, Path]:
    """Write ``graph`` as ``nodes.txt`` / ``links.txt`` (inverse projection around
    ``(lat0, lng0)``, yaw 0, integer link headings), e.g. to export a procedural city region."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    x, y = graph.positions[:, 0], graph.positions[:, 1]
    lat = lat0 + np.degrees(y / EARTH_RADIUS_M)
    lng = lng0 + np.degrees(x / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    nodes = d / "nodes.txt"
    links = d / "links.txt"
    nodes.write_text("".join(f"{n},0,{a:.7f},{b:.7f}\n" for n, a, b in zip(graph.node_ids, lat, lng)), encoding="utf-8")
    rows = []
    for i, j in graph.edge_list().tolist():
        dx, dy = graph.positions[j, :2] - graph.positions[i, :2]
        h = int(round(math.degrees(math.atan2(dx, dy)))) % 360
        rows.append(f"{graph.node_ids[i]},{h},{graph.node_ids[j]}\n")
    links.write_text("".join(rows), encoding="utf-8")
    return nodes, links


def _records(path: Path) -> list[tuple[int, Any]]:
    text = path.read_text(encoding="utf-8") if path.exists() else None
    if text is None:
        raise FormatError("file not found", path=path)
    stripped = text.lstrip()
    if stripped.startswith("["):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise FormatError(f"invalid JSON ({e.msg}, line {e.lineno})", path=path) from None
        return list(enumerate(data, 1))
    out = []
    for k, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            out.append((k, json.loads(line)))
        except json.JSONDecodeError as e:
            raise FormatError(f"invalid JSON ({e.msg})", path=path, record=k) from None
    return out


def _first_link_heading(graph: NavGraph | None, route: list[str], path: Path, record: int) -> float:
    """Radians in ``[0, 2 pi)`` of the route's first link (see :func:`load_touchdown_routes`)."""
    if graph is None:
        raise FormatError(
            "missing field", path=path, record=record, field="start_heading",
            hint="pass the graph to derive the start heading from the route's first link",
        )  # fmt: skip
    a = route[0]
    b = next((x for x in route[1:] if x != a), None)
    if b is None:
        raise FormatError(
            "missing field, and a route of one panorama has no first link to derive it from",
            path=path, record=record, field="start_heading",
        )  # fmt: skip
    i, j = graph.index(a), graph.index(b)
    links = graph.link_headings()
    if links is not None:
        heads, targets = links.of(i)
        hit = np.flatnonzero(targets == j)
        if len(hit):
            return math.radians(float(heads[hit[0]])) % (2 * math.pi)
        for x, y, h in graph.meta["link_headings"]:  # the line's heading was overridden by a later line
            if x == a and y == b:
                return math.radians(float(h)) % (2 * math.pi)
    d = graph.positions[j] - graph.positions[i]
    return math.atan2(float(d[0]), float(d[1])) % (2 * math.pi)


def load_touchdown_routes(path: str | PathLike[str], graph: NavGraph | None = None, *, split: str | None = None, scene_id: str = "touchdown") -> list[StreetEpisode]:
    """Read a Touchdown route file into StreetEpisodes (see the module docstring).

    ``split`` defaults to the file's stem (``train``, ``dev``, ``test``). With ``graph`` every
    panorama must be a node and consecutive panoramas must be linked. Records are numbered
    by line (JSON Lines) or by position (a JSON list), from 1.

    A record without ``start_heading`` (manh50 and other Touchdown-derived files) starts facing
    along its first link: the heading that ``links.txt`` gives the link from ``route_panoids[0]``
    to the next different panorama of the route (the first heading of the start node's link
    table that leads there, see :meth:`~lingonav.world.navgraph.NavGraph.link_headings`; on a
    graph that carries no link headings, the bearing between the two positions). This needs
    ``graph``; ``start_pano`` / ``end_pano``, when given, must equal the route's ends.

    Raises:
        FormatError: naming the file, the record and the field: a missing or mistyped field,
            a panorama or link not in the graph, no ``start_heading`` and no graph (or a route
            of one panorama), ``start_pano`` / ``end_pano`` not the route's ends.
    """
    p = Path(path)
    split = p.stem if split is None else split
    eps: list[StreetEpisode] = []
    for k, rec in _records(p):
        if not isinstance(rec, dict):
            raise FormatError("expected a JSON object", path=p, record=k)
        for name in ("route_panoids", "navigation_text"):
            if name not in rec:
                raise FormatError("missing field", path=p, record=k, field=name)
        route = rec["route_panoids"]
        if not isinstance(route, list) or not route or not all(isinstance(x, str) for x in route):
            raise FormatError("expected a non-empty list of panorama ids", path=p, record=k, field="route_panoids")
        if not isinstance(rec["navigation_text"], str):
            raise FormatError("expected a string", path=p, record=k, field="navigation_text")
        for name, want in (("start_pano", route[0]), ("end_pano", route[-1])):
            if name in rec and rec[name] != want:
                raise FormatError(
                    f"{rec[name]!r} is not the route's {'first' if name == 'start_pano' else 'last'} panorama {want!r}",
                    path=p, record=k, field=name,
                )  # fmt: skip
        distance = 0.0
        if graph is not None:
            for pid in route:
                if pid not in graph:
                    raise FormatError(f"panorama {pid!r} is not in the graph", path=p, record=k, field="route_panoids")
            for a, b in zip(route[:-1], route[1:]):
                if a != b and b not in graph.neighbors(a):
                    raise FormatError(f"{a!r} -> {b!r} is not a link of the graph", path=p, record=k, field="route_panoids")
            distance = graph.path_length(route)
        if "start_heading" in rec:
            try:
                heading = math.radians(float(rec["start_heading"])) % (2 * math.pi)
            except (TypeError, ValueError):
                raise FormatError(f"not a number: {rec['start_heading']!r}", path=p, record=k, field="start_heading") from None
        else:
            heading = _first_link_heading(graph, route, p, k)
        eps.append(
            StreetEpisode(
                episode_id=str(rec.get("route_id", k)), scene_id=str(rec.get("city", scene_id)) if graph is None else scene_id,
                split=split, start_node=route[0], start_heading=heading, path=list(route),
                instruction=rec["navigation_text"], distance=distance, city=str(rec.get("city", "")),
                route_text=rec["navigation_text"],
            )
        )  # fmt: skip
    return eps
