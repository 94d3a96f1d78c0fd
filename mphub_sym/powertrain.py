"""The actuator and powertrain layer: the driver's pedals and handbrake to wheel forces.

One layer for every consumer of the car (``car_step`` and everything generated from it, the
handling analysis, the lap-time problem). Pure functions of CasADi symbols or floats. Wheels are
ordered ``[FL, FR, RL, RR]``.

* ``thr > 0`` is the accelerator: a share of the drive force the powertrain gives at this speed,
  :func:`drive_force_limit` ``min(F_drive_max, P_max / v)`` (none above ``v_max``: the rev
  limiter), split by ``drive_split_f``.
* ``thr < 0`` is the brake pedal: a share of ``F_brake_max``, split by ``brake_split_f``. (The
  split is a smooth function of the net pedal force, :func:`front_share`, the same in the
  lap-time problem, whose drive and brake forces act through their net.) It pushes
  backwards (towards -x) whichever way the car rolls, as the seed application's throttle does
  (the demo's driver layer turns the brake key into the sign that opposes the motion).
* An unlimited powertrain or brake (``P_max = F_drive_max = inf``, ``F_brake_max = inf``) has no
  force of its own to take a share of: its pedal is a share of each driven (braked) wheel's
  friction-ellipse headroom, the seed application's throttle.
* Each wheel's pedal force is limited to its tyre's headroom on the friction ellipse
  (:func:`mphub_sym.tyre.friction_headroom`); rolling resistance :func:`rolling_resistance` acts
  on every wheel; the handbrake locks the rear wheels (a sliding force ``hb R`` against the
  motion, and ``hb_lat_loss`` of their lateral force lost). Last, every wheel's force is kept on
  or inside its friction ellipse (:func:`friction_limit`), so no resultant exceeds the ellipse's
  radius ``R`` for any input.

With the seed car's parameters (unlimited force and power, rear-wheel drive and brakes, no rolling
resistance) this is the seed application's layer: the pedal is a share of the rear tyres'
headroom, and the friction limit only acts where the handbrake's sliding force and the pedal's
force together would leave the ellipse.
"""
from __future__ import annotations

import casadi as ca

from .tyre import friction_headroom

__all__ = ["UNLIMITED_N", "UNLIMITED_W", "SPLIT_BLEND_N", "axle_shares", "front_share", "pedal_split",
           "power_limited_force", "drive_force_limit", "rolling_resistance", "pedal_requests",
           "pedal_forces", "friction_limit", "actuator_forces", "requested_forces", "pedals_of_forces"]

UNLIMITED_N = 1e12
"""A force (N) no tyre reaches: a powertrain or brake limit at or above it is unlimited (``inf``
in a car file). Capping at it keeps every product finite (an unlimited force times a zero share is
0, not NaN) in every engine (SX, C, JavaScript)."""


def axle_shares(front_share):
    """Each wheel's share ``[f/2, f/2, (1-f)/2, (1-f)/2]`` of a force split ``front_share`` to the
    front axle and evenly between the wheels of an axle."""
    return [0.5 * front_share, 0.5 * front_share, 0.5 * (1 - front_share), 0.5 * (1 - front_share)]


UNLIMITED_W = 1e15
"""A power (W) no car reaches: an infinite ``P_max`` is capped at it before dividing by the speed,
so that no derivative multiplies an infinity by 0."""


def power_limited_force(vx, p):
    """The drive force (N) at which the wheels deliver ``P_max`` at forward speed ``vx`` (m/s):
    ``P_max / max(|vx|, vx_min_slip)`` (``P_max`` capped at :data:`UNLIMITED_W`)."""
    return ca.fmin(p.P_max, UNLIMITED_W) / ca.fmax(ca.fabs(vx), p.vx_min_slip)


def drive_force_limit(vx, p):
    """The total drive force (N) the powertrain gives at forward speed ``vx`` (m/s):
    ``min(F_drive_max, power_limited_force(vx))``, 0 above ``v_max`` (the rev limiter), capped at
    :data:`UNLIMITED_N`. The lap-time problem's force bound and power row are its two terms (its
    speeds lie in ``[v_min, v_max]``)."""
    force = ca.fmin(ca.fmin(p.F_drive_max, power_limited_force(vx, p)), UNLIMITED_N)
    return ca.if_else(vx <= p.v_max, force, 0)


def rolling_resistance(Fz, vx, p):
    """Rolling resistance (N) of a wheel with load ``Fz``: ``c_roll Fz`` against the motion, faded
    linearly to 0 below ``vx_min_slip`` (no force at standstill)."""
    return p.c_roll * Fz * ca.fmin(ca.fmax(vx / p.vx_min_slip, -1), 1)


SPLIT_BLEND_N = 700.0
"""Net pedal force (N) over which the front share passes from the brake split to the drive split
(:func:`front_share`): the share is within 1 % of the drive (brake) split's beyond +-1.9 kN,
about 0.15 g of braking for a 1.2 t car. Narrower blends cost the lap-time problem iterations
(docs/model.md has the measurements)."""


def front_share(F_net, p):
    """The front axle's share of a net pedal force ``F_net`` (N, > 0 drives, < 0 brakes):
    ``drive_split_f`` when driving, ``brake_split_f`` when braking, blended smoothly through 0,
    ``((d + b) + (d - b) tanh(F_net / SPLIT_BLEND_N)) / 2``. A function of the net force alone, so
    that the lap-time problem's drive and brake forces, and the one pedal that asks for their net,
    give the same wheel forces."""
    d, b = p.drive_split_f, p.brake_split_f
    return 0.5 * ((d + b) + (d - b) * ca.tanh(F_net / SPLIT_BLEND_N))


def pedal_split(F_net, p):
    """Per-wheel shares of a net pedal force ``F_net`` (N): ``F_net`` times :func:`axle_shares` of
    :func:`front_share`."""
    return [F_net * share for share in axle_shares(front_share(F_net, p))]


def _headroom_pedal(pedal, total, shares, H):
    """Per-wheel force of the pedal share ``pedal`` of an unlimited ``total`` (N): the pedal times
    the headroom ``H`` of each wheel with a share (the seed application's throttle); 0 where the
    total is limited."""
    unlimited = total >= UNLIMITED_N
    return [ca.if_else(unlimited, ca.if_else(shares[i] > 0, pedal * H[i], 0), 0) for i in range(4)]


def pedal_requests(thr, vx, H, p):
    """Per-wheel ``(drive, brake)`` requests (N, drive >= 0 >= brake) of the pedal ``thr`` in
    [-1, 1] before the tyre limit, given each wheel's headroom ``H`` (N).

    A limited powertrain or brake gives the net force ``thr min(F_drive_max, P_max / v)`` or
    ``thr F_brake_max``, split by :func:`pedal_split`; an unlimited one a share of the headroom of
    each wheel its split drives or brakes."""
    thr = ca.fmin(ca.fmax(thr, -1), 1)
    on, off = ca.fmax(thr, 0), ca.fmin(thr, 0)
    drive_total, brake_total = drive_force_limit(vx, p), ca.fmin(p.F_brake_max, UNLIMITED_N)
    net = (ca.if_else(drive_total < UNLIMITED_N, on * drive_total, 0)
           + ca.if_else(brake_total < UNLIMITED_N, off * brake_total, 0))
    limited = pedal_split(net, p)
    drive = _headroom_pedal(on, drive_total, axle_shares(p.drive_split_f), H)
    brake = _headroom_pedal(off, brake_total, axle_shares(p.brake_split_f), H)
    return ([ca.fmax(limited[i], 0) + drive[i] for i in range(4)],
            [ca.fmin(limited[i], 0) + brake[i] for i in range(4)])


def pedal_forces(thr, vx, H, p, resistance=(0, 0, 0, 0)):
    """Per-wheel longitudinal force (N) of the pedal ``thr`` in [-1, 1] (clipped), each limited so
    that with the wheel's rolling resistance ``resistance`` (N, subtracted afterwards) it stays
    within its headroom ``H``: ``min(drive, H + resistance) + max(brake, resistance - H)`` of the
    requests of :func:`pedal_requests`."""
    drive, brake = pedal_requests(thr, vx, H, p)
    return [ca.fmin(drive[i], H[i] + resistance[i]) + ca.fmax(brake[i], resistance[i] - H[i])
            for i in range(4)]


def friction_limit(Fx, Fy, R):
    """``(Fx, Fy)`` of a wheel scaled onto its friction ellipse of radius ``R`` (N) where the
    resultant exceeds it, unchanged (bit for bit) where it does not."""
    F2 = Fx * Fx + Fy * Fy
    # the branch taken only where F2 > R^2 > 0 or R = 0 < F2: no derivative of sqrt at 0
    scale = ca.if_else(F2 > R * R, R / ca.sqrt(F2), 1)
    return Fx * scale, Fy * scale


def actuator_forces(utilisation, D, R, Fz, vx, thr, hb, p):
    """Wheel forces ``(Fx, Fy)`` (N, four each) under the pedal ``thr`` and the handbrake ``hb``.

    Parameters
    ----------
    utilisation : each wheel's pure lateral Magic Formula force per unit peak force ``Fy / D``.
    D : the tyres' peak forces (N). R : their friction ellipses' radii (N,
        :func:`mphub_sym.tyre.ellipse_radius`; ``R = D`` for a fully load-sensitive ellipse).
    Fz : wheel loads (N). vx : forward speed (m/s). thr : pedal in [-1, 1]. hb : handbrake in
        [0, 1] (both clipped). p : car parameters.

    ``Fy = D utilisation``, times ``1 - hb_lat_loss hb`` on the rear wheels. Each wheel's headroom
    is ``R h(Fy / R)`` (:func:`mphub_sym.tyre.friction_headroom`, written ``R h(u D / R)``);
    ``Fx`` is the pedal force (:func:`pedal_forces`, which keeps it with the rolling resistance
    within the headroom), times ``1 - hb`` minus the handbrake's sliding force ``sign(vx) hb R`` on
    the rear wheels, minus :func:`rolling_resistance`; then :func:`friction_limit` keeps the
    resultant within ``R``.
    """
    hb = ca.fmin(ca.fmax(hb, 0), 1)
    lat_keep = 1 - p.hb_lat_loss * hb
    s = [utilisation[0], utilisation[1], utilisation[2] * lat_keep, utilisation[3] * lat_keep]
    Fy = [D[i] * s[i] for i in range(4)]
    H = [friction_headroom(s[i] * (D[i] / ca.fmax(R[i], 1e-12)), R[i]) for i in range(4)]
    resistance = [rolling_resistance(Fz[i], vx, p) for i in range(4)]
    P = pedal_forces(thr, vx, H, p, resistance)
    Fx = [P[0], P[1]] + [(1 - hb) * P[i] - ca.sign(vx) * hb * R[i] for i in (2, 3)]
    Fx = [Fx[i] - resistance[i] for i in range(4)]
    limited = [friction_limit(Fx[i], Fy[i], R[i]) for i in range(4)]
    return [f[0] for f in limited], [f[1] for f in limited]


def requested_forces(F_drive, F_brake, Fz, vx, p):
    """The lap-time problem's wheel forces: per-wheel ``Fx`` (N) of the net force
    ``F_drive - F_brake`` (drive and brake forces >= 0) split by :func:`pedal_split`, minus
    :func:`rolling_resistance`. Its friction ellipse, force bounds and power row keep them where
    :func:`actuator_forces` gives the same forces for the pedal :func:`pedals_of_forces`."""
    return [f - rolling_resistance(Fz[i], vx, p) for i, f in enumerate(pedal_split(F_drive - F_brake, p))]


def pedals_of_forces(F_drive, F_brake, vx, p):
    """The pedal ``thr`` that asks for the net force ``F = F_drive - F_brake`` (N):
    ``F / drive_force_limit(vx)`` where it drives, ``F / F_brake_max`` where it brakes. For a car
    whose powertrain and brakes are limited: an
    unlimited one asks a share of the tyres' headroom instead, which depends on the state (there
    the result is 0)."""
    drive = drive_force_limit(vx, p)
    brake = ca.fmin(p.F_brake_max, UNLIMITED_N)
    net = F_drive - F_brake
    on = ca.if_else(drive < UNLIMITED_N, ca.fmax(net, 0) / ca.fmax(drive, 1e-12), 0)
    off = ca.if_else(brake < UNLIMITED_N, ca.fmin(net, 0) / brake, 0)
    return on + off
