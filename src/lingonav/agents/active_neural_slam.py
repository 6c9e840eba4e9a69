"""Active Neural SLAM (Chaplot, Gandhi, Gupta, Gupta & Salakhutdinov, "Learning to explore using
Active Neural SLAM", ICLR 2020), CPU-sized, on depth.

:class:`ActiveNeuralSLAMAgent` is **not privileged**: it sees ``depth`` and the first
``pointgoal`` reading (PointNav) only, like
:class:`~lingonav.agents.classical.EstimatedPoseClassicalAgent`. Its odometry is its own:
the nominal motion of the action it executed (the task declares no odometry sensor, and
``pointgoal`` after the start would be a GPS+compass reading of the true pose, which it never
reads). Four modules, one each:

1. **Neural mapper** (:class:`NeuralMapper`): the egocentric top-down patch of ``(V, 2V)``
   cells (``V = vision_range / resolution``: rows ``0..V`` metres ahead, columns ``-V..V``
   to the side; the agent at the bottom centre) of two channels, *obstacle* and *explored*
   probabilities. Its input is the fixed geometric projection of the depth image
   (:func:`ego_projection`: per cell, the log-counts of depth points at obstacle height and at
   floor height, and whether a free-space ray of some image column crosses it), refined by a
   small U-Net (as the mappers of "Occupancy Anticipation", Ramakrishnan et al., ECCV 2020,
   which start from the depth projection; the paper's mapper reads RGB: we read depth, RGB is
   not used). **Training-time privilege, as in the paper**: the targets
   (:func:`ego_ground_truth`) come from the scene grid at the true pose (what a perfect sensor
   would see within ``vision_range``: the coverage measure's visibility,
   :func:`lingonav.agents.exploration.mark_visible`); binary cross-entropy on both channels.
   At test time nothing but the depth image goes in.
2. **Pose estimator** (:class:`PoseEstimator`): the correction of the nominal motion from two
   consecutive patches, the previous one warped into the current frame by the nominal motion
   (:func:`warp_patch`), as the paper's pose estimator corrects its sensor pose. Trained
   (training-time privilege: the true motion) on consecutive views of random walks in the
   training houses under the task's actuation noise. ``pose_source`` chooses what the agent
   uses: ``"learned"``, ``"scan_match"`` (the classical agent's correlative scan matcher,
   :func:`lingonav.agents.classical.match_scan`, with its Manhattan heading cue, on its own
   geometric map) or ``"dead_reckoning"``; :func:`train_active_neural_slam` with
   ``pose_source="auto"`` keeps the learned one only when it beats dead reckoning measurably
   on held-out noisy pairs (both the per-step translation and heading errors lower by at least
   ``pose_min_gain``, paired cluster-bootstrap interval below 0), and the scan matcher
   otherwise, and reports which.
3. **Global policy** (:class:`GlobalPolicy`): a small fully convolutional network over the
   agent-centred, downsampled global map (``global_window`` cells of ``global_cell`` metres:
   obstacle, explored and visited channels) choosing a long-term goal, one of the
   ``(global_window / 4)^2`` cells of 4 x 4 input cells, every ``global_every`` steps (sooner
   when the goal is reached or cannot be approached); trained with PPO (:func:`train_global_policy`,
   clipped surrogate, GAE; Schulman et al. 2017) on the paper's reward, the increase of explored
   area (m^2, times ``reward_scale``). **CPU-sized deviation**: it trains on ground-truth maps of
   the training houses with the low-level execution simulated (the path on the true
   traversability, one step per 30-degree turn and per 0.25 m, visibility after every step),
   not in the renderer; at test time it reads the agent's own estimated map. For PointNav the
   long-term goal is the point goal, known from the start (the paper's transfer).
4. **Local policy**: analytic (:func:`lingonav.agents.exploration.plan_path`, A* on the
   inflated estimated map, unexplored cells free as in the paper's planner, then
   :func:`~lingonav.agents.exploration.steer`).

Global map: a grid of ``map_size_m`` (grown to hold a PointNav goal) in the episode frame,
turned so that the first view's walls run along the grid (as the classical agent). Each step
the patch is registered at the estimated pose (every map cell in its footprint samples the
patch): explored where the explored probability exceeds 1/2, obstacle log-odds plus
``map_gain * logit(p_obstacle)`` there (clamped to ``[log_odds_min, log_odds_max]``); the
cells under the agent are free; a FORWARD whose estimated motion is under 5 cm (a bump, seen
by the learned or scan-matched pose) marks the cells just ahead as obstacles (the paper's
collision map).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

from lingonav.agents.exploration import (
    CoverageConfig,
    compose,
    ego_to_world,
    inflate,
    mark_visible,
    nominal_motion,
    open_disc,
    plan_path,
    relative_motion,
    scene_blocking,
    steer,
    world_to_ego,
    wrap_angle,
)
from lingonav.sim.grid_sim import GridAction
from lingonav.world.scene import Scene

try:  # torch is an optional dependency of lingonav; the agent needs it
    import torch
    from torch import nn
    from torch.nn import functional as F
except ImportError:  # pragma: no cover
    torch = None  # type: ignore[assignment]
    nn = None  # type: ignore[assignment]
    F = None  # type: ignore[assignment]

POSE_SOURCES = ("learned", "scan_match", "dead_reckoning", "auto")
_MOVES = (int(GridAction.FORWARD), int(GridAction.TURN_LEFT), int(GridAction.TURN_RIGHT))


@dataclass
class ANSConfig:
    """Hyperparameters of Active Neural SLAM (see the module docstring), every one used.

    Body and camera (the agent's own calibration, not read from the batch):
        agent_radius: metres (the planner's clearance).
        forward_step: metres of a nominal FORWARD.
        turn_angle_deg: degrees of a nominal turn.
        hfov_deg: horizontal field of view of the depth camera.
        camera_height: metres above the floor.
        pointgoal_convention: sign convention of the ``pointgoal`` bearing (``"lingonav"`` / ``"habitat"``).

    Egocentric patch and projection:
        resolution: metres per cell of the patch and of the global map.
        vision_range: metres ahead the patch reaches (``V = vision_range / resolution`` rows, ``2V`` columns).
        min_depth: depth readings at or below this are no return (Redwood's 0).
        max_depth: depth readings at or beyond this are ignored (metres).
        min_height: points lower than this (metres) are floor.
        max_height: points higher than this are above the robot and ignored.

    Neural mapper:
        mapper_width: channels of the U-Net's first stage (then 2x).
        mapper_epochs: passes over the training views.
        mapper_batch: views per optimiser step.
        mapper_lr: Adam learning rate.
        mapper_obstacle_weight: weight of the obstacle cells in the loss (they are ~1% of the cells).

    Training data (random walks in the training houses, both noise settings):
        collect_slots: parallel walks per noise setting.
        collect_steps: steps of every walk per noise setting (views = 2 x slots x steps).
        collect_episode_steps: a walk restarts from a new episode start after this many steps.
        walk_forward_prob: probability of FORWARD per step of a walk (the turns share the rest).
        heldout_slots: walks per noise setting in the held-out (evaluation) houses, for the reports.
        heldout_steps: steps of each held-out walk.

    Pose estimator:
        pose_source: ``"learned"``, ``"scan_match"``, ``"dead_reckoning"`` or ``"auto"`` (training decides).
        pose_width: channels of its first convolution.
        pose_epochs: passes over the training pairs.
        pose_batch: pairs per optimiser step.
        pose_lr: Adam learning rate.
        pose_min_gain: ``"auto"`` keeps the learned estimator only when it cuts dead reckoning's mean
            per-step translation and heading errors on held-out noisy pairs by at least this
            fraction each (and the paired interval of each difference lies below 0).
        pose_scale_m: metres that the network's translation outputs are scaled by.
        pose_scale_rad: radians that its rotation output is scaled by.
        bump_m: a FORWARD whose estimated motion is shorter than this is a bump.

    Global map and planner:
        map_size_m: side of the square global map (metres; grown for a far PointNav goal).
        map_margin_m: margin around the start and a PointNav goal when the map must grow.
        map_gain: weight of ``logit(p_obstacle)`` per registered view.
        log_odds_min: lower clamp of the obstacle log-odds.
        log_odds_max: upper clamp.
        plan_slack: metres added to the blocked radius around obstacles (< 0 tolerates thick walls).
        margin: metres beyond the blocked radius where a cell costs more.
        penalty: extra cost per metre at the blocked radius (falling to 0 at ``margin``).
        lookahead: metres along the path the steering aims at.
        stop_radius: PointNav: STOP when the estimated position is this close to the goal.
        align_map: turn the map so that the first view's walls run along the grid.

    Global policy (PPO on the coverage reward):
        global_every: low-level steps per long-term goal.
        global_reach_m: a long-term goal this close counts as reached (a new one is chosen).
        global_cell: metres per cell of the policy's input.
        global_window: input cells per side (agent-centred; a multiple of 4: the goal grid is window / 4).
        global_width: channels of the policy network.
        global_sample: sample the long-term goal (else the most likely one).
        episode_steps: low-level steps of a training exploration episode (the evaluation's budget).
        ppo_updates: PPO updates.
        ppo_envs: parallel training episodes.
        ppo_rollout: macro steps (long-term goals) per environment per update.
        ppo_epochs: optimisation passes per update.
        ppo_minibatches: minibatches per pass.
        ppo_lr: Adam learning rate.
        ppo_gamma: discount per macro step.
        ppo_lambda: GAE lambda.
        ppo_clip: PPO ratio clip.
        ppo_entropy: entropy bonus coefficient.
        ppo_value: value loss coefficient.
        reward_scale: reward per m^2 of newly explored area.

    Run:
        threads: torch threads while training.
        seed: seeds every draw (data, initialisation, minibatches, goal sampling).
    """

    agent_radius: float = 0.18
    forward_step: float = 0.25
    turn_angle_deg: float = 30.0
    hfov_deg: float = 90.0
    camera_height: float = 0.88
    pointgoal_convention: str = "lingonav"
    resolution: float = 0.1
    vision_range: float = 3.2
    min_depth: float = 0.1
    max_depth: float = 9.9
    min_height: float = 0.1
    max_height: float = 1.2
    mapper_width: int = 12
    mapper_epochs: int = 6
    mapper_batch: int = 64
    mapper_lr: float = 2e-3
    mapper_obstacle_weight: float = 4.0
    collect_slots: int = 16
    collect_steps: int = 300
    collect_episode_steps: int = 150
    walk_forward_prob: float = 0.7
    heldout_slots: int = 8
    heldout_steps: int = 80
    pose_source: str = "auto"
    pose_width: int = 16
    pose_epochs: int = 8
    pose_batch: int = 64
    pose_lr: float = 1e-3
    pose_min_gain: float = 0.2
    pose_scale_m: float = 0.1
    pose_scale_rad: float = 0.1
    bump_m: float = 0.05
    map_size_m: float = 32.0
    map_margin_m: float = 4.0
    map_gain: float = 0.5
    log_odds_min: float = -3.0
    log_odds_max: float = 3.0
    plan_slack: float = -0.05
    margin: float = 0.3  # wider than the classical agent's 0.2: the neural map's walls are thin; chosen on training-house episodes
    penalty: float = 6.0
    lookahead: float = 0.5
    stop_radius: float = 0.2
    align_map: bool = True
    global_every: int = 25
    global_reach_m: float = 0.5
    global_cell: float = 0.5
    global_window: int = 48
    global_width: int = 16
    global_sample: bool = True
    episode_steps: int = 500
    ppo_updates: int = 100
    ppo_envs: int = 8
    ppo_rollout: int = 16
    ppo_epochs: int = 3
    ppo_minibatches: int = 2
    ppo_lr: float = 1e-3
    ppo_gamma: float = 0.95
    ppo_lambda: float = 0.95
    ppo_clip: float = 0.2
    ppo_entropy: float = 0.01
    ppo_value: float = 0.5
    reward_scale: float = 0.1
    threads: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.pose_source not in POSE_SOURCES:
            raise ValueError(f"pose_source must be one of {', '.join(POSE_SOURCES)}, got {self.pose_source!r}")
        if self.global_window % 4:
            raise ValueError(f"global_window must be a multiple of 4, got {self.global_window}")

    @property
    def patch_rows(self) -> int:
        return int(round(self.vision_range / self.resolution))

    @property
    def goal_grid(self) -> int:
        return self.global_window // 4

    def coverage(self) -> CoverageConfig:
        """The visibility model of the mapper's targets (and of the evaluation)."""
        return CoverageConfig(vision_range=self.vision_range, hfov_deg=self.hfov_deg)


def _need_torch() -> None:
    if torch is None:  # pragma: no cover
        raise ImportError("Active Neural SLAM needs PyTorch: pip install 'lingonav[learn]'")


# --- egocentric geometry ----------------------------------------------------------------
def _patch_centres(cfg: ANSConfig) -> tuple[np.ndarray, np.ndarray]:
    """Agent-frame (forward, right) of the centres of the patch's cells, each ``(V, 2V)``."""
    v = cfg.patch_rows
    f = (np.arange(v) + 0.5) * cfg.resolution
    r = (np.arange(2 * v) - v + 0.5) * cfg.resolution
    return np.broadcast_to(f[:, None], (v, 2 * v)), np.broadcast_to(r[None, :], (v, 2 * v))


def ego_projection(depth: np.ndarray, cfg: ANSConfig) -> np.ndarray:
    """The geometric projection of one z-depth image ``(H, W)`` onto the patch: ``(3, V, 2V)``
    float32 of ``log1p(obstacle points) / 3``, ``log1p(floor points) / 3`` and free-space rays
    (1 where the ray of an image column passes before its nearest obstacle point, up to
    ``vision_range``; pinhole camera of ``hfov_deg`` at ``camera_height``, level)."""
    z = np.asarray(depth, dtype=np.float64)
    if z.ndim == 3:
        z = z[..., 0]
    h, w = z.shape
    v = cfg.patch_rows
    res = cfg.resolution
    t = math.tan(math.radians(cfg.hfov_deg) / 2.0)
    xn = (2.0 * (np.arange(w) + 0.5) / w - 1.0) * t
    yn = (1.0 - 2.0 * (np.arange(h) + 0.5) / h) * t * (h / w)
    valid = (z > cfg.min_depth) & (z < cfg.max_depth)
    right = xn[None, :] * z
    height = cfg.camera_height + yn[:, None] * z
    obst = valid & (height > cfg.min_height) & (height < cfg.max_height)
    floor = valid & (height <= cfg.min_height)
    i = np.floor(z / res).astype(np.int64)
    j = np.floor(right / res).astype(np.int64) + v
    inside = (i >= 0) & (i < v) & (j >= 0) & (j < 2 * v)
    flat = i * (2 * v) + j
    n = v * 2 * v
    c_obs = np.bincount(flat[obst & inside], minlength=n).astype(np.float32)
    c_floor = np.bincount(flat[floor & inside], minlength=n).astype(np.float32)
    # Free space: along each column's ray up to half a cell short of its nearest obstacle point.
    rng = np.where(obst, z * np.sqrt(1.0 + xn[None, :] ** 2), np.inf).min(axis=0)
    stop = np.minimum(rng - 0.5 * res, cfg.vision_range)
    s = (np.arange(int(math.ceil(cfg.vision_range / (0.5 * res)))) + 0.5) * 0.5 * res
    ang = np.arctan(xn)
    use = s[None, :] < stop[:, None]
    fx = (s[None, :] * np.cos(ang)[:, None])[use]
    rx = (s[None, :] * np.sin(ang)[:, None])[use]
    fi = np.floor(fx / res).astype(np.int64)
    fj = np.floor(rx / res).astype(np.int64) + v
    ok = (fi >= 0) & (fi < v) & (fj >= 0) & (fj < 2 * v)
    free = np.zeros(n, dtype=np.float32)
    free[fi[ok] * (2 * v) + fj[ok]] = 1.0
    out = np.stack([np.log1p(c_obs) / 3.0, np.log1p(c_floor) / 3.0, free]).reshape(3, v, 2 * v)
    return out.astype(np.float32)


def geometric_patch(projection: np.ndarray) -> np.ndarray:
    """The mapper's baseline without learning: ``(2, V, 2V)`` obstacle = any obstacle point,
    explored = any point or free ray."""
    p = np.asarray(projection)
    obstacle = p[0] > 0
    return np.stack([obstacle, obstacle | (p[1] > 0) | (p[2] > 0)]).astype(np.float32)


def ego_ground_truth(scene: Scene, pose: Sequence[float], cfg: ANSConfig) -> np.ndarray:
    """The mapper's target at the true ``pose`` (world x, y, heading): ``(2, V, 2V)`` bool of
    obstacle (seen and not free) and explored (seen within ``vision_range`` in the field of
    view, :func:`~lingonav.agents.exploration.mark_visible`). Training-time privilege."""
    blk = scene_blocking(scene)
    seen = mark_visible(blk, scene.origin, scene.resolution, pose, cfg.coverage())
    f, r = _patch_centres(cfg)
    x, y = ego_to_world(f, r, pose)
    rr, cc = scene.world_to_cell(x, y)
    inside = scene.in_bounds(rr, cc)
    rr, cc = np.where(inside, rr, 0), np.where(inside, cc, 0)
    explored = inside & seen[rr, cc]
    return np.stack([explored & blk[rr, cc], explored])


def warp_patch(patch: np.ndarray, motion: Sequence[float], cfg: ANSConfig) -> np.ndarray:
    """``patch`` (``(C, V, 2V)``, seen from the previous pose) resampled into the frame of the
    pose that ``motion = (forward, right, turn)`` leads to (bilinear; 0 outside)."""
    f1, r1 = _patch_centres(cfg)
    # The current pose in the previous frame, then the current cells' centres in the previous frame.
    cur = compose((0.0, 0.0, 0.0), motion)
    x, y = ego_to_world(f1, r1, cur)
    f0, r0 = world_to_ego(x, y, (0.0, 0.0, 0.0))
    v = cfg.patch_rows
    coords = np.stack([f0 / cfg.resolution - 0.5, r0 / cfg.resolution + v - 0.5])
    p = np.asarray(patch, dtype=np.float32)
    return np.stack([ndimage.map_coordinates(ch, coords, order=1, cval=0.0) for ch in p]).astype(np.float32)


# --- networks ---------------------------------------------------------------------------
if nn is not None:

    class NeuralMapper(nn.Module):
        """Projection ``(B, 3, V, 2V)`` -> obstacle and explored logits ``(B, 2, V, 2V)``: a
        two-level U-Net plus a 1x1 shortcut from the projection to the logits, initialised to
        the geometric projection (logit +2 where it sees an obstacle point, resp. anything), so
        that training refines the projection rather than learning it from nothing."""

        def __init__(self, width: int = 12) -> None:
            super().__init__()
            c = int(width)

            def block(a: int, b: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
                return nn.Sequential(nn.Conv2d(a, b, 3, stride, padding=dilation, dilation=dilation), nn.ReLU(inplace=True))

            self.enc1 = block(3, c)
            self.enc2 = nn.Sequential(block(c, 2 * c, 2), block(2 * c, 2 * c))
            self.enc3 = nn.Sequential(block(2 * c, 2 * c, 2), block(2 * c, 2 * c, dilation=2))
            self.dec2 = block(4 * c, 2 * c)
            self.dec1 = nn.Sequential(nn.Conv2d(3 * c, c, 1), nn.ReLU(inplace=True))
            self.head = nn.Conv2d(c, 2, 3, padding=1)
            self.shortcut = nn.Conv2d(3, 2, 1)
            with torch.no_grad():  # start at the geometric projection: obstacle where points are, explored where anything is
                self.shortcut.weight.copy_(torch.tensor([[4.0, 0.0, 0.0], [4.0, 4.0, 4.0]]).view(2, 3, 1, 1))
                self.shortcut.bias.copy_(torch.tensor([-2.0, -2.0]))
                self.head.weight.mul_(0.1)
                self.head.bias.zero_()

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            e1 = self.enc1(x)
            e2 = self.enc2(e1)
            e3 = self.enc3(e2)
            d2 = self.dec2(torch.cat([F.interpolate(e3, size=e2.shape[-2:], mode="nearest"), e2], 1))
            d1 = self.dec1(torch.cat([F.interpolate(d2, size=e1.shape[-2:], mode="nearest"), e1], 1))
            return self.head(d1) + self.shortcut(x)

    class PoseEstimator(nn.Module):
        """Warped previous and current patches ``(B, 4, V, 2V)`` and the action (one-hot of
        FORWARD / LEFT / RIGHT) -> the scaled correction of the nominal motion ``(B, 3)``."""

        def __init__(self, width: int = 16, rows: int = 32) -> None:
            super().__init__()
            c = int(width)
            self.conv = nn.Sequential(
                nn.Conv2d(4, c, 5, 2, 2), nn.ReLU(inplace=True),
                nn.Conv2d(c, 2 * c, 3, 2, 1), nn.ReLU(inplace=True),
                nn.Conv2d(2 * c, 2 * c, 3, 2, 1), nn.ReLU(inplace=True),
            )  # fmt: skip
            with torch.no_grad():
                n = self.conv(torch.zeros(1, 4, rows, 2 * rows)).numel()
            self.fc = nn.Sequential(nn.Linear(n + 3, 128), nn.ReLU(inplace=True), nn.Linear(128, 3))

        def forward(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
            h = self.conv(x).flatten(1)
            return self.fc(torch.cat([h, action], 1))

    class GlobalPolicy(nn.Module):
        """Map crop ``(B, 3, W, W)`` -> long-term-goal logits ``(B, (W/4)^2)`` and a value ``(B,)``:
        fully convolutional, so a goal's logit is computed from the map around it."""

        def __init__(self, width: int = 32) -> None:
            super().__init__()
            c = int(width)
            self.body = nn.Sequential(
                nn.Conv2d(3, c // 2, 4, 2, 1), nn.ReLU(inplace=True),
                nn.Conv2d(c // 2, c, 3, 2, 1), nn.ReLU(inplace=True),
                nn.Conv2d(c, c, 3, 1, 1), nn.ReLU(inplace=True),
                nn.Conv2d(c, c, 3, 1, 2, dilation=2), nn.ReLU(inplace=True),
            )  # fmt: skip
            self.logit = nn.Conv2d(c, 1, 1)
            self.value = nn.Sequential(nn.Linear(2 * c, c), nn.ReLU(inplace=True), nn.Linear(c, 1))

        def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            h = self.body(x)
            logits = self.logit(h).flatten(1)
            pooled = torch.cat([h.mean((2, 3)), h.amax((2, 3))], 1)
            return logits, self.value(pooled).squeeze(1)

else:  # pragma: no cover
    NeuralMapper = PoseEstimator = GlobalPolicy = None  # type: ignore[assignment,misc]


def _action_onehot(actions: np.ndarray) -> np.ndarray:
    a = np.asarray(actions, dtype=np.int64)
    return np.stack([a == m for m in _MOVES], axis=1).astype(np.float32)


# --- the global policy's input ----------------------------------------------------------
def _crop(grid: np.ndarray, r0: int, c0: int, n: int) -> np.ndarray:
    """``grid[r0:r0+n, c0:c0+n]`` with zeros outside."""
    out = np.zeros((n, n), dtype=np.float32)
    h, w = grid.shape
    a0, a1, b0, b1 = max(0, r0), min(h, r0 + n), max(0, c0), min(w, c0 + n)
    if a0 < a1 and b0 < b1:
        out[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] = grid[a0:a1, b0:b1]
    return out


def policy_input(
    obstacle: np.ndarray, explored: np.ndarray, visited: np.ndarray, origin: tuple[float, float], resolution: float,
    agent_xy: Sequence[float], cfg: ANSConfig,
) -> np.ndarray:
    """The global policy's input ``(3, W, W)``: the agent-centred window of ``W = global_window``
    cells of ``global_cell`` metres over a map of ``resolution``: obstacle (any), explored (fraction),
    visited (any), in the map's axes (rows = +y)."""
    k = max(1, int(round(cfg.global_cell / resolution)))
    n = cfg.global_window * k
    ac = int(math.floor((agent_xy[0] - origin[0]) / resolution))
    ar = int(math.floor((agent_xy[1] - origin[1]) / resolution))
    r0, c0 = ar - n // 2, ac - n // 2
    wg = cfg.global_window
    out = np.empty((3, wg, wg), dtype=np.float32)
    for ch, (grid, how) in enumerate(((obstacle, "max"), (explored, "mean"), (visited, "max"))):
        block = _crop(np.asarray(grid, dtype=np.float32), r0, c0, n).reshape(wg, k, wg, k)
        out[ch] = block.max(axis=(1, 3)) if how == "max" else block.mean(axis=(1, 3))
    return out


def goal_of_action(action: int, agent_xy: Sequence[float], cfg: ANSConfig) -> tuple[float, float]:
    """World (map-frame) point of long-term goal ``action``: the centre of cell ``(action // G,
    action % G)`` of the ``G x G`` partition of the agent-centred window (rows = +y)."""
    g = cfg.goal_grid
    span = cfg.global_window * cfg.global_cell / g
    half = cfg.global_window * cfg.global_cell / 2.0
    gi, gj = divmod(int(action), g)
    return float(agent_xy[0] + (gj + 0.5) * span - half), float(agent_xy[1] + (gi + 0.5) * span - half)


# --- training data ------------------------------------------------------------------------
@dataclass
class Views:
    """Views of random walks: projections, targets, true poses, the action taken after each
    view, and ``next`` (index of the following view of the same walk, -1 at a walk's end)."""

    projection: np.ndarray  # (N, 3, V, 2V) float16
    target: np.ndarray  # (N, 2, V, 2V) bool
    pose: np.ndarray  # (N, 3) world
    action: np.ndarray  # (N,) int64
    next: np.ndarray  # (N,) int64
    scene: np.ndarray  # (N,) object: scene id
    walk: np.ndarray  # (N,) int64: walk id (a cluster for intervals)
    noise: np.ndarray  # (N,) object: noise preset

    def __len__(self) -> int:
        return len(self.pose)

    @staticmethod
    def concat(parts: Sequence[Views]) -> Views:
        off = 0
        walk_off = 0
        nexts, walks = [], []
        for p in parts:
            nexts.append(np.where(p.next >= 0, p.next + off, -1))
            walks.append(p.walk + walk_off)
            off += len(p)
            walk_off += int(p.walk.max()) + 1 if len(p) else 0
        return Views(
            np.concatenate([p.projection for p in parts]), np.concatenate([p.target for p in parts]),
            np.concatenate([p.pose for p in parts]), np.concatenate([p.action for p in parts]),
            np.concatenate(nexts), np.concatenate([p.scene for p in parts]), np.concatenate(walks),
            np.concatenate([p.noise for p in parts]),
        )


def collect_views(
    episodes: Sequence[Any], scenes: Mapping[str, Scene], cfg: ANSConfig, *, noise: str, slots: int, steps: int,
    depth_resolution: int, seed: int,
) -> Views:
    """Random walks (FORWARD with probability ``walk_forward_prob``, else a turn) from the starts
    of ``episodes`` on a PointNav batch under the ``noise`` preset, recording each view's depth
    projection, its ground-truth patch and the true pose. **Training-time privilege**: reads the
    simulator's pose and the scene (targets); no agent runs here."""
    from lingonav.tasks.batch import VisualConfig
    from lingonav.tasks.pointnav import PointNavConfig
    from lingonav.tasks.registry import make_batch

    rng = np.random.default_rng(seed)
    order = [episodes[int(i)] for i in rng.permutation(len(episodes))]
    task_cfg = PointNavConfig(noise=noise, max_steps=cfg.collect_episode_steps)
    vis = VisualConfig(sensors=("depth",), width=depth_resolution, height=depth_resolution,
                       hfov_deg=cfg.hfov_deg, camera_height=cfg.camera_height)  # fmt: skip
    b = max(1, min(slots, len(order)))
    batch = make_batch("pointnav", scenes, b, visual=vis, seed=seed, config=task_cfg)
    queue = list(order)
    walk_of = np.zeros(b, dtype=np.int64)
    last = np.full(b, -1, dtype=np.int64)
    n_walks = 0

    def load(slot: int) -> None:
        nonlocal n_walks
        if not queue:
            queue.extend(order)
        batch.load(slot, queue.pop(0))
        walk_of[slot] = n_walks
        last[slot] = -1
        n_walks += 1

    for s in range(b):
        load(s)
    proj, tgt, poses, acts, nxt, sc, walks = [], [], [], [], [], [], []
    turn_p = (1.0 - cfg.walk_forward_prob) / 2.0
    for _ in range(steps):
        obs = batch.observe()
        pos, hd, _ = batch.poses()
        actions = rng.choice(np.array(_MOVES), size=b, p=[cfg.walk_forward_prob, turn_p, turn_p])
        for s in range(b):
            k = len(poses)
            scene = scenes[batch.scene_of[s]]
            pose = (float(pos[s, 0]), float(pos[s, 1]), float(hd[s]))
            proj.append(ego_projection(obs["depth"][s], cfg).astype(np.float16))
            tgt.append(ego_ground_truth(scene, pose, cfg))
            poses.append(pose)
            acts.append(int(actions[s]))
            nxt.append(-1)
            sc.append(scene.id)
            walks.append(int(walk_of[s]))
            if last[s] >= 0:
                nxt[last[s]] = k
            last[s] = k
        _, ended, _ = batch.step(actions)
        for s in np.flatnonzero(ended):
            load(int(s))
    return Views(
        np.stack(proj), np.stack(tgt), np.array(poses), np.array(acts, dtype=np.int64), np.array(nxt, dtype=np.int64),
        np.array(sc, dtype=object), np.array(walks, dtype=np.int64), np.array([noise] * len(poses), dtype=object),
    )


# --- mapper training ----------------------------------------------------------------------
def _mapper_scores(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """Per-cell scores of ``(N, 2, V, 2V)`` 0/1 predictions: three-class accuracy (unexplored /
    free / obstacle), obstacle and explored IoU."""
    p_obs, p_exp = pred[:, 0] > 0.5, pred[:, 1] > 0.5
    t_obs, t_exp = target[:, 0].astype(bool), target[:, 1].astype(bool)
    cls_p = np.where(p_exp, np.where(p_obs, 2, 1), 0)
    cls_t = np.where(t_exp, np.where(t_obs, 2, 1), 0)

    def iou(a: np.ndarray, b: np.ndarray) -> float:
        u = np.count_nonzero(a | b)
        return float(np.count_nonzero(a & b) / u) if u else 1.0

    return {"accuracy": float((cls_p == cls_t).mean()), "obstacle_iou": iou(p_obs & p_exp, t_obs), "explored_iou": iou(p_exp, t_exp)}


def mapper_probabilities(mapper: Any, projection: np.ndarray, batch: int = 256) -> np.ndarray:
    """The mapper's ``(N, 2, V, 2V)`` probabilities of projections ``(N, 3, V, 2V)``."""
    _need_torch()
    out = []
    mapper.eval()
    with torch.no_grad():
        for i in range(0, len(projection), batch):
            x = torch.from_numpy(np.asarray(projection[i : i + batch], dtype=np.float32))
            out.append(torch.sigmoid(mapper(x)).numpy())
    return np.concatenate(out) if out else np.zeros((0, 2, *projection.shape[2:]), np.float32)


def train_mapper(train: Views, heldout: Views | None, cfg: ANSConfig, log: Callable[[str], None] | None = None) -> tuple[Any, dict[str, Any]]:
    """Train :class:`NeuralMapper` (binary cross-entropy on both channels) on ``train``; report
    its held-out scores beside the geometric projection and an all-free map (every cell
    explored and free)."""
    _need_torch()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = NeuralMapper(cfg.mapper_width)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.mapper_lr)
    x_all = train.projection
    y_all = train.target
    pos_weight = torch.tensor([cfg.mapper_obstacle_weight, 1.0]).view(2, 1, 1)
    history = []
    t0 = time.perf_counter()
    for epoch in range(cfg.mapper_epochs):
        model.train()
        order = rng.permutation(len(train))
        total, count = 0.0, 0
        for i in range(0, len(order), cfg.mapper_batch):
            idx = np.sort(order[i : i + cfg.mapper_batch])
            x = torch.from_numpy(x_all[idx].astype(np.float32))
            y = torch.from_numpy(y_all[idx].astype(np.float32))
            loss = F.binary_cross_entropy_with_logits(model(x), y, pos_weight=pos_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
        history.append({"epoch": epoch + 1, "train_bce": total / max(count, 1)})
        if log:
            log(f"mapper epoch {epoch + 1}: train BCE {total / max(count, 1):.4f}")
    report: dict[str, Any] = {
        "parameters": int(sum(p.numel() for p in model.parameters())), "train_views": len(train),
        "history": history, "seconds": round(time.perf_counter() - t0, 1),
        "targets": "ground-truth visibility from the scene at the true pose (training-time privilege)",
    }
    if heldout is not None and len(heldout):
        prob = mapper_probabilities(model, heldout.projection)
        target = heldout.target
        with torch.no_grad():
            bce = float(F.binary_cross_entropy(torch.from_numpy(prob).clamp(1e-6, 1 - 1e-6), torch.from_numpy(target.astype(np.float32))))
        geo = np.stack([geometric_patch(p) for p in heldout.projection.astype(np.float32)])
        free = np.zeros_like(prob)
        free[:, 1] = 1.0
        report["heldout"] = {
            "views": len(heldout), "scenes": sorted(set(heldout.scene.tolist())), "bce": bce,
            "neural": _mapper_scores(prob, target), "geometric_projection": _mapper_scores(geo, target),
            "all_free": _mapper_scores(free, target),
        }
    return model, report


# --- pose estimator -------------------------------------------------------------------------
def pose_pairs(views: Views, probs: np.ndarray, cfg: ANSConfig) -> dict[str, np.ndarray]:
    """Consecutive pairs of ``views`` whose action moves the agent: network inputs (previous
    patch warped by the nominal motion, current patch), actions, nominal and true motions."""
    idx = np.flatnonzero((views.next >= 0) & np.isin(views.action, _MOVES))
    x, nom, true = [], [], []
    for i in idx:
        j = int(views.next[i])
        m0 = nominal_motion(int(views.action[i]), cfg.forward_step, cfg.turn_angle_deg)
        x.append(np.concatenate([warp_patch(probs[i], m0, cfg), probs[j]]))
        nom.append(m0)
        true.append(relative_motion(views.pose[i], views.pose[j]))
    v = cfg.patch_rows
    return {
        "x": np.stack(x).astype(np.float32) if x else np.zeros((0, 4, v, 2 * v), np.float32),
        "action": views.action[idx], "nominal": np.array(nom, dtype=np.float64).reshape(-1, 3),
        "true": np.array(true, dtype=np.float64).reshape(-1, 3), "walk": views.walk[idx],
        "noise": views.noise[idx], "scene": views.scene[idx],
    }


def _pose_scale(cfg: ANSConfig) -> np.ndarray:
    return np.array([cfg.pose_scale_m, cfg.pose_scale_m, cfg.pose_scale_rad])


def predict_motion(model: Any, x: np.ndarray, actions: np.ndarray, nominal: np.ndarray, cfg: ANSConfig) -> np.ndarray:
    """Estimated motions ``(N, 3)``: nominal plus the network's correction."""
    _need_torch()
    model.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(x), 256):
            out.append(model(torch.from_numpy(x[i : i + 256]), torch.from_numpy(_action_onehot(actions[i : i + 256]))).numpy())
    corr = np.concatenate(out).astype(np.float64) if out else np.zeros((0, 3))
    return np.asarray(nominal, dtype=np.float64) + corr * _pose_scale(cfg)


def _motion_errors(est: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    trans = np.hypot(est[:, 0] - true[:, 0], est[:, 1] - true[:, 1])
    head = np.abs((est[:, 2] - true[:, 2] + math.pi) % (2 * math.pi) - math.pi)
    return trans, head


def train_pose_estimator(
    train: dict[str, np.ndarray], heldout: dict[str, np.ndarray] | None, cfg: ANSConfig,
    log: Callable[[str], None] | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Train :class:`PoseEstimator` (smooth L1 on the scaled correction ``true - nominal``);
    report per-step errors of dead reckoning and of the network on held-out pairs, per noise
    preset, with paired differences (network - dead reckoning; cluster bootstrap over walks)."""
    _need_torch()
    from lingonav.metrics.core import paired_difference

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed + 1)
    rng = np.random.default_rng(cfg.seed + 1)
    model = PoseEstimator(cfg.pose_width, cfg.patch_rows)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.pose_lr)
    scale = _pose_scale(cfg)
    y_all = ((train["true"] - train["nominal"]) / scale).astype(np.float32)
    y_all[:, 2] = ((train["true"][:, 2] - train["nominal"][:, 2] + math.pi) % (2 * math.pi) - math.pi) / scale[2]
    a_all = _action_onehot(train["action"])
    history = []
    t0 = time.perf_counter()
    for epoch in range(cfg.pose_epochs):
        model.train()
        order = rng.permutation(len(y_all))
        total, count = 0.0, 0
        for i in range(0, len(order), cfg.pose_batch):
            idx = np.sort(order[i : i + cfg.pose_batch])
            pred = model(torch.from_numpy(train["x"][idx]), torch.from_numpy(a_all[idx]))
            loss = F.smooth_l1_loss(pred, torch.from_numpy(y_all[idx]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
        history.append({"epoch": epoch + 1, "train_loss": total / max(count, 1)})
        if log:
            log(f"pose estimator epoch {epoch + 1}: train loss {total / max(count, 1):.4f}")
    report: dict[str, Any] = {
        "parameters": int(sum(p.numel() for p in model.parameters())), "train_pairs": len(y_all), "history": history,
        "seconds": round(time.perf_counter() - t0, 1),
        "targets": "true motion between consecutive views (training-time privilege)",
    }
    if heldout is not None and len(heldout["true"]):
        est = predict_motion(model, heldout["x"], heldout["action"], heldout["nominal"], cfg)
        report["heldout"] = {}
        for preset in sorted(set(heldout["noise"].tolist())):
            m = heldout["noise"] == preset
            tl, hl = _motion_errors(est[m], heldout["true"][m])
            td, hd = _motion_errors(heldout["nominal"][m], heldout["true"][m])
            walks = heldout["walk"][m]
            row: dict[str, Any] = {
                "pairs": int(m.sum()), "walks": len(set(walks.tolist())),
                "dead_reckoning": {"translation_m": float(td.mean()), "heading_deg": float(np.degrees(hd.mean()))},
                "learned": {"translation_m": float(tl.mean()), "heading_deg": float(np.degrees(hl.mean()))},
            }
            if len(set(walks.tolist())) >= 2:
                dt = paired_difference(tl, td, clusters=walks, seed=cfg.seed)
                dh = paired_difference(np.degrees(hl), np.degrees(hd), clusters=walks, seed=cfg.seed)
                row["difference_translation_m"] = {"mean": dt.mean, "lo": dt.lo, "hi": dt.hi, "method": dt.method}
                row["difference_heading_deg"] = {"mean": dh.mean, "lo": dh.lo, "hi": dh.hi, "method": dh.method}
                gain_t = 1.0 - float(tl.mean()) / max(float(td.mean()), 1e-12)
                gain_h = 1.0 - float(hl.mean()) / max(float(hd.mean()), 1e-12)
                row["relative_gain"] = {"translation": gain_t, "heading": gain_h}
                row["learned_beats_dead_reckoning"] = bool(
                    dt.hi < 0 and dh.hi < 0 and gain_t >= cfg.pose_min_gain and gain_h >= cfg.pose_min_gain)
            report["heldout"][preset] = row
    return model, report


# --- global policy: PPO on ground-truth maps --------------------------------------------------
class MacroExploration:
    """Map-level exploration episodes for training the global policy (**training only**: the
    ground-truth scene; see the module docstring's CPU-sized deviation).

    ``num_envs`` episodes of ``cfg.episode_steps`` low-level steps from random traversable
    starts of ``scenes``; :meth:`step` takes one long-term goal per episode and returns the
    rewards (``reward_scale`` per m^2 newly seen) and which episodes ended (they restart).
    """

    def __init__(self, scenes: Sequence[Scene], cfg: ANSConfig, num_envs: int, seed: int = 0) -> None:
        from lingonav.world.geodesic import traversable_mask

        self.scenes = list(scenes)
        self.cfg = cfg
        self.cov = cfg.coverage()
        self.rng = np.random.default_rng(seed)
        self.trav = [traversable_mask(s, cfg.agent_radius) for s in self.scenes]
        self.cells = [np.argwhere(t) for t in self.trav]
        self.n = int(num_envs)
        self.scene_idx = np.zeros(self.n, dtype=np.int64)
        self.seen: list[np.ndarray] = [np.zeros((1, 1), bool)] * self.n
        self.visited: list[np.ndarray] = [np.zeros((1, 1), bool)] * self.n
        self.pose = np.zeros((self.n, 3))
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.area = np.zeros(self.n)
        self._labels: dict[int, np.ndarray] = {}
        self._nearest: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        for e in range(self.n):
            self.reset(e)

    def reset(self, e: int, scene_index: int | None = None, pose: Sequence[float] | None = None) -> None:
        k = int(self.rng.integers(len(self.scenes))) if scene_index is None else int(scene_index)
        s = self.scenes[k]
        if pose is None:
            r, c = self.cells[k][int(self.rng.integers(len(self.cells[k])))]
            x, y = s.cell_to_world(r, c)
            pose = (float(x), float(y), float(self.rng.integers(12)) * math.pi / 6)
        self.scene_idx[e] = k
        self.seen[e] = np.zeros(s.shape, dtype=bool)
        self.visited[e] = np.zeros(s.shape, dtype=bool)
        self.pose[e] = pose
        self.steps[e] = 0
        self._mark(e)
        self.area[e] = self._area(e)

    def _mark(self, e: int) -> None:
        s = self.scenes[self.scene_idx[e]]
        mark_visible(scene_blocking(s), s.origin, s.resolution, self.pose[e], self.cov, self.seen[e])
        r, c = s.world_to_cell(self.pose[e, 0], self.pose[e, 1])
        if s.in_bounds(r, c):
            self.visited[e][int(r), int(c)] = True

    def _area(self, e: int) -> float:
        s = self.scenes[self.scene_idx[e]]
        return float(np.count_nonzero(self.seen[e] & ~scene_blocking(s))) * s.resolution**2

    def observe(self) -> np.ndarray:
        """``(num_envs, 3, W, W)`` policy inputs from what each episode has seen."""
        out = []
        for e in range(self.n):
            s = self.scenes[self.scene_idx[e]]
            blk = scene_blocking(s)
            out.append(policy_input(self.seen[e] & blk, self.seen[e], self.visited[e], s.origin, s.resolution, self.pose[e, :2], self.cfg))
        return np.stack(out)

    def _execute(self, e: int, goal: tuple[float, float]) -> None:
        """Follow the shortest path on the true traversability towards ``goal`` for up to
        ``global_every`` steps (a turn per 30 degrees, a step per ``forward_step`` metres)."""
        cfg = self.cfg
        s = self.scenes[self.scene_idx[e]]
        budget = min(cfg.global_every, cfg.episode_steps - int(self.steps[e]))
        trav = self.trav[self.scene_idx[e]]
        h, w = trav.shape
        sr, sc = s.world_to_cell(self.pose[e, 0], self.pose[e, 1])
        gr, gc = s.world_to_cell(goal[0], goal[1])
        start = (int(np.clip(sr, 0, h - 1)), int(np.clip(sc, 0, w - 1)))
        gcell = (int(np.clip(gr, 0, h - 1)), int(np.clip(gc, 0, w - 1)))
        blocked = ~trav
        open_disc(blocked, start, 1.0)
        gcell = self._reachable(e, start, gcell)
        cells, _ = plan_path(blocked, None, s.resolution, start, gcell)
        pts = np.array([s.cell_to_world(r, c) for r, c in cells], dtype=float).reshape(-1, 2)
        used = 0
        turn = math.radians(cfg.turn_angle_deg)
        if len(pts) > 1:
            seg = np.hypot(*np.diff(pts, axis=0).T)
            arc = np.concatenate([[0.0], np.cumsum(seg)])
            marks = np.arange(cfg.forward_step, arc[-1] + 1e-9, cfg.forward_step)
            if len(marks) == 0 or marks[-1] < arc[-1] - 1e-6:
                marks = np.append(marks, arc[-1])
            wx = np.interp(marks, arc, pts[:, 0])
            wy = np.interp(marks, arc, pts[:, 1])
            for px, py in zip(wx, wy):
                x, y, hd = self.pose[e]
                want = math.atan2(px - x, py - y)
                err = wrap_angle(want - hd)
                for _ in range(int(round(abs(err) / turn))):
                    if used >= budget:
                        break
                    self.pose[e, 2] = (self.pose[e, 2] + math.copysign(turn, err)) % (2 * math.pi)
                    used += 1
                    self._mark(e)
                if used >= budget:
                    break
                self.pose[e] = (px, py, want % (2 * math.pi))
                used += 1
                self._mark(e)
                if used >= budget:
                    break
        if used == 0:  # nowhere to go: turn in place
            self.pose[e, 2] = (self.pose[e, 2] + turn) % (2 * math.pi)
            used = 1
            self._mark(e)
        self.steps[e] += used

    def _reachable(self, e: int, start: tuple[int, int], goal: tuple[int, int]) -> tuple[int, int]:
        """The traversable cell of the start's connected component nearest to ``goal`` (cached per component)."""
        k = int(self.scene_idx[e])
        labels = self._labels.get(k)
        if labels is None:
            labels = self._labels[k] = ndimage.label(self.trav[k], structure=np.ones((3, 3)))[0]
        comp = int(labels[start])
        if comp == 0:
            return start
        key = (k, comp)
        if key not in self._nearest:
            _, idx = ndimage.distance_transform_edt(labels != comp, return_indices=True)
            self._nearest[key] = idx
        idx = self._nearest[key]
        return int(idx[0][goal]), int(idx[1][goal])

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One long-term goal per episode; returns rewards, ended flags and each ended episode's area (else nan)."""
        rewards = np.zeros(self.n)
        done = np.zeros(self.n, dtype=bool)
        final = np.full(self.n, np.nan)
        for e in range(self.n):
            self._execute(e, goal_of_action(int(actions[e]), self.pose[e, :2], self.cfg))
            area = self._area(e)
            rewards[e] = (area - self.area[e]) * self.cfg.reward_scale
            self.area[e] = area
            if self.steps[e] >= self.cfg.episode_steps:
                done[e] = True
                final[e] = area
                self.reset(e)
        return rewards, done, final


def macro_coverage(policy: Any, scenes: Sequence[Scene], cfg: ANSConfig, starts: int, seed: int) -> np.ndarray:
    """Area (m^2) each of ``starts`` map-level episodes explores with ``policy`` (``None``:
    uniformly random long-term goals), starts drawn from ``seed``: the PPO's own check."""
    env = MacroExploration(scenes, cfg, starts, seed=seed)
    rng = np.random.default_rng(seed + 17)
    areas = np.full(starts, np.nan)
    live = np.ones(starts, dtype=bool)
    while live.any():
        if policy is None:
            actions = rng.integers(cfg.goal_grid**2, size=starts)
        else:
            with torch.no_grad():
                logits, _ = policy(torch.from_numpy(env.observe()))
            actions = torch.distributions.Categorical(logits=logits).sample().numpy() if cfg.global_sample else logits.argmax(1).numpy()
        _, done, final = env.step(actions)
        for e in np.flatnonzero(done & live):
            areas[e] = final[e]
            live[e] = False
    return areas


def train_global_policy(
    scenes: Sequence[Scene], cfg: ANSConfig, heldout: Sequence[Scene] | None = None,
    log: Callable[[str], None] | None = None,
) -> tuple[Any, dict[str, Any]]:
    """PPO (clipped surrogate, GAE) of :class:`GlobalPolicy` on :class:`MacroExploration` in
    ``scenes``; reports the training curve (mean explored area of the episodes that ended in
    each update) and, on ``heldout`` scenes, the explored area of the policy against uniformly
    random long-term goals from the same starts."""
    _need_torch()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed + 2)
    rng = np.random.default_rng(cfg.seed + 2)
    policy = GlobalPolicy(cfg.global_width)
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.ppo_lr)
    env = MacroExploration(scenes, cfg, cfg.ppo_envs, seed=cfg.seed + 3)
    t_len, n_env = cfg.ppo_rollout, cfg.ppo_envs
    obs = env.observe()
    curve: list[dict[str, float]] = []
    t0 = time.perf_counter()
    for update in range(cfg.ppo_updates):
        buf_o = np.zeros((t_len, n_env, *obs.shape[1:]), np.float32)
        buf_a = np.zeros((t_len, n_env), np.int64)
        buf_lp = np.zeros((t_len, n_env), np.float32)
        buf_v = np.zeros((t_len + 1, n_env), np.float32)
        buf_r = np.zeros((t_len, n_env), np.float32)
        buf_d = np.zeros((t_len, n_env), np.float32)
        finals: list[float] = []
        for t in range(t_len):
            with torch.no_grad():
                logits, value = policy(torch.from_numpy(obs))
                dist = torch.distributions.Categorical(logits=logits)
                act = dist.sample()
            buf_o[t], buf_a[t], buf_lp[t], buf_v[t] = obs, act.numpy(), dist.log_prob(act).numpy(), value.numpy()
            rew, done, final = env.step(act.numpy())
            buf_r[t], buf_d[t] = rew, done
            finals += [float(v) for v in final[done]]
            obs = env.observe()
        with torch.no_grad():
            buf_v[t_len] = policy(torch.from_numpy(obs))[1].numpy()
        adv = np.zeros((t_len, n_env), np.float32)
        gae = np.zeros(n_env, np.float32)
        for t in reversed(range(t_len)):
            nonterminal = 1.0 - buf_d[t]
            delta = buf_r[t] + cfg.ppo_gamma * buf_v[t + 1] * nonterminal - buf_v[t]
            gae = delta + cfg.ppo_gamma * cfg.ppo_lambda * nonterminal * gae
            adv[t] = gae
        ret = adv + buf_v[:t_len]
        o = torch.from_numpy(buf_o.reshape(-1, *obs.shape[1:]))
        a = torch.from_numpy(buf_a.reshape(-1))
        lp_old = torch.from_numpy(buf_lp.reshape(-1))
        r_t = torch.from_numpy(ret.reshape(-1))
        a_t = torch.from_numpy(adv.reshape(-1))
        a_t = (a_t - a_t.mean()) / (a_t.std() + 1e-8)
        n = len(a)
        mb = max(1, n // cfg.ppo_minibatches)
        for _ in range(cfg.ppo_epochs):
            perm = rng.permutation(n)
            for i in range(0, n, mb):
                idx = torch.from_numpy(perm[i : i + mb])
                logits, value = policy(o[idx])
                dist = torch.distributions.Categorical(logits=logits)
                ratio = torch.exp(dist.log_prob(a[idx]) - lp_old[idx])
                surr = torch.min(ratio * a_t[idx], torch.clamp(ratio, 1 - cfg.ppo_clip, 1 + cfg.ppo_clip) * a_t[idx])
                loss = -surr.mean() + cfg.ppo_value * F.mse_loss(value, r_t[idx]) - cfg.ppo_entropy * dist.entropy().mean()
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(policy.parameters(), 0.5)
                opt.step()
        row = {"update": update + 1, "episodes": len(finals), "coverage_m2": float(np.mean(finals)) if finals else float("nan"),
               "mean_reward": float(buf_r.mean())}  # fmt: skip
        curve.append(row)
        if log and (update + 1) % 10 == 0:
            log(f"global policy update {update + 1}: coverage {row['coverage_m2']:.1f} m^2 over {len(finals)} episodes")
    report: dict[str, Any] = {
        "parameters": int(sum(p.numel() for p in policy.parameters())), "updates": cfg.ppo_updates,
        "macro_steps": cfg.ppo_updates * t_len * n_env, "seconds": round(time.perf_counter() - t0, 1), "curve": curve,
        "training": "PPO on ground-truth maps of the training houses, low-level execution simulated (CPU-sized deviation)",
    }
    if heldout:
        from lingonav.metrics.core import paired_difference

        n_starts = max(8, cfg.ppo_envs)
        learned = macro_coverage(policy, heldout, cfg, n_starts, seed=cfg.seed + 99)
        rand = macro_coverage(None, heldout, cfg, n_starts, seed=cfg.seed + 99)
        d = paired_difference(learned, rand, seed=cfg.seed)
        report["heldout_map_level"] = {
            "starts": n_starts, "scenes": [s.id for s in heldout], "policy_coverage_m2": float(learned.mean()),
            "random_goals_coverage_m2": float(rand.mean()),
            "difference": {"mean": d.mean, "lo": d.lo, "hi": d.hi, "method": d.method},
        }
    return policy, report


# --- training everything ----------------------------------------------------------------------
@dataclass
class ANSModels:
    """The trained networks and the pose source the agent uses."""

    mapper: Any
    pose_estimator: Any
    global_policy: Any
    config: ANSConfig
    pose_source: str = "learned"
    report: dict[str, Any] = field(default_factory=dict)


def train_active_neural_slam(
    train_episodes: Sequence[Any], train_scenes: Mapping[str, Scene], cfg: ANSConfig, *,
    heldout_episodes: Sequence[Any] = (), heldout_scenes: Mapping[str, Scene] | None = None,
    depth_resolution: int = 128, log: Callable[[str], None] | None = None,
) -> ANSModels:
    """Collect views, train the mapper, the pose estimator and the global policy; with
    ``pose_source="auto"`` choose the pose source (see the module docstring). The held-out
    episodes (other houses) only feed the reports."""
    _need_torch()
    say = log or (lambda s: None)
    t0 = time.perf_counter()
    train = Views.concat([
        collect_views(train_episodes, train_scenes, cfg, noise=noise, slots=cfg.collect_slots, steps=cfg.collect_steps,
                      depth_resolution=depth_resolution, seed=cfg.seed + k)
        for k, noise in enumerate(("clean", "noisy"))
    ])  # fmt: skip
    held = None
    if heldout_episodes and heldout_scenes:
        held = Views.concat([
            collect_views(heldout_episodes, heldout_scenes, cfg, noise=noise, slots=cfg.heldout_slots,
                          steps=cfg.heldout_steps, depth_resolution=depth_resolution, seed=cfg.seed + 10 + k)
            for k, noise in enumerate(("clean", "noisy"))
        ])  # fmt: skip
    t_collect = time.perf_counter() - t0
    say(f"views: {len(train)} training, {0 if held is None else len(held)} held-out ({t_collect:.0f} s)")
    mapper, map_report = train_mapper(train, held, cfg, log)
    probs = mapper_probabilities(mapper, train.projection)
    pairs = pose_pairs(train, probs, cfg)
    held_pairs = pose_pairs(held, mapper_probabilities(mapper, held.projection), cfg) if held is not None else None
    pose_net, pose_report = train_pose_estimator(pairs, held_pairs, cfg, log)
    source = cfg.pose_source
    if source == "auto":
        noisy = pose_report.get("heldout", {}).get("noisy", {})
        source = "learned" if noisy.get("learned_beats_dead_reckoning") else "scan_match"
        pose_report["choice_rule"] = (
            f"learned if, on held-out noisy pairs, it cuts both dead reckoning's per-step translation and heading errors "
            f"by at least {cfg.pose_min_gain:.0%} (and the paired cluster-bootstrap interval over walks lies below 0), "
            "else the classical scan matcher")
    pose_report["pose_source"] = source
    say(f"pose source: {source}")
    policy, policy_report = train_global_policy(
        [train_scenes[k] for k in sorted(train_scenes)], cfg,
        heldout=[heldout_scenes[k] for k in sorted(heldout_scenes)] if heldout_scenes else None, log=log,
    )
    report = {
        "config": asdict(cfg), "collect_seconds": round(t_collect, 1), "depth_resolution": depth_resolution,
        "mapper": map_report, "pose_estimator": pose_report, "global_policy": policy_report,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    return ANSModels(mapper, pose_net, policy, cfg, source, report)


# --- the agent ------------------------------------------------------------------------------------
class _Slot:
    def __init__(self) -> None:
        self.started = False
        self.done = False
        self.frame = 0.0
        self.goal: tuple[float, float] | None = None  # PointNav goal (map frame)
        self.pose = (0.0, 0.0, 0.0)  # map frame
        self.dr_pose = (0.0, 0.0, 0.0)
        self.last_action = -1
        self.last_probs: np.ndarray | None = None
        self.origin = (0.0, 0.0)
        self.log_odds = np.zeros((1, 1), np.float32)
        self.explored = np.zeros((1, 1), bool)
        self.visited = np.zeros((1, 1), bool)
        self.bump = np.zeros((1, 1), bool)
        self.ltg: tuple[float, float] | None = None  # long-term goal (map frame)
        self.ltg_age = 0
        self.history: list[tuple[float, float, float]] = []
        self.dr_history: list[tuple[float, float, float]] = []
        self.rng = np.random.default_rng(0)
        self.emap: Any = None  # the scan matcher's geometric map (pose_source="scan_match")
        self.wall_ref: float | None = None
        self.goals_chosen = 0
        self.bumps = 0


class ActiveNeuralSLAMAgent:
    """"Active Neural SLAM": neural mapper, pose estimation, global policy (exploration) or the
    point goal (PointNav), analytic local planner; sees only ``depth`` and the first
    ``pointgoal`` reading (not privileged; see the module docstring).

    Args:
        models: from :func:`train_active_neural_slam` (``global_policy=None``: uniformly random
            long-term goals, the ablation of the learned policy).
        mode: ``"goal"`` (PointNav: the point goal is the long-term goal; STOP there) or
            ``"explore"`` (the global policy's long-term goals; never STOP).
        pose_source: overrides ``models.pose_source``.
    """

    name = "active_neural_slam"
    privileged: tuple[str, ...] = ()

    def __init__(
        self, models: ANSModels, mode: str = "goal", name: str | None = None, pose_source: str | None = None,
        seed: int = 0,
    ) -> None:
        _need_torch()
        if mode not in ("goal", "explore"):
            raise ValueError(f"mode must be 'goal' or 'explore', got {mode!r}")
        self.models = models
        self.config = models.config
        self.mode = mode
        self.pose_source = pose_source or models.pose_source
        if self.pose_source not in POSE_SOURCES[:3]:
            raise ValueError(f"pose_source must be one of {', '.join(POSE_SOURCES[:3])}, got {self.pose_source!r}")
        if name is not None:
            self.name = name
        self.seed = int(seed)
        self.slots: dict[int, _Slot] = {}
        self._fc, self._rc = _patch_centres(self.config)

    # --- protocol ----------------------------------------------------------------------
    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        import zlib

        for s in np.flatnonzero(mask):
            st = _Slot()
            eid = episode_ids[int(s)] if int(s) < len(episode_ids) else None
            st.rng = np.random.default_rng([self.seed, zlib.crc32(str(eid).encode())])
            self.slots[int(s)] = st

    def record_taken(self, actions: np.ndarray) -> None:
        """The actions actually executed (the dead reckoning and the pose estimator's input)."""
        for b, st in self.slots.items():
            if b < len(actions):
                st.last_action = int(actions[b])

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        if "depth" not in observations:
            raise ValueError("ActiveNeuralSLAMAgent needs depth observations: VisualConfig(sensors=('depth',))")
        depth = observations["depth"]
        n = len(depth)
        out = np.zeros(n, dtype=np.int64)
        live = [b for b in range(n) if not self.slots.setdefault(b, _Slot()).done]
        if not live:
            return out
        proj = np.stack([ego_projection(depth[b], self.config) for b in live])
        probs = mapper_probabilities(self.models.mapper, proj)
        for k, b in enumerate(live):
            out[b] = self._step(b, observations, probs[k])
        return out

    # --- diagnostics -----------------------------------------------------------------------
    def pose_history(self, slot: int) -> np.ndarray:
        """Per-step pose estimates of ``slot``'s episode, in its episode frame ``(T, 3)``."""
        return np.array(self.slots[slot].history).reshape(-1, 3)

    def dead_reckoning_history(self, slot: int) -> np.ndarray:
        """The same for dead reckoning of the executed actions (a diagnostic the agent never uses)."""
        return np.array(self.slots[slot].dr_history).reshape(-1, 3)

    def pose_estimate(self, slot: int) -> tuple[float, float, float]:
        """The current belief of ``slot`` in its episode frame."""
        return self._episode(self.slots[slot], self.slots[slot].pose)

    @staticmethod
    def _episode(st: _Slot, pose: tuple[float, float, float]) -> tuple[float, float, float]:
        x, y, h = pose
        c, s = math.cos(st.frame), math.sin(st.frame)
        return x * c - y * s, x * s + y * c, (h - st.frame) % (2 * math.pi)

    # --- one step ---------------------------------------------------------------------------
    def _start(self, st: _Slot, obs: Mapping[str, np.ndarray], b: int) -> None:
        from lingonav.agents.classical import band_scan, wall_orientation

        cfg = self.config
        depth = np.asarray(obs["depth"][b])[..., 0]
        mf, mr = band_scan(depth, cfg.hfov_deg, 6.0, cfg.min_depth, 0.25)
        psi, strength = wall_orientation(mf, mr)
        st.frame = ((-psi + math.pi / 4) % (math.pi / 2) - math.pi / 4) if cfg.align_map and strength >= 0.7 else 0.0
        centre = (0.0, 0.0)
        size = cfg.map_size_m
        if self.mode == "goal":
            rho, phi = (float(v) for v in obs["pointgoal"][b])
            if cfg.pointgoal_convention == "habitat":
                phi = -phi
            st.goal = (rho * math.sin(phi + st.frame), rho * math.cos(phi + st.frame))
            if rho + 2 * cfg.map_margin_m > size / 2:
                centre = (st.goal[0] / 2, st.goal[1] / 2)
                size = max(size, rho + 2 * cfg.map_margin_m)
        n = int(math.ceil(size / cfg.resolution))
        st.origin = (centre[0] - n * cfg.resolution / 2, centre[1] - n * cfg.resolution / 2)
        st.log_odds = np.zeros((n, n), np.float32)
        st.explored = np.zeros((n, n), bool)
        st.visited = np.zeros((n, n), bool)
        st.bump = np.zeros((n, n), bool)
        st.pose = (0.0, 0.0, st.frame)
        st.dr_pose = st.pose
        st.started = True
        if self.pose_source == "scan_match":
            from lingonav.agents.classical import ClassicalConfig, EgoMap

            ccfg = ClassicalConfig(agent_radius=cfg.agent_radius, hfov_deg=cfg.hfov_deg, camera_height=cfg.camera_height,
                                   resolution=cfg.resolution, forward_step=cfg.forward_step, turn_angle_deg=cfg.turn_angle_deg)  # fmt: skip
            st.emap = EgoMap((n, n), st.origin, ccfg)
            mf, mr = band_scan(depth, ccfg.hfov_deg, ccfg.max_range, ccfg.min_depth, ccfg.match_band)
            self._heading_hint(st, mf, mr, set_reference=True)

    def _cell(self, st: _Slot, x: float, y: float) -> tuple[int, int]:
        res = self.config.resolution
        h, w = st.log_odds.shape
        c = int(math.floor((x - st.origin[0]) / res))
        r = int(math.floor((y - st.origin[1]) / res))
        return min(max(r, 0), h - 1), min(max(c, 0), w - 1)

    def _world(self, st: _Slot, r: int, c: int) -> tuple[float, float]:
        res = self.config.resolution
        return st.origin[0] + (c + 0.5) * res, st.origin[1] + (r + 0.5) * res

    def _localise(self, st: _Slot, probs: np.ndarray, depth: np.ndarray) -> None:
        cfg = self.config
        a = st.last_action
        nom = nominal_motion(a, cfg.forward_step, cfg.turn_angle_deg)
        st.dr_pose = compose(st.dr_pose, nom)
        motion = nom
        if self.pose_source == "learned" and a in _MOVES and st.last_probs is not None:
            x = np.concatenate([warp_patch(st.last_probs, nom, cfg), probs])[None]
            motion = tuple(predict_motion(self.models.pose_estimator, x, np.array([a]), np.array([nom]), cfg)[0])
        if self.pose_source == "scan_match":
            self._scan_match(st, depth, compose(st.pose, nom))
        else:
            st.pose = compose(st.pose, motion)
        if a == int(GridAction.FORWARD) and self.pose_source != "dead_reckoning" and len(st.history):
            prev = st.history[-1]
            cur = self._episode(st, st.pose)
            if math.dist(prev[:2], cur[:2]) < cfg.bump_m:  # a bump: mark the cells just ahead
                st.bumps += 1
                x, y, h = st.pose
                for side in (-1, 0, 1):
                    d = cfg.agent_radius + 0.6 * cfg.resolution
                    px, py = ego_to_world(np.float64(d), np.float64(side * cfg.resolution), (x, y, h))
                    st.bump[self._cell(st, float(px), float(py))] = True

    def _scan_match(self, st: _Slot, depth: np.ndarray, predicted: tuple[float, float, float]) -> None:
        """The classical agent's localisation (scan matching with its Manhattan heading cue) on the
        slot's own geometric map, then that map's update."""
        from lingonav.agents.classical import band_scan, match_scan

        ccfg = st.emap.config
        mf, mr = band_scan(depth, ccfg.hfov_deg, ccfg.max_range, ccfg.min_depth, ccfg.match_band)
        hit = np.isfinite(mf)
        st.pose = predicted
        hint = self._heading_hint(st, mf, mr)
        turned = st.last_action in (int(GridAction.TURN_LEFT), int(GridAction.TURN_RIGHT))
        st.pose, _ = match_scan(
            st.emap, np.stack([mf[hit], mr[hit]], axis=1), predicted, ccfg, hint, ccfg.prior_xy_turn if turned else None
        )
        if st.wall_ref is None:
            self._heading_hint(st, mf, mr, set_reference=True)
        self._integrate_geometric(st, depth)

    def _heading_hint(self, st: _Slot, mf: np.ndarray, mr: np.ndarray, set_reference: bool = False) -> float | None:
        from types import SimpleNamespace

        from lingonav.agents.classical import _ClassicalBase

        return _ClassicalBase._heading_hint(SimpleNamespace(config=st.emap.config), st, mf, mr, set_reference)  # type: ignore[arg-type]

    def _integrate_geometric(self, st: _Slot, depth: np.ndarray) -> None:
        from lingonav.agents.classical import (
            _agent_frame_points,
            _column_scan,
            _to_world,
        )

        emap = st.emap
        c = emap.config
        f, r, cols = _agent_frame_points(depth, c.hfov_deg, c.camera_height, c.max_range, c.min_height, c.max_height, 0.03, c.min_depth)
        sf, sr = _column_scan(f, r, cols, depth.shape[1])
        x, y, h = st.pose
        emap.integrate(_to_world(f, r, x, y, h), st.pose, sf, sr)

    def _register(self, st: _Slot, probs: np.ndarray) -> None:
        """Write the patch into the global map at the estimated pose (see the module docstring)."""
        cfg = self.config
        res, v = cfg.resolution, cfg.patch_rows
        fx = np.array([0.0, v * res, v * res, 0.0])
        rx = np.array([-v * res, -v * res, v * res, v * res])
        wx, wy = ego_to_world(fx, rx, st.pose)
        h, w = st.log_odds.shape
        c0 = max(0, int(math.floor((wx.min() - st.origin[0]) / res)))
        c1 = min(w, int(math.ceil((wx.max() - st.origin[0]) / res)) + 1)
        r0 = max(0, int(math.floor((wy.min() - st.origin[1]) / res)))
        r1 = min(h, int(math.ceil((wy.max() - st.origin[1]) / res)) + 1)
        if r0 < r1 and c0 < c1:
            rr, cc = np.mgrid[r0:r1, c0:c1]
            px = st.origin[0] + (cc + 0.5) * res
            py = st.origin[1] + (rr + 0.5) * res
            f, r = world_to_ego(px, py, st.pose)
            i = np.floor(f / res).astype(np.int64)
            j = np.floor(r / res).astype(np.int64) + v
            ok = (i >= 0) & (i < v) & (j >= 0) & (j < 2 * v)
            i, j, rr, cc = i[ok], j[ok], rr[ok], cc[ok]
            p_exp = probs[1, i, j]
            sel = p_exp > 0.5
            rr, cc = rr[sel], cc[sel]
            p_obs = np.clip(probs[0, i[sel], j[sel]], 0.02, 0.98)
            st.explored[rr, cc] = True
            lo = st.log_odds[rr, cc] + cfg.map_gain * np.log(p_obs / (1.0 - p_obs))
            st.log_odds[rr, cc] = np.clip(lo, cfg.log_odds_min, cfg.log_odds_max)
        # the agent's own footprint (cells whose centre is within agent_radius - 0.7 cells) is free
        ar, ac = self._cell(st, st.pose[0], st.pose[1])
        k = int(math.ceil(cfg.agent_radius / res)) + 1
        a0, a1, b0, b1 = max(0, ar - k), min(h, ar + k + 1), max(0, ac - k), min(w, ac + k + 1)
        rr, cc = np.mgrid[a0:a1, b0:b1]
        px = st.origin[0] + (cc + 0.5) * res
        py = st.origin[1] + (rr + 0.5) * res
        inside = np.hypot(px - st.pose[0], py - st.pose[1]) <= max(0.0, cfg.agent_radius - 0.7 * res)
        rr, cc = rr[inside], cc[inside]
        st.log_odds[rr, cc] = np.minimum(st.log_odds[rr, cc], cfg.log_odds_min)
        st.explored[rr, cc] = True
        st.bump[rr, cc] = False
        st.visited[ar, ac] = True

    def _planning_grid(self, st: _Slot) -> tuple[np.ndarray, np.ndarray]:
        """Blocked cells and weights of the estimated map (inflated on the explored bounding box)."""
        cfg = self.config
        obstacle = (st.log_odds > 0) | st.bump
        blocked = np.zeros(obstacle.shape, bool)
        weight = np.ones(obstacle.shape)
        rows = np.flatnonzero(st.explored.any(axis=1))
        cols = np.flatnonzero(st.explored.any(axis=0))
        if len(rows) and obstacle.any():
            pad = int(math.ceil((cfg.agent_radius + cfg.margin) / cfg.resolution)) + 2
            h, w = obstacle.shape
            r0, r1 = max(0, rows[0] - pad), min(h, rows[-1] + pad + 1)
            c0, c1 = max(0, cols[0] - pad), min(w, cols[-1] + pad + 1)
            b, wt = inflate(obstacle[r0:r1, c0:c1], cfg.resolution, cfg.agent_radius, cfg.plan_slack, cfg.margin, cfg.penalty)
            blocked[r0:r1, c0:c1] = b
            weight[r0:r1, c0:c1] = wt
        return blocked, weight

    def _choose_goal(self, st: _Slot) -> None:
        cfg = self.config
        xy = st.pose[:2]
        policy = self.models.global_policy
        g = cfg.goal_grid
        if policy is None:
            action = int(st.rng.integers(g * g))
        else:
            x = policy_input(st.log_odds > 0, st.explored, st.visited, st.origin, cfg.resolution, xy, cfg)
            with torch.no_grad():
                logits, _ = policy(torch.from_numpy(x[None]))
            if cfg.global_sample:
                p = torch.softmax(logits[0], 0).numpy().astype(np.float64)
                action = int(st.rng.choice(len(p), p=p / p.sum()))
            else:
                action = int(logits[0].argmax())
        st.ltg = goal_of_action(action, xy, cfg)
        st.ltg_age = 0
        st.goals_chosen += 1

    def _step(self, b: int, obs: Mapping[str, np.ndarray], probs: np.ndarray) -> int:
        cfg = self.config
        st = self.slots[b]
        depth = np.asarray(obs["depth"][b])[..., 0]
        if not st.started:
            self._start(st, obs, b)
            if st.emap is not None:
                self._integrate_geometric(st, depth)
        else:
            self._localise(st, probs, depth)
        st.last_probs = probs
        st.history.append(self._episode(st, st.pose))
        st.dr_history.append(self._episode(st, st.dr_pose))
        self._register(st, probs)
        x, y, h = st.pose
        if self.mode == "goal":
            assert st.goal is not None
            if math.dist((x, y), st.goal) < cfg.stop_radius:
                st.done = True
                return int(GridAction.STOP)
            target = st.goal
        else:
            if st.ltg is None or st.ltg_age >= cfg.global_every or math.dist((x, y), st.ltg) < cfg.global_reach_m:
                self._choose_goal(st)
            st.ltg_age += 1
            target = st.ltg
            assert target is not None
        blocked, weight = self._planning_grid(st)
        here = self._cell(st, x, y)
        goal_cell = self._cell(st, *target)
        open_disc(blocked, here, cfg.agent_radius / cfg.resolution)
        if self.mode == "goal":  # the goal may touch a wall: its own disc stays open
            open_disc(blocked, goal_cell, cfg.agent_radius / cfg.resolution)
        blocked[goal_cell] = False
        cells, reached = plan_path(blocked, weight, cfg.resolution, here, goal_cell)
        path = [self._world(st, r, c) for r, c in cells]
        if self.mode == "explore" and (len(cells) <= 2 or not reached and len(cells) <= 3):
            st.ltg_age = cfg.global_every  # nothing left to approach: a new long-term goal next step
        aim = target if reached else (path[-1] if path else target)
        action = steer((x, y), h, path, aim, cfg.turn_angle_deg, cfg.lookahead, st.last_action)
        st.last_action = action
        return action

    def describe(self) -> dict[str, Any]:
        """What the reports say of this agent."""
        return {"mode": self.mode, "pose_source": self.pose_source, "global_policy": self.models.global_policy is not None}
