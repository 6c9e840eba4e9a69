"""``lingonav bench pointnav``: BC, BC+DAgger, PPO, the classical planner and two baselines on the same episodes.

Steps (each timed; everything lands in ``--out``, the tables in ``--results``):

1. a PointNav dataset of procedural houses (``train`` houses for learning, ``val_unseen``
   houses for every number in the table);
2. expert demonstrations of the train episodes and of the val_unseen episodes (the latter
   only to measure step accuracy under teacher forcing);
3. behaviour cloning (:mod:`lingonav.training.bc`), then DAgger starting from a copy of it;
4. recurrent PPO (:mod:`lingonav.training.ppo`) on depth + GPS+compass;
5. closed-loop evaluation of BC, BC+DAgger, PPO, the classical D* Lite agent
   (:mod:`lingonav.agents.classical`), random and forward-only with
   :func:`lingonav.evaluation.runner.evaluate`: Success, SPL, distance to goal, mean and 95%
   interval (Wilson score interval for a 0/1 rate such as success, percentile bootstrap
   otherwise; each summary's ``method`` says which), on the same val_unseen episodes;
6. ``pointnav.md`` / ``pointnav.json`` and learning-curve PNGs.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see lingonav.training.ppo: before torch loads

import argparse
import copy
import json
import platform
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

TABLE = ("success", "spl", "soft_spl", "distance_to_goal", "steps", "collisions")


def _fmt(s: dict[str, float], digits: int = 3) -> str:
    return f"{s['mean']:.{digits}f} [{s['lo']:.{digits}f}, {s['hi']:.{digits}f}]"


def run_bench(args: argparse.Namespace) -> dict[str, Any]:
    """Run the whole benchmark; returns the JSON document written to ``pointnav.json``."""
    import torch

    from lingonav.agents.baselines import ForwardOnlyAgent, RandomAgent
    from lingonav.agents.classical import ClassicalAgent, ClassicalConfig
    from lingonav.agents.pointnav_models import (
        ActorCriticConfig, BCPolicyConfig, PolicyInputConfig, count_parameters,
    )
    from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
    from lingonav.evaluation.runner import evaluate, write_outputs
    from lingonav.tasks.batch import VisualConfig
    from lingonav.training.bc import BCAgent, BCConfig, DAggerConfig, run_epoch, train_bc, train_dagger
    from lingonav.training.demos import DemoConfig, collect_demonstrations
    from lingonav.training.ppo import PPOAgent, PPOConfig, train_ppo
    from lingonav.ui import console as make_console

    console = make_console()
    out = Path(args.out)
    results_dir = Path(args.results)
    results_dir.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    timings: dict[str, float] = {}

    def stage(name: str, t0: float) -> None:
        timings[name] = round(time.perf_counter() - t0, 1)
        console.print(f"[bold]{name}[/]: {timings[name]:.1f} s")

    # 1. dataset --------------------------------------------------------------------------
    t0 = time.perf_counter()
    data_dir = out / "data"
    spec = DatasetSpec(tasks=("pointnav",), houses=args.houses, episodes=args.episodes, seed=args.seed, rooms=(5, 9))
    if not (data_dir / "dataset.json").exists():
        generate_dataset(spec, data_dir)
    ds = Dataset(data_dir)
    train_eps = ds.episodes("pointnav", "train")
    val_eps = ds.episodes("pointnav", "val_unseen")
    if args.max_val is not None:
        val_eps = val_eps[: args.max_val]
    train_scenes = ds.scenes_for(train_eps)
    val_scenes = ds.scenes_for(val_eps)
    stage("dataset", t0)

    inputs = PolicyInputConfig(sensors=("depth",), resolution=args.resolution)
    visual = VisualConfig(sensors=("depth",), width=args.resolution, height=args.resolution)

    # 2. demonstrations ----------------------------------------------------------------------
    t0 = time.perf_counter()
    demo_cfg = DemoConfig(sensors=("depth",), resolution=args.resolution, max_steps=args.demo_cap, seed=args.seed)
    train_demos = collect_demonstrations(train_eps, train_scenes, out / "demos" / "train", demo_cfg)
    val_demos = collect_demonstrations(val_eps, val_scenes, out / "demos" / "val_unseen", demo_cfg)
    stage("demonstrations", t0)

    # 3. behaviour cloning and DAgger -----------------------------------------------------------
    bc_cfg = BCConfig(policy=BCPolicyConfig(inputs=inputs), epochs=args.bc_epochs, seed=args.seed)

    def log_epoch(r: Any) -> None:
        console.print(
            f"  {r.phase} epoch {r.epoch}: train loss {r.train_loss:.3f} acc {r.train_accuracy:.3f} | "
            f"val_unseen loss {r.val_loss:.3f} acc {r.val_accuracy:.3f} ({r.seconds:.0f} s)"
        )

    t0 = time.perf_counter()
    bc = train_bc(train_demos.trajectories, val_demos.trajectories, bc_cfg, out / "bc", log=log_epoch)
    stage("train_bc", t0)
    _, bc_tf_acc, _ = run_epoch(bc.policy, val_demos.trajectories, bc_cfg.batch_size)

    t0 = time.perf_counter()
    dagger_cfg = DAggerConfig(
        bc=bc_cfg, iterations=args.dagger_iterations, episodes_per_iteration=args.dagger_episodes,
        epochs_per_iteration=args.dagger_epochs,
        rollout=DemoConfig(sensors=("depth",), resolution=args.resolution, max_steps=args.dagger_cap), seed=args.seed,
    )
    dagger = train_dagger(
        copy.deepcopy(bc.policy), train_demos.trajectories, val_demos.trajectories, train_eps, train_scenes,
        dagger_cfg, out / "dagger", log=lambda s: console.print(f"  dagger: {s}"),
    )
    for r in dagger.history:
        log_epoch(r)
    stage("train_dagger", t0)
    _, dagger_tf_acc, _ = run_epoch(dagger.policy, val_demos.trajectories, bc_cfg.batch_size)

    # 4. PPO ---------------------------------------------------------------------------------
    t0 = time.perf_counter()
    ppo_cfg = PPOConfig(policy=ActorCriticConfig(inputs=inputs), total_steps=args.ppo_steps, seed=args.seed)
    ppo_visual = VisualConfig(sensors=tuple(inputs.sensors), width=args.resolution, height=args.resolution)

    def log_ppo(r: Any) -> None:
        if r.update % 10 == 0:
            console.print(
                f"  ppo update {r.update}: {r.env_steps} steps, {r.fps:.0f} steps/s, success {r.success:.2f}, "
                f"spl {r.spl:.2f}, return {r.episode_return:.2f}, entropy {r.entropy:.2f}"
            )

    ppo = train_ppo(train_eps, train_scenes, ppo_cfg, out / "ppo", log=log_ppo)
    stage("train_ppo", t0)

    # 5. evaluation ------------------------------------------------------------------------
    agents: list[tuple[str, Any, VisualConfig | None]] = [
        ("bc", BCAgent(bc.policy, "bc"), visual),
        ("bc_dagger", BCAgent(dagger.policy, "bc_dagger"), visual),
        # Sampled actions, as habitat-baselines evaluates PPO; argmax actions as a second row
        # (a greedy recurrent policy can loop, e.g. never pick STOP).
        ("ppo", PPOAgent(ppo.model, deterministic=False, seed=args.seed), ppo_visual),
        ("ppo_greedy", PPOAgent(ppo.model, deterministic=True, name="ppo_greedy"), ppo_visual),
        ("classical", ClassicalAgent(ClassicalConfig(seed=args.seed)),
         VisualConfig(sensors=("depth",), width=args.classical_resolution, height=args.classical_resolution)),
        ("random", RandomAgent(seed=args.seed), None),
        ("forward", ForwardOnlyAgent(seed=args.seed), None),
    ]
    runs: dict[str, Any] = {}
    for name, agent, vis in agents:
        t0 = time.perf_counter()
        run_dir = out / "runs" / name
        log_path = run_dir / "trajectories.jsonl"
        if log_path.exists():
            log_path.unlink()  # a fresh model each run: never resume another model's log
        run_dir.mkdir(parents=True, exist_ok=True)
        res = evaluate(agent, "pointnav", val_eps, val_scenes, batch_size=args.eval_batch, log_path=log_path, visual=vis, seed=args.seed)
        write_outputs(res, run_dir, {"task": "pointnav", "agent": name, "split": "val_unseen"})
        runs[name] = res.summary
        stage(f"eval_{name}", t0)
        console.print("  " + ", ".join(f"{k} {_fmt(res.summary[k])}" for k in ("success", "spl", "distance_to_goal")))

    # 6. outputs ---------------------------------------------------------------------------
    curves = _plots(results_dir, bc.history, dagger.history, ppo.history)
    total = round(time.perf_counter() - t_all, 1)
    doc: dict[str, Any] = {
        "benchmark": "pointnav",
        "command": _command(args),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__, "torch_threads": 1},
        "dataset": {
            "houses": spec.houses, "episodes_per_house": spec.episodes, "seed": spec.seed, "rooms": list(spec.rooms),
            "train_episodes": len(train_eps), "val_unseen_episodes": len(val_eps),
            "val_unseen_scenes": sorted(val_scenes),
        },
        "demonstrations": {
            "train": train_demos.stats.to_dict(), "val_unseen": val_demos.stats.to_dict(), "cap": args.demo_cap,
            "resolution": args.resolution, "sensors": ["depth"],
        },
        "bc": {
            "config": asdict(bc_cfg), "parameters": count_parameters(bc.policy),
            "teacher_forcing_step_accuracy_val_unseen": bc_tf_acc, "history": [asdict(r) for r in bc.history],
        },
        "dagger": {
            "config": asdict(dagger_cfg), "teacher_forcing_step_accuracy_val_unseen": dagger_tf_acc,
            "iterations": dagger.iterations, "history": [asdict(r) for r in dagger.history],
        },
        "ppo": {
            "config": asdict(ppo_cfg), "parameters": count_parameters(ppo.model),
            "final_fps": ppo.history[-1].fps, "history": [asdict(r) for r in ppo.history],
        },
        "results": runs,
        "wall_seconds": {**timings, "total": total},
        "figures": curves,
    }
    (results_dir / "pointnav.json").write_text(json.dumps(doc, indent=2, default=str) + "\n")
    (results_dir / "pointnav.md").write_text(_markdown(doc))
    console.print(f"wrote {results_dir / 'pointnav.md'} and .json ({total:.0f} s in all)")
    return doc


def _plots(results_dir: Path, bc_hist: list[Any], dagger_hist: list[Any], ppo_hist: list[Any]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = []
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    rows = list(bc_hist) + list(dagger_hist)
    x = np.arange(1, len(rows) + 1)
    for key, ax, label in (("loss", axes[0], "NLL per step"), ("accuracy", axes[1], "step accuracy (teacher forcing)")):
        ax.plot(x, [getattr(r, f"train_{key}") for r in rows], "o-", label="train")
        ax.plot(x, [getattr(r, f"val_{key}") for r in rows], "s-", label="val_unseen")
        if dagger_hist:
            ax.axvline(len(bc_hist) + 0.5, color="grey", ls="--", lw=1)
            ax.text(len(bc_hist) + 0.6, ax.get_ylim()[1], "DAgger ->", va="top", fontsize=8, color="grey")
        ax.set_xlabel("epoch")
        ax.set_ylabel(label)
        ax.legend()
    fig.suptitle("PointNav behaviour cloning (then DAgger iterations)")
    fig.tight_layout()
    p = results_dir / "pointnav_bc_curves.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    names.append(p.name)

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    steps = np.array([r.env_steps for r in ppo_hist])

    def smooth(v: list[float], k: int = 10) -> np.ndarray:
        a = np.array(v, dtype=float)
        out = np.full_like(a, np.nan)
        for i in range(len(a)):
            w = a[max(0, i - k + 1) : i + 1]
            w = w[np.isfinite(w)]
            out[i] = w.mean() if len(w) else np.nan
        return out

    axes[0].plot(steps, smooth([r.success for r in ppo_hist]), label="success")
    axes[0].plot(steps, smooth([r.spl for r in ppo_hist]), label="SPL")
    axes[0].set_ylabel("training episodes (moving mean of 10 updates)")
    axes[0].legend()
    axes[1].plot(steps, smooth([r.episode_return for r in ppo_hist]), color="C2")
    axes[1].set_ylabel("episode return")
    for ax in axes:
        ax.set_xlabel("environment steps")
    fig.suptitle("PointNav PPO (depth + GPS+compass)")
    fig.tight_layout()
    p = results_dir / "pointnav_ppo_curve.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    names.append(p.name)
    return names


def _markdown(doc: dict[str, Any]) -> str:
    r = doc["results"]
    d = doc["dataset"]
    w = doc["wall_seconds"]
    lines = [
        "# PointNav benchmark",
        "",
        f"Command: `{doc['command']}` on {doc['machine']['cpus']} CPU cores ({doc['machine']['platform']}), "
        f"torch {doc['machine']['torch']}. Total wall time {w['total'] / 60:.1f} min.",
        "",
        f"Episodes: {d['val_unseen_episodes']} val_unseen PointNav episodes in {len(d['val_unseen_scenes'])} houses never "
        f"seen in training ({d['train_episodes']} training episodes in the other houses). Every agent runs the same "
        "episodes; values are means with 95% intervals: Wilson score intervals for success (and any other metric whose "
        "per-episode values are all 0 or 1), percentile bootstrap with 1000 resamples otherwise. Learned agents see depth "
        f"({doc['demonstrations']['resolution']}x{doc['demonstrations']['resolution']}) and GPS+compass only; the "
        "classical agent sees depth and its pose from the simulator.",
        "",
        "| agent | success | SPL | soft SPL | distance to goal (m) | steps | collisions |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in ("bc", "bc_dagger", "ppo", "ppo_greedy", "classical", "random", "forward"):
        if name not in r:
            continue
        s = r[name]
        lines.append(
            f"| {name} | " + " | ".join(_fmt(s[k], 1 if k in ("steps", "collisions") else 3) for k in TABLE) + " |"
        )
    bc, dg, ppo = doc["bc"], doc["dagger"], doc["ppo"]
    lines += [
        "",
        "## Behaviour cloning",
        "",
        f"Step accuracy under teacher forcing on the val_unseen expert trajectories: BC "
        f"{bc['teacher_forcing_step_accuracy_val_unseen']:.3f}, BC+DAgger {dg['teacher_forcing_step_accuracy_val_unseen']:.3f} "
        f"(training demonstrations: {doc['demonstrations']['train']['kept']} trajectories, "
        f"{doc['demonstrations']['train']['steps']} steps; {doc['demonstrations']['train']['dropped_over_cap']} dropped "
        f"over the {doc['demonstrations']['cap']}-step cap). BC model: {bc['parameters']:,} parameters "
        "(ResNet-shaped CNN, linear block with ReLU/BatchNorm/dropout, 3-layer LSTM hidden 140, embed 300, dropout 0.3).",
        "",
        "DAgger iterations (beta = expert probability per step in the rollouts, data aggregated):",
        "",
        "| iteration | beta | rollouts | rollout steps | steps off the expert's action | rollout success | aggregate trajectories | seconds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for it in dg["iterations"]:
        lines.append(
            f"| {it['iteration']} | {it['beta']:.3f} | {it['kept']} | {it['steps']} | {it['steps'] - it['expert_steps']} | "
            f"{it['rollout_success_rate']:.2f} | {it['aggregate_trajectories']} | {it['collect_seconds'] + it['train_seconds']:.0f} |"
        )
    lines += [
        "",
        "## Wall time of each stage (s)",
        "",
        "| " + " | ".join(w) + " |",
        "|" + "---|" * len(w),
        "| " + " | ".join(f"{v:.0f}" for v in w.values()) + " |",
        "",
        f"PPO: {ppo['config']['total_steps']:,} environment steps at {ppo['final_fps']:.0f} steps/s (one process, "
        f"torch on 1 thread), {ppo['parameters']:,} parameters, learning rate {ppo['config']['learning_rate']:g} "
        f"(linearly annealed), {ppo['config']['num_envs']} environments x {ppo['config']['rollout_steps']} steps per "
        f"update, training episodes capped at {ppo['config']['max_episode_steps']} steps. Row `ppo` samples its "
        "actions from the policy (as habitat-baselines evaluates PPO); `ppo_greedy` takes the most likely action.",
        "",
        "Figures: " + ", ".join(f"[{f}]({f})" for f in doc["figures"]),
        "",
    ]
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    run_bench(args)
    return 0


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out/bench/pointnav", help="work folder: dataset, demos, checkpoints, run logs")
    p.add_argument("--results", default="benchmarks/results", help="where pointnav.md/.json and the PNGs go")
    p.add_argument("--houses", type=int, default=30, help="houses in the dataset (70%% train, 10%% val_unseen)")
    p.add_argument("--episodes", type=int, default=40, help="PointNav episodes per house and split")
    p.add_argument("--max-val", type=int, default=None, help="evaluate only the first N val_unseen episodes")
    p.add_argument("--resolution", type=int, default=32, help="depth image size of the learned agents")
    p.add_argument("--classical-resolution", type=int, default=64, help="depth image size of the classical agent")
    p.add_argument("--demo-cap", type=int, default=300, help="drop demonstrations longer than this many steps")
    p.add_argument("--bc-epochs", type=int, default=8)
    p.add_argument("--dagger-iterations", type=int, default=3)
    p.add_argument("--dagger-episodes", type=int, default=200, help="learner rollouts per DAgger iteration")
    p.add_argument("--dagger-epochs", type=int, default=2, help="epochs on the aggregate per DAgger iteration")
    p.add_argument("--dagger-cap", type=int, default=200, help="steps kept per DAgger rollout")
    p.add_argument("--ppo-steps", type=int, default=500_000, help="PPO environment steps")
    p.add_argument("--eval-batch", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_run)


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (options that differ from the defaults)."""
    p = argparse.ArgumentParser()
    configure(p)
    defaults = vars(p.parse_args([]))
    opts = [f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k in defaults and k != "func" and v != defaults[k]]
    return " ".join(["lingonav bench pointnav", *opts])
