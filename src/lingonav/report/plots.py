"""The report's summary plots (Matplotlib, PNG): success by shortest-path length, histograms.

Each plot is one :class:`matplotlib.figure.Figure` drawn once by the Agg canvas: no pyplot
(no global figure registry), no ``tight_layout`` and no ``bbox_inches="tight"`` (each of
those draws the whole figure an extra time to measure it); the margins are fixed fractions
of the figure instead, sized for the labels these plots have."""

from __future__ import annotations

import base64
import io
from collections.abc import Sequence
from typing import Any

import numpy as np

#: Per-episode metrics drawn as histograms, when the runs have them.
HISTOGRAM_METRICS = ("distance_to_goal", "path_length", "steps", "spl")
#: One colour per run, the same in the plots and the browser (Matplotlib's tab10).
RUN_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


#: Resolution of the plots' PNGs (dots per inch of their figure sizes).
PLOT_DPI = 100


def _figure(width: float, height: float) -> Any:
    """A Matplotlib figure on the Agg canvas (not registered with pyplot, so nothing to close)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=PLOT_DPI)
    FigureCanvasAgg(fig)
    return fig


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=PLOT_DPI)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def length_bins(lengths: np.ndarray, max_bins: int = 6) -> np.ndarray:
    """Bin edges at quantiles of ``lengths`` (at most ``max_bins`` bins, fewer when values repeat)."""
    finite = lengths[np.isfinite(lengths)]
    if finite.size == 0:
        return np.array([0.0, 1.0])
    n = int(min(max_bins, max(1, finite.size // 5)))
    edges = np.unique(np.quantile(finite, np.linspace(0.0, 1.0, n + 1)))
    if edges.size < 2:
        edges = np.array([edges[0] - 0.5, edges[0] + 0.5])
    return edges


def success_by_length(
    lengths: np.ndarray, success: Sequence[np.ndarray], labels: Sequence[str], seed: int = 0
) -> tuple[str, list[dict[str, object]]]:
    """Success rate per shortest-path-length bin with 95% Wilson score intervals, one line per run.

    Returns the PNG (data URL) and the plotted numbers (bin edges, n, mean, lo, hi per run).
    """
    from lingonav.evaluation.metrics import summarize

    edges = length_bins(lengths)
    which = np.clip(np.searchsorted(edges, lengths, side="right") - 1, 0, len(edges) - 2)
    centres = 0.5 * (edges[:-1] + edges[1:])
    fig = _figure(6.4, 3.6)
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.14, top=0.91)
    ax = fig.add_subplot()
    table: list[dict[str, object]] = []
    dodge = 0.08 * float(np.min(np.diff(edges)))  # runs side by side within a bin
    for r, (s, label) in enumerate(zip(success, labels)):
        means, lo, hi, xs = [], [], [], []
        for b in range(len(edges) - 1):
            v = s[(which == b) & np.isfinite(lengths)]
            if v.size == 0:
                continue
            m = summarize(v, seed=seed)  # Wilson for 0/1 success values (bootstrap for anything else)
            means.append(m.mean)
            lo.append(m.lo)
            hi.append(m.hi)
            xs.append(centres[b] + (r - (len(labels) - 1) / 2) * dodge)
            table.append({"run": label, "lo_m": float(edges[b]), "hi_m": float(edges[b + 1]), "n": int(v.size),
                          "mean": m.mean, "ci_lo": m.lo, "ci_hi": m.hi})
        err = np.array([np.subtract(means, lo), np.subtract(hi, means)])
        ax.errorbar(xs, means, yerr=err, marker="o", capsize=3, color=RUN_COLORS[r % len(RUN_COLORS)], label=label)
    for e in edges:
        ax.axvline(e, color="#ddd", lw=0.8, zorder=0)
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("shortest path length (m), quantile bins")
    ax.set_ylabel("success rate")
    ax.set_title("Success by shortest path length (95% Wilson CI)", fontsize=10, y=1.0, pad=6)
    ax.legend(fontsize=8)
    return _png(fig), table


def histograms(values: dict[str, Sequence[np.ndarray]], labels: Sequence[str]) -> str:
    """One panel per metric, the runs' per-episode values overlaid as step histograms (PNG data URL)."""
    names = list(values)
    n = max(1, len(names))
    fig = _figure(3.2 * n, 2.8)
    # Fixed margins (inches): 0.55 left of each panel for its tick labels and "episodes", 0.1
    # right, 0.35 below, 0.3 above for the title; wspace is the gap over the mean panel width.
    width, gap = 3.2 * n, 0.55
    panels = width - gap - 0.1
    fig.subplots_adjust(left=gap / width, right=1 - 0.1 / width, bottom=0.35 / 2.8, top=1 - 0.3 / 2.8,
                        wspace=gap * n / (panels - gap * (n - 1)) if n > 1 else 0.2)
    axes = fig.subplots(1, n, squeeze=False)
    for ax, name in zip(axes[0], names):
        runs = [np.asarray(v, dtype=float) for v in values[name]]
        both = np.concatenate([v[np.isfinite(v)] for v in runs]) if runs else np.array([])
        bins = np.histogram_bin_edges(both, bins=20) if both.size else 10
        for r, (v, label) in enumerate(zip(runs, labels)):
            ax.hist(v[np.isfinite(v)], bins=bins, histtype="step", lw=1.6, color=RUN_COLORS[r % len(RUN_COLORS)], label=label)
        ax.set_title(name.replace("_", " "), fontsize=10, y=1.0, pad=5)  # a fixed y skips the title-overlap layout pass
        ax.set_ylabel("episodes", fontsize=8)
        ax.tick_params(labelsize=8)
    axes[0][0].legend(fontsize=7)
    return _png(fig)
