"""A local fake OpenAI-compatible chat server for the LLM / VLM tests: ``http.server`` in a thread
on 127.0.0.1 (a free port) answering ``/v1/chat/completions`` with a reply function of the
request; nothing else is contacted."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from lingonav.language.rewriter import LLMConfig

Reply = Callable[[dict, int], "tuple[int, str] | str"]


class FakeChatServer:
    """Answers chat completions with ``reply(body, n)``: ``(status, content)``, a content string
    (status 200), ``"SLOW:<content>"`` (answered after 1 s) or ``"RAW:<body>"`` (that body as is)."""

    def __init__(self, reply: Reply) -> None:
        self.reply = reply
        self.requests: list[dict] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                return

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append(body)
                out = outer.reply(body, len(outer.requests) - 1)
                status, content = out if isinstance(out, tuple) else (200, out)
                if content.startswith("SLOW:"):
                    time.sleep(1.0)
                    content = content[5:]
                if content.startswith("RAW:"):
                    data = content[4:].encode()
                elif status != 200:
                    data = json.dumps({"error": {"message": content}}).encode()
                else:
                    data = json.dumps({
                        "id": "x", "object": "chat.completion", "created": 0, "model": body.get("model", "m"),
                        "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": content}}],
                    }).encode()  # fmt: skip
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def config(self, retries: int = 1, timeout: float = 2.0, model: str = "fake-model", max_failures: int = 0) -> LLMConfig:
        return LLMConfig(base_url=self.url, model=model, timeout=timeout, retries=retries, max_consecutive_failures=max_failures)

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
