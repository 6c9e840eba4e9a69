"""Behaviour cloning (teacher forcing) and DAgger for the PointNav LSTM policy.

Behaviour cloning: :func:`train_bc` fits :class:`~lingonav.agents.pointnav_models.BCPolicy`
to expert trajectories with the NLL of the expert's action at every real step (padded steps
are masked out of the loss and the accuracy), Adam, gradient clipping; it logs train/val
loss and step accuracy per epoch to ``log.csv`` and saves ``checkpoint.pt``. Under teacher
forcing the recurrent input is the action that was actually taken, so the model never sees
its own mistakes; :class:`BCAgent` runs it closed loop (student forcing) in the simulator,
where one wrong action changes every later observation.

DAgger (Ross, Gordon & Bagnell, "A Reduction of Imitation Learning and Structured Prediction
to No-Regret Online Learning", AISTATS 2011): :func:`train_dagger` starts from a cloned
policy; at iteration ``i = 1..N`` it rolls out the mixture "expert with probability
``beta_i``, else the learner" (``beta_i = beta_decay ** i``) on training episodes, labels
every visited state with the expert's action, adds those trajectories to the data set and
trains on the aggregate.

The policy trains on ``device`` (``auto``: CUDA when present). After every epoch
``out_dir/checkpoint.pt`` holds the weights and the training state (optimizer, random streams,
epoch, log; :mod:`lingonav.training.resume`); ``train_bc(..., resume=True)`` continues a
behaviour-cloning run from it, and gives the same weights as an uninterrupted run.
``train_dagger(..., resume=True)`` continues a DAgger run the same way: each round's rollouts
are kept on disk (losslessly) and the checkpoint holds the round counters and the episode-pick
stream, so a resumed run also ends with the weights of an uninterrupted one.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from lingonav.agents.baselines import num_slots
from lingonav.errors import OptionError
from lingonav.agents.pointnav_models import BCPolicy, BCPolicyConfig, masked_nll, prepare_observations
from lingonav.tasks.episode import Episode
from lingonav.training.collate import TrajectoryDataset, pad_collate
from lingonav.training.demos import CollectionStats, DemoConfig, Trajectory, rollout_trajectories
from lingonav.training.device import resolve_device
from lingonav.training.resume import config_differences, load_training_state, restore_rng, rng_state
from lingonav.world.scene import Scene


@dataclass
class BCConfig:
    """Hyperparameters of behaviour cloning."""

    policy: BCPolicyConfig = field(default_factory=BCPolicyConfig)
    """The network."""
    epochs: int = 8
    """Passes over the demonstrations."""
    batch_size: int = 16
    """Trajectories per batch."""
    learning_rate: float = 1e-3
    """The optimizer's step size (``lr`` before the configs shared one naming scheme; checkpoints
    with ``lr`` still resume)."""
    weight_decay: float = 0.0
    """L2 weight decay."""
    grad_clip: float = 1.0
    """Gradient norm clipping."""
    seed: int = 0
    """Seeds the weights, the batch order and dropout."""
    threads: int = 1
    """torch threads (two per process contend with the renderer's and are slower on 2 cores)."""
    optimizer: str = "adam"
    """``adam``, or ``sgd`` (plain, no momentum)."""
    device: str = "auto"
    """Where the network trains: auto (CUDA when present), cpu, cuda or cuda:N."""


#: Fields of :class:`BCConfig` renamed since checkpoints were first written (old name -> new):
#: their checkpoints still resume (:func:`lingonav.training.resume.load_training_state`).
BC_RENAMED: dict[str, str] = {"lr": "learning_rate"}


def make_optimizer(config: BCConfig, params: Any) -> torch.optim.Optimizer:
    """The optimizer ``config`` names: Adam (default) or plain SGD."""
    if config.optimizer == "adam":
        return torch.optim.Adam(params, lr=config.learning_rate, weight_decay=config.weight_decay)
    if config.optimizer == "sgd":
        return torch.optim.SGD(params, lr=config.learning_rate, weight_decay=config.weight_decay)
    raise ValueError(f"unknown optimizer {config.optimizer!r}; choose 'adam' or 'sgd'")


@dataclass
class EpochLog:
    """One row of ``log.csv``."""

    phase: str  # "bc" or "dagger<i>"
    epoch: int
    train_loss: float
    train_accuracy: float
    val_loss: float
    val_accuracy: float
    train_steps: int
    seconds: float


def _batch_tensors(batch: dict[str, torch.Tensor], policy: BCPolicy) -> dict[str, torch.Tensor]:
    obs = {k: batch[k].numpy() for k in ("depth", "rgb", "rgb_features", "pointgoal") if k in batch}
    dev = next(policy.parameters()).device
    return {k: v.to(dev) for k, v in prepare_observations(obs, policy.config.inputs).items()}


def run_epoch(
    policy: BCPolicy,
    trajectories: Sequence[Trajectory],
    batch_size: int,
    optimizer: torch.optim.Optimizer | None = None,
    grad_clip: float = 1.0,
    generator: torch.Generator | None = None,
    model: torch.nn.Module | None = None,
) -> tuple[float, float, int]:
    """One pass over ``trajectories``: trains when an ``optimizer`` is given, else evaluates
    (teacher forcing, eval mode). Returns ``(mean NLL per step, step accuracy, steps)``.

    ``model`` is what the forward pass calls when it is not ``policy`` itself: the
    DistributedDataParallel wrapper of ``policy`` in data-parallel training.
    """
    if not trajectories:
        return float("nan"), float("nan"), 0
    train = optimizer is not None
    policy.train(train)
    forward = model if model is not None else policy
    loader = DataLoader(
        TrajectoryDataset(trajectories, policy.config.num_actions), batch_size=batch_size, shuffle=train,
        collate_fn=pad_collate, generator=generator,
    )
    tot_nll, tot_correct, tot_n = 0.0, 0, 0
    with torch.set_grad_enabled(train):
        for batch in loader:
            x = _batch_tensors(batch, policy)
            dev = x["goal"].device
            logp = forward(x["image"], x["goal"], batch["prev_actions"].to(dev), batch["lengths"].to(dev))
            nll, correct, n = masked_nll(logp, batch["actions"].to(dev))
            if train:
                optimizer.zero_grad()
                (nll / n).backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), grad_clip)
                optimizer.step()
            tot_nll += float(nll.detach())
            tot_correct += int(correct)
            tot_n += int(n)
    return tot_nll / tot_n, tot_correct / tot_n, tot_n


def _write_log(path: Path, rows: Sequence[EpochLog]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(asdict(rows[0])))
        w.writeheader()
        for r in rows:
            w.writerow(asdict(r))


def save_checkpoint(path: Path, policy: BCPolicy, extra: dict[str, Any] | None = None,
                    training: dict[str, Any] | None = None) -> None:
    """A self-describing agent checkpoint (:mod:`lingonav.agents.checkpoint`): weights, the
    config that rebuilds the model, the sensors it reads and ``extra`` as its ``meta``;
    ``lingonav evaluate --agent PATH`` runs it. ``training`` (the resumable state) is stored
    under ``"training"``. Written to a temporary file first, so a crash keeps the previous one."""
    from lingonav.agents.checkpoint import checkpoint_dict

    ck = checkpoint_dict(kind="bc", task="pointnav", config=asdict(policy.config), state_dict=policy.state_dict(),
                         visual=policy.config.inputs.visual_spec(), meta=extra)  # fmt: skip
    if training is not None:
        ck["training"] = training
    tmp = Path(f"{path}.tmp")
    torch.save(ck, tmp)
    tmp.replace(path)


def policy_from_checkpoint(checkpoint: dict[str, Any]) -> BCPolicy:
    """The :class:`BCPolicy` a loaded checkpoint dict describes (config and weights)."""
    from lingonav.agents.checkpoint import dataclass_from_dict

    policy = BCPolicy(dataclass_from_dict(BCPolicyConfig, checkpoint["config"]))
    policy.load_state_dict(checkpoint["state_dict"])
    return policy


def load_checkpoint(path: str | Path) -> BCPolicy:
    """A :class:`BCPolicy` from :func:`save_checkpoint`'s file."""
    return policy_from_checkpoint(torch.load(path, map_location="cpu", weights_only=False))


@dataclass
class BCResult:
    """A trained policy and its per-epoch log."""

    policy: BCPolicy
    history: list[EpochLog]
    seconds: float


def train_bc(
    train: Sequence[Trajectory],
    val: Sequence[Trajectory],
    config: BCConfig | None = None,
    out_dir: str | Path | None = None,
    *,
    policy: BCPolicy | None = None,
    phase: str = "bc",
    epochs: int | None = None,
    history: list[EpochLog] | None = None,
    log: Callable[[EpochLog], None] | None = None,
    resume: bool = False,
    training_extra: Mapping[str, Any] | None = None,
) -> BCResult:
    """Behaviour cloning on ``train``, validated (teacher forcing) on ``val`` after every epoch.

    ``policy`` continues training an existing model (DAgger does); ``history`` rows are
    extended and the whole log rewritten to ``out_dir/log.csv``. ``resume`` continues from
    ``out_dir/checkpoint.pt`` when it holds this phase of a run with the same config (see the
    module docstring). ``training_extra`` is stored beside the training state in every
    checkpoint (DAgger keeps its rounds there).
    """
    cfg = config or BCConfig()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    policy = (policy or BCPolicy(cfg.policy)).to(resolve_device(cfg.device))
    opt = make_optimizer(cfg, policy.parameters())
    rows = history if history is not None else []
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    first_epoch = 0
    saved = load_training_state(out / "checkpoint.pt", asdict(cfg), renamed=BC_RENAMED) if resume and out is not None else None
    if saved is not None:
        if saved["training"].get("phase") != phase:
            raise OptionError("resume", f"{out / 'checkpoint.pt'} holds phase {saved['training'].get('phase')!r}, not {phase!r}")
        policy.load_state_dict(saved["state_dict"])
        opt.load_state_dict(saved["training"]["optimizer"])
        restore_rng(saved["training"]["rng"], generator=gen)
        rows[:] = [EpochLog(**r) for r in saved["training"]["history"]]
        first_epoch = int(saved["training"]["epoch"]) + 1
    t_start = time.perf_counter()
    for epoch in range(first_epoch, epochs if epochs is not None else cfg.epochs):
        t0 = time.perf_counter()
        tr_loss, tr_acc, n = run_epoch(policy, train, cfg.batch_size, opt, cfg.grad_clip, gen)
        va_loss, va_acc, _ = run_epoch(policy, val, cfg.batch_size)
        row = EpochLog(phase, epoch, tr_loss, tr_acc, va_loss, va_acc, n, time.perf_counter() - t0)
        rows.append(row)
        if log is not None:
            log(row)
        if out is not None:
            _write_log(out / "log.csv", rows)
            training = {"config": asdict(cfg), "phase": phase, "epoch": epoch, "optimizer": opt.state_dict(),
                        "rng": rng_state(generator=gen), "history": [asdict(r) for r in rows], **(training_extra or {})}
            save_checkpoint(out / "checkpoint.pt", policy, {"phase": phase, "epoch": epoch}, training=training)
    return BCResult(policy, rows, time.perf_counter() - t_start)


class BCAgent:
    """A :class:`BCPolicy` run closed loop (greedy actions) through the Agent protocol.

    The recurrent input is the previously *executed* action: its own, or the one
    :meth:`record_taken` reports (DAgger's mixture rollouts). A policy on ``rgb_features``
    needs ``encoder`` (a :class:`~lingonav.agents.pointnav_models.FrozenRGBEncoder`): it turns
    each step's ``rgb`` observation into the features.
    """

    def __init__(self, policy: BCPolicy, name: str = "bc", encoder: Any = None) -> None:
        self.policy = policy
        self.name = name
        self.encoder = encoder
        if policy.config.inputs.uses_features and encoder is None:
            raise ValueError("a BC policy on rgb_features needs the frozen encoder that made them (encoder=...)")
        self.state: tuple[torch.Tensor, torch.Tensor] | None = None
        self.prev: torch.Tensor | None = None

    def _ensure(self, n: int) -> None:
        if self.state is None or self.state[0].shape[1] != n:
            self.state = self.policy.initial_state(n)
            self.prev = torch.full((n,), self.policy.config.num_actions, dtype=torch.int64, device=self.state[0].device)

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        slots = np.flatnonzero(mask)
        if len(slots) == 0:
            return
        self._ensure(len(mask))
        idx = torch.as_tensor(slots, dtype=torch.int64)
        assert self.state is not None and self.prev is not None
        idx = idx.to(self.prev.device)
        self.state[0][:, idx] = 0.0
        self.state[1][:, idx] = 0.0
        self.prev[idx] = self.policy.config.num_actions

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        self._ensure(num_slots(observations))
        assert self.state is not None and self.prev is not None
        self.policy.eval()
        if self.encoder is not None:
            observations = {**observations, "rgb_features": self.encoder.encode(observations["rgb"])}
        with torch.no_grad():
            dev = self.prev.device
            x = {k: v.to(dev) for k, v in prepare_observations(observations, self.policy.config.inputs).items()}
            logp, self.state = self.policy.step(x["image"], x["goal"], self.prev, self.state)
        # Finished slots step too (their actions are ignored); reset() clears them before reuse.
        action = logp.argmax(-1)
        self.prev = action
        return action.cpu().numpy().astype(np.int64)

    def record_taken(self, actions: np.ndarray) -> None:
        assert self.prev is not None
        self.prev = torch.as_tensor(np.asarray(actions, dtype=np.int64)).to(self.prev.device)


@dataclass
class DAggerConfig:
    """Hyperparameters of DAgger on top of behaviour cloning."""

    bc: BCConfig = field(default_factory=BCConfig)
    """The behaviour cloning of every round (its ``epochs`` is not used: ``epochs_per_iteration`` is)."""
    iterations: int = 3
    """Rounds of (mixture rollouts, aggregate, retrain)."""
    beta_decay: float = 0.5
    """The expert acts with probability ``beta_i = beta_decay ** i`` in round ``i = 1 .. iterations``."""
    episodes_per_iteration: int = 300
    """Training episodes rolled out per round (drawn without replacement)."""
    epochs_per_iteration: int = 2
    """Behaviour-cloning epochs on the aggregate per round."""
    rollout: DemoConfig = field(default_factory=lambda: DemoConfig(max_steps=200))
    """The rollouts' sensors, slots and step cap (its seed is replaced per round: ``seed * 1000 + i``)."""
    seed: int = 0
    """Seeds the episode picks and the rollouts' mixture draws."""


@dataclass
class DAggerResult:
    """The final policy, the log of every epoch and the counts of every iteration's rollouts."""

    policy: BCPolicy
    history: list[EpochLog]
    iterations: list[dict[str, Any]]
    seconds: float


#: Where a resumable DAgger run keeps each round's rollouts (``out_dir/<this>/iteration_<i>.npz``).
DAGGER_DATA_DIR = "dagger_data"


def _dagger_resume_point(out: Path, cfg: DAggerConfig, n_demos: int, n_episodes: int) -> dict[str, Any] | None:
    """The DAgger state of ``out/checkpoint.pt`` (None: nothing to resume, start at round 1)."""
    path = out / "checkpoint.pt"
    saved = load_training_state(path, asdict(cfg.bc), renamed=BC_RENAMED)
    if saved is None or "dagger" not in saved["training"]:
        return None  # no checkpoint, or the behaviour cloning before DAgger: DAgger starts afresh
    state = saved["training"]["dagger"]
    # The behaviour cloning's settings (``bc``) were compared above, with its renames and ignored fields.
    diff = config_differences({k: v for k, v in state["config"].items() if k != "bc"},
                              {k: v for k, v in asdict(cfg).items() if k != "bc"})
    if diff:
        raise OptionError("resume", f"{path} was made with another DAgger config ({'; '.join(diff[:4])}): rerun with the "
                          "same settings, or give another output directory")
    if (state["demos"], state["episodes"]) != (n_demos, n_episodes):
        raise OptionError("resume", f"{path} was made on {state['demos']} demonstrations and {state['episodes']} episodes, "
                          f"this run has {n_demos} and {n_episodes}: resume on the same data")
    return state


def train_dagger(
    policy: BCPolicy,
    demos: Sequence[Trajectory],
    val: Sequence[Trajectory],
    episodes: Sequence[Episode],
    scenes: Mapping[str, Scene],
    config: DAggerConfig | None = None,
    out_dir: str | Path | None = None,
    *,
    log: Callable[[str], None] | None = None,
    resume: bool = False,
) -> DAggerResult:
    """DAgger from a cloned ``policy`` (changed in place) and its expert ``demos`` (see the module docstring).

    With ``out_dir``, each round's rollouts are written there (``dagger_data/iteration_<i>.npz``,
    losslessly) and every epoch's ``checkpoint.pt`` also holds the DAgger state: the round, the
    episode-pick stream, the round's collection counts, the rows of the finished rounds, the
    config and the sizes of ``demos`` and ``episodes``. ``resume`` continues from it: the
    aggregate is read back from the shards, the interrupted round's training continues from its
    last epoch (:func:`train_bc` with its optimizer and streams) and later rounds run as they
    would have; the run ends with the weights of an uninterrupted one. A checkpoint without
    DAgger state (none, or the behaviour cloning's) starts at round 1.

    Raises:
        OptionError: ``resume`` with another config or other data than the checkpoint's.
    """
    cfg = config or DAggerConfig()
    rng = np.random.default_rng(cfg.seed)
    data = list(demos)
    history: list[EpochLog] = []
    iters: list[dict[str, Any]] = []
    out = Path(out_dir) if out_dir is not None else None
    t_start = time.perf_counter()
    first, shards = 1, []
    point = _dagger_resume_point(out, cfg, len(demos), len(episodes)) if resume and out is not None else None
    if point is not None:  # round point["iteration"] was collected and (partly) trained on
        from lingonav.training.demos import read_shard

        first, shards = int(point["iteration"]), list(point["shards"])
        rng.bit_generator.state = point["rng"]
        iters = [dict(r) for r in point["iterations"]]
        for name in shards:
            data += read_shard(out / DAGGER_DATA_DIR / name)  # type: ignore[operator]
    for i in range(first, cfg.iterations + 1):
        beta = cfg.beta_decay**i
        t0 = time.perf_counter()
        resuming = point is not None and i == first
        if resuming:
            stats = CollectionStats(**point["stats"])  # type: ignore[index]
            collect_s = float(point["collect_seconds"])  # type: ignore[index]
        else:
            pick = rng.choice(len(episodes), size=min(cfg.episodes_per_iteration, len(episodes)), replace=False)
            eps = [episodes[int(k)] for k in pick]
            stats = CollectionStats()
            rollout_cfg = DemoConfig(**{**asdict(cfg.rollout), "seed": cfg.seed * 1000 + i})
            agent = BCAgent(policy, name="dagger")
            new = list(
                rollout_trajectories(eps, scenes, rollout_cfg, learner=agent, beta=beta, drop_over_cap=False, stats=stats)
            )
            data += new
            if out is not None and new:
                from lingonav.training.demos import write_shard

                (out / DAGGER_DATA_DIR).mkdir(parents=True, exist_ok=True)
                shards.append(f"iteration_{i:03d}.npz")
                write_shard(out / DAGGER_DATA_DIR / shards[-1], new, lossless=True)
            collect_s = time.perf_counter() - t0
        state = {"config": asdict(cfg), "iteration": i, "rng": rng.bit_generator.state, "shards": list(shards),
                 "stats": stats.to_dict(), "collect_seconds": collect_s, "iterations": [dict(r) for r in iters],
                 "demos": len(demos), "episodes": len(episodes)}  # fmt: skip
        res = train_bc(
            data, val, cfg.bc, out, policy=policy, phase=f"dagger{i}", epochs=cfg.epochs_per_iteration,
            history=history, resume=resuming, training_extra={"dagger": state},
        )
        row = {
            "iteration": i, "beta": beta, **stats.to_dict(), "aggregate_trajectories": len(data),
            "rollout_success_rate": stats.successes / max(1, stats.kept), "collect_seconds": collect_s,
            "train_seconds": res.seconds,
        }
        iters.append(row)
        if log is not None:
            log(json.dumps(row))
        if out is not None:
            (out / "dagger_iterations.json").write_text(json.dumps(iters, indent=2) + "\n")
    return DAggerResult(policy, history, iters, time.perf_counter() - t_start)
