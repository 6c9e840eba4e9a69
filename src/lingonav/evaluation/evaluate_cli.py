"""``lingonav evaluate``: run an agent on a dataset split, resumably, and report metrics."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def run_evaluation(
    data: str, task: str, agent_name: str, split: str, out: str, *, batch_size: int = 16,
    limit: int | None = None, seed: int = 0, quiet: bool = False, executor: Any = None,
) -> dict:
    """Evaluate ``agent_name`` on ``task``/``split`` of the dataset at ``data``; writes under ``out``.

    Returns the summary dict. In one process (``executor`` None or in-process) finished
    episodes already in ``out/trajectories.jsonl`` are not rerun; with several workers each
    scene is a shard with its own log under ``out/shards/``, resumed the same way.
    """
    from lingonav.ui import console as make_console
    from rich.progress import Progress

    from lingonav.agents.baselines import make_agent
    from lingonav.datasets.generate import Dataset
    from lingonav.evaluation.runner import evaluate, evaluate_sharded, metrics_table, write_outputs

    ds = Dataset(data)
    episodes = ds.episodes(task, split)
    if limit is not None:
        episodes = episodes[:limit]
    agent = make_agent(agent_name, seed=seed)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    sharded = executor is not None and not (executor.backend == "inprocess" or (executor.backend == "local" and executor.workers == 1))
    with Progress(transient=True, disable=quiet) as progress:
        bar = progress.add_task(f"{agent_name} on {task}/{split}", total=len(episodes))
        if sharded:
            result = evaluate_sharded(
                data, task, agent_name, split, episodes, out_dir, executor, batch_size=batch_size, seed=seed,
                on_shard=lambda n: progress.advance(bar, n),
            )
        else:
            result = evaluate(
                agent, task, episodes, ds.scenes_for(episodes), batch_size=batch_size,
                log_path=out_dir / "trajectories.jsonl", seed=seed, progress=lambda n: progress.advance(bar, n),
            )
        progress.update(bar, completed=len(episodes))
    from lingonav.tasks.loop import describe_agent

    who = describe_agent(agent)
    meta = {"data": str(data), "task": task, "agent": agent_name, "split": split, "episodes": len(episodes), "seed": seed,
            "resumed_from": result.skipped, "privileged": who["privileged"], "privileged_inputs": who["privileged_inputs"]}
    label = f"{agent_name} (privileged: {', '.join(who['privileged_inputs'])})" if who["privileged"] else agent_name
    if sharded:
        meta["backend"] = executor.backend
        meta["workers"] = executor.workers
    write_outputs(result, out_dir, meta)
    if not quiet:
        console = make_console()
        console.print(metrics_table({label: result.summary}, title=f"{task} / {split}: {len(episodes)} episodes"))
        for level, s in result.by_difficulty.items():
            console.print(metrics_table({f"{label} ({level})": s}, title=f"{task} / {split}: {level}"))
        if result.skipped:
            console.print(f"resumed: {result.skipped} episode(s) were already in {out_dir / 'trajectories.jsonl'}")
        console.print(f"wrote {out_dir}/metrics.json, episodes.csv, trajectories.jsonl")
    return result.summary


def _run(args: argparse.Namespace) -> int:
    from lingonav.parallel import Executor

    executor = Executor(args.backend, args.workers, args.address)
    run_evaluation(args.data, args.task, args.agent, args.split, args.out or f"runs/{args.task}_{args.agent}_{args.split}",
                   batch_size=args.batch_size, limit=args.limit, seed=args.seed, executor=executor)
    return 0


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset directory from `lingonav dataset generate`")
    from lingonav.agents.baselines import AGENTS
    from lingonav.tasks.registry import task_names

    p.add_argument("--task", required=True, help=", ".join(task_names(sampled=True)))
    p.add_argument("--agent", default="random", help=f"{', '.join(AGENTS)} (default random; the expert is privileged)")
    p.add_argument("--split", default="val_unseen", help="train, val_seen, val_unseen or test (default val_unseen)")
    p.add_argument("--out", help="run directory (default runs/<task>_<agent>_<split>); rerun to resume")
    p.add_argument("--batch-size", type=int, default=16, help="episodes run together (default 16)")
    p.add_argument("--limit", type=int, help="only the first N episodes")
    p.add_argument("--seed", type=int, default=0)
    from lingonav.datasets.cli import add_executor_args

    add_executor_args(p, default_backend="inprocess")
    p.set_defaults(func=_run)
