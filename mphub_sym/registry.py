"""The registry: the named CasADi Functions that the rest of the project consumes.

Every Function takes the parameters as an input vector (``seed_car().vector()``,
``seed_bridge().vector()``), so one generated function serves any parameter set. Functions are
built once per set of options and cached. Codegen and the OCP take Functions from here; they never
rebuild the physics.
"""
from __future__ import annotations

import functools
import inspect
from functools import lru_cache

import casadi as ca
import numpy as np

from . import bridge as _bridge
from .arguments import real_number, whole_number
from .aero import car_downforce
from .bicycle import bicycle_rhs
from .car import demo_forces, newton_euler, ocp_forces
from .integrate import DT, rk4
from .params import BridgeParams, CarParams
from .powertrain import pedal_forces
from .tyre import friction_headroom

__all__ = ["car_rhs", "car_step", "car_rollout", "car_diagnostics", "car_forces", "car_ocp_rhs", "car_ocp_step",
           "car_ocp_forces",
           "bicycle_rhs_function", "bicycle_step", "bridge_rhs", "bridge_step", "bridge_response",
           "coupled_step", "REGISTRY", "get", "N_MODES", "N_SPANS", "MAX_MODES", "MAX_SPANS", "MAX_POINTS",
           "MAX_RESPONSE_TERMS",
           "check_dt", "check_steps", "check_counts"]

N_MODES = 6
"""Modes per span by default (static mid-span deflection within 1e-3 of P L^3/48EI)."""
N_SPANS = 3
"""Spans of the default viaduct."""

_OPTS = {"cse": True}

MAX_DT = 0.1
"""Longest admitted integration step in s (10 Hz); the simulation runs at 250 Hz."""
MIN_DT = 1e-6
"""Shortest admitted integration step in s (1 MHz): 10,000 steps per period of the viaduct's
highest default mode (the 6th, about 94 Hz), 4,000 per step of the simulation. A shorter step
resolves nothing more of the car or the viaduct, only adds rounding error over its many steps; at
1e-300 s a step's increments vanish below the state's rounding and the state stands still."""
DT_RANGE = f"between {MIN_DT:g} s and {MAX_DT:g} s"
"""The admitted steps, as the messages say them."""


def check_dt(dt) -> float:
    """``dt`` as a float if it is a time step in ``[MIN_DT, MAX_DT]`` s, else ``ValueError`` (NaN,
    an infinity, zero, a negative step) or ``arguments.ArgumentKindError`` (a ``TypeError`` and a
    ``ValueError``) for what is not a real number: a bool, a string, an array, a CasADi symbol or
    matrix (a symbolic step cannot be built into a Function)."""
    return real_number(dt, "the time step dt", MIN_DT, MAX_DT, unit="s",
                       why="the simulation's own step is 0.004 s, 250 Hz")


MAX_MODES = 100
"""Most modes per span. Mode n adds ``1/n^4`` of the first's share to the static deflection (6 modes
hold it within 1e-3 of ``P L^3/48EI``) but ``1/n^2`` to the bending moment, which ``mphub verify``
checks with 99 modes. (RK4 at the simulation's 250 Hz is stable only up to about the 6th mode of the
seed viaduct, 94 Hz: more modes need a shorter step.)"""
MAX_SPANS = 10
"""Most spans of a viaduct (the demo's has 3)."""
MAX_POINTS = 101
"""Most points per span of :func:`bridge_response` (at least 2: both ends)."""
MAX_RESPONSE_TERMS = MAX_MODES * MAX_SPANS * 21
"""Most mode shapes :func:`bridge_response` sums (``n_modes x n_spans x n_points``): the largest
viaduct at the default 21 points, some 8 s to build; the build time grows with it."""


def check_counts(n_modes=N_MODES, n_spans=N_SPANS, n_points=None) -> tuple:
    """The viaduct's counts as ints, or ``ValueError``/``arguments.ArgumentKindError`` naming the
    first that is not a whole number in its range: ``n_modes`` 1 to :data:`MAX_MODES`, ``n_spans``
    1 to :data:`MAX_SPANS`, ``n_points`` (when given) 2 to :data:`MAX_POINTS` with at most
    :data:`MAX_RESPONSE_TERMS` mode shapes in all."""
    counts = (whole_number(n_modes, "n_modes (modes per span)", 1, MAX_MODES),
              whole_number(n_spans, "n_spans (spans of the viaduct)", 1, MAX_SPANS))
    if n_points is None:
        return counts
    n_points = whole_number(n_points, "n_points (points per span, both ends included)", 2, MAX_POINTS)
    terms = counts[0] * counts[1] * n_points
    if terms > MAX_RESPONSE_TERMS:
        raise ValueError(f"n_modes x n_spans x n_points must be at most {MAX_RESPONSE_TERMS:,} (the mode shapes the "
                         f"response sums), got {counts[0]} x {counts[1]} x {n_points} = {terms:,}")
    return counts + (n_points,)


def _checked_cache(**checks):
    """A builder cached per set of options, each option first checked and normalised by its entry
    in ``checks`` (``dt=check_dt``): a bad option is refused with its own message rather than by
    the cache (an array is unhashable) or inside CasADi, and ``0.004`` and ``np.float64(0.004)``
    share one Function."""
    def decorate(build):
        signature = inspect.signature(build)
        cached = lru_cache(maxsize=None)(build)

        @functools.wraps(build)
        def builder(*args, **kwargs):
            try:
                bound = signature.bind(*args, **kwargs)
            except TypeError as exc:
                raise TypeError(f"{build.__name__}: {exc}") from None
            bound.apply_defaults()
            options = dict(bound.arguments)
            if {"n_modes", "n_spans"} <= set(options):
                counts = check_counts(options["n_modes"], options["n_spans"], options.get("n_points"))
                options.update(zip(("n_modes", "n_spans", "n_points"), counts))
            for name, check in checks.items():
                options[name] = check(options[name])
            return cached(**options)

        builder.cache_clear = cached.cache_clear
        return builder
    return decorate


def check_steps(n_steps) -> int:
    """``n_steps`` as an int if it is a whole number >= 1 (a Python or NumPy integer), else ``ValueError``."""
    if isinstance(n_steps, (bool, np.bool_)) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be a whole number >= 1, got {n_steps!r}")
    return int(n_steps)


def _car_symbols():
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 3)
    pv, p = CarParams.symbolic("p")
    return x, u, pv, p


@lru_cache(maxsize=None)
def car_rhs() -> ca.Function:
    """``car_rhs(x, u, p) -> xdot``: double-track car, driver's inputs ``[delta, thr, hb]``."""
    x, u, pv, p = _car_symbols()
    w = demo_forces(x, u, p)
    return ca.Function("car_rhs", [x, u, pv], [newton_euler(x, w.ax, w.ay, w.Mz, p)],
                       ["x", "u", "p"], ["xdot"], _OPTS)


def _step_of(rhs: ca.Function, name: str, dt: float) -> ca.Function:
    x = ca.SX.sym("x", rhs.size1_in(0))
    u = ca.SX.sym("u", rhs.size1_in(1))
    pv = ca.SX.sym("p", rhs.size1_in(2))
    xn = rk4(lambda t, z: rhs(z, u, pv), 0, x, dt)
    return ca.Function(name, [x, u, pv], [xn], ["x", "u", "p"], ["x_next"], _OPTS)


@_checked_cache(dt=check_dt)
def car_step(dt: float = DT) -> ca.Function:
    """``car_step(x, u, p) -> x_next``: one RK4 step of the double-track car (250 Hz by default),
    inputs held over the step."""
    return _step_of(car_rhs(), "car_step", dt)


@_checked_cache(n_steps=check_steps, dt=check_dt)
def car_rollout(n_steps: int, dt: float = DT) -> ca.Function:
    """``car_rollout(x0, U, p) -> X``: ``n_steps`` RK4 steps, ``U`` is 3 x N, ``X`` is 6 x N (the
    state after each step)."""
    step = car_step(dt)
    acc = step.mapaccum("car_rollout_acc", n_steps)
    x0 = ca.MX.sym("x0", 6)
    U = ca.MX.sym("U", 3, n_steps)
    pv = ca.MX.sym("p", CarParams.size())
    X = acc(x0, U, ca.repmat(pv, 1, n_steps))
    return ca.Function("car_rollout", [x0, U, pv], [X], ["x0", "U", "p"], ["X"])


DIAGNOSTIC_NAMES = ("Fz", "Fx", "Fy", "alpha", "grip", "ax", "ay", "drag", "downforce",
                    "lt_residual", "D", "headroom", "R", "pedal_capacity")


def _diagnostics_outputs(w, vx, p):
    R = [ca.fmax(w.R[i], 1e-9) for i in range(4)]
    grip = [ca.sqrt(w.Fx[i] ** 2 + w.Fy[i] ** 2) / R[i] for i in range(4)]
    H = [friction_headroom(w.Fy[i] / R[i], w.R[i]) for i in range(4)]
    capacity = [sum(pedal_forces(pedal, vx, H, p)) for pedal in (1, -1)]
    return [ca.vertcat(*w.Fz), ca.vertcat(*w.Fx), ca.vertcat(*w.Fy), ca.vertcat(*w.alpha),
            ca.vertcat(*grip), w.ax, w.ay, w.F_drag, w.F_down,
            ca.vertcat(w.lt_residual_ax, w.lt_residual_ay), ca.vertcat(*w.D), ca.vertcat(*H),
            ca.vertcat(*w.R), ca.vertcat(capacity[0], -capacity[1])]


@lru_cache(maxsize=None)
def car_diagnostics() -> ca.Function:
    """``car_diagnostics(x, u, p)`` -> per-wheel ``Fz, Fx, Fy, alpha, grip`` (4 each, grip = used
    share of the friction ellipse ``|F| / R``), ``ax, ay`` (body frame, m/s^2), ``drag, downforce``
    (N), ``lt_residual`` (residual of the exact load-transfer equation in ax, ay after the fixed
    point), per wheel the peak force ``D = mu_eff(Fz) Fz``, the friction-ellipse headroom
    ``sqrt(max(0, R^2 - Fy^2))`` (N) left for a longitudinal force and the ellipse's radius ``R``,
    and ``pedal_capacity``: the total longitudinal force (N, >= 0) a full accelerator and a full
    brake pedal would give at this state (before rolling resistance and the handbrake)."""
    x, u, pv, p = _car_symbols()
    return ca.Function("car_diagnostics", [x, u, pv], _diagnostics_outputs(demo_forces(x, u, p), x[3], p),
                       ["x", "u", "p"], list(DIAGNOSTIC_NAMES), _OPTS)


def _forces_with_load_transfer(name: str, forces) -> ca.Function:
    """``name(x, u, a_lt, p)``: ``xdot`` and the diagnostics of the actuator form ``forces``
    (``demo_forces`` or ``ocp_forces``) with the load transfer set by given accelerations
    ``a_lt = [ax, ay]``; ``lt_residual = 0`` is then the exact load-transfer equation."""
    x, u, pv, p = _car_symbols()
    a_lt = ca.SX.sym("a_lt", 2)
    w = forces(x, u, p, accel=(a_lt[0], a_lt[1]))
    return ca.Function(name, [x, u, a_lt, pv],
                       [newton_euler(x, w.ax, w.ay, w.Mz, p)] + _diagnostics_outputs(w, x[3], p),
                       ["x", "u", "a_lt", "p"], ["xdot"] + list(DIAGNOSTIC_NAMES), _OPTS)


@lru_cache(maxsize=None)
def car_forces() -> ca.Function:
    """``car_forces(x, u, a_lt, p)``: the driver's inputs ``[delta, thr, hb]`` with the load
    transfer set by given accelerations ``a_lt = [ax, ay]`` (as ``car_ocp_forces`` for the lap-time
    inputs). Returns ``xdot`` and the diagnostics."""
    return _forces_with_load_transfer("car_forces", demo_forces)


@lru_cache(maxsize=None)
def car_ocp_rhs() -> ca.Function:
    """``car_ocp_rhs(x, u, p) -> xdot``: double-track car under the lap-time inputs
    ``[delta, F_drive, F_brake]`` (N), load transfer by the explicit fixed point."""
    x, u, pv, p = _car_symbols()
    w = ocp_forces(x, u, p)
    return ca.Function("car_ocp_rhs", [x, u, pv], [newton_euler(x, w.ax, w.ay, w.Mz, p)],
                       ["x", "u", "p"], ["xdot"], _OPTS)


@_checked_cache(dt=check_dt)
def car_ocp_step(dt: float = DT) -> ca.Function:
    """``car_ocp_step(x, u, p) -> x_next``: one RK4 step of the double-track car under the lap-time
    inputs ``[delta, F_drive, F_brake]`` (250 Hz by default), fixed-point load transfer."""
    return _step_of(car_ocp_rhs(), "car_ocp_step", dt)


@lru_cache(maxsize=None)
def car_ocp_diagnostics() -> ca.Function:
    """``car_ocp_diagnostics(x, u, p)``: the lap-time layer ``[delta, F_drive, F_brake]`` with the
    load transfer by the explicit fixed point. Returns ``xdot`` and the diagnostics (as
    ``car_ocp_forces``, which sets the load transfer from given accelerations instead)."""
    x, u, pv, p = _car_symbols()
    w = ocp_forces(x, u, p)
    return ca.Function("car_ocp_diagnostics", [x, u, pv],
                       [newton_euler(x, w.ax, w.ay, w.Mz, p)] + _diagnostics_outputs(w, x[3], p),
                       ["x", "u", "p"], ["xdot"] + list(DIAGNOSTIC_NAMES), _OPTS)


@lru_cache(maxsize=None)
def car_ocp_forces() -> ca.Function:
    """``car_ocp_forces(x, u, a_lt, p)``: the lap-time layer with the load transfer set by given
    accelerations ``a_lt = [ax, ay]`` (algebraic variables of an OCP). Returns ``xdot`` and the
    diagnostics; ``lt_residual = 0`` is the exact load-transfer equation."""
    return _forces_with_load_transfer("car_ocp_forces", ocp_forces)


@lru_cache(maxsize=None)
def bicycle_rhs_function() -> ca.Function:
    """``bicycle_rhs(x, u, p) -> xdot``: the dynamic bicycle reference model."""
    x, u, pv, p = _car_symbols()
    return ca.Function("bicycle_rhs", [x, u, pv], [bicycle_rhs(x, u, p)], ["x", "u", "p"], ["xdot"], _OPTS)


@_checked_cache(dt=check_dt)
def bicycle_step(dt: float = DT) -> ca.Function:
    """``bicycle_step(x, u, p) -> x_next``: one RK4 step of the bicycle."""
    return _step_of(bicycle_rhs_function(), "bicycle_step", dt)


def _bridge_symbols(n_modes: int, n_spans: int):
    z = ca.SX.sym("z", 2 * n_modes * n_spans)
    pbv, pb = BridgeParams.symbolic("pb")
    return z, pbv, pb


@_checked_cache()
def bridge_rhs(n_modes: int = N_MODES, n_spans: int = N_SPANS) -> ca.Function:
    """``bridge_rhs(z, s, P, pb) -> zdot``: viaduct modal state derivative, load P (N) at s (m).
    ``n_modes`` 1 to :data:`MAX_MODES`, ``n_spans`` 1 to :data:`MAX_SPANS` (:func:`check_counts`),
    as for every viaduct builder."""
    z, pbv, pb = _bridge_symbols(n_modes, n_spans)
    s, P = ca.SX.sym("s"), ca.SX.sym("P")
    return ca.Function("bridge_rhs", [z, s, P, pbv], [_bridge.viaduct_rhs(z, s, P, pb, n_modes, n_spans)],
                       ["z", "s", "P", "pb"], ["zdot"], _OPTS)


@_checked_cache(dt=check_dt)
def bridge_step(dt: float = DT, n_modes: int = N_MODES, n_spans: int = N_SPANS) -> ca.Function:
    """``bridge_step(z, s, v, P, pb) -> z_next``: one RK4 step of the viaduct with the load moving
    at speed v (m/s) from s, so the stages see it at ``s``, ``s + v dt/2`` and ``s + v dt``."""
    z, pbv, pb = _bridge_symbols(n_modes, n_spans)
    s, v, P = ca.SX.sym("s"), ca.SX.sym("v"), ca.SX.sym("P")
    f = lambda t, zz: _bridge.viaduct_rhs(zz, s + v * t, P, pb, n_modes, n_spans)
    return ca.Function("bridge_step", [z, s, v, P, pbv], [rk4(f, 0, z, dt)],
                       ["z", "s", "v", "P", "pb"], ["z_next"], _OPTS)


@_checked_cache()
def bridge_response(n_modes: int = N_MODES, n_spans: int = N_SPANS, n_points: int = 21) -> ca.Function:
    """``bridge_response(z, pb)`` -> ``w`` and ``M`` (n_points x n_spans: deflection in m, positive
    down, and sagging bending moment in N m at evenly spaced points of each span) and ``w_mid``
    (mid-span deflection of each span); ``n_points`` 2 to :data:`MAX_POINTS`, both ends included."""
    z, pbv, pb = _bridge_symbols(n_modes, n_spans)
    per = 2 * n_modes
    cols_w, cols_m, mids = [], [], []
    for k in range(n_spans):
        q = z[k * per:k * per + n_modes]
        xs = [pb.L * i / (n_points - 1) for i in range(n_points)]
        cols_w.append(ca.vertcat(*[_bridge.deflection(q, xp, pb) for xp in xs]))
        cols_m.append(ca.vertcat(*[_bridge.bending_moment(q, xp, pb) for xp in xs]))
        mids.append(_bridge.deflection(q, pb.L / 2, pb))
    return ca.Function("bridge_response", [z, pbv], [ca.horzcat(*cols_w), ca.horzcat(*cols_m), ca.vertcat(*mids)],
                       ["z", "pb"], ["w", "M", "w_mid"], _OPTS)


def car_bridge_load(x, p):
    """The moving load the car puts on the bridge: weight plus downforce, in N."""
    return p.m * p.g + car_downforce(x[3], x[4], p)


@_checked_cache(dt=check_dt)
def coupled_step(dt: float = DT, n_modes: int = N_MODES, n_spans: int = N_SPANS) -> ca.Function:
    """``coupled_step(x, u, s, z, p, pb) -> (x_next, s_next, z_next)``: one RK4 step of the car and
    the viaduct together. ``s`` is the car's arc-length position along the viaduct (m, negative or
    beyond the last span when the car is off it), advanced at the car's ground speed; the load is
    the car's weight plus its downforce at each stage."""
    x, u, pv, p = _car_symbols()
    z, pbv, pb = _bridge_symbols(n_modes, n_spans)
    s = ca.SX.sym("s")
    rhs = car_rhs()

    def f(t, y):
        xc, sc, zc = y[:6], y[6], y[7:]
        xdot = rhs(xc, u, pv)
        sdot = ca.sqrt(xc[3] ** 2 + xc[4] ** 2)
        zdot = _bridge.viaduct_rhs(zc, sc, car_bridge_load(xc, p), pb, n_modes, n_spans)
        return ca.vertcat(xdot, sdot, zdot)

    y = rk4(f, 0, ca.vertcat(x, s, z), dt)
    return ca.Function("coupled_step", [x, u, s, z, pv, pbv], [y[:6], y[6], y[7:]],
                       ["x", "u", "s", "z", "p", "pb"], ["x_next", "s_next", "z_next"], _OPTS)


@_checked_cache()
def viaduct_outputs(n_modes: int = N_MODES, n_spans: int = N_SPANS) -> ca.Function:
    """``viaduct_outputs(x, s, z, p, pb) -> (w_mid, daf, load)``: what the viaduct shows of a
    ``coupled_step`` state (the coupled FMU's outputs, the demo's DAF): the mid-span deflections of
    :func:`bridge_response`, the car's load :func:`car_bridge_load` and the static mid-span deflection
    ``BridgeParams.static_midspan_deflection`` (``P L^3 / 48 EI``) of that load. ``daf`` is the
    deflection of the span under the car over that static deflection (0 off the viaduct)."""
    x = ca.SX.sym("x", 6)
    s = ca.SX.sym("s")
    z = ca.SX.sym("z", 2 * n_modes * n_spans)
    pv, p = CarParams.symbolic("p")
    pbv, pb = BridgeParams.symbolic("pb")
    w_mid = bridge_response(n_modes, n_spans)(z, pbv)[2]
    load = car_bridge_load(x, p)
    static = BridgeParams.static_midspan_deflection(pb, load)
    daf = 0
    for k in range(n_spans):
        on_span = ca.logic_and(s >= k * pb.L, s < (k + 1) * pb.L)
        daf = daf + ca.if_else(on_span, w_mid[k] / static, 0)
    return ca.Function("viaduct_outputs", [x, s, z, pv, pbv], [w_mid, daf, load],
                       ["x", "s", "z", "p", "pb"], ["w_mid", "daf", "load"], _OPTS)


REGISTRY = {
    "car_rhs": car_rhs,
    "car_step": car_step,
    "car_rollout": car_rollout,
    "car_diagnostics": car_diagnostics,
    "car_forces": car_forces,
    "car_ocp_rhs": car_ocp_rhs,
    "car_ocp_step": car_ocp_step,
    "car_ocp_forces": car_ocp_forces,
    "car_ocp_diagnostics": car_ocp_diagnostics,
    "bicycle_rhs": bicycle_rhs_function,
    "bicycle_step": bicycle_step,
    "bridge_rhs": bridge_rhs,
    "bridge_step": bridge_step,
    "bridge_response": bridge_response,
    "coupled_step": coupled_step,
    "viaduct_outputs": viaduct_outputs,
}
"""Name -> builder of every Function the project derives artefacts from."""


def get(name: str, **options) -> ca.Function:
    """A registry Function by name, e.g. ``get("car_step", dt=0.004)``."""
    try:
        builder = REGISTRY[name]
    except KeyError:
        raise KeyError(f"no registry Function {name!r}; known: {sorted(REGISTRY)}") from None
    return builder(**options)

