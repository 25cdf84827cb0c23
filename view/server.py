"""The view's web server (the standard library's threading HTTP server): the page and its
scripts from the package, JSON endpoints over a live or replayed source, a server-sent
event stream that pushes each change of a live source, and pause/resume/stop for callers
holding the control token."""

from __future__ import annotations

import hmac
import json
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlparse

from archipel.shared.errors import ArchipelError, InputError

STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/static/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/static/canvas.js": ("canvas.js", "text/javascript; charset=utf-8"),
    "/static/hypervolume.js": ("hypervolume.js", "text/javascript; charset=utf-8"),
    "/static/front.js": ("front.js", "text/javascript; charset=utf-8"),
    "/static/app.css": ("app.css", "text/css; charset=utf-8"),
}
COMMANDS = ("pause", "resume", "stop")
KEEPALIVE_S = 10.0  # an event-stream comment this often, so a closed page is noticed


def plotly_js() -> Path:
    """plotly.js as the ``plotly`` package ships it (the optional extra ``view``)."""
    try:
        import plotly
    except ImportError:
        raise InputError(
            "archipel view needs plotly's bundled JavaScript: pip install 'archipel[view]'"
        ) from None
    path = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    if not path.is_file():
        raise InputError(f"plotly {plotly.__version__} ships no {path.name}")
    return path


class ViewServer(ThreadingHTTPServer):
    """Serves ``source`` (a :class:`LiveSource` or :class:`ReplaySource`); ``token`` enables
    control and is the only credential that passes it."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address: tuple[str, int], source: Any, token: str | None) -> None:
        self.source, self.token = source, token
        self.plotly = plotly_js()
        self.closing = threading.Event()
        try:
            super().__init__(address, _Handler)
        except OSError as e:
            raise InputError(f"cannot serve on {address[0]}:{address[1]}: {e.strerror}") from None

    def url(self) -> str:
        """The page's address."""
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def shutdown(self) -> None:
        """Stop serving; open event streams end too."""
        self.closing.set()
        with self.source.changed:
            self.source.changed.notify_all()
        super().shutdown()


class _Handler(BaseHTTPRequestHandler):
    server: ViewServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base's name
        """Quiet: the page polls nothing, but streams reconnect."""

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, data: Any, code: int = 200) -> None:
        self._send(code, json.dumps(data, allow_nan=False).encode(), "application/json")

    def do_GET(self) -> None:  # noqa: N802 - the base's name
        url = urlparse(self.path)
        q = {k: v[-1] for k, v in parse_qs(url.query).items()}
        src = self.server.source
        try:
            frame = int(q["frame"]) if "frame" in q else None
            if url.path in STATIC:
                name, ctype = STATIC[url.path]
                body = resources.files("archipel.view").joinpath("static", name).read_bytes()
                self._send(200, body, ctype)
            elif url.path == "/static/plotly.min.js":
                self._send(200, self.server.plotly.read_bytes(), "text/javascript; charset=utf-8")
            elif url.path == "/api/state":
                self._json({**src.state(), "control": self.server.token is not None})
            elif url.path == "/api/status":
                self._json(src.status(frame))
            elif url.path == "/api/front":
                self._json(src.front(frame))
            elif url.path == "/api/member":
                self._json(src.member(int(q.get("i", "-1")), frame))
            elif url.path == "/api/stream":
                self._stream()
            else:
                self._json({"error": f"no such page: {url.path}"}, HTTPStatus.NOT_FOUND)
        except ValueError as e:
            self._json({"error": f"bad request: {e}"}, HTTPStatus.BAD_REQUEST)
        except (BrokenPipeError, ConnectionResetError):
            pass

    def _stream(self) -> None:
        """Server-sent events: one ``update`` per change of the source, until the page or
        the server goes away."""
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.close_connection = True
        src, seen = self.server.source, -1
        while not self.server.closing.is_set():
            with src.changed:
                if src.seq == seen:
                    src.changed.wait(KEEPALIVE_S)
                seq = src.seq
            if seq != seen and hasattr(src, "update"):
                data = json.dumps(src.update(), allow_nan=False)
                self.wfile.write(f"event: update\ndata: {data}\n\n".encode())
            elif seq != seen:
                self.wfile.write(f"event: loaded\ndata: {seq}\n\n".encode())
            else:
                self.wfile.write(b": keepalive\n\n")
            self.wfile.flush()
            seen = seq

    def do_POST(self) -> None:  # noqa: N802 - the base's name
        url = urlparse(self.path)
        if url.path != "/api/control":
            self._json({"error": f"no such page: {url.path}"}, HTTPStatus.NOT_FOUND)
            return
        try:
            n = int(self.headers.get("Content-Length") or 0)
            req = json.loads(self.rfile.read(min(n, 4096)) or b"{}")
            command, token = str(req.get("command", "")), str(req.get("token", ""))
        except (ValueError, AttributeError):
            self._json({"ok": False, "message": "refused: not a JSON request"}, 400)
            return
        expected = self.server.token
        if expected is None:
            msg = "refused: control is off (start archipel view with --control)"
            self._json({"ok": False, "message": msg}, HTTPStatus.FORBIDDEN)
        elif not hmac.compare_digest(token.encode(), expected.encode()):
            msg = "refused: wrong or missing control token"
            self._json({"ok": False, "message": msg}, HTTPStatus.FORBIDDEN)
        elif command not in COMMANDS:
            msg = f"refused: unknown command {command!r} (pause, resume, stop)"
            self._json({"ok": False, "message": msg}, HTTPStatus.BAD_REQUEST)
        else:
            try:
                self._json(self.server.source.control(command))
            except PermissionError as e:
                self._json({"ok": False, "message": f"refused: {e}"}, HTTPStatus.FORBIDDEN)
            except ArchipelError as e:
                self._json({"ok": False, "message": str(e)}, HTTPStatus.BAD_GATEWAY)
