"""The report's summary plots (SVG): success by shortest-path length, histograms.

Each plot is an SVG document written directly from the numbers (lines, markers, ticks and
labels as elements; the browser draws the text), embedded in the page as a data URL like an
image. No Matplotlib: importing it and rasterising a figure cost the demo about a second per
report for two small charts (``benchmarks/demo_bench.py``: the ``plots`` rows against the
Matplotlib functions as they were). The layout is fixed (no measuring pass): margins sized for
the labels these plots have, and the same pixel sizes the PNGs had (640 x 360; 320 per
histogram panel x 280).
"""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from html import escape

import numpy as np

#: Per-episode metrics drawn as histograms, when the runs have them.
HISTOGRAM_METRICS = ("distance_to_goal", "path_length", "steps", "spl")
#: One colour per run, the same in the plots and the browser (Matplotlib's tab10).
RUN_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
#: Size of the success-by-length plot and of one histogram panel, pixels (width, height).
LENGTH_PLOT_SIZE = (640, 360)
HISTOGRAM_PANEL_SIZE = (320, 280)

_INK = "#222"
_GRID = "#ddd"
_FONT = "DejaVu Sans, Verdana, Arial, sans-serif"
SVG_DATA_URL_PREFIX = "data:image/svg+xml;base64,"


def _n(v: float) -> str:
    """A coordinate for SVG (two decimals, no trailing zeros)."""
    return f"{v:.2f}".rstrip("0").rstrip(".")


class _Svg:
    """A few SVG elements appended as text; :meth:`data_url` closes the document."""

    def __init__(self, width: int, height: int) -> None:
        self.parts = [(
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" '
            f'font-family="{_FONT}"><rect width="{width}" height="{height}" fill="white"/>'
        )]

    def line(self, x0: float, y0: float, x1: float, y1: float, color: str = _INK, width: float = 1.0) -> None:
        self.parts.append(f'<line x1="{_n(x0)}" y1="{_n(y0)}" x2="{_n(x1)}" y2="{_n(y1)}" stroke="{color}" stroke-width="{width:g}"/>')

    def polyline(self, pts: Sequence[tuple[float, float]], color: str, width: float = 1.5) -> None:
        if len(pts) >= 2:
            d = " ".join(f"{_n(x)},{_n(y)}" for x, y in pts)
            self.parts.append(f'<polyline points="{d}" fill="none" stroke="{color}" stroke-width="{width:g}" stroke-linejoin="round"/>')

    def circle(self, x: float, y: float, r: float, color: str) -> None:
        self.parts.append(f'<circle cx="{_n(x)}" cy="{_n(y)}" r="{r:g}" fill="{color}"/>')

    def rect(self, x: float, y: float, w: float, h: float, stroke: str = _INK, fill: str = "none") -> None:
        self.parts.append(f'<rect x="{_n(x)}" y="{_n(y)}" width="{_n(w)}" height="{_n(h)}" fill="{fill}" stroke="{stroke}" stroke-width="1"/>')

    def text(self, x: float, y: float, s: str, size: float = 11, anchor: str = "middle", baseline: str = "auto",
             rotate: bool = False) -> None:
        rot = f' transform="rotate(-90 {_n(x)} {_n(y)})"' if rotate else ""
        base = f' dominant-baseline="{baseline}"' if baseline != "auto" else ""
        self.parts.append(f'<text x="{_n(x)}" y="{_n(y)}" font-size="{size:g}" fill="{_INK}" text-anchor="{anchor}"{base}{rot}>'
                          f"{escape(s)}</text>")

    def document(self) -> str:
        return "".join(self.parts) + "</svg>"

    def data_url(self) -> str:
        return SVG_DATA_URL_PREFIX + base64.b64encode(self.document().encode("utf-8")).decode("ascii")


def nice_ticks(lo: float, hi: float, target: int = 6) -> np.ndarray:
    """Round tick values (1, 2, 2.5 or 5 times a power of ten apart) covering ``[lo, hi]``, about ``target`` of them."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return np.array([lo]) if math.isfinite(lo) else np.array([])
    raw = (hi - lo) / max(1, target)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw * (1 - 1e-9))
    first = math.ceil(lo / step - 1e-9) * step
    ticks = np.arange(first, hi + step * 1e-9, step)
    return np.round(ticks, 12)


def _tick_label(v: float) -> str:
    return f"{v:.6g}" if abs(v) >= 1e-9 else "0"


class _Axes:
    """Data ``[x0, x1] x [y0, y1]`` onto the pixel box ``left..right`` x ``top..bottom``."""

    def __init__(self, svg: _Svg, box: tuple[float, float, float, float], xlim: tuple[float, float], ylim: tuple[float, float]) -> None:
        self.svg = svg
        self.left, self.top, self.right, self.bottom = box
        self.x0, self.x1 = xlim if xlim[1] > xlim[0] else (xlim[0] - 0.5, xlim[0] + 0.5)
        self.y0, self.y1 = ylim if ylim[1] > ylim[0] else (ylim[0] - 0.5, ylim[0] + 0.5)

    def px(self, x: float) -> float:
        return self.left + (x - self.x0) / (self.x1 - self.x0) * (self.right - self.left)

    def py(self, y: float) -> float:
        return self.bottom - (y - self.y0) / (self.y1 - self.y0) * (self.bottom - self.top)

    def frame(self, xticks: np.ndarray, yticks: np.ndarray, tick_size: float) -> None:
        s = self.svg
        for v in xticks:
            x = self.px(float(v))
            s.line(x, self.bottom, x, self.bottom + 4)
            s.text(x, self.bottom + 6 + tick_size, _tick_label(float(v)), size=tick_size)
        for v in yticks:
            y = self.py(float(v))
            s.line(self.left - 4, y, self.left, y)
            s.text(self.left - 6, y, _tick_label(float(v)), size=tick_size, anchor="end", baseline="central")
        s.rect(self.left, self.top, self.right - self.left, self.bottom - self.top)

    def legend(self, labels: Sequence[str], size: float) -> None:
        """Entries (colour line, label) in the top right corner, in a white box."""
        if not labels:
            return
        row = size + 5
        width = 30 + 0.62 * size * max(len(t) for t in labels)
        x, y = self.right - width - 6, self.top + 6
        self.svg.rect(x, y, width, row * len(labels) + 6, stroke="#ccc", fill="white")
        for r, label in enumerate(labels):
            cy = y + 3 + row * (r + 0.5)
            self.svg.line(x + 5, cy, x + 22, cy, RUN_COLORS[r % len(RUN_COLORS)], 2)
            self.svg.text(x + 27, cy, label, size=size, anchor="start", baseline="central")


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

    Returns the SVG (data URL, :data:`LENGTH_PLOT_SIZE` pixels) and the plotted numbers (bin
    edges, n, mean, lo, hi per run).
    """
    from lingonav.evaluation.metrics import summarize

    edges = length_bins(lengths)
    which = np.clip(np.searchsorted(edges, lengths, side="right") - 1, 0, len(edges) - 2)
    centres = 0.5 * (edges[:-1] + edges[1:])
    table: list[dict[str, object]] = []
    dodge = 0.08 * float(np.min(np.diff(edges)))  # runs side by side within a bin
    series = []
    for r, (s, label) in enumerate(zip(success, labels)):
        pts = []
        for b in range(len(edges) - 1):
            v = s[(which == b) & np.isfinite(lengths)]
            if v.size == 0:
                continue
            m = summarize(v, seed=seed)  # Wilson for 0/1 success values (bootstrap for anything else)
            pts.append((float(centres[b] + (r - (len(labels) - 1) / 2) * dodge), m.mean, m.lo, m.hi))
            table.append({"run": label, "lo_m": float(edges[b]), "hi_m": float(edges[b + 1]), "n": int(v.size),
                          "mean": m.mean, "ci_lo": m.lo, "ci_hi": m.hi})
        series.append(pts)
    width, height = LENGTH_PLOT_SIZE
    svg = _Svg(width, height)
    span = float(edges[-1] - edges[0])
    ax = _Axes(svg, (0.1 * width, 0.09 * height, 0.98 * width, 0.86 * height),
               (float(edges[0]) - 0.05 * span, float(edges[-1]) + 0.05 * span), (-0.05, 1.05))
    for e in edges:
        svg.line(ax.px(float(e)), ax.top, ax.px(float(e)), ax.bottom, _GRID, 0.8)
    for r, pts in enumerate(series):
        color = RUN_COLORS[r % len(RUN_COLORS)]
        svg.polyline([(ax.px(x), ax.py(m)) for x, m, _lo, _hi in pts], color)
        for x, m, lo, hi in pts:
            cx = ax.px(x)
            svg.line(cx, ax.py(lo), cx, ax.py(hi), color, 1.5)
            for y in (lo, hi):
                svg.line(cx - 4, ax.py(y), cx + 4, ax.py(y), color, 1.5)
            svg.circle(cx, ax.py(m), 3.5, color)
    ax.frame(nice_ticks(ax.x0, ax.x1), np.round(np.arange(0.0, 1.0001, 0.2), 1), 10)
    svg.text((ax.left + ax.right) / 2, height - 8, "shortest path length (m), quantile bins", size=12)
    svg.text(16, (ax.top + ax.bottom) / 2, "success rate", size=12, rotate=True, baseline="central")
    svg.text((ax.left + ax.right) / 2, ax.top - 8, "Success by shortest path length (95% Wilson CI)", size=13)
    ax.legend(list(labels), 11)
    return svg.data_url(), table


def histograms(values: dict[str, Sequence[np.ndarray]], labels: Sequence[str]) -> str:
    """One panel per metric, the runs' per-episode values overlaid as step histograms (20 bins
    shared by the runs; SVG data URL, :data:`HISTOGRAM_PANEL_SIZE` pixels per panel)."""
    names = list(values)
    n = max(1, len(names))
    pw, height = HISTOGRAM_PANEL_SIZE
    svg = _Svg(pw * n, height)
    for p, name in enumerate(names):
        runs = [np.asarray(v, dtype=float) for v in values[name]]
        finite = [v[np.isfinite(v)] for v in runs]
        both = np.concatenate(finite) if finite else np.array([])
        bins = np.histogram_bin_edges(both, bins=20) if both.size else np.linspace(0.0, 1.0, 11)
        counts = [np.histogram(v, bins=bins)[0] for v in finite]
        top = max([int(c.max()) for c in counts if c.size] + [1])
        span = float(bins[-1] - bins[0])
        left = p * pw
        ax = _Axes(svg, (left + 55, 30, left + pw - 10, height - 35),
                   (float(bins[0]) - 0.05 * span, float(bins[-1]) + 0.05 * span), (0.0, 1.05 * top))
        for r, c in enumerate(counts):
            if not c.any():
                continue
            pts = [(ax.px(float(bins[0])), ax.py(0.0))]
            for k, v in enumerate(c):
                pts += [(ax.px(float(bins[k])), ax.py(float(v))), (ax.px(float(bins[k + 1])), ax.py(float(v)))]
            pts.append((ax.px(float(bins[-1])), ax.py(0.0)))
            svg.polyline(pts, RUN_COLORS[r % len(RUN_COLORS)], 1.6)
        yt = nice_ticks(0.0, 1.05 * top, 5)
        ax.frame(nice_ticks(ax.x0, ax.x1, 4), yt[yt == np.round(yt)], 9)
        svg.text((ax.left + ax.right) / 2, ax.top - 9, name.replace("_", " "), size=13)
        svg.text(left + 13, (ax.top + ax.bottom) / 2, "episodes", size=10, rotate=True, baseline="central")
        if p == 0:
            ax.legend(list(labels), 9)
    return svg.data_url()
