"""Checks of a solved lap against the model the demo runs.

* :func:`interval_defects`: integrate the registry's car in the s-domain (explicit fixed-point
  load transfer, RK4 at a fine step) from each node with that interval's optimal controls, and
  compare with the next node.
* :func:`resimulate`: drive a whole lap with the 250 Hz RK4 stepper and a tracking controller fed
  by the optimal controls (feed-forward) plus feedback on the lateral offset, relative heading and
  speed; report the lap time and how far the car strays from the line.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mphub_sym import car_diagnostics, car_step
from mphub_sym.registry import car_ocp_step
from mphub_sym.integrate import DT, rk4
from mphub_sym.params import CarParams

from .problem import STATE_NAMES, lap_model

__all__ = ["interval_defects", "resimulate", "Resimulation", "demo_rear_headroom"]


def interval_defects(result, substeps: int = 16) -> dict:
    """Largest mismatch between each node and the integration of the previous interval.

    Integrates ``dz/ds`` of :func:`~ocp.problem.lap_model` (fixed-point load transfer, the
    explicit model) with classical RK4 over ``substeps`` steps per interval, with the interval's
    mean curvature (as in the transcription), controls held. Returns ``{"max": {state: value}, "argmax_s_m":
    {state: s}, "relative": largest defect / (range of that state over the lap)}``.
    """
    line, tr = result.racing_line, result.track
    N = line.s_m.size
    h = tr.length / N
    m = int(substeps)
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


def resimulate(result, k_xi: float = 1.0, k_n: float = 1.5, k_r: float = 0.05, k_v: float = 2.0,
               max_factor: float = 1.5, layer: str = "auto") -> Resimulation:
    """Drive one lap with ``mphub_sym.car_step`` (RK4, 250 Hz, demo inputs ``[delta, thr, hb]``).

    Controller: ``delta = delta_ref - k_xi (xi - xi_ref) - atan(k_n (n - n_ref) / vx)
    - k_r (r - r_ref)``; longitudinal force ``F = F_drive_ref - F_brake_ref + m k_v (vx_ref - vx)``
    on the rear wheels, converted to the demo's ``thr = F / H`` with the rear headroom ``H``
    (:func:`demo_rear_headroom`), clipped to [-1, 1]. References are interpolated at the car's
    projection on the centre line.

    ``layer``: ``"demo"`` drives the demo's stepper (rear-driven, rear-braked cars only, e.g.
    ``seed_car()``: the demo layer has no front longitudinal force); ``"ocp"`` the lap-time
    layer's ``car_ocp_step`` (any car, e.g. ``tum_racecar()`` with front brakes); ``"auto"`` the
    demo layer where it applies.
    """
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
    s_ext = np.append(line.s_m, L)

    closed = {}

    def ref(v, s):
        key = id(v)
        if key not in closed:
            closed[key] = np.append(v, v[0])
        return np.interp(s, s_ext, closed[key])

    F_net = line.F_drive_N - line.F_brake_N
    x = np.array([line.x_m[0], line.y_m[0], line.psi_rad[0], line.vx_mps[0], line.vy_mps[0], line.r_radps[0]])
    ts, ss, ns, vs = [], [], [], []
    s_prev, travelled, thr, t = 0.0, 0.0, 0.0, 0.0
    lap_time, max_err, min_margin = None, 0.0, np.inf
    tx, ty, th = tr.x, tr.y, tr.heading
    n_samples = tr.s.size
    idx = 0
    t_max = max_factor * result.lap_time_s
    while t < t_max:
        # projection on the centre line near the previous position
        window = (idx + np.arange(-20, 60)) % n_samples
        dx, dy = x[0] - tx[window], x[1] - ty[window]
        j = window[np.argmin(dx * dx + dy * dy)]
        idx = j
        ex, ey = x[0] - tx[j], x[1] - ty[j]
        along = ex * np.cos(th[j]) + ey * np.sin(th[j])
        s = (tr.s[j] + along) % L
        n = -ex * np.sin(th[j]) + ey * np.cos(th[j])
        xi = np.mod(x[2] - th[j] + np.pi, 2 * np.pi) - np.pi
        step_s = (s - s_prev + L / 2) % L - L / 2
        travelled += step_s
        s_prev = s
        if travelled >= L:
            # interpolate the crossing of the start line within the last step
            lap_time = t - DT * (travelled - L) / max(step_s, 1e-9)
            break
        n_ref = ref(line.n_m, s)
        err = n - n_ref
        max_err = max(max_err, abs(err))
        min_margin = min(min_margin, tr.w_left[j] - n - car.width / 2, tr.w_right[j] + n - car.width / 2)
        vx = x[3]
        delta = (ref(line.delta_rad, s) - k_xi * (xi - ref(line.xi_rad, s))
                 - np.arctan(k_n * err / max(vx, 1.0)) - k_r * (x[5] - ref(line.r_radps, s)))
        delta = float(np.clip(delta, -car.delta_max, car.delta_max))
        F = ref(F_net, s) + car.m * k_v * (ref(line.vx_mps, s) - vx)
        ts.append(t), ss.append(travelled), ns.append(n), vs.append(vx)
        xn, thr = step(x, delta, F, thr, pvec)
        x, thr = np.array(xn).ravel(), float(thr)
        t += DT
        if not np.all(np.isfinite(x)):
            break
    return Resimulation(lap_time_s=lap_time, max_offset_error_m=float(max_err),
                        min_edge_margin_m=float(min_margin), t=np.array(ts), s=np.array(ss),
                        n=np.array(ns), vx=np.array(vs))
