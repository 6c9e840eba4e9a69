"""Navigation metrics as pure functions of plain arrays.

Nothing here knows about R2R, grids or graphs: callers turn a trajectory into per-step
arrays (distance to the goal at each step, the distance moved at each step) and pass the
shortest length and, for the path-fidelity metrics, a pairwise cost matrix between the
predicted and the reference path. The same functions therefore serve graph tasks (R2R,
REVERIE, NAV-NF), grid tasks (PointNav, RoomNav with geodesic distance fields) and street
tasks (40 m thresholds, hop counts).

Conventions that published code disagrees on are explicit keyword options, defaulting to the
official evaluation of the task the metric comes from:

* ``inclusive``: success when ``d < threshold`` (R2R ``eval.py``, default for SR/OSR) or
  ``d <= threshold`` (Ilharco et al.'s ``dtw.py``, default for SDTW).
* the SPL length ``l``: the caller passes the shortest start-goal distance (R2R, Habitat) or
  the reference path length; both are just numbers here.
* hop counts vs metres: pass hop-count distances (``NavGraph.hop_distances``) instead of
  metres; every formula is unit-agnostic.
* consecutive repeated viewpoints: :func:`collapse_repeats` before DTW, or not (default: the
  path as given, which is what ``dtw.py`` does with the node list it is handed).

Sequence metrics take ``values`` for one episode, or the concatenated values of many
episodes together with ``lengths`` (steps per episode); they then return one value per
episode. Degenerate inputs (zero shortest path, unreachable goal = ``inf`` distance, a
one-step path, no STOP) give defined finite-or-``inf`` values, never NaN.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterator, Mapping
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike


class _DeferredNumba:
    """Stands in for the :mod:`numba` module in this file's ``@numba.njit(...)`` decorators.

    ``numba.njit(**options)(fn)`` here returns a plain function that imports numba and
    compiles ``fn`` with the same options (``cache=True``: loaded from numba's on-disk cache)
    on its first call, then forwards every call to the compiled dispatcher. So importing
    :mod:`lingonav.metrics` does not import numba (about 0.4 s, and as much again to set up
    its typing context on the first compiled call): ``lingonav eval r2r`` scores with
    vectorised NumPy (:func:`dtw_and_coverage_indexed`, the streaming bootstrap) and never
    pays for numba; code that calls a kernel pays on that first call, as it did before.
    Kernels here must not name ``numba`` inside their bodies (it is this object, not the module).
    """

    @staticmethod
    def njit(*args: Any, **options: Any) -> Any:
        if args and callable(args[0]):  # bare @numba.njit
            return _deferred_njit(args[0], {})
        return lambda fn: _deferred_njit(fn, options)


def _deferred_njit(fn: Callable[..., Any], options: dict[str, Any]) -> Callable[..., Any]:
    compiled: Any = None

    @functools.wraps(fn)
    def call(*args: Any) -> Any:
        nonlocal compiled
        if compiled is None:
            import numba as _numba

            compiled = _numba.njit(**options)(fn)
        return compiled(*args)

    call.py_func = fn  # type: ignore[attr-defined]  # as a numba dispatcher has
    return call


numba = _DeferredNumba()

#: Success radius of R2R and most Matterport3D graph tasks, metres (Anderson et al., 2018).
R2R_SUCCESS_DISTANCE = 3.0

__all__ = [
    "INTERVAL_METHODS",
    "R2R_SUCCESS_DISTANCE",
    "IntervalMethod",
    "RATE_NAMES",
    "is_rate_name",
    "MetricSummary",
    "action_accuracy",
    "cls",
    "cluster_bootstrap_diff",
    "collapse_repeats",
    "distance_to_goal",
    "dtw",
    "dtw_and_coverage_blocks",
    "dtw_and_coverage_indexed",
    "navigation_error",
    "ndtw",
    "ndtw_on_graph",
    "cls_on_graph",
    "nonstop_spl",
    "is_binary",
    "oracle_error",
    "oracle_success",
    "paired_difference",
    "path_coverage",
    "rate_summary",
    "sdtw",
    "soft_spl",
    "spl",
    "step_distances",
    "success",
    "summarize",
    "summarize_many",
    "trajectory_length",
    "wilson_interval",
    "wilson_summary",
]


# --- helpers for ragged (concatenated) episodes --------------------------------------
def _segments(values: ArrayLike, lengths: ArrayLike | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(values, lengths, starts)``; ``lengths=None`` means one episode spanning ``values``."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    n = np.array([len(v)], dtype=np.int64) if lengths is None else np.asarray(lengths, dtype=np.int64).reshape(-1)
    if np.any(n < 1):
        raise ValueError("every episode needs at least one step (its start)")
    if int(n.sum()) != len(v):
        raise ValueError(f"lengths sum to {int(n.sum())} but there are {len(v)} values")
    starts = np.zeros(len(n), dtype=np.int64)
    np.cumsum(n[:-1], out=starts[1:])
    return v, n, starts


def _one_or_many(out: np.ndarray, lengths: ArrayLike | None) -> float | np.ndarray:
    return float(out[0]) if lengths is None else out


def _scalar_or_array(x: np.ndarray) -> float | np.ndarray:
    return float(x) if x.ndim == 0 else x


def _within(distance: np.ndarray, threshold: float, inclusive: bool) -> np.ndarray:
    return distance <= threshold if inclusive else distance < threshold


def collapse_repeats(path: ArrayLike) -> np.ndarray:
    """Drop consecutive repeated entries (turns in place): ``[a, a, b, b, a] -> [a, b, a]``."""
    p = np.asarray(path)
    if len(p) == 0:
        return p
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = p[1:] != p[:-1]
    return p[keep]


# --- per-step inputs ----------------------------------------------------------------------
def distance_to_goal(path: ArrayLike, goals: ArrayLike, distances: np.ndarray) -> np.ndarray:
    """Distance to the nearest goal at every step of a node path.

    ``d_t = min_g D[p_t, g]`` for node indices ``path`` and one or several goal node indices
    (several valid targets: the nearest counts, as in REVERIE/ObjectNav). ``distances`` is an
    all-pairs matrix such as ``NavGraph.distances`` (metres) or ``hop_distances`` (edges);
    unreachable goals give ``inf``. Grid tasks read the same quantity off a geodesic
    :class:`~lingonav.world.geodesic.DistanceField` instead.
    """
    p = np.asarray(path, dtype=np.int64).reshape(-1)
    g = np.asarray(goals, dtype=np.int64).reshape(-1)
    if len(g) == 0:
        raise ValueError("need at least one goal")
    return distances[p[:, None], g[None, :]].min(axis=1)


def step_distances(path: ArrayLike, distances: np.ndarray | None = None) -> np.ndarray:
    """Distance moved at every step, ``0`` for the start: ``[0, D[p0,p1], D[p1,p2], ...]``.

    With ``distances`` (an all-pairs matrix) ``path`` holds node indices, as R2R's ``eval.py``
    sums ``distances[prev][curr]``; without it ``path`` is a ``(T, k)`` array of positions and
    the steps are Euclidean (grid tasks). A turn in place moves ``0``.
    """
    if distances is None:
        pos = np.asarray(path, dtype=np.float64)
        pos = pos.reshape(len(pos), -1)
        moved = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    else:
        p = np.asarray(path, dtype=np.int64).reshape(-1)
        moved = distances[p[:-1], p[1:]].astype(np.float64)
    return np.concatenate([[0.0], moved])


# --- distance-to-goal metrics --------------------------------------------------------
def navigation_error(goal_distances: ArrayLike, lengths: ArrayLike | None = None) -> float | np.ndarray:
    """Navigation error (NE): the distance to the goal where the agent stops, ``d_T``.

    Source: Anderson et al., 2018, "Vision-and-Language Navigation" (R2R ``eval.py``
    ``nav_errors``); Habitat calls the same number ``distance_to_goal``. ``goal_distances``
    holds ``d_t`` for every step ``t = 0..T`` (shortest-path distances, so an unreachable goal
    is ``inf``). An episode that never stopped is scored where it was when it ended.
    """
    v, n, starts = _segments(goal_distances, lengths)
    return _one_or_many(v[starts + n - 1], lengths)


def oracle_error(goal_distances: ArrayLike, lengths: ArrayLike | None = None) -> float | np.ndarray:
    """Oracle navigation error: ``min_t d_t``, the error under an oracle stopping rule.

    Source: Anderson et al., 2018 (R2R ``eval.py`` ``oracle_errors``, the nearest position of
    the trajectory to the goal).
    """
    v, n, starts = _segments(goal_distances, lengths)
    return _one_or_many(np.minimum.reduceat(v, starts), lengths)


def success(final_distance: ArrayLike, threshold: float = R2R_SUCCESS_DISTANCE, *, inclusive: bool = False) -> float | np.ndarray:
    """Success: ``S = 1[d_T < threshold]`` (``inclusive=True``: ``d_T <= threshold``).

    Source: Anderson et al., 2018 (R2R ``eval.py``: ``nav_error < error_margin`` with 3 m,
    strict, the default here). PointNav uses two agent radii (0.2 m in Habitat), street
    tasks 40 m. Elementwise; an unreachable goal (``inf``) never succeeds.
    """
    d = np.asarray(final_distance, dtype=np.float64)
    return _scalar_or_array(_within(d, threshold, inclusive).astype(np.float64))


def oracle_success(
    goal_distances: ArrayLike,
    threshold: float = R2R_SUCCESS_DISTANCE,
    *,
    inclusive: bool = False,
    lengths: ArrayLike | None = None,
) -> float | np.ndarray:
    """Oracle success: ``OS = 1[min_t d_t < threshold]`` (passed within the radius at any step).

    Source: Anderson et al., 2018 (R2R ``eval.py`` ``oracle_rate``; strict ``<`` by default).
    """
    return success(oracle_error(goal_distances, lengths), threshold, inclusive=inclusive)


def trajectory_length(steps: ArrayLike, lengths: ArrayLike | None = None) -> float | np.ndarray:
    """Trajectory length (TL): ``sum_t s_t`` of the per-step distances from :func:`step_distances`.

    Source: Anderson et al., 2018 (R2R ``eval.py`` ``trajectory_lengths``). In metres with
    metric distances; pass hop distances for a length in edges (hop-count convention).
    """
    v, n, starts = _segments(steps, lengths)
    return _one_or_many(np.add.reduceat(v, starts), lengths)


# --- efficiency-weighted success -------------------------------------------------------
def _efficiency(shortest_length: np.ndarray, path_length: np.ndarray) -> np.ndarray:
    """``l / max(p, l)`` with ``0/0 := 1`` (start = goal, agent stayed) and ``x/inf := 0``."""
    denom = np.maximum(path_length, shortest_length)
    with np.errstate(divide="ignore", invalid="ignore"):
        eff = np.where(denom > 0, shortest_length / np.where(denom > 0, denom, 1.0), 1.0)
    # An unreachable goal (l = inf) cannot be reached efficiently.
    return np.where(np.isfinite(shortest_length), eff, 0.0)


def spl(success_value: ArrayLike, shortest_length: ArrayLike, path_length: ArrayLike) -> float | np.ndarray:
    """Success weighted by path length: ``SPL = S * l / max(p, l)``.

    Source: Anderson et al., 2018, "On Evaluation of Embodied Navigation Agents" (arXiv
    1807.06757); R2R ``eval.py``. ``l`` is the shortest start-goal distance (R2R, Habitat; or
    the reference path length, the caller's choice), ``p`` the length walked. Degenerate
    cases: ``l = p = 0`` (start at the goal, agent stays) gives ``S``; ``l = 0 < p`` gives 0
    (the formula); an unreachable goal gives 0. Elementwise.
    """
    s = np.asarray(success_value, dtype=np.float64)
    eff = _efficiency(np.asarray(shortest_length, dtype=np.float64), np.asarray(path_length, dtype=np.float64))
    return _scalar_or_array(s * eff)


def soft_spl(
    final_distance: ArrayLike,
    start_distance: ArrayLike,
    path_length: ArrayLike,
    shortest_length: ArrayLike | None = None,
) -> float | np.ndarray:
    """SoftSPL: ``max(0, 1 - d_T / d_0) * l / max(p, l)``, success replaced by progress.

    Source: Habitat-Lab ``SoftSPL`` measure (Savva et al., 2019; Datta et al., 2020).
    ``d_0`` is the start-goal distance and ``l`` the shortest length (defaults to ``d_0``).
    Degenerate: ``d_0 = 0`` gives progress 1 when ``d_T = 0`` and 0 otherwise; an
    unreachable goal gives 0. Elementwise.
    """
    d_t = np.asarray(final_distance, dtype=np.float64)
    d_0 = np.asarray(start_distance, dtype=np.float64)
    shortest = d_0 if shortest_length is None else np.asarray(shortest_length, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(d_0 > 0, d_t / np.where(d_0 > 0, d_0, 1.0), np.where(d_t > 0, np.inf, 0.0))
    progress = np.where(np.isfinite(d_0), np.clip(1.0 - ratio, 0.0, 1.0), 0.0)
    progress = np.nan_to_num(progress, nan=0.0)
    return _scalar_or_array(progress * _efficiency(shortest, np.asarray(path_length, dtype=np.float64)))


def nonstop_spl(
    goal_distances: ArrayLike,
    steps: ArrayLike,
    shortest_length: ArrayLike,
    threshold: float = R2R_SUCCESS_DISTANCE,
    *,
    inclusive: bool = False,
    lengths: ArrayLike | None = None,
) -> float | np.ndarray:
    """Non-stop SPL: the best SPL the agent would get by stopping at any step of its path.

    ``max_t 1[d_t < threshold] * l / max(P_t, l)`` with ``P_t = s_0 + ... + s_t`` the length
    walked up to step ``t``; since ``P_t`` never decreases this is the SPL at the first step
    inside the success radius. No STOP is required, so it isolates navigation from the
    decision to stop (the oracle-stopping counterpart of SPL of Anderson et al., 2018, as
    reported for RoomNav-style tasks). 0 when the radius is never entered.
    """
    d, n, starts = _segments(goal_distances, lengths)
    s, _, _ = _segments(steps, lengths)
    if len(s) != len(d):
        raise ValueError("goal_distances and steps need one value per step each")
    cum = np.cumsum(s)
    walked = cum - np.repeat(cum[starts] - s[starts], n)  # restart the running sum per episode
    shortest = np.repeat(np.broadcast_to(np.asarray(shortest_length, dtype=np.float64), n.shape), n)
    per_step = _within(d, threshold, inclusive) * _efficiency(shortest, walked)
    return _one_or_many(np.maximum.reduceat(per_step, starts), lengths)


# --- path fidelity: DTW family and CLS ---------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _dtw_coverage_kernel(costs, offsets, n_rows, n_cols, threshold):  # pragma: no cover - compiled
    n_blocks = len(n_rows)
    dtw_out = np.empty(n_blocks)
    cov_out = np.empty(n_blocks)
    for b in range(n_blocks):
        n = n_rows[b]
        m = n_cols[b]
        base = offsets[b]
        # D[i, j]: cheapest alignment of the first i+1 predicted and j+1 reference nodes.
        prev = np.empty(m)
        cur = np.empty(m)
        col_min = np.empty(m)
        for j in range(m):
            col_min[j] = np.inf
        for i in range(n):
            for j in range(m):
                c = costs[base + i * m + j]
                if c < col_min[j]:
                    col_min[j] = c
                if i == 0 and j == 0:
                    best = 0.0
                elif i == 0:
                    best = cur[j - 1]
                elif j == 0:
                    best = prev[j]
                else:
                    best = min(prev[j], prev[j - 1], cur[j - 1])
                cur[j] = c + best
            prev, cur = cur, prev
        dtw_out[b] = prev[m - 1]
        total = 0.0
        for j in range(m):
            total += np.exp(-col_min[j] / threshold)
        cov_out[b] = total / m
    return dtw_out, cov_out


def dtw_and_coverage_blocks(
    costs: ArrayLike,
    n_rows: ArrayLike,
    n_cols: ArrayLike,
    threshold: float = R2R_SUCCESS_DISTANCE,
) -> tuple[np.ndarray, np.ndarray]:
    """DTW and path coverage of many episodes at once, one compiled pass.

    ``costs`` concatenates the row-major ``(n_rows[b], n_cols[b])`` cost matrices
    ``C[i, j] = d(q_i, r_j)`` between predicted nodes ``q`` and reference nodes ``r``.
    Returns ``(dtw, coverage)``: ``dtw[b]`` as in :func:`dtw`, ``coverage[b]`` as in
    :func:`path_coverage`. This is the single implementation behind both.
    """
    c = np.ascontiguousarray(costs, dtype=np.float64).reshape(-1)
    nr = np.asarray(n_rows, dtype=np.int64).reshape(-1)
    nc = np.asarray(n_cols, dtype=np.int64).reshape(-1)
    if len(nr) != len(nc):
        raise ValueError("n_rows and n_cols need one entry per episode")
    if np.any(nr < 1) or np.any(nc < 1):
        raise ValueError("DTW needs at least one predicted and one reference node")
    sizes = nr * nc
    if int(sizes.sum()) != len(c):
        raise ValueError(f"the blocks need {int(sizes.sum())} costs, got {len(c)}")
    if threshold <= 0:
        raise ValueError("threshold must be positive")
    offsets = np.zeros(len(nr), dtype=np.int64)
    np.cumsum(sizes[:-1], out=offsets[1:])
    return _dtw_coverage_kernel(c, offsets, nr, nc, float(threshold))


def dtw_and_coverage_indexed(
    table: ArrayLike,
    row_index: ArrayLike,
    n_rows: ArrayLike,
    col_index: ArrayLike,
    n_cols: ArrayLike,
    threshold: float = R2R_SUCCESS_DISTANCE,
) -> tuple[np.ndarray, np.ndarray]:
    """DTW and path coverage of many short episodes, vectorised over episodes in NumPy.

    Block ``b`` has ``n_rows[b]`` predicted and ``n_cols[b]`` reference nodes and the cost
    matrix ``C_b[i, j] = table[row_index[R_b + i] + col_index[K_b + j]]``, where ``R_b`` and
    ``K_b`` are the block's offsets into the concatenated ``row_index`` and ``col_index``.
    With ``table`` a flattened ``(N, N)`` all-pairs distance matrix, ``row_index = N * q``
    and ``col_index = r`` this is ``d(q_i, r_j)``; the costs are looked up as they are
    needed, so no ``(sum n_rows * n_cols)`` cost array is built. Returns ``(dtw,
    coverage)`` with exactly the recurrence and order of operations of
    :func:`dtw_and_coverage_blocks` (``D[i, j] = C[i, j] + min(D[i-1, j], D[i-1, j-1],
    D[i, j-1])``; ``PC = sum_j exp(-min_i C[i, j] / d_th) / |R|`` summed in ``j`` order), so
    the DTW values are the same numbers and coverage agrees to the last bit wherever NumPy's
    and numba's ``exp`` do. Rows run in an outer loop and reference columns in an inner
    one, each step one array operation over the episodes still running: the cost is
    ``max n_rows * max n_cols`` NumPy calls, right for R2R-style paths (tens of steps,
    a handful of reference nodes), not for one very long block (use
    :func:`dtw_and_coverage_blocks` there).
    """
    t = np.asarray(table, dtype=np.float64).reshape(-1)
    ri = np.asarray(row_index, dtype=np.int64).reshape(-1)
    ci = np.asarray(col_index, dtype=np.int64).reshape(-1)
    nr = np.asarray(n_rows, dtype=np.int64).reshape(-1)
    nc = np.asarray(n_cols, dtype=np.int64).reshape(-1)
    if len(nr) != len(nc):
        raise ValueError("n_rows and n_cols need one entry per episode")
    if np.any(nr < 1) or np.any(nc < 1):
        raise ValueError("DTW needs at least one predicted and one reference node")
    if int(nr.sum()) != len(ri) or int(nc.sum()) != len(ci):
        raise ValueError(f"the blocks need {int(nr.sum())} row and {int(nc.sum())} column indices, "
                         f"got {len(ri)} and {len(ci)}")
    if threshold <= 0:
        raise ValueError("threshold must be positive")
    n_blocks = len(nr)
    if n_blocks == 0:
        return np.zeros(0), np.zeros(0)
    # Longest first: the blocks still running at row i are then a prefix [0, active[i]).
    order = np.argsort(-nr, kind="stable")
    nr_s, nc_s = nr[order], nc[order]
    r0 = (np.cumsum(nr) - nr)[order]
    c0 = (np.cumsum(nc) - nc)[order]
    n_max, m_max = int(nr_s[0]), int(nc.max())
    active = np.searchsorted(-nr_s, -np.arange(n_max + 1), side="left")  # blocks with n_rows > i
    widest = np.maximum.accumulate(nc_s)  # widest block among the first k + 1
    # Column offsets (m_max, blocks); past a block's last column, its last column again (never read).
    cols = ci[c0[None, :] + np.minimum(np.arange(m_max)[:, None], nc_s[None, :] - 1)]
    prev = np.empty((m_max, n_blocks))
    cur = np.empty((m_max, n_blocks))
    col_min = np.full((m_max, n_blocks), np.inf)
    dtw_s = np.empty(n_blocks)
    for i in range(n_max):
        a = int(active[i])
        rows = ri[r0[:a] + i]
        for j in range(int(widest[a - 1])):
            c = t[rows + cols[j, :a]]
            np.minimum(col_min[j, :a], c, out=col_min[j, :a])
            if i == 0:
                if j == 0:
                    cur[0, :a] = c + 0.0
                else:
                    np.add(c, cur[j - 1, :a], out=cur[j, :a])
            elif j == 0:
                np.add(c, prev[0, :a], out=cur[0, :a])
            else:
                best = np.minimum(prev[j, :a], prev[j - 1, :a])
                np.minimum(best, cur[j - 1, :a], out=best)
                np.add(c, best, out=cur[j, :a])
        done = np.arange(int(active[i + 1]), a)  # blocks whose last row is i
        if len(done):
            dtw_s[done] = cur[nc_s[done] - 1, done]
        prev, cur = cur, prev
    total = np.zeros(n_blocks)
    for j in range(m_max):
        total += np.where(j < nc_s, np.exp(-col_min[j] / threshold), 0.0)
    dtw_out = np.empty(n_blocks)
    cov_out = np.empty(n_blocks)
    dtw_out[order] = dtw_s
    cov_out[order] = total / nc_s
    return dtw_out, cov_out


def dtw(cost: ArrayLike) -> float:
    """Dynamic time warping distance of a predicted and a reference path.

    ``DTW(Q, R) = min over monotone alignments W of sum_{(i,j) in W} d(q_i, r_j)``, with the
    usual steps (i-1, j), (i, j-1), (i-1, j-1) and both ends aligned. ``cost`` is the
    ``(|Q|, |R|)`` matrix ``d(q_i, r_j)``; on a graph, shortest-path distances. Source:
    Ilharco et al., 2019, "General Evaluation for Instruction Conditioned Navigation using
    Dynamic Time Warping" (google-research ``dtw.py``).
    """
    cmat = np.asarray(cost, dtype=np.float64)
    if cmat.ndim != 2:
        raise ValueError("cost must be a (|Q|, |R|) matrix")
    return float(dtw_and_coverage_blocks(cmat.ravel(), [cmat.shape[0]], [cmat.shape[1]])[0][0])


def ndtw(dtw_value: ArrayLike, reference_size: ArrayLike, threshold: float = R2R_SUCCESS_DISTANCE) -> float | np.ndarray:
    """Normalized DTW: ``nDTW = exp(-DTW / (|R| * d_th))``, in ``[0, 1]``, 1 iff DTW = 0.

    Source: Ilharco et al., 2019 (``d_th`` = 3 m, the R2R success distance; ``|R|`` the
    number of reference nodes). ``DTW = inf`` (a node that cannot reach the reference) gives 0.
    """
    d = np.asarray(dtw_value, dtype=np.float64)
    size = np.asarray(reference_size, dtype=np.float64)
    return _scalar_or_array(np.exp(-d / (size * threshold)))


def sdtw(
    ndtw_value: ArrayLike,
    final_distance: ArrayLike,
    threshold: float = R2R_SUCCESS_DISTANCE,
    *,
    inclusive: bool = True,
) -> float | np.ndarray:
    """Success weighted by normalized DTW: ``SDTW = S * nDTW``.

    Source: Ilharco et al., 2019. Their ``dtw.py`` counts success as ``d(q_T, r_T) <= d_th``
    (``inclusive=True``, the default here); R2R-derived code bases reuse the strict ``<`` of
    SR (``inclusive=False``). ``final_distance`` is the distance from the last predicted node
    to the goal.
    """
    s = np.asarray(success(final_distance, threshold, inclusive=inclusive))
    return _scalar_or_array(s * np.asarray(ndtw_value, dtype=np.float64))


def path_coverage(cost: ArrayLike, threshold: float = R2R_SUCCESS_DISTANCE) -> float:
    """Path coverage ``PC(P, R) = mean_{r in R} exp(-d(r, P) / d_th)``, ``d(r, P) = min_p d(r, p)``.

    Source: Jain et al., 2019, "Stay on the Path: Instruction Fidelity in Vision-and-Language
    Navigation" (google-research ``cls.py``, ``d_th`` = 3 m). ``cost`` is the ``(|P|, |R|)``
    matrix as for :func:`dtw`.
    """
    cmat = np.asarray(cost, dtype=np.float64)
    if cmat.ndim != 2:
        raise ValueError("cost must be a (|P|, |R|) matrix")
    return float(dtw_and_coverage_blocks(cmat.ravel(), [cmat.shape[0]], [cmat.shape[1]], threshold)[1][0])


def cls(coverage: ArrayLike, prediction_length: ArrayLike, reference_length: ArrayLike) -> float | np.ndarray:
    """Coverage weighted by length score: ``CLS = PC * LS``.

    ``LS = EPL / (EPL + |EPL - PL(P)|)`` with expected length ``EPL = PC * PL(R)`` and ``PL``
    the path lengths. Source: Jain et al., 2019 (google-research ``cls.py``). Degenerate:
    ``EPL = PL(P) = 0`` (a one-node reference, covered, and an agent that stays) gives
    ``LS = 1``; unreachable (``PC = 0``) gives 0. Elementwise.
    """
    pc = np.asarray(coverage, dtype=np.float64)
    expected = pc * np.asarray(reference_length, dtype=np.float64)
    gap = np.abs(expected - np.asarray(prediction_length, dtype=np.float64))
    denom = expected + gap
    with np.errstate(divide="ignore", invalid="ignore"):
        ls = np.where(denom > 0, expected / np.where(denom > 0, denom, 1.0), 1.0)
    return _scalar_or_array(np.nan_to_num(pc * ls, nan=0.0, posinf=0.0))


def _graph_cost(prediction: ArrayLike, reference: ArrayLike, distances: np.ndarray, collapse: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = np.asarray(prediction, dtype=np.int64).reshape(-1)
    r = np.asarray(reference, dtype=np.int64).reshape(-1)
    if collapse:
        q, r = collapse_repeats(q), collapse_repeats(r)
    return q, r, distances[q[:, None], r[None, :]]


def ndtw_on_graph(
    prediction: ArrayLike,
    reference: ArrayLike,
    distances: np.ndarray,
    threshold: float = R2R_SUCCESS_DISTANCE,
    *,
    collapse: bool = False,
) -> float:
    """:func:`ndtw` of two node-index paths under an all-pairs distance matrix.

    ``collapse=True`` drops consecutive repeated nodes of both paths first (turns in place
    then cost nothing); the default scores the paths as given, like ``dtw.py``.
    """
    _, r, cost = _graph_cost(prediction, reference, distances, collapse)
    return float(ndtw(dtw(cost), len(r), threshold))


def cls_on_graph(
    prediction: ArrayLike,
    reference: ArrayLike,
    distances: np.ndarray,
    threshold: float = R2R_SUCCESS_DISTANCE,
) -> float:
    """:func:`cls` of two node-index paths; lengths are sums of ``distances`` along each path.

    Repeated nodes change neither coverage nor length, so no collapse option is needed.
    """
    q, r, cost = _graph_cost(prediction, reference, distances, False)
    pl_q = float(trajectory_length(step_distances(q, distances)))
    pl_r = float(trajectory_length(step_distances(r, distances)))
    return float(cls(path_coverage(cost, threshold), pl_q, pl_r))


# --- imitation -------------------------------------------------------------------------------
def action_accuracy(
    predicted: ArrayLike,
    expert: ArrayLike,
    lengths: ArrayLike | None = None,
    *,
    average: str = "step",
) -> float:
    """Action accuracy under teacher forcing: how often the policy picks the expert's action.

    At every step the agent is on the expert's trajectory (teacher forcing) and ``predicted[t]``
    is its chosen action, ``expert[t]`` the expert's. ``average="step"`` gives the fraction of
    all steps that match (micro average, as reported for street route following, e.g.
    Hermann et al., 2020); ``average="episode"`` first averages within each episode
    (``lengths`` required) and then over episodes. Episodes without steps are left out of
    the episode average; no steps at all gives 0.
    """
    p = np.asarray(predicted).reshape(-1)
    e = np.asarray(expert).reshape(-1)
    if p.shape != e.shape:
        raise ValueError(f"predicted has {len(p)} actions but expert has {len(e)}")
    hits = (p == e).astype(np.float64)
    if average == "step":
        return float(hits.mean()) if len(hits) else 0.0
    if average != "episode":
        raise ValueError(f"average must be 'step' or 'episode', not {average!r}")
    if lengths is None:
        raise ValueError("average='episode' needs lengths")
    n = np.asarray(lengths, dtype=np.int64).reshape(-1)
    if int(n.sum()) != len(hits) or np.any(n < 0):
        raise ValueError("lengths must be non-negative and sum to the number of actions")
    nonempty = n > 0
    if not nonempty.any():
        return 0.0
    starts = np.concatenate([[0], np.cumsum(n)[:-1]])[nonempty]
    per_episode = np.add.reduceat(hits, starts) / n[nonempty]
    return float(per_episode.mean())


# --- confidence intervals --------------------------------------------------------------------
#: How an interval was computed: ``"wilson"`` (score interval of a binary rate),
#: ``"bootstrap"`` (percentile bootstrap over episodes) or ``"cluster_bootstrap"`` (percentile
#: bootstrap over clusters, e.g. houses, of paired differences).
IntervalMethod = Literal["wilson", "bootstrap", "cluster_bootstrap"]
INTERVAL_METHODS: tuple[str, ...] = ("wilson", "bootstrap", "cluster_bootstrap")


class _Interval(NamedTuple):
    mean: float
    lo: float
    hi: float


class MetricSummary(_Interval):
    """Mean of a per-episode metric with a confidence interval ``[lo, hi]`` and its ``method``.

    A 3-tuple: it unpacks as ``mean, lo, hi = summary`` and compares equal to
    ``(mean, lo, hi)``; :attr:`method` (one of :data:`INTERVAL_METHODS`, default
    ``"bootstrap"``) says how the interval was computed and is kept by pickling and
    :meth:`_replace`.
    """

    def __new__(cls, mean: float, lo: float, hi: float, method: str = "bootstrap") -> "MetricSummary":
        if method not in INTERVAL_METHODS:
            raise ValueError(f"unknown interval method {method!r}; choose from {', '.join(INTERVAL_METHODS)}")
        self = super().__new__(cls, mean, lo, hi)
        self.__dict__["method"] = method
        return self

    @property
    def method(self) -> str:  # type: ignore[override]
        return self.__dict__.get("method", "bootstrap")

    def __getnewargs__(self) -> tuple[float, float, float, str]:  # type: ignore[override]
        return (self.mean, self.lo, self.hi, self.method)

    def __repr__(self) -> str:
        return f"MetricSummary(mean={self.mean!r}, lo={self.lo!r}, hi={self.hi!r}, method={self.method!r})"

    def _replace(self, **changes: object) -> "MetricSummary":  # type: ignore[override]
        method = str(changes.pop("method", self.method))
        return MetricSummary(*_Interval(*self)._replace(**changes), method=method)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, float | str]:
        """``{"mean", "lo", "hi", "method"}`` (JSON-ready apart from non-finite numbers)."""
        return {"mean": self.mean, "lo": self.lo, "hi": self.hi, "method": self.method}


#: ``scipy.special.ndtri(0.5 + c / 2)`` of the usual levels ``c`` (tests/test_metrics.py checks
#: every entry against SciPy), so that a Wilson interval at these levels needs no SciPy import.
_Z_OF_CONFIDENCE: dict[float, float] = {
    0.5: 0.6744897501960817,
    0.68: 0.9944578832097535,
    0.8: 1.2815515655446004,
    0.9: 1.6448536269514722,
    0.95: 1.959963984540054,
    0.98: 2.3263478740408408,
    0.99: 2.5758293035489004,
    0.995: 2.807033768343811,
    0.999: 3.2905267314919255,
}


def _z(confidence: float) -> float:
    """The two-sided standard-normal quantile ``z = Phi^-1((1 + confidence) / 2)`` (SciPy's ``ndtri``)."""
    if not 0 < confidence < 1:
        raise ValueError(f"need 0 < confidence < 1, got {confidence}")
    z = _Z_OF_CONFIDENCE.get(float(confidence))
    if z is None:
        from scipy.special import ndtri

        z = float(ndtri(0.5 + confidence / 2.0))
    return z


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval ``(lo, hi)`` of a binomial proportion: ``successes`` out of ``n`` trials.

    With ``p = k / n`` and ``z = Phi^-1((1 + confidence) / 2)`` (1.96 for 95%)::

        centre    = (p + z^2 / (2n)) / (1 + z^2 / n)
        half      = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / (4 n^2))
        [lo, hi]  = [centre - half, centre + half]

    the set of proportions ``p0`` that a two-sided score test at level ``1 - confidence`` does
    not reject. Unlike the percentile bootstrap (which gives ``[0, 0]`` for 0 of 120) or the
    Wald interval, it never collapses at ``k = 0`` or ``k = n``: ``0 / n`` gives
    ``[0, z^2 / (n + z^2)]`` (``[0, 0.0310]`` for 0 of 120), ``n / n`` gives ``[n / (n + z^2), 1]``.
    Its coverage stays close to nominal for small ``n`` and extreme rates (Brown, Cai &
    DasGupta, 2001, who recommend it over Wald and, as less conservative, over
    Clopper-Pearson). Source: E. B. Wilson, 1927, "Probable inference, the law of succession,
    and statistical inference", JASA 22(158); L. D. Brown, T. T. Cai & A. DasGupta, 2001,
    "Interval estimation for a binomial proportion", Statistical Science 16(2). Equal to
    ``statsmodels.stats.proportion.proportion_confint(k, n, alpha, method="wilson")``.
    """
    k = float(successes)
    m = float(n)
    if m < 1 or m != int(m):
        raise ValueError(f"need a whole number of trials n >= 1, got {n}")
    if not 0 <= k <= m or k != int(k):
        raise ValueError(f"successes must be a whole number in [0, n={int(m)}], got {successes}")
    z = _z(confidence)
    p = k / m
    z2 = z * z
    denom = 1.0 + z2 / m
    centre = (p + z2 / (2.0 * m)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / m + z2 / (4.0 * m * m))
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == m else min(1.0, centre + half)
    return lo, hi


def wilson_summary(successes: int, n: int, confidence: float = 0.95) -> MetricSummary:
    """``MetricSummary(k / n, lo, hi, method="wilson")`` with :func:`wilson_interval`.

    The one helper every report of a binary rate uses (success rates, oracle success, NAV-NF's
    Reach / Found / Reach&Found SR, ...), from counts; :func:`rate_summary` from 0/1 values.
    """
    lo, hi = wilson_interval(successes, n, confidence)
    return MetricSummary(float(successes) / float(n), lo, hi, "wilson")


def is_binary(values: ArrayLike) -> bool:
    """Whether ``values`` is non-empty and every value is 0 or 1 (a per-episode rate such as success)."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    return len(v) > 0 and bool(np.all((v == 0.0) | (v == 1.0)))


def rate_summary(values: ArrayLike, confidence: float = 0.95) -> MetricSummary:
    """Mean and Wilson interval (:func:`wilson_interval`) of per-episode 0/1 outcomes."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if not is_binary(v):
        raise ValueError("a Wilson interval needs per-episode values that are all 0 or 1")
    return wilson_summary(int(v.sum()), len(v), confidence)


#: Up to this many (resample, episode) cells the bootstrap draws all its resamples at once
#: (4,194 episodes at 1,000 resamples): the one matrix product of before, the same numbers.
BOOTSTRAP_SINGLE_BLOCK_CELLS = 1 << 22
#: Beyond, it streams blocks of at most this many cells (4 MiB of int64 draws, five rows at
#: 100,000 episodes): memory stays bounded at any number of episodes, and blocks this small
#: stay in cache (``benchmarks/eval_process_bench.py`` times them against 8x larger ones).
BOOTSTRAP_BLOCK_CELLS = 1 << 19


def _bootstrap_count_blocks(
    n: int, n_boot: int, rng: np.random.Generator, block_cells: int | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """``(first, counts)`` blocks of the ``(n_boot, n)`` resample counts, in resample order.

    Row ``b`` of the whole matrix says how often resample ``b`` draws each episode; its draws
    are row ``b`` of ``rng.integers(0, n, size=(n_boot, n))``. The blocks draw
    ``rng.integers(0, n, size=(rows, n))`` in turn, which is the same stream of numbers
    (NumPy's bounded integers consume the generator draw by draw), so the counts do not
    depend on the block size; only ``rows * n`` of them exist at a time (all of them up
    to :data:`BOOTSTRAP_SINGLE_BLOCK_CELLS`, else ``block_cells`` or
    :data:`BOOTSTRAP_BLOCK_CELLS`).
    """
    if block_cells is not None:
        cells = int(block_cells)
    else:
        cells = n_boot * n if n_boot * n <= BOOTSTRAP_SINGLE_BLOCK_CELLS else BOOTSTRAP_BLOCK_CELLS
    rows = max(1, min(n_boot, cells // max(n, 1)))
    for first in range(0, n_boot, rows):
        k = min(rows, n_boot - first)
        draws = rng.integers(0, n, size=(k, n))
        draws += (np.arange(k, dtype=np.int64) * n)[:, None]  # row r's episodes -> cells r * n + i
        counts = np.bincount(draws.ravel(), minlength=k * n).reshape(k, n)
        del draws
        yield first, counts.astype(np.float64)


def _bootstrap_counts(n: int, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """``(n_boot, n)`` resample counts: row b says how often each episode is drawn.

    The draws are ``rng.integers(0, n, size=(n_boot, n))``: resample b takes episodes
    ``draws[b]``; counting them lets one matrix product give every resampled mean. The
    whole matrix, for few units (clusters); :func:`summarize_many` streams it instead.
    """
    out = np.empty((n_boot, n))
    for first, counts in _bootstrap_count_blocks(n, n_boot, rng):
        out[first : first + len(counts)] = counts
    return out


def _linear_quantile(sorted_values: np.ndarray, q: float) -> np.ndarray:
    """``numpy.quantile(values, q, axis=0)`` (``method="linear"``) of column-sorted finite values.

    Hyndman & Fan's type 7, with NumPy's own arithmetic, so the same numbers: the order
    statistics ``a = x_(k)``, ``b = x_(k+1)`` at ``k = floor(h)``, ``h = (n - 1) q`` (``h >= n - 1``:
    the largest value), ``g = h - k``, and ``a + (b - a) g``, or ``b - (b - a)(1 - g)`` when
    ``g >= 0.5``. ``numpy.quantile`` itself calls ``numpy.unique``, which imports ``numpy.ma``:
    a cost every ``lingonav eval`` run would pay.
    """
    n = len(sorted_values)
    h = (n - 1) * float(q)
    if h >= n - 1:
        return sorted_values[-1].copy()
    k = max(0, math.floor(h))
    g = h - k
    a, b = sorted_values[k], sorted_values[k + 1]
    diff = b - a
    return b - diff * (1.0 - g) if g >= 0.5 else a + diff * g


def _quantiles(boot_means: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    alpha = (1.0 - confidence) / 2.0
    if np.all(np.isfinite(boot_means)):
        ordered = np.sort(boot_means, axis=0)
        return _linear_quantile(ordered, alpha), _linear_quantile(ordered, 1.0 - alpha)
    # Interpolating between two infinite means gives NaN: use order statistics then.
    lo, hi = np.quantile(boot_means, [alpha, 1.0 - alpha], axis=0, method="inverted_cdf")
    return lo, hi


def _column_methods(names: list[str], cols: list[np.ndarray], method: str | Mapping[str, str]) -> list[str]:
    """The interval method of every column: ``"wilson"`` or ``"bootstrap"``."""
    out = []
    for name, col in zip(names, cols):
        want = method.get(name, "auto") if isinstance(method, Mapping) else method
        if want not in ("auto", "wilson", "bootstrap"):
            raise ValueError(f"metric {name!r}: method must be 'auto', 'wilson' or 'bootstrap', not {want!r}")
        binary = is_binary(col)
        if want == "wilson" and not binary:
            raise ValueError(f"metric {name!r}: a Wilson interval needs per-episode values that are all 0 or 1")
        out.append("wilson" if want == "wilson" or (want == "auto" and binary and is_rate_name(name)) else "bootstrap")
    return out


#: Per-episode metric names that are rates (0/1 per episode), as lingonav and the official scripts name them.
RATE_NAMES = frozenset({"sr", "osr", "rgs", "success", "correct", "found", "reached", "oracle_success"})


def is_rate_name(name: str) -> bool:
    """Whether ``name`` names a rate (``success``, ``oracle_success``, ``SR``, ``reach_success``, ...).

    ``"auto"`` intervals give Wilson only to binary columns with such a name, so that a
    metric which merely happens to be all 0 or 1 (a perfect agent's navigation error, nDTW of 1
    everywhere) keeps its bootstrap interval.
    """
    n = name.lower()
    return n in RATE_NAMES or n.endswith(("success", "_sr", " sr", "_rate"))


def summarize_many(
    metrics: Mapping[str, ArrayLike],
    n_boot: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
    method: str | Mapping[str, str] = "auto",
) -> dict[str, MetricSummary]:
    """:func:`summarize` for several metrics of the same episodes with shared resamples.

    ``method`` (one string for all, or ``{metric: method}``, missing metrics ``"auto"``):
    ``"auto"`` gives a column whose values are all 0 or 1 and whose name names a rate
    (:func:`is_rate_name`: success, oracle_success, SR, OSR, ...) the Wilson score interval
    (:func:`wilson_interval`) and every other column the percentile bootstrap; ``"wilson"``
    insists on Wilson (an error for a non-binary column); ``"bootstrap"`` always resamples.
    Paired differences (which can be all 0) use :func:`paired_difference`. Every
    bootstrapped metric is resampled with the same ``n_boot`` draws of episodes (a paired
    bootstrap, so differences between metrics are consistent): resample ``b`` draws
    row ``b`` of ``numpy.random.default_rng(seed).integers(0, n, size=(n_boot, n))``, and
    the resampled means are matrix products of the draw counts with the values: one
    product up to :data:`BOOTSTRAP_SINGLE_BLOCK_CELLS` (resample, episode) cells (4,194
    episodes at 1,000 resamples), beyond that streamed in blocks of
    :data:`BOOTSTRAP_BLOCK_CELLS` cells, so memory stays bounded at any ``n`` (the same
    draws, the same means up to the rounding of the block-wise products). The draws do not
    depend on which columns are binary, so a
    bootstrapped metric's interval is the same (up to rounding) whatever else is
    summarized with it. Each summary's ``method`` records which interval it got.
    """
    names = list(metrics)
    if not names:
        return {}
    cols = [np.asarray(metrics[k], dtype=np.float64).reshape(-1) for k in names]
    n = len(cols[0])
    if any(len(c) != n for c in cols):
        raise ValueError("every metric needs one value per episode")
    if n == 0:
        raise ValueError("cannot summarize zero episodes")
    if n_boot < 1 or not 0 < confidence < 1:
        raise ValueError("need n_boot >= 1 and 0 < confidence < 1")
    methods = _column_methods(names, cols, method)
    values = np.stack(cols, axis=1)  # (n, K)
    means = values.mean(axis=0)
    boot_cols = np.array([m == "bootstrap" for m in methods])
    finite = np.all(np.isfinite(values), axis=0)
    dense = finite & boot_cols
    dense_values = values[:, dense]
    boot = np.zeros((n_boot, len(names)))
    if boot_cols.any():
        # Streamed in blocks of resamples (bounded memory at any n), the same draws as one matrix.
        for first, counts in _bootstrap_count_blocks(n, n_boot, np.random.default_rng(seed)):
            rows = slice(first, first + len(counts))
            if dense.any():
                boot[rows, dense] = counts @ dense_values / n
            for k in np.flatnonzero(~finite & boot_cols):
                # 0 * inf is NaN in a matrix product; sum only the drawn episodes instead.
                col = values[:, k]
                boot[rows, k] = [col[row > 0] @ row[row > 0] / n for row in counts]
    lo, hi = _quantiles(boot, confidence)
    out = {}
    for i, k in enumerate(names):
        if methods[i] == "wilson":
            out[k] = wilson_summary(int(cols[i].sum()), n, confidence)
        else:
            out[k] = MetricSummary(float(means[i]), float(lo[i]), float(hi[i]), "bootstrap")
    return out


def summarize(
    values: ArrayLike, n_boot: int = 1000, seed: int = 0, confidence: float = 0.95, method: str = "auto"
) -> MetricSummary:
    """Mean and confidence interval (95% by default) of per-episode values.

    ``method="auto"`` (default): values that are all 0 or 1 (taken as a rate: pass
    ``method="bootstrap"`` for a non-rate that may be all 0 or 1) get the Wilson score
    interval (:func:`wilson_interval`; Wilson, 1927; Brown, Cai & DasGupta, 2001), anything
    else the percentile bootstrap: ``n_boot`` resamples of the episodes with replacement
    (``numpy.random.default_rng(seed)``, so results are reproducible), reporting the
    ``(1 - confidence)/2`` and ``(1 + confidence)/2`` quantiles of the resampled means
    (Efron & Tibshirani, 1993). ``"wilson"`` / ``"bootstrap"`` force one (see
    :func:`summarize_many`). Returns ``MetricSummary(mean, lo, hi)``, which unpacks as a
    tuple and carries ``method``.
    """
    if method == "auto":  # an unnamed column is judged by its values alone
        method = "wilson" if is_binary(np.asarray(values, dtype=np.float64).reshape(-1)) else "bootstrap"
    return summarize_many({"value": values}, n_boot=n_boot, seed=seed, confidence=confidence, method=method)["value"]


def cluster_bootstrap_diff(
    values_a: ArrayLike,
    values_b: ArrayLike,
    clusters: ArrayLike,
    n_boot: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
) -> MetricSummary:
    """Mean paired difference ``a - b`` with a cluster (e.g. house) bootstrap interval.

    Episode ``i`` was played by both systems: ``d_i = a_i - b_i``; ``clusters[i]`` is its
    cluster (the house or scene, any hashable labels), since episodes of one house are not
    independent. The point estimate is ``mean_i d_i``. Each of ``n_boot`` resamples draws the
    ``C`` clusters with replacement (``numpy.random.default_rng(seed)``) and keeps every
    episode of each drawn cluster, paired (so a cluster drawn twice counts twice); its
    statistic is the mean ``d`` over the kept episodes, ``sum_c w_c S_c / sum_c w_c N_c`` with
    ``w_c`` the times cluster ``c`` was drawn, ``S_c`` its sum of ``d`` and ``N_c`` its episode
    count. ``[lo, hi]`` are the ``(1 -+ confidence)/2`` quantiles of the resampled statistics
    (the percentile cluster bootstrap; Davison & Hinkley, 1997, sec. 3.8; Field & Welsh,
    2007, "Bootstrapping clustered data", JRSS-B 69(3)). A finding "a beats b" holds when
    ``lo > 0``. Needs at least two clusters (one cluster gives no between-cluster spread)
    and finite values. Returns ``MetricSummary(mean, lo, hi, method="cluster_bootstrap")``.
    """
    a = np.asarray(values_a, dtype=np.float64).reshape(-1)
    b = np.asarray(values_b, dtype=np.float64).reshape(-1)
    c = np.asarray(clusters).reshape(-1)
    if not len(a) == len(b) == len(c):
        raise ValueError(f"values_a ({len(a)}), values_b ({len(b)}) and clusters ({len(c)}) need one entry per episode")
    if len(a) == 0:
        raise ValueError("cannot compare zero episodes")
    if n_boot < 1 or not 0 < confidence < 1:
        raise ValueError("need n_boot >= 1 and 0 < confidence < 1")
    with np.errstate(invalid="ignore"):
        d = a - b
    if not np.all(np.isfinite(d)):
        raise ValueError("paired differences must be finite (an infinite value on both sides has no difference)")
    _, which = np.unique(c, return_inverse=True)
    which = which.reshape(-1)
    n_clusters = int(which.max()) + 1
    if n_clusters < 2:
        raise ValueError("a cluster bootstrap needs at least two clusters")
    sums = np.bincount(which, weights=d, minlength=n_clusters)
    sizes = np.bincount(which, minlength=n_clusters).astype(np.float64)
    counts = _bootstrap_counts(n_clusters, n_boot, np.random.default_rng(seed))
    boot = (counts @ sums) / (counts @ sizes)
    lo, hi = _quantiles(boot[:, None], confidence)
    return MetricSummary(float(d.mean()), float(lo[0]), float(hi[0]), "cluster_bootstrap")


def paired_difference(
    values_a: ArrayLike,
    values_b: ArrayLike,
    clusters: ArrayLike | None = None,
    n_boot: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
) -> MetricSummary:
    """Mean of the paired per-episode differences ``a - b`` with a bootstrap interval.

    Without ``clusters``: the percentile bootstrap over episodes of ``d_i = a_i - b_i``
    (:func:`summarize` with ``method="bootstrap"``: a difference is never given a Wilson
    interval, even when every ``d_i`` happens to be 0 or 1). With ``clusters`` (one house
    or scene label per episode): :func:`cluster_bootstrap_diff`, which resamples whole
    clusters and is the honest choice when episodes share houses.
    """
    if clusters is not None:
        return cluster_bootstrap_diff(values_a, values_b, clusters, n_boot=n_boot, seed=seed, confidence=confidence)
    a = np.asarray(values_a, dtype=np.float64).reshape(-1)
    b = np.asarray(values_b, dtype=np.float64).reshape(-1)
    if len(a) != len(b):
        raise ValueError(f"values_a ({len(a)}) and values_b ({len(b)}) need one entry per episode")
    return summarize(a - b, n_boot=n_boot, seed=seed, confidence=confidence, method="bootstrap")
