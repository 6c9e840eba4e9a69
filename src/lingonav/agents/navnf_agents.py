"""NAV-NF agents: random, always-NOT_FOUND, a supervised graph agent with a NOT_FOUND class,
an LLM-only agent on text observations (offline rule-based planner by default), and ROAM.

What the agents perceive (:class:`Perception`, computed once per scene and cached):

* the room type each candidate direction shows (the semantic label of the viewpoint it
  leads to, what a ``semantic_room`` view toward it shows) and the room type around the agent;
* the object detector of :mod:`lingonav.language.verifier` on rendered panoramas: which
  object names are detected at each viewpoint (confidence >= 0.7), each with the depth of
  every detected object of that name (:attr:`Perception.sightings`; what a depth camera
  beside the detector measures) -- at the agent's viewpoint and at the viewpoints its
  candidates lead to;
* **FREE** (free-space raycasting, :func:`free_space`): for each candidate direction, how
  far the agent could walk inside its current room before a wall, a piece of furniture or
  a door frame, read from a rendered depth + ``semantic_room`` view toward it: going up
  the image's centre column from the bottom row, each floor pixel ``r`` lies at ground
  distance ``D_r = h / tan(angle below the horizon)``; the free distance is the farthest
  ``D_r`` reached while the depth still equals ``D_r`` (floor, not an obstacle) and the
  semantic label is still the current room's type (not past a door).

The instruction is parsed (:func:`parse_instruction`) into the target room type (the last
room phrase before the goal clause), the target object name, the room types it mentions and
the landmark of a "next to the ..." phrase.

Every agent gets these same observations (the learned ones as the features of
:func:`step_features`, the LLM-only agent as the text of :func:`describe_observation`).
Agents never read the episode's reference paths, goal viewpoints or the room's object list.

* :class:`RandomNavNFAgent`: a uniformly random candidate for ``moves`` steps, then STOP or
  NOT_FOUND with equal probability.
* :class:`AlwaysNotFoundAgent`: NOT_FOUND at the first step.
* :class:`SupervisedNavNFAgent`: :class:`CandidateScorer` (PyTorch) scoring every candidate
  plus STOP and NOT_FOUND from the features of :func:`step_features`; one stage, trained by
  behaviour cloning on reach + explore demonstrations (:mod:`lingonav.training.navnf_trainer`).
* :class:`LLMNavNFAgent`: observations turned into text (:func:`describe_observation`); the
  ``offline`` planner (default) is a fixed rule set over that same text, the ``llm`` planner
  sends it to an OpenAI-compatible server (prompts ``prompts/navigate_*.txt``).
* :class:`ROAMAgent`: stage 1, a :class:`CandidateScorer` trained on reach paths only, until
  the agent stands in a room of the target type; stage 2, the room explorer (:class:`RoomExplorer`):
  it explores the room (to the unvisited viewpoint in the direction with the most free
  space, FREE; without FREE, the first unvisited candidate labelled with the room's type;
  then back to room viewpoints it saw but did not visit), remembering where the detector
  saw the instruction's object and how near; once the room is covered it walks to the
  viewpoint where the object (and its landmark) was seen nearest and STOPs, or answers
  NOT_FOUND if the object was never seen.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lingonav.agents.baselines import episode_seed
from lingonav.errors import OptionError
from lingonav.language.lexicon import ROOM_SYNONYMS
from lingonav.language.rewriter import PHRASE_TO_NAME, RewriteError, extract_target
from lingonav.language.verifier import DetectorConfig, ObjectDetector
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.episode import Episode
from lingonav.world.scene import Scene
from lingonav.world.vocab import ROOM_TYPE_INDEX, ROOM_TYPES

N_TYPES = len(ROOM_TYPES)
#: Per-candidate feature count of :func:`step_features`.
CAND_FEATURES = 10
#: Global feature count of :func:`step_features`.
GLOBAL_FEATURES = 8
#: Depth (metres) at which a detection's closeness feature reaches 0 (the detector's range).
SIGHTING_RANGE = 4.0


# --- instructions ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ParsedInstruction:
    """What the agents read from an instruction (``landmark_name``: the object of a "next to
    the ..." / "by the ..." / "near the ..." phrase after the goal, or ``""``)."""

    target_room_type: str
    object_name: str
    mentioned_types: frozenset[str]
    landmark_name: str = ""


def _room_pattern() -> re.Pattern[str]:
    phrases = sorted({p for syns in ROOM_SYNONYMS.values() for p in syns} | set(ROOM_TYPES), key=len, reverse=True)
    return re.compile(r"\b(" + "|".join(re.escape(p) for p in phrases) + r")\b", re.IGNORECASE)


_ROOMS = _room_pattern()
_PHRASE_TYPE = {p: t for t, syns in ROOM_SYNONYMS.items() for p in syns} | {t: t for t in ROOM_TYPES}


def _landmark_pattern() -> re.Pattern[str]:
    phrases = sorted(PHRASE_TO_NAME, key=len, reverse=True)
    return re.compile(r"\b(?:next to|by|near) the (" + "|".join(re.escape(p) for p in phrases) + r")\b", re.IGNORECASE)


_LANDMARK = _landmark_pattern()


def parse_instruction(text: str) -> ParsedInstruction:
    """Target room type (last room phrase before the goal's verb), object name, mentioned room
    types and the landmark named after the goal ("... the fridge next to the stove")."""
    try:
        span = extract_target(text)
        head, name, tail = text[: span.start], span.name, text[span.end :]
    except RewriteError:
        head, name, tail = text, "", ""
    rooms = [_PHRASE_TYPE[m.group(1).lower()] for m in _ROOMS.finditer(head)]
    mentioned = frozenset(_PHRASE_TYPE[m.group(1).lower()] for m in _ROOMS.finditer(text))
    lm = _LANDMARK.search(tail)
    landmark = PHRASE_TO_NAME.get(lm.group(1).lower(), "") if lm else ""
    return ParsedInstruction(rooms[-1] if rooms else "", name, mentioned, landmark)


# --- perception -----------------------------------------------------------------------------
@dataclass(frozen=True)
class FreeConfig:
    """The view FREE reads: a tall, narrow level view toward the candidate direction."""

    width: int = 8
    height: int = 64
    hfov_deg: float = 20.0
    camera_height: float = 1.5
    depth_tolerance: float = 0.15  # relative: a floor pixel's depth is D_r within this fraction
    far: float = 15.0


def free_space(scene: Scene, positions: np.ndarray, headings: np.ndarray, config: FreeConfig | None = None) -> np.ndarray:
    """FREE distances (metres) from ``(B, 2)`` positions along ``(B,)`` headings, inside the room
    type standing at each position (see the module docstring)."""
    from lingonav.sim.render import RenderConfig, Renderer

    c = config or FreeConfig()
    key = ("navnf_free_renderer", c)
    if key not in scene.cache:
        scene.cache[key] = Renderer(scene, RenderConfig(
            width=c.width, height=c.height, hfov_deg=c.hfov_deg, camera_height=c.camera_height, far=c.far,
            outputs=("depth", "semantic_room")))  # fmt: skip
    r: Any = scene.cache[key]
    out = r.render(np.asarray(positions, float).reshape(-1, 2), np.asarray(headings, float).reshape(-1))
    h = c.height
    tv = np.tan(np.radians(c.hfov_deg) / 2) * h / c.width
    yn = (1.0 - 2.0 * (np.arange(h) + 0.5) / h) * tv  # normalised up-coordinate of each row
    below = np.flatnonzero(yn < 0)[::-1]  # floor rows, nearest (bottom) first
    ground = c.camera_height / -yn[below]
    cols = [c.width // 2 - 1, c.width // 2]
    depth = out["depth"][:, below][:, :, cols].min(axis=2)  # (B, rows)
    sem = out["semantic_room"][:, below][:, :, cols[0]]
    own = sem[:, 0:1]  # the floor at the agent's feet: its room type
    ok = (np.abs(depth - ground[None, :]) <= c.depth_tolerance * ground[None, :]) & (sem == own) & (ground[None, :] < c.far)
    # Contiguous run of floor-of-this-room pixels from the bottom row up.
    run = np.cumprod(ok, axis=1).astype(bool)
    n = run.sum(axis=1)
    free = np.where(n > 0, ground[np.maximum(n - 1, 0)], 0.0)
    return free


class Perception:
    """Per-scene perception tables: node room types, detections, FREE per directed edge (cached)."""

    def __init__(self, scene: Scene, detector: DetectorConfig | None = None, free: FreeConfig | None = None) -> None:
        g = scene.navgraph
        if g is None:
            raise ValueError(f"scene {scene.id!r} has no navigation graph")
        self.scene = scene
        types = {r.id: ROOM_TYPE_INDEX.get(r.type, ROOM_TYPE_INDEX["other room"]) for r in scene.rooms}
        self.node_type = np.array([types.get(int(r), ROOM_TYPE_INDEX["other room"]) for r in g.node_rooms], dtype=np.int64)
        det = ObjectDetector(scene, detector)
        #: per viewpoint, ``{name: depths}``: every detected object of each name, its depth in metres, nearest first
        self.sightings: list[dict[str, tuple[float, ...]]] = [det.sightings(i) for i in range(len(g))]
        self.detected: list[frozenset[str]] = [frozenset(s) for s in self.sightings]
        e = g.edge_list()
        d = g.positions[e[:, 1], :2] - g.positions[e[:, 0], :2]
        heading = np.arctan2(d[:, 0], d[:, 1])
        fs = free_space(scene, g.positions[e[:, 0], :2], heading, free)
        self.free: dict[tuple[int, int], float] = {(int(a), int(b)): float(f) for (a, b), f in zip(e, fs)}

    @classmethod
    def of(cls, scene: Scene) -> Perception:
        if "navnf_perception" not in scene.cache:
            scene.cache["navnf_perception"] = cls(scene)
        return scene.cache["navnf_perception"]


# --- per-slot memory and features -----------------------------------------------------------
@dataclass
class SlotMemory:
    """What an agent remembers of its episode."""

    parsed: ParsedInstruction
    visited: set[int] = field(default_factory=set)
    steps: int = 0
    steps_in_room: int = 0
    in_room_seen: set[int] = field(default_factory=set)  # room viewpoints seen as candidates
    stage: int = 1  # ROAM: 1 = room navigator, 2 = explorer
    #: ROAM's explorer: room viewpoints (here or candidates) whose detector saw the target, and their rank key
    sightings: dict[int, float] = field(default_factory=dict)


def new_memory(episode: Episode) -> SlotMemory:
    """A fresh :class:`SlotMemory` for ``episode`` (its instruction parsed)."""
    return SlotMemory(parse_instruction(getattr(episode, "instruction", "")))


def closeness(per: Perception, node: int, name: str, *, total: bool = False) -> float:
    """``1 - depth / SIGHTING_RANGE`` of the nearest object called ``name`` detected at viewpoint
    ``node`` (0 when none is); ``total``: the sum over every detected object of that name."""
    ds = per.sightings[node].get(name, ()) if name else ()
    c = [max(0.0, 1.0 - d / SIGHTING_RANGE) for d in ds]
    return float(sum(c) if total else max(c, default=0.0))


def _slot_state(batch: Any, b: int) -> tuple[Scene, Perception, int, list[Any]]:
    sid = batch.scene_of[b]
    scene = batch.scenes[sid]
    sim = batch.sim(sid)
    return scene, Perception.of(scene), int(sim.nodes[b]), sim.candidates(b)


def step_features(batch: Any, b: int, mem: SlotMemory) -> dict[str, np.ndarray]:
    """Features of slot ``b``'s current step.

    Per candidate (``cand``, ``(K, CAND_FEATURES)``): sin and cos of the relative heading,
    edge length / 3 m, visited, shows the target room type, shows a room type the
    instruction mentions, shows the current room's type, FREE toward it / 5 m, and the
    :func:`closeness` of the target object and of the instruction's landmark detected at the
    viewpoint it leads to (0 unless that viewpoint shows the target room type: the
    instruction places the object there). ``cand_type`` the room type it shows. Global
    (``glob``): in a room of the target type, target object detected here, steps / 40, steps
    in the target room / 10, unvisited candidates of the target type left, number of
    candidates / 8, closeness of the target and of the landmark here (0 outside rooms of the
    target type). ``cur_type``, ``target_type``. These are the
    observations every NAV-NF agent gets (the LLM-only agent as text,
    :func:`describe_observation`; ROAM's explorer reads the same tables).
    """
    _, per, here, cands = _slot_state(batch, b)
    tgt = ROOM_TYPE_INDEX.get(mem.parsed.target_room_type, -1)
    mentioned = {ROOM_TYPE_INDEX[t] for t in mem.parsed.mentioned_types if t in ROOM_TYPE_INDEX}
    cur = int(per.node_type[here])
    obj, lm = mem.parsed.object_name, mem.parsed.landmark_name
    k = len(cands)
    cand = np.zeros((k, CAND_FEATURES), dtype=np.float32)
    ctype = np.zeros(k, dtype=np.int64)
    for j, c in enumerate(cands):
        t = int(per.node_type[c.index])
        ctype[j] = t
        cand[j] = (np.sin(c.rel_heading), np.cos(c.rel_heading), c.distance / 3.0, float(c.index in mem.visited),
                   float(t == tgt), float(t in mentioned), float(t == cur), per.free.get((here, c.index), 0.0) / 5.0,
                   float(t == tgt) * closeness(per, c.index, obj), float(t == tgt) * closeness(per, c.index, lm))  # fmt: skip
    in_room = cur == tgt
    unvisited_target = sum(1 for j, c in enumerate(cands) if ctype[j] == tgt and c.index not in mem.visited)
    glob = np.array([float(in_room), float(obj in per.detected[here]), mem.steps / 40.0,
                     mem.steps_in_room / 10.0, float(unvisited_target > 0), k / 8.0,
                     float(in_room) * closeness(per, here, obj), float(in_room) * closeness(per, here, lm)], dtype=np.float32)  # fmt: skip
    return {"cand": cand, "cand_type": ctype, "glob": glob, "cur_type": np.int64(cur), "target_type": np.int64(max(tgt, 0))}


def update_memory(batch: Any, b: int, mem: SlotMemory) -> None:
    """Record the current viewpoint (call once per step, before acting)."""
    _, per, here, cands = _slot_state(batch, b)
    tgt = ROOM_TYPE_INDEX.get(mem.parsed.target_room_type, -1)
    mem.visited.add(here)
    if int(per.node_type[here]) == tgt:
        mem.steps_in_room += 1
        for c in cands:
            if int(per.node_type[c.index]) == tgt:
                mem.in_room_seen.add(c.index)


# --- the learned scorer ---------------------------------------------------------------------
def _torch() -> Any:
    import torch

    return torch


@dataclass
class ScorerConfig:
    """Sizes of :class:`CandidateScorer`."""

    type_dim: int = 8
    hidden: int = 64


def make_scorer(config: ScorerConfig | None = None) -> Any:
    """A :class:`CandidateScorer` (built lazily so that importing this module needs no PyTorch)."""
    torch = _torch()
    nn = torch.nn
    cfg = config or ScorerConfig()

    class CandidateScorer(nn.Module):
        """Scores K candidates (per-candidate MLP) and STOP / NOT_FOUND (global MLP).

        ``forward(cand (B,K,F), cand_type (B,K), mask (B,K), glob (B,G), cur_type (B,), target_type (B,))``
        returns logits ``(B, K + 2)``: candidates, then STOP, then NOT_FOUND (masked
        candidates get -inf).
        """

        def __init__(self) -> None:
            super().__init__()
            self.config = cfg
            self.types = nn.Embedding(N_TYPES, cfg.type_dim)
            self.cand_mlp = nn.Sequential(
                nn.Linear(CAND_FEATURES + 2 * cfg.type_dim, cfg.hidden), nn.ReLU(),
                nn.Linear(cfg.hidden, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, 1),
            )  # fmt: skip
            self.glob_mlp = nn.Sequential(
                nn.Linear(GLOBAL_FEATURES + 2 * cfg.type_dim, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, 2)
            )

        def forward(self, cand, cand_type, mask, glob, cur_type, target_type):  # type: ignore[no-untyped-def]
            k = cand.shape[1]
            tgt = self.types(target_type)
            x = torch.cat([cand, self.types(cand_type), tgt[:, None, :].expand(-1, k, -1)], dim=-1)
            s = self.cand_mlp(x).squeeze(-1).masked_fill(~mask, float("-inf"))
            g = self.glob_mlp(torch.cat([glob, self.types(cur_type), tgt], dim=-1))
            return torch.cat([s, g], dim=-1)

    return CandidateScorer()


def collate_features(feats: Sequence[dict[str, np.ndarray]]) -> dict[str, Any]:
    """Pad a list of :func:`step_features` outputs into tensors (``mask`` marks real candidates)."""
    torch = _torch()
    k = max(1, max(len(f["cand_type"]) for f in feats))
    n = len(feats)
    cand = np.zeros((n, k, CAND_FEATURES), dtype=np.float32)
    ctype = np.zeros((n, k), dtype=np.int64)
    mask = np.zeros((n, k), dtype=bool)
    for i, f in enumerate(feats):
        m = len(f["cand_type"])
        cand[i, :m], ctype[i, :m], mask[i, :m] = f["cand"], f["cand_type"], True
    return {
        "cand": torch.from_numpy(cand), "cand_type": torch.from_numpy(ctype), "mask": torch.from_numpy(mask),
        "glob": torch.from_numpy(np.stack([f["glob"] for f in feats])),
        "cur_type": torch.from_numpy(np.array([f["cur_type"] for f in feats], dtype=np.int64)),
        "target_type": torch.from_numpy(np.array([f["target_type"] for f in feats], dtype=np.int64)),
    }  # fmt: skip


def scorer_logits(model: Any, feats: Sequence[dict[str, np.ndarray]]) -> np.ndarray:
    """``(B, K_max + 2)`` logits of a batch of steps (no gradient)."""
    torch = _torch()
    t = collate_features(feats)
    with torch.no_grad():
        return model(t["cand"], t["cand_type"], t["mask"], t["glob"], t["cur_type"], t["target_type"]).numpy()


def label_of(action: int, k: int) -> int:
    """Class index of a batch action for a step with ``k_max`` candidate columns: candidate, STOP, NOT_FOUND."""
    if action == GraphSim.STOP:
        return k
    if action == GraphSim.NOT_FOUND:
        return k + 1
    return int(action)


# --- agents ---------------------------------------------------------------------------------
class _MemoryAgent:
    """Base of the NAV-NF agents.

    Privileged (for now): they perceive through :class:`Perception`, built from the batch's
    scene with the verifier's detector and ground-truth room labels, and read the instruction
    from the batch's episodes. Reports mark them as such.
    """

    name = "base"
    privileged = ("scene", "room_labels", "verifier_detector", "episode")

    def __init__(self, seed: int = 0, max_steps: int = 40) -> None:
        self.seed = seed
        self.max_steps = max_steps
        self.mem: dict[int, SlotMemory] = {}
        self.rngs: dict[int, np.random.Generator] = {}
        self._pending: set[int] = set()

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            self.mem.pop(int(s), None)
            self._pending.add(int(s))
            self.rngs[int(s)] = np.random.default_rng(episode_seed(self.seed, str(episode_ids[s])))

    def start(self, slot: int, episode: Episode) -> None:
        """Per-episode memory of a slot that just started ``episode``."""
        self.mem[slot] = new_memory(episode)

    def _live(self, batch: Any) -> list[int]:
        for s in sorted(self._pending):
            self.start(s, batch.episodes[s])
        self._pending.clear()
        return [b for b in range(batch.num_slots) if not batch.done[b] and b in self.mem]

    def act(self, observations: dict[str, np.ndarray], batch: Any) -> np.ndarray:
        out = np.full(batch.num_slots, GraphSim.STOP, dtype=np.int64)
        live = self._live(batch)
        for b in live:
            update_memory(batch, b, self.mem[b])
        if live:
            acts = self.decide(batch, live)
            for b, a in zip(live, acts):
                out[b] = a
                self.mem[b].steps += 1
        return out

    def decide(self, batch: Any, slots: list[int]) -> list[int]:
        raise NotImplementedError


class RandomNavNFAgent(_MemoryAgent):
    """Random candidates for ``moves`` steps, then STOP or NOT_FOUND at random (seeded per episode)."""

    name = "random"

    def __init__(self, seed: int = 0, moves: int = 8) -> None:
        super().__init__(seed)
        self.moves = moves

    def decide(self, batch: Any, slots: list[int]) -> list[int]:
        n = batch.num_candidates()
        out = []
        for b in slots:
            rng = self.rngs[b]
            if self.mem[b].steps >= self.moves or n[b] == 0:
                out.append(GraphSim.STOP if rng.random() < 0.5 else GraphSim.NOT_FOUND)
            else:
                out.append(int(rng.integers(n[b])))
        return out


class AlwaysNotFoundAgent(_MemoryAgent):
    """Answers NOT_FOUND at once: the shortcut the F1 and S_reach terms of R&F SPL punish."""

    name = "always_not_found"

    def decide(self, batch: Any, slots: list[int]) -> list[int]:
        return [GraphSim.NOT_FOUND] * len(slots)


def _greedy(logits: np.ndarray, k: int, allow_answers: bool) -> int:
    row = logits[: k + 2].copy()
    if not allow_answers:
        row[k:] = -np.inf
    j = int(np.argmax(row))
    if j == k:
        return GraphSim.STOP
    if j == k + 1:
        return GraphSim.NOT_FOUND
    return j


class SupervisedNavNFAgent(_MemoryAgent):
    """One-stage learned agent: :class:`CandidateScorer` over candidates + STOP + NOT_FOUND, greedy."""

    name = "supervised"

    def __init__(self, model: Any, seed: int = 0, max_steps: int = 40) -> None:
        super().__init__(seed, max_steps)
        self.model = model.eval()

    def decide(self, batch: Any, slots: list[int]) -> list[int]:
        feats = [step_features(batch, b, self.mem[b]) for b in slots]
        logits = scorer_logits(self.model, feats)
        out = []
        for i, b in enumerate(slots):
            k = len(feats[i]["cand_type"])
            row = np.concatenate([logits[i, :k], logits[i, -2:]])
            a = _greedy(row, k, True)
            if a >= 0 and self.mem[b].steps >= self.max_steps - 1:
                a = GraphSim.STOP if row[k] >= row[k + 1] else GraphSim.NOT_FOUND
            out.append(a)
        return out


class RoomExplorer:
    """ROAM's second stage: search the room the navigator reached, then answer.

    Every step it reads the detector at the current viewpoint and at the room viewpoints its
    candidates lead to (the observations every agent gets, see :func:`step_features`) and
    remembers the room viewpoints where the instruction's object was detected, ranked by the
    :func:`closeness` of the object there (summed over every detected object of that name when
    ``all_instances``: with four chairs in the room, the viewpoint near most of them is the
    likeliest to see the one meant) plus ``landmark_weight`` times the closeness of the
    instruction's landmark ("the chair next to the table" prefers the chairs seen together
    with the table). Then:

    * explore: the unvisited room viewpoint in the direction with the most free space (FREE,
      ``use_free``; without FREE, the first unvisited candidate labelled with the room's
      type), else walk back to a room viewpoint seen earlier but not visited;
    * once the room is covered (nothing left to visit), or ``max_explore_steps`` were spent
      in it, or the walk to the best sighting would use up the episode's remaining steps:
      walk to the best-ranked sighting (shortest path over the viewpoints seen; the ranking is
      updated at every step, so a better one seen on the way takes over) and STOP there, or
      answer NOT_FOUND if the object was never seen;
    * with ``stop_depth`` set, a sighting whose nearest object is at most that many metres
      away ends the search at once (walk there and STOP) -- shorter walks, more wrong
      instances (the default ``None`` searches the whole room first).
    """

    def __init__(
        self, use_free: bool = True, max_explore_steps: int = 12, *, stop_depth: float | None = None,
        landmark_weight: float = 0.5, all_instances: bool = True, max_steps: int = 40,
    ) -> None:  # fmt: skip
        self.use_free = use_free
        self.all_instances = all_instances
        self.max_explore_steps = max_explore_steps
        self.stop_depth = stop_depth
        self.landmark_weight = landmark_weight
        self.max_steps = max_steps

    def _rank(self, per: Perception, node: int, mem: SlotMemory) -> float:
        score = closeness(per, node, mem.parsed.object_name, total=self.all_instances)
        if mem.parsed.landmark_name:
            score += self.landmark_weight * closeness(per, node, mem.parsed.landmark_name)
        return -score

    def _toward(self, scene: Scene, here: int, cands: list[Any], target: int) -> int:
        g = scene.navgraph
        assert g is not None
        nxt = g.shortest_path_indices(here, target)[1]
        return [c.index for c in cands].index(nxt)

    def act(self, batch: Any, b: int, mem: SlotMemory) -> int:
        """The action of slot ``b`` (a candidate index, ``GraphSim.STOP`` or ``GraphSim.NOT_FOUND``)."""
        scene, per, here, cands = _slot_state(batch, b)
        g = scene.navgraph
        assert g is not None
        tgt = ROOM_TYPE_INDEX.get(mem.parsed.target_room_type, -1)
        name = mem.parsed.object_name
        for n in [here, *(c.index for c in cands)]:
            if name and int(per.node_type[n]) == tgt and name in per.sightings[n]:
                mem.sightings[n] = self._rank(per, n, mem)
        best = min(mem.sightings, key=lambda n: (mem.sightings[n], n)) if mem.sightings else None
        steps_left = self.max_steps - 1 - mem.steps  # moves still possible before the last step
        if best is not None:
            near_enough = self.stop_depth is not None and per.sightings[best][name][0] <= self.stop_depth
            if near_enough or len(g.shortest_path_indices(here, best)) - 1 >= steps_left:
                return self._go_and_stop(scene, here, cands, best, steps_left, mem)
        explore = None if mem.steps_in_room > self.max_explore_steps or steps_left <= 0 else self._explore(scene, per, here, cands, mem, tgt)
        if explore is not None:
            return explore
        if best is not None:
            return self._go_and_stop(scene, here, cands, best, steps_left, mem)
        return GraphSim.NOT_FOUND

    def _go_and_stop(self, scene: Scene, here: int, cands: list[Any], best: int, steps_left: int, mem: SlotMemory) -> int:
        g = scene.navgraph
        assert g is not None
        if best == here:
            return GraphSim.STOP
        if len(g.shortest_path_indices(here, best)) - 1 > steps_left:  # out of steps before getting there
            return GraphSim.STOP if here in mem.sightings else GraphSim.NOT_FOUND
        return self._toward(scene, here, cands, best)

    def _explore(self, scene: Scene, per: Perception, here: int, cands: list[Any], mem: SlotMemory, tgt: int) -> int | None:
        options = []
        for j, c in enumerate(cands):
            if c.index in mem.visited:
                continue
            if self.use_free:
                # Inside the room when the free space toward it reaches it.
                inside = per.free.get((here, c.index), 0.0) + 0.25 >= c.distance and int(per.node_type[c.index]) == tgt
            else:
                inside = int(per.node_type[c.index]) == tgt
            if inside:
                options.append((j, per.free.get((here, c.index), 0.0)))
        if options:
            if self.use_free:
                return max(options, key=lambda o: (o[1], -o[0]))[0]
            return options[0][0]
        # Walk back toward a room viewpoint seen earlier but not visited yet.
        left = [n for n in mem.in_room_seen if n not in mem.visited]
        if left:
            g = scene.navgraph
            assert g is not None
            target = min(left, key=lambda n: (float(g.distances[here, n]), n))
            return self._toward(scene, here, cands, target)
        return None


class ROAMAgent(_MemoryAgent):
    """Two stages: the learned room navigator (reach paths only), then :class:`RoomExplorer`.

    ``two_stage=False`` is the one-stage ablation: the navigator's own STOP / NOT_FOUND head
    (trained on the full paths) decides everything, no explorer.
    """

    name = "roam"

    def __init__(self, navigator: Any, seed: int = 0, *, use_free: bool = True, max_steps: int = 40) -> None:
        super().__init__(seed, max_steps)
        self.navigator = navigator.eval()
        self.explorer = RoomExplorer(use_free=use_free, max_steps=max_steps)
        self.name = "roam" if use_free else "roam_no_free"

    def decide(self, batch: Any, slots: list[int]) -> list[int]:
        out: dict[int, int] = {}
        nav = []
        for b in slots:
            mem = self.mem[b]
            _, per, here, _ = _slot_state(batch, b)
            if mem.stage == 1 and int(per.node_type[here]) == ROOM_TYPE_INDEX.get(mem.parsed.target_room_type, -1):
                mem.stage = 2  # halt the navigator on entering the target room
            if mem.stage == 2:
                out[b] = self.explorer.act(batch, b, mem)
            else:
                nav.append(b)
        if nav:
            feats = [step_features(batch, b, self.mem[b]) for b in nav]
            logits = scorer_logits(self.navigator, feats)
            for i, b in enumerate(nav):
                k = len(feats[i]["cand_type"])
                out[b] = _greedy(np.concatenate([logits[i, :k], logits[i, -2:]]), k, False) if k else GraphSim.NOT_FOUND
        return [out[b] for b in slots]


# --- the LLM-only agent ---------------------------------------------------------------------
def _angle_words(rel: float) -> str:
    deg = int(round(np.degrees(rel)))
    if abs(deg) <= 15:
        return f"{deg} degrees (ahead)"
    return f"{deg} degrees ({'left' if deg < 0 else 'right'})"


def _seen_words(sightings: dict[str, tuple[float, ...]]) -> str:
    return ", ".join(f"{n} ({d[0]:.1f} m)" for n, d in sorted(sightings.items()))


def describe_observation(batch: Any, b: int, mem: SlotMemory) -> str:
    """The text observation of slot ``b``: the room, the objects the detector sees here (each
    name with the depth of its nearest detected object), and per direction (one per navigable
    viewpoint) the angle, distance, room seen, objects detected there (with depths) and
    whether it was visited -- the observations of :func:`step_features`, in words."""
    _, per, here, cands = _slot_state(batch, b)
    lines = [f"You are in a {ROOM_TYPES[per.node_type[here]]}."]
    near = _seen_words(per.sightings[here])
    lines.append("Objects seen here: " + (near or "none") + ".")
    lines.append("Navigable viewpoints:")
    for j, c in enumerate(cands):
        seen = _seen_words(per.sightings[c.index])
        lines.append(
            f"  {j}: {_angle_words(c.rel_heading)}, {c.distance:.1f} m, {ROOM_TYPES[per.node_type[c.index]]}"
            + (f", you see: {seen}" if seen else "") + (", visited" if c.index in mem.visited else "")
        )
    return "\n".join(lines)


_CAND_LINE = re.compile(r"^\s+(\d+): (-?\d+) degrees \([a-z]+\), ([\d.]+) m, ([a-z /]+?)(?:, you see: ([^\n]*?))?(, visited)?$", re.M)
_HERE = re.compile(r"You are in a ([a-z /]+)\.")
_NEAR = re.compile(r"Objects seen here: ([^\n]*)\.")
_SEEN = re.compile(r"([a-z][a-z /'-]*?) \(([\d.]+) m\)")


def _parse_seen(text: str | None) -> dict[str, float]:
    return {m.group(1).strip(): float(m.group(2)) for m in _SEEN.finditer(text or "")}


def plan_from_text(instruction: str, text: str, history: Sequence[str] = ()) -> dict[str, Any]:
    """The offline planner: a fixed rule set over the instruction and the text observation.

    1. the instruction's object is seen here or from a viewpoint listed, in a room of the
       target type: stop if it is nearest from here, else move to the viewpoint it is
       nearest from;
    2. in a room of the target type: move to an unvisited viewpoint of that room type (the
       first listed), else answer NOT_FOUND;
    3. elsewhere: an unvisited viewpoint showing the target room type, else one showing a
       room type the instruction mentions, else a hallway, else any unvisited one, else the
       viewpoint least often passed (by its number in ``history``).
    """
    parsed = parse_instruction(instruction)
    here = _HERE.search(text)
    near_m = _NEAR.search(text)
    room = here.group(1) if here else ""
    lines = list(_CAND_LINE.finditer(text))
    cands = [(int(m.group(1)), m.group(4), bool(m.group(6))) for m in lines]
    obj, tgt = parsed.object_name, parsed.target_room_type
    if obj:
        seen = [(d, -1) for n, d in _parse_seen(near_m.group(1) if near_m else None).items() if n == obj and room == tgt]
        seen += [(d, int(m.group(1))) for m in lines if m.group(4) == tgt for n, d in _parse_seen(m.group(5)).items() if n == obj]
        if seen:
            _, j = min(seen)
            return {"action": "stop"} if j < 0 else {"action": "move", "candidate": j}
    unvisited = [c for c in cands if not c[2]]
    if room == parsed.target_room_type:
        same = [c for c in unvisited if c[1] == room]
        return {"action": "move", "candidate": same[0][0]} if same else {"action": "not_found"}
    for pick in (
        [c for c in unvisited if c[1] == parsed.target_room_type],
        [c for c in unvisited if c[1] in parsed.mentioned_types and c[1] != room],
        [c for c in unvisited if c[1] == "hallway"],
        unvisited,
    ):
        if pick:
            return {"action": "move", "candidate": pick[0][0]}
    if cands:
        return {"action": "move", "candidate": min(cands, key=lambda c: (list(history).count(str(c[0])), c[0]))[0]}
    return {"action": "not_found"}


class LLMNavNFAgent(_MemoryAgent):
    """LLM-only agent on text observations; ``planner="offline"`` (default) or ``"llm"``.

    With ``llm``, the prompt files ``navigate_system.txt`` / ``navigate_user.txt`` go to the
    server of :class:`lingonav.language.rewriter.LLMConfig` (environment variables); an
    answer that is not valid JSON or names no valid action is retried and counted, and after
    the last attempt the offline planner decides that step (counted in ``fallbacks``).
    """

    name = "llm_only"

    def __init__(self, seed: int = 0, planner: str = "offline", max_steps: int = 40, llm_config: Any = None) -> None:
        super().__init__(seed, max_steps)
        if planner not in ("offline", "llm"):
            raise OptionError("planner", f"must be 'offline' or 'llm', got {planner!r}")
        self.planner = planner
        self.fallbacks = 0
        self.chat = None
        if planner == "llm":
            from lingonav.language.rewriter import ChatClient, LLMConfig, load_prompt

            self.chat = ChatClient(llm_config or LLMConfig.from_env())
            self.system, self.user = load_prompt("navigate_system"), load_prompt("navigate_user")
        self.history: dict[int, list[str]] = {}

    def start(self, slot: int, episode: Episode) -> None:
        super().start(slot, episode)
        self.instructions = getattr(self, "instructions", {})
        self.instructions[slot] = getattr(episode, "instruction", "")
        self.history[slot] = []

    def _ask(self, instruction: str, text: str, step: int, n_cands: int) -> dict[str, Any]:
        assert self.chat is not None

        def validate(obj: dict[str, Any]) -> dict[str, Any]:
            a = str(obj["action"]).lower()
            if a == "move":
                k = int(obj["candidate"])
                if not 0 <= k < n_cands:
                    raise ValueError(f"candidate {k} out of range 0..{n_cands - 1}")
                return {"action": "move", "candidate": k}
            if a in ("stop", "not_found"):
                return {"action": a}
            raise ValueError(f"unknown action {a!r}")

        user = self.user.format(instruction=instruction, step=step + 1, max_steps=self.max_steps, observation=text)
        return self.chat.ask_json(self.system, user, validate)

    def decide(self, batch: Any, slots: list[int]) -> list[int]:
        out = []
        n = batch.num_candidates()
        for b in slots:
            mem = self.mem[b]
            text = describe_observation(batch, b, mem)
            instr = self.instructions[b]
            if self.planner == "llm":
                try:
                    plan = self._ask(instr, text, mem.steps, int(n[b]))
                except RewriteError:
                    self.fallbacks += 1
                    plan = plan_from_text(instr, text, self.history[b])
            else:
                plan = plan_from_text(instr, text, self.history[b])
            if plan["action"] == "move" and mem.steps < self.max_steps - 1:
                self.history[b].append(str(plan["candidate"]))
                out.append(int(plan["candidate"]))
            elif plan["action"] == "stop":
                out.append(GraphSim.STOP)
            else:
                out.append(GraphSim.NOT_FOUND)
        return out
