"""Setup sweeps on Dask distributed (real clusters on 127.0.0.1, no mocks): the spec's checks and
points, warm-start order, results against separate ``mphub lap`` runs, the compile-once lock,
a killed worker, interrupt and resume, an external scheduler with separately started workers, and
a lost scheduler."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import ocp
from mphub_sym.cli import main as mphub_main
from ocp.formats.racing_line import load_racing_line
from ocp.studies.sweep.spec import SweepSpec, SweepSpecError, latin_hypercube, plan, warm_start_tree

distributed = pytest.importorskip("distributed")

TRACK = "rounded_rectangle"     # 315 m: a cold lap in about 0.3 s at 5 m
STEP = 5.0
LAP_TOL_S = 1e-6
DEADLINE_S = 120.0


def _wait_for(condition, what: str, timeout: float = DEADLINE_S, every: float = 0.02):
    """Poll ``condition`` until it returns a true value (returned) or fail after ``timeout``."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        value = condition()
        if value:
            return value
        time.sleep(every)
    pytest.fail(f"timed out after {timeout:g} s waiting for {what}")


def _env(**extra) -> dict:
    repo = str(Path(__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": repo + (os.pathsep + path if path else ""), **extra}


@pytest.fixture(scope="module")
def client():
    """A LocalCluster of 2 worker processes, one thread each (the default layout on 2 cores)."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address="127.0.0.1:0") as cluster, distributed.Client(cluster) as c:
        yield c


def _finished_folders(out: Path) -> list[Path]:
    return sorted(p.parent for p in (out / "points").glob("*/*/summary.json"))


# ----------------------------------------------------------------------------- spec and points
def test_grid_has_every_combination_of_the_listed_and_ranged_values():
    p = plan(SweepSpec(tracks=(TRACK,), step_m=STEP, vary={"m": "1200:1400:3", "Cl": [0.8, 1.2]}))
    got = sorted((pt.values["m"], pt.values["Cl"]) for pt in p.points)
    assert got == [(1200.0, 0.8), (1200.0, 1.2), (1300.0, 0.8), (1300.0, 1.2), (1400.0, 0.8), (1400.0, 1.2)]
    for pt in p.points:   # each point's car is the base car with its values, nothing else
        assert pt.car.m == pt.values["m"] and pt.car.Cl == pt.values["Cl"] and pt.car.mu == 1.3
    assert len({pt.key for pt in p.points}) == 6 and len({pt.folder for pt in p.points}) == 6


def test_latin_hypercube_puts_one_sample_in_every_stratum_of_every_parameter():
    n = 11
    u = latin_hypercube(n, 3, seed=7)
    for j in range(3):
        assert sorted(np.floor(u[:, j] * n).astype(int)) == list(range(n))
    assert np.array_equal(u, latin_hypercube(n, 3, seed=7))
    assert not np.array_equal(u, latin_hypercube(n, 3, seed=8))
    # through the spec: 8 masses in [1200, 1600), one in each 50 kg stratum
    p = plan(SweepSpec(tracks=(TRACK,), step_m=STEP, vary={"m": "1200:1600"}, sampling="lhs", samples=8, seed=3))
    m = np.array([pt.values["m"] for pt in p.points])
    assert sorted(((m - 1200) // 50).astype(int)) == list(range(8))


def test_warm_start_tree_on_a_grid_steps_to_adjacent_points_from_the_centre():
    i, j = np.meshgrid(np.arange(5), np.arange(5), indexing="ij")
    coords = np.column_stack([i.ravel(), j.ravel()]).astype(float)
    parent, depth = warm_start_tree(coords)
    root = int(np.flatnonzero(parent < 0)[0])
    assert list(coords[root]) == [2.0, 2.0] and (parent < 0).sum() == 1
    for k in range(25):
        # depth = Chebyshev distance to the centre: the shallowest tree of adjacent hops
        assert depth[k] == max(abs(coords[k, 0] - 2), abs(coords[k, 1] - 2))
        if k != root:
            assert np.abs(coords[k] - coords[parent[k]]).max() == 1.0
            assert depth[parent[k]] == depth[k] - 1


@pytest.mark.parametrize("argv, message", [
    (["--vary", "mass=1200:1500:7"], "unknown car parameter 'mass'"),
    (["--vary", "m=-100:1500:7"], "CarParams.m = -100.0 kg is outside the physical range"),
    (["--vary", "mu=0.9,1.1", "--vary", "k_load=0.5,1.5"], "CarParams.k_load = 1.5"),
    (["--vary", "m=1500:1200:4"], "empty range"),
    (["--vary", "m=1200:1500:0"], "empty range"),
    (["--vary", "width=2,12"], "not wider than the car"),
    (["--vary", "m=1200:1500"], "needs the number of values"),
    (["--samples", "4", "--vary", "m=1200:1500:4"], "a range is LO:HI"),
])
def test_bad_specs_are_refused_before_anything_is_written(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert mphub_main(["sweep", "--track", TRACK, "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def _bounded_cli(args, timeout: float = 60.0, memory_bytes: int = 2 << 30) -> subprocess.CompletedProcess:
    """``mphub sweep ARGS`` in a process of its own, bounded in time and in address space (a
    refusal that builds what it refuses fails here instead of taking the machine's memory)."""
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))

    return subprocess.run([sys.executable, "-m", "mphub_sym.cli", "sweep", *args], env=_env(), text=True,
                          capture_output=True, timeout=timeout, preexec_fn=limit)


CAP = "10,000"
"""The most points of a sweep (ocp.studies.sweep.spec.MAX_POINTS), as the messages write it."""


@pytest.mark.parametrize("argv, count", [
    (["--vary", "m=1000:1200:1000000"], "1,000,000"),      # the fuzzer's: hung, nothing printed in 120 s
    (["--vary", "m=1000:1200:1000", "--vary", "Cl=0.8:1.2:1000", "--vary", "mu=1.0:1.4:1000"],
     "1,000,000,000"),                                     # the fuzzer's: grew 370 MB/s
    (["--vary", "m=1000:1200:10000000000000000000000"], "10,000,000,000,000,000,000,000"),
    (["--vary", "m=1000:1200:10001"], "10,001"),
    (["--vary", "m=1000:1200:100", "--vary", "Cl=0.8:1.2:100", "--track", "handling_track"], "20,000"),
])
def test_a_grid_of_more_points_than_the_cap_is_refused_before_it_is_built(tmp_path, argv, count):
    out = tmp_path / "out"
    done = _bounded_cli(["--track", TRACK, "--step", "8", "--out", str(out), *argv])
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stderr.count("\n") == 1 and f"{count} points" in done.stderr and CAP in done.stderr, done.stderr
    assert not out.exists()


def test_a_sweep_file_of_more_samples_than_the_cap_is_refused(tmp_path):
    f = tmp_path / "study.toml"
    f.write_text(f'tracks = ["{TRACK}"]\nsampling = "lhs"\nsamples = 10000000\n\n[vary]\nm = "1000:1200"\n')
    done = _bounded_cli([str(f), "--out", str(tmp_path / "out")])
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stderr.count("\n") == 1 and "10,000,000 points" in done.stderr and CAP in done.stderr, done.stderr
    assert f"{f.resolve()}:3:" in done.stderr


@pytest.mark.parametrize("address, message", [
    ("nonsense", "write HOST:PORT"),
    ("", "write HOST:PORT"),
    ("127.0.0.1", "write HOST:PORT"),
    ("127.0.0.1:99999", "0 to 65535"),
    ("127.0.0.1:-5", "0 to 65535"),
    ("127.0.0.1:http", "0 to 65535"),
    ("127.0.0.1:80:80", "write HOST:PORT"),
    ("8.8.8.8:8787", "not an address of this machine"),
    ("nonsense.invalid:8787", "not an address of this machine"),
])
def test_a_dashboard_address_that_cannot_be_served_is_refused_before_the_cluster_starts(tmp_path, capsys,
                                                                                        address, message):
    out = tmp_path / "out"
    rc = mphub_main(["sweep", "--track", TRACK, "--step", "8", "--vary", "Cl=0.9,1.1", "--out", str(out),
                     "--dashboard", address])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("mphub sweep: --dashboard") and message in err, err
    assert not out.exists()


def test_the_dashboard_addresses_the_option_documents_are_accepted():
    from ocp.studies.sweep.run import check_dashboard_address
    for address in ("127.0.0.1:0", ":0", "localhost:8787", "127.0.0.1:65535", " 127.0.0.1:8787 "):
        assert check_dashboard_address(address) == address.strip()


def test_ocp_sweep_refuses_a_bad_dashboard_address_before_writing(tmp_path):
    with pytest.raises(ValueError, match="0 to 65535"):
        ocp.sweep({"tracks": [TRACK], "step_m": 8.0}, out=tmp_path / "out", dashboard_address="127.0.0.1:65536")
    assert not (tmp_path / "out").exists()


def test_bad_sweep_file_names_the_file_and_line(tmp_path, capsys):
    f = tmp_path / "study.toml"
    f.write_text('tracks = ["rounded_rectangle"]\nstep_m = 5.0\n\n[vary]\nCl = [1.0]\nm = "1500:1200:3"\n')
    assert mphub_main(["sweep", str(f), "--out", str(tmp_path / "out")]) == 2
    assert f"{f.resolve()}:6: m = '1500:1200:3' is an empty range" in capsys.readouterr().err
    f.write_text('tracks = ["rounded_rectangle"]\nstpe_m = 5.0\n')
    with pytest.raises(SweepSpecError, match=r"study.toml:2: unknown key 'stpe_m' \(did you mean step_m\?\)"):
        ocp.sweep(str(f), out=tmp_path / "out")
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- solving
def test_2x2_grid_on_a_local_cluster_matches_separate_mphub_lap_runs(client, tmp_path):
    out = tmp_path / "sweep"
    spec = {"car": "seed", "tracks": [TRACK], "step_m": STEP, "vary": {"m": [1250.0, 1350.0], "Cl": [0.9, 1.1]}}
    df = ocp.sweep(spec, client, out=out)
    assert len(df) == 4 and list(df.columns[:8]) == ["m", "Cl", "track", "lap_time_s", "status", "iterations",
                                                     "solve_s", "worker"]
    assert df["converged"].all() and set(df["worker"]) <= set(client.scheduler_info()["workers"])
    cold_iterations = []
    for row in df.itertuples():
        car = tmp_path / f"car_{row.Index}.toml"
        car.write_text(f'base = "seed"\nm = {row.m!r}\nCl = {row.Cl!r}\n')
        lap_out = tmp_path / f"lap_{row.Index}"
        assert mphub_main(["lap", "--track", TRACK, "--car", str(car), "--step", str(STEP), "--out", str(lap_out),
                           "--quiet", "--no-plots"]) == 0
        lap = json.loads((lap_out / "summary.json").read_text())
        cold_iterations.append(lap["iterations"])
        assert abs(row.lap_time_s - lap["lap_time_s"]) <= LAP_TOL_S, (row, lap["lap_time_s"])
        folder = out / row.folder
        assert load_racing_line(folder / "racing_line.json")["lap_time_s"] == pytest.approx(row.lap_time_s, abs=1e-12)
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["converged"] and summary["sweep_point"]["values"] == {"m": row.m, "Cl": row.Cl}
        assert (folder / "warm_start.npz").is_file()
    # warm starts from solved neighbours (primal-dual on the same grid) against cold solves: the
    # root, and the point that the second worker solves meanwhile instead of waiting for the root
    warm = df[df["warm_start"] == "primal-dual"]
    assert len(warm) == 2 and (df["warm_start"] == "cold").sum() == 2
    assert df.loc[df["warm_start"] == "cold", "worker"].nunique() == 2    # at once, one on each
    assert np.median(warm["iterations"]) <= 0.4 * np.median(cold_iterations)
    # the files of the sweep
    import pandas as pd
    csv = pd.read_csv(out / "sweep.csv")
    assert list(csv.columns) == list(df.columns) and np.allclose(csv["lap_time_s"], df["lap_time_s"], atol=1e-8)
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["spec"]["vary"] == {"m": {"values": [1250.0, 1350.0]}, "Cl": {"values": [0.9, 1.1]}}
    assert len(manifest["points"]) == 4
    assert json.loads((out / "summary.json").read_text())["state"] == "finished"
    assert {p.name for p in (out / "plots").iterdir()} == {"lap_time_vs_m.png", "lap_time_vs_Cl.png",
                                                           f"heatmap_{TRACK}.png", f"delta_{TRACK}.png",
                                                           ".mphub_manifest.json"}
    # a re-run finds every point finished and solves none
    again = ocp.sweep(spec, client, out=out, plots=False)
    assert again.attrs["sweep"]["solved"] == 0 and again.attrs["sweep"]["skipped"] == 4


def test_a_point_solved_again_replaces_only_the_files_the_sweep_wrote_and_keeps_the_users(client, tmp_path):
    """A point whose key changed (another step) is solved again: its folder's summary, racing line
    and warm start are replaced, a user's file beside them is kept (the fuzzer's mynotes.txt), as
    are the user's files in the output folder and in points/; a user's folder made for a point
    not solved yet keeps its files too."""
    out = tmp_path / "out"
    spec = {"tracks": [TRACK], "step_m": 8.0, "vary": {"m": [1000.0, 1100.0]}}
    first = ocp.sweep(spec, client, out=out, plots=False)
    assert first["converged"].all()
    notes = {out / "mine.txt": "top", out / "points" / "mine.txt": "points",
             out / first.loc[0, "folder"] / "mynotes.txt": "mine", out / first.loc[1, "folder"] / "sub" / "a.txt": "sub",
             out / "points" / TRACK / "m=1200" / "mynotes.txt": "made before its point"}
    for path, text in notes.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    keys = {f: json.loads((out / f / "summary.json").read_text())["sweep_point"]["key"] for f in first["folder"]}
    again = ocp.sweep({**spec, "step_m": 10.0, "vary": {"m": [1000.0, 1100.0, 1200.0]}}, client, out=out, plots=False)
    assert again.attrs["sweep"]["solved"] == 3 and again["converged"].all()
    for path, text in notes.items():
        assert path.read_text() == text, path
    for f in first["folder"]:   # the sweep's own files are the new solve's
        assert json.loads((out / f / "summary.json").read_text())["sweep_point"]["key"] != keys[f]
        assert (out / f / "racing_line.json").is_file() and (out / f / "warm_start.npz").is_file()
    # and a third run that skips them leaves everything as it is
    third = ocp.sweep({**spec, "step_m": 10.0, "vary": {"m": [1000.0, 1100.0, 1200.0]}}, client, out=out,
                      plots=False)
    assert third.attrs["sweep"]["skipped"] == 3
    for path, text in notes.items():
        assert path.read_text() == text, path


def test_the_plots_folder_keeps_a_users_files_and_adopts_one_written_before_manifests(client, tmp_path, capsys):
    """``OUT/plots/`` was replaced as a whole by every finished run: a user's file there was
    deleted. Now the plots replace the sweep's earlier plots only; a plots folder of an older
    version (no manifest) is taken as the sweep's for its plot names; a user's file with the name
    of a plot the sweep writes is refused before any work."""
    out = tmp_path / "out"
    spec = {"tracks": [TRACK], "step_m": 8.0, "vary": {"m": [1000.0, 1100.0]}}
    ocp.sweep(spec, client, out=out)
    plots = out / "plots"
    assert (plots / "lap_time_vs_m.png").is_file()
    (plots / ".mphub_manifest.json").unlink()           # as an older version left it
    (plots / "heatmap_old.png").write_bytes(b"an older version's plot")
    (plots / "my_notes.txt").write_text("mine")
    ocp.sweep({**spec, "vary": {"m": [1000.0, 1100.0, 1200.0]}}, client, out=out)
    assert (plots / "my_notes.txt").read_text() == "mine"
    assert not (plots / "heatmap_old.png").exists()      # the older version's, replaced
    assert (plots / "lap_time_vs_m.png").is_file() and (plots / "delta_" f"{TRACK}.png").is_file()
    # a user's file named like a plot of this sweep: refused, nothing written
    (plots / "lap_time_vs_Cl.png").write_bytes(b"mine too")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    rc = mphub_main(["sweep", "--track", TRACK, "--step", "8", "--vary", "Cl=0.9,1.1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "lap_time_vs_Cl.png" in err, err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_a_users_file_named_like_a_points_file_is_refused_before_any_work(client, tmp_path, capsys):
    """A ``racing_line.json`` of the user's in the folder of a point to solve is not the sweep's
    to replace: refused, exit 2, one line, before the cluster starts and before anything is written."""
    out = tmp_path / "out"
    ocp.sweep({"tracks": [TRACK], "step_m": 8.0, "vary": {"Cl": [1.1]}}, client, out=out, plots=False)
    mine = out / "points" / TRACK / "Cl=0.9" / "racing_line.json"
    mine.parent.mkdir(parents=True)
    mine.write_text("mine")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    rc = mphub_main(["sweep", "--track", TRACK, "--step", "8", "--vary", "Cl=0.9,1.1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "racing_line.json" in err and "Cl=0.9" in err, err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_a_callers_own_handler_of_the_event_topic_keeps_its_events_during_and_after_a_run(client):
    """A Dask client takes one handler a topic; the sweep's watch of the ``all`` topic passes every
    event on to the handler the caller had set, and gives the topic back to it afterwards."""
    from ocp.studies.sweep.run import _ClusterWatch
    seen = []

    def log_until(action, predicate):
        # log_event is a call of its own, a subscription a message on the client's batched
        # stream: an event logged right after subscribing can reach the scheduler first
        deadline = time.monotonic() + 30
        while not predicate():
            assert time.monotonic() < deadline, f"no '{action}' event in 30 s"
            client.log_event("all", {"action": action})
            time.sleep(0.1)

    client.subscribe_topic("all", lambda event: seen.append(event[1]))
    try:
        watch = _ClusterWatch(client)
        log_until("during", lambda: any(m.get("action") == "during" for m in watch.events()))
        log_until("during", lambda: {"action": "during"} in seen)
        watch.close()
        log_until("after", lambda: {"action": "after"} in seen)
    finally:
        client.unsubscribe_topic("all")


def test_interval_library_is_compiled_once_per_machine_not_per_point(tmp_path):
    cache = tmp_path / "cache"
    old = os.environ.get("MPHUB_CACHE_DIR")
    os.environ["MPHUB_CACHE_DIR"] = str(cache)   # the workers start with it
    try:
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address="127.0.0.1:0") as cluster, distributed.Client(cluster) as c:
            spec = {"tracks": [TRACK, "handling_track"], "step_m": STEP, "vary": {"Cl": [0.9, 1.0, 1.1]}}
            df = ocp.sweep(spec, c, out=tmp_path / "out", plots=False)
    finally:
        if old is None:
            os.environ.pop("MPHUB_CACHE_DIR")
        else:
            os.environ["MPHUB_CACHE_DIR"] = old
    assert df["converged"].all() and len(df) == 6
    assert df["compiled"].sum() == 1                      # two tracks start at once: one compiles
    assert len(list((cache / "ocp").glob("lap_interval*.so"))) == 2   # the two interval libraries


def test_unconverged_points_are_recorded_and_retried_on_request(client, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["sweep", "--track", TRACK, "--step", str(STEP), "--vary", "Cl=0.9,1.1", "--max-iter", "3",
            "--out", str(out), "--no-plots"]
    assert mphub_main(argv + ["--workers", "1", "--dashboard", "127.0.0.1:0"]) == 1
    printed = capsys.readouterr().out   # the progress: dashboard, done / total, running, failed, ETA
    assert re.search(r"on a LocalCluster of 1 worker, dashboard http://127\.0\.0\.1:\d+/status", printed)
    assert re.search(r"\[2/2\] rounded_rectangle Cl=\S+: lap [\d.]+ s  Maximum_Iterations_Exceeded  3 it .*"
                     r"\| running \d, failed 2, ETA \d+ s", printed), printed
    df = ocp.sweep({"tracks": [TRACK], "step_m": STEP, "vary": {"Cl": [0.9, 1.1]}, "max_iter": 3}, client,
                   out=out, plots=False)
    assert df.attrs["sweep"]["solved"] == 0 and set(df["status"]) == {"Maximum_Iterations_Exceeded"}
    for folder in _finished_folders(out):
        assert not json.loads((folder / "summary.json").read_text())["converged"]
    df = ocp.sweep({"tracks": [TRACK], "step_m": STEP, "vary": {"Cl": [0.9, 1.1]}, "max_iter": 3}, client,
                   out=out, plots=False, retry_failed=True)
    assert df.attrs["sweep"]["solved"] == 2


# ----------------------------------------------------------------------------- faults
def test_a_point_that_fails_is_recorded_with_its_status_and_the_sweep_goes_on(tmp_path):
    """No C compiler (CC=false) and an empty compile cache: every solve raises CodegenError."""
    env = {"MPHUB_CACHE_DIR": str(tmp_path / "cache"), "CC": "false"}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)   # the workers start with it
    try:
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                      dashboard_address="127.0.0.1:0") as cluster, distributed.Client(cluster) as c:
            df = ocp.sweep({"tracks": [TRACK], "step_m": STEP, "vary": {"Cl": [0.9, 1.0, 1.1]}}, c,
                           out=tmp_path / "out")
    finally:
        for k, v in old.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
    assert list(df["status"]) == ["error"] * 3 and not df["converged"].any()
    assert (df["warm_start"] == "cold").all()    # no converged neighbour to start from
    for folder in _finished_folders(tmp_path / "out"):
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["schema"] == "mphub.sweep_point_error/1"
        assert summary["error"].startswith("CompilerNotFoundError: C compiler 'false'")
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["not_converged"] == 3


class _DieOnFirstPoint(distributed.WorkerPlugin):
    """On every worker: the first sweep point of the cluster to start executing kills its worker
    (SIGKILL, in the worker's event loop as the task enters ``executing``, before the task's
    thread is given it: the point cannot finish there). Which worker that is, and its point's
    key, go to ``note``; the claim of ``note`` (created exclusively) makes it one kill in all,
    also on the worker the nanny starts in the killed one's place."""

    def __init__(self, note: str) -> None:
        self.note = note

    def setup(self, worker) -> None:
        self.worker = worker

    def transition(self, key, start, finish, **kwargs) -> None:
        if finish != "executing" or not str(key).startswith("mphub-sweep-"):
            return
        try:
            fd = os.open(self.note + ".claim", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:          # a point has killed its worker already
            return
        os.close(fd)
        from mphub_sym.atomic import atomic_write_text
        atomic_write_text(self.note, json.dumps({"key": str(key), "worker": self.worker.address}))
        os.kill(os.getpid(), signal.SIGKILL)


def test_killed_worker_has_its_point_run_again_and_the_sweep_says_which_and_where(tmp_path):
    """A worker dies as its point starts (no sleep, no polling: :class:`_DieOnFirstPoint`); the
    point runs again on another worker, and the progress (a ``worker lost`` event, the point's
    ``rerun_after``), the printed lines and ``summary.json`` name the point, the lost worker
    and where the point ran."""
    from mphub_sym.cli.sweep import _printer
    spec = {"tracks": [TRACK], "step_m": STEP, "vary": {"Cl": [0.9, 1.0, 1.1]}}
    note = tmp_path / "killed.json"
    events = []
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address="127.0.0.1:0") as cluster, distributed.Client(cluster) as c:
        c.register_plugin(_DieOnFirstPoint(str(note)))
        df = ocp.sweep(spec, c, out=tmp_path / "out", plots=False, progress=events.append)
    killed = json.loads(note.read_text())
    index = int(killed["key"].split("-")[2])     # mphub-sweep-<index>-...
    assert df["converged"].all() and len(df) == 3
    ran_on = df.loc[index, "worker"]
    assert ran_on != killed["worker"]            # run again elsewhere
    lost = [e for e in events if e["event"] == "worker lost"]
    assert [(e["worker"], [p.index for p in e["points"]]) for e in lost] == [(killed["worker"], [index])]
    reruns = {e["row"]["folder"]: e["rerun_after"] for e in events if e["event"] == "point"}
    folder = df.loc[index, "folder"]
    assert reruns == {f: ([killed["worker"]] if f == folder else []) for f in df["folder"]}
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())["workers"]
    assert summary["at_start"] == 2 and killed["worker"] in summary["seen"] and ran_on in summary["seen"]
    assert [(e["worker"], e["points"]) for e in summary["lost"]] == [(killed["worker"], [folder])]
    assert summary["rerun_points"] == [{"index": index, "folder": folder, "lost_on": [killed["worker"]],
                                        "ran_on": ran_on}]
    # what the command prints of it: the lost worker with its point, the point's line where it ran
    lines = []
    printer = _printer(False, ("Cl",))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("mphub_sym.cli.sweep.say", lines.append)
        mp.setattr("mphub_sym.cli.sweep.warn", lines.append)
        for e in events:
            if e["event"] in ("worker lost", "point"):
                printer(e)
    cl = df.loc[index, "Cl"]
    assert f"lost worker {killed['worker']}" in lines[0] and f"point {index} ({TRACK} Cl={cl:g})" in lines[0]
    again = [ln for ln in lines if "run again: lost on" in ln]
    assert len(again) == 1 and f"Cl={cl:g}" in again[0] and f"on {ran_on} (run again: lost on {killed['worker']})" in again[0]


def _run_cli(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "mphub_sym.cli", "sweep", *args], env=_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def test_interrupted_sweep_continues_without_solving_finished_points_again(client, tmp_path):
    out = tmp_path / "out"
    args = ["--track", TRACK, "--step", STEP, "--vary", "m=1250:1350:3", "--vary", "Cl=0.9,1.1", "--out", out]
    args = [str(a) for a in args]
    proc = _run_cli(args + ["--workers", "1", "--dashboard", "127.0.0.1:0", "--no-plots"])
    try:
        _wait_for(lambda: len(_finished_folders(out)) >= 2, "two finished points", every=0.005)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=DEADLINE_S)
    finally:
        proc.kill()
    assert proc.returncode == 130, stdout + stderr
    finished = {p: ((p / "summary.json").read_bytes(), (p / "summary.json").stat().st_ino)
                for p in _finished_folders(out)}
    assert 2 <= len(finished) < 6
    for folder in finished:      # every finished point is complete (written as a whole)
        load_racing_line(folder / "racing_line.json")
        assert (folder / "warm_start.npz").is_file()
    assert not list(out.rglob(".*mphub-*"))    # no staging folder left behind
    df = ocp.sweep({"tracks": [TRACK], "step_m": STEP, "vary": {"m": "1250:1350:3", "Cl": [0.9, 1.1]}}, client,
                   out=out, plots=False)
    assert df["converged"].all()
    assert df.attrs["sweep"] == {**df.attrs["sweep"], "solved": 6 - len(finished), "skipped": len(finished)}
    for folder, (data, inode) in finished.items():
        assert (folder / "summary.json").read_bytes() == data and (folder / "summary.json").stat().st_ino == inode
    # a point solved now whose neighbour was solved before started from that neighbour's files
    earlier = {str(p.relative_to(out)) for p in finished}
    resumed = df[~df["folder"].isin(earlier) & df["warm_from"].isin(earlier)]
    assert len(resumed) >= 1 and (resumed["warm_start"] == "primal-dual").all()


def _start(module: str, *args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", module, *args], env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


@pytest.fixture
def external_cluster(tmp_path):
    """A scheduler and two workers, each started as its own process on 127.0.0.1; the scheduler
    stops by itself after 120 s idle, the workers 30 s after losing it."""
    info = tmp_path / "scheduler.json"
    procs = [_start("distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                    "--scheduler-file", str(info), "--idle-timeout", "120s")]
    try:
        address = _wait_for(lambda: info.exists() and json.loads(info.read_text() or "{}").get("address"),
                            "the scheduler's address")
        for _ in range(2):
            procs.append(_start("distributed.cli.dask_worker", address, "--nthreads", "1", "--nworkers", "1",
                                "--no-dashboard", "--host", "127.0.0.1", "--death-timeout", "30"))
        with distributed.Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=DEADLINE_S)
            workers = set(c.scheduler_info()["workers"])
        yield address, workers, procs
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=30)


def test_sweep_on_a_scheduler_and_two_workers_started_as_separate_processes(external_cluster, tmp_path, capsys):
    address, workers, _ = external_cluster
    out = tmp_path / "out"
    rc = mphub_main(["sweep", "--scheduler", address, "--track", TRACK, "--track", "handling_track",
                     "--step", str(STEP), "--vary", "Cl=0.9,1.1", "--out", str(out), "--no-plots"])
    assert rc == 0, capsys.readouterr().err
    import pandas as pd
    df = pd.read_csv(out / "sweep.csv")
    assert len(df) == 4 and df["converged"].all() and set(df["worker"]) <= workers
    assert f"the cluster at {address} (2 workers)" in capsys.readouterr().out


def test_lost_scheduler_ends_the_run_with_a_message_and_a_folder_that_resumes(external_cluster, client, tmp_path):
    address, _, procs = external_cluster
    out = tmp_path / "out"
    args = ["--scheduler", address, "--track", "handling_track", "--step", str(STEP), "--vary", "Cl=0.8:1.2:5",
            "--out", str(out), "--no-plots"]
    proc = _run_cli(args)
    try:
        _wait_for(lambda: len(_finished_folders(out)) >= 1, "a finished point", every=0.005)
        procs[0].kill()                           # the scheduler
        stdout, stderr = proc.communicate(timeout=DEADLINE_S)
    finally:
        proc.kill()
    assert proc.returncode == 1, stdout + stderr
    assert "lost the connection to the Dask scheduler" in stderr and "re-run the same sweep" in stderr
    done = len(_finished_folders(out))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["state"] == "scheduler lost" and summary["finished"] == done
    df = ocp.sweep({"tracks": ["handling_track"], "step_m": STEP, "vary": {"Cl": "0.8:1.2:5"}}, client, out=out,
                   plots=False)
    assert df["converged"].all() and df.attrs["sweep"]["skipped"] == done and df.attrs["sweep"]["solved"] == 5 - done


# ----------------------------------------------------------------------------- scheduler, compiler, signals
class _Servers:
    """Servers on 127.0.0.1 that are not Dask schedulers: an HTTP server, a TCP server that
    accepts and says nothing, one that closes each connection at once; stopped at the end."""

    def __init__(self) -> None:
        import http.server
        import socket
        self.http = http.server.HTTPServer(("127.0.0.1", 0), _QuietHandler)
        self._sockets, self._held = [], []
        threads = [threading.Thread(target=self.http.serve_forever, daemon=True)]
        self.ports = {"http": self.http.server_address[1]}
        for kind in ("silent", "closing"):
            s = socket.create_server(("127.0.0.1", 0))
            self._sockets.append(s)
            self.ports[kind] = s.getsockname()[1]
            threads.append(threading.Thread(target=self._accept, args=(s, kind == "closing"), daemon=True))
        for t in threads:
            t.start()

    def _accept(self, s, close: bool) -> None:
        while True:
            try:
                conn, _ = s.accept()
            except OSError:   # closed at the end
                return
            conn.close() if close else self._held.append(conn)

    def close(self) -> None:
        self.http.shutdown()
        self.http.server_close()
        for s in self._sockets + self._held:
            s.close()


class _QuietHandler(__import__("http.server").server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


@pytest.fixture
def servers():
    s = _Servers()
    yield s
    s.close()


@pytest.mark.parametrize("kind", ["http", "silent", "closing"])
def test_an_address_that_is_not_a_dask_scheduler_is_refused_in_bounded_time(servers, kind):
    from ocp.studies.sweep.run import NotASchedulerError, connect
    got = {}

    def attempt() -> None:
        try:
            connect(f"tcp://127.0.0.1:{servers.ports[kind]}", timeout=2.0)
        except Exception as exc:
            got["error"] = exc

    t = threading.Thread(target=attempt, daemon=True)
    t.start()
    t.join(timeout=20.0)     # 2.5 x the timeout, and slack for a loaded machine
    assert not t.is_alive(), "connect did not return within 20 s"
    assert isinstance(got.get("error"), NotASchedulerError) and "Dask scheduler" in str(got["error"])


def test_mphub_sweep_on_an_http_server_exits_2_with_one_line_and_writes_nothing(servers, tmp_path):
    out = tmp_path / "out"
    proc = _run_cli(["--scheduler", f"tcp://127.0.0.1:{servers.ports['http']}", "--track", TRACK, "--step", "8",
                     "--out", str(out)])
    try:
        stdout, stderr = proc.communicate(timeout=60)    # the connection's bound is 25 s
    finally:
        proc.kill()
    assert proc.returncode == 2, stdout + stderr
    assert stderr.count("\n") == 1 and stderr.startswith("mphub sweep: --scheduler: ") and "Dask scheduler" in stderr
    assert not out.exists()


def test_no_c_compiler_exits_2_before_any_point_and_no_compile_solves_in_the_vm(tmp_path):
    args = ["--track", TRACK, "--step", "8", "--vary", "Cl=0.9,1.1", "--workers", "1", "--dashboard", "127.0.0.1:0",
            "--no-plots"]
    env = _env(CC="/nonexistent/cc", MPHUB_CACHE_DIR=str(tmp_path / "cache"))
    run = lambda *extra: subprocess.run([sys.executable, "-m", "mphub_sym.cli", "sweep", *args, *extra], env=env,
                                        text=True, capture_output=True, timeout=DEADLINE_S)
    refused = run("--out", str(tmp_path / "refused"))
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert refused.stderr.count("\n") == 1 and "no C compiler" in refused.stderr and "--no-compile" in refused.stderr
    assert not (tmp_path / "refused").exists() and refused.stdout == ""
    vm = run("--out", str(tmp_path / "vm"), "--no-compile")
    assert vm.returncode == 0, vm.stdout + vm.stderr
    import pandas as pd
    df = pd.read_csv(tmp_path / "vm" / "sweep.csv")
    assert df["converged"].all() and not df["compiled"].any()
    wrote = [line for line in vm.stdout.splitlines() if line.startswith("wrote ")]
    assert wrote == [f"wrote sweep.csv, sweep.json, summary.json, points/ to {tmp_path / 'vm'}"]   # --no-plots
    assert not (tmp_path / "vm" / "plots").exists()


def _session_processes(sid: int) -> list[str]:
    """The processes still alive (not zombies) in session ``sid``."""
    import psutil
    alive = []
    for p in psutil.process_iter(["pid", "status", "cmdline"]):
        try:
            if os.getsid(p.info["pid"]) == sid and p.info["status"] != psutil.STATUS_ZOMBIE:
                alive.append(" ".join(p.info["cmdline"] or []))
        except (OSError, psutil.Error):
            pass
    return alive


def _stop(proc, sig, group: bool, bound_s: float = 30.0):
    """Send ``sig`` (to the process group: Ctrl-C in a terminal), wait at most ``bound_s``; the
    output, the seconds it took and the session's processes left 2 s after the exit."""
    t0 = time.monotonic()
    (os.killpg if group else os.kill)(proc.pid, sig)
    try:
        stdout, stderr = proc.communicate(timeout=bound_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"the sweep was still running {bound_s:g} s after {signal.Signals(sig).name}")
    took = time.monotonic() - t0
    time.sleep(2.0)
    return stdout, stderr, took, _session_processes(proc.pid)


def _sweep_in_session(out: Path, workers: int) -> subprocess.Popen:
    args = ["--track", TRACK, "--step", "8", "--vary", "Cl=0.8:1.2:40", "--out", str(out), "--workers", str(workers),
            "--dashboard", "127.0.0.1:0", "--no-plots"]
    return _run_cli(args, start_new_session=True)


def test_sigterm_stops_a_sweep_like_ctrl_c_with_143_and_the_state_interrupted(tmp_path):
    out = tmp_path / "out"
    proc = _sweep_in_session(out, workers=2)
    try:
        _wait_for(lambda: len(_finished_folders(out)) >= 2, "two finished points", every=0.01)
        stdout, stderr, _, left = _stop(proc, signal.SIGTERM, group=False)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143, stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["state"] == "interrupted" and summary["finished"] >= 2
    assert "SIGTERM received" in stderr and "re-run the same sweep" in stderr
    assert "leaked semaphore" not in stderr and "Traceback" not in stderr, stderr
    assert left == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_many_workers_starting_on_few_cores_stop_at_once_without_a_traceback(tmp_path, sig):
    """16 worker processes on a 2-core machine: the signal comes while most are still starting."""
    out = tmp_path / "out"
    proc = _sweep_in_session(out, workers=16)
    try:
        _wait_for(lambda: (out / "summary.json").exists(), "the sweep to start")
        time.sleep(3.0)    # the workers are starting
        stdout, stderr, took, left = _stop(proc, sig, group=True)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 128 + sig, stdout + stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr and "leaked" not in stderr, stderr
    assert len(stderr.splitlines()) <= 4, stderr
    assert json.loads((out / "summary.json").read_text())["state"] == "interrupted"
    assert left == [], left
    print(f"stopped {took:.1f} s after {signal.Signals(sig).name}")


def test_a_sweeps_iteration_limit_is_the_laps_refused_before_any_point():
    """A sweep file's max_iter above the lap's limit (ocp.solver.lap.MAX_ITER) passed the spec and
    failed in every worker."""
    from ocp.studies.sweep.spec import SweepSpecError, plan, spec_from_dict
    with pytest.raises(SweepSpecError, match="max_iter must be a whole number from 0 to 100,000, got 200000"):
        plan(spec_from_dict({"tracks": [TRACK], "step_m": 8.0, "max_iter": 200000, "vary": {"m": [1000.0, 1100.0]}}))
