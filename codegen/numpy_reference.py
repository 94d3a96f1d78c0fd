"""A straightforward numpy implementation of the double-track car, the benchmark's baseline.

This is the one deliberate copy of the equations outside ``mphub_sym``: the
benchmark needs a plain numpy implementation, stepped in a Python loop, to say what generated C
buys. It follows ``mphub_sym.car`` relation by relation (slip angles, wheel loads with load
transfer and wheel lift, load-sensitive peak force, Magic Formula, the actuator and powertrain
layer (pedals, power and force limits, splits, rolling resistance, handbrake, friction ellipse),
body accelerations, yaw moment, Newton–Euler, ``N_LOAD_ITER`` fixed-point iterations)
and RK4 as in ``mphub_sym.integrate``, with the four wheels ``[FL, FR, RL, RR]`` as numpy arrays.
``tests/test_bench.py`` checks it against the registry's SX Function to 1e-10, so it is provably
the same model; it is never used for anything but that comparison and the benchmark.
"""
from __future__ import annotations

import numpy as np

from mphub_sym.car import N_LOAD_ITER
from mphub_sym.integrate import DT
from mphub_sym.params import CarParams
from mphub_sym.powertrain import SPLIT_BLEND_N

__all__ = ["car_rhs", "car_step", "car_rollout"]

_SIDE = np.array([-1.0, 1.0, -1.0, 1.0])  # left wheels -, right wheels +
_FRONT = np.array([True, True, False, False])


def car_rhs(x: np.ndarray, u: np.ndarray, p: CarParams) -> np.ndarray:
    """State derivative of the double-track car under the demo inputs ``u = [delta, thr, hb]``.

    Parameters
    ----------
    x : state ``[X, Y, psi, vx, vy, r]`` (m, m, rad, m/s, m/s, rad/s).
    u : ``[delta (rad), thr (-), hb (-)]``. p : car parameters.
    """
    psi, vx, vy, r = x[2], x[3], x[4], x[5]
    delta, thr, hb = u[0], u[1], u[2]
    # slip angles (rad)
    half_track = 0.5 * np.where(_FRONT, p.track_f, p.track_r)
    v_forward = np.maximum(vx + _SIDE * half_track * r, p.vx_min_slip)
    v_lateral = np.where(_FRONT, vy + p.a * r, vy - p.b * r)
    alpha = np.where(_FRONT, delta, 0.0) - np.arctan2(v_lateral, v_forward)
    # aero (N)
    q_area = 0.5 * p.rho * p.A
    F_drag = q_area * p.Cd * vx * abs(vx)
    F_down = q_area * p.Cl * (vx * vx + vy * vy)
    # tyre coefficients per wheel
    B = np.where(_FRONT, p.B_f, p.B_r)
    C = np.where(_FRONT, p.C_f, p.C_r)
    E = np.where(_FRONT, p.E_f, p.E_r)
    L = p.a + p.b
    c, s = np.cos(delta), np.sin(delta)

    thr, hb = min(max(thr, -1.0), 1.0), min(max(hb, 0.0), 1.0)
    drive_cap, brake_cap = _pedal_totals(vx, p)
    drive_share = _axle_shares(p.drive_split_f)
    brake_share = _axle_shares(p.brake_split_f)
    # a limited powertrain's or brake's net force, split by a front share that blends from the
    # brake split to the drive split through 0 over SPLIT_BLEND_N
    net = (max(thr, 0.0) * drive_cap if np.isfinite(drive_cap) else 0.0) + (
        min(thr, 0.0) * brake_cap if np.isfinite(brake_cap) else 0.0)
    d, b = p.drive_split_f, p.brake_split_f
    net_split = net * _axle_shares(0.5 * ((d + b) + (d - b) * np.tanh(net / SPLIT_BLEND_N)))

    def mu_eff(Fz):
        return np.maximum(0.0, p.mu * (1 - p.k_load * (Fz / p.Fz0 - 1)))

    def forces_at(ax_lt, ay_lt):
        total = p.m * p.g + F_down
        front = p.m * p.g * p.b / L + p.aero_balance * F_down - p.m * ax_lt * p.h / L
        rear = p.m * p.g * p.a / L + (1 - p.aero_balance) * F_down + p.m * ax_lt * p.h / L
        front, rear = min(max(front, 0.0), total), min(max(rear, 0.0), total)
        dlat_f = p.tllt_f * p.m * ay_lt * p.h / p.track_f
        dlat_r = (1 - p.tllt_f) * p.m * ay_lt * p.h / p.track_r
        axle = np.array([front, front, rear, rear])
        Fz = np.clip(0.5 * axle + np.array([-dlat_f, dlat_f, -dlat_r, dlat_r]), 0.0, axle)
        D = mu_eff(Fz) * Fz
        R = D + (1 - p.ellipse_load_sensitivity) * (mu_eff(0.0) * Fz - D)   # friction ellipse radius
        Ba = B * alpha
        Fy = D * np.sin(C * np.arctan(Ba - E * (Ba - np.arctan(Ba))))
        Fy = np.where(_FRONT, Fy, Fy * (1 - p.hb_lat_loss * hb))
        headroom = np.sqrt(np.maximum(0.0, R * R - Fy * Fy))
        drive = max(thr, 0.0) * headroom * (drive_share > 0) if np.isinf(drive_cap) else np.maximum(net_split, 0.0)
        brake = min(thr, 0.0) * headroom * (brake_share > 0) if np.isinf(brake_cap) else np.minimum(net_split, 0.0)
        rolling = p.c_roll * Fz * min(max(vx / p.vx_min_slip, -1.0), 1.0)
        # the pedal's force, with the rolling resistance, within the headroom
        pedal = np.minimum(drive, headroom + rolling) + np.maximum(brake, rolling - headroom)
        Fx = np.where(_FRONT, pedal, (1 - hb) * pedal - np.sign(vx) * hb * R) - rolling
        resultant = np.hypot(Fx, Fy)
        scale = np.where(resultant > R, R / np.maximum(resultant, 1e-300), 1.0)
        Fx, Fy = Fx * scale, Fy * scale
        fxf, fxr, fyf, fyr = Fx[0] + Fx[1], Fx[2] + Fx[3], Fy[0] + Fy[1], Fy[2] + Fy[3]
        ax = (fxf * c + fxr - fyf * s - F_drag) / p.m
        ay = (fxf * s + fyf * c + fyr) / p.m
        return Fx, Fy, ax, ay

    ax_lt = ay_lt = 0.0
    for i in range(N_LOAD_ITER):
        Fx, Fy, ax, ay = forces_at(ax_lt, ay_lt)
        ax_lt, ay_lt = ax, ay
    fxf, fyf, fyr = Fx[0] + Fx[1], Fy[0] + Fy[1], Fy[2] + Fy[3]
    Mz = (p.a * (fyf * c + fxf * s) - p.b * fyr
          + 0.5 * p.track_f * (Fx[1] - Fx[0]) * c + 0.5 * p.track_r * (Fx[3] - Fx[2])
          + p.steer_track_yaw * 0.5 * p.track_f * (Fy[0] - Fy[1]) * s)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.array([vx * cp - vy * sp, vx * sp + vy * cp, r, ax + vy * r, ay - vx * r, Mz / p.Iz])


def _axle_shares(front_share: float) -> np.ndarray:
    return np.array([front_share, front_share, 1 - front_share, 1 - front_share]) / 2


def _pedal_totals(vx: float, p: CarParams) -> tuple[float, float]:
    """Total drive force of the powertrain at ``vx`` (none above ``v_max``) and the brake force, N
    (``inf`` where unlimited: then the pedal is a share of each wheel's headroom)."""
    drive = min(p.F_drive_max, p.P_max / max(abs(vx), p.vx_min_slip)) if vx <= p.v_max else 0.0
    return drive, p.F_brake_max


def car_step(x: np.ndarray, u: np.ndarray, p: CarParams, dt: float = DT) -> np.ndarray:
    """One classical RK4 step of ``car_rhs`` over ``dt`` (s), inputs held."""
    k1 = car_rhs(x, u, p)
    k2 = car_rhs(x + dt / 2 * k1, u, p)
    k3 = car_rhs(x + dt / 2 * k2, u, p)
    k4 = car_rhs(x + dt * k3, u, p)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def car_rollout(x0: np.ndarray, U: np.ndarray, p: CarParams, dt: float = DT) -> np.ndarray:
    """``len(U)`` steps in a Python loop from ``x0``; returns the states after each step, (N, 6)."""
    X = np.empty((len(U), 6))
    x = np.asarray(x0, dtype=float)
    for k, u in enumerate(np.asarray(U, dtype=float)):
        x = car_step(x, u, p, dt)
        X[k] = x
    return X
