"""Saving and loading Scenes: JSON for the semantic part, compressed ``.npz`` for the grids.

``save_scene(scene, "out/house_000001.json")`` writes ``house_000001.json`` and
``house_000001.npz`` side by side. Both are byte-deterministic: JSON keys are written in a
fixed order and the ``.npz`` archive carries fixed timestamps, so the same Scene always
gives the same bytes.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import FormatError
from lingonav.world.navgraph import NavGraph
from lingonav.world.scene import Door, Room, Scene, SceneObject

FORMAT_NAME = "lingonav.scene"
FORMAT_VERSION = 1
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def write_npz(path: str | PathLike[str], arrays: dict[str, np.ndarray]) -> None:
    """``np.savez_compressed`` with fixed timestamps and member order (reproducible bytes)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue(), compresslevel=6)


def read_npz(path: str | PathLike[str], required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Read an ``.npz`` archive into a dict, raising :class:`FormatError` naming the file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise FormatError("grid file not found", path=path, hint="keep the .npz beside its .json") from None
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise FormatError(f"corrupt or truncated grid archive ({e})", path=path) from None
    for k in required:
        if k not in out:
            raise FormatError("missing array", path=path, field=k)
    return out


def scene_to_dict(scene: Scene, grids_file: str) -> dict[str, Any]:
    """The JSON-ready semantic part of a Scene (grids live in ``grids_file``)."""
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "id": scene.id,
        "kind": scene.kind,
        "resolution": scene.resolution,
        "origin": list(scene.origin),
        "shape": list(scene.shape),
        "wall_height": scene.wall_height,
        "grids": grids_file,
        "rooms": [
            {"id": r.id, "type": r.type, "name": r.name, "floor": r.floor, "polygon": r.polygon} for r in scene.rooms
        ],
        "doors": [{"id": d.id, "rooms": list(d.rooms), "p0": list(d.p0), "p1": list(d.p1)} for d in scene.doors],
        "objects": [
            {
                "id": o.id,
                "name": o.name,
                "category": o.category,
                "position": list(o.position),
                "size": list(o.size),
                "room": o.room,
                "color": list(o.color),
            }
            for o in scene.objects
        ],
        "navgraph": None if scene.navgraph is None else scene.navgraph.to_dict(),
        "meta": scene.meta,
    }


def save_scene(scene: Scene, path: str | PathLike[str]) -> Path:
    """Write ``scene`` to ``path`` (``.json``) and its grids to the sibling ``.npz``.

    Returns the path of the JSON file.
    """
    p = Path(path)
    if p.suffix != ".json":
        p = p / f"{scene.id}.json" if p.is_dir() else p.with_suffix(".json")
    p.parent.mkdir(parents=True, exist_ok=True)
    npz = p.with_suffix(".npz")
    write_npz(npz, {"occupancy": scene.occupancy.astype(np.uint8), "room_ids": scene.room_ids.astype(np.int16)})
    text = json.dumps(scene_to_dict(scene, npz.name), indent=None, separators=(",", ":"), sort_keys=False)
    p.write_text(text + "\n", encoding="utf-8")
    return p


def _field(d: dict[str, Any], key: str, path: Path, record: int | None = None, where: str = "") -> Any:
    if not isinstance(d, dict) or key not in d:
        raise FormatError("missing field", path=path, record=record, field=f"{where}{key}")
    return d[key]


def _numbers(v: Any, n: int, path: Path, field: str, record: int | None = None) -> tuple[float, ...]:
    """``n`` finite numbers (a list of them), or a :class:`FormatError` naming the field."""
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise FormatError(f"expected a list of {n} numbers, got {_short(v)}", path=path, record=record, field=field)
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise FormatError(f"expected numbers, got {_short(x)}", path=path, record=record, field=field)
        if not math.isfinite(x) or abs(x) > MAX_COORDINATE:
            raise FormatError(f"expected finite numbers within +-{MAX_COORDINATE:g}, got {x!r}", path=path, record=record, field=field)
        out.append(float(x))
    return tuple(out)


def _number(v: Any, path: Path, field: str, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
            record: int | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise FormatError(f"expected a finite number, got {_short(v)}", path=path, record=record, field=field)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise FormatError(f"must be {'above' if lo_open else 'at least'} {lo:g}, got {v!r}", path=path, record=record, field=field)
    if hi is not None and v > hi:
        raise FormatError(f"must be at most {hi:g}, got {v!r}", path=path, record=record, field=field)
    return float(v)


def _integer(v: Any, path: Path, field: str, record: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            return int(v)
        raise FormatError(f"expected an integer, got {_short(v)}", path=path, record=record, field=field)
    return int(v)


def _list(d: dict[str, Any], key: str, path: Path) -> list[Any]:
    v = _field(d, key, path)
    if not isinstance(v, list):
        raise FormatError(f"expected a list, got {_short(v)}", path=path, field=key)
    return v


def _short(v: Any) -> str:
    text = json.dumps(v) if isinstance(v, (dict, list, str, int, float, bool, type(None))) else repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


#: Largest coordinate (metres) a scene may use; anything beyond is a corrupt file, not a house.
MAX_COORDINATE = 1e6
#: Coarsest grid a scene may have, metres per cell.
MAX_RESOLUTION = 100.0


def load_scene(path: str | PathLike[str], *, check: bool = True) -> Scene:
    """Load a Scene written by :func:`save_scene`.

    Every field is read with its type and range (finite numbers, positive resolution, ids
    unique, references resolving); with ``check`` the semantic checks of :func:`check_scene`
    run as well.

    Raises:
        FormatError: naming the file, record and field for a missing file, truncated or
            corrupt JSON or grids, an unknown format version or a malformed record.
    """
    p = Path(path)
    if p.is_dir():
        raise FormatError("is a directory, expected a scene .json file", path=p)
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormatError("scene file not found", path=p) from None
    except json.JSONDecodeError as e:
        raise FormatError(f"corrupt or truncated JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text ({e.reason})", path=p) from None
    if not isinstance(d, dict) or d.get("format") != FORMAT_NAME:
        raise FormatError(f"not a lingonav scene (expected \"format\": \"{FORMAT_NAME}\")", path=p, field="format")
    version = d.get("version")
    if version != FORMAT_VERSION:
        raise FormatError(
            f"unknown format version {version!r}; this lingonav reads version {FORMAT_VERSION}",
            path=p,
            field="version",
            hint="upgrade lingonav or regenerate the scene",
        )
    sid = _field(d, "id", p)
    if not isinstance(sid, str) or not sid:
        raise FormatError(f"expected a non-empty string, got {_short(sid)}", path=p, field="id")
    kind = d.get("kind", "house")
    if not isinstance(kind, str):
        raise FormatError(f"expected a string, got {_short(kind)}", path=p, field="kind")
    resolution = _number(_field(d, "resolution", p), p, "resolution", lo=0.0, lo_open=True, hi=MAX_RESOLUTION)
    origin = _numbers(_field(d, "origin", p), 2, p, "origin")
    wall_height = _number(d.get("wall_height", 2.5), p, "wall_height", lo=0.0, lo_open=True, hi=1000.0)
    shape_v = _field(d, "shape", p)
    if (not isinstance(shape_v, list) or len(shape_v) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= 100_000 for x in shape_v)):
        raise FormatError(f"expected [rows, cols] of non-negative integers, got {_short(shape_v)}", path=p, field="shape")
    shape = (int(shape_v[0]), int(shape_v[1]))
    grids_name = _field(d, "grids", p)
    if not isinstance(grids_name, str) or not grids_name or "/" in grids_name or "\\" in grids_name:
        raise FormatError(f"expected the file name of the .npz beside the scene, got {_short(grids_name)}", path=p, field="grids")
    grids = read_npz(p.parent / grids_name, required=("occupancy", "room_ids"))
    for k in ("occupancy", "room_ids"):
        if grids[k].shape != shape:
            raise FormatError(f"grid {k} has shape {grids[k].shape}, expected {shape}", path=p, field="shape")
        if grids[k].dtype.kind not in "iu":
            raise FormatError(f"grid {k} has dtype {grids[k].dtype}, expected integers", path=p.parent / grids_name, field=k)
    rooms: list[Room] = []
    for k, r in enumerate(_list(d, "rooms", p)):
        w = f"rooms[{k}]."
        poly = _field(r, "polygon", p, k, w)
        if not isinstance(poly, list) or len(poly) < 3:
            raise FormatError(f"expected at least 3 [x, y] vertices, got {_short(poly)}", path=p, record=k, field=w + "polygon")
        verts = [list(_numbers(v, 2, p, w + "polygon", k)) for v in poly]
        rtype, name = _field(r, "type", p, k, w), r.get("name", "")
        if not isinstance(rtype, str) or not isinstance(name, str):
            raise FormatError("expected strings", path=p, record=k, field=w + ("type" if not isinstance(rtype, str) else "name"))
        rooms.append(Room(_integer(_field(r, "id", p, k, w), p, w + "id", k), rtype, verts,
                          _integer(r.get("floor", 0), p, w + "floor", k), name))
    doors: list[Door] = []
    for k, x in enumerate(_list(d, "doors", p)):
        w = f"doors[{k}]."
        pair = _field(x, "rooms", p, k, w)
        if not isinstance(pair, list) or len(pair) != 2:
            raise FormatError(f"expected the ids of the 2 rooms it joins, got {_short(pair)}", path=p, record=k, field=w + "rooms")
        doors.append(Door(_integer(_field(x, "id", p, k, w), p, w + "id", k),
                          (_integer(pair[0], p, w + "rooms", k), _integer(pair[1], p, w + "rooms", k)),
                          _numbers(_field(x, "p0", p, k, w), 2, p, w + "p0", k),  # type: ignore[arg-type]
                          _numbers(_field(x, "p1", p, k, w), 2, p, w + "p1", k)))  # type: ignore[arg-type]
    objects: list[SceneObject] = []
    for k, o in enumerate(_list(d, "objects", p)):
        w = f"objects[{k}]."
        name, cat = _field(o, "name", p, k, w), _field(o, "category", p, k, w)
        if not isinstance(name, str) or not isinstance(cat, str):
            raise FormatError("expected strings", path=p, record=k, field=w + ("name" if not isinstance(name, str) else "category"))
        color = o.get("color", [128, 128, 128])
        if (not isinstance(color, list) or len(color) != 3
                or not all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= 255 for c in color)):
            raise FormatError(f"expected [r, g, b] integers 0..255, got {_short(color)}", path=p, record=k, field=w + "color")
        size = _numbers(_field(o, "size", p, k, w), 3, p, w + "size", k)
        if min(size) < 0:
            raise FormatError(f"sizes must not be negative, got {list(size)}", path=p, record=k, field=w + "size")
        objects.append(SceneObject(
            _integer(_field(o, "id", p, k, w), p, w + "id", k), name, cat,
            _numbers(_field(o, "position", p, k, w), 3, p, w + "position", k),  # type: ignore[arg-type]
            size,  # type: ignore[arg-type]
            _integer(_field(o, "room", p, k, w), p, w + "room", k),
            tuple(color),  # type: ignore[arg-type]
        ))
    ng = d.get("navgraph")
    navgraph = None if ng is None else _navgraph(ng, p)
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        raise FormatError(f"expected an object, got {_short(meta)}", path=p, field="meta")
    scene = Scene(
        id=sid,
        kind=kind,
        resolution=resolution,
        origin=(origin[0], origin[1]),
        occupancy=grids["occupancy"],
        room_ids=grids["room_ids"],
        rooms=rooms,
        doors=doors,
        objects=objects,
        navgraph=navgraph,
        wall_height=wall_height,
        meta=dict(meta),
    )
    if check:
        check_scene(scene, p)
    return scene


def _navgraph(ng: Any, p: Path) -> NavGraph:
    if not isinstance(ng, dict):
        raise FormatError(f"expected an object, got {_short(ng)}", path=p, field="navgraph")
    ids = _field(ng, "node_ids", p, where="navgraph.")
    if not isinstance(ids, list) or not all(isinstance(i, str) and i for i in ids):
        raise FormatError("expected a list of non-empty strings", path=p, field="navgraph.node_ids")
    seen: set[str] = set()
    for k, i in enumerate(ids):
        if i in seen:
            raise FormatError(f"duplicate node id {i!r}", path=p, record=k, field="navgraph.node_ids")
        seen.add(i)
    pos = _field(ng, "positions", p, where="navgraph.")
    if not isinstance(pos, list) or len(pos) != len(ids):
        raise FormatError(f"expected {len(ids)} [x, y, z] positions", path=p, field="navgraph.positions")
    for k, v in enumerate(pos):
        _numbers(v, 3, p, "navgraph.positions", k)
    edges = _field(ng, "edges", p, where="navgraph.")
    if not isinstance(edges, list):
        raise FormatError("expected a list of [i, j] index pairs", path=p, field="navgraph.edges")
    for k, e in enumerate(edges):
        if (not isinstance(e, list) or len(e) != 2
                or not all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < len(ids) for i in e)):
            raise FormatError(f"expected a pair of node indices 0..{len(ids) - 1}, got {_short(e)}", path=p, record=k,
                              field="navgraph.edges")
    weights = ng.get("weights")
    if weights is not None:
        if not isinstance(weights, list) or len(weights) != len(edges):
            raise FormatError(f"expected one weight per edge ({len(edges)})", path=p, field="navgraph.weights")
        for k, w in enumerate(weights):
            _number(w, p, "navgraph.weights", lo=0.0, record=k)
    rooms = ng.get("node_rooms")
    if rooms is not None and (not isinstance(rooms, list) or len(rooms) != len(ids)
                              or not all(isinstance(r, int) and not isinstance(r, bool) for r in rooms)):
        raise FormatError(f"expected one integer room id per node ({len(ids)})", path=p, field="navgraph.node_rooms")
    meta = ng.get("meta")
    if meta is not None and not isinstance(meta, dict):
        raise FormatError("expected an object", path=p, field="navgraph.meta")
    try:
        return NavGraph.from_dict(ng)
    except (ValueError, TypeError, KeyError, IndexError) as e:
        raise FormatError(f"malformed navigation graph ({e})", path=p, field="navgraph") from None


def check_scene(scene: Scene, path: str | PathLike[str] | None = None) -> Scene:
    """Semantic checks of a Scene (what a well-typed file can still get wrong); returns it.

    Room, door and object ids are unique; doors join two existing rooms; objects stand in an
    existing room (or ``-1``) and, on a gridded scene, within a metre of its extent; grid
    values are FREE / WALL / OBJECT / OUTSIDE and room ids of existing rooms (or ``-1``);
    navigation-graph nodes lie in existing rooms (or ``-1``) and, on a gridded scene, inside
    its extent; houses use the room types of :data:`lingonav.world.vocab.ROOM_TYPES`.

    Raises:
        FormatError: naming the file, the record (``rooms[3]``...) and the field.
    """
    from lingonav.world.vocab import ROOM_TYPES

    p = None if path is None else Path(path)
    room_ids: set[int] = set()
    for k, r in enumerate(scene.rooms):
        if r.id in room_ids:
            raise FormatError(f"duplicate room id {r.id}", path=p, record=k, field=f"rooms[{k}].id")
        if r.id < 0:
            raise FormatError(f"room ids must be >= 0 (-1 means no room), got {r.id}", path=p, record=k, field=f"rooms[{k}].id")
        room_ids.add(r.id)
        if scene.kind == "house" and r.type not in ROOM_TYPES:
            raise FormatError(f"unknown room type {r.type!r}", path=p, record=k, field=f"rooms[{k}].type",
                              hint=f"one of: {', '.join(ROOM_TYPES)}")
    seen: set[int] = set()
    for k, door in enumerate(scene.doors):
        if door.id in seen:
            raise FormatError(f"duplicate door id {door.id}", path=p, record=k, field=f"doors[{k}].id")
        seen.add(door.id)
        for rid in door.rooms:
            if rid not in room_ids:
                raise FormatError(f"door joins room {rid}, which does not exist", path=p, record=k, field=f"doors[{k}].rooms")
    gridded = scene.shape[0] > 0 and scene.shape[1] > 0
    x0, y0, x1, y1 = scene.extent
    margin = 1.0
    seen = set()
    for k, o in enumerate(scene.objects):
        if o.id in seen:
            raise FormatError(f"duplicate object id {o.id}", path=p, record=k, field=f"objects[{k}].id")
        seen.add(o.id)
        if o.room != -1 and o.room not in room_ids:
            raise FormatError(f"object stands in room {o.room}, which does not exist", path=p, record=k, field=f"objects[{k}].room")
        x, y = o.position[0], o.position[1]
        if gridded and not (x0 - margin <= x <= x1 + margin and y0 - margin <= y <= y1 + margin):
            raise FormatError(f"object position ({x:g}, {y:g}) is outside the scene ({x0:g}..{x1:g}, {y0:g}..{y1:g})",
                              path=p, record=k, field=f"objects[{k}].position")
    if gridded:
        occ = scene.occupancy
        bad = (occ < 0) | (occ > 3)
        if bad.any():
            r, c = (int(v) for v in np.argwhere(bad)[0])
            raise FormatError(f"occupancy value {int(occ[r, c])} at cell ({r}, {c}) is not 0..3 (free, wall, object, outside)",
                              path=p, field="occupancy")
        values = set(np.unique(scene.room_ids).tolist()) - room_ids - {-1}
        if values:
            raise FormatError(f"room_ids grid names room(s) {sorted(values)[:5]} that do not exist", path=p, field="room_ids")
    g = scene.navgraph
    if g is not None:
        nr = set(np.unique(g.node_rooms).tolist()) - room_ids - {-1} if len(g) else set()
        if nr and scene.rooms:
            raise FormatError(f"graph nodes lie in room(s) {sorted(nr)[:5]} that do not exist", path=p, field="navgraph.node_rooms")
        if gridded and len(g):
            xy = g.positions[:, :2]
            out = (xy[:, 0] < x0 - margin) | (xy[:, 0] > x1 + margin) | (xy[:, 1] < y0 - margin) | (xy[:, 1] > y1 + margin)
            if out.any():
                k = int(np.flatnonzero(out)[0])
                raise FormatError(f"node {g.node_ids[k]!r} at ({xy[k, 0]:g}, {xy[k, 1]:g}) is outside the scene",
                                  path=p, record=k, field="navgraph.positions")
    return scene
