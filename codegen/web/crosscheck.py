"""Reference values that the page checks its generated physics against (``crosscheck.js``).

At build time the registry Functions are evaluated by CasADi on fixed inputs; the page runs the
same inputs through the generated JavaScript and reports the largest difference in
``window.mphub.crosscheck``.
"""
from __future__ import annotations

import numpy as np

from mphub_sym import DT, registry

__all__ = ["varied_inputs", "crosscheck_data", "N_CROSSCHECK_STEPS", "CROSSCHECK_TOL"]

N_CROSSCHECK_STEPS = 5000
"""Closed-loop car steps checked in the browser."""
CROSSCHECK_TOL = 1e-11
"""Largest admitted difference, scaled by ``max(1, |reference|)``: a tolerance that holds on any
engine whose Math functions are within an ulp (ECMAScript does not require them to be correctly
rounded). Measured: 0 to 4e-13 over the 5,000 closed-loop steps and the diagnostics on Chromium 156
and node 20, 1.3e-12 with every transcendental Math result one ulp off (the friction-ellipse
headroom near the ellipse's edge); docs/verification.md."""


def varied_inputs(n: int = N_CROSSCHECK_STEPS, seed: int = 0) -> np.ndarray:
    """Demo inputs ``[delta, thr, hb]`` (3 x n): standstill, launch, steering sweeps, a handbrake
    turn, random pedal and steer, braking to a stop and reversing."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    U = np.zeros((3, n))
    U[0] = 0.25 * np.sin(0.7 * t) * np.sin(0.13 * t)
    U[1] = np.clip(0.9 * np.sin(0.21 * t + 0.3), -1, 1)
    U[:, :150] = 0.0
    hb = (t > 9.0) & (t < 11.5)
    U[2, hb] = 1.0
    U[0, hb] = 0.4
    seg = (t > 14.0) & (t < 16.0)
    U[0, seg] = rng.uniform(-0.5, 0.5, seg.sum())
    U[1, seg] = rng.uniform(-1, 1, seg.sum())
    U[2, seg] = rng.uniform(0, 1, seg.sum())
    U[1, (t > 17.0) & (t < 20.0)] = -1.0
    return U


def _rows(a) -> list:
    return np.asarray(a, dtype=float).tolist()


def crosscheck_data(car_vector, bridge_vector, n_steps: int = N_CROSSCHECK_STEPS,
                    n_coupled: int = 1000, n_diag: int = 60) -> dict:
    """Inputs and CasADi outputs for the in-browser check.

    Returns a dict with ``car_step`` (x0, U as n x 3, X as n x 6 after each step), ``coupled_step``
    (a car crossing the viaduct: x0, U, the position s per step, X and Z) and ``car_diagnostics``
    (states, inputs, every output flattened column-major).
    """
    car_vector, bridge_vector = np.asarray(car_vector, float), np.asarray(bridge_vector, float)
    U = varied_inputs(n_steps)
    x0 = np.zeros(6)
    X = np.array(registry.car_rollout(n_steps)(x0, U, car_vector))
    cs = registry.coupled_step()
    nz = cs.size1_in(3)
    xc, zc = np.array([0.0, 0.0, 0.0, 40.0, 0.0, 0.0]), np.zeros(nz)
    Uc = U[:, 1000:1000 + n_coupled].copy()
    Uc[1] = np.clip(Uc[1], 0, 0.2)
    S = -10.0 + 140.0 * np.arange(n_coupled) / n_coupled
    Xc, Zc = [], []
    for k in range(n_coupled):
        xn, _, zn = cs(xc, Uc[:, k], S[k], zc, car_vector, bridge_vector)
        xc, zc = np.array(xn).ravel(), np.array(zn).ravel()
        Xc.append(xc)
        Zc.append(zc)
    rng = np.random.default_rng(11)
    Xd = np.column_stack([rng.uniform(-50, 50, n_diag), rng.uniform(-50, 50, n_diag),
                          rng.uniform(-3, 3, n_diag), rng.uniform(-2, 70, n_diag),
                          rng.uniform(-4, 4, n_diag), rng.uniform(-1.5, 1.5, n_diag)])
    Xd[:5, 3:] = 0.0
    Ud = np.column_stack([rng.uniform(-0.6, 0.6, n_diag), rng.uniform(-1, 1, n_diag),
                          rng.uniform(0, 1, n_diag)])
    Ud[5:10, 2] = 1.0
    diag = registry.car_diagnostics()
    D = [[np.array(o).ravel(order="F").tolist() for o in diag(Xd[i], Ud[i], car_vector)]
         for i in range(n_diag)]
    return {
        "tolerance": CROSSCHECK_TOL,
        "car_step": {"x0": _rows(x0), "U": _rows(U.T), "X": _rows(X.T)},
        "coupled_step": {"x0": [0.0, 0.0, 0.0, 40.0, 0.0, 0.0], "U": _rows(Uc.T), "s": _rows(S),
                         "X": _rows(Xc), "Z": _rows(Zc)},
        "car_diagnostics": {"names": [diag.name_out(i) for i in range(diag.n_out())],
                            "X": _rows(Xd), "U": _rows(Ud), "out": D},
    }
