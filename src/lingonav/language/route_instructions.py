"""Formulaic, directions-service-style route instructions, and a rule-based follower.

An instruction has three separately switchable parts (:data:`PARTS`):

* ``"orientation"`` (start of path): ``"Head north on Elm St toward 3rd Ave."`` -- the
  compass direction (8 points) of the first move, the street, and the next cross street;
* ``"route"``: one sentence per leg, a leg being a maximal run of edges on one street:
  ``"Continue for 180 m."`` for the first leg, then ``"Turn left onto 3rd Ave. Continue for
  200 m."``; turns are classified by the angle between the incoming and outgoing edge
  (``straight`` under 20 degrees, ``bear`` 20-60, ``turn`` 60-150, ``turn around`` above);
  distances are rounded to 10 m;
* ``"goal"`` (end of path): ``"The destination is on your right, past the bakery."`` -- the
  nearest named place (shop category, landmark, park) within 40 m of the goal, its side with
  respect to the final direction of travel, and whether the goal is past it, just before it
  or at it.

:class:`RouteFollower` is a rule-following agent: it parses an instruction with all three
parts and walks the street graph using the region's street names (a "GPS" that knows street
names, not the route). The tests check that it reproduces every generated route exactly,
which shows the templates describe the route they were generated from.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lingonav.errors import OptionError
from lingonav.world.city import Building, CityRegion

__all__ = [
    "PARTS",
    "RouteInstruction",
    "RouteFollower",
    "describe_route",
    "compass",
    "turn_phrase",
]

#: The instruction parts, in the order they appear in the text.
PARTS: tuple[str, ...] = ("orientation", "route", "goal")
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


def _goal_sentence(region: CityRegion, path: Sequence[int]) -> str:
    pos = region.graph.positions
    g = pos[path[-1], :2]
    if len(path) >= 2:
        h = _heading(pos[path[-2]], pos[path[-1]])
    else:
        h = 0.0
    fwd = np.array([math.sin(h), math.cos(h)])
    right = np.array([math.cos(h), -math.sin(h)])
    named = region.named_places()
    best: Building | None = None
    best_d = GOAL_RADIUS
    for b in named:
        d = float(np.linalg.norm(_nearest_point(b, g) - g))
        if d < best_d:
            best, best_d = b, d
    if best is None:
        return "The destination is ahead."
    c = np.asarray(best.center) - g
    side = "right" if float(np.dot(c, right)) > 0 else "left"
    along = float(np.dot(c, fwd))
    what = "the park" if best.kind == "park" else f"the {best.category}"
    if along < -8.0:
        return f"The destination is on your {side}, past {what}."
    if along > 8.0:
        return f"The destination is on your {side}, just before {what}."
    return f"The destination is on your {side}, at {what}."


def _nearest_point(b: Building, p: np.ndarray) -> np.ndarray:
    x0, y0, x1, y1 = b.footprint
    return np.array([min(max(p[0], x0), x1), min(max(p[1], y0), y1)])


def describe_route(region: CityRegion, path: Sequence[int], parts: Sequence[str] = PARTS) -> RouteInstruction:
    """The instruction of a node-index ``path`` (at least one edge) in ``region``.

    ``parts`` selects which of :data:`PARTS` go into ``text``; the parts are always all
    computed and returned, so one call serves every ablation.
    """
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise OptionError("parts", f"unknown instruction parts {bad}; choose from {', '.join(PARTS)}")
    if len(path) < 2:
        raise ValueError("a route needs at least one edge")
    pos = region.graph.positions
    legs = _legs(region, path)
    first_street, first_nodes = legs[0]
    h0 = _heading(pos[first_nodes[0]], pos[first_nodes[1]])
    toward = _next_cross_street(region, first_street, first_nodes)
    orientation = f"Head {compass(h0)} on {first_street}" + (f" toward {toward}." if toward else ".")
    sentences = []
    for k, (street, nodes) in enumerate(legs):
        length = region.graph.path_length([region.graph.node_ids[i] for i in nodes])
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
