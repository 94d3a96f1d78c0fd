"""The car's g-g-V envelope by optimisation on the lap-time problem's own model.

At each speed ``v`` the envelope is the set of quasi-steady accelerations the car can hold: the
longitudinal ``ax`` (along the velocity, ``dv/dt``) against the lateral ``ay`` (normal to it,
``v`` times the velocity's turn rate), both in m/s^2 in the path frame. A quasi-steady state holds
the speed's direction accelerations constant: the side-slip ``beta`` and the yaw rate are constant
(``r = ay / v``, ``r_dot = 0``: the yaw moment balanced), so the body-frame state derivatives are
``vx_dot = ax cos(beta)``, ``vy_dot = ax sin(beta)``. The car is :func:`ocp.solver.problem.lap_model`,
the registry's ``car_ocp_forces`` under the lap-time inputs ``[delta, F_drive, F_brake]``, with
everything the lap-time problem constrains: the exact load transfer of ``ax`` and ``ay``
(``lt_residual = 0``), aero drag and downforce, the friction ellipse of every wheel, the peak
slip angles, every wheel on the ground (:data:`ocp.solver.problem.LIFT_MARGIN`), the drive force, brake
force, steering and power limits, and ``v_max`` (no acceleration at the top speed).

Each point is a small NLP (IPOPT through CasADi's ``nlpsol``) over the side-slip, yaw rate, steer,
drive and brake forces and the load-transfer accelerations: first the largest ``|ay|`` (the
cornering limit), then ``ax`` maximised and minimised at each lateral acceleration, marching out
from the straight ahead and warm-started from the neighbouring point. One solver, built once
per process, serves every car, speed and point: the car, the speed and the target are parameters.

::

    import ocp
    from mphub_sym import tum_racecar
    ggv = ocp.ggv_envelope(tum_racecar(), [20.0, 40.0, 60.0])
    print(ggv.envelopes[0].ay_mps2.max())
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from mphub_sym.arguments import ArgumentKindError, whole_number
from mphub_sym.params import CarParams, ParamView, is_real_number

from .problem import LIFT_MARGIN, lap_model, peak_slip_angles

__all__ = ["SCHEMA", "N_LATERAL", "N_SPEEDS", "MAX_LATERAL", "MAX_SPEEDS", "Envelope", "GGV", "GGVError", "ggv_envelope", "default_speeds",
           "check_speeds", "check_car", "steady_state", "SteadyState", "path_accelerations", "lap_transients", "write_ggv", "GGV_FILES", "envelope_at", "distance_outside"]

SCHEMA = "mphub.ggv/1"
N_LATERAL = 40
"""Lateral points of each speed's envelope by default (from the left to the right cornering limit)."""
N_SPEEDS = 7
"""Speeds by default: evenly spaced up to the car's ``v_max``, the lowest ``v_max / N_SPEEDS``."""
MAX_LATERAL = 400
"""Most lateral points per speed (:func:`ggv_envelope`'s ``n_lateral``, ``mphub ggv --points``):
two small NLPs each, a fraction of a second per point."""
MAX_SPEEDS = 200
"""Most speeds of one envelope (:func:`ggv_envelope`, ``mphub ggv --speeds``)."""
GGV_FILES = ("ggv.json", "ggv.csv", "ggv.png")
"""Every name :func:`write_ggv` writes in its folder."""
_COLUMNS = ("v_mps", "ay_mps2", "ax_max_mps2", "ax_min_mps2")
_W = ("beta", "r", "delta", "F_drive/mg", "F_brake/mg", "ax_lt/g", "ay_lt/g")


class GGVError(ValueError):
    """Speeds or a car the envelope cannot be computed for (the message names which and why)."""


@dataclass(frozen=True)
class Envelope:
    """The g-g envelope at one speed: for each lateral acceleration ``ay_mps2`` (ascending, from the
    right-hand to the left-hand cornering limit) the largest and smallest longitudinal
    acceleration ``ax_max_mps2``, ``ax_min_mps2`` (m/s^2, path frame)."""

    v_mps: float
    ay_mps2: np.ndarray
    ax_max_mps2: np.ndarray
    ax_min_mps2: np.ndarray

    def as_dict(self) -> dict:
        return {"v_mps": float(self.v_mps), "ay_mps2": self.ay_mps2.tolist(),
                "ax_max_mps2": self.ax_max_mps2.tolist(), "ax_min_mps2": self.ax_min_mps2.tolist()}


@dataclass(frozen=True)
class GGV:
    """A car's g-g-V envelope: one :class:`Envelope` per speed (ascending)."""

    car: str
    envelopes: tuple
    g_mps2: float

    @property
    def speeds(self) -> np.ndarray:
        return np.array([e.v_mps for e in self.envelopes])

    def as_dict(self) -> dict:
        return {"schema": SCHEMA, "car": self.car, "g_mps2": float(self.g_mps2),
                "envelopes": [e.as_dict() for e in self.envelopes]}

    def csv_text(self) -> str:
        """CSV with a header line ``v_mps,ay_mps2,ax_max_mps2,ax_min_mps2`` and a row per speed and
        lateral point (``pandas.read_csv`` reads it with its defaults)."""
        rows = [",".join(_COLUMNS)]
        for e in self.envelopes:
            rows += [f"{e.v_mps:.9g},{ay:.9g},{hi:.9g},{lo:.9g}"
                     for ay, hi, lo in zip(e.ay_mps2, e.ax_max_mps2, e.ax_min_mps2)]
        return "\n".join(rows) + "\n"


def _turned(a_x, a_y, cos_beta, sin_beta):
    """Body-frame accelerations ``(a_x, a_y)`` turned onto the velocity at side-slip ``beta``:
    ``(a_x cos beta + a_y sin beta, a_y cos beta - a_x sin beta)`` (along it, across it)."""
    return a_x * cos_beta + a_y * sin_beta, a_y * cos_beta - a_x * sin_beta


def _rows(model, w, q):
    """Objective and constraint rows of one quasi-steady point (see the module docstring)."""
    npar = CarParams.size()
    v, target, c_t, c_n = q[0], q[1], q[2], q[3]
    pv, alpha_peak = q[4:4 + npar], q[4 + npar:]
    p = ParamView(CarParams, pv)
    beta, r, delta, fd, fb, axl, ayl = (w[i] for i in range(7))
    mg = p.m * p.g
    cb, sb = ca.cos(beta), ca.sin(beta)
    z = ca.vertcat(v * cb, v * sb, r, 0, 0)
    out = model(z=z, u=ca.vertcat(delta, fd * mg, fb * mg), a_lt=p.g * ca.vertcat(axl, ayl), kappa=0, p=pv)
    a_t, a_n = _turned(axl, ayl, cb, sb)   # in g
    # dz_ds[2] = r_dot / (v cos beta): the yaw acceleration, in g per wheelbase
    yaw = out["dz_ds"][2] * v * cb * p.Iz / (mg * (p.a + p.b))
    g = ca.vertcat(out["lt_residual"] / p.g, yaw, v * r / p.g - a_n, a_n - target, a_t,
                   out["alpha"] / ca.vertcat(alpha_peak[0], alpha_peak[0], alpha_peak[1], alpha_peak[1]),
                   out["fx"] - out["headroom"], out["fx"] + out["headroom"], out["lift"], out["power"])
    return -(c_t * a_t + c_n * a_n), g


@lru_cache(maxsize=None)
def _point_nlp() -> dict:
    """The quasi-steady point as an SX NLP ``{x, p, f, g}`` (built once per process)."""
    w = ca.SX.sym("w", len(_W))
    q = ca.SX.sym("q", 4 + CarParams.size() + 2)
    f, g = _rows(lap_model("exact"), w, q)
    return {"x": w, "p": q, "f": f, "g": g}


_IPOPT = {"print_level": 0, "sb": "yes", "tol": 1e-9, "max_iter": 200}
_WARM = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9, "warm_start_mult_bound_push": 1e-9,
         "warm_start_slack_bound_push": 1e-9, "mu_init": 1e-5}
"""IPOPT's warm start from the neighbouring point's variables and multipliers."""


@lru_cache(maxsize=None)
def _solver(warm: bool) -> ca.Function:
    """The IPOPT solver of every quasi-steady point, from a cold start or (``warm``) from a
    neighbour's solution: one expression graph, built once per process."""
    opts = {"print_time": False, "ipopt": {**_IPOPT, **(_WARM if warm else {})}}
    return ca.nlpsol("ggv_point_warm" if warm else "ggv_point", "ipopt", _point_nlp(), opts)


def _parameters(car: CarParams, alpha_peak, v: float, target: float, c_t: float, c_n: float) -> np.ndarray:
    """The point NLP's parameters ``[v, ay target (g), weight of ax, weight of ay, car, alpha_peak]``."""
    return np.concatenate([[v, target, c_t, c_n], car.vector(), alpha_peak])


def _bounds(car: CarParams, v: float, free_lateral: bool):
    """``(lbx, ubx, lbg, ubg)`` of a point at speed ``v``: the steer, drive and brake limits (forces
    in units of ``m g``), the equalities, no acceleration at ``v_max``, the peak slip angles, the
    friction ellipses, the wheel-lift margin and the power limit; ``free_lateral`` frees the lateral
    target (the cornering limit)."""
    mg = car.m * car.g
    lbx = np.array([-0.5, -np.inf, -car.delta_max, 0.0, 0.0, -np.inf, -np.inf])
    ubx = np.array([0.5, np.inf, car.delta_max, car.F_drive_max / mg, car.F_brake_max / mg, np.inf, np.inf])
    lateral = (-np.inf, np.inf) if free_lateral else (0.0, 0.0)
    lbg = np.concatenate([[0.0, 0.0, 0.0, 0.0, lateral[0], -np.inf], -np.ones(4), np.full(4, -np.inf),
                          np.zeros(4), np.full(4, LIFT_MARGIN), [-np.inf]])
    ubg = np.concatenate([[0.0, 0.0, 0.0, 0.0, lateral[1], np.inf if v < car.v_max else 0.0], np.ones(4),
                          np.zeros(4), np.full(4, np.inf), np.full(4, np.inf),
                          [1.0 if np.isfinite(car.P_max) else np.inf]])
    return lbx, ubx, lbg, ubg


@dataclass
class _Point:
    """One solved point: the variables and multipliers (the next point's warm start) and ``a``,
    the path-frame ``(ax, ay)`` in m/s^2."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    a: tuple


def _solve(car, alpha_peak, v, target, weights, start: _Point | None) -> _Point:
    """Solve one point from ``start`` (warm, with its multipliers) or, if that fails or there is
    none, from the straight ahead; :class:`GGVError` if neither converges."""
    free = target is None
    lbx, ubx, lbg, ubg = _bounds(car, v, free)
    q = _parameters(car, alpha_peak, v, 0.0 if free else target / car.g, *weights)
    tries = ([(_solver(warm=True), {"x0": start.x, "lam_x0": start.lam_x, "lam_g0": start.lam_g})]
             if start is not None else []) + [(_solver(warm=False), {"x0": np.zeros(len(_W))})]
    for solver, guess in tries:
        sol = solver(p=q, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **guess)
        if solver.stats()["success"]:
            x = np.array(sol["x"]).ravel()
            a = _turned(car.g * x[5], car.g * x[6], np.cos(x[0]), np.sin(x[0]))
            return _Point(x, np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel(), a)
    what = "the cornering limit" if free else f"ay = {target:.4g} m/s^2"
    raise GGVError(f"no quasi-steady state found at {v:g} m/s ({what}): IPOPT {solver.stats()['return_status']}")


@dataclass(frozen=True)
class SteadyState:
    """A quasi-steady state of the car at speed ``v_mps``: side-slip ``beta_rad``, yaw rate
    ``r_radps``, steer ``delta_rad``, drive and brake forces ``F_drive_N``, ``F_brake_N`` (the
    lap-time inputs), the path-frame accelerations ``ax_mps2``, ``ay_mps2`` and the body-frame
    accelerations ``a_body_mps2`` that set the load transfer."""

    v_mps: float
    beta_rad: float
    r_radps: float
    delta_rad: float
    F_drive_N: float
    F_brake_N: float
    ax_mps2: float
    ay_mps2: float
    a_body_mps2: tuple

    @property
    def state(self) -> np.ndarray:
        """The registry's car state ``[X, Y, psi, vx, vy, r]`` (position and heading 0)."""
        return np.array([0.0, 0.0, 0.0, self.v_mps * np.cos(self.beta_rad), self.v_mps * np.sin(self.beta_rad),
                         self.r_radps])

    @property
    def inputs(self) -> np.ndarray:
        """The lap-time inputs ``[delta, F_drive, F_brake]``."""
        return np.array([self.delta_rad, self.F_drive_N, self.F_brake_N])


def steady_state(car: CarParams, v: float, ay: float | None = None, extreme: str = "max") -> SteadyState:
    """The quasi-steady state at speed ``v`` (m/s) of the largest (``extreme = "max"``) or smallest
    (``"min"``) longitudinal acceleration at the lateral acceleration ``ay`` (m/s^2), or with
    ``ay = None`` the cornering limit (the largest ``ay``). :class:`GGVError` for a speed outside
    the car's range or where there is none."""
    alpha_peak = check_car(car)
    v = float(check_speeds(car, [v])[0])
    if extreme not in ("max", "min"):
        raise GGVError(f"extreme must be 'max' or 'min', got {extreme!r}")
    weights = (0.0, 1.0) if ay is None else (1.0 if extreme == "max" else -1.0, 0.0)
    point = _solve(car, alpha_peak, v, None if ay is None else float(ay), weights, None)
    beta, r, delta, fd, fb, axl, ayl = point.x
    mg = car.m * car.g
    return SteadyState(v, beta, r, delta, fd * mg, fb * mg, point.a[0], point.a[1], (car.g * axl, car.g * ayl))


def _lateral_shares(n_lateral: int) -> np.ndarray:
    """The shares of the cornering limit ``sin(theta)`` at the angles ``theta >= 0`` of
    ``n_lateral`` evenly spaced from -pi/2 to pi/2 (ascending, the last 1): points denser towards
    the limit, where the envelope turns."""
    step = np.pi / (n_lateral - 1)
    return np.sin(step * (np.arange((n_lateral + 1) // 2) + (0.5 if n_lateral % 2 == 0 else 0.0)))


def _both_sides(values: np.ndarray, sign: float, has_zero: bool) -> np.ndarray:
    """The values at ``ay >= 0`` (ascending) extended to ``ay < 0``: ``sign`` -1 for an odd
    quantity (``ay``), 1 for an even one (``ax``)."""
    mirror = sign * values[::-1]
    return np.concatenate([mirror[:-1] if has_zero else mirror, values])


def _envelope_at(car, alpha_peak, v: float, n_lateral: int) -> Envelope:
    """The envelope at speed ``v``.

    The car is symmetric (left and right wheels alike), so the left turns (``ay >= 0``) are solved
    and mirrored; the cornering limit itself gives the ends (there the largest and smallest ``ax``
    meet), solved from the straight ahead: a warm start from another speed's limit can end on a
    stationary point of another branch. Each of the two sweeps (largest, smallest ``ax``) marches
    out from the straight ahead, each point warm-started from the one before."""
    limit = _solve(car, alpha_peak, v, None, (0.0, 1.0), None)
    ax_limit, ay_limit = limit.a
    shares = _lateral_shares(n_lateral)
    sweeps = []
    for sign in (1.0, -1.0):
        point, values = None, []
        for share in shares[:-1]:
            point = _solve(car, alpha_peak, v, share * ay_limit, (sign, 0.0), point)
            values.append(point.a[0])
        sweeps.append(np.array(values + [ax_limit]))
    zero = n_lateral % 2 == 1
    return Envelope(float(v), _both_sides(shares * ay_limit, -1.0, zero), _both_sides(sweeps[0], 1.0, zero),
                    _both_sides(sweeps[1], 1.0, zero))


def default_speeds(car: CarParams) -> np.ndarray:
    """:data:`N_SPEEDS` speeds evenly spaced up to the car's ``v_max`` (m/s), the lowest ``v_max / N_SPEEDS``."""
    return car.v_max * np.arange(1, N_SPEEDS + 1) / N_SPEEDS


def check_speeds(car: CarParams, speeds) -> np.ndarray:
    """``speeds`` (a speed or a list of them) as an ascending array of at most :data:`MAX_SPEEDS`
    distinct speeds within the car's ``[v_min, v_max]`` (m/s), or :class:`GGVError` naming the first
    that is not; ``TypeError`` (``mphub_sym.arguments.ArgumentKindError``) for what is not numbers
    (a string, a bool)."""
    listed = None if isinstance(speeds, (str, bytes)) else np.atleast_1d(np.asarray(speeds, dtype=object))
    if listed is None or listed.ndim != 1:
        raise ArgumentKindError(f"speeds must be a speed or a list of speeds in m/s, got {speeds!r:.60}")
    if listed.size > MAX_SPEEDS:
        raise GGVError(f"at most {MAX_SPEEDS} speeds (as mphub ggv --speeds), got {listed.size}")
    for x in listed:
        if not is_real_number(x):
            raise ArgumentKindError(f"speeds must be numbers in m/s, got {x!r:.40} in {speeds!r:.60}")
    v = listed.astype(float)
    if v.size == 0:
        raise GGVError("name at least one speed")
    for x in v:
        if not (np.isfinite(x) and car.v_min <= x <= car.v_max):
            raise GGVError(f"speed {x:g} m/s is outside the car's speed range {car.v_min:g} to {car.v_max:g} m/s "
                           f"(its v_min and v_max)")
    if len(np.unique(v)) < v.size:
        raise GGVError(f"speeds list a value twice: {', '.join(f'{x:g}' for x in v)}")
    return np.sort(v)


def check_car(car) -> np.ndarray:
    """The car's peak slip angles (front, rear), or :class:`GGVError` (not a car, no tyre peak)."""
    if not isinstance(car, CarParams):
        raise GGVError(f"car must be a CarParams, got {type(car).__name__}")
    try:
        return peak_slip_angles(car)
    except ValueError as exc:
        raise GGVError(str(exc)) from None


def ggv_envelope(car: CarParams, speeds=None, n_lateral: int = N_LATERAL, car_name: str = "car") -> GGV:
    """The g-g-V envelope of ``car`` (module docstring).

    Parameters
    ----------
    car : the car's parameters. speeds : a speed or a list of at most :data:`MAX_SPEEDS` speeds in
        m/s within the car's ``[v_min, v_max]`` (default :func:`default_speeds`). n_lateral : lateral
        points per speed, 3 to :data:`MAX_LATERAL`, from the right-hand to the left-hand cornering
        limit. car_name : the car's name in the result.

    Raises :class:`GGVError` for speeds, counts or a car it cannot be computed for, and where a point
    has no quasi-steady state; ``TypeError`` for speeds or a count that are not numbers.
    """
    alpha_peak = check_car(car)
    v = default_speeds(car) if speeds is None else check_speeds(car, speeds)
    try:
        n_lateral = whole_number(n_lateral, "n_lateral (lateral points per speed)", 3, MAX_LATERAL,
                                 why="as mphub ggv --points")
    except ArgumentKindError:
        raise
    except ValueError as exc:
        raise GGVError(str(exc)) from None
    return GGV(str(car_name), tuple(_envelope_at(car, alpha_peak, float(speed), int(n_lateral)) for speed in v),
               float(car.g))


def path_accelerations(line) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(v, ax, ay)`` of a :class:`~ocp.racing_line.RacingLine`'s nodes in the envelope's frame:
    the speed (m/s) and its body-frame accelerations turned by the side-slip
    ``beta = atan2(vy, vx)`` onto the velocity (``ax = dv/dt``) and normal to it (m/s^2)."""
    beta = np.arctan2(line.vy_mps, line.vx_mps)
    return (np.hypot(line.vx_mps, line.vy_mps), *_turned(line.ax_mps2, line.ay_mps2, np.cos(beta), np.sin(beta)))


def lap_transients(line, car: CarParams) -> tuple[np.ndarray, np.ndarray]:
    """How far each node of a solved lap is from a quasi-steady state: its yaw acceleration
    ``r_dot`` (rad/s^2, from the registry's ``car_ocp_forces`` at the node's state, inputs and
    accelerations) and ``v beta_dot = ay - v r`` (m/s^2, the part of the lateral acceleration
    that turns the side-slip rather than the car). Both are 0 in the envelope's states."""
    from mphub_sym import car_ocp_forces
    n = line.s_m.size
    zero = np.zeros(n)
    x = np.vstack([zero, zero, zero, line.vx_mps, line.vy_mps, line.r_radps])
    u = np.vstack([line.delta_rad, line.F_drive_N, line.F_brake_N])
    xdot = np.array(car_ocp_forces().map(n)(x, u, np.vstack([line.ax_mps2, line.ay_mps2]), car.vector())[0])
    v, _, ay = path_accelerations(line)
    return xdot[5], ay - v * line.r_radps


def envelope_at(ggv: GGV, v: float) -> Envelope:
    """The envelope at speed ``v`` (m/s) between two computed speeds: each lateral point (a share
    of the cornering limit) and its ``ax`` limits interpolated linearly in speed; outside the
    computed speeds, the nearest one's."""
    speeds = ggv.speeds
    k = int(np.clip(np.searchsorted(speeds, v) - 1, 0, max(len(speeds) - 2, 0)))
    if len(speeds) == 1:
        return ggv.envelopes[0]
    lo, hi = ggv.envelopes[k], ggv.envelopes[k + 1]
    t = float(np.clip((v - lo.v_mps) / (hi.v_mps - lo.v_mps), 0.0, 1.0))
    mix = lambda a, b: (1 - t) * a + t * b   # noqa: E731
    return Envelope(float(v), mix(lo.ay_mps2, hi.ay_mps2), mix(lo.ax_max_mps2, hi.ax_max_mps2),
                    mix(lo.ax_min_mps2, hi.ax_min_mps2))


def _outline(e: Envelope) -> np.ndarray:
    """The envelope's closed outline as ``(ay, ax)`` vertices: the largest ``ax`` left to right,
    the smallest right to left."""
    return np.column_stack([np.concatenate([e.ay_mps2, e.ay_mps2[::-1], e.ay_mps2[:1]]),
                            np.concatenate([e.ax_max_mps2, e.ax_min_mps2[::-1], e.ax_max_mps2[:1]])])


def _distance_to_outline(outline: np.ndarray, point: np.ndarray) -> float:
    a, b = outline[:-1], outline[1:]
    d = b - a
    t = np.clip(np.einsum("ij,ij->i", point - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
    return float(np.min(np.hypot(*(a + t[:, None] * d - point).T)))


def distance_outside(ggv: GGV, v, ax, ay) -> np.ndarray:
    """How far (m/s^2) each point ``(v, ax, ay)`` (path frame) lies outside the envelope at its
    speed (:func:`envelope_at`): 0 inside, else the distance in the g-g plane to the outline."""
    v, ax, ay = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (v, ax, ay))
    out = np.zeros(v.size)
    for i in range(v.size):
        e = envelope_at(ggv, v[i])
        inside = (e.ay_mps2[0] <= ay[i] <= e.ay_mps2[-1]
                  and np.interp(ay[i], e.ay_mps2, e.ax_min_mps2) <= ax[i] <= np.interp(ay[i], e.ay_mps2, e.ax_max_mps2))
        if not inside:
            out[i] = _distance_to_outline(_outline(e), np.array([ay[i], ax[i]]))
    return out
