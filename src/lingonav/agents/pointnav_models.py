"""Neural policies for PointNav from egocentric depth (and optionally RGB) plus GPS+compass.

Two networks share one image encoder:

* :class:`BCPolicy` -- the behaviour-cloning model of the PointNav benchmark: a small
  ResNet-shaped CNN encoder trained from scratch (or, with ``sensors=("rgb_features",)``, the
  features of a frozen :class:`ResNet18` from :func:`pretrain_rgb_encoder`), ``fc_layers``
  linear blocks (Linear, ReLU, BatchNorm; then dropout) over [image features, point goal,
  previous action], a 3-layer LSTM decoder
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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from lingonav.tasks.pointnav import POINTNAV

#: PointNav actions (``GridAction``): STOP, FORWARD, TURN_LEFT, TURN_RIGHT, LOOK_UP, LOOK_DOWN --
#: the task's registered action set, which the Gymnasium env, behaviour cloning and PPO all use
#: by default. ``num_actions=4`` restricts a policy to the first four (no LOOK_UP / LOOK_DOWN).
NUM_POINTNAV_ACTIONS = len(POINTNAV.actions)


@dataclass
class EncoderConfig:
    """The CNN image encoder: a ResNet of BasicBlocks.

    ``widths=(64, 128, 256, 512), blocks=(2, 2, 2, 2)`` with a 7x7 stem is ResNet-18's shape;
    the defaults are a three-stage, one-block-per-stage version sized for 32x32 depth on a CPU.
    """

    widths: tuple[int, ...] = (16, 32, 64)
    """Channels of each stage (each halves the resolution)."""
    blocks: tuple[int, ...] = (1, 1, 1)
    """BasicBlocks per stage (``resnet`` only)."""
    stem_width: int = 16
    """Channels of the first 3x3 convolution (``resnet`` only)."""
    norm: str = "batch"
    """Normalisation after each convolution: ``batch``, ``group`` or ``none``."""
    kind: str = "resnet"
    """``resnet``, or ``plain``: one stride-2 3x3 convolution + ReLU per width (cheapest)."""


@dataclass
class PolicyInputConfig:
    """Which observations a policy reads and how they are scaled."""

    sensors: tuple[str, ...] = ("depth",)
    """Images the policy reads: ``depth`` and/or ``rgb``, ``rgb_features`` alone, or none (blind: GPS+compass only)."""
    resolution: int = 32
    """Side of the square images, in pixels."""
    max_depth: float = 10.0
    """Depth is divided by this (metres) and clipped to [0, 1]."""
    feature_dim: int = 512
    """Width of ``rgb_features`` (a frozen encoder's output, :class:`FrozenRGBEncoder`)."""

    @property
    def in_channels(self) -> int:
        return ("depth" in self.sensors) * 1 + ("rgb" in self.sensors) * 3

    def visual_spec(self) -> dict[str, Any]:
        """What a checkpoint records as the images this policy must be shown (:mod:`lingonav.agents.checkpoint`)."""
        return {"sensors": list(self.sensors), "width": self.resolution, "height": self.resolution}

    @property
    def uses_features(self) -> bool:
        """Whether the policy reads precomputed ``rgb_features`` instead of images."""
        if "rgb_features" in self.sensors and len(self.sensors) != 1:
            raise ValueError(f"rgb_features replaces the images: use sensors=('rgb_features',), got {self.sensors}")
        return "rgb_features" in self.sensors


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
    if inputs.uses_features:  # (B, F) features of a frozen encoder stand in for the image
        goal = encode_pointgoal(torch.as_tensor(np.asarray(obs["pointgoal"], dtype=np.float32)))
        return {"image": torch.as_tensor(np.asarray(obs["rgb_features"], dtype=np.float32)), "goal": goal}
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
    """What the policy reads."""
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    """The image encoder."""
    embed: int = 300
    """Width of the per-step embedding fed to the LSTM."""
    hidden: int = 140
    """LSTM hidden size."""
    layers: int = 3
    """LSTM layers."""
    dropout: float = 0.3
    """Dropout between LSTM layers and before the action head."""
    action_embed: int = 16
    """Width of the previous-action embedding."""
    num_actions: int = NUM_POINTNAV_ACTIONS
    """Size of the action set (the task's; 4 drops LOOK_UP / LOOK_DOWN)."""
    fc_layers: int = 1
    """Linear + ReLU + BatchNorm layers before the LSTM (2 in the seed's frozen-ResNet model)."""


class _Features(nn.Module):
    """The image input of a policy on precomputed features: ``(N, F)`` passed through."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.out_dim = int(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x


class BCPolicy(nn.Module):
    """CNN encoder -> linear block (ReLU, BatchNorm, dropout) -> LSTM decoder -> log-softmax head.

    :meth:`forward` takes a padded batch of sequences and runs only the valid steps;
    :meth:`step` runs one step for a batch of agents with an explicit recurrent state.
    """

    def __init__(self, config: BCPolicyConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or BCPolicyConfig()
        if cfg.inputs.uses_features:
            self.encoder: nn.Module = _Features(cfg.inputs.feature_dim)
        else:
            self.encoder = ImageEncoder(cfg.inputs.in_channels, cfg.inputs.resolution, cfg.encoder)
        self.prev_action = nn.Embedding(cfg.num_actions + 1, cfg.action_embed)
        self.goal = nn.Linear(3, 32)
        layers: list[nn.Module] = []
        width = self.encoder.out_dim + 32 + cfg.action_embed
        for _ in range(max(1, cfg.fc_layers)):
            layers += [nn.Linear(width, cfg.embed), nn.ReLU(), nn.BatchNorm1d(cfg.embed)]
            width = cfg.embed
        self.block = nn.Sequential(*layers, nn.Dropout(cfg.dropout))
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
        mask = torch.arange(t, device=lengths.device)[None, :] < lengths[:, None]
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
        z = torch.zeros(self.config.layers, batch, self.config.hidden, device=next(self.parameters()).device)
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
    """What the policy reads."""
    encoder: EncoderConfig = field(default_factory=lambda: EncoderConfig(widths=(16, 32, 32), kind="plain", norm="none"))
    """The image encoder: a plain CNN by default (PPO's update re-encodes every frame several
    times, and on a CPU the ResNet's small convolutions and GroupNorm dominated its cost)."""
    embed: int = 128
    """Width of the per-step embedding fed to the LSTM."""
    hidden: int = 128
    """LSTM hidden size."""
    action_embed: int = 16
    """Width of the previous-action embedding."""
    num_actions: int = NUM_POINTNAV_ACTIONS
    """Size of the action set (the task's, as the env and BC; 4 drops LOOK_UP / LOOK_DOWN)."""
    stop_logit_init: float = 0.0
    """Initial logit of STOP relative to the others (0: a uniform first policy, which stops
    within ~4 steps and takes tens of thousands of steps to learn to move at all)."""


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
        z = torch.zeros(1, batch, self.config.hidden, device=next(self.parameters()).device)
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


# --- RGB with a frozen ResNet-18 ------------------------------------------------------------
#: ImageNet channel statistics (what torchvision's ResNet weights expect); used for our own
#: pre-training too, so that a user's local ImageNet weights and ours read the same input.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class _TVBlock(nn.Module):
    """ResNet's BasicBlock with torchvision's parameter names (so its state dicts load as they are)."""

    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = (
            nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
            if stride != 1 or cin != cout else None
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.downsample is None else self.downsample(x)))


class ResNet18(nn.Module):
    """ResNet-18 (He et al., CVPR 2016) without its classifier: 7x7/2 stem, 3x3/2 max-pool, four
    stages of two BasicBlocks (64, 128, 256, 512 channels), global average pooling -> 512.

    Parameter names follow ``torchvision.models.resnet18``, so :meth:`load_weights` reads a
    torchvision checkpoint (e.g. ImageNet weights saved with ``torch.save(model.state_dict())``)
    without torchvision installed; its ``fc.*`` entries are ignored.
    """

    out_dim = 512

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        widths = (64, 128, 256, 512)
        cin = 64
        for k, w in enumerate(widths, start=1):
            setattr(self, f"layer{k}", nn.Sequential(_TVBlock(cin, w, 1 if k == 1 else 2), _TVBlock(w, w, 1)))
            cin = w

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``(N, 3, H, W)`` normalised images -> ``(N, 512)``."""
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(images))), 3, 2, 1)
        for k in range(1, 5):
            x = getattr(self, f"layer{k}")(x)
        return x.mean(dim=(2, 3))

    def load_weights(self, path: str | os.PathLike[str]) -> None:
        """Load a local torchvision-format ResNet-18 state dict (a bare dict, or one under
        ``"state_dict"``/``"model"``); raises ``ValueError`` naming the file when keys do not match."""
        ck = torch.load(path, map_location="cpu", weights_only=False)
        if isinstance(ck, dict) and not any(k.startswith("conv1") for k in ck):
            ck = ck.get("state_dict", ck.get("model", ck))
        state = {k.removeprefix("module."): v for k, v in ck.items() if not k.startswith(("fc.", "module.fc."))}
        missing, unexpected = self.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise ValueError(
                f"{path}: not a ResNet-18 state dict (missing {sorted(missing)[:3]}, unexpected {sorted(unexpected)[:3]})"
            )


def normalise_rgb(rgb: np.ndarray | torch.Tensor) -> torch.Tensor:
    """uint8 ``(N, H, W, 3)`` -> ImageNet-normalised float ``(N, 3, H, W)``."""
    x = torch.as_tensor(np.asarray(rgb)).float().div_(255.0).movedim(-1, -3)
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return ((x - mean) / std).contiguous()


class FrozenRGBEncoder:
    """A :class:`ResNet18` in ``eval()`` mode with gradients off: RGB observations -> features.

    :meth:`encode` is a function of the images alone (BatchNorm uses its running statistics).
    """

    def __init__(self, backbone: ResNet18, batch_size: int = 256) -> None:
        self.backbone = backbone.eval()
        for p in self.backbone.parameters():
            p.requires_grad_(False)
        self.batch_size = int(batch_size)
        self.out_dim = backbone.out_dim

    def encode(self, rgb: np.ndarray) -> np.ndarray:
        """uint8 ``(N, H, W, 3)`` -> float32 ``(N, 512)``."""
        rgb = np.asarray(rgb)
        out = np.zeros((len(rgb), self.out_dim), dtype=np.float32)
        with torch.no_grad():
            for i in range(0, len(rgb), self.batch_size):
                out[i : i + self.batch_size] = self.backbone(normalise_rgb(rgb[i : i + self.batch_size])).numpy()
        return out


@dataclass
class RGBPretrainConfig:
    """Label-free pre-training of :class:`ResNet18` on rendered views (:func:`pretrain_rgb_encoder`)."""

    views: int = 4000  # rendered views, uniformly over the houses' traversable cells and headings
    resolution: int = 64
    steps: int = 400
    batch_size: int = 64
    lr: float = 1e-3
    temperature: float = 0.2
    projection: int = 128
    hfov_deg: float = 90.0
    camera_height: float = 0.88
    seed: int = 0
    threads: int = 1


@dataclass
class RGBPretrainLog:
    """One logged step of :func:`pretrain_rgb_encoder`."""

    step: int
    loss: float
    pair_accuracy: float  # fraction of views whose nearest neighbour in the batch is their other augmentation
    seconds: float


def _augment(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """A random view of each normalised image: resized crop (scale 0.5-1), flip, brightness /
    contrast / per-channel gain, gaussian noise (SimCLR's recipe, sized for small renders)."""
    n = x.shape[0]
    r = torch.rand((n, 8), generator=gen)
    scale = 0.5 + 0.5 * r[:, 0]
    side = scale.sqrt()
    tx = (1.0 - side) * (2.0 * r[:, 1] - 1.0)
    ty = (1.0 - side) * (2.0 * r[:, 2] - 1.0)
    flip = torch.where(r[:, 3] < 0.5, -1.0, 1.0)
    theta = torch.zeros((n, 2, 3))
    theta[:, 0, 0] = side * flip
    theta[:, 1, 1] = side
    theta[:, 0, 2] = tx
    theta[:, 1, 2] = ty
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    y = F.grid_sample(x, grid, mode="bilinear", padding_mode="reflection", align_corners=False)
    bright = (0.6 * r[:, 4] - 0.3).view(n, 1, 1, 1)
    contrast = (0.6 + 0.8 * r[:, 5]).view(n, 1, 1, 1)
    mean = y.mean(dim=(1, 2, 3), keepdim=True)
    y = (y - mean) * contrast + mean + bright
    gain = 1.0 + 0.2 * (torch.rand((n, 3, 1, 1), generator=gen) - 0.5)
    return y * gain + 0.05 * torch.randn(y.shape, generator=gen)


def render_rgb_views(scenes: Sequence[Any], count: int, resolution: int, *, seed: int, hfov_deg: float = 90.0,
                     camera_height: float = 0.88) -> np.ndarray:
    """``count`` uint8 RGB views ``(count, R, R, 3)`` at random traversable poses of ``scenes``
    (round-robin over the scenes), level camera; ``numpy.random.default_rng(seed)``."""
    from lingonav.sim.render import RenderConfig, Renderer
    from lingonav.world.geodesic import traversable_mask

    rng = np.random.default_rng(seed)
    scenes = list(scenes)
    per = [count // len(scenes) + (1 if k < count % len(scenes) else 0) for k in range(len(scenes))]
    out = []
    for scene, n in zip(scenes, per):
        if n == 0:
            continue
        cells = np.argwhere(traversable_mask(scene, 0.18))
        pick = cells[rng.integers(len(cells), size=n)]
        xs, ys = scene.cell_to_world(pick[:, 0], pick[:, 1])
        pos = np.stack([xs, ys], axis=1)
        heads = rng.uniform(0.0, 2.0 * np.pi, n)
        r = Renderer(scene, RenderConfig(width=resolution, height=resolution, hfov_deg=hfov_deg,
                                         camera_height=camera_height, outputs=("rgb",)))  # fmt: skip
        for i in range(0, n, 256):
            out.append(r.render(pos[i : i + 256], heads[i : i + 256], np.zeros(len(heads[i : i + 256])))["rgb"])
    return np.concatenate(out)


def pretrain_rgb_encoder(
    scenes: Sequence[Any], config: RGBPretrainConfig | None = None, *, log: Any = None
) -> tuple[FrozenRGBEncoder, list[RGBPretrainLog]]:
    """Pre-train a :class:`ResNet18` on views rendered in ``scenes`` with no labels, then freeze it.

    Objective: SimCLR's NT-Xent (Chen et al., ICML 2020): two random augmentations
    (:func:`_augment`) of each of ``batch_size`` views go through the backbone and a 2-layer
    projection head (512 -> 512 -> ``projection``, discarded afterwards); with ``z`` the
    L2-normalised projections and ``tau = temperature``, the loss of view ``i`` with positive
    ``j`` is ``-log(exp(z_i . z_j / tau) / sum_{k != i} exp(z_i . z_k / tau))``, averaged over
    the ``2 * batch_size`` views. Adam, ``steps`` updates, seeded end to end.
    """
    import time as _time

    cfg = config or RGBPretrainConfig()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    views = normalise_rgb(render_rgb_views(scenes, cfg.views, cfg.resolution, seed=cfg.seed, hfov_deg=cfg.hfov_deg,
                                           camera_height=cfg.camera_height))  # fmt: skip
    backbone = ResNet18()
    head = nn.Sequential(nn.Linear(512, 512), nn.ReLU(), nn.Linear(512, cfg.projection))
    opt = torch.optim.Adam([*backbone.parameters(), *head.parameters()], lr=cfg.lr)
    history: list[RGBPretrainLog] = []
    t0 = _time.perf_counter()
    backbone.train()
    b = min(cfg.batch_size, len(views))
    for step in range(1, cfg.steps + 1):
        idx = torch.randint(len(views), (b,), generator=gen)
        x = views[idx]
        z = F.normalize(head(backbone(torch.cat([_augment(x, gen), _augment(x, gen)]))), dim=1)
        sim = z @ z.T / cfg.temperature
        sim.fill_diagonal_(-1e9)
        target = torch.cat([torch.arange(b, 2 * b), torch.arange(0, b)])
        loss = F.cross_entropy(sim, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 20 == 0 or step == cfg.steps:
            acc = float((sim.argmax(1) == target).float().mean())
            row = RGBPretrainLog(step, float(loss.detach()), acc, _time.perf_counter() - t0)
            history.append(row)
            if log is not None:
                log(row)
    return FrozenRGBEncoder(backbone), history
