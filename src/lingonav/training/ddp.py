"""``torchrun ... -m lingonav.training.ddp bc``: behaviour cloning, data-parallel.

Each rank takes every ``world_size``-th demonstration (all ranks the same number, so they
step together), wraps the policy in DistributedDataParallel and runs the same epoch loop as
:func:`lingonav.training.bc.train_bc`; DDP averages the gradients, so every rank holds the
same weights after every step. Rank 0 writes ``log.csv`` (losses summed over ranks) and
``checkpoint.pt``. Run without torchrun it is ordinary single-process behaviour cloning.

    torchrun --nproc_per_node 2 -m lingonav.training.ddp bc --demos out/demos --out out/bc_ddp --epochs 4
"""

from __future__ import annotations

import argparse
import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from lingonav.training import distributed as D


def train_bc_ddp(
    trajectories: Sequence[Any],
    config: Any,
    out_dir: str | Path | None,
    ctx: D.DistContext,
) -> tuple[Any, list[dict[str, float]]]:
    """Data-parallel behaviour cloning over ``trajectories`` (see the module docstring).

    Returns the (unwrapped) policy and one log row per epoch with the loss and accuracy summed
    over all ranks' steps.
    """
    from lingonav.agents.pointnav_models import BCPolicy
    from lingonav.training.bc import make_optimizer, run_epoch, save_checkpoint

    from lingonav.training.device import resolve_device

    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)  # the same initial weights on every rank
    policy = BCPolicy(config.policy).to(resolve_device(config.device, local_rank=ctx.local_rank))
    model = D.wrap(policy, ctx)
    opt = make_optimizer(config, policy.parameters())
    per_rank = len(trajectories) // ctx.world_size
    mine = D.shard(list(trajectories)[: per_rank * ctx.world_size], ctx)
    gen = torch.Generator().manual_seed(config.seed + ctx.rank)
    rows: list[dict[str, float]] = []
    for epoch in range(config.epochs):
        loss, acc, n = run_epoch(policy, mine, config.batch_size, opt, config.grad_clip, gen, model=model)
        tot_nll, tot_correct, tot_n = D.all_reduce_sum([loss * n, acc * n, n], ctx)
        rows.append({"epoch": epoch, "train_loss": tot_nll / tot_n, "train_accuracy": tot_correct / tot_n,
                     "train_steps": tot_n, "world_size": ctx.world_size})
    if out_dir is not None and ctx.is_main:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "log.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        save_checkpoint(out / "checkpoint.pt", policy, {"world_size": ctx.world_size})
    return policy, rows


def main(argv: Sequence[str] | None = None) -> int:
    from lingonav.agents.pointnav_models import BCPolicyConfig, PolicyInputConfig
    from lingonav.training.bc import BCConfig
    from lingonav.training.demos import load_demonstrations

    ap = argparse.ArgumentParser(prog="python -m lingonav.training.ddp", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="trainer", required=True)
    bc = sub.add_parser("bc", help="behaviour cloning on cached PointNav demonstrations")
    bc.add_argument("--demos", required=True, help="demonstration directory (lingonav.training.demos)")
    bc.add_argument("--out", default=None)
    bc.add_argument("--epochs", type=int, default=4)
    bc.add_argument("--batch-size", type=int, default=8, help="trajectories per batch on each rank")
    bc.add_argument("--seed", type=int, default=0)
    bc.add_argument("--dropout", type=float, default=None, help="override the decoder dropout (0 for exact checks)")
    bc.add_argument("--optimizer", default="adam", choices=("adam", "sgd"))
    bc.add_argument("--lr", type=float, default=1e-3)
    bc.add_argument("--fingerprint", default=None, help="write each rank's weight fingerprint here (tests)")
    bc.add_argument("--device", default="auto", help="auto (each rank's own GPU when present), cpu, cuda")
    ppo = sub.add_parser("ppo", help="recurrent PPO on PointNav episodes of a lingonav dataset")
    ppo.add_argument("--data", required=True, help="dataset directory with PointNav episodes")
    ppo.add_argument("--split", default="train")
    ppo.add_argument("--out", default=None)
    ppo.add_argument("--steps", type=int, default=20000, help="environment steps per rank")
    ppo.add_argument("--num-envs", type=int, default=8)
    ppo.add_argument("--rollout-steps", type=int, default=32)
    ppo.add_argument("--seed", type=int, default=0)
    ppo.add_argument("--fingerprint", default=None, help="write each rank's weight fingerprint here (tests)")
    ppo.add_argument("--device", default="auto", help="auto (each rank's own GPU when present), cpu, cuda")
    args = ap.parse_args(argv)
    ctx = D.init_from_env(device=args.device)
    if args.trainer == "ppo":
        try:
            return _run_ppo(args, ctx)
        finally:
            D.shutdown(ctx)
    try:
        demos = load_demonstrations(args.demos)
        collected = demos.meta.get("config", {})  # the policy reads what the demonstrations hold
        inputs = PolicyInputConfig(
            sensors=tuple(collected.get("sensors", ("depth",))), resolution=int(collected.get("resolution", 32))
        )
        policy_cfg = BCPolicyConfig(inputs=inputs)
        if args.dropout is not None:
            policy_cfg.dropout = args.dropout
        cfg = BCConfig(policy=policy_cfg, epochs=args.epochs, batch_size=args.batch_size, seed=args.seed,
                       optimizer=args.optimizer, lr=args.lr, device=args.device)
        policy, rows = train_bc_ddp(demos.trajectories, cfg, args.out, ctx)
        if args.fingerprint:
            fp = D.params_fingerprint(policy).tolist()
            Path(f"{args.fingerprint}.rank{ctx.rank}.json").write_text(json.dumps({"fingerprint": fp, "log": rows}))
        if ctx.is_main:
            print(json.dumps(rows[-1]))
    finally:
        D.shutdown(ctx)
    return 0


def _run_ppo(args: argparse.Namespace, ctx: D.DistContext) -> int:
    from lingonav.datasets.generate import Dataset
    from lingonav.training.ppo import PPOConfig, train_ppo

    ds = Dataset(args.data)
    episodes = ds.episodes("pointnav", args.split)
    cfg = PPOConfig(total_steps=args.steps, num_envs=args.num_envs, rollout_steps=args.rollout_steps, seed=args.seed,
                    device=args.device)
    result = train_ppo(episodes, ds.scenes_for(episodes), cfg, args.out if ctx.is_main else None, dist_ctx=ctx)
    if args.fingerprint:
        fp = D.params_fingerprint(result.model).tolist()
        Path(f"{args.fingerprint}.rank{ctx.rank}.json").write_text(json.dumps({"fingerprint": fp}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

