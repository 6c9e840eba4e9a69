"""Building the HTML report of one or more runs.

Layout on disk: ``report.html`` (everything needed to open it: tables, plots as base64 SVG,
the episode index as inline JSON, the browser's CSS and JavaScript) and a sibling folder
``report_assets/`` with one script per scene (``scenes/<i>.js``: map image and outline) and
one per episode detail (``episodes/<k>.js``: paths, metrics, frames as base64 JPEG). The
page loads those with ``<script>`` tags, which browsers allow from ``file://`` (``fetch``
is not), so the report needs no server and nothing from the internet.

Why this scales to 10,000 episodes: the page carries only a compact index (a few hundred
bytes per episode) and shows it 50 rows at a time; the costly parts (reference routes,
rendered frames) exist only for the first ``details`` episodes of the default order (the
episodes where compared runs differ most), and ``--serve`` renders any other episode the
moment it is opened. Maps are drawn in the browser on a ``<canvas>`` from one image per
scene, so no per-episode map is rendered at all.
"""

from __future__ import annotations

import html
import json
import math
import os
import re
import shutil
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import FormatError, OptionError
from lingonav.report.details import FrameOptions, FrameRenderer, episode_detail, instruction_text, reference_length, scene_outline
from lingonav.report.plots import HISTOGRAM_METRICS, RUN_COLORS, histograms, success_by_length
from lingonav.report.runs import Alignment, Run, align_runs, load_run, outcome
from lingonav.tasks.episode import Episode, VLNEpisode
from lingonav.world.scene import Scene

#: Metrics shown first in the tables, in this order; every other numeric metric follows.
HEADLINE_METRICS = ("success", "spl", "soft_spl", "non_stop_spl", "oracle_success", "ndtw", "distance_to_goal", "path_length", "steps")
#: Metrics compared between runs as paired differences (when both runs have them).
PAIRED_METRICS = ("success", "spl", "ndtw", "distance_to_goal")
#: Marks an assets folder as written by this module, so a rebuild may clear it.
ASSETS_MARKER = ".lingonav-report"
INSTRUCTION_PREVIEW = 160


@dataclass
class ReportOptions:
    """How the report is built.

    Attributes:
        details: episodes (in the default order) whose detail (paths, frames) is written
            up front; ``None`` writes all of them.
        frames: egocentric frames per episode; ``frames.max_frames == 0`` leaves them out.
        page_size: rows per page of the episode browser.
        data: dataset directory, overriding the runs' ``meta.data``.
        seed: seeds the bootstrap intervals that the report computes itself (rates get Wilson intervals, no seed).
    """

    details: int | None = 100
    frames: FrameOptions = field(default_factory=FrameOptions)
    page_size: int = 50
    data: str | None = None
    seed: int = 0


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "-"
    return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"


def _ordered_metrics(summaries: Sequence[dict[str, Any]]) -> list[str]:
    present = [k for s in summaries for k in s]
    head = [k for k in HEADLINE_METRICS if k in present]
    return head + sorted(set(present) - set(head))


def _resolve_data(run: Run, override: str | None) -> Path:
    if override is not None:
        p = Path(override)
        if not (p / "dataset.json").exists():
            raise OptionError("--data", f"{p} has no dataset.json")
        return p
    data = run.meta.get("data")
    if not data:
        raise OptionError("--data", f"{run.path / 'metrics.json'} names no dataset (meta.data); pass --data DIR")
    for cand in (Path(data), run.path / data):
        if (cand / "dataset.json").exists():
            return cand
    raise OptionError("--data", f"dataset {data!r} named by {run.path / 'metrics.json'} was not found; pass --data DIR")


class Report:
    """Runs, their dataset and everything the page shows; writes the HTML and the episode details.

    Example::

        rep = Report(["runs/roomnav_random", "runs/roomnav_expert"])
        rep.write("compare.html")
    """

    def __init__(self, run_dirs: Sequence[str | os.PathLike[str]], options: ReportOptions | None = None) -> None:
        from lingonav.datasets.generate import SPLITS, Dataset

        self.options = options or ReportOptions()
        if self.options.details is not None and self.options.details < 0:
            raise OptionError("--details", f"must be >= 0 or 'all', got {self.options.details}")
        self.runs = [load_run(d) for d in run_dirs]
        self.alignment: Alignment = align_runs(self.runs)
        self.task = self.runs[0].task
        self.dataset = Dataset(_resolve_data(self.runs[0], self.options.data))
        split = self.runs[0].meta.get("split")
        splits = [split] if split in SPLITS else list(SPLITS)
        self.episodes: dict[str, Episode] = {}
        for s in splits:
            if (self.dataset.root / self.task / f"{s}.jsonl.gz").exists():
                self.episodes.update({e.episode_id: e for e in self.dataset.episodes(self.task, s)})
        for k, eid in enumerate(self.alignment.episode_ids):
            if eid not in self.episodes:
                raise FormatError(
                    f"episode {eid!r} is not in the dataset {self.dataset.root} ({self.task}, {'/'.join(splits)})",
                    path=self.runs[0].path / "trajectories.jsonl", field="episode_id",
                    hint="pass the dataset the run used with --data DIR",
                )
        self.scene_ids = sorted({self.episodes[e].scene_id for e in self.alignment.episode_ids})
        self._scene_index = {s: i for i, s in enumerate(self.scene_ids)}
        self._frames = FrameRenderer(self.options.frames) if self.options.frames.max_frames > 0 else None
        self._lock = threading.Lock()
        self.assets: Path | None = None

    def _scene(self, scene_id: str) -> Scene:
        """The scene to draw: a house, or a city region's street scene (``CityRegion.scene``)."""
        s = self.dataset.scene(scene_id)
        return getattr(s, "scene", s)

    # --- summaries -------------------------------------------------------------------
    @property
    def n_episodes(self) -> int:
        return len(self.alignment.episode_ids)

    def _same_episodes(self, r: int) -> bool:
        """Whether run ``r``'s ``metrics.json`` summarises exactly the report's episodes.

        Not so when other runs lack some of its episodes, or when the log has grown or shrunk
        since ``metrics.json`` was written (its ``n`` differs).
        """
        run = self.runs[r]
        n_written = {int(m.get("n", -1)) for m in run.summary.values()}
        return self.alignment.missing[r] == 0 and len(run.records) == self.n_episodes and n_written == {self.n_episodes}

    def summaries(self) -> list[dict[str, dict[str, float]]]:
        """Per run: metric -> mean, lo, hi, n on the report's episodes.

        A run whose ``metrics.json`` covers exactly these episodes keeps its own numbers;
        otherwise they are recomputed on the shared episodes (95%: Wilson score intervals for 0/1
        rates such as success, percentile bootstrap otherwise; ``method`` in each entry).
        """
        from lingonav.evaluation.runner import summarize_results

        out = []
        for r, run in enumerate(self.runs):
            if self._same_episodes(r) and run.summary:
                out.append(run.summary)
            else:
                out.append(summarize_results(self.alignment.records[r], self.options.seed))
        return out

    def difficulty_summaries(self) -> dict[str, list[dict[str, dict[str, float]]]]:
        """Per difficulty level: one summary per run (as :meth:`summaries`)."""
        from lingonav.evaluation.runner import summarize_results

        rank = {"easy": 0, "medium": 1, "hard": 2}
        levels = sorted({str(rec.get("difficulty") or "") for rec in self.alignment.records[0]} - {""}, key=lambda v: (rank.get(v, 3), v))
        out: dict[str, list[dict[str, dict[str, float]]]] = {}
        for level in levels:
            row = []
            for r, run in enumerate(self.runs):
                n_level = sum(1 for x in self.alignment.records[r] if x.get("difficulty") == level)
                written = run.by_difficulty.get(level, {})
                if self._same_episodes(r) and written and {int(m.get("n", -1)) for m in written.values()} == {n_level}:
                    row.append(written)
                else:
                    row.append(summarize_results([x for x in self.alignment.records[r] if x.get("difficulty") == level], self.options.seed))
            out[level] = row
        return out

    def paired_differences(self) -> dict[str, list[dict[str, float]]]:
        """Run ``r`` minus the first run, per episode, for :data:`PAIRED_METRICS`: mean and 95% bootstrap CI.

        :func:`lingonav.evaluation.metrics.paired_difference`: percentile bootstrap over the
        shared episodes, never a Wilson interval (a difference is not a rate).
        """
        from lingonav.evaluation.metrics import paired_difference

        out: dict[str, list[dict[str, float]]] = {}
        if len(self.runs) < 2 or self.n_episodes == 0:
            return out
        base = self.alignment.records[0]
        for m in PAIRED_METRICS:
            if not all(isinstance(rec["metrics"].get(m), (int, float)) for recs in self.alignment.records for rec in recs):
                continue
            a = np.array([float(rec["metrics"][m]) for rec in base])
            rows = []
            for r in range(1, len(self.runs)):
                b = np.array([float(rec["metrics"][m]) for rec in self.alignment.records[r]])
                if not np.all(np.isfinite(b - a)):
                    break
                rows.append(paired_difference(b, a, seed=self.options.seed).to_dict())
            else:
                out[m] = rows
        return out

    # --- HTML pieces -----------------------------------------------------------------
    def _summary_table(self, table_id: str, rows: list[tuple[str, dict[str, dict[str, float]]]], names: list[str]) -> str:
        head = "".join(f"<th>{html.escape(n.replace('_', ' '))}</th>" for n in names)
        body = []
        for label, s in rows:
            n = next(iter(s.values()), {}).get("n", 0) if s else 0
            cells = []
            for k in names:
                if k in s:
                    m = s[k]
                    cells.append(
                        f'<td data-metric="{html.escape(k)}" data-mean="{m["mean"]:.6g}">{_fmt(m["mean"])}'
                        f' <span class="ci">[{_fmt(m["lo"])}, {_fmt(m["hi"])}]</span></td>'
                    )
                else:
                    cells.append("<td>-</td>")
            body.append(f"<tr><th>{html.escape(label)}</th><td>{int(n)}</td>{''.join(cells)}</tr>")
        return (
            f'<table id="{table_id}" class="metrics"><thead><tr><th>run</th><th>n</th>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table>"
        )

    def _tables_html(self) -> str:
        sums = self.summaries()
        names = _ordered_metrics(sums)
        labels = [r.label for r in self.runs]
        parts = [self._summary_table("metrics-table", list(zip(labels, sums)), names)]
        diff = self.difficulty_summaries()
        if diff:
            rows = [(f"{labels[r]} \u00b7 {level}", s[r]) for level, s in diff.items() for r in range(len(self.runs))]
            parts.append("<h3>By difficulty</h3>" + self._summary_table("difficulty-table", rows, _ordered_metrics([x for v in diff.values() for x in v])))
        paired = self.paired_differences()
        if paired:
            head = "".join(f"<th>\u0394 {html.escape(m.replace('_', ' '))}</th>" for m in paired)
            body = []
            for r in range(1, len(self.runs)):
                cells = "".join(
                    f'<td>{_fmt(v[r - 1]["mean"])} <span class="ci">[{_fmt(v[r - 1]["lo"])}, {_fmt(v[r - 1]["hi"])}]</span></td>'
                    for v in paired.values()
                )
                body.append(f"<tr><th>{html.escape(labels[r])} \u2212 {html.escape(labels[0])}</th>{cells}</tr>")
            parts.append(
                "<h3>Paired differences on the same episodes</h3>"
                f'<table id="paired-table" class="metrics"><thead><tr><th>runs</th>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'
            )
        return "\n".join(parts)

    def _plots(self) -> dict[str, Any]:
        ids = self.alignment.episode_ids
        if not ids:
            return {}
        labels = [r.label for r in self.runs]
        lengths = np.array([reference_length(self.episodes[e]) for e in ids])
        succ = [np.array([float(rec["metrics"].get("success", 0.0)) for rec in recs]) for recs in self.alignment.records]
        length_png, length_table = success_by_length(lengths, succ, labels, seed=self.options.seed)
        hist = {
            m: [np.array([float(rec["metrics"][m]) for rec in recs]) for recs in self.alignment.records]
            for m in HISTOGRAM_METRICS
            if all(isinstance(rec["metrics"].get(m), (int, float)) for recs in self.alignment.records for rec in recs)
        }
        return {"success_by_length": length_png, "success_by_length_table": length_table, "histograms": histograms(hist, labels)}

    def index(self) -> dict[str, Any]:
        """The episode index the browser filters and pages (compact: short keys, rounded numbers)."""
        codes = {"success": "S", "failure": "F", "not_found": "N"}
        n_pre = self.n_episodes if self.options.details is None else min(self.options.details, self.n_episodes)
        rows = []
        for k, eid in enumerate(self.alignment.episode_ids):
            ep = self.episodes[eid]
            per_run = []
            for recs in self.alignment.records:
                m = recs[k]["metrics"]
                per_run.append([
                    codes[outcome(recs[k])], round(float(m.get("spl", math.nan)), 3),
                    round(float(m.get("distance_to_goal", math.nan)), 2), int(m.get("steps", len(recs[k].get("actions") or []))),
                ])
            text = instruction_text(ep)
            rows.append({
                "id": eid, "s": self._scene_index[ep.scene_id], "d": str(self.alignment.records[0][k].get("difficulty") or ""),
                "L": round(reference_length(ep), 2),
                "i": text if len(text) <= INSTRUCTION_PREVIEW else text[: INSTRUCTION_PREVIEW - 1] + "\u2026",
                "r": per_run, "x": int(k < n_pre),
                "dz": [round(float(v), 3) for v in self.alignment.disagreement[k]],
            })
        return {"scenes": self.scene_ids, "rows": rows, "prerendered": n_pre}

    # --- writing ---------------------------------------------------------------------
    def _prepare_assets(self, out_html: Path) -> Path:
        assets = out_html.with_name(out_html.stem + "_assets")
        if assets.exists():
            if not (assets / ASSETS_MARKER).exists():
                raise OptionError("--out", f"{assets} exists and was not written by `lingonav report`; choose another --out")
            for sub in ("episodes", "scenes"):
                shutil.rmtree(assets / sub, ignore_errors=True)
        (assets / "episodes").mkdir(parents=True, exist_ok=True)
        (assets / "scenes").mkdir(parents=True, exist_ok=True)
        (assets / ASSETS_MARKER).write_text("written by `lingonav report`; cleared when the report is rebuilt\n")
        self.assets = assets
        return assets

    @staticmethod
    def _script(callback: str, payload: Any) -> str:
        return f"LN.{callback}({json.dumps(payload, separators=(',', ':'), allow_nan=False)});\n"

    def write_scene(self, scene_id: str) -> Path:
        """Write ``scenes/<i>.js`` (map image and outline) unless it exists; returns its path."""
        assert self.assets is not None, "call write() first"
        i = self._scene_index[scene_id]
        p = self.assets / "scenes" / f"{i}.js"
        if not p.exists():
            payload = scene_outline(self._scene(scene_id), with_graph=_is_graph_task(self.task)) | {"si": i}
            _atomic_write(p, self._script("onScene", payload))
        return p

    def write_detail(self, k: int) -> Path:
        """Write ``episodes/<k>.js`` (and its scene) unless it exists; thread-safe; returns its path."""
        assert self.assets is not None, "call write() first"
        if not 0 <= k < self.n_episodes:
            raise OptionError("episode", f"index {k} out of range 0..{self.n_episodes - 1}")
        p = self.assets / "episodes" / f"{k}.js"
        with self._lock:
            if not p.exists():
                eid = self.alignment.episode_ids[k]
                ep = self.episodes[eid]
                scene = self._scene(ep.scene_id)
                recs = [recs[k] for recs in self.alignment.records]
                det = _json_safe(episode_detail(k, ep, scene, recs, self._frames))
                _atomic_write(p, self._script("onDetail", det))
            self.write_scene(self.episodes[self.alignment.episode_ids[k]].scene_id)
        return p

    def page_data(self) -> dict[str, Any]:
        """Everything the page's script reads (inline JSON)."""
        assert self.assets is not None, "call write() first"
        return {
            "title": self.title,
            "task": self.task,
            "graph_task": isinstance(self.episodes[self.alignment.episode_ids[0]], VLNEpisode) if self.n_episodes else False,
            "assets": self.assets.name,
            "page_size": int(self.options.page_size),
            "runs": [
                {"label": r.label, "path": str(r.path), "color": RUN_COLORS[i % len(RUN_COLORS)], "meta": r.meta,
                 "left_out": self.alignment.missing[i]}
                for i, r in enumerate(self.runs)
            ],
            "index": self.index(),
        }

    @property
    def title(self) -> str:
        split = self.runs[0].meta.get("split", "")
        what = " vs ".join(r.label for r in self.runs)
        return f"lingonav report: {self.task}{' / ' + split if split else ''}: {what}"

    def write(self, out_html: str | os.PathLike[str], progress: Any = None) -> Path:
        """Write the page and the first ``options.details`` episode details; returns the page's path."""
        out = Path(out_html)
        if out.suffix.lower() not in (".html", ".htm"):
            raise OptionError("--out", f"the report is an HTML file; got {out} (name it e.g. report.html)")
        out.parent.mkdir(parents=True, exist_ok=True)
        self._prepare_assets(out)
        n_pre = self.n_episodes if self.options.details is None else min(self.options.details, self.n_episodes)
        for k in range(n_pre):
            self.write_detail(k)
            if progress is not None:
                progress(1)
        plots = self._plots()
        data = self.page_data()
        notes = []
        if len(self.runs) > 1:
            left = [f"{r.label}: {m}" for r, m in zip(self.runs, self.alignment.missing) if m]
            notes.append(
                f"{self.n_episodes} episodes shared by all runs, listed with the episodes where the runs differ most first"
                + (f"; episodes not in every run are left out ({', '.join(left)})" if left else "") + "."
            )
        if n_pre < self.n_episodes:
            notes.append(
                f"Episode details (maps, frames) are pre-rendered for the first {n_pre} of {self.n_episodes} episodes; "
                "open the report with <code>lingonav report ... --serve</code> to render any other on demand, "
                "or rebuild with <code>--details all</code>."
            )
        page = _render_page(data, self._tables_html(), plots, notes)
        _atomic_write(out, page)
        return out


def _json_safe(v: Any) -> Any:
    """NaN and infinities become None (JSON has neither)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    return v


def _atomic_write(path: Path, text: str) -> None:
    # A served page may request a file while it is being written; it sees all or nothing.
    tmp = path.with_name(path.name + f".tmp{os.getpid()}_{threading.get_ident()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _template(name: str) -> str:
    return resources.files("lingonav.report").joinpath("templates", name).read_text(encoding="utf-8")


def _render_page(data: dict[str, Any], tables: str, plots: dict[str, Any], notes: list[str]) -> str:
    runs = "".join(
        f'<li><span class="swatch" style="background:{r["color"]}"></span><b>{html.escape(r["label"])}</b> '
        f'<span class="muted">{html.escape(r["path"])} \u00b7 agent {html.escape(str(r["meta"].get("agent", "?")))}'
        f' \u00b7 split {html.escape(str(r["meta"].get("split", "?")))}</span></li>'
        for r in data["runs"]
    )
    plot_html = ""
    if plots:
        plot_html = (
            f'<figure><img id="plot-success-length" alt="success by shortest path length" src="{plots["success_by_length"]}"></figure>'
            f'<figure><img id="plot-histograms" alt="histograms of per-episode metrics" src="{plots["histograms"]}"></figure>'
        )
    # "<" escaped so that no string in the data can close the <script> element.
    blob = json.dumps(_json_safe(data), separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")
    values = {
        "TITLE": html.escape(data["title"]),
        "CSS": _template("report.css"),
        "RUNS": runs,
        "NOTES": "".join(f'<p class="note">{n}</p>' for n in notes),
        "TABLES": tables,
        "PLOTS": plot_html,
        "DATA": blob,
        "JS": _template("report.js"),
    }
    # One pass over the template, so that text inside a value is never substituted again.
    page = re.sub(r"\{\{([A-Z]+)\}\}", lambda m: values[m.group(1)], _template("report.html"))
    return page


def build_report(
    run_dirs: Sequence[str | os.PathLike[str]], out_html: str | os.PathLike[str], options: ReportOptions | None = None
) -> Report:
    """Build the report of ``run_dirs`` at ``out_html``; returns the :class:`Report` (for serving)."""
    rep = Report(run_dirs, options)
    rep.write(out_html)
    return rep


def _is_graph_task(task: str) -> bool:
    from lingonav.tasks.registry import tasks

    spec = tasks().get(task)
    return spec is not None and spec.kind == "graph"
