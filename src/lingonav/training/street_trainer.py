"""Training the seq2seq street agent with teacher forcing; evaluating any street agent through the one loop.

CleanRL-style: every hyperparameter is in :class:`StreetTrainConfig`, and
:func:`train_street_agent` reads top to bottom -- build the vocabulary, record the expert's
steps of every training route (:func:`lingonav.tasks.street.teacher_steps`), then for each
epoch shuffle, and for each batch run the decoder along the reference path (teacher forcing:
the previous action fed back is the expert's), sum the cross-entropy of the expert's action
over the steps, average over the batch, and take an optimizer step (SGD or Adam). After each epoch the model is
scored on the dev routes (success under student forcing, then teacher-forced accuracy) and
the best epoch is kept (model selection on the dev region); with ``patience``, training stops
once the dev success and the dev loss (by ``min_delta``) have not improved for that many epochs. Logged numbers per
epoch: ``loss`` (mean per-episode summed cross-entropy), ``action_accuracy`` (teacher-forced,
on the training batches), ``dev_success``, ``dev_action_accuracy``, ``dev_loss`` (mean
per-route summed cross-entropy, eval mode), ``train_seconds``, ``dev_seconds``, ``seconds``
(wall), ``train_cpu_seconds``, ``dev_cpu_seconds`` (CPU seconds of this process).

Speed (2 CPU cores): batches are bucketed by instruction length; the encoder runs unpacked
(:meth:`~lingonav.agents.seq2seq_street.Seq2SeqStreetAgent.encode`) and the teacher-forced
decoder steps only its recurrence
(:meth:`~lingonav.agents.seq2seq_street.Seq2SeqStreetAgent.teacher_forced`); teacher-forced
accuracy and loss of the seq2seq on dev or test routes are one batched pass
(:func:`seq2seq_teacher_forced_accuracy`), the same numbers as the episode loop's.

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
    StreetScene,
    StreetTaskBatch,
    ViewConfig,
    direction_vectors,
    teacher_steps_many,
)
from lingonav.world.city import CityRegion

__all__ = [
    "StreetTrainConfig",
    "TrainedStreetAgent",
    "evaluate_street_agent",
    "mean_route_steps",
    "record_steps",
    "seq2seq_teacher_forced_accuracy",
    "teacher_forced_accuracy",
    "train_street_agent",
]


@dataclass(frozen=True)
class StreetTrainConfig:
    """Hyperparameters of seq2seq training (defaults: issue 8's SGD at learning rate 0.001;
    ``lingonav bench street`` trains with Adam at 0.001, under which the seq2seq leaves the
    language-blind prior within a few epochs where SGD stays at it).

    ``optimizer``: ``"sgd"`` (with ``momentum``, SGD's classical momentum; 0 = plain SGD) or
    ``"adam"`` (``momentum`` unused). ``parts`` selects the
    instruction parts the agent reads (the ablation); ``blind`` trains the instruction-blind
    baseline (one padding token instead of the instruction). ``threads`` is passed to
    ``torch.set_num_threads`` (0: leave torch's setting). ``select_on_dev``: keep the epoch
    with the best dev success (ties: dev teacher-forced accuracy) instead of the last; needs dev
    routes. ``patience``: stop when that many epochs in a row improved neither the best dev
    success nor the best dev loss (teacher-forced cross-entropy) by more than ``min_delta``
    (relative; 1 %): "``epochs`` or convergence"; 0 runs every epoch.
    """

    epochs: int = 20
    batch_size: int = 32
    learning_rate: float = 0.001
    momentum: float = 0.9
    optimizer: str = "sgd"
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
    patience: int = 0
    min_delta: float = 0.01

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
    """Logits ``(B, T, K + 1)`` along the reference paths, feeding back the expert's actions
    (:meth:`Seq2SeqStreetAgent.teacher_forced`: only the recurrence runs step by step)."""
    cands, masks, panos, acts, _valid = batch
    tokens, tmask = vocab.batch(texts, max_tokens, blind=blind)
    state = model.start(tokens, tmask)
    return model.teacher_forced(state, cands, masks, panos, acts), acts


def record_steps(regions: Mapping[str, Any], episodes: Sequence[StreetEpisode], table: FeatureTable) -> list[StepRecords]:
    """The expert's steps of every episode (:func:`~lingonav.tasks.street.teacher_steps_many`
    per region, node rows offset into ``table``), in the order of ``episodes``."""
    out: list[StepRecords | None] = [None] * len(episodes)
    by_scene: dict[str, list[int]] = {}
    for i, e in enumerate(episodes):
        by_scene.setdefault(e.scene_id, []).append(i)
    for sid, idx in by_scene.items():
        for i, rec in zip(idx, teacher_steps_many(regions[sid], [episodes[i] for i in idx], table.offsets[sid])):
            out[i] = rec
    return out  # type: ignore[return-value]


def _bucketed_batches(lengths: np.ndarray, batch_size: int, rng: np.random.Generator, pool: int = 16) -> list[np.ndarray]:
    """One epoch's batches: the routes shuffled, cut into pools of ``pool`` batches, each pool
    sorted by ``lengths`` (instruction tokens; padding is what a batch costs beyond its
    routes) and cut into batches, and the batches shuffled. Every route once per epoch."""
    order = rng.permutation(len(lengths))
    batches: list[np.ndarray] = []
    size = batch_size * pool
    for s in range(0, len(order), size):
        chunk = order[s : s + size]
        chunk = chunk[np.argsort(lengths[chunk], kind="stable")]
        batches += [chunk[i : i + batch_size] for i in range(0, len(chunk), batch_size)]
    return [batches[i] for i in rng.permutation(len(batches))]


@torch.no_grad()
def _teacher_forced_scores(
    model: Seq2SeqStreetAgent, vocab: Vocab, texts: Sequence[str], steps: Sequence[StepRecords], vectors: np.ndarray,
    max_tokens: int, blind: bool, batch_size: int = 64,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-route teacher-forced action accuracy and summed cross-entropy of ``model`` in eval
    mode, batched (routes sorted by instruction length so batches pad little)."""
    was_training = model.training
    model.eval()
    acc = np.zeros(len(steps))
    loss = np.zeros(len(steps))
    order = np.argsort([len(t) for t in texts], kind="stable")
    for s in range(0, len(order), batch_size):
        idx = order[s : s + batch_size]
        batch = _batch_tensors(vectors, [steps[i] for i in idx])
        logits, acts = _teacher_forced(model, vocab, [texts[i] for i in idx], batch, max_tokens, blind)
        valid = acts >= 0
        hits = ((logits.argmax(-1) == acts) & valid).sum(1).numpy()
        acc[idx] = hits / valid.sum(1).clamp(min=1).numpy()
        ce = nn.functional.cross_entropy(logits.reshape(-1, logits.shape[-1]), acts.reshape(-1), ignore_index=-100, reduction="none")
        loss[idx] = ce.reshape(acts.shape).sum(1).numpy()
    model.train(was_training)
    return acc, loss


def seq2seq_teacher_forced_accuracy(
    agent: TrainedStreetAgent,
    regions: Mapping[str, CityRegion | StreetScene] | Sequence[CityRegion | StreetScene],
    episodes: Sequence[StreetEpisode],
    table: FeatureTable,
    *,
    steps: Sequence[StepRecords] | None = None,
    parts: Sequence[str] | None = None,
    batch_size: int = 64,
) -> np.ndarray:
    """:func:`teacher_forced_accuracy` of a trained seq2seq agent's policy, computed the fast
    way: the expert's steps of each route (:func:`~lingonav.tasks.street.teacher_steps`, or
    ``steps`` recorded with ``table``'s offsets) in one teacher-forced pass per batch of
    routes instead of an episode loop. The same numbers: the policy sees the same candidates
    and view features (``table`` must hold the features the agent was trained on) and is fed
    the expert's previous action. ``parts``: the instruction parts (default the agent's)."""
    if table.config != agent.views:
        raise ValueError(f"the feature table was made with {table.config}, the agent was trained on {agent.views}")
    regs = _region_map(regions)
    if steps is None:
        steps = record_steps(regs, episodes, table)
    texts = [e.text(tuple(parts) if parts is not None else agent.config.parts) for e in episodes]
    cfg = agent.config
    return _teacher_forced_scores(agent.model, agent.vocab, texts, steps, table.vectors, cfg.max_instruction_tokens, cfg.blind, batch_size)[0]


def train_street_agent(
    regions: Sequence[CityRegion | StreetScene],
    episodes: Sequence[StreetEpisode],
    table: FeatureTable,
    config: StreetTrainConfig = StreetTrainConfig(),
    *,
    dev_episodes: Sequence[StreetEpisode] = (),
    log_fn: Any = None,
) -> TrainedStreetAgent:
    """Train a :class:`Seq2SeqStreetAgent` on ``episodes`` (of ``regions``: city regions, or
    :class:`~lingonav.tasks.street.StreetScene` s of bare graphs with a
    :meth:`FeatureTable.zeros` table; their features are in ``table``) with teacher forcing, selecting the epoch on ``dev_episodes`` (also of
    ``regions``) and stopping early on them (``config.patience``); see the module docstring.
    ``log_fn`` is called with each epoch's row (a dict;
    :class:`~lingonav.training.tensorboard.TensorBoardLog` with ``step_field="epoch"`` logs it)."""
    torch.manual_seed(config.seed)
    if config.threads > 0:
        torch.set_num_threads(int(config.threads))
    rng = np.random.default_rng(config.seed)
    by_id = {r.id: r for r in regions}
    texts = [e.text(config.parts) for e in episodes]
    vocab = Vocab.build(texts)
    steps = record_steps(by_id, episodes, table)
    n_tokens = np.array([len(vocab.encode(t, config.max_instruction_tokens)) for t in texts])
    mcfg = Seq2SeqConfig(
        vocab_size=len(vocab), direction_dim=table.dim + 4, word_dim=config.word_dim, hidden=config.hidden, dropout=config.dropout
    )
    model = Seq2SeqStreetAgent(mcfg)
    if config.optimizer == "adam":
        optimizer: torch.optim.Optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    elif config.optimizer == "sgd":
        optimizer = torch.optim.SGD(model.parameters(), lr=config.learning_rate, momentum=config.momentum)
    else:
        raise ValueError(f"StreetTrainConfig.optimizer: 'sgd' or 'adam', not {config.optimizer!r}")
    loss_fn = nn.CrossEntropyLoss(ignore_index=-100, reduction="sum")
    log: list[dict[str, float]] = []
    use_dev = len(dev_episodes) > 0 and (config.select_on_dev or config.patience > 0)
    select = config.select_on_dev and len(dev_episodes) > 0
    best: tuple[float, float] = (-1.0, -1.0)
    best_loss = math.inf
    best_state: dict[str, Any] | None = None
    best_epoch = 0
    stale = 0
    dev_regions = {e.scene_id: by_id[e.scene_id] for e in dev_episodes}
    dev_texts = [e.text(config.parts) for e in dev_episodes]
    dev_steps = record_steps(by_id, dev_episodes, table) if use_dev else []
    street_cfg = StreetConfig(parts=config.parts, max_steps=config.max_steps, views=table.config)
    for epoch in range(config.epochs):
        t0, c0 = time.perf_counter(), time.process_time()
        model.train()
        total_loss, hits, counted = 0.0, 0, 0
        for idx in _bucketed_batches(n_tokens, config.batch_size, rng):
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
        row["train_seconds"] = time.perf_counter() - t0
        row["train_cpu_seconds"] = time.process_time() - c0
        improved = False
        if use_dev:
            t1, c1 = time.perf_counter(), time.process_time()
            model.eval()
            agent = TrainedStreetAgent(model, vocab, config, log, views=table.config)
            per = evaluate_street_agent(agent.policy(), dev_regions, dev_episodes, street_cfg, batch_size=128, metrics="success")
            acc, dev_loss = _teacher_forced_scores(model, vocab, dev_texts, dev_steps, table.vectors, config.max_instruction_tokens, config.blind)
            row["dev_success"] = float(np.mean([m["success"] for m in per]))
            row["dev_action_accuracy"] = float(np.mean(acc))
            row["dev_loss"] = float(np.mean(dev_loss))
            row["dev_seconds"] = time.perf_counter() - t1
            row["dev_cpu_seconds"] = time.process_time() - c1
            score = (row["dev_success"], row["dev_action_accuracy"])
            if score > best:
                improved = row["dev_success"] > best[0]  # a better dev success; accuracy only breaks ties
                best = score
                if select:
                    best_state, best_epoch = copy.deepcopy(model.state_dict()), epoch + 1
            if math.isinf(best_loss) or row["dev_loss"] < best_loss * (1.0 - config.min_delta):
                best_loss, improved = row["dev_loss"], True
        row["seconds"] = time.perf_counter() - t0
        log.append(row)
        if log_fn is not None:
            log_fn(row)
        stale = 0 if improved else stale + 1
        if config.patience > 0 and use_dev and stale >= config.patience:
            break
    if best_state is not None:
        model.load_state_dict(best_state)
    else:
        best_epoch = len(log)
    model.eval()
    return TrainedStreetAgent(model, vocab, config, log, best_epoch, table.config)


def _street_batch(regions: Mapping[str, Any], config: StreetConfig | None, width: int, metrics: str = "all") -> StreetTaskBatch:
    return StreetTaskBatch(dict(regions), width, config=config or StreetConfig(), metrics=metrics)


def evaluate_street_agent(
    agent: Any,
    regions: Mapping[str, CityRegion | StreetScene] | Sequence[CityRegion | StreetScene],
    episodes: Sequence[StreetEpisode],
    config: StreetConfig | None = None,
    *,
    batch_size: int = 64,
    metrics: str = "all",
) -> list[dict[str, float]]:
    """Per-episode street metrics of ``agent`` (student forcing: it goes where it decides),
    in the order of ``episodes``, run through :func:`~lingonav.tasks.loop.run_episodes`.
    ``metrics="success"``: success, oracle success and distances only (see
    :class:`~lingonav.tasks.street.StreetTaskBatch`)."""
    regs = _region_map(regions)
    batch = _street_batch(regs, config, max(1, min(batch_size, len(episodes))), metrics)
    order = {e.episode_id: i for i, e in enumerate(episodes)}
    out: list[dict[str, float]] = [{} for _ in episodes]
    for _, ep, res in run_episodes(batch, agent, episodes):
        assert res is not None
        out[order[ep.episode_id]] = res["metrics"]
    return out


def teacher_forced_accuracy(
    agent: Any,
    regions: Mapping[str, CityRegion | StreetScene] | Sequence[CityRegion | StreetScene],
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
    batch = _street_batch(regs, cfg, max(1, min(batch_size, len(episodes))), "success")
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


def _region_map(regions: Mapping[str, Any] | Sequence[Any]) -> dict[str, Any]:
    return dict(regions) if isinstance(regions, Mapping) else {r.id: r for r in regions}


def mean_route_steps(episodes: Sequence[StreetEpisode]) -> float:
    """Mean number of moves of the reference routes (the go-straight length, the random walk's stop rate)."""
    return float(np.mean([len(e.path) - 1 for e in episodes])) if episodes else math.nan


