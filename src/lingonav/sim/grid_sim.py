"""GridSim: B agents with continuous poses on a Scene's occupancy grid, stepped together.

Used by PointNav and RoomNav. Each agent has a position ``(x, y)`` in metres, a heading
(radians, lingonav convention: 0 faces +y / north, increasing clockwise, so the forward
vector is ``(sin h, cos h)``) and a camera pitch (radians, positive looks up).

Collision model: the agent is a disc of radius ``agent_radius``. A position is valid when
the grid cell containing it is in :func:`lingonav.world.geodesic.traversable_mask` for that
radius (the disc centred on the cell centre keeps clear of walls and objects). A forward
step is checked *exactly* against that mask: the segment is walked cell by cell with the
Amanatides & Woo grid traversal ("A Fast Voxel Traversal Algorithm", Eurographics 1987), so
it visits every cell the segment touches - finer than any sampling, in particular the
required "sample at <= half a cell" - and a step never ends in, or passes through, a blocked
cell however long it is. Where the segment would enter a blocked cell:

* ``collision="stop"``: the agent stays where it was.
* ``collision="slide"``: the agent moves up to (a hair short of) the blocked cell, then tries
  the axis-aligned components of the remaining motion, the larger one first, each again as
  far as it can go; this slides it along an axis-aligned wall as Habitat's navmesh sliding
  does for the common case.

Either way ``collided`` is ``True`` for that step.

Actuation noise (``forward_noise_std`` on the step length in metres, ``turn_noise_std_deg``
on the turn angle) comes from ``numpy.random.default_rng(config.seed)``; a fixed number of
draws is taken per step (one per agent, whatever the actions), so runs with the same seed
and actions are reproducible. The generator is created once per simulator; ``reset`` does
not reseed it.

``STOP`` marks an agent as stopped; the simulator then ignores its actions (they are no-ops,
though they are still validated) until that agent is reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numba
import numpy as np

from lingonav.errors import OptionError
from lingonav.world.geodesic import traversable_mask
from lingonav.world.scene import Scene

TWO_PI = 2.0 * math.pi

# A stopped-short step ends this many grid cells before the blocked cell's boundary, so the
# final position is unambiguously inside a traversable cell despite rounding.
_BACKOFF_CELLS = 1e-4
# Motions shorter than this (metres) are not made: an agent resting against a wall stays put
# instead of creeping by rounding-sized amounts.
_MIN_MOVE = 1e-9


class GridAction(IntEnum):
    """Discrete actions of :class:`GridSim` (Habitat PointNav / RoomNav action spaces)."""

    STOP = 0
    FORWARD = 1
    TURN_LEFT = 2  # counter-clockwise: the heading decreases
    TURN_RIGHT = 3  # clockwise: the heading increases
    LOOK_UP = 4
    LOOK_DOWN = 5


NUM_GRID_ACTIONS = len(GridAction)


@dataclass
class GridSimConfig:
    """Actuation and collision parameters of :class:`GridSim`.

    Attributes:
        forward_step: metres moved by FORWARD (0.25 in Habitat PointNav and RoomNav).
        turn_angle_deg: degrees turned by TURN_LEFT / TURN_RIGHT (10 for RoomNav, 30 for PointNav).
        pitch_step_deg: degrees tilted by LOOK_UP / LOOK_DOWN.
        max_pitch_deg: the pitch is clipped to ``[-max_pitch_deg, max_pitch_deg]``.
        agent_radius: metres; the disc that must fit (see :func:`traversable_mask`).
        collision: ``"slide"`` or ``"stop"`` (see the module docstring).
        forward_noise_std: standard deviation (metres) of gaussian noise on the step length.
        turn_noise_std_deg: standard deviation (degrees) of gaussian noise on the turn angle.
        seed: seed of the noise generator.
    """

    forward_step: float = 0.25
    turn_angle_deg: float = 10.0
    pitch_step_deg: float = 30.0
    max_pitch_deg: float = 60.0
    agent_radius: float = 0.18
    collision: Literal["slide", "stop"] = "slide"
    forward_noise_std: float = 0.0
    turn_noise_std_deg: float = 0.0
    seed: int = 0

    def validate(self) -> None:
        """Raise :class:`OptionError` naming the first option that cannot be used."""
        if not (math.isfinite(self.forward_step) and self.forward_step > 0):
            raise OptionError("forward_step", f"must be a positive number of metres, got {self.forward_step}")
        if not (math.isfinite(self.turn_angle_deg) and self.turn_angle_deg > 0):
            raise OptionError("turn_angle_deg", f"must be positive, got {self.turn_angle_deg}")
        if not (math.isfinite(self.pitch_step_deg) and self.pitch_step_deg >= 0):
            raise OptionError("pitch_step_deg", f"must be >= 0, got {self.pitch_step_deg}")
        if not (math.isfinite(self.max_pitch_deg) and 0 <= self.max_pitch_deg <= 90):
            raise OptionError("max_pitch_deg", f"must be in [0, 90], got {self.max_pitch_deg}")
        if not (math.isfinite(self.agent_radius) and self.agent_radius >= 0):
            raise OptionError("agent_radius", f"must be >= 0 metres, got {self.agent_radius}")
        if self.collision not in ("slide", "stop"):
            raise OptionError("collision", f"must be 'slide' or 'stop', got {self.collision!r}")
        if not (math.isfinite(self.forward_noise_std) and self.forward_noise_std >= 0):
            raise OptionError("forward_noise_std", f"must be >= 0, got {self.forward_noise_std}")
        if not (math.isfinite(self.turn_noise_std_deg) and self.turn_noise_std_deg >= 0):
            raise OptionError("turn_noise_std_deg", f"must be >= 0, got {self.turn_noise_std_deg}")


@dataclass
class StepResult:
    """What one :meth:`GridSim.step` did, per agent (arrays of shape ``(B,)``, copies).

    Attributes:
        collided: the forward motion was blocked (the agent stopped short or slid).
        moved: metres actually travelled this step (along the slide path, if any).
        stopped: the agent is stopped (called STOP this step or earlier since reset).
    """

    collided: np.ndarray
    moved: np.ndarray
    stopped: np.ndarray


@numba.njit(cache=True)
def _first_blocked(mask: np.ndarray, gx: float, gy: float, dx: float, dy: float) -> float:
    """Segment parameter ``t`` in ``[0, 1]`` where the segment ``(gx, gy) + t * (dx, dy)``
    (grid units: column, row) first enters a cell outside the grid or not in ``mask``;
    ``2.0`` when it never does. The start cell is assumed open.

    Amanatides & Woo traversal; at an exact corner both side cells are checked, so a segment
    never squeezes diagonally between two blocked cells.
    """
    h, w = mask.shape
    c = int(math.floor(gx))
    r = int(math.floor(gy))
    inf = math.inf
    if dx > 0.0:
        step_c, t_max_c, t_delta_c = 1, (c + 1.0 - gx) / dx, 1.0 / dx
    elif dx < 0.0:
        step_c, t_max_c, t_delta_c = -1, (c - gx) / dx, -1.0 / dx
    else:
        step_c, t_max_c, t_delta_c = 0, inf, inf
    if dy > 0.0:
        step_r, t_max_r, t_delta_r = 1, (r + 1.0 - gy) / dy, 1.0 / dy
    elif dy < 0.0:
        step_r, t_max_r, t_delta_r = -1, (r - gy) / dy, -1.0 / dy
    else:
        step_r, t_max_r, t_delta_r = 0, inf, inf
    while True:
        if t_max_c < t_max_r:
            t = t_max_c
            if t > 1.0:
                return 2.0
            c += step_c
            t_max_c += t_delta_c
        else:
            t = t_max_r
            if t > 1.0:
                return 2.0
            r += step_r
            t_max_r += t_delta_r
        if r < 0 or r >= h or c < 0 or c >= w or not mask[r, c]:
            return t


@numba.njit(cache=True)
def _cell_open(mask: np.ndarray, x: float, y: float, ox: float, oy: float, res: float) -> bool:
    h, w = mask.shape
    gx = (x - ox) / res
    gy = (y - oy) / res
    if not (gx >= 0.0 and gy >= 0.0):  # also rejects NaN
        return False
    c = int(math.floor(gx))
    r = int(math.floor(gy))
    return r < h and c < w and mask[r, c]


@numba.njit(cache=True)
def _move_along(
    mask: np.ndarray, x: float, y: float, dx: float, dy: float, ox: float, oy: float, res: float
) -> tuple[float, float, float]:
    """Move from ``(x, y)`` by up to ``(dx, dy)`` metres, stopping short of the first blocked
    cell. Returns ``(new_x, new_y, fraction_of_the_motion_done)``."""
    length = math.hypot(dx, dy)
    if length == 0.0:
        return x, y, 1.0
    t = _first_blocked(mask, (x - ox) / res, (y - oy) / res, dx / res, dy / res)
    if t > 1.0:
        f = 1.0
    else:
        f = t - _BACKOFF_CELLS * res / length
        if f * length <= _MIN_MOVE:
            return x, y, 0.0
    nx = x + f * dx
    ny = y + f * dy
    if not _cell_open(mask, nx, ny, ox, oy, res):  # rounding put it across a boundary: stay
        return x, y, 0.0
    return nx, ny, f


@numba.njit(cache=True)
def _step_kernel(
    mask: np.ndarray,
    actions: np.ndarray,
    lengths: np.ndarray,
    turns: np.ndarray,
    pitch_step: float,
    max_pitch: float,
    slide: bool,
    ox: float,
    oy: float,
    res: float,
    positions: np.ndarray,
    headings: np.ndarray,
    pitches: np.ndarray,
    stopped: np.ndarray,
    collided: np.ndarray,
    moved: np.ndarray,
) -> None:
    """One step of every agent, in place; fills ``collided`` and ``moved`` (zeroed by the
    caller). Stopped agents are skipped."""
    for i in range(positions.shape[0]):
        if stopped[i]:
            continue
        a = actions[i]
        if a == 0:  # STOP
            stopped[i] = True
        elif a == 1:  # FORWARD
            length = lengths[i]
            x = positions[i, 0]
            y = positions[i, 1]
            dx = length * math.sin(headings[i])
            dy = length * math.cos(headings[i])
            nx, ny, f = _move_along(mask, x, y, dx, dy, ox, oy, res)
            if f >= 1.0:
                positions[i, 0] = nx
                positions[i, 1] = ny
                moved[i] = length
                continue
            collided[i] = True
            if not slide:
                continue
            travelled = f * length
            rx = (1.0 - f) * dx
            ry = (1.0 - f) * dy
            # Slide: the larger remaining axis component first, then the other.
            if abs(rx) >= abs(ry):
                ax0, ay0, ax1, ay1 = rx, 0.0, 0.0, ry
            else:
                ax0, ay0, ax1, ay1 = 0.0, ry, rx, 0.0
            nx, ny, f0 = _move_along(mask, nx, ny, ax0, ay0, ox, oy, res)
            travelled += f0 * (abs(ax0) + abs(ay0))
            nx, ny, f1 = _move_along(mask, nx, ny, ax1, ay1, ox, oy, res)
            travelled += f1 * (abs(ax1) + abs(ay1))
            positions[i, 0] = nx
            positions[i, 1] = ny
            moved[i] = travelled
        elif a == 2 or a == 3:  # TURN_LEFT (counter-clockwise) / TURN_RIGHT (clockwise)
            h = headings[i] + (turns[i] if a == 3 else -turns[i])
            h = h % TWO_PI  # Python semantics: in [0, 2 pi], exactly 2 pi for tiny negatives
            headings[i] = 0.0 if h >= TWO_PI else h
        elif a == 4:  # LOOK_UP
            pitches[i] = min(pitches[i] + pitch_step, max_pitch)
        elif a == 5:  # LOOK_DOWN
            pitches[i] = max(pitches[i] - pitch_step, -max_pitch)


def _wrap_heading(h: np.ndarray) -> np.ndarray:
    """Wrap radians to ``[0, 2 pi)`` (``np.mod`` can return exactly ``2 pi`` for tiny negatives)."""
    out = np.mod(h, TWO_PI)
    out[out >= TWO_PI] = 0.0
    return out


class GridSim:
    """B agents with continuous poses on one scene, stepped together.

    Args:
        scene: the scene; its occupancy grid and the agent radius give the traversable cells.
        num_agents: batch size B (one agent is a batch of one).
        config: actuation and collision parameters (defaults: :class:`GridSimConfig`).

    State (arrays of length B, updated in place by :meth:`reset` and :meth:`step`):
        positions: ``(B, 2)`` float64 metres.
        headings: ``(B,)`` radians in ``[0, 2 pi)``; 0 = +y (north), clockwise.
        pitches: ``(B,)`` radians, positive = up.
        path_length: ``(B,)`` metres walked since reset.
        collided: ``(B,)`` bool, the last step collided.
        stopped: ``(B,)`` bool, STOP was called since reset (further actions are no-ops).

    Every agent must be reset before the first :meth:`step`.
    """

    def __init__(self, scene: Scene, num_agents: int = 1, config: GridSimConfig | None = None) -> None:
        if int(num_agents) < 1:
            raise OptionError("num_agents", f"must be >= 1, got {num_agents}")
        self.scene = scene
        self.config = config if config is not None else GridSimConfig()
        self.config.validate()
        self.num_agents = int(num_agents)
        #: Boolean (H, W) grid of cells the agent's centre may occupy.
        self.traversable: np.ndarray = np.ascontiguousarray(traversable_mask(scene, self.config.agent_radius))
        b = self.num_agents
        self.positions = np.full((b, 2), np.nan)
        self.headings = np.zeros(b)
        self.pitches = np.zeros(b)
        self.path_length = np.zeros(b)
        self.collided = np.zeros(b, dtype=bool)
        self.stopped = np.zeros(b, dtype=bool)
        self._initialised = np.zeros(b, dtype=bool)
        self._all_initialised = False
        self._rng = np.random.default_rng(self.config.seed)
        self._turn = math.radians(self.config.turn_angle_deg)
        self._pitch_step = math.radians(self.config.pitch_step_deg)
        self._max_pitch = math.radians(self.config.max_pitch_deg)

    # --- queries -----------------------------------------------------------------------
    def is_traversable(self, xy: np.ndarray) -> np.ndarray:
        """Whether world point(s) ``xy`` (shape ``(..., 2)``, metres) are valid agent positions.

        ``False`` outside the grid and for non-finite coordinates.
        """
        p = np.asarray(xy, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise ValueError(f"is_traversable expects points of shape (..., 2), got shape {p.shape}")
        gx = (p[..., 0] - self.scene.origin[0]) / self.scene.resolution
        gy = (p[..., 1] - self.scene.origin[1]) / self.scene.resolution
        h, w = self.traversable.shape
        with np.errstate(invalid="ignore"):
            inside = (gx >= 0) & (gy >= 0) & (gx < w) & (gy < h)
        out = np.zeros(p.shape[:-1], dtype=bool)
        c = np.floor(gx[inside]).astype(np.int64)
        r = np.floor(gy[inside]).astype(np.int64)
        # floor of a value just below w can round up to w: clip, the test above already held.
        out[inside] = self.traversable[np.minimum(r, h - 1), np.minimum(c, w - 1)]
        return out

    # --- episode control -----------------------------------------------------------------
    def _agent_indices(self, agents: np.ndarray | None) -> np.ndarray:
        if agents is None:
            return np.arange(self.num_agents)
        idx = np.asarray(agents).reshape(-1)
        if idx.dtype.kind not in "iu":
            raise ValueError(f"agents must be integer indices, got dtype {idx.dtype}")
        bad = (idx < 0) | (idx >= self.num_agents)
        if bad.any():
            raise ValueError(f"agent index {int(idx[bad][0])} out of range 0..{self.num_agents - 1}")
        if len(np.unique(idx)) != len(idx):
            raise ValueError("agents lists an agent more than once")
        return idx.astype(np.int64)

    def reset(
        self,
        positions: np.ndarray,
        headings: np.ndarray,
        pitches: np.ndarray | None = None,
        agents: np.ndarray | None = None,
    ) -> None:
        """Place agents and clear their episode state.

        Args:
            positions: ``(n, 2)`` metres, one row per reset agent (``n = B`` or ``len(agents)``).
            headings: ``(n,)`` radians (or a scalar for all); wrapped to ``[0, 2 pi)``.
            pitches: ``(n,)`` radians within ``+-max_pitch_deg`` (or a scalar); default 0.
            agents: indices of the agents to reset; default all.

        Raises:
            ValueError: a position is not traversable for the agent radius (the message names
                the agent and the position), or the shapes do not match.
        """
        idx = self._agent_indices(agents)
        n = len(idx)
        pos = np.asarray(positions, dtype=np.float64)
        if pos.size != 2 * n:
            raise ValueError(f"reset needs {n} positions of shape (2,), got an array of shape {pos.shape}")
        pos = pos.reshape(n, 2)
        head = np.asarray(headings, dtype=np.float64)
        head = np.broadcast_to(head, (n,)) if head.ndim == 0 else head
        if head.shape != (n,):
            raise ValueError(f"reset needs {n} headings, got shape {head.shape}")
        if pitches is None:
            pitch = np.zeros(n)
        else:
            pitch = np.asarray(pitches, dtype=np.float64)
            pitch = np.broadcast_to(pitch, (n,)) if pitch.ndim == 0 else pitch
            if pitch.shape != (n,):
                raise ValueError(f"reset needs {n} pitches, got shape {pitch.shape}")
        if not np.all(np.isfinite(head)):
            k = int(np.flatnonzero(~np.isfinite(head))[0])
            raise ValueError(f"agent {int(idx[k])}: heading {head[k]} is not finite")
        bad_pitch = ~(np.abs(pitch) <= self._max_pitch + 1e-12)
        if bad_pitch.any():
            k = int(np.flatnonzero(bad_pitch)[0])
            raise ValueError(
                f"agent {int(idx[k])}: pitch {pitch[k]:.4f} rad is outside +-{self.config.max_pitch_deg} degrees"
            )
        ok = self.is_traversable(pos)
        if not ok.all():
            k = int(np.flatnonzero(~ok)[0])
            x, y = pos[k]
            raise ValueError(
                f"agent {int(idx[k])}: position ({x:.3f}, {y:.3f}) is not traversable in scene "
                f"{self.scene.id!r} for agent radius {self.config.agent_radius} m"
            )
        self.positions[idx] = pos
        self.headings[idx] = _wrap_heading(head.copy())
        self.pitches[idx] = pitch
        self.path_length[idx] = 0.0
        self.collided[idx] = False
        self.stopped[idx] = False
        self._initialised[idx] = True

    def _validate_actions(self, actions: np.ndarray) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != (self.num_agents,):
            raise ValueError(f"step needs one action per agent, shape ({self.num_agents},), got shape {a.shape}")
        if a.dtype.kind not in "iu":
            if a.dtype.kind == "f" and np.all(np.isfinite(a)) and np.all(a == np.round(a)):
                a = a.astype(np.int64)
            else:
                raise ValueError(f"actions must be integers 0..{NUM_GRID_ACTIONS - 1}, got dtype {a.dtype}")
        bad = (a < 0) | (a >= NUM_GRID_ACTIONS)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"agent {k}: action {int(a[k])} is not a GridAction (valid: "
                + ", ".join(f"{int(v)}={v.name}" for v in GridAction)
                + ")"
            )
        return a.astype(np.int64, copy=False)

    def step(self, actions: np.ndarray) -> StepResult:
        """Apply one action per agent (``(B,)`` ints, :class:`GridAction` values).

        Stopped agents do not move (their actions are validated, then ignored).

        Raises:
            ValueError: an action is out of range (the message names the agent and action).
            RuntimeError: an agent has not been reset yet.
        """
        a = self._validate_actions(actions)
        if not self._all_initialised:
            if not self._initialised.all():
                k = int(np.flatnonzero(~self._initialised)[0])
                raise RuntimeError(f"agent {k} has not been reset; call reset() before step()")
            self._all_initialised = True
        cfg = self.config
        b = self.num_agents
        collided = np.zeros(b, dtype=bool)
        moved = np.zeros(b)

        # Noise is drawn for every agent on every step so the random stream does not depend
        # on the actions: a fixed seed and action sequence always give the same poses.
        if cfg.forward_noise_std > 0:
            lengths = np.maximum(cfg.forward_step + cfg.forward_noise_std * self._rng.standard_normal(b), 0.0)
        else:
            lengths = np.full(b, cfg.forward_step)
        if cfg.turn_noise_std_deg > 0:
            turns = self._turn + math.radians(cfg.turn_noise_std_deg) * self._rng.standard_normal(b)
        else:
            turns = np.full(b, self._turn)

        _step_kernel(
            self.traversable, a, lengths, turns, self._pitch_step, self._max_pitch, cfg.collision == "slide",
            float(self.scene.origin[0]), float(self.scene.origin[1]), float(self.scene.resolution),
            self.positions, self.headings, self.pitches, self.stopped, collided, moved,
        )  # fmt: skip
        self.path_length += moved
        self.collided[:] = collided
        return StepResult(collided=collided.copy(), moved=moved, stopped=self.stopped.copy())

    @property
    def forward_vectors(self) -> np.ndarray:
        """``(B, 2)`` unit vectors each agent faces: ``(sin h, cos h)``."""
        return np.stack([np.sin(self.headings), np.cos(self.headings)], axis=1)
