"""GraphSim: B agents on a navigation graph (viewpoints), stepped together.

Used by graph VLN (R2R-style), object-goal search (REVERIE / NAV-NF) and street route
following. Each agent stands on a node and has a heading (radians, lingonav convention:
0 faces +y / north, increasing clockwise; the direction from ``p`` to ``q`` is
``atan2(qx - px, qy - py)``).

Two action modes:

* ``"candidates"`` (R2R): action ``k >= 0`` moves to the agent's ``k``-th candidate (a
  neighbour of its node); the heading becomes the direction of travel, as in the R2R
  simulator's "teleport and face the new viewpoint". :attr:`GraphSim.STOP` (``-1``) ends the
  episode (outcome 1); :attr:`GraphSim.NOT_FOUND` (``-2``) ends it with outcome 2 (NAV-NF:
  "the target is not here"), only when ``allow_not_found``.
* ``"heading"`` (Touchdown / StreetLearn street graphs): :attr:`H_FORWARD`,
  :attr:`H_TURN_LEFT`, :attr:`H_TURN_RIGHT`; :attr:`H_STOP` (or ``STOP``) ends the episode;
  ``NOT_FOUND`` as above. Two rules for the moves (``heading_rule``):

  - ``"touchdown"`` (the default on graphs that carry the link headings of a Touchdown
    ``links.txt``, :meth:`NavGraph.link_headings`): the rules of Touchdown's
    ``base_navigator.py`` (lil-lab/touchdown), on the links file's own headings (degrees),
    each node's links in the file's order. FORWARD: when the heading is one of the node's link
    headings (to within 1e-6 degrees), go along that link, then face the new node's link
    heading closest to the heading travelled (``180 - ||h - c| - 180|``); when it is not (only
    possible at the start), stay and face the node's link heading closest to it. TURN_LEFT /
    TURN_RIGHT: face the node's link heading with the smallest ``(c - h) mod 360`` /
    ``(h - c) mod 360``, the current heading excluded (no other link: no change). Ties go to
    the link that comes first. When the node the move ends on (the current node for a turn)
    has fewer than 2 link headings, the action does nothing (the border of the graph).
    :attr:`forward_blocked` is set for a FORWARD that did not change the node. On graphs
    without link headings the link headings are the position bearings.
  - ``"bearing"`` (the default on other graphs, lingonav's earlier rule): headings are the
    bearings between node positions. FORWARD moves to the neighbour whose bearing is closest
    to the current heading, if that is within ``heading_tolerance_deg`` (else nothing happens
    and :attr:`forward_blocked` is set) and keeps the direction of travel; TURN_LEFT /
    TURN_RIGHT snap the heading to the next outgoing edge bearing counter-clockwise /
    clockwise.

Candidate headings (candidate mode): the bearings between the node positions, except on
graphs that carry a Touchdown ``links.txt``'s own headings (:meth:`NavGraph.link_headings`),
where each edge's heading is its link's (``candidate_headings="auto"``, the default; force
either with ``"bearings"`` / ``"links"``). On the real Touchdown graph the two agree on long
links (median 1.2 degrees on links of 8-15 m) but not on short ones: 603 links are shorter
than 0.5 m (panoramas at one spot), where a bearing is undefined or GPS noise (median 92
degrees off), while the link headings of a link and its reverse are exactly 180 degrees apart
on every link. Heading mode keeps the position bearings in its tables (its ``"bearing"`` rule
is defined on them).

Candidate order (both modes, :meth:`GraphSim.candidates` and
:meth:`GraphSim.candidate_arrays`): by relative heading ascending over ``(-pi, pi]``, from
just clockwise of directly behind, through 0 (straight ahead), to directly behind; ties
(neighbours in the same direction) by node id. A candidate within :data:`BEHIND_TOLERANCE`
(1e-9 rad) of directly behind has relative heading exactly ``+pi``, so after a move the
viewpoint just left is reliably the *last* candidate instead of flipping between first and
last with one-ulp rounding differences in ``atan2``.

Per-graph tables (neighbours padded to the maximum degree K, sorted by absolute heading,
their headings, elevations and edge lengths, and each node's rank in node-id order) are built
once per :class:`NavGraph` object and cached in a module-level ``WeakKeyDictionary``. The
candidate-mode step and the candidate listings are small numba loops over the agents on
those tables (a few dozen nanoseconds per agent); heading mode is numpy on ``(B, K)`` gathers.
:meth:`GraphSim.candidate_arrays` writes into caller-held buffers when given ``out`` (allocated
once, e.g. by :meth:`GraphSim.candidate_buffers`); without it every call returns new arrays.
"""

from __future__ import annotations

from enum import IntEnum

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from lingonav.errors import OptionError
from lingonav.world.navgraph import NavGraph

TWO_PI = 2.0 * math.pi
#: Radians: a candidate this close to directly behind the agent gets relative heading ``+pi``.
BEHIND_TOLERANCE = 1e-9


def wrap_to_pi(angle: np.ndarray | float) -> np.ndarray:
    """Wrap radians to ``(-pi, pi]``."""
    m = np.mod(np.pi - np.asarray(angle, dtype=np.float64), TWO_PI)
    m = np.where(m >= TWO_PI, 0.0, m)  # np.mod may return exactly 2 pi for a tiny negative
    return np.pi - m


def wrap_to_2pi(angle: np.ndarray | float) -> np.ndarray:
    """Wrap radians to ``[0, 2 pi)``."""
    m = np.mod(np.asarray(angle, dtype=np.float64), TWO_PI)
    return np.where(m >= TWO_PI, 0.0, m)


class GraphAction(IntEnum):
    """The graph tasks' non-move actions; ``k >= 0`` moves to candidate ``k``.

    The one source of these codes: GraphSim, the compiled task step, the task batches and the
    agents all use them.
    """

    STOP = -1  # end the episode here ("the goal is here")
    NOT_FOUND = -2  # end the episode answering that the target is not there (NAV-NF)
    NOOP = -3  # stay put for a step (a Gymnasium action beyond the viewpoint's candidates)


@dataclass(frozen=True)
class Candidate:
    """A viewpoint navigable in one step from an agent's node.

    Attributes:
        index: node index in the graph.
        node_id: the node's id.
        heading: absolute direction of the edge, radians in ``[0, 2 pi)`` (lingonav convention).
        rel_heading: ``heading`` minus the agent's heading, wrapped to ``(-pi, pi]``
            (negative = to the left).
        rel_elevation: ``atan2(dz, horizontal distance)`` between the two positions, radians.
        distance: edge length in metres.
    """

    index: int
    node_id: str
    heading: float
    rel_heading: float
    rel_elevation: float
    distance: float


@dataclass(frozen=True)
class GraphTables:
    """Neighbour tables of one graph, padded to K = max(max out-degree, 1) columns.

    Each row holds a node's neighbours sorted by absolute heading in ``[0, 2 pi)``, then by
    node id; columns at and beyond ``degree[i]`` are padding (``neighbors == -1``,
    ``valid == False``, zeros elsewhere).
    """

    neighbors: np.ndarray  # (N, K) int64
    headings: np.ndarray  # (N, K) float64, absolute edge directions
    elevations: np.ndarray  # (N, K) float64
    distances: np.ndarray  # (N, K) float64, edge lengths (the graph's weights)
    valid: np.ndarray  # (N, K) bool
    degree: np.ndarray  # (N,) int64
    id_rank: np.ndarray  # (N,) int64, position of each node in sorted node-id order
    neighbor_ranks: np.ndarray  # (N, K) int64, id_rank of each neighbour (-1 padding)
    max_degree: int  # the graph's true maximum out-degree (may be 0)
    #: ``(2, N, K)`` int64 whose rows are ``neighbors`` and ``neighbor_ranks`` (those are views
    #: of it), and ``(2, N, K)`` float64 whose rows are ``headings`` and ``distances``: one
    #: argument each for compiled callers (a numba call costs per argument).
    packed_int: np.ndarray | None = None
    packed_float: np.ndarray | None = None

    def __setstate__(self, state: dict) -> None:
        # Pickle stores views as copies: make the four tables views of the packed arrays again.
        self.__dict__.update(state)
        if self.packed_int is not None and self.packed_float is not None:
            for name, value in (("neighbors", self.packed_int[0]), ("neighbor_ranks", self.packed_int[1]),
                                ("headings", self.packed_float[0]), ("distances", self.packed_float[1])):  # fmt: skip
                object.__setattr__(self, name, value)


@dataclass(frozen=True)
class LinkTables:
    """Heading-mode ``"touchdown"`` tables: each node's links, padded to K columns, in the
    order of the node's link map (:class:`~lingonav.world.navgraph.LinkHeadings`)."""

    heading: np.ndarray  # (N, K) float64, degrees as in links.txt
    target: np.ndarray  # (N, K) int64, -1 padding
    length: np.ndarray  # (N, K) float64, metres (0 for a link back to the node itself)
    valid: np.ndarray  # (N, K) bool
    count: np.ndarray  # (N,) int64, number of distinct link headings
    from_links_file: bool  # False: headings are the position bearings


_TABLES: weakref.WeakKeyDictionary[NavGraph, GraphTables] = weakref.WeakKeyDictionary()
_TABLES_LINK_HEADINGS: weakref.WeakKeyDictionary[NavGraph, GraphTables] = weakref.WeakKeyDictionary()
_LINK_TABLES: weakref.WeakKeyDictionary[NavGraph, LinkTables] = weakref.WeakKeyDictionary()


def _edge_link_headings(graph: NavGraph, src: np.ndarray, dst: np.ndarray, bearing: np.ndarray) -> np.ndarray:
    """Radians in ``[0, 2 pi)`` of each edge ``src -> dst``: the heading of the first link the
    links file lists from ``src`` to ``dst`` (:meth:`NavGraph.link_headings`), else ``bearing``."""
    links = graph.link_headings()
    if links is None or len(src) == 0:
        return bearing
    n = len(graph)
    lsrc = np.repeat(np.arange(n, dtype=np.int64), np.diff(links.indptr))
    keys, first = np.unique(lsrc * n + links.target, return_index=True)
    want = src * n + dst
    at = np.minimum(np.searchsorted(keys, want), len(keys) - 1)
    hit = keys[at] == want
    out = bearing.copy()
    out[hit] = wrap_to_2pi(np.radians(links.heading[first[at[hit]]]))
    return out


def graph_tables(graph: NavGraph, headings: Literal["bearings", "links"] = "bearings") -> GraphTables:
    """The :class:`GraphTables` of ``graph``, built on first use and cached per graph object.
    ``headings``: the edges' headings are the position bearings, or (``"links"``) the links
    file's headings where the graph carries them (see the module docstring)."""
    if headings not in ("bearings", "links"):
        raise OptionError("candidate_headings", f"must be 'bearings' or 'links', got {headings!r}")
    cache = _TABLES if headings == "bearings" or graph.link_headings() is None else _TABLES_LINK_HEADINGS
    cached = cache.get(graph)
    if cached is not None:
        return cached
    n = len(graph)
    adj = graph.adjacency
    degree = np.diff(adj.indptr).astype(np.int64)
    src = np.repeat(np.arange(n, dtype=np.int64), degree)
    dst = adj.indices.astype(np.int64)
    delta = graph.positions[dst] - graph.positions[src]
    heading = wrap_to_2pi(np.arctan2(delta[:, 0], delta[:, 1]))
    if cache is _TABLES_LINK_HEADINGS:
        heading = _edge_link_headings(graph, src, dst, heading)
    elevation = np.arctan2(delta[:, 2], np.hypot(delta[:, 0], delta[:, 1]))
    id_rank = np.empty(n, dtype=np.int64)
    id_rank[np.argsort(np.asarray(graph.node_ids, dtype=object), kind="stable")] = np.arange(n)
    order = np.lexsort((id_rank[dst], heading, src))  # by source, then heading, then node id
    src, dst, heading, elevation = src[order], dst[order], heading[order], elevation[order]
    weight = adj.data.astype(np.float64)[order]
    max_degree = int(degree.max()) if n else 0
    k = max(max_degree, 1)
    col = np.arange(len(src)) - np.repeat(adj.indptr[:-1].astype(np.int64), degree)
    packed_int = np.full((2, n, k), -1, dtype=np.int64)
    packed_float = np.zeros((2, n, k))
    neighbors, headings, distances = packed_int[0], packed_float[0], packed_float[1]
    elevations = np.zeros((n, k))
    valid = np.zeros((n, k), dtype=bool)
    neighbors[src, col] = dst
    headings[src, col] = heading
    elevations[src, col] = elevation
    distances[src, col] = weight
    valid[src, col] = True
    neighbor_ranks = packed_int[1]
    neighbor_ranks[:] = np.where(valid, id_rank[np.maximum(neighbors, 0)], -1)
    tables = GraphTables(
        neighbors, headings, elevations, distances, valid, degree, id_rank, neighbor_ranks, max_degree, packed_int,
        packed_float,
    )  # fmt: skip
    cache[graph] = tables
    return tables


def link_tables(graph: NavGraph) -> LinkTables:
    """The :class:`LinkTables` of ``graph`` (its links file's headings, else the position
    bearings in degrees), built on first use and cached per graph object."""
    cached = _LINK_TABLES.get(graph)
    if cached is not None:
        return cached
    n = len(graph)
    links = graph.link_headings()
    if links is None:
        t = graph_tables(graph)
        tables = LinkTables(
            np.where(t.valid, np.degrees(t.headings), 0.0), t.neighbors.copy(), t.distances.copy(), t.valid.copy(),
            t.degree.copy(), False,
        )  # fmt: skip
    else:
        count = np.diff(links.indptr)
        k = max(int(count.max()) if n else 0, 1)
        src = np.repeat(np.arange(n, dtype=np.int64), count)
        col = np.arange(len(src)) - np.repeat(links.indptr[:-1], count)
        heading = np.zeros((n, k))
        target = np.full((n, k), -1, dtype=np.int64)
        length = np.zeros((n, k))
        valid = np.zeros((n, k), dtype=bool)
        heading[src, col] = links.heading
        target[src, col] = links.target
        valid[src, col] = True
        if len(src):
            length[src, col] = np.asarray(graph.adjacency[src, links.target]).reshape(-1)
        tables = LinkTables(heading, target, length, valid, count.astype(np.int64), True)
    _LINK_TABLES[graph] = tables
    return tables


@numba.njit(cache=True)
def _relative_heading(absolute: float, heading: float) -> float:
    """``absolute - heading`` wrapped to ``(-pi, pi]``, directly behind (within
    BEHIND_TOLERANCE) exactly ``+pi``. Both angles must be in ``[0, 2 pi)``, so one
    correction by ``2 pi`` suffices (no float modulo in the inner loop)."""
    rel = absolute - heading
    if rel > math.pi:
        rel -= TWO_PI
    elif rel <= -math.pi:
        rel += TWO_PI
    if abs(rel) >= math.pi - BEHIND_TOLERANCE:
        rel = math.pi
    return rel


@numba.njit(cache=True, inline="always")
def _rotation_start(
    headings: np.ndarray, ranks: np.ndarray, d: int, node: int, heading: float, rels: np.ndarray
) -> int:
    """Fill ``rels[:d]`` with the relative headings of ``node``'s table columns. A row is
    sorted by absolute heading, so the candidate order (relative heading, then node id) is
    almost always the row rotated: then return the column that comes first; return -1 when a
    tie or the "directly behind" snap breaks the rotation.

    The (heading, rank) keys are distinct, and a cyclic sequence of distinct keys is a
    rotation of its sorted order exactly when it descends at most once going round.
    """
    descents = 0
    start = 0
    tail_rel = _relative_heading(headings[node, d - 1], heading)
    last_rel = tail_rel
    last_rank = ranks[node, d - 1]
    for j in range(d):
        rel = _relative_heading(headings[node, j], heading) if j < d - 1 else tail_rel
        rank = ranks[node, j]
        rels[j] = rel
        if rel < last_rel or (rel == last_rel and rank < last_rank):
            descents += 1
            start = j
        last_rel, last_rank = rel, rank
    return start if descents <= 1 else -1


@numba.njit(cache=True, inline="always")
def _order_candidates(
    headings: np.ndarray,
    ranks: np.ndarray,
    degree: np.ndarray,
    node: int,
    heading: float,
    cols: np.ndarray,
    rels: np.ndarray,
) -> int:
    """Fill ``cols[:d]`` with the table columns of ``node``'s candidates in candidate order
    (relative heading, then node id) and ``rels[:d]`` with the relative heading *per table
    column*; returns the degree d."""
    d = degree[node]
    if d == 0:
        return 0
    start = _rotation_start(headings, ranks, d, node, heading, rels)
    if start >= 0:
        for m in range(d):
            j = start + m
            cols[m] = j if j < d else j - d
        return d
    for j in range(d):  # insertion sort of the columns by (relative heading, node id)
        rel = rels[j]
        rank = ranks[node, j]
        p = j
        while p > 0:
            c = cols[p - 1]
            if rels[c] < rel or (rels[c] == rel and ranks[node, c] < rank):
                break
            cols[p] = c
            p -= 1
        cols[p] = j
    return d


@numba.njit(cache=True, inline="always")
def _candidate_column(
    headings: np.ndarray, ranks: np.ndarray, degree: np.ndarray, node: int, heading: float, k: int,
    cols: np.ndarray, rels: np.ndarray,
) -> int:
    """The table column of ``node``'s candidate ``k`` for an agent facing ``heading``
    (``cols`` / ``rels``: scratch of the table's width)."""
    d = degree[node]
    start = _rotation_start(headings, ranks, d, node, heading, rels)
    if start >= 0:
        c = start + k
        return c - d if c >= d else c
    _order_candidates(headings, ranks, degree, node, heading, cols, rels)
    return cols[k]


@numba.njit(cache=True)
def candidate_rows_kernel(
    neighbors: np.ndarray,
    headings: np.ndarray,
    distances: np.ndarray,
    degree: np.ndarray,
    ranks: np.ndarray,
    rows: np.ndarray,
    nodes: np.ndarray,
    agent_headings: np.ndarray,
    out_index: np.ndarray,
    out_rel: np.ndarray,
    out_dist: np.ndarray,
    out_mask: np.ndarray,
) -> None:
    """Rows ``rows`` of the padded candidate tables (candidate order), for the agents at
    ``nodes[i]`` facing ``agent_headings[i]``; outputs may have any numeric dtypes."""
    width = neighbors.shape[1]
    cols = np.empty(width, dtype=np.int64)
    rels = np.empty(width)
    k_out = out_index.shape[1]
    for m in range(rows.shape[0]):
        i = rows[m]
        node = nodes[i]
        d = _order_candidates(headings, ranks, degree, node, agent_headings[i], cols, rels)
        for k in range(k_out):
            if k < d:
                out_index[i, k] = neighbors[node, cols[k]]
                out_rel[i, k] = rels[cols[k]]
                out_dist[i, k] = distances[node, cols[k]]
                out_mask[i, k] = 1
            else:
                out_index[i, k] = -1
                out_rel[i, k] = 0.0
                out_dist[i, k] = 0.0
                out_mask[i, k] = 0


@numba.njit(cache=True)
def _candidate_step_kernel(
    neighbors: np.ndarray,
    headings: np.ndarray,
    distances: np.ndarray,
    degree: np.ndarray,
    ranks: np.ndarray,
    actions: np.ndarray,
    allow_not_found: bool,
    nodes: np.ndarray,
    agent_headings: np.ndarray,
    path_length: np.ndarray,
    steps: np.ndarray,
    done: np.ndarray,
    outcome: np.ndarray,
) -> int:
    """One candidate-mode step, in place. Returns -1, or the first running agent whose
    action is invalid (then nothing has changed)."""
    b = nodes.shape[0]
    for i in range(b):
        if done[i]:
            continue
        a = actions[i]
        if not (a == -1 or (a == -2 and allow_not_found) or (a >= 0 and a < degree[nodes[i]])):
            return i
    width = neighbors.shape[1]
    cols = np.empty(width, dtype=np.int64)
    rels = np.empty(width)
    for i in range(b):
        if done[i]:
            continue
        a = actions[i]
        steps[i] += 1
        if a >= 0:
            node = nodes[i]
            c = _candidate_column(headings, ranks, degree, node, agent_headings[i], a, cols, rels)
            path_length[i] += distances[node, c]
            agent_headings[i] = headings[node, c]
            nodes[i] = neighbors[node, c]
        elif a == -1:
            done[i] = True
            outcome[i] = 1
        else:
            done[i] = True
            outcome[i] = 2
    return -1


class GraphSim:
    """B agents on one navigation graph, stepped together.

    Args:
        graph: the navigation graph.
        num_agents: batch size B.
        allow_not_found: accept :attr:`NOT_FOUND` (NAV-NF); otherwise it raises ``ValueError``.
        action_mode: ``"candidates"`` or ``"heading"`` (see the module docstring).
        heading_rule: heading mode's rule, ``"touchdown"`` (Touchdown's ``base_navigator``
            on the links file's headings), ``"bearing"`` (position bearings, FORWARD within
            ``heading_tolerance_deg``) or ``"auto"`` (default: ``"touchdown"`` when the graph
            carries link headings, i.e. it was read from Touchdown files, else ``"bearing"``).
            Resolved in :attr:`heading_rule`.
        heading_tolerance_deg: heading mode, ``"bearing"`` rule: FORWARD moves only along an
            edge within this many degrees of the current heading.
        candidate_headings: candidate mode's edge headings: ``"auto"`` (default: the links
            file's headings on graphs that carry them, else the position bearings),
            ``"bearings"`` or ``"links"`` (see the module docstring). Heading mode always
            lists candidates by the position bearings.

    State (arrays of length B, updated in place; write into them, do not rebind them: they are
    rows of packed arrays that the compiled task steps read):
        nodes: node index of each agent.
        headings: radians in ``[0, 2 pi)``.
        path_length: metres travelled since reset (sum of the edge lengths walked).
        steps: actions taken since reset while running (moves, turns and the final STOP or
            NOT_FOUND all count; actions sent after the episode ended do not).
        done: the episode has ended.
        outcome: ``RUNNING`` (0), ``STOPPED`` (1) or ``FOUND_NOTHING`` (2, NOT_FOUND).
        forward_blocked: heading mode, the last step was a FORWARD that did not move the agent
            (``"bearing"``: no edge in tolerance; ``"touchdown"``: see the module docstring).
    """

    STOP = GraphAction.STOP
    NOT_FOUND = GraphAction.NOT_FOUND
    # Heading-mode actions (street graphs).
    H_FORWARD = 0
    H_TURN_LEFT = 1
    H_TURN_RIGHT = 2
    H_STOP = 3
    # Outcomes.
    RUNNING = 0
    STOPPED = 1
    FOUND_NOTHING = 2

    def __init__(
        self,
        graph: NavGraph,
        num_agents: int = 1,
        *,
        allow_not_found: bool = False,
        action_mode: Literal["candidates", "heading"] = "candidates",
        heading_tolerance_deg: float = 45.0,
        heading_rule: Literal["auto", "touchdown", "bearing"] = "auto",
        candidate_headings: Literal["auto", "bearings", "links"] = "auto",
    ) -> None:
        if int(num_agents) < 1:
            raise OptionError("num_agents", f"must be >= 1, got {num_agents}")
        if action_mode not in ("candidates", "heading"):
            raise OptionError("action_mode", f"must be 'candidates' or 'heading', got {action_mode!r}")
        if heading_rule not in ("auto", "touchdown", "bearing"):
            raise OptionError("heading_rule", f"must be 'auto', 'touchdown' or 'bearing', got {heading_rule!r}")
        if not (0.0 <= heading_tolerance_deg <= 180.0):
            raise OptionError("heading_tolerance_deg", f"must be in [0, 180], got {heading_tolerance_deg}")
        if len(graph) == 0:
            raise ValueError("GraphSim needs a graph with at least one node")
        self.graph = graph
        self.num_agents = int(num_agents)
        self.allow_not_found = bool(allow_not_found)
        self.action_mode = action_mode
        self.heading_tolerance = math.radians(heading_tolerance_deg)
        if candidate_headings not in ("auto", "bearings", "links"):
            raise OptionError("candidate_headings", f"must be 'auto', 'bearings' or 'links', got {candidate_headings!r}")
        self.tables = graph_tables(graph, "links" if action_mode == "candidates" and candidate_headings != "bearings" else "bearings")
        #: Heading mode's rule, resolved (``"touchdown"`` or ``"bearing"``; see the module docstring).
        self.heading_rule: str = heading_rule
        self._links: LinkTables | None = None
        if action_mode == "heading":
            if heading_rule == "auto":
                self.heading_rule = "touchdown" if graph.link_headings() is not None else "bearing"
            if self.heading_rule == "touchdown":
                self._links = link_tables(graph)
        #: K, the width of :meth:`candidate_arrays` (the graph's maximum out-degree).
        self.max_candidates = self.tables.max_degree
        b = self.num_agents
        # The state arrays are rows of three packed arrays (one argument each for compiled callers).
        self._ints = np.zeros((3, b), dtype=np.int64)
        self._floats = np.zeros((2, b))
        self._flags = np.zeros((3, b), dtype=bool)
        self._bind_state()
        self._all_initialised = False
        self._all_agents = np.arange(b, dtype=np.int64)  # the rows of candidate_arrays
        self._batch_shape = (b,)
        self._table_shape = (b, self.max_candidates)

    def _bind_state(self) -> None:
        """The state arrays as rows of the packed ones."""
        self.nodes, self.steps, self.outcome = self._ints
        self.headings, self.path_length = self._floats
        self.done, self.forward_blocked, self._initialised = self._flags

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_state()  # pickle stores views as copies: rows of the packed arrays again

    # --- episode control -----------------------------------------------------------------
    def _agent_indices(self, agents: Sequence[int] | np.ndarray | None) -> np.ndarray:
        if agents is None:
            return np.arange(self.num_agents)
        idx = np.asarray(agents).reshape(-1)
        if idx.size and idx.dtype.kind not in "iu":
            raise ValueError(f"agents must be integer indices, got dtype {idx.dtype}")
        idx = idx.astype(np.int64)
        bad = (idx < 0) | (idx >= self.num_agents)
        if bad.any():
            raise ValueError(f"agent index {int(idx[bad][0])} out of range 0..{self.num_agents - 1}")
        if len(np.unique(idx)) != len(idx):
            raise ValueError("agents lists an agent more than once")
        return idx

    def _node_indices(self, nodes: Sequence[str] | np.ndarray, agent_idx: np.ndarray) -> np.ndarray:
        n = len(agent_idx)
        arr = np.asarray(nodes) if not isinstance(nodes, str) else np.asarray([nodes])
        if arr.shape != (n,):
            raise ValueError(f"reset needs {n} nodes (one per reset agent), got shape {arr.shape}")
        if arr.dtype.kind in "iu":
            out = arr.astype(np.int64)
            bad = (out < 0) | (out >= len(self.graph))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise ValueError(
                    f"agent {int(agent_idx[k])}: node index {int(out[k])} out of range 0..{len(self.graph) - 1}"
                )
            return out
        out = np.empty(n, dtype=np.int64)
        for k, node in enumerate(arr.tolist()):
            if not isinstance(node, str):
                raise ValueError(f"agent {int(agent_idx[k])}: node {node!r} is neither a node id nor an index")
            try:
                out[k] = self.graph.index(node)
            except KeyError as e:
                raise KeyError(f"agent {int(agent_idx[k])}: {e.args[0]}") from None
        return out

    def reset(
        self,
        nodes: Sequence[str] | np.ndarray,
        headings: np.ndarray | None = None,
        agents: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        """Place agents on nodes and clear their episode state.

        Args:
            nodes: one node id (str) or node index (int array) per reset agent.
            headings: radians (scalar or one per reset agent); default 0 (north).
            agents: indices of the agents to reset; default all.

        Raises:
            KeyError: an unknown node id (naming the agent and the graph).
            ValueError: shapes that do not match, an index out of range, a non-finite heading.
        """
        idx = self._agent_indices(agents)
        node_idx = self._node_indices(nodes, idx)
        if headings is None:
            head = np.zeros(len(idx))
        else:
            head = np.asarray(headings, dtype=np.float64)
            head = np.broadcast_to(head, (len(idx),)) if head.ndim == 0 else head
            if head.shape != (len(idx),):
                raise ValueError(f"reset needs {len(idx)} headings, got shape {head.shape}")
            if not np.all(np.isfinite(head)):
                k = int(np.flatnonzero(~np.isfinite(head))[0])
                raise ValueError(f"agent {int(idx[k])}: heading {head[k]} is not finite")
        self.nodes[idx] = node_idx
        self.headings[idx] = wrap_to_2pi(head)
        self.path_length[idx] = 0.0
        self.steps[idx] = 0
        self.done[idx] = False
        self.outcome[idx] = self.RUNNING
        self.forward_blocked[idx] = False
        self._initialised[idx] = True

    def place(self, agent: int, node: int, heading: float) -> None:
        """:meth:`reset` of one agent without the checks, for callers that hold a valid agent
        index, node index and finite heading (the task batches, once per autoreset)."""
        self.nodes[agent] = node
        h = heading % TWO_PI
        self.headings[agent] = 0.0 if h >= TWO_PI else h  # % may give exactly 2 pi for a tiny negative
        self.path_length[agent] = 0.0
        self.steps[agent] = 0
        self.done[agent] = False
        self.outcome[agent] = self.RUNNING
        self.forward_blocked[agent] = False
        self._initialised[agent] = True

    # --- candidates ------------------------------------------------------------------------
    @property
    def num_candidates(self) -> np.ndarray:
        """``(B,)`` number of candidates (out-degree) at each agent's node."""
        return self.tables.degree[self.nodes]

    @property
    def node_ids(self) -> list[str]:
        """The node id of each agent."""
        ids = self.graph.node_ids
        return [ids[i] for i in self.nodes.tolist()]

    def candidate_buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """New ``(B, K)`` arrays for :meth:`candidate_arrays`'s ``out``: int64 node indices,
        float64 relative headings and distances, and a bool mask."""
        b, k = self.num_agents, self.max_candidates
        return (
            np.empty((b, k), dtype=np.int64), np.empty((b, k)), np.empty((b, k)), np.empty((b, k), dtype=bool),
        )  # fmt: skip

    def candidate_arrays(
        self, out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every agent's candidates as padded ``(B, K)`` arrays, K = the graph's max degree.

        Args:
            out: four ``(B, K)`` arrays to write into instead of allocating new ones (e.g. from
                :meth:`candidate_buffers`, allocated once; any numeric dtypes, e.g. float32
                headings or an int8 mask). Every entry is written. They are returned, so the next
                call with the same ``out`` overwrites what this one returned: copy what you keep.

        Returns:
            ``(node_indices, rel_headings, distances, mask)``: node indices (``-1`` padding),
            relative headings in ``(-pi, pi]`` and edge lengths in metres (``0`` padding), and
            the bool mask of real entries. Column ``k`` is candidate ``k`` of :meth:`candidates`.
            Without ``out`` the arrays are new on every call.

        Raises:
            ValueError: an ``out`` array whose shape is not ``(B, K)``.
        """
        t = self.tables
        if out is None:
            out = self.candidate_buffers()
        else:
            shape = self._table_shape
            if len(out) != 4 or out[0].shape != shape or out[1].shape != shape or out[2].shape != shape or out[3].shape != shape:
                got = [getattr(a, "shape", None) for a in out]
                raise ValueError(f"candidate_arrays(out=...) needs four arrays of shape {shape}, got shapes {got}")
        idx, rel, dist, mask = out
        candidate_rows_kernel(
            t.neighbors, t.headings, t.distances, t.degree, t.neighbor_ranks,
            self._all_agents, self.nodes, self.headings, idx, rel, dist, mask,
        )  # fmt: skip
        return idx, rel, dist, mask

    def candidates(self, agent: int) -> list[Candidate]:
        """Candidates of one agent in candidate order (relative heading from ``-pi`` to
        ``pi``, then node id; see the module docstring); action ``k`` moves to element ``k``."""
        if not 0 <= agent < self.num_agents:
            raise ValueError(f"agent index {agent} out of range 0..{self.num_agents - 1}")
        t = self.tables
        node = int(self.nodes[agent])
        width = t.neighbors.shape[1]
        cols = np.empty(width, dtype=np.int64)
        rels = np.empty(width)
        d = _order_candidates(t.headings, t.neighbor_ranks, t.degree, node, float(self.headings[agent]), cols, rels)
        ids = self.graph.node_ids
        out = []
        for c in cols[:d].tolist():
            r = rels[c]
            j = int(t.neighbors[node, c])
            out.append(
                Candidate(
                    index=j,
                    node_id=ids[j],
                    heading=float(t.headings[node, c]),
                    rel_heading=float(r),
                    rel_elevation=float(t.elevations[node, c]),
                    distance=float(t.distances[node, c]),
                )
            )
        return out

    # --- stepping --------------------------------------------------------------------------
    def _as_actions(self, actions: np.ndarray) -> np.ndarray:
        if isinstance(actions, np.ndarray) and actions.dtype == np.int64 and actions.shape == self._batch_shape:
            return actions  # the common case, without the conversions below
        a = np.asarray(actions)
        if a.shape != (self.num_agents,):
            raise ValueError(f"step needs one action per agent, shape ({self.num_agents},), got shape {a.shape}")
        if a.dtype.kind not in "iu":
            raise ValueError(f"actions must be integers, got dtype {a.dtype}")
        return a.astype(np.int64, copy=False)

    def _raise_bad_action(self, a: np.ndarray, bad: np.ndarray) -> None:
        i = int(np.flatnonzero(bad)[0])
        k = int(a[i])
        node = self.graph.node_ids[int(self.nodes[i])]
        if k == self.NOT_FOUND:
            raise ValueError(
                f"agent {i}: NOT_FOUND ({self.NOT_FOUND}) is not allowed; create the GraphSim with allow_not_found=True"
            )
        if self.action_mode == "heading":
            raise ValueError(
                f"agent {i}: action {k} is not a heading-mode action (FORWARD=0, TURN_LEFT=1, TURN_RIGHT=2, "
                f"STOP=3 or {self.STOP}" + (f", NOT_FOUND={self.NOT_FOUND}" if self.allow_not_found else "") + ")"
            )
        deg = int(self.tables.degree[self.nodes[i]])
        raise ValueError(
            f"agent {i}: candidate k={k} out of range; viewpoint {node!r} has {deg} candidates "
            f"(0..{deg - 1}), STOP={self.STOP}" + (f", NOT_FOUND={self.NOT_FOUND}" if self.allow_not_found else "")
        )

    def step(self, actions: np.ndarray) -> None:
        """Apply one action per agent (``(B,)`` ints). Actions of agents whose episode has
        ended are ignored (not even validated).

        Raises:
            ValueError: naming the agent and the action, for a candidate index out of range,
                an unknown heading-mode action, or NOT_FOUND when it is not allowed. No agent
                moves when one action is invalid.
            RuntimeError: an agent has not been reset.
        """
        a = self._as_actions(actions)
        if not self._all_initialised:
            if not self._initialised.all():
                k = int(np.flatnonzero(~self._initialised)[0])
                raise RuntimeError(f"agent {k} has not been reset; call reset() before step()")
            self._all_initialised = True
        if self.action_mode == "candidates":
            t = self.tables
            bad = _candidate_step_kernel(
                t.neighbors, t.headings, t.distances, t.degree, t.neighbor_ranks, a, self.allow_not_found,
                self.nodes, self.headings, self.path_length, self.steps, self.done, self.outcome,
            )  # fmt: skip
            if bad >= 0:
                flags = np.zeros(self.num_agents, dtype=bool)
                flags[bad] = True
                self._raise_bad_action(a, flags)
            return
        # Heading mode (street graphs): numpy on (B, K) gathers.
        running = ~self.done
        stop_action = (a == self.STOP) | (a == self.H_STOP)
        not_found_action = a == self.NOT_FOUND
        move_ok = (a >= self.H_FORWARD) & (a <= self.H_TURN_RIGHT)
        ok = stop_action | (not_found_action & self.allow_not_found) | move_ok
        bad = running & ~ok
        if bad.any():
            self._raise_bad_action(a, bad)
        self.forward_blocked[:] = False
        self._step_headings(running, a)
        stop = running & stop_action
        not_found = running & not_found_action
        self.outcome[stop] = self.STOPPED
        self.outcome[not_found] = self.FOUND_NOTHING
        self.done |= stop | not_found
        self.steps += running

    def _move(self, agents: np.ndarray, cols: np.ndarray) -> None:
        """Move ``agents`` along table column ``cols`` of their nodes, facing the direction of travel."""
        t = self.tables
        nodes = self.nodes[agents]
        self.path_length[agents] += t.distances[nodes, cols]
        self.headings[agents] = t.headings[nodes, cols]
        self.nodes[agents] = t.neighbors[nodes, cols]

    def _step_touchdown(self, running: np.ndarray, a: np.ndarray) -> None:
        """Heading mode, ``"touchdown"`` rule (see the module docstring), vectorised over agents."""
        lt = self._links
        assert lt is not None
        act = np.flatnonzero(running & (a >= self.H_FORWARD) & (a <= self.H_TURN_RIGHT))
        if len(act) == 0:
            return
        acts = a[act]
        node = self.nodes[act]
        rows = np.arange(len(act))
        # The heading in degrees; rounded so a link heading that went through radians compares exactly.
        c = np.round(np.degrees(self.headings[act]), 9)
        head, valid = lt.heading[node], lt.valid[node]
        same = valid & (np.abs(np.mod(head - c[:, None] + 180.0, 360.0) - 180.0) < 1e-6)
        matched = same.any(axis=1)
        mcol = same.argmax(axis=1)
        c = np.where(matched, head[rows, mcol], c)  # the link's own value
        new_node = node.copy()
        new_head = c.copy()
        length = np.zeros(len(act))
        f = np.flatnonzero(acts == self.H_FORWARD)
        if len(f):
            go = f[matched[f]]
            new_node[go] = lt.target[node[go], mcol[go]]
            length[go] = lt.length[node[go], mcol[go]]
            hn, vn = lt.heading[new_node[f]], lt.valid[new_node[f]]
            diff = 180.0 - np.abs(np.abs(hn - c[f, None]) - 180.0)
            diff[~vn] = np.inf
            col = diff.argmin(axis=1)
            has = vn.any(axis=1)
            new_head[f[has]] = hn[has, col[has]]
        for action, sign in ((self.H_TURN_LEFT, -1.0), (self.H_TURN_RIGHT, 1.0)):
            t = np.flatnonzero(acts == action)
            if len(t) == 0:
                continue
            ht = head[t]
            sweep = np.mod(c[t, None] - ht, 360.0) if sign < 0 else np.mod(ht - c[t, None], 360.0)
            usable = valid[t] & ~same[t]
            sweep[~usable] = np.inf
            col = sweep.argmin(axis=1)
            has = usable.any(axis=1)
            new_head[t[has]] = ht[has, col[has]]
        ok = lt.count[new_node] >= 2  # the border rule: a node with fewer than 2 links refuses the move
        fwd = acts == self.H_FORWARD
        self.forward_blocked[act[fwd & ~(ok & (new_node != node))]] = True
        moved = act[ok]
        self.nodes[moved] = new_node[ok]
        self.headings[moved] = wrap_to_2pi(np.radians(new_head[ok]))
        self.path_length[moved] += length[ok]

    def _step_headings(self, running: np.ndarray, a: np.ndarray) -> None:
        if self._links is not None:
            self._step_touchdown(running, a)
            return
        t = self.tables
        fwd = np.flatnonzero(running & (a == self.H_FORWARD))
        if len(fwd):
            nodes = self.nodes[fwd]
            off = np.abs(wrap_to_pi(t.headings[nodes] - self.headings[fwd, None]))
            off[~t.valid[nodes]] = np.inf
            col = np.argmin(off, axis=1)
            within = off[np.arange(len(fwd)), col] <= self.heading_tolerance + 1e-12
            self.forward_blocked[fwd[~within]] = True
            if within.any():
                self._move(fwd[within], col[within])
        for action, sign in ((self.H_TURN_LEFT, -1.0), (self.H_TURN_RIGHT, 1.0)):
            turning = np.flatnonzero(running & (a == action))
            if len(turning) == 0:
                continue
            nodes = self.nodes[turning]
            # Angle to each edge direction, measured the way we turn, in (0, 2 pi]: an edge we
            # already face counts as a full turn, so the heading moves on to the next edge.
            sweep = np.mod(sign * (t.headings[nodes] - self.headings[turning, None]), TWO_PI)
            sweep[sweep < 1e-9] = TWO_PI
            sweep[~t.valid[nodes]] = np.inf
            col = np.argmin(sweep, axis=1)
            has_edges = t.degree[nodes] > 0
            self.headings[turning[has_edges]] = t.headings[nodes[has_edges], col[has_edges]]
