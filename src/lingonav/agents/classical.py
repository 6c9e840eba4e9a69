"""The classical PointNav baseline: localise, map obstacles from depth, plan with D* Lite, follow.

Two agents share one pipeline and differ only in where the pose comes from:

* :class:`EstimatedPoseClassicalAgent` -- "classical (estimated pose)", **not privileged**: it
  sees its observations only. Its pose is dead reckoning from its own actions (the nominal
  0.25 m / 30 degree motions, which actuation noise and collisions make wrong) corrected every
  step by scan matching the depth scan against the map built so far.
* :class:`ClassicalAgent` -- "classical (oracle pose)", **privileged** (``privileged =
  ("pose",)``): it reads the simulator's true pose (``batch.pose``), optionally with i.i.d.
  gaussian noise of ``pose_noise_std`` metres on x and y.

Both read the goal once: from the first ``pointgoal`` reading of an episode (rho, phi, in
``pointgoal_convention``), at the start pose, so they work unchanged with the task's
``goal_sensor="start_only"`` (no GPS+compass after the start). Neither reads the scene: the
map is a fixed-size egocentric grid of ``map_size_m`` (grown to hold the goal when it is
farther) in the *episode frame* -- origin at the start position, +y along the start heading --
centred between the start and the goal, turned (``align_map``) so that the walls of the first
view, when it is clearly Manhattan, run along the grid as the world's walls do (a door keeps its
width in cells).

Per agent and step:

1. **Prediction.** The pose after the previous executed action by the nominal motion model
   (FORWARD ``forward_step`` metres ahead; a turn ``turn_angle_deg``; LOOK actions do not move).
2. **Scan.** Every depth pixel (z-depth, pinhole camera of ``hfov_deg`` at ``camera_height``,
   zero pitch: the agent's own calibration) between ``min_depth`` and ``max_range`` whose 3-D
   point is higher than ``min_height`` and lower than ``max_height`` is an obstacle point,
   pushed 3 cm further along its ray so that a hit on a wall face bins into the wall cell; the
   nearest such point of each image column forms a 2-D laser-like scan (for free space). For
   matching, :func:`band_scan` takes the median depth of each column's rows within
   ``match_band`` of the horizon (robust to per-pixel sensor noise).
3. **Localisation** (estimated pose only): correlative scan matching (Olson, "Real-time
   correlative scan matching", ICRA 2009) of the band scan's points within ``match_range``
   against the map, scored per point with an NDT likelihood (Biber & Strasser, IROS 2003):
   the gaussian of the hits of the nearest obstacle cell (their mean and covariance plus
   ``match_sigma^2 I``), ``match_unknown`` in never-observed space. A grid search over
   position and heading corrections of up to ``match_xy`` / ``match_deg`` around the
   prediction (coarse steps ``match_step_xy`` / ``match_step_deg``, then two refinements)
   maximises ``sum_i log(match_floor + L_i) / match_temper`` minus gaussian priors: odometry
   (``prior_xy``, ``prior_xy_turn`` after a turn, ``prior_theta_deg``) and, when the view is
   clearly Manhattan (:func:`wall_orientation` strength >= ``manhattan_min_r``), a heading
   cue of ``manhattan_sigma_deg`` that keeps the view's walls parallel to the map's (set by
   the first such view). The correction is kept when the window holds at least
   ``match_min_cells`` obstacle cells, the mean likelihood reaches ``match_min_score`` and
   the objective gains at least ``match_min_gain`` over the prediction.
4. **Mapping.** An occupancy grid in log-odds: the cells of the obstacle points gain
   ``log_odds_hit``; the cells along each column's ray, from ``free_from`` metres to 1.5 cells
   short of its nearest hit (or to ``max_range`` when there is none), lose ``log_odds_miss``
   (clamped to ``[log_odds_min, log_odds_max]``); a cell is an obstacle while its log-odds are
   positive, so a wall smeared by a pose error is cleared by later rays. Cells whose centre is
   within ``agent_radius - 0.7 resolution`` of the agent or the goal are free. A FORWARD after
   which the pose moved less than 5 cm (a bump) marks the cell just ahead.
5. **Costs.** Cells whose centre is closer than ``agent_radius + plan_slack + resolution / 2``
   to an obstacle cell's centre are blocked (with ``plan_slack = 0`` the simulator's own
   collision rule, :func:`lingonav.world.geodesic.traversable_mask`; the default -5 cm
   tolerates walls mapped a little thick, which would otherwise close doors that the agent
   just fits through), cells within a further ``margin`` cost up
   to ``1 + penalty`` per metre; recomputed with a distance transform around the changed cells.
   The agent's and the goal's own cells stay open (at the highest cost) even where the
   inflation would block them, so neither is walled in by its own contact with a wall.
6. **Planning.** :class:`~lingonav.agents.dstar_lite.DStarLite` from the agent's cell to the
   goal's: a full search on the first step, then incremental repairs of the changed cells.
   When no route is left (sensor noise or a pose error closed a door), every positive log-odds
   drops by ``forget_log_odds`` and the search restarts, up to ``forget_tries`` times per step.
7. **Following.** Head for the point ``lookahead`` metres along the path: turn while the
   bearing error exceeds half a turn (but never straight back after a turn when the target is
   within one turn: a wobbling heading estimate would otherwise oscillate), else FORWARD;
   STOP within ``stop_radius`` of the goal.

Measured (``lingonav bench pointnav``): with Redwood depth, 64x64 images are too coarse for
the matcher (heading errors of ~1.5 degrees per step); the benchmark runs both classical agents
on 128x128 depth.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from lingonav.agents.dstar_lite import CostGrid, DStarLite
from lingonav.agents.exploration import wrap_angle
from lingonav.sim.grid_sim import GridAction


@dataclass
class ClassicalConfig:
    """Options of the classical agents (see the module docstring)."""

    agent_radius: float = 0.18
    margin: float = 0.2
    plan_slack: float = -0.05  # metres added to the blocked radius (< 0: tolerate walls mapped a little thick)
    penalty: float = 3.0
    max_range: float = 6.0
    min_depth: float = 0.1
    min_height: float = 0.1
    max_height: float = 1.2  # about the robot's height: what hangs higher (a range hood) does not block it
    lookahead: float = 0.5
    stop_radius: float = 0.2
    # The agent's own knowledge of its body and camera (not read from the batch).
    forward_step: float = 0.25
    turn_angle_deg: float = 30.0
    hfov_deg: float = 90.0
    camera_height: float = 0.88
    pointgoal_convention: str = "lingonav"
    # The egocentric map.
    map_size_m: float = 40.0
    map_margin_m: float = 4.0
    resolution: float = 0.1
    log_odds_hit: float = 0.85
    log_odds_miss: float = 0.4
    log_odds_min: float = -2.0
    log_odds_max: float = 3.5
    free_from: float = 0.3
    forget_tries: int = 3  # when no route is left: forget this often, forget_log_odds each time
    forget_log_odds: float = 1.0
    # Scan matching (estimated pose only).
    match_range: float = 4.0
    match_band: float = 0.25
    match_xy: float = 0.3
    match_step_xy: float = 0.05
    match_deg: float = 12.0
    match_step_deg: float = 2.0
    match_sigma: float = 0.1
    match_unknown: float = 0.3
    match_floor: float = 0.05
    match_temper: float = 4.0
    match_min_cells: int = 10
    match_min_score: float = 0.3
    match_min_gain: float = 0.0
    prior_xy: float = 0.1
    prior_xy_turn: float = 0.03
    prior_theta_deg: float = 5.0
    prior_weight: float = 1.0
    # Manhattan-world heading cue (estimated pose only; 0 = off).
    manhattan_min_r: float = 0.7
    manhattan_sigma_deg: float = 1.5
    manhattan_span: int = 3
    align_map: bool = True  # turn the map frame so that the first view's walls run along the grid
    # Oracle pose only: i.i.d. gaussian noise on the true position (metres).
    pose_noise_std: float = 0.0
    seed: int = 0


def depth_to_points(
    depth: np.ndarray, x: float, y: float, heading: float, hfov_deg: float, camera_height: float,
    max_range: float, min_height: float, max_height: float, push: float = 0.03, min_depth: float = 0.05,
) -> np.ndarray:
    """World ``(x, y)`` of the obstacle points seen in one z-depth image ``(H, W)`` at zero pitch.

    Pixels with depth ``<= min_depth`` (no return, e.g. a noisy sensor's 0) are ignored.
    """
    f, r, _ = _agent_frame_points(depth, hfov_deg, camera_height, max_range, min_height, max_height, push, min_depth)
    return _to_world(f, r, x, y, heading)


def _agent_frame_points(
    depth: np.ndarray, hfov_deg: float, camera_height: float, max_range: float, min_height: float,
    max_height: float, push: float, min_depth: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(forward, right, column)`` of every obstacle pixel (agent frame, metres)."""
    h, w = depth.shape
    t = math.tan(math.radians(hfov_deg) / 2.0)
    xn = (2.0 * (np.arange(w) + 0.5) / w - 1.0) * t  # right, per unit of z-depth
    yn = (1.0 - 2.0 * (np.arange(h) + 0.5) / h) * t * (h / w)  # up, per unit of z-depth
    z = np.asarray(depth, dtype=np.float64)
    height = camera_height + yn[:, None] * z
    keep = (z > min_depth) & (z < max_range) & (height > min_height) & (height < max_height)
    if not keep.any():
        e = np.zeros(0)
        return e, e, np.zeros(0, dtype=np.int64)
    zk = z[keep]
    cols = np.broadcast_to(np.arange(w)[None, :], z.shape)[keep]
    xr = xn[cols]
    # Push along the horizontal ray so that a hit on a wall face lands inside the wall cell.
    scale = 1.0 + push / (zk * np.sqrt(1.0 + xr * xr))
    return zk * scale, xr * zk * scale, cols


def depth_scan(depth: np.ndarray, cfg: ClassicalConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What one depth image gives the map (:meth:`EgoMap.integrate`): its obstacle points in the
    agent frame, ``(forward, right)``, and the per-column free-space scan ``(scan_f, scan_r)``."""
    f, r, cols = _agent_frame_points(
        depth, cfg.hfov_deg, cfg.camera_height, cfg.max_range, cfg.min_height, cfg.max_height, 0.03, cfg.min_depth
    )
    scan_f, scan_r = _column_scan(f, r, cols, depth.shape[1])
    return f, r, scan_f, scan_r


def _to_world(f: np.ndarray, r: np.ndarray, x: float, y: float, heading: float) -> np.ndarray:
    sh, ch = math.sin(heading), math.cos(heading)
    return np.stack([x + f * sh + r * ch, y + f * ch - r * sh], axis=1)


def band_scan(
    depth: np.ndarray, hfov_deg: float, max_range: float, min_depth: float, band: float, push: float = 0.03
) -> tuple[np.ndarray, np.ndarray]:
    """A 2-D scan at camera height for matching: per image column, the median z-depth of the
    rows within ``band`` (a fraction of the image height) of the horizon, where every return
    is a wall or a tall object at about camera height; robust to per-pixel sensor noise.
    Returns ``(forward, right)`` per column (nan where under half the band's pixels return).
    """
    h, w = depth.shape
    k = max(1, int(round(band * h / 2)))
    rows = np.asarray(depth, dtype=np.float64)[h // 2 - k : h // 2 + k]
    valid = (rows > min_depth) & (rows < max_range)
    z = np.where(valid, rows, np.nan)
    enough = valid.sum(0) * 2 >= len(rows)
    zm = np.full(w, np.nan)
    if enough.any():
        zm[enough] = np.nanmedian(z[:, enough], axis=0)
    t = math.tan(math.radians(hfov_deg) / 2.0)
    xn = (2.0 * (np.arange(w) + 0.5) / w - 1.0) * t
    scale = 1.0 + push / (zm * np.sqrt(1.0 + xn * xn))
    return zm * scale, xn * zm * scale


def _column_scan(f: np.ndarray, r: np.ndarray, cols: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The nearest obstacle point of each column: ``(forward, right)`` arrays of ``width`` (nan: none)."""
    rng = np.hypot(f, r)
    best = np.full(width, np.inf)
    np.minimum.at(best, cols, rng)
    out_f = np.full(width, np.nan)
    out_r = np.full(width, np.nan)
    hit = np.isfinite(best)
    if hit.any():
        is_best = rng == best[cols]
        out_f[cols[is_best]] = f[is_best]
        out_r[cols[is_best]] = r[is_best]
    return out_f, out_r


class _Likelihood:
    """Scan-matching likelihood of points near one window of an :class:`EgoMap`.

    ``L(q) = exp(-(q - m)^T S^-1 (q - m) / 2)`` where ``m`` and ``S`` are the mean and the
    covariance (plus ``sigma^2 I``) of the hits of the obstacle cell nearest to ``q``'s cell:
    sub-cell accurate, and point-to-line along walls; never-observed cells away from
    obstacles give the neutral ``match_unknown``.
    """

    def __init__(
        self, emap: EgoMap, r0: int, c0: int, nearest: np.ndarray, inv_cov: np.ndarray, unknown: np.ndarray
    ) -> None:
        self.res = emap.res
        self.ox = emap.origin[0] + c0 * emap.res
        self.oy = emap.origin[1] + r0 * emap.res
        self.h, self.w = unknown.shape
        # Flat lookups; one extra entry (index h * w) stands for "outside the window".
        self.mx = np.append(nearest[..., 0].ravel(), 0.0)
        self.my = np.append(nearest[..., 1].ravel(), 0.0)
        self.ixx = np.append(0.5 * inv_cov[..., 0].ravel(), 0.0)
        self.ixy = np.append(inv_cov[..., 1].ravel(), 0.0)
        self.iyy = np.append(0.5 * inv_cov[..., 2].ravel(), 0.0)
        self.unknown = np.append(unknown.ravel(), True)
        self.l_unknown = emap.config.match_unknown

    def __call__(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        c = ((px - self.ox) * (1.0 / self.res)).astype(np.int64)  # truncation = floor inside the window
        r = ((py - self.oy) * (1.0 / self.res)).astype(np.int64)
        outside = (r < 0) | (r >= self.h) | (c < 0) | (c >= self.w) | (px < self.ox) | (py < self.oy)
        idx = np.where(outside, self.h * self.w, r * self.w + c)
        dx = px - self.mx.take(idx)
        dy = py - self.my.take(idx)
        lik = np.exp(-(self.ixx.take(idx) * dx * dx + self.ixy.take(idx) * dx * dy + self.iyy.take(idx) * dy * dy))
        return np.where(self.unknown.take(idx), self.l_unknown, lik)


def wall_orientation(scan_f: np.ndarray, scan_r: np.ndarray, span: int = 3) -> tuple[float, float]:
    """Dominant wall direction of a column scan, modulo 90 degrees, in the agent frame.

    Segments join the scan points of columns ``i`` and ``i + span`` (both hit, at most 0.5 m
    apart); with ``a`` the segment angle ``atan2(right, forward)`` and ``w`` its length, returns
    ``(angle(sum w e^{4ia}) / 4, |sum w e^{4ia}| / sum w)``: the orientation and how Manhattan
    the view is (1 = every segment parallel or perpendicular). ``(nan, 0)`` for fewer than 5 segments.
    """
    df = scan_f[span:] - scan_f[:-span]
    dr = scan_r[span:] - scan_r[:-span]
    length = np.hypot(df, dr)
    ok = np.isfinite(length) & (length < 0.5) & (length > 0)
    if ok.sum() < 5:
        return math.nan, 0.0
    a = np.arctan2(dr[ok], df[ok])
    w = length[ok]
    z = (w * np.exp(4j * a)).sum() / w.sum()
    return float(np.angle(z) / 4.0), float(abs(z))


def _fold90(a: float) -> float:
    """``a`` wrapped to ``[-45, 45)`` degrees (radians)."""
    q = math.pi / 2
    return (a + q / 2) % q - q / 2


class EgoMap:
    """A fixed-size occupancy grid in the episode frame and the planner costs derived from it.

    ``origin`` is the world (episode-frame) position of the grid's corner; cell ``(r, c)``
    spans ``[origin + (c, r) * res, origin + (c + 1, r + 1) * res)``.
    """

    def __init__(self, shape: tuple[int, int], origin: tuple[float, float], config: ClassicalConfig) -> None:
        self.h, self.w = shape
        self.origin = (float(origin[0]), float(origin[1]))
        self.res = float(config.resolution)
        self.config = config
        self.log_odds = np.zeros((self.h, self.w), dtype=np.float32)
        self.seen = np.zeros((self.h, self.w), dtype=bool)
        # Running mean of the hit points of each cell (sub-cell surface positions for matching).
        self.centroid = np.zeros((self.h, self.w, 2), dtype=np.float64)
        self.second = np.zeros((self.h, self.w, 3), dtype=np.float64)  # running mean of xx, xy, yy
        self.hit_count = np.zeros((self.h, self.w), dtype=np.float32)
        self.obstacle = np.zeros((self.h, self.w), dtype=bool)
        self.blocked = np.zeros((self.h, self.w), dtype=bool)
        self.weight = np.ones((self.h, self.w))
        self.forced = np.zeros((self.h, self.w), dtype=bool)  # cells kept open around the agent and the goal
        self._forced_any = False
        self.hard = (config.agent_radius + config.plan_slack) / self.res + 0.5  # in cells: the simulator's rule, plus slack
        self.soft = self.hard + config.margin / self.res
        self.pad = int(math.ceil(self.soft)) + 1

    @classmethod
    def around(cls, start: tuple[float, float], goal: tuple[float, float], config: ClassicalConfig) -> EgoMap:
        """A map of ``map_size_m`` (more if the goal needs it) centred between ``start`` and ``goal``."""
        d = math.dist(start, goal)
        size = max(config.map_size_m, d + 2.0 * config.map_margin_m)
        n = int(math.ceil(size / config.resolution))
        cx, cy = (start[0] + goal[0]) / 2.0, (start[1] + goal[1]) / 2.0
        return cls((n, n), (cx - n * config.resolution / 2.0, cy - n * config.resolution / 2.0), config)

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows, columns and in-grid mask of world points ``(N, 2)``."""
        c = np.floor((xy[:, 0] - self.origin[0]) / self.res).astype(np.int64)
        r = np.floor((xy[:, 1] - self.origin[1]) / self.res).astype(np.int64)
        ok = (r >= 0) & (r < self.h) & (c >= 0) & (c < self.w)
        return r, c, ok

    def cell(self, x: float, y: float) -> tuple[int, int]:
        c = int(math.floor((x - self.origin[0]) / self.res))
        r = int(math.floor((y - self.origin[1]) / self.res))
        return min(max(r, 0), self.h - 1), min(max(c, 0), self.w - 1)

    def world(self, r: int, c: int) -> tuple[float, float]:
        return self.origin[0] + (c + 0.5) * self.res, self.origin[1] + (r + 0.5) * self.res

    # --- localisation ---------------------------------------------------------------
    def likelihood_window(self, x: float, y: float, half: float) -> _Likelihood | None:
        """The scan-matching likelihood on the window of ``half`` metres around ``(x, y)``, or
        ``None`` when it holds fewer than ``match_min_cells`` obstacle cells."""
        r, c = self.cell(x, y)
        k = int(math.ceil(half / self.res))
        r0, r1 = max(0, r - k), min(self.h, r + k + 1)
        c0, c1 = max(0, c - k), min(self.w, c + k + 1)
        obs = self.obstacle[r0:r1, c0:c1]
        if int(obs.sum()) < self.config.match_min_cells:
            return None
        d, (ir, ic) = ndimage.distance_transform_edt(~obs, return_indices=True)
        cent = self.centroid[r0:r1, c0:c1]
        mom = self.second[r0:r1, c0:c1]
        s2 = self.config.match_sigma**2
        # Each obstacle cell's hits as a gaussian (NDT, Biber & Strasser 2003): covariance of the
        # hits plus sigma^2 I, so a wall cell scores the distance across the wall, not along it.
        cxx = mom[..., 0] - cent[..., 0] ** 2 + s2
        cxy = mom[..., 1] - cent[..., 0] * cent[..., 1]
        cyy = mom[..., 2] - cent[..., 1] ** 2 + s2
        det = np.maximum(cxx * cyy - cxy * cxy, s2 * s2)
        inv = np.stack([cyy / det, -cxy / det, cxx / det], axis=-1)
        unknown = ~self.seen[r0:r1, c0:c1] & (d * self.res > 2.0 * self.config.match_sigma)
        return _Likelihood(self, r0, c0, cent[ir, ic], inv[ir, ic], unknown)

    # --- mapping --------------------------------------------------------------------
    def integrate(
        self, pts: np.ndarray, pose: tuple[float, float, float], scan_f: np.ndarray, scan_r: np.ndarray,
        extra_hits: np.ndarray | None = None, free_at: tuple[float, float] | None = None,
    ) -> tuple[list[tuple[int, int]], list[bool], list[float]]:
        """Add one scan taken at ``pose`` (obstacle points ``pts`` in the map frame, column scan in
        the agent frame); returns the cells whose blocked flag or weight changed, with their new
        values (what D* Lite must be told)."""
        cfg = self.config
        x, y, h = pose
        touched_r: list[np.ndarray] = []
        touched_c: list[np.ndarray] = []
        # Free space along each column's ray, stopping 1.5 cells short of its hit.
        rng = np.hypot(scan_f, scan_r)
        ang = np.arctan2(scan_r, scan_f)
        w = len(scan_f)
        t = math.tan(math.radians(cfg.hfov_deg) / 2.0)
        col_ang = np.arctan((2.0 * (np.arange(w) + 0.5) / w - 1.0) * t)
        ang = np.where(np.isfinite(ang), ang, col_ang)
        stop = np.where(np.isfinite(rng), rng - 1.5 * self.res, cfg.max_range)
        step = 0.5 * self.res
        n_s = int(math.ceil(cfg.max_range / step))
        s = cfg.free_from + step * np.arange(n_s)
        use = s[None, :] < stop[:, None]
        if use.any():
            a = (h + ang)[:, None]
            fx = x + s[None, :] * np.sin(a)
            fy = y + s[None, :] * np.cos(a)
            fr, fc, ok = self.cells(np.stack([fx[use], fy[use]], axis=1))
            ok_cells = np.unique(fr[ok] * self.w + fc[ok])
            rr, cc = np.divmod(ok_cells, self.w)
            self.log_odds[rr, cc] -= cfg.log_odds_miss
            touched_r.append(rr)
            touched_c.append(cc)
        # Hits (after the misses, so a cell both seen and passed is an obstacle this frame).
        all_pts = pts if extra_hits is None or len(extra_hits) == 0 else np.concatenate([pts, extra_hits])
        if len(all_pts):
            hr, hc, ok = self.cells(all_pts)
            flat = hr[ok] * self.w + hc[ok]
            cells, inv, cnt = np.unique(flat, return_inverse=True, return_counts=True)
            rr, cc = np.divmod(cells, self.w)
            self.log_odds[rr, cc] += cfg.log_odds_hit
            # this frame's mean hit point per cell, folded into a running mean (at most 10 frames deep)
            p_ok = all_pts[ok]
            sums = np.zeros((len(cells), 5))
            np.add.at(sums, inv, np.stack([p_ok[:, 0], p_ok[:, 1], p_ok[:, 0] ** 2, p_ok[:, 0] * p_ok[:, 1], p_ok[:, 1] ** 2], 1))
            mean = sums / cnt[:, None]
            n = (np.minimum(self.hit_count[rr, cc], 9.0) + 1.0)[:, None]
            self.centroid[rr, cc] += (mean[:, :2] - self.centroid[rr, cc]) / n
            self.second[rr, cc] += (mean[:, 2:] - self.second[rr, cc]) / n
            self.hit_count[rr, cc] = n[:, 0]
            touched_r.append(rr)
            touched_c.append(cc)
        # Cells whose centre is this close to the agent (or the navigable goal) hold no obstacle.
        forced_r, forced_c = [], []
        for px, py in ((x, y), *(() if free_at is None else (free_at,))):
            rr, cc = self._disc(px, py, max(0.0, cfg.agent_radius - 0.7 * self.res))
            self.log_odds[rr, cc] = np.minimum(self.log_odds[rr, cc], cfg.log_odds_min)
            touched_r.append(rr)
            touched_c.append(cc)
            # ... and the planner may always leave them: their own cell stays open (at the
            # highest cost) even when the inflation would block it, so a start or goal pressed
            # against a wall is never walled in.
            r_, c_ = self.cell(px, py)
            forced_r.append(np.array([r_]))
            forced_c.append(np.array([c_]))
        tr = np.concatenate(touched_r) if touched_r else np.zeros(0, dtype=np.int64)
        tc = np.concatenate(touched_c) if touched_c else np.zeros(0, dtype=np.int64)
        self.log_odds[tr, tc] = np.clip(self.log_odds[tr, tc], cfg.log_odds_min, cfg.log_odds_max)
        self.seen[tr, tc] = True
        new_obs = self.log_odds[tr, tc] > 0
        flip = new_obs != self.obstacle[tr, tc]
        self.obstacle[tr[flip], tc[flip]] = new_obs[flip]
        # the forced-open cells: last step's and this step's
        old_r, old_c = np.nonzero(self.forced) if self._forced_any else (np.zeros(0, np.int64), np.zeros(0, np.int64))
        fr, fc = np.concatenate(forced_r), np.concatenate(forced_c)
        self.forced[old_r, old_c] = False
        self.forced[fr, fc] = True
        self._forced_any = len(fr) > 0
        rows = np.concatenate([tr[flip], old_r, fr])
        cols = np.concatenate([tc[flip], old_c, fc])
        if len(rows) == 0:
            return [], [], []
        return self._recost(int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max()))

    def forget(self, amount: float) -> None:
        """Lower every positive log-odds by ``amount`` (obstacles seen only a little become free)
        and recompute all costs."""
        pos = self.log_odds > 0
        self.log_odds[pos] = np.maximum(self.log_odds[pos] - amount, 0.0)
        self.obstacle = self.log_odds > 0
        self._recost(0, self.h - 1, 0, self.w - 1)

    def _disc(self, x: float, y: float, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the cells whose centre is within ``radius`` of ``(x, y)``."""
        k = int(math.ceil(radius / self.res)) + 1
        r0, c0 = self.cell(x, y)
        dr, dc = np.mgrid[-k : k + 1, -k : k + 1]
        rr = r0 + dr.ravel()
        cc = c0 + dc.ravel()
        cxw, cyw = self.origin[0] + (cc + 0.5) * self.res, self.origin[1] + (rr + 0.5) * self.res
        inside = (rr >= 0) & (rr < self.h) & (cc >= 0) & (cc < self.w) & (np.hypot(cxw - x, cyw - y) <= radius)
        return rr[inside], cc[inside]

    def _recost(self, r0: int, r1: int, c0: int, c1: int) -> tuple[list[tuple[int, int]], list[bool], list[float]]:
        """Recompute blocked flags and weights of the cells within ``soft`` of rows ``r0..r1``,
        columns ``c0..c1`` (inclusive); return the changes."""
        p = self.pad
        # Cells whose cost may change, and the obstacles that may affect them.
        a0, a1 = max(0, r0 - p), min(self.h, r1 + p + 1)
        b0, b1 = max(0, c0 - p), min(self.w, c1 + p + 1)
        e0, e1 = max(0, a0 - p), min(self.h, a1 + p)
        f0, f1 = max(0, b0 - p), min(self.w, b1 + p)
        obs = self.obstacle[e0:e1, f0:f1]
        if obs.any():
            d = ndimage.distance_transform_edt(~obs)[a0 - e0 : a1 - e0, b0 - f0 : b1 - f0]
        else:
            d = np.full((a1 - a0, b1 - b0), np.inf)
        blk = d < self.hard - 1e-9
        cfg = self.config
        with np.errstate(invalid="ignore"):
            wt = np.where(
                blk | (d >= self.soft), 1.0, 1.0 + cfg.penalty * (1.0 - (d - self.hard) / (self.soft - self.hard))
            )
        forced = self.forced[a0:a1, b0:b1] & blk
        blk = blk & ~forced
        wt = np.where(forced, 1.0 + cfg.penalty, wt)
        old_b = self.blocked[a0:a1, b0:b1]
        old_w = self.weight[a0:a1, b0:b1]
        changed = np.argwhere((blk != old_b) | (wt != old_w))
        self.blocked[a0:a1, b0:b1] = blk
        self.weight[a0:a1, b0:b1] = wt
        cl = [(int(a0 + i), int(b0 + j)) for i, j in changed]
        return cl, [bool(blk[i, j]) for i, j in changed], [float(wt[i, j]) for i, j in changed]


def match_scan(
    emap: EgoMap, scan: np.ndarray, pose: tuple[float, float, float], config: ClassicalConfig,
    heading_hint: float | None = None, prior_xy: float | None = None,
) -> tuple[tuple[float, float, float], float]:
    """Correlative scan matching of agent-frame scan points ``(N, 2)`` (forward, right) around
    the predicted ``pose`` (see the module docstring); returns the best pose and the mean
    likelihood of its points, or ``pose`` and ``-1`` when the map or the scan is too thin.
    ``heading_hint`` (radians) adds a gaussian heading prior of ``manhattan_sigma_deg``;
    ``prior_xy`` replaces ``config.prior_xy`` (a turn barely translates)."""
    x, y, h = pose
    sm2 = math.radians(config.manhattan_sigma_deg) ** 2
    rng_ = np.hypot(scan[:, 0], scan[:, 1]) if len(scan) else np.zeros(0)
    scan = scan[rng_ <= config.match_range]
    if len(scan) < 8:
        return pose, -1.0
    lik = emap.likelihood_window(x, y, config.match_range + config.match_xy + 0.5)
    if lik is None:
        return pose, -1.0
    sx2, st2 = (config.prior_xy if prior_xy is None else prior_xy) ** 2, math.radians(config.prior_theta_deg) ** 2
    f, r = scan[:, 0], scan[:, 1]
    temper = 1.0 / config.match_temper
    floor = config.match_floor

    def search(
        cx: float, cy: float, ch: float, dxy: np.ndarray, dth: np.ndarray, every: int = 1
    ) -> tuple[float, float, float]:
        best = (-np.inf, cx, cy, ch)
        fs, rs = f[::every], r[::every]
        w_pts = temper * every  # the subsampled sum stands for the whole scan
        gx, gy = np.meshgrid(dxy, dxy, indexing="ij")
        gx, gy = cx + gx.ravel(), cy + gy.ravel()
        prior_xy = 0.5 * ((gx - x) ** 2 + (gy - y) ** 2) / sx2
        for dt in dth:
            hd = ch + dt
            sh, chh = math.sin(hd), math.cos(hd)
            val = np.log(floor + lik(gx[:, None] + (fs * sh + rs * chh)[None, :], gy[:, None] + (fs * chh - rs * sh)[None, :]))
            tt = wrap_angle(hd - h)
            th = 0.0 if heading_hint is None else 0.5 * wrap_angle(hd - heading_hint) ** 2 / sm2
            score = w_pts * val.sum(1) - config.prior_weight * (prior_xy + 0.5 * tt * tt / st2 + th)
            k = int(np.argmax(score))
            if score[k] > best[0]:
                best = (float(score[k]), float(gx[k]), float(gy[k]), hd)
        return best[1], best[2], best[3]

    # Coarse to fine: the whole window on a grid of match_step_xy / match_step_deg (with a
    # subsample of the points), then two refinements at half the step around the best so far.
    sxy, sth = config.match_step_xy, math.radians(config.match_step_deg)
    md = math.radians(config.match_deg)
    coarse_every = max(1, len(scan) // 32)  # at most ~32 points for the wide search
    bx, by, bh = search(
        x, y, h, np.arange(-config.match_xy, config.match_xy + 1e-9, sxy), np.arange(-md, md + 1e-9, sth), coarse_every
    )
    for _ in range(2):
        sxy, sth = sxy / 2, sth / 2
        bx, by, bh = search(bx, by, bh, np.array([-sxy, 0.0, sxy]), np.array([-sth, 0.0, sth]))
    def fit(px: float, py: float, ph: float) -> np.ndarray:
        sh, chh = math.sin(ph), math.cos(ph)
        return lik(px + f * sh + r * chh, py + f * chh - r * sh)

    best = fit(bx, by, bh)
    m = float(best.mean())  # how well the scan fits at all
    # Likelihood-ratio test against the prediction: move only on clear evidence.
    def prior(px: float, py: float, ph: float) -> float:
        tt = wrap_angle(ph - h)
        th = 0.0 if heading_hint is None else 0.5 * wrap_angle(ph - heading_hint) ** 2 / sm2
        return config.prior_weight * (0.5 * ((px - x) ** 2 + (py - y) ** 2) / sx2 + 0.5 * tt * tt / st2 + th)

    gain = temper * float(np.log(floor + best).sum() - np.log(floor + fit(x, y, h)).sum()) - prior(bx, by, bh) + prior(x, y, h)
    if m < config.match_min_score or gain < config.match_min_gain:
        return pose, m
    return (bx, by, bh % (2 * math.pi)), m


class _Slot:
    def __init__(self) -> None:
        self.map: EgoMap | None = None
        self.planner: DStarLite | None = None
        self.goal: tuple[float, float] | None = None
        self.pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # in the episode frame
        self.last_xy: tuple[float, float] | None = None
        self.last_action = -1
        self.replans = 0
        self.matched = 0
        self.forgets = 0
        self.done = False
        self.wall_ref: float | None = None  # map-frame wall orientation (mod 90 degrees)
        self.frame = 0.0  # heading of the start in the map frame


class _ClassicalBase:
    """The shared pipeline; subclasses say where the pose comes from."""

    name = "classical"

    def __init__(self, config: ClassicalConfig | None = None, name: str | None = None) -> None:
        self.config = config or ClassicalConfig()
        if name is not None:
            self.name = name
        self.slots: dict[int, _Slot] = {}
        #: D* Lite vertex expansions over all episodes (first searches and repairs).
        self.expansions = 0

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            self.slots[int(s)] = _Slot()

    def record_taken(self, actions: np.ndarray) -> None:
        """The actions actually executed (a DAgger-style mixture may override ours)."""
        for b, st in self.slots.items():
            if b < len(actions):
                st.last_action = int(actions[b])

    def _goal_from_pointgoal(self, rho: float, phi: float, frame: float = 0.0) -> tuple[float, float]:
        """The goal in the map frame from the first reading (the start heading is ``frame``)."""
        if self.config.pointgoal_convention == "habitat":
            phi = -phi
        return rho * math.sin(phi + frame), rho * math.cos(phi + frame)

    @staticmethod
    def _in_map_frame(pose: tuple[float, float, float], frame: float) -> tuple[float, float, float]:
        """An episode-frame pose (start heading 0) in the map frame (start heading ``frame``):
        rotated clockwise by ``frame``."""
        x, y, h = pose
        c, s = math.cos(frame), math.sin(frame)
        return x * c + y * s, -x * s + y * c, (h + frame) % (2 * math.pi)

    def _step_slot(self, b: int, obs: Mapping[str, np.ndarray], pose: tuple[float, float, float] | None) -> int:
        """One step of slot ``b``; ``pose`` is the oracle's (episode frame), or ``None`` to estimate it."""
        cfg = self.config
        st = self.slots.setdefault(b, _Slot())
        if st.done:
            return int(GridAction.STOP)
        depth = np.asarray(obs["depth"][b])[..., 0]
        f, r, scan_f, scan_r = depth_scan(depth, cfg)
        first = st.map is None
        if first:
            # The map frame: the start at the origin, heading turned so that the first view's
            # walls (when it is clearly Manhattan) run along the grid, as the world's do.
            mf, mr = band_scan(depth, cfg.hfov_deg, cfg.max_range, cfg.min_depth, cfg.match_band)
            psi, strength = wall_orientation(mf, mr, cfg.manhattan_span)
            st.frame = _fold90(-psi) if cfg.align_map and strength >= cfg.manhattan_min_r > 0 else 0.0
            rho, phi = (float(v) for v in obs["pointgoal"][b])
            st.goal = self._goal_from_pointgoal(rho, phi, st.frame)
            st.map = EgoMap.around((0.0, 0.0), st.goal, cfg)
            st.pose = self._in_map_frame(pose, st.frame) if pose is not None else (0.0, 0.0, st.frame)
        else:
            if pose is not None:
                st.pose = self._in_map_frame(pose, st.frame)
            else:
                st.pose = self._predict(st.pose, st.last_action)
                mf, mr = band_scan(depth, cfg.hfov_deg, cfg.max_range, cfg.min_depth, cfg.match_band)
                hit = np.isfinite(mf)
                scan = np.stack([mf[hit], mr[hit]], axis=1)
                hint = self._heading_hint(st, mf, mr)
                turned = st.last_action in (int(GridAction.TURN_LEFT), int(GridAction.TURN_RIGHT))
                st.pose, score = match_scan(st.map, scan, st.pose, cfg, hint, cfg.prior_xy_turn if turned else None)  # type: ignore[arg-type]
                st.matched += score >= cfg.match_min_score
        if pose is None and st.wall_ref is None:
            mf, mr = band_scan(depth, cfg.hfov_deg, cfg.max_range, cfg.min_depth, cfg.match_band)
            self._heading_hint(st, mf, mr, set_reference=True)
        x, y, h = st.pose
        emap = st.map
        assert emap is not None and st.goal is not None
        if math.dist((x, y), st.goal) < cfg.stop_radius:
            st.done = True
            return int(GridAction.STOP)
        pts = _to_world(f, r, x, y, h)
        extra = None
        bumped = st.last_action == int(GridAction.FORWARD) and st.last_xy is not None and math.dist((x, y), st.last_xy) < 0.05
        if bumped:
            ahead = cfg.agent_radius + 0.6 * emap.res
            extra = np.array([[x + ahead * math.sin(h), y + ahead * math.cos(h)]])
        cells, blocked, weights = emap.integrate(pts, st.pose, scan_f, scan_r, extra, st.goal)
        here = emap.cell(x, y)
        if st.planner is None:
            st.planner = DStarLite(CostGrid(emap.blocked, emap.weight, emap.res), here, emap.cell(*st.goal))
        else:
            st.planner.move_start(here)
            if cells:
                st.planner.update_cells(cells, blocked, weights)
                st.replans += 1
        before = st.planner.expansions
        path = st.planner.path()
        self.expansions += st.planner.expansions - before
        for _ in range(cfg.forget_tries if not path else 0):
            # No route: the map has closed every way to the goal (a door narrowed by sensor noise
            # or a pose error). Forget the weakest obstacle evidence and plan afresh.
            emap.forget(cfg.forget_log_odds)
            st.planner = DStarLite(CostGrid(emap.blocked, emap.weight, emap.res), here, emap.cell(*st.goal))
            path = st.planner.path()
            self.expansions += st.planner.expansions
            st.forgets += 1
            if path:
                break
        action = self._follow(st, (x, y), h, path)
        st.last_action = action
        st.last_xy = (x, y)
        if action == int(GridAction.STOP):
            st.done = True
        return action

    def _heading_hint(
        self, st: _Slot, scan_f: np.ndarray, scan_r: np.ndarray, set_reference: bool = False
    ) -> float | None:
        """Manhattan-world heading cue: the heading nearest the estimate that puts this view's
        dominant wall direction on the map's (set from the first clearly Manhattan view)."""
        cfg = self.config
        if cfg.manhattan_min_r <= 0:
            return None
        psi, strength = wall_orientation(scan_f, scan_r, cfg.manhattan_span)
        if strength < cfg.manhattan_min_r:
            return None
        # The agent-frame direction at angle psi (forward towards right) points, in the map
        # frame, at pi/2 - h - psi counter-clockwise from +x.
        h = st.pose[2]
        if st.wall_ref is None:
            if set_reference:
                st.wall_ref = _fold90(math.pi / 2 - h - psi)
            return None
        if set_reference:
            return None
        return h + _fold90(math.pi / 2 - h - psi - st.wall_ref)

    def _predict(self, pose: tuple[float, float, float], action: int) -> tuple[float, float, float]:
        """Dead reckoning: the nominal motion of ``action`` from ``pose``."""
        x, y, h = pose
        cfg = self.config
        if action == int(GridAction.FORWARD):
            return x + cfg.forward_step * math.sin(h), y + cfg.forward_step * math.cos(h), h
        if action == int(GridAction.TURN_LEFT):
            return x, y, (h - math.radians(cfg.turn_angle_deg)) % (2 * math.pi)
        if action == int(GridAction.TURN_RIGHT):
            return x, y, (h + math.radians(cfg.turn_angle_deg)) % (2 * math.pi)
        return pose

    def _follow(self, st: _Slot, xy: tuple[float, float], heading: float, path: list[tuple[int, int]]) -> int:
        cfg = self.config
        emap = st.map
        assert emap is not None and st.goal is not None
        if path:
            target = emap.world(*path[-1])
            walked = 0.0
            prev = xy
            for cell in path[1:]:
                p = emap.world(*cell)
                walked += math.dist(prev, p)
                prev = p
                if walked >= cfg.lookahead:
                    target = p
                    break
            if len(path) == 1 or math.dist(xy, st.goal) < cfg.lookahead:
                target = st.goal
        else:
            target = st.goal  # no known route (map noise closed it): head straight for the goal
        bearing = math.atan2(target[0] - xy[0], target[1] - xy[1])
        err = wrap_angle(bearing - heading)
        turn = math.radians(cfg.turn_angle_deg)
        half_turn = 0.5 * turn
        action = int(GridAction.FORWARD)
        if err > half_turn + 1e-6:
            action = int(GridAction.TURN_RIGHT)
        elif err < -half_turn - 1e-6:
            action = int(GridAction.TURN_LEFT)
        # Never undo the turn just made when the target is within one turn: a heading estimate
        # that wobbles by a degree around the half-turn threshold would otherwise turn back
        # and forth for ever; moving on changes the geometry instead.
        undo = {int(GridAction.TURN_RIGHT): int(GridAction.TURN_LEFT), int(GridAction.TURN_LEFT): int(GridAction.TURN_RIGHT)}
        if undo.get(action) == st.last_action and abs(err) < turn:
            action = int(GridAction.FORWARD)
        return action


class EstimatedPoseClassicalAgent(_ClassicalBase):
    """"classical (estimated pose)": map-and-plan from depth with its own localisation (dead
    reckoning + scan matching); sees only ``depth`` and the first ``pointgoal`` reading.

    Not privileged: ``act(observations)``. :meth:`pose_estimate` gives its current belief
    (episode frame) for diagnostics.
    """

    name = "classical (estimated pose)"
    privileged: tuple[str, ...] = ()

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        if "depth" not in observations:
            raise ValueError("EstimatedPoseClassicalAgent needs depth observations: VisualConfig(sensors=('depth',))")
        n = len(observations["pointgoal"])
        out = np.zeros(n, dtype=np.int64)
        for b in range(n):
            out[b] = self._step_slot(b, observations, None)
        return out

    def pose_estimate(self, slot: int) -> tuple[float, float, float]:
        """The believed ``(x, y, heading)`` of ``slot`` in its episode frame (start at the origin, facing +y)."""
        st = self.slots[slot]
        x, y, h = st.pose
        c, s = math.cos(st.frame), math.sin(st.frame)
        return x * c - y * s, x * s + y * c, (h - st.frame) % (2 * math.pi)


class ClassicalAgent(_ClassicalBase):
    """"classical (oracle pose)": the same pipeline on the simulator's true pose.

    Privileged: it reads ``batch.pose`` (converted to the episode frame of its first reading);
    every table marks it.
    """

    name = "classical (oracle pose)"
    privileged = ("pose",)

    def __init__(self, config: ClassicalConfig | None = None, name: str | None = None) -> None:
        super().__init__(config, name)
        self.rng = np.random.default_rng(self.config.seed)
        self._starts: dict[int, tuple[float, float, float]] = {}

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        super().reset(mask, episode_ids)
        for s in np.flatnonzero(mask):
            self._starts.pop(int(s), None)

    def _pose(self, batch: Any, b: int) -> tuple[float, float, float]:
        xy, heading, _ = batch.pose(b)
        xy = np.asarray(xy, dtype=float)
        if self.config.pose_noise_std > 0:
            xy = xy + self.rng.normal(0.0, self.config.pose_noise_std, 2)
        if b not in self._starts:
            self._starts[b] = (float(xy[0]), float(xy[1]), float(heading))
        sx, sy, sh = self._starts[b]
        dx, dy = xy[0] - sx, xy[1] - sy
        # Rotate the world displacement into the episode frame (+y = the start heading).
        c, s = math.cos(sh), math.sin(sh)
        return dx * c - dy * s, dx * s + dy * c, (float(heading) - sh) % (2 * math.pi)

    def act(self, observations: Mapping[str, np.ndarray], batch: Any) -> np.ndarray:
        if "depth" not in observations:
            raise ValueError("ClassicalAgent needs depth observations: VisualConfig(sensors=('depth',))")
        out = np.zeros(batch.num_slots, dtype=np.int64)
        for b in range(batch.num_slots):
            if batch.done[b] or batch.episodes[b] is None:
                continue
            out[b] = self._step_slot(b, observations, self._pose(batch, b))
        return out
