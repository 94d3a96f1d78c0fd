"""Checked numeric entry points: roll the car out from numpy arrays with validated inputs.

The registry Functions take anything CasADi accepts; these wrappers add what a user needs from
numeric code: shape checks with named errors, a refusal of non-finite inputs and of states no car
is in (:func:`check_car_state`), and a refusal of a trajectory that turns non-finite on the way,
naming the step, so a NaN never turns silently into a trajectory of NaNs.
"""
from __future__ import annotations


import numpy as np

from .integrate import DT
from .params import CarParams
from .registry import car_rollout

__all__ = ["checked_array", "check_car_state", "check_car_states", "first_non_finite", "rollout", "MAX_SPEED_MPS",
           "MAX_YAW_RATE_RADPS"]

MAX_SPEED_MPS = CarParams.field_docs()["v_max"]["hi"]
"""Highest speed ``sqrt(vx^2 + vy^2)`` of a state the car is simulated from (m/s): the highest top
speed ``v_max`` a car may have (``CarParams``), 400 m/s. At 1e6 m/s the tyre and aero forces of one
step are so large that the trajectory turns to NaN."""
MAX_YAW_RATE_RADPS = 20.0
"""Highest yaw rate ``|r|`` of a state the car is simulated from (rad/s): 3.2 turns a second, beyond
a spinning car's. At 1000 rad/s the seed car's trajectory turns to NaN within a second."""


def checked_array(a, shape: tuple, what: str) -> np.ndarray:
    """``a`` as a float array of ``shape`` (``None`` = any length), finite, or ``ValueError``."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape)):
        raise ValueError(f"{what} must have shape {tuple('N' if s is None else s for s in shape)}, got {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{what} contains a non-finite value {float(arr[idx])!r} at index {idx}")
    return arr


def _states_in_range(X: np.ndarray) -> np.ndarray:
    """Per column of ``X`` (6, n): finite, speed at most :data:`MAX_SPEED_MPS`, ``|r|`` at most
    :data:`MAX_YAW_RATE_RADPS`."""
    with np.errstate(invalid="ignore", over="ignore"):
        return (np.isfinite(X).all(axis=0) & (np.hypot(X[3], X[4]) <= MAX_SPEED_MPS)
                & (np.abs(X[5]) <= MAX_YAW_RATE_RADPS))


def check_car_state(x, what: str = "x0 = [X, Y, psi, vx, vy, r]") -> np.ndarray:
    """``x`` as a float array of shape (6,) if it is a state a car can be simulated from: finite,
    a speed ``sqrt(vx^2 + vy^2)`` of at most :data:`MAX_SPEED_MPS` and a yaw rate ``|r|`` of at most
    :data:`MAX_YAW_RATE_RADPS`; else ``ValueError`` naming ``what``, the value and the range."""
    x = checked_array(x, (6,), what)
    speed = float(np.hypot(x[3], x[4]))
    if speed > MAX_SPEED_MPS:
        raise ValueError(f"{what}: the speed sqrt(vx^2 + vy^2) must be at most {MAX_SPEED_MPS:g} m/s, got "
                         f"{speed:g} m/s (vx = {x[3]:g}, vy = {x[4]:g})")
    if abs(x[5]) > MAX_YAW_RATE_RADPS:
        raise ValueError(f"{what}: the yaw rate r must be between -{MAX_YAW_RATE_RADPS:g} and "
                         f"{MAX_YAW_RATE_RADPS:g} rad/s, got {x[5]:g} rad/s")
    return x


def check_car_states(X, what: str = "X") -> None:
    """:func:`check_car_state` for every column of ``X`` (6, n), ``ValueError`` naming the first
    column that fails."""
    ok = _states_in_range(np.asarray(X, dtype=float))
    if not ok.all():
        k = int(np.argmin(ok))
        check_car_state(X[:, k], f"{what} column {k} = [X, Y, psi, vx, vy, r]")


def first_non_finite(X: np.ndarray, x0, dt: float, what: str = "the trajectory") -> None:
    """``ValueError`` naming the first step (column of ``X``, the state after each step) whose
    state is not finite, if there is one."""
    bad = ~np.isfinite(X).all(axis=0)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"{what} from x0 = {np.array2string(np.asarray(x0), precision=4)} becomes non-finite at step "
                         f"{k + 1} of {X.shape[1]} (t = {(k + 1) * dt:g} s): the integration diverged "
                         f"(inputs or a step too large for this state)")


def rollout(x0, U, car: CarParams, dt: float = DT) -> np.ndarray:
    """States after each of the N steps (6 x N) of the double-track car from ``x0`` (6) under the
    inputs ``U`` (3 x N: delta in rad, thr, hb), RK4 at ``dt``.

    ``x0`` must be finite, with a speed of at most :data:`MAX_SPEED_MPS` and a yaw rate of at most
    :data:`MAX_YAW_RATE_RADPS` (:func:`check_car_state`), ``U`` finite, ``dt`` a step of
    ``registry.check_dt``; a trajectory that becomes non-finite on the way raises ``ValueError``
    naming the first such step."""
    x0 = check_car_state(x0)
    U = checked_array(U, (3, None), "U (rows delta, thr, hb)")
    if not isinstance(car, CarParams):
        raise TypeError(f"car must be a CarParams, got {type(car).__name__}")
    X = np.array(car_rollout(U.shape[1], dt)(x0, U, car.vector()))
    first_non_finite(X, x0, float(dt))
    return X
