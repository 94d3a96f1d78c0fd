"""The handling diagram of the steady-state circular test, constant radius (ISO 4138).

On a circle of radius R the speed rises from walking pace to the grip limit; at each speed the
trim gives the steer. The diagram plots ``delta - L/R`` (steer minus Ackermann) against the lateral
acceleration ``ay = V^2/R``; its slope is the understeer gradient (positive: understeer). The
gradient is stated at one lateral acceleration on the linear range, 0.4 g (ISO 4138 gives the
gradient at a stated ``ay``), whatever the points of the curve: the slope of the trim there,
computed exactly by implicit differentiation (``d delta/d ay = (d delta/dV) / (2 V / R)`` with
``dw/dV = -G_w^-1 G_V`` from the residual's AD Jacobian), not by differences of neighbouring points.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..params import CarParams
from .linear import linearise
from .model import car_model, car_vector, free_indices
from .trim import MIN_SPEED, GripLimit, Trim, TrimError, radius_limit, trim, trims_on_radius

__all__ = ["HandlingDiagram", "handling_diagram", "handling_diagrams", "understeer_gradient_at", "understeer_ay",
           "deg_per_g", "share_text", "K_AY_G"]

K_AY_G = 0.4
"""The lateral acceleration of the stated understeer gradient, in units of g: on the linear range
of a car whose limit is above 0.8 g (:func:`understeer_ay`)."""


@dataclass(frozen=True)
class HandlingDiagram:
    """One constant-radius handling curve (SI units, angles in rad).

    ``radius`` (m) and the car's front share of lateral load transfer ``tllt_f``; per point the
    lateral acceleration ``ay`` (m/s^2), ``speed`` (m/s), ``delta``, ``ackermann`` (L/R),
    ``understeer_angle`` (delta - L/R), ``beta`` (side-slip), ``thr``, the axle-mean slip angles
    ``alpha_front``, ``alpha_rear``, the trim ``residual`` and ``max_eig_real``, the largest real
    part of the linearisation's eigenvalues (1/s; positive: the steady turn with steer and throttle
    held is unstable); the last point is the grip limit (``limit``). ``understeer_gradient`` is the
    slope ``d delta / d ay`` (rad per m/s^2) of the steady turn on this radius at the lateral
    acceleration ``understeer_gradient_ay`` (:func:`understeer_ay`: 0.4 g on the linear range),
    independent of the number of points.
    """

    model: str
    radius: float
    tllt_f: float
    ay: np.ndarray
    speed: np.ndarray
    delta: np.ndarray
    ackermann: float
    understeer_angle: np.ndarray
    beta: np.ndarray
    thr: np.ndarray
    alpha_front: np.ndarray
    alpha_rear: np.ndarray
    residual: np.ndarray
    max_eig_real: np.ndarray
    understeer_gradient: float
    understeer_gradient_ay: float
    limit: GripLimit

    COLUMNS = ("ay_m_s2", "speed_m_s", "delta_rad", "ackermann_rad", "understeer_angle_rad", "beta_rad", "thr",
               "alpha_front_rad", "alpha_rear_rad", "residual", "max_eig_real_1_s")

    def table(self) -> np.ndarray:
        """The points as rows of :attr:`COLUMNS`."""
        n = len(self.ay)
        return np.column_stack([self.ay, self.speed, self.delta, np.full(n, self.ackermann), self.understeer_angle,
                                self.beta, self.thr, self.alpha_front, self.alpha_rear, self.residual,
                                self.max_eig_real])

    def as_dict(self) -> dict:
        tab = self.table()
        return {"model": self.model, "radius_m": self.radius, "tllt_f": self.tllt_f,
                "understeer_gradient_rad_per_m_s2": self.understeer_gradient,
                "understeer_gradient_at_ay_m_s2": self.understeer_gradient_ay,
                "limit": self.limit.as_dict(), "n_points": int(len(self.ay)),
                "max_residual": float(np.max(self.residual)),
                "points": {c: tab[:, i].tolist() for i, c in enumerate(self.COLUMNS)}}


@lru_cache(maxsize=None)
def _residual_jacobian(model: str) -> ca.Function:
    """``(w, p) -> dg/dw`` of the trim residual (AD)."""
    m = car_model(model)
    w = ca.SX.sym("w", m.n_w)
    pv = ca.SX.sym("p", CarParams.size())
    return ca.Function("trim_jacobian", [w, pv], [ca.jacobian(m.residual(w, pv), w)])


def understeer_gradient_at(t: Trim, car: CarParams) -> float:
    """``d delta / d ay`` at constant radius through the trim ``t`` (rad per m/s^2), by implicit
    differentiation of the trim residual: ``dz/dV = -G_z^-1 G_V`` in the free variables z."""
    J = np.array(_residual_jacobian(t.model)(np.array(t.w), car_vector(car)))
    free = free_indices(J.shape[1], (0, 1))
    dz_dV = -np.linalg.solve(J[:, free], J[:, 0])
    d_delta_dV = dz_dV[free.index(3)]
    return float(d_delta_dV / (2.0 * t.speed * t.kappa))


def _axle_mean(alpha: tuple) -> tuple[float, float]:
    if len(alpha) == 4:
        return 0.5 * (alpha[0] + alpha[1]), 0.5 * (alpha[2] + alpha[3])
    return alpha[0], alpha[1]


def deg_per_g(K: float, g: float) -> float:
    """An understeer gradient ``K`` in rad per m/s^2 in deg/g, the unit of the printed table and
    the plots (``g`` the car's gravitational acceleration, m/s^2)."""
    return math.degrees(K) * g


def understeer_ay(car: CarParams, ay_max: float) -> float:
    """The lateral acceleration (m/s^2) at which the understeer gradient is stated: ``K_AY_G g``
    (0.4 g), or half the limit ``ay_max`` where that is lower (0.4 g is then not on the linear
    range)."""
    return min(K_AY_G * car.g, 0.5 * ay_max)


def handling_diagram(car: CarParams, radius: float = 40.0, n_points: int = 50, *,
                     model: str = "double-track") -> HandlingDiagram:
    """The constant-radius handling curve of ``car`` on ``radius`` (m) with ``n_points`` points
    evenly spaced in ``ay`` from ``ay_max / n_points`` (or the lateral acceleration at
    ``MIN_SPEED``, whichever is larger) to the grip limit ``ay_max`` on that radius, and the
    understeer gradient at :func:`understeer_ay`."""
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 2:
        raise ValueError(f"n_points must be a whole number of at least 2, got {n_points!r}")
    limit = radius_limit(car, radius, model=model)
    R = limit.radius
    kappa = 1.0 / R
    ay_lo = max(limit.ay_max / n_points, MIN_SPEED ** 2 * kappa)
    ays = np.linspace(ay_lo, limit.ay_max, n_points)
    try:
        trims = trims_on_radius(car, R, np.maximum(np.sqrt(ays[:-1] * R), MIN_SPEED), model=model)
    except TrimError as exc:
        raise TrimError(f"the handling diagram: {exc}; the limit is {limit.ay_max:.4g} m/s^2") from None
    trims.append(limit.trim)
    ay_k = understeer_ay(car, limit.ay_max)
    at_k = trim(car, float(np.sqrt(ay_k * R)), radius=R, model=model)
    alpha = np.array([_axle_mean(t.alpha) for t in trims])
    return HandlingDiagram(
        model=model, radius=R, tllt_f=car.tllt_f, ay=np.array([t.ay for t in trims]),
        speed=np.array([t.speed for t in trims]), delta=np.array([t.delta for t in trims]), ackermann=car.L * kappa,
        understeer_angle=np.array([t.understeer_angle for t in trims]), beta=np.array([t.beta for t in trims]),
        thr=np.array([t.thr for t in trims]), alpha_front=alpha[:, 0], alpha_rear=alpha[:, 1],
        residual=np.array([t.residual for t in trims]),
        max_eig_real=np.array([float(np.max(linearise(car, t).eigenvalues.real)) for t in trims]),
        understeer_gradient=understeer_gradient_at(at_k, car), understeer_gradient_ay=float(at_k.ay),
        limit=limit)


def share_text(tllt_f: float, min_digits: int = 0) -> str:
    """A front share of load transfer as text, with at least ``min_digits`` decimals and as many
    more as tell it apart from every other float (the shortest that reads back to it): ``0.4`` (or
    ``0.40`` with 2 digits), ``0.001``. Distinct shares never share a text, so they never share a
    file name or a key (``f"{s:.2f}"`` gave 0, 0.001 and 0.004 one file)."""
    return np.format_float_positional(float(tllt_f), unique=True, trim="-" if min_digits == 0 else "k",
                                      min_digits=min_digits)


def handling_diagrams(car: CarParams, radius: float = 40.0, shares=None, n_points: int = 50, *,
                      model: str = "double-track") -> list[HandlingDiagram]:
    """Handling curves with the front share of lateral load transfer ``tllt_f`` varied (default:
    the car's own and 0.2 either side, within [0, 1])."""
    if shares is None:
        shares = sorted({min(1.0, max(0.0, round(car.tllt_f + d, 12))) for d in (-0.2, 0.0, 0.2)})
    return [handling_diagram(car.replace(tllt_f=float(s)), radius, n_points, model=model) for s in shares]
