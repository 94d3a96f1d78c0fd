"""``mphub demo``: solve the lap if needed, build the browser demo, optionally serve it.

Part of the command line (like ``mphub_sym/cli.py``, this module may import both ``ocp`` and
``codegen``; both are imported inside ``run`` so that ``mphub --help`` stays fast).

* ``mphub demo`` solves the minimum-lap-time problem on the default circuit (skipped when the output
  folder already holds a racing line for the same track), builds the folder and prints where
  ``index.html`` is; the page opens from ``file://``.
* ``--track FILE.csv`` uses another track (the editor's export is such a file).
* ``--serve`` also serves the folder on localhost; when the page's track editor saves an edited
  track (``POST /solve`` with the CSV), the lap is re-solved, the folder rebuilt and the new racing
  line returned to the page.
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

__all__ = ["add_arguments", "run", "ensure_racing_line", "make_server"]


def add_arguments(parser) -> None:
    """Options of ``mphub demo`` on an ``argparse`` sub-parser."""
    parser.add_argument("--track", default="default",
                        help="track CSV (x_m,y_m,w_tr_right_m,w_tr_left_m) or 'default' (the embedded circuit)")
    parser.add_argument("--out", default="mphub-demo", help="output folder (default: ./mphub-demo)")
    parser.add_argument("--step", "--step-m", dest="step_m", type=float, default=3.0,
                        help="lap-time OCP interval length in m (default 3, as mphub lap --step)")
    parser.add_argument("--resolve", action="store_true", help="solve the lap even if a matching line exists")
    parser.add_argument("--serve", action="store_true",
                        help="serve the demo on localhost and re-solve when the page saves an edited track")
    parser.add_argument("--port", type=int, default=8765, help="port for --serve (default 8765)")
    parser.add_argument("--screenshot", metavar="PNG",
                        help="also save a 1400x900 screenshot of the page (headless Chromium via Playwright)")
    parser.add_argument("--chromium", default="/usr/bin/chromium", help="Chromium for --screenshot")


def _say(msg: str) -> None:
    print(msg, flush=True)


def _progress(info: dict) -> None:
    if "stage" in info:
        _say(f"  {info['stage']}")
    elif info.get("iteration", 0) % 25 == 0:
        _say(f"  iter {info['iteration']:4d}  lap {info.get('objective', float('nan')):9.3f} s  "
             f"inf {info.get('inf', float('nan')):.1e}  {info.get('elapsed_s', 0):6.1f} s")


def _fingerprint(track, step_m: float) -> str:
    """A hash of the track's centre line and widths and the OCP step: a cached line is reused only
    for the same problem."""
    import hashlib
    import numpy as np
    h = hashlib.sha256()
    for a in (track.x, track.y, track.w_right, track.w_left):
        h.update(np.round(np.asarray(a, float), 6).tobytes())
    h.update(repr(float(step_m)).encode())
    return h.hexdigest()


def ensure_racing_line(track, out: Path, step_m: float = 3.0, resolve: bool = False) -> Path:
    """Solve the lap on ``track`` with the seed car unless ``out/lap/racing_line.json`` already holds
    one for the same track; returns the JSON path."""
    import ocp
    from mphub_sym import seed_car
    lap_dir = out / "lap"
    path, stamp = lap_dir / "racing_line.json", lap_dir / "track.sha256"
    key = _fingerprint(track, step_m)
    if not resolve and path.exists() and stamp.exists() and stamp.read_text().strip() == key:
        _say(f"racing line for this track found in {path} (use --resolve to solve again)")
        return path
    _say(f"solving the minimum-lap-time problem on '{track.name}' (seed car, {step_m} m intervals)...")
    t0 = time.perf_counter()
    from codegen.c_build import CodegenError
    try:
        result = ocp.solve_lap(track, seed_car(), step_m=step_m, progress=_progress)
    except CodegenError as exc:
        first = str(exc).splitlines()[0]
        _say(f"cannot compile the lap's functions ({first}); solving in CasADi's virtual machine instead")
        result = ocp.solve_lap(track, seed_car(), step_m=step_m, progress=_progress, compile=False)
    ocp.write_outputs(result, lap_dir, plots=False)
    stamp.write_text(key + "\n")
    state = "solved" if result.success else f"NOT solved ({result.status}); the best iterate is used"
    _say(f"lap {result.lap_time_s:.3f} s, {state}, {time.perf_counter() - t0:.0f} s")
    return path


def make_server(out: Path, port: int, step_m: float):
    """A localhost HTTP server for the demo folder with ``POST /solve`` (body: track CSV)."""
    import http.server
    import ocp
    from codegen import web

    lock = threading.Lock()

    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *a, **kw):
            super().__init__(*a, directory=str(out), **kw)

        def log_message(self, fmt, *a):  # keep the terminal for progress
            pass

        def do_POST(self):
            if self.path.rstrip("/").split("/")[-1] != "solve":
                self.send_error(404, "only POST /solve exists")
                return
            body = self.rfile.read(int(self.headers.get("Content-Length", "0"))).decode("utf-8")
            try:
                with lock:
                    csv = out / "edited_track.csv"
                    csv.write_text(body)
                    track = ocp.load_track(csv)
                    path = ensure_racing_line(track, out / "edited", step_m, resolve=True)
                    web.build(out, path)
                    reply = path.read_bytes()
            except (ValueError, RuntimeError) as exc:
                msg = f"could not solve the edited track: {exc}".encode()
                self.send_response(400)
                self.send_header("Content-Type", "text/plain; charset=utf-8")
                self.send_header("Content-Length", str(len(msg)))
                self.end_headers()
                self.wfile.write(msg)
                return
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(reply)))
            self.end_headers()
            self.wfile.write(reply)

    return http.server.ThreadingHTTPServer(("127.0.0.1", port), Handler)


CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def screenshot(index: Path, png: Path, chromium: str = "/usr/bin/chromium", at_s: float = 5.0,
               query: str = "?speed=1") -> dict:
    """Open the built page from ``file://`` in headless Chromium, let the self-driving car run until
    simulated time ``at_s`` (s; 5 s puts it on the default circuit's viaduct), save a 1400x900
    screenshot; returns ``window.mphub.state()`` at that time."""
    import tempfile
    try:
        from playwright.sync_api import sync_playwright
    except ModuleNotFoundError:
        raise RuntimeError("--screenshot needs Playwright for Python (pip install playwright)") from None
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(profile, executable_path=chromium, headless=True,
                                                    args=CHROMIUM_ARGS, viewport={"width": 1400, "height": 900})
        try:
            page = ctx.new_page()
            page.goto(index.as_uri() + query)
            page.wait_for_function("window.mphub !== undefined", timeout=30000)
            page.wait_for_function(f"window.mphub.state().t >= {float(at_s)}", timeout=120000, polling=20)
            page.screenshot(path=str(png))
            return page.evaluate("window.mphub.state()")
        finally:
            ctx.close()


def run(args) -> int:
    """Solve the lap if needed, build the demo folder, print the page's address; with ``--serve``
    serve it until interrupted. Returns the exit status (2: the track cannot be read)."""
    import ocp
    from codegen import web

    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    try:
        track = ocp.load_track(args.track)
    except (OSError, ValueError) as exc:
        print(f"mphub demo: cannot read track {args.track!r}: {exc}", file=sys.stderr)
        return 2
    line = ensure_racing_line(track, out, args.step_m, args.resolve)
    index = web.build(out, line)
    _say(f"demo written to {out}\nopen {index.as_uri()}")
    if args.screenshot:
        st = screenshot(index, Path(args.screenshot).resolve(), args.chromium)
        _say(f"screenshot {args.screenshot}: t = {st['t']:.1f} s, {st['fps']:.0f} fps, "
             f"physics {st['physicsMsPerFrame']:.2f} ms/frame")
    if not args.serve:
        return 0
    server = make_server(out, args.port, args.step_m)
    _say(f"serving on http://127.0.0.1:{server.server_address[1]}/index.html (Ctrl-C to stop)")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0
