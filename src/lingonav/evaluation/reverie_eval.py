"""REVERIE evaluation: the official navigation and remote-grounding metrics of a results file.

Reproduces what REVERIE's ``eval_release.py`` (Qi et al., CVPR 2020) and the REVERIE
evaluation of the DUET codebase (``map_nav_src/reverie/env.py``) report for a results file
``[{"instr_id": "<path_id>_<objId>_<k>", "trajectory": [[viewpoint, heading, elevation], ...],
"predObjId": <int>}, ...]``:

* **SR** (success): the target ``objId`` is among the objects with a non-empty
  ``visible_pos`` in the box file of the trajectory's final viewpoint
  (``BBoxes/<scan>_<viewpoint>.json``); an object listed with ``visible_pos: []`` does not count;
* **OSR** (oracle success): the same test passes at some viewpoint of the trajectory;
* **SPL** = ``SR * l / max(TL, l)`` with ``l`` the shortest distance from the start to the
  ground-truth path's last viewpoint (``eval_release.py``; ``spl_length="reference"`` uses
  the ground-truth path's length, as DUET does; both are equal on REVERIE's shortest paths);
* **RGS** (remote grounding success): ``predObjId == objId`` (the predicted id alone, as both
  scripts score it) and **RGSPL** = ``RGS * l / max(TL, l)``;
* **TL**: the summed shortest distances between consecutive trajectory viewpoints;
  **steps**: ``len(trajectory) - 1`` (``eval_release.py`` with ``usePano``);
* **NE** (navigation error): the shortest distance from the final viewpoint to the
  ground-truth path's last viewpoint.

``l = TL = 0`` (the start sees the target and the agent stays) gives SPL = SR (DUET floors
the denominator at 0.01 m and gives 0; ``eval_release.py`` divides by zero).

Every metric comes per instruction and as a mean with a 95% interval
(:func:`lingonav.evaluation.metrics.summarize_many`). Trajectories are matched and checked as
``lingonav eval r2r`` does (:func:`lingonav.evaluation.r2r.gather_trajectories`): any order,
scans interleaved; a bad trajectory is rejected with its ``instr_id``, a missing one listed,
a duplicated ``instr_id`` an error. Short ``"<path_id>_<k>"`` ids are read where the path has
one target object (:func:`lingonav.datasets.formats.reverie.resolve_reverie_instr_ids`).

Command line: ``lingonav eval reverie --episodes REVERIE_val_unseen.json --bboxes BBoxes/
--connectivity DIR --results results.json [--out metrics.json]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from os import PathLike
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from lingonav.errors import FormatError, OptionError
from lingonav.evaluation import metrics as M
from lingonav.evaluation.r2r import (
    ScoredTrajectories,
    _segment_starts,
    gather_trajectories,
    step_values,
)

if TYPE_CHECKING:  # the REVERIE readers and NavGraph load the task layer, numba and SciPy: imported where used,
    # so that registering ``lingonav eval reverie`` costs ``lingonav eval r2r`` nothing
    from lingonav.datasets.formats.reverie import (
        ReverieEpisode,
        ReverieObjects,
        ReverieResult,
    )
    from lingonav.world.navgraph import NavGraph

#: Reported metrics in table order: key -> (label, description).
METRICS: dict[str, tuple[str, str]] = {
    "TL": ("TL", "trajectory length (m)"),
    "steps": ("steps", "trajectory steps (len(trajectory) - 1)"),
    "NE": ("NE", "navigation error: distance from the stop to the ground-truth path's end (m)"),
    "OSR": ("OSR", "oracle success: some visited viewpoint sees the target"),
    "SR": ("SR", "success: the final viewpoint sees the target (non-empty visible_pos)"),
    "SPL": ("SPL", "success weighted by path length"),
    "RGS": ("RGS", "remote grounding success: predObjId is the target"),
    "RGSPL": ("RGSPL", "RGS weighted by path length"),
}

#: The fixed conventions, written into the output's ``config`` beside the options.
CONVENTIONS: dict[str, str] = {
    "success": "objId listed with a non-empty visible_pos in BBoxes/<scan>_<final viewpoint>.json (eval_release.py)",
    "oracle_success": "the success test passes at any viewpoint of the trajectory",
    "rgs": "predObjId == objId, whatever the navigation outcome (eval_release.py, DUET reverie/env.py)",
    "spl": "S * l / max(TL, l); l = TL = 0 gives S",
    "steps": "len(trajectory) - 1, turns in place included (eval_release.py, usePano)",
    "navigation_error": "shortest distance from the final viewpoint to the ground-truth path's last viewpoint",
    "instr_id": "<path_id>_<objId>_<k>; <path_id>_<k> accepted where the path has one target",
}


@dataclass(frozen=True)
class ReverieEvalConfig:
    """Options of the evaluation; the defaults are the official ones.

    Attributes:
        spl_length: SPL's and RGSPL's ``l``: ``"shortest"`` (``eval_release.py``: shortest
            start-goal distance) or ``"reference"`` (ground-truth path length, DUET).
        n_boot: bootstrap resamples for the intervals.
        seed: seed of the bootstrap.
        confidence: level of the intervals.
    """

    spl_length: Literal["shortest", "reference"] = "shortest"
    n_boot: int = 1000
    seed: int = 0
    confidence: float = 0.95

    def __post_init__(self) -> None:
        if self.spl_length not in ("shortest", "reference"):
            raise OptionError("spl_length", f"must be 'shortest' or 'reference', not {self.spl_length!r}")
        if self.n_boot < 1:
            raise OptionError("n_boot", "must be at least 1")
        if not 0 < self.confidence < 1:
            raise OptionError("confidence", "must be between 0 and 1")


@dataclass
class ReverieEvalResult(ScoredTrajectories):
    """What :func:`evaluate_reverie_results` found (see :class:`~lingonav.evaluation.r2r.ScoredTrajectories`).

    Attributes:
        unseen_targets: episode ids whose target no viewpoint of the graph sees (success is
            impossible; usually a box directory that does not match the episodes).
        config: the options used.
    """

    unseen_targets: list[str] = field(default_factory=list)
    config: ReverieEvalConfig = field(default_factory=ReverieEvalConfig)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; non-finite numbers (an unreachable goal) become ``null``."""
        return self._json(
            "lingonav.reverie_eval", {**asdict(self.config), **CONVENTIONS}, unseen_targets=list(self.unseen_targets)
        )


def evaluate_reverie_results(
    episodes: Sequence[ReverieEpisode],
    results: Sequence[ReverieResult],
    graphs: Mapping[str, NavGraph],
    objects: ReverieObjects,
    config: ReverieEvalConfig | None = None,
    *,
    episodes_source: str = "<episodes>",
    results_source: str = "<results>",
    intervals: bool = True,
) -> ReverieEvalResult:
    """Score REVERIE results on the scans' navigation graphs and box files (see the module doc for the formulas).

    Args:
        episodes: the REVERIE episodes; their ``instr_ids`` (``"<path_id>_<objId>_<k>"``) are the expected results.
        results: submitted trajectories with ``predObjId``; short ``"<path_id>_<k>"`` ids are
            resolved against ``episodes`` where unambiguous.
        graphs: scan id -> :class:`NavGraph` for every scan the episodes use.
        objects: the box files of those scans (:func:`lingonav.datasets.formats.reverie.load_bboxes`).
        config: options (:class:`ReverieEvalConfig`; official by default).
        episodes_source, results_source: file names for error messages.
        intervals: compute the summary; ``False`` leaves it empty.

    Raises:
        FormatError: an episode names a scan without a graph or a viewpoint not in its scan;
            an ``instr_id`` appears twice in the results, or is short and ambiguous.
    """
    from lingonav.datasets.formats.reverie import (
        grounding_success,
        resolve_reverie_instr_ids,
    )

    cfg = config or ReverieEvalConfig()
    results = resolve_reverie_instr_ids(results, episodes, source=results_source)
    g = gather_trajectories(episodes, results, graphs, "metres", episodes_source=episodes_source,
                            results_source=results_source)
    bank, T, node, ep_idx = g.bank, g.lengths, g.node, g.ep_idx

    # Goal sets: the graph nodes whose box file shows each episode's target, as codes episode * N + node.
    width = int(bank.n.max()) if len(bank.n) else 1
    seen_from = {s: objects.seen_from(s) for s in g.scans}
    codes: list[int] = []
    unseen: list[str] = []
    for k, ep in enumerate(episodes):
        idx = graphs[ep.scan]
        nodes = [idx.index(vp) for vp in seen_from[ep.scan].get(ep.obj_id, []) if vp in idx]
        if not nodes:
            unseen.append(ep.id)
        codes.extend(k * width + v for v in nodes)
    goal_codes = np.asarray(sorted(codes), dtype=np.int64)

    if len(T) == 0:
        per_episode = {key: np.zeros(0) for key in METRICS}
    else:
        scan = g.ep_scan[ep_idx]
        n_nodes, base = bank.n[scan], bank.base[scan]
        start = np.array([r[0] for r in g.ref_nodes], dtype=np.int64)[ep_idx]
        goal = np.array([r[-1] for r in g.ref_nodes], dtype=np.int64)[ep_idx]
        starts = _segment_starts(T)
        ends = starts + T - 1
        row = g.rows
        tl = M.trajectory_length(step_values(bank.dist, row, node, T), T)
        ne = bank.dist[row[ends] + goal]
        if cfg.spl_length == "shortest":
            shortest = bank.dist[base + start * n_nodes + goal]
        else:
            ref_len = np.array([len(r) for r in g.ref_nodes], dtype=np.int64)
            ref = np.fromiter((v for r in g.ref_nodes for v in r), dtype=np.int64, count=int(ref_len.sum()))
            ref_scan = np.repeat(g.ep_scan, ref_len)
            ref_row = bank.base[ref_scan] + ref * bank.n[ref_scan]
            shortest = np.asarray(M.trajectory_length(step_values(bank.dist, ref_row, ref, ref_len), ref_len))[ep_idx]
        at_goal = np.isin(np.repeat(ep_idx, T) * width + node, goal_codes)
        sr = at_goal[ends].astype(np.float64)
        osr = np.logical_or.reduceat(at_goal, starts).astype(np.float64)
        rgs = np.fromiter((grounding_success(results[p].pred_obj_id, episodes[k].obj_id) for p, k in zip(g.kept.tolist(), ep_idx)),
                          dtype=np.float64, count=len(T))
        per_episode = {
            "TL": np.asarray(tl, dtype=np.float64),
            "steps": (T - 1).astype(np.float64),
            "NE": ne.astype(np.float64),
            "OSR": osr,
            "SR": sr,
            "SPL": np.asarray(M.spl(sr, shortest, tl), dtype=np.float64),
            "RGS": rgs,
            "RGSPL": np.asarray(M.spl(rgs, shortest, tl), dtype=np.float64),
        }
    summary = {}
    if intervals and len(T):
        summary = M.summarize_many(per_episode, n_boot=cfg.n_boot, seed=cfg.seed, confidence=cfg.confidence)
    return ReverieEvalResult(list(g.instr_ids), per_episode, summary, g.rejected, g.missing, g.unknown,
                             unseen, cfg)


def evaluate_reverie_files(
    episodes_path: str | PathLike[str],
    bboxes_dir: str | PathLike[str],
    connectivity_dir: str | PathLike[str],
    results_path: str | PathLike[str],
    config: ReverieEvalConfig | None = None,
) -> ReverieEvalResult:
    """Read a REVERIE episode file, the box files and connectivity graphs of its scans and a results file; score them.

    Raises:
        FormatError: as :func:`evaluate_reverie_results`, and when the box directory has no
            file for a scan the episodes use (every episode of it would silently fail).
    """
    from lingonav.datasets.formats.mp3d import load_connectivity_dir
    from lingonav.datasets.formats.reverie import (
        load_bboxes,
        load_reverie_episodes,
        load_reverie_results,
    )

    episodes = load_reverie_episodes(episodes_path)
    results = load_reverie_results(results_path, episodes)
    scans = sorted({e.scan for e in episodes})
    graphs = load_connectivity_dir(connectivity_dir, scans=scans) if scans else {}
    objects = load_bboxes(bboxes_dir, scans=scans)
    for s in scans:
        if s not in objects.boxes:
            raise FormatError(f"no box file for scan {s!r}", path=bboxes_dir, field="bboxes",
                              hint=f"the REVERIE BBoxes directory holds {s}_<viewpoint>.json files")
    return evaluate_reverie_results(episodes, results, graphs, objects, config, episodes_source=str(episodes_path),
                                    results_source=str(results_path))


# --- reporting and command line ---------------------------------------------------------------
def print_report(evaluation: ReverieEvalResult, console: Any = None) -> None:
    """Print the summary table, then rejected, missing and unknown ``instr_id``\\ s, with Rich."""
    from lingonav.ui import console as make_console

    con = console or make_console()
    cfg = evaluation.config
    con.print(evaluation.summary_table(f"REVERIE evaluation: {len(evaluation.instr_ids)} trajectories", METRICS, cfg.confidence))
    if evaluation.unseen_targets:
        con.print(f"[yellow]{len(evaluation.unseen_targets)} episodes' targets are seen from no viewpoint "
                  "(success impossible):[/] " + ", ".join(evaluation.unseen_targets[:20]), highlight=False)
    evaluation.print_problems(con)


def write_report(evaluation: ReverieEvalResult, path: str | PathLike[str]) -> None:
    """Write :meth:`ReverieEvalResult.to_dict` as JSON (overall summary and every episode)."""
    evaluation.write(path)


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Register ``lingonav eval reverie`` (:func:`lingonav.evaluation.cli.add_reverie_cli`)."""
    from lingonav.evaluation.cli import add_reverie_cli

    add_reverie_cli(subparsers)


def run_cli(args: argparse.Namespace) -> int:
    """Run ``lingonav eval reverie`` from parsed arguments; returns the exit status."""
    cfg = ReverieEvalConfig(spl_length=args.spl_length, n_boot=args.n_boot, seed=args.seed)
    evaluation = evaluate_reverie_files(args.episodes, args.bboxes, args.connectivity, args.results, cfg)
    print_report(evaluation)
    if args.out:
        write_report(evaluation, args.out)
    return 0 if evaluation.complete else 1
