"""RoomNav on GridSim: "go to the <room type>".

Actions: STOP, FORWARD 0.25 m, TURN_LEFT / TURN_RIGHT 10 degrees (RoomNav's House3D action
set, discretised).

Success rule: the agent calls STOP while standing inside any room of the target type. With
several rooms of that type (three bedrooms) any of them counts, and distances (geodesic
distance, SPL's shortest length) are to the nearest cell of any of them.

Episodes start in a room of another type; ``rooms_passed`` counts the rooms that the
shortest route enters between the start room and the target; ``difficulty`` is easy /
medium / hard by the terciles of geodesic distance over the episodes given to
:func:`assign_difficulty`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lingonav.evaluation.metrics import nonstop_spl
from lingonav.sim.grid_sim import GridSimConfig
from lingonav.tasks.batch import GridTaskBatch
from lingonav.tasks.episode import Episode, RoomNavEpisode
from lingonav.tasks.pointnav import grid_route, start_heading
from lingonav.tasks.registry import TaskSpec, register_task
from lingonav.tasks.rewards import RewardConfig
from lingonav.world.geodesic import DistanceField, descent_path, distance_field, traversable_mask
from lingonav.world.scene import Scene
from lingonav.world.vocab import ROOM_TYPE_INDEX, ROOM_TYPES

#: Room types that make sensible targets (transit spaces such as hallways are excluded).
DEFAULT_TARGET_TYPES: tuple[str, ...] = (
    "bathroom", "bedroom", "dining room", "family room", "garage", "gym", "kitchen", "laundry room",
    "library", "living room", "office", "tv room",
)  # fmt: skip


@dataclass
class RoomNavConfig:
    """RoomNav task parameters."""

    agent_radius: float = 0.18
    forward_step: float = 0.25
    turn_angle_deg: float = 10.0
    max_steps: int = 500
    target_types: tuple[str, ...] = DEFAULT_TARGET_TYPES
    min_geodesic: float = 1.0
    start_clearance: float = 0.1
    rewards: RewardConfig = field(default_factory=RewardConfig)

    def sim_config(self, seed: int = 0) -> GridSimConfig:
        return GridSimConfig(
            forward_step=self.forward_step,
            turn_angle_deg=self.turn_angle_deg,
            agent_radius=self.agent_radius,
            seed=seed,
        )


def room_type_field(scene: Scene, room_type: str, radius: float) -> DistanceField:
    """Geodesic distance field to every traversable cell of every room of ``room_type`` (cached)."""
    key = ("roomnav_field", room_type, round(radius, 6))
    if key not in scene.cache:
        ids = [r.id for r in scene.rooms if r.type == room_type]
        if not ids:
            raise ValueError(f"scene {scene.id!r} has no {room_type}")
        scene.cache[key] = distance_field(scene, np.isin(scene.room_ids, ids), radius)
    return scene.cache[key]


def rooms_on_route(scene: Scene, field: DistanceField, start_cell: tuple[int, int]) -> list[int]:
    """Room ids entered, in order, along the shortest route from ``start_cell`` (start room first)."""
    seq: list[int] = []
    for r, c in descent_path(field, start_cell):
        rid = int(scene.room_ids[r, c])
        if rid >= 0 and (not seq or seq[-1] != rid):
            seq.append(rid)
    return seq


def sample_roomnav_episodes(
    scene: Scene,
    count: int,
    *,
    seed: int,
    config: RoomNavConfig | None = None,
    split: str = "train",
) -> list[RoomNavEpisode]:
    """Sample ``count`` RoomNav episodes in ``scene`` (deterministic in ``seed``).

    The target type is drawn uniformly among the configured types present in the house; the
    start is a traversable cell of a room of another type, reachable, and at least
    ``min_geodesic`` metres from the nearest target room. Difficulty is left empty; see
    :func:`assign_difficulty`.
    """
    cfg = config or RoomNavConfig()
    rng = np.random.default_rng(seed)
    present = sorted({r.type for r in scene.rooms} & set(cfg.target_types))
    if not present:
        raise ValueError(f"scene {scene.id!r} has none of the target room types {cfg.target_types}")
    mask = traversable_mask(scene, cfg.agent_radius + cfg.start_clearance) & (scene.room_ids >= 0)
    episodes: list[RoomNavEpisode] = []
    tries = 0
    while len(episodes) < count and tries < 50 * max(count, 1):
        tries += 1
        target = present[int(rng.integers(len(present)))]
        f = room_type_field(scene, target, cfg.agent_radius)
        targets = sorted(r.id for r in scene.rooms if r.type == target)
        cand = mask & f.reachable & ~np.isin(scene.room_ids, targets) & (f.distance >= cfg.min_geodesic)
        cells = np.argwhere(cand)
        if len(cells) == 0:
            continue
        r, c = (int(v) for v in cells[rng.integers(len(cells))])
        route = rooms_on_route(scene, f, (r, c))
        x, y = scene.cell_to_world(r, c)
        start_room = int(scene.room_ids[r, c])
        episodes.append(
            RoomNavEpisode(
                episode_id=f"{scene.id}_rn{len(episodes):04d}",
                scene_id=scene.id,
                split=split,
                start_position=(float(x), float(y)),
                start_heading=start_heading(rng, cfg.turn_angle_deg),
                start_room=start_room,
                target_room_type=target,
                target_rooms=targets,
                geodesic_distance=float(f.distance[r, c]),
                rooms_passed=max(0, len(route) - 2),
                instruction=f"go to the {target}",
            )
        )
    if len(episodes) < count:
        raise ValueError(f"scene {scene.id!r}: found only {len(episodes)} of {count} RoomNav episodes")
    return episodes


def assign_difficulty(episodes: Sequence[RoomNavEpisode]) -> tuple[float, float]:
    """Label episodes easy / medium / hard by the terciles of their geodesic distance (in place).

    Returns the two tercile boundaries in metres.
    """
    if not episodes:
        return (0.0, 0.0)
    d = np.array([e.geodesic_distance for e in episodes])
    lo, hi = (float(v) for v in np.quantile(d, [1 / 3, 2 / 3]))
    for e in episodes:
        e.difficulty = "easy" if e.geodesic_distance <= lo else ("medium" if e.geodesic_distance <= hi else "hard")
    return lo, hi


def in_target_room(scene: Scene, episode: RoomNavEpisode, positions: np.ndarray) -> np.ndarray:
    """Whether each ``(x, y)`` in ``positions`` lies inside one of the episode's target rooms."""
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    r, c = scene.world_to_cell(p[:, 0], p[:, 1])
    inside = scene.in_bounds(r, c)
    rid = np.full(len(p), -1)
    rid[inside] = scene.room_ids[r[inside], c[inside]]
    return np.isin(rid, episode.target_rooms)


class RoomNavBatch(GridTaskBatch):
    """RoomNav episodes on GridSim: STOP inside any room of the target type.

    Goal observation: ``target_room`` (index into :data:`lingonav.world.vocab.ROOM_TYPES`).
    Extra metrics: ``non_stop_spl`` and ``non_stop_success`` (the walk entered a target room).
    """

    task = "roomnav"
    config_type = RoomNavConfig

    def goal_field(self, scene: Scene, episode: Episode) -> DistanceField:
        assert isinstance(episode, RoomNavEpisode)
        return room_type_field(scene, episode.target_room_type, self.config.agent_radius)

    def expert_field(self, scene: Scene, episode: Episode, radius: float) -> DistanceField:
        return room_type_field(scene, episode.target_room_type, radius)  # type: ignore[attr-defined]

    def on_load(self, slot: int, episode: Episode) -> None:
        self.target_types[slot] = ROOM_TYPE_INDEX[episode.target_room_type]  # type: ignore[attr-defined]

    def success_rule(self, scene: Scene, slots: np.ndarray, xy: np.ndarray, distance: np.ndarray) -> np.ndarray:
        return np.array(
            [bool(in_target_room(scene, self.episodes[b], p)[0]) for b, p in zip(slots, xy)], dtype=bool  # type: ignore[arg-type]
        )

    def goal_observation(self, pos: np.ndarray, headings: np.ndarray) -> dict[str, np.ndarray]:
        return {"target_room": self.target_types.copy()}

    @classmethod
    def goal_observation_space(cls) -> dict[str, Any]:
        from gymnasium import spaces

        return {"target_room": spaces.Discrete(len(ROOM_TYPES))}

    def extra_metrics(self, episode: Episode, poses: np.ndarray, step_lengths: np.ndarray) -> dict[str, float]:
        assert isinstance(episode, RoomNavEpisode)
        inside = in_target_room(self.scenes[episode.scene_id], episode, poses[:, :2])
        lengths = np.concatenate([[0.0], step_lengths])
        # "Inside the target room" as a 0/1 distance under a 0.5 threshold.
        nss = nonstop_spl(np.where(inside, 0.0, 1.0), lengths, float(episode.geodesic_distance), 0.5)
        return {"non_stop_spl": float(nss), "non_stop_success": float(inside.any())}


ROOMNAV = register_task(TaskSpec(
    name="roomnav",
    episode_type=RoomNavEpisode,
    config_type=RoomNavConfig,
    make_batch=lambda scenes, n, *, config=None, visual=None, seed=0: RoomNavBatch(
        scenes, n, config=config, visual=visual, seed=seed),
    sample=lambda scene, count, *, seed, split: list(sample_roomnav_episodes(scene, count, seed=seed, split=split)),
    kind="grid",
    actions=("STOP", "FORWARD", "TURN_LEFT", "TURN_RIGHT"),
    success="STOP inside any room of the target type",
    sensors=("target_room", "rgb", "depth", "semantic"),
    env_id="lingonav/RoomNav-v0",
    in_datasets=True,
    finalize=lambda eps: assign_difficulty(eps),  # type: ignore[arg-type,return-value]
    reference_route=lambda scene, ep: (
        grid_route(scene, room_type_field(scene, ep.target_room_type, RoomNavConfig().agent_radius), ep.start_position),
        None),
))  # fmt: skip
