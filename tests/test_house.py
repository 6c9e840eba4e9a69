"""Tests of the procedural house generator, its priors and its viewpoint graphs."""

from __future__ import annotations

from collections import Counter, deque

import numpy as np
import pytest
from scipy import ndimage

from lingonav.errors import OptionError
from lingonav.world import priors
from lingonav.world.geodesic import distance_field, traversable_mask
from lingonav.world.house import _standable, generate_house
from lingonav.world.io import save_scene
from lingonav.world.scene import FREE, OBJECT, OUTSIDE, WALL, Scene
from lingonav.world.viewpoints import build_navgraph, segments_clear
from lingonav.world.vocab import MPCAT40, ROOM_TYPES

# A spread of sizes and layouts used by several tests (small, typical, two-wing).
SAMPLE = [(0, 3), (1, 4), (2, 6), (3, 8), (4, 8), (5, 11), (6, 15), (7, 20), (8, 26)]


@pytest.fixture(scope="module")
def houses() -> list[Scene]:
    return [generate_house(seed, rooms=n) for seed, n in SAMPLE]


@pytest.fixture(scope="module")
def many_houses() -> list[Scene]:
    """200 houses without their graphs (the priors do not depend on them)."""
    return [generate_house(seed, rooms=(5, 12), navgraph=False) for seed in range(1000, 1200)]


def _door_graph_components(scene: Scene) -> int:
    adj: dict[int, set[int]] = {r.id: set() for r in scene.rooms}
    for d in scene.doors:
        a, b = d.rooms
        adj[a].add(b)
        adj[b].add(a)
    seen = {scene.rooms[0].id}
    todo = deque(seen)
    while todo:
        for nb in adj[todo.popleft()] - seen:
            seen.add(nb)
            todo.append(nb)
    return len(adj) - len(seen)


def _on_boundary(polygon: list[list[float]], p: tuple[float, float], tol: float = 1e-6) -> bool:
    """Whether point ``p`` lies on an edge of ``polygon``."""
    pts = np.asarray(polygon, dtype=float)
    for a, b in zip(pts, np.roll(pts, -1, axis=0)):
        ab, ap = b - a, np.asarray(p) - a
        cross = ab[0] * ap[1] - ab[1] * ap[0]
        t = float(np.dot(ap, ab) / np.dot(ab, ab))
        if abs(cross) <= tol * np.linalg.norm(ab) and -tol <= t <= 1 + tol:
            return True
    return False


# --- determinism ---------------------------------------------------------------------------
def test_same_seed_same_bytes_different_seed_differs(tmp_path):
    paths = []
    for k, seed in enumerate((11, 11, 12)):
        paths.append(save_scene(generate_house(seed, rooms=(6, 12)), tmp_path / f"run{k}" / "house.json"))
    a, b, c = ([p.read_bytes(), p.with_suffix(".npz").read_bytes()] for p in paths)
    assert a == b
    assert a[0] != c[0] and a[1] != c[1]


def test_different_seeds_give_different_layouts():
    shapes = {generate_house(s, rooms=8, navgraph=False).occupancy.tobytes() for s in range(8)}
    assert len(shapes) == 8


# --- layout ------------------------------------------------------------------------------------
def test_room_count_types_and_polygons(houses):
    for (seed, n), sc in zip(SAMPLE, houses):
        assert len(sc.rooms) == n
        assert [r.id for r in sc.rooms] == list(range(n))
        assert sc.meta["seed"] == seed and sc.meta["generator"] == "lingonav.world.house"
        for r in sc.rooms:
            assert r.type in ROOM_TYPES
            p = np.asarray(r.polygon)
            signed = np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1))
            assert signed > 0, "polygons are counter-clockwise"
            # Every cell of the room lies in its polygon (door cells on its edge); a real floor.
            rr, cc = np.nonzero(sc.room_ids == r.id)
            x, y = sc.cell_to_world(rr, cc)
            x0, y0, x1, y1 = r.bbox
            eps = 1e-6
            assert ((x >= x0 - eps) & (x <= x1 + eps) & (y >= y0 - eps) & (y <= y1 + eps)).all()
            assert len(rr) * sc.resolution**2 >= 1.0
        assert set(np.unique(sc.occupancy)) <= {FREE, WALL, OBJECT, OUTSIDE}
        assert (sc.room_ids[sc.occupancy == WALL] == -1).all()
        assert (sc.room_ids[sc.occupancy == OUTSIDE] == -1).all()
        assert (sc.room_ids[sc.occupancy == FREE] >= 0).all()
        # The grid border is outside.
        border = np.concatenate([sc.occupancy[0], sc.occupancy[-1], sc.occupancy[:, 0], sc.occupancy[:, -1]])
        assert (border == OUTSIDE).all()


def test_essential_rooms_by_size(houses):
    for (_seed, n), sc in zip(SAMPLE, houses):
        types = Counter(r.type for r in sc.rooms)
        assert types["kitchen"] == 1 and types["living room"] == 1 and types["bathroom"] >= 1
        if n >= 4:
            assert 1 <= types["bedroom"] <= 5
        if n >= 5:
            assert types["hallway"] >= 1
        if n >= priors.TWO_WING_ROOMS:
            assert types["hallway"] == 2 and sc.meta["layout"] in ("L", "T")


def test_every_room_reachable_through_doors_and_free_cells(houses):
    for sc in houses:
        assert _door_graph_components(sc) == 0
        for radius in (0.1, 0.18):
            field = distance_field(sc, sc.room_ids == 0, radius)
            for r in sc.rooms:
                assert field.reachable[sc.room_ids == r.id].any(), (sc.id, r.name, radius)
        # Free space is one 4-connected region.
        _, n = ndimage.label(sc.occupancy == FREE)
        assert n == 1


def test_doors_join_rooms_that_share_a_wall(houses):
    for sc in houses:
        rooms = {r.id: r for r in sc.rooms}
        for d in sc.doors:
            a, b = (rooms[k] for k in d.rooms)
            for p in (d.p0, d.p1):
                assert _on_boundary(a.polygon, p) and _on_boundary(b.polygon, p), (sc.id, d)
            assert 0.69 <= d.width <= 1.21, d
            horizontal = abs(d.p0[1] - d.p1[1]) < 1e-9
            assert horizontal or abs(d.p0[0] - d.p1[0]) < 1e-9
            # The opening is free all along; the wall goes on beyond both ends.
            t = np.linspace(0.05, 0.95, 9)
            xs = d.p0[0] + t * (d.p1[0] - d.p0[0])
            ys = d.p0[1] + t * (d.p1[1] - d.p0[1])
            r, c = sc.world_to_cell(xs, ys)
            assert (sc.occupancy[r, c] == FREE).all()
            step = 0.5 * sc.resolution
            ux, uy = (d.p1[0] - d.p0[0]) / d.width, (d.p1[1] - d.p0[1]) / d.width
            for ex, ey in ((d.p0[0] - ux * step, d.p0[1] - uy * step), (d.p1[0] + ux * step, d.p1[1] + uy * step)):
                er, ec = sc.world_to_cell(ex, ey)
                assert sc.occupancy[er, ec] == WALL
            # One step either side of the opening is inside room a and room b.
            nx, ny = -uy, ux
            cx, cy = d.center
            off = sc.meta["wall_cells"] * sc.resolution / 2 + sc.resolution
            sides = {sc.room_at(cx + nx * off, cy + ny * off), sc.room_at(cx - nx * off, cy - ny * off)}
            assert sides == set(d.rooms)


def test_sub_rooms_garage_and_kitchen_follow_the_adjacency_priors(many_houses):
    pairs = Counter()
    big = [generate_house(seed, rooms=(12, 18), navgraph=False) for seed in range(60)]
    for sc in many_houses + big:
        types = {r.id: r.type for r in sc.rooms}
        doors_of: dict[int, list[int]] = {r.id: [] for r in sc.rooms}
        for d in sc.doors:
            doors_of[d.rooms[0]].append(d.rooms[1])
            doors_of[d.rooms[1]].append(d.rooms[0])
        for child, parent in sc.meta["sub_rooms"].items():
            # Ensuites and closets are entered only from their bedroom.
            assert types[parent] == "bedroom" and doors_of[int(child)] == [parent]
            pairs["sub"] += 1
        for rid, t in types.items():
            if t == "garage":
                assert [types[k] for k in doors_of[rid]] == ["laundry room"]
                pairs["garage"] += 1
            if t == "kitchen" and "dining room" in types.values():
                assert "dining room" in [types[k] for k in doors_of[rid]]
            if t == "entryway":
                assert "living room" in [types[k] for k in doors_of[rid]]
                assert sc.meta["front_door"]["room"] == rid
            if t in ("porch", "balcony"):
                assert len(doors_of[rid]) == 1
    assert pairs["sub"] > 50 and pairs["garage"] > 5


def test_priors_hold_over_200_houses(many_houses):
    where: dict[str, Counter] = {}
    names = set()
    bedrooms = []
    outliers = total = 0
    for sc in many_houses:
        assert 5 <= len(sc.rooms) <= 12
        types = {r.id: r.type for r in sc.rooms}
        bedrooms.append(sum(t == "bedroom" for t in types.values()))
        for o in sc.objects:
            assert o.category in MPCAT40 and o.category == priors.OBJECTS[o.name].category
            where.setdefault(o.name, Counter())[types[o.room]] += 1
            names.add(o.name)
            total += 1
            outliers += o.name not in {e[0] for e in priors.ROOM_OBJECTS.get(types[o.room], ())}

    def share(name: str, room_types: tuple[str, ...]) -> float:
        c = where[name]
        return sum(c[t] for t in room_types) / sum(c.values())

    assert share("refrigerator", ("kitchen",)) >= 0.9
    assert share("toilet", ("bathroom", "toilet")) >= 0.9
    assert share("bed", ("bedroom",)) >= 0.9
    assert share("stove", ("kitchen",)) >= 0.9
    assert share("dining table", ("dining room",)) >= 0.85
    assert sum(b >= 2 for b in bedrooms) >= 50
    assert len(names) >= 60
    # Outliers exist, at about the configured rate.
    assert 0.01 <= outliers / total <= 0.06


def test_objects_sit_in_their_rooms_and_block_their_footprint(houses):
    for sc in houses:
        rooms = {r.id: r for r in sc.rooms}
        n_blocking = 0
        for o in sc.objects:
            x0, y0, x1, y1 = rooms[o.room].bbox
            assert x0 < o.position[0] < x1 and y0 < o.position[1] < y1, o
            assert all(s > 0 for s in o.size) and 0 < o.position[2] < sc.wall_height
            if priors.OBJECTS[o.name].mount in priors.BLOCKING_MOUNTS:
                n_blocking += 1
                # Footprint cells (box shrunk by a hair) are OBJECT and belong to the room.
                xs = np.linspace(o.position[0] - o.size[0] / 2 + 0.01, o.position[0] + o.size[0] / 2 - 0.01, 4)
                ys = np.linspace(o.position[1] - o.size[1] / 2 + 0.01, o.position[1] + o.size[1] / 2 - 0.01, 4)
                gx, gy = np.meshgrid(xs, ys)
                r, c = sc.world_to_cell(gx, gy)
                assert (sc.occupancy[r, c] == OBJECT).all(), o
                assert (sc.room_ids[r, c] == o.room).all()
        assert n_blocking > 0
        # Every OBJECT cell is under some blocking object (nothing stray in the grid).
        assert (sc.occupancy == OBJECT).sum() == sum(
            round(o.size[0] / sc.resolution) * round(o.size[1] / sc.resolution)
            for o in sc.objects
            if priors.OBJECTS[o.name].mount in priors.BLOCKING_MOUNTS
        )


def test_object_density_and_outlier_rate_options():
    empty = generate_house(5, rooms=8, object_density=0.0, navgraph=False)
    assert empty.objects == [] and not (empty.occupancy == OBJECT).any()
    few = generate_house(5, rooms=8, object_density=0.5, navgraph=False)
    many = generate_house(5, rooms=8, object_density=2.0, navgraph=False)
    assert len(few.objects) < len(many.objects)
    no_outliers = [generate_house(s, rooms=8, outlier_rate=0.0, navgraph=False) for s in range(10)]
    for sc in no_outliers:
        types = {r.id: r.type for r in sc.rooms}
        for o in sc.objects:
            assert o.name in {e[0] for e in priors.ROOM_OBJECTS[types[o.room]]}


def test_navgraph_connected_covers_rooms_and_doors(houses):
    for sc in houses:
        g = sc.navgraph
        assert g is not None and g.is_connected()
        assert set(g.node_rooms.tolist()) == {r.id for r in sc.rooms}
        assert g.node_ids[0] == f"{sc.id}_vp0"
        assert np.allclose(g.positions[:, 2], 1.5)
        mask = traversable_mask(sc, 0.1)
        r, c = sc.world_to_cell(g.positions[:, 0], g.positions[:, 1])
        assert mask[r, c].all(), "viewpoints stand in free space with clearance"
        assert (sc.room_ids[r, c] == g.node_rooms).all()
        # A viewpoint in every door opening.
        by_id = {nid: k for k, nid in enumerate(g.node_ids)}
        for d, vp in zip(sc.doors, g.meta["door_viewpoints"]):
            assert vp is not None
            assert np.hypot(*(g.positions[by_id[vp], :2] - np.asarray(d.center))) <= 0.5
        # Edges are short, straight and navigable; viewpoints are 1-2.5 m from the nearest other.
        e = g.edge_list()
        length = np.linalg.norm(g.positions[e[:, 0]] - g.positions[e[:, 1]], axis=1)
        assert length.max() <= 3.0 + 1e-9
        assert segments_clear(mask, sc.origin, sc.resolution, g.positions[e[:, 0], :2], g.positions[e[:, 1], :2]).all()
        dist = np.linalg.norm(g.positions[:, None, :2] - g.positions[None, :, :2], axis=-1)
        np.fill_diagonal(dist, np.inf)
        assert dist.min(axis=1).max() <= 2.5
        assert np.isfinite(g.distances).all()


def test_segments_clear_blocks_walls_and_is_symmetric(houses):
    sc = houses[3]
    mask = traversable_mask(sc, 0.1)
    rng = np.random.default_rng(0)
    rr, cc = np.nonzero(mask)
    k = rng.integers(0, len(rr), size=(300, 2))
    xa, ya = sc.cell_to_world(rr[k[:, 0]], cc[k[:, 0]])
    xb, yb = sc.cell_to_world(rr[k[:, 1]], cc[k[:, 1]])
    a, b = np.stack([xa, ya], 1), np.stack([xb, yb], 1)
    fwd = segments_clear(mask, sc.origin, sc.resolution, a, b)
    assert (fwd == segments_clear(mask, sc.origin, sc.resolution, b, a)).all()
    # Dense sampling never finds a blocked cell on a segment called clear.
    t = np.linspace(0, 1, 400)
    pts = a[fwd, None, :] + (b - a)[fwd, None, :] * t[None, :, None]
    pr, pc = sc.world_to_cell(pts[..., 0], pts[..., 1])
    assert mask[pr, pc].all()
    # Segments between different rooms without a door in between are blocked by the wall.
    diff_room = sc.room_ids[rr[k[:, 0]], cc[k[:, 0]]] != sc.room_ids[rr[k[:, 1]], cc[k[:, 1]]]
    assert (~fwd[diff_room]).sum() > 0 and fwd.sum() > 0


def test_build_navgraph_options(houses):
    sc = houses[4]
    dense = build_navgraph(sc, spacing=1.0)
    sparse = build_navgraph(sc, spacing=2.5)
    assert len(dense) > len(sparse) and dense.is_connected() and sparse.is_connected()
    short = build_navgraph(sc, max_edge=1.6)
    assert short.is_connected()
    e = short.edge_list()
    assert np.linalg.norm(short.positions[e[:, 0]] - short.positions[e[:, 1]], axis=1).max() <= 1.6 + 1e-9


def test_standable_matches_geodesic_traversable(houses):
    for sc in houses[:4]:
        free = sc.occupancy == FREE
        for radius in (0.0, 0.1, 0.18, 0.3):
            assert np.array_equal(_standable(free, radius, sc.resolution), traversable_mask(sc, radius))


@pytest.mark.parametrize("n", [3, 20, 24, 32])
def test_extreme_sizes(n):
    sc = generate_house(n, rooms=n)
    assert len(sc.rooms) == n and sc.navgraph is not None and sc.navgraph.is_connected()
    assert _door_graph_components(sc) == 0


@pytest.mark.parametrize(
    ("kwargs", "option"),
    [
        ({"rooms": 2}, "rooms"),
        ({"rooms": (9, 5)}, "rooms"),
        ({"rooms": (3, priors.MAX_ROOMS + 1)}, "rooms"),
        ({"rooms": "eight"}, "rooms"),
        ({"rooms": True}, "rooms"),
        ({"resolution": 0.0}, "resolution"),
        ({"resolution": -0.1}, "resolution"),
        ({"resolution": 0.5}, "resolution"),
        ({"resolution": float("nan")}, "resolution"),
        ({"wall_thickness": 0.0}, "wall_thickness"),
        ({"object_density": -1.0}, "object_density"),
        ({"outlier_rate": 1.5}, "outlier_rate"),
        ({"agent_radius": 0.5}, "agent_radius"),
        ({"wall_height": 1.0}, "wall_height"),
        ({"navgraph_spacing": 0.0}, "navgraph_spacing"),
    ],
)
def test_impossible_options_raise_option_error(kwargs, option):
    with pytest.raises(OptionError) as err:
        generate_house(1, **kwargs)
    assert err.value.option == option and option in str(err.value)


@pytest.mark.parametrize("seed", [-1, 1.5, "7"])
def test_bad_seed_raises_option_error(seed):
    with pytest.raises(OptionError) as err:
        generate_house(seed)  # type: ignore[arg-type]
    assert err.value.option == "seed"


@pytest.mark.parametrize(("resolution", "wall"), [(0.05, 0.1), (0.2, 0.2), (0.25, 0.3), (0.1, 0.3)])
def test_other_resolutions_and_wall_thickness(resolution, wall):
    sc = generate_house(3, rooms=9, resolution=resolution, wall_thickness=wall)
    t = max(1, round(wall / resolution))
    assert sc.meta["wall_cells"] == t
    assert _door_graph_components(sc) == 0 and sc.navgraph.is_connected()
    field = distance_field(sc, sc.room_ids == 0, 0.18)
    assert all(field.reachable[sc.room_ids == r.id].any() for r in sc.rooms)
    # Same house plan (metres) at any resolution: the footprint area barely changes.
    ref = generate_house(3, rooms=9)
    area = sum(r.area for r in sc.rooms)
    assert abs(area - sum(r.area for r in ref.rooms)) / area < 0.15


def test_room_program_counts():
    rng = np.random.default_rng(0)
    for n in range(priors.MIN_ROOMS, priors.MAX_ROOMS + 1):
        plan = priors.room_program(n, rng)
        assert len(plan) == n
        types = Counter(p.type for p in plan)
        bed = types["bedroom"]
        assert types["kitchen"] == 1 and types["living room"] == 1
        assert bed <= 5 and (n == 3 or bed >= 1)
        for p in plan:
            if p.parent is not None:
                assert plan[p.parent].type == "bedroom" and p.type in priors.SUB_ROOMS["bedroom"]
        # Each bedroom has at most one ensuite and one closet.
        subs = Counter((p.parent, p.type) for p in plan if p.parent is not None)
        assert all(v == 1 for v in subs.values())
        if types["garage"]:
            assert types["laundry room"] >= 1
        if types["porch"]:
            assert types["entryway"] == 1
    with pytest.raises(ValueError):
        priors.room_program(2, rng)


def test_object_vocabulary_is_rich_and_consistent():
    assert len(priors.OBJECTS) >= 100
    for name, cat in {
        "refrigerator": "appliances", "stove": "appliances", "microwave": "appliances", "dishwasher": "appliances",
        "oven": "appliances", "washing machine": "appliances", "dryer": "appliances", "floor lamp": "lighting",
        "chandelier": "lighting", "ceiling light": "lighting", "bed": "bed", "crib": "bed", "toilet": "toilet",
        "bathtub": "bathtub", "shower": "shower", "towel": "towel", "mirror": "mirror", "tv": "tv_monitor",
        "sofa": "sofa", "armchair": "chair", "dining table": "table", "bookshelf": "shelving",
        "treadmill": "gym_equipment", "exercise bike": "gym_equipment", "dumbbells": "gym_equipment",
    }.items():  # fmt: skip
        assert priors.OBJECTS[name].category == cat
    assert set(priors.ROOM_OBJECTS) <= set(ROOM_TYPES)
    for o in priors.OBJECTS.values():
        assert len(o.size) == 3 and all(0 < v < 5 for v in o.size)
