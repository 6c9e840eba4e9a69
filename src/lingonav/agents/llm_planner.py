"""NAV-NF's LLM path: the prompt of one step, the parser of the answer, and the safe action.

:class:`LLMPlanner` asks an OpenAI-compatible chat server (through
:class:`lingonav.language.rewriter.ChatClient`, optionally recording to or replaying from a
:class:`lingonav.language.chatlog.ChatLog`) for one action per step. Two roles, two prompt pairs
(``lingonav/language/prompts/``):

* ``"navigate"`` (``navigate_system.txt`` / ``navigate_user.txt``): the NavGPT-style agent
  (:class:`lingonav.agents.navnf_agents.LLMNavNFAgent` with ``planner="llm"``) decides every step;
* ``"explore"`` (``explore_system.txt`` / ``explore_user.txt``): ROAM's stage 2
  (:class:`lingonav.agents.navnf_agents.ROAMAgent` with ``stage2="llm"``) searches the target
  room the navigator reached; it may also answer ``return`` (walk back to the viewpoint where the
  object was seen nearest and STOP there), allowed once the object was seen.

The prompt holds the instruction, the step history (:func:`history_lines`: per earlier step the
estimated room, the detector's report, the action taken and the model's thought, the last
``history_steps`` of them), the observed candidates (:func:`lingonav.agents.navnf_agents.describe_observation`)
and the detector's outputs (:func:`detector_lines`: name, score, depth, bearing, the candidate it
lies toward). Nothing else: the LLM sees what the agent observes.

The answer is one JSON object ``{"thought": ..., "action": "move" | "stop" | "not_found" |
"return", "candidate": k}`` (:func:`parse_action`; a code fence or prose around it is tolerated,
action names are case- and separator-insensitive). A malformed answer (not JSON, wrong keys or
types, an unknown action, a candidate out of range) is retried by the client and counted by
kind; when every attempt failed, :meth:`LLMPlanner.ask` returns ``None`` and counts a fallback,
and the agent takes its *safe action*: ``fallback="rule"`` (default) the rule planner's action
for that step, ``"not_found"`` the answer NOT_FOUND. :class:`PlannerStats` counts the steps
asked, answered and fallen back (the benchmark writes them beside the client's failure counts).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from lingonav.errors import OptionError

#: Roles of :class:`LLMPlanner` and their prompt files.
ROLES = ("navigate", "explore")
#: Safe actions after a step without a valid answer.
FALLBACKS = ("rule", "not_found")
#: Characters of a thought kept in the history.
THOUGHT_CHARS = 160

_ACTIONS = {"move": "move", "stop": "stop", "not_found": "not_found", "notfound": "not_found", "return": "return"}


@dataclass(frozen=True)
class LLMAction:
    """A parsed answer: ``action`` (``"move"``, ``"stop"``, ``"not_found"``, ``"return"``), the
    listed ``candidate`` number of a move (-1 otherwise) and the model's ``thought``."""

    action: str
    candidate: int = -1
    thought: str = ""


def parse_action(obj: Mapping[str, Any], n_candidates: int, *, allow_return: bool = False) -> LLMAction:
    """The :class:`LLMAction` of a parsed JSON answer.

    Raises :class:`~lingonav.language.rewriter.SchemaError` (or ``KeyError``) for the wrong shape
    (no ``action``, a non-string action, a non-integer candidate) and ``ValueError`` for an answer
    that breaks the rules (an unknown action, a candidate outside ``0 .. n_candidates - 1``, a
    move with no candidate listed, ``return`` where it is not allowed).
    """
    from lingonav.language.rewriter import SchemaError

    raw = obj["action"]
    if not isinstance(raw, str):
        raise SchemaError(f"'action' must be a string, got {raw!r}")
    action = _ACTIONS.get(raw.strip().lower().replace(" ", "_").replace("-", "_"))
    if action is None:
        raise ValueError(f"unknown action {raw!r}")
    thought = obj.get("thought", "")
    thought = thought.strip() if isinstance(thought, str) else ""
    if action == "return" and not allow_return:
        raise ValueError("'return' is not allowed here (no sighting to return to)")
    if action != "move":
        return LLMAction(action, -1, thought)
    k = obj["candidate"]
    if isinstance(k, bool) or not isinstance(k, (int, float, str)):
        raise SchemaError(f"'candidate' must be an integer, got {k!r}")
    try:
        kf = float(k)
    except ValueError:
        raise SchemaError(f"'candidate' must be an integer, got {k!r}") from None
    if kf != int(kf):
        raise SchemaError(f"'candidate' must be an integer, got {k!r}")
    if not 0 <= int(kf) < n_candidates:
        raise ValueError(f"candidate {int(kf)} out of range 0..{n_candidates - 1}" if n_candidates else "no viewpoint to move to")
    return LLMAction("move", int(kf), thought)


def detector_lines(view: Any) -> list[str]:
    """The detector's outputs at this step, one line each: name, score, depth, bearing and the
    listed number of the candidate it lies toward (sorted by depth)."""
    from lingonav.agents.navnf_agents import _angle_words

    listed = {c.j: i for i, c in enumerate(view.candidates)}
    out = []
    for d in sorted(view.detections, key=lambda d: (d.depth, d.name)):
        toward = f", toward {listed[d.toward]}" if d.toward in listed else ""
        out.append(f"  {d.name}: score {d.score:.2f}, {d.depth:.1f} m, {_angle_words(d.rel_heading)}{toward}")
    return out


def observation_text(view: Any, mem: Any) -> str:
    """The observation part of a prompt: :func:`~lingonav.agents.navnf_agents.describe_observation`
    and the detector's outputs (:func:`detector_lines`)."""
    from lingonav.agents.navnf_agents import describe_observation

    det = detector_lines(view)
    return describe_observation(view, mem) + "\nDetector outputs:\n" + ("\n".join(det) if det else "  none")


def step_summary(view: Any, mem: Any, action: int, thought: str = "") -> str:
    """One history line: step number, estimated room, the detector's names (nearest depth), the
    action taken (``action`` a candidate column or ``GraphSim.STOP`` / ``NOT_FOUND``) and the thought."""
    from lingonav.agents.navnf_agents import _angle_words, _seen_words, type_name
    from lingonav.sim.graph_sim import GraphSim

    seen = _seen_words(view.detections) or "nothing"
    if action == GraphSim.STOP:
        did = "stopped"
    elif action == GraphSim.NOT_FOUND:
        did = "answered not_found"
    else:
        i, c = next((i, c) for i, c in enumerate(view.candidates) if c.j == action)
        did = f"moved to viewpoint {i} ({_angle_words(c.rel_heading)}, {c.distance:.1f} m, {type_name(c.room_type)})"
    t = thought if len(thought) <= THOUGHT_CHARS else thought[: THOUGHT_CHARS - 3] + "..."
    return f"  step {mem.steps + 1}: in a {type_name(view.room_type)}; detector: {seen}; {did}." + (f" Thought: {t}" if t else "")


def history_lines(mem: Any, limit: int) -> str:
    """The last ``limit`` history lines of ``mem.log`` (with a count of the ones left out)."""
    log = list(mem.log)
    if not log:
        return "  none (this is the first step)"
    kept = log[-limit:] if limit > 0 else []
    head = [f"  ({len(log) - len(kept)} earlier steps left out)"] if len(kept) < len(log) else []
    return "\n".join(head + kept)


def sightings_text(mem: Any) -> str:
    """Where the instruction's object was detected so far, nearest first (from ROAM's memory)."""
    if not mem.sighting_depth:
        return "nowhere yet"
    rows = sorted(mem.sighting_depth.items(), key=lambda kv: (kv[1], kv[0]))
    here = mem.here
    return "; ".join(
        f"{d:.1f} m away from the viewpoint of step {mem.first_step.get(n, 0) + 1}" + (" (here)" if n == here else "")
        for n, d in rows[:6]
    )


@dataclass
class PlannerStats:
    """Counts of one :class:`LLMPlanner`: steps it was asked, valid answers, fallbacks (safe actions)."""

    steps: int = 0
    answered: int = 0
    fallbacks: int = 0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["fallback_rate"] = self.fallbacks / self.steps if self.steps else 0.0
        return d


class LLMPlanner:
    """One LLM decision per step (see the module docstring).

    Args:
        chat: the :class:`~lingonav.language.rewriter.ChatClient` (server, retries, counters, log).
        role: ``"navigate"`` or ``"explore"``.
        max_steps: the episode's step limit (told to the model).
        history_steps: earlier steps shown in the prompt (default 12).
        fallback: the safe action after a step without a valid answer, ``"rule"`` or ``"not_found"``
            (the agent applies it; the planner counts it).
    """

    def __init__(self, chat: Any, role: str = "navigate", *, max_steps: int = 40, history_steps: int = 12,
                 fallback: str = "rule") -> None:  # fmt: skip
        from lingonav.language.rewriter import load_prompt

        if role not in ROLES:
            raise OptionError("role", f"must be one of {ROLES}, got {role!r}")
        if fallback not in FALLBACKS:
            raise OptionError("--llm-fallback", f"must be one of {FALLBACKS}, got {fallback!r}")
        if isinstance(history_steps, bool) or not isinstance(history_steps, int) or history_steps < 0:
            raise OptionError("--llm-history", f"must be an integer >= 0, got {history_steps!r}")
        self.chat = chat
        self.role = role
        self.max_steps = max_steps
        self.history_steps = history_steps
        self.fallback = fallback
        self.system = load_prompt(f"{role}_system")
        self.user = load_prompt(f"{role}_user")
        self.stats = PlannerStats()

    def prompt(self, view: Any, mem: Any) -> tuple[str, str]:
        """The system and user messages of this step."""
        from lingonav.agents.navnf_agents import type_name

        fields = {
            "instruction": mem.instruction, "step": mem.steps + 1, "max_steps": self.max_steps,
            "history": history_lines(mem, self.history_steps), "observation": observation_text(view, mem),
        }  # fmt: skip
        if self.role == "explore":
            tgt = mem.target_type
            unvisited = sum(1 for n in mem.seen if n not in mem.visited and mem.node_type.get(n) == tgt)
            fields |= {"room": mem.parsed.target_room_type or type_name(tgt), "object": mem.parsed.object_name or "object",
                       "room_steps": mem.steps_in_room, "sightings": sightings_text(mem), "unvisited": unvisited}  # fmt: skip
        return self.system, self.user.format(**fields)

    def ask(self, view: Any, mem: Any) -> LLMAction | None:
        """The model's action for this step, or ``None`` (counted) when no attempt gave a valid one.

        :class:`~lingonav.language.rewriter.LLMUnavailable` (too many failures in a row) and
        :class:`~lingonav.language.chatlog.ReplayMiss` propagate: they end the run.
        """
        from lingonav.language.rewriter import RewriteError

        self.stats.steps += 1
        n = len(view.candidates)
        allow_return = self.role == "explore" and bool(mem.sightings)
        system, user = self.prompt(view, mem)
        try:
            act = self.chat.ask_json(system, user, lambda obj: parse_action(obj, n, allow_return=allow_return))
        except RewriteError:
            self.stats.fallbacks += 1
            return None
        self.stats.answered += 1
        return act

    def report(self) -> dict[str, Any]:
        """For a result file: role, safe action, history length, :class:`PlannerStats` and the client's report."""
        return {"role": self.role, "fallback": self.fallback, "history_steps": self.history_steps,
                "steps": self.stats.to_dict(), "client": self.chat.report()}  # fmt: skip
