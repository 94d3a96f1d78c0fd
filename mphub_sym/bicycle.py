"""Dynamic bicycle (single-track) car: the simple reference model of the double-track car.

Same state and inputs (``u = [delta, thr, hb]``) and the double-track car's own relations
(:mod:`mphub_sym.car`: wheel loads, Magic Formula, the actuator layer, body accelerations,
yaw moment) evaluated with the two wheels of an axle alike: both carry half the axle's static load
plus its downforce share (no load transfer) and see the axle's slip angle (no track width in the
kinematics). Each axle's force is then twice the force of one of its wheels, and the yaw moment's
track terms vanish, so with ``h = 0``, no load sensitivity and a narrow track the double-track car
approaches it (the difference shrinks with the square of the track width).
"""
from __future__ import annotations

import casadi as ca

from .aero import car_downforce, car_drag
from .car import body_accelerations, check_vector, lateral_utilisation, newton_euler, wheel_loads, yaw_moment
from .powertrain import actuator_forces
from .tyre import ellipse_radius, peak_force

__all__ = ["bicycle_rhs", "axle_slip_angles", "bicycle_wheel_loads", "bicycle_axle_forces", "bicycle_wheel_forces"]


def axle_slip_angles(vx, vy, r, delta, p):
    """Front and rear axle slip angles in rad, forward speed floored at ``vx_min_slip``."""
    v = ca.fmax(vx, p.vx_min_slip)
    return delta - ca.atan2(vy + p.a * r, v), -ca.atan2(vy - p.b * r, v)


def bicycle_wheel_loads(vx, vy, p):
    """Wheel loads ``[FL, FR, RL, RR]`` in N of the bicycle: the double-track car's
    :func:`~mphub_sym.car.wheel_loads` without transfer, ``wheel_loads(0, 0, F_down)`` (half of
    each axle's static load plus its downforce share on each wheel)."""
    return wheel_loads(0, 0, car_downforce(vx, vy, p), p)


def bicycle_wheel_forces(x, u, p):
    """Per-wheel ``(Fx, Fy, F_drag)`` of the bicycle (wheels ``[FL, FR, RL, RR]``, left and right
    alike) under ``[delta, thr, hb]``: the actuator layer of :mod:`mphub_sym.powertrain` at the
    axle slip angles and the loads without transfer (:func:`bicycle_wheel_loads`)."""
    check_vector(x, 6, "bicycle state x = [X, Y, psi, vx, vy, r]")
    check_vector(u, 3, "bicycle input u = [delta, thr, hb]")
    vx, vy, r = x[3], x[4], x[5]
    delta, thr, hb = u[0], u[1], u[2]
    alpha_f, alpha_r = axle_slip_angles(vx, vy, r, delta, p)
    Fz = bicycle_wheel_loads(vx, vy, p)
    D = [peak_force(Fz[i], p.mu, p.k_load, p.Fz0) for i in range(4)]
    R = [ellipse_radius(Fz[i], p.mu, p.k_load, p.Fz0, p.ellipse_load_sensitivity) for i in range(4)]
    utilisation = lateral_utilisation([alpha_f, alpha_f, alpha_r, alpha_r], p)
    Fx, Fy = actuator_forces(utilisation, D, R, Fz, vx, thr, hb, p)
    return Fx, Fy, car_drag(vx, p)


def bicycle_axle_forces(x, u, p):
    """Axle forces ``(Fx_r, Fy_f, Fy_r, F_drag)`` in N of the bicycle under ``[delta, thr, hb]``."""
    Fx, Fy, F_drag = bicycle_wheel_forces(x, u, p)
    return Fx[2] + Fx[3], Fy[0] + Fy[1], Fy[2] + Fy[3], F_drag


def bicycle_rhs(x, u, p):
    """State derivative of the dynamic bicycle (same state and inputs as the double-track car)."""
    Fx, Fy, F_drag = bicycle_wheel_forces(x, u, p)
    delta = u[0]
    ax, ay = body_accelerations(Fx, Fy, delta, F_drag, p)
    return newton_euler(x, ax, ay, yaw_moment(Fx, Fy, delta, p), p)
