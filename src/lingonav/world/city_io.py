"""Saving and loading city regions: one JSON file per :class:`~lingonav.world.city.CityRegion`.

``save_region(region, "scenes/gridport_r3.json")`` writes :meth:`CityRegion.to_dict`
(``"format": "lingonav.city_region"``, version 1): the street graph, the street name of every
edge, the buildings, the intersections, the grid's resolution, origin and shape, and the
generator's meta. The grids are not stored: :meth:`CityRegion.from_dict` rasterises the
buildings again, which gives the same occupancy, objects and rendered views. The bytes are
deterministic (keys in a fixed order, no timestamps), so the same region gives the same file.

:func:`load_region` reads every field with its type and range before rebuilding the region,
so a damaged file is a :class:`~lingonav.errors.FormatError` naming the file, the record
and the field, not a ``KeyError`` deep inside.
"""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.errors import FormatError
from lingonav.world.city import BUILDING_KINDS, CityRegion
from lingonav.world.io import (
    MAX_RESOLUTION,
    _field,
    _integer,
    _list,
    _navgraph,
    _number,
    _numbers,
    _short,
)

__all__ = ["REGION_FORMAT", "REGION_VERSION", "load_region", "region_from_dict", "save_region"]

REGION_FORMAT = "lingonav.city_region"
REGION_VERSION = 1
#: Largest grid side (cells) a region file may ask for (a 20 km region at 2 m per cell).
MAX_CELLS = 10_000


def save_region(region: CityRegion, path: str | PathLike[str]) -> Path:
    """Write ``region`` to ``path`` (a ``.json`` file; a directory gets ``<region id>.json``).

    Returns the path written.
    """
    p = Path(path)
    if p.suffix != ".json":
        p = p / f"{region.id}.json" if p.is_dir() else p.with_suffix(".json")
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(region.to_dict(), separators=(",", ":")) + "\n", encoding="utf-8")
    return p


def load_region(path: str | PathLike[str]) -> CityRegion:
    """The region saved by :func:`save_region` at ``path``.

    Raises:
        FormatError: naming the file, record and field for a missing file, invalid JSON, another
            format or version, or a malformed field.
    """
    p = Path(path)
    if p.is_dir():
        raise FormatError("is a directory, expected a city region .json file", path=p)
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormatError("city region file not found", path=p) from None
    except json.JSONDecodeError as e:
        raise FormatError(f"corrupt or truncated JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text ({e.reason})", path=p) from None
    return region_from_dict(d, p)


def region_from_dict(d: Any, path: str | PathLike[str] | None = None) -> CityRegion:
    """Check the JSON form of a region (:meth:`CityRegion.to_dict`) field by field and rebuild it.

    ``path`` is what error messages name (the file the dict was read from).
    """
    p = Path(path) if path is not None else Path("<city region>")
    if not isinstance(d, dict) or d.get("format") != REGION_FORMAT:
        raise FormatError(f'not a lingonav city region (expected "format": "{REGION_FORMAT}")', path=p, field="format")
    if d.get("version") != REGION_VERSION:
        raise FormatError(f"unknown format version {d.get('version')!r}; this lingonav reads version {REGION_VERSION}",
                          path=p, field="version", hint="upgrade lingonav or regenerate the region")  # fmt: skip
    for key in ("id", "city", "split"):
        v = _field(d, key, p)
        if not isinstance(v, str) or not v:
            raise FormatError(f"expected a non-empty string, got {_short(v)}", path=p, field=key)
    graph = _navgraph(_field(d, "navgraph", p), p)
    n = len(graph)
    _number(_field(d, "resolution", p), p, "resolution", lo=0.0, lo_open=True, hi=MAX_RESOLUTION)
    _numbers(_field(d, "origin", p), 2, p, "origin")
    shape = _field(d, "shape", p)
    if not isinstance(shape, list) or len(shape) != 2:
        raise FormatError(f"expected [rows, columns], got {_short(shape)}", path=p, field="shape")
    for v in shape:
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_CELLS:
            raise FormatError(f"expected grid sides within 1..{MAX_CELLS} cells, got {_short(shape)}", path=p, field="shape")
    seen: set[tuple[int, int]] = set()
    for k, e in enumerate(_list(d, "edge_streets", p)):
        if not isinstance(e, list) or len(e) != 3 or not isinstance(e[2], str) or not e[2]:
            raise FormatError(f"expected [i, j, street name], got {_short(e)}", path=p, record=k, field="edge_streets")
        i, j = _integer(e[0], p, "edge_streets", k), _integer(e[1], p, "edge_streets", k)
        if not (0 <= i < j < n):
            raise FormatError(f"expected node indices 0 <= i < j < {n}, got {i}, {j}", path=p, record=k, field="edge_streets")
        if (i, j) in seen:
            raise FormatError(f"edge ({i}, {j}) is named twice", path=p, record=k, field="edge_streets")
        seen.add((i, j))
    e = graph.edge_list()
    missing = {(min(a, b), max(a, b)) for a, b in e.tolist()} - seen
    if missing:
        a, b = min(missing)
        raise FormatError(f"the street edge ({a}, {b}) has no street name ({len(missing)} edge(s) unnamed)", path=p,
                          field="edge_streets")  # fmt: skip
    ids: set[int] = set()
    for k, b in enumerate(_list(d, "buildings", p)):
        where = f"buildings[{k}]."
        if not isinstance(b, dict):
            raise FormatError(f"expected an object, got {_short(b)}", path=p, record=k, field="buildings")
        bid = _integer(_field(b, "id", p, k, where), p, f"{where}id", k)
        if bid in ids:
            raise FormatError(f"duplicate building id {bid}", path=p, record=k, field=f"{where}id")
        ids.add(bid)
        if b.get("kind") not in BUILDING_KINDS:
            raise FormatError(f"unknown building kind {_short(b.get('kind'))}; expected one of {', '.join(BUILDING_KINDS)}",
                              path=p, record=k, field=f"{where}kind")  # fmt: skip
        x0, y0, x1, y1 = _numbers(_field(b, "footprint", p, k, where), 4, p, f"{where}footprint", k)
        if not (x0 < x1 and y0 < y1):
            raise FormatError(f"expected (xmin, ymin, xmax, ymax) with xmin < xmax and ymin < ymax, got {[x0, y0, x1, y1]}",
                              path=p, record=k, field=f"{where}footprint")  # fmt: skip
        _number(_field(b, "height", p, k, where), p, f"{where}height", lo=0.0, lo_open=True, record=k)
        for key in ("name", "category", "sign"):
            if not isinstance(b.get(key, ""), str):
                raise FormatError(f"expected a string, got {_short(b[key])}", path=p, record=k, field=f"{where}{key}")
        color = b.get("color", [128, 128, 128])
        if (not isinstance(color, list) or len(color) != 3
                or not all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= 255 for c in color)):
            raise FormatError(f"expected [r, g, b] within 0..255, got {_short(color)}", path=p, record=k, field=f"{where}color")
    inter = d.get("intersections", [])
    if not isinstance(inter, list):
        raise FormatError(f"expected a list of node indices, got {_short(inter)}", path=p, field="intersections")
    for k, v in enumerate(inter):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < n:
            raise FormatError(f"expected a node index 0..{n - 1}, got {_short(v)}", path=p, record=k, field="intersections")
    if not isinstance(d.get("meta", {}), dict):
        raise FormatError("expected an object", path=p, field="meta")
    try:
        return CityRegion.from_dict(d)
    except (ValueError, TypeError, KeyError, IndexError) as err:
        raise FormatError(f"malformed city region ({type(err).__name__}: {err})", path=p) from None
