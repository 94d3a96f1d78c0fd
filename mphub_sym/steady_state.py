"""Steady-state cornering of the car models, solved with CasADi's Newton rootfinder.

Used by the verification (Ackermann radius, understeer gradient, roll-moment split trend).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .params import CarParams

__all__ = ["steady_turn_at_steer", "steady_steer_at_radius", "cornering_stiffness", "wheelbase_of"]


def _solve(residual, unknowns, guess, what: str) -> np.ndarray:
    f = ca.Function("residual", [unknowns], [residual])
    solver = ca.rootfinder("steady", "newton", f, {"abstol": 1e-13, "max_iter": 100, "error_on_fail": False})
    sol = solver(guess)
    res = np.abs(np.array(f(sol))).max()
    if not np.isfinite(res) or res > 1e-8:
        raise RuntimeError(f"steady state for {what} not found: residual {res:.3g}")
    return np.array(sol).ravel()


def wheelbase_of(p_vec) -> float:
    """The wheelbase ``a + b`` (m) of a car's parameter vector (``CarParams.vector()`` order)."""
    names = CarParams.names()
    p = np.asarray(p_vec, float).ravel()
    return float(p[names.index("a")] + p[names.index("b")])


def steady_turn_at_steer(rhs: ca.Function, vx: float, delta: float, p_vec, guess_r: float | None = None):
    """Steady turn of a car ``rhs(x, u, p)`` at forward speed vx (m/s) and steer delta (rad).

    Unknowns ``(vy, r, thr)`` make ``vx' = vy' = r' = 0``, Newton started from the kinematic
    yaw rate ``vx delta / L`` of the car's own wheelbase (or ``guess_r``). Returns
    ``(vy, r, thr, R)`` with the turn radius ``R = vx / r`` in m."""
    z = ca.SX.sym("z", 3)
    x = ca.vertcat(0, 0, 0, vx, z[0], z[1])
    xdot = rhs(x, ca.vertcat(delta, z[2], 0), p_vec)
    r0 = guess_r if guess_r is not None else vx * delta / wheelbase_of(p_vec)
    vy, r, thr = _solve(xdot[3:6], z, [0.0, r0, 0.05], f"vx = {vx} m/s, delta = {delta} rad")
    return vy, r, thr, vx / r


def steady_steer_at_radius(rhs: ca.Function, vx: float, R: float, p_vec):
    """Steer angle (rad) that holds a steady turn of radius R (m) at speed vx (m/s): unknowns
    ``(vy, delta, thr)`` with ``r = vx / R``, Newton started from the Ackermann steer ``L / R`` of
    the car's own wheelbase. Returns ``(vy, delta, thr)``."""
    z = ca.SX.sym("z", 3)
    x = ca.vertcat(0, 0, 0, vx, z[0], vx / R)
    xdot = rhs(x, ca.vertcat(z[1], z[2], 0), p_vec)
    return tuple(_solve(xdot[3:6], z, [0.0, wheelbase_of(p_vec) / R, 0.05], f"vx = {vx} m/s, R = {R} m"))


def cornering_stiffness(B: float, C: float, D: float) -> float:
    """Cornering stiffness of the Magic Formula at zero slip, ``B C D`` in N/rad."""
    return B * C * D
