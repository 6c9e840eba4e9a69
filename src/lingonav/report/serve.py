"""``lingonav report --serve``: the report folder on localhost, rendering episode details on demand.

A plain :mod:`http.server` serves the folder; a request for an episode detail that was not
pre-rendered (``<assets>/episodes/<k>.js``) renders it first, so every episode of a large
run can be browsed without rendering all of them up front.
"""

from __future__ import annotations

import functools
import re
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

from lingonav.report.build import Report


class _Handler(SimpleHTTPRequestHandler):
    report: Report
    detail_path: re.Pattern[str]

    def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
        m = self.detail_path.fullmatch(unquote(urlsplit(self.path).path))
        if m is not None:
            k = int(m.group(1))
            if 0 <= k < self.report.n_episodes:
                try:
                    self.report.write_detail(k)
                except Exception as e:  # a broken episode answers 500 and the page shows its note
                    self.send_error(500, f"could not render episode {k}: {e}")
                    return
        super().do_GET()

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        pass  # quiet: one line per asset would bury the URL


def make_server(report: Report, out_html: str | Path, port: int = 8000, host: str = "127.0.0.1") -> ThreadingHTTPServer:
    """An HTTP server for the folder of ``out_html`` (written by ``report.write``); ``port=0`` picks a free port."""
    out = Path(out_html).resolve()
    assert report.assets is not None, "write the report before serving it"
    handler = type("ReportHandler", (_Handler,), {
        "report": report,
        "detail_path": re.compile("/" + re.escape(report.assets.name) + r"/episodes/(\d+)\.js"),
    })
    return ThreadingHTTPServer((host, int(port)), functools.partial(handler, directory=str(out.parent)))


def serve(report: Report, out_html: str | Path, port: int = 8000) -> None:
    """Serve until Ctrl-C, printing the report's URL."""
    from lingonav.ui import console

    server = make_server(report, out_html, port)
    url = f"http://127.0.0.1:{server.server_address[1]}/{Path(out_html).name}"
    console().print(f"serving the report at [bold]{url}[/bold] (Ctrl-C to stop)")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
