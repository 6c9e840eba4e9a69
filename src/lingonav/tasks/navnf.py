"""NAV-NF: object instructions that may name an object that is not there.

Episodes come in *pairs* built from one ObjectNav (REVERIE-like) episode
(:func:`lingonav.tasks.vln.sample_objectnav_episodes`):

* the **feasible** episode is the ObjectNav episode itself (optionally with a spatial
  landmark added to its instruction: "... and open the fridge next to the stove");
* the **infeasible** twin has the same start, route and room, but its instruction names an
  object that is not in the target room, made by a rewriter and checked by the verifier
  (:mod:`lingonav.language.rewriter`, :mod:`lingonav.language.verifier`). Its correct
  answer is NOT_FOUND after searching the room.

Every episode stores:

* ``reach_path``: the reference path cut at its first viewpoint inside the target room;
* ``explore_path``: the search an ideal agent walks from the end of the reach path
  (:mod:`lingonav.experts.exploration`): with a landmark, the exact shortest tour over the
  room's viewpoints that see the landmark object; without one, the greedy coverage explorer
  over the room's viewpoints. Two options follow the NAV-NF paper instead
  (:class:`NavNFConfig`; the defaults above stay): ``explore_targets="original_object"``, the
  tour's targets are the viewpoints that see the feasible episode's object (Algorithm 1);
  ``explore_start="path_end"``, the search starts at the end of the whole reference path (the
  explore path then first walks the reference path's part inside the room; Algorithm 3);
* ``room_objects``: indices (into ``scene.objects``) of the target room's objects, the set
  coverage is measured on, and ``explore_coverage``, the fraction of them within 3 m of the
  explore path (pairs below ``min_coverage``, 85%, are dropped and counted, and so are pairs
  whose explore path has length 0: a room seen whole from its doorway has nothing to search);
* ``has_landmark`` / ``landmark_object``.

The infeasible episode's ``path`` is reach + explore (what the expert walks before
answering NOT_FOUND), its ``goal_nodes`` are empty and ``target_object`` is -1. Splits
(:data:`NAVNF_SPLITS`): ``train`` and ``val_seen`` share houses (different episodes),
``val_unseen`` houses are never trained on. Generating a dataset of houses and writing and
reading its directory is the dataset layer's (:mod:`lingonav.datasets.navnf`); the task's
sampler (:func:`sample_navnf_episodes`, offline rewriter) is what ``lingonav dataset generate
--task navnf`` runs per house, and :func:`summarize_results` the dataset-level metrics that
``lingonav evaluate`` adds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np

from lingonav.errors import OptionError
from lingonav.metrics.navnf import EpisodeTerms, episode_terms
from lingonav.experts.exploration import (
    MAX_HELD_KARP,
    coverage,
    expand_tour,
    greedy_coverage_path,
    shortest_tour,
)
from lingonav.language.lexicon import object_phrase
from lingonav.language.rewriter import OfflineRewriter, RewriteError, Rewriter
from lingonav.language.verifier import (
    Verifier,
    make_infeasible_instruction,
    room_object_indices,
)
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.batch import GraphTaskBatch
from lingonav.tasks.episode import Episode, ObjectNavEpisode, VLNEpisode
from lingonav.tasks.navnf_sensors import (
    OBSERVATION_KEYS,
    NavNFSensorConfig,
    NavNFSensors,
    sensor_config_from_settings,
)
from lingonav.tasks.registry import TaskSpec, register_task
from lingonav.tasks.vln import GraphTaskConfig, graph_route, sample_objectnav_episodes
from lingonav.world.scene import Scene
from lingonav.world.visibility import object_visibility

NAVNF_SPLITS = ("train", "val_seen", "val_unseen")
#: Categories that make poor spatial landmarks (hung on walls or ceilings, or too small).
NOT_LANDMARK_CATEGORIES = frozenset({"picture", "lighting", "curtain", "mirror", "board_panel", "objects", "towel", "cushion"})
LANDMARK_TEMPLATES = ("next to the {o}", "by the {o}", "near the {o}")


@dataclass
class NavNFEpisode(ObjectNavEpisode):
    """A NAV-NF episode (see the module docstring); ``feasible`` says whether the object exists."""

    feasible: bool = True
    pair_id: str = ""
    original_object: str = ""
    reach_path: list[str] = field(default_factory=list)
    explore_path: list[str] = field(default_factory=list)
    reach_length: float = 0.0
    explore_length: float = 0.0
    room_objects: list[int] = field(default_factory=list)
    room_nodes: list[str] = field(default_factory=list)
    explore_coverage: float = 0.0
    has_landmark: bool = False
    landmark_object: int = -1
    rewrite_attempts: int = 0
    task: ClassVar[str] = "navnf"


@dataclass
class NavNFConfig:
    """How NAV-NF episodes are built."""

    graph: GraphTaskConfig = field(default_factory=lambda: GraphTaskConfig(max_steps=40))
    landmark_rate: float = 0.5
    landmark_radius: float = 2.0  # metres between the target's and the landmark's footprints
    min_coverage: float = 0.85
    #: Pairs whose explore path is shorter are dropped: a room seen whole from its first
    #: viewpoint leaves nothing to search, and with l_explore = 0 the R&F SPL term is 0 for
    #: any step taken inside the room.
    min_explore_length: float = 1e-6
    max_rewrite_attempts: int = 5
    #: With a landmark, the exact tour visits the room's viewpoints that see: ``"landmark"``
    #: (default) the landmark object, or ``"original_object"`` the feasible episode's target
    #: object (the NAV-NF paper's Algorithm 1).
    explore_targets: str = "landmark"
    #: Where the search of the explore path starts: ``"reach_end"`` (default) the reach path's
    #: end, the first viewpoint in the room; ``"path_end"`` the end of the whole reference path
    #: (the paper's Algorithm 3): the explore path is then the reference path from the reach
    #: path's end on, followed by the search from its end.
    explore_start: str = "reach_end"

    def __post_init__(self) -> None:
        if self.explore_targets not in EXPLORE_TARGETS:
            raise OptionError("explore_targets", f"must be one of {EXPLORE_TARGETS}, got {self.explore_targets!r}")
        if self.explore_start not in EXPLORE_STARTS:
            raise OptionError("explore_start", f"must be one of {EXPLORE_STARTS}, got {self.explore_start!r}")


#: :attr:`NavNFConfig.explore_targets` choices (default first).
EXPLORE_TARGETS = ("landmark", "original_object")
#: :attr:`NavNFConfig.explore_start` choices (default first).
EXPLORE_STARTS = ("reach_end", "path_end")


@dataclass
class BuildStats:
    """Counts of the NAV-NF pipeline (every field is a count)."""

    sampled: int = 0  # ObjectNav episodes drawn
    pairs: int = 0  # pairs kept
    goal_outside_room: int = 0  # reference path ends outside the target room (dropped: its instruction names that room)
    low_coverage: int = 0  # exploration coverage below min_coverage (dropped)
    trivial_explore: int = 0  # explore path shorter than min_explore_length (dropped)
    rewrite_failed: int = 0  # no verified rewrite within the attempts (dropped)
    rewrite_attempts: int = 0
    verifier_rejections: int = 0  # rewrites whose object the verifier found in the room
    landmark_pairs: int = 0
    tsp_tours: int = 0
    greedy_paths: int = 0

    def add(self, other: BuildStats) -> None:
        for k, v in asdict(other).items():
            setattr(self, k, getattr(self, k) + v)


def _footprint_gap(a: Any, b: Any) -> float:
    """Distance between two objects' axis-aligned footprints (0 when they overlap)."""
    dx = max(0.0, abs(a.position[0] - b.position[0]) - (a.size[0] + b.size[0]) / 2)
    dy = max(0.0, abs(a.position[1] - b.position[1]) - (a.size[1] + b.size[1]) / 2)
    return float(np.hypot(dx, dy))


def pick_landmark(scene: Scene, target_index: int, rng: np.random.Generator, radius: float = 2.0) -> int | None:
    """Index of an object near the target, in its room, seen from a room viewpoint, of another name; or None."""
    from lingonav.world.priors import OBJECTS

    visible, _ = object_visibility(scene)
    target = scene.objects[target_index]
    g = scene.navgraph
    assert g is not None
    in_room = g.node_rooms == target.room
    names_in_room = [scene.objects[k].name for k in room_object_indices(scene, target.room)]
    cands = []
    for k in room_object_indices(scene, target.room):
        o = scene.objects[k]
        cat = OBJECTS[o.name].category if o.name in OBJECTS else o.category
        if k == target_index or o.name == target.name or cat in NOT_LANDMARK_CATEGORIES:
            continue
        if names_in_room.count(o.name) != 1:  # "the sofa" must be one object
            continue
        if _footprint_gap(o, target) <= radius and visible[in_room, k].any():
            cands.append(k)
    return int(cands[int(rng.integers(len(cands)))]) if cands else None


def add_landmark(instruction: str, name: str, rng: np.random.Generator) -> str:
    """The instruction with "next to the <landmark>" (or a variant) appended to its goal."""
    phrase = LANDMARK_TEMPLATES[int(rng.integers(len(LANDMARK_TEMPLATES)))].format(o=object_phrase(name, rng))
    body = instruction.rstrip()
    end = "." if body.endswith(".") else ""
    return f"{body[:-1] if end else body} {phrase}{end}"


def reach_path(scene: Scene, path: Sequence[str], room: int) -> list[str] | None:
    """``path`` cut at its first viewpoint inside ``room`` (None if it never enters)."""
    g = scene.navgraph
    assert g is not None
    for k, n in enumerate(path):
        if int(g.node_rooms[g.index(n)]) == room:
            return list(path[: k + 1])
    return None


def exploration_path(scene: Scene, start: int, room: int, landmark: int | None, *, see: int | None = None) -> tuple[list[int], str]:
    """The explore walk (node indices, from ``start``) and how it was made (``"tsp"`` or ``"greedy"``).

    With a ``landmark``, the exact shortest tour over the room's viewpoints that see object
    ``see`` (default: the landmark itself), when there are 1 to ``MAX_HELD_KARP`` of them; else
    the greedy coverage explorer over the room's viewpoints.
    """
    g = scene.navgraph
    assert g is not None
    visible, _ = object_visibility(scene)
    nodes = np.flatnonzero(g.node_rooms == room)
    if landmark is not None:
        seen = landmark if see is None else see
        targets = [int(n) for n in nodes if visible[n, seen]]
        if 0 < len(targets) <= MAX_HELD_KARP:
            tour = shortest_tour(g.distances, start, targets)
            return expand_tour(g, start, tour.order), "tsp"
    return greedy_coverage_path(g, visible, start, room_object_indices(scene, room), nodes), "greedy"


def _walk_length(scene: Scene, walk: Sequence[int]) -> float:
    d = scene.navgraph.distances  # type: ignore[union-attr]
    return float(sum(d[a, b] for a, b in zip(walk[:-1], walk[1:])))


def build_navnf_pairs(
    scene: Scene, count: int, *, seed: int, split: str = "train", rewriter: Rewriter | None = None,
    verifier: Verifier | None = None, config: NavNFConfig | None = None,
) -> tuple[list[NavNFEpisode], BuildStats]:
    """Up to ``count`` feasible/infeasible pairs in ``scene`` (``2 * pairs`` episodes) and the pipeline's counts.

    ObjectNav episodes are drawn until ``count`` pairs are kept or ``4 * count`` were tried.
    """
    cfg = config or NavNFConfig()
    if scene.navgraph is None:
        raise ValueError(f"scene {scene.id!r} has no navigation graph")
    rng = np.random.default_rng(seed)
    try:
        base = sample_objectnav_episodes(scene, 4 * count, seed=seed, config=cfg.graph, split=split)
    except ValueError:
        return [], BuildStats()
    return navnf_pairs_from_objectnav(scene, base, count, rng=rng, split=split, rewriter=rewriter, verifier=verifier, config=cfg)


def navnf_pairs_from_objectnav(
    scene: Scene, base: Sequence[ObjectNavEpisode], count: int | None = None, *, rng: np.random.Generator, split: str = "train",
    rewriter: Rewriter | None = None, verifier: Verifier | None = None, config: NavNFConfig | None = None,
    pair_id: Callable[[ObjectNavEpisode, int], str] | None = None,
) -> tuple[list[NavNFEpisode], BuildStats]:
    """Feasible/infeasible pairs made from given ObjectNav episodes of ``scene`` (the pipeline of :func:`build_navnf_pairs`).

    Each episode of ``base`` needs ``target_object`` (an id of ``scene.objects``),
    ``target_room`` (the room its path ends in) and ``goal_nodes``; episodes are taken in
    order until ``count`` pairs are kept (all of them when ``count`` is None). ``pair_id``
    names pair ``k`` made from episode ``ep`` (default ``"<scene id>_nf<k:04d>"``); its
    episodes are ``"<pair id>_f"`` and ``"<pair id>_i"``. Real data (REVERIE episodes on a
    Matterport3D scan) comes in through here: see
    :func:`lingonav.datasets.formats.reverie_navnf.navnf_pairs_from_reverie`.
    """
    cfg = config or NavNFConfig()
    rw = rewriter or OfflineRewriter()
    ver = verifier or Verifier()
    g = scene.navgraph
    if g is None:
        raise ValueError(f"scene {scene.id!r} has no navigation graph")
    visible, _ = object_visibility(scene, cfg.graph.visibility_distance)
    stats = BuildStats()
    index_of = {o.id: k for k, o in enumerate(scene.objects)}
    out: list[NavNFEpisode] = []
    for ep in base:
        if count is not None and len(out) >= 2 * count:
            break
        stats.sampled += 1
        room = ep.target_room
        reach = reach_path(scene, ep.path, room)
        # The speaker names the room the path ends in; a goal viewpoint seeing the object
        # through a door would make the instruction name the wrong room.
        if reach is None or int(g.node_rooms[g.index(ep.path[-1])]) != room:
            stats.goal_outside_room += 1
            continue
        tk = index_of[ep.target_object]
        lm = pick_landmark(scene, tk, rng, cfg.landmark_radius) if rng.random() < cfg.landmark_rate else None
        instruction = ep.instruction if lm is None else add_landmark(ep.instruction, scene.objects[lm].name, rng)
        see = tk if cfg.explore_targets == "original_object" else lm
        if cfg.explore_start == "path_end":  # the paper's Algorithm 3: search from the end of the whole path
            tail = [g.index(n) for n in ep.path[len(reach) - 1 :]]
            search, how = exploration_path(scene, tail[-1], room, lm, see=see)
            walk = tail + search[1:]
        else:
            walk, how = exploration_path(scene, g.index(reach[-1]), room, lm, see=see)
        objs = room_object_indices(scene, room)
        cov = coverage(visible, walk, objs)
        if cov < cfg.min_coverage:
            stats.low_coverage += 1
            continue
        if _walk_length(scene, walk) < cfg.min_explore_length:
            stats.trivial_explore += 1
            continue
        try:
            inf = make_infeasible_instruction(
                scene, room, instruction, rw, ver, seed=int(rng.integers(2**31)), max_attempts=cfg.max_rewrite_attempts
            )
        except RewriteError:
            stats.rewrite_failed += 1
            continue
        stats.pairs += 1
        stats.rewrite_attempts += inf.attempts
        stats.verifier_rejections += len(inf.rejected)
        stats.landmark_pairs += int(lm is not None)
        stats.tsp_tours += int(how == "tsp")
        stats.greedy_paths += int(how == "greedy")
        explore_ids = [g.node_ids[i] for i in walk]
        k = len(out) // 2
        pid = f"{scene.id}_nf{k:04d}" if pair_id is None else pair_id(ep, k)
        common = dict(
            scene_id=scene.id, split=split, start_node=ep.start_node, start_heading=ep.start_heading,
            target_room=room, target_room_type=ep.target_room_type, pair_id=pid,
            original_object=ep.object_name, reach_path=reach, explore_path=explore_ids,
            reach_length=float(g.path_length(reach)), explore_length=_walk_length(scene, walk),
            room_objects=objs, room_nodes=[g.node_ids[i] for i in np.flatnonzero(g.node_rooms == room)],
            explore_coverage=cov, has_landmark=lm is not None, landmark_object=-1 if lm is None else scene.objects[lm].id,
        )  # fmt: skip
        out.append(NavNFEpisode(
            episode_id=f"{pid}_f", path=list(ep.path), instruction=instruction, distance=ep.distance,
            target_object=ep.target_object, object_name=ep.object_name, goal_nodes=list(ep.goal_nodes),
            feasible=True, **common,  # type: ignore[arg-type]
        ))  # fmt: skip
        full = reach + explore_ids[1:]
        out.append(NavNFEpisode(
            episode_id=f"{pid}_i", path=full, instruction=inf.instruction,
            distance=float(g.path_length(full)), target_object=-1, object_name=inf.new_object, goal_nodes=[],
            feasible=False, rewrite_attempts=inf.attempts, **common,  # type: ignore[arg-type]
        ))  # fmt: skip
    return out, stats


def sample_navnf_episodes(
    scene: Scene, count: int, *, seed: int, split: str = "train", config: NavNFConfig | GraphTaskConfig | None = None,
) -> list[NavNFEpisode]:
    """NAV-NF episodes of ``scene`` for a dataset (the task's registered sampler): up to
    ``ceil(count / 2)`` feasible/infeasible pairs of :func:`build_navnf_pairs` with the offline
    rewriter and the verifier, so ``count`` episodes (one more for an odd ``count``: a pair is
    never split), fewer where the pipeline drops pairs (:class:`BuildStats`: a goal seen from
    outside its room, low coverage, no verified rewrite). Deterministic in ``seed``.

    ``config``: a :class:`NavNFConfig`, or the task's :class:`GraphTaskConfig` (its sampling and
    step settings, the other NAV-NF settings at their defaults).
    """
    cfg = config if isinstance(config, NavNFConfig) else NavNFConfig() if config is None else NavNFConfig(graph=config)
    if count <= 0:
        return []
    episodes, _stats = build_navnf_pairs(scene, (count + 1) // 2, seed=seed, split=split, config=cfg)
    return episodes


# --- the batched runtime --------------------------------------------------------------------
class NavNFTaskBatch(GraphTaskBatch):
    """NAV-NF episodes on GraphSim with NOT_FOUND, ``num_slots`` at a time.

    Actions: ``k >= 0`` moves to candidate ``k``, ``GraphSim.STOP`` (-1) answers "found, it is
    here", ``GraphSim.NOT_FOUND`` (-2) answers "it is not in the room", :attr:`NOOP` stays.
    ``success`` of a finished slot is Reach&Found success: the walk visited the target room
    and the answer is correct (STOP at a goal viewpoint on a feasible episode, NOT_FOUND on an
    infeasible one). Reward: progress in graph distance to the goal viewpoints (feasible) or to the
    target room (infeasible), plus 2.5 for a correct answer.

    :meth:`observe` gives the task's sensors (:mod:`lingonav.tasks.navnf_sensors`: instruction,
    viewpoint and candidate ids, FREE, the agents' detector, the room recogniser), configured by
    ``sensors`` (default :class:`~lingonav.tasks.navnf_sensors.NavNFSensorConfig`, whose room
    recogniser is trained on first use).
    """

    task = "navnf"
    config_type = GraphTaskConfig
    allow_not_found = True

    def __init__(
        self, scenes: Mapping[str, Scene], num_slots: int, config: GraphTaskConfig | None = None,
        visual: Any = None, seed: int = 0, sensors: NavNFSensorConfig | None = None,
    ) -> None:
        super().__init__(scenes, num_slots, config=config or NavNFConfig().graph, visual=visual, seed=seed)
        self.answers: list[str] = ["none"] * self.num_slots
        self._ptr = np.zeros(self.num_slots, dtype=np.int64)  # expert: index of the last reference node reached
        self.sensors = NavNFSensors(sensors)

    def observe(self) -> dict[str, np.ndarray]:
        """Every NAV-NF observation of every slot (:meth:`lingonav.tasks.navnf_sensors.NavNFSensors.observe`)."""
        return self.sensors.observe(self, self.candidate_arrays())

    def load(self, slot: int, episode: Episode) -> None:
        if not isinstance(episode, NavNFEpisode):
            raise ValueError(f"episode {episode.episode_id!r} is a {episode.task} episode, not navnf")
        super().load(slot, episode)
        self.answers[slot] = "none"
        self._ptr[slot] = 0

    def goal_targets(self, episode: VLNEpisode) -> tuple[list[str], list[str] | None]:
        # Feasible: STOP at a goal viewpoint; infeasible: progress toward the target room, and
        # no STOP succeeds (the answer is NOT_FOUND, scored in step()).
        assert isinstance(episode, NavNFEpisode)
        if episode.feasible:
            return list(episode.goal_nodes), list(episode.goal_nodes)
        return list(episode.room_nodes), []

    def success_bonus(self) -> float:
        return 0.0  # answers are scored in score_endings (NOT_FOUND can be the right one)

    def score_endings(self, ended: np.ndarray, a: np.ndarray, rewards: np.ndarray) -> None:
        for b in np.flatnonzero(ended):
            ep = self.episodes[b]
            assert isinstance(ep, NavNFEpisode)
            g = self._sims[ep.scene_id].graph
            here = int(self._path[b, self._path_len[b] - 1])
            if a[b] == GraphSim.NOT_FOUND:
                self.answers[b] = "not_found"
                correct = not ep.feasible
            elif a[b] == GraphSim.STOP:
                self.answers[b] = "stop"
                correct = ep.feasible and bool(self._is_goal[b, here])
            else:
                correct = False
            reached = bool((g.node_rooms[self._path[b, : self._path_len[b]]] == ep.target_room).any())
            self.success[b] = correct and reached
            rewards[b] += self.config.success_bonus * float(self.success[b])

    def expert_actions(self) -> np.ndarray:
        """Along the episode's reference ``path`` (reach, then the rest to the goal or the
        explore path), then STOP (feasible) or NOT_FOUND (infeasible); off the path, the
        shortest way back to the next reference viewpoint."""
        out = np.full(self.num_slots, GraphSim.STOP, dtype=np.int64)
        for b in range(self.num_slots):
            ep = self.episodes[b]
            if self.done[b] or ep is None:
                continue
            assert isinstance(ep, NavNFEpisode)
            sim = self._sims[ep.scene_id]
            g = sim.graph
            here = int(sim.nodes[b])
            ref = [g.index(n) for n in ep.path]
            while self._ptr[b] + 1 < len(ref) and ref[self._ptr[b] + 1] == here:
                self._ptr[b] += 1
            if self._ptr[b] == len(ref) - 1 and here == ref[-1]:
                out[b] = GraphSim.STOP if ep.feasible else GraphSim.NOT_FOUND
                continue
            target = ref[min(self._ptr[b] + 1, len(ref) - 1)]
            nxt = g.shortest_path_indices(here, target)[1]
            out[b] = [c.index for c in sim.candidates(b)].index(nxt)
        return out

    def terms(self, slot: int) -> EpisodeTerms:
        """The NAV-NF metric terms of the episode in ``slot`` (finished or not)."""
        ep = self.episodes[slot]
        assert isinstance(ep, NavNFEpisode)
        scene = self.scenes[ep.scene_id]
        g = scene.navgraph
        assert g is not None
        visible, _ = object_visibility(scene)
        return episode_terms(
            self._path[slot, : self._path_len[slot]].tolist(), self.answers[slot], feasible=ep.feasible,
            room_mask=g.node_rooms == ep.target_room, goal_nodes=[g.index(n) for n in ep.goal_nodes],
            distances=g.distances, visible=visible, room_objects=ep.room_objects,
            l_reach=ep.reach_length, l_explore=ep.explore_length,
        )  # fmt: skip

    def result(self, slot: int) -> dict[str, Any]:
        rec = super().result(slot)
        ep = self.episodes[slot]
        assert isinstance(ep, NavNFEpisode)
        t = self.terms(slot)
        rec["feasible"] = ep.feasible
        rec["answer"] = t.answer
        rec["terms"] = t.as_dict()
        rec["metrics"].pop("spl", None)  # ObjectNav SPL is meaningless on infeasible episodes; see navnf_metrics
        rec["metrics"].update(
            reach_success=float(t.reached), correct=float(t.correct), coverage=t.coverage,
            p_reach=t.p_reach, p_explore=t.p_explore,
        )  # fmt: skip
        return rec


#: Metrics averaged over the infeasible episodes (:func:`lingonav.metrics.navnf.navnf_metrics`).
OVER_INFEASIBLE = frozenset({"found_sr", "coverage", "explore_length", "reach_found_spl"})


def summarize_results(results: Sequence[Mapping[str, Any]], seed: int = 0) -> dict[str, dict[str, Any]]:
    """NAV-NF's metrics of the batch's result records (the task's ``summarize``): Reach SR, Found
    SR, Reach&Found SR, Reach SPL, Reach&Found SPL, F1 of NOT_FOUND, coverage and the reach and
    explore lengths, by :func:`lingonav.metrics.navnf.summarize_navnf` over each record's ``terms``
    (formulas, sources and intervals there: Wilson for the three rates, a bootstrap stratified by
    feasibility for the rest). Each entry: ``mean``, ``lo``, ``hi``, ``method``, ``n`` (the
    episodes), ``over`` (``"infeasible"`` for the metrics averaged over the infeasible episodes,
    ``"all"`` otherwise) and ``episodes_used``. A metric undefined here (no infeasible episode)
    is left out."""
    from lingonav.metrics.navnf import summarize_navnf

    if not results:
        return {}
    terms = [r["terms"] for r in results]
    infeasible = sum(not t["feasible"] for t in terms)
    out: dict[str, dict[str, Any]] = {}
    for k, m in summarize_navnf(terms, seed=seed).items():
        if np.isfinite(m.mean):
            sub = k in OVER_INFEASIBLE
            out[k] = m.to_dict() | {"n": len(results), "over": "infeasible" if sub else "all",
                                    "episodes_used": infeasible if sub else len(results)}  # fmt: skip
    return out


def sampling_record() -> dict[str, Any]:
    """How :func:`sample_navnf_episodes` builds pairs (recorded in a generated dataset's manifest):
    the offline rewriter, the verifier's detector and the pipeline's settings."""
    from lingonav.language.verifier import DetectorConfig

    return {"rewriter": "offline", "verifier_detector": asdict(DetectorConfig()), "config": asdict(NavNFConfig()),
            "episodes": "feasible/infeasible pairs, ceil(episodes / 2) per house and split (fewer where the pipeline drops one)"}


NAVNF = register_task(TaskSpec(
    name="navnf",
    episode_type=NavNFEpisode,
    config_type=GraphTaskConfig,
    make_batch=lambda scenes, n, *, config=None, visual=None, seed=0, sensors=None: NavNFTaskBatch(
        scenes, n, config=config, visual=visual, seed=seed, sensors=sensors),
    # A checkpoint's recorded sensors (meta["sensors"]) as the batch's NavNFSensorConfig.
    sensors_from=lambda settings, houses=None, *, where="meta.sensors": sensor_config_from_settings(
        settings, houses=houses, where=where),
    # Pairs per house (offline rewriter + verifier); lingonav.datasets.navnf.generate_navnf and the
    # REVERIE pipeline build them with other rewriters. Not in `--task all` (in_datasets False).
    sample=sample_navnf_episodes,  # type: ignore[arg-type]
    kind="graph",
    actions=("STOP", "NOT_FOUND", "MOVE_TO_CANDIDATE_k"),
    success="Reach&Found: the walk entered the target room and the answer is right "
            "(STOP at a goal viewpoint if the object exists, NOT_FOUND if not)",
    sensors=OBSERVATION_KEYS,
    env_id="lingonav/NavNF-v0",
    env_entry_point="lingonav.envs.navnf_env:NavNFEnv",
    vector_entry_point="lingonav.envs.navnf_env:NavNFVectorEnv",
    reference_route=graph_route,  # type: ignore[arg-type]
    summarize=summarize_results,
    table_metrics=("reach_sr", "found_sr", "reach_found_sr", "reach_spl", "reach_found_spl", "found_f1", "coverage",
                   "reach_length", "explore_length", "steps"),
    sampling=sampling_record,
))  # fmt: skip
