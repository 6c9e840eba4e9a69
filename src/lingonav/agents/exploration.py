"""What the exploration agents share, and the exploration evaluation.

Used by :mod:`lingonav.agents.frontier` and :mod:`lingonav.agents.active_neural_slam`:

* **Ground-truth visibility and coverage** (the evaluation's measure, and training-time
  supervision of the neural mapper; never an agent's input at test time).
  :func:`mark_visible` casts ``rays`` straight rays over the horizontal field of view
  ``hfov_deg`` from a pose, up to ``vision_range`` metres, through the scene grid with an exact
  cell traversal (Amanatides & Woo, "A fast voxel traversal algorithm for ray tracing",
  Eurographics 1987); every cell a ray enters is *seen*, and a ray ends in the first cell that
  is not ``FREE`` (walls, objects and the outside occlude; the blocking cell itself is seen).
  ``rays`` defaults to ``ceil(hfov * vision_range / (res / 2))`` so that neighbouring rays are at
  most half a cell apart at the far end. :func:`coverage_curve`: the explored area after each
  step of a trajectory, ``A_t = res^2 * |{free cells seen from any of poses 0..t}|`` (m^2),
  the coverage measure of Active Neural SLAM (Chaplot et al., "Learning to explore using Active
  Neural SLAM", ICLR 2020: explored area within the explorable map, with a 3.2 m vision range),
  here with the sector of the camera's field of view instead of the paper's square patch.
* **Grid search** (:func:`grid_search`): Dijkstra or A* (octile heuristic, admissible since
  weights are >= 1) on an 8-connected grid without corner cutting; an edge ``u -> v`` costs
  ``step * res * (w_u + w_v) / 2`` (as :mod:`lingonav.agents.dstar_lite`). Compiled with numba.
  :func:`plan_path` wraps it: the path to the goal, or, when the goal is cut off, to the reached
  cell nearest the goal.
* **Inflation** (:func:`inflate`): blocked cells and weights from an obstacle mask, the
  classical agent's rule (blocked within ``agent_radius + slack + res / 2`` of an obstacle
  cell's centre, a cost up to ``1 + penalty`` within a further ``margin``).
* **Frontiers** (:func:`frontier_mask`): explored, free cells with an unexplored 4-neighbour
  (Yamauchi, "A frontier-based approach for autonomous exploration", CIRA 1997).
* **Steering** (:func:`steer`): head for the point ``lookahead`` metres along a path with the
  discrete FORWARD / TURN actions.
* **Evaluation** (:func:`evaluate_exploration`): run an agent from episode starts for a step
  budget and measure coverage from its true trajectory.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from lingonav.jit import kernel
from lingonav.sim.grid_sim import GridAction
from lingonav.world.scene import FREE, Scene

SQRT2 = math.sqrt(2.0)


@dataclass
class CoverageConfig:
    """The exploration measure (see the module docstring).

    Attributes:
        vision_range: metres a ray reaches (Active Neural SLAM's 3.2 m).
        hfov_deg: horizontal field of view of the camera, degrees.
        rays: rays per view (``None``: at most half a cell apart at ``vision_range``).
        curve_every: steps between the points of the stored coverage curve.
    """

    vision_range: float = 3.2
    hfov_deg: float = 90.0
    rays: int | None = None
    curve_every: int = 25

    def num_rays(self, resolution: float) -> int:
        if self.rays is not None:
            return int(self.rays)
        return max(8, int(math.ceil(math.radians(self.hfov_deg) * self.vision_range / (0.5 * resolution))))


# --- visibility -------------------------------------------------------------------------
@kernel
def _raycast(
    blocking: np.ndarray, ox: float, oy: float, res: float, x: float, y: float, heading: float,
    half_fov: float, max_range: float, n_rays: int, seen: np.ndarray,
) -> None:  # pragma: no cover - compiled
    h, w = blocking.shape
    gx = (x - ox) / res
    gy = (y - oy) / res
    lim = max_range / res
    for k in range(n_rays):
        a = heading - half_fov + (k + 0.5) * (2.0 * half_fov / n_rays)
        dx = math.sin(a)
        dy = math.cos(a)
        c = int(math.floor(gx))
        r = int(math.floor(gy))
        if dx > 1e-12:
            step_c, t_dc, t_c = 1, 1.0 / dx, (c + 1 - gx) / dx
        elif dx < -1e-12:
            step_c, t_dc, t_c = -1, -1.0 / dx, (gx - c) / -dx
        else:
            step_c, t_dc, t_c = 0, np.inf, np.inf
        if dy > 1e-12:
            step_r, t_dr, t_r = 1, 1.0 / dy, (r + 1 - gy) / dy
        elif dy < -1e-12:
            step_r, t_dr, t_r = -1, -1.0 / dy, (gy - r) / -dy
        else:
            step_r, t_dr, t_r = 0, np.inf, np.inf
        while True:
            if r < 0 or r >= h or c < 0 or c >= w:
                break
            seen[r, c] = True
            if blocking[r, c]:
                break
            if t_c < t_r:
                t = t_c
                t_c += t_dc
                c += step_c
            else:
                t = t_r
                t_r += t_dr
                r += step_r
            if t > lim:
                break


def mark_visible(
    blocking: np.ndarray, origin: tuple[float, float], resolution: float, pose: Sequence[float],
    config: CoverageConfig, seen: np.ndarray | None = None,
) -> np.ndarray:
    """Cells of a grid seen from ``pose = (x, y, heading)`` (see the module docstring), OR-ed into ``seen``.

    ``blocking`` is ``True`` where a cell stops a ray; ``origin`` is the world position of the
    corner of cell ``(0, 0)``; headings are clockwise from +y.
    """
    blk = np.ascontiguousarray(blocking, dtype=np.bool_)
    out = np.zeros(blk.shape, dtype=np.bool_) if seen is None else seen
    x, y, h = (float(v) for v in pose[:3])
    _raycast(
        blk, float(origin[0]), float(origin[1]), float(resolution), x, y, h, math.radians(config.hfov_deg) / 2.0,
        float(config.vision_range), config.num_rays(resolution), out,
    )
    return out


def scene_blocking(scene: Scene) -> np.ndarray:
    """Cells of ``scene`` that stop a ray: everything but ``FREE`` (cached on the scene)."""
    key = ("exploration_blocking",)
    if key not in scene.cache:
        scene.cache[key] = np.ascontiguousarray(scene.occupancy != FREE)
    return scene.cache[key]


def coverage_curve(scene: Scene, trajectory: Sequence[Sequence[float]], config: CoverageConfig | None = None) -> np.ndarray:
    """Explored free area (m^2) after each pose of ``trajectory`` (``(T, 3)`` x, y, heading): ``A_t``
    of the module docstring, non-decreasing."""
    cfg = config or CoverageConfig()
    blk = scene_blocking(scene)
    free = ~blk
    seen = np.zeros(blk.shape, dtype=np.bool_)
    out = np.zeros(len(trajectory))
    cell = scene.resolution**2
    for t, pose in enumerate(trajectory):
        mark_visible(blk, scene.origin, scene.resolution, pose, cfg, seen)
        out[t] = float(np.count_nonzero(seen & free)) * cell
    return out


def free_area(scene: Scene) -> float:
    """The scene's free floor area in m^2 (the most any agent can cover)."""
    return float(np.count_nonzero(~scene_blocking(scene))) * scene.resolution**2


# --- grid search ------------------------------------------------------------------------
_DR = np.array([-1, 1, 0, 0, -1, -1, 1, 1], dtype=np.int64)
_DC = np.array([0, 0, -1, 1, -1, 1, -1, 1], dtype=np.int64)
_STEP = np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2])


@kernel
def _search(
    blocked: np.ndarray, weight: np.ndarray, res: float, sr: int, sc: int, gr: int, gc: int,
    dr: np.ndarray, dc: np.ndarray, steps: np.ndarray, max_cost: float,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    h, w = blocked.shape
    n = h * w
    dist = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    s = sr * w + sc
    goal = gr * w + gc if gr >= 0 else -1
    dist[s] = 0.0
    heap = [(0.0, s)]
    while len(heap) > 0:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == goal or dist[u] > max_cost:
            break
        ur = u // w
        uc = u - ur * w
        wu = weight[ur, uc]
        for k in range(8):
            vr = ur + dr[k]
            vc = uc + dc[k]
            if vr < 0 or vc < 0 or vr >= h or vc >= w or blocked[vr, vc]:
                continue
            if k >= 4 and (blocked[ur, vc] or blocked[vr, uc]):
                continue  # no corner cutting
            v = vr * w + vc
            if closed[v]:
                continue
            nd = dist[u] + steps[k] * res * 0.5 * (wu + weight[vr, vc])
            if nd < dist[v]:
                dist[v] = nd
                parent[v] = u
                hv = 0.0
                if goal >= 0:
                    ar = abs(vr - gr)
                    ac = abs(vc - gc)
                    hv = res * (max(ar, ac) + (1.4142135623730951 - 1.0) * min(ar, ac))
                heapq.heappush(heap, (nd + hv, v))
    return dist.reshape(h, w), parent


def grid_search(
    blocked: np.ndarray, weight: np.ndarray | None, resolution: float, start: tuple[int, int],
    goal: tuple[int, int] | None = None, max_cost: float = math.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Costs from ``start`` (metres, ``inf`` where unreached) and parent links (flat indices, -1 none).

    With ``goal``: A*, stopping when the goal is settled (costs are exact only on settled
    cells); without: Dijkstra over every cell within ``max_cost``. The start may be blocked
    (its own cell is left); blocked cells are never entered.
    """
    b = np.ascontiguousarray(blocked, dtype=np.bool_)
    wt = np.ones(b.shape) if weight is None else np.ascontiguousarray(weight, dtype=np.float64)
    gr, gc = goal if goal is not None else (-1, -1)
    return _search(b, wt, float(resolution), int(start[0]), int(start[1]), int(gr), int(gc), _DR, _DC, _STEP, float(max_cost))


def path_from_parents(parent: np.ndarray, width: int, target: tuple[int, int]) -> list[tuple[int, int]]:
    """The cells from the search's start to ``target`` along ``parent`` (empty when unreached)."""
    t = int(target[0]) * width + int(target[1])
    cells = []
    guard = len(parent) + 1
    while t >= 0 and guard > 0:
        cells.append(divmod(t, width))
        t = int(parent[t])
        guard -= 1
    cells.reverse()
    return [(int(r), int(c)) for r, c in cells]


def plan_path(
    blocked: np.ndarray, weight: np.ndarray | None, resolution: float, start: tuple[int, int], goal: tuple[int, int]
) -> tuple[list[tuple[int, int]], bool]:
    """A shortest path ``start -> goal`` (A*); when the goal cannot be reached, the path to the
    reached cell nearest (straight line) to the goal. Returns ``(cells, reached_goal)``."""
    dist, parent = grid_search(blocked, weight, resolution, start, goal)
    w = blocked.shape[1]
    if math.isfinite(dist[goal]) and (goal == start or parent[goal[0] * w + goal[1]] >= 0):
        return path_from_parents(parent, w, goal), True
    ok = np.isfinite(dist)
    rr, cc = np.nonzero(ok)
    k = int(np.argmin((rr - goal[0]) ** 2 + (cc - goal[1]) ** 2))
    return path_from_parents(parent, w, (int(rr[k]), int(cc[k]))), False


# --- maps ---------------------------------------------------------------------------------
def inflate(
    obstacle: np.ndarray, resolution: float, agent_radius: float, slack: float, margin: float, penalty: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(blocked, weight)`` of an obstacle mask (see the module docstring); weights are >= 1."""
    obs = np.asarray(obstacle, dtype=bool)
    hard = (agent_radius + slack) / resolution + 0.5
    soft = hard + margin / resolution
    if not obs.any():
        return np.zeros(obs.shape, dtype=bool), np.ones(obs.shape)
    d = ndimage.distance_transform_edt(~obs)
    blocked = d < hard - 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):
        wt = np.where(blocked | (d >= soft), 1.0, 1.0 + penalty * (1.0 - (d - hard) / max(soft - hard, 1e-9)))
    return blocked, wt


def open_disc(blocked: np.ndarray, cell: tuple[int, int], radius_cells: float) -> None:
    """Unblock (in place) the cells within ``radius_cells`` of ``cell``: the agent may always leave
    where it stands, even when the inflation of a wall it touches covers it."""
    k = int(math.ceil(radius_cells))
    r0, c0 = cell
    h, w = blocked.shape
    a0, a1, b0, b1 = max(0, r0 - k), min(h, r0 + k + 1), max(0, c0 - k), min(w, c0 + k + 1)
    rr, cc = np.mgrid[a0:a1, b0:b1]
    blocked[a0:a1, b0:b1] &= (rr - r0) ** 2 + (cc - c0) ** 2 > radius_cells**2


def frontier_mask(explored: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Explored cells in ``free`` with an unexplored 4-neighbour (the map's border counts as explored)."""
    unknown = ~np.asarray(explored, dtype=bool)
    nb = np.zeros_like(unknown)
    nb[1:] |= unknown[:-1]
    nb[:-1] |= unknown[1:]
    nb[:, 1:] |= unknown[:, :-1]
    nb[:, :-1] |= unknown[:, 1:]
    return ~unknown & np.asarray(free, dtype=bool) & nb


def frontier_clusters(frontier: np.ndarray, min_cells: int) -> np.ndarray:
    """``frontier`` without its 8-connected clusters of fewer than ``min_cells`` cells (noise)."""
    if min_cells <= 1 or not frontier.any():
        return frontier
    lab, n = ndimage.label(frontier, structure=np.ones((3, 3)))
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    keep = sizes >= min_cells
    keep[0] = False
    return keep[lab]


# --- steering -----------------------------------------------------------------------------
def wrap_angle(a: float) -> float:
    """``a`` wrapped to ``[-pi, pi)``."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def steer(
    xy: tuple[float, float], heading: float, path: Sequence[tuple[float, float]], target: tuple[float, float],
    turn_angle_deg: float, lookahead: float, last_action: int,
) -> int:
    """FORWARD / TURN_LEFT / TURN_RIGHT towards the point ``lookahead`` metres along ``path``
    (world points from the agent's cell; ``target`` when the path is shorter, empty, or the
    target is nearer than ``lookahead``): turn while the bearing error exceeds half a turn, but
    never straight back after a turn when the point is within one turn (a wobbling heading
    estimate would otherwise turn back and forth)."""
    point = target
    if len(path) > 1 and math.dist(xy, target) >= lookahead:
        walked = 0.0
        prev = xy
        point = path[-1]
        for p in path[1:]:
            walked += math.dist(prev, p)
            prev = p
            if walked >= lookahead:
                point = p
                break
    bearing = math.atan2(point[0] - xy[0], point[1] - xy[1])
    err = wrap_angle(bearing - heading)
    turn = math.radians(turn_angle_deg)
    action = int(GridAction.FORWARD)
    if err > 0.5 * turn + 1e-6:
        action = int(GridAction.TURN_RIGHT)
    elif err < -0.5 * turn - 1e-6:
        action = int(GridAction.TURN_LEFT)
    undo = {int(GridAction.TURN_RIGHT): int(GridAction.TURN_LEFT), int(GridAction.TURN_LEFT): int(GridAction.TURN_RIGHT)}
    if undo.get(action) == last_action and abs(err) < turn:
        action = int(GridAction.FORWARD)
    return action


# --- frames -------------------------------------------------------------------------------
def ego_to_world(forward: np.ndarray, right: np.ndarray, pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """World ``(x, y)`` of agent-frame points (metres ahead, metres to the right) seen from ``pose``."""
    x, y, h = pose[0], pose[1], pose[2]
    sh, ch = math.sin(h), math.cos(h)
    return x + forward * sh + right * ch, y + forward * ch - right * sh


def world_to_ego(px: np.ndarray, py: np.ndarray, pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Agent-frame ``(forward, right)`` of world points seen from ``pose`` (inverse of :func:`ego_to_world`)."""
    dx, dy = px - pose[0], py - pose[1]
    sh, ch = math.sin(pose[2]), math.cos(pose[2])
    return dx * sh + dy * ch, dx * ch - dy * sh


def compose(pose: Sequence[float], motion: Sequence[float]) -> tuple[float, float, float]:
    """``pose`` moved by ``motion = (forward, right, turn)`` given in its own frame."""
    x, y = ego_to_world(np.float64(motion[0]), np.float64(motion[1]), pose)
    return float(x), float(y), float((pose[2] + motion[2]) % (2 * math.pi))


def relative_motion(p0: Sequence[float], p1: Sequence[float]) -> tuple[float, float, float]:
    """The motion ``(forward, right, turn)`` in ``p0``'s frame that takes ``p0`` to ``p1``."""
    f, r = world_to_ego(np.float64(p1[0]), np.float64(p1[1]), p0)
    return float(f), float(r), wrap_angle(float(p1[2]) - float(p0[2]))


def nominal_motion(action: int, forward_step: float, turn_angle_deg: float) -> tuple[float, float, float]:
    """The commanded motion of ``action`` (dead reckoning): FORWARD ``forward_step`` ahead, a turn
    ``turn_angle_deg`` (left = counter-clockwise = negative), anything else none."""
    if action == int(GridAction.FORWARD):
        return forward_step, 0.0, 0.0
    if action == int(GridAction.TURN_LEFT):
        return 0.0, 0.0, -math.radians(turn_angle_deg)
    if action == int(GridAction.TURN_RIGHT):
        return 0.0, 0.0, math.radians(turn_angle_deg)
    return 0.0, 0.0, 0.0


def episode_frame(trajectory: np.ndarray) -> np.ndarray:
    """A world trajectory ``(T, 3)`` in its episode frame (start at the origin, facing +y)."""
    t = np.asarray(trajectory, dtype=float)
    sx, sy, sh = t[0]
    f, r = world_to_ego(t[:, 0], t[:, 1], (sx, sy, sh))
    return np.stack([r, f, (t[:, 2] - sh) % (2 * math.pi)], axis=1)


def pose_errors(estimates: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-step position error (m) and absolute heading error (rad) of episode-frame estimates."""
    e = np.asarray(estimates, dtype=float)
    t = np.asarray(truth, dtype=float)[: len(e)]
    pos = np.hypot(e[:, 0] - t[:, 0], e[:, 1] - t[:, 1])
    head = np.abs((e[:, 2] - t[:, 2] + math.pi) % (2 * math.pi) - math.pi)
    return pos, head


# --- evaluation ---------------------------------------------------------------------------
def evaluate_exploration(
    agent: Any, episodes: Sequence[Any], scenes: Mapping[str, Scene], *, visual: Any, task_config: Any,
    coverage: CoverageConfig | None = None, batch_size: int = 8, seed: int = 0,
) -> list[dict[str, Any]]:
    """Run ``agent`` from each episode's start for ``task_config.max_steps`` steps (the goal is
    ignored by exploration agents; an agent that calls STOP ends early) and measure coverage.

    One record per episode: ``coverage_m2`` (final explored free area), ``coverage_ratio`` (of the
    house's free area), ``curve`` (area every ``curve_every`` steps), ``steps``, ``collisions``;
    and, for an agent with ``pose_history(slot)`` (its per-step episode-frame estimates),
    ``pose_error_m`` / ``heading_error_deg`` (means over the steps) and, when it also has
    ``dead_reckoning_history(slot)``, the same for dead reckoning along the same trajectory.
    Coverage is measured from the simulator's true trajectory by the evaluator, not the agent.
    """
    from lingonav.tasks.loop import run_episodes
    from lingonav.tasks.registry import make_batch

    cfg = coverage or CoverageConfig()
    batch = make_batch("pointnav", scenes, min(batch_size, len(episodes)), visual=visual, seed=seed, config=task_config)
    out: list[dict[str, Any]] = []
    for slot, ep, res in run_episodes(batch, agent, episodes):
        if res is None:
            continue
        scene = scenes[ep.scene_id]
        traj = np.asarray(res["trajectory"], dtype=float)
        curve = coverage_curve(scene, traj, cfg)
        rec: dict[str, Any] = {
            "episode_id": ep.episode_id, "scene_id": ep.scene_id, "steps": int(res["metrics"]["steps"]),
            "collisions": int(res["metrics"]["collisions"]), "coverage_m2": float(curve[-1]),
            "coverage_ratio": float(curve[-1] / max(free_area(scene), 1e-9)),
            "curve": [round(float(v), 3) for v in curve[:: cfg.curve_every]],
        }
        truth = episode_frame(traj)
        for key, method in (("", "pose_history"), ("dead_reckoning_", "dead_reckoning_history")):
            fn = getattr(agent, method, None)
            if fn is None:
                continue
            est = np.asarray(fn(slot), dtype=float)
            if len(est):
                pos, head = pose_errors(est, truth)
                rec[f"{key}pose_error_m"] = float(pos.mean())
                rec[f"{key}heading_error_deg"] = float(np.degrees(head.mean()))
                rec[f"{key}final_pose_error_m"] = float(pos[-1])
        out.append(rec)
    order = {e.episode_id: k for k, e in enumerate(episodes)}
    out.sort(key=lambda r: order[r["episode_id"]])
    return out
