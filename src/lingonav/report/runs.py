"""Reading run directories and lining several runs up on the same episodes.

A run directory is what ``lingonav evaluate`` (:func:`lingonav.evaluation.runner.write_outputs`)
writes: ``metrics.json`` (meta, summary, by_difficulty) and ``trajectories.jsonl`` (one
record per episode). Comparing runs means joining their records on ``episode_id`` and
ordering the shared episodes by how much the runs disagree on them.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import FormatError, OptionError

#: Episode outcomes the browser filters on.
OUTCOMES = ("success", "failure", "not_found")

#: GraphSim's NOT_FOUND action (NAV-NF: "the target is not here").
NOT_FOUND_ACTION = -2


@dataclass
class Run:
    """One run directory: its metadata, summaries and per-episode records (in log order)."""

    path: Path
    name: str
    meta: dict[str, Any]
    summary: dict[str, dict[str, float]]
    by_difficulty: dict[str, dict[str, dict[str, float]]]
    records: list[dict[str, Any]]

    @property
    def task(self) -> str:
        return str(self.meta.get("task") or (self.records[0].get("task") if self.records else ""))

    @property
    def label(self) -> str:
        """``<directory> (<agent>)``, or just the directory name when the agent is unknown."""
        agent = self.meta.get("agent")
        return f"{self.name} ({agent})" if agent and agent != self.name else self.name


def load_run(path: str | os.PathLike[str]) -> Run:
    """Read a run directory; :class:`FormatError` names the file and record of anything malformed."""
    from lingonav.evaluation.runner import read_log

    root = Path(path)
    if not root.is_dir():
        raise OptionError("RUN_DIR", f"{root} is not a directory (expected the --out folder of `lingonav evaluate`)")
    mpath = root / "metrics.json"
    try:
        metrics = json.loads(mpath.read_text())
    except FileNotFoundError:
        raise FormatError("missing", path=mpath, hint="a run directory is written by `lingonav evaluate --out DIR`") from None
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg})", path=mpath) from None
    if not isinstance(metrics, dict):
        raise FormatError("expected a JSON object", path=mpath)
    tpath = root / "trajectories.jsonl"
    if not tpath.exists():
        raise FormatError("missing", path=tpath, hint="rerun `lingonav evaluate` with this --out to write it")
    # Read-only: a report must not repair (truncate) someone's log.
    records = read_log(tpath, repair=False)
    for k, rec in enumerate(records):
        for field in ("episode_id", "scene_id", "metrics", "trajectory"):
            if field not in rec:
                raise FormatError("missing field", path=tpath, record=k, field=field)
        if not isinstance(rec["metrics"], dict):
            raise FormatError("expected an object of metrics", path=tpath, record=k, field="metrics")
    return Run(
        path=root,
        name=root.resolve().name,
        meta=dict(metrics.get("meta") or {}),
        summary=dict(metrics.get("summary") or {}),
        by_difficulty=dict(metrics.get("by_difficulty") or {}),
        records=records,
    )


def outcome(record: dict[str, Any]) -> str:
    """``"success"``, ``"failure"`` or ``"not_found"`` (the agent declared the target absent).

    NOT_FOUND is read from an explicit ``outcome`` field or ``metrics["not_found"]`` when
    the log has one, else from a graph episode (viewpoint-id trajectory) whose last action
    is GraphSim's NOT_FOUND (-2).
    """
    explicit = record.get("outcome")
    if explicit in OUTCOMES:
        return str(explicit)
    m = record["metrics"]
    if m.get("not_found"):
        return "not_found"
    traj, actions = record.get("trajectory") or [], record.get("actions") or []
    if traj and isinstance(traj[0], str) and actions and actions[-1] == NOT_FOUND_ACTION:
        return "not_found"
    return "success" if float(m.get("success", 0.0)) >= 0.5 else "failure"


@dataclass
class Alignment:
    """Runs joined on their shared episodes.

    ``episode_ids`` lists the shared episodes in the report's default order; ``records[r][k]``
    is run ``r``'s record of ``episode_ids[k]``; ``missing[r]`` counts run ``r``'s episodes
    that some other run lacks (left out of the comparison).
    """

    episode_ids: list[str]
    records: list[list[dict[str, Any]]]
    missing: list[int]
    disagreement: np.ndarray  # (n_episodes, 3): spread of success, SPL, distance to goal


def _spread(records_by_run: Sequence[dict[str, Any]], metric: str) -> float:
    vals = [float(r["metrics"][metric]) for r in records_by_run if isinstance(r["metrics"].get(metric), (int, float))]
    vals = [v for v in vals if np.isfinite(v)]
    return max(vals) - min(vals) if len(vals) > 1 else 0.0


def align_runs(runs: Sequence[Run]) -> Alignment:
    """Join ``runs`` on ``episode_id``.

    One run keeps its log order. Several runs keep only the episodes every run has, ordered
    so that the episodes where they differ most come first: by the spread (max - min over
    runs) of success, then of SPL, then of distance to goal, each descending; ties keep the
    first run's log order.
    """
    if not runs:
        raise OptionError("RUN_DIR", "give at least one run directory")
    tasks = {r.task for r in runs}
    if len(tasks) > 1:
        raise OptionError("RUN_DIR", f"runs of different tasks cannot be compared: {', '.join(f'{r.path} ({r.task})' for r in runs)}")
    by_run: list[dict[str, dict[str, Any]]] = []
    for r in runs:
        seen: dict[str, dict[str, Any]] = {}
        for k, rec in enumerate(r.records):
            if rec["episode_id"] in seen:
                raise FormatError(f"episode {rec['episode_id']!r} appears twice", path=r.path / "trajectories.jsonl", record=k)
            seen[rec["episode_id"]] = rec
        by_run.append(seen)
    shared = [rec["episode_id"] for rec in runs[0].records if all(rec["episode_id"] in m for m in by_run[1:])]
    shared_set = set(shared)
    missing = [sum(1 for e in m if e not in shared_set) for m in by_run]
    recs = [[m[e] for e in shared] for m in by_run]
    per_ep = [[recs[r][k] for r in range(len(runs))] for k in range(len(shared))]
    dis = np.array([[_spread(p, "success"), _spread(p, "spl"), _spread(p, "distance_to_goal")] for p in per_ep]).reshape(-1, 3)
    if len(runs) > 1 and len(shared):
        # np.lexsort sorts by the last key first; negate for descending, index keeps ties stable.
        order = np.lexsort((np.arange(len(shared)), -dis[:, 2], -dis[:, 1], -dis[:, 0]))
        shared = [shared[i] for i in order]
        recs = [[run_recs[i] for i in order] for run_recs in recs]
        dis = dis[order]
    return Alignment(shared, recs, missing, dis)
