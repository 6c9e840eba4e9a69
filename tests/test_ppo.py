"""The one PPO: its GAE and clipped objective against their definitions, and both trainers
(PointNav, RoomNav) rolling out through the one episode loop with the same learner."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest
import torch

from lingonav.agents.pointnav_models import ActorCriticConfig, PolicyInputConfig
from lingonav.tasks.pointnav import PointNavBatch, sample_pointnav_episodes
from lingonav.training import ppo as P
from lingonav.training.distributed import params_fingerprint
from lingonav.world.house import generate_house


# --- GAE and the clipped objective -----------------------------------------------------------
def _gae_by_definition(r, v, d, v_next, gamma, lam):
    """A_t = sum_l (gamma lambda)^l delta_{t+l}, the sum stopping at the step that ends the episode."""
    t_len, n = r.shape
    values = np.vstack([v, v_next[None]])
    delta = r + gamma * values[1:] * (1 - d) - v
    adv = np.zeros_like(r)
    for e in range(n):
        for t in range(t_len):
            total, w = 0.0, 1.0
            for u in range(t, t_len):
                total += w * delta[u, e]
                if d[u, e]:
                    break
                w *= gamma * lam
            adv[t, e] = total
    return adv


def test_gae_matches_its_definition() -> None:
    rng = np.random.default_rng(0)
    r = rng.normal(size=(9, 4)).astype(np.float32)
    v = rng.normal(size=(9, 4)).astype(np.float32)
    d = (rng.random((9, 4)) < 0.25).astype(np.float32)
    v_next = rng.normal(size=4).astype(np.float32)
    adv, ret = P.gae(torch.from_numpy(r), torch.from_numpy(v), torch.from_numpy(d), torch.from_numpy(v_next), gamma=0.9, gae_lambda=0.8)
    np.testing.assert_allclose(adv.numpy(), _gae_by_definition(r, v, d, v_next, 0.9, 0.8), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ret.numpy(), adv.numpy() + v, rtol=1e-6)
    # By hand: one env, two steps, the first ends its episode (no bootstrap across it).
    adv, _ = P.gae(torch.tensor([[1.0], [2.0]]), torch.tensor([[0.5], [0.25]]), torch.tensor([[1.0], [0.0]]), torch.tensor([4.0]),
                   gamma=0.5, gae_lambda=0.5)  # fmt: skip
    assert adv[:, 0].tolist() == pytest.approx([1.0 - 0.5, 2.0 + 0.5 * 4.0 - 0.25])


def test_clipped_objective_by_hand() -> None:
    new_logp = torch.full((2,), math.log(1.5), requires_grad=True)
    adv = torch.tensor([1.0, -1.0])  # normalised: +-1/sqrt(2)
    out = P.clipped_objective(new_logp, torch.zeros(2), adv, torch.tensor([1.0, 0.0]), torch.tensor([0.0, 0.0]), torch.tensor([0.5, 0.5]),
                              clip_coef=0.2, ent_coef=0.1, vf_coef=0.5)  # fmt: skip
    a = 1 / math.sqrt(2)
    pg = (-a * 1.2 + a * 1.5) / 2  # positive advantage: clipped at 1.2; negative: the unclipped ratio is the max
    assert out.policy_loss == pytest.approx(pg, rel=1e-5)
    assert out.value_loss == pytest.approx(0.25) and out.entropy == pytest.approx(0.5)
    assert out.clip_fraction == 1.0 and out.approx_kl == pytest.approx(0.5 - math.log(1.5), rel=1e-5)
    assert float(out.loss.detach()) == pytest.approx(pg - 0.1 * 0.5 + 0.5 * 0.25, rel=1e-5)
    out.loss.backward()
    assert new_logp.grad[0] == 0.0 and new_logp.grad[1] != 0.0  # the clipped sample passes no gradient
    only_v = P.clipped_objective(new_logp, torch.zeros(2), adv, torch.tensor([1.0, 0.0]), torch.zeros(2), torch.ones(2),
                                 clip_coef=0.2, ent_coef=0.1, vf_coef=0.5, value_only=True)  # fmt: skip
    assert float(only_v.loss.detach()) == pytest.approx(0.5 * 0.25)


# --- the PointNav trainer through the episode loop -----------------------------------------------
@pytest.fixture(scope="module")
def world():
    scene = generate_house(7, rooms=4)
    return {scene.id: scene}, sample_pointnav_episodes(scene, 8, seed=1)


def _blind(**kw) -> P.PPOConfig:
    base = {"policy": ActorCriticConfig(inputs=PolicyInputConfig(sensors=()), embed=16, hidden=16), "total_steps": 4 * 8 * 3,
            "num_envs": 4, "rollout_steps": 8, "minibatches": 2, "update_epochs": 2, "max_episode_steps": 10, "device": "cpu"}
    return P.PPOConfig(**{**base, **kw})


def test_rollouts_span_episodes_and_stop_after_the_last_update(world, monkeypatch) -> None:
    scenes, eps = world
    steps, rollouts = [], []
    real_step = PointNavBatch.step

    def step(self, actions, *a, **k):
        steps.append(1)
        return real_step(self, actions, *a, **k)

    real_learn = P.RecurrentPPOLearner.learn

    def learn(self, x):
        rollouts.append({k: self.buffers[k].clone() for k in ("starts", "dones")})
        real_learn(self, x)

    monkeypatch.setattr(PointNavBatch, "step", step)
    monkeypatch.setattr(P.RecurrentPPOLearner, "learn", learn)
    cfg = _blind()
    res = P.train_ppo(eps, scenes, cfg, None)
    assert [r.update for r in res.history] == [1, 2, 3] and [r.env_steps for r in res.history] == [32, 64, 96]
    assert len(steps) == 3 * cfg.rollout_steps  # no step is taken after the last update
    assert rollouts[0]["starts"][0].tolist() == [1.0] * 4  # every slot starts an episode
    for ro in rollouts:  # a step that ends an episode makes the next step a start, inside a rollout
        torch.testing.assert_close(ro["starts"][1:], ro["dones"][:-1])
    # Episodes end (10-step cap) inside rollouts and across their boundaries.
    assert sum(float(ro["dones"].sum()) for ro in rollouts) >= 8 and sum(r.episodes for r in res.history) >= 8
    assert any(float(ro["starts"][0].sum()) < 4 for ro in rollouts[1:])  # some episode runs on into the next rollout


def test_same_seed_same_run(world) -> None:
    scenes, eps = world

    def run(seed: int):
        res = P.train_ppo(eps, scenes, _blind(seed=seed), None)
        return [{k: v for k, v in asdict(r).items() if k != "fps"} for r in res.history], params_fingerprint(res.model)

    (h1, w1), (h2, w2), (h3, w3) = run(0), run(0), run(1)
    assert repr(h1) == repr(h2) and torch.equal(w1, w2)
    assert repr(h1) != repr(h3) and not torch.equal(w1, w3)


def test_the_curriculum_draws_by_the_steps_taken_when_a_slot_frees(world, monkeypatch) -> None:
    scenes, eps = world
    cfg = _blind(total_steps=4 * 8 * 4, curriculum_fraction=0.5, curriculum_start_m=0.0)
    geodesic = sorted(float(e.geodesic_distance) for e in eps)
    taken = [0]
    draws: list[tuple[int, float]] = []
    real_step, real_load = PointNavBatch.step, PointNavBatch.load

    def step(self, actions, *a, **k):
        taken[0] += self.num_slots
        return real_step(self, actions, *a, **k)

    def load(self, slot, episode):
        draws.append((taken[0], float(episode.geodesic_distance)))
        return real_load(self, slot, episode)

    monkeypatch.setattr(PointNavBatch, "step", step)
    monkeypatch.setattr(PointNavBatch, "load", load)
    P.train_ppo(eps, scenes, cfg, None)
    limit_steps = cfg.curriculum_fraction * cfg.total_steps
    assert draws[:4] == [(0, geodesic[0])] * 4  # the limit starts at 0 m: the shortest episode only
    for at, g in draws:
        if at < limit_steps:
            limit = cfg.curriculum_start_m + at / limit_steps * (geodesic[-1] - cfg.curriculum_start_m)
            assert g <= max(limit, geodesic[0]) + 1e-9, (at, g, limit)
    assert len({at for at, _ in draws}) > 2  # drawn as slots free, not up front


# --- the RoomNav trainer: the same learner, GAE and loop ------------------------------------------
def test_roomnav_ppo_is_the_one_ppo(monkeypatch) -> None:
    from lingonav.agents.roomnav_models import RoomNavModelConfig, RoomNavNavigator
    from lingonav.agents.visual_encoder import (
        FrozenVisualEncoder,
        PanoramaFeaturizer,
        RoomObjectCNN,
        VisualEncoderConfig,
    )
    from lingonav.tasks.roomnav import (
        RoomNavBatch,
        RoomNavConfig,
        sample_roomnav_episodes,
    )
    from lingonav.training import roomnav_trainer as RT

    enc = VisualEncoderConfig(resolution=16, channels=(8,), feature_dim=8)
    task = RoomNavConfig(max_steps=10)
    torch.manual_seed(0)
    house = generate_house(1, rooms=(4, 5))
    eps = sample_roomnav_episodes(house, 3, seed=1, config=task)
    feat = PanoramaFeaturizer(FrozenVisualEncoder(RoomObjectCNN(enc)), enc)
    model = RoomNavNavigator(RoomNavModelConfig(feature_dim=feat.dim, hidden=8, visual_dim=8, room_embed=4))
    calls, steps = [], []
    real_gae, real_step = P.gae, RoomNavBatch.step

    def gae(*a, **k):
        calls.append(k)
        return real_gae(*a, **k)

    def step(self, actions, *a, **k):
        steps.append(1)
        return real_step(self, actions, *a, **k)

    monkeypatch.setattr(P, "gae", gae)
    monkeypatch.setattr(RoomNavBatch, "step", step)
    cfg = RT.PPOConfig(total_steps=2 * 3 * 6, num_envs=3, rollout_steps=6, gamma=0.9, gae_lambda=0.7, value_warmup=1)
    logs = RT.train_ppo(model, feat, eps, {house.id: house}, cfg, task_config=task)
    assert issubclass(RT.RoomNavLearner, P.RecurrentPPOLearner)
    assert calls == [{"gamma": 0.9, "gae_lambda": 0.7}] * 2  # the one GAE, once per update, with the trainer's settings
    assert len(steps) == 2 * 6 and [g.update for g in logs] == [0, 1] and logs[-1].env_steps == 36
    assert sum(g.episodes for g in logs) >= 3  # 10-step cap: episodes end and slots refill within the rollouts
    assert all(np.isfinite([g.value_loss, g.entropy]).all() for g in logs)
