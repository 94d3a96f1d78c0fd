"""Handling analysis (mphub_sym.handling, mphub handling) against independent references.

The references: the closed forms of the linear single-track model written out below (cornering
stiffness C = B C D of the Magic Formula at the static wheel loads), the bicycle as the limit of
the double-track car, the closed-form load transfer of a steady turn, long simulations with the
registry's 250 Hz step, finite differences of the exactly solved load transfer, and the step
response of first- and second-order systems for the ISO 7401 figures.
"""
import json
import math

import casadi as ca
import numpy as np
import pytest

import mphub_sym as ms
from mphub_sym import handling as h
from mphub_sym import registry
from mphub_sym.cli import main
from ulp import ROLLOUT_ULP, assert_within_ulp

SEED = ms.seed_car()
UNDERSTEER = SEED.replace(B_f=8.0, a=1.2, b=1.5)            # soft front tyres, CoG forward
OVERSTEER = SEED.replace(B_r=7.0, Cl=0.0)                    # rear cornering stiffness reduced, no downforce


# ---------------------------------------------------------------- the textbook single-track model
def single_track_closed_form(car, u):
    """Linear single-track model at forward speed u (m/s), written out from the textbook
    (Mitschke & Wallentowitz; Rajamani, Vehicle Dynamics and Control, ch. 2):

    axle loads  Fz_f = m g b / L + balance F_down,  Fz_r = m g a / L + (1 - balance) F_down,
                F_down = 1/2 rho Cl A u^2; each wheel carries half of its axle's load;
    peak force  D = mu (1 - k_load (Fz_w / Fz0 - 1)) Fz_w  per wheel;
    stiffness   C_f = 2 B_f C_f D_f,  C_r = 2 B_r C_r D_r  per axle (N/rad);
    A = [[-(Cf+Cr)/(m u), -(a Cf - b Cr)/(m u) - u], [-(a Cf - b Cr)/(Iz u), -(a^2 Cf + b^2 Cr)/(Iz u)]]
    B = [Cf / m, a Cf / Iz]  for the states (vy, r) and the steer;
    K = m/L (b/Cf - a/Cr);  r/delta = u / (L + K u^2);  beta/delta = (b - m a u^2/(L Cr)) / (L + K u^2);
    wn^2 = Cf Cr L^2 / (m Iz u^2) + (b Cr - a Cf) / Iz;  2 zeta wn = (Cf+Cr)/(m u) + (a^2 Cf + b^2 Cr)/(Iz u);
    eigenvalues -zeta wn +- sqrt((zeta wn)^2 - wn^2): complex (a natural frequency wn) only for zeta < 1.
    """
    m, Iz, a, b, g = car.m, car.Iz, car.a, car.b, car.g
    L = a + b
    F_down = 0.5 * car.rho * car.Cl * car.A * u ** 2
    Fzw_f = 0.5 * (m * g * b / L + car.aero_balance * F_down)
    Fzw_r = 0.5 * (m * g * a / L + (1 - car.aero_balance) * F_down)
    D_f = car.mu * (1 - car.k_load * (Fzw_f / car.Fz0 - 1)) * Fzw_f
    D_r = car.mu * (1 - car.k_load * (Fzw_r / car.Fz0 - 1)) * Fzw_r
    Cf, Cr = 2 * car.B_f * car.C_f * D_f, 2 * car.B_r * car.C_r * D_r
    A = np.array([[-(Cf + Cr) / (m * u), -(a * Cf - b * Cr) / (m * u) - u],
                  [-(a * Cf - b * Cr) / (Iz * u), -(a * a * Cf + b * b * Cr) / (Iz * u)]])
    B = np.array([Cf / m, a * Cf / Iz])
    K = m / L * (b / Cf - a / Cr)
    wn2 = Cf * Cr * L ** 2 / (m * Iz * u ** 2) + (b * Cr - a * Cf) / Iz
    two_zeta_wn = (Cf + Cr) / (m * u) + (a * a * Cf + b * b * Cr) / (Iz * u)
    disc = complex(0.25 * two_zeta_wn ** 2 - wn2) ** 0.5
    eig = np.array([-0.5 * two_zeta_wn - disc, -0.5 * two_zeta_wn + disc])
    return {"A": A, "B": B, "K": K, "yaw_rate_gain": u / (L + K * u ** 2),
            "sideslip_gain": (b - m * a * u ** 2 / (L * Cr)) / (L + K * u ** 2),
            "wn2": wn2, "zeta": two_zeta_wn / (2 * math.sqrt(wn2)), "eig": eig, "Cf": Cf, "Cr": Cr}


def _rel(a, b):
    a, b = np.asarray(a, complex), np.asarray(b, complex)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _sorted(e):
    e = np.asarray(e, complex)
    return e[np.lexsort((e.imag, e.real))]


@pytest.mark.parametrize("car", [SEED.replace(Cl=0.0), UNDERSTEER, OVERSTEER, SEED],
                         ids=["seed-no-downforce", "understeer", "oversteer", "seed-with-downforce"])
def test_linear_bicycle_equals_single_track_closed_forms_with_C_BCD_at_static_loads(car):
    for u in (8.0, 20.0, 35.0):
        ref = single_track_closed_form(car, u)
        f = h.linear_figures(car, u, model="bicycle")
        A, B = f.linearisation.A, f.linearisation.B
        assert _rel(A[1:, 1:], ref["A"]) < 1e-9
        assert _rel(B[1:, 0], ref["B"]) < 1e-9
        assert _rel(_sorted(f.lateral_eigenvalues), _sorted(ref["eig"])) < 1e-9
        assert f.yaw_rate_gain == pytest.approx(ref["yaw_rate_gain"], rel=1e-9)
        assert f.sideslip_gain == pytest.approx(ref["sideslip_gain"], rel=1e-9)
        assert f.damping == pytest.approx(ref["zeta"], rel=1e-9)
        if ref["zeta"] < 1:
            assert f.natural_frequency == pytest.approx(math.sqrt(ref["wn2"]), rel=1e-9)
            assert f.natural_frequency_hz == pytest.approx(math.sqrt(ref["wn2"]) / (2 * math.pi), rel=1e-9)
        else:
            assert f.natural_frequency is None and f.natural_frequency_hz is None
        # K is 0 for the seed car (a = b, equal tyres): compare on the scale of the understeering car's K
        scale = abs(single_track_closed_form(UNDERSTEER, u)["K"])
        assert abs(f.understeer_gradient - ref["K"]) < 1e-9 * scale


def test_double_track_without_load_sensitivity_and_cg_height_equals_bicycle_to_1e_6():
    """At low ay (straight running) with k_load = h = 0 the four wheels act as the bicycle's two
    axles; with both scaled by s the difference shrinks in proportion to s."""
    def worst_difference(scale):
        car = UNDERSTEER.replace(k_load=0.1 * scale, h=0.5 * scale)
        worst = 0.0
        for u in (10.0, 25.0, 40.0):
            d = h.linear_figures(car, u, model="double-track")
            b = h.linear_figures(car, u, model="bicycle")
            worst = max(worst, _rel(_sorted(d.eigenvalues), _sorted(b.eigenvalues)),
                        *(abs(getattr(d, k) / getattr(b, k) - 1) for k in
                          ("understeer_gradient", "yaw_rate_gain", "sideslip_gain", "damping")))
            if d.natural_frequency is not None and b.natural_frequency is not None:   # both underdamped
                worst = max(worst, abs(d.natural_frequency / b.natural_frequency - 1))
        return worst

    assert worst_difference(0.0) < 1e-6
    assert worst_difference(1e-2) < worst_difference(1.0) / 50


def test_trim_residual_below_1e_10_on_every_handling_diagram_point_and_the_limits():
    for model in h.MODELS:
        for d in h.handling_diagrams(SEED, 40.0, (0.3, 0.5, 0.7), 25, model=model):
            assert d.residual.max() < 1e-10
            assert d.limit.trim.residual < 1e-10
        assert h.grip_limit(SEED, 30.0, model=model).trim.residual < 1e-10


def test_trim_load_transfer_is_exact_closed_form_of_the_steady_turn():
    """In a steady turn the body accelerations are ax = -vy r, ay = vx r; the trim's loads carry
    exactly their transfer: FR - FL = 2 tllt_f m ay h / track_f, RR - RL = 2 (1 - tllt_f) m ay h /
    track_r, front minus static = -m ax h / L (per axle), total m g + 1/2 rho Cl A V^2."""
    car = SEED
    t = h.trim(car, 25.0, ay=8.0)
    ax, ay = -t.vy * t.yaw_rate, t.vx * t.yaw_rate
    assert t.accel_lt == pytest.approx((ax, ay), rel=1e-12, abs=1e-12)
    FL, FR, RL, RR = t.Fz
    m, hh, L = car.m, car.h, car.L
    assert FR - FL == pytest.approx(2 * car.tllt_f * m * ay * hh / car.track_f, rel=1e-10)
    assert RR - RL == pytest.approx(2 * (1 - car.tllt_f) * m * ay * hh / car.track_r, rel=1e-10)
    F_down = 0.5 * car.rho * car.Cl * car.A * t.speed ** 2
    assert FL + FR + RL + RR == pytest.approx(m * car.g + F_down, rel=1e-12)
    front_static = m * car.g * car.b / L + car.aero_balance * F_down
    assert FL + FR - front_static == pytest.approx(-m * ax * hh / L, rel=1e-9)


def test_exact_load_transfer_model_reproduces_the_registry_car_rhs_without_cg_height():
    """With h = 0 there is no load transfer, so the exact model's body equations must equal the
    registry's car_rhs (the same demo actuator layer) at any state and input."""
    car = SEED.replace(h=0.0)
    rng = np.random.default_rng(3)
    body = h.car_model("double-track").body
    for _ in range(20):
        x = np.array([0, 0, 0, rng.uniform(5, 50), rng.uniform(-2, 2), rng.uniform(-0.8, 0.8)])
        u = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-1, 1), 0.0])
        f, _ = body(x[3:], u, rng.uniform(-5, 5, 2), car.vector())
        ref = np.array(registry.car_rhs()(x, u, car.vector())).ravel()[3:]
        assert np.array(f).ravel() == pytest.approx(ref, rel=1e-13, abs=1e-13)


def test_exact_load_transfer_linearisation_matches_differences_of_the_solved_load_transfer():
    """A and B with the accelerations eliminated by the implicit-function theorem equal central
    differences of the body equations with the load transfer solved exactly at each point."""
    car = SEED
    t = h.trim(car, 25.0, ay=8.0)
    lin = h.linearise(car, t)
    body = h.car_model("double-track").body
    a, xb, u = ca.SX.sym("a", 2), ca.SX.sym("xb", 3), ca.SX.sym("u", 3)
    g = ca.Function("g", [a, xb, u], [body(xb, u, a, car.vector())[1]])
    solve_a = ca.rootfinder("a", "newton", g, {"abstol": 1e-14})

    def f(z):
        xs, us = z[:3], np.array([z[3], z[4], 0.0])
        a_star = solve_a(np.array(t.accel_lt), xs, us)
        return np.array(body(xs, us, a_star, car.vector())[0]).ravel()

    z0 = np.array([t.vx, t.vy, t.yaw_rate, t.delta, t.thr])
    J = np.zeros((3, 5))
    for k in range(5):
        e = np.zeros(5)
        e[k] = 1e-6 * max(1.0, abs(z0[k]))
        J[:, k] = (f(z0 + e) - f(z0 - e)) / (2 * e[k])
    assert _rel(np.hstack([lin.A, lin.B]), J) < 1e-7


def _settle(car, x0, u, seconds):
    roll = h.vm_rollout("double-track", car)
    return roll(np.asarray(x0, float), np.tile(u, (int(250 * seconds), 1)))


def test_stable_trim_agrees_with_a_long_car_step_simulation_radius_within_0_1_percent():
    """From straight running at the trim's speed, the registry's 250 Hz car_step (4 fixed-point
    load-transfer iterations) with the trim's steer and throttle held settles on the trim's turn."""
    for ay in (3.0, 7.0, 10.0):
        t = h.trim(SEED, 20.0, ay=ay)
        assert np.max(h.linearise(SEED, t).eigenvalues.real) < 0      # stable: it can settle there
        X = _settle(SEED, [0, 0, 0, 20.0, 0, 0], [t.delta, t.thr, 0.0], 120.0)
        speed, r = math.hypot(X[-1, 3], X[-1, 4]), X[-1, 5]
        assert np.abs(X[-1, 3:] - X[-251, 3:]).max() < 1e-4        # settled: < 1e-4 change in the last second
        assert speed / r == pytest.approx(t.radius, rel=1e-3)
        assert speed == pytest.approx(t.speed, rel=1e-3)


def test_unstable_trim_is_left_by_the_simulation_as_its_positive_eigenvalue_says():
    t = h.trim(SEED, 20.0, ay=11.5)
    lam = np.max(h.linearise(SEED, t).eigenvalues.real)
    assert lam > 0.1
    X = _settle(SEED, [0, 0, 0, t.vx, t.vy, t.yaw_rate], [t.delta, t.thr, 0.0], 20.0)
    assert abs(X[-1, 5] / t.yaw_rate - 1) > 0.05


def test_step_steer_final_yaw_rate_equals_the_trim_within_1e_4():
    """The 250 Hz rollout (load transfer by 4 fixed-point iterations) settles on the trim's yaw
    rate (exact load transfer, Newton)."""
    s = h.step_steer(SEED, 20.0, 4.0, ramp=0.1, duration=60.0)
    assert abs(s.final_error) < 1e-4
    assert s.final_yaw_rate == pytest.approx(s.target.yaw_rate, rel=1e-4)


def _linear_yaw_response(ref, delta):
    """Yaw rate of the closed-form single-track model ``x' = A x + B delta`` (x = (vy, r), from 0)
    under the steer ``delta`` held over each 250 Hz step: exactly ``x_k+1 = e^(A dt) x_k
    + A^-1 (e^(A dt) - I) B delta_k``."""
    from scipy.linalg import expm
    Phi = expm(ref["A"] * ms.DT)
    Gamma = np.linalg.solve(ref["A"], (Phi - np.eye(2)) @ ref["B"])
    x, r = np.zeros(2), [0.0]
    for d in delta:
        x = Phi @ x + Gamma * d
        r.append(x[1])
    return np.array(r)


def test_bicycle_step_steer_in_the_linear_range_follows_the_closed_form_single_track_model():
    """At 0.2 m/s^2 the single-track car is linear: its step steer (ramp 0.1 s at 20 m/s, the
    understeering car, zeta = 0.946) follows the closed-form model's response to the same steer
    within 1e-4 of the steady yaw rate, settles on the closed-form gain ``r/delta = u/(L + K u^2)``,
    and its ISO 7401 figures are those of the closed-form response (response time to one step,
    overshoot to 1e-4)."""
    car, u = UNDERSTEER.replace(Cl=0.0), 20.0
    ref = single_track_closed_form(car, u)
    s = h.step_steer(car, u, 0.2, ramp=0.1, duration=10.0, model="bicycle")
    r_lin = _linear_yaw_response(ref, s.delta[:-1])
    r_ss = ref["yaw_rate_gain"] * s.target.delta
    assert np.abs(s.r - r_lin).max() < 1e-4 * r_ss
    assert s.final_yaw_rate == pytest.approx(r_ss, rel=1e-4)
    k = int(np.argmax(r_lin >= 0.9 * r_ss))
    t90 = s.t[k - 1] + (0.9 * r_ss - r_lin[k - 1]) / (r_lin[k] - r_lin[k - 1]) * ms.DT
    assert s.response_time == pytest.approx(t90 - 0.05, abs=ms.DT)
    assert s.overshoot == pytest.approx(r_lin.max() / r_ss - 1, abs=1e-4)


def test_step_steer_compiled_rollout_returns_the_virtual_machines_response():
    c = pytest.importorskip("codegen.c")
    try:
        stepper = c.Stepper("car_step", SEED.vector())
    except c.CodegenError as exc:
        pytest.skip(f"no working C compiler: {exc}")
    vm = h.step_steer(SEED, 20.0, 4.0, duration=5.0)
    cc = h.step_steer(SEED, 20.0, 4.0, duration=5.0, rollout=stepper.rollout, engine="compiled C")
    assert_within_ulp(np.column_stack([cc.r, cc.vy]), np.column_stack([vm.r, vm.vy]), ROLLOUT_ULP,
                      "step steer, compiled C vs VM")


def _synthetic_rollout(r_of_t, V=20.0):
    def rollout(x0, U):
        t = (np.arange(U.shape[0]) + 1) * ms.DT
        X = np.zeros((len(t), 6))
        X[:, 3], X[:, 5] = V, r_of_t(t)
        return X
    return rollout


def test_step_response_figures_of_a_second_order_system_match_its_closed_forms():
    """An underdamped yaw response r_ss (1 - e^(-zeta wn t)(cos wd t + zeta/sqrt(1-zeta^2) sin wd t))
    starting at the 50 % steer instant peaks at t = pi/wd with overshoot exp(-pi zeta/sqrt(1-zeta^2))."""
    zeta, wn = 0.4, 12.0
    wd = wn * math.sqrt(1 - zeta ** 2)
    r_ss = h.trim(SEED, 20.0, ay=4.0).yaw_rate
    t50 = 0.05

    def r(t):
        tau = np.maximum(t - t50, 0)
        return r_ss * (1 - np.exp(-zeta * wn * tau) * (np.cos(wd * tau) + zeta / math.sqrt(1 - zeta ** 2)
                                                        * np.sin(wd * tau)))
    s = h.step_steer(SEED, 20.0, 4.0, ramp=0.1, duration=5.0, rollout=_synthetic_rollout(r))
    assert s.t50 == pytest.approx(t50)
    assert s.peak_response_time == pytest.approx(math.pi / wd, abs=ms.DT)
    assert s.overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)), rel=1e-3)


def test_step_response_time_of_a_first_order_system_is_tau_ln_10():
    tau, t50 = 0.2, 0.05
    r_ss = h.trim(SEED, 20.0, ay=4.0).yaw_rate
    s = h.step_steer(SEED, 20.0, 4.0, ramp=0.1, duration=5.0,
                     rollout=_synthetic_rollout(lambda t: r_ss * (1 - np.exp(-np.maximum(t - t50, 0) / tau))))
    assert s.response_time == pytest.approx(tau * math.log(10), rel=1e-4)
    assert s.overshoot == 0.0 and s.peak_response_time is None


@pytest.mark.parametrize("model, car", [("bicycle", OVERSTEER), ("double-track", OVERSTEER.replace(Cd=0.0))],
                         ids=["bicycle", "double-track-no-drag"])
def test_oversteering_car_critical_speed_is_where_the_closed_form_puts_it(model, car):
    """v_crit = sqrt(L^2 Cf Cr / (m (a Cf - b Cr))) = sqrt(-L/K): where det A_lat = 0. (Without drag
    the double-track needs no drive force on a straight, so its linear figures are the bicycle's
    whatever its CoG height and load sensitivity.)"""
    ref = single_track_closed_form(car, 30.0)
    L = car.L
    v_crit = math.sqrt(L ** 2 * ref["Cf"] * ref["Cr"] / (car.m * (car.a * ref["Cf"] - car.b * ref["Cr"])))
    assert v_crit == pytest.approx(math.sqrt(-L / ref["K"]), rel=1e-12)
    sweep = h.speed_sweep(car, np.linspace(5, 80, 16), model=model)
    assert sweep.critical_speed == pytest.approx(v_crit, rel=1e-6)
    assert sweep.characteristic_speed is None
    assert 0 < v_crit < 80


def test_understeering_car_characteristic_speed_is_sqrt_L_over_K():
    car = UNDERSTEER.replace(Cl=0.0)
    ref = single_track_closed_form(car, 30.0)
    sweep = h.speed_sweep(car, np.linspace(5, 80, 16), model="bicycle")
    assert sweep.characteristic_speed == pytest.approx(math.sqrt(car.L / ref["K"]), rel=1e-6)
    assert sweep.critical_speed is None


def rear_tyres_on_their_friction_circles(car, Fz, Fx, Fy):
    """Relative distance of each rear tyre's force from its friction circle, ``|F| / D - 1`` with
    ``D = mu (1 - k_load (Fz/Fz0 - 1)) Fz``: 0 where the pedal uses all the headroom (thr = 1)."""
    return [math.hypot(Fx[i], Fy[i]) / (car.mu * (1 - car.k_load * (Fz[i] / car.Fz0 - 1)) * Fz[i]) - 1
            for i in (2, 3)]


def test_a_point_beyond_the_grip_limit_is_refused_naming_the_largest_lateral_acceleration():
    """The message names a limit whose steady turn uses the rear tyres' whole friction circles
    (|F| = D by hand from the loads: no headroom is left for the drive that holds the speed); a
    turn 0.1 % inside the named figure is trimmed, one 0.1 % beyond it is refused."""
    import re
    with pytest.raises(h.BeyondGripLimit) as exc:
        h.trim(SEED, 20.0, ay=13.0)
    named = float(re.search(r"largest lateral acceleration at 20 m/s is ([0-9.]+) m/s\^2", str(exc.value)).group(1))
    t = exc.value.limit.trim
    assert named == pytest.approx(t.speed ** 2 * t.kappa, rel=1e-3) and t.speed == 20.0
    assert np.abs(rear_tyres_on_their_friction_circles(SEED, t.Fz, t.Fx, t.Fy)).max() < 1e-9
    assert h.trim(SEED, 20.0, ay=0.999 * named).residual < 1e-10
    with pytest.raises(h.BeyondGripLimit):
        h.trim(SEED, 20.0, ay=1.001 * named)


@pytest.mark.parametrize("speed", [0.0, -5.0, 0.5, math.nan, math.inf, True, "20"])
def test_linear_figures_and_speed_sweep_refuse_a_speed_below_min_speed_like_trim(speed):
    """A bad speed is a ValueError naming the speed, not a BeyondGripLimit about the throttle."""
    with pytest.raises(ValueError, match="speed must be") as exc:
        h.linear_figures(SEED, speed)
    assert not isinstance(exc.value, h.BeyondGripLimit)
    if isinstance(speed, float) and math.isfinite(speed):
        with pytest.raises(ValueError, match="speed must be"):
            h.speed_sweep(SEED, [speed, 30.0])


def test_grip_limit_is_where_the_throttle_to_hold_the_speed_reaches_1():
    """The seed car's limit at 20 m/s is set by the demo layer's throttle (a share of the rear
    friction-ellipse headroom): approaching it, 1 - thr shrinks in proportion to the distance."""
    lim = h.grip_limit(SEED, 20.0)
    assert lim.binding == "throttle" and lim.trim.thr == pytest.approx(1.0, abs=1e-8)
    gaps = [1 - h.trim(SEED, 20.0, ay=lim.ay_max * (1 - eps)).thr for eps in (1e-2, 1e-3)]
    assert 0 < gaps[1] < gaps[0] / 5


def test_constant_radius_slope_at_low_ay_approaches_the_closed_form_K_as_the_radius_grows():
    """ISO 4138's constant-radius slope at 0.1 m/s^2 includes the steer geometry (L/R = 0.07 rad
    on 40 m): within 5 % of the linear K = m/L (b/Cf - a/Cr) there, within 1e-3 on 1000 m."""
    car = UNDERSTEER.replace(Cl=0.0)
    errors = []
    for R in (40.0, 1000.0):
        t = h.trim(car, math.sqrt(0.1 * R), radius=R, model="bicycle")
        K = single_track_closed_form(car, t.speed)["K"]
        errors.append(abs(h.understeer_gradient_at(t, car) / K - 1))
    assert errors[0] < 0.05 and errors[1] < 1e-3 and errors[1] < errors[0] / 10


def test_more_front_load_transfer_understeers_more_near_the_limit():
    """Load sensitivity: moving lateral load transfer to the front costs front grip (verify's
    trend of the turn radius with tllt_f, here on the handling diagram)."""
    curves = h.handling_diagrams(SEED, 40.0, (0.3, 0.5, 0.7), 30)
    ay = 0.9 * min(d.limit.ay_max for d in curves)
    angles = [np.interp(ay, d.ay, d.understeer_angle) for d in curves]
    assert angles[0] < angles[1] < angles[2]


# ---------------------------------------------------------------- mphub handling
FAST = ["--points", "8", "--n-speeds", "6", "--duration", "5", "--shares", "0.4,0.6"]


def test_cli_writes_the_documented_files_with_the_api_numbers(tmp_path):
    out = tmp_path / "h"
    assert main(["handling", "--out", str(out), "--speed", "20", "--ay", "4", *FAST, "--no-compile"]) == 0
    names = {p.name for p in out.iterdir()} - {".mphub_manifest.json"}
    assert {"handling.json", "summary.json", "linear_vs_speed.csv", "step_steer.csv", "handling_diagram.png",
            "root_locus.png", "linear_vs_speed.png", "step_steer.png", "handling_diagram_tllt_f_0.40.csv",
            "handling_diagram_tllt_f_0.60.csv"} == names
    assert set(json.loads((out / ".mphub_manifest.json").read_text())["files"]) == names
    from fnmatch import fnmatchcase
    from mphub_sym.handling.report import HANDLING_FILES
    assert all(any(fnmatchcase(n, pat) for pat in HANDLING_FILES) for n in names)   # what a user's file may not be
    doc = json.loads((out / "handling.json").read_text())
    assert doc["schema"] == "mphub.handling/1"
    assert {"model", "load_transfer", "car", "trim", "grip_limit", "linearisation", "linear_at_speed",
            "handling_diagram", "linear_vs_speed", "step_steer", "files"} <= set(doc)
    # the numbers against closed forms: the trim's circle, its loads' transfer, the limit's tyres
    t = doc["trim"]
    assert t["radius_m"] == pytest.approx(100.0, rel=1e-12) and t["yaw_rate_rad_s"] == pytest.approx(0.2, rel=1e-12)
    assert t["ackermann_rad"] == pytest.approx(SEED.L / 100.0, rel=1e-12)
    FL, FR, RL, RR = t["Fz_N"]
    ay = t["load_transfer_accel_m_s2"][1]
    assert FR - FL == pytest.approx(2 * SEED.tllt_f * SEED.m * ay * SEED.h / SEED.track_f, rel=1e-9)
    assert FL + FR + RL + RR == pytest.approx(SEED.m * SEED.g + 0.5 * SEED.rho * SEED.Cl * SEED.A * 400.0, rel=1e-12)
    lim = doc["grip_limit"]
    assert lim["binding"] == "throttle" and lim["ay_max_m_s2"] == lim["trim"]["ay_m_s2"]
    assert np.abs(rear_tyres_on_their_friction_circles(SEED, lim["trim"]["Fz_N"], lim["trim"]["Fx_N"],
                                                       lim["trim"]["Fy_N"])).max() < 1e-9
    assert doc["step_steer"]["yaw_rate_ss_rad_s"] == t["yaw_rate_rad_s"]
    assert doc["linear_at_speed"]["natural_frequency_rad_s"] is None and doc["linear_at_speed"]["damping"] > 1
    assert [c["tllt_f"] for c in doc["handling_diagram"]["curves"]] == [0.4, 0.6]
    assert doc["step_steer"]["engine"] == "SX virtual machine"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["schema"] == "mphub.handling_summary/1"
    header = (out / "handling_diagram_tllt_f_0.40.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == h.HandlingDiagram.COLUMNS
    rows = np.loadtxt(out / "handling_diagram_tllt_f_0.40.csv", delimiter=",", skiprows=1)
    assert rows.shape == (8, len(header)) and rows[-1, 0] == pytest.approx(doc["handling_diagram"]["curves"][0]
                                                                            ["limit"]["ay_max_m_s2"])


def test_cli_writes_one_csv_per_share_even_for_shares_alike_to_two_decimals(tmp_path):
    """Shares that round alike to 0.01 (0, 0.001, 0.004) each get their own CSV and summary entry
    (they overwrote each other's ``handling_diagram_tllt_f_0.00.csv``); two-decimal shares keep
    their names (``0.40``: the test above)."""
    out = tmp_path / "h"
    argv = ["--points", "5", "--n-speeds", "3", "--duration", "2", "--shares", "0,0.001,0.004"]
    assert main(["handling", "--out", str(out), *argv, "--no-plots", "--no-compile"]) == 0
    names = [f"handling_diagram_tllt_f_{s}.csv" for s in ("0.00", "0.001", "0.004")]
    doc = json.loads((out / "handling.json").read_text())
    assert doc["files"]["handling_diagram_csv"] == names
    assert [c["tllt_f"] for c in doc["handling_diagram"]["curves"]] == [0.0, 0.001, 0.004]
    texts = [(out / n).read_text() for n in names]
    assert len(set(texts)) == 3                                    # three curves, none overwritten
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["understeer_gradient_rad_per_m_s2"]) == ["0", "0.001", "0.004"]


def test_cli_bicycle_writes_and_prints_the_closed_form_single_track_figures(tmp_path, capsys):
    """``--model bicycle``: the linear figures in handling.json are the textbook single-track
    numbers (the seed car's yaw mode is overdamped, zeta >= 1: no natural frequency), and the table
    prints each curve's K in deg/g at 0.4 g."""
    out = tmp_path / "h"
    assert main(["handling", "--out", str(out), "--model", "bicycle", *FAST, "--no-plots", "--no-compile"]) == 0
    table = capsys.readouterr().out
    doc = json.loads((out / "handling.json").read_text())
    ref = single_track_closed_form(SEED, 20.0)
    lin = doc["linear_at_speed"]
    assert lin["yaw_rate_gain_1_s"] == pytest.approx(ref["yaw_rate_gain"], rel=1e-9)
    assert lin["sideslip_gain"] == pytest.approx(ref["sideslip_gain"], rel=1e-9)
    assert lin["damping"] == pytest.approx(ref["zeta"], rel=1e-9) and ref["zeta"] > 1
    assert lin["natural_frequency_rad_s"] is None and lin["natural_frequency_hz"] is None
    assert lin["understeer_gradient_rad_per_m_s2"] == pytest.approx(ref["K"], abs=1e-9)
    for c in doc["handling_diagram"]["curves"]:
        assert c["understeer_gradient_at_ay_m_s2"] == pytest.approx(0.4 * SEED.g, rel=1e-12)
        K = math.degrees(c["understeer_gradient_rad_per_m_s2"]) * SEED.g
        row = next(ln for ln in table.splitlines() if f"tllt_f = {c['tllt_f']:g}" in ln and "understeer" in ln)
        assert "at ay 3.924 m/s^2 (0.4 g)" in row and row.split()[-2:] == [f"{K:.4g}", "deg/g"]


def test_cli_refuses_a_turn_beyond_the_grip_limit_with_exit_2_naming_the_limit(tmp_path, capsys):
    out = tmp_path / "h"
    assert main(["handling", "--out", str(out), "--speed", "20", "--ay", "13", *FAST]) == 2
    err = capsys.readouterr().err
    lim = h.grip_limit(SEED, 20.0).ay_max
    assert "beyond the grip limit" in err and f"{lim:.4g} m/s^2" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    assert main(["handling", "--out", str(out), "--speed", "20", "--turn-radius", "30", *FAST]) == 2
    assert "--turn-radius" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("argv, words", [
    (["--v-min", "30", "--v-max", "20"], "--v-min"),
    (["--speed", "95"], "speed range"),
    (["--shares", "0.3,1.5"], "--shares"),
    (["--shares", "0.3,0.3"], "twice"),
    (["--ay", "nan"], "--ay"),
    (["--ay", "4", "--turn-radius", "50"], "not allowed with"),
    (["--radius", "2"], "--radius"),
    (["--duration", "1"], "--duration"),
    (["--car", "no_such_car.toml"], "--car"),
])
def test_cli_refuses_bad_options_before_any_work(tmp_path, capsys, argv, words):
    out = tmp_path / "h"
    assert main(["handling", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_keeps_other_files_refuses_one_named_like_its_own_and_replaces_its_own_result(tmp_path, capsys):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    (foreign / "step_steer.csv").write_text("my own measurements")
    assert main(["handling", "--out", str(foreign), *FAST]) == 2
    assert "holds step_steer.csv" in capsys.readouterr().err
    assert (foreign / "step_steer.csv").read_text() == "my own measurements"
    (foreign / "step_steer.csv").unlink()
    assert main(["handling", "--out", str(foreign), *FAST, "--no-plots", "--no-compile"]) == 0
    assert (foreign / "notes.txt").read_text() == "mine" and (foreign / "handling.json").is_file()
    out = tmp_path / "h"
    assert main(["handling", "--out", str(out), *FAST, "--no-plots", "--no-compile"]) == 0
    assert main(["handling", "--out", str(out), *FAST, "--no-plots", "--no-compile", "--speed", "25"]) == 0
    assert json.loads((out / "handling.json").read_text())["trim"]["speed_m_s"] == 25.0
    assert not any(p.name.endswith(".png") for p in out.iterdir())


def test_a_limit_where_the_front_tyres_peak_first_is_a_fold_of_the_trim():
    """With all lateral load transfer at the front, strong load sensitivity and no drag, the front
    axle saturates while the throttle has margin: the branch of steady turns folds there, so the
    steer approaches its limit value like sqrt(ay_max - ay) (a square-root law: a 100 times smaller
    distance, a 10 times smaller steer difference)."""
    car = SEED.replace(tllt_f=1.0, k_load=0.3, h=0.3, Cd=0.0)   # low enough that no wheel lifts first
    lim = h.grip_limit(car, 20.0)
    assert lim.binding == "tyres" and lim.trim.thr < 0.5 and lim.trim.residual < 1e-10
    gaps = [lim.trim.delta - h.trim(car, 20.0, ay=lim.ay_max * (1 - eps)).delta for eps in (1e-4, 1e-6)]
    assert gaps[0] / gaps[1] == pytest.approx(10.0, rel=0.05)


def test_trims_lie_on_the_branch_reached_by_steering_in():
    """Newton from straight running can land on a far solution of the same equations (for this
    car at 10 m/s and 5 m/s^2, one at 1.2 rad of steer past the front tyres' peak); the trim is the
    one continuous with straight running: steer rising with ay, every slip angle before its peak."""
    from mphub_sym.tyre import peak_slip_angle
    peak = peak_slip_angle(OVERSTEER.B_f, OVERSTEER.C_f, OVERSTEER.E_f)
    trims = [h.trim(OVERSTEER, 10.0, ay=ay, model="double-track") for ay in (1.0, 3.0, 5.0, 7.0, 9.0)]
    assert np.all(np.diff([t.delta for t in trims]) > 0)
    assert max(abs(a) for t in trims for a in t.alpha[:2]) < peak


def test_trim_at_a_held_steer_is_the_trim_at_the_radius_it_gives():
    """Two parametrisations of one steady turn: (V, R) -> delta and (V, delta) -> R."""
    for model in h.MODELS:
        t = h.trim(SEED, 20.0, ay=6.0, model=model)
        s = h.trim_at_steer(SEED, 20.0, t.delta, model=model)
        assert s.radius == pytest.approx(t.radius, rel=1e-9) and s.beta == pytest.approx(t.beta, rel=1e-8)


def test_cli_refuses_a_trim_beyond_the_steering_limit_before_any_work(tmp_path):
    """delta_max = 0.001 rad: the 4 m/s^2 trim at 20 m/s steers about 26 times that (the seed
    car's trim steer, about L/R + K ay); refused with exit 2 in one line naming both."""
    import subprocess
    import sys
    car = tmp_path / "stiff_steering.toml"
    car.write_text('base = "seed"\ndelta_max = 0.001\n')
    trim = h.trim(ms.seed_car(), 20.0, ay=4.0)
    assert abs(trim.delta) > 0.001
    out = tmp_path / "h"
    res = subprocess.run([sys.executable, "-m", "mphub_sym.cli", "handling", "--car", str(car), "--out", str(out),
                          *FAST], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "steering limit delta_max = 0.001 rad" in lines[0], lines
    assert f"{abs(trim.delta) / 0.001:.3g} times" in lines[0]
    assert not out.exists() and "trim" not in res.stdout
    # within the limit the summary says so
    car.write_text('base = "seed"\ndelta_max = 0.5\n')
    res = subprocess.run([sys.executable, "-m", "mphub_sym.cli", "handling", "--car", str(car), "--out", str(out),
                          *FAST, "--no-plots", "--no-compile"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["delta_max_rad"] == 0.5 and summary["trim_within_delta_max"] is True
    steer = summary["handling_diagram_max_steer_rad"]
    assert set(steer) == {"0.4", "0.6"} and all(v > abs(trim.delta) for v in steer.values())   # out to the limit


# ---------------------------------------------------------------- the double-track car in a steady turn
CORNERING = SEED.replace(a=1.25, b=1.45, track_f=1.7, track_r=1.5, tllt_f=0.6, steer_track_yaw=1.0)
"""Front and rear differ in every track term: lever arms, track widths, the roll-moment split; the
full yaw moment of the four wheel forces (the steered wheels' track term included)."""


def four_wheel_steady_turn(car, V, kappa, beta, delta, thr):
    """The steady turn of the four-wheel car written out by hand from rigid-body mechanics, given
    the trim's speed V, curvature kappa, side-slip beta, steer delta and pedal thr (SI units).

    Body axes x forward, y left, z up; the CoG moves on its circle at constant speed:
    ``v = (vx, vy) = V (cos beta, sin beta)``, yaw rate ``r = V kappa``, so the acceleration of
    the CoG is ``omega x v = (-r vy, r vx)`` (``ax``, ``ay``: centripetal, no tangential part).

    Wheel loads. Moments about the rear and front contact lines give the axle loads
    ``Fz_front = m g b/L + bal F_down - m ax h/L``, ``Fz_rear = m g a/L + (1 - bal) F_down
    + m ax h/L``, ``F_down = 1/2 rho Cl A V^2``. The roll moment ``m ay h`` is carried by the two
    axles in the ratio ``tllt_f : 1 - tllt_f``; an axle of track t carries its share as a couple
    ``dF t``, so its outer (right, for ``ay > 0``) wheel gains ``dF_f = tllt_f m ay h / t_f`` and
    the inner one loses it (rear ``(1 - tllt_f) m ay h / t_r``).

    Slip angles. The wheel at ``rho_i = (x_i, y_i)``: FL ``(a, t_f/2)``, FR ``(a, -t_f/2)``,
    RL ``(-b, t_r/2)``, RR ``(-b, -t_r/2)`` moves with ``v + omega x rho_i = (vx - r y_i,
    vy + r x_i)``: the inner wheels roll slower than the outer by ``r t``. Its slip angle is its
    steer (``delta`` front, 0 rear: parallel steer) minus the direction of that velocity,
    ``alpha_i = delta_i - atan((vy + r x_i) / (vx - r y_i))``.

    Tyre forces, wheel frame. Lateral: the Magic Formula
    ``Fy = D sin(C atan(B alpha - E (B alpha - atan(B alpha))))`` with the load-sensitive peak
    ``D = mu (1 - k_load (Fz/Fz0 - 1)) Fz``. Longitudinal (the seed's powertrain: unlimited, rear
    drive, no rolling resistance, the pedal a share of each rear tyre's headroom on its friction
    circle of radius D): ``Fx_rear = thr sqrt(D^2 - Fy^2)``, ``Fx_front = 0``.

    Balance. Each wheel force turned into body axes by its steer, ``F_i = Rot(delta_i) (Fx, Fy)``;
    with the drag ``-1/2 rho Cd A vx^2`` along x, Newton's law ``sum F_i + drag = m (ax, ay)`` and
    the moment about the CoG ``sum rho_i x F_i = sum (x_i F_iy - y_i F_ix) = 0``. The track enters
    the moment through ``y_i``: ``(t_f/2)(Fx_FR - Fx_FL) cos delta + (t_f/2)(Fy_FL - Fy_FR) sin delta
    + (t_r/2)(Fx_RR - Fx_RL)``, nonzero because the outer wheels carry more load.

    Returns the wheel loads, slip angles, forces and the residuals of Newton's law (N) and of the
    moment balance (N m).
    """
    m, g, h0, L = car.m, car.g, car.h, car.a + car.b
    vx, vy, r = V * math.cos(beta), V * math.sin(beta), V * kappa
    ax, ay = -r * vy, r * vx
    F_down = 0.5 * car.rho * car.Cl * car.A * V ** 2
    front = m * g * car.b / L + car.aero_balance * F_down - m * ax * h0 / L
    rear = m * g * car.a / L + (1 - car.aero_balance) * F_down + m * ax * h0 / L
    dF_f = car.tllt_f * m * ay * h0 / car.track_f
    dF_r = (1 - car.tllt_f) * m * ay * h0 / car.track_r
    Fz = np.array([front / 2 - dF_f, front / 2 + dF_f, rear / 2 - dF_r, rear / 2 + dF_r])
    pos = np.array([[car.a, car.track_f / 2], [car.a, -car.track_f / 2],
                    [-car.b, car.track_r / 2], [-car.b, -car.track_r / 2]])
    steer = np.array([delta, delta, 0.0, 0.0])
    v_wheel = np.array([np.cross([0, 0, r], [x, y, 0])[:2] + [vx, vy] for x, y in pos])
    alpha = steer - np.arctan(v_wheel[:, 1] / v_wheel[:, 0])
    B = np.array([car.B_f, car.B_f, car.B_r, car.B_r])
    C = np.array([car.C_f, car.C_f, car.C_r, car.C_r])
    E = np.array([car.E_f, car.E_f, car.E_r, car.E_r])
    D = car.mu * (1 - car.k_load * (Fz / car.Fz0 - 1)) * Fz
    Fy = D * np.sin(C * np.arctan(B * alpha - E * (B * alpha - np.arctan(B * alpha))))
    Fx = np.array([0.0, 0.0, *(thr * np.sqrt(D[2:] ** 2 - Fy[2:] ** 2))])
    c, s = np.cos(steer), np.sin(steer)
    F_body = np.column_stack([c * Fx - s * Fy, s * Fx + c * Fy])
    drag = np.array([-0.5 * car.rho * car.Cd * car.A * vx ** 2, 0.0])
    force_residual = F_body.sum(axis=0) + drag - m * np.array([ax, ay])
    moment_residual = float(np.sum(pos[:, 0] * F_body[:, 1] - pos[:, 1] * F_body[:, 0]))
    track_moment = float(np.sum(-pos[:, 1] * F_body[:, 0]))
    return {"Fz": Fz, "alpha": alpha, "Fx": Fx, "Fy": Fy, "force_residual": force_residual,
            "moment_residual": moment_residual, "track_moment": track_moment, "ay": ay}


@pytest.mark.parametrize("ay_g", [0.4, -0.4, 0.3], ids=["left-0.4g", "right-0.4g", "left-0.3g"])
def test_double_track_cornering_trim_meets_the_hand_derived_four_wheel_steady_turn(ay_g):
    """The trim of a steady turn at 20 m/s and 0.3-0.4 g, left and right, against the four-wheel
    steady turn written out by hand (:func:`four_wheel_steady_turn`): its loads with the lateral
    transfer on the outer wheels, its slip angles with the wheels' track offsets, its tyre forces,
    and the trim's steer, side-slip and pedal balance the forces and the yaw moment with the track
    terms to round-off."""
    car = CORNERING
    t = h.trim(car, 20.0, ay=ay_g * car.g)
    ref = four_wheel_steady_turn(car, t.speed, t.kappa, t.beta, t.delta, t.thr)
    weight = car.m * car.g
    assert np.allclose(t.Fz, ref["Fz"], rtol=0, atol=1e-9 * weight)
    assert np.allclose(t.alpha, ref["alpha"], rtol=0, atol=1e-12)
    assert np.allclose(t.Fy, ref["Fy"], rtol=0, atol=1e-9 * weight)
    assert np.allclose(t.Fx, ref["Fx"], rtol=0, atol=1e-9 * weight)
    assert np.abs(ref["force_residual"]).max() < 1e-9 * weight
    assert abs(ref["moment_residual"]) < 1e-9 * weight * car.L
    # the test sees the track: the outer wheels carry more, the track moment is far above round-off
    outer = (1, 3) if ay_g > 0 else (0, 2)
    assert all(ref["Fz"][i] > ref["Fz"][i ^ 1] for i in outer)
    assert abs(ref["track_moment"]) > 1e-4 * weight * car.L


def test_mirrored_turns_are_mirror_images_wheel_for_wheel():
    """A right turn is the left turn seen in a mirror: steer, side-slip and yaw change sign, the
    throttle stays, and each wheel's load, slip angle and forces are its mirror wheel's."""
    left, right = h.trim(CORNERING, 20.0, ay=4.0), h.trim(CORNERING, 20.0, ay=-4.0)
    mirror = [1, 0, 3, 2]
    assert (right.delta, right.beta, right.kappa) == pytest.approx((-left.delta, -left.beta, -left.kappa), rel=1e-10)
    assert right.thr == pytest.approx(left.thr, rel=1e-10)
    assert np.allclose(np.array(right.Fz), np.array(left.Fz)[mirror], rtol=1e-10)
    assert np.allclose(np.array(right.Fx), np.array(left.Fx)[mirror], rtol=1e-10)
    assert np.allclose(np.array(right.alpha), -np.array(left.alpha)[mirror], rtol=1e-10)
    assert np.allclose(np.array(right.Fy), -np.array(left.Fy)[mirror], rtol=1e-10)


# ---------------------------------------------------------------- the understeer gradient at a stated ay
@pytest.mark.parametrize("share", [0.0, 1.0])
def test_understeer_gradient_is_stated_at_0_4_g_whatever_the_number_of_points(share):
    """K of a handling curve is the slope d delta / d ay on its radius at 0.4 g (3.924 m/s^2 here),
    the same for 5, 20, 50 or 200 points (it was the slope at ay_max / points, whose sign changed
    with the points), and equal to the central difference of the steers of the trims at
    0.4 g +- 0.01 g on that radius (a second-order difference: error of order (0.01 g)^2 times
    the third derivative)."""
    car = SEED.replace(tllt_f=share)
    R = 40.0
    curves = [h.handling_diagram(car, R, n) for n in (5, 20, 50, 200)]
    K = np.array([d.understeer_gradient for d in curves])
    assert all(d.understeer_gradient_ay == pytest.approx(0.4 * car.g, rel=1e-12) for d in curves)
    assert np.ptp(K) <= 1e-12 * np.max(np.abs(K))
    ay, step = 0.4 * car.g, 0.01 * car.g
    up, down = (h.trim(car, math.sqrt(a * R), radius=R) for a in (ay + step, ay - step))
    assert K[0] == pytest.approx((up.delta - down.delta) / (2 * step), rel=2e-3)


def test_understeer_gradient_rises_with_the_front_share_of_load_transfer_at_0_4_g():
    """Load sensitivity: the axle that takes more of the lateral load transfer loses grip, so all
    the transfer at the rear oversteers (K < 0) and all at the front understeers (K > 0)."""
    K = [h.handling_diagram(SEED.replace(tllt_f=s), 40.0, 5).understeer_gradient for s in (0.0, 0.5, 1.0)]
    assert K[0] < 0 < K[2] and K[0] < K[1] < K[2]


# ---------------------------------------------------------------- steady_state (verify's steady turns)
@pytest.mark.parametrize("half_wheelbase", [0.4, 5.0], ids=["L-0.8m", "L-10m"])
def test_steady_turns_of_a_short_and_a_long_car_start_from_their_own_wheelbase(half_wheelbase):
    """At walking pace the slip angles vanish, so the single-track car steers the kinematic
    ``atan(L/R)`` on a radius R, and the four-wheel car at the steer delta turns on ``L/tan delta``
    (its track moves that by less than 1e-3 for L = 10 m). Newton starts from the car's own ``a + b``,
    not from a fixed 2.7 m (from which it finds no turn on 8 m for the 0.8 m car, and none at
    0.1 rad for the 10 m car)."""
    from mphub_sym.steady_state import steady_steer_at_radius, steady_turn_at_steer
    car = SEED.replace(a=half_wheelbase, b=half_wheelbase, Iz=SEED.Iz * (half_wheelbase / SEED.a) ** 2)
    L = car.L
    for R in (5 * L, 10 * L):
        _, delta, _ = steady_steer_at_radius(registry.bicycle_rhs_function(), 1.0, R, car.vector())
        assert delta == pytest.approx(math.atan(L / R), rel=1e-3)
    if L > 5:
        for delta in (0.05, 0.1, 0.2):
            *_, R = steady_turn_at_steer(registry.car_rhs(), 1.0, delta, car.vector())
            assert R == pytest.approx(L / math.tan(delta), rel=1e-3)


# ---------------------------------------------------------------- the plots say what was measured
def _axes(n=1):
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(n, 1, squeeze=False)
    return fig, axes[:, 0]


def test_step_steer_plot_marks_the_response_time_where_it_was_measured_and_labels_it_so():
    """The marker of the response time sits at the number its label gives, on the time axis from
    the 50 % steer instant, where the plotted yaw rate crosses 90 % of the steady state."""
    import matplotlib.pyplot as plt
    from mphub_sym.handling.plots import plot_step_steer
    s = h.step_steer(SEED, 20.0, 4.0, duration=3.0)
    fig, axes = _axes(2)
    plot_step_steer(s, axes)
    lines = {ln.get_label(): ln for ln in axes[1].get_lines()}
    marker = next(ln for name, ln in lines.items() if name.startswith("response time"))
    x = float(np.asarray(marker.get_xdata())[0])
    assert marker.get_label() == f"response time {x:.3g} s" and x == s.response_time
    yaw = lines["yaw rate (rollout)"]
    assert np.interp(x, yaw.get_xdata(), yaw.get_ydata()) == pytest.approx(0.9 * s.yaw_rate_ss, rel=1e-9)
    assert "50 % steer" in axes[1].get_xlabel()
    plt.close(fig)


def test_root_locus_is_drawn_in_the_complex_plane_with_the_poles_as_the_speed_varies():
    """The understeering car's lateral poles leave the real axis above about 10 m/s: the plot
    shows them at their imaginary parts (the closed-form eigenvalues), one line per pole across
    the speeds, with both axes; the seed car's real poles keep an open imaginary axis."""
    import matplotlib.pyplot as plt
    from mphub_sym.handling.plots import plot_root_locus
    car = UNDERSTEER.replace(Cl=0.0)
    speeds = np.array([10.0, 20.0, 35.0])
    sweep = h.speed_sweep(car, speeds, model="bicycle")
    fig, (ax,) = _axes()
    plot_root_locus(sweep, ax)
    points = np.concatenate([c.get_offsets() for c in ax.collections[:3]])
    for u in speeds:
        for e in single_track_closed_form(car, u)["eig"]:
            assert np.min(np.abs(points[:, 0] + 1j * points[:, 1] - e)) < 1e-9 * abs(e)
    assert len([ln for ln in ax.get_lines() if len(ln.get_xdata()) == len(speeds)]) == 3
    lo, hi = ax.get_ylim()
    assert lo == -hi and hi > np.max(np.abs(points[:, 1])) > 1.0
    assert "imaginary" in ax.get_ylabel() and "real" in ax.get_xlabel()
    plt.close(fig)
    fig, (ax,) = _axes()
    plot_root_locus(h.speed_sweep(SEED, speeds), ax)
    assert ax.get_ylim()[1] > 0.2 * abs(ax.get_xlim()[0]) and "overdamped" in ax.get_title()
    plt.close(fig)


def test_handling_diagram_plot_gives_K_in_deg_per_g_at_its_lateral_acceleration():
    """One unit for K in the table and the plot: deg/g, at the stated ay."""
    import matplotlib.pyplot as plt
    from mphub_sym.handling.plots import plot_handling_diagram
    d = h.handling_diagram(SEED, 40.0, 5)
    fig, (ax,) = _axes()
    plot_handling_diagram([d], ax, SEED.g)
    K_deg_g = math.degrees(d.understeer_gradient) * SEED.g
    label = ax.get_legend().get_texts()[0].get_text()
    assert f"K = {K_deg_g:.3g} deg/g at {0.4 * SEED.g:.3g} m/s²" in label
    plt.close(fig)
