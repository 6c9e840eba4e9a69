"""Export lingonav worlds and episodes in the real formats, so R2R / REVERIE / Habitat codebases train on them.

``export_dataset(scenes, episodes, out)`` writes::

    out/connectivity/<scan>_connectivity.json   MP3D graphs (+ scans.txt)
    out/R2R_<split>.json                        VLN episodes
    out/REVERIE_<split>.json                    ObjectNav episodes
    out/BBoxes/<scan>_<viewpoint>.json          objects within 3 m of each viewpoint
    out/BBoxes.json                             the same boxes merged, keyed "<scan>_<viewpoint>" (DUET)
    out/<R2R|REVERIE>_<split>_enc.json          with instr_encodings, when given an instruction_encoder
    out/img_features/<name>.tsv | .hdf5         36 view features per viewpoint
    out/habitat/pointnav/<split>/<split>.json.gz PointNav episodes
    out/export.json                             manifest (scan ids, counts, feature spec)

Splits. Every split the episodes carry is written, and for each exported task the
``train``, ``val_seen`` and ``val_unseen`` files always exist (an empty list where no episode
has that split), since DUET / HAMT / habitat-lab configurations name all three.
``lingonav data export --houses N`` samples them with :func:`sample_export_episodes`
(split rule in :func:`export_house_splits`); ``--dataset DIR`` keeps the dataset's own splits.

Ids. Scan ids are the scene ids without ``_`` (``house_000001`` -> ``house000001``) and
viewpoint ids are the graph's node ids without ``_`` (``house_000001_vp3`` ->
``house000001vp3``): REVERIE's tools split box-file names, and DUET splits ``"<scan>_<vp>"``
keys with ``scan, vp = key.split('_')``, so neither id may hold one. The episode files, box
files, feature keys and graphs all use the exported ids; :func:`restore_node_ids` maps
episodes read back to the scenes' node ids. Episode ids keep their lingonav form, and each
record's ``lingonav`` key holds what the formats have no field for, so reading the export
back gives the source episodes (see the tests).

Connectivity: identity-rotation poses at the viewpoint positions, ``included`` true,
``unobstructed`` = the graph's edges, ``visible`` = a clear line of sight through the
occupancy grid (walls block; furniture does not), ``height`` = the camera height.

Object boxes: a viewpoint lists the objects :func:`lingonav.world.visibility.object_visibility`
finds within 3 m (REVERIE's radius); ``visible_pos`` / ``bbox2d`` are the views of the
640 x 480, 60 degree vertical-FOV panorama onto which the object's box corners project
(a geometric projection with no occlusion inside the view; an object seen at the viewpoint
but outside every view's frustum gets the nearest view and the full frame).

Features (``features=``): ``"render"`` (default) renders the 36 views with lingonav's
raycaster at 16 x 12 pixels and pools them to a 4 x 3 grid of mean RGB (36 values, 0-1) and
mean depth / far (12 values): 48 numbers per view; ``"zeros"``; a ``(N, 36, D)`` array per
scene (``{scene_id: array}``); or a callable ``f(scene, graph) -> (N, 36, D)``.
``feature_dim`` zero-pads to a codebase's fixed size (2048 for ResNet-152 TSV readers).

Habitat: the PointNav files are habitat-lab ``PointNav-v1`` episode files (every record has
exactly the fields of habitat-lab's ``NavigationEpisode``, so ``PointNavDatasetV1`` loads
them), but **there is no scene asset**: ``scene_id`` is the lingonav scene id
(``house_000001``), and no ``.glb`` mesh or ``.navmesh`` is written, so habitat-sim cannot
load the scene. Use them to read the episodes (starts, goals, geodesic distances) or with
assets you build yourself under that name.

What a DUET / HAMT run still needs besides these files: ``_enc.json`` files (give an
``instruction_encoder``), REVERIE object features (``obj_ft_file``) for DUET's object branch,
and, since DUET computes its angle features on the hard-coded Matterport3D scan
``ZMojNkEp431``, that one connectivity file or a patched call.
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import replace
from os import PathLike
from pathlib import Path
from typing import Any, Literal, TypeVar, Union

import numpy as np

from lingonav.datasets.formats.duet import InstructionEncoder, write_bboxes_json, write_encoded_episodes
from lingonav.datasets.formats.features import write_hdf5, write_tsv
from lingonav.datasets.formats.habitat import habitat_from_pointnav, write_habitat_pointnav
from lingonav.datasets.formats.mp3d import write_connectivity
from lingonav.datasets.formats.r2r import r2r_from_vln_episodes, write_r2r_episodes
from lingonav.datasets.formats.reverie import (
    REVERIE_VISIBLE_DISTANCE,
    ObjectBox,
    ReverieObjects,
    reverie_from_objectnav_episodes,
    write_bboxes,
    write_reverie_episodes,
)
from lingonav.datasets.formats.views import IMAGE_HEIGHT, IMAGE_WIDTH, NUM_VIEWS, VFOV_DEG, view_angles, view_index
from lingonav.errors import OptionError, OutputError
from lingonav.tasks.episode import Episode, ObjectNavEpisode, PointNavEpisode, VLNEpisode
from lingonav.world.navgraph import NavGraph
from lingonav.world.scene import Scene
from lingonav.world.visibility import object_visibility, segment_clear

FeatureSource = Union[str, Mapping[str, np.ndarray], Callable[[Scene, NavGraph], np.ndarray]]
#: Size of the rendered views and of the pooling grid of ``features="render"``.
RENDER_SIZE = (16, 12)
POOL_GRID = (4, 3)
RENDER_FEATURE_DIM = 4 * POOL_GRID[0] * POOL_GRID[1]
#: Splits whose files every exported task always gets (empty where no episode has them).
EXPORT_SPLITS = ("train", "val_seen", "val_unseen")
#: Tasks with a real format (RoomNav has none).
EXPORT_TASKS = ("vln", "objectnav", "pointnav")
E = TypeVar("E", bound=Episode)


def export_scan_id(scene_id: str) -> str:
    """The scan id a scene is exported under: its id without ``_``."""
    sid = scene_id.replace("_", "")
    if not sid:
        raise OptionError("scene_id", f"{scene_id!r} has no characters left for a scan id")
    return sid


def export_viewpoint_id(node_id: str) -> str:
    """The viewpoint id a graph node is exported under: its id without ``_``."""
    vp = str(node_id).replace("_", "")
    if not vp:
        raise OptionError("scenes", f"node id {node_id!r} has no characters left for a viewpoint id")
    return vp


def viewpoint_map(scene: Scene) -> dict[str, str]:
    """``{node id: exported viewpoint id}`` of a scene's graph (unique, or an error)."""
    m = {n: export_viewpoint_id(n) for n in _graph(scene).node_ids}
    if len(set(m.values())) != len(m):
        raise OptionError("scenes", f"scene {scene.id!r}: two node ids give the same viewpoint id once '_' is removed")
    return m


def exported_graph(scene: Scene) -> NavGraph:
    """The scene's graph with the exported viewpoint ids (same order, positions and edges)."""
    g = _graph(scene)
    m = viewpoint_map(scene)
    edges = [(int(i), int(j)) for i, j in g.edge_list()]
    return NavGraph([m[n] for n in g.node_ids], g.positions, edges, g.edge_weights(), node_rooms=g.node_rooms, meta=g.meta)


def _rename_nodes(e: E, m: Mapping[str, str], what: str) -> E:
    def one(n: str) -> str:
        try:
            return m[n]
        except KeyError:
            raise OptionError("episodes", f"episode {e.episode_id!r} names viewpoint {n!r}, which is not in {what}") from None

    if isinstance(e, ObjectNavEpisode):
        return replace(e, start_node=one(e.start_node), path=[one(n) for n in e.path], goal_nodes=[one(n) for n in e.goal_nodes])  # type: ignore[return-value]
    if isinstance(e, VLNEpisode):
        return replace(e, start_node=one(e.start_node), path=[one(n) for n in e.path])  # type: ignore[return-value]
    return e


def restore_node_ids(episodes: Iterable[E], scenes: Mapping[str, Scene]) -> list[E]:
    """Graph episodes read back from an export with the scenes' own node ids again.

    An episode's ``scene_id`` may be the lingonav scene id (records with lingonav's key) or
    the exported scan id; episodes without graph nodes pass through unchanged.
    """
    by_scan = {export_scan_id(sid): sid for sid in scenes}
    inverse: dict[str, dict[str, str]] = {}
    out = []
    for e in episodes:
        sid = e.scene_id if e.scene_id in scenes else by_scan.get(e.scene_id)
        if sid is None:
            raise OptionError("scenes", f"episode {e.episode_id!r} is of scene {e.scene_id!r}, which is not given")
        if sid not in inverse:
            inverse[sid] = {vp: n for n, vp in viewpoint_map(scenes[sid]).items()}
        out.append(_rename_nodes(e, inverse[sid], f"the export of {sid}"))
    return out


def export_house_splits(n_houses: int) -> dict[str, list[int]]:
    """House indices per split for ``lingonav data export --houses N``.

    The rule: the last ``max(1, round(N / 5))`` houses are *unseen* (none when ``N == 1``)
    and give the ``val_unseen`` episodes; the other houses give ``train`` episodes and,
    sampled with other seeds, ``val_seen`` episodes (seen houses, new episodes), as
    ``lingonav dataset generate`` splits. ``val_seen`` lists the train houses.
    """
    if n_houses < 1:
        raise OptionError("--houses", f"must be >= 1, got {n_houses}")
    n_unseen = 0 if n_houses == 1 else max(1, round(n_houses / 5))
    train = list(range(n_houses - n_unseen))
    return {"train": train, "val_seen": list(train), "val_unseen": list(range(n_houses - n_unseen, n_houses))}


def sample_export_episodes(
    scenes: Sequence[Scene], per_house: int, *, seed: int, tasks: Sequence[str] = EXPORT_TASKS
) -> list[Episode]:
    """Episodes of ``tasks`` in ``scenes`` (house order) split by :func:`export_house_splits`.

    Per house: ``per_house`` train episodes (task ``t``'s seed ``(seed + k) * 10 + t`` for
    house ``k``), ``max(1, per_house // 5)`` val_seen episodes (ids end in ``_vs``) in the train
    houses, ``per_house`` val_unseen episodes in the unseen houses; the val seeds are
    :func:`lingonav.datasets.generate.derived_seed` of ``("export", seed, task, scene, split)``.
    """
    from lingonav.datasets.generate import derived_seed, sample_episodes

    if per_house < 1:
        raise OptionError("--episodes", f"must be >= 1, got {per_house}")
    splits = export_house_splits(len(scenes))
    out: list[Episode] = []
    for t, task in enumerate(tasks):
        for k in splits["train"]:
            out += sample_episodes(task, scenes[k], per_house, seed=(seed + k) * 10 + t, split="train")
        for k in splits["val_seen"]:
            vs = sample_episodes(task, scenes[k], max(1, per_house // 5), seed=derived_seed("export", seed, task, scenes[k].id, "val_seen"), split="val_seen")
            for e in vs:
                e.episode_id += "_vs"
            out += vs
        for k in splits["val_unseen"]:
            out += sample_episodes(task, scenes[k], per_house, seed=derived_seed("export", seed, task, scenes[k].id, "val_unseen"), split="val_unseen")
    return out


def _graph(scene: Scene) -> NavGraph:
    if scene.navgraph is None:
        raise OptionError("scenes", f"scene {scene.id!r} has no navigation graph to export")
    return scene.navgraph


def line_of_sight(scene: Scene, graph: NavGraph) -> np.ndarray:
    """``(N, N)`` bool: viewpoint ``j`` is in clear view of ``i`` (no wall between; the diagonal is true)."""
    xy = graph.positions[:, :2]
    n = len(xy)
    i, j = np.triu_indices(n, 1)
    vis = np.eye(n, dtype=bool)
    if len(i):
        clear = np.concatenate([segment_clear(scene, xy[i[s : s + 4096]], xy[j[s : s + 4096]]) for s in range(0, len(i), 4096)])
        vis[i, j] = clear
        vis[j, i] = clear
    return vis


def _camera_basis(heading: float, elevation: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sh, ch, se, ce = math.sin(heading), math.cos(heading), math.sin(elevation), math.cos(elevation)
    forward = np.array([sh * ce, ch * ce, se])
    right = np.array([ch, -sh, 0.0])
    up = np.array([-sh * se, -ch * se, ce])
    return forward, right, up


def object_boxes(scene: Scene, graph: NavGraph, max_distance: float = REVERIE_VISIBLE_DISTANCE) -> dict[str, dict[int, ObjectBox]]:
    """REVERIE box entries of every viewpoint: the objects it sees and their boxes per view."""
    visible, _ = object_visibility(scene, max_distance)
    heads, elevs = view_angles()
    fy = (IMAGE_HEIGHT / 2) / math.tan(math.radians(VFOV_DEG) / 2)
    fx = fy  # square pixels
    bases = [_camera_basis(float(h), float(e)) for h, e in zip(heads, elevs)]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float) / 2
    out: dict[str, dict[int, ObjectBox]] = {}
    for v, vp in enumerate(graph.node_ids):
        cam = graph.positions[v]
        boxes: dict[int, ObjectBox] = {}
        for k in np.flatnonzero(visible[v]):
            obj = scene.objects[int(k)]
            corners = np.asarray(obj.position, dtype=float) + signs * np.asarray(obj.size, dtype=float)
            d = corners - cam
            pos: list[int] = []
            bb: list[list[float]] = []
            for ix, (f, r, u) in enumerate(bases):
                z = d @ f
                front = z > 0.05
                if not front.any():
                    continue
                px = IMAGE_WIDTH / 2 + fx * (d[front] @ r) / z[front]
                py = IMAGE_HEIGHT / 2 - fy * (d[front] @ u) / z[front]
                x0, x1 = max(0.0, float(px.min())), min(float(IMAGE_WIDTH), float(px.max()))
                y0, y1 = max(0.0, float(py.min())), min(float(IMAGE_HEIGHT), float(py.max()))
                if x1 - x0 >= 1 and y1 - y0 >= 1:
                    pos.append(ix)
                    bb.append([int(x0), int(y0), int(round(x1 - x0)), int(round(y1 - y0))])
            if not pos:
                c = np.asarray(obj.position, dtype=float) - cam
                ix = int(view_index(math.atan2(c[0], c[1]), math.atan2(c[2], math.hypot(c[0], c[1]))))
                pos, bb = [ix], [[0, 0, IMAGE_WIDTH, IMAGE_HEIGHT]]
            boxes[int(obj.id)] = ObjectBox(obj.name.replace(" ", "#"), pos, bb)
        out[vp] = boxes
    return out


def render_view_features(scene: Scene, graph: NavGraph) -> np.ndarray:
    """``(N, 36, 48)`` float32: pooled RGB and depth of the 36 rendered views of each viewpoint."""
    from lingonav.sim.render import RenderConfig, Renderer

    w, h = RENDER_SIZE
    gw, gh = POOL_GRID
    hfov = math.degrees(2 * math.atan(math.tan(math.radians(VFOV_DEG) / 2) * w / h))
    cam_h = float(np.median(graph.positions[:, 2]))
    if not 0.0 < cam_h < scene.wall_height:
        cam_h = 1.25
    cfg = RenderConfig(width=w, height=h, hfov_deg=hfov, camera_height=cam_h, outputs=("rgb", "depth"))
    r = Renderer(scene, cfg)
    pano = r.render_panorama(graph.positions[:, :2], np.zeros(len(graph)), NUM_VIEWS)
    n = len(graph)
    rgb = pano["rgb"].astype(np.float32).reshape(n, NUM_VIEWS, gh, h // gh, gw, w // gw, 3).mean(axis=(3, 5)) / 255.0
    depth = pano["depth"].astype(np.float32).reshape(n, NUM_VIEWS, gh, h // gh, gw, w // gw).mean(axis=(3, 5)) / cfg.far
    return np.concatenate([rgb.reshape(n, NUM_VIEWS, -1), depth.reshape(n, NUM_VIEWS, -1)], axis=2).astype(np.float32)


def scene_features(scene: Scene, features: FeatureSource, feature_dim: int | None = None) -> np.ndarray:
    """The ``(N, 36, D)`` features of one scene's viewpoints from ``features`` (see the module docstring)."""
    g = _graph(scene)
    n = len(g)
    if isinstance(features, str):
        if features == "render":
            arr = render_view_features(scene, g)
        elif features == "zeros":
            arr = np.zeros((n, NUM_VIEWS, feature_dim or RENDER_FEATURE_DIM), dtype=np.float32)
        else:
            raise OptionError("features", f"unknown {features!r}; use 'render', 'zeros', arrays or a callable")
    elif callable(features):
        arr = np.asarray(features(scene, g), dtype=np.float32)
    else:
        if scene.id not in features:
            raise OptionError("features", f"no array for scene {scene.id!r}")
        arr = np.asarray(features[scene.id], dtype=np.float32)
    if arr.ndim != 3 or arr.shape[:2] != (n, NUM_VIEWS):
        raise OptionError("features", f"scene {scene.id!r}: expected shape ({n}, {NUM_VIEWS}, D), got {arr.shape}")
    if feature_dim is not None:
        if feature_dim < arr.shape[2]:
            raise OptionError("feature_dim", f"{feature_dim} is smaller than the features' {arr.shape[2]}")
        arr = np.concatenate([arr, np.zeros((n, NUM_VIEWS, feature_dim - arr.shape[2]), dtype=np.float32)], axis=2)
    return arr


def export_dataset(
    scenes: Mapping[str, Scene],
    episodes: Sequence[Episode],
    out: str | PathLike[str],
    *,
    features: FeatureSource | None = "render",
    feature_dim: int | None = None,
    feature_format: Literal["tsv", "hdf5"] = "tsv",
    feature_name: str = "lingonav-views",
    instruction_encoder: InstructionEncoder | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Write ``scenes`` and ``episodes`` in the MP3D / R2R / REVERIE / Habitat formats under ``out``.

    VLN episodes go to ``R2R_<split>.json``, ObjectNav to ``REVERIE_<split>.json``, PointNav to
    Habitat files; RoomNav has no real-world format and is counted as not exported. Each
    exported task gets files for :data:`EXPORT_SPLITS` at least. ``features=None`` writes no
    feature file. ``instruction_encoder`` (text -> token ids) also writes the ``_enc.json``
    files DUET / HAMT read. Returns the manifest (also ``out/export.json``); its ``"replaced"``
    lists what an earlier export in ``out`` left that was removed first.

    An export never mixes with another: an earlier lingonav export in ``out`` (it has
    ``export.json``) is removed before writing (a smaller export would otherwise leave the
    bigger one's scans, splits and features beside it, and readers glob them). A non-empty
    ``out`` that is not an export is refused (:class:`~lingonav.errors.OutputError`) unless
    ``force``, which writes into it and leaves its other files alone.
    """
    if feature_format not in ("tsv", "hdf5"):
        raise OptionError("feature_format", f"unknown {feature_format!r}; use 'tsv' or 'hdf5'")
    from lingonav.outdir import check_output_dir, lock_dir

    root = check_output_dir(out)
    _refuse_foreign(root, force=force)  # before the lock file is made: a refused folder is left as it was
    with lock_dir(root):
        _refuse_foreign(root, force=force)
        replaced = _clear_earlier_export(root)
        manifest = _export_locked(scenes, episodes, root, features=features, feature_dim=feature_dim,
                                  feature_format=feature_format, feature_name=feature_name,
                                  instruction_encoder=instruction_encoder)
        manifest["replaced"] = replaced
        (root / "export.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return manifest


#: What an export writes under its root (files and folders); an earlier export's are removed first.
EXPORT_OWNED = ("connectivity", "BBoxes", "BBoxes.json", "img_features", "habitat", "export.json")
EXPORT_OWNED_GLOBS = ("R2R_*.json", "REVERIE_*.json")


def _refuse_foreign(root: Path, *, force: bool) -> None:
    from lingonav.outdir import LOCK_FILE

    others = sorted(p.name for p in root.iterdir() if p.name != LOCK_FILE)
    if others and not force and not (root / "export.json").is_file():
        shown = ", ".join(others[:5]) + (f" and {len(others) - 5} more" if len(others) > 5 else "")
        raise OutputError(root, f"is not empty and holds no earlier lingonav export ({shown})",
                          hint="give --out an empty or new directory, or add --force to write into it anyway")


def _clear_earlier_export(root: Path) -> list[str]:
    import shutil

    if not (root / "export.json").is_file():
        return []
    removed: list[str] = []
    for p in sorted({*(root / n for n in EXPORT_OWNED), *(q for g in EXPORT_OWNED_GLOBS for q in root.glob(g))}):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
            removed.append(p.name + "/")
        elif p.exists() or p.is_symlink():
            p.unlink()
            removed.append(p.name)
    return removed


def _export_locked(
    scenes: Mapping[str, Scene],
    episodes: Sequence[Episode],
    root: Path,
    *,
    features: FeatureSource | None,
    feature_dim: int | None,
    feature_format: Literal["tsv", "hdf5"],
    feature_name: str,
    instruction_encoder: InstructionEncoder | None,
) -> dict[str, Any]:
    scan_of = {sid: export_scan_id(sid) for sid in sorted(scenes)}
    if len(set(scan_of.values())) != len(scan_of):
        raise OptionError("scenes", "two scene ids give the same scan id once '_' is removed")
    vp_of = {sid: viewpoint_map(scenes[sid]) for sid in sorted(scenes)}
    conn = root / "connectivity"
    objects = ReverieObjects()
    feature_rows: list[tuple[str, str, np.ndarray]] = []
    dim = None
    for sid in sorted(scenes):
        scene = scenes[sid]
        g = exported_graph(scene)
        write_connectivity(g, conn / f"{scan_of[sid]}_connectivity.json", visible=line_of_sight(scene, g))
        objects.boxes[scan_of[sid]] = object_boxes(scene, g)
        if features is not None:
            arr = scene_features(scene, features, feature_dim)
            dim = arr.shape[2]
            feature_rows += [(scan_of[sid], vp, arr[i]) for i, vp in enumerate(g.node_ids)]
    (conn / "scans.txt").write_text("".join(f"{scan_of[s]}\n" for s in sorted(scenes)), encoding="utf-8")
    write_bboxes(objects, root / "BBoxes")
    write_bboxes_json(objects, root / "BBoxes.json")

    by: dict[tuple[str, str], list[Episode]] = {}
    for e in episodes:
        if e.scene_id not in scenes:
            raise OptionError("episodes", f"episode {e.episode_id!r} names scene {e.scene_id!r}, which is not exported")
        by.setdefault((e.task, e.split), []).append(_rename_nodes(e, vp_of[e.scene_id], f"the graph of {e.scene_id}"))
    for task in {t for t, _ in by if t in EXPORT_TASKS}:
        for split in EXPORT_SPLITS:
            by.setdefault((task, split), [])
    files: dict[str, int] = {}
    skipped: dict[str, int] = {}
    next_pid = {"vln": 0, "objectnav": 0}
    for (task, split), eps in sorted(by.items()):
        recs: list[Any]
        if task == "vln":
            recs = r2r_from_vln_episodes([e for e in eps if isinstance(e, VLNEpisode)], first_path_id=next_pid["vln"], scan_of=scan_of)
            next_pid["vln"] += len(recs)
            name = f"R2R_{split}.json"
            write_r2r_episodes(recs, root / name)
        elif task == "objectnav":
            recs = reverie_from_objectnav_episodes(
                [e for e in eps if isinstance(e, ObjectNavEpisode)], first_path_id=next_pid["objectnav"], scan_of=scan_of
            )
            next_pid["objectnav"] += len(recs)
            name = f"REVERIE_{split}.json"
            write_reverie_episodes(recs, root / name)
        elif task == "pointnav":
            hab = habitat_from_pointnav([e for e in eps if isinstance(e, PointNavEpisode)])
            name = f"habitat/pointnav/{split}/{split}.json.gz"
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            write_habitat_pointnav(hab, root / name)
        else:
            skipped[f"{task}/{split}"] = len(eps)
            continue
        files[name] = len(eps)
        if instruction_encoder is not None and task in ("vln", "objectnav"):
            enc_name = name.removesuffix(".json") + "_enc.json"
            write_encoded_episodes([r.to_dict() for r in recs], root / enc_name, instruction_encoder)
            files[enc_name] = len(eps)
    feature_file = None
    if features is not None:
        suffix = "tsv" if feature_format == "tsv" else "hdf5"
        feature_file = f"img_features/{feature_name}.{suffix}"
        if feature_format == "tsv":
            write_tsv(root / feature_file, feature_rows)
        else:
            write_hdf5(root / feature_file, feature_rows)
    manifest = {
        "format": "lingonav.export",
        "version": 2,
        "scan_of": scan_of,
        "viewpoint_ids": "graph node id without '_' (restore_node_ids maps them back)",
        "episode_files": files,
        "not_exported": skipped,
        "features": None if feature_file is None else {
            "file": feature_file, "views": NUM_VIEWS, "dim": dim,
            "source": features if isinstance(features, str) else "user",
        },
        "viewpoints": sum(len(_graph(s)) for s in scenes.values()),
        "box_files": objects.num_viewpoints,
        "bboxes_json": "BBoxes.json",
        "habitat_scene_assets": None,
    }
    return manifest
