"""Street route-following agents on observations: the trivial baselines and the directions program.

All follow :mod:`lingonav.tasks.loop`'s protocol (``reset(mask, episode_ids)``,
``act(observations)``) on :class:`lingonav.tasks.street.StreetTaskBatch`'s observations;
actions are candidate indices, ``STOP = -1``. None reads the batch.

* :class:`GoStraightAgent` -- the language-blind baseline of issue 18: the candidate nearest
  straight ahead every step, STOP after ``moves`` moves (the mean length of the training
  routes).
* :class:`RandomWalkAgent` -- the floor: STOP with probability ``stop_probability`` per step
  (``1 / mean route length``), else a uniformly random candidate; seeded per episode.
* :class:`DirectionsProgramAgent` -- the agent beyond the seed (issue 18, item 4): it parses
  the directions (either instruction style) into a program of maneuvers
  (:func:`lingonav.language.route_instructions.parse_directions`: head, turns after a
  distance or at the n-th cross street, forks, bends, arrive) and executes it with what it
  observes: the compass for the first heading, the candidates' relative headings to tell
  straight on, forks and turns apart and to count junctions (a node with at least two ways on
  besides back), and the candidates' distances as odometry. No graph, no node ids, no
  street names (the views carry no street signs). The same agent follows the directions
  written without street names on a bare graph (the real Touchdown graph:
  :func:`~lingonav.language.route_instructions.describe_unnamed_route`, "turn left at the 2nd
  intersection", "continue through 2 intersections, then ...").

Execution of one maneuver ``M`` (``walked`` metres and ``junctions`` junctions since the
previous one): keep straight on (the candidate nearest 0 degrees within 60; a lone way on
where the street bends) until a node offers a way matching ``M`` (its turn class: straight
under 20 degrees, slight 20-60, turn or sharp turn 60-150, U-turn above, else the way on that
side nearest the stated angle within 60 degrees; the left/right branch of a fork for "keep":
:func:`~lingonav.language.route_instructions.resolve_turn`, which the no-street-names
directions are written against); take it there if ``M`` names the n-th cross street and this is junction ``n``,
or if ``walked >= D - min(tol, s / 2)`` with ``D +- tol`` the stated distance and ``s`` the
mean spacing between the junctions passed so far (from one junction to the next; the stretch
from the start to the first junction does not count), so that of the junctions within the
distance's rounding it takes the one nearest ``D``, or once ``walked > D + tol`` (a late
recovery). ``D +- tol`` is the range of distances the text's rounding stands for
(:func:`~lingonav.language.route_instructions.parse_distance`: ``"0.1 mi"`` is 197 +- 44 m). "Arrive"
stops at the node nearest the stated distance: STOP when one more step straight on would end
farther from it; when the goal description names a shop ("Destination will be on the left,
past the bakery"), it stops instead where that shop's sign shows in the panorama's OCR
features in the view the description implies (behind, abreast or ahead on that side), from
``D - tol`` on, and looks until ``D + search_fraction * tol`` before stopping anyway.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from lingonav.language.route_instructions import (
    Maneuver,
    parse_directions,
    resolve_turn,
    straight_on,
)
from lingonav.language.speaker import tokenize
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.street import ViewConfig

__all__ = ["DirectionsProgramAgent", "GoStraightAgent", "RandomWalkAgent", "street_episode_seed"]

STOP = GraphSim.STOP
#: Degrees: a candidate at least this far round is the way the agent came from (GraphSim puts
#: the previous node at exactly +180 after a move).
BEHIND_DEG = 179.5
_VIEWS = ViewConfig()
#: Agent-relative views (``k * 45`` degrees clockwise) where the goal's place shows when the
#: agent stands at the goal, by (side, relation): behind, abreast or ahead on that side.
_SIGN_VIEWS: dict[tuple[str, str], tuple[int, ...]] = {
    ("right", "past"): (3,), ("right", "at"): (2,), ("right", "just before"): (1,),
    ("left", "past"): (5,), ("left", "at"): (6,), ("left", "just before"): (7,),
}
_COMPASS_DEG = {"north": 0.0, "northeast": 45.0, "east": 90.0, "southeast": 135.0, "south": 180.0,
                "southwest": 225.0, "west": 270.0, "northwest": 315.0}  # fmt: skip


def street_episode_seed(seed: int, episode_id: str) -> list[int]:
    """The seed sequence of one episode's generator (independent of batching)."""
    return [int(seed) & 0x7FFFFFFF, zlib.crc32(str(episode_id).encode())]


def _slots(observations: Mapping[str, np.ndarray]) -> int:
    return int(np.asarray(observations["candidate_mask"]).shape[0])


class GoStraightAgent:
    """The candidate nearest straight ahead every step; STOP after ``moves`` moves.

    The language-blind baseline: with ``moves`` the mean number of moves of the training
    routes, it is "go straight, then stop at the mean length".
    """

    name = "go_straight"

    def __init__(self, moves: int = 39) -> None:
        self.moves = int(moves)
        self.count: dict[int, int] = {}

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            self.count[int(s)] = 0

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        mask = np.asarray(observations["candidate_mask"], dtype=bool)
        score = np.where(mask, np.abs(np.asarray(observations["candidate_heading"], dtype=np.float64)), np.inf)
        out = np.argmin(score, axis=1).astype(np.int64)
        for b in range(len(out)):
            k = self.count.get(b, 0)
            if k >= self.moves or not mask[b].any():
                out[b] = STOP
            self.count[b] = k + 1
        return out


class RandomWalkAgent:
    """STOP with probability ``stop_probability`` per step, else a uniformly random candidate.

    One generator per episode (:func:`street_episode_seed`), so a walk does not depend on
    which episodes share the batch.
    """

    name = "random_walk"

    def __init__(self, seed: int = 0, stop_probability: float = 1.0 / 39.0) -> None:
        self.seed = int(seed)
        self.stop_probability = float(stop_probability)
        self.rngs: dict[int, np.random.Generator] = {}

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            self.rngs[int(s)] = np.random.default_rng(street_episode_seed(self.seed, str(episode_ids[s])))

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        mask = np.asarray(observations["candidate_mask"], dtype=bool)
        out = np.full(len(mask), STOP, dtype=np.int64)
        for b, rng in self.rngs.items():
            n = int(mask[b].sum())
            stop = rng.random() < self.stop_probability
            k = int(rng.integers(max(n, 1)))
            out[b] = STOP if (stop or n == 0) else k
        return out


@dataclass
class _Run:
    """One slot's execution state."""

    program: list[Maneuver]
    ptr: int = 0
    walked: float = 0.0
    junctions: int = 0
    moved: bool = False
    spacing: list[float] = field(default_factory=list)
    since_junction: float = 0.0
    seen_junction: bool = False
    buckets: list[int] | None = None


class DirectionsProgramAgent:
    """Parses the directions into a program and executes it from observations (module docstring).

    Args:
        default_spacing: metres assumed between junctions before any has been passed.
        bend_deg: a way on counts as straight within this many degrees of ahead.
        use_signs: read the goal's shop sign in the panorama's OCR features (see the module docstring).
        search_fraction: how far past the stated distance, in units of its tolerance, to look
            for the sign before stopping anyway.
        ocr_offset, ocr_dim: where the OCR bag of words sits in a view's features and its size
            (:class:`lingonav.tasks.street.ViewConfig`'s defaults).
    """

    name = "directions_program"

    def __init__(
        self, default_spacing: float = 80.0, bend_deg: float = 60.0, *, use_signs: bool = True, search_fraction: float = 0.5,
        ocr_offset: int = _VIEWS.cnn_dim, ocr_dim: int = _VIEWS.ocr_dim,
    ) -> None:
        self.default_spacing = float(default_spacing)
        self.bend_deg = float(bend_deg)
        self.use_signs = bool(use_signs)
        self.search_fraction = float(search_fraction)
        self.ocr_offset = int(ocr_offset)
        self.ocr_dim = int(ocr_dim)
        self.runs: dict[int, _Run | None] = {}

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            self.runs[int(s)] = None  # parsed on the first observation

    # --- matching candidates --------------------------------------------------------------
    def _match(self, m: Maneuver, rel: np.ndarray, ways: np.ndarray) -> int | None:
        """The way (index into the candidates) that executes turn ``m`` here, or ``None``
        (the turn classes of :func:`~lingonav.language.route_instructions.resolve_turn`)."""
        if len(ways) == 0:
            return None
        k = resolve_turn(m.angle, m.fork, rel[ways], self.bend_deg)
        return None if k is None else int(ways[k])

    def _straight(self, rel: np.ndarray, ways: np.ndarray) -> int | None:
        """The way on nearest straight ahead within ``bend_deg`` (or the only way on;
        :func:`~lingonav.language.route_instructions.straight_on`)."""
        k = straight_on(rel[ways], self.bend_deg)
        return None if k is None else int(ways[k])

    def _due(self, run: _Run, m: Maneuver) -> bool:
        """Whether turn ``m`` should be taken at a matching junction here."""
        if m.nth is not None:
            return run.junctions >= m.nth
        if m.distance is None:
            return True
        s = float(np.mean(run.spacing)) if run.spacing else self.default_spacing
        return run.walked >= m.distance - min(m.tolerance, s / 2.0)

    # --- one slot -------------------------------------------------------------------------
    def _buckets(self, m: Maneuver) -> list[int]:
        """OCR buckets of the goal's place name (empty: no name, or no sign to read)."""
        if not self.use_signs or not m.place or m.side is None or m.relation is None or m.place == "park":
            return []
        return [zlib.crc32(t.encode()) % self.ocr_dim for t in tokenize(m.place) if t.isalnum()]

    def _sign_seen(self, pano: np.ndarray, buckets: list[int], m: Maneuver) -> bool:
        """Whether every bucket of the place's name is set in the view the description implies."""
        views = _SIGN_VIEWS[(m.side, m.relation)]
        ocr = pano[list(views), self.ocr_offset : self.ocr_offset + self.ocr_dim]
        return bool((ocr[:, buckets] > 0.5).all(axis=1).any())

    def _step(
        self, run: _Run, rel: np.ndarray, dist: np.ndarray, mask: np.ndarray, compass: float, pano: np.ndarray | None = None
    ) -> int:
        idx = np.flatnonzero(mask)
        if len(idx) == 0:
            return STOP
        ways = idx[np.abs(rel[idx]) < BEHIND_DEG] if run.moved else idx
        if run.moved and len(ways) >= 2:
            run.junctions += 1
            if run.seen_junction:  # junction to junction (the stretch from the start is not a spacing)
                run.spacing.append(run.since_junction)
            run.seen_junction = True
            run.since_junction = 0.0
        prog = run.program
        choice: int | None = None
        while run.ptr < len(prog) and prog[run.ptr].kind == "head":
            if not run.moved:  # face the stated compass direction
                want = _COMPASS_DEG.get(prog[run.ptr].compass or "", None)
                if want is not None:
                    absolute = (compass + rel[idx]) % 360.0
                    choice = int(idx[np.argmin(np.abs((absolute - want + 180.0) % 360.0 - 180.0))])
            run.ptr += 1
        if choice is None and run.ptr < len(prog):
            m = prog[run.ptr]
            if m.kind == "arrive":
                k = self._straight(rel, ways)
                d = m.distance if m.distance is not None else 0.0
                if run.buckets is None:
                    run.buckets = self._buckets(m)
                if run.buckets and pano is not None:
                    # The goal description names a shop: stop where its sign shows in the view the
                    # description implies, within the distance's rounding; else at the window's end.
                    if run.walked >= d - m.tolerance and self._sign_seen(pano, run.buckets, m):
                        return STOP
                    if k is None or run.walked + float(dist[k]) > d + self.search_fraction * m.tolerance:
                        return STOP
                elif k is None or abs(run.walked - d) <= abs(run.walked + float(dist[k]) - d):
                    return STOP
                choice = k
            else:
                k = self._match(m, rel, ways)
                late = m.distance is not None and run.walked > m.distance + m.tolerance
                if k is not None and (self._due(run, m) or late):
                    run.ptr += 1
                    run.walked = 0.0
                    run.junctions = 0
                    choice = k
                else:
                    choice = self._straight(rel, ways)
                    if choice is None:  # the street ends here: the pending turn's way, else the nearest way on
                        choice = k if k is not None else (int(ways[np.argmin(np.abs(rel[ways]))]) if len(ways) else None)
        elif choice is None:
            return STOP  # program done
        if choice is None:
            return STOP
        run.walked += float(dist[choice])
        run.since_junction += float(dist[choice])
        run.moved = True
        return int(choice)

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        n = _slots(observations)
        texts = observations["instruction_text"]
        rel = np.degrees(np.asarray(observations["candidate_heading"], dtype=np.float64))
        dist = np.asarray(observations["candidate_distance"], dtype=np.float64)
        mask = np.asarray(observations["candidate_mask"], dtype=bool)
        compass = np.degrees(np.asarray(observations["compass"], dtype=np.float64)).reshape(n)
        pano = observations.get("panorama")
        out = np.full(n, STOP, dtype=np.int64)
        for b in range(n):
            if b not in self.runs:
                continue
            run = self.runs[b]
            if run is None:
                run = self.runs[b] = _Run(parse_directions(str(texts[b])))
            out[b] = self._step(run, rel[b], dist[b], mask[b], float(compass[b]), None if pano is None else np.asarray(pano[b]))
        return out


def mean_moves(paths: Sequence[Sequence[str]]) -> float:
    """Mean number of moves of reference paths (the baselines' stop length)."""
    return float(np.mean([len(p) - 1 for p in paths])) if len(paths) else math.nan


__all__ += ["mean_moves"]
