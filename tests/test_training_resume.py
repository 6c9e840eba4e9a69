"""Trainer ergonomics: --device, resumable checkpoints, TensorBoard logs and the ``lingonav train`` CLI."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from lingonav.agents.pointnav_models import ActorCriticConfig, BCPolicyConfig, EncoderConfig, PolicyInputConfig
from lingonav.errors import OptionError
from lingonav.tasks.pointnav import sample_pointnav_episodes
from lingonav.training.bc import BCConfig, train_bc
from lingonav.training.demos import DemoConfig, collect_demonstrations
from lingonav.training.device import process_group_backend, resolve_device
from lingonav.training.ppo import PPOConfig, train_ppo
from lingonav.world.house import generate_house

RES = 16


@pytest.fixture(scope="module")
def world():
    scene = generate_house(7, rooms=4)
    return {scene.id: scene}, sample_pointnav_episodes(scene, 8, seed=1)


@pytest.fixture(scope="module")
def demos(world, tmp_path_factory):
    scenes, eps = world
    return collect_demonstrations(eps, scenes, tmp_path_factory.mktemp("demos"), DemoConfig(resolution=RES, num_slots=4),
                                  show_progress=False).trajectories


def bc_config(epochs: int = 3) -> BCConfig:
    policy = BCPolicyConfig(inputs=PolicyInputConfig(resolution=RES),
                            encoder=EncoderConfig(widths=(8, 16), blocks=(1, 1), stem_width=8), embed=24, hidden=12)
    return BCConfig(policy=policy, epochs=epochs, batch_size=3, device="cpu")


def ppo_config() -> PPOConfig:
    policy = ActorCriticConfig(inputs=PolicyInputConfig(resolution=RES),
                               encoder=EncoderConfig(widths=(8,), blocks=(1,), stem_width=8, norm="group"), embed=16, hidden=16)
    return PPOConfig(policy=policy, total_steps=4 * 16 * 4, num_envs=4, rollout_steps=16, minibatches=2, update_epochs=1,
                     max_episode_steps=20, checkpoint_every=2, device="cpu")


def test_devices_and_the_process_group_backend(monkeypatch):
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == (torch.device("cuda:0") if torch.cuda.is_available() else torch.device("cpu"))
    with pytest.raises(OptionError, match="unknown device"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(OptionError, match="no CUDA device"):
            resolve_device("cuda")
    assert process_group_backend(torch.device("cpu")) == "gloo"
    assert process_group_backend(torch.device("cuda", 0)) == "nccl"
    # On a GPU machine a CPU run still joins with gloo (NCCL cannot reduce CPU tensors).
    import torch.distributed as dist

    from lingonav.training import distributed as D

    chosen = []
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(dist, "is_initialized", lambda: False)
    monkeypatch.setattr(dist, "init_process_group", lambda backend: chosen.append(backend))
    monkeypatch.setattr(dist, "get_rank", lambda: 1)
    monkeypatch.setattr(dist, "get_world_size", lambda: 2)
    ctx = D.init_from_env(device="cpu")
    assert chosen == ["gloo"] and ctx.rank == 1 and ctx.world_size == 2


def test_bc_resumed_after_an_interruption_gives_the_uninterrupted_weights(demos, tmp_path):
    cfg = bc_config(epochs=3)
    full = train_bc(demos, demos[:2], cfg, tmp_path / "full")
    part = tmp_path / "part"
    train_bc(demos, demos[:2], cfg, part, epochs=1)  # stopped after the first epoch
    ck = torch.load(part / "checkpoint.pt", weights_only=False)
    assert ck["training"]["epoch"] == 0 and ck["training"]["phase"] == "bc" and "optimizer" in ck["training"]
    resumed = train_bc(demos, demos[:2], cfg, part, resume=True)
    assert [r.epoch for r in resumed.history] == [0, 1, 2]
    # Equal up to float rounding (oneDNN's kernels may sum in another order from run to run).
    for a, b in zip(full.policy.state_dict().values(), resumed.policy.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)
    assert [r.train_loss for r in resumed.history] == pytest.approx([r.train_loss for r in full.history], rel=1e-5)
    # A checkpoint made with other settings is refused, naming what differs.
    with pytest.raises(OptionError, match="learning_rate: 0.001 in the checkpoint, 0.01 asked"):
        train_bc(demos, demos[:2], BCConfig(**{**cfg.__dict__, "learning_rate": 1e-2}), part, resume=True)


def test_a_bc_checkpoint_with_the_old_lr_name_still_resumes(demos, tmp_path):
    cfg = bc_config(epochs=2)
    train_bc(demos, demos[:2], cfg, tmp_path, epochs=1)
    ck = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    old = ck["training"]["config"]
    ck["training"]["config"] = {("lr" if k == "learning_rate" else k): v for k, v in old.items()}  # as written before the rename
    torch.save(ck, tmp_path / "checkpoint.pt")
    resumed = train_bc(demos, demos[:2], cfg, tmp_path, resume=True)
    assert [r.epoch for r in resumed.history] == [0, 1]
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["training"]["config"]["learning_rate"] == cfg.learning_rate
    ck["training"]["config"]["lr"] = 0.5  # the old name is still compared, under the new one
    torch.save(ck, tmp_path / "checkpoint.pt")
    with pytest.raises(OptionError, match="learning_rate: 0.5 in the checkpoint"):
        train_bc(demos, demos[:2], cfg, tmp_path, resume=True)


def test_ppo_resumes_weights_schedule_counters_and_log(world, tmp_path):
    scenes, eps = world
    cfg = ppo_config()
    full = train_ppo(eps, scenes, cfg, tmp_path / "full")
    assert [r.update for r in full.history] == [1, 2, 3, 4]

    class Interrupt(Exception):
        pass

    def stop_at_3(row):
        if row.update == 3:
            raise Interrupt

    part = tmp_path / "part"
    with pytest.raises(Interrupt):
        train_ppo(eps, scenes, cfg, part, log=stop_at_3)
    ck = torch.load(part / "checkpoint.pt", weights_only=False)
    assert ck["training"]["update"] == 2 and ck["training"]["env_steps"] == 128
    resumed = train_ppo(eps, scenes, cfg, part, resume=True)
    assert [r.update for r in resumed.history] == [1, 2, 3, 4]
    assert [r.env_steps for r in resumed.history] == [r.env_steps for r in full.history]
    # Up to the checkpoint the run is the uninterrupted one; the schedule continues where it was.
    for r, f in zip(resumed.history[:2], full.history[:2]):
        assert (r.policy_loss, r.value_loss, r.entropy) == pytest.approx((f.policy_loss, f.value_loss, f.entropy), rel=1e-4, abs=1e-7)
    assert [r.learning_rate for r in resumed.history] == [r.learning_rate for r in full.history]
    assert np.isfinite(resumed.history[-1].value_loss)
    with pytest.raises(OptionError, match="num_envs"):
        train_ppo(eps, scenes, PPOConfig(**{**cfg.__dict__, "num_envs": 8, "minibatches": 2}), part, resume=True)


def test_tensorboard_log_has_every_number_at_its_step(world, tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from lingonav.training.tensorboard import TensorBoardLog

    scenes, eps = world
    cfg = ppo_config()
    tb = TensorBoardLog(tmp_path / "tb", prefix="ppo")
    res = train_ppo(eps, scenes, PPOConfig(**{**cfg.__dict__, "total_steps": 128}), None, log=tb)
    tb.close()
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"ppo/success", "ppo/spl", "ppo/policy_loss", "ppo/value_loss", "ppo/entropy", "ppo/learning_rate"} <= tags
    assert "ppo/env_steps" not in tags  # the x axis
    loss = acc.Scalars("ppo/value_loss")
    assert [e.step for e in loss] == [r.env_steps for r in res.history]
    np.testing.assert_allclose([e.value for e in loss], [r.value_loss for r in res.history], rtol=1e-6)


def test_train_cli_trains_resumes_and_its_checkpoint_evaluates(tmp_path, capsys):
    from lingonav.cli import main

    data = tmp_path / "data"
    assert main(["dataset", "generate", "--task", "pointnav", "--houses", "3", "--episodes", "2", "--rooms", "3-4",
                 "--backend", "inprocess", "--out", str(data)]) == 0
    assert main(["train", "ppo", "--help"]) == 0
    text = capsys.readouterr().out
    assert "--total-steps" in text and "--policy.inputs.sensors" in text and "--resume" in text and "--device" in text
    out = tmp_path / "ppo"
    argv = ["train", "ppo", "--data", str(data), "--out", str(out), "--total-steps", "128", "--num-envs", "4",
            "--rollout-steps", "16", "--minibatches", "2", "--policy.inputs.resolution", str(RES), "--device", "cpu"]
    assert main(argv) == 0 and (out / "checkpoint.pt").is_file() and (out / "log.csv").is_file()
    assert main(argv) == 2  # the run is there: refused without --resume
    assert "--resume" in capsys.readouterr().err
    assert main([*argv, "--resume"]) == 0
    assert main([*argv[:-1], "cuda" if not torch.cuda.is_available() else "tpu"]) == 2
    assert main(["train", "ppo", "--data", str(data), "--out", str(tmp_path / "x"), "--no-such-flag"]) == 2
    run = tmp_path / "eval"
    assert main(["evaluate", "--data", str(data), "--task", "pointnav", "--agent", str(out / "checkpoint.pt"),
                 "--split", "val_unseen", "--out", str(run)]) == 0
    assert json.loads((run / "metrics.json").read_text())["summary"]["success"]["n"] >= 1
    bc_out = tmp_path / "bc"
    assert main(["train", "bc", "--data", str(data), "--out", str(bc_out), "--epochs", "1", "--max-val", "2",
                 "--policy.inputs.resolution", str(RES), "--device", "cpu"]) == 0
    assert (bc_out / "demos" / "train" / "index.json").is_file() and (bc_out / "checkpoint.pt").is_file()
    shutil.rmtree(bc_out)


@pytest.mark.parametrize("stop", ["mid_round", "between_rounds"])
def test_dagger_resumed_after_an_interruption_gives_the_uninterrupted_weights(world, demos, tmp_path, monkeypatch, stop):
    import copy
    from dataclasses import replace

    from lingonav.training import bc as B

    scenes, eps = world
    base = train_bc(demos, demos[:2], bc_config(epochs=1), None).policy
    dcfg = B.DAggerConfig(bc=bc_config(), iterations=2, episodes_per_iteration=3, epochs_per_iteration=2,
                          rollout=DemoConfig(resolution=RES, num_slots=3, max_steps=15))
    full = B.train_dagger(copy.deepcopy(base), demos, demos[:2], eps, scenes, dcfg, tmp_path / "full")

    class Interrupt(Exception):
        pass

    calls = {"epoch": 0, "rollout": 0}
    real_epoch, real_rollout = B.run_epoch, B.rollout_trajectories

    def run_epoch(*a, **k):  # train and val passes: call 3 starts round 1's second epoch
        calls["epoch"] += 1
        if stop == "mid_round" and calls["epoch"] == 3:
            raise Interrupt
        return real_epoch(*a, **k)

    def rollout(*a, **k):  # round 2's collection
        calls["rollout"] += 1
        if stop == "between_rounds" and calls["rollout"] == 2:
            raise Interrupt
        return real_rollout(*a, **k)

    monkeypatch.setattr(B, "run_epoch", run_epoch)
    monkeypatch.setattr(B, "rollout_trajectories", rollout)
    part = tmp_path / "part"
    with pytest.raises(Interrupt):
        B.train_dagger(copy.deepcopy(base), demos, demos[:2], eps, scenes, dcfg, part)
    monkeypatch.undo()
    ck = torch.load(part / "checkpoint.pt", weights_only=False)["training"]
    assert ck["phase"] == "dagger1" and ck["epoch"] == (0 if stop == "mid_round" else 1)
    assert ck["dagger"]["iteration"] == 1 and ck["dagger"]["shards"] == ["iteration_001.npz"]
    with pytest.raises(OptionError, match="another DAgger config"):
        B.train_dagger(copy.deepcopy(base), demos, demos[:2], eps, scenes, replace(dcfg, beta_decay=0.25), part, resume=True)
    collected = []
    monkeypatch.setattr(B, "rollout_trajectories", lambda *a, **k: collected.append(1) or real_rollout(*a, **k))
    resumed = B.train_dagger(copy.deepcopy(base), demos, demos[:2], eps, scenes, dcfg, part, resume=True)
    assert collected == [1]  # round 1's rollouts were read back from disk, only round 2's collected
    assert [(r.phase, r.epoch) for r in resumed.history] == [(r.phase, r.epoch) for r in full.history]
    assert [r.train_loss for r in resumed.history] == pytest.approx([r.train_loss for r in full.history], rel=1e-5)

    def counts(rows):
        return [{k: v for k, v in r.items() if not k.endswith("seconds")} for r in rows]

    assert counts(resumed.iterations) == counts(full.iterations) and len(resumed.iterations) == 2
    # Equal up to float rounding (as behaviour cloning's resume: oneDNN may sum in another order).
    for a, b in zip(full.policy.state_dict().values(), resumed.policy.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)


def test_dagger_with_and_without_an_out_dir_gives_the_same_run(world, demos, tmp_path):
    """The aggregate read back from the round shards trains exactly as the in-memory one, and
    two runs of the same settings give the same losses."""
    import copy

    from lingonav.training import bc as B

    scenes, eps = world
    base = train_bc(demos, demos[:2], bc_config(epochs=1), None).policy
    dcfg = B.DAggerConfig(bc=bc_config(), iterations=2, episodes_per_iteration=3, epochs_per_iteration=1,
                          rollout=DemoConfig(resolution=RES, num_slots=3, max_steps=15))
    runs = [B.train_dagger(copy.deepcopy(base), demos, demos[:2], eps, scenes, dcfg, out) for out in (tmp_path / "a", tmp_path / "b", None)]
    losses = [[r.train_loss for r in run.history] for run in runs]
    assert losses[0] == losses[1]
    assert losses[2] == losses[0]
