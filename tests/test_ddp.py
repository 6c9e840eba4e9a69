"""Data-parallel behaviour cloning: 2 CPU processes under torchrun keep equal weights, and
match one process that averages the two shards' losses on the same data."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from lingonav.agents.pointnav_models import BCPolicy, BCPolicyConfig, PolicyInputConfig, masked_nll
from lingonav.tasks.pointnav import sample_pointnav_episodes
from lingonav.training import distributed as D
from lingonav.training.bc import BCConfig, _batch_tensors, make_optimizer
from lingonav.training.collate import TrajectoryDataset, pad_collate
from lingonav.training.demos import DemoConfig, collect_demonstrations
from lingonav.world.house import generate_house

RES = 16
EPOCHS = 1
# Plain SGD: Adam normalises each gradient component, so it turns float-rounding differences of
# the gradient average (all-reduce vs one backward) into full-size steps; SGD keeps them tiny.
OPT = ["--optimizer", "sgd", "--learning-rate", "0.05"]
BATCH = 2


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    scene = generate_house(9, rooms=4)
    eps = sample_pointnav_episodes(scene, 8, seed=2)
    out = tmp_path_factory.mktemp("demos")
    return collect_demonstrations(eps, {scene.id: scene}, out, DemoConfig(resolution=RES, num_slots=4), show_progress=False)


def _reference(trajectories, world: int = 2) -> tuple[np.ndarray, list[float]]:
    """One process doing what DDP does: per step, the mean of the ranks' mean losses."""
    cfg = BCConfig(policy=BCPolicyConfig(inputs=PolicyInputConfig(resolution=RES), dropout=0.0), epochs=EPOCHS,
                   batch_size=BATCH, optimizer="sgd", learning_rate=0.05)
    torch.manual_seed(cfg.seed)
    policy = BCPolicy(cfg.policy)
    opt = make_optimizer(cfg, policy.parameters())
    per_rank = len(trajectories) // world
    shards = [D.shard(trajectories[: per_rank * world], D.DistContext(r, world)) for r in range(world)]
    gens = [torch.Generator().manual_seed(cfg.seed + r) for r in range(world)]
    losses = []
    for _ in range(EPOCHS):
        policy.train(True)
        loaders = [
            DataLoader(TrajectoryDataset(s, policy.config.num_actions), batch_size=BATCH, shuffle=True,
                       collate_fn=pad_collate, generator=g)
            for s, g in zip(shards, gens)
        ]
        tot_nll, tot_n = 0.0, 0
        for batches in zip(*loaders):
            opt.zero_grad()
            total = 0.0
            for batch in batches:
                x = _batch_tensors(batch, policy)
                logp = policy(x["image"], x["goal"], batch["prev_actions"], batch["lengths"])
                nll, _, n = masked_nll(logp, batch["actions"])
                total = total + (nll / n) / world
                tot_nll += float(nll.detach())
                tot_n += int(n)
            total.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
            opt.step()
        losses.append(tot_nll / tot_n)
    return torch.cat([p.detach().reshape(-1) for p in policy.parameters()]).numpy(), losses


def test_two_processes_keep_equal_weights_and_match_one(demos, tmp_path):
    fp = tmp_path / "fp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "lingonav.training.ddp", "bc", "--demos", str(demos.path), "--epochs", str(EPOCHS),
           "--batch-size", str(BATCH), "--dropout", "0", *OPT, "--fingerprint", str(fp), "--out", str(tmp_path / "run")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ranks = [json.loads((tmp_path / f"fp.rank{r}.json").read_text()) for r in (0, 1)]
    f0, f1 = (np.array(r["fingerprint"]) for r in ranks)
    np.testing.assert_array_equal(f0, f1)  # DDP keeps the replicas identical
    assert ranks[0]["log"][0]["world_size"] == 2
    ref_params, ref_losses = _reference(demos.trajectories)
    np.testing.assert_allclose([row["train_loss"] for row in ranks[0]["log"]], ref_losses, rtol=1e-5)
    ddp_params = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)["state_dict"]
    policy = BCPolicy(BCPolicyConfig(inputs=PolicyInputConfig(resolution=RES), dropout=0.0))
    policy.load_state_dict(ddp_params)
    flat = torch.cat([p.detach().reshape(-1) for p in policy.parameters()]).numpy()
    # Two SGD steps; the all-reduce sums gradients in another order than one backward pass
    # does, which the LSTM and BatchNorm backward amplify to ~1e-5 in a few weights.
    np.testing.assert_allclose(flat, ref_params, rtol=0, atol=1e-4)
    assert np.abs(flat - ref_params).mean() < 1e-7
    assert (tmp_path / "run" / "checkpoint.pt").exists() and (tmp_path / "run" / "log.csv").exists()


def test_single_process_without_torchrun(demos, tmp_path):
    from lingonav.training.ddp import main

    assert main(["bc", "--demos", str(demos.path), "--epochs", "1", "--batch-size", "4", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "checkpoint.pt").exists()


def test_ppo_two_processes_keep_equal_weights(tmp_path):
    from lingonav.datasets.generate import DatasetSpec, generate_dataset

    data = tmp_path / "data"
    generate_dataset(DatasetSpec(tasks=("pointnav",), houses=3, episodes=3, seed=5, rooms=(4, 5)), data)
    fp = tmp_path / "fp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "lingonav.training.ddp", "ppo", "--data", str(data), "--steps", "256", "--num-envs", "4",
           "--rollout-steps", "16", "--fingerprint", str(fp), "--out", str(tmp_path / "run")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # Local rank 0 compiles the kernels first; the other rank loads them from numba's cache.
    assert proc.stderr.count("compiling kernels") <= 1, proc.stderr[-3000:]
    f0, f1 = (np.array(json.loads((tmp_path / f"fp.rank{r}.json").read_text())["fingerprint"]) for r in (0, 1))
    np.testing.assert_array_equal(f0, f1)
    assert (tmp_path / "run" / "checkpoint.pt").exists()


def test_a_rank_error_reaches_torchrun_report(tmp_path):
    """A trainer that fails under torchrun shows the error's traceback in torchrun's report,
    not only the signal of a rank that the teardown aborted."""
    missing = tmp_path / "no_such_data"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "lingonav.training.ddp", "ppo", "--data", str(missing), "--steps", "16"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    report = proc.stdout + proc.stderr
    assert "FormatError" in report and f"{missing}: no such dataset directory" in report, report[-3000:]
    assert "error_file: <N/A>" not in report  # the traceback went into torchrun's error file
    # each rank prints its traceback once (before the teardown), not again on the way out
    printed = [ln for ln in report.splitlines() if ln.startswith("lingonav.errors.FormatError: ")]  # (the report's are indented)
    assert len(printed) == 2, report[-3000:]
