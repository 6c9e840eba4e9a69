"""RoomNav on GridSim: "go to the <room type>".

Actions: STOP, FORWARD 0.25 m, TURN_LEFT / TURN_RIGHT 10 degrees (RoomNav's House3D action
set, discretised).

Success rule: the agent calls STOP while standing inside any room of the target type. With
several rooms of that type (three bedrooms) any of them counts, and distances (geodesic
distance, SPL's shortest length) are to the nearest cell of any of them.

Observations: ``target_room`` (the room-type index), and with ``RoomNavConfig.panorama`` set, the
agent's own camera: ``panorama_rgb`` ``(V, H, W, 3)`` uint8 (and ``panorama_depth`` ``(V, H, W, 1)``
float32 metres with ``depth=True``), the ``V`` level views around the agent at its pose --
for ``V = 3`` left, front and right at 90 degrees (:func:`lingonav.sim.render.panorama_view_angles`),
the views RoomNav's navigator reads (:class:`PanoramaSensorConfig`).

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

from lingonav.metrics.core import nonstop_spl
from lingonav.sim.grid_sim import GridSimConfig
from lingonav.sim.sensors import SensorSuite, observe
from lingonav.tasks.batch import GridTaskBatch
from lingonav.tasks.episode import Episode, RoomNavEpisode
from lingonav.tasks.pointnav import grid_route, start_heading
from lingonav.tasks.registry import TaskSpec, register_task
from lingonav.tasks.rewards import RewardConfig
from lingonav.world.geodesic import DistanceField, descent_path, distance_field, traversable_mask
from lingonav.world.scene import Scene
from lingonav.world.vocab import ROOM_TYPE_INDEX, ROOM_TYPES

#: The Matterport3D region labels that name a room with a function: all of
#: :data:`~lingonav.world.vocab.ROOM_TYPES` but ``"other room"`` (function unclear) and
#: ``"outdoor"`` (not a room) -- 27 types, the size of the source paper's target set.
MP3D_TARGET_TYPES: tuple[str, ...] = tuple(t for t in ROOM_TYPES if t not in ("other room", "outdoor"))

#: Room types that make sensible targets (transit spaces such as hallways are excluded).
DEFAULT_TARGET_TYPES: tuple[str, ...] = (
    "bathroom", "bedroom", "dining room", "family room", "garage", "gym", "kitchen", "laundry room",
    "library", "living room", "office", "tv room",
)  # fmt: skip


@dataclass(frozen=True)
class PanoramaSensorConfig:
    """The RoomNav agent's camera: ``views`` level views around it, rendered at its pose.

    Attributes:
        views: number of views (3: left, front, right at 90 degrees; other counts as
            :func:`lingonav.sim.render.panorama_view_angles`).
        width, height: pixels of each view.
        hfov_deg: horizontal field of view of each view.
        camera_height: metres above the floor.
        depth: also observe ``panorama_depth`` (z-depth, metres, clipped to ``far``).
        far: depth clip plane (metres).
    """

    views: int = 3
    width: int = 32
    height: int = 32
    hfov_deg: float = 90.0
    camera_height: float = 1.25
    depth: bool = False
    far: float = 15.0

    def suite(self) -> SensorSuite:
        """The sensors, with their shapes and bounds (``panorama_rgb`` and maybe ``panorama_depth``)."""
        return SensorSuite.panorama(self.height, self.width, self.views, depth=self.depth, far=self.far)

    def render_config(self) -> Any:
        """The renderer settings of these views."""
        from lingonav.sim.render import RenderConfig

        outputs = ("rgb", "depth") if self.depth else ("rgb",)
        return RenderConfig(width=self.width, height=self.height, hfov_deg=self.hfov_deg,
                            camera_height=self.camera_height, far=self.far, outputs=outputs)  # fmt: skip


@dataclass
class RoomNavConfig:
    """RoomNav task parameters (``panorama``: the agent's camera, see :class:`PanoramaSensorConfig`;
    ``None`` observes the target room only)."""

    agent_radius: float = 0.18
    forward_step: float = 0.25
    turn_angle_deg: float = 10.0
    max_steps: int = 500
    target_types: tuple[str, ...] = DEFAULT_TARGET_TYPES
    min_geodesic: float = 1.0
    start_clearance: float = 0.1
    rewards: RewardConfig = field(default_factory=RewardConfig)
    panorama: PanoramaSensorConfig | None = None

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

    Observations: ``target_room`` (index into :data:`lingonav.world.vocab.ROOM_TYPES`) and, with
    ``config.panorama``, the panorama sensor (``panorama_rgb``, maybe ``panorama_depth``) of every
    loaded slot, rendered at its pose (zeros for empty slots); see :meth:`panorama_observation`.
    Extra metrics: ``non_stop_spl`` and ``non_stop_success`` (the walk entered a target room).
    """

    task = "roomnav"
    config_type = RoomNavConfig

    def __init__(self, scenes: Any, num_slots: int, config: Any = None, visual: Any = None, seed: int = 0) -> None:
        super().__init__(scenes, num_slots, config=config, visual=visual, seed=seed)
        cam = self.config.panorama
        self._pano_suite = cam.suite() if cam is not None else None
        self._pano: dict[str, np.ndarray] = {
            s.name: np.zeros((self.num_slots, *s.shape), dtype=s.dtype) for s in (self._pano_suite or ())
        }
        self._pano_key = np.full((self.num_slots, 3), np.nan)  # pose of each slot's last render
        self._pano_scene: list[str | None] = [None] * self.num_slots
        self._pano_renderers: dict[str, Any] = {}
        # Per slot, which room ids are target rooms (index = room id + 1; column 0: no room).
        n_ids = 2 + max((r.id for sc in self.scenes.values() for r in sc.rooms), default=0)
        self._target_rooms = np.zeros((self.num_slots, n_ids), dtype=bool)

    def goal_field(self, scene: Scene, episode: Episode) -> DistanceField:
        assert isinstance(episode, RoomNavEpisode)
        return room_type_field(scene, episode.target_room_type, self.config.agent_radius)

    def expert_field(self, scene: Scene, episode: Episode, radius: float) -> DistanceField:
        return room_type_field(scene, episode.target_room_type, radius)  # type: ignore[attr-defined]

    def on_load(self, slot: int, episode: Episode) -> None:
        assert isinstance(episode, RoomNavEpisode)
        self.target_types[slot] = ROOM_TYPE_INDEX[episode.target_room_type]
        self._target_rooms[slot] = False
        self._target_rooms[slot, np.asarray(episode.target_rooms, dtype=np.int64) + 1] = True

    def success_rule(self, scene: Scene, slots: np.ndarray, xy: np.ndarray, distance: np.ndarray) -> np.ndarray:
        """Whether each slot stands inside one of its target rooms (:func:`in_target_room`, vectorised)."""
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        r, c = scene.world_to_cell(p[:, 0], p[:, 1])
        inside = scene.in_bounds(r, c)
        rid = np.full(len(p), -1, dtype=np.int64)
        rid[inside] = scene.room_ids[r[inside], c[inside]]
        return self._target_rooms[np.asarray(slots, dtype=np.int64), rid + 1] & (rid >= 0)

    def goal_observation(self, pos: np.ndarray, headings: np.ndarray) -> dict[str, np.ndarray]:
        obs = {"target_room": self.target_types.copy()}
        if self.config.panorama is not None:
            obs.update(self.panorama_observation(pos, headings))
        return obs

    def goal_observation_space(self) -> dict[str, Any]:  # type: ignore[override]
        """Spaces of one slot's ``target_room`` and, when configured, panorama sensor."""
        from gymnasium import spaces

        out: dict[str, Any] = {"target_room": spaces.Discrete(len(ROOM_TYPES))}
        if self.config.panorama is not None:
            out.update(self.config.panorama.suite().to_gymnasium_space().spaces)
        return out

    # --- the panorama sensor -----------------------------------------------------------
    def panorama_observation(
        self, pos: np.ndarray | None = None, headings: np.ndarray | None = None, slots: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """The panorama sensor of every slot: ``(B, V, H, W, 3)`` ``panorama_rgb`` (and ``(B, V, H, W, 1)``
        ``panorama_depth``), rendered at each slot's pose (``pos``/``headings``: the batch's poses).

        Only ``slots`` (default: every loaded slot) are rendered; the rest are zeros. A slot
        whose pose and scene are those of its last render reuses that render (the frames are a
        deterministic function of the pose, so this is exact).
        """
        cam = self.config.panorama
        if cam is None:
            raise ValueError("this RoomNav batch has no panorama sensor; set RoomNavConfig(panorama=PanoramaSensorConfig(...))")
        if pos is None or headings is None:
            pos, headings, _ = self.poses()
        want = np.zeros(self.num_slots, dtype=bool)
        if slots is None:
            want[[b for b in range(self.num_slots) if self.episodes[b] is not None]] = True
        else:
            want[np.asarray(slots, dtype=np.int64)] = True
        key = np.concatenate([np.asarray(pos, dtype=float).reshape(-1, 2), np.asarray(headings, dtype=float).reshape(-1, 1)], axis=1)
        same = np.all(key == self._pano_key, axis=1) & np.array([self._pano_scene[b] == self.scene_of[b] for b in range(self.num_slots)])
        out = {k: v.copy() for k, v in self._pano.items()}
        for sid, idx in self._groups().items():
            todo = idx[want[idx] & ~same[idx]]
            if len(todo) == 0:
                continue
            if sid not in self._pano_renderers:
                from lingonav.sim.render import Renderer

                self._pano_renderers[sid] = Renderer(self.scenes[sid], cam.render_config())
            frames = observe(self._pano_renderers[sid], key[todo, :2], key[todo, 2], None, self._pano_suite)
            for name, arr in frames.items():
                self._pano[name][todo] = arr
                out[name][todo] = arr
            self._pano_key[todo] = key[todo]
            for b in todo:
                self._pano_scene[int(b)] = sid
        for name in out:
            out[name][~want] = 0
        return out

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
    sample=lambda scene, count, *, seed, split, config=None: list(
        sample_roomnav_episodes(scene, count, seed=seed, split=split, config=config)),
    kind="grid",
    actions=("STOP", "FORWARD", "TURN_LEFT", "TURN_RIGHT"),
    success="STOP inside any room of the target type",
    sensors=("target_room", "panorama_rgb", "panorama_depth", "rgb", "depth", "semantic"),
    env_id="lingonav/RoomNav-v0",
    in_datasets=True,
    finalize=lambda eps: assign_difficulty(eps),  # type: ignore[arg-type,return-value]
    reference_route=lambda scene, ep: (
        grid_route(scene, room_type_field(scene, ep.target_room_type, RoomNavConfig().agent_radius), ep.start_position),
        None),
))  # fmt: skip
