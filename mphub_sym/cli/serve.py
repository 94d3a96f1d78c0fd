"""``mphub demo --serve``: the demo folder on localhost, re-solving the lap of an edited track.

A local development server that no other web page can drive:

* bound to 127.0.0.1 only; the ``Host`` header must be ``127.0.0.1:PORT`` or ``localhost:PORT``
  (a DNS-rebinding page has another name), or the request is refused with 403; a request with
  more than one ``Host`` or more than one ``Origin`` header is refused with 400 (only one of them
  would be checked);
* no other site can include or read what is served (``<script src=".../racing_line.js">`` would
  read ``window.MPHUB_RACING_LINE``): a request the browser marks as sent by another site is
  refused with 403, that is ``Sec-Fetch-Site`` other than ``same-origin`` or ``none`` (typed in),
  or a ``Referer`` or ``Origin`` of another origin than the server's; a request without these
  headers (curl) is served;
* ``POST /solve`` (exactly that path) must come from the page itself: a same-origin ``Origin``
  header and the per-run random token that the server writes into the ``index.html`` it serves
  (``<meta name="mphub-token">``), sent back in the ``X-Mphub-Token`` header. A page of another
  site cannot read that token, a simple cross-site form or ``text/plain`` POST carries neither,
  and a custom header makes the browser ask first (a CORS preflight that this server never allows);
* ``Content-Length`` is required, a whole number, at most :data:`MAX_BODY` bytes (413 beyond);
  the body is read with a timeout; a body that is not UTF-8 or not a track is refused with 400
  and a message that names no server path; a request refused on its headers has its body (within
  the limit) read and dropped first, so closing the connection does not reset it under the reply;
* a request has :data:`HEADER_TIMEOUT_S` in all for its line and headers to arrive and
  :data:`BODY_TIMEOUT_S` in all for its body (a client that sends a byte every few seconds is cut
  off: headers quietly, the body with 408); at most :data:`MAX_CONNECTIONS` connections are served
  at once, one more is answered 503 and closed without taking a thread;
* one solve at a time (409 while one runs), with a time limit, stopped as soon as its client
  disconnects, so the lock is always released; a solve that does not converge leaves the served
  demo as it was (422); a converged one replaces the demo's files as one set, keeping every other
  file in the folder (``mphub_sym.atomic``), and is served from then on;
* ``GET`` and ``HEAD`` serve regular files inside the folder only: a path that is not UTF-8 or
  holds a NUL byte is refused with 400; one that names no such file (a folder, a ``..``, a name
  too long for the file system, a symlink that leads out of the folder) gets 404; no directory
  listings, no redirects; an unexpected error costs the terminal one line, never a traceback;
* every reply forbids framing (``X-Frame-Options: DENY``, ``Content-Security-Policy:
  frame-ancestors 'none'``: no page can overlay the demo and trick a click on "save & re-solve"),
  sniffing (``X-Content-Type-Options: nosniff``) and caching (``Cache-Control: no-store``);
* the port is bound before the demo folder is touched, so a port in use is reported (exit 2)
  before any work.
"""
from __future__ import annotations

import hmac
import http.server
import io
import json
import os
import re
import secrets
import select
import socket
import stat
import sys
import threading
import time
import urllib.parse
from pathlib import Path

from .rules import UsageError

__all__ = ["DemoServer", "MAX_BODY", "MAX_CONNECTIONS", "SOLVE_TIMEOUT_S", "TOKEN_HEADER", "bind_server"]

MAX_BODY = 1_000_000
"""Largest accepted request body (bytes); an edited track of 3,000 points is about 120 kB."""
SOLVE_TIMEOUT_S = 300.0
"""Longest re-solve (s)."""
BODY_TIMEOUT_S = 10.0
"""Longest time (s) for a request's body to arrive, in all; also the longest wait for one send."""
HEADER_TIMEOUT_S = 10.0
"""Longest time (s) for a request's line and headers to arrive, in all (an idle connection, too)."""
MAX_CONNECTIONS = 32
"""Most connections served at once (a thread each)."""
TOKEN_HEADER = "X-Mphub-Token"
_LENGTH = re.compile(r"[0-9]{1,12}")
"""An accepted ``Content-Length`` value (surrounding blanks stripped)."""


class DemoServer(http.server.ThreadingHTTPServer):
    """The demo folder ``folder`` served on 127.0.0.1:``port`` (0: any free port) with
    ``POST /solve``. ``solve(track) -> (doc | None, message)`` re-solves an edited track and
    rebuilds the folder; it receives a ``should_stop`` callable to pass to the solver."""

    daemon_threads = True
    allow_reuse_address = False

    def __init__(self, folder: Path, port: int, solve, solve_timeout_s: float = SOLVE_TIMEOUT_S,
                 body_timeout_s: float = BODY_TIMEOUT_S, header_timeout_s: float = HEADER_TIMEOUT_S) -> None:
        self.folder = Path(folder)
        self.home = self.folder
        """Where a converged re-solve is published (``folder`` may be its ``unconverged/``)."""
        self.token = secrets.token_urlsafe(24)
        self.solve = solve
        self.solve_timeout_s = solve_timeout_s
        self.body_timeout_s = body_timeout_s
        self.header_timeout_s = header_timeout_s
        self.lock = threading.Lock()
        self.slots = threading.BoundedSemaphore(MAX_CONNECTIONS)
        super().__init__(("127.0.0.1", port), _Handler)

    @property
    def port(self) -> int:
        return self.server_address[1]

    def allowed_hosts(self) -> set[str]:
        return {f"127.0.0.1:{self.port}", f"localhost:{self.port}"}

    def allowed_origins(self) -> set[str]:
        return {f"http://{h}" for h in self.allowed_hosts()}

    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/index.html"

    def process_request(self, request, client_address) -> None:
        """A thread for the connection while fewer than :data:`MAX_CONNECTIONS` are served, else 503."""
        if not self.slots.acquire(blocking=False):
            _refuse_busy(request)
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self.slots.release()
            raise

    def process_request_thread(self, request, client_address) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self.slots.release()

    def handle_error(self, request, client_address) -> None:
        """One line on the terminal, not ``socketserver``'s traceback (see ``_log_failure``)."""
        _log_failure(sys.exc_info()[1])


def _log_failure(exc: BaseException | None) -> None:
    """One line on the terminal for a request that failed unexpectedly (the terminal belongs to
    the solve's progress); nothing for a client that went away."""
    if exc is None or isinstance(exc, (ConnectionError, TimeoutError)):
        return
    print(f"mphub demo: a request failed ({type(exc).__name__}: {str(exc)[:200]!r})", file=sys.stderr)


def bind_server(folder: Path, port: int, solve, solve_timeout_s: float = SOLVE_TIMEOUT_S) -> DemoServer:
    """The bound :class:`DemoServer`, or :class:`UsageError` when the port is in use."""
    try:
        return DemoServer(folder, port, solve, solve_timeout_s)
    except OSError as exc:
        raise UsageError(f"--port {port}: cannot listen on 127.0.0.1:{port} ({exc.strerror or exc}); "
                         f"choose another port (0 picks a free one)") from None


_EVERY_REPLY = (("X-Frame-Options", "DENY"), ("Content-Security-Policy", "frame-ancestors 'none'"),
                ("X-Content-Type-Options", "nosniff"), ("Cache-Control", "no-store"))
"""Headers of every reply: no framing (clickjacking of "save & re-solve"), no sniffing, no caching."""


def _refuse_busy(sock: socket.socket) -> None:
    """503 on a connection beyond the limit, without blocking the accepting thread: what the
    client sent so far is read and dropped, so that closing does not reset the reply."""
    body = b"the demo server is busy (too many connections); try again\n"
    head = "".join(f"{k}: {v}\r\n" for k, v in _EVERY_REPLY + (
        ("Content-Type", "text/plain; charset=utf-8"), ("Content-Length", str(len(body))), ("Connection", "close")))
    try:
        sock.setblocking(False)
        try:
            sock.recv(65536)
        except BlockingIOError:
            pass
        sock.send(f"HTTP/1.0 503 Service Unavailable\r\n{head}\r\n".encode() + body)
    except OSError:
        pass


class _DeadlineReader(io.RawIOBase):
    """The socket's reads, each waiting at most until ``deadline`` (``time.monotonic()``): a
    per-read timeout alone lets a client that sends a byte now and then hold a thread forever."""

    def __init__(self, sock: socket.socket, per_read_s: float) -> None:
        self.sock = sock
        self.per_read_s = per_read_s
        self.deadline = time.monotonic() + per_read_s

    def readable(self) -> bool:
        return True

    def readinto(self, buf) -> int:
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError("the request did not arrive in time")
        self.sock.settimeout(left)
        try:
            return self.sock.recv_into(buf)
        finally:
            self.sock.settimeout(self.per_read_s)   # the replies' sends keep the per-operation limit


def _origin_of(url: str) -> str:
    """``scheme://host[:port]`` of a ``Referer`` or ``Origin`` value (``null`` gives ``://``)."""
    parts = urllib.parse.urlsplit(url.strip())
    return f"{parts.scheme}://{parts.netloc}".lower()


class _Reply(Exception):
    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


class _Handler(http.server.SimpleHTTPRequestHandler):
    server: DemoServer

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, directory=str(args[2].folder), **kwargs)

    def setup(self) -> None:
        self.timeout = self.server.body_timeout_s   # every send of this connection times out
        super().setup()
        self._reader = _DeadlineReader(self.connection, self.timeout)
        self.rfile = io.BufferedReader(self._reader)

    def _deadline(self, seconds: float) -> None:
        """From now on, reads end ``seconds`` from now."""
        self._reader.deadline = time.monotonic() + seconds

    def log_message(self, fmt, *args) -> None:  # the terminal belongs to the solve's progress
        pass

    # -- replies --------------------------------------------------------------------------
    def send_response_only(self, code, message=None) -> None:
        self._replied = True
        super().send_response_only(code, message)

    def end_headers(self) -> None:  # every reply, whoever sends it
        for name, value in _EVERY_REPLY:
            self.send_header(name, value)
        super().end_headers()

    def _send(self, code: int, body: bytes, content_type: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _text(self, code: int, message: str) -> None:
        self.close_connection = True
        self._send(code, (message + "\n").encode(), "text/plain; charset=utf-8")

    def send_error(self, code, message=None, explain=None) -> None:  # no server paths, plain text
        self._text(code, message or http.HTTPStatus(code).phrase)

    # -- checks ---------------------------------------------------------------------------
    def _check_request(self) -> None:
        """The checks of every request: one Host and at most one Origin, the right Host, and not
        sent by another site."""
        for name in ("Host", "Origin"):
            if len(self.headers.get_all(name, [])) > 1:
                raise _Reply(400, f"refused: more than one {name} header")
        if self.headers.get("Host", "") not in self.server.allowed_hosts():
            raise _Reply(403, "refused: wrong Host header (this server answers only 127.0.0.1 and localhost)")
        for value in self.headers.get_all("Sec-Fetch-Site", []):
            if value.strip().lower() not in ("same-origin", "none"):
                raise _Reply(403, "refused: a request from another site (Sec-Fetch-Site); "
                                  "open the demo by its address")
        for name in ("Origin", "Referer"):
            for value in self.headers.get_all(name, []):
                if _origin_of(value) not in self.server.allowed_origins():
                    raise _Reply(403, f"refused: a request from another site ({name})")

    def _path(self) -> str:
        return urllib.parse.urlsplit(self.path).path

    # -- GET and HEAD ---------------------------------------------------------------------
    def _parts(self) -> list[str]:
        """The request's path as names below the folder; :class:`_Reply` 400 or 404 if it is none."""
        try:
            path = urllib.parse.unquote_to_bytes(self._path()).decode("utf-8")
        except UnicodeDecodeError:
            raise _Reply(400, "refused: the path is not UTF-8") from None
        if "\0" in path:
            raise _Reply(400, "refused: the path holds a NUL byte")
        parts = [p for p in path.split("/") if p]
        if any(p in (".", "..") or "\\" in p for p in parts):
            raise _Reply(404, "not found")
        return parts

    def _open(self, parts: list[str]):
        """The regular file ``parts`` inside the folder (a symlink may not lead out), open for reading."""
        root = self.server.folder.resolve()
        try:
            target = root.joinpath(*parts).resolve(strict=True)
            if not target.is_relative_to(root):
                raise _Reply(404, "not found")
            fd = os.open(target, os.O_RDONLY | os.O_NONBLOCK)   # a FIFO does not block the thread
        except (OSError, ValueError):                            # ENOENT, ENAMETOOLONG, ELOOP, ...
            raise _Reply(404, "not found") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):               # a folder, a FIFO, a device
            os.close(fd)
            raise _Reply(404, "not found")
        return os.fdopen(fd, "rb")

    def _index(self) -> None:
        with self._open(["index.html"]) as f:
            html = f.read().decode("utf-8", "replace")
        tag = f'<meta name="mphub-token" content="{self.server.token}">'
        html = html.replace("<head>", "<head>\n" + tag, 1)
        self._send(200, html.encode(), "text/html; charset=utf-8")

    def _static(self, parts: list[str]) -> None:
        with self._open(parts) as f:
            size = os.fstat(f.fileno()).st_size
            self.send_response(200)
            self.send_header("Content-Type", self.guess_type(parts[-1]))
            self.send_header("Content-Length", str(size))
            self.end_headers()
            if self.command != "HEAD":
                self.copyfile(f, self.wfile)

    def do_GET(self) -> None:
        try:
            self._check_request()
            parts = self._parts()
            if parts in ([], ["index.html"]):
                self._index()
            else:
                self._static(parts)
        except _Reply as r:
            self._text(r.code, str(r))

    do_HEAD = do_GET

    # -- POST /solve ----------------------------------------------------------------------
    def _body(self) -> str:
        length = self.headers.get("Content-Length")
        if length is None:
            raise _Reply(411, "refused: Content-Length is required")
        if not _LENGTH.fullmatch(length.strip()):
            raise _Reply(400, "refused: Content-Length must be a whole number of bytes")
        n = int(length)
        if n > MAX_BODY:
            raise _Reply(413, f"refused: the body is {n} bytes, more than {MAX_BODY} allowed")
        self._body_read = True   # read once: no second wait after a timeout
        self._deadline(self.server.body_timeout_s)
        try:
            data = self.rfile.read(n)
        except (TimeoutError, socket.timeout):
            raise _Reply(408, f"refused: the body did not arrive within {self.server.body_timeout_s:g} s") from None
        if len(data) != n:
            raise _Reply(400, "refused: the body is shorter than its Content-Length")
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError:
            raise _Reply(400, "could not read the edited track: it is not UTF-8 text") from None

    def _drain_refused_body(self) -> None:
        """Read (and drop) the body of a POST refused before its body was read, when it is within
        the limit, so that closing the connection does not reset it under the client's reply."""
        length = (self.headers.get("Content-Length") or "").strip()
        if getattr(self, "_body_read", False) or not _LENGTH.fullmatch(length):
            return
        if int(length) <= MAX_BODY:
            self._deadline(self.server.body_timeout_s)
            try:
                self.rfile.read(int(length))
            except (OSError, TimeoutError, socket.timeout):
                pass

    def _client_gone(self) -> bool:
        try:
            readable, _, _ = select.select([self.connection], [], [], 0)
            if not readable:
                return False
            return self.connection.recv(1, socket.MSG_PEEK) == b""
        except (OSError, ValueError):
            return True

    def do_POST(self) -> None:
        try:
            self._check_request()
            if self._path() != "/solve" or urllib.parse.urlsplit(self.path).query:
                raise _Reply(404, "not found: the only POST is /solve")
            if self.headers.get("Origin", "") not in self.server.allowed_origins():
                raise _Reply(403, "refused: a re-solve must come from the demo page itself (cross-origin request)")
            token = self.headers.get(TOKEN_HEADER, "")
            if not hmac.compare_digest(token.encode(), self.server.token.encode()):
                raise _Reply(403, f"refused: missing or wrong {TOKEN_HEADER}")
            body = self._body()
            if not self.server.lock.acquire(blocking=False):
                raise _Reply(409, "a solve is already running; try again when it has finished")
            try:
                start = time.monotonic()
                limit = self.server.solve_timeout_s

                def should_stop() -> bool:
                    return self._client_gone() or time.monotonic() - start > limit

                doc, message = self.server.solve(body, should_stop)
            finally:
                self.server.lock.release()
            if self._client_gone():
                self.close_connection = True
                return
            if doc is None:
                raise _Reply(message[0], message[1])
            self.server.folder = self.server.home
            self._send(200, json.dumps(doc).encode(), "application/json")
        except _Reply as r:
            self._drain_refused_body()
            self._text(r.code, str(r))
        except (BrokenPipeError, ConnectionResetError, TimeoutError, socket.timeout):
            self.close_connection = True

    def handle_one_request(self) -> None:
        self._replied = False
        self._deadline(self.server.header_timeout_s)   # for the request line and the headers
        try:
            super().handle_one_request()
        except (TimeoutError, socket.timeout, ConnectionError):   # quietly: the client is slow or gone
            self.close_connection = True
        except Exception as exc:   # a bug: one line on the terminal, and a 500 if no reply has begun
            self.close_connection = True
            _log_failure(exc)
            if not self._replied:
                try:
                    self._text(500, "internal error of the demo server")
                except OSError:
                    pass
