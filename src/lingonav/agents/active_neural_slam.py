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
   geometric map) or ``"dead_reckoning"``; :func:`~lingonav.training.active_neural_slam.train_active_neural_slam` with
   ``pose_source="auto"`` keeps the learned one only when it beats dead reckoning measurably
   on held-out noisy pairs (both the per-step translation and heading errors lower by at least
   ``pose_min_gain``, paired cluster-bootstrap interval below 0), and the scan matcher
   otherwise, and reports which.
3. **Global policy** (:class:`GlobalPolicy`): a small fully convolutional network over the
   agent-centred, downsampled global map (``global_window`` cells of ``global_cell`` metres:
   obstacle, explored and visited channels) choosing a long-term goal, one of the
   ``(global_window / 4)^2`` cells of 4 x 4 input cells, every ``global_every`` steps (sooner
   when the goal is reached or cannot be approached); trained with PPO (:func:`~lingonav.training.active_neural_slam.train_global_policy`:
   :func:`lingonav.training.ppo.gae` and :func:`lingonav.training.ppo.clipped_objective`, the
   project's one PPO; Schulman et al. 2017) on the paper's reward, the increase of explored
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

This module holds the models, the observation processing and the agent; their training (the
random-walk views, :func:`~lingonav.training.active_neural_slam.train_mapper`,
``train_pose_estimator``, ``train_global_policy`` on ``MacroExploration`` and
``train_active_neural_slam``) lives in :mod:`lingonav.training.active_neural_slam`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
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
    scene_blocking,
    steer,
    world_to_ego,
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
#: The actions that move the agent (FORWARD and the two turns), in the order of :func:`action_onehot`.
MOVES = (int(GridAction.FORWARD), int(GridAction.TURN_LEFT), int(GridAction.TURN_RIGHT))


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
        ppo_lambda: GAE lambda (:func:`lingonav.training.ppo.gae`'s ``gae_lambda``).
        ppo_clip: PPO ratio clip (:func:`lingonav.training.ppo.clipped_objective`'s ``clip_coef``).
        ppo_entropy: entropy bonus coefficient (its ``ent_coef``).
        ppo_value: value loss coefficient (its ``vf_coef``, weighing ``0.5 * mean((V - R)^2)``;
            1.0 is the weight 0.5 on the plain mean squared error this policy trained with before).
        ppo_max_grad_norm: gradient norm clipping per optimiser step.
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
    ppo_value: float = 1.0
    ppo_max_grad_norm: float = 0.5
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


def action_onehot(actions: np.ndarray) -> np.ndarray:
    """``(N, 3)`` one-hot rows of ``actions`` over :data:`MOVES` (all zero for any other action)."""
    a = np.asarray(actions, dtype=np.int64)
    return np.stack([a == m for m in MOVES], axis=1).astype(np.float32)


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


# --- mapper and pose estimator inference --------------------------------------------------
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


def pose_scale(cfg: ANSConfig) -> np.ndarray:
    """What the pose estimator's outputs are scaled by: ``(pose_scale_m, pose_scale_m, pose_scale_rad)``."""
    return np.array([cfg.pose_scale_m, cfg.pose_scale_m, cfg.pose_scale_rad])


def predict_motion(model: Any, x: np.ndarray, actions: np.ndarray, nominal: np.ndarray, cfg: ANSConfig) -> np.ndarray:
    """Estimated motions ``(N, 3)``: nominal plus the network's correction."""
    _need_torch()
    model.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(x), 256):
            out.append(model(torch.from_numpy(x[i : i + 256]), torch.from_numpy(action_onehot(actions[i : i + 256]))).numpy())
    corr = np.concatenate(out).astype(np.float64) if out else np.zeros((0, 3))
    return np.asarray(nominal, dtype=np.float64) + corr * pose_scale(cfg)


# --- the trained networks ------------------------------------------------------------
@dataclass
class ANSModels:
    """The trained networks and the pose source the agent uses."""

    mapper: Any
    pose_estimator: Any
    global_policy: Any
    config: ANSConfig
    pose_source: str = "learned"
    report: dict[str, Any] = field(default_factory=dict)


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
        models: from :func:`lingonav.training.active_neural_slam.train_active_neural_slam` (``global_policy=None``: uniformly random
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
        if self.pose_source == "learned" and a in MOVES and st.last_probs is not None:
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
        from lingonav.agents.classical import _to_world, depth_scan

        emap = st.emap
        f, r, sf, sr = depth_scan(depth, emap.config)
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
