"""Checked numeric entry points: roll the car out from numpy arrays with validated inputs.

The registry Functions take anything CasADi accepts; these wrappers add what a user needs from
numeric code: shape checks with named errors and a refusal of non-finite inputs, so a NaN never
turns silently into a trajectory of NaNs.
"""
from __future__ import annotations

import numpy as np

from .integrate import DT
from .params import CarParams
from .registry import car_rollout

__all__ = ["checked_array", "rollout"]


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


def rollout(x0, U, car: CarParams, dt: float = DT) -> np.ndarray:
    """States after each of the N steps (6 x N) of the double-track car from ``x0`` (6) under the
    inputs ``U`` (3 x N: delta in rad, thr, hb), RK4 at ``dt``."""
    x0 = checked_array(x0, (6,), "x0 = [X, Y, psi, vx, vy, r]")
    U = checked_array(U, (3, None), "U (rows delta, thr, hb)")
    if not isinstance(car, CarParams):
        raise TypeError(f"car must be a CarParams, got {type(car).__name__}")
    return np.array(car_rollout(U.shape[1], dt)(x0, U, car.vector()))
