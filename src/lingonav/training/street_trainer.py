"""Training the seq2seq street agent with teacher forcing; evaluating it with student forcing.

CleanRL-style: every hyperparameter is in :class:`StreetTrainConfig`, and
:func:`train_street_agent` reads top to bottom -- build the vocabulary, record the expert's
steps of every training route (:func:`lingonav.tasks.street.teacher_steps`), then for each
epoch shuffle, and for each batch run the decoder along the reference path (teacher forcing:
the previous action fed back is the expert's), sum the cross-entropy of the expert's action
over the steps, average over the batch, and take an SGD step. Logged numbers per epoch:
``loss`` (mean per-episode summed cross-entropy), ``action_accuracy`` (teacher-forced, on the
training batches), ``seconds``.

Evaluation: :func:`teacher_forced_accuracy` (per episode, the fraction of steps where the
argmax is the expert's action, the agent kept on the reference path) and
:func:`evaluate_student_forcing` (the agent acts greedily and goes where it decides, as in
test conditions), scored with :func:`lingonav.tasks.street.score_trajectories`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from lingonav.agents.seq2seq_street import DecoderState, Seq2SeqConfig, Seq2SeqStreetAgent, Vocab
from lingonav.language.route_instructions import PARTS
from lingonav.tasks.street import (
    MAX_CANDIDATES,
    FeatureTable,
    StepRecords,
    StreetEpisode,
    direction_vectors,
    run_policy,
    score_trajectories,
    teacher_steps,
)
from lingonav.world.city import CityRegion

__all__ = [
    "StreetTrainConfig",
    "TrainedStreetAgent",
    "evaluate_student_forcing",
    "teacher_forced_accuracy",
    "train_street_agent",
]


@dataclass(frozen=True)
class StreetTrainConfig:
    """Hyperparameters of seq2seq training (defaults: the issue's SGD at learning rate 0.001).

    ``momentum`` is SGD's classical momentum (0 = plain SGD). ``parts`` selects the
    instruction parts the agent reads (the ablation). ``threads`` is passed to
    ``torch.set_num_threads``.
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
    word_dim: int = 64
    hidden: int = 128
    dropout: float = 0.1

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class TrainedStreetAgent:
    """A trained model with its vocabulary, configs and training log."""

    model: Seq2SeqStreetAgent
    vocab: Vocab
    config: StreetTrainConfig
    log: list[dict[str, float]]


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
    model: Seq2SeqStreetAgent, vocab: Vocab, texts: Sequence[str], batch: tuple[torch.Tensor, ...], max_tokens: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Logits ``(B, T, K + 1)`` along the reference paths, feeding back the expert's actions."""
    cands, masks, panos, acts, _valid = batch
    tokens, tmask = vocab.batch(texts, max_tokens)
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
    log_fn: Any = None,
) -> TrainedStreetAgent:
    """Train a :class:`Seq2SeqStreetAgent` on ``episodes`` (of ``regions``, whose features are
    in ``table``) with teacher forcing; see the module docstring."""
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
    for epoch in range(config.epochs):
        t0 = time.perf_counter()
        model.train()
        order = rng.permutation(len(episodes))
        total_loss, hits, counted = 0.0, 0, 0
        for s in range(0, len(order), config.batch_size):
            idx = order[s : s + config.batch_size]
            batch = _batch_tensors(table.vectors, [steps[i] for i in idx])
            logits, acts = _teacher_forced(model, vocab, [texts[i] for i in idx], batch, config.max_instruction_tokens)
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
            "seconds": time.perf_counter() - t0,
        }
        log.append(row)
        if log_fn is not None:
            log_fn(row)
    model.eval()
    return TrainedStreetAgent(model, vocab, config, log)


@torch.no_grad()
def teacher_forced_accuracy(
    agent: TrainedStreetAgent,
    regions: Sequence[CityRegion],
    episodes: Sequence[StreetEpisode],
    table: FeatureTable,
    batch_size: int = 32,
) -> np.ndarray:
    """Per-episode action accuracy under teacher forcing (fraction of the episode's steps
    whose argmax action is the expert's)."""
    by_id = {r.id: r for r in regions}
    agent.model.eval()
    out = np.zeros(len(episodes))
    for s in range(0, len(episodes), batch_size):
        chunk = episodes[s : s + batch_size]
        steps = [teacher_steps(by_id[e.scene_id], e, table.offsets[e.scene_id]) for e in chunk]
        batch = _batch_tensors(table.vectors, steps)
        logits, acts = _teacher_forced(agent.model, agent.vocab, [e.text(agent.config.parts) for e in chunk], batch, agent.config.max_instruction_tokens)
        valid = acts >= 0
        hit = ((logits.argmax(-1) == acts) & valid).sum(1).double() / valid.sum(1).double()
        out[s : s + len(chunk)] = hit.numpy()
    return out


@torch.no_grad()
def evaluate_student_forcing(
    agent: TrainedStreetAgent,
    regions: Sequence[CityRegion],
    episodes: Sequence[StreetEpisode],
    table: FeatureTable,
    *,
    max_steps: int | None = None,
) -> tuple[list[list[int]], list[dict[str, float]]]:
    """Greedy decoding where the agent goes where it decides; returns per-episode node
    trajectories and street metrics, in the order of ``episodes``."""
    model = agent.model
    model.eval()
    limit = agent.config.max_steps if max_steps is None else int(max_steps)
    traj_out: list[list[int]] = [[] for _ in episodes]
    metrics_out: list[dict[str, float]] = [{} for _ in episodes]
    for region in regions:
        idx = [i for i, e in enumerate(episodes) if e.scene_id == region.id]
        if not idx:
            continue
        eps = [episodes[i] for i in idx]

        def start(batch_eps: Sequence[StreetEpisode]) -> DecoderState:
            tokens, tmask = agent.vocab.batch([e.text(agent.config.parts) for e in batch_eps], agent.config.max_instruction_tokens)
            return model.start(tokens, tmask)

        def step(rec: StepRecords, state: DecoderState) -> tuple[np.ndarray, DecoderState]:
            cand, pano = direction_vectors(table.vectors, rec)
            c = torch.from_numpy(cand)
            logits, state = model.step(state, c, torch.from_numpy(rec.cand_mask), torch.from_numpy(pano))
            actions = logits.argmax(dim=1)
            state = model.advance(state, c, actions)
            return actions.numpy().astype(np.int64), state

        traj = run_policy(region, eps, start, step, offset=table.offsets[region.id], max_steps=limit)
        scores = score_trajectories(region, eps, traj)
        for i, t, m in zip(idx, traj, scores):
            traj_out[i] = t
            metrics_out[i] = m
    return traj_out, metrics_out


def mean_route_steps(episodes: Sequence[StreetEpisode]) -> float:
    """Mean number of moves of the reference routes (for the random walk's stop rate)."""
    return float(np.mean([len(e.path) - 1 for e in episodes])) if episodes else math.nan


__all__ += ["mean_route_steps", "MAX_CANDIDATES"]
