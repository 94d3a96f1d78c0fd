"""The benchmark's numpy baseline against the registry's SX model, and the benchmark's rows.

Reference: ``mphub_sym.registry.car_step`` in CasADi's SX VM. The numpy copy must be the same
equations (1e-10), or its timing says nothing about the generated C.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

import mphub_sym as ms
from codegen import bench, numpy_reference


@pytest.fixture(scope="session")
def c_cache(tmp_path_factory):
    """The session's C cache folder (the same one test_codegen_c.py uses)."""
    folder = tmp_path_factory.getbasetemp() / "mphub-c-cache"
    folder.mkdir(exist_ok=True)
    return folder


@pytest.mark.parametrize("car", [ms.seed_car(), ms.tum_racecar()], ids=["seed", "tum-racecar"])
def test_numpy_reference_step_matches_sx_car_step_to_1e10(car):
    rng = np.random.default_rng(7)
    f, p = ms.car_step(), car.vector()
    for _ in range(100):
        x = np.array([*rng.normal(0, 50, 2), rng.uniform(-3, 3), rng.uniform(-10, 50), *rng.normal(0, 2, 2)])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), rng.uniform(0, 1) * (rng.random() < 0.3)])
        assert np.abs(numpy_reference.car_step(x, u, car) - np.array(f(x, u, p)).ravel()).max() <= 1e-10


def test_numpy_reference_rhs_matches_sx_car_rhs_to_1e10():
    rng = np.random.default_rng(8)
    f, car = ms.car_rhs(), ms.seed_car()
    for _ in range(100):
        x = np.array([0.0, 0.0, rng.uniform(-3, 3), rng.uniform(-5, 60), *rng.normal(0, 3, 2)])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), rng.uniform(0, 1)])
        ref = np.array(f(x, u, car.vector())).ravel()
        assert np.abs(numpy_reference.car_rhs(x, u, car) - ref).max() <= 1e-10 * max(1.0, np.abs(ref).max())


def test_numpy_reference_rollout_follows_the_sx_model_through_the_demanding_programme():
    x0, U = bench.demanding_inputs(3000)
    U = U[::6]  # 500 steps spread over braking, handbrake, standstill and reverse
    X_np = numpy_reference.car_rollout(x0, U, ms.seed_car())
    X_vm = np.array(ms.car_step().mapaccum(len(U))(x0, U.T, ms.seed_car().vector())).T
    assert np.abs(X_np - X_vm).max() <= 1e-10


class _Clock:
    """A stand-in for ``time`` in ``codegen.bench``: ``perf_counter`` advances by the next of
    ``durations`` (s) on every second call, so each timed call of ``_median_time`` lasts exactly
    that long."""

    def __init__(self, durations):
        self.durations = list(durations)
        self.now = 0.0
        self.calls = 0

    def perf_counter(self):
        if self.calls % 2:
            self.now += self.durations[(self.calls // 2) % len(self.durations)]
        self.calls += 1
        return self.now


def test_median_time_reports_the_median_and_the_best_of_its_repeats(monkeypatch):
    monkeypatch.setattr(bench, "time", _Clock([3.0, 1.0, 2.0, 7.0, 5.0]))
    assert bench._median_time(lambda: None, 5) == (3.0, 1.0, 5)


def test_bench_rows_time_per_step_steps_per_s_and_ratios_follow_from_the_timings(c_cache, monkeypatch):
    """Every timed call lasts 1 s on a scripted clock, so each row's figures are known in advance:
    ns_per_step = 1e9 / (steps it timed), steps_per_s = steps, ratio_to_numpy = steps / numpy's
    steps (400 rollout steps, 64 batch cars, 4 single steps)."""
    monkeypatch.setattr(bench, "time", _Clock([1.0]))
    rows = bench.measure(repeats=1, n_steps=400, numpy_steps=4, n_cars=64, cache=c_cache)
    steps = {"numpy": 4, "sx_vm": 4, "c_step": 4, "c_rollout": 400, "c_rollout_vector": 400, "c_batch": 64,
             "c_batch_vector": 64}
    repeats = {"numpy": 3, "c_batch": 5, "c_batch_vector": 5}
    assert [r["path"] for r in rows][:4] == ["numpy", "sx_vm", "c_step", "c_rollout"]
    assert {r["path"] for r in rows} == set(steps)
    for r in rows:
        n = steps[r["path"]]
        assert r["ns_per_step"] == pytest.approx(1e9 / n, rel=1e-12), r
        assert r["best_ns_per_step"] == pytest.approx(1e9 / n, rel=1e-12), r
        assert r["steps_per_s"] == pytest.approx(n, rel=1e-12), r
        assert r["ratio_to_numpy"] == pytest.approx(n / 4, rel=1e-12), r
        assert r["ratio_to_sx_vm"] == pytest.approx(n / 4, rel=1e-12), r
        assert r["repeats"] == repeats.get(r["path"], 1), r
    assert {r["threads"] for r in rows if r["path"] == "c_batch"} == {1, os.cpu_count() or 1}


def test_bench_sx_vm_path_steps_exactly_as_the_vm_and_the_compiled_paths_agree_with_it(c_cache):
    """The sx_vm row reports 0 difference by construction (it is the reference); what it times,
    stepping through ``Function.buffer``, must then give the VM's own rollout bit for bit."""
    x0, U = bench.demanding_inputs(300)
    f, p = ms.car_step(), ms.seed_car().vector()
    X_buffer = bench._sx_vm_rollout(f, x0, U, p)
    X_vm = np.array(f.mapaccum(len(U))(x0, U.T, p)).T
    assert np.array_equal(X_buffer, X_vm)
    rows = bench.measure(repeats=1, n_steps=400, numpy_steps=4, n_cars=64, cache=c_cache)
    by = {(r["path"], r["threads"]): r for r in rows}
    assert by[("numpy", 1)]["max_abs_vs_sx_vm"] <= 1e-10
    for r in rows:
        for key in ("path", "ns_per_step", "steps_per_s", "ratio_to_numpy", "ratio_to_sx_vm", "max_abs_vs_sx_vm"):
            assert key in r
        assert 0 < r["best_ns_per_step"] <= r["ns_per_step"]
        if r["path"] in ("c_step", "c_rollout", "c_batch", "c_batch_vector", "c_rollout_vector"):
            # round-off of another engine (0 with this machine's glibc for the exact paths: the row
            # records it; libmvec's few ulp per call for the vector ones)
            assert 0.0 <= r["max_abs_vs_sx_vm"] <= 1e-10


def test_mphub_bench_json_prints_the_rows(c_cache, capsys, monkeypatch):
    from mphub_sym.cli import main
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(c_cache))
    assert main(["bench", "--json", "--repeats", "1", "--steps", "200", "--numpy-steps", "3", "--cars", "16",
                 "--no-vector"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert isinstance(rows, list) and {r["path"] for r in rows} == {"numpy", "sx_vm", "c_step", "c_rollout", "c_batch"}


def _mphub_bench(tmp_path, *args):
    """``mphub bench`` in a subprocess with no C compiler (CC names a missing file)."""
    import subprocess
    import sys
    from pathlib import Path
    repo = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "CC": str(tmp_path / "no-such-cc"), "MPHUB_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": repo + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-m", "mphub_sym.cli", "bench", *args], capture_output=True, text=True,
                          env=env, timeout=300)


def test_mphub_bench_without_a_c_compiler_exits_2_in_one_line_or_times_the_vm_paths_only(tmp_path):
    refused = _mphub_bench(tmp_path, "--repeats", "1")
    assert refused.returncode == 2, refused.stderr
    assert refused.stdout == "" and refused.stderr.count("\n") == 1
    assert refused.stderr.startswith("mphub bench: no C compiler:") and "--no-compile" in refused.stderr
    vm = _mphub_bench(tmp_path, "--no-compile", "--json", "--repeats", "1", "--numpy-steps", "3")
    assert vm.returncode == 0, vm.stderr
    rows = json.loads(vm.stdout)
    assert [r["path"] for r in rows] == ["numpy", "sx_vm"] and rows[1]["ratio_to_sx_vm"] == 1.0
    table = _mphub_bench(tmp_path, "--no-compile", "--repeats", "1", "--numpy-steps", "3")
    assert table.returncode == 0 and "the VM paths only (--no-compile)" in table.stdout, table.stderr
