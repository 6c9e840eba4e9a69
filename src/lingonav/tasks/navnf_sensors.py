"""The sensors of the NAV-NF task: what a NAV-NF agent observes, with measured error models.

A NAV-NF agent is a function of these observations (:meth:`NavNFSensors.observe`, called by
:meth:`lingonav.tasks.navnf.NavNFTaskBatch.observe`); nothing else of the batch reaches it.
Per slot:

* **instruction** (``instruction``, a string), the **viewpoint** it stands on
  (``viewpoint``: the node index, ``viewpoint_id``: its id) and its **candidates**
  (``candidate_node`` / ``candidate_id``, ``candidate_heading`` radians from the agent's
  heading, clockwise positive, ``candidate_distance`` metres, ``candidate_mask``), so an agent
  can build a map of the viewpoints it has seen and the edges between them;
  ``active`` says which slots run an episode.
* **free space** (``candidate_free``, metres, FREE): read from a depth image toward each
  candidate (a tall, narrow, level view): going up the image's centre column from the bottom
  row, each floor pixel ``r`` lies at ground distance ``D_r = h / tan(angle below the horizon)``;
  the free distance is the farthest ``D_r`` reached while the depth still equals ``D_r`` (floor,
  not an obstacle). Depth only: no semantic channel, so it does not stop at a door (the room
  recogniser says which room a candidate shows).
* **object detections** (``detection_name``, ``_score``, ``_depth``, ``_heading`` (radians from
  the agent's heading), ``_mask``; at most :attr:`AgentDetectorConfig.max_detections`, highest
  score first) from :class:`AgentDetector` on the panorama at the agent's viewpoint: a separate,
  imperfect model, *not* the verifier's detector (:mod:`lingonav.language.verifier`), see below.
* **room recognition** (``room_probs`` ``(T,)`` and ``room_type`` for the viewpoint,
  ``candidate_room_probs`` ``(K, T)`` and ``candidate_room_type`` for what the view toward each
  candidate shows at the candidate's distance) from :class:`RoomRecognizer`, a classifier over
  the agent's rendered views trained on training houses. No ground-truth room label is observed.

The views
---------
At every viewpoint the agent's camera takes a level panorama (:class:`CameraConfig`: 8 views of
64 x 48 pixels, 90 degrees wide, 1.5 m up; RGB, depth and the renderer's object-id channel, which
stands in for the image content a detector network would see). Per view and object the
*evidence* is its pixel fraction ``f``, median depth ``d``, bearing (the column centroid) and
visible share ``v = min(1, f / f_expected)``, with ``f_expected`` the fraction its unoccluded box
(``max(width, depth) x height`` at ``d``) would cover: ``v`` falls with occlusion and truncation.

The agents' detector (:class:`AgentDetector`, :class:`AgentDetectorConfig`)
------------------------------------------------------------------------
Per object, over the views that show it, the best of its base confidence

    c = (1 - exp(-f / f0)) * clip((d_max - d) / (d_max - d_full), 0, 1) * min(1, v / v_full)

(its own ``f0``, ``d_full``, ``d_max`` and occlusion term: a different model from the
verifier's). Then, with a generator seeded by ``(config.seed, CRC32(episode id), viewpoint)``
(so an episode sees the same detections whatever the batching, and a viewpoint seen again in
that episode shows the same ones), per object in index order:

1. **miss**: dropped with probability ``miss_rate + miss_per_metre * max(0, d - 1)``;
2. **score noise**: ``c + N(0, score_noise)``, clipped to [0, 1];
3. **confusion**: with probability ``confusion_within`` the label becomes another name of the
   same mpcat40 category (a dresser for a nightstand), else with probability
   ``confusion_across`` a name of a visually similar category (:data:`SIMILAR_CATEGORIES`: a
   sideboard for a dresser, a bar stool for a dining chair), uniformly among those names;
4. reported when the score reaches ``threshold`` (0.75; the verifier's is 0.7), with its depth
   times ``exp(N(0, depth_noise))`` and its bearing plus ``N(0, bearing_noise)``.

Step 3 is what lets an agent hallucinate: the rewriter keeps whole categories present in the
room out of an infeasible instruction, so only a cross-category confusion can name the
substituted object. The defaults were calibrated with :func:`measure_detector` on 12
generated houses (seeds 7000003-7000014, 662 viewpoints): 19% of the reported names are
absent from the view (false discovery rate), a name absent from a view is reported at 0.7% of
(viewpoint, name) pairs (false-positive rate), and 50% of the objects within 3 m with a clear
line of sight are missed (the verifier's detector: 28%, and never a wrong name); on 16 NAV-NF
houses the substituted object of 4.7% of the infeasible episodes is reported at some viewpoint
of the target room. ``lingonav bench navnf`` measures these on val_unseen and reports them.

The room recogniser (:class:`RoomRecognizer`)
--------------------------------------------
Two small MLPs (PyTorch) over features of the views: for the viewpoint, colour statistics
(albedo mean, standard deviation, a 27-bin histogram) of the near floor, near walls, near
ceiling and object pixels of the panorama (floor / ceiling told from depth alone) and the
detector's noise-free base confidences per mpcat40 category; for a candidate, the same
statistics of the floor around the candidate's position and of what stands behind it in that
direction, the share of nearer walls in that direction, its distance, and the viewpoint's own
features. Trained with cross-entropy on the ground-truth room types of training houses (that is
training-time supervision; the observations hold only the predictions). Its accuracy on
held-out houses is measured (:meth:`RoomRecognizer.accuracy`) and reported by the benchmark.

Candidate views (optional, :class:`CandidateViewConfig`)
-------------------------------------------------------
Only when :attr:`NavNFSensorConfig.candidate_views` is set (an agent that looks at images,
:class:`lingonav.agents.som_vlm.SetOfMarkVLMAgent`, asks for it; no other agent pays for the
renders), the observations also hold (:data:`CANDIDATE_VIEW_KEYS`), per slot and candidate
column ``k``:

* ``candidate_rgb`` ``(K, H, W, 3)`` uint8: a level RGB view from the agent's viewpoint toward
  candidate ``k`` (the renderer, :class:`lingonav.sim.render.Renderer`; zeros for padding);
* ``candidate_point`` ``(K, K, 2)`` float32: the pixel ``(x, y)`` where candidate ``j``'s floor
  point projects in view ``k`` (NaN when it is outside the view's width or behind): camera
  geometry, for drawing marks;
* ``detection_box`` ``(D, K, 4)`` int16: the box ``(x0, y0, x1, y1)``, inclusive pixels, of the
  agents' detection ``i`` (the rows of ``detection_*``) in view ``k``, -1 where that view does not
  show it. A detection's box is the extent of the instance the detector reported; its label and
  score carry the detector's errors (a confused label boxes the real object).

Scenes without geometry (real scans read from connectivity files) cannot be rendered: their
slots report no detections, uniform room probabilities and zero free space, and
``sensors_available`` is False (their candidate views are black, with no boxes).
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from lingonav.errors import OptionError
from lingonav.language.verifier import DetectorConfig, detection_confidence
from lingonav.world.priors import OBJECTS
from lingonav.world.scene import Scene
from lingonav.world.vocab import MPCAT40, MPCAT40_INDEX, ROOM_TYPE_INDEX, ROOM_TYPES

N_TYPES = len(ROOM_TYPES)
N_CATEGORIES = len(MPCAT40)

#: Visually similar mpcat40 categories (the detector's cross-category confusions).
SIMILAR_CATEGORIES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("chair", ("stool", "seating", "sofa")),
    ("stool", ("chair", "seating")),
    ("seating", ("chair", "stool", "sofa")),
    ("sofa", ("chair", "seating", "bed")),
    ("bed", ("sofa", "seating")),
    ("table", ("counter", "chest_of_drawers", "furniture")),
    ("counter", ("table", "cabinet")),
    ("cabinet", ("chest_of_drawers", "shelving", "counter", "furniture", "appliances")),
    ("chest_of_drawers", ("cabinet", "table", "furniture")),
    ("shelving", ("cabinet", "furniture")),
    ("furniture", ("cabinet", "shelving", "chest_of_drawers")),
    ("appliances", ("cabinet", "furniture")),
    ("tv_monitor", ("picture", "board_panel", "mirror")),
    ("picture", ("tv_monitor", "mirror", "board_panel")),
    ("mirror", ("picture", "tv_monitor")),
    ("board_panel", ("picture", "tv_monitor")),
    ("sink", ("bathtub", "toilet", "counter")),
    ("bathtub", ("sink", "shower")),
    ("shower", ("bathtub",)),
    ("toilet", ("sink", "stool")),
    ("towel", ("clothes", "curtain")),
    ("clothes", ("towel", "cushion")),
    ("curtain", ("towel", "blinds")),
    ("cushion", ("clothes", "towel")),
    ("lighting", ("plant", "objects")),
    ("plant", ("lighting",)),
    ("gym_equipment", ("furniture", "seating")),
    ("fireplace", ("cabinet", "furniture")),
)


def category_of(name: str, fallback: str = "objects") -> str:
    """The mpcat40 category of an object name (``fallback`` for names outside the priors)."""
    return OBJECTS[name].category if name in OBJECTS else fallback


@lru_cache(maxsize=1)
def _names_by_category() -> dict[str, tuple[str, ...]]:
    out: dict[str, list[str]] = {}
    for n, o in sorted(OBJECTS.items()):
        out.setdefault(o.category, []).append(n)
    return {k: tuple(v) for k, v in out.items()}


# --- configuration --------------------------------------------------------------------------
@dataclass(frozen=True)
class CameraConfig:
    """The agent's panorama camera (the geometry of the verifier's detector views, so the
    oracle baseline can reproduce the verifier's detector on the same pixels)."""

    n_views: int = 8  # level views, view k facing k * 360 / n_views degrees (absolute)
    width: int = 64
    height: int = 48
    hfov_deg: float = 90.0
    camera_height: float = 1.5  # viewpoints are camera positions 1.5 m above the floor
    far: float = 15.0


@dataclass(frozen=True)
class FreeConfig:
    """The view FREE reads: a tall, narrow, level depth view toward the candidate direction."""

    width: int = 8
    height: int = 64
    hfov_deg: float = 20.0
    camera_height: float = 1.5
    depth_tolerance: float = 0.15  # relative: a floor pixel's depth is D_r within this fraction
    far: float = 15.0


@dataclass(frozen=True)
class AgentDetectorConfig:
    """The agents' detector (module docstring): its confidence model and its error model.

    Every probability is per object and viewpoint visit; ``seed`` is mixed into every
    per-episode generator.
    """

    threshold: float = 0.75  #: reported when the noisy score reaches it (the verifier's is 0.7)
    pixel_scale: float = 0.004  #: f0: pixel fraction giving 1 - 1/e of the size term
    full_distance: float = 2.0  #: d_full, metres: no distance penalty nearer than this
    max_distance: float = 4.5  #: d_max, metres: nothing detected beyond
    occlusion_full: float = 0.3  #: visible share v_full from which occlusion costs nothing
    miss_rate: float = 0.05  #: probability of missing a visible object outright
    miss_per_metre: float = 0.04  #: extra miss probability per metre beyond 1 m
    score_noise: float = 0.08  #: standard deviation of the Gaussian score noise
    depth_noise: float = 0.05  #: standard deviation of the log-normal depth factor
    bearing_noise: float = 0.03  #: radians, standard deviation of the bearing noise
    confusion_within: float = 0.12  #: probability of another name of the same mpcat40 category
    confusion_across: float = 0.10  #: probability of a name of a similar category
    similar_categories: tuple[tuple[str, tuple[str, ...]], ...] = SIMILAR_CATEGORIES
    max_detections: int = 48  #: detections per viewpoint kept (highest score first)
    seed: int = 0

    def __post_init__(self) -> None:
        for f in ("threshold", "miss_rate", "miss_per_metre", "confusion_within", "confusion_across"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise OptionError(f, f"must be in [0, 1], got {v}")
        if self.confusion_within + self.confusion_across > 1.0:
            raise OptionError("confusion_within/confusion_across", "their sum must be at most 1")
        if not 0.0 < self.full_distance < self.max_distance:
            raise OptionError("full_distance/max_distance", "need 0 < full_distance < max_distance")
        if self.max_detections < 1:
            raise OptionError("max_detections", f"must be >= 1, got {self.max_detections}")

    def base_confidence(self, frac: np.ndarray, depth: np.ndarray, visible_share: np.ndarray) -> np.ndarray:
        """The noise-free confidence ``c`` of the module docstring, elementwise."""
        f = np.asarray(frac, dtype=float)
        d = np.asarray(depth, dtype=float)
        size = 1.0 - np.exp(-f / self.pixel_scale)
        near = np.clip((self.max_distance - d) / (self.max_distance - self.full_distance), 0.0, 1.0)
        occl = np.minimum(1.0, np.asarray(visible_share, dtype=float) / self.occlusion_full)
        return size * near * occl


@dataclass(frozen=True)
class RoomRecognizerConfig:
    """Training of :class:`RoomRecognizer` (two MLPs, minibatch Adam, cross-entropy)."""

    hidden: int = 64  #: hidden units of each MLP
    epochs: int = 20  #: passes over the training rows
    batch_size: int = 256
    learning_rate: float = 3e-3
    weight_decay: float = 1e-3
    dropout: float = 0.2
    seed: int = 0
    threads: int = 1  #: torch threads while training (small MLPs)


# --- per-scene views: evidence and features -------------------------------------------------
#: Per-pixel-set colour statistics: albedo mean (3), std (3), 27-bin histogram, log pixel count.
_STAT = 3 + 3 + 27 + 1
_HERE_REGIONS = 4  # near floor, near walls, near ceiling, objects
#: The room features read every other row and column of the views.
_FEATURE_STRIDE = 2
HERE_FEATURES = _HERE_REGIONS * _STAT + N_CATEGORIES
EDGE_FEATURES = 2 * _STAT + 2 + N_CATEGORIES + HERE_FEATURES


def renderable(scene: Scene) -> bool:
    """Whether the scene has grids to render (procedural houses; not connectivity-only scans)."""
    return scene.navgraph is not None and int(np.asarray(scene.occupancy).size) > 0


def _albedo(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """RGB in [0, 1] with the renderer's distance shading divided out (``0.35 + 0.65 exp(-0.12 d)``)."""
    light = 0.35 + 0.65 * np.exp(-0.12 * depth)
    return np.clip(rgb.astype(np.float32) / 255.0 / light[..., None], 0.0, 1.5) / 1.5


def _group_stats(values: np.ndarray, groups: np.ndarray, n_groups: int) -> np.ndarray:
    """``(n_groups, _STAT)`` colour statistics of the pixels ``values`` ``(P, 3)`` in each group."""
    out = np.zeros((n_groups, _STAT), dtype=np.float64)
    if len(groups) == 0:
        return out
    cnt = np.bincount(groups, minlength=n_groups).astype(np.float64)
    safe = np.maximum(cnt, 1.0)[:, None]
    s = np.stack([np.bincount(groups, weights=values[:, c], minlength=n_groups) for c in range(3)], axis=1)
    s2 = np.stack([np.bincount(groups, weights=values[:, c] ** 2, minlength=n_groups) for c in range(3)], axis=1)
    mean = s / safe
    std = np.sqrt(np.maximum(s2 / safe - mean**2, 0.0))
    q = np.minimum((values * 3.0).astype(np.int64), 2)
    hist = np.bincount(groups * 27 + q[:, 0] * 9 + q[:, 1] * 3 + q[:, 2], minlength=n_groups * 27).reshape(n_groups, 27) / safe
    out[:, 0:3], out[:, 3:6], out[:, 6:33], out[:, 33] = mean, std, hist, np.log1p(cnt) / 5.0
    return out


@dataclass
class SceneViews:
    """What the agent's camera gives at every viewpoint of one scene (computed once, cached).

    ``ev_*`` are the detector's evidence rows (one per viewpoint, view and object shown, sorted
    by viewpoint): ``ev_node``, ``ev_view``, ``ev_object`` (index into ``scene.objects``),
    ``ev_frac``, ``ev_depth``, ``ev_bearing`` (absolute radians), ``ev_share`` (visible share);
    ``ev_start[i]:ev_start[i+1]`` are viewpoint ``i``'s rows. ``here_features`` ``(N, F)`` and
    ``edge_features`` ``(E, F')`` feed the room recogniser; ``edge_row[a, b]`` is the row of the
    directed edge ``a -> b`` (-1 if none); ``free[e]`` FREE along edge ``e``.
    """

    ev_node: np.ndarray
    ev_view: np.ndarray
    ev_object: np.ndarray
    ev_frac: np.ndarray
    ev_depth: np.ndarray
    ev_bearing: np.ndarray
    ev_share: np.ndarray
    ev_start: np.ndarray
    here_features: np.ndarray
    edge_features: np.ndarray
    edges: np.ndarray
    edge_row: np.ndarray
    free: np.ndarray
    object_names: list[str]
    object_categories: np.ndarray  # mpcat40 index per object

    def rows(self, node: int) -> slice:
        return slice(int(self.ev_start[node]), int(self.ev_start[node + 1]))


def free_space(scene: Scene, positions: np.ndarray, headings: np.ndarray, config: FreeConfig | None = None) -> np.ndarray:
    """FREE distances (metres) from ``(B, 2)`` positions along ``(B,)`` headings, read from depth
    alone (see the module docstring)."""
    from lingonav.sim.render import RenderConfig, Renderer

    c = config or FreeConfig()
    key = ("navnf_free_depth_renderer", c)
    if key not in scene.cache:
        scene.cache[key] = Renderer(scene, RenderConfig(
            width=c.width, height=c.height, hfov_deg=c.hfov_deg, camera_height=c.camera_height, far=c.far,
            outputs=("depth",)))  # fmt: skip
    r: Any = scene.cache[key]
    out = r.render(np.asarray(positions, float).reshape(-1, 2), np.asarray(headings, float).reshape(-1))
    h = c.height
    tv = np.tan(np.radians(c.hfov_deg) / 2) * h / c.width
    yn = (1.0 - 2.0 * (np.arange(h) + 0.5) / h) * tv  # normalised up-coordinate of each row
    below = np.flatnonzero(yn < 0)[::-1]  # floor rows, nearest (bottom) first
    ground = c.camera_height / -yn[below]
    cols = [c.width // 2 - 1, c.width // 2]
    depth = out["depth"][:, below][:, :, cols].min(axis=2)  # (B, rows)
    ok = (np.abs(depth - ground[None, :]) <= c.depth_tolerance * ground[None, :]) & (ground[None, :] < c.far)
    run = np.cumprod(ok, axis=1).astype(bool)  # contiguous floor from the bottom row up
    n = run.sum(axis=1)
    return np.where(n > 0, ground[np.maximum(n - 1, 0)], 0.0)


def _expected_fraction(scene: Scene, obj: np.ndarray, depth: np.ndarray, cam: CameraConfig) -> np.ndarray:
    size = np.array([o.size for o in scene.objects], dtype=float).reshape(-1, 3)
    w = np.abs(size[obj, :2]).max(axis=1)
    h = np.abs(size[obj, 2])
    th = math.tan(math.radians(cam.hfov_deg) / 2)
    tv = th * cam.height / cam.width
    d = np.maximum(depth, 0.05)
    return np.minimum(1.0, (w * h) / (d * d * 4.0 * th * tv))


def scene_views(scene: Scene, camera: CameraConfig | None = None, free: FreeConfig | None = None,
                detector: AgentDetectorConfig | None = None) -> SceneViews:  # fmt: skip
    """The :class:`SceneViews` of ``scene`` (rendered on first use, cached in ``scene.cache``)."""
    cam = camera or CameraConfig()
    fc = free or FreeConfig()
    det = detector or AgentDetectorConfig()
    key = ("navnf_scene_views", cam, fc, det.pixel_scale, det.full_distance, det.max_distance, det.occlusion_full)
    if key not in scene.cache:
        scene.cache[key] = _compute_views(scene, cam, fc, det)
    return scene.cache[key]


def _compute_views(scene: Scene, cam: CameraConfig, fc: FreeConfig, det: AgentDetectorConfig) -> SceneViews:
    from lingonav.sim.render import RenderConfig, Renderer

    g = scene.navgraph
    if g is None:
        raise ValueError(f"scene {scene.id!r} has no navigation graph")
    n = len(g)
    nv, hh, ww = cam.n_views, cam.height, cam.width
    names = [o.name for o in scene.objects]
    cats = np.array([MPCAT40_INDEX.get(category_of(o.name, o.category), MPCAT40_INDEX["objects"]) for o in scene.objects], dtype=np.int64)
    edges = g.edge_list()
    edge_row = np.full((n, n), -1, dtype=np.int64)
    edge_row[edges[:, 0], edges[:, 1]] = np.arange(len(edges))
    if not renderable(scene):
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return SceneViews(zi, zi, zi, z, z, z, z, np.zeros(n + 1, dtype=np.int64), np.zeros((n, HERE_FEATURES)),
                          np.zeros((len(edges), EDGE_FEATURES)), edges, edge_row, np.zeros(len(edges)), names, cats)  # fmt: skip
    r = Renderer(scene, RenderConfig(width=ww, height=hh, hfov_deg=cam.hfov_deg, camera_height=cam.camera_height, far=cam.far,
                                     outputs=("rgb", "depth", "semantic_object")))  # fmt: skip
    th = math.tan(math.radians(cam.hfov_deg) / 2)
    tv = th * hh / ww
    xn = ((2.0 * (np.arange(ww) + 0.5) / ww) - 1.0) * th
    yn = (1.0 - 2.0 * (np.arange(hh) + 0.5) / hh) * tv
    xs, ys = xn[::_FEATURE_STRIDE], yn[::_FEATURE_STRIDE]
    with np.errstate(divide="ignore"):
        d_floor = np.where(ys < 0, cam.camera_height / np.maximum(-ys, 1e-9), np.inf)[:, None]
        d_ceil = np.where(ys > 0, (scene.wall_height - cam.camera_height) / np.maximum(ys, 1e-9), np.inf)[:, None]
    view_heading = np.arange(nv) * 2.0 * np.pi / nv
    id_to_index = {o.id: k for k, o in enumerate(scene.objects)}
    all_ids = np.array([o.id for o in scene.objects], dtype=np.int64)
    sorted_index = np.argsort(all_ids, kind="stable")
    sorted_ids = all_ids[sorted_index]
    ev: dict[str, list[np.ndarray]] = {k: [] for k in ("node", "view", "object", "frac", "depth", "bearing")}
    here_parts: list[np.ndarray] = []
    ctx_here = np.zeros((n, N_CATEGORIES))
    edge_parts: list[np.ndarray] = []
    chunk = 48
    for s in range(0, n, chunk):
        idx = np.arange(s, min(n, s + chunk))
        pano = r.render_panorama(g.positions[idx, :2], np.zeros(len(idx)), nv)
        sem, dep, rgb = pano["semantic_object"], pano["depth"], pano["rgb"]
        # Evidence rows: (pixel fraction, median depth) per view and object, and the column centroid.
        per_view = r.visible_objects(sem, dep)
        flat_sem = sem.reshape(len(idx) * nv, hh * ww).astype(np.int64)
        col = np.broadcast_to(np.tile(np.arange(ww), hh)[None, :], flat_sem.shape)
        img = np.broadcast_to(np.arange(flat_sem.shape[0])[:, None], flat_sem.shape)
        m = flat_sem >= 0
        n_obj = max(1, len(scene.objects))
        pix_obj = np.searchsorted(sorted_ids, flat_sem[m])
        pix_obj = np.where((pix_obj < len(sorted_ids)) & (sorted_ids[np.minimum(pix_obj, len(sorted_ids) - 1)] == flat_sem[m]),
                           sorted_index[np.minimum(pix_obj, len(sorted_ids) - 1)], -1)  # fmt: skip
        keep = pix_obj >= 0
        key_pix = img[m][keep] * n_obj + pix_obj[keep]
        n_keys = flat_sem.shape[0] * n_obj
        col_sum = np.bincount(key_pix, weights=col[m][keep], minlength=n_keys)
        col_cnt = np.bincount(key_pix, minlength=n_keys)
        for k, view in enumerate(per_view):
            node, v = int(idx[k // nv]), k % nv
            for oid, (frac, dist) in view.items():
                oi = id_to_index.get(oid)
                if oi is None:
                    continue
                ev["node"].append(node)
                ev["view"].append(v)
                ev["object"].append(oi)
                ev["frac"].append(frac)
                ev["depth"].append(dist)
                c_ = col_cnt[k * n_obj + oi]
                ev["bearing"].append(view_heading[v] + math.atan(float(np.interp(col_sum[k * n_obj + oi] / c_ if c_ else (ww - 1) / 2, np.arange(ww), xn))))
        # Room-recogniser features of each viewpoint, on every other row and column.
        st = _FEATURE_STRIDE
        dep, sem, rgb = dep[:, :, ::st, ::st], sem[:, :, ::st, ::st], rgb[:, :, ::st, ::st]
        alb = _albedo(rgb, dep)  # (b, V, H', W', 3)
        floor = np.abs(dep - d_floor) <= 0.05 * d_floor
        ceil = np.abs(dep - d_ceil) <= 0.05 * d_ceil
        objpix = sem >= 0
        wall = ~floor & ~ceil & ~objpix & (dep < cam.far - 0.01)
        regions = np.full(dep.shape, -1, dtype=np.int64)
        regions[floor & (dep < 2.6)] = 0
        regions[wall & (dep < 3.0)] = 1
        regions[ceil & (dep < 3.0)] = 2
        regions[objpix & (dep < 4.0)] = 3
        node_of = np.broadcast_to(np.arange(len(idx))[:, None, None, None], dep.shape)
        sel = regions >= 0
        here_parts.append(_group_stats(alb[sel], node_of[sel] * _HERE_REGIONS + regions[sel], len(idx) * _HERE_REGIONS).reshape(len(idx), -1))
        # Candidate-direction features of each edge leaving these viewpoints.
        in_chunk = np.flatnonzero((edges[:, 0] >= idx[0]) & (edges[:, 0] <= idx[-1]))
        if len(in_chunk):
            a, b = edges[in_chunk, 0], edges[in_chunk, 1]
            dxy = g.positions[b, :2] - g.positions[a, :2]
            beta = np.arctan2(dxy[:, 0], dxy[:, 1])
            dist = np.hypot(dxy[:, 0], dxy[:, 1])
            rel = np.mod(beta[:, None] - view_heading[None, :] + np.pi, 2 * np.pi) - np.pi  # (E, V)
            v = np.argmin(np.abs(rel), axis=1)
            relv = rel[np.arange(len(v)), v]
            fwd, lat = dist * np.cos(relv), dist * np.sin(relv)
            la = a - idx[0]
            dd, fl, wl, al = dep[la, v], floor[la, v], wall[la, v], alb[la, v]  # (E, H, W)
            lat_pix = xs[None, None, :] * dd
            foot = fl & (np.abs(dd - fwd[:, None, None]) <= 0.6) & (np.abs(lat_pix - lat[:, None, None]) <= 0.6)
            band = (np.abs(np.arctan(xs)[None, :] - relv[:, None]) <= 0.3)[:, None, :]
            behind = wl & band & (dd >= fwd[:, None, None] - 0.3) & (dd <= fwd[:, None, None] + 3.0)
            nearer = (wl & band & (dd < fwd[:, None, None] - 0.3)).sum(axis=(1, 2)) / np.maximum(band.sum(axis=(1, 2)) * dd.shape[1], 1)
            e_of = np.broadcast_to(np.arange(len(v))[:, None, None], dd.shape)
            reg = np.full(dd.shape, -1, dtype=np.int64)
            reg[behind] = 1
            reg[foot] = 0
            ok = reg >= 0
            stats = _group_stats(al[ok], e_of[ok] * 2 + reg[ok], len(v) * 2).reshape(len(v), -1)
            edge_parts.append(np.concatenate([in_chunk[:, None].astype(float), stats, (dist / 3.0)[:, None], (nearer * 10.0)[:, None]], axis=1))
    ev_arr = {k: np.asarray(v) for k, v in ev.items()}
    order = np.lexsort((ev_arr["object"], ev_arr["view"], ev_arr["node"])) if len(ev_arr["node"]) else np.zeros(0, dtype=np.int64)
    ev_arr = {k: v[order] for k, v in ev_arr.items()}
    ev_node = ev_arr["node"].astype(np.int64)
    ev_obj = ev_arr["object"].astype(np.int64)
    ev_depth = ev_arr["depth"].astype(float)
    share = np.minimum(1.0, ev_arr["frac"] / np.maximum(_expected_fraction(scene, ev_obj, ev_depth, cam), 1e-12)) if len(ev_obj) else np.zeros(0)
    start = np.searchsorted(ev_node, np.arange(n + 1))
    base = det.base_confidence(ev_arr["frac"], ev_depth, share) if len(ev_obj) else np.zeros(0)
    if len(ev_obj):
        np.maximum.at(ctx_here, (ev_node, cats[ev_obj]), base)
    here = np.concatenate([np.concatenate(here_parts, axis=0), ctx_here], axis=1)
    # Edge features: directional stats, the object categories seen that way at or behind the candidate, and the viewpoint's own.
    ef = np.concatenate(edge_parts, axis=0) if edge_parts else np.zeros((0, 1 + 2 * _STAT + 2))
    ef = ef[np.argsort(ef[:, 0])][:, 1:]
    ctx_edge = np.zeros((len(edges), N_CATEGORIES))
    if len(ev_obj):
        bearing = ev_arr["bearing"]
        for e, (a, b) in enumerate(edges):
            sl = slice(int(start[a]), int(start[a + 1]))
            if sl.stop == sl.start:
                continue
            dxy = g.positions[b, :2] - g.positions[a, :2]
            beta = math.atan2(dxy[0], dxy[1])
            dist = math.hypot(dxy[0], dxy[1])
            near = (np.abs(np.mod(bearing[sl] - beta + np.pi, 2 * np.pi) - np.pi) <= 0.5) & (ev_depth[sl] >= dist - 0.5)
            if near.any():
                np.maximum.at(ctx_edge[e], cats[ev_obj[sl][near]], base[sl][near])
    edge_feats = np.concatenate([ef, ctx_edge, here[edges[:, 0]]], axis=1)
    d = g.positions[edges[:, 1], :2] - g.positions[edges[:, 0], :2]
    fs = free_space(scene, g.positions[edges[:, 0], :2], np.arctan2(d[:, 0], d[:, 1]), fc) if len(edges) else np.zeros(0)
    return SceneViews(
        ev_node, ev_arr["view"].astype(np.int64), ev_obj, ev_arr["frac"].astype(float), ev_depth,
        ev_arr["bearing"].astype(float), share, start, here.astype(np.float32), edge_feats.astype(np.float32),
        edges, edge_row, np.asarray(fs, dtype=float), names, cats,
    )  # fmt: skip


# --- detections -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Detections:
    """Detections at one viewpoint: parallel arrays, highest score first. ``true_object`` is the
    scene object each detection came from -- for measuring the detector, never observed."""

    names: tuple[str, ...]
    scores: np.ndarray
    depths: np.ndarray
    bearings: np.ndarray  # absolute radians
    true_object: np.ndarray

    def __len__(self) -> int:
        return len(self.names)


_EMPTY = Detections((), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))


def _best_rows(views: SceneViews, sl: slice, conf: np.ndarray) -> np.ndarray:
    """Indices (within ``sl``) of each object's best view by ``conf`` (ties: nearer), in object order."""
    obj = views.ev_object[sl]
    if len(obj) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort((views.ev_depth[sl], -conf, obj))
    first = np.ones(len(order), dtype=bool)
    first[1:] = obj[order][1:] != obj[order][:-1]
    return order[first]


class AgentDetector:
    """The agents' object detector (the module docstring), over :func:`scene_views`."""

    def __init__(self, config: AgentDetectorConfig | None = None, camera: CameraConfig | None = None,
                 free: FreeConfig | None = None) -> None:  # fmt: skip
        self.config = config or AgentDetectorConfig()
        self.camera = camera or CameraConfig()
        self.free = free or FreeConfig()
        sim = dict(self.config.similar_categories)
        by_cat = _names_by_category()
        self._within = {c: names for c, names in by_cat.items()}
        self._across = {c: tuple(n for s in sim.get(c, ()) for n in by_cat.get(s, ())) for c in by_cat}

    def views(self, scene: Scene) -> SceneViews:
        return scene_views(scene, self.camera, self.free, self.config)

    def rng(self, key: str, node: int) -> np.random.Generator:
        """The generator of viewpoint ``node`` in the episode (or measurement) ``key``."""
        return np.random.default_rng([int(self.config.seed) & 0xFFFFFFFF, zlib.crc32(key.encode("utf-8")), int(node)])

    def detect(self, scene: Scene, node: int, key: str) -> Detections:
        """Detections at viewpoint index ``node`` for the episode ``key`` (its id)."""
        views = self.views(scene)
        if not renderable(scene):
            return _EMPTY
        c = self.config
        sl = views.rows(node)
        conf = c.base_confidence(views.ev_frac[sl], views.ev_depth[sl], views.ev_share[sl])
        best = _best_rows(views, sl, conf)
        if len(best) == 0:
            return _EMPTY
        rng = self.rng(key, node)
        k = len(best)
        u_miss, u_conf, u_pick = rng.random(k), rng.random(k), rng.random(k)
        z_score, z_depth, z_bear = rng.standard_normal(k), rng.standard_normal(k), rng.standard_normal(k)
        depth = views.ev_depth[sl][best]
        objs = views.ev_object[sl][best]
        miss = u_miss < c.miss_rate + c.miss_per_metre * np.maximum(0.0, depth - 1.0)
        score = np.clip(conf[best] + c.score_noise * z_score, 0.0, 1.0)
        keep = ~miss & (score >= c.threshold)
        names: list[str] = []
        rows = []
        for j in np.flatnonzero(keep):
            true = views.object_names[objs[j]]
            cat = category_of(true, MPCAT40[views.object_categories[objs[j]]])
            name = true
            if u_conf[j] < c.confusion_within:
                others = [x for x in self._within.get(cat, ()) if x != true]
                if others:
                    name = others[int(u_pick[j] * len(others)) % len(others)]
            elif u_conf[j] < c.confusion_within + c.confusion_across:
                others = [x for x in self._across.get(cat, ()) if x != true]
                if others:
                    name = others[int(u_pick[j] * len(others)) % len(others)]
            names.append(name)
            rows.append(j)
        if not rows:
            return _EMPTY
        ri = np.asarray(rows, dtype=np.int64)
        order = np.argsort(-score[ri], kind="stable")[: c.max_detections]
        ri = ri[order]
        return Detections(
            tuple(names[i] for i in order), score[ri], depth[ri] * np.exp(c.depth_noise * z_depth[ri]),
            views.ev_bearing[sl][best][ri] + c.bearing_noise * z_bear[ri], objs[ri],
        )  # fmt: skip


def verifier_detections(scene: Scene, node: int, camera: CameraConfig | None = None, config: DetectorConfig | None = None) -> Detections:
    """The verifier's detector (:class:`lingonav.language.verifier.ObjectDetector`'s confidence
    model and threshold) at viewpoint ``node``, on the agent camera's evidence, without noise or
    confusions: what the privileged oracle baseline perceives. Same camera geometry as the
    verifier's views, so the names equal ``ObjectDetector(scene).detected_names(node)``."""
    cfg = config or DetectorConfig()
    views = scene_views(scene, camera)
    if not renderable(scene):
        return _EMPTY
    sl = views.rows(node)
    conf = np.asarray(detection_confidence(views.ev_frac[sl], views.ev_depth[sl], cfg), dtype=float)
    best = _best_rows(views, sl, conf)
    best = best[conf[best] >= cfg.threshold]
    if len(best) == 0:
        return _EMPTY
    best = best[np.argsort(-conf[best], kind="stable")]
    objs = views.ev_object[sl][best]
    return Detections(tuple(views.object_names[o] for o in objs), conf[best], views.ev_depth[sl][best],
                      views.ev_bearing[sl][best], objs)  # fmt: skip


# --- room recognition -----------------------------------------------------------------------
def node_room_types(scene: Scene) -> np.ndarray:
    """Ground-truth room-type index of every viewpoint (training labels and measurement only; never observed; cached)."""
    if "navnf_node_room_types" not in scene.cache:
        g = scene.navgraph
        assert g is not None
        types = {r.id: ROOM_TYPE_INDEX.get(r.type, ROOM_TYPE_INDEX["other room"]) for r in scene.rooms}
        scene.cache["navnf_node_room_types"] = np.array(
            [types.get(int(r), ROOM_TYPE_INDEX["other room"]) for r in g.node_rooms], dtype=np.int64)  # fmt: skip
    return scene.cache["navnf_node_room_types"]


_TOKENS = itertools.count()


class RoomRecognizer:
    """Room-type classifier over the agent's views (the module docstring): ``here`` for the
    viewpoint, ``toward`` for what a candidate's direction shows. Build with :meth:`train`."""

    def __init__(self, here: Any, toward: Any, norms: dict[str, tuple[np.ndarray, np.ndarray]], *,
                 camera: CameraConfig, free: FreeConfig, detector: AgentDetectorConfig,
                 config: RoomRecognizerConfig, trained_on: Sequence[str]) -> None:  # fmt: skip
        self.here, self.toward, self.norms = here.eval(), toward.eval(), norms
        self.camera, self.free, self.detector = camera, free, detector
        self.config = config
        self.trained_on = list(trained_on)
        self._token = next(_TOKENS)

    @staticmethod
    def _mlp(n_in: int, cfg: RoomRecognizerConfig) -> Any:
        import torch

        nn = torch.nn
        return nn.Sequential(nn.Linear(n_in, cfg.hidden), nn.ReLU(), nn.Dropout(cfg.dropout), nn.Linear(cfg.hidden, N_TYPES))

    @classmethod
    def train(
        cls, scenes: Sequence[Scene], config: RoomRecognizerConfig | None = None, *, camera: CameraConfig | None = None,
        free: FreeConfig | None = None, detector: AgentDetectorConfig | None = None,
    ) -> RoomRecognizer:
        """Fit both classifiers on the ground-truth room types of ``scenes`` (training houses)."""
        import torch

        cfg = config or RoomRecognizerConfig()
        cam, fc, det = camera or CameraConfig(), free or FreeConfig(), detector or AgentDetectorConfig()
        usable = [s for s in scenes if renderable(s)]
        if not usable:
            raise ValueError("no renderable training scene for the room recogniser")
        xs_h, ys_h, xs_e, ys_e = [], [], [], []
        for s in usable:
            v = scene_views(s, cam, fc, det)
            t = node_room_types(s)
            xs_h.append(v.here_features)
            ys_h.append(t)
            xs_e.append(v.edge_features)
            ys_e.append(t[v.edges[:, 1]])
        norms: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        models = {}
        prev = torch.get_num_threads()
        torch.set_num_threads(cfg.threads)
        try:
            for name, xs, ys in (("here", xs_h, ys_h), ("toward", xs_e, ys_e)):
                x = np.concatenate(xs).astype(np.float32)
                y = np.concatenate(ys)
                mu, sd = x.mean(axis=0), x.std(axis=0) + 1e-6
                norms[name] = (mu, sd)
                torch.manual_seed(cfg.seed)
                model = cls._mlp(x.shape[1], cfg)
                opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
                xt, yt = torch.from_numpy((x - mu) / sd), torch.from_numpy(y)
                rng = np.random.default_rng(cfg.seed)
                model.train()
                for _ in range(cfg.epochs):
                    order = torch.from_numpy(rng.permutation(len(y)))
                    for s0 in range(0, len(y), cfg.batch_size):
                        sel = order[s0 : s0 + cfg.batch_size]
                        loss = torch.nn.functional.cross_entropy(model(xt[sel]), yt[sel])
                        opt.zero_grad()
                        loss.backward()
                        opt.step()
                models[name] = model
        finally:
            torch.set_num_threads(prev)
        return cls(models["here"], models["toward"], norms, camera=cam, free=fc, detector=det, config=cfg,
                   trained_on=[s.id for s in usable])  # fmt: skip

    def _predict(self, name: str, x: np.ndarray) -> np.ndarray:
        import torch

        mu, sd = self.norms[name]
        model = self.here if name == "here" else self.toward
        with torch.no_grad():
            logits = model(torch.from_numpy(((x - mu) / sd).astype(np.float32)))
            return torch.softmax(logits, dim=1).numpy().astype(np.float32)

    def probabilities(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """``(node_probs (N, T), edge_probs (E, T))`` of ``scene`` (cached; rows of edges as in
        :attr:`SceneViews.edges`). Unrenderable scenes get uniform probabilities."""
        key = ("navnf_room_probs", self._token)
        if key not in scene.cache:
            v = scene_views(scene, self.camera, self.free, self.detector)
            if not renderable(scene):
                n, e = v.here_features.shape[0], v.edges.shape[0]
                out = (np.full((n, N_TYPES), 1.0 / N_TYPES, np.float32), np.full((e, N_TYPES), 1.0 / N_TYPES, np.float32))
            else:
                out = (self._predict("here", v.here_features), self._predict("toward", v.edge_features))
            scene.cache[key] = out
        return scene.cache[key]

    def accuracy(self, scenes: Sequence[Scene]) -> dict[str, float]:
        """Top-1 accuracy of both classifiers against the ground truth of ``scenes`` (held-out houses)."""
        hit_h = n_h = hit_e = n_e = 0
        for s in scenes:
            if not renderable(s):
                continue
            ph, pe = self.probabilities(s)
            t = node_room_types(s)
            v = scene_views(s, self.camera, self.free, self.detector)
            hit_h += int((ph.argmax(axis=1) == t).sum())
            n_h += len(t)
            hit_e += int((pe.argmax(axis=1) == t[v.edges[:, 1]]).sum())
            n_e += len(v.edges)
        return {"viewpoint_accuracy": hit_h / max(n_h, 1), "candidate_accuracy": hit_e / max(n_e, 1),
                "viewpoints": n_h, "candidates": n_e}  # fmt: skip


#: Houses the default recogniser is trained on: generator seeds far from the benchmarks' ``seed * 1_000_003 + k``.
DEFAULT_RECOGNIZER_SEEDS = tuple(range(7_000_003, 7_000_003 + 10))


@lru_cache(maxsize=4)
def default_room_recognizer(camera: CameraConfig = CameraConfig(), free: FreeConfig = FreeConfig(),
                            detector: AgentDetectorConfig = AgentDetectorConfig()) -> RoomRecognizer:  # fmt: skip
    """The recogniser a batch uses when none is given: trained once per process on 10 generated
    houses (:data:`DEFAULT_RECOGNIZER_SEEDS`, 5-8 rooms). Benchmarks train their own on their
    training houses."""
    from lingonav.world.house import generate_house

    houses = [generate_house(s, rooms=(5, 8)) for s in DEFAULT_RECOGNIZER_SEEDS]
    return RoomRecognizer.train(houses, camera=camera, free=free, detector=detector)


# --- the sensor suite -----------------------------------------------------------------------
@dataclass(frozen=True)
class CandidateViewConfig:
    """The optional candidate-view sensor (module docstring): one level RGB view per candidate."""

    width: int = 224
    height: int = 168
    hfov_deg: float = 90.0
    camera_height: float = 1.5
    far: float = 15.0

    def __post_init__(self) -> None:
        if int(self.width) < 8 or int(self.height) < 8:
            raise OptionError("candidate_views", f"views must be at least 8x8 pixels, got {self.width}x{self.height}")
        if not 0.0 < float(self.hfov_deg) < 180.0:
            raise OptionError("candidate_views.hfov_deg", f"must be in (0, 180), got {self.hfov_deg}")


@dataclass
class NavNFSensorConfig:
    """The NAV-NF sensor suite's settings; ``recognizer=None`` uses :func:`default_room_recognizer`;
    ``candidate_views`` (default off) adds the candidate views (:data:`CANDIDATE_VIEW_KEYS`)."""

    detector: AgentDetectorConfig = field(default_factory=AgentDetectorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    free: FreeConfig = field(default_factory=FreeConfig)
    recognizer: RoomRecognizer | None = None
    candidate_views: CandidateViewConfig | None = None


# --- the sensor settings as plain data (what NAV-NF checkpoints record) ---------------------
#: How plain sensor settings name the task's default room recogniser (``"recognizer"``).
DEFAULT_RECOGNIZER = "default_room_recognizer"
#: The fields of plain sensor settings (:func:`sensor_settings`).
SENSOR_SETTINGS = ("detector", "camera", "free", "candidate_views", "recognizer")
_PERCEPTION = (("camera", CameraConfig), ("free", FreeConfig), ("detector", AgentDetectorConfig))


def sensor_settings(config: NavNFSensorConfig | None = None) -> dict[str, Any]:
    """A sensor config as plain (JSON) data: what a NAV-NF checkpoint records as ``meta["sensors"]``
    (the one conversion; :func:`sensor_config_from_settings` is its inverse).

    The detector, camera, FREE view and candidate-view settings as ``dataclasses.asdict``; the
    room recogniser, a trained model, is named rather than stored: ``"default_room_recognizer"``
    (``recognizer=None``) or ``{"config": its RoomRecognizerConfig, "trained_on": [house ids, in
    training order]}``, plus its own ``camera`` / ``free`` / ``detector`` settings where they
    differ from the suite's (training it again on those houses with those settings rebuilds it)."""
    from dataclasses import asdict

    cfg = config or NavNFSensorConfig()
    rec = cfg.recognizer
    out: dict[str, Any] = {
        "detector": asdict(cfg.detector), "camera": asdict(cfg.camera), "free": asdict(cfg.free),
        "candidate_views": None if cfg.candidate_views is None else asdict(cfg.candidate_views),
    }  # fmt: skip
    if rec is None:
        out["recognizer"] = DEFAULT_RECOGNIZER
    else:
        named: dict[str, Any] = {"config": asdict(rec.config), "trained_on": list(rec.trained_on)}
        for name, _cls in _PERCEPTION:
            if getattr(rec, name) != getattr(cfg, name):
                named[name] = asdict(getattr(rec, name))
        out["recognizer"] = named
    return out


def _config_from(cls: type, value: Mapping[str, Any], where: str) -> Any:
    """Flat sensor dataclass ``cls`` from its ``asdict`` / JSON form (lists back to tuples where needed)."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(value) - names)
    if unknown:
        raise TypeError(f"{where}: {cls.__name__} has no field(s) {', '.join(unknown)}")
    kw = dict(value)
    if "similar_categories" in kw:  # hashable, as the dataclass's default
        kw["similar_categories"] = tuple((str(c), tuple(str(n) for n in names_)) for c, names_ in kw["similar_categories"])
    return cls(**kw)


def sensor_config_from_settings(
    settings: Mapping[str, Any], *, houses: Mapping[str, Scene] | None = None, where: str = "meta.sensors",
    recognizer: RoomRecognizer | None = None,
) -> NavNFSensorConfig:
    """The :class:`NavNFSensorConfig` that plain ``settings`` (:func:`sensor_settings`, e.g. a NAV-NF
    checkpoint's ``meta["sensors"]``) describe; absent fields keep their defaults.

    The room recogniser: ``recognizer`` when given; else ``"default_room_recognizer"`` (or absent)
    gives ``None`` (the task's default one); ``{"config": ..., "trained_on": [ids]}`` is rebuilt
    deterministically by :meth:`RoomRecognizer.train` on ``houses[id]`` for those ids, in that
    order, with the recorded config and perception (its own ``camera`` / ``free`` / ``detector``,
    else the suite's); houses that ``houses`` does not hold are an
    :class:`~lingonav.errors.OptionError` naming ``where + ".recognizer.trained_on"``. A
    ``RoomRecognizer`` object in the settings is used as it is. Unknown fields are a ``TypeError``
    naming ``where``."""
    unknown = sorted(set(settings) - set(SENSOR_SETTINGS))
    if unknown:
        raise TypeError(f"{where}: unknown sensor setting(s) {', '.join(unknown)}; settings are {', '.join(SENSOR_SETTINGS)}")
    kw: dict[str, Any] = {}
    for name, cls in _PERCEPTION:
        v = settings.get(name)
        if v is not None:
            kw[name] = v if isinstance(v, cls) else _config_from(cls, v, f"{where}.{name}")
    views = settings.get("candidate_views")
    if views is not None:
        kw["candidate_views"] = views if isinstance(views, CandidateViewConfig) else _config_from(
            CandidateViewConfig, views, f"{where}.candidate_views")  # fmt: skip
    cfg = NavNFSensorConfig(**kw)
    rec = recognizer if recognizer is not None else settings.get("recognizer", DEFAULT_RECOGNIZER)
    if rec is None or rec == DEFAULT_RECOGNIZER:
        return cfg
    if isinstance(rec, RoomRecognizer):
        cfg.recognizer = rec
        return cfg
    if not isinstance(rec, Mapping) or "trained_on" not in rec:
        raise TypeError(f"{where}.recognizer must be {DEFAULT_RECOGNIZER!r}, a RoomRecognizer or "
                        f"{{'config': ..., 'trained_on': [house ids]}}, not {rec!r}")  # fmt: skip
    ids = [str(i) for i in rec["trained_on"]]
    missing = [i for i in ids if houses is None or i not in houses]
    if missing or not ids:
        held = "no houses were given" if houses is None else f"missing {', '.join(missing) or '(no house named)'}"
        raise OptionError(f"{where}.recognizer.trained_on", f"the room recogniser was trained on houses {ids} ({held}); "
                          "evaluate on a dataset that holds them (the one it was trained on), or pass the recogniser "
                          "itself")  # fmt: skip
    perception = {name: _config_from(cls, rec[name], f"{where}.recognizer.{name}") if isinstance(rec.get(name), Mapping)
                  else getattr(cfg, name) for name, cls in _PERCEPTION}  # fmt: skip
    rconfig = _config_from(RoomRecognizerConfig, rec.get("config") or {}, f"{where}.recognizer.config")
    import torch

    with torch.random.fork_rng():  # training seeds torch's global generator: leave the caller's stream alone
        cfg.recognizer = RoomRecognizer.train([houses[i] for i in ids], rconfig, **perception)  # type: ignore[index]
    if cfg.recognizer.trained_on != ids:
        raise OptionError(f"{where}.recognizer.trained_on", f"houses {sorted(set(ids) - set(cfg.recognizer.trained_on))} "
                          "cannot be rendered here, so the recogniser cannot be rebuilt")  # fmt: skip
    return cfg


#: Observation keys of :meth:`NavNFSensors.observe` (beyond the graph task's candidate tables).
OBSERVATION_KEYS = (
    "active", "instruction", "viewpoint", "viewpoint_id", "candidate_node", "candidate_id", "candidate_heading",
    "candidate_distance", "candidate_mask", "candidate_free", "room_probs", "room_type", "candidate_room_probs",
    "candidate_room_type", "detection_name", "detection_score", "detection_depth", "detection_heading",
    "detection_mask", "sensors_available",
)  # fmt: skip
#: Observation keys added when :attr:`NavNFSensorConfig.candidate_views` is set.
CANDIDATE_VIEW_KEYS = ("candidate_rgb", "candidate_point", "detection_box")


def _wrap(a: np.ndarray | float) -> np.ndarray:
    return np.mod(np.asarray(a, dtype=float) + np.pi, 2 * np.pi) - np.pi


class NavNFSensors:
    """Produces the NAV-NF observations of a batch (see the module docstring)."""

    def __init__(self, config: NavNFSensorConfig | None = None) -> None:
        self.config = config or NavNFSensorConfig()
        c = self.config
        self.detector = AgentDetector(c.detector, c.camera, c.free)
        self._recognizer = c.recognizer
        self._cache: dict[int, tuple[str, dict[int, Detections]]] = {}

    @property
    def recognizer(self) -> RoomRecognizer:
        if self._recognizer is None:
            c = self.config
            self._recognizer = default_room_recognizer(c.camera, c.free, c.detector)
        return self._recognizer

    def detections(self, scene: Scene, node: int, key: str, slot: int | None = None) -> Detections:
        """The agents' detections at ``node`` in episode ``key`` (memoised per slot and episode)."""
        if slot is None:
            return self.detector.detect(scene, node, key)
        cached = self._cache.get(slot)
        if cached is None or cached[0] != key:
            cached = (key, {})
            self._cache[slot] = cached
        if node not in cached[1]:
            cached[1][node] = self.detector.detect(scene, node, key)
        return cached[1][node]

    def observe(self, batch: Any, candidates: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every observation of every slot of ``batch`` (a NAV-NF task batch), given its candidate tables."""
        b = batch.num_slots
        k = candidates["node"].shape[1]
        d = self.config.detector.max_detections
        active = ~np.asarray(batch.done, dtype=bool)
        obs: dict[str, np.ndarray] = {
            "active": active.copy(),
            "instruction": np.full(b, "", dtype=object),
            "viewpoint": np.full(b, -1, dtype=np.int64),
            "viewpoint_id": np.full(b, "", dtype=object),
            "candidate_node": candidates["node"].copy(),
            "candidate_id": np.full((b, k), "", dtype=object),
            "candidate_heading": candidates["heading"],
            "candidate_distance": candidates["distance"],
            "candidate_mask": candidates["mask"],
            "candidate_free": np.zeros((b, k), dtype=np.float32),
            "room_probs": np.full((b, N_TYPES), 1.0 / N_TYPES, dtype=np.float32),
            "room_type": np.full(b, -1, dtype=np.int64),
            "candidate_room_probs": np.zeros((b, k, N_TYPES), dtype=np.float32),
            "candidate_room_type": np.full((b, k), -1, dtype=np.int64),
            "detection_name": np.full((b, d), "", dtype=object),
            "detection_score": np.zeros((b, d), dtype=np.float32),
            "detection_depth": np.zeros((b, d), dtype=np.float32),
            "detection_heading": np.zeros((b, d), dtype=np.float32),
            "detection_mask": np.zeros((b, d), dtype=bool),
            "sensors_available": np.zeros(b, dtype=bool),
        }
        cv = self.config.candidate_views
        if cv is not None:
            obs["candidate_rgb"] = np.zeros((b, k, cv.height, cv.width, 3), dtype=np.uint8)
            obs["candidate_point"] = np.full((b, k, k, 2), np.nan, dtype=np.float32)
            obs["detection_box"] = np.full((b, d, k, 4), -1, dtype=np.int16)
        for s in range(b):
            ep = batch.episodes[s]
            if ep is None:
                continue
            sid = batch.scene_of[s]
            scene = batch.scenes[sid]
            sim = batch.sim(sid)
            g = sim.graph
            here = int(sim.nodes[s])
            heading = float(sim.headings[s])
            obs["instruction"][s] = getattr(ep, "instruction", "")
            obs["viewpoint"][s] = here
            obs["viewpoint_id"][s] = g.node_ids[here]
            cn = candidates["node"][s]
            mask = np.asarray(candidates["mask"][s], dtype=bool)
            for j in np.flatnonzero(mask):
                obs["candidate_id"][s, j] = g.node_ids[int(cn[j])]
            ok = renderable(scene)
            obs["sensors_available"][s] = ok
            views = scene_views(scene, self.config.camera, self.config.free, self.config.detector)
            rows = views.edge_row[here, cn[mask]]
            obs["candidate_free"][s, mask] = views.free[rows]
            node_p, edge_p = self.recognizer.probabilities(scene)
            obs["room_probs"][s] = node_p[here]
            obs["room_type"][s] = int(np.argmax(node_p[here]))
            obs["candidate_room_probs"][s, mask] = edge_p[rows]
            obs["candidate_room_type"][s, mask] = np.argmax(edge_p[rows], axis=1)
            det = self.detections(scene, here, ep.episode_id, s)
            m = len(det)
            if m:
                obs["detection_name"][s, :m] = det.names
                obs["detection_score"][s, :m] = det.scores
                obs["detection_depth"][s, :m] = det.depths
                obs["detection_heading"][s, :m] = _wrap(det.bearings - heading)
                obs["detection_mask"][s, :m] = True
            if cv is not None:
                self._candidate_views(obs, s, scene, here, heading, candidates, det if ok else _EMPTY)
        return obs

    def _candidate_views(self, obs: dict[str, np.ndarray], s: int, scene: Scene, here: int, heading: float,
                         candidates: Mapping[str, np.ndarray], det: Detections) -> None:  # fmt: skip
        """Fill slot ``s``'s candidate views, mark points and detection boxes (module docstring)."""
        cv = self.config.candidate_views
        assert cv is not None
        mask = np.asarray(candidates["mask"][s], dtype=bool)
        cols = np.flatnonzero(mask)
        if len(cols) == 0:
            return
        rel = np.asarray(candidates["heading"][s], dtype=float)
        dist = np.asarray(candidates["distance"][s], dtype=float)
        w, h = cv.width, cv.height
        th = math.tan(math.radians(cv.hfov_deg) / 2)
        tv = th * h / w
        for k in cols:
            d_rel = _wrap(rel[cols] - rel[k])
            fwd = dist[cols] * np.cos(d_rel)
            inside = (np.abs(d_rel) < math.radians(cv.hfov_deg) / 2) & (fwd > 1e-6)
            with np.errstate(divide="ignore", invalid="ignore"):
                x = (np.tan(d_rel) / th + 1.0) * 0.5 * w
                y = (1.0 + cv.camera_height / np.maximum(fwd, 1e-6) / tv) * 0.5 * h
            obs["candidate_point"][s, k, cols, 0] = np.where(inside, x, np.nan)
            obs["candidate_point"][s, k, cols, 1] = np.where(inside, y, np.nan)
        if not renderable(scene):
            return
        from lingonav.sim.render import RenderConfig, Renderer

        key = ("navnf_candidate_view_renderer", cv)
        if key not in scene.cache:
            scene.cache[key] = Renderer(scene, RenderConfig(width=w, height=h, hfov_deg=cv.hfov_deg, camera_height=cv.camera_height,
                                                            far=cv.far, outputs=("rgb", "semantic_object")))  # fmt: skip
        g = scene.navgraph
        assert g is not None
        pos = np.repeat(g.positions[here : here + 1, :2], len(cols), axis=0)
        out = scene.cache[key].render(pos, heading + rel[cols])
        obs["candidate_rgb"][s, cols] = out["rgb"]
        m = min(len(det), obs["detection_box"].shape[1])
        if not m:
            return
        ids = np.array([scene.objects[int(o)].id for o in det.true_object[:m]], dtype=np.int64)
        for v, k in enumerate(cols):
            sem = out["semantic_object"][v]
            ys, xs = np.nonzero(np.isin(sem, ids))
            if len(ys) == 0:
                continue
            pix = sem[ys, xs].astype(np.int64)
            for i in np.flatnonzero(np.isin(ids, pix)):
                sel = pix == ids[i]
                obs["detection_box"][s, i, k] = (xs[sel].min(), ys[sel].min(), xs[sel].max(), ys[sel].max())


def oracle_observations(batch: Any, observations: Mapping[str, np.ndarray], camera: CameraConfig | None = None) -> dict[str, np.ndarray]:
    """``observations`` with perfect perception (for the privileged oracle baseline): ground-truth
    room types as one-hot probabilities, and the verifier's detector (:func:`verifier_detections`)
    in place of the agents'. FREE and the candidate tables are unchanged."""
    obs = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in observations.items()}
    d = obs["detection_name"].shape[1]
    obs["detection_name"][:] = ""
    obs["detection_score"][:] = 0.0
    obs["detection_depth"][:] = 0.0
    obs["detection_heading"][:] = 0.0
    obs["detection_mask"][:] = False
    for s in range(batch.num_slots):
        if batch.episodes[s] is None:
            continue
        sid = batch.scene_of[s]
        scene = batch.scenes[sid]
        sim = batch.sim(sid)
        here = int(sim.nodes[s])
        types = node_room_types(scene)
        obs["room_probs"][s] = np.eye(N_TYPES, dtype=np.float32)[types[here]]
        obs["room_type"][s] = types[here]
        cn = obs["candidate_node"][s]
        mask = np.asarray(obs["candidate_mask"][s], dtype=bool)
        obs["candidate_room_probs"][s] = 0.0
        obs["candidate_room_probs"][s, mask] = np.eye(N_TYPES, dtype=np.float32)[types[cn[mask]]]
        obs["candidate_room_type"][s] = -1
        obs["candidate_room_type"][s, mask] = types[cn[mask]]
        det = verifier_detections(scene, here, camera)
        m = min(len(det), d)
        if m:
            obs["detection_name"][s, :m] = det.names[:m]
            obs["detection_score"][s, :m] = det.scores[:m]
            obs["detection_depth"][s, :m] = det.depths[:m]
            obs["detection_heading"][s, :m] = _wrap(det.bearings[:m] - float(sim.headings[s]))
            obs["detection_mask"][s, :m] = True
    return obs


# --- measurement ----------------------------------------------------------------------------
def _rates(reported: Sequence[set[str]], visible_names: Sequence[set[str]], shown_names: Sequence[set[str]],
           vocabulary: set[str]) -> dict[str, float]:  # fmt: skip
    fp = absent = fn = positives = wrong = total = 0
    for rep, vis, shown in zip(reported, visible_names, shown_names):
        absent_names = vocabulary - shown
        absent += len(absent_names)
        fp += len(rep & absent_names)
        positives += len(vis)
        fn += len(vis - rep)
        total += len(rep)
        wrong += len(rep - shown)
    return {
        "false_positive_rate": fp / max(absent, 1),
        "false_negative_rate": fn / max(positives, 1),
        "false_discovery_rate": wrong / max(total, 1),
        "absent_queries": absent, "positives": positives, "detections": total,
    }  # fmt: skip


def measure_detector(scenes: Sequence[Scene], config: AgentDetectorConfig | None = None, *, camera: CameraConfig | None = None,
                     visibility_distance: float = 3.0, key: str = "measure") -> dict[str, Any]:  # fmt: skip
    """Error rates of the agents' detector and of the verifier's on every viewpoint of ``scenes``.

    Per viewpoint ``v`` and name ``n`` (the vocabulary: every prior name and every name in the
    scenes): ``n`` is *absent* when no object of that name shows a pixel in ``v``'s panorama,
    and a *positive* when an object of that name is within ``visibility_distance`` metres with a
    clear line of sight (:func:`lingonav.world.visibility.object_visibility`, the goal
    annotation). ``false_positive_rate`` = reported absent names / absent (v, n) pairs;
    ``false_negative_rate`` = unreported positives / positives; ``false_discovery_rate`` =
    reported names absent from the panorama / reported names; ``same_as_verifier``: whether both
    detectors reported the same names at every viewpoint. The agents' detector draws with the
    generator of ``(key + scene id, v)``.
    """
    from lingonav.world.visibility import object_visibility

    det = AgentDetector(config, camera)
    vocab = set(OBJECTS) | {o.name for s in scenes for o in s.objects}
    agent: dict[str, list[set[str]]] = {"rep": [], "vis": [], "shown": []}
    ver: list[set[str]] = []
    for s in scenes:
        if not renderable(s):
            continue
        v = det.views(s)
        visible, _ = object_visibility(s, visibility_distance)
        for node in range(len(s.navgraph)):  # type: ignore[arg-type]
            sl = v.rows(node)
            agent["shown"].append({v.object_names[o] for o in v.ev_object[sl]})
            agent["vis"].append({s.objects[o].name for o in np.flatnonzero(visible[node])})
            agent["rep"].append(set(det.detect(s, node, f"{key}:{s.id}").names))
            ver.append(set(verifier_detections(s, node, camera).names))
    out = _rates(agent["rep"], agent["vis"], agent["shown"], vocab)
    out["threshold"] = det.config.threshold
    out["viewpoints"] = len(ver)
    out["verifier"] = _rates(ver, agent["vis"], agent["shown"], vocab) | {"threshold": DetectorConfig().threshold}
    #: Whether the two detectors reported the same names at every measured viewpoint.
    out["same_as_verifier"] = bool(all(a == b for a, b in zip(agent["rep"], ver)))
    return out
