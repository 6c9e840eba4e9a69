"""D* Lite against A*: equal on a static map, still optimal after obstacles appear."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lingonav.agents.dstar_lite import INF, CostGrid, DStarLite, astar


def random_map(seed: int, shape=(30, 40), density=0.25) -> np.ndarray:
    rng = np.random.default_rng(seed)
    blocked = rng.random(shape) < density
    blocked[0, 0] = blocked[-1, -1] = False
    return blocked


def test_astar_known_costs():
    grid = CostGrid(np.zeros((5, 5), bool), resolution=0.5)
    path, cost = astar(grid, (0, 0), (4, 4))
    assert cost == pytest.approx(4 * math.sqrt(2) * 0.5)
    assert path[0] == (0, 0) and path[-1] == (4, 4) and len(path) == 5
    # A wall with one gap: the only way round goes through (2, 4).
    blocked = np.zeros((5, 5), bool)
    blocked[2, :4] = True
    path, cost = astar(CostGrid(blocked), (0, 0), (4, 0))
    assert (2, 4) in path
    # No corner cutting: (1,1)->(2,2)... requires the orthogonal cells open.
    b = np.zeros((2, 2), bool)
    b[0, 1] = b[1, 0] = True
    assert astar(CostGrid(b), (0, 0), (1, 1)) == ([], INF)


def test_equals_astar_on_a_unique_path_maze():
    # A serpentine corridor one cell wide: exactly one shortest path.
    blocked = np.ones((9, 9), bool)
    blocked[1, 1:8] = False
    blocked[2, 7] = False
    blocked[3, 1:8] = False
    blocked[4, 1] = False
    blocked[5, 1:8] = False
    grid = CostGrid(blocked)
    a_path, a_cost = astar(grid, (1, 1), (5, 7))
    d = DStarLite(CostGrid(blocked), (1, 1), (5, 7))
    assert d.path() == a_path
    assert d.cost == pytest.approx(a_cost)


@pytest.mark.parametrize("seed", range(8))
def test_static_map_cost_equals_astar(seed):
    blocked = random_map(seed)
    weights = 1.0 + 2.0 * np.random.default_rng(100 + seed).random(blocked.shape)
    start, goal = (0, 0), (blocked.shape[0] - 1, blocked.shape[1] - 1)
    a_path, a_cost = astar(CostGrid(blocked, weights), start, goal)
    grid = CostGrid(blocked, weights)
    d = DStarLite(grid, start, goal)
    path = d.path()
    if a_cost == INF:
        assert path == [] and d.cost == INF
        return
    assert d.cost == pytest.approx(a_cost, abs=1e-9)
    assert path[0] == start and path[-1] == goal
    assert grid.path_cost(path) == pytest.approx(a_cost, abs=1e-9)


@pytest.mark.parametrize("seed", range(8))
def test_stays_optimal_as_obstacles_appear_and_the_robot_moves(seed):
    rng = np.random.default_rng(seed)
    blocked = random_map(seed, density=0.15)
    blocked[0, :] = False  # a route exists at the start (obstacles added later may cut it)
    blocked[:, -1] = False
    start, goal = (0, 0), (blocked.shape[0] - 1, blocked.shape[1] - 1)
    d = DStarLite(CostGrid(blocked), start, goal)
    path = d.path()
    first_expansions = d.expansions
    repairs = []
    for _ in range(6):
        if len(path) < 3:
            break
        # Walk two cells along the plan, then new obstacles appear (some on the plan ahead).
        here = path[2]
        d.move_start(here)
        ahead = path[3:8]
        new = [ahead[int(rng.integers(len(ahead)))]] if ahead else []
        new += [tuple(int(v) for v in rng.integers(0, blocked.shape)) for _ in range(15)]
        new = [c for c in new if c != here and c != goal]
        before = d.expansions
        for c in new:
            blocked[c] = True
        d.update_cells(new, blocked=[True] * len(new))
        path = d.path()
        repairs.append(d.expansions - before)
        fresh_path, fresh_cost = astar(CostGrid(blocked), here, goal)
        if fresh_cost == INF:
            assert path == []
            break
        assert d.cost == pytest.approx(fresh_cost, abs=1e-9)
        assert CostGrid(blocked).path_cost(path) == pytest.approx(fresh_cost, abs=1e-9)
        assert path[0] == here and path[-1] == goal
    # Obstacles can also disappear (a mapping error corrected): still optimal.
    if path:
        here = path[0]
        freed = [tuple(c) for c in np.argwhere(blocked)[:20]]
        freed = [c for c in freed if c != here]
        for c in freed:
            blocked[c] = False
        d.update_cells(freed, blocked=[False] * len(freed))
        path = d.path()
        _, fresh_cost = astar(CostGrid(blocked), here, goal)
        assert d.cost == pytest.approx(fresh_cost, abs=1e-9)
    assert first_expansions > 0 and repairs


def test_repairs_expand_fewer_vertices_than_the_first_search():
    blocked = np.zeros((60, 60), bool)
    blocked[10:50, 30] = True
    d = DStarLite(CostGrid(blocked), (30, 5), (30, 55))
    path = d.path()
    first = d.expansions
    # A small obstacle far behind the robot changes nothing it needs: a cheap repair.
    d.move_start(path[3])
    before = d.expansions
    d.update_cells([(5, 5)], blocked=[True])
    d.path()
    assert d.expansions - before < first / 4


def test_weight_changes_are_repaired():
    blocked = np.zeros((20, 20), bool)
    weights = np.ones((20, 20))
    d = DStarLite(CostGrid(blocked, weights), (0, 10), (19, 10))
    d.path()
    band = [(10, c) for c in range(0, 15)]
    weights[10, :15] = 5.0
    d.update_cells(band, weights=[5.0] * len(band))
    d.path()
    _, fresh = astar(CostGrid(blocked, weights), (0, 10), (19, 10))
    assert d.cost == pytest.approx(fresh, abs=1e-9)


def test_depth_points_land_on_obstacles_and_the_classical_agent_reaches_goals():
    from lingonav.agents.classical import ClassicalAgent, ClassicalConfig, depth_to_points
    from lingonav.evaluation.runner import evaluate
    from lingonav.sim.render import RenderConfig, Renderer
    from lingonav.tasks.batch import VisualConfig
    from lingonav.tasks.pointnav import sample_pointnav_episodes
    from lingonav.world.house import generate_house
    from lingonav.world.scene import FREE

    scene = generate_house(3, rooms=4)
    eps = sample_pointnav_episodes(scene, 6, seed=2)
    vis = VisualConfig(sensors=("depth",), width=48, height=48)
    r = Renderer(scene, RenderConfig(width=48, height=48, outputs=("depth",), camera_height=vis.camera_height))
    e = eps[0]
    depth = r.render(np.array([e.start_position]), np.array([e.start_heading]), np.zeros(1))["depth"][0]
    pts = depth_to_points(depth, *e.start_position, e.start_heading, vis.hfov_deg, vis.camera_height, 6.0, 0.1, 2.2)
    assert len(pts) > 100
    rr, cc = scene.world_to_cell(pts[:, 0], pts[:, 1])
    on_obstacle = scene.occupancy[rr, cc] != FREE
    assert on_obstacle.mean() > 0.97  # a point lands in a wall or object cell, not in front of it
    res = evaluate(ClassicalAgent(ClassicalConfig()), "pointnav", eps, {scene.id: scene}, batch_size=3, visual=vis)
    assert res.summary["success"]["mean"] >= 5 / 6
    assert res.summary["spl"]["mean"] > 0.7
