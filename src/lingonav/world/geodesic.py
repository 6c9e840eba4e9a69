"""Geodesic distances on a Scene's occupancy grid, for agents that move continuously.

The agent is a disc of radius ``radius``: a cell is *traversable* when its centre is more
than ``radius`` from every blocked cell (an exact Euclidean distance transform). Distances
are shortest paths over the 8-connected graph of traversable cells (no corner cutting),
computed with SciPy's multi-source Dijkstra, so they are never shorter than the straight
line. Unreachable cells hold ``inf`` and are flagged in ``reachable``; no value is NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from lingonav.world.scene import FREE, Scene


def traversable_mask(scene: Scene, radius: float = 0.0) -> np.ndarray:
    """Cells an agent (a disc of ``radius`` metres) may stand in (cached per radius).

    A cell qualifies when its centre keeps the disc clear of walls and objects and, for a
    radius larger than a cell, it lies in a passage at least two cells wide: a morphological opening
    with a 2x2 square removes one-cell slivers (a gap between furniture exactly as wide as
    the agent), which a disc moving in fixed steps and fixed turns could enter only by luck
    of alignment, and which would then make geodesic distances promise routes no agent can
    follow.
    """
    key = ("traversable", round(float(radius), 6))
    if key not in scene.cache:
        free = scene.occupancy == FREE
        if radius <= 0:
            mask = free
        else:
            # Distance from each free cell centre to the nearest blocked cell centre, minus half
            # a cell: the distance to that cell's boundary.
            clearance = ndimage.distance_transform_edt(free) * scene.resolution - 0.5 * scene.resolution
            mask = free & (clearance >= radius - 1e-9)
            if scene.resolution < radius:  # on coarse grids a one-cell passage is a real one
                mask = ndimage.binary_opening(mask, structure=np.ones((2, 2), dtype=bool))
        scene.cache[key] = mask
    return scene.cache[key]


def grid_graph(mask: np.ndarray, resolution: float) -> csr_matrix:
    """Sparse 8-connected graph over the ``True`` cells of ``mask`` (cell index = r * W + c)."""
    h, w = mask.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, wts = [], [], []
    diag = resolution * np.sqrt(2.0)
    for dr, dc, wt in ((0, 1, resolution), (1, 0, resolution), (1, 1, diag), (1, -1, diag)):
        # Source cells (r, c) and their targets (r + dr, c + dc); dr is never negative.
        r0, r1 = 0, h - dr
        c0, c1 = max(0, -dc), w - max(0, dc)
        src = mask[r0:r1, c0:c1]
        dst = mask[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        ok = src & dst
        if dr and dc:  # no corner cutting: both orthogonal neighbours must be open too
            ok &= mask[r0:r1, c0 + dc : c1 + dc] & mask[r0 + dr : r1 + dr, c0:c1]
        s = idx[r0:r1, c0:c1][ok]
        t = idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok]
        rows += [s, t]
        cols += [t, s]
        wts += [np.full(len(s), wt), np.full(len(s), wt)]
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    return csr_matrix((np.concatenate(wts), (r, c)), shape=(h * w, h * w))


@dataclass
class DistanceField:
    """Geodesic distance (metres) from every cell to the nearest goal cell.

    Attributes:
        distance: ``(H, W)`` float array; ``inf`` where no path exists or the cell is not
            traversable.
        reachable: ``(H, W)`` bool array, ``True`` where ``distance`` is finite.
        goal_mask: the goal cells actually used (goal cells that are traversable).
    """

    distance: np.ndarray
    reachable: np.ndarray
    goal_mask: np.ndarray
    scene_origin: tuple[float, float]
    resolution: float

    def at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Distance at world point(s) ``(x, y)`` (the value of the containing cell; ``inf`` outside)."""
        c = np.floor((np.asarray(x, dtype=float) - self.scene_origin[0]) / self.resolution).astype(np.int64)
        r = np.floor((np.asarray(y, dtype=float) - self.scene_origin[1]) / self.resolution).astype(np.int64)
        h, w = self.distance.shape
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        out = np.full(np.shape(r), np.inf)
        out[inside] = self.distance[r[inside], c[inside]]
        return out


def _graph(scene: Scene, radius: float) -> csr_matrix:
    key = ("grid_graph", round(float(radius), 6))
    if key not in scene.cache:
        scene.cache[key] = grid_graph(traversable_mask(scene, radius), scene.resolution)
    return scene.cache[key]


def snap_to_traversable(scene: Scene, x: float, y: float, radius: float = 0.0) -> tuple[int, int]:
    """The traversable cell nearest to world point ``(x, y)``; ``ValueError`` when there is none."""
    mask = traversable_mask(scene, radius)
    r, c = scene.world_to_cell(x, y)
    r, c = int(r), int(c)
    if scene.in_bounds(np.int64(r), np.int64(c)) and mask[r, c]:
        return r, c
    rr, cc = np.nonzero(mask)
    if len(rr) == 0:
        raise ValueError(f"scene {scene.id!r} has no traversable cell for radius {radius}")
    k = int(np.argmin((rr - r) ** 2 + (cc - c) ** 2))
    return int(rr[k]), int(cc[k])


def distance_field(
    scene: Scene,
    goals: np.ndarray | list[tuple[float, float]] | tuple[float, float],
    radius: float = 0.0,
    *,
    snap: bool = True,
) -> DistanceField:
    """Geodesic distance field to a goal set.

    Args:
        scene: the scene.
        goals: either a boolean ``(H, W)`` mask of goal cells (e.g. every cell of every
            bedroom), or one or more world points ``(x, y)``.
        radius: agent radius in metres.
        snap: move a goal point that is not traversable to the nearest traversable cell
            (as Habitat snaps goals to the navmesh); otherwise such a goal is dropped.

    Returns:
        A :class:`DistanceField`; every cell is ``inf`` when no goal cell is traversable.
    """
    mask = traversable_mask(scene, radius)
    h, w = mask.shape
    goal_arr = np.asarray(goals)
    if goal_arr.dtype == bool and goal_arr.shape == (h, w):
        goal_mask = goal_arr & mask
    else:
        pts = np.asarray(goals, dtype=float).reshape(-1, 2)
        goal_mask = np.zeros((h, w), dtype=bool)
        for x, y in pts:
            if snap:
                r, c = snap_to_traversable(scene, x, y, radius)
                goal_mask[r, c] = True
            else:
                r, c = scene.world_to_cell(x, y)
                if scene.in_bounds(r, c) and mask[int(r), int(c)]:
                    goal_mask[int(r), int(c)] = True
    sources = np.flatnonzero(goal_mask.ravel())
    if len(sources) == 0:
        dist = np.full((h, w), np.inf)
    else:
        # The grid graph already holds both directions of every edge with the same weight, so
        # the directed search gives the undirected distances bit for bit, without SciPy building
        # and scanning the transpose (half the cost of a field; make() computes one per episode).
        dist = dijkstra(_graph(scene, radius), directed=True, indices=sources, min_only=True).reshape(h, w)
        dist[~mask] = np.inf
    return DistanceField(dist, np.isfinite(dist), goal_mask, scene.origin, scene.resolution)


_STEPS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)], dtype=np.int64)
_STEP_LIST = tuple((int(dr), int(dc)) for dr, dc in _STEPS)


def descent_path(field: DistanceField, start: tuple[int, int], max_cells: int | None = None) -> list[tuple[int, int]]:
    """Cells of a shortest route from ``start`` down the distance field to a goal cell.

    Each step moves to the 8-neighbour with the smallest distance (ties broken in a fixed
    order), so the route is one of the shortest paths on the grid graph. Stops at a goal
    cell (distance 0), after ``max_cells`` cells, or where no neighbour is lower.
    """
    d = field.distance
    h, w = d.shape
    r, c = start
    path = [(r, c)]
    if not np.isfinite(d[r, c]):
        return path
    limit = max_cells if max_cells is not None else h * w
    # Scalar reads of the eight neighbours (Python floats, the same float64 values): a step
    # is a few microseconds, where building arrays per step cost ~20x that (RoomNav's
    # sampler and the report's reference routes walk hundreds of paths).
    get = d.item
    cur = float(d[r, c])
    for _ in range(limit):
        if cur <= 0.0:
            break
        best, br, bc = math.inf, -1, -1
        for dr, dc in _STEP_LIST:  # first strict minimum in _STEPS order, as np.argmin breaks ties
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w:
                v = get(rr, cc)
                if v < best:
                    best, br, bc = v, rr, cc
        if not best < cur:
            break
        r, c, cur = int(br), int(bc), best
        path.append((r, c))
    return path
