"""Behaviour cloning of the NAV-NF graph agents' candidate scorers, and the rollout loop they are
evaluated with: where an agent fitted when it is built (``lingonav evaluate --agent roam``) and the
trainers (:mod:`lingonav.training.navnf_trainer`, which re-exports all of it) both reach them.

Demonstrations (:func:`collect_demonstrations`): the NAV-NF expert
(:meth:`lingonav.tasks.navnf.NavNFTaskBatch.expert_actions`) walks each training episode's
reference path -- the reach path, then the rest of the path to the object and STOP
(feasible) or the explore path and NOT_FOUND (infeasible) -- through the one episode loop
(:func:`lingonav.tasks.loop.run_episodes`), and every step is recorded as
(:func:`lingonav.agents.navnf_agents.step_features` of the step's *observations*, the expert's
action): the features a learned agent computes at test time, from the same sensors (the
agents' detector, the room recogniser), so training and test inputs match. The expert's
labels and the cut of the reach demonstrations are privileged training-time supervision:
``stage="reach"`` keeps only the steps before the expert first stands in a room of the target
type (ground truth; ROAM's room navigator learns from reach paths only); ``stage="full"`` keeps
every step (the one-stage supervised agent).

Training (:func:`train_scorer`), CleanRL style: one loop, hyperparameters in
:class:`NavNFTrainConfig`, cross-entropy over candidates + STOP + NOT_FOUND, Adam, gradient
clipping; after every epoch the model is rolled out on the validation episodes and the
checkpoint with the best ``select_metric`` (``reach_sr`` for the navigator, ``reach_found_sr``
for the supervised agent) is kept. Every logged number is a named field of :class:`EpochLog`.

:func:`fit_navigator` trains ROAM's room navigator the way ``lingonav bench navnf`` does (reach
demonstrations of the training episodes, the checkpoint of the best Reach SR on val_seen) and
says what it did.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lingonav.agents.navnf_agents import (
    ROAMAgent,
    ScorerConfig,
    collate_features,
    label_of,
    make_scorer,
    new_memory,
    slot_view,
    step_features,
    update_memory,
)
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.loop import run_episodes
from lingonav.tasks.navnf import NavNFEpisode, NavNFTaskBatch
from lingonav.tasks.navnf_sensors import NavNFSensorConfig, node_room_types
from lingonav.world.scene import Scene


# --- rollouts -------------------------------------------------------------------------------
def rollout(
    agent: Any, episodes: Sequence[NavNFEpisode], scenes: Mapping[str, Scene], *, batch_size: int = 16,
    sensors: NavNFSensorConfig | None = None,
) -> list[dict[str, Any]]:
    """Run ``agent`` on every episode (``batch_size`` at a time, the task's ``sensors``); one result record per episode, in order."""
    if not episodes:
        return []
    batch = NavNFTaskBatch(scenes, min(batch_size, len(episodes)), sensors=sensors)
    results = {ep.episode_id: rec for _s, ep, rec in run_episodes(batch, agent, episodes)}
    return [results[e.episode_id] for e in episodes]  # type: ignore[misc]


# --- demonstrations -------------------------------------------------------------------------
@dataclass
class Demonstrations:
    """Step samples: features and class labels (candidate index, K = STOP, K + 1 = NOT_FOUND per step's own K)."""

    features: list[dict[str, np.ndarray]]
    actions: list[int]  # batch actions (candidate k, STOP = -1, NOT_FOUND = -2)

    def __len__(self) -> int:
        return len(self.actions)


class _DemoRecorder:
    """The expert, recording each step's observation features and its own action (privileged:
    the expert's actions and, for ``stage="reach"``, the ground-truth room type it stands in)."""

    name = "expert (demonstrations)"
    privileged = ("expert_actions", "room_labels")

    def __init__(self, stage: str, demos: Demonstrations) -> None:
        self.stage = stage
        self.demos = demos
        self.mem: dict[int, Any] = {}

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            self.mem.pop(int(s), None)

    def act(self, observations: Mapping[str, np.ndarray], batch: Any) -> np.ndarray:
        expert = batch.expert_actions()
        for b in np.flatnonzero(observations["active"]):
            b = int(b)
            mem = self.mem.get(b)
            if mem is None:
                mem = self.mem[b] = new_memory(str(observations["instruction"][b]))
            view = slot_view(observations, b)
            update_memory(view, mem)
            if self.stage == "reach":
                if int(node_room_types(batch.scenes[batch.scene_of[b]])[view.here]) == mem.target_type:
                    expert[b] = GraphSim.STOP  # the navigator's demonstration ends on entering the room
                    continue
            self.demos.features.append(step_features(view, mem))
            self.demos.actions.append(int(expert[b]))
            mem.steps += 1
        return expert


def collect_demonstrations(
    episodes: Sequence[NavNFEpisode], scenes: Mapping[str, Scene], *, stage: str = "full", batch_size: int = 32,
    sensors: NavNFSensorConfig | None = None,
) -> Demonstrations:
    """Expert steps on ``episodes`` (see the module docstring for ``stage``)."""
    if stage not in ("full", "reach"):
        raise ValueError(f"stage must be 'full' or 'reach', got {stage!r}")
    demos = Demonstrations([], [])
    if not episodes:
        return demos
    batch = NavNFTaskBatch(scenes, min(batch_size, len(episodes)), sensors=sensors)
    for _ in run_episodes(batch, _DemoRecorder(stage, demos), episodes):
        pass
    return demos


# --- training -------------------------------------------------------------------------------
@dataclass
class NavNFTrainConfig:
    """Hyperparameters of behaviour cloning for :class:`~lingonav.agents.navnf_agents.CandidateScorer`."""

    scorer: ScorerConfig = field(default_factory=ScorerConfig)
    """The candidate scorer's network."""
    epochs: int = 12
    """Passes over the demonstrations."""
    batch_size: int = 64
    """Steps per minibatch."""
    learning_rate: float = 2e-3
    """Adam's step size (``lr`` before the trainers shared one naming scheme)."""
    weight_decay: float = 1e-5
    """Adam's L2 weight decay."""
    grad_clip: float = 1.0
    """Gradient norm clipping."""
    seed: int = 0
    """Seeds the weights and the minibatch order."""
    threads: int = 1
    """torch threads (tiny MLPs: one thread is fastest, and two spin-wait badly on a shared 2-core machine)."""
    select_metric: str = "reach_found_sr"
    """Metric of the validation rollout that picks the checkpoint."""


@dataclass
class EpochLog:
    """One row of the training log."""

    epoch: int
    train_loss: float
    train_accuracy: float  # expert action predicted (argmax), over training steps
    val_metric: float  # select_metric of the validation rollout
    seconds: float


def _labels(feats: Sequence[dict[str, np.ndarray]], actions: Sequence[int]) -> np.ndarray:
    k = max(1, max(len(f["cand_type"]) for f in feats))
    return np.array([label_of(a, k) for a in actions], dtype=np.int64)


def train_scorer(
    demos: Demonstrations,
    config: NavNFTrainConfig,
    validate: Callable[[Any], float] | None = None,
    log: Callable[[EpochLog], None] | None = None,
) -> tuple[Any, list[EpochLog]]:
    """Fit a scorer to ``demos``; returns the best model by ``validate(model)`` (the last one without it) and the log."""
    import torch

    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    model = make_scorer(config.scorer)
    opt = torch.optim.Adam(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    rng = np.random.default_rng(config.seed)
    n = len(demos)
    if n == 0:
        raise ValueError("no demonstration steps to train on")
    best_model, best_val = copy.deepcopy(model), -np.inf
    rows: list[EpochLog] = []
    for epoch in range(1, config.epochs + 1):
        t0 = time.perf_counter()
        model.train()
        order = rng.permutation(n)
        total_loss = correct = seen = 0.0
        for s in range(0, n, config.batch_size):
            idx = order[s : s + config.batch_size]
            f = [demos.features[i] for i in idx]
            t = collate_features(f)
            y = torch.from_numpy(_labels(f, [demos.actions[i] for i in idx]))
            logits = model(t["cand"], t["cand_type"], t["mask"], t["glob"], t["cur_type"], t["target_type"])
            loss = torch.nn.functional.cross_entropy(logits, y)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
            total_loss += loss.item() * len(idx)
            correct += float((logits.argmax(dim=1) == y).sum())
            seen += len(idx)
        model.eval()
        val = float(validate(model)) if validate is not None else float("nan")
        row = EpochLog(epoch, total_loss / seen, correct / seen, val, time.perf_counter() - t0)
        rows.append(row)
        if log is not None:
            log(row)
        if validate is None or val > best_val:
            best_val, best_model = val, copy.deepcopy(model)
    return best_model.eval(), rows


# --- ROAM's room navigator, fitted where it is built ---------------------------------------------
#: Epochs :func:`fit_navigator` trains for (``lingonav bench navnf``'s default size).
NAVIGATOR_EPOCHS = 12


def reach_rate(records: Sequence[Mapping[str, Any]]) -> float:
    """Reach SR of rollout records: the share of episodes whose walk visited the target room
    (``metrics["reach_success"]`` of :meth:`lingonav.tasks.navnf.NavNFTaskBatch.result`; NaN for none)."""
    return float(np.mean([float(r["metrics"]["reach_success"]) for r in records])) if records else float("nan")


def fit_navigator(
    train: Sequence[NavNFEpisode], scenes: Mapping[str, Scene], *, val: Sequence[NavNFEpisode] = (), seed: int = 0,
    epochs: int = NAVIGATOR_EPOCHS, sensors: NavNFSensorConfig | None = None,
) -> tuple[Any, dict[str, Any]]:
    """ROAM's stage-1 room navigator, trained as ``lingonav bench navnf`` trains it; returns the
    model and its settings (what it was trained on, for ``metrics.json``).

    Behaviour cloning (:func:`train_scorer`, seeded by ``seed``) on the reach demonstrations of
    ``train`` (:func:`collect_demonstrations`, ``stage="reach"``) under the task's ``sensors``
    (default: the task's own, :class:`~lingonav.tasks.navnf_sensors.NavNFSensorConfig`); after
    every epoch ROAM with the model is rolled out on ``val`` and the epoch with the best Reach SR
    is kept (the last one without ``val``). Deterministic: the same episodes and seed give the
    same weights.

    Raises:
        ValueError: ``train`` gives no demonstration step (no episode, or none leaves its start room).
    """
    demos = collect_demonstrations(train, scenes, stage="reach", sensors=sensors)
    if not len(demos):
        raise ValueError(f"no reach demonstration steps in {len(train)} training episode(s)")
    import torch

    config = NavNFTrainConfig(epochs=epochs, seed=seed, select_metric="reach_sr")
    validate = (lambda model: reach_rate(rollout(ROAMAgent(model), val, scenes, sensors=sensors))) if val else None
    threads = torch.get_num_threads()
    try:
        model, rows = train_scorer(demos, config, validate)
    finally:
        torch.set_num_threads(threads)  # train_scorer sets its own; the process keeps the one it had
    settings: dict[str, Any] = {
        "trained_on": "the dataset's train split (behaviour cloning on the expert's reach paths)",
        "train_episodes": len(train), "train_houses": len({e.scene_id for e in train}),
        "demonstration_steps": len(demos), "epochs": epochs, "seed": seed,
    }  # fmt: skip
    if val:
        vals = [r.val_metric for r in rows]
        best = int(np.argmax(vals))  # the first best epoch, the one train_scorer keeps
        settings |= {"selected_by": "Reach SR on val_seen", "val_episodes": len(val), "selected_epoch": rows[best].epoch,
                     "val_reach_sr": float(vals[best])}  # fmt: skip
    else:
        settings |= {"selected_by": "the last epoch (no val_seen episodes)", "selected_epoch": epochs}
    return model, settings
