"""Training the seq2seq street agent with teacher forcing; evaluating any street agent through the one loop.

CleanRL-style: every hyperparameter is in :class:`StreetTrainConfig`, and
:func:`train_street_agent` reads top to bottom -- build the vocabulary, record the expert's
steps of every training route (:func:`lingonav.tasks.street.teacher_steps`), then for each
epoch shuffle, and for each batch run the decoder along the reference path (teacher forcing:
the previous action fed back is the expert's), sum the cross-entropy of the expert's action
over the steps, average over the batch, and take an SGD step. After each epoch the model is
scored on the dev routes (success under student forcing, then teacher-forced accuracy) and
the best epoch is kept (model selection on the dev region). Logged numbers per epoch:
``loss`` (mean per-episode summed cross-entropy), ``action_accuracy`` (teacher-forced, on the
training batches), ``dev_success``, ``dev_action_accuracy``, ``seconds``.

Evaluation goes through :func:`lingonav.tasks.loop.run_episodes` on a
:class:`~lingonav.tasks.street.StreetTaskBatch`, so every agent (the seq2seq policy, the
instruction-blind one, go-straight, the random walk, the directions program) sees exactly the
same observations: :func:`evaluate_street_agent` (student forcing: the agent goes where it
decides) and :func:`teacher_forced_accuracy` (the expert's action is executed, the agent's
proposal is scored, and recurrent agents are fed the executed action).

Checkpoints: :meth:`TrainedStreetAgent.save` writes a self-describing agent checkpoint (kind
``street_seq2seq``, :mod:`lingonav.agents.checkpoint`) holding the weights, the model and
training configs, the vocabulary (``config["vocab"]``, in index order) and the task settings
it must be run with (``task_config``: the instruction parts it reads and the view-feature
settings, :class:`~lingonav.tasks.street.ViewConfig`); ``lingonav evaluate --agent PATH.pt
--task street`` and :func:`lingonav.agents.checkpoint.load_agent` run it.
:meth:`TrainedStreetAgent.from_checkpoint` gives back the trained agent with its log.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import torch
from torch import nn

from lingonav.agents.seq2seq_street import (
    Seq2SeqConfig,
    Seq2SeqStreetAgent,
    Seq2SeqStreetPolicy,
    Vocab,
)
from lingonav.language.route_instructions import PARTS
from lingonav.tasks.loop import Step, run_episodes
from lingonav.tasks.street import (
    FeatureTable,
    StepRecords,
    StreetConfig,
    StreetEpisode,
    StreetTaskBatch,
    ViewConfig,
    direction_vectors,
    teacher_steps,
)
from lingonav.world.city import CityRegion

__all__ = [
    "StreetTrainConfig",
    "TrainedStreetAgent",
    "evaluate_street_agent",
    "mean_route_steps",
    "teacher_forced_accuracy",
    "train_street_agent",
]


@dataclass(frozen=True)
class StreetTrainConfig:
    """Hyperparameters of seq2seq training (defaults: the issue's SGD at learning rate 0.001).

    ``momentum`` is SGD's classical momentum (0 = plain SGD). ``parts`` selects the
    instruction parts the agent reads (the ablation); ``blind`` trains the instruction-blind
    baseline (one padding token instead of the instruction). ``threads`` is passed to
    ``torch.set_num_threads``. ``select_on_dev``: keep the epoch with the best dev success
    (ties: dev teacher-forced accuracy) instead of the last; needs dev routes.
    """

    epochs: int = 20
    batch_size: int = 32
    learning_rate: float = 0.001
    momentum: float = 0.9
    grad_clip: float = 5.0
    seed: int = 0
    threads: int = 1
    parts: tuple[str, ...] = PARTS
    max_instruction_tokens: int = 160
    max_steps: int = 80
    word_dim: int = 128
    hidden: int = 128
    dropout: float = 0.1
    blind: bool = False
    select_on_dev: bool = True

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class TrainedStreetAgent:
    """A trained model with its vocabulary, configs, training log and chosen epoch, and the
    view-feature settings its training features were made with (``views``)."""

    model: Seq2SeqStreetAgent
    vocab: Vocab
    config: StreetTrainConfig
    log: list[dict[str, float]]
    best_epoch: int = 0
    views: ViewConfig = field(default_factory=ViewConfig)

    def policy(self) -> Seq2SeqStreetPolicy:
        """The model as an observation-only agent (a fresh one each call)."""
        return Seq2SeqStreetPolicy(self.model, self.vocab, blind=self.config.blind, max_tokens=self.config.max_instruction_tokens)

    def task_config(self) -> StreetConfig:
        """The street task settings the agent must run with: its instruction parts and view features."""
        return StreetConfig(parts=tuple(self.config.parts), views=self.views)

    def checkpoint(self, meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The self-describing checkpoint dict (kind ``street_seq2seq``; see the module docstring)."""
        from lingonav.agents.checkpoint import checkpoint_dict

        config = {"model": asdict(self.model.config), "train": asdict(self.config), "vocab": list(self.vocab.words)}
        info = {"name": self.policy().name, "trainer": "lingonav.training.street_trainer", "log": [dict(r) for r in self.log],
                "best_epoch": int(self.best_epoch), **dict(meta or {})}  # fmt: skip
        return checkpoint_dict(
            kind="street_seq2seq", task="street", config=config, visual={}, meta=info, task_config=asdict(self.task_config()),
            state_dict={k: v.detach().clone() for k, v in self.model.state_dict().items()},
        )  # fmt: skip

    def save(self, path: Any, meta: Mapping[str, Any] | None = None) -> Any:
        """Write :meth:`checkpoint` to ``path`` (a ``.pt`` file; parents created); returns the path."""
        from lingonav.agents.checkpoint import save_checkpoint_file

        return save_checkpoint_file(path, self.checkpoint(meta))

    @classmethod
    def from_checkpoint(cls, checkpoint: Mapping[str, Any]) -> TrainedStreetAgent:
        """The trained agent a :meth:`checkpoint` dict holds (model in eval mode, log, chosen epoch)."""
        from lingonav.agents.checkpoint import dataclass_from_dict

        cfg = checkpoint["config"]
        with torch.random.fork_rng():  # building the model draws initial weights: leave the caller's stream alone
            model = Seq2SeqStreetAgent(dataclass_from_dict(Seq2SeqConfig, cfg["model"]))
        model.load_state_dict(checkpoint["state_dict"])
        views = dataclass_from_dict(ViewConfig, checkpoint.get("task_config", {}).get("views", {}))
        meta = checkpoint.get("meta", {})
        return cls(model.eval(), Vocab(list(cfg["vocab"])), dataclass_from_dict(StreetTrainConfig, cfg["train"]),
                   [dict(r) for r in meta.get("log", [])], int(meta.get("best_epoch", 0)), views)  # fmt: skip


def _batch_tensors(
    table: np.ndarray, steps: Sequence[StepRecords]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pad B episodes' step records to T steps: candidates (B, T, K, D), mask (B, T, K),
    panorama (B, T, 8, D), expert actions (B, T) (-100 = padding), step mask (B, T)."""
    lengths = [len(s) for s in steps]
    t_max = max(lengths)
    flat = StepRecords(*(np.concatenate([getattr(s, f) for s in steps]) for f in StepRecords.__dataclass_fields__))
    cand, pano = direction_vectors(table, flat)
    b, k, d = len(steps), cand.shape[1], cand.shape[2]
    cands = np.zeros((b, t_max, k, d), np.float32)
    panos = np.zeros((b, t_max, pano.shape[1], d), np.float32)
    masks = np.zeros((b, t_max, k), bool)
    acts = np.full((b, t_max), -100, np.int64)
    start = 0
    for i, n in enumerate(lengths):
        cands[i, :n] = cand[start : start + n]
        panos[i, :n] = pano[start : start + n]
        masks[i, :n] = flat.cand_mask[start : start + n]
        acts[i, :n] = flat.action[start : start + n]
        start += n
    valid = acts >= 0
    # Padded steps still run through the decoder: give them one real slot so softmax is finite.
    masks[~valid, 0] = True
    return torch.from_numpy(cands), torch.from_numpy(masks), torch.from_numpy(panos), torch.from_numpy(acts), torch.from_numpy(valid)


def _teacher_forced(
    model: Seq2SeqStreetAgent, vocab: Vocab, texts: Sequence[str], batch: tuple[torch.Tensor, ...], max_tokens: int,
    blind: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Logits ``(B, T, K + 1)`` along the reference paths, feeding back the expert's actions."""
    cands, masks, panos, acts, _valid = batch
    tokens, tmask = vocab.batch(texts, max_tokens, blind=blind)
    state = model.start(tokens, tmask)
    # Nothing but the recurrence depends on the decoder state: project every step at once.
    views = model.project_views(panos)  # (B, T, 8, V)
    prev = model.embed_actions(cands, acts.clamp(min=0))  # (B, T, A): embedding of a_t
    out = []
    for t in range(cands.shape[1]):
        if t > 0:
            state.prev_action = prev[:, t - 1]
        logits, state = model.step(state, cands[:, t], masks[:, t], views=views[:, t])
        out.append(logits)
    return torch.stack(out, dim=1), acts


def train_street_agent(
    regions: Sequence[CityRegion],
    episodes: Sequence[StreetEpisode],
    table: FeatureTable,
    config: StreetTrainConfig = StreetTrainConfig(),
    *,
    dev_episodes: Sequence[StreetEpisode] = (),
    log_fn: Any = None,
) -> TrainedStreetAgent:
    """Train a :class:`Seq2SeqStreetAgent` on ``episodes`` (of ``regions``, whose features are
    in ``table``) with teacher forcing, selecting the epoch on ``dev_episodes`` (also of
    ``regions``); see the module docstring. ``log_fn`` is called with each epoch's row (a dict;
    :class:`~lingonav.training.tensorboard.TensorBoardLog` with ``step_field="epoch"`` logs it)."""
    torch.manual_seed(config.seed)
    torch.set_num_threads(int(config.threads))
    rng = np.random.default_rng(config.seed)
    by_id = {r.id: r for r in regions}
    texts = [e.text(config.parts) for e in episodes]
    vocab = Vocab.build(texts)
    steps = [teacher_steps(by_id[e.scene_id], e, table.offsets[e.scene_id]) for e in episodes]
    mcfg = Seq2SeqConfig(
        vocab_size=len(vocab), direction_dim=table.dim + 4, word_dim=config.word_dim, hidden=config.hidden, dropout=config.dropout
    )
    model = Seq2SeqStreetAgent(mcfg)
    optimizer = torch.optim.SGD(model.parameters(), lr=config.learning_rate, momentum=config.momentum)
    loss_fn = nn.CrossEntropyLoss(ignore_index=-100, reduction="sum")
    log: list[dict[str, float]] = []
    select = config.select_on_dev and len(dev_episodes) > 0
    best: tuple[float, float] = (-1.0, -1.0)
    best_state: dict[str, Any] | None = None
    best_epoch = config.epochs
    dev_regions = {e.scene_id: by_id[e.scene_id] for e in dev_episodes}
    street_cfg = StreetConfig(parts=config.parts, max_steps=config.max_steps)
    for epoch in range(config.epochs):
        t0 = time.perf_counter()
        model.train()
        order = rng.permutation(len(episodes))
        total_loss, hits, counted = 0.0, 0, 0
        for s in range(0, len(order), config.batch_size):
            idx = order[s : s + config.batch_size]
            batch = _batch_tensors(table.vectors, [steps[i] for i in idx])
            logits, acts = _teacher_forced(model, vocab, [texts[i] for i in idx], batch, config.max_instruction_tokens, config.blind)
            loss = loss_fn(logits.reshape(-1, logits.shape[-1]), acts.reshape(-1)) / len(idx)
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            optimizer.step()
            valid = acts >= 0
            hits += int((logits.argmax(-1) == acts)[valid].sum())
            counted += int(valid.sum())
            total_loss += float(loss.detach()) * len(idx)
        row = {
            "epoch": float(epoch + 1),
            "loss": total_loss / max(1, len(episodes)),
            "action_accuracy": hits / max(1, counted),
        }
        if select:
            model.eval()
            agent = TrainedStreetAgent(model, vocab, config, log)
            per = evaluate_street_agent(agent.policy(), dev_regions, dev_episodes, street_cfg)
            row["dev_success"] = float(np.mean([m["success"] for m in per]))
            row["dev_action_accuracy"] = float(np.mean(teacher_forced_accuracy(agent.policy(), dev_regions, dev_episodes, street_cfg)))
            score = (row["dev_success"], row["dev_action_accuracy"])
            if score > best:
                best, best_state, best_epoch = score, copy.deepcopy(model.state_dict()), epoch + 1
        row["seconds"] = time.perf_counter() - t0
        log.append(row)
        if log_fn is not None:
            log_fn(row)
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    return TrainedStreetAgent(model, vocab, config, log, best_epoch, table.config)


def _street_batch(regions: Mapping[str, CityRegion], config: StreetConfig | None, width: int) -> StreetTaskBatch:
    return StreetTaskBatch(dict(regions), width, config=config or StreetConfig())


def evaluate_street_agent(
    agent: Any,
    regions: Mapping[str, CityRegion] | Sequence[CityRegion],
    episodes: Sequence[StreetEpisode],
    config: StreetConfig | None = None,
    *,
    batch_size: int = 64,
) -> list[dict[str, float]]:
    """Per-episode street metrics of ``agent`` (student forcing: it goes where it decides),
    in the order of ``episodes``, run through :func:`~lingonav.tasks.loop.run_episodes`."""
    regs = _region_map(regions)
    batch = _street_batch(regs, config, max(1, min(batch_size, len(episodes))))
    order = {e.episode_id: i for i, e in enumerate(episodes)}
    out: list[dict[str, float]] = [{} for _ in episodes]
    for _, ep, res in run_episodes(batch, agent, episodes):
        assert res is not None
        out[order[ep.episode_id]] = res["metrics"]
    return out


def teacher_forced_accuracy(
    agent: Any,
    regions: Mapping[str, CityRegion] | Sequence[CityRegion],
    episodes: Sequence[StreetEpisode],
    config: StreetConfig | None = None,
    *,
    batch_size: int = 64,
) -> np.ndarray:
    """Per-episode action accuracy under teacher forcing: the expert's action (the next node of
    the reference route, STOP at its end) is executed at every step, and the fraction of steps
    where ``agent`` proposed the same action is the episode's accuracy (Hermann et al., 2020's
    teacher-forced accuracy). Any agent of the loop's protocol; recurrent ones are fed the
    executed action through ``record_taken``."""
    regs = _region_map(regions)
    cfg = replace(config or StreetConfig(), max_steps=max(200, (config or StreetConfig()).max_steps))
    batch = _street_batch(regs, cfg, max(1, min(batch_size, len(episodes))))
    hits = np.zeros(batch.num_slots)
    steps = np.zeros(batch.num_slots)

    def choose(obs: Mapping[str, np.ndarray], proposed: np.ndarray, b: Any) -> np.ndarray:
        return b.expert_actions()

    def on_step(step: Step) -> None:
        live = step.live
        hits[live] += step.proposed[live] == step.actions[live]
        steps[live] += 1

    order = {e.episode_id: i for i, e in enumerate(episodes)}
    out = np.zeros(len(episodes))
    for slot, ep, _ in run_episodes(batch, agent, episodes, choose=choose, on_step=on_step):
        out[order[ep.episode_id]] = hits[slot] / max(1.0, steps[slot])
        hits[slot] = steps[slot] = 0
    return out


def _region_map(regions: Mapping[str, CityRegion] | Sequence[CityRegion]) -> dict[str, CityRegion]:
    return dict(regions) if isinstance(regions, Mapping) else {r.id: r for r in regions}


def mean_route_steps(episodes: Sequence[StreetEpisode]) -> float:
    """Mean number of moves of the reference routes (the go-straight length, the random walk's stop rate)."""
    return float(np.mean([len(e.path) - 1 for e in episodes])) if episodes else math.nan


