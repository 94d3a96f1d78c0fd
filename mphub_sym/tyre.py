"""Tyre relations: Pacejka Magic Formula, load-sensitive friction, friction ellipse.

Pure functions of CasADi symbols (SX, MX, DM) or floats. Sign convention: a positive slip angle
gives a positive lateral force.
"""
from __future__ import annotations

from functools import lru_cache

import casadi as ca

__all__ = ["peak_slip_condition", "peak_slip_angle", "peak_slip_angle_derivatives", "mu_effective", "peak_force",
           "ellipse_radius", "magic_formula", "magic_formula_shape", "headroom_fraction", "friction_headroom",
           "smooth_headroom_fraction"]


def mu_effective(Fz, mu, k_load, Fz0):
    """Load-sensitive peak friction ``mu (1 - k_load (Fz/Fz0 - 1))``, floored at 0.

    Parameters
    ----------
    Fz : wheel load in N. mu : friction coefficient at Fz0. k_load : load sensitivity (-).
    Fz0 : nominal load in N.
    """
    # written as c0 - c1 Fz: the parameter-only factors are shared by every wheel and stage, and
    # the generated code multiplies instead of dividing by Fz0 for each wheel load
    return ca.fmax(0, mu * (1 + k_load) - (mu * k_load / Fz0) * Fz)


def peak_force(Fz, mu, k_load, Fz0):
    """Peak tyre force ``D = mu_eff(Fz) Fz`` in N (the radius of the friction circle)."""
    return mu_effective(Fz, mu, k_load, Fz0) * Fz


def ellipse_radius(Fz, mu, k_load, Fz0, load_sensitivity):
    """Radius of a friction ellipse in N, ``mu_eff(s Fz) Fz`` with ``s = load_sensitivity`` in
    [0, 1] (``mu_eff`` is linear in the load away from its floor at 0): 1 gives the peak force (``peak_force``), 0 the
    load-insensitive ``mu_eff(0) Fz`` of optimisers that bound every wheel by ``mu Fz`` whatever
    their tyre's peak (TUM's). Written as the peak force plus ``(1 - s)`` times the difference, so
    that for ``s = 1`` it is the peak force's own expression."""
    peak = peak_force(Fz, mu, k_load, Fz0)
    return peak + (1 - load_sensitivity) * (mu_effective(0, mu, k_load, Fz0) * Fz - peak)


def magic_formula(alpha, D, B, C, E):
    """Pacejka Magic Formula ``D sin(C atan(B a - E (B a - atan(B a))))``.

    Parameters
    ----------
    alpha : slip angle in rad. D : peak force in N. B : stiffness factor in 1/rad.
    C : shape factor (-). E : curvature factor (-).

    Its slope at zero slip, the cornering stiffness, is ``B C D`` (N/rad).
    """
    return D * magic_formula_shape(alpha, B, C, E)


def magic_formula_shape(alpha, B, C, E):
    """The Magic Formula per unit peak force, ``sin(C atan(B a - E (B a - atan(B a))))`` (-): the
    lateral utilisation ``Fy / D`` of the friction circle, independent of the wheel load."""
    Ba = B * alpha
    return ca.sin(C * ca.atan(Ba - E * (Ba - ca.atan(Ba))))


def headroom_fraction(utilisation):
    """Share of the friction ellipse's radius left for longitudinal force at a lateral
    utilisation ``s = Fy / R``: ``sqrt(max(0, 1 - s^2))`` (-)."""
    return ca.sqrt(ca.fmax(0, 1 - utilisation * utilisation))


def friction_headroom(utilisation, R):
    """Longitudinal force (N) still available on a friction ellipse of radius ``R`` (N) at the
    lateral utilisation ``s = Fy / R``: ``R sqrt(max(0, 1 - s^2))``, i.e. ``sqrt(R^2 - Fy^2)``."""
    return R * headroom_fraction(utilisation)


def smooth_headroom_fraction(utilisation, eps):
    """A smooth inner bound of :func:`headroom_fraction` for an optimiser:
    ``sqrt(1 + eps) u / sqrt(u + eps)`` with ``u = max(0, 1 - s^2)`` (-).

    It equals the exact share at ``s = 0`` and ``|s| = 1`` and lies inside it everywhere
    (``u^2 (1 + eps) / (u + eps) <= u`` for ``u <= 1``), by at most about ``0.3 sqrt(eps)`` where
    ``u`` is of the order of ``eps`` (near the Magic Formula's peak); its slope in ``s`` stays
    finite at the peak (``2 sqrt((1 + eps) / eps)``), where the exact share's is infinite. A force
    within it is within the exact ellipse, so the time-domain car gives it unchanged."""
    u = ca.fmax(0, 1 - utilisation * utilisation)
    return ca.sqrt(1 + eps) * u / ca.sqrt(u + eps)


def peak_slip_condition(x, C, E):
    """Zero at the Magic Formula's peak: ``x - E (x - atan x) - tan(pi/(2C))`` with ``x = B alpha``
    (where ``C atan(x - E (x - atan x)) = pi/2``); negative before the peak for ``E <= 1``."""
    return x - E * (x - ca.atan(x)) - ca.tan(ca.pi / (2 * C))


def peak_slip_angle(B: float, C: float, E: float) -> float:
    """Slip angle (rad) at which the Magic Formula peaks, ``alpha* = x*/B`` (numeric, floats only).

    ``sin(C atan(phi))`` with ``phi(x) = x - E (x - atan x)``, ``x = B alpha``, is largest where
    ``C atan(phi) = pi/2``, i.e. ``x* - E (x* - atan x*) = tan(pi / (2C))``. For ``E <= 1``
    ``phi`` increases with ``x``, so the root is unique and is found by bisection to machine
    precision.

    Raises ``ValueError`` when the curve has no peak: ``C <= 1`` (it rises monotonically towards
    ``sin(C pi/2) D``), or ``E = 1`` with ``tan(pi/(2C)) >= pi/2`` (``phi`` stays below ``pi/2``).
    """
    B, C, E = float(B), float(C), float(E)
    if not 0 < B < float("inf"):
        raise ValueError(f"stiffness factor B = {B:g} must be positive")
    if C <= 1:
        raise ValueError(f"shape factor C = {C:g} <= 1: the Magic Formula rises monotonically towards "
                         f"sin(C pi/2) D and has no peak slip angle")
    if E > 1:
        raise ValueError(f"curvature factor E = {E:g} > 1 is outside the Magic Formula's range")
    hi = 1.0
    while peak_slip_condition(hi, C, E) < 0:
        hi *= 2
        if hi > 1e9:
            raise ValueError(f"the Magic Formula with C = {C:g}, E = {E:g} has no peak: "
                             f"x - E (x - atan x) never reaches tan(pi/(2C)) = {-peak_slip_condition(0.0, C, E):.4g}")
    lo = 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if peak_slip_condition(mid, C, E) < 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi) / B


@lru_cache(maxsize=1)
def _peak_slip_partials() -> ca.Function:
    """``(x, [B, C, E]) -> (dR/dx, dR/dtheta, dalpha/dx, dalpha/dtheta)`` of
    ``R = peak_slip_condition`` and ``alpha = x / B`` by CasADi's AD."""
    x, th = ca.SX.sym("x"), ca.SX.sym("theta", 3)
    R, alpha = peak_slip_condition(x, th[1], th[2]), x / th[0]
    return ca.Function("peak_slip_partials", [x, th],
                       [ca.jacobian(R, x), ca.jacobian(R, th), ca.jacobian(alpha, x), ca.jacobian(alpha, th)])


def peak_slip_angle_derivatives(B: float, C: float, E: float) -> tuple[float, float, float]:
    """``(d alpha*/dB, d alpha*/dC, d alpha*/dE)`` of :func:`peak_slip_angle`, by the implicit
    function theorem on :func:`peak_slip_condition` (``dx*/dtheta = -R_theta / R_x``) with the
    partial derivatives from AD."""
    x = peak_slip_angle(B, C, E) * B
    R_x, R_th, a_x, a_th = _peak_slip_partials()(x, [B, C, E])
    return tuple(float(v) for v in ca.vec(a_th - a_x * R_th / R_x).full().ravel())
