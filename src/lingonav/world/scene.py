"""The Scene: everything that exists in one world (a house or a city region).

A Scene is plain data. Coordinates are metres in a right-handed, z-up frame: ``x`` east,
``y`` north, ``z`` up. Grids are indexed ``grid[row, col]`` with ``row`` growing with ``y``
and ``col`` with ``x``; cell ``(r, c)`` covers ``[x0 + c*res, x0 + (c+1)*res) x
[y0 + r*res, y0 + (r+1)*res)``. Headings everywhere in lingonav follow the Matterport3D / R2R
convention: radians, 0 = facing +y (north), increasing clockwise (pi/2 = facing +x, east).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lingonav.world.navgraph import NavGraph

#: Occupancy grid values.
FREE = 0
WALL = 1
OBJECT = 2  # cell blocked by a piece of furniture
OUTSIDE = 3  # outside the footprint (never walkable)


@dataclass
class Room:
    """A typed region of a scene.

    ``polygon`` is the room's outline in metres (counter-clockwise ``[x, y]`` vertices);
    procedural houses use axis-aligned rectangles, so ``bbox`` gives the same information.
    """

    id: int
    type: str
    polygon: list[list[float]]
    floor: int = 0
    name: str = ""

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the polygon."""
        p = np.asarray(self.polygon, dtype=float)
        return float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max())

    @property
    def center(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bbox
        return (x0 + x1) / 2.0, (y0 + y1) / 2.0

    @property
    def area(self) -> float:
        """Polygon area in square metres (shoelace formula)."""
        p = np.asarray(self.polygon, dtype=float)
        x, y = p[:, 0], p[:, 1]
        return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)


@dataclass
class Door:
    """An opening in the wall between two rooms.

    The opening is the segment from ``p0`` to ``p1`` (metres) lying on the shared wall;
    ``rooms`` are the ids of the two rooms it joins.
    """

    id: int
    rooms: tuple[int, int]
    p0: tuple[float, float]
    p1: tuple[float, float]

    @property
    def center(self) -> tuple[float, float]:
        return (self.p0[0] + self.p1[0]) / 2.0, (self.p0[1] + self.p1[1]) / 2.0

    @property
    def width(self) -> float:
        return float(np.hypot(self.p1[0] - self.p0[0], self.p1[1] - self.p0[1]))


@dataclass
class SceneObject:
    """A physical object: a fine ``name`` ("refrigerator") under an mpcat40 ``category``
    ("appliances"), an axis-aligned box centred at ``position`` (x, y, z of the box centre)
    with extents ``size`` (sx, sy, sz), standing in room ``room``."""

    id: int
    name: str
    category: str
    position: tuple[float, float, float]
    size: tuple[float, float, float]
    room: int
    color: tuple[int, int, int] = (128, 128, 128)


@dataclass(eq=False)
class Scene:
    """One world: grids, rooms, doors, objects and a navigation graph.

    Attributes:
        id: scene identifier (e.g. ``"house_000042"``).
        kind: ``"house"`` or ``"city"``.
        resolution: metres per grid cell.
        origin: world ``(x, y)`` of the corner of cell ``(0, 0)``.
        occupancy: ``uint8`` grid of FREE / WALL / OBJECT / OUTSIDE.
        room_ids: ``int16`` grid, the room id of each cell, ``-1`` for walls and outside.
        rooms, doors, objects: the semantic content.
        navgraph: viewpoints and navigable edges.
        wall_height: metres, used by the renderer.
        meta: generator name, seed, options and anything else worth keeping.
    """

    id: str
    kind: str
    resolution: float
    origin: tuple[float, float]
    occupancy: np.ndarray
    room_ids: np.ndarray
    rooms: list[Room] = field(default_factory=list)
    doors: list[Door] = field(default_factory=list)
    objects: list[SceneObject] = field(default_factory=list)
    navgraph: NavGraph | None = None
    wall_height: float = 2.5
    meta: dict[str, Any] = field(default_factory=dict)
    #: Per-scene derived data (traversability, grid graphs, distance fields); never saved.
    cache: dict[Any, Any] = field(default_factory=dict, repr=False, compare=False)

    # --- geometry helpers ------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return int(self.occupancy.shape[0]), int(self.occupancy.shape[1])

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` covered by the grids."""
        h, w = self.shape
        x0, y0 = self.origin
        return x0, y0, x0 + w * self.resolution, y0 + h * self.resolution

    def world_to_cell(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Row and column of the cell containing world point(s) ``(x, y)`` (not clipped)."""
        c = np.floor((np.asarray(x, dtype=float) - self.origin[0]) / self.resolution).astype(np.int64)
        r = np.floor((np.asarray(y, dtype=float) - self.origin[1]) / self.resolution).astype(np.int64)
        return r, c

    def cell_to_world(self, r: np.ndarray | int, c: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """World ``(x, y)`` of the centre of cell(s) ``(r, c)``."""
        x = self.origin[0] + (np.asarray(c, dtype=float) + 0.5) * self.resolution
        y = self.origin[1] + (np.asarray(r, dtype=float) + 0.5) * self.resolution
        return x, y

    def in_bounds(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        h, w = self.shape
        return (r >= 0) & (r < h) & (c >= 0) & (c < w)

    def room_at(self, x: float, y: float) -> int:
        """Id of the room containing world point ``(x, y)``, or ``-1``."""
        r, c = self.world_to_cell(x, y)
        if not bool(self.in_bounds(r, c)):
            return -1
        return int(self.room_ids[int(r), int(c)])

    def room(self, room_id: int) -> Room:
        for room in self.rooms:
            if room.id == room_id:
                return room
        raise KeyError(f"scene {self.id!r} has no room with id {room_id}")

    def rooms_of_type(self, room_type: str) -> list[Room]:
        return [r for r in self.rooms if r.type == room_type]

    @property
    def free_mask(self) -> np.ndarray:
        """Boolean grid of cells an agent of zero radius may stand in."""
        return self.occupancy == FREE

    def summary(self) -> dict[str, Any]:
        """A short description used by the CLI tables."""
        types: dict[str, int] = {}
        for r in self.rooms:
            types[r.type] = types.get(r.type, 0) + 1
        x0, y0, x1, y1 = self.extent
        return {
            "id": self.id,
            "rooms": len(self.rooms),
            "doors": len(self.doors),
            "objects": len(self.objects),
            "object_names": len({o.name for o in self.objects}),
            "viewpoints": 0 if self.navgraph is None else len(self.navgraph),
            "size_m": (round(x1 - x0, 1), round(y1 - y0, 1)),
            "room_types": types,
        }
