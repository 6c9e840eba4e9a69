"""A template speaker: turns a reference path through a house into an instruction.

It describes the rooms the path leaves and enters, the turn taken at each room change,
landmarks (objects) passed on the way and the goal, with several phrasings per step and
synonyms for rooms and objects, all drawn from a seeded generator:

    "Leave the bedroom, turn left down the hallway and stop in the kitchen by the fridge."

Turns are measured at each room change: the direction of travel into the new room against
the direction before it (or the start heading), straight within 30 degrees, "turn around"
beyond 150 degrees.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lingonav.language.lexicon import object_phrase, room_phrase, verbs_for
from lingonav.world.scene import Scene
from lingonav.world.visibility import object_visibility

#: Objects hung on walls or ceilings make poor landmarks for walking.
_NOT_LANDMARKS = {"picture", "lighting", "curtain", "blinds", "mirror", "window", "board_panel"}


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def turn_word(delta: float) -> str:
    """``"straight"``, ``"left"``, ``"right"`` or ``"around"`` for a heading change (radians, clockwise +)."""
    deg = np.degrees(_wrap(delta))
    if abs(deg) <= 30:
        return "straight"
    if abs(deg) >= 150:
        return "around"
    return "right" if deg > 0 else "left"


@dataclass
class PathSegment:
    """A maximal run of the path inside one room: its room, first/last node index and the turn on entry."""

    room: int
    first: int
    last: int
    turn: str


def path_segments(scene: Scene, path: Sequence[str], start_heading: float) -> list[PathSegment]:
    """Split a viewpoint path into per-room segments (viewpoints with no room join the previous one)."""
    g = scene.navgraph
    assert g is not None
    idx = [g.index(n) for n in path]
    rooms = [int(g.node_rooms[i]) for i in idx]
    pos = g.positions[idx, :2]
    segs: list[PathSegment] = []
    heading = start_heading
    for k, rid in enumerate(rooms):
        if k > 0:
            d = pos[k] - pos[k - 1]
            if np.hypot(*d) > 1e-9:
                new_heading = float(np.arctan2(d[0], d[1]))
            else:
                new_heading = heading
        else:
            new_heading = heading
        if rid < 0 and segs:
            segs[-1].last = k
        elif not segs or segs[-1].room != rid:
            prev = heading
            if k >= 2:
                d0 = pos[k - 1] - pos[k - 2]
                if np.hypot(*d0) > 1e-9:
                    prev = float(np.arctan2(d0[0], d0[1]))
            segs.append(PathSegment(rid, k, k, turn_word(new_heading - prev) if k > 0 else "straight"))
        else:
            segs[-1].last = k
        heading = new_heading
    return segs


class TemplateSpeaker:
    """Seeded template instructions for graph paths in procedural houses.

    Args:
        landmark_rate: probability of mentioning an object passed in an intermediate room.
        synonyms: draw room and object synonyms (otherwise the canonical names).
    """

    def __init__(self, *, landmark_rate: float = 0.5, synonyms: bool = True) -> None:
        self.landmark_rate = landmark_rate
        self.synonyms = synonyms

    # -- pieces ---------------------------------------------------------------------
    def _room(self, scene: Scene, rid: int, rng: np.random.Generator) -> str:
        return room_phrase(scene.room(rid).type, rng if self.synonyms else None)

    def _obj(self, name: str, rng: np.random.Generator) -> str:
        return object_phrase(name, rng if self.synonyms else None)

    def _landmark(self, scene: Scene, nodes: Sequence[int], rid: int, rng: np.random.Generator, avoid: set[int]) -> int | None:
        """An object in room ``rid`` seen within 2 m from one of ``nodes``, or None."""
        visible, dist = object_visibility(scene)
        if visible.shape[1] == 0:
            return None
        near = (visible[list(nodes)] & (dist[list(nodes)] <= 2.0)).any(axis=0)
        cands = [
            o.id for k, o in enumerate(scene.objects)
            if near[k] and o.room == rid and o.category not in _NOT_LANDMARKS and o.id not in avoid
        ]
        if not cands:
            return None
        return int(cands[int(rng.integers(len(cands)))])

    def _object(self, scene: Scene, oid: int):  # noqa: ANN202 - small private helper
        return next(o for o in scene.objects if o.id == oid)

    # -- the instruction ------------------------------------------------------------
    def describe(
        self,
        scene: Scene,
        path: Sequence[str],
        start_heading: float,
        *,
        seed: int,
        target_object: int | None = None,
    ) -> str:
        """An instruction for walking ``path``; with ``target_object``, it ends with what to do to it."""
        rng = np.random.default_rng(seed)
        g = scene.navgraph
        assert g is not None
        segs = path_segments(scene, path, start_heading)
        idx = [g.index(n) for n in path]
        parts: list[str] = []
        used: set[int] = set() if target_object is None else {target_object}
        first = segs[0]
        if len(segs) == 1:
            parts.append(rng.choice(["Walk across the {r}", "Move through the {r}", "Cross the {r}"]).format(
                r=self._room(scene, first.room, rng)))
        else:
            parts.append(rng.choice(["Leave the {r}", "Exit the {r}", "Walk out of the {r}", "Go out of the {r}"]).format(
                r=self._room(scene, first.room, rng)))
        for seg in segs[1:-1]:
            r = self._room(scene, seg.room, rng)
            if seg.turn == "straight":
                text = rng.choice(["go straight through the {r}", "continue through the {r}", "walk straight into the {r}"])
            elif seg.turn == "around":
                text = rng.choice(["turn around and go through the {r}", "turn back into the {r}"])
            else:
                text = rng.choice(["turn {t} into the {r}", "turn {t} down the {r}", "go {t} through the {r}", "head {t} into the {r}"])
            text = text.format(r=r, t=seg.turn)
            if rng.random() < self.landmark_rate:
                lm = self._landmark(scene, idx[seg.first : seg.last + 1], seg.room, rng, used)
                if lm is not None:
                    used.add(lm)
                    text += rng.choice([" past the {o}", ", passing the {o}", " and walk by the {o}"]).format(
                        o=self._obj(self._object(scene, lm).name, rng))
            parts.append(text)
        last = segs[-1]
        final_nodes = idx[last.first : last.last + 1] if len(segs) > 1 else idx[-1:]
        if target_object is not None:
            o = self._object(scene, target_object)
            verb = str(rng.choice(list(verbs_for(o.name, o.category))))
            entry = "" if len(segs) == 1 else rng.choice(["enter the {r}", "go into the {r}", "walk into the {r}"]).format(
                r=self._room(scene, last.room, rng))
            goal = f"{verb} the {self._obj(o.name, rng)}"
            tail = f"{entry} and {goal}" if entry else goal
        else:
            anchor = self._landmark(scene, final_nodes[-1:], last.room, rng, used)
            r = self._room(scene, last.room, rng)
            if len(segs) == 1:
                stop = rng.choice(["stop by the {o}", "wait near the {o}", "stop next to the {o}"]) if anchor is not None else "stop there"
            else:
                if last.turn in ("left", "right"):
                    lead = rng.choice(["turn {t} into the {r}", "go {t} into the {r}"]).format(t=last.turn, r=r)
                else:
                    lead = rng.choice(["enter the {r}", "go into the {r}", "walk into the {r}"]).format(r=r)
                stop = lead + (rng.choice([" and stop by the {o}", " and wait near the {o}", " and stop next to the {o}"]) if anchor is not None else rng.choice([" and stop", " and wait there"]))
            tail = stop.format(o=self._obj(self._object(scene, anchor).name, rng)) if anchor is not None else stop
        parts.append(tail)
        if len(parts) == 2:
            text = f"{parts[0]} and {parts[1]}."
        else:
            text = ", ".join(parts[:-1]) + f" and {parts[-1]}."
        return text[0].upper() + text[1:]


_TOKEN = re.compile(r"[a-z]+(?:-[a-z]+)*|\d+|[.,!?]")


def tokenize(text: str) -> list[str]:
    """Lower-cased word and punctuation tokens."""
    return _TOKEN.findall(text.lower())


def instruction_stats(instructions: Sequence[str]) -> dict[str, float]:
    """Vocabulary size and length statistics (in tokens) of a set of instructions."""
    lengths = np.array([len(tokenize(t)) for t in instructions]) if instructions else np.zeros(0)
    vocab = {w for t in instructions for w in tokenize(t)}
    return {
        "instructions": len(instructions),
        "vocabulary": len(vocab),
        "mean_length": float(lengths.mean()) if len(lengths) else 0.0,
        "min_length": int(lengths.min()) if len(lengths) else 0,
        "max_length": int(lengths.max()) if len(lengths) else 0,
        "distinct": len(set(instructions)),
    }
