"""Trim (steady-state cornering) by CasADi's Newton rootfinder, and the grip limit.

``trim(car, V, radius=...)`` or ``trim(car, V, ay=...)`` solves the residual of
:mod:`mphub_sym.handling.model` for side-slip, steer and throttle (and, for the double-track car,
the two accelerations that set the load transfer, so that the load-transfer equation holds
exactly) with ``casadi.rootfinder("newton")`` on the symbolic Jacobian. A point is reached by
continuation from straight running, so the trim is the one on the branch a driver reaches by
steering in (not the post-peak branch of the same radius).

The grip limit at a speed is the largest lateral acceleration of a trim on that branch with the
throttle in [-1, 1]. Continuation runs until no trim is found; from the last trim the limit is
either the throttle's bound (Newton with the throttle fixed at 1) or, where the tyre forces peak
first, the fold of the branch (a small IPOPT problem over the trim variables with the residual as
equality constraints). A point beyond it is refused with :class:`BeyondGripLimit`, whose message
names the limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from ..params import CarParams
from ..tyre import peak_slip_angle
from .model import car_model, car_vector, free_indices

__all__ = ["Trim", "GripLimit", "BeyondGripLimit", "TrimError", "trim", "trim_at_steer", "trims_on_radius",
           "grip_limit", "radius_limit", "MIN_SPEED", "TRIM_TOL"]

MIN_SPEED = 1.0
"""Lowest trim speed in m/s (the slip angles floor the wheel's forward speed at ``vx_min_slip``)."""
TRIM_TOL = 1e-10
"""Largest accepted trim residual (m/s^2 for the accelerations, rad/s^2 for the yaw)."""
_NEWTON = {"abstol": 1e-13, "abstolStep": 1e-15, "max_iter": 25, "error_on_fail": False,
           "show_eval_warnings": False}
_LIMIT_TOL = 1e-11


class TrimError(RuntimeError):
    """A trim that the rootfinder did not find although the point is within the grip limit."""


class BeyondGripLimit(ValueError):
    """A requested steady turn beyond the grip limit; ``limit`` is the :class:`GripLimit` found
    (None when the speed itself cannot be held on a straight, or for a steer held beyond reach)."""

    def __init__(self, message: str, limit: "GripLimit") -> None:
        super().__init__(message)
        self.limit = limit


@dataclass(frozen=True)
class Trim:
    """A steady turn of one car model (SI units, angles in rad, left turns positive).

    ``speed`` is the CoG's ground speed V, ``kappa`` the path curvature 1/R, ``beta`` the side-slip
    angle (``vy = V sin beta``), ``delta`` the road-wheel steer, ``thr`` the throttle that holds the
    speed. ``accel_lt`` are the accelerations ``(ax, ay)`` (body frame, m/s^2) that set the
    double-track's load transfer (None for the bicycle). Per wheel (``wheels``: FL, FR, RL, RR, or
    the bicycle's two axles): loads ``Fz``, slip angles ``alpha``, tyre forces ``Fx``, ``Fy`` (N,
    wheel frame). ``residual`` is the largest absolute entry of the trim residual.
    """

    model: str
    speed: float
    kappa: float
    beta: float
    delta: float
    thr: float
    wheelbase: float
    accel_lt: tuple | None
    wheels: tuple
    Fz: tuple
    alpha: tuple
    Fx: tuple
    Fy: tuple
    residual: float
    w: tuple = field(repr=False)

    @property
    def radius(self) -> float:
        """Path radius 1/kappa in m (inf when straight)."""
        return math.inf if self.kappa == 0 else 1.0 / self.kappa

    @property
    def yaw_rate(self) -> float:
        """r = V kappa in rad/s."""
        return self.speed * self.kappa

    @property
    def ay(self) -> float:
        """Lateral (centripetal) acceleration V^2 kappa in m/s^2."""
        return self.speed ** 2 * self.kappa

    @property
    def vx(self) -> float:
        return self.speed * math.cos(self.beta)

    @property
    def vy(self) -> float:
        return self.speed * math.sin(self.beta)

    @property
    def ackermann(self) -> float:
        """Kinematic steer L kappa in rad (L/R)."""
        return self.wheelbase * self.kappa

    @property
    def understeer_angle(self) -> float:
        """delta - L/R in rad: the handling diagram's ordinate."""
        return self.delta - self.ackermann

    def as_dict(self) -> dict:
        """Plain numbers (JSON-ready; the radius of a straight is None)."""
        return {
            "model": self.model, "speed_m_s": self.speed, "radius_m": None if self.kappa == 0 else self.radius,
            "curvature_1_m": self.kappa, "ay_m_s2": self.ay, "yaw_rate_rad_s": self.yaw_rate,
            "vx_m_s": self.vx, "vy_m_s": self.vy, "beta_rad": self.beta, "delta_rad": self.delta,
            "ackermann_rad": self.ackermann, "understeer_angle_rad": self.understeer_angle, "thr": self.thr,
            "load_transfer_accel_m_s2": None if self.accel_lt is None else list(self.accel_lt),
            "wheels": list(self.wheels), "Fz_N": list(self.Fz), "alpha_rad": list(self.alpha),
            "Fx_N": list(self.Fx), "Fy_N": list(self.Fy), "residual": self.residual,
        }


@dataclass(frozen=True)
class GripLimit:
    """The largest steady lateral acceleration of a car at one speed (or on one radius).

    ``ay_max`` in m/s^2 at ``speed`` (m/s), on the radius ``radius`` (m); ``trim`` is the steady
    turn at the limit; ``binding`` says what limits it: ``"throttle"`` (the throttle needed to hold
    the speed reaches 1: the rear friction ellipse has no headroom left for drive) or ``"tyres"``
    (the lateral forces peak: no steady turn exists beyond).
    """

    speed: float
    radius: float
    ay_max: float
    binding: str
    trim: Trim

    def as_dict(self) -> dict:
        return {"speed_m_s": self.speed, "radius_m": self.radius, "ay_max_m_s2": self.ay_max,
                "binding": self.binding, "trim": self.trim.as_dict()}


# ---------------------------------------------------------------- solvers (built once)
def _assemble(n_w: int, fixed: tuple, z, q):
    """The trim vector ``w`` from the free unknowns z and the fixed values q (symbolic)."""
    parts = [None] * n_w
    for k, i in enumerate(free_indices(n_w, fixed)):
        parts[i] = z[k]
    for k, i in enumerate(fixed):
        parts[i] = q[k]
    return ca.vertcat(*parts)


@lru_cache(maxsize=None)
def _rootfinder(model: str, fixed: tuple) -> ca.Function:
    """``(z0, q, p) -> z``: Newton on the trim residual in the free variables z, ``w[fixed] = q``."""
    m = car_model(model)
    z = ca.SX.sym("z", m.n_w - len(fixed))
    q = ca.SX.sym("q", len(fixed))
    pv = ca.SX.sym("p", CarParams.size())
    g = ca.Function("trim_residual", [z, q, pv], [m.residual(_assemble(m.n_w, fixed, z, q), pv)])
    return ca.rootfinder(f"{m.name.replace('-', '_')}_trim", "newton", g, _NEWTON)


@lru_cache(maxsize=None)
def _limit_nlp(model: str, fixed: tuple, objective: int):
    """IPOPT: maximise ``w[objective]`` over the free variables subject to the trim residual = 0
    and every wheel on the ground (its load, as if it could not lift, >= 0), ``w[fixed] = q``
    given. Parameters ``[q; p]``."""
    m = car_model(model)
    free = free_indices(m.n_w, fixed)
    z = ca.SX.sym("z", len(free))
    q = ca.SX.sym("q", len(fixed))
    pv = ca.SX.sym("p", CarParams.size())
    w = _assemble(m.n_w, fixed, z, q)
    ground = m.lift(w, pv) / (0.25 * pv[CarParams.names().index("m")] * pv[CarParams.names().index("g")])
    nlp = {"x": z, "p": ca.vertcat(q, pv), "f": -w[objective], "g": ca.vertcat(m.residual(w, pv), ground)}
    opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-12,
                                           "constr_viol_tol": _LIMIT_TOL, "max_iter": 500}}
    return ca.nlpsol(f"{m.name.replace('-', '_')}_limit", "ipopt", nlp, opts), free


# ---------------------------------------------------------------- checks and construction
def _check_speed(speed) -> float:
    if isinstance(speed, bool) or not isinstance(speed, (int, float, np.floating, np.integer)):
        raise ValueError(f"speed must be a number in m/s, got {speed!r}")
    v = float(speed)
    if not (math.isfinite(v) and v >= MIN_SPEED):
        raise ValueError(f"speed must be a finite number of at least {MIN_SPEED:g} m/s, got {v!r}")
    return v


def _check_real(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{what} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{what} must be finite, got {v!r}")
    return v


def _make_trim(model: str, w: np.ndarray, car: CarParams) -> Trim:
    m = car_model(model)
    pv = car_vector(car)
    res = float(np.abs(np.array(m.residual(w, pv))).max())
    Fz, alpha, Fx, Fy = (tuple(float(v) for v in np.array(o).ravel()) for o in m.forces(w, pv))
    return Trim(model=model, speed=float(w[0]), kappa=float(w[1]), beta=float(w[2]), delta=float(w[3]),
                thr=float(w[4]), wheelbase=car.L, accel_lt=(float(w[5]), float(w[6])) if m.n_alg else None,
                wheels=m.wheels, Fz=Fz, alpha=alpha, Fx=Fx, Fy=Fy, residual=res, w=tuple(float(v) for v in w))


SLIP_MARGIN = 1.25
"""A trim's slip angles stay below this multiple of their tyre's peak slip angle: the steady turns
a driver reaches by steering in lie before the peaks (the limit straddles them at most)."""


@lru_cache(maxsize=64)
def _peak_slip(B: float, C: float, E: float) -> float:
    """The Magic Formula's peak slip angle in rad (pi/2 for a curve without a peak)."""
    try:
        return peak_slip_angle(B, C, E)
    except ValueError:
        return 0.5 * math.pi


def _acceptable(model: str, w: np.ndarray, car: CarParams, res: float) -> bool:
    """A trim on the branch reached from straight running: small residual, throttle within its
    range, slip floors inactive, every slip angle below ``SLIP_MARGIN`` times its tyre's peak
    (a Newton step can land on a far branch, e.g. past the front tyres' peak at a huge steer)."""
    if not (np.all(np.isfinite(w)) and res < TRIM_TOL and abs(w[4]) <= 1.0):
        return False
    vx, r = w[0] * math.cos(w[2]), w[0] * w[1]
    half = 0.5 * max(car.track_f, car.track_r)
    if not (vx - half * abs(r) > car.vx_min_slip and abs(w[2]) < 0.5 * math.pi):
        return False
    if _lifted(model, w, car):
        return False
    alpha = np.abs(np.array(car_model(model).forces(w, car_vector(car))[1]).ravel())
    front, rear = _peak_slip(car.B_f, car.C_f, car.E_f), _peak_slip(car.B_r, car.C_r, car.E_r)
    peaks = np.array([front, rear] if len(alpha) == 2 else [front, front, rear, rear])
    return bool(np.all(alpha <= SLIP_MARGIN * peaks))


LIFT_TOL = 1e-6
"""A wheel whose load (as if it could not lift) is below this share of ``m g / 4`` has lifted: the
steady turns stop there (the grip limit of a tall car is its wheel lift)."""


def _lifted(model: str, w: np.ndarray, car: CarParams) -> bool:
    free = np.array(car_model(model).lift(w, car_vector(car))).ravel()
    return bool(free.min() < -LIFT_TOL * 0.25 * car.m * car.g)


def _newton(model: str, fixed: tuple, q, w_guess: np.ndarray, car: CarParams) -> np.ndarray | None:
    """One rootfinder solve from ``w_guess``; the full trim vector, or None if not acceptable."""
    m = car_model(model)
    free = free_indices(m.n_w, fixed)
    pv = car_vector(car)
    z = np.array(_rootfinder(model, fixed)(w_guess[free], q, pv)).ravel()
    w = np.array(w_guess, dtype=float)
    w[free] = z
    w[list(fixed)] = q
    res = float(np.abs(np.array(m.residual(w, pv))).max())
    return w if _acceptable(model, w, car, res) else None


def _straight(model: str, speed: float, car: CarParams) -> np.ndarray:
    """Trim vector of straight running at ``speed`` (only the throttle is unknown)."""
    n_w = car_model(model).n_w
    w0 = np.zeros(n_w)
    w0[0], w0[4] = speed, 0.05
    w = _newton(model, (0, 1), [speed, 0.0], w0, car)
    if w is None:
        raise BeyondGripLimit(f"the car cannot hold {speed:g} m/s on a straight: the throttle to "
                              f"balance the drag would exceed 1", None)
    return w


def _continue(model: str, fixed: tuple, w_start: np.ndarray, target, car: CarParams,
              min_step: float = 1e-6) -> tuple[np.ndarray | None, np.ndarray]:
    """Continuation of a trim from ``w_start`` (a solution) to ``w[fixed] = target``: the fixed
    values step along the straight line between, each step predicted by the secant through the
    last two solutions (or from the last one), a failing step halved down to ``min_step``.

    Returns ``(w, last)``: the solution at the target (None if not reached) and the last solution."""
    fixed_l = list(fixed)
    start = np.asarray(w_start, float)[fixed_l]
    target = np.asarray(target, float)
    s, w = 0.0, np.array(w_start, float)
    s_prev, w_prev = None, None
    step = 1.0
    while s < 1.0:
        t = min(1.0, s + step)
        q = start + t * (target - start)
        guesses = [w.copy()]
        if w_prev is not None:
            guesses.insert(0, w + (w - w_prev) * ((t - s) / (s - s_prev)))
        sol = None
        for guess in guesses:
            guess[fixed_l] = q
            sol = _newton(model, fixed, q, guess, car)
            if sol is not None:
                break
        if sol is None:
            step *= 0.5
            if step < min_step:
                return None, w
            continue
        s_prev, w_prev, s, w = s, w, t, sol
        step = min(1.0, 2.0 * step)
    return w, w


# ---------------------------------------------------------------- public API
def trim(car: CarParams, speed: float, *, radius: float | None = None, ay: float | None = None,
         model: str = "double-track") -> Trim:
    """Steady turn at ``speed`` (m/s) on ``radius`` (m) or at lateral acceleration ``ay`` (m/s^2,
    ``V^2/R``); positive to the left, ``ay = 0`` (or no radius) is straight running.

    Raises :class:`BeyondGripLimit` (a ``ValueError`` naming the largest lateral acceleration at
    that speed) when no steady turn exists there, ``ValueError`` for a bad argument, and
    :class:`TrimError` if the rootfinder fails within the limit."""
    car_vector(car)
    V = _check_speed(speed)
    if (radius is None) == (ay is None):
        raise ValueError("give exactly one of radius (m) and ay (m/s^2)")
    if radius is not None:
        R = _check_real(radius, "radius (m)")
        if abs(R) <= 0.5 * max(car.track_f, car.track_r):
            raise ValueError(f"radius must exceed half the track ({0.5 * max(car.track_f, car.track_r):g} m), "
                             f"got {R:g} m")
        kappa = 1.0 / R
    else:
        kappa = _check_real(ay, "ay (m/s^2)") / V ** 2
    w_straight = _straight(model, V, car)
    if kappa == 0:
        return _make_trim(model, w_straight, car)
    w, _ = _continue(model, (0, 1), w_straight, np.array([V, kappa]), car)
    if w is not None:
        return _make_trim(model, w, car)
    limit = grip_limit(car, V, model=model)
    if abs(kappa) * V ** 2 > limit.ay_max * (1 - 1e-9):
        raise BeyondGripLimit(
            f"a steady turn at {V:g} m/s with ay = {abs(kappa) * V ** 2:.4g} m/s^2 (radius {1 / abs(kappa):.4g} m) "
            f"is beyond the grip limit: the largest lateral acceleration at {V:g} m/s is "
            f"{limit.ay_max:.4g} m/s^2 (radius {limit.radius:.4g} m, limited by the {limit.binding})", limit)
    raise TrimError(f"no trim found at {V:g} m/s, curvature {kappa:.6g} 1/m although it is within the grip "
                    f"limit ({limit.ay_max:.4g} m/s^2)")


def trim_at_steer(car: CarParams, speed: float, delta: float, *, model: str = "double-track") -> Trim:
    """Steady turn at ``speed`` (m/s) with the road-wheel steer ``delta`` (rad) held: side-slip,
    curvature and throttle unknown (reached by continuation in the steer from straight running)."""
    car_vector(car)
    V = _check_speed(speed)
    d = _check_real(delta, "delta (rad)")
    w_straight = _straight(model, V, car)
    w, last = _continue(model, (0, 3), w_straight, np.array([V, d]), car)
    if w is None:
        raise BeyondGripLimit(f"no steady turn at {V:g} m/s with the steer held at {d:.4g} rad: the largest "
                              f"steer reached is {last[3]:.4g} rad (ay {last[0] ** 2 * last[1]:.4g} m/s^2)", None)
    return _make_trim(model, w, car)


def trims_on_radius(car: CarParams, radius: float, speeds, *, model: str = "double-track") -> list[Trim]:
    """Steady turns on the circle of ``radius`` (m) at each of ``speeds`` (m/s, increasing), each
    reached by continuation in the speed from the last (the first from straight running at its
    speed): the points of a constant-radius handling diagram. Raises :class:`TrimError` naming
    the speed where the continuation loses the branch."""
    car_vector(car)
    R = _check_real(radius, "radius (m)")
    kappa = 1.0 / R
    speeds = [_check_speed(v) for v in speeds]
    trims: list[Trim] = []
    w = _straight(model, speeds[0], car) if speeds else None
    for V in speeds:
        w, _ = _continue(model, (0, 1), w, np.array([V, kappa]), car)
        if w is None:
            raise TrimError(f"the steady turns on {R:g} m lost the branch at {V:.4g} m/s "
                            f"(ay {V ** 2 * kappa:.4g} m/s^2)")
        trims.append(_make_trim(model, w, car))
    return trims


def _binding(model: str, w: np.ndarray, car: CarParams) -> str:
    """What limits the turn ``w``: the throttle at 1, an inner wheel lifted, or the tyres."""
    if w[4] >= 1 - 1e-6:
        return "throttle"
    free = np.array(car_model(model).lift(w, car_vector(car))).ravel()
    if free.min() <= 1e-6 * 0.25 * car.m * car.g:
        return "wheel lift (an inner wheel's load reaches 0)"
    return "tyres"


def _solve_limit(model: str, fixed: tuple, q, objective: int, w0: np.ndarray, car: CarParams,
                 lbx: dict, ubx: dict) -> np.ndarray:
    solver, free = _limit_nlp(model, fixed, objective)
    lb = np.array([lbx.get(i, -np.inf) for i in free])
    ub = np.array([ubx.get(i, np.inf) for i in free])
    n_res = car_model(model).n_w - 2
    lbg = np.zeros(n_res + 4)
    ubg = np.concatenate([np.zeros(n_res), np.full(4, np.inf)])
    sol = solver(x0=np.clip(w0[free], lb, ub), p=np.concatenate([q, car_vector(car)]), lbx=lb, ubx=ub, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    w = np.array(w0, float)
    w[free] = np.array(sol["x"]).ravel()
    w[list(fixed)] = q
    res = float(np.abs(np.array(car_model(model).residual(w, car_vector(car)))).max())
    if not stats["success"] or res > _LIMIT_TOL * 10:
        raise TrimError(f"the grip-limit search did not converge ({stats['return_status']}, residual {res:.2g})")
    return w


def _bounds() -> tuple[dict, dict]:
    """Bounds of the limit search on side-slip and steer (rad) and the throttle."""
    return {2: -1.2, 3: -1.2, 4: -1.0}, {2: 1.2, 3: 1.2, 4: 1.0}


def _approach(model: str, w_start: np.ndarray, target, car: CarParams) -> np.ndarray:
    """The last trim that continuation at fixed ``(V, kappa)`` reaches on its way from
    ``w_start`` to the (unreachable) ``target``: a start for the limit search close to the limit."""
    w, last = _continue(model, (0, 1), w_start, target, car, min_step=1e-4)
    if w is not None:
        raise TrimError(f"steady turns reach {target[0] ** 2 * target[1]:.4g} m/s^2 at {target[0]:.4g} m/s: "
                        f"no grip limit below three times mu g")
    return last


def _limit_from(model: str, fixed: int, q: float, objective: int, w0: np.ndarray, car: CarParams) -> np.ndarray:
    """The limit beyond the near-limit trim ``w0`` (``w[fixed] = q`` held, ``w[objective]`` to be
    maximised). First the throttle's bound: Newton on the trim with the throttle at 1 and
    ``w[objective]`` free, accepted if it lies just beyond ``w0`` on the same branch (within the
    continuation's last failed step); otherwise (the tyre forces peak first) IPOPT from ``w0``."""
    guess = np.array(w0, float)
    guess[4] = 1.0
    w = _newton(model, tuple(sorted((fixed, 4))), guess[sorted((fixed, 4))], guess, car)
    if w is not None and w0[objective] * (1 - 1e-12) <= w[objective] <= w0[objective] * (1 + 2e-3):
        return w
    lbx, ubx = _bounds()
    lbx[objective] = MIN_SPEED if objective == 0 else 0.0
    return _solve_limit(model, (fixed,), [q], objective, w0, car, lbx, ubx)


def _far_ay(car: CarParams) -> float:
    """A lateral acceleration no car of these tyres reaches: 3 mu g (m/s^2)."""
    return 3.0 * car.mu * (1 + car.k_load) * car.g


def grip_limit(car: CarParams, speed: float, *, model: str = "double-track") -> GripLimit:
    """The largest lateral acceleration of a steady (left) turn at ``speed`` (m/s).

    Continuation in the curvature from straight running until no trim is found; from the last
    trim, the limit is the trim with the throttle at 1 just beyond it (Newton) or, where the tyre
    forces peak first, the largest curvature with the throttle in [-1, 1] (IPOPT)."""
    car_vector(car)
    V = _check_speed(speed)
    w0 = _approach(model, _straight(model, V, car), np.array([V, _far_ay(car) / V ** 2]), car)
    w = _limit_from(model, 0, V, 1, w0, car)
    t = _make_trim(model, w, car)
    return GripLimit(speed=V, radius=t.radius, ay_max=t.ay, binding=_binding(model, w, car), trim=t)


def radius_limit(car: CarParams, radius: float, *, model: str = "double-track") -> GripLimit:
    """The largest steady lateral acceleration (and speed) on a circle of ``radius`` (m): the end
    of the constant-radius handling diagram (ISO 4138). Continuation in the speed from
    ``MIN_SPEED`` on that circle until no trim is found, then as :func:`grip_limit`."""
    car_vector(car)
    R = _check_real(radius, "radius (m)")
    if R <= 0.5 * max(car.track_f, car.track_r):
        raise ValueError(f"radius must exceed half the track, got {R:g} m")
    kappa = 1.0 / R
    w, _ = _continue(model, (0, 1), _straight(model, MIN_SPEED, car), np.array([MIN_SPEED, kappa]), car)
    if w is None:
        raise TrimError(f"no steady turn found on the radius {R:g} m at {MIN_SPEED:g} m/s")
    w0 = _approach(model, w, np.array([math.sqrt(_far_ay(car) * R), kappa]), car)
    w = _limit_from(model, 1, kappa, 0, w0, car)
    t = _make_trim(model, w, car)
    return GripLimit(speed=t.speed, radius=R, ay_max=t.ay, binding=_binding(model, w, car), trim=t)
