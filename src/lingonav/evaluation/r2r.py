"""R2R evaluation: the official Room-to-Room metrics plus nDTW, SDTW and CLS.

Reproduces what Matterport3DSimulator's ``tasks/R2R/eval.py`` reports for a results file
(navigation error, oracle success, success = NE < 3 m, SPL with the shortest start-goal
distance, trajectory length, steps) and adds the path-fidelity metrics of Ilharco et al.,
2019 (nDTW, SDTW) and Jain et al., 2019 (CLS), with 95% bootstrap confidence intervals.

The work is vectorised over all trajectories: each scan's all-pairs distance matrix
(``NavGraph.distances``, computed once by SciPy) is flattened into one bank, every step of
every trajectory becomes an index into it, and the per-episode reductions are
``numpy.ufunc.reduceat`` calls; DTW and coverage run in one compiled pass
(:func:`lingonav.evaluation.metrics.dtw_and_coverage_blocks`).

Trajectories are checked the way ``eval.py`` checks them, but reported instead of crashing
the run: a trajectory that does not start at the episode's start, visits a viewpoint that is
not in the scan, or jumps between viewpoints that are not adjacent is rejected with its
``instr_id``; expected ``instr_id``\\ s without a trajectory are listed as missing, and
results for unknown ``instr_id``\\ s as unknown. A results file may list its trajectories in
any order, scans interleaved: they are scored in the episode file's order, so every number
(intervals included) is the same for any order. An ``instr_id`` given twice is an error
(:class:`~lingonav.errors.FormatError` naming the file and the id). Step pairs are only
formed within one trajectory, never across the boundary between two.

Command line: ``lingonav eval r2r --episodes R2R_val_unseen.json --connectivity DIR
--results results.json [--out metrics.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lingonav.datasets.formats.mp3d import load_connectivity_dir
from lingonav.datasets.formats.r2r import R2REpisode, R2RResult, load_r2r_episodes, load_r2r_results
from lingonav.errors import FormatError, OptionError
from lingonav.evaluation import metrics as M
from lingonav.world.navgraph import NavGraph

#: Reported metrics in table order: key -> (label, description).
METRICS: dict[str, tuple[str, str]] = {
    "TL": ("TL", "trajectory length"),
    "steps": ("steps", "trajectory steps (len(trajectory) - 1, turns included)"),
    "NE": ("NE", "navigation error: distance from the stop to the goal"),
    "OE": ("OE", "oracle error: closest the trajectory came to the goal"),
    "OSR": ("OSR", "oracle success rate"),
    "SR": ("SR", "success rate"),
    "SPL": ("SPL", "success weighted by path length"),
    "nDTW": ("nDTW", "normalized dynamic time warping"),
    "SDTW": ("SDTW", "success weighted by nDTW"),
    "CLS": ("CLS", "coverage weighted by length score"),
}


@dataclass(frozen=True)
class R2REvalConfig:
    """Conventions of the evaluation; the defaults are the official ones.

    Attributes:
        threshold: success distance ``d_th`` for SR, OSR, SDTW and the DTW/CLS normalisation (3 m).
        success_inclusive: SR/OSR count ``NE <= threshold`` instead of ``eval.py``'s ``NE < threshold``.
        sdtw_inclusive: SDTW success is ``d <= threshold`` as in Ilharco et al.'s ``dtw.py``
            (default); ``False`` uses the strict ``<`` of SR.
        spl_length: ``"shortest"`` (``eval.py``: shortest start-goal distance) or
            ``"reference"`` (length of the episode's reference path).
        collapse_repeats: drop consecutive repeated viewpoints (turns in place) before DTW;
            default scores the submitted viewpoint sequence as given. CLS and TL do not
            depend on it.
        units: ``"metres"`` (official) or ``"hops"`` (every distance, length and the
            threshold counted in edges).
        n_boot: bootstrap resamples for the confidence intervals.
        seed: seed of the bootstrap.
        confidence: level of the intervals.
    """

    threshold: float = M.R2R_SUCCESS_DISTANCE
    success_inclusive: bool = False
    sdtw_inclusive: bool = True
    spl_length: Literal["shortest", "reference"] = "shortest"
    collapse_repeats: bool = False
    units: Literal["metres", "hops"] = "metres"
    n_boot: int = 1000
    seed: int = 0
    confidence: float = 0.95

    def __post_init__(self) -> None:
        if not (self.threshold > 0 and math.isfinite(self.threshold)):
            raise OptionError("threshold", f"must be a positive number, not {self.threshold!r}")
        if self.spl_length not in ("shortest", "reference"):
            raise OptionError("spl_length", f"must be 'shortest' or 'reference', not {self.spl_length!r}")
        if self.units not in ("metres", "hops"):
            raise OptionError("units", f"must be 'metres' or 'hops', not {self.units!r}")
        if self.n_boot < 1:
            raise OptionError("n_boot", "must be at least 1")
        if not 0 < self.confidence < 1:
            raise OptionError("confidence", "must be between 0 and 1")


@dataclass
class ScoredTrajectories:
    """What an official-style evaluation found (the shared part of R2R's and REVERIE's results).

    Attributes:
        instr_ids: the scored trajectories, in episode-file order (not results-file order).
        per_episode: metric key -> array aligned with ``instr_ids``.
        summary: metric key -> mean with its interval (empty when nothing was scored).
        rejected: ``(instr_id, reason)`` of trajectories that could not be scored.
        missing: expected ``instr_id``\\ s without a trajectory (sorted).
        unknown: results whose ``instr_id`` is not in the episodes.
    """

    instr_ids: list[str]
    per_episode: dict[str, np.ndarray]
    summary: dict[str, M.MetricSummary]
    rejected: list[tuple[str, str]] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unknown: list[str] = field(default_factory=list)

    def means(self) -> dict[str, float]:
        """Plain mean of every metric over the scored trajectories (what the official scripts report); ``{}`` if none."""
        if not self.instr_ids:
            return {}
        return {k: float(v.mean()) for k, v in self.per_episode.items()}

    @property
    def complete(self) -> bool:
        """True when every expected trajectory was present and valid."""
        return not self.rejected and not self.missing

    def to_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def write(self, path: str | PathLike[str]) -> None:
        """Write :meth:`to_dict` as JSON (overall summary and every episode), with the Python/NumPy versions."""
        meta = {"python": platform.python_version(), "numpy": np.__version__}
        data = {**self.to_dict(), "environment": meta}
        Path(path).write_text(json.dumps(data, indent=1, allow_nan=False) + "\n", encoding="utf-8")

    def summary_table(self, title: str, metrics: Mapping[str, tuple[str, str]], confidence: float) -> Any:
        """A Rich table: one row per metric of ``metrics`` (key -> (label, what)), mean and interval."""
        from rich.table import Table

        table = Table(title=title)
        table.add_column("metric")
        table.add_column("mean", justify="right")
        table.add_column(f"{confidence:.0%} CI", justify="right")
        table.add_column("what")
        for key, (label, what) in metrics.items():
            s = self.summary.get(key)
            if s is None:
                table.add_row(label, "-", "-", what)
            else:
                table.add_row(label, f"{s.mean:.4f}", f"[{s.lo:.4f}, {s.hi:.4f}]", what)
        return table

    def print_problems(self, con: Any) -> None:
        """Print the rejected, missing and unknown trajectories (nothing when there are none)."""
        if self.rejected:
            con.print(f"[bold red]{len(self.rejected)} trajectories rejected:[/]")
            for iid, reason in self.rejected:
                con.print(f"  {iid}: {reason}", markup=False, highlight=False)
        if self.missing:
            con.print(f"[bold red]{len(self.missing)} instr_ids missing from the results:[/] " + ", ".join(self.missing), highlight=False)
        if self.unknown:
            con.print(f"[yellow]{len(self.unknown)} results for instr_ids not in the episodes (ignored):[/] " + ", ".join(self.unknown), highlight=False)

    def _json(self, fmt: str, config: dict[str, Any], **extra: Any) -> dict[str, Any]:
        """JSON-ready form; non-finite numbers (an unreachable goal) become ``null``."""

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        def entry(x: Any) -> Any:  # a summary's numbers, and its interval method (a string) as it is
            return x if isinstance(x, str) else num(x)

        keys = list(self.per_episode)
        return {
            "format": fmt,
            "version": 1,
            "config": config,
            "num_scored": len(self.instr_ids),
            "summary": {k: {n: entry(v) for n, v in s.to_dict().items()} for k, s in self.summary.items()},
            "rejected": [{"instr_id": i, "reason": r} for i, r in self.rejected],
            "missing": list(self.missing),
            "unknown": list(self.unknown),
            **extra,
            "episodes": {
                iid: {k: num(float(self.per_episode[k][e])) for k in keys} for e, iid in enumerate(self.instr_ids)
            },
        }


@dataclass
class R2REvaluation(ScoredTrajectories):
    """What :func:`evaluate_r2r` found (see :class:`ScoredTrajectories`); ``config``: the conventions used."""

    config: R2REvalConfig = field(default_factory=R2REvalConfig)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; non-finite numbers (an unreachable goal) become ``null``."""
        return self._json("lingonav.r2r_eval", asdict(self.config))


class _DistanceBank:
    """The scans' distance and adjacency matrices flattened side by side.

    Node ``i`` of scan ``s`` at row ``base[s] + i * n[s]``; ``row + j`` then addresses
    ``D_s[i, j]`` so one fancy-indexing call serves steps of every scan at once.
    """

    def __init__(self, graphs: Sequence[NavGraph], units: str) -> None:
        sizes = np.array([len(g) for g in graphs], dtype=np.int64)
        self.n = sizes
        self.base = np.zeros(len(graphs), dtype=np.int64)
        np.cumsum(sizes[:-1] ** 2, out=self.base[1:])
        mats = [g.hop_distances if units == "hops" else g.distances for g in graphs]
        self.dist = np.concatenate([m.ravel() for m in mats]) if mats else np.zeros(0)
        self.adjacent = (
            np.concatenate([(g.adjacency.toarray() > 0).ravel() for g in graphs]) if graphs else np.zeros(0, dtype=bool)
        )


def _segment_starts(lengths: np.ndarray) -> np.ndarray:
    starts = np.zeros(len(lengths), dtype=np.int64)
    np.cumsum(lengths[:-1], out=starts[1:])
    return starts


def inner_steps(lengths: np.ndarray) -> np.ndarray:
    """Indices ``t`` of the concatenated steps that have a predecessor in the same trajectory.

    Step ``t`` and ``t - 1`` then belong to one trajectory (one scan), so ``row[t - 1] +
    node[t]`` is a valid index into the distance bank. Pairs across the boundary between
    two trajectories are never formed: their scans may differ, and an index built from one
    scan's row and another scan's node can lie outside the bank.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    total = int(lengths.sum())
    first = np.zeros(total, dtype=bool)
    first[_segment_starts(lengths)[lengths > 0]] = True
    first[:1] = True
    return np.flatnonzero(~first)


def step_values(values: np.ndarray, row: np.ndarray, node: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``values[row[t - 1] + node[t]]`` within each trajectory, ``0`` at every trajectory's first step."""
    out = np.zeros(len(node), dtype=values.dtype)
    t = inner_steps(lengths)
    out[t] = values[row[t - 1] + node[t]]
    return out


@dataclass
class GraphTrajectories:
    """Submitted trajectories matched to their episodes, as node indices into a :class:`_DistanceBank`.

    What :func:`gather_trajectories` returns; shared by the R2R and REVERIE evaluations.

    Attributes:
        scans: the episodes' scans, sorted (bank order).
        bank: their distance and adjacency matrices.
        ep_scan: bank index of every episode's scan.
        ref_nodes: every episode's reference path as node indices.
        results: the valid trajectories in canonical order (episode-file order, then
            instruction order), whatever the order of the results.
        ep_idx: episode index of each of ``results``.
        node: their steps' node indices, concatenated.
        lengths: number of steps of each.
        rejected: ``(instr_id, reason)`` of trajectories that could not be scored, in canonical order.
        missing: expected ``instr_id``\\ s without a trajectory (sorted).
        unknown: results whose ``instr_id`` no episode has (sorted).
    """

    scans: list[str]
    bank: _DistanceBank
    ep_scan: np.ndarray
    ref_nodes: list[list[int]]
    results: list[Any]
    ep_idx: np.ndarray
    node: np.ndarray
    lengths: np.ndarray
    rejected: list[tuple[str, str]]
    missing: list[str]
    unknown: list[str]

    @property
    def rows(self) -> np.ndarray:
        """Bank row of every step (``base[scan] + node * n[scan]``)."""
        s = np.repeat(self.ep_scan[self.ep_idx], self.lengths)
        return self.bank.base[s] + self.node * self.bank.n[s]


def gather_trajectories(
    episodes: Sequence[Any],
    results: Sequence[Any],
    graphs: Mapping[str, NavGraph],
    units: str = "metres",
    *,
    episodes_source: str = "<episodes>",
    results_source: str = "<results>",
) -> GraphTrajectories:
    """Match results to episodes and check them the way ``eval.py`` does, reporting instead of crashing.

    ``episodes`` need ``scan``, ``path`` and ``instr_ids`` (R2R and REVERIE episodes);
    ``results`` need ``instr_id`` and ``trajectory`` (``[(viewpoint, heading, elevation), ...]``).
    Results may come in any order, scans interleaved; the valid ones are returned in the
    canonical order of the episodes, so nothing downstream depends on the file's order.
    A trajectory that does not start at the episode's start, visits a viewpoint that is not
    in the scan, or jumps between viewpoints that are not adjacent is rejected with its
    ``instr_id``.

    Raises:
        FormatError: an episode names a scan without a graph or a viewpoint not in its scan;
            two results share an ``instr_id`` (which one to score would be arbitrary); two
            episodes share an ``instr_id``.
    """
    scans = sorted({e.scan for e in episodes})
    for s in scans:
        if s not in graphs:
            rec = next(getattr(e, "path_id", None) for e in episodes if e.scan == s)
            raise FormatError(f"scan {s!r} has no connectivity graph", path=episodes_source, record=rec, field="scan",
                              hint=f"add {s}_connectivity.json to the connectivity directory")
    scan_no = {s: k for k, s in enumerate(scans)}
    index = [{vp: i for i, vp in enumerate(graphs[s].node_ids)} for s in scans]
    bank = _DistanceBank([graphs[s] for s in scans], units)

    # Reference paths as node indices, validated once per episode; the canonical rank of every instr_id.
    expected: dict[str, tuple[int, int]] = {}
    ep_scan_list = [scan_no[ep.scan] for ep in episodes]
    ep_scan = np.asarray(ep_scan_list, dtype=np.int64)
    ref_nodes: list[list[int]] = []
    for k, ep in enumerate(episodes):
        s = ep_scan_list[k]
        rec = getattr(ep, "path_id", k)
        try:
            ref_nodes.append([index[s][vp] for vp in ep.path])
        except KeyError as err:
            raise FormatError(f"viewpoint {err.args[0]!r} is not in scan {ep.scan!r}", path=episodes_source,
                              record=rec, field="path") from None
        for iid in ep.instr_ids:
            if iid in expected:
                raise FormatError(f"instr_id {iid!r} belongs to two episodes", path=episodes_source, record=rec, field="id")
            expected[iid] = (k, len(expected))

    # Submitted trajectories -> node indices; per-trajectory problems are rejections.
    rejected: list[tuple[int, str, str]] = []
    unknown: list[str] = []
    seen: dict[str, int] = {}
    kept: list[tuple[int, Any, list[int]]] = []
    for pos, r in enumerate(results):
        if r.instr_id in seen:
            raise FormatError(f"duplicate instr_id {r.instr_id!r} (first at record {seen[r.instr_id]})",
                              path=results_source, record=pos, field="instr_id",
                              hint="submit one trajectory per instruction")
        seen[r.instr_id] = pos
        hit = expected.get(r.instr_id)
        if hit is None:
            unknown.append(r.instr_id)
            continue
        k, rank = hit
        lookup = index[ep_scan_list[k]]
        try:
            traj = [lookup[step[0]] for step in r.trajectory]
        except KeyError as err:
            rejected.append((rank, r.instr_id, f"viewpoint {err.args[0]!r} is not in scan {episodes[k].scan!r}"))
            continue
        if traj[0] != ref_nodes[k][0]:
            start_vp = episodes[k].path[0]
            rejected.append((rank, r.instr_id, f"starts at {r.trajectory[0][0]!r}, not at the episode's start {start_vp!r}"))
            continue
        kept.append((rank, r, traj))
    missing = sorted(set(expected) - set(seen))
    kept.sort(key=lambda x: x[0])
    ranks = np.fromiter((x[0] for x in kept), dtype=np.int64, count=len(kept))
    kept_results = [x[1] for x in kept]
    ep_idx = np.fromiter((expected[r.instr_id][0] for r in kept_results), dtype=np.int64, count=len(kept))
    T = np.fromiter((len(x[2]) for x in kept), dtype=np.int64, count=len(kept))
    node = np.fromiter((v for x in kept for v in x[2]), dtype=np.int64, count=int(T.sum()))

    if len(T):
        # Jumps: consecutive distinct viewpoints of one trajectory that are not joined by an edge.
        s_of_step = np.repeat(ep_scan[ep_idx], T)
        row = bank.base[s_of_step] + node * bank.n[s_of_step]
        t = inner_steps(T)
        bad_step = np.zeros(len(node), dtype=bool)
        bad_step[t] = (node[t] != node[t - 1]) & ~bank.adjacent[row[t - 1] + node[t]]
        starts = _segment_starts(T)
        bad_ep = np.logical_or.reduceat(bad_step, starts)
        for e in np.flatnonzero(bad_ep):
            step = int(np.flatnonzero(bad_step[starts[e] : starts[e] + T[e]])[0])
            vps = kept_results[e].viewpoints
            rejected.append((int(ranks[e]), kept_results[e].instr_id,
                             f"step {step} jumps from {vps[step - 1]!r} to {vps[step]!r}, which are not adjacent"))
        if bad_ep.any():
            keep_step = np.repeat(~bad_ep, T)
            kept_results = [r for r, b in zip(kept_results, bad_ep) if not b]
            ep_idx, node, T = ep_idx[~bad_ep], node[keep_step], T[~bad_ep]
    rejected.sort(key=lambda x: x[0])
    return GraphTrajectories(scans, bank, ep_scan, ref_nodes, kept_results, ep_idx, node, T,
                             [(i, why) for _, i, why in rejected], missing, sorted(unknown))


def evaluate_r2r(
    episodes: Sequence[R2REpisode],
    results: Sequence[R2RResult],
    graphs: Mapping[str, NavGraph],
    config: R2REvalConfig | None = None,
    *,
    episodes_source: str = "<episodes>",
    results_source: str = "<results>",
    intervals: bool = True,
) -> R2REvaluation:
    """Score R2R results against episodes on their scans' navigation graphs.

    The results may be in any order (scans interleaved): the evaluation, its intervals
    and its JSON form do not depend on it (trajectories are scored in episode-file order).

    Args:
        episodes: the R2R episodes (reference paths); their ``instr_ids`` are the expected results.
        results: submitted trajectories.
        graphs: scan id -> :class:`NavGraph` for every scan the episodes use.
        config: conventions (:class:`R2REvalConfig`; official by default).
        episodes_source: the episode file's name for error messages.
        results_source: the results file's name for error messages.
        intervals: compute the bootstrap summary; ``False`` leaves ``summary`` empty (the
            per-episode values and :meth:`R2REvaluation.means` are still there).

    Raises:
        FormatError: an episode names a scan without a graph or a viewpoint not in its scan;
            an ``instr_id`` appears twice in the results.
    """
    cfg = config or R2REvalConfig()
    g = gather_trajectories(episodes, results, graphs, cfg.units, episodes_source=episodes_source,
                            results_source=results_source)
    per_episode = _score(g.bank, g.ep_scan, g.ref_nodes, g.ep_idx, g.node, g.lengths, cfg)
    summary = {}
    if intervals and len(g.lengths):
        summary = M.summarize_many(per_episode, n_boot=cfg.n_boot, seed=cfg.seed, confidence=cfg.confidence)
    return R2REvaluation([r.instr_id for r in g.results], per_episode, summary, g.rejected, g.missing, g.unknown, cfg)


def _score(
    bank: _DistanceBank,
    ep_scan: np.ndarray,
    ref_nodes: list[list[int]],
    ep_idx: np.ndarray,
    node: np.ndarray,
    T: np.ndarray,
    cfg: R2REvalConfig,
) -> dict[str, np.ndarray]:
    """Every metric of every valid trajectory, vectorised over the concatenated steps."""
    if len(T) == 0:
        return {k: np.zeros(0) for k in METRICS}
    scan = ep_scan[ep_idx]
    n_nodes, base = bank.n[scan], bank.base[scan]
    # Reference paths of the scored trajectories: a ragged gather from all episodes' paths.
    all_len = np.fromiter((len(r) for r in ref_nodes), dtype=np.int64, count=len(ref_nodes))
    all_ref = np.fromiter((v for r in ref_nodes for v in r), dtype=np.int64, count=int(all_len.sum()))
    ref_len = all_len[ep_idx]
    ref_starts = _segment_starts(ref_len)
    src = np.arange(int(ref_len.sum())) + np.repeat(_segment_starts(all_len)[ep_idx] - ref_starts, ref_len)
    ref = all_ref[src]
    start, goal = ref[ref_starts], ref[ref_starts + ref_len - 1]

    starts = _segment_starts(T)
    row = np.repeat(base, T) + node * np.repeat(n_nodes, T)
    goal_d = bank.dist[row + np.repeat(goal, T)]
    steps = step_values(bank.dist, row, node, T)  # 0 at each first step: nothing walked yet

    ne = M.navigation_error(goal_d, T)
    tl = M.trajectory_length(steps, T)
    sr = M.success(ne, cfg.threshold, inclusive=cfg.success_inclusive)
    osr = M.oracle_success(goal_d, cfg.threshold, inclusive=cfg.success_inclusive, lengths=T)

    ref_row = np.repeat(base, ref_len) + ref * np.repeat(n_nodes, ref_len)
    ref_steps = step_values(bank.dist, ref_row, ref, ref_len)
    ref_pl = M.trajectory_length(ref_steps, ref_len)
    shortest = bank.dist[base + start * n_nodes + goal] if cfg.spl_length == "shortest" else ref_pl
    spl = M.spl(sr, shortest, tl)

    # DTW/CLS cost blocks C_e[i, j] = D[q_i, r_j], gathered in one call.
    if cfg.collapse_repeats:
        keep = np.ones(len(node), dtype=bool)
        keep[1:] = node[1:] != node[:-1]
        keep[starts] = True
        q_row, q_len = row[keep], np.add.reduceat(keep.astype(np.int64), starts)
    else:
        q_row, q_len = row, T
    q_starts = _segment_starts(q_len)
    sizes = q_len * ref_len
    cell_ep = np.repeat(np.arange(len(T)), sizes)
    local = np.arange(int(sizes.sum())) - np.repeat(_segment_starts(sizes), sizes)
    cols = ref_len[cell_ep]
    cost = bank.dist[q_row[q_starts[cell_ep] + local // cols] + ref[ref_starts[cell_ep] + local % cols]]
    dtw, coverage = M.dtw_and_coverage_blocks(cost, q_len, ref_len, cfg.threshold)
    nd = M.ndtw(dtw, ref_len, cfg.threshold)
    return {
        "TL": tl,
        "steps": (T - 1).astype(np.float64),
        "NE": ne,
        "OE": M.oracle_error(goal_d, T),
        "OSR": osr,
        "SR": sr,
        "SPL": spl,
        "nDTW": nd,
        "SDTW": M.sdtw(nd, ne, cfg.threshold, inclusive=cfg.sdtw_inclusive),
        "CLS": M.cls(coverage, tl, ref_pl),
    }


def evaluate_r2r_files(
    episodes_path: str | PathLike[str],
    connectivity_dir: str | PathLike[str],
    results_path: str | PathLike[str],
    config: R2REvalConfig | None = None,
) -> R2REvaluation:
    """Read an R2R episode file, the connectivity graphs of its scans and a results file, and score them."""
    episodes = load_r2r_episodes(episodes_path)
    results = load_r2r_results(results_path)
    scans = sorted({e.scan for e in episodes})
    graphs = load_connectivity_dir(connectivity_dir, scans=scans) if scans else {}
    return evaluate_r2r(episodes, results, graphs, config, episodes_source=str(episodes_path),
                        results_source=str(results_path))


# --- reporting and command line ---------------------------------------------------------------
def print_report(evaluation: R2REvaluation, console: Any = None) -> None:
    """Print the summary table, then rejected, missing and unknown ``instr_id``\\ s, with Rich."""
    from lingonav.ui import console as make_console

    con = console or make_console()
    cfg = evaluation.config
    unit = "m" if cfg.units == "metres" else "hops"
    op = "<=" if cfg.success_inclusive else "<"
    title = f"R2R evaluation: {len(evaluation.instr_ids)} trajectories (success: NE {op} {cfg.threshold:g} {unit})"
    con.print(evaluation.summary_table(title, METRICS, cfg.confidence))
    evaluation.print_problems(con)


def write_report(evaluation: R2REvaluation, path: str | PathLike[str]) -> None:
    """Write :meth:`R2REvaluation.to_dict` as JSON (overall summary and every episode)."""
    evaluation.write(path)


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Register ``lingonav eval r2r``."""
    p = subparsers.add_parser(
        "r2r",
        help="score an R2R results file (NE, OSR, SR, SPL, TL, nDTW, SDTW, CLS)",
        description="Score an R2R results file against R2R episodes on the Matterport3D navigation graphs, "
        "as Matterport3DSimulator's tasks/R2R/eval.py does, plus nDTW, SDTW and CLS with bootstrap intervals. "
        "Exit status 1 when trajectories are rejected or missing.",
    )
    p.add_argument("--episodes", required=True, help="R2R episode file (R2R_<split>.json, optionally .gz)")
    p.add_argument("--connectivity", required=True, help="directory of <scan>_connectivity.json files")
    p.add_argument("--results", required=True, help="results file: [{instr_id, trajectory: [[viewpoint, heading, elevation], ...]}]")
    p.add_argument("--out", help="write overall and per-episode metrics to this JSON file")
    p.add_argument("--threshold", type=float, default=M.R2R_SUCCESS_DISTANCE, help="success distance (default 3.0)")
    p.add_argument("--success-inclusive", action="store_true", help="SR/OSR: NE <= threshold instead of the official NE < threshold")
    p.add_argument("--sdtw-strict", action="store_true", help="SDTW: success NE < threshold instead of dtw.py's <=")
    p.add_argument("--spl-length", choices=["shortest", "reference"], default="shortest",
                   help="SPL's l: shortest start-goal distance (official) or the reference path length")
    p.add_argument("--collapse-repeats", action="store_true", help="drop repeated consecutive viewpoints before DTW")
    p.add_argument("--units", choices=["metres", "hops"], default="metres", help="distances in metres (official) or edges")
    p.add_argument("--n-boot", type=int, default=1000, help="bootstrap resamples (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    """Run ``lingonav eval r2r`` from parsed arguments; returns the exit status."""
    cfg = R2REvalConfig(
        threshold=args.threshold,
        success_inclusive=args.success_inclusive,
        sdtw_inclusive=not args.sdtw_strict,
        spl_length=args.spl_length,
        collapse_repeats=args.collapse_repeats,
        units=args.units,
        n_boot=args.n_boot,
        seed=args.seed,
    )
    evaluation = evaluate_r2r_files(args.episodes, args.connectivity, args.results, cfg)
    print_report(evaluation)
    if args.out:
        write_report(evaluation, args.out)
    return 0 if evaluation.complete else 1
