"""Speed of the street seq2seq's training and evaluation paths: the current code against the
paths it replaced (issue 18: make the default ``lingonav bench street`` affordable).

Stages, each timed old then new, alternating within every trial (``--trials``; CPU seconds of
this process, ``time.process_time``, and wall seconds), with the best and the median of the
trials and the per-trial ratios:

- ``train_epoch``: one teacher-forced epoch over the routes (collate, forward, backward, SGD
  step; batch 32; the same initial weights). Old: the instruction encoder on a packed
  sequence (``nn.LSTM``), every decoder step through the full ``step`` (instruction
  attention and scores inside the loop, per-step slices of the projected views), batches in
  random order. New: :meth:`Seq2SeqStreetAgent.encode` (unpacked, linear backward),
  :meth:`Seq2SeqStreetAgent.teacher_forced` (only the recurrence in the loop), batches
  bucketed by instruction length.
- ``teacher_forced_accuracy``: per-route teacher-forced accuracy of a trained model on the
  routes. Old: the episode loop (``teacher_forced_accuracy`` over ``StreetTaskBatch``, 64
  slots) with the old policy. New: one batched pass
  (:func:`~lingonav.training.street_trainer.seq2seq_teacher_forced_accuracy`). Checked equal.
- ``greedy_evaluation``: student-forced episodes of the same model. Old: the old policy
  (every instruction padded to 160 tokens and encoded packed, attention over all 160), 64
  slots. New: the current policy (instructions encoded in length-sorted chunks at their own
  length, attention over the used columns), 128 slots. Checked: the same success per route.
- ``teacher_steps``: recording the expert's steps. Old: one GraphSim per route. New:
  :func:`~lingonav.tasks.street.teacher_steps_many` (all routes of a region at once). Checked equal.
- ``place_search``: the directions generator's nearest-place searches (``_after_place`` at
  every node of every route, ``_goal_place`` per route). Old: a Python loop over the named
  places. New: array operations over cached footprints. Checked equal.

The old paths are reproduced here (module-level ``legacy_*`` functions; the model's weights are
shared, so both paths compute the same function). Run:
``.venv/bin/python benchmarks/street_train_bench.py [--quick] [--trials N]``; writes
``benchmarks/results/street_train_bench.json`` (``--out`` elsewhere) with the settings, the
machine load before and after, and every trial.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from lingonav.agents.seq2seq_street import DecoderState, Seq2SeqStreetAgent, Seq2SeqStreetPolicy
from lingonav.language import route_instructions as RI
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.street import (
    MAX_CANDIDATES,
    FeatureTable,
    StepRecords,
    StreetConfig,
    _records_from_sim,
    encode_directions,
    sample_routes,
    teacher_steps_many,
)
from lingonav.training import street_trainer as T
from lingonav.world.city import CITY_STYLES, generate_region


# --- the old paths ------------------------------------------------------------------------------
def legacy_start(model: Seq2SeqStreetAgent, tokens: torch.Tensor, mask: torch.Tensor) -> DecoderState:
    """The encoder as first written: ``nn.LSTM`` on a packed sequence."""
    lengths = mask.sum(dim=1).clamp(min=1).cpu()
    emb = model.drop(model.embed(tokens))
    packed = nn.utils.rnn.pack_padded_sequence(emb, lengths, batch_first=True, enforce_sorted=False)
    out, (h_n, _c_n) = model.encoder(packed)
    out, _ = nn.utils.rnn.pad_packed_sequence(out, batch_first=True, total_length=tokens.shape[1])
    last = torch.cat([h_n[-2], h_n[-1]], dim=1)
    b = tokens.shape[0]
    return DecoderState(
        h=torch.tanh(model.init_h(last)), c=torch.tanh(model.init_c(last)),
        prev_action=model.start_action.expand(b, -1), context=model.context_proj(model.drop(out)), context_mask=mask,
    )  # fmt: skip


def legacy_step(
    model: Seq2SeqStreetAgent, state: DecoderState, candidates: torch.Tensor, cand_mask: torch.Tensor, views: torch.Tensor
) -> tuple[torch.Tensor, DecoderState]:
    """One decoder step as first written (einsum attention, instruction attention in the step)."""
    w = torch.softmax(torch.einsum("bv,bnv->bn", model.view_query(state.h), views), dim=1)
    visual = torch.einsum("bn,bnv->bv", w, views)
    h, c = model.decoder(torch.cat([state.prev_action, model.drop(visual)], dim=1), (state.h, state.c))
    scores = torch.einsum("bh,blh->bl", model.text_query(h), state.context)
    scores = scores.masked_fill(~state.context_mask, float("-inf"))
    alpha = torch.softmax(scores, dim=1)
    ctx = torch.einsum("bl,blh->bh", alpha, state.context)
    att = torch.tanh(model.attended(model.drop(torch.cat([h, ctx], dim=1))))
    q = model.bilinear(att)
    b = candidates.shape[0]
    logits = torch.einsum("bd,bkd->bk", q, model.directions(candidates))
    full_mask = torch.cat([cand_mask, torch.ones((b, 1), dtype=torch.bool)], dim=1)
    return logits.masked_fill(~full_mask, float("-inf")), DecoderState(h, c, state.prev_action, state.context, state.context_mask)


def legacy_teacher_forced(model: Seq2SeqStreetAgent, vocab: Any, texts: list[str], batch: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """Teacher forcing as first written: every step through the full step, slicing per step."""
    cands, masks, panos, acts, _valid = batch
    tokens, tmask = vocab.batch(texts, 160)
    state = legacy_start(model, tokens, tmask)
    views = model.project_views(panos)
    prev = model.embed_actions(cands, acts.clamp(min=0))
    out = []
    for t in range(cands.shape[1]):
        if t > 0:
            state.prev_action = prev[:, t - 1]
        logits, state = legacy_step(model, state, cands[:, t], masks[:, t], views[:, t])
        out.append(logits)
    return torch.stack(out, dim=1), acts


class LegacyPolicy(Seq2SeqStreetPolicy):
    """The policy as first written: every instruction padded to ``max_tokens`` and encoded
    packed, attention over the whole padded context."""

    @torch.no_grad()
    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        mask = np.asarray(observations["candidate_mask"], dtype=bool)
        b, k = mask.shape
        if self.state is None or self.state.h.shape[0] != b:
            self.state = self._allocate(b)
        if len(self._new) != b:
            self._new = np.resize(self._new, b)
        new = np.flatnonzero(self._new)
        if len(new):
            texts = [str(t) for t in np.asarray(observations["instruction_text"])[new]]
            tokens, tmask = self.vocab.batch(texts, self.max_tokens, length=self.state.context.shape[1], blind=self.blind)
            init = legacy_start(self.model, tokens, tmask)
            rows = torch.from_numpy(new)
            self.state.h[rows], self.state.c[rows] = init.h, init.c
            self.state.prev_action[rows] = init.prev_action
            self.state.context[rows], self.state.context_mask[rows] = init.context, init.context_mask
            self._new[new] = False
        compass = np.asarray(observations["compass"], dtype=np.float64).reshape(b)
        rel = np.asarray(observations["candidate_heading"], dtype=np.float64)
        cand, pano = encode_directions(
            np.asarray(observations["candidate_features"]), rel, np.mod(compass[:, None] + rel, 2 * np.pi), mask,
            np.asarray(observations["panorama"]), compass,
        )  # fmt: skip
        c = torch.from_numpy(cand)
        views = self.model.project_views(torch.from_numpy(pano))
        logits, self.state = legacy_step(self.model, self.state, c, torch.from_numpy(mask), views)
        self._cands = c
        best = logits.argmax(dim=1).numpy().astype(np.int64)
        return np.where(best >= k, GraphSim.STOP, best)


def legacy_teacher_steps(region: Any, episode: Any, offset: int = 0) -> StepRecords:
    """The expert's steps as first recorded: one single-agent GraphSim per route."""
    g = region.graph
    sim = GraphSim(g, 1)
    sim.reset([episode.start_node], np.array([episode.start_heading]))
    path = [g.index(n) for n in episode.path]
    recs = []
    for t in range(len(path)):
        rec = _records_from_sim(sim, offset)
        if t == len(path) - 1:
            rec.action[0] = MAX_CANDIDATES
        else:
            idx, _, _, mask = sim.candidate_arrays()
            hit = int(np.flatnonzero(mask[0] & (idx[0] == path[t + 1]))[0])
            rec.action[0] = hit
            sim.step(np.array([hit]))
        recs.append(rec)
    return StepRecords(*(np.concatenate([getattr(r, f) for r in recs]) for f in StepRecords.__dataclass_fields__))


def legacy_after_place(region: Any, node: int, h_in: float) -> tuple[str, str] | None:
    pos = region.graph.positions[node, :2]
    fwd = np.array([math.sin(h_in), math.cos(h_in)])
    right = np.array([math.cos(h_in), -math.sin(h_in)])
    best, best_d = None, math.inf
    for b in region.named_places():
        c = np.asarray(b.center) - pos
        along, lateral = float(np.dot(c, fwd)), float(np.dot(c, right))
        if -45.0 <= along <= -5.0 and abs(lateral) <= 35.0 and abs(along) < best_d:
            best, best_d = (b, lateral), abs(along)
    if best is None:
        return None
    b, lateral = best
    return ("the park" if b.kind == "park" else f"the {b.category}"), ("right" if lateral > 0 else "left")


def legacy_goal_place(region: Any, path: list[int]) -> tuple[str, str, str] | None:
    pos = region.graph.positions
    g = pos[path[-1], :2]
    h = RI._heading(pos[path[-2]], pos[path[-1]]) if len(path) >= 2 else 0.0
    fwd = np.array([math.sin(h), math.cos(h)])
    right = np.array([math.cos(h), -math.sin(h)])
    best, best_d = None, RI.GOAL_RADIUS
    for b in region.named_places():
        x0, y0, x1, y1 = b.footprint
        d = float(np.linalg.norm(np.array([min(max(g[0], x0), x1), min(max(g[1], y0), y1)]) - g))
        if d < best_d:
            best, best_d = b, d
    if best is None:
        return None
    c = np.asarray(best.center) - g
    side = "right" if float(np.dot(c, right)) > 0 else "left"
    along = float(np.dot(c, fwd))
    what = "the park" if best.kind == "park" else f"the {best.category}"
    return side, ("past" if along < -8.0 else "just before" if along > 8.0 else "at"), what


# --- timing -------------------------------------------------------------------------------------
def _timed(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return time.process_time() - c0, time.perf_counter() - w0, out


def _summary(trials: list[dict[str, float]]) -> dict[str, Any]:
    out: dict[str, Any] = {"trials": trials}
    for k in ("old_cpu_s", "new_cpu_s", "old_wall_s", "new_wall_s"):
        v = [t[k] for t in trials]
        out[k] = {"best": min(v), "median": statistics.median(v)}
    ratios = [t["old_cpu_s"] / max(t["new_cpu_s"], 1e-9) for t in trials]
    out["speedup_cpu"] = {"median_of_ratios": statistics.median(ratios), "of_best": out["old_cpu_s"]["best"] / max(out["new_cpu_s"]["best"], 1e-9)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a 500 m region, 24 routes, one trial (a few seconds)")
    ap.add_argument("--trials", type=int, default=None, help="interleaved old/new trials (default 3; 1 with --quick)")
    ap.add_argument("--routes", type=int, default=None, help="routes (default 128; 24 with --quick)")
    ap.add_argument("--out", default="benchmarks/results", help="output folder")
    args = ap.parse_args(argv)
    trials = args.trials or (1 if args.quick else 3)
    n_routes = args.routes or (24 if args.quick else 128)
    size = 500.0 if args.quick else 1000.0
    torch.set_num_threads(1)
    load_before = list(os.getloadavg())
    region = generate_region(replace(CITY_STYLES["gridport"], size=size), 0, 0)
    table = FeatureTable([region])
    eps = sample_routes(region, n_routes, 0, style="google", **({"min_length": 150.0, "max_length": 450.0} if args.quick else {}))
    texts = [e.text() for e in eps]
    steps = teacher_steps_many(region, eps, 0)
    vocab = T.Vocab.build(texts)
    torch.manual_seed(0)
    cfg = T.StreetTrainConfig(epochs=1)
    model = Seq2SeqStreetAgent(T.Seq2SeqConfig(vocab_size=len(vocab), direction_dim=table.dim + 4))
    init_state = {k: v.clone() for k, v in model.state_dict().items()}
    n_tokens = np.array([len(vocab.encode(t)) for t in texts])
    loss_fn = nn.CrossEntropyLoss(ignore_index=-100, reduction="sum")
    results: dict[str, Any] = {}

    def epoch(new: bool) -> float:
        model.load_state_dict(init_state)
        model.train()
        opt = torch.optim.SGD(model.parameters(), lr=cfg.learning_rate, momentum=cfg.momentum)
        rng = np.random.default_rng(0)
        batches = T._bucketed_batches(n_tokens, 32, rng) if new else [rng.permutation(len(eps))[s : s + 32] for s in range(0, len(eps), 32)]
        total = 0.0
        for idx in batches:
            batch = T._batch_tensors(table.vectors, [steps[i] for i in idx])
            tx = [texts[i] for i in idx]
            logits, acts = T._teacher_forced(model, vocab, tx, batch, 160) if new else legacy_teacher_forced(model, vocab, tx, batch)
            loss = loss_fn(logits.reshape(-1, logits.shape[-1]), acts.reshape(-1)) / len(idx)
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            total += float(loss.detach()) * len(idx)
        return total / len(eps)

    rows = []
    for _ in range(trials):
        co, wo, lo = _timed(lambda: epoch(False))
        cn, wn, ln = _timed(lambda: epoch(True))
        rows.append({"old_cpu_s": co, "new_cpu_s": cn, "old_wall_s": wo, "new_wall_s": wn, "old_loss": lo, "new_loss": ln})
    results["train_epoch"] = _summary(rows) | {"routes": len(eps), "batch_size": 32,
                                               "steps_mean": float(np.mean([len(s) for s in steps])),
                                               "tokens_mean": float(n_tokens.mean()), "tokens_max": int(n_tokens.max())}  # fmt: skip

    # A trained-once model for the evaluation stages (the same weights for both paths).
    model.load_state_dict(init_state)
    model.eval()
    trained = T.TrainedStreetAgent(model, vocab, cfg, [], 1, table.config)
    regions = {region.id: region}
    rows, same = [], True
    for _ in range(trials):
        co, wo, a = _timed(lambda: T.teacher_forced_accuracy(LegacyPolicy(model, vocab), regions, eps, StreetConfig(), batch_size=64))
        cn, wn, b = _timed(lambda: T.seq2seq_teacher_forced_accuracy(trained, regions, eps, table))
        same &= bool(np.allclose(a, b))
        rows.append({"old_cpu_s": co, "new_cpu_s": cn, "old_wall_s": wo, "new_wall_s": wn})
    results["teacher_forced_accuracy"] = _summary(rows) | {"routes": len(eps), "equal": same}
    rows, agree = [], []
    for _ in range(trials):
        co, wo, a = _timed(lambda: T.evaluate_street_agent(LegacyPolicy(model, vocab), regions, eps, StreetConfig(), batch_size=64))
        cn, wn, b = _timed(lambda: T.evaluate_street_agent(trained.policy(), regions, eps, StreetConfig(), batch_size=128))
        agree.append(float(np.mean([x["success"] == y["success"] and x["steps"] == y["steps"] for x, y in zip(a, b)])))
        rows.append({"old_cpu_s": co, "new_cpu_s": cn, "old_wall_s": wo, "new_wall_s": wn})
    results["greedy_evaluation"] = _summary(rows) | {"routes": len(eps), "same_success_and_steps_fraction": min(agree)}
    rows, same = [], True
    for _ in range(trials):
        co, wo, a = _timed(lambda: [legacy_teacher_steps(region, e) for e in eps])
        cn, wn, b = _timed(lambda: teacher_steps_many(region, eps))
        same &= all(np.array_equal(getattr(x, f), getattr(y, f)) for x, y in zip(a, b) for f in StepRecords.__dataclass_fields__)
        rows.append({"old_cpu_s": co, "new_cpu_s": cn, "old_wall_s": wo, "new_wall_s": wn})
    results["teacher_steps"] = _summary(rows) | {"routes": len(eps), "equal": same}
    g = region.graph
    paths = [[g.index(n) for n in e.path] for e in eps]
    calls = [(p[t], RI._heading(g.positions[p[t - 1]], g.positions[p[t]])) for p in paths for t in range(1, len(p))]
    rows, same = [], True
    for _ in range(trials):
        co, wo, a = _timed(lambda: ([legacy_after_place(region, n, h) for n, h in calls], [legacy_goal_place(region, p) for p in paths]))
        cn, wn, b = _timed(lambda: ([RI._after_place(region, n, h) for n, h in calls], [RI._goal_place(region, p) for p in paths]))
        same &= a == b
        rows.append({"old_cpu_s": co, "new_cpu_s": cn, "old_wall_s": wo, "new_wall_s": wn})
    results["place_search"] = _summary(rows) | {"after_place_calls": len(calls), "goal_place_calls": len(paths), "equal": same}
    load_after = list(os.getloadavg())
    cores = os.cpu_count() or 1
    out = {
        "benchmark": "street_train_bench",
        "size": "quick" if args.quick else "default",
        "settings": {"region": f"gridport, {size:.0f} m", "routes": len(eps), "trials": trials, "torch_threads": 1,
                     "timer": "process_time (CPU seconds of this process) and perf_counter (wall)"},
        "machine": {"python": platform.python_version(), "torch": torch.__version__, "processor": platform.processor() or platform.machine(),
                    "cpu_count": cores, "load_avg_before": load_before, "load_avg_after": load_after},
        "stages": results,
    }  # fmt: skip
    Path(args.out).mkdir(parents=True, exist_ok=True)
    path = Path(args.out) / "street_train_bench.json"
    path.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    if max(load_before[0], load_after[0]) > 1.5 * cores:
        print(f"machine was loaded (load avg {max(load_before[0], load_after[0]):.1f} on {cores} cores)")
    for name, r in results.items():
        print(f"{name:>24}: old {r['old_cpu_s']['median']:.2f} s, new {r['new_cpu_s']['median']:.2f} s CPU (median); "
              f"speed-up {r['speedup_cpu']['median_of_ratios']:.1f}x")  # fmt: skip
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
