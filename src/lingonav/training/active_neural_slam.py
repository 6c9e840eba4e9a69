"""Training of Active Neural SLAM (:mod:`lingonav.agents.active_neural_slam`: the models, the
observation processing and the agent live there; the module docstring describes the method).

* :func:`collect_views`: random walks in the training houses (both noise settings) recording
  each view's depth projection, its ground-truth patch and the true pose (**training-time
  privilege**, as in the paper);
* :func:`train_mapper`: the neural mapper, binary cross-entropy on both channels;
* :func:`pose_pairs` / :func:`train_pose_estimator`: the pose estimator on consecutive pairs;
* :class:`MacroExploration` / :func:`train_global_policy`: the global policy with PPO
  (:func:`lingonav.training.ppo.gae` and :func:`lingonav.training.ppo.clipped_objective`, the
  project's one PPO) on map-level exploration episodes in ground-truth maps (the CPU-sized
  deviation), :func:`macro_coverage` its own check;
* :func:`train_active_neural_slam`: all of it, and the choice of the pose source.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from scipy import ndimage
from torch import nn
from torch.nn import functional as F

from lingonav.agents.active_neural_slam import (
    MOVES,
    ANSConfig,
    ANSModels,
    GlobalPolicy,
    NeuralMapper,
    PoseEstimator,
    action_onehot,
    ego_ground_truth,
    ego_projection,
    geometric_patch,
    goal_of_action,
    mapper_probabilities,
    policy_input,
    pose_scale,
    predict_motion,
    warp_patch,
)
from lingonav.agents.exploration import (
    mark_visible,
    nominal_motion,
    open_disc,
    plan_path,
    relative_motion,
    scene_blocking,
    wrap_angle,
)
from lingonav.metrics.core import paired_difference
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.pointnav import PointNavConfig
from lingonav.tasks.registry import make_batch
from lingonav.training.ppo import PPOLoss, clipped_objective, gae
from lingonav.world.geodesic import traversable_mask
from lingonav.world.scene import Scene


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
        actions = rng.choice(np.array(MOVES), size=b, p=[cfg.walk_forward_prob, turn_p, turn_p])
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


def _minibatch_epoch(
    opt: torch.optim.Optimizer, order: np.ndarray, batch_size: int, batch_loss: Callable[[np.ndarray], torch.Tensor],
) -> float:
    """One optimiser pass over ``order`` in minibatches (indices sorted within a batch, for
    contiguous reads); returns the sample-weighted mean of ``batch_loss``."""
    total, count = 0.0, 0
    for i in range(0, len(order), batch_size):
        idx = np.sort(order[i : i + batch_size])
        loss = batch_loss(idx)
        opt.zero_grad()
        loss.backward()
        opt.step()
        total += float(loss.detach()) * len(idx)
        count += len(idx)
    return total / max(count, 1)


def train_mapper(train: Views, heldout: Views | None, cfg: ANSConfig, log: Callable[[str], None] | None = None) -> tuple[Any, dict[str, Any]]:
    """Train :class:`NeuralMapper` (binary cross-entropy on both channels) on ``train``; report
    its held-out scores beside the geometric projection and an all-free map (every cell
    explored and free)."""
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

        def bce(idx: np.ndarray) -> torch.Tensor:
            x = torch.from_numpy(x_all[idx].astype(np.float32))
            y = torch.from_numpy(y_all[idx].astype(np.float32))
            return F.binary_cross_entropy_with_logits(model(x), y, pos_weight=pos_weight)

        mean = _minibatch_epoch(opt, order, cfg.mapper_batch, bce)
        history.append({"epoch": epoch + 1, "train_bce": mean})
        if log:
            log(f"mapper epoch {epoch + 1}: train BCE {mean:.4f}")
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


# --- pose estimator training ------------------------------------------------------------
def pose_pairs(views: Views, probs: np.ndarray, cfg: ANSConfig) -> dict[str, np.ndarray]:
    """Consecutive pairs of ``views`` whose action moves the agent: network inputs (previous
    patch warped by the nominal motion, current patch), actions, nominal and true motions."""
    idx = np.flatnonzero((views.next >= 0) & np.isin(views.action, MOVES))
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
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed + 1)
    rng = np.random.default_rng(cfg.seed + 1)
    model = PoseEstimator(cfg.pose_width, cfg.patch_rows)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.pose_lr)
    scale = pose_scale(cfg)
    y_all = ((train["true"] - train["nominal"]) / scale).astype(np.float32)
    y_all[:, 2] = ((train["true"][:, 2] - train["nominal"][:, 2] + math.pi) % (2 * math.pi) - math.pi) / scale[2]
    a_all = action_onehot(train["action"])
    history = []
    t0 = time.perf_counter()
    for epoch in range(cfg.pose_epochs):
        model.train()
        order = rng.permutation(len(y_all))

        def smooth_l1(idx: np.ndarray) -> torch.Tensor:
            pred = model(torch.from_numpy(train["x"][idx]), torch.from_numpy(a_all[idx]))
            return F.smooth_l1_loss(pred, torch.from_numpy(y_all[idx]))

        mean = _minibatch_epoch(opt, order, cfg.pose_batch, smooth_l1)
        history.append({"epoch": epoch + 1, "train_loss": mean})
        if log:
            log(f"pose estimator epoch {epoch + 1}: train loss {mean:.4f}")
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
    """PPO of :class:`GlobalPolicy` on :class:`MacroExploration` in ``scenes``: the project's one
    GAE (:func:`lingonav.training.ppo.gae`: ``ppo_gamma``, ``ppo_lambda``) and clipped objective
    (:func:`lingonav.training.ppo.clipped_objective`: ``ppo_clip``, ``ppo_entropy``,
    ``ppo_value``; advantages normalised per minibatch), ``ppo_epochs`` passes of
    ``ppo_minibatches`` minibatches of shuffled macro steps per update; reports the training curve (mean explored area of the episodes that ended in
    each update) and, on ``heldout`` scenes, the explored area of the policy against uniformly
    random long-term goals from the same starts."""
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
        buf_v = np.zeros((t_len, n_env), np.float32)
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
            next_value = policy(torch.from_numpy(obs))[1]
        adv, ret = gae(torch.from_numpy(buf_r), torch.from_numpy(buf_v), torch.from_numpy(buf_d), next_value,
                       gamma=cfg.ppo_gamma, gae_lambda=cfg.ppo_lambda)  # fmt: skip
        o = torch.from_numpy(buf_o.reshape(-1, *obs.shape[1:]))
        a = torch.from_numpy(buf_a.reshape(-1))
        lp_old = torch.from_numpy(buf_lp.reshape(-1))
        r_t, a_t = ret.reshape(-1), adv.reshape(-1)
        n = len(a)
        mb = max(1, n // cfg.ppo_minibatches)
        losses: list[PPOLoss] = []
        for _ in range(cfg.ppo_epochs):
            perm = rng.permutation(n)
            for i in range(0, n, mb):
                idx = torch.from_numpy(perm[i : i + mb])
                logits, value = policy(o[idx])
                dist = torch.distributions.Categorical(logits=logits)
                out = clipped_objective(
                    dist.log_prob(a[idx]), lp_old[idx], a_t[idx], value, r_t[idx], dist.entropy(),
                    clip_coef=cfg.ppo_clip, ent_coef=cfg.ppo_entropy, vf_coef=cfg.ppo_value,
                )  # fmt: skip
                opt.zero_grad()
                out.loss.backward()
                nn.utils.clip_grad_norm_(policy.parameters(), cfg.ppo_max_grad_norm)
                opt.step()
                losses.append(out)
        nan = float("nan")
        last = losses[-1] if losses else PPOLoss(torch.tensor(nan), nan, nan, nan, nan, nan)
        row = {"update": update + 1, "episodes": len(finals), "coverage_m2": float(np.mean(finals)) if finals else nan,
               "mean_reward": float(buf_r.mean()), "policy_loss": last.policy_loss, "value_loss": last.value_loss,
               "entropy": last.entropy, "approx_kl": float(np.mean([x.approx_kl for x in losses])) if losses else nan,
               "clip_fraction": float(np.mean([x.clip_fraction for x in losses])) if losses else nan}  # fmt: skip
        curve.append(row)
        if log and (update + 1) % 10 == 0:
            log(f"global policy update {update + 1}: coverage {row['coverage_m2']:.1f} m^2 over {len(finals)} episodes")
    report: dict[str, Any] = {
        "parameters": int(sum(p.numel() for p in policy.parameters())), "updates": cfg.ppo_updates,
        "macro_steps": cfg.ppo_updates * t_len * n_env, "seconds": round(time.perf_counter() - t0, 1), "curve": curve,
        "training": "PPO on ground-truth maps of the training houses, low-level execution simulated (CPU-sized deviation)",
    }
    if heldout:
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


def train_active_neural_slam(
    train_episodes: Sequence[Any], train_scenes: Mapping[str, Scene], cfg: ANSConfig, *,
    heldout_episodes: Sequence[Any] = (), heldout_scenes: Mapping[str, Scene] | None = None,
    depth_resolution: int = 128, log: Callable[[str], None] | None = None,
) -> ANSModels:
    """Collect views, train the mapper, the pose estimator and the global policy; with
    ``pose_source="auto"`` choose the pose source (see the module docstring). The held-out
    episodes (other houses) only feed the reports."""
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
