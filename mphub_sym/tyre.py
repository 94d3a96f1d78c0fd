"""Tyre relations: Pacejka Magic Formula, load-sensitive friction, friction ellipse.

Pure functions of CasADi symbols (SX, MX, DM) or floats. Sign convention: a positive slip angle
gives a positive lateral force.
"""
from __future__ import annotations

import casadi as ca

__all__ = ["mu_effective", "peak_force", "magic_formula", "friction_ellipse_headroom"]


def mu_effective(Fz, mu, k_load, Fz0):
    """Load-sensitive peak friction ``mu (1 - k_load (Fz/Fz0 - 1))``, floored at 0.

    Parameters
    ----------
    Fz : wheel load in N. mu : friction coefficient at Fz0. k_load : load sensitivity (-).
    Fz0 : nominal load in N.
    """
    return ca.fmax(0, mu * (1 - k_load * (Fz / Fz0 - 1)))


def peak_force(Fz, mu, k_load, Fz0):
    """Peak tyre force ``D = mu_eff(Fz) Fz`` in N (the radius of the friction circle)."""
    return mu_effective(Fz, mu, k_load, Fz0) * Fz


def magic_formula(alpha, D, B, C, E):
    """Pacejka Magic Formula ``D sin(C atan(B a - E (B a - atan(B a))))``.

    Parameters
    ----------
    alpha : slip angle in rad. D : peak force in N. B : stiffness factor in 1/rad.
    C : shape factor (-). E : curvature factor (-).

    Its slope at zero slip, the cornering stiffness, is ``B C D`` (N/rad).
    """
    Ba = B * alpha
    return D * ca.sin(C * ca.atan(Ba - E * (Ba - ca.atan(Ba))))


def friction_ellipse_headroom(D, Fy):
    """Longitudinal force still available on the friction circle of radius D given the lateral
    force Fy: ``sqrt(max(0, D^2 - Fy^2))`` in N."""
    return ca.sqrt(ca.fmax(0, D * D - Fy * Fy))
