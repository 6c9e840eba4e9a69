"""The ``llm`` backends against a local OpenAI-compatible server started on loopback by the test.

The server (``http.server`` in a thread, 127.0.0.1, a free port) answers
``/v1/chat/completions`` from a script of behaviours: well-formed JSON, JSON in prose,
malformed text, a rule-breaking answer, a slow answer (past the client timeout) and HTTP
500s. Nothing else is contacted.
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

pytest.importorskip("openai")

from lingonav.language.rewriter import LLMConfig, LLMRewriter, RewriteError, RewriteRequest, parse_json_object  # noqa: E402

GOOD = {"target": "fridge", "replacement": "bar stool", "verb": "sit on",
        "instruction": "Exit the den and go into the kitchen and sit on the bar stool."}  # fmt: skip
REQ = RewriteRequest("Exit the den and go into the kitchen and open the fridge.", "kitchen", ("refrigerator", "stove"), seed=1)


class _Server:
    def __init__(self) -> None:
        self.script: list[str] = []
        self.requests: list[dict] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:  # keep test output clean
                return

            def do_POST(self) -> None:  # noqa: N802 - http.server API
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append({"path": self.path, "body": body})
                mode = outer.script.pop(0) if outer.script else "good"
                if mode == "fail":
                    self.send_response(500)
                    self.send_header("Content-Type", "application/json")
                    self.end_headers()
                    self.wfile.write(b'{"error": {"message": "boom"}}')
                    return
                if mode == "slow":
                    time.sleep(1.5)
                content = {
                    "good": json.dumps(GOOD), "slow": json.dumps(GOOD),
                    "prose": "Sure! Here you go:\n```json\n" + json.dumps(GOOD) + "\n```",
                    "malformed": "I would pick a bar stool, sit on it.",
                    "avoided": json.dumps({**GOOD, "replacement": "stove", "instruction": "... and clean the stove."}),
                }[mode]
                payload = {
                    "id": "x", "object": "chat.completion", "created": 0, "model": body.get("model", "m"),
                    "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": content}}],
                    "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
                }  # fmt: skip
                data = json.dumps(payload).encode()
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):  # the client timed out and left
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture()
def server():
    s = _Server()
    yield s
    s.close()


def _rewriter(server: _Server, retries: int = 3, fallback: str = "raise") -> LLMRewriter:
    return LLMRewriter(LLMConfig(base_url=server.url, model="test-model", timeout=0.5, retries=retries), fallback=fallback)


def test_well_formed_answer(server):
    rw = _rewriter(server)
    out = rw.rewrite(REQ)
    assert out.new_object == "bar stool" and out.backend == "llm" and "sit on the bar stool" in out.instruction
    c = rw.counters
    assert (c.requests, c.answers, c.accepted, c.malformed_json, c.retries) == (1, 1, 1, 0, 0)
    req = server.requests[0]
    assert req["path"] == "/v1/chat/completions" and req["body"]["model"] == "test-model"
    assert "refrigerator, stove" in req["body"]["messages"][1]["content"]  # the avoid list reaches the prompt


def test_malformed_prose_avoided_failing_and_slow_answers_are_retried_and_counted(server):
    server.script = ["malformed", "avoided", "fail", "slow", "prose"]
    rw = _rewriter(server, retries=4)
    out = rw.rewrite(REQ)
    assert out.new_object == "bar stool"
    c = rw.counters
    assert c.requests == 5 and c.retries == 4
    assert c.malformed_json == 1 and c.invalid_answers == 1 and c.server_errors == 1 and c.timeouts == 1
    assert c.accepted == 1 and c.failed == 0


def test_out_of_attempts_raises_or_falls_back(server):
    server.script = ["malformed"] * 3
    rw = _rewriter(server, retries=2)
    with pytest.raises(RewriteError, match="no valid answer in 3 attempts"):
        rw.rewrite(REQ)
    assert rw.counters.failed == 1 and rw.counters.malformed_json == 3
    server.script = ["fail"] * 2
    fb = _rewriter(server, retries=1, fallback="offline")
    out = fb.rewrite(REQ)
    assert out.backend == "offline" and fb.fallbacks == 1 and out.new_object not in REQ.avoid


def test_config_from_env(monkeypatch):
    from lingonav.errors import OptionError

    monkeypatch.delenv("LINGONAV_LLM_BASE_URL", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    with pytest.raises(OptionError, match="LINGONAV_LLM_BASE_URL"):
        LLMConfig.from_env()
    monkeypatch.setenv("LINGONAV_LLM_BASE_URL", "http://127.0.0.1:9/v1")
    monkeypatch.setenv("LINGONAV_LLM_MODEL", "m")
    monkeypatch.setenv("LINGONAV_LLM_TIMEOUT", "3.5")
    cfg = LLMConfig.from_env()
    assert (cfg.base_url, cfg.model, cfg.timeout) == ("http://127.0.0.1:9/v1", "m", 3.5)


def test_parse_json_object():
    assert parse_json_object('{"a": 1}') == {"a": 1}
    assert parse_json_object('text {"a": 1} more') == {"a": 1}
    assert parse_json_object("[1, 2]") is None and parse_json_object("nope") is None


def test_llm_navigation_agent_against_the_server(server):
    """The LLM-only agent on the llm planner: valid moves are taken, bad answers fall back to the rule planner."""
    import numpy as np

    from lingonav.agents.navnf_agents import LLMNavNFAgent
    from lingonav.datasets.navnf import NavNFDatasetSpec, generate_navnf
    from lingonav.tasks.navnf import NavNFTaskBatch

    from lingonav.tasks.navnf_sensors import NavNFSensorConfig, RoomRecognizer, RoomRecognizerConfig

    splits, scenes, _ = generate_navnf(NavNFDatasetSpec(houses=2, pairs_per_house=1, val_seen_pairs=0, seed=1))
    ep = splits["train"][0]
    agent = LLMNavNFAgent(planner="llm", llm_config=LLMConfig(base_url=server.url, model="m", timeout=0.5, retries=0))
    assert agent.llm == "m" and not agent.privileged
    rec = RoomRecognizer.train([scenes[ep.scene_id]], RoomRecognizerConfig(epochs=2))
    b = NavNFTaskBatch(scenes, 1, sensors=NavNFSensorConfig(recognizer=rec))
    b.load(0, ep)
    agent.reset(np.ones(1, dtype=bool), [ep.episode_id])
    # The scripted "good" answer is a rewrite, not an action: invalid for the agent, so it falls back.
    a = agent.act(b.observe())
    assert agent.fallbacks == 1 and agent.chat.counters.invalid_answers == 1
    assert a[0] >= 0 or a[0] in (-1, -2)
    assert "Navigable viewpoints" in server.requests[-1]["body"]["messages"][1]["content"]
    _ = np
