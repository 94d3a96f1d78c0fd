"""Checks of a solved lap against the model the demo runs.

* :func:`interval_defects`: integrate the registry's car in the s-domain (explicit fixed-point
  load transfer, RK4 at a fine step) from each node with that interval's optimal controls, and
  compare with the next node.
* :func:`time_domain_defects`: the same from an independent model path: the registry's
  time-domain ``car_ocp_rhs`` in global coordinates over each interval's time (neither
  :func:`~ocp.solver.problem.lap_model` nor ``time_per_distance``), against the next node's position,
  heading and velocities.
* :func:`geometric_lap_time`: the line's length over its speed, from its positions alone.
* :func:`limit_report`: every limit of the car and the track on the solution, including the
  track edges between collocation points (the collocation polynomial, densely).
* :func:`resimulate`: drive a whole lap with the 250 Hz RK4 stepper and a tracking controller fed
  by the optimal controls (feed-forward) plus feedback on the lateral offset, relative heading and
  speed; report the lap time and how far the car strays from the line.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mphub_sym import car_diagnostics, car_step
from mphub_sym.arguments import real_number, whole_number
from mphub_sym.registry import car_ocp_diagnostics, car_ocp_forces, car_ocp_rhs, car_ocp_step
from mphub_sym.tyre import ellipse_radius
from mphub_sym.integrate import DT, rk4
from mphub_sym.params import CarParams

from .problem import STATE_NAMES, lap_model

__all__ = ["interval_defects", "time_domain_defects", "geometric_lap_time", "limit_report", "resimulate",
           "Resimulation", "demo_rear_headroom", "projection_window",
           "PROJECTION_SPEED_MARGIN", "MAX_SUBSTEPS", "RESIM_GAINS", "MAX_FACTOR_RANGE"]

MAX_SUBSTEPS = 256
"""Most RK4 steps per interval of :func:`interval_defects` and :func:`time_domain_defects` (the
default 16 already resolves an 8 m interval to round-off; the expression grows with each step)."""


def _solved_lap(result, what: str):
    """``result`` if it has what a check reads (``car``, ``racing_line``, ``track``), else
    ``TypeError`` naming ``what``."""
    if not all(hasattr(result, name) for name in ("car", "racing_line", "track")):
        raise TypeError(f"{what} checks a solved lap: a LapResult (ocp.solve_lap), got {type(result).__name__}")
    return result


def _substeps(substeps) -> int:
    return whole_number(substeps, "substeps (RK4 steps per interval)", 1, MAX_SUBSTEPS)


def interval_defects(result, substeps: int = 16) -> dict:
    """Largest mismatch between each node and the integration of the previous interval.

    Integrates ``dz/ds`` of :func:`~ocp.solver.problem.lap_model` (fixed-point load transfer, the
    explicit model) with classical RK4 over ``substeps`` steps per interval, with the interval's
    mean curvature (as in the transcription), controls held. Returns ``{"max": {state: value}, "argmax_s_m":
    {state: s}, "relative": largest defect / (range of that state over the lap)}``. ``substeps`` is
    a whole number from 1 to :data:`MAX_SUBSTEPS`.
    """
    m = _substeps(substeps)
    line, tr = _solved_lap(result, "interval_defects").racing_line, result.track
    N = line.s_m.size
    h = tr.length / N
    model = lap_model("fixed_point")
    z = ca.SX.sym("z", 5)
    u = ca.SX.sym("u", 3)
    kap = ca.SX.sym("kap", 2 * m + 1)
    p = ca.SX.sym("p", CarParams.size())
    ds = h / m

    def f(s, zz):
        idx = int(round(s / (ds / 2)))
        return model(zz, u, ca.DM.zeros(2), kap[idx], p)[0]

    zi = z
    for i in range(m):
        zi = rk4(f, i * ds, zi, ds)
    F = ca.Function("interval_flow", [z, u, kap, p], [zi]).map(N)
    Z = np.vstack([line.vx_mps, line.vy_mps, line.r_radps, line.n_m, line.xi_rad])
    U = np.vstack([line.delta_rad, line.F_drive_N, line.F_brake_N])
    # the curvature the transcription used: the mean over each interval
    K = np.tile(tr.interval_curvature(line.s_m, h)[None, :], (2 * m + 1, 1))
    Zend = np.array(F(Z, U, K, np.tile(result.car.vector()[:, None], (1, N))))
    defect = np.abs(Zend - np.roll(Z, -1, axis=1))
    span = np.maximum(np.ptp(Z, axis=1), 1e-9)
    k = defect.argmax(axis=1)
    return {"max": {nm: float(defect[i].max()) for i, nm in enumerate(STATE_NAMES)},
            "argmax_s_m": {nm: float(line.s_m[k[i]]) for i, nm in enumerate(STATE_NAMES)},
            "relative": float((defect / span[:, None]).max())}


def _global_states(result) -> np.ndarray:
    """``(6, N)`` registry states ``[X, Y, psi, vx, vy, r]`` of the line's nodes."""
    line = result.racing_line
    return np.vstack([line.x_m, line.y_m, line.psi_rad, line.vx_mps, line.vy_mps, line.r_radps])


def time_domain_defects(result, substeps: int = 16) -> dict:
    """Mismatch between each node and the registry's time-domain car driven from the previous one.

    From each node's global state (position from the track and ``n``, heading ``psi + xi``,
    velocities) the registry's ``car_ocp_rhs`` (lap-time inputs, fixed-point load transfer, time
    as independent variable) is integrated with RK4 in ``substeps`` steps over the interval's time
    ``dt_k`` with the interval's controls, and compared with the next node. This path shares the
    body model with the transcription but none of its s-domain relations (``lap_model``,
    ``time_per_distance``, the curvilinear kinematics, the time quadrature), so an error there
    shows as a position or heading defect.

    Returns ``{"position_max_m", "position_rms_m", "along_max_m", "across_max_m", "psi_max_rad",
    "vx_max_mps", "vy_max_mps", "r_max_radps", "argmax_s_m"}`` (``along``/``across``: the position
    defect split along and across the car's heading at the next node).
    """
    m = _substeps(substeps)
    line = _solved_lap(result, "time_domain_defects").racing_line
    N = line.s_m.size
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 3)
    p = ca.SX.sym("p", CarParams.size())
    T = ca.SX.sym("T")
    rhs = car_ocp_rhs()
    xe = x
    for _ in range(m):
        xe = rk4(lambda t, z: rhs(z, u, p), 0, xe, T / m)
    flow = ca.Function("time_flow", [x, u, p, T], [xe]).map(N)
    X = _global_states(result)
    U = np.vstack([line.delta_rad, line.F_drive_N, line.F_brake_N])
    Xe = np.array(flow(X, U, np.tile(result.car.vector()[:, None], (1, N)), result.nlp.dt[None, :]))
    Xn = np.roll(X, -1, axis=1)
    d = Xe - Xn
    d[2] = np.mod(d[2] + np.pi, 2 * np.pi) - np.pi
    pos = np.hypot(d[0], d[1])
    c, s = np.cos(Xn[2]), np.sin(Xn[2])
    along, across = d[0] * c + d[1] * s, -d[0] * s + d[1] * c
    return {"position_max_m": float(pos.max()), "position_rms_m": float(np.sqrt(np.mean(pos ** 2))),
            "along_max_m": float(np.abs(along).max()), "across_max_m": float(np.abs(across).max()),
            "psi_max_rad": float(np.abs(d[2]).max()), "vx_max_mps": float(np.abs(d[3]).max()),
            "vy_max_mps": float(np.abs(d[4]).max()), "r_max_radps": float(np.abs(d[5]).max()),
            "argmax_s_m": float(line.s_m[int(pos.argmax())])}


def geometric_lap_time(line) -> float:
    """The lap time of a racing line from its positions and speeds alone (s): the sum over the
    closed polygon of the nodes of ``arc / mean speed``, each chord ``c`` lengthened to the arc
    ``c (1 + (c kappa)^2 / 24)`` of the line's curvature ``kappa`` (mean of the two nodes), with
    the speed ``sqrt(vx^2 + vy^2)`` averaged over the two nodes. It does not use the
    transcription's ``dt/ds``; at 8 m it matches the solved lap to about 1e-4."""
    x, y = np.append(line.x_m, line.x_m[0]), np.append(line.y_m, line.y_m[0])
    v = np.hypot(line.vx_mps, line.vy_mps)
    v = np.append(v, v[0])
    k = np.append(line.kappa_radpm, line.kappa_radpm[0])
    chord = np.hypot(np.diff(x), np.diff(y))
    arc = chord * (1 + (chord * 0.5 * (k[:-1] + k[1:])) ** 2 / 24)
    return float(np.sum(arc / (0.5 * (v[:-1] + v[1:]))))


def _collocation_states(result) -> tuple[np.ndarray, np.ndarray]:
    """States at every collocation point ``tau_1..tau_d`` of every interval, ``(5, N, d)``, and
    the points' arc lengths ``(N, d)``."""
    sol = result.nlp
    zn = np.roll(sol.z, -1, axis=1)
    Z = np.concatenate([sol.zc, zn[:, :, None]], axis=2)
    S = sol.s[:, None] + sol.tau[None, 1:] * sol.h
    return Z, S


def limit_report(result, samples: int = 8) -> dict:
    """Every limit on a solved lap, as the largest ratio of use to limit (1 = on the limit).

    ``power`` ``F_drive vx / P_max`` at every collocation point (the interval's force, the point's
    speed); ``F_drive``, ``F_brake`` over their limits; ``delta`` over ``delta_max``; the rates
    ``|u_k+1 - u_k| / (rate dt_k)`` of steering, drive and brake force; ``v_max`` ``vx / v_max``
    and ``v_min`` ``v_min / vx``; ``ellipse`` the largest ``sqrt(Fx^2 + Fy^2) / D`` of any wheel at
    any collocation point, from the registry's ``car_ocp_forces`` with the solution's load-transfer
    accelerations and ``D = ellipse_radius`` (the problem allows ``1 + 1e-4``: the headroom's
    smoothing); ``cos_min`` the smallest ``cos(xi + beta)`` (compare :data:`~ocp.solver.problem.COS_FLOOR`).
    An infinite limit gives 0.

    ``edge_margin_m``: the smallest distance between the car's side (half its ``width`` from its
    centre) and a track edge, evaluating the collocation polynomial of ``n`` at ``samples`` points
    per interval (the track limits are imposed at the collocation points only), negative if the
    car crosses an edge; ``edge_margin_s_m`` where.
    """
    car, tr, sol = result.car, result.track, result.nlp
    Z, S = _collocation_states(result)
    N, d = S.shape
    u = sol.u
    F_drive, F_brake = u[1][:, None], u[2][:, None]
    vx = Z[0]
    ratio = lambda use, lim: float(np.max(use) / lim) if np.isfinite(lim) else 0.0
    out = {"power": ratio(F_drive * vx, car.P_max),
           "F_drive": ratio(u[1], car.F_drive_max), "F_brake": ratio(u[2], car.F_brake_max),
           "delta": ratio(np.abs(u[0]), car.delta_max),
           "v_max": float(max(vx.max(), sol.z[0].max()) / car.v_max),
           "v_min": float(car.v_min / min(vx.min(), sol.z[0].min()))}
    du = np.abs(np.roll(u, -1, axis=1) - u)
    for i, (name, lim) in enumerate((("delta_rate", car.delta_rate_max), ("F_drive_rate", car.F_drive_rate_max),
                                     ("F_brake_rate", car.F_brake_rate_max))):
        out[name] = float(np.max(du[i] / (lim * sol.dt))) if np.isfinite(lim) else 0.0
    beta = np.arctan2(Z[1], Z[0])
    out["cos_min"] = float(np.cos(Z[4] + beta).min())
    # friction ellipse from the registry's forces (not lap_model's normalised terms)
    x6 = np.vstack([np.zeros((3, N * d)), Z[0:3].reshape(3, -1)])
    U = np.repeat(u, d, axis=1)
    P = np.tile(car.vector()[:, None], (1, N * d))
    if sol.a_lt is None:   # fixed-point load transfer
        f = car_ocp_diagnostics().map(N * d)(x=x6, u=U, p=P)
    else:
        f = car_ocp_forces().map(N * d)(x=x6, u=U, a_lt=sol.a_lt.reshape(2, -1), p=P)
    Fz, Fx, Fy = (np.array(f[k]) for k in ("Fz", "Fx", "Fy"))
    D = np.array(ellipse_radius(ca.DM(Fz), car.mu, car.k_load, car.Fz0, car.ellipse_load_sensitivity))
    out["ellipse"] = float(np.max(np.hypot(Fx, Fy) / np.maximum(D, 1e-9)))
    # track edges along the collocation polynomial of n
    tau = sol.tau
    pts_n = np.concatenate([sol.z[3][:, None], Z[3]], axis=1)     # (N, d + 1): n at tau_0..tau_d
    t = np.linspace(0, 1, samples + 1)
    basis = np.array([[np.prod([(ti - tau[m]) / (tau[r] - tau[m]) for m in range(d + 1) if m != r])
                       for r in range(d + 1)] for ti in t])     # (samples + 1, d + 1)
    n_dense = pts_n @ basis.T                                     # (N, samples + 1)
    s_dense = sol.s[:, None] + t[None, :] * sol.h
    e = tr.at(np.mod(s_dense.ravel(), tr.length))
    nd = n_dense.ravel()
    margin = np.minimum(e["w_left"] - nd, e["w_right"] + nd) - 0.5 * car.width
    k = int(np.argmin(margin))
    out["edge_margin_m"] = float(margin[k])
    out["edge_margin_s_m"] = float(np.mod(s_dense.ravel()[k], tr.length))
    return out


def demo_rear_headroom() -> ca.Function:
    """``(x, u, p) -> H``: the rear tyres' total friction-ellipse headroom (N) under the demo
    inputs, from the registry's diagnostics (``headroom``); the demo's ``thr`` is the fraction of
    it that the rear wheels push with."""
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 3)
    pv = ca.SX.sym("p", CarParams.size())
    headroom = car_diagnostics()(x=x, u=u, p=pv)["headroom"]
    H = headroom[2] + headroom[3]
    return ca.Function("demo_rear_headroom", [x, u, pv], [H], ["x", "u", "p"], ["H"])


def _tracking_step() -> ca.Function:
    """``(x, delta, F, thr_prev, p) -> (x_next, thr)``: the demo's ``thr`` for a rear force ``F``
    (N) from the headroom at the previous throttle, then one ``car_step``; one call per step."""
    x = ca.SX.sym("x", 6)
    delta, F, thr_prev = ca.SX.sym("delta"), ca.SX.sym("F"), ca.SX.sym("thr_prev")
    pv = ca.SX.sym("p", CarParams.size())
    H = demo_rear_headroom()(x, ca.vertcat(delta, thr_prev, 0), pv)
    thr = ca.fmin(1, ca.fmax(-1, F / ca.fmax(H, 1.0)))
    xn = car_step(DT)(x, ca.vertcat(delta, thr, 0), pv)
    return ca.Function("tracking_step", [x, delta, F, thr_prev, pv], [xn, thr])


@dataclass(frozen=True)
class Resimulation:
    """Outcome of :func:`resimulate`: ``lap_time_s`` of the simulated lap (None if it did not
    finish), ``max_offset_error_m`` the largest ``|n - n_ref|``, ``min_edge_margin_m`` the
    smallest distance from the car's centre to a track edge minus half the car's width (negative:
    the car left the track limits), ``t``, ``s``, ``n``, ``vx`` the trace at 250 Hz."""

    lap_time_s: float | None
    max_offset_error_m: float
    min_edge_margin_m: float
    t: np.ndarray
    s: np.ndarray
    n: np.ndarray
    vx: np.ndarray


def _ocp_tracking_step() -> ca.Function:
    """``(x, delta, F, thr_prev, p) -> (x_next, 0)``: the lap-time layer's step (registry
    ``car_ocp_step``) with a net longitudinal command ``F`` split into drive (``F > 0``, capped by
    ``F_drive_max`` and ``P_max / vx``) or brake force (capped by ``F_brake_max``)."""
    x = ca.SX.sym("x", 6)
    delta, F, thr_prev = ca.SX.sym("delta"), ca.SX.sym("F"), ca.SX.sym("thr_prev")
    pv, p = CarParams.symbolic("p")
    drive = ca.fmin(ca.fmin(ca.fmax(F, 0), p.F_drive_max), p.P_max / ca.fmax(x[3], 1.0))
    brake = ca.fmin(ca.fmax(-F, 0), p.F_brake_max)
    xn = car_ocp_step(DT)(x, ca.vertcat(delta, drive, brake), pv)
    return ca.Function("ocp_tracking_step", [x, delta, F, thr_prev, pv], [xn, 0 * thr_prev])


PROJECTION_SPEED_MARGIN = 2.0
"""How many times faster than the optimal line the resimulated car may move along the centre
line before :func:`resimulate`'s projection could lose it (:func:`projection_window`). The
tracking controller holds the car within a few per cent of the line's speed; the margin also
covers the car straying from the line."""


def projection_window(track, line, dt: float = DT) -> np.ndarray:
    """Offsets, in centre-line samples, around the previous projection that :func:`resimulate`
    searches for the car's nearest centre-line sample in the next step.

    Along the centre line the car moves at ``ds/dt = v cos(xi + beta) / (1 - n kappa)``; on the
    optimal line that is at most ``v / (1 - n kappa)`` (``kappa`` the centre line's curvature at
    the node: faster on the inside of a corner). In one step ``dt`` the car passes at most
    :data:`PROJECTION_SPEED_MARGIN` times that, in samples of the finest spacing, rounded up;
    one more sample either way holds the rounding to the nearest sample (the projection moves
    back by at most that). A window that covers one step and no more cannot jump to another
    part of the track that passes close by.

    Parameters
    ----------
    track : ocp.track.Track
        The track (its samples ``s``, curvature at the nodes).
    line : ocp.racing_line.RacingLine
        The optimal line: ``s_m``, speeds and lateral offset ``n_m``.
    dt : float
        The step in s (default the stepper's 250 Hz).

    Returns
    -------
    ndarray of int
        ``-reach .. reach``.
    """
    kappa = track.at(line.s_m)["curvature"]
    rate = np.max(line.speed_mps / (1 - line.n_m * kappa))               # m/s along the centre line
    reach = int(np.ceil(PROJECTION_SPEED_MARGIN * rate * dt / np.diff(track.s).min())) + 1
    return np.arange(-reach, reach + 1)


def _periodic_interpolant(s_m: np.ndarray, length: float, values: np.ndarray):
    """``f(s)``: linear interpolation of a lap's node ``values`` at ``s`` (m), from the last
    node back to the first at ``length``."""
    s_closed, v_closed = np.append(s_m, length), np.append(values, values[0])
    return lambda s: np.interp(s, s_closed, v_closed)


def _held(s_m: np.ndarray, values: np.ndarray, s: float) -> float:
    """The value of the interval holding ``s``: the transcription's controls are constant over
    each interval ``[s_k, s_k+1)`` (interpolating them would shift the feed-forward by half an
    interval)."""
    k = np.searchsorted(s_m, s, side="right") - 1
    return values[k % values.size]


def _project(track, position, near: int, window: np.ndarray) -> tuple[int, float, float]:
    """The car's ``position`` (X, Y) on the centre line: the nearest sample ``j`` among
    ``near + window``, the arc length ``s`` (m, in ``[0, L)``) and lateral offset ``n`` (m, left
    positive) of the position in that sample's frame."""
    tx, ty, th = track.x, track.y, track.heading
    candidates = (near + window) % track.s.size
    dx, dy = position[0] - tx[candidates], position[1] - ty[candidates]
    j = candidates[np.argmin(dx * dx + dy * dy)]
    ex, ey = position[0] - tx[j], position[1] - ty[j]
    along = ex * np.cos(th[j]) + ey * np.sin(th[j])
    return j, (track.s[j] + along) % track.length, -ex * np.sin(th[j]) + ey * np.cos(th[j])


RESIM_GAINS = {
    "k_xi": (0.0, 10.0, "rad/rad", "steer per rad of heading error"),
    "k_n": (0.0, 100.0, "1/s", "lateral offset error times k_n over vx is a steer angle"),
    "k_r": (0.0, 2.0, "s", "steer per rad/s of yaw-rate error"),
    "k_v": (0.0, 100.0, "1/s", "acceleration per m/s of speed error; a time constant down to 10 ms"),
}
"""Admitted range, unit and meaning of each feedback gain of :func:`resimulate`. A negative gain
feeds the error back with the wrong sign (the car runs away from the line); above these the
feedback at 250 Hz only saturates the steer or the pedal (``k_v`` is stable below ``2 / DT``)."""
MAX_FACTOR_RANGE = (1.0, 10.0)
"""Admitted ``max_factor`` of :func:`resimulate`: the simulated lap may take from once to 10 times
the optimal lap time (which bounds the steps simulated)."""


def resimulate(result, k_xi: float = 1.0, k_n: float = 1.5, k_r: float = 0.05, k_v: float = 2.0,
               max_factor: float = 1.5, layer: str = "auto") -> Resimulation:
    """Drive one lap with ``mphub_sym.car_step`` (RK4, 250 Hz, demo inputs ``[delta, thr, hb]``).

    Controller: ``delta = delta_ref - k_xi (xi - xi_ref) - atan(k_n (n - n_ref) / vx)
    - k_r (r - r_ref)``; longitudinal force ``F = F_drive_ref - F_brake_ref + m k_v (vx_ref - vx)``
    (the feed-forward ``delta_ref``, ``F_drive_ref``, ``F_brake_ref`` held over each interval, as
    in the transcription; the state references interpolated linearly)
    on the rear wheels, converted to the demo's ``thr = F / H`` with the rear headroom ``H``
    (:func:`demo_rear_headroom`), clipped to [-1, 1]. References are interpolated at the car's
    projection on the centre line, searched near the previous one (:func:`projection_window`).

    The gains are finite numbers >= 0 within :data:`RESIM_GAINS` (``k_xi`` rad/rad, ``k_n`` 1/s,
    ``k_r`` s, ``k_v`` 1/s); ``max_factor`` (the time limit as a multiple of the optimal lap time,
    after which ``lap_time_s`` is None) is within :data:`MAX_FACTOR_RANGE`, 1 to 10.

    ``layer``: ``"demo"`` drives the demo's stepper (rear-driven, rear-braked cars only, e.g.
    ``seed_car()``: the demo layer has no front longitudinal force); ``"ocp"`` the lap-time
    layer's ``car_ocp_step`` (any car, e.g. ``tum_racecar()`` with front brakes); ``"auto"`` the
    demo layer where it applies.
    """
    if not all(hasattr(result, name) for name in ("car", "racing_line", "track")):
        raise TypeError(f"resimulate drives a solved lap: a LapResult (ocp.solve_lap), got {type(result).__name__}")
    gains = {name: real_number(value, f"the gain {name}", lo, hi, unit=unit, why=why)
             for (name, (lo, hi, unit, why)), value in zip(RESIM_GAINS.items(), (k_xi, k_n, k_r, k_v))}
    k_xi, k_n, k_r, k_v = gains.values()
    max_factor = real_number(max_factor, "max_factor", *MAX_FACTOR_RANGE,
                             why="the simulated lap's time limit over the optimal lap time")
    car, line, tr = result.car, result.racing_line, result.track
    rear_only = car.drive_split_f == 0 and car.brake_split_f == 0
    if layer == "auto":
        layer = "demo" if rear_only else "ocp"
    if layer not in ("demo", "ocp"):
        raise ValueError(f"layer must be 'auto', 'demo' or 'ocp', got {layer!r}")
    if layer == "demo" and not rear_only:
        raise ValueError("the demo layer drives and brakes the rear wheels only; this car has "
                         f"drive_split_f = {car.drive_split_f}, brake_split_f = {car.brake_split_f}")
    L = tr.length
    pvec = car.vector()
    step = _tracking_step() if layer == "demo" else _ocp_tracking_step()
    n_ref_at, xi_ref_at, r_ref_at, vx_ref_at = (_periodic_interpolant(line.s_m, L, v) for v in
                                                (line.n_m, line.xi_rad, line.r_radps, line.vx_mps))
    F_net = line.F_drive_N - line.F_brake_N
    window = projection_window(tr, line)
    x = np.array([line.x_m[0], line.y_m[0], line.psi_rad[0], line.vx_mps[0], line.vy_mps[0], line.r_radps[0]])
    ts, ss, ns, vs = [], [], [], []
    s_prev, travelled, thr, t = 0.0, 0.0, 0.0, 0.0
    lap_time, max_err, min_margin = None, 0.0, np.inf
    j = 0
    t_max = max_factor * result.lap_time_s
    while t < t_max:
        j, s, n = _project(tr, x, j, window)
        xi = np.mod(x[2] - tr.heading[j] + np.pi, 2 * np.pi) - np.pi
        step_s = (s - s_prev + L / 2) % L - L / 2
        travelled += step_s
        s_prev = s
        if travelled >= L:
            # interpolate the crossing of the start line within the last step
            lap_time = t - DT * (travelled - L) / max(step_s, 1e-9)
            break
        err = n - n_ref_at(s)
        max_err = max(max_err, abs(err))
        min_margin = min(min_margin, tr.w_left[j] - n - car.width / 2, tr.w_right[j] + n - car.width / 2)
        vx = x[3]
        delta = (_held(line.s_m, line.delta_rad, s) - k_xi * (xi - xi_ref_at(s))
                 - np.arctan(k_n * err / max(vx, 1.0)) - k_r * (x[5] - r_ref_at(s)))
        delta = float(np.clip(delta, -car.delta_max, car.delta_max))
        F = _held(line.s_m, F_net, s) + car.m * k_v * (vx_ref_at(s) - vx)
        ts.append(t), ss.append(travelled), ns.append(n), vs.append(vx)
        xn, thr = step(x, delta, F, thr, pvec)
        x, thr = np.array(xn).ravel(), float(thr)
        t += DT
        if not np.all(np.isfinite(x)):
            break
    return Resimulation(lap_time_s=lap_time, max_offset_error_m=float(max_err),
                        min_edge_margin_m=float(min_margin), t=np.array(ts), s=np.array(ss),
                        n=np.array(ns), vx=np.array(vs))
