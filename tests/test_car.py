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
DT_SIM = 0.004
"""The simulation's step, s (250 Hz)."""


def _assert_rows(rows):
    for row in rows:
        assert row.passed, row


def test_static_wheel_loads_are_m_g_b_over_2L_front_and_m_g_a_over_2L_rear():
    _assert_rows(verify.check_static_wheel_loads())


ASYMMETRIC = P.replace(a=1.2, b=1.5, track_r=1.5, tllt_f=0.6)
"""The seed car with a != b, two track widths and a front roll-stiffness share of 0.6, so that a
front/rear or left/right mix-up in the wheel loads changes them."""


@settings(max_examples=100, deadline=None)
@given(st.floats(-9, 9), st.floats(-9, 9), st.floats(0, 8000))
def test_wheel_loads_below_lift_are_the_textbook_closed_forms(ax, ay, Fd):
    """Each wheel: half its axle's static load ``m g b / L`` (front) or ``m g a / L`` (rear) and
    of its axle's downforce (``aero_balance`` to the front), minus (front) or plus (rear) half of
    ``m ax h / L``, minus (left) or plus (right) ``share m ay h / track`` of its axle. Within
    +-9 m/s^2 no wheel of this car lifts (its lightest wheel keeps 190 N at the corners of the
    range), so the clamps of ``wheel_loads`` must be inactive."""
    c = ASYMMETRIC
    L = c.a + c.b
    front = c.m * c.g * c.b / L + c.aero_balance * Fd - c.m * ax * c.h / L
    rear = c.m * c.g * c.a / L + (1 - c.aero_balance) * Fd + c.m * ax * c.h / L
    d_front = c.tllt_f * c.m * ay * c.h / c.track_f
    d_rear = (1 - c.tllt_f) * c.m * ay * c.h / c.track_r
    expected = np.array([front / 2 - d_front, front / 2 + d_front, rear / 2 - d_rear, rear / 2 + d_rear])
    assert expected.min() > 150.0
    Fz = np.array([float(f) for f in wheel_loads(ax, ay, Fd, c)])
    np.testing.assert_allclose(Fz, expected, rtol=1e-12, atol=1e-9)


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


V0, PSI0 = 20.0, 0.3
"""The straight coast of :func:`test_every_registry_function_gives_the_closed_form_of_a_straight_coast`:
20 m/s at a heading of 0.3 rad, no steering, throttle or brake."""


def _coast(t):
    """The seed car coasting straight from ``V0`` (drag ``k v^2`` only, ``k = rho Cd A / 2m``; its
    rolling resistance is 0): ``v = V0 / (1 + k V0 t)``, distance ``ln(1 + k V0 t) / k``; the state
    ``[X, Y, psi, vx, vy, r]`` at time ``t`` (s) and the deceleration there."""
    k = 0.5 * P.rho * P.Cd * P.A / P.m
    v = V0 / (1 + k * V0 * t)
    dist = np.log1p(k * V0 * t) / k
    return np.array([dist * np.cos(PSI0), dist * np.sin(PSI0), PSI0, v, 0.0, 0.0]), -k * v ** 2


def _coast_loads():
    """Wheel loads ``[FL, FR, RL, RR]`` of the coast at ``V0``: half of each axle's static load
    and downforce share, the deceleration moving ``m ax h / L`` to the front; downforce, drag."""
    down, drag = (0.5 * P.rho * c * P.A * V0 ** 2 for c in (P.Cl, P.Cd))
    ax = -drag / P.m
    L = P.a + P.b
    front = P.m * P.g * P.b / L + P.aero_balance * down - P.m * ax * P.h / L
    rear = P.m * P.g * P.a / L + (1 - P.aero_balance) * down + P.m * ax * P.h / L
    return np.array([front, front, rear, rear]) / 2, down, drag


def _bridge_from_rest(n: int, P_load: float, s: float, t: float) -> float:
    """Modal coordinate (m) of mode ``n`` of a simply supported span after ``t`` s under a still
    load ``P_load`` at ``s``, from rest: the damped oscillator's step response with force
    ``2 P sin(n pi s / L) / (mbar L)`` per unit modal mass and ``omega = (n pi / L)^2 sqrt(EI / mbar)``."""
    b = ms.seed_bridge()
    w = (n * np.pi / b.L) ** 2 * np.sqrt(b.EI / b.mbar)
    wd = w * np.sqrt(1 - b.zeta ** 2)
    force = 2 * P_load * np.sin(n * np.pi * s / b.L) / (b.mbar * b.L)
    decay = np.exp(-b.zeta * w * t)
    return force / w ** 2 * (1 - decay * (np.cos(wd * t) + b.zeta * w / wd * np.sin(wd * t)))


def _check_registry_function(name: str, fn: ca.Function):
    """The closed forms each registry Function must give (see the test)."""
    pv, pb = P.vector(), ms.seed_bridge().vector()
    x0, ax0 = _coast(0.0)
    x1, _ = _coast(DT_SIM)
    xdot = np.array([V0 * np.cos(PSI0), V0 * np.sin(PSI0), 0.0, ax0, 0.0, 0.0])
    loads, down, drag = _coast_loads()
    z0 = np.zeros(fn.size1_in("z")) if "z" in fn.name_in() else None
    close = lambda got, ref, rtol=1e-10: np.testing.assert_allclose(np.asarray(got, float).ravel(), ref, rtol=rtol,
                                                                    atol=1e-12)
    u0 = np.zeros(3)
    if name in ("car_rhs", "car_ocp_rhs", "bicycle_rhs"):
        close(fn(x0, u0, pv), xdot)
    elif name in ("car_step", "car_ocp_step", "bicycle_step"):
        close(fn(x0, u0, pv), x1)
    elif name == "car_rollout":
        X = np.array(fn(x0, np.zeros((3, 4)), pv))
        close(X, np.column_stack([_coast((k + 1) * DT_SIM)[0] for k in range(4)]).ravel(order="C"))
    elif name in ("car_diagnostics", "car_ocp_diagnostics", "car_forces", "car_ocp_forces"):
        args = {"x": x0, "u": u0, "p": pv}
        if "a_lt" in fn.name_in():
            args["a_lt"] = [ax0, 0.0]
        out = fn(**args)
        close(out["Fz"], loads)
        close(out["downforce"], down), close(out["drag"], drag), close(out["ax"], ax0), close(out["ay"], 0.0)
        if "xdot" in fn.name_out():
            close(out["xdot"], xdot)
    elif name == "bridge_rhs":
        zdot = np.array(fn(z0, 10.0, 1000.0, pb)).ravel()
        accel = [2 * 1000.0 * np.sin(n * np.pi * 10.0 / 40.0) / (12000.0 * 40.0) for n in range(1, 7)]
        close(zdot, np.concatenate([np.zeros(6), accel, np.zeros(24)]), rtol=1e-12)
    elif name == "bridge_step":
        z1 = np.array(fn(z0, 10.0, 0.0, 1000.0, pb)).ravel()
        # RK4's relative error is about (omega dt)^5 / 120: 1e-8 for mode 1 (omega dt = 0.065), 1e-5 for mode 2
        close(z1[0], _bridge_from_rest(1, 1000.0, 10.0, DT_SIM), rtol=1e-6)
        close(z1[1], _bridge_from_rest(2, 1000.0, 10.0, DT_SIM), rtol=1e-4)
        close(z1[12:], 0.0)                                   # the unloaded spans stay at rest
    elif name == "bridge_response":
        z = z0.copy()
        z[0] = 1e-3                                           # the first mode of the first span
        close(fn(z, pb)[2], [1e-3, 0.0, 0.0], rtol=1e-12)
    elif name == "coupled_step":                            # the car before the viaduct
        x_next, s_next, z_next = fn(x0, u0, -50.0, z0, pv, pb)
        close(x_next, x1), close(s_next, -50.0 + np.hypot(x1[0], x1[1])), close(z_next, 0.0)
    elif name == "viaduct_outputs":
        out = fn(x=x0, s=-50.0, z=z0, p=pv, pb=pb)
        close(out["load"], P.m * P.g + down), close(out["daf"], 0.0), close(out["w_mid"], 0.0)
    else:
        raise AssertionError(f"no closed form for the registry Function {name!r}: add one")


def test_every_registry_function_gives_the_closed_form_of_a_straight_coast():
    """Every registry Function against a hand-derived value: the seed car coasting straight
    (``_coast``: drag only, ``v = V0 / (1 + k V0 t)``; the steps and the rollout to RK4's 1e-10),
    its wheel loads, downforce and drag (``_coast_loads``), a still load on the first span
    (modal accelerations ``2 P sin(n pi s / L) / (mbar L)``, one step against the damped
    oscillator's step response), a unit first mode's mid-span deflection, the car before the
    viaduct (the bridge at rest, the load ``m g`` plus downforce). Each Function carries its key
    as its name; an unknown key fails."""
    for name in ms.REGISTRY:
        fn = ms.get(name) if name != "car_rollout" else ms.get(name, n_steps=4)
        assert fn.name() == name
        _check_registry_function(name, fn)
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
