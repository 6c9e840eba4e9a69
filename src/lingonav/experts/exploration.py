"""Exploration planners on navigation graphs: exact shortest tours and a greedy coverage explorer.

NAV-NF needs, for every episode, the path an ideal searcher walks once it has reached the
target room:

* :func:`shortest_tour` -- the exact shortest *open* tour (it does not return to the start)
  from a start viewpoint over a small set of target viewpoints, the graph's shortest-path
  distances as costs. Two exact solvers: brute force over all orders (``N!``, the
  reference, :data:`MAX_BRUTE_FORCE` targets at most) and Held-Karp dynamic programming
  (``O(2^N N^2)``, Held & Karp 1962), the default, up to :data:`MAX_HELD_KARP` targets.
  Ties between equally short orders go to the lexicographically smallest order of target
  positions, in both solvers, so they return the same tour.
* :func:`greedy_coverage_path` -- from a start viewpoint, repeatedly move to the unvisited
  neighbour (within an allowed set of viewpoints, the target room's) that sees the most
  objects not yet seen, until every object to cover has been seen or no unvisited
  neighbour is left.

:func:`expand_tour` turns a visiting order into the viewpoint walk (shortest paths between
consecutive stops) and :func:`coverage` measures which objects a walk sees.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from lingonav.errors import OptionError
from lingonav.world.navgraph import NavGraph

#: Largest target count :func:`shortest_tour` solves by brute force (8! = 40320 orders).
MAX_BRUTE_FORCE = 8
#: Largest target count for Held-Karp (2^12 * 12 states, pure Python).
MAX_HELD_KARP = 12


@dataclass(frozen=True)
class Tour:
    """An open tour: the order of the target node indices and its length (metres)."""

    order: tuple[int, ...]
    length: float


def _tour_length(dist: np.ndarray, start: int, order: Sequence[int]) -> float:
    total, here = 0.0, start
    for t in order:
        total += float(dist[here, t])
        here = t
    return total


def shortest_tour(
    distances: np.ndarray, start: int, targets: Iterable[int], *, method: str = "held_karp"
) -> Tour:
    """The exact shortest open tour from ``start`` visiting every node of ``targets``.

    Args:
        distances: all-pairs shortest-path distances ``(N, N)`` (``NavGraph.distances``).
        start: start node index (it need not be a target; a target equal to it costs 0).
        targets: node indices to visit (duplicates are ignored).
        method: ``"held_karp"`` (default) or ``"brute_force"``.

    Raises:
        OptionError: an unknown method, or more targets than the method allows.
        ValueError: a target unreachable from the start.
    """
    tg = sorted(set(int(t) for t in targets))
    if not tg:
        return Tour((), 0.0)
    d = np.asarray(distances, dtype=float)
    if not np.all(np.isfinite(d[start, tg])):
        raise ValueError(f"some targets are unreachable from node {start}")
    n = len(tg)
    if method == "brute_force":
        if n > MAX_BRUTE_FORCE:
            raise OptionError("method", f"brute force handles at most {MAX_BRUTE_FORCE} targets, got {n}")
        best: tuple[float, tuple[int, ...]] | None = None
        for perm in itertools.permutations(range(n)):  # lexicographic order: first minimum wins ties
            length = _tour_length(d, start, [tg[p] for p in perm])
            if best is None or length < best[0] - 1e-9:
                best = (length, perm)
        assert best is not None
        return Tour(tuple(tg[p] for p in best[1]), best[0])
    if method != "held_karp":
        raise OptionError("method", f"must be 'held_karp' or 'brute_force', got {method!r}")
    if n > MAX_HELD_KARP:
        raise OptionError("method", f"Held-Karp handles at most {MAX_HELD_KARP} targets, got {n}")
    sub = d[np.ix_(tg, tg)]
    full = (1 << n) - 1
    # suffix[S, j] (j in S): shortest walk from target j through every target not in S.
    suffix = np.full((1 << n, n), np.inf)
    suffix[full, :] = 0.0
    for s in range(full - 1, 0, -1):  # supersets are larger integers, so they are done first
        for j in range(n):
            if (s >> j) & 1:
                suffix[s, j] = min(sub[j, k] + suffix[s | (1 << k), k] for k in range(n) if not (s >> k) & 1)
    length = min(float(d[start, tg[k]] + suffix[1 << k, k]) for k in range(n))
    # The lexicographically smallest optimal order, as brute force finds it: at each stop the
    # smallest next target that can still complete a shortest tour.
    order: list[int] = []
    s, spent, here = 0, 0.0, -1
    for _ in range(n):
        for k in range(n):
            if (s >> k) & 1:
                continue
            step = float(d[start, tg[k]]) if here < 0 else float(sub[here, k])
            if spent + step + suffix[s | (1 << k), k] <= length + 1e-9:
                order.append(k)
                spent += step
                s |= 1 << k
                here = k
                break
    return Tour(tuple(tg[k] for k in order), length)


def expand_tour(graph: NavGraph, start: int, order: Sequence[int]) -> list[int]:
    """The viewpoint walk (node indices, start first) that visits ``order`` by shortest paths."""
    walk = [int(start)]
    for t in order:
        walk += graph.shortest_path_indices(walk[-1], int(t))[1:]
    return walk


def coverage(visible: np.ndarray, walk: Sequence[int], objects: Sequence[int]) -> float:
    """Fraction of ``objects`` (column indices of ``visible``) seen from at least one node of ``walk``.

    ``visible`` is the ``(N_viewpoints, N_objects)`` annotation of
    :func:`lingonav.world.visibility.object_visibility`; no objects to cover gives 1.
    """
    objs = list(objects)
    if not objs:
        return 1.0
    if len(walk) == 0:
        return 0.0
    seen = visible[np.asarray(list(walk), dtype=np.int64)][:, objs].any(axis=0)
    return float(seen.mean())


def greedy_coverage_path(
    graph: NavGraph, visible: np.ndarray, start: int, objects: Sequence[int], allowed: Iterable[int]
) -> list[int]:
    """The greedy explorer's walk (node indices, start first).

    At each step it moves to the unvisited neighbour in ``allowed`` that sees the most
    objects of ``objects`` not seen yet; ties go to the neighbour seeing the most of
    ``objects`` in all, then the nearer one, then the lower node index. It stops when every
    object has been seen or no unvisited allowed neighbour is left.
    """
    allowed_set = set(int(a) for a in allowed)
    objs = np.asarray(list(objects), dtype=np.int64)
    sees = visible[:, objs] if len(objs) else np.zeros((visible.shape[0], 0), dtype=bool)
    walk = [int(start)]
    visited = {int(start)}
    seen = sees[start].copy()
    while not seen.all():
        here = walk[-1]
        options = [int(j) for j in graph.neighbor_indices(here) if int(j) in allowed_set and int(j) not in visited]
        if not options:
            break
        dist = graph.distances
        best = min(options, key=lambda j: (-int((sees[j] & ~seen).sum()), -int(sees[j].sum()), float(dist[here, j]), j))
        walk.append(best)
        visited.add(best)
        seen |= sees[best]
    return walk
