"""The sequence-to-sequence street agent (PyTorch).

Architecture (issue 8, item 5; after the Touchdown / StreetLearn seq2seq baselines):

* **Instruction encoder**: word embeddings into a bidirectional 2-layer LSTM with 128 units
  per direction; the decoder's initial state is a projection of the last states of both
  directions.
* **Decoder**: an ``LSTMCell`` (128 units) fed, at step ``t``, the embedding of the previous
  action (a projection of the chosen direction's vector; a learned start vector at ``t = 0``)
  and an attention-pooled visual input over the 8 panorama views whose weights come from the
  *previous* decoder state ``h_{t-1}``.
* **Instruction attention**: dot-product attention of ``h_t`` over the encoded instruction,
  ``h~_t = tanh(W_c [h_t; ctx_t])``.
* **Action scores**: a bilinear product ``s_k = h~_t^T W_b d_k`` between the attended state
  and each navigable direction's vector ``d_k`` (CNN feature ++ OCR features ++ heading
  encoding, :func:`lingonav.tasks.street.direction_vectors`); STOP has its own learned
  vector ``d_stop``. Padding candidates are masked out.

The vocabulary (:class:`Vocab`) is built from the training instructions; unseen words map to
``<unk>``, which is what happens to another city's street names.

:class:`Seq2SeqStreetPolicy` is the model as an agent of :mod:`lingonav.tasks.loop`'s
protocol: it reads only the street task's observations (``instruction_text``,
``panorama``, ``compass``, ``candidate_*``), keeps one decoder state per slot, and feeds back
the action that was executed (``record_taken``: its own under student forcing, the expert's
under teacher forcing). With ``blind=True`` it is the instruction-blind baseline: the same
model reading a single padding token instead of the instruction (trained the same way).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from lingonav.language.speaker import tokenize
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.street import encode_directions

__all__ = ["DecoderState", "Seq2SeqConfig", "Seq2SeqStreetAgent", "Seq2SeqStreetPolicy", "Vocab"]

PAD, UNK = 0, 1


class Vocab:
    """Word-to-index map built from training instructions (``<pad>`` = 0, ``<unk>`` = 1)."""

    def __init__(self, words: Sequence[str]) -> None:
        self.words = ["<pad>", "<unk>", *[w for w in words if w not in ("<pad>", "<unk>")]]
        self.index = {w: i for i, w in enumerate(self.words)}

    @classmethod
    def build(cls, texts: Iterable[str], min_count: int = 1) -> Vocab:
        counts = Counter(t for text in texts for t in tokenize(text))
        return cls(sorted(w for w, c in counts.items() if c >= min_count))

    def __len__(self) -> int:
        return len(self.words)

    def encode(self, text: str, max_len: int = 160) -> list[int]:
        ids = [self.index.get(t, UNK) for t in tokenize(text)][:max_len]
        return ids or [UNK]

    def batch(
        self, texts: Sequence[str], max_len: int = 160, *, length: int | None = None, blind: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(tokens (B, L) long, mask (B, L) bool)`` padded to the longest text (or to
        ``length``). ``blind``: every instruction is one padding token (mask True there), the
        instruction-blind baseline's input."""
        enc = [[PAD] if blind else self.encode(t, max_len) for t in texts]
        n = max(len(e) for e in enc) if length is None else int(length)
        tokens = torch.zeros((len(enc), n), dtype=torch.long)
        mask = torch.zeros((len(enc), n), dtype=torch.bool)
        for i, e in enumerate(enc):
            tokens[i, : len(e)] = torch.tensor(e)
            mask[i, : len(e)] = True
        return tokens, mask


@dataclass(frozen=True)
class Seq2SeqConfig:
    """Model sizes. ``direction_dim`` is the length of a direction vector (view features + 4)."""

    vocab_size: int
    direction_dim: int
    word_dim: int = 128
    hidden: int = 128
    encoder_layers: int = 2
    action_dim: int = 64
    visual_dim: int = 128
    dropout: float = 0.1

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class DecoderState:
    """Decoder state between steps: LSTM ``(h, c)``, the previous action's embedding, and the
    encoded instruction (keys, values, mask)."""

    h: torch.Tensor
    c: torch.Tensor
    prev_action: torch.Tensor
    context: torch.Tensor
    context_mask: torch.Tensor


class Seq2SeqStreetAgent(nn.Module):
    """See the module docstring. ``forward`` is not used; call :meth:`start` then :meth:`step`."""

    def __init__(self, config: Seq2SeqConfig) -> None:
        super().__init__()
        self.config = config
        h = config.hidden
        self.embed = nn.Embedding(config.vocab_size, config.word_dim, padding_idx=PAD)
        self.encoder = nn.LSTM(
            config.word_dim, h, num_layers=config.encoder_layers, bidirectional=True, batch_first=True,
            dropout=config.dropout if config.encoder_layers > 1 else 0.0,
        )  # fmt: skip
        self.context_proj = nn.Linear(2 * h, h)
        self.init_h = nn.Linear(2 * h, h)
        self.init_c = nn.Linear(2 * h, h)
        self.start_action = nn.Parameter(torch.zeros(config.action_dim))
        self.action_proj = nn.Linear(config.direction_dim, config.action_dim)
        self.view_proj = nn.Linear(config.direction_dim, config.visual_dim)
        self.view_query = nn.Linear(h, config.visual_dim, bias=False)
        self.decoder = nn.LSTMCell(config.action_dim + config.visual_dim, h)
        self.text_query = nn.Linear(h, h, bias=False)
        self.attended = nn.Linear(2 * h, h)
        self.bilinear = nn.Linear(h, config.direction_dim, bias=False)
        self.stop_vector = nn.Parameter(torch.randn(config.direction_dim) * 0.1)
        self.drop = nn.Dropout(config.dropout)

    def start(self, tokens: torch.Tensor, mask: torch.Tensor) -> DecoderState:
        """Encode instructions ``(B, L)`` and return the initial decoder state."""
        out, last = self.encode(tokens, mask)
        b = tokens.shape[0]
        return DecoderState(
            h=torch.tanh(self.init_h(last)), c=torch.tanh(self.init_c(last)),
            prev_action=self.start_action.expand(b, -1), context=self.context_proj(self.drop(out)), context_mask=mask,
        )  # fmt: skip

    def encode(self, tokens: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The bidirectional encoder over right-padded ``tokens`` ``(B, L)``: ``(outputs (B, L,
        2H), last (B, 2H))``, ``last`` the top layer's final forward and backward states.

        The numbers of ``nn.LSTM`` on a packed sequence (``self.encoder``'s weights), computed
        without packing: each layer runs forward over the padded batch, and backward over each
        sequence reversed within its length (so its padding comes last), then un-reversed.
        A packed LSTM's backward pass on CPU costs O(L) full-size gradients per layer and
        direction (quadratic in the instruction length); this one is linear.
        """
        lstm = self.encoder
        b, n = tokens.shape
        lengths = mask.sum(dim=1).clamp(min=1)
        pos = torch.arange(n)[None, :].expand(b, n)
        rev = torch.where(pos < lengths[:, None], lengths[:, None] - 1 - pos, pos)  # an involution
        rows = torch.arange(b)[:, None]
        last_t = (lengths - 1)[:, None, None]
        x = self.drop(self.embed(tokens))
        for layer in range(lstm.num_layers):
            outs, finals = [], []
            for suffix in ("", "_reverse"):
                w = [getattr(lstm, f"{k}_l{layer}{suffix}") for k in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]
                inp = x if not suffix else x[rows, rev]
                h0 = inp.new_zeros(1, b, lstm.hidden_size)
                y = torch.lstm(inp, (h0, h0), w, True, 1, 0.0, self.training, False, True)[0]
                finals.append(torch.gather(y, 1, last_t.expand(b, 1, y.shape[2]))[:, 0])
                outs.append(y if not suffix else y[rows, rev])
            x = torch.cat(outs, dim=2)
            if layer + 1 < lstm.num_layers and lstm.dropout > 0:
                x = nn.functional.dropout(x, lstm.dropout, self.training)
        # Positions past a sequence's end hold what nn.LSTM's padded output holds there: zeros.
        return x * mask[:, :, None], torch.cat(finals, dim=1)

    def project_views(self, panorama: torch.Tensor) -> torch.Tensor:
        """Projected view vectors ``tanh(W_v v)`` of ``(..., 8, D)`` panoramas (no recurrence,
        so teacher forcing projects every step at once)."""
        return torch.tanh(self.view_proj(panorama))

    def directions(self, candidates: torch.Tensor) -> torch.Tensor:
        """``(..., K + 1, D)``: the candidates' direction vectors followed by STOP's."""
        stop = self.stop_vector.expand(*candidates.shape[:-2], 1, -1)
        return torch.cat([candidates, stop], dim=-2)

    def embed_actions(self, candidates: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Previous-action embeddings ``tanh(W_a d_a)`` of the chosen actions (index ``K`` =
        STOP) for candidates ``(..., K, D)`` and actions ``(...)``."""
        dirs = self.directions(candidates)
        k = candidates.shape[-2]
        idx = actions.clamp(0, k)[..., None, None].expand(*actions.shape, 1, dirs.shape[-1])
        return torch.tanh(self.action_proj(torch.gather(dirs, -2, idx).squeeze(-2)))

    def step(
        self,
        state: DecoderState,
        candidates: torch.Tensor,
        cand_mask: torch.Tensor,
        panorama: torch.Tensor | None = None,
        *,
        views: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, DecoderState]:
        """One decoder step.

        Args:
            state: from :meth:`start` or the previous step (with ``prev_action`` set by
                :meth:`advance`).
            candidates: ``(B, K, D)`` direction vectors; ``cand_mask`` ``(B, K)`` real ones.
            panorama: ``(B, 8, D)`` view vectors in agent-relative order, or ``views`` =
                :meth:`project_views` of them.

        Returns:
            ``(logits (B, K + 1), state)``: scores of the K candidates then STOP (``-inf``
            where masked), and the state after the step.
        """
        if views is None:
            assert panorama is not None
            views = self.project_views(panorama)  # (B, 8, V)
        h, c = self._recur(state.h, state.c, state.prev_action, views)
        logits = self.scores(h[:, None], state.context, state.context_mask, candidates[:, None], cand_mask[:, None])[:, 0]
        return logits, DecoderState(h, c, state.prev_action, state.context, state.context_mask)

    def _recur(self, h: torch.Tensor, c: torch.Tensor, prev_action: torch.Tensor, views: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The recurrence: visual attention from ``h_{t-1}`` over ``views`` ``(B, 8, V)``, then the LSTM cell."""
        w = torch.softmax(torch.bmm(views, self.view_query(h)[:, :, None])[:, :, 0], dim=1)
        visual = torch.bmm(w[:, None], views)[:, 0]
        return self.decoder(torch.cat([prev_action, self.drop(visual)], dim=1), (h, c))

    def scores(
        self, h: torch.Tensor, context: torch.Tensor, context_mask: torch.Tensor, candidates: torch.Tensor, cand_mask: torch.Tensor
    ) -> torch.Tensor:
        """Action scores of decoder states ``h`` ``(B, T, H)`` (nothing recurrent: instruction
        attention, ``h~``, the bilinear product): ``(B, T, K + 1)`` logits over candidates
        ``(B, T, K, D)`` (``cand_mask`` ``(B, T, K)``) then STOP, ``-inf`` where masked."""
        s = torch.bmm(self.text_query(h), context.transpose(1, 2))  # (B, T, L)
        alpha = torch.softmax(s.masked_fill(~context_mask[:, None, :], float("-inf")), dim=2)
        ctx = torch.bmm(alpha, context)  # (B, T, H)
        att = torch.tanh(self.attended(self.drop(torch.cat([h, ctx], dim=2))))
        q = self.bilinear(att)  # (B, T, D)
        logits = torch.einsum("btd,btkd->btk", q, self.directions(candidates))
        stop = torch.ones((*cand_mask.shape[:-1], 1), dtype=torch.bool)
        return logits.masked_fill(~torch.cat([cand_mask, stop], dim=-1), float("-inf"))

    def teacher_forced(
        self, state: DecoderState, candidates: torch.Tensor, cand_mask: torch.Tensor, panorama: torch.Tensor, actions: torch.Tensor
    ) -> torch.Tensor:
        """Logits ``(B, T, K + 1)`` of a whole teacher-forced sequence: step ``t`` is fed the
        expert's action ``t - 1`` (``actions`` ``(B, T)``, index ``K`` = STOP, negative =
        padding), as :meth:`step` + :meth:`advance` would be, but only the recurrence (visual
        attention and the LSTM cell) runs step by step; the view projection, the action
        embeddings, the instruction attention and the scores run once over all steps.

        ``candidates`` ``(B, T, K, D)``, ``cand_mask`` ``(B, T, K)``, ``panorama`` ``(B, T, 8, D)``.
        """
        views = self.project_views(panorama).unbind(1)  # T x (B, 8, V)
        # Per-step tensors by unbind (one backward for all steps), not by slicing (one full-size
        # gradient per step).
        prev = self.embed_actions(candidates[:, :-1], actions[:, :-1].clamp(min=0)).unbind(1)  # embedding of a_{t-1}
        h, c, hs = state.h, state.c, []
        for t in range(candidates.shape[1]):
            h, c = self._recur(h, c, state.prev_action if t == 0 else prev[t - 1], views[t])
            hs.append(h)
        return self.scores(torch.stack(hs, dim=1), state.context, state.context_mask, candidates, cand_mask)

    def advance(self, state: DecoderState, candidates: torch.Tensor, actions: torch.Tensor) -> DecoderState:
        """Set the previous-action embedding from the chosen actions (index ``K`` = STOP)."""
        return DecoderState(state.h, state.c, self.embed_actions(candidates, actions), state.context, state.context_mask)


class Seq2SeqStreetPolicy:
    """A trained :class:`Seq2SeqStreetAgent` as an observation-only agent (module docstring).

    Args:
        model: the network (put in eval mode here).
        vocab: its vocabulary.
        blind: read one padding token instead of the instruction (the instruction-blind baseline).
        max_tokens: instruction tokens kept.
        name: what reports call it.
    """

    #: New instructions are encoded this many at a time, sorted by length.
    ENCODE_CHUNK = 32

    def __init__(self, model: Seq2SeqStreetAgent, vocab: Vocab, *, blind: bool = False, max_tokens: int = 160, name: str | None = None) -> None:
        self.model = model.eval()
        self.vocab = vocab
        self.blind = bool(blind)
        self.max_tokens = int(max_tokens)
        self.name = name or ("seq2seq_blind" if blind else "seq2seq")
        self.state: DecoderState | None = None
        self._new = np.zeros(0, dtype=bool)
        self._cands: torch.Tensor | None = None
        self._used = 1  # context columns some instruction in the state uses

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        m = np.asarray(mask, dtype=bool)
        if len(self._new) != len(m):
            self._new = np.zeros(len(m), dtype=bool)
        self._new |= m

    def _allocate(self, b: int) -> DecoderState:
        c = self.model.config
        length = 1 if self.blind else self.max_tokens
        return DecoderState(
            h=torch.zeros(b, c.hidden), c=torch.zeros(b, c.hidden), prev_action=torch.zeros(b, c.action_dim),
            context=torch.zeros(b, length, c.hidden), context_mask=torch.ones(b, length, dtype=torch.bool),
        )  # fmt: skip

    @torch.no_grad()
    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        mask = np.asarray(observations["candidate_mask"], dtype=bool)
        b, k = mask.shape
        got = int(np.asarray(observations["panorama"]).shape[-1]) + 4
        if got != self.model.config.direction_dim:
            raise ValueError(
                f"{self.name}: the panorama observation has {got - 4} features per view, the model was trained on "
                f"{self.model.config.direction_dim - 4}: run it with the view-feature settings it was trained with "
                "(its checkpoint's task_config.views)"
            )
        if self.state is None or self.state.h.shape[0] != b:
            self.state = self._allocate(b)
            self._used = 1
        if len(self._new) != b:
            self._new = np.resize(self._new, b)
        new = np.flatnonzero(self._new)
        if len(new):
            # Encode the new instructions in chunks of similar length, each at its own length
            # (the encoder's cost is linear in it), and place them in the state's
            # max_tokens-wide context, masked beyond.
            texts = np.asarray(observations["instruction_text"])[new]
            enc = [[0] if self.blind else self.vocab.encode(str(t), self.max_tokens) for t in texts]
            order = np.argsort([len(e) for e in enc], kind="stable")
            for s in range(0, len(order), self.ENCODE_CHUNK):
                part = order[s : s + self.ENCODE_CHUNK]
                tokens, tmask = self.vocab.batch([str(texts[i]) for i in part], self.max_tokens, blind=self.blind)
                init = self.model.start(tokens, tmask)
                rows = torch.from_numpy(new[part])
                n = tokens.shape[1]
                self.state.h[rows], self.state.c[rows] = init.h, init.c
                self.state.prev_action[rows] = init.prev_action
                self.state.context[rows] = 0.0
                self.state.context_mask[rows] = False
                self.state.context[rows, :n], self.state.context_mask[rows, :n] = init.context, init.context_mask
                self._used = max(self._used, n)
            self._new[new] = False
        compass = np.asarray(observations["compass"], dtype=np.float64).reshape(b)
        rel = np.asarray(observations["candidate_heading"], dtype=np.float64)
        cand, pano = encode_directions(
            np.asarray(observations["candidate_features"]), rel, np.mod(compass[:, None] + rel, 2 * np.pi), mask,
            np.asarray(observations["panorama"]), compass,
        )  # fmt: skip
        c = torch.from_numpy(cand)
        # Attend over the context columns some instruction uses (the rest are masked out everywhere).
        st = self.state
        used = DecoderState(st.h, st.c, st.prev_action, st.context[:, : self._used], st.context_mask[:, : self._used])
        logits, out = self.model.step(used, c, torch.from_numpy(mask), torch.from_numpy(pano))
        self.state = DecoderState(out.h, out.c, out.prev_action, st.context, st.context_mask)
        self._cands = c
        best = logits.argmax(dim=1).numpy().astype(np.int64)
        return np.where(best >= k, GraphSim.STOP, best)

    @torch.no_grad()
    def record_taken(self, actions: np.ndarray) -> None:
        """Feed back the executed actions (``STOP`` -> the STOP slot) as the previous action."""
        if self._cands is None or self.state is None:
            return
        k = self._cands.shape[1]
        a = np.asarray(actions, dtype=np.int64)
        idx = torch.from_numpy(np.where((a < 0) | (a >= k), k, a))
        self.state = self.model.advance(self.state, self._cands, idx)
