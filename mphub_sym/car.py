"""Double-track (four-wheel) car: slip angles, wheel loads with load transfer, tyre forces, body
Newton–Euler equations.

State ``x = [X, Y, psi, vx, vy, r]`` (global position in m, heading in rad, body-frame velocities in
m/s, yaw rate in rad/s). The inputs reach the wheels through one actuator and powertrain layer
(:mod:`mphub_sym.powertrain`), in two forms on the same body, load transfer, tyres and aero:

* the driver's ``u = [delta, thr, hb]``: steer (rad), pedal (``thr > 0`` accelerator, ``< 0``
  brake), handbrake in [0, 1] that locks the rear wheels (:func:`mphub_sym.powertrain.actuator_forces`);
* the lap-time problem's ``u = [delta, F_drive, F_brake]``: total drive and brake forces in N
  (:func:`mphub_sym.powertrain.requested_forces`), which its constraints keep where the pedal
  :func:`mphub_sym.powertrain.pedals_of_forces` gives the same wheel forces.

Wheels are ordered ``[FL, FR, RL, RR]``. Axes: x forward, y left, yaw positive to the left; a
positive lateral acceleration ``ay`` (a left turn) loads the right wheels.

The loads depend on the accelerations and the accelerations on the tyre forces. The explicit model
closes that loop with ``N_LOAD_ITER`` fixed-point iterations from ``ax = ay = 0``; the residual of the
exact algebraic equation is returned by the diagnostics.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .aero import car_balance, car_downforce, car_drag, downforce_split
from .powertrain import actuator_forces, requested_forces
from .tyre import ellipse_radius, magic_formula_shape, peak_force

__all__ = [
    "STATE_NAMES", "STATE_UNITS", "INPUT_NAMES", "INPUT_UNITS", "OCP_INPUT_NAMES", "OCP_INPUT_UNITS",
    "WHEELS", "N_LOAD_ITER", "WheelForces",
    "slip_angles", "static_axle_loads", "axle_loads", "lateral_transfers", "wheel_loads", "free_wheel_loads",
    "lateral_utilisation", "body_accelerations", "yaw_moment", "steer_track_yaw_moment", "newton_euler",
    "double_track", "demo_forces", "ocp_forces", "double_track_rhs", "check_vector",
]

STATE_NAMES = ("X", "Y", "psi", "vx", "vy", "r")
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")
INPUT_NAMES = ("delta", "thr", "hb")
INPUT_UNITS = ("rad", "-", "-")
OCP_INPUT_NAMES = ("delta", "F_drive", "F_brake")
OCP_INPUT_UNITS = ("rad", "N", "N")
WHEELS = ("FL", "FR", "RL", "RR")
N_LOAD_ITER = 4


def check_vector(v, n: int, what: str):
    """Raise ``ValueError`` unless ``v`` has ``n`` entries (symbolic or numeric)."""
    if isinstance(v, (ca.SX, ca.MX, ca.DM)):
        size = v.numel()
        if v.shape[1] != 1 and v.shape[0] != 1:
            raise ValueError(f"{what} must be a vector of {n} entries, got shape {v.shape}")
    else:
        try:
            size = len(v)
        except TypeError:
            raise ValueError(f"{what} must be a vector of {n} entries, got {v!r}") from None
    if size != n:
        raise ValueError(f"{what} must have {n} entries, got {size}")
    return v


def slip_angles(vx, vy, r, delta, p):
    """Slip angles ``[FL, FR, RL, RR]`` in rad.

    Front ``delta - atan2(vy + a r, vx_side)``, rear ``-atan2(vy - b r, vx_side)`` with the wheel's
    forward speed ``vx_side = max(vx -/+ (track/2) r, vx_min_slip)`` (left minus, right plus).
    ``vx_side`` is positive (``vx_min_slip > 0``), so ``atan2(y, vx_side)`` is written
    ``atan(y / vx_side)``: the same angle, at half the cost of ``atan2`` in the generated code.
    """
    vf = vy + p.a * r
    vr = vy - p.b * r
    fl = ca.fmax(vx - 0.5 * p.track_f * r, p.vx_min_slip)
    fr = ca.fmax(vx + 0.5 * p.track_f * r, p.vx_min_slip)
    rl = ca.fmax(vx - 0.5 * p.track_r * r, p.vx_min_slip)
    rr = ca.fmax(vx + 0.5 * p.track_r * r, p.vx_min_slip)
    return [delta - ca.atan(vf / fl), delta - ca.atan(vf / fr), -ca.atan(vr / rl), -ca.atan(vr / rr)]


def static_axle_loads(p):
    """Static front and rear axle loads ``m g b/L``, ``m g a/L`` in N."""
    L = p.a + p.b
    return p.m * p.g * p.b / L, p.m * p.g * p.a / L


def axle_loads(ax, F_down, p):
    """Front and rear axle loads in N before any wheel lifts: static loads plus the downforce split
    by the aero balance, with the longitudinal transfer ``m ax h / L`` (the front loses under
    acceleration)."""
    L = p.a + p.b
    Ff_static, Fr_static = static_axle_loads(p)
    Ff_aero, Fr_aero = downforce_split(F_down, car_balance(p))
    # parameter-only factors first: shared by every wheel and stage (one division per step)
    dlong = ax * (p.m * p.h / L)
    return Ff_static + Ff_aero - dlong, Fr_static + Fr_aero + dlong


def lateral_transfers(ay, p):
    """Front and rear lateral load transfers in N (the load each axle's right wheel gains and its
    left wheel loses): ``m ay h / track`` split by the front share ``tllt_f``."""
    return (ay * (p.tllt_f * p.m * p.h / p.track_f), ay * ((1 - p.tllt_f) * p.m * p.h / p.track_r))


def wheel_loads(ax, ay, F_down, p):
    """Wheel loads ``[FL, FR, RL, RR]`` in N that conserve weight plus downforce.

    Each axle carries :func:`axle_loads` (within ``[0, m g + F_down]``: an axle that would carry
    less than nothing has lifted and the other carries everything), half on each wheel, plus or
    minus :func:`lateral_transfers` (``ay > 0`` loads the right wheels), each wheel within
    ``[0, axle load]``: when an inner wheel lifts the axle's load goes to the outer wheel, never
    more. Where no wheel lifts the clamps are inactive (the loads are the plain closed forms).
    """
    front, rear = axle_loads(ax, F_down, p)
    total = p.m * p.g + F_down
    front = ca.fmin(ca.fmax(front, 0), total)
    rear = ca.fmin(ca.fmax(rear, 0), total)
    dlat_f, dlat_r = lateral_transfers(ay, p)

    def within(load, axle):
        return ca.fmin(ca.fmax(load, 0), axle)

    return [within(0.5 * front - dlat_f, front), within(0.5 * front + dlat_f, front),
            within(0.5 * rear - dlat_r, rear), within(0.5 * rear + dlat_r, rear)]


def free_wheel_loads(ax, ay, F_down, p):
    """Wheel loads ``[FL, FR, RL, RR]`` in N as if no wheel could lift: half of each
    :func:`axle_loads` plus or minus :func:`lateral_transfers` (negative where the wheel would have
    lifted). Linear in the accelerations: the rows that keep the lap-time problem's wheels on the
    ground."""
    front, rear = axle_loads(ax, F_down, p)
    dlat_f, dlat_r = lateral_transfers(ay, p)
    return [0.5 * front - dlat_f, 0.5 * front + dlat_f, 0.5 * rear - dlat_r, 0.5 * rear + dlat_r]


def _axle_tyre(i: int, p):
    """Magic Formula coefficients ``(B, C, E)`` of wheel i (front for 0, 1)."""
    return (p.B_f, p.C_f, p.E_f) if i < 2 else (p.B_r, p.C_r, p.E_r)


def lateral_utilisation(alpha, p):
    """Pure lateral Magic Formula force per unit peak force ``Fy / D`` of each wheel (-), given
    its slip angle: independent of the wheel load, so the load-transfer loop only rescales it."""
    return [magic_formula_shape(alpha[i], *_axle_tyre(i, p)) for i in range(4)]


def body_accelerations(Fx, Fy, delta, F_drag, p):
    """Body-frame accelerations from the tyre forces, in m/s^2.

    ``ax = (Fx_front cos d + Fx_rear - Fy_front sin d - F_drag) / m``,
    ``ay = (Fx_front sin d + Fy_front cos d + Fy_rear) / m``.
    """
    c, s = ca.cos(delta), ca.sin(delta)
    fxf, fxr = Fx[0] + Fx[1], Fx[2] + Fx[3]
    fyf, fyr = Fy[0] + Fy[1], Fy[2] + Fy[3]
    inv_m = 1 / p.m
    ax = (fxf * c + fxr - fyf * s - F_drag) * inv_m
    ay = (fxf * s + fyf * c + fyr) * inv_m
    return ax, ay


def yaw_moment(Fx, Fy, delta, p):
    """Yaw moment about the CoG in N m: the moment of the four wheel forces, each ``r x F`` at the
    wheel's position ``(a, +-track_f/2)``, ``(-b, +-track_r/2)`` with the front forces turned by
    ``d``:

    ``a (Fy_front cos d + Fx_front sin d) - b Fy_rear + (track_f/2)(Fx_FR - Fx_FL) cos d
    + (track_r/2)(Fx_RR - Fx_RL) + k (track_f/2)(Fy_FL - Fy_FR) sin d``

    with ``k = steer_track_yaw`` (1: the full moment; the seed car's 0 leaves out the last term,
    :func:`steer_track_yaw_moment`, as the seed application's model does)."""
    c, s = ca.cos(delta), ca.sin(delta)
    fxf, fyf, fyr = Fx[0] + Fx[1], Fy[0] + Fy[1], Fy[2] + Fy[3]
    return (p.a * (fyf * c + fxf * s) - p.b * fyr
            + 0.5 * p.track_f * (Fx[1] - Fx[0]) * c + 0.5 * p.track_r * (Fx[3] - Fx[2])
            + p.steer_track_yaw * steer_track_yaw_moment(Fy, delta, p))


def steer_track_yaw_moment(Fy, delta, p):
    """The yaw moment (N m) of the steered front wheels' lateral forces across the front track,
    ``(track_f/2)(Fy_FL - Fy_FR) sin d``: weighted by ``steer_track_yaw`` in :func:`yaw_moment`."""
    return 0.5 * p.track_f * (Fy[0] - Fy[1]) * ca.sin(delta)


def newton_euler(x, ax, ay, Mz, p):
    """State derivative: global kinematics and body-frame Newton–Euler equations.

    ``X' = vx cos psi - vy sin psi``, ``Y' = vx sin psi + vy cos psi``, ``psi' = r``,
    ``vx' = ax + vy r``, ``vy' = ay - vx r``, ``r' = Mz / Iz``.
    """
    psi, vx, vy, r = x[2], x[3], x[4], x[5]
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(vx * c - vy * s, vx * s + vy * c, r, ax + vy * r, ay - vx * r, Mz * (1 / p.Iz))


@dataclass(frozen=True)
class WheelForces:
    """Everything the car's tyres and aero produce at one state, for the rhs and the displays."""

    alpha: list
    Fz: list
    D: list
    R: list
    Fx: list
    Fy: list
    ax: object
    ay: object
    Mz: object
    F_drag: object
    F_down: object
    lt_residual_ax: object
    lt_residual_ay: object


def double_track(x, delta, longitudinal, p, n_iter: int = N_LOAD_ITER, accel=None) -> WheelForces:
    """Tyre, aero and load-transfer state of the double-track car.

    Parameters
    ----------
    x : state (6). delta : steer in rad.
    longitudinal : callable ``(utilisation, D, R, Fz) -> (Fx, Fy)``, the actuator layer
        (``utilisation`` the wheels' ``Fy / D`` from the Magic Formula, ``D`` their peak forces,
        ``R`` their friction ellipses' radii, ``Fz`` their loads).
    p : car parameters (``CarParams`` or a ``ParamView``).
    n_iter : fixed-point iterations of the load-transfer loop, started from ``ax = ay = 0``.
    accel : optional ``(ax, ay)`` that sets the load transfer directly (for an OCP that imposes the
        algebraic equation exactly); then ``n_iter`` is ignored.

    The returned ``lt_residual_*`` is the exact equation's residual: the acceleration the forces
    produce minus the acceleration the loads were computed with.
    """
    vx, vy, r = x[3], x[4], x[5]
    alpha = slip_angles(vx, vy, r, delta, p)
    F_drag = car_drag(vx, p)
    F_down = car_downforce(vx, vy, p)

    utilisation = lateral_utilisation(alpha, p)

    def forces_at(ax_lt, ay_lt):
        Fz = wheel_loads(ax_lt, ay_lt, F_down, p)
        D = [peak_force(Fz[i], p.mu, p.k_load, p.Fz0) for i in range(4)]
        R = [ellipse_radius(Fz[i], p.mu, p.k_load, p.Fz0, p.ellipse_load_sensitivity) for i in range(4)]
        Fx, Fy = longitudinal(utilisation, D, R, Fz)
        return Fz, D, R, Fx, Fy, body_accelerations(Fx, Fy, delta, F_drag, p)

    if accel is None:
        ax_lt, ay_lt = 0, 0
        for _ in range(n_iter):
            Fz, D, R, Fx, Fy, (ax, ay) = forces_at(ax_lt, ay_lt)
            if _ < n_iter - 1:
                ax_lt, ay_lt = ax, ay
    else:
        ax_lt, ay_lt = accel
        Fz, D, R, Fx, Fy, (ax, ay) = forces_at(ax_lt, ay_lt)
    return WheelForces(alpha=alpha, Fz=Fz, D=D, R=R, Fx=Fx, Fy=Fy, ax=ax, ay=ay,
                       Mz=yaw_moment(Fx, Fy, delta, p), F_drag=F_drag, F_down=F_down,
                       lt_residual_ax=ax - ax_lt, lt_residual_ay=ay - ay_lt)


def demo_forces(x, u, p, n_iter: int = N_LOAD_ITER, accel=None) -> WheelForces:
    """``double_track`` with the driver's inputs ``u = [delta, thr, hb]`` through
    :func:`mphub_sym.powertrain.actuator_forces` (``accel``: see :func:`double_track`)."""
    check_vector(x, 6, "car state x = [X, Y, psi, vx, vy, r]")
    check_vector(u, 3, "car input u = [delta, thr, hb]")
    vx, thr, hb = x[3], u[1], u[2]
    return double_track(x, u[0], lambda s, D, R, Fz: actuator_forces(s, D, R, Fz, vx, thr, hb, p), p, n_iter,
                        accel)


def ocp_forces(x, u, p, n_iter: int = N_LOAD_ITER, accel=None) -> WheelForces:
    """``double_track`` with the lap-time inputs ``u = [delta, F_drive, F_brake]`` through
    :func:`mphub_sym.powertrain.requested_forces` (the lateral forces those of the Magic Formula)."""
    check_vector(x, 6, "car state x = [X, Y, psi, vx, vy, r]")
    check_vector(u, 3, "car input u = [delta, F_drive, F_brake]")
    vx = x[3]
    return double_track(x, u[0], lambda s, D, R, Fz: (requested_forces(u[1], u[2], Fz, vx, p),
                                                      [D[i] * s[i] for i in range(4)]),
                        p, n_iter, accel)


def double_track_rhs(x, u, p, n_iter: int = N_LOAD_ITER):
    """State derivative of the double-track car under the driver's inputs ``[delta, thr, hb]``."""
    w = demo_forces(x, u, p, n_iter)
    return newton_euler(x, w.ax, w.ay, w.Mz, p)
