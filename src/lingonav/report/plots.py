"""The report's summary plots (Matplotlib, PNG): success by shortest-path length, histograms."""

from __future__ import annotations

import base64
import io
from collections.abc import Sequence

import numpy as np

#: Per-episode metrics drawn as histograms, when the runs have them.
HISTOGRAM_METRICS = ("distance_to_goal", "path_length", "steps", "spl")
#: One colour per run, the same in the plots and the browser (Matplotlib's tab10).
RUN_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def _png(fig: object) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)  # type: ignore[attr-defined]
    plt.close(fig)  # type: ignore[arg-type]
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
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from lingonav.evaluation.metrics import summarize

    edges = length_bins(lengths)
    which = np.clip(np.searchsorted(edges, lengths, side="right") - 1, 0, len(edges) - 2)
    centres = 0.5 * (edges[:-1] + edges[1:])
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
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
    ax.set_title("Success by shortest path length (95% Wilson CI)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _png(fig), table


def histograms(values: dict[str, Sequence[np.ndarray]], labels: Sequence[str]) -> str:
    """One panel per metric, the runs' per-episode values overlaid as step histograms (PNG data URL)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    names = list(values)
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(3.2 * max(1, len(names)), 2.8), squeeze=False)
    for ax, name in zip(axes[0], names):
        runs = [np.asarray(v, dtype=float) for v in values[name]]
        both = np.concatenate([v[np.isfinite(v)] for v in runs]) if runs else np.array([])
        bins = np.histogram_bin_edges(both, bins=20) if both.size else 10
        for r, (v, label) in enumerate(zip(runs, labels)):
            ax.hist(v[np.isfinite(v)], bins=bins, histtype="step", lw=1.6, color=RUN_COLORS[r % len(RUN_COLORS)], label=label)
        ax.set_title(name.replace("_", " "), fontsize=10)
        ax.set_ylabel("episodes", fontsize=8)
        ax.tick_params(labelsize=8)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)
