"""Matterport3D rooms: the regions of ``house_segmentations/<scan>.house`` and the viewpoints in them.

A ``.house`` file (Matterport3D ``data_organization.md``) is ASCII, one record per line,
fields separated by spaces, indices from 0. The lines read here (the first token names the
record; ``0`` fields are ignored)::

    ASCII 1.1                                            (optional header)
    H name label #images #panoramas #vertices #surfaces #segments #objects #categories #regions #portals #levels ...
    R region_index level_index 0 0 label  px py pz  xlo ylo zlo xhi yhi zhi  height 0 0 0 0
    P name panorama_index region_index 0  px py pz  0 0 0 0 0
    C category_index label_id label_name mpcat40_id mpcat40_name 0 0 0 0 0
    O object_index region_index category_index  px py pz  a0x a0y a0z  a1x a1y a1z  r0 r1 r2  0 0 0 0 0 0 0 0

* ``R``: a region (a room) with its one-letter ``label`` (``a`` bathroom, ``b`` bedroom,
  ``k`` kitchen, ...; :data:`lingonav.world.vocab.MP3D_REGIONS`), centre and bounding box.
  ``-`` (no label) and ``Z`` (junk) regions become ``"other room"``.
* ``P`` with a panorama ``name``: a panorama, i.e. a viewpoint of the connectivity graph
  (``name`` is its ``image_id``), and the region it stands in (``-1``: none). The
  documentation also lists portal lines under ``P`` (``P portal_index region0 region1 label
  ...``, an integer second field); those are skipped.
* ``C`` and ``O``: object categories (``label_name`` with ``#`` for spaces) and objects; the
  object index is REVERIE's ``objId``. Optional: a file of ``R`` and ``P`` lines is enough.
* ``H``: when present, its region, panorama, object and category counts must match the lines.
  ``L``, ``S``, ``V``, ``I``, ``E`` and any other one-letter record are skipped; a first
  token that is not one upper-case letter is an error.

The JSON alternative (for data without house files) maps viewpoints straight to rooms::

    {"<scan>": {"<viewpoint>": "k", "<viewpoint>": "kitchen", "<viewpoint>": {"region": 3, "label": "b"}}}

A value is a region label code or a lingonav room type, or an object with an explicit
``region`` index. Viewpoints given only a label are grouped into regions by
:func:`node_regions`: the connected groups, over the navigation graph, of viewpoints with
the same room type.

Errors are :class:`lingonav.errors.FormatError` naming the file, the record (the 1-based
line number of a ``.house`` file; ``"<scan>/<viewpoint>"`` in JSON) and the field.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.datasets.formats.mp3d import _read_json
from lingonav.errors import FormatError
from lingonav.world.navgraph import NavGraph
from lingonav.world.vocab import MP3D_CODE_TO_ROOM, ROOM_TYPE_INDEX

#: Region codes outside the room vocabulary: ``-`` no label, ``Z`` junk (mirror reflections, ...).
UNLABELED_CODES: dict[str, str] = {"-": "no label", "Z": "junk"}
#: The room type given to :data:`UNLABELED_CODES` regions.
UNLABELED_ROOM_TYPE = "other room"


def room_type_of_label(label: str) -> str:
    """The lingonav room type of an MP3D region code (``"k"`` -> ``"kitchen"``) or of a room type itself.

    Codes are case-sensitive (``b`` bedroom, ``B`` bar). Raises ``KeyError`` when neither.
    """
    if label in MP3D_CODE_TO_ROOM:
        return MP3D_CODE_TO_ROOM[label]
    if label in UNLABELED_CODES:
        return UNLABELED_ROOM_TYPE
    if label in ROOM_TYPE_INDEX:
        return label
    raise KeyError(label)


@dataclass
class Region:
    """One ``R`` line: a room-like region.

    Attributes:
        index: ``region_index``.
        level: ``level_index`` (floor).
        label: the MP3D code as written (``"k"``), or the room type for JSON regions.
        type: the lingonav room type (:func:`room_type_of_label`).
        center: ``(px, py, pz)``; None for JSON regions.
        bbox: ``(xlo, ylo, zlo, xhi, yhi, zhi)``; None for JSON regions.
        height: region height in metres (0 when not given).
    """

    index: int
    level: int
    label: str
    type: str
    center: tuple[float, float, float] | None = None
    bbox: tuple[float, float, float, float, float, float] | None = None
    height: float = 0.0


@dataclass
class Panorama:
    """One ``P`` panorama line: viewpoint ``name`` stands in region ``region`` (-1: none)."""

    name: str
    index: int
    region: int
    position: tuple[float, float, float] | None = None


@dataclass
class HouseCategory:
    """One ``C`` line: a raw category (``name``, ``#`` as spaces) and its mpcat40 class."""

    index: int
    label_id: int
    name: str
    mpcat40_index: int
    mpcat40_name: str


@dataclass
class HouseObject:
    """One ``O`` line: an object (index = REVERIE ``objId``) with its oriented box."""

    index: int
    region: int
    category: int
    center: tuple[float, float, float]
    axis0: tuple[float, float, float]
    axis1: tuple[float, float, float]
    radii: tuple[float, float, float]

    def extents(self) -> tuple[float, float, float]:
        """Full sizes along x, y and z of the axis-aligned box around the oriented box."""
        a0 = np.asarray(self.axis0, dtype=float)
        a1 = np.asarray(self.axis1, dtype=float)
        a2 = np.cross(a0, a1)
        n0, n1, n2 = (float(np.linalg.norm(a)) or 1.0 for a in (a0, a1, a2))
        r = self.radii
        half = np.abs(a0 / n0) * r[0] + np.abs(a1 / n1) * r[1] + np.abs(a2 / n2) * r[2]
        return float(2 * half[0]), float(2 * half[1]), float(2 * half[2])


@dataclass
class HouseRegions:
    """The rooms of one scan and where its viewpoints stand.

    Attributes:
        scan: the scan id.
        regions: ``{region index: Region}``.
        viewpoint_region: ``{viewpoint: region index}`` (-1: in no region).
        viewpoint_type: ``{viewpoint: room type}`` for viewpoints given a label but no region
            (JSON only; :func:`node_regions` groups them).
        categories, objects: the ``C`` and ``O`` lines (empty when the file has none).
        source: the file it came from.
    """

    scan: str
    regions: dict[int, Region] = field(default_factory=dict)
    viewpoint_region: dict[str, int] = field(default_factory=dict)
    viewpoint_type: dict[str, str] = field(default_factory=dict)
    categories: dict[int, HouseCategory] = field(default_factory=dict)
    objects: dict[int, HouseObject] = field(default_factory=dict)
    source: str = "<memory>"

    def region_of(self, viewpoint: str) -> int:
        """The region index of ``viewpoint`` (-1 when it is in none or not listed)."""
        return self.viewpoint_region.get(viewpoint, -1)

    def room_type(self, viewpoint: str) -> str | None:
        """The room type ``viewpoint`` stands in, or None."""
        r = self.viewpoint_region.get(viewpoint, -1)
        if r >= 0 and r in self.regions:
            return self.regions[r].type
        return self.viewpoint_type.get(viewpoint)

    def object_category(self, obj_id: int) -> str | None:
        """The mpcat40 name of object ``obj_id`` from the ``O`` and ``C`` lines, or None."""
        o = self.objects.get(int(obj_id))
        c = None if o is None else self.categories.get(o.category)
        return None if c is None else c.mpcat40_name


# --- the .house reader ------------------------------------------------------------------------
_R_FIELDS = ("region_index", "level_index", "", "", "label", "px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi")
_P_FIELDS = ("name", "panorama_index", "region_index", "", "px", "py", "pz")
_C_FIELDS = ("category_index", "label_id", "label_name", "mpcat40_id", "mpcat40_name")
_O_FIELDS = ("object_index", "region_index", "category_index", "px", "py", "pz", "a0x", "a0y", "a0z",
             "a1x", "a1y", "a1z", "r0", "r1", "r2")  # fmt: skip
_H_COUNTS = {"#panoramas": 4, "#objects": 8, "#categories": 9, "#regions": 10}  # token positions on the H line


_INT = re.compile(r"-?[0-9]+")


def _is_int(s: str) -> bool:
    return _INT.fullmatch(s) is not None


def _int(tok: list[str], k: int, names: tuple[str, ...], *, source: str, line: int) -> int:
    s = tok[k + 1]
    if not _is_int(s):
        raise FormatError(f"{tok[0]} line: expected an integer, got {s[:20]!r}", path=source, record=line, field=names[k])
    return int(s)


def _float(tok: list[str], k: int, names: tuple[str, ...], *, source: str, line: int) -> float:
    s = tok[k + 1]
    try:
        v = float(s)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise FormatError(f"{tok[0]} line: expected a finite number, got {s[:20]!r}", path=source, record=line, field=names[k])
    return v


def _need(tok: list[str], names: tuple[str, ...], *, source: str, line: int) -> None:
    if len(tok) - 1 < len(names):
        missing = next((nm for nm in names[len(tok) - 1 :] if nm), "fields")
        raise FormatError(
            f"{tok[0]} line has {len(tok) - 1} fields, expected at least {len(names)}", path=source, record=line, field=missing
        )


def _vec(tok: list[str], start: int, names: tuple[str, ...], *, source: str, line: int) -> tuple[float, float, float]:
    return tuple(_float(tok, start + i, names, source=source, line=line) for i in range(3))  # type: ignore[return-value]


def parse_house(text: str, *, source: str = "<memory>", scan: str | None = None) -> HouseRegions:
    """Parse the text of a ``.house`` file (the module docstring lists the lines read).

    Raises:
        FormatError: naming ``source``, the 1-based line number as the record and the field:
            a short or non-numeric field, an unknown region label, a repeated index or
            panorama, a panorama or object in a region with no ``R`` line, counts that
            disagree with the ``H`` line, or an unknown record type.
    """
    if not isinstance(text, str):
        raise FormatError("expected the text of a .house file", path=source)
    out = HouseRegions(scan=scan or "", source=source)
    panos: dict[str, tuple[int, Panorama]] = {}
    pano_index: dict[int, int] = {}
    counts: dict[str, tuple[int, int]] = {}
    region_line: dict[int, int] = {}
    object_line: dict[int, int] = {}
    for n, raw in enumerate(text.splitlines(), start=1):
        tok = raw.split()
        if not tok:
            continue
        kind = tok[0]
        if kind == "ASCII" and n == 1:
            continue
        if kind == "H":
            for name, k in _H_COUNTS.items():
                if len(tok) > k:
                    if not _is_int(tok[k]):
                        raise FormatError(f"H line: expected an integer, got {tok[k][:20]!r}", path=source, record=n, field=name)
                    counts[name] = (int(tok[k]), n)
            if len(tok) > 1 and not scan:
                out.scan = tok[1]
        elif kind == "R":
            _need(tok, _R_FIELDS, source=source, line=n)
            idx = _int(tok, 0, _R_FIELDS, source=source, line=n)
            level = _int(tok, 1, _R_FIELDS, source=source, line=n)
            label = tok[5]
            if label not in MP3D_CODE_TO_ROOM and label not in UNLABELED_CODES:
                codes = "".join(MP3D_CODE_TO_ROOM) + "".join(UNLABELED_CODES)
                raise FormatError(f"unknown region label {label[:20]!r} (expected one of {codes})", path=source, record=n, field="label")
            rtype = room_type_of_label(label)
            if idx < 0:
                raise FormatError(f"region index must be >= 0, got {idx}", path=source, record=n, field="region_index")
            if idx in out.regions:
                raise FormatError(f"region {idx} repeated (first on line {region_line[idx]})", path=source, record=n, field="region_index")
            center = _vec(tok, 5, _R_FIELDS, source=source, line=n)
            lo = _vec(tok, 8, _R_FIELDS, source=source, line=n)
            hi = _vec(tok, 11, _R_FIELDS, source=source, line=n)
            if any(h < lo_ for lo_, h in zip(lo, hi)):
                raise FormatError("bounding box has xhi < xlo, yhi < ylo or zhi < zlo", path=source, record=n, field="xhi")
            height = 0.0
            if len(tok) > 15:
                try:
                    height = float(tok[15])
                except ValueError:
                    height = math.nan
                if not math.isfinite(height):
                    raise FormatError(f"R line: expected a finite number, got {tok[15][:20]!r}", path=source, record=n, field="height")
            out.regions[idx] = Region(idx, level, label, rtype, center, (*lo, *hi), height)
            region_line[idx] = n
        elif kind == "P":
            if len(tok) > 3 and _is_int(tok[1]) and _is_int(tok[2]) and _is_int(tok[3]) and len(tok) != 13:
                continue  # a portal line: P portal_index region0 region1 label ...
            _need(tok, _P_FIELDS, source=source, line=n)
            name = tok[1]
            idx = _int(tok, 1, _P_FIELDS, source=source, line=n)
            region = _int(tok, 2, _P_FIELDS, source=source, line=n)
            pos = _vec(tok, 4, _P_FIELDS, source=source, line=n)
            if name in panos:
                raise FormatError(f"panorama {name!r} repeated (first on line {panos[name][0]})", path=source, record=n, field="name")
            if idx in pano_index:
                raise FormatError(f"panorama index {idx} repeated (first on line {pano_index[idx]})", path=source, record=n, field="panorama_index")
            if region < -1:
                raise FormatError(f"region index must be >= -1, got {region}", path=source, record=n, field="region_index")
            panos[name] = (n, Panorama(name, idx, region, pos))
            pano_index[idx] = n
        elif kind == "C":
            _need(tok, _C_FIELDS, source=source, line=n)
            idx = _int(tok, 0, _C_FIELDS, source=source, line=n)
            if idx in out.categories:
                raise FormatError(f"category {idx} repeated", path=source, record=n, field="category_index")
            out.categories[idx] = HouseCategory(
                idx, _int(tok, 1, _C_FIELDS, source=source, line=n), tok[3].replace("#", " "),
                _int(tok, 3, _C_FIELDS, source=source, line=n), tok[5],
            )  # fmt: skip
        elif kind == "O":
            _need(tok, _O_FIELDS, source=source, line=n)
            idx = _int(tok, 0, _O_FIELDS, source=source, line=n)
            if idx in out.objects:
                raise FormatError(f"object {idx} repeated (first on line {object_line[idx]})", path=source, record=n, field="object_index")
            out.objects[idx] = HouseObject(
                idx, _int(tok, 1, _O_FIELDS, source=source, line=n), _int(tok, 2, _O_FIELDS, source=source, line=n),
                _vec(tok, 3, _O_FIELDS, source=source, line=n), _vec(tok, 6, _O_FIELDS, source=source, line=n),
                _vec(tok, 9, _O_FIELDS, source=source, line=n), _vec(tok, 12, _O_FIELDS, source=source, line=n),
            )  # fmt: skip
            object_line[idx] = n
        elif len(kind) == 1 and "A" <= kind <= "Z":
            continue  # L, S, V, I, E, T and any other one-letter record: not needed here
        else:
            raise FormatError(f"unknown record type {kind[:20]!r} (expected one upper-case letter: H, L, R, P, S, V, I, C, O, E, ...)",
                              path=source, record=n, field="type")  # fmt: skip
    for name, (line, p) in panos.items():
        if p.region >= 0 and p.region not in out.regions:
            raise FormatError(f"panorama {name!r} is in region {p.region}, which has no R line", path=source, record=line, field="region_index")
        out.viewpoint_region[name] = p.region
    for idx, o in out.objects.items():
        if o.region >= 0 and o.region not in out.regions:
            raise FormatError(f"object {idx} is in region {o.region}, which has no R line", path=source, record=object_line[idx], field="region_index")
    found = {"#regions": len(out.regions), "#panoramas": len(panos), "#objects": len(out.objects), "#categories": len(out.categories)}
    for name, (want, line) in counts.items():
        if want != found[name]:
            raise FormatError(f"H line says {want} but the file has {found[name]}", path=source, record=line, field=name)
    if not out.regions and not panos:
        raise FormatError("no R (region) or P (panorama) lines", path=source)
    return out


def load_house(path: str | PathLike[str]) -> HouseRegions:
    """Read ``<scan>.house`` (the scan id is the file name without ``.house``)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormatError("file not found", path=p) from None
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text ({e.reason})", path=p) from None
    except IsADirectoryError:
        raise FormatError("is a directory, not a .house file", path=p) from None
    return parse_house(text, source=str(p), scan=p.name.removesuffix(".house"))


def write_house(regions: HouseRegions, path: str | PathLike[str]) -> Path:
    """Write the ``R`` and ``P`` lines (and ``C`` / ``O`` lines, when present) of ``regions`` as a ``.house`` file.

    Regions without a box get a zero box; panoramas without a position get the origin.
    """
    lines = ["ASCII 1.1"]
    lines.append(
        f"H {regions.scan or '-'} - 0 {len(regions.viewpoint_region)} 0 0 0 {len(regions.objects)} {len(regions.categories)} "
        f"{len(regions.regions)} 0 {len({r.level for r in regions.regions.values()})}  0 0 0 0 0  0 0 0 0 0 0  0 0 0 0 0"
    )
    for idx in sorted(regions.regions):
        r = regions.regions[idx]
        c = r.center or (0.0, 0.0, 0.0)
        b = r.bbox or (0.0,) * 6
        code = r.label if (r.label in MP3D_CODE_TO_ROOM or r.label in UNLABELED_CODES) else _code_of(r.type)
        lines.append(f"R {idx} {r.level} 0 0 {code}  {_f(c)}  {_f(b)}  {r.height:g} 0 0 0 0")
    for k, (vp, reg) in enumerate(sorted(regions.viewpoint_region.items())):
        lines.append(f"P {vp} {k} {reg} 0  0 0 0  0 0 0 0 0")
    for idx in sorted(regions.categories):
        c = regions.categories[idx]
        lines.append(f"C {idx} {c.label_id} {c.name.replace(' ', '#')} {c.mpcat40_index} {c.mpcat40_name} 0 0 0 0 0")
    for idx in sorted(regions.objects):
        o = regions.objects[idx]
        lines.append(f"O {idx} {o.region} {o.category}  {_f(o.center)}  {_f(o.axis0)}  {_f(o.axis1)}  {_f(o.radii)}  0 0 0 0 0 0 0 0")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


def _f(values: Iterable[float]) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _code_of(room_type: str) -> str:
    for code, t in MP3D_CODE_TO_ROOM.items():
        if t == room_type:
            return code
    return "z"


# --- the JSON alternative ---------------------------------------------------------------------
def parse_region_json(data: Any, *, source: str = "<memory>") -> dict[str, HouseRegions]:
    """Validate ``{scan: {viewpoint: label_or_type | {"region": int, "label": label_or_type}}}``.

    Raises:
        FormatError: naming ``source``, the record ``"<scan>/<viewpoint>"`` and the field
            (``label`` for an unknown label or type, ``region`` for a bad index, or a region
            index given two different labels).
    """
    if not isinstance(data, dict) or not data:
        raise FormatError("expected an object keyed by scan id", path=source)
    out: dict[str, HouseRegions] = {}
    for scan, vps in data.items():
        if not isinstance(vps, dict):
            raise FormatError("expected an object keyed by viewpoint id", path=source, record=scan)
        h = HouseRegions(scan=str(scan), source=source)
        for vp, value in vps.items():
            where = f"{scan}/{vp}"
            region = None
            if isinstance(value, dict):
                if "label" not in value and "type" not in value:
                    raise FormatError("missing field", path=source, record=where, field="label")
                label = value.get("label", value.get("type"))
                region = value.get("region")
                if isinstance(region, bool) or not isinstance(region, int) or region < -1:
                    raise FormatError(f"expected a region index >= -1, got {region!r}", path=source, record=where, field="region")
            else:
                label = value
            if not isinstance(label, str):
                raise FormatError(f"expected a region code or room type, got {label!r}", path=source, record=where, field="label")
            try:
                rtype = room_type_of_label(label)
            except KeyError:
                raise FormatError(
                    f"unknown region label or room type {label!r}", path=source, record=where, field="label",
                    hint="use a Matterport3D region code (a, b, k, ...) or a room type of lingonav.world.vocab.ROOM_TYPES",
                ) from None  # fmt: skip
            if region is None:
                h.viewpoint_type[str(vp)] = rtype
            else:
                if region >= 0:
                    prev = h.regions.get(region)
                    if prev is not None and prev.type != rtype:
                        raise FormatError(f"region {region} is a {prev.type!r} elsewhere, not a {rtype!r}", path=source, record=where, field="label")
                    if prev is None:
                        h.regions[region] = Region(region, 0, label, rtype)
                h.viewpoint_region[str(vp)] = region
        out[str(scan)] = h
    return out


def load_region_json(path: str | PathLike[str]) -> dict[str, HouseRegions]:
    """Read a ``{scan: {viewpoint: label_or_type}}`` file."""
    p = Path(path)
    return parse_region_json(_read_json(p), source=str(p))


def load_regions(path: str | PathLike[str], scans: Iterable[str] | None = None) -> dict[str, HouseRegions]:
    """Rooms per scan from a ``.house`` file, a region JSON file, or a directory of house files.

    A directory is searched for ``*.house`` at any depth (the Matterport3D layout
    ``<scan>/house_segmentations/<scan>.house`` or a flat folder); with ``scans``, only those
    scans are read, and a scan with no file is an error.
    """
    p = Path(path)
    want = None if scans is None else set(scans)
    if p.is_dir():
        files = sorted(p.rglob("*.house"))
        by_scan = {f.name.removesuffix(".house"): f for f in files}
        if want is not None:
            missing = sorted(want - set(by_scan))
            if missing:
                raise FormatError(f"no .house file for scan {missing[0]!r} ({len(missing)} scans missing)", path=p,
                                  hint="expected <scan>/house_segmentations/<scan>.house or <scan>.house")  # fmt: skip
            by_scan = {s: f for s, f in by_scan.items() if s in want}
        if not by_scan:
            raise FormatError("no *.house files here", path=p)
        return {s: load_house(f) for s, f in sorted(by_scan.items())}
    if p.suffix == ".house":
        h = load_house(p)
        return {h.scan: h}
    out = load_region_json(p)
    return out if want is None else {s: h for s, h in out.items() if s in want}


# --- viewpoints to rooms ----------------------------------------------------------------------
def node_regions(graph: NavGraph, regions: HouseRegions) -> tuple[np.ndarray, dict[int, Region]]:
    """``(node_rooms, rooms)``: the region index of every graph node (-1: none) and the regions used.

    Viewpoints with an explicit region take it. Viewpoints given only a room type (JSON)
    are grouped into new regions, numbered after the largest explicit index: each group is
    a connected set, over the graph's edges, of such viewpoints with the same type.
    Viewpoints ``regions`` does not list get -1. ``rooms`` holds every region of
    ``regions`` and the new ones.
    """
    n = len(graph)
    rooms = dict(regions.regions)
    out = np.full(n, -1, dtype=np.int64)
    for vp, r in regions.viewpoint_region.items():
        if vp in graph:
            out[graph.index(vp)] = r
    typed = {graph.index(vp): t for vp, t in regions.viewpoint_type.items() if vp in graph and vp not in regions.viewpoint_region}
    nxt = max([*rooms, *out.tolist(), -1]) + 1
    seen: set[int] = set()
    for start in sorted(typed):
        if start in seen:
            continue
        t = typed[start]
        stack, group = [start], []
        seen.add(start)
        while stack:
            i = stack.pop()
            group.append(i)
            for j in graph.neighbor_indices(i):
                j = int(j)
                if j not in seen and typed.get(j) == t:
                    seen.add(j)
                    stack.append(j)
        out[group] = nxt
        rooms[nxt] = Region(nxt, 0, t, t)
        nxt += 1
    return out, rooms


def region_summary(regions: Mapping[str, HouseRegions]) -> dict[str, dict[str, int]]:
    """Per scan: numbers of regions, viewpoints with a region, and objects (for CLI tables)."""
    return {
        s: {
            "regions": len(h.regions),
            "viewpoints": sum(1 for r in h.viewpoint_region.values() if r >= 0) + len(h.viewpoint_type),
            "objects": len(h.objects),
        }
        for s, h in sorted(regions.items())
    }
