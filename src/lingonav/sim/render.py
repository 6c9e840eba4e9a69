"""A batched 2.5-D raycasting renderer over a Scene's grids: RGB, depth and semantics.

The world the renderer sees is the Scene's occupancy grid extruded upwards: ``WALL`` cells are
solid from the floor (``z = 0``) to ``scene.wall_height``; every other cell is open space with
a floor at ``z = 0`` and, inside the house, a ceiling at ``scene.wall_height``. Cells marked
``OUTSIDE`` (and open cells of no room) have ground but no ceiling: looking up there shows the
sky. Outside the grid there is nothing. Door openings need no special case: there is no wall
in the door gap, so the next room shows through it; wall cells next to a door opening get a
door-frame colour. Objects are axis-aligned boxes (:class:`~lingonav.world.scene.SceneObject`
``position`` is the box centre, ``size`` its extents) rasterised into a per-scene grid of
object ids with a height table, so a low object shows the wall behind it and its top face is
seen from above.

Camera model: a pinhole camera at ``(x, y, camera_height)`` with square pixels, horizontal
field of view ``hfov_deg``; headings follow the lingonav convention (radians, 0 = facing +y,
clockwise, forward = ``(sin h, cos h)``) and pitch is positive looking up. The camera is a true
rotation (not a Doom-style y-shear): at zero pitch every image column is one vertical plane,
so it is rendered with one 2-D ray per column (Wolfenstein-style DDA, the fast path). At
non-zero pitch an image column is no longer one vertical plane (the rays of a column turn
apart towards the image's top or bottom), so tilted views share rays differently (below).

Depth convention: by default ``depth`` is the **z-depth along the optical axis** (as in
Habitat and OpenGL), not the Euclidean distance along the pixel's ray;
``RenderConfig(depth_mode="ray")`` gives the ray distance instead. ``far`` is a clip plane on
z-depth: surfaces beyond it are not drawn, and pixels that see nothing (beyond ``far``, the
sky, off the grid) get depth ``far`` and semantic ``-1``, coloured black (sky blue for the
sky). Depth values are clipped to ``[near, far]``.

Semantics: ``semantic_room`` holds the room-type index (:data:`lingonav.world.vocab.ROOM_TYPE_INDEX`,
unknown types count as ``"other room"``) of the room seen -- for a wall the room on the
viewer's side, for floor and ceiling the room of that cell, for an object the room it stands
in; ``semantic_object`` holds the object id. Where object boxes overlap, a grid cell shows the
tallest box standing on the floor (a table over a rug), else the lowest one.

Empty-space skipping: each open cell stores its Chebyshev distance (in cells) to the nearest
solid cell; a ray standing in a cell with clearance ``k`` jumps ``k - 1`` cells at once,
which is exact (it can only skip open cells) and makes long corridors cheap.

Appearance: room types share every material. A house draws its scheme -- a few paints and floor
finishes -- from tables shared by all room types (seeded by ``scene.meta["seed"]`` or the scene
id, and ``RenderConfig.seed``); each room then takes one paint, one floor finish and a wall and
floor pattern (stripes, tiles, wainscot, bricks, planks, carpet...), seeded by the house and the
room id, never by its type. The type only tilts the odds the way real houses do (tiles likelier
in bathrooms and kitchens, concrete in garages, carpet in bedrooms), so one type looks different
from house to house, two types can look the same within a house, and a room's type has to be
told from its objects and layout, not its colours. Patterns are baked per room into 64 x 64
texture tiles (walls: wall height by 1 m; floors: 1 m x 1 m). Shading: brightness falls with
z-depth (tabulated every 1/32 m), x-facing faces are darker than y-facing ones, box tops
brighter than their sides. The same inputs always give identical frames, whatever the batch
size or thread count.

Tilted cameras (non-zero pitch): what a pixel sees depends only on its ray's horizontal
direction (the 2-D ray through the grid: every pixel of one image line through the vertical
vanishing point shares it) and its slope. Two ways to draw them (``RenderConfig.tilt``):

* ``"columns"`` (the default): the image lines through the vanishing point become columns. The
  horizontal directions are cut into buckets no wider than a pixel of any row that reaches them
  (:func:`tilt_column_spans`, cached per pitch); each bucket casts one 2-D DDA, as a level
  column does, and each of its pixels is drawn along it with the pixel's own slope and
  z-depth. **The bound:** every pixel is exactly the image of one ray, the ray through a point
  of the image plane at most half a pixel from the pixel's centre along its row (its height
  exact); ``Renderer.snapped_x`` gives those points and the tests check the image against the
  per-pixel path cast through them, bit for bit. Against the exact image, edges and textures
  move by up to half a pixel (0.18 px on average): at +-30 degrees ``benchmarks/render_bench.py``
  finds, at 128x128, 0.13 % of semantic labels changed (nearly all to a neighbour's along the
  row) and depth changed by a median of 0.3 mm (99th percentile 2.7 cm; metres only at
  occlusion edges), and 7-11 % of RGB pixels changed at 64x64 and 128x128. It costs about 1.6
  times a level view (the exact path 2.2-3.1x) and compiles in about 7 s instead of 20-26 s.
* ``"exact"``: the image of one ray per pixel, through shared *sample rays*, below.

The exact way: each frame casts 2-D *sample rays* around the heading and records what each crosses: every run of cells of one box (its entry and exit grid lines) and
the first wall face (or the grid's edge). A pixel takes the pair of neighbouring sample rays
whose angles bracket its own, and the pair's *certificate* says how far every ray between them
crosses exactly the pair's cells: then the pixel's hit is found from the pair's grid lines with
the pixel's own ray, for every distance, hit point, floor point and texture coordinate, with the
same formulas as the per-pixel ray, so the image is the per-pixel image, not an approximation
(floor and ceiling pixels bit for bit by construction; a wall's distance comes from its grid
line rather than the walk's running sum, which could differ in the last bit -- the tests and the
benchmark find no differing pixel). Two certificates, the better one wins: (1) the two rays cross
the same lines less than a cell apart, so no cell fits between them; (2) the triangle between
the two rays holds no solid cell but the cells of the boxes both cross (each box's cells filling
a rectangle, entered and left through the same grid lines: a summed-area table of solid cells
counts them) and the wall face both end on is wall all the way between them, so every ray
between crosses those boxes through those lines and ends on that face, however far apart the
two rays are. Either holds to the end (the pair agrees on everything), or up to the first
crossing they disagree on. Sample rays start ``_TILT_STEP`` apart; an interval whose certificate
stops short of its pixels' walks (to the floor, ceiling or ``far``) is halved, depth first,
until it does or fewer than ``_TILT_MIN_PIXELS`` pixels are left between its rays; a pixel its
pair does not cover walks the grid itself from the distance the certificate reaches (from the
camera when none: then exactly the per-pixel ray). Rows that turn more than 80 degrees from the
heading (pitch plus half the vertical field of view near 90 degrees) and cameras outside the grid
use one ray per pixel (in both ways). ``benchmarks/render_bench.py`` checks the images against the
per-pixel path.

Speed: numba kernels parallel over (frame, block of 8 columns), tilted frames over frames
(columns) or (frame, band of rows) (exact), with per-scene tables cached in ``scene.cache``; ``render(..., out=)`` reuses
buffers. A render on one thread calls serial twins of the kernels (numba's pool would still
hand a one-thread loop to a worker and wait for it). ``RenderConfig.threads`` caps the thread
count; small jobs run on one thread and large ones on more only while that is measured to be
faster (see :class:`_ThreadPolicy`).
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
import time
import types
import zlib
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
from numba import njit, prange
from scipy import ndimage

from lingonav.errors import OptionError
from lingonav.jit import announce_compile, parallel_guard
from lingonav.world.scene import OUTSIDE, WALL, Scene
from lingonav.world.vocab import ROOM_TYPE_INDEX

__all__ = [
    "OUTPUTS",
    "RenderConfig",
    "Renderer",
    "panorama_view_angles",
    "visible_objects",
]

#: Names of the arrays a render can produce.
OUTPUTS: tuple[str, ...] = ("rgb", "depth", "semantic_room", "semantic_object")

# Cell codes of the renderer's grid.
_OPEN = 0  # open space with floor and ceiling
_WALL = 1
_FRAME = 2  # wall cell next to a door opening
_OUTDOOR = 3  # open space with ground and sky

# Hit kinds passed to the pixel writer.
_K_NOTHING = 0
_K_WALL = 1
_K_FRAME = 2
_K_FLOOR = 3
_K_CEILING = 4
_K_GROUND = 5
_K_SKY = 6
_K_OBJ_SIDE = 7
_K_OBJ_TOP = 8
_K_OBJ_BOTTOM = 9

# Texture sizes: walls are baked over the wall height (z) and a 1 m period along the wall (u),
# floors over a 1 m x 1 m tile; patterns use whole counts per metre, so tiles are seamless.
_TEX_Z = 64
_TEX_U = 64
_TEX_F = 64
# Columns per task of the zero-pitch kernel (amortises the call).
_COLUMN_BLOCK = 8
# Below this many pixels per thread a render uses fewer threads (see _ThreadPolicy). At 32768
# (64x64, batch 16) forced 2 threads only broke even (0.98-1.01x of one, render_bench), so the
# policy's probing there made it slower than one thread (0.92-0.94x).
_PIXELS_PER_THREAD = 65536
# The thread policy (_ThreadPolicy): after _THREAD_PROBE large renders of one kernel on the
# faster count it probes the other for _PROBE_CALLS renders, the interval doubling up to
# _THREAD_PROBE_MAX while probes agree; it compares medians of the last _THREAD_WINDOW timings.
_THREAD_PROBE = 16
_THREAD_PROBE_MAX = 256
_PROBE_CALLS = {False: 3, True: 6}  # one thread / several: the pool takes renders to warm up
_PROBE_SKIP = {False: 1, True: 2}  # timings not kept at the start of a run
_THREAD_WINDOW = 5
# Distance shading by z-depth, tabulated every 1/_LIGHT_RES m (identical in both kernels).
_LIGHT_RES = 32.0
# Tilted views (see "Tilted cameras" above): sample-ray events, kinds and limits.
_EV_RUN = 1  # a run of cells of one box
_EV_WALL = 2  # the first wall face (the end)
_EV_EXIT = 3  # the grid's edge (the end)
_EV_LIMIT = 4  # the distance no pixel's ray can reach (the end)
_TILT_MAXEV = 24  # events per sample ray; a ray with more leaves its pixels to their own rays
_TILT_BAND_PIXELS = 32768  # a tilted frame is split into row bands of about this many pixels
_TILT_POOL = 192  # rays a band may add by halving intervals
_TILT_LIST = 2048  # pixels a band hands from pass to pass at a time (>= 2 rows)
_TILT_STEP = math.radians(6.0)  # angle between neighbouring coarse sample rays
_TILT_MARGIN = 1.5  # cells (> sqrt 2, the diagonal of a cell)
_TILT_MIN_PIXELS = 24.0  # an interval holding fewer pixels (an estimate) is not halved: its pixels walk on from where its certificate ends (render_bench: 4-8 % faster than 12, same images)
_TILT_DEPTH = 24  # halvings of one coarse interval at most
_SPAN_CACHE = 64  # pitches whose columns a Renderer keeps (tilt="columns")
_TILT_MAX_ANGLE = math.radians(80.0)  # rows turning further than this from the heading: own rays

# Materials. Every room type draws from the same tables: a house picks a few paints and floor
# finishes (its scheme), and each room takes one of them, so a colour or a pattern never names
# a room type. Only realistic tendencies remain (tiles are likelier in wet rooms, bare concrete
# in garages and utility rooms, carpet in bedrooms), each a weight, never a code.
#
# Wall patterns (index into `_wall_pattern`): 0 plain, 1 vertical stripes, 2 bands, 3 tiles,
# 4 wainscot, 5 checker, 6 noise blocks, 7 diagonal stripes, 8 bricks, 9 dots.
_WALL_PATTERN_WEIGHTS = np.array([6.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.8, 0.5])
# Floor patterns (index into `_floor_pattern`): 0 plain (concrete), 1 planks, 2 tiles, 3 checker, 4 carpet.
_FLOOR_PATTERN_WEIGHTS = np.array([1.0, 3.0, 1.5, 0.6, 2.0])
# Tendencies: multipliers of those weights for some room types (absent types: 1).
_WET_ROOMS = ("bathroom", "toilet", "kitchen", "laundry room", "spa")
_WALL_TENDENCY: dict[str, dict[int, float]] = {t: {3: 2.0} for t in _WET_ROOMS}
_FLOOR_TENDENCY: dict[str, dict[int, float]] = {
    **{t: {2: 2.0, 4: 0.3} for t in _WET_ROOMS},
    "garage": {0: 3.0, 4: 0.2}, "utility room": {0: 2.0},
    "bedroom": {4: 1.5}, "closet": {4: 1.5},
}  # fmt: skip
# Shared paints (HSV ranges): whites, creams, greys, muted pastels and a few stronger accents.
_PAINT_HSV: tuple[tuple[tuple[float, float], tuple[float, float], tuple[float, float]], ...] = (
    ((0.08, 0.14), (0.02, 0.10), (0.85, 0.96)),  # off-white
    ((0.10, 0.16), (0.12, 0.25), (0.78, 0.92)),  # cream / beige
    ((0.00, 1.00), (0.00, 0.05), (0.55, 0.85)),  # grey
    ((0.52, 0.62), (0.15, 0.35), (0.65, 0.88)),  # pale blue
    ((0.22, 0.38), (0.12, 0.30), (0.60, 0.85)),  # sage green
    ((0.95, 1.05), (0.12, 0.30), (0.70, 0.90)),  # dusty pink
    ((0.70, 0.80), (0.10, 0.25), (0.62, 0.85)),  # lavender
    ((0.05, 0.10), (0.35, 0.60), (0.55, 0.80)),  # terracotta / ochre
    ((0.45, 0.52), (0.25, 0.50), (0.45, 0.70)),  # teal
    ((0.60, 0.68), (0.35, 0.55), (0.35, 0.55)),  # navy accent
)
# Shared floor finishes (HSV ranges): woods, stone greys, tans, dark slate.
_FLOOR_HSV: tuple[tuple[tuple[float, float], tuple[float, float], tuple[float, float]], ...] = (
    ((0.05, 0.10), (0.40, 0.65), (0.35, 0.60)),  # mid wood
    ((0.07, 0.12), (0.25, 0.45), (0.60, 0.80)),  # light wood
    ((0.03, 0.08), (0.45, 0.70), (0.20, 0.38)),  # dark wood
    ((0.00, 1.00), (0.00, 0.06), (0.45, 0.75)),  # stone grey
    ((0.09, 0.14), (0.15, 0.35), (0.55, 0.80)),  # tan / sand
    ((0.55, 0.65), (0.05, 0.15), (0.25, 0.45)),  # slate
    ((0.00, 1.00), (0.00, 0.04), (0.80, 0.92)),  # pale tile white
)
# Paints and floor finishes one house uses (its scheme), drawn from the shared tables.
_HOUSE_PAINTS = 4
_HOUSE_FLOORS = 3

_SKY_RGB = (150.0, 185.0, 225.0)
_GROUND_RGB = ((92.0, 120.0, 70.0), (70.0, 95.0, 55.0))
_EXTERIOR_WALL_RGB = ((196.0, 186.0, 170.0), (150.0, 140.0, 128.0))


@dataclass(frozen=True)
class RenderConfig:
    """What and how to render.

    Attributes:
        width, height: image size in pixels.
        hfov_deg: horizontal field of view; the vertical one follows from square pixels.
        camera_height: metres above the floor (Habitat's PointNav agent uses 0.88).
        near, far: depth clip range in metres (z-depth); nothing is drawn beyond ``far`` and
            pixels that see nothing report ``far``.
        outputs: which of :data:`OUTPUTS` to produce.
        depth_mode: ``"z"`` (z-depth along the optical axis, default) or ``"ray"``
            (Euclidean distance along the pixel's ray).
        seed: extra seed mixed into the per-house appearance variation.
        door_frames: colour wall cells next to door openings as door frames.
        threads: the most numba threads a render may use (``None``: as many as numba has,
            ``numba.get_num_threads()``, and the process may run on). A render uses fewer
            when its job is too small to gain from them (under ``_PIXELS_PER_THREAD`` pixels
            per thread) or when, measured on this machine during this session, more
            threads rendered slower than one (a loaded machine); see the module docstring,
            "Speed". Images never depend on the thread count.
        tilt: how views with a non-zero pitch (LOOK_UP / LOOK_DOWN) are drawn. ``"columns"``:
            pixels share 2-D rays as a level view's columns do, each pixel on a ray at most
            half a pixel (along its row) from its own, its vertical slope its own
            (:func:`tilt_column_spans`; module docstring, "Tilted cameras"). ``"exact"``:
            every pixel on its own ray (the image of one ray per pixel), from shared sample
            rays where a certificate allows.
    """

    width: int = 64
    height: int = 64
    hfov_deg: float = 90.0
    camera_height: float = 1.25
    near: float = 0.0
    far: float = 15.0
    outputs: tuple[str, ...] = OUTPUTS
    depth_mode: Literal["z", "ray"] = "z"
    seed: int = 0
    door_frames: bool = True
    threads: int | None = None
    tilt: Literal["columns", "exact"] = "columns"

    def __post_init__(self) -> None:
        if int(self.width) < 1 or int(self.height) < 1:
            raise OptionError("width/height", f"must be >= 1, got {self.width}x{self.height}")
        if not 0.0 < float(self.hfov_deg) < 180.0:
            raise OptionError("hfov_deg", f"must be in (0, 180), got {self.hfov_deg}")
        if not 0.0 <= float(self.near) < float(self.far):
            raise OptionError("near/far", f"need 0 <= near < far, got near={self.near}, far={self.far}")
        if not isinstance(self.outputs, tuple):
            object.__setattr__(self, "outputs", tuple(self.outputs))
        unknown = [o for o in self.outputs if o not in OUTPUTS]
        if unknown or not self.outputs:
            raise OptionError("outputs", f"unknown or empty {unknown or list(self.outputs)}; choose from {', '.join(OUTPUTS)}")
        if self.depth_mode not in ("z", "ray"):
            raise OptionError("depth_mode", f"must be 'z' or 'ray', got {self.depth_mode!r}")
        if self.tilt not in ("columns", "exact"):
            raise OptionError("tilt", f"must be 'columns' or 'exact', got {self.tilt!r}")
        if self.threads is not None and (isinstance(self.threads, bool) or int(self.threads) != self.threads or int(self.threads) < 1):
            raise OptionError("threads", f"must be None or an integer >= 1, got {self.threads!r}")

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view implied by square pixels."""
        t = math.tan(math.radians(self.hfov_deg) / 2.0) * self.height / self.width
        return math.degrees(2.0 * math.atan(t))


# --------------------------------------------------------------------------------------------
# Per-scene tables
# --------------------------------------------------------------------------------------------
@dataclass
class _SceneTables:
    """Everything the kernels read about one scene, derived once and cached on the Scene."""

    code: np.ndarray  # uint8 (H, W) cell codes
    room: np.ndarray  # int16 (H, W) style row of each cell (room index, or the exterior row)
    obj: np.ndarray  # int32 (H, W) object row, -1 none
    clear: np.ndarray  # uint8 (H, W) Chebyshev clearance in cells (0 = solid), capped at 255
    style_type: np.ndarray  # int16 (R+1,) room-type index of each style row (-1 exterior)
    wall_pat: np.ndarray  # int64 (R+1,)
    wall_freq: np.ndarray  # float64 (R+1,)
    wall_a: np.ndarray  # float64 (R+1, 3)
    wall_b: np.ndarray
    floor_pat: np.ndarray
    floor_freq: np.ndarray
    floor_a: np.ndarray
    floor_b: np.ndarray
    ceil: np.ndarray  # float64 (R+1, 3)
    frame_rgb: np.ndarray  # float64 (3,)
    obj_id: np.ndarray  # int32 (n,)
    obj_zmin: np.ndarray  # float64 (n,)
    obj_zmax: np.ndarray
    obj_rgb: np.ndarray  # float64 (n, 3)
    obj_type: np.ndarray  # int16 (n,) room-type index of the object's room
    salt: int  # per-house noise salt
    wall_tex: np.ndarray  # uint8 (R+1, _TEX_Z, _TEX_U, 3): z from 0 to wall_height, u over 1 m
    floor_tex: np.ndarray  # uint8 (R+1, _TEX_F, _TEX_F, 3): 1 m x 1 m tile


def _scene_seed(scene: Scene) -> int:
    seed = scene.meta.get("seed") if isinstance(scene.meta, dict) else None
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return int(seed) & 0x7FFFFFFF
    return zlib.crc32(str(scene.id if seed is None else seed).encode()) & 0x7FFFFFFF


def _draw_hsv(rng: np.random.Generator, ranges: tuple[tuple[float, float], ...]) -> np.ndarray:
    """One RGB colour (0..255) with hue, saturation and value drawn uniformly from ``ranges``."""
    (h0, h1), (s0, s1), (v0, v1) = ranges
    return _hsv_to_rgb(rng.uniform(h0, h1) % 1.0, rng.uniform(s0, s1), rng.uniform(v0, v1))


def _house_scheme(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A house's materials, drawn from the tables every room type shares: ``(paints, floors, ceiling)``,
    ``paints`` ``(_HOUSE_PAINTS, 2, 3)`` and ``floors`` ``(_HOUSE_FLOORS, 2, 3)`` (primary, secondary
    RGB) and one ceiling RGB."""
    paints = np.empty((_HOUSE_PAINTS, 2, 3))
    for k, idx in enumerate(rng.choice(len(_PAINT_HSV), size=_HOUSE_PAINTS, replace=False)):
        a = _draw_hsv(rng, _PAINT_HSV[int(idx)])
        paints[k, 0] = a
        paints[k, 1] = np.clip(a * rng.uniform(0.6, 0.82) + rng.uniform(-12, 12, size=3), 0, 255)
    floors = np.empty((_HOUSE_FLOORS, 2, 3))
    for k, idx in enumerate(rng.choice(len(_FLOOR_HSV), size=_HOUSE_FLOORS, replace=False)):
        a = _draw_hsv(rng, _FLOOR_HSV[int(idx)])
        floors[k, 0] = a
        floors[k, 1] = a * rng.uniform(0.6, 0.85)
    ceiling = np.full(3, rng.uniform(205, 240)) * np.array([1.0, rng.uniform(0.96, 1.0), rng.uniform(0.9, 1.0)])
    return paints, floors, ceiling


def _tendency_weights(base: np.ndarray, tendency: dict[int, float] | None) -> np.ndarray:
    w = base.copy()
    for k, m in (tendency or {}).items():
        w[k] *= m
    return w / w.sum()


def _hsv_to_rgb(h: float, s: float, v: float) -> np.ndarray:
    i = int(h * 6.0) % 6
    f = h * 6.0 - int(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return np.array(rgb) * 255.0


def _hash01_np(i: np.ndarray, j: np.ndarray | int, salt: int) -> np.ndarray:
    """Integer hash of cells ``(i, j)`` to [0, 1] (int64 arithmetic: no product overflows)."""
    h = (np.asarray(i, np.int64) * 73856093) ^ (np.asarray(j, np.int64) * 19349663) ^ (int(salt) * 83492791)
    h &= 0xFFFFFFFF
    h ^= h >> 13
    h = (h * 1274126177) & 0xFFFFFFFF
    h ^= h >> 16
    return (h & 0xFFFF) / 65535.0


def _frac_np(v: np.ndarray) -> np.ndarray:
    return v - np.floor(v)


def _ifloor(v: np.ndarray) -> np.ndarray:
    return np.floor(v).astype(np.int64)


def _wall_pattern(pat: int, u: np.ndarray, z: np.ndarray, f: float, salt: int) -> np.ndarray:
    """Mix weight in [0, 1] of the secondary colour at wall coordinates (u along, z up), metres."""
    one, zero = np.ones_like(u), np.zeros_like(u)
    if pat == 0:  # plain, faint mottling
        return 0.15 * _hash01_np(_ifloor(u * 8.0), _ifloor(z * 8.0), salt)
    if pat == 1:  # vertical stripes
        return np.where(_frac_np(u * f) < 0.5, one, zero)
    if pat == 2:  # horizontal bands
        return np.where(_frac_np(z * f * 0.8) < 0.35, one, zero)
    if pat == 3:  # square tiles with grout lines
        return np.where((_frac_np(u * f * 2.0) < 0.1) | (_frac_np(z * f * 2.0) < 0.1), one, zero)
    if pat == 4:  # wainscot below a trim line
        low = np.where(_frac_np(u * f * 2.0) < 0.08, one, 0.75 * one)
        return np.where(z < 0.85, low, np.where(z < 0.92, one, zero))
    if pat == 5:  # checker
        return np.where((_ifloor(u * f * 2.0) + _ifloor(z * f * 2.0)) % 2 == 0, one, zero)
    if pat == 6:  # coarse noise blocks
        return _hash01_np(_ifloor(u * f * 2.0), _ifloor(z * f * 2.0), salt)
    if pat == 7:  # diagonal stripes
        return np.where(_frac_np((u + z) * f) < 0.5, one, zero)
    if pat == 8:  # bricks: staggered rows, mortar lines
        row_h = 1.0 / (f * 1.6)
        row = np.floor(z / row_h)
        off = np.where(row.astype(np.int64) % 2 == 1, 0.5, 0.0)
        return np.where((_frac_np(z / row_h) < 0.12) | (_frac_np(u * f + off) < 0.06), one, zero)
    # 9: polka dots
    du = _frac_np(u * f) - 0.5
    dz = _frac_np(z * f) - 0.5
    return np.where(du * du + dz * dz < 0.06, one, zero)


def _floor_pattern(pat: int, x: np.ndarray, y: np.ndarray, f: float, salt: int) -> np.ndarray:
    """Mix weight of the secondary floor colour at world (x, y)."""
    one, zero = np.ones_like(x), np.zeros_like(x)
    if pat == 0:  # concrete / plain ground: fine noise
        return 0.35 * _hash01_np(_ifloor(x * 10.0), _ifloor(y * 10.0), salt + 3)
    if pat == 1:  # planks along x, staggered seams
        pw = 0.5 / f
        row = np.floor(y / pw)
        seam = _frac_np(x + 0.37 * row)
        plank = np.where(seam < 0.02, one, 0.25 * _hash01_np(row.astype(np.int64), 0, salt + 5))
        return np.where(_frac_np(y / pw) < 0.08, one, plank)
    if pat == 2:  # tiles with grout
        return np.where((_frac_np(x * f) < 0.07) | (_frac_np(y * f) < 0.07), one, zero)
    if pat == 3:  # checker
        return np.where((_ifloor(x * f * 2.0) + _ifloor(y * f * 2.0)) % 2 == 0, one, zero)
    # 4: carpet: fine noise
    return 0.6 * _hash01_np(_ifloor(x * 20.0), _ifloor(y * 20.0), salt + 9)


def _mix(m: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Texels: colour ``a`` mixed towards ``b`` by ``m``, rounded and clipped to uint8."""
    v = np.asarray(a, np.float64) + m[..., None] * (np.asarray(b, np.float64) - np.asarray(a, np.float64)) + 0.5
    return np.minimum(255.0, np.maximum(0.0, v)).astype(np.uint8)


def _bake_wall(pat: int, f: float, salt: int, a: np.ndarray, b: np.ndarray, wall_h: float) -> np.ndarray:
    """Wall texture of one style row: (z, u) texels, colour ``a`` mixed towards ``b`` (numpy: no
    kernel to compile on a first run)."""
    z = ((np.arange(_TEX_Z) + 0.5) * wall_h / _TEX_Z)[:, None] * np.ones((1, _TEX_U))
    u = np.ones((_TEX_Z, 1)) * ((np.arange(_TEX_U) + 0.5) / _TEX_U)[None, :]
    return _mix(_wall_pattern(int(pat), u, z, float(f), int(salt)), a, b)


def _bake_floor(pat: int, f: float, salt: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Floor texture of one style row over a 1 m tile: (y, x) texels."""
    y = ((np.arange(_TEX_F) + 0.5) / _TEX_F)[:, None] * np.ones((1, _TEX_F))
    x = np.ones((_TEX_F, 1)) * ((np.arange(_TEX_F) + 0.5) / _TEX_F)[None, :]
    return _mix(_floor_pattern(int(pat), x, y, float(f), int(salt)), a, b)


def _build_tables(scene: Scene, seed: int, door_frames: bool) -> _SceneTables:
    occ = np.asarray(scene.occupancy)
    room_ids = np.asarray(scene.room_ids)
    h, w = occ.shape
    res = float(scene.resolution)
    house_seed = _scene_seed(scene)

    wall = occ == WALL
    outside_cells = occ == OUTSIDE
    code = np.full((h, w), _OPEN, dtype=np.uint8)
    code[wall] = _WALL

    # Style rows: one per room (in scene.rooms order), plus a last row for the exterior.
    room_row = {room.id: i for i, room in enumerate(scene.rooms)}
    n_rows = len(scene.rooms) + 1
    lut = np.full(int(max([0, *room_row.keys(), int(room_ids.max(initial=0))])) + 2, n_rows - 1, dtype=np.int32)
    for rid, row in room_row.items():
        if rid >= 0:
            lut[rid] = row
    room = np.where(room_ids >= 0, lut[np.clip(room_ids, 0, None)], n_rows - 1).astype(np.int16)
    # Open, non-outside cells of no room (door gaps, say) take the nearest room's look, so
    # a door jamb seen from inside the gap is still "the room on the viewer's side".
    has_room = room_ids >= 0
    orphan = ~wall & ~outside_cells & ~has_room
    if orphan.any() and has_room.any():
        _, (ri, ci) = ndimage.distance_transform_edt(~has_room, return_indices=True)
        room[orphan] = room[ri[orphan], ci[orphan]]
    # Cells open to the sky: OUTSIDE, and open cells still of no room.
    code[(outside_cells | (~wall & (room == n_rows - 1)))] = _OUTDOOR

    if door_frames and scene.doors:
        gap = np.zeros((h, w), dtype=bool)
        for door in scene.doors:
            (x0, y0), (x1, y1) = door.p0, door.p1
            n = max(2, int(math.ceil(math.hypot(x1 - x0, y1 - y0) / (0.5 * res))) + 1)
            xs, ys = np.linspace(x0, x1, n), np.linspace(y0, y1, n)
            r, c = scene.world_to_cell(xs, ys)
            ok = scene.in_bounds(r, c)
            gap[r[ok], c[ok]] = True
        near_gap = ndimage.binary_dilation(gap & ~wall, structure=np.ones((3, 3), bool), iterations=2)
        code[wall & near_gap] = _FRAME

    # Objects: one per cell. Where boxes overlap, the tallest box standing on the floor wins
    # (a table over a rug, a table under a lamp or a ceiling light); among boxes that do not
    # stand on the floor, the lowest.
    obj = np.full((h, w), -1, dtype=np.int32)
    n_obj = len(scene.objects)
    obj_id = np.empty(n_obj, np.int32)
    zmin = np.empty(n_obj)
    zmax = np.empty(n_obj)
    obj_rgb = np.empty((n_obj, 3))
    obj_type = np.empty(n_obj, np.int16)
    best_rank = np.full((h, w), -np.inf)
    wall_h = float(scene.wall_height)
    for k, o in enumerate(scene.objects):
        px, py, pz = (float(v) for v in o.position)
        sx, sy, sz = (abs(float(v)) for v in o.size)
        obj_id[k] = int(o.id)
        zmin[k] = max(0.0, pz - sz / 2.0)
        zmax[k] = min(wall_h, pz + sz / 2.0)
        obj_rgb[k] = np.clip(np.asarray(o.color, dtype=float)[:3], 0, 255)
        rtype = next((r.type for r in scene.rooms if r.id == o.room), None)
        obj_type[k] = -1 if rtype is None else ROOM_TYPE_INDEX.get(rtype, ROOM_TYPE_INDEX["other room"])
        # Cells whose centre lies inside the footprint (at least the cell under the centre).
        c0 = int(math.ceil((px - sx / 2.0 - scene.origin[0]) / res - 0.5))
        c1 = int(math.floor((px + sx / 2.0 - scene.origin[0]) / res - 0.5))
        r0 = int(math.ceil((py - sy / 2.0 - scene.origin[1]) / res - 0.5))
        r1 = int(math.floor((py + sy / 2.0 - scene.origin[1]) / res - 0.5))
        rc, cc = scene.world_to_cell(px, py)
        r0, r1 = min(r0, int(rc)), max(r1, int(rc))
        c0, c1 = min(c0, int(cc)), max(c1, int(cc))
        r0, c0 = max(r0, 0), max(c0, 0)
        r1, c1 = min(r1, h - 1), min(c1, w - 1)
        if r0 > r1 or c0 > c1 or zmax[k] <= zmin[k]:
            continue
        rank = 100.0 + zmax[k] if zmin[k] <= 0.05 else -zmin[k]
        sub = (slice(r0, r1 + 1), slice(c0, c1 + 1))
        better = (~wall[sub]) & (rank > best_rank[sub])
        obj[sub][better] = k
        best_rank[sub][better] = rank

    solid = wall | (obj >= 0)
    if solid.any():
        clear = ndimage.distance_transform_cdt(~solid, metric="chessboard")
    else:
        clear = np.full((h, w), max(h, w))
    clear[solid] = 0
    # uint8 keeps the grid small (cache); a jump of 254 cells is as good as a longer one.
    clear = np.minimum(clear, 255).astype(np.uint8)

    # Appearance per style row.
    style_type = np.full(n_rows, -1, np.int16)
    wall_pat = np.zeros(n_rows, np.int64)
    floor_pat = np.zeros(n_rows, np.int64)
    wall_freq = np.ones(n_rows)
    floor_freq = np.ones(n_rows)
    wall_a, wall_b = np.empty((n_rows, 3)), np.empty((n_rows, 3))
    floor_a, floor_b = np.empty((n_rows, 3)), np.empty((n_rows, 3))
    ceil = np.empty((n_rows, 3))
    # The house's scheme, then per room (seeded by house and room id, never by type): a paint,
    # a floor finish and patterns drawn with the type's tendencies only.
    paints, floors, house_ceil = _house_scheme(np.random.default_rng([int(seed) & 0x7FFFFFFF, house_seed, 11]))
    for i, rm in enumerate(scene.rooms):
        tname = rm.type if rm.type in ROOM_TYPE_INDEX else "other room"
        style_type[i] = ROOM_TYPE_INDEX[tname]
        rng = np.random.default_rng([int(seed) & 0x7FFFFFFF, house_seed, int(rm.id) & 0x7FFFFFFF, 13])
        paint = paints[int(rng.integers(len(paints)))]
        wall_a[i], wall_b[i] = paint[0], paint[1]
        wall_pat[i] = int(rng.choice(len(_WALL_PATTERN_WEIGHTS), p=_tendency_weights(_WALL_PATTERN_WEIGHTS, _WALL_TENDENCY.get(tname))))
        wall_freq[i] = float(rng.integers(2, 5))  # integer: patterns tile the 1 m texture
        finish = floors[int(rng.integers(len(floors)))]
        floor_a[i], floor_b[i] = finish[0], finish[1]
        floor_pat[i] = int(rng.choice(len(_FLOOR_PATTERN_WEIGHTS), p=_tendency_weights(_FLOOR_PATTERN_WEIGHTS, _FLOOR_TENDENCY.get(tname))))
        floor_freq[i] = float(rng.integers(1, 4))
        ceil[i] = house_ceil
    ext = n_rows - 1
    wall_a[ext], wall_b[ext] = _EXTERIOR_WALL_RGB
    wall_pat[ext], wall_freq[ext] = 8, 3.0
    floor_a[ext], floor_b[ext] = _GROUND_RGB
    floor_pat[ext], floor_freq[ext] = 0, 2.0
    ceil[ext] = _SKY_RGB
    frame_rng = np.random.default_rng([int(seed) & 0x7FFFFFFF, house_seed, 7])
    frame_rgb = np.clip(np.array([110.0, 72.0, 40.0]) * frame_rng.uniform(0.7, 1.3), 0, 255)
    salt = (house_seed * 2654435761 + int(seed)) & 0x7FFFFFFF
    wall_tex = np.empty((n_rows, _TEX_Z, _TEX_U, 3), np.uint8)
    floor_tex = np.empty((n_rows, _TEX_F, _TEX_F, 3), np.uint8)
    for i in range(n_rows):
        wall_tex[i] = _bake_wall(int(wall_pat[i]), float(wall_freq[i]), salt + i, wall_a[i], wall_b[i], wall_h)
        floor_tex[i] = _bake_floor(int(floor_pat[i]), float(floor_freq[i]), salt + i, floor_a[i], floor_b[i])

    return _SceneTables(
        code=np.ascontiguousarray(code), room=np.ascontiguousarray(room), obj=np.ascontiguousarray(obj),
        clear=np.ascontiguousarray(clear), style_type=style_type, wall_pat=wall_pat, wall_freq=wall_freq,
        wall_a=wall_a, wall_b=wall_b, floor_pat=floor_pat, floor_freq=floor_freq, floor_a=floor_a,
        floor_b=floor_b, ceil=ceil, frame_rgb=frame_rgb, obj_id=obj_id, obj_zmin=zmin, obj_zmax=zmax,
        obj_rgb=obj_rgb, obj_type=obj_type, salt=salt, wall_tex=wall_tex, floor_tex=floor_tex,
    )


def scene_tables(scene: Scene, seed: int = 0, door_frames: bool = True) -> _SceneTables:
    """The renderer's per-scene tables (cell codes, object grid, clearance, appearance), cached."""
    key = ("lingonav.render.tables", int(seed), bool(door_frames))
    if key not in scene.cache:
        scene.cache[key] = _build_tables(scene, seed, door_frames)
    return scene.cache[key]


def tilt_tables(scene: Scene, tables: _SceneTables) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tables tilted views certify shared rays with (see "Tilted cameras"), cached:
    summed-area tables ``(H + 1, W + 1)`` int32 of solid cells (walls, door frames and box
    cells) and of wall cells (``sat[r, c]``: cells in rows ``< r`` and columns ``< c``), and
    each box's footprint ``(n, 4)`` int32 ``(c0, r0, c1, r1)`` when its cells fill that
    rectangle of the object grid (else ``-1`` rows)."""
    key = ("lingonav.render.tilt", id(tables))
    hit = scene.cache.get(key)
    if hit is not None and hit[0] is tables:
        return hit[1]
    wall = (tables.code == _WALL) | (tables.code == _FRAME)
    solid = wall | (tables.obj >= 0)
    sats = []
    for mask in (solid, wall):
        sat = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), np.int32)
        sat[1:, 1:] = np.cumsum(np.cumsum(mask, axis=0, dtype=np.int32), axis=1, dtype=np.int32)
        sats.append(sat)
    n_obj = tables.obj_id.shape[0]
    rect = np.full((n_obj, 4), -1, np.int32)
    rows, cols = np.nonzero(tables.obj >= 0)
    if rows.size:
        ids = tables.obj[rows, cols]
        count = np.bincount(ids, minlength=n_obj)
        c0 = np.full(n_obj, np.iinfo(np.int32).max)
        r0 = np.full(n_obj, np.iinfo(np.int32).max)
        c1 = np.full(n_obj, -1)
        r1 = np.full(n_obj, -1)
        np.minimum.at(c0, ids, cols)
        np.minimum.at(r0, ids, rows)
        np.maximum.at(c1, ids, cols)
        np.maximum.at(r1, ids, rows)
        full = (count > 0) & (count == (c1 - c0 + 1) * (r1 - r0 + 1))
        rect[full] = np.stack([c0, r0, c1, r1], axis=1)[full]
    result = (sats[0], sats[1], np.ascontiguousarray(rect))
    scene.cache[key] = (tables, result)
    return result


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------
@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _write_pixel(b, r, c, kind, s, dnorm, wx, wy, wz, side, srow, oi, outs, wants, cam, style):
    """Write one pixel of every requested output from a hit description.

    ``s`` is the z-depth, ``dnorm`` the length of the ray direction per unit z-depth (so the
    ray distance is ``s * dnorm``), ``side`` 0/1 for an x-/y-facing wall or box face.
    """
    out_rgb, out_depth, out_sroom, out_sobj = outs
    want_rgb, want_depth, want_sroom, want_sobj = wants
    near, far, ray_mode, wall_h = cam
    style_type, wall_tex, floor_tex, ceil, frame_rgb, obj_id, obj_rgb, obj_type, light_lut = style
    if kind == _K_NOTHING or kind == _K_SKY:
        if want_depth:
            out_depth[b, r, c] = far
        if want_sroom:
            out_sroom[b, r, c] = -1
        if want_sobj:
            out_sobj[b, r, c] = -1
        if want_rgb:
            if kind == _K_SKY:
                out_rgb[b, r, c, 0] = 150
                out_rgb[b, r, c, 1] = 185
                out_rgb[b, r, c, 2] = 225
            else:
                out_rgb[b, r, c, 0] = 0
                out_rgb[b, r, c, 1] = 0
                out_rgb[b, r, c, 2] = 0
        return
    if want_depth:
        d = s * dnorm if ray_mode else s
        if d < near:
            d = near
        if d > far:
            d = far
        out_depth[b, r, c] = d
    is_obj = kind >= _K_OBJ_SIDE
    if want_sroom:
        out_sroom[b, r, c] = obj_type[oi] if is_obj else style_type[srow]
    if want_sobj:
        out_sobj[b, r, c] = obj_id[oi] if is_obj else -1
    if not want_rgb:
        return
    li = int(s * _LIGHT_RES)
    if li >= light_lut.shape[0]:
        li = light_lut.shape[0] - 1
    light = light_lut[li]
    cr = 0.0
    cg = 0.0
    cb = 0.0
    if kind == _K_WALL:
        u = wy if side == 0 else wx
        iu = int((u - math.floor(u)) * _TEX_U)
        iz = int(wz * (_TEX_Z / wall_h))
        iu = min(max(iu, 0), _TEX_U - 1)
        iz = min(max(iz, 0), _TEX_Z - 1)
        cr = float(wall_tex[srow, iz, iu, 0])
        cg = float(wall_tex[srow, iz, iu, 1])
        cb = float(wall_tex[srow, iz, iu, 2])
        if side == 0:
            light *= 0.8
    elif kind == _K_FRAME:
        cr = frame_rgb[0]
        cg = frame_rgb[1]
        cb = frame_rgb[2]
        if side == 0:
            light *= 0.8
    elif kind == _K_FLOOR or kind == _K_GROUND:
        ix = min(max(int((wx - math.floor(wx)) * _TEX_F), 0), _TEX_F - 1)
        iy = min(max(int((wy - math.floor(wy)) * _TEX_F), 0), _TEX_F - 1)
        cr = float(floor_tex[srow, iy, ix, 0])
        cg = float(floor_tex[srow, iy, ix, 1])
        cb = float(floor_tex[srow, iy, ix, 2])
        light *= 0.9
    elif kind == _K_CEILING:
        cr = ceil[srow, 0]
        cg = ceil[srow, 1]
        cb = ceil[srow, 2]
        light *= 0.85
    else:  # object faces
        cr = obj_rgb[oi, 0]
        cg = obj_rgb[oi, 1]
        cb = obj_rgb[oi, 2]
        if kind == _K_OBJ_TOP:
            light *= 1.1
        elif kind == _K_OBJ_BOTTOM:
            light *= 0.55
        elif side == 0:
            light *= 0.75
        else:
            light *= 0.92
    out_rgb[b, r, c, 0] = np.uint8(min(255.0, cr * light + 0.5))
    out_rgb[b, r, c, 1] = np.uint8(min(255.0, cg * light + 0.5))
    out_rgb[b, r, c, 2] = np.uint8(min(255.0, cb * light + 0.5))


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _grid_entry(gx, gy, ddx, ddy, gw, gh):
    """Ray parameter where the ray (gx, gy) + s (ddx, ddy) enters the grid rectangle, and where
    it leaves it (``entry > exit`` when it misses)."""
    s_in = 0.0
    s_out = 1e30
    if ddx != 0.0:
        a = (0.0 - gx) / ddx
        bb = (gw - gx) / ddx
        if a > bb:
            a, bb = bb, a
        s_in = max(s_in, a)
        s_out = min(s_out, bb)
    elif gx < 0.0 or gx >= gw:
        return 1.0, 0.0
    if ddy != 0.0:
        a = (0.0 - gy) / ddy
        bb = (gh - gy) / ddy
        if a > bb:
            a, bb = bb, a
        s_in = max(s_in, a)
        s_out = min(s_out, bb)
    elif gy < 0.0 or gy >= gh:
        return 1.0, 0.0
    return s_in, s_out


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _dda_start(gx, gy, ddx, ddy, s, gw, gh):
    """DDA state for the ray at parameter ``s``: cell, steps, next boundary params, deltas."""
    x = gx + s * ddx
    y = gy + s * ddy
    ix = int(math.floor(x))
    iy = int(math.floor(y))
    # On the grid edge a point may round onto the outer side; keep it inside.
    if ix < 0:
        ix = 0
    elif ix >= gw:
        ix = gw - 1
    if iy < 0:
        iy = 0
    elif iy >= gh:
        iy = gh - 1
    if ddx > 0.0:
        stx = 1
        dsx = 1.0 / ddx
        nsx = s + (ix + 1 - x) * dsx
    elif ddx < 0.0:
        stx = -1
        dsx = -1.0 / ddx
        nsx = s + (x - ix) * dsx
    else:
        stx = 0
        dsx = 1e30
        nsx = 1e30
    if ddy > 0.0:
        sty = 1
        dsy = 1.0 / ddy
        nsy = s + (iy + 1 - y) * dsy
    elif ddy < 0.0:
        sty = -1
        dsy = -1.0 / ddy
        nsy = s + (y - iy) * dsy
    else:
        sty = 0
        dsy = 1e30
        nsy = 1e30
    return ix, iy, stx, sty, nsx, nsy, dsx, dsy


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _dda_advance(gx, gy, ddx, ddy, cheb, s, s_stop, k, ix, iy, stx, sty, nsx, nsy, dsx, dsy, gw, gh):
    """One move of a grid walk (the ray ``(gx, gy) + s (ddx, ddy)``, grid units, in the state of
    :func:`_dda_start`; ``stx, sty, dsx, dsy`` stay as they are along a ray) out of cell
    ``(ix, iy)`` of clearance ``k``: a jump over the open cells around it when ``k >= 3`` (every
    cell within ``k - 1``, Chebyshev, is open), else one cell. Returns ``(s, ix, iy, nsx, nsy,
    side)``: ``side`` 0 / 1 (crossed an x / y grid line), -1 (jumped), -3 (the jump would reach
    ``s_stop``: the walk ends there, the state unchanged). The one traversal of the level
    columns, the per-pixel rays, the tilted views' sample rays and their pixels' own walks."""
    if k >= 3:
        s_new = s + (k - 1.001) / cheb
        if s_new >= s_stop:
            return s, ix, iy, nsx, nsy, -3
        jx, jy, _, _, jnx, jny, _, _ = _dda_start(gx, gy, ddx, ddy, s_new, gw, gh)
        return s_new, jx, jy, jnx, jny, -1
    if nsx < nsy:
        return nsx, ix + stx, iy, nsx + dsx, nsy, 0
    return nsy, ix, iy + sty, nsx, nsy + dsy, 1


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _object_hit(zc, dz, s0, s1, zmin, zmax):
    """First hit of the ray z(s) = zc + dz s with the slab [zmin, zmax] over s in [s0, s1]:
    returns (kind, s) with kind 0 for a miss."""
    z0 = zc + dz * s0
    if z0 >= zmin and z0 <= zmax:
        return _K_OBJ_SIDE, s0
    if dz < 0.0 and z0 > zmax:
        st = (zmax - zc) / dz
        if st <= s1:
            return _K_OBJ_TOP, st
    elif dz > 0.0 and z0 < zmin:
        st = (zmin - zc) / dz
        if st <= s1:
            return _K_OBJ_BOTTOM, st
    return 0, 0.0


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _plane_depth(zc, dz, wall_h):
    """z-depth at which a ray of vertical slope ``dz`` from height ``zc`` meets the floor
    (``dz < 0``) or the ceiling (``dz > 0``); 1e30 for a level ray."""
    if dz < 0.0:
        return -zc / dz
    if dz > 0.0:
        return (wall_h - zc) / dz
    return 1e30


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _walk_cells(gx, gy, ddx, ddy, s, s_stop, s_plane, far, zc, dz, resumed, code, room, obj, clear, obj_zmin, obj_zmax):
    """Walk a ray's grid cells from z-depth ``s`` to ``s_stop`` (the DDA of :func:`_dda_start`
    and :func:`_dda_advance`, ``s`` inside the grid): the first wall or door-frame cell, or
    the first box face met before the floor / ceiling plane ``s_plane``.

    Returns ``(kind, s_hit, side, srow, oi, last_row, last_set, bad)``: ``kind`` is
    ``_K_NOTHING`` (and ``s_hit`` is ``far``) when the walk ends on nothing; ``last_row`` is
    the room of the last open cell walked (``last_set``). With ``resumed`` (a walk that
    starts past the camera) a wall before any open cell means the start rounded into it:
    ``bad``."""
    gh, gw = code.shape
    kind = _K_NOTHING
    s_hit = far
    side_hit = 0
    srow = 0
    oi_hit = 0
    last_row = 0
    last_set = False
    bad = False
    cheb = max(abs(ddx), abs(ddy))
    ix, iy, stx, sty, nsx, nsy, dsx, dsy = _dda_start(gx, gy, ddx, ddy, s, gw, gh)
    side = -1
    while True:
        if ix < 0 or iy < 0 or ix >= gw or iy >= gh:
            break
        cc = code[iy, ix]
        if cc == _WALL or cc == _FRAME:
            if resumed and not last_set:
                bad = True
                break
            kind = _K_WALL if cc == _WALL else _K_FRAME
            s_hit = s
            side_hit = side if side >= 0 else 0
            srow = last_row if last_set else room[iy, ix]
            break
        last_row = room[iy, ix]
        last_set = True
        s_exit = nsx if nsx < nsy else nsy
        oi = obj[iy, ix]
        if oi >= 0:
            s1 = s_exit if s_exit < s_stop else s_stop
            k2, st = _object_hit(zc, dz, s, s1, obj_zmin[oi], obj_zmax[oi])
            if k2 != 0 and st < s_plane:
                kind = k2
                s_hit = st
                side_hit = side if side >= 0 else 0
                oi_hit = oi
                break
        if s_exit >= s_stop:
            break
        s, ix, iy, nsx, nsy, side = _dda_advance(
            gx, gy, ddx, ddy, cheb, s, s_stop, clear[iy, ix], ix, iy, stx, sty, nsx, nsy, dsx, dsy, gw, gh
        )  # fmt: skip
        if side == -3:
            break
    return kind, s_hit, side_hit, srow, oi_hit, last_row, last_set, bad


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _wall_event_cells(evi, e, ax, gx, gy, ddx, ddy):
    """Wall-face event ``e`` of a sample ray, met by a ray with grid steps ``(ddx, ddy)``:
    its z-depth on this ray, the wall cell hit and the open cell in front of it
    (``ax`` 0: the face lies on an x grid line, 1: on a y grid line)."""
    line = evi[e, 3]
    if ax == 0:
        s_w = (line - gx) / ddx
        wix = line if ddx > 0.0 else line - 1
        nix = wix - 1 if ddx > 0.0 else wix + 1
        wiy = int(math.floor(gy + s_w * ddy))
        return s_w, wix, wiy, nix, wiy
    s_w = (line - gy) / ddy
    wiy = line if ddy > 0.0 else line - 1
    niy = wiy - 1 if ddy > 0.0 else wiy + 1
    wix = int(math.floor(gx + s_w * ddx))
    return s_w, wix, wiy, wix, niy


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _draw_box_run(b, c, oi, s0, s_end, side, done, yn, s_fc, tv, zc, dnorm_h2, obj_zmin, obj_zmax,
                  outs, wants, near, far, ray_mode, style):  # fmt: skip
    """Draw the rows of column ``c`` whose rays first meet box ``oi`` while the 2-D ray runs
    through the box's cells, ``s`` in ``[s0, s_end]`` (a box footprint is crossed in one run,
    so every row is tested once per box rather than once per cell)."""
    out_rgb, out_depth, out_sroom, out_sobj = outs
    want_rgb, want_depth, want_sroom, want_sobj = wants
    obj_id = style[5]
    obj_rgb = style[6]
    obj_type = style[7]
    light_lut = style[8]
    h = yn.shape[0]
    s1 = s_end if s_end < far else far
    s1 = s1 if s1 > 1e-9 else 1e-9  # a run that ends at the camera (s = 0) would divide by zero
    zmin = obj_zmin[oi]
    zmax = obj_zmax[oi]
    s0c = s0 if s0 > 1e-9 else 1e-9
    y_lo = (zmin - zc) / s0c if zmin < zc else (zmin - zc) / s1
    y_hi = (zmax - zc) / s0c if zmax > zc else (zmax - zc) / s1
    # Rows whose ray can meet the box in this run (row r has yn = (1 - 2(r+.5)/h) tv).
    r_top = int(math.floor((1.0 - y_hi / tv) * h / 2.0 - 0.5)) - 1
    r_bot = int(math.ceil((1.0 - y_lo / tv) * h / 2.0 - 0.5)) + 1
    if r_top < 0:
        r_top = 0
    if r_bot > h - 1:
        r_bot = h - 1
    for r in range(r_top, r_bot + 1):
        if done[r] or s_fc[r] <= s0:
            continue
        kind, sh_ = _object_hit(zc, yn[r], s0, s1, zmin, zmax)
        if kind != 0 and sh_ < s_fc[r]:
            done[r] = 1
            # Box face pixel (same arithmetic as _write_pixel).
            if want_depth:
                d = sh_ * math.sqrt(dnorm_h2 + yn[r] * yn[r]) if ray_mode else sh_
                if d < near:
                    d = near
                if d > far:
                    d = far
                out_depth[b, r, c] = d
            if want_sroom:
                out_sroom[b, r, c] = obj_type[oi]
            if want_sobj:
                out_sobj[b, r, c] = obj_id[oi]
            if want_rgb:
                li = int(sh_ * _LIGHT_RES)
                if li >= light_lut.shape[0]:
                    li = light_lut.shape[0] - 1
                light = light_lut[li]
                if kind == _K_OBJ_TOP:
                    light *= 1.1
                elif kind == _K_OBJ_BOTTOM:
                    light *= 0.55
                elif side <= 0:
                    light *= 0.75
                else:
                    light *= 0.92
                out_rgb[b, r, c, 0] = np.uint8(min(255.0, obj_rgb[oi, 0] * light + 0.5))
                out_rgb[b, r, c, 1] = np.uint8(min(255.0, obj_rgb[oi, 1] * light + 0.5))
                out_rgb[b, r, c, 2] = np.uint8(min(255.0, obj_rgb[oi, 2] * light + 0.5))


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)  # called from kernels only
def _column(
    b, c_lo, c_hi, done,
    px, py, heading, xn, yn, tv, s_fc, row_light, zc, wall_h, near, far, ray_mode,
    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
):  # fmt: skip
    """Zero-pitch fast path for columns ``c_lo:c_hi`` of frame ``b``: one 2-D DDA per image
    column, shared by all its rows.

    With zero pitch the pixel ray of row ``r`` in a column is ``D + yn[r] * up`` where ``D``
    is the column's horizontal direction scaled so that the ray parameter ``s`` is z-depth;
    its floor/ceiling hit ``s_fc[r]`` is therefore the same in every column.
    """
    h = yn.shape[0]
    gh, gw = code.shape
    inv_res = 1.0 / res
    out_rgb, out_depth, out_sroom, out_sobj = outs
    want_rgb, want_depth, want_sroom, want_sobj = wants
    style_type, wall_tex, floor_tex, ceil_rgb, frame_rgb, _, _, _, light_lut = style
    sh = math.sin(heading[b])
    ch = math.cos(heading[b])
    gx = (px[b] - ox) / res
    gy = (py[b] - oy) / res
    for c in range(c_lo, c_hi):
        dxw = sh + xn[c] * ch
        dyw = ch - xn[c] * sh
        dnorm_h2 = dxw * dxw + dyw * dyw
        ddx = dxw / res
        ddy = dyw / res
        cheb = max(abs(ddx), abs(ddy))
        done[:] = 0
        s_in, s_out = _grid_entry(gx, gy, ddx, ddy, float(gw), float(gh))
        s_stop = far
        hit_wall = False
        wall_kind = _K_WALL
        wall_side = 0
        last_row = 0
        last_set = False
        if s_in <= s_out and s_in < far:
            if s_out < s_stop:
                s_stop = s_out
            s = s_in
            ix, iy, stx, sty, nsx, nsy, dsx, dsy = _dda_start(gx, gy, ddx, ddy, s, gw, gh)
            side = -1
            run_oi = -1
            run_s0 = 0.0
            run_side = -1
            run_end = s
            while True:
                if ix < 0 or iy < 0 or ix >= gw or iy >= gh:
                    run_end = s
                    break
                cc = code[iy, ix]
                if cc == _WALL or cc == _FRAME:
                    hit_wall = True
                    s_stop = s
                    run_end = s
                    wall_kind = _K_WALL if cc == _WALL else _K_FRAME
                    wall_side = side if side >= 0 else 0
                    if not last_set:
                        last_row = room[iy, ix]
                    break
                last_row = room[iy, ix]
                last_set = True
                s_exit = nsx if nsx < nsy else nsy
                oi = obj[iy, ix]
                if oi != run_oi:
                    # A run of cells of one box ends here: test its rows over the whole run.
                    if run_oi >= 0:
                        _draw_box_run(b, c, run_oi, run_s0, s, run_side, done, yn, s_fc, tv, zc, dnorm_h2,
                                      obj_zmin, obj_zmax, outs, wants, near, far, ray_mode, style)  # fmt: skip
                    run_oi = oi
                    run_s0 = s
                    run_side = side
                if s_exit >= s_stop:
                    run_end = s_stop
                    break
                s, ix, iy, nsx, nsy, side = _dda_advance(
                    gx, gy, ddx, ddy, cheb, s, s_stop, clear[iy, ix], ix, iy, stx, sty, nsx, nsy, dsx, dsy, gw, gh
                )  # fmt: skip
                if side == -3:
                    break
            if run_oi >= 0:
                _draw_box_run(b, c, run_oi, run_s0, run_end, run_side, done, yn, s_fc, tv, zc, dnorm_h2,
                              obj_zmin, obj_zmax, outs, wants, near, far, ray_mode, style)  # fmt: skip
        # Rows no object claimed: floor / ceiling before the stop, else the wall, else nothing.
        # Wall pixels of this column share the hit point, texture column and shading; only
        # the height differs (same arithmetic as _write_pixel, so both kernels agree).
        whx = px[b] + s_stop * dxw
        why = py[b] + s_stop * dyw
        wu = why if wall_side == 0 else whx
        w_iu = min(max(int((wu - math.floor(wu)) * _TEX_U), 0), _TEX_U - 1)
        w_li = int(s_stop * _LIGHT_RES)
        if w_li >= light_lut.shape[0]:
            w_li = light_lut.shape[0] - 1
        w_light = light_lut[w_li]
        if wall_side == 0:
            w_light *= 0.8
        w_depth = s_stop
        if w_depth < near:
            w_depth = near
        if w_depth > far:
            w_depth = far
        w_sem = style_type[last_row]
        tz_scale = _TEX_Z / wall_h
        for r in range(h):
            if done[r]:
                continue
            dn = 1.0
            if ray_mode:
                dn = math.sqrt(dnorm_h2 + yn[r] * yn[r])
            sf = s_fc[r]
            nothing = False
            sky = False
            if sf <= s_stop and sf < far:
                fx = px[b] + sf * dxw
                fy = py[b] + sf * dyw
                fix = int(math.floor((fx - ox) * inv_res))
                fiy = int(math.floor((fy - oy) * inv_res))
                if fix < 0 or fiy < 0 or fix >= gw or fiy >= gh:
                    nothing = True
                else:
                    fc = code[fiy, fix]
                    srow = room[fiy, fix] if (fc != _WALL and fc != _FRAME) else last_row
                    if fc == _OUTDOOR and yn[r] >= 0.0:
                        nothing = True  # the sky
                        sky = True
                    else:
                        # Floor (indoor or the ground outside) or ceiling: the arithmetic of
                        # _write_pixel's _K_FLOOR / _K_GROUND / _K_CEILING.
                        if want_depth:
                            d = sf * dn if ray_mode else sf
                            if d < near:
                                d = near
                            if d > far:
                                d = far
                            out_depth[b, r, c] = d
                        if want_sroom:
                            out_sroom[b, r, c] = style_type[srow]
                        if want_sobj:
                            out_sobj[b, r, c] = -1
                        if want_rgb:
                            light = row_light[r]  # light_lut[int(sf * _LIGHT_RES)] * 0.9 (floor) / 0.85
                            if yn[r] < 0.0:
                                tx = min(max(int((fx - math.floor(fx)) * _TEX_F), 0), _TEX_F - 1)
                                ty = min(max(int((fy - math.floor(fy)) * _TEX_F), 0), _TEX_F - 1)
                                out_rgb[b, r, c, 0] = np.uint8(min(255.0, float(floor_tex[srow, ty, tx, 0]) * light + 0.5))
                                out_rgb[b, r, c, 1] = np.uint8(min(255.0, float(floor_tex[srow, ty, tx, 1]) * light + 0.5))
                                out_rgb[b, r, c, 2] = np.uint8(min(255.0, float(floor_tex[srow, ty, tx, 2]) * light + 0.5))
                            else:
                                out_rgb[b, r, c, 0] = np.uint8(min(255.0, ceil_rgb[srow, 0] * light + 0.5))
                                out_rgb[b, r, c, 1] = np.uint8(min(255.0, ceil_rgb[srow, 1] * light + 0.5))
                                out_rgb[b, r, c, 2] = np.uint8(min(255.0, ceil_rgb[srow, 2] * light + 0.5))
            elif hit_wall:
                # Wall or door frame: the arithmetic of _write_pixel's _K_WALL / _K_FRAME.
                if want_depth:
                    if ray_mode:
                        d = s_stop * dn
                        if d < near:
                            d = near
                        if d > far:
                            d = far
                        out_depth[b, r, c] = d
                    else:
                        out_depth[b, r, c] = w_depth
                if want_sroom:
                    out_sroom[b, r, c] = w_sem
                if want_sobj:
                    out_sobj[b, r, c] = -1
                if want_rgb:
                    if wall_kind == _K_WALL:
                        iz = min(max(int((zc + yn[r] * s_stop) * tz_scale), 0), _TEX_Z - 1)
                        out_rgb[b, r, c, 0] = np.uint8(min(255.0, float(wall_tex[last_row, iz, w_iu, 0]) * w_light + 0.5))
                        out_rgb[b, r, c, 1] = np.uint8(min(255.0, float(wall_tex[last_row, iz, w_iu, 1]) * w_light + 0.5))
                        out_rgb[b, r, c, 2] = np.uint8(min(255.0, float(wall_tex[last_row, iz, w_iu, 2]) * w_light + 0.5))
                    else:
                        out_rgb[b, r, c, 0] = np.uint8(min(255.0, frame_rgb[0] * w_light + 0.5))
                        out_rgb[b, r, c, 1] = np.uint8(min(255.0, frame_rgb[1] * w_light + 0.5))
                        out_rgb[b, r, c, 2] = np.uint8(min(255.0, frame_rgb[2] * w_light + 0.5))
            else:
                nothing = True
            if nothing:
                # Nothing within far (or the sky): the arithmetic of _write_pixel's _K_NOTHING / _K_SKY.
                if want_depth:
                    out_depth[b, r, c] = far
                if want_sroom:
                    out_sroom[b, r, c] = -1
                if want_sobj:
                    out_sobj[b, r, c] = -1
                if want_rgb:
                    out_rgb[b, r, c, 0] = 150 if sky else 0
                    out_rgb[b, r, c, 1] = 185 if sky else 0
                    out_rgb[b, r, c, 2] = 225 if sky else 0


@njit(parallel=True, cache=True)
def _render_columns(
    n_runs, frames, px, py, heading, xn, yn, tv, s_fc, row_light, zc, wall_h, near, far, ray_mode,
    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
):  # fmt: skip
    """Zero-pitch kernel for the frames ``frames``, as (frame, block of columns) tasks (see
    :func:`_column`) in ``n_runs`` contiguous runs (one per thread), each allocating its
    scratch once."""
    w = xn.shape[0]
    n = (w + _COLUMN_BLOCK - 1) // _COLUMN_BLOCK
    n_tasks = frames.shape[0] * n
    n_runs = max(1, min(n_tasks, n_runs))
    for run in prange(n_runs):
        done = np.empty(yn.shape[0], np.uint8)  # rows already drawn (by an object)
        for idx in range((run * n_tasks) // n_runs, ((run + 1) * n_tasks) // n_runs):
            blk = idx % n
            _column(
                frames[idx // n], blk * _COLUMN_BLOCK, min(w, (blk + 1) * _COLUMN_BLOCK), done,
                px, py, heading, xn, yn, tv, s_fc, row_light, zc, wall_h, near, far, ray_mode,
                ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
            )  # fmt: skip


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)  # called from kernels only
def _pixel_row(
    b, r,
    px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
):  # fmt: skip
    """General path (any pitch): one ray per pixel, parametrised by z-depth ``s``.

    Camera frame: forward' = (f cos p, sin p), up' = (-f sin p, cos p), right = (cos h, -sin h, 0);
    pixel direction D = forward' + xn right + yn up'.
    """
    w = xn.shape[0]
    gh, gw = code.shape
    inv_res = 1.0 / res
    cam3 = (near, far, ray_mode, wall_h)
    sh = math.sin(heading[b])
    chh = math.cos(heading[b])
    sp = math.sin(pitch[b])
    cp = math.cos(pitch[b])
    gx = (px[b] - ox) / res
    gy = (py[b] - oy) / res
    fwd_h = cp - yn[r] * sp  # horizontal forward component of the row's ray
    dz = sp + yn[r] * cp
    s_fc = _plane_depth(zc, dz, wall_h)
    for c in range(w):
        dxw = sh * fwd_h + xn[c] * chh
        dyw = chh * fwd_h - xn[c] * sh
        dn = math.sqrt(dxw * dxw + dyw * dyw + dz * dz)
        ddx = dxw / res
        ddy = dyw / res
        s_in, s_out = _grid_entry(gx, gy, ddx, ddy, float(gw), float(gh))
        s_stop = far if far < s_fc else s_fc
        kind = _K_NOTHING
        s_hit = far
        side_hit = 0
        srow = 0
        oi_hit = 0
        last_row = 0
        last_set = False
        if s_in <= s_out and s_in < s_stop:
            if s_out < s_stop:
                s_stop = s_out
            kind, s_hit, side_hit, srow, oi_hit, last_row, last_set, _ = _walk_cells(
                gx, gy, ddx, ddy, s_in, s_stop, s_fc, far, zc, dz, False, code, room, obj, clear, obj_zmin, obj_zmax
            )  # fmt: skip
        if kind == _K_NOTHING and s_fc <= s_stop and s_fc < far:
            # Reached the floor or ceiling (the walk stops there: s_stop <= s_fc).
            s_hit = s_fc
            fx = px[b] + s_fc * dxw
            fy = py[b] + s_fc * dyw
            fix = int(math.floor((fx - ox) * inv_res))
            fiy = int(math.floor((fy - oy) * inv_res))
            if fix >= 0 and fiy >= 0 and fix < gw and fiy < gh:
                fc = code[fiy, fix]
                srow = room[fiy, fix] if (fc != _WALL and fc != _FRAME) else last_row
                if dz < 0.0:
                    kind = _K_GROUND if fc == _OUTDOOR else _K_FLOOR
                else:
                    kind = _K_SKY if fc == _OUTDOOR else _K_CEILING
        hx = px[b] + s_hit * dxw
        hy = py[b] + s_hit * dyw
        hz = zc + dz * s_hit
        _write_pixel(
            b, r, c, kind, s_hit, dn, hx, hy, hz, side_hit, srow, oi_hit,
            outs, wants, cam3, style,
        )  # fmt: skip


@njit(parallel=True, cache=True)
def _render_pixels(
    px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
):  # fmt: skip
    """Any-pitch kernel: every (frame, row) in parallel; see :func:`_pixel_row`."""
    n = yn.shape[0]
    for idx in prange(px.shape[0] * n):
        _pixel_row(
            idx // n, idx % n, px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
            ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
        )  # fmt: skip


# --------------------------------------------------------------------------------------------
# Tilted views: shared 2-D sample rays (see the module docstring, "Tilted cameras")
# --------------------------------------------------------------------------------------------
@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _line_point(side, s, gx, gy, dx, dy):
    """Where the ray crosses the grid line it just crossed: the other coordinate."""
    return gy + s * dy if side == 0 else gx + s * dx


@njit(cache=True)
def _trace_sample(gx, gy, dx, dy, t_lim, code, obj, clear, evi, evf, base):
    """Walk one 2-D sample ray (grid units, unit direction ``(dx, dy)``, parameter ``t`` in
    cells) from the camera and record what it crosses into ``evi``/``evf`` rows ``base...``:
    each run of cells of one box (its entry and exit grid lines), then one end event (the
    first wall's face, the grid's edge, or ``t_lim``). Returns the number of events, or -1 if
    more than ``_TILT_MAXEV`` were needed.

    Line encoding: axis 0 is the line ``x = coord``, axis 1 ``y = coord``, axis -1 the camera's
    own cell (the ray starts inside it), -2 not a line (only inside open cells)."""
    gh, gw = code.shape
    _, s_out = _grid_entry(gx, gy, dx, dy, float(gw), float(gh))
    t_end = t_lim if t_lim < s_out else s_out
    cheb = max(abs(dx), abs(dy))
    ix, iy, stx, sty, nsx, nsy, dsx, dsy = _dda_start(gx, gy, dx, dy, 0.0, gw, gh)
    s = 0.0
    side = -1
    line = 0
    n = 0
    run_oi = -1
    while True:
        if ix < 0 or iy < 0 or ix >= gw or iy >= gh:
            break
        cc = code[iy, ix]
        is_wall = cc == _WALL or cc == _FRAME
        oi = -1 if is_wall else obj[iy, ix]
        if run_oi >= 0 and oi != run_oi:
            e = base + n - 1
            evi[e, 4] = side
            evi[e, 5] = line
            evf[e, 2] = _line_point(side, s, gx, gy, dx, dy)
            evf[e, 3] = s
            run_oi = -1
        if is_wall:
            if n >= _TILT_MAXEV:
                return -1
            e = base + n
            evi[e, 0] = _EV_WALL
            evi[e, 1] = 0
            evi[e, 2] = side
            evi[e, 3] = line
            evf[e, 0] = _line_point(side, s, gx, gy, dx, dy)
            evf[e, 1] = s
            return n + 1
        if oi >= 0 and oi != run_oi:
            if n >= _TILT_MAXEV - 1:
                return -1
            e = base + n
            evi[e, 0] = _EV_RUN
            evi[e, 1] = oi
            evi[e, 2] = side
            evi[e, 3] = line
            evi[e, 4] = -1
            evi[e, 5] = 0
            evf[e, 0] = _line_point(side, s, gx, gy, dx, dy)
            evf[e, 1] = s
            n += 1
            run_oi = oi
        s_exit = nsx if nsx < nsy else nsy
        if s_exit >= t_end:
            break
        s, ix, iy, nsx, nsy, side = _dda_advance(
            gx, gy, dx, dy, cheb, s, t_end, clear[iy, ix], ix, iy, stx, sty, nsx, nsy, dsx, dsy, gw, gh
        )  # fmt: skip
        if side == -3:
            break
        if side == 0:
            line = ix if stx > 0 else ix + 1
        elif side == 1:
            line = iy if sty > 0 else iy + 1
        else:
            side = -2  # jumped: not on a grid line
    # The end: the grid's edge (where the ray leaves the grid) or the distance limit.
    e = base + n
    evi[e, 1] = 0
    evi[e, 4] = -1
    evi[e, 5] = 0
    if s_out <= t_lim:
        tx = (gw - gx) / dx if dx > 0.0 else ((0.0 - gx) / dx if dx < 0.0 else 1e30)
        ty = (gh - gy) / dy if dy > 0.0 else ((0.0 - gy) / dy if dy < 0.0 else 1e30)
        evi[e, 0] = _EV_EXIT
        if tx <= ty:
            evi[e, 2] = 0
            evi[e, 3] = gw if dx > 0.0 else 0
            evf[e, 0] = gy + s_out * dy
        else:
            evi[e, 2] = 1
            evi[e, 3] = gh if dy > 0.0 else 0
            evf[e, 0] = gx + s_out * dx
        evf[e, 1] = s_out
    else:
        evi[e, 0] = _EV_LIMIT
        evi[e, 2] = -2
        evi[e, 3] = 0
        evf[e, 0] = 0.0
        evf[e, 1] = t_lim
    if run_oi >= 0:
        r = base + n - 1
        evi[r, 4] = evi[e, 2] if evi[e, 0] == _EV_EXIT else -2
        evi[r, 5] = evi[e, 3]
        evf[r, 2] = evf[e, 0]
        evf[r, 3] = evf[e, 1]
    return n + 1


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _events_match(evi, evf, ea, eb):
    """Whether event rows ``ea`` and ``eb`` of two neighbouring sample rays are the same
    crossing: same kind, box and grid lines, crossing points less than one cell apart."""
    k = evi[ea, 0]
    if k != evi[eb, 0] or k == _EV_LIMIT:
        return False
    if evi[ea, 1] != evi[eb, 1] or evi[ea, 2] != evi[eb, 2] or evi[ea, 3] != evi[eb, 3]:
        return False
    if evi[ea, 2] == -2:
        return False
    if evi[ea, 2] >= 0 and abs(evf[ea, 0] - evf[eb, 0]) >= 1.0:
        return False
    if k == _EV_RUN:
        if evi[ea, 4] < 0 or evi[ea, 4] != evi[eb, 4] or evi[ea, 5] != evi[eb, 5]:
            return False
        if abs(evf[ea, 2] - evf[eb, 2]) >= 1.0:
            return False
    return True


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _events_alike(evi, ea, eb, obj_rect):
    """Whether event rows ``ea`` and ``eb`` name the same crossing whatever the distance between
    them: same kind, box and grid lines (a run: of a box whose cells fill a rectangle, entered and
    left through grid lines)."""
    k = evi[ea, 0]
    if k != evi[eb, 0] or k == _EV_LIMIT or k == _EV_EXIT:
        return False
    for i in range(1, 6 if k == _EV_RUN else 4):
        if evi[ea, i] != evi[eb, i]:
            return False
    if evi[ea, 2] == -2:
        return False
    if k == _EV_RUN and (evi[ea, 4] < 0 or obj_rect[evi[ea, 1], 0] < 0):
        return False
    return True


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _wedge_piece(u0, v0, u1, v1, u2, v2, umin, umax, ia, ib, swap, nv, sat, obj_rect, evi, e0, n_runs):
    """Solid cells, less the cells of the run events' boxes, among the cells of columns
    ``ia..ib`` (along the triangle's longer axis) that the triangle's extent over them spans."""
    ul = max(float(ia), umin)
    ur = min(float(ib + 1), umax)
    vlo = 1e300
    vhi = -1e300
    for k in range(3):  # the triangle's extent over [ul, ur]: its edges' extents
        if k == 0:
            pu, pv, qu, qv = u0, v0, u1, v1
        elif k == 1:
            pu, pv, qu, qv = u1, v1, u2, v2
        else:
            pu, pv, qu, qv = u2, v2, u0, v0
        lo = min(pu, qu)
        hi = max(pu, qu)
        if hi < ul or lo > ur:
            continue
        if hi - lo < 1e-12:
            vlo = min(vlo, min(pv, qv))
            vhi = max(vhi, max(pv, qv))
            continue
        slope = (qv - pv) / (qu - pu)
        va = pv + (max(lo, ul) - pu) * slope
        vb = pv + (min(hi, ur) - pu) * slope
        vlo = min(vlo, min(va, vb))
        vhi = max(vhi, max(va, vb))
    if vlo > vhi:
        return 0
    j0 = max(int(math.floor(vlo - 1e-9)), 0)
    j1 = min(int(math.ceil(vhi + 1e-9)) - 1, nv - 1)
    if j0 > j1:
        return 0
    if swap:
        cnt = sat[ib + 1, j1 + 1] - sat[ia, j1 + 1] - sat[ib + 1, j0] + sat[ia, j0]
    else:
        cnt = sat[j1 + 1, ib + 1] - sat[j0, ib + 1] - sat[j1 + 1, ia] + sat[j0, ia]
    for k in range(n_runs):
        if cnt == 0:
            break
        oi = evi[e0 + k, 1]
        c0 = obj_rect[oi, 0]
        r0 = obj_rect[oi, 1]
        c1 = obj_rect[oi, 2]
        r1 = obj_rect[oi, 3]
        if swap:
            du = min(ib, r1) - max(ia, r0) + 1
            dv = min(j1, c1) - max(j0, c0) + 1
        else:
            du = min(ib, c1) - max(ia, c0) + 1
            dv = min(j1, r1) - max(j0, r0) + 1
        if du > 0 and dv > 0:
            cnt -= du * dv
    return cnt


@njit(cache=True, error_model="numpy")
def _wedge_clear(cx, cy, ax_, ay_, bx_, by_, sat, obj_rect, evi, e0, n_runs):
    """Whether every solid cell (wall or box) meeting the triangle ``C, A, B`` (grid units) is a
    cell of one of the boxes of the run events ``evi[e0 : e0 + n_runs]``. The cells are counted
    in the summed-area table ``sat`` of solid cells, less the cells of those boxes (rectangles,
    ``obj_rect``), over the cells the triangle spans in a few bands across its longer axis,
    and where a band holds others, column by column (the cells the triangle meets there)."""
    gh = sat.shape[0] - 1
    gw = sat.shape[1] - 1
    swap = abs(0.5 * (ay_ + by_) - cy) > abs(0.5 * (ax_ + bx_) - cx)  # columns along y
    if swap:
        u0, v0, u1, v1, u2, v2, nu, nv = cy, cx, ay_, ax_, by_, bx_, gh, gw
    else:
        u0, v0, u1, v1, u2, v2, nu, nv = cx, cy, ax_, ay_, bx_, by_, gw, gh
    umin = min(u0, min(u1, u2)) - 1e-9
    umax = max(u0, max(u1, u2)) + 1e-9
    i0 = max(int(math.floor(umin)), 0)
    i1 = min(int(math.ceil(umax)) - 1, nu - 1)
    n = i1 - i0 + 1
    if n <= 0:
        return True
    n_bands = 1 if n <= 4 else (2 if n <= 12 else 4)
    for band in range(n_bands):
        ia = i0 + (n * band) // n_bands
        ib = i0 + (n * (band + 1)) // n_bands - 1
        if ia > ib:
            continue
        if _wedge_piece(u0, v0, u1, v1, u2, v2, umin, umax, ia, ib, swap, nv, sat, obj_rect, evi, e0, n_runs) == 0:
            continue
        if ia == ib:
            return False
        for i in range(ia, ib + 1):
            if _wedge_piece(u0, v0, u1, v1, u2, v2, umin, umax, i, i, swap, nv, sat, obj_rect, evi, e0, n_runs) != 0:
                return False
    return True


@njit(cache=True, error_model="numpy")
def _pair_certificate(evi, evf, n_ev, sa, sb, dphi, gx, gy, da_x, da_y, db_x, db_y, sat_solid, sat_wall, obj_rect, need2, best):
    """What a pixel between sample rays ``sa`` and ``sb`` (``dphi`` radians apart, unit grid
    directions ``da``, ``db``) may take from ``sa``'s events: ``(n_trusted, full, limit2)``.
    ``full``: every ray between them crosses the same boxes and grid lines and ends on the same
    wall face (exact for any pixel). Otherwise a pixel whose walk stops within
    ``sqrt(limit2)`` cells sees only the first ``n_trusted`` events (``limit2 < 0``: none).

    Two proofs, the better one wins: (1) the rays cross the same lines less than a cell apart,
    so no cell fits between them (the first disagreeing event, or where the rays drift a cell
    apart, bounds the distance); (2) the triangle between the rays holds no solid cell but the
    cells of the boxes both cross (each box's cells a rectangle, entered and left through the
    same lines), and the wall face they end on is wall all the way between them: every ray in
    between then crosses those boxes through those lines and ends on that face. Unless ``best``,
    a certificate reaching ``need2`` (cells squared) ends the search, and one that cannot is
    not tried."""
    na = n_ev[sa]
    nb = n_ev[sb]
    if na <= 0 or nb <= 0:
        return 0, False, -1.0
    m = na if na < nb else nb
    n1 = m
    lim1 = 0.0
    for j in range(m):
        ea = sa * _TILT_MAXEV + j
        eb = sb * _TILT_MAXEV + j
        if not _events_match(evi, evf, ea, eb):
            d = evf[ea, 1] if evf[ea, 1] < evf[eb, 1] else evf[eb, 1]
            lim = 0.99 / (2.0 * math.tan(0.5 * dphi))
            if d < lim:
                lim = d
            lim -= _TILT_MARGIN
            n1 = j
            lim1 = lim * lim if lim > 0.0 else -1.0
            break
    else:
        return m, True, 0.0
    if not best and lim1 > need2:
        return n1, False, lim1
    # (2): the events alike whatever their distance, then the triangle up to the first other one.
    n2 = 0
    while n2 < m and _events_alike(evi, sa * _TILT_MAXEV + n2, sb * _TILT_MAXEV + n2, obj_rect):
        n2 += 1
    ea = sa * _TILT_MAXEV
    eb = sb * _TILT_MAXEV
    if n2 == na and n2 == nb and evi[ea + n2 - 1, 0] == _EV_WALL and evi[ea + n2 - 1, 2] >= 0:
        ew = ea + n2 - 1
        ax = evi[ew, 2]
        line = evi[ew, 3]
        va = evf[ew, 0]
        vb = evf[eb + n2 - 1, 0]
        # The face: wall cells beyond the line all the way between the two crossings.
        lo = int(math.floor(min(va, vb)))
        hi = int(math.floor(max(va, vb)))
        gh = sat_wall.shape[0] - 1
        gw = sat_wall.shape[1] - 1
        ok = False
        if ax == 0:
            wc = line if line > gx else line - 1
            if 0 <= wc < gw and lo >= 0 and hi < gh:
                ok = sat_wall[hi + 1, wc + 1] - sat_wall[lo, wc + 1] - sat_wall[hi + 1, wc] + sat_wall[lo, wc] == hi - lo + 1
        else:
            wr = line if line > gy else line - 1
            if 0 <= wr < gh and lo >= 0 and hi < gw:
                ok = sat_wall[wr + 1, hi + 1] - sat_wall[wr, hi + 1] - sat_wall[wr + 1, lo] + sat_wall[wr, lo] == hi - lo + 1
        if ok:
            # The triangle up to (just short of) the face.
            ta = evf[ew, 1] * (1.0 - 1e-7)
            tb = evf[eb + n2 - 1, 1] * (1.0 - 1e-7)
            if _wedge_clear(gx, gy, gx + ta * da_x, gy + ta * da_y, gx + tb * db_x, gy + tb * db_y, sat_solid, obj_rect, evi, ea, n2 - 1):
                return n2, True, 0.0
    # The triangle up to half a cell short of the first event that differs (or of the end).
    k = n2 if n2 < m else m - 1
    d = min(evf[ea + k, 1], evf[eb + k, 1]) - 0.5
    if d > 0.0:
        lim = d * math.cos(0.5 * dphi) - 0.01
        if lim > 0.0 and lim * lim > lim1 and (best or lim * lim > need2):
            if _wedge_clear(gx, gy, gx + d * da_x, gy + d * da_y, gx + d * db_x, gy + d * db_y, sat_solid, obj_rect, evi, ea, min(n2, k)):
                return min(n2, k), False, lim * lim
    return n1, False, lim1


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _tilt_reach(ta, tb, xmax, a_sorted, reach_max, n_sr, res):
    """The farthest walk (cells) of a pixel of the band whose angle from the heading has its
    tangent between ``ta`` and ``tb``: only rows with a small forward component turn far, and
    they look steeply down or up, so their walks are short."""
    turn = 0.0 if ta <= 0.0 <= tb else min(abs(ta), abs(tb))
    i = n_sr - 1
    if turn > 0.0:
        lim = xmax / turn * (1.0 + 1e-9)
        lo = 0
        hi = n_sr
        while lo < hi:  # the last row whose forward component is at most lim
            mid = (lo + hi) // 2
            if a_sorted[mid] <= lim:
                lo = mid + 1
            else:
                hi = mid
        i = lo - 1
        if i < 0:
            return 0.0
    t2 = min(max(ta * ta, tb * tb), 199.0)  # (tan 1.5)^2
    return reach_max[i] * math.sqrt(1.0 + t2) / res


@njit(cache=True, error_model="numpy")
def _tilt_band(
    b, r0, r1, n_samples, phi_lo, dphi, counts, ws, tilt,
    px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
):  # fmt: skip
    """Rows ``r0:r1`` of tilted frame ``b``: cast the sample rays those rows need (angles
    ``phi_lo + k dphi`` from the heading, ``k < n_samples``, and between two that do not
    certify each other for the pixels between them, halving the interval until few pixels are
    left in it), then draw every pixel from the pair of sample rays around its own, or by its
    own ray from where the pair's certificate ends. ``n_samples == 0``: every pixel by its own
    ray. ``counts`` (4,) adds pixels fully drawn from samples, pixels by their own ray, sample
    rays cast, and pixels drawn from samples up to a distance then by their own ray."""
    w = xn.shape[0]
    sat_solid, sat_wall, obj_rect = tilt
    sh = math.sin(heading[b])
    chh = math.cos(heading[b])
    sp = math.sin(pitch[b])
    cp = math.cos(pitch[b])
    gx = (px[b] - ox) / res
    gy = (py[b] - oy) / res
    xmax = max(abs(xn[0]), abs(xn[w - 1]))
    a_ok = xmax / math.tan(_TILT_MAX_ANGLE)
    n_own = 0
    a_lo = 1e300
    a_hi = 0.0
    density = 0.0  # pixels per unit of u (the tangent of a pixel's angle), summed over rows
    pitch_x = 2.0 * xmax / w if w > 1 else 1.0
    for r in range(r0, r1):
        a = cp - yn[r] * sp
        if n_samples == 0 or a < a_ok:
            _pixel_row(
                b, r, px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
                ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
            )  # fmt: skip
            n_own += w
        else:
            a_lo = min(a_lo, a)
            a_hi = max(a_hi, a)
            density += a / pitch_x
    if a_lo == 1e300:
        counts[1] += n_own
        return
    (evi, evf, n_ev, sphi, sdir, order, otau, ic_n, ic_full, ic_lim, iw, a_sorted, reach_max, stack,
     state, rec_i, rec_f, pend) = ws  # fmt: skip
    n_slots = n_ev.shape[0]
    t_lim = far * math.sqrt(a_hi * a_hi + xmax * xmax) / res + 2.0 * _TILT_MARGIN + 2.0
    phi_band = math.atan(xmax / a_lo)
    k_lo = max(0, int(math.floor((-phi_band - phi_lo) / dphi)) - 1)
    k_hi = min(n_samples - 1, int(math.ceil((phi_band - phi_lo) / dphi)) + 1)
    nc = k_hi - k_lo + 1
    # Rows in increasing forward component, with the running maximum of their reach.
    n_sr = 0
    for q in range(r1 - r0):
        r = r0 + q if sp > 0.0 else r1 - 1 - q
        a = cp - yn[r] * sp
        if a < a_ok:
            continue
        dzq = sp + yn[r] * cp
        sfq = -zc / dzq if dzq < 0.0 else ((wall_h - zc) / dzq if dzq > 0.0 else 1e30)
        reach = (far if far < sfq else sfq) * a
        a_sorted[n_sr] = a
        reach_max[n_sr] = reach if n_sr == 0 or reach > reach_max[n_sr - 1] else reach_max[n_sr - 1]
        n_sr += 1
    # The coarse rays, each as far as a pixel that may use it walks (and a margin).
    for q in range(nc):
        phi = phi_lo + (k_lo + q) * dphi
        t = _tilt_reach(math.tan(phi - dphi), math.tan(phi + dphi), xmax, a_sorted, reach_max, n_sr, res) + 2.0 * _TILT_MARGIN + 3.0
        ang = heading[b] + phi
        sphi[q] = phi
        sdir[q, 0] = math.sin(ang)
        sdir[q, 1] = math.cos(ang)
        sdir[q, 2] = math.tan(phi)
        n_ev[q] = _trace_sample(gx, gy, sdir[q, 0], sdir[q, 1], t if t < t_lim else t_lim, code, obj, clear, evi, evf, q * _TILT_MAXEV)
    # The intervals, in order of angle: a coarse pair whose certificate does not reach as far as
    # its pixels walk is halved (depth first), until it does or few pixels are left between.
    n_used = nc
    order[0] = 0
    otau[0] = sdir[0, 2]
    n_out = 1
    for q in range(nc - 1):
        sa = q
        stack[0] = q + 1
        depth = 1
        while depth > 0:
            sb = stack[depth - 1]
            ta = sdir[sa, 2]
            tb = sdir[sb, 2]
            need = _tilt_reach(ta, tb, xmax, a_sorted, reach_max, n_sr, res)
            leaf = n_used >= n_slots or depth >= stack.shape[0] or (tb - ta) * density <= _TILT_MIN_PIXELS
            cn, cf, cl = _pair_certificate(
                evi, evf, n_ev, sa, sb, sphi[sb] - sphi[sa], gx, gy, sdir[sa, 0], sdir[sa, 1], sdir[sb, 0], sdir[sb, 1],
                sat_solid, sat_wall, obj_rect, need * need, leaf,
            )  # fmt: skip
            done = need <= 0.0 or cf or cl > need * need
            if not done and not leaf:
                pm = 0.5 * (sphi[sa] + sphi[sb])
                am = heading[b] + pm
                t = need + 2.0 * _TILT_MARGIN + 3.0
                sphi[n_used] = pm
                sdir[n_used, 0] = math.sin(am)
                sdir[n_used, 1] = math.cos(am)
                sdir[n_used, 2] = math.tan(pm)
                n_ev[n_used] = _trace_sample(gx, gy, sdir[n_used, 0], sdir[n_used, 1], t if t < t_lim else t_lim, code, obj, clear, evi, evf, n_used * _TILT_MAXEV)
                stack[depth] = n_used
                depth += 1
                n_used += 1
                continue
            ic_n[n_out - 1] = cn
            ic_full[n_out - 1] = cf
            ic_lim[n_out - 1] = cl
            order[n_out] = sb
            otau[n_out] = tb
            n_out += 1
            sa = sb
            depth -= 1
    n_int = n_out - 1
    # The intervals whose first event on both rays is one wall face: its line, the cells of
    # the face between the two crossings, and their kind and front room when one for all.
    gh, gw = code.shape
    for q in range(n_int):
        iw[q, 0] = -1
        if ic_n[q] < 1:
            continue
        ea = order[q] * _TILT_MAXEV
        eb = order[q + 1] * _TILT_MAXEV
        ax = evi[ea, 2]
        line = evi[ea, 3]
        if evi[ea, 0] != _EV_WALL or ax < 0 or evi[eb, 0] != _EV_WALL or evi[eb, 2] != ax or evi[eb, 3] != line:
            continue
        lo = int(math.floor(min(evf[ea, 0], evf[eb, 0])))
        hi = int(math.floor(max(evf[ea, 0], evf[eb, 0])))
        g = gx if ax == 0 else gy
        wc = line if line > g else line - 1
        ncell = wc - 1 if line > g else wc + 1
        n_along = gh if ax == 0 else gw
        n_across = gw if ax == 0 else gh
        if lo < 0 or hi >= n_along or min(wc, ncell) < 0 or max(wc, ncell) >= n_across:
            continue
        kind = -2
        srow = -2
        ok = True
        for v in range(lo, hi + 1 if hi - lo < 16 else lo):  # (a longer face: its cells one by one)
            cw = code[v, wc] if ax == 0 else code[wc, v]
            cnn = code[v, ncell] if ax == 0 else code[ncell, v]
            if (cw != _WALL and cw != _FRAME) or cnn == _WALL or cnn == _FRAME:
                ok = False
                break
            k = _K_WALL if cw == _WALL else _K_FRAME
            rr = room[v, ncell] if ax == 0 else room[ncell, v]
            kind = k if kind == -2 else (kind if kind == k else -1)
            srow = rr if srow == -2 else (srow if srow == rr else -1)
        if not ok:
            continue
        if kind == -2:
            kind = -1
            srow = -1
        iw[q, 0] = ax
        iw[q, 1] = line
        iw[q, 2] = lo
        iw[q, 3] = hi
        iw[q, 4] = wc
        iw[q, 5] = ncell
        iw[q, 6] = kind
        iw[q, 7] = srow
    out_rgb, out_depth, out_sroom, out_sobj = outs
    want_rgb, want_depth, want_sroom, want_sobj = wants
    style_type, wall_tex, floor_tex, ceil_rgb, frame_rgb, obj_id, obj_rgb, obj_type, light_lut = style
    rgb_f = out_rgb.reshape(-1)  # flat views (the buffers are C-contiguous)
    depth_f = out_depth.reshape(-1)
    sroom_f = out_sroom.reshape(-1)
    sobj_f = out_sobj.reshape(-1)
    wall_f = wall_tex.reshape(-1)
    floor_f = floor_tex.reshape(-1)
    # Three passes (see _tilt_pass_a, _b, _c), each its own function; the lists that pass the
    # rare pixels on are flushed whenever they might fill up.
    state[:] = 0  # -, rays cast, pixels from samples, partly, own rays
    state[1] = n_used
    ra = r0
    while ra < r1:
        n_pend, ra = _tilt_pass_a(
            b, ra, r1, sh, chh, sp, cp, gx, gy, px[b], py[b], zc, wall_h, near, far, ray_mode, ox, oy, res, a_ok,
            n_int, order, otau, ic_n, ic_full, ic_lim, iw, xn, yn, evi, state,
            code, room, obj_zmin, obj_zmax, style_type, light_lut, ceil_rgb, wall_f, floor_f, frame_rgb, obj_id, obj_rgb, obj_type,
            rgb_f, depth_f, sroom_f, sobj_f, want_rgb, want_depth, want_sroom, want_sobj, pend,
        )  # fmt: skip
        if n_pend > 0:
            n_rec = _tilt_pass_b(
                b, sh, chh, sp, cp, gx, gy, px[b], py[b], zc, wall_h, far, ox, oy, res,
                order, ic_n, ic_full, ic_lim, xn, yn, evi, state,
                code, obj, clear, room, obj_zmin, obj_zmax, ray_mode, rec_i, rec_f, pend, n_pend,
            )  # fmt: skip
            _tilt_pass_c(rec_i, rec_f, n_rec, near, far, ray_mode, wall_h, style, rgb_f, depth_f, sroom_f, sobj_f, wants)
    counts[0] += state[2]
    counts[1] += n_own + state[4]
    counts[2] += state[1]
    counts[3] += state[3]


@njit(cache=True)
def _tilt_workspace(max_samples, h, w):
    """Scratch of :func:`_tilt_band` for frames of at most ``max_samples`` coarse sample rays
    and ``h x w`` pixels, allocated once per run of tasks (see :func:`_render_tilted`)."""
    n_slots = max_samples + _TILT_POOL
    cap = max(_TILT_LIST, 2 * w)
    return (
        np.empty((n_slots * _TILT_MAXEV, 6), np.int32), np.empty((n_slots * _TILT_MAXEV, 4)), np.empty(n_slots, np.int64),
        np.empty(n_slots), np.empty((n_slots, 3)), np.empty(n_slots, np.int64), np.empty(n_slots),
        np.empty(n_slots, np.int64), np.empty(n_slots, np.bool_), np.empty(n_slots), np.empty((n_slots, 8), np.int64),
        np.empty(h), np.empty(h), np.empty(_TILT_DEPTH, np.int64),
        np.zeros(5, np.int64), np.empty((cap, 5), np.int64), np.empty((cap, 5)), np.empty((cap, 3), np.int64),
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _tilt_pass_a(
    b, r0, r1, sh, chh, sp, cp, gx, gy, bx, by, zc, wall_h, near, far, ray_mode, ox, oy, res, a_ok,
    n_int, order, otau, ic_n, ic_full, ic_lim, iw, xn, yn, evi, state,
    code, room, obj_zmin, obj_zmax, style_type, light_lut, ceil_rgb, wall_f, floor_f, frame_rgb, obj_id, obj_rgb, obj_type,
    rgb_f, depth_f, sroom_f, sobj_f, want_rgb, want_depth, want_sroom, want_sobj, pend,
):  # fmt: skip
    """Pass A of rows ``r0:r1`` of tilted frame ``b`` (see :func:`_tilt_band`): every pixel
    whose pair of sample rays covers its whole walk (the pairs' intervals ``order``, ``otau``,
    certificates ``ic_*``), with every distance and hit point from the pixel's own ray and the
    grid lines from the pair: the arithmetic of :func:`_pixel_row` and :func:`_write_pixel`.
    A row is walked left to right (``u = xn / fw``, the tangent of a pixel's angle from the
    heading, grows with the column), its pair's data kept at hand while it stays in one
    interval. A pair whose first event is a wall face (``iw``: its line, the cells it spans
    between the two rays, their kind and the room in front when one for all) needs no event
    list: one division tells the face from what lies before it. Textured pixels are textured
    after the row, in loops of their own (many texel loads in flight). Uncovered pixels, and
    the few whose hit point rounds off its cell, go to ``pend`` (for :func:`_tilt_pass_b`).
    Returns ``(n_pend, next_row)``: it stops after a row when ``pend`` could overflow in the
    next, and the caller hands it on and calls again from ``next_row``. A pass of its own:
    with the rare paths in the same function the compiler keeps far fewer of this loop's
    values in registers."""
    h = yn.shape[0]
    w = xn.shape[0]
    gh, gw = code.shape
    inv_res = 1.0 / res
    n_light = light_lut.shape[0]
    tz_scale = _TEX_Z / wall_h
    n_pend = 0
    n_shared = 0
    fl_pix = np.empty(w, np.int64)  # a row's floor and wall pixels, their texels and light
    fl_tex = np.empty(w, np.int64)
    wl_pix = np.empty(w, np.int64)
    wl_tex = np.empty(w, np.int64)
    wl_light = np.empty(w)
    r = r0
    for r in range(r0, r1):
        fw = cp - yn[r] * sp
        if fw < a_ok:
            continue
        dz = sp + yn[r] * cp
        sf = _plane_depth(zc, dz, wall_h)
        s_st = far if far < sf else sf
        ia = 1.0 / fw
        # Row constants of floor / ceiling pixels (the arithmetic of _write_pixel).
        d_row = sf if sf > near else near
        if d_row > far:
            d_row = far
        li = int(sf * _LIGHT_RES) if sf < far else n_light - 1
        if li >= n_light:
            li = n_light - 1
        light_fc = light_lut[li]
        light_fc *= 0.9 if dz < 0.0 else 0.85
        floor_row = sf < far
        pix0 = (b * h + r) * w
        n_fl = 0
        n_wl = 0
        q = -1
        q_end = -1e300  # u where the pixel's interval ends
        q_base = 0
        q_n = 0
        q_full = False
        q_lim = 0.0
        w_ax = -1
        w_line = 0
        w_lo = 0
        w_hi = 0
        w_wc = 0
        w_nc = 0
        w_kind = 0
        w_srow = 0
        for c in range(w):
            u = xn[c] * ia
            if u >= q_end:
                while q < n_int - 1 and u >= otau[q + 1]:
                    q += 1
                if q < 0:
                    q = 0
                q_end = otau[q + 1] if q < n_int - 1 else 1e300
                q_base = order[q] * _TILT_MAXEV
                q_n = ic_n[q]
                q_full = ic_full[q]
                q_lim = ic_lim[q]
                w_ax = iw[q, 0]
                w_line = iw[q, 1]
                w_lo = iw[q, 2]
                w_hi = iw[q, 3]
                w_wc = iw[q, 4]
                w_nc = iw[q, 5]
                w_kind = iw[q, 6]
                w_srow = iw[q, 7]
            dxw = sh * fw + xn[c] * chh
            dyw = chh * fw - xn[c] * sh
            ddx = dxw * inv_res
            ddy = dyw * inv_res
            if not q_full and s_st * s_st * (ddx * ddx + ddy * ddy) >= q_lim:
                pend[n_pend, 0] = r  # not covered: pass B
                pend[n_pend, 1] = c
                pend[n_pend, 2] = q
                n_pend += 1
                continue
            kind = _K_NOTHING
            s_hit = far
            side_hit = 0
            srow = 0
            oi_hit = 0
            bad = False
            if w_ax >= 0:
                # A wall face first: the face, or the floor / ceiling before it.
                if w_ax == 0:
                    s_w = (w_line - gx) / ddx
                    if s_w < s_st:
                        vi = int(math.floor(gy + s_w * ddy))
                        if vi < w_lo or vi > w_hi:
                            bad = True  # off the face's cells: rounding
                        else:
                            kind = w_kind if w_kind > 0 else (_K_WALL if code[vi, w_wc] == _WALL else _K_FRAME)
                            srow = w_srow if w_srow >= 0 else room[vi, w_nc]
                            s_hit = s_w
                else:
                    s_w = (w_line - gy) / ddy
                    if s_w < s_st:
                        vi = int(math.floor(gx + s_w * ddx))
                        if vi < w_lo or vi > w_hi:
                            bad = True
                        else:
                            kind = w_kind if w_kind > 0 else (_K_WALL if code[w_wc, vi] == _WALL else _K_FRAME)
                            srow = w_srow if w_srow >= 0 else room[w_nc, vi]
                            s_hit = s_w
                side_hit = w_ax
            else:
                # The trusted events (boxes, then maybe a wall face): the arithmetic of _pixel_row,
                # with every distance from the pixel's own ray and the grid lines the pair crossed.
                for j in range(q_n):
                    e = q_base + j
                    ek = evi[e, 0]
                    ax = evi[e, 2]
                    if ek == _EV_RUN:
                        if ax < 0:
                            s0 = 0.0
                        elif ax == 0:
                            s0 = (evi[e, 3] - gx) / ddx
                        else:
                            s0 = (evi[e, 3] - gy) / ddy
                        if s0 >= s_st:
                            break
                        ex = evi[e, 4]
                        if ex == 0:
                            s1 = (evi[e, 5] - gx) / ddx
                        elif ex == 1:
                            s1 = (evi[e, 5] - gy) / ddy
                        else:
                            s1 = s_st
                        if s1 > s_st:
                            s1 = s_st
                        oi = evi[e, 1]
                        k2, st = _object_hit(zc, dz, s0, s1, obj_zmin[oi], obj_zmax[oi])
                        if k2 != 0 and st < sf:
                            kind = k2
                            s_hit = st
                            side_hit = ax if ax > 0 else 0
                            oi_hit = oi
                            break
                    elif ek == _EV_WALL:
                        if ax < 0:
                            bad = True  # the camera stands in a wall: leave it to the own ray
                            break
                        s_w, wix, wiy, nix, niy = _wall_event_cells(evi, e, ax, gx, gy, ddx, ddy)
                        if s_w >= s_st:
                            break
                        if wix < 0 or wiy < 0 or wix >= gw or wiy >= gh or nix < 0 or niy < 0 or nix >= gw or niy >= gh:
                            bad = True
                            break
                        cw = code[wiy, wix]
                        cn = code[niy, nix]
                        if (cw != _WALL and cw != _FRAME) or cn == _WALL or cn == _FRAME:
                            bad = True  # the hit point rounded off its cell
                            break
                        kind = _K_WALL if cw == _WALL else _K_FRAME
                        s_hit = s_w
                        side_hit = ax
                        srow = room[niy, nix]
                        break
                    else:  # the grid's edge: the pixel's own ray decides where it leaves the grid
                        bad = True
                        break
            fx = 0.0
            fy = 0.0
            if not bad and kind == _K_NOTHING and floor_row:
                s_hit = sf
                fx = bx + sf * dxw
                fy = by + sf * dyw
                fix = int(math.floor((fx - ox) * inv_res))
                fiy = int(math.floor((fy - oy) * inv_res))
                if fix >= 0 and fiy >= 0 and fix < gw and fiy < gh:
                    fc = code[fiy, fix]
                    if fc == _WALL or fc == _FRAME:
                        bad = True
                    else:
                        srow = room[fiy, fix]
                        if dz < 0.0:
                            kind = _K_GROUND if fc == _OUTDOOR else _K_FLOOR
                        else:
                            kind = _K_SKY if fc == _OUTDOOR else _K_CEILING
            if bad:
                pend[n_pend, 0] = r
                pend[n_pend, 1] = c
                pend[n_pend, 2] = q
                n_pend += 1
                continue
            pix = pix0 + c
            if kind == _K_FLOOR or kind == _K_CEILING or kind == _K_GROUND:
                # The arithmetic of _write_pixel's _K_FLOOR / _K_GROUND / _K_CEILING, with the row's constants.
                if want_depth:
                    if ray_mode:
                        d = sf * math.sqrt(dxw * dxw + dyw * dyw + dz * dz)
                        if d < near:
                            d = near
                        if d > far:
                            d = far
                        depth_f[pix] = d
                    else:
                        depth_f[pix] = d_row
                if want_sroom:
                    sroom_f[pix] = style_type[srow]
                if want_sobj:
                    sobj_f[pix] = -1
                if want_rgb:
                    if kind != _K_CEILING:
                        tx = min(max(int((fx - math.floor(fx)) * _TEX_F), 0), _TEX_F - 1)
                        ty = min(max(int((fy - math.floor(fy)) * _TEX_F), 0), _TEX_F - 1)
                        fl_pix[n_fl] = 3 * pix  # textured after the row (see below)
                        fl_tex[n_fl] = ((srow * _TEX_F + ty) * _TEX_F + tx) * 3
                        n_fl += 1
                    else:
                        rgb_f[3 * pix] = np.uint8(min(255.0, ceil_rgb[srow, 0] * light_fc + 0.5))
                        rgb_f[3 * pix + 1] = np.uint8(min(255.0, ceil_rgb[srow, 1] * light_fc + 0.5))
                        rgb_f[3 * pix + 2] = np.uint8(min(255.0, ceil_rgb[srow, 2] * light_fc + 0.5))
                continue
            if kind == _K_WALL or kind == _K_FRAME:
                # The arithmetic of _write_pixel's _K_WALL / _K_FRAME.
                if want_depth:
                    d = s_hit
                    if ray_mode:
                        d = s_hit * math.sqrt(dxw * dxw + dyw * dyw + dz * dz)
                    if d < near:
                        d = near
                    if d > far:
                        d = far
                    depth_f[pix] = d
                if want_sroom:
                    sroom_f[pix] = style_type[srow]
                if want_sobj:
                    sobj_f[pix] = -1
                if want_rgb:
                    li = int(s_hit * _LIGHT_RES)
                    if li >= n_light:
                        li = n_light - 1
                    light = light_lut[li]
                    if side_hit == 0:
                        light *= 0.8
                    if kind == _K_WALL:
                        uu = by + s_hit * dyw if side_hit == 0 else bx + s_hit * dxw
                        iu = min(max(int((uu - math.floor(uu)) * _TEX_U), 0), _TEX_U - 1)
                        iz = min(max(int((zc + dz * s_hit) * tz_scale), 0), _TEX_Z - 1)
                        wl_pix[n_wl] = 3 * pix
                        wl_tex[n_wl] = ((srow * _TEX_Z + iz) * _TEX_U + iu) * 3
                        wl_light[n_wl] = light
                        n_wl += 1
                    else:
                        rgb_f[3 * pix] = np.uint8(min(255.0, frame_rgb[0] * light + 0.5))
                        rgb_f[3 * pix + 1] = np.uint8(min(255.0, frame_rgb[1] * light + 0.5))
                        rgb_f[3 * pix + 2] = np.uint8(min(255.0, frame_rgb[2] * light + 0.5))
                continue
            if kind == _K_NOTHING or kind == _K_SKY:
                # The arithmetic of _write_pixel's _K_NOTHING / _K_SKY.
                if want_depth:
                    depth_f[pix] = far
                if want_sroom:
                    sroom_f[pix] = -1
                if want_sobj:
                    sobj_f[pix] = -1
                if want_rgb:
                    sky = kind == _K_SKY
                    rgb_f[3 * pix] = 150 if sky else 0
                    rgb_f[3 * pix + 1] = 185 if sky else 0
                    rgb_f[3 * pix + 2] = 225 if sky else 0
                continue
            # A box face: the arithmetic of _write_pixel's _K_OBJ_*.
            if want_depth:
                d = s_hit
                if ray_mode:
                    d = s_hit * math.sqrt(dxw * dxw + dyw * dyw + dz * dz)
                if d < near:
                    d = near
                if d > far:
                    d = far
                depth_f[pix] = d
            if want_sroom:
                sroom_f[pix] = obj_type[oi_hit]
            if want_sobj:
                sobj_f[pix] = obj_id[oi_hit]
            if want_rgb:
                li = int(s_hit * _LIGHT_RES)
                if li >= n_light:
                    li = n_light - 1
                light = light_lut[li]
                if kind == _K_OBJ_TOP:
                    light *= 1.1
                elif kind == _K_OBJ_BOTTOM:
                    light *= 0.55
                elif side_hit == 0:
                    light *= 0.75
                else:
                    light *= 0.92
                rgb_f[3 * pix] = np.uint8(min(255.0, obj_rgb[oi_hit, 0] * light + 0.5))
                rgb_f[3 * pix + 1] = np.uint8(min(255.0, obj_rgb[oi_hit, 1] * light + 0.5))
                rgb_f[3 * pix + 2] = np.uint8(min(255.0, obj_rgb[oi_hit, 2] * light + 0.5))
        # The row's textured pixels, now that their texels are known: a loop of its own keeps
        # many texel loads in flight.
        for k in range(n_fl):
            o = fl_pix[k]
            t3 = fl_tex[k]
            rgb_f[o] = np.uint8(min(255.0, float(floor_f[t3]) * light_fc + 0.5))
            rgb_f[o + 1] = np.uint8(min(255.0, float(floor_f[t3 + 1]) * light_fc + 0.5))
            rgb_f[o + 2] = np.uint8(min(255.0, float(floor_f[t3 + 2]) * light_fc + 0.5))
        for k in range(n_wl):
            o = wl_pix[k]
            t3 = wl_tex[k]
            light = wl_light[k]
            rgb_f[o] = np.uint8(min(255.0, float(wall_f[t3]) * light + 0.5))
            rgb_f[o + 1] = np.uint8(min(255.0, float(wall_f[t3 + 1]) * light + 0.5))
            rgb_f[o + 2] = np.uint8(min(255.0, float(wall_f[t3 + 2]) * light + 0.5))
        n_shared += w
        if n_pend > pend.shape[0] - w:
            break  # the lists could overflow in the next row: hand over to the caller
    state[2] += n_shared  # the rows' pixels; pass B moves its own out of this tally
    return n_pend, r + 1 if r0 < r1 else r0


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _tilt_record(rec_i, rec_f, n, pix, kind, srow, oi, side, s_hit, bx, by, dxw, dyw, zc, dz, ray_mode):
    """Append a hit to pass C's list: pixel, kind, style row, object, side; z-depth, hit
    point (x, y, z) and the ray's length per unit z-depth."""
    rec_i[n, 0] = pix
    rec_i[n, 1] = kind
    rec_i[n, 2] = srow
    rec_i[n, 3] = oi
    rec_i[n, 4] = side
    rec_f[n, 0] = s_hit
    rec_f[n, 1] = bx + s_hit * dxw
    rec_f[n, 2] = by + s_hit * dyw
    rec_f[n, 3] = zc + dz * s_hit
    rec_f[n, 4] = math.sqrt(dxw * dxw + dyw * dyw + dz * dz) if ray_mode else 1.0
    return n + 1


@njit(cache=True, error_model="numpy")
def _tilt_pass_b(
    b, sh, chh, sp, cp, gx, gy, bx, by, zc, wall_h, far, ox, oy, res,
    order, ic_n, ic_full, ic_lim, xn, yn, evi, state,
    code, obj, clear, room, obj_zmin, obj_zmax, ray_mode, rec_i, rec_f, pend, n_pend,
):  # fmt: skip
    """Pass B of a tilted band: the pixels pass A left (``pend``): the certified distance
    from their pair, then their own walk from there (all the way when nothing
    certifies it: then this is :func:`_pixel_row`'s arithmetic, bit for bit). Hits go to
    pass C's list; returns its length."""
    h = yn.shape[0]
    w = xn.shape[0]
    gh, gw = code.shape
    inv_res = 1.0 / res
    n_rec = 0
    for i in range(n_pend):
        r = pend[i, 0]
        c = pend[i, 1]
        q = pend[i, 2]
        fw = cp - yn[r] * sp
        dz = sp + yn[r] * cp
        sf = _plane_depth(zc, dz, wall_h)
        s_st = far if far < sf else sf
        dxw = sh * fw + xn[c] * chh
        dyw = chh * fw - xn[c] * sh
        ddx = dxw * inv_res
        ddy = dyw * inv_res
        hn2 = ddx * ddx + ddy * ddy
        base = order[q] * _TILT_MAXEV
        p_n = ic_n[q]
        p_full = ic_full[q]
        p_lim = ic_lim[q]
        pass2 = False
        while True:
            s_stop = s_st
            kind = _K_NOTHING
            s_hit = far
            side_hit = 0
            srow = 0
            oi_hit = 0
            last_row = 0
            last_set = False
            bad = False
            fx = 0.0
            fy = 0.0
            reach2 = s_stop * s_stop * hn2  # (cells the walk may cover)^2
            s_cap = 1e300
            if not p_full:
                if p_lim <= 0.0:
                    s_cap = 0.0
                elif reach2 >= p_lim:
                    s_cap = math.sqrt(p_lim / hn2)
            s_lim = s_stop if s_stop < s_cap else s_cap
            rx = 0.0  # 1 / ddx and 1 / ddy, computed when first needed
            ry = 0.0
            for j in range(p_n):
                e = base + j
                ek = evi[e, 0]
                ax = evi[e, 2]
                if ek == _EV_RUN:
                    if ax < 0:
                        s0 = 0.0
                    elif ax == 0:
                        if rx == 0.0:
                            rx = 1.0 / ddx
                        s0 = (evi[e, 3] - gx) * rx
                    else:
                        if ry == 0.0:
                            ry = 1.0 / ddy
                        s0 = (evi[e, 3] - gy) * ry
                    if s0 >= s_lim:
                        break
                    ex = evi[e, 4]
                    if ex == 0:
                        if rx == 0.0:
                            rx = 1.0 / ddx
                        s1 = (evi[e, 5] - gx) * rx
                    elif ex == 1:
                        if ry == 0.0:
                            ry = 1.0 / ddy
                        s1 = (evi[e, 5] - gy) * ry
                    else:
                        s1 = s_lim
                    if s1 > s_lim:
                        s1 = s_lim
                    oi = evi[e, 1]
                    k2, st = _object_hit(zc, dz, s0, s1, obj_zmin[oi], obj_zmax[oi])
                    if k2 != 0 and st < sf:
                        kind = k2
                        s_hit = st
                        side_hit = ax if ax > 0 else 0
                        oi_hit = oi
                        break
                elif ek == _EV_WALL:
                    if ax < 0:
                        s_w = 0.0
                        wix = int(math.floor(gx))
                        wiy = int(math.floor(gy))
                        nix = wix
                        niy = wiy
                    else:
                        s_w, wix, wiy, nix, niy = _wall_event_cells(evi, e, ax, gx, gy, ddx, ddy)
                        if s_w >= s_lim:
                            break
                    if wix < 0 or wiy < 0 or wix >= gw or wiy >= gh or nix < 0 or niy < 0 or nix >= gw or niy >= gh:
                        bad = True
                        break
                    cc = code[wiy, wix]
                    if cc != _WALL and cc != _FRAME:
                        bad = True
                        break
                    if ax >= 0:
                        ncc = code[niy, nix]
                        if ncc == _WALL or ncc == _FRAME:
                            bad = True
                            break
                    kind = _K_WALL if cc == _WALL else _K_FRAME
                    s_hit = s_w
                    side_hit = ax if ax > 0 else 0
                    srow = room[niy, nix]
                    break
                else:  # the grid's edge: this ray may leave the grid before the floor or far
                    s_in, s_out = _grid_entry(gx, gy, ddx, ddy, float(gw), float(gh))
                    if s_out < s_stop:
                        s_stop = s_out
                    break
            if not bad and kind == _K_NOTHING and s_cap < s_stop:
                # Walk the rest of the way (from s_cap; from the camera when nothing is
                # certified), with _pixel_row's arithmetic, so an own walk is bit for bit its.
                ddx = dxw / res
                ddy = dyw / res
                s_in, s_out = _grid_entry(gx, gy, ddx, ddy, float(gw), float(gh))
                if s_cap > s_in:
                    s_in = s_cap
                if s_in <= s_out and s_in < s_stop:
                    if s_out < s_stop:
                        s_stop = s_out
                    # resumed inside a wall (s_cap > 0, no open cell first): rounding, bad
                    kind, s_hit, side_hit, srow, oi_hit, last_row, last_set, bad = _walk_cells(
                        gx, gy, ddx, ddy, s_in, s_stop, sf, far, zc, dz, s_cap > 0.0, code, room, obj, clear, obj_zmin, obj_zmax
                    )  # fmt: skip
                elif s_out < s_stop:
                    s_stop = s_out
            if not bad and kind == _K_NOTHING and sf <= s_stop and sf < far:
                s_hit = sf
                fx = bx + sf * dxw
                fy = by + sf * dyw
                fix = int(math.floor((fx - ox) * inv_res))
                fiy = int(math.floor((fy - oy) * inv_res))
                if fix >= 0 and fiy >= 0 and fix < gw and fiy < gh:
                    fc = code[fiy, fix]
                    if fc == _WALL or fc == _FRAME:
                        if not last_set and not pass2:
                            bad = True
                        srow = last_row
                    else:
                        srow = room[fiy, fix]
                    if dz < 0.0:
                        kind = _K_GROUND if fc == _OUTDOOR else _K_FLOOR
                    else:
                        kind = _K_SKY if fc == _OUTDOOR else _K_CEILING
            if not bad or pass2:
                break
            pass2 = True
            p_n = 0
            p_full = False
            p_lim = -1.0
        state[2] -= 1
        if p_full or (p_lim > 0.0 and reach2 < p_lim):
            state[2] += 1
        elif p_lim > 0.0:
            state[3] += 1
        else:
            state[4] += 1
        n_rec = _tilt_record(rec_i, rec_f, n_rec, (b * h + r) * w + c, kind, srow, oi_hit, side_hit, s_hit, bx, by, dxw, dyw, zc, dz, ray_mode)
    return n_rec


@njit(cache=True)
def _tilt_pass_c(rec_i, rec_f, n_rec, near, far, ray_mode, wall_h, style, rgb_f, depth_f, sroom_f, sobj_f, wants):
    """Pass C of a tilted band: write the hits on pass C's list (the arithmetic of
    :func:`_write_pixel`)."""
    want_rgb, want_depth, want_sroom, want_sobj = wants
    style_type, wall_tex, floor_tex, ceil_rgb, frame_rgb, obj_id, obj_rgb, obj_type, light_lut = style
    n_light = light_lut.shape[0]
    for i in range(n_rec):
        pix = rec_i[i, 0]
        kind = rec_i[i, 1]
        srow = rec_i[i, 2]
        oi = rec_i[i, 3]
        side = rec_i[i, 4]
        s = rec_f[i, 0]
        if kind == _K_NOTHING or kind == _K_SKY:
            if want_depth:
                depth_f[pix] = far
            if want_sroom:
                sroom_f[pix] = -1
            if want_sobj:
                sobj_f[pix] = -1
            if want_rgb:
                sky = kind == _K_SKY
                rgb_f[3 * pix] = 150 if sky else 0
                rgb_f[3 * pix + 1] = 185 if sky else 0
                rgb_f[3 * pix + 2] = 225 if sky else 0
            continue
        if want_depth:
            d = s * rec_f[i, 4] if ray_mode else s
            if d < near:
                d = near
            if d > far:
                d = far
            depth_f[pix] = d
        is_obj = kind >= _K_OBJ_SIDE
        if want_sroom:
            sroom_f[pix] = obj_type[oi] if is_obj else style_type[srow]
        if want_sobj:
            sobj_f[pix] = obj_id[oi] if is_obj else -1
        if not want_rgb:
            continue
        li = int(s * _LIGHT_RES)
        if li >= n_light:
            li = n_light - 1
        light = light_lut[li]
        wx = rec_f[i, 1]
        wy = rec_f[i, 2]
        if kind == _K_WALL:
            uu = wy if side == 0 else wx
            iu = min(max(int((uu - math.floor(uu)) * _TEX_U), 0), _TEX_U - 1)
            iz = min(max(int(rec_f[i, 3] * (_TEX_Z / wall_h)), 0), _TEX_Z - 1)
            cr = float(wall_tex[srow, iz, iu, 0])
            cg = float(wall_tex[srow, iz, iu, 1])
            cb = float(wall_tex[srow, iz, iu, 2])
            if side == 0:
                light *= 0.8
        elif kind == _K_FRAME:
            cr = frame_rgb[0]
            cg = frame_rgb[1]
            cb = frame_rgb[2]
            if side == 0:
                light *= 0.8
        elif kind == _K_FLOOR or kind == _K_GROUND:
            tx = min(max(int((wx - math.floor(wx)) * _TEX_F), 0), _TEX_F - 1)
            ty = min(max(int((wy - math.floor(wy)) * _TEX_F), 0), _TEX_F - 1)
            cr = float(floor_tex[srow, ty, tx, 0])
            cg = float(floor_tex[srow, ty, tx, 1])
            cb = float(floor_tex[srow, ty, tx, 2])
            light *= 0.9
        elif kind == _K_CEILING:
            cr = ceil_rgb[srow, 0]
            cg = ceil_rgb[srow, 1]
            cb = ceil_rgb[srow, 2]
            light *= 0.85
        else:
            cr = obj_rgb[oi, 0]
            cg = obj_rgb[oi, 1]
            cb = obj_rgb[oi, 2]
            if kind == _K_OBJ_TOP:
                light *= 1.1
            elif kind == _K_OBJ_BOTTOM:
                light *= 0.55
            elif side == 0:
                light *= 0.75
            else:
                light *= 0.92
        rgb_f[3 * pix] = np.uint8(min(255.0, cr * light + 0.5))
        rgb_f[3 * pix + 1] = np.uint8(min(255.0, cg * light + 0.5))
        rgb_f[3 * pix + 2] = np.uint8(min(255.0, cb * light + 0.5))


@njit(parallel=True, cache=True)
def _render_tilted(
    n_runs, frames, counts, tilt, px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
):  # fmt: skip
    """Tilted-view kernel for the frames ``frames``: every (frame, band of rows) in parallel;
    see :func:`_tilt_band`. ``tilt``: the scene's summed-area tables of solid and wall cells
    and its boxes' rectangles (:func:`_tilt_tables`). ``counts`` (tasks x 4, zeroed; fewer
    rows: not collected) gets each task's tally."""
    nf = frames.shape[0]
    h = yn.shape[0]
    w = xn.shape[0]
    gh, gw = code.shape
    xmax = max(abs(xn[0]), abs(xn[w - 1]))
    a_ok = xmax / math.tan(_TILT_MAX_ANGLE)
    n_bands = max(1, min(h, (h * w) // _TILT_BAND_PIXELS))
    phi_lo = np.zeros(nf)
    dphi = np.zeros(nf)
    nsamp = np.zeros(nf, np.int64)
    for i in range(nf):
        b = frames[i]
        sp = math.sin(pitch[b])
        cp = math.cos(pitch[b])
        gx = (px[b] - ox) / res
        gy = (py[b] - oy) / res
        a_lo = 1e300
        for r in range(h):
            a = cp - yn[r] * sp
            if a >= a_ok and a < a_lo:
                a_lo = a
        if not (gx >= 0.0 and gy >= 0.0 and gx < gw and gy < gh) or a_lo == 1e300:
            continue  # no shared rays: every pixel casts its own
        phi = math.atan(xmax / a_lo) * (1.0 + 1e-9) + 1e-9
        n_int = max(1, int(math.ceil(2.0 * phi / _TILT_STEP)))
        phi_lo[i] = -phi
        dphi[i] = 2.0 * phi / n_int
        nsamp[i] = n_int + 1
    n_tasks = nf * n_bands
    tally = counts if counts.shape[0] >= n_tasks else np.zeros((n_tasks, 4), np.int64)
    max_samples = max(2, int(nsamp.max())) if nf > 0 else 2
    # n_runs contiguous runs of tasks (one per thread), each allocating its scratch once:
    # allocating it per task (hundreds of kB) kept two threads from rendering faster than one.
    n_runs = max(1, min(n_tasks, n_runs))
    for run in prange(n_runs):
        ws = _tilt_workspace(max_samples, h, w)
        for t in range((run * n_tasks) // n_runs, ((run + 1) * n_tasks) // n_runs):
            i = t // n_bands
            j = t % n_bands
            _tilt_band(
                frames[i], (j * h) // n_bands, ((j + 1) * h) // n_bands, nsamp[i], phi_lo[i], dphi[i], tally[t], ws, tilt,
                px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
                ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
            )  # fmt: skip


# --------------------------------------------------------------------------------------------
# Tilted views by columns (RenderConfig(tilt="columns")): every pixel on a shared 2-D ray
# --------------------------------------------------------------------------------------------
def tilt_column_spans(
    xn: np.ndarray, yn: np.ndarray, pitch: float, zc: float, wall_h: float, far: float, light_lut: np.ndarray
) -> tuple[tuple[np.ndarray, ...], float]:
    """The columns of a view pitched by ``pitch`` (radians): which pixels share which 2-D ray.

    With pitch only, the ray of pixel ``(r, c)`` is ``fw (F + u R) + dz U`` (``F``, ``R``,
    ``U``: the heading's forward, right and up; ``fw = cos p - yn sin p``, ``dz = sin p + yn
    cos p``, ``u = xn / fw``): a *level* camera's ray through ``(u, dz / fw)``, scaled by
    ``fw``. Pixels of one ``u`` share the 2-D ray ``F + u R``. The ``u`` axis is cut into
    buckets no wider than one pixel of any row that has a pixel in them (``dx / fw_max`` around
    ``u = 0``, growing with ``|u|`` where only rows that look steeply up or down reach), and
    each pixel takes the 2-D ray through its bucket's centre: where it meets the image plane
    it lies at most half a pixel from the pixel's centre, along the row (the pixel's own
    vertical slope is kept). Rows turning more than ``_TILT_MAX_ANGLE`` from the heading keep
    their own rays (``own_rows``).

    Returns ``(spans, max_shift_px)``: ``spans`` is the tuple the kernel reads -- bucket
    centres ``u_k``, entry offsets ``k_ptr``, each bucket's reach ``s_lim`` (the farthest
    distance along the 2-D ray any of its pixels needs, in units of the 2-D ray ``F + u R``),
    the entries' row, column and slope ``dz / fw`` (bucket after bucket, rows in order), per
    row ``fw``, the floor / ceiling distance in the 2-D ray's units and in z-depth, and the
    light of its floor / ceiling pixels, ``own_rows``, and the first bucket of each block of
    about ``_TILT_BAND_PIXELS`` pixels (a large frame's tasks); ``max_shift_px`` is the largest
    shift of a pixel's ray on the image plane, in pixels (at most 0.5, to rounding).
    """
    h, w = yn.shape[0], xn.shape[0]
    sp, cp = math.sin(pitch), math.cos(pitch)
    xmax = float(max(abs(xn[0]), abs(xn[-1])))
    a_ok = xmax / math.tan(_TILT_MAX_ANGLE)
    fw = cp - yn * sp
    dz = sp + yn * cp
    ok = (fw >= a_ok) & (fw > 0.0)  # (a one-column image has a_ok = 0: a row looking straight up or down has no u)
    own_rows = np.flatnonzero(~ok).astype(np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(ok, dz / np.where(ok, fw, 1.0), 0.0)
        t_fc = np.where(dz < 0.0, -zc / dz, np.where(dz > 0.0, (wall_h - zc) / dz, 1e30))
    t_fc = np.minimum(t_fc, 1e30)
    s_fc = t_fc * np.where(ok, fw, 1.0)
    li = np.minimum((np.minimum(t_fc, far + 1.0) * _LIGHT_RES).astype(np.int64), light_lut.shape[0] - 1)
    # light_lut[li] * 0.9 (floor) or * 0.85 (ceiling): the arithmetic of _write_pixel
    row_light = np.where(dz < 0.0, light_lut[li] * 0.9, light_lut[li] * 0.85)
    rows = np.flatnonzero(ok)
    empty_i = np.zeros(0, np.int64)
    if rows.shape[0] == 0:
        spans = (np.zeros(0), np.zeros(1, np.int64), np.zeros(0), empty_i, empty_i, np.zeros(0),
                 fw.copy(), s_fc, t_fc, row_light, own_rows, np.zeros(2, np.int64))  # fmt: skip
        return spans, 0.0
    fw_ok = fw[rows]
    fw_max, fw_min = float(fw_ok.max()), float(fw_ok.min())
    dx = float(xn[-1] - xn[0]) / (w - 1) if w > 1 else 2.0 * xmax + 1.0
    # Bucket edges on u >= 0, mirrored: a pixel's width in u at row r is dx / fw(r), and only
    # rows with fw <= xmax / |u| have pixels at u, so beyond xmax / fw_max a bucket may grow
    # with |u| (by the factor 1 + dx / xmax) and still be no wider than any of its pixels.
    u_top = xmax / fw_min * (1.0 + 1e-9) + 1e-12
    u_mid = xmax / fw_max
    w_mid = dx / fw_max
    grow = 1.0 + dx / xmax if xmax > 0.0 else 2.0
    # The buckets around u = 0 are centred on the pixels of the row with the largest fw (its
    # pixels then keep their own rays): a bucket centred on u = 0 for an odd width, an edge there
    # for an even one.
    pos = [0.5 * w_mid] if w % 2 else [w_mid]
    while pos[-1] < u_top:
        e = pos[-1]
        pos.append(e + w_mid if e < u_mid else e * grow)
    middle = [] if w % 2 else [0.0]
    edges = np.concatenate([-np.asarray(pos[::-1]), middle, np.asarray(pos)])
    centres = 0.5 * (edges[:-1] + edges[1:])
    rr = np.repeat(rows, w)
    cc = np.tile(np.arange(w, dtype=np.int64), rows.shape[0])
    u = xn[cc] / fw[rr]
    k = np.searchsorted(edges, u, side="right") - 1
    shift = np.abs(centres[k] - u) * fw[rr] / dx if w > 1 else np.zeros(u.shape[0])
    order = np.lexsort((rr, k))
    k, rr, cc = k[order], rr[order], cc[order]
    used, first = np.unique(k, return_index=True)
    k_ptr = np.append(first, k.shape[0]).astype(np.int64)
    reach = np.minimum(far * fw[rr], s_fc[rr])
    s_lim = np.maximum.reduceat(reach, first)
    # Blocks of buckets of about _TILT_BAND_PIXELS pixels each: a large frame's tasks.
    n_k, n_e = used.shape[0], k.shape[0]
    n_blocks = max(1, min(n_k, n_e // _TILT_BAND_PIXELS))
    k_blk = np.searchsorted(k_ptr, (np.arange(n_blocks + 1) * n_e) // n_blocks).astype(np.int64)
    k_blk[-1] = n_k
    spans = (
        np.ascontiguousarray(centres[used]), k_ptr, np.ascontiguousarray(s_lim), rr, cc,
        np.ascontiguousarray(slope[rr]), fw.copy(), s_fc, t_fc, row_light, own_rows, k_blk,
    )  # fmt: skip
    return spans, float(shift.max())


@numba.extending.register_jitable(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # = lingonav.jit.helper
def _span_box_run(b, oi, s0, s_end, side, e0, e1, done, e_r, e_c, e_y, fw_r, s_fc, zc, dnorm_h2, obj_zmin, obj_zmax,
                  outs, wants, near, far, ray_mode, style):  # fmt: skip
    """Draw the pixels of a bucket (entries ``e0:e1``) whose rays first meet box ``oi`` while
    the bucket's 2-D ray runs through the box's cells, ``s`` in ``[s0, s_end]`` (the
    arithmetic of :func:`_draw_box_run`, with each row's z-depth ``s / fw``)."""
    out_rgb, out_depth, out_sroom, out_sobj = outs
    want_rgb, want_depth, want_sroom, want_sobj = wants
    obj_id = style[5]
    obj_rgb = style[6]
    obj_type = style[7]
    light_lut = style[8]
    zmin = obj_zmin[oi]
    zmax = obj_zmax[oi]
    s0c = s0 if s0 > 1e-9 else 1e-9
    s1c = s_end if s_end > 1e-9 else 1e-9
    y_lo = (zmin - zc) / s0c if zmin < zc else (zmin - zc) / s1c
    y_hi = (zmax - zc) / s0c if zmax > zc else (zmax - zc) / s1c
    lo = e0
    hi = e1
    while lo < hi:  # the first entry with slope <= y_hi (entries come in decreasing slope)
        mid = (lo + hi) // 2
        if e_y[mid] > y_hi:
            lo = mid + 1
        else:
            hi = mid
    for i in range(lo, e1):
        y = e_y[i]
        if y < y_lo:
            break
        r = e_r[i]
        if done[i - e0] or s_fc[r] <= s0:
            continue
        fw = fw_r[r]
        s1 = far * fw
        if s0 >= s1:
            continue  # the run starts beyond the pixel's far plane (the bucket reaches further)
        if s_end < s1:
            s1 = s_end
        kind, sh_ = _object_hit(zc, y, s0, s1, zmin, zmax)
        if kind != 0 and sh_ < s_fc[r]:
            done[i - e0] = 1
            c = e_c[i]
            t = sh_ / fw
            if want_depth:
                d = t * fw * math.sqrt(dnorm_h2 + y * y) if ray_mode else t
                if d < near:
                    d = near
                if d > far:
                    d = far
                out_depth[b, r, c] = d
            if want_sroom:
                out_sroom[b, r, c] = obj_type[oi]
            if want_sobj:
                out_sobj[b, r, c] = obj_id[oi]
            if want_rgb:
                li = int(t * _LIGHT_RES)
                if li >= light_lut.shape[0]:
                    li = light_lut.shape[0] - 1
                light = light_lut[li]
                if kind == _K_OBJ_TOP:
                    light *= 1.1
                elif kind == _K_OBJ_BOTTOM:
                    light *= 0.55
                elif side <= 0:
                    light *= 0.75
                else:
                    light *= 0.92
                out_rgb[b, r, c, 0] = np.uint8(min(255.0, obj_rgb[oi, 0] * light + 0.5))
                out_rgb[b, r, c, 1] = np.uint8(min(255.0, obj_rgb[oi, 1] * light + 0.5))
                out_rgb[b, r, c, 2] = np.uint8(min(255.0, obj_rgb[oi, 2] * light + 0.5))


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)  # called from kernels only
def _span_frame(
    b, k_lo, k_hi, first, spans, done,
    px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
):  # fmt: skip
    """Buckets ``k_lo:k_hi`` of tilted frame ``b`` by columns (:func:`tilt_column_spans`): per
    bucket one 2-D DDA shared by its pixels, each drawn with its own slope and z-depth, as
    :func:`_column` draws a level column. The ``first`` task of a frame also draws the rows of
    ``own_rows``, and a camera outside the grid (all of it), by :func:`_pixel_row`."""
    u_k, k_ptr, s_lim, e_r, e_c, e_y, fw_r, s_fc, t_fc, row_light, own_rows, _ = spans
    h = yn.shape[0]
    gh, gw = code.shape
    inv_res = 1.0 / res
    gx = (px[b] - ox) / res
    gy = (py[b] - oy) / res
    if not (gx >= 0.0 and gy >= 0.0 and gx < gw and gy < gh):
        if first:
            for r in range(h):
                _pixel_row(
                    b, r, px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
                    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
                )  # fmt: skip
        return
    if first:
        for r in own_rows:
            _pixel_row(
                b, r, px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
                ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
            )  # fmt: skip
    out_rgb, out_depth, out_sroom, out_sobj = outs
    want_rgb, want_depth, want_sroom, want_sobj = wants
    style_type, wall_tex, floor_tex, ceil_rgb, frame_rgb, _, _, _, light_lut = style
    n_light = light_lut.shape[0]
    tz_scale = _TEX_Z / wall_h
    sh = math.sin(heading[b])
    ch = math.cos(heading[b])
    for k in range(k_lo, k_hi):
        e0 = k_ptr[k]
        e1 = k_ptr[k + 1]
        u = u_k[k]
        dxw = sh + u * ch
        dyw = ch - u * sh
        dnorm_h2 = dxw * dxw + dyw * dyw
        ddx = dxw / res
        ddy = dyw / res
        cheb = max(abs(ddx), abs(ddy))
        for i in range(e1 - e0):
            done[i] = 0
        # The walk below is _column's, line for line, drawing boxes with _span_box_run. One
        # helper for both (recording box runs for the caller to draw) gave identical images but
        # cost 4-10 % in both kernels (A/A noise 2 %; 2026-12-18), so each keeps its own copy.
        s_in, s_out = _grid_entry(gx, gy, ddx, ddy, float(gw), float(gh))
        s_stop = s_lim[k]
        hit_wall = False
        wall_kind = _K_WALL
        wall_side = 0
        last_row = 0
        last_set = False
        if s_in <= s_out and s_in < s_stop:
            if s_out < s_stop:
                s_stop = s_out
            s = s_in
            ix, iy, stx, sty, nsx, nsy, dsx, dsy = _dda_start(gx, gy, ddx, ddy, s, gw, gh)
            side = -1
            run_oi = -1
            run_s0 = 0.0
            run_side = -1
            run_end = s
            while True:
                if ix < 0 or iy < 0 or ix >= gw or iy >= gh:
                    run_end = s
                    break
                cc = code[iy, ix]
                if cc == _WALL or cc == _FRAME:
                    hit_wall = True
                    s_stop = s
                    run_end = s
                    wall_kind = _K_WALL if cc == _WALL else _K_FRAME
                    wall_side = side if side >= 0 else 0
                    if not last_set:
                        last_row = room[iy, ix]
                    break
                last_row = room[iy, ix]
                last_set = True
                s_exit = nsx if nsx < nsy else nsy
                oi = obj[iy, ix]
                if oi != run_oi:
                    if run_oi >= 0:
                        _span_box_run(b, run_oi, run_s0, s, run_side, e0, e1, done, e_r, e_c, e_y, fw_r, s_fc, zc, dnorm_h2,
                                      obj_zmin, obj_zmax, outs, wants, near, far, ray_mode, style)  # fmt: skip
                    run_oi = oi
                    run_s0 = s
                    run_side = side
                if s_exit >= s_stop:
                    run_end = s_stop
                    break
                s, ix, iy, nsx, nsy, side = _dda_advance(
                    gx, gy, ddx, ddy, cheb, s, s_stop, clear[iy, ix], ix, iy, stx, sty, nsx, nsy, dsx, dsy, gw, gh
                )  # fmt: skip
                if side == -3:
                    break
            if run_oi >= 0:
                _span_box_run(b, run_oi, run_s0, run_end, run_side, e0, e1, done, e_r, e_c, e_y, fw_r, s_fc, zc, dnorm_h2,
                              obj_zmin, obj_zmax, outs, wants, near, far, ray_mode, style)  # fmt: skip
        # Pixels no box claimed: floor / ceiling before the stop, else the wall, else nothing
        # (the arithmetic of _column; distances over fw are the pixel's z-depth).
        whx = px[b] + s_stop * dxw
        why = py[b] + s_stop * dyw
        wu = why if wall_side == 0 else whx
        w_iu = min(max(int((wu - math.floor(wu)) * _TEX_U), 0), _TEX_U - 1)
        w_sem = style_type[last_row]
        for i in range(e0, e1):
            if done[i - e0]:
                continue
            r = e_r[i]
            c = e_c[i]
            y = e_y[i]
            fw = fw_r[r]
            sf = s_fc[r]
            nothing = False
            sky = False
            if sf <= s_stop and t_fc[r] < far:
                fx = px[b] + sf * dxw
                fy = py[b] + sf * dyw
                fix = int(math.floor((fx - ox) * inv_res))
                fiy = int(math.floor((fy - oy) * inv_res))
                if fix < 0 or fiy < 0 or fix >= gw or fiy >= gh:
                    nothing = True
                else:
                    fc = code[fiy, fix]
                    srow = room[fiy, fix] if (fc != _WALL and fc != _FRAME) else last_row
                    if fc == _OUTDOOR and y >= 0.0:
                        nothing = True  # the sky
                        sky = True
                    else:
                        if want_depth:
                            d = t_fc[r] * fw * math.sqrt(dnorm_h2 + y * y) if ray_mode else t_fc[r]
                            if d < near:
                                d = near
                            if d > far:
                                d = far
                            out_depth[b, r, c] = d
                        if want_sroom:
                            out_sroom[b, r, c] = style_type[srow]
                        if want_sobj:
                            out_sobj[b, r, c] = -1
                        if want_rgb:
                            light = row_light[r]
                            if y < 0.0:
                                tx = min(max(int((fx - math.floor(fx)) * _TEX_F), 0), _TEX_F - 1)
                                ty = min(max(int((fy - math.floor(fy)) * _TEX_F), 0), _TEX_F - 1)
                                out_rgb[b, r, c, 0] = np.uint8(min(255.0, float(floor_tex[srow, ty, tx, 0]) * light + 0.5))
                                out_rgb[b, r, c, 1] = np.uint8(min(255.0, float(floor_tex[srow, ty, tx, 1]) * light + 0.5))
                                out_rgb[b, r, c, 2] = np.uint8(min(255.0, float(floor_tex[srow, ty, tx, 2]) * light + 0.5))
                            else:
                                out_rgb[b, r, c, 0] = np.uint8(min(255.0, ceil_rgb[srow, 0] * light + 0.5))
                                out_rgb[b, r, c, 1] = np.uint8(min(255.0, ceil_rgb[srow, 1] * light + 0.5))
                                out_rgb[b, r, c, 2] = np.uint8(min(255.0, ceil_rgb[srow, 2] * light + 0.5))
            elif hit_wall and s_stop < far * fw:
                t = s_stop / fw
                if want_depth:
                    d = s_stop * math.sqrt(dnorm_h2 + y * y) if ray_mode else t
                    if d < near:
                        d = near
                    if d > far:
                        d = far
                    out_depth[b, r, c] = d
                if want_sroom:
                    out_sroom[b, r, c] = w_sem
                if want_sobj:
                    out_sobj[b, r, c] = -1
                if want_rgb:
                    li = int(t * _LIGHT_RES)
                    if li >= n_light:
                        li = n_light - 1
                    light = light_lut[li]
                    if wall_side == 0:
                        light *= 0.8
                    if wall_kind == _K_WALL:
                        iz = min(max(int((zc + y * s_stop) * tz_scale), 0), _TEX_Z - 1)
                        out_rgb[b, r, c, 0] = np.uint8(min(255.0, float(wall_tex[last_row, iz, w_iu, 0]) * light + 0.5))
                        out_rgb[b, r, c, 1] = np.uint8(min(255.0, float(wall_tex[last_row, iz, w_iu, 1]) * light + 0.5))
                        out_rgb[b, r, c, 2] = np.uint8(min(255.0, float(wall_tex[last_row, iz, w_iu, 2]) * light + 0.5))
                    else:
                        out_rgb[b, r, c, 0] = np.uint8(min(255.0, frame_rgb[0] * light + 0.5))
                        out_rgb[b, r, c, 1] = np.uint8(min(255.0, frame_rgb[1] * light + 0.5))
                        out_rgb[b, r, c, 2] = np.uint8(min(255.0, frame_rgb[2] * light + 0.5))
            else:
                nothing = True
            if nothing:
                if want_depth:
                    out_depth[b, r, c] = far
                if want_sroom:
                    out_sroom[b, r, c] = -1
                if want_sobj:
                    out_sobj[b, r, c] = -1
                if want_rgb:
                    out_rgb[b, r, c, 0] = 150 if sky else 0
                    out_rgb[b, r, c, 1] = 185 if sky else 0
                    out_rgb[b, r, c, 2] = 225 if sky else 0


@njit(cache=True)
def _render_snapped(
    xs, px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
):  # fmt: skip
    """The per-pixel path with pixel ``(r, c)``'s ray through image-plane ``(xs[r, c], yn[r])``
    instead of its centre (cameras outside the grid: its centre, as :func:`_span_frame` draws
    them): the reference of ``tilt="columns"`` (:meth:`Renderer._launch_snapped`)."""
    gh, gw = code.shape
    for b in range(px.shape[0]):
        gx = (px[b] - ox) / res
        gy = (py[b] - oy) / res
        inside = gx >= 0.0 and gy >= 0.0 and gx < gw and gy < gh
        for r in range(yn.shape[0]):
            _pixel_row(
                b, r, px, py, heading, pitch, xs[r] if inside else xn, yn, zc, wall_h, near, far, ray_mode,
                ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
            )  # fmt: skip


@njit(parallel=True, cache=True)
def _render_spans(
    n_runs, frames, spans, px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
    ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
):  # fmt: skip
    """Tilted frames ``frames`` of one pitch by columns (:func:`_span_frame`), as (frame, block of
    buckets) tasks (a block per ``_TILT_BAND_PIXELS`` pixels, so a large frame is shared too) in
    ``n_runs`` contiguous runs (one per thread), each allocating its scratch once."""
    nf = frames.shape[0]
    k_ptr = spans[1]
    k_blk = spans[11]  # blocks of about equal pixels (tilt_column_spans)
    n_blocks = k_blk.shape[0] - 1
    most = 1
    for k in range(k_ptr.shape[0] - 1):
        most = max(most, k_ptr[k + 1] - k_ptr[k])
    n_tasks = nf * n_blocks
    n_runs = max(1, min(n_tasks, n_runs))
    for run in prange(n_runs):
        done = np.empty(most, np.uint8)  # a bucket's pixels already drawn (by a box)
        for t in range((run * n_tasks) // n_runs, ((run + 1) * n_tasks) // n_runs):
            j = t % n_blocks
            _span_frame(
                frames[t // n_blocks], k_blk[j], k_blk[j + 1], j == 0, spans, done,
                px, py, heading, pitch, xn, yn, zc, wall_h, near, far, ray_mode,
                ox, oy, res, code, room, obj, clear, obj_zmin, obj_zmax, style, outs, wants,
            )  # fmt: skip


def _serial_twin(kernel):  # type: ignore[no-untyped-def]
    """The same code as ``kernel`` compiled without parallel=True (``prange`` a plain loop), for
    renders on one thread (see Renderer._kernel). It is a function of its own name: numba's cache
    key (module, qualified name, line, signature) does not hold the parallel flag, so a twin of the
    same function would load whichever binary was cached first, serial or parallel."""
    f = kernel.py_func
    twin = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_serial", f.__defaults__, f.__closure__)
    twin.__qualname__ = f.__qualname__ + "_serial"
    twin.__module__ = f.__module__
    twin.__doc__ = f.__doc__
    return njit(cache=True)(twin)


#: Serial twins of the parallel kernels (:func:`_serial_twin`).
_render_columns_serial = _serial_twin(_render_columns)
_render_pixels_serial = _serial_twin(_render_pixels)
_render_tilted_serial = _serial_twin(_render_tilted)
_render_spans_serial = _serial_twin(_render_spans)

#: CPU seconds of the exact tilted kernels' first compilation (``benchmarks/cold_start_bench.py``
#: with ``tilt="exact"``, before "columns" became the default: a first LOOK_UP step 34.8 s on the
#: idle 2-core machine, 29 s of it compiling them).
TILTED_COMPILE_ESTIMATE_S = 30.0
announce_compile(__name__, ("_render_tilted", "_render_tilted_serial"),
                 "the exact tilted-camera kernels (RenderConfig(tilt='exact'))", TILTED_COMPILE_ESTIMATE_S)
#: CPU seconds of the tilted-by-columns kernel's first compilation (a first tilted render on
#: the idle 2-core machine: 7.3 s, one of the twins; ``cold_start_bench_look_up.json``: a first
#: LOOK_UP step 13.0 s, the level kernels' compilation included).
SPANS_COMPILE_ESTIMATE_S = 8.0
announce_compile(__name__, ("_render_spans", "_render_spans_serial"),
                 "the tilted-camera kernels for LOOK_UP/LOOK_DOWN", SPANS_COMPILE_ESTIMATE_S)


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------
def panorama_view_angles(n_views: int, elevation: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Heading offsets and pitches (radians) of the views of an ``n_views`` panorama.

    * ``n_views == 3``: left, front, right at 90 degrees (offsets -90, 0, +90 degrees).
    * ``n_views == 36``: the Matterport3D simulator's discretised views, 12 headings x 3
      elevations (-30, 0, +30 degrees); view index ``12 * elevation_index + heading_index``,
      heading offset ``heading_index * 30`` degrees (clockwise), pitch ``elevation + e``.
    * any other ``n``: view ``k`` has heading offset ``k * 360 / n`` degrees clockwise
      (8 at 45 degrees as in street panoramas, 12 at 30 degrees...), pitch ``elevation``.
    """
    n = int(n_views)
    if n < 1:
        raise OptionError("n_views", f"must be >= 1, got {n_views}")
    if n == 3:
        offs = np.radians([-90.0, 0.0, 90.0])
        pitches = np.full(3, float(elevation))
    elif n == 36:
        offs = np.tile(np.radians(np.arange(12) * 30.0), 3)
        pitches = float(elevation) + np.repeat(np.radians([-30.0, 0.0, 30.0]), 12)
    else:
        offs = np.radians(np.arange(n) * 360.0 / n)
        pitches = np.full(n, float(elevation))
    return offs, pitches


@dataclass
class _ThreadRun:
    """The thread policy's state for one kernel: which count it runs and for how long."""

    multi: bool = True  # several threads (True) or one in the current run
    left: int = _PROBE_CALLS[True]  # renders before the next decision
    probing: bool = True  # the run measures the count not preferred
    preferred: bool = True  # the faster count at the last decision
    interval: int = _THREAD_PROBE  # renders on the preferred count between probes
    skip: int = _PROBE_SKIP[True]  # timings still to drop at the start of this run
    explored: bool = False  # both counts have been timed once


class _ThreadPolicy:
    """How many numba threads a render uses (see ``RenderConfig.threads``).

    A job of under ``_PIXELS_PER_THREAD`` pixels per extra thread runs on one: waking the
    pool costs more than it saves. A larger job runs on ``min(cap, pixels //
    _PIXELS_PER_THREAD)`` threads or on one, whichever is measured faster. Per kernel the
    policy runs one count at a time, keeps the last ``_THREAD_WINDOW`` timings (seconds per
    pixel) of each and compares their medians, which one slow render does not move. It starts
    with a run on several threads and one on a single thread (``_PROBE_CALLS`` renders each),
    then runs the faster for ``_THREAD_PROBE`` renders and probes the other, the interval
    doubling up to ``_THREAD_PROBE_MAX`` while the probes agree. The first ``_PROBE_SKIP``
    timings of every run are not kept: they pay for tables built on first use and for waking
    the pool (on the project's 2-core machine the first renders on two threads after a run on
    one were up to 2x slower than the next ones). An exponential average that kept them (the
    policy before 2026-12-18) stayed on one thread for hundreds of renders after a slow first
    one. numba's pool splits a loop into one fixed block per thread, so on a loaded machine a
    thread that waits for a core makes the whole render wait: there several threads can be
    slower than one, and the measurement notices.
    """

    def __init__(self) -> None:
        #: always use the cap (benchmarks: the thread count without the policy)
        self.force = False
        self._times: dict[tuple[str, bool], collections.deque[float]] = {}
        self._runs: dict[str, _ThreadRun] = {}
        try:
            self._cores = max(1, len(os.sched_getaffinity(0)))
        except (AttributeError, OSError):  # not on Linux
            self._cores = max(1, os.cpu_count() or 1)

    def choose(self, kind: str, pixels: int, limit: int | None, available: int) -> int:
        cap = min(available, self._cores)
        if limit is not None:
            cap = min(cap, int(limit))
        if self.force:
            return max(1, cap)
        many = min(cap, pixels // _PIXELS_PER_THREAD)
        if many <= 1:
            return 1
        run = self._runs.setdefault(kind, _ThreadRun())
        if run.left <= 0:
            self._decide(kind, run)
        run.left -= 1
        return many if run.multi else 1

    def _median(self, kind: str, multi: bool) -> float | None:
        t = self._times.get((kind, multi))
        return float(np.median(t)) if t else None

    def _decide(self, kind: str, run: _ThreadRun) -> None:
        one, multi = self._median(kind, False), self._median(kind, True)
        if one is None or multi is None:  # the start: measure the count not yet timed
            nxt, probing = multi is None, True
        elif run.probing:  # a probe (or the start) ended: run the faster count
            faster = multi <= one
            agreed = run.explored and faster == run.preferred
            run.interval = min(2 * run.interval, _THREAD_PROBE_MAX) if agreed else _THREAD_PROBE
            run.explored, run.preferred, nxt, probing = True, faster, faster, False
        else:  # a run on the preferred count ended: probe the other
            nxt, probing = not run.multi, True
        if nxt != run.multi:
            run.skip = _PROBE_SKIP[nxt]
        run.multi, run.probing = nxt, probing
        run.left = _PROBE_CALLS[nxt] if probing else run.interval

    def record(self, kind: str, pixels: int, used: int, seconds: float) -> None:
        run = self._runs.get(kind)
        if run is None or pixels // _PIXELS_PER_THREAD < 2 or self.force:
            return  # small jobs always run on one thread: nothing to learn
        if run.skip > 0:  # the start of a run
            run.skip -= 1
            return
        times = self._times.setdefault((kind, used > 1), collections.deque(maxlen=_THREAD_WINDOW))
        times.append(seconds / max(pixels, 1))


class Renderer:
    """Batched raycasting renderer of one Scene (see the module docstring for the model).

    Example::

        r = Renderer(scene, RenderConfig(width=128, height=128))
        out = r.render(np.array([[2.0, 3.0]]), np.array([0.0]))
        out["rgb"].shape  # (1, 128, 128, 3)
    """

    def __init__(self, scene: Scene, config: RenderConfig | None = None) -> None:
        self.scene = scene
        self.config = config if config is not None else RenderConfig()
        self.tables = scene_tables(scene, self.config.seed, self.config.door_frames)
        cfg = self.config
        w, h = int(cfg.width), int(cfg.height)
        th = math.tan(math.radians(cfg.hfov_deg) / 2.0)
        tv = th * h / w
        self._tv = float(tv)  # tan(vfov / 2)
        #: normalised image-plane coordinates of pixel centres (right, up)
        self._xn = ((2.0 * (np.arange(w) + 0.5) / w) - 1.0) * th
        self._yn = (1.0 - 2.0 * (np.arange(h) + 0.5) / h) * tv
        zc = float(cfg.camera_height)
        wall_h = float(scene.wall_height)
        with np.errstate(divide="ignore"):
            s_fc = np.where(self._yn < 0, -zc / self._yn, np.where(self._yn > 0, (wall_h - zc) / self._yn, np.inf))
        self._s_fc = np.ascontiguousarray(np.minimum(s_fc, 1e30))
        # Distance shading: brightness 1 at the camera falling to 0.35 far away.
        depth_bins = (np.arange(int(math.ceil(cfg.far * _LIGHT_RES)) + 2) + 0.5) / _LIGHT_RES
        self._light_lut = 0.35 + 0.65 * np.exp(-0.12 * depth_bins)
        # Light of each row's floor (0.9) or ceiling (0.85) pixels in level views: the arithmetic
        # of _write_pixel, once per row instead of once per pixel.
        li = np.minimum((np.minimum(self._s_fc, cfg.far + 1.0) * _LIGHT_RES).astype(np.int64), self._light_lut.shape[0] - 1)
        self._row_light = np.where(self._yn < 0.0, self._light_lut[li] * 0.9, self._light_lut[li] * 0.85)
        #: per-task tally of tilted renders (pixels from sample rays, own rays, rays cast); set a
        #: zeroed (n, 3) int64 array to collect it, (0, 3) collects nothing
        self._tilt_tally = np.zeros((0, 4), np.int64)
        self._threads = _ThreadPolicy()
        t = self.tables
        self._scene_args = (
            float(scene.origin[0]), float(scene.origin[1]), float(scene.resolution),
            t.code, t.room, t.obj, t.clear, t.obj_zmin, t.obj_zmax,
            (t.style_type, t.wall_tex, t.floor_tex, t.ceil, t.frame_rgb, t.obj_id, t.obj_rgb, t.obj_type, self._light_lut),
        )  # fmt: skip
        self._cam = (float(cfg.camera_height), wall_h, float(cfg.near), float(cfg.far), cfg.depth_mode == "ray")
        # stand-ins for outputs not requested (the kernels take all four)
        self._dummies = (np.zeros((1, 1, 1, 3), np.uint8), np.zeros((1, 1, 1), np.float32), np.zeros((1, 1, 1), np.int16), np.zeros((1, 1, 1), np.int32))
        #: numba threads the last render used
        self.last_threads = 1
        self._span_cache: dict[float, tuple[np.ndarray, ...]] = {}

    # -- buffers --------------------------------------------------------------------------
    def allocate(self, batch: int, outputs: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        """Output buffers for ``batch`` frames, reusable through ``render(..., out=)``."""
        h, w = int(self.config.height), int(self.config.width)
        outs = self.config.outputs if outputs is None else outputs
        spec = {
            "rgb": ((batch, h, w, 3), np.uint8),
            "depth": ((batch, h, w), np.float32),
            "semantic_room": ((batch, h, w), np.int16),
            "semantic_object": ((batch, h, w), np.int32),
        }
        return {name: np.empty(spec[name][0], spec[name][1]) for name in outs}

    def render(
        self,
        positions: np.ndarray,
        headings: np.ndarray,
        pitches: np.ndarray | None = None,
        *,
        outputs: tuple[str, ...] | None = None,
        out: dict[str, np.ndarray] | None = None,
    ) -> dict[str, np.ndarray]:
        """Render B views.

        Args:
            positions: ``(B, 2)`` world ``(x, y)`` metres of the cameras.
            headings: ``(B,)`` radians, 0 = +y, clockwise.
            pitches: ``(B,)`` radians, positive looks up; ``None`` = level.
            outputs: subset of :data:`OUTPUTS` (default: ``config.outputs``).
            out: preallocated buffers (from :meth:`allocate`) to fill instead of allocating.

        Returns:
            dict with ``"rgb"`` uint8 (B, H, W, 3), ``"depth"`` float32 (B, H, W) metres,
            ``"semantic_room"`` int16 (B, H, W) room-type index (-1 nothing), and
            ``"semantic_object"`` int32 (B, H, W) object id (-1 none), as requested.
        """
        pos = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 2))
        nb = pos.shape[0]
        hd = np.ascontiguousarray(np.asarray(headings, dtype=np.float64).reshape(-1))
        if hd.shape[0] != nb:
            raise OptionError("headings", f"need one heading per position ({nb}), got {hd.shape[0]}")
        if pitches is None:
            pt = None
        else:
            pt = np.ascontiguousarray(np.asarray(pitches, dtype=np.float64).reshape(-1))
            if pt.shape[0] != nb:
                raise OptionError("pitches", f"need one pitch per position ({nb}), got {pt.shape[0]}")
            if not np.all(np.isfinite(pt)):
                raise OptionError("pitches", f"must be finite, got {pt[~np.isfinite(pt)][:3].tolist()}")
            if not np.any(pt != 0.0):
                pt = None
        outs = self.config.outputs if outputs is None else tuple(outputs)
        unknown = [o for o in outs if o not in OUTPUTS]
        if unknown:
            raise OptionError("outputs", f"unknown {unknown}; choose from {', '.join(OUTPUTS)}")
        h, w = int(self.config.height), int(self.config.width)
        if out is None:
            result = self.allocate(nb, outs)
        else:
            result = {}
            shapes = {"rgb": (nb, h, w, 3), "depth": (nb, h, w), "semantic_room": (nb, h, w), "semantic_object": (nb, h, w)}
            dtypes = {"rgb": np.uint8, "depth": np.float32, "semantic_room": np.int16, "semantic_object": np.int32}
            for name in outs:
                buf = out.get(name)
                if buf is None or buf.shape != shapes[name] or buf.dtype != dtypes[name] or not buf.flags.c_contiguous:
                    raise OptionError("out", f"buffer {name!r} must be a C-contiguous {np.dtype(dtypes[name]).name} array of shape {shapes[name]}")
                result[name] = buf
        if nb == 0:
            return result
        self._launch(pos, hd, pt, result)
        return result

    def _out_args(self, result: dict[str, np.ndarray]) -> tuple[tuple[np.ndarray, ...], tuple[bool, ...]]:
        """The kernels' output arrays (a 1-pixel dummy for each output not asked for) and flags."""
        d = self._dummies
        return (
            (result.get("rgb", d[0]), result.get("depth", d[1]), result.get("semantic_room", d[2]), result.get("semantic_object", d[3])),
            ("rgb" in result, "depth" in result, "semantic_room" in result, "semantic_object" in result),
        )

    def _launch(self, pos: np.ndarray, hd: np.ndarray, pt: np.ndarray | None, result: dict[str, np.ndarray], force_pixels: bool = False) -> None:
        cfg = self.config
        out_args = self._out_args(result)
        kind = "pixels" if force_pixels else ("level" if pt is None else "tilted")
        pixels = pos.shape[0] * int(cfg.width) * int(cfg.height)
        threads = numba.get_num_threads()
        use = self._threads.choose(kind, pixels, cfg.threads, threads)
        self.last_threads = use
        switch = use > 1 and use != threads  # one thread runs the serial twins: no switch
        # Parallel kernels from two Python threads at once abort numba's workqueue layer: serialise them there.
        with parallel_guard() if use > 1 else contextlib.nullcontext():
            if switch:
                numba.set_num_threads(use)
            t0 = time.perf_counter()
            try:
                self._kernel(pos, hd, pt, self._cam, self._scene_args, out_args, force_pixels, use)
            finally:
                if switch:
                    numba.set_num_threads(threads)
        self._threads.record(kind, pixels, use, time.perf_counter() - t0)

    def _kernel(self, pos, hd, pt, cam, scene_args, out_args, force_pixels, threads=2) -> None:  # type: ignore[no-untyped-def]
        # One thread: the serial twins (numba's pool would still hand the loop to a worker
        # thread and wait for it, which costs more than a small render).
        serial = threads <= 1
        px, py = pos[:, 0].copy(), pos[:, 1].copy()
        if force_pixels:
            pitch = np.zeros_like(hd) if pt is None else pt
            (_render_pixels_serial if serial else _render_pixels)(px, py, hd, pitch, self._xn, self._yn, *cam, *scene_args, *out_args)
            return
        if pt is None:
            level, tilted = np.arange(hd.shape[0]), None
        else:
            level, tilted = np.flatnonzero(pt == 0.0), np.flatnonzero(pt != 0.0)
        if level.shape[0]:
            columns = _render_columns_serial if serial else _render_columns
            columns(threads, level, px, py, hd, self._xn, self._yn, self._tv, self._s_fc, self._row_light, *cam, *scene_args, *out_args)
        if tilted is not None and tilted.shape[0] and self.config.tilt == "columns":
            kernel = _render_spans_serial if serial else _render_spans
            pitch_of = pt[tilted]
            for p in np.unique(pitch_of):
                frames = tilted[pitch_of == p] if pitch_of.shape[0] > 1 else tilted
                kernel(threads, frames, self._spans(float(p)), px, py, hd, pt, self._xn, self._yn, *cam, *scene_args, *out_args)
        elif tilted is not None and tilted.shape[0]:
            kernel = _render_tilted_serial if serial else _render_tilted
            tilt = tilt_tables(self.scene, self.tables)
            kernel(threads, tilted, self._tilt_tally, tilt, px, py, hd, pt, self._xn, self._yn, *cam, *scene_args, *out_args)

    def snapped_x(self, pitch: float) -> np.ndarray:
        """``(H, W)`` image-plane x (normalised, as ``xn``) where each pixel's ray meets the image
        plane in a view pitched by ``pitch`` drawn with ``tilt="columns"``: its bucket's 2-D ray
        at the pixel's own height (:func:`tilt_column_spans`); rows with their own rays keep
        their centres."""
        u_k, k_ptr, _, e_r, e_c, _, fw_r = self._spans(float(pitch))[:7]
        xs = np.tile(self._xn, (self._yn.shape[0], 1))
        xs[e_r, e_c] = np.repeat(u_k, np.diff(k_ptr)) * fw_r[e_r]
        return xs

    def _launch_snapped(self, pos: np.ndarray, hd: np.ndarray, pitch: float, result: dict[str, np.ndarray]) -> None:
        """Render views pitched by ``pitch`` with one ray per pixel through :meth:`snapped_x`: the
        image ``tilt="columns"`` must give (tests and ``benchmarks/render_bench.py``)."""
        out_args = self._out_args(result)
        pos = np.asarray(pos, np.float64).reshape(-1, 2)
        _render_snapped(self.snapped_x(pitch), pos[:, 0].copy(), pos[:, 1].copy(), np.asarray(hd, np.float64).reshape(-1),
                        np.full(pos.shape[0], float(pitch)), self._xn, self._yn, *self._cam, *self._scene_args, *out_args)  # fmt: skip

    def _spans(self, pitch: float) -> tuple[np.ndarray, ...]:
        """The columns of this camera pitched by ``pitch`` (:func:`tilt_column_spans`), cached."""
        spans = self._span_cache.get(pitch)
        if spans is None:
            cfg = self.config
            spans = tilt_column_spans(self._xn, self._yn, pitch, float(cfg.camera_height), float(self.scene.wall_height), float(cfg.far), self._light_lut)[0]
            if len(self._span_cache) >= _SPAN_CACHE:
                self._span_cache.pop(next(iter(self._span_cache)))  # the oldest
            self._span_cache[pitch] = spans
        return spans

    def render_panorama(
        self,
        positions: np.ndarray,
        headings: np.ndarray,
        n_views: int,
        elevation: float = 0.0,
        *,
        outputs: tuple[str, ...] | None = None,
    ) -> dict[str, np.ndarray]:
        """Render ``n_views`` views around each of B cameras: arrays of shape (B, n_views, ...).

        View ordering is given by :func:`panorama_view_angles`: view ``k`` looks at
        ``heading + k * 360 / n_views`` (clockwise), except ``n_views = 3`` (left, front,
        right) and ``n_views = 36`` (Matterport3D: index ``12 * elevation_index +
        heading_index``, elevations -30/0/+30 degrees). Headings are relative to
        ``headings``; pass zeros for Matterport's absolute view indexing.
        """
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        hd = np.asarray(headings, dtype=np.float64).reshape(-1)
        nb = pos.shape[0]
        offs, pitch = panorama_view_angles(n_views, elevation)
        n = offs.shape[0]
        all_pos = np.repeat(pos, n, axis=0)
        all_hd = (hd[:, None] + offs[None, :]).reshape(-1)
        all_pt = np.tile(pitch, nb)
        flat = self.render(all_pos, all_hd, all_pt if np.any(all_pt != 0) else None, outputs=outputs)
        return {k: v.reshape(nb, n, *v.shape[1:]) for k, v in flat.items()}

    def visible_objects(
        self, semantic_object: np.ndarray, depth: np.ndarray, *, distance: Literal["median", "min"] = "median", min_pixels: int = 1
    ) -> list[dict[int, tuple[float, float]]]:
        """Objects seen in each image: see :func:`visible_objects`."""
        return visible_objects(semantic_object, depth, distance=distance, min_pixels=min_pixels)


def visible_objects(
    semantic_object: np.ndarray,
    depth: np.ndarray,
    *,
    distance: Literal["median", "min"] = "median",
    min_pixels: int = 1,
) -> list[dict[int, tuple[float, float]]]:
    """Per image, ``{object_id: (pixel_fraction, distance)}`` of the objects it shows.

    ``pixel_fraction`` is the object's pixel count over the image's pixel count; ``distance``
    is the median (or minimum) depth of its pixels, in the depth image's units. Inputs are
    ``(..., H, W)``; leading axes are flattened in C order (a panorama batch (B, n, H, W)
    gives ``B * n`` dicts, view-major within each camera). Objects with fewer than
    ``min_pixels`` pixels are left out. Vectorised: one sort of (image, id, depth) keys.
    """
    sem = np.asarray(semantic_object)
    dep = np.asarray(depth)
    if sem.shape != dep.shape or sem.ndim < 2:
        raise OptionError("semantic_object/depth", f"need equal shapes (..., H, W), got {sem.shape} and {dep.shape}")
    if distance not in ("median", "min"):
        raise OptionError("distance", f"must be 'median' or 'min', got {distance!r}")
    hw = sem.shape[-1] * sem.shape[-2]
    n_img = int(np.prod(sem.shape[:-2], dtype=np.int64))
    ids = sem.reshape(n_img, hw).astype(np.int64)
    dv = dep.reshape(n_img, hw).astype(np.float64)
    img = np.broadcast_to(np.arange(n_img, dtype=np.int64)[:, None], ids.shape)
    mask = ids >= 0
    result: list[dict[int, tuple[float, float]]] = [{} for _ in range(n_img)]
    if not mask.any():
        return result
    ids_m, img_m, d_m = ids[mask], img[mask], dv[mask]
    order = np.lexsort((d_m, ids_m, img_m))
    ids_s, img_s, d_s = ids_m[order], img_m[order], d_m[order]
    new_group = np.ones(ids_s.shape[0], dtype=bool)
    new_group[1:] = (ids_s[1:] != ids_s[:-1]) | (img_s[1:] != img_s[:-1])
    starts = np.flatnonzero(new_group)
    counts = np.diff(np.append(starts, ids_s.shape[0]))
    if distance == "min":
        dist = d_s[starts]
    else:
        lo = starts + (counts - 1) // 2
        hi = starts + counts // 2
        dist = 0.5 * (d_s[lo] + d_s[hi])
    keep = counts >= int(min_pixels)
    for i, oid, cnt, dd in zip(img_s[starts][keep], ids_s[starts][keep], counts[keep], dist[keep]):
        result[int(i)][int(oid)] = (float(cnt) / hw, float(dd))
    return result
