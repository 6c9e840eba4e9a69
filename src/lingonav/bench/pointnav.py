"""``lingonav bench pointnav``: BC, BC+DAgger, PPO, the classical planners, Active Neural SLAM,
frontier exploration and baselines on the same episodes, and an exploration table.

Steps (each timed; everything lands in ``--out``, the tables in ``--results``):

1. a PointNav dataset of procedural houses (``train`` houses for learning, ``val_unseen``
   houses for validation: BC's held-out loss, teacher-forced step accuracy, the learned
   modules' held-out reports), and a separate **test set** of ``--test-houses`` houses
   (``--test-episodes`` each) generated from the next dataset seed, so none of its houses is
   in the dataset: every number in the agent, exploration and data-size tables is measured
   there, and ``MIN_DECIDING_HOUSES`` of them are needed to decide a finding;
2. expert demonstrations of the train episodes and of the val_unseen episodes (the latter
   only to measure step accuracy under teacher forcing);
3. behaviour cloning (:mod:`lingonav.training.bc`), then DAgger starting from a copy of it;
4. recurrent PPO (:mod:`lingonav.training.ppo`) on depth + GPS+compass, the same 6 actions;
   then the seed's RGB model: BC on a frozen ResNet-18 pre-trained without labels on rendered
   views (SimCLR) or loaded from ``--rgb-weights``, 2 FC + ReLU + BN, the 3-layer LSTM;
   then Active Neural SLAM (:mod:`lingonav.agents.active_neural_slam`: neural mapper, pose
   estimator, PPO global policy; sized by the ``--ans-*`` options);
5. closed-loop evaluation on the same test episodes under each noise setting
   (``--noise-settings``; :mod:`lingonav.tasks.noise`: ``clean``, and ``noisy`` = Habitat
   Challenge 2020 actuation and sensors): BC, BC+DAgger, PPO, ``classical_estimated_pose``
   (:class:`~lingonav.agents.classical.EstimatedPoseClassicalAgent`, observations only),
   ``classical_oracle_pose`` (:class:`~lingonav.agents.classical.ClassicalAgent`, privileged:
   the simulator's pose), ``active_neural_slam`` (the point goal as its long-term goal),
   ``frontier`` (:class:`~lingonav.agents.frontier.FrontierAgent`, goal-biased frontiers),
   random and forward-only: Success, SPL, distance to goal, mean and 95% interval (Wilson
   score interval for a 0/1 rate, percentile bootstrap otherwise);
5b. exploration (``--explore-noise``, ``--explore-steps``, ``--explore-episodes`` starts of the
   test episodes spread over the houses): explored free area in m^2
   (:func:`lingonav.agents.exploration.coverage_curve`, from the true trajectories) of Active
   Neural SLAM, Active Neural SLAM with random long-term goals (the global policy's ablation),
   nearest-frontier exploration and random actions, mean and bootstrap interval;
6. the data-size curve: BC trained on the first N demonstrations of one shuffled pool for each
   N in ``--data-sizes`` (the seed's "more data would help"), evaluated closed loop, clean;
7. findings decided by paired differences on the same episodes with a cluster (house)
   bootstrap: holds (interval above 0), reversed (below 0) or undecided;
8. ``<stem>.md`` / ``<stem>.json`` (with the run's ``size`` and settings) and figures; the
   stem is ``pointnav``, plus ``_<size>`` for a reduced size and ``_ans`` for ``--ans-only``
   (or ``--name``).

``--resume`` continues an interrupted run in the same ``--out``: every finished stage
(the RGB model, Active Neural SLAM, each evaluation, the exploration table, the data-size
curve) is kept in ``out/stages/<stage>.pt`` with the options it was made with and reused when
they are the same (a stage made with other options, or by another lingonav version, runs
again); BC, DAgger and PPO continue inside their training from their own checkpoints
(:mod:`lingonav.training.resume`; other options are an error there). The results record which
stages were reused (``"resumed_stages"``) and the seconds each took when it ran; for BC and
DAgger ``"training_seconds_from_logs"`` adds up the seconds of every epoch and rollout their
logs hold, across the runs that made them (PPO's only when it was not resumed). The test-set
options (``--test-houses``, ``--test-episodes``, ``--max-test``) are not part of the training
stages' key: evaluating on another test set reuses the trained models.

``--jobs N`` runs the stages after the dataset in N processes: this one starts N - 1 helpers of
the same command (logs in ``out/worker<k>.log``), and each process takes the next stage nobody
has claimed (a ``flock`` on ``out/stages/.<stage>.claim``) and reads the others' back: the demonstrations,
then PPO, BC + DAgger, the RGB model and Active Neural SLAM side by side, then every
evaluation, the exploration table and the data-size curve. The results are the ones one
process computes (tested); the report's ``stage_seconds`` still add up every stage, and
``wall_seconds.total`` is the elapsed time.

``--size small`` shrinks every stage to a few minutes on 2 cores (its numbers are a smoke test
of the pipeline, not results); the default size is the benchmark. ``--ans-only`` runs the
dataset, Active Neural SLAM, the classical planners, frontier, the baselines, the exploration
table and their findings, and skips BC, DAgger, PPO, the RGB model and the data-size curve.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import os
import platform
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

TABLE = ("success", "spl", "soft_spl", "distance_to_goal", "steps", "collisions")
#: Fewest test houses on which a finding is decided; with fewer its interval is reported and the
#: verdict is "undecided" (a cluster bootstrap over 3 houses has 10 distinct resamples).
MIN_DECIDING_HOUSES = 10

#: Options that choose only the test set: the training stages' cache key leaves them out.
TEST_SET_OPTIONS = ("test_houses", "test_episodes", "max_test")
#: Options that change no stage's result (how the work is spread), left out of every key.
SCHEDULING_OPTIONS = ("jobs", "worker", "run_token")
#: Stages that train a model on the training houses (their key leaves out :data:`TEST_SET_OPTIONS`).
TRAINING_STAGES = ("demonstrations", "train_ppo", "train_bc_dagger", "train_bc_rgb_frozen", "train_active_neural_slam")

#: Option values of ``--size small`` (applied to the options left at their defaults).
SIZES: dict[str, dict[str, Any]] = {
    "default": {},
    "small": {
        "houses": 30, "episodes": 6, "test_houses": 10, "test_episodes": 2, "bc_epochs": 2, "dagger_iterations": 1, "dagger_episodes": 20, "dagger_epochs": 1,
        "ppo_steps": 16384, "data_sizes": "25,50,100", "data_size_min_updates": 20, "rgb_pretrain_views": 400,
        "rgb_pretrain_steps": 10, "explore_steps": 250, "explore_episodes": 9, "ans_collect_steps": 80,
        "ans_mapper_epochs": 3, "ans_pose_epochs": 4, "ans_ppo_updates": 30, "ans_heldout_steps": 40,
    },
}

#: Display names of the rows; the classical oracle is privileged and says so.
LABELS = {
    "bc": "BC", "bc_dagger": "BC + DAgger", "bc_rgb_frozen": "BC (RGB, frozen ResNet-18)", "ppo": "PPO (sampled)", "ppo_greedy": "PPO (greedy)",
    "classical_estimated_pose": "classical (estimated pose)", "classical_oracle_pose": "classical (oracle pose) [privileged]",
    "random": "random", "forward": "forward only",
    "active_neural_slam": "Active Neural SLAM", "frontier": "frontier exploration (goal-biased on PointNav)",
    "active_neural_slam_random_goals": "Active Neural SLAM, random long-term goals",
}
#: Display names of the exploration table's rows.
EXPLORE_LABELS = {
    "active_neural_slam": "Active Neural SLAM (PPO global policy)", "active_neural_slam_random_goals": "Active Neural SLAM, random long-term goals",
    "frontier": "frontier exploration (nearest frontier)", "random": "random actions (no STOP)",
}


class _StageCache:
    """Finished stages of a run in ``out/stages/<name>.pt`` (see ``--resume`` in the module docstring).

    Every stage is written; with ``resume`` a stage whose file holds the same key (the run's
    options and the lingonav version; a training stage's without the test-set options) is read
    back instead of run. Under ``--jobs`` a stage is also read back when a process of the same
    run (``run_token``) wrote it. The files are pickles (``torch.save``) made by this command:
    read them only from folders you wrote yourself.
    """

    def __init__(self, out: Path, args: argparse.Namespace, resume: bool) -> None:
        import lingonav

        skip = {"func", "out", "results", "resume", "name", *SCHEDULING_OPTIONS}
        self.dir = out / "stages"
        self.key = {"lingonav": lingonav.__version__, **{k: v for k, v in sorted(vars(args).items()) if k not in skip}}
        self.training_key = {k: v for k, v in self.key.items() if k not in TEST_SET_OPTIONS}
        self.resume = resume
        self.run_token = getattr(args, "run_token", None)
        self.reused: list[str] = []
        self._claims: dict[str, int] = {}  # stage -> the descriptor holding its lock

    def key_for(self, name: str) -> dict[str, Any]:
        """The options stage ``name`` depends on (training stages: all but the test set's)."""
        return self.training_key if name in TRAINING_STAGES else self.key

    def get(self, name: str) -> tuple[Any, float] | None:
        """``(value, seconds it took)`` of stage ``name`` when it can be reused, else ``None``."""
        import torch

        path = self.dir / f"{name}.pt"
        if not path.is_file():
            return None
        saved = torch.load(path, map_location="cpu", weights_only=False)
        if not isinstance(saved, dict) or saved.get("key") != self.key_for(name):
            return None
        this_run = self.run_token is not None and saved.get("run") == self.run_token
        if not (self.resume or this_run):
            return None
        if not this_run and name not in self.reused:  # (--jobs looks a stage up twice: before claiming, then to read it)
            self.reused.append(name)
        return saved["value"], float(saved["seconds"])

    def put(self, name: str, value: Any, seconds: float) -> None:
        import torch

        self.dir.mkdir(parents=True, exist_ok=True)
        tmp = self.dir / f".{name}.pt.{os.getpid()}.tmp"
        torch.save({"key": self.key_for(name), "value": value, "seconds": seconds, "run": self.run_token}, tmp)
        os.replace(tmp, self.dir / f"{name}.pt")

    def claim(self, name: str) -> bool:
        """Take stage ``name`` for this process (``--jobs``): False when another process holds it.
        The claim is a ``flock`` on ``stages/.<name>.claim`` (:func:`lingonav.outdir.try_lock`):
        the kernel gives it back when its process ends, however it ends."""
        from lingonav.outdir import try_lock

        if name in self._claims:
            return True
        self.dir.mkdir(parents=True, exist_ok=True)
        fd = try_lock(self.dir / f".{name}.claim")
        if fd is None:
            return False
        self._claims[name] = fd
        return True

    def release(self, name: str) -> None:
        from lingonav.outdir import unlock

        fd = self._claims.pop(name, None)
        if fd is not None:
            unlock(fd)


def _run_stages(
    stages: dict[str, Any], cached: Any, cache: _StageCache, parallel: bool, poll_s: float = 2.0
) -> dict[str, Any]:
    """Every stage of ``stages`` (``name -> compute``), in order; with ``parallel`` (``--jobs``)
    a stage another process has claimed is left for later and read back once it is written."""
    if not parallel:
        return {name: cached(name, compute) for name, compute in stages.items()}
    done: dict[str, Any] = {}
    while len(done) < len(stages):
        progressed = False
        for name, compute in stages.items():
            if name in done:
                continue
            hit = cache.get(name)
            if hit is not None:
                done[name] = cached(name, compute, hit)  # (records its time)
            elif cache.claim(name):
                try:  # (read back if another process finished it between the look and the claim)
                    done[name] = cached(name, compute)
                finally:
                    cache.release(name)
            else:
                continue
            progressed = True
            break  # back to the first stage: what the others finished meanwhile comes first
        if not progressed:
            time.sleep(poll_s)
    return {name: done[name] for name in stages}


def _start_helpers(args: argparse.Namespace, out: Path, console: Any) -> list[Any]:
    """``--jobs N``: N - 1 processes of this command that share the stages (see the module docstring)."""
    import subprocess
    import sys

    procs = []
    # (--resume only when this run has it: a helper reads this run's stages by its token)
    argv = _argv(args) + ["--out", str(out), "--results", str(out / "worker_results"), "--run-token", str(args.run_token)]
    for k in range(1, int(args.jobs)):
        log = open(out / f"worker{k}.log", "w")  # noqa: SIM115 - kept open for the child's lifetime
        procs.append(subprocess.Popen([sys.executable, "-m", "lingonav", "bench", "pointnav", *argv, "--worker", str(k)],
                                      stdout=log, stderr=subprocess.STDOUT))
        console.print(f"  helper {k}: pid {procs[-1].pid}, log {out / f'worker{k}.log'}")
    return procs


def _fmt(s: dict[str, float], digits: int = 3) -> str:
    return f"{s['mean']:.{digits}f} [{s['lo']:.{digits}f}, {s['hi']:.{digits}f}]"


def _apply_size(args: argparse.Namespace) -> argparse.Namespace:
    """``args`` with the ``--size`` preset filling every option left at its default."""
    p = argparse.ArgumentParser()
    configure(p)
    defaults = vars(p.parse_args([]))
    out = copy.copy(args)
    for k, v in SIZES[args.size].items():
        if getattr(args, k) == defaults[k]:
            setattr(out, k, v)
    return out


def _int_list(text: str) -> list[int]:
    vals = [int(v) for v in str(text).split(",") if v.strip()]
    if not vals or any(v <= 0 for v in vals):
        raise ValueError(f"--data-sizes needs positive integers separated by commas, got {text!r}")
    return sorted(set(vals))


def _evaluate(
    agent: Any, episodes: list[Any], scenes: dict[str, Any], visual: Any, task_config: Any, batch_size: int, seed: int,
    run_dir: Path, meta: dict[str, Any],
) -> Any:
    """Run ``agent`` on ``episodes`` under ``task_config`` (the runner's loop and summaries), write its run dir."""
    from lingonav.evaluation.runner import EvalResult, summarize_results, write_outputs
    from lingonav.tasks.loop import describe_agent, run_episodes
    from lingonav.tasks.registry import make_batch

    batch = make_batch("pointnav", scenes, min(batch_size, len(episodes)), visual=visual, seed=seed, config=task_config)
    results = [rec for _, _, rec in run_episodes(batch, agent, episodes) if rec is not None]
    order = {e.episode_id: k for k, e in enumerate(episodes)}
    results.sort(key=lambda r: order[r["episode_id"]])
    res = EvalResult(results, summarize_results(results, seed), {}, 0)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_outputs(res, run_dir, {**meta, **describe_agent(agent)})
    return res


def _finding(
    name: str, claim: str, a: list[dict[str, Any]], b: list[dict[str, Any]], metric: str, seed: int,
    get: Any = None, get_b: Any = None,
) -> dict[str, Any]:
    """A paired comparison of two runs on the same episodes: ``a - b`` on ``metric``, cluster bootstrap over houses.

    ``get(record, metric)`` reads a record's value (default: ``record["metrics"][metric]``);
    ``get_b(record)``, when given, reads ``b``'s value instead (two measures of the same records).
    """
    from lingonav.metrics.core import paired_difference

    read = get or (lambda r, m: float(r["metrics"][m]))
    by_b = {r["episode_id"]: r for r in b}
    pairs = [(r, by_b[r["episode_id"]]) for r in a if r["episode_id"] in by_b]
    va = [read(x, metric) for x, _ in pairs]
    vb = [float(get_b(y)) if get_b is not None else read(y, metric) for _, y in pairs]
    houses = [x["scene_id"] for x, _ in pairs]
    n_houses = len(set(houses))
    out: dict[str, Any] = {"finding": name, "claim": claim, "metric": metric, "episodes": len(pairs), "houses": n_houses}
    if n_houses < 2:
        return {**out, "verdict": "undecided", "reason": "fewer than two houses"}
    d = paired_difference(va, vb, clusters=houses, seed=seed)
    out["difference"] = {"mean": d.mean, "lo": d.lo, "hi": d.hi, "method": d.method}
    side = "holds" if d.lo > 0 else "reversed" if d.hi < 0 else "undecided"
    if n_houses < MIN_DECIDING_HOUSES:
        # A bootstrap over a handful of houses has few distinct resamples and covers far less
        # than its nominal 95%: the interval is shown, the finding is not decided on it.
        return {**out, "verdict": "undecided", "interval_side": side,
                "reason": f"{n_houses} houses: a cluster bootstrap decides nothing under {MIN_DECIDING_HOUSES}"}
    return {**out, "verdict": side}


def run_bench(args: argparse.Namespace) -> dict[str, Any]:
    """Run the whole benchmark (or, with ``--ans-only``, the Active Neural SLAM / exploration part);
    returns the JSON document written to ``<stem>.json``."""
    import torch

    from lingonav.agents.active_neural_slam import ActiveNeuralSLAMAgent
    from lingonav.agents.baselines import ForwardOnlyAgent, RandomAgent
    from lingonav.agents.classical import (
        ClassicalAgent,
        ClassicalConfig,
        EstimatedPoseClassicalAgent,
    )
    from lingonav.agents.frontier import FrontierAgent, FrontierConfig
    from lingonav.agents.pointnav_models import (
        ActorCriticConfig,
        BCPolicyConfig,
        PolicyInputConfig,
        count_parameters,
    )
    from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
    from lingonav.tasks.batch import VisualConfig
    from lingonav.tasks.loop import describe_agent
    from lingonav.tasks.pointnav import (
        POINTNAV,
        PointNavConfig,
        sample_pointnav_episodes,
    )
    from lingonav.training.bc import (
        BCAgent,
        BCConfig,
        DAggerConfig,
        run_epoch,
        train_bc,
        train_dagger,
    )
    from lingonav.training.demos import DemoConfig, collect_demonstrations
    from lingonav.training.ppo import PPOAgent, PPOConfig, train_ppo
    from lingonav.ui import console as make_console

    args = _apply_size(args)
    full = not args.ans_only
    data_sizes = _int_list(args.data_sizes)
    settings = [s.strip() for s in str(args.noise_settings).split(",") if s.strip()]
    task_configs = {name: PointNavConfig(noise=name) for name in settings}  # validates the names
    explore_cfg = PointNavConfig(noise=args.explore_noise, max_steps=args.explore_steps)
    console = make_console()
    out = Path(args.out)
    results_dir = Path(args.results)
    results_dir.mkdir(parents=True, exist_ok=True)
    stem = _stem(args)
    t_all = time.perf_counter()
    timings: dict[str, float] = {}

    def stage(name: str, t0: float) -> None:
        timings[name] = round(time.perf_counter() - t0, 1)
        console.print(f"[bold]{name}[/]: {timings[name]:.1f} s")

    if int(args.jobs) > 1 and args.run_token is None:
        import uuid

        args.run_token = uuid.uuid4().hex  # what this run's processes write, they read back without --resume
    cache = _StageCache(out, args, bool(args.resume))
    # Trainers that continue from their own checkpoints: their stage time above is only this
    # run's share, so the seconds their logs record (every epoch / update, across runs) go beside it.
    resumed_training = [name for name, d in (("train_bc", "bc"), ("train_dagger", "dagger"), ("train_ppo", "ppo"))
                        if args.resume and (out / d / "checkpoint.pt").is_file()]  # fmt: skip
    training_seconds: dict[str, float] = {}

    def cached(name: str, compute: Any, hit: tuple[Any, float] | None = None) -> Any:
        """Stage ``name``: reused from an interrupted run (``--resume``) or computed, timed and kept
        (``hit``: what the caller has just read back with ``cache.get``)."""
        hit = hit if hit is not None else cache.get(name)
        if hit is not None:
            timings[name] = round(hit[1], 1)
            where = f"reused from {cache.dir}" if name in cache.reused else "made by another process of this run (--jobs)"
            console.print(f"[bold]{name}[/]: {where} (took {hit[1]:.1f} s)")
            return hit[0]
        t0 = time.perf_counter()
        value = compute()
        stage(name, t0)
        cache.put(name, value, timings[name])
        return value

    # 1. dataset --------------------------------------------------------------------------
    t0 = time.perf_counter()
    data_dir = out / "data"
    spec = DatasetSpec(tasks=("pointnav",), houses=args.houses, episodes=args.episodes, seed=args.seed, rooms=(5, 9))
    if not (data_dir / "dataset.json").exists():
        generate_dataset(spec, data_dir)
    ds = Dataset(data_dir)
    train_eps = ds.episodes("pointnav", "train")
    val_eps = ds.episodes("pointnav", "val_unseen")
    train_scenes = ds.scenes_for(train_eps)
    val_scenes = ds.scenes_for(val_eps)
    test_eps, test_scenes = _test_set(args, spec)
    if args.max_test is not None:
        test_eps = test_eps[: args.max_test]
        test_scenes = {k: v for k, v in test_scenes.items() if k in {e.scene_id for e in test_eps}}
    stage("dataset", t0)

    inputs = PolicyInputConfig(sensors=("depth",), resolution=args.resolution)
    visual = VisualConfig(sensors=("depth",), width=args.resolution, height=args.resolution)
    classical_visual = VisualConfig(sensors=("depth",), width=args.classical_resolution, height=args.classical_resolution)
    doc_parts: dict[str, Any] = {}
    curves: list[str] = []

    # From here on, stages can run side by side (--jobs): helpers start once the dataset is on
    # disk (every process reads it; two generating it at once would collide).
    parallel = int(args.jobs) > 1 or int(args.worker) > 0
    helpers = _start_helpers(args, out, console) if int(args.jobs) > 1 and int(args.worker) == 0 else []

    training: dict[str, Any] = {}
    if full:
        # 2. demonstrations (one process collects them; the others read them from their folders)
        demo_cfg = DemoConfig(sensors=("depth",), resolution=args.resolution, max_steps=args.demo_cap, seed=args.seed)

        def demonstrations(show: bool = True) -> tuple[Any, Any]:
            return (collect_demonstrations(train_eps, train_scenes, out / "demos" / "train", demo_cfg, show_progress=show),
                    collect_demonstrations(val_eps, val_scenes, out / "demos" / "val_unseen", demo_cfg, show_progress=show))

        def collect_both() -> None:  # the stage's value: none (they are in their folders)
            demonstrations()

        _run_stages({"demonstrations": collect_both}, cached, cache, parallel)
        train_demos, val_demos = demonstrations(show=False)

        # 3. behaviour cloning, then DAgger from a copy of it
        bc_cfg = BCConfig(policy=BCPolicyConfig(inputs=inputs), epochs=args.bc_epochs, seed=args.seed)
        dagger_cfg = DAggerConfig(
            bc=bc_cfg, iterations=args.dagger_iterations, episodes_per_iteration=args.dagger_episodes,
            epochs_per_iteration=args.dagger_epochs,
            rollout=DemoConfig(sensors=("depth",), resolution=args.resolution, max_steps=args.dagger_cap), seed=args.seed,
        )
        # 4. PPO
        ppo_cfg = PPOConfig(policy=ActorCriticConfig(inputs=inputs), total_steps=args.ppo_steps, seed=args.seed)

        def log_epoch(r: Any) -> None:
            console.print(
                f"  {r.phase} epoch {r.epoch}: train loss {r.train_loss:.3f} acc {r.train_accuracy:.3f} | "
                f"val_unseen loss {r.val_loss:.3f} acc {r.val_accuracy:.3f} ({r.seconds:.0f} s)"
            )

        def log_ppo(r: Any) -> None:
            if r.update % 10 == 0:
                console.print(
                    f"  ppo update {r.update}: {r.env_steps} steps, {r.fps:.0f} steps/s, success {r.success:.2f}, "
                    f"spl {r.spl:.2f}, return {r.episode_return:.2f}, entropy {r.entropy:.2f}"
                )

        def bc_and_dagger() -> dict[str, Any]:
            t0 = time.perf_counter()
            bc = train_bc(train_demos.trajectories, val_demos.trajectories, bc_cfg, out / "bc", log=log_epoch, resume=args.resume)
            t1 = time.perf_counter()
            dagger = train_dagger(
                copy.deepcopy(bc.policy), train_demos.trajectories, val_demos.trajectories, train_eps, train_scenes,
                dagger_cfg, out / "dagger", log=lambda s: console.print(f"  dagger: {s}"), resume=args.resume,
            )
            for r in dagger.history:
                log_epoch(r)
            return {"bc": bc, "dagger": dagger, "seconds": {"train_bc": t1 - t0, "train_dagger": time.perf_counter() - t1}}

        training = {
            "train_ppo": lambda: train_ppo(train_eps, train_scenes, ppo_cfg, out / "ppo", log=log_ppo, resume=args.resume),
            "train_bc_dagger": bc_and_dagger,
        }

    # 4b. BC on RGB through a frozen ResNet-18 (pre-trained here without labels, or local weights)
    # 4c. Active Neural SLAM: mapper, pose estimator, global policy
    # (the costliest first, so that --jobs starts it first)
    trained = _run_stages({
        **training,
        **({"train_bc_rgb_frozen": lambda: _train_bc_rgb_frozen(args, train_eps, train_scenes, val_eps, val_scenes, out, console)}
           if full else {}),
        "train_active_neural_slam": lambda: _train_ans(args, train_eps, train_scenes, val_eps, val_scenes, console),
    }, cached, cache, parallel)  # fmt: skip
    rgb = trained.get("train_bc_rgb_frozen")
    ans = trained["train_active_neural_slam"]
    if full:
        bc, dagger, ppo = trained["train_bc_dagger"]["bc"], trained["train_bc_dagger"]["dagger"], trained["train_ppo"]
        for name, seconds in trained["train_bc_dagger"]["seconds"].items():
            timings[name] = round(seconds, 1)
        timings.pop("train_bc_dagger", None)  # its two parts are timed on their own
        _, bc_tf_acc, _ = run_epoch(bc.policy, val_demos.trajectories, bc_cfg.batch_size)
        _, dagger_tf_acc, _ = run_epoch(dagger.policy, val_demos.trajectories, bc_cfg.batch_size)
        training_seconds = {
            "train_bc": round(sum(r.seconds for r in bc.history), 1),
            "train_dagger": round(sum(r.seconds for r in dagger.history)
                                  + sum(float(i.get("collect_seconds", 0.0)) for i in dagger.iterations), 1),
        }  # fmt: skip
        if "train_ppo" not in resumed_training:  # PPO's log has throughput since its last start, not durations
            training_seconds["train_ppo"] = timings["train_ppo"]

    # 5. evaluation under each noise setting -------------------------------------------------------
    def agents_for(setting: str) -> list[tuple[str, Any, Any]]:
        rows: list[tuple[str, Any, Any]] = []
        if full:
            rows += [
                ("bc", BCAgent(bc.policy, "bc"), visual),
                ("bc_dagger", BCAgent(dagger.policy, "bc_dagger"), visual),
                # Sampled actions, as habitat-baselines evaluates PPO; argmax actions as a second row
                # (a greedy recurrent policy can loop, e.g. never pick STOP).
                ("ppo", PPOAgent(ppo.model, deterministic=False, seed=args.seed), visual),
                ("ppo_greedy", PPOAgent(ppo.model, deterministic=True, name="ppo_greedy"), visual),
                ("bc_rgb_frozen", BCAgent(rgb["policy"], "bc_rgb_frozen", encoder=rgb["encoder"]), rgb["visual"]),
            ]
        rows += [
            ("classical_estimated_pose", EstimatedPoseClassicalAgent(ClassicalConfig(seed=args.seed)), classical_visual),
            ("classical_oracle_pose", ClassicalAgent(ClassicalConfig(seed=args.seed)), classical_visual),
            ("active_neural_slam", ActiveNeuralSLAMAgent(ans, mode="goal", seed=args.seed), classical_visual),
            ("frontier", FrontierAgent(FrontierConfig(classical=ClassicalConfig(seed=args.seed)), mode="goal"), classical_visual),
            ("random", RandomAgent(seed=args.seed), None),
            ("forward", ForwardOnlyAgent(seed=args.seed), None),
        ]
        return rows

    # 5b. exploration: coverage within the step budget from the same starts
    # 6. data-size curve
    # (one list of stages, so that --jobs spreads them; the costliest first)
    agents = {setting: agents_for(setting) for setting in settings}
    stages: dict[str, Any] = {}
    if full:
        stages["data_size"] = lambda: _data_size_curve(
            args, data_sizes, train_eps, train_scenes, test_eps, test_scenes, val_demos.trajectories, inputs, visual,
            task_configs.get("clean", PointNavConfig()), out, console, sample_pointnav_episodes,
        )
    stages["exploration"] = lambda: _exploration(args, ans, test_eps, test_scenes, classical_visual, explore_cfg, console)
    for setting in settings:
        for name, agent, vis in agents[setting]:
            stages[f"eval_{setting}_{name}"] = lambda agent=agent, vis=vis, name=name, setting=setting: _evaluate(
                agent, test_eps, test_scenes, vis, task_configs[setting], args.eval_batch, args.seed,
                out / "runs" / setting / name, {"task": "pointnav", "agent": name, "split": "test", "noise": setting},
            )
    done = _run_stages(stages, cached, cache, parallel)
    if int(args.worker) > 0:  # a helper: its share is on disk, the first process writes the report
        return {}
    for proc in helpers:
        proc.wait()

    runs: dict[str, dict[str, Any]] = {}
    records: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for setting in settings:
        runs[setting] = {}
        for name, agent, _vis in agents[setting]:
            res = done[f"eval_{setting}_{name}"]
            who = describe_agent(agent)
            runs[setting][name] = {
                "label": LABELS[name], "privileged": who["privileged"], "privileged_inputs": who["privileged_inputs"],
                **res.summary,
            }
            records[(setting, name)] = res.results
            console.print(f"  {setting} {name}: " + ", ".join(f"{k} {_fmt(res.summary[k])}" for k in ("success", "spl", "distance_to_goal")))
    exploration, explore_records = done["exploration"]
    curve: dict[str, Any] | None = done.get("data_size")

    # 7. findings --------------------------------------------------------------------------------
    findings: list[dict[str, Any]] = []
    for setting in settings:
        est = records[(setting, "classical_estimated_pose")]
        ansr = records[(setting, "active_neural_slam")]
        for metric in ("success", "spl"):
            orc = records[(setting, "classical_oracle_pose")]
            findings.append(_finding(
                f"oracle_pose_beats_estimated_pose_{setting}_{metric}",
                f"{setting}: the oracle pose is worth {metric} to the classical planner (oracle - estimated)", orc, est, metric, args.seed))
            for learned in ("bc", "ppo") if full else ():
                findings.append(_finding(
                    f"classical_estimated_beats_{learned}_{setting}_{metric}",
                    f"{setting}: the classical planner with estimated pose beats {learned} on {metric}",
                    est, records[(setting, learned)], metric, args.seed))
            findings.append(_finding(
                f"ans_beats_classical_estimated_{setting}_{metric}",
                f"{setting}: Active Neural SLAM beats the classical planner with estimated pose on {metric} (ANS - classical)",
                ansr, est, metric, args.seed))
            for learned in ("bc", "ppo") if full else ():
                findings.append(_finding(
                    f"ans_beats_{learned}_{setting}_{metric}", f"{setting}: Active Neural SLAM beats {learned} on {metric}",
                    ansr, records[(setting, learned)], metric, args.seed))
            findings.append(_finding(
                f"ans_beats_frontier_{setting}_{metric}",
                f"{setting}: Active Neural SLAM beats goal-biased frontier exploration on {metric}",
                ansr, records[(setting, "frontier")], metric, args.seed))
    if "clean" in settings and "noisy" in settings:
        names = ["classical_estimated_pose", "classical_oracle_pose", "active_neural_slam"] + (["bc", "ppo"] if full else [])
        for name in names:
            findings.append(_finding(
                f"noise_hurts_{name}_spl", f"actuation and sensor noise lower {name}'s SPL (clean - noisy)",
                records[("clean", name)], records[("noisy", name)], "spl", args.seed))
    ex = args.explore_noise
    for a, b, claim in (
        ("active_neural_slam", "frontier", "Active Neural SLAM covers more than frontier exploration"),
        ("active_neural_slam", "random", "Active Neural SLAM covers more than random actions"),
        ("frontier", "random", "frontier exploration covers more than random actions"),
        ("active_neural_slam", "active_neural_slam_random_goals", "the PPO global policy covers more than random long-term goals"),
    ):
        findings.append(_finding(
            f"exploration_{a}_beats_{b}", f"exploration ({ex}, {args.explore_steps} steps): {claim} (m^2)",
            explore_records[a], explore_records[b], "coverage_m2", args.seed, get=_top))
    pose_recs = [r for r in explore_records["active_neural_slam"] if "dead_reckoning_pose_error_m" in r]
    if pose_recs:
        findings.append(_finding(
            "exploration_ans_pose_beats_dead_reckoning",
            f"exploration ({ex}): the ANS pose estimate ({ans.pose_source}) is nearer the true pose than dead reckoning along "
            "the same trajectories (dead reckoning - ANS, mean position error, m)",
            pose_recs, pose_recs, "dead_reckoning_pose_error_m", args.seed, get=_top, get_b=lambda r: r["pose_error_m"]))
    if curve is not None and len(curve["rows"]) >= 2:
        small, large = curve["rows"][0], curve["rows"][-1]
        for metric in ("success", "spl"):
            findings.append(_finding(
                f"more_demonstrations_help_{metric}",
                f"BC on {large['demonstrations']} demonstrations beats BC on {small['demonstrations']} on {metric}",
                curve["records"][large["demonstrations"]], curve["records"][small["demonstrations"]], metric, args.seed))
    if curve is not None:
        curve.pop("records")
    for f in findings:
        console.print(f"  finding {f['finding']}: {f['verdict']}" + (
            f" ({f['difference']['mean']:+.3f} [{f['difference']['lo']:+.3f}, {f['difference']['hi']:+.3f}])" if "difference" in f else ""))

    # 8. outputs ---------------------------------------------------------------------------
    if full:
        curves = _plots(results_dir, bc.history, dagger.history, ppo.history, stem)
        assert curve is not None
        curves.append(_plot_data_size(results_dir, curve, stem))
        doc_parts = {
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
            "bc_rgb_frozen": rgb["report"],
            "data_size": curve,
        }
    curves.append(_plot_exploration(results_dir, exploration, stem))
    total = round(time.perf_counter() - t_all, 1)
    stage_seconds = _stage_seconds(timings, training_seconds, doc_parts.get("ppo"), resumed_training)
    doc: dict[str, Any] = {
        "benchmark": "pointnav" if full else "pointnav (Active Neural SLAM and exploration only: --ans-only)",
        "size": args.size,
        "command": _command(args),
        "settings": {k: v for k, v in vars(args).items() if k != "func"},
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__, "torch_threads": 1},
        "dataset": {
            "houses": spec.houses, "episodes_per_house": spec.episodes, "seed": spec.seed, "rooms": list(spec.rooms),
            "train_episodes": len(train_eps), "val_unseen_episodes": len(val_eps),
            "val_unseen_scenes": sorted(val_scenes),
            "test_set": {"houses": len(test_scenes), "episodes": len(test_eps), "episodes_per_house": args.test_episodes,
                         "house_seeds_from": _test_seed_base(args), "scenes": sorted(test_scenes),
                         "rule": "houses of the next dataset seed (none in the dataset), PointNav episodes of split 'test'"},
        },
        "actions": list(POINTNAV.actions),
        "noise": {name: cfg.noise_settings().describe() for name, cfg in task_configs.items()},
        **doc_parts,
        "classical": {"config": asdict(ClassicalConfig(seed=args.seed)), "resolution": args.classical_resolution},
        "active_neural_slam": {**ans.report, "pose_source": ans.pose_source, "resolution": args.classical_resolution},
        "frontier": {"config": asdict(FrontierConfig(classical=ClassicalConfig(seed=args.seed))), "resolution": args.classical_resolution},
        "results": runs,
        "exploration": exploration,
        "findings": findings,
        "wall_seconds": {**timings, "total": total},
        "jobs": int(args.jobs),
        "resumed_stages": cache.reused + resumed_training,
        "training_seconds_from_logs": training_seconds,
        "stage_seconds": stage_seconds,
        "figures": curves,
    }
    (results_dir / f"{stem}.json").write_text(json.dumps(doc, indent=2, default=str) + "\n")
    (results_dir / f"{stem}.md").write_text(_markdown(doc))
    console.print(f"wrote {results_dir / stem}.md and .json ({total:.0f} s in all)")
    return doc


def _stem(args: argparse.Namespace) -> str:
    """The results' file stem: ``--name``, else ``pointnav``, ``_<size>`` for a reduced size, ``_ans`` for ``--ans-only``."""
    if args.name:
        return str(args.name)
    return "pointnav" + ("" if args.size == "default" else f"_{args.size}") + ("_ans" if args.ans_only else "")


def _top(r: dict[str, Any], metric: str) -> float:
    return float(r[metric])


def _train_ans(
    args: argparse.Namespace, train_eps: list[Any], train_scenes: dict[str, Any], val_eps: list[Any],
    val_scenes: dict[str, Any], console: Any,
) -> Any:
    """Active Neural SLAM's networks (:func:`lingonav.training.active_neural_slam.train_active_neural_slam`),
    sized by the ``--ans-*`` options; the val_unseen houses only feed its held-out reports."""
    from lingonav.agents.active_neural_slam import ANSConfig
    from lingonav.training.active_neural_slam import train_active_neural_slam

    cfg = ANSConfig(
        collect_steps=args.ans_collect_steps, mapper_epochs=args.ans_mapper_epochs, pose_epochs=args.ans_pose_epochs,
        ppo_updates=args.ans_ppo_updates, episode_steps=args.explore_steps, heldout_steps=args.ans_heldout_steps,
        pose_source=args.ans_pose_source, seed=args.seed,
    )
    import torch

    models = train_active_neural_slam(
        train_eps, train_scenes, cfg, heldout_episodes=val_eps, heldout_scenes=val_scenes,
        depth_resolution=args.classical_resolution, log=lambda s: console.print(f"  ans: {s}"),
    )
    path = Path(args.out) / "ans" / "models.pt"
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"mapper": models.mapper.state_dict(), "pose_estimator": models.pose_estimator.state_dict(),
                "global_policy": models.global_policy.state_dict(), "config": asdict(cfg),
                "pose_source": models.pose_source}, path)  # fmt: skip
    return models


def _exploration_episodes(episodes: list[Any], count: int) -> list[Any]:
    """``count`` episodes taken in turn from each house (the first ones of each), so every house gets its share."""
    by_house: dict[str, list[Any]] = {}
    for e in episodes:
        by_house.setdefault(e.scene_id, []).append(e)
    out: list[Any] = []
    k = 0
    while len(out) < count and any(k < len(v) for v in by_house.values()):
        for sid in sorted(by_house):
            if k < len(by_house[sid]) and len(out) < count:
                out.append(by_house[sid][k])
        k += 1
    return out


#: Agents of the exploration table (none privileged).
EXPLORATION_AGENTS = ("active_neural_slam", "active_neural_slam_random_goals", "frontier", "random")


def _exploration(
    args: argparse.Namespace, ans: Any, test_eps: list[Any], test_scenes: dict[str, Any], visual: Any, task_config: Any,
    console: Any,
) -> tuple[dict[str, Any], dict[str, list[dict[str, Any]]]]:
    """Coverage (m^2 of free floor seen within ``vision_range``) after ``--explore-steps`` steps from
    the same starts: ANS, ANS with random long-term goals, frontier and random actions."""
    import numpy as np

    from lingonav.agents.active_neural_slam import ActiveNeuralSLAMAgent, ANSModels
    from lingonav.agents.baselines import RandomAgent
    from lingonav.agents.classical import ClassicalConfig
    from lingonav.agents.exploration import (
        CoverageConfig,
        evaluate_exploration,
        free_area,
    )
    from lingonav.agents.frontier import FrontierAgent, FrontierConfig
    from lingonav.metrics.core import summarize_many
    from lingonav.tasks.loop import describe_agent

    eps = _exploration_episodes(test_eps, args.explore_episodes)
    cover = CoverageConfig(vision_range=ans.config.vision_range, hfov_deg=ans.config.hfov_deg)
    no_policy = ANSModels(ans.mapper, ans.pose_estimator, None, ans.config, ans.pose_source, ans.report)
    agents = {
        "active_neural_slam": (ActiveNeuralSLAMAgent(ans, mode="explore", seed=args.seed), visual),
        "active_neural_slam_random_goals": (
            ActiveNeuralSLAMAgent(no_policy, mode="explore", name="active_neural_slam_random_goals", seed=args.seed), visual),
        "frontier": (FrontierAgent(FrontierConfig(classical=ClassicalConfig(seed=args.seed), vision_range=cover.vision_range)), visual),
        "random": (RandomAgent(seed=args.seed, stop_prob=0.0), None),
    }
    table: dict[str, Any] = {}
    recs: dict[str, list[dict[str, Any]]] = {}
    for name, (agent, vis) in agents.items():
        t0 = time.perf_counter()
        rows = evaluate_exploration(agent, eps, test_scenes, visual=vis, task_config=task_config, coverage=cover,
                                    batch_size=args.eval_batch, seed=args.seed)  # fmt: skip
        recs[name] = rows
        cols = {k: [r[k] for r in rows] for k in ("coverage_m2", "coverage_ratio", "collisions")}
        for k in ("pose_error_m", "heading_error_deg", "final_pose_error_m", "dead_reckoning_pose_error_m"):
            if rows and all(k in r for r in rows):
                cols[k] = [r[k] for r in rows]
        summary = {k: v.to_dict() if hasattr(v, "to_dict") else dict(zip(("mean", "lo", "hi"), v))
                   for k, v in summarize_many(cols, seed=args.seed, method="bootstrap").items()}  # fmt: skip
        curve = np.mean(np.array([r["curve"] for r in rows], dtype=float), axis=0).tolist() if rows else []
        who = describe_agent(agent)
        table[name] = {"label": EXPLORE_LABELS[name], "privileged": who["privileged"], "seconds": round(time.perf_counter() - t0, 1),
                       **summary, "mean_curve_m2": [round(v, 2) for v in curve]}  # fmt: skip
        console.print(f"  exploration {name}: coverage {_fmt(summary['coverage_m2'], 1)} m^2 ({table[name]['seconds']:.0f} s)")
    doc = {
        "noise": args.explore_noise, "steps": args.explore_steps, "episodes": len(eps), "houses": sorted({e.scene_id for e in eps}),
        "free_area_m2": {sid: free_area(test_scenes[sid]) for sid in sorted({e.scene_id for e in eps})},
        "coverage": asdict(cover),
        "measure": "m^2 of free floor cells seen (rays over the field of view up to vision_range, stopped by walls and "
                   "objects) from the true poses of the episode, start included; the evaluator's, not the agent's",
        "curve_every": cover.curve_every, "table": table,
        "records": {k: [{kk: vv for kk, vv in r.items() if kk != "curve"} for r in v] for k, v in recs.items()},
    }
    return doc, recs


def _train_bc_rgb_frozen(
    args: argparse.Namespace, train_eps: list[Any], train_scenes: dict[str, Any], val_eps: list[Any],
    val_scenes: dict[str, Any], out: Path, console: Any,
) -> dict[str, Any]:
    """The seed's RGB model: a ResNet-18 frozen after label-free pre-training on rendered views of
    the training houses (or loaded from ``--rgb-weights``), 2 FC + ReLU + BN, the 3-layer LSTM;
    trained by BC on precomputed features. Returns the policy, encoder, visual config and report."""
    from lingonav.agents.pointnav_models import (
        BCPolicyConfig,
        FrozenRGBEncoder,
        PolicyInputConfig,
        ResNet18,
        RGBPretrainConfig,
        count_parameters,
        pretrain_rgb_encoder,
    )
    from lingonav.tasks.batch import VisualConfig
    from lingonav.training.bc import BCConfig, run_epoch, train_bc
    from lingonav.training.demos import (
        DemoConfig,
        collect_demonstrations,
        with_features,
    )

    res_ = args.rgb_resolution
    demo_cfg = DemoConfig(sensors=("rgb",), resolution=res_, max_steps=args.demo_cap, seed=args.seed)
    train_demos = collect_demonstrations(train_eps, train_scenes, out / "demos" / "train_rgb", demo_cfg)
    val_demos = collect_demonstrations(val_eps, val_scenes, out / "demos" / "val_unseen_rgb", demo_cfg)
    pre_cfg = RGBPretrainConfig(views=args.rgb_pretrain_views, resolution=res_, steps=args.rgb_pretrain_steps, seed=args.seed)
    history: list[Any] = []
    if args.rgb_weights:
        backbone = ResNet18()
        backbone.load_weights(args.rgb_weights)
        encoder = FrozenRGBEncoder(backbone)
        source = f"local weights {args.rgb_weights}"
    else:
        encoder, history = pretrain_rgb_encoder(
            [train_scenes[k] for k in sorted(train_scenes)], pre_cfg,
            log=lambda r: console.print(f"  rgb pretrain step {r.step}: loss {r.loss:.3f}, pair accuracy {r.pair_accuracy:.2f}"),
        )
        source = "SimCLR on rendered views of the training houses (no labels)"
    train_f = with_features(train_demos.trajectories, encoder.encode)
    val_f = with_features(val_demos.trajectories, encoder.encode)
    inputs = PolicyInputConfig(sensors=("rgb_features",), resolution=res_, feature_dim=encoder.out_dim)
    cfg = BCConfig(policy=BCPolicyConfig(inputs=inputs, fc_layers=2), epochs=args.bc_epochs, seed=args.seed)
    bc = train_bc(train_f, val_f, cfg, out / "bc_rgb_frozen", resume=bool(getattr(args, "resume", False)))
    _, tf_acc, _ = run_epoch(bc.policy, val_f, cfg.batch_size)
    console.print(f"  bc_rgb_frozen: teacher-forced step accuracy (val_unseen) {tf_acc:.3f}")
    report = {
        "encoder": "ResNet-18 (frozen)", "encoder_weights": source, "pretrain": asdict(pre_cfg) if not args.rgb_weights else None,
        "pretrain_history": [asdict(r) for r in history], "config": asdict(cfg), "parameters": count_parameters(bc.policy),
        "frozen_encoder_parameters": sum(p.numel() for p in encoder.backbone.parameters()),
        "teacher_forcing_step_accuracy_val_unseen": tf_acc, "history": [asdict(r) for r in bc.history],
        "resolution": res_,
    }
    return {"policy": bc.policy, "encoder": encoder, "visual": VisualConfig(sensors=("rgb",), width=res_, height=res_), "report": report}


def _data_size_curve(
    args: argparse.Namespace, sizes: list[int], train_eps: list[Any], train_scenes: dict[str, Any], test_eps: list[Any],
    test_scenes: dict[str, Any], val_trajs: list[Any], inputs: Any, visual: Any, task_config: Any, out: Path, console: Any,
    sampler: Any,
) -> dict[str, Any]:
    """BC success and SPL on the test episodes against the number of demonstrations (nested
    subsets of one pool); ``val_trajs`` (val_unseen) give the held-out loss and step accuracy.

    The pool is the training episodes, topped up with extra episodes sampled in the same
    training houses (ids suffixed ``_ds``) when the largest size needs more, shuffled once
    (``numpy.random.default_rng(seed)``), so every size's demonstrations contain the smaller
    sizes'. Each model trains for ``max(bc_epochs, ceil(min_updates * batch / N))`` epochs, so
    the smallest sets still get ``min_updates`` optimiser steps.
    """
    import numpy as np

    from lingonav.agents.pointnav_models import BCPolicyConfig
    from lingonav.training.bc import BCAgent, BCConfig, run_epoch, train_bc
    from lingonav.training.demos import DemoConfig, collect_demonstrations

    need = max(sizes)
    pool = list(train_eps)
    if len(pool) < need:
        houses = sorted(train_scenes)
        per_house = int(math.ceil((need - len(pool)) / len(houses))) + 1
        for k, sid in enumerate(houses):
            extra = sampler(train_scenes[sid], per_house, seed=args.seed * 7919 + 100_003 + k, split="train")
            pool += [dataclasses.replace(e, episode_id=f"{e.episode_id}_ds") for e in extra]
    order = np.random.default_rng(args.seed).permutation(len(pool))
    pool = [pool[int(i)] for i in order][: int(need * 1.15) + 8]  # headroom for demonstrations over the cap
    demo_cfg = DemoConfig(sensors=tuple(inputs.sensors), resolution=inputs.resolution, max_steps=args.demo_cap, seed=args.seed)
    demos = collect_demonstrations(pool, train_scenes, out / "demos" / "data_size_pool", demo_cfg)
    by_id = {t.episode_id: t for t in demos.trajectories}
    kept = [by_id[e.episode_id] for e in pool if e.episode_id in by_id]
    rows: list[dict[str, Any]] = []
    recs: dict[int, list[dict[str, Any]]] = {}
    for n in sizes:
        trajs = kept[:n]
        batch = BCConfig().batch_size
        epochs = max(args.bc_epochs, int(math.ceil(args.data_size_min_updates * batch / max(1, len(trajs)))))
        cfg = BCConfig(policy=BCPolicyConfig(inputs=inputs), epochs=epochs, seed=args.seed)
        t0 = time.perf_counter()
        res = train_bc(trajs, val_trajs, cfg, None)
        _, tf_acc, _ = run_epoch(res.policy, val_trajs, cfg.batch_size)
        ev = _evaluate(
            BCAgent(res.policy, f"bc_{n}"), test_eps, test_scenes, visual, task_config, args.eval_batch, args.seed,
            out / "runs" / "data_size" / f"bc_{n}", {"task": "pointnav", "agent": f"bc_{n}", "split": "test"},
        )
        row = {
            "demonstrations": n, "trajectories": len(trajs), "steps": int(sum(len(t) for t in trajs)), "epochs": epochs,
            "updates": epochs * int(math.ceil(len(trajs) / batch)), "teacher_forcing_step_accuracy_val_unseen": tf_acc,
            "seconds": round(time.perf_counter() - t0, 1),
            **{k: ev.summary[k] for k in ("success", "spl", "distance_to_goal")},
        }
        rows.append(row)
        recs[n] = ev.results
        console.print(f"  data size {n}: success {_fmt(row['success'])}, spl {_fmt(row['spl'])}, TF acc {tf_acc:.3f}")
    return {
        "sizes": sizes, "pool_episodes": len(pool), "pool_demonstrations": len(kept),
        "pool_dropped_over_cap": demos.stats.dropped_over_cap,
        "rule": "nested subsets of one shuffled pool; epochs = max(bc_epochs, ceil(min_updates * batch / N))",
        "min_updates": args.data_size_min_updates, "rows": rows, "records": recs,
    }


def _plot_data_size(results_dir: Path, curve: dict[str, Any], stem: str = "pointnav") -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = curve["rows"]
    n = [r["demonstrations"] for r in rows]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for key, label in (("success", "success"), ("spl", "SPL")):
        m = [r[key]["mean"] for r in rows]
        lo = [r[key]["mean"] - r[key]["lo"] for r in rows]
        hi = [r[key]["hi"] - r[key]["mean"] for r in rows]
        ax.errorbar(n, m, yerr=[lo, hi], marker="o", capsize=3, label=label)
    ax.set_xscale("log")
    ax.set_xlabel("expert demonstrations (episodes)")
    ax.set_ylabel("test houses (95% interval)")
    ax.set_title("PointNav BC: data size")
    ax.legend()
    fig.tight_layout()
    p = results_dir / f"{stem}_data_size.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p.name


def _plots(results_dir: Path, bc_hist: list[Any], dagger_hist: list[Any], ppo_hist: list[Any], stem: str = "pointnav") -> list[str]:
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
    p = results_dir / f"{stem}_bc_curves.png"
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
    p = results_dir / f"{stem}_ppo_curve.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    names.append(p.name)
    return names


def _plot_exploration(results_dir: Path, exploration: dict[str, Any], stem: str = "pointnav") -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    every = exploration["curve_every"]
    for row in exploration["table"].values():
        c = row["mean_curve_m2"]
        ax.plot([k * every for k in range(len(c))], c, marker=".", label=row["label"])
    ax.set_xlabel("steps")
    ax.set_ylabel("explored free area (m^2, mean)")
    ax.set_title(f"Exploration ({exploration['noise']}, {exploration['episodes']} starts)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    p = results_dir / f"{stem}_exploration.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p.name


def _stage_seconds(
    timings: dict[str, float], from_logs: dict[str, float], ppo: dict[str, Any] | None, resumed_training: list[str]
) -> dict[str, Any]:
    """Seconds of every stage as measured when it ran (a reused stage's from its cache, BC's and
    DAgger's from their logs; a resumed PPO's estimated as its steps over its last logged
    throughput, which spans only its last start), and their sum: what the whole benchmark
    took, however many invocations made it."""
    per = {k: v for k, v in timings.items() if k != "total"}
    per.update(from_logs)
    estimated = []
    if "train_ppo" in resumed_training and ppo and ppo.get("history") and ppo.get("final_fps"):
        per["train_ppo"] = round(ppo["history"][-1]["env_steps"] / ppo["final_fps"], 1)
        estimated.append("train_ppo")
    return {"stages": per, "total": round(sum(per.values()), 1), "estimated": estimated}


def _eval_split_name(doc: dict[str, Any]) -> str:
    """Where the tables were measured: the test set, or (reports made before it) val_unseen."""
    return "test" if "test_set" in doc["dataset"] else "val_unseen"


def _episodes_line(d: dict[str, Any]) -> list[str]:
    if "test_set" not in d:  # a report made before the test set
        return [f"Episodes: {d['val_unseen_episodes']} val_unseen PointNav episodes in {len(d['val_unseen_scenes'])} houses never "
                f"seen in training ({d['train_episodes']} training episodes in the other houses). "]
    t = d["test_set"]
    return [f"Episodes: {t['episodes']} test PointNav episodes in {t['houses']} houses ({t['episodes_per_house']} each) generated "
            f"apart from the dataset (house seeds from {t['house_seeds_from']}): never seen in training nor in any choice "
            f"(model selection and tuning used the {len(d['val_unseen_scenes'])} val_unseen houses; "
            f"{d['train_episodes']} training episodes in the dataset's train houses). "]


def _markdown(doc: dict[str, Any]) -> str:
    d = doc["dataset"]
    w = doc["wall_seconds"]
    st = doc.get("stage_seconds")
    if st and doc.get("resumed_stages"):
        timing = (f"The stages took {st['total'] / 60:.1f} min in all, each measured when it ran"
                  + (f" ({', '.join(st['estimated'])} estimated from its logged throughput)" if st["estimated"] else "")
                  + f"; this invocation {w['total'] / 60:.1f} min, reusing {len(doc['resumed_stages'])} finished stages (`--resume`).")
    else:
        timing = f"Total wall time {w['total'] / 60:.1f} min."
    if int(doc.get("jobs", 1)) > 1:
        timing += (f" The stages after the dataset ran in {doc['jobs']} processes (`--jobs`), so the elapsed time is less "
                   "than the sum of the stages.")
    full = "bc" in doc
    size_note = (
        f" **Reduced size ({doc['size']})**: a smoke test of the pipeline, not the benchmark's numbers."
        if doc["size"] != "default" else ""
    )
    only_note = "" if full else (
        " **`--ans-only`**: only the classical planners, Active Neural SLAM, frontier exploration and the baselines "
        "(no BC, DAgger, PPO, RGB or data-size stages).")
    learned = (
        f"Learned agents see depth ({doc['demonstrations']['resolution']}x{doc['demonstrations']['resolution']}) and "
        "GPS+compass; the classical " if full else "The classical ")
    lines = [
        "# PointNav benchmark" + ("" if full else ": Active Neural SLAM and exploration"),
        "",
        f"Command: `{doc['command']}` on {doc['machine']['cpus']} CPU cores ({doc['machine']['platform']}), "
        f"torch {doc['machine']['torch']}. {timing}{size_note}{only_note}",
        "",
        *_episodes_line(d),
        "Every agent runs the same "
        "episodes; values are means with 95% intervals: Wilson score intervals for success (and any other metric whose "
        "per-episode values are all 0 or 1), percentile bootstrap with 1000 resamples otherwise. " + learned +
        f"agents, Active Neural SLAM and frontier see depth ({doc['classical']['resolution']}x{doc['classical']['resolution']}) "
        "and the goal once, at the start. `classical (estimated pose)`, Active Neural SLAM and frontier localise themselves "
        "(never the simulator's pose); `classical (oracle pose)` reads the simulator's pose and is **privileged**.",
        "",
    ]
    for setting, rows in doc["results"].items():
        noise = doc["noise"][setting]
        desc = "no noise" if setting == "clean" else (
            f"actuation {noise['actuation']} x{noise['actuation_multiplier']:g}, Redwood depth x{noise['depth_multiplier']:g}, "
            f"gaussian RGB {noise['rgb_intensity']:g}")
        lines += [
            f"## {setting} ({desc})",
            "",
            "| agent | privileged | success | SPL | soft SPL | distance to goal (m) | steps | collisions |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, s in rows.items():
            priv = ", ".join(s["privileged_inputs"]) if s["privileged"] else "no"
            lines.append(
                f"| {s['label']} | {priv} | " + " | ".join(_fmt(s[k], 1 if k in ("steps", "collisions") else 3) for k in TABLE) + " |"
            )
        lines.append("")
    lines += _markdown_exploration(doc)
    lines += _markdown_ans(doc)
    if "data_size" in doc:
        ds = doc["data_size"]
        lines += [
            "## Data size (BC, clean)",
            "",
            f"Pool: {ds['pool_demonstrations']} expert demonstrations in the training houses; {ds['rule']} "
            f"(min_updates {ds['min_updates']}).",
            "",
            "| demonstrations | steps | epochs | updates | TF step accuracy | success | SPL |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in ds["rows"]:
            lines.append(
                f"| {r['trajectories']} | {r['steps']} | {r['epochs']} | {r['updates']} | "
                f"{r['teacher_forcing_step_accuracy_val_unseen']:.3f} | {_fmt(r['success'])} | {_fmt(r['spl'])} |"
            )
        lines.append("")
    few = sorted({f["houses"] for f in doc["findings"] if f["houses"] < MIN_DECIDING_HOUSES})
    lines += [
        "## Findings (paired differences on the same episodes, cluster bootstrap over houses)",
        "",
        *([f"**Not decided: {', '.join(map(str, few))} test houses.** A finding is decided only on at least "
           f"{MIN_DECIDING_HOUSES} houses (a bootstrap over a handful of houses has few distinct resamples and covers "
           "far less than 95%); below that the interval is shown, with the side it lies on in parentheses, and the "
           "verdict is undecided.", ""] if few else []),
        "| finding | metric | houses | difference [95%] | verdict |",
        "|---|---|---|---|---|",
    ]
    for f in doc["findings"]:
        diff = f"{f['difference']['mean']:+.3f} [{f['difference']['lo']:+.3f}, {f['difference']['hi']:+.3f}]" if "difference" in f else "-"
        verdict = f["verdict"] + (f" (interval: {f['interval_side']})" if "interval_side" in f else "")
        lines.append(f"| {f['claim']} | {f['metric']} | {f['houses']} | {diff} | {verdict} |")
    if full:
        bc, dg = doc["bc"], doc["dagger"]
        lines += [
            "",
            "## Behaviour cloning",
            "",
            f"Step accuracy under teacher forcing on the val_unseen expert trajectories: BC "
            f"{bc['teacher_forcing_step_accuracy_val_unseen']:.3f}, BC+DAgger {dg['teacher_forcing_step_accuracy_val_unseen']:.3f} "
            f"(training demonstrations: {doc['demonstrations']['train']['kept']} trajectories, "
            f"{doc['demonstrations']['train']['steps']} steps; {doc['demonstrations']['train']['dropped_over_cap']} dropped "
            f"over the {doc['demonstrations']['cap']}-step cap). BC model: {bc['parameters']:,} parameters "
            "(ResNet-shaped CNN, linear block with ReLU/BatchNorm/dropout, 3-layer LSTM hidden 140, embed 300, dropout 0.3). "
            f"Every learned agent acts in the task's {len(doc['actions'])} actions ({', '.join(doc['actions'])}).",
            "",
            f"BC (RGB, frozen ResNet-18): {doc['bc_rgb_frozen']['encoder_weights']}; "
            f"{doc['bc_rgb_frozen']['resolution']}x{doc['bc_rgb_frozen']['resolution']} RGB, 2 FC + ReLU + BN, the same "
            f"3-layer LSTM; teacher-forced step accuracy on val_unseen "
            f"**{doc['bc_rgb_frozen']['teacher_forcing_step_accuracy_val_unseen']:.3f}** (the seed reports 0.56).",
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
    jobs = int(doc.get("jobs", 1))
    lines += [
        "",
        "## Wall time of each stage (s)",
        "",
        *([f"In {jobs} processes (`--jobs {jobs}`): the stages add up to {sum(v for k, v in w.items() if k != 'total'):.0f} s, "
           f"the invocation took {w['total']:.0f} s.", ""] if jobs > 1 else []),
        "| stage | seconds |",
        "|---|---|",
        *[f"| {'total (elapsed)' if k == 'total' and jobs > 1 else k} | {v:.0f} |" for k, v in w.items()],
        "",
    ]
    if full:
        ppo = doc["ppo"]
        lines += [
            f"PPO: {ppo['config']['total_steps']:,} environment steps at {ppo['final_fps']:.0f} steps/s (one process, "
            f"torch on 1 thread), {ppo['parameters']:,} parameters, learning rate {ppo['config']['learning_rate']:g} "
            f"(linearly annealed), {ppo['config']['num_envs']} environments x {ppo['config']['rollout_steps']} steps per "
            f"update, training episodes capped at {ppo['config']['max_episode_steps']} steps. Row `ppo` samples its "
            "actions from the policy (as habitat-baselines evaluates PPO); `ppo_greedy` takes the most likely action.",
            "",
        ]
    lines += ["Figures: " + ", ".join(f"[{f}]({f})" for f in doc["figures"]), ""]
    return "\n".join(lines)


def _markdown_exploration(doc: dict[str, Any]) -> list[str]:
    ex = doc["exploration"]
    cov = ex["coverage"]
    areas = ", ".join(f"{k} {v:.0f}" for k, v in ex["free_area_m2"].items())
    lines = [
        f"## Exploration ({ex['noise']}, {ex['steps']} steps)",
        "",
        f"{ex['episodes']} starts (of the {_eval_split_name(doc)} episodes, spread over {len(ex['houses'])} houses; free floor m^2: "
        f"{areas}). Coverage: {ex['measure']} (vision range {cov['vision_range']:g} m, field of view {cov['hfov_deg']:g} "
        "degrees). Means with 95% percentile-bootstrap intervals. Pose errors: the agent's own estimate against the "
        "true pose, mean over the steps (dead reckoning: the executed actions' nominal motion along the same trajectory).",
        "",
        "| agent | privileged | coverage (m^2) | coverage (fraction of free floor) | collisions | pose error (m) | dead reckoning pose error (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in ex["table"].values():
        pe = _fmt(row["pose_error_m"], 2) if "pose_error_m" in row else "-"
        dr = _fmt(row["dead_reckoning_pose_error_m"], 2) if "dead_reckoning_pose_error_m" in row else "-"
        lines.append(
            f"| {row['label']} | {'yes' if row['privileged'] else 'no'} | {_fmt(row['coverage_m2'], 1)} | "
            f"{_fmt(row['coverage_ratio'], 3)} | {_fmt(row['collisions'], 1)} | {pe} | {dr} |"
        )
    return [*lines, ""]


def _markdown_ans(doc: dict[str, Any]) -> list[str]:
    a = doc["active_neural_slam"]
    m, pe, gp = a["mapper"], a["pose_estimator"], a["global_policy"]
    lines = [
        "## Active Neural SLAM",
        "",
        f"Trained in {a['seconds']:.0f} s on {m['train_views']} views of random walks in the training houses (clean and "
        f"noisy; {a['depth_resolution']}x{a['depth_resolution']} depth). Mapper: {m['parameters']:,} parameters, targets "
        f"= {m['targets']}. Pose estimator: {pe['parameters']:,} parameters on {pe['train_pairs']} consecutive pairs. "
        f"Global policy: {gp['parameters']:,} parameters, {gp['updates']} PPO updates ({gp['macro_steps']} long-term "
        f"goals), {gp['training']}. **Pose source used: `{a['pose_source']}`**"
        + (f" ({pe['choice_rule']})." if "choice_rule" in pe else "."),
        "",
    ]
    if "heldout" in m:
        h = m["heldout"]
        lines += [
            f"Mapper on {h['views']} held-out views (val_unseen houses), per patch cell:",
            "",
            "| map | 3-class accuracy | obstacle IoU | explored IoU |",
            "|---|---|---|---|",
            *[f"| {label} | {h[k]['accuracy']:.3f} | {h[k]['obstacle_iou']:.3f} | {h[k]['explored_iou']:.3f} |"
              for k, label in (("neural", "neural mapper"), ("geometric_projection", "geometric projection of depth"),
                               ("all_free", "all free"))],
            "",
        ]  # fmt: skip
    if "heldout" in pe:
        lines += [
            "Pose estimator on held-out consecutive pairs (val_unseen houses), mean per-step error; difference = "
            "learned - dead reckoning, cluster bootstrap over walks:",
            "",
            "| noise | pairs | dead reckoning: translation (m) / heading (deg) | learned: translation (m) / heading (deg) | translation difference | heading difference |",
            "|---|---|---|---|---|---|",
        ]
        for preset, row in pe["heldout"].items():
            dt, dh = row.get("difference_translation_m"), row.get("difference_heading_deg")
            fd = (lambda x: f"{x['mean']:+.3f} [{x['lo']:+.3f}, {x['hi']:+.3f}]" if x else "-")
            lines.append(
                f"| {preset} | {row['pairs']} | {row['dead_reckoning']['translation_m']:.3f} / {row['dead_reckoning']['heading_deg']:.2f} | "
                f"{row['learned']['translation_m']:.3f} / {row['learned']['heading_deg']:.2f} | {fd(dt)} | {fd(dh)} |"
            )
        lines.append("")
    if "heldout_map_level" in gp:
        g = gp["heldout_map_level"]
        dd = g["difference"]
        lines += [
            f"Global policy, map level (ground-truth maps of the val_unseen houses, {g['starts']} starts, the training "
            f"simulation): {g['policy_coverage_m2']:.1f} m^2 against {g['random_goals_coverage_m2']:.1f} m^2 for random "
            f"long-term goals (difference {dd['mean']:+.1f} [{dd['lo']:+.1f}, {dd['hi']:+.1f}]).",
            "",
        ]
    return lines


def _run(args: argparse.Namespace) -> int:
    run_bench(args)
    return 0


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--size", choices=sorted(SIZES), default="default", help="run size: default, or small (minutes; a smoke test)")
    p.add_argument("--out", default="out/bench/pointnav", help="work folder: dataset, demos, checkpoints, run logs")
    p.add_argument("--results", default="benchmarks/results", help="where pointnav.md/.json and the PNGs go")
    p.add_argument("--houses", type=int, default=30, help="houses in the dataset (70%% train, 10%% val_unseen)")
    p.add_argument("--episodes", type=int, default=40, help="PointNav episodes per house and split")
    p.add_argument("--test-houses", type=int, default=12, help="houses of the test set (generated apart from the dataset)")
    p.add_argument("--test-episodes", type=int, default=10, help="PointNav episodes per test house")
    p.add_argument("--max-test", type=int, default=None, help="evaluate only the first N test episodes")
    p.add_argument("--resolution", type=int, default=32, help="depth image size of the learned agents")
    p.add_argument("--classical-resolution", type=int, default=128, help="depth image size of the classical agents")
    p.add_argument("--noise-settings", default="clean,noisy", help="task noise presets to evaluate under (lingonav.tasks.noise)")
    p.add_argument("--demo-cap", type=int, default=300, help="drop demonstrations longer than this many steps")
    p.add_argument("--bc-epochs", type=int, default=8)
    p.add_argument("--dagger-iterations", type=int, default=3)
    p.add_argument("--dagger-episodes", type=int, default=200, help="learner rollouts per DAgger iteration")
    p.add_argument("--dagger-epochs", type=int, default=2, help="epochs on the aggregate per DAgger iteration")
    p.add_argument("--dagger-cap", type=int, default=200, help="steps kept per DAgger rollout")
    p.add_argument("--ppo-steps", type=int, default=500_000, help="PPO environment steps")
    p.add_argument("--rgb-resolution", type=int, default=32, help="RGB image size of the frozen-ResNet BC model")
    p.add_argument("--rgb-pretrain-views", type=int, default=4000, help="rendered views for the label-free pre-training")
    p.add_argument("--rgb-pretrain-steps", type=int, default=150, help="SimCLR updates (batch 64) of the ResNet-18")
    p.add_argument("--rgb-weights", default=None, help="a local ResNet-18 state dict (torchvision format) instead of pre-training")
    p.add_argument("--data-sizes", default="100,300,1000,3000", help="demonstration counts of the BC data-size curve")
    p.add_argument("--data-size-min-updates", type=int, default=200, help="fewest optimiser steps of a data-size model")
    p.add_argument("--explore-steps", type=int, default=500, help="step budget of the exploration episodes")
    p.add_argument("--explore-episodes", type=int, default=15, help="exploration episodes (starts of test episodes, spread over the houses)")
    p.add_argument("--explore-noise", default="noisy", help="noise preset of the exploration runs")
    p.add_argument("--ans-collect-steps", type=int, default=200, help="ANS: steps of each of the 16 random walks per noise preset (training views)")
    p.add_argument("--ans-heldout-steps", type=int, default=80, help="ANS: steps of each held-out walk (reports only)")
    p.add_argument("--ans-mapper-epochs", type=int, default=4, help="ANS: neural mapper epochs")
    p.add_argument("--ans-pose-epochs", type=int, default=8, help="ANS: pose estimator epochs")
    p.add_argument("--ans-ppo-updates", type=int, default=100, help="ANS: PPO updates of the global policy")
    p.add_argument("--ans-pose-source", default="auto", choices=["auto", "learned", "scan_match", "dead_reckoning"],
                   help="ANS: pose source (auto: the learned estimator if it beats dead reckoning on held-out pairs, else scan matching)")
    p.add_argument("--ans-only", action="store_true",
                   help="run only Active Neural SLAM, frontier, the classical planners and the exploration table (no BC/DAgger/PPO/RGB/data size)")
    p.add_argument("--name", default=None, help="results file stem (default pointnav[_SIZE][_ans])")
    p.add_argument("--eval-batch", type=int, default=20)
    p.add_argument("--jobs", type=int, default=default_jobs(),
                   help="processes that share the stages after the dataset (training, evaluations); default: the cores, at most 4")
    p.add_argument("--worker", type=int, default=0, help=argparse.SUPPRESS)  # a --jobs helper's number
    p.add_argument("--run-token", default=None, help=argparse.SUPPRESS)  # the run a --jobs helper belongs to
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run in the same --out: reuse its finished stages, resume BC/DAgger/PPO")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_run)


def _argv(args: argparse.Namespace) -> list[str]:
    """The options that reproduce this run (those that differ from the defaults and the size's), as arguments."""
    p = argparse.ArgumentParser()
    configure(p)
    defaults = vars(p.parse_args([]))
    preset = SIZES.get(getattr(args, "size", "default"), {})
    opts: list[str] = []
    for k, v in vars(args).items():
        if k not in defaults or k in ("func", "worker", "run_token") or v == defaults[k] or (k in preset and v == preset[k]):
            continue
        opts += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])  # store_true flags bare
    return opts


def default_jobs() -> int:
    """``--jobs`` by default: the cores this process may use, at most 4 (each process holds the
    dataset, the demonstrations and the models)."""
    from lingonav.parallel import default_workers

    return max(1, min(4, default_workers()))


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (options that differ from the defaults and the size's)."""
    return " ".join(["lingonav bench pointnav", *_argv(args)])


def _test_seed_base(args: argparse.Namespace) -> int:
    """The first test house's seed: the houses of dataset seed ``seed + 1`` (the dataset's are ``seed * 1_000_003 + i``)."""
    from lingonav.datasets.generate import DatasetSpec, house_seed

    return house_seed(DatasetSpec(tasks=("pointnav",), houses=1, episodes=1, seed=args.seed + 1), 0)


def _test_set(args: argparse.Namespace, spec: Any) -> tuple[list[Any], dict[str, Any]]:
    """The test episodes and houses: ``--test-houses`` houses with the dataset's room counts, seeds
    from :func:`_test_seed_base` (so none is a dataset house), ``--test-episodes`` each."""
    from lingonav.datasets.generate import derived_seed, house_seed
    from lingonav.tasks.pointnav import sample_pointnav_episodes
    from lingonav.world.house import generate_house

    base = _test_seed_base(args)
    if house_seed(spec, spec.houses - 1) >= base:
        raise ValueError(f"--houses {spec.houses}: the dataset's house seeds would reach the test set's ({base})")
    episodes: list[Any] = []
    scenes: dict[str, Any] = {}
    for k in range(int(args.test_houses)):
        scene = generate_house(base + k, rooms=spec.rooms, **spec.house_options)
        scenes[scene.id] = scene
        episodes += sample_pointnav_episodes(scene, int(args.test_episodes), seed=derived_seed(args.seed, "pointnav", scene.id, "test"), split="test")
    return episodes, scenes
