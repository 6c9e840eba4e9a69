"""Formulaic, directions-service-style route instructions, their parser, and a rule-based follower.

Two styles (:data:`STYLES`) describe a node path of a city region; both have three
separately switchable parts (:data:`PARTS`):

* ``"classic"`` (lingonav's first generator):

  - ``"orientation"``: ``"Head north on Elm St toward 3rd Ave."`` -- the compass direction
    (8 points) of the first move, the street, and the next cross street;
  - ``"route"``: one sentence per leg, a leg being a maximal run of edges on one street:
    ``"Continue for 180 m."`` for the first leg, then ``"Turn left onto 3rd Ave. Continue for
    200 m."``; turns are classified by the angle between the incoming and outgoing edge
    (``straight`` under 20 degrees, ``bear`` 20-60, ``turn`` 60-150, ``turn around`` above);
    distances are rounded to 10 m;
  - ``"goal"``: ``"The destination is on your right, past the bakery."`` -- the nearest named
    place (shop category, landmark, park) within 40 m of the goal, its side with respect to the
    final direction of travel, and whether the goal is past it, just before it or at it.

* ``"google"`` (Google-Maps-style directions, issue 18 item 1): the same orientation sentence;
  a route of one maneuver per leg, each preceded by the distance of the leg before it, in the
  formats a directions service shows (``"in 90 m"``, ``"in 350 m"``, ``"in 1.2 km"``, ``"in
  300 ft"``, ``"in 0.3 mi"``; metric or imperial, drawn per route): ``"In 90 m, turn right
  onto 4th Ave."``, ``"turn left at the 2nd cross street onto Elm St"``, ``"turn right after the
  bakery (on the left) onto Oak St"``, ``"slight left onto Broadway"``, ``"keep right onto
  Broadway"`` (a fork), ``"continue onto 3rd St"`` (straight, the name changes), ``"make a
  U-turn onto 5th Ave"``, ``"5th Ave turns right and becomes 2nd St"`` (a bend without a
  choice), ending ``"In 170 m, arrive at the destination."``; and the goal ``"Destination
  will be on the left, past the bakery."``. A cross street is counted where the walk has a
  choice (a node with at least two ways on besides back), the same thing an agent sees as
  candidates. Which optional phrase a turn gets is drawn from the route's seed: the ordinal
  (when the turn is at the 2nd-4th cross street) with probability 0.4, else the landmark (when
  a named place stands 5-45 m before the turn) with probability 0.25, else none. "Turn left to stay on X" never arises here: streets keep their names only
  straight on. :func:`sentence_pattern` names each sentence's pattern (the pattern report).

Without street names (a bare street graph such as the real Touchdown graph, which has neither
street names nor places), :func:`describe_unnamed_route` writes the google style's form from
bearings and intersection counts: ``"Head northeast."``, ``"In 90 m, turn left."``, ``"In 200
m, turn right at the 3rd intersection."``, ``"Continue through 2 intersections, then slight
left."``, ``"In 170 m, arrive at the destination."``, ``"Destination will be on the right."``;
the turn classes are read as :func:`resolve_turn` defines them.

:func:`parse_directions` turns any of them into a :class:`Maneuver` program (head, turns
with their distances, tolerances, cross-street ordinals and fork sides, arrive), which
:mod:`lingonav.agents.street_agents` executes from observations.

:class:`RouteFollower` is a rule-following agent for the classic style: it parses an
instruction with all three parts and walks the street graph using the region's street names
(a "GPS" that knows street names, not the route). The tests check that it reproduces every
generated route exactly, which shows the templates describe the route they were generated
from.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from lingonav.errors import OptionError
from lingonav.world.city import Building, CityRegion
from lingonav.world.navgraph import NavGraph

__all__ = [
    "PARTS",
    "STYLES",
    "Maneuver",
    "RouteFollower",
    "RouteInstruction",
    "compass",
    "describe_route",
    "describe_unnamed_route",
    "format_distance",
    "parse_directions",
    "parse_distance",
    "resolve_turn",
    "sentence_pattern",
    "straight_on",
    "turn_phrase",
]

#: The instruction parts, in the order they appear in the text.
PARTS: tuple[str, ...] = ("orientation", "route", "goal")
#: The instruction styles of :func:`describe_route`.
STYLES: tuple[str, ...] = ("classic", "google")
_COMPASS = ("north", "northeast", "east", "southeast", "south", "southwest", "west", "northwest")
#: Turn classes: (phrase, signed centre angle in degrees; negative = left).
_TURNS: dict[str, float] = {
    "Continue straight onto": 0.0,
    "Bear left onto": -40.0,
    "Bear right onto": 40.0,
    "Turn left onto": -90.0,
    "Turn right onto": 90.0,
    "Turn around onto": 180.0,
}
GOAL_RADIUS = 40.0  # metres: named places this close to the goal can describe it


@dataclass(frozen=True)
class RouteInstruction:
    """An instruction and its parts (each ``""`` when switched off)."""

    text: str
    orientation: str
    route: str
    goal: str

    def with_parts(self, parts: Sequence[str]) -> str:
        """The text made of only ``parts`` (in the canonical order)."""
        return " ".join(t for name, t in zip(PARTS, (self.orientation, self.route, self.goal)) if name in parts and t)


def _heading(p: np.ndarray, q: np.ndarray) -> float:
    """Lingonav heading (0 = north, clockwise) of the direction from ``p`` to ``q``."""
    return math.atan2(float(q[0] - p[0]), float(q[1] - p[1]))


def compass(heading: float) -> str:
    """8-point compass name of a heading in radians (0 = north, clockwise)."""
    k = int(round(math.degrees(heading) / 45.0)) % 8
    return _COMPASS[k]


def _signed_deg(a: float) -> float:
    return (math.degrees(a) + 180.0) % 360.0 - 180.0


def turn_phrase(h_in: float, h_out: float) -> str:
    """The turn class of going from heading ``h_in`` to ``h_out`` (radians)."""
    d = _signed_deg(h_out - h_in)
    a = abs(d)
    if a < 20.0:
        return "Continue straight onto"
    side = "left" if d < 0 else "right"
    if a < 60.0:
        return f"Bear {side} onto"
    if a <= 150.0:
        return f"Turn {side} onto"
    return "Turn around onto"


def _round10(metres: float) -> int:
    return int(max(10, 10 * round(metres / 10.0)))


def _legs(region: CityRegion, path: Sequence[int]) -> list[tuple[str, list[int]]]:
    """Split a node path into maximal runs of edges on one street: ``(street, nodes)``."""
    legs: list[tuple[str, list[int]]] = []
    for a, b in zip(path[:-1], path[1:]):
        s = region.street(a, b)
        if legs and legs[-1][0] == s:
            legs[-1][1].append(b)
        else:
            legs.append((s, [a, b]))
    return legs


def _next_cross_street(region: CityRegion, street: str, nodes: Sequence[int]) -> str:
    """The first other street met along ``nodes`` (excluding the start), or ``""``."""
    for k in nodes[1:]:
        others = [s for s in region.node_streets(k) if s != street]
        if others:
            return others[0]
    return ""


def _goal_place(region: CityRegion, path: Sequence[int]) -> tuple[str, str, str] | None:
    """``(side, relation, what)`` of the nearest named place within :data:`GOAL_RADIUS` of the
    goal (relation ``past``, ``just before`` or ``at``), or ``None``."""
    pos = region.graph.positions
    g = pos[path[-1], :2]
    h = _heading(pos[path[-2]], pos[path[-1]]) if len(path) >= 2 else 0.0
    fwd = np.array([math.sin(h), math.cos(h)])
    right = np.array([math.cos(h), -math.sin(h)])
    places, fp, _centers = _place_arrays(region)
    # Distance from the goal to each place's footprint (its nearest point); the nearest within
    # GOAL_RADIUS, the first of equals.
    dx = np.minimum(np.maximum(g[0], fp[:, 0]), fp[:, 2]) - g[0]
    dy = np.minimum(np.maximum(g[1], fp[:, 1]), fp[:, 3]) - g[1]
    d = np.sqrt(dx * dx + dy * dy)
    if not len(d) or not bool((d < GOAL_RADIUS).any()):
        return None
    best = places[int(np.argmin(d))]
    c = np.asarray(best.center) - g
    side = "right" if float(np.dot(c, right)) > 0 else "left"
    along = float(np.dot(c, fwd))
    what = "the park" if best.kind == "park" else f"the {best.category}"
    relation = "past" if along < -8.0 else "just before" if along > 8.0 else "at"
    return side, relation, what


def _goal_sentence(region: CityRegion, path: Sequence[int]) -> str:
    place = _goal_place(region, path)
    if place is None:
        return "The destination is ahead."
    side, relation, what = place
    return f"The destination is on your {side}, {relation} {what}."


def _walk_length(graph: NavGraph, nodes: Sequence[int]) -> float:
    """:meth:`NavGraph.path_length` of a walk given as node indices, read from the CSR arrays
    (the same sum, without a sparse-matrix lookup per edge)."""
    adj = graph.adjacency
    total = 0.0
    for a, b in zip(nodes[:-1], nodes[1:]):
        if a == b:
            continue
        lo, hi = adj.indptr[a], adj.indptr[a + 1]
        w = adj.data[lo:hi][adj.indices[lo:hi] == b]
        if len(w) == 0 or float(w.sum()) == 0:
            raise ValueError(f"{graph.node_ids[a]!r} -> {graph.node_ids[b]!r} is not an edge")
        total += float(w.sum())
    return total


def _place_arrays(region: CityRegion) -> tuple[list[Building], np.ndarray, np.ndarray]:
    """The region's named places (:meth:`~lingonav.world.city.CityRegion.named_places`), their
    footprints ``(P, 4)`` and centres ``(P, 2)``, cached on the region (the place searches of
    every sentence are array operations over them)."""
    key = "lingonav.route_instructions.places"
    got = region.cache.get(key)
    if got is None:
        places = region.named_places()
        fp = np.array([b.footprint for b in places], dtype=np.float64).reshape(-1, 4)
        centers = np.column_stack([(fp[:, 0] + fp[:, 2]) / 2.0, (fp[:, 1] + fp[:, 3]) / 2.0])
        got = region.cache[key] = (places, fp, centers)
    return got


def describe_route(
    region: CityRegion, path: Sequence[int], parts: Sequence[str] = PARTS, *, style: str = "classic", seed: int = 0,
    units: str | None = None, street_names: bool = True,
) -> RouteInstruction:
    """The instruction of a node-index ``path`` (at least one edge) in ``region``.

    ``parts`` selects which of :data:`PARTS` go into ``text``; the parts are always all
    computed and returned, so one call serves every ablation. ``style`` is one of
    :data:`STYLES`; ``seed`` draws the google style's optional phrases and (when ``units`` is
    ``None``) its units, ``"metric"`` or ``"imperial"`` with equal chance. The classic style
    ignores both. ``street_names=False``: the directions without street names or places that a
    bare graph gets (:func:`describe_unnamed_route` on the region's graph; ``style`` is then
    ignored).
    """
    if not street_names:
        return describe_unnamed_route(region.graph, path, parts, seed=seed, units=units)
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise OptionError("parts", f"unknown instruction parts {bad}; choose from {', '.join(PARTS)}")
    if style not in STYLES:
        raise OptionError("style", f"unknown instruction style {style!r}; choose from {', '.join(STYLES)}")
    if units is not None and units not in UNITS:
        raise OptionError("units", f"unknown units {units!r}; choose from {', '.join(UNITS)}")
    if len(path) < 2:
        raise ValueError("a route needs at least one edge")
    if style == "google":
        return _describe_google(region, path, parts, seed, units)
    pos = region.graph.positions
    legs = _legs(region, path)
    first_street, first_nodes = legs[0]
    h0 = _heading(pos[first_nodes[0]], pos[first_nodes[1]])
    toward = _next_cross_street(region, first_street, first_nodes)
    orientation = f"Head {compass(h0)} on {first_street}" + (f" toward {toward}." if toward else ".")
    sentences = []
    for k, (street, nodes) in enumerate(legs):
        length = _walk_length(region.graph, nodes)
        if k > 0:
            prev_nodes = legs[k - 1][1]
            h_in = _heading(pos[prev_nodes[-2]], pos[prev_nodes[-1]])
            h_out = _heading(pos[nodes[0]], pos[nodes[1]])
            sentences.append(f"{turn_phrase(h_in, h_out)} {street}.")
        sentences.append(f"Continue for {_round10(length)} m.")
    route = " ".join(sentences)
    goal = _goal_sentence(region, path)
    ins = RouteInstruction("", orientation, route, goal)
    return RouteInstruction(ins.with_parts(parts), orientation, route, goal)


# --------------------------------------------------------------------------------------------
# Google-Maps-style directions
# --------------------------------------------------------------------------------------------
#: Distance units of the google style.
UNITS: tuple[str, ...] = ("metric", "imperial")
_FOOT = 0.3048
_MILE = 1609.344


def format_distance(metres: float, units: str = "metric") -> str:
    """A distance as a directions service shows it.

    Metric: under 100 m to 10 m (``"90 m"``), under 500 m to 50 m (``"350 m"``), under 1 km
    to 100 m (``"700 m"``), then kilometres to one decimal (``"1.2 km"``). Imperial: under
    0.1 mi in feet to 50 ft (``"300 ft"``), then miles to one decimal (``"0.3 mi"``).
    """
    d = max(0.0, float(metres))
    if units == "metric":
        if d < 95.0:
            return f"{max(10, int(round(d / 10.0)) * 10)} m"
        if d < 475.0:
            return f"{int(round(d / 50.0)) * 50} m"
        if d < 950.0:
            return f"{int(round(d / 100.0)) * 100} m"
        return f"{d / 1000.0:.1f} km"
    if units == "imperial":
        if d < 0.095 * _MILE:
            return f"{max(50, int(round(d / _FOOT / 50.0)) * 50)} ft"
        return f"{d / _MILE:.1f} mi"
    raise OptionError("units", f"unknown units {units!r}; choose from {', '.join(UNITS)}")


_DIST = re.compile(r"(\d+(?:\.\d+)?) (m|km|ft|mi)\b")


def parse_distance(text: str) -> tuple[float, float]:
    """``(metres, tolerance)`` of a distance written by :func:`format_distance` (or the classic
    style's ``"180 m"``): the centre and half-width of the distances that :func:`format_distance`
    writes so, both in metres. E.g. ``"90 m"``: 85-95 m; ``"100 m"``: 95-125 m (from 95 m on
    distances go in steps of 50 m); ``"10 m"``: 0-15 m; ``"0.1 mi"``: 0.095-0.15 mi (shorter
    distances are written in feet), i.e. 197 +- 44 m; ``"0.2 mi"``: 322 +- 80 m. A value off the
    format's grid gets half its step on either side."""
    m = _DIST.fullmatch(text.strip())
    if m is None:
        raise ValueError(f"not a distance: {text!r}")
    v, unit = float(m.group(1)), m.group(2)
    if unit == "m":
        step, floor, ceiling = (10.0, 0.0, 95.0) if v < 95 else (50.0, 95.0, 475.0) if v < 475 else (100.0, 475.0, 950.0)
        metres, half = v, step / 2.0
        lo = 0.0 if v <= 10.0 else max(floor, v - half)
        hi = min(ceiling, v + half) if v < 950 else v + half
    elif unit == "km":
        metres, half = v * 1000.0, 50.0
        lo, hi = max(950.0, metres - half), metres + half
    elif unit == "ft":
        metres, half = v * _FOOT, 25.0 * _FOOT
        lo, hi = (0.0 if v <= 50.0 else metres - half), min(metres + half, 0.095 * _MILE)
    else:
        metres, half = v * _MILE, 0.05 * _MILE
        lo, hi = max(0.095 * _MILE, metres - half), metres + half
    if hi <= lo:  # off the format's grid (e.g. "0.9 km", which 950 m rounds to): half a step either side
        lo, hi = metres - half, metres + half
    return (lo + hi) / 2.0, (hi - lo) / 2.0


def _ordinal_word(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _ways_on(graph: NavGraph, prev: int, node: int) -> list[int]:
    """Out-neighbours of ``node`` other than ``prev`` (where the walk came from)."""
    return [int(j) for j in graph.neighbor_indices(node) if int(j) != prev]


def _after_place(region: CityRegion, node: int, h_in: float) -> tuple[str, str] | None:
    """``(what, side)`` of the nearest named place just before ``node`` along the incoming
    direction (5-45 m before it, within 35 m of the street), or ``None``."""
    pos = region.graph.positions[node, :2]
    fwd = np.array([math.sin(h_in), math.cos(h_in)])
    right = np.array([math.cos(h_in), -math.sin(h_in)])
    places, _fp, centers = _place_arrays(region)
    cx, cy = centers[:, 0] - pos[0], centers[:, 1] - pos[1]
    along, lateral = cx * fwd[0] + cy * fwd[1], cx * right[0] + cy * right[1]
    ok = (along >= -45.0) & (along <= -5.0) & (np.abs(lateral) <= 35.0)
    if not bool(ok.any()):
        return None
    k = int(np.argmin(np.where(ok, np.abs(along), np.inf)))  # the nearest, the first of equals
    b, lateral = places[k], float(lateral[k])
    what = "the park" if b.kind == "park" else f"the {b.category}"
    return what, "right" if lateral > 0 else "left"


def _maneuver_google(
    region: CityRegion, prev: int, node: int, nxt: int, street_in: str, street_out: str, junctions: int, rng: np.random.Generator
) -> str:
    """The maneuver at ``node`` (reached from ``prev``, leaving to ``nxt``), lower-case."""
    pos = region.graph.positions
    h_in = _heading(pos[prev], pos[node])
    rel = {j: _signed_deg(_heading(pos[node], pos[j]) - h_in) for j in _ways_on(region.graph, prev, node)}
    d = rel[nxt]
    a = abs(d)
    side = "left" if d < 0 else "right"
    others = [v for j, v in rel.items() if j != nxt]
    if a < 60.0 and any(abs(v) < 60.0 for v in others):
        fork = "left" if all(d < v for v in others if abs(v) < 60.0) else "right"
        return f"keep {fork} onto {street_out}"
    if a < 20.0:
        return f"continue onto {street_out}"
    if not others:
        if a > 150.0:
            return f"{street_in} makes a U-turn and becomes {street_out}"
        return f"{street_in} turns {side} and becomes {street_out}"
    if a < 60.0:
        return f"slight {side} onto {street_out}"
    if a > 150.0:
        return f"make a U-turn onto {street_out}"
    u = rng.random()
    if 2 <= junctions <= 4 and u < 0.4:
        return f"turn {side} at the {_ordinal_word(junctions)} cross street onto {street_out}"
    place = _after_place(region, node, h_in)
    if place is not None and u >= 0.75:
        return f"turn {side} after {place[0]} (on the {place[1]}) onto {street_out}"
    return f"turn {side} onto {street_out}"


def _describe_google(region: CityRegion, path: Sequence[int], parts: Sequence[str], seed: int, units: str | None) -> RouteInstruction:
    rng = np.random.default_rng([int(seed) & 0x7FFFFFFF, 0x600613])
    units = units or UNITS[int(rng.integers(2))]
    g = region.graph
    pos = g.positions
    legs = _legs(region, path)
    first_street, first_nodes = legs[0]
    h0 = _heading(pos[first_nodes[0]], pos[first_nodes[1]])
    toward = _next_cross_street(region, first_street, first_nodes)
    orientation = f"Head {compass(h0)} on {first_street}" + (f" toward {toward}." if toward else ".")
    sentences = []
    for k in range(1, len(legs)):
        street_in, nodes_in = legs[k - 1]
        street_out, nodes_out = legs[k]
        length = _walk_length(g, nodes_in)
        junctions = sum(1 for a, b in zip(nodes_in[:-1], nodes_in[1:]) if len(_ways_on(g, a, b)) >= 2)
        m = _maneuver_google(region, nodes_in[-2], nodes_in[-1], nodes_out[1], street_in, street_out, junctions, rng)
        sentences.append(f"In {format_distance(length, units)}, {m}.")
    last = _walk_length(g, legs[-1][1])
    sentences.append(f"In {format_distance(last, units)}, arrive at the destination.")
    route = " ".join(sentences)
    place = _goal_place(region, path)
    goal = "Destination will be ahead." if place is None else f"Destination will be on the {place[0]}, {place[1]} {place[2]}."
    ins = RouteInstruction("", orientation, route, goal)
    return RouteInstruction(ins.with_parts(parts), orientation, route, goal)


# --------------------------------------------------------------------------------------------
# Directions without street names (a bare street graph, e.g. the real Touchdown graph)
# --------------------------------------------------------------------------------------------
#: Degrees: a way at least this far round is the way back (GraphSim puts the node just left at
#: exactly 180 after a move; on a Touchdown graph a link and its reverse are 180 apart).
BEHIND_DEG = 179.5
#: Degrees: the way nearest ahead within this angle is "straight on" (no maneuver needed).
STRAIGHT_ON_DEG = 60.0
#: Turn phrases without street names, by their centre angle in degrees (negative = left), and
#: the fork side for "keep": the listener's reading is :func:`resolve_turn`.
_UNNAMED_TURNS: tuple[tuple[str, float, str | None], ...] = (
    ("turn left", -90.0, None), ("turn right", 90.0, None), ("sharp left", -135.0, None), ("sharp right", 135.0, None),
    ("slight left", -40.0, None), ("slight right", 40.0, None), ("keep left", -20.0, "left"), ("keep right", 20.0, "right"),
    ("continue straight", 0.0, None), ("make a U-turn", 180.0, None),
)  # fmt: skip


def resolve_turn(angle: float, fork: str | None, rel: Sequence[float], straight_deg: float = STRAIGHT_ON_DEG) -> int | None:
    """Which of the ways on (relative headings ``rel`` in degrees, the way back excluded) a
    turn phrase selects, or ``None``: the meaning of the turn classes that both the
    no-street-names generator and :class:`~lingonav.agents.street_agents.DirectionsProgramAgent`
    use. ``fork`` ("keep left/right"): the leftmost / rightmost of the ways within
    ``straight_deg`` of ahead (at least two of them). Otherwise the ways of the phrase's class
    (``|angle|`` under 10: straight, under 20 degrees; under 60: slight, 20-60 on that side;
    up to 150: turn or sharp turn, 60-150 on that side; above: U-turn, over 150), the one
    nearest ``angle``; when the class has none, the way on that side nearest ``angle`` within
    60 degrees of it (of two left turns at -97 and -71 degrees, "slight left" is the -71 one)."""
    r = np.asarray(rel, dtype=np.float64)
    ways = np.arange(len(r))
    if fork is not None:
        near = ways[np.abs(r) < straight_deg]
        if len(near) < 2:
            return None
        return int(near[np.argmin(r[near])] if fork == "left" else near[np.argmax(r[near])])
    a = abs(angle)
    if a < 10.0:
        ok = np.abs(r) < 20.0
    elif a < 60.0:
        ok = (np.abs(r) >= 20.0) & (np.abs(r) < 60.0) & (np.sign(r) == np.sign(angle))
    elif a <= 150.0:
        ok = (np.abs(r) >= 60.0) & (np.abs(r) <= 150.0) & (np.sign(r) == np.sign(angle))
    else:
        ok = np.abs(r) > 150.0
    miss = np.abs((r - angle + 180.0) % 360.0 - 180.0)
    if not ok.any() and 10.0 <= a <= 150.0:
        ok = (miss < 60.0) & (np.sign(r) == np.sign(angle))
    if not ok.any():
        return None
    cand = ways[ok]
    return int(cand[np.argmin(miss[cand])])


def straight_on(rel: Sequence[float], straight_deg: float = STRAIGHT_ON_DEG) -> int | None:
    """The way a walker keeps to without an instruction: the way on nearest ahead within
    ``straight_deg`` degrees, or the only way on (the street bends); ``None`` at a junction
    with no way ahead (a T-junction), where a maneuver must be stated."""
    r = np.asarray(rel, dtype=np.float64)
    if len(r) == 0:
        return None
    k = int(np.argmin(np.abs(r)))
    return k if abs(r[k]) < straight_deg or len(r) == 1 else None


def _edge_headings(graph: NavGraph) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(neighbors, headings, degree)`` of the candidate-mode tables: the edge headings an
    agent on :class:`~lingonav.sim.graph_sim.GraphSim` sees (the links file's on a Touchdown graph)."""
    from lingonav.sim.graph_sim import graph_tables

    t = graph_tables(graph, "links")
    return t.neighbors, t.headings, t.degree


def _ways(tables: tuple[np.ndarray, np.ndarray, np.ndarray], prev: int, node: int, h_in: float) -> tuple[list[int], list[float]]:
    """Ways on at ``node`` arrived at from ``prev`` along heading ``h_in`` (radians): the
    neighbours other than ``prev`` and not directly behind, with their signed relative
    headings in degrees."""
    nb, hd, deg = tables
    out, rel = [], []
    for c in range(int(deg[node])):
        j = int(nb[node, c])
        d = _signed_deg(float(hd[node, c]) - h_in)
        if j != prev and abs(d) < BEHIND_DEG:
            out.append(j)
            rel.append(d)
    return out, rel


def describe_unnamed_route(
    graph: NavGraph, path: Sequence[int], parts: Sequence[str] = PARTS, *, seed: int = 0, units: str | None = None,
) -> RouteInstruction:
    """Google-Maps-style directions of a node-index ``path`` on a street graph **without street
    names or places** (the real Touchdown graph has neither): bearings and intersection counts.

    Headings are the edge headings an agent sees in GraphSim's candidate mode (the links
    file's own on a Touchdown graph). An **intersection** is a node where the walk has a
    choice: at least two ways on besides back (:func:`_ways`), as an agent counts them from
    its candidates. A node needs a maneuver only where the route leaves the way a walker keeps
    to (:func:`straight_on`); each maneuver's phrase is the first of "turn", "sharp", "slight",
    "keep", "continue straight", "make a U-turn" (in that order of preference, only those of
    the way's turn class) that :func:`resolve_turn` reads back as the way taken, else the
    class's plain phrase. Parts:

    * ``"orientation"``: ``"Head northeast."`` (8-point compass of the first edge);
    * ``"route"``: per maneuver, one of (drawn from ``seed``): ``"In 90 m, turn left."``;
      with the ordinal of the intersection since the previous maneuver (probability 0.5 when
      it is at most the 9th) ``"In 200 m, turn right at the 3rd intersection."``; or, when at
      least one intersection is passed first (probability 0.2), ``"Continue through 2
      intersections, then turn right."``; ending ``"In 170 m, arrive at the destination."``;
    * ``"goal"``: ``"Destination will be on the left."`` / ``"... on the right."``: a bare
      graph has no places, so the side of the street is drawn from ``seed`` (the sentence's
      form, carrying no information about where to stop).

    Distances are formatted as :func:`format_distance` (``units`` drawn per route when
    ``None``). Deterministic in ``(graph, path, seed, units)``.
    """
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise OptionError("parts", f"unknown instruction parts {bad}; choose from {', '.join(PARTS)}")
    if units is not None and units not in UNITS:
        raise OptionError("units", f"unknown units {units!r}; choose from {', '.join(UNITS)}")
    if len(path) < 2:
        raise ValueError("a route needs at least one edge")
    rng = np.random.default_rng([int(seed) & 0x7FFFFFFF, 0x0DE5])
    units = units or UNITS[int(rng.integers(2))]
    tables = _edge_headings(graph)
    nb, hd, _ = tables
    path = [int(i) for i in path]

    def heading(i: int, j: int) -> float:
        cols = np.flatnonzero(nb[i] == j)
        if len(cols) == 0:
            raise ValueError(f"{graph.node_ids[i]!r} -> {graph.node_ids[j]!r} is not an edge of the graph")
        return float(hd[i, cols[0]])

    orientation = f"Head {compass(heading(path[0], path[1]))}."
    sentences: list[str] = []
    walked, junctions = 0.0, 0
    for k in range(1, len(path) - 1):
        prev, node, nxt = path[k - 1], path[k], path[k + 1]
        walked += float(graph.adjacency[prev, node])
        ways, rel = _ways(tables, prev, node, heading(prev, node))
        if len(ways) >= 2:
            junctions += 1
        default = straight_on(rel)
        if nxt not in ways:
            raise ValueError(f"the route goes back from {graph.node_ids[node]!r}: not a route a walker can be told")
        taken = ways.index(nxt)
        if default == taken:
            continue
        d = rel[taken]
        phrase = None
        for text, angle, fork in _UNNAMED_TURNS:
            if resolve_turn(angle, fork, rel) == taken:
                phrase = text
                break
        if phrase is None:  # no phrase reads back as this way: the class's plain phrase
            a = abs(d)
            side = "left" if d < 0 else "right"
            phrase = "continue straight" if a < 20 else f"slight {side}" if a < 60 else f"turn {side}" if a <= 150 else "make a U-turn"
        u = rng.random()
        if junctions >= 2 and u < 0.2:
            n = junctions - 1
            sentences.append(f"Continue through {n} intersection{'s' if n > 1 else ''}, then {phrase}.")
        elif 1 <= junctions <= 9 and u < 0.7 and phrase.startswith(("turn", "sharp", "slight", "keep", "make")):
            sentences.append(f"In {format_distance(walked, units)}, {phrase} at the {_ordinal_word(junctions)} intersection.")
        else:
            sentences.append(f"In {format_distance(walked, units)}, {phrase}.")
        walked, junctions = 0.0, 0
    walked += float(graph.adjacency[path[-2], path[-1]])
    sentences.append(f"In {format_distance(walked, units)}, arrive at the destination.")
    route = " ".join(sentences)
    goal = f"Destination will be on the {'left' if rng.random() < 0.5 else 'right'}."
    ins = RouteInstruction("", orientation, route, goal)
    return RouteInstruction(ins.with_parts(parts), orientation, route, goal)


# --------------------------------------------------------------------------------------------
# Parsing directions into a program
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Maneuver:
    """One step of a parsed instruction (:func:`parse_directions`).

    Attributes:
        kind: ``"head"`` (face ``compass`` at the start), ``"turn"`` (after walking
            ``distance`` metres since the previous maneuver, leave the junction in direction
            ``angle``), or ``"arrive"`` (stop after ``distance`` metres).
        distance: metres to walk before this maneuver (``None`` when the text gives none).
        tolerance: half the rounding step of ``distance`` (metres).
        angle: the turn's signed centre angle in degrees (negative = left): 0 straight on,
            +-40 slight/bear, +-90 turn, 180 U-turn.
        fork: ``"left"`` / ``"right"`` for "keep left/right" (take that branch of a fork).
        nth: the cross street to turn at ("at the 2nd cross street"), counting junctions
            (nodes with a choice) since the previous maneuver.
        no_choice: the street bends without a junction ("X turns right and becomes Y").
        compass: the heading's name for ``"head"`` (8 points).
        street: the street named (informational: agents do not see street names).
        side, relation, place: for ``"arrive"``, what the goal description says: the
            destination is on the ``side`` (``"left"``/``"right"``), ``relation``
            (``"past"``, ``"just before"``, ``"at"``) ``place`` (``"bakery"``, ``"park"``, ...);
            ``None`` when the text has no goal description.
    """

    kind: str
    distance: float | None = None
    tolerance: float = 0.0
    angle: float = 0.0
    fork: str | None = None
    nth: int | None = None
    no_choice: bool = False
    compass: str | None = None
    street: str = ""
    side: str | None = None
    relation: str | None = None
    place: str | None = None


_GOAL = re.compile(r"(?:The destination is on your|Destination will be on the) (left|right), (past|just before|at) the (.+)\.")
_SENT_BREAK = re.compile(r"(?<=\.)\s+(?=[A-Z])")
_G_HEAD = re.compile(r"Head (\w+) on (.+?)(?: toward (.+?))?\.")
_G_STEP = re.compile(r"In (\d+(?:\.\d+)? (?:m|km|ft|mi)), (.+)\.")
_G_TURN = re.compile(r"turn (left|right)(?: at the (\d+)(?:st|nd|rd|th) cross street)?(?: after .+? \(on the (?:left|right)\))? onto (.+)")
_G_BEND = re.compile(r"(.+?) (turns (left|right)|makes a U-turn) and becomes (.+)")
_U_HEAD = re.compile(r"Head (north|northeast|east|southeast|south|southwest|west|northwest)\.")
_U_BODY = re.compile(
    r"(turn left|turn right|sharp left|sharp right|slight left|slight right|keep left|keep right|continue straight|make a U-turn)"
    r"(?: at the (\d+)(?:st|nd|rd|th) intersection)?"
)
_U_THROUGH = re.compile(r"Continue through (\d+) intersections?, then (.+)\.")
_U_ANGLE: dict[str, tuple[float, str | None]] = {text: (angle, fork) for text, angle, fork in _UNNAMED_TURNS}
_CLASSIC_ANGLE = {"Continue straight onto": 0.0, "Bear left onto": -40.0, "Bear right onto": 40.0,
                  "Turn left onto": -90.0, "Turn right onto": 90.0, "Turn around onto": 180.0}  # fmt: skip


def _sentences(text: str) -> list[str]:
    """Sentences of an instruction (street names such as "St" carry no full stop)."""
    return [p for p in _SENT_BREAK.split(text.strip()) if p]


def sentence_pattern(sentence: str) -> str:
    """The pattern name of one instruction sentence (either style), ``"other"`` if none.

    Names: ``head``, ``head_toward``, ``turn``, ``turn_nth_cross_street``, ``turn_after_landmark``,
    ``slight``, ``keep``, ``continue_onto``, ``u_turn``, ``turns_and_becomes``, ``arrive``,
    ``destination_side``, ``destination_ahead`` (google); ``continue_for``, ``classic_turn``,
    ``classic_destination`` (classic); without street names (:func:`describe_unnamed_route`):
    ``head_bearing``, ``unnamed_turn``, ``unnamed_sharp``, ``unnamed_slight``, ``unnamed_keep``,
    ``unnamed_continue_straight``, ``unnamed_u_turn`` (each with ``_nth_intersection`` when it
    names the intersection), ``continue_through_intersections``, and ``arrive`` /
    ``destination_side`` as above.
    """
    s = sentence.strip()
    m = _G_HEAD.fullmatch(s)
    if m:
        return "head_toward" if m.group(3) else "head"
    if _U_HEAD.fullmatch(s):
        return "head_bearing"
    m = _U_THROUGH.fullmatch(s)
    if m and _U_BODY.fullmatch(m.group(2)) and not _U_BODY.fullmatch(m.group(2)).group(2):
        return "continue_through_intersections"
    if _CONT.fullmatch(s):
        return "continue_for"
    if _TURN.fullmatch(s):
        return "classic_turn"
    if s.startswith("The destination"):
        return "classic_destination"
    if s.startswith("Destination will be"):
        return "destination_ahead" if s == "Destination will be ahead." else "destination_side"
    m = _G_STEP.fullmatch(s)
    if not m:
        return "other"
    body = m.group(2)
    if body == "arrive at the destination":
        return "arrive"
    u = _U_BODY.fullmatch(body)
    if u:
        kind = u.group(1).split()[0].replace("make", "u_turn").replace("continue", "continue_straight")
        return f"unnamed_{kind}" + ("_nth_intersection" if u.group(2) else "")
    if _G_BEND.fullmatch(body):
        return "turns_and_becomes"
    t = _G_TURN.fullmatch(body)
    if t:
        return "turn_nth_cross_street" if t.group(2) else "turn_after_landmark" if " after " in body else "turn"
    for prefix, name in (("slight ", "slight"), ("keep ", "keep"), ("continue onto ", "continue_onto"), ("make a U-turn onto ", "u_turn")):
        if body.startswith(prefix):
            return name
    return "other"


def parse_directions(text: str) -> list[Maneuver]:
    """The program of an instruction of either style: an optional ``head``, one ``turn`` per
    maneuver, and a final ``arrive`` (the last distance, and the goal description's side,
    relation and place when there is one). Sentences it does not recognise are skipped; text
    without a head maneuver gives a program that starts facing wherever the agent faces."""
    out: list[Maneuver] = []
    pending: tuple[float, float] | None = None  # classic "Continue for D m." before the next turn
    for s in _sentences(text):
        m = _G_HEAD.fullmatch(s)
        if m:
            out.append(Maneuver("head", compass=m.group(1), street=m.group(2)))
            continue
        m = _U_HEAD.fullmatch(s)
        if m:
            out.append(Maneuver("head", compass=m.group(1)))
            continue
        m = _U_THROUGH.fullmatch(s)
        u = _U_BODY.fullmatch(m.group(2)) if m else None
        if m and u and not u.group(2):
            angle, fork = _U_ANGLE[u.group(1)]
            out.append(Maneuver("turn", None, 0.0, angle=angle, fork=fork, nth=int(m.group(1)) + 1))
            continue
        m = _CONT.fullmatch(s)
        if m:
            pending = (float(m.group(1)), 5.0)
            continue
        m = _TURN.fullmatch(s)
        if m:
            d, tol = pending if pending is not None else (None, 0.0)
            out.append(Maneuver("turn", d, tol, angle=_CLASSIC_ANGLE[m.group(1)], street=m.group(2)))
            pending = None
            continue
        m = _G_STEP.fullmatch(s)
        if not m:
            continue
        d, tol = parse_distance(m.group(1))
        body = m.group(2)
        if body == "arrive at the destination":
            out.append(Maneuver("arrive", d, tol))
            continue
        u = _U_BODY.fullmatch(body)
        if u:
            angle, fork = _U_ANGLE[u.group(1)]
            out.append(Maneuver("turn", d, tol, angle=angle, fork=fork, nth=int(u.group(2)) if u.group(2) else None))
            continue
        b = _G_BEND.fullmatch(body)
        if b:
            angle = 180.0 if b.group(2) == "makes a U-turn" else (-90.0 if b.group(3) == "left" else 90.0)
            out.append(Maneuver("turn", d, tol, angle=angle, no_choice=True, street=b.group(4)))
            continue
        t = _G_TURN.fullmatch(body)
        if t:
            out.append(Maneuver("turn", d, tol, angle=-90.0 if t.group(1) == "left" else 90.0,
                                nth=int(t.group(2)) if t.group(2) else None, street=t.group(3)))  # fmt: skip
            continue
        for prefix, angle, fork in (("slight left onto ", -40.0, None), ("slight right onto ", 40.0, None),
                                    ("keep left onto ", -20.0, "left"), ("keep right onto ", 20.0, "right"),
                                    ("continue onto ", 0.0, None), ("make a U-turn onto ", 180.0, None)):  # fmt: skip
            if body.startswith(prefix):
                out.append(Maneuver("turn", d, tol, angle=angle, fork=fork, street=body[len(prefix):]))
                break
    if pending is not None:
        out.append(Maneuver("arrive", pending[0], pending[1]))
    goal = next((m for m in (_GOAL.fullmatch(x) for x in _sentences(text)) if m), None)
    if goal is not None and out and out[-1].kind == "arrive":
        out[-1] = replace(out[-1], side=goal.group(1), relation=goal.group(2), place=goal.group(3))
    return out


_HEAD = re.compile(r"Head (\w+) on (.+?)(?: toward (.+?))?\.")
_TURN = re.compile(r"(Continue straight onto|Bear left onto|Bear right onto|Turn left onto|Turn right onto|Turn around onto) (.+?)\.")
_CONT = re.compile(r"Continue for (\d+) m\.")


class RouteFollower:
    """A rule-following agent: parses an instruction with orientation and route parts and
    returns the node path it walks (it stops where it gets lost).

    It knows the region's street names (which street every edge belongs to), not the route:
    it faces the stated compass direction on the stated street, walks each "Continue for D
    m" along the current street (straightest continuation at every node) until the walked
    distance is nearest ``D``, and at each turn takes the edge onto the named street whose
    turn angle is nearest the stated turn class.
    """

    def __init__(self, region: CityRegion) -> None:
        self.region = region
        self.graph = region.graph
        self.pos = region.graph.positions

    def _out(self, i: int) -> list[int]:
        return [int(j) for j in self.graph.neighbor_indices(i)]

    def _edge_len(self, i: int, j: int) -> float:
        return float(self.graph.adjacency[i, j])

    def follow(self, text: str, start: int) -> list[int]:
        """Node indices visited following ``text`` from node index ``start``."""
        tokens = re.findall(r"Head .+?\.(?= |$)|(?:Continue straight onto|Bear \w+ onto|Turn \w+ onto) .+?\.(?= |$)|Continue for \d+ m\.|The destination .+$", text)
        path = [start]
        heading: float | None = None
        street: str | None = None
        for tok in tokens:
            cur = path[-1]
            m = _HEAD.fullmatch(tok)
            if m:
                want = m.group(1)
                street = m.group(2)
                outs = [j for j in self._out(cur) if self.region.street(cur, j) == street]
                outs = [j for j in outs if compass(_heading(self.pos[cur], self.pos[j])) == want] or outs
                if not outs:
                    return path  # lost: stop here
                heading = _heading(self.pos[cur], self.pos[outs[0]])
                continue
            m = _TURN.fullmatch(tok)
            if m:
                street = m.group(2)
                centre = _TURNS[m.group(1)]
                outs = [j for j in self._out(cur) if self.region.street(cur, j) == street]
                if not outs or heading is None:
                    return path  # lost (no such street here, or no idea which way we face): stop
                ref = heading

                def miss(j: int) -> float:
                    d = _signed_deg(_heading(self.pos[cur], self.pos[j]) - ref)
                    return abs(((d - centre) + 180.0) % 360.0 - 180.0)

                heading = _heading(self.pos[cur], self.pos[min(outs, key=miss)])
                continue
            m = _CONT.fullmatch(tok)
            if m and street is not None and heading is not None:
                target = float(m.group(1))
                walked = 0.0
                while True:
                    cur = path[-1]
                    outs = [j for j in self._out(cur) if self.region.street(cur, j) == street and (len(path) < 2 or j != path[-2])]
                    if not outs:
                        break
                    h = heading

                    def bend(j: int) -> float:
                        return abs(_signed_deg(_heading(self.pos[cur], self.pos[j]) - h))

                    nxt = min(outs, key=bend)
                    if bend(nxt) > 60.0:  # the street turns away: it does not continue here
                        break
                    step = self._edge_len(cur, nxt)
                    if abs(walked + step - target) >= abs(walked - target):
                        break
                    walked += step
                    heading = _heading(self.pos[cur], self.pos[nxt])
                    path.append(nxt)
        return path
