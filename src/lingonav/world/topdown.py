"""Top-down maps of a Scene: rooms coloured and labelled by type, doors, objects, the
navigation graph, and optional trajectories, drawn with Matplotlib."""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.world.scene import OBJECT, OUTSIDE, WALL, Scene
from lingonav.world.vocab import ROOM_TYPES


def room_type_colors() -> dict[str, tuple[float, float, float]]:
    """A fixed, light colour per room type (the same in every map)."""
    import matplotlib

    cmaps = [matplotlib.colormaps["Pastel1"], matplotlib.colormaps["Pastel2"], matplotlib.colormaps["Set3"]]
    palette = [c for cm in cmaps for c in cm.colors]  # type: ignore[attr-defined]
    return {t: tuple(palette[i % len(palette)][:3]) for i, t in enumerate(ROOM_TYPES)}  # type: ignore[misc]


def scene_image(scene: Scene) -> np.ndarray:
    """``(H, W, 3)`` float RGB image of the grid: room colours, walls dark, objects grey."""
    colors = room_type_colors()
    h, w = scene.shape
    img = np.ones((h, w, 3))
    lut = np.ones((max((r.id for r in scene.rooms), default=0) + 2, 3))
    for r in scene.rooms:
        lut[r.id] = colors.get(r.type, (0.9, 0.9, 0.9))
    rid = scene.room_ids.astype(np.int64)
    has_room = rid >= 0
    img[has_room] = lut[rid[has_room]]
    img[scene.occupancy == WALL] = (0.15, 0.15, 0.17)
    img[scene.occupancy == OUTSIDE] = (1.0, 1.0, 1.0)
    img[scene.occupancy == OBJECT] = img[scene.occupancy == OBJECT] * 0.55
    return img


def plot_topdown(
    scene: Scene,
    ax: Any = None,
    *,
    trajectory: Sequence[Sequence[float]] | np.ndarray | None = None,
    reference: Sequence[Sequence[float]] | np.ndarray | None = None,
    goal: Sequence[float] | None = None,
    show_graph: bool = True,
    show_objects: bool = True,
    show_labels: bool = True,
    title: str | None = None,
) -> Any:
    """Draw ``scene`` on a Matplotlib axes (a new figure when ``ax`` is None) and return the axes.

    ``trajectory`` and ``reference`` are sequences of world ``(x, y)`` points: the agent's
    path (solid) and the reference or shortest path (dashed).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    if ax is None:
        x0, y0, x1, y1 = scene.extent
        aspect = (y1 - y0) / max(x1 - x0, 1e-6)
        _, ax = plt.subplots(figsize=(9, max(3.0, 9 * aspect) + 0.6), dpi=110)
    x0, y0, x1, y1 = scene.extent
    ax.imshow(scene_image(scene), origin="lower", extent=(x0, x1, y0, y1), interpolation="nearest")
    for d in scene.doors:
        ax.plot([d.p0[0], d.p1[0]], [d.p0[1], d.p1[1]], color="#c0392b", lw=3, solid_capstyle="butt", zorder=3)
    if show_objects:
        for o in scene.objects:
            ox, oy, _ = o.position
            sx, sy, _ = o.size
            ax.add_patch(
                Rectangle(
                    (ox - sx / 2, oy - sy / 2), sx, sy, facecolor=np.asarray(o.color) / 255.0,
                    edgecolor="black", lw=0.4, alpha=0.9, zorder=4,
                )
            )
    g = scene.navgraph
    if show_graph and g is not None and len(g):
        e = g.edge_list()
        e = e[e[:, 0] < e[:, 1]]
        p = g.positions
        segs = np.stack([p[e[:, 0], :2], p[e[:, 1], :2]], axis=1)
        from matplotlib.collections import LineCollection

        ax.add_collection(LineCollection(segs, colors="#2c3e50", linewidths=0.5, alpha=0.35, zorder=5))
        ax.scatter(p[:, 0], p[:, 1], s=6, c="#2c3e50", alpha=0.6, zorder=6)
    if reference is not None and len(reference):
        r = np.asarray(reference, dtype=float)
        ax.plot(r[:, 0], r[:, 1], ls="--", color="#27ae60", lw=2, zorder=7, label="reference")
    if trajectory is not None and len(trajectory):
        t = np.asarray(trajectory, dtype=float)
        ax.plot(t[:, 0], t[:, 1], color="#2980b9", lw=2, zorder=8, label="agent")
        ax.scatter([t[0, 0]], [t[0, 1]], marker="o", s=50, c="#2980b9", edgecolors="white", zorder=9)
        ax.scatter([t[-1, 0]], [t[-1, 1]], marker="s", s=50, c="#2980b9", edgecolors="white", zorder=9)
    if goal is not None:
        ax.scatter([goal[0]], [goal[1]], marker="*", s=180, c="#f1c40f", edgecolors="black", zorder=10, label="goal")
    if show_labels:
        for room in scene.rooms:
            cx, cy = room.center
            ax.text(cx, cy, room.type, ha="center", va="center", fontsize=7, zorder=11,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))
    if trajectory is not None or reference is not None or goal is not None:
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title if title is not None else f"{scene.id}: {len(scene.rooms)} rooms, {len(scene.objects)} objects", fontsize=9)
    return ax


def save_topdown(scene: Scene, path: str | PathLike[str], **kwargs: Any) -> Path:
    """Draw the top-down map of ``scene`` (see :func:`plot_topdown`) and write it to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    ax = plot_topdown(scene, **kwargs)
    fig = ax.figure
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    return p
