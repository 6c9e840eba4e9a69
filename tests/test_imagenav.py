"""ImageNav: the goal is the view from the goal pose; STOP within 1 m succeeds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import lingonav.envs  # noqa: F401
from lingonav.sim.render import RenderConfig, Renderer
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.imagenav import ImageNavBatch, ImageNavEpisode, sample_imagenav_episodes
from lingonav.world.house import generate_house


def test_goal_image_is_the_view_from_the_goal_pose() -> None:
    scene = generate_house(5, rooms=(4, 6))
    eps = sample_imagenav_episodes(scene, 3, seed=2)
    assert all(isinstance(e, ImageNavEpisode) for e in eps)
    visual = VisualConfig(sensors=("rgb",), width=24, height=24)
    batch = ImageNavBatch({scene.id: scene}, 3, visual=visual)
    for k, e in enumerate(eps):
        batch.load(k, e)
    obs = batch.observe()
    assert obs["imagegoal"].shape == (3, 24, 24, 3) and obs["imagegoal"].dtype == np.uint8
    r = Renderer(scene, RenderConfig(width=24, height=24, hfov_deg=visual.hfov_deg, camera_height=visual.camera_height, outputs=("rgb",)))
    for k, e in enumerate(eps):
        want = r.render(np.array([e.goal_position]), np.array([e.goal_heading]), np.zeros(1))["rgb"][0]
        np.testing.assert_array_equal(obs["imagegoal"][k], want)
    # Different goals give different pictures, and the picture does not change as the agent moves.
    assert not np.array_equal(obs["imagegoal"][0], obs["imagegoal"][1])
    batch.step(np.full(3, 1))
    np.testing.assert_array_equal(batch.observe()["imagegoal"], obs["imagegoal"])
    assert "pointgoal" not in obs  # no GPS+compass


def test_success_within_one_metre() -> None:
    scene = generate_house(5, rooms=(4, 6))
    ep = sample_imagenav_episodes(scene, 1, seed=4)[0]
    batch = ImageNavBatch({scene.id: scene}, 1)
    assert batch.config.success_distance == 1.0
    batch.load(0, ep)
    while not batch.done[0]:
        batch.step(batch.expert_actions())
    res = batch.result(0)
    assert res["metrics"]["success"] == 1.0
    assert res["metrics"]["distance_to_goal"] < 1.0
    # STOP at the start (geodesic >= min_geodesic = 1 m away) fails.
    batch.load(0, ep)
    batch.step(np.zeros(1, dtype=np.int64))
    assert batch.result(0)["metrics"]["success"] == 0.0


def test_env_id() -> None:
    env = gym.make("lingonav/ImageNav-v0", houses=1, episodes_per_house=2, rooms=(4, 5), resolution=16, sensors=("rgb",))
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"imagegoal", "rgb"} and obs["imagegoal"].shape == (16, 16, 3)
    assert env.observation_space.contains(obs)
