"""Layer-1 checks of the tyre, aero and car models against closed forms and references."""
import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import mphub_sym as ms
from mphub_sym import registry, verify
from mphub_sym.car import double_track_rhs, wheel_loads
from mphub_sym.tyre import magic_formula, mu_effective

P = ms.seed_car()


def _assert_rows(rows):
    for row in rows:
        assert row.passed, row


def test_static_wheel_loads_are_m_g_b_over_2L_front_and_m_g_a_over_2L_rear():
    _assert_rows(verify.check_static_wheel_loads())


@settings(max_examples=100, deadline=None)
@given(st.floats(-9, 9), st.floats(-9, 9), st.floats(0, 8000))
def test_sum_of_wheel_loads_is_mg_plus_downforce_where_no_wheel_lifts(ax, ay, Fd):
    Fz = np.array([float(f) for f in wheel_loads(ax, ay, Fd, P)])
    if np.all(Fz > 0):
        assert Fz.sum() == pytest.approx(P.m * P.g + Fd, rel=1e-12)
    assert np.all(Fz >= 0)


def test_load_transfer_equals_m_ax_h_over_L_and_2_share_m_ay_h_over_track():
    _assert_rows(verify.check_load_transfer())


def test_positive_lateral_acceleration_loads_the_right_wheels_and_braking_the_front():
    FL, FR, RL, RR = (float(f) for f in wheel_loads(0.0, 5.0, 0.0, P))
    assert FR > FL and RR > RL
    FL, FR, RL, RR = (float(f) for f in wheel_loads(-5.0, 0.0, 0.0, P))
    assert FL + FR > RL + RR


def test_magic_formula_positive_slip_gives_positive_force_and_peaks_at_D():
    alpha = np.linspace(-0.5, 0.5, 2001)
    F = np.array([float(magic_formula(a, 1000.0, 10, 1.9, 0.97)) for a in alpha])
    assert np.all(F[alpha > 0] > 0) and np.all(F[alpha < 0] < 0)
    assert F.max() == pytest.approx(1000.0, rel=1e-4)


def test_load_sensitivity_lowers_friction_with_load():
    assert float(mu_effective(P.Fz0, P.mu, P.k_load, P.Fz0)) == pytest.approx(P.mu)
    assert float(mu_effective(2 * P.Fz0, P.mu, P.k_load, P.Fz0)) == pytest.approx(P.mu * 0.9)


def test_cornering_stiffness_jacobian_equals_BCD():
    _assert_rows(verify.check_cornering_stiffness_jacobian())


def test_car_rhs_jacobians_match_central_finite_differences():
    _assert_rows(verify.check_rhs_jacobians())


def test_rk4_error_is_fourth_order():
    _assert_rows(verify.check_rk4_order())      # 4.058 measured, |order - 4| <= 0.1


def test_low_speed_turn_settles_at_the_parallel_steer_ackermann_angle():
    _assert_rows(verify.check_ackermann())


def test_turn_radius_grows_with_front_share_of_lateral_transfer_by_at_least_1_3_m_a_step():
    _assert_rows(verify.check_front_share_trend())


def test_bicycle_steady_steer_of_under_and_oversteering_cars_matches_atan_L_over_R_plus_K_ay():
    _assert_rows(verify.check_bicycle_understeer())


def test_double_track_approaches_bicycle_with_the_square_of_the_track_width():
    _assert_rows(verify.check_double_track_approaches_bicycle())


def test_sx_mx_and_float_evaluation_agree():
    _assert_rows(verify.check_backends_agree())


def test_fixed_point_residual_is_small_and_shrinks_with_iterations():
    _assert_rows(verify.check_fixed_point_residual())
    from mphub_sym.car import demo_forces
    x, u = [0, 0, 0, 30.0, -0.5, 0.5], [0.05, 0.5, 0.0]
    res = [np.hypot(float(w.lt_residual_ax), float(w.lt_residual_ay))
           for w in (demo_forces(x, u, P, n) for n in (1, 2, 4, 8))]
    assert res[0] > res[1] > res[2] > res[3]


def test_handbrake_locks_the_rear_and_cuts_rear_grip():
    from mphub_sym.powertrain import actuator_forces
    Fy, D = [800.0, 900.0, 700.0, 750.0], [3000.0, 3100.0, 2900.0, 3050.0]
    s = [f / d for f, d in zip(Fy, D)]
    Fz = [2500.0] * 4
    Fx, Fy_hb = actuator_forces(s, D, D, Fz, 15.0, 0.7, 1.0, P)
    # locked: the sliding force D against the motion with 15 % of the lateral force, scaled onto
    # the friction circle (|F| = D)
    for i, keep in ((2, 0.15 * 700.0), (3, 0.15 * 750.0)):
        scale = D[i] / np.hypot(D[i], keep)
        assert float(Fx[i]) == pytest.approx(-D[i] * scale, rel=1e-14)
        assert float(Fy_hb[i]) == pytest.approx(keep * scale, rel=1e-14)
    assert [float(f) for f in Fx[:2]] == [0.0, 0.0]
    assert [float(f) for f in Fy_hb[:2]] == pytest.approx([800.0, 900.0], rel=1e-15)
    Fx_rev, _ = actuator_forces(s, D, D, Fz, -3.0, 0.0, 0.5, P)
    assert [float(f) for f in Fx_rev[2:]] == pytest.approx([0.5 * 2900.0, 0.5 * 3050.0], rel=1e-15)
    # drive on the headroom: D sqrt(1 - (Fy/D)^2) is the friction circle's sqrt(D^2 - Fy^2)
    Fx_drive, _ = actuator_forces(s, D, D, Fz, 15.0, 0.7, 0.0, P)
    assert [float(f) for f in Fx_drive[2:]] == pytest.approx(
        [0.7 * np.sqrt(D[i] ** 2 - Fy[i] ** 2) for i in (2, 3)], rel=1e-14)


def test_rear_drive_uses_friction_ellipse_headroom_and_front_is_free_rolling():
    diag = registry.car_diagnostics()
    out = diag([0, 0, 0, 20.0, 0.2, 0.2], [0.04, 1.0, 0.0], P.vector())
    Fz, Fx, Fy = (np.array(out[i]).ravel() for i in range(3))
    grip = np.array(out[4]).ravel()
    assert Fx[:2] == pytest.approx([0, 0], abs=0)
    assert grip[2:] == pytest.approx([1, 1], rel=1e-12)


def test_wrong_length_state_or_input_raises():
    with pytest.raises(ValueError, match="car state"):
        double_track_rhs([0, 0, 0, 1], [0, 0, 0], P)
    with pytest.raises(ValueError, match="car input"):
        double_track_rhs([0, 0, 0, 1, 0, 0], [0, 0], P)
    with pytest.raises(RuntimeError):
        ms.car_step()(np.zeros(5), np.zeros(3), P.vector())


def test_car_step_is_a_named_function_with_parameters_as_input():
    f = ms.car_step(dt=0.004)
    assert f.name_in() == ["x", "u", "p"] and f.name_out() == ["x_next"]
    x1 = np.array(f([0, 0, 0, 20, 0, 0], [0, 0, 0], P.vector())).ravel()
    assert x1[0] == pytest.approx(20 * 0.004, rel=1e-3)
    grass = P.replace(mu=0.6).vector()
    a_tar = np.array(f([0, 0, 0, 20, 0, 0], [0.1, 0, 0], P.vector())).ravel()
    a_grass = np.array(f([0, 0, 0, 20, 0, 0], [0.1, 0, 0], grass)).ravel()
    assert abs(a_grass[5]) < abs(a_tar[5])


def test_registry_names_every_function():
    for name, builder in ms.REGISTRY.items():
        fn = ms.get(name) if name != "car_rollout" else ms.get(name, n_steps=4)
        assert isinstance(fn, ca.Function)
    with pytest.raises(KeyError, match="no registry Function"):
        ms.get("car_stepp")


def test_checked_rollout_refuses_nan_and_wrong_shapes():
    from mphub_sym.simulate import rollout
    X = rollout([0, 0, 0, 10.0, 0, 0], np.zeros((3, 5)), P)
    assert X.shape == (6, 5) and np.all(np.isfinite(X))
    with pytest.raises(ValueError, match="non-finite value nan at index"):
        rollout([0, 0, 0, np.nan, 0, 0], np.zeros((3, 5)), P)
    with pytest.raises(ValueError, match=r"U \(rows delta, thr, hb\) must have shape \(3, 'N'\)"):
        rollout([0, 0, 0, 10.0, 0, 0], np.zeros((2, 5)), P)
    with pytest.raises(ValueError, match="x0"):
        rollout([0, 0, 0, 10.0], np.zeros((3, 5)), P)


def test_throttle_and_handbrake_are_clipped_to_their_ranges():
    f = ms.car_rhs()
    x = [0, 0, 0, 20.0, 0, 0]
    assert np.array(f(x, [0, 5.0, 0], P.vector())) == pytest.approx(np.array(f(x, [0, 1.0, 0], P.vector())))
    assert np.array(f(x, [0, 0, 3.0], P.vector())) == pytest.approx(np.array(f(x, [0, 0, 1.0], P.vector())))


def test_ellipse_radius_spans_peak_force_to_load_insensitive_mu_fz():
    from mphub_sym.tyre import ellipse_radius, mu_effective, peak_force
    for Fz in (500.0, 3000.0, 6500.0):
        assert float(ellipse_radius(Fz, 1.3, 0.1, 4000.0, 1.0)) == float(peak_force(Fz, 1.3, 0.1, 4000.0))
        assert float(ellipse_radius(Fz, 1.3, 0.1, 4000.0, 0.0)) == pytest.approx(
            float(mu_effective(0.0, 1.3, 0.1, 4000.0)) * Fz, rel=1e-15)
        assert float(ellipse_radius(Fz, 1.3, 0.1, 4000.0, 0.4)) == pytest.approx(
            float(mu_effective(0.4 * Fz, 1.3, 0.1, 4000.0)) * Fz, rel=1e-14)
