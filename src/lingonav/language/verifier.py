"""The NAV-NF verifier: is a substituted object really absent from the target room?

Two checks, both must say "absent":

* **Detector** (:class:`ObjectDetector`): renders a panorama at every viewpoint of the room
  (:meth:`lingonav.sim.render.Renderer.render_panorama`, depth and object ids) and scores
  every object it shows with

      confidence = (1 - exp(-f / f0)) * clip((d_max - d) / (d_max - d_full), 0, 1)

  where ``f`` is the object's pixel fraction in the view and ``d`` its median depth
  (:func:`lingonav.sim.render.visible_objects`): a large, near object is certain; one
  seen as a few pixels, or from farther than ``d_full`` metres, less so; nothing beyond
  ``d_max``. A name counts as detected at a viewpoint when its best confidence over the
  views and over the objects of that name reaches ``threshold`` (0.7 by default).
* **Annotation**: no object of that name stands in the room or is visible within 3 m
  (:func:`lingonav.world.visibility.object_visibility`) from one of its viewpoints.

This detector is the **verifier's** alone: NAV-NF agents never see it. They perceive through
their own, separate and imperfect detector (:class:`lingonav.tasks.navnf_sensors.AgentDetector`:
its own confidence model, threshold 0.75, confusions, misses and score noise); only the
privileged oracle baseline reads this one.

When either finds the object, :func:`make_infeasible_instruction` adds it to the avoid list
and asks the rewriter again. :func:`audit` samples 5% of generated infeasible episodes and
measures the error rate against the ground truth (an object of the same name *or the same
mpcat40 category* in, or visible from, the room), for the full verifier and for the
detector alone; ``python -m lingonav.datasets.navnf audit DATA_DIR`` runs it on a
dataset written by the NAV-NF benchmark (the dataset directory is the dataset layer's,
:mod:`lingonav.datasets.navnf`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import re

import numpy as np

from lingonav.errors import OptionError
from lingonav.language.lexicon import OBJECT_SYNONYMS
from lingonav.language.rewriter import RewriteError, Rewriter, RewriteRequest, name_of
from lingonav.world.priors import OBJECTS
from lingonav.world.scene import Scene
from lingonav.world.visibility import object_visibility


@dataclass(frozen=True)
class DetectorConfig:
    """The detector's views and confidence model (see the module docstring)."""

    n_views: int = 8
    width: int = 64
    height: int = 48
    hfov_deg: float = 90.0
    camera_height: float = 1.5  # viewpoints are camera positions 1.5 m above the floor
    pixel_scale: float = 0.004  # f0: pixel fraction giving confidence 1 - 1/e at close range
    full_distance: float = 2.5  # d_full, metres
    max_distance: float = 4.0  # d_max, metres
    threshold: float = 0.7

    def __post_init__(self) -> None:
        if not 0.0 < self.threshold <= 1.0:
            raise OptionError("threshold", f"must be in (0, 1], got {self.threshold}")
        if not 0.0 < self.full_distance < self.max_distance:
            raise OptionError("full_distance/max_distance", "need 0 < full_distance < max_distance")


def detection_confidence(pixel_fraction: np.ndarray | float, distance: np.ndarray | float, config: DetectorConfig) -> np.ndarray:
    """The confidence formula of the module docstring, elementwise."""
    f = np.asarray(pixel_fraction, dtype=float)
    d = np.asarray(distance, dtype=float)
    size = 1.0 - np.exp(-f / config.pixel_scale)
    near = np.clip((config.max_distance - d) / (config.max_distance - config.full_distance), 0.0, 1.0)
    return size * near


class ObjectDetector:
    """Per-viewpoint object confidences of one scene from rendered panoramas (cached per scene).

    ``scores(node)`` maps object ids to their best confidence over the node's views and
    ``depths(node)`` to the median depth of their pixels in that view (what a depth camera
    beside the detector reports); the whole graph is rendered once, on first use (a few tens
    of milliseconds per house).
    """

    def __init__(self, scene: Scene, config: DetectorConfig | None = None) -> None:
        self.scene = scene
        self.config = config or DetectorConfig()
        key = ("navnf_detector", self.config)
        if key not in scene.cache:
            scene.cache[key] = self._compute()
        self._scores: list[dict[int, float]]
        self._depths: list[dict[int, float]]
        self._scores, self._depths = scene.cache[key]
        self._names = {o.id: o.name for o in scene.objects}

    def _compute(self) -> tuple[list[dict[int, float]], list[dict[int, float]]]:
        from lingonav.sim.render import RenderConfig, Renderer

        g = self.scene.navgraph
        if g is None:
            raise ValueError(f"scene {self.scene.id!r} has no navigation graph")
        c = self.config
        r = Renderer(
            self.scene,
            RenderConfig(width=c.width, height=c.height, hfov_deg=c.hfov_deg, camera_height=c.camera_height,
                         outputs=("depth", "semantic_object")),
        )  # fmt: skip
        out: list[dict[int, float]] = []
        depths: list[dict[int, float]] = []
        chunk = 64
        for s in range(0, len(g), chunk):
            pos = g.positions[s : s + chunk, :2]
            pano = r.render_panorama(pos, np.zeros(len(pos)), c.n_views)
            per_view = r.visible_objects(pano["semantic_object"], pano["depth"])
            for b in range(len(pos)):
                best: dict[int, float] = {}
                depth: dict[int, float] = {}
                for view in per_view[b * c.n_views : (b + 1) * c.n_views]:
                    for oid, (frac, dist) in view.items():
                        conf = float(detection_confidence(frac, dist, c))
                        prev = best.get(oid, 0.0)
                        if conf > prev or (conf == prev > 0.0 and dist < depth[oid]):
                            best[oid] = conf
                            depth[oid] = float(dist)
                out.append(best)
                depths.append(depth)
        return out, depths

    def scores(self, node: int) -> dict[int, float]:
        """``{object id: confidence}`` at node index ``node`` (objects never seen are absent)."""
        return self._scores[node]

    def depths(self, node: int) -> dict[int, float]:
        """``{object id: metres}``: the median depth of each object's pixels in the view that gave its score."""
        return self._depths[node]

    def sightings(self, node: int) -> dict[str, tuple[float, ...]]:
        """``{name: depths}`` of the names detected at ``node`` (confidence at least the
        threshold): the depth in metres of every detected object of that name, nearest first."""
        t = self.config.threshold
        out: dict[str, list[float]] = {}
        for oid, c in self._scores[node].items():
            name = self._names.get(oid)
            if name is not None and c >= t:
                out.setdefault(name, []).append(self._depths[node].get(oid, float("inf")))
        return {n: tuple(sorted(d)) for n, d in out.items()}

    def name_confidence(self, node: int, name: str) -> float:
        """Best confidence of any object called ``name`` at node index ``node``."""
        return max((c for oid, c in self._scores[node].items() if self._names.get(oid) == name), default=0.0)

    def detected(self, node: int, name: str) -> bool:
        return self.name_confidence(node, name) >= self.config.threshold

    def detected_names(self, node: int) -> set[str]:
        """Names detected at ``node`` (confidence at least the threshold)."""
        t = self.config.threshold
        return {self._names[oid] for oid, c in self._scores[node].items() if c >= t and oid in self._names}


def room_nodes(scene: Scene, room: int) -> np.ndarray:
    """Node indices of the viewpoints inside room ``room``."""
    assert scene.navgraph is not None
    return np.flatnonzero(scene.navgraph.node_rooms == room)


def room_object_indices(scene: Scene, room: int) -> list[int]:
    """Indices (into ``scene.objects``) of the objects standing in room ``room``."""
    return [k for k, o in enumerate(scene.objects) if o.room == room]


def objects_seen_from_room(scene: Scene, room: int, max_distance: float = 3.0) -> list[int]:
    """Indices of every object in the room or visible within ``max_distance`` from one of its viewpoints."""
    visible, _ = object_visibility(scene, max_distance)
    nodes = room_nodes(scene, room)
    seen = visible[nodes].any(axis=0) if len(nodes) else np.zeros(len(scene.objects), dtype=bool)
    return sorted(set(np.flatnonzero(seen).tolist()) | set(room_object_indices(scene, room)))


@dataclass(frozen=True)
class Verdict:
    """The verifier's answer for one (room, object name)."""

    present: bool
    by_detector: bool
    by_annotation: bool
    max_confidence: float


_WORD_EDGE = re.compile(r"^\W+|\W+$")


def phrase_words(text: str) -> list[str]:
    """The lower-cased words of ``text``, punctuation trimmed from each."""
    return [w for w in (_WORD_EDGE.sub("", t).lower() for t in text.split()) if w]


def name_forms(name: str) -> set[str]:
    """The phrases that name the same object as ``name``: itself (lower-cased, punctuation
    trimmed), its fine name (``name_of``: "fridge" -> "refrigerator") and that name's synonyms
    (:data:`lingonav.language.lexicon.OBJECT_SYNONYMS`)."""
    n = " ".join(phrase_words(name))
    canon = name_of(n) or n
    return {n, canon, *OBJECT_SYNONYMS.get(canon, ())}


def _contains(a: str, b: str) -> bool:
    return f" {b} " in f" {a} "


def object_names_match(a: str, b: str) -> bool:
    """Whether names ``a`` and ``b`` denote the same object for an absence check: a shared form
    (:func:`name_forms`), or one form containing the other as whole words ("antique sofa" /
    "sofa", "lamp" / "floor lamp"). Categories are not compared here (the offline rewriter
    already avoids the categories it sees; the audit compares them)."""
    fa, fb = name_forms(a), name_forms(b)
    return bool(fa & fb) or any(_contains(x, y) or _contains(y, x) for x in fa for y in fb)


class Verifier:
    """Checks absence with the detector and the annotations (see the module docstring)."""

    def __init__(self, config: DetectorConfig | None = None, *, use_detector: bool = True, use_annotations: bool = True) -> None:
        self.config = config or DetectorConfig()
        self.use_detector = use_detector
        self.use_annotations = use_annotations

    def check(self, scene: Scene, room: int, name: str) -> Verdict:
        nodes = room_nodes(scene, room)
        conf = 0.0
        if self.use_detector and len(nodes):
            det = ObjectDetector(scene, self.config)
            same = {o.id for o in scene.objects if object_names_match(name, o.name)}
            conf = max((c for n in nodes for oid, c in det.scores(int(n)).items() if oid in same), default=0.0)
        by_det = self.use_detector and conf >= self.config.threshold
        # By name, not exact string: an LLM's "antique sofa" is there when a sofa is.
        by_ann = self.use_annotations and any(object_names_match(name, scene.objects[k].name)
                                              for k in objects_seen_from_room(scene, room))
        return Verdict(bool(by_det or by_ann), bool(by_det), bool(by_ann), float(conf))


@dataclass
class InfeasibleResult:
    """The outcome of the rewrite-verify loop for one instruction."""

    instruction: str
    new_object: str
    verb: str
    attempts: int
    rejected: list[str] = field(default_factory=list)  # names the verifier found in the room


def make_infeasible_instruction(
    scene: Scene, room: int, instruction: str, rewriter: Rewriter, verifier: Verifier, *, seed: int, max_attempts: int = 5,
) -> InfeasibleResult:
    """Rewrite ``instruction`` until the verifier finds the new object absent from ``room``.

    The avoid list starts with the names of every object in, or visible from, the room; each
    object the verifier finds joins it before the next attempt. Raises :class:`RewriteError`
    after ``max_attempts`` rejected rewrites.
    """
    avoid = sorted({scene.objects[k].name for k in objects_seen_from_room(scene, room)})
    rejected: list[str] = []
    room_type = scene.room(room).type
    for attempt in range(1, max_attempts + 1):
        rw = rewriter.rewrite(RewriteRequest(instruction, room_type, tuple(avoid), seed=seed + 7919 * attempt))
        verdict = verifier.check(scene, room, rw.new_object)
        if not verdict.present:
            return InfeasibleResult(rw.instruction, rw.new_object, rw.verb, attempt, rejected)
        rejected.append(rw.new_object)
        avoid.append(rw.new_object)
    raise RewriteError(f"scene {scene.id!r} room {room}: every rewrite named an object that is there ({rejected})")


# --- audit ----------------------------------------------------------------------------------
def truly_present(scene: Scene, room: int, name: str) -> bool:
    """Ground truth of the audit: an object of this name or of its mpcat40 category in, or visible from, the room."""
    cat = OBJECTS[name].category if name in OBJECTS else None
    for k in objects_seen_from_room(scene, room):
        o = scene.objects[k]
        if o.name == name or (cat is not None and o.category == cat):
            return True
    return False


@dataclass
class AuditReport:
    """Error rates of the verification on a sample of infeasible episodes."""

    population: int
    sampled: int
    errors: int  # sampled episodes whose object is in fact there (the shipped pipeline)
    error_rate: float
    detector_only_errors: int  # errors a detector-only verifier would have let through
    detector_only_error_rate: float
    sampled_ids: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def audit(
    episodes: Sequence[Any], scenes: Mapping[str, Scene], *, fraction: float = 0.05, seed: int = 0,
    config: DetectorConfig | None = None,
) -> AuditReport:
    """Sample ``fraction`` (at least one) of the infeasible episodes and check them against the ground truth.

    ``errors`` counts sampled episodes whose substituted object is in fact there (an object
    of that name or category in, or visible from, the target room); the detector-only
    column re-verifies the same objects without the annotation check, and counts the
    objects the detector misses *or* whose category twin (a bar stool for "stool") it
    cannot tell apart.
    """
    if not 0.0 < fraction <= 1.0:
        raise OptionError("--fraction", f"must be in (0, 1], got {fraction}")
    pool = [e for e in episodes if not getattr(e, "feasible", True)]
    if not pool:
        raise OptionError("episodes", "no infeasible episodes to audit")
    rng = np.random.default_rng(seed)
    n = max(1, int(round(fraction * len(pool))))
    pick = sorted(rng.choice(len(pool), size=n, replace=False).tolist())
    det_only = Verifier(config, use_annotations=False)
    errors = det_errors = 0
    ids = []
    for k in pick:
        e = pool[k]
        scene = scenes[e.scene_id]
        truth = truly_present(scene, e.target_room, e.object_name)
        errors += int(truth)
        det_errors += int(truth or _category_twin_missed(scene, e.target_room, e.object_name, det_only))
        ids.append(e.episode_id)
    return AuditReport(len(pool), n, errors, errors / n, det_errors, det_errors / n, ids)


def _category_twin_missed(scene: Scene, room: int, name: str, det_only: Verifier) -> bool:
    """Whether an object of ``name``'s category is there but a detector-only check of ``name`` passes."""
    cat = OBJECTS[name].category if name in OBJECTS else None
    twins = {scene.objects[k].name for k in objects_seen_from_room(scene, room) if scene.objects[k].category == cat}
    return bool(twins) and not any(det_only.check(scene, room, t).present for t in twins)
