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

The real graph (lil-lab/touchdown, ``graph/`` at commit 2ad8ef2, CC BY 4.0; checked with this
loader): 29,641 panoramas and 61,319 links, one strongly connected component, integer yaw and
link headings in 0-359; no duplicate link and no repeated (start, heading); 3 one-way links;
214 dead ends (one link, which Touchdown's navigator never enters) and 870 / 496 / 5 nodes with
4 / 3 / 5 links (28,056 have 2); a link and its reverse are always exactly 180 degrees apart;
median link 10.0 m, 603 links shorter than 0.5 m (two panoramas at one spot, typically a
junction panorama and the first panorama of a cross street), where the position bearing means
nothing and GraphSim's candidate mode takes the link heading instead (see
:mod:`lingonav.sim.graph_sim`). ``pano_yaw_angle`` is the panorama's own yaw (where its image
centre faces, degrees clockwise from north); navigation does not use it.
:func:`graph_summary` computes these counts for any graph read here.

Routes on a loaded graph: :func:`sample_touchdown_routes` samples shortest routes of
Touchdown's length (about 35 panoramas) that Touchdown's navigator can execute, with
directions written without street names
(:func:`~lingonav.language.route_instructions.describe_unnamed_route`);
:func:`touchdown_actions` gives a route's actions under Touchdown's own FORWARD / LEFT / RIGHT
rules (GraphSim's heading mode, ``heading_rule="touchdown"``, replays them).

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
import zlib
from collections import Counter
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import FormatError, OptionError
from lingonav.language.route_instructions import PARTS
from lingonav.tasks.street import StreetEpisode
from lingonav.world.navgraph import NavGraph

__all__ = [
    "EARTH_RADIUS_M",
    "TOUCHDOWN_ACTIONS",
    "graph_summary",
    "load_touchdown_graph",
    "load_touchdown_routes",
    "project_equirectangular",
    "sample_touchdown_routes",
    "touchdown_actions",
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
        return path.read_text(encoding="utf-8-sig").splitlines()  # utf-8-sig: a byte-order mark is not part of the first id
    except FileNotFoundError:
        raise FormatError("file not found", path=path) from None
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text (byte {e.start})", path=path) from None


def _number(v: str, path: Path, k: int, name: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    """``float(v)``, finite and in ``[lo, hi]``, else a FormatError naming file, line and field."""
    try:
        x = float(v)
    except ValueError:
        raise FormatError(f"not a number: {v!r}", path=path, record=k, field=name) from None
    if not math.isfinite(x) or not lo <= x <= hi:
        raise FormatError(f"{v!r} is not a finite number in [{lo:g}, {hi:g}]", path=path, record=k, field=name)
    return x


def load_touchdown_graph(nodes_path: str | PathLike[str], links_path: str | PathLike[str]) -> NavGraph:
    """Read ``nodes.txt`` and ``links.txt`` into a NavGraph (see the module docstring).

    Columns are split on commas and stripped of spaces; blank lines are skipped; a byte-order
    mark is ignored. ``record`` in an error is the 1-based line number of the file.

    Raises:
        FormatError: naming the file, the line (1-based record) and the field, for a line
            with the wrong number of columns, an empty panorama id, a value that is not a
            finite number (latitude outside [-90, 90], longitude outside [-180, 180]), a
            duplicate panorama, or a link to an unknown panorama.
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
        cols = [c.strip() for c in line.strip().split(",")]
        if len(cols) != 4:
            raise FormatError(f"expected 4 columns panoid,pano_yaw_angle,lat,lng, got {len(cols)}", path=npath, record=k)
        pid = cols[0]
        if not pid:
            raise FormatError("empty panorama id", path=npath, record=k, field="panoid")
        if pid in seen:
            raise FormatError(f"duplicate panorama {pid!r}", path=npath, record=k, field="panoid")
        yaw.append(_number(cols[1], npath, k, "pano_yaw_angle"))
        lat.append(_number(cols[2], npath, k, "lat", -90.0, 90.0))
        lng.append(_number(cols[3], npath, k, "lng", -180.0, 180.0))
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
        cols = [c.strip() for c in line.strip().split(",")]
        if len(cols) != 3:
            raise FormatError(f"expected 3 columns start_panoid,heading,end_panoid, got {len(cols)}", path=lpath, record=k)
        a, h, b = cols
        for name, p in (("start_panoid", a), ("end_panoid", b)):
            if p not in index:
                raise FormatError(f"unknown panorama {p!r}", path=lpath, record=k, field=name, hint="every link end must be in nodes.txt")
        headings.append(_number(h, lpath, k, "heading"))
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


# --------------------------------------------------------------------------------------------
# The graph's shape, routes sampled on it, and Touchdown's actions along them
# --------------------------------------------------------------------------------------------
def _link_counts(graph: NavGraph) -> np.ndarray:
    """Distinct link headings per node (Touchdown's ``len(node.neighbors)``), else out-degree."""
    links = graph.link_headings()
    if links is None:
        return np.diff(graph.adjacency.indptr).astype(np.int64)
    return np.diff(links.indptr).astype(np.int64)


def graph_summary(graph: NavGraph) -> dict[str, Any]:
    """Counts that describe a street graph read by :func:`load_touchdown_graph`: ``nodes``,
    ``links`` (directed), ``one_way_links`` (no reverse), ``strong_components`` /
    ``largest_component``, ``links_per_node`` (how many nodes have each number of link
    headings), ``dead_ends`` (fewer than 2: Touchdown's navigator will not enter them),
    ``link_length_m`` (median, 5th / 95th percentile, max), ``links_under_0_5m``, and
    ``extent_m`` (east-west, north-south)."""
    from scipy.sparse.csgraph import connected_components

    adj = graph.adjacency
    e = graph.edge_list()
    pairs = set(map(tuple, e.tolist()))
    one_way = sum(1 for a, b in pairs if (b, a) not in pairs)
    ncomp, lab = connected_components(adj, directed=True, connection="strong")
    counts = _link_counts(graph)
    length = np.linalg.norm(graph.positions[e[:, 0], :2] - graph.positions[e[:, 1], :2], axis=1) if len(e) else np.zeros(1)
    xy = graph.positions[:, :2]
    n_links = len(graph.meta["link_headings"]) if graph.meta.get("link_headings") else int(graph.num_edges)
    return {
        "nodes": len(graph),
        "links": n_links,
        "edges": int(graph.num_edges),
        "one_way_links": int(one_way),
        "strong_components": int(ncomp),
        "largest_component": int(np.bincount(lab).max()),
        "links_per_node": {str(k): int(v) for k, v in sorted(Counter(counts.tolist()).items())},
        "dead_ends": int((counts < 2).sum()),
        "link_length_m": {"median": float(np.median(length)), "p5": float(np.percentile(length, 5)),
                          "p95": float(np.percentile(length, 95)), "max": float(length.max())},  # fmt: skip
        "links_under_0_5m": int((length < 0.5).sum()),
        "extent_m": [float(np.ptp(xy[:, 0])), float(np.ptp(xy[:, 1]))],
    }


def sample_touchdown_routes(
    graph: NavGraph,
    n: int,
    seed: int,
    *,
    scene_id: str = "touchdown",
    split: str = "test",
    min_moves: int = 25,
    max_moves: int = 45,
    within: np.ndarray | None = None,
    parts: Sequence[str] = PARTS,
    units: str | None = None,
) -> list[StreetEpisode]:
    """``n`` routes on a street graph without street names (a loaded Touchdown graph), each
    the shortest route (in metres) between a start and a goal ``min_moves``-``max_moves``
    edges apart (Touchdown's routes average about 35 panoramas), with Google-Maps-style
    directions from bearings and intersection counts
    (:func:`~lingonav.language.route_instructions.describe_unnamed_route`).

    Touchdown compatibility: every panorama of a route has at least two link headings (its
    navigator refuses to enter one with fewer), and the start heading is the links file's
    heading of the first link (as Touchdown starts facing along the route), so
    :func:`touchdown_actions` can walk every route with Touchdown's own rules.

    Args:
        within: a boolean mask over the nodes; start, goal and every node of the route must lie
            in it (a region of the graph, e.g. a held-out part for training).
        parts: the instruction parts of ``instruction`` (all three are kept on the episode).
        units: ``"metric"`` / ``"imperial"`` distances, or drawn per route (``None``).

    Deterministic in ``(graph, n, seed, scene_id, options)``. Episode ids are
    ``f"{scene_id}_{k:05d}"``.

    Raises:
        OptionError: the options leave too few routes (more than ``50 n + 100`` draws failed).
    """
    from lingonav.language.route_instructions import describe_unnamed_route

    if not 1 <= min_moves <= max_moves:
        raise OptionError("min_moves/max_moves", f"need 1 <= min_moves <= max_moves, got {min_moves}, {max_moves}")
    ok_node = _link_counts(graph) >= 2
    if within is not None:
        w = np.asarray(within, dtype=bool)
        if w.shape != (len(graph),):
            raise OptionError("within", f"needs one flag per node ({len(graph)}), got shape {w.shape}")
        ok_node &= w
    pool = np.flatnonzero(ok_node)
    if len(pool) < 2:
        raise OptionError("within", "fewer than two nodes with at least two links")
    links = graph.link_headings()
    rng = np.random.default_rng([int(seed) & 0x7FFFFFFF, zlib.crc32(scene_id.encode())])
    out: list[StreetEpisode] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 50 * n + 100:
            raise OptionError("min_moves/max_moves", f"{scene_id}: too few routes of {min_moves}-{max_moves} moves (found {len(out)} of {n})")
        a = int(pool[int(rng.integers(len(pool)))])
        hops = graph.hops_from(a)
        cand = pool[(hops[pool] >= min_moves) & (hops[pool] <= max_moves)]
        if len(cand) == 0:
            continue
        b = int(cand[int(rng.integers(len(cand)))])
        path = graph.shortest_path_indices(a, b)
        if not (min_moves <= len(path) - 1 <= max_moves and bool(ok_node[path].all())):
            continue
        if links is not None:
            heads, targets = links.of(a)
            heading = math.radians(float(heads[int(np.flatnonzero(targets == path[1])[0])])) % (2 * math.pi)
        else:
            d = graph.positions[path[1]] - graph.positions[a]
            heading = math.atan2(float(d[0]), float(d[1])) % (2 * math.pi)
        k = len(out)
        try:
            ins = describe_unnamed_route(graph, path, parts, seed=zlib.crc32(f"{int(seed)}:{scene_id}:{k}".encode()), units=units)
        except ValueError:
            continue  # a route that turns back on itself cannot be told (does not arise on shortest routes)
        ids = [graph.node_ids[i] for i in path]
        out.append(
            StreetEpisode(
                episode_id=f"{scene_id}_{k:05d}", scene_id=scene_id, split=split, start_node=ids[0], start_heading=heading,
                path=ids, instruction=ins.text, distance=float(graph.path_length(ids)), city=scene_id,
                orientation=ins.orientation, route_text=ins.route, goal_text=ins.goal,
            )
        )  # fmt: skip
    return out


#: Touchdown's action names, in GraphSim's heading-mode codes (H_FORWARD, H_TURN_LEFT, H_TURN_RIGHT, H_STOP).
TOUCHDOWN_ACTIONS: dict[str, int] = {"forward": 0, "left": 1, "right": 2, "stop": 3}


def touchdown_actions(graph: NavGraph, path: Sequence[str], start_heading: float) -> list[str]:
    """The actions (``"forward"``, ``"left"``, ``"right"``, then ``"stop"``) that walk ``path``
    from ``start_heading`` (radians) under Touchdown's rules (``base_navigator.py``): at each
    panorama turn to the link heading of the next one, the fewer of LEFT (next heading
    counter-clockwise) or RIGHT (clockwise) steps, ties to LEFT, then FORWARD, after which the
    heading is the new panorama's link heading nearest the one travelled (ties to the link
    listed first). The start heading must be one of the first panorama's link headings.

    Raises:
        ValueError: the graph has no link headings, the start heading is not a link heading, a
            step is not a link, or the route enters a panorama with fewer than two links.
    """
    links = graph.link_headings()
    if links is None:
        raise ValueError("touchdown_actions needs a graph read from Touchdown files (link headings)")
    idx = [graph.index(p) for p in path]
    c = round(math.degrees(start_heading) % 360.0, 6)
    heads0, _ = links.of(idx[0])
    if not any(abs((float(h) - c + 180.0) % 360.0 - 180.0) < 1e-6 for h in heads0):
        raise ValueError(f"start heading {c} is not a link heading of {path[0]!r}")
    out: list[str] = []
    for i, j in zip(idx[:-1], idx[1:]):
        if i == j:
            continue
        heads, targets = links.of(i)
        hit = np.flatnonzero(targets == j)
        if len(hit) == 0:
            raise ValueError(f"{graph.node_ids[i]!r} -> {graph.node_ids[j]!r} is not a link")
        if len(links.of(j)[0]) < 2:
            raise ValueError(f"{graph.node_ids[j]!r} has fewer than two links: Touchdown's navigator does not enter it")
        want = float(heads[hit[0]])
        others = [float(h) for h in heads]
        if abs((want - c + 180.0) % 360.0 - 180.0) > 1e-6:
            ccw = sorted(others, key=lambda h: (c - h) % 360.0)  # LEFT visits these in order (c itself last, at 0)
            cw = sorted(others, key=lambda h: (h - c) % 360.0)
            n_left = [h for h in ccw if (c - h) % 360.0 > 1e-9].index(want) + 1
            n_right = [h for h in cw if (h - c) % 360.0 > 1e-9].index(want) + 1
            out += ["left"] * n_left if n_left <= n_right else ["right"] * n_right
        out.append("forward")
        nxt_heads, _ = links.of(j)
        diffs = [180.0 - abs(abs(float(h) - want) - 180.0) for h in nxt_heads]
        c = float(nxt_heads[int(np.argmin(diffs))])
    out.append("stop")
    return out
