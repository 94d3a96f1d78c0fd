"""Independent numpy references for the modal bridge: a Hermite-cubic beam FEM, Frýba's
closed-form moving-force solution and the closed-form static modal series.

References
----------
L. Frýba, *Vibration of Solids and Structures under Moving Loads*, 3rd ed., Thomas Telford, 1999,
ch. 1 (simply-supported beam under a constant moving force, damped modal series).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

from .params import BridgeParams

__all__ = ["fem_simply_supported_frequencies", "fryba_modal_response", "fryba_midspan_deflection",
           "fryba_dynamic_amplification", "static_midspan_deflection_series", "static_midspan_moment_series"]


def _hermite_element(EI: float, mbar: float, le: float) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness and consistent mass matrices of one Euler–Bernoulli Hermite-cubic element
    (dofs w1, theta1, w2, theta2)."""
    l = le
    k = EI / l ** 3 * np.array([[12, 6 * l, -12, 6 * l],
                                [6 * l, 4 * l * l, -6 * l, 2 * l * l],
                                [-12, -6 * l, 12, -6 * l],
                                [6 * l, 2 * l * l, -6 * l, 4 * l * l]])
    m = mbar * l / 420 * np.array([[156, 22 * l, 54, -13 * l],
                                   [22 * l, 4 * l * l, 13 * l, -3 * l * l],
                                   [54, 13 * l, 156, -22 * l],
                                   [-13 * l, -3 * l * l, -22 * l, 4 * l * l]])
    return k, m


def fem_simply_supported_frequencies(pb: BridgeParams, n_elements: int = 40, n_modes: int = 6) -> np.ndarray:
    """Circular frequencies (rad/s) of the lowest ``n_modes`` bending modes of a simply-supported
    span by a Hermite-cubic FEM with consistent mass (generalised symmetric eigenproblem)."""
    n_dof = 2 * (n_elements + 1)
    K = np.zeros((n_dof, n_dof))
    M = np.zeros((n_dof, n_dof))
    ke, me = _hermite_element(pb.EI, pb.mbar, pb.L / n_elements)
    for e in range(n_elements):
        idx = slice(2 * e, 2 * e + 4)
        K[idx, idx] += ke
        M[idx, idx] += me
    free = [i for i in range(n_dof) if i not in (0, n_dof - 2)]  # w = 0 at both supports
    w2 = scipy.linalg.eigh(K[np.ix_(free, free)], M[np.ix_(free, free)], eigvals_only=True)
    return np.sqrt(np.sort(w2)[:n_modes])


def fryba_modal_response(n: int, P: float, v: float, pb: BridgeParams, t: np.ndarray) -> np.ndarray:
    """Closed-form modal coordinate ``q_n(t)`` (m) of a constant force P (N) entering the span at
    t = 0 with speed v (m/s), from rest: ``q'' + 2 zeta w q' + w^2 q = (2P/(mbar L)) sin(n pi v t/L)``
    while the force is on the span, then damped free vibration after it leaves at ``t = L/v``."""
    t = np.asarray(t, dtype=float)
    w = pb.omega(n)
    zeta = pb.zeta
    wd = w * np.sqrt(1 - zeta ** 2)
    Om = n * np.pi * v / pb.L
    F0 = 2 * P / (pb.mbar * pb.L)
    H = F0 / (w ** 2 - Om ** 2 + 2j * zeta * w * Om)

    def forced(tt):
        qp = np.imag(H * np.exp(1j * Om * tt))
        qp0, qdp0 = np.imag(H), Om * np.real(H)
        C = -qp0
        D = (-qdp0 + zeta * w * C) / wd
        env = np.exp(-zeta * w * tt)
        q = qp + env * (C * np.cos(wd * tt) + D * np.sin(wd * tt))
        qd = (Om * np.real(H * np.exp(1j * Om * tt))
              + env * ((-zeta * w * C + wd * D) * np.cos(wd * tt) + (-zeta * w * D - wd * C) * np.sin(wd * tt)))
        return q, qd

    t_exit = pb.L / v
    q, _ = forced(np.minimum(t, t_exit))
    q_exit, qd_exit = forced(np.array(t_exit))
    tau = np.maximum(t - t_exit, 0.0)   # the free vibration is only used after the exit
    C, D = q_exit, (qd_exit + zeta * w * q_exit) / wd
    free = np.exp(-zeta * w * tau) * (C * np.cos(wd * tau) + D * np.sin(wd * tau))
    return np.where(t <= t_exit, q, free)


def fryba_midspan_deflection(P: float, v: float, pb: BridgeParams, t: np.ndarray, n_modes: int) -> np.ndarray:
    """Mid-span deflection (m, positive down) of Frýba's series truncated at ``n_modes``."""
    return sum(fryba_modal_response(n, P, v, pb, t) * np.sin(n * np.pi / 2) for n in range(1, n_modes + 1))


def fryba_dynamic_amplification(P: float, v: float, pb: BridgeParams, n_modes: int = 6, tail: float = 0.5,
                                n_samples: int = 200_001) -> float:
    """Dynamic amplification of one crossing by Frýba's series: the largest ``|w_mid|`` over the
    crossing and ``tail`` crossing times after it (sampled at ``n_samples`` instants) over the
    exact static ``P L^3 / 48 EI``."""
    t = np.linspace(0.0, pb.L / v * (1 + tail), n_samples)
    return float(np.abs(fryba_midspan_deflection(P, v, pb, t, n_modes)).max() / (P * pb.L ** 3 / (48.0 * pb.EI)))


def static_midspan_deflection_series(P: float, pb: BridgeParams, n_modes: int) -> float:
    """Mid-span deflection (m) of the modal series truncated at ``n_modes`` under a static mid-span
    load P: each mode's static response ``q_n = P sin(n pi/2) / (mbar L/2 w_n^2)`` gives
    ``w = (2 P L^3 / (pi^4 EI)) sum_n sin^2(n pi/2) / n^4``, which tends to ``P L^3 / 48 EI``
    (``sum over odd n of n^-4 = pi^4 / 96``)."""
    n = np.arange(1, n_modes + 1)
    return float(2 * P * pb.L ** 3 / (np.pi ** 4 * pb.EI) * np.sum(np.sin(n * np.pi / 2) ** 2 / n ** 4))


def static_midspan_moment_series(P: float, pb: BridgeParams, n_modes: int) -> float:
    """Mid-span sagging moment (N m) of the static modal series truncated at ``n_modes`` under a
    mid-span load P: ``M = (2 P L / pi^2) sum_n sin^2(n pi/2) / n^2``, which tends to ``P L / 4``
    (``sum over odd n of n^-2 = pi^2 / 8``)."""
    n = np.arange(1, n_modes + 1)
    return float(2 * P * pb.L / np.pi ** 2 * np.sum(np.sin(n * np.pi / 2) ** 2 / n ** 2))
