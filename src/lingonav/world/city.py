"""Procedural cities: regions of about 1 km x 1 km of named streets, blocks and buildings.

A city is a :class:`CityStyle` (block size, jitter, street naming, building mix) and a seed;
:func:`generate_city` draws ``n_regions`` regions from it. Each region is a
:class:`CityRegion`: a :class:`~lingonav.world.scene.Scene` with ``kind="city"`` whose
:class:`~lingonav.world.navgraph.NavGraph` nodes are street points about ``node_spacing``
(20 m) apart plus every intersection, the street name of every edge, and the buildings.

Street layout (not a perfect lattice):

* a grid of avenues (running north-south) and streets (east-west) whose intersections are
  jittered independently by up to ``style.jitter`` metres, so streets bend a little;
* a few diagonal avenues running through the block corners (splitting the blocks they cross);
* a fraction of street segments removed (T-junctions, and dead ends at the region's edge),
  never disconnecting the graph;
* short dead-end courts branching off mid-block;
* optionally one-way streets (edges in one direction only), kept only while the graph stays
  strongly connected.

Buildings are axis-aligned boxes inside each block's inscribed rectangle, in lots along the
block's edges, with a kind (``shop``, ``house``, ``park`` (trees), ``landmark``) that fixes
their height range and colour family; shops have a name and a sign (their name in capitals,
what the "OCR" features of :mod:`lingonav.tasks.street` read). In the Scene, buildings are
:class:`~lingonav.world.scene.SceneObject` boxes standing on ``OBJECT`` cells, so the
batched raycaster :class:`lingonav.sim.render.Renderer` draws their facades; every other cell
is ``FREE`` ground open to the sky. The grid is coarse (``resolution`` 2 m by default: a
1 km region is 500 x 500 cells).

Everything is deterministic in ``(seed, style)``; :meth:`CityRegion.to_dict` /
:meth:`CityRegion.from_dict` give a JSON form from which the same Scene is rebuilt.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from lingonav.errors import OptionError
from lingonav.world.navgraph import NavGraph
from lingonav.world.scene import FREE, OBJECT, Scene, SceneObject

__all__ = [
    "BUILDING_KINDS",
    "CITY_STYLES",
    "Building",
    "City",
    "CityRegion",
    "CityStyle",
    "generate_city",
    "generate_region",
    "SPLITS",
]

#: Kinds of building, each with its own height range and colour family.
BUILDING_KINDS: tuple[str, ...] = ("shop", "house", "park", "landmark")

#: Shop categories (the word a goal description and a sign share).
SHOP_CATEGORIES: tuple[str, ...] = (
    "bakery", "cafe", "pharmacy", "bank", "bookstore", "florist", "hardware store", "grocery",
    "pizzeria", "barber shop", "laundromat", "post office", "gym", "restaurant", "bar", "hotel",
    "deli", "toy store", "pet shop", "jeweler",
)  # fmt: skip
_OWNER_NAMES: tuple[str, ...] = (
    "Rosa's", "Sam's", "Golden", "Blue Door", "Corner", "Lucky", "Green Leaf", "Union", "Royal",
    "Sunny", "Miller's", "Chen's", "Patel's", "Nora's", "Old Town", "Star", "Park View", "Maple",
    "Harbor", "Kim's", "Bella", "Uptown", "Main Line", "Silver",
)  # fmt: skip
_LANDMARK_NAMES: tuple[str, ...] = (
    "city hall", "clock tower", "central library", "museum", "cathedral", "stadium", "opera house",
    "train station", "fire station", "town hall", "courthouse", "art gallery",
)  # fmt: skip

#: Region split of every city (7 train, 1 dev, 2 test), as in the source benchmark.
SPLITS: tuple[str, ...] = ("train",) * 7 + ("dev",) + ("test",) * 2

# Street names per naming scheme: (avenue names, street names, diagonal names, court names).
_TREES = ("Oak", "Elm", "Maple", "Pine", "Cedar", "Birch", "Walnut", "Willow", "Ash", "Chestnut",
          "Spruce", "Poplar", "Cherry", "Hickory", "Laurel", "Magnolia", "Sycamore", "Juniper")  # fmt: skip
_PEOPLE = ("Franklin", "Jefferson", "Madison", "Lincoln", "Adams", "Grant", "Monroe", "Jackson",
           "Hamilton", "Washington", "Harrison", "Tyler", "Polk", "Pierce", "Fillmore", "Garfield",
           "Hayes", "Arthur")  # fmt: skip
_PLACES = ("Harbor", "Mill", "Church", "Market", "Bridge", "River", "Station", "Castle", "Quarry",
           "Orchard", "Meadow", "Forge", "Garden", "Tower", "Canal", "Abbey", "Dock", "Granary")  # fmt: skip
_COURTS = ("Fox", "Robin", "Heron", "Wren", "Lark", "Finch", "Otter", "Badger", "Hare", "Swan",
           "Dove", "Owl", "Crane", "Falcon", "Raven", "Sparrow", "Egret", "Mole")  # fmt: skip
_DIAGONALS = ("Broadway", "Grand Diagonal", "Old Post Road", "King's Way", "Crescent Blvd", "Kingsway")


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _names(scheme: str, kind: str, n: int, rng: np.random.Generator) -> list[str]:
    """``n`` distinct names of ``kind`` ("avenue" or "street") under a naming scheme."""
    if scheme == "numbered":
        start = int(rng.integers(1, 20))
        return [f"{_ordinal(start + i)} {'Ave' if kind == 'avenue' else 'St'}" for i in range(n)]
    pool = {"trees": _TREES, "people": _PEOPLE, "places": _PLACES}[scheme]
    names = [str(x) for x in rng.permutation(pool)]
    suffix = {"avenue": "Ave", "street": "St"}[kind]
    out = [f"{names[i % len(names)]}{'' if i < len(names) else ' ' + str(i // len(names) + 1)} {suffix}" for i in range(n)]
    return out


@dataclass(frozen=True)
class CityStyle:
    """Style parameters of one city (distinct cities differ in all of them).

    Attributes:
        name: city name (also the prefix of its region ids).
        block_x, block_y: mean block size in metres east-west and north-south.
        jitter: metres by which each intersection is moved at random (0 = perfect lattice).
        avenue_names, street_names: naming scheme of the north-south avenues and the east-west
            streets: ``"numbered"`` (1st Ave, 2nd Ave...), ``"trees"``, ``"people"``, ``"places"``.
        diagonals: number of diagonal avenues per region.
        removed_fraction: fraction of street segments removed (T-junctions, dead ends).
        courts: number of dead-end courts branching off mid-block per region.
        one_way_fraction: fraction of east-west streets made one-way.
        shop_fraction, park_fraction, landmark_fraction: building mix (the rest are houses);
            park and landmark fractions are per block, shops per lot.
        height_scale: multiplies building heights (downtown vs suburb).
        node_spacing: target metres between consecutive street nodes.
        size: region side in metres.
    """

    name: str
    block_x: float = 120.0
    block_y: float = 100.0
    jitter: float = 8.0
    avenue_names: str = "numbered"
    street_names: str = "trees"
    diagonals: int = 1
    removed_fraction: float = 0.06
    courts: int = 4
    one_way_fraction: float = 0.0
    shop_fraction: float = 0.5
    park_fraction: float = 0.06
    landmark_fraction: float = 0.04
    height_scale: float = 1.0
    node_spacing: float = 20.0
    size: float = 1000.0

    def __post_init__(self) -> None:
        for key in ("block_x", "block_y", "node_spacing", "size"):
            if float(getattr(self, key)) <= 0:
                raise OptionError(key, f"must be positive, got {getattr(self, key)}")
        if not 0.0 <= self.jitter < min(self.block_x, self.block_y) / 4:
            raise OptionError("jitter", f"must be in [0, block/4), got {self.jitter}")
        for key in ("avenue_names", "street_names"):
            if getattr(self, key) not in ("numbered", "trees", "people", "places"):
                raise OptionError(key, f"unknown naming scheme {getattr(self, key)!r}")
        for key in ("removed_fraction", "one_way_fraction", "shop_fraction", "park_fraction", "landmark_fraction"):
            if not 0.0 <= float(getattr(self, key)) <= 1.0:
                raise OptionError(key, f"must be in [0, 1], got {getattr(self, key)}")


#: Built-in city styles (ten, as the source benchmark's ten cities): a numbered downtown grid,
#: an old town of tree-named streets with small jittered blocks, a suburb of long blocks and
#: houses, a harbour town with one-way streets, a river town with many broken streets, a
#: tree-named suburb of courts, a dense downtown with diagonals and one-way streets, a port of
#: long narrow blocks and many one-way streets, a sparse hill suburb of parks, and a mill town
#: of small blocks and three diagonals. The first four are the original set (their regions
#: are unchanged).
CITY_STYLES: dict[str, CityStyle] = {
    "gridport": CityStyle("gridport", 110.0, 90.0, 4.0, "numbered", "numbered", 1, 0.04, 3, 0.0, 0.65, 0.04, 0.05, 1.6),
    "oakvale": CityStyle("oakvale", 90.0, 80.0, 12.0, "trees", "people", 1, 0.10, 6, 0.0, 0.45, 0.08, 0.03, 1.0),
    "elmhurst": CityStyle("elmhurst", 160.0, 120.0, 9.0, "people", "places", 0, 0.08, 8, 0.0, 0.2, 0.12, 0.02, 0.7),
    "bayview": CityStyle("bayview", 130.0, 100.0, 7.0, "places", "trees", 2, 0.06, 4, 0.25, 0.55, 0.05, 0.04, 1.2),
    "riverton": CityStyle("riverton", 120.0, 95.0, 6.0, "numbered", "places", 1, 0.12, 5, 0.10, 0.5, 0.06, 0.04, 1.1),
    "maplewood": CityStyle("maplewood", 150.0, 110.0, 10.0, "trees", "trees", 0, 0.05, 10, 0.0, 0.25, 0.10, 0.02, 0.8),
    "ashford": CityStyle("ashford", 100.0, 100.0, 3.0, "people", "numbered", 2, 0.03, 2, 0.15, 0.6, 0.04, 0.05, 1.4),
    "kingsport": CityStyle("kingsport", 140.0, 85.0, 8.0, "places", "people", 1, 0.08, 4, 0.35, 0.55, 0.05, 0.05, 1.3),
    "pinecrest": CityStyle("pinecrest", 170.0, 130.0, 12.0, "trees", "places", 0, 0.10, 9, 0.0, 0.15, 0.15, 0.02, 0.6),
    "millbrook": CityStyle("millbrook", 95.0, 75.0, 11.0, "people", "trees", 3, 0.07, 6, 0.05, 0.45, 0.07, 0.03, 0.9),
}


@dataclass
class Building:
    """One building: an axis-aligned footprint ``(xmin, ymin, xmax, ymax)`` in metres, a height,
    a kind (:data:`BUILDING_KINDS`), a name (shops, landmarks, parks; else ``""``), a category
    (the shop category, landmark or ``"park"``), its sign text (shops; else ``""``) and colour."""

    id: int
    kind: str
    footprint: tuple[float, float, float, float]
    height: float
    name: str = ""
    category: str = ""
    sign: str = ""
    color: tuple[int, int, int] = (128, 128, 128)

    @property
    def center(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.footprint
        return (x0 + x1) / 2.0, (y0 + y1) / 2.0


@dataclass(eq=False)
class CityRegion:
    """One region of a city: the Scene, street names of the graph's edges, and the buildings.

    Attributes:
        id: region id, ``"<city>_r<k>"``.
        city: city name.
        split: ``"train"``, ``"dev"`` or ``"test"``.
        scene: the Scene (``kind="city"``) with the navigation graph.
        edge_streets: street name of every undirected edge, keyed by ``(min(i, j), max(i, j))``
            node indices.
        buildings: the buildings; ``scene.objects[k]`` is ``buildings[k]`` as a box.
        intersections: node indices that are intersections (or street ends).
        meta: generator, seed, style.
    """

    id: str
    city: str
    split: str
    scene: Scene
    edge_streets: dict[tuple[int, int], str]
    buildings: list[Building]
    intersections: list[int] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    cache: dict[Any, Any] = field(default_factory=dict, repr=False)

    @property
    def graph(self) -> NavGraph:
        assert self.scene.navgraph is not None
        return self.scene.navgraph

    def street(self, i: int, j: int) -> str:
        """Street name of the edge between node indices ``i`` and ``j``."""
        return self.edge_streets[(min(i, j), max(i, j))]

    def node_streets(self, i: int) -> list[str]:
        """Sorted names of the streets meeting at node index ``i``."""
        return sorted({self.street(i, int(j)) for j in self._undirected_neighbors(i)})

    def _undirected_neighbors(self, i: int) -> np.ndarray:
        key = "undirected"
        if key not in self.cache:
            adj = self.graph.adjacency
            sym = ((adj + adj.T) > 0).tocsr()
            sym.sort_indices()
            self.cache[key] = sym
        sym = self.cache[key]
        return sym.indices[sym.indptr[i] : sym.indptr[i + 1]]

    def named_places(self) -> list[Building]:
        """Buildings a description can name: shops, landmarks and parks."""
        return [b for b in self.buildings if b.name]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`from_dict` rebuilds the same region, grids included."""
        return {
            "format": "lingonav.city_region",
            "version": 1,
            "id": self.id,
            "city": self.city,
            "split": self.split,
            "navgraph": self.graph.to_dict(),
            "edge_streets": [[i, j, s] for (i, j), s in sorted(self.edge_streets.items())],
            "buildings": [asdict(b) for b in self.buildings],
            "intersections": list(self.intersections),
            "resolution": self.scene.resolution,
            "origin": list(self.scene.origin),
            "shape": list(self.scene.shape),
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CityRegion:
        graph = NavGraph.from_dict(d["navgraph"])
        buildings = [
            Building(
                id=int(b["id"]), kind=b["kind"], footprint=tuple(b["footprint"]), height=float(b["height"]),
                name=b.get("name", ""), category=b.get("category", ""), sign=b.get("sign", ""),
                color=tuple(b.get("color", (128, 128, 128))),
            )
            for b in d["buildings"]
        ]  # fmt: skip
        scene = _build_scene(
            d["id"], graph, buildings, float(d["resolution"]), tuple(d["origin"]), tuple(d["shape"]), dict(d.get("meta", {}))
        )
        streets = {(int(i), int(j)): str(s) for i, j, s in d["edge_streets"]}
        return cls(d["id"], d["city"], d["split"], scene, streets, buildings, [int(x) for x in d.get("intersections", [])], dict(d.get("meta", {})))


@dataclass
class City:
    """A city: its style and its regions (``regions[k].split`` from :data:`SPLITS`)."""

    name: str
    style: CityStyle
    seed: int
    regions: list[CityRegion]

    def split(self, name: str) -> list[CityRegion]:
        """The regions of one split (``"train"``, ``"dev"``, ``"test"``)."""
        return [r for r in self.regions if r.split == name]


# --------------------------------------------------------------------------------------------
# Generation
# --------------------------------------------------------------------------------------------
def _lines(extent: float, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Positions of parallel street lines across ``[0, extent]`` with about ``spacing`` between."""
    n = max(2, int(round(extent / spacing)) + 1)
    base = np.linspace(0.0, extent, n)
    wobble = rng.uniform(-0.12, 0.12, size=n) * (extent / (n - 1))
    wobble[0] = wobble[-1] = 0.0
    return base + wobble


def _is_strong(n: int, edges: set[tuple[int, int]]) -> bool:
    if not edges:
        return False
    e = np.asarray(sorted(edges), dtype=np.int64)
    m = csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    k, _ = connected_components(m, directed=True, connection="strong")
    return k == 1


def generate_region(style: CityStyle, seed: int, index: int = 0, *, resolution: float = 2.0) -> CityRegion:
    """One region of a city in ``style``, deterministic in ``(style, seed, index)``.

    See the module docstring for the layout. ``resolution`` is the grid cell size in metres.
    """
    rng = np.random.default_rng([int(seed) & 0x7FFFFFFF, int(index), 0xC17])
    size = float(style.size)
    xs = _lines(size, style.block_x, rng)  # avenue x positions (north-south lines)
    ys = _lines(size, style.block_y, rng)  # street y positions (east-west lines)
    nx_, ny_ = len(xs), len(ys)
    # Intersections (i = avenue index, j = street index), jittered.
    pts = np.zeros((nx_, ny_, 2))
    pts[:, :, 0] = xs[:, None]
    pts[:, :, 1] = ys[None, :]
    pts += rng.uniform(-style.jitter, style.jitter, size=pts.shape)
    avenue_names = _names(style.avenue_names, "avenue", nx_, rng)
    street_names = _names(style.street_names, "street", ny_, rng)
    if style.avenue_names == style.street_names == "numbered":
        # Numbered both ways: avenues stay numbered, streets get their own (offset) numbers.
        street_names = [f"{_ordinal(int(k) + 1)} St" for k in range(ny_)]
        avenue_names = [f"{_ordinal(int(k) + 1)} Ave" for k in range(nx_)]

    # Coarse street network on intersections: key -> point index.
    node_xy: list[tuple[float, float]] = []
    key_index: dict[tuple[int, int], int] = {}
    for i in range(nx_):
        for j in range(ny_):
            key_index[(i, j)] = len(node_xy)
            node_xy.append((float(pts[i, j, 0]), float(pts[i, j, 1])))
    segments: dict[tuple[int, int], str] = {}  # (a, b) a < b -> street name
    for i in range(nx_):
        for j in range(ny_ - 1):
            segments[(key_index[(i, j)], key_index[(i, j + 1)])] = avenue_names[i]
    for j in range(ny_):
        for i in range(nx_ - 1):
            segments[(key_index[(i, j)], key_index[(i + 1, j)])] = street_names[j]
    diag_blocks: set[tuple[int, int]] = set()
    diag_names = list(rng.permutation(_DIAGONALS))
    for d in range(style.diagonals):
        # A diagonal runs corner to corner through consecutive blocks, up-right or down-right.
        up = bool(rng.integers(2))
        length = int(rng.integers(max(2, min(nx_, ny_) // 2), max(3, min(nx_, ny_) - 1)))
        i0 = int(rng.integers(0, max(1, nx_ - length)))
        j0 = int(rng.integers(0, max(1, ny_ - length))) if up else int(rng.integers(min(ny_ - 1, length), ny_))
        name = str(diag_names[d % len(diag_names)])
        for s in range(length):
            i, j = i0 + s, (j0 + s if up else j0 - s)
            i2, j2 = i + 1, (j + 1 if up else j - 1)
            if not (0 <= i2 < nx_ and 0 <= j2 < ny_) or (min(i, i2), min(j, j2)) in diag_blocks:
                break
            a, b = key_index[(i, j)], key_index[(i2, j2)]
            segments[(min(a, b), max(a, b))] = name
            diag_blocks.add((min(i, i2), min(j, j2)))

    n_coarse = len(node_xy)
    # Remove segments without disconnecting (undirected connectivity on the coarse graph).
    seg_keys = sorted(segments)
    order = rng.permutation(len(seg_keys))
    n_remove = int(round(style.removed_fraction * len(seg_keys)))
    removed = 0
    current = {k for k in seg_keys}
    for k in order:
        if removed >= n_remove:
            break
        key = seg_keys[int(k)]
        trial = current - {key}
        both = {(a, b) for a, b in trial} | {(b, a) for a, b in trial}
        if _is_strong(n_coarse, both):
            current = trial
            removed += 1
    segments = {k: segments[k] for k in sorted(current)}

    # Fine nodes: every coarse point, plus points about node_spacing apart along segments.
    positions: list[tuple[float, float]] = list(node_xy)
    edges: dict[tuple[int, int], str] = {}
    seg_chain: dict[tuple[int, int], list[int]] = {}
    for (a, b), name in segments.items():
        pa, pb = np.asarray(node_xy[a]), np.asarray(node_xy[b])
        length = float(np.linalg.norm(pb - pa))
        pieces = max(1, int(math.ceil(length / style.node_spacing - 1e-9)))
        chain = [a]
        for t in range(1, pieces):
            p = pa + (pb - pa) * (t / pieces)
            chain.append(len(positions))
            positions.append((float(p[0]), float(p[1])))
        chain.append(b)
        seg_chain[(a, b)] = chain
        for u, v in zip(chain[:-1], chain[1:]):
            edges[(min(u, v), max(u, v))] = name

    # Dead-end courts branching off mid-segment, into blocks without diagonals.
    court_names = [f"{c} Ct" for c in rng.permutation(_COURTS)]
    candidates = [k for k, chain in seg_chain.items() if len(chain) >= 5 and segments[k] not in _DIAGONALS]
    court_count = 0
    court_cells: list[tuple[np.ndarray, np.ndarray]] = []
    for k in rng.permutation(len(candidates)):
        if court_count >= style.courts:
            break
        a, b = candidates[int(k)]
        chain = seg_chain[(a, b)]
        mid = chain[len(chain) // 2]
        pa, pb = np.asarray(node_xy[a]), np.asarray(node_xy[b])
        along = (pb - pa) / np.linalg.norm(pb - pa)
        normal = np.array([-along[1], along[0]]) * (1.0 if rng.integers(2) else -1.0)
        origin = np.asarray(positions[mid])
        n_pts = int(rng.integers(2, 4))
        end = origin + normal * style.node_spacing * n_pts
        if not (15.0 < end[0] < size - 15.0 and 15.0 < end[1] < size - 15.0):
            continue
        # The court must stay inside its block: far from every other segment.
        if any(_point_segment_distance(end, np.asarray(node_xy[u]), np.asarray(node_xy[v])) < 25.0 for (u, v) in segments):
            continue
        if any(np.linalg.norm(end - e) < 40.0 for e, _ in court_cells):
            continue
        name = court_names[court_count % len(court_names)]
        prev = mid
        for t in range(1, n_pts + 1):
            p = origin + normal * style.node_spacing * t
            idx = len(positions)
            positions.append((float(p[0]), float(p[1])))
            edges[(min(prev, idx), max(prev, idx))] = name
            prev = idx
        court_cells.append((end, origin))
        court_count += 1

    n = len(positions)
    directed = {(a, b) for a, b in edges} | {(b, a) for a, b in edges}
    # One-way streets: drop one direction of every edge of an east-west street.
    if style.one_way_fraction > 0:
        for j in range(ny_):
            if rng.random() >= style.one_way_fraction:
                continue
            name = street_names[j]
            east = bool(rng.integers(2))
            drop = set()
            for (a, b), s in edges.items():
                if s != name:
                    continue
                # Keep the edge pointing east (x increasing) when east, else west.
                forward = (a, b) if positions[b][0] >= positions[a][0] else (b, a)
                drop.add((forward[1], forward[0]) if east else forward)
            trial = directed - drop
            if _is_strong(n, trial):
                directed = trial

    deg = np.zeros(n, dtype=np.int64)
    for a, b in edges:
        deg[a] += 1
        deg[b] += 1
    intersections = [int(i) for i in range(n) if deg[i] != 2]
    pos3 = np.zeros((n, 3))
    pos3[:, :2] = np.asarray(positions)
    region_id = f"{style.name}_r{index}"
    node_ids = [f"{region_id}_n{k:04d}" for k in range(n)]
    graph = NavGraph(node_ids, pos3, sorted(directed), meta={"source": region_id, "kind": "city"})

    buildings = _place_buildings(style, rng, pts, segments, node_xy, positions, edges, size, resolution)
    margin = 20.0
    origin = (-margin, -margin)
    cells = int(math.ceil((size + 2 * margin) / resolution))
    meta = {"generator": "lingonav.world.city", "seed": int(seed), "index": int(index), "style": asdict(style)}
    scene = _build_scene(region_id, graph, buildings, resolution, origin, (cells, cells), meta)
    split = SPLITS[index] if index < len(SPLITS) else "train"
    return CityRegion(region_id, style.name, split, scene, edges, buildings, intersections, meta)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _hsv(h: float, s: float, v: float) -> tuple[int, int, int]:
    i = int(h * 6.0) % 6
    f = h * 6.0 - int(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return tuple(int(round(255 * c)) for c in rgb)  # type: ignore[return-value]


def _kind_color(kind: str, category: str, rng: np.random.Generator) -> tuple[int, int, int]:
    """Colour family by kind: shops saturated with a hue per category, houses muted warm,
    parks green, landmarks pale stone."""
    if kind == "shop":
        k = SHOP_CATEGORIES.index(category) if category in SHOP_CATEGORIES else 0
        return _hsv((k * 0.61803398875) % 1.0, rng.uniform(0.55, 0.85), rng.uniform(0.7, 0.95))
    if kind == "house":
        return _hsv(rng.uniform(0.05, 0.12), rng.uniform(0.15, 0.35), rng.uniform(0.55, 0.8))
    if kind == "park":
        return _hsv(rng.uniform(0.25, 0.38), rng.uniform(0.5, 0.8), rng.uniform(0.3, 0.55))
    return _hsv(rng.uniform(0.1, 0.15), rng.uniform(0.05, 0.15), rng.uniform(0.85, 0.98))


def _place_buildings(
    style: CityStyle,
    rng: np.random.Generator,
    pts: np.ndarray,
    segments: dict[tuple[int, int], str],
    node_xy: list[tuple[float, float]],
    positions: list[tuple[float, float]],
    edges: dict[tuple[int, int], str],
    size: float,
    resolution: float,
) -> list[Building]:
    """Lots along the edges of every block's inscribed rectangle, clear of every street."""
    setback = 9.0  # street half-width plus sidewalk, metres
    seg_a = np.asarray([positions[a] for a, _ in edges])
    seg_b = np.asarray([positions[b] for _, b in edges])
    buildings: list[Building] = []
    used_landmarks: set[str] = set()
    nx_, ny_ = pts.shape[0], pts.shape[1]

    def clear_of_streets(box: tuple[float, float, float, float]) -> bool:
        x0, y0, x1, y1 = box
        c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        half = np.array([(x1 - x0) / 2, (y1 - y0) / 2])
        # Distance from each street segment to the box: sample the segment densely enough.
        ts = np.linspace(0.0, 1.0, 9)
        p = seg_a[:, None, :] + (seg_b - seg_a)[:, None, :] * ts[None, :, None]
        d = np.maximum(np.abs(p - c) - half, 0.0)
        return bool(np.min(np.hypot(d[..., 0], d[..., 1])) > setback - 1.0)

    def add(kind: str, box: tuple[float, float, float, float], height: float, name: str = "", category: str = "", sign: str = "") -> None:
        if box[2] - box[0] < 4.0 or box[3] - box[1] < 4.0 or not clear_of_streets(box):
            return
        color = _kind_color(kind, category, rng)
        buildings.append(Building(len(buildings), kind, tuple(float(v) for v in box), float(height), name, category, sign, color))  # type: ignore[arg-type]

    for i in range(nx_ - 1):
        for j in range(ny_ - 1):
            x0 = max(pts[i, j, 0], pts[i, j + 1, 0]) + setback
            x1 = min(pts[i + 1, j, 0], pts[i + 1, j + 1, 0]) - setback
            y0 = max(pts[i, j, 1], pts[i + 1, j, 1]) + setback
            y1 = min(pts[i, j + 1, 1], pts[i + 1, j + 1, 1]) - setback
            if x1 - x0 < 12 or y1 - y0 < 12:
                continue
            u = rng.random()
            if u < style.landmark_fraction:
                free = [n for n in _LANDMARK_NAMES if n not in used_landmarks]
                if free:
                    name = str(free[int(rng.integers(len(free)))])
                    used_landmarks.add(name)
                    inset = 0.2 * min(x1 - x0, y1 - y0)
                    h = rng.uniform(35.0, 55.0) * style.height_scale
                    add("landmark", (x0 + inset, y0 + inset, x1 - inset, y1 - inset), h, name, name)
                    continue
            if u < style.landmark_fraction + style.park_fraction:
                pname = f"{_TREES[int(rng.integers(len(_TREES)))]} Park"
                # Trees: low green boxes on a loose grid; the first carries the park's name.
                for tx in np.arange(x0 + 4.0, x1 - 4.0, 16.0):
                    for ty in np.arange(y0 + 4.0, y1 - 4.0, 16.0):
                        first = not any(b.name == pname for b in buildings)
                        add("park", (tx, ty, tx + 6.0, ty + 6.0), rng.uniform(5.0, 8.0), pname if first else "", "park")
                continue
            depth = min(rng.uniform(16.0, 24.0), (y1 - y0) / 2.0, (x1 - x0) / 2.0)
            strips = [
                ((x0, y0, x1, y0 + depth), 0),  # south side, lots split along x
                ((x0, y1 - depth, x1, y1), 0),  # north side
                ((x0, y0 + depth, x0 + depth, y1 - depth), 1),  # west side, split along y
                ((x1 - depth, y0 + depth, x1, y1 - depth), 1),  # east side
            ]
            for (sx0, sy0, sx1, sy1), axis in strips:
                lo, hi = (sx0, sx1) if axis == 0 else (sy0, sy1)
                t = lo
                while hi - t >= 8.0:
                    w = min(rng.uniform(12.0, 26.0), hi - t)
                    if hi - (t + w) < 8.0:
                        w = hi - t
                    box = (t + 0.5, sy0, t + w - 0.5, sy1) if axis == 0 else (sx0, t + 0.5, sx1, t + w - 0.5)
                    t += w
                    if rng.random() < style.shop_fraction:
                        cat = str(SHOP_CATEGORIES[int(rng.integers(len(SHOP_CATEGORIES)))])
                        owner = str(_OWNER_NAMES[int(rng.integers(len(_OWNER_NAMES)))])
                        name = f"{owner} {cat.title()}"
                        add("shop", box, rng.uniform(8.0, 18.0) * style.height_scale, name, cat, name.upper())
                    else:
                        add("house", box, rng.uniform(6.0, 11.0) * style.height_scale)
    return buildings


def _build_scene(
    region_id: str,
    graph: NavGraph,
    buildings: list[Building],
    resolution: float,
    origin: tuple[float, float],
    shape: tuple[int, int],
    meta: dict[str, Any],
) -> Scene:
    """Rasterise buildings as OBJECT cells of a FREE ground grid, buildings as box objects."""
    h, w = int(shape[0]), int(shape[1])
    occ = np.full((h, w), FREE, dtype=np.uint8)
    room_ids = np.full((h, w), -1, dtype=np.int16)
    objects = []
    top = 1.0
    for b in buildings:
        x0, y0, x1, y1 = b.footprint
        c0 = max(0, int(math.floor((x0 - origin[0]) / resolution)))
        c1 = min(w, int(math.ceil((x1 - origin[0]) / resolution)))
        r0 = max(0, int(math.floor((y0 - origin[1]) / resolution)))
        r1 = min(h, int(math.ceil((y1 - origin[1]) / resolution)))
        occ[r0:r1, c0:c1] = OBJECT
        top = max(top, b.height)
        objects.append(
            SceneObject(
                id=b.id, name=b.name or b.kind, category=b.kind,
                position=((x0 + x1) / 2.0, (y0 + y1) / 2.0, b.height / 2.0),
                size=(x1 - x0, y1 - y0, b.height), room=-1, color=tuple(int(c) for c in b.color),  # type: ignore[arg-type]
            )
        )  # fmt: skip
    scene = Scene(
        id=region_id, kind="city", resolution=float(resolution), origin=(float(origin[0]), float(origin[1])),
        occupancy=occ, room_ids=room_ids, objects=objects, navgraph=graph,
        wall_height=float(math.ceil(top + 1.0)), meta=dict(meta),
    )  # fmt: skip
    return scene


def generate_city(
    seed: int,
    style: str | CityStyle = "gridport",
    n_regions: int = 10,
    *,
    resolution: float = 2.0,
) -> City:
    """A city of ``n_regions`` regions in ``style`` (a :data:`CITY_STYLES` name or a
    :class:`CityStyle`); region ``k`` has split ``SPLITS[k]`` (7 train, 1 dev, 2 test).

    Deterministic in ``(seed, style)``: the same arguments give identical regions.
    """
    if isinstance(style, str):
        if style not in CITY_STYLES:
            raise OptionError("style", f"unknown city style {style!r}; choose from {', '.join(CITY_STYLES)}")
        style = CITY_STYLES[style]
    if int(n_regions) < 1:
        raise OptionError("n_regions", f"must be >= 1, got {n_regions}")
    regions = [generate_region(style, seed, k, resolution=resolution) for k in range(int(n_regions))]
    return City(style.name, style, int(seed), regions)
