"""Points to draw for an episode: its reference route and goal, and a logged trajectory.

Used by the demo's maps and the HTML report; the reference route is the task's own
(:attr:`lingonav.tasks.registry.TaskSpec.reference_route`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lingonav.tasks.registry import get_task


def trajectory_points(scene: Any, record: dict[str, Any]) -> np.ndarray:
    """World ``(x, y)`` points of a logged trajectory (grid poses or graph viewpoints)."""
    traj = record["trajectory"]
    if traj and isinstance(traj[0], str):
        g = scene.navgraph
        return np.array([g.positions[g.index(n), :2] for n in traj])
    return np.array([[p[0], p[1]] for p in traj])


def reference_points(scene: Any, episode: Any) -> tuple[np.ndarray | None, tuple[float, float] | None]:
    """The reference route (graph path, or the geodesic route on the grid) and the goal point."""
    route = get_task(episode.task).reference_route
    if route is None:
        return None, None
    return route(scene, episode)
