"""``mphub demo --serve`` as a local development server that no other page can drive.

Real HTTP on 127.0.0.1 (``http.client`` and raw sockets), a real re-solve of an edited track, a
real ``mphub demo`` process for the port check, and the page itself in headless Chromium sending
its token. References: the server's rules (mphub_sym/cli/serve.py docstring): Host and Origin
checks, the per-run token, Content-Length rules, a 1 MB limit, one solve at a time that stops when
its client leaves.
"""
from __future__ import annotations

import http.client
import json
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import ocp
from codegen import web
from mphub_sym.cli import demo
from mphub_sym.cli.serve import MAX_BODY, TOKEN_HEADER, DemoServer

LINE = Path(__file__).parent / "data" / "racing_line_default.json"
STEP_M = 10.0   # a coarse grid keeps the re-solves short


def _edited_csv(dx: float = 6.0) -> str:
    """The default circuit with one stretch moved sideways: a different, valid track."""
    tr = ocp.default_track()
    s, _ = tr.nodes(5.0)
    d = tr.at(s)
    x, y = d["x"].copy(), d["y"].copy()
    near = (s > 900) & (s < 1000)
    y[near] += dx * 0.5 * (1 - np.cos(2 * np.pi * (s[near] - 900) / 100))
    rows = "\n".join(f"{a:.3f},{b:.3f},6.0,6.0" for a, b in zip(x, y))
    return "# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + rows + "\n"


class Served:
    """A demo folder served by a DemoServer in a thread, with a record of the solves."""

    def __init__(self, folder: Path, solve_timeout_s: float = 120.0, step_m: float = STEP_M, **server_kw):
        web.build(folder, LINE)
        self.folder = folder
        self.results = []
        from mphub_sym import seed_car
        real = demo._server_solver(folder, step_m, True, seed_car(), "seed")

        def solve(text, should_stop):
            out = real(text, should_stop)
            self.results.append(out)
            return out

        server_kw.setdefault("body_timeout_s", 1.0)
        self.server = DemoServer(folder, 0, solve, solve_timeout_s=solve_timeout_s, **server_kw)
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()
        self.port = self.server.port
        self.host = f"127.0.0.1:{self.port}"
        self.origin = f"http://{self.host}"

    def fetch(self, method: str, path: str, body: bytes | None = None, headers: dict | None = None,
              host: str | None = None):
        """``(status, response headers, body text)`` of one request."""
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=300)
        try:
            conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
            conn.putheader("Host", host or self.host)
            for k, v in (headers or {}).items():
                conn.putheader(k, v)
            conn.endheaders(body)
            r = conn.getresponse()
            return r.status, r.headers, r.read().decode("utf-8", "replace")
        finally:
            conn.close()

    def request(self, method: str, path: str, body: bytes | None = None, headers: dict | None = None,
                host: str | None = None):
        status, _, text = self.fetch(method, path, body, headers, host)
        return status, text

    def post(self, body: bytes, token: str | None = "ok", origin: str | None = "ok", **kw):
        headers = {"Content-Type": "text/csv", "Content-Length": str(len(body))}
        if origin is not None:
            headers["Origin"] = self.origin if origin == "ok" else origin
        if token is not None:
            headers[TOKEN_HEADER] = self.server.token if token == "ok" else token
        headers.update(kw.pop("headers", {}))
        return self.request("POST", kw.pop("path", "/solve"), body, headers, **kw)

    def raw(self, data: bytes, read: bool = True) -> bytes:
        with socket.create_connection(("127.0.0.1", self.port), timeout=30) as sk:
            sk.sendall(data)
            if not read:
                return b""
            chunks = []
            while True:
                c = sk.recv(65536)
                if not c:
                    break
                chunks.append(c)
            return b"".join(chunks)

    def close(self):
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(10)


@pytest.fixture
def served(tmp_path, monkeypatch):
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "cache"))
    s = Served(tmp_path / "served")
    yield s
    s.close()


def _wait(cond, timeout_s: float, what: str):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)


def test_index_carries_the_token_and_host_header_is_checked(served):
    status, html = served.request("GET", "/index.html")
    assert status == 200 and f'<meta name="mphub-token" content="{served.server.token}">' in html
    assert served.request("GET", "/")[0] == 200
    assert served.request("GET", "/racing_line.json")[0] == 200
    status, text = served.request("GET", "/index.html", host="evil.example")    # DNS rebinding
    assert status == 403 and "Host" in text
    assert served.request("GET", "/racing_line.json", host=f"evil.example:{served.port}")[0] == 403


def test_no_directory_listing_and_no_server_paths_in_replies(served):
    (served.folder / "sub").mkdir()
    status, text = served.request("GET", "/sub/")
    assert status == 404 and str(served.folder) not in text
    status, text = served.request("GET", "/does-not-exist.js")
    assert status == 404 and str(served.folder) not in text


def _status(reply: bytes) -> int:
    """The status of a raw reply; 0 when the server sent none (it dropped the connection)."""
    return int(reply.split(b" ", 2)[1]) if reply.startswith(b"HTTP/") else 0


@pytest.mark.parametrize("method, path, expected", [
    ("GET", "/%00", 400),                        # open() raised "embedded null byte"
    ("HEAD", "/%00", 400),
    ("GET", "/index.html%00.js", 400),
    ("GET", "/%ff%fe.js", 400),                  # not UTF-8
    ("GET", "/%zz.js", 404),                     # not percent-encoding: a name with a '%'
    pytest.param("GET", "/" + "a" * 300 + ".js", 404, id="GET-name-over-NAME_MAX"),
    pytest.param("GET", "/" + "a/" * 3000 + "x.js", 404, id="GET-path-over-PATH_MAX"),
    ("GET", "/%2e%2e/%2e%2e/etc/passwd", 404),
    ("GET", "/sub", 404),                        # a folder: no listing, no redirect
    ("GET", "/sub/", 404),
    ("GET", "/outside.txt", 404),                # a symlink to a file outside the folder
    ("GET", "/outside/passwd", 404),             # ... and through a symlink to a folder outside it
])
def test_a_path_that_maps_to_no_file_gets_400_or_404_and_no_traceback(served, capsys, method, path, expected):
    """Any web page can make the browser send these (``<img src=...>``): each gets its reply, and
    the user's terminal at most one line (``socketserver`` printed a 29-line traceback)."""
    (served.folder / "sub").mkdir()
    (served.folder / "outside.txt").symlink_to("/etc/passwd")
    (served.folder / "outside").symlink_to("/etc")
    reply = served.raw(f"{method} {path} HTTP/1.1\r\nHost: {served.host}\r\n\r\n".encode())
    assert _status(reply) == expected, reply[:200]
    assert b"root:" not in reply and str(served.folder).encode() not in reply
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.splitlines()) <= 1, err


def test_files_in_subfolders_and_symlinks_within_the_folder_are_served(served):
    (served.folder / "mine").mkdir()
    (served.folder / "mine" / "notes.txt").write_text("my notes")
    (served.folder / "alias.js").symlink_to(served.folder / "data.js")
    assert served.request("GET", "/mine/notes.txt") == (200, "my notes")
    status, text = served.request("GET", "/alias.js")
    assert status == 200 and text == (served.folder / "data.js").read_text()
    assert served.request("HEAD", "/data.js")[0] == 200


def test_a_missing_index_html_gets_404_and_no_traceback(served, capsys):
    (served.folder / "index.html").unlink()
    assert served.request("GET", "/index.html")[0] == 404
    assert served.request("HEAD", "/")[0] == 404
    assert "Traceback" not in capsys.readouterr().err


CROSS_SITE = {
    "fetch-cross-site": {"Sec-Fetch-Site": "cross-site"},
    "fetch-same-site": {"Sec-Fetch-Site": "same-site"},
    "foreign-referer": {"Referer": "http://evil.example/page.html"},
    "lookalike-referer": {"Sec-Fetch-Site": "same-origin", "Referer": "http://127.0.0.1.evil.example/"},
    "foreign-origin": {"Origin": "http://evil.example"},
    "null-origin": {"Origin": "null"},
}


@pytest.mark.parametrize("path", ["/racing_line.js", "/data.js", "/index.html", "/racing_line.json"])
@pytest.mark.parametrize("headers", CROSS_SITE.values(), ids=CROSS_SITE.keys())
def test_a_request_from_another_site_is_refused_so_no_page_can_include_the_scripts(served, path, headers):
    """``<script src="http://127.0.0.1:8765/racing_line.js">`` on a foreign page read the line
    (``window.MPHUB_RACING_LINE``); the browser marks such a request (Fetch Metadata, Referer)."""
    status, text = served.request("GET", path, headers=headers)
    assert status == 403 and "MPHUB" not in text and "mphub-token" not in text, (status, text[:200])


def test_a_post_from_another_site_is_refused_before_it_is_read(served):
    status, text = served.post(b"0,0,5,5\n1,oops,5,5\n", headers={"Sec-Fetch-Site": "cross-site"})
    assert status == 403, (status, text)
    assert served.results == []


def test_the_page_itself_and_a_direct_request_are_served(served):
    own = {"Sec-Fetch-Site": "same-origin", "Referer": f"{served.origin}/index.html"}
    for path in ("/racing_line.js", "/data.js", "/style.css"):
        assert served.request("GET", path, headers=own)[0] == 200
    alias = {"Sec-Fetch-Site": "same-origin", "Referer": f"http://localhost:{served.port}/",
             "Origin": f"http://localhost:{served.port}"}
    assert served.request("GET", "/data.js", headers=alias, host=f"localhost:{served.port}")[0] == 200
    assert served.request("GET", "/index.html", headers={"Sec-Fetch-Site": "none"})[0] == 200   # typed in
    assert served.request("GET", "/data.js")[0] == 200                                            # curl


@pytest.mark.parametrize("method, path, host", [
    ("GET", "/index.html", None), ("GET", "/racing_line.js", None), ("HEAD", "/style.css", None),
    ("GET", "/nope.js", None), ("GET", "/index.html", "evil.example"), ("POST", "/solve", None),
])
def test_every_reply_forbids_framing_and_the_browser_sniffing_or_caching_it(served, method, path, host):
    """A foreign page could frame index.html and trick the user into "save & re-solve"."""
    body = b"" if method == "POST" else None
    headers = {"Content-Length": "0"} if method == "POST" else {}
    status, h, _ = served.fetch(method, path, body, headers, host=host)
    assert h.get_all("X-Frame-Options") == ["DENY"], (status, h)
    assert h.get_all("Content-Security-Policy") == ["frame-ancestors 'none'"]
    assert h.get_all("X-Content-Type-Options") == ["nosniff"]
    assert h.get_all("Cache-Control") == ["no-store"]


@pytest.mark.parametrize("first, second", [("ok", "evil.example"), ("evil.example", "ok"), ("ok", "ok")])
def test_a_request_with_two_host_headers_is_refused(served, first, second):
    """Only the first Host was checked: ``Host: 127.0.0.1:PORT`` then ``Host: evil.example`` was served."""
    h1, h2 = (served.host if v == "ok" else v for v in (first, second))
    reply = served.raw(f"GET /racing_line.js HTTP/1.1\r\nHost: {h1}\r\nHost: {h2}\r\n\r\n".encode())
    assert _status(reply) == 400 and b"Host" in reply and b"MPHUB" not in reply, reply[:300]


def test_a_post_with_two_origin_headers_is_refused(served):
    body = b"0,0,5,5\n1,oops,5,5\n"
    head = (f"POST /solve HTTP/1.1\r\nHost: {served.host}\r\nOrigin: {served.origin}\r\n"
            f"Origin: http://evil.example\r\n{TOKEN_HEADER}: {served.server.token}\r\n"
            f"Content-Length: {len(body)}\r\n\r\n").encode()
    reply = served.raw(head + body)
    assert _status(reply) == 400 and b"Origin" in reply, reply[:300]
    assert served.results == []


@pytest.mark.parametrize("origin, token, why", [
    ("http://evil.example", "ok", "cross-origin"),
    ("ok", None, "no token"),
    ("ok", "forged-token", "wrong token"),
    (None, "ok", "no Origin"),
    (None, None, "a plain form post"),
])
def test_a_post_that_is_not_from_the_page_itself_is_refused_and_changes_nothing(served, origin, token, why):
    before = (served.folder / "racing_line.json").read_bytes()
    status, text = served.post(_edited_csv().encode(), token=token, origin=origin,
                               headers={"Content-Type": "text/plain"})
    assert status == 403, (why, status, text)
    assert served.results == [], "nothing may be solved"
    assert (served.folder / "racing_line.json").read_bytes() == before


def test_a_refused_post_with_a_large_body_still_gets_its_reply(served):
    """A body within the limit but larger than the socket buffers, refused on its headers: the
    server reads and drops it before closing, so the client reads a 403, not a connection reset.
    (Without that, about 1 in 100 such requests here ended in a reset: 300 tries catch it.)"""
    for _ in range(300):
        status, text = served.post(b"0" * (MAX_BODY - 1000), token="forged-token")
        assert status == 403 and TOKEN_HEADER in text
    assert served.results == []


def test_wrong_host_and_other_paths_are_refused(served):
    assert served.post(b"1,2,3,4\n", host="evil.example")[0] == 403
    assert served.post(b"1,2,3,4\n", path="/foo/solve")[0] == 404
    assert served.post(b"1,2,3,4\n", path="/solve/")[0] == 404
    assert served.post(b"1,2,3,4\n", path="/solve?x=1")[0] == 404
    assert served.results == []


@pytest.mark.parametrize("length, expected", [("abc", 400), ("1e12", 400), ("-1", 400), ("  ", 400),
                                              (str(MAX_BODY + 1), 413), ("99999999999999", 400)])
def test_bad_content_length_is_answered_not_crashed(served, length, expected):
    head = (f"POST /solve HTTP/1.1\r\nHost: {served.host}\r\nOrigin: {served.origin}\r\n"
            f"{TOKEN_HEADER}: {served.server.token}\r\nContent-Length: {length}\r\n\r\n").encode()
    reply = served.raw(head + b"1,2,3,4\n")
    assert reply.startswith(f"HTTP/1.0 {expected}".encode()), reply[:200]
    assert served.results == []


def test_missing_content_length_and_a_body_shorter_than_announced(served):
    head = (f"POST /solve HTTP/1.1\r\nHost: {served.host}\r\nOrigin: {served.origin}\r\n"
            f"{TOKEN_HEADER}: {served.server.token}\r\n")
    assert served.raw((head + "\r\n").encode()).startswith(b"HTTP/1.0 411")
    reply = served.raw((head + "Content-Length: 5000\r\n\r\n").encode() + b"1,2,3,4\n")   # then waits
    assert reply.startswith(b"HTTP/1.0 408")
    # the server still answers afterwards (no thread left blocked)
    assert served.request("GET", "/index.html")[0] == 200


@pytest.mark.perf
def test_a_body_shorter_than_announced_is_answered_within_10_s(served):
    """The 408 comes after the served body timeout (1 s here), not after the client's."""
    head = (f"POST /solve HTTP/1.1\r\nHost: {served.host}\r\nOrigin: {served.origin}\r\n"
            f"{TOKEN_HEADER}: {served.server.token}\r\nContent-Length: 5000\r\n\r\n")
    t0 = time.monotonic()
    assert served.raw(head.encode() + b"1,2,3,4\n").startswith(b"HTTP/1.0 408")
    assert time.monotonic() - t0 < 10


def _trickle(sk: socket.socket, data: bytes, gap_s: float, give_up_s: float) -> float | None:
    """Send ``data`` one byte every ``gap_s`` (less than the server's wait for any one read) until
    the server answers or closes: the seconds that took, or None if it still held on after ``give_up_s``."""
    t0 = time.monotonic()
    for i in range(len(data)):
        if select.select([sk], [], [], gap_s)[0]:
            return time.monotonic() - t0
        try:
            sk.send(data[i:i + 1])
        except OSError:
            return time.monotonic() - t0
        if time.monotonic() - t0 > give_up_s:
            return None
    raise AssertionError("the data ran out before the server answered or the test gave up")


@pytest.fixture
def strict_served(tmp_path, monkeypatch):
    """A served demo that gives a request 2 s for its line and headers and 1 s for its body."""
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "cache"))
    s = Served(tmp_path / "served", header_timeout_s=2.0)
    yield s
    s.close()


def test_a_client_that_sends_its_headers_slowly_is_cut_off_at_the_deadline(strict_served):
    """One byte every 0.4 s, each within the wait for one read: the headers held a thread forever."""
    s = strict_served
    head = f"GET /index.html HTTP/1.1\r\nHost: {s.host}\r\nX-Slow: {'a' * 1000}".encode()
    with socket.create_connection(("127.0.0.1", s.port), timeout=30) as sk:
        took = _trickle(sk, head, gap_s=0.4, give_up_s=8.0)
    assert took is not None and took < 2.0 + 3.0, took


def test_a_client_that_sends_its_body_slowly_gets_408_at_the_deadline(strict_served):
    s = strict_served
    head = (f"POST /solve HTTP/1.1\r\nHost: {s.host}\r\nOrigin: {s.origin}\r\n"
            f"{TOKEN_HEADER}: {s.server.token}\r\nContent-Length: 1000\r\n\r\n").encode()
    with socket.create_connection(("127.0.0.1", s.port), timeout=30) as sk:
        sk.sendall(head)
        took = _trickle(sk, b"0" * 1000, gap_s=0.4, give_up_s=8.0)
        assert took is not None and took < 1.0 + 3.0, took
        assert sk.recv(200).startswith(b"HTTP/1.0 408")
    assert s.results == []


def test_connections_beyond_the_cap_get_503_and_are_served_once_others_close(tmp_path, monkeypatch):
    """32 connections that never finish their request hold 32 threads; the 33rd is answered 503 at
    once (not given a thread), and a request after they close is served."""
    from mphub_sym.cli.serve import MAX_CONNECTIONS
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "cache"))
    s = Served(tmp_path / "served", header_timeout_s=60.0, body_timeout_s=60.0)
    held = []
    try:
        for _ in range(MAX_CONNECTIONS):
            sk = socket.create_connection(("127.0.0.1", s.port), timeout=30)
            sk.sendall(b"GET /index.html HTTP/1.1\r\n")        # and nothing more
            held.append(sk)
        reply = s.raw(f"GET /index.html HTTP/1.1\r\nHost: {s.host}\r\n\r\n".encode())
        assert _status(reply) == 503, reply[:200]
        for sk in held:
            sk.close()
        held = []

        def served_again() -> bool:
            try:
                return s.request("GET", "/index.html")[0] == 200
            except OSError:
                return False
        _wait(served_again, 30.0, "a request to be served after the held connections closed")
    finally:
        for sk in held:
            sk.close()
        s.close()


def test_oversize_body_is_refused_before_it_is_read(served):
    # The header declares more than the limit and no body follows: a server that read the body
    # would answer 408 after its body timeout, one that trusts the header answers 413 at once.
    # (Sending the body as well races the server's close against the client's send: a reset.)
    head = (f"POST /solve HTTP/1.1\r\nHost: {served.host}\r\nOrigin: {served.origin}\r\n"
            f"{TOKEN_HEADER}: {served.server.token}\r\nContent-Type: text/csv\r\n"
            f"Content-Length: {MAX_BODY + 10}\r\n\r\n").encode()
    reply = served.raw(head).decode("utf-8", "replace")
    assert reply.split(" ", 2)[1] == "413" and str(MAX_BODY) in reply, reply[:200]
    assert not (served.folder / "edited_track.csv").exists()


def test_invalid_utf8_and_a_malformed_track_get_400_naming_no_server_path(served):
    status, text = served.post(b"\xff\xfe0,0,5,5\n")
    assert status == 400 and "UTF-8" in text
    status, text = served.post(b"0,0,5,5\n1,oops,5,5\n")
    assert status == 400 and "edited track" in text and "not a number" in text
    for t in (text,):
        assert str(served.folder) not in t and "/tmp" not in t


HANG_GUARD_S = 300.0
"""How long a default test waits for a solve to start or stop before it calls the server hung (a
guard against a hang, not a claim about speed: the speed is the ``perf`` tests')."""


def _leave_mid_solve(s, wait_s: float = HANG_GUARD_S) -> float:
    """POST an edited track to ``s``, close the connection once the solve holds the lock, and
    wait for the solve to stop; returns the seconds from leaving to the stop."""
    body = _edited_csv(8.0).encode()
    head = (f"POST /solve HTTP/1.1\r\nHost: {s.host}\r\nOrigin: {s.origin}\r\n"
            f"{TOKEN_HEADER}: {s.server.token}\r\nContent-Type: text/csv\r\n"
            f"Content-Length: {len(body)}\r\n\r\n").encode()
    sk = socket.create_connection(("127.0.0.1", s.port), timeout=30)
    sk.sendall(head + body)
    _wait(s.server.lock.locked, wait_s, "the solve to start")
    t_left = time.monotonic()
    sk.close()                                    # the client goes away mid-solve
    _wait(lambda: not s.server.lock.locked(), wait_s, "the abandoned solve to stop")
    return time.monotonic() - t_left


def test_a_client_that_leaves_stops_its_solve_and_the_next_post_succeeds(tmp_path, monkeypatch):
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "cache"))
    s = Served(tmp_path / "served", step_m=3.0)       # a solve long enough to leave in the middle
    try:
        _leave_mid_solve(s)
        assert s.results and s.results[0][0] is None and s.results[0][1][0] == 503, s.results
        before = json.loads((s.folder / "racing_line.json").read_text())
        status, text = s.post(_edited_csv(8.0).encode())
        assert status == 200, text
        line = json.loads(text)
        assert line["status"] == "Solve_Succeeded"
        served_line = json.loads((s.folder / "racing_line.json").read_text())
        assert served_line["lap_time_s"] == pytest.approx(line["lap_time_s"]) != before["lap_time_s"]
        assert json.loads((s.folder / "summary.json").read_text())["converged"] is True
    finally:
        s.close()


@pytest.mark.perf
def test_an_abandoned_solve_stops_within_20_s(tmp_path, monkeypatch):
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "cache"))
    s = Served(tmp_path / "served", step_m=3.0)
    try:
        assert _leave_mid_solve(s, wait_s=20.0) < 20
    finally:
        s.close()


def test_a_solve_runs_alone_and_has_a_time_limit(tmp_path, monkeypatch):
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "cache"))
    s = Served(tmp_path / "served", solve_timeout_s=0.01, step_m=3.0)
    try:
        status, text = s.post(_edited_csv().encode())
        assert status == 503 and "ran out of time" in text
        s.server.lock.acquire()                        # as if a solve were running
        try:
            assert s.post(_edited_csv().encode())[0] == 409
        finally:
            s.server.lock.release()
    finally:
        s.close()


def test_a_re_solve_keeps_the_users_files_in_the_demo_folder(served):
    """The demo's files are replaced as one set (with a manifest); a user's note and folder stay."""
    (served.folder / "notes.txt").write_text("my notes")
    (served.folder / "mine").mkdir()
    (served.folder / "mine" / "track_ideas.csv").write_text("1,2\n")
    status, text = served.post(_edited_csv(6.0).encode())
    assert status == 200, text
    assert (served.folder / "notes.txt").read_text() == "my notes"
    assert (served.folder / "mine" / "track_ideas.csv").read_text() == "1,2\n"
    manifest = json.loads((served.folder / ".mphub_manifest.json").read_text())
    assert manifest["kind"] == demo.DEMO_SUMMARY_SCHEMA and "notes.txt" not in manifest["files"]
    assert json.loads((served.folder / "racing_line.json").read_text())["lap_time_s"] == json.loads(text)["lap_time_s"]
    assert [p.name for p in served.folder.iterdir() if ".mphub-" in p.name] == []


def test_a_re_solve_that_cannot_be_written_leaves_the_served_demo_as_it_was(served):
    """A demo file made immutable while serving: the re-solve answers 409 and changes nothing."""
    target = served.folder / "racing_line.json"
    before = target.read_bytes()
    if subprocess.run(["chattr", "+i", str(target)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i does not work here")
    try:
        status, text = served.post(_edited_csv(6.0).encode())
    finally:
        subprocess.run(["chattr", "-i", str(target)], check=True)
    assert status == 409 and "keeps its line" in text and str(served.folder) not in text, (status, text)
    assert target.read_bytes() == before
    assert [p.name for p in served.folder.iterdir() if ".mphub-" in p.name] == []


def test_port_in_use_is_reported_before_the_demo_folder_is_touched(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        out = tmp_path / "demo"
        res = subprocess.run([sys.executable, "-m", "mphub_sym.cli", "demo", "--serve", "--port", str(port),
                              "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert f"--port {port}" in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.browser
def test_the_served_page_re_solves_an_edited_track_with_its_token(served):
    from playwright import sync_api
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=list(web.CHROMIUM_ARGS))
        try:
            page = browser.new_page()
            problems = []
            page.on("console", lambda m: m.type == "error" and problems.append(m.text))
            page.goto(f"http://{served.host}/index.html")
            page.wait_for_function("window.mphub !== undefined", timeout=30000)
            page.keyboard.press("k")
            assert page.is_visible("#ed-solve")
            x, y = page.evaluate("window.mphub.editor.tf.toPx(...window.mphub.editor.pts[8])")
            page.mouse.move(x, y)
            page.mouse.down()
            page.mouse.move(x + 10, y - 15, steps=4)
            page.mouse.up()
            edited_length = page.evaluate("window.mphub.editor.track.length")
            page.click("#ed-solve")
            page.wait_for_function("!window.mphub.state().editing && !window.mphub.state().lineStale",
                                   timeout=180_000, polling=200)
            st = page.evaluate("window.mphub.state()")
            solved = json.loads((served.folder / "racing_line.json").read_text())
            assert st["auto"] and st["optimalLap"] == pytest.approx(solved["lap_time_s"])
            assert st["trackLength"] == pytest.approx(edited_length, rel=0.01)
            assert problems == []
        finally:
            browser.close()



@pytest.mark.browser
def test_a_foreign_page_in_chromium_can_neither_include_the_scripts_nor_frame_the_demo(served, tmp_path):
    """A page of another site (``localhost`` on another port: another site than 127.0.0.1) with
    ``<script src>`` of the demo's data and an ``<iframe>`` of the demo: Chromium's own requests
    carry ``Sec-Fetch-Site: cross-site`` and are refused (the 403 text is no script: Chromium
    blocks it), and the frame stays empty (refused, and ``frame-ancestors 'none'``)."""
    import http.server
    from playwright import sync_api
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "index.html").write_text(
        f'<!DOCTYPE html><html><head><script src="{served.origin}/racing_line.js"></script>'
        f'<script src="{served.origin}/data.js"></script></head>'
        f'<body><iframe id="f" src="{served.origin}/index.html"></iframe></body></html>')
    class Foreign(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, directory=str(foreign), **kwargs)

        def log_message(self, *args):
            pass

    other = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Foreign)
    threading.Thread(target=other.serve_forever, daemon=True).start()
    try:
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                         args=list(web.CHROMIUM_ARGS))
            try:
                page = browser.new_page()
                page.goto(f"http://localhost:{other.server_address[1]}/index.html")
                page.wait_for_load_state("load")
                assert page.evaluate("typeof window.MPHUB_RACING_LINE") == "undefined"
                assert page.evaluate("typeof window.MPHUB_DATA") == "undefined"
                frame = page.frame_locator("#f")
                assert frame.locator("#ed-solve").count() == 0
            finally:
                browser.close()
    finally:
        other.shutdown()
        other.server_close()
