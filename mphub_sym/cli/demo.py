"""``mphub demo``: solve the lap if needed, build the browser demo, optionally serve it.

* ``mphub demo`` solves the minimum-lap-time problem on the default circuit with the seed car (``--car``: another),
  builds the folder (``--out``, default ``./mphub-demo``) and prints where ``index.html`` is; the
  page opens from ``file://``. A line already solved for the same track, car and step is taken
  from the user cache (``ocp.solver.line_cache``), whatever the output folder; ``--resolve`` solves again.
* ``--track NAME|FILE`` uses another track (a shipped circuit, or the editor's export).
* ``--serve`` also serves the folder on localhost (:mod:`mphub_sym.cli.serve`); when the page's
  track editor saves an edited track, the lap is re-solved and the served demo rebuilt.
* ``--screenshot PNG`` also saves a screenshot of the page (``--chromium``: the browser); the name
  must end in ``.png``, its folder must exist, and an existing file there must be a PNG (an earlier
  screenshot, replaced): any other file, a device, a FIFO or a folder of that name is refused.
  ``--chromium`` without ``--screenshot``, and ``--port`` without ``--serve``, are refused: alone
  they would do nothing.

Every input is checked before any work (the track, the step, the output folder, the port, the
screenshot's path and needs). The demo folder is written as one set (the previous demo's files replaced,
every other file in the folder kept, the same for each ``--serve`` re-solve); a demo built from a
line that did not converge goes to ``OUT/unconverged/`` and the command exits 1; Ctrl-C during the solve writes
nothing and exits 130. A line that did not converge is never stored for reuse.
"""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from .lap import add_step_argument, add_track_arguments, load_track_arg
from .rules import (EXIT_INTERRUPTED, EXIT_NOT_CONVERGED, EXIT_OK, Interrupts, UsageError, lap_progress,
                    output_file, output_folder, port, say, warn)

__all__ = ["add_arguments", "run", "racing_line_for", "write_demo", "screenshot", "CHROMIUM",
           "DEMO_SUMMARY_SCHEMA", "DEMO_KINDS", "demo_files", "publish_demo"]

CHROMIUM = "/usr/bin/chromium"
PORT = 8765
"""The port of ``--serve`` by default."""
DEMO_SUMMARY_SCHEMA = "mphub.demo_summary/1"


def _converged(doc: dict) -> bool:
    """Whether the racing line ``doc`` is a converged solve (by its IPOPT status)."""
    from ocp.formats.racing_line import CONVERGED_STATUSES
    return doc.get("status") in CONVERGED_STATUSES


def add_arguments(parser) -> None:
    """Options of ``mphub demo`` on an ``argparse`` sub-parser."""
    add_track_arguments(parser)
    parser.add_argument("--out", default="mphub-demo", help="output folder (default: ./mphub-demo)")
    add_step_argument(parser, "--step", "--step-m")
    parser.add_argument("--car", default="seed",
                        help="car to drive: seed, tum-racecar or a .toml file (mphub car --show seed)")
    parser.add_argument("--resolve", action="store_true", help="solve the lap even if a matching line exists")
    parser.add_argument("--serve", action="store_true",
                        help="serve the demo on localhost and re-solve when the page saves an edited track")
    parser.add_argument("--port", type=port, default=None,
                        help=f"port for --serve (default {PORT}; 0: any free port)")
    parser.add_argument("--screenshot", metavar="PNG",
                        help="also save a 1400x900 screenshot of the page (headless Chromium via Playwright) "
                             "into a .png file (an existing file there must be a PNG: it is replaced)")
    parser.add_argument("--chromium", default=None, help=f"Chromium for --screenshot (default {CHROMIUM})")
    parser.add_argument("--quiet", action="store_true", help="no per-iteration progress")


def _solve(track, car, step_m: float, should_stop, progress, label: str = "seed"):
    """Solve the lap, in compiled C if a compiler works, else in CasADi's virtual machine."""
    import ocp
    from mphub_sym.c_build import CodegenError
    try:
        return ocp.solve_lap(track, car, step_m=step_m, progress=progress, should_stop=should_stop, car_name=label)
    except CodegenError as exc:
        first = str(exc).splitlines()[0]
        warn(f"cannot compile the lap's functions ({first}); solving in CasADi's virtual machine instead")
        return ocp.solve_lap(track, car, step_m=step_m, progress=progress, should_stop=should_stop,
                             car_name=label, compile=False)


def racing_line_for(track, car, step_m: float, resolve: bool = False, should_stop=None, progress=None,
                    label: str = "seed"):
    """``(doc, result)``: the ``racing_line.json`` document of ``car`` on ``track`` and the
    ``LapResult`` it was solved in now (None when it came from the cache). A converged line is
    stored in the cache for reuse; an unconverged one never is."""
    from mphub_sym.json_data import json_safe
    from ocp.formats.racing_line import racing_line_json
    from ocp.solver import line_cache
    key = line_cache.line_key(track, car, step_m)
    if not resolve:
        doc = line_cache.find(key)
        if doc is not None:
            say(f"racing line for this track and car found in the cache ({line_cache.cache_folder()}; "
                f"--resolve solves again)")
            return doc, None
    say(f"solving the minimum-lap-time problem on '{track.name}' ({label} car, {step_m:g} m intervals)...")
    t0 = time.perf_counter()
    result = _solve(track, car, step_m, should_stop, progress, label)
    doc = json_safe(racing_line_json(result))
    if result.success:
        line_cache.store(key, doc)
    state = "solved" if result.success else f"NOT solved ({result.status})"
    say(f"lap {result.lap_time_s:.3f} s, {state}, {time.perf_counter() - t0:.0f} s")
    return doc, result


def demo_files() -> tuple[str, ...]:
    """Every name a demo may write in its folder (the web app, ``racing_line.csv``,
    ``summary.json``, the ``unconverged/`` sub-folder)."""
    from codegen.web import BUILD_FILES
    return BUILD_FILES + ("racing_line.csv", "summary.json", "unconverged/")


DEMO_KINDS = (DEMO_SUMMARY_SCHEMA, "legacy-demo")


def write_demo(folder: Path, doc: dict, step_m: float) -> Path:
    """Build the demo from the racing line ``doc`` into the (staging) ``folder``: the web app,
    ``racing_line.csv`` and ``summary.json``. Returns the ``index.html`` path."""
    import ocp
    from codegen import web
    from mphub_sym.atomic import atomic_write_text
    index = web.build(folder, doc)
    ocp.RacingLine.from_json(doc).to_csv(folder / "racing_line.csv")
    atomic_write_text(folder / "summary.json", json.dumps({
        "schema": DEMO_SUMMARY_SCHEMA, "converged": _converged(doc), "status": doc.get("status"),
        "lap_time_s": doc.get("lap_time_s"), "track": doc["track"].get("name"), "car": doc.get("car"),
        "step_m": step_m, "viaduct": doc.get("viaduct")}, indent=2))
    return index


def publish_demo(out: Path, doc: dict, step_m: float) -> Path:
    """Write the demo as one set: ``out`` when the line converged, else ``out/unconverged``.
    Returns the published ``index.html``."""
    from mphub_sym.atomic import StagingFolder
    from ocp.output.lap_files import result_target
    target = result_target(out, _converged(doc))
    with StagingFolder(target, kind=DEMO_SUMMARY_SCHEMA, names=demo_files()) as staging:
        write_demo(staging.path, doc, step_m)
        staging.commit()
    return target / "index.html"


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
"""The first eight bytes of every PNG file (ISO/IEC 15948, 5.2)."""


def _is_png(path: Path) -> bool:
    """Whether ``path`` starts with the PNG signature (a picture, e.g. an earlier screenshot, that a
    new one may replace; any other file is the user's)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(PNG_SIGNATURE)) == PNG_SIGNATURE
    except OSError:
        return False


def _check_screenshot(png: str, chromium: str) -> Path:
    """The screenshot's path, or :class:`UsageError`: Playwright missing, no such ``chromium``, or
    ``png`` not a place for a new ``.png`` (:func:`rules.output_file`: a name without ``.png``, a
    folder, what is not a regular file, an existing file that is not a PNG, a missing folder, an
    unwritable one)."""
    try:
        import playwright.sync_api  # noqa: F401  (imported now so that a broken install is found before work)
    except ImportError:
        raise UsageError("--screenshot needs Playwright for Python: install the browser extra, "
                         "pip install -e '.[browser]' (or pip install 'mphub-sym[browser]')") from None
    exe = shutil.which(chromium) or (chromium if Path(chromium).is_file() else None)
    if exe is None:
        raise UsageError(f"--chromium {chromium}: no such program (install Debian's chromium, or name it)")
    return output_file(png, "--screenshot", ".png", _is_png, "a PNG image (no PNG signature)",
                       example="shot", parents=False)


def screenshot(index: Path, png: Path, chromium: str = CHROMIUM, at_s: float = 5.0,
               query: str = "?speed=1") -> dict:
    """Open the built page from ``file://`` in headless Chromium, let the self-driving car run until
    simulated time ``at_s`` (s; 5 s puts it on the default circuit's viaduct), save a 1400x900
    screenshot (atomically); returns ``window.mphub.state()`` at that time."""
    import tempfile

    from playwright.sync_api import sync_playwright

    from mphub_sym.atomic import atomic_write_bytes
    from codegen.web import CHROMIUM_ARGS
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(profile, executable_path=chromium, headless=True,
                                                    args=list(CHROMIUM_ARGS), viewport={"width": 1400, "height": 900})
        try:
            page = ctx.new_page()
            page.goto(index.as_uri() + query)
            page.wait_for_function("window.mphub !== undefined", timeout=30000)
            page.wait_for_function(f"window.mphub.state().t >= {float(at_s)}", timeout=120000, polling=20)
            atomic_write_bytes(png, page.screenshot())
            return page.evaluate("window.mphub.state()")
        finally:
            ctx.close()


def _server_solver(out: Path, step_m: float, quiet: bool, car, label: str):
    """The re-solve of an edited track for ``DemoServer``: ``(text, should_stop) -> (doc, None)`` or
    ``(None, (http status, message))``; a converged line rebuilds the served folder."""
    import ocp
    from mphub_sym.atomic import ResultFolderError
    from ocp.formats.track import load_track_file

    def solve(text: str, should_stop):
        try:
            track = load_track_file("edited track", text=text, name="edited")
            ocp.check_lap_inputs(track, car, step_m)
        except ValueError as exc:
            return None, (400, f"could not read the edited track: {exc}")
        doc, result = racing_line_for(track, car, step_m, should_stop=should_stop, progress=lap_progress(quiet, 25),
                                      label=label)
        if result is not None and result.stopped:
            return None, (503, "the solve was stopped (its client left or it ran out of time); the demo keeps its line")
        if not _converged(doc):
            return None, (422, f"the lap on the edited track did not converge ({doc.get('status')}); "
                               f"the served demo keeps its line")
        try:
            publish_demo(out, doc, step_m)
        except (ResultFolderError, OSError) as exc:
            first = exc.strerror if isinstance(exc, OSError) and exc.strerror else "a file there is in the way"
            return None, (409, f"the new demo could not be written into its folder ({first}); the served demo "
                               f"keeps its line")
        return doc, None

    return solve


def _check_companions(args) -> None:
    """An option that only sets how another one works is refused without it (as ``mphub lap``
    refuses ``--kinds`` without ``--sensitivities``): it would do nothing."""
    if args.chromium is not None and args.screenshot is None:
        raise UsageError(f"--chromium {args.chromium} names the browser of the screenshot: it needs --screenshot")
    if args.port is not None and not args.serve:
        raise UsageError(f"--port {args.port} is the port of the server: it needs --serve")


def run(args) -> int:
    """Solve the lap if needed, build the demo folder, print the page's address; with ``--serve``
    serve it until interrupted. Exit status: see the module docstring."""
    _check_companions(args)
    out = output_folder(args.out, kinds=DEMO_KINDS, names=demo_files())
    track = load_track_arg(args)
    import ocp
    from .lap import load_car_arg
    car, label, _source = load_car_arg(args.car)
    try:
        ocp.check_lap_inputs(track, car, args.step)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    chromium = CHROMIUM if args.chromium is None else args.chromium
    png = _check_screenshot(args.screenshot, chromium) if args.screenshot is not None else None
    if png is not None and png.parent in (out, out / "unconverged") and png.name in demo_files():
        raise UsageError(f"--screenshot {args.screenshot} would overwrite the demo's own {png.name}; name another file")
    server = None
    if args.serve:
        from .serve import bind_server
        server = bind_server(out, PORT if args.port is None else args.port,
                             _server_solver(out, args.step, args.quiet, car, label))
    try:
        with Interrupts("demo", "stopping the solve; nothing will be written") as stop:
            doc, result = racing_line_for(track, car, args.step, args.resolve, should_stop=stop,
                                          progress=lap_progress(args.quiet, 25), label=label)
            stop.check()
            if result is not None and result.stopped:
                warn("mphub demo: interrupted during the solve; nothing was written (earlier results are unchanged)")
                return EXIT_INTERRUPTED
            index = publish_demo(out, doc, args.step)
        converged = index.parent == out
        if doc.get("viaduct") is None:
            say(f"note: the {track.length:.0f} m lap is too short for the 120 m viaduct; the demo runs without it")
        say(f"demo written to {index.parent}\nopen {index.as_uri()}")
        if not converged:
            warn(f"mphub demo: the racing line did not converge ({doc.get('status')}); the demo in "
                 f"{index.parent} drives its best iterate")
        if png is not None:
            st = screenshot(index, png, chromium)
            say(f"screenshot {png}: t = {st['t']:.1f} s, {st['fps']:.0f} fps, "
                f"physics {st['physicsMsPerFrame']:.2f} ms/frame")
        if server is None:
            return EXIT_OK if converged else EXIT_NOT_CONVERGED
        if not converged:
            server.folder = index.parent
        say(f"serving on {server.url()} (Ctrl-C to stop)")
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            say("stopped serving")
        return EXIT_OK if converged else EXIT_NOT_CONVERGED
    finally:
        if server is not None:
            server.server_close()
