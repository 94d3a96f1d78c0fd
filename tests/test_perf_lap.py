"""Issue 23's targets, measured by the benchmarks that docs/benchmarks.md quotes (each run in new
processes, medians of 3). Timing, so not in the default suite: ``pytest -m perf`` on a quiet
2-core machine."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
BERLIN_LAP_S = 85.96167   # tum-racecar, 3 m, the present model (docs/lap-time.md)


def _benchmark(script: str, out: Path, *args: str) -> object:
    subprocess.run([sys.executable, str(BENCHMARKS / script), *args, "--json", str(out)], check=True,
                   timeout=3600)
    return json.loads(out.read_text())


@pytest.mark.perf
def test_berlin_lap_command_in_6_s_cold_and_3_5_s_warm_at_most_0_35_gb(tmp_path):
    """``mphub lap --track berlin_2018 --car tum-racecar --step 3`` as a user runs it, from an
    empty compile cache and then warm. Measured 2026-12-24 on a quiet machine: 9.5 s cold, 6.4 s
    warm, 0.23 GB, the lap 85.962 s: the lap and the memory hold, the times do not (IPOPT alone
    takes 3.7 s, docs/lap-time.md)."""
    row, = _benchmark("bench_lap.py", tmp_path / "lap.json", "--command", "--cold", "--repeat", "3")
    failed = []
    for key in ("lap_time_s", "warm_lap_time_s"):
        if abs(row[key] - BERLIN_LAP_S) > 1e-4 * BERLIN_LAP_S:
            failed.append(f"{key} {row[key]:.5f} s, more than 0.01 % from {BERLIN_LAP_S} s")
    for key, most in (("peak_rss_gb", 0.35), ("warm_peak_rss_gb", 0.35), ("wall_s", 6.0), ("warm_wall_s", 3.5)):
        if row[key] > most:
            failed.append(f"{key} {row[key]:.2f} > {most}")
    assert row["status"] == "Solve_Succeeded" and not failed, failed


@pytest.mark.perf
def test_two_sweep_workers_run_at_least_1_6_times_a_serial_loops_laps_per_minute(tmp_path):
    """The 8-point berlin_2018 sweep (``bench_sweep.py --berlin``): measured 1.65 (docs/sweep.md)."""
    got = _benchmark("bench_sweep.py", tmp_path / "sweep.json", "--berlin", "--repeat", "3")
    med = got["median_laps_per_min"]
    assert med["cluster_2"] >= 1.6 * med["serial"], med
