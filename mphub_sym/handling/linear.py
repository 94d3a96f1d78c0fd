"""Linearisation at a trim, and the linear car against speed (root locus, gains, critical speed).

The body states are ``xb = [vx, vy, r]`` and the inputs ``[delta, thr]`` (the handbrake held off).
``A = df/dxb`` and ``B = df/du`` come from ``ca.jacobian`` of the body equations. For the
double-track car the load transfer is set by the accelerations ``a = [ax, ay]``, which satisfy the
algebraic equation ``g(xb, u, a) = 0`` exactly; they are eliminated by the implicit-function
theorem, ``A = f_x - f_a g_a^-1 g_x`` (and likewise B), so the linear model is that of the exact
load transfer.

At straight running the car's left-right symmetry decouples ``vx`` from the lateral pair
``(vy, r)`` exactly, and the lateral block gives the textbook figures: the damping
``zeta = -tr(A_lat) / (2 sqrt(det A_lat))``, the yaw natural frequency ``wn = sqrt(det A_lat)``
where the mode oscillates (``zeta < 1``: complex eigenvalues; an overdamped mode has two real time
constants and no frequency), the steady-state gains ``r/delta`` and ``beta/delta = (vy/V)/delta``
from ``-A_lat^-1 B_lat`` (throttle held), and the understeer gradient from the yaw-rate gain,
``K = (V / (r/delta) - L) / V^2``. The characteristic
speed (understeer) is where ``K V^2 = L`` (the yaw-rate gain is ``V / 2L``; ``sqrt(L/K)`` for a
constant K); the critical speed (oversteer) is where an eigenvalue of ``A_lat`` crosses zero.
Both are bracketed on the speed grid and refined by Brent's method.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from ..params import CarParams
from .model import BODY_INPUTS, BODY_STATES, car_model, car_vector
from .trim import Trim, trim

__all__ = ["Linearisation", "LinearFigures", "SpeedSweep", "linearise", "linear_figures", "speed_sweep"]


@dataclass(frozen=True)
class Linearisation:
    """``d xb/dt = A dxb + B du`` at a trim; ``states`` ``(vx, vy, r)``, ``inputs`` ``(delta, thr)``
    (SI units); ``eigenvalues`` of A in 1/s."""

    trim: Trim
    A: np.ndarray
    B: np.ndarray
    eigenvalues: np.ndarray
    states: tuple = BODY_STATES
    inputs: tuple = BODY_INPUTS

    def as_dict(self) -> dict:
        return {"trim": self.trim.as_dict(), "states": list(self.states), "inputs": list(self.inputs),
                "A": self.A.tolist(), "B": self.B.tolist(), "eigenvalues": _complex_list(self.eigenvalues)}


@dataclass(frozen=True)
class LinearFigures:
    """The linear car at straight running at ``speed`` (m/s).

    ``eigenvalues`` (1/s) of the full A (3: vx, vy, r); ``lateral_eigenvalues`` of the (vy, r)
    block; ``damping`` (-) of that block (None where ``det A_lat <= 0``, beyond the critical
    speed) and its undamped ``natural_frequency`` (rad/s; :attr:`natural_frequency_hz` in Hz),
    given only where the mode is underdamped (``damping < 1``, None otherwise);
    ``yaw_rate_gain`` ``r/delta`` (1/s) and ``sideslip_gain`` ``beta/delta`` (-) in steady
    state; ``understeer_gradient`` (rad per m/s^2).
    """

    speed: float
    eigenvalues: np.ndarray
    lateral_eigenvalues: np.ndarray
    natural_frequency: float | None
    damping: float | None
    yaw_rate_gain: float
    sideslip_gain: float
    understeer_gradient: float
    linearisation: Linearisation

    @property
    def natural_frequency_hz(self) -> float | None:
        """The natural frequency in Hz (``wn / 2 pi``), None where the mode is not underdamped."""
        return None if self.natural_frequency is None else self.natural_frequency / (2 * math.pi)


@dataclass(frozen=True)
class SpeedSweep:
    """The linear figures over a speed grid, with the characteristic speed (understeer, None if
    not within the grid's range) and the critical speed (oversteer: an eigenvalue crosses zero;
    None if not within the range), both in m/s."""

    model: str
    figures: list
    characteristic_speed: float | None
    critical_speed: float | None

    COLUMNS = ("speed_m_s", "eig1_re", "eig1_im", "eig2_re", "eig2_im", "eig3_re", "eig3_im",
               "natural_frequency_rad_s", "natural_frequency_hz", "damping", "yaw_rate_gain_1_s", "sideslip_gain",
               "understeer_gradient_rad_per_m_s2")

    @property
    def speeds(self) -> np.ndarray:
        return np.array([f.speed for f in self.figures])

    def poles(self) -> np.ndarray:
        """The eigenvalues (1/s) as a (speeds, 3) complex array, each row ordered by real part,
        then imaginary part: a column follows one pole (or one of a conjugate pair) as the speed
        varies, the root locus."""
        return np.array([_sorted_eigenvalues(f.eigenvalues) for f in self.figures])

    def table(self) -> np.ndarray:
        rows = []
        for f, eig in zip(self.figures, self.poles()):
            rows.append([f.speed, *[v for e in eig for v in (e.real, e.imag)],
                         _nan(f.natural_frequency), _nan(f.natural_frequency_hz), _nan(f.damping), f.yaw_rate_gain,
                         f.sideslip_gain, f.understeer_gradient])
        return np.array(rows)

    def as_dict(self) -> dict:
        tab = self.table()
        cols = {c: [None if not np.isfinite(v) else float(v) for v in tab[:, i]] for i, c in enumerate(self.COLUMNS)}
        return {"model": self.model, "characteristic_speed_m_s": self.characteristic_speed,
                "critical_speed_m_s": self.critical_speed, "n_speeds": len(self.figures), "points": cols}


def _nan(v):
    return math.nan if v is None else float(v)


def _complex_list(values) -> list:
    return [[float(np.real(v)), float(np.imag(v))] for v in values]


def _sorted_eigenvalues(values) -> np.ndarray:
    """Eigenvalues ordered by real part, then imaginary part (a stable column order)."""
    values = np.asarray(values, complex)
    return values[np.lexsort((values.imag, values.real))]


@lru_cache(maxsize=None)
def _body_jacobians(model: str) -> ca.Function:
    """``(xb, u, a, p) -> f_x, f_u, f_a, g_x, g_u, g_a`` (AD) of the model's body equations."""
    m = car_model(model)
    xb, u, a = ca.SX.sym("xb", 3), ca.SX.sym("u", 3), ca.SX.sym("a", 2)
    pv = ca.SX.sym("p", CarParams.size())
    f, g = m.body(xb, u, a, pv)
    outs = [ca.jacobian(f, xb), ca.jacobian(f, u)[:, :2], ca.jacobian(f, a),
            ca.jacobian(g, xb), ca.jacobian(g, u)[:, :2], ca.jacobian(g, a)]
    return ca.Function(f"{m.name.replace('-', '_')}_body_jacobians", [xb, u, a, pv], outs,
                       ["xb", "u", "a", "p"], ["f_x", "f_u", "f_a", "g_x", "g_u", "g_a"], {"cse": True})


def linearise(car: CarParams, t: Trim) -> Linearisation:
    """A and B of the body states at the trim ``t`` of ``car`` (the load transfer eliminated
    exactly for the double-track car)."""
    pv = car_vector(car)
    xb = [t.vx, t.vy, t.yaw_rate]
    u = [t.delta, t.thr, 0.0]
    a = list(t.accel_lt) if t.accel_lt is not None else [0.0, 0.0]
    f_x, f_u, f_a, g_x, g_u, g_a = (np.array(M) for M in _body_jacobians(t.model)(xb, u, a, pv))
    A, B = f_x, f_u
    if t.accel_lt is not None:
        A = f_x - f_a @ np.linalg.solve(g_a, g_x)
        B = f_u - f_a @ np.linalg.solve(g_a, g_u)
    return Linearisation(trim=t, A=A, B=B, eigenvalues=np.linalg.eigvals(A))


def _figures_of(lin: Linearisation, car: CarParams) -> LinearFigures:
    A, B = lin.A, lin.B
    V = lin.trim.speed
    A_lat, B_lat = A[1:, 1:], B[1:, 0]
    det, tr = float(np.linalg.det(A_lat)), float(np.trace(A_lat))
    zeta = -tr / (2 * math.sqrt(det)) if det > 0 else None
    wn = math.sqrt(det) if zeta is not None and zeta < 1 else None
    vy_gain, r_gain = -np.linalg.solve(A_lat, B_lat)
    return LinearFigures(speed=V, eigenvalues=lin.eigenvalues, lateral_eigenvalues=np.linalg.eigvals(A_lat),
                         natural_frequency=wn, damping=zeta, yaw_rate_gain=float(r_gain),
                         sideslip_gain=float(vy_gain / V), understeer_gradient=float((V / r_gain - car.L) / V ** 2),
                         linearisation=lin)


def linear_figures(car: CarParams, speed: float, *, model: str = "double-track") -> LinearFigures:
    """The linear figures of ``car`` at straight running at ``speed`` (m/s)."""
    t = trim(car, speed, ay=0.0, model=model)
    return _figures_of(linearise(car, t), car)


def _largest_lateral_real_part(car: CarParams, speed: float, model: str) -> float:
    return float(np.max(linear_figures(car, speed, model=model).lateral_eigenvalues.real))


def _refine(fun, speeds: np.ndarray, values: np.ndarray) -> float | None:
    """The first root of ``fun`` (speed -> value) bracketed by a sign change of ``values`` on the
    grid ``speeds``, refined by Brent's method to round-off; None without a sign change."""
    for i in range(len(speeds) - 1):
        if values[i] == 0:
            return float(speeds[i])
        if values[i] * values[i + 1] < 0:
            return float(brentq(fun, speeds[i], speeds[i + 1], xtol=1e-14, rtol=4 * np.finfo(float).eps,
                                maxiter=200))
    return None


def speed_sweep(car: CarParams, speeds, *, model: str = "double-track") -> SpeedSweep:
    """Linear figures at straight running over ``speeds`` (m/s, increasing), with the
    characteristic and critical speeds found within their range."""
    speeds = np.asarray(speeds, float)
    if speeds.ndim != 1 or len(speeds) < 2 or not np.all(np.diff(speeds) > 0):
        raise ValueError("speeds must be at least two increasing speeds in m/s")
    figures = [linear_figures(car, float(V), model=model) for V in speeds]
    K = np.array([f.understeer_gradient for f in figures])
    char_values = K * speeds ** 2 - car.L
    characteristic = _refine(lambda V: linear_figures(car, V, model=model).understeer_gradient * V ** 2
                             - car.L, speeds, char_values)
    lam = np.array([np.max(f.lateral_eigenvalues.real) for f in figures])
    critical = _refine(lambda V: _largest_lateral_real_part(car, V, model), speeds, lam)
    return SpeedSweep(model=model, figures=figures, characteristic_speed=characteristic, critical_speed=critical)
