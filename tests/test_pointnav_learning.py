"""PointNav learning: demonstrations, padding/masking, and tiny end-to-end runs of BC, DAgger, PPO."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lingonav.agents.pointnav_models import BCPolicy, BCPolicyConfig, EncoderConfig, PolicyInputConfig, masked_nll, prepare_observations
from lingonav.evaluation.runner import evaluate
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.pointnav import sample_pointnav_episodes
from lingonav.training.bc import BCAgent, BCConfig, DAggerConfig, load_checkpoint, train_bc, train_dagger
from lingonav.training.collate import TrajectoryDataset, pad_collate
from lingonav.training.demos import DemoConfig, Trajectory, collect_demonstrations, load_demonstrations
from lingonav.world.house import generate_house

RES = 16


@pytest.fixture(scope="module")
def world():
    scene = generate_house(7, rooms=4)
    eps = sample_pointnav_episodes(scene, 8, seed=1)
    return {scene.id: scene}, eps


@pytest.fixture(scope="module")
def demos(world, tmp_path_factory):
    scenes, eps = world
    return collect_demonstrations(
        eps, scenes, tmp_path_factory.mktemp("demos"), DemoConfig(resolution=RES, num_slots=4, shard_size=3),
        show_progress=False,
    )


def tiny_policy_config(dropout: float = 0.3) -> BCPolicyConfig:
    return BCPolicyConfig(
        inputs=PolicyInputConfig(resolution=RES), encoder=EncoderConfig(widths=(8, 16), blocks=(1, 1), stem_width=8),
        embed=24, hidden=12, layers=3, dropout=dropout,
    )


def fake_trajectory(rng: np.random.Generator, length: int) -> Trajectory:
    return Trajectory(
        episode_id=f"t{length}",
        observations={
            "depth": rng.uniform(0, 5, (length, RES, RES, 1)).astype(np.float32),
            "pointgoal": rng.uniform(0, 3, (length, 2)).astype(np.float32),
        },
        expert_actions=rng.integers(0, 4, length),
        taken_actions=rng.integers(0, 4, length),
    )


def test_demonstrations_are_the_experts_and_cached(world, demos, tmp_path):
    scenes, eps = world
    assert demos.stats.episodes == len(eps) and demos.stats.kept == len(eps) and demos.stats.dropped_over_cap == 0
    assert len(list(demos.path.glob("shard_*.npz"))) == 3  # 8 trajectories, 3 per shard
    for t in demos.trajectories:
        assert t.success and t.expert_actions[-1] == 0 and np.all(t.expert_actions[:-1] != 0)
        assert np.array_equal(t.expert_actions, t.taken_actions)
        assert t.observations["depth"].shape == (len(t), RES, RES, 1)
    again = collect_demonstrations(eps, scenes, demos.path, DemoConfig(resolution=RES, num_slots=4, shard_size=3), show_progress=False)
    assert again.cached
    ids = sorted(t.episode_id for t in demos.trajectories)
    assert sorted(t.episode_id for t in again.trajectories) == ids
    a = {t.episode_id: t for t in again.trajectories}
    for t in demos.trajectories:
        assert np.array_equal(a[t.episode_id].expert_actions, t.expert_actions)
        # Depth goes to disk as float16.
        np.testing.assert_allclose(a[t.episode_id].observations["depth"], t.observations["depth"], rtol=1e-3, atol=1e-3)


def test_trajectories_over_the_cap_are_dropped_and_counted(world, demos, tmp_path):
    scenes, eps = world
    cap = int(np.median([len(t) for t in demos.trajectories]))
    longer = sum(len(t) > cap for t in demos.trajectories)
    assert 0 < longer < len(eps)
    capped = collect_demonstrations(eps, scenes, tmp_path, DemoConfig(resolution=RES, num_slots=4, max_steps=cap), show_progress=False)
    assert capped.stats.dropped_over_cap == longer
    assert capped.stats.kept == len(eps) - longer
    assert all(len(t) <= cap for t in capped.trajectories)
    assert load_demonstrations(tmp_path).stats.dropped_over_cap == longer


def test_pad_collate_pads_and_masks():
    rng = np.random.default_rng(0)
    items = [TrajectoryDataset([fake_trajectory(rng, n)])[0] for n in (3, 5, 1)]
    b = pad_collate(items)
    assert b["depth"].shape == (3, 5, RES, RES, 1)
    assert b["lengths"].tolist() == [3, 5, 1]
    assert b["mask"].tolist()[0] == [True, True, True, False, False]
    assert torch.all(b["actions"][0, 3:] == -1) and torch.all(b["actions"][2, 1:] == -1)
    assert torch.all(b["depth"][0, 3:] == 0) and torch.all(b["pointgoal"][2, 1:] == 0)
    assert b["prev_actions"][1, 0] == 6  # start token
    assert torch.equal(b["prev_actions"][1, 1:], items[1]["prev_actions"][1:])


def test_padded_batch_loss_equals_sequences_one_by_one():
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    trajs = [fake_trajectory(rng, n) for n in (7, 2, 5, 4)]
    policy = BCPolicy(tiny_policy_config()).eval()
    ds = TrajectoryDataset(trajs)

    def loss_of(items):
        b = pad_collate(items)
        x = prepare_observations({k: b[k].numpy() for k in ("depth", "pointgoal")}, policy.config.inputs)
        with torch.no_grad():
            logp = policy(x["image"], x["goal"], b["prev_actions"], b["lengths"])
        return masked_nll(logp, b["actions"])

    nll, correct, n = loss_of([ds[i] for i in range(len(ds))])
    singles = [loss_of([ds[i]]) for i in range(len(ds))]
    assert int(n) == sum(len(t) for t in trajs)
    assert float(nll) == pytest.approx(sum(float(s[0]) for s in singles), rel=1e-5)
    assert int(correct) == sum(int(s[1]) for s in singles)
    # The closed-loop step function gives the same log-probabilities as the sequence forward.
    t = ds[0]
    x = prepare_observations({k: t[k][:, None].numpy() for k in ("depth", "pointgoal")}, policy.config.inputs)
    state = policy.initial_state(1)
    b = pad_collate([t])
    xs = prepare_observations({k: b[k].numpy() for k in ("depth", "pointgoal")}, policy.config.inputs)
    with torch.no_grad():
        seq = policy(xs["image"], xs["goal"], b["prev_actions"], b["lengths"])[0]
        for k in range(len(t["actions"])):
            lp, state = policy.step(x["image"][k], x["goal"][k], t["prev_actions"][k : k + 1], state)
            torch.testing.assert_close(lp[0], seq[k], rtol=1e-4, atol=1e-5)


def test_padding_values_never_reach_the_model_in_training_mode():
    torch.manual_seed(0)
    rng = np.random.default_rng(2)
    ds = TrajectoryDataset([fake_trajectory(rng, n) for n in (6, 3)])
    policy = BCPolicy(tiny_policy_config(dropout=0.0)).train()  # BatchNorm uses batch statistics
    b = pad_collate([ds[0], ds[1]])
    outs = []
    for fill in (0.0, 1e3):
        depth = b["depth"].clone()
        depth[1, 3:] = fill
        x = prepare_observations({"depth": depth.numpy(), "pointgoal": b["pointgoal"].numpy()}, policy.config.inputs)
        outs.append(policy(x["image"], x["goal"], b["prev_actions"], b["lengths"]))
    torch.testing.assert_close(outs[0], outs[1])
    assert torch.all(outs[0][1, 3:] == 0)


def test_bc_dagger_end_to_end(world, demos, tmp_path):
    scenes, eps = world
    cfg = BCConfig(policy=tiny_policy_config(), epochs=2, batch_size=4)
    res = train_bc(demos.trajectories[:6], demos.trajectories[6:], cfg, tmp_path / "bc")
    assert len(res.history) == 2 and all(np.isfinite(r.train_loss) and 0 <= r.val_accuracy <= 1 for r in res.history)
    assert (tmp_path / "bc" / "log.csv").read_text().count("\n") == 3
    reloaded = load_checkpoint(tmp_path / "bc" / "checkpoint.pt")
    for a, b in zip(reloaded.state_dict().values(), res.policy.state_dict().values()):
        assert torch.equal(a, b)
    dcfg = DAggerConfig(bc=cfg, iterations=1, episodes_per_iteration=4, epochs_per_iteration=1,
                        rollout=DemoConfig(resolution=RES, num_slots=4, max_steps=30))
    dres = train_dagger(res.policy, demos.trajectories[:6], demos.trajectories[6:], eps, scenes, dcfg, tmp_path / "dagger")
    it = dres.iterations[0]
    assert it["beta"] == 0.5 and it["kept"] == 4 and it["aggregate_trajectories"] == 10
    # With beta = 0.5 about half the steps are the learner's; the labels are always the expert's.
    assert 0 < it["expert_steps"] < it["steps"]
    assert len(dres.history) == 1 and dres.history[0].phase == "dagger1"
    out = evaluate(BCAgent(dres.policy), "pointnav", eps[:4], scenes, batch_size=4,
                   visual=VisualConfig(sensors=("depth",), width=RES, height=RES))
    assert out.summary["spl"]["n"] == 4


def test_ppo_end_to_end(world, tmp_path):
    from lingonav.agents.pointnav_models import ActorCriticConfig
    from lingonav.training.ppo import PPOAgent, PPOConfig, train_ppo

    scenes, eps = world
    cfg = PPOConfig(
        policy=ActorCriticConfig(inputs=PolicyInputConfig(resolution=RES), encoder=EncoderConfig(widths=(8,), blocks=(1,), stem_width=8, norm="group"), embed=16, hidden=16),
        total_steps=4 * 16 * 2, num_envs=4, rollout_steps=16, minibatches=2, update_epochs=2, max_episode_steps=20,
    )
    before = None
    res = train_ppo(eps, scenes, cfg, tmp_path)
    assert len(res.history) == 2
    assert res.history[-1].env_steps == 128
    assert all(np.isfinite([r.policy_loss, r.value_loss, r.entropy]).all() for r in res.history)
    assert res.history[0].episodes > 0  # episodes end (STOP or the 20-step limit) and are counted
    assert (tmp_path / "log.csv").exists() and (tmp_path / "checkpoint.pt").exists()
    out = evaluate(PPOAgent(res.model), "pointnav", eps[:4], scenes, batch_size=4,
                   visual=VisualConfig(sensors=("depth",), width=RES, height=RES))
    assert out.summary["success"]["n"] == 4 and before is None


def test_ppo_blind_with_curriculum_and_sampled_eval(world, tmp_path):
    """GPS+compass only (no image, no rendering), the geodesic curriculum, and sampled evaluation."""
    from lingonav.agents.pointnav_models import ActorCriticConfig, RecurrentActorCritic
    from lingonav.training.ppo import PPOAgent, PPOConfig, train_ppo

    scenes, eps = world
    blind = PolicyInputConfig(sensors=(), resolution=RES)
    obs = prepare_observations({"pointgoal": np.ones((3, 2), dtype=np.float32)}, blind)
    assert obs["image"].shape == (3, 0, 1, 1) and obs["goal"].shape == (3, 3)
    cfg = PPOConfig(
        policy=ActorCriticConfig(inputs=blind, embed=16, hidden=16, stop_logit_init=-2.0),
        total_steps=4 * 16 * 2, num_envs=4, rollout_steps=16, minibatches=2, update_epochs=1, max_episode_steps=20,
        curriculum_fraction=0.5, curriculum_start_m=0.0,
    )
    assert RecurrentActorCritic(cfg.policy).encoder is None
    res = train_ppo(eps, scenes, cfg, tmp_path)
    assert res.history[-1].env_steps == 128 and all(np.isfinite(r.value_loss) for r in res.history)
    out = evaluate(PPOAgent(res.model, deterministic=False, seed=3), "pointnav", eps[:4], scenes, batch_size=4)
    assert out.summary["success"]["n"] == 4
