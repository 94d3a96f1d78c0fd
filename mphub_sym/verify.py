"""Verification layer 1: every model against an analytical or FEM reference.

Each check is a function returning one or more ``Row``s (check, reference, value, tolerance,
sense, passed). ``mphub verify`` prints them as a table (``--json`` as JSON) and exits non-zero if
any row fails (:mod:`mphub_sym.cli.verify`); the test suite asserts on the same functions.

Every tolerance sits near the error measured on this model (``docs/verification.md`` gives each
row's measured value and margin): round-off checks allow about 100 times the measured round-off,
discretisation and truncation checks 2 to 10 times their measured error, so that a relation
changed by a few percent fails the row. The references are independent of the relation
they check (closed forms, a beam FEM, Frýba's series, finite differences); where a check needs a
model input (the wheel loads of the understeer gradient's linear theory) it takes it from the
model's own relation (:mod:`mphub_sym.car`, :mod:`mphub_sym.aero`) instead of rewriting it.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import registry
from .aero import downforce
from .bridge import modal_frequency
from .bridge_reference import (fem_simply_supported_frequencies, fryba_dynamic_amplification,
                               fryba_midspan_deflection, static_midspan_deflection_series,
                               static_midspan_moment_series)
from .car import demo_forces, double_track_rhs, ocp_forces, steer_track_yaw_moment, wheel_loads
from .params import BridgeParams, CarParams, seed_bridge, seed_car
from .steady_state import cornering_stiffness, steady_steer_at_radius, steady_turn_at_steer
from .tyre import magic_formula, peak_force

__all__ = ["Row", "CHECKS", "run_all", "format_table", "asymmetric_car", "understeering_car",
           "oversteering_car", "omitted_yaw_term"]


@dataclass(frozen=True)
class Row:
    """One verification result. ``sense`` ``"<="``: ``value`` is an error measure and passes when
    it is at most ``tolerance``; ``">="``: ``value`` is a measured effect that passes when it is at
    least ``tolerance`` (a trend whose size has no closed form)."""

    check: str
    reference: str
    value: float
    tolerance: float
    passed: bool
    sense: str = "<="

    @classmethod
    def error(cls, check: str, reference: str, value: float, tolerance: float) -> "Row":
        value = float(value)
        return cls(check, reference, value, float(tolerance), bool(np.isfinite(value) and value <= tolerance))

    @classmethod
    def at_least(cls, check: str, reference: str, value: float, bound: float) -> "Row":
        value = float(value)
        return cls(check, reference, value, float(bound), bool(np.isfinite(value) and value >= bound), ">=")


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# ---------------------------------------------------------------- cars the checks use
def asymmetric_car() -> CarParams:
    """The seed car with every left/right and front/rear factor distinct (a = 1.2 m, b = 1.5 m,
    rear track 1.55 m, front share of the lateral transfer 0.55; aero balance 0.45), so that a
    swapped or mis-scaled factor of the loads shows."""
    return seed_car().replace(a=1.2, b=1.5, track_r=1.55, tllt_f=0.55)


def understeering_car() -> CarParams:
    """A front-heavy seed car (a = 1.0 m, b = 1.7 m), aero off: with load-sensitive friction
    (``k_load = 0.1``) its heavier front axle has less cornering stiffness per load, K > 0."""
    return seed_car().replace(a=1.0, b=1.7, Cd=0.0, Cl=0.0)


def oversteering_car() -> CarParams:
    """A rear-heavy seed car (a = 1.7 m, b = 1.0 m), aero off: K < 0."""
    return seed_car().replace(a=1.7, b=1.0, Cd=0.0, Cl=0.0)


# ---------------------------------------------------------------- car: loads and transfer
def check_static_wheel_loads() -> list[Row]:
    """At rest each front wheel carries ``m g b / 2L`` and each rear wheel ``m g a / 2L``, read
    from the car's diagnostics Function, for the seed car (a = b) and the asymmetric car."""
    rows = []
    for label, p in (("seed car", seed_car()), ("asymmetric car", asymmetric_car())):
        Fz = np.array(registry.car_diagnostics()(np.zeros(6), np.zeros(3), p.vector())[0]).ravel()
        ref = p.m * p.g / (2 * p.L) * np.array([p.b, p.b, p.a, p.a])
        # round-off of a few operations: tolerance 1e-14
        rows.append(Row.error(f"static wheel loads ({label})", "m g b / 2L front, m g a / 2L rear (rel.)",
                              _rel(Fz, ref), 1e-14))
    return rows


def check_load_transfer(p: CarParams | None = None, n: int = 200, seed: int = 1) -> list[Row]:
    """``sum Fz = m g + F_down`` and the longitudinal and lateral transfers ``m ax h / L`` and
    ``2 share m ay h / track`` at random ``(ax, ay, F_down)`` where no wheel lifts, for the
    asymmetric car (a != b, track_f != track_r, share != 0.5). The references are the closed
    forms written here, not the model's relation."""
    p = p or asymmetric_car()
    rng = np.random.default_rng(seed)
    L = p.L
    err_sum = err_long = err_lat_f = err_lat_r = 0.0
    for _ in range(n):
        ax, ay, Fd = rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(0, 6000)
        Fz = np.array([float(f) for f in wheel_loads(ax, ay, Fd, p)])
        if np.any(Fz <= 0):
            continue
        err_sum = max(err_sum, abs(Fz.sum() - (p.m * p.g + Fd)) / (p.m * p.g))
        rear_static = p.m * p.g * p.a / L + (1 - p.aero_balance) * Fd
        err_long = max(err_long, _rel(Fz[2] + Fz[3] - rear_static, p.m * ax * p.h / L))
        err_lat_f = max(err_lat_f, _rel(Fz[1] - Fz[0], 2 * p.tllt_f * p.m * ay * p.h / p.track_f))
        err_lat_r = max(err_lat_r, _rel(Fz[3] - Fz[2], 2 * (1 - p.tllt_f) * p.m * ay * p.h / p.track_r))
    # round-off: of the sum (tolerance 1e-14) and of the transfers, differences of loads of ~3000 N
    # relative to a small transfer (tolerance 1e-11)
    return [
        Row.error("sum of wheel loads", "m g + F_down", err_sum, 1e-14),
        Row.error("longitudinal load transfer", "m ax h / L", err_long, 1e-11),
        Row.error("front lateral load transfer", "2 share m ay h / track_f", err_lat_f, 1e-11),
        Row.error("rear lateral load transfer", "2 (1-share) m ay h / track_r", err_lat_r, 1e-11),
    ]


def check_fixed_point_residual(p: CarParams | None = None) -> list[Row]:
    """Residual of the exact load-transfer equation after the 4 fixed-point iterations, over hard
    manoeuvres (full throttle, braking, 1 g cornering, handbrake turn), in m/s^2. A design figure
    of the explicit model (tolerance 0.1 m/s^2)."""
    p = p or seed_car()
    diag = registry.car_diagnostics()
    cases = [([0, 0, 0, 30, 0, 0], [0, 1, 0]), ([0, 0, 0, 30, -0.5, 0.5], [0.05, 0.5, 0]),
             ([0, 0, 0, 40, -1, 0.35], [0.04, 0, 0]), ([0, 0, 0, 20, 0, 0], [0, -1, 0]),
             ([0, 0, 0, 15, -2, 0.9], [0.1, 0, 1])]
    worst = max(np.abs(np.array(diag(x, u, p.vector())[9])).max() for x, u in cases)
    return [Row.error("load-transfer fixed point (4 iterations)", "residual of exact equation, m/s^2",
                      worst, 0.1)]


# ---------------------------------------------------------------- car: handling
def parallel_steer_ackermann(R_rear: float, p: CarParams) -> float:
    """Steer angle (rad) of a slip-free turn of the double-track car with both front wheels at the
    same angle: each front wheel's kinematic angle is ``atan(L / (R -+ track_f/2))`` about a centre
    on the rear axle line at ``R`` (m) from the CoG's track; with equal cornering stiffness the two
    slip angles cancel when the steer is their mean."""
    return 0.5 * (np.arctan(p.L / (R_rear - p.track_f / 2)) + np.arctan(p.L / (R_rear + p.track_f / 2)))


def check_ackermann(p: CarParams | None = None) -> list[Row]:
    """Low-speed cornering (1 m/s, 0.1 rad) settles on the kinematic radius: the steer equals
    :func:`parallel_steer_ackermann` at the rear-axle radius ``R = vx / r``. The remainder is the
    tyres' slip at ``ay = 0.037 m/s^2``, growing with ``v^2`` (the small-angle ``L / R`` alone
    would be off by far more). Tolerance 4e-4 deg, about twice that remainder."""
    p = p or seed_car()
    delta = 0.1
    *_, R = steady_turn_at_steer(registry.car_rhs(), 1.0, delta, p.vector())
    return [Row.error("low-speed steady turn (1 m/s)",
                      "parallel-steer Ackermann, mean of atan(L / (R -+ t/2)) (deg)",
                      np.degrees(abs(delta - parallel_steer_ackermann(R, p))), 4e-4)]


def radius_vs_front_share(shares=(0.3, 0.5, 0.7), vx: float = 20.0, delta: float = 0.05,
                          p: CarParams | None = None) -> list[float]:
    """Settled turn radius (m) at fixed steer and speed for each front share of lateral transfer."""
    p = p or seed_car()
    return [steady_turn_at_steer(registry.car_rhs(), vx, delta, p.replace(tllt_f=s).vector())[3] for s in shares]


def check_front_share_trend(p: CarParams | None = None) -> list[Row]:
    """More front lateral load transfer loses front grip (load sensitivity): the radius grows.
    The size of the effect has no closed form (a quasi-static axle model gets its sign but only half
    of it), so the row asks for a smallest step of at least 1.3 m, about half the measured one."""
    steps = np.diff(radius_vs_front_share(p=p))
    return [Row.at_least("radius grows with front share 0.3 -> 0.5 -> 0.7", "smallest step of R, m (20 m/s, 0.05 rad)",
                         float(steps.min()), 1.3)]


def understeer_gradient(p: CarParams, vx: float) -> float:
    """Linear-theory understeer gradient ``K = m/L (b/C_f - a/C_r)`` (rad s^2/m), axle cornering
    stiffness ``2 B C D`` at the wheel loads without transfer (the model's
    :func:`~mphub_sym.car.wheel_loads` with ``ax = ay = 0``, downforce at speed vx included)."""
    Fz = wheel_loads(0.0, 0.0, downforce(vx, 0.0, p.rho, p.Cl, p.A), p)
    Cf = 2 * cornering_stiffness(p.B_f, p.C_f, float(peak_force(Fz[0], p.mu, p.k_load, p.Fz0)))
    Cr = 2 * cornering_stiffness(p.B_r, p.C_r, float(peak_force(Fz[2], p.mu, p.k_load, p.Fz0)))
    return p.m / p.L * (p.b / Cf - p.a / Cr)


def check_bicycle_understeer() -> list[Row]:
    """Bicycle steady-state steer ``delta = atan(L/R) + K ay`` at low lateral acceleration: the
    slope of delta over ay at R = 1000 m (5, 10, 15 m/s) against K from the cornering stiffness
    ``B C D``, for an understeering (a = 1.0 m, b = 1.7 m, K > 0) and an oversteering car
    (a = 1.7 m, b = 1.0 m, K < 0). Aero is off so the axle loads, and with them K, do not change
    with speed. The remainder is the Magic Formula's curvature at the largest slip (tolerance 2e-3
    of K; steady steer 1e-7 rad)."""
    rows = []
    R = 1000.0
    speeds = np.array([5.0, 10.0, 15.0])
    ay = speeds ** 2 / R
    for label, car in (("understeering car", understeering_car()), ("oversteering car", oversteering_car())):
        deltas = np.array([steady_steer_at_radius(registry.bicycle_rhs_function(), v, R, car.vector())[1]
                           for v in speeds])
        K_fit = np.polyfit(ay, deltas, 1)[0]
        K_ref = understeer_gradient(car, speeds[1])
        rows.append(Row.error(f"bicycle understeer gradient ({label}, K = {K_ref:.3g})",
                              "K = m/L (b/Cf - a/Cr), Cf = 2BCD (rel.)", abs(K_fit / K_ref - 1), 2e-3))
        rows.append(Row.error(f"bicycle steady steer ({label})", "atan(L/R) + K ay (rad)",
                              np.max(np.abs(deltas - (np.arctan(car.L / R) + K_ref * ay))), 1e-7))
    return rows


def check_double_track_approaches_bicycle() -> list[Row]:
    """With no load sensitivity and h = 0 the double-track car approaches the bicycle as the track
    narrows; the left/right differences cancel to first order, so the largest state difference
    over a 3 s step-steer shrinks with the square of the track: track 1.6 m vs 0.1 m."""
    base = seed_car().replace(k_load=0.0, h=0.0)
    xb = np.array([0, 0, 0, 20.0, 0, 0])
    U = np.tile([[0.04], [0.2], [0.0]], (1, 750))
    bstep = registry.bicycle_step().mapaccum(750)
    tracks = (1.6, 0.1)
    diffs = []
    for tw in tracks:
        p = base.replace(track_f=tw, track_r=tw).vector()
        Xc = np.array(registry.car_rollout(750)(xb, U, p))
        Xb = np.array(bstep(xb, U, np.tile(p[:, None], (1, 750))))
        diffs.append(np.abs(Xc[3:, :] - Xb[3:, :]).max())
    ratio_ref = (tracks[1] / tracks[0]) ** 2
    # the remainder of a 0.1 m track (tolerance 1e-5 m/s) and its ratio to the track's square (tolerance 5e-3)
    return [Row.error("double-track -> bicycle (k_load = 0, h = 0)", "max |dv, dr| with 0.1 m track",
                      diffs[1], 1e-5),
            Row.error("double-track -> bicycle: difference ~ track^2", "(0.1 / 1.6)^2 (rel.)",
                      abs(diffs[1] / diffs[0] / ratio_ref - 1), 5e-3)]


# ---------------------------------------------------------------- derivatives and integrator
def check_cornering_stiffness_jacobian(p: CarParams | None = None) -> list[Row]:
    """AD derivative of the Magic Formula at zero slip equals ``B C D`` (round-off tolerance 1e-14)."""
    p = p or seed_car()
    a = ca.SX.sym("a")
    D = float(peak_force(p.Fz0, p.mu, p.k_load, p.Fz0))
    dF = float(ca.Function("dF", [a], [ca.jacobian(magic_formula(a, D, p.B_f, p.C_f, p.E_f), a)])(0))
    return [Row.error("dFy/dalpha at 0 (AD)", "B C D", _rel(dF, cornering_stiffness(p.B_f, p.C_f, D)), 1e-14)]


def check_rhs_jacobians(p: CarParams | None = None, n: int = 20, seed: int = 2) -> list[Row]:
    """AD Jacobians of the car rhs w.r.t. state and input against central finite differences at
    random smooth states (relative error of the whole Jacobian). Step ``1e-6 max(1, |z|)``: the
    finite differences' round-off dominates (tolerance 2e-9)."""
    p = p or seed_car()
    rhs = registry.car_rhs()
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    pv = p.vector()
    J = ca.Function("J", [x, u], [ca.jacobian(rhs(x, u, pv), ca.vertcat(x, u))])
    f = lambda z: np.array(rhs(z[:6], z[6:], pv)).ravel()
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n):
        z = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-3, 3), rng.uniform(8, 40),
                      rng.uniform(-1, 1), rng.uniform(-0.4, 0.4), rng.uniform(-0.1, 0.1), rng.uniform(-0.8, 0.8),
                      rng.uniform(0.05, 0.9)])
        Jad = np.array(J(z[:6], z[6:]))
        Jfd = np.zeros_like(Jad)
        for k in range(9):
            h = 1e-6 * max(1.0, abs(z[k]))
            e = np.zeros(9)
            e[k] = h
            Jfd[:, k] = (f(z + e) - f(z - e)) / (2 * h)
        worst = max(worst, np.abs(Jad - Jfd).max() / np.abs(Jad).max())
    return [Row.error("car rhs Jacobian (AD)", "central finite differences", worst, 2e-9)]


def rk4_observed_order(p: CarParams | None = None) -> float:
    """Observed order of the RK4 car step from the errors at dt and dt/2 (dt = 0.01 s), against a
    fine-step reference (dt = 1/6400 s), over a 1 s smooth cornering manoeuvre."""
    p = p or seed_car()
    x0 = np.array([0, 0, 0, 20.0, 0, 0])
    u = np.array([0.05, 0.3, 0.0])

    def final(dt):
        n = int(round(1.0 / dt))
        return np.array(registry.car_step(dt).mapaccum(n)(x0, np.tile(u[:, None], (1, n)),
                                                           np.tile(p.vector()[:, None], (1, n))))[:, -1]

    ref = final(1 / 6400)
    e1, e2 = (np.abs(final(dt) - ref).max() for dt in (0.01, 0.005))
    return float(np.log2(e1 / e2))


def check_rk4_order() -> list[Row]:
    """Measured order 4.058 (the error's higher-order terms at dt = 0.01 s): tolerance 0.1,
    margin 1.7; a step of order 3 or 5 fails."""
    return [Row.error("RK4 convergence order", "4 (error ~ dt^4)", abs(rk4_observed_order() - 4), 0.1)]


def check_backends_agree(p: CarParams | None = None) -> list[Row]:
    """The car rhs evaluated as SX, MX and with plain floats agrees (round-off tolerance 1e-15)."""
    p = p or seed_car()
    x0 = [1.0, 2.0, 0.3, 25.0, -0.4, 0.3]
    u0 = [0.05, 0.4, 0.2]
    pv = p.vector()
    xs, us = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    xm, um = ca.MX.sym("x", 6), ca.MX.sym("u", 3)
    sx = np.array(ca.Function("f", [xs, us], [double_track_rhs(xs, us, p)])(x0, u0)).ravel()
    mx = np.array(ca.Function("f", [xm, um], [double_track_rhs(xm, um, p)])(x0, u0)).ravel()
    fl = np.array(ca.DM(double_track_rhs(x0, u0, p))).ravel()
    reg = np.array(registry.car_rhs()(x0, u0, pv)).ravel()
    return [Row.error("SX vs MX vs float evaluation", "identical relation",
                      max(_rel(mx, sx), _rel(fl, sx), _rel(reg, sx)), 1e-15)]


def check_seed_application_layer(n: int = 400, seed: int = 3) -> list[Row]:
    """With the seed car's parameters the one actuator layer is the seed application's throttle:
    rear ``Fx = thr sqrt(D^2 - Fy^2)`` (a share of each rear tyre's headroom, negative brakes), front
    ``Fx = 0``, at random states and pedals without the handbrake, read from the car's diagnostics
    (relative tolerance 1e-12: the round-off of D^2 - Fy^2 near the peak)."""
    p = seed_car()
    rng = np.random.default_rng(seed)
    X = np.vstack([np.zeros((3, n)), rng.uniform(-5, 60, n), rng.uniform(-3, 3, n), rng.uniform(-1.5, 1.5, n)])
    U = np.vstack([rng.uniform(-0.6, 0.6, n), rng.uniform(-1, 1, n), np.zeros(n)])
    out = registry.car_diagnostics().map(n)(x=X, u=U, p=np.tile(p.vector()[:, None], (1, n)))
    Fx, Fy, D = (np.array(out[k]) for k in ("Fx", "Fy", "D"))
    ref = np.vstack([np.zeros((2, n)), U[1] * np.sqrt(np.maximum(0.0, D[2:] ** 2 - Fy[2:] ** 2))])
    return [Row.error("seed car: the actuator layer is the seed application's throttle",
                      "rear thr sqrt(D^2 - Fy^2), front 0 (rel.)", _rel(Fx, ref), 1e-12)]


# ---------------------------------------------------------------- bridge
def _static_modal_state(pb: BridgeParams, P: float, a: float, n_modes: int) -> np.ndarray:
    """Equilibrium modal state of one span under a static load P at a, from the registry rhs."""
    rhs = registry.bridge_rhs(n_modes, 1)
    z = ca.SX.sym("z", 2 * n_modes)
    zdot = rhs(z, a, P, pb.vector())
    A = np.array(ca.Function("A", [z], [ca.jacobian(zdot, z)])(np.zeros(2 * n_modes)))
    b = np.array(ca.Function("b", [z], [zdot])(np.zeros(2 * n_modes))).ravel()
    return np.linalg.solve(A, -b)


def check_static_midspan_deflection(pb: BridgeParams | None = None, n_modes: int = 6) -> list[Row]:
    """Static mid-span deflection with 6 modes vs the exact truncated series
    ``(2 P L^3 / pi^4 EI)(1 + 3^-4 + 5^-4)`` (round-off tolerance 1e-13), and that series'
    truncation error against ``P L^3 / 48 EI`` as its own row."""
    pb = pb or seed_bridge()
    P = seed_car().m * seed_car().g
    z = _static_modal_state(pb, P, pb.L / 2, n_modes)
    w_mid = float(np.array(registry.bridge_response(n_modes, 1)(z, pb.vector())[2]).ravel()[0])
    series = static_midspan_deflection_series(P, pb, n_modes)
    return [Row.error(f"static mid-span deflection ({n_modes} modes)", "truncated series 2PL^3/(pi^4 EI) sum n^-4 (rel.)",
                      _rel(w_mid, series), 1e-13),
            Row.error(f"{n_modes}-mode truncation of the static deflection", "P L^3 / 48 EI (rel.)",
                      _rel(w_mid, pb.static_midspan_deflection(P)), 1e-3)]


def check_frequencies_vs_fem(pb: BridgeParams | None = None, n_modes: int = 6) -> list[Row]:
    """Modal frequencies ``(n pi/L)^2 sqrt(EI/mbar)`` from the symbolic model vs a 40-element
    Hermite-cubic FEM (tolerance 1e-4, a few times the FEM's discretisation error); and f1 vs the
    quoted 2.60 Hz (tolerance 0.005 Hz, the quote's rounding)."""
    pb = pb or seed_bridge()
    sym = np.array([float(modal_frequency(n, pb)) for n in range(1, n_modes + 1)])
    fem = fem_simply_supported_frequencies(pb, 40, n_modes)
    return [Row.error("bridge frequencies, modes 1-6", "Hermite-cubic FEM, 40 elements (rel.)", _rel(sym, fem), 1e-4),
            Row.error("first bridge frequency f1 (Hz)", "2.60 Hz (seed figure, 2 decimals)",
                      abs(sym[0] / (2 * np.pi) - 2.60), 0.005)]


def simulate_crossing(v: float, pb: BridgeParams, P: float, n_modes: int = 6, dt: float | None = None,
                      tail: float = 0.5):
    """Mid-span deflection history (t, w_mid) of one span crossed by a constant force P at speed v,
    stepped with the registry's RK4 bridge step; ``tail`` is extra time after exit as a fraction
    of the crossing time. ``dt`` defaults to the crossing time / 20,000."""
    T = pb.L / v * (1 + tail)
    dt = dt or pb.L / v / 20000
    n = int(np.ceil(T / dt))
    step = registry.bridge_step(dt, n_modes, 1).mapaccum(n)
    t0 = np.arange(n) * dt
    Z = np.array(step(np.zeros(2 * n_modes), (v * t0)[None, :], np.full((1, n), v), np.full((1, n), P),
                      np.tile(pb.vector()[:, None], (1, n))))
    w = np.array(registry.bridge_response(n_modes, 1).map(n)(Z, np.tile(pb.vector()[:, None], (1, n)))[2]).ravel()
    return t0 + dt, w


def check_fryba_crossings(pb: BridgeParams | None = None, alphas=(0.05, 0.1, 0.2, 0.5)) -> list[Row]:
    """Crossings at several speed parameters ``alpha = pi v / (L w1)`` vs Frýba's closed-form damped
    series with the same 6 modes: largest deviation relative to the peak deflection (RK4 at the
    crossing time / 20,000: tolerance 1e-9)."""
    pb = pb or seed_bridge()
    P = seed_car().m * seed_car().g
    worst = 0.0
    for al in alphas:
        v = al * pb.L * pb.omega(1) / np.pi
        t, w = simulate_crossing(v, pb, P)
        ref = fryba_midspan_deflection(P, v, pb, t, 6)
        worst = max(worst, np.abs(w - ref).max() / np.abs(ref).max())
    return [Row.error(f"moving-load crossing, alpha = {', '.join(map(str, alphas))}",
                      "Frýba closed-form series (rel. to peak)", worst, 1e-9)]


def dynamic_amplification(v: float, pb: BridgeParams | None = None, P: float | None = None,
                          dt: float = 0.004) -> float:
    """DAF of one crossing at speed v: peak |w_mid| (during and after) over ``P L^3 / 48 EI``,
    stepped at the simulation rate."""
    pb = pb or seed_bridge()
    P = P or seed_car().m * seed_car().g
    _, w = simulate_crossing(v, pb, P, dt=dt)
    return float(np.abs(w).max() / pb.static_midspan_deflection(P))


def check_dynamic_amplification() -> list[Row]:
    """DAF of crossings stepped at 250 Hz vs Frýba's series (6 modes, sampled at 200,001
    instants): 0.5 m/s (quasi-static: the 6-mode truncation; tolerance 3e-8) and 60 m/s (the
    250 Hz samples miss the peak; tolerance 2e-4)."""
    pb, P = seed_bridge(), seed_car().m * seed_car().g
    rows = []
    for v, tol in ((0.5, 3e-8), (60.0, 2e-4)):
        ref = fryba_dynamic_amplification(P, v, pb)
        rows.append(Row.error(f"DAF of a crossing at {v:g} m/s (250 Hz)", f"Frýba's series, DAF {ref:.5f} (rel.)",
                              abs(dynamic_amplification(v, pb, P) / ref - 1), tol))
    return rows


def check_bending_moment() -> list[Row]:
    """Sagging moment at mid-span under a static mid-span load, 99 modes, vs the exact truncated
    series ``(2 P L / pi^2) sum over odd n <= 99 of n^-2`` (round-off, tolerance 1e-12), and that
    series' truncation error against ``P L / 4``."""
    pb = seed_bridge()
    P = 1e5
    n = 99
    z = _static_modal_state(pb, P, pb.L / 2, n)
    M = np.array(registry.bridge_response(n, 1, 3)(z, pb.vector())[1]).ravel()[1]
    return [Row.error("mid-span bending moment (99 modes)", "truncated series 2PL/pi^2 sum n^-2 (rel.)",
                      _rel(M, static_midspan_moment_series(P, pb, n)), 1e-12),
            Row.error("99-mode truncation of the mid-span moment", "P L / 4 (rel.)", _rel(M, P * pb.L / 4), 5e-3)]


# ---------------------------------------------------------------- the omitted yaw-moment term
def omitted_yaw_term(X, U, p: CarParams, A=None) -> dict:
    """Size of :func:`~mphub_sym.car.steer_track_yaw_moment` (the yaw moment's term the model
    leaves out) along states ``X`` (6 x N) and inputs ``U`` (3 x N).

    Without ``A``: the demo layer ``U = [delta, thr, hb]`` with the 4-iteration fixed point (what
    ``car_step`` runs). With ``A`` (2 x N, ``[ax, ay]`` in m/s^2): the lap-time layer
    ``U = [delta, F_drive, F_brake]`` with the loads set by those accelerations (as the OCP does).
    Returns ``term`` and ``Mz`` (N m, per sample), ``ratio`` (the largest ``|term|`` over the largest
    ``|Mz|``) and ``r_dot`` (the largest ``|term| / Iz``, rad/s^2).
    """
    x, u, a = ca.SX.sym("x", 6), ca.SX.sym("u", 3), ca.SX.sym("a", 2)
    w = demo_forces(x, u, p) if A is None else ocp_forces(x, u, p, accel=(a[0], a[1]))
    f = ca.Function("omitted_yaw_term", [x, u, a], [steer_track_yaw_moment(w.Fy, u[0], p), w.Mz])
    X, U = np.asarray(X, float), np.asarray(U, float)
    A = np.zeros((2, X.shape[1])) if A is None else np.asarray(A, float)
    term, Mz = (np.array(v).ravel() for v in f.map(X.shape[1])(X, U, A))
    return {"term": term, "Mz": Mz, "ratio": float(np.abs(term).max() / np.abs(Mz).max()),
            "r_dot": float(np.abs(term).max() / p.Iz)}


CHECKS = [
    check_static_wheel_loads, check_load_transfer, check_fixed_point_residual, check_ackermann,
    check_front_share_trend, check_bicycle_understeer, check_double_track_approaches_bicycle,
    check_cornering_stiffness_jacobian, check_rhs_jacobians, check_rk4_order, check_backends_agree,
    check_seed_application_layer,
    check_static_midspan_deflection, check_frequencies_vs_fem, check_fryba_crossings,
    check_dynamic_amplification, check_bending_moment,
]


def run_all() -> list[Row]:
    rows: list[Row] = []
    for check in CHECKS:
        rows.extend(check())
    return rows


def format_table(rows: list[Row]) -> str:
    """The rows as a text table; ``margin`` is how far the value is inside its tolerance
    (``tolerance / value`` for an error, ``value / bound`` for an effect)."""
    head = ("check", "reference", "value", "tolerance", "margin", "pass")

    def margin(r: Row) -> str:
        num, den = (r.tolerance, r.value) if r.sense == "<=" else (r.value, r.tolerance)
        return "inf" if den == 0 else f"{num / den:.3g}"

    cells = [(r.check, r.reference, f"{r.value:.3e}", f"{r.sense} {r.tolerance:.1e}", margin(r),
              "PASS" if r.passed else "FAIL") for r in rows]
    widths = [max(len(c[i]) for c in [head] + cells) for i in range(len(head))]
    line = lambda c: "  ".join(s.ljust(w) for s, w in zip(c, widths))
    return "\n".join([line(head), line(["-" * w for w in widths])] + [line(c) for c in cells])
