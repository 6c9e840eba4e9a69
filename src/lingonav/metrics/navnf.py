"""NAV-NF metrics: Reach SR, Found SR, Reach&Found SR, Reach SPL, Reach&Found SPL, coverage.

Source: the NAV-NF task definition (issue 9, after the NAV-NF / ROAM work on REVERIE);
SPL from Anderson et al. 2018 (arXiv 1807.06757), implemented once in
:func:`lingonav.evaluation.metrics.spl`. Per episode ``i`` with the agent's walk
``v_0 .. v_T`` (viewpoint indices) and final answer (STOP, NOT_FOUND, or none at the step
limit):

* ``S_reach,i`` = 1 if some ``v_t`` lies in the target room (the walk *visits* it; stopping
  there is not required).
* ``Found_i`` (infeasible episodes) = 1 if the answer is NOT_FOUND.
  **Found SR** = mean of ``Found_i`` over the infeasible episodes.
* ``Correct_i`` = NOT_FOUND on an infeasible episode, STOP at a goal viewpoint (one that sees
  the object within 3 m) on a feasible one. **Reach&Found SR** = mean over *all* episodes
  of ``S_reach,i * Correct_i`` (choice: the feasible half keeps an agent that always answers
  NOT_FOUND after a search from scoring on it).
* **Reach SR** = mean ``S_reach,i``; **Reach SPL** = mean ``S_reach,i * l_reach,i /
  max(p_reach,i, l_reach,i)`` over all episodes, ``l_reach`` the reach path's length and
  ``p_reach`` the length the agent walked up to its first viewpoint in the target room.
* **Reach&Found SPL** =
  ``F1_found * mean_i( S_reach,i * C_i * l_e,i / max(p_e,i, l_e,i) * min(1, p_e,i / l_e,i) )``

  - ``p_e,i``: the length the agent walked from its first viewpoint in the target room to
    the end (0 if it never got there); ``l_e,i``: the reference explore path's length.
  - ``C_i`` (**coverage**): the fraction of the target room's objects within 3 m (the
    annotation of :func:`lingonav.world.visibility.object_visibility`) of some viewpoint of
    the agent's walk from its first viewpoint in the room on.
  - ``F1_found``: F1 of NOT_FOUND as the positive class over *all* episodes (precision =
    correct NOT_FOUNDs / NOT_FOUND answers, recall = correct NOT_FOUNDs / infeasible
    episodes; 0 when there is no NOT_FOUND answer).
  - choices: the mean runs over the **infeasible** episodes by default
    (``rf_spl_over="infeasible"``), where searching the room is the task (on a feasible episode
    the searcher should stop at the object, which the ObjectNav SR/SPL of the feasible subset
    measure); ``rf_spl_over="all"`` averages the same term over all ``N`` episodes, as the
    NAV-NF paper's eq. 3.2 writes it (a feasible episode's ``l_e`` is its pair's explore path,
    its ``C_i`` the same coverage); ``l/max(p, l)`` uses SPL's
    conventions (``0/0 = 1``); ``min(1, p/l)`` with ``l = 0`` is 1 (the datasets drop such
    episodes anyway). ``l/max(p,l)`` punishes wandering, ``min(1, p/l)`` an agent that
    answers NOT_FOUND on entering the room without searching, ``F1`` an agent that answers
    NOT_FOUND always (its precision is the infeasible share, and without moving its
    ``S_reach`` is 0 too).

Paired comparisons of two agents on the same episodes (:func:`paired_cluster_difference`):
the difference of any of these metrics with a 95% cluster-bootstrap interval over houses
(episodes of one house are not independent), every dataset-level term recomputed in each
resample.

Confidence intervals (95%): the three binary rates (Reach SR, Found SR over the infeasible
episodes, Reach&Found SR) get Wilson score intervals from their counts
(:func:`lingonav.evaluation.metrics.wilson_summary`), which stay informative at 0 or 100%;
every other metric a percentile bootstrap over episodes, one set of resamples shared by all
of them; dataset-level terms (``F1_found``, the infeasible-only means) are recomputed inside
every resample, so the interval of R&F SPL includes the F1's uncertainty. Each summary's
``method`` says which.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lingonav.errors import OptionError
from lingonav.metrics.core import (
    MetricSummary,
    _bootstrap_counts,
    _quantiles,
    spl,
    wilson_summary,
)

#: Answers an episode can end with.
ANSWER_NONE, ANSWER_STOP, ANSWER_NOT_FOUND = "none", "stop", "not_found"
#: The episodes R&F SPL's mean runs over: the infeasible ones (default) or all N (the paper's eq. 3.2).
RF_SPL_OVER = ("infeasible", "all")


def _check_over(rf_spl_over: str) -> None:
    if rf_spl_over not in RF_SPL_OVER:
        raise OptionError("rf_spl_over", f"must be one of {RF_SPL_OVER}, got {rf_spl_over!r}")


@dataclass(frozen=True)
class EpisodeTerms:
    """The per-episode quantities every NAV-NF metric is built from."""

    feasible: bool
    answer: str  # "stop", "not_found" or "none"
    reached: bool
    correct: bool
    p_reach: float  # metres walked until the first viewpoint in the target room (total if never)
    l_reach: float
    p_explore: float  # metres walked from the first viewpoint in the room to the end
    l_explore: float
    coverage: float  # C_i

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def episode_terms(
    walk: Sequence[int], answer: str, *, feasible: bool, room_mask: np.ndarray, goal_nodes: Sequence[int],
    distances: np.ndarray, visible: np.ndarray, room_objects: Sequence[int], l_reach: float, l_explore: float,
) -> EpisodeTerms:
    """The terms of one episode from the agent's walk (node indices, start first) and final answer.

    Args:
        room_mask: ``(N,)`` bool, the viewpoints of the target room.
        goal_nodes: node indices where STOP finds the object (feasible episodes).
        distances: the graph's all-pairs distances (edge lengths between consecutive nodes).
        visible: the ``(N, M)`` object annotation; ``room_objects`` its columns of the room's objects.
    """
    if answer not in (ANSWER_NONE, ANSWER_STOP, ANSWER_NOT_FOUND):
        raise ValueError(f"unknown answer {answer!r}")
    w = np.asarray(list(walk), dtype=np.int64)
    steps = distances[w[:-1], w[1:]] if len(w) > 1 else np.zeros(0)
    inside = np.flatnonzero(room_mask[w])
    reached = len(inside) > 0
    first = int(inside[0]) if reached else len(w) - 1
    p_reach = float(steps[:first].sum())
    p_explore = float(steps[first:].sum()) if reached else 0.0
    objs = list(room_objects)
    if not reached:
        cov = 0.0
    elif not objs:
        cov = 1.0
    else:
        cov = float(visible[w[first:]][:, objs].any(axis=0).mean())
    if feasible:
        correct = answer == ANSWER_STOP and int(w[-1]) in set(int(g) for g in goal_nodes)
    else:
        correct = answer == ANSWER_NOT_FOUND
    return EpisodeTerms(feasible, answer, reached, bool(correct), p_reach, float(l_reach), p_explore, float(l_explore), cov)


def found_f1(not_found: np.ndarray, feasible: np.ndarray) -> float:
    """F1 of NOT_FOUND answers as the positive class (0 when no episode answers NOT_FOUND or none is infeasible)."""
    nf = np.asarray(not_found, dtype=bool)
    inf = ~np.asarray(feasible, dtype=bool)
    tp = float((nf & inf).sum())
    if tp == 0:
        return 0.0
    precision = tp / float(nf.sum())
    recall = tp / float(inf.sum())
    return 2 * precision * recall / (precision + recall)


def explore_efficiency(p_explore: np.ndarray, l_explore: np.ndarray) -> np.ndarray:
    """``l/max(p, l) * min(1, p/l)`` per episode, with ``0/0 = 1`` in both factors."""
    p = np.asarray(p_explore, dtype=float)
    l = np.asarray(l_explore, dtype=float)
    long_ = np.asarray(spl(np.ones_like(p), l, p), dtype=float)  # l / max(p, l), SPL's conventions
    with np.errstate(divide="ignore", invalid="ignore"):
        short = np.where(l > 0, np.minimum(1.0, p / np.where(l > 0, l, 1.0)), 1.0)
    return long_ * short


def _columns(terms: Sequence[EpisodeTerms | Mapping[str, Any]]) -> dict[str, np.ndarray]:
    rows = [t.as_dict() if isinstance(t, EpisodeTerms) else dict(t) for t in terms]
    if not rows:
        raise ValueError("no episodes")
    return {
        "feasible": np.array([bool(r["feasible"]) for r in rows]),
        "not_found": np.array([r["answer"] == ANSWER_NOT_FOUND for r in rows]),
        "reached": np.array([bool(r["reached"]) for r in rows], dtype=float),
        "correct": np.array([bool(r["correct"]) for r in rows], dtype=float),
        "p_reach": np.array([float(r["p_reach"]) for r in rows]),
        "l_reach": np.array([float(r["l_reach"]) for r in rows]),
        "p_explore": np.array([float(r["p_explore"]) for r in rows]),
        "l_explore": np.array([float(r["l_explore"]) for r in rows]),
        "coverage": np.array([float(r["coverage"]) for r in rows]),
    }


def navnf_metrics(terms: Sequence[EpisodeTerms | Mapping[str, Any]], rf_spl_over: str = "infeasible") -> dict[str, float]:
    """Every NAV-NF metric of a set of episodes (see the module docstring), as plain numbers.

    ``rf_spl_over``: the episodes R&F SPL's mean runs over, ``"infeasible"`` (default) or
    ``"all"`` (the paper's eq. 3.2).
    """
    _check_over(rf_spl_over)
    return _metrics_from_columns(_columns(terms), None, rf_spl_over)


def _metrics_from_columns(c: dict[str, np.ndarray], idx: np.ndarray | None, rf_spl_over: str = "infeasible") -> dict[str, float]:
    if idx is not None:
        c = {k: v[idx] for k, v in c.items()}
    inf = ~c["feasible"]
    reach_spl = np.asarray(spl(c["reached"], c["l_reach"], c["p_reach"]), dtype=float)
    term = c["reached"] * c["coverage"] * explore_efficiency(c["p_explore"], c["l_explore"])
    f1 = found_f1(c["not_found"], c["feasible"])
    if rf_spl_over == "all":
        rf_spl = float(f1 * term.mean())
    else:
        rf_spl = float(f1 * term[inf].mean()) if inf.any() else float("nan")
    out = {
        "reach_sr": float(c["reached"].mean()),
        "found_sr": float(c["not_found"][inf].mean()) if inf.any() else float("nan"),
        "reach_found_sr": float((c["reached"] * c["correct"]).mean()),
        "reach_spl": float(reach_spl.mean()),
        "found_f1": f1,
        "reach_found_spl": rf_spl,
        "coverage": float(c["coverage"][inf].mean()) if inf.any() else float("nan"),
        "reach_length": float(c["p_reach"].mean()),
        "explore_length": float(c["p_explore"][inf].mean()) if inf.any() else float("nan"),
    }
    return out


def weighted_metrics(
    terms: Sequence[EpisodeTerms | Mapping[str, Any]], weights: np.ndarray, rf_spl_over: str = "infeasible"
) -> dict[str, np.ndarray]:
    """Every metric of :func:`navnf_metrics` under ``(R, N)`` episode weights, one row per weighting.

    Each mean becomes a weighted mean (``sum w x / sum w`` over the episodes it runs over) and
    F1 is computed from weighted counts (``2 TP / (predicted + actual)``); a resample that draws
    episode ``i`` ``w_i`` times is the weighting ``w``, and ``weights = ones((1, N))`` gives
    :func:`navnf_metrics` exactly (up to rounding). A metric with no weight on its episodes is NaN.
    """
    _check_over(rf_spl_over)
    c = _columns(terms)
    w = np.atleast_2d(np.asarray(weights, dtype=float))
    inf = (~c["feasible"]).astype(float)
    nf = c["not_found"].astype(float)

    def mean(x: np.ndarray, sub: np.ndarray | None = None) -> np.ndarray:
        ww = w if sub is None else w * sub
        tot = ww.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(tot > 0, (ww @ x) / np.where(tot > 0, tot, 1.0), np.nan)

    reach_spl = np.asarray(spl(c["reached"], c["l_reach"], c["p_reach"]), dtype=float)
    term = c["reached"] * c["coverage"] * explore_efficiency(c["p_explore"], c["l_explore"])
    tp = w @ (nf * inf)
    denom = w @ nf + w @ inf
    with np.errstate(invalid="ignore", divide="ignore"):
        f1 = np.where(tp > 0, 2.0 * tp / np.where(denom > 0, denom, 1.0), 0.0)
    return {
        "reach_sr": mean(c["reached"]),
        "found_sr": mean(nf, inf),
        "reach_found_sr": mean(c["reached"] * c["correct"]),
        "reach_spl": mean(reach_spl),
        "found_f1": f1,
        "reach_found_spl": f1 * (mean(term) if rf_spl_over == "all" else mean(term, inf)),
        "coverage": mean(c["coverage"], inf),
        "reach_length": mean(c["p_reach"]),
        "explore_length": mean(c["p_explore"], inf),
    }


def paired_cluster_difference(
    terms_a: Sequence[EpisodeTerms | Mapping[str, Any]], terms_b: Sequence[EpisodeTerms | Mapping[str, Any]],
    clusters: Sequence[Any], metric: str, *, n_boot: int = 1000, seed: int = 0, confidence: float = 0.95,
    rf_spl_over: str = "infeasible",
) -> MetricSummary:
    """``metric(a) - metric(b)`` of two agents on the same episodes, with a cluster-bootstrap interval.

    ``terms_a[i]`` and ``terms_b[i]`` are the same episode, ``clusters[i]`` its house. Each of
    ``n_boot`` resamples draws the houses with replacement (the generator and draws of
    :func:`lingonav.evaluation.metrics.cluster_bootstrap_diff`, so for a mean metric such as
    Reach SR the interval is exactly that function's on the per-episode differences) and weights
    every episode by the times its house was drawn; the metric of both agents is recomputed under
    that weighting (:func:`weighted_metrics`: F1 and the infeasible-only means included) and the
    difference kept. ``[lo, hi]`` are the ``(1 -+ confidence)/2`` quantiles (percentile cluster
    bootstrap; Field & Welsh 2007). "a beats b" holds when ``lo > 0``.
    """
    if not len(terms_a) == len(terms_b) == len(clusters):
        raise ValueError(f"terms_a ({len(terms_a)}), terms_b ({len(terms_b)}) and clusters ({len(clusters)}) need one entry per episode")
    if not len(terms_a):
        raise ValueError("cannot compare zero episodes")
    ca, cb = _columns(terms_a), _columns(terms_b)
    if not np.array_equal(ca["feasible"], cb["feasible"]):
        raise ValueError("terms_a and terms_b must be the same episodes (their feasibility differs)")
    _, which = np.unique(np.asarray(clusters, dtype=object).astype(str), return_inverse=True)
    which = which.reshape(-1)
    n_clusters = int(which.max()) + 1
    if n_clusters < 2:
        raise ValueError("a cluster bootstrap needs at least two clusters")
    point_a = weighted_metrics(terms_a, np.ones((1, len(which))), rf_spl_over)
    if metric not in point_a:
        raise OptionError("metric", f"unknown {metric!r}; choose from {', '.join(point_a)}")
    point = float(point_a[metric][0] - weighted_metrics(terms_b, np.ones((1, len(which))), rf_spl_over)[metric][0])
    counts = _bootstrap_counts(n_clusters, n_boot, np.random.default_rng(seed)).astype(float)
    w = counts[:, which]
    diff = weighted_metrics(terms_a, w, rf_spl_over)[metric] - weighted_metrics(terms_b, w, rf_spl_over)[metric]
    diff = diff[np.isfinite(diff)]
    if not len(diff):
        return MetricSummary(point, float("nan"), float("nan"), "cluster_bootstrap")
    lo, hi = _quantiles(diff[:, None], confidence)
    return MetricSummary(point, float(lo[0]), float(hi[0]), "cluster_bootstrap")


def verdict(difference: MetricSummary, direction: int = 1) -> str:
    """``"holds"`` when the interval excludes 0 on the side of ``direction`` (+1: a > b, -1: a < b),
    ``"reversed"`` when it excludes 0 on the other side, else ``"undecided"``."""
    lo, hi = difference.lo, difference.hi
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "undecided"
    if (direction > 0 and lo > 0) or (direction < 0 and hi < 0):
        return "holds"
    if (direction > 0 and hi < 0) or (direction < 0 and lo > 0):
        return "reversed"
    return "undecided"


def summarize_navnf(
    terms: Sequence[EpisodeTerms | Mapping[str, Any]], n_boot: int = 1000, seed: int = 0, confidence: float = 0.95,
    rf_spl_over: str = "infeasible",
) -> dict[str, MetricSummary]:
    """Every metric of :func:`navnf_metrics` with a 95% (``confidence``) interval.

    Reach SR, Found SR and Reach&Found SR (rates of 0/1 outcomes) get Wilson score intervals
    from their counts (Found SR over the infeasible episodes); the other metrics a
    percentile bootstrap over episodes. Resamples are stratified by feasibility (each draws
    as many feasible and infeasible episodes as the data has), so the infeasible-only means
    and F1 are defined in every one. Undefined metrics (no infeasible episode) are NaN.
    """
    _check_over(rf_spl_over)
    c = _columns(terms)
    point = _metrics_from_columns(c, None, rf_spl_over)
    rng = np.random.default_rng(seed)
    feas = np.flatnonzero(c["feasible"])
    infs = np.flatnonzero(~c["feasible"])
    boots: dict[str, list[float]] = {k: [] for k in point}
    for _ in range(n_boot):
        idx = np.concatenate([feas[rng.integers(len(feas), size=len(feas))] if len(feas) else feas,
                              infs[rng.integers(len(infs), size=len(infs))] if len(infs) else infs])  # fmt: skip
        for k, v in _metrics_from_columns(c, idx, rf_spl_over).items():
            boots[k].append(v)
    lo_q, hi_q = (1 - confidence) / 2, (1 + confidence) / 2
    inf = ~c["feasible"]
    rates = {  # binary rate -> (successes, trials)
        "reach_sr": (c["reached"].sum(), len(inf)),
        "found_sr": (c["not_found"][inf].sum(), int(inf.sum())),
        "reach_found_sr": ((c["reached"] * c["correct"]).sum(), len(inf)),
    }
    out = {}
    for k, v in point.items():
        b = np.asarray(boots[k])
        if not np.isfinite(v):
            out[k] = MetricSummary(v, v, v)
        elif k in rates:
            out[k] = wilson_summary(int(rates[k][0]), rates[k][1], confidence)
        else:
            out[k] = MetricSummary(float(v), float(np.quantile(b, lo_q)), float(np.quantile(b, hi_q)))
    return out
