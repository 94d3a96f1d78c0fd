"""Hand-derived references for every physical relation of ``mphub_sym``.

Each test writes out its inputs, the formula and the number it expects; the numbers were worked
out from the formulas alone (plain arithmetic, no call into the model), so a relation changed by a
sign or a few percent fails here even where every other test compares the model with itself.
The wheel forces and the yaw moment are derived as ``r x F`` of each wheel's force at its
position, not from the model's grouping of terms.

Run as a script (``PYTHONPATH=$PWD python3 tests/test_references.py``) it prints the measured size
of the yaw-moment term the model leaves out (``docs/verification.md``).
"""
from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

import mphub_sym as ms
from mphub_sym import registry, verify
from mphub_sym.aero import downforce, downforce_split, drag_force
from mphub_sym.bridge_reference import fryba_dynamic_amplification
from mphub_sym.car import double_track, ocp_forces, static_axle_loads, steer_track_yaw_moment, wheel_loads
from mphub_sym.powertrain import actuator_forces, front_share, requested_forces
from mphub_sym.integrate import rk4
from mphub_sym.tyre import (ellipse_radius, friction_headroom, magic_formula, magic_formula_shape,
                            mu_effective, peak_force, peak_slip_angle)

REPO = Path(__file__).resolve().parents[1]
REL = 1e-12
"""Relative tolerance of a hand-derived number (they are written to 16 digits)."""


def floats(values):
    return [float(v) for v in values]


# ---------------------------------------------------------------- tyre
def test_magic_formula_at_three_slip_angles_matches_hand_values():
    """F = D sin(C atan(x - E (x - atan x))), x = B alpha; B = 10, C = 1.9, E = 0.97, D = 3000 N."""
    # alpha = 0.02: x = 0.2, x - atan x = 0.0026044401501192, phi = 0.2 - 0.97 * that = 0.1974736930543844,
    #               atan phi = 0.1949652426217615, F = 3000 sin(1.9 * 0.1949652426217615)
    # alpha = 0.1:  x = 1,   x - atan x = 0.2146018366025517, phi = 0.7918362184955248, atan phi = 0.6697431653087206
    # alpha = 0.3:  x = 3,   x - atan x = 1.7509542276017456, phi = 1.3015743992263070, atan phi = 0.9156855340318067
    expected = {0.02: 1086.0599747760134, 0.1: 2867.5263092524237, 0.3: 2957.257246922333}
    for alpha, F in expected.items():
        assert float(magic_formula(alpha, 3000.0, 10.0, 1.9, 0.97)) == pytest.approx(F, rel=REL)
        assert float(magic_formula(-alpha, 3000.0, 10.0, 1.9, 0.97)) == pytest.approx(-F, rel=REL)
        assert float(magic_formula_shape(alpha, 10.0, 1.9, 0.97)) == pytest.approx(F / 3000.0, rel=REL)


def test_peak_slip_angle_of_the_seed_tyre_is_the_root_of_x_minus_E_x_minus_atan_x_equals_tan_pi_over_2C():
    """x* - 0.97 (x* - atan x*) = tan(pi / 3.8) = 1.086289575112912: x* = 1.8019439934006296 (by
    Newton's method from x = 1, g' = 1 - E x^2 / (1 + x^2)), alpha* = x*/B = 0.18019439934006296 rad."""
    assert peak_slip_angle(10.0, 1.9, 0.97) == pytest.approx(0.18019439934006296, rel=1e-14)


def test_peak_slip_angle_with_E_1_is_the_closed_form_tan_tan_pi_over_2C_over_B():
    """E = 1: phi(x) = atan x, so atan x* = tan(pi/(2C)) and alpha* = tan(tan(pi/5)) / 10 for TUM's
    tyre (B = 10, C = 2.5): 0.08887102277262934 rad."""
    assert peak_slip_angle(10.0, 2.5, 1.0) == pytest.approx(0.08887102277262934, rel=1e-14)


@pytest.mark.parametrize("B, C, E", [(10.0, 1.9, 0.97), (10.0, 2.5, 1.0), (8.0, 1.3, -0.5), (12.0, 1.6, 0.5),
                                     (5.0, 2.2, -2.0)])
def test_peak_slip_angle_matches_newton_on_its_equation_and_the_zero_of_the_curves_AD_slope(B, C, E):
    """Two methods independent of the bisection in ``peak_slip_angle``: Newton's method on
    ``g(x) = x - E (x - atan x) - tan(pi/(2C))`` and Brent's method on the Magic Formula's own
    derivative (CasADi AD of ``magic_formula_shape``), which must vanish at the peak."""
    target = math.tan(math.pi / (2 * C))
    x = 1.0
    for _ in range(100):
        x -= (x - E * (x - math.atan(x)) - target) / (1 - E * x * x / (1 + x * x))
    a = ca.SX.sym("a")
    slope = ca.Function("slope", [a], [ca.jacobian(magic_formula_shape(a, B, C, E), a)])
    root = brentq(lambda al: float(slope(al)), 1e-6, x / B * 1.5, xtol=1e-16, rtol=1e-15)
    alpha = peak_slip_angle(B, C, E)
    assert alpha == pytest.approx(x / B, rel=1e-13)
    assert alpha == pytest.approx(root, rel=1e-9)
    assert float(magic_formula_shape(alpha, B, C, E)) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("C, E, match", [(1.0, 0.5, "C = 1 <= 1"), (0.8, 0.0, "no peak"), (1.5, 1.0, "never reaches"),
                                         (1.9, 1.2, "E = 1.2 > 1")])
def test_peak_slip_angle_refuses_a_curve_without_a_peak(C, E, match):
    """C <= 1 rises monotonically; E = 1 with tan(pi/(2C)) >= pi/2 (C <= 1.5647) never reaches the
    peak since atan x < pi/2; E > 1 is outside the Magic Formula's range."""
    with pytest.raises(ValueError, match=match):
        peak_slip_angle(10.0, C, E)


def test_load_sensitive_friction_matches_hand_values_and_its_floor():
    """mu_eff = mu (1 - k (Fz/Fz0 - 1)) for the seed tyre: mu = 1.3, k = 0.1, Fz0 = 1300 * 9.81 / 4
    = 3188.25 N. Fz = 1000 N: 1.3 (1 - 0.1 (1000/3188.25 - 1)) = 1.3892252803261977, D = 1389.2252803261977 N;
    Fz = 4000 N: 1.2669011213047912, D = 5067.604485219164 N. It reaches 0 at Fz0 (1 + 1/k) = 35070.75 N
    and stays there."""
    mu, k, Fz0 = 1.3, 0.1, 3188.25
    assert float(mu_effective(1000.0, mu, k, Fz0)) == pytest.approx(1.3892252803261977, rel=REL)
    assert float(peak_force(1000.0, mu, k, Fz0)) == pytest.approx(1389.2252803261977, rel=REL)
    assert float(mu_effective(4000.0, mu, k, Fz0)) == pytest.approx(1.2669011213047912, rel=REL)
    assert float(peak_force(4000.0, mu, k, Fz0)) == pytest.approx(5067.604485219164, rel=REL)
    assert float(mu_effective(35070.75, mu, k, Fz0)) == pytest.approx(0.0, abs=1e-14)
    assert float(mu_effective(40000.0, mu, k, Fz0)) == 0.0
    assert float(mu_effective(0.0, mu, k, Fz0)) == pytest.approx(1.43, rel=REL)      # mu (1 + k)


def test_ellipse_radius_and_headroom_match_hand_values():
    """Ellipse radius mu_eff(s Fz) Fz with s = 0.4, Fz = 4000 N (seed tyre): mu_eff(1600 N) =
    1.3 (1 - 0.1 (1600/3188.25 - 1)) = 1.364760417521917, radius 5459.041794087666 N.
    Headroom R sqrt(1 - s^2): R = 5000 N, s = Fy / R = 0.6 gives 4000 N; |s| > 1 gives 0."""
    assert float(ellipse_radius(4000.0, 1.3, 0.1, 3188.25, 0.4)) == pytest.approx(5459.041794087666, rel=REL)
    assert float(friction_headroom(0.6, 5000.0)) == pytest.approx(4000.0, rel=REL)
    assert float(friction_headroom(-1.2, 5000.0)) == 0.0


# ---------------------------------------------------------------- aero
def test_drag_downforce_and_split_match_hand_values():
    """Seed aero: 1/2 rho A = 0.5 * 1.225 * 1.8 = 1.1025 kg/m. At vx = 50, vy = 2 m/s: drag
    1.1025 * 0.9 * 50^2 = 2480.625 N (opposing vx: -2480.625 N at vx = -50), downforce
    1.1025 * 1.0 * (50^2 + 2^2) = 2760.66 N, 45 % front: 1242.297 N and 1518.363 N."""
    p = ms.seed_car()
    assert float(drag_force(50.0, p.rho, p.Cd, p.A)) == pytest.approx(2480.625, rel=REL)
    assert float(drag_force(-50.0, p.rho, p.Cd, p.A)) == pytest.approx(-2480.625, rel=REL)
    assert float(downforce(50.0, 2.0, p.rho, p.Cl, p.A)) == pytest.approx(2760.66, rel=REL)
    assert floats(downforce_split(2760.66, p.aero_balance)) == pytest.approx([1242.297, 1518.363], rel=REL)


# ---------------------------------------------------------------- loads, forces, yaw moment
def test_static_axle_loads_match_m_g_b_over_L_and_m_g_a_over_L():
    """Asymmetric car: m = 1300 kg, a = 1.2 m, b = 1.5 m: front 1300 * 9.81 * 1.5 / 2.7 = 7085 N,
    rear 1300 * 9.81 * 1.2 / 2.7 = 5668 N; at rest each wheel carries half its axle's load."""
    p = verify.asymmetric_car()
    assert floats(static_axle_loads(p)) == pytest.approx([7085.0, 5668.0], rel=REL)
    assert floats(wheel_loads(0.0, 0.0, 0.0, p)) == pytest.approx([3542.5, 3542.5, 2834.0, 2834.0], rel=REL)


# The lap-time layer at a cornering-and-braking state of TUM's car, loads set by given accelerations.
# Car (tum_racecar): m = 1200 kg, Iz = 1200 kg m^2, a = 1.6, b = 1.4 (L = 3), h = 0.38, tracks 1.6 m,
# tyres B = 10, C = 2.5, E = 1, mu = 0.8, k = 0.25, Fz0 = 6000 N (so D = Fz (1 - Fz / 30000)),
# 1/2 rho Cd A = 0.75, 1/2 rho Cl A = 1.2, aero balance 0.375, front share of lateral transfer 0.5,
# brakes 60 % front, rear-wheel drive (the front share blended between them over 700 N of net force),
# rolling resistance 0.013.
# State vx = 25, vy = 0.3 m/s, r = 0.35 rad/s; delta = 0.06 rad, F_drive = 0, F_brake = 6000 N;
# loads at ax = -5, ay = 8 m/s^2.
STATE_A = {"x": [0.0, 0.0, 0.0, 25.0, 0.3, 0.35], "u": [0.06, 0.0, 6000.0], "a_lt": (-5.0, 8.0)}
HAND_A = {
    # downforce 1.2 (25^2 + 0.3^2) = 750.108 N; drag 0.75 * 25^2 = 468.75 N
    # axles: front 1200 g 1.4/3 + 0.375 * 750.108 + 1200 * 5 * 0.38 / 3 = 5493.6 + 281.2905 + 760,
    #        rear  1200 g 1.6/3 + 0.625 * 750.108 - 760; lateral 8 * 0.5 * 1200 * 0.38 / 1.6 = 1140 N a side
    "Fz": [2127.4452499999998, 4407.44525, 1853.6087500000003, 4133.60875],
    # front delta - atan((vy + a r) / (vx -+ 0.8 r)) = 0.06 - atan(0.86 / 24.72), 0.06 - atan(0.86 / 25.28);
    # rear -atan((vy - b r) / (vx -+ 0.8 r)) = -atan(-0.19 / 24.72), -atan(-0.19 / 25.28)
    "alpha": [0.0252243813295943, 0.025994126848227522, 0.007685932793673736, 0.007515681272695631],
    "D": [1976.577806941748, 3759.9261289417477, 1739.079903397448, 3564.051373397448],
    # Fy = D sin(2.5 atan(atan(10 alpha)))  (E = 1)
    "Fy": [1125.1670783415705, 2192.551338502667, 330.82526495540327, 663.2613832235376],
    # Fx = -(f, f, 1 - f, 1 - f) / 2 * 6000 - 0.013 Fz, the brakes' front share f = 0.3 + 0.3 tanh(60 / 7)
    # = 0.5999999784670776 (the blend from the drive split 0 to the brake split 0.6 over 700 N)
    "Fx": [-1827.656723651233, -1857.296723651233, -1224.0969783487672, -1253.736978348767],
    # ax = (sum of body-frame x forces - drag) / m, ay = sum of body-frame y forces / m, the front
    # wheels' (Fx, Fy) turned by delta
    "ax": -5.686541805062974, "ay": 3.4040586590294435,
    # sum of r x F over the wheels at (1.6, +-0.8), (-1.4, +-0.8): 3454.9476402428813 N m (the full
    # moment, steer_track_yaw = 1); without the steer-track term 0.8 (Fy_FL - Fy_FR) sin 0.06 =
    # -51.203709353885735 N m it would be 3506.151349596767 N m
    "Mz": 3454.9476402428813, "Mz_seed": 3506.151349596767,
    # vx' = ax + vy r, vy' = ay - vx r, r' = Mz / Iz = 3454.9476402428813 / 1200
    "xdot": [-5.581541805062973, -5.3459413409705565, 2.8791230335357345],
}


def test_lap_time_layer_loads_forces_and_yaw_moment_at_a_cornering_and_braking_state_match_hand_values():
    car = ms.tum_racecar()
    w = ocp_forces(STATE_A["x"], STATE_A["u"], car, accel=STATE_A["a_lt"])
    for key in ("Fz", "alpha", "D", "Fy", "Fx"):
        assert floats(getattr(w, key)) == pytest.approx(HAND_A[key], rel=REL), key
    assert float(w.ax) == pytest.approx(HAND_A["ax"], rel=REL)
    assert float(w.ay) == pytest.approx(HAND_A["ay"], rel=REL)
    assert float(w.Mz) == pytest.approx(HAND_A["Mz"], rel=REL)
    assert float(w.lt_residual_ax) == pytest.approx(HAND_A["ax"] + 5.0, rel=REL)
    seed_moment = ocp_forces(STATE_A["x"], STATE_A["u"], car.replace(steer_track_yaw=0.0), accel=STATE_A["a_lt"]).Mz
    assert float(seed_moment) == pytest.approx(HAND_A["Mz_seed"], rel=REL)
    # the registry Function the OCP is built from, on the same inputs
    out = registry.car_ocp_forces()(x=STATE_A["x"], u=STATE_A["u"], a_lt=STATE_A["a_lt"], p=car.vector())
    assert np.array(out["xdot"]).ravel() == pytest.approx([25.0, 0.3, 0.35, *HAND_A["xdot"]], rel=REL)
    for key in ("Fz", "Fx", "Fy", "alpha"):
        assert np.array(out[key]).ravel() == pytest.approx(HAND_A[key], rel=REL), key


# The demo layer at a cornering-and-braking state with the handbrake partly on, through the registry's
# car_diagnostics and car_rhs (the 4-pass load-transfer fixed point that car_step runs).
# Car: the asymmetric seed car (a = 1.2, b = 1.5, tracks 1.6 / 1.55 m, front share 0.55, h = 0.5,
# m = 1300, Iz = 1700) with a different rear tyre B = 11, C = 1.8, E = 0.9; 1/2 rho A = 1.1025,
# Cd = 0.9, Cl = 1.0, balance 0.45; hb_lat_loss 0.85.
# State vx = 20, vy = -0.4 m/s, r = 0.45 rad/s; delta = 0.08 rad, thr = -0.6, hb = 0.3.
STATE_B = {"x": [0.0, 0.0, 0.0, 20.0, -0.4, 0.45], "u": [0.08, -0.6, 0.3]}
HAND_B = {
    # accelerations that set the loads in each pass: (0, 0) -> (-4.6342942411984716, 9.735703627569384)
    # -> (-3.8817901445615184, 9.569458506590726) -> (-3.9864835750069036, 9.548937461578818) -> the 4th pass
    "a_lt": (-3.9864835750069036, 9.548937461578818),
    "Fz": [1988.0284803274612, 6255.209908470497, 673.492097528889, 4277.445913673152],
    "alpha": [0.07287181116046768, 0.07312388047419167, 0.05464942956844556, 0.05277973365937305],
    "D": [2681.72854588588, 7349.531168133097, 944.5986289083555, 5370.711222530216],
    # rear lateral force kept 1 - 0.85 * 0.3 = 0.745
    "Fy": [2354.7745922118315, 6461.432553337039, 551.8204190267661, 3082.1108078094103],
    # rear Fx = (1 - 0.3)(-0.6) sqrt(D^2 - Fy^2) - 0.3 D (vx > 0), front 0
    "Fx": [0.0, 0.0, -605.3749368018703, -3458.50362157563],
    "ax": -3.9733254264483624, "ay": 9.555339655874334,
    # r x F of the four wheels 2620.9949686471136 N m, less 0.8 (Fy_FL - Fy_FR) sin 0.08 = -262.54585135951015
    "Mz": 2883.540820006624, "Mz_full": 2620.9949686471136,
    "xdot": [-4.153325426448363, 0.5553396558743344, 1.6962004823568377],
}


def _car_b():
    return verify.asymmetric_car().replace(B_r=11.0, C_r=1.8, E_r=0.9)


def test_demo_layer_loads_forces_and_yaw_moment_with_handbrake_match_hand_values_through_the_registry():
    car = _car_b()
    diag = registry.car_diagnostics()(STATE_B["x"], STATE_B["u"], car.vector())
    got = {name: np.array(v).ravel() for name, v in zip(registry.DIAGNOSTIC_NAMES, diag)}
    for key in ("Fz", "alpha", "D", "Fy", "Fx"):
        assert got[key] == pytest.approx(HAND_B[key], rel=REL), key
    assert got["ax"][0] == pytest.approx(HAND_B["ax"], rel=REL)
    assert got["ay"][0] == pytest.approx(HAND_B["ay"], rel=REL)
    assert got["lt_residual"] == pytest.approx([HAND_B["ax"] - HAND_B["a_lt"][0], HAND_B["ay"] - HAND_B["a_lt"][1]],
                                               rel=1e-9)
    xdot = np.array(registry.car_rhs()(STATE_B["x"], STATE_B["u"], car.vector())).ravel()
    assert xdot == pytest.approx([20.0, -0.4, 0.45, *HAND_B["xdot"]], rel=REL)
    # the same pass with its loads given: the relations one by one
    vx, thr, hb = 20.0, -0.6, 0.3
    w = double_track(STATE_B["x"], STATE_B["u"][0],
                     lambda s, D, R, Fz: actuator_forces(s, D, R, Fz, vx, thr, hb, car), car, accel=HAND_B["a_lt"])
    assert float(w.Mz) == pytest.approx(HAND_B["Mz"], rel=REL)
    assert float(w.Mz + steer_track_yaw_moment(w.Fy, STATE_B["u"][0], car)) == pytest.approx(HAND_B["Mz_full"], rel=REL)


def test_lap_time_layer_fx_splits_the_net_force_per_axle_less_rolling_resistance():
    """drive_split_f = 0.3, brake_split_f = 0.6, c_roll = 0.015; F_drive = 2000 N, F_brake = 500 N,
    Fz = [3000, 3500, 2800, 3300] N: the net 1500 N drives, front share f = 0.45 - 0.15 tanh(15 / 7)
    = 0.3040730750831233 (tanh = 0.972846), Fx = [f / 2 * 1500 - 45, f / 2 * 1500 - 52.5,
    (1 - f) / 2 * 1500 - 42, (1 - f) / 2 * 1500 - 49.5]."""
    car = ms.seed_car().replace(drive_split_f=0.3, brake_split_f=0.6, c_roll=0.015)
    Fx = requested_forces(2000.0, 500.0, [3000.0, 3500.0, 2800.0, 3300.0], 20.0, car)
    assert floats(Fx) == pytest.approx(
        [183.0548063123425, 175.5548063123425, 479.9451936876575, 472.4451936876575], rel=REL)


def test_the_front_share_blends_from_the_brake_to_the_drive_split_through_zero_net_force():
    """drive_split_f = 0.3, brake_split_f = 0.6, blend over 700 N: at a net 50 N, front share
    = 0.45 - 0.15 tanh(1 / 14) = 0.45 - 0.15 * 0.07130734166794317 = 0.4393038987498085; at -50 N,
    0.4606961012501915; at 0, the mean 0.45; at -5 kN 0.45 + 0.15 tanh(50 / 7) = 0.5999998125."""
    car = ms.seed_car().replace(drive_split_f=0.3, brake_split_f=0.6)
    assert [float(front_share(F, car)) for F in (50.0, -50.0, 0.0, -5000.0)] == pytest.approx(
        [0.4393038987498085, 0.4606961012501915, 0.45, 0.5999998125376318], rel=REL)


def test_handbrake_on_a_reversing_car_pushes_forwards_and_cuts_rear_grip_within_the_friction_circle():
    """vx = -3 m/s, hb = 1, thr = 0.5: rear Fx = -sign(vx) D = +D and Fy = (1 - 0.85) D s, whose
    resultant D sqrt(1 + (0.15 s)^2) exceeds D: both scaled by 1 / sqrt(1 + (0.15 s)^2), i.e. by
    1 / 1.0010119... for s = 0.3 (D = 2900 N) and 1 / 1.0017983... for s = -0.4 (D = 3050 N)."""
    p = ms.seed_car()
    s, D = [0.2, 0.25, 0.3, -0.4], [3000.0, 3100.0, 2900.0, 3050.0]
    Fz = [2500.0, 2600.0, 2400.0, 2550.0]   # unused by the seed car (no rolling resistance)
    Fx, Fy = actuator_forces(s, D, D, Fz, -3.0, 0.5, 1.0, p)
    assert floats(Fx) == pytest.approx([0.0, 0.0, 2897.0682019177098, 3044.524778670625], rel=REL)
    assert floats(Fy) == pytest.approx([600.0, 775.0, 130.36806908629694, -182.6714867202375], rel=REL)


# ---------------------------------------------------------------- integrator
def test_rk4_matches_the_fourth_order_taylor_polynomial_and_simpsons_rule():
    """One step of x' = x from x = 1 over h = 0.1 is exactly 1 + h + h^2/2 + h^3/6 + h^4/24 =
    1.1051708333333333; for x' = 3 t^2 RK4 is Simpson's rule, exact for a cubic: from t = 1 to 2
    it adds 2^3 - 1^3 = 7."""
    assert rk4(lambda t, x: x, 0.0, 1.0, 0.1) == pytest.approx(1.1051708333333332, rel=1e-15)
    assert rk4(lambda t, x: 3 * t * t, 1.0, 0.0, 1.0) == pytest.approx(7.0, rel=1e-15)


# ---------------------------------------------------------------- bridge
def test_modal_frequency_force_and_damping_match_hand_values():
    """Seed span L = 40 m, EI = 8.4e10 N m^2, mbar = 12000 kg/m, zeta = 0.02:
    w_n = (n pi / 40)^2 sqrt(7e6) = 16.320324239919387, 65.28129695967755, 146.88291815927448 rad/s
    (f1 = 2.59746027564565 Hz). A load P = 1e5 N at a = 10 m excites mode n by
    P sin(n pi / 4) / (mbar L / 2) = 0.29462782549439476, 0.4166666666666667, 0.2946278254943948 m/s^2.
    With q1 = 1e-3 m and q1' = 0.01 m/s: q1'' = 0.29462782549439476 - 2 * 0.02 * w1 * 0.01 - w1^2 * 1e-3
    = 0.02174671250232668 m/s^2."""
    pb = ms.seed_bridge()
    from mphub_sym.bridge import modal_frequency
    assert [float(modal_frequency(n, pb)) for n in (1, 2, 3)] == pytest.approx(
        [16.320324239919387, 65.28129695967755, 146.88291815927448], rel=REL)
    assert pb.omega(1) / (2 * np.pi) == pytest.approx(2.59746027564565, rel=REL)
    rhs = registry.bridge_rhs(3, 1)
    zdot = np.array(rhs(np.zeros(6), 10.0, 1e5, pb.vector())).ravel()
    assert zdot[3:] == pytest.approx([0.29462782549439476, 0.4166666666666667, 0.2946278254943948], rel=REL)
    zdot = np.array(rhs([1e-3, 0, 0, 0.01, 0, 0], 10.0, 1e5, pb.vector())).ravel()
    assert zdot[3] == pytest.approx(0.02174671250232668, rel=1e-10)
    assert zdot[0] == 0.01


def test_static_midspan_deflection_is_the_exact_6_mode_series():
    """P = 1300 * 9.81 = 12753 N at mid-span: w = (2 P L^3 / (pi^4 EI)) (1 + 3^-4 + 5^-4)
    = 2.0228246686699436e-4 m, 0.9992782414036419 of P L^3 / 48 EI = 2.0242857142857142e-4 m."""
    from mphub_sym.bridge_reference import static_midspan_deflection_series
    pb = ms.seed_bridge()
    assert static_midspan_deflection_series(12753.0, pb, 6) == pytest.approx(2.0228246686699436e-4, rel=REL)
    assert pb.static_midspan_deflection(12753.0) == pytest.approx(2.0242857142857142e-4, rel=REL)
    series, _ = verify.check_static_midspan_deflection()
    assert series.passed, series


def test_dynamic_amplification_at_60_mps_matches_fryba_to_2e_4():
    """Model at 250 Hz 1.35089, Frýba's 6-mode series 1.35097 (sampled at 200,001 instants; at 2 million
    1.3509717988): the 250 Hz samples miss the peak by 6.1e-5. Stepped at 1 ms the model's samples land
    within 2e-7 of it."""
    pb, P = ms.seed_bridge(), 12753.0
    fryba = fryba_dynamic_amplification(P, 60.0, pb)
    assert fryba == pytest.approx(1.3509717986, rel=1e-9)
    assert verify.dynamic_amplification(60.0) == pytest.approx(fryba, rel=2e-4)
    assert verify.dynamic_amplification(60.0, dt=0.001) == pytest.approx(fryba, rel=1e-6)


# ---------------------------------------------------------------- the omitted yaw-moment term
def yaw_term_cases() -> dict:
    """The omitted steer-track yaw term along the example manoeuvre (``examples/cornering_braking.py``),
    the benchmark's demanding programme (``codegen.bench.demanding_inputs``, 40 s) and the stored
    default lap (``tests/data/racing_line_default.json``, lap-time layer with its accelerations)."""
    from codegen import bench
    spec = importlib.util.spec_from_file_location("cornering_braking", REPO / "examples" / "cornering_braking.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    car = ms.seed_car()

    def along(x0, U):
        X = np.array(ms.car_rollout(U.shape[1])(x0, U, car.vector()))
        return verify.omitted_yaw_term(np.hstack([np.asarray(x0, float)[:, None], X[:, :-1]]), U, car)

    _, U_example = example.manoeuvre()
    x0, U_bench = bench.demanding_inputs(10000)
    line = json.loads((REPO / "tests" / "data" / "racing_line_default.json").read_text())["line"]
    n = len(line["s_m"])
    X_lap = np.vstack([np.zeros((3, n)), line["vx_mps"], line["vy_mps"], line["r_radps"]])
    U_lap = np.vstack([line["delta_rad"], line["F_drive_N"], line["F_brake_N"]])
    return {"example manoeuvre": along([0, 0, 0, 20.0, 0, 0], U_example),
            "demanding programme": along(x0, U_bench.T),
            "default lap": verify.omitted_yaw_term(X_lap, U_lap, car, A=np.vstack([line["ax_mps2"], line["ay_mps2"]]))}


def test_omitted_steer_track_yaw_term_has_its_documented_size():
    """docs/verification.md: largest |term| / largest |Mz| 9.3 % (example), 22.9 % (demanding
    programme), 3.3 % (default lap). A re-recorded tests/data/racing_line_default.json changes the
    last: measure it again (``python3 tests/test_references.py``) and update the documentation."""
    ratios = {name: r["ratio"] for name, r in yaw_term_cases().items()}
    assert ratios == pytest.approx({"example manoeuvre": 0.0934, "demanding programme": 0.2292,
                                    "default lap": 0.0328}, abs=5e-4), "the documented sizes have changed"


if __name__ == "__main__":
    for name, r in yaw_term_cases().items():
        rms = lambda v: float(np.sqrt(np.mean(v ** 2)))
        print(f"{name:20s} max |term| {np.abs(r['term']).max():7.1f} N m  max |Mz| {np.abs(r['Mz']).max():8.1f} N m  "
              f"ratio {100 * r['ratio']:5.1f} %  rms term / rms Mz {100 * rms(r['term']) / rms(r['Mz']):5.1f} %  "
              f"max r' {r['r_dot']:.3f} rad/s^2")
