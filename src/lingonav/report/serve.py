"""``lingonav report --serve``: the report on localhost, rendering episode details on demand.

A plain :mod:`http.server` serves the report's HTML file (also at ``/``) and the files of
its assets folder, and nothing else: no directory listings, no sibling files, no path that
leaves the assets folder (``..``, symlinks) - anything else is a 404. A request for an
episode detail that was not pre-rendered (``<assets>/episodes/<k>.js``) renders it first, so
every episode of a large run can be browsed without rendering all of them up front.
"""

from __future__ import annotations

import functools
import posixpath
import re
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

from lingonav.report.build import Report


class _Handler(SimpleHTTPRequestHandler):
    report: Report
    detail_path: re.Pattern[str]
    html_name: str
    assets_dir: Path

    def _allowed(self) -> Path | None:
        """The file a request may read (the report or a file of its assets), or None."""
        raw = unquote(urlsplit(self.path).path)
        if "\x00" in raw or "\\" in raw:
            return None
        rel = posixpath.normpath(raw).lstrip("/")
        if rel in ("", ".", self.html_name):
            return Path(self.directory) / self.html_name
        head, _, rest = rel.partition("/")
        if head != self.assets_dir.name or not rest or ".." in rest.split("/"):
            return None
        target = (self.assets_dir / rest).resolve()
        root = self.assets_dir.resolve()
        if root not in target.parents or not target.is_file():
            return None
        return target

    def send_head(self) -> Any:  # the one place SimpleHTTPRequestHandler opens files (GET and HEAD)
        target = self._allowed()
        if target is None:
            self.send_error(404, "not part of this report")
            return None
        if urlsplit(self.path).path in ("", "/"):
            self.path = "/" + self.html_name
        return super().send_head()

    def list_directory(self, path: Any) -> Any:  # never list a folder
        self.send_error(404, "not part of this report")
        return None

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
        "html_name": out.name,
        "assets_dir": Path(report.assets).resolve(),
    })
    try:
        return ThreadingHTTPServer((host, int(port)), functools.partial(handler, directory=str(out.parent)))
    except OSError as e:
        from lingonav.errors import OptionError

        raise OptionError("--port", f"cannot listen on {host}:{port} ({e.strerror or e}); give another --port, "
                          "or 0 for a free one") from None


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
