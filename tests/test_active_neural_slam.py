"""Active Neural SLAM: the mapper's geometry and learning, pose warping, the global policy's PPO, and
the agent on observations only."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from lingonav.agents.active_neural_slam import (
    ActiveNeuralSLAMAgent,
    ANSConfig,
    ANSModels,
    GlobalPolicy,
    NeuralMapper,
    PoseEstimator,
    ego_ground_truth,
    ego_projection,
    goal_of_action,
    mapper_probabilities,
    policy_input,
    warp_patch,
)
from lingonav.agents.exploration import compose, evaluate_exploration
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.loop import agent_actions, is_privileged, run_episodes
from lingonav.tasks.pointnav import PointNavConfig
from lingonav.tasks.registry import get_task, make_batch
from lingonav.training.active_neural_slam import (
    MacroExploration,
    Views,
    collect_views,
    pose_pairs,
    train_global_policy,
    train_mapper,
    train_pose_estimator,
)
from lingonav.world.house import generate_house

SMALL = ANSConfig(vision_range=1.6, mapper_width=8, mapper_epochs=3, mapper_batch=32, pose_epochs=2, pose_width=8,
                  collect_episode_steps=60, global_window=16, global_width=8)  # fmt: skip


class _NoBatch:
    def __getattr__(self, name: str):
        raise AssertionError(f"a non-privileged agent read batch.{name}")


@pytest.fixture(scope="module")
def views() -> tuple[Views, Views, dict]:
    train_scenes = {s.id: s for s in (generate_house(21, rooms=(4, 6)), generate_house(22, rooms=(4, 6)))}
    held_scene = generate_house(23, rooms=(4, 6))
    eps = [e for s in train_scenes.values() for e in get_task("pointnav").sample(s, 3, seed=0, split="train")]
    held_eps = get_task("pointnav").sample(held_scene, 3, seed=0, split="val_unseen")
    train = Views.concat([
        collect_views(eps, train_scenes, SMALL, noise=n, slots=4, steps=45, depth_resolution=48, seed=k)
        for k, n in enumerate(("clean", "noisy"))
    ])  # fmt: skip
    held = collect_views(held_eps, {held_scene.id: held_scene}, SMALL, noise="noisy", slots=3, steps=25, depth_resolution=48, seed=9)
    return train, held, {"scenes": train_scenes, "held": held_scene, "episodes": eps}


def test_shapes() -> None:
    v = SMALL.patch_rows
    assert v == 16
    assert ego_projection(np.full((32, 32, 1), 2.0, np.float32), SMALL).shape == (3, v, 2 * v)
    assert NeuralMapper(8)(torch.zeros(2, 3, v, 2 * v)).shape == (2, 2, v, 2 * v)
    assert PoseEstimator(8, v)(torch.zeros(2, 4, v, 2 * v), torch.zeros(2, 3)).shape == (2, 3)
    logits, value = GlobalPolicy(8)(torch.zeros(2, 3, 16, 16))
    assert logits.shape == (2, SMALL.goal_grid**2) and value.shape == (2,)


def test_projection_of_a_wall_ahead() -> None:
    cfg = ANSConfig()
    p = ego_projection(np.full((64, 64), 2.0, np.float32), cfg)  # a fronto-parallel wall 2 m ahead
    rows = np.flatnonzero(p[0].any(axis=1))
    assert rows.tolist() == [20]  # every obstacle point 2.0 m ahead: row floor(2.0 / 0.1)
    free_rows = np.flatnonzero(p[2].any(axis=1))
    assert free_rows.min() == 0 and free_rows.max() == 19  # free space up to half a cell short of the wall
    # the wall spans the field of view: +-2 m to the sides at 2 m
    cols = np.flatnonzero(p[0][20] > 0)
    assert cols.min() == cfg.patch_rows - 20 and cols.max() == cfg.patch_rows + 19


def test_ground_truth_patch_and_warp_realign(views) -> None:
    _, _, ctx = views
    scene = ctx["held"]
    cfg = ANSConfig()
    inter = {"warped": 0, "raw": 0}
    union = {"warped": 0, "raw": 0}
    for seed in range(4):
        ep = get_task("pointnav").sample(scene, 1, seed=seed, split="val_unseen")[0]
        p0 = (*ep.start_position, ep.start_heading)
        raw = ego_ground_truth(scene, p0, cfg)
        assert raw[1].any() and not (raw[0] & ~raw[1]).any()  # obstacles are seen cells
        for motion in ((0.0, 0.0, math.radians(30.0)), (0.25, 0.05, 0.1)):
            gt1 = ego_ground_truth(scene, compose(p0, motion), cfg)
            for key, prev in (("warped", warp_patch(raw.astype(np.float32), motion, cfg) > 0.5), ("raw", raw)):
                inter[key] += int((prev[0] & gt1[0]).sum())
                union[key] += int((prev[0] | gt1[0]).sum())
    # the warp brings the previous view's walls onto the current view's
    assert inter["warped"] / union["warped"] > 3 * inter["raw"] / union["raw"]
    assert inter["warped"] / union["warped"] > 0.2


def test_trained_mapper_beats_an_all_free_map_on_heldout_patches(views) -> None:
    train, held, _ = views
    model, report = train_mapper(train, held, SMALL)
    h = report["heldout"]
    assert h["neural"]["accuracy"] > h["all_free"]["accuracy"] + 0.3
    assert h["neural"]["explored_iou"] > h["all_free"]["explored_iou"]
    out = model(torch.from_numpy(train.projection[:2].astype(np.float32)))
    assert out.shape == (2, 2, SMALL.patch_rows, 2 * SMALL.patch_rows)


def test_pose_estimator_reports_against_dead_reckoning(views) -> None:
    train, held, _ = views
    model, _ = train_mapper(train, None, SMALL)
    pairs = pose_pairs(train, mapper_probabilities(model, train.projection), SMALL)
    hp = pose_pairs(held, mapper_probabilities(model, held.projection), SMALL)
    assert len(pairs["true"]) > 100 and pairs["x"].shape[1] == 4
    # under noisy actuation the nominal motion is wrong by centimetres: dead reckoning has error
    _, report = train_pose_estimator(pairs, hp, SMALL)
    row = report["heldout"]["noisy"]
    assert row["dead_reckoning"]["translation_m"] > 0.01
    assert {"learned", "dead_reckoning"} <= set(row)


def test_macro_exploration_and_one_ppo_update() -> None:
    scenes = [generate_house(21, rooms=(4, 6))]
    cfg = ANSConfig(global_window=16, global_width=8, episode_steps=40, global_every=10, ppo_updates=2, ppo_envs=2,
                    ppo_rollout=3, ppo_epochs=1, ppo_minibatches=1)  # fmt: skip
    env = MacroExploration(scenes, cfg, 2, seed=0)
    a0 = env.area.copy()
    obs = env.observe()
    assert obs.shape == (2, 3, 16, 16) and obs[:, 1].max() > 0
    rewards, done, _ = env.step(np.array([0, cfg.goal_grid**2 - 1]))
    assert np.all(rewards >= 0) and np.all(env.steps <= cfg.global_every) and np.all(env.area >= a0)
    policy, report = train_global_policy(scenes, cfg)
    assert len(report["curve"]) == 2 and isinstance(policy, GlobalPolicy)
    # a goal action is a cell of the agent-centred window
    gx, gy = goal_of_action(0, (0.0, 0.0), cfg)
    assert gx == gy == pytest.approx(-(cfg.global_window * cfg.global_cell) / 2 + cfg.global_window * cfg.global_cell / cfg.goal_grid / 2)
    crop = policy_input(np.zeros((5, 5)), np.ones((5, 5)), np.zeros((5, 5)), (0.0, 0.0), 0.1, (0.25, 0.25), cfg)
    assert crop.shape == (3, 16, 16) and 0 < crop[1].sum() < 16 * 16


def test_global_policy_trains_with_the_projects_one_ppo(monkeypatch) -> None:
    """train_global_policy calls lingonav.training.ppo's gae and clipped_objective (issue 16, item 8),
    once per update and once per minibatch, with ANSConfig's hyperparameters."""
    import lingonav.training.active_neural_slam as ans_training
    from lingonav.training import ppo

    calls = {"gae": [], "clip": []}

    def spy_gae(*a, **k):
        calls["gae"].append(k)
        return ppo.gae(*a, **k)

    def spy_clip(*a, **k):
        calls["clip"].append(k)
        return ppo.clipped_objective(*a, **k)

    monkeypatch.setattr(ans_training, "gae", spy_gae)
    monkeypatch.setattr(ans_training, "clipped_objective", spy_clip)
    cfg = ANSConfig(global_window=16, global_width=8, episode_steps=30, global_every=10, ppo_updates=2, ppo_envs=2,
                    ppo_rollout=2, ppo_epochs=2, ppo_minibatches=2, ppo_gamma=0.9, ppo_lambda=0.8, ppo_clip=0.3,
                    ppo_entropy=0.02, ppo_value=0.7)  # fmt: skip
    _, report = train_global_policy([generate_house(21, rooms=(4, 6))], cfg)
    assert calls["gae"] == [{"gamma": 0.9, "gae_lambda": 0.8}] * 2
    assert len(calls["clip"]) == 2 * 2 * 2  # updates x epochs x minibatches
    assert all(k == {"clip_coef": 0.3, "ent_coef": 0.02, "vf_coef": 0.7} for k in calls["clip"])
    row = report["curve"][-1]
    assert row["clip_fraction"] >= 0.0 and np.isfinite(row["approx_kl"]) and row["entropy"] > 0


@pytest.mark.parametrize("pose_source", ["learned", "dead_reckoning"])
def test_ans_agent_runs_on_observations_only(pose_source: str) -> None:
    torch.manual_seed(0)
    cfg = ANSConfig(vision_range=1.6, global_window=16, global_width=8)
    models = ANSModels(NeuralMapper(8), PoseEstimator(8, cfg.patch_rows), GlobalPolicy(8), cfg, pose_source)
    scene = generate_house(11, rooms=(4, 6))
    eps = get_task("pointnav").sample(scene, 2, seed=0, split="val_unseen")
    vis = VisualConfig(sensors=("depth",), width=48, height=48)
    agent = ActiveNeuralSLAMAgent(models, mode="goal")
    assert not is_privileged(agent) and ActiveNeuralSLAMAgent.privileged == ()
    assert list(inspect.signature(ActiveNeuralSLAMAgent.act).parameters) == ["self", "observations"]
    batch = make_batch("pointnav", {scene.id: scene}, 2, visual=vis, config=PointNavConfig(max_steps=25))

    def no_pose(*_a, **_k):
        raise AssertionError("the agent read batch.pose")

    batch.pose = no_pose  # type: ignore[method-assign]
    results = [r for _, _, r in run_episodes(batch, agent, eps)]
    assert len(results) == 2 and all(r is not None for r in results)
    assert agent_actions(agent, batch.observe(), _NoBatch()).shape == (2,)
    explorer = ActiveNeuralSLAMAgent(models, mode="explore", seed=1)
    recs = evaluate_exploration(explorer, eps[:1], {scene.id: scene}, visual=vis, task_config=PointNavConfig(max_steps=30))
    assert recs[0]["steps"] == 30 and recs[0]["coverage_m2"] > 0  # exploration never STOPs
    assert "pose_error_m" in recs[0] and "dead_reckoning_pose_error_m" in recs[0]
    assert explorer.slots[0].goals_chosen >= 2  # a long-term goal at least every global_every steps


@pytest.mark.slow  # ~60 s: the benchmark's --ans-only path at a toy size
def test_bench_ans_only_path(tmp_path) -> None:
    import argparse
    import json

    from lingonav.bench.pointnav import configure, run_bench

    p = argparse.ArgumentParser()
    configure(p)
    args = p.parse_args([
        "--out", str(tmp_path / "w"), "--results", str(tmp_path / "r"), "--houses", "4", "--episodes", "3", "--test-houses", "2", "--test-episodes", "1",
        "--classical-resolution", "48", "--eval-batch", "2", "--explore-steps", "20", "--explore-episodes", "2",
        "--ans-collect-steps", "10", "--ans-heldout-steps", "6", "--ans-mapper-epochs", "1", "--ans-pose-epochs", "1",
        "--ans-ppo-updates", "1", "--ans-only",
    ])  # fmt: skip
    run_bench(args)
    doc = json.loads((tmp_path / "r" / "pointnav_ans.json").read_text())
    assert "bc" not in doc and "data_size" not in doc
    for setting in ("clean", "noisy"):
        rows = doc["results"][setting]
        assert {"active_neural_slam", "frontier", "classical_estimated_pose"} <= set(rows)
        assert not rows["active_neural_slam"]["privileged"] and not rows["frontier"]["privileged"]
    table = doc["exploration"]["table"]
    assert set(table) == {"active_neural_slam", "active_neural_slam_random_goals", "frontier", "random"}
    assert all(row["coverage_m2"]["mean"] > 0 for row in table.values())
    assert doc["active_neural_slam"]["pose_source"] in ("learned", "scan_match")
    assert {f["verdict"] for f in doc["findings"]} <= {"holds", "reversed", "undecided"}
    assert "Exploration" in (tmp_path / "r" / "pointnav_ans.md").read_text()
