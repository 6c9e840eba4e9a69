"""Typed descriptions of the sensors an agent carries, and one call that reads them all.

A :class:`SensorSuite` is an ordered tuple of :class:`SensorSpec` (name, kind, shape, dtype,
bounds); environments derive their Gymnasium observation space from it
(:meth:`SensorSuite.to_gymnasium_space`) and fill observations with :func:`observe`, which
calls the renderer once for exactly the images the suite needs.

Kinds:

* ``rgb`` (H, W, 3) uint8; ``depth`` (H, W, 1) float32 metres (Habitat's layout);
  ``semantic_room`` (H, W) int16 room-type index; ``semantic_object`` (H, W) int32 object id
  (both -1 for nothing).
* ``panorama_rgb`` (n, H, W, 3), ``panorama_depth`` (n, H, W, 1), ``panorama_semantic_room``
  and ``panorama_semantic_object`` (n, H, W): ``n`` views in the order of
  :func:`lingonav.sim.render.panorama_view_angles`.
Vector kinds, in one of two conventions (:func:`observe`'s ``convention``, see
:data:`VECTOR_CONVENTIONS`). lingonav positions are ``(x, y)`` with ``+y`` north and headings
clockwise from ``+y`` (forward ``(sin h, cos h)``, right ``(cos h, -sin h)``).

* ``gps`` (2,) float32: position relative to the episode start, in the start frame.
  ``"lingonav"`` (default): ``(right, ahead)``, metres to the start heading's right and ahead.
  ``"habitat"``: ``(ahead, right)``, as habitat-lab's ``GPSSensor`` (2-D), which returns
  ``[-z, x]`` of the position in the start frame (forward = -z, right = +x).
* ``compass`` (1,) float32: heading relative to the start heading. ``"lingonav"``:
  ``wrap(h - h_start)`` in ``[-pi, pi)``, positive = turned **clockwise** (right).
  ``"habitat"``: positive = turned **counter-clockwise** (left), in ``[-pi, pi]``, as
  habitat-lab's ``CompassSensor`` (a yaw about +y, which turns -z towards -x).
* ``pointgoal`` (2,) float32: the goal in the agent's frame in polar form ``(rho, phi)``,
  ``rho`` the Euclidean distance, the quantity habitat-lab's ``PointGoalWithGPSCompassSensor``
  observes (``goal_format="POLAR"``, 2-D). ``"lingonav"``: ``phi = wrap(atan2(dx, dy) - h)`` in
  ``[-pi, pi)``, positive = goal to the **right** (clockwise). ``"habitat"``:
  ``phi = atan2(left, forward)`` in ``[-pi, pi]``, positive = goal to the **left**, as
  habitat-lab (``cartesian_to_polar(-z, x)`` of the goal in the agent frame, angle negated).
  ``phi = 0`` on the goal. See :func:`goal_polar`.

So the default (lingonav) convention has the opposite sign of Habitat's for ``compass`` and
``pointgoal`` and the other component order for ``gps``; pass ``convention="habitat"`` to
feed a policy trained on habitat-lab.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Iterator, Literal

import numpy as np

from lingonav.errors import OptionError
from lingonav.world.vocab import ROOM_TYPES

if TYPE_CHECKING:
    from lingonav.sim.render import Renderer

__all__ = [
    "SENSOR_KINDS",
    "VECTOR_CONVENTIONS",
    "SensorKind",
    "SensorSpec",
    "SensorSuite",
    "VectorConvention",
    "check_convention",
    "goal_polar",
    "observe",
    "vector_sensor",
]

SensorKind = Literal[
    "rgb", "depth", "semantic_room", "semantic_object",
    "panorama_rgb", "panorama_depth", "panorama_semantic_room", "panorama_semantic_object",
    "gps", "compass", "pointgoal",
]  # fmt: skip
SENSOR_KINDS: tuple[str, ...] = (
    "rgb", "depth", "semantic_room", "semantic_object",
    "panorama_rgb", "panorama_depth", "panorama_semantic_room", "panorama_semantic_object",
    "gps", "compass", "pointgoal",
)  # fmt: skip

#: Conventions of the vector sensors (gps, compass, pointgoal): lingonav's own or habitat-lab's.
VectorConvention = Literal["lingonav", "habitat"]
VECTOR_CONVENTIONS: tuple[str, ...] = ("lingonav", "habitat")

# Renderer output behind each image kind.
_IMAGE_OUTPUT = {
    "rgb": "rgb", "depth": "depth", "semantic_room": "semantic_room", "semantic_object": "semantic_object",
    "panorama_rgb": "rgb", "panorama_depth": "depth",
    "panorama_semantic_room": "semantic_room", "panorama_semantic_object": "semantic_object",
}  # fmt: skip
_INT32_MAX = float(np.iinfo(np.int32).max)


@dataclass(frozen=True)
class SensorSpec:
    """One sensor: its observation ``name``, ``kind``, array ``shape`` (per agent, without the
    batch axis), numpy ``dtype`` name and elementwise bounds ``low``/``high``."""

    name: str
    kind: SensorKind
    shape: tuple[int, ...]
    dtype: str
    low: float
    high: float

    def __post_init__(self) -> None:
        if self.kind not in SENSOR_KINDS:
            raise OptionError("kind", f"unknown sensor kind {self.kind!r}; choose from {', '.join(SENSOR_KINDS)}")
        object.__setattr__(self, "shape", tuple(int(v) for v in self.shape))
        np.dtype(self.dtype)  # raises TypeError on a bad dtype name

    @property
    def is_image(self) -> bool:
        return self.kind in _IMAGE_OUTPUT

    @property
    def is_panorama(self) -> bool:
        return self.kind.startswith("panorama_")

    @property
    def image_size(self) -> tuple[int, int] | None:
        """``(height, width)`` of an image sensor, ``None`` otherwise."""
        if not self.is_image:
            return None
        dims = self.shape[1:] if self.is_panorama else self.shape
        return dims[0], dims[1]

    @staticmethod
    def image(name: str, kind: SensorKind, height: int, width: int, *, far: float = 15.0, n_views: int | None = None) -> "SensorSpec":
        """An image sensor of ``kind`` (panorama kinds need ``n_views``) with the right dtype,
        shape and bounds; depth is bounded by ``far``."""
        base = kind[len("panorama_"):] if kind.startswith("panorama_") else kind
        if base == "rgb":
            shape: tuple[int, ...] = (height, width, 3)
            dtype, low, high = "uint8", 0.0, 255.0
        elif base == "depth":
            shape, dtype, low, high = (height, width, 1), "float32", 0.0, float(far)
        elif base == "semantic_room":
            shape, dtype, low, high = (height, width), "int16", -1.0, float(len(ROOM_TYPES) - 1)
        elif base == "semantic_object":
            shape, dtype, low, high = (height, width), "int32", -1.0, _INT32_MAX
        else:
            raise OptionError("kind", f"{kind!r} is not an image sensor")
        if kind.startswith("panorama_"):
            if n_views is None or n_views < 1:
                raise OptionError("n_views", f"panorama sensor {name!r} needs n_views >= 1")
            shape = (int(n_views), *shape)
        return SensorSpec(name, kind, shape, dtype, low, high)


_VECTOR_SPECS = {
    "gps": ((2,), -1e6, 1e6),
    "compass": ((1,), -math.pi, math.pi),
    "pointgoal": ((2,), -math.pi, 1e6),  # rho in [0, inf), phi in [-pi, pi): one loose box
}


@dataclass(frozen=True)
class SensorSuite:
    """An ordered, name-unique tuple of :class:`SensorSpec`."""

    specs: tuple[SensorSpec, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "specs", tuple(self.specs))
        names = [s.name for s in self.specs]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise OptionError("sensors", f"duplicate sensor names {dup}")
        sizes = {s.image_size for s in self.specs if s.is_image}
        if len(sizes) > 1:
            raise OptionError("sensors", f"image sensors must share one (height, width), got {sorted(sizes)}")
        views = {s.shape[0] for s in self.specs if s.is_panorama}
        if len(views) > 1:
            raise OptionError("sensors", f"panorama sensors must share one n_views, got {sorted(views)}")

    def __iter__(self) -> Iterator[SensorSpec]:
        return iter(self.specs)

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, name: str) -> SensorSpec:
        for s in self.specs:
            if s.name == name:
                return s
        raise KeyError(f"no sensor named {name!r}; have {', '.join(self.names())}")

    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """``{name: shape}`` per agent (no batch axis)."""
        return {s.name: s.shape for s in self.specs}

    def dtypes(self) -> dict[str, np.dtype]:
        return {s.name: np.dtype(s.dtype) for s in self.specs}

    @property
    def image_size(self) -> tuple[int, int] | None:
        """The shared ``(height, width)`` of the image sensors, ``None`` if there are none."""
        for s in self.specs:
            if s.is_image:
                return s.image_size
        return None

    @property
    def n_views(self) -> int | None:
        for s in self.specs:
            if s.is_panorama:
                return s.shape[0]
        return None

    # -- common suites ------------------------------------------------------------------
    @classmethod
    def rgb(cls, height: int, width: int) -> "SensorSuite":
        return cls((SensorSpec.image("rgb", "rgb", height, width),))

    @classmethod
    def rgbd(cls, height: int, width: int, *, far: float = 15.0) -> "SensorSuite":
        """RGB + depth, named ``"rgb"`` and ``"depth"``."""
        return cls((SensorSpec.image("rgb", "rgb", height, width), SensorSpec.image("depth", "depth", height, width, far=far)))

    @classmethod
    def pointnav(cls, height: int, width: int, *, far: float = 15.0, depth_only: bool = False) -> "SensorSuite":
        """Habitat PointNav: (RGB +) depth + ``pointgoal`` (polar goal with GPS+compass)."""
        specs = [] if depth_only else [SensorSpec.image("rgb", "rgb", height, width)]
        specs.append(SensorSpec.image("depth", "depth", height, width, far=far))
        specs.append(vector_sensor("pointgoal", "pointgoal"))
        return cls(tuple(specs))

    @classmethod
    def panorama(cls, height: int, width: int, n_views: int, *, depth: bool = False, far: float = 15.0) -> "SensorSuite":
        specs = [SensorSpec.image("panorama_rgb", "panorama_rgb", height, width, n_views=n_views)]
        if depth:
            specs.append(SensorSpec.image("panorama_depth", "panorama_depth", height, width, far=far, n_views=n_views))
        return cls(tuple(specs))

    def to_gymnasium_space(self) -> Any:
        """A ``gymnasium.spaces.Dict`` of ``Box`` spaces, one per sensor (per agent).

        Gymnasium is imported here so the rest of lingonav works without it.
        """
        try:
            from gymnasium import spaces
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("SensorSuite.to_gymnasium_space needs gymnasium: pip install gymnasium") from exc
        boxes = {}
        for s in self.specs:
            dt = np.dtype(s.dtype)
            if dt.kind in "iu":
                info = np.iinfo(dt)
                low, high = max(s.low, info.min), min(s.high, info.max)
            else:
                low, high = s.low, s.high
            boxes[s.name] = spaces.Box(low=np.asarray(low, dt).item(), high=np.asarray(high, dt).item(), shape=s.shape, dtype=dt)
        return spaces.Dict(boxes)


def vector_sensor(name: str, kind: Literal["gps", "compass", "pointgoal"]) -> SensorSpec:
    """A ``gps`` / ``compass`` / ``pointgoal`` sensor spec (float32)."""
    if kind not in _VECTOR_SPECS:
        raise OptionError("kind", f"{kind!r} is not a vector sensor; choose from {', '.join(_VECTOR_SPECS)}")
    shape, low, high = _VECTOR_SPECS[kind]
    return SensorSpec(name, kind, shape, "float32", low, high)



def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def check_convention(convention: str, option: str = "convention") -> str:
    """``convention`` if it is one of :data:`VECTOR_CONVENTIONS`, else an :class:`OptionError` naming ``option``."""
    if convention not in VECTOR_CONVENTIONS:
        raise OptionError(option, f"unknown convention {convention!r}; choose from {', '.join(VECTOR_CONVENTIONS)}")
    return convention


def goal_polar(
    positions: np.ndarray, headings: np.ndarray, goals: np.ndarray, convention: VectorConvention = "lingonav"
) -> np.ndarray:
    """``(B, 2)`` float64 ``(rho, phi)`` of ``goals`` relative to agents at ``positions`` facing ``headings``.

    ``d = goal - position``, ``rho = |d|``. ``convention="lingonav"``: ``phi = wrap(atan2(d_x,
    d_y) - h)`` in ``[-pi, pi)``, positive = goal to the right. ``"habitat"``: ``phi =
    atan2(left, forward)`` with ``forward = d . (sin h, cos h)``, ``left = -d . (cos h, -sin h)``,
    in ``[-pi, pi]``, positive = goal to the left (habitat-lab's ``PointGoalSensor``, polar, 2-D).
    ``phi = 0`` where ``rho = 0``.
    """
    check_convention(convention)
    d = np.asarray(goals, dtype=np.float64).reshape(-1, 2) - np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    h = np.asarray(headings, dtype=np.float64).reshape(-1)
    rho = np.hypot(d[:, 0], d[:, 1])
    if convention == "habitat":
        forward = d[:, 0] * np.sin(h) + d[:, 1] * np.cos(h)
        right = d[:, 0] * np.cos(h) - d[:, 1] * np.sin(h)
        phi = -np.arctan2(right, forward)
    else:
        phi = _wrap(np.arctan2(d[:, 0], d[:, 1]) - h)  # clockwise from +y, like headings
    return np.stack([rho, np.where(rho > 0, phi, 0.0)], axis=1)


def observe(
    renderer: "Renderer | None",
    positions: np.ndarray,
    headings: np.ndarray,
    pitches: np.ndarray | None,
    suite: SensorSuite,
    *,
    start_positions: np.ndarray | None = None,
    start_headings: np.ndarray | None = None,
    goals: np.ndarray | None = None,
    panorama_elevation: float = 0.0,
    convention: VectorConvention = "lingonav",
) -> dict[str, np.ndarray]:
    """Read every sensor of ``suite`` for B agents: ``{name: (B, *spec.shape) array}``.

    Calls ``renderer.render`` once for the per-view images (only the outputs needed) and
    ``renderer.render_panorama`` once if there are panorama sensors. ``gps`` and ``compass``
    need ``start_positions``/``start_headings``; ``pointgoal`` needs ``goals`` (B, 2).
    ``renderer`` may be ``None`` for a suite without image sensors. ``convention`` picks
    lingonav's or habitat-lab's axes and signs for ``gps``, ``compass`` and ``pointgoal``
    (see the module docstring).
    """
    check_convention(convention)
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    hd = np.asarray(headings, dtype=np.float64).reshape(-1)
    nb = pos.shape[0]
    obs: dict[str, np.ndarray] = {}
    views = [s for s in suite if s.is_image and not s.is_panorama]
    panos = [s for s in suite if s.is_panorama]
    if views or panos:
        if renderer is None:
            raise OptionError("sensors", "image sensors need a renderer")
        size = suite.image_size
        cfg = renderer.config
        if size != (int(cfg.height), int(cfg.width)):
            raise OptionError("sensors", f"image sensors are {size[0]}x{size[1]} (HxW) but the renderer draws {cfg.height}x{cfg.width}")
    if views:
        frames = renderer.render(pos, hd, pitches, outputs=tuple(dict.fromkeys(_IMAGE_OUTPUT[s.kind] for s in views)))
        for s in views:
            obs[s.name] = _as_spec(frames[_IMAGE_OUTPUT[s.kind]], s, nb)
    if panos:
        frames = renderer.render_panorama(pos, hd, panos[0].shape[0], panorama_elevation,
                                          outputs=tuple(dict.fromkeys(_IMAGE_OUTPUT[s.kind] for s in panos)))  # fmt: skip
        for s in panos:
            obs[s.name] = _as_spec(frames[_IMAGE_OUTPUT[s.kind]], s, nb)
    for s in suite:
        if s.kind == "gps":
            if start_positions is None or start_headings is None:
                raise OptionError(s.name, "gps needs start_positions and start_headings")
            sp = np.asarray(start_positions, dtype=np.float64).reshape(nb, 2)
            sh = np.asarray(start_headings, dtype=np.float64).reshape(nb)
            d = pos - sp
            # Start frame: forward (sin h, cos h), right (cos h, -sin h).
            right = d[:, 0] * np.cos(sh) - d[:, 1] * np.sin(sh)
            ahead = d[:, 0] * np.sin(sh) + d[:, 1] * np.cos(sh)
            pair = (ahead, right) if convention == "habitat" else (right, ahead)
            obs[s.name] = np.stack(pair, axis=1).astype(np.float32)
        elif s.kind == "compass":
            if start_headings is None:
                raise OptionError(s.name, "compass needs start_headings")
            sh = np.asarray(start_headings, dtype=np.float64).reshape(nb)
            if convention == "habitat":  # counter-clockwise turn from the start heading
                turn = sh - hd
                compass = np.arctan2(np.sin(turn), np.cos(turn))
            else:
                compass = _wrap(hd - sh)
            obs[s.name] = compass.astype(np.float32)[:, None]
        elif s.kind == "pointgoal":
            if goals is None:
                raise OptionError(s.name, "pointgoal needs goals (B, 2)")
            g = np.asarray(goals, dtype=np.float64).reshape(nb, 2)
            obs[s.name] = goal_polar(pos, hd, g, convention).astype(np.float32)
    return {s.name: obs[s.name] for s in suite}


def _as_spec(arr: np.ndarray, spec: SensorSpec, nb: int) -> np.ndarray:
    """Renderer array reshaped/cast to the spec's layout (depth gains a trailing channel)."""
    out = arr.reshape((nb, *spec.shape))
    return out if out.dtype == np.dtype(spec.dtype) else out.astype(spec.dtype)
