"""The minimum-lap-time problem (issue 4): regression, feasibility, limits, failure report."""
from __future__ import annotations

import json

import numpy as np
import pytest

import ocp
from mphub_sym import seed_car
from mphub_sym.cli import main as mphub_main
from ocp.checks import interval_defects, resimulate
from ocp.racing_line import JSON_LINE_FIELDS, OPTIONAL_LINE_FIELDS

STEP_M = 8.0
REFERENCE_LAP_S = 60.138
"""Seed car on the default circuit, Radau-2 collocation at 8 m, exact load transfer (recorded
2026-12-13 with CasADi 3.8.2 / IPOPT 3.14 / MUMPS); recorded after the change to interval-mean curvature."""
REGRESSION_TOL = 2e-3


@pytest.fixture(scope="module")
def lap():
    return ocp.solve_lap(ocp.default_track(), seed_car(), step_m=STEP_M, compile=False)


def test_time_per_distance_is_one_over_speed_on_the_centre_line():
    assert float(ocp.time_per_distance(0.0, 0.0, 40.0, 0.0, 0.01)) == pytest.approx(1 / 40.0)
    # 2 m inside a 50 m left-hander at 20 m/s with 0.1 rad heading and no side-slip
    assert float(ocp.time_per_distance(2.0, 0.1, 20.0, 0.0, 0.02)) == pytest.approx((1 - 0.04) / (20 * np.cos(0.1)))
    # side-slip turns the velocity: beta = atan2(vy, vx) adds to xi
    b = np.arctan2(2.0, 30.0)
    assert float(ocp.time_per_distance(0.0, -b, 30.0, 2.0, 0.0)) == pytest.approx(1 / np.hypot(30.0, 2.0))


def test_small_track_lap_time_regression(lap):
    assert lap.success, lap.status
    assert lap.lap_time_s == pytest.approx(REFERENCE_LAP_S, rel=REGRESSION_TOL)
    c = seed_car()
    assert lap.lap_time_s > lap.track.length / c.v_max


def test_line_stays_inside_the_limits(lap):
    line, c = lap.racing_line, lap.car
    d = lap.track.at(line.s_m)
    half = c.width / 2
    tol = 1e-6
    assert np.all(line.n_m <= d["w_left"] - half + tol)
    assert np.all(line.n_m >= -(d["w_right"] - half) - tol)
    assert np.all((line.vx_mps >= c.v_min - tol) & (line.vx_mps <= c.v_max + tol))
    assert np.all(np.abs(line.delta_rad) <= c.delta_max + tol)
    assert np.all(line.F_drive_N >= -tol) and np.all(line.F_brake_N >= -tol)
    assert lap.max_violation < 1e-6 and lap.violations == []


def test_integrating_the_model_over_each_interval_reproduces_the_next_node(lap):
    defects = interval_defects(lap)
    # third-order collocation at 8 m, exact load transfer vs the explicit fixed point
    assert defects["max"]["n"] < 0.1          # m
    assert defects["max"]["vx"] < 0.3         # m/s
    assert defects["max"]["xi"] < 0.05        # rad
    assert defects["relative"] < 0.15


def test_250hz_car_step_with_tracking_controller_lands_near_the_optimal_lap_time(lap):
    sim = resimulate(lap)
    assert sim.lap_time_s is not None, "the simulated car did not finish the lap"
    assert sim.lap_time_s == pytest.approx(lap.lap_time_s, rel=0.01)
    assert sim.max_offset_error_m < 1.5
    assert sim.min_edge_margin_m > -lap.car.width / 2          # the car's centre stays on the track


def test_250hz_lap_time_layer_step_drives_the_line_too(lap):
    sim = resimulate(lap, layer="ocp")                        # registry car_ocp_step, forces as inputs
    assert sim.lap_time_s == pytest.approx(lap.lap_time_s, rel=0.01)
    assert sim.max_offset_error_m < 1.5


def test_warm_start_from_the_solution_converges_in_few_iterations(lap):
    again = ocp.solve_lap(lap.track, lap.car, step_m=STEP_M, warm_start=lap, compile=False)
    assert again.success
    assert again.iterations < lap.iterations / 2
    assert again.lap_time_s == pytest.approx(lap.lap_time_s, rel=1e-4)


def test_iteration_limit_returns_the_best_iterate_with_status_and_worst_violations():
    res = ocp.solve_lap(ocp.default_track(), seed_car(), step_m=20.0, compile=False, max_iter=3)
    assert not res.success
    assert res.status == "Maximum_Iterations_Exceeded"
    assert res.violations, "a failed solve reports its worst violations"
    worst = res.violations[0]
    assert worst["value"] == pytest.approx(res.max_violation) and worst["value"] > 1e-6
    assert 0 <= worst["s_m"] < res.track.length and isinstance(worst["kind"], str)
    assert np.isfinite(res.lap_time_s)


def test_cli_exits_non_zero_and_names_the_failure(tmp_path, capsys):
    code = mphub_main(["lap", "--step", "20", "--max-iter", "3", "--no-plots", "--no-compile", "--quiet",
                       "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1
    assert "Maximum_Iterations_Exceeded" in err and "at s =" in err
    assert (tmp_path / "unconverged" / "racing_line.json").is_file()   # kept, as unconverged
    assert not (tmp_path / "racing_line.json").exists()


def test_outputs_follow_the_racing_line_schema(lap, tmp_path):
    paths = ocp.write_outputs(lap, tmp_path)
    for name in ("racing_line.csv", "racing_line.json", "summary.json", "racing_line.png", "profiles.png", "gg.png"):
        assert paths[name].is_file() and paths[name].stat().st_size > 0
    doc = json.loads(paths["racing_line.json"].read_text())
    assert doc["schema"] == "mphub.racing_line/1"
    assert set(doc) == {"schema", "lap_time_s", "status", "car", "car_params", "track", "viaduct", "line"}
    assert set(doc["line"]) == set(JSON_LINE_FIELDS + OPTIONAL_LINE_FIELDS)
    N = lap.n_intervals
    assert all(len(v) == N for v in doc["line"].values())
    assert doc["line"]["s_m"][0] == 0 and doc["line"]["s_m"][-1] < lap.track.length
    assert doc["line"]["t_s"][-1] < doc["lap_time_s"]
    assert doc["viaduct"] == {"s_start_m": pytest.approx(lap.track.viaduct_start_s()), "n_spans": 3, "span_m": 40.0}
    assert set(doc["car_params"]) == set(lap.car.names()) and doc["car"] == "seed"
    assert len(doc["track"]["x_m"]) == N
    summary = json.loads(paths["summary.json"].read_text())
    for key in ("lap_time_s", "status", "iterations", "solve_s", "wall_s", "n_intervals", "track", "car"):
        assert key in summary
    back = ocp.RacingLine.from_json(paths["racing_line.json"])
    assert np.allclose(back.vx_mps, lap.racing_line.vx_mps)


def test_friction_ellipse_radius_follows_the_cars_load_sensitivity():
    """The ellipse constraint's D: the peak force mu_eff(Fz) Fz for the seed car, TUM's
    load-insensitive mu_eff(0) Fz = mu Fz for tum-racecar."""
    from mphub_sym import tum_racecar
    from mphub_sym.tyre import mu_effective, peak_force
    model = ocp.lap_model("exact")
    z, u, a_lt = [40.0, 0.4, 0.2, 0.5, 0.02], [0.03, 1500.0, 0.0], [1.0, 6.0]
    for car, unloaded in ((seed_car(), False), (tum_racecar(), True)):
        assert car.ellipse_load_sensitivity == (0.0 if unloaded else 1.0)
        out = model(z=z, u=u, a_lt=a_lt, kappa=0.01, p=car.vector())
        forces = ocp.problem.car_ocp_forces()(x=ocp.problem.body_state(z), u=u, a_lt=a_lt, p=car.vector())
        Fz, Fx = np.array(forces["Fz"]).ravel(), np.array(forces["Fx"]).ravel()
        D = np.array([float(mu_effective(0.0, car.mu, car.k_load, car.Fz0)) * f if unloaded
                      else float(peak_force(f, car.mu, car.k_load, car.Fz0)) for f in Fz])
        assert np.array(out["fx"]).ravel() == pytest.approx(Fx / D, rel=1e-12, abs=1e-15)
