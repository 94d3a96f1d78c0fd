"""The browser demo (codegen.web) in headless Chromium, opened from file:// with no server.

Debian's Chromium is launched by Playwright for Python (Playwright's own browser download does not
work here). The racing line is ``tests/data/racing_line_default.json``, written by
``mphub demo`` (the lap-time optimiser on the default circuit with the seed car; regenerate it with
``mphub demo --out DIR`` and copy ``DIR/lap/racing_line.json``).
"""
from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np
import pytest
from playwright import sync_api as playwright_sync

import ocp
from codegen import web

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARGS = list(web.CHROMIUM_ARGS)
LINE = Path(__file__).parent / "data" / "racing_line_default.json"
VIEWPORT = {"width": 1400, "height": 900}


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demo")
    index = web.build(out, LINE)
    assert index == out / "index.html"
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

    def __init__(self, ctx, site: Path, query: str = ""):
        self.problems = []
        self.page = ctx.new_page()
        self.page.on("console", lambda m: m.type in ("error", "warning") and self.problems.append(f"{m.type}: {m.text}"))
        self.page.on("pageerror", lambda e: self.problems.append(f"pageerror: {e}"))
        self.page.on("requestfailed", lambda r: self.problems.append(f"requestfailed: {r.url}"))
        self.page.goto((site / "index.html").as_uri() + query)
        self.page.wait_for_function("window.mphub !== undefined && window.mphub.state().steps > 0", timeout=30000)

    def state(self) -> dict:
        return self.page.evaluate("window.mphub.state()")

    def wait(self, js: str, timeout_s: float):
        self.page.wait_for_function(js, timeout=timeout_s * 1000, polling=200)

    def close(self):
        self.page.close()

    def __enter__(self) -> "Page":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def test_page_loads_from_file_url_with_no_errors_and_crosscheck_matches_casadi(browser, site):
    html = (site / "index.html").read_text()
    assert 'type="module"' not in html, "file:// pages cannot load ES modules"
    for name in ("physics.js", "data.js", "racing_line.js", "crosscheck.js", "sim.js", "flow.js", "app.js",
                 "racing_line.json", "physics.mjs"):
        assert (site / name).is_file(), name
    with Page(browser, site) as p:
        time.sleep(1.0)
        check = p.page.evaluate("window.mphub.crosscheck")
        assert check["pass"], check
        assert check["maxError"] <= 1e-12
        assert check["carSteps"] == 5000 and check["coupledSteps"] >= 1000
        st = p.state()
        assert st["auto"] and not st["lineStale"]
        assert st["optimalLap"] == pytest.approx(json.loads(LINE.read_text())["lap_time_s"])
        for key in ("t", "x", "y", "psi", "vx", "vy", "r", "lap", "lapTimes", "optimalLap", "auto", "onBridge",
                    "daf", "fps", "physicsMsPerFrame"):
            assert key in st, key
        p.wait("document.querySelector('#world img') !== null", 20)   # the cached track layer
        flow = p.page.evaluate("window.mphub.flowStats()")               # the aero panel (flow.js)
        assert {"nx", "ny", "msPerStep", "maxDivergence", "velocityScale"} <= set(flow)
        drag, down = (float(p.page.inner_text(s)) for s in ("#aero-drag", "#aero-down"))
        assert drag > 0 and down > 0                                       # car_diagnostics readouts
        assert p.problems == []


def test_self_driving_two_laps_on_track_within_2_percent_of_optimiser_with_viaduct_daf_above_1(browser, site):
    with Page(browser, site, "?speed=16") as p:
        opt = p.state()["optimalLap"]
        p.wait("window.mphub.state().lapTimes.length >= 2", timeout_s=2 * opt / 16 * 3 + 20)
        st = p.state()
        assert st["auto"]
        assert st["lapsOnTrack"][:2] == [True, True], st["lapsOnTrack"]
        for lap in st["lapTimes"][:2]:
            assert abs(lap - opt) / opt <= 0.02, (lap, opt)
        assert len(st["dafPeaks"]) >= 2
        assert min(st["dafPeaks"][:2]) > 1.0, st["dafPeaks"]
        assert st["events"] == 0, "the car touched a barrier"
        assert p.problems == []


def test_drive_key_hands_over_and_gears_handbrake_reverse_reset_work(browser, site):
    with Page(browser, site, "?speed=2") as p:
        kb = p.page.keyboard
        assert p.state()["auto"]
        kb.down("ArrowUp")
        p.wait("!window.mphub.state().auto", 2)
        time.sleep(0.3)
        kb.up("ArrowUp")
        g0 = p.state()["gear"]
        kb.press("c")
        assert p.state()["gear"] == min(g0 + 1, 6)
        kb.press("v")
        kb.press("v")
        assert p.state()["gear"] == max(min(g0 + 1, 6) - 2, 1)
        kb.down("Space")
        p.wait("window.mphub.state().u[2] === 1", 2)
        kb.up("Space")
        p.wait("window.mphub.state().u[2] === 0", 2)
        kb.press("r")
        st = p.state()
        assert st["t"] < 0.5 and abs(st["vx"]) < 1e-9 and not st["auto"] and st["lapTimes"] == []
        kb.press("e")
        assert p.state()["gear"] == -1
        kb.down("ArrowUp")
        p.wait("window.mphub.state().vx < -1.0", 5)
        kb.up("ArrowUp")
        kb.press("Enter")
        p.wait("window.mphub.state().auto && window.mphub.state().vx > 5", 3)
        assert p.problems == []


def test_track_editor_changes_the_track_and_its_export_reads_back(browser, site, tmp_path):
    with Page(browser, site) as p:
        length0 = p.state()["trackLength"]
        p.page.keyboard.press("k")
        assert p.state()["editing"]
        i = 8
        x0, y0 = p.page.evaluate(f"window.mphub.editor.tf.toPx(...window.mphub.editor.pts[{i}])")
        before = p.page.evaluate(f"window.mphub.editor.pts[{i}].slice(0, 2)")
        p.page.mouse.move(x0, y0)
        p.page.mouse.down()
        p.page.mouse.move(x0 + 15, y0 - 25, steps=5)
        p.page.mouse.up()
        after = p.page.evaluate(f"window.mphub.editor.pts[{i}].slice(0, 2)")
        assert after != before
        n_pts = p.page.evaluate("window.mphub.editor.pts.length")
        p.page.mouse.dblclick(*p.page.evaluate(
            "(() => { const e = window.mphub.editor, a = e.pts[2], b = e.pts[3];"
            " return e.tf.toPx((a[0] + b[0]) / 2, (a[1] + b[1]) / 2); })()"))
        assert p.page.evaluate("window.mphub.editor.pts.length") == n_pts + 1
        with p.page.expect_download() as dl:
            p.page.click("#ed-export")
        csv = tmp_path / "edited.csv"
        dl.value.save_as(csv)
        edited_length = p.page.evaluate("window.mphub.editor.track.length")
        p.page.click("#ed-done")
        st = p.state()
        assert not st["editing"] and st["lineStale"] and st["auto"]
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


def test_frame_rate_and_physics_time_at_1400x900_and_screenshot(browser, site, tmp_path):
    with Page(browser, site) as p:
        time.sleep(3.0)
        fps, phys = [], []
        for _ in range(5):
            time.sleep(1.0)
            st = p.state()
            fps.append(st["fps"])
            phys.append(st["physicsMsPerFrame"])
        assert statistics.median(fps) >= 55, fps
        assert statistics.median(phys) < 2.0, phys
        shot = tmp_path / "demo.png"
        p.page.screenshot(path=str(shot))
        assert shot.stat().st_size > 50_000
        assert p.problems == []


def test_racing_line_with_a_missing_field_is_rejected(tmp_path):
    data = json.loads(LINE.read_text())
    del data["line"]["delta_rad"]
    with pytest.raises(ValueError, match="delta_rad"):
        web.build(tmp_path, data)
    data = json.loads(LINE.read_text())
    data["schema"] = "other/1"
    with pytest.raises(ValueError, match="schema"):
        web.load_racing_line(data)
    with pytest.raises(ValueError, match="racing line .* or a track"):
        web.build(tmp_path)


def test_mphub_demo_reuses_a_solved_line_for_the_same_track_and_prints_the_page(tmp_path, capsys, monkeypatch):
    """A line solved once (here: the stored one, put in the cache under its key) is reused for the
    same track and car whatever --out is."""
    from mphub_sym import cli, seed_car
    from ocp import line_cache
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
    import shutil
    import subprocess
    from mphub_sym import seed_car
    node = shutil.which("node")
    assert node, "node is needed for this test"
    script = tmp_path / "gearbox.js"
    script.write_text(
        f"const S = require({json.dumps(str(web.STATIC_DIR / 'sim.js'))});\n"
        f"const vmax = {seed_car().v_max};\n"
        "let worst = 1;\n"
        "for (let v = 0; v <= vmax; v += 0.05) worst = Math.min(worst, S.throttleScale(S.autoGear(v), v));\n"
        "console.log(JSON.stringify({worst, limiter: S.throttleScale(1, 30), lug: S.throttleScale(6, 10),"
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
    import shutil
    import subprocess
    node = shutil.which("node")
    assert node, "node is needed for this test"
    driver = tmp_path / "check.mjs"
    driver.write_text(
        f"import * as P from {json.dumps((site / 'physics.mjs').as_uri())};\n"
        "import { readFileSync } from 'node:fs';\n"
        "globalThis.window = globalThis;\n"
        f"for (const f of ['data.js', 'crosscheck.js']) (0, eval)(readFileSync({json.dumps(str(site))} + '/' + f, 'utf8'));\n"
        "const C = MPHUB_CROSSCHECK.car_step, p = Float64Array.from(MPHUB_DATA.car_params);\n"
        "let x = C.x0, err = 0;\n"
        "for (let k = 0; k < C.U.length; k++) {\n"
        "  x = P.car_step(x, C.U[k], p).x_next;\n"
        "  for (let i = 0; i < 6; i++) err = Math.max(err, Math.abs(x[i] - C.X[k][i]) / Math.max(1, Math.abs(C.X[k][i])));\n"
        "}\n"
        "console.log(JSON.stringify({err, n: C.U.length, names: Object.keys(P.signatures)}));\n")
    res = subprocess.run([node, str(driver)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["n"] == 5000 and out["err"] <= 1e-12, out
    assert {"coupled_step", "car_step", "car_diagnostics", "bridge_step", "bridge_response"} <= set(out["names"])


def test_stored_racing_line_is_the_one_of_the_current_default_circuit():
    """The browser tests drive tests/data/racing_line_default.json; it must still be the line of the
    embedded circuit (regenerate it as the module docstring says when the circuit changes)."""
    stored = json.loads(LINE.read_text())
    track = ocp.default_track()
    x, y = (np.asarray(stored["track"][k], dtype=float) for k in ("x_m", "y_m"))
    closed_length = float(np.hypot(x - np.roll(x, 1), y - np.roll(y, 1)).sum())
    assert closed_length == pytest.approx(track.length, rel=2e-3)
    assert stored["viaduct"]["s_start_m"] == pytest.approx(track.viaduct_start_s(120.0), abs=0.5)
    assert stored["status"] == "Solve_Succeeded" and stored["car"] == "seed"
