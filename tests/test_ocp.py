"""The minimum-lap-time problem: regression laps, the model against independent paths (the
registry's time-domain car, the line's geometry), every limit on a solved tum-racecar lap,
re-simulation, failure report."""
from __future__ import annotations

import json

import numpy as np
import pytest

import ocp
from mphub_sym import seed_car
from mphub_sym.cli import main as mphub_main
from mphub_sym import tum_racecar
from ocp.formats.racing_line import JSON_LINE_FIELDS, OPTIONAL_LINE_FIELDS, WHEELS, wheel_columns
from ocp.solver.checks import (geometric_lap_time, interval_defects, limit_report, projection_window, resimulate,
                               time_domain_defects)
from ocp.solver.problem import COS_FLOOR, D_FLOOR_N, HEADROOM_EPS

STEP_M = 8.0
REFERENCE_LAP_S = 60.139370
"""Seed car on the default circuit, Radau-2 collocation at 8 m, exact load transfer, virtual
machine (recorded 2026-12-20 with IPOPT's ``alpha_for_y safer-min-dual-infeas``: 60.139120 with
its default step of the multipliers, 2026-12-19, after the one actuator layer, the wheel-lift rows
and the smooth inner friction ellipse; 60.125051 before those; CasADi 3.8.2, IPOPT 3.14, MUMPS 5.8)."""
LIMITED_STEP_M = 3.0
LIMITED_LAP_S = 68.624807
"""tum-racecar with limits that bind (:func:`limited_tum_racecar`) on the default circuit at 3 m,
compiled (recorded 2026-12-20, same versions, with IPOPT's ``alpha_for_y safer-min-dual-infeas``;
68.624804 with its default and the split blended through coasting; 68.617148
with separate drive and brake splits, 68.593147 before the full yaw moment and the wheel-lift
rows)."""
REGRESSION_REL = 1e-5
"""The regression laps are the converged optimum to IPOPT's tolerance 1e-6: they may change only
with the model (``mphub_sym``'s relations, ``ocp.solver.problem``), the transcription (degree, step,
scaling, regularisation, curvature) or IPOPT's options, and each such change re-records them in
the same commit, saying why. A drift above 1e-5 without one is a bug: the side-slip term of
``dn/ds`` scaled by 0.9 moves the seed lap by 1.7e-3, ``1 - n kappa`` by 0.9 in ``dt/ds`` 1.0e-3."""


def limited_tum_racecar():
    """tum-racecar with a 50 m/s speed limit, 10 kN of brake force and slower steering
    (0.25 rad/s), drive (30 kN/s) and brake (80 kN/s) force rates, so that on the default circuit
    the power, both force limits, the speed limit and all three rate limits bind somewhere (a check
    of a limit that never binds cannot fail)."""
    return tum_racecar().replace(v_max=50.0, F_brake_max=10e3, delta_rate_max=0.25, F_drive_rate_max=30e3,
                                 F_brake_rate_max=80e3)


@pytest.fixture(scope="module")
def lap():
    return ocp.solve_lap(ocp.default_track(), seed_car(), step_m=STEP_M, compile=False)


@pytest.fixture(scope="module")
def limited_lap():
    return ocp.solve_lap(ocp.default_track(), limited_tum_racecar(), step_m=LIMITED_STEP_M,
                         car_name="tum-racecar, limited")


def test_time_per_distance_is_one_over_speed_on_the_centre_line():
    assert float(ocp.time_per_distance(0.0, 0.0, 40.0, 0.0, 0.01)) == pytest.approx(1 / 40.0)
    # 2 m inside a 50 m left-hander at 20 m/s with 0.1 rad heading and no side-slip
    assert float(ocp.time_per_distance(2.0, 0.1, 20.0, 0.0, 0.02)) == pytest.approx((1 - 0.04) / (20 * np.cos(0.1)))
    # side-slip turns the velocity: beta = atan2(vy, vx) adds to xi
    b = np.arctan2(2.0, 30.0)
    assert float(ocp.time_per_distance(0.0, -b, 30.0, 2.0, 0.0)) == pytest.approx(1 / np.hypot(30.0, 2.0))


def test_time_per_distance_stays_positive_when_the_velocity_points_across_the_line():
    # xi = 1.2 rad with beta = atan2(8, 10) = 0.675 rad: cos(1.875) = -0.30, floored at 0.1
    v = np.hypot(10.0, 8.0)
    got = float(ocp.time_per_distance(1.0, 1.2, 10.0, 8.0, 0.02))
    assert got == pytest.approx((1 - 0.02) / (v * COS_FLOOR), rel=1e-12)
    assert got > 0


def test_a_lifted_wheel_gives_finite_ellipse_terms():
    """a_lt = [0, 40] m/s^2 (4 g to the left) unloads both left wheels completely: Fz = 0, the
    ellipse radius 0; with the floor the normalised terms are Fx / 1 N, finite."""
    model = ocp.lap_model("exact")
    car = tum_racecar()                     # front brakes and rolling resistance: Fx on every wheel
    z, u = [30.0, 0.0, 0.0, 0.0, 0.0], [0.02, 0.0, 3000.0]
    out = model(z=z, u=u, a_lt=[0.0, 40.0], kappa=0.0, p=car.vector())
    forces = ocp.solver.problem.car_ocp_forces()(x=ocp.solver.problem.body_state(z), u=u, a_lt=[0.0, 40.0], p=car.vector())
    Fz, Fx = np.array(forces["Fz"]).ravel(), np.array(forces["Fx"]).ravel()
    assert Fz[0] == 0 and Fz[2] == 0                       # FL and RL lifted
    for name in ("dz_ds", "dt_ds", "grip2", "fx", "headroom", "alpha", "lt_residual", "a"):
        assert np.all(np.isfinite(np.array(out[name]))), name
    # front-left: half the brakes' front share 0.3 + 0.3 tanh(3000 / 700) = 0.3 + 0.3 * 0.99962119
    # of 3000 N, no rolling resistance without load
    assert float(out["fx"][0]) == pytest.approx(-899.8295346505573 / D_FLOOR_N)
    assert float(out["fx"][0]) == pytest.approx(Fx[0] / D_FLOOR_N)


def test_small_track_lap_time_regression(lap):
    assert lap.success, lap.status
    assert lap.lap_time_s == pytest.approx(REFERENCE_LAP_S, rel=REGRESSION_REL)


def test_lap_time_equals_the_lines_length_over_its_speed(lap, limited_lap):
    """The reported lap (the sum of the transcription's dt/ds quadrature) against the line's own
    geometry: arc lengths between the nodes over the mean speed (measured 1.0e-4 and 1.6e-5)."""
    for result, tol in ((lap, 3e-4), (limited_lap, 1e-4)):
        assert geometric_lap_time(result.racing_line) == pytest.approx(result.lap_time_s, rel=tol)


def test_registry_time_domain_car_reproduces_each_next_node(lap, limited_lap):
    """The registry's car_ocp_rhs in the time domain (global X, Y, psi; none of the s-domain
    relations) driven over each interval's time with its controls lands on the next node.
    Measured at 8 m: 4.4 cm largest, 1.1 cm rms position defect (the side-slip term of dn/ds
    scaled by 0.9: 16 and 6.8 cm); at 3 m (tum-racecar): 2.4 mm and 0.6 mm."""
    d = time_domain_defects(lap)
    assert d["position_max_m"] < 0.06 and d["position_rms_m"] < 0.02
    assert d["psi_max_rad"] < 0.02
    d = time_domain_defects(limited_lap)
    assert d["position_max_m"] < 0.004 and d["position_rms_m"] < 0.001
    assert d["psi_max_rad"] < 0.001 and d["vx_max_mps"] < 0.001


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
    """The demo's stepper with the line's controls held per interval plus feedback. Measured at
    8 m: +0.021 % lap time, 0.29 m largest distance from the line, 0.22 m over an edge at worst:
    the demo layer splits the rear force by each wheel's headroom (a yaw moment of up to 1.6 kN m
    that the lap-time layer's equal split did not plan) and the line touches the edges at the
    apexes, so the tracking error shows as a negative margin (docs/lap-time.md)."""
    sim = resimulate(lap)
    assert sim.lap_time_s is not None, "the simulated car did not finish the lap"
    assert sim.lap_time_s == pytest.approx(lap.lap_time_s, rel=5e-4)
    assert sim.max_offset_error_m < 0.35
    assert sim.min_edge_margin_m > -0.25


def test_250hz_lap_time_layer_step_drives_the_line_too(lap):
    """Registry car_ocp_step, forces as inputs (measured +0.047 %, 0.22 m, margin -0.08 m; what
    remains is the 8 m discretisation: at 3 m 3.6 cm and -1.1 cm)."""
    sim = resimulate(lap, layer="ocp")
    assert sim.lap_time_s == pytest.approx(lap.lap_time_s, rel=1e-3)
    assert sim.max_offset_error_m < 0.3
    assert sim.min_edge_margin_m > -0.12


def test_projection_window_covers_one_step_along_the_centre_line_by_hand():
    """Two nodes: 40 m/s at n = 3 m inside a 5 m-radius turn moves along the centre line at
    40 / (1 - 3 / 5) = 100 m/s; 60 m/s at n = -2 m outside a 10 m one at 60 / 1.2 = 50 m/s. In one
    4 ms step, twice 100 m/s is 0.8 m: 3.2 samples of the finest spacing 0.25 m, 4 rounded up, one
    more for the rounding: -5 .. 5 (the faster node's own speed would give 3, ``1 + n kappa`` 4)."""
    from types import SimpleNamespace
    from ocp.solver.checks import PROJECTION_SPEED_MARGIN
    assert PROJECTION_SPEED_MARGIN == 2.0
    track = SimpleNamespace(s=np.array([0.0, 0.25, 1.0, 2.0]),
                            at=lambda s: {"curvature": np.where(np.asarray(s) < 1, 0.2, 0.1)})
    line = SimpleNamespace(s_m=np.array([0.5, 1.5]), speed_mps=np.array([40.0, 60.0]), n_m=np.array([3.0, -2.0]))
    assert projection_window(track, line, dt=1 / 250).tolist() == list(range(-5, 6))


def test_tum_racecar_lap_keeps_every_limit_where_it_binds(limited_lap):
    """Power F_drive vx <= P_max at every collocation point, the force, speed and rate limits,
    the friction ellipse (registry forces, D = ellipse_radius), the floor of cos(xi + beta) far
    away, and the track edges along the collocation polynomial (margin >= -1 cm; measured
    -0.44 cm at 3 m, -2.4 cm at 8 m)."""
    res = limited_lap
    assert res.success, res.status
    assert res.lap_time_s == pytest.approx(LIMITED_LAP_S, rel=REGRESSION_REL)
    rep = limit_report(res)
    for name in ("power", "F_drive", "F_brake", "v_max", "delta_rate", "F_drive_rate", "F_brake_rate"):
        assert 0.999 <= rep[name] <= 1 + 1e-6, (name, rep[name])        # binds, and is kept
    for name in ("delta", "v_min"):
        assert rep[name] <= 1 + 1e-6, (name, rep[name])
    assert rep["ellipse"] <= np.sqrt(1 + HEADROOM_EPS) + 1e-6
    assert rep["cos_min"] > 0.9 > COS_FLOOR
    assert rep["edge_margin_m"] >= -0.01, rep


def test_warm_start_from_the_solution_converges_in_few_iterations(lap):
    again = ocp.solve_lap(lap.track, lap.car, step_m=STEP_M, warm_start=lap, compile=False)
    assert again.success
    assert again.iterations < lap.iterations / 2
    assert again.lap_time_s == pytest.approx(lap.lap_time_s, rel=1e-4)


def test_a_racing_line_files_path_is_a_warm_start(lap, tmp_path):
    """The path of a written ``racing_line.json`` starts a solve as the line itself does (the same
    iterates: the same guess, interpolated from the same channels)."""
    ocp.write_outputs(lap, tmp_path / "out", plots=False)
    path = tmp_path / "out" / "racing_line.json"
    from_line = ocp.solve_lap(lap.track, lap.car, step_m=STEP_M, warm_start=ocp.RacingLine.from_json(path),
                              compile=False, max_iter=3)
    from_path = ocp.solve_lap(lap.track, lap.car, step_m=STEP_M, warm_start=str(path), compile=False, max_iter=3)
    cold = ocp.solve_lap(lap.track, lap.car, step_m=STEP_M, compile=False, max_iter=3)
    assert from_path.lap_time_s == from_line.lap_time_s
    assert abs(from_path.lap_time_s - lap.lap_time_s) < abs(cold.lap_time_s - lap.lap_time_s)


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
    assert doc["schema"] == "mphub.racing_line/2"
    assert set(doc) == {"schema", "lap_time_s", "status", "car", "car_params", "track", "viaduct", "line"}
    assert set(doc["line"]) == set(JSON_LINE_FIELDS + OPTIONAL_LINE_FIELDS) | set(wheel_columns())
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
    assert np.array_equal(back.Fz_N, lap.racing_line.Fz_N) and np.array_equal(back.util, lap.racing_line.util)


def test_pandas_reads_racing_line_csv_with_its_defaults(lap, tmp_path):
    import pandas as pd
    path = lap.racing_line.to_csv(tmp_path / "racing_line.csv")
    df = pd.read_csv(path)
    line = lap.racing_line
    assert list(df.columns[:3]) == ["s_m", "t_s", "x_m"] and len(df) == line.s_m.size
    assert {f"{q}_{w}{u}" for q, u in (("Fz", "_N"), ("Fx", "_N"), ("Fy", "_N"), ("alpha", "_rad"), ("util", ""))
            for w in WHEELS} <= set(df.columns)
    assert np.allclose(df["vx_mps"], line.vx_mps, rtol=1e-8)
    assert np.allclose(df["Fz_RL_N"], line.Fz_N[2], rtol=1e-8)     # row RL of the 4 x N array
    assert np.allclose(df["util_FR"], line.util[1], rtol=1e-8)


@pytest.mark.parametrize("which", ["lap", "limited_lap"])
def test_wheel_loads_add_up_to_weight_plus_downforce_at_every_node(which, request):
    """Independent of the model's code: m g + 1/2 rho Cl A v^2 from the car's numbers and the
    node's speed (no wheel lifts on a lap)."""
    result = request.getfixturevalue(which)
    line, c = result.racing_line, result.car
    load = c.m * c.g + 0.5 * c.rho * c.Cl * c.A * (line.vx_mps ** 2 + line.vy_mps ** 2)
    assert np.max(np.abs(line.Fz_N.sum(axis=0) - load) / load) <= 1e-9
    assert line.Fz_N.min() > 0


@pytest.mark.parametrize("which", ["lap", "limited_lap"])
def test_wheel_utilisation_stays_within_the_friction_ellipse(which, request):
    """util = |F| / D <= 1, up to the ellipse's smoothing sqrt(1 + HEADROOM_EPS) and IPOPT's
    tolerance, and it reaches the limit somewhere (a lap at the grip limit)."""
    result = request.getfixturevalue(which)
    line, c = result.racing_line, result.car
    assert line.util.max() <= np.sqrt(1 + HEADROOM_EPS) + 1e-6
    assert line.util.max() >= 0.99
    from mphub_sym.tyre import ellipse_radius
    D = np.maximum(np.array(ellipse_radius(line.Fz_N, c.mu, c.k_load, c.Fz0, c.ellipse_load_sensitivity)), D_FLOOR_N)
    assert np.allclose(line.util, np.hypot(line.Fx_N, line.Fy_N) / D, rtol=1e-9, atol=1e-12)
    peak = ocp.LapProblem(result.track, c).peak_slip_angles()        # the slip limit, front and rear
    assert np.all(np.abs(line.alpha_rad) <= np.repeat(peak, 2)[:, None] * (1 + 1e-6))


def test_an_old_racing_line_json_reads_without_wheel_channels(repo_root):
    old = ocp.RacingLine.from_json(repo_root / "tests" / "data" / "racing_line_default.json")
    assert not old.has_wheels and old.Fz_N is None
    assert "Fz_FL_N" not in old.channels() and "vx_mps" in old.channels()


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
        forces = ocp.solver.problem.car_ocp_forces()(x=ocp.solver.problem.body_state(z), u=u, a_lt=a_lt, p=car.vector())
        Fz, Fx = np.array(forces["Fz"]).ravel(), np.array(forces["Fx"]).ravel()
        D = np.array([float(mu_effective(0.0, car.mu, car.k_load, car.Fz0)) * f if unloaded
                      else float(peak_force(f, car.mu, car.k_load, car.Fz0)) for f in Fz])
        assert np.array(out["fx"]).ravel() == pytest.approx(Fx / D, rel=1e-12, abs=1e-15)


def test_telemetry_mf4_holds_the_same_channels_and_units_as_telemetry_csv(lap, tmp_path):
    import pandas as pd
    from asammdf import MDF
    from ocp.output.telemetry import write_telemetry
    rate = 50.0
    paths = write_telemetry(lap.racing_line, rate, lap.track.length, tmp_path)
    df = pd.read_csv(paths["telemetry.csv"])
    assert df.columns[0] == "t_s"
    assert set(df.columns[1:]) == set(lap.racing_line.channels()) - {"t_s"}
    t = df["t_s"].to_numpy()
    assert t[0] == 0.0 and np.allclose(np.diff(t), 1 / rate, rtol=0, atol=1e-12)
    assert t[-1] < lap.lap_time_s <= t[-1] + 1 / rate          # over the whole lap, its end not repeated
    assert np.all(np.diff(df["s_m"]) > 0) and df["s_m"].iloc[-1] < lap.track.length
    units = {"t_s": "s", "vx_mps": "m/s", "ax_mps2": "m/s^2", "kappa_radpm": "rad/m", "Fz_FL_N": "N",
             "alpha_RR_rad": "rad", "util_FL": "-", "r_radps": "rad/s"}
    with MDF(paths["telemetry.mf4"]) as mdf:
        assert mdf.version.startswith("4.")
        names = {n for n in mdf.channels_db if n not in ("t", "time")}
        assert names == set(df.columns[1:])
        for name in df.columns[1:]:
            sig = mdf.get(name)
            assert np.array_equal(sig.samples, df[name].to_numpy()), name
            assert np.array_equal(sig.timestamps, t), name
            if name in units:
                assert sig.unit == units[name], name


def test_telemetry_holds_the_controls_and_interpolates_the_states_between_nodes(lap):
    """At a node's time each channel is the node's value; half-way to the next, a state is the
    mean of the two nodes' and a control the first node's (held over its interval)."""
    from ocp.output.telemetry import time_channels
    line = lap.racing_line
    k = 10
    mid = 0.5 * (line.t_s[k] + line.t_s[k + 1])
    rate = 1.0 / mid                                           # sample 1 falls half-way between nodes k, k + 1
    ch = time_channels(line, rate, lap.track.length)
    assert ch["t_s"][1] == pytest.approx(mid, rel=1e-15)
    assert ch["vx_mps"][1] == pytest.approx(0.5 * (line.vx_mps[k] + line.vx_mps[k + 1]), rel=1e-12)
    assert ch["Fz_RL_N"][1] == pytest.approx(0.5 * (line.Fz_N[2, k] + line.Fz_N[2, k + 1]), rel=1e-12)
    assert ch["delta_rad"][1] == line.delta_rad[k] and ch["F_drive_N"][1] == line.F_drive_N[k]


def test_mphub_lap_tol_is_ipopts_tolerance(tmp_path, capsys):
    """``--tol 1e-3`` stops IPOPT sooner on a lap within 1e-4 of the default's, and the summary
    records the tolerance; one outside 1e-10 to 1e-2 is refused before any work."""
    runs = {}
    for tol in ("1e-6", "1e-3"):
        out = tmp_path / tol
        assert mphub_main(["lap", "--track", "rounded_rectangle", "--car", "tum-racecar", "--step", "8", "--tol", tol,
                           "--no-plots", "--quiet", "--out", str(out)]) == 0
        runs[tol] = json.loads((out / "summary.json").read_text())
        assert runs[tol]["ipopt_tol"] == float(tol)
    assert runs["1e-3"]["iterations"] < runs["1e-6"]["iterations"]
    assert runs["1e-3"]["lap_time_s"] == pytest.approx(runs["1e-6"]["lap_time_s"], rel=1e-4)
    capsys.readouterr()
    assert mphub_main(["lap", "--tol", "0", "--out", str(tmp_path / "zero")]) == 2
    assert "--tol: must be between 1e-10 and 0.01, got 0" in capsys.readouterr().err
    assert not (tmp_path / "zero").exists()


def test_mphub_lap_rate_writes_the_telemetry_at_the_default_rate(tmp_path, capsys):
    import pandas as pd
    out = tmp_path / "lap"
    code = mphub_main(["lap", "--track", "rounded_rectangle", "--step", "8", "--rate", "--no-plots", "--quiet",
                       "--out", str(out)])
    assert code == 0
    assert "telemetry.csv" in capsys.readouterr().out
    df = pd.read_csv(out / "telemetry.csv")
    lap_time = json.loads((out / "summary.json").read_text())["lap_time_s"]
    assert len(df) == int(np.ceil(lap_time * 100.0)) and df["t_s"].iloc[1] == 0.01     # 100 Hz
    assert (out / "telemetry.mf4").stat().st_size > 0
