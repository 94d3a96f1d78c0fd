"""Benchmark of the browser demo: frame rate and per-frame costs in headless Chromium, and the
self-driving lap against the optimiser's (sim.js in node, no browser).

    python3 benchmarks/bench_demo.py                     # default circuit, 1400x900, 8 s of page time
    python3 benchmarks/bench_demo.py --track FILE.csv    # another track (its line solved or cached)
    python3 benchmarks/bench_demo.py --laps-only         # only the lap comparison (node)
    python3 benchmarks/bench_demo.py --taps              # steer taps and holds, assist on and off (node)
    python3 benchmarks/bench_demo.py --laps-only --edit 8:15,-25 --out edited.csv
        # the default circuit edited in the page's track editor (control point 8 moved 15 m east,
        # 25 m south), exported, solved and driven

The racing line comes from the line cache of ``mphub demo`` (solved once if missing, 3 m grid).
Page figures are medians of once-a-second samples; each per-frame cost is also given as a share of
the 16.7 ms frame at 60 fps. The lap comparison prints the self-driving laps, the optimiser's lap
time, and how far each lap went beyond the optimiser's limits (the car's centre ``width / 2``
inside each edge, the tyres at or below their peak slip angle).

Needs Playwright for Python, Debian's Chromium at /usr/bin/chromium, and node.
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import tempfile
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
FRAME_MS = 1000 / 60

LAPS_JS = r"""
const fs = require('fs'), vm = require('vm');
globalThis.window = globalThis;
for (const f of ['physics.js', 'data.js', 'racing_line.js', 'sim.js']) vm.runInThisContext(fs.readFileSync(process.argv[1] + '/' + f, 'utf8'));
const sim = new MphubSim.Sim(window.mphubPhysics, MPHUB_DATA, MPHUB_RACING_LINE, {stale: MPHUB_DATA.line_stale});
const t0 = Date.now();
while (sim.lapTimes.length < Number(process.argv[2]) && sim.t < 1000) sim.step();
process.stdout.write(JSON.stringify({laps: sim.lapTimes, onTrack: sim.lapsOnTrack, limits: sim.lapLimits,
  optimal: sim.optimalLap, stepM: sim.line.stepM, edgeMarginM: MPHUB_DATA.edge_margin_m,
  peakSlipRad: MPHUB_DATA.peak_slip_rad, msPerSimSecond: (Date.now() - t0) / sim.t}));
"""


TAPS_JS = r"""
const fs = require('fs'), vm = require('vm');
globalThis.window = globalThis;
for (const f of ['physics.js', 'data.js', 'racing_line.js', 'sim.js']) vm.runInThisContext(fs.readFileSync(process.argv[1] + '/' + f, 'utf8'));
// the car on the default circuit's main straight, on tarmac and without barriers, keys as inputs
function car(assist) {
  const s = new MphubSim.Sim(window.mphubPhysics, MPHUB_DATA, MPHUB_RACING_LINE, {assist});
  s.reset('manual'); s.hitBarrier = () => {}; s.pGrassIf = () => s.pCar; return s;
}
function accelerate(s, v) {
  s.input.throttle = 1;
  while (s.speed() < v && s.t < 60) { s.step(); if (s.rpm() > 7500 && s.gear < 6) s.shift(1); }
  s.input.throttle = 0;
}
function run(s, seconds, track) { for (let k = Math.round(seconds / s.dt); k > 0; k--) { s.step(); track(s); } }
const rows = [];
for (const [kind, v, T] of [['tap', 40, 0.15], ['tap', 24.4, 0.35], ['tap', 40, 0.5], ['tap', 30, 1.0], ['hold', 40, 3.0], ['hold', 60, 2.0]]) {
  for (const assist of [true, false]) {
    const s = car(assist); accelerate(s, v);
    let maxBeta = 0, maxSteer = 0;
    const track = (c) => { maxBeta = Math.max(maxBeta, Math.abs(c.sideSlip())); maxSteer = Math.max(maxSteer, Math.abs(c.u[0])); };
    s.input.steer = 1; run(s, T, track);
    if (kind === 'tap') { s.input.steer = 0; run(s, 3.0, track); }
    rows.push({kind, v, T, assist, maxBetaRad: maxBeta, maxSteerDeg: maxSteer * 180 / Math.PI,
               endBetaRad: s.sideSlip(), endYawRadps: s.x[5], spun: maxBeta > Math.PI / 2});
  }
}
process.stdout.write(JSON.stringify(rows));
"""


def build_site(folder: Path, track_arg: str | None, car_arg: str = "seed") -> Path:
    """The demo of the car ``car_arg`` on ``track_arg`` (default circuit if None) with its optimal line."""
    import ocp
    from codegen import web
    from mphub_sym import car_by_name
    from mphub_sym.cli.demo import racing_line_for
    track = ocp.default_track() if track_arg is None else ocp.load_track(track_arg)
    doc, _ = racing_line_for(track, car_by_name(car_arg), 3.0, label=str(car_arg))
    web.build(folder, doc)
    return folder


def edited_track(site: Path, edit: str, out: Path) -> Path:
    """Move one control point of the page's track editor (``INDEX:DX,DY`` in metres) and save the
    editor's CSV export to ``out``."""
    from playwright.sync_api import sync_playwright

    from codegen.web import CHROMIUM_ARGS
    index, move = edit.split(":")
    dx, dy = (float(v) for v in move.split(","))
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS))
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900}, accept_downloads=True)
            page.goto((site / "index.html").as_uri())
            page.wait_for_function("window.mphub !== undefined")
            page.keyboard.press("k")
            page.evaluate(f"(() => {{ const e = window.mphub.editor; e.pts[{int(index)}][0] += {dx}; "
                          f"e.pts[{int(index)}][1] += {dy}; e.rebuild(); }})()")
            with page.expect_download() as dl:
                page.click("#ed-export")
            dl.value.save_as(out)
        finally:
            browser.close()
    return out


def page_figures(site: Path, seconds: int, width: int, height: int) -> dict:
    """Median fps, physics and per-part ms per frame, and the flow panel's ms per step."""
    from playwright.sync_api import sync_playwright

    from codegen.web import CHROMIUM_ARGS
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS))
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto((site / "index.html").as_uri())
            page.wait_for_function("window.mphub !== undefined && window.mphub.state().t >= 2", timeout=60_000)
            page.evaluate("Object.keys(window.mphub.prof).forEach((k) => { window.mphub.prof[k] = 0; })")
            fps, phys, flow = [], [], []
            for k in range(seconds):
                t = page.evaluate("window.mphub.state().t")
                page.wait_for_function(f"window.mphub.state().t >= {t + 1.0}", timeout=60_000)
                st = page.evaluate("window.mphub.state()")
                fps.append(st["fps"])
                phys.append(st["physicsMsPerFrame"])
                flow.append(page.evaluate("window.mphub.flowStats()")["msPerStep"])
            prof = page.evaluate("window.mphub.prof")
        finally:
            browser.close()
    n = max(prof.pop("n"), 1)
    return {"fps": statistics.median(fps), "physics_ms": statistics.median(phys),
            "flow_ms_per_step": statistics.median(flow), "parts_ms": {k: v / n for k, v in prof.items()}}


def lap_figures(site: Path, laps: int) -> dict:
    node = shutil.which("node")
    if node is None:
        raise SystemExit("bench_demo: node is needed for the lap comparison")
    out = subprocess.run([node, "-e", LAPS_JS, str(site), str(laps)], capture_output=True, text=True,
                         check=True, timeout=600)
    return json.loads(out.stdout)


def tap_figures(site: Path) -> list:
    node = shutil.which("node")
    if node is None:
        raise SystemExit("bench_demo: node is needed for the tap scenarios")
    out = subprocess.run([node, "-e", TAPS_JS, str(site)], capture_output=True, text=True, check=True, timeout=600)
    return json.loads(out.stdout)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--track", help="track name or CSV (default: the default circuit)")
    parser.add_argument("--car", default="seed", help="car: seed, tum-racecar or a .toml file (default seed)")
    parser.add_argument("--seconds", type=int, default=8, help="page samples, one per simulated second")
    parser.add_argument("--laps", type=int, default=2, help="self-driving laps in node")
    parser.add_argument("--size", default="1400x900", help="viewport WIDTHxHEIGHT")
    parser.add_argument("--laps-only", action="store_true", help="skip the browser figures")
    parser.add_argument("--taps", action="store_true", help="only the steer taps and holds (node)")
    parser.add_argument("--edit", metavar="INDEX:DX,DY", help="drive the track edited in the page's editor")
    parser.add_argument("--out", default="edited.csv", help="where --edit saves the edited track")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        site = build_site(Path(tmp) / "demo", args.track, args.car)
        if args.taps:
            rows = tap_figures(site)
            if args.json:
                print(json.dumps(rows))
                return 0
            for r in rows:
                what = f"{r['kind']} of {r['T']:.2f} s at {r['v']:.1f} m/s"
                print(f"{what:<26} assist {'on ' if r['assist'] else 'off'}: steer up to {r['maxSteerDeg']:.2f} deg, "
                      f"|side-slip| up to {r['maxBetaRad']:.3f} rad" + (", spun" if r["spun"] else
                      f", at the end side-slip {r['endBetaRad']:+.3f} rad, yaw rate {r['endYawRadps']:+.3f} rad/s"))
            return 0
        if args.edit:
            csv = edited_track(site, args.edit, Path(args.out).resolve())
            print(f"edited track written to {csv}")
            site = build_site(Path(tmp) / "edited", str(csv), args.car)
        result = {"laps": lap_figures(site, args.laps)}
        if not args.laps_only:
            result["page"] = page_figures(site, args.seconds, width, height)
    if args.json:
        print(json.dumps(result))
        return 0
    if "page" in result:
        pg = result["page"]
        print(f"page {width}x{height}: {pg['fps']:.0f} fps (median), physics {pg['physics_ms']:.2f} ms/frame "
              f"({100 * pg['physics_ms'] / FRAME_MS:.1f} % of a 60 fps frame), flow panel {pg['flow_ms_per_step']:.2f} ms/step")
        print("  per frame: " + ", ".join(f"{k} {v:.2f} ms ({100 * v / FRAME_MS:.1f} %)" for k, v in pg["parts_ms"].items()))
    lp = result["laps"]
    opt = lp["optimal"]
    print(f"optimiser: {opt:.3f} s on its {lp['stepM']:.2f} m grid (car centre {lp['edgeMarginM']:.2f} m inside "
          f"the edges, tyres within peak slip)" if opt else "no optimal line (centre-line fallback)")
    for k, (lap, lim) in enumerate(zip(lp["laps"], lp["limits"])):
        ratio = f", {lap / opt:.5f} x optimiser ({lap - opt:+.3f} s)" if opt else ""
        print(f"self-driving lap {k + 1}: {lap:.3f} s{ratio}; up to {max(0.0, lim['beyondMarginM']):.2f} m past the "
              f"optimiser's margin, slip up to {max(0.0, lim['slipOverRad']) * 57.29578:.1f} deg past the peak")
    print(f"node: {lp['msPerSimSecond']:.1f} ms per simulated second")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
