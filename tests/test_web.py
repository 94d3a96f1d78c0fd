"""The browser demo (codegen.web) in headless Chromium, opened from file:// with no server, and its
simulation core (sim.js) in node.

Debian's Chromium is launched by Playwright for Python (Playwright's own browser download does not
work here); the keys are real key presses (Playwright's keyboard, trusted events). The racing line
is ``tests/data/racing_line_default.json``, written by ``mphub demo`` (the lap-time optimiser on the
default circuit with the seed car; regenerate it with ``mphub demo --out DIR`` and copy
``DIR/lap/racing_line.json``). Timing and frame-rate checks are ``perf`` tests (not in the default
suite; ``benchmarks/bench_demo.py`` reports the same figures).
"""
from __future__ import annotations

import json
import math
import re
import shutil
import statistics
import subprocess
from pathlib import Path

import numpy as np
import pytest
from playwright import sync_api as playwright_sync
from ulp import ROLLOUT_ULP, SLOPPY_MATH_JS, STEP_ULP, assert_within_ulp

import ocp
from codegen import web

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARGS = list(web.CHROMIUM_ARGS)
LINE = Path(__file__).parent / "data" / "racing_line_default.json"
VIEWPORT = {"width": 1400, "height": 900}
KMH = 1 / 3.6


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demo")
    index = web.build(out, LINE)
    assert index == out / "index.html"
    return out


@pytest.fixture(scope="module")
def exported_csv(tmp_path_factory) -> Path:
    """The default circuit as the page's track editor exports it (the optimiser's track, every point,
    as CSV): on a demo built from it alone the car starts a hair behind the start line."""
    line = json.loads(LINE.read_text())
    tr = line["track"]
    path = tmp_path_factory.mktemp("exported") / "track.csv"
    rows = zip(tr["x_m"], tr["y_m"], tr["w_tr_right_m"], tr["w_tr_left_m"])
    path.write_text("# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "".join(f"{a:.3f},{b:.3f},{c:.3f},{d:.3f}\n" for a, b, c, d in rows))
    return path


@pytest.fixture(scope="module")
def stale_site(tmp_path_factory, exported_csv) -> Path:
    """A demo built from a track CSV only (no solved line: the centre-line fallback)."""
    out = tmp_path_factory.mktemp("stale-demo")
    web.build(out, None, track_csv=exported_csv)
    return out


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    with playwright_sync.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=CHROMIUM, headless=True,
            args=ARGS, viewport=VIEWPORT, accept_downloads=True)
        yield ctx
        ctx.close()


class Page:
    """A page of the demo with its console errors and failed requests recorded."""

    def __init__(self, ctx, site: Path, query: str = "", viewport: dict | None = None, init_script: str = ""):
        self.problems = []
        self.page = ctx.new_page()
        if init_script:
            self.page.add_init_script(init_script)
        if viewport:
            self.page.set_viewport_size(viewport)
        self.page.on("console", lambda m: m.type in ("error", "warning") and self.problems.append(f"{m.type}: {m.text}"))
        self.page.on("pageerror", lambda e: self.problems.append(f"pageerror: {e}"))
        self.page.on("requestfailed", lambda r: self.problems.append(f"requestfailed: {r.url}"))
        self.page.goto((site / "index.html").as_uri() + query)
        started = "" if "stepped=1" in query else " && window.mphub.state().steps > 0"
        self.page.wait_for_function("window.mphub !== undefined" + started, timeout=30000)
        self.kb = self.page.keyboard

    def state(self) -> dict:
        return self.page.evaluate("window.mphub.state()")

    def wait(self, js: str, timeout_s: float, polling="raf"):
        """Wait until the JS expression ``js`` holds (checked every animation frame by default)."""
        self.page.wait_for_function(js, timeout=timeout_s * 1000, polling=polling)

    def wait_sim(self, t_s: float, timeout_s: float = 60):
        """Wait until the simulation's clock reaches ``t_s``."""
        self.wait(f"window.mphub.state().t >= {t_s!r}", timeout_s)

    def run(self, seconds: float, timeout_s: float = 30) -> dict:
        """A page opened with ``?stepped=1``: let the simulation run ``seconds`` (simulated) and
        wait until it has; returns the state then."""
        return self.page.evaluate(f"window.mphub.run({seconds!r})")

    def close(self):
        self.page.close()

    def __enter__(self) -> "Page":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def take_over_and_reset(p: Page) -> None:
    """A drive key takes over from the self-driving car; R puts it at the start, at rest."""
    p.kb.press("ArrowDown")
    p.wait("!window.mphub.state().auto", 5)
    p.kb.press("r")
    p.wait("window.mphub.state().t === 0 && window.mphub.state().vx === 0", 5)


def accelerate_to(p: Page, v_mps: float) -> dict:
    """(``?stepped=1``) Hold the throttle key and shift up with C near the limiter, deciding every
    0.05 s of simulated time (key presses only), until the car reaches ``v_mps``; keeps the
    throttle held. Returns the state then."""
    p.kb.down("ArrowUp")
    for _ in range(2000):
        st = p.run(0.05)
        if st["vx"] >= v_mps:
            return st
        if st["rpm"] > 7300 and st["gear"] < 6:
            p.kb.press("c")
    raise AssertionError(f"the car did not reach {v_mps} m/s: {st}")


def run_sim_js(site: Path, body: str, tmp_path: Path) -> dict:
    """Run ``body`` in node with the built site's physics.js, data.js, racing_line.js and sim.js
    loaded (globals as on the page); ``body`` ends with ``out(value)``."""
    node = shutil.which("node")
    assert node, "node is needed for this test"
    script = tmp_path / "sim_test.js"
    script.write_text(
        "const fs = require('fs'), vm = require('vm');\n"
        "globalThis.window = globalThis;\n"
        f"for (const f of ['physics.js', 'data.js', 'racing_line.js', 'sim.js']) vm.runInThisContext(fs.readFileSync({json.dumps(str(site))} + '/' + f, 'utf8'));\n"
        "const S = MphubSim;\n"
        "function out(v) { process.stdout.write(JSON.stringify(v)); }\n" + body)
    res = subprocess.run([node, str(script)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def car_step_reference(log: list, site_data: dict) -> tuple[np.ndarray, np.ndarray]:
    """Re-run every logged step through CasADi's ``car_step`` (registry) with the parameters the
    page used (tarmac or grass); returns the page's next states and CasADi's (one row a step)."""
    from mphub_sym import registry
    step = registry.car_step()
    ref = []
    for e in log:
        p = site_data["car_params"] if e["tarmac"] else site_data["grass_params"]
        ref.append(np.array(step(np.array(e["x"]), np.array(e["u"]), np.array(p, dtype=float))).ravel())
    return np.array([e["xNext"] for e in log], dtype=float), np.array(ref)


def data_js(site: Path) -> dict:
    """The fields of the built site's data.js (``window.MPHUB_DATA``) as Python values."""
    text = (site / "data.js").read_text()
    body = text[text.index("{"): text.rindex("}") + 1]
    body = re.sub(r"^  (\w+):", r'  "\1":', body, flags=re.M).replace("Infinity", "1e999")
    return json.loads(body)


# ----------------------------------------------------------------------------- page and crosscheck

def test_page_loads_from_file_url_with_no_errors_and_crosscheck_matches_casadi(browser, site):
    html = (site / "index.html").read_text()
    assert 'type="module"' not in html, "file:// pages cannot load ES modules"
    for name in ("physics.js", "data.js", "racing_line.js", "crosscheck.js", "sim.js", "flow.js", "app.js",
                 "racing_line.json", "physics.mjs"):
        assert (site / name).is_file(), name
    with Page(browser, site) as p:
        check = p.page.evaluate("window.mphub.crosscheck")
        assert check["pass"], check
        assert check["tolerance"] == web.crosscheck.CROSSCHECK_TOL and check["maxError"] <= check["tolerance"]
        assert check["carSteps"] == 5000 and check["coupledSteps"] >= 1000
        st = p.state()
        assert st["auto"] and not st["lineStale"]
        assert st["optimalLap"] == pytest.approx(json.loads(LINE.read_text())["lap_time_s"])
        for key in ("t", "x", "y", "psi", "vx", "vy", "r", "lap", "lapTimes", "optimalLap", "auto", "onBridge",
                    "daf", "fps", "physicsMsPerFrame", "beta", "assist", "gearLimited"):
            assert key in st, key
        assert st["assist"] is True                                       # on by default
        assert st["beta"] == pytest.approx(math.atan2(st["vy"], st["vx"]), abs=1e-12)
        p.wait("document.querySelector('#world img') !== null", 20)       # the cached track layer
        flow = p.page.evaluate("window.mphub.flowStats()")                # the aero panel (flow.js)
        assert {"nx", "ny", "msPerStep", "maxDivergence", "velocityScale"} <= set(flow)
        drag, down = (float(p.page.inner_text(s)) for s in ("#aero-drag", "#aero-down"))
        assert drag > 0 and down > 0                                       # car_diagnostics readouts
        assert p.problems == []


def test_page_has_a_title_and_a_one_screen_help_on_the_question_mark_key(browser, site):
    with Page(browser, site, viewport={"width": 1024, "height": 640}) as p:
        assert "mphub" in p.page.title()
        assert "mphub" in p.page.inner_text("#laps .title")
        assert not p.state()["help"]
        p.kb.press("Shift+Slash")                                          # "?"
        p.wait("window.mphub.state().help", 5)
        box = p.page.evaluate("(() => { const e = document.getElementById('help'), r = e.getBoundingClientRect();"
                              " return {l: r.left, t: r.top, r: r.right, b: r.bottom, sh: e.scrollHeight, ch: e.clientHeight}; })()")
        assert box["l"] >= 0 and box["t"] >= 0 and box["r"] <= 1024 and box["b"] <= 640, box
        assert box["sh"] <= box["ch"] + 1, "the help needs scrolling at 1024 x 640"
        text = p.page.inner_text("#help")
        for words in ("assist", "downshift", "optimiser", "start line"):
            assert words in text, words
        p.kb.press("Escape")
        p.wait("!window.mphub.state().help", 5)
        assert p.problems == []


# ----------------------------------------------------------------------------- self-driving laps

def test_self_driving_two_laps_on_track_within_2_percent_of_optimiser_with_viaduct_daf_above_1(browser, site):
    with Page(browser, site, "?speed=16") as p:
        st = p.state()
        opt = st["optimalLap"]
        assert st["lap"] == 0
        p.wait("window.mphub.state().lapTimes.length >= 2", timeout_s=2 * opt / 16 * 3 + 20, polling=200)
        st, note = p.page.evaluate("[window.mphub.state(), document.getElementById('lap-note').textContent]")
        assert st["auto"]
        assert st["lap"] == len(st["lapTimes"])                            # one count per completed lap
        assert st["lapsOnTrack"][:2] == [True, True], st["lapsOnTrack"]
        for lap in st["lapTimes"][:2]:
            assert abs(lap - opt) / opt <= 0.02, (lap, opt)
        assert len(st["dafPeaks"]) >= 2
        assert min(st["dafPeaks"][:2]) > 1.0, st["dafPeaks"]
        assert st["events"] == 0, "the car touched a barrier"
        # what the two lap numbers mean: the optimiser's grid and margin, and how far the lap strayed
        assert "3.00 m grid" in note and "1.0 m inside the edges" in note, note
        limits = st["lapLimits"][-1]
        assert f"up to {max(0.0, limits['beyondMarginM']):.2f} m past that margin" in note, (note, limits)
        assert p.problems == []


def test_viaduct_daf_of_sim_js_is_casadis_viaduct_outputs_on_the_same_inputs(site, tmp_path):
    """sim.js driving itself across the viaduct (node): the DAF it records on a span (every fifth step)
    is the generated ``viaduct_outputs`` (mphub_sym.registry), equal to CasADi's on the same state, viaduct
    state and parameters, and above 1 somewhere on the crossing."""
    from mphub_sym.registry import viaduct_outputs
    data = data_js(site)
    out = run_sim_js(site, r"""
const sim = new S.Sim(window.mphubPhysics, MPHUB_DATA, MPHUB_RACING_LINE, {});
const rows = [];
for (let k = 0; k < 60000 && rows.length < 150; k++) {
  sim.step();
  if (sim.onBridge && sim.steps % 5 === 0) rows.push({x: Array.from(sim.x), s: sim.sBridge, z: Array.from(sim.z),
                                                       tarmac: sim.pGrassIf() === sim.pCar, daf: sim.daf});
}
out(rows);
""", tmp_path)
    assert len(out) == 150
    f, pb = viaduct_outputs(), np.array(data["bridge_params"], dtype=float)
    for row in out:
        p = np.array(data["car_params"] if row["tarmac"] else data["grass_params"], dtype=float)
        ref = float(f(np.array(row["x"]), row["s"], np.array(row["z"]), p, pb)[1])
        assert row["daf"] == pytest.approx(ref, rel=1e-12, abs=1e-15), row
    assert max(row["daf"] for row in out) > 1.0


def test_lap_counter_is_0_after_reset_and_counts_one_per_completed_lap_on_default_and_exported_track(browser, site, stale_site):
    for demo in (site, stale_site):
        with Page(browser, demo, "?speed=16") as p:
            assert p.state()["lap"] == 0
            p.wait("window.mphub.state().lapRunning", 10)                 # crossed the start line
            st = p.state()
            assert st["lap"] == 0 and st["lapTimes"] == [], st["lap"]
            p.wait("window.mphub.state().lapTimes.length >= 1", 60, polling=100)
            st = p.state()
            assert st["lap"] == 1 and len(st["lapTimes"]) == 1 and st["lapTimes"][0] > 50, (st["lap"], st["lapTimes"])
            t_before = p.state()["t"]
            p.kb.press("r")
            p.wait(f"window.mphub.state().t < {t_before}", 5)
            st = p.state()
            assert st["lap"] == 0 and st["lapTimes"] == []
            p.wait("document.getElementById('lap-n').textContent === '0'", 2)   # the next HUD frame
            assert p.problems == []


def test_short_track_without_a_viaduct_runs_counts_laps_and_says_it_has_none(browser, tmp_path):
    """A 200 m oval (two 40 m straights, 19 m radii) is too short for the 120 m viaduct
    (``viaduct: null``): the page runs, says so in the bridge panel, never puts the car on a
    viaduct, and counts its laps."""
    pts = [(x, -19.0) for x in np.arange(-20.0, 20.0, 2.0)]
    pts += [(20 + 19 * math.sin(a), -19 * math.cos(a)) for a in np.linspace(0, math.pi, 30, endpoint=False)]
    pts += [(x, 19.0) for x in np.arange(20.0, -20.0, -2.0)]
    pts += [(-20 - 19 * math.sin(a), 19 * math.cos(a)) for a in np.linspace(0, math.pi, 30, endpoint=False)]
    csv = tmp_path / "oval.csv"
    csv.write_text("".join(f"{x:.4f},{y:.4f},5.0,5.0\n" for x, y in pts))
    demo = tmp_path / "short"
    web.build(demo, None, track_csv=csv)
    assert json.loads((demo / "racing_line.json").read_text())["viaduct"] is None
    with Page(browser, demo, "?speed=16") as p:
        p.wait("window.mphub.state().lapTimes.length >= 1", 60, polling=100)
        st = p.state()
        assert st["lap"] == 1 and not st["onBridge"] and st["dafPeaks"] == []
        assert "none on this track" in p.page.inner_text("#bridge-title")
        assert p.problems == []


def test_lap_rule_counts_a_forward_crossing_after_most_of_the_lap_only(site, tmp_path):
    """sim.js lap bookkeeping fed with arc lengths: the car placed 0.1 mm behind the line (as a demo
    built from an exported track put it) crosses at once; that starts the timed lap but counts
    nothing. A lap counts only after 90 % of the lap, a backward crossing neither counts nor
    uncounts, and a short cut across the line restarts the timed lap."""
    out = run_sim_js(site, r"""
const sim = new S.Sim(window.mphubPhysics, MPHUB_DATA, MPHUB_RACING_LINE, {});
const L = sim.track.length, dt = sim.dt, laps = [];
function feed(s) { sim.t += dt; sim.lapTiming(((s % L) + L) % L); laps.push(sim.lap); }
sim.lap = 0; sim.lapTimes = []; sim.lapStart = null; sim.prevS = L - 1e-4; sim.lapDist = 0;
feed(L + 0.05);                                     // crossed the line: timed lap starts
const afterFirstCrossing = {lap: sim.lap, running: sim.lapStart !== null};
for (let s = 0.05; s < L - 1; s += 5) feed(s);       // most of the lap
feed(L + 0.5);                                      // crossing: one lap
const afterOneLap = {lap: sim.lap, times: sim.lapTimes.length};
feed(L - 2); feed(L + 0.2);                          // backwards over the line and forwards again
const afterBackAndForth = sim.lap;
for (let s = 0.2; s < 0.5 * L; s += 5) feed(s);      // half a lap, then a jump back over the line
feed(L - 1); feed(L + 0.3);
out({afterFirstCrossing, afterOneLap, afterBackAndForth, afterCut: sim.lap, maxLap: Math.max(...laps)});
""", tmp_path)
    assert out["afterFirstCrossing"] == {"lap": 0, "running": True}
    assert out["afterOneLap"] == {"lap": 1, "times": 1}
    assert out["afterBackAndForth"] == 1
    assert out["afterCut"] == 1
    assert out["maxLap"] == 1


def test_custom_track_starting_mid_corner_puts_the_car_on_a_straight(tmp_path):
    """A CSV whose first point lies in a corner: the reset puts the car where the track is straight
    (|curvature| < 1/200 m from 10 m behind to 60 m ahead of it), with the lap counter at 0."""
    line = json.loads(LINE.read_text())
    tr = line["track"]
    kappa = np.asarray(line["line"]["kappa_radpm"])
    k0 = int(np.argmax(np.abs(kappa)))                                # the tightest corner
    rows = list(zip(tr["x_m"], tr["y_m"], tr["w_tr_right_m"], tr["w_tr_left_m"]))
    rows = rows[k0:] + rows[:k0]
    csv = tmp_path / "corner_start.csv"
    csv.write_text("".join(f"{a:.4f},{b:.4f},{c:.4f},{d:.4f}\n" for a, b, c, d in rows))
    demo = tmp_path / "demo"
    web.build(demo, None, track_csv=csv)
    out = run_sim_js(demo, r"""
const sim = new S.Sim(window.mphubPhysics, MPHUB_DATA, MPHUB_RACING_LINE, {stale: true});
sim.reset('manual');
const tr = sim.track, c = tr.centre, s0 = sim.proj.s;
let worst = 0;
for (let s = s0 - 10; s <= s0 + 60; s += 0.5) { const q = c.locate(s); worst = Math.max(worst, Math.abs(tr.kappa[q.i])); }
out({s0, worst, kappaAtFirstPoint: Math.abs(tr.kappa[0]), lap: sim.lap});
""", tmp_path)
    assert out["kappaAtFirstPoint"] > 1 / 100                         # the CSV starts in a corner
    assert out["worst"] < 1 / 200, out
    assert out["lap"] == 0


# ----------------------------------------------------------------------------- driving by keyboard

def test_tap_at_40_mps_recovers_with_the_assist_and_follows_car_step_without_it(browser, site):
    """From a reset on the main straight: accelerate to 40 m/s, tap left for 0.15 s, release every
    key. With the assist on, 3 s later |side-slip| < 0.2 rad and |yaw rate| < 0.3 rad/s; every
    step of both runs is CasADi's car_step of the logged state and input to ``STEP_ULP`` ulp of
    each state's magnitude over the run (the assist only chose u[0]; JS's Math is not correctly
    rounded, so bits are not promised); with the assist off the applied steer is the driver's own,
    step by step."""
    data = data_js(site)
    with Page(browser, site, "?stepped=1&speed=4") as p:
        for assist in (True, False):
            take_over_and_reset(p)
            if p.state()["assist"] != assist:
                p.kb.press("h")
                p.wait(f"window.mphub.state().assist === {json.dumps(assist)}", 5)
            p.page.evaluate("window.mphub.sim.startLog(8000)")
            accelerate_to(p, 40.0)
            p.kb.up("ArrowUp")
            p.kb.down("ArrowLeft")
            p.run(0.15)
            p.kb.up("ArrowLeft")
            st = p.run(3.0)
            log = p.page.evaluate("window.mphub.sim.stopLog()")
            pressed = sum(e["steerKey"] == 1 for e in log) * 0.004
            assert pressed == pytest.approx(0.15, abs=0.0041), "the tap's length in simulated time"
            assert all(e["assist"] is assist for e in log)
            assert all(e["u"][1] <= 0 for e in log[-780:]), "a pedal stayed on after the tap"
            if assist:
                assert abs(st["beta"]) < 0.2 and abs(st["r"]) < 0.3, (st["beta"], st["r"])
                assert st["onTrack"] and st["vx"] > 25
                assert max(abs(e["u"][0] - e["steerDriver"]) for e in log) > 1e-3   # the hands acted
            else:
                assert all(e["u"][0] == e["steerDriver"] for e in log)
            got, ref = car_step_reference(log, data)
            assert len(got) > 2000
            assert_within_ulp(got, ref, STEP_ULP, f"page vs car_step, assist {assist}")
        assert p.problems == []


def self_driving_log(p: Page, seconds: float) -> list:
    """(``?stepped=1``) The page's log of ``seconds`` of self-driving from the start."""
    p.page.evaluate("window.mphub.sim.startLog(8000)")
    p.run(seconds)
    return p.page.evaluate("window.mphub.sim.stopLog()")


def test_records_whether_this_chromium_steps_car_step_bit_for_bit(browser, site, record_bit_identity):
    """Not a requirement: whether this machine's Chromium gives CasADi's bits for 8 s of self-driven
    steps (bit-identical on Chromium 156; Chromium 150 differs by an ulp in some steps) is
    recorded in the test report. What is required is the tolerance, ``STEP_ULP``."""
    data = data_js(site)
    with Page(browser, site, "?stepped=1") as p:
        version = browser.browser.version if browser.browser else p.page.evaluate("navigator.userAgent")
        got, ref = car_step_reference(self_driving_log(p, 8.0), data)
        assert len(got) >= 1900 and p.problems == []
    record_bit_identity(f"Chromium {version} page vs CasADi car_step, {len(got)} steps", got, ref)
    assert_within_ulp(got, ref, STEP_ULP, "page vs car_step")


def test_page_on_an_engine_with_math_one_ulp_off_passes_its_crosscheck_and_follows_car_step(browser, site):
    """The same page with every transcendental Math result moved an ulp (tests/ulp.py, an engine
    that is not correctly rounded): it is no longer bit-identical, and yet its own crosscheck (5,000
    closed-loop steps) passes and every self-driven step is car_step's to ``STEP_ULP`` ulp."""
    data = data_js(site)
    with Page(browser, site, "?stepped=1", init_script=SLOPPY_MATH_JS) as p:
        check = p.page.evaluate("window.mphub.crosscheck")
        got, ref = car_step_reference(self_driving_log(p, 8.0), data)
        assert p.problems == []
    assert check["pass"] and 0 < check["maxError"] <= check["tolerance"], check
    assert not np.array_equal(got, ref), "the sloppy Math did not take effect"
    assert_within_ulp(got, ref, STEP_ULP, "page with Math one ulp off vs car_step")


def test_steer_limit_is_the_steady_cornering_steer_at_90_percent_of_the_front_peak_slip():
    """Reference written out for the seed car at 40 m/s (B = 10, C = 1.9, E = 0.97 both axles,
    mu = 1.3 with 10 % load sensitivity at Fz0 = 3188.25 N, a = b = 1.35 m, m = 1300 kg, 1/2 rho Cl A
    = 1.1025 kg/m, 45 % of the downforce in front): peak slip x* - E (x* - atan x*) = tan(pi/(2C)),
    alpha* = x*/B = 0.180194 rad; u* = MF(0.9 alpha*) = 0.999004; downforce 1764 N; wheel loads
    3585.15 N front, 3673.35 N rear; D = 2 mu_eff(Fz) Fz = 9205.35 / 9405.39 N per axle; the front
    saturates first: a_lat = u* D_f L / (m b) = 14.1480 m/s^2; alpha_f = 0.9 alpha* = 0.162175,
    alpha_r (rear utilisation u* D_f / D_r) = 0.116183 rad; delta = L a_lat / v^2 + alpha_f - alpha_r
    = 0.0698664 rad (4.003 deg)."""
    from scipy.optimize import brentq
    from mphub_sym import seed_car
    B, C, E = 10.0, 1.9, 0.97
    shape = lambda a: math.sin(C * math.atan(B * a - E * (B * a - math.atan(B * a))))
    a_peak = brentq(lambda x: x - E * (x - math.atan(x)) - math.tan(math.pi / (2 * C)), 0, 10, xtol=1e-15) / B
    u_star = shape(0.9 * a_peak)
    down = 0.5 * 1.225 * 1.0 * 1.8 * 40.0 ** 2
    fz_f, fz_r = (1300 * 9.81 / 2 + 0.45 * down) / 2, (1300 * 9.81 / 2 + 0.55 * down) / 2
    D = lambda fz: 2 * 1.3 * (1 - 0.1 * (fz / 3188.25 - 1)) * fz
    a_lat = u_star * D(fz_f) * 2.7 / (1300 * 1.35)
    alpha_r = brentq(lambda a: shape(a) - u_star * D(fz_f) / D(fz_r), 0, a_peak, xtol=1e-15)
    delta = 2.7 * a_lat / 40.0 ** 2 + 0.9 * a_peak - alpha_r
    assert (a_peak, down, a_lat, delta) == pytest.approx((0.180194, 1764.0, 14.1480, 0.0698664), rel=2e-5)
    table = web.steer_limit_table(seed_car(), v_mps=[10.0, 40.0, 80.0])
    assert table["delta_rad"][1] == pytest.approx(delta, rel=1e-9)
    assert table["a_lat_mps2"][1] == pytest.approx(D(fz_f) * 2.7 / (1300 * 1.35), rel=1e-12)
    assert table["delta_rad"][0] > table["delta_rad"][1]              # more steer at low speed
    assert seed_car().delta_max == pytest.approx(max(web.steer_limit_table(seed_car(), v_mps=[1.0])["delta_rad"]))


def test_keyboard_steer_turns_at_the_limit_over_its_lock_time_and_returns_to_centre(site, tmp_path):
    """sim.js with the steer key held at 40 m/s (assist off): the wheel moves limit / 0.35 s per
    second, stops at the page's limit for the speed (data.js table), and returns to the centre at
    limit / 0.2 s per second when the key is released."""
    data = data_js(site)
    out = run_sim_js(site, r"""
const sim = new S.Sim(window.mphubPhysics, MPHUB_DATA, MPHUB_RACING_LINE, {assist: false});
sim.reset('manual'); sim.x[3] = 40; sim.input.steer = 1;
const lim = sim.steerLimit(40), first = [];
for (let k = 0; k < 3; k++) { sim.x[3] = 40; sim.x[4] = 0; sim.x[5] = 0; sim.manualInput(); first.push(sim.u[0]); }
for (let k = 0; k < 200; k++) { sim.x[3] = 40; sim.manualInput(); }
const held = sim.u[0];
sim.input.steer = 0; sim.manualInput();
const back = held - sim.u[0];
let steps = 1; while (sim.steerDriver > 0 && steps < 1000) { sim.x[3] = 40; sim.manualInput(); steps++; }
out({lim, first, held, back, steps, dt: sim.dt});
""", tmp_path)
    table = data["steer_limit"]
    lim = float(np.interp(40.0, table["v_mps"], table["delta_rad"]))
    assert out["lim"] == pytest.approx(lim, rel=1e-12)
    assert out["first"] == pytest.approx([k * lim / 0.35 * 0.004 for k in (1, 2, 3)], rel=1e-9)
    assert out["held"] == pytest.approx(lim, rel=1e-12)
    assert out["back"] == pytest.approx(lim / 0.2 * 0.004, rel=1e-9)
    assert abs(out["steps"] * 0.004 - 0.2) <= 0.004 + 1e-12, out["steps"]    # back at the centre in 0.2 s


def test_keyboard_driven_lap_of_the_default_circuit_completes_on_track_with_the_assist(browser, site):
    """A scripted driver with keys only: it reads the racing line's geometry and curvature (no
    physics) and what a driver sees and feels of the car (position, heading, speed, yaw rate from
    window.mphub.state()); it steers towards a point ahead on the line, keeping the path's curvature
    near the one that reaches it, and holds the speed below sqrt(8 m/s^2 / |curvature|) with
    braking room of 3.5 m/s^2. It decides every 0.08 s of simulated time (``?stepped=1``), so its
    reaction time does not depend on the machine's frame rate."""
    line = json.loads(LINE.read_text())["line"]
    X, Y, K = (np.asarray(line[k]) for k in ("x_m", "y_m", "kappa_radpm"))
    n = X.size
    ds = np.hypot(np.roll(X, -1) - X, np.roll(Y, -1) - Y)
    v_target = np.minimum(70.0, np.sqrt(8.0 / np.maximum(np.abs(K), 1e-6)))
    for _ in range(2):                                               # braking room, twice around
        for k in range(2 * n, 0, -1):
            i, h = k % n, (k - 1) % n
            v_target[h] = min(v_target[h], math.sqrt(v_target[i] ** 2 + 2 * 3.5 * ds[h]))
    with Page(browser, site, "?stepped=1&speed=4") as p:
        take_over_and_reset(p)
        assert p.state()["assist"]
        held = {"ArrowLeft": False, "ArrowRight": False, "ArrowUp": False, "ArrowDown": False}

        def hold(key, on):
            if held[key] != on:
                (p.kb.down if on else p.kb.up)(key)
                held[key] = on

        hint, shifted_at = 0, -1.0
        while True:
            st = p.run(0.08)
            if st["lapTimes"] or st["t"] > 150:
                break
            x, y, psi, r = st["x"], st["y"], st["psi"], st["r"]
            v = math.hypot(st["vx"], st["vy"])
            window = (hint + np.arange(-30, 31)) % n
            hint = int(window[np.argmin((X[window] - x) ** 2 + (Y[window] - y) ** 2)])
            look, j, d = max(8.0, 0.6 * v), hint, 0.0
            while d < look:
                d += ds[j]
                j = (j + 1) % n
            e = math.atan2(Y[j] - y, X[j] - x) - psi
            e = math.atan2(math.sin(e), math.cos(e))
            err = (2 * math.sin(e) / look - r / max(v, 1.0)) * look
            hold("ArrowLeft", err > 0.01)
            hold("ArrowRight", err < -0.01)
            hold("ArrowUp", v < v_target[hint] - 0.5)
            hold("ArrowDown", v > v_target[hint] + 1.5)
            if st["t"] - shifted_at > 0.3:
                if st["rpm"] > 7400 and st["gear"] < 6:
                    p.kb.press("c")
                    shifted_at = st["t"]
                elif st["rpm"] < 4000 and st["gear"] > 1:
                    p.kb.press("v")
                    shifted_at = st["t"]
        for key in held:
            hold(key, False)
        st = p.state()
        assert st["lap"] == 1 and len(st["lapTimes"]) == 1, (st["t"], st["lapTimes"])
        assert st["lapsOnTrack"] == [True], "the keyboard lap left the track"
        assert st["events"] == 0, "the car touched a barrier"
        assert 60.1 < st["lapTimes"][0] < 90, st["lapTimes"]
        assert p.problems == []


def test_downshift_at_161_kmh_from_third_is_refused_and_the_rpm_never_exceeds_the_limiter(browser, site):
    """Third gear, throttle held, V pressed at 161 km/h: second would turn the engine at
    8000 rpm x v / 38 m/s = 9,415 rpm; the downshift is refused with a cue, and the rpm stayed at or
    below the limiter all the way (the limiter held it in first for 0.5 s)."""
    with Page(browser, site, "?stepped=1&speed=4") as p:
        take_over_and_reset(p)
        p.kb.down("ArrowUp")
        for _ in range(400):                                         # first gear into the limiter
            if p.run(0.05)["rpm"] > 7900:
                break
        p.run(0.5)
        st = accelerate_to(p, 161 * KMH)
        assert st["gear"] == 3 and 161 <= st["vx"] * 3.6 < 162, st
        p.kb.press("v")
        p.wait("window.mphub.state().gearRefusals === 1 && document.getElementById('gear-cue').textContent !== ''", 5)
        st, cue = p.page.evaluate("[window.mphub.state(), [document.getElementById('gear-box').className,"
                                  " document.getElementById('gear-cue').textContent]]")
        p.kb.up("ArrowUp")
        assert st["gear"] == 3 and st["gearLimited"], st
        assert "refused" in cue[0], cue                              # the gear display flashes
        rpm_second = float(re.search(r"downshift refused: (\d+) rpm in 2", cue[1]).group(1))
        assert rpm_second == pytest.approx(8000 * st["vx"] / 38, abs=1), (cue, st)
        assert 7900 < st["rpmPeak"] <= 8000.0, st["rpmPeak"]
        assert p.problems == []


def test_gearbox_limiter_engine_braking_and_refused_shifts_in_the_driver_layer(site, tmp_path):
    """sim.js: full throttle held in first for 10 s never passes 8,000 rpm (the limiter fades the
    throttle over its last 150 rpm); off the throttle in third at 30 m/s the input is the documented
    engine braking thr = -0.15 (rpm - 1000) / 7000 with rpm = 8000 v / 52; a downshift that would
    over-rev is refused, one that would not is taken; E above 1 m/s is refused with a cue."""
    out = run_sim_js(site, r"""
const sim = new S.Sim(window.mphubPhysics, MPHUB_DATA, MPHUB_RACING_LINE, {});
sim.reset('manual'); sim.hitBarrier = () => {};
sim.input.throttle = 1; let peak = 0;
for (let k = 0; k < 2500; k++) { sim.step(); peak = Math.max(peak, sim.rpm()); }
const firstGearSpeed = sim.x[3];
sim.reset('manual'); sim.gear = 3; sim.x[3] = 30; sim.manualInput();
const coastThr = sim.u[1];
sim.x[3] = 44.8; sim.shift(-1); const refused = {gear: sim.gear, limited: sim.gearLimited, cue: sim.gearCue};
sim.x[3] = 30.0; sim.shift(-1); const taken = {gear: sim.gear, limited: sim.gearLimited};
sim.reset('manual'); sim.x[3] = 5; sim.reverse(); const rev = {gear: sim.gear, cue: sim.gearCue, limited: sim.gearLimited};
out({peak, firstGearSpeed, coastThr, refused, taken, rev});
""", tmp_path)
    assert 7800 < out["peak"] <= 8000.0, out["peak"]
    assert out["coastThr"] == pytest.approx(-0.15 * (8000 * 30 / 52 - 1000) / 7000, rel=1e-12)
    assert out["refused"]["gear"] == 3 and out["refused"]["limited"] and "refused" in out["refused"]["cue"]
    assert out["taken"] == {"gear": 2, "limited": False}              # 6,316 rpm in second
    assert out["rev"]["gear"] == 1 and out["rev"]["limited"] and "stop" in out["rev"]["cue"]


def test_drive_key_hands_over_and_gears_handbrake_reverse_reset_work(browser, site):
    with Page(browser, site, "?speed=2") as p:
        kb = p.kb
        assert p.state()["auto"]
        kb.down("ArrowUp")
        p.wait("!window.mphub.state().auto", 2)
        kb.up("ArrowUp")
        kb.press("r")
        p.wait("window.mphub.state().t < 0.5", 5)
        st = p.state()
        assert abs(st["vx"]) < 1e-9 and not st["auto"] and st["lapTimes"] == [] and st["lap"] == 0 and st["gear"] == 1
        kb.press("c")
        p.wait("window.mphub.state().gear === 2", 2)
        kb.press("v")
        p.wait("window.mphub.state().gear === 1", 2)
        kb.down("Space")
        p.wait("window.mphub.state().u[2] === 1", 2)
        kb.up("Space")
        p.wait("window.mphub.state().u[2] === 0", 2)
        kb.press("e")
        p.wait("window.mphub.state().gear === -1", 2)
        kb.down("ArrowUp")
        p.wait("window.mphub.state().vx < -1.5", 5)
        kb.up("ArrowUp")
        st = p.state()
        assert st["airFrom"] == "behind" and float(p.page.inner_text("#aero-drag")) >= 0
        kb.press("e")                                                # moving: refused, with a cue
        p.wait("window.mphub.state().gearRefusals === 1", 2)
        assert p.state()["gear"] == -1
        kb.press("h")
        p.wait("window.mphub.state().assist === false", 2)
        p.wait("document.getElementById('hud-assist').textContent === 'off'", 2)   # next HUD frame
        kb.press("Enter")
        p.wait("window.mphub.state().auto && window.mphub.state().vx > 5", 3)
        assert p.problems == []


# ----------------------------------------------------------------------------- numbers and layout

def test_caption_numbers_equal_the_panels_in_the_same_frame(browser, site):
    """Sampled frame by frame (each sample is one synchronous read between two frames): the aero
    and viaduct captions quote the aero panel's downforce and drag and the bridge panel's DAF, the
    cornering caption the HUD's lateral acceleration and rear slip, the braking caption the HUD's
    longitudinal acceleration and the wheel-load panel."""
    sample = """(() => { const t = (id) => document.getElementById(id).textContent;
      return {caption: t('caption'), drag: t('aero-drag'), down: t('aero-down'), bridge: t('bridge-text'),
              ay: t('hud-ay'), ar: t('hud-ar'), ax: t('hud-ax'), loads: [0, 1, 2, 3].map((i) => t('load-t' + i)),
              t: window.mphub.state().t}; })()"""
    seen = {"Aero": 0, "Viaduct": 0, "Cornering": 0, "Braking": 0}
    with Page(browser, site, "?speed=2") as p:
        last_t = -1.0
        while min(seen.values()) < 5:
            p.wait(f"window.mphub.state().t > {last_t}", 10)
            s = p.page.evaluate(sample)
            last_t = s["t"]
            assert s["t"] < 40, seen
            cap = s["caption"]
            if cap.startswith("Aero:"):
                assert f"downforce {s['down']} N" in cap and f"drag {s['drag']} N" in cap, s
                seen["Aero"] += 1
            elif cap.startswith("Viaduct:"):
                assert f"plus {s['down']} N of downforce" in cap, s
                daf = re.search(r"DAF this crossing (\S+)", s["bridge"]).group(1)
                assert f"is {daf} × the static one" in cap, s
                seen["Viaduct"] += 1
            elif cap.startswith("Cornering:"):
                assert f"a_y {s['ay']};" in cap and f"slip {s['ar']}." in cap, s
                seen["Cornering"] += 1
            elif cap.startswith("Braking"):
                assert f"a_x {s['ax']};" in cap, s
                for label in s["loads"]:                             # e.g. "FL 152" on the panel
                    assert f"{label} %" in cap, s
                seen["Braking"] += 1
        assert p.problems == []


def test_no_panel_is_cut_off_or_overlaps_another_at_1024x640_and_1400x900(browser, site, stale_site):
    boxes = """(() => [...document.querySelectorAll('.panel')].filter((e) => e.getClientRects().length > 0
      && e.id !== 'help').map((e) => { const r = e.getBoundingClientRect();
      return {id: e.id || e.querySelector('.title, canvas').id || e.textContent.slice(0, 20), l: r.left, t: r.top, r: r.right, b: r.bottom}; }))()"""
    for demo in (site, stale_site):
        for w, h in ((1024, 640), (1400, 900)):
            with Page(browser, demo, viewport={"width": w, "height": h}) as p:
                p.wait("document.querySelector('#world img') !== null && document.getElementById('caption').textContent !== ''", 20)
                p.wait_sim(p.state()["t"] + 0.5)
                found = p.page.evaluate(boxes)
                assert len(found) >= 8, found                        # HUD, laps, 4 side panels, caption, controls
                for b in found:
                    assert b["l"] >= 0 and b["t"] >= 0 and b["r"] <= w and b["b"] <= h, (w, h, b)
                for i, a in enumerate(found):
                    for b in found[i + 1:]:
                        overlap = min(a["r"], b["r"]) - max(a["l"], b["l"]) > 0.5 and min(a["b"], b["b"]) - max(a["t"], b["t"]) > 0.5
                        assert not overlap, (w, h, a, b)
                assert p.problems == []


def test_hud_keeps_its_size_on_grass(browser, site):
    """The surface readout on grass ("grass μ 0.59") fits its cell: the HUD does not reflow."""
    box = "(() => { const r = document.getElementById('hud').getBoundingClientRect(); return [r.width, r.height]; })()"
    with Page(browser, site, "?stepped=1", viewport={"width": 1024, "height": 640}) as p:
        p.run(0.1)
        p.wait("document.getElementById('hud-surface').textContent === 'on track'", 5)
        before = p.page.evaluate(box)
        p.page.evaluate("window.mphub.sim.onTrack = false")            # held: no step runs
        p.wait("document.getElementById('hud-surface').textContent.startsWith('grass')", 5)
        assert p.page.inner_text("#hud-surface") == "grass μ 0.59"
        assert p.page.evaluate(box) == before
        assert p.problems == []


def test_numbers_have_no_negative_zeros_and_the_export_writes_none(site, tmp_path):
    out = run_sim_js(site, r"""
const t = new S.Track({x_m: [-0.0001, 100, 100, 0], y_m: [-0.0004, 0, 100, 100], w_tr_right_m: [5, 5, 5, 5], w_tr_left_m: [5, 5, 5, 5]});
out({fixed: [S.fixed(-0.001, 2), S.fixed(-0.04, 1), S.fixed(-0.0, 0), S.fixed(-1.25, 1), S.fixed(0.004, 2)], csv: t.toCSV()});
""", tmp_path)
    assert out["fixed"] == ["0.00", "0.0", "0", "-1.3", "0.00"]
    assert "-0.000" not in out["csv"] and out["csv"].splitlines()[1] == "0.000,0.000,5.000,5.000"


def test_barrier_outline_of_tight_corners_has_no_loop_keeps_its_distance_and_is_smooth(site, tmp_path):
    """A 300 m x 200 m rectangle with 10 m corner radii and 6 m half-widths: the raw barrier offset
    (6 + 12 m) on the inside of each corner crosses itself; the drawn outline does not, every point
    keeps at least 97 % of the 18 m from the centre line, and it turns by less than 20 degrees from
    one point to the next (the trimmed corner is rounded)."""
    out = run_sim_js(site, r"""
const xs = [], ys = [], R = 10;
const leg = (x0, y0, dx, dy, len) => { for (let d = 1.3; d < len; d += 4) { xs.push(x0 + dx * d); ys.push(y0 + dy * d); } };
const arc = (cx, cy, a0) => { for (let k = 0; k < 8; k++) { const a = a0 + Math.PI / 2 * k / 8; xs.push(cx + R * Math.cos(a)); ys.push(cy + R * Math.sin(a)); } };
leg(R, 0, 1, 0, 300 - 2 * R); arc(300 - R, R, -Math.PI / 2);
leg(300, R, 0, 1, 200 - 2 * R); arc(300 - R, 200 - R, 0);
leg(300 - R, 200, -1, 0, 300 - 2 * R); arc(R, 200 - R, Math.PI / 2);
leg(0, 200 - R, 0, -1, 200 - 2 * R); arc(R, R, Math.PI);
const w = xs.map(() => 6.0);
const t = new S.Track({x_m: xs, y_m: ys, w_tr_right_m: w, w_tr_left_m: w});
const raw = [], outl = t.outline(1, 12);
for (let i = 0; i < t.centre.n; i++) raw.push(t.edge(i, 1, 12));
function crossings(p) {
  let n = 0; const m = p.length;
  const o = (p, q, r) => Math.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]));
  const cross = (a, b, c, d) => o(a, b, c) * o(a, b, d) < 0 && o(c, d, a) * o(c, d, b) < 0;
  for (let i = 0; i < m; i++) for (let j = i + 2; j < m; j++) { if (i === 0 && j === m - 1) continue;
    if (cross(p[i], p[(i + 1) % m], p[j], p[(j + 1) % m])) n++; }
  return n;
}
let minDist = Infinity, maxTurn = 0;
for (let k = 0; k < outl.length; k++) {
  const q = outl[k]; let d = Infinity;
  for (let i = 0; i < t.centre.n; i++) d = Math.min(d, t.distanceToCentre(q[0], q[1], i, 5));
  minDist = Math.min(minDist, d);
  const a = outl[(k + outl.length - 1) % outl.length], b = outl[(k + 1) % outl.length];
  maxTurn = Math.max(maxTurn, Math.abs(S.wrapAngle(Math.atan2(b[1] - q[1], b[0] - q[0]) - Math.atan2(q[1] - a[1], q[0] - a[0]))));
}
out({rawCrossings: crossings(raw), outlineCrossings: crossings(outl), minDist, maxTurnDeg: maxTurn * 180 / Math.PI, n: outl.length});
""", tmp_path)
    assert out["rawCrossings"] >= 4                                   # a loop in each corner
    assert out["outlineCrossings"] == 0, out
    assert out["minDist"] >= 0.97 * 18 - 1e-9, out
    assert out["maxTurnDeg"] < 20, out


def test_flow_panel_v_max_comes_from_the_cars_parameters(site, tmp_path):
    """data.js carries the car's v_max; flow.js has no speed of its own and refuses to build a
    panel without it; the page's panel maps the car's speed with that v_max."""
    from mphub_sym import flow_reference as fr, seed_car
    assert data_js(site)["v_max_mps"] == seed_car().v_max == fr.V_MAX_MPS
    flow_src = (web.STATIC_DIR / "flow.js").read_text()
    assert not re.search(r"\b90(\.0*)?\b", flow_src), "flow.js types a speed of its own"
    node = shutil.which("node")
    res = subprocess.run([node, "-e", "const F = require(process.argv[1]); try { F.createPanel(null, {}); console.log('built'); }"
                                      " catch (e) { console.log(e.name + ': ' + e.message); }", str(web.STATIC_DIR / "flow.js")],
                         capture_output=True, text=True, timeout=30)
    assert res.stdout.startswith("RangeError") and "v_max" in res.stdout


def test_screenshot_at_1400x900_shows_a_drawn_page(browser, site, tmp_path):
    with Page(browser, site, "?speed=2") as p:
        p.wait("document.querySelector('#world img') !== null", 20)
        p.wait_sim(2.0)
        shot = tmp_path / "demo.png"
        p.page.screenshot(path=str(shot))
        assert shot.stat().st_size > 50_000
        assert p.problems == []


@pytest.mark.perf
def test_perf_frame_rate_at_least_55_fps_and_physics_below_2_ms_at_1400x900(browser, site):
    with Page(browser, site) as p:
        p.wait_sim(3.0)
        fps, phys = [], []
        for k in range(5):
            p.wait_sim(3.0 + (k + 1) * 1.0)
            st = p.state()
            fps.append(st["fps"])
            phys.append(st["physicsMsPerFrame"])
        assert statistics.median(fps) >= 55, fps
        assert statistics.median(phys) < 2.0, phys
        assert p.problems == []


# ----------------------------------------------------------------------------- build and data

def test_racing_line_with_a_missing_field_is_rejected(tmp_path):
    data = json.loads(LINE.read_text())
    del data["line"]["delta_rad"]
    with pytest.raises(ValueError, match="delta_rad"):
        web.build(tmp_path, data)
    data = json.loads(LINE.read_text())
    data["schema"] = "other/1"
    with pytest.raises(ValueError, match="schema"):
        web.build(tmp_path, data)
    with pytest.raises(ValueError, match="racing line .* or a track"):
        web.build(tmp_path)


def test_track_editor_changes_the_track_and_its_export_reads_back(browser, site, tmp_path):
    with Page(browser, site) as p:
        length0 = p.state()["trackLength"]
        p.kb.press("k")
        assert p.state()["editing"]
        minimap = "document.getElementById('minimap').toDataURL()"
        mini0 = p.page.evaluate(minimap)
        i = 8
        x0, y0 = p.page.evaluate(f"window.mphub.editor.tf.toPx(...window.mphub.editor.pts[{i}])")
        before = p.page.evaluate(f"window.mphub.editor.pts[{i}].slice(0, 2)")
        p.page.mouse.move(x0, y0)
        p.page.mouse.down()
        p.page.mouse.move(x0 + 15, y0 - 25, steps=5)
        p.page.mouse.up()
        after = p.page.evaluate(f"window.mphub.editor.pts[{i}].slice(0, 2)")
        assert after != before
        assert p.page.evaluate(minimap) != mini0, "the minimap does not follow the edit"
        n_pts = p.page.evaluate("window.mphub.editor.pts.length")
        p.page.mouse.dblclick(*p.page.evaluate(
            "(() => { const e = window.mphub.editor, a = e.pts[2], b = e.pts[3];"
            " return e.tf.toPx((a[0] + b[0]) / 2, (a[1] + b[1]) / 2); })()"))
        assert p.page.evaluate("window.mphub.editor.pts.length") == n_pts + 1
        with p.page.expect_download() as dl:
            p.page.click("#ed-export")
        csv = tmp_path / "edited.csv"
        dl.value.save_as(csv)
        assert "-0.000" not in csv.read_text()
        edited_length = p.page.evaluate("window.mphub.editor.track.length")
        p.page.click("#ed-done")
        st = p.state()
        assert not st["editing"] and st["lineStale"] and st["auto"] and st["lap"] == 0
        assert st["trackLength"] == pytest.approx(edited_length)
        assert st["trackLength"] != pytest.approx(length0, rel=1e-6)
        track = ocp.load_track(csv)                         # what `mphub lap --track` reads
        assert track.length == pytest.approx(edited_length, rel=0.02)
        out = web.build(tmp_path / "edited-site", LINE, track_csv=csv)
        assert "line_stale: true" in (out.parent / "data.js").read_text()
        # the export through `mphub lap --track` (coarse grid, bounded iterations) and back
        from mphub_sym import cli
        rc = cli.main(["lap", "--track", str(csv), "--step", "10", "--out", str(tmp_path / "lap"),
                       "--no-plots", "--quiet"])
        assert rc == 0                                       # converged on the edited track
        solved = tmp_path / "lap" / "racing_line.json"
        out = web.build(tmp_path / "solved-site", solved, track_csv=csv)
        assert "line_stale: false" in (out.parent / "data.js").read_text()
        assert p.problems == []


def test_mphub_demo_reuses_a_solved_line_for_the_same_track_and_prints_the_page(tmp_path, capsys, monkeypatch):
    """A line solved once (here: the stored one, put in the cache under its key) is reused for the
    same track and car whatever --out is."""
    from mphub_sym import cli, seed_car
    from ocp.solver import line_cache
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "cache"))
    line_cache.store(line_cache.line_key(ocp.default_track(), seed_car(), 3.0), json.loads(LINE.read_text()))
    for out in (tmp_path / "a", tmp_path / "b"):
        assert cli.main(["demo", "--out", str(out)]) == 0
        text = capsys.readouterr().out
        assert "found in the cache" in text and (out / "index.html").as_uri() in text
        assert json.loads((out / "racing_line.json").read_text())["lap_time_s"] == \
            json.loads(LINE.read_text())["lap_time_s"]
        assert json.loads((out / "summary.json").read_text())["converged"] is True
    assert cli.main(["demo", "--out", str(tmp_path / "c"), "--track", str(tmp_path / "missing.csv")]) == 2
    assert not (tmp_path / "c").exists()


def test_auto_gearbox_never_scales_the_throttle_below_one_up_to_v_max(tmp_path):
    """The self-driving car's gear choice keeps the driver-input layer transparent (scale 1) over
    the optimiser's whole speed range, so it cannot slow the car below the optimal profile; a
    manual gear held too long hits the rev limiter (scale 0), a too-high gear lugs (scale < 1)."""
    from mphub_sym import seed_car
    node = shutil.which("node")
    assert node, "node is needed for this test"
    script = tmp_path / "gearbox.js"
    script.write_text(
        f"const S = require({json.dumps(str(web.STATIC_DIR / 'sim.js'))});\n"
        f"const vmax = {seed_car().v_max};\n"
        "let worst = 1;\n"
        "for (let v = 0; v <= vmax; v += 0.05) worst = Math.min(worst, S.throttleScale(S.autoGear(v), v));\n"
        "console.log(JSON.stringify({worst, limiter: S.throttleScale(1, 25), lug: S.throttleScale(6, 10),"
        " rpm: S.engineRpm(2, 19)}));\n")
    res = subprocess.run([node, str(script)], capture_output=True, text=True, timeout=30)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["worst"] == 1.0
    assert out["limiter"] == 0.0
    assert 0 < out["lug"] < 1
    assert out["rpm"] == pytest.approx(8000 * 19 / 38)


def test_built_physics_module_runs_in_node_and_matches_the_build_time_casadi_values(site, tmp_path):
    """The ES-module variant (physics.mjs, same generated body as physics.js) against the CasADi
    values written into crosscheck.js, 5,000 closed-loop car steps."""
    node = shutil.which("node")
    assert node, "node is needed for this test"
    driver = tmp_path / "check.mjs"
    driver.write_text(
        f"import * as P from {json.dumps((site / 'physics.mjs').as_uri())};\n"
        "import { readFileSync } from 'node:fs';\n"
        "globalThis.window = globalThis;\n"
        f"for (const f of ['data.js', 'crosscheck.js']) (0, eval)(readFileSync({json.dumps(str(site))} + '/' + f, 'utf8'));\n"
        "const C = MPHUB_CROSSCHECK.car_step, p = Float64Array.from(MPHUB_DATA.car_params);\n"
        "let x = C.x0;\n"
        "const X = [];\n"
        "for (let k = 0; k < C.U.length; k++) { x = P.car_step(x, C.U[k], p).x_next; X.push(Array.from(x)); }\n"
        "console.log(JSON.stringify({X, ref: C.X, names: Object.keys(P.signatures)}));\n")
    res = subprocess.run([node, str(driver)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert len(out["X"]) == 5000
    assert_within_ulp(out["X"], out["ref"], ROLLOUT_ULP, "physics.mjs in node vs CasADi, 5,000 closed-loop steps")
    assert {"coupled_step", "car_step", "car_diagnostics", "bridge_step", "bridge_response"} <= set(out["names"])


def test_stored_racing_line_is_the_one_of_the_current_default_circuit():
    """The browser tests drive tests/data/racing_line_default.json; it must still be the line of the
    embedded circuit (regenerate it as the module docstring says when the circuit changes)."""
    stored = json.loads(LINE.read_text())
    track = ocp.default_track()
    x, y = (np.asarray(stored["track"][k], dtype=float) for k in ("x_m", "y_m"))
    closed_length = float(np.hypot(x - np.roll(x, 1), y - np.roll(y, 1)).sum())
    assert closed_length == pytest.approx(track.length, rel=2e-3)
    if stored["viaduct"] is not None:                   # short tracks carry none
        assert stored["viaduct"]["s_start_m"] == pytest.approx(track.viaduct_start_s(120.0), abs=0.5)
    assert stored["status"] == "Solve_Succeeded" and stored["car"] == "seed"
