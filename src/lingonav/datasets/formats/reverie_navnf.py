"""NAV-NF on real data: REVERIE episodes and object boxes on Matterport3D scans.

NAV-NF (:mod:`lingonav.tasks.navnf`) needs, per episode, the target room's viewpoints and
the objects in that room. On a real scan they come from three files:

* the connectivity graph (:mod:`lingonav.datasets.formats.mp3d`): viewpoints and edges;
* the house segmentation (:mod:`lingonav.datasets.formats.mp3d_regions`): the region (room)
  of every viewpoint, and its type from the region label;
* REVERIE's box files (:mod:`lingonav.datasets.formats.reverie`): the objects within 3 m of
  every viewpoint, their names and the views that show them.

:func:`scene_from_reverie` turns them into a :class:`~lingonav.world.scene.Scene`:

* **rooms** are the regions (polygon: the region's bounding box from its ``R`` line, or,
  for JSON regions, the box around its viewpoints grown by 0.5 m); ``navgraph.node_rooms``
  is each viewpoint's region (-1 where it has none);
* **objects** are the objects the box files show from at least one graph viewpoint, with
  ``id`` = REVERIE's ``objId``, ``name`` = the box name (``#`` as spaces, lower case) and
  ``category`` its mpcat40 class (the ``C`` line's when the house file has ``O``/``C`` lines
  and it is not a vague one such as ``misc``, else :func:`object_category`, ``"misc"`` where
  the name does not map);
* **visibility** is REVERIE's annotation itself, stored in ``scene.meta`` under
  :data:`lingonav.world.visibility.VISIBLE_OBJECTS_KEY`, so that
  :func:`~lingonav.world.visibility.object_visibility`, the explorers, coverage, the verifier
  and the metrics use exactly "the box file of viewpoint v lists object o";
* **positions** are exact where the house file has the object's ``O`` line (its oriented box
  centre, and the axis-aligned extents of that box as ``size``, its region as ``room``).
  Otherwise they are *approximated* (:func:`estimate_object_position`): from each viewpoint
  that sees the object, a horizontal ray along the heading of its box centre (the view's
  heading plus the box centre's offset in the 640 x 480, 60-degree-VFOV view); the object is
  put at the least-squares meeting point of the rays when there are two or more that meet in
  front of every viewpoint within 3.5 m of each, else at the mean of the points 1.5 m along
  each ray. Height is the viewpoints' camera height minus 1.5 m (the floor) plus half the
  object's height; ``size`` is the lingonav prior of the name where it has one, else 0.5 m.
  The room is the region, among those of the seeing viewpoints, whose box contains the
  estimate, else the one most of them stand in (then the one nearest the estimate). Positions
  only matter for landmark picking and for the ``distance`` array; visibility never uses them.

:func:`navnf_pairs_from_reverie` then makes feasible/infeasible pairs from the REVERIE
episodes of that scan, one pair per instruction (pair id = REVERIE's ``instr_id``): the
target room is the region of the path's last viewpoint, the feasible episode is the REVERIE
episode itself (goal viewpoints: those whose box file lists the target), and the infeasible
twin names an object that is neither in the room nor visible from it, rewritten by
:class:`ReverieRewriter` and checked by :class:`AnnotationVerifier` (scans have no geometry
to render for the detector). :func:`build_reverie_navnf` does it for every scan and split, and
``lingonav data reverie-navnf`` writes the result as a dataset that
:func:`lingonav.datasets.navnf.read_navnf_dataset` reads.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from lingonav.datasets.formats.mp3d_regions import HouseRegions, node_regions
from lingonav.datasets.formats.reverie import REVERIE_VISIBLE_DISTANCE, ReverieEpisode, ReverieObjects
from lingonav.datasets.formats.views import IMAGE_HEIGHT, IMAGE_WIDTH, VFOV_DEG, view_heading
from lingonav.errors import FormatError, OptionError
from lingonav.language.lexicon import OBJECT_SYNONYMS, object_phrase, verbs_for
from lingonav.language.rewriter import ALL_VERBS, OfflineRewriter, Rewrite, RewriteError, RewriteRequest, Rewriter, name_of
from lingonav.language.verifier import Verdict, Verifier, objects_seen_from_room
from lingonav.tasks.episode import ObjectNavEpisode
from lingonav.tasks.navnf import NAVNF_SPLITS, BuildStats, NavNFConfig, NavNFEpisode, navnf_pairs_from_objectnav
from lingonav.world.navgraph import NavGraph
from lingonav.world.priors import OBJECTS
from lingonav.world.scene import Room, Scene, SceneObject
from lingonav.world.visibility import VISIBLE_OBJECTS_KEY
from lingonav.world.vocab import MPCAT40_INDEX

#: Camera height above the floor assumed for the approximate object heights (metres).
CAMERA_HEIGHT = 1.5
#: Distance along a single sight ray at which an object is placed when rays do not meet (metres).
DEFAULT_RANGE = 1.5
#: Size of an object whose name has no lingonav prior (metres).
DEFAULT_SIZE = 0.5
#: Categories too vague for the category rule of :class:`AnnotationVerifier`.
VAGUE_CATEGORIES = frozenset({"void", "misc", "unlabeled"})

#: Raw Matterport3D / REVERIE names (and their common variants) whose mpcat40 class is not
#: found by the rules of :func:`object_category`.
RAW_CATEGORIES: dict[str, str] = {
    "lamp": "lighting", "light": "lighting", "chandelier": "lighting", "sconce": "lighting", "light fixture": "lighting",
    "couch": "sofa", "settee": "sofa", "armchair": "chair", "stool": "stool", "bench": "seating", "pouf": "seating",
    "pillow": "cushion", "throw pillow": "cushion", "painting": "picture", "photo": "picture", "poster": "picture",
    "art": "picture", "artwork": "picture", "photograph": "picture", "frame": "picture", "picture frame": "picture",
    "drape": "curtain", "drapes": "curtain", "blind": "blinds", "shade": "blinds", "fridge": "appliances",
    "refrigerator": "appliances", "oven": "appliances", "stove": "appliances", "microwave": "appliances",
    "washer": "appliances", "dryer": "appliances", "dishwasher": "appliances", "television": "tv_monitor",
    "tv": "tv_monitor", "monitor": "tv_monitor", "screen": "tv_monitor", "computer": "objects", "tub": "bathtub",
    "bath": "bathtub", "jacuzzi": "bathtub", "basin": "sink", "faucet": "sink", "tap": "sink", "shelf": "shelving",
    "shelves": "shelving", "bookshelf": "shelving", "bookcase": "shelving", "rack": "shelving", "dresser": "chest_of_drawers",
    "drawer": "chest_of_drawers", "drawers": "chest_of_drawers", "nightstand": "chest_of_drawers",
    "night stand": "chest_of_drawers", "wardrobe": "furniture", "closet": "furniture", "desk": "table",
    "island": "counter", "countertop": "counter", "worktop": "counter", "stair": "stairs", "staircase": "stairs",
    "step": "stairs", "steps": "stairs", "banister": "railing", "handrail": "railing", "rail": "railing",
    "pillar": "column", "flower": "plant", "flowers": "plant", "tree": "plant", "vase": "objects", "rug": "objects",
    "mat": "objects", "carpet": "objects", "clock": "objects", "book": "objects", "books": "objects",
    "basket": "objects", "box": "objects", "bin": "objects", "trash can": "objects", "bottle": "objects",
    "jacket": "clothes", "coat": "clothes", "shirt": "clothes", "dress": "clothes", "whiteboard": "board_panel",
    "board": "board_panel", "panel": "board_panel", "treadmill": "gym_equipment", "exercise machine": "gym_equipment",
    "doorway": "door", "doorframe": "door", "door frame": "door", "window frame": "window", "skylight": "window",
    "bed frame": "bed", "headboard": "bed", "cot": "bed", "crib": "bed", "toilet paper": "objects",
}  # fmt: skip


def normalize_name(name: str) -> str:
    """A REVERIE / MP3D object name as lingonav writes it: ``#`` and ``_`` as spaces, lower case, single spaces."""
    return " ".join(name.replace("#", " ").replace("_", " ").lower().split())


def object_category(name: str) -> str:
    """The mpcat40 class of an object name, or ``"misc"`` when it does not map.

    In order: a fine name of :data:`lingonav.world.priors.OBJECTS` (or a synonym of one), an
    mpcat40 class name itself, :data:`RAW_CATEGORIES`, the same for the name without a
    plural ``s``, then the same for the name's last words (``"bath towel"`` -> ``towel``,
    ``"door frame"`` -> ``door``), shortest tail last.
    """
    n = normalize_name(name)
    if not n:
        return "misc"
    words = n.split()
    for k in range(len(words)):
        tail = " ".join(words[k:])
        for cand in (tail, tail[:-1] if tail.endswith("s") and len(tail) > 3 else None):
            if not cand:
                continue
            fine = cand if cand in OBJECTS else name_of(cand)
            if fine is not None and fine in OBJECTS:
                return OBJECTS[fine].category
            if cand.replace(" ", "_") in MPCAT40_INDEX:
                return cand.replace(" ", "_")
            if cand in RAW_CATEGORIES:
                return RAW_CATEGORIES[cand]
    # "picture of a dog", "door to the garden": the head word before a preposition.
    for prep in (" of ", " on ", " in ", " with ", " to ", " for "):
        if prep in f" {n} ":
            head = f" {n} ".split(prep)[0].strip()
            if head and head != n:
                return object_category(head)
    return "misc"


# --- positions --------------------------------------------------------------------------------
def _focal() -> float:
    return (IMAGE_HEIGHT / 2) / math.tan(math.radians(VFOV_DEG) / 2)


def sight_heading(view: int, box: Sequence[float]) -> float:
    """Absolute heading (radians) of the centre of ``box`` (``[x, y, w, h]``) in discretised view ``view``."""
    x, _, w, _ = (float(v) for v in box)
    return float(view_heading(int(view))) + math.atan2(x + w / 2 - IMAGE_WIDTH / 2, _focal())


def estimate_object_position(
    positions: np.ndarray, headings: Sequence[float], *, max_distance: float = REVERIE_VISIBLE_DISTANCE + 0.5
) -> tuple[float, float]:
    """Horizontal ``(x, y)`` of an object seen from viewpoints ``positions`` (``(K, 2)`` or ``(K, 3)``) along ``headings``.

    The least-squares meeting point of the rays when ``K >= 2``, the rays are not parallel,
    and the point lies in front of every viewpoint within ``max_distance``; else the mean of
    the points :data:`DEFAULT_RANGE` metres along each ray (see the module docstring).
    """
    p = np.asarray(positions, dtype=float).reshape(len(headings), -1)[:, :2]
    h = np.asarray(headings, dtype=float)
    d = np.stack([np.sin(h), np.cos(h)], axis=1)
    if len(p) >= 2:
        proj = np.eye(2)[None] - d[:, :, None] * d[:, None, :]
        a = proj.sum(axis=0)
        b = np.einsum("kij,kj->i", proj, p)
        if np.linalg.eigvalsh(a)[0] > 1e-3:
            x = np.linalg.solve(a, b)
            t = np.einsum("kj,kj->k", x[None] - p, d)
            if np.all(t > 0) and np.all(np.linalg.norm(x[None] - p, axis=1) <= max_distance):
                return float(x[0]), float(x[1])
    q = (p + DEFAULT_RANGE * d).mean(axis=0)
    return float(q[0]), float(q[1])


def _circular_mean(angles: Sequence[float]) -> float:
    a = np.asarray(angles, dtype=float)
    return float(math.atan2(np.sin(a).sum(), np.cos(a).sum()))


def _in_box(bbox: tuple[float, ...] | None, x: float, y: float, z: float) -> bool:
    if bbox is None:
        return False
    xlo, ylo, zlo, xhi, yhi, zhi = bbox
    return xlo <= x <= xhi and ylo <= y <= yhi and zlo - 1.0 <= z <= zhi + 1.0


# --- the scene --------------------------------------------------------------------------------
def scene_from_reverie(
    graph: NavGraph, regions: HouseRegions, objects: ReverieObjects, scan: str | None = None
) -> Scene:
    """A graph-only :class:`Scene` of a real scan with rooms, objects and REVERIE's visibility (module docstring).

    ``scan`` defaults to ``regions.scan`` or the graph's scan; the scene id is the scan id.
    The graph is copied (``node_rooms`` set); ``graph`` itself is left as it is.
    """
    sid = str(scan or regions.scan or graph.meta.get("scan") or "scan")
    node_rooms, region_of = node_regions(graph, regions)
    g = NavGraph(
        graph.node_ids, graph.positions, graph.edge_list(), graph.edge_weights(), node_rooms=node_rooms,
        meta={**graph.meta, "scan": sid},
    )  # fmt: skip
    rooms: list[Room] = []
    for idx in sorted(region_of):
        r = region_of[idx]
        nodes = np.flatnonzero(node_rooms == idx)
        if r.bbox is not None:
            x0, y0, _, x1, y1, _ = r.bbox
        elif len(nodes):
            x0, y0 = (g.positions[nodes, :2].min(axis=0) - 0.5).tolist()
            x1, y1 = (g.positions[nodes, :2].max(axis=0) + 0.5).tolist()
        else:
            continue  # a JSON region none of whose viewpoints is in the graph
        rooms.append(Room(idx, r.type, [[x0, y0], [x1, y0], [x1, y1], [x0, y1]], floor=r.level, name=f"region {idx} ({r.label})"))
    room_ids = {r.id for r in rooms}
    # Sightings: graph viewpoints whose box file shows the object in at least one view.
    sightings: dict[int, list[tuple[int, float]]] = {}
    names: dict[int, str] = {}
    visible: dict[str, list[int]] = {}
    for vp, boxes in sorted(objects.boxes.get(sid, {}).items()):
        if vp not in g:
            continue
        i = g.index(vp)
        seen = []
        for oid, box in boxes.items():
            names.setdefault(oid, normalize_name(box.name))
            if not box.visible_pos:
                continue
            seen.append(oid)
            sightings.setdefault(oid, []).append((i, _circular_mean([sight_heading(v, b) for v, b in zip(box.visible_pos, box.bbox2d)])))
        if seen:
            visible[vp] = sorted(seen)
    out: list[SceneObject] = []
    exact = 0
    for oid in sorted(sightings):
        name = names[oid]
        seen_from = [i for i, _ in sightings[oid]]
        house = regions.objects.get(oid)
        cat = regions.object_category(oid) if house is not None else None
        if cat not in MPCAT40_INDEX or (cat in VAGUE_CATEGORIES and object_category(name) not in VAGUE_CATEGORIES):
            cat = object_category(name)
        if house is not None:
            exact += 1
            pos = tuple(float(v) for v in house.center)
            size = house.extents()
            room = house.region if house.region in room_ids else -1
        else:
            x, y = estimate_object_position(g.positions[seen_from], [h for _, h in sightings[oid]])
            prior = OBJECTS.get(name) or OBJECTS.get(name_of(name) or "")
            size = prior.size if prior is not None else (DEFAULT_SIZE,) * 3
            z = float(g.positions[seen_from, 2].mean()) - CAMERA_HEIGHT + size[2] / 2
            pos = (x, y, z)
            room = -1
        if room < 0:
            room = _object_room(g, region_of, room_ids, seen_from, pos)
        out.append(SceneObject(int(oid), name, cat, pos, (float(size[0]), float(size[1]), float(size[2])), int(room)))  # type: ignore[arg-type]
    meta: dict[str, Any] = {
        "source": "reverie", "scan": sid, "graph_source": graph.meta.get("source"), "regions_source": regions.source,
        VISIBLE_OBJECTS_KEY: {"max_distance": REVERIE_VISIBLE_DISTANCE, "source": "REVERIE BBoxes", "viewpoints": visible},
        "object_positions": {"house": exact, "estimated": len(out) - exact},
        "viewpoints_without_room": int((node_rooms < 0).sum()),
    }  # fmt: skip
    return Scene(
        id=sid, kind="mp3d", resolution=1.0, origin=(0.0, 0.0),
        occupancy=np.zeros((0, 0), dtype=np.uint8), room_ids=np.zeros((0, 0), dtype=np.int16),
        rooms=rooms, objects=out, navgraph=g, meta=meta,
    )  # fmt: skip


def _object_room(g: NavGraph, region_of: Mapping[int, Any], room_ids: set[int], seen_from: list[int], pos: tuple[float, ...]) -> int:
    regs = [int(g.node_rooms[i]) for i in seen_from if int(g.node_rooms[i]) in room_ids]
    if not regs:
        return -1
    cands = sorted(set(regs))
    inside = [r for r in cands if _in_box(region_of[r].bbox, *pos[:3])]
    if len(inside) == 1:
        return inside[0]
    pool = inside or cands
    xy = np.asarray(pos[:2])

    def key(r: int) -> tuple[int, float, int]:
        near = min(float(np.linalg.norm(g.positions[i, :2] - xy)) for i in seen_from if int(g.node_rooms[i]) == r)
        return (-regs.count(r), near, r)

    return min(pool, key=key)


# --- rewriting and verifying on real scans ----------------------------------------------------
def _category_mates(avoid: Sequence[str]) -> list[str]:
    cats = {object_category(a) for a in avoid} - VAGUE_CATEGORIES
    return sorted(n for n, o in OBJECTS.items() if o.category in cats)


class ReverieRewriter(OfflineRewriter):
    """The offline rewriter for human instructions whose target object is known.

    ``targets`` maps an instruction to its target's name (REVERIE's box name).
    :func:`navnf_pairs_from_reverie` fills it. When the instruction mentions the target
    (``"the [up to two words] <name>"``, a synonym, or the name's last word; the last
    mention counts), that mention is replaced by the new object, and a verb of
    :data:`lingonav.language.rewriter.ALL_VERBS` right before it by a verb that fits the new
    object; another verb ("find", "touch") is kept. Otherwise it falls back to
    :class:`OfflineRewriter` (the last "<verb> the <known object>" phrase). The avoid list is
    widened with every lingonav name of the mpcat40 class of an avoided name
    (:func:`object_category`), so a room with a "lamp" never gets a "floor lamp".
    """

    name = "offline"

    def __init__(self, targets: Mapping[str, str] | None = None) -> None:
        self.targets: dict[str, str] = dict(targets or {})

    def _target(self, instruction: str) -> str | None:
        if instruction in self.targets:
            return self.targets[instruction]
        for text, name in self.targets.items():  # a landmark appended to the instruction
            if instruction.startswith(text.rstrip(".")):
                return name
        return None

    def rewrite(self, request: RewriteRequest) -> Rewrite:
        target = self._target(request.instruction)
        avoid = tuple(request.avoid) + ((target,) if target else ())
        avoid += tuple(_category_mates(avoid))
        req = RewriteRequest(request.instruction, request.room_type, avoid, request.seed)
        span = _mention(request.instruction, target) if target else None
        if span is None:
            return super().rewrite(req)
        start, end, old = span
        names, weights = self.candidates(req.room_type, req.avoid)
        if not names:
            raise RewriteError(f"no object left to substitute in a {req.room_type} (avoid list of {len(req.avoid)})")
        rng = np.random.default_rng(req.seed)
        new = names[int(rng.choice(len(names), p=weights / weights.sum()))]
        phrase = object_phrase(new, rng)
        text = request.instruction
        before = text[:start]
        verb = ""
        low = before.lower()
        for v in ALL_VERBS:  # longest first
            if low.endswith(v + " ") and (len(low) == len(v) + 1 or not low[-len(v) - 2].isalnum()):
                verbs = verbs_for(new, OBJECTS[new].category)
                verb = verbs[int(rng.integers(len(verbs)))]
                before = before[: len(before) - len(v) - 1] + verb + " "
                break
        new_text = before + f"the {phrase}" + text[end:]
        if text[:1].isupper():
            new_text = new_text[0].upper() + new_text[1:]
        return Rewrite(new_text, old, new, verb, self.name)


def _mention(text: str, target: str) -> tuple[int, int, str] | None:
    """``(start, end, phrase)`` of the last "the [w [w]] <target>" in ``text`` (target, synonym or last word)."""
    name = normalize_name(target)
    fine = name if name in OBJECTS else name_of(name)
    phrases = [name, *(OBJECT_SYNONYMS.get(fine or "", ())), *([name.split()[-1]] if len(name.split()) > 1 else [])]
    for ph in dict.fromkeys(p for p in phrases if len(p) >= 2):
        body = r"\s+".join(re.escape(w) for w in ph.split())
        pat = re.compile(r"\bthe\s+(?:[a-z-]+\s+){0,2}?" + body + r"(?:e?s)?\b", re.IGNORECASE)
        found = list(pat.finditer(text))
        if found:
            m = found[-1]
            return m.start(), m.end(), m.group(0)[4:].strip()
    return None


class AnnotationVerifier(Verifier):
    """The verifier for scans without geometry: annotations only, plus the category rule.

    A name counts as present when an object of that name, *or of the same mpcat40 class*
    (:func:`object_category`; vague classes excepted), is in the room or visible from one of
    its viewpoints by REVERIE's boxes: the ground truth of
    :func:`lingonav.language.verifier.audit`. There is no detector: nothing to render.
    """

    def __init__(self, *, category_rule: bool = True) -> None:
        super().__init__(use_detector=False, use_annotations=True)
        self.category_rule = category_rule

    def check(self, scene: Scene, room: int, name: str) -> Verdict:
        v = super().check(scene, room, name)
        if v.present or not self.category_rule:
            return v
        cat = object_category(name)
        if cat in VAGUE_CATEGORIES:
            return v
        if any(scene.objects[k].category == cat for k in objects_seen_from_room(scene, room)):
            return Verdict(True, False, True, 0.0)
        return v


# --- pairs ------------------------------------------------------------------------------------
@dataclass
class ReverieNavNFStats:
    """Counts of :func:`navnf_pairs_from_reverie` (instructions, except ``episodes`` and ``scans_skipped``).

    ``build`` holds the NAV-NF pipeline's own counts (:class:`lingonav.tasks.navnf.BuildStats`).
    """

    episodes: int = 0  # REVERIE records of the scan
    instructions: int = 0  # their instructions (one ObjectNav episode each)
    path_not_in_graph: int = 0  # a path viewpoint is not in the graph, or two consecutive ones are not joined
    target_not_seen: int = 0  # no graph viewpoint's box file shows the target
    end_not_seeing_target: int = 0  # the path's last viewpoint does not see the target (REVERIE's success rule fails)
    goal_room_unknown: int = 0  # the path's last viewpoint is in no region
    scans_skipped: int = 0  # scans without a graph or regions (with skip_missing)
    build: BuildStats = field(default_factory=BuildStats)

    def add(self, other: ReverieNavNFStats) -> None:
        for k, v in asdict(other).items():
            if k != "build":
                setattr(self, k, getattr(self, k) + v)
        self.build.add(other.build)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def objectnav_from_reverie_scan(
    scene: Scene, episodes: Sequence[ReverieEpisode], objects: ReverieObjects, *, split: str = "val_unseen",
    stats: ReverieNavNFStats | None = None,
) -> list[ObjectNavEpisode]:
    """One ObjectNav episode per instruction of the REVERIE ``episodes`` of ``scene``'s scan that NAV-NF can use.

    ``episode_id`` is the ``instr_id``; ``target_room`` the region of the path's last
    viewpoint; ``goal_nodes`` the graph viewpoints that see the target. Episodes that cannot
    be used are counted in ``stats`` (see :class:`ReverieNavNFStats`).
    """
    st = stats if stats is not None else ReverieNavNFStats()
    g = scene.navgraph
    if g is None:
        raise ValueError(f"scene {scene.id!r} has no navigation graph")
    scan = str(scene.meta.get("scan", scene.id))
    by_id = {o.id: o for o in scene.objects}
    rooms = {r.id: r for r in scene.rooms}
    out: list[ObjectNavEpisode] = []
    for e in episodes:
        if e.scan != scan:
            continue
        n = len(e.instructions)
        st.episodes += 1
        st.instructions += n
        try:
            length = g.path_length(e.path) if all(v in g for v in e.path) else None
        except ValueError:
            length = None
        if length is None:
            st.path_not_in_graph += n
            continue
        if e.obj_id not in by_id:
            st.target_not_seen += n
            continue
        goals = [v for v in objects.viewpoints_seeing(scan, e.obj_id) if v in g]
        if e.path[-1] not in goals:
            st.end_not_seeing_target += n
            continue
        room = int(g.node_rooms[g.index(e.path[-1])])
        if room not in rooms:
            st.goal_room_unknown += n
            continue
        for k, text in enumerate(e.instructions):
            out.append(ObjectNavEpisode(
                episode_id=f"{e.id}_{k}", scene_id=scene.id, split=split, start_node=e.path[0], start_heading=e.heading,
                path=list(e.path), instruction=text, distance=float(e.distance or length), target_object=e.obj_id,
                object_name=by_id[e.obj_id].name, target_room=room, target_room_type=rooms[room].type, goal_nodes=list(goals),
            ))  # fmt: skip
    return out


def navnf_pairs_from_reverie(
    scene: Scene, episodes: Sequence[ReverieEpisode], objects: ReverieObjects, *, seed: int = 0, split: str = "val_unseen",
    rewriter: Rewriter | None = None, verifier: Verifier | None = None, config: NavNFConfig | None = None,
    max_pairs: int | None = None,
) -> tuple[list[NavNFEpisode], ReverieNavNFStats]:
    """NAV-NF pairs from the REVERIE episodes of ``scene`` (a :func:`scene_from_reverie` scene).

    One pair per usable instruction (:func:`objectnav_from_reverie_scan`), in file order, up
    to ``max_pairs``; pair id = ``instr_id``, episodes ``"<instr_id>_f"`` / ``"_i"``. Defaults:
    :class:`ReverieRewriter` (given the targets; a passed one gets them added too),
    :class:`AnnotationVerifier`, and :class:`~lingonav.tasks.navnf.NavNFConfig` with
    ``landmark_rate=0`` (human instructions already describe their target). The pipeline
    then drops pairs as for generated houses (low coverage, nothing to explore, no verified
    rewrite) and counts them in ``stats.build``. Deterministic in ``seed``.
    """
    stats = ReverieNavNFStats()
    base = objectnav_from_reverie_scan(scene, episodes, objects, split=split, stats=stats)
    rw = rewriter if rewriter is not None else ReverieRewriter()
    if isinstance(rw, ReverieRewriter):
        rw.targets.update({e.instruction: e.object_name for e in base})
    cfg = config or NavNFConfig(landmark_rate=0.0)
    out, stats.build = navnf_pairs_from_objectnav(
        scene, base, max_pairs, rng=np.random.default_rng(seed), split=split, rewriter=rw,
        verifier=verifier if verifier is not None else AnnotationVerifier(), config=cfg, pair_id=lambda ep, _k: ep.episode_id,
    )  # fmt: skip
    return out, stats


def build_reverie_navnf(
    episodes: Mapping[str, Sequence[ReverieEpisode]], graphs: Mapping[str, NavGraph], regions: Mapping[str, HouseRegions],
    objects: ReverieObjects, *, seed: int = 0, rewriter: Rewriter | None = None, verifier: Verifier | None = None,
    config: NavNFConfig | None = None, max_pairs_per_scan: int | None = None, skip_missing: bool = False,
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, list[NavNFEpisode]], dict[str, Scene], ReverieNavNFStats]:
    """NAV-NF episodes per split and the scenes they need, from REVERIE episodes per split.

    ``episodes`` maps a NAV-NF split (``train``, ``val_seen``, ``val_unseen``) to REVERIE
    episodes; every scan they use needs a graph in ``graphs`` and rooms in ``regions``
    (a missing one is a :class:`FormatError`, or, with ``skip_missing``, the scan's
    episodes are left out and counted). The seed of a (scan, split) is derived from
    ``seed``, so adding scans does not change the others' episodes.
    """
    from lingonav.datasets.generate import derived_seed

    bad = sorted(set(episodes) - set(NAVNF_SPLITS))
    if bad:
        raise OptionError("--split", f"unknown NAV-NF split {bad[0]!r}; choose from {', '.join(NAVNF_SPLITS)}")
    splits: dict[str, list[NavNFEpisode]] = {s: [] for s in NAVNF_SPLITS}
    scenes: dict[str, Scene] = {}
    stats = ReverieNavNFStats()
    rw = rewriter if rewriter is not None else ReverieRewriter()
    skipped: set[str] = set()
    for split in NAVNF_SPLITS:
        eps = list(episodes.get(split, ()))
        for scan in sorted({e.scan for e in eps}):
            mine = [e for e in eps if e.scan == scan]
            if scan not in scenes and scan not in skipped:
                missing = "connectivity graph" if scan not in graphs else "regions (house segmentation)" if scan not in regions else None
                if missing is not None:
                    if not skip_missing:
                        raise FormatError(f"scan {scan!r} has no {missing}", record=mine[0].id, field="scan",
                                          hint="pass its file, or skip such scans (--skip-missing)")  # fmt: skip
                    skipped.add(scan)
                    stats.scans_skipped += 1
                else:
                    scenes[scan] = scene_from_reverie(graphs[scan], regions[scan], objects, scan)
            if scan in skipped:
                stats.episodes += len(mine)
                stats.instructions += sum(len(e.instructions) for e in mine)
                continue
            out, st = navnf_pairs_from_reverie(
                scenes[scan], mine, objects, seed=derived_seed(seed, "reverie_navnf", scan, split), split=split,
                rewriter=rw, verifier=verifier, config=config, max_pairs=max_pairs_per_scan,
            )  # fmt: skip
            splits[split] += out
            stats.add(st)
            if progress is not None:
                progress(f"{split}/{scan}")
    used = {e.scene_id for s in splits.values() for e in s}
    return splits, {s: sc for s, sc in scenes.items() if s in used}, stats


_SPLIT_IN_NAME = re.compile(r"(val_unseen|val_seen|train)")


def split_of_file(name: str) -> str | None:
    """The NAV-NF split a REVERIE file name names (``REVERIE_val_unseen.json`` -> ``val_unseen``), or None."""
    m = _SPLIT_IN_NAME.search(name)
    return m.group(1) if m else None
