"""R2R evaluation: the official Room-to-Room metrics plus nDTW, SDTW and CLS.

Reproduces what Matterport3DSimulator's ``tasks/R2R/eval.py`` reports for a results file
(navigation error, oracle success, success = NE < 3 m, SPL with the shortest start-goal
distance, trajectory length, steps) and adds the path-fidelity metrics of Ilharco et al.,
2019 (nDTW, SDTW) and Jain et al., 2019 (CLS), with 95% bootstrap confidence intervals.

The work is vectorised over all trajectories: each scan's all-pairs distance matrix
(``NavGraph.distances``, or the same numbers computed in NumPy from a connectivity file's
arrays) is flattened into one bank, every step of every trajectory becomes an index into
it, and the per-episode reductions are ``numpy.ufunc.reduceat`` calls; DTW and coverage
run over all episodes at once (:func:`lingonav.evaluation.metrics.dtw_and_coverage_indexed`)
and the bootstrap streams its resamples in bounded blocks. ``lingonav eval r2r`` reads its
files as plain arrays and imports NumPy, not numba or SciPy, so the whole process starts
fast.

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
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from itertools import repeat
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from lingonav.datasets.formats.mp3d import Connectivity, load_connectivity_arrays_dir
from lingonav.datasets.formats.r2r import (
    R2REpisode,
    R2RResult,
    R2RResultColumns,
    load_r2r_episodes,
    load_r2r_result_columns,
)
from lingonav.errors import FormatError, OptionError
from lingonav.evaluation import metrics as M

if TYPE_CHECKING:  # this module imports no graph library: `lingonav eval r2r` starts in NumPy alone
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
        import platform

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


def _all_pairs_shortest(n: int, edges: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """All-pairs shortest-path lengths ``(n, n)`` of a small directed graph, in NumPy.

    A label-correcting (Bellman-Ford / SPFA) search from every source at once: each round
    relaxes the out-edges of the (source, node) pairs whose distance fell in the round
    before, ``d(s, v) <- min(d(s, v), d(s, u) + w(u, v))``, until none falls. It computes
    the least solution of those equations, and so does Dijkstra's algorithm: with
    non-negative weights and rounding that never decreases a sum, both give, for every
    pair, the smallest left-to-right floating-point sum over the paths, so the result is
    :attr:`NavGraph.distances <lingonav.world.navgraph.NavGraph.distances>` to the last bit
    (tests/test_r2r_eval.py checks every scan). About ``E * n`` relaxations in a few dozen
    rounds; meant for Matterport3D-sized scans (hundreds of nodes), not city graphs.
    """
    dist = np.full(n * n, np.inf)
    dist[:: n + 1] = 0.0
    if n == 0 or not len(edges):
        return dist.reshape(n, n)
    src, dst = edges[:, 0].astype(np.int64), edges[:, 1].astype(np.int64)
    order = np.lexsort((dst, src))
    src, dst, w = src[order], dst[order], np.asarray(weights, dtype=np.float64)[order]
    first_edge = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=first_edge[1:])
    fell = np.zeros(n * n, dtype=bool)
    active = np.arange(n, dtype=np.int64) * (n + 1)  # (s, s) as codes s * n + v
    while len(active):
        v = active % n
        lo, deg = first_edge[v], first_edge[v + 1] - first_edge[v]
        total = int(deg.sum())
        if total == 0:
            break
        e = np.arange(total) + np.repeat(lo - (np.cumsum(deg) - deg), deg)  # every out-edge of every pair
        key = np.repeat(active - v, deg) + dst[e]  # (s, w) codes
        cand = np.repeat(dist[active], deg) + w[e]
        better = cand < dist[key]
        key, cand = key[better], cand[better]
        if not len(key):
            break
        np.minimum.at(dist, key, cand)
        fell[key] = True
        active = np.flatnonzero(fell)
        fell[active] = False
    return dist.reshape(n, n)


def _scan_tables(graph: Any, units: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    """``(node_ids, distances, adjacent)`` of a :class:`NavGraph` or :class:`Connectivity` arrays.

    Distances are in metres or hops (``units``); ``adjacent[i, j]`` says an edge joins ``i``
    to ``j``. For :class:`Connectivity` the distances come from :func:`_all_pairs_shortest`
    (the same numbers as the graph's), so the evaluation of a file needs neither numba nor SciPy.
    """
    if isinstance(graph, Connectivity):
        n = len(graph)
        weights = np.ones(len(graph.edges)) if units == "hops" else graph.edge_lengths()
        adjacent = np.zeros((n, n), dtype=bool)
        if len(graph.edges):
            adjacent[graph.edges[:, 0], graph.edges[:, 1]] = True
        return list(graph.node_ids), _all_pairs_shortest(n, graph.edges, weights), adjacent
    dist = graph.hop_distances if units == "hops" else graph.distances
    return list(graph.node_ids), dist, graph.adjacency.toarray() > 0


class _DistanceBank:
    """The scans' distance and adjacency matrices flattened side by side.

    Node ``i`` of scan ``s`` at row ``base[s] + i * n[s]``; ``row + j`` then addresses
    ``D_s[i, j]`` so one fancy-indexing call serves steps of every scan at once.
    """

    def __init__(self, tables: Sequence[tuple[list[str], np.ndarray, np.ndarray]]) -> None:
        sizes = np.array([len(t[0]) for t in tables], dtype=np.int64)
        self.n = sizes
        self.base = np.zeros(len(tables), dtype=np.int64)
        np.cumsum(sizes[:-1] ** 2, out=self.base[1:])
        self.dist = np.concatenate([t[1].ravel() for t in tables]) if tables else np.zeros(0)
        self.adjacent = np.concatenate([t[2].ravel() for t in tables]) if tables else np.zeros(0, dtype=bool)


def _segment_starts(lengths: np.ndarray) -> np.ndarray:
    starts = np.zeros(len(lengths), dtype=np.int64)
    np.cumsum(lengths[:-1], out=starts[1:])
    return starts


def _ragged_take(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Indices of the segments ``[starts[k], starts[k] + lengths[k])``, one after another."""
    lengths = np.asarray(lengths, dtype=np.int64)
    return np.arange(int(lengths.sum()), dtype=np.int64) + np.repeat(np.asarray(starts, dtype=np.int64)
                                                                      - _segment_starts(lengths), lengths)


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
        kept: position in the given results of each valid trajectory, in canonical order
            (episode-file order, then instruction order), whatever the order of the results.
        instr_ids: their ``instr_id``\\ s.
        ep_idx: episode index of each of them.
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
    kept: np.ndarray
    instr_ids: list[str]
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


def _first_duplicate(ids: Sequence[str]) -> tuple[int, int]:
    """``(first, again)``: the positions of the first ``instr_id`` that appears a second time."""
    seen: dict[str, int] = {}
    for pos, iid in enumerate(ids):
        if iid in seen:
            return seen[iid], pos
        seen[iid] = pos
    raise AssertionError("no duplicate")


def _check_reference_paths(ref_nodes: list[list[int]], ep_scan: np.ndarray, bank: _DistanceBank, episodes: Sequence[Any],
                           tables: Sequence[tuple[list[str], np.ndarray, np.ndarray]], source: str) -> None:
    """A reference path must walk the graph's edges: a jump would give it a length, nDTW and
    coverage the graph cannot have (and SPL's reference-length variant a wrong denominator)."""
    lens = np.fromiter((len(r) for r in ref_nodes), dtype=np.int64, count=len(ref_nodes))
    if not len(lens) or int(lens.sum()) == 0:
        return
    flat = np.fromiter((v for r in ref_nodes for v in r), dtype=np.int64, count=int(lens.sum()))
    scan_of_step = np.repeat(ep_scan, lens)
    rows = bank.base[scan_of_step] + flat * bank.n[scan_of_step]
    t = inner_steps(lens)
    bad = t[(flat[t] != flat[t - 1]) & ~bank.adjacent[rows[t - 1] + flat[t]]]
    if len(bad):
        step = int(bad[0])
        k = int(np.searchsorted(np.cumsum(lens), step, side="right"))
        nodes = tables[int(ep_scan[k])][0]
        at = step - int(lens[:k].sum())
        ep = episodes[k]
        raise FormatError(f"reference path step {at} jumps from {nodes[flat[step - 1]]!r} to {nodes[flat[step]]!r}, "
                          f"which are not adjacent in scan {ep.scan!r} ({len(bad)} such jump(s) in the file)",
                          path=source, record=getattr(ep, "path_id", k), field="path",
                          hint="a reference path lists every viewpoint it passes, one graph edge at a time")


def gather_trajectories(
    episodes: Sequence[Any],
    results: R2RResultColumns | Sequence[Any],
    graphs: Mapping[str, Any],
    units: str = "metres",
    *,
    episodes_source: str = "<episodes>",
    results_source: str = "<results>",
) -> GraphTrajectories:
    """Match results to episodes and check them the way ``eval.py`` does, reporting instead of crashing.

    ``episodes`` need ``scan``, ``path`` and ``instr_ids`` (R2R and REVERIE episodes);
    ``results`` are :class:`R2RResultColumns` or objects with ``instr_id`` and
    ``trajectory`` (``[(viewpoint, heading, elevation), ...]``); ``graphs`` maps each scan
    to a :class:`NavGraph` or to :class:`Connectivity` arrays. Results may come in any
    order, scans interleaved; the valid ones are returned in the canonical order of the
    episodes, so nothing downstream depends on the file's order. A trajectory that does not
    start at the episode's start, visits a viewpoint that is not in the scan, or jumps
    between viewpoints that are not adjacent is rejected with its ``instr_id``. The steps
    are matched to graph nodes in whole-array operations (one dictionary look-up per distinct
    viewpoint, no object per step).

    Raises:
        FormatError: an episode names a scan without a graph or a viewpoint not in its scan, or its
            reference path jumps between viewpoints that are not adjacent;
            two results share an ``instr_id`` (which one to score would be arbitrary); two
            episodes share an ``instr_id``.
    """
    cols = results if isinstance(results, R2RResultColumns) else R2RResultColumns.from_results(results)
    scans = sorted({e.scan for e in episodes})
    for s in scans:
        if s not in graphs:
            rec = next(getattr(e, "path_id", None) for e in episodes if e.scan == s)
            raise FormatError(f"scan {s!r} has no connectivity graph", path=episodes_source, record=rec, field="scan",
                              hint=f"add {s}_connectivity.json to the connectivity directory")
    scan_no = {s: k for k, s in enumerate(scans)}
    tables = [_scan_tables(graphs[s], units) for s in scans]
    index = [{vp: i for i, vp in enumerate(t[0])} for t in tables]
    bank = _DistanceBank(tables)

    # Reference paths as node indices, validated once per episode; the canonical rank of every
    # instr_id (its position in episode-file, then instruction order) and the episode of each rank.
    expected: dict[str, int] = {}
    episode_of_rank: list[int] = []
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
            expected[iid] = len(expected)
            episode_of_rank.append(k)
    _check_reference_paths(ref_nodes, ep_scan, bank, episodes, tables, episodes_source)

    ids = cols.instr_ids
    empty = np.flatnonzero(cols.lengths == 0)
    if len(empty):
        raise FormatError("expected a non-empty list of [viewpoint, heading, elevation] steps", path=results_source,
                          record=int(empty[0]), field="trajectory")
    if len(set(ids)) != len(ids):
        first, again = _first_duplicate(ids)
        raise FormatError(f"duplicate instr_id {ids[again]!r} (first at record {first})", path=results_source,
                          record=again, field="instr_id", hint="submit one trajectory per instruction")
    hit = np.fromiter(map(expected.get, ids, repeat(-1)), dtype=np.int64, count=len(ids))  # rank, -1: unknown
    unknown = sorted(ids[p] for p in np.flatnonzero(hit < 0).tolist())
    missing = sorted(set(expected).difference(ids))
    pos = np.flatnonzero(hit >= 0)
    rank = hit[pos]
    ep_of = np.asarray(episode_of_rank, dtype=np.int64)[rank]
    T = cols.lengths[pos]
    all_starts = _segment_starts(cols.lengths)
    take = _ragged_take(all_starts[pos], T)  # the matched trajectories' steps, in results order
    codes = cols.codes[take]
    vocabulary = cols.vocabulary

    def vp_at(t: int) -> str:  # the viewpoint id of matched step t, for messages
        return vocabulary[int(codes[t])]

    # Viewpoint -> node: one dictionary of every scan's viewpoints (ids repeated across scans resolved per scan).
    node_base = np.zeros(len(scans) + 1, dtype=np.int64)
    np.cumsum(bank.n, out=node_base[1:])
    global_id: dict[str, int] = {}
    shared: set[str] = set()
    for s, idx in enumerate(index):
        for vp, i in idx.items():
            if global_id.setdefault(vp, int(node_base[s]) + i) != int(node_base[s]) + i:
                shared.add(vp)
    for vp in shared:
        global_id[vp] = -2
    gid = np.fromiter(map(global_id.get, vocabulary, repeat(-1)), dtype=np.int64, count=len(vocabulary))[codes]
    step_scan = np.repeat(ep_scan[ep_of], T)
    if shared:
        for t in np.flatnonzero(gid == -2).tolist():
            i = index[int(step_scan[t])].get(vp_at(t), -1)
            gid[t] = -1 if i < 0 else int(node_base[step_scan[t]]) + i
    lo = node_base[step_scan]
    in_scan = (gid >= lo) & (gid < lo + bank.n[step_scan])
    node = gid - lo
    starts = _segment_starts(T)

    rejected: list[tuple[int, str, str]] = []
    ok = np.ones(len(T), dtype=bool)
    if len(T):
        bad_vp = ~np.logical_and.reduceat(in_scan, starts)
        for e in np.flatnonzero(bad_vp).tolist():
            t = int(starts[e]) + int(np.flatnonzero(~in_scan[starts[e] : starts[e] + T[e]])[0])
            rejected.append((int(rank[e]), ids[pos[e]], f"viewpoint {vp_at(t)!r} is not in scan {scans[ep_scan[ep_of[e]]]!r}"))
        ok &= ~bad_vp
        ref_start = np.fromiter((r[0] for r in ref_nodes), dtype=np.int64, count=len(ref_nodes))
        bad_start = ok & (node[starts] != ref_start[ep_of])
        for e in np.flatnonzero(bad_start).tolist():
            why = f"starts at {vp_at(int(starts[e]))!r}, not at the episode's start {episodes[ep_of[e]].path[0]!r}"
            rejected.append((int(rank[e]), ids[pos[e]], why))
        ok &= ~bad_start
        # Jumps: consecutive distinct viewpoints of one trajectory that are not joined by an edge.
        valid_step = np.repeat(ok, T)
        row = np.where(valid_step, bank.base[step_scan] + node * bank.n[step_scan], 0)
        t = inner_steps(T)
        t = t[valid_step[t]]
        bad_step = np.zeros(len(node), dtype=bool)
        bad_step[t] = (node[t] != node[t - 1]) & ~bank.adjacent[row[t - 1] + node[t]]
        bad_jump = np.logical_or.reduceat(bad_step, starts)
        for e in np.flatnonzero(bad_jump).tolist():
            step = int(np.flatnonzero(bad_step[starts[e] : starts[e] + T[e]])[0])
            a = int(starts[e]) + step
            rejected.append((int(rank[e]), ids[pos[e]],
                             f"step {step} jumps from {vp_at(a - 1)!r} to {vp_at(a)!r}, which are not adjacent"))
        ok &= ~bad_jump
    # The valid ones in canonical order.
    keep = np.flatnonzero(ok)
    keep = keep[np.argsort(rank[keep], kind="stable")]
    node = node[_ragged_take(starts[keep], T[keep])]
    rejected.sort(key=lambda x: x[0])
    kept = pos[keep]
    return GraphTrajectories(scans, bank, ep_scan, ref_nodes, kept, [ids[p] for p in kept.tolist()], ep_of[keep],
                             node, T[keep], [(i, why) for _, i, why in rejected], missing, unknown)


def evaluate_r2r(
    episodes: Sequence[R2REpisode],
    results: R2RResultColumns | Sequence[R2RResult],
    graphs: Mapping[str, NavGraph | Connectivity],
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
        results: submitted trajectories (:class:`R2RResult` objects or :class:`R2RResultColumns`).
        graphs: scan id -> :class:`NavGraph` or :class:`Connectivity` arrays for every scan
            the episodes use (the same numbers either way).
        config: conventions (:class:`R2REvalConfig`; official by default).
        episodes_source: the episode file's name for error messages.
        results_source: the results file's name for error messages.
        intervals: compute the bootstrap summary; ``False`` leaves ``summary`` empty (the
            per-episode values and :meth:`R2REvaluation.means` are still there).

    Raises:
        FormatError: an episode names a scan without a graph or a viewpoint not in its scan, or its
            reference path jumps between viewpoints that are not adjacent;
            an ``instr_id`` appears twice in the results.
    """
    cfg = config or R2REvalConfig()
    g = gather_trajectories(episodes, results, graphs, cfg.units, episodes_source=episodes_source,
                            results_source=results_source)
    per_episode = _score(g.bank, g.ep_scan, g.ref_nodes, g.ep_idx, g.node, g.lengths, cfg)
    summary = {}
    if intervals and len(g.lengths):
        summary = M.summarize_many(per_episode, n_boot=cfg.n_boot, seed=cfg.seed, confidence=cfg.confidence)
    return R2REvaluation(g.instr_ids, per_episode, summary, g.rejected, g.missing, g.unknown, cfg)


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
    ref = all_ref[_ragged_take(_segment_starts(all_len)[ep_idx], ref_len)]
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

    # DTW/CLS on C_e[i, j] = D[q_i, r_j], looked up in the bank as the recurrence needs them.
    if cfg.collapse_repeats:
        keep = np.ones(len(node), dtype=bool)
        keep[1:] = node[1:] != node[:-1]
        keep[starts] = True
        q_row, q_len = row[keep], np.add.reduceat(keep.astype(np.int64), starts)
    else:
        q_row, q_len = row, T
    dtw, coverage = M.dtw_and_coverage_indexed(bank.dist, q_row, q_len, ref, ref_len, cfg.threshold)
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
    """Read an R2R episode file, the connectivity graphs of its scans and a results file, and score them.

    The files are read as plain arrays (:func:`load_r2r_result_columns`,
    :func:`load_connectivity_arrays_dir`): no object per step, no graph library.
    """
    episodes = load_r2r_episodes(episodes_path)
    results = load_r2r_result_columns(results_path)
    scans = sorted({e.scan for e in episodes})
    graphs = load_connectivity_arrays_dir(connectivity_dir, scans=scans) if scans else {}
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
    """Register ``lingonav eval r2r`` (:func:`lingonav.evaluation.cli.add_r2r_cli`)."""
    from lingonav.evaluation.cli import add_r2r_cli

    add_r2r_cli(subparsers)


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
