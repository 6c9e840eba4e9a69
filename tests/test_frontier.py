"""Frontier exploration on the estimated map, and the exploration pieces it shares with Active Neural SLAM."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from lingonav.agents.baselines import RandomAgent
from lingonav.agents.exploration import (
    CoverageConfig,
    coverage_curve,
    evaluate_exploration,
    frontier_clusters,
    frontier_mask,
    mark_visible,
    plan_path,
)
from lingonav.agents.frontier import FrontierAgent
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.loop import agent_actions, is_privileged, run_episodes
from lingonav.tasks.pointnav import PointNavConfig, sample_pointnav_episodes
from lingonav.tasks.registry import get_task, make_batch
from lingonav.world.house import generate_house
from lingonav.world.scene import FREE, WALL, Scene


def _room(n: int = 100) -> Scene:
    occ = np.full((n, n), FREE, dtype=np.uint8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = WALL
    return Scene("room", "house", 0.1, (0.0, 0.0), occ, np.zeros((n, n), dtype=np.int16))


def test_frontier_mask_and_small_clusters() -> None:
    explored = np.zeros((6, 6), dtype=bool)
    explored[:, :3] = True
    free = np.ones((6, 6), dtype=bool)
    free[0, 2] = False
    f = frontier_mask(explored, free)
    # column 2 borders the unexplored columns; its blocked cell is no frontier
    assert f[:, 2].tolist() == [False, True, True, True, True, True] and not f[:, :2].any() and not f[:, 3:].any()
    lone = np.zeros((6, 6), dtype=bool)
    lone[0, 0] = True
    lone[3:6, 4] = True
    kept = frontier_clusters(lone, 2)
    assert not kept[0, 0] and kept[3:6, 4].all()


def test_plan_path_is_shortest_and_falls_back_to_the_nearest_reached_cell() -> None:
    blocked = np.zeros((20, 20), dtype=bool)
    blocked[2:20, 10] = True  # a wall with a gap at rows 0-1
    cells, reached = plan_path(blocked, None, 0.1, (10, 5), (10, 15))
    assert reached and cells[0] == (10, 5) and cells[-1] == (10, 15)
    length = sum(math.dist(a, b) for a, b in zip(cells, cells[1:])) * 0.1
    # octile to (1, 9), straight through the gap (no corner cutting past the wall's end), octile on:
    # 2 * (4 sqrt 2 + 5) + 2 cells
    assert length == pytest.approx(0.1 * (2 * (4 * math.sqrt(2) + 5) + 2))
    blocked[:, 10] = True  # now cut off: the path ends beside the wall, nearest the goal
    cells, reached = plan_path(blocked, None, 0.1, (10, 5), (10, 15))
    assert not reached and cells[-1] == (10, 9)


def test_coverage_of_one_view_is_the_field_of_view_sector() -> None:
    scene = _room()
    cfg = CoverageConfig(vision_range=3.2, hfov_deg=90.0)
    one = coverage_curve(scene, [(5.0, 5.0, 0.0)], cfg)[-1]
    assert abs(one - math.pi * 3.2**2 / 4) < 0.15 * math.pi * 3.2**2 / 4
    spin = coverage_curve(scene, [(5.0, 5.0, k * math.pi / 2) for k in range(4)], cfg)
    assert np.all(np.diff(spin) >= 0) and abs(spin[-1] - math.pi * 3.2**2) < 0.1 * math.pi * 3.2**2
    # a wall occludes what lies behind it (the wall cell itself is seen)
    blk = scene.occupancy != FREE
    blk[60, 30:70] = True
    seen = mark_visible(blk, scene.origin, scene.resolution, (5.0, 5.0, 0.0), cfg)
    assert seen[60, 50] and not seen[65:, 45:55].any()


def test_frontier_agent_is_not_privileged() -> None:
    agent = FrontierAgent()
    assert not is_privileged(agent) and FrontierAgent.privileged == ()
    assert list(inspect.signature(FrontierAgent.act).parameters) == ["self", "observations"]
    with pytest.raises(ValueError, match="mode"):
        FrontierAgent(mode="objectnav")


def test_frontier_explores_more_than_random_deterministically() -> None:
    scene = generate_house(11, rooms=(4, 6))
    eps = get_task("pointnav").sample(scene, 1, seed=3, split="val_unseen")
    vis = VisualConfig(sensors=("depth",), width=96, height=96)
    cfg = PointNavConfig(max_steps=90)
    runs = []
    for _ in range(2):
        rec = evaluate_exploration(FrontierAgent(), eps, {scene.id: scene}, visual=vis, task_config=cfg, batch_size=1)
        runs.append(rec[0]["coverage_m2"])
    rand = evaluate_exploration(RandomAgent(seed=0, stop_prob=0.0), eps, {scene.id: scene}, visual=vis, task_config=cfg)
    assert runs[0] == runs[1]  # deterministic
    assert runs[0] > 1.3 * rand[0]["coverage_m2"], (runs, rand)
    assert rec[0]["steps"] == 90 and "pose_error_m" in rec[0]


def test_frontier_pointnav_reaches_a_near_goal_on_observations_only() -> None:
    scene = generate_house(103, rooms=(4, 6))
    cfg = PointNavConfig(max_geodesic=5.0, max_steps=200)
    ep = sample_pointnav_episodes(scene, 1, seed=4, config=cfg)[0]
    vis = VisualConfig(sensors=("depth",), width=96, height=96)
    batch = make_batch("pointnav", {scene.id: scene}, 1, visual=vis, config=cfg)

    def no_pose(*_a, **_k):
        raise AssertionError("the frontier agent read batch.pose")

    batch.pose = no_pose  # type: ignore[method-assign]
    agent = FrontierAgent(mode="goal")
    res = [r for _, _, r in run_episodes(batch, agent, [ep])]
    assert res[0]["metrics"]["success"] == 1.0, res[0]["metrics"]
    assert agent_actions(agent, batch.observe(), object()).shape == (1,)
