"""The RoomNav LSTM navigator and its common-sense (CS) and semantic-understanding (SU) modules.

The agent is told "go to the <room type>" and sees three views (left, front, right at 90
degrees) through the frozen shared encoder (:mod:`lingonav.agents.visual_encoder`). At every
step ``t`` the navigator reads

    x_t = [ReLU(W_v [f_left, f_front, f_right]),  E_room[target],  E_act[a_{t-1}]  (, g_t)]
    h_t = LSTM(x_t, h_{t-1})

and predicts one of STOP / FORWARD / TURN_LEFT / TURN_RIGHT from ``[h_t, c_t]``, where ``c_t``
is an attention context (present when CS_Nxt or CS_RS is on) and ``g_t`` the SU_RD hidden
state (when SU_RD is on). Modules, switched on by name in :attr:`RoomNavModelConfig.modules`:

* ``cs_nxt`` -- next-room prediction: the type of the next intermediate room on the way to
  the target (the target type once inside it) from ``[h_t, c_t]``. Without CS_RS, ``c_t`` is
  dot-product attention of ``h_t`` over the three projected view features.
* ``cs_rs`` -- room-sequence model (:class:`RoomSequenceModel`): a backward LSTM decoder that,
  from the target room type alone, generates the rooms that typically precede it on a route
  (nearest first, ending with END), learned from training trajectories across houses; the
  navigator's ``c_t`` is attention of ``h_t`` over the decoder's hidden states.
* ``su_rd`` -- room detection (:class:`RoomDetector`): an MLP over the panorama features
  predicting the room type to the left, front, current and right; its hidden state ``g_t``
  feeds the navigator.
* ``su_cr`` -- current room type from the navigator state ``h_t`` (linear).
* ``su_pn`` -- post-navigation grounding: a yes/no logit from the final state ``h_T`` and the
  room type ``q`` of a template question "did you see a <q> on your way?" (the template is
  fixed, so the room type is the question's only content; it is embedded with ``E_room``).

The room-type embedding ``E_room`` is shared by the target input, CS_RS and SU_PN; it is what
:mod:`lingonav.evaluation.embeddings` plots. A value head on ``[h_t, c_t]`` serves PPO.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from lingonav.errors import OptionError
from lingonav.world.vocab import ROOM_TYPES

NUM_ROOM_TYPES = len(ROOM_TYPES)
#: RoomNav actions, as ``GridAction``: STOP, FORWARD, TURN_LEFT, TURN_RIGHT.
NUM_ACTIONS = 4
#: Previous-action index at the first step of an episode.
START_ACTION = NUM_ACTIONS
#: CS_RS end-of-sequence token (room-type indices are 0 .. NUM_ROOM_TYPES - 1).
END_TOKEN = NUM_ROOM_TYPES
#: Label value ignored by every loss.
IGNORE = -100
#: SU_RD outputs, in order.
DETECTION_POSITIONS = ("left", "front", "current", "right")
CS_MODULES = ("cs_nxt", "cs_rs")
SU_MODULES = ("su_rd", "su_cr", "su_pn")
MODULES = CS_MODULES + SU_MODULES


def parse_modules(spec: str | Iterable[str]) -> tuple[str, ...]:
    """Module names from ``"baseline"``, ``"CS_Nxt+SU_PN"``, ``"cs_nxt,su_pn"`` or a list, in
    :data:`MODULES` order; :class:`OptionError` names an unknown one."""
    if isinstance(spec, str):
        parts = [p for p in spec.replace(",", "+").split("+") if p.strip()]
    else:
        parts = list(spec)
    out = set()
    for p in parts:
        name = p.strip().lower()
        if name in ("baseline", "none", ""):
            continue
        if name not in MODULES:
            raise OptionError("modules", f"unknown module {p!r}; choose from baseline, {', '.join(MODULES)}")
        out.add(name)
    return tuple(m for m in MODULES if m in out)


def modules_label(modules: Iterable[str]) -> str:
    """``("cs_nxt", "su_pn")`` -> ``"CS_Nxt+SU_PN"``; no modules -> ``"baseline"``."""
    names = {"cs_nxt": "CS_Nxt", "cs_rs": "CS_RS", "su_rd": "SU_RD", "su_cr": "SU_CR", "su_pn": "SU_PN"}
    mods = parse_modules(list(modules))
    return "+".join(names[m] for m in mods) if mods else "baseline"


@dataclass
class RoomNavModelConfig:
    """Sizes of the navigator and its modules."""

    modules: tuple[str, ...] = ()
    feature_dim: int = 64  # per-view encoder features
    views: int = 3
    visual_dim: int = 128
    room_embed: int = 32
    action_embed: int = 16
    hidden: int = 128
    detector_hidden: int = 64  # SU_RD
    sequence_hidden: int = 64  # CS_RS
    sequence_length: int = 4  # CS_RS tokens generated (rooms then END)
    attention_dim: int = 64

    def __post_init__(self) -> None:
        self.modules = parse_modules(self.modules)

    def has(self, module: str) -> bool:
        return module in self.modules


class RoomSequenceModel(nn.Module):
    """CS_RS: from a target room type, generate the preceding rooms of a typical route, backward.

    Step 0 reads the target token, later steps the previous token (teacher forcing in
    training, greedy at test); the initial state is ``tanh(W E_room[target])``. Output
    ``k`` is the room ``k + 1`` rooms before the target on the route, or :data:`END_TOKEN`.
    """

    def __init__(self, room_embedding: nn.Embedding, hidden: int, length: int) -> None:
        super().__init__()
        self.room_embedding = room_embedding
        e = room_embedding.embedding_dim
        self.tokens = nn.Embedding(NUM_ROOM_TYPES + 1, e)
        self.init = nn.Linear(e, 2 * hidden)
        self.cell = nn.LSTMCell(e, hidden)
        self.out = nn.Linear(hidden, NUM_ROOM_TYPES + 1)
        self.hidden = hidden
        self.length = length

    def forward(self, target: torch.Tensor, teacher: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits ``(B, L, NUM_ROOM_TYPES + 1)`` and hidden states ``(B, L, hidden)``.

        ``teacher`` ``(B, L)`` holds the true sequence (:data:`IGNORE` after END is read as END).
        """
        h, c = torch.tanh(self.init(self.room_embedding(target))).chunk(2, dim=-1)
        token = target
        logits, states = [], []
        for k in range(self.length):
            h, c = self.cell(self.tokens(token), (h, c))
            lg = self.out(h)
            logits.append(lg)
            states.append(h)
            if teacher is not None:
                token = torch.where(teacher[:, k] >= 0, teacher[:, k], torch.full_like(teacher[:, k], END_TOKEN))
            else:
                token = lg.argmax(-1)
        return torch.stack(logits, 1), torch.stack(states, 1)

    @torch.no_grad()
    def generate(self, target: torch.Tensor) -> torch.Tensor:
        """Greedy token sequences ``(B, L)``."""
        return self(target)[0].argmax(-1)


class RoomDetector(nn.Module):
    """SU_RD: MLP over the concatenated view features -> hidden ``g`` -> room-type logits for
    left, front, current and right (:data:`DETECTION_POSITIONS`)."""

    def __init__(self, in_dim: int, hidden: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.heads = nn.Linear(hidden, len(DETECTION_POSITIONS) * NUM_ROOM_TYPES)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(..., in_dim)`` -> hidden ``(..., hidden)``, logits ``(..., 4, NUM_ROOM_TYPES)``."""
        g = self.mlp(features)
        return g, self.heads(g).unflatten(-1, (len(DETECTION_POSITIONS), NUM_ROOM_TYPES))


def _attend(query: torch.Tensor, keys: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """Scaled dot-product attention of ``query (N, d)`` over ``keys (N, K, d)`` -> ``(N, dv)``."""
    scores = torch.einsum("nd,nkd->nk", query, keys) / keys.shape[-1] ** 0.5
    return torch.einsum("nk,nkv->nv", scores.softmax(-1), values)


@dataclass
class NavigatorOutput:
    """Per-step outputs of :class:`RoomNavNavigator` (leading shape ``S``: ``(B, T)`` or ``(B,)``)."""

    action_logits: torch.Tensor  # (*S, NUM_ACTIONS)
    value: torch.Tensor  # (*S,)
    hidden: torch.Tensor  # (*S, hidden): h_t, read by SU_CR and SU_PN
    next_room_logits: torch.Tensor | None = None  # CS_Nxt (*S, NUM_ROOM_TYPES)
    current_room_logits: torch.Tensor | None = None  # SU_CR (*S, NUM_ROOM_TYPES)
    detection_logits: torch.Tensor | None = None  # SU_RD (*S, 4, NUM_ROOM_TYPES)
    sequence_logits: torch.Tensor | None = None  # CS_RS (B, L, NUM_ROOM_TYPES + 1)
    extras: dict[str, torch.Tensor] = field(default_factory=dict)


State = tuple[torch.Tensor, torch.Tensor]


class RoomNavNavigator(nn.Module):
    """The LSTM navigator with optional CS_Nxt, CS_RS, SU_RD, SU_CR and SU_PN modules.

    :meth:`forward` runs padded sequences (imitation learning); :meth:`step` runs one step of
    ``B`` agents with an explicit LSTM state (rollouts, PPO).
    """

    def __init__(self, config: RoomNavModelConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or RoomNavModelConfig()
        view_in = cfg.views * cfg.feature_dim
        self.room_embedding = nn.Embedding(NUM_ROOM_TYPES, cfg.room_embed)
        self.prev_action = nn.Embedding(NUM_ACTIONS + 1, cfg.action_embed)
        self.visual = nn.Sequential(nn.Linear(view_in, cfg.visual_dim), nn.ReLU())
        in_dim = cfg.visual_dim + cfg.room_embed + cfg.action_embed
        if cfg.has("su_rd"):
            self.su_rd = RoomDetector(view_in, cfg.detector_hidden)
            in_dim += cfg.detector_hidden
        self.lstm = nn.LSTM(in_dim, cfg.hidden, batch_first=True)
        ctx_dim = 0
        if cfg.has("cs_rs"):
            self.cs_rs = RoomSequenceModel(self.room_embedding, cfg.sequence_hidden, cfg.sequence_length)
            self.rs_query = nn.Linear(cfg.hidden, cfg.sequence_hidden)
            ctx_dim = cfg.sequence_hidden
        elif cfg.has("cs_nxt"):
            self.view_keys = nn.Linear(cfg.feature_dim, cfg.attention_dim)
            self.view_query = nn.Linear(cfg.hidden, cfg.attention_dim)
            ctx_dim = cfg.attention_dim
        head_in = cfg.hidden + ctx_dim
        self.actor = nn.Linear(head_in, NUM_ACTIONS)
        self.critic = nn.Linear(head_in, 1)
        if cfg.has("cs_nxt"):
            self.cs_nxt = nn.Linear(head_in, NUM_ROOM_TYPES)
        if cfg.has("su_cr"):
            self.su_cr = nn.Linear(cfg.hidden, NUM_ROOM_TYPES)
        if cfg.has("su_pn"):
            self.su_pn = nn.Sequential(nn.Linear(cfg.hidden + cfg.room_embed, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, 1))

    # --- parameter groups ------------------------------------------------------------------
    def module_parameters(self, kinds: Iterable[str] = MODULES) -> list[nn.Parameter]:
        """Parameters that belong to the named modules (CS_RS includes its attention query;
        the shared room embedding is not included)."""
        names = {
            "cs_nxt": ("cs_nxt",), "cs_rs": ("cs_rs", "rs_query"), "su_rd": ("su_rd",),
            "su_cr": ("su_cr",), "su_pn": ("su_pn",),
        }  # fmt: skip
        shared = {id(self.room_embedding.weight)}
        out: list[nn.Parameter] = []
        for k in kinds:
            for attr in names[k]:
                if hasattr(self, attr):
                    out += [p for p in getattr(self, attr).parameters() if id(p) not in shared]
        return out

    def initial_state(self, batch: int) -> State:
        z = torch.zeros(1, batch, self.config.hidden)
        return z, z.clone()

    # --- pieces --------------------------------------------------------------------------
    def _inputs(self, features: torch.Tensor, targets: torch.Tensor, prev_actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``features (*S, V, D)``, ``targets (*S,)``, ``prev_actions (*S,)`` -> LSTM inputs and SU_RD logits."""
        flat = features.flatten(-2)
        parts = [self.visual(flat), self.room_embedding(targets), self.prev_action(prev_actions)]
        det = None
        if self.config.has("su_rd"):
            g, det = self.su_rd(flat)
            parts.append(g)
        return torch.cat(parts, -1), det

    def sequence_memory(self, targets: torch.Tensor, teacher: torch.Tensor | None = None) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """CS_RS logits (teacher-forced when ``teacher`` is given) and the greedy decoder
        states the navigator attends over (``(B, L, H)``); ``(None, None)`` without CS_RS."""
        if not self.config.has("cs_rs"):
            return None, None
        greedy_logits, memory = self.cs_rs(targets)
        logits = self.cs_rs(targets, teacher)[0] if teacher is not None else greedy_logits
        return logits, memory

    def _heads(self, h: torch.Tensor, features: torch.Tensor, memory: torch.Tensor | None) -> dict[str, torch.Tensor]:
        """Heads for flattened steps: ``h (N, H)``, ``features (N, V, D)``, ``memory (N, L, Hs)``."""
        cfg = self.config
        if memory is not None:
            ctx = _attend(self.rs_query(h), memory, memory)
            z = torch.cat([h, ctx], -1)
        elif cfg.has("cs_nxt"):
            keys = self.view_keys(features)
            ctx = _attend(self.view_query(h), keys, keys)
            z = torch.cat([h, ctx], -1)
        else:
            z = h
        out = {"action_logits": self.actor(z), "value": self.critic(z)[:, 0]}
        if cfg.has("cs_nxt"):
            out["next_room_logits"] = self.cs_nxt(z)
        if cfg.has("su_cr"):
            out["current_room_logits"] = self.su_cr(h)
        return out

    # --- sequences -------------------------------------------------------------------------
    def forward(
        self,
        features: torch.Tensor,
        prev_actions: torch.Tensor,
        targets: torch.Tensor,
        lengths: torch.Tensor,
        sequence_teacher: torch.Tensor | None = None,
    ) -> NavigatorOutput:
        """Padded episodes: ``features (B, T, V, D)``, ``prev_actions (B, T)``, ``targets (B,)``,
        ``lengths (B,)``; outputs ``(B, T, ...)`` (padded steps hold garbage: mask them)."""
        b, t = prev_actions.shape
        x, det = self._inputs(features, targets[:, None].expand(b, t), prev_actions)
        packed = pack_padded_sequence(x, lengths.cpu(), batch_first=True, enforce_sorted=False)
        h, _ = self.lstm(packed)
        h, _ = pad_packed_sequence(h, batch_first=True, total_length=t)
        seq_logits, memory = self.sequence_memory(targets, sequence_teacher)
        mem = None if memory is None else memory[:, None].expand(b, t, *memory.shape[1:]).flatten(0, 1)
        heads = self._heads(h.flatten(0, 1), features.flatten(0, 1), mem)
        shaped = {k: v.unflatten(0, (b, t)) for k, v in heads.items()}
        return NavigatorOutput(
            hidden=h, detection_logits=det, sequence_logits=seq_logits, **shaped  # type: ignore[arg-type]
        )

    def step(
        self,
        features: torch.Tensor,
        prev_actions: torch.Tensor,
        targets: torch.Tensor,
        state: State,
        starts: torch.Tensor | None = None,
    ) -> tuple[NavigatorOutput, State]:
        """One step of ``B`` agents: ``features (B, V, D)``, ``prev_actions (B,)``, ``targets (B,)``.

        ``starts (B,)`` (1.0 where a new episode begins) zeroes those agents' state first.
        """
        x, det = self._inputs(features, targets, prev_actions)
        h0, c0 = state
        if starts is not None:
            keep = (1.0 - starts.float()).view(1, -1, 1)
            h0, c0 = h0 * keep, c0 * keep
        out, new_state = self.lstm(x[:, None], (h0, c0))
        h = out[:, 0]
        _, memory = self.sequence_memory(targets)
        heads = self._heads(h, features, memory)
        return NavigatorOutput(hidden=h, detection_logits=det, **heads), new_state  # type: ignore[arg-type]

    def answer(self, final_hidden: torch.Tensor, question_rooms: torch.Tensor) -> torch.Tensor:
        """SU_PN logits ``(B, Q)``: "did you see a <room> on your way?" for ``question_rooms (B, Q)``."""
        if not self.config.has("su_pn"):
            raise OptionError("modules", "this navigator has no SU_PN module")
        q = self.room_embedding(question_rooms)
        h = final_hidden[:, None].expand(-1, q.shape[1], -1)
        return self.su_pn(torch.cat([h, q], -1))[..., 0]


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def action_distribution(logits: torch.Tensor) -> torch.distributions.Categorical:
    """The policy's action distribution."""
    return torch.distributions.Categorical(logits=logits)


def sequence_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean CE of CS_RS tokens ``(B, L, R + 1)`` against ``target (B, L)`` (:data:`IGNORE` skipped)."""
    return F.cross_entropy(logits.flatten(0, 1), target.flatten(), ignore_index=IGNORE)
