"""Aerodynamic drag and downforce, ``F = 1/2 rho C A V^2``.

Pure functions of CasADi symbols or floats. The coefficients ``Cl``, ``Cd`` and ``aero_balance``
the car meets come from its aero map at its wing level (:func:`aero_coefficients`): cubics in
``wing - 0.5`` that are 0 at 0.5, in the logarithms of ``Cl`` and ``Cd`` and in the log-odds of
the balance, so that every level is admissible and a car without a map (every map coefficient
zero) or at wing 0.5 sees exactly its ``Cl``, ``Cd`` and ``aero_balance`` fields.
"""
from __future__ import annotations

import casadi as ca

__all__ = ["dynamic_pressure_area", "drag_force", "downforce", "downforce_split", "AERO_MAP_CENTRE",
           "aero_map_shape", "aero_coefficients", "car_downforce", "car_drag", "car_balance"]

AERO_MAP_CENTRE = 0.5
"""The wing level at which the aero map gives the car's own ``Cl``, ``Cd`` and ``aero_balance``."""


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


def aero_map_shape(c1, c2, c3, wing):
    """The aero map's cubic in ``d = wing - 0.5`` without constant term, ``c1 d + c2 d^2 + c3 d^3``
    (Horner's form, so ``d = 0`` or ``c1 = c2 = c3 = 0`` gives exactly 0). Smooth (C-infinity) in
    ``wing`` and in every coefficient."""
    d = wing - AERO_MAP_CENTRE
    return d * (c1 + d * (c2 + d * c3))


def aero_coefficients(p):
    """``(Cl, Cd, aero_balance)`` of the car ``p`` (``CarParams`` or a ``ParamView``) at its wing
    level ``p.wing``, through its aero map (:func:`aero_map_shape` of the ``*_map1..3`` fields):
    ``Cl exp(shape_Cl)`` and ``Cd exp(shape_Cd)`` (log-cubics: positive at every level, and the
    map scales with the car's ``Cl`` and ``Cd``, its values at wing 0.5), and the balance with
    odds ``b / (1 - b)`` times ``exp(shape_balance)`` (within [0, 1] at every level). At a shape
    of 0 (wing 0.5, or no map) each is the field itself, exactly."""
    e_bal = ca.exp(aero_map_shape(p.balance_map1, p.balance_map2, p.balance_map3, p.wing))
    front = p.aero_balance * e_bal
    return (p.Cl * ca.exp(aero_map_shape(p.Cl_map1, p.Cl_map2, p.Cl_map3, p.wing)),
            p.Cd * ca.exp(aero_map_shape(p.Cd_map1, p.Cd_map2, p.Cd_map3, p.wing)),
            front / (front + (1 - p.aero_balance)))


def car_downforce(vx, vy, p):
    """The downforce of the car ``p`` in N at its wing level (:func:`downforce` with the map's ``Cl``)."""
    return downforce(vx, vy, p.rho, aero_coefficients(p)[0], p.A)


def car_drag(vx, p):
    """The drag of the car ``p`` in N at its wing level (:func:`drag_force` with the map's ``Cd``)."""
    return drag_force(vx, p.rho, aero_coefficients(p)[1], p.A)


def car_balance(p):
    """The front share of the car's downforce at its wing level (the map's ``aero_balance``)."""
    return aero_coefficients(p)[2]
