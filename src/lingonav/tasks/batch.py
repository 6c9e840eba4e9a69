"""Running many episodes at once: a batch of episode *slots* over one or more scenes.

A ``TaskBatch`` owns the simulators (one per scene, each as wide as the batch: a slot only
acts in the simulator of its current scene), the goal distance fields, the per-slot
counters and the trajectory logs. The Gymnasium environments and the evaluation runner are
thin layers over it, so both see exactly the same task logic.

Life of a slot: :meth:`load` an episode, then :meth:`step` all slots together until
``done[slot]``, then :meth:`result` gives its trajectory and per-episode metrics, then load
the next episode.

The classes here hold the mechanics only (Minigrid-style); each task's module subclasses one
of them and overrides a few hooks (its goal, success rule, goal observation, extra metrics),
and registers the subclass in :mod:`lingonav.tasks.registry`. No task name is tested here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from lingonav.metrics import core as M
from lingonav.experts.grid_follower import GridShortestPathFollower
from lingonav.sim.graph_sim import GraphAction, GraphSim, candidate_rows_kernel
from lingonav.sim.grid_sim import GridAction, GridSim
from lingonav.tasks.episode import Episode, VLNEpisode
from lingonav.tasks.step_kernels import (
    graph_task_step_kernel,
    grid_task_record_kernel,
)
from lingonav.world.geodesic import DistanceField
from lingonav.world.scene import Scene


@dataclass
class VisualConfig:
    """Which egocentric images a grid task renders (none by default)."""

    sensors: tuple[str, ...] = ()  # any of "rgb", "depth", "semantic"
    width: int = 64
    height: int = 64
    hfov_deg: float = 90.0
    camera_height: float = 0.88


class _SlotBatch:
    """What both batch types share: episode slots, their scenes, counters and scene groups."""

    #: The task's name (``Episode.task`` of the episodes it runs); set by each task's subclass.
    task: ClassVar[str] = ""
    #: The task's config dataclass, instantiated when no config is given.
    config_type: ClassVar[type] = object

    def _init_slots(self, scenes: Mapping[str, Scene], num_slots: int) -> None:
        self.scenes = dict(scenes)
        self.num_slots = int(num_slots)
        b = self.num_slots
        self.episodes: list[Episode | None] = [None] * b
        self.scene_of: list[str | None] = [None] * b
        self.steps = np.zeros(b, dtype=np.int64)
        self.done = np.ones(b, dtype=bool)
        self.success = np.zeros(b, dtype=bool)
        self._groups_cache: dict[str, np.ndarray] | None = None

    def _assign(self, slot: int, episode: Episode) -> None:
        """Bookkeeping of :meth:`load` common to both batch types."""
        if self.scene_of[slot] != episode.scene_id:
            self._groups_cache = None
        self.episodes[slot] = episode
        self.scene_of[slot] = episode.scene_id
        self.steps[slot] = 0
        self.done[slot] = False
        self.success[slot] = False

    def _groups(self) -> dict[str, np.ndarray]:
        """Slot indices by scene (cached until a slot changes scene)."""
        if self._groups_cache is None:
            groups: dict[str, list[int]] = {}
            for b, sid in enumerate(self.scene_of):
                if sid is not None:
                    groups.setdefault(sid, []).append(b)
            self._groups_cache = {k: np.asarray(v, dtype=np.int64) for k, v in groups.items()}
        return self._groups_cache


class GridTaskBatch(_SlotBatch):
    """Episodes of a grid task on GridSim, ``num_slots`` at a time (the mechanics).

    Per-slot state lives in arrays (positions in the simulators, trajectories in
    preallocated ``(B, max_steps + 1)`` logs), so a step costs a few vectorised operations
    per scene plus one distance-field lookup per slot.

    A task subclasses it and overrides the hooks :meth:`goal_field`, :meth:`expert_field`,
    :meth:`on_load`, :meth:`success_rule`, :meth:`goal_observation` and :meth:`extra_metrics`.
    Its config needs ``agent_radius``, ``forward_step``, ``turn_angle_deg``, ``max_steps``,
    ``rewards`` and ``sim_config(seed)`` (``success_distance`` where STOP succeeds by distance).

    Args:
        scenes: every scene an episode may name, by id.
        num_slots: batch width.
        config: the task's config (default: ``config_type()``).
        visual: images to render into the observations.
        seed: seeds the simulators' actuation noise.
    """

    def __init__(
        self,
        scenes: Mapping[str, Scene],
        num_slots: int,
        config: Any = None,
        visual: VisualConfig | None = None,
        seed: int = 0,
    ) -> None:
        if not self.task:
            raise TypeError("GridTaskBatch is the shared mechanics; use a task's batch (lingonav.tasks.registry.make_batch)")
        self._init_slots(scenes, num_slots)
        self.config = config if config is not None else self.config_type()
        self.visual = visual or VisualConfig()
        self.seed = seed
        success_distance = getattr(self.config, "success_distance", 0.0)
        self.expert = GridShortestPathFollower(
            self.config.turn_angle_deg,
            forward_step=self.config.forward_step,
            agent_radius=self.config.agent_radius,
            stop_distance=0.5 * success_distance,
            success_distance=success_distance,
        )
        self._sims: dict[str, GridSim] = {}
        self._renderers: dict[str, Any] = {}
        b, t = self.num_slots, self.config.max_steps + 1
        self.fields: list[DistanceField | None] = [None] * b
        self.plan_fields: list[DistanceField | None] = [None] * b  # the expert's, with extra clearance
        self.distance = np.full(b, np.inf)
        self.collisions = np.zeros(b, dtype=np.int64)
        self.rewards = np.zeros(b)
        self.goals = np.zeros((b, 2))  # goal positions, for tasks with a goal point
        self.target_types = np.zeros(b, dtype=np.int64)  # target room-type index, for tasks with a target room
        self._traj = np.zeros((b, t, 3))  # x, y, heading after each step (index 0 = start)
        self._dist_log = np.zeros((b, t))
        self._action_log = np.zeros((b, t - 1), dtype=np.int64)

    # --- simulators ------------------------------------------------------------------
    def sim(self, scene_id: str) -> GridSim:
        if scene_id not in self._sims:
            if scene_id not in self.scenes:
                raise KeyError(f"unknown scene {scene_id!r}; loaded scenes: {sorted(self.scenes)[:5]}...")
            sim = GridSim(self.scenes[scene_id], self.num_slots, self.config.sim_config(self.seed))
            # Park every slot on a traversable cell; a slot acts here only after load().
            r, c = np.argwhere(sim.traversable)[0]
            park = np.array(self.scenes[scene_id].cell_to_world(r, c), dtype=float)
            sim.reset(np.tile(park, (self.num_slots, 1)), np.zeros(self.num_slots))
            self._sims[scene_id] = sim
        return self._sims[scene_id]

    def pose(self, slot: int) -> tuple[np.ndarray, float, float]:
        s = self._sims[self.scene_of[slot]]  # type: ignore[index]
        return s.positions[slot].copy(), float(s.headings[slot]), float(s.pitches[slot])

    def poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(B, 2)`` positions, ``(B,)`` headings and pitches of every slot (zeros where empty)."""
        pos = np.zeros((self.num_slots, 2))
        hd = np.zeros(self.num_slots)
        pt = np.zeros(self.num_slots)
        for sid, idx in self._groups().items():
            s = self._sims[sid]
            pos[idx], hd[idx], pt[idx] = s.positions[idx], s.headings[idx], s.pitches[idx]
        return pos, hd, pt

    def _field_values(self, scene: Scene, slots: np.ndarray, xy: np.ndarray) -> np.ndarray:
        r, c = scene.world_to_cell(xy[:, 0], xy[:, 1])
        return np.array([self.fields[b].distance[i, j] for b, i, j in zip(slots, r, c)], dtype=float)  # type: ignore[union-attr]

    # --- episode control -------------------------------------------------------------
    def load(self, slot: int, episode: Episode) -> None:
        """Start ``episode`` in ``slot``."""
        if episode.task != self.task:
            raise ValueError(f"episode {episode.episode_id!r} is a {episode.task} episode, not {self.task}")
        scene = self.scenes.get(episode.scene_id)
        if scene is None:
            raise KeyError(f"episode {episode.episode_id!r} names unknown scene {episode.scene_id!r}")
        sim = self.sim(episode.scene_id)
        sim.reset(
            np.asarray([episode.start_position], dtype=float),  # type: ignore[attr-defined]
            np.asarray([episode.start_heading]),  # type: ignore[attr-defined]
            np.zeros(1),
            agents=np.array([slot]),
        )
        self.fields[slot] = self.goal_field(scene, episode)
        self.on_load(slot, episode)
        self.plan_fields[slot] = None  # computed on first use by expert_actions
        self._assign(slot, episode)
        self.collisions[slot] = 0
        self.rewards[slot] = 0.0
        xy = sim.positions[slot]
        self.distance[slot] = self._field_values(scene, np.array([slot]), xy[None])[0]
        self._traj[slot, 0] = (xy[0], xy[1], sim.headings[slot])
        self._dist_log[slot, 0] = self.distance[slot]

    def step(self, actions: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply one action per slot (ignored for done or empty slots, and where ``mask`` is False).

        Returns ``(rewards, done, success)`` arrays for this step; ``done`` is True on the step
        an episode ends (STOP or the step limit).
        """
        a = np.asarray(actions, dtype=np.int64).reshape(self.num_slots)
        rewards = np.zeros(self.num_slots)
        ended = np.zeros(self.num_slots, dtype=bool)
        success = np.zeros(self.num_slots, dtype=bool)
        active = ~self.done if mask is None else ~self.done & np.asarray(mask, dtype=bool)
        stop = int(GridAction.STOP)
        rc = self.config.rewards
        for sid, idx in self._groups().items():
            live = idx[active[idx]]
            if len(live) == 0:
                continue
            sim = self._sims[sid]
            if len(live) == self.num_slots:  # every slot acts in this scene: no placeholders
                res = sim.step(a)
                xy, heading, collided = sim.positions, sim.headings, res.collided
            else:
                act = np.full(self.num_slots, stop, dtype=np.int64)
                act[live] = a[live]
                # Every other slot gets STOP here (a no-op move); their stopped flags are restored
                # so that a masked slot of this scene is not stopped by it.
                saved = sim.stopped.copy()
                res = sim.step(act)
                keep = np.ones(self.num_slots, dtype=bool)
                keep[live] = False
                sim.stopped[keep] = saved[keep]
                xy, heading, collided = sim.positions[live], sim.headings[live], res.collided[live]
            scene = self.scenes[sid]
            d_new = self._field_values(scene, live, xy)
            ok = self.success_rule(scene, live, xy, d_new)
            grid_task_record_kernel(
                live, a, stop, xy, heading, d_new, collided, ok, self.config.max_steps,
                rc.progress_scale, rc.slack, rc.collision, rc.success_bonus,
                self.steps, self._traj, self._dist_log, self._action_log, self.collisions, self.distance,
                self.rewards, self.done, self.success, rewards, ended, success,
            )  # fmt: skip
        return rewards, ended, success

    # --- the task's hooks -----------------------------------------------------------
    def goal_field(self, scene: Scene, episode: Episode) -> DistanceField:
        """Geodesic distance field to the episode's goal (rewards, success, metrics)."""
        raise NotImplementedError

    def expert_field(self, scene: Scene, episode: Episode, radius: float) -> DistanceField:
        """The expert's steering field to the goal for an agent of ``radius`` (extra clearance)."""
        raise NotImplementedError

    def on_load(self, slot: int, episode: Episode) -> None:
        """Per-slot goal state of a freshly loaded episode (e.g. ``self.goals[slot]``)."""

    def success_rule(self, scene: Scene, slots: np.ndarray, xy: np.ndarray, distance: np.ndarray) -> np.ndarray:
        """Whether STOP at ``xy`` succeeds, per slot of ``slots`` (``distance``: to the goal)."""
        return distance < self.config.success_distance

    def goal_observation(self, pos: np.ndarray, headings: np.ndarray) -> dict[str, np.ndarray]:
        """The goal part of the observations of every slot."""
        return {}

    @classmethod
    def goal_observation_space(cls) -> dict[str, Any]:
        """Gymnasium spaces of :meth:`goal_observation`'s keys (one slot)."""
        return {}

    def extra_metrics(self, episode: Episode, poses: np.ndarray, step_lengths: np.ndarray) -> dict[str, float]:
        """Task-specific per-episode metrics beyond success, SPL, distance and steps."""
        return {}

    # --- observations ----------------------------------------------------------------
    def observe(self) -> dict[str, np.ndarray]:
        """Observations of every slot (zeros for empty slots)."""
        pos, hd, pt = self.poses()
        obs = self.goal_observation(pos, hd)
        if self.visual.sensors:
            obs.update(self.apply_sensor_noise(self._render(pos, hd, pt)))
        return obs

    def apply_sensor_noise(self, frames: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Hook: the rendered images as the agent's sensors read them (e.g. :mod:`lingonav.tasks.noise`).

        ``frames`` may be the renderer's own buffers: return new arrays, never write into them.
        Default: unchanged (perfect sensors).
        """
        return frames

    def _renderer(self, scene_id: str) -> Any:
        if scene_id not in self._renderers:
            from lingonav.sim.render import RenderConfig, Renderer

            v = self.visual
            wanted = {"rgb": ("rgb",), "depth": ("depth",), "semantic": ("semantic_room",)}
            outputs = tuple(o for s in v.sensors for o in wanted[s])
            cfg = RenderConfig(
                width=v.width, height=v.height, hfov_deg=v.hfov_deg, camera_height=v.camera_height, outputs=outputs
            )
            self._renderers[scene_id] = Renderer(self.scenes[scene_id], cfg)
        return self._renderers[scene_id]

    def _render(self, pos: np.ndarray, hd: np.ndarray, pt: np.ndarray) -> dict[str, np.ndarray]:
        v = self.visual
        b, h, w = self.num_slots, v.height, v.width
        out: dict[str, np.ndarray] = {}
        if "rgb" in v.sensors:
            out["rgb"] = np.zeros((b, h, w, 3), dtype=np.uint8)
        if "depth" in v.sensors:
            out["depth"] = np.zeros((b, h, w, 1), dtype=np.float32)
        if "semantic" in v.sensors:
            out["semantic"] = np.zeros((b, h, w), dtype=np.int16)
        groups = self._groups()
        for sid, idx in groups.items():
            frames = self._renderer(sid).render(pos[idx], hd[idx], pt[idx])
            whole = len(groups) == 1 and len(idx) == b
            for key, src in (("rgb", "rgb"), ("depth", "depth"), ("semantic", "semantic_room")):
                if key not in out:
                    continue
                f = frames[src] if key != "depth" else frames[src][..., None]
                if whole:
                    out[key] = f  # one scene holds every slot: no copy needed
                else:
                    out[key][idx] = f
        return out

    # --- experts and results ---------------------------------------------------------
    #: Extra clearance (metres) of the expert's steering field beyond the agent radius.
    EXPERT_CLEARANCE = 0.05

    def _plan_field(self, slot: int) -> DistanceField:
        if self.plan_fields[slot] is None:
            ep = self.episodes[slot]
            scene = self.scenes[ep.scene_id]  # type: ignore[union-attr]
            radius = self.config.agent_radius + self.EXPERT_CLEARANCE
            self.plan_fields[slot] = self.expert_field(scene, ep, radius)  # type: ignore[arg-type]
        return self.plan_fields[slot]  # type: ignore[return-value]

    def expert_actions(self) -> np.ndarray:
        """The shortest-path follower's action for every slot (STOP for done or empty slots)."""
        out = np.zeros(self.num_slots, dtype=np.int64)
        for b in range(self.num_slots):
            if self.done[b] or self.episodes[b] is None:
                continue
            xy, h, _ = self.pose(b)
            out[b] = self.expert.act_one(
                self.scenes[self.scene_of[b]], self.fields[b], xy, h, plan_field=self._plan_field(b)  # type: ignore[index,arg-type]
            )
        return out

    def result(self, slot: int) -> dict[str, Any]:
        """The finished episode in ``slot``: trajectory and per-episode metrics (JSON-ready)."""
        ep = self.episodes[slot]
        assert ep is not None
        n = int(self.steps[slot])
        poses = self._traj[slot, : n + 1]
        dists = self._dist_log[slot, : n + 1]
        seg = np.hypot(*np.diff(poses[:, :2], axis=0).T) if n else np.zeros(0)
        path_length = float(seg.sum())
        shortest = float(ep.geodesic_distance)  # type: ignore[attr-defined]
        success = bool(self.success[slot])
        metrics: dict[str, Any] = {
            "success": float(success),
            "spl": float(M.spl(success, shortest, path_length)),
            "soft_spl": float(M.soft_spl(dists[-1], dists[0], path_length, shortest)),
            "distance_to_goal": float(dists[-1]),
            "path_length": path_length,
            "steps": n,
            "collisions": int(self.collisions[slot]),
            "return": float(self.rewards[slot]),
        }
        metrics.update(self.extra_metrics(ep, poses, seg))
        return {
            "episode_id": ep.episode_id,
            "scene_id": ep.scene_id,
            "task": ep.task,
            "difficulty": getattr(ep, "difficulty", ""),
            "metrics": metrics,
            "trajectory": [[round(float(x), 4), round(float(y), 4), round(float(h), 4)] for x, y, h in poses],
            "actions": self._action_log[slot, :n].tolist(),
        }


class GraphTaskBatch(_SlotBatch):
    """Episodes of a graph task on GraphSim, ``num_slots`` at a time (the mechanics).

    A task subclasses it and overrides :meth:`goal_targets`, :meth:`extra_metrics` and, for
    answers other than STOP, :meth:`score_endings`; ``allow_not_found`` turns on GraphSim's
    NOT_FOUND action. The config needs ``success_distance``, ``max_steps`` and ``success_bonus``.

    Actions follow GraphSim's candidate mode: ``k >= 0`` moves to candidate ``k``,
    ``GraphSim.STOP`` (-1) stops, and :attr:`NOOP` stays put for a step (what the Gymnasium
    env sends for a candidate index beyond the current viewpoint's candidates).

    Each slot keeps its goal distance over every node of its scene in a padded ``(B, N)``
    array, so rewards and success are vectorised gathers.
    """

    NOOP = int(GraphAction.NOOP)
    #: Whether the task has GraphSim's NOT_FOUND answer.
    allow_not_found: ClassVar[bool] = False

    def __init__(
        self,
        scenes: Mapping[str, Scene],
        num_slots: int,
        config: Any = None,
        visual: VisualConfig | None = None,
        seed: int = 0,
    ) -> None:
        if not self.task:
            raise TypeError("GraphTaskBatch is the shared mechanics; use a task's batch (lingonav.tasks.registry.make_batch)")
        self._init_slots(scenes, num_slots)
        self.config = config if config is not None else self.config_type()
        self.visual = visual or VisualConfig()
        self.seed = seed
        self._sims: dict[str, GraphSim] = {}
        b, t = self.num_slots, self.config.max_steps + 1
        n_max = max((len(s.navgraph) for s in self.scenes.values() if s.navgraph is not None), default=1)
        self._goal_dist = np.full((b, n_max), np.inf)  # graph distance from each node to the goal
        self._is_goal = np.zeros((b, n_max), dtype=bool)  # nodes where STOP succeeds
        self._path = np.zeros((b, t), dtype=np.int64)  # node indices visited (moves only)
        self._path_len = np.zeros(b, dtype=np.int64)
        self._action_log = np.zeros((b, t - 1), dtype=np.int64)
        self._rows_cache: dict[tuple[str, str], tuple[int, np.ndarray, np.ndarray]] = {}
        self._all_slots = np.ones(b, dtype=bool)

    def sim(self, scene_id: str) -> GraphSim:
        if scene_id not in self._sims:
            if scene_id not in self.scenes:
                raise KeyError(f"unknown scene {scene_id!r}")
            g = self.scenes[scene_id].navgraph
            if g is None:
                raise ValueError(f"scene {scene_id!r} has no navigation graph")
            sim = GraphSim(g, self.num_slots, allow_not_found=self.allow_not_found)
            # Park every slot on node 0, finished; a slot acts here only after load().
            sim.reset(np.zeros(self.num_slots, dtype=np.int64), np.zeros(self.num_slots))
            sim.done[:] = True
            self._sims[scene_id] = sim
        return self._sims[scene_id]

    @property
    def max_candidates(self) -> int:
        return max((s.max_candidates for s in self._sims.values()), default=0)

    def _goal_rows(self, episode: VLNEpisode, g: Any) -> tuple[int, np.ndarray, np.ndarray]:
        """Start node index, goal distance per node and STOP-succeeds flag per node of
        ``episode``, computed once per episode (autoresets load the same episodes again)."""
        key = (episode.scene_id, episode.episode_id)
        rows = self._rows_cache.get(key)
        if rows is None:
            goals, stop_nodes = self.goal_targets(episode)
            d = g.distances[:, [g.index(n) for n in goals]].min(axis=1)
            if stop_nodes is None:
                is_goal = d < self.config.success_distance
            else:
                is_goal = np.zeros(len(g), dtype=bool)
                is_goal[[g.index(n) for n in stop_nodes]] = True
            rows = (g.index(episode.start_node), d, is_goal)
            self._rows_cache[key] = rows
        return rows

    # --- the task's hooks -----------------------------------------------------------
    def goal_targets(self, episode: VLNEpisode) -> tuple[list[str], list[str] | None]:
        """The viewpoints the reward measures progress to, and those where STOP succeeds
        (``None``: within ``success_distance`` of the first, as VLN scores it)."""
        return [episode.goal_node], None

    def success_bonus(self) -> float:
        """Reward added on the step that STOPs at a goal (``config.success_bonus``); a task that
        scores its answers itself in :meth:`score_endings` returns 0 here."""
        return float(self.config.success_bonus)

    def score_endings(self, ended: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> None:
        """Adjust ``self.success`` and ``rewards`` of the slots that ended this step (in place)."""

    def extra_metrics(self, episode: VLNEpisode, path: np.ndarray) -> dict[str, float]:
        """Task-specific per-episode metrics of a finished walk (node indices ``path``)."""
        return {}

    def load(self, slot: int, episode: Episode) -> None:
        """Start ``episode`` in ``slot``."""
        if episode.task != self.task:
            raise ValueError(f"episode {episode.episode_id!r} is a {episode.task} episode, not {self.task}")
        assert isinstance(episode, VLNEpisode)
        if not 0 <= slot < self.num_slots:
            raise ValueError(f"slot {slot} out of range 0..{self.num_slots - 1}")
        sim = self.sim(episode.scene_id)
        g = sim.graph
        start, d, is_goal = self._goal_rows(episode, g)
        if not math.isfinite(episode.start_heading):
            raise ValueError(f"episode {episode.episode_id!r}: start heading {episode.start_heading} is not finite")
        sim.place(slot, start, float(episode.start_heading))
        n = len(g)
        self._goal_dist[slot, :n] = d
        self._is_goal[slot, :n] = is_goal
        if n < self._goal_dist.shape[1]:
            self._goal_dist[slot, n:] = np.inf
            self._is_goal[slot, n:] = False
        self._assign(slot, episode)
        self._path[slot, 0] = start
        self._path_len[slot] = 1

    def num_candidates(self) -> np.ndarray:
        """``(B,)`` number of candidates at each slot's viewpoint (0 for empty slots)."""
        out = np.zeros(self.num_slots, dtype=np.int64)
        for sid, idx in self._groups().items():
            out[idx] = self._sims[sid].num_candidates[idx]
        return out

    def candidate_arrays(self, k: int | None = None, out: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Padded candidate tables for all slots: ``node`` (-1 pad), ``heading``, ``distance``, ``mask``.

        Args:
            k: width (default: the widest graph's maximum degree).
            out: arrays to fill instead of new ones (same keys, ``(B, k)``; any numeric
                dtypes, e.g. an ``int8`` mask for a Gymnasium observation). Rows of empty
                slots are left as they are.
        """
        k = k or max(1, self.max_candidates)
        if out is None:
            out = {
                "node": np.full((self.num_slots, k), -1, dtype=np.int64),
                "heading": np.zeros((self.num_slots, k), dtype=np.float32),
                "distance": np.zeros((self.num_slots, k), dtype=np.float32),
                "mask": np.zeros((self.num_slots, k), dtype=bool),
            }
        for sid, idx in self._groups().items():
            sim = self._sims[sid]
            t = sim.tables
            candidate_rows_kernel(
                t.neighbors, t.headings, t.distances, t.degree, t.neighbor_ranks, idx, sim.nodes, sim.headings,
                out["node"], out["heading"], out["distance"], out["mask"],
            )  # fmt: skip
        return out

    def observe(self) -> dict[str, np.ndarray]:
        """Candidate tables of every slot (``candidate_node``, ``_heading``, ``_distance``, ``_mask``)."""
        return {f"candidate_{k}": v for k, v in self.candidate_arrays().items()}

    def step(
        self, actions: np.ndarray, mask: np.ndarray | None = None, *, gym_actions: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply one action per slot (not where ``mask`` is False); returns ``(rewards, done, success)``.

        Reward: progress in graph distance to the goal, plus 2.5 for a successful STOP.
        With ``gym_actions`` the actions are in the Gymnasium env's convention (0 = STOP,
        ``k + 1`` = candidate ``k``, beyond the viewpoint's candidates = NOOP).

        Raises:
            ValueError: naming the slot, for an action its viewpoint does not offer (no slot
                of that scene has moved then).
        """
        a = actions
        if not (isinstance(a, np.ndarray) and a.dtype == np.int64 and a.shape == (self.num_slots,)):
            a = np.asarray(actions, dtype=np.int64).reshape(self.num_slots)
        rewards = np.zeros(self.num_slots)
        ended = np.zeros(self.num_slots, dtype=bool)
        success = np.zeros(self.num_slots, dtype=bool)
        if mask is None:
            m = self._all_slots
        elif isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_slots,):
            m = mask
        else:
            m = np.asarray(mask, dtype=bool).reshape(self.num_slots)
        for sid, idx in self._groups().items():
            sim = self._sims[sid]
            t = sim.tables
            bad = graph_task_step_kernel(
                t.neighbors, t.headings, t.distances, t.degree, t.neighbor_ranks, sim.allow_not_found,
                idx, m, a, gym_actions, sim.nodes, sim.headings, sim.path_length, sim.steps, sim.done, sim.outcome,
                self.steps, self.done, self.success, self._goal_dist, self._is_goal, self._path, self._path_len,
                self._action_log, self.config.max_steps, self.success_bonus(), rewards, ended, success,
            )  # fmt: skip
            if bad >= 0:
                self._raise_bad_action(sim, bad, int(a[bad]), gym_actions)
        if ended.any():
            self.score_endings(ended, a, rewards)
            success = self.success & ended
        return rewards, ended, success

    def _raise_bad_action(self, sim: GraphSim, slot: int, action: int, gym_actions: bool) -> None:
        if gym_actions:
            raise ValueError(f"slot {slot}: action {action} is negative; 0 = STOP, k + 1 = candidate k")
        node = sim.graph.node_ids[int(sim.nodes[slot])]
        deg = int(sim.tables.degree[sim.nodes[slot]])
        if action == GraphSim.NOT_FOUND:
            raise ValueError(f"slot {slot}: NOT_FOUND ({GraphSim.NOT_FOUND}) is not an action of the {self.task} task")
        raise ValueError(
            f"slot {slot}: candidate k={action} out of range; viewpoint {node!r} has {deg} candidates "
            f"(0..{deg - 1}), STOP={GraphSim.STOP}, NOOP={self.NOOP}"
        )

    def expert_actions(self) -> np.ndarray:
        """Candidate index of the next node on the shortest path to the goal; STOP at the goal."""
        out = np.full(self.num_slots, GraphSim.STOP, dtype=np.int64)
        for b in range(self.num_slots):
            ep = self.episodes[b]
            if self.done[b] or ep is None:
                continue
            sim = self._sims[ep.scene_id]
            g = sim.graph
            here = int(sim.nodes[b])
            if self._is_goal[b, here] and self._goal_dist[b, here] == self._goal_dist[b, : len(g)].min():
                continue
            goals = np.flatnonzero(self._goal_dist[b, : len(g)] == 0.0)
            target = int(goals[np.argmin(g.distances[here, goals])])
            nxt = g.shortest_path_indices(here, target)[1]
            cands = [c.index for c in sim.candidates(b)]
            out[b] = cands.index(nxt)
        return out

    def path(self, slot: int) -> list[str]:
        """Viewpoint ids visited by ``slot`` so far (start included)."""
        g = self._sims[self.scene_of[slot]].graph  # type: ignore[index]
        return [g.node_ids[i] for i in self._path[slot, : self._path_len[slot]]]

    def result(self, slot: int) -> dict[str, Any]:
        ep = self.episodes[slot]
        assert isinstance(ep, VLNEpisode)
        g = self.scenes[ep.scene_id].navgraph
        assert g is not None
        idx = self._path[slot, : self._path_len[slot]]
        path = [g.node_ids[i] for i in idx]
        length = float(sum(g.distances[i, j] for i, j in zip(idx[:-1], idx[1:])))
        success = bool(self.success[slot])
        d = self._goal_dist[slot, idx]
        metrics: dict[str, Any] = {
            "success": float(success),
            "spl": float(M.spl(success, ep.distance, length)),
            "distance_to_goal": float(d[-1]),
            "path_length": length,
            "steps": int(self.steps[slot]),
            "oracle_success": float(self._is_goal[slot, idx].any()),
        }
        metrics.update(self.extra_metrics(ep, idx))
        return {
            "episode_id": ep.episode_id,
            "scene_id": ep.scene_id,
            "task": ep.task,
            "difficulty": getattr(ep, "difficulty", ""),
            "metrics": metrics,
            "trajectory": path,
            "actions": self._action_log[slot, : self.steps[slot]].tolist(),
        }


TaskBatchLike = GridTaskBatch | GraphTaskBatch


def make_batch(
    task: str, scenes: Mapping[str, Scene], num_slots: int, *, visual: VisualConfig | None = None, seed: int = 0,
    config: Any = None,
) -> GridTaskBatch | GraphTaskBatch:
    """The batch of ``task`` (its registered subclass; see :mod:`lingonav.tasks.registry`)."""
    from lingonav.tasks.registry import make_batch as _make

    return _make(task, scenes, num_slots, config=config, visual=visual, seed=seed)
