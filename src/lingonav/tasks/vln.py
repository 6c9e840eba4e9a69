"""Graph VLN (R2R-like) and ObjectNav (REVERIE-like) on GraphSim.

VLN success rule: the final viewpoint is within ``success_distance`` (3 m, R2R's threshold,
strict ``<`` as in the official evaluation) of the goal, measured along the graph.

ObjectNav success rule: the final viewpoint is one from which the target object is visible
within 3 m (REVERIE's rule), i.e. it is in ``episode.goal_nodes``.

Episodes: VLN paths are shortest paths between two viewpoints with a length in
``[min_length, max_length]`` metres and at least ``min_nodes`` viewpoints (R2R paths have 4-7
viewpoints and about 10 m). ObjectNav picks an object, its goal viewpoints, a start in another
room, and the shortest path to the nearest goal viewpoint. Both get a template instruction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lingonav.metrics.core import ndtw_on_graph
from lingonav.language.speaker import TemplateSpeaker
from lingonav.tasks.batch import GraphTaskBatch
from lingonav.tasks.episode import ObjectNavEpisode, VLNEpisode
from lingonav.tasks.registry import TaskSpec, register_task
from lingonav.world.scene import Scene
from lingonav.world.visibility import object_visibility


@dataclass
class GraphTaskConfig:
    """Parameters of the graph tasks."""

    success_distance: float = 3.0  # metres along the graph; nDTW's threshold too
    max_steps: int = 30
    success_bonus: float = 2.5  # reward on the step that stops successfully
    min_length: float = 5.0
    max_length: float = 20.0
    min_nodes: int = 4
    visibility_distance: float = 3.0


def sample_vln_episodes(
    scene: Scene, count: int, *, seed: int, config: GraphTaskConfig | None = None, split: str = "train",
    speaker: TemplateSpeaker | None = None,
) -> list[VLNEpisode]:
    """Sample ``count`` VLN episodes with template instructions (deterministic in ``seed``)."""
    cfg = config or GraphTaskConfig()
    g = scene.navgraph
    if g is None:
        raise ValueError(f"scene {scene.id!r} has no navigation graph")
    spk = speaker or TemplateSpeaker()
    rng = np.random.default_rng(seed)
    dist = g.distances
    hops = g.hop_distances
    pairs = np.argwhere((dist >= cfg.min_length) & (dist <= cfg.max_length) & (hops >= cfg.min_nodes - 1))
    if len(pairs) == 0:
        raise ValueError(f"scene {scene.id!r}: no viewpoint pair {cfg.min_length}-{cfg.max_length} m apart")
    out: list[VLNEpisode] = []
    for k in range(count):
        i, j = (int(v) for v in pairs[rng.integers(len(pairs))])
        path = g.shortest_path(g.node_ids[i], g.node_ids[j])
        heading = float(rng.uniform(0, 2 * np.pi))
        ep_seed = int(rng.integers(2**31))
        out.append(
            VLNEpisode(
                episode_id=f"{scene.id}_vln{k:04d}", scene_id=scene.id, split=split,
                start_node=path[0], start_heading=heading, path=path,
                instruction=spk.describe(scene, path, heading, seed=ep_seed),
                distance=float(dist[i, j]),
            )
        )
    return out


def sample_objectnav_episodes(
    scene: Scene, count: int, *, seed: int, config: GraphTaskConfig | None = None, split: str = "train",
    speaker: TemplateSpeaker | None = None,
) -> list[ObjectNavEpisode]:
    """Sample ``count`` ObjectNav episodes (deterministic in ``seed``).

    Targets are objects seen from at least one viewpoint of their own room; the start is a
    viewpoint in another room at least ``min_length`` metres from the nearest goal viewpoint.
    """
    cfg = config or GraphTaskConfig()
    g = scene.navgraph
    if g is None:
        raise ValueError(f"scene {scene.id!r} has no navigation graph")
    spk = speaker or TemplateSpeaker()
    rng = np.random.default_rng(seed)
    visible, _ = object_visibility(scene, cfg.visibility_distance)
    dist = g.distances
    usable = [k for k, o in enumerate(scene.objects) if visible[:, k].any()]
    if not usable:
        raise ValueError(f"scene {scene.id!r}: no object is visible from any viewpoint")
    out: list[ObjectNavEpisode] = []
    tries = 0
    while len(out) < count and tries < 50 * max(count, 1):
        tries += 1
        k = usable[int(rng.integers(len(usable)))]
        obj = scene.objects[k]
        goals = np.flatnonzero(visible[:, k])
        d_goal = dist[:, goals].min(axis=1)
        starts = np.flatnonzero((g.node_rooms != obj.room) & np.isfinite(d_goal) & (d_goal >= cfg.min_length))
        if len(starts) == 0:
            continue
        s = int(starts[rng.integers(len(starts))])
        nearest = int(goals[np.argmin(dist[s, goals])])
        path = g.shortest_path(g.node_ids[s], g.node_ids[nearest])
        heading = float(rng.uniform(0, 2 * np.pi))
        room_type = scene.room(obj.room).type if obj.room >= 0 else ""
        out.append(
            ObjectNavEpisode(
                episode_id=f"{scene.id}_obj{len(out):04d}", scene_id=scene.id, split=split,
                start_node=path[0], start_heading=heading, path=path,
                instruction=spk.describe(scene, path, heading, seed=int(rng.integers(2**31)), target_object=obj.id),
                distance=float(dist[s, nearest]),
                target_object=obj.id, object_name=obj.name, target_room=obj.room,
                target_room_type=room_type, goal_nodes=[g.node_ids[v] for v in goals],
            )
        )
    if len(out) < count:
        raise ValueError(f"scene {scene.id!r}: found only {len(out)} of {count} ObjectNav episodes")
    return out


class VLNBatch(GraphTaskBatch):
    """VLN episodes on GraphSim: STOP within ``success_distance`` of the path's last viewpoint.

    Extra metric: ``ndtw`` against the reference path (its success radius is the task's).
    """

    task = "vln"
    config_type = GraphTaskConfig

    def extra_metrics(self, episode: VLNEpisode, path: np.ndarray) -> dict[str, float]:
        g = self.scenes[episode.scene_id].navgraph
        assert g is not None
        ref = [g.index(n) for n in episode.path]
        return {"ndtw": ndtw_on_graph(path, ref, g.distances, self.config.success_distance)}


class ObjectNavBatch(GraphTaskBatch):
    """ObjectNav episodes on GraphSim: STOP at a viewpoint that sees the object (``goal_nodes``)."""

    task = "objectnav"
    config_type = GraphTaskConfig

    def goal_targets(self, episode: VLNEpisode) -> tuple[list[str], list[str] | None]:
        assert isinstance(episode, ObjectNavEpisode)
        return list(episode.goal_nodes), list(episode.goal_nodes)


def graph_route(scene: Scene, episode: VLNEpisode) -> tuple[np.ndarray, tuple[float, float]]:
    """The reference path's viewpoints as ``(N, 2)`` points, and its last one as the goal."""
    g = scene.navgraph
    assert g is not None
    pts = np.array([g.positions[g.index(n), :2] for n in episode.path])
    return pts, (float(pts[-1, 0]), float(pts[-1, 1]))


def _graph_batch(cls: type[GraphTaskBatch]) -> Any:
    return lambda scenes, n, *, config=None, visual=None, seed=0: cls(scenes, n, config=config, visual=visual, seed=seed)


VLN = register_task(TaskSpec(
    name="vln",
    episode_type=VLNEpisode,
    config_type=GraphTaskConfig,
    make_batch=_graph_batch(VLNBatch),
    sample=lambda scene, count, *, seed, split, config=None: list(
        sample_vln_episodes(scene, count, seed=seed, split=split, config=config)),
    kind="graph",
    actions=("STOP", "MOVE_TO_CANDIDATE_k"),
    success="final viewpoint within 3 m of the goal along the graph (strict <, as R2R's eval.py)",
    sensors=("instruction", "candidate_heading", "candidate_distance", "candidate_mask"),
    env_id="lingonav/VLN-v0",
    in_datasets=True,
    reference_route=graph_route,  # type: ignore[arg-type]
))  # fmt: skip

OBJECTNAV = register_task(TaskSpec(
    name="objectnav",
    episode_type=ObjectNavEpisode,
    config_type=GraphTaskConfig,
    make_batch=_graph_batch(ObjectNavBatch),
    sample=lambda scene, count, *, seed, split, config=None: list(
        sample_objectnav_episodes(scene, count, seed=seed, split=split, config=config)),
    kind="graph",
    actions=("STOP", "MOVE_TO_CANDIDATE_k"),
    success="final viewpoint sees the target object within 3 m (REVERIE's rule)",
    sensors=("instruction", "candidate_heading", "candidate_distance", "candidate_mask"),
    env_id="lingonav/ObjectNav-v0",
    in_datasets=True,
    reference_route=graph_route,  # type: ignore[arg-type]
))  # fmt: skip
