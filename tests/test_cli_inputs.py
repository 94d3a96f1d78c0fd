"""Every bad input through the real ``mphub`` command in a subprocess: refused before any work
with one line ``mphub CMD: ...`` naming the problem, exit status 2, no traceback, and an earlier
converged result in ``--out`` left byte for byte as it was. Then Ctrl-C (a real SIGINT) during
``mphub lap`` and ``mphub demo``: exit 130, earlier results unchanged, no half-written file.

Reference: the rules of ``mphub_sym/cli/rules.py`` (exit codes 0/1/2/3/130, validation before work)
and ``mphub_sym/atomic.py`` (results published as a whole, unconverged to ``OUT/unconverged``).
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

LINE = Path(__file__).parent / "data" / "racing_line_default.json"


def _env(cache: Path, **extra) -> dict:
    env = dict(os.environ, MPHUB_CACHE_DIR=str(cache), MPLBACKEND="Agg")
    env.update(extra)
    return env


def mphub(args, env, timeout=300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mphub_sym.cli", *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=timeout, **kw)


def snapshot(folder: Path) -> dict:
    """Every file below ``folder`` (relative path -> SHA-256), hidden ones included."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def leftovers(parent: Path) -> list[str]:
    """Staging folders or temporary files left beside or inside results."""
    return [str(p) for p in parent.rglob("*") if ".mphub-" in p.name or p.name.endswith(".tmp")]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A cache folder, an earlier converged lap and demo, and a collection of bad input files."""
    root = tmp_path_factory.mktemp("cli")
    cache = root / "cache"
    env = _env(cache)
    lap = root / "lap_out"
    res = mphub(["lap", "--step", "10", "--out", lap, "--quiet"], env)
    assert res.returncode == 0, res.stderr
    demo = root / "demo_out"
    res = mphub(["demo", "--step", "10", "--out", demo, "--quiet"], env)
    assert res.returncode == 0, res.stderr
    f = root / "files"
    f.mkdir()
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)

    def csv(name, rows, header="# x_m,y_m,w_tr_right_m,w_tr_left_m\n", mode="w"):
        (f / name).write_text(header + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")

    ring = [(200 * np.cos(a), 120 * np.sin(a), 5, 5) for a in t]
    csv("ring.csv", ring)
    (f / "ring_bom.csv").write_bytes(b"\xef\xbb\xbf" + (f / "ring.csv").read_bytes())
    csv("three_points.csv", ring[:3])
    csv("nan.csv", ring[:10] + [(1, "nan", 5, 5)] + ring[11:])
    csv("word.csv", ring[:10] + [(1, "abc", 5, 5)] + ring[11:])
    csv("five_columns.csv", ring[:5] + [(1, 2, 3, 4, 5)] + ring[6:])
    csv("negative_width.csv", ring[:5] + [(ring[5][0], ring[5][1], -5, 5)] + ring[6:])
    csv("narrow.csv", [(x, y, 0.5, 0.5) for x, y, _, _ in ring])
    csv("figure_eight.csv", [(200 * np.sin(a), 100 * np.sin(2 * a), 3, 3) for a in t])
    csv("km.csv", [(0.2 * np.cos(a), 0.12 * np.sin(a), 6, 6) for a in t])
    csv("huge.csv", ring[:5] + [(1e300, 0, 5, 5)] + ring[6:])
    csv("long_field.csv", ring[:5] + [("1" * 140_000, 0, 5, 5)] + ring[6:])
    (f / "latin1.csv").write_bytes((f / "ring.csv").read_bytes().replace(b"# x_m", "# x_m é".encode("latin-1")))
    (f / "empty.csv").write_text("")
    big = [(20_000 / (2 * np.pi) * np.cos(a), 20_000 / (2 * np.pi) * np.sin(a), 6, 6)
           for a in np.linspace(0, 2 * np.pi, 4000, endpoint=False)]
    csv("twenty_km.csv", big)
    (f / "folder.csv").mkdir()
    toml = {
        "both.toml": 'base = "seed"\nm = 1200\n[car]\nm = 1300\n',
        "table.toml": 'base = "seed"\n[engine]\npower = 3\n',
        "bool.toml": 'm = true\n',
        "negative.toml": 'm = -5\n',
        "syntax.toml": 'm = \n',
        "unknown_key.toml": 'mass = 1200\n',
        "speeds.toml": 'v_min = 50\nv_max = 40\n',
        "string.toml": 'm = "heavy"\n',
    }
    for name, text in toml.items():
        (f / name).write_text(text)
    (f / "car_dir.toml").mkdir()
    doc = json.loads((lap / "racing_line.json").read_text())
    (f / "no_line.json").write_text(json.dumps({k: v for k, v in doc.items() if k != "line"}))
    (f / "list.json").write_text("[1, 2, 3]")
    short = json.loads(json.dumps(doc))
    short["line"]["vx_mps"] = short["line"]["vx_mps"][:-5]
    (f / "short.json").write_text(json.dumps(short))
    nan = json.loads(json.dumps(doc))
    nan["line"]["vx_mps"][3] = float("nan")
    (f / "nan.json").write_text(json.dumps(nan))
    (f / "not_json.json").write_text("{schema: racing line")
    other = json.loads(json.dumps(doc))
    other["line"]["s_m"] = [5 * v for v in other["line"]["s_m"]]
    (f / "other_track.json").write_text(json.dumps(other))
    (f / "a_file").write_text("not a folder")
    (f / "foreign").mkdir()
    (f / "foreign" / "thesis.tex").write_text("my thesis")
    (f / "clash").mkdir()                                   # a user's file named like one a lap writes
    (f / "clash" / "racing_line.csv").write_text("my own line")
    (f / "clash_dir" / "summary.json").mkdir(parents=True)  # a folder named like a file we write
    (f / "clash_link").mkdir()
    os.symlink(f / "a_file", f / "clash_link" / "racing_line.json")
    (f / "clash_unconverged").mkdir()
    (f / "clash_unconverged" / "unconverged").write_text("a file where our sub-folder goes")
    (f / "mine.fmu").write_text("my own file, not an FMU")
    (f / "notes2.txt").write_text("my notes, not a screenshot")
    (f / "notes.png").write_text("my notes, named like a picture")
    os.mkfifo(f / "fifo.png")                               # not a regular file (a device, a pipe)
    (f / "clash_link_demo").mkdir()
    os.symlink(f / "a_file", f / "clash_link_demo" / "data.js")
    res = mphub(["codegen", "--out", root / "codegen_out"], env)
    assert res.returncode == 0, res.stderr
    os.symlink(f / "nowhere", f / "dangling")
    shim = f / "no_playwright"
    (shim / "playwright").mkdir(parents=True)
    (shim / "playwright" / "__init__.py").write_text("raise ImportError('no playwright here')\n")
    return {"root": root, "env": env, "lap": lap, "demo": demo, "files": f, "codegen": root / "codegen_out",
            "lap_before": snapshot(lap), "demo_before": snapshot(demo), "codegen_before": snapshot(root / "codegen_out"),
            "files_before": snapshot(f)}


F = "{files}"
# (id, command line, text the one-line message must contain); every case expects exit 2
LAP_CASES = [
    ("step zero", ["lap", "--step", "0"], "--step"),
    ("step negative", ["lap", "--step", "-3"], "--step"),
    ("step nan", ["lap", "--step", "nan"], "must be a number"),
    ("step inf", ["lap", "--step", "inf"], "finite"),
    ("step huge", ["lap", "--step", "1e6"], "between 0.5 m and 20 m"),
    ("step tiny", ["lap", "--step", "0.01"], "between 0.5 m and 20 m"),
    ("step word", ["lap", "--step", "abc"], "must be a number"),
    ("rate zero", ["lap", "--rate", "0"], "between 1 Hz and 10000 Hz"),
    ("rate negative", ["lap", "--rate", "-100"], "between 1 Hz and 10000 Hz"),
    ("rate absurd", ["lap", "--rate", "1e6"], "between 1 Hz and 10000 Hz"),
    ("rate inf", ["lap", "--rate", "inf"], "finite"),
    ("rate nan", ["lap", "--rate", "nan"], "must be a number"),
    ("rate word", ["lap", "--rate", "fast"], "must be a number"),
    ("kinds unknown", ["lap", "--sensitivities", "--kinds", "setup,weather"], "unknown parameter kind 'weather'"),
    ("kinds without sensitivities", ["lap", "--kinds", "setup"], "needs --sensitivities"),
    ("max-iter negative", ["lap", "--max-iter", "-1"], "--max-iter"),
    ("max-iter fraction", ["lap", "--max-iter", "1.5"], "whole number"),
    ("smoothing negative", ["lap", "--smoothing", "-1"], "--smoothing"),
    ("smoothing nan", ["lap", "--smoothing", "nan"], "--smoothing"),
    ("unknown option", ["lap", "--stepp", "3"], "unrecognized arguments"),
    ("too many intervals", ["lap", "--track", F + "/twenty_km.csv", "--step", "0.5"], "GB of memory"),
    ("out is a file", ["lap", "--out", F + "/a_file"], "is a file"),
    ("out is a device", ["lap", "--out", "/dev/null"], "not a folder"),
    ("out dangling link", ["lap", "--out", F + "/dangling"], "symbolic link to nothing"),
    ("out unwritable", ["lap", "--out", "/proc/mphub-results"], "cannot be written"),
    ("out empty", ["lap", "--out", ""], "--out is empty"),
    ("out holds a user's racing_line.csv", ["lap", "--out", F + "/clash"], "holds racing_line.csv, which is not"),
    ("out holds a folder summary.json", ["lap", "--out", F + "/clash_dir"], "holds summary.json, which is not"),
    ("out holds a link racing_line.json", ["lap", "--out", F + "/clash_link"], "holds racing_line.json, which"),
    ("out holds a file unconverged", ["lap", "--out", F + "/clash_unconverged"], "holds unconverged, which"),
    ("out holds a demo", ["lap", "--out", "{demo}"], "another kind: mphub demo"),
    ("out holds C code", ["lap", "--out", "{codegen}"], "another kind: mphub codegen"),
    ("track missing", ["lap", "--track", F + "/missing.csv"], "missing.csv: no such file"),
    ("track is a folder", ["lap", "--track", F + "/folder.csv"], "is a directory"),
    ("track unknown name", ["lap", "--track", "Spaa"], "did you mean"),
    ("track three points", ["lap", "--track", F + "/three_points.csv"], "at least 4 distinct"),
    ("track nan", ["lap", "--track", F + "/nan.csv"], "not a finite number"),
    ("track word", ["lap", "--track", F + "/word.csv"], "not a number"),
    ("track five columns", ["lap", "--track", F + "/five_columns.csv"], "3 or 4 columns"),
    ("track negative width", ["lap", "--track", F + "/negative_width.csv"], "must be positive"),
    ("track narrower than the car", ["lap", "--track", F + "/narrow.csv"], "not wider than the car"),
    ("track crosses itself", ["lap", "--track", F + "/figure_eight.csv"], "intersects itself"),
    ("track in km", ["lap", "--track", F + "/km.csv"], "in km"),
    ("track 1e300", ["lap", "--track", F + "/huge.csv"], "the format is in metres"),
    ("track 140 kB field", ["lap", "--track", F + "/long_field.csv"], "long_field.csv:"),
    ("track not UTF-8", ["lap", "--track", F + "/latin1.csv"], "not UTF-8"),
    ("track empty file", ["lap", "--track", F + "/empty.csv"], "no track points"),
    ("car is a folder", ["lap", "--car", F + "/car_dir.toml"], "is a directory"),
    ("car empty", ["lap", "--car", ""], "--car is empty: use one of seed, tum-racecar"),
    ("track empty", ["lap", "--track", ""], "--track: track file is empty: name a file"),
    ("car missing", ["lap", "--car", F + "/missing.toml"], "no such file"),
    ("car flat and table", ["lap", "--car", F + "/both.toml"], "not both"),
    ("car unknown table", ["lap", "--car", F + "/table.toml"], "unknown table [engine]"),
    ("car boolean mass", ["lap", "--car", F + "/bool.toml"], "bool.toml:1: m must be a number"),
    ("car negative mass", ["lap", "--car", F + "/negative.toml"], "negative.toml:1:"),
    ("car TOML syntax", ["lap", "--car", F + "/syntax.toml"], "line 1"),
    ("car unknown key", ["lap", "--car", F + "/unknown_key.toml"], "unknown car parameter 'mass'"),
    ("car string value", ["lap", "--car", F + "/string.toml"], "must be a number"),
    ("car speeds", ["lap", "--car", F + "/speeds.toml"], "v_min"),
    ("car unknown name", ["lap", "--car", "formula-e"], "unknown car"),
    ("warm start folder", ["lap", "--warm-start", F + "/folder.csv"], "is a directory"),
    ("warm start missing", ["lap", "--warm-start", F + "/nothing.json"], "no such file"),
    ("warm start without line", ["lap", "--warm-start", F + "/no_line.json"], "missing 'line'"),
    ("warm start list", ["lap", "--warm-start", F + "/list.json"], "JSON object"),
    ("warm start short arrays", ["lap", "--warm-start", F + "/short.json"], "vx_mps"),
    ("warm start nan", ["lap", "--warm-start", F + "/nan.json"], "non-finite"),
    ("warm start not JSON", ["lap", "--warm-start", F + "/not_json.json"], "not JSON"),
    ("warm start other track", ["lap", "--warm-start", F + "/other_track.json"], "another track"),
]
DEMO_CASES = [
    ("demo port too big", ["demo", "--port", "70000", "--serve"], "--port"),
    ("demo port negative", ["demo", "--port", "-1", "--serve"], "--port"),
    ("demo step zero", ["demo", "--step", "0"], "--step"),
    ("demo out is a file", ["demo", "--out", F + "/a_file"], "is a file"),
    ("demo out holds a lap", ["demo", "--out", "{lap}"], "another kind: mphub lap"),
    ("demo out holds a user's data.js", ["demo", "--out", F + "/clash_link_demo"], "holds data.js, which is not"),
    ("handling out holds a lap", ["handling", "--out", "{lap}"], "another kind: mphub lap"),
    ("compare out holds a lap", ["compare", "{lap}", "{lap}", "--labels", "a", "b", "--out", "{lap}"],
     "another kind: mphub lap"),
    ("codegen out holds a lap", ["codegen", "--out", "{lap}"], "another kind: mphub lap"),
    ("codegen out holds a demo", ["codegen", "--out", "{demo}"], "another kind: mphub demo"),
    ("fmu out is a user's file", ["fmu", "--out", F + "/mine.fmu"], "not an FMU written by mphub fmu"),
    ("demo track missing", ["demo", "--track", F + "/missing.csv"], "missing.csv: no such file"),
    ("demo screenshot folder missing", ["demo", "--screenshot", F + "/nowhere/shot.png"], "does not exist"),
    ("demo chromium missing", ["demo", "--screenshot", F + "/shot.png", "--chromium", "/no/chromium"], "--chromium"),
    ("demo screenshot unwritable", ["demo", "--screenshot", "/proc/mphub-shot.png"], "cannot be written"),
    ("demo screenshot over its index", ["demo", "--screenshot", "{demo}/index.html"], "must end in .png"),
    # --step 10: the world's line, from the cache, so that a regression fails in seconds instead of solving
    ("demo screenshot not .png", ["demo", "--step", "10", "--screenshot", F + "/notes2.txt"], "must end in .png"),
    ("demo screenshot a user's file", ["demo", "--step", "10", "--screenshot", F + "/notes.png"], "is not a PNG"),
    ("demo screenshot a FIFO", ["demo", "--step", "10", "--screenshot", F + "/fifo.png"], "not a regular file"),
    ("demo screenshot empty", ["demo", "--step", "10", "--screenshot", ""], "--screenshot is empty"),
    ("demo chromium without screenshot", ["demo", "--step", "10", "--chromium", "/no/chromium"], "needs --screenshot"),
    ("demo port without serve", ["demo", "--step", "10", "--port", "80"], "needs --serve"),
    ("codegen dt nan", ["codegen", "--out", F + "/c", "--dt", "nan"], "--dt"),
    ("codegen dt negative", ["codegen", "--out", F + "/c", "--dt", "-1"], "--dt"),
    ("codegen dt zero", ["codegen", "--out", F + "/c", "--dt", "0"], "--dt"),
    ("codegen dt 1e-300", ["codegen", "--out", F + "/c", "--dt", "1e-300"], "between 1e-06 s and 0.1 s"),
    ("codegen dt above 0.1 s", ["codegen", "--out", F + "/c", "--dt", "0.2"], "between 1e-06 s and 0.1 s"),
    ("fmu dt 1e-300", ["fmu", "--out", F + "/tiny.fmu", "--dt", "1e-300"], "between 1e-06 s and 0.1 s"),
    ("fmu dt above 0.1 s", ["fmu", "--out", F + "/big.fmu", "--dt", "0.2"], "between 1e-06 s and 0.1 s"),
    ("codegen unknown function", ["codegen", "--out", F + "/c", "--function", "car_stepp"], "no registry Function"),
    ("codegen out is a file", ["codegen", "--out", F + "/a_file"], "is a file"),
    ("codegen out unwritable", ["codegen", "--out", "/proc/mphub-c"], "cannot be written"),
    ("codegen out under a file", ["codegen", "--out", F + "/a_file/c"], "is not a folder"),
    ("bench repeats zero", ["bench", "--repeats", "0"], "--repeats"),
    ("car show unknown", ["car", "--show", "formula-e"], "--show"),
]


def _fill(argv, world):
    return [a.format(files=world["files"], lap=world["lap"], demo=world["demo"], codegen=world["codegen"])
            for a in argv]


@pytest.mark.parametrize("argv, needle", [c[1:] for c in LAP_CASES + DEMO_CASES],
                         ids=[c[0] for c in LAP_CASES + DEMO_CASES])
def test_bad_input_is_one_line_exit_2_and_nothing_changes(world, argv, needle):
    argv = _fill(argv, world)
    if "--out" not in argv and argv[0] in ("lap", "demo"):
        argv += ["--out", world[argv[0]]]
    res = mphub(argv, world["env"])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2, (res.returncode, res.stdout[-500:], res.stderr[-2000:])
    assert "Traceback" not in res.stderr
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"mphub {argv[0]}: "), lines[0]
    assert needle in lines[0], lines[0]
    assert "np.float64" not in lines[0]
    assert snapshot(world["lap"]) == world["lap_before"]
    assert snapshot(world["demo"]) == world["demo_before"]
    assert snapshot(world["codegen"]) == world["codegen_before"]
    assert snapshot(world["files"]) == world["files_before"]
    assert leftovers(world["root"]) == []


def test_there_are_at_least_forty_bad_inputs():
    assert len(LAP_CASES) + len(DEMO_CASES) >= 40


def test_screenshot_without_playwright_is_refused_up_front(world):
    env = dict(world["env"], PYTHONPATH=os.pathsep.join([str(world["files"] / "no_playwright"),
                                                        os.environ.get("PYTHONPATH", "")]))
    res = mphub(["demo", "--out", world["demo"], "--screenshot", world["files"] / "shot.png"], env)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.count("\n") == 1 and "Playwright" in res.stderr and "'.[browser]'" in res.stderr, res.stderr
    assert snapshot(world["demo"]) == world["demo_before"]


def test_a_screenshot_replaces_an_earlier_png_and_keeps_the_files_beside_it(world, tmp_path):
    """An existing PNG (a screenshot of an earlier run) is what --screenshot may replace."""
    shot, notes = tmp_path / "shot.png", tmp_path / "notes.txt"
    shot.write_bytes(b"\x89PNG\r\n\x1a\n an earlier screenshot")
    notes.write_text("my notes")
    res = mphub(["demo", "--step", "10", "--out", tmp_path / "demo", "--quiet", "--screenshot", shot], world["env"])
    assert res.returncode == 0, res.stderr
    assert _png_complete(shot) and notes.read_text() == "my notes"


def test_a_bom_track_and_the_loading_options_are_accepted(world, tmp_path):
    res = mphub(["lap", "--track", world["files"] / "ring_bom.csv", "--step", "20", "--out", tmp_path / "a",
                 "--no-plots", "--quiet"], world["env"])
    assert res.returncode == 0, res.stderr
    res = mphub(["lap", "--track", world["files"] / "figure_eight.csv", "--allow-crossings", "--step", "20",
                 "--max-iter", "0", "--out", tmp_path / "b", "--no-plots", "--quiet"], world["env"])
    assert res.returncode == 1, res.stderr                 # accepted; 0 iterations cannot converge
    assert (tmp_path / "b" / "unconverged" / "summary.json").is_file()


def test_an_unconverged_rerun_keeps_the_converged_result_and_writes_beside_it(world, tmp_path):
    import shutil
    out = tmp_path / "lap"
    shutil.copytree(world["lap"], out)
    before = snapshot(out)
    res = mphub(["lap", "--step", "10", "--max-iter", "3", "--out", out, "--quiet"], world["env"])
    assert res.returncode == 1, res.stderr
    after = snapshot(out)
    assert {k: v for k, v in after.items() if not k.startswith("unconverged/")} == before
    summary = json.loads((out / "unconverged" / "summary.json").read_text())
    assert summary["converged"] is False and summary["status"] == "Maximum_Iterations_Exceeded"
    assert {"racing_line.json", "racing_line.csv", "gg.png"} <= {p.name for p in (out / "unconverged").iterdir()}
    # a converged run replaces the whole result, the old unconverged one included
    res = mphub(["lap", "--step", "10", "--out", out, "--quiet", "--no-plots"], world["env"])
    assert res.returncode == 0
    assert sorted(p.name for p in out.iterdir()) == [".mphub_manifest.json", "racing_line.csv", "racing_line.json",
                                                     "summary.json"]


def test_a_warm_start_inside_the_output_folder_is_read_first_and_said(world, tmp_path):
    import shutil
    out = tmp_path / "lap"
    shutil.copytree(world["lap"], out)
    res = mphub(["lap", "--step", "10", "--out", out, "--warm-start", out / "racing_line.json", "--quiet",
                 "--no-plots"], world["env"])
    assert res.returncode == 0, res.stderr
    assert "lies in the output folder" in res.stderr


def _png_complete(path: Path) -> bool:
    data = path.read_bytes()
    return data.startswith(b"\x89PNG") and data.endswith(b"IEND\xaeB`\x82")


def _interrupt(argv, env, after: str, signals: int = 1, timeout=300):
    """Run ``mphub argv``, send SIGINT ``signals`` times once ``after`` appears on its output."""
    p = subprocess.Popen([sys.executable, "-m", "mphub_sym.cli", *map(str, argv)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    seen, early_err = [], []
    for line in p.stdout:
        seen.append(line)
        if after in line:
            p.send_signal(signal.SIGINT)
            if signals == 2:             # the second once the first has been handled (signals coalesce)
                for err_line in p.stderr:
                    early_err.append(err_line)
                    if "interrupted:" in err_line:
                        break
                p.send_signal(signal.SIGINT)
            break
    out, err = p.communicate(timeout=timeout)
    return p.returncode, "".join(seen) + out, "".join(early_err) + err


@pytest.mark.parametrize("signals", [1, 2], ids=["once", "twice"])
def test_ctrl_c_during_mphub_lap_keeps_the_converged_result(world, tmp_path, signals):
    import shutil
    out = tmp_path / "lap"
    shutil.copytree(world["lap"], out)
    before = snapshot(out)
    rc, stdout, stderr = _interrupt(["lap", "--step", "3", "--out", out], world["env"], "iter    1", signals)
    assert rc == 130, (stdout[-1000:], stderr)
    assert "Traceback" not in stderr
    after = snapshot(out)
    assert {k: v for k, v in after.items() if not k.startswith("unconverged/")} == before
    if signals == 1:                     # the best iterate kept as unconverged, complete
        summary = json.loads((out / "unconverged" / "summary.json").read_text())
        assert summary["converged"] is False and summary["stopped"] is True
        json.loads((out / "unconverged" / "racing_line.json").read_text())
        for png in (out / "unconverged").glob("*.png"):
            assert _png_complete(png), png
    else:                                # aborted at once: nothing new at all
        assert after == before
    assert leftovers(tmp_path) == []


def test_ctrl_c_during_mphub_demo_exits_130_and_writes_nothing(world, tmp_path):
    import shutil
    out = tmp_path / "demo"
    shutil.copytree(world["demo"], out)
    before = snapshot(out)
    rc, stdout, stderr = _interrupt(["demo", "--resolve", "--step", "3", "--out", out], world["env"], "iter    0")
    assert rc == 130, (stdout[-1000:], stderr)
    assert snapshot(out) == before
    assert "nothing was written" in stderr and "Traceback" not in stderr
    assert leftovers(tmp_path) == []


def test_a_track_too_short_for_the_viaduct_gets_a_lap_and_a_demo_without_it(world, tmp_path):
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    csv = tmp_path / "small_ring.csv"
    csv.write_text("\n".join(f"{35 * np.cos(a):.4f},{25 * np.sin(a):.4f},5,5" for a in t) + "\n")
    res = mphub(["lap", "--track", csv, "--step", "5", "--out", tmp_path / "lap", "--no-plots", "--quiet"],
                world["env"])
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "lap" / "racing_line.json").read_text())["viaduct"] is None
    res = mphub(["demo", "--track", csv, "--step", "5", "--out", tmp_path / "demo", "--quiet"], world["env"])
    assert res.returncode == 0, res.stderr
    assert "too short for the 120 m viaduct" in res.stdout
    assert json.loads((tmp_path / "demo" / "racing_line.json").read_text())["viaduct"] is None


# ---------------------------------------------------------------- the user's files in a result folder
def _users_files(folder: Path) -> dict:
    """A user's note and a subfolder of their own, put into ``folder``; returns their snapshot."""
    (folder / "notes.txt").write_text("my notes")
    (folder / "mine").mkdir()
    (folder / "mine" / "data.csv").write_text("1,2,3\n")
    return {k: v for k, v in snapshot(folder).items() if k == "notes.txt" or k.startswith("mine/")}


def _manifest(folder: Path) -> dict:
    return json.loads((folder / ".mphub_manifest.json").read_text())


def test_a_lap_rerun_keeps_the_users_files_and_replaces_only_its_own(world, tmp_path):
    import shutil
    out = tmp_path / "lap"
    shutil.copytree(world["lap"], out)
    mine = _users_files(out)
    assert _manifest(out)["kind"] == "mphub.lap_summary/1"
    res = mphub(["lap", "--step", "10", "--max-iter", "3", "--out", out, "--quiet", "--no-plots"], world["env"])
    assert res.returncode == 1, res.stderr
    res = mphub(["lap", "--step", "10", "--out", out, "--quiet", "--no-plots"], world["env"])
    assert res.returncode == 0, res.stderr
    after = snapshot(out)
    assert {k: after[k] for k in mine} == mine
    assert not (out / "gg.png").exists() and not (out / "unconverged").exists()   # the old result's files
    assert sorted(_manifest(out)["files"]) == ["racing_line.csv", "racing_line.json", "summary.json"]
    assert "wrote racing_line.csv, racing_line.json, summary.json to" in res.stdout and "--no-plots" in res.stdout
    assert leftovers(tmp_path) == []


def test_a_first_lap_into_a_folder_of_other_files_keeps_them(world, tmp_path):
    out = tmp_path / "project"
    out.mkdir()
    mine = _users_files(out)
    res = mphub(["lap", "--step", "10", "--max-iter", "3", "--out", out, "--quiet", "--no-plots"], world["env"])
    assert res.returncode == 1, res.stderr
    assert (out / "unconverged" / "summary.json").is_file()
    (out / "unconverged" / "why.txt").write_text("my note on the failed run")
    res = mphub(["lap", "--step", "10", "--out", out, "--quiet", "--no-plots"], world["env"])
    assert res.returncode == 0, res.stderr
    after = snapshot(out)
    assert {k: after[k] for k in mine} == mine
    assert sorted(p.name for p in (out / "unconverged").iterdir()) == ["why.txt"]


def test_every_result_command_keeps_the_users_files(world, tmp_path):
    """demo, compare, handling and codegen re-runs: the user's files stay, the result is replaced."""
    import shutil
    demo = tmp_path / "demo"
    shutil.copytree(world["demo"], demo)
    runs = {demo: ["demo", "--step", "10", "--out", demo, "--quiet"],
            tmp_path / "cmp": ["compare", world["lap"], world["lap"], "--labels", "a", "b", "--no-plots",
                               "--out", tmp_path / "cmp"],
            tmp_path / "handling": ["handling", "--out", tmp_path / "handling", "--points", "5", "--n-speeds", "5",
                                    "--duration", "5", "--no-plots", "--no-compile"],
            tmp_path / "c": ["codegen", "--out", tmp_path / "c"]}
    for folder, argv in runs.items():
        folder.mkdir(exist_ok=True)
        mine = _users_files(folder)
        for _ in range(2):
            res = mphub(argv, world["env"])
            assert res.returncode == 0, (argv, res.stderr)
        after = snapshot(folder)
        assert {k: after[k] for k in mine} == mine, argv
        assert (folder / ".mphub_manifest.json").is_file(), argv
        assert "notes.txt" not in _manifest(folder)["files"], argv
    res = mphub(["codegen", "--out", tmp_path / "c", "--function", "bridge_step"], world["env"])
    assert res.returncode == 0, res.stderr
    files = _manifest(tmp_path / "c")["files"]
    assert "mphub_car_step.c" in files and "mphub_bridge_step.c" in files     # codegen results add up
    handling_out = mphub(runs[tmp_path / "handling"], world["env"]).stdout
    assert "wrote handling.json, " in handling_out and ".png" not in handling_out and "--no-plots" in handling_out
    assert leftovers(tmp_path) == []


# ---------------------------------------------------------------- writability up front
@pytest.fixture
def immutable():
    """``make(path)``: make ``path`` impossible to replace (``chattr +i``; as a non-root user
    without chattr, a folder without write permission); undone at teardown."""
    made = []

    def make(path: Path) -> None:
        res = subprocess.run(["chattr", "+i", str(path)], capture_output=True)
        if res.returncode == 0:
            made.append(("chattr", path))
            return
        if os.geteuid() == 0:
            pytest.skip("chattr +i does not work here and root ignores permission bits")
        folder = path if path.is_dir() else path.parent
        folder.chmod(0o555)
        made.append(("chmod", folder))

    yield make
    for how, path in made:
        if how == "chattr":
            subprocess.run(["chattr", "-i", str(path)], check=True)
        else:
            path.chmod(0o755)


@pytest.mark.parametrize("command, which", [("lap", "racing_line.csv"), ("lap", "."), ("lap", "unconverged/racing_line.csv"),
                                            ("demo", "index.html"), ("demo", ".")])
def test_a_result_that_cannot_be_replaced_is_refused_before_any_work(world, tmp_path, immutable, command, which):
    """An immutable file of the earlier result (or the folder itself): exit 2 in one line, no
    solve, nothing changed (it used to be a full solve, then 'internal error: PermissionError')."""
    import shutil
    out = tmp_path / command
    shutil.copytree(world[command], out)
    if which.startswith("unconverged/"):
        res = mphub(["lap", "--step", "10", "--max-iter", "2", "--out", out, "--quiet", "--no-plots"], world["env"])
        assert res.returncode == 1, res.stderr
    before = snapshot(out)
    immutable(out / which)
    res = mphub([command, "--step", "10", "--out", out, "--quiet", "--resolve" if command == "demo" else "--no-plots"],
                world["env"])
    assert res.returncode == 2, (res.stdout[-500:], res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"mphub {command}: --out ") and "cannot be written" in lines[0]
    assert "iter" not in res.stdout and "solving" not in res.stdout
    assert snapshot(out) == before


def test_an_fmu_that_cannot_be_replaced_is_refused_before_it_is_built(world, tmp_path, immutable):
    fmu = tmp_path / "car.fmu"
    import zipfile
    with zipfile.ZipFile(fmu, "w") as z:   # an FMU of ours, as far as the check reads it
        z.writestr("modelDescription.xml", '<fmiModelDescription generationTool="mphub-sym 0 (codegen.fmu)"/>')
    immutable(fmu)
    res = mphub(["fmu", "--out", fmu], world["env"])
    assert res.returncode == 2 and "cannot be replaced" in res.stderr, res.stderr


def test_the_names_a_lap_and_a_demo_claim_cover_every_file_they_wrote(world):
    """A user's file is refused only under a name the command writes, and every file it writes has
    such a name (so a re-run never meets a file it would have to overwrite unannounced)."""
    from fnmatch import fnmatchcase

    from mphub_sym.cli.demo import demo_files
    from ocp.output.lap_files import LAP_FILES
    for folder, names in ((world["lap"], LAP_FILES), (world["demo"], demo_files())):
        files = _manifest(folder)["files"]
        assert files and all(any(fnmatchcase(f.split("/")[0], n.rstrip("/")) for n in names) for f in files), files
