"""Sensor noise for grid tasks, applied to the rendered images, and the noise presets.

The renderer draws perfect images; a task that wants realistic sensors post-processes them
here (the :meth:`~lingonav.tasks.batch.GridTaskBatch.apply_sensor_noise` hook). Actuation
noise lives in the simulator (:class:`lingonav.sim.grid_sim.ActuationNoise`); this module
only names it in the presets.

Models (habitat-sim's, reimplemented):

* **Depth, Redwood-style** (:func:`redwood_depth_noise`, after habitat-sim's
  ``RedwoodDepthNoiseModel``, from the Redwood indoor dataset's ``simdepth.py`` and the CLAMS
  sensor model of Teichman et al. 2013): each pixel reads the true depth at its own coordinates
  jittered by ``N(0, (0.25 m)^2)`` pixels (``m`` = multiplier), rounded, snapped to the even
  pixel of a 2x2 block (the sensor's half resolution); depth at or beyond 10 m reads 0 (no
  return); otherwise the disparity ``35.130 / d`` gets ``N(0, (0.027778 m)^2)`` and is quantised
  to 1/8: ``d' = 35.130 * 8 / round(8 (35.130 / d + e))`` (0 when that denominator is <= 0).
  Not reproduced: the per-pixel undistortion table ``redwood-depth-dist-model.npy`` (measured
  data we do not ship; we use its identity, ``f = 1``). :func:`redwood_depth_moments` gives
  the exact mean and standard deviation of the reading of a flat surface at depth ``d``
  (a sum over the quantisation bins), which the tests check the sampler against.
* **RGB, gaussian** (:func:`gaussian_rgb_noise`, habitat-sim's ``GaussianNoiseModel``):
  ``clip(v / 255 + c * N(0, 1), 0, 1) * 255`` per channel with intensity ``c``
  (``intensity_constant``), rounded to uint8 (habitat truncates; rounding keeps the mean).
  Away from the clip the reading has mean ``v`` and standard deviation ``255 c`` (plus the
  rounding's ``1/12`` of variance).

Seeding: :class:`SensorNoise` keeps one generator per slot; :meth:`SensorNoise.reseed`
restarts a slot's from ``numpy.random.default_rng([seed, slot_seed])``, and a task does so
when it loads an episode, so an episode's noise does not depend on its slot or batch width.

Presets (:data:`NOISE_PRESETS`, chosen by a task config's ``noise`` field; each setting can be
overridden on its own): ``"clean"`` -- no noise; ``"noisy"`` -- the Habitat Challenge 2020
PointNav sensors and actuation: LoCoBot, Proportional controller, noise multiplier 0.5;
Redwood depth, multiplier 1; gaussian RGB, intensity 0.1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import special

from lingonav.errors import OptionError
from lingonav.sim.grid_sim import (
    LOCOBOT_FIGURES,
    ActuationNoise,
    locobot_actuation_noise,
)

#: Redwood disparity constant (metres x disparity units) and its disparity noise (stdev).
REDWOOD_DISPARITY = 35.130
REDWOOD_DISPARITY_STD = 0.027778
REDWOOD_PIXEL_JITTER = 0.25
REDWOOD_MAX_DEPTH = 10.0


@dataclass(frozen=True)
class NoiseSettings:
    """Concrete noise settings of a task (what a preset resolves to).

    Attributes:
        actuation: ``"none"`` or ``"locobot-<controller>"`` (``ilqr``, ``proportional``, ``movebase``).
        actuation_multiplier: habitat's ``noise_multiplier`` on the LoCoBot model.
        depth_multiplier: Redwood depth noise multiplier (0 = perfect depth).
        rgb_intensity: gaussian RGB noise intensity ``c`` (0 = perfect RGB).
    """

    actuation: str = "none"
    actuation_multiplier: float = 1.0
    depth_multiplier: float = 0.0
    rgb_intensity: float = 0.0

    def validate(self) -> None:
        """Raise :class:`OptionError` naming the first setting that cannot be used."""
        if self.actuation != "none":
            controller = _controller(self.actuation)
            if controller is None:
                choices = ", ".join(["none", *(f"locobot-{c.lower()}" for c in LOCOBOT_FIGURES)])
                raise OptionError("actuation_noise", f"unknown model {self.actuation!r}; choose one of {choices}")
        for name, v in (
            ("actuation_noise_multiplier", self.actuation_multiplier),
            ("depth_noise_multiplier", self.depth_multiplier),
            ("rgb_noise_intensity", self.rgb_intensity),
        ):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise OptionError(name, f"must be a number >= 0, got {v!r}")

    def actuation_model(self) -> ActuationNoise | None:
        """The simulator's :class:`ActuationNoise`, or ``None`` for ``"none"`` (or a zero multiplier)."""
        if self.actuation == "none" or self.actuation_multiplier == 0:
            return None
        return locobot_actuation_noise(_controller(self.actuation) or "", float(self.actuation_multiplier))

    @property
    def any_sensor_noise(self) -> bool:
        return self.depth_multiplier > 0 or self.rgb_intensity > 0

    def describe(self) -> dict[str, Any]:
        """JSON-ready description (settings, and the actuation model's mixture parameters)."""
        out: dict[str, Any] = asdict(self)
        model = self.actuation_model()
        if model is not None:
            out["actuation_model"] = {
                "name": model.name, "floor_fraction": model.floor_fraction,
                "forward": asdict(model.forward), "turn": asdict(model.turn),
                "axes": ["along_m", "lateral_m", "rotation_rad"],
            }
        out["depth_model"] = "Redwood (habitat-sim RedwoodDepthNoiseModel, without the undistortion table)" if self.depth_multiplier else "none"
        out["rgb_model"] = "gaussian (habitat-sim GaussianNoiseModel)" if self.rgb_intensity else "none"
        return out


def _controller(name: str) -> str | None:
    if not name.startswith("locobot-"):
        return None
    want = name[len("locobot-") :].lower()
    return next((c for c in LOCOBOT_FIGURES if c.lower() == want), None)


#: The named presets of a task's ``noise`` field.
NOISE_PRESETS: dict[str, NoiseSettings] = {
    "clean": NoiseSettings(),
    "noisy": NoiseSettings("locobot-proportional", 0.5, 1.0, 0.1),
}


def resolve_noise(
    preset: str,
    *,
    actuation: str | None = None,
    actuation_multiplier: float | None = None,
    depth_multiplier: float | None = None,
    rgb_intensity: float | None = None,
) -> NoiseSettings:
    """The settings of ``preset`` with every non-``None`` override applied (validated)."""
    if preset not in NOISE_PRESETS:
        raise OptionError("noise", f"unknown preset {preset!r}; choose one of {', '.join(NOISE_PRESETS)}")
    base = NOISE_PRESETS[preset]
    s = NoiseSettings(
        base.actuation if actuation is None else actuation,
        base.actuation_multiplier if actuation_multiplier is None else actuation_multiplier,
        base.depth_multiplier if depth_multiplier is None else depth_multiplier,
        base.rgb_intensity if rgb_intensity is None else rgb_intensity,
    )
    s.validate()
    return s


# --- depth -----------------------------------------------------------------------------
def redwood_depth_noise(depth: np.ndarray, rng: np.random.Generator, multiplier: float = 1.0) -> np.ndarray:
    """One noisy reading of a z-depth image ``(H, W)`` in metres (see the module docstring).

    Draws ``3 * H * W`` standard normals from ``rng``; returns float32.
    """
    d = np.asarray(depth, dtype=np.float32)
    h, w = d.shape
    r = rng.standard_normal((3, h, w)).astype(np.float32)
    jj, ii = np.meshgrid(np.arange(h, dtype=np.float32), np.arange(w, dtype=np.float32), indexing="ij")
    y = (np.clip(jj + r[0] * REDWOOD_PIXEL_JITTER * multiplier, 0.0, h - 1.0) + 0.5).astype(np.int64)
    x = (np.clip(ii + r[1] * REDWOOD_PIXEL_JITTER * multiplier, 0.0, w - 1.0) + 0.5).astype(np.int64)
    g = d[y - y % 2, x - x % 2]
    out = np.zeros((h, w), dtype=np.float32)
    ok = (g < REDWOOD_MAX_DEPTH) & (g > 0)
    denom = np.round((REDWOOD_DISPARITY / g[ok] + r[2][ok] * REDWOOD_DISPARITY_STD * multiplier) * 8.0)
    vals = np.zeros(denom.shape, dtype=np.float32)
    pos = denom > 1e-5
    vals[pos] = REDWOOD_DISPARITY * 8.0 / denom[pos]
    out[ok] = vals
    return out


def redwood_depth_moments(depth: float, multiplier: float = 1.0) -> tuple[float, float]:
    """Exact mean and standard deviation of the Redwood reading of a flat surface at ``depth`` m.

    The pixel jitter does not matter on a flat surface; the reading is ``35.130 * 8 / n`` with
    probability ``P(n) = Phi((n + 1/2) / 8 - D) / s) - Phi(((n - 1/2) / 8 - D) / s)`` for each
    integer ``n >= 1`` (``D = 35.130 / depth``, ``s = 0.027778 * multiplier``) and 0 otherwise.
    """
    if depth >= REDWOOD_MAX_DEPTH or depth <= 0:
        return 0.0, 0.0
    disp = REDWOOD_DISPARITY / depth
    s = REDWOOD_DISPARITY_STD * multiplier
    if s == 0:
        n = np.array([np.round(disp * 8.0)])
        p = np.array([1.0])
    else:
        lo = max(1, int(math.floor((disp - 10 * s) * 8)) - 1)
        hi = int(math.ceil((disp + 10 * s) * 8)) + 1
        n = np.arange(lo, hi + 1, dtype=float)
        p = special.ndtr(((n + 0.5) / 8.0 - disp) / s) - special.ndtr(((n - 0.5) / 8.0 - disp) / s)
    v = REDWOOD_DISPARITY * 8.0 / n
    mean = float((p * v).sum())
    var = float((p * v * v).sum() - mean**2)
    return mean, math.sqrt(max(var, 0.0))


# --- rgb -------------------------------------------------------------------------------
def gaussian_rgb_noise(rgb: np.ndarray, rng: np.random.Generator, intensity: float = 0.1) -> np.ndarray:
    """One noisy reading of a uint8 image ``(H, W, C)`` (see the module docstring); draws ``H*W*C`` normals."""
    img = np.asarray(rgb)
    noisy = img.astype(np.float32) / 255.0 + np.float32(intensity) * rng.standard_normal(img.shape, dtype=np.float32)
    return np.rint(np.clip(noisy, 0.0, 1.0) * 255.0).astype(np.uint8)


# --- per-slot application ----------------------------------------------------------------
class SensorNoise:
    """Per-slot seeded sensor noise for a batch of ``num_slots`` (see the module docstring)."""

    def __init__(self, settings: NoiseSettings, num_slots: int, seed: int = 0) -> None:
        settings.validate()
        self.settings = settings
        self.seed = int(seed)
        self.rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(self.seed).spawn(int(num_slots))]

    def reseed(self, slot: int, slot_seed: int) -> None:
        """Restart ``slot``'s generator from ``(seed, slot_seed)``."""
        self.rngs[slot] = np.random.default_rng([self.seed, int(slot_seed) & 0xFFFFFFFFFFFFFFFF])

    def apply(self, frames: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Noisy copies of ``frames`` (``depth`` ``(B, H, W, 1)``, ``rgb`` ``(B, H, W, 3)``; other keys as they are).

        The inputs are never written (they may be the renderer's buffers). Slot ``b`` draws
        from its own generator, depth first, then RGB.
        """
        s = self.settings
        out = dict(frames)
        depth = frames.get("depth") if s.depth_multiplier > 0 else None
        rgb = frames.get("rgb") if s.rgb_intensity > 0 else None
        nd = np.empty_like(depth) if depth is not None else None
        nr = np.empty_like(rgb) if rgb is not None else None
        for b, rng in enumerate(self.rngs):
            if nd is not None:
                nd[b, ..., 0] = redwood_depth_noise(depth[b, ..., 0], rng, s.depth_multiplier)  # type: ignore[index]
            if nr is not None:
                nr[b] = gaussian_rgb_noise(rgb[b], rng, s.rgb_intensity)  # type: ignore[index]
        if nd is not None:
            out["depth"] = nd
        if nr is not None:
            out["rgb"] = nr
        return out


def episode_seed(episode_id: str, count: int = 0) -> int:
    """A stable 63-bit seed (BLAKE2b) of an episode id and the number of times it was loaded
    before, so evaluation runs that load each episode once give every agent the same noise
    draws, while training that replays an episode gets fresh ones."""
    import hashlib

    h = hashlib.blake2b(f"{episode_id}#{count}".encode(), digest_size=8).digest()
    return int.from_bytes(h, "little") & 0x7FFFFFFFFFFFFFFF
