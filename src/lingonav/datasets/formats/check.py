"""Validation of dataset files in the real formats, and ``lingonav data check``.

Two parts:

* :class:`Skipped`, the tally every loader fills when called with ``skip_bad=True`` (each
  bad record's :class:`FormatError`, which names the file, the record and the field), and
  :func:`check_paths_in_graphs`, the check that every viewpoint an episode names exists
  in its scan's graph.
* :func:`detect_kind` and :func:`check_file`: find out what a file is (connectivity graph,
  R2R or REVERIE episodes, R2R results, REVERIE object boxes, Habitat PointNav episodes,
  view features, lingonav episodes), validate it with the matching loader and return a
  summary (what :func:`print_summary` shows as a table).
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, TypeVar

from lingonav.errors import FormatError
from lingonav.world.navgraph import NavGraph

T = TypeVar("T")


@dataclass
class Skipped:
    """Bad records a loader skipped (``skip_bad=True``), each as the error it would have raised."""

    errors: list[FormatError] = field(default_factory=list)

    def add(self, error: FormatError) -> None:
        self.errors.append(error)

    @property
    def count(self) -> int:
        return len(self.errors)

    def __len__(self) -> int:
        return len(self.errors)

    def by_field(self) -> dict[str, int]:
        """How many skipped records failed on each field (``"-"`` where no field is known)."""
        out: dict[str, int] = {}
        for e in self.errors:
            key = e.field or "-"
            out[key] = out.get(key, 0) + 1
        return out


def parse_records(
    items: Iterable[Any],
    parse_one: Callable[[int, Any], T],
    *,
    skip_bad: bool = False,
    skipped: Skipped | None = None,
) -> list[T]:
    """Apply ``parse_one(index, item)`` to every record; on :class:`FormatError` raise or skip.

    Any other exception from ``parse_one`` is a bug in the parser, not bad data, and propagates.
    """
    out: list[T] = []
    for k, item in enumerate(items):
        try:
            out.append(parse_one(k, item))
        except FormatError as e:
            if not skip_bad:
                raise
            if skipped is not None:
                skipped.add(e)
    return out


def check_paths_in_graphs(
    episodes: Sequence[T],
    graphs: Mapping[str, NavGraph],
    *,
    source: str | None = None,
    skip_bad: bool = False,
    skipped: Skipped | None = None,
) -> list[T]:
    """The episodes whose ``scan`` has a graph holding every viewpoint of their ``path``.

    Works on anything with ``scan`` and ``path`` attributes (R2R and REVERIE episodes) or
    ``scene_id`` and ``path`` (lingonav graph episodes). The error names the record index and
    the field (``scan`` or ``path[k]``).
    """

    def one(k: int, ep: Any) -> Any:
        scan = getattr(ep, "scan", None) or getattr(ep, "scene_id")
        g = graphs.get(scan)
        if g is None:
            raise FormatError(f"scan {scan!r} has no connectivity graph", path=source, record=k, field="scan")
        for t, vp in enumerate(ep.path):
            if vp not in g:
                raise FormatError(f"viewpoint {vp!r} is not in the graph of {scan}", path=source, record=k, field=f"path[{t}]")
        return ep

    return parse_records(episodes, one, skip_bad=skip_bad, skipped=skipped)


# --- file kinds ----------------------------------------------------------------------------
KINDS = (
    "connectivity", "r2r", "r2r_results", "reverie", "reverie_results", "reverie_bboxes", "habitat_pointnav",
    "features", "lingonav_episodes", "mp3d_regions",
)  # fmt: skip


def _peek_json(p: Path) -> Any:
    try:
        raw = p.read_bytes()
        if p.suffix == ".gz":
            raw = gzip.decompress(raw)
        return json.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise FormatError("file not found", path=p) from None
    except (OSError, EOFError, gzip.BadGzipFile) as e:
        raise FormatError(f"corrupt or truncated gzip data ({e})", path=p) from None
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text ({e.reason})", path=p) from None
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None


def _kind_of_json(data: Any, p: Path) -> str:
    if isinstance(data, dict):
        if "episodes" in data:
            eps = data["episodes"]
            first = eps[0] if isinstance(eps, list) and eps else {}
            if isinstance(first, dict) and "task" in first:
                return "lingonav_episodes"
            return "habitat_pointnav"
        if len(data) == 1 and isinstance(next(iter(data.values())), dict):
            return "reverie_bboxes"
        raise FormatError("a JSON object that is neither Habitat episodes nor a REVERIE box file", path=p)
    if not isinstance(data, list) or not data:
        raise FormatError("expected a non-empty JSON array or object", path=p)
    first = data[0]
    if not isinstance(first, dict):
        raise FormatError("expected an array of objects", path=p, record=0)
    if "image_id" in first and "unobstructed" in first:
        return "connectivity"
    if "instr_id" in first and "trajectory" in first:
        return "reverie_results" if "predObjId" in first else "r2r_results"
    if "objId" in first:
        return "reverie"
    if "task" in first:
        return "lingonav_episodes"
    if "path_id" in first or "scan" in first:
        return "r2r"
    raise FormatError("cannot tell the format of this array (no 'image_id', 'instr_id', 'objId', 'task' or 'path_id')", path=p, record=0)


def detect_kind(path: str | PathLike[str]) -> str:
    """Which of :data:`KINDS` the file (or directory) at ``path`` is, from its name and content."""
    p = Path(path)
    if p.is_dir():
        if any(p.glob("*_connectivity.json")):
            return "connectivity"
        if any(p.rglob("*.house")):
            return "mp3d_regions"
        if any(p.glob("*_*.json")):
            return "reverie_bboxes"
        raise FormatError("a directory with neither *_connectivity.json nor REVERIE <scan>_<viewpoint>.json files", path=p)
    name = p.name.lower()
    if name.endswith(".house"):
        return "mp3d_regions"
    if name.endswith((".tsv", ".h5", ".hdf5")):
        return "features"
    if name.endswith((".jsonl", ".jsonl.gz")):
        return "lingonav_episodes"
    return _kind_of_json(_peek_json(p), p)


@dataclass
class CheckResult:
    """What :func:`check_file` found: the kind, named counts and the skipped records."""

    path: str
    kind: str
    summary: dict[str, Any]
    skipped: Skipped = field(default_factory=Skipped)


def _graphs_for(scans: Iterable[str], connectivity: str | PathLike[str] | None) -> dict[str, NavGraph] | None:
    if connectivity is None:
        return None
    from lingonav.datasets.formats.mp3d import load_connectivity_dir

    d = Path(connectivity)
    wanted = sorted({s for s in scans if (d / f"{s}_connectivity.json").exists()})
    return load_connectivity_dir(d, wanted) if wanted else {}


def check_file(
    path: str | PathLike[str],
    *,
    kind: str | None = None,
    connectivity: str | PathLike[str] | None = None,
    skip_bad: bool = False,
) -> CheckResult:
    """Validate one file (or directory) and summarise it.

    Args:
        kind: one of :data:`KINDS`; detected when ``None``.
        connectivity: a directory of ``*_connectivity.json``; when given, episode paths are
            also checked against the graphs (every viewpoint must exist in its scan).
        skip_bad: count bad records instead of stopping at the first.

    Raises:
        FormatError: the first problem (file, record, field), unless ``skip_bad``.
    """
    from lingonav.datasets.formats import features, habitat, mp3d, r2r, reverie

    p = Path(path)
    kind = kind or detect_kind(p)
    if kind not in KINDS:
        raise FormatError(f"unknown kind {kind!r}; choose from {', '.join(KINDS)}", path=p)
    sk = Skipped()
    s: dict[str, Any] = {}
    if kind == "connectivity":
        graphs = mp3d.load_connectivity_dir(p) if p.is_dir() else {p.name.removesuffix("_connectivity.json"): mp3d.load_connectivity(p)}
        s["scans"] = len(graphs)
        s["viewpoints"] = sum(len(g) for g in graphs.values())
        s["directed edges"] = sum(g.num_edges for g in graphs.values())
        s["connected graphs"] = sum(g.is_connected() for g in graphs.values())
    elif kind in ("r2r", "reverie"):
        eps: list[Any]
        if kind == "r2r":
            eps = r2r.load_r2r_episodes(p, skip_bad=skip_bad, skipped=sk)
        else:
            eps = reverie.load_reverie_episodes(p, skip_bad=skip_bad, skipped=sk)
        graphs = _graphs_for((e.scan for e in eps), connectivity)
        if graphs is not None:
            eps = check_paths_in_graphs(eps, graphs, source=str(p), skip_bad=skip_bad, skipped=sk)
        s["paths"] = len(eps)
        s["instructions"] = sum(len(e.instructions) for e in eps)
        s["scans"] = len({e.scan for e in eps})
        if eps:
            s["mean path length (viewpoints)"] = round(sum(len(e.path) for e in eps) / len(eps), 2)
            s["mean distance (m)"] = round(sum(e.distance for e in eps) / len(eps), 2)
        if kind == "reverie":
            s["target objects"] = len({(e.scan, e.obj_id) for e in eps})
    elif kind in ("r2r_results", "reverie_results"):
        res = r2r.load_r2r_results(p) if kind == "r2r_results" else reverie.load_reverie_results(p)
        s["trajectories"] = len(res)
        if res:
            s["mean steps"] = round(sum(len(r.trajectory) for r in res) / len(res), 2)
    elif kind == "reverie_bboxes":
        objs = reverie.load_bboxes(p, skip_bad=skip_bad, skipped=sk)
        s["scans"] = len(objs.scans)
        s["viewpoints"] = objs.num_viewpoints
        s["objects"] = objs.num_objects
    elif kind == "mp3d_regions":
        from lingonav.datasets.formats.mp3d_regions import load_regions

        houses = load_regions(p)
        s["scans"] = len(houses)
        s["regions"] = sum(len(h.regions) for h in houses.values())
        s["viewpoints with a region"] = sum(sum(1 for r in h.viewpoint_region.values() if r >= 0) for h in houses.values())
        s["objects"] = sum(len(h.objects) for h in houses.values())
        types: dict[str, int] = {}
        for h in houses.values():
            for r in h.regions.values():
                types[r.type] = types.get(r.type, 0) + 1
        s["room types"] = ", ".join(f"{t}: {n}" for t, n in sorted(types.items(), key=lambda kv: (-kv[1], kv[0]))[:8])
        graphs = _graphs_for(houses, connectivity)
        if graphs is not None:
            # Counted, not an error: the graphs leave out panoramas that are not `included`.
            s["scans with a graph"] = sum(scan in graphs for scan in houses)
            s["panoramas not in the graph"] = sum(
                sum(1 for vp in h.viewpoint_region if vp not in graphs[scan]) for scan, h in houses.items() if scan in graphs
            )
            s["graph viewpoints in no region"] = sum(
                sum(1 for vp in graphs[scan].node_ids if h.region_of(vp) < 0) for scan, h in houses.items() if scan in graphs
            )
    elif kind == "habitat_pointnav":
        heps = habitat.load_habitat_pointnav(p, skip_bad=skip_bad, skipped=sk)
        s["episodes"] = len(heps)
        s["scenes"] = len({e.scene_id for e in heps})
        if heps:
            s["mean geodesic distance (m)"] = round(sum(e.geodesic_distance for e in heps) / len(heps), 2)
    elif kind == "features":
        store = features.open_features(p)
        s["format"] = type(store).__name__
        s["viewpoints"] = len(store)
        s["views"] = store.num_views
        s["dim"] = store.dim
        s["scans"] = len({k[0] for k in store.keys()})
        checked = features.validate_all(store, skip_bad=skip_bad, skipped=sk)
        s["decoded and checked"] = checked
        store.close()
    else:
        from lingonav.datasets.episodes import read_episodes_counted

        leps, n_bad = read_episodes_counted(p, skip_bad=skip_bad)
        for _ in range(n_bad):
            sk.add(FormatError("bad record", path=p))
        s["episodes"] = len(leps)
        tasks: dict[str, int] = {}
        for e in leps:
            tasks[e.task] = tasks.get(e.task, 0) + 1
        s["tasks"] = ", ".join(f"{t}: {n}" for t, n in sorted(tasks.items()))
        s["scenes"] = len({e.scene_id for e in leps})
    if skip_bad:
        s["skipped records"] = sk.count
    return CheckResult(str(p), kind, s, sk)


def print_summary(result: CheckResult, console: Any = None) -> None:
    """A Rich table of a :class:`CheckResult` (plus the first few skipped records)."""
    from rich.table import Table

    from lingonav.ui import console as make_console

    con = console or make_console()
    con.print(f"[bold]{result.path}[/bold]: {result.kind}")
    table = Table()
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for k, v in result.summary.items():
        table.add_row(k, str(v))
    con.print(table)
    for e in result.skipped.errors[:5]:
        con.print(f"skipped: {e}")
    if result.skipped.count > 5:
        con.print(f"... and {result.skipped.count - 5} more skipped records")
