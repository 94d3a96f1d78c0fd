"""The browser's flow solver (codegen/web/static/flow.js) against the numpy reference, in node and
in headless Chromium.

Reference: mphub_sym.flow_reference on identical inputs (grid, body, inflow, steps); agreement to
1e-10 after 200 steps in double precision. In Chromium: the panel's hooks and its divergence; the
step cost at 128 x 64 cells (<= 4 ms) is a ``perf`` test (``benchmarks/bench_flow.py`` reports it).
The speed that maps to the top lattice inflow is the car's ``v_max`` (``flow_reference.V_MAX_MPS``),
passed to flow.js, which has none of its own.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen.web import CHROMIUM_ARGS
from mphub_sym import flow_reference as fr

STATIC = Path(__file__).resolve().parents[1] / "codegen" / "web" / "static"
FLOW_JS = STATIC / "flow.js"
BENCH_PAGE = STATIC / "flow_bench.html"
NODE = "/usr/bin/node"
CHROMIUM = "/usr/bin/chromium"
STEPS = 200

RUNNER = r"""
const F = require(process.argv[1]);
const c = JSON.parse(process.argv[2]);
const body = c.body === null ? null : (c.body.kind === 'car' ? F.carBody(c.body.beta, c.nx, c.ny)
  : F.cylinderBody(c.body.d, c.body.cx, c.body.cy));
const s = F.createSolver({ nx: c.nx, ny: c.ny, uIn: c.u_in, body: body });
const cycles = [];
for (let n = 0; n < c.steps; n++) { s.step(); cycles.push(s.cycles); }
process.stdout.write(JSON.stringify({ u: Array.from(s.u), v: Array.from(s.v), dye: Array.from(s.dye),
  phi: Array.from(s.phi), cycles: cycles, force: s.bodyForce, maxDivergence: s.maxDivergence }));
"""

CASES = {
    "car_beta0_top_speed": dict(nx=128, ny=64, u_in=fr.U_LAT_MAX, body=dict(kind="car", beta=0.0)),
    "car_beta017_half_speed": dict(nx=128, ny=64, u_in=fr.lattice_inflow(45.0), body=dict(kind="car", beta=0.17)),
    "cylinder_96x48": dict(nx=96, ny=48, u_in=0.6, body=dict(kind="cylinder", d=8.0, cx=24.0, cy=24.25)),
}


def run_node(case, steps):
    config = dict(case, steps=steps)
    out = subprocess.run([NODE, "-e", RUNNER, str(FLOW_JS), json.dumps(config)], capture_output=True,
                         text=True, check=True, timeout=120)
    return json.loads(out.stdout)


def run_numpy(case, steps):
    b = case["body"]
    if b["kind"] == "car":
        body = fr.car_body(b["beta"], case["nx"], case["ny"])
    else:
        body = fr.cylinder_body(b["d"], b["cx"], b["cy"])
    s = fr.FlowSolver(case["nx"], case["ny"], u_in=case["u_in"], body=body)
    cycles = []
    for _ in range(steps):
        s.step()
        cycles.append(s.cycles)
    return s, cycles


@pytest.mark.parametrize("name", sorted(CASES))
def test_js_solver_matches_numpy_reference_after_200_steps(name):
    case = CASES[name]
    js = run_node(case, STEPS)
    ref, cycles = run_numpy(case, STEPS)
    nx, ny = case["nx"], case["ny"]
    assert js["cycles"] == cycles  # same multigrid path, step by step
    for field, shape in (("u", (nx + 1, ny)), ("v", (nx, ny + 1)), ("dye", (nx, ny)), ("phi", (nx, ny))):
        got = np.array(js[field]).reshape(shape)
        want = getattr(ref, field)
        assert np.max(np.abs(got - want)) <= 1e-10, field
    assert np.max(np.abs(ref.u)) > 0.5 * case["u_in"]  # a real flow was compared, not zeros
    assert js["force"] == pytest.approx(ref.body_force, rel=1e-10)
    assert js["maxDivergence"] < 1e-8 * case["u_in"]


def test_js_rejects_bad_grid_with_a_clear_error():
    script = ("const F = require(process.argv[1]); try { F.createSolver({nx: 130, ny: 64}); } "
              "catch (e) { process.stdout.write(e.name + ': ' + e.message); }")
    out = subprocess.run([NODE, "-e", script, str(FLOW_JS)], capture_output=True, text=True, check=True,
                         timeout=60).stdout
    assert out.startswith("RangeError") and "divisible by 4" in out


def bench_page(page, steps: int = 200) -> dict:
    """Load flow_bench.html (the panel's solver timed step by step, then the live panel for 60
    frames) and return its results (``benchResult`` with ``benchFrames`` as ``frames``)."""
    page.goto(f"{BENCH_PAGE.as_uri()}?vmax={fr.V_MAX_MPS}&nx=128&ny=64&warmup=60&steps={steps}&beta=0.1&frames=60")
    page.wait_for_function("window.benchFrames !== undefined", timeout=60_000)
    return dict(page.evaluate("window.benchResult"), frames=page.evaluate("window.benchFrames"))


@pytest.fixture(scope="module")
def chromium_page():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS))
        try:
            page = browser.new_page()
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            yield page, errors
        finally:
            browser.close()


@pytest.mark.browser
def test_chromium_panel_reports_flow_stats_label_and_a_divergence_free_field(chromium_page):
    page, errors = chromium_page
    bench = bench_page(page, steps=60)
    label = page.evaluate("window.flowPanel.label()")
    api = page.evaluate("[typeof window.MphubFlow.createSolver, typeof window.MphubFlow.createPanel]")
    assert not errors
    assert api == ["function", "function"]
    assert bench["nx"] >= 128 and bench["ny"] >= 64
    assert bench["worstRelativeDivergence"] < 1e-8
    stats = bench["frames"]["stats"]
    assert {"nx", "ny", "msPerStep", "maxDivergence", "velocityScale"} <= set(stats)
    assert stats["nx"] == 128 and stats["ny"] == 64
    assert stats["msPerStep"] > 0
    assert stats["velocityScale"] == pytest.approx(fr.U_LAT_MAX)       # speed = v_max: the top inflow
    assert stats["maxDivergence"] < 1e-8 * stats["velocityScale"]
    assert label.startswith("2D, model Reynolds number Re = ") and label.endswith(", qualitative")


@pytest.mark.browser
@pytest.mark.perf
def test_perf_chromium_panel_steps_128x64_within_4ms(chromium_page):
    """The fastest of up to three page loads' medians (each over 200 steps): the usual
    minimum-of-repeats benchmark on a shared machine."""
    page, errors = chromium_page
    medians = []
    for _ in range(3):
        medians.append(bench_page(page)["msPerStepMedian"])
        if medians[-1] <= 4.0:
            break
    assert not errors
    assert min(medians) <= 4.0, medians


def test_panel_update_steps_in_real_time_within_its_frame_cap():
    """Without a canvas (node), the panel still steps: 60 steps per second of demo time, at most
    two a frame (given time), inflow mapped from the speed, bad input refused."""
    script = r"""
const F = require(process.argv[1]);
const p = F.createPanel(null, { budgetMs: 1000, vMaxMps: Number(process.argv[2]) });  // no time limit: the step cap decides
const out = {};
out.first = p.update(90, 0.1, 1 / 60);
out.statsAfterOne = p.stats();
out.capped = p.update(90, 0.1, 5.0);
out.idle = p.update(45, 0.1, 0);
out.label = p.label();
try { p.update(NaN, 0, 0.016); out.nan = 'accepted'; } catch (e) { out.nan = e.name + ': ' + e.message; }
p.draw();
process.stdout.write(JSON.stringify(out));
"""
    res = json.loads(subprocess.run([NODE, "-e", script, str(FLOW_JS), str(fr.V_MAX_MPS)], capture_output=True,
                                    text=True, check=True, timeout=60).stdout)
    assert res["first"] == 1
    stats = res["statsAfterOne"]
    assert stats["steps"] == 1 and stats["nx"] == 128 and stats["ny"] == 64
    assert stats["velocityScale"] == pytest.approx(fr.lattice_inflow(90.0))   # 90 m/s: the seed car's v_max
    assert stats["maxDivergence"] < 1e-8 * stats["velocityScale"]
    assert res["capped"] == 2
    assert res["idle"] == 0
    re45 = fr.effective_reynolds_number(fr.lattice_inflow(45.0), 4.6 / fr.CELL_M)
    assert res["label"] == f"2D, model Reynolds number Re = {round(re45)}, qualitative"
    assert res["nan"].startswith("RangeError") and "speed_mps" in res["nan"]
