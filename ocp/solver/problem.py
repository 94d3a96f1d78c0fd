"""Statement of the minimum-lap-time problem, apart from its transcription.

Independent variable: arc length ``s`` along the track's (smoothed) centre line. States
``z = [vx, vy, r, n, xi]``: body-frame velocities (m/s), yaw rate (rad/s), lateral offset from the
centre line (m, positive left) and heading relative to the centre line (rad). Controls
``u = [delta, F_drive, F_brake]`` (rad, N, N) are the registry's lap-time actuator layer. With the
exact load transfer, the accelerations that set the wheel loads ``a_lt = [ax, ay]`` are algebraic
variables constrained by the registry's ``lt_residual = 0``.

Objective: the lap time ``T = integral of dt/ds ds`` over a closed lap (periodic states and
controls). Constraints: the body model (registry ``car_ocp_forces``) in the s-domain, the friction
ellipse of every wheel ``Fx^2 + Fy^2 <= D(Fz)^2`` with ``D = mphub_sym.tyre.ellipse_radius``, the power
limit ``F_drive <= P_max / v``, force, steering and speed limits, actuator rate limits, every wheel on
the ground, and the track limits keeping the car's half ``width`` from each edge. Infinite limits
are left out. The wheel forces, splits, rolling resistance and power limit are those of the one
actuator and powertrain layer (:mod:`mphub_sym.powertrain`).

Every number of the problem (the car's parameters, its power, force and rate limits included, the
track's curvature, the step) is an NLP parameter or a bound; what decides which constraint rows
exist is named by :class:`LapStructure`, and problems of the same structure share one compiled
interval library (:mod:`ocp.solver.compiled`).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mphub_sym import car_ocp_diagnostics, car_ocp_forces
from mphub_sym.car import free_wheel_loads
from mphub_sym.params import CarParams
from mphub_sym.powertrain import power_limited_force
from mphub_sym.tyre import ellipse_radius, peak_slip_angle, smooth_headroom_fraction

from ..formats.circuits import as_track
from ..formats.track import Track, validate_track

__all__ = ["STATE_NAMES", "CONTROL_NAMES", "LOAD_TRANSFER_MODES", "LapProblem", "LapStructure",
           "time_per_distance", "body_state", "lap_model", "peak_slip_angles", "ellipse_share", "COS_FLOOR", "D_FLOOR_N",
           "HEADROOM_EPS", "HEADROOM_FLOOR", "LIFT_MARGIN"]

STATE_NAMES = ("vx", "vy", "r", "n", "xi")
CONTROL_NAMES = ("delta", "F_drive", "F_brake")
LOAD_TRANSFER_MODES = ("exact", "fixed_point")
HEADROOM_EPS = 1e-4
"""Smoothing of the friction ellipse's normalised headroom in the lap-time problem
(:func:`mphub_sym.tyre.smooth_headroom_fraction`): keeps its derivative finite at the Magic
Formula's peak, inside the exact ellipse (by at most 0.3 % of the radius, near the peak), so that
the time-domain car gives a solved lap's forces unchanged."""
HEADROOM_FLOOR = 1e-6
"""Floor of the headroom in :func:`ellipse_share` (a share of ``D``): the smooth headroom is 0 only
at ``|Fy| = D`` exactly, where the floor admits ``|Fx| <= 1e-6 D`` instead of dividing by zero.
Everywhere else the floor is inside the exact ellipse (the smooth headroom is below ``1e-6`` only
where ``1 - (Fy/D)^2 < 1e-8``, and there the exact headroom ``sqrt(1 - (Fy/D)^2)`` is larger unless
``1 - (Fy/D)^2 < 1e-12``)."""
LIFT_MARGIN = 0.02
"""Every wheel keeps at least this share of a quarter of the car's weight, ``m g / 4``, on the
ground (the wheel-lift rows of the lap-time problem): the lap never relies on a lifted wheel."""
COS_FLOOR = 0.1
"""Floor of ``cos(xi + beta)`` in :func:`time_per_distance`: only ``xi`` is bounded (to +-pi/2),
so an iterate with side-slip could point the velocity across or against the centre line, where
``dt/ds`` would be infinite or negative (a lap that gains time by going backwards). Beyond
``|xi + beta| = acos(0.1) = 84 deg`` the model keeps ``dt/ds = (1 - n kappa) / (0.1 v)``; a
racing line is far from it (the tests check that the floor is inactive on solved laps)."""
D_FLOOR_N = 1.0
"""Floor (N) of the friction-ellipse radius ``D`` in the normalised ellipse terms ``Fx / D``,
``Fy / D``: a lifted wheel (``Fz = 0``, e.g. ``a_lt = [0, 40]`` m/s^2) has ``D = 0``. With the floor
its ellipse admits at most about 1 N of force instead of giving NaN."""


def time_per_distance(n, xi, vx, vy, kappa):
    """Time-to-distance factor ``dt/ds = (1 - n kappa) / (v cos(xi + beta))`` in s/m, with speed
    ``v = sqrt(vx^2 + vy^2)`` and side-slip ``beta = atan2(vy, vx)`` (the one place the s-domain
    change of variables is written). ``cos(xi + beta)`` is floored at :data:`COS_FLOOR`, so the
    factor stays positive and finite for any iterate."""
    v = ca.sqrt(vx * vx + vy * vy)
    beta = ca.atan2(vy, vx)
    return (1 - n * kappa) / (v * ca.fmax(ca.cos(xi + beta), COS_FLOOR))


def body_state(z):
    """The registry's car state ``[X, Y, psi, vx, vy, r]`` for the OCP state ``z``; position and
    heading do not enter the body forces, so they are set to 0."""
    return ca.vertcat(0, 0, 0, z[0], z[1], z[2])


def lap_model(load_transfer: str = "exact") -> ca.Function:
    """``lap_model(z, u, a_lt, kappa, p)``: the car in the s-domain.

    Outputs ``dz_ds`` (5), ``dt_ds`` (s/m), ``grip2`` (4, ``(Fx^2 + Fy^2) / D^2`` per wheel,
    <= 1 on the friction ellipse), ``fx`` (4, ``Fx / D``) and ``headroom`` (4,
    ``smooth_headroom_fraction(Fy/D, HEADROOM_EPS)``: the ellipse as ``|fx| <= headroom``, whose
    gradient in ``Fx`` never vanishes, unlike that of ``grip2`` at ``Fx = 0`` on the Magic Formula's
    peak), ``alpha`` (4, slip angles in rad), ``lt_residual`` (2, m/s^2, zero for the exact load
    transfer), ``a`` (2, the body accelerations ax, ay in m/s^2), ``lift`` (4, the wheel loads as if
    no wheel could lift over ``m g / 4``, :func:`mphub_sym.car.free_wheel_loads`) and ``power``
    (``F_drive`` over :func:`mphub_sym.powertrain.power_limited_force`, <= 1 within the power limit).

    ``load_transfer = "exact"`` sets the wheel loads from the given ``a_lt``;
    ``"fixed_point"`` ignores ``a_lt`` and closes the loop as the explicit model does
    (the registry's ``car_ocp_diagnostics``, the core's 4-iteration fixed point).

    ``D`` is the friction ellipse's radius ``mphub_sym.tyre.ellipse_radius`` (floored at
    :data:`D_FLOOR_N`, so a lifted wheel gives finite terms) with the car's
    ``ellipse_load_sensitivity``: 1 (the default) the tyre's peak force ``mu_eff(Fz) Fz``, 0 the
    load-insensitive ``mu_eff(0) Fz`` of TUM's optimiser (``tum_racecar()``: its ellipse is
    ``mu Fz`` while its Magic Formula peaks at ``mu Fz (1 - 0.1 Fz / 3000)``).
    """
    if load_transfer not in LOAD_TRANSFER_MODES:
        raise ValueError(f"load_transfer must be one of {LOAD_TRANSFER_MODES}, got {load_transfer!r}")
    forces, fixed_point = car_ocp_forces(), car_ocp_diagnostics()
    z = ca.SX.sym("z", 5)
    u = ca.SX.sym("u", 3)
    a_lt = ca.SX.sym("a_lt", 2)
    kappa = ca.SX.sym("kappa")
    pv, p = CarParams.symbolic("p")
    x6 = body_state(z)
    if load_transfer == "exact":
        out = forces(x=x6, u=u, a_lt=a_lt, p=pv)
    else:
        out = fixed_point(x=x6, u=u, p=pv)
    xdot, Fz, Fx, Fy = out["xdot"], out["Fz"], out["Fx"], out["Fy"]
    vx, vy, r, n, xi = z[0], z[1], z[2], z[3], z[4]
    sf = time_per_distance(n, xi, vx, vy, kappa)
    dz = ca.vertcat(sf * xdot[3], sf * xdot[4], sf * xdot[5],
                    sf * (vx * ca.sin(xi) + vy * ca.cos(xi)),
                    sf * r - kappa)
    D = ca.fmax(ellipse_radius(Fz, p.mu, p.k_load, p.Fz0, p.ellipse_load_sensitivity), D_FLOOR_N)
    grip2 = (Fx * Fx + Fy * Fy) / (D * D)
    fx = Fx / D
    fy = Fy / D
    headroom = smooth_headroom_fraction(fy, HEADROOM_EPS)
    a_loads = a_lt if load_transfer == "exact" else ca.vertcat(out["ax"], out["ay"])
    free = free_wheel_loads(a_loads[0], a_loads[1], out["downforce"], p)
    lift = ca.vertcat(*free) / (0.25 * p.m * p.g)
    power = u[1] / power_limited_force(vx, p)
    return ca.Function("lap_model", [z, u, a_lt, kappa, pv],
                       [dz, sf, grip2, fx, headroom, out["alpha"], out["lt_residual"],
                        ca.vertcat(out["ax"], out["ay"]), lift, power],
                       ["z", "u", "a_lt", "kappa", "p"],
                       ["dz_ds", "dt_ds", "grip2", "fx", "headroom", "alpha", "lt_residual", "a", "lift", "power"],
                       {"cse": True})


def ellipse_share(fx, headroom):
    """The share of a wheel's longitudinal headroom in use, ``fx / max(headroom, HEADROOM_FLOOR)``
    (-): the friction ellipse ``|fx| <= headroom`` as one row in ``[-1, 1]`` instead of two
    one-sided rows (half the ellipse's inequalities, and slacks, in IPOPT's KKT system; the same
    feasible set but for :data:`HEADROOM_FLOOR`), for cars whose headroom stays positive
    (``LapStructure.one_ellipse_row``). ``fx`` and ``headroom`` are :func:`lap_model`'s outputs of
    the same names."""
    return fx / ca.fmax(headroom, HEADROOM_FLOOR)


def peak_slip_angles(car: CarParams) -> np.ndarray:
    """Slip angle (rad) of the Magic Formula's peak, front and rear axle: the lap-time problem keeps
    the tyres at or below it (``|alpha| <= alpha_peak``), so the lateral force rises with slip over
    the whole admissible range; beyond the peak the friction-ellipse model would hand out
    longitudinal headroom while the lateral force barely drops (a drifting lap that the model, not
    the tyre, allows). ``ValueError`` naming the axle for a curve without a peak."""
    out = []
    for axle, (B, C, E) in (("front", (car.B_f, car.C_f, car.E_f)), ("rear", (car.B_r, car.C_r, car.E_r))):
        try:
            out.append(peak_slip_angle(B, C, E))
        except ValueError as exc:
            raise ValueError(f"the {axle} tyre's {exc}; the lap-time problem keeps the tyres at or "
                             f"below their peak (slip_limit), so it needs a curve with a peak") from None
    return np.array(out)


@dataclass(frozen=True)
class LapStructure:
    """The structural choices of the lap-time NLP: which constraint rows exist.

    Everything else is a number that the NLP takes as a parameter or a bound, so two problems of
    the same structure share one interval Function (and one compiled library) whatever their
    values. A limit that is infinite has no row (no inequality in the KKT system, which costs MUMPS
    time); its sensitivity is zero.

    Parameters
    ----------
    load_transfer : ``"exact"`` or ``"fixed_point"`` (see :class:`LapProblem`).
    slip_limit : peak-slip rows ``|alpha| <= alpha_peak`` for every wheel.
    front_fx : the front wheels carry a longitudinal force (front drive, front brakes or rolling
        resistance), so they have friction-ellipse rows; without it the Magic Formula alone keeps
        their ``|Fy| <= D``.
    power_limit : a row ``F_drive / power_limited_force(vx) <= 1`` at every collocation point
        (``P_max`` finite).
    rate_limits : which of the ``delta``, ``F_drive``, ``F_brake`` rate limits are finite (one row
        each per interval).
    one_ellipse_row : each friction ellipse as one row, :func:`ellipse_share` in ``[-1, 1]``,
        where the ellipse's radius exceeds the tyre's peak force at every load
        (``ellipse_load_sensitivity < 1`` and ``k_load > 0``), so that the headroom stays away
        from 0 (above 0.06 for tum-racecar, whose wheel-lift rows keep ``Fz >= 59 N``); else as
        the two rows ``fx -+ headroom``: at the peak the headroom vanishes, and the share's slope
        would reach ``1 / HEADROOM_FLOOR`` (the seed car's default-circuit lap at 8 m took 1,195
        iterations with one row).
    """

    load_transfer: str = "exact"
    slip_limit: bool = True
    front_fx: bool = False
    power_limit: bool = False
    rate_limits: tuple = (False, False, False)
    one_ellipse_row: bool = False

    @classmethod
    def of(cls, car: CarParams, load_transfer: str = "exact", slip_limit: bool = True) -> "LapStructure":
        """The structure of the lap-time problem of ``car``."""
        return cls(load_transfer=load_transfer, slip_limit=bool(slip_limit),
                   front_fx=bool(car.drive_split_f > 0 or car.brake_split_f > 0 or car.c_roll > 0),
                   power_limit=bool(np.isfinite(car.P_max)),
                   rate_limits=tuple(bool(np.isfinite(r)) for r in
                                     (car.delta_rate_max, car.F_drive_rate_max, car.F_brake_rate_max)),
                   one_ellipse_row=bool(car.ellipse_load_sensitivity < 1 and car.k_load > 0))


@dataclass(frozen=True, eq=False)
class LapProblem:
    """The minimum-lap-time problem on ``track`` for ``car`` (no transcription choices here).

    Parameters
    ----------
    track : the closed track (or a circuit's name). car : the car's parameters.
    load_transfer : ``"exact"`` (algebraic accelerations, the exact load-transfer equation as a
        constraint) or ``"fixed_point"`` (the explicit model's fixed point).
    slip_limit : keep every tyre at or below its peak slip angle (see :meth:`peak_slip_angles`).
    """

    track: Track
    car: CarParams
    load_transfer: str = "exact"
    slip_limit: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "track", as_track(self.track))
        if not isinstance(self.car, CarParams):
            raise TypeError(f"car must be a CarParams, got {type(self.car).__name__}")
        if self.load_transfer not in LOAD_TRANSFER_MODES:
            raise ValueError(f"load_transfer must be one of {LOAD_TRANSFER_MODES}, got {self.load_transfer!r}")
        validate_track(self.track, min_width_m=self.car.width)
        if self.slip_limit:
            self.peak_slip_angles()

    @property
    def structure(self) -> LapStructure:
        """Which constraint rows the problem has (:class:`LapStructure`)."""
        return LapStructure.of(self.car, self.load_transfer, self.slip_limit)

    def n_bounds(self, s) -> tuple[np.ndarray, np.ndarray]:
        """Track limits on the lateral offset at arc lengths ``s``: the car's centre stays half its
        ``width`` inside each edge. Returns ``(n_min, n_max)`` in m."""
        d = self.track.at(s)
        half = 0.5 * self.car.width
        return -(d["w_right"] - half), d["w_left"] - half

    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on ``[vx, vy, r, n, xi]`` except the track limits (``n`` is unbounded here)."""
        c = self.car
        return (np.array([c.v_min, -np.inf, -np.inf, -np.inf, -np.pi / 2]),
                np.array([c.v_max, np.inf, np.inf, np.inf, np.pi / 2]))

    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on ``[delta, F_drive, F_brake]`` (infinite force limits stay infinite)."""
        c = self.car
        return np.array([-c.delta_max, 0.0, 0.0]), np.array([c.delta_max, c.F_drive_max, c.F_brake_max])

    def peak_slip_angles(self) -> np.ndarray:
        """:func:`peak_slip_angles` of the problem's car."""
        return peak_slip_angles(self.car)

    def rate_limits(self) -> np.ndarray:
        """``[delta_rate_max, F_drive_rate_max, F_brake_rate_max]`` (rad/s, N/s, N/s; inf = none)."""
        c = self.car
        return np.array([c.delta_rate_max, c.F_drive_rate_max, c.F_brake_rate_max])
