"""``torchrun ... -m lingonav.training.ddp bc|ppo``: behaviour cloning or PPO, data-parallel, resumably.

``bc``: each rank takes every ``world_size``-th demonstration (all ranks the same number, so they
step together), wraps the policy in DistributedDataParallel and runs the same epoch loop as
:func:`lingonav.training.bc.train_bc`; DDP averages the gradients, so every rank holds the
same weights after every step. ``ppo``: :func:`lingonav.training.ppo.train_ppo`, every rank on
its own rollouts, gradients averaged. Run without torchrun either is ordinary single-process
training.

Every rank is given ``--out``: rank 0 writes ``log.csv`` (BC: losses summed over ranks) and
``checkpoint.pt`` (weights and training state), and under torchrun every rank writes its own
random streams beside it, ``training_state.rank<r>.pt`` (:mod:`lingonav.training.resume`).
``--resume`` continues from them (the same settings and number of processes; BC after every
epoch, PPO every ``checkpoint_every`` updates): BC then ends with the weights of an
uninterrupted run.

    torchrun --nproc_per_node 2 -m lingonav.training.ddp bc --demos out/demos --out out/bc_ddp --epochs 4
    torchrun --nproc_per_node 2 -m lingonav.training.ddp bc --demos out/demos --out out/bc_ddp --epochs 4 --resume
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import traceback
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from torch.distributed.elastic.multiprocessing.errors import record

from lingonav.errors import OptionError
from lingonav.training import distributed as D

#: ``training.phase`` of a data-parallel behaviour-cloning checkpoint.
BC_DDP_PHASE = "bc_ddp"


def train_bc_ddp(
    trajectories: Sequence[Any],
    config: Any,
    out_dir: str | Path | None,
    ctx: D.DistContext,
    *,
    resume: bool = False,
    log: Callable[[dict[str, float]], None] | None = None,
) -> tuple[Any, list[dict[str, float]]]:
    """Data-parallel behaviour cloning over ``trajectories`` (see the module docstring).

    ``out_dir`` is needed on every rank when it is given to any (each writes its
    ``training_state.rank<r>.pt`` there after every epoch; rank 0 also ``log.csv`` and
    ``checkpoint.pt``). ``resume`` continues from them: the weights, optimizer, epoch and log
    from the checkpoint, each rank's batch order and dropout stream from its own file.
    ``log`` is called with each epoch's row after it is saved. Returns the (unwrapped) policy
    and one log row per epoch with the loss and accuracy summed over all ranks' steps.

    Raises:
        OptionError: ``resume`` on a rank without ``out_dir``, or a checkpoint of another
            config, phase or number of processes.
    """
    from lingonav.agents.pointnav_models import BCPolicy
    from lingonav.training.bc import BC_RENAMED, make_optimizer, run_epoch, save_checkpoint
    from lingonav.training.device import resolve_device
    from lingonav.training.resume import load_rank_state, load_training_state, restore_rng, rng_state, save_rank_state

    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)  # the same initial weights on every rank
    policy = BCPolicy(config.policy).to(resolve_device(config.device, local_rank=ctx.local_rank))
    opt = make_optimizer(config, policy.parameters())
    per_rank = len(trajectories) // ctx.world_size
    mine = D.shard(list(trajectories)[: per_rank * ctx.world_size], ctx)
    gen = torch.Generator().manual_seed(config.seed + ctx.rank)
    rows: list[dict[str, float]] = []
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    if resume and out is None:
        raise OptionError("resume", f"rank {ctx.rank} has no output directory: every rank needs --out to resume "
                          "(each resumes its own random streams from OUT/training_state.rank<r>.pt)")
    first_epoch = 0
    saved = load_training_state(out / "checkpoint.pt", asdict(config), renamed=BC_RENAMED) if resume and out is not None else None
    if saved is not None:
        state = saved["training"]
        if state.get("phase") != BC_DDP_PHASE:
            raise OptionError("resume", f"{out / 'checkpoint.pt'} holds phase {state.get('phase')!r}, not {BC_DDP_PHASE!r} "
                              "(resume a single-process run with `lingonav train bc --resume`)")
        made_by = int(state.get("world_size", 1))
        if made_by != ctx.world_size:
            raise OptionError("resume", f"{out / 'checkpoint.pt'} was made by {made_by} process(es), this run has "
                              f"{ctx.world_size}: resume with the same number")
        policy.load_state_dict(saved["state_dict"])
        opt.load_state_dict(state["optimizer"])
        streams = load_rank_state(out, ctx.rank, ctx.world_size, int(state["epoch"]))["rng"] if ctx.distributed else state["rng"]  # type: ignore[operator]
        restore_rng(streams, generator=gen)
        rows = [dict(r) for r in state["history"]]
        first_epoch = int(state["epoch"]) + 1
    model = D.wrap(policy, ctx)
    for epoch in range(first_epoch, config.epochs):
        loss, acc, n = run_epoch(policy, mine, config.batch_size, opt, config.grad_clip, gen, model=model)
        tot_nll, tot_correct, tot_n = D.all_reduce_sum([loss * n, acc * n, n], ctx)
        rows.append({"epoch": epoch, "train_loss": tot_nll / tot_n, "train_accuracy": tot_correct / tot_n,
                     "train_steps": tot_n, "world_size": ctx.world_size})
        if out is not None:
            if ctx.distributed:  # every rank's own batch order and dropout stream, beside rank 0's checkpoint
                save_rank_state(out, ctx.rank, ctx.world_size, epoch, generator=gen)
            if ctx.is_main:
                with open(out / "log.csv", "w", newline="") as f:
                    w = csv.DictWriter(f, fieldnames=list(rows[0]))
                    w.writeheader()
                    w.writerows(rows)
                training = {"config": asdict(config), "phase": BC_DDP_PHASE, "epoch": epoch, "optimizer": opt.state_dict(),
                            "rng": rng_state(generator=gen), "history": rows, "world_size": ctx.world_size}
                save_checkpoint(out / "checkpoint.pt", policy, {"world_size": ctx.world_size, "epoch": epoch}, training=training)
        if log is not None:
            log(rows[-1])
    return policy, rows


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m lingonav.training.ddp", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="trainer", required=True)
    bc = sub.add_parser("bc", help="behaviour cloning on cached PointNav demonstrations")
    bc.add_argument("--demos", required=True, help="demonstration directory (lingonav.training.demos)")
    bc.add_argument("--out", default=None, help="run directory, on every rank (rank 0 writes log.csv and checkpoint.pt, "
                    "every rank its training_state.rank<r>.pt)")
    bc.add_argument("--resume", action="store_true", help="continue from OUT (made with the same settings and processes)")
    bc.add_argument("--epochs", type=int, default=4)
    bc.add_argument("--batch-size", type=int, default=8, help="trajectories per batch on each rank")
    bc.add_argument("--seed", type=int, default=0)
    bc.add_argument("--dropout", type=float, default=None, help="override the decoder dropout (0 for exact checks)")
    bc.add_argument("--optimizer", default="adam", choices=("adam", "sgd"))
    bc.add_argument("--learning-rate", "--lr", dest="learning_rate", type=float, default=1e-3, help="the optimizer's step size")
    bc.add_argument("--fingerprint", default=None, help="write each rank's weight fingerprint here (tests)")
    bc.add_argument("--device", default="auto", help="auto (each rank's own GPU when present), cpu, cuda")
    ppo = sub.add_parser("ppo", help="recurrent PPO on PointNav episodes of a lingonav dataset")
    ppo.add_argument("--data", required=True, help="dataset directory with PointNav episodes")
    ppo.add_argument("--split", default="train")
    ppo.add_argument("--out", default=None, help="run directory, on every rank (rank 0 writes log.csv and checkpoint.pt, "
                     "every rank its training_state.rank<r>.pt)")
    ppo.add_argument("--resume", action="store_true", help="continue from OUT (made with the same settings and processes)")
    ppo.add_argument("--steps", type=int, default=20000, help="environment steps per rank")
    ppo.add_argument("--num-envs", type=int, default=8)
    ppo.add_argument("--rollout-steps", type=int, default=32)
    ppo.add_argument("--seed", type=int, default=0)
    ppo.add_argument("--fingerprint", default=None, help="write each rank's weight fingerprint here (tests)")
    ppo.add_argument("--device", default="auto", help="auto (each rank's own GPU when present), cpu, cuda")
    args = ap.parse_args(argv)
    ctx = D.init_from_env(device=args.device)
    run = _run_ppo if args.trainer == "ppo" else _run_bc
    try:
        # ``record`` writes the traceback to torchrun's error file before the teardown below runs:
        # tearing a process group down while the other rank still waits in a collective can abort
        # the process (``terminate called without an active exception``), which would otherwise
        # leave only "Signal 6" in torchrun's report and hide the error that started it.
        return record(run)(args, ctx)
    except Exception:
        if not ctx.distributed:
            raise
        # Printed here, before the teardown, and not raised again: Python would print it a
        # second time when the teardown does not abort the process.
        traceback.print_exc()
        sys.stderr.flush()
        return 1
    finally:
        D.shutdown(ctx)


def _run_bc(args: argparse.Namespace, ctx: D.DistContext) -> int:
    from lingonav.agents.pointnav_models import BCPolicyConfig, PolicyInputConfig
    from lingonav.training.bc import BCConfig
    from lingonav.training.demos import load_demonstrations

    demos = load_demonstrations(args.demos)
    collected = demos.meta.get("config", {})  # the policy reads what the demonstrations hold
    inputs = PolicyInputConfig(
        sensors=tuple(collected.get("sensors", ("depth",))), resolution=int(collected.get("resolution", 32))
    )
    policy_cfg = BCPolicyConfig(inputs=inputs)
    if args.dropout is not None:
        policy_cfg.dropout = args.dropout
    cfg = BCConfig(policy=policy_cfg, epochs=args.epochs, batch_size=args.batch_size, seed=args.seed,
                   optimizer=args.optimizer, learning_rate=args.learning_rate, device=args.device)
    policy, rows = train_bc_ddp(demos.trajectories, cfg, args.out, ctx, resume=args.resume)
    if args.fingerprint:
        fp = D.params_fingerprint(policy).tolist()
        Path(f"{args.fingerprint}.rank{ctx.rank}.json").write_text(json.dumps({"fingerprint": fp, "log": rows}))
    if ctx.is_main:
        print(json.dumps(rows[-1]))
    return 0


def _run_ppo(args: argparse.Namespace, ctx: D.DistContext) -> int:
    from lingonav.datasets.generate import Dataset
    from lingonav.training.ppo import PPOConfig, train_ppo

    ds = Dataset(args.data)
    episodes = ds.episodes("pointnav", args.split)
    cfg = PPOConfig(total_steps=args.steps, num_envs=args.num_envs, rollout_steps=args.rollout_steps, seed=args.seed,
                    device=args.device)
    # Every rank gets the directory: rank 0 writes the checkpoint and log, each rank its own random streams.
    result = train_ppo(episodes, ds.scenes_for(episodes), cfg, args.out, dist_ctx=ctx, resume=args.resume)
    if args.fingerprint:
        fp = D.params_fingerprint(result.model).tolist()
        Path(f"{args.fingerprint}.rank{ctx.rank}.json").write_text(json.dumps({"fingerprint": fp}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

