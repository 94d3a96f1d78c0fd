"""Hand-derived references for the lap-time problem's relations (``ocp/solver/problem.py`` and the
constraints the transcription builds from them).

One state of TUM's car, worked out from the formulas alone (plain arithmetic, no call into the
model): the s-domain model ``ocp.lap_model`` (dz/ds, dt/ds, the friction-ellipse terms, slip angles,
the load-transfer residual) and the interval constraints of the NLP (peak slip, friction ellipse,
power, load transfer) evaluated at that state.
"""
from __future__ import annotations

import numpy as np
import pytest

import ocp
from mphub_sym import tum_racecar
from ocp.solver.transcription import RadauCollocation

REL = 1e-12

# TUM's car (tum_racecar): m = 1200 kg, Iz = 1200 kg m^2, a = 1.6, b = 1.4, h = 0.38 m, tracks 1.6 m,
# tyres B = 10, C = 2.5, E = 1 (peak force D = Fz (1 - Fz / 30000)), ellipse radius mu (1 + k) Fz = Fz
# (ellipse_load_sensitivity = 0), aero 0.75 v^2 drag, 1.2 v^2 downforce (37.5 % front), rear-wheel
# drive, brakes on the rear here (CAR: so the front share of any net force is 0; its blend from the
# drive to the brake split has its own hand test in test_references.py), rolling resistance 0.013 Fz,
# P_max = 230 kW.
# State: vx = 25, vy = 0.3 m/s, r = 0.35 rad/s, n = 1.5 m, xi = 0.05 rad on kappa = 0.02 1/m;
# controls delta = 0.06 rad, F_drive = 4000 N, F_brake = 0; loads set by ax = 2, ay = 8 m/s^2.
Z = [25.0, 0.3, 0.35, 1.5, 0.05]
U = [0.06, 4000.0, 0.0]
A_LT = [2.0, 8.0]
KAPPA = 0.02
CAR = tum_racecar().replace(brake_split_f=0.0)
HAND = {
    # loads: axles 5493.6 + 281.2905 - 1200 * 2 * 0.38 / 3 (= 304) front, 6278.4 + 468.8175 + 304 rear,
    # 1140 N lateral transfer a side
    "Fz": [1595.4452499999998, 3875.4452499999998, 2385.6087500000003, 4665.60875],
    # Fx = (0, 0, 2000, 2000) - 0.013 Fz; Fy = D sin(2.5 atan(atan(10 alpha)))
    "Fx": [-20.740788249999994, -50.380788249999995, 1968.98708625, 1939.34708625],
    "Fy": [859.9075029415135, 1967.97558920436, 417.72702270722465, 733.2267354765689],
    "alpha": [0.0252243813295943, 0.025994126848227522, 0.007685932793673736, 0.007515681272695631],
    # body accelerations from the wheel forces (front ones turned by delta), drag 468.75 N
    "a": [2.6658494803134247, 3.3079028774694708],
    # v = sqrt(25^2 + 0.3^2) = 25.001799935204666, beta = atan2(0.3, 25) = 0.011999424049761282,
    # dt/ds = (1 - 1.5 * 0.02) / (v cos(0.05 + beta)) = 0.03887189316354864 s/m
    "dt_ds": 0.03887189316354864,
    # dz/ds = dt/ds * [vx', vy', r', vx sin xi + vy cos xi] and dt/ds r - kappa, with
    # vx' = ax + vy r = 2.7708494803134247, vy' = ay - vx r = -5.442097122530529,
    # r' = Mz / Iz: the moment of the four wheel forces 2850.9309189870596 N m without the steered
    # front wheels' track term, plus that term 0.8 (Fy_FL - Fy_FR) sin 0.06 = -53.15536152346488 N m
    # (steer_track_yaw = 1): 2797.775557463595 / 1200 = 2.331479631219662
    "dz_ds": [0.1077081649710177, -0.2115446179326622, 0.09062902713776048, 0.060216617233059884,
              -0.006394837392757978],
    # fx = Fx / D, grip2 = (Fx^2 + Fy^2) / (D^2 + 1e-6), D = Fz; headroom = sqrt(1 + eps) u /
    # sqrt(u + eps) with u = 1 - (Fy / D)^2, eps = 1e-4 (the smooth inner friction ellipse)
    "fx": [-0.013, -0.013, 0.8253604394475832, 0.4156686062134978],
    "grip2": [0.29066467171064936, 0.2580362582232058, 0.711880882401498, 0.19747828580512677],
    "headroom": [0.8423035574042382, 0.861456300995683, 0.9845485802219313, 0.987572597255504],
    # residual of the exact load transfer: the accelerations the forces give minus those the loads used
    "lt_residual": [0.6658494803134247, -4.692097122530529],
}


def test_time_per_distance_at_an_offset_slipping_state_matches_hand_value():
    """(1 - n kappa) / (v cos(xi + beta)) = 0.97 / (25.001799935204666 cos(0.061999424049761282))."""
    assert float(ocp.time_per_distance(1.5, 0.05, 25.0, 0.3, KAPPA)) == pytest.approx(HAND["dt_ds"], rel=REL)
    # off the line towards the inside of a left-hander the path is shorter: n = -2 on kappa = 0.02
    assert float(ocp.time_per_distance(-2.0, 0.0, 20.0, 0.0, KAPPA)) == pytest.approx(1.04 / 20.0, rel=REL)


def test_lap_model_outputs_at_one_state_match_hand_values():
    out = ocp.lap_model("exact")(z=Z, u=U, a_lt=A_LT, kappa=KAPPA, p=CAR.vector())
    for key in ("dz_ds", "dt_ds", "grip2", "fx", "headroom", "alpha", "lt_residual", "a"):
        assert np.array(out[key]).ravel() == pytest.approx(np.atleast_1d(HAND[key]), rel=REL, abs=1e-15), key


@pytest.fixture(scope="module")
def interval_rows():
    """Every interval of the default track (20 m steps, TUM's car) at the hand state: the NLP's
    constraint rows by name, one column per interval (the collocation points all at the state)."""
    problem = ocp.LapProblem(ocp.default_track(), CAR)
    transcription = RadauCollocation(step_m=20.0, compile=False)
    nlp = transcription.build(problem)
    Sz, Su, Sa = transcription.scales(problem)
    d = transcription.degree
    column = np.concatenate([np.asarray(Z) / Sz] * d + [np.asarray(U) / Su] + [np.asarray(A_LT) / Sa] * d)
    assert column.size == nlp["nw"]
    g = np.array(nlp["g_fun"](np.tile(column, nlp["N"]), nlp["p"])).ravel().reshape(nlp["N"], -1)
    rows = {name: g[:, i] for i, name in enumerate(nlp["names"])}
    grid = {"h": nlp["h"], "kappa": problem.track.interval_curvature(nlp["s"], nlp["h"]), "Sz": Sz, "Su": Su}
    return rows, Sa, grid


def test_interval_power_constraint_is_F_drive_vx_over_P_max(interval_rows):
    """4000 N * 25 m/s / 230 kW = 0.43478260869565216 at every collocation point of every interval."""
    rows, _, _ = interval_rows
    for j in (1, 2):
        assert rows[f"power (point {j})"] == pytest.approx(0.43478260869565216, rel=REL)


def test_interval_friction_ellipse_row_is_fx_over_headroom(interval_rows):
    """|fx| <= headroom as one row per wheel in [-1, 1]: fx / headroom (the hand headroom is far
    above the floor), e.g. -0.013 / 0.8423035574042382 on the front left."""
    rows, _, _ = interval_rows
    for i, wheel in enumerate(("FL", "FR", "RL", "RR")):
        for j in (1, 2):
            assert rows[f"friction ellipse {wheel} (point {j})"] == pytest.approx(
                HAND["fx"][i] / HAND["headroom"][i], rel=REL)


def test_ellipse_share_floors_a_vanishing_headroom():
    """At |Fy| = D the headroom is 0: the share divides by HEADROOM_FLOOR (1e-6), finite."""
    from ocp.solver.problem import HEADROOM_FLOOR, ellipse_share
    assert float(ellipse_share(0.0, 0.0)) == 0.0
    assert float(ellipse_share(-2e-6, 0.0)) == pytest.approx(-2.0, rel=1e-15)
    assert float(ellipse_share(0.25, 0.5)) == pytest.approx(0.5, rel=1e-15)
    assert HEADROOM_FLOOR == 1e-6


def test_interval_peak_slip_rows_are_alpha_over_the_closed_form_peak(interval_rows):
    """TUM's tyre (E = 1) peaks at alpha* = tan(tan(pi/5)) / 10 = 0.08887102277262934 rad."""
    rows, _, _ = interval_rows
    for i, wheel in enumerate(("FL", "FR", "RL", "RR")):
        assert rows[f"peak slip {wheel} (point 1)"] == pytest.approx(HAND["alpha"][i] / 0.08887102277262934, rel=REL)


def test_interval_load_transfer_rows_are_the_residual_in_g(interval_rows):
    rows, Sa, _ = interval_rows
    assert Sa == pytest.approx([9.81, 9.81])
    for k, name in enumerate(("ax", "ay")):
        assert rows[f"load transfer {name} (point 2)"] == pytest.approx(HAND["lt_residual"][k] / 9.81, rel=REL)


def test_interval_collocation_and_rate_rows_follow_the_hand_dz_ds_at_each_intervals_curvature(interval_rows):
    """With every point at the state the polynomial's slope is 0, so each collocation row is
    ``-h dz/ds / Sz`` at that interval's curvature kappa_k: ``dt/ds(kappa) = 0.03887189316354864
    (1 - 1.5 kappa) / 0.97`` times ``[vx', vy', r', vx sin xi + vy cos xi]``, and
    ``dt/ds(kappa) r - kappa`` for xi. The interval lasts ``h dt/ds(kappa)`` (the quadrature weights
    sum to 1); with the controls held every rate row is 0."""
    rows, _, grid = interval_rows
    h, kappa, Sz, Su = grid["h"], grid["kappa"], grid["Sz"], grid["Su"]
    dt_ds = HAND["dt_ds"] * (1 - 1.5 * kappa) / 0.97
    rates = HAND["dz_ds"][:4] / np.array([HAND["dt_ds"]] * 4)        # [vx', vy', r', n'] per unit time
    expected = [dt_ds * rates[i] for i in range(4)] + [dt_ds * 0.35 - kappa]
    for i, name in enumerate(("vx", "vy", "r", "n", "xi")):
        for j in (1, 2):
            assert rows[f"collocation {name} (point {j})"] == pytest.approx(-h * expected[i] / Sz[i], rel=1e-11), name
    for name in ("delta", "F_drive", "F_brake"):
        assert np.all(rows[f"rate {name}"] == 0.0), name


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_interval_rate_rows_are_the_control_change_over_rate_max_and_the_intervals_time(degree):
    """One row per rate in [-1, 1]: ``(u_k+1 - u_k) / (rate_max h dt/ds(kappa_k))`` (TUM's 1.75
    rad/s, 140 kN/s, 400 kN/s), the interval's time ``h dt/ds`` as in the collocation rows, with
    the controls alternating by ``du = [0.01 rad, 500 N, 800 N]`` between intervals. At every
    degree: backward Euler (degree 1) once counted half of each interval's time."""
    problem = ocp.LapProblem(ocp.default_track(), tum_racecar())
    transcription = RadauCollocation(step_m=20.0, degree=degree, compile=False)
    nlp = transcription.build(problem)
    Sz, Su, Sa = transcription.scales(problem)
    d, N, h = transcription.degree, nlp["N"], nlp["h"]
    du = np.array([0.01, 500.0, 800.0])
    W = []
    for k in range(N):
        u = np.asarray(U) + (k % 2) * du
        W.append(np.concatenate([np.asarray(Z) / Sz] * d + [u / Su] + [np.asarray(A_LT) / Sa] * d))
    g = np.array(nlp["g_fun"](np.concatenate(W), nlp["p"])).ravel().reshape(N, -1)
    kappa = problem.track.interval_curvature(nlp["s"], h)
    dt = h * HAND["dt_ds"] * (1 - 1.5 * kappa) / 0.97
    change = np.array([((k + 1) % N % 2) - (k % 2) for k in range(N)])     # +1, -1, ... (0 at an odd wrap)
    for i, (name, rate) in enumerate((("delta", 1.75), ("F_drive", 140e3), ("F_brake", 400e3))):
        got = g[:, nlp["names"].index(f"rate {name}")]
        assert got == pytest.approx(change * du[i] / (rate * dt), rel=1e-11), name


def test_the_ellipse_is_one_row_where_its_radius_exceeds_the_tyres_peak_force():
    """tum-racecar's ellipse radius mu_eff(0) Fz exceeds its peak force mu_eff(Fz) Fz (k_load
    0.25): one row per wheel. The seed car's radius is its peak force (sensitivity 1), where the
    headroom vanishes at the peak: two rows, fx - headroom <= 0 and fx + headroom >= 0."""
    from mphub_sym import seed_car
    from ocp.solver.problem import LapStructure
    tum = tum_racecar()
    assert LapStructure.of(tum).one_ellipse_row
    for car in (seed_car(), tum.replace(ellipse_load_sensitivity=1.0), tum.replace(k_load=0.0)):
        assert not LapStructure.of(car).one_ellipse_row
    _, lbg, ubg, names = RadauCollocation().interval_function(LapStructure.of(seed_car()))
    drive, brake = names.index("friction ellipse RL drive (point 1)"), names.index("friction ellipse RL brake (point 1)")
    assert (lbg[drive], ubg[drive], lbg[brake], ubg[brake]) == (-np.inf, 0.0, 0.0, np.inf)
    assert "friction ellipse RL (point 1)" not in names


@pytest.mark.parametrize("degree", [1, 2, 3, 5])
def test_radau_quadrature_integrates_polynomials_to_degree_2d_minus_2_from_the_collocation_points(degree):
    """Radau IIA's weights on its ``d`` points integrate ``t^k`` over [0, 1] to ``1 / (k + 1)``
    for every ``k <= 2 d - 2``, with no weight on the interval's start ``tau_0 = 0``; the
    derivative matrix differentiates ``t^k`` exactly for ``k <= d`` at every point."""
    from ocp.solver.transcription import collocation_matrices
    tau, C, B = collocation_matrices(degree)
    assert B[0] == 0.0
    for k in range(2 * degree - 1):
        assert B @ tau ** k == pytest.approx(1.0 / (k + 1), rel=1e-13), k
    for k in range(1, degree + 1):
        assert C.T @ tau ** k == pytest.approx(k * tau ** (k - 1), rel=1e-12, abs=1e-12), k


@pytest.mark.parametrize("degree", [0, 10, 2.0, True, "2"])
def test_a_collocation_degree_outside_1_to_9_is_refused_with_its_value(degree):
    with pytest.raises(ValueError, match=r"collocation degree must be a whole number from 1 to 9, got"):
        ocp.solve_lap("rounded_rectangle", tum_racecar(), step_m=8.0, degree=degree)
