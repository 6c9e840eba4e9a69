"""Shortest paths on a 2-D cost grid: A* and D* Lite (incremental replanning).

The grid graph is 8-connected over cells ``(r, c)`` with no corner cutting (a diagonal move
needs both orthogonal neighbours open), as in :mod:`lingonav.world.geodesic`. A move from
cell ``u`` to a neighbour ``v`` costs ``step * (w[u] + w[v]) / 2`` where ``step`` is 1 or
sqrt(2) cells times ``resolution`` and ``w >= 1`` is a per-cell weight (1 everywhere for
plain shortest paths; higher near obstacles to keep a margin). Blocked cells have no edges.
The heuristic is the octile distance times ``resolution``, admissible and consistent
because every weight is at least 1.

:class:`DStarLite` is the optimised D* Lite of Koenig & Likhachev ("D* Lite", AAAI 2002,
Fig. 4): it searches backwards from the goal, so when the robot moves only the key modifier
``km`` changes, and when cells change (a new obstacle seen) only the vertices whose edges
changed are updated and the search repairs from there. The first search is an A* from the
goal; later ones expand only what the change made inconsistent. The priority queue is a
binary heap with lazy deletion (stale entries are skipped when popped).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable

import numpy as np

SQRT2 = math.sqrt(2.0)
INF = math.inf
# Neighbour offsets: (dr, dc, step length in cells).
_NEIGHBOURS = ((-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
               (-1, -1, SQRT2), (-1, 1, SQRT2), (1, -1, SQRT2), (1, 1, SQRT2))  # fmt: skip

Cell = tuple[int, int]


class CostGrid:
    """Blocked cells and per-cell weights of a grid, with the edge costs both planners use."""

    def __init__(self, blocked: np.ndarray, weights: np.ndarray | None = None, resolution: float = 1.0) -> None:
        b = np.asarray(blocked, dtype=bool)
        self.h, self.w = b.shape
        self.resolution = float(resolution)
        self.blocked = b.reshape(-1).tolist()
        wt = np.ones(b.shape) if weights is None else np.asarray(weights, dtype=float)
        if wt.shape != b.shape or np.any(wt < 1.0):
            raise ValueError("weights must have the grid's shape and be >= 1")
        self.weight = wt.reshape(-1).tolist()

    def index(self, cell: Cell) -> int:
        return cell[0] * self.w + cell[1]

    def cell(self, i: int) -> Cell:
        return divmod(i, self.w)

    def neighbours(self, i: int) -> Iterable[tuple[int, float]]:
        """``(j, cost)`` for every edge out of cell ``i`` (none when ``i`` is blocked)."""
        blocked = self.blocked
        if blocked[i]:
            return
        r, c = divmod(i, self.w)
        wi = self.weight[i]
        for dr, dc, step in _NEIGHBOURS:
            rr, cc = r + dr, c + dc
            if rr < 0 or cc < 0 or rr >= self.h or cc >= self.w:
                continue
            j = rr * self.w + cc
            if blocked[j]:
                continue
            if dr and dc and (blocked[r * self.w + cc] or blocked[rr * self.w + c]):
                continue  # no corner cutting
            yield j, step * self.resolution * 0.5 * (wi + self.weight[j])

    def heuristic(self, i: int, j: int) -> float:
        """Octile distance in metres (a lower bound of every path cost)."""
        r0, c0 = divmod(i, self.w)
        r1, c1 = divmod(j, self.w)
        dr, dc = abs(r0 - r1), abs(c0 - c1)
        return self.resolution * (max(dr, dc) + (SQRT2 - 1.0) * min(dr, dc))

    def path_cost(self, path: list[Cell]) -> float:
        """Cost of a path of cells (``inf`` if two consecutive cells are not joined by an edge)."""
        total = 0.0
        for a, b in zip(path, path[1:]):
            costs = dict(self.neighbours(self.index(a)))
            j = self.index(b)
            if j not in costs:
                return INF
            total += costs[j]
        return total


def astar(grid: CostGrid, start: Cell, goal: Cell) -> tuple[list[Cell], float]:
    """A* from ``start`` to ``goal``: ``(path of cells, cost)``, or ``([], inf)`` when unreachable."""
    s, g = grid.index(start), grid.index(goal)
    if grid.blocked[s] or grid.blocked[g]:
        return [], INF
    dist = {s: 0.0}
    parent = {s: -1}
    heap = [(grid.heuristic(s, g), 0.0, s)]
    closed = set()
    while heap:
        _, d, u = heapq.heappop(heap)
        if u in closed:
            continue
        if u == g:
            path = []
            while u != -1:
                path.append(grid.cell(u))
                u = parent[u]
            return path[::-1], d
        closed.add(u)
        for v, cost in grid.neighbours(u):
            nd = d + cost
            if nd < dist.get(v, INF):
                dist[v] = nd
                parent[v] = u
                heapq.heappush(heap, (nd + grid.heuristic(v, g), nd, v))
    return [], INF


class DStarLite:
    """Incremental shortest paths from a moving start to a fixed goal (see the module docstring).

    Usage: ``p = DStarLite(grid, start, goal)``; ``p.path()`` plans (A*-like the first time);
    after the robot moves, ``p.move_start(cell)``; after cells change,
    ``p.update_cells(cells, blocked=..., weights=...)``; then ``p.path()`` repairs and returns
    the new optimal path.
    """

    def __init__(self, grid: CostGrid, start: Cell, goal: Cell) -> None:
        self.grid = grid
        n = grid.h * grid.w
        self.g = [INF] * n
        self.rhs = [INF] * n
        self.start = grid.index(start)
        self.goal = grid.index(goal)
        self.last = self.start
        self.km = 0.0
        self.heap: list[tuple[float, float, int]] = []
        self.key_of: dict[int, tuple[float, float]] = {}  # vertices in the queue and their keys
        self.rhs[self.goal] = 0.0
        self._push(self.goal, self._key(self.goal))
        #: Vertices expanded by the searches so far (a measure of the work done).
        self.expansions = 0

    # --- queue --------------------------------------------------------------------
    def _push(self, u: int, key: tuple[float, float]) -> None:
        self.key_of[u] = key
        heapq.heappush(self.heap, (key[0], key[1], u))

    def _top(self) -> tuple[tuple[float, float], int]:
        heap, key_of = self.heap, self.key_of
        while heap:
            k1, k2, u = heap[0]
            if key_of.get(u) == (k1, k2):
                return (k1, k2), u
            heapq.heappop(heap)  # stale entry
        return (INF, INF), -1

    def _key(self, u: int) -> tuple[float, float]:
        m = min(self.g[u], self.rhs[u])
        # Rounded: g + h of a vertex on a straight stretch equals the start's g up to float
        # noise, and a 1-ulp excess would end the search before it reached the start.
        return (round(m + self.grid.heuristic(self.start, u) + self.km, 9), round(m, 9))

    def _update_vertex(self, u: int) -> None:
        if self.g[u] != self.rhs[u]:
            self._push(u, self._key(u))
        else:
            self.key_of.pop(u, None)

    def _best_rhs(self, u: int) -> float:
        g = self.g
        return min((cost + g[v] for v, cost in self.grid.neighbours(u)), default=INF)

    # --- search -------------------------------------------------------------------
    def compute(self) -> None:
        """ComputeShortestPath: expand until the start is locally consistent and no queued key is smaller."""
        g, rhs = self.g, self.rhs
        while True:
            k_old, u = self._top()
            s = self.start
            if u < 0 or not (k_old < self._key(s) or rhs[s] > g[s]):
                return
            self.expansions += 1
            k_new = self._key(u)
            if k_old < k_new:
                self._push(u, k_new)
            elif g[u] > rhs[u]:  # over-consistent: settle it and relax its neighbours
                g[u] = rhs[u]
                self.key_of.pop(u, None)
                for v, cost in self.grid.neighbours(u):
                    if v != self.goal and cost + g[u] < rhs[v]:
                        rhs[v] = cost + g[u]
                        self._update_vertex(v)
            else:  # under-consistent: raise it and re-derive whoever depended on it
                g_old = g[u]
                g[u] = INF
                for v, cost in [*self.grid.neighbours(u), (u, 0.0)]:
                    if v != self.goal and (v == u or rhs[v] == cost + g_old):
                        rhs[v] = self._best_rhs(v)
                    self._update_vertex(v)

    def move_start(self, cell: Cell) -> None:
        """The robot is now at ``cell``."""
        new = self.grid.index(cell)
        if new != self.start:
            self.km += self.grid.heuristic(self.last, new)
            self.last = new
            self.start = new

    def update_cells(
        self, cells: Iterable[Cell], blocked: Iterable[bool] | None = None, weights: Iterable[float] | None = None
    ) -> None:
        """Change the blocked flag and/or weight of ``cells``; the vertices whose edges changed are updated."""
        cells = list(cells)
        idx = [self.grid.index(c) for c in cells]
        if blocked is not None:
            for i, b in zip(idx, blocked):
                self.grid.blocked[i] = bool(b)
        if weights is not None:
            for i, wt in zip(idx, weights):
                if wt < 1.0:
                    raise ValueError("weights must be >= 1")
                self.grid.weight[i] = float(wt)
        # Every edge that touches a changed cell, or cuts its corner, starts at that cell or
        # at one of its 8 neighbours: re-derive those vertices' rhs from scratch.
        affected: set[int] = set()
        w, h = self.grid.w, self.grid.h
        for i in idx:
            r, c = divmod(i, w)
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < h and 0 <= cc < w:
                        affected.add(rr * w + cc)
        for u in affected:
            if u != self.goal:
                self.rhs[u] = self._best_rhs(u)
            self._update_vertex(u)

    def path(self, max_len: int | None = None) -> list[Cell]:
        """Repair the search and return the optimal path from the start to the goal (``[]`` if none)."""
        self.compute()
        # The optimised search may stop with the start's g unset: rhs holds its cost (Koenig & Likhachev).
        if self.rhs[self.start] == INF:
            return []
        g = self.g
        u = self.start
        out = [self.grid.cell(u)]
        limit = max_len or self.grid.h * self.grid.w
        while u != self.goal and len(out) <= limit:
            best, best_v = INF, -1
            for v, cost in self.grid.neighbours(u):
                if cost + g[v] < best:
                    best, best_v = cost + g[v], v
            if best_v < 0:
                return []
            u = best_v
            out.append(self.grid.cell(u))
        return out

    @property
    def cost(self) -> float:
        """Cost of the current optimal path (after :meth:`path` or :meth:`compute`)."""
        return self.rhs[self.start] if self.start != self.goal else 0.0
