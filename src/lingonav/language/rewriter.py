"""The NAV-NF instruction rewriter: make a feasible object instruction infeasible.

Given an instruction ("... enter the laundry room and turn off the exhaust fan"), the type of
its target room and the list of objects to avoid (what is in, or visible from, that room),
a rewriter extracts the target object phrase, picks a plausible object that is not there,
and rewrites the verb phrase to fit it ("... and sit on the stool"). Everything else in the
instruction, the route and any landmark, is kept word for word.

Two backends behind :class:`Rewriter`:

* :class:`OfflineRewriter` (default, used by the tests and the benchmark): deterministic in
  the request's seed. Candidates are the object names that lingonav's priors
  (:data:`lingonav.world.priors.ROOM_OBJECTS`) place in rooms of the target type, minus
  every name of the avoid list *and every name of the same mpcat40 category* as an avoided
  object (so "sit on the chair" is never asked in a room with an armchair); it draws one
  with probability proportional to its prior, falling back to the objects of any room type
  (weighted by their largest prior) when the room's own list is exhausted. The verb comes
  from :func:`lingonav.language.lexicon.verbs_for`.
* :class:`LLMRewriter` (``llm``): any OpenAI-compatible chat server (llama.cpp, vLLM,
  Ollama, ...) through the ``openai`` client package. Base URL, model and key come from
  ``LINGONAV_LLM_BASE_URL`` / ``LINGONAV_LLM_MODEL`` / ``LINGONAV_LLM_API_KEY`` (falling back
  to ``OPENAI_BASE_URL`` / ``OPENAI_API_KEY``); every request has a timeout; failed, timed
  out, non-JSON and rule-breaking answers are retried and counted in
  :class:`LLMCounters`. The prompts are ``lingonav/language/prompts/rewrite_*.txt``.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import asdict, dataclass
from functools import lru_cache
from importlib import resources
from typing import Any, Protocol

import numpy as np

from lingonav.errors import LingonavError, OptionError
from lingonav.language.lexicon import CATEGORY_VERBS, NAME_VERBS, OBJECT_SYNONYMS, object_phrase, verbs_for
from lingonav.world.priors import OBJECTS, ROOM_OBJECTS


class RewriteError(LingonavError):
    """A rewriter could not produce a valid infeasible instruction."""


@dataclass(frozen=True)
class RewriteRequest:
    """What to rewrite.

    Attributes:
        instruction: the feasible instruction.
        room_type: type of the target room ("laundry room").
        avoid: object names that must not be chosen (the room's objects, earlier rejects).
        seed: makes the offline choice reproducible (and is sent to the server as ``seed``).
    """

    instruction: str
    room_type: str
    avoid: tuple[str, ...] = ()
    seed: int = 0


@dataclass(frozen=True)
class Rewrite:
    """A rewritten instruction: ``old_phrase`` (as written) was replaced by ``new_object`` with ``verb``."""

    instruction: str
    old_phrase: str
    new_object: str
    verb: str
    backend: str


class Rewriter(Protocol):
    """One interface for every backend."""

    name: str

    def rewrite(self, request: RewriteRequest) -> Rewrite:
        """A rewritten instruction whose object is not in ``request.avoid``; :class:`RewriteError` when impossible."""


# --- extraction ----------------------------------------------------------------------------
def _phrase_to_name() -> dict[str, str]:
    # Scene objects, plus the objects the verb lexicon knows (instructions from real data
    # name things like "exhaust fan" that procedural houses do not have).
    out = {name: name for name in (*OBJECTS, *NAME_VERBS)}
    for name, syns in OBJECT_SYNONYMS.items():
        for s in syns:
            if name in out:
                out.setdefault(s, name)
    return out


PHRASE_TO_NAME: dict[str, str] = _phrase_to_name()
ALL_VERBS: tuple[str, ...] = tuple(
    sorted({v for vs in (*CATEGORY_VERBS.values(), *NAME_VERBS.values()) for v in vs} | {"go to"}, key=len, reverse=True)
)


@lru_cache(maxsize=1)
def _target_pattern() -> re.Pattern[str]:
    phrases = sorted(PHRASE_TO_NAME, key=len, reverse=True)
    verbs = "|".join(re.escape(v) for v in ALL_VERBS)
    objs = "|".join(re.escape(p) for p in phrases)
    return re.compile(rf"\b(?P<verb>{verbs}) the (?P<obj>{objs})\b", re.IGNORECASE)


@dataclass(frozen=True)
class TargetSpan:
    """Where the target's verb phrase is in an instruction: ``text[start:end] == f"{verb} the {phrase}"``."""

    start: int
    end: int
    verb: str
    phrase: str
    name: str


def extract_target(instruction: str) -> TargetSpan:
    """The last "<verb> the <object>" of the instruction (its goal); :class:`RewriteError` if none."""
    matches = list(_target_pattern().finditer(instruction))
    if not matches:
        raise RewriteError(f"no '<verb> the <object>' phrase found in instruction {instruction!r}")
    m = matches[-1]
    phrase = m.group("obj")
    return TargetSpan(m.start(), m.end(), m.group("verb"), phrase, PHRASE_TO_NAME[phrase.lower()])


def name_of(text: str) -> str | None:
    """The fine object name of a phrase ("fridge" -> "refrigerator"), or None."""
    return PHRASE_TO_NAME.get(text.strip().lower())


def excluded_names(avoid: tuple[str, ...] | list[str]) -> set[str]:
    """Every name the offline backend refuses: the avoid list and all names sharing a category with it."""
    names = {a.lower() for a in avoid}
    cats = {OBJECTS[n].category for n in (name_of(a) for a in avoid) if n is not None and n in OBJECTS}
    return names | {n for n, o in OBJECTS.items() if o.category in cats}


# --- offline backend ------------------------------------------------------------------------
class OfflineRewriter:
    """Deterministic rewriter over the object-room priors and the verb lexicon (see the module docstring)."""

    name = "offline"

    def candidates(self, room_type: str, avoid: tuple[str, ...]) -> tuple[list[str], np.ndarray]:
        """Allowed replacement names and their (unnormalised) weights, in a fixed order."""
        banned = excluded_names(avoid)
        own = [(n, p) for n, p, _ in ROOM_OBJECTS.get(room_type, ()) if n not in banned and n in OBJECTS]
        if not own:
            best: dict[str, float] = {}
            for entries in ROOM_OBJECTS.values():
                for n, p, _ in entries:
                    if n not in banned and n in OBJECTS:
                        best[n] = max(best.get(n, 0.0), p)
            own = sorted(best.items())
        return [n for n, _ in own], np.array([p for _, p in own], dtype=float)

    def rewrite(self, request: RewriteRequest) -> Rewrite:
        span = extract_target(request.instruction)
        names, weights = self.candidates(request.room_type, tuple(request.avoid) + (span.name,))
        if not names:
            raise RewriteError(f"no object left to substitute in a {request.room_type} (avoid list of {len(request.avoid)})")
        rng = np.random.default_rng(request.seed)
        new = names[int(rng.choice(len(names), p=weights / weights.sum()))]
        prior = OBJECTS[new]
        verbs = verbs_for(new, prior.category)
        verb = verbs[int(rng.integers(len(verbs)))]
        phrase = object_phrase(new, rng)
        text = request.instruction[: span.start] + f"{verb} the {phrase}" + request.instruction[span.end :]
        if span.start == 0:
            text = text[0].upper() + text[1:]
        return Rewrite(text, span.phrase, new, verb, self.name)


# --- llm backend ----------------------------------------------------------------------------
def load_prompt(name: str) -> str:
    """The text of ``lingonav/language/prompts/<name>.txt``."""
    return resources.files("lingonav.language").joinpath("prompts", f"{name}.txt").read_text(encoding="utf-8")


@dataclass
class LLMConfig:
    """Where and how to reach an OpenAI-compatible server.

    ``from_env`` reads ``LINGONAV_LLM_BASE_URL`` (or ``OPENAI_BASE_URL``), ``LINGONAV_LLM_MODEL``,
    ``LINGONAV_LLM_API_KEY`` (or ``OPENAI_API_KEY``; local servers accept any key),
    ``LINGONAV_LLM_TIMEOUT`` (seconds) and ``LINGONAV_LLM_RETRIES``.
    """

    base_url: str
    model: str
    api_key: str = "none"
    timeout: float = 30.0
    retries: int = 2  # extra attempts after the first
    temperature: float = 0.0
    max_tokens: int = 256

    @classmethod
    def from_env(cls, **overrides: Any) -> LLMConfig:
        env = os.environ
        base = overrides.pop("base_url", None) or env.get("LINGONAV_LLM_BASE_URL") or env.get("OPENAI_BASE_URL")
        model = overrides.pop("model", None) or env.get("LINGONAV_LLM_MODEL")
        if not base:
            raise OptionError("LINGONAV_LLM_BASE_URL", "set it to the server's URL (e.g. http://127.0.0.1:8080/v1) for the llm backend")
        if not model:
            raise OptionError("LINGONAV_LLM_MODEL", "set it to the model name the server serves for the llm backend")
        key = overrides.pop("api_key", None) or env.get("LINGONAV_LLM_API_KEY") or env.get("OPENAI_API_KEY") or "none"
        try:
            timeout = float(overrides.pop("timeout", None) or env.get("LINGONAV_LLM_TIMEOUT", 30.0))
            retries = int(overrides.pop("retries", None) if "retries" in overrides else env.get("LINGONAV_LLM_RETRIES", 2))
        except ValueError as e:
            raise OptionError("LINGONAV_LLM_TIMEOUT/RETRIES", f"must be numbers ({e})") from None
        return cls(base_url=base, model=model, api_key=key, timeout=timeout, retries=retries, **overrides)


@dataclass
class LLMCounters:
    """What happened to the requests of one client (every field is a count)."""

    requests: int = 0  # HTTP requests sent
    answers: int = 0  # requests that returned a completion
    timeouts: int = 0
    server_errors: int = 0  # HTTP errors and refused connections
    malformed_json: int = 0  # completions that were not one JSON object
    invalid_answers: int = 0  # JSON that broke the task's rules
    retries: int = 0  # attempts after a failed one
    accepted: int = 0  # calls that ended with a valid answer
    failed: int = 0  # calls that ran out of attempts

    def to_dict(self) -> dict[str, int]:
        return asdict(self)


_JSON_OBJECT = re.compile(r"\{.*\}", re.DOTALL)


def parse_json_object(text: str) -> dict[str, Any] | None:
    """The JSON object in a completion (bare, or inside a code fence / surrounding prose), or None."""
    text = text.strip()
    for candidate in (text, *(m.group(0) for m in [_JSON_OBJECT.search(text)] if m)):
        try:
            value = json.loads(candidate)
        except (json.JSONDecodeError, ValueError):
            continue
        if isinstance(value, dict):
            return value
    return None


class ChatClient:
    """A counted, retried, timed-out JSON chat call to an OpenAI-compatible server."""

    def __init__(self, config: LLMConfig) -> None:
        try:
            import openai
        except ImportError:  # pragma: no cover - depends on the install
            raise OptionError("--backend", "the llm backend needs the openai package: pip install openai") from None
        self._openai = openai
        self.config = config
        # Retries are ours (so that they are counted and cover malformed answers too).
        self.client = openai.OpenAI(base_url=config.base_url, api_key=config.api_key, timeout=config.timeout, max_retries=0)
        self.counters = LLMCounters()

    def ask_json(self, system: str, user: str, validate: Any, *, seed: int | None = None) -> Any:
        """Send the prompt until ``validate(obj)`` accepts a parsed JSON answer (returns its value).

        ``validate`` returns the accepted value or raises ``ValueError`` (counted as an
        invalid answer). Raises :class:`RewriteError` when every attempt failed.
        """
        o = self._openai
        last = "no attempt"
        for attempt in range(self.config.retries + 1):
            if attempt:
                self.counters.retries += 1
            self.counters.requests += 1
            try:
                resp = self.client.chat.completions.create(
                    model=self.config.model,
                    messages=[{"role": "system", "content": system}, {"role": "user", "content": user}],
                    temperature=self.config.temperature,
                    max_tokens=self.config.max_tokens,
                    **({"seed": int(seed)} if seed is not None else {}),
                )
            except o.APITimeoutError:
                self.counters.timeouts += 1
                last = f"timed out after {self.config.timeout} s"
                continue
            except (o.APIStatusError, o.APIConnectionError) as e:
                self.counters.server_errors += 1
                last = f"server error: {type(e).__name__}"
                continue
            self.counters.answers += 1
            content = (resp.choices[0].message.content or "") if resp.choices else ""
            obj = parse_json_object(content)
            if obj is None:
                self.counters.malformed_json += 1
                last = f"answer is not a JSON object: {content[:80]!r}"
                continue
            try:
                value = validate(obj)
            except (ValueError, KeyError, TypeError) as e:
                self.counters.invalid_answers += 1
                last = f"answer breaks the rules: {e}"
                continue
            self.counters.accepted += 1
            return value
        self.counters.failed += 1
        raise RewriteError(f"{self.config.base_url}: no valid answer in {self.config.retries + 1} attempts ({last})")


class LLMRewriter:
    """Rewriter backed by an OpenAI-compatible chat server (see the module docstring).

    Args:
        config: server settings (default: :meth:`LLMConfig.from_env`).
        fallback: ``"raise"`` (default) or ``"offline"``: what to do when every attempt
            failed; fallbacks are counted in ``fallbacks``.
    """

    name = "llm"

    def __init__(self, config: LLMConfig | None = None, *, fallback: str = "raise") -> None:
        if fallback not in ("raise", "offline"):
            raise OptionError("fallback", f"must be 'raise' or 'offline', got {fallback!r}")
        self.chat = ChatClient(config or LLMConfig.from_env())
        self.fallback = fallback
        self.fallbacks = 0
        self._offline = OfflineRewriter()
        self.system = load_prompt("rewrite_system")
        self.user = load_prompt("rewrite_user")

    @property
    def counters(self) -> LLMCounters:
        return self.chat.counters

    def rewrite(self, request: RewriteRequest) -> Rewrite:
        banned = {a.lower() for a in request.avoid}

        def validate(obj: dict[str, Any]) -> Rewrite:
            new = str(obj["replacement"]).strip().lower()
            text = str(obj["instruction"]).strip()
            verb = str(obj.get("verb", "")).strip()
            if not new or not text:
                raise ValueError("empty replacement or instruction")
            canonical = name_of(new) or new
            if new in banned or canonical in banned:
                raise ValueError(f"{new!r} is on the avoid list")
            if new not in text.lower():
                raise ValueError(f"the instruction does not mention {new!r}")
            return Rewrite(text, str(obj.get("target", "")), canonical, verb, self.name)

        user = self.user.format(instruction=request.instruction, room_type=request.room_type, avoid=", ".join(request.avoid) or "none")
        try:
            return self.chat.ask_json(self.system, user, validate, seed=request.seed)
        except RewriteError:
            if self.fallback == "raise":
                raise
            self.fallbacks += 1
            return self._offline.rewrite(request)


def make_rewriter(backend: str = "offline", **kwargs: Any) -> Rewriter:
    """``"offline"`` or ``"llm"`` (``kwargs`` go to :class:`LLMRewriter`)."""
    if backend == "offline":
        return OfflineRewriter()
    if backend == "llm":
        return LLMRewriter(**kwargs)
    raise OptionError("--rewriter", f"unknown backend {backend!r}; choose 'offline' or 'llm'")
