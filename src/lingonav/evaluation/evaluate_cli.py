"""``lingonav evaluate``: run an agent on a dataset split, resumably, and report metrics.

Every task of the registry with a sampler runs here, NAV-NF included: ``--data`` is a dataset
of ``lingonav dataset generate`` (``--task navnf`` writes one) or a NAV-NF directory of
``lingonav bench navnf --work`` / ``lingonav data reverie-navnf`` (the same layout); its
``metrics.json`` holds NAV-NF's metrics beside the per-episode means
(:func:`lingonav.evaluation.runner.summarize_task`). ``meta`` says which agent ran (its
``agent_name`` as tables print it), whether it was privileged, and in ``agent_settings`` what an
agent calibrated or trained on the dataset's train split did with it (a street baseline's stop
length, ROAM's room navigator).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def run_evaluation(
    data: str, task: str, agent_name: str, split: str, out: str, *, batch_size: int = 16,
    limit: int | None = None, seed: int = 0, quiet: bool = False, executor: Any = None, force: bool = False,
) -> dict:
    """Evaluate ``agent_name`` on ``task``/``split`` of the dataset at ``data``; writes under ``out``.

    Returns the summary dict. In one process (``executor`` None or in-process) finished
    episodes already in ``out/trajectories.jsonl`` are not rerun; with several workers each
    scene is a shard with its own log under ``out/shards/``, resumed the same way.

    ``out`` records the run's settings (task, agent, split, seed, data) in ``settings.json``:
    a rerun with other settings is refused (:class:`~lingonav.errors.OutputError`) unless
    ``force``, which deletes the earlier run first; a lock stops two runs writing ``out``.
    """
    from lingonav.errors import OptionError
    from lingonav.outdir import check_output_dir, lock_dir

    for name, v, lo in (("--batch-size", batch_size, 1), ("--limit", 1 if limit is None else limit, 1), ("--seed", seed, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise OptionError(name, f"must be an integer >= {lo}, got {v!r}")
    out_dir = check_output_dir(out)
    with lock_dir(out_dir):
        return _run_locked(data, task, agent_name, split, out_dir, batch_size=batch_size, limit=limit, seed=seed,
                           quiet=quiet, executor=executor, force=force)


def _run_locked(
    data: str, task: str, agent_name: str, split: str, out_dir: Path, *, batch_size: int, limit: int | None,
    seed: int, quiet: bool, executor: Any, force: bool,
) -> dict:
    from rich.progress import Progress

    from lingonav.datasets.generate import Dataset
    from lingonav.evaluation.runner import (
        claim_run_dir,
        dataset_agent,
        evaluate,
        evaluate_sharded,
        metrics_table,
        run_settings,
        write_outputs,
    )
    from lingonav.ui import console as make_console

    ds = Dataset(data)
    episodes = ds.episodes(task, split)
    if limit is not None:
        episodes = episodes[:limit]
    agent = dataset_agent(agent_name, task, ds, seed=seed)
    scenes = ds.scenes_for(episodes)
    from lingonav.datasets.validate import check_episodes_in_scenes

    check_episodes_in_scenes(episodes, scenes, path=str(ds.root / task / f"{split}.jsonl.gz"))
    claimed = claim_run_dir(out_dir, run_settings(data, task, agent_name, split, seed), force=force)
    if not quiet and claimed.removed:
        make_console().print(f"--force: removed the earlier run in {out_dir} ({', '.join(claimed.removed)})")
    if not quiet and claimed.cleaned:
        make_console().print(f"removed {len(claimed.cleaned)} temporary file(s) left by an interrupted run")
    sharded = executor is not None and not (executor.backend == "inprocess" or (executor.backend == "local" and executor.workers == 1))
    with Progress(transient=True, disable=quiet) as progress:
        bar = progress.add_task(f"{agent_name} on {task}/{split}", total=len(episodes))
        remaining = len(episodes) - _finished_before(out_dir, sharded)
        estimate = RunEstimate(remaining, min(batch_size, 64), say=None if quiet else progress.console.print,
                               what=f"{agent_name} on {task}/{split}")

        def advance(n: int) -> None:
            progress.advance(bar, n)
            estimate(n)

        if sharded:
            result = evaluate_sharded(
                data, task, agent_name, split, episodes, out_dir, executor, batch_size=batch_size, seed=seed,
                on_shard=advance,
            )
        else:
            result = evaluate(
                agent, task, episodes, scenes, batch_size=batch_size,
                log_path=out_dir / "trajectories.jsonl", seed=seed, progress=advance,
            )
        progress.update(bar, completed=len(episodes))
    from lingonav.tasks.loop import describe_agent

    who = describe_agent(agent)
    meta = {"data": str(data), "task": task, "agent": agent_name, "agent_name": who["name"], "split": split,
            "episodes": len(episodes), "seed": seed, "resumed_from": result.skipped, "privileged": who["privileged"],
            "privileged_inputs": who["privileged_inputs"]}  # fmt: skip
    if getattr(agent, "llm", None) is not None:
        meta["llm"] = str(agent.llm)  # NAV-NF agents: "none", the rule planner (no LLM) or a model
    if getattr(agent, "settings", None):
        meta["agent_settings"] = dict(agent.settings)  # e.g. a stop length set from the training routes, a trained navigator
    label = f"{agent_name} (privileged: {', '.join(who['privileged_inputs'])})" if who["privileged"] else agent_name
    if sharded:
        meta["backend"] = executor.backend
        meta["workers"] = executor.workers
    write_outputs(result, out_dir, meta)
    if not quiet:
        console = make_console()
        console.print(metrics_table({label: result.summary}, title=f"{task} / {split}: {len(episodes)} episodes", task=task))
        for level, s in result.by_difficulty.items():
            console.print(metrics_table({f"{label} ({level})": s}, title=f"{task} / {split}: {level}", task=task))
        for note in result.notes:
            console.print(f"[yellow]repaired: {note}[/yellow]")
        if result.skipped:
            where = out_dir / ("shards" if sharded else "trajectories.jsonl")
            console.print(f"resumed: {result.skipped} episode(s) of {agent_name} on {task}/{split} were already in {where}")
        console.print(f"wrote {out_dir}/metrics.json, episodes.csv, trajectories.jsonl")
    return result.summary


#: Runs measured to need longer than this (seconds) say so, with their estimate, early on.
LARGE_RUN_S = 600.0


class RunEstimate:
    """Says once, early, how long a large run will take, measured on its first episodes.

    Called with the number of episodes just finished (the progress callback); once ``after``
    episodes have finished it projects ``elapsed / finished * remaining`` and, when that exceeds
    :data:`LARGE_RUN_S`, calls ``say`` with the estimate and how to resume. ``message`` keeps
    what was said (or ``None``).
    """

    def __init__(self, remaining: int, after: int, say: Any, what: str, threshold: float | None = None) -> None:
        import time

        self._clock = time.perf_counter
        self.t0 = self._clock()
        self.remaining, self.after, self.say, self.what = remaining, max(1, after), say, what
        self.threshold = LARGE_RUN_S if threshold is None else threshold
        self.done = 0
        self.told = False
        self.message: str | None = None

    def __call__(self, n: int) -> None:
        self.done += n
        if self.told or self.done < min(self.after, max(self.remaining, 1)):
            return
        self.told = True
        elapsed = self._clock() - self.t0
        total = elapsed / self.done * self.remaining
        if total > self.threshold:
            from lingonav.ui import duration

            self.message = (f"a large run: {self.remaining:,} episodes of {self.what}, about {duration(total)} at the rate "
                            f"of the first {self.done} ({self.done / max(elapsed, 1e-9):.1f} episodes/s); finished episodes "
                            "are kept (Ctrl-C and rerun the same command to resume)")
            if self.say is not None:
                self.say(f"[yellow]{self.message}[/yellow]")


def _finished_before(out_dir: Path, sharded: bool) -> int:
    """Episodes an earlier, interrupted run already logged in ``out_dir`` (lines of its logs)."""
    logs = sorted((out_dir / "shards").glob("*.jsonl")) if sharded else [out_dir / "trajectories.jsonl"]
    n = 0
    for p in logs:
        if p.is_file():
            with open(p, "rb") as f:
                n += sum(1 for line in f if line.strip())
    return n


def _run(args: argparse.Namespace) -> int:
    from lingonav.parallel import Executor

    executor = Executor(args.backend, args.workers, args.address)
    run_evaluation(args.data, args.task, args.agent, args.split, args.out or f"runs/{args.task}_{Path(args.agent).stem}_{args.split}",
                   batch_size=args.batch_size, limit=args.limit, seed=args.seed, executor=executor, force=args.force)
    return 0



def _agent(text: str) -> str:
    """``--agent``: a registered agent's name, or an existing checkpoint file."""
    import argparse

    from lingonav.agents.baselines import AGENTS
    from lingonav.agents.checkpoint import is_checkpoint_path

    if text in AGENTS:
        return text
    if is_checkpoint_path(text):
        from pathlib import Path

        if not Path(text).is_file():
            raise argparse.ArgumentTypeError(f"checkpoint {text!r} does not exist")
        return text
    raise argparse.ArgumentTypeError(f"unknown agent {text!r}; choose from {', '.join(AGENTS)}, or a checkpoint PATH.pt")


def _agent_help() -> str:
    """The agents by the tasks they apply to, e.g. ``random, forward, expert (every task); ...``."""
    from lingonav.agents.baselines import AGENTS, agent_tasks
    from lingonav.tasks.registry import task_names

    every = set(task_names())
    groups: dict[tuple[str, ...], list[str]] = {}
    for name in AGENTS:
        groups.setdefault(agent_tasks(name), []).append(name)
    return "; ".join(f"{', '.join(names)} ({'every task' if set(ts) == every else ', '.join(ts) or 'no task'})"
                     for ts, names in groups.items())


def configure(p: argparse.ArgumentParser) -> None:
    from lingonav.argtypes import MAX_SEED, choice, existing_dir, integer, output_dir
    from lingonav.datasets.generate import SPLITS

    p.add_argument("--data", type=existing_dir, required=True,
                   help="dataset directory from `lingonav dataset generate`, or a NAV-NF directory (`lingonav bench navnf "
                   "--work`, `lingonav data reverie-navnf`)")
    from lingonav.tasks.registry import task_names

    p.add_argument("--task", type=choice("task", task_names(sampled=True)), required=True, help=", ".join(task_names(sampled=True)))
    p.add_argument("--agent", type=_agent, default="random",
                   help=f"{_agent_help()} (default random; expert and roam_oracle are privileged), or a trained agent's "
                   "checkpoint PATH.pt")
    p.add_argument("--split", type=choice("split", SPLITS), default="val_unseen",
                   help="train, val_seen, val_unseen or test (default val_unseen)")
    p.add_argument("--out", type=output_dir,
                   help="run directory (default runs/<task>_<agent>_<split>); rerun the same command to resume")
    p.add_argument("--force", action="store_true",
                   help="--out holds a run made with other settings (task, agent, split, seed, data): delete it and "
                   "start clean (default: refuse)")
    p.add_argument("--batch-size", type=integer(1, 65_536), default=16, help="episodes run together (default 16)")
    p.add_argument("--limit", type=integer(1), help="only the first N episodes")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0)
    from lingonav.datasets.cli import add_executor_args

    add_executor_args(p, default_backend="inprocess")
    p.set_defaults(func=_run)
