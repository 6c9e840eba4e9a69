"""Tests of geodesic distance fields on generated houses."""

from __future__ import annotations

import numpy as np
import pytest

from lingonav.world.geodesic import distance_field, snap_to_traversable, traversable_mask
from lingonav.world.house import generate_house
from lingonav.world.scene import FREE, OUTSIDE, WALL, Scene


@pytest.fixture(scope="module")
def houses() -> list[Scene]:
    return [generate_house(seed, rooms=n, navgraph=False) for seed, n in ((0, 5), (1, 8), (2, 12))]


def _cell_centres(scene: Scene, mask: np.ndarray) -> np.ndarray:
    rr, cc = np.nonzero(mask)
    x, y = scene.cell_to_world(rr, cc)
    return np.stack([x, y], axis=1)


@pytest.mark.parametrize("radius", [0.0, 0.1, 0.18])
def test_geodesic_never_shorter_than_straight_line(houses, radius):
    for sc in houses:
        door = sc.doors[len(sc.doors) // 2]
        field = distance_field(sc, [door.center], radius)
        assert field.goal_mask.sum() == 1
        goal = _cell_centres(sc, field.goal_mask)[0]
        reach = field.reachable
        pts = _cell_centres(sc, reach)
        euclid = np.linalg.norm(pts - goal, axis=1)
        geo = field.distance[reach]
        assert (geo >= euclid - 1e-9).all()
        # ... and not absurdly longer: 8-connected paths are within ~8% of the line in open
        # space, so somewhere the ratio is close to 1.
        assert np.min(geo[euclid > 1.0] / euclid[euclid > 1.0]) < 1.09
        assert field.distance[field.goal_mask][0] == 0.0


def test_unreachable_cells_are_inf_and_flagged_never_nan(houses):
    sc = houses[1]
    field = distance_field(sc, sc.room_ids == 0, 0.18)
    assert not np.isnan(field.distance).any()
    assert np.array_equal(field.reachable, np.isfinite(field.distance))
    mask = traversable_mask(sc, 0.18)
    assert np.isinf(field.distance[~mask]).all()
    assert np.isinf(field.distance[sc.occupancy == WALL]).all()
    assert np.isinf(field.distance[sc.occupancy == OUTSIDE]).all()
    # Every standable cell of this connected house is reachable.
    assert field.reachable[mask].all()


def test_sealed_room_is_unreachable(houses):
    sc0 = houses[1]
    # Close every door of one room that has only one door: that room is cut off.
    counts = {r.id: 0 for r in sc0.rooms}
    for d in sc0.doors:
        for k in d.rooms:
            counts[k] += 1
    sealed = next(k for k, v in counts.items() if v == 1)
    occ = sc0.occupancy.copy()
    room_ids = sc0.room_ids.copy()
    for d in sc0.doors:
        if sealed in d.rooms:
            t = np.linspace(0, 1, 50)
            xs, ys = d.p0[0] + t * (d.p1[0] - d.p0[0]), d.p0[1] + t * (d.p1[1] - d.p0[1])
            r, c = sc0.world_to_cell(xs, ys)
            occ[r, c] = WALL
            room_ids[r, c] = -1
    sc = Scene(sc0.id, "house", sc0.resolution, sc0.origin, occ, room_ids, rooms=sc0.rooms)
    field = distance_field(sc, sc.room_ids == (0 if sealed != 0 else 1), 0.1)
    inside = sc.room_ids == sealed
    assert np.isinf(field.distance[inside]).all() and not field.reachable[inside].any()
    assert not np.isnan(field.distance).any()
    others = (sc.room_ids >= 0) & ~inside & traversable_mask(sc, 0.1)
    assert field.reachable[others].all()
    # A goal inside the sealed room: everything outside it is unreachable.
    field2 = distance_field(sc, inside, 0.1)
    assert not field2.reachable[others].any() and field2.reachable[inside & traversable_mask(sc, 0.1)].all()


def test_multi_goal_field_is_min_of_single_room_fields(houses):
    for sc in houses:
        bedrooms = sc.rooms_of_type("bedroom")
        assert len(bedrooms) >= 1
        goal = np.isin(sc.room_ids, [r.id for r in bedrooms])
        multi = distance_field(sc, goal, 0.1)
        singles = np.stack([distance_field(sc, sc.room_ids == r.id, 0.1).distance for r in bedrooms])
        assert np.array_equal(multi.distance, singles.min(axis=0))
        # Goal cells themselves are at distance 0.
        assert (multi.distance[multi.goal_mask] == 0).all()


@pytest.mark.parametrize("radius", [0.05, 0.1, 0.18, 0.25])
def test_radius_is_honoured(houses, radius):
    sc = houses[0]
    mask = traversable_mask(sc, radius)
    blocked = _cell_centres(sc, sc.occupancy != FREE)
    rng = np.random.default_rng(1)
    for sel, expect_clear in ((mask, True), ((sc.occupancy == FREE) & ~mask, False)):
        pts = _cell_centres(sc, sel)
        pts = pts[rng.choice(len(pts), size=min(300, len(pts)), replace=False)]
        # Distance from each cell centre to the boundary of the nearest blocked cell (a square
        # of side res around its centre), by brute force.
        half = sc.resolution / 2
        dx = np.maximum(np.abs(pts[:, None, 0] - blocked[None, :, 0]) - half, 0)
        dy = np.maximum(np.abs(pts[:, None, 1] - blocked[None, :, 1]) - half, 0)
        near = np.sqrt(dx**2 + dy**2).min(axis=1)
        if expect_clear:
            # The mask's rule (centre distance minus half a cell) is the conservative bound.
            assert (near >= radius - 1e-9).all()
        else:
            assert (near < radius + half * np.sqrt(2) + 1e-9).all()
    # The field only covers traversable cells: nothing within the radius of a wall.
    field = distance_field(sc, sc.room_ids == 0, radius)
    assert not field.reachable[~mask].any()
    if radius > sc.resolution / 2:  # up to half a cell every free cell keeps its clearance
        assert mask.sum() < traversable_mask(sc, 0.0).sum()
    else:
        assert np.array_equal(mask, sc.occupancy == FREE)


def test_snap_and_point_goals(houses):
    sc = houses[0]
    # A point inside a wall snaps to the nearest traversable cell.
    wall_r, wall_c = np.argwhere(sc.occupancy == WALL)[len(np.argwhere(sc.occupancy == WALL)) // 2]
    x, y = sc.cell_to_world(wall_r, wall_c)
    r, c = snap_to_traversable(sc, float(x), float(y), 0.1)
    assert traversable_mask(sc, 0.1)[r, c]
    unsnapped = distance_field(sc, [(float(x), float(y))], 0.1, snap=False)
    assert not unsnapped.reachable.any() and np.isinf(unsnapped.distance).all()
    snapped = distance_field(sc, [(float(x), float(y))], 0.1)
    assert snapped.reachable.any()
    assert snapped.at(*sc.cell_to_world(r, c)) == 0.0
    assert np.isinf(snapped.at(-100.0, -100.0))


def test_field_is_scipys_undirected_dijkstra_bit_for_bit(houses):
    """distance_field runs the directed search on the symmetric grid graph (issue #21: half
    the cost); the distances are exactly SciPy's undirected ones, multi-source included."""
    from scipy.sparse.csgraph import dijkstra

    from lingonav.world.geodesic import grid_graph

    for sc in houses:
        mask = traversable_mask(sc, 0.18)
        graph = grid_graph(mask, sc.resolution)
        for goals in ([sc.doors[0].center], [sc.doors[-1].center, sc.rooms[0].center]):
            field = distance_field(sc, goals, 0.18)
            ref = dijkstra(graph, directed=False, indices=np.flatnonzero(field.goal_mask), min_only=True).reshape(mask.shape)
            ref[~mask] = np.inf
            assert np.array_equal(field.distance, ref)


def _descent_reference(field, start):
    """The route rule written with arrays: the 8-neighbour of least distance (np.argmin's
    first minimum in row-major neighbour order), while it is strictly lower."""
    d = field.distance
    h, w = d.shape
    steps = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])
    r, c = start
    path = [(r, c)]
    while np.isfinite(d[r, c]) and d[r, c] > 0:
        rr, cc = r + steps[:, 0], c + steps[:, 1]
        ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        vals = np.full(8, np.inf)
        vals[ok] = d[rr[ok], cc[ok]]
        k = int(np.argmin(vals))
        if not vals[k] < d[r, c]:
            break
        r, c = int(rr[k]), int(cc[k])
        path.append((r, c))
    return path


def test_descent_path_follows_the_least_neighbour_rule(houses):
    from lingonav.world.geodesic import descent_path

    rng = np.random.default_rng(0)
    for sc in houses:
        field = distance_field(sc, [sc.doors[0].center], 0.18)
        cells = np.argwhere(field.reachable)
        for r, c in cells[rng.integers(len(cells), size=20)]:
            path = descent_path(field, (int(r), int(c)))
            assert path == _descent_reference(field, (int(r), int(c)))
            assert field.distance[path[-1]] == 0.0 and all(isinstance(v, int) for p in path for v in p)
            assert descent_path(field, (int(r), int(c)), max_cells=3) == path[:4]
        blocked = tuple(int(v) for v in np.argwhere(~field.reachable)[0])
        assert descent_path(field, blocked) == [blocked]
