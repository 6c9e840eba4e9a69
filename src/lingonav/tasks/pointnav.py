"""PointNav on GridSim: reach a point given as GPS+compass.

Observation of the goal: ``pointgoal`` = (rho, phi), the distance in metres and the angle in
radians of the goal relative to the agent's current pose (Habitat's
``PointGoalWithGPSCompassSensor`` in polar form; phi > 0 means the goal is to the right,
following lingonav's clockwise heading convention).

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

import numpy as np

from lingonav.sim.grid_sim import GridSimConfig
from lingonav.tasks.episode import PointNavEpisode
from lingonav.tasks.rewards import RewardConfig
from lingonav.world.geodesic import DistanceField, distance_field, traversable_mask
from lingonav.world.scene import Scene


@dataclass
class PointNavConfig:
    """PointNav task parameters (Habitat PointNav defaults where they exist)."""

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

    def sim_config(self, seed: int = 0) -> GridSimConfig:
        return GridSimConfig(
            forward_step=self.forward_step,
            turn_angle_deg=self.turn_angle_deg,
            pitch_step_deg=self.pitch_step_deg,
            agent_radius=self.agent_radius,
            seed=seed,
        )


def pointgoal_polar(positions: np.ndarray, headings: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """``(B, 2)`` array of (rho, phi): goal distance and bearing relative to each agent.

    phi = wrap(atan2(dx, dy) - heading) in (-pi, pi]; positive = goal to the right.
    """
    d = np.asarray(goals, dtype=float).reshape(-1, 2) - np.asarray(positions, dtype=float).reshape(-1, 2)
    rho = np.hypot(d[:, 0], d[:, 1])
    phi = np.arctan2(d[:, 0], d[:, 1]) - np.asarray(headings, dtype=float)
    phi = (phi + np.pi) % (2 * np.pi) - np.pi
    phi = np.where(rho > 0, phi, 0.0)
    return np.stack([rho, phi], axis=1)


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
