"""Which objects each viewpoint sees: the ground-truth annotation that object-goal tasks use.

A viewpoint *sees* an object within ``max_distance`` when the straight segment from the
viewpoint to the nearest point of the object's footprint stays clear of walls (other objects
do not block: boxes are lower than the camera). This mirrors REVERIE's annotation of the
objects visible from each viewpoint, with REVERIE's 3 m success radius as the default.

Scenes built from real scans have no grids to test lines of sight on; they carry the
annotation itself instead, in ``scene.meta[VISIBLE_OBJECTS_KEY]`` (see
:func:`annotated_visibility`; :mod:`lingonav.datasets.formats.reverie_navnf` writes it from
REVERIE's box files), and :func:`object_visibility` uses it in place of the geometric test.
"""

from __future__ import annotations

import numpy as np

from lingonav.world.scene import OUTSIDE, WALL, Scene


def nearest_point_on_boxes(points: np.ndarray, centers: np.ndarray, half: np.ndarray) -> np.ndarray:
    """``(N, M, 2)``: for each 2-D point, the nearest point of each axis-aligned box footprint."""
    p = points[:, None, :]
    return np.clip(p, centers[None, :, :] - half[None, :, :], centers[None, :, :] + half[None, :, :])


def segment_clear(scene: Scene, a: np.ndarray, b: np.ndarray, step: float | None = None) -> np.ndarray:
    """For segments ``a[k] -> b[k]`` (``(K, 2)`` arrays), whether no sample along them is a wall."""
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    if len(a) == 0:
        return np.zeros(0, dtype=bool)
    step = step or scene.resolution / 2
    length = np.hypot(*(b - a).T)
    n = int(np.ceil(length.max() / step)) + 1
    t = np.linspace(0.0, 1.0, max(n, 2))
    pts = a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]
    r, c = scene.world_to_cell(pts[..., 0], pts[..., 1])
    inside = scene.in_bounds(r, c)
    occ = np.full(r.shape, WALL, dtype=np.uint8)
    occ[inside] = scene.occupancy[r[inside], c[inside]]
    # The last sample lies on the object's footprint edge, which may touch a wall cell (a
    # picture on the wall): ignore it.
    blocked = (occ[:, :-1] == WALL) | (occ[:, :-1] == OUTSIDE)
    return ~blocked.any(axis=1)


#: ``scene.meta`` key of a visibility annotation:
#: ``{"max_distance": 3.0, "source": "...", "viewpoints": {viewpoint id: [object ids]}}``.
VISIBLE_OBJECTS_KEY = "visible_objects"


def annotated_visibility(scene: Scene) -> tuple[np.ndarray, float] | None:
    """The ``(N_viewpoints, N_objects)`` mask of ``scene.meta[VISIBLE_OBJECTS_KEY]`` and its radius, or None.

    Viewpoints and object ids the annotation names but the scene lacks are ignored;
    viewpoints it does not list see nothing.
    """
    ann = scene.meta.get(VISIBLE_OBJECTS_KEY)
    g = scene.navgraph
    if not isinstance(ann, dict) or g is None:
        return None
    col = {o.id: k for k, o in enumerate(scene.objects)}
    mask = np.zeros((len(g), len(scene.objects)), dtype=bool)
    for vp, ids in dict(ann.get("viewpoints", {})).items():
        if vp in g:
            cols = [col[int(i)] for i in ids if int(i) in col]
            mask[g.index(vp), cols] = True
    return mask, float(ann.get("max_distance", 3.0))


def object_visibility(scene: Scene, max_distance: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """``(visible, distance)``: ``(N_viewpoints, N_objects)`` bool and float arrays (cached).

    ``distance`` is the horizontal distance from the viewpoint to the nearest point of the
    object's footprint; ``visible`` is ``distance <= max_distance`` with a clear line of sight.
    A scene with an annotation (:func:`annotated_visibility`) takes ``visible`` from it
    instead: the annotated mask, further cut to ``distance <= max_distance`` only when
    ``max_distance`` is below the annotation's own radius.
    """
    key = ("object_visibility", float(max_distance))
    if key in scene.cache:
        return scene.cache[key]
    g = scene.navgraph
    if g is None:
        raise ValueError(f"scene {scene.id!r} has no navigation graph")
    vp = g.positions[:, :2]
    if not scene.objects:
        out = (np.zeros((len(vp), 0), dtype=bool), np.zeros((len(vp), 0)))
        scene.cache[key] = out
        return out
    centers = np.array([o.position[:2] for o in scene.objects], dtype=float)
    half = np.array([o.size[:2] for o in scene.objects], dtype=float) / 2
    near = nearest_point_on_boxes(vp, centers, half)
    dist = np.linalg.norm(near - vp[:, None, :], axis=2)
    ann = annotated_visibility(scene)
    if ann is not None:
        visible, radius = ann
        if max_distance < radius:
            visible = visible & (dist <= max_distance)
        scene.cache[key] = (visible, dist)
        return visible, dist
    visible = np.zeros(dist.shape, dtype=bool)
    cand = np.argwhere(dist <= max_distance)
    if len(cand):
        ok = segment_clear(scene, vp[cand[:, 0]], near[cand[:, 0], cand[:, 1]])
        visible[cand[ok, 0], cand[ok, 1]] = True
    scene.cache[key] = (visible, dist)
    return visible, dist
