"""A shortest-path follower for GridSim: greedy on the geodesic distance field.

Each step the follower looks one forward step ahead in every heading the agent can reach
by turning (multiples of the turn angle from its current heading): where a step would end
without hitting anything, it reads the goal's geodesic distance there. It takes the heading
whose step lowers the distance most, FORWARD if that is the current heading, otherwise the
turn toward it (the shorter way round). It calls STOP once the task's stop rule holds
(``stop_distance``; or ``success_distance`` when no step can get any closer). Because it
re-plans from wherever the agent actually is and checks collisions itself, it copes with
narrow doors, actuation noise and sliding along walls.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lingonav.sim.grid_sim import GridAction
from lingonav.world.geodesic import DistanceField, traversable_mask
from lingonav.world.scene import Scene


class GridShortestPathFollower:
    """Batched expert for GridSim tasks.

    Args:
        turn_angle_deg: the simulator's turn step.
        forward_step: the simulator's forward step, metres.
        agent_radius: the radius the simulator checks collisions with.
        stop_distance: STOP when the field value at the agent is at most this (metres);
            ``0.0`` means "inside a goal cell", as RoomNav needs.
        success_distance: also STOP below this distance when no step gets closer.
        min_gain: a step must lower the distance by at least this much to count as progress.
    """

    def __init__(
        self,
        turn_angle_deg: float,
        *,
        forward_step: float = 0.25,
        agent_radius: float = 0.18,
        stop_distance: float = 0.0,
        success_distance: float = 0.0,
        min_gain: float = 0.02,
    ) -> None:
        self.turn = np.deg2rad(turn_angle_deg)
        self.n_headings = max(1, int(round(2 * np.pi / self.turn)))
        self.forward_step = forward_step
        self.agent_radius = agent_radius
        self.stop_distance = stop_distance
        self.success_distance = success_distance
        self.min_gain = min_gain

    @property
    def offsets(self) -> np.ndarray:
        """Turn offsets in the order candidates are considered: 0, +1, -1, +2, -2, ..."""
        k = np.arange(self.n_headings)
        return np.where(k % 2 == 1, (k + 1) // 2, -(k // 2))

    def _grid_headings(self, heading: float) -> np.ndarray:
        """Headings reachable by turning, in :attr:`offsets` order.

        On the turn grid they are computed from an integer index, so that the same absolute
        heading gives bit-identical steps whichever heading it is evaluated from (otherwise
        float noise at cell borders can flip a choice back and forth).
        """
        base = round(heading / self.turn)
        if abs(heading - base * self.turn) < 1e-6:
            return ((base + self.offsets) % self.n_headings) * (2 * np.pi / self.n_headings)
        return heading + self.offsets * self.turn

    def _step_outcomes(
        self, scene: Scene, field: DistanceField, x: float, y: float, heading: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance after one forward step in each reachable heading (``inf`` where blocked),
        and each heading's offset from the current one in turns (0, +1, -1, +2, ...)."""
        headings = self._grid_headings(heading)
        offsets = self.offsets
        ends, clear = self._clear_steps(scene, np.array([x, y]), headings)
        out = np.full(self.n_headings, np.inf)
        out[clear] = field.at(ends[clear, 0], ends[clear, 1])
        return out, offsets

    def _clear_steps(self, scene: Scene, starts: np.ndarray, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End points of one forward step from each start along each heading, and whether the
        step is clear. ``starts``: ``(..., 2)``; ``headings``: ``(n,)``; results ``(..., n, 2)`` and ``(..., n)``."""
        n_samples = max(2, int(np.ceil(self.forward_step / (scene.resolution / 2))) + 1)
        t = np.linspace(0.0, self.forward_step, n_samples)
        dx = np.sin(headings)[:, None] * t[None, :]
        dy = np.cos(headings)[:, None] * t[None, :]
        px = starts[..., 0, None, None] + dx
        py = starts[..., 1, None, None] + dy
        r, c = scene.world_to_cell(px, py)
        mask = traversable_mask(scene, self.agent_radius)
        inside = scene.in_bounds(r, c)
        ok = np.zeros(r.shape, dtype=bool)
        ok[inside] = mask[r[inside], c[inside]]
        ends = np.stack([px[..., -1], py[..., -1]], axis=-1)
        return ends, ok.all(axis=-1)

    def _lookahead(self, scene: Scene, field: DistanceField, x: float, y: float, headings: np.ndarray,
                   depth: int) -> tuple[int, float]:
        """Best first heading (index into ``headings``) over all ``depth``-step walks, and the
        distance it reaches; turns are free in this search, collisions end a walk."""
        pts = np.array([[x, y]])
        clear = np.ones(1, dtype=bool)
        for _ in range(depth):
            pts, ok = self._clear_steps(scene, pts, headings)
            clear = clear[..., None] & ok
        d = np.full(clear.shape, np.inf)
        d[clear] = field.at(pts[clear][:, 0], pts[clear][:, 1])
        flat = int(np.argmin(d))
        first = np.unravel_index(flat, d.shape)[1]  # axis 0 is the single start
        return int(first), float(d.reshape(-1)[flat])

    def act_one(
        self, scene: Scene, field: DistanceField, position: Sequence[float], heading: float,
        plan_field: DistanceField | None = None,
    ) -> int:
        """The expert action for one agent.

        ``field`` is the task's distance field (it decides when to STOP); ``plan_field``, when
        given, steers instead wherever it is finite: a field computed with a little extra
        clearance keeps the follower out of one-cell gaps between furniture, which a disc
        that turns in fixed steps can enter only by luck.
        """
        x, y = float(position[0]), float(position[1])
        d = float(field.at(x, y))
        if not np.isfinite(d) or d <= self.stop_distance:
            return int(GridAction.STOP)
        steer = field
        if plan_field is not None and np.isfinite(plan_field.at(x, y)):
            steer = plan_field
        d_steer = float(steer.at(x, y))
        after, offsets = self._step_outcomes(scene, steer, x, y, heading)
        gains = d_steer - after
        best = int(np.argmax(gains))  # ties: the earlier index, i.e. the smaller turn
        if not gains[best] >= self.min_gain:
            if d < self.success_distance:
                return int(GridAction.STOP)
            # Nothing gets closer in one step (a corner that a fixed-angle disc must work
            # around): search two- and three-step walks and head for the first step of the best.
            headings = self._grid_headings(heading)
            for depth in (2, 3):
                first, reached = self._lookahead(scene, steer, x, y, headings, depth)
                if reached < d_steer - self.min_gain:
                    best = first
                    break
            else:
                movable = np.flatnonzero(np.isfinite(after))
                if len(movable) == 0:
                    return int(GridAction.TURN_RIGHT)
                best = int(movable[np.argmin(after[movable])])
        if offsets[best] == 0:
            return int(GridAction.FORWARD)
        return int(GridAction.TURN_RIGHT if offsets[best] > 0 else GridAction.TURN_LEFT)

    def act(
        self,
        scene: Scene | Sequence[Scene],
        fields: Sequence[DistanceField],
        positions: np.ndarray,
        headings: np.ndarray,
    ) -> np.ndarray:
        """Expert actions for a batch; ``scene`` may be one scene or one per agent."""
        scenes = [scene] * len(fields) if isinstance(scene, Scene) else list(scene)
        return np.array(
            [self.act_one(s, f, p, h) for s, f, p, h in zip(scenes, fields, positions, headings)], dtype=np.int64
        )
