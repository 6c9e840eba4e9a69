"""Street route following: episodes, per-view features, and a batched task on GraphSim.

The task (Touchdown / StreetLearn style): an agent on a street-graph node sees the
instruction and an 8-view panorama (45 degrees per view) and either moves to one of the
navigable directions or stops. It runs on :class:`~lingonav.sim.graph_sim.GraphSim` in
candidate mode (action ``k`` = the ``k``-th navigable direction in GraphSim's candidate order,
``STOP = -1``); success is stopping within 40 m of the target
(:mod:`lingonav.evaluation.street_metrics`).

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
heading: :func:`direction_vectors`.

For training, :func:`teacher_steps` walks each reference route through a GraphSim and records
at every step the node, the candidates (node, view, relative and absolute heading) and the
expert's action, so batches gather features from one :class:`FeatureTable` per city without
copying them per step.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from lingonav.errors import OptionError
from lingonav.evaluation.street_metrics import STREET_SUCCESS_DISTANCE, Units, street_episode_metrics
from lingonav.language.route_instructions import PARTS, describe_route
from lingonav.language.speaker import tokenize
from lingonav.sim.graph_sim import GraphSim
from lingonav.sim.render import RenderConfig, Renderer
from lingonav.tasks.episode import VLNEpisode
from lingonav.tasks.registry import TaskSpec, register_task
from lingonav.world.city import CityRegion

__all__ = [
    "MAX_CANDIDATES",
    "STREET_SUCCESS_DISTANCE",
    "N_VIEWS",
    "FeatureTable",
    "StepRecords",
    "StreetEpisode",
    "ViewConfig",
    "ViewFeatures",
    "direction_vectors",
    "ocr_vector",
    "Policy",
    "random_walk_policy",
    "run_policy",
    "sample_routes",
    "score_trajectories",
    "teacher_steps",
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
) -> list[StreetEpisode]:
    """``n`` routes in ``region``: start and goal at least ``min_distance`` metres apart (straight
    line), the shortest route between ``min_length`` and ``max_length`` metres, and a start
    heading along one of the start node's streets (chosen at random). Deterministic in
    ``(region, n, seed)``."""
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
        ins = describe_route(region, path)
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


def _stack(records: Sequence[StepRecords]) -> StepRecords:
    return StepRecords(*(np.concatenate([getattr(r, f) for r in records]) for f in StepRecords.__dataclass_fields__))


def teacher_steps(region: CityRegion, episode: StreetEpisode, offset: int = 0) -> StepRecords:
    """Walk the reference path in a GraphSim and record each step with the expert's action
    (candidate index of the next reference node; ``MAX_CANDIDATES`` = STOP at the end)."""
    g = region.graph
    sim = GraphSim(g, 1)
    sim.reset([episode.start_node], np.array([episode.start_heading]))
    path = [g.index(n) for n in episode.path]
    recs = []
    for t in range(len(path)):
        rec = _records_from_sim(sim, offset)
        if t == len(path) - 1:
            rec.action[0] = MAX_CANDIDATES
        else:
            idx, _, _, mask = sim.candidate_arrays()
            hit = np.flatnonzero(mask[0] & (idx[0] == path[t + 1]))
            if len(hit) == 0:
                raise ValueError(f"episode {episode.episode_id}: {episode.path[t]} -> {episode.path[t + 1]} is not an edge")
            rec.action[0] = int(hit[0])
            sim.step(np.array([int(hit[0])]))
        recs.append(rec)
    return _stack(recs)


def direction_vectors(table: np.ndarray, rec: StepRecords) -> tuple[np.ndarray, np.ndarray]:
    """Candidate and panorama vectors of step records, numpy (see the module docstring).

    Returns ``(cand, pano)``: ``(S, K, D + 4)`` for the candidates (zeros where padded) and
    ``(S, 8, D + 4)`` for the 8 views in agent-relative order (view ``k`` at ``k * 45``
    degrees clockwise from the agent's heading, taken from the nearest absolute view).
    """
    s = len(rec)
    view = np.maximum(rec.cand_view, 0)
    cand = table[rec.node[:, None], view]
    enc = np.stack([np.sin(rec.cand_rel), np.cos(rec.cand_rel), np.sin(rec.cand_abs), np.cos(rec.cand_abs)], axis=2)
    cand = np.concatenate([cand, enc], axis=2) * rec.cand_mask[:, :, None]
    base = np.rint(rec.heading / VIEW_STEP).astype(np.int64)
    pv = (base[:, None] + np.arange(N_VIEWS)[None, :]) % N_VIEWS
    rel = np.broadcast_to(np.arange(N_VIEWS) * VIEW_STEP, (s, N_VIEWS))
    absolute = pv * VIEW_STEP
    penc = np.stack([np.sin(rel), np.cos(rel), np.sin(absolute), np.cos(absolute)], axis=2)
    pano = np.concatenate([table[rec.node[:, None], pv], penc], axis=2)
    return cand.astype(np.float32), pano.astype(np.float32)


# --------------------------------------------------------------------------------------------
# Running a policy and scoring it
# --------------------------------------------------------------------------------------------
#: A policy: given the step records of the running agents, the previous actions and its
#: state, return the actions (candidate index or MAX_CANDIDATES = STOP) and the new state.
Policy = Callable[[StepRecords, Any], tuple[np.ndarray, Any]]


def run_policy(
    region: CityRegion,
    episodes: Sequence[StreetEpisode],
    policy_start: Callable[[Sequence[StreetEpisode]], Any],
    policy_step: Policy,
    *,
    offset: int = 0,
    max_steps: int = 80,
) -> list[list[int]]:
    """Run a policy on ``episodes`` of one region together (student forcing: the agent moves
    where it decides) and return each episode's node-index trajectory.

    ``policy_start(episodes)`` makes the initial state; ``policy_step(records, state)`` gets
    the :class:`StepRecords` of all B agents (finished ones included, their action ignored)
    and returns ``(actions, state)``. An agent that has not stopped after ``max_steps`` moves
    is stopped where it is.
    """
    g = region.graph
    b = len(episodes)
    if b == 0:
        return []
    sim = GraphSim(g, b)
    sim.reset([e.start_node for e in episodes], np.array([e.start_heading for e in episodes]))
    traj = [[int(n)] for n in sim.nodes]
    state = policy_start(episodes)
    for t in range(max_steps + 1):
        if sim.done.all():
            break
        rec = _records_from_sim(sim, offset)
        actions, state = policy_step(rec, state)
        a = np.asarray(actions, dtype=np.int64).copy()
        a[a >= MAX_CANDIDATES] = STOP
        a[(a >= 0) & (a >= sim.num_candidates)] = STOP  # no such direction here: treated as STOP
        if t == max_steps:
            a[:] = STOP
        running = ~sim.done
        sim.step(a)
        for i in np.flatnonzero(running & (a >= 0)):
            traj[i].append(int(sim.nodes[i]))
    return traj


def score_trajectories(
    region: CityRegion,
    episodes: Sequence[StreetEpisode],
    trajectories: Sequence[Sequence[int]],
    *,
    units: Units = "metres",
) -> list[dict[str, float]]:
    """Per-episode street metrics (:func:`~lingonav.evaluation.street_metrics.street_episode_metrics`)."""
    g = region.graph
    return [
        street_episode_metrics(t, [g.index(n) for n in e.path], g, units=units)
        for e, t in zip(episodes, trajectories)
    ]


def random_walk_policy(seed: int, stop_probability: float) -> tuple[Callable[[Sequence[StreetEpisode]], Any], Policy]:
    """The random-walk baseline: every step, STOP with ``stop_probability``, else a uniformly
    random navigable direction. Seeded per episode id, so results do not depend on batching."""

    def start(episodes: Sequence[StreetEpisode]) -> Any:
        return [np.random.default_rng([int(seed), zlib.crc32(e.episode_id.encode())]) for e in episodes]

    def step(rec: StepRecords, rngs: Any) -> tuple[np.ndarray, Any]:
        out = np.empty(len(rec), dtype=np.int64)
        for i, rng in enumerate(rngs):
            n = int(rec.cand_mask[i].sum())
            out[i] = MAX_CANDIDATES if (n == 0 or rng.random() < stop_probability) else int(rng.integers(n))
        return out, rngs

    return start, step



STREET = register_task(TaskSpec(
    name="street",
    episode_type=StreetEpisode,
    config_type=ViewConfig,
    make_batch=None,
    sample=None,  # routes are sampled per city region (sample_routes), not per house
    kind="graph",
    world="city",
    actions=("STOP", "MOVE_TO_CANDIDATE_k"),
    success="STOP within 40 m of the goal node (Touchdown's rule)",
    sensors=("instruction", "panorama_features", "candidate_heading"),
))  # fmt: skip
