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

Actuation noise comes in two forms.

* The simple one (``forward_noise_std`` on the step length in metres, ``turn_noise_std_deg``
  on the turn angle) comes from ``numpy.random.default_rng(config.seed)``; a fixed number of
  draws is taken per step (one per agent, whatever the actions), so runs with the same seed
  and actions are reproducible. The generator is created once per simulator; ``reset`` does
  not reseed it.
* The robot one (``actuation_noise``, an :class:`ActuationNoise`): every FORWARD and TURN
  gets an error ``(along, lateral, rotation)`` drawn from a :class:`GaussianMixture` of that
  action (diagonal components, each truncated at ``truncate`` standard deviations), applied
  as habitat-sim's ``pyrobot_noisy_controls`` applies its LoCoBot model: translate by
  ``(amount + along)`` forward and ``lateral`` to the right, then rotate by the intended turn
  plus ``rotation`` (for a turn, positive overshoots in the turn's direction; for FORWARD,
  positive turns the agent left, counter-clockwise, habitat's positive yaw). The along error
  of FORWARD and the rotation error of a turn are also truncated below at ``-floor_fraction``
  of the intended amount, so an action always moves a little in its own direction (habitat
  truncates at -0.95 of the amount before its noise multiplier). :func:`locobot_actuation_noise`
  builds habitat's published LoCoBot figures; :func:`fit_gaussian_mixture` fits a mixture to
  measured motion errors (EM). Each agent has its own generator (spawned from
  ``config.seed``, reseeded per episode by :meth:`GridSim.reseed_noise`); an agent draws 8
  uniforms on every step on which it acts and is not stopped, whatever the action, so its
  noise depends only on its seed and its own number of steps, never on the other agents.
  The translation of a noisy move is collision-checked like any forward step (and may set
  ``collided``, also for a turn).

``STOP`` marks an agent as stopped; the simulator then ignores its actions (they are no-ops,
though they are still validated) until that agent is reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np
from scipy import special

from lingonav.errors import OptionError
from lingonav.jit import expect_compile, helper, kernel
from lingonav.world.geodesic import traversable_mask
from lingonav.world.scene import Scene

TWO_PI = 2.0 * math.pi

# A stopped-short step ends this many grid cells before the blocked cell's boundary, so the
# final position is unambiguously inside a traversable cell despite rounding.
_BACKOFF_CELLS = 1e-4
# Motions shorter than this (metres) are not made: an agent resting against a wall stays put
# instead of creeping by rounding-sized amounts.
_MIN_MOVE = 1e-9
#: Seconds a grid task's first reset + step spends compiling on a cold numba cache, RGB-D
#: rendering included (``benchmarks/cold_start_bench.py``: 8.9 CPU s on the 2-core machine, more
#: wall time when it is shared): the notice's ``~N s``.
COLD_COMPILE_ESTIMATE_S = 10.0


class GridAction(IntEnum):
    """Discrete actions of :class:`GridSim` (Habitat PointNav / RoomNav action spaces)."""

    STOP = 0
    FORWARD = 1
    TURN_LEFT = 2  # counter-clockwise: the heading decreases
    TURN_RIGHT = 3  # clockwise: the heading increases
    LOOK_UP = 4
    LOOK_DOWN = 5


NUM_GRID_ACTIONS = len(GridAction)


#: Names of the three error components of a motion, in the order of :class:`GaussianMixture` rows.
MOTION_ERROR_AXES = ("along", "lateral", "rotation")


@dataclass(frozen=True)
class GaussianMixture:
    """A mixture of K diagonal gaussians over one motion's error ``(along m, lateral m, rotation rad)``.

    Component ``k`` has weight ``weights[k]``, mean ``means[k]`` and standard deviations
    ``stds[k]`` (3 numbers each); each coordinate of a component is truncated to
    ``mean +- truncate * std`` (habitat-sim's ``_TruncatedMultivariateGaussian`` truncates at 3).
    A sample picks a component by weight, then each coordinate from its truncated normal by
    inverse transform (:meth:`sample`), so it takes exactly four uniforms.

    Moments (:meth:`moments`, exact): with ``a, b`` the standardised bounds of a coordinate,
    ``Z = Phi(b) - Phi(a)``, a truncated normal has mean ``mu + sigma (phi(a) - phi(b)) / Z`` and
    variance ``sigma^2 [1 + (a phi(a) - b phi(b)) / Z - ((phi(a) - phi(b)) / Z)^2]``; the mixture's
    mean is ``sum_k w_k m_k`` and its variance ``sum_k w_k (v_k + m_k^2) - mean^2``.
    """

    weights: tuple[float, ...]
    means: tuple[tuple[float, float, float], ...]
    stds: tuple[tuple[float, float, float], ...]
    truncate: float = 3.0

    def validate(self, name: str = "actuation_noise") -> None:
        """Raise :class:`OptionError` naming what is wrong."""
        w = np.asarray(self.weights, dtype=float)
        m = np.asarray(self.means, dtype=float)
        sd = np.asarray(self.stds, dtype=float)
        k = len(w)
        if k == 0 or m.shape != (k, 3) or sd.shape != (k, 3):
            raise OptionError(name, f"a mixture needs K weights and K x 3 means and stds, got {w.shape}, {m.shape}, {sd.shape}")
        if not (np.all(np.isfinite(w)) and np.all(w >= 0) and abs(w.sum() - 1.0) < 1e-6):
            raise OptionError(name, f"mixture weights must be >= 0 and sum to 1, got {self.weights}")
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(sd)) and np.all(sd >= 0)):
            raise OptionError(name, "mixture means must be finite and stds finite and >= 0")
        if not (math.isfinite(self.truncate) and self.truncate > 0):
            raise OptionError(name, f"truncate must be > 0 standard deviations, got {self.truncate}")

    def scaled(self, multiplier: float) -> GaussianMixture:
        """The mixture of ``multiplier * x`` (habitat's ``noise_multiplier``): means and stds scaled."""
        f = float(multiplier)
        return GaussianMixture(
            self.weights,
            tuple(tuple(f * v for v in row) for row in self.means),  # type: ignore[misc]
            tuple(tuple(abs(f) * v for v in row) for row in self.stds),  # type: ignore[misc]
            self.truncate,
        )

    def sample(self, uniforms: np.ndarray, lower: np.ndarray | None = None) -> np.ndarray:
        """``(n, 3)`` errors from ``(n, 4)`` uniforms in ``[0, 1)`` (component, then the three coordinates).

        ``lower`` (``(n, 3)``, ``-inf`` where none) truncates each coordinate below as well.
        """
        u = np.asarray(uniforms, dtype=float)
        n = len(u)
        w = np.cumsum(np.asarray(self.weights, dtype=float))
        comp = np.minimum(np.searchsorted(w / w[-1], u[:, 0], side="right"), len(w) - 1)
        m = np.asarray(self.means, dtype=float)[comp]
        sd = np.asarray(self.stds, dtype=float)[comp]
        a = np.full((n, 3), -self.truncate)
        b = np.full((n, 3), self.truncate)
        if lower is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                lo = np.where(sd > 0, (np.asarray(lower, dtype=float) - m) / sd, -np.inf)
            a = np.minimum(np.maximum(a, lo), b)
        pa, pb = special.ndtr(a), special.ndtr(b)
        p = np.clip(pa + u[:, 1:4] * (pb - pa), 1e-15, 1.0 - 1e-15)
        z = np.clip(special.ndtri(p), a, b)
        out = m + sd * z
        if lower is not None:  # a zero-std coordinate below its floor sits on the floor
            out = np.maximum(out, np.asarray(lower, dtype=float))
        return out

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact mean and variance ``(3,)`` of the (truncated) mixture; see the class docstring."""
        w = np.asarray(self.weights, dtype=float)
        m = np.asarray(self.means, dtype=float)
        sd = np.asarray(self.stds, dtype=float)
        a, b = -self.truncate, self.truncate
        z = special.ndtr(b) - special.ndtr(a)
        pa, pb = math.exp(-0.5 * a * a) / math.sqrt(TWO_PI), math.exp(-0.5 * b * b) / math.sqrt(TWO_PI)
        mk = m + sd * (pa - pb) / z
        vk = sd**2 * (1.0 + (a * pa - b * pb) / z - ((pa - pb) / z) ** 2)
        mean = (w[:, None] * mk).sum(0)
        var = (w[:, None] * (vk + mk**2)).sum(0) - mean**2
        return mean, var


@dataclass(frozen=True)
class ActuationNoise:
    """Robot actuation noise: one :class:`GaussianMixture` for FORWARD and one for the turns
    (TURN_LEFT mirrors TURN_RIGHT, as habitat-sim's noisy turn actions share one model).

    ``floor_fraction``: the along error of FORWARD is at least ``-floor_fraction * forward_step``
    and the rotation error of a turn at least ``-floor_fraction * turn_angle`` (see the module
    docstring); ``name`` says where the figures come from.
    """

    forward: GaussianMixture
    turn: GaussianMixture
    floor_fraction: float = 0.95
    name: str = "custom"

    def validate(self) -> None:
        self.forward.validate("actuation_noise.forward")
        self.turn.validate("actuation_noise.turn")
        if not (math.isfinite(self.floor_fraction) and self.floor_fraction >= 0):
            raise OptionError("actuation_noise.floor_fraction", f"must be >= 0, got {self.floor_fraction}")


#: habitat-sim's LoCoBot figures (``habitat_sim/agent/controls/pyrobot_noisy_controls.py``,
#: contributed from PyRobot): per controller and motion (``linear`` = FORWARD, ``rotational``
#: = a turn), the mean and the *variance* (habitat passes these as the diagonal of a
#: covariance and samples with ``stdev = sqrt(cov)``) of the translation error
#: ``(along, lateral)`` in metres and of the rotation error in radians.
LOCOBOT_FIGURES: dict[str, dict[str, dict[str, tuple[tuple[float, ...], tuple[float, ...]]]]] = {
    "ILQR": {
        "linear": {"translation": ((0.014, 0.009), (0.006, 0.005)), "rotation": ((0.008,), (0.004,))},
        "rotational": {"translation": ((0.003, 0.003), (0.002, 0.003)), "rotation": ((0.023,), (0.012,))},
    },
    "Proportional": {
        "linear": {"translation": ((0.017, 0.042), (0.007, 0.023)), "rotation": ((0.031,), (0.026,))},
        "rotational": {"translation": ((0.001, 0.005), (0.001, 0.004)), "rotation": ((0.043,), (0.017,))},
    },
    "Movebase": {
        "linear": {"translation": ((0.074, 0.036), (0.019, 0.033)), "rotation": ((0.189,), (0.038,))},
        "rotational": {"translation": ((0.002, 0.003), (0.0, 0.002)), "rotation": ((0.219,), (0.019,))},
    },
}


def locobot_actuation_noise(controller: str = "Proportional", multiplier: float = 1.0) -> ActuationNoise:
    """habitat-sim's LoCoBot noise model for ``controller`` (``"ILQR"``, ``"Proportional"``,
    ``"Movebase"``) scaled by ``multiplier`` (habitat's ``noise_multiplier``; the Habitat
    Challenge 2020 PointNav used Proportional at 0.5).

    The published figures are one 3-sigma truncated diagonal gaussian per motion, so the fitted
    mixture is exact with one component: mean and ``sqrt(variance)`` as habitat samples them,
    times ``multiplier``; the floor is ``0.95 * multiplier`` of the intended amount (habitat
    truncates the unscaled sample at -0.95 of it).
    """
    if controller not in LOCOBOT_FIGURES:
        raise OptionError("actuation_noise", f"unknown LoCoBot controller {controller!r}; choose one of {sorted(LOCOBOT_FIGURES)}")
    if not (math.isfinite(multiplier) and multiplier >= 0):
        raise OptionError("actuation_noise_multiplier", f"must be >= 0, got {multiplier}")
    figs = LOCOBOT_FIGURES[controller]

    def one(motion: str) -> GaussianMixture:
        (tm, tv), (rm, rv) = figs[motion]["translation"], figs[motion]["rotation"]
        mean = (tm[0], tm[1], rm[0])
        std = tuple(math.sqrt(v) for v in (*tv, *rv))
        return GaussianMixture((1.0,), (mean,), (std,), 3.0).scaled(multiplier)  # type: ignore[arg-type]

    return ActuationNoise(one("linear"), one("rotational"), 0.95 * multiplier, f"LoCoBot {controller} x{multiplier:g}")


def fit_gaussian_mixture(
    errors: np.ndarray, components: int = 3, *, seed: int = 0, iterations: int = 200, tol: float = 1e-8,
    min_std: float = 1e-6,
) -> GaussianMixture:
    """Fit a diagonal :class:`GaussianMixture` to measured motion errors ``(n, 3)`` by EM.

    For a robot's logged odometry against ground truth (what Active Neural SLAM fitted its
    per-action LoCoBot mixtures to). Initialisation: ``components`` distinct rows drawn with
    ``numpy.random.default_rng(seed)`` as means, the data's standard deviation as every
    component's; then expectation-maximisation (Dempster, Laird & Rubin 1977) until the mean
    log-likelihood improves by less than ``tol``. The result is untruncated in effect
    (``truncate=8``).
    """
    x = np.asarray(errors, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3 or len(x) < components:
        raise ValueError(f"errors must be (n >= {components}, 3), got shape {x.shape}")
    rng = np.random.default_rng(seed)
    n, k = len(x), int(components)
    mu = x[rng.choice(n, size=k, replace=False)].copy()
    var = np.tile(np.maximum(x.var(0), min_std**2), (k, 1))
    w = np.full(k, 1.0 / k)
    prev = -np.inf
    for _ in range(iterations):
        logp = (
            np.log(w)[None, :]
            - 0.5 * (((x[:, None, :] - mu[None]) ** 2) / var[None] + np.log(TWO_PI * var[None])).sum(-1)
        )
        top = logp.max(1, keepdims=True)
        norm = top[:, 0] + np.log(np.exp(logp - top).sum(1))
        resp = np.exp(logp - norm[:, None])
        ll = float(norm.mean())
        nk = resp.sum(0) + 1e-12
        w = nk / n
        mu = (resp.T @ x) / nk[:, None]
        var = np.maximum((resp.T @ (x**2)) / nk[:, None] - mu**2, min_std**2)
        if ll - prev < tol:
            break
        prev = ll
    order = np.argsort(-w)
    return GaussianMixture(
        tuple(float(v) for v in w[order]),
        tuple(tuple(float(v) for v in row) for row in mu[order]),  # type: ignore[misc]
        tuple(tuple(float(math.sqrt(v)) for v in row) for row in var[order]),  # type: ignore[misc]
        8.0,
    )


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
        actuation_noise: a robot noise model per action (see the module docstring); it
            replaces the two simple ones (use one or the other).
        seed: seed of the noise generators.
    """

    forward_step: float = 0.25
    turn_angle_deg: float = 10.0
    pitch_step_deg: float = 30.0
    max_pitch_deg: float = 60.0
    agent_radius: float = 0.18
    collision: Literal["slide", "stop"] = "slide"
    forward_noise_std: float = 0.0
    turn_noise_std_deg: float = 0.0
    actuation_noise: ActuationNoise | None = None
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
        if self.actuation_noise is not None:
            if not isinstance(self.actuation_noise, ActuationNoise):
                raise OptionError("actuation_noise", f"must be an ActuationNoise, got {type(self.actuation_noise).__name__}")
            if self.forward_noise_std > 0 or self.turn_noise_std_deg > 0:
                raise OptionError(
                    "actuation_noise", "replaces forward_noise_std / turn_noise_std_deg; set those to 0 or drop it"
                )
            self.actuation_noise.validate()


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


@helper
def _move_along(
    mask: np.ndarray, x: float, y: float, dx: float, dy: float, ox: float, oy: float, res: float
) -> tuple[float, float, float]:
    """Move from ``(x, y)`` by up to ``(dx, dy)`` metres, stopping short of the first blocked
    cell. Returns ``(new_x, new_y, fraction_of_the_motion_done)``.

    The segment is walked in grid units (column ``gx``, row ``gy``) with the Amanatides & Woo
    traversal: ``t`` in ``[0, 1]`` where it first enters a cell outside the grid or not in
    ``mask`` (the start cell is assumed open), ``2.0`` when it never does; at an exact corner
    both side cells are checked, so a segment never squeezes diagonally between two blocked
    cells. A motion cut short ends :data:`_BACKOFF_CELLS` before that boundary; if rounding
    still puts the end in a closed cell, the agent stays. (One compiled function: the traversal
    and the end-cell check used to be helpers of their own, each a separate compilation on a
    cold cache, ``benchmarks/cold_start_bench.py``.)
    """
    length = math.hypot(dx, dy)
    if length == 0.0:
        return x, y, 1.0
    h, w = mask.shape
    gx = (x - ox) / res
    gy = (y - oy) / res
    sx = dx / res
    sy = dy / res
    c = int(math.floor(gx))
    r = int(math.floor(gy))
    inf = math.inf
    if sx > 0.0:
        step_c, t_max_c, t_delta_c = 1, (c + 1.0 - gx) / sx, 1.0 / sx
    elif sx < 0.0:
        step_c, t_max_c, t_delta_c = -1, (c - gx) / sx, -1.0 / sx
    else:
        step_c, t_max_c, t_delta_c = 0, inf, inf
    if sy > 0.0:
        step_r, t_max_r, t_delta_r = 1, (r + 1.0 - gy) / sy, 1.0 / sy
    elif sy < 0.0:
        step_r, t_max_r, t_delta_r = -1, (r - gy) / sy, -1.0 / sy
    else:
        step_r, t_max_r, t_delta_r = 0, inf, inf
    t = 2.0  # the segment never enters a blocked cell
    while True:
        if t_max_c < t_max_r:
            tc = t_max_c
            if tc > 1.0:
                break
            c += step_c
            t_max_c += t_delta_c
        else:
            tc = t_max_r
            if tc > 1.0:
                break
            r += step_r
            t_max_r += t_delta_r
        if r < 0 or r >= h or c < 0 or c >= w or not mask[r, c]:
            t = tc
            break
    if t > 1.0:
        f = 1.0
    else:
        f = t - _BACKOFF_CELLS * res / length
        if f * length <= _MIN_MOVE:
            return x, y, 0.0
    nx = x + f * dx
    ny = y + f * dy
    # The end cell must be open (rounding may have put it across a boundary): else stay.
    ex = (nx - ox) / res
    ey = (ny - oy) / res
    if not (ex >= 0.0 and ey >= 0.0):  # also rejects NaN
        return x, y, 0.0
    ec = int(math.floor(ex))
    er = int(math.floor(ey))
    if not (er < h and ec < w and mask[er, ec]):
        return x, y, 0.0
    return nx, ny, f


@kernel
def _step_kernel(
    mask: np.ndarray,
    actions: np.ndarray,
    along: np.ndarray,
    lateral: np.ndarray,
    dheading: np.ndarray,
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
    caller). Stopped agents are skipped.

    FORWARD and the turns translate by ``along`` metres forward and ``lateral`` to the right
    (collision-checked, sliding if asked), then add ``dheading`` radians (clockwise); a noise-free
    turn has ``along = lateral = 0``."""
    for i in range(positions.shape[0]):
        if stopped[i]:
            continue
        a = actions[i]
        if a == 0:  # STOP
            stopped[i] = True
        elif a == 1 or a == 2 or a == 3:  # FORWARD, TURN_LEFT, TURN_RIGHT: translate, then rotate
            fw = along[i]
            lt = lateral[i]
            if fw != 0.0 or lt != 0.0:
                x = positions[i, 0]
                y = positions[i, 1]
                sh = math.sin(headings[i])
                ch = math.cos(headings[i])
                # forward (sin h, cos h), right (cos h, -sin h)
                dx = fw * sh + lt * ch
                dy = fw * ch - lt * sh
                length = abs(fw) if lt == 0.0 else math.hypot(dx, dy)
                nx, ny, f = _move_along(mask, x, y, dx, dy, ox, oy, res)
                if f >= 1.0:
                    positions[i, 0] = nx
                    positions[i, 1] = ny
                    moved[i] = length
                else:
                    collided[i] = True
                    if slide:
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
            dh = dheading[i]
            if dh != 0.0:
                h = headings[i] + dh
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
        #: One actuation-noise generator per agent (robot noise only; see :meth:`reseed_noise`).
        self._agent_rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(self.config.seed).spawn(b)]
        self._turn = math.radians(self.config.turn_angle_deg)
        self._pitch_step = math.radians(self.config.pitch_step_deg)
        self._max_pitch = math.radians(self.config.max_pitch_deg)
        # The first step compiles the step kernels, and a task's first observation the
        # renderer's: on a cold numba cache, lingonav.jit says so once (with this estimate).
        expect_compile(COLD_COMPILE_ESTIMATE_S)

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

        along = np.zeros(b)
        lateral = np.zeros(b)
        dheading = np.zeros(b)
        fwd = a == int(GridAction.FORWARD)
        left = a == int(GridAction.TURN_LEFT)
        right = a == int(GridAction.TURN_RIGHT)
        if cfg.actuation_noise is not None:
            along[fwd] = cfg.forward_step
            dheading[left] = -self._turn
            dheading[right] = self._turn
            self._add_actuation_noise(a, cfg.actuation_noise, along, lateral, dheading)
        else:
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
            along[fwd] = lengths[fwd]
            dheading[left] = -turns[left]
            dheading[right] = turns[right]

        _step_kernel(
            self.traversable, a, along, lateral, dheading, self._pitch_step, self._max_pitch, cfg.collision == "slide",
            float(self.scene.origin[0]), float(self.scene.origin[1]), float(self.scene.resolution),
            self.positions, self.headings, self.pitches, self.stopped, collided, moved,
        )  # fmt: skip
        self.path_length += moved
        self.collided[:] = collided
        return StepResult(collided=collided.copy(), moved=moved, stopped=self.stopped.copy())

    def reseed_noise(self, agents: np.ndarray, seeds: np.ndarray) -> None:
        """Restart the actuation-noise generators of ``agents`` from ``seeds`` (one int each):
        ``numpy.random.default_rng([config.seed, seed])``. A task calls it when an episode
        starts, so an episode's noise follows from its seed whatever slot or batch it runs in."""
        idx = self._agent_indices(agents)
        sd = np.asarray(seeds, dtype=np.int64).reshape(-1)
        if len(sd) != len(idx):
            raise ValueError(f"reseed_noise needs one seed per agent, got {len(sd)} for {len(idx)} agents")
        for i, s in zip(idx, sd):
            self._agent_rngs[int(i)] = np.random.default_rng([int(self.config.seed), int(s) & 0xFFFFFFFFFFFFFFFF])

    def _add_actuation_noise(
        self, a: np.ndarray, noise: ActuationNoise, along: np.ndarray, lateral: np.ndarray, dheading: np.ndarray
    ) -> None:
        """Add the robot noise of this step's FORWARD / TURN actions in place (see the module docstring)."""
        acting = np.flatnonzero(~self.stopped & (a != int(GridAction.STOP)))
        if len(acting) == 0:
            return
        u = np.empty((len(acting), 8))
        for j, i in enumerate(acting):
            u[j] = self._agent_rngs[int(i)].random(8)  # 8 draws per acting agent, whatever its action
        cfg = self.config
        n = len(acting)
        lo_f = np.full((n, 3), -np.inf)
        lo_f[:, 0] = -noise.floor_fraction * cfg.forward_step
        lo_t = np.full((n, 3), -np.inf)
        lo_t[:, 2] = -noise.floor_fraction * self._turn
        ef = noise.forward.sample(u[:, :4], lo_f)
        et = noise.turn.sample(u[:, 4:], lo_t)
        act = a[acting]
        f = act == int(GridAction.FORWARD)
        t = (act == int(GridAction.TURN_LEFT)) | (act == int(GridAction.TURN_RIGHT))
        sign = np.where(act == int(GridAction.TURN_LEFT), -1.0, 1.0)
        err = np.where(f[:, None], ef, et)
        moving = f | t
        ia = acting[moving]
        along[ia] += err[moving, 0]
        lateral[ia] += err[moving, 1]
        # FORWARD: positive rotation error turns left (counter-clockwise, heading decreases);
        # a turn: positive overshoots in the turn's direction.
        dheading[ia] += np.where(f[moving], -err[moving, 2], sign[moving] * err[moving, 2])

    @property
    def forward_vectors(self) -> np.ndarray:
        """``(B, 2)`` unit vectors each agent faces: ``(sin h, cos h)``."""
        return np.stack([np.sin(self.headings), np.cos(self.headings)], axis=1)
