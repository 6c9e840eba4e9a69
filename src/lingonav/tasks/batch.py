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

Batched paths for the vector envs' autoreset and info (same results as the per-slot ones,
which tests check): :meth:`~GraphTaskBatch.load_many` starts many episodes in one compiled
call, :meth:`~GraphTaskBatch.metrics_table` computes the metrics of every episode that ended
in one compiled call, and :meth:`GraphTaskBatch.step` can write the candidate observation in
the same compiled call as the step (``candidates_out``). A task that overrides ``load`` or
``result`` gets the per-slot path.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from lingonav.errors import OptionError
from lingonav.jit import kernel
from lingonav.metrics import core as M
from lingonav.experts.grid_follower import GridShortestPathFollower
from lingonav.sim.graph_sim import TWO_PI, GraphAction, GraphSim, candidate_rows_kernel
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
    tilt: Literal["columns", "exact"] = "columns"  # how LOOK_UP / LOOK_DOWN views are drawn: RenderConfig.tilt

    def __post_init__(self) -> None:
        if self.tilt not in ("columns", "exact"):
            raise OptionError("tilt", f"must be 'columns' or 'exact', got {self.tilt!r}")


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

    def load_many(self, slots: np.ndarray | list[int], episodes: list[Episode]) -> None:
        """:meth:`load` of ``episodes[j]`` into ``slots[j]`` for every ``j`` (distinct slots).

        The same state as loading them one by one; the graph batch does it in one compiled
        call (the vector envs' autoreset). Here: one :meth:`load` per slot.
        """
        for slot, episode in zip(np.asarray(slots).tolist(), episodes):
            self.load(int(slot), episode)  # type: ignore[attr-defined]

    def metrics_table(self, slots: np.ndarray, *, by_slot: bool = False) -> dict[str, np.ndarray] | None:
        """The per-episode metrics of the finished episodes in ``slots``, column by column:
        ``table[name][j] == result(slots[j])["metrics"][name]`` (``by_slot``: at index
        ``slots[j]`` of ``num_slots``-long columns, zeros elsewhere), each column with the dtype a
        Gymnasium vector env's info gives that value (``float64``, ``int64`` for counts). Every
        episode has the same metric names (a task's :meth:`extra_metrics` returns the same keys).

        ``None`` where the task builds its metrics in its own :meth:`result` (then ask
        ``result`` per slot); the graph batch computes its table in one compiled call.
        """
        return None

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
                width=v.width, height=v.height, hfov_deg=v.hfov_deg, camera_height=v.camera_height, outputs=outputs,
                tilt=v.tilt,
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

    def _episode_metrics(self, slot: int) -> dict[str, Any]:
        """The per-episode metrics of :meth:`result` (without building the trajectory record)."""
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
        return metrics

    def metrics_table(self, slots: np.ndarray, *, by_slot: bool = False) -> dict[str, np.ndarray] | None:
        """:meth:`result`'s metrics of the finished episodes in ``slots``, column by column
        (see :meth:`_SlotBatch.metrics_table`; one metrics dict per slot, no trajectory
        records). ``None`` when the task overrides :meth:`result`."""
        if type(self).result is not GridTaskBatch.result:
            return None
        sl = np.asarray(slots, dtype=np.int64).reshape(-1).tolist()
        width = self.num_slots if by_slot else len(sl)
        out: dict[str, np.ndarray] = {}
        for j, b in enumerate(sl):
            for key, value in self._episode_metrics(b).items():
                if key not in out:
                    dtype = _info_dtype(value)
                    out[key] = np.zeros(width, dtype=dtype) if dtype is not object else np.full(width, None, object)
                out[key][b if by_slot else j] = value
        return out

    def result(self, slot: int) -> dict[str, Any]:
        """The finished episode in ``slot``: trajectory and per-episode metrics (JSON-ready)."""
        ep = self.episodes[slot]
        assert ep is not None
        n = int(self.steps[slot])
        poses = self._traj[slot, : n + 1]
        metrics = self._episode_metrics(slot)
        return {
            "episode_id": ep.episode_id,
            "scene_id": ep.scene_id,
            "task": ep.task,
            "difficulty": getattr(ep, "difficulty", ""),
            "metrics": metrics,
            "trajectory": [[round(float(x), 4), round(float(y), 4), round(float(h), 4)] for x, y, h in poses],
            "actions": self._action_log[slot, :n].tolist(),
        }


class _GoalRows:
    """The goal rows of every episode loaded in one scene, for the compiled batched load:
    start node, graph distance to the goal per node and STOP-succeeds flag per node (rows
    grown by doubling; ``index`` maps episode ids to rows)."""

    def __init__(self, n: int) -> None:
        self.index: dict[str, int] = {}
        self.start = np.zeros(8, dtype=np.int64)
        self.dist = np.zeros((8, n))
        self.goal = np.zeros((8, n), dtype=bool)

    def add(self, episode_id: str, start: int, dist: np.ndarray, goal: np.ndarray) -> int:
        r = len(self.index)
        if r == len(self.start):
            cap = 2 * r
            self.start = np.resize(self.start, cap)
            self.dist = np.concatenate([self.dist, np.zeros_like(self.dist)])
            self.goal = np.concatenate([self.goal, np.zeros_like(self.goal)])
        self.start[r], self.dist[r], self.goal[r] = start, dist, goal
        self.index[episode_id] = r
        return r


@kernel
def _graph_load_kernel(
    slots: np.ndarray,
    rows: np.ndarray,
    start_headings: np.ndarray,
    row_start: np.ndarray,
    row_dist: np.ndarray,
    row_goal: np.ndarray,
    sim_ints: np.ndarray,
    sim_floats: np.ndarray,
    sim_flags: np.ndarray,
    counts: np.ndarray,
    flags: np.ndarray,
    goal_dist: np.ndarray,
    is_goal: np.ndarray,
    path: np.ndarray,
) -> None:
    """:meth:`GraphTaskBatch.load`'s state changes for slot ``slots[m]`` starting the episode
    of goal row ``rows[m]`` facing ``start_headings[m]`` (in order, as repeated loads). The
    simulator's and the batch's state come packed: ``sim_ints`` = (nodes, steps, outcome),
    ``sim_floats`` = (headings, path_length), ``sim_flags`` = (done, forward_blocked,
    initialised), ``counts`` = (steps, path_len), ``flags`` = (done, success)."""
    n = row_dist.shape[1]
    width = goal_dist.shape[1]
    for m in range(slots.shape[0]):
        i = slots[m]
        r = rows[m]
        node = row_start[r]
        h = start_headings[m] % TWO_PI  # as GraphSim.place
        sim_ints[0, i] = node
        sim_ints[1, i] = 0
        sim_ints[2, i] = 0  # GraphSim.RUNNING
        sim_floats[0, i] = 0.0 if h >= TWO_PI else h
        sim_floats[1, i] = 0.0
        sim_flags[0, i] = False
        sim_flags[1, i] = False
        sim_flags[2, i] = True
        for j in range(n):
            goal_dist[i, j] = row_dist[r, j]
            is_goal[i, j] = row_goal[r, j]
        for j in range(n, width):
            goal_dist[i, j] = np.inf
            is_goal[i, j] = False
        counts[0, i] = 0
        counts[1, i] = 1
        flags[0, i] = False
        flags[1, i] = False
        path[i, 0] = node


@kernel
def _graph_metrics_kernel(
    slots: np.ndarray,
    out_rows: np.ndarray,
    success: np.ndarray,
    goal_dist: np.ndarray,
    is_goal: np.ndarray,
    path: np.ndarray,
    path_len: np.ndarray,
    steps: np.ndarray,
    distances: np.ndarray,
    shortest: np.ndarray,
    out: np.ndarray,
    out_steps: np.ndarray,
) -> None:
    """:meth:`GraphTaskBatch.result`'s metrics of slot ``slots[m]`` into column ``out_rows[m]``
    of ``out`` (rows: success, SPL, distance to goal, path length, oracle success) and of
    ``out_steps``, computed as ``result`` does: the path length summed edge by edge in walk
    order, SPL ``S * l / max(p, l)`` with the degenerate cases of
    :func:`lingonav.metrics.core.spl` (``l = p = 0``: ``S``; unreachable goal: 0)."""
    for m in range(slots.shape[0]):
        i = slots[m]
        c = out_rows[m]
        n = path_len[i]
        length = 0.0
        oracle = is_goal[i, path[i, 0]]
        for j in range(n - 1):
            length += distances[path[i, j], path[i, j + 1]]
            oracle = oracle or is_goal[i, path[i, j + 1]]
        s = 1.0 if success[i] else 0.0
        lm = shortest[m]
        if not np.isfinite(lm):
            eff = 0.0
        else:
            denom = max(length, lm)
            eff = lm / denom if denom > 0 else 1.0
        out[0, c] = s
        out[1, c] = s * eff
        out[2, c] = goal_dist[i, path[i, n - 1]]
        out[3, c] = length
        out[4, c] = 1.0 if oracle else 0.0
        out_steps[c] = steps[i]


@kernel
def _graph_step_candidates_kernel(
    table_ints: np.ndarray,
    table_floats: np.ndarray,
    degree: np.ndarray,
    allow_not_found: bool,
    slots: np.ndarray,
    sim_ints: np.ndarray,
    sim_floats: np.ndarray,
    sim_flags: np.ndarray,
    counts: np.ndarray,
    flags: np.ndarray,
    goal_dist: np.ndarray,
    is_goal: np.ndarray,
    path: np.ndarray,
    action_log: np.ndarray,
    max_steps: int,
    mask: np.ndarray,
    actions: np.ndarray,
    gym_actions: bool,
    success_bonus: float,
    rewards: np.ndarray,
    step_flags: np.ndarray,
    out_index: np.ndarray,
    out_floats: np.ndarray,
    out_mask: np.ndarray,
) -> int:
    """``graph_task_step_kernel`` then, when no action was invalid, ``candidate_rows_kernel``
    of the same slots: a graph env step and its candidate observation in one compiled call.

    The arrays come packed (a numba call costs per argument): ``table_ints`` = (neighbors,
    ranks) and ``table_floats`` = (headings, distances) (:class:`GraphTables`), the simulator's
    and the batch's state as in :func:`_graph_load_kernel`, ``step_flags`` = this step's
    (ended, success) and ``out_floats`` = the (relative heading, distance) tables. The arguments
    that stay the same from step to step come first (the batch passes them as one cached tuple).
    """
    neighbors, ranks = table_ints[0], table_ints[1]
    headings, distances = table_floats[0], table_floats[1]
    sim_nodes, sim_headings = sim_ints[0], sim_floats[0]
    bad = graph_task_step_kernel(
        neighbors, headings, distances, degree, ranks, allow_not_found, slots, mask, actions, gym_actions,
        sim_nodes, sim_headings, sim_floats[1], sim_ints[1], sim_flags[0], sim_ints[2], counts[0], flags[0],
        flags[1], goal_dist, is_goal, path, counts[1], action_log, max_steps, success_bonus, rewards, step_flags[0],
        step_flags[1],
    )  # fmt: skip
    if bad < 0:
        candidate_rows_kernel(
            neighbors, headings, distances, degree, ranks, slots, sim_nodes, sim_headings,
            out_index, out_floats[0], out_floats[1], out_mask,
        )  # fmt: skip
    return bad


def _info_dtype(value: Any) -> Any:
    """The dtype a Gymnasium vector env's info gives a value (as ``VectorEnv._add_info``)."""
    if type(value) in (int, float, bool) or isinstance(value, np.number):
        return type(value)
    return object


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
        # Per-slot counters and flags as rows of packed arrays (one argument each for the compiled calls).
        self._counts = np.zeros((2, b), dtype=np.int64)
        self._flags = np.zeros((2, b), dtype=bool)
        self._flags[0] = self.done
        self._bind_state()
        self._action_log = np.zeros((b, t - 1), dtype=np.int64)
        self._row_tables: dict[str, _GoalRows] = {}  # per scene: every loaded episode's goal rows
        self._step_args: dict[str, tuple] = {}  # per scene: _static_step_args
        self._load_rows: dict[str, tuple[Episode, str, int]] = {}  # load_many: episode id -> (episode, scene, goal row)
        self._all_slots = np.ones(b, dtype=bool)

    def _bind_state(self) -> None:
        """The counters and flags as rows of the packed arrays."""
        self.steps, self._path_len = self._counts
        self.done, self.success = self._flags

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_state()  # pickle stores views as copies: rows of the packed arrays again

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
        r = self._goal_row(episode, g)
        table = self._row_tables[episode.scene_id]
        return int(table.start[r]), table.dist[r], table.goal[r]

    def _goal_row(self, episode: VLNEpisode, g: Any) -> int:
        """The row of ``episode`` in its scene's :class:`_GoalRows`, computed on first use."""
        table = self._row_tables.get(episode.scene_id)
        if table is None:
            table = self._row_tables[episode.scene_id] = _GoalRows(len(g))
        r = table.index.get(episode.episode_id)
        if r is None:
            goals, stop_nodes = self.goal_targets(episode)
            d = g.distances[:, [g.index(n) for n in goals]].min(axis=1)
            if stop_nodes is None:
                is_goal = d < self.config.success_distance
            else:
                is_goal = np.zeros(len(g), dtype=bool)
                is_goal[[g.index(n) for n in stop_nodes]] = True
            r = table.add(episode.episode_id, g.index(episode.start_node), d, is_goal)
        return r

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

    def load_many(self, slots: np.ndarray | list[int], episodes: list[Episode]) -> None:
        """:meth:`load` of ``episodes[j]`` into ``slots[j]`` for every ``j``, in one compiled
        call per scene (the same state as loading them one by one, in order). A task that
        overrides :meth:`load` or :meth:`_goal_rows` gets one ``load`` per slot.

        Raises:
            ValueError: as :meth:`load`; nothing has been loaded then.
        """
        cls = type(self)
        if cls.load is not GraphTaskBatch.load or cls._goal_rows is not GraphTaskBatch._goal_rows:
            super().load_many(slots, episodes)
            return
        sl = np.asarray(slots, dtype=np.int64).reshape(-1)
        slot_list = sl.tolist()
        if len(slot_list) != len(episodes):
            raise ValueError(f"load_many got {len(slot_list)} slots and {len(episodes)} episodes")
        if not slot_list:
            return
        lo, hi = min(slot_list), max(slot_list)
        if lo < 0 or hi >= self.num_slots:
            raise ValueError(f"slot {lo if lo < 0 else hi} out of range 0..{self.num_slots - 1}")
        # Per episode: its scene and goal row, validated on first sight (cached per episode object).
        cache = self._load_rows
        rows: list[int] = []
        heads: list[float] = []
        scene_ids: list[str] = []
        for episode in episodes:
            hit = cache.get(episode.episode_id)
            if hit is None or hit[0] is not episode:
                if episode.task != self.task:
                    raise ValueError(f"episode {episode.episode_id!r} is a {episode.task} episode, not {self.task}")
                assert isinstance(episode, VLNEpisode)
                hit = (episode, episode.scene_id, self._goal_row(episode, self.sim(episode.scene_id).graph))
                cache[episode.episode_id] = hit
            h = episode.start_heading  # type: ignore[attr-defined]
            if not math.isfinite(h):
                raise ValueError(f"episode {episode.episode_id!r}: start heading {h} is not finite")
            scene_ids.append(hit[1])
            rows.append(hit[2])
            heads.append(h)
        first = scene_ids[0]
        if scene_ids.count(first) == len(scene_ids):
            by_scene = {first: None}
        else:
            by_scene = {}
            for j, sid in enumerate(scene_ids):
                by_scene.setdefault(sid, []).append(j)  # type: ignore[union-attr]
        row_arr = np.array(rows, dtype=np.int64)
        head_arr = np.array(heads, dtype=np.float64)
        for sid, js in by_scene.items():
            sim = self._sims[sid]
            table = self._row_tables[sid]
            _graph_load_kernel(
                sl if js is None else sl[js], row_arr if js is None else row_arr[js],
                head_arr if js is None else head_arr[js], table.start, table.dist, table.goal,
                sim._ints, sim._floats, sim._flags, self._counts, self._flags, self._goal_dist, self._is_goal, self._path,
            )  # fmt: skip
        scene_of, loaded = self.scene_of, self.episodes
        for slot, episode in zip(slot_list, episodes):
            if scene_of[slot] != episode.scene_id:
                self._groups_cache = None
                scene_of[slot] = episode.scene_id
            loaded[slot] = episode

    #: The metrics :meth:`metrics_table` computes in its compiled call (rows of its float table).
    _TABLE_FLOATS = ("success", "spl", "distance_to_goal", "path_length", "oracle_success")

    def metrics_table(self, slots: np.ndarray, *, by_slot: bool = False) -> dict[str, np.ndarray] | None:
        """:meth:`result`'s metrics of the finished episodes in ``slots``, column by column
        (see :meth:`_SlotBatch.metrics_table`), in one compiled call per scene plus the task's
        :meth:`extra_metrics` per slot. ``None`` when the task overrides :meth:`result`.

        Args:
            slots: slot indices (finished episodes).
            by_slot: columns of length ``num_slots`` holding slot ``s``'s value at index ``s``
                and zeros elsewhere (a vector env's info layout), instead of one entry per
                element of ``slots``.
        """
        if type(self).result is not GraphTaskBatch.result:
            return None
        sl = np.asarray(slots, dtype=np.int64).reshape(-1)
        slot_list = sl.tolist()
        width = self.num_slots if by_slot else len(slot_list)
        table = np.zeros((len(self._TABLE_FLOATS), width))
        steps = np.zeros(width, dtype=np.int64)
        groups: dict[str, list[int]] = {}
        if len(self._groups()) == 1:
            groups[next(iter(self._groups()))] = []  # every slot in one scene
        else:
            for j, b in enumerate(slot_list):
                groups.setdefault(self.scene_of[b], []).append(j)  # type: ignore[arg-type]
        for sid, js in groups.items():
            part = sl if len(groups) == 1 else sl[js]
            g = self.scenes[sid].navgraph
            assert g is not None
            eps = self.episodes
            shortest = np.array([eps[b].distance for b in (slot_list if len(groups) == 1 else part.tolist())])  # type: ignore[union-attr]
            _graph_metrics_kernel(
                part, part if by_slot else (np.arange(len(sl)) if len(groups) == 1 else np.asarray(js, dtype=np.int64)),
                self.success, self._goal_dist,
                self._is_goal, self._path, self._path_len, self.steps, g.distances, shortest, table, steps,
            )  # fmt: skip
        names = self._TABLE_FLOATS
        out = {names[0]: table[0], names[1]: table[1], names[2]: table[2], names[3]: table[3], "steps": steps,
               names[4]: table[4]}  # fmt: skip
        if type(self).extra_metrics is not GraphTaskBatch.extra_metrics:
            cols: dict[str, np.ndarray] = {}
            for j, b in enumerate(slot_list):
                ep = self.episodes[b]
                for key, value in self.extra_metrics(ep, self._path[b, : self._path_len[b]]).items():  # type: ignore[arg-type]
                    if key not in cols:
                        dtype = _info_dtype(value)
                        cols[key] = np.zeros(width, dtype=dtype) if dtype is not object else np.full(width, None, object)
                    cols[key][b if by_slot else j] = value
            out.update(cols)
        return out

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
                dtypes, e.g. an ``int8`` mask for a Gymnasium observation), or ``node``,
                ``mask`` and ``heading_distance``, one ``(2, B, k)`` array whose rows take the
                headings and the distances. Rows of empty slots are left as they are.

        Raises:
            ValueError: ``out`` arrays of the wrong shapes.
        """
        if out is None:
            k = k or max(1, self.max_candidates)
            out = {
                "node": np.full((self.num_slots, k), -1, dtype=np.int64),
                "heading": np.zeros((self.num_slots, k), dtype=np.float32),
                "distance": np.zeros((self.num_slots, k), dtype=np.float32),
                "mask": np.zeros((self.num_slots, k), dtype=bool),
            }
        node, heading, distance, mask, _ = self._candidate_out_arrays(out)
        for sid, idx in self._groups().items():
            sim = self._sims[sid]
            t = sim.tables
            candidate_rows_kernel(
                t.neighbors, t.headings, t.distances, t.degree, t.neighbor_ranks, idx, sim.nodes, sim.headings,
                node, heading, distance, mask,
            )  # fmt: skip
        return out

    def _static_step_args(self, sid: str, idx: np.ndarray) -> tuple:
        """The leading arguments of the fused step kernel for the slots ``idx`` of scene
        ``sid``: packed arrays that live as long as the batch (cached until the slot groups change)."""
        cache = self._step_args
        cached = cache.get(sid)
        if cached is None or cached[4] is not idx:
            sim = self._sims[sid]
            t = sim.tables
            cached = cache[sid] = (
                t.packed_int, t.packed_float, t.degree, sim.allow_not_found, idx, sim._ints, sim._floats, sim._flags,
                self._counts, self._flags, self._goal_dist, self._is_goal, self._path, self._action_log,
            )  # fmt: skip
        return cached

    def _candidate_out_arrays(
        self, out: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """``(node, heading, distance, mask, heading_distance or None)`` of a candidate-table
        ``out`` (see :meth:`candidate_arrays`), checked to be ``(B, k)`` tables."""
        node, mask = out["node"], out["mask"]
        hd = out.get("heading_distance")
        heading, distance = (out["heading"], out["distance"]) if hd is None else (hd[0], hd[1])
        shape = node.shape
        if not (
            len(shape) == 2 and shape[0] == self.num_slots and heading.shape == distance.shape == mask.shape == shape
            and (hd is None or hd.shape[0] == 2)
        ):
            got = {key: getattr(value, "shape", None) for key, value in out.items()}
            raise ValueError(f"candidate tables need arrays of one shape ({self.num_slots}, k), got {got}")
        return node, heading, distance, mask, hd

    def observe(self) -> dict[str, np.ndarray]:
        """Candidate tables of every slot (``candidate_node``, ``_heading``, ``_distance``, ``_mask``)."""
        return {f"candidate_{k}": v for k, v in self.candidate_arrays().items()}

    def step(
        self, actions: np.ndarray, mask: np.ndarray | None = None, *, gym_actions: bool = False,
        candidates_out: dict[str, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply one action per slot (not where ``mask`` is False); returns ``(rewards, done, success)``.

        Reward: progress in graph distance to the goal, plus 2.5 for a successful STOP.
        With ``gym_actions`` the actions are in the Gymnasium env's convention (0 = STOP,
        ``k + 1`` = candidate ``k``, beyond the viewpoint's candidates = NOOP).

        Args:
            candidates_out: arrays as :meth:`candidate_arrays`'s ``out``: the candidate tables
                after this step are written into them (what :meth:`candidate_arrays` would give
                right after it; rows of empty slots are left as they are); in the same compiled
                call as the step when they come as ``node``, ``heading_distance`` and ``mask``.

        Raises:
            ValueError: naming the slot, for an action its viewpoint does not offer (no slot
                of that scene has moved then), or ``candidates_out`` arrays of the wrong shape.
        """
        fused = None
        if candidates_out is not None:
            cand = self._candidate_out_arrays(candidates_out)
            fused = cand[4]
        a = actions
        if not (isinstance(a, np.ndarray) and a.dtype == np.int64 and a.shape == (self.num_slots,)):
            a = np.asarray(actions, dtype=np.int64).reshape(self.num_slots)
        rewards = np.zeros(self.num_slots)
        step_flags = np.zeros((2, self.num_slots), dtype=bool)
        ended, success = step_flags
        if mask is None:
            m = self._all_slots
        elif isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_slots,):
            m = mask
        else:
            m = np.asarray(mask, dtype=bool).reshape(self.num_slots)
        for sid, idx in self._groups().items():
            sim = self._sims[sid]
            t = sim.tables
            if fused is None:
                bad = graph_task_step_kernel(
                    t.neighbors, t.headings, t.distances, t.degree, t.neighbor_ranks, sim.allow_not_found,
                    idx, m, a, gym_actions, sim.nodes, sim.headings, sim.path_length, sim.steps, sim.done, sim.outcome,
                    self.steps, self.done, self.success, self._goal_dist, self._is_goal, self._path, self._path_len,
                    self._action_log, self.config.max_steps, self.success_bonus(), rewards, ended, success,
                )  # fmt: skip
                if bad < 0 and candidates_out is not None:
                    candidate_rows_kernel(
                        t.neighbors, t.headings, t.distances, t.degree, t.neighbor_ranks, idx, sim.nodes, sim.headings,
                        cand[0], cand[1], cand[2], cand[3],
                    )  # fmt: skip
            else:
                bad = _graph_step_candidates_kernel(
                    *self._static_step_args(sid, idx), self.config.max_steps, m, a, gym_actions, self.success_bonus(),
                    rewards, step_flags, cand[0], fused, cand[3],
                )  # fmt: skip
            if bad >= 0:
                self._raise_bad_action(sim, bad, int(a[bad]), gym_actions)
        if np.count_nonzero(ended):  # (count_nonzero: far cheaper than ndarray.any on small arrays)
            self.score_endings(ended, a, rewards)
            success = self.success & ended
        return rewards, ended, success

    def _step_fused(
        self, actions: np.ndarray, mask: np.ndarray, node: np.ndarray, heading_distance: np.ndarray,
        cmask: np.ndarray, step_flags: np.ndarray,
    ) -> tuple[np.ndarray, int]:
        """:meth:`step` with ``gym_actions`` and the packed ``candidates_out`` (``node``,
        ``heading_distance``, ``mask``), without :meth:`step`'s argument conversions and checks:
        for callers that hold ``(B,)`` int64 actions, a ``(B,)`` bool mask, tables of the right
        shapes and a zeroed ``(2, B)`` bool ``step_flags`` (C-contiguous), whose rows receive
        this step's ``done`` and ``success`` (the vector envs, once per step). Returns the
        rewards and the number of episodes that ended."""
        rewards = np.zeros(self.num_slots)
        max_steps, bonus = self.config.max_steps, self.success_bonus()
        for sid, idx in self._groups().items():
            bad = _graph_step_candidates_kernel(
                *self._static_step_args(sid, idx), max_steps, mask, actions, True, bonus, rewards, step_flags, node,
                heading_distance, cmask,
            )  # fmt: skip
            if bad >= 0:
                self._raise_bad_action(self._sims[sid], bad, int(actions[bad]), True)
        ended = step_flags[0]
        n = int(np.count_nonzero(ended))
        if n and type(self).score_endings is not GraphTaskBatch.score_endings:
            self.score_endings(ended, actions, rewards)
            np.logical_and(self.success, ended, out=step_flags[1])
        return rewards, n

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
