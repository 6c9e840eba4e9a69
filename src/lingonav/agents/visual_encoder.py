"""The shared visual encoder: a small CNN pre-trained by lingonav on rendered views, then frozen.

ImageNet weights cannot be downloaded in lingonav's default setting, so every learned agent
that reads RGB starts from :class:`RoomObjectCNN`, pre-trained here on views rendered in the
*training* houses with two targets per view:

* the room type the view looks at (:func:`view_room_types`: the most frequent room type in
  the middle band of rows of the ``semantic_room`` image, i.e. what the camera faces at eye
  level; a view through a door names the next room), cross-entropy;
* which mpcat40 categories are visible (objects with at least ``min_object_pixels`` pixels in
  ``semantic_object``), multi-label binary cross-entropy;
* an auxiliary free-space profile (``depth_weight > 0``): ``log(1 + depth)`` of the eye-level row
  averaged over ``depth_bins`` vertical strips, regressed with a squared error, so that the
  features also say where walls and door openings are (navigation needs that geometry; the
  room and object targets alone let the encoder discard it).

Which targets are used is a choice (:class:`PretrainConfig` weights): ``room_weight = 0`` and
``object_weight = 0`` leave only the free-space profile, a geometric task that names no room
type (RoomNav's ``paper`` preset: frozen features without semantic pre-training).

After :func:`pretrain_visual_encoder` the network is wrapped in :class:`FrozenVisualEncoder`
(``eval()``, no gradients) and read through :class:`PanoramaFeaturizer`, which turns the RoomNav
task's panorama sensor (``panorama_rgb`` and ``panorama_depth`` observations, see
:class:`lingonav.tasks.roomnav.PanoramaSensorConfig`; :meth:`PanoramaFeaturizer.sensor` is the
camera it expects) into per-view features: the images are encoded, and with ``depth_bins > 0``
each view's free-space profile (:func:`depth_profile`, the pre-training target above, but
measured by the depth sensor rather than predicted) is appended, so ``dim = encoder.out_dim +
depth_bins``. Features are a function of the images alone; with ``cache=True`` they are kept
per distinct view image (keyed by a hash of its pixels) and reused, which is exact.
:meth:`PanoramaFeaturizer.labels` gives the ground-truth semantic labels of the same views
(room type each view faces, room the agent stands in) for training only.

Real weights: :class:`TorchvisionEncoder` wraps a torchvision ResNet (``resnet18`` ...) with
weights from a local file; torchvision is imported only when it is built (it is not a lingonav
dependency: ``pip install torchvision`` matching your torch). Anything with ``out_dim`` and
``forward(images (N, 3, H, W) float in [0, 1]) -> (N, out_dim)`` can be passed to
:class:`FrozenVisualEncoder` the same way.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from lingonav.errors import OptionError
from lingonav.sim.render import RenderConfig, Renderer
from lingonav.tasks.roomnav import PanoramaSensorConfig
from lingonav.world.geodesic import traversable_mask
from lingonav.world.scene import Scene
from lingonav.world.vocab import MPCAT40, MPCAT40_INDEX, ROOM_TYPE_INDEX, ROOM_TYPES

NUM_ROOM_TYPES = len(ROOM_TYPES)
NUM_OBJECT_CATEGORIES = len(MPCAT40)
#: Value of a view whose room type is unknown (it sees nothing of any room).
NO_ROOM = -1


@dataclass
class VisualEncoderConfig:
    """Shape of :class:`RoomObjectCNN` and of the views it reads."""

    resolution: int = 32  # square views, pixels
    channels: tuple[int, ...] = (16, 32, 64)  # one stage per entry, each halving the resolution
    convs_per_stage: int = 1  # a stride-2 3x3 conv, then convs_per_stage - 1 more 3x3 convs
    feature_dim: int = 64
    depth_bins: int = 8  # strips of the free-space profile target
    hfov_deg: float = 90.0
    camera_height: float = 1.25


class RoomObjectCNN(nn.Module):
    """Small CNN: per stage a stride-2 3x3 conv and ``convs_per_stage - 1`` 3x3 convs (each with
    GroupNorm and ReLU), then a linear
    layer to ``feature_dim`` features (ReLU), with a room-type head and an object-presence head
    used only for pre-training.

    Input: ``(N, 3, H, W)`` float RGB in [0, 1] (see :func:`images_to_tensor`).
    """

    def __init__(self, config: VisualEncoderConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or VisualEncoderConfig()
        layers: list[nn.Module] = []
        cin = 3
        for w in cfg.channels:
            for k in range(max(1, cfg.convs_per_stage)):
                layers += [nn.Conv2d(cin, w, 3, 2 if k == 0 else 1, 1, bias=False), nn.GroupNorm(max(1, w // 8), w), nn.ReLU()]
                cin = w
        self.conv = nn.Sequential(*layers)
        with torch.no_grad():
            flat = int(self.conv(torch.zeros(1, 3, cfg.resolution, cfg.resolution)).numel())
        self.fc = nn.Linear(flat, cfg.feature_dim)
        self.out_dim = cfg.feature_dim
        self.room_head = nn.Linear(cfg.feature_dim, NUM_ROOM_TYPES)
        self.object_head = nn.Linear(cfg.feature_dim, NUM_OBJECT_CATEGORIES)
        self.depth_head = nn.Linear(cfg.feature_dim, cfg.depth_bins)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``(N, 3, H, W)`` -> ``(N, feature_dim)`` features."""
        x = (images - 0.5) / 0.25  # centre and scale pixel values
        return F.relu(self.fc(self.conv(x).flatten(1)))

    def predict(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Room-type logits ``(N, NUM_ROOM_TYPES)``, object-presence logits ``(N, NUM_OBJECT_CATEGORIES)``
        and the free-space profile ``(N, depth_bins)``."""
        f = self(images)
        return self.room_head(f), self.object_head(f), self.depth_head(f)


class TorchvisionEncoder(nn.Module):
    """A torchvision ResNet with user weights as the visual encoder (classifier removed).

    Args:
        arch: a ``torchvision.models`` constructor name (``"resnet18"``, ``"resnet50"``...).
        weights_path: a state dict saved with ``torch.save(model.state_dict(), path)``
            (e.g. the ImageNet weights downloaded elsewhere); ``None`` keeps random weights.

    Images are normalised with the ImageNet mean and standard deviation. torchvision is
    imported here, so lingonav runs without it; install one built for your torch version.
    """

    MEAN = (0.485, 0.456, 0.406)
    STD = (0.229, 0.224, 0.225)

    def __init__(self, arch: str = "resnet18", weights_path: str | PathLike[str] | None = None) -> None:
        super().__init__()
        try:
            import torchvision  # noqa: PLC0415 - optional dependency
        except ImportError as e:
            raise OptionError("visual_encoder", "TorchvisionEncoder needs torchvision (pip install torchvision)") from e
        if not hasattr(torchvision.models, arch):
            raise OptionError("arch", f"torchvision.models has no {arch!r}")
        net = getattr(torchvision.models, arch)(weights=None)
        if weights_path is not None:
            net.load_state_dict(torch.load(weights_path, map_location="cpu", weights_only=True))
        self.out_dim = int(net.fc.in_features)
        net.fc = nn.Identity()
        self.net = net
        self.register_buffer("mean", torch.tensor(self.MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(self.STD).view(1, 3, 1, 1))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.net((images - self.mean) / self.std)


def images_to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """``(N, H, W, 3)`` uint8 -> ``(N, 3, H, W)`` float in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float().div_(255.0)


def view_room_types(semantic_room: np.ndarray) -> np.ndarray:
    """The room type each view faces: the most frequent room-type index among the pixels of the
    middle half of rows (eye level) of ``semantic_room`` ``(..., H, W)``; :data:`NO_ROOM` where
    no pixel there shows a room. Ties go to the lower index."""
    sem = np.asarray(semantic_room)
    h = sem.shape[-2]
    band = sem[..., h // 4 : h - h // 4, :].reshape(*sem.shape[:-2], -1).astype(np.int64)
    flat = band.reshape(-1, band.shape[-1])
    counts = np.zeros((flat.shape[0], NUM_ROOM_TYPES), dtype=np.int64)
    rows = np.repeat(np.arange(flat.shape[0]), flat.shape[1])
    vals = flat.reshape(-1)
    ok = vals >= 0
    np.add.at(counts, (rows[ok], vals[ok]), 1)
    out = np.where(counts.max(axis=1) > 0, counts.argmax(axis=1), NO_ROOM)
    return out.reshape(sem.shape[:-2])


def current_room_types(scene: Scene, positions: np.ndarray) -> np.ndarray:
    """Room-type index of the room containing each ``(x, y)`` (:data:`NO_ROOM` outside every room)."""
    lut = _room_type_lut(scene)
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    r, c = scene.world_to_cell(p[:, 0], p[:, 1])
    inside = scene.in_bounds(r, c)
    rid = np.full(len(p), -1, dtype=np.int64)
    rid[inside] = scene.room_ids[r[inside], c[inside]]
    return np.where(rid >= 0, lut[np.maximum(rid, 0)], NO_ROOM)


def _room_type_lut(scene: Scene) -> np.ndarray:
    key = "room_type_lut"
    if key not in scene.cache:
        lut = np.full(max((r.id for r in scene.rooms), default=0) + 1, NO_ROOM, dtype=np.int64)
        for room in scene.rooms:
            lut[room.id] = ROOM_TYPE_INDEX.get(room.type, ROOM_TYPE_INDEX["other room"])
        scene.cache[key] = lut
    return scene.cache[key]


def object_presence(scene: Scene, semantic_object: np.ndarray, min_pixels: int) -> np.ndarray:
    """``(N, NUM_OBJECT_CATEGORIES)`` bool: which mpcat40 categories each view shows with at
    least ``min_pixels`` pixels (``semantic_object`` is ``(N, H, W)`` object ids)."""
    cat = np.array([MPCAT40_INDEX.get(o.category, MPCAT40_INDEX["misc"]) for o in scene.objects] or [0], dtype=np.int64)
    sem = np.asarray(semantic_object).reshape(len(semantic_object), -1).astype(np.int64)
    out = np.zeros((sem.shape[0], NUM_OBJECT_CATEGORIES), dtype=bool)
    for i, row in enumerate(sem):
        ids, counts = np.unique(row[row >= 0], return_counts=True)
        out[i, cat[ids[counts >= min_pixels]]] = True
    return out


def render_config(config: VisualEncoderConfig, outputs: tuple[str, ...]) -> RenderConfig:
    """The renderer settings that produce the encoder's input views."""
    return RenderConfig(
        width=config.resolution, height=config.resolution, hfov_deg=config.hfov_deg,
        camera_height=config.camera_height, outputs=outputs,
    )  # fmt: skip


@dataclass
class ViewSet:
    """Rendered views with their pre-training targets."""

    rgb: np.ndarray  # (N, H, W, 3) uint8
    room: np.ndarray  # (N,) room-type index, NO_ROOM when unknown
    objects: np.ndarray  # (N, NUM_OBJECT_CATEGORIES) bool
    depth_profile: np.ndarray  # (N, depth_bins) log(1 + depth) of the eye-level row, per strip


def render_training_views(
    scenes: Sequence[Scene],
    views_per_scene: int,
    config: VisualEncoderConfig,
    *,
    seed: int,
    agent_radius: float = 0.18,
    min_object_pixels: int = 4,
) -> ViewSet:
    """Views from uniformly random standable poses (headings on a 10-degree grid) of each scene."""
    rng = np.random.default_rng(seed)
    rgbs, rooms, objs, depths = [], [], [], []
    for scene in scenes:
        cells = np.argwhere(traversable_mask(scene, agent_radius) & (scene.room_ids >= 0))
        pick = cells[rng.integers(len(cells), size=views_per_scene)]
        x, y = scene.cell_to_world(pick[:, 0], pick[:, 1])
        headings = np.deg2rad(10.0 * rng.integers(36, size=views_per_scene))
        out = Renderer(scene, render_config(config, ("rgb", "depth", "semantic_room", "semantic_object"))).render(
            np.stack([x, y], axis=1), headings
        )
        rgbs.append(out["rgb"])
        rooms.append(view_room_types(out["semantic_room"]))
        objs.append(object_presence(scene, out["semantic_object"], min_object_pixels))
        depths.append(depth_profile(out["depth"], config.depth_bins))
    return ViewSet(np.concatenate(rgbs), np.concatenate(rooms), np.concatenate(objs), np.concatenate(depths))


def depth_profile(depth: np.ndarray, bins: int) -> np.ndarray:
    """``(N, H, W)`` depth -> ``(N, bins)`` mean ``log(1 + depth)`` of the middle row per vertical strip."""
    d = np.asarray(depth, dtype=np.float32)
    row = np.log1p(d[:, d.shape[1] // 2, :])
    return row.reshape(len(d), bins, -1).mean(axis=2)


@dataclass
class PretrainConfig:
    """Hyperparameters of :func:`pretrain_visual_encoder`."""

    encoder: VisualEncoderConfig = field(default_factory=VisualEncoderConfig)
    views_per_scene: int = 400
    epochs: int = 8
    batch_size: int = 128
    lr: float = 2e-3
    room_weight: float = 1.0  # weight of the room-type loss (0: no room labels reach the encoder)
    object_weight: float = 1.0  # weight of the object-presence loss beside the room-type loss
    depth_weight: float = 1.0  # weight of the free-space profile loss (0: room and objects only)
    min_object_pixels: int = 4
    val_fraction: float = 0.1
    seed: int = 0
    threads: int = 1  # torch threads; 1 is fastest for these small models on a shared CPU


@dataclass
class PretrainLog:
    """One epoch of pre-training."""

    epoch: int
    train_loss: float
    train_room_accuracy: float
    val_room_accuracy: float
    val_object_f1: float
    seconds: float


@dataclass
class PretrainResult:
    """The pre-trained, frozen encoder and its training log."""

    encoder: FrozenVisualEncoder
    log: list[PretrainLog]
    views: int


def _pretrain_loss(
    net: RoomObjectCNN, images: torch.Tensor, room: torch.Tensor, objects: torch.Tensor, depth: torch.Tensor, cfg: PretrainConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    room_logits, obj_logits, depth_pred = net.predict(images)
    room_loss = F.cross_entropy(room_logits, room, ignore_index=NO_ROOM)
    obj_loss = F.binary_cross_entropy_with_logits(obj_logits, objects)
    depth_loss = F.mse_loss(depth_pred, depth)
    return cfg.room_weight * room_loss + cfg.object_weight * obj_loss + cfg.depth_weight * depth_loss, room_logits


def pretrain_visual_encoder(scenes: Sequence[Scene], config: PretrainConfig | None = None) -> PretrainResult:
    """Pre-train :class:`RoomObjectCNN` on views of ``scenes`` (the training houses) and freeze it.

    Loss per batch: ``room_weight * CE(room type) + object_weight * BCE(object presence) +
    depth_weight * MSE(free-space profile)`` (views of no room are left out of the CE); with
    ``room_weight = 0`` the logged room accuracies are NaN (the room head is untrained). Adam, ``epochs`` passes; the last ``val_fraction`` of the shuffled
    views is held out for the logged accuracy and object F1.
    """
    cfg = config or PretrainConfig()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    views = render_training_views(
        scenes, cfg.views_per_scene, cfg.encoder, seed=cfg.seed, min_object_pixels=cfg.min_object_pixels
    )
    n = len(views.room)
    order = np.random.default_rng(cfg.seed).permutation(n)
    n_val = int(round(cfg.val_fraction * n))
    val_idx, train_idx = order[:n_val], order[n_val:]
    images = images_to_tensor(views.rgb)
    room = torch.from_numpy(views.room)
    objects = torch.from_numpy(views.objects.astype(np.float32))
    depth = torch.from_numpy(views.depth_profile)
    net = RoomObjectCNN(cfg.encoder)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    log: list[PretrainLog] = []
    for epoch in range(cfg.epochs):
        t0 = time.perf_counter()
        net.train()
        perm = torch.from_numpy(train_idx)[torch.randperm(len(train_idx), generator=gen)]
        total, correct, counted, batches = 0.0, 0, 0, 0
        for k in range(0, len(perm), cfg.batch_size):
            idx = perm[k : k + cfg.batch_size]
            loss, logits = _pretrain_loss(net, images[idx], room[idx], objects[idx], depth[idx], cfg)
            opt.zero_grad()
            loss.backward()
            opt.step()
            known = room[idx] != NO_ROOM
            correct += int((logits.argmax(1)[known] == room[idx][known]).sum())
            counted += int(known.sum())
            total += loss.item()
            batches += 1
        val_acc, val_f1 = _evaluate_views(net, images[val_idx], room[val_idx], objects[val_idx]) if n_val else (math.nan, math.nan)
        train_acc = correct / max(counted, 1)
        if cfg.room_weight == 0:
            train_acc = val_acc = math.nan
        log.append(PretrainLog(epoch, total / max(batches, 1), train_acc, val_acc, val_f1, time.perf_counter() - t0))
    return PretrainResult(FrozenVisualEncoder(net), log, n)


@torch.no_grad()
def _evaluate_views(net: RoomObjectCNN, images: torch.Tensor, room: torch.Tensor, objects: torch.Tensor) -> tuple[float, float]:
    net.eval()
    room_logits, obj_logits, _ = net.predict(images)
    known = room != NO_ROOM
    acc = float((room_logits.argmax(1)[known] == room[known]).float().mean()) if known.any() else math.nan
    pred = obj_logits > 0
    truth = objects > 0.5
    tp = float((pred & truth).sum())
    f1 = 2 * tp / max(float(pred.sum() + truth.sum()), 1.0)
    return acc, f1


class FrozenVisualEncoder:
    """An encoder in evaluation mode with its parameters frozen: numpy images in, features out."""

    def __init__(self, module: nn.Module, batch_size: int = 512) -> None:
        self.module = module.eval()
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.out_dim = int(module.out_dim)  # type: ignore[arg-type]
        self.batch_size = batch_size

    @torch.no_grad()
    def encode(self, rgb: np.ndarray) -> np.ndarray:
        """``(..., H, W, 3)`` uint8 -> ``(..., out_dim)`` float32 features."""
        arr = np.asarray(rgb)
        flat = arr.reshape(-1, *arr.shape[-3:])
        out = np.empty((len(flat), self.out_dim), dtype=np.float32)
        for k in range(0, len(flat), self.batch_size):
            out[k : k + self.batch_size] = self.module(images_to_tensor(flat[k : k + self.batch_size])).numpy()
        return out.reshape(*arr.shape[:-3], self.out_dim)

    def state_dict(self) -> dict[str, Any]:
        return self.module.state_dict()


@dataclass
class PanoramaObservation:
    """Features of B panoramas, with the training labels when they were asked for."""

    features: np.ndarray  # (B, V, D) float32: left, front, right
    view_rooms: np.ndarray  # (B, V) room type each view faces (semantic labels, training only)
    current_room: np.ndarray  # (B,) room type the agent stands in (semantic label, training only)
    target_room: np.ndarray | None = None  # (B,) the target_room observation


class PanoramaFeaturizer:
    """Per-view features of the RoomNav panorama sensor's images (left, front, right at 90 degrees).

    :meth:`features` encodes ``panorama_rgb`` (``(..., V, H, W, 3)`` uint8) with the frozen
    encoder and, with ``depth_bins``, appends each view's free-space profile from
    ``panorama_depth``; :meth:`sensor` is the camera those images must come from (the task's
    ``RoomNavConfig.panorama``). With ``cache=True`` features are kept per distinct view image
    (a hash of its pixels; at most ``max_cache`` views) -- the same image always gives the same
    features, so this is exact. :meth:`labels` renders the ground-truth semantic labels of the
    same views, for training targets only; :meth:`observe` renders the sensor at given poses
    (what the task's sensor returns there) and encodes it.
    """

    VIEWS = 3

    def __init__(
        self,
        encoder: FrozenVisualEncoder,
        config: VisualEncoderConfig | None = None,
        *,
        cache: bool = True,
        depth_bins: int = 0,
        max_cache: int = 200_000,
    ) -> None:
        self.encoder = encoder
        self.config = config or VisualEncoderConfig()
        self.depth_bins = int(depth_bins)
        self.cache_enabled = cache
        self.max_cache = int(max_cache)
        self._label_renderers: dict[str, Renderer] = {}
        self._sensor_renderers: dict[str, Renderer] = {}
        self._index: dict[bytes, int] = {}
        self._store = np.zeros((0, self.encoder.out_dim), dtype=np.float32)
        self.hits = 0
        self.misses = 0

    @property
    def dim(self) -> int:
        """Features per view: the encoder's, then ``depth_bins`` free-space values."""
        return self.encoder.out_dim + self.depth_bins

    def __len__(self) -> int:
        return len(self._index)

    def sensor(self) -> PanoramaSensorConfig:
        """The panorama sensor this featurizer reads: its encoder's view size, field of view and
        camera height, three views, and depth when it appends free-space profiles."""
        c = self.config
        return PanoramaSensorConfig(views=self.VIEWS, width=c.resolution, height=c.resolution, hfov_deg=c.hfov_deg,
                                    camera_height=c.camera_height, depth=self.depth_bins > 0)  # fmt: skip

    def encode_views(self, rgb: np.ndarray) -> np.ndarray:
        """``(N, H, W, 3)`` uint8 views -> ``(N, out_dim)`` encoder features (cached per image)."""
        views = np.ascontiguousarray(rgb)
        n = len(views)
        if not self.cache_enabled:
            self.misses += n
            return self.encoder.encode(views)
        keys = [hashlib.blake2b(v.tobytes(), digest_size=16).digest() for v in views]
        rows = np.array([self._index.get(k, -1) for k in keys], dtype=np.int64)
        miss = np.flatnonzero(rows < 0)
        out = np.empty((n, self.encoder.out_dim), dtype=np.float32)
        if len(miss):
            # Distinct missing images only (a view repeated in the batch is encoded once).
            first: dict[bytes, int] = {}
            for i in miss:
                first.setdefault(keys[i], int(i))
            uniq = np.fromiter(first.values(), dtype=np.int64)
            enc = self.encoder.encode(views[uniq])
            fresh = dict(zip(first, enc))
            for i in miss:
                out[i] = fresh[keys[i]]
            room = self.max_cache - len(self._index)
            if room > 0:
                keep = list(first)[:room]
                start = len(self._index)
                need = start + len(keep)
                if need > len(self._store):
                    grown = np.zeros((max(need, 2 * len(self._store), 1024), self.encoder.out_dim), dtype=np.float32)
                    grown[:start] = self._store[:start]
                    self._store = grown
                for j, k in enumerate(keep):
                    self._index[k] = start + j
                    self._store[start + j] = fresh[k]
        hit = rows >= 0
        out[hit] = self._store[rows[hit]]
        self.hits += int(hit.sum())
        self.misses += int(len(miss))
        return out

    def features(self, panorama_rgb: np.ndarray, panorama_depth: np.ndarray | None = None) -> np.ndarray:
        """Per-view features ``(..., V, dim)`` float32 of sensor images ``(..., V, H, W, 3)``
        (and ``(..., V, H, W[, 1])`` depth when ``depth_bins > 0``)."""
        rgb = np.asarray(panorama_rgb)
        lead = rgb.shape[:-3]
        feats = self.encode_views(rgb.reshape(-1, *rgb.shape[-3:])).reshape(*lead, self.encoder.out_dim)
        if self.depth_bins:
            if panorama_depth is None:
                raise OptionError("panorama_depth", f"this featurizer appends {self.depth_bins} depth strips per view; observe panorama_depth (PanoramaSensorConfig(depth=True))")
            d = np.asarray(panorama_depth, dtype=np.float32)
            if d.ndim == rgb.ndim:  # (..., H, W, 1)
                d = d[..., 0]
            prof = depth_profile(d.reshape(-1, *d.shape[-2:]), self.depth_bins).reshape(*lead, self.depth_bins)
            feats = np.concatenate([feats, prof.astype(np.float32)], axis=-1)
        return feats.astype(np.float32, copy=False)

    def observation_features(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        """:meth:`features` of a RoomNav observation dict (``panorama_rgb``, ``panorama_depth``)."""
        if "panorama_rgb" not in observations:
            raise OptionError("observations", "no 'panorama_rgb': run the RoomNav task with RoomNavConfig(panorama=featurizer.sensor())")
        return self.features(observations["panorama_rgb"], observations.get("panorama_depth"))

    def labels(self, scene: Scene, positions: np.ndarray, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth labels of the sensor's views at the given poses (training targets only):
        ``(B, V)`` room type each view faces (:func:`view_room_types`) and ``(B,)`` room type
        the agent stands in (:func:`current_room_types`)."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        if scene.id not in self._label_renderers:
            self._label_renderers[scene.id] = Renderer(scene, render_config(self.config, ("semantic_room",)))
        sem = self._label_renderers[scene.id].render_panorama(pos, np.asarray(headings, dtype=float).reshape(-1), self.VIEWS)
        return view_room_types(sem["semantic_room"]), current_room_types(scene, pos)

    def render_sensor(self, scene: Scene, positions: np.ndarray, headings: np.ndarray) -> dict[str, np.ndarray]:
        """What the task's panorama sensor (:meth:`sensor`) observes at these poses."""
        from lingonav.sim.sensors import observe

        cam = self.sensor()
        if scene.id not in self._sensor_renderers:
            self._sensor_renderers[scene.id] = Renderer(scene, cam.render_config())
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        return observe(self._sensor_renderers[scene.id], pos, np.asarray(headings, dtype=float).reshape(-1), None, cam.suite())

    def observe(self, scene: Scene, positions: np.ndarray, headings: np.ndarray) -> PanoramaObservation:
        """Features (of the sensor rendered at ``positions`` ``(B, 2)``, ``headings`` ``(B,)``) and labels."""
        obs = self.render_sensor(scene, positions, headings)
        rooms, current = self.labels(scene, positions, headings)
        return PanoramaObservation(self.observation_features(obs), rooms, current)

    def observe_many(
        self, scenes: Mapping[str, Scene], scene_ids: Sequence[str], positions: np.ndarray, headings: np.ndarray
    ) -> PanoramaObservation:
        """:meth:`observe` for poses in several scenes (``scene_ids[i]`` is pose i's scene)."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        hd = np.asarray(headings, dtype=float).reshape(-1)
        feats = np.zeros((len(pos), self.VIEWS, self.dim), dtype=np.float32)
        rooms = np.full((len(pos), self.VIEWS), NO_ROOM, dtype=np.int64)
        current = np.full(len(pos), NO_ROOM, dtype=np.int64)
        ids = np.asarray(scene_ids, dtype=object)
        for sid in sorted(set(scene_ids)):
            idx = np.flatnonzero(ids == sid)
            o = self.observe(scenes[sid], pos[idx], hd[idx])
            feats[idx], rooms[idx], current[idx] = o.features, o.view_rooms, o.current_room
        return PanoramaObservation(feats, rooms, current)
