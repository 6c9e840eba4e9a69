"""Running many episodes at once: a batch of episode *slots* over one or more scenes.

A ``TaskBatch`` owns the simulators (one per scene, each as wide as the batch: a slot only
acts in the simulator of its current scene), the goal distance fields, the per-slot
counters and the trajectory logs. The Gymnasium environments and the evaluation runner are
thin layers over it, so both see exactly the same task logic.

Life of a slot: :meth:`load` an episode, then :meth:`step` all slots together until
``done[slot]``, then :meth:`result` gives its trajectory and per-episode metrics, then load
the next episode.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from lingonav.evaluation import metrics as M
from lingonav.experts.grid_follower import GridShortestPathFollower
from lingonav.sim.graph_sim import GraphSim
from lingonav.sim.grid_sim import GridAction, GridSim
from lingonav.tasks.episode import Episode, ObjectNavEpisode, PointNavEpisode, RoomNavEpisode, VLNEpisode
from lingonav.tasks.pointnav import PointNavConfig, goal_field, pointgoal_polar
from lingonav.tasks.rewards import step_reward
from lingonav.tasks.roomnav import RoomNavConfig, in_target_room, room_type_field
from lingonav.tasks.vln import GraphTaskConfig
from lingonav.world.geodesic import DistanceField
from lingonav.world.scene import Scene
from lingonav.world.vocab import ROOM_TYPE_INDEX

GRID_TASKS = ("pointnav", "roomnav")
GRAPH_TASKS = ("vln", "objectnav")
TASKS = GRID_TASKS + GRAPH_TASKS


@dataclass
class VisualConfig:
    """Which egocentric images a grid task renders (none by default)."""

    sensors: tuple[str, ...] = ()  # any of "rgb", "depth", "semantic"
    width: int = 64
    height: int = 64
    hfov_deg: float = 90.0
    camera_height: float = 0.88


class GridTaskBatch:
    """PointNav or RoomNav episodes on GridSim, ``num_slots`` at a time.

    Args:
        task: ``"pointnav"`` or ``"roomnav"``.
        scenes: every scene an episode may name, by id.
        num_slots: batch width.
        config: the task's config (defaults per task).
        visual: images to render into the observations.
        seed: seeds the simulators' actuation noise.
    """

    def __init__(
        self,
        task: str,
        scenes: Mapping[str, Scene],
        num_slots: int,
        config: PointNavConfig | RoomNavConfig | None = None,
        visual: VisualConfig | None = None,
        seed: int = 0,
    ) -> None:
        if task not in GRID_TASKS:
            raise ValueError(f"GridTaskBatch runs {GRID_TASKS}, not {task!r}")
        self.task = task
        self.scenes = dict(scenes)
        self.num_slots = int(num_slots)
        self.config = config or (PointNavConfig() if task == "pointnav" else RoomNavConfig())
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
        b = self.num_slots
        self.episodes: list[Episode | None] = [None] * b
        self.scene_of: list[str | None] = [None] * b
        self.fields: list[DistanceField | None] = [None] * b
        self.steps = np.zeros(b, dtype=np.int64)
        self.done = np.ones(b, dtype=bool)
        self.success = np.zeros(b, dtype=bool)
        self.distance = np.full(b, np.inf)
        self.collisions = np.zeros(b, dtype=np.int64)
        self.rewards = np.zeros(b)
        self._poses: list[list[tuple[float, float, float]]] = [[] for _ in range(b)]
        self._actions: list[list[int]] = [[] for _ in range(b)]
        self._dists: list[list[float]] = [[] for _ in range(b)]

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

    def _groups(self) -> dict[str, np.ndarray]:
        groups: dict[str, list[int]] = {}
        for b, sid in enumerate(self.scene_of):
            if sid is not None:
                groups.setdefault(sid, []).append(b)
        return {k: np.asarray(v, dtype=np.int64) for k, v in groups.items()}

    def _distance_now(self, slot: int, xy: np.ndarray) -> float:
        f = self.fields[slot]
        assert f is not None
        return float(f.at(xy[0], xy[1]))

    # --- episode control -------------------------------------------------------------
    def load(self, slot: int, episode: Episode) -> None:
        """Start ``episode`` in ``slot``."""
        if episode.task != self.task:
            raise ValueError(f"episode {episode.episode_id!r} is a {episode.task} episode, not {self.task}")
        scene = self.scenes.get(episode.scene_id)
        if scene is None:
            raise KeyError(f"episode {episode.episode_id!r} names unknown scene {episode.scene_id!r}")
        sim = self.sim(episode.scene_id)
        assert isinstance(episode, (PointNavEpisode, RoomNavEpisode))
        sim.reset(
            np.asarray([episode.start_position], dtype=float),
            np.asarray([episode.start_heading]),
            np.zeros(1),
            agents=np.array([slot]),
        )
        if isinstance(episode, PointNavEpisode):
            self.fields[slot] = goal_field(scene, episode, self.config)  # type: ignore[arg-type]
        else:
            self.fields[slot] = room_type_field(scene, episode.target_room_type, self.config.agent_radius)
        self.episodes[slot] = episode
        self.scene_of[slot] = episode.scene_id
        self.steps[slot] = 0
        self.done[slot] = False
        self.success[slot] = False
        self.collisions[slot] = 0
        self.rewards[slot] = 0.0
        xy = sim.positions[slot]
        self.distance[slot] = self._distance_now(slot, xy)
        self._poses[slot] = [(float(xy[0]), float(xy[1]), float(sim.headings[slot]))]
        self._actions[slot] = []
        self._dists[slot] = [float(self.distance[slot])]

    def step(self, actions: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply one action per slot (ignored for done or empty slots, and where ``mask`` is False).

        Returns ``(rewards, done, success)`` arrays for this step; ``done`` is True on the step
        an episode ends (STOP or the step limit).
        """
        a = np.asarray(actions, dtype=np.int64).reshape(self.num_slots)
        rewards = np.zeros(self.num_slots)
        ended = np.zeros(self.num_slots, dtype=bool)
        active = ~self.done & np.array([e is not None for e in self.episodes])
        if mask is not None:
            active &= np.asarray(mask, dtype=bool)
        for sid, idx in self._groups().items():
            sim = self._sims[sid]
            act = np.full(self.num_slots, int(GridAction.STOP), dtype=np.int64)
            live = idx[active[idx]]
            if len(live) == 0:
                continue
            act[live] = a[live]
            # Every other slot gets STOP here (a no-op move); their stopped flags are restored
            # so that a masked slot of this scene is not stopped by it.
            saved = sim.stopped.copy()
            res = sim.step(act)
            frozen = np.ones(self.num_slots, dtype=bool)
            frozen[live] = False
            sim.stopped[frozen] = saved[frozen]
            for b in live:
                b = int(b)
                self.steps[b] += 1
                xy = sim.positions[b]
                d_new = self._distance_now(b, xy)
                stopped_now = a[b] == int(GridAction.STOP)
                success = bool(stopped_now and self._success_rule(b, xy, d_new))
                rewards[b] = step_reward(
                    self.config.rewards, np.array([self.distance[b]]), np.array([d_new]),
                    np.array([res.collided[b]]), np.array([success]),
                )[0]
                self.collisions[b] += int(res.collided[b])
                self.distance[b] = d_new
                self._poses[b].append((float(xy[0]), float(xy[1]), float(sim.headings[b])))
                self._actions[b].append(int(a[b]))
                self._dists[b].append(d_new)
                if stopped_now or self.steps[b] >= self.config.max_steps:
                    self.done[b] = True
                    self.success[b] = success
                    ended[b] = True
                self.rewards[b] += rewards[b]
        return rewards, ended, self.success & ended

    def _success_rule(self, slot: int, xy: np.ndarray, distance: float) -> bool:
        ep = self.episodes[slot]
        if isinstance(ep, PointNavEpisode):
            return distance < self.config.success_distance  # type: ignore[union-attr]
        assert isinstance(ep, RoomNavEpisode)
        return bool(in_target_room(self.scenes[ep.scene_id], ep, xy)[0])

    # --- observations ----------------------------------------------------------------
    def observe(self) -> dict[str, np.ndarray]:
        """Observations of every slot (zeros for empty slots)."""
        pos, hd, pt = self.poses()
        obs: dict[str, np.ndarray] = {}
        if self.task == "pointnav":
            goals = np.zeros((self.num_slots, 2))
            for b, ep in enumerate(self.episodes):
                if isinstance(ep, PointNavEpisode):
                    goals[b] = ep.goal_position
            obs["pointgoal"] = pointgoal_polar(pos, hd, goals).astype(np.float32)
        else:
            tgt = np.zeros(self.num_slots, dtype=np.int64)
            for b, ep in enumerate(self.episodes):
                if isinstance(ep, RoomNavEpisode):
                    tgt[b] = ROOM_TYPE_INDEX[ep.target_room_type]
            obs["target_room"] = tgt
        if self.visual.sensors:
            obs.update(self._render(pos, hd, pt))
        return obs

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
        for sid, idx in self._groups().items():
            frames = self._renderer(sid).render(pos[idx], hd[idx], pt[idx])
            if "rgb" in out:
                out["rgb"][idx] = frames["rgb"]
            if "depth" in out:
                out["depth"][idx, ..., 0] = frames["depth"]
            if "semantic" in out:
                out["semantic"][idx] = frames["semantic_room"]
        return out

    # --- experts and results ---------------------------------------------------------
    def expert_actions(self) -> np.ndarray:
        """The shortest-path follower's action for every slot (STOP for done or empty slots)."""
        out = np.zeros(self.num_slots, dtype=np.int64)
        for b in range(self.num_slots):
            if self.done[b] or self.episodes[b] is None:
                continue
            xy, h, _ = self.pose(b)
            out[b] = self.expert.act_one(self.scenes[self.scene_of[b]], self.fields[b], xy, h)  # type: ignore[index,arg-type]
        return out

    def result(self, slot: int) -> dict[str, Any]:
        """The finished episode in ``slot``: trajectory and per-episode metrics (JSON-ready)."""
        ep = self.episodes[slot]
        assert ep is not None
        poses = np.asarray(self._poses[slot])
        path_length = float(np.sum(np.hypot(*np.diff(poses[:, :2], axis=0).T))) if len(poses) > 1 else 0.0
        shortest = float(ep.geodesic_distance)  # type: ignore[attr-defined]
        success = bool(self.success[slot])
        metrics: dict[str, Any] = {
            "success": float(success),
            "spl": float(M.spl(success, shortest, path_length)),
            "soft_spl": float(M.soft_spl(self._dists[slot][-1], self._dists[slot][0], path_length, shortest)),
            "distance_to_goal": float(self._dists[slot][-1]),
            "path_length": path_length,
            "steps": int(self.steps[slot]),
            "collisions": int(self.collisions[slot]),
            "return": float(self.rewards[slot]),
        }
        if isinstance(ep, RoomNavEpisode):
            inside = in_target_room(self.scenes[ep.scene_id], ep, poses[:, :2])
            step_lengths = np.concatenate([[0.0], np.hypot(*np.diff(poses[:, :2], axis=0).T)])
            # "Inside the target room" as a 0/1 distance under a 0.5 threshold.
            metrics["non_stop_spl"] = float(M.nonstop_spl(np.where(inside, 0.0, 1.0), step_lengths, shortest, 0.5))
            metrics["non_stop_success"] = float(inside.any())
        return {
            "episode_id": ep.episode_id,
            "scene_id": ep.scene_id,
            "task": ep.task,
            "difficulty": getattr(ep, "difficulty", ""),
            "metrics": metrics,
            "trajectory": [[round(x, 4), round(y, 4), round(h, 4)] for x, y, h in self._poses[slot]],
            "actions": list(self._actions[slot]),
        }


class GraphTaskBatch:
    """VLN or ObjectNav episodes on GraphSim, ``num_slots`` at a time.

    Actions follow GraphSim's candidate mode: ``k >= 0`` moves to candidate ``k``,
    ``GraphSim.STOP`` (-1) stops, and :attr:`NOOP` stays put for a step (what the Gymnasium
    env sends for a candidate index beyond the current viewpoint's candidates).
    """

    NOOP = -3

    def __init__(
        self,
        task: str,
        scenes: Mapping[str, Scene],
        num_slots: int,
        config: GraphTaskConfig | None = None,
    ) -> None:
        if task not in GRAPH_TASKS:
            raise ValueError(f"GraphTaskBatch runs {GRAPH_TASKS}, not {task!r}")
        self.task = task
        self.scenes = dict(scenes)
        self.num_slots = int(num_slots)
        self.config = config or GraphTaskConfig()
        self._sims: dict[str, GraphSim] = {}
        b = self.num_slots
        self.episodes: list[Episode | None] = [None] * b
        self.scene_of: list[str | None] = [None] * b
        self.steps = np.zeros(b, dtype=np.int64)
        self.done = np.ones(b, dtype=bool)
        self.success = np.zeros(b, dtype=bool)
        self._paths: list[list[str]] = [[] for _ in range(b)]
        self._actions: list[list[int]] = [[] for _ in range(b)]

    def sim(self, scene_id: str) -> GraphSim:
        if scene_id not in self._sims:
            if scene_id not in self.scenes:
                raise KeyError(f"unknown scene {scene_id!r}")
            g = self.scenes[scene_id].navgraph
            if g is None:
                raise ValueError(f"scene {scene_id!r} has no navigation graph")
            sim = GraphSim(g, self.num_slots)
            # Park every slot on node 0, finished; a slot acts here only after load().
            sim.reset(np.zeros(self.num_slots, dtype=np.int64), np.zeros(self.num_slots))
            sim.done[:] = True
            self._sims[scene_id] = sim
        return self._sims[scene_id]

    def _groups(self) -> dict[str, np.ndarray]:
        groups: dict[str, list[int]] = {}
        for b, sid in enumerate(self.scene_of):
            if sid is not None:
                groups.setdefault(sid, []).append(b)
        return {k: np.asarray(v, dtype=np.int64) for k, v in groups.items()}

    @property
    def max_candidates(self) -> int:
        return max((s.max_candidates for s in self._sims.values()), default=0)

    def load(self, slot: int, episode: Episode) -> None:
        if episode.task != self.task:
            raise ValueError(f"episode {episode.episode_id!r} is a {episode.task} episode, not {self.task}")
        assert isinstance(episode, VLNEpisode)
        sim = self.sim(episode.scene_id)
        sim.reset([episode.start_node], np.array([episode.start_heading]), agents=np.array([slot]))
        self.episodes[slot] = episode
        self.scene_of[slot] = episode.scene_id
        self.steps[slot] = 0
        self.done[slot] = False
        self.success[slot] = False
        self._paths[slot] = [episode.start_node]
        self._actions[slot] = []

    def candidate_arrays(self, k: int | None = None) -> dict[str, np.ndarray]:
        """Padded candidate tables for all slots: ``node`` (-1 pad), ``heading``, ``distance``, ``mask``."""
        k = k or max(1, self.max_candidates)
        out = {
            "node": np.full((self.num_slots, k), -1, dtype=np.int64),
            "heading": np.zeros((self.num_slots, k), dtype=np.float32),
            "distance": np.zeros((self.num_slots, k), dtype=np.float32),
            "mask": np.zeros((self.num_slots, k), dtype=bool),
        }
        for sid, idx in self._groups().items():
            nodes, rel, dist, mask = self._sims[sid].candidate_arrays()
            w = min(k, nodes.shape[1])
            out["node"][idx, :w] = nodes[idx, :w]
            out["heading"][idx, :w] = rel[idx, :w]
            out["distance"][idx, :w] = dist[idx, :w]
            out["mask"][idx, :w] = mask[idx, :w]
        return out

    def observe(self) -> dict[str, np.ndarray]:
        """Candidate tables of every slot (``candidate_node``, ``_heading``, ``_distance``, ``_mask``)."""
        return {f"candidate_{k}": v for k, v in self.candidate_arrays().items()}

    def step(self, actions: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply one action per slot (not where ``mask`` is False); returns ``(rewards, done, success)``.

        Reward: progress in graph distance to the goal, plus 2.5 for a successful STOP.
        """
        a = np.asarray(actions, dtype=np.int64).reshape(self.num_slots)
        rewards = np.zeros(self.num_slots)
        ended = np.zeros(self.num_slots, dtype=bool)
        active = ~self.done if mask is None else ~self.done & np.asarray(mask, dtype=bool)
        for sid, idx in self._groups().items():
            sim = self._sims[sid]
            live = idx[active[idx]]
            if len(live) == 0:
                continue
            act = np.full(self.num_slots, GraphSim.STOP, dtype=np.int64)
            act[live] = a[live]
            before = {int(b): self._goal_distance(int(b), int(sim.nodes[b])) for b in live}
            # GraphSim ignores actions of agents that are done; mark the others (other scenes,
            # masked slots, no-ops) done for this call so that the STOP placeholder does not end them.
            frozen = np.ones(self.num_slots, dtype=bool)
            frozen[live] = False
            frozen |= act == self.NOOP
            act[act == self.NOOP] = GraphSim.STOP
            saved = sim.done.copy()
            sim.done |= frozen
            sim.step(act)
            sim.done[frozen] = saved[frozen]
            for b in live:
                b = int(b)
                self.steps[b] += 1
                node = sim.graph.node_ids[int(sim.nodes[b])]
                if node != self._paths[b][-1]:
                    self._paths[b].append(node)
                self._actions[b].append(int(a[b]))
                stopped = bool(sim.done[b]) and a[b] != self.NOOP
                d = self._goal_distance(b, int(sim.nodes[b]))
                success = stopped and self._success_rule(b)
                rewards[b] = (before[b] - d if np.isfinite(before[b] - d) else 0.0) + (2.5 if success else 0.0)
                if stopped or self.steps[b] >= self.config.max_steps:
                    self.done[b] = True
                    self.success[b] = success
                    ended[b] = True
        return rewards, ended, self.success & ended

    def _goal_distance(self, slot: int, node: int) -> float:
        ep = self.episodes[slot]
        assert isinstance(ep, VLNEpisode)
        g = self.scenes[ep.scene_id].navgraph
        assert g is not None
        goals = ep.goal_nodes if isinstance(ep, ObjectNavEpisode) else [ep.goal_node]
        return float(min(g.distances[node, g.index(n)] for n in goals))

    def _success_rule(self, slot: int) -> bool:
        ep = self.episodes[slot]
        final = self._paths[slot][-1]
        if isinstance(ep, ObjectNavEpisode):
            return final in ep.goal_nodes
        assert isinstance(ep, VLNEpisode)
        g = self.scenes[ep.scene_id].navgraph
        return bool(g.distance(final, ep.goal_node) < self.config.success_distance)  # type: ignore[union-attr]

    def expert_actions(self) -> np.ndarray:
        """Candidate index of the next node on the shortest path to the goal; STOP at the goal."""
        out = np.full(self.num_slots, GraphSim.STOP, dtype=np.int64)
        for b in range(self.num_slots):
            ep = self.episodes[b]
            if self.done[b] or ep is None:
                continue
            assert isinstance(ep, VLNEpisode)
            sim = self._sims[ep.scene_id]
            g = sim.graph
            here = int(sim.nodes[b])
            goals = ep.goal_nodes if isinstance(ep, ObjectNavEpisode) else [ep.goal_node]
            gi = [g.index(n) for n in goals]
            target = gi[int(np.argmin(g.distances[here, gi]))]
            if here == target:
                continue
            nxt = g.shortest_path_indices(here, target)[1]
            cands = [c.index for c in sim.candidates(b)]
            out[b] = cands.index(nxt)
        return out

    def result(self, slot: int) -> dict[str, Any]:
        ep = self.episodes[slot]
        assert isinstance(ep, VLNEpisode)
        g = self.scenes[ep.scene_id].navgraph
        assert g is not None
        path = self._paths[slot]
        length = g.path_length(path)
        success = bool(self.success[slot])
        d_final = self._goal_distance(slot, g.index(path[-1]))
        metrics: dict[str, Any] = {
            "success": float(success),
            "spl": float(M.spl(success, ep.distance, length)),
            "distance_to_goal": d_final,
            "path_length": length,
            "steps": int(self.steps[slot]),
        }
        if isinstance(ep, VLNEpisode) and not isinstance(ep, ObjectNavEpisode):
            metrics["oracle_success"] = float(
                min(g.distance(n, ep.goal_node) for n in path) < self.config.success_distance
            )
            metrics["ndtw"] = M.ndtw_on_graph([g.index(n) for n in path], [g.index(n) for n in ep.path], g.distances)
        else:
            metrics["oracle_success"] = float(any(n in ep.goal_nodes for n in path))  # type: ignore[union-attr]
        return {
            "episode_id": ep.episode_id,
            "scene_id": ep.scene_id,
            "task": ep.task,
            "difficulty": getattr(ep, "difficulty", ""),
            "metrics": metrics,
            "trajectory": list(path),
            "actions": list(self._actions[slot]),
        }


TaskBatchLike = GridTaskBatch | GraphTaskBatch


def make_batch(
    task: str, scenes: Mapping[str, Scene], num_slots: int, *, visual: VisualConfig | None = None, seed: int = 0,
    config: Any = None,
) -> GridTaskBatch | GraphTaskBatch:
    """The right batch type for ``task``."""
    if task in GRID_TASKS:
        return GridTaskBatch(task, scenes, num_slots, config=config, visual=visual, seed=seed)
    if task in GRAPH_TASKS:
        return GraphTaskBatch(task, scenes, num_slots, config=config)
    raise ValueError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")
