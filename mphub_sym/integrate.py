"""The one explicit Runge–Kutta 4 step used by the simulator, the OCP's checks and codegen."""
from __future__ import annotations

__all__ = ["DT", "rk4"]

DT = 1.0 / 250.0
"""The simulation step in s: 250 Hz."""


def rk4(f, t, x, dt):
    """One classical RK4 step of ``x' = f(t, x)`` from time t over dt (any CasADi type or floats)."""
    k1 = f(t, x)
    k2 = f(t + dt / 2, x + dt / 2 * k1)
    k3 = f(t + dt / 2, x + dt / 2 * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
