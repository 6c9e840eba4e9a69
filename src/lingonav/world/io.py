"""Saving and loading Scenes: JSON for the semantic part, compressed ``.npz`` for the grids.

``save_scene(scene, "out/house_000001.json")`` writes ``house_000001.json`` and
``house_000001.npz`` side by side. Both are byte-deterministic: JSON keys are written in a
fixed order and the ``.npz`` archive carries fixed timestamps, so the same Scene always
gives the same bytes.
"""

from __future__ import annotations

import io
import json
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


def load_scene(path: str | PathLike[str]) -> Scene:
    """Load a Scene written by :func:`save_scene`.

    Raises:
        FormatError: naming the file and field for a missing file, truncated or corrupt JSON
            or grids, an unknown format version or a malformed record.
    """
    p = Path(path)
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
    grids = read_npz(p.parent / str(_field(d, "grids", p)), required=("occupancy", "room_ids"))
    shape = tuple(_field(d, "shape", p))
    for k in ("occupancy", "room_ids"):
        if grids[k].shape != shape:
            raise FormatError(f"grid {k} has shape {grids[k].shape}, expected {shape}", path=p, field="shape")
    try:
        rooms = [
            Room(int(r["id"]), str(r["type"]), [list(map(float, v)) for v in r["polygon"]], int(r.get("floor", 0)), str(r.get("name", "")))
            for r in _field(d, "rooms", p)
        ]
        doors = [
            Door(int(x["id"]), (int(x["rooms"][0]), int(x["rooms"][1])), tuple(map(float, x["p0"])), tuple(map(float, x["p1"])))  # type: ignore[arg-type]
            for x in _field(d, "doors", p)
        ]
        objects = [
            SceneObject(
                int(o["id"]),
                str(o["name"]),
                str(o["category"]),
                tuple(map(float, o["position"])),  # type: ignore[arg-type]
                tuple(map(float, o["size"])),  # type: ignore[arg-type]
                int(o["room"]),
                tuple(int(c) for c in o.get("color", (128, 128, 128))),  # type: ignore[arg-type]
            )
            for o in _field(d, "objects", p)
        ]
        ng = d.get("navgraph")
        navgraph = None if ng is None else NavGraph.from_dict(ng)
    except FormatError:
        raise  # already names the file and field (FormatError is a ValueError: keep it as is)
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise FormatError(f"malformed scene record ({type(e).__name__}: {e})", path=p) from None
    return Scene(
        id=str(_field(d, "id", p)),
        kind=str(d.get("kind", "house")),
        resolution=float(_field(d, "resolution", p)),
        origin=(float(d["origin"][0]), float(d["origin"][1])),
        occupancy=grids["occupancy"],
        room_ids=grids["room_ids"],
        rooms=rooms,
        doors=doors,
        objects=objects,
        navgraph=navgraph,
        wall_height=float(d.get("wall_height", 2.5)),
        meta=dict(d.get("meta", {})),
    )
