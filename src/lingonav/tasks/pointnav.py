"""PointNav on GridSim: reach a point given as GPS+compass.

Observation of the goal: ``pointgoal`` = (rho, phi), the distance in metres and the angle in
radians of the goal relative to the agent's current pose (what Habitat's
``PointGoalWithGPSCompassSensor`` observes in polar form, 2-D). The sign of ``phi`` is a
convention, :attr:`PointNavConfig.pointgoal_convention`:

* ``"lingonav"`` (default): ``phi > 0`` means the goal is to the agent's **right** (clockwise,
  like lingonav headings), ``phi = wrap(atan2(dx, dy) - heading)`` in ``[-pi, pi)``.
* ``"habitat"``: ``phi > 0`` means the goal is to the agent's **left** (counter-clockwise), as
  habitat-lab's ``PointGoalSensor._compute_pointgoal`` with ``goal_format="POLAR"``,
  ``dimensionality=2``: with the goal in the agent frame (forward = -z, right = +x) it returns
  ``(rho, -atan2(x, -z))`` = ``(rho, atan2(left, forward))``, in ``[-pi, pi]``. Only the sign
  differs: ``phi_habitat = -phi_lingonav``, except for a goal exactly behind the agent, where
  either is ``-pi`` or ``pi``.

Actions: STOP, FORWARD 0.25 m, TURN_LEFT / TURN_RIGHT 30 degrees, LOOK_UP / LOOK_DOWN 30 degrees.

Success rule: the agent calls STOP while its geodesic distance to the goal is below
``success_distance`` (default 0.36 m = two agent radii of 0.18 m, Habitat's PointNav rule,
strict ``<`` as in habitat-lab's ``Success`` measure).

Episodes are rejection-sampled as Habitat's generator does: start and goal traversable,
geodesic distance in ``[min_geodesic, max_geodesic]`` and geodesic / Euclidean ratio above
``min_geo_euclid_ratio`` (1.1), so straight-line episodes are excluded.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lingonav.errors import OptionError
from lingonav.sim.grid_sim import GridSimConfig
from lingonav.sim.sensors import (
    VECTOR_CONVENTIONS,
    VectorConvention,
    check_convention,
    goal_polar,
)
from lingonav.tasks.batch import GridTaskBatch
from lingonav.tasks.episode import Episode, PointNavEpisode
from lingonav.tasks.noise import NoiseSettings, SensorNoise, episode_seed, resolve_noise
from lingonav.tasks.registry import TaskSpec, register_task
from lingonav.tasks.rewards import RewardConfig
from lingonav.world.geodesic import DistanceField, distance_field, traversable_mask
from lingonav.world.scene import Scene

#: Sign conventions of the pointgoal bearing (see :func:`pointgoal_polar`).
PointGoalConvention = VectorConvention
POINTGOAL_CONVENTIONS: tuple[str, ...] = VECTOR_CONVENTIONS


@dataclass
class PointNavConfig:
    """PointNav task parameters (Habitat PointNav defaults where they exist).

    ``pointgoal_convention`` is the sign of the observed bearing ``phi`` (see the module
    docstring and :func:`pointgoal_polar`): ``"lingonav"`` (default, positive = goal to the
    right) or ``"habitat"`` (positive = goal to the left, habitat-lab's ``PointGoalSensor``).

    ``goal_sensor``: ``"gps_compass"`` (default) observes the goal relative to the current pose
    every step (habitat's ``PointGoalWithGPSCompassSensor``); ``"start_only"`` observes it
    relative to the *start* pose, the same reading all episode (habitat's static
    ``PointGoalSensor``; the Habitat Challenge 2020 setting), so an agent must localise itself.

    Noise (:mod:`lingonav.tasks.noise`): ``noise`` names a preset, ``"clean"`` (default) or
    ``"noisy"`` (Habitat Challenge 2020: LoCoBot Proportional actuation x0.5, Redwood depth,
    gaussian RGB 0.1); ``actuation_noise`` (``"none"`` or ``"locobot-ilqr"`` /
    ``"locobot-proportional"`` / ``"locobot-movebase"``), ``actuation_noise_multiplier``,
    ``depth_noise_multiplier`` and ``rgb_noise_intensity`` override the preset one by one
    (``None`` = the preset's). All are keywords of ``gym.make("lingonav/PointNav-v0", ...)``.
    Every draw is seeded: per slot, restarted from the batch seed and the episode id on each
    load (:func:`lingonav.tasks.noise.episode_seed`).
    """

    agent_radius: float = 0.18
    success_distance: float = 0.36
    forward_step: float = 0.25
    turn_angle_deg: float = 30.0
    pitch_step_deg: float = 30.0
    max_steps: int = 500
    min_geodesic: float = 1.0
    max_geodesic: float = 30.0
    min_geo_euclid_ratio: float = 1.1
    max_tries: int = 200
    start_clearance: float = 0.1
    rewards: RewardConfig = field(default_factory=RewardConfig)
    pointgoal_convention: PointGoalConvention = "lingonav"
    goal_sensor: str = "gps_compass"
    noise: str = "clean"
    actuation_noise: str | None = None
    actuation_noise_multiplier: float | None = None
    depth_noise_multiplier: float | None = None
    rgb_noise_intensity: float | None = None

    def __post_init__(self) -> None:
        check_pointgoal_convention(self.pointgoal_convention)
        if self.goal_sensor not in GOAL_SENSORS:
            raise OptionError("goal_sensor", f"must be one of {', '.join(GOAL_SENSORS)}, got {self.goal_sensor!r}")
        self.noise_settings()  # validates the noise fields

    def noise_settings(self) -> NoiseSettings:
        """The concrete noise settings: the ``noise`` preset with the per-setting overrides."""
        return resolve_noise(
            self.noise, actuation=self.actuation_noise, actuation_multiplier=self.actuation_noise_multiplier,
            depth_multiplier=self.depth_noise_multiplier, rgb_intensity=self.rgb_noise_intensity,
        )

    def sim_config(self, seed: int = 0) -> GridSimConfig:
        return GridSimConfig(
            forward_step=self.forward_step,
            turn_angle_deg=self.turn_angle_deg,
            pitch_step_deg=self.pitch_step_deg,
            agent_radius=self.agent_radius,
            actuation_noise=self.noise_settings().actuation_model(),
            seed=seed,
        )


#: Values of :attr:`PointNavConfig.goal_sensor`.
GOAL_SENSORS: tuple[str, ...] = ("gps_compass", "start_only")


def check_pointgoal_convention(convention: str) -> str:
    """``convention`` if it is one of :data:`POINTGOAL_CONVENTIONS`, else an :class:`OptionError`."""
    return check_convention(convention, "pointgoal_convention")


def pointgoal_polar(
    positions: np.ndarray, headings: np.ndarray, goals: np.ndarray, convention: PointGoalConvention = "lingonav"
) -> np.ndarray:
    """``(B, 2)`` array of (rho, phi): goal distance and bearing relative to each agent.

    Positions are ``(x, y)`` with ``+y`` north and headings clockwise from ``+y`` (forward is
    ``(sin h, cos h)``, right ``(cos h, -sin h)``); ``d = goal - position``, ``rho = |d|``.

    * ``convention="lingonav"`` (default): ``phi = wrap(atan2(d_x, d_y) - h)`` in ``[-pi, pi)``;
      positive = goal to the **right** (clockwise).
    * ``convention="habitat"``: ``phi = atan2(left, forward)`` with ``forward = d . (sin h, cos h)``
      and ``left = -d . (cos h, -sin h)``, in ``[-pi, pi]``; positive = goal to the **left**, as
      habitat-lab's ``PointGoalSensor`` / ``PointGoalWithGPSCompassSensor`` (``POLAR``, 2-D:
      ``cartesian_to_polar(-z, x)`` of the goal in the agent frame, angle negated).

    ``phi = 0`` when the agent is on the goal (``rho = 0``) in both conventions.
    """
    return goal_polar(positions, headings, goals, check_pointgoal_convention(convention))


def start_heading(rng: np.random.Generator, turn_angle_deg: float) -> float:
    """A random start heading on the agent's turn grid (a multiple of the turn angle), so that
    every axis-aligned corridor can be entered head-on with the discrete turns."""
    n = max(1, int(round(360.0 / turn_angle_deg)))
    return float(np.deg2rad(int(rng.integers(n)) * 360.0 / n))


def goal_field(scene: Scene, episode: PointNavEpisode, config: PointNavConfig) -> DistanceField:
    """Geodesic distance field to the episode's goal (cached on the scene, keyed by goal)."""
    key = ("pointnav_goal", tuple(round(v, 4) for v in episode.goal_position), config.agent_radius)
    cache = scene.cache.setdefault("pointnav_fields", {})
    if key not in cache:
        if len(cache) > 64:  # bounded: one field is H*W floats
            cache.pop(next(iter(cache)))
        cache[key] = distance_field(scene, episode.goal_position, config.agent_radius)
    return cache[key]


def sample_pointnav_episodes(
    scene: Scene,
    count: int,
    *,
    seed: int,
    config: PointNavConfig | None = None,
    split: str = "train",
) -> list[PointNavEpisode]:
    """Rejection-sample ``count`` PointNav episodes in ``scene`` (deterministic in ``seed``)."""
    cfg = config or PointNavConfig()
    rng = np.random.default_rng(seed)
    # Start and goal keep a margin of clearance beyond the agent radius (no points wedged in a
    # one-cell gap between furniture), inside rooms (not in door openings).
    mask = traversable_mask(scene, cfg.agent_radius + cfg.start_clearance)
    cells = np.argwhere(mask & (scene.room_ids >= 0))
    if len(cells) < 2:
        raise ValueError(f"scene {scene.id!r} has fewer than two traversable cells for radius {cfg.agent_radius}")
    episodes: list[PointNavEpisode] = []
    tries = 0
    while len(episodes) < count and tries < cfg.max_tries * max(count, 1):
        tries += 1
        gr, gc = cells[rng.integers(len(cells))]
        gx, gy = scene.cell_to_world(gr, gc)
        f = distance_field(scene, np.array([[gx, gy]]), cfg.agent_radius)
        d = f.distance[cells[:, 0], cells[:, 1]]
        sx, sy = scene.cell_to_world(cells[:, 0], cells[:, 1])
        eu = np.hypot(sx - gx, sy - gy)
        ok = (
            np.isfinite(d)
            & (d >= cfg.min_geodesic)
            & (d <= cfg.max_geodesic)
            & (d > cfg.min_geo_euclid_ratio * eu)
        )
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            continue
        k = int(idx[rng.integers(len(idx))])
        episodes.append(
            PointNavEpisode(
                episode_id=f"{scene.id}_pn{len(episodes):04d}",
                scene_id=scene.id,
                split=split,
                start_position=(float(sx[k]), float(sy[k])),
                start_heading=start_heading(rng, cfg.turn_angle_deg),
                goal_position=(float(gx), float(gy)),
                geodesic_distance=float(d[k]),
                euclidean_distance=float(eu[k]),
            )
        )
    if len(episodes) < count:
        raise ValueError(
            f"scene {scene.id!r}: found only {len(episodes)} of {count} PointNav episodes with geodesic distance "
            f"in [{cfg.min_geodesic}, {cfg.max_geodesic}] m and ratio > {cfg.min_geo_euclid_ratio}"
        )
    return episodes


def grid_route(scene: Scene, field: DistanceField, start: Any) -> np.ndarray:
    """The shortest route from ``start`` down ``field`` as an ``(N, 2)`` array of cell centres."""
    from lingonav.world.geodesic import descent_path

    r, c = scene.world_to_cell(*start)
    cells = descent_path(field, (int(r), int(c)))
    xs, ys = scene.cell_to_world(np.array([a for a, _ in cells]), np.array([b for _, b in cells]))
    return np.stack([xs, ys], axis=1)


#: Upper bound of the ``pointgoal`` distance observation, metres.
MAX_POINTGOAL_DISTANCE = 100.0


class PointNavBatch(GridTaskBatch):
    """PointNav episodes on GridSim: STOP within ``success_distance`` (geodesic) of the goal.

    Goal observation: ``pointgoal`` (rho, phi), see :func:`pointgoal_polar`; relative to the
    start pose with ``goal_sensor="start_only"``. Sensor and actuation noise as the config's
    :meth:`PointNavConfig.noise_settings` say, reseeded per episode on :meth:`on_load`.
    """

    task = "pointnav"
    config_type = PointNavConfig

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        b = self.num_slots
        self.start_poses = np.zeros((b, 3))  # x, y, heading of each slot's start
        settings = self.config.noise_settings()
        self.sensor_noise = SensorNoise(settings, b, self.seed) if settings.any_sensor_noise else None
        self._noisy_actuation = settings.actuation_model() is not None
        self._loads: dict[str, int] = {}  # times each episode was loaded (fresh noise on replays)

    def goal_field(self, scene: Scene, episode: Episode) -> DistanceField:
        assert isinstance(episode, PointNavEpisode)
        return goal_field(scene, episode, self.config)

    def expert_field(self, scene: Scene, episode: Episode, radius: float) -> DistanceField:
        assert isinstance(episode, PointNavEpisode)
        key = ("expert_goal", tuple(round(v, 4) for v in episode.goal_position), radius)
        cache = scene.cache.setdefault("pointnav_fields", {})
        if key not in cache:
            cache[key] = distance_field(scene, episode.goal_position, radius)
        return cache[key]

    def on_load(self, slot: int, episode: Episode) -> None:
        assert isinstance(episode, PointNavEpisode)
        self.goals[slot] = episode.goal_position
        self.start_poses[slot] = (*episode.start_position, episode.start_heading)
        if self.sensor_noise is not None or self._noisy_actuation:
            k = self._loads.get(episode.episode_id, 0)
            self._loads[episode.episode_id] = k + 1
            seed = episode_seed(episode.episode_id, k)
            if self._noisy_actuation:
                self.sim(episode.scene_id).reseed_noise(np.array([slot]), np.array([seed]))
            if self.sensor_noise is not None:
                self.sensor_noise.reseed(slot, seed)

    def goal_observation(self, pos: np.ndarray, headings: np.ndarray) -> dict[str, np.ndarray]:
        convention = self.config.pointgoal_convention  # type: ignore[union-attr]
        if self.config.goal_sensor == "start_only":  # type: ignore[union-attr]
            pos, headings = self.start_poses[:, :2], self.start_poses[:, 2]
        return {"pointgoal": pointgoal_polar(pos, headings, self.goals, convention).astype(np.float32)}

    def apply_sensor_noise(self, frames: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return frames if self.sensor_noise is None else self.sensor_noise.apply(frames)

    @classmethod
    def goal_observation_space(cls) -> dict[str, Any]:
        from gymnasium import spaces

        lo, hi = np.array([0.0, -np.pi], np.float32), np.array([MAX_POINTGOAL_DISTANCE, np.pi], np.float32)
        return {"pointgoal": spaces.Box(lo, hi, (2,), np.float32)}


POINTNAV = register_task(TaskSpec(
    name="pointnav",
    episode_type=PointNavEpisode,
    config_type=PointNavConfig,
    make_batch=lambda scenes, n, *, config=None, visual=None, seed=0: PointNavBatch(
        scenes, n, config=config, visual=visual, seed=seed),
    sample=lambda scene, count, *, seed, split, config=None: list(
        sample_pointnav_episodes(scene, count, seed=seed, split=split, config=config)),
    kind="grid",
    actions=("STOP", "FORWARD", "TURN_LEFT", "TURN_RIGHT", "LOOK_UP", "LOOK_DOWN"),
    success="STOP within 0.36 m geodesic of the goal (two agent radii, strict <, as habitat-lab)",
    sensors=("pointgoal", "rgb", "depth", "semantic"),
    env_id="lingonav/PointNav-v0",
    in_datasets=True,
    reference_route=lambda scene, ep: (
        grid_route(scene, goal_field(scene, ep, PointNavConfig()), ep.start_position), tuple(ep.goal_position)),
))  # fmt: skip
