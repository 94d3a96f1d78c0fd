"""Dynamic bicycle (single-track) car: the simple reference model of the double-track car.

Same tyre, aero and actuator layer (``u = [delta, thr, hb]``), static axle loads (plus downforce),
no load transfer. Each axle's force is twice the force of one of its wheels carrying half the axle
load, so with ``h = 0``, no load sensitivity and a narrow track the double-track car approaches it.
"""
from __future__ import annotations

import casadi as ca

from .aero import downforce, downforce_split, drag_force
from .car import check_vector, newton_euler, static_axle_loads
from .tyre import friction_ellipse_headroom, magic_formula, peak_force

__all__ = ["bicycle_rhs", "axle_slip_angles", "bicycle_axle_forces"]


def axle_slip_angles(vx, vy, r, delta, p):
    """Front and rear axle slip angles in rad, forward speed floored at ``vx_min_slip``."""
    v = ca.fmax(vx, p.vx_min_slip)
    return delta - ca.atan2(vy + p.a * r, v), -ca.atan2(vy - p.b * r, v)


def bicycle_axle_forces(x, u, p):
    """Axle forces ``(Fx_r, Fy_f, Fy_r, F_drag)`` in N of the bicycle under ``[delta, thr, hb]``."""
    check_vector(x, 6, "bicycle state x = [X, Y, psi, vx, vy, r]")
    check_vector(u, 3, "bicycle input u = [delta, thr, hb]")
    vx, vy, r = x[3], x[4], x[5]
    delta, thr, hb = u[0], u[1], u[2]
    alpha_f, alpha_r = axle_slip_angles(vx, vy, r, delta, p)
    F_down = downforce(vx, vy, p.rho, p.Cl, p.A)
    Ff_aero, Fr_aero = downforce_split(F_down, p.aero_balance)
    Ff_static, Fr_static = static_axle_loads(p)
    Dw_f = peak_force(0.5 * (Ff_static + Ff_aero), p.mu, p.k_load, p.Fz0)
    Dw_r = peak_force(0.5 * (Fr_static + Fr_aero), p.mu, p.k_load, p.Fz0)
    Fyw_f = magic_formula(alpha_f, Dw_f, p.B_f, p.C_f, p.E_f)
    Fyw_r = magic_formula(alpha_r, Dw_r, p.B_r, p.C_r, p.E_r) * (1 - p.hb_lat_loss * hb)
    Fxw_r = (1 - hb) * thr * friction_ellipse_headroom(Dw_r, Fyw_r) - ca.sign(vx) * hb * Dw_r
    return 2 * Fxw_r, 2 * Fyw_f, 2 * Fyw_r, drag_force(vx, p.rho, p.Cd, p.A)


def bicycle_rhs(x, u, p):
    """State derivative of the dynamic bicycle (same state and inputs as the double-track car)."""
    Fx_r, Fy_f, Fy_r, F_drag = bicycle_axle_forces(x, u, p)
    delta = u[0]
    ax = (Fx_r - Fy_f * ca.sin(delta) - F_drag) / p.m
    ay = (Fy_f * ca.cos(delta) + Fy_r) / p.m
    Mz = p.a * Fy_f * ca.cos(delta) - p.b * Fy_r
    return newton_euler(x, ax, ay, Mz, p)
