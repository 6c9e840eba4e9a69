"""Procedural houses: typed rectangular rooms along a circulation spine, doors, furniture.

Layout
    A house is one or two *wings*. A wing is a spine (a hallway, or in houses of fewer than
    five rooms the living room) with a strip of rooms on each side; every room of a strip
    shares a wall with the spine and (except the garage) has a door onto it. The first wing
    runs west-east with the entryway at its west end on the south side, next to the living
    room; the front door is on the entryway's south wall (onto the porch when there is one).
    Houses of :data:`~lingonav.world.priors.TWO_WING_ROOMS` rooms or more get a second
    hallway running north from the first (an L or T plan) that collects the bedrooms.
    Bedrooms have their ensuite bathroom and walk-in closet carved off one end, entered only
    from the bedroom; the kitchen stands beside the dining room and opens to it; the garage
    stands at the end of a strip beyond the laundry room, its only door. Porches and
    balconies are built onto the south outer wall. Strips on the two sides of a spine are
    stretched (at most 30% per room) toward the same length, so footprints are rectangles or
    rectangles with a notch. All the probabilities and sizes come from
    :mod:`lingonav.world.priors`.

Grid
    Walls are ``wall_thickness`` thick (at least one cell), the footprint is surrounded by one
    cell of OUTSIDE. Room polygons run along the wall centre lines, so two rooms that share a
    wall share a polygon edge and a door's ``p0``-``p1`` segment lies on both outlines. Door
    openings are FREE cells through the wall; in ``room_ids`` they belong to ``door.rooms[1]``,
    the room the door leads into from the spine or parent side (walls and outside are -1,
    furniture cells keep their room's id).

Objects
    Furniture standing on the floor (mount ``wall``, ``free``, ``beside`` in
    :data:`~lingonav.world.priors.MOUNTS`) is an axis-aligned box whose footprint is marked
    OBJECT, snapped to the grid so box and cells agree (the prior's ``mount`` alone says
    whether an object blocks). Things on a surface (a microwave on the counter, a pillow on
    the bed; left out when nothing in the room can carry them), hung on a wall (pictures,
    mirrors, towels, the TV), on the ceiling (lights) or lying flat (rugs, mats) block no floor
    cells. Nothing stands within 0.7 m of a door opening; furniture against a wall touches its
    neighbour or leaves an agent-wide gap and keeps an aisle in front of it; free-standing
    tables keep a walkway. After placement the FREE cells of the house are one 4-connected
    region, and so are the cells an agent of ``agent_radius`` can stand in, reaching every
    room; furniture that would still cut a room apart is taken out again (counted in
    ``meta["objects_removed_for_walkability"]``).

A ``(min, max)`` room range is drawn from the seed; ``meta`` keeps the generator, seed,
options, plan (``"bar"``, ``"L"``, ``"T"``), the front door (``p0``/``p1`` on the outer wall of
the entryway, or the entryway-porch door) and which rooms are sub-rooms of which bedroom.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

from lingonav.errors import OptionError
from lingonav.world import priors
from lingonav.world.scene import FREE, OBJECT, OUTSIDE, WALL, Door, Room, Scene, SceneObject
from lingonav.world.viewpoints import build_navgraph

GENERATOR = "lingonav.world.house"
GENERATOR_VERSION = 1
#: Door keep-out depth (metres): no furniture this close to a door opening, on either side.
DOOR_CLEARANCE = 0.7
#: Walkway (metres) kept around free-standing furniture (tables, kitchen islands, the car).
WALKWAY = 0.5
#: Largest stretch of a room when the two strips of a wing are evened out.
MAX_STRETCH = 0.3
_MOUNT_ORDER = {"wall": 0, "free": 0, "beside": 1, "surface": 2, "hung": 3, "ceiling": 4, "flat": 5}

Rect = tuple[int, int, int, int]  # (x0, y0, x1, y1) in wall-line coordinates (cells)


@dataclass
class _Slot:
    """A run of a strip: one room touching the spine, maybe with sub-rooms carved off."""

    primary: int  # program index; -1 for the gap a second hallway passes through
    subs: list[int] = field(default_factory=list)
    width: int = 0  # wall-line units (interior cells + wall)
    sub_width: int = 0
    sub_side: int = 1  # +1: sub-room column at the high-u end, -1 at the low-u end
    stretchable: bool = True


@dataclass
class _Wing:
    spine: int
    left: list[_Slot]
    right: list[_Slot]
    spine_width: int
    depth_left: int
    depth_right: int
    length: int = 0


def _validate(
    seed: Any, rooms: Any, resolution: float, wall_thickness: float, object_density: float, outlier_rate: float,
    agent_radius: float, wall_height: float, navgraph_spacing: float,
) -> tuple[int, int]:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise OptionError("seed", f"must be a non-negative integer, got {seed!r}")
    if isinstance(rooms, (int, np.integer)) and not isinstance(rooms, bool):
        lo = hi = int(rooms)
    elif isinstance(rooms, (tuple, list)) and len(rooms) == 2 and all(
        isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in rooms
    ):
        lo, hi = int(rooms[0]), int(rooms[1])
    else:
        raise OptionError("rooms", f"must be an integer or a (min, max) pair of integers, got {rooms!r}")
    if lo > hi:
        raise OptionError("rooms", f"minimum {lo} is above maximum {hi}")
    if lo < priors.MIN_ROOMS:
        raise OptionError("rooms", f"a house needs at least {priors.MIN_ROOMS} rooms, got {lo}")
    if hi > priors.MAX_ROOMS:
        raise OptionError("rooms", f"at most {priors.MAX_ROOMS} rooms are supported, got {hi}")
    if not np.isfinite(resolution) or resolution <= 0:
        raise OptionError("resolution", f"must be a positive number of metres per cell, got {resolution!r}")
    if resolution > 0.25:
        raise OptionError("resolution", f"at most 0.25 m per cell (doors and closets need cells), got {resolution}")
    if not np.isfinite(wall_thickness) or wall_thickness <= 0 or wall_thickness > 0.5:
        raise OptionError("wall_thickness", f"must be in (0, 0.5] metres, got {wall_thickness!r}")
    if not np.isfinite(object_density) or object_density < 0 or object_density > 5:
        raise OptionError("object_density", f"must be in [0, 5], got {object_density!r}")
    if not np.isfinite(outlier_rate) or not 0 <= outlier_rate <= 1:
        raise OptionError("outlier_rate", f"must be a probability in [0, 1], got {outlier_rate!r}")
    if not np.isfinite(agent_radius) or agent_radius < 0 or agent_radius > 0.3:
        raise OptionError("agent_radius", f"must be in [0, 0.3] metres (doors are 0.7 m or wider), got {agent_radius!r}")
    if not np.isfinite(wall_height) or not 2.0 <= wall_height <= 5.0:
        raise OptionError("wall_height", f"must be in [2, 5] metres, got {wall_height!r}")
    if not np.isfinite(navgraph_spacing) or not 0.5 <= navgraph_spacing <= 5.0:
        raise OptionError("navgraph_spacing", f"must be in [0.5, 5] metres, got {navgraph_spacing!r}")
    return lo, hi


class _Builder:
    """Turns a room program into wall-line rectangles and door requests (no grid yet)."""

    def __init__(self, program: list[priors.PlannedRoom], rng: np.random.Generator, res: float, t: int) -> None:
        self.program = program
        self.rng = rng
        self.res = res
        self.t = t
        self.rects: dict[int, Rect] = {}
        # (room a, room b, kind): b is the room entered from a (its door cells belong to b).
        self.doors: list[tuple[int, int, str]] = []
        self.front: tuple[int, str] | None = None  # (room, "south" | "west") when no porch
        self.layout = "bar"

    def cells(self, metres: float) -> int:
        return max(1, int(round(metres / self.res)))

    def span(self, lo_hi: tuple[float, float]) -> int:
        """A room extent in wall-line units: sampled interior plus one wall."""
        return self.cells(self.rng.uniform(*lo_hi)) + self.t

    # --- program -> wings ------------------------------------------------------------
    def build(self) -> None:
        prog = self.program
        types = [p.type for p in prog]
        spines = [i for i, p in enumerate(prog) if p.spine]
        outdoor = [i for i, p in enumerate(prog) if p.type in priors.OUTDOOR_PARENTS]
        subs: dict[int, list[int]] = {}
        for i, p in enumerate(prog):
            if p.parent is not None:
                subs.setdefault(p.parent, []).append(i)
        primaries = [i for i, p in enumerate(prog) if not p.spine and p.parent is None and i not in outdoor]
        wing_b: list[int] = []
        if len(spines) > 1:
            fixed = {types.index(t) for t in ("entryway", "living room", "kitchen", "dining room") if t in types}
            first_bath = types.index("bathroom")
            wing_b = [i for i in primaries if types[i] in priors.PRIVATE_WING and i != first_bath and i not in fixed]
            target = max(2, int(round(0.45 * len(primaries))))
            while len(wing_b) > target:
                wing_b.pop()
            movable = [i for i in primaries if i not in wing_b and i not in fixed and types[i] not in ("laundry room", "garage")]
            while len(wing_b) < 2 and movable:
                wing_b.append(movable.pop())
        wing_a = [i for i in primaries if i not in wing_b]

        # Blocks of slots that must stay side by side, front block first.
        def slot(i: int) -> _Slot:
            s = _Slot(i, subs.get(i, []))
            w = priors.ROOM_WIDTHS[types[i]]
            if types[i] == "bedroom" and s.subs:
                w = (w[0] + 0.3, w[1] + 0.3)  # the master bedroom
            s.width = self.span(w)
            if s.subs:
                sw = [self.span(priors.ROOM_WIDTHS["closet"] if types[k] == "closet" else (1.9, 2.5)) for k in s.subs]
                s.sub_width = max(sw)
                s.width += s.sub_width
                s.sub_side = 1 if self.rng.random() < 0.5 else -1
            return s

        def blocks_of(members: list[int]) -> tuple[list[_Slot] | None, list[list[_Slot]], list[_Slot] | None]:
            left = set(members)
            front: list[_Slot] | None = None
            service: list[_Slot] | None = None
            others: list[list[_Slot]] = []
            for a_type, b_type in priors.ADJACENT_PAIRS:
                a = next((i for i in members if types[i] == a_type and i in left), None)
                b = next((i for i in members if types[i] == b_type and i in left), None)
                if a is None or b is None:
                    continue
                left -= {a, b}
                pair = [slot(a), slot(b)]
                if a_type == "entryway":
                    front = pair
                elif b_type == "garage":
                    service = pair
                else:
                    others.append(pair if self.rng.random() < 0.5 else pair[::-1])
                    self.doors.append((a, b, "opening"))
                    continue
                self.doors.append((a, b, "door"))
            if front is None and "living room" in [types[i] for i in left]:
                liv = next(i for i in members if types[i] == "living room")
                left.discard(liv)
                front = [slot(liv)]
            others += [[slot(i)] for i in members if i in left]
            return front, others, service

        wings: list[_Wing] = []
        gap: _Slot | None = None
        for w_index, members in enumerate((wing_a, wing_b) if wing_b else (wing_a,)):
            spine = spines[w_index]
            front, others, service = blocks_of(members)
            order = self.rng.permutation(len(others))
            others = [others[k] for k in order]
            left: list[_Slot] = list(front or [])
            right: list[_Slot] = []
            length = {id(left): sum(s.width for s in left), id(right): 0}
            if w_index == 0 and wing_b:
                # The second hallway crosses the north strip of the first wing.
                gap = _Slot(-1, width=self.span(priors.ROOM_WIDTHS["hallway"]), stretchable=False)
                right.append(gap)
                length[id(right)] = gap.width
            cuts = [0]  # block boundaries of the north strip (where the gap may go)
            for blk in [*others, *([service] if service else [])]:
                strip = left if length[id(left)] <= length[id(right)] else right
                strip.extend(blk)
                length[id(strip)] += sum(s.width for s in blk)
                if strip is right:
                    cuts.append(len(right) - 1)
            if gap is not None and w_index == 0 and len(right) > 1:
                # Move the gap to a random block boundary of the north strip: T plan in the
                # middle, L plan at an end.
                right.remove(gap)
                right.insert(cuts[int(self.rng.integers(0, len(cuts)))], gap)
            if not left and right:
                left, right = right, left
            if types[spine] == "living room":
                spine_w = self.span(priors.LIVING_SPINE_WIDTH)
            else:
                spine_w = self.span(priors.ROOM_WIDTHS["hallway"])
            wings.append(
                _Wing(spine, left, right, spine_w, self.span(priors.STRIP_DEPTH), self.span(priors.STRIP_DEPTH))
            )
        self._place_wings(wings, gap)
        self._place_outdoor(wings[0], outdoor)
        self._spine_doors(wings)
        self._optional_doors(wings)

    # --- geometry -----------------------------------------------------------------------
    def _even_out(self, wing: _Wing) -> None:
        lens = [sum(s.width for s in wing.left), sum(s.width for s in wing.right)]
        target = max(lens)
        for strip, n in ((wing.left, lens[0]), (wing.right, lens[1])):
            extra = target - n
            room = [s for s in strip if s.stretchable]
            if extra <= 0 or not room:
                continue
            caps = np.array([int(MAX_STRETCH * (s.width - s.sub_width)) for s in room])
            share = np.minimum(caps, (extra * caps / max(1, caps.sum())).astype(int) + 1)
            share = np.minimum(share, caps)
            while share.sum() > extra:
                share[int(np.argmax(share))] -= 1
            for s, k in zip(room, share):
                s.width += int(k)
        wing.length = max(sum(s.width for s in wing.left), sum(s.width for s in wing.right))

    def _strip_rects(self, strip: list[_Slot], v0: int, v1: int, transform: Any) -> None:
        """Place one strip's slots along u, carving sub-rooms; ``v0 < v1`` across the strip."""
        u = 0
        for s in strip:
            u0, u1 = u, u + s.width
            u = u1
            if s.primary < 0:
                continue
            if not s.subs:
                self.rects[s.primary] = transform((u0, v0, u1, v1))
                continue
            if s.sub_side > 0:
                p_rect, col = (u0, u1 - s.sub_width), (u1 - s.sub_width, u1)
            else:
                p_rect, col = (u0 + s.sub_width, u1), (u0, u0 + s.sub_width)
            self.rects[s.primary] = transform((p_rect[0], v0, p_rect[1], v1))
            if len(s.subs) == 1:
                self.rects[s.subs[0]] = transform((col[0], v0, col[1], v1))
            else:
                cut = v0 + int(round((v1 - v0) * self.rng.uniform(0.42, 0.58)))
                a, b = (s.subs[0], s.subs[1]) if self.rng.random() < 0.5 else (s.subs[1], s.subs[0])
                self.rects[a] = transform((col[0], v0, col[1], cut))
                self.rects[b] = transform((col[0], cut, col[1], v1))
            for k in s.subs:
                self.doors.append((s.primary, k, "sub"))

    def _place_wings(self, wings: list[_Wing], gap: _Slot | None) -> None:
        a = wings[0]
        self._even_out(a)

        def ident(r: Rect) -> Rect:
            return r

        # Wing A: spine v in [0, W], left (south) strip below, right (north) strip above.
        self.rects[a.spine] = (0, 0, a.length, a.spine_width)
        self._strip_rects(a.left, -a.depth_left, 0, ident)
        self._strip_rects(a.right, a.spine_width, a.spine_width + a.depth_right, ident)
        if len(wings) == 1:
            return
        b = wings[1]
        self._even_out(b)
        assert gap is not None
        g0 = 0
        for s in a.right:
            if s is gap:
                break
            g0 += s.width
        g0 = min(g0, a.length - gap.width)
        b.spine_width = gap.width
        yb = a.spine_width + a.depth_right  # top of the first wing's north strip

        def rot(r: Rect) -> Rect:  # wing-B local (u along +y, v along +x)
            return (g0 + r[1], yb + r[0], g0 + r[3], yb + r[2])

        self.rects[b.spine] = (g0, a.spine_width, g0 + b.spine_width, yb + b.length)
        self._strip_rects(b.left, -b.depth_left, 0, rot)
        self._strip_rects(b.right, b.spine_width, b.spine_width + b.depth_right, rot)
        self.doors.append((a.spine, b.spine, "opening"))
        ends = g0 - b.depth_left <= 0 or g0 + b.spine_width + b.depth_right >= a.length
        self.layout = "L" if ends else "T"

    def _place_outdoor(self, a: _Wing, outdoor: list[int]) -> None:
        types = [p.type for p in self.program]
        south = [s.primary for s in a.left if s.primary >= 0]
        north = [s.primary for s in a.right if s.primary >= 0] if self.layout == "bar" else []
        front = next((i for i in south if types[i] == "entryway"), None)
        if front is None:
            front = next((i for i in south if types[i] == "living room"), None)
        porch = next((i for i in outdoor if types[i] == "porch"), None)
        if front is None:  # small house: the living room is the spine; front door at its west end
            self.front = (a.spine, "west")
        elif porch is None:
            self.front = (front, "south")
        used = {front}
        for i in outdoor:
            if i == porch and front is not None:
                parent = front
            else:
                prefs = priors.OUTDOOR_PARENTS[types[i]]
                cands = [k for k in (*south, *north) if k not in used and types[k] not in ("garage", "laundry room")]
                cands.sort(key=lambda k: prefs.index(types[k]) if types[k] in prefs else len(prefs))
                if not cands:
                    cands = [k for k in (*south, *north) if k not in used]
                if not cands:
                    raise RuntimeError("no outer wall for an outdoor room")  # unreachable by the program's rules
                parent = cands[0]
            used.add(parent)
            px0, py0, px1, py1 = self.rects[parent]
            depth = self.span(priors.OUTDOOR_DEPTHS[types[i]])
            width = min(self.span(priors.ROOM_WIDTHS[types[i]]), px1 - px0)
            x0 = px0 + int(self.rng.integers(0, px1 - px0 - width + 1))
            if parent in south:
                self.rects[i] = (x0, py0 - depth, x0 + width, py0)
            else:
                self.rects[i] = (x0, py1, x0 + width, py1 + depth)
            self.doors.append((parent, i, "opening" if i == porch else "door"))

    def _spine_doors(self, wings: list[_Wing]) -> None:
        types = [p.type for p in self.program]
        paired = {(a, b) for a, b, _ in self.doors} | {(b, a) for a, b, _ in self.doors}
        for w in wings:
            for s in (*w.left, *w.right):
                if s.primary < 0:
                    continue
                p = priors.SPINE_DOOR.get(types[s.primary], 1.0)
                if types[s.primary] == "kitchen" and not any(types[o] == "dining room" for o, k in paired if k == s.primary):
                    p = 1.0  # a kitchen with no dining room opens to the spine itself
                if types[w.spine] == "living room" and types[s.primary] != "garage":
                    p = 1.0
                if p >= 1.0 or self.rng.random() < p:
                    self.doors.append((w.spine, s.primary, "door"))

    def _optional_doors(self, wings: list[_Wing]) -> None:
        types = [p.type for p in self.program]
        have = {frozenset((a, b)) for a, b, _ in self.doors}
        for w in wings:
            for strip in (w.left, w.right):
                for s0, s1 in zip(strip[:-1], strip[1:]):
                    a, b = s0.primary, s1.primary
                    if a < 0 or b < 0 or frozenset((a, b)) in have:
                        continue
                    p = priors.DOOR_PRIORS.get(frozenset((types[a], types[b])), 0.0)
                    if p > 0 and self.rng.random() < p and _shared_wall(self.rects[a], self.rects[b]) is not None:
                        self.doors.append((a, b, "door"))


def _shared_wall(a: Rect, b: Rect) -> tuple[str, int, int, int] | None:
    """``(axis, line, lo, hi)`` of the wall two rectangles share, or ``None``.

    ``axis`` is ``"x"`` for a vertical wall at ``x = line`` spanning ``y`` in ``[lo, hi]``,
    ``"y"`` for a horizontal one.
    """
    if a[2] == b[0] or b[2] == a[0]:
        lo, hi = max(a[1], b[1]), min(a[3], b[3])
        if hi > lo:
            return "x", a[2] if a[2] == b[0] else a[0], lo, hi
    if a[3] == b[1] or b[3] == a[1]:
        lo, hi = max(a[0], b[0]), min(a[2], b[2])
        if hi > lo:
            return "y", a[3] if a[3] == b[1] else a[1], lo, hi
    return None


def _window_sums(blocked: np.ndarray, a: int, b: int) -> np.ndarray:
    """Number of blocked cells in every ``a x b`` window (top-left indexed), via an integral image."""
    h, w = blocked.shape
    if a > h or b > w:
        return np.zeros((0, 0), dtype=np.int32)
    s = np.zeros((h + 1, w + 1), dtype=np.int32)
    s[1:, 1:] = blocked.cumsum(axis=0, dtype=np.int32).cumsum(axis=1)
    return s[a:, b:] - s[:-a, b:] - s[a:, :-b] + s[:-a, :-b]


@dataclass
class _Placed:
    name: str
    room: int
    position: tuple[float, float, float]
    size: tuple[float, float, float]
    color: tuple[int, int, int]
    cells: tuple[int, int, int, int] | None = None  # (r0, c0, r1, c1) absolute, for blocking objects
    support: int = -1  # index of the object this one rests on or stands beside
    removed: bool = False


class _Furnisher:
    """Places objects room by room on the occupancy grid (see the module docstring).

    Rules that keep rooms walkable without a search: nothing stands in a door's keep-out;
    furniture against a wall either touches its neighbour (or the corner) or leaves a gap an
    agent fits through (``gap`` cells); free-standing furniture keeps a walkway ring that later
    wall furniture may not enter (chairs beside a table may).
    """

    def __init__(
        self, rng: np.random.Generator, occ: np.ndarray, keepout: np.ndarray, interiors: dict[int, tuple[int, int, int, int]],
        res: float, origin: tuple[float, float], wall_height: float, agent_radius: float,
    ) -> None:
        self.rng = rng
        self.occ = occ
        self.keepout = keepout
        self.interiors = interiors
        self.res = res
        self.origin = origin
        self.wall_height = wall_height
        self.gap = int(np.ceil(2 * agent_radius / res)) + 1
        self.placed: list[_Placed] = []

    def world(self, r: float, c: float) -> tuple[float, float]:
        return self.origin[0] + c * self.res, self.origin[1] + r * self.res

    def furnish(self, room: int, names: list[str]) -> None:
        r0, c0, r1, c1 = self.interiors[room]
        occ = self.occ[r0:r1, c0:c1]
        keep = self.keepout[r0:r1, c0:c1]
        reserve = np.zeros(occ.shape, dtype=bool)
        hung = np.zeros(occ.shape, dtype=bool)
        first = len(self.placed)
        pri = [priors.OBJECTS[n] for n in names]
        order = sorted(range(len(names)), key=lambda k: (_MOUNT_ORDER[pri[k].mount], -pri[k].size[0] * pri[k].size[1], k))
        # One draw per room: size jitter (3), wall order (4), position (3), colour jitter (3).
        u_all = self.rng.random((len(names), 13))
        for k in order:
            o = pri[k]
            u = u_all[k]
            w, d, h = (o.size[0] * (0.9 + 0.2 * u[0]), o.size[1] * (0.9 + 0.2 * u[1]), o.size[2] * (0.9 + 0.2 * u[2]))
            sides = np.argsort(u[3:7])
            base = priors.COLOR_FAMILIES[o.color]
            color = tuple(int(min(255, max(0, base[i] - 18 + int(37 * u[10 + i])))) for i in range(3))
            mount = o.mount
            if mount == "surface":
                # Nothing to rest on: left out (a microwave on the floor would read wrong).
                self._on_surface(room, o, w, d, h, first, u[7:10], color)
                continue
            if mount == "beside":
                if self._beside(room, o, w, d, h, first, occ, keep, u[7], color):
                    continue
                mount = "wall"
            if mount == "free":
                if self._free(room, o, w, d, h, occ, keep, reserve, u[7:9], color):
                    continue
                mount = "wall"
            if mount == "wall":
                self._against_wall(room, o, w, d, h, occ, keep, reserve, sides, u[7], color)
            elif mount == "hung":
                self._hung(room, o, w, d, h, keep, hung, sides, u[7], color)
            else:  # ceiling, flat: anywhere in the room, blocking nothing
                ww, dd = min(w, (c1 - c0) * self.res), min(d, (r1 - r0) * self.res)
                x = self.origin[0] + c0 * self.res + ww / 2 + u[7] * max(0.0, (c1 - c0) * self.res - ww)
                y = self.origin[1] + r0 * self.res + dd / 2 + u[8] * max(0.0, (r1 - r0) * self.res - dd)
                z = self.wall_height - h / 2 if mount == "ceiling" else h / 2
                self.placed.append(_Placed(o.name, room, (x, y, z), (ww, dd, h), color))

    def _block(
        self, room: int, o: priors.ObjectPrior, h: float, occ: np.ndarray, i: int, j: int, a: int, b: int,
        color: tuple[int, int, int], support: int = -1,
    ) -> None:
        r0, c0, _, _ = self.interiors[room]
        occ[i : i + a, j : j + b] = OBJECT
        x, y = self.world(r0 + i + a / 2, c0 + j + b / 2)
        self.placed.append(
            _Placed(o.name, room, (x, y, h / 2), (b * self.res, a * self.res, h), color,
                    (r0 + i, c0 + j, r0 + i + a, c0 + j + b), support)
        )

    def _dims(self, w: float, d: float) -> tuple[int, int]:
        return max(1, int(round(w / self.res))), max(1, int(round(d / self.res)))

    def _against_wall(
        self, room: int, o: priors.ObjectPrior, w: float, d: float, h: float, occ: np.ndarray, keep: np.ndarray,
        reserve: np.ndarray, sides: np.ndarray, pick: float, color: tuple[int, int, int],
    ) -> bool:
        fw, fd = self._dims(w, d)
        taken = occ != FREE
        blocked = taken | keep | reserve
        hh, ww = blocked.shape
        g = self.gap
        for strict in (True, False):
            for side in sides:
                n, depth = (ww, hh) if side < 2 else (hh, ww)
                if fw > n or fd > depth:
                    continue
                band = (slice(0, fd), slice(hh - fd, hh), slice(0, fd), slice(ww - fd, ww))[side]
                ax = 0 if side < 2 else 1
                fb = (blocked[band, :] if side < 2 else blocked[:, band]).any(axis=ax)
                cs = np.zeros(n + 1, dtype=np.int32)
                np.cumsum(fb, out=cs[1:])
                ok = cs[fw:] - cs[:-fw] == 0
                if strict:
                    # Touch the neighbour (or the corner) or leave at least ``g`` free cells.
                    gb = (taken[band, :] if side < 2 else taken[:, band]).any(axis=ax)
                    cg = np.zeros(n + 1, dtype=np.int32)
                    np.cumsum(gb, out=cg[1:])
                    p = np.arange(n - fw + 1)
                    q = p + fw
                    gbp = np.concatenate([[True], gb])  # gbp[p] = cell p-1 taken (wall before 0)
                    gbq = np.concatenate([gb, [True]])  # gbq[q] = cell q taken (wall after n-1)
                    left = gbp[p] | ((p >= g) & (cg[p] - cg[np.maximum(p - g, 0)] == 0))
                    right = gbq[q] | ((q + g <= n) & (cg[np.minimum(q + g, n)] - cg[q] == 0))
                    ok &= left & right
                # The aisle in front of the object (``g`` deep) must be free of furniture.
                fz = min(depth, fd + g)
                front = (slice(fd, fz), slice(hh - fz, hh - fd), slice(fd, fz), slice(ww - fz, ww - fd))[side]
                if strict and fz > fd:
                    # ... and widened by ``g`` to both sides, so that no corner of another
                    # object comes nearer than ``g`` diagonally either (corner pockets).
                    tb = (taken[front, :] if side < 2 else taken[:, front]).any(axis=ax)
                    ct = np.zeros(n + 1, dtype=np.int32)
                    np.cumsum(tb, out=ct[1:])
                    p = np.arange(n - fw + 1)
                    ok &= ct[np.minimum(p + fw + g, n)] - ct[np.maximum(p - g, 0)] == 0
                cand = np.flatnonzero(ok)
                if len(cand) == 0:
                    continue
                pos = int(cand[min(len(cand) - 1, int(pick * len(cand)))])
                if side == 0:
                    i, j, a, b = 0, pos, fd, fw
                    reserve[front, pos : pos + fw] = True
                elif side == 1:
                    i, j, a, b = hh - fd, pos, fd, fw
                    reserve[front, pos : pos + fw] = True
                elif side == 2:
                    i, j, a, b = pos, 0, fw, fd
                    reserve[pos : pos + fw, front] = True
                else:
                    i, j, a, b = pos, ww - fd, fw, fd
                    reserve[pos : pos + fw, front] = True
                self._block(room, o, h, occ, i, j, a, b, color)
                return True
        return False

    def _free(
        self, room: int, o: priors.ObjectPrior, w: float, d: float, h: float, occ: np.ndarray, keep: np.ndarray,
        reserve: np.ndarray, picks: np.ndarray, color: tuple[int, int, int],
    ) -> bool:
        fw, fd = self._dims(w, d)
        walk = WALKWAY + (0.5 if o.category in priors.BESIDE_CATEGORIES else 0.0)  # room for chairs around
        g = max(1, int(round(walk / self.res)))
        blocked = keep | (occ != FREE) | reserve
        hh, ww = blocked.shape
        for a, b in ((fd, fw), (fw, fd)) if picks[1] < 0.5 else ((fw, fd), (fd, fw)):
            # The object with its walkway must fit, which keeps the walkway from the walls too.
            sums = _window_sums(blocked, a + 2 * g, b + 2 * g)
            if sums.size == 0:
                continue
            ii, jj = np.nonzero(sums == 0)
            if len(ii) == 0:
                continue
            k = min(len(ii) - 1, int(picks[0] * len(ii)))
            i, j = int(ii[k]) + g, int(jj[k]) + g
            reserve[i - g : i + a + g, j - g : j + b + g] = True
            self._block(room, o, h, occ, i, j, a, b, color)
            return True
        return False

    def _beside(
        self, room: int, o: priors.ObjectPrior, w: float, d: float, h: float, first: int, occ: np.ndarray,
        keep: np.ndarray, pick: float, color: tuple[int, int, int],
    ) -> bool:
        r0, c0, _, _ = self.interiors[room]
        sups = [
            k for k in range(first, len(self.placed))
            if self.placed[k].cells is not None and not self.placed[k].removed
            and priors.OBJECTS[self.placed[k].name].category in priors.BESIDE_CATEGORIES
        ]
        if not sups:
            return False
        fw, fd = self._dims(w, d)
        g = self.gap
        sk = sups[min(len(sups) - 1, int(pick * len(sups)))]
        sr0, sc0, sr1, sc1 = self.placed[sk].cells  # type: ignore[misc]
        sr0, sr1, sc0, sc1 = sr0 - r0, sr1 - r0, sc0 - c0, sc1 - c0
        # Everything but the support itself must stay ``g`` away (and so must the walls).
        others = occ != FREE
        others[sr0:sr1, sc0:sc1] = False
        blocked = keep | others
        hh, ww = blocked.shape
        s = np.zeros((hh + 1, ww + 1), dtype=np.int32)
        s[1:, 1:] = blocked.cumsum(axis=0, dtype=np.int32).cumsum(axis=1)
        cands = []
        along_x = np.arange(sc0, sc1 - fw + 1)
        along_y = np.arange(sr0, sr1 - fw + 1)
        for a, b, ii, jj in (
            (fd, fw, np.full(len(along_x), sr0 - fd), along_x),  # south side of the support
            (fd, fw, np.full(len(along_x), sr1), along_x),  # north side
            (fw, fd, along_y, np.full(len(along_y), sc0 - fd)),  # west side
            (fw, fd, along_y, np.full(len(along_y), sc1)),  # east side
        ):
            inb = (ii >= g) & (ii <= hh - a - g) & (jj >= g) & (jj <= ww - b - g)
            ii, jj = ii[inb], jj[inb]
            if len(ii) == 0:
                continue
            i0, j0, i1, j1 = ii - g, jj - g, ii + a + g, jj + b + g
            tot = s[i1, j1] - s[i0, j1] - s[i1, j0] + s[i0, j0]
            for i, j in zip(ii[tot == 0], jj[tot == 0]):
                cands.append((int(i), int(j), a, b))
        if not cands:
            return False
        i, j, a, b = cands[int(self.rng.integers(len(cands)))]
        self._block(room, o, h, occ, i, j, a, b, color, support=sk)
        return True

    def _on_surface(
        self, room: int, o: priors.ObjectPrior, w: float, d: float, h: float, first: int, picks: np.ndarray,
        color: tuple[int, int, int],
    ) -> bool:
        sups = []
        supports = priors.SURFACE_SUPPORTS.get(o.name, priors.SUPPORT_CATEGORIES)
        for k in range(first, len(self.placed)):
            p = self.placed[k]
            if p.cells is None or p.removed or priors.OBJECTS[p.name].category not in supports:
                continue
            if p.size[2] <= 1.2 and min(p.size[0], p.size[1]) >= min(w, d) and max(p.size[0], p.size[1]) >= max(w, d):
                sups.append(k)
        if not sups:
            return False
        sk = sups[min(len(sups) - 1, int(picks[0] * len(sups)))]
        s = self.placed[sk]
        sw, sd = (w, d) if s.size[0] >= s.size[1] else (d, w)
        x = s.position[0] + (picks[1] - 0.5) * max(0.0, s.size[0] - sw)
        y = s.position[1] + (picks[2] - 0.5) * max(0.0, s.size[1] - sd)
        z = s.size[2] + h / 2
        self.placed.append(_Placed(o.name, room, (x, y, z), (sw, sd, h), color, support=sk))
        return True

    def _hung(
        self, room: int, o: priors.ObjectPrior, w: float, d: float, h: float, keep: np.ndarray, hung: np.ndarray,
        sides: np.ndarray, pick: float, color: tuple[int, int, int],
    ) -> bool:
        r0, c0, r1, c1 = self.interiors[room]
        fw = max(1, int(round(w / self.res)))
        z = min(o.elevation + h / 2, self.wall_height - h / 2)
        for side in sides:
            along = (keep[0] | hung[0], keep[-1] | hung[-1], keep[:, 0] | hung[:, 0], keep[:, -1] | hung[:, -1])[side]
            n = len(along)
            if fw > n:
                continue
            cs = np.zeros(n + 1, dtype=np.int32)
            np.cumsum(along, out=cs[1:])
            ok = np.flatnonzero(cs[fw:] - cs[:-fw] == 0)
            if len(ok) == 0:
                continue
            p = int(ok[min(len(ok) - 1, int(pick * len(ok)))])
            if side == 0:
                hung[0, p : p + fw] = True
                x, y = self.world(r0, c0 + p + fw / 2)
                pos, size = (x, y + d / 2, z), (fw * self.res, d, h)
            elif side == 1:
                hung[-1, p : p + fw] = True
                x, y = self.world(r1, c0 + p + fw / 2)
                pos, size = (x, y - d / 2, z), (fw * self.res, d, h)
            elif side == 2:
                hung[p : p + fw, 0] = True
                x, y = self.world(r0 + p + fw / 2, c0)
                pos, size = (x + d / 2, y, z), (d, fw * self.res, h)
            else:
                hung[p : p + fw, -1] = True
                x, y = self.world(r0 + p + fw / 2, c1)
                pos, size = (x - d / 2, y, z), (d, fw * self.res, h)
            self.placed.append(_Placed(o.name, room, pos, size, color))
            return True
        return False

    def remove(self, k: int) -> None:
        """Take object ``k`` out (and whatever rests on or stands beside it)."""
        p = self.placed[k]
        if p.removed:
            return
        p.removed = True
        if p.cells is not None:
            r0, c0, r1, c1 = p.cells
            self.occ[r0:r1, c0:c1] = FREE
        for j in range(k + 1, len(self.placed)):
            if self.placed[j].support == k:
                self.remove(j)


def _sample_object_names(
    rng: np.random.Generator, room_types: list[str], density: float, outlier_rate: float
) -> list[list[str]]:
    """Object names per room from :data:`priors.ROOM_OBJECTS`, with outliers moved to other rooms."""
    per_room: list[list[str]] = [[] for _ in room_types]
    owners: list[int] = []
    names: list[str] = []
    for ri, t in enumerate(room_types):
        entries = priors.ROOM_OBJECTS.get(t, ())
        if not entries or density <= 0:
            continue
        p = np.array([e[1] for e in entries]) * density
        lo = np.array([e[2][0] for e in entries])
        hi = np.array([e[2][1] for e in entries])
        # density > 1 adds whole extra draws: floor(p) sure draws plus one with probability frac(p).
        draws = np.floor(p).astype(int) + (rng.random(len(p)) < p - np.floor(p))
        counts = draws * rng.integers(lo, hi + 1)
        for k in np.flatnonzero(counts):
            names.extend([entries[k][0]] * int(counts[k]))
            owners.extend([ri] * int(counts[k]))
    if names and len(room_types) > 1 and outlier_rate > 0:
        move = rng.random(len(names)) < outlier_rate
        other = rng.integers(0, len(room_types) - 1, size=len(names))
        for k in np.flatnonzero(move):
            owners[k] = int(other[k] + (other[k] >= owners[k]))  # any room but its own
    for n, r in zip(names, owners):
        per_room[r].append(n)
    return per_room


def _standable(free: np.ndarray, radius: float, res: float) -> np.ndarray:
    """Cells whose centre is at least ``radius`` from every blocked cell's boundary.

    The same cells as :func:`lingonav.world.geodesic.traversable_mask` (there: an exact
    distance transform), found here by eroding with a disc, which is several times faster
    on house grids: a cell qualifies when no blocked cell centre is nearer than
    ``radius / res + 0.5`` cells; then the same 2x2 opening drops one-cell slivers (when
    cells are smaller than the radius).
    """
    if radius <= 0:
        return free
    reach = radius / res + 0.5 - 1e-9
    k = int(np.ceil(reach))
    dy, dx = np.mgrid[-k : k + 1, -k : k + 1]
    disc = dx * dx + dy * dy < reach * reach
    eroded = ndimage.binary_erosion(free, structure=disc, border_value=0)
    if res >= radius:
        return eroded
    return ndimage.binary_opening(eroded, structure=np.ones((2, 2), dtype=bool))


def _connectivity_fix(occ: np.ndarray, room_ids: np.ndarray, furn: _Furnisher, radii: list[float], res: float, n_rooms: int) -> int:
    """Remove furniture until, for every radius, the standable cells form one region that
    reaches every room. Returns the number of objects taken out.

    The object taken out is the most recently placed one touching a stray region (and, when
    there is one, also the main region: it is what separates them).
    """
    removed = 0
    m = int(np.ceil(max(radii) / res)) + 1
    h, w = occ.shape
    for _ in range(500):
        free = occ == FREE
        stray: np.ndarray | None = None
        main_mask: np.ndarray | None = None
        for radius in radii:
            mask = _standable(free, radius, res)
            per_room = np.bincount(room_ids[mask].astype(np.int64) + 1, minlength=n_rooms + 1)[1:]
            empty = np.flatnonzero(per_room == 0)
            if len(empty):
                stray = room_ids == empty[0]
                break
            labels, n = ndimage.label(mask)
            if n > 1:
                sizes = np.bincount(labels.ravel())
                sizes[0] = 0
                main = int(np.argmax(sizes))
                sizes[main] = 0
                stray = labels == int(np.argmax(sizes))
                main_mask = labels == main
                break
        if stray is None:
            return removed
        touching, separating = [], []
        for k, p in enumerate(furn.placed):
            if p.cells is None or p.removed:
                continue
            r0, c0, r1, c1 = p.cells
            win = (slice(max(0, r0 - m), min(h, r1 + m)), slice(max(0, c0 - m), min(w, c1 + m)))
            if stray[win].any():
                touching.append(k)
                if main_mask is not None and main_mask[win].any():
                    separating.append(k)
        cands = separating or touching
        if not cands:
            raise RuntimeError("house layout is disconnected without furniture")  # a layout bug
        furn.remove(cands[-1])
        removed += 1
    raise RuntimeError("could not make the house connected")


def generate_house(
    seed: int,
    *,
    rooms: int | tuple[int, int] = (5, 10),
    resolution: float = 0.1,
    wall_thickness: float = 0.1,
    object_density: float = 1.0,
    outlier_rate: float = priors.OUTLIER_RATE,
    house_id: str | None = None,
    agent_radius: float = 0.18,
    wall_height: float = 2.5,
    navgraph: bool = True,
    navgraph_spacing: float = 1.5,
) -> Scene:
    """Generate one procedural house (see the module docstring for the layout rules).

    Args:
        seed: non-negative integer; the same seed and options give the same Scene (and the
            same bytes through :func:`lingonav.world.io.save_scene`).
        rooms: exact number of rooms, or a ``(min, max)`` range to draw from (inclusive);
            3 to :data:`~lingonav.world.priors.MAX_ROOMS`. Hallways, closets, porches and
            balconies count as rooms.
        resolution: metres per grid cell (at most 0.25).
        wall_thickness: metres, rounded to whole cells (at least one).
        object_density: multiplies every object's probability of appearing (0 = empty house;
            above 1, extra copies).
        outlier_rate: fraction of objects moved to a random other room.
        house_id: scene id; defaults to ``"house_<seed:06d>"``.
        agent_radius: furniture is placed so that a disc of this radius (metres) can reach
            every room.
        wall_height: metres (ceiling lights hang from it; the renderer uses it).
        navgraph: build the viewpoint graph (:func:`lingonav.world.viewpoints.build_navgraph`).
        navgraph_spacing: target distance between viewpoints, metres.

    Raises:
        OptionError: naming the option, for values that cannot be met.
    """
    lo, hi = _validate(
        seed, rooms, resolution, wall_thickness, object_density, outlier_rate, agent_radius, wall_height, navgraph_spacing
    )
    seed = int(seed)
    res = float(resolution)
    rng = np.random.default_rng(seed)
    n_rooms = int(rng.integers(lo, hi + 1))
    program = priors.room_program(n_rooms, rng)
    t = max(1, int(round(wall_thickness / res)))
    hw = (t - 1) // 2  # a wall at line X occupies cells [X - hw, X - hw + t)
    b = _Builder(program, rng, res, t)
    b.build()

    # Shift wall lines so the footprint starts after one OUTSIDE cell.
    rect_arr = np.array([b.rects[i] for i in range(n_rooms)], dtype=np.int64)
    shift_x = 1 + hw - int(rect_arr[:, 0].min())
    shift_y = 1 + hw - int(rect_arr[:, 1].min())
    rect_arr += np.array([shift_x, shift_y, shift_x, shift_y])
    rects = [tuple(int(v) for v in r) for r in rect_arr]
    width = int(rect_arr[:, 2].max()) - hw + t + 1
    height = int(rect_arr[:, 3].max()) - hw + t + 1
    occ = np.full((height, width), OUTSIDE, dtype=np.uint8)
    room_ids = np.full((height, width), -1, dtype=np.int16)
    for x0, y0, x1, y1 in rects:
        occ[y0 - hw : y1 - hw + t, x0 - hw : x1 - hw + t] = WALL
    interiors: dict[int, tuple[int, int, int, int]] = {}
    for i, (x0, y0, x1, y1) in enumerate(rects):
        r0, c0, r1, c1 = y0 - hw + t, x0 - hw + t, y1 - hw, x1 - hw
        interiors[i] = (r0, c0, r1, c1)
        occ[r0:r1, c0:c1] = FREE
        room_ids[r0:r1, c0:c1] = i
    origin = (0.0, 0.0)

    def wx(line: float) -> float:  # wall-line / cell-edge coordinate to metres
        return round(origin[0] + line * res, 6)

    def wy(line: float) -> float:
        return round(origin[1] + line * res, 6)

    # Doors.
    keepout = np.zeros_like(occ, dtype=bool)
    kd = max(1, int(round(DOOR_CLEARANCE / res)))
    margin = max(1, int(round(0.15 / res)))
    min_door = max(2, int(round(0.7 / res)))
    doors: list[Door] = []
    door_widths = priors.DOOR_WIDTHS
    for a, bb, kind in b.doors:
        wall = _shared_wall(rects[a], rects[bb])
        if wall is None:
            raise RuntimeError(f"rooms {a} and {bb} do not share a wall")  # a layout bug
        axis, line, s0, s1 = wall
        lo_c, hi_c = s0 - hw + t + margin, s1 - hw - margin
        wc = min(max(min_door, int(round(rng.uniform(*door_widths[kind]) / res))), hi_c - lo_c)
        if wc < min_door:
            raise RuntimeError(f"no room for a door between rooms {a} and {bb}")  # a layout bug
        d0 = int(rng.integers(lo_c, hi_c - wc + 1))
        w0, w1 = line - hw, line - hw + t  # the wall's cells across
        if axis == "x":
            occ[d0 : d0 + wc, w0:w1] = FREE
            room_ids[d0 : d0 + wc, w0:w1] = bb
            keepout[max(0, d0 - 1) : d0 + wc + 1, max(0, w0 - kd) : w1 + kd] = True
            cx = line - hw + t / 2
            p0, p1 = (wx(cx), wy(d0)), (wx(cx), wy(d0 + wc))
        else:
            occ[w0:w1, d0 : d0 + wc] = FREE
            room_ids[w0:w1, d0 : d0 + wc] = bb
            keepout[max(0, w0 - kd) : w1 + kd, max(0, d0 - 1) : d0 + wc + 1] = True
            cy = line - hw + t / 2
            p0, p1 = (wx(d0), wy(cy)), (wx(d0 + wc), wy(cy))
        doors.append(Door(len(doors), (a, bb), p0, p1))

    # Front door on an outer wall, when it does not lead onto a porch: recorded in meta.
    front_door: dict[str, Any]
    if b.front is None:
        porch = next(i for i, p in enumerate(program) if p.type == "porch")
        d = next(d for d in doors if d.rooms[1] == porch)
        front_door = {"room": d.rooms[0], "to": porch, "door": d.id, "p0": list(d.p0), "p1": list(d.p1)}
    else:
        room, side = b.front
        x0, y0, x1, y1 = rects[room]
        wc = max(min_door, int(round(rng.uniform(*door_widths["opening"]) / res)))
        if side == "south":
            lo_c, hi_c = x0 - hw + t + margin, x1 - hw - margin
            d0 = int(rng.integers(lo_c, max(lo_c, hi_c - wc) + 1))
            cy = y0 - hw + t / 2
            p0, p1 = (wx(d0), wy(cy)), (wx(d0 + wc), wy(cy))
        else:
            lo_c, hi_c = y0 - hw + t + margin, y1 - hw - margin
            d0 = int(rng.integers(lo_c, max(lo_c, hi_c - wc) + 1))
            cx = x0 - hw + t / 2
            p0, p1 = (wx(cx), wy(d0)), (wx(cx), wy(d0 + wc))
        front_door = {"room": room, "to": None, "door": None, "p0": list(p0), "p1": list(p1)}

    # Objects.
    furn = _Furnisher(rng, occ, keepout, interiors, res, origin, wall_height, agent_radius)
    names = _sample_object_names(rng, [p.type for p in program], object_density, outlier_rate)
    for i in range(n_rooms):
        if names[i]:
            furn.furnish(i, names[i])
    # Radius 0 (free space in one piece) and the agent's radius (every room reachable).
    radii = sorted({0.0, float(agent_radius)})
    removed = _connectivity_fix(occ, room_ids, furn, radii, res, n_rooms)

    kept = [p for p in furn.placed if not p.removed]
    # Round to the micrometre in one go: exact, short JSON numbers.
    boxes = np.round(np.array([(*p.position, *p.size) for p in kept], dtype=float).reshape(-1, 6), 6).tolist()
    objects = [
        SceneObject(k, p.name, priors.OBJECTS[p.name].category, tuple(bx[:3]), tuple(bx[3:]), p.room, p.color)  # type: ignore[arg-type]
        for k, (p, bx) in enumerate(zip(kept, boxes))
    ]

    counts: dict[str, int] = {}
    room_list: list[Room] = []
    for i, p in enumerate(program):
        counts[p.type] = counts.get(p.type, 0) + 1
    seen: dict[str, int] = {}
    for i, p in enumerate(program):
        seen[p.type] = seen.get(p.type, 0) + 1
        name = p.type if counts[p.type] == 1 else f"{p.type} {seen[p.type]}"
        if p.type == "bathroom" and p.parent is not None:
            name = f"ensuite {name}"
        x0, y0, x1, y1 = rects[i]
        ax0, ay0 = wx(x0 - hw + t / 2), wy(y0 - hw + t / 2)
        ax1, ay1 = wx(x1 - hw + t / 2), wy(y1 - hw + t / 2)
        room_list.append(Room(i, p.type, [[ax0, ay0], [ax1, ay0], [ax1, ay1], [ax0, ay1]], 0, name))

    sid = house_id if house_id is not None else f"house_{seed:06d}"
    meta = {
        "generator": GENERATOR,
        "generator_version": GENERATOR_VERSION,
        "seed": seed,
        "options": {
            "rooms": [lo, hi],
            "resolution": res,
            "wall_thickness": float(wall_thickness),
            "object_density": float(object_density),
            "outlier_rate": float(outlier_rate),
            "agent_radius": float(agent_radius),
            "wall_height": float(wall_height),
            "navgraph_spacing": float(navgraph_spacing),
        },
        "layout": b.layout,
        "wall_cells": t,
        "front_door": front_door,
        "sub_rooms": {str(i): p.parent for i, p in enumerate(program) if p.parent is not None},
        "objects_removed_for_walkability": removed,
    }
    scene = Scene(
        id=sid, kind="house", resolution=res, origin=origin, occupancy=occ, room_ids=room_ids,
        rooms=room_list, doors=doors, objects=objects, wall_height=float(wall_height), meta=meta,
    )
    if navgraph:
        # The graph's clearance never exceeds the radius the furniture was placed for.
        scene.navgraph = build_navgraph(scene, spacing=navgraph_spacing, agent_radius=min(0.1, float(agent_radius)))
    return scene
