"""Street-graph route-following metrics, with the hops-vs-metres convention explicit.

Touchdown (Chen et al., 2019, "Touchdown: Natural Language Navigation and Spatial Reasoning
in Visual Street Environments", CVPR) reports three navigation metrics; StreetLearn route
following (Hermann et al., 2020) and later work add success within 40 m, oracle success and
nDTW. Street papers count distance either in graph edges ("hops", Touchdown's panorama
steps) or in metres; every function here takes ``units`` = ``"hops"`` or ``"metres"`` and
the matching distances come from :func:`distance_matrix`.

* **TC** (task completion): ``1[d(p_T, g) <= tau]``; Touchdown counts stopping at the goal
  panorama or one of its neighbours, i.e. ``tau = 1`` hop (:data:`TC_HOPS`).
* **SPD** (shortest-path distance): ``d(p_T, g)`` on the graph, in hops in Touchdown.
* **SED** (success weighted by edit distance): ``TC * (1 - lev(P, R) / max(|P|, |R|))`` with
  ``lev`` the Levenshtein distance between the predicted and reference node sequences
  (consecutive repeats collapsed, so turning in place is not an edit).
* SR / OSR / error distance / nDTW: :mod:`lingonav.evaluation.metrics` with a 40 m
  threshold (:data:`STREET_SUCCESS_DISTANCE`) in metres, or ``tau`` hops.

Pure functions of node-index paths and a distance matrix, like the rest of the metrics.
Distances are read through the graph's per-source API (:meth:`NavGraph.distances_from`,
:meth:`NavGraph.hops_from`), only for the nodes an episode visits, so the metrics work on a
Touchdown-size graph (29,641 nodes) where the all-pairs tables would not fit
(:class:`~lingonav.world.navgraph.GraphTooLargeError`). On a small graph the rows are those
of the all-pairs tables, so the numbers are the same either way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from lingonav.metrics import core as M
from lingonav.world.navgraph import NavGraph

__all__ = [
    "STREET_SUCCESS_DISTANCE",
    "TC_HOPS",
    "Units",
    "distance_matrix",
    "edit_distance",
    "sed",
    "spd",
    "street_episode_metrics",
    "task_completion",
]

#: Success radius of street route following, metres (stop within 40 m of the target).
STREET_SUCCESS_DISTANCE = 40.0
#: Touchdown's task-completion tolerance: the goal panorama or an adjacent one.
TC_HOPS = 1.0
Units = Literal["hops", "metres"]


def distance_matrix(graph: NavGraph, units: Units, nodes: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
    """Shortest-path distances between ``nodes`` (node indices; default every node), in
    edges (``"hops"``) or metres (``"metres"``): ``D[a, b]`` is the distance from ``nodes[a]``
    to ``nodes[b]`` (directed: one-way streets make it asymmetric).

    One per-source row per node (:meth:`NavGraph.distances_from` / :meth:`NavGraph.hops_from`,
    cached), so it works on graphs of any size; asking for every node of a lazy graph builds
    an ``N x N`` matrix, which is what the lazy API exists to avoid: pass the nodes you need.
    """
    if units not in ("hops", "metres"):
        raise ValueError(f"units must be 'hops' or 'metres', got {units!r}")
    idx = np.arange(len(graph)) if nodes is None else np.asarray(nodes, dtype=np.int64).reshape(-1)
    row = graph.hops_from if units == "hops" else graph.distances_from
    out = np.empty((len(idx), len(idx)))
    for k, i in enumerate(idx.tolist()):
        out[k] = row(i)[idx]
    return out


def task_completion(final_distance: ArrayLike, tolerance: float = TC_HOPS) -> float | np.ndarray:
    """TC ``= 1[d(p_T, g) <= tolerance]`` (inclusive: Touchdown counts the adjacent panorama).

    Source: Chen et al., 2019 (Touchdown), with ``tolerance = 1`` hop. Elementwise.
    """
    return M.success(final_distance, tolerance, inclusive=True)


def spd(final_node: ArrayLike, goal_node: ArrayLike, distances: np.ndarray) -> float | np.ndarray:
    """SPD ``= d(p_T, g)``, the shortest-path distance from the stop node to the goal.

    Source: Chen et al., 2019 (Touchdown: in hops; pass metres for the metric variant).
    Elementwise over node indices; an unreachable goal gives ``inf``.
    """
    p = np.asarray(final_node, dtype=np.int64)
    g = np.asarray(goal_node, dtype=np.int64)
    out = distances[p, g].astype(np.float64)
    return float(out) if out.ndim == 0 else out


def edit_distance(a: Sequence[int], b: Sequence[int]) -> int:
    """Levenshtein distance (unit insert, delete and substitute costs) between sequences."""
    prev = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        cur = [i] + [0] * len(b)
        for j, y in enumerate(b, 1):
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (x != y))
        prev = cur
    return prev[-1]


def sed(prediction: Sequence[int], reference: Sequence[int], completed: float) -> float:
    """SED ``= TC * (1 - lev(P, R) / max(|P|, |R|))`` on collapsed node sequences.

    Source: Chen et al., 2019 (Touchdown), success weighted by edit distance. ``completed``
    is the episode's TC (0 or 1). Identical paths give ``TC``; two empty paths give ``TC``.
    """
    p = [int(x) for x in M.collapse_repeats(np.asarray(prediction, dtype=np.int64))]
    r = [int(x) for x in M.collapse_repeats(np.asarray(reference, dtype=np.int64))]
    longest = max(len(p), len(r))
    if longest == 0:
        return float(completed)
    return float(completed) * (1.0 - edit_distance(p, r) / longest)


def street_episode_metrics(
    prediction: Sequence[int],
    reference: Sequence[int],
    graph: NavGraph,
    *,
    units: Units = "metres",
    success_distance: float | None = None,
    tc_hops: float = TC_HOPS,
) -> dict[str, float]:
    """Every street metric of one episode (node-index paths, both starting at the start node).

    Returns ``success`` and ``oracle_success`` (stop / pass within ``success_distance``:
    40 m with ``units="metres"``, 1 hop with ``"hops"``; strict ``<`` as in R2R's
    ``eval.py``, except in hops where ``<=`` keeps the adjacent node), ``error_distance``
    (metres from the target where the agent stopped, on the graph), ``ndtw`` (Ilharco et al.,
    2019, under the chosen units with ``d_th = success_distance``), and Touchdown's ``tc``,
    ``spd`` (hops) and ``sed``. ``steps`` counts the moves made, ``path_length`` the metres.
    """
    if len(prediction) == 0 or len(reference) == 0:
        raise ValueError("prediction and reference need at least the start node")
    if units not in ("hops", "metres"):
        raise ValueError(f"units must be 'hops' or 'metres', got {units!r}")
    # Re-index both paths onto the nodes they visit, so that every formula below reads a small
    # local matrix instead of the all-pairs tables (see the module docstring).
    nodes, local = np.unique(np.concatenate([np.asarray(prediction, np.int64), np.asarray(reference, np.int64)]), return_inverse=True)
    local = local.reshape(-1)
    pred, ref = local[: len(prediction)], local[len(prediction) :]
    metres = distance_matrix(graph, "metres", nodes)
    hops = distance_matrix(graph, "hops", nodes)
    dist = metres if units == "metres" else hops
    thr = (STREET_SUCCESS_DISTANCE if units == "metres" else TC_HOPS) if success_distance is None else float(success_distance)
    inclusive = units == "hops"
    goal = int(ref[-1])
    d_goal = M.distance_to_goal(pred, [goal], dist)
    final = float(d_goal[-1])
    tc = float(task_completion(hops[int(pred[-1]), goal], tc_hops))
    return {
        "success": float(M.success(final, thr, inclusive=inclusive)),
        "oracle_success": float(M.oracle_success(d_goal, thr, inclusive=inclusive)),
        "error_distance": float(metres[int(pred[-1]), goal]),
        "ndtw": float(M.ndtw_on_graph(pred, ref, dist, thr, collapse=True)),
        "tc": tc,
        "spd": float(spd(int(pred[-1]), goal, hops)),
        "sed": sed(prediction, reference, tc),
        "steps": float(len(M.collapse_repeats(np.asarray(prediction))) - 1),
        "path_length": float(M.trajectory_length(M.step_distances(pred, metres))),
    }
