"""The digitiser's HTTP server: the page, the two scans and a small JSON API, on 127.0.0.1 only.

Routes
------
GET  /                      the page (static/index.html)
GET  /static/<file>         its script and style sheet
GET  /film/1.png, 2.png     the scans (8-bit PNG)
GET  /api/state             subject, landmarks, picks, results, notes, last save
GET  /api/landmark?id=ID    one landmark's picks (px), epipolar line (px) and 3-D result
POST /api/pick              {"landmark", "film", "column", "row"} (px): set a pick, saved before the answer
POST /api/not_visible       {"landmark", "film", "hidden"}: mark (unmark) a landmark not visible on a film
POST /api/undo              take back the last pick or mark, saved before the answer

Standard library only (http.server); one thread per request, the session holds a lock.
"""

from __future__ import annotations

import json
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

from spinal.digitise.inputs import display_png
from spinal.output import json_ready
from spinal.ports import HOST  # never another interface: the page writes files on this machine

STATIC = Path(__file__).resolve().parent / "static"
STATIC_TYPES = {"index.html": "text/html; charset=utf-8", "digitise.js": "text/javascript; charset=utf-8",
                "digitise.css": "text/css; charset=utf-8"}
MAX_BODY_BYTES = 16_384


def make_handler(session):
    """A request handler class bound to one :class:`~spinal.digitise.session.Session`."""
    films = {f"/film/{i + 1}.png": display_png(f.image) for i, f in enumerate(session.films)}

    class Handler(BaseHTTPRequestHandler):
        server_version = "spinal-digitise"

        def log_message(self, format, *args):
            pass  # requests are not logged; errors reach the page

        def _send(self, status: int, body: bytes, content_type: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def _json(self, payload, status: int = 200) -> None:
            self._send(status, json.dumps(json_ready(payload)).encode("utf-8"), "application/json")

        def do_GET(self):
            url = urlparse(self.path)
            if url.path == "/":
                return self._send(200, (STATIC / "index.html").read_bytes(), STATIC_TYPES["index.html"])
            name = url.path.removeprefix("/static/")
            if url.path.startswith("/static/") and name in STATIC_TYPES:
                return self._send(200, (STATIC / name).read_bytes(), STATIC_TYPES[name])
            if url.path in films:
                return self._send(200, films[url.path], "image/png")
            if url.path == "/api/state":
                return self._json(session.state())
            if url.path == "/api/landmark":
                landmark = parse_qs(url.query).get("id", [""])[0]
                if landmark not in session.landmark_ids:
                    return self._json({"ok": False, "error": f"unknown landmark {landmark!r}"}, 404)
                with session.lock:
                    return self._json({"ok": True, "state": session.landmark_state(landmark)})
            return self._json({"ok": False, "error": f"no such page {url.path}"}, 404)

        def do_POST(self):
            url = urlparse(self.path)
            try:
                length = int(self.headers.get("Content-Length", "0"))
                if not 0 <= length <= MAX_BODY_BYTES:
                    raise ValueError(f"request body: expected at most {MAX_BODY_BYTES} bytes, found {length}")
                body = json.loads(self.rfile.read(length) or b"{}")
                if url.path == "/api/pick":
                    answer = session.pick(str(body.get("landmark")), int(body.get("film")),
                                          float(body.get("column")), float(body.get("row")))
                elif url.path == "/api/not_visible":
                    answer = session.mark_not_visible(str(body.get("landmark")), int(body.get("film")),
                                                      bool(body.get("hidden", True)))
                elif url.path == "/api/undo":
                    answer = session.undo()
                else:
                    return self._json({"ok": False, "error": f"no such action {url.path}"}, 404)
            except (ValueError, TypeError) as exc:
                return self._json({"ok": False, "error": str(exc)}, 400)
            return self._json(answer, 200 if answer.get("ok") else 409)

    return Handler


def make_server(session, port: int = 0) -> ThreadingHTTPServer:
    """The server bound to 127.0.0.1:``port`` (0: a free port chosen by the system; check it first with
    :func:`spinal.ports.check_port`)."""
    server = ThreadingHTTPServer((HOST, port), make_handler(session))
    server.daemon_threads = True
    return server
