"""Record and replay every chat-completion exchange of a run (JSONL), below the ``openai`` client.

A :class:`ChatLog` plugs an HTTP transport into the ``openai`` client that
:class:`lingonav.language.rewriter.ChatClient` already uses, so the client, its retries and its
failure kinds (:data:`lingonav.language.rewriter.FAILURE_KINDS`) are the same whether the
answers come from a server or from a file:

* ``ChatLog.record(path)``: every HTTP exchange goes to the real server and is appended to
  ``path`` as one JSON line (flushed at once, so a run that dies keeps what it had): the request
  (method, URL, body text) and either the response (status, content type, body text, or
  ``response_base64`` when the body is not UTF-8) or the transport failure (``"error":
  "timeout"`` / ``"connect"``). The first line is a header (``{"lingonav_chat_log": 1}``);
  each client that uses the log adds a ``{"client": {...}}`` line with its settings (server,
  model, retries, temperature, token limit, failure limit, timeout).
* ``ChatLog.replay(path)``: nothing is contacted; each request is looked up by its key
  (:func:`request_key`: method, URL path and the body's JSON with sorted keys) and answered
  with the recorded bytes (or the recorded failure, raised as the same transport error, so
  the client counts it as it did). Identical requests (a retry at temperature 0 sends the same
  body) are answered in the order they were recorded. A request that is not in the file, or
  is asked more often than it was recorded, raises :class:`ReplayMiss` naming it (model, last
  message, key hash) -- never a silent fallback. A client whose settings match no recorded
  client (say, another ``retries``: the retries are the client's, not the server's, so they
  would change the exchange sequence) is refused at once, naming the difference.

Images (a vision model's ``image_url`` content parts with ``data:image/...;base64,`` URLs)
are keyed by what they show, not by their encoding: each data URL in a request is replaced, in
the key and in the recorded request, by ``lingonav-image:sha256-pixels=<hex>,<W>x<H>,<mode>``
(:func:`image_digest`: SHA-256 of the decoded pixels, so another PNG encoder or compression
level gives the same key; a payload Pillow cannot decode is hashed as bytes,
``sha256-bytes=<hex>``). The record file stays small (no base64 in it); the images themselves
are written once each beside it, ``<log>.images/<hex>.png``, for inspection (replay does not
need them).

:func:`resolve_llm_config` builds the :class:`~lingonav.language.rewriter.LLMConfig` of a
command's ``--llm-url`` / ``--llm-model`` / ``--llm-api-key-env`` options; on replay the URL and
the model (and the client's retries, temperature, token and failure limits) default to the
recorded ones.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
from collections import deque
from functools import lru_cache
from pathlib import Path
from typing import IO, Any

from lingonav.errors import FormatError, LingonavError, OptionError

#: Version of the log format (the header line's ``lingonav_chat_log``).
LOG_VERSION = 1
#: The :class:`~lingonav.language.rewriter.LLMConfig` fields a ``client`` line records.
CLIENT_SETTINGS = ("base_url", "model", "retries", "temperature", "max_tokens", "max_consecutive_failures", "timeout")


class ReplayMiss(LingonavError):
    """A replayed run sent a request that the replay file does not hold (or holds fewer times).

    Not a ``ValueError`` nor a transport error: the client does not count it as a failed
    request and does not retry it; it ends the run.
    """


def http_module() -> Any:
    """The HTTP package the installed ``openai`` client is built on (``httpx``, or its successor)."""
    try:
        import openai._base_client as base
    except ImportError:  # pragma: no cover - depends on the install
        raise OptionError("--llm-url", "the LLM path needs the openai package: pip install openai") from None
    for name in ("httpx2", "httpx"):
        mod = getattr(base, name, None)
        if mod is not None and hasattr(mod, "BaseTransport"):
            return mod
    import httpx  # pragma: no cover - every openai release imports one of the two

    return httpx


#: What an image data URL becomes in a request key and a recorded request.
IMAGE_PREFIX = "lingonav-image:"


def image_digest(data_url: str) -> tuple[str, str, bytes]:
    """``(placeholder, hex digest, payload bytes)`` of a ``data:image/...;base64,...`` URL (see
    the module docstring): the digest is of the decoded pixels (mode, size, raw bytes) when
    Pillow reads the payload, else of the payload bytes."""
    payload = data_url.split(",", 1)[1] if "," in data_url else ""
    try:
        raw = base64.b64decode(payload, validate=False)
    except (ValueError, TypeError):
        raw = payload.encode("utf-8", "replace")
    try:
        import io

        from PIL import Image

        with Image.open(io.BytesIO(raw)) as im:
            im.load()
            h = hashlib.sha256(f"{im.mode}:{im.size[0]}x{im.size[1]}:".encode() + im.tobytes()).hexdigest()
            return f"{IMAGE_PREFIX}sha256-pixels={h},{im.size[0]}x{im.size[1]},{im.mode}", h, raw
    except Exception:  # noqa: BLE001 - anything Pillow cannot read is keyed by its bytes
        h = hashlib.sha256(raw).hexdigest()
        return f"{IMAGE_PREFIX}sha256-bytes={h}", h, raw


def compact_images(obj: Any, found: dict[str, bytes] | None = None) -> Any:
    """``obj`` (parsed JSON) with every image data URL replaced by its :func:`image_digest`
    placeholder; the payloads go into ``found`` (digest -> bytes) when given."""
    if isinstance(obj, str):
        if obj.startswith("data:image/") and ";base64," in obj[:64]:
            ph, h, raw = image_digest(obj)
            if found is not None:
                found[h] = raw
            return ph
        return obj
    if isinstance(obj, list):
        return [compact_images(x, found) for x in obj]
    if isinstance(obj, dict):
        return {k: compact_images(v, found) for k, v in obj.items()}
    return obj


def _canonical_body(body: bytes) -> str:
    try:
        return json.dumps(compact_images(json.loads(body)), sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    except (ValueError, UnicodeDecodeError):
        return body.decode("utf-8", "replace")


def _content_text(content: Any) -> str:
    """The text of a message's content: a string, or the text parts of a content list (images as ``[image]``)."""
    if isinstance(content, list):
        return " ".join(str(p.get("text", "")) if isinstance(p, dict) and p.get("type") == "text" else "[image]" for p in content)
    return str(content)


def request_key(method: str, path: str, body: bytes) -> str:
    """The replay key of a request: ``"<METHOD> <path> <body JSON, sorted keys>"`` (headers and host ignored)."""
    return f"{method.upper()} {path} {_canonical_body(body)}"


def describe_request(key: str, recorded: Any = ()) -> str:
    """A short description of a request key for messages: path, model, the start of the last
    message, the key's hash, and where the nearest of the ``recorded`` keys differs from it."""
    method, path, body = (key.split(" ", 2) + ["", ""])[:3]
    h = hashlib.sha256(key.encode()).hexdigest()[:12]
    try:
        obj = json.loads(body)
        msgs = obj.get("messages") or [{}]
        last = " ".join(_content_text(msgs[-1].get("content", "")).split())
        last = last if len(last) <= 200 else last[:197] + "..."
        out = f"{method} {path} model={obj.get('model')!r}, {len(msgs)} messages, last: {last!r} (key sha256 {h})"
    except (ValueError, AttributeError, IndexError):
        out = f"{method} {path} body {body[:120]!r} (key sha256 {h})"
    if recorded:
        near = max(recorded, key=lambda k: (len(os.path.commonprefix([k, key])), k))
        at = len(os.path.commonprefix([near, key]))
        out += (f"; the nearest recorded request differs at character {at}: this one has {key[at:at + 60]!r}, "
                f"the recorded {near[at:at + 60]!r}")
    return out


class ChatLog:
    """A record or replay log of chat exchanges (see the module docstring).

    Several :class:`~lingonav.language.rewriter.ChatClient` objects may share one log (their
    requests interleave in the file in the order they were sent).

    Attributes:
        path: the JSONL file.
        mode: ``"record"`` or ``"replay"``.
        exchanges: exchanges written (record) or answered (replay) so far.
    """

    def __init__(self, path: str | os.PathLike[str], mode: str) -> None:
        if mode not in ("record", "replay"):
            raise OptionError("mode", f"must be 'record' or 'replay', got {mode!r}")
        self.path = Path(path)
        self.mode = mode
        self.exchanges = 0
        self._http = http_module()
        self._file: IO[str] | None = None
        self._queues: dict[str, deque[dict[str, Any]]] = {}
        self._recorded = 0
        self._first: dict[str, Any] | None = None
        self.clients: list[dict[str, Any]] = []  # the recorded (replay) or registered (record) client settings
        if mode == "record":
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("w", encoding="utf-8")
            self._file.write(json.dumps({"lingonav_chat_log": LOG_VERSION}) + "\n")
            self._file.flush()
        else:
            self._load()

    @classmethod
    def record(cls, path: str | os.PathLike[str]) -> ChatLog:
        """A log that records to ``path`` (overwritten)."""
        return cls(path, "record")

    @classmethod
    def replay(cls, path: str | os.PathLike[str]) -> ChatLog:
        """A log that answers from ``path`` (:class:`FormatError` if it is not a chat log)."""
        return cls(path, "replay")

    # --- the file ---
    def _load(self) -> None:
        if not self.path.is_file():
            raise FormatError("no such replay file", path=self.path, hint="record one with --llm-record")
        lines = self.path.read_text(encoding="utf-8").splitlines()
        try:
            head = json.loads(lines[0]) if lines else None
        except ValueError:
            head = None
        if not isinstance(head, dict) or head.get("lingonav_chat_log") != LOG_VERSION:
            raise FormatError(f"not a lingonav chat log (version {LOG_VERSION} header expected)", path=self.path, record=1,
                              field="lingonav_chat_log")  # fmt: skip
        for i, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except ValueError as e:
                raise FormatError(f"not JSON ({e})", path=self.path, record=i) from None
            if not isinstance(rec, dict):
                raise FormatError("expected a JSON object", path=self.path, record=i)
            if "client" in rec:
                if not isinstance(rec["client"], dict):
                    raise FormatError("expected an object of client settings", path=self.path, record=i, field="client")
                self.clients.append(rec["client"])
                continue
            for key in ("method", "url", "request"):
                if not isinstance(rec.get(key), str):
                    raise FormatError("missing or not a string", path=self.path, record=i, field=key)
            if "error" not in rec and not isinstance(rec.get("status"), int):
                raise FormatError("an exchange needs 'status' (or 'error')", path=self.path, record=i, field="status")
            path = self._http.URL(rec["url"]).path
            self._queues.setdefault(request_key(rec["method"], path, rec["request"].encode("utf-8")), deque()).append(rec)
            self._recorded += 1
            if self._first is None:
                self._first = rec

    def recorded_setting(self, name: str) -> Any:
        """A setting of the first recorded client (replay; ``base_url``, ``model``, ``retries``,
        ``temperature``, ``max_tokens``, ``max_consecutive_failures``, ``timeout``), else the URL
        or model of the first exchange, else None."""
        if self.clients and name in self.clients[0]:
            return self.clients[0][name]
        if self._first is None:
            return None
        if name == "base_url":
            url = str(self._first["url"])
            return url[: -len("/chat/completions")] if url.endswith("/chat/completions") else url.rsplit("/", 1)[0]
        if name == "model":
            try:
                return str(json.loads(self._first["request"]).get("model"))
            except (ValueError, AttributeError):
                return None
        return None

    def register(self, config: Any) -> None:
        """A client starts using this log: recorded as a ``client`` line (record), or checked
        against the recorded clients (replay: :class:`ReplayMiss` naming the differences)."""
        settings = {k: getattr(config, k) for k in CLIENT_SETTINGS}
        if self.mode == "record":
            if self._file is None:
                raise LingonavError(f"{self.path}: the chat log was closed")
            self._file.write(json.dumps({"client": settings}) + "\n")
            self._file.flush()
            self.clients.append(settings)
            return
        if not self.clients:
            return  # a log without client lines: only the requests are checked
        keys = [k for k in CLIENT_SETTINGS if k != "timeout"]  # timeouts are replayed, not waited for
        if any(all(c.get(k) == settings[k] for k in keys) for c in self.clients):
            return
        near = self.clients[0]
        diff = ", ".join(f"{k} {settings[k]!r} (recorded {near.get(k)!r})" for k in keys if near.get(k) != settings[k])
        raise ReplayMiss(f"{self.path}: no recorded client has these settings: {diff}; replay with the recorded ones")

    def unused(self) -> int:
        """Recorded exchanges not asked for (replay; 0 when recording)."""
        return sum(len(q) for q in self._queues.values())

    def report(self) -> dict[str, Any]:
        """For a result file: the mode, the file and the exchange counts."""
        out: dict[str, Any] = {"mode": self.mode, "path": str(self.path), "exchanges": self.exchanges}
        if self.mode == "replay":
            out |= {"recorded": self._recorded, "unused": self.unused()}
        return out

    def close(self) -> None:
        """Close the record file (replay: nothing to do)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    # --- the transport ---
    def http_client(self) -> Any:
        """An HTTP client for ``openai.OpenAI(http_client=...)`` whose requests go through this log."""
        return self._http.Client(transport=_transport_class()(self))

    def _write(self, rec: dict[str, Any]) -> None:
        if self._file is None:
            raise LingonavError(f"{self.path}: the chat log was closed")
        self._file.write(json.dumps(rec, ensure_ascii=False) + "\n")
        self._file.flush()
        self.exchanges += 1

    @property
    def image_dir(self) -> Path:
        """Where the recorded requests' images are written (``<log>.images/<digest>.png``)."""
        return self.path.with_name(self.path.name + ".images")

    def _request_text(self, body: bytes) -> str:
        """The request as recorded: its JSON with images replaced by their digests (written beside the log)."""
        text = body.decode("utf-8", "replace")
        if b"data:image/" not in body:
            return text
        try:
            obj = json.loads(body)
        except ValueError:
            return text
        found: dict[str, bytes] = {}
        out = json.dumps(compact_images(obj, found), ensure_ascii=False)
        if found:
            self.image_dir.mkdir(parents=True, exist_ok=True)
            for h, raw in found.items():
                f = self.image_dir / f"{h}.png"
                if not f.exists():
                    f.write_bytes(raw)
        return out

    def _record(self, inner: Any, request: Any) -> Any:
        h = self._http
        body = request.read()
        rec: dict[str, Any] = {"method": request.method, "url": str(request.url), "request": self._request_text(body)}
        try:
            resp = inner.handle_request(request)
            content = resp.read()
        except h.TimeoutException:
            self._write(rec | {"error": "timeout"})
            raise
        except h.TransportError:
            self._write(rec | {"error": "connect"})
            raise
        ctype = resp.headers.get("content-type", "")
        try:
            rec |= {"status": resp.status_code, "content_type": ctype, "response": content.decode("utf-8")}
        except UnicodeDecodeError:
            rec |= {"status": resp.status_code, "content_type": ctype, "response_base64": base64.b64encode(content).decode()}
        self._write(rec)
        return self._response(request, resp.status_code, ctype, content)

    def _replay(self, request: Any) -> Any:
        h = self._http
        key = request_key(request.method, request.url.path, request.read())
        queue = self._queues.get(key)
        if not queue:
            seen = "asked more often than recorded" if queue is not None else "not in the replay file"
            others = [k for k, q in self._queues.items() if q and k != key]
            raise ReplayMiss(f"{self.path}: request {seen}: {describe_request(key, others)}; record the run again with --llm-record")
        rec = queue.popleft()
        self.exchanges += 1
        if rec.get("error") == "timeout":
            raise h.ReadTimeout("replayed timeout", request=request)
        if "error" in rec:
            raise h.ConnectError(f"replayed transport failure ({rec['error']})", request=request)
        content = base64.b64decode(rec["response_base64"]) if "response_base64" in rec else str(rec.get("response", "")).encode("utf-8")
        return self._response(request, int(rec["status"]), str(rec.get("content_type", "")), content)

    def _response(self, request: Any, status: int, ctype: str, content: bytes) -> Any:
        headers = {"content-type": ctype} if ctype else {}
        return self._http.Response(status, headers=headers, content=content, request=request)


@lru_cache(maxsize=1)
def _transport_class() -> type:
    """The transport class of :meth:`ChatLog.http_client` (built on first use: ``openai`` is optional)."""

    class LogTransport(http_module().BaseTransport):  # type: ignore[misc,name-defined]
        """The real transport wrapped (record), or the file (replay)."""

        def __init__(self, log: ChatLog) -> None:
            self.log = log
            self.inner = log._http.HTTPTransport() if log.mode == "record" else None

        def handle_request(self, request: Any) -> Any:
            if self.log.mode == "record":
                return self.log._record(self.inner, request)
            return self.log._replay(request)

        def close(self) -> None:
            if self.inner is not None:
                self.inner.close()

    return LogTransport


def resolve_llm_config(
    base_url: str | None = None, model: str | None = None, *, api_key_env: str | None = None, log: ChatLog | None = None,
    key_flag: str = "--llm-api-key-env", **overrides: Any,
) -> Any:  # fmt: skip
    """The :class:`~lingonav.language.rewriter.LLMConfig` of a command's LLM options.

    ``base_url`` / ``model`` fall back to the recorded ones when replaying, then to the
    environment (``LINGONAV_LLM_BASE_URL`` / ``LINGONAV_LLM_MODEL``, see
    :meth:`LLMConfig.from_env`). The API key is read from the environment variable named
    ``api_key_env`` (never from the command line; unset: ``LINGONAV_LLM_API_KEY`` /
    ``OPENAI_API_KEY``; a replay needs none); ``key_flag`` is the option an error names.
    """
    from lingonav.language.rewriter import LLMConfig

    if log is not None and log.mode == "replay":
        base_url = base_url or log.recorded_setting("base_url")
        model = model or log.recorded_setting("model")
        for k in ("retries", "temperature", "max_tokens", "max_consecutive_failures", "timeout"):
            v = log.recorded_setting(k)
            if v is not None and overrides.get(k) is None:
                overrides[k] = v
    key = None
    if api_key_env:
        key = os.environ.get(api_key_env)
        if not key and not (log is not None and log.mode == "replay"):
            raise OptionError(key_flag, f"the environment variable {api_key_env!r} is not set")
    return LLMConfig.from_env(base_url=base_url, model=model, api_key=key, **overrides)
