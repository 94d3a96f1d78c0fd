"""Modal moving-load model of a simply-supported Euler–Bernoulli span, and a viaduct of spans.

Modes ``phi_n(x) = sin(n pi x / L)``, circular frequencies ``w_n = (n pi / L)^2 sqrt(EI / mbar)``,
modal mass ``mbar L / 2``, modal force ``P sin(n pi a / L)`` for a point load P at ``a`` on the span
(zero off the span). Each mode obeys ``q'' + 2 zeta w_n q' + w_n^2 q = P phi_n(a) / (mbar L / 2)``.
The state of one span is ``[q_1..q_N, q'_1..q'_N]`` (m, m/s); a viaduct stacks its spans.
Pure functions of CasADi symbols or floats.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["mode_wavenumber", "modal_frequency", "modal_mass", "mode_shape", "modal_force",
           "span_rhs", "viaduct_rhs", "deflection", "bending_moment"]


def mode_wavenumber(n: int, pb):
    """``n pi / L`` in 1/m."""
    return n * np.pi / pb.L


def modal_frequency(n: int, pb):
    """Circular frequency of mode n in rad/s, ``(n pi / L)^2 sqrt(EI / mbar)``."""
    return mode_wavenumber(n, pb) ** 2 * ca.sqrt(pb.EI / pb.mbar)


def modal_mass(pb):
    """Modal mass of every mode, ``mbar L / 2`` in kg."""
    return 0.5 * pb.mbar * pb.L


def mode_shape(n: int, xpos, pb):
    """``sin(n pi x / L)``."""
    return ca.sin(mode_wavenumber(n, pb) * xpos)


def modal_force(n: int, P, a, pb):
    """Generalised force of mode n in N from a point load P (N) at a (m): ``P sin(n pi a/L)`` on the
    span ``0 <= a <= L``, zero off it."""
    on_span = ca.logic_and(a >= 0, a <= pb.L)
    return ca.if_else(on_span, P * mode_shape(n, a, pb), 0)


def span_rhs(z, a, P, pb, n_modes: int):
    """Derivative of one span's modal state ``z = [q; q']`` under a load P at position a."""
    q, qd = z[:n_modes], z[n_modes:2 * n_modes]
    acc = []
    for k in range(n_modes):
        n = k + 1
        w = modal_frequency(n, pb)
        acc.append(modal_force(n, P, a, pb) / modal_mass(pb) - 2 * pb.zeta * w * qd[k] - w * w * q[k])
    return ca.vertcat(qd, *acc)


def viaduct_rhs(z, s, P, pb, n_modes: int, n_spans: int):
    """Derivative of a viaduct of ``n_spans`` equal spans; the load P stands at arc length s (m)
    from the viaduct's start, so span k sees it at ``s - k L``."""
    per = 2 * n_modes
    return ca.vertcat(*[span_rhs(z[k * per:(k + 1) * per], s - k * pb.L, P, pb, n_modes)
                        for k in range(n_spans)])


def deflection(q, xpos, pb):
    """Deflection ``w(x) = sum q_n sin(n pi x / L)`` in m (positive downwards, along the load)."""
    return sum(q[k] * mode_shape(k + 1, xpos, pb) for k in range(q.shape[0]))


def bending_moment(q, xpos, pb):
    """Bending moment in N m, sagging positive: ``M = EI w''`` with w measured upwards, i.e.
    ``M = EI sum q_n (n pi/L)^2 sin(n pi x/L)`` for the downward modal deflection used here
    (a mid-span load P gives ``M(L/2) -> P L / 4``)."""
    return pb.EI * sum(q[k] * mode_wavenumber(k + 1, pb) ** 2 * mode_shape(k + 1, xpos, pb)
                       for k in range(q.shape[0]))
