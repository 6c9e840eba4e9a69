"""Frontier-based exploration (Yamauchi, "A frontier-based approach for autonomous exploration",
CIRA 1997) on the classical agent's estimated map: the baseline of Active Neural SLAM.

:class:`FrontierAgent` is **not privileged**: it sees ``depth`` and (PointNav) the first
``pointgoal`` reading only. Mapping and localisation are exactly those of
:class:`~lingonav.agents.classical.EstimatedPoseClassicalAgent` (dead reckoning of the
executed actions corrected by correlative scan matching with the Manhattan heading cue; the
log-odds :class:`~lingonav.agents.classical.EgoMap` from depth; the same map frame). On top:

* **Explored cells**: what the agent's own map lets it see: rays over the camera's field of
  view from the *estimated* pose, up to ``vision_range`` metres, stopped by the map's obstacle
  cells (:func:`lingonav.agents.exploration.mark_visible` on the agent's map, never the scene).
* **Frontiers**: explored cells that the planner may enter (not blocked by the inflated
  obstacles) with an unexplored 4-neighbour, in clusters of at least ``min_frontier_cells``.
* **Target**: Dijkstra from the agent over explored, unblocked cells
  (:func:`~lingonav.agents.exploration.grid_search`); exploration goes to the *nearest*
  frontier (path cost), PointNav to the frontier minimising ``path cost + goal_weight *
  straight-line distance to the goal``, or straight to the goal once it is reachable through
  explored space. The current target is kept while it is still a frontier within
  ``hysteresis_m`` of the best cost (no dithering between two equal frontiers); a target
  reached within ``reach_m`` that stays a frontier (space the depth band cannot see) is
  marked explored.
* **Following**: the path's lookahead point with the discrete actions
  (:func:`~lingonav.agents.exploration.steer`). With no frontier left: exploration turns in
  place; PointNav plans to the goal through unexplored space as the classical agent does.
  PointNav STOPs within ``stop_radius`` of the estimated goal; exploration never STOPs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from lingonav.agents.classical import (
    ClassicalConfig,
    EgoMap,
    _ClassicalBase,
    _fold90,
    _Slot,
    _to_world,
    band_scan,
    depth_scan,
    match_scan,
    wall_orientation,
)
from lingonav.agents.exploration import (
    CoverageConfig,
    frontier_clusters,
    frontier_mask,
    grid_search,
    mark_visible,
    open_disc,
    path_from_parents,
    plan_path,
    steer,
)
from lingonav.sim.grid_sim import GridAction


@dataclass
class FrontierConfig:
    """Options of :class:`FrontierAgent` (see the module docstring).

    Attributes:
        classical: mapping, localisation, body and steering (the classical agent's options).
        vision_range: metres of the explored rays (the exploration measure's range).
        min_frontier_cells: smaller frontier clusters are ignored (noise).
        goal_weight: PointNav: weight of a frontier's straight-line distance to the goal.
        reach_m: a target this close counts as reached.
        hysteresis_m: keep the current target while its cost is within this of the best.
        map_size_m: side of the exploration map (metres, centred on the start).
    """

    classical: ClassicalConfig = field(default_factory=ClassicalConfig)
    vision_range: float = 3.2
    min_frontier_cells: int = 3
    goal_weight: float = 1.0
    reach_m: float = 0.3
    hysteresis_m: float = 1.0
    map_size_m: float = 32.0


class _FrontierSlot(_Slot):
    def __init__(self) -> None:
        super().__init__()
        self.explored: np.ndarray | None = None
        self.target: tuple[int, int] | None = None
        self.history: list[tuple[float, float, float]] = []
        self.targets = 0


class FrontierAgent(_ClassicalBase):
    """"frontier": nearest-frontier exploration (or goal-biased frontiers for PointNav) on the
    estimated-pose classical map; sees only ``depth`` and the first ``pointgoal`` reading.

    Args:
        config: :class:`FrontierConfig`.
        mode: ``"explore"`` (nearest frontier, never STOP) or ``"goal"`` (PointNav: reach the
            point goal of the first ``pointgoal`` reading and STOP).
    """

    name = "frontier"
    privileged: tuple[str, ...] = ()

    def __init__(self, config: FrontierConfig | None = None, mode: str = "explore", name: str | None = None) -> None:
        if mode not in ("goal", "explore"):
            raise ValueError(f"mode must be 'goal' or 'explore', got {mode!r}")
        self.frontier = config or FrontierConfig()
        super().__init__(self.frontier.classical, name)
        self.mode = mode
        self._cover = CoverageConfig(vision_range=self.frontier.vision_range, hfov_deg=self.config.hfov_deg)

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            self.slots[int(s)] = _FrontierSlot()

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        if "depth" not in observations:
            raise ValueError("FrontierAgent needs depth observations: VisualConfig(sensors=('depth',))")
        n = len(observations["depth"])
        out = np.zeros(n, dtype=np.int64)
        for b in range(n):
            out[b] = self._step_frontier(b, observations)
        return out

    def pose_history(self, slot: int) -> np.ndarray:
        """Per-step pose estimates of ``slot``'s episode in its episode frame ``(T, 3)``."""
        return np.array(self.slots[slot].history).reshape(-1, 3)  # type: ignore[attr-defined]

    def _episode(self, st: _Slot) -> tuple[float, float, float]:
        x, y, h = st.pose
        c, s = math.cos(st.frame), math.sin(st.frame)
        return x * c - y * s, x * s + y * c, (h - st.frame) % (2 * math.pi)

    def _step_frontier(self, b: int, obs: Mapping[str, np.ndarray]) -> int:
        cfg = self.config
        fc = self.frontier
        st = self.slots.setdefault(b, _FrontierSlot())
        assert isinstance(st, _FrontierSlot)
        if st.done:
            return int(GridAction.STOP)
        depth = np.asarray(obs["depth"][b])[..., 0]
        f, r, scan_f, scan_r = depth_scan(depth, cfg)
        mf, mr = band_scan(depth, cfg.hfov_deg, cfg.max_range, cfg.min_depth, cfg.match_band)
        if st.map is None:
            psi, strength = wall_orientation(mf, mr, cfg.manhattan_span)
            st.frame = _fold90(-psi) if cfg.align_map and strength >= cfg.manhattan_min_r > 0 else 0.0
            if self.mode == "goal":
                rho, phi = (float(v) for v in obs["pointgoal"][b])
                st.goal = self._goal_from_pointgoal(rho, phi, st.frame)
                st.map = EgoMap.around((0.0, 0.0), st.goal, cfg)
            else:
                n = int(math.ceil(fc.map_size_m / cfg.resolution))
                st.map = EgoMap((n, n), (-n * cfg.resolution / 2.0, -n * cfg.resolution / 2.0), cfg)
            st.pose = (0.0, 0.0, st.frame)
            st.explored = np.zeros((st.map.h, st.map.w), dtype=bool)
        else:
            st.pose = self._predict(st.pose, st.last_action)
            hit = np.isfinite(mf)
            hint = self._heading_hint(st, mf, mr)
            turned = st.last_action in (int(GridAction.TURN_LEFT), int(GridAction.TURN_RIGHT))
            st.pose, score = match_scan(
                st.map, np.stack([mf[hit], mr[hit]], axis=1), st.pose, cfg, hint, cfg.prior_xy_turn if turned else None
            )
            st.matched += score >= cfg.match_min_score
        if st.wall_ref is None:
            self._heading_hint(st, mf, mr, set_reference=True)
        emap = st.map
        assert emap is not None and st.explored is not None
        x, y, h = st.pose
        st.history.append(self._episode(st))
        if st.goal is not None and math.dist((x, y), st.goal) < cfg.stop_radius:
            st.done = True
            return int(GridAction.STOP)
        extra = None
        if st.last_action == int(GridAction.FORWARD) and st.last_xy is not None and math.dist((x, y), st.last_xy) < 0.05:
            ahead = cfg.agent_radius + 0.6 * emap.res
            extra = np.array([[x + ahead * math.sin(h), y + ahead * math.cos(h)]])
        emap.integrate(_to_world(f, r, x, y, h), st.pose, scan_f, scan_r, extra, st.goal)
        mark_visible(emap.obstacle, emap.origin, emap.res, st.pose, self._cover, st.explored)
        action = self._plan(st, (x, y), h)
        st.last_action = action
        st.last_xy = (x, y)
        return action

    def _plan(self, st: _FrontierSlot, xy: tuple[float, float], heading: float) -> int:
        cfg = self.config
        fc = self.frontier
        emap = st.map
        assert emap is not None and st.explored is not None
        here = emap.cell(*xy)
        blocked = emap.blocked.copy()
        open_disc(blocked, here, cfg.agent_radius / emap.res)
        search = blocked | ~st.explored
        search[here] = False
        dist, parent = grid_search(search, emap.weight, emap.res, here)
        goal_cell = emap.cell(*st.goal) if st.goal is not None else None
        if goal_cell is not None and np.isfinite(dist[goal_cell]):
            cells = path_from_parents(parent, emap.w, goal_cell)
            return self._follow_cells(st, xy, heading, cells, st.goal)
        front = np.zeros(blocked.shape, dtype=bool)
        rows = np.flatnonzero(st.explored.any(axis=1))
        cols = np.flatnonzero(st.explored.any(axis=0))
        if len(rows):  # on the explored bounding box (plus a cell): nothing outside it is a frontier
            r0, r1 = max(0, rows[0] - 1), min(emap.h, rows[-1] + 2)
            c0, c1 = max(0, cols[0] - 1), min(emap.w, cols[-1] + 2)
            win = frontier_mask(st.explored[r0:r1, c0:c1], ~blocked[r0:r1, c0:c1]) & np.isfinite(dist[r0:r1, c0:c1])
            front[r0:r1, c0:c1] = frontier_clusters(win, fc.min_frontier_cells)
        if st.target is not None and math.dist(xy, emap.world(*st.target)) < fc.reach_m and front[st.target]:
            # reached, yet still a frontier: space the depth band does not see; call it explored
            rr, cc = emap._disc(*emap.world(*st.target), 2.5 * emap.res)
            st.explored[rr, cc] = True
            front[rr, cc] = False
        if front.any():
            rr, cc = np.nonzero(front)
            cost = dist[rr, cc]
            if st.goal is not None:
                wx, wy = emap.origin[0] + (cc + 0.5) * emap.res, emap.origin[1] + (rr + 0.5) * emap.res
                cost = cost + fc.goal_weight * np.hypot(wx - st.goal[0], wy - st.goal[1])
            k = int(np.argmin(cost))
            best = (int(rr[k]), int(cc[k]))
            if st.target is not None and front[st.target]:
                m = np.flatnonzero((rr == st.target[0]) & (cc == st.target[1]))
                if len(m) and cost[m[0]] <= cost[k] + fc.hysteresis_m:
                    best = st.target
            if best != st.target:
                st.targets += 1
            st.target = best
            cells = path_from_parents(parent, emap.w, best)
            return self._follow_cells(st, xy, heading, cells, emap.world(*best))
        st.target = None
        if goal_cell is not None:  # nothing left to explore towards it: through unexplored space
            cells, _ = plan_path(blocked, emap.weight, emap.res, here, goal_cell)
            return self._follow_cells(st, xy, heading, cells, st.goal)
        return int(GridAction.TURN_RIGHT)

    def _follow_cells(
        self, st: _FrontierSlot, xy: tuple[float, float], heading: float, cells: list[tuple[int, int]],
        target: tuple[float, float] | None,
    ) -> int:
        emap = st.map
        assert emap is not None and target is not None
        path = [emap.world(r, c) for r, c in cells]
        return steer(xy, heading, path, target, self.config.turn_angle_deg, self.config.lookahead, st.last_action)
