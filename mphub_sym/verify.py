"""Verification layer 1: every model against an analytical or FEM reference.

Each check is a function returning one or more ``Row``s (check, reference, value, tolerance,
passed). ``mphub verify`` prints them as a table (``--json`` as JSON) and exits non-zero if any row
fails (:mod:`mphub_sym.cli.verify`); the test suite asserts on the same functions.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import registry
from .bridge_reference import fem_simply_supported_frequencies, fryba_midspan_deflection
from .car import double_track_rhs, wheel_loads
from .params import BridgeParams, CarParams, seed_bridge, seed_car
from .steady_state import cornering_stiffness, steady_steer_at_radius, steady_turn_at_steer
from .tyre import magic_formula, peak_force

__all__ = ["Row", "CHECKS", "run_all", "format_table"]


@dataclass(frozen=True)
class Row:
    """One verification result; ``passed`` is ``value <= tolerance`` for an error measure."""

    check: str
    reference: str
    value: float
    tolerance: float
    passed: bool

    @classmethod
    def error(cls, check: str, reference: str, value: float, tolerance: float) -> "Row":
        value = float(value)
        return cls(check, reference, value, float(tolerance), bool(np.isfinite(value) and value <= tolerance))


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# ---------------------------------------------------------------- car: loads and transfer
def check_static_wheel_loads(p: CarParams | None = None) -> list[Row]:
    """At rest every wheel carries m g / 4 (a = b), read from the car's diagnostics Function."""
    p = p or seed_car()
    Fz = np.array(registry.car_diagnostics()(np.zeros(6), np.zeros(3), p.vector())[0]).ravel()
    return [Row.error("static wheel loads", "m g / 4 each", _rel(Fz, np.full(4, p.m * p.g / 4)), 1e-12)]


def check_load_transfer(p: CarParams | None = None, n: int = 200, seed: int = 1) -> list[Row]:
    """``sum Fz = m g + F_down`` and the longitudinal and lateral transfers ``m ax h / L`` and
    ``2 share m ay h / track`` at random ``(ax, ay, F_down)`` where no wheel lifts."""
    p = p or seed_car()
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
    return [
        Row.error("sum of wheel loads", "m g + F_down", err_sum, 1e-9),
        Row.error("longitudinal load transfer", "m ax h / L", err_long, 1e-9),
        Row.error("front lateral load transfer", "2 share m ay h / track", err_lat_f, 1e-9),
        Row.error("rear lateral load transfer", "2 (1-share) m ay h / track", err_lat_r, 1e-9),
    ]


def check_fixed_point_residual(p: CarParams | None = None) -> list[Row]:
    """Residual of the exact load-transfer equation after the 4 fixed-point iterations, over hard
    manoeuvres (full throttle, braking, 1 g cornering, handbrake turn), in m/s^2. Reported; the
    tolerance is 2 % of g."""
    p = p or seed_car()
    diag = registry.car_diagnostics()
    cases = [([0, 0, 0, 30, 0, 0], [0, 1, 0]), ([0, 0, 0, 30, -0.5, 0.5], [0.05, 0.5, 0]),
             ([0, 0, 0, 40, -1, 0.35], [0.04, 0, 0]), ([0, 0, 0, 20, 0, 0], [0, -1, 0]),
             ([0, 0, 0, 15, -2, 0.9], [0.1, 0, 1])]
    worst = max(np.abs(np.array(diag(x, u, p.vector())[9])).max() for x, u in cases)
    return [Row.error("load-transfer fixed point (4 iterations)", "residual of exact equation, m/s^2",
                      worst, 0.02 * p.g)]


# ---------------------------------------------------------------- car: handling
def check_ackermann(p: CarParams | None = None) -> list[Row]:
    """Low-speed cornering (3 m/s, 0.1 rad) settles at the Ackermann radius: ``delta = L / R``."""
    p = p or seed_car()
    delta = 0.1
    *_, R = steady_turn_at_steer(registry.car_rhs(), 3.0, delta, p.vector())
    return [Row.error("low-speed steady turn", "Ackermann delta = L/R (deg)",
                      np.degrees(abs(delta - p.L / R)), 0.25)]


def radius_vs_front_share(shares=(0.3, 0.5, 0.7), vx: float = 20.0, delta: float = 0.05,
                          p: CarParams | None = None) -> list[float]:
    """Settled turn radius (m) at fixed steer and speed for each front share of lateral transfer."""
    p = p or seed_car()
    return [steady_turn_at_steer(registry.car_rhs(), vx, delta, p.replace(tllt_f=s).vector())[3] for s in shares]


def check_front_share_trend(p: CarParams | None = None) -> list[Row]:
    """More front lateral load transfer loses front grip (load sensitivity): the radius grows."""
    R = radius_vs_front_share(p=p)
    steps = np.diff(R)
    return [Row("radius grows with front share 0.3 -> 0.5 -> 0.7", "monotonic increase (smallest step, m)",
                float(steps.min()), 0.0, bool(np.all(steps > 0)))]


def understeer_gradient(p: CarParams, vx: float, R: float) -> float:
    """Linear-theory understeer gradient ``K = m/L (b/C_f - a/C_r)`` (rad s^2/m), axle cornering
    stiffness ``2 B C D`` at the static wheel loads (downforce included at speed vx)."""
    L = p.L
    Fd = 0.5 * p.rho * p.Cl * p.A * vx ** 2
    Fzf = (p.m * p.g * p.b / L + p.aero_balance * Fd) / 2
    Fzr = (p.m * p.g * p.a / L + (1 - p.aero_balance) * Fd) / 2
    Cf = 2 * cornering_stiffness(p.B_f, p.C_f, float(peak_force(Fzf, p.mu, p.k_load, p.Fz0)))
    Cr = 2 * cornering_stiffness(p.B_r, p.C_r, float(peak_force(Fzr, p.mu, p.k_load, p.Fz0)))
    return p.m / L * (p.b / Cf - p.a / Cr)


def check_bicycle_understeer(p: CarParams | None = None) -> list[Row]:
    """Bicycle steady-state steer ``delta = L/R + K ay`` at low lateral acceleration: the slope of
    delta over ay at R = 1000 m (5, 10, 15 m/s) against K from the cornering stiffness ``B C D``,
    for the seed car (a = b, K = 0) and a front-heavy variant (a = 1.0 m, b = 1.7 m). Aero is off
    so the axle loads, and with them K, do not change with speed."""
    rows = []
    R = 1000.0
    speeds = np.array([5.0, 10.0, 15.0])
    ay = speeds ** 2 / R
    base = (p or seed_car()).replace(Cd=0.0, Cl=0.0)
    front_heavy = base.replace(a=1.0, b=1.7)
    scale = abs(understeer_gradient(front_heavy, speeds[1], R))
    for label, car in (("seed car", base), ("front-heavy car", front_heavy)):
        deltas = np.array([steady_steer_at_radius(registry.bicycle_rhs_function(), v, R, car.vector())[1]
                           for v in speeds])
        K_fit = np.polyfit(ay, deltas, 1)[0]
        K_ref = understeer_gradient(car, speeds[1], R)
        rows.append(Row.error(f"bicycle understeer gradient ({label})",
                              "K = m/L (b/Cf - a/Cr), Cf = 2BCD (error rel. to front-heavy K)",
                              abs(K_fit - K_ref) / scale, 0.01))
        rows.append(Row.error(f"bicycle steady steer ({label})", "L/R + K ay (rad)",
                              np.max(np.abs(deltas - (car.L / R + K_ref * ay))), 1e-5))
    return rows


def check_double_track_approaches_bicycle() -> list[Row]:
    """With no load sensitivity and h = 0 the double-track car approaches the bicycle as the track
    narrows: largest state difference over a 3 s step-steer, track 1.6 m vs 0.1 m."""
    base = seed_car().replace(k_load=0.0, h=0.0)
    diffs = []
    for tw in (1.6, 0.1):
        p = base.replace(track_f=tw, track_r=tw).vector()
        xc = xb = np.array([0, 0, 0, 20.0, 0, 0])
        car, bike = registry.car_rollout(750), None
        U = np.tile([[0.04], [0.2], [0.0]], (1, 750))
        Xc = np.array(car(xc, U, p))
        bstep = registry.bicycle_step()
        Xb = np.array(bstep.mapaccum(750)(xb, U, np.tile(p[:, None], (1, 750))))
        diffs.append(np.abs(Xc[3:, :] - Xb[3:, :]).max())
    return [Row.error("double-track -> bicycle (k_load = 0, h = 0)", "max |dv, dr| with 0.1 m track",
                      diffs[1], 1e-3),
            Row("double-track -> bicycle: narrower track is closer", "diff(0.1 m) < diff(1.6 m) / 10",
                float(diffs[1] / diffs[0]), 0.1, bool(diffs[1] < diffs[0] / 10))]


# ---------------------------------------------------------------- derivatives and integrator
def check_cornering_stiffness_jacobian(p: CarParams | None = None) -> list[Row]:
    """AD derivative of the Magic Formula at zero slip equals ``B C D``."""
    p = p or seed_car()
    a = ca.SX.sym("a")
    D = float(peak_force(p.Fz0, p.mu, p.k_load, p.Fz0))
    dF = float(ca.Function("dF", [a], [ca.jacobian(magic_formula(a, D, p.B_f, p.C_f, p.E_f), a)])(0))
    return [Row.error("dFy/dalpha at 0 (AD)", "B C D", _rel(dF, cornering_stiffness(p.B_f, p.C_f, D)), 1e-12)]


def check_rhs_jacobians(p: CarParams | None = None, n: int = 20, seed: int = 2) -> list[Row]:
    """AD Jacobians of the car rhs w.r.t. state and input against central finite differences at
    random smooth states (relative error of the whole Jacobian)."""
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
    return [Row.error("car rhs Jacobian (AD)", "central finite differences", worst, 1e-6)]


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
    return [Row.error("RK4 convergence order", "4 (error ~ dt^4)", abs(rk4_observed_order() - 4), 0.2)]


def check_backends_agree(p: CarParams | None = None) -> list[Row]:
    """The car rhs evaluated as SX, MX and with plain floats agrees."""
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
                      max(_rel(mx, sx), _rel(fl, sx), _rel(reg, sx)), 1e-13)]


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
    """Static mid-span deflection with 6 modes vs ``P L^3 / 48 EI``."""
    pb = pb or seed_bridge()
    P = seed_car().m * seed_car().g
    z = _static_modal_state(pb, P, pb.L / 2, n_modes)
    w_mid = float(np.array(registry.bridge_response(n_modes, 1)(z, pb.vector())[2]).ravel()[0])
    return [Row.error("static mid-span deflection (6 modes)", "P L^3 / 48 EI",
                      _rel(w_mid, pb.static_midspan_deflection(P)), 1e-3)]


def check_frequencies_vs_fem(pb: BridgeParams | None = None, n_modes: int = 6) -> list[Row]:
    """Modal frequencies ``(n pi/L)^2 sqrt(EI/mbar)`` from the symbolic model vs a 40-element
    Hermite-cubic FEM; and f1 vs the quoted 2.60 Hz."""
    pb = pb or seed_bridge()
    from .bridge import modal_frequency
    sym = np.array([float(modal_frequency(n, pb)) for n in range(1, n_modes + 1)])
    fem = fem_simply_supported_frequencies(pb, 40, n_modes)
    return [Row.error("bridge frequencies, modes 1-6", "Hermite-cubic FEM, 40 elements (rel.)", _rel(sym, fem) , 1e-3),
            Row.error("first bridge frequency f1 (Hz)", "2.60 Hz (issue)", abs(sym[0] / (2 * np.pi) - 2.60), 0.01)]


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
    series with the same 6 modes: largest deviation relative to the peak deflection."""
    pb = pb or seed_bridge()
    P = seed_car().m * seed_car().g
    worst = 0.0
    for al in alphas:
        v = al * pb.L * pb.omega(1) / np.pi
        t, w = simulate_crossing(v, pb, P)
        ref = fryba_midspan_deflection(P, v, pb, t, 6)
        worst = max(worst, np.abs(w - ref).max() / np.abs(ref).max())
    return [Row.error(f"moving-load crossing, alpha = {', '.join(map(str, alphas))}",
                      "Frýba closed-form series (rel. to peak)", worst, 1e-6)]


def dynamic_amplification(v: float, pb: BridgeParams | None = None, P: float | None = None,
                          dt: float = 0.004) -> float:
    """DAF of one crossing at speed v: peak |w_mid| (during and after) over ``P L^3 / 48 EI``,
    stepped at the simulation rate."""
    pb = pb or seed_bridge()
    P = P or seed_car().m * seed_car().g
    _, w = simulate_crossing(v, pb, P, dt=dt)
    return float(np.abs(w).max() / pb.static_midspan_deflection(P))


def check_slow_crossing_daf() -> list[Row]:
    return [Row.error("DAF of a slow crossing (0.5 m/s, 250 Hz)", "1 (quasi-static)",
                      abs(dynamic_amplification(0.5) - 1), 0.01)]


def check_bending_moment() -> list[Row]:
    """Sagging moment at mid-span under a static mid-span load, 99 modes, vs ``P L / 4``."""
    pb = seed_bridge()
    P = 1e5
    n = 99
    z = _static_modal_state(pb, P, pb.L / 2, n)
    M = np.array(registry.bridge_response(n, 1, 3)(z, pb.vector())[1]).ravel()[1]
    return [Row.error("mid-span bending moment (99 modes)", "P L / 4", _rel(M, P * pb.L / 4), 0.01)]


CHECKS = [
    check_static_wheel_loads, check_load_transfer, check_fixed_point_residual, check_ackermann,
    check_front_share_trend, check_bicycle_understeer, check_double_track_approaches_bicycle,
    check_cornering_stiffness_jacobian, check_rhs_jacobians, check_rk4_order, check_backends_agree,
    check_static_midspan_deflection, check_frequencies_vs_fem, check_fryba_crossings,
    check_slow_crossing_daf, check_bending_moment,
]


def run_all() -> list[Row]:
    rows: list[Row] = []
    for check in CHECKS:
        rows.extend(check())
    return rows


def format_table(rows: list[Row]) -> str:
    head = ("check", "reference", "value", "tolerance", "pass")
    cells = [(r.check, r.reference, f"{r.value:.3e}", f"{r.tolerance:.1e}", "PASS" if r.passed else "FAIL")
             for r in rows]
    widths = [max(len(c[i]) for c in [head] + cells) for i in range(5)]
    line = lambda c: "  ".join(s.ljust(w) for s, w in zip(c, widths))
    return "\n".join([line(head), line(["-" * w for w in widths])] + [line(c) for c in cells])
