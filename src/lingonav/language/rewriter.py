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

Failures of the server are told apart and counted by kind (:data:`FAILURE_KINDS`: a refused
connection, a timeout, an HTTP error status, a body or completion that is not JSON, JSON of
the wrong shape, a refusal, an answer that breaks the task's rules); :meth:`ChatClient.report`
gives them with the server URL for a command to print and save. After
``LLMConfig.max_consecutive_failures`` failed requests in a row (default 10) the client stops
with :class:`LLMUnavailable` instead of retrying for hours. An LLM rewrite must keep the
route: the rewritten instruction equals the original except for the target's verb phrase
(:func:`check_route_kept`).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from importlib import resources
from typing import Any, Protocol

import numpy as np

from lingonav.errors import LingonavError, OptionError
from lingonav.language.lexicon import CATEGORY_VERBS, NAME_VERBS, OBJECT_SYNONYMS, object_phrase, verbs_for
from lingonav.world.priors import OBJECTS, ROOM_OBJECTS


class RewriteError(LingonavError):
    """A rewriter could not produce a valid infeasible instruction."""


class LLMUnavailable(LingonavError):
    """The LLM server failed too many requests in a row: the run stops (not a per-item failure).

    Not a :class:`RewriteError`, so callers that fall back per item do not swallow it.
    """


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
    #: Stop (:class:`LLMUnavailable`) after this many failed requests in a row; 0 never stops.
    #: Environment: ``LINGONAV_LLM_MAX_FAILURES``.
    max_consecutive_failures: int = 10

    def __post_init__(self) -> None:
        if not isinstance(self.base_url, str) or not self.base_url.startswith(("http://", "https://")):
            raise OptionError("LINGONAV_LLM_BASE_URL", f"expected an http:// or https:// URL, got {self.base_url!r}")
        for name, v, lo in (("timeout", self.timeout, 0.0), ("temperature", self.temperature, 0.0)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < lo or (name == "timeout" and v == 0):
                raise OptionError(f"LINGONAV_LLM_{name.upper()}", f"must be a finite number {'> 0' if name == 'timeout' else '>= 0'}, got {v!r}")
        for name, v, lo in (("retries", self.retries, 0), ("max_tokens", self.max_tokens, 1),
                            ("max_consecutive_failures", self.max_consecutive_failures, 0)):
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                env = "LINGONAV_LLM_MAX_FAILURES" if name == "max_consecutive_failures" else f"LINGONAV_LLM_{name.upper()}"
                raise OptionError(env, f"must be an integer >= {lo}, got {v!r}")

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
            if "max_consecutive_failures" not in overrides:
                overrides["max_consecutive_failures"] = int(env.get("LINGONAV_LLM_MAX_FAILURES", 10))
        except ValueError as e:
            raise OptionError("LINGONAV_LLM_TIMEOUT/RETRIES/MAX_FAILURES", f"must be numbers ({e})") from None
        return cls(base_url=base, model=model, api_key=key, timeout=timeout, retries=retries, **overrides)


#: The kinds of failed request :class:`LLMCounters` tells apart (keys of ``failures()``).
FAILURE_KINDS = ("connect", "timeout", "http_status", "non_json", "schema", "refusal", "rules")


@dataclass
class LLMCounters:
    """What happened to the requests of one client (every field is a count).

    The original fields keep their meaning: ``server_errors`` = ``connect_errors`` +
    ``http_errors``; ``invalid_answers`` = ``schema_errors`` + answers that broke the
    task's rules; ``malformed_json`` counts completions (and response bodies) that are not JSON.
    """

    requests: int = 0  # HTTP requests sent
    answers: int = 0  # requests that returned a completion
    timeouts: int = 0
    server_errors: int = 0  # HTTP errors and refused connections
    malformed_json: int = 0  # completions (or response bodies) that were not one JSON object
    invalid_answers: int = 0  # JSON that broke the task's rules (or its schema)
    retries: int = 0  # attempts after a failed one
    accepted: int = 0  # calls that ended with a valid answer
    failed: int = 0  # calls that ran out of attempts
    connect_errors: int = 0  # the server could not be reached
    http_errors: int = 0  # the server answered an HTTP error status (by status in http_status)
    schema_errors: int = 0  # JSON without the required keys, or of the wrong types
    refusals: int = 0  # the model refused (a refusal field, a content filter, or "I can't ..." without JSON)
    consecutive_failures: int = 0  # failed requests since the last accepted answer
    http_status: dict[str, int] = field(default_factory=dict)
    #: completions that arrived but could not be read: not one JSON object or JSON of the wrong
    #: shape (a text answer: no answer in it); a subset of ``malformed_json`` + ``schema_errors``
    unparsable_answers: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def failures(self) -> dict[str, int]:
        """Failed requests by kind (:data:`FAILURE_KINDS`)."""
        return {
            "connect": self.connect_errors, "timeout": self.timeouts, "http_status": self.http_errors,
            "non_json": self.malformed_json, "schema": self.schema_errors, "refusal": self.refusals,
            "rules": self.invalid_answers - self.schema_errors,
        }  # fmt: skip


class SchemaError(ValueError):
    """Raised by a ``validate`` callback for JSON of the wrong shape (counted as ``schema``)."""


_REFUSAL = re.compile(r"^\W*(i'?m sorry|sorry|i can(?:no|')t|i cannot|i am unable|i'm unable|as an ai)\b", re.IGNORECASE)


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


def _raise_replay_miss(error: BaseException) -> None:
    """Re-raise a :class:`~lingonav.language.chatlog.ReplayMiss` that a client wrapped as a connection error."""
    from lingonav.language.chatlog import ReplayMiss

    cause: BaseException | None = error
    while cause is not None:
        if isinstance(cause, ReplayMiss):
            raise cause
        cause = cause.__cause__ or cause.__context__


class ChatClient:
    """A counted, retried, timed-out JSON chat call to an OpenAI-compatible server.

    Public API (used by the NAV-NF agents as well): ``ChatClient(config, log=None)``, ``config``,
    ``counters`` (:class:`LLMCounters`), :meth:`ask_json` (a JSON answer), :meth:`ask_text` (a
    plain-text answer, e.g. the Set-of-Mark VLM's mark number; both take the user content as a
    string or as OpenAI content parts with images); :meth:`report` and
    :meth:`summary_line` describe what happened, with the server URL. With a
    :class:`lingonav.language.chatlog.ChatLog` every exchange is recorded to, or replayed from,
    its JSONL file (the same client, retries and failure kinds either way).
    """

    def __init__(self, config: LLMConfig, log: Any = None) -> None:
        try:
            import openai
        except ImportError:  # pragma: no cover - depends on the install
            raise OptionError("--backend", "the llm backend needs the openai package: pip install openai") from None
        self._openai = openai
        self.config = config
        self.log = log
        if log is not None:
            log.register(config)
        extra = {"http_client": log.http_client()} if log is not None else {}
        # Retries are ours (so that they are counted and cover malformed answers too).
        self.client = openai.OpenAI(base_url=config.base_url, api_key=config.api_key, timeout=config.timeout, max_retries=0, **extra)
        self.counters = LLMCounters()
        self.last_error: str | None = None
        self.stopped = False

    def report(self) -> dict[str, Any]:
        """What happened, for a result file: server, model, counters, failures by kind, last error
        (and ``"log"``, the record / replay file, when there is one)."""
        out = {"server": self.config.base_url, "model": self.config.model, "counters": self.counters.to_dict(),
               "failures": self.counters.failures(), "last_error": self.last_error, "stopped_early": self.stopped}
        if self.log is not None:
            out["log"] = {"mode": self.log.mode, "path": str(self.log.path)}
        return out

    def summary_line(self) -> str:
        """One line: ``LLM http://...: 40 requests, 38 accepted; failures: timeout 2``."""
        c = self.counters
        kinds = ", ".join(f"{k.replace('_', ' ')} {n}" for k, n in c.failures().items() if n)
        status = ", ".join(f"HTTP {k}: {n}" for k, n in sorted(c.http_status.items()))
        return (f"LLM {self.config.base_url} ({self.config.model}): {c.requests} requests, {c.accepted} accepted answers, "
                f"{c.failed} calls failed; failures: {kinds or 'none'}" + (f" ({status})" if status else "")
                + (" - stopped early" if self.stopped else ""))

    def _fail(self, kind: str, message: str) -> str:
        self.counters.consecutive_failures += 1
        self.last_error = f"{kind}: {message}"
        return message

    def _check_stop(self) -> None:
        n = self.config.max_consecutive_failures
        if self.stopped or (n and self.counters.consecutive_failures >= n):
            self.stopped = True
            kinds = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in self.counters.failures().items() if v)
            raise LLMUnavailable(
                f"LLM server {self.config.base_url}: stopped after {self.counters.consecutive_failures} failed requests in "
                f"a row ({kinds}; last: {self.last_error}); check the server and LINGONAV_LLM_MODEL, or raise "
                "LINGONAV_LLM_MAX_FAILURES (0 never stops)"
            )

    def ask_json(self, system: str, user: str | list[dict[str, Any]], validate: Any, *, seed: int | None = None) -> Any:
        """Send the prompt until ``validate(obj)`` accepts a parsed JSON answer (returns its value).

        ``user`` is the user message's content: a string, or a list of OpenAI content parts
        (``{"type": "text", "text": ...}``, ``{"type": "image_url", "image_url": {"url":
        "data:image/png;base64,..."}}``) for a vision model. ``validate`` returns the accepted
        value or raises ``ValueError`` (counted as an invalid answer; :class:`SchemaError`,
        ``KeyError`` and ``TypeError`` also as a schema error). Raises :class:`RewriteError`
        when every attempt failed, and :class:`LLMUnavailable` once
        ``config.max_consecutive_failures`` requests in a row failed.
        """
        return self._ask(system, user, validate, seed=seed, text=False)

    def ask_text(self, system: str, user: str | list[dict[str, Any]], parse: Any, *, seed: int | None = None) -> Any:
        """As :meth:`ask_json` for an answer that is plain text ("3", "mark 3", "NOT_FOUND"):
        ``parse(content)`` gets the completion's text and returns the accepted value, or raises
        :class:`SchemaError` (no answer in it: counted as ``schema`` and unparsable, or as a
        refusal when it reads like one) or ``ValueError`` (an answer that breaks the rules)."""
        return self._ask(system, user, parse, seed=seed, text=True)

    def _ask(self, system: str, user: str | list[dict[str, Any]], validate: Any, *, seed: int | None, text: bool) -> Any:
        o = self._openai
        last = "no attempt"
        self._check_stop()
        for attempt in range(self.config.retries + 1):
            if attempt:
                self.counters.retries += 1
                self._check_stop()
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
                last = self._fail("timeout", f"timed out after {self.config.timeout} s")
                continue
            except o.APIStatusError as e:
                self.counters.server_errors += 1
                self.counters.http_errors += 1
                code = str(getattr(e, "status_code", "?"))
                self.counters.http_status[code] = self.counters.http_status.get(code, 0) + 1
                last = self._fail("http_status", f"HTTP {code} from the server")
                continue
            except o.APIConnectionError as e:
                _raise_replay_miss(e)
                self.counters.server_errors += 1
                self.counters.connect_errors += 1
                cause = e.__cause__ or e.__context__
                last = self._fail("connect", f"cannot connect ({type(cause).__name__ if cause else type(e).__name__})")
                continue
            except (ValueError, o.APIResponseValidationError) as e:  # HTTP 200 with a body that is not JSON (truncated, ...)
                self.counters.malformed_json += 1
                last = self._fail("non_json", f"the response body is not a JSON chat completion ({type(e).__name__})")
                continue
            choices = getattr(resp, "choices", None)
            if not isinstance(choices, list) or not choices or getattr(choices[0], "message", None) is None:
                self.counters.malformed_json += 1
                kind = "not JSON (e.g. an HTML page)" if isinstance(resp, str) else "a JSON object without 'choices'"
                last = self._fail("non_json", f"the response body is {kind}: {str(resp)[:80]!r}")
                continue
            self.counters.answers += 1
            msg = choices[0].message
            content = getattr(msg, "content", None) or ""
            refusal = getattr(msg, "refusal", None)
            if refusal or getattr(choices[0], "finish_reason", None) == "content_filter":
                self.counters.refusals += 1
                last = self._fail("refusal", f"the model refused: {str(refusal or content)[:80]!r}")
                continue
            obj: Any = content if text else parse_json_object(content)
            if obj is None:
                if _REFUSAL.match(content):
                    self.counters.refusals += 1
                    last = self._fail("refusal", f"the model refused: {content[:80]!r}")
                else:
                    self.counters.malformed_json += 1
                    self.counters.unparsable_answers += 1
                    last = self._fail("non_json", f"answer is not a JSON object: {content[:80]!r}")
                continue
            try:
                value = validate(obj)
            except (SchemaError, KeyError, TypeError) as e:
                if text and _REFUSAL.match(content):
                    self.counters.refusals += 1
                    last = self._fail("refusal", f"the model refused: {content[:80]!r}")
                    continue
                self.counters.invalid_answers += 1
                self.counters.schema_errors += 1
                self.counters.unparsable_answers += 1
                what = f"missing key {e}" if isinstance(e, KeyError) else str(e)
                last = self._fail("schema", f"answer breaks the rules: {what}")
                continue
            except ValueError as e:
                self.counters.invalid_answers += 1
                last = self._fail("rules", f"answer breaks the rules: {e}")
                continue
            self.counters.accepted += 1
            self.counters.consecutive_failures = 0
            return value
        self.counters.failed += 1
        self._check_stop()
        raise RewriteError(f"{self.config.base_url}: no valid answer in {self.config.retries + 1} attempts ({last})")


_WORD_EDGE = re.compile(r"^\W+|\W+$")


def _words(text: str) -> list[str]:
    return [w for w in (_WORD_EDGE.sub("", t).lower() for t in text.split()) if w]


#: Most words a rewrite may change beyond the target's verb phrase when the phrase is not known.
MAX_CHANGED_WORDS = 6


def check_route_kept(original: str, rewritten: str, new_object: str) -> None:
    """``ValueError`` unless ``rewritten`` keeps ``original`` word for word except the target's verb phrase.

    The words before the target's "<verb> the <object>" phrase (the route, any landmark) and
    the words after it must be unchanged (case and punctuation aside), and the new words
    must name ``new_object``. When the target phrase cannot be found in ``original`` (a human
    instruction naming an object lingonav does not know), at most :data:`MAX_CHANGED_WORDS`
    consecutive words may change.
    """
    o, r = _words(original), _words(rewritten)
    p = 0
    while p < min(len(o), len(r)) and o[p] == r[p]:
        p += 1
    q = 0
    while q < min(len(o), len(r)) - p and o[len(o) - 1 - q] == r[len(r) - 1 - q]:
        q += 1
    removed, inserted = o[p : len(o) - q], r[p : len(r) - q]
    try:
        span = extract_target(original)
        before, after = len(_words(original[: span.start])), len(_words(original[span.end :]))
    except RewriteError:
        span = None
        before = after = 0
    if span is not None:
        if p < before or q < after:
            raise ValueError(f"the rewrite changes the route, not only {span.verb!r} the {span.phrase!r}: "
                             f"{' '.join(removed)!r} became {' '.join(inserted)!r}")
    elif len(removed) > MAX_CHANGED_WORDS or len(inserted) > MAX_CHANGED_WORDS + 2:
        raise ValueError(f"the rewrite changes {len(removed)} words ({' '.join(removed)!r}), more than the target's verb phrase")
    if not inserted:
        raise ValueError("the rewrite changes nothing")
    if not set(_words(new_object)) <= set(inserted):
        raise ValueError(f"the changed words {' '.join(inserted)!r} do not name {new_object!r}")


class LLMRewriter:
    """Rewriter backed by an OpenAI-compatible chat server (see the module docstring).

    Args:
        config: server settings (default: :meth:`LLMConfig.from_env`).
        fallback: ``"raise"`` (default) or ``"offline"``: what to do when every attempt
            failed; fallbacks are counted in ``fallbacks``.
        log: a :class:`lingonav.language.chatlog.ChatLog` to record or replay the exchanges.
    """

    name = "llm"

    def __init__(self, config: LLMConfig | None = None, *, fallback: str = "raise", log: Any = None) -> None:
        if fallback not in ("raise", "offline"):
            raise OptionError("fallback", f"must be 'raise' or 'offline', got {fallback!r}")
        self.chat = ChatClient(config or LLMConfig.from_env(), log=log)
        self.fallback = fallback
        self.fallbacks = 0
        self.calls = 0  # rewrite() calls
        self.calls_with_unparsable = 0  # calls that got at least one unparsable answer
        #: the rewritten instructions the offline fallback produced (so an audit can tell them from the LLM's)
        self.fallback_instructions: list[str] = []
        self._offline = OfflineRewriter()
        self.system = load_prompt("rewrite_system")
        self.user = load_prompt("rewrite_user")

    @property
    def counters(self) -> LLMCounters:
        return self.chat.counters

    def report(self) -> dict[str, Any]:
        """:meth:`ChatClient.report` plus the offline fallbacks taken and ``"rewrite_audit"``
        (:meth:`answer_audit`)."""
        return self.chat.report() | {"fallbacks": self.fallbacks, "rewrite_audit": self.answer_audit(),
                                     "fallback_instructions": list(self.fallback_instructions)}  # fmt: skip

    def answer_audit(self) -> dict[str, Any]:
        """How readable the model's answers were: ``calls`` (rewrites asked), ``answers``
        (completions received), ``unparsable_answers`` (not one JSON object, or JSON of the wrong
        shape) and ``unparsable_answer_rate`` = unparsable / answers, ``calls_with_unparsable``
        (rewrites with at least one such answer) and ``fallbacks`` (rewrites the offline backend
        made after every attempt failed). The dataset audit
        (:mod:`lingonav.datasets.navnf_audit`) adds the independent checks of the accepted rewrites."""
        c = self.chat.counters
        return {"calls": self.calls, "answers": c.answers, "unparsable_answers": c.unparsable_answers,
                "unparsable_answer_rate": c.unparsable_answers / c.answers if c.answers else 0.0,
                "calls_with_unparsable": self.calls_with_unparsable, "fallbacks": self.fallbacks}  # fmt: skip

    def summary_line(self) -> str:
        return self.chat.summary_line() + (f"; {self.fallbacks} offline fallbacks" if self.fallbacks else "")

    def rewrite(self, request: RewriteRequest) -> Rewrite:
        banned = {a.lower() for a in request.avoid}

        def validate(obj: dict[str, Any]) -> Rewrite:
            for key in ("replacement", "instruction"):
                if not isinstance(obj.get(key), str):
                    raise SchemaError(f"{key!r} must be a string, got {json.dumps(obj.get(key))[:40]}")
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
            check_route_kept(request.instruction, text, new)
            return Rewrite(text, str(obj.get("target", "")), canonical, verb, self.name)

        user = self.user.format(instruction=request.instruction, room_type=request.room_type, avoid=", ".join(request.avoid) or "none")
        self.calls += 1
        before = self.chat.counters.unparsable_answers
        try:
            return self.chat.ask_json(self.system, user, validate, seed=request.seed)
        except RewriteError:
            if self.fallback == "raise":
                raise
            self.fallbacks += 1
            out = self._offline.rewrite(request)
            self.fallback_instructions.append(out.instruction)
            return out
        finally:
            self.calls_with_unparsable += int(self.chat.counters.unparsable_answers > before)


def make_rewriter(backend: str = "offline", **kwargs: Any) -> Rewriter:
    """``"offline"`` or ``"llm"`` (``kwargs`` go to :class:`LLMRewriter`)."""
    if backend == "offline":
        return OfflineRewriter()
    if backend == "llm":
        return LLMRewriter(**kwargs)
    raise OptionError("--rewriter", f"unknown backend {backend!r}; choose 'offline' or 'llm'")
