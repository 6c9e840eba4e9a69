"""Neural policies for PointNav from egocentric depth (and optionally RGB) plus GPS+compass.

Two networks share one image encoder:

* :class:`BCPolicy` -- the behaviour-cloning model of the PointNav benchmark: a small
  ResNet-shaped CNN encoder trained from scratch, a linear block (Linear, ReLU, BatchNorm,
  dropout) over [image features, point goal, previous action], a 3-layer LSTM decoder
  (hidden 140, embedding 300, dropout 0.3 by default) and a linear head with log-softmax
  over the 6 PointNav actions, trained with the NLL loss. Padded steps of a batch never reach
  the encoder, the BatchNorm statistics, the LSTM (packed sequences) or the loss.
* :class:`RecurrentActorCritic` -- the PPO network: the same encoder with GroupNorm (batch
  statistics would shift between rollout and update), a single-layer LSTM, an actor head and
  a critic head.

Inputs (see :func:`prepare_observations`): ``depth`` ``(B, H, W, 1)`` metres, normalised by
``max_depth`` and clipped to [0, 1]; optional ``rgb`` ``(B, H, W, 3)`` uint8 scaled to [0, 1];
``pointgoal`` (rho, phi) encoded as (log(1 + rho), cos phi, sin phi); the previous action as
an embedding (index ``num_actions`` = "no previous action" at the start of an episode).
"""

from __future__ import annotations

import os

# PyTorch's and numba's (the renderer's) OpenMP pools spin-wait by default; on a small CPU the
# spinning threads starve each other (measured: an LSTM step 1 ms -> 40 ms). Set before torch loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

#: PointNav actions (``GridAction``): STOP, FORWARD, TURN_LEFT, TURN_RIGHT, LOOK_UP, LOOK_DOWN.
NUM_POINTNAV_ACTIONS = 6


@dataclass
class EncoderConfig:
    """The CNN image encoder: a ResNet of BasicBlocks.

    ``widths=(64, 128, 256, 512), blocks=(2, 2, 2, 2)`` with a 7x7 stem is ResNet-18's shape;
    the defaults are a three-stage, one-block-per-stage version sized for 32x32 depth on a CPU.
    """

    widths: tuple[int, ...] = (16, 32, 64)
    blocks: tuple[int, ...] = (1, 1, 1)
    stem_width: int = 16
    norm: str = "batch"  # "batch", "group" or "none"
    kind: str = "resnet"  # "resnet", or "plain": one stride-2 3x3 convolution + ReLU per width (cheapest)


@dataclass
class PolicyInputConfig:
    """Which observations a policy reads and how they are scaled."""

    sensors: tuple[str, ...] = ("depth",)  # "depth" and/or "rgb"
    resolution: int = 32
    max_depth: float = 10.0

    @property
    def in_channels(self) -> int:
        return ("depth" in self.sensors) * 1 + ("rgb" in self.sensors) * 3


def _norm(kind: str, channels: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "group":
        return nn.GroupNorm(max(1, channels // 8), channels)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"norm must be 'batch', 'group' or 'none', got {kind!r}")


class BasicBlock(nn.Module):
    """ResNet's basic block: two 3x3 convolutions with a residual (1x1 projection when the shape changes)."""

    def __init__(self, cin: int, cout: int, stride: int, norm: str) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.n1 = _norm(norm, cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.n2 = _norm(norm, cout)
        self.proj = (
            nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), _norm(norm, cout))
            if stride != 1 or cin != cout
            else nn.Identity()
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.n1(self.conv1(x)))
        y = self.n2(self.conv2(y))
        return F.relu(y + self.proj(x))


class ImageEncoder(nn.Module):
    """ResNet-shaped CNN: stem (3x3 stride 2), stages of BasicBlocks (the first of each stage
    halves the resolution), flattened feature map (spatial layout matters for navigation, so
    no global pooling)."""

    def __init__(self, in_channels: int, resolution: int, config: EncoderConfig | None = None) -> None:
        super().__init__()
        cfg = config or EncoderConfig()
        if cfg.kind == "plain":
            layers: list[nn.Module] = []
            cin = in_channels
            for w in cfg.widths:
                layers += [nn.Conv2d(cin, w, 3, 2, 1), nn.ReLU()]
                cin = w
            self.net = nn.Sequential(*layers)
            with torch.no_grad():
                self.out_dim = int(self.net(torch.zeros(1, in_channels, resolution, resolution)).numel())
            return
        if cfg.kind != "resnet":
            raise ValueError(f"encoder kind must be 'resnet' or 'plain', got {cfg.kind!r}")
        if len(cfg.widths) != len(cfg.blocks):
            raise ValueError(f"widths {cfg.widths} and blocks {cfg.blocks} need the same length")
        layers: list[nn.Module] = [
            nn.Conv2d(in_channels, cfg.stem_width, 3, 2, 1, bias=False), _norm(cfg.norm, cfg.stem_width), nn.ReLU()
        ]
        cin = cfg.stem_width
        for k, (w, n) in enumerate(zip(cfg.widths, cfg.blocks)):
            for j in range(n):
                layers.append(BasicBlock(cin, w, 2 if (j == 0 and k > 0) else 1, cfg.norm))
                cin = w
        self.net = nn.Sequential(*layers)
        with torch.no_grad():
            self.out_dim = int(self.net(torch.zeros(1, in_channels, resolution, resolution)).numel())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).flatten(1)


def prepare_observations(obs: dict[str, np.ndarray], inputs: PolicyInputConfig) -> dict[str, torch.Tensor]:
    """Numpy observations of a batch -> the tensors a policy reads (``image``, ``goal``).

    Works for any leading shape: ``(B, H, W, C)`` images give ``(B, C, H, W)``.
    """
    parts = []
    if "depth" in inputs.sensors:
        d = torch.as_tensor(np.asarray(obs["depth"], dtype=np.float32))
        parts.append((d / inputs.max_depth).clamp_(0.0, 1.0))
    if "rgb" in inputs.sensors:
        parts.append(torch.as_tensor(np.asarray(obs["rgb"])).float() / 255.0)
    goal = encode_pointgoal(torch.as_tensor(np.asarray(obs["pointgoal"], dtype=np.float32)))
    if not parts:  # a blind (GPS+compass only) policy: an empty image keeps the batch code uniform
        return {"image": torch.zeros((*goal.shape[:-1], 0, 1, 1)), "goal": goal}
    image = torch.cat(parts, dim=-1).movedim(-1, -3).contiguous()
    return {"image": image, "goal": goal}


def encode_pointgoal(pointgoal: torch.Tensor) -> torch.Tensor:
    """(rho, phi) -> (log(1 + rho), cos phi, sin phi): bounded, and continuous across phi = +-pi."""
    rho, phi = pointgoal[..., 0], pointgoal[..., 1]
    return torch.stack([torch.log1p(rho), torch.cos(phi), torch.sin(phi)], dim=-1)


@dataclass
class BCPolicyConfig:
    """Hyperparameters of :class:`BCPolicy` (defaults: the benchmark's decoder sizes)."""

    inputs: PolicyInputConfig = field(default_factory=PolicyInputConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    embed: int = 300
    hidden: int = 140
    layers: int = 3
    dropout: float = 0.3
    action_embed: int = 16
    num_actions: int = NUM_POINTNAV_ACTIONS


class BCPolicy(nn.Module):
    """CNN encoder -> linear block (ReLU, BatchNorm, dropout) -> LSTM decoder -> log-softmax head.

    :meth:`forward` takes a padded batch of sequences and runs only the valid steps;
    :meth:`step` runs one step for a batch of agents with an explicit recurrent state.
    """

    def __init__(self, config: BCPolicyConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or BCPolicyConfig()
        self.encoder = ImageEncoder(cfg.inputs.in_channels, cfg.inputs.resolution, cfg.encoder)
        self.prev_action = nn.Embedding(cfg.num_actions + 1, cfg.action_embed)
        self.goal = nn.Linear(3, 32)
        self.block = nn.Sequential(
            nn.Linear(self.encoder.out_dim + 32 + cfg.action_embed, cfg.embed),
            nn.ReLU(),
            nn.BatchNorm1d(cfg.embed),
            nn.Dropout(cfg.dropout),
        )
        self.lstm = nn.LSTM(cfg.embed, cfg.hidden, cfg.layers, batch_first=True, dropout=cfg.dropout if cfg.layers > 1 else 0.0)
        self.head = nn.Linear(cfg.hidden, cfg.num_actions)

    def embed_steps(self, image: torch.Tensor, goal: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        """``(N, C, H, W)``, ``(N, 3)``, ``(N,)`` for N valid steps -> ``(N, embed)``."""
        x = torch.cat([self.encoder(image), F.relu(self.goal(goal)), self.prev_action(prev_action)], dim=-1)
        return self.block(x)

    def forward(
        self, image: torch.Tensor, goal: torch.Tensor, prev_action: torch.Tensor, lengths: torch.Tensor
    ) -> torch.Tensor:
        """Log-probabilities ``(B, T, A)`` for a padded batch (``(B, T, ...)`` inputs, valid steps
        ``t < lengths[b]``); padded positions of the output are 0 and must be masked by the caller."""
        b, t = prev_action.shape
        mask = torch.arange(t)[None, :] < lengths[:, None]
        # Only valid steps go through the encoder and BatchNorm: padding must not shift the statistics.
        emb = self.embed_steps(image[mask], goal[mask], prev_action[mask])
        seq = emb.new_zeros(b, t, emb.shape[-1])
        seq[mask] = emb
        packed = pack_padded_sequence(seq, lengths.cpu(), batch_first=True, enforce_sorted=False)
        out, _ = self.lstm(packed)
        out, _ = pad_packed_sequence(out, batch_first=True, total_length=t)
        logp = F.log_softmax(self.head(out), dim=-1)
        return logp * mask[..., None]

    def initial_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(self.config.layers, batch, self.config.hidden)
        return z, z.clone()

    def step(
        self, image: torch.Tensor, goal: torch.Tensor, prev_action: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """One step for ``B`` agents: log-probabilities ``(B, A)`` and the new LSTM state."""
        emb = self.embed_steps(image, goal, prev_action)
        out, state = self.lstm(emb[:, None, :], state)
        return F.log_softmax(self.head(out[:, 0]), dim=-1), state


def masked_nll(logp: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Summed NLL, number of correct argmax predictions and number of valid steps of a padded batch.

    ``actions`` is ``(B, T)`` with -1 at padded steps; those steps count in none of the three.
    The mean loss is ``nll_sum / n``, the step accuracy ``correct / n``.
    """
    valid = actions >= 0
    target = actions.clamp(min=0)
    nll = -logp.gather(-1, target[..., None])[..., 0]
    nll_sum = (nll * valid).sum()
    correct = ((logp.argmax(-1) == target) & valid).sum()
    return nll_sum, correct, valid.sum()


@dataclass
class ActorCriticConfig:
    """Hyperparameters of :class:`RecurrentActorCritic`."""

    inputs: PolicyInputConfig = field(default_factory=PolicyInputConfig)
    # A plain CNN: PPO's update re-encodes every frame several times, and on a CPU the
    # ResNet's small convolutions and GroupNorm dominated its cost.
    encoder: EncoderConfig = field(default_factory=lambda: EncoderConfig(widths=(16, 32, 32), kind="plain", norm="none"))
    embed: int = 128
    hidden: int = 128
    action_embed: int = 16
    num_actions: int = 4  # STOP, FORWARD, TURN_LEFT, TURN_RIGHT (Habitat PointNav's action set)
    # Initial logit of STOP (action 0) relative to the others. 0 gives a uniform first policy,
    # which stops within ~4 steps and takes tens of thousands of steps to learn to move at all.
    stop_logit_init: float = 0.0


class RecurrentActorCritic(nn.Module):
    """PPO's recurrent actor-critic: encoder -> Linear+ReLU -> LSTM -> (policy logits, value)."""

    def __init__(self, config: ActorCriticConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or ActorCriticConfig()
        # No sensors (``inputs.sensors == ()``): a blind agent on GPS+compass and its previous action.
        self.encoder = ImageEncoder(cfg.inputs.in_channels, cfg.inputs.resolution, cfg.encoder) if cfg.inputs.in_channels else None
        self.prev_action = nn.Embedding(cfg.num_actions + 1, cfg.action_embed)
        self.goal = nn.Linear(3, 32)
        image_dim = self.encoder.out_dim if self.encoder is not None else 0
        self.fc = nn.Linear(image_dim + 32 + cfg.action_embed, cfg.embed)
        self.lstm = nn.LSTM(cfg.embed, cfg.hidden)
        for name, p in self.lstm.named_parameters():
            if "bias" in name:
                nn.init.constant_(p, 0)
            elif "weight" in name:
                nn.init.orthogonal_(p, 1.0)
        self.actor = nn.Linear(cfg.hidden, cfg.num_actions)
        self.critic = nn.Linear(cfg.hidden, 1)
        nn.init.orthogonal_(self.actor.weight, 0.01)
        nn.init.constant_(self.actor.bias, 0.0)
        with torch.no_grad():
            self.actor.bias[0] = cfg.stop_logit_init
        nn.init.orthogonal_(self.critic.weight, 1.0)
        nn.init.constant_(self.critic.bias, 0.0)

    def initial_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(1, batch, self.config.hidden)
        return z, z.clone()

    def features(
        self,
        image: torch.Tensor,
        goal: torch.Tensor,
        prev_action: torch.Tensor,
        state: tuple[torch.Tensor, torch.Tensor],
        starts: torch.Tensor,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """LSTM outputs for ``T`` steps of ``B`` agents (inputs ``(T * B, ...)``, time-major).

        ``starts[t, b]`` is 1.0 where step ``t`` begins a new episode: the state is zeroed
        there (CleanRL's ``ppo_atari_lstm`` way of running many episodes in one sequence).
        """
        parts = [F.relu(self.goal(goal)), self.prev_action(prev_action)]
        if self.encoder is not None:
            parts.insert(0, self.encoder(image))
        x = F.relu(self.fc(torch.cat(parts, -1)))
        b = state[0].shape[1]
        x = x.reshape(-1, b, x.shape[-1])
        starts = starts.reshape(-1, b)
        h, c = state
        outs = []
        # One LSTM call per stretch of steps in which no episode starts (episodes are long,
        # so a handful of calls instead of one per step); zero the state where one starts.
        bounds = [0, *[int(t) for t in torch.nonzero(starts[1:].any(dim=1)).flatten() + 1], x.shape[0]]
        for t0, t1 in zip(bounds[:-1], bounds[1:]):
            keep = (1.0 - starts[t0]).view(1, -1, 1)
            out, (h, c) = self.lstm(x[t0:t1], (keep * h, keep * c))
            outs.append(out)
        return torch.cat(outs).reshape(-1, self.config.hidden), (h, c)

    def act(
        self,
        image: torch.Tensor,
        goal: torch.Tensor,
        prev_action: torch.Tensor,
        state: tuple[torch.Tensor, torch.Tensor],
        starts: torch.Tensor,
        action: torch.Tensor | None = None,
        deterministic: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """``(action, log_prob, entropy, value, state)``; samples an action unless one is given."""
        hid, state = self.features(image, goal, prev_action, state, starts)
        dist = torch.distributions.Categorical(logits=self.actor(hid))
        if action is None:
            action = dist.probs.argmax(-1) if deterministic else dist.sample()
        return action, dist.log_prob(action), dist.entropy(), self.critic(hid)[:, 0], state


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def select(obs: dict[str, np.ndarray], keys: Sequence[str]) -> dict[str, np.ndarray]:
    """The observation arrays a policy needs (the rest are not copied around)."""
    return {k: obs[k] for k in keys if k in obs}
