"""What the episode browser shows for one episode, as JSON-ready dicts.

The report draws each top-down map in the browser on a ``<canvas>``: one image per *scene*
(its rooms, walls and objects, :func:`lingonav.world.topdown.scene_image`) plus the outline
data (room labels, doors, the navigation graph), over which the page draws the agent's and
the reference path of the selected episode. So a scene is encoded once however many of its
episodes a report holds, and an episode's detail is only its paths, metrics and a few
egocentric frames: grid tasks render the logged poses, graph tasks a four-view panorama
strip at each viewpoint, with :class:`lingonav.sim.render.Renderer`.
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lingonav.tasks.routes import reference_points, trajectory_points

from lingonav.tasks.episode import Episode, ObjectNavEpisode, PointNavEpisode, RoomNavEpisode, VLNEpisode
from lingonav.world.scene import Scene

#: GraphSim actions below 0 (``k >= 0`` moves to candidate k); -3 is GraphTaskBatch.NOOP.
GRAPH_ACTION_NAMES = {-1: "STOP", -2: "NOT_FOUND", -3: "NOOP"}
#: Panorama strip views of graph tasks: heading offsets (degrees) left to right.
PANORAMA_OFFSETS_DEG = (-90.0, 0.0, 90.0, 180.0)


@dataclass(frozen=True)
class FrameOptions:
    """How many egocentric frames an episode shows and how big they are."""

    max_frames: int = 16  # per episode and run, evenly spaced over the trajectory (first and last kept)
    width: int = 128  # one view; a graph task's panorama strip is four views wide
    height: int = 96
    jpeg_quality: int = 80


def _png_data_url(img: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _jpeg_data_url(img: np.ndarray, quality: int) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=int(quality))
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _r(v: float) -> float:
    return round(float(v), 3)


def scene_outline(scene: Scene, with_graph: bool) -> dict[str, Any]:
    """The scene's map data for the browser: extent, background image (north up), room labels, doors, graph."""
    from lingonav.world.topdown import scene_image

    img = (np.clip(scene_image(scene), 0.0, 1.0) * 255).astype(np.uint8)[::-1]  # row 0 = north edge
    out: dict[str, Any] = {
        "id": scene.id,
        "extent": [_r(v) for v in scene.extent],
        "image": _png_data_url(np.ascontiguousarray(img)),
        "rooms": [[_r(r.center[0]), _r(r.center[1]), r.type] for r in scene.rooms],
        "doors": [[_r(d.p0[0]), _r(d.p0[1]), _r(d.p1[0]), _r(d.p1[1])] for d in scene.doors],
    }
    g = scene.navgraph
    if with_graph and g is not None and len(g):
        e = g.edge_list()
        out["graph"] = {
            "nodes": [[_r(x), _r(y)] for x, y in g.positions[:, :2]],
            "edges": [[int(a), int(b)] for a, b in e[e[:, 0] < e[:, 1]]],
        }
    return out


def instruction_text(episode: Episode) -> str:
    """The instruction the agent was given, or a description of the goal for PointNav."""
    if isinstance(episode, (RoomNavEpisode, VLNEpisode)) and episode.instruction:
        return episode.instruction
    if isinstance(episode, PointNavEpisode):
        gx, gy = episode.goal_position
        return f"PointNav goal at ({gx:.2f}, {gy:.2f}), {episode.geodesic_distance:.2f} m geodesic from the start"
    if isinstance(episode, RoomNavEpisode):
        return f"go to the {episode.target_room_type}"
    return ""


def reference_length(episode: Episode) -> float:
    """Shortest-path length of the episode (metres): geodesic distance or reference path length."""
    if isinstance(episode, VLNEpisode):
        return float(episode.distance)
    return float(getattr(episode, "geodesic_distance", math.nan))


def _sample(n: int, k: int) -> list[int]:
    if n <= 0:
        return []
    if n <= k:
        return list(range(n))
    return sorted({int(round(v)) for v in np.linspace(0, n - 1, k)})


def _grid_pitches(actions: Sequence[int], n_poses: int, task: str) -> np.ndarray:
    """Camera pitch at each logged pose, replayed from LOOK_UP / LOOK_DOWN (poses log no pitch)."""
    from lingonav.sim.grid_sim import GridAction
    from lingonav.tasks.registry import get_task

    cfg = get_task(task).config_type().sim_config(0)
    step, top = math.radians(cfg.pitch_step_deg), math.radians(cfg.max_pitch_deg)
    out = np.zeros(n_poses)
    p = 0.0
    for i, a in enumerate(actions[: n_poses - 1]):
        if a == int(GridAction.LOOK_UP):
            p = min(p + step, top)
        elif a == int(GridAction.LOOK_DOWN):
            p = max(p - step, -top)
        out[i + 1] = p
    return out


class FrameRenderer:
    """Egocentric frames of logged trajectories, one :class:`Renderer` per scene (kept)."""

    def __init__(self, options: FrameOptions | None = None) -> None:
        self.options = options or FrameOptions()
        self._renderers: dict[tuple[str, bool], Any] = {}

    def _renderer(self, scene: Scene, graph: bool) -> Any:
        key = (scene.id, graph)
        if key not in self._renderers:
            from lingonav.sim.render import RenderConfig, Renderer

            o = self.options
            # Grid tasks see from Habitat's 0.88 m agent camera; viewpoints from 1.25 m.
            cfg = RenderConfig(width=o.width, height=o.height, camera_height=0.88 if not graph else 1.25, outputs=("rgb",))
            self._renderers[key] = Renderer(scene, cfg)
        return self._renderers[key]

    def grid_frames(self, scene: Scene, record: dict[str, Any]) -> list[dict[str, Any]]:
        """Frames at up to ``max_frames`` logged poses, each with the action taken there."""
        from lingonav.sim.grid_sim import GridAction

        traj = np.asarray(record["trajectory"], dtype=float).reshape(-1, 3)
        actions = list(record.get("actions") or [])
        idx = _sample(len(traj), self.options.max_frames)
        if not idx:
            return []
        pitches = _grid_pitches(actions, len(traj), str(record.get("task", "")))
        rgb = self._renderer(scene, False).render(traj[idx, :2], traj[idx, 2], pitches[idx])["rgb"]
        frames = []
        for j, i in enumerate(idx):
            if i < len(actions):
                a = int(actions[i])
                label = GridAction(a).name if a in GridAction._value2member_map_ else f"action {a}"
            else:
                label = "end"
            frames.append({"step": i, "pose": i, "action": label, "image": _jpeg_data_url(rgb[j], self.options.jpeg_quality)})
        return frames

    def graph_frames(self, scene: Scene, record: dict[str, Any], start_heading: float) -> list[dict[str, Any]]:
        """Panorama strips (left, front, right, back) at up to ``max_frames`` viewpoints of the path.

        "Front" faces the next viewpoint (the last one faces the way the agent arrived). Each
        strip is labelled with the move made there, or the final action at the last viewpoint.
        """
        g = scene.navgraph
        assert g is not None
        path = list(record["trajectory"])
        pts = np.array([g.positions[g.index(n), :2] for n in path]).reshape(-1, 2)
        headings = np.full(len(path), float(start_heading))
        for i in range(len(path)):
            j0, j1 = (i, i + 1) if i + 1 < len(path) else (i - 1, i)
            if j0 >= 0:
                d = pts[j1] - pts[j0]
                headings[i] = math.atan2(d[0], d[1])  # heading 0 = +y, clockwise
        moves = [int(a) for a in (record.get("actions") or []) if int(a) >= 0]
        final = next((int(a) for a in reversed(record.get("actions") or []) if int(a) in (-1, -2)), None)
        idx = _sample(len(path), self.options.max_frames)
        offs = np.radians(PANORAMA_OFFSETS_DEG)
        cams = np.repeat(pts[idx], len(offs), axis=0)
        hds = (headings[idx][:, None] + offs[None, :]).reshape(-1)
        rgb = self._renderer(scene, True).render(cams, hds)["rgb"]
        h, w = self.options.height, self.options.width
        strips = rgb.reshape(len(idx), len(offs), h, w, 3).transpose(0, 2, 1, 3, 4).reshape(len(idx), h, len(offs) * w, 3)
        frames = []
        for j, i in enumerate(idx):
            if i + 1 < len(path):
                cand = f"candidate {moves[i]} " if i < len(moves) else ""
                label = f"{cand}\u2192 {path[i + 1]}"
            else:
                label = GRAPH_ACTION_NAMES.get(final, "end") if final is not None else "end (step limit)"
            frames.append({
                "step": i, "pose": i, "viewpoint": path[i], "action": label,
                "image": _jpeg_data_url(np.ascontiguousarray(strips[j]), self.options.jpeg_quality),
            })
        return frames


def trajectory_xy(scene: Scene, record: dict[str, Any]) -> list[list[float]]:
    """World ``(x, y)`` of every logged pose or viewpoint, rounded for JSON."""
    pts = trajectory_points(scene, record)
    return [[_r(x), _r(y)] for x, y in np.asarray(pts).reshape(-1, 2)]


def reference_xy(scene: Scene, episode: Episode) -> tuple[list[list[float]], list[float] | None, list[list[float]]]:
    """Reference route, goal point and (ObjectNav) goal viewpoints, in world ``(x, y)``."""
    ref, goal = reference_points(scene, episode)
    goals: list[list[float]] = []
    if isinstance(episode, ObjectNavEpisode) and scene.navgraph is not None:
        g = scene.navgraph
        goals = [[_r(g.positions[g.index(n), 0]), _r(g.positions[g.index(n), 1])] for n in episode.goal_nodes]
    ref_list = [] if ref is None else [[_r(x), _r(y)] for x, y in np.asarray(ref).reshape(-1, 2)]
    return ref_list, None if goal is None else [_r(goal[0]), _r(goal[1])], goals


def episode_detail(
    k: int,
    episode: Episode,
    scene: Scene,
    records: Sequence[dict[str, Any]],
    frames: FrameRenderer | None,
) -> dict[str, Any]:
    """Everything the browser shows for episode ``k`` (one record per run, same order as the runs).

    ``frames=None`` leaves the egocentric frames out.
    """
    from lingonav.report.runs import outcome

    ref, goal, goal_nodes = reference_xy(scene, episode)
    graph = isinstance(episode, VLNEpisode)
    per_run = []
    for rec in records:
        if frames is None:
            fr: list[dict[str, Any]] = []
        elif graph:
            fr = frames.graph_frames(scene, rec, float(episode.start_heading))  # type: ignore[attr-defined]
        else:
            fr = frames.grid_frames(scene, rec)
        per_run.append({
            "outcome": outcome(rec),
            "metrics": {m: (round(v, 4) if isinstance(v, float) else v) for m, v in rec["metrics"].items()},
            "trajectory": trajectory_xy(scene, rec),
            "n_steps": len(rec.get("actions") or []),
            "frames": fr,
        })
    return {
        "k": k,
        "episode_id": episode.episode_id,
        "scene_id": episode.scene_id,
        "task": episode.task,
        "instruction": instruction_text(episode),
        "reference_length": _r(reference_length(episode)),
        "reference": ref,
        "goal": goal,
        "goal_nodes": goal_nodes,
        "runs": per_run,
    }
