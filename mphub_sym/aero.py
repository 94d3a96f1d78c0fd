"""Aerodynamic drag and downforce, ``F = 1/2 rho C A V^2``.

Pure functions of CasADi symbols or floats.
"""
from __future__ import annotations

import casadi as ca

__all__ = ["dynamic_pressure_area", "drag_force", "downforce", "downforce_split"]


def dynamic_pressure_area(rho, A):
    """``1/2 rho A`` in kg/m: multiply by ``C V^2`` to get a force in N."""
    return 0.5 * rho * A


def drag_force(vx, rho, Cd, A):
    """Drag along the body x axis, ``1/2 rho Cd A vx |vx|`` in N (opposes the motion)."""
    return dynamic_pressure_area(rho, A) * Cd * vx * ca.fabs(vx)


def downforce(vx, vy, rho, Cl, A):
    """Downforce ``1/2 rho Cl A (vx^2 + vy^2)`` in N (pushes the car onto the road)."""
    return dynamic_pressure_area(rho, A) * Cl * (vx * vx + vy * vy)


def downforce_split(F_down, balance):
    """Front and rear axle shares of the downforce, ``(balance F, (1 - balance) F)``."""
    return balance * F_down, (1 - balance) * F_down
