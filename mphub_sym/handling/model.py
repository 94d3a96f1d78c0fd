"""The two car models seen by the handling analysis: body equations, trim residual, diagnostics.

A *trim* is steady circular motion: constant ground speed ``V`` (m/s) on a circle of curvature
``kappa = 1/R`` (1/m, positive to the left), yaw rate ``r = V kappa``, side-slip ``beta`` (rad), so
``vx = V cos(beta)``, ``vy = V sin(beta)``. Its variables are

    w = [V, kappa, beta, delta, thr]            (bicycle)
    w = [V, kappa, beta, delta, thr, ax, ay]    (double-track: the accelerations that set the
                                                 load transfer, m/s^2)

and its residual is the body part of the state derivative, ``[vx', vy', r']``, plus for the
double-track the residual of the exact load-transfer equation (the accelerations the tyre forces
produce minus those the loads were computed with). Every trim fixes two of ``V, kappa, delta``
and solves ``residual = 0`` for the others.

The double-track car is the registry's car with the demo actuator layer ``[delta, thr, hb]``
(``mphub_sym.car.double_track`` with ``demo_longitudinal_forces``), but with the load transfer
set by the accelerations as unknowns (``double_track(..., accel=(ax, ay))``) instead of the
explicit model's 4 fixed-point iterations: the algebraic equation holds exactly. The bicycle is
the registry's ``bicycle_rhs``. Nothing here rewrites a wheel load, a tyre force or the actuator
layer.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .. import registry
from ..bicycle import axle_slip_angles, bicycle_axle_forces, bicycle_wheel_loads
from ..aero import downforce
from ..car import WHEELS, demo_forces, free_wheel_loads, newton_euler
from ..params import CarParams

__all__ = ["MODELS", "Model", "car_model", "car_vector", "free_indices", "W_NAMES", "BODY_STATES", "BODY_INPUTS"]

MODELS = ("double-track", "bicycle")
W_NAMES = ("V", "kappa", "beta", "delta", "thr", "ax_lt", "ay_lt")
"""Names of the trim variables (the last two only for the double-track)."""
BODY_STATES = ("vx", "vy", "r")
BODY_INPUTS = ("delta", "thr")

_OPTS = {"cse": True}


def free_indices(n_w: int, fixed: tuple) -> list[int]:
    """Indices of the trim variables that are not ``fixed`` (in the order of :data:`W_NAMES`)."""
    return [i for i in range(n_w) if i not in fixed]


@lru_cache(maxsize=64)
def _cached_vector(car: CarParams) -> np.ndarray:
    v = car.vector()
    v.setflags(write=False)
    return v


def car_vector(car: CarParams) -> np.ndarray:
    """``car.vector()``, read-only and built once per parameter set (every solve asks for it);
    ``TypeError`` unless ``car`` is a :class:`~mphub_sym.params.CarParams`."""
    if not isinstance(car, CarParams):
        raise TypeError(f"car must be a CarParams, got {type(car).__name__}")
    return _cached_vector(car)


@dataclass(frozen=True)
class Model:
    """One car model as the handling analysis uses it (all Functions take the car vector ``p``).

    Attributes
    ----------
    name : ``"double-track"`` or ``"bicycle"``.
    n_w : number of trim variables (7 or 5). n_alg : algebraic variables (2 or 0).
    residual : ``(w, p) -> g``, the trim residual (``n_w - 2`` entries, SI units).
    body : ``(xb, u, a, p) -> (f, g)``: ``f = [vx', vy', r']`` of the body states ``xb = [vx, vy,
        r]`` under ``u = [delta, thr, hb]`` with the load transfer set by ``a`` (2 entries; the
        bicycle ignores it), and ``g`` the load-transfer residual (0 entries for the bicycle).
    forces : ``(w, p) ->`` per wheel (axle) ``Fz, alpha, Fx, Fy`` at a trim.
    wheels : names of the force entries.
    lift : ``(w, p) -> Fz_free``: the four wheel loads at a trim as if no wheel could lift
        (:func:`mphub_sym.car.free_wheel_loads`; negative where a wheel has lifted).
    """

    name: str
    n_w: int
    n_alg: int
    residual: ca.Function
    body: ca.Function
    forces: ca.Function
    wheels: tuple
    lift: ca.Function


def _trim_state(w):
    """Full state ``[X, Y, psi, vx, vy, r]`` of the trim variables (position and heading 0)."""
    V, kappa, beta = w[0], w[1], w[2]
    return ca.vertcat(0, 0, 0, V * ca.cos(beta), V * ca.sin(beta), V * kappa)


def _state_of_body(xb):
    return ca.vertcat(0, 0, 0, xb[0], xb[1], xb[2])


def _demo_forces_exact(x, u, a, p):
    """The double-track car's forces under the demo layer, load transfer set by ``a = [ax, ay]``."""
    return demo_forces(x, u, p, accel=(a[0], a[1]))


def _double_track_body(xb, u, a, p):
    x = _state_of_body(xb)
    w = _demo_forces_exact(x, u, a, p)
    f = newton_euler(x, w.ax, w.ay, w.Mz, p)[3:]
    return f, ca.vertcat(w.lt_residual_ax, w.lt_residual_ay), w


def _bicycle_body(xb, u, a, pv):
    f = registry.bicycle_rhs_function()(_state_of_body(xb), u, pv)[3:]
    return f, ca.SX(0, 1)


def _trim_inputs(w):
    return ca.vertcat(w[3], w[4], 0)


@lru_cache(maxsize=None)
def _double_track_model() -> Model:
    pv, p = CarParams.symbolic("p")
    w = ca.SX.sym("w", 7)
    xb, u, a = ca.SX.sym("xb", 3), ca.SX.sym("u", 3), ca.SX.sym("a", 2)
    f, g, _ = _double_track_body(xb, u, a, p)
    body = ca.Function("double_track_body", [xb, u, a, pv], [f, g], ["xb", "u", "a", "p"], ["f", "g"], _OPTS)
    x = _trim_state(w)
    ft, gt, wf = _double_track_body(x[3:], _trim_inputs(w), w[5:7], p)
    residual = ca.Function("double_track_trim_residual", [w, pv], [ca.vertcat(ft, gt)], ["w", "p"], ["g"], _OPTS)
    forces = ca.Function("double_track_trim_forces", [w, pv],
                         [ca.vertcat(*wf.Fz), ca.vertcat(*wf.alpha), ca.vertcat(*wf.Fx), ca.vertcat(*wf.Fy)],
                         ["w", "p"], ["Fz", "alpha", "Fx", "Fy"], _OPTS)
    lift = ca.Function("double_track_trim_free_loads", [w, pv],
                       [ca.vertcat(*free_wheel_loads(w[5], w[6], downforce(x[3], x[4], p.rho, p.Cl, p.A), p))],
                       ["w", "p"], ["Fz_free"], _OPTS)
    return Model("double-track", 7, 2, residual, body, forces, WHEELS, lift)


def _bicycle_axle_loads(x, p):
    """Front and rear axle loads in N: the sums of the bicycle's own wheel loads."""
    Fz = bicycle_wheel_loads(x[3], x[4], p)
    return Fz[0] + Fz[1], Fz[2] + Fz[3]


@lru_cache(maxsize=None)
def _bicycle_model() -> Model:
    pv, p = CarParams.symbolic("p")
    w = ca.SX.sym("w", 5)
    xb, u, a = ca.SX.sym("xb", 3), ca.SX.sym("u", 3), ca.SX.sym("a", 2)
    f, g = _bicycle_body(xb, u, a, pv)
    body = ca.Function("bicycle_body", [xb, u, a, pv], [f, g], ["xb", "u", "a", "p"], ["f", "g"], _OPTS)
    x = _trim_state(w)
    u_t = _trim_inputs(w)
    ft, _ = _bicycle_body(x[3:], u_t, a, pv)
    residual = ca.Function("bicycle_trim_residual", [w, pv], [ft], ["w", "p"], ["g"], _OPTS)
    Fx_r, Fy_f, Fy_r, _drag = bicycle_axle_forces(x, u_t, p)
    alpha_f, alpha_r = axle_slip_angles(x[3], x[4], x[5], w[3], p)
    forces = ca.Function("bicycle_trim_forces", [w, pv],
                         [ca.vertcat(*_bicycle_axle_loads(x, p)), ca.vertcat(alpha_f, alpha_r),
                          ca.vertcat(0, Fx_r), ca.vertcat(Fy_f, Fy_r)],
                         ["w", "p"], ["Fz", "alpha", "Fx", "Fy"], _OPTS)
    lift = ca.Function("bicycle_trim_free_loads", [w, pv], [ca.vertcat(*bicycle_wheel_loads(x[3], x[4], p))],
                       ["w", "p"], ["Fz_free"], _OPTS)
    return Model("bicycle", 5, 0, residual, body, forces, ("front axle", "rear axle"), lift)


def car_model(name: str) -> Model:
    """The model ``"double-track"`` or ``"bicycle"`` (built once)."""
    if name == "double-track":
        return _double_track_model()
    if name == "bicycle":
        return _bicycle_model()
    raise ValueError(f"unknown model {name!r}: choose one of {', '.join(MODELS)}")
