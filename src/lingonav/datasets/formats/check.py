"""Validation of dataset files in the real formats, and ``lingonav data check``.

Two parts:

* :class:`Skipped`, the tally every loader fills when called with ``skip_bad=True`` (each
  bad record's :class:`FormatError`, which names the file, the record and the field), and
  :func:`check_paths_in_graphs`, the check that every viewpoint an episode names exists
  in its scan's graph.
* :func:`detect_kind` and :func:`check_file`: find out what a file is (connectivity graph,
  R2R or REVERIE episodes, R2R results, REVERIE object boxes, Habitat PointNav and
  ObjectNav episodes, VLN-CE episodes, RxR guide annotations, view features, lingonav
  episodes), validate it with the matching loader and return a summary (what
  :func:`print_summary` shows as a table). Files of a known format lingonav does not read
  (RxR follower annotations and pose traces, VLN-CE ground-truth action files, Habitat
  EQA / ImageNav / rearrangement episodes) raise a :class:`FormatError` that names the
  format and says it is not supported, rather than being read as something else.
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.datasets.formats.records import (  # noqa: F401  (re-exported: the checker's public names)
    Skipped,
    check_paths_in_graphs,
    habitat_kind,
    parse_records,
    read_json,
    unsupported_format,
)
from lingonav.errors import FormatError
from lingonav.world.navgraph import NavGraph

# --- file kinds ----------------------------------------------------------------------------
KINDS = (
    "connectivity", "r2r", "r2r_results", "reverie", "reverie_results", "reverie_bboxes", "habitat_pointnav",
    "habitat_objectnav", "vlnce", "rxr", "features", "lingonav_episodes", "mp3d_regions",
    "lingonav_scene", "lingonav_dataset", "lingonav_run",
)  # fmt: skip


def _peek_first_jsonl(p: Path) -> Any:
    """The first non-empty line of a (gzipped) JSON Lines file, parsed (``None`` if there is none)."""
    try:
        opener = gzip.open if p.name.lower().endswith(".gz") else open
        with opener(p, "rt", encoding="utf-8") as f:  # type: ignore[operator]
            for line in f:
                if line.strip():
                    return json.loads(line)
    except FileNotFoundError:
        raise FormatError("file not found", path=p) from None
    except (OSError, EOFError, gzip.BadGzipFile) as e:
        raise FormatError(f"corrupt or truncated gzip data ({e})", path=p) from None
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text ({e.reason})", path=p) from None
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg} at line 1 column {e.colno})", path=p) from None
    return None


def _rxr_kind(first: Any, p: Path) -> str | None:
    """``"rxr"`` for an RxR guide record; an error for an RxR follower record; else ``None``."""
    if not isinstance(first, dict):
        return None
    if "demonstration_id" in first and "instruction_id" in first:
        raise unsupported_format(p, "an RxR follower annotation file", "read the guide file rxr_<split>_guide.jsonl.gz instead")
    if "instruction_id" in first and "language" in first and ("path" in first or "scan" in first):
        return "rxr"
    return None


def _is_bbox_value(v: Any) -> bool:
    """A box-file value: ``{objId: {..., "visible_pos": ...}}`` (or an empty object)."""
    return isinstance(v, dict) and all(isinstance(o, dict) and "visible_pos" in o for o in v.values())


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
        if data.get("format") == "lingonav.scene":
            return "lingonav_scene"
        if data.get("format") == "lingonav.dataset":
            return "lingonav_dataset"
        if "episodes" in data:
            return habitat_kind(data, p)
        values = list(data.values())
        first = values[0] if values else None
        if isinstance(first, dict) and ("locations" in first or "forward_steps" in first) and "actions" in first:
            raise unsupported_format(p, "a VLN-CE ground-truth actions file (<split>_gt.json.gz)", "read the episode file <split>.json.gz instead")
        if len(data) == 1 and isinstance(first, dict):
            return "reverie_bboxes"  # one <scan>_<viewpoint>.json
        if values and all(_is_bbox_value(v) for v in values[:20]) and all("_" in k for k in list(data)[:20]):
            return "reverie_bboxes"  # the merged BBoxes.json, keyed "<scan>_<viewpoint>"
        raise FormatError("a JSON object that is neither Habitat / VLN-CE episodes nor a REVERIE box file", path=p)
    if isinstance(data, list) and not data and p.name.upper().startswith(("R2R_", "REVERIE_")):
        return "reverie" if p.name.upper().startswith("REVERIE_") else "r2r"  # an empty split file, told by its name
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
    rxr = _rxr_kind(first, p)
    if rxr is not None:
        return rxr
    if "path_id" in first or "scan" in first:
        return "r2r"
    raise FormatError("cannot tell the format of this array (no 'image_id', 'instr_id', 'objId', 'task' or 'path_id')", path=p, record=0)


def detect_kind(path: str | PathLike[str]) -> str:
    """Which of :data:`KINDS` the file (or directory) at ``path`` is, from its name and content."""
    p = Path(path)
    if p.is_dir() and (p / "dataset.json").exists():
        return "lingonav_dataset"
    if p.is_dir() and ((p / "metrics.json").exists() or (p / "trajectories.jsonl").exists()):
        return "lingonav_run"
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
    if name.endswith("_pose_trace.npz"):
        raise unsupported_format(p, "an RxR pose trace", "lingonav reads the pose-free guide annotations rxr_<split>_guide.jsonl.gz")
    if name.endswith("_text_features.npz"):
        raise unsupported_format(p, "an RxR BERT text-feature file", "lingonav reads the guide annotations rxr_<split>_guide.jsonl.gz")
    if name.endswith((".jsonl", ".jsonl.gz")):
        return _rxr_kind(_peek_first_jsonl(p), p) or "lingonav_episodes"
    return _kind_of_json(_peek_json(p), p)


def _has_reverie_instr_ids(data: Any) -> bool:
    """True when the first result's ``instr_id`` is REVERIE's official ``"<path_id>_<objId>_<k>"``.

    R2R ids have two parts; a results file with three-part ids is a REVERIE one even
    without ``predObjId`` (navigation-only submissions).
    """
    first = data[0] if isinstance(data, list) and data else None
    iid = first.get("instr_id") if isinstance(first, dict) else None
    if not isinstance(iid, str):
        return False
    parts = iid.split("_")
    return len(parts) == 3 and all(q.lstrip("-").isdigit() for q in parts)


def _load_box_file(p: Path) -> Any:
    """One REVERIE box file: a per-viewpoint ``<scan>_<viewpoint>.json`` or the merged ``BBoxes.json``."""
    from lingonav.datasets.formats import duet, reverie

    data = _peek_json(p)
    stem = p.name.removesuffix(".gz").removesuffix(".json")
    if isinstance(data, dict) and len(data) == 1:
        vp = next(iter(data))
        if stem.endswith("_" + vp) and len(stem) > len(vp) + 1:
            objs = reverie.ReverieObjects()
            objs.boxes[stem[: -len(vp) - 1]] = reverie.parse_bbox_file(data, source=str(p), viewpoint=vp)
            return objs
    return duet.parse_bboxes_json(data, source=str(p))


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
    if not d.is_dir():
        raise FormatError("no such directory of connectivity files" if not d.exists() else "not a directory",
                          path=d, field="--connectivity")
    wanted = sorted({s for s in scans if (d / f"{s}_connectivity.json").exists()})
    return load_connectivity_dir(d, wanted) if wanted else {}


def _check_results_in_graphs(res: Sequence[Any], connectivity: str | PathLike[str], source: str) -> int:
    """Every viewpoint of every result trajectory is in one of the graphs of ``connectivity``; returns the count checked."""
    from lingonav.datasets.formats.mp3d import load_connectivity_dir

    d = Path(connectivity)
    if not d.is_dir():
        raise FormatError("no such directory of connectivity files" if not d.exists() else "not a directory",
                          path=d, field="--connectivity")
    known: set[str] = set()
    for g in load_connectivity_dir(d).values():
        known.update(g.node_ids)
    n = 0
    for k, r in enumerate(res):
        for t, step in enumerate(r.trajectory):
            vp = step[0] if isinstance(step, (tuple, list)) else step
            if vp not in known:
                raise FormatError(f"viewpoint {vp!r} is in none of the graphs of {d}", path=source, record=k,
                                  field=f"trajectory[{t}]")
            n += 1
    return n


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
        data = _peek_json(p)
        if kind == "r2r_results" and _has_reverie_instr_ids(data):
            kind = "reverie_results"  # navigation-only REVERIE results: official ids, no predObjId
        res: list[Any]
        if kind == "r2r_results":
            res = r2r.parse_r2r_results(data, source=str(p))
        else:
            res = reverie.parse_reverie_results(data, source=str(p))
        s["trajectories"] = len(res)
        if res:
            s["mean steps"] = round(sum(len(r.trajectory) for r in res) / len(res), 2)
        if connectivity is not None:
            s["viewpoints checked in the graphs"] = _check_results_in_graphs(res, connectivity, str(p))
        if kind == "reverie_results":
            short = sum(reverie.parse_reverie_instr_id(r.instr_id)[1] is None for r in res)
            s["official instr_ids (<path_id>_<objId>_<k>)"] = len(res) - short
            s["short instr_ids (<path_id>_<k>)"] = short
            s["with predObjId"] = sum(r.pred_obj_id is not None for r in res)
    elif kind == "reverie_bboxes":
        objs = _load_box_file(p) if p.is_file() else reverie.load_bboxes(p, skip_bad=skip_bad, skipped=sk)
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
    elif kind == "habitat_objectnav":
        onav = habitat.load_habitat_objectnav(p, skip_bad=skip_bad, skipped=sk)
        s["episodes"] = len(onav.episodes)
        s["scenes"] = len({e.scene_id for e in onav.episodes})
        s["categories"] = len(onav.categories)
        s["goal objects"] = sum(len(g) for g in onav.goals_by_category.values())
        if onav.episodes:
            s["mean geodesic distance (m)"] = round(sum(e.geodesic_distance for e in onav.episodes) / len(onav.episodes), 2)
    elif kind == "vlnce":
        from lingonav.datasets.formats.vlnce import load_vlnce_episodes

        vce = load_vlnce_episodes(p, skip_bad=skip_bad, skipped=sk)
        s["episodes"] = len(vce.episodes)
        s["scenes"] = len({e.scene_id for e in vce.episodes})
        s["trajectories"] = len({e.trajectory_id for e in vce.episodes if e.trajectory_id is not None})
        if vce.word_list is not None:
            s["vocabulary"] = len(vce.word_list)
        if vce.languages:
            s["languages"] = ", ".join(f"{k}: {n}" for k, n in vce.languages.items())
        if vce.episodes:
            s["mean geodesic distance (m)"] = round(sum(e.geodesic_distance for e in vce.episodes) / len(vce.episodes), 2)
    elif kind == "rxr":
        from lingonav.datasets.formats.rxr import load_rxr_guide

        reps: list[Any] = load_rxr_guide(p, skip_bad=skip_bad, skipped=sk)
        graphs = _graphs_for((e.scan for e in reps), connectivity)
        if graphs is not None:
            reps = check_paths_in_graphs(reps, graphs, source=str(p), skip_bad=skip_bad, skipped=sk)
        s["instructions"] = len(reps)
        s["paths"] = len({e.path_id for e in reps})
        s["scans"] = len({e.scan for e in reps})
        langs: dict[str, int] = {}
        for e in reps:
            langs[e.language] = langs.get(e.language, 0) + 1
        s["languages"] = ", ".join(f"{k}: {n}" for k, n in sorted(langs.items()))
        if reps:
            s["mean path length (viewpoints)"] = round(sum(len(e.path) for e in reps) / len(reps), 2)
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
    elif kind == "lingonav_scene":
        from lingonav.world.io import load_scene

        scene = load_scene(p)  # every field and the semantic checks (ids, references, extents, room types)
        s.update({k: v for k, v in scene.summary().items() if k != "room_types"})
        s["room types"] = ", ".join(f"{t}: {n}" for t, n in sorted(scene.summary()["room_types"].items()))
    elif kind == "lingonav_dataset":
        from lingonav.datasets.validate import check_dataset

        s.update(check_dataset(p.parent if p.is_file() else p))
    elif kind == "lingonav_run":
        from lingonav.datasets.validate import check_run_dir

        s.update(check_run_dir(p))
    else:
        from lingonav.datasets.episodes import read_episodes_counted

        errs: list[FormatError] = []
        leps, n_bad = read_episodes_counted(p, skip_bad=skip_bad, errors=errs)
        for e in errs:
            sk.add(e)
        root = p.parent.parent
        if (root / "dataset.json").exists() and (root / "scenes").is_dir():
            from lingonav.datasets.generate import Dataset
            from lingonav.datasets.validate import check_episodes_in_scenes

            ds = Dataset(root)  # the dataset this file belongs to: check every episode against its scene
            check_episodes_in_scenes(leps, ds.scenes_for(leps), path=p)
            s["checked against the scenes of"] = str(root)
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
