"""The classical PointNav baseline: map obstacles from depth, plan with D* Lite, follow the plan.

Per agent and step:

1. **Pose.** The simulator's pose (``batch.pose``), optionally with i.i.d. gaussian noise of
   ``pose_noise_std`` metres on x and y (a crude stand-in for odometry error). Only the map's
   extent, origin and resolution come from the scene, never its contents.
2. **Mapping.** Every depth pixel (z-depth, pinhole camera of the batch's ``VisualConfig``,
   zero pitch) closer than ``max_range`` is back-projected to a 3-D point; points higher than
   ``min_height`` and lower than ``max_height`` (not floor, not ceiling) mark their grid cell
   as an obstacle. Each point is pushed 3 cm further along its ray so that a hit on a wall
   face bins into the wall cell, not the free cell in front of it. A FORWARD that moved less
   than 5 cm (a bump) marks the cell just ahead. Unseen cells are free (optimistic planning).
3. **Costs.** Cells whose centre is closer than ``agent_radius + resolution / 2`` to an
   obstacle cell's centre are blocked -- the simulator's own collision rule
   (:func:`lingonav.world.geodesic.traversable_mask`), so a door the agent fits through stays
   open -- and cells within a further ``margin`` cost up to ``1 + penalty`` per metre, which
   keeps paths off the walls without closing gaps.
4. **Planning.** :class:`~lingonav.agents.dstar_lite.DStarLite` from the agent's cell to the
   goal's: a full (A*-like) search on the first step, then incremental repairs with only the
   cells whose cost changed.
5. **Following.** Head for the point ``lookahead`` metres along the path: turn (30 degrees)
   while the bearing error exceeds half a turn, else FORWARD; STOP within ``stop_radius`` of
   the goal (the goal's world position comes from the first GPS+compass reading and the pose).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lingonav.agents.dstar_lite import CostGrid, DStarLite
from lingonav.sim.grid_sim import GridAction
from lingonav.world.scene import Scene


@dataclass
class ClassicalConfig:
    """Options of :class:`ClassicalAgent`."""

    agent_radius: float = 0.18
    margin: float = 0.2
    penalty: float = 3.0
    max_range: float = 6.0
    min_height: float = 0.1
    max_height: float = 2.2
    lookahead: float = 0.5
    stop_radius: float = 0.2
    pose_noise_std: float = 0.0
    seed: int = 0


class ObstacleMap:
    """Observed obstacle cells of one episode and the planner costs derived from them."""

    def __init__(self, scene: Scene, config: ClassicalConfig) -> None:
        self.h, self.w = scene.shape
        self.origin = (float(scene.origin[0]), float(scene.origin[1]))
        self.res = float(scene.resolution)
        self.config = config
        self.obstacle = np.zeros((self.h, self.w), dtype=bool)
        self.blocked = np.zeros((self.h, self.w), dtype=bool)
        self.weight = np.ones((self.h, self.w))
        hard = config.agent_radius / self.res + 0.5  # in cells, the simulator's rule
        soft = hard + config.margin / self.res
        k = int(math.ceil(soft))
        dr, dc = np.mgrid[-k : k + 1, -k : k + 1]
        d = np.hypot(dr, dc)
        keep = d < soft
        self._off = np.stack([dr[keep], dc[keep]], axis=1)
        dk = d[keep]
        self._off_blocked = dk < hard - 1e-9
        self._off_weight = np.where(self._off_blocked, 1.0, 1.0 + config.penalty * (1.0 - (dk - hard) / (soft - hard)))

    def cell(self, x: float, y: float) -> tuple[int, int]:
        c = int(math.floor((x - self.origin[0]) / self.res))
        r = int(math.floor((y - self.origin[1]) / self.res))
        return min(max(r, 0), self.h - 1), min(max(c, 0), self.w - 1)

    def world(self, r: int, c: int) -> tuple[float, float]:
        return self.origin[0] + (c + 0.5) * self.res, self.origin[1] + (r + 0.5) * self.res

    def add_points(self, xy: np.ndarray) -> tuple[list[tuple[int, int]], list[bool], list[float]]:
        """Mark the cells of world points ``(N, 2)`` as obstacles; returns the cells whose
        blocked flag or weight changed, with the new values (what D* Lite must be told)."""
        if len(xy) == 0:
            return [], [], []
        c = np.floor((xy[:, 0] - self.origin[0]) / self.res).astype(np.int64)
        r = np.floor((xy[:, 1] - self.origin[1]) / self.res).astype(np.int64)
        ok = (r >= 0) & (r < self.h) & (c >= 0) & (c < self.w)
        cells = np.unique(np.stack([r[ok], c[ok]], axis=1), axis=0)
        if len(cells) == 0:
            return [], [], []
        new = cells[~self.obstacle[cells[:, 0], cells[:, 1]]]
        if len(new) == 0:
            return [], [], []
        self.obstacle[new[:, 0], new[:, 1]] = True
        rr = (new[:, None, 0] + self._off[None, :, 0]).reshape(-1)
        cc = (new[:, None, 1] + self._off[None, :, 1]).reshape(-1)
        blk = np.broadcast_to(self._off_blocked, (len(new), len(self._off))).reshape(-1)
        wt = np.broadcast_to(self._off_weight, (len(new), len(self._off))).reshape(-1)
        inb = (rr >= 0) & (rr < self.h) & (cc >= 0) & (cc < self.w)
        rr, cc, blk, wt = rr[inb], cc[inb], blk[inb], wt[inb]
        old_b = self.blocked.copy()
        old_w = self.weight.copy()
        self.blocked[rr[blk], cc[blk]] = True
        np.maximum.at(self.weight, (rr, cc), wt)
        changed = np.argwhere((self.blocked != old_b) | (self.weight != old_w))
        cl = [(int(a), int(b)) for a, b in changed]
        return cl, [bool(self.blocked[a, b]) for a, b in cl], [float(self.weight[a, b]) for a, b in cl]


def depth_to_points(
    depth: np.ndarray, x: float, y: float, heading: float, hfov_deg: float, camera_height: float,
    max_range: float, min_height: float, max_height: float, push: float = 0.03,
) -> np.ndarray:
    """World ``(x, y)`` of the obstacle points seen in one z-depth image ``(H, W)`` at zero pitch."""
    h, w = depth.shape
    t = math.tan(math.radians(hfov_deg) / 2.0)
    xn = (2.0 * (np.arange(w) + 0.5) / w - 1.0) * t  # right, per unit of z-depth
    yn = (1.0 - 2.0 * (np.arange(h) + 0.5) / h) * t * (h / w)  # up, per unit of z-depth
    z = depth
    height = camera_height + yn[:, None] * z
    keep = (z < max_range) & (height > min_height) & (height < max_height)
    if not keep.any():
        return np.zeros((0, 2))
    zk = z[keep]
    xr = np.broadcast_to(xn[None, :], z.shape)[keep]
    # Push along the horizontal ray so that a hit on a wall face lands inside the wall cell.
    scale = 1.0 + push / (zk * np.sqrt(1.0 + xr * xr))
    fwd = zk * scale
    right = xr * zk * scale
    sh, ch = math.sin(heading), math.cos(heading)
    wx = x + fwd * sh + right * ch
    wy = y + fwd * ch - right * sh
    return np.stack([wx, wy], axis=1)


class _Slot:
    def __init__(self, scene: Scene, config: ClassicalConfig) -> None:
        self.map = ObstacleMap(scene, config)
        self.planner: DStarLite | None = None
        self.goal: tuple[float, float] | None = None
        self.last_xy: np.ndarray | None = None
        self.last_action = -1
        self.replans = 0


class ClassicalAgent:
    """Map-and-plan PointNav agent with D* Lite (see the module docstring); needs ``depth``.

    Privileged: it reads the simulator's true pose (``batch.pose``) and the scene's map extent;
    tables name it "classical (oracle pose)".
    """

    name = "classical"
    privileged = ("pose", "scene_extent")

    def __init__(self, config: ClassicalConfig | None = None, name: str = "classical") -> None:
        self.config = config or ClassicalConfig()
        self.name = name
        self.slots: dict[int, _Slot] = {}
        self.rng = np.random.default_rng(self.config.seed)
        #: D* Lite vertex expansions over all episodes (first searches and repairs).
        self.expansions = 0

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            self.slots.pop(int(s), None)

    def _pose(self, batch: Any, b: int) -> tuple[np.ndarray, float]:
        xy, heading, _ = batch.pose(b)
        if self.config.pose_noise_std > 0:
            xy = xy + self.rng.normal(0.0, self.config.pose_noise_std, 2)
        return np.asarray(xy, dtype=float), float(heading)

    def act(self, observations: dict[str, np.ndarray], batch: Any) -> np.ndarray:
        if "depth" not in observations:
            raise ValueError("ClassicalAgent needs depth observations: VisualConfig(sensors=('depth',))")
        out = np.zeros(batch.num_slots, dtype=np.int64)
        for b in range(batch.num_slots):
            if batch.done[b] or batch.episodes[b] is None:
                continue
            out[b] = self._act_one(b, observations, batch)
        return out

    def _act_one(self, b: int, obs: dict[str, np.ndarray], batch: Any) -> int:
        cfg = self.config
        if b not in self.slots:
            ep = batch.episodes[b]
            self.slots[b] = _Slot(batch.scenes[ep.scene_id], cfg)
        st = self.slots[b]
        xy, heading = self._pose(batch, b)
        if st.goal is None:
            rho, phi = (float(v) for v in obs["pointgoal"][b])
            st.goal = (xy[0] + rho * math.sin(heading + phi), xy[1] + rho * math.cos(heading + phi))
        if math.dist(xy, st.goal) < cfg.stop_radius:
            return int(GridAction.STOP)
        vis = batch.visual
        pts = depth_to_points(
            np.asarray(obs["depth"][b])[..., 0], xy[0], xy[1], heading, vis.hfov_deg, vis.camera_height,
            cfg.max_range, cfg.min_height, cfg.max_height,
        )
        bumped = st.last_action == int(GridAction.FORWARD) and st.last_xy is not None and math.dist(xy, st.last_xy) < 0.05
        if bumped:
            ahead = cfg.agent_radius + 0.6 * st.map.res
            pts = np.concatenate([pts, [[xy[0] + ahead * math.sin(heading), xy[1] + ahead * math.cos(heading)]]])
        cells, blocked, weights = st.map.add_points(pts)
        here = st.map.cell(*xy)
        if st.planner is None:
            grid = CostGrid(st.map.blocked, st.map.weight, st.map.res)
            st.planner = DStarLite(grid, here, st.map.cell(*st.goal))
        else:
            st.planner.move_start(here)
            if cells:
                st.planner.update_cells(cells, blocked, weights)
                st.replans += 1
        before = st.planner.expansions
        path = st.planner.path()
        self.expansions += st.planner.expansions - before
        action = self._follow(st, xy, heading, path, batch)
        st.last_action = action
        st.last_xy = xy
        return action

    def _follow(self, st: _Slot, xy: np.ndarray, heading: float, path: list[tuple[int, int]], batch: Any) -> int:
        cfg = self.config
        if path:
            target = st.map.world(*path[-1])
            walked = 0.0
            prev = xy
            for cell in path[1:]:
                p = st.map.world(*cell)
                walked += math.dist(prev, p)
                prev = p
                if walked >= cfg.lookahead:
                    target = p
                    break
            if len(path) == 1 or math.dist(xy, st.goal) < cfg.lookahead:  # type: ignore[arg-type]
                target = st.goal  # type: ignore[assignment]
        else:
            target = st.goal  # no known route (map noise closed it): head straight for the goal
        bearing = math.atan2(target[0] - xy[0], target[1] - xy[1])  # type: ignore[index]
        err = (bearing - heading + math.pi) % (2 * math.pi) - math.pi
        half_turn = 0.5 * math.radians(batch.config.turn_angle_deg)
        if err > half_turn + 1e-6:
            return int(GridAction.TURN_RIGHT)
        if err < -half_turn - 1e-6:
            return int(GridAction.TURN_LEFT)
        return int(GridAction.FORWARD)
