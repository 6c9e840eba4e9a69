"""Frames for the environments' ``render()``: a top-down map drawn with numpy and Pillow.

:class:`TopDownMap` draws, on a fixed ``size x size`` RGB canvas: the scene's grid (rooms
coloured by type as in :func:`lingonav.world.topdown.scene_image`, walls dark, furniture
shaded), the navigation graph (graph tasks), the episode's goal (target rooms tinted, goal
viewpoints and the goal point as stars, the target object's footprint outlined), the
reference route (green), the walk so far (blue) and the agent (a red arrowhead along its
heading). Scenes without grids (Matterport3D graphs read from files) get a white canvas
fitted to the graph's viewpoints.

The scene's base image is drawn once per scene and the goal layer once per episode (a few
milliseconds each); a frame then costs one image copy and a few line draws (well under a
millisecond at 256 x 256). No Matplotlib figure is made: the colours come from the same
palette as the Matplotlib maps, the drawing is Pillow's.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from lingonav.tasks.episode import Episode
from lingonav.world.scene import Scene

#: Side of the top-down frames, pixels.
TOPDOWN_SIZE = 256

_AGENT = (214, 39, 40)
_WALK = (31, 119, 180)
_ROUTE = (44, 160, 44)
_GOAL = (255, 200, 0)
_GRAPH = (90, 100, 110)
_TARGET_TINT = np.array([1.0, 0.85, 0.2])


class TopDownMap:
    """Top-down frames of the scenes of one environment (see the module docstring).

    Args:
        scenes: the scenes, by id.
        task: the task's name; its registry entry's ``reference_route(scene, episode) ->
            (points, goal)`` (:attr:`lingonav.tasks.registry.TaskSpec.reference_route`) gives
            the route and goal point drawn (looked up when drawn, so that the map pickles).
        show_graph: draw the navigation graph's edges and viewpoints.
        size: side of the square frames, pixels.
    """

    #: Episodes whose goal layer is kept (an LRU cache; one layer is ``size * size * 3`` bytes).
    CACHE_EPISODES = 32

    def __init__(
        self,
        scenes: dict[str, Scene],
        task: str,
        *,
        show_graph: bool = False,
        size: int = TOPDOWN_SIZE,
    ) -> None:
        self.scenes = scenes
        self.task = task
        self.show_graph = bool(show_graph)
        self.size = int(size)
        self._frames: dict[str, tuple[np.ndarray, tuple[float, float, float, float]]] = {}
        self._goal_layers: OrderedDict[tuple[str, str], np.ndarray] = OrderedDict()

    @property
    def reference_route(self) -> Callable[[Scene, Episode], Any] | None:
        """The task's reference-route function (from the task registry)."""
        from lingonav.tasks.registry import get_task

        return get_task(self.task).reference_route

    def blank(self) -> np.ndarray:
        """A white frame (what an environment with no episode loaded yet shows)."""
        return np.full((self.size, self.size, 3), 255, dtype=np.uint8)

    # --- coordinates ------------------------------------------------------------------
    def to_pixels(self, scene: Scene, xy: np.ndarray) -> np.ndarray:
        """``(N, 2)`` world ``(x, y)`` points -> ``(N, 2)`` pixel ``(col, row)`` of this scene's frames."""
        s, x0, y1, pad_x, pad_y = self._fit(scene)
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.stack([pad_x + (p[:, 0] - x0) * s, pad_y + (y1 - p[:, 1]) * s], axis=1)

    def _fit(self, scene: Scene) -> tuple[float, float, float, float, float]:
        """``(s, x0, y1, pad_x, pad_y)``: pixel ``(col, row) = (pad_x + (x - x0) s, pad_y + (y1 - y) s)``."""
        x0, y0, x1, y1 = _world_extent(scene)
        w, h = max(x1 - x0, 1e-6), max(y1 - y0, 1e-6)
        margin = 4.0
        s = (self.size - 2 * margin) / max(w, h)
        return s, x0, y1, (self.size - w * s) / 2, (self.size - h * s) / 2

    # --- layers -----------------------------------------------------------------------
    def _grid_image(self, scene: Scene, tint_rooms: list[int]) -> np.ndarray | None:
        """The scene's grid as a float RGB image, rows top-down (north up); ``None`` without a grid."""
        if scene.occupancy.size == 0:
            return None
        from lingonav.world.topdown import scene_image

        key = "envs_topdown_grid"
        img = scene.cache.get(key)
        if img is None:
            img = scene.cache[key] = scene_image(scene)
        if tint_rooms:
            img = img.copy()
            inside = np.isin(scene.room_ids, tint_rooms)
            img[inside] = 0.55 * img[inside] + 0.45 * _TARGET_TINT
        return img[::-1]

    def _draw_grid(self, scene: Scene, tint_rooms: list[int]) -> Any:
        from PIL import Image

        canvas = Image.new("RGB", (self.size, self.size), (255, 255, 255))
        grid = self._grid_image(scene, tint_rooms)
        if grid is not None:
            s = self._fit(scene)[0]
            h, w = grid.shape[:2]
            pw, ph = max(1, round(w * scene.resolution * s)), max(1, round(h * scene.resolution * s))
            tile = Image.fromarray((np.clip(grid, 0, 1) * 255).astype(np.uint8)).resize((pw, ph), Image.NEAREST)
            gx0, _, _, gy1 = scene.extent  # the grid's north-west corner is the tile's top left
            ox, oy = self.to_pixels(scene, np.array([[gx0, gy1]]))[0]
            canvas.paste(tile, (round(float(ox)), round(float(oy))))
        if self.show_graph and scene.navgraph is not None and len(scene.navgraph):
            from PIL import ImageDraw

            g = scene.navgraph
            draw = ImageDraw.Draw(canvas)
            p = self.to_pixels(scene, g.positions[:, :2])
            e = g.edge_list()
            for i, j in e[e[:, 0] < e[:, 1]].tolist():
                draw.line([tuple(p[i]), tuple(p[j])], fill=_GRAPH, width=1)
            for x, y in p.tolist():
                draw.ellipse([x - 1.5, y - 1.5, x + 1.5, y + 1.5], fill=_GRAPH)
        return canvas

    def _base(self, scene: Scene) -> tuple[np.ndarray, Any]:
        if scene.id not in self._frames:
            self._frames[scene.id] = (np.asarray(self._draw_grid(scene, [])), self._fit(scene))
        return self._frames[scene.id]

    def goal_layer(self, scene: Scene, episode: Episode) -> np.ndarray:
        """The scene with ``episode``'s goal and reference route drawn (cached per episode)."""
        key = (scene.id, episode.episode_id)
        layer = self._goal_layers.get(key)
        if layer is not None:
            self._goal_layers.move_to_end(key)
            return layer
        from PIL import ImageDraw

        # Goals are read from the episode's fields, whatever its task: target rooms (a region
        # goal), goal viewpoints, a target object, and the reference route's goal point.
        rooms = [int(r) for r in getattr(episode, "target_rooms", None) or []]
        if not rooms and isinstance(getattr(episode, "target_room", None), int) and episode.target_room >= 0:  # type: ignore[attr-defined]
            rooms = [int(episode.target_room)]  # type: ignore[attr-defined]
        canvas = self._draw_grid(scene, rooms) if rooms else _image(self._base(scene)[0])
        draw = ImageDraw.Draw(canvas)
        goal_point = None
        route = self.reference_route
        if route is not None:
            points, goal_point = route(scene, episode)
            pts = self.to_pixels(scene, np.asarray(points, dtype=float)[:, :2])
            if len(pts) > 1:
                draw.line([tuple(q) for q in pts.tolist()], fill=_ROUTE, width=2)
        target = getattr(episode, "target_object", None)
        if isinstance(target, int) and target >= 0:
            for o in scene.objects:
                if o.id == target:
                    (x, y, _), (sx, sy, _) = o.position, o.size
                    a, b = self.to_pixels(scene, np.array([[x - sx / 2, y + sy / 2], [x + sx / 2, y - sy / 2]]))
                    draw.rectangle([a[0], a[1], b[0], b[1]], outline=_AGENT, width=2)
        goal_nodes = getattr(episode, "goal_nodes", None)
        g = scene.navgraph
        if goal_nodes is not None and g is not None:
            # Goal viewpoints are the goal; an empty list (an absent object) has none to draw.
            for x, y in self.to_pixels(scene, g.positions[[g.index(n) for n in goal_nodes], :2]).tolist():
                _star(draw, x, y, 5.0)
        elif goal_point is not None:
            (x, y), = self.to_pixels(scene, np.asarray([goal_point], dtype=float)).tolist()
            _star(draw, x, y, 7.0)
        layer = np.asarray(canvas)
        self._goal_layers[key] = layer
        if len(self._goal_layers) > self.CACHE_EPISODES:
            self._goal_layers.popitem(last=False)
        return layer

    def frame(self, scene: Scene, episode: Episode, walk: np.ndarray, heading: float) -> np.ndarray:
        """A ``(size, size, 3)`` uint8 frame: ``episode``'s goal layer, the ``(N, 2)`` world
        points ``walk`` (start first, the agent's position last) and the agent facing
        ``heading`` (radians clockwise from north)."""
        from PIL import ImageDraw

        canvas = _image(self.goal_layer(scene, episode))
        draw = ImageDraw.Draw(canvas)
        pts = self.to_pixels(scene, walk)
        if len(pts) > 1:
            draw.line([tuple(q) for q in pts.tolist()], fill=_WALK, width=2)
        x, y = pts[0]
        draw.ellipse([x - 3, y - 3, x + 3, y + 3], outline=_WALK, width=2)
        x, y = pts[-1]
        r = max(5.0, 0.25 * self._fit(scene)[0])  # at least 5 px, else a 0.25 m arrowhead
        f = np.array([np.sin(heading), -np.cos(heading)])  # forward in pixel axes (rows grow southward)
        side = np.array([-f[1], f[0]])
        tip, left, right = (x, y) + r * f, (x, y) - 0.6 * r * f + 0.6 * r * side, (x, y) - 0.6 * r * f - 0.6 * r * side
        draw.polygon([tuple(tip), tuple(left), tuple(right)], fill=_AGENT, outline=(0, 0, 0))
        return np.asarray(canvas).copy()


def _image(array: np.ndarray) -> Any:
    from PIL import Image

    return Image.fromarray(np.ascontiguousarray(array))


def _star(draw: Any, x: float, y: float, r: float) -> None:
    a = np.pi / 2 + np.arange(10) * np.pi / 5
    rad = np.where(np.arange(10) % 2 == 0, r, 0.45 * r)
    draw.polygon(list(zip((x + rad * np.cos(a)).tolist(), (y - rad * np.sin(a)).tolist())), fill=_GOAL, outline=(0, 0, 0))


def _world_extent(scene: Scene) -> tuple[float, float, float, float]:
    """The area a frame shows: the grids' extent, or the viewpoints' bounding box plus 1 m."""
    if scene.occupancy.size:
        return scene.extent
    g = scene.navgraph
    if g is None or not len(g):
        return (0.0, 0.0, 1.0, 1.0)
    lo, hi = g.positions[:, :2].min(axis=0) - 1.0, g.positions[:, :2].max(axis=0) + 1.0
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
