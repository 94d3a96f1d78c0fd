"""Benchmark of the aero flow panel (codegen/web/static/flow.js) in headless Chromium.

Opens ``flow_bench.html`` from ``file://`` and prints the median cost of one solver step
(ms/step) and of the live panel's work per animation frame, for each grid size::

    python3 benchmarks/bench_flow.py [--sizes 128x64,256x128] [--repeats 3]

Needs Playwright for Python and Debian's Chromium at /usr/bin/chromium.
"""
from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

BENCH_PAGE = Path(__file__).resolve().parents[1] / "codegen" / "web" / "static" / "flow_bench.html"
CHROMIUM = "/usr/bin/chromium"


def run_page(page, nx, ny, steps, speed, beta, v_max):
    """Load the bench page for one grid and return its solver and panel results (dicts)."""
    url = f"{BENCH_PAGE.as_uri()}?vmax={v_max}&nx={nx}&ny={ny}&steps={steps}&speed={speed}&beta={beta}"
    page.goto(url)
    page.wait_for_function("window.benchFrames !== undefined", timeout=120_000)
    return page.evaluate("window.benchResult"), page.evaluate("window.benchFrames")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="128x64,256x128", help="comma-separated NXxNY grids")
    parser.add_argument("--steps", type=int, default=300, help="timed solver steps per run")
    parser.add_argument("--repeats", type=int, default=3, help="page loads per grid (median of medians)")
    parser.add_argument("--speed", type=float, default=None, help="car speed in m/s (default: the seed car's v_max)")
    parser.add_argument("--beta", type=float, default=0.1, help="side-slip angle in rad")
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    from codegen.web import CHROMIUM_ARGS
    from mphub_sym.flow_reference import V_MAX_MPS
    speed = V_MAX_MPS if args.speed is None else args.speed

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS))
        page = browser.new_page()
        print(f"{'grid':>9} {'ms/step':>8} {'p90':>6} {'cycles':>6} {'max div/U':>10} {'panel ms/frame':>14} {'fps':>5}")
        for size in args.sizes.split(","):
            nx, ny = (int(s) for s in size.lower().split("x"))
            runs = [run_page(page, nx, ny, args.steps, speed, args.beta, V_MAX_MPS) for _ in range(args.repeats)]
            med = statistics.median(r["msPerStepMedian"] for r, _ in runs)
            p90 = statistics.median(r["msPerStepP90"] for r, _ in runs)
            cyc = statistics.median(r["cyclesMedian"] for r, _ in runs)
            div = max(r["worstRelativeDivergence"] for r, _ in runs)
            work = statistics.median(f["medianPanelWorkMs"] for _, f in runs)
            fps = statistics.median(f["fps"] for _, f in runs)
            print(f"{nx:>4}x{ny:<4} {med:8.3f} {p90:6.2f} {cyc:6.0f} {div:10.2e} {work:14.2f} {fps:5.0f}")
        print(json.dumps({"userAgent": runs[-1][0]["userAgent"]}))
        browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
