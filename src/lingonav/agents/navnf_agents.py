"""NAV-NF agents: random, always-NOT_FOUND, a supervised graph agent with a NOT_FOUND class,
an LLM-only agent on text observations (offline rule planner by default), ROAM with and
without FREE, and one privileged oracle ROAM.

Every agent except the oracle is a function of its observations (``privileged = ()``,
``act(observations)``): the NAV-NF task's sensors (:mod:`lingonav.tasks.navnf_sensors`) give
per slot the instruction, the viewpoint and its candidates (ids, headings, distances, FREE),
the agents' own imperfect object detector and the room recogniser's estimates. Nothing else:
no ground-truth room label, no scene, no global shortest path.

What an agent remembers (:class:`SlotMemory`, built by :func:`update_memory` from the
observations alone): the viewpoints it visited, every viewpoint it has *seen* (visited ones and
their candidates), the edges between them with their lengths (the observed subgraph), the room
type it estimates for each (the recogniser's estimate at a visited viewpoint, else the estimate
of the view toward it), and where the detector reported the instruction's object. Every path an
agent plans runs over that observed subgraph (:class:`ObservedPlanner`) to a viewpoint it has
seen; :attr:`SlotMemory.plans` records each planned target with whether it had been seen.

The instruction is parsed (:func:`parse_instruction`) into the target room type (the last
room phrase before the goal clause), the target object name, the room types it mentions and
the landmark of a "next to the ..." phrase. A detection lies "toward" candidate ``j`` when its
bearing is closer to ``j``'s heading than to any other candidate's and within 45 degrees.

* :class:`RandomNavNFAgent`: a uniformly random candidate for ``moves`` steps, then STOP or
  NOT_FOUND with equal probability.
* :class:`AlwaysNotFoundAgent`: NOT_FOUND at the first step.
* :class:`SupervisedNavNFAgent`: :class:`CandidateScorer` (PyTorch) scoring every candidate
  plus STOP and NOT_FOUND from :func:`step_features`; one stage, trained by behaviour cloning on
  reach + explore demonstrations (:mod:`lingonav.training.navnf_trainer`) over the same features.
* :class:`LLMNavNFAgent`: observations turned into text (:func:`describe_observation`); the
  ``offline`` planner (default; :data:`RULE_PLANNER`, "rule planner (no LLM)", in tables) is a
  fixed rule set over that text; the ``llm`` planner is NavGPT-style: every step it sends the
  instruction, the step history, the observed candidates and the detector's outputs to an
  OpenAI-compatible chat server (:class:`lingonav.agents.llm_planner.LLMPlanner`, prompts
  ``prompts/navigate_*.txt``).
* :class:`ROAMAgent`: stage 1, a :class:`CandidateScorer` trained on reach paths only, until the
  room recogniser says the agent stands in a room of the target type; stage 2 (``stage2="rule"``,
  default, :data:`RULE_PLANNER` in tables), the room explorer (:class:`RoomExplorer`); with
  ``stage2="llm"`` an LLM searches the room instead (prompts ``prompts/explore_*.txt``; the rule
  explorer's action is the safe action when it gives no valid answer). The rule explorer
  (:class:`RoomExplorer`) explores the room (to the unvisited candidate estimated to be of the
  room's type, preferring one toward which the object was seen, then the one with the most free
  space with FREE, else the first; then back to room viewpoints it saw but did not visit),
  remembering where the detector saw the instruction's object and how near; once the room is
  covered it walks back to the visited viewpoint where the object (and its landmark) was seen
  nearest and STOPs, or answers NOT_FOUND if the object was never seen.
* :class:`lingonav.agents.som_vlm.SetOfMarkVLMAgent` (``"som_vlm"``, its own module): the
  Set-of-Mark VLM baseline on the same memory, numbered marks drawn on the candidate views (the
  optional candidate-view sensor) sent to an OpenAI-compatible vision server.
* :class:`OracleROAMAgent` (``"roam (oracle perception)"``, privileged): ROAM with ground-truth
  room types, the verifier's detector (:func:`lingonav.tasks.navnf_sensors.oracle_observations`)
  and shortest paths over the whole graph -- the upper baseline honest perception is measured
  against.
"""

from __future__ import annotations

import heapq
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lingonav.agents.baselines import episode_seed
from lingonav.agents.llm_planner import step_summary
from lingonav.errors import OptionError
from lingonav.language.lexicon import ROOM_SYNONYMS
from lingonav.language.rewriter import PHRASE_TO_NAME, RewriteError, extract_target
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.navnf_sensors import oracle_observations
from lingonav.world.vocab import ROOM_TYPE_INDEX, ROOM_TYPES

N_TYPES = len(ROOM_TYPES)
#: Per-candidate feature count of :func:`step_features`.
CAND_FEATURES = 11
#: Global feature count of :func:`step_features`.
GLOBAL_FEATURES = 9
#: Depth (metres) at which a detection's closeness reaches 0 (the agents' detector's range).
SIGHTING_RANGE = 4.5
#: Radians: a detection is toward a candidate when within this of its heading (and nearest to it).
DIRECTION_WIDTH = np.pi / 4
#: Metres: the LLM-only rule planner STOPs when the object is detected this near.
STOP_DISTANCE = 3.0
#: What reports print as the language model of an agent whose text planner is a rule set.
RULE_PLANNER = "rule planner (no LLM)"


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


def type_name(t: int) -> str:
    """The room-type name of an estimate (``"unknown"`` for -1, no estimate)."""
    return ROOM_TYPES[t] if 0 <= t < N_TYPES else "unknown"


# --- one slot's observations ----------------------------------------------------------------
@dataclass(frozen=True)
class CandidateView:
    """One candidate as observed: its column ``j``, node index, heading from the agent
    (radians), distance and FREE (metres), estimated room type and its probabilities."""

    j: int
    node: int
    rel_heading: float
    distance: float
    free: float
    room_type: int
    room_probs: np.ndarray


@dataclass(frozen=True)
class Detection:
    """One detection as observed: name, score, depth (metres), bearing from the agent (radians)
    and ``toward``, the column of the candidate it lies toward (-1: none)."""

    name: str
    score: float
    depth: float
    rel_heading: float
    toward: int


@dataclass(frozen=True)
class StepView:
    """Slot ``b``'s observations of one step, unpacked (:func:`slot_view`)."""

    here: int
    room_type: int
    room_probs: np.ndarray
    candidates: tuple[CandidateView, ...]
    detections: tuple[Detection, ...]
    instruction: str


def _toward(rel: float, cands: Sequence[CandidateView]) -> int:
    if not cands:
        return -1
    gaps = [abs((rel - c.rel_heading + np.pi) % (2 * np.pi) - np.pi) for c in cands]
    j = int(np.argmin(gaps))
    return cands[j].j if gaps[j] <= DIRECTION_WIDTH else -1


def slot_view(observations: Mapping[str, np.ndarray], b: int) -> StepView:
    """Unpack slot ``b`` of the NAV-NF observations (:class:`lingonav.tasks.navnf_sensors.NavNFSensors`)."""
    o = observations
    mask = np.asarray(o["candidate_mask"][b], dtype=bool)
    cands = tuple(
        CandidateView(int(j), int(o["candidate_node"][b, j]), float(o["candidate_heading"][b, j]), float(o["candidate_distance"][b, j]),
                      float(o["candidate_free"][b, j]), int(o["candidate_room_type"][b, j]), o["candidate_room_probs"][b, j])
        for j in np.flatnonzero(mask)
    )  # fmt: skip
    dm = np.asarray(o["detection_mask"][b], dtype=bool)
    dets = tuple(
        Detection(str(o["detection_name"][b, i]), float(o["detection_score"][b, i]), float(o["detection_depth"][b, i]),
                  float(o["detection_heading"][b, i]), _toward(float(o["detection_heading"][b, i]), cands))
        for i in np.flatnonzero(dm)
    )  # fmt: skip
    return StepView(int(o["viewpoint"][b]), int(o["room_type"][b]), o["room_probs"][b], cands, dets, str(o["instruction"][b]))


def closeness(view: StepView, name: str, *, toward: int | None = None, total: bool = False) -> float:
    """``1 - depth / SIGHTING_RANGE`` of the nearest detection called ``name`` (only those toward
    candidate column ``toward`` when given; 0 when there is none); ``total``: the sum over every
    such detection."""
    if not name:
        return 0.0
    c = [max(0.0, 1.0 - d.depth / SIGHTING_RANGE) for d in view.detections if d.name == name and (toward is None or d.toward == toward)]
    return float(sum(c) if total else max(c, default=0.0))


def nearest_depth(view: StepView, name: str) -> float:
    """Depth of the nearest detection called ``name`` (inf when none)."""
    return min((d.depth for d in view.detections if d.name == name), default=float("inf"))


# --- per-slot memory ------------------------------------------------------------------------
@dataclass
class SlotMemory:
    """What an agent remembers of its episode (all of it from its observations)."""

    parsed: ParsedInstruction
    instruction: str = ""
    here: int = -1
    visited: set[int] = field(default_factory=set)
    seen: set[int] = field(default_factory=set)  # visited viewpoints and their candidates
    edges: dict[int, dict[int, float]] = field(default_factory=dict)  # observed edges, both ways, metres
    node_type: dict[int, int] = field(default_factory=dict)  # estimated room type of each seen viewpoint
    steps: int = 0
    steps_in_room: int = 0
    stage: int = 1  # ROAM: 1 = room navigator, 2 = explorer
    #: visited viewpoints of the target room type where the object was detected: rank key (lower is better)
    sightings: dict[int, float] = field(default_factory=dict)
    sighting_depth: dict[int, float] = field(default_factory=dict)
    leads: set[int] = field(default_factory=set)  # seen viewpoints toward which the object was detected
    #: every planned path: (step, target viewpoint, whether the target had been seen when planned)
    plans: list[tuple[int, int, bool]] = field(default_factory=list)
    history: list[str] = field(default_factory=list)  # the rule planner's listed candidate numbers moved to
    #: the step at which each visited viewpoint was first visited
    first_step: dict[int, int] = field(default_factory=dict)
    #: one line per step taken (:func:`lingonav.agents.llm_planner.step_summary`; LLM agents only)
    log: list[str] = field(default_factory=list)
    thought: str = ""  # the LLM's thought of the current step (goes into ``log``)
    returning: int | None = None  # ROAM's LLM stage 2: the sighting it walks back to, then STOPs

    @property
    def target_type(self) -> int:
        return ROOM_TYPE_INDEX.get(self.parsed.target_room_type, -1)


def new_memory(instruction: str) -> SlotMemory:
    """A fresh :class:`SlotMemory` for an episode with this instruction (parsed)."""
    return SlotMemory(parse_instruction(instruction), instruction=instruction)


def update_memory(view: StepView, mem: SlotMemory) -> None:
    """Add this step's observations to the memory (call once per step, before acting)."""
    here = view.here
    mem.here = here
    mem.first_step.setdefault(here, mem.steps)
    mem.visited.add(here)
    mem.seen.add(here)
    mem.node_type[here] = view.room_type
    out = mem.edges.setdefault(here, {})
    for c in view.candidates:
        out[c.node] = c.distance
        mem.edges.setdefault(c.node, {})[here] = c.distance
        mem.seen.add(c.node)
        if c.node not in mem.visited:
            mem.node_type[c.node] = c.room_type
    if view.room_type == mem.target_type:
        mem.steps_in_room += 1


# --- planning on the observed subgraph ------------------------------------------------------
class ObservedPlanner:
    """Shortest paths over the observed subgraph of a :class:`SlotMemory` (Dijkstra on its edges)."""

    name = "observed subgraph"

    def distances(self, mem: SlotMemory, source: int) -> tuple[dict[int, float], dict[int, int]]:
        """Distances and predecessors from ``source`` over the observed edges."""
        dist = {source: 0.0}
        pred: dict[int, int] = {}
        heap = [(0.0, source)]
        while heap:
            d, u = heapq.heappop(heap)
            if d > dist.get(u, np.inf):
                continue
            for v, w in sorted(mem.edges.get(u, {}).items()):
                nd = d + w
                if nd < dist.get(v, np.inf) - 1e-12:
                    dist[v] = nd
                    pred[v] = u
                    heapq.heappush(heap, (nd, v))
        return dist, pred

    def route(self, mem: SlotMemory, source: int, target: int) -> list[int] | None:
        """The node path ``source .. target`` (None when the target is not reachable in the
        observed subgraph); records the plan."""
        mem.plans.append((mem.steps, target, target in mem.seen))
        dist, pred = self.distances(mem, source)
        if target not in dist:
            return None
        path = [target]
        while path[-1] != source:
            path.append(pred[path[-1]])
        return path[::-1]

    def nearest(self, mem: SlotMemory, source: int, targets: Sequence[int]) -> int | None:
        """The target nearest ``source`` over the observed subgraph (ties: smaller index)."""
        dist, _ = self.distances(mem, source)
        ok = [t for t in targets if t in dist]
        return min(ok, key=lambda t: (dist[t], t)) if ok else None


class GlobalPlanner(ObservedPlanner):
    """Shortest paths over the whole graph (privileged: the oracle baseline only)."""

    name = "global shortest paths"

    def __init__(self, graph: Any) -> None:
        self.graph = graph

    def route(self, mem: SlotMemory, source: int, target: int) -> list[int] | None:
        mem.plans.append((mem.steps, target, target in mem.seen))
        return [int(x) for x in self.graph.shortest_path_indices(source, target)]

    def nearest(self, mem: SlotMemory, source: int, targets: Sequence[int]) -> int | None:
        return min(targets, key=lambda t: (float(self.graph.distances[source, t]), t)) if targets else None


# --- features -------------------------------------------------------------------------------
def step_features(view: StepView, mem: SlotMemory) -> dict[str, np.ndarray]:
    """Features of one slot's step, from its observations and memory.

    Per candidate (``cand``, ``(K, CAND_FEATURES)``): sin and cos of the relative heading, edge
    length / 3 m, visited, estimated to show the target room type, a room type the instruction
    mentions, the current room's estimated type, FREE toward it / 5 m, the recogniser's
    probability of the target type there, and the :func:`closeness` of the target object and of
    the instruction's landmark detected toward it (0 unless it is estimated to show the target
    type). ``cand_type`` the estimated room type. Global (``glob``): estimated to be in a room of
    the target type, target detected here, steps / 40, steps in the target room / 10, unvisited
    candidates of the target type left, number of candidates / 8, closeness of the target and of
    the landmark here (0 outside rooms of the target type), the probability of the target type
    here. ``cur_type``, ``target_type``. The LLM-only agent gets the same observations as text
    (:func:`describe_observation`).
    """
    tgt = mem.target_type
    mentioned = {ROOM_TYPE_INDEX[t] for t in mem.parsed.mentioned_types if t in ROOM_TYPE_INDEX}
    cur = view.room_type
    obj, lm = mem.parsed.object_name, mem.parsed.landmark_name
    k = len(view.candidates)
    cand = np.zeros((k, CAND_FEATURES), dtype=np.float32)
    ctype = np.zeros(k, dtype=np.int64)
    for i, c in enumerate(view.candidates):
        t = c.room_type
        ctype[i] = max(t, 0)
        is_t = float(t == tgt)
        cand[i] = (np.sin(c.rel_heading), np.cos(c.rel_heading), c.distance / 3.0, float(c.node in mem.visited), is_t,
                   float(t in mentioned), float(t == cur), c.free / 5.0, float(c.room_probs[tgt]) if tgt >= 0 else 0.0,
                   is_t * closeness(view, obj, toward=c.j), is_t * closeness(view, lm, toward=c.j))  # fmt: skip
    in_room = float(cur == tgt)
    unvisited_target = sum(1 for c in view.candidates if c.room_type == tgt and c.node not in mem.visited)
    glob = np.array([in_room, float(closeness(view, obj) > 0), mem.steps / 40.0, mem.steps_in_room / 10.0,
                     float(unvisited_target > 0), k / 8.0, in_room * closeness(view, obj), in_room * closeness(view, lm),
                     float(view.room_probs[tgt]) if tgt >= 0 else 0.0], dtype=np.float32)  # fmt: skip
    return {"cand": cand, "cand_type": ctype, "glob": glob, "cur_type": np.int64(max(cur, 0)), "target_type": np.int64(max(tgt, 0))}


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
    """Base of the NAV-NF agents: per-slot memory from the observations, then :meth:`decide`.

    ``act(observations)`` reads nothing but the observations (see the module docstring).
    """

    name = "base"
    privileged: tuple[str, ...] = ()
    #: What the agent's text planner is ("none" for no language model at all, :data:`RULE_PLANNER`
    #: for a rule set, else the server's model name; reports print it).
    llm = "none"
    #: Keep a one-line summary of every step in ``SlotMemory.log`` (the LLM prompts' history).
    log_history = False

    #: Keep the memory of every finished episode in :attr:`memories` (tests, analysis).
    keep_memories = False

    def __init__(self, seed: int = 0, max_steps: int = 40) -> None:
        self.seed = seed
        self.max_steps = max_steps
        self.mem: dict[int, SlotMemory] = {}
        self.memories: list[SlotMemory] = []
        self.rngs: dict[int, np.random.Generator] = {}
        self._pending: set[int] = set()

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            old = self.mem.pop(int(s), None)
            if old is not None and self.keep_memories:
                self.memories.append(old)
            self._pending.add(int(s))
            self.rngs[int(s)] = np.random.default_rng(episode_seed(self.seed, str(episode_ids[s])))

    def planner(self, slot: int) -> ObservedPlanner:
        """The path planner of ``slot`` (the observed subgraph)."""
        return _OBSERVED

    def _step(self, observations: Mapping[str, np.ndarray]) -> tuple[list[int], dict[int, StepView]]:
        live, views = [], {}
        for b in range(len(observations["active"])):
            if not observations["active"][b]:
                continue
            if b in self._pending or b not in self.mem:
                self.mem[b] = new_memory(str(observations["instruction"][b]))
                self._pending.discard(b)
            v = slot_view(observations, b)
            update_memory(v, self.mem[b])
            live.append(b)
            views[b] = v
        return live, views

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        out = np.full(len(observations["active"]), GraphSim.STOP, dtype=np.int64)
        live, views = self._step(observations)
        if live:
            for b, a in zip(live, self.decide(views, live)):
                out[b] = a
                mem = self.mem[b]
                if self.log_history:
                    mem.log.append(step_summary(views[b], mem, int(a), mem.thought))
                    mem.thought = ""
                mem.steps += 1
        return out

    def decide(self, views: dict[int, StepView], slots: list[int]) -> list[int]:
        raise NotImplementedError


_OBSERVED = ObservedPlanner()


class RandomNavNFAgent(_MemoryAgent):
    """Random candidates for ``moves`` steps, then STOP or NOT_FOUND at random (seeded per episode)."""

    name = "random"

    def __init__(self, seed: int = 0, moves: int = 8) -> None:
        super().__init__(seed)
        self.moves = moves

    def decide(self, views: dict[int, StepView], slots: list[int]) -> list[int]:
        out = []
        for b in slots:
            rng = self.rngs[b]
            n = len(views[b].candidates)
            if self.mem[b].steps >= self.moves or n == 0:
                out.append(GraphSim.STOP if rng.random() < 0.5 else GraphSim.NOT_FOUND)
            else:
                out.append(int(views[b].candidates[int(rng.integers(n))].j))
        return out


class AlwaysNotFoundAgent(_MemoryAgent):
    """Answers NOT_FOUND at once: the shortcut the F1 and S_reach terms of R&F SPL punish."""

    name = "always_not_found"

    def decide(self, views: dict[int, StepView], slots: list[int]) -> list[int]:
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


def _column(view: StepView, i: int) -> int:
    """The candidate column of the ``i``-th listed candidate."""
    return view.candidates[i].j


class SupervisedNavNFAgent(_MemoryAgent):
    """One-stage learned agent: :class:`CandidateScorer` over candidates + STOP + NOT_FOUND, greedy."""

    name = "supervised"

    def __init__(self, model: Any, seed: int = 0, max_steps: int = 40) -> None:
        super().__init__(seed, max_steps)
        self.model = model.eval()

    def decide(self, views: dict[int, StepView], slots: list[int]) -> list[int]:
        feats = [step_features(views[b], self.mem[b]) for b in slots]
        logits = scorer_logits(self.model, feats)
        out = []
        for i, b in enumerate(slots):
            k = len(feats[i]["cand_type"])
            row = np.concatenate([logits[i, :k], logits[i, -2:]])
            a = _greedy(row, k, True)
            if a >= 0 and self.mem[b].steps >= self.max_steps - 1:
                a = GraphSim.STOP if row[k] >= row[k + 1] else GraphSim.NOT_FOUND
            out.append(_column(views[b], a) if a >= 0 else a)
        return out


class RoomExplorer:
    """ROAM's second stage: search the room the navigator reached, then answer.

    Every step it reads the detector at the current viewpoint and, when the recogniser puts the
    viewpoint in a room of the target type, remembers it if the instruction's object was
    detected, ranked by the :func:`closeness` of the object there (summed over every detection of
    that name when ``all_instances``: with four chairs in the room, the viewpoint near most of them
    is the likeliest to see the one meant) plus ``landmark_weight`` times the closeness of the
    instruction's landmark ("the chair next to the table" prefers the chairs seen together with the
    table); candidates toward which the object was detected become leads. Then:

    * explore: an unvisited candidate estimated to be of the target type (with FREE,
      ``use_free``, only one the free space reaches), a lead first, then the one with the most
      free space (FREE) or the first listed; else walk back to the nearest viewpoint of the
      target type seen but not visited (over the observed subgraph);
    * once the room is covered (nothing left to visit), or ``max_explore_steps`` were spent in
      it, or the walk to the best sighting would use up the episode's remaining steps: walk to
      the best-ranked sighting and STOP there, or answer NOT_FOUND if the object was never seen;
    * with ``stop_depth`` set, a sighting at most that many metres away ends the search at
      once (STOP) -- shorter walks, more wrong instances (the default ``None`` searches the
      whole room first).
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

    def observe(self, view: StepView, mem: SlotMemory) -> None:
        """Record this step's sightings (call once per step in stage 2, before :meth:`act`)."""
        tgt = mem.target_type
        name = mem.parsed.object_name
        if not name or view.room_type != tgt:
            return
        c = closeness(view, name, total=self.all_instances)
        if c > 0:
            score = c + (self.landmark_weight * closeness(view, mem.parsed.landmark_name) if mem.parsed.landmark_name else 0.0)
            mem.sightings[view.here] = -score
            mem.sighting_depth[view.here] = nearest_depth(view, name)
        for cv in view.candidates:
            if cv.room_type == tgt and closeness(view, name, toward=cv.j) > 0:
                mem.leads.add(cv.node)

    def act(self, view: StepView, mem: SlotMemory, planner: ObservedPlanner) -> int:
        """The action (a candidate column, ``GraphSim.STOP`` or ``GraphSim.NOT_FOUND``)."""
        self.observe(view, mem)
        here = view.here
        best = min(mem.sightings, key=lambda n: (mem.sightings[n], n)) if mem.sightings else None
        steps_left = self.max_steps - 1 - mem.steps  # moves still possible before the last step
        if best is not None:
            near_enough = self.stop_depth is not None and mem.sighting_depth[best] <= self.stop_depth
            route = planner.route(mem, here, best) if best != here else [here]
            if near_enough or route is None or len(route) - 1 >= steps_left:
                return self._go_and_stop(view, mem, best, route, steps_left)
        explore = None if mem.steps_in_room > self.max_explore_steps or steps_left <= 0 else self._explore(view, mem, planner)
        if explore is not None:
            return explore
        if best is not None:
            route = planner.route(mem, here, best) if best != here else [here]
            return self._go_and_stop(view, mem, best, route, steps_left)
        return GraphSim.NOT_FOUND

    @staticmethod
    def _move_to(view: StepView, node: int) -> int:
        for c in view.candidates:
            if c.node == node:
                return c.j
        raise AssertionError(f"viewpoint {node} is not a candidate of {view.here}")  # a route's first hop always is

    def _go_and_stop(self, view: StepView, mem: SlotMemory, best: int, route: list[int] | None, steps_left: int) -> int:
        if best == view.here:
            return GraphSim.STOP
        if route is None or len(route) - 1 > steps_left:  # out of steps before getting there
            return GraphSim.STOP if view.here in mem.sightings else GraphSim.NOT_FOUND
        return self._move_to(view, route[1])

    def _explore(self, view: StepView, mem: SlotMemory, planner: ObservedPlanner) -> int | None:
        tgt = mem.target_type
        options = []
        for c in view.candidates:
            if c.node in mem.visited or c.room_type != tgt:
                continue
            if self.use_free and c.free + 0.25 < c.distance:
                continue  # FREE: something stands between here and there
            options.append(c)
        if options:
            if self.use_free:
                return max(options, key=lambda c: (c.node in mem.leads, c.free, -c.j)).j
            leads = [c for c in options if c.node in mem.leads]
            return (leads or options)[0].j
        # Walk back toward a viewpoint of the room seen earlier but not visited yet.
        left = sorted(n for n in mem.seen if n not in mem.visited and mem.node_type.get(n) == tgt)
        if left:
            target = planner.nearest(mem, view.here, left)
            if target is not None:
                route = planner.route(mem, view.here, target)
                if route is not None and len(route) > 1:
                    return self._move_to(view, route[1])
        return None


def _llm_planner(llm_config: Any, chat_log: Any, role: str, max_steps: int, history_steps: int, fallback: str) -> Any:
    """A :class:`lingonav.agents.llm_planner.LLMPlanner` on its own client (config: the
    environment's, or a replayed log's, when not given)."""
    from lingonav.agents.llm_planner import LLMPlanner
    from lingonav.language.chatlog import resolve_llm_config
    from lingonav.language.rewriter import ChatClient

    config = llm_config if llm_config is not None else resolve_llm_config(log=chat_log)
    return LLMPlanner(ChatClient(config, log=chat_log), role, max_steps=max_steps, history_steps=history_steps, fallback=fallback)


class ROAMAgent(_MemoryAgent):
    """Two stages: the learned room navigator (reach paths only), then the room search.

    The stage switch is the room recogniser's estimate: stage 2 starts at the first viewpoint it
    puts in a room of the instruction's target type.

    Args:
        navigator: the trained :class:`CandidateScorer` of stage 1.
        seed: seeds the per-episode random streams.
        use_free: FREE in the rule explorer (``False``: ``roam_no_free``).
        max_steps: the episode's step limit.
        stage2: ``"rule"`` (default): :class:`RoomExplorer`, reported as :data:`RULE_PLANNER`;
            ``"llm"``: each stage-2 step asks an OpenAI-compatible chat server
            (:class:`lingonav.agents.llm_planner.LLMPlanner`, role ``"explore"``); a ``return``
            answer walks back (observed subgraph) to the nearest sighting and STOPs there; a move
            on the last step becomes STOP at a sighting, else NOT_FOUND.
        llm_config: the server (:class:`lingonav.language.rewriter.LLMConfig`; default: the
            environment, or the replayed log's).
        chat_log: a :class:`lingonav.language.chatlog.ChatLog` to record or replay every exchange.
        fallback: the safe action after a step without a valid answer: ``"rule"`` (default, the
            rule explorer's action for that step) or ``"not_found"``; counted in ``fallbacks``.
        history_steps: earlier steps shown in the prompt.
    """

    name = "roam"
    llm = RULE_PLANNER

    def __init__(
        self, navigator: Any, seed: int = 0, *, use_free: bool = True, max_steps: int = 40, stage2: str = "rule",
        llm_config: Any = None, chat_log: Any = None, fallback: str = "rule", history_steps: int = 12,
    ) -> None:  # fmt: skip
        super().__init__(seed, max_steps)
        if stage2 not in ("rule", "llm"):
            raise OptionError("stage2", f"must be 'rule' or 'llm', got {stage2!r}")
        self.navigator = navigator.eval()
        self.explorer = RoomExplorer(use_free=use_free, max_steps=max_steps)
        self.stage2 = stage2
        self.name = ("roam" if use_free else "roam_no_free") + ("_llm" if stage2 == "llm" else "")
        self.llm_planner: Any = None
        self.chat: Any = None
        if stage2 == "llm":
            self.llm_planner = _llm_planner(llm_config, chat_log, "explore", max_steps, history_steps, fallback)
            self.chat = self.llm_planner.chat
            self.llm = str(self.chat.config.model)
            self.log_history = True

    @property
    def fallbacks(self) -> int:
        """Stage-2 steps that took the safe action (no valid LLM answer); 0 with the rule explorer."""
        return self.llm_planner.stats.fallbacks if self.llm_planner is not None else 0

    def decide(self, views: dict[int, StepView], slots: list[int]) -> list[int]:
        out: dict[int, int] = {}
        nav = []
        for b in slots:
            mem = self.mem[b]
            if mem.stage == 1 and views[b].room_type == mem.target_type:
                mem.stage = 2  # halt the navigator on entering the target room
            if mem.stage == 2:
                if self.llm_planner is not None:
                    out[b] = self._explore_llm(views[b], mem, self.planner(b))
                else:
                    out[b] = self.explorer.act(views[b], mem, self.planner(b))
            else:
                nav.append(b)
        if nav:
            feats = [step_features(views[b], self.mem[b]) for b in nav]
            logits = scorer_logits(self.navigator, feats)
            for i, b in enumerate(nav):
                k = len(feats[i]["cand_type"])
                a = _greedy(np.concatenate([logits[i, :k], logits[i, -2:]]), k, False) if k else GraphSim.NOT_FOUND
                out[b] = _column(views[b], a) if a >= 0 else a
        return [out[b] for b in slots]

    def _explore_llm(self, view: StepView, mem: SlotMemory, planner: ObservedPlanner) -> int:
        """One stage-2 step decided by the LLM (see the class docstring)."""
        self.explorer.observe(view, mem)
        steps_left = self.max_steps - 1 - mem.steps
        if mem.returning is None:
            act = self.llm_planner.ask(view, mem)
            if act is None:
                return self.explorer.act(view, mem, planner) if self.llm_planner.fallback == "rule" else GraphSim.NOT_FOUND
            mem.thought = act.thought
            if act.action == "move":
                if steps_left <= 0:
                    return GraphSim.STOP if view.here in mem.sightings else GraphSim.NOT_FOUND
                return view.candidates[act.candidate].j
            if act.action == "stop":
                return GraphSim.STOP
            if act.action == "not_found":
                return GraphSim.NOT_FOUND
            mem.returning = min(mem.sightings, key=lambda n: (mem.sightings[n], n))
        best = mem.returning
        route = planner.route(mem, view.here, best) if best != view.here else [view.here]
        return self.explorer._go_and_stop(view, mem, best, route, steps_left)


class OracleROAMAgent(ROAMAgent):
    """ROAM with perfect perception and global paths -- privileged, the upper baseline.

    It reads the batch for ground-truth room types, the verifier's detector
    (:func:`lingonav.tasks.navnf_sensors.oracle_observations`) and the whole graph's shortest
    paths (:class:`GlobalPlanner`); the navigator and the explorer are ROAM's own.
    """

    privileged = ("room_labels", "verifier_detector", "global_paths")

    def __init__(self, navigator: Any, seed: int = 0, *, use_free: bool = True, max_steps: int = 40) -> None:
        super().__init__(navigator, seed, use_free=use_free, max_steps=max_steps)
        self.name = "roam (oracle perception)"
        self._planners: dict[int, GlobalPlanner] = {}

    def planner(self, slot: int) -> ObservedPlanner:
        return self._planners[slot]

    def act(self, observations: Mapping[str, np.ndarray], batch: Any) -> np.ndarray:  # type: ignore[override]
        for b in range(batch.num_slots):
            if batch.episodes[b] is not None:
                self._planners[b] = GlobalPlanner(batch.sim(batch.scene_of[b]).graph)
        return super().act(oracle_observations(batch, observations))


# --- the LLM-only agent ---------------------------------------------------------------------
def _angle_words(rel: float) -> str:
    deg = int(round(np.degrees(rel)))
    if abs(deg) <= 15:
        return f"{deg} degrees (ahead)"
    return f"{deg} degrees ({'left' if deg < 0 else 'right'})"


def _seen_words(dets: Sequence[Detection]) -> str:
    best: dict[str, float] = {}
    for d in dets:
        best[d.name] = min(best.get(d.name, np.inf), d.depth)
    return ", ".join(f"{n} ({d:.1f} m)" for n, d in sorted(best.items()))


def describe_observation(view: StepView, mem: SlotMemory) -> str:
    """The text observation of a slot: the estimated room, the objects detected here (each name
    with the depth of its nearest detection), and per direction (one per navigable viewpoint)
    the angle, distance, estimated room type, the objects detected toward it and whether it was
    visited -- the observations of :func:`step_features`, in words."""
    lines = [f"You are in a {type_name(view.room_type)}."]
    lines.append("Objects seen here: " + (_seen_words(view.detections) or "none") + ".")
    lines.append("Navigable viewpoints:")
    for i, c in enumerate(view.candidates):
        seen = _seen_words([d for d in view.detections if d.toward == c.j])
        lines.append(
            f"  {i}: {_angle_words(c.rel_heading)}, {c.distance:.1f} m, {type_name(c.room_type)}"
            + (f", you see: {seen}" if seen else "") + (", visited" if c.node in mem.visited else "")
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

    1. in a room of the target type, the instruction's object seen here within
       :data:`STOP_DISTANCE`: stop;
    2. the object seen toward a listed viewpoint of the target room type (or from inside the
       target room): move to the one it is seen nearest toward;
    3. in a room of the target type: move to an unvisited viewpoint of that room type (the
       first listed), else stop if the object was seen here at all, else answer NOT_FOUND;
    4. elsewhere: an unvisited viewpoint showing the target room type, else one showing a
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
    seen_here = _parse_seen(near_m.group(1) if near_m else None).get(obj) if obj else None
    if obj:
        if room == tgt and seen_here is not None and seen_here <= STOP_DISTANCE:
            return {"action": "stop"}
        toward = [(d, int(m.group(1))) for m in lines if (m.group(4) == tgt or room == tgt)
                  for n, d in _parse_seen(m.group(5)).items() if n == obj]  # fmt: skip
        if toward:
            return {"action": "move", "candidate": min(toward)[1]}
    unvisited = [c for c in cands if not c[2]]
    if room == tgt:
        same = [c for c in unvisited if c[1] == room]
        if same:
            return {"action": "move", "candidate": same[0][0]}
        return {"action": "stop"} if seen_here is not None else {"action": "not_found"}
    for pick in (
        [c for c in unvisited if c[1] == tgt],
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

    ``offline``: :func:`plan_from_text`, reported as :data:`RULE_PLANNER`. ``llm``: NavGPT-style,
    every step asks an OpenAI-compatible chat server
    (:class:`lingonav.agents.llm_planner.LLMPlanner`, role ``"navigate"``: the instruction, the
    step history with the model's thoughts, the observed candidates and the detector's outputs);
    an answer that is not valid JSON or names no valid action is retried and counted by kind, and
    after the last attempt the safe action is taken (``fallback="rule"``, default: the rule
    planner's action for that step; ``"not_found"``), counted in ``fallbacks``. A move on the last
    step becomes NOT_FOUND. ``llm`` (what reports print): :data:`RULE_PLANNER` offline, else the
    server's model name.

    Args:
        seed: seeds the per-episode random streams.
        planner: ``"offline"`` or ``"llm"``.
        max_steps: the episode's step limit.
        llm_config: the server (:class:`lingonav.language.rewriter.LLMConfig`; default: the
            environment, or the replayed log's).
        chat_log: a :class:`lingonav.language.chatlog.ChatLog` to record or replay every exchange.
        fallback: the safe action, ``"rule"`` or ``"not_found"``.
        history_steps: earlier steps shown in the prompt.
    """

    name = "llm_only"

    def __init__(
        self, seed: int = 0, planner: str = "offline", max_steps: int = 40, llm_config: Any = None, *,
        chat_log: Any = None, fallback: str = "rule", history_steps: int = 12,
    ) -> None:  # fmt: skip
        super().__init__(seed, max_steps)
        if planner not in ("offline", "llm"):
            raise OptionError("planner", f"must be 'offline' or 'llm', got {planner!r}")
        self.planner_kind = planner
        self.llm_planner: Any = None
        self.chat: Any = None
        self.llm = RULE_PLANNER
        if planner == "llm":
            self.llm_planner = _llm_planner(llm_config, chat_log, "navigate", max_steps, history_steps, fallback)
            self.chat = self.llm_planner.chat
            self.llm = str(self.chat.config.model)
            self.name = "navgpt"
            self.log_history = True

    @property
    def fallbacks(self) -> int:
        """Steps that took the safe action (no valid LLM answer); 0 offline."""
        return self.llm_planner.stats.fallbacks if self.llm_planner is not None else 0

    def decide(self, views: dict[int, StepView], slots: list[int]) -> list[int]:
        out = []
        for b in slots:
            mem, view = self.mem[b], views[b]
            if self.llm_planner is not None:
                act = self.llm_planner.ask(view, mem)
                if act is None:
                    rule = self.llm_planner.fallback == "rule"
                    plan = plan_from_text(mem.instruction, describe_observation(view, mem), mem.history) if rule else {"action": "not_found"}
                else:
                    plan = {"action": act.action, "candidate": act.candidate}
                    mem.thought = act.thought
            else:
                plan = plan_from_text(mem.instruction, describe_observation(view, mem), mem.history)
            if plan["action"] == "move" and mem.steps < self.max_steps - 1 and 0 <= plan["candidate"] < len(view.candidates):
                mem.history.append(str(plan["candidate"]))
                out.append(view.candidates[int(plan["candidate"])].j)
            elif plan["action"] == "stop":
                out.append(GraphSim.STOP)
            else:
                out.append(GraphSim.NOT_FOUND)
        return out


def agent_llm(agent: Any) -> str:
    """What a report prints as an agent's language model: ``"none"``, :data:`RULE_PLANNER` or a model name."""
    return str(getattr(agent, "llm", "none"))
