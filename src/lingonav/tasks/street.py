"""Street route following: episodes, per-view features, and the task batch on GraphSim.

The task (Touchdown / StreetLearn style): an agent on a street-graph node sees the
instruction and an 8-view panorama (45 degrees per view) and either moves to one of the
navigable directions or stops. :class:`StreetTaskBatch` runs it on
:class:`~lingonav.sim.graph_sim.GraphSim` in candidate mode (action ``k`` = the ``k``-th
navigable direction in GraphSim's candidate order, ``STOP = -1``); success is stopping less
than 40 m from the target along the graph (:mod:`lingonav.evaluation.street_metrics`). It is
registered as the ``street`` task (Gymnasium id ``lingonav/Street-v0``,
:mod:`lingonav.envs.street_env`); agents run through :func:`lingonav.tasks.loop.run_episodes`
and see only :meth:`StreetTaskBatch.observe`.

Views and features. View ``v`` of node ``n`` looks at the absolute heading ``v * 45``
degrees (north, northeast, ...), rendered once per (node, view) by
:class:`~lingonav.sim.render.Renderer` (``ViewConfig``: 32 x 24 pixels, 45 degree field of
view, camera 2.5 m high, 80 m far plane) and cached on the region. Two features per view:

* ``cnn``: a pooled colour-grid encoder standing in for a CNN on CPU: the mean RGB of a
  3 x 4 grid of image cells (36 values in [0, 1], centred) and the mean depth of the 4 image
  columns over the far plane (4 values): 40 numbers. Building kinds have distinct colour
  families (:mod:`lingonav.world.city`), so facades are recognisable from them.
* ``ocr``: the signs readable in the view: shops whose facade covers at least
  ``min_sign_pixels`` pixels at a median depth within ``ocr_distance`` metres. Kept as text
  (``ViewFeatures.signs``) and as a hashed bag of words (CRC-32 of each lower-cased token
  modulo ``ocr_dim``, binary), which does not depend on a city's vocabulary.

A direction's vector (what the seq2seq agent scores) is ``cnn ++ ocr ++ heading`` of the view
nearest to the direction, ``heading = (sin, cos)`` of the relative and of the absolute
heading: :func:`encode_directions`, used both on the observations (evaluation) and by
:func:`direction_vectors` on recorded steps (training), so both see the same numbers.

For training, :func:`teacher_steps` walks each reference route through a GraphSim and records
at every step the node, the candidates (node, view, relative and absolute heading) and the
expert's action, so batches gather features from one :class:`FeatureTable` per city without
copying them per step.
"""

from __future__ import annotations

import math
import weakref
import zlib
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from lingonav.errors import OptionError
from lingonav.metrics.street import (
    STREET_SUCCESS_DISTANCE,
    street_episode_metrics,
)
from lingonav.language.route_instructions import PARTS, describe_route
from lingonav.language.speaker import tokenize
from lingonav.metrics import core as M
from lingonav.sim.graph_sim import GraphSim
from lingonav.sim.render import RenderConfig, Renderer
from lingonav.tasks.batch import GraphTaskBatch
from lingonav.tasks.episode import Episode, VLNEpisode
from lingonav.tasks.registry import TaskSpec, register_task
from lingonav.world.city import CityRegion
from lingonav.world.navgraph import NavGraph

__all__ = [
    "MAX_CANDIDATES",
    "N_VIEWS",
    "STREET",
    "STREET_SENSORS",
    "STREET_SUCCESS_DISTANCE",
    "FeatureTable",
    "StepRecords",
    "StreetConfig",
    "StreetEpisode",
    "StreetScene",
    "StreetTaskBatch",
    "ViewConfig",
    "ViewFeatures",
    "direction_vectors",
    "encode_directions",
    "ocr_vector",
    "pano_order",
    "reversed_graph",
    "sample_routes",
    "sample_street_episodes",
    "street_route",
    "street_scene",
    "teacher_steps",
    "teacher_steps_many",
    "view_features",
]

N_VIEWS = 8
VIEW_STEP = 2.0 * math.pi / N_VIEWS
#: Candidate slots per step (padded); street nodes have at most 6 navigable directions.
MAX_CANDIDATES = 8
STOP = GraphSim.STOP


@dataclass
class StreetEpisode(VLNEpisode):
    """A street route: ``path`` is the shortest route (node ids), ``instruction`` the full text,
    and its three parts kept apart so any combination can be rebuilt (:meth:`text`)."""

    city: str = ""
    orientation: str = ""
    route_text: str = ""
    goal_text: str = ""
    task: ClassVar[str] = "street"

    def text(self, parts: Sequence[str] = PARTS) -> str:
        """The instruction made of ``parts`` (subset of :data:`~lingonav.language.route_instructions.PARTS`)."""
        chosen = {"orientation": self.orientation, "route": self.route_text, "goal": self.goal_text}
        return " ".join(chosen[p] for p in PARTS if p in parts and chosen[p])


def sample_routes(
    region: CityRegion,
    n: int,
    seed: int,
    *,
    min_distance: float = 100.0,
    min_length: float = 200.0,
    max_length: float = 1400.0,
    style: str = "classic",
) -> list[StreetEpisode]:
    """``n`` routes in ``region``: start and goal at least ``min_distance`` metres apart (straight
    line), the shortest route between ``min_length`` and ``max_length`` metres, and a start
    heading along one of the start node's streets (chosen at random). Deterministic in
    ``(region, n, seed)``. ``style`` is the instruction style
    (:data:`~lingonav.language.route_instructions.STYLES`)."""
    g = region.graph
    rng = np.random.default_rng([int(seed) & 0x7FFFFFFF, zlib.crc32(region.id.encode())])
    xy = g.positions[:, :2]
    out: list[StreetEpisode] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 50 * n + 100:
            raise OptionError("min_length/max_length", f"region {region.id} has too few routes in [{min_length}, {max_length}] m")
        a = int(rng.integers(len(g)))
        dist_a = g.distances_from(a)  # per source: no all-pairs table on a city-scale graph
        ok = (np.linalg.norm(xy - xy[a], axis=1) >= min_distance) & (dist_a >= min_length) & (dist_a <= max_length)
        cand = np.flatnonzero(ok)
        if len(cand) == 0:
            continue
        b = int(cand[int(rng.integers(len(cand)))])
        path = g.shortest_path_indices(a, b)
        nb = g.neighbor_indices(a)
        first = int(nb[int(rng.integers(len(nb)))])
        d = g.positions[first] - g.positions[a]
        heading = float(math.atan2(d[0], d[1]) % (2 * math.pi))
        ins = describe_route(region, path, style=style, seed=zlib.crc32(f"{int(seed)}:{region.id}:{len(out)}".encode()))
        out.append(
            StreetEpisode(
                episode_id=f"{region.id}_{len(out):05d}", scene_id=region.id, split=region.split,
                start_node=g.node_ids[a], start_heading=heading, path=[g.node_ids[k] for k in path],
                instruction=ins.text, distance=float(dist_a[b]), city=region.city,
                orientation=ins.orientation, route_text=ins.route, goal_text=ins.goal,
            )
        )  # fmt: skip
    return out


# --------------------------------------------------------------------------------------------
# Per-view features
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ViewConfig:
    """How views are rendered and encoded (see the module docstring)."""

    width: int = 32
    height: int = 24
    camera_height: float = 2.5
    far: float = 80.0
    grid_rows: int = 3
    grid_cols: int = 4
    ocr_distance: float = 35.0
    ocr_dim: int = 64
    min_sign_pixels: int = 4

    @property
    def cnn_dim(self) -> int:
        return 3 * self.grid_rows * self.grid_cols + self.grid_cols


@dataclass
class ViewFeatures:
    """Features of every (node, view) of one region; view ``v`` faces ``v * 45`` degrees."""

    cnn: np.ndarray  # (N, 8, cnn_dim) float32
    ocr: np.ndarray  # (N, 8, ocr_dim) float32
    signs: list[list[list[str]]] = field(default_factory=list)  # [node][view] -> sign texts

    @property
    def vectors(self) -> np.ndarray:
        """``cnn ++ ocr`` per (node, view): ``(N, 8, cnn_dim + ocr_dim)``."""
        return np.concatenate([self.cnn, self.ocr], axis=2)


def ocr_vector(texts: Sequence[str], dim: int = 64) -> np.ndarray:
    """Binary hashed bag of words of sign texts: bucket ``crc32(token) % dim`` of every
    lower-cased word token is set."""
    v = np.zeros(dim, dtype=np.float32)
    for t in texts:
        for tok in tokenize(t):
            if tok.isalnum():
                v[zlib.crc32(tok.encode()) % dim] = 1.0
    return v


def view_features(region: CityRegion, config: ViewConfig = ViewConfig()) -> ViewFeatures:
    """Render and encode all 8 views of every node of ``region`` (cached on the region)."""
    key = ("lingonav.street.views", config)
    if key in region.cache:
        return region.cache[key]
    g = region.graph
    cfg = RenderConfig(
        width=config.width, height=config.height, hfov_deg=360.0 / N_VIEWS, camera_height=config.camera_height,
        far=config.far, outputs=("rgb", "depth", "semantic_object"),
    )  # fmt: skip
    renderer = Renderer(region.scene, cfg)
    n = len(g)
    cnn = np.empty((n, N_VIEWS, config.cnn_dim), dtype=np.float32)
    ocr = np.zeros((n, N_VIEWS, config.ocr_dim), dtype=np.float32)
    signs: list[list[list[str]]] = [[[] for _ in range(N_VIEWS)] for _ in range(n)]
    by_id = {b.id: b for b in region.buildings}
    chunk = 256
    for s in range(0, n, chunk):
        idx = np.arange(s, min(n, s + chunk))
        out = renderer.render_panorama(g.positions[idx, :2], np.zeros(len(idx)), N_VIEWS)
        rgb = out["rgb"].astype(np.float32) / 255.0  # (b, 8, H, W, 3)
        b = len(idx)
        gr, gc = config.grid_rows, config.grid_cols
        hh, ww = config.height // gr, config.width // gc
        pooled = rgb[:, :, : hh * gr, : ww * gc].reshape(b, N_VIEWS, gr, hh, gc, ww, 3).mean(axis=(3, 5))
        depth = out["depth"][:, :, :, : ww * gc].reshape(b, N_VIEWS, config.height, gc, ww).mean(axis=(2, 4)) / config.far
        cnn[idx] = np.concatenate([pooled.reshape(b, N_VIEWS, -1) - 0.5, depth - 0.5], axis=2)
        seen = renderer.visible_objects(out["semantic_object"], out["depth"], min_pixels=config.min_sign_pixels)
        px = config.width * config.height
        for k, objs in enumerate(seen):
            node, view = int(idx[k // N_VIEWS]), k % N_VIEWS
            texts = [
                by_id[oid].sign
                for oid, (frac, dist) in sorted(objs.items())
                if oid in by_id and by_id[oid].sign and dist <= config.ocr_distance and frac * px >= config.min_sign_pixels
            ]
            signs[node][view] = texts
            if texts:
                ocr[node, view] = ocr_vector(texts, config.ocr_dim)
    feats = ViewFeatures(cnn, ocr, signs)
    region.cache[key] = feats
    return feats


class FeatureTable:
    """The ``cnn ++ ocr`` vectors of the views of several regions in one array, so a batch can
    mix regions: region ``r``'s node ``i`` is row ``offsets[r.id] + i``."""

    def __init__(self, regions: Sequence[CityRegion], config: ViewConfig = ViewConfig()) -> None:
        self.config = config
        self.offsets: dict[str, int] = {}
        parts = []
        total = 0
        for r in regions:
            self.offsets[r.id] = total
            v = view_features(r, config).vectors
            parts.append(v)
            total += v.shape[0]
        self.vectors = np.concatenate(parts, axis=0) if parts else np.zeros((0, N_VIEWS, config.cnn_dim + config.ocr_dim), np.float32)

    @classmethod
    def zeros(cls, scenes: Mapping[str, Any], config: ViewConfig = ViewConfig()) -> FeatureTable:
        """A table of zero features for scenes without imagery (by id: a loaded Touchdown graph
        or anything :func:`street_scene` takes): what :class:`StreetTaskBatch` observes there,
        so a seq2seq trained on it reads only the instruction and the candidates' headings."""
        table = cls([], config)
        total = 0
        for sid, scene in scenes.items():
            table.offsets[sid] = total
            total += len(_graph_of(scene))
        table.vectors = np.zeros((total, N_VIEWS, config.cnn_dim + config.ocr_dim), np.float32)
        return table

    @property
    def dim(self) -> int:
        return int(self.vectors.shape[2])


# --------------------------------------------------------------------------------------------
# Step records and direction vectors
# --------------------------------------------------------------------------------------------
@dataclass
class StepRecords:
    """What an agent perceives at each of T steps (one episode, or B agents at one step).

    Arrays (leading shape ``S``): ``node`` global feature-table row of the agent's node;
    ``heading`` its heading; ``cand_node``, ``cand_view`` (``(S, K)``; -1 padding) and
    ``cand_rel``/``cand_abs`` headings of the candidates; ``cand_mask``; ``action`` the action
    taken (candidate index, or ``K`` = STOP slot) when known, else -1.
    """

    node: np.ndarray
    heading: np.ndarray
    cand_view: np.ndarray
    cand_rel: np.ndarray
    cand_abs: np.ndarray
    cand_mask: np.ndarray
    action: np.ndarray

    def __len__(self) -> int:
        return int(self.node.shape[0])


def _records_from_sim(sim: GraphSim, offset: int) -> StepRecords:
    idx, rel, _dist, mask = sim.candidate_arrays()
    b, k = idx.shape
    k_out = MAX_CANDIDATES
    if k > k_out:
        raise OptionError("MAX_CANDIDATES", f"a node has {k} navigable directions, more than {k_out}")
    cand_rel = np.zeros((b, k_out))
    cand_abs = np.zeros((b, k_out))
    cand_mask = np.zeros((b, k_out), dtype=bool)
    cand_view = np.full((b, k_out), -1, dtype=np.int64)
    absolute = np.mod(sim.headings[:, None] + rel, 2 * math.pi)
    cand_rel[:, :k] = np.where(mask, rel, 0.0)
    cand_abs[:, :k] = np.where(mask, absolute, 0.0)
    cand_mask[:, :k] = mask
    cand_view[:, :k] = np.where(mask, np.rint(absolute / VIEW_STEP).astype(np.int64) % N_VIEWS, -1)
    return StepRecords(
        node=sim.nodes + offset, heading=sim.headings.copy(), cand_view=cand_view, cand_rel=cand_rel,
        cand_abs=cand_abs, cand_mask=cand_mask, action=np.full(b, -1, dtype=np.int64),
    )  # fmt: skip


def _graph_of(scene: Any) -> NavGraph:
    if isinstance(scene, NavGraph):
        return scene
    g = getattr(scene, "navgraph", None)
    return g if isinstance(g, NavGraph) else scene.graph


def teacher_steps(region: Any, episode: StreetEpisode, offset: int = 0) -> StepRecords:
    """Walk the reference path in a GraphSim and record each step with the expert's action
    (candidate index of the next reference node; ``MAX_CANDIDATES`` = STOP at the end).
    ``region``: a :class:`~lingonav.world.city.CityRegion`, a :class:`StreetScene` or a bare
    :class:`NavGraph` (a Touchdown graph)."""
    return teacher_steps_many(region, [episode], offset)[0]


def teacher_steps_many(region: Any, episodes: Sequence[StreetEpisode], offset: int = 0) -> list[StepRecords]:
    """:func:`teacher_steps` of many episodes of one region at once: one GraphSim agent per
    episode, all stepped together (an agent past its route's end stops); the same records."""
    if not len(episodes):
        return []
    g = _graph_of(region)
    paths = [np.array([g.index(n) for n in e.path], dtype=np.int64) for e in episodes]
    lengths = np.array([len(p) for p in paths])
    b = len(episodes)
    sim = GraphSim(g, b)
    sim.reset(np.array([g.index(e.start_node) for e in episodes]), np.array([e.start_heading for e in episodes], dtype=np.float64))
    padded = np.full((b, int(lengths.max()) + 1), -1, dtype=np.int64)
    for i, p in enumerate(paths):
        padded[i, : len(p)] = p
    recs: list[StepRecords] = []
    for t in range(int(lengths.max())):
        rec = _records_from_sim(sim, offset)
        idx, _, _, mask = sim.candidate_arrays()
        live = t < lengths - 1  # agents that move on this step
        hit = mask & (idx == padded[:, t + 1][:, None])
        ok = hit.any(axis=1)
        if bool((live & ~ok).any()):
            i = int(np.flatnonzero(live & ~ok)[0])
            e = episodes[i]
            raise ValueError(f"episode {e.episode_id}: {e.path[t]} -> {e.path[t + 1]} is not an edge")
        move = np.where(live, hit.argmax(axis=1), GraphSim.STOP)
        rec.action[:] = np.where(live, move, MAX_CANDIDATES)
        recs.append(rec)
        sim.step(np.where(t < lengths, move, GraphSim.STOP))
    by_field = [np.stack([getattr(r, f) for r in recs], axis=1) for f in StepRecords.__dataclass_fields__]  # (B, T, ...)
    return [StepRecords(*(a[i, : int(lengths[i])].copy() for a in by_field)) for i in range(b)]


def encode_directions(
    cand_features: np.ndarray,
    cand_rel: np.ndarray,
    cand_abs: np.ndarray,
    cand_mask: np.ndarray,
    pano_features: np.ndarray,
    heading: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Candidate and panorama vectors from view features (see the module docstring).

    Args:
        cand_features: ``(S, K, D)`` features of the view nearest each candidate.
        cand_rel, cand_abs: ``(S, K)`` relative and absolute candidate headings (radians).
        cand_mask: ``(S, K)`` real candidates.
        pano_features: ``(S, 8, D)`` views in agent-relative order (:func:`pano_order`).
        heading: ``(S,)`` the agent's absolute heading.

    Returns ``(cand, pano)``: ``(S, K, D + 4)`` (zeros where padded) and ``(S, 8, D + 4)``,
    each feature followed by ``sin, cos`` of the relative and of the absolute heading.
    """
    s = len(heading)
    enc = np.stack([np.sin(cand_rel), np.cos(cand_rel), np.sin(cand_abs), np.cos(cand_abs)], axis=2)
    cand = np.concatenate([cand_features, enc], axis=2) * np.asarray(cand_mask, dtype=bool)[:, :, None]
    pv = pano_order(heading)
    rel = np.broadcast_to(np.arange(N_VIEWS) * VIEW_STEP, (s, N_VIEWS))
    absolute = pv * VIEW_STEP
    penc = np.stack([np.sin(rel), np.cos(rel), np.sin(absolute), np.cos(absolute)], axis=2)
    pano = np.concatenate([pano_features, penc], axis=2)
    return cand.astype(np.float32), pano.astype(np.float32)


def direction_vectors(table: np.ndarray, rec: StepRecords) -> tuple[np.ndarray, np.ndarray]:
    """:func:`encode_directions` of recorded steps, the features gathered from ``table``
    (a :class:`FeatureTable`'s ``vectors``): ``(cand (S, K, D + 4), pano (S, 8, D + 4))``."""
    view = np.maximum(rec.cand_view, 0)
    cand = table[rec.node[:, None], view] * rec.cand_mask[:, :, None]
    pano = table[rec.node[:, None], pano_order(rec.heading)]
    return encode_directions(cand, rec.cand_rel, rec.cand_abs, rec.cand_mask, pano, rec.heading)


# --------------------------------------------------------------------------------------------
# The task batch
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StreetConfig:
    """Settings of the street task (:class:`StreetTaskBatch`, ``lingonav/Street-v0``).

    Attributes:
        success_distance: metres along the graph from the goal node within which STOP succeeds
            (strict ``<``; 40 m, :data:`~lingonav.evaluation.street_metrics.STREET_SUCCESS_DISTANCE`).
        max_steps: actions per episode (moves and the STOP); the episode is cut off after that.
        success_bonus: reward on the step that ends successfully.
        score_truncated: an episode cut off at ``max_steps`` is scored where the agent stands
            (as Touchdown's evaluation scores the final panorama and as the seq2seq bench always
            did); ``False`` counts only a STOP as an answer.
        parts: the instruction parts the agent is given (:data:`PARTS`; the ablation).
        views: how views are rendered and encoded into the panorama features.
    """

    success_distance: float = STREET_SUCCESS_DISTANCE
    max_steps: int = 80
    success_bonus: float = 2.5
    score_truncated: bool = True
    parts: tuple[str, ...] = PARTS
    views: ViewConfig = ViewConfig()


@dataclass
class StreetScene:
    """What :class:`StreetTaskBatch` plays on: a street graph (``navgraph``, the attribute the
    shared graph mechanics read) and, for a procedural city region, the region (buildings,
    rendered views). A graph without a region (a loaded Touchdown graph) has no views: its
    panorama features are zeros."""

    id: str
    navgraph: NavGraph
    region: CityRegion | None = None


def street_scene(scene_id: str, scene: Any) -> StreetScene:
    """A :class:`StreetScene` of a :class:`~lingonav.world.city.CityRegion`, a city
    :class:`~lingonav.world.scene.Scene` (no views), a bare :class:`NavGraph` or a StreetScene."""
    if isinstance(scene, StreetScene):
        return scene
    if isinstance(scene, CityRegion):
        return StreetScene(scene_id, scene.graph, scene)
    if isinstance(scene, NavGraph):
        return StreetScene(scene_id, scene)
    g = getattr(scene, "navgraph", None)
    if isinstance(g, NavGraph):
        return StreetScene(scene_id, g)
    raise TypeError(f"street scene {scene_id!r}: expected a CityRegion, a Scene with a navgraph or a NavGraph, not {type(scene).__name__}")


_REVERSED: weakref.WeakKeyDictionary[NavGraph, NavGraph] = weakref.WeakKeyDictionary()


def reversed_graph(graph: NavGraph) -> NavGraph:
    """``graph`` with every edge reversed (the graph itself when it is symmetric), cached per
    graph: single-source distances on it are distances *to* the source on ``graph``, which is
    what a goal's distance field needs on one-way streets."""
    cached = _REVERSED.get(graph)
    if cached is not None:
        return cached
    adj = graph.adjacency
    if (adj != adj.T).nnz == 0:
        out = graph
    else:
        e = graph.edge_list()
        out = NavGraph(
            graph.node_ids, graph.positions, e[:, ::-1], graph.edge_weights(), meta={"source": f"reversed {graph.meta.get('source', '')}"},
            lazy_threshold=graph.lazy_threshold, lazy_cache_size=graph.lazy_cache_size,
        )  # fmt: skip
    _REVERSED[graph] = out
    return out


def pano_order(heading: np.ndarray) -> np.ndarray:
    """``(B, 8)`` absolute view indices of the agent-relative panorama: view ``k`` faces
    ``k * 45`` degrees clockwise from the heading (the nearest absolute view)."""
    base = np.rint(np.asarray(heading, dtype=np.float64) / VIEW_STEP).astype(np.int64)
    return (base[:, None] + np.arange(N_VIEWS)[None, :]) % N_VIEWS


class StreetTaskBatch(GraphTaskBatch):
    """Street route following on GraphSim (candidate mode), ``num_slots`` episodes at a time.

    Actions: ``k >= 0`` moves to candidate ``k`` (GraphSim's order: by relative heading from
    just clockwise of behind through straight ahead to behind), ``GraphSim.STOP`` (-1) stops.
    Success: STOP (or, with ``score_truncated``, the step limit) at a node less than
    ``success_distance`` (40 m) from the goal node along the graph.

    Observations (:meth:`observe`, ``(B, ...)`` arrays; the keys of the task's ``sensors``):

    * ``instruction_text``: ``(B,)`` object array, the instruction made of ``config.parts``;
    * ``panorama``: ``(B, 8, D)`` float32 view features (``cnn ++ ocr``, :func:`view_features`)
      in agent-relative order (view ``k`` at ``k * 45`` degrees clockwise from the heading);
    * ``compass``: ``(B,)`` float32 heading, radians clockwise from north in ``[0, 2 pi)`` (the
      panoramas are north-aligned, as Touchdown's and StreetLearn's are);
    * ``candidate_heading`` ``(B, K)`` relative headings (clockwise positive),
      ``candidate_distance`` ``(B, K)`` metres, ``candidate_mask`` ``(B, K)`` bool, and
      ``candidate_features`` ``(B, K, D)``: the features of the view nearest each candidate's
      direction (zeros where padded). No node ids: the agent does not see the graph.

    Distances to the goal are single-source rows of the reversed graph
    (:func:`reversed_graph`, :meth:`NavGraph.distances_from`), so a Touchdown-size graph works;
    the metrics (:meth:`result`) are :func:`~lingonav.evaluation.street_metrics.street_episode_metrics`
    (SR, OSR, error distance, nDTW, TC, SPD, SED) plus SPL. The base class's ``_goal_rows`` is
    overridden for that (a street graph may be above the all-pairs limit), and
    :meth:`expert_actions` follows the reference path while the agent is on it (what
    :func:`teacher_steps` records), else the shortest path to the goal.

    Args:
        scenes: by id, :class:`~lingonav.world.city.CityRegion` s (or anything
            :func:`street_scene` takes).
        num_slots: batch width.
        config: a :class:`StreetConfig`.
        max_candidates: the least candidate width ``K`` of the observations (at least the
            largest out-degree).
        metrics: ``"all"`` (default) or ``"success"``: :meth:`result` then gives only success,
            oracle success, the distance to the goal, steps and moves, without the path metrics
            (nDTW, SED, ... need the reference route's distance rows: on a Touchdown-size
            graph about a second per route; what a trainer's per-epoch dev success does without).
    """

    task = "street"
    config_type = StreetConfig
    #: Episodes whose goal rows are kept (each ``9 N`` bytes).
    ROWS_CACHE = 2048

    def __init__(
        self, scenes: Mapping[str, Any], num_slots: int, config: StreetConfig | None = None, visual: Any = None,
        seed: int = 0, *, max_candidates: int = MAX_CANDIDATES, metrics: str = "all",
    ) -> None:
        if metrics not in ("all", "success"):
            raise OptionError("metrics", f"'all' or 'success', not {metrics!r}")
        self.metrics = metrics
        views = {sid: street_scene(sid, s) for sid, s in scenes.items()}
        super().__init__(views, num_slots, config=config, seed=seed)  # type: ignore[arg-type]
        self.street_scenes: dict[str, StreetScene] = views
        cfg: StreetConfig = self.config
        self.k = int(max(max_candidates, max((int(np.diff(v.navgraph.adjacency.indptr).max()) for v in views.values()), default=1)))
        self.feature_dim = cfg.views.cnn_dim + cfg.views.ocr_dim
        self._features: dict[str, np.ndarray] = {}
        self._texts = np.full(self.num_slots, "", dtype=object)
        self._refs: list[np.ndarray | None] = [None] * self.num_slots
        self._rows: OrderedDict[tuple[str, str], tuple[int, np.ndarray, np.ndarray]] = OrderedDict()

    # --- scenes and features ---------------------------------------------------------------
    def features(self, scene_id: str) -> np.ndarray:
        """``(N, 8, D)`` view features of a scene (rendered on first use; zeros without a region)."""
        f = self._features.get(scene_id)
        if f is None:
            sc = self.street_scenes[scene_id]
            if sc.region is not None:
                f = view_features(sc.region, self.config.views).vectors
            else:
                f = np.zeros((len(sc.navgraph), N_VIEWS, self.feature_dim), dtype=np.float32)
            self._features[scene_id] = f
        return f

    # --- hooks and overrides of the graph mechanics ------------------------------------------
    def _goal_rows(self, episode: VLNEpisode, g: Any) -> tuple[int, np.ndarray, np.ndarray]:
        key = (episode.scene_id, episode.episode_id)
        rows = self._rows.get(key)
        if rows is not None:
            self._rows.move_to_end(key)
            return rows
        d = np.array(reversed_graph(g).distances_from(g.index(episode.goal_node)))
        rows = (g.index(episode.start_node), d, d < self.config.success_distance)
        self._rows[key] = rows
        while len(self._rows) > self.ROWS_CACHE:
            self._rows.popitem(last=False)
        return rows

    def load(self, slot: int, episode: Episode) -> None:
        """Start ``episode`` (a :class:`StreetEpisode`) in ``slot``."""
        super().load(slot, episode)
        assert isinstance(episode, StreetEpisode)
        g = self.street_scenes[episode.scene_id].navgraph
        self._texts[slot] = episode.text(self.config.parts)
        self._refs[slot] = np.array([g.index(n) for n in episode.path], dtype=np.int64)

    def score_endings(self, ended: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> None:
        """With ``score_truncated``, an episode cut off by the step limit succeeds where it stands."""
        if not self.config.score_truncated:
            return
        for b in np.flatnonzero(ended).tolist():
            sim = self._sims[self.scene_of[b]]  # type: ignore[index]
            if not sim.done[b]:  # GraphSim marks only a STOP as done: this one hit the step limit
                here = int(self._path[b, self._path_len[b] - 1])
                self.success[b] = bool(self._is_goal[b, here])

    def observe(self) -> dict[str, np.ndarray]:
        """The observations of every slot (see the class docstring; zeros for empty slots)."""
        b, k, d = self.num_slots, self.k, self.feature_dim
        c = self.candidate_arrays(k, out={
            "node": np.full((b, k), -1, dtype=np.int64), "heading": np.zeros((b, k)), "distance": np.zeros((b, k), dtype=np.float32),
            "mask": np.zeros((b, k), dtype=bool),
        })  # fmt: skip
        compass = np.zeros(b)
        pano = np.zeros((b, N_VIEWS, d), dtype=np.float32)
        cand = np.zeros((b, k, d), dtype=np.float32)
        for sid, idx in self._groups().items():
            sim = self._sims[sid]
            feats = self.features(sid)
            heading = sim.headings[idx]
            compass[idx] = heading
            nodes = sim.nodes[idx]
            pano[idx] = feats[nodes[:, None], pano_order(heading)]
            absolute = np.mod(heading[:, None] + c["heading"][idx], 2 * math.pi)
            view = np.rint(absolute / VIEW_STEP).astype(np.int64) % N_VIEWS
            cand[idx] = feats[nodes[:, None], view] * c["mask"][idx][:, :, None]
        return {
            "instruction_text": self._texts.copy(),
            "panorama": pano,
            "compass": compass.astype(np.float32),
            "candidate_heading": c["heading"].astype(np.float32),
            "candidate_distance": c["distance"],
            "candidate_mask": c["mask"],
            "candidate_features": cand,
        }

    def expert_actions(self) -> np.ndarray:
        """The reference path's next move while the agent is on it (STOP at its end), else
        the next move of a shortest path to the goal (STOP at the goal). Privileged."""
        out = np.full(self.num_slots, GraphSim.STOP, dtype=np.int64)
        cand = None
        for b in range(self.num_slots):
            ep, ref = self.episodes[b], self._refs[b]
            if self.done[b] or ep is None or ref is None:
                continue
            n = int(self._path_len[b])
            walked = self._path[b, :n]
            g = self.street_scenes[ep.scene_id].navgraph
            here = int(walked[-1])
            if n <= len(ref) and np.array_equal(walked, ref[:n]):
                if n == len(ref):
                    continue
                nxt = int(ref[n])
            else:
                goal = int(ref[-1])
                if here == goal:
                    continue
                nxt = int(reversed_graph(g).predecessors_from(goal)[here])
            if cand is None:
                cand = self.candidate_arrays(self.k)["node"]
            out[b] = int(np.flatnonzero(cand[b] == nxt)[0])
        return out

    def result(self, slot: int) -> dict[str, Any]:
        """The finished episode's record: street metrics (SR, OSR, SPL, error distance, nDTW,
        TC, SPD, SED, path length), ``steps`` (actions taken) and ``moves``, and its walk."""
        ep = self.episodes[slot]
        assert isinstance(ep, StreetEpisode)
        g = self.street_scenes[ep.scene_id].navgraph
        idx = self._path[slot, : self._path_len[slot]]
        ref = self._refs[slot]
        assert ref is not None
        success = bool(self.success[slot])
        if self.metrics == "success":
            return {
                "episode_id": ep.episode_id, "scene_id": ep.scene_id, "task": ep.task, "difficulty": getattr(ep, "difficulty", ""),
                "metrics": {"success": float(success), "oracle_success": float(self._is_goal[slot, idx].any()),
                            "distance_to_goal": float(self._goal_dist[slot, idx[-1]]), "steps": int(self.steps[slot]),
                            "moves": int(len(idx) - 1)},
                "trajectory": [g.node_ids[i] for i in idx], "actions": self._action_log[slot, : self.steps[slot]].tolist(),
            }  # fmt: skip
        sm = street_episode_metrics(idx, ref, g, success_distance=self.config.success_distance)
        metrics: dict[str, Any] = {
            "success": float(success),
            "oracle_success": float(self._is_goal[slot, idx].any()),
            "spl": float(M.spl(success, ep.distance, sm["path_length"])),
            "distance_to_goal": float(self._goal_dist[slot, idx[-1]]),
            "error_distance": sm["error_distance"],
            "ndtw": sm["ndtw"],
            "tc": sm["tc"],
            "spd": sm["spd"],
            "sed": sm["sed"],
            "path_length": sm["path_length"],
            "steps": int(self.steps[slot]),
            "moves": int(sm["steps"]),
        }
        return {
            "episode_id": ep.episode_id,
            "scene_id": ep.scene_id,
            "task": ep.task,
            "difficulty": getattr(ep, "difficulty", ""),
            "metrics": metrics,
            "trajectory": [g.node_ids[i] for i in idx],
            "actions": self._action_log[slot, : self.steps[slot]].tolist(),
        }

    @classmethod
    def observation_keys(cls) -> tuple[str, ...]:
        """The keys of :meth:`observe` (the task's sensors)."""
        return STREET_SENSORS


#: The observations of the street task (:meth:`StreetTaskBatch.observe`).
STREET_SENSORS: tuple[str, ...] = (
    "instruction_text", "panorama", "compass", "candidate_heading", "candidate_distance", "candidate_mask", "candidate_features",
)  # fmt: skip


def street_route(scene: Any, episode: Episode) -> tuple[np.ndarray, tuple[float, float]]:
    """The reference path's nodes as ``(N, 2)`` points and its last one as the goal."""
    g = scene.navgraph if hasattr(scene, "navgraph") else scene.graph
    assert isinstance(episode, StreetEpisode)
    pts = np.array([g.positions[g.index(n), :2] for n in episode.path])
    return pts, (float(pts[-1, 0]), float(pts[-1, 1]))


def sample_street_episodes(
    scene: Any, count: int, *, seed: int, split: str, config: Any = None, style: str = "google"
) -> list[StreetEpisode]:
    """The task's per-scene sampler (dataset generation): ``count`` routes in a city region
    (:func:`sample_routes` with ``style`` instructions, deterministic in ``(region, count,
    seed)``), each marked ``split``. ``scene`` must be a :class:`~lingonav.world.city.CityRegion`
    (the task's world is ``"city"``); ``config`` is accepted for the common signature (the
    street config has no sampling fields)."""
    if not isinstance(scene, CityRegion):
        raise TypeError(f"street routes are sampled in a city region (CityRegion), not a {type(scene).__name__}")
    episodes = sample_routes(scene, count, seed, style=style)
    for e in episodes:
        e.split = split
    return episodes


def _make_batch(scenes: Mapping[str, Any], num_slots: int, *, config: Any = None, visual: Any = None, seed: int = 0) -> StreetTaskBatch:
    return StreetTaskBatch(scenes, num_slots, config=config, seed=seed)


STREET = register_task(TaskSpec(
    name="street",
    episode_type=StreetEpisode,
    config_type=StreetConfig,
    make_batch=_make_batch,
    sample=sample_street_episodes,  # per city region (the task's world is "city")
    kind="graph",
    world="city",
    actions=("STOP", "MOVE_TO_CANDIDATE_k"),
    success="STOP (or the step limit) less than 40 m from the goal node along the graph (Touchdown's rule)",
    sensors=STREET_SENSORS,
    env_id="lingonav/Street-v0",
    env_entry_point="lingonav.envs.street_env:StreetEnv",
    vector_entry_point="lingonav.envs.street_env:StreetVectorEnv",
    reference_route=street_route,
))  # fmt: skip
