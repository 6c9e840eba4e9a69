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
  - choices: the mean runs over the **infeasible** episodes, where searching the room is
    the task (on a feasible episode the searcher should stop at the object, which the
    ObjectNav SR/SPL of the feasible subset measure); ``l/max(p, l)`` uses SPL's
    conventions (``0/0 = 1``); ``min(1, p/l)`` with ``l = 0`` is 1 (the datasets drop such
    episodes anyway). ``l/max(p,l)`` punishes wandering, ``min(1, p/l)`` an agent that
    answers NOT_FOUND on entering the room without searching, ``F1`` an agent that answers
    NOT_FOUND always (its precision is the infeasible share, and without moving its
    ``S_reach`` is 0 too).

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

from lingonav.evaluation.metrics import MetricSummary, spl, wilson_summary

#: Answers an episode can end with.
ANSWER_NONE, ANSWER_STOP, ANSWER_NOT_FOUND = "none", "stop", "not_found"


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


def navnf_metrics(terms: Sequence[EpisodeTerms | Mapping[str, Any]]) -> dict[str, float]:
    """Every NAV-NF metric of a set of episodes (see the module docstring), as plain numbers."""
    return _metrics_from_columns(_columns(terms), None)


def _metrics_from_columns(c: dict[str, np.ndarray], idx: np.ndarray | None) -> dict[str, float]:
    if idx is not None:
        c = {k: v[idx] for k, v in c.items()}
    inf = ~c["feasible"]
    reach_spl = np.asarray(spl(c["reached"], c["l_reach"], c["p_reach"]), dtype=float)
    term = c["reached"] * c["coverage"] * explore_efficiency(c["p_explore"], c["l_explore"])
    f1 = found_f1(c["not_found"], c["feasible"])
    out = {
        "reach_sr": float(c["reached"].mean()),
        "found_sr": float(c["not_found"][inf].mean()) if inf.any() else float("nan"),
        "reach_found_sr": float((c["reached"] * c["correct"]).mean()),
        "reach_spl": float(reach_spl.mean()),
        "found_f1": f1,
        "reach_found_spl": float(f1 * term[inf].mean()) if inf.any() else float("nan"),
        "coverage": float(c["coverage"][inf].mean()) if inf.any() else float("nan"),
        "reach_length": float(c["p_reach"].mean()),
        "explore_length": float(c["p_explore"][inf].mean()) if inf.any() else float("nan"),
    }
    return out


def summarize_navnf(
    terms: Sequence[EpisodeTerms | Mapping[str, Any]], n_boot: int = 1000, seed: int = 0, confidence: float = 0.95
) -> dict[str, MetricSummary]:
    """Every metric of :func:`navnf_metrics` with a 95% (``confidence``) interval.

    Reach SR, Found SR and Reach&Found SR (rates of 0/1 outcomes) get Wilson score intervals
    from their counts (Found SR over the infeasible episodes); the other metrics a
    percentile bootstrap over episodes. Resamples are stratified by feasibility (each draws
    as many feasible and infeasible episodes as the data has), so the infeasible-only means
    and F1 are defined in every one. Undefined metrics (no infeasible episode) are NaN.
    """
    c = _columns(terms)
    point = _metrics_from_columns(c, None)
    rng = np.random.default_rng(seed)
    feas = np.flatnonzero(c["feasible"])
    infs = np.flatnonzero(~c["feasible"])
    boots: dict[str, list[float]] = {k: [] for k in point}
    for _ in range(n_boot):
        idx = np.concatenate([feas[rng.integers(len(feas), size=len(feas))] if len(feas) else feas,
                              infs[rng.integers(len(infs), size=len(infs))] if len(infs) else infs])  # fmt: skip
        for k, v in _metrics_from_columns(c, idx).items():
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
