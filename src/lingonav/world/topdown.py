"""Top-down maps of a Scene: rooms coloured and labelled by type, doors, objects, the
navigation graph, and optional trajectories.

Two ways to draw the same content: :func:`plot_topdown` / :func:`save_topdown` on a
Matplotlib axes (to compose with other panels), and :func:`topdown_image` /
:func:`save_topdown_image`, an image drawn straight from the scene's arrays with Pillow, about
ten times faster per map and with no Matplotlib import (what the demo writes).
:func:`scene_image` and :func:`room_type_colors` are shared by both and by the environments'
``render()`` and the report's browser."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.world.scene import OBJECT, OUTSIDE, WALL, Scene
from lingonav.world.vocab import ROOM_TYPES


#: The room palette: ColorBrewer's Pastel1, Pastel2 and Set3, in that order (the colours of
#: Matplotlib's colormaps of those names, written out so that a map needs no Matplotlib import).
ROOM_PALETTE_HEX = (
    "#fbb4ae", "#b3cde3", "#ccebc5", "#decbe4", "#fed9a6", "#ffffcc", "#e5d8bd", "#fddaec", "#f2f2f2",
    "#b3e2cd", "#fdcdac", "#cbd5e8", "#f4cae4", "#e6f5c9", "#fff2ae", "#f1e2cc", "#cccccc",
    "#8dd3c7", "#ffffb3", "#bebada", "#fb8072", "#80b1d3", "#fdb462", "#b3de69", "#fccde5", "#d9d9d9",
    "#bc80bd", "#ccebc5", "#ffed6f",
)


def _hex_rgb(h: str) -> tuple[int, int, int]:
    return int(h[1:3], 16), int(h[3:5], 16), int(h[5:7], 16)


def room_type_colors() -> dict[str, tuple[float, float, float]]:
    """A fixed, light colour per room type (the same in every map): :data:`ROOM_PALETTE_HEX` in
    order of :data:`lingonav.world.vocab.ROOM_TYPES`, as ``(r, g, b)`` floats in ``[0, 1]``."""
    palette = [tuple(v / 255.0 for v in _hex_rgb(h)) for h in ROOM_PALETTE_HEX]
    return {t: palette[i % len(palette)] for i, t in enumerate(ROOM_TYPES)}  # type: ignore[misc]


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


# --- top-down maps drawn straight from the arrays (Pillow; no Matplotlib figure) ------------

#: Pixels of the longer side of a map's grid in :func:`topdown_image` (before the margins).
TOPDOWN_PIXELS = 820
_SUPERSAMPLE = 2  # drawn at twice the size and box-filtered down: smooth diagonals and text
_MARGIN = (48, 30, 14, 56)  # left, top, right, bottom, final pixels: tick labels, title, legend
_DOOR = (192, 57, 43)
_EDGE = (44, 62, 80)
_REFERENCE = (39, 174, 96)
_AGENT = (41, 128, 185)
_GOAL = (241, 196, 15)
_INK = (30, 30, 30)


def _font(size: int) -> Any:
    from PIL import ImageFont

    key = ("font", size)
    f = _FONTS.get(key)
    if f is None:
        f = _FONTS[key] = ImageFont.load_default(size=size)
    return f


_FONTS: dict[Any, Any] = {}


class _MapGeometry:
    """World metres to pixels of one scene's supersampled map: ``col = ox + (x - x0) s``,
    ``row = oy + (y1 - y) s`` (north up)."""

    def __init__(self, scene: Scene, pixels: int) -> None:
        ss = _SUPERSAMPLE
        if scene.occupancy.size:
            self.x0, self.y0, self.x1, self.y1 = (float(v) for v in scene.extent)
            h, w = scene.shape
            per_cell = pixels / max(h, w)
            per_cell = float(max(1, round(per_cell))) if per_cell >= 1 else per_cell  # whole pixels per cell
            self.s = per_cell / scene.resolution * ss
        else:  # a graph without grids (e.g. Matterport3D): fit the viewpoints, 1 m around them
            g = scene.navgraph
            p = g.positions[:, :2] if g is not None and len(g) else np.zeros((1, 2))
            self.x0, self.y0 = (float(v) - 1.0 for v in p.min(axis=0))
            self.x1, self.y1 = (float(v) + 1.0 for v in p.max(axis=0))
            self.s = pixels / max(self.x1 - self.x0, self.y1 - self.y0, 1e-6) * ss
        self.ox, self.oy = _MARGIN[0] * ss, _MARGIN[1] * ss
        self.map_w = max(1, round((self.x1 - self.x0) * self.s))
        self.map_h = max(1, round((self.y1 - self.y0) * self.s))
        self.width = self.ox + self.map_w + _MARGIN[2] * ss
        self.height = self.oy + self.map_h + _MARGIN[3] * ss

    def px(self, xy: Any) -> np.ndarray:
        """``(N, 2)`` world points -> ``(N, 2)`` float pixel ``(col, row)``."""
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.stack([self.ox + (p[:, 0] - self.x0) * self.s, self.oy + (self.y1 - p[:, 1]) * self.s], axis=1)


def _tick_step(span: float) -> float:
    for step in (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0):
        if span / step <= 8:
            return step
    return 1000.0


def _tick_label(v: float) -> str:
    return f"{v:g}"


def _draw_axes(img: Any, geo: _MapGeometry) -> None:
    """Frame, ticks and tick labels in metres along the left and bottom edges, and axis names."""
    from PIL import Image, ImageDraw

    ss = _SUPERSAMPLE
    d = ImageDraw.Draw(img)
    font = _font(11 * ss)
    left, top, right, bottom = geo.ox, geo.oy, geo.ox + geo.map_w, geo.oy + geo.map_h
    d.rectangle([left - ss, top - ss, right + ss - 1, bottom + ss - 1], outline=_INK, width=ss)
    step = _tick_step(max(geo.x1 - geo.x0, geo.y1 - geo.y0))
    for v in np.arange(np.ceil(geo.x0 / step) * step, geo.x1 + 1e-9, step):
        c = geo.px([[v, geo.y0]])[0, 0]
        d.line([(c, bottom + ss), (c, bottom + 5 * ss)], fill=_INK, width=ss)
        d.text((c, bottom + 7 * ss), _tick_label(v), fill=_INK, font=font, anchor="mt")
    for v in np.arange(np.ceil(geo.y0 / step) * step, geo.y1 + 1e-9, step):
        r = geo.px([[geo.x0, v]])[0, 1]
        d.line([(left - 5 * ss, r), (left - ss, r)], fill=_INK, width=ss)
        d.text((left - 7 * ss, r), _tick_label(v), fill=_INK, font=font, anchor="rm")
    d.text(((left + right) / 2, bottom + 22 * ss), "x (m)", fill=_INK, font=font, anchor="mt")
    label = Image.new("L", (40 * ss, 14 * ss), 0)
    ImageDraw.Draw(label).text((20 * ss, 7 * ss), "y (m)", fill=255, font=font, anchor="mm")
    label = label.transpose(Image.Transpose.ROTATE_90)
    pos = (max(0, left - 46 * ss), round((top + bottom) / 2 - label.height / 2))
    img.paste(Image.new("RGB", label.size, _INK), pos, label)


def _scene_layers(scene: Scene, geo: _MapGeometry, show_graph: bool, show_objects: bool, show_labels: bool) -> tuple[Any, list[tuple[Any, tuple[int, int]]]]:
    """The supersampled base map of ``scene`` (grid, doors, objects, graph, axes) and the room
    label patches drawn over the paths; cached on the scene."""
    from PIL import Image, ImageDraw

    key = ("topdown_image", geo.s, show_graph, show_objects, show_labels)
    hit = scene.cache.get(key)
    if hit is not None:
        return hit
    ss = _SUPERSAMPLE
    img = Image.new("RGB", (geo.width, geo.height), (255, 255, 255))
    if scene.occupancy.size:
        grid = (np.clip(scene_image(scene), 0.0, 1.0) * 255).astype(np.uint8)[::-1]  # row 0 = north
        tile = Image.fromarray(np.ascontiguousarray(grid)).resize((geo.map_w, geo.map_h), Image.Resampling.NEAREST)
        img.paste(tile, (geo.ox, geo.oy))
    d = ImageDraw.Draw(img)
    for door in scene.doors:
        a, b = geo.px([door.p0, door.p1])
        d.line([tuple(a), tuple(b)], fill=_DOOR, width=4 * ss)
    if show_objects:
        for o in scene.objects:
            (x, y, _), (sx, sy, _) = o.position, o.size
            a, b = geo.px([[x - sx / 2, y + sy / 2], [x + sx / 2, y - sy / 2]])
            d.rectangle([a[0], a[1], b[0], b[1]], fill=tuple(int(v) for v in o.color), outline=(0, 0, 0), width=1)
    g = scene.navgraph
    if show_graph and g is not None and len(g):
        over = Image.new("RGBA", img.size, (0, 0, 0, 0))
        od = ImageDraw.Draw(over)
        p = geo.px(g.positions[:, :2])
        e = g.edge_list()
        for i, j in e[e[:, 0] < e[:, 1]].tolist():
            od.line([tuple(p[i]), tuple(p[j])], fill=(*_EDGE, 90), width=ss)
        r = 2.0 * ss
        for x, y in p.tolist():
            od.ellipse([x - r, y - r, x + r, y + r], fill=(*_EDGE, 160))
        img = Image.alpha_composite(img.convert("RGBA"), over).convert("RGB")
    _draw_axes(img, geo)
    labels: list[tuple[Any, tuple[int, int]]] = []
    if show_labels:
        font = _font(10 * ss)
        for room in scene.rooms:
            box = font.getbbox(room.type)
            w, h = box[2] - box[0] + 6 * ss, box[3] - box[1] + 4 * ss
            patch = Image.new("RGBA", (w, h), (0, 0, 0, 0))
            pd = ImageDraw.Draw(patch)
            pd.rounded_rectangle([0, 0, w - 1, h - 1], radius=2 * ss, fill=(255, 255, 255, 180))
            pd.text((w / 2, h / 2), room.type, fill=(*_INK, 255), font=font, anchor="mm")
            (cx, cy), = geo.px([room.center]).tolist()
            labels.append((patch, (round(cx - w / 2), round(cy - h / 2))))
    scene.cache[key] = (img, labels)
    return img, labels


def _dashes(points: np.ndarray, on: float, off: float) -> list[list[tuple[float, float]]]:
    """The ``on``-pixel dashes (``off`` pixels apart) along a polyline, as short polylines."""
    out: list[list[tuple[float, float]]] = []
    period, pos = on + off, 0.0  # pos: arclength into the current period
    cur: list[tuple[float, float]] = []
    for a, b in itertools.pairwise(points):
        seg = float(np.hypot(*(b - a)))
        t = 0.0
        while t < seg:
            in_on = pos < on
            step = min(seg - t, (on - pos) if in_on else (period - pos))
            if in_on:
                p0 = a + (b - a) * (t / seg)
                p1 = a + (b - a) * ((t + step) / seg)
                if not cur:
                    cur.append((float(p0[0]), float(p0[1])))
                cur.append((float(p1[0]), float(p1[1])))
            t += step
            pos += step
            if in_on and pos >= on - 1e-9 and cur:
                out.append(cur)
                cur = []
            if pos >= period - 1e-9:
                pos = 0.0
    if len(cur) > 1:
        out.append(cur)
    return out


def _star(draw: Any, x: float, y: float, r: float, fill: tuple[int, int, int], outline: tuple[int, int, int], width: int) -> None:
    ang = np.pi / 2 + np.arange(10) * np.pi / 5
    rad = np.where(np.arange(10) % 2 == 0, r, 0.42 * r)
    draw.polygon([(x + float(q) * np.cos(t), y - float(q) * np.sin(t)) for q, t in zip(rad, ang)], fill=fill, outline=outline, width=width)


def _legend(draw: Any, x: float, y: float, entries: list[str]) -> None:
    """One row of legend entries (``"agent"``, ``"reference"``, ``"goal"``) starting at ``(x, y)``."""
    ss = _SUPERSAMPLE
    font = _font(11 * ss)
    for name in entries:
        if name == "agent":
            draw.line([(x, y), (x + 22 * ss, y)], fill=_AGENT, width=3 * ss)
            sample = 22 * ss
        elif name == "reference":
            for dash in _dashes(np.array([[x, y], [x + 22 * ss, y]]), 6 * ss, 3 * ss):
                draw.line(dash, fill=_REFERENCE, width=3 * ss)
            sample = 22 * ss
        else:
            _star(draw, x + 7 * ss, y, 8 * ss, _GOAL, (0, 0, 0), ss)
            sample = 14 * ss
        draw.text((x + sample + 5 * ss, y), name, fill=_INK, font=font, anchor="lm")
        x += sample + 5 * ss + font.getlength(name) + 16 * ss


def topdown_image(
    scene: Scene,
    *,
    trajectory: Sequence[Sequence[float]] | np.ndarray | None = None,
    reference: Sequence[Sequence[float]] | np.ndarray | None = None,
    goal: Sequence[float] | None = None,
    show_graph: bool = True,
    show_objects: bool = True,
    show_labels: bool = True,
    title: str | None = None,
    pixels: int = TOPDOWN_PIXELS,
) -> np.ndarray:
    """The top-down map of :func:`plot_topdown` as an ``(H, W, 3)`` ``uint8`` image, drawn
    straight from the scene's arrays with Pillow (no Matplotlib figure, no layout pass).

    The same content as :func:`plot_topdown`: rooms coloured by type (:func:`scene_image`),
    doors red, objects in their colours, the navigation graph (``show_graph``), the
    reference path (green, dashed), the agent's path (blue; start a circle, end a square),
    the goal (a yellow star), room labels, axes in metres, a title and a legend below the
    map. The grid's longer side is about ``pixels`` pixels, each cell a whole number of
    pixels. The scene's layers (grid, doors, objects, graph, axes, labels) are drawn once
    per scene and kept in ``scene.cache``, so further maps of a scene cost only their paths.
    """
    from PIL import ImageDraw

    ss = _SUPERSAMPLE
    geo = _MapGeometry(scene, int(pixels))
    base, labels = _scene_layers(scene, geo, bool(show_graph), bool(show_objects), bool(show_labels))
    img = base.copy()
    d = ImageDraw.Draw(img)
    if reference is not None and len(reference):
        r = geo.px(np.asarray(reference, dtype=float)[:, :2])
        for dash in _dashes(r, 7 * ss, 4 * ss):
            d.line(dash, fill=_REFERENCE, width=3 * ss, joint="curve")
    if trajectory is not None and len(trajectory):
        t = geo.px(np.asarray(trajectory, dtype=float)[:, :2])
        if len(t) > 1:
            d.line([tuple(q) for q in t.tolist()], fill=_AGENT, width=3 * ss, joint="curve")
        (sx, sy), (ex, ey) = t[0].tolist(), t[-1].tolist()
        rad = 5 * ss
        d.ellipse([sx - rad, sy - rad, sx + rad, sy + rad], fill=_AGENT, outline=(255, 255, 255), width=ss)
        d.rectangle([ex - rad, ey - rad, ex + rad, ey + rad], fill=_AGENT, outline=(255, 255, 255), width=ss)
    if goal is not None:
        (gx, gy), = geo.px([goal[:2]]).tolist()
        _star(d, gx, gy, 11 * ss, _GOAL, (0, 0, 0), ss)
    for patch, pos in labels:
        img.paste(patch, pos, patch)
    heading = title if title is not None else f"{scene.id}: {len(scene.rooms)} rooms, {len(scene.objects)} objects"
    d.text((geo.ox + geo.map_w / 2, geo.oy / 2), heading, fill=_INK, font=_font(13 * ss), anchor="mm")
    entries = [name for name, v in (("agent", trajectory), ("reference", reference), ("goal", goal))
               if v is not None and (name == "goal" or len(v))]
    if entries:
        _legend(d, geo.ox, geo.height - 12 * ss, entries)
    return np.asarray(img.reduce(ss))


def topdown_pixels(scene: Scene, xy: Sequence[Sequence[float]] | np.ndarray, pixels: int = TOPDOWN_PIXELS) -> np.ndarray:
    """Where world ``(x, y)`` points fall in :func:`topdown_image` of ``scene`` (same ``pixels``):
    ``(N, 2)`` float ``(col, row)`` of the returned image."""
    return _MapGeometry(scene, int(pixels)).px(xy) / _SUPERSAMPLE


def save_topdown_image(scene: Scene, path: str | PathLike[str], **kwargs: Any) -> Path:
    """Draw the map of :func:`topdown_image` (same keyword arguments) and write it to ``path`` (PNG).

    The fast path for many maps (the demo's); :func:`save_topdown` draws the same content
    with Matplotlib."""
    from PIL import Image

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    # zlib level 1: the maps are flat colours; level 6 makes files ~25% smaller at ~2x the time.
    Image.fromarray(topdown_image(scene, **kwargs)).save(p, format="PNG", compress_level=1)
    return p
