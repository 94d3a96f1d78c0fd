"""Solve a lap: statement + transcription + IPOPT, and the result with its racing line."""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from mphub_sym import car_ocp_diagnostics, car_ocp_forces
from mphub_sym.arguments import whole_number
from mphub_sym.params import CarParams, is_real_number

from .problem import LapProblem, body_state, lap_model
from ..formats.racing_line import RacingLine, line_curvature
from ..formats.circuits import as_track
from ..formats.track import Track, validate_track
from .transcription import NLPSolution, RadauCollocation, ipopt_refusal

__all__ = ["LapResult", "solve_lap", "racing_line_of", "pedal_channels", "wheel_channels", "check_lap_inputs", "check_solver_settings", "STEP_RANGE_M", "MAX_INTERVALS", "MAX_ITER",
           "memory_estimate_gb"]

STEP_RANGE_M = (0.5, 20.0)
"""Admitted collocation step (m): below 0.5 m the grid only costs time and memory; above 20 m the
intervals are longer than the shortest corners and the lap is wrong while IPOPT still reports
success (docs/lap-time.md, "Input limits")."""
MAX_ITER = 100_000
"""The largest iteration limit admitted (IPOPT takes a 32-bit ``max_iter``; ``mphub --max-iter``'s cap)."""
MAX_INTERVALS = 20_000
"""Largest admitted number of collocation intervals (about 2.7 GB of memory)."""


def memory_estimate_gb(n_intervals: int) -> float:
    """Peak memory (GB) of a solve with ``n_intervals`` intervals: 0.1 GB plus 0.13 MB an interval, a
    fit of the peaks measured on the shipped circuits (docs/lap-time.md, "Input limits")."""
    return 0.1 + 1.3e-4 * n_intervals


def check_lap_inputs(track: Track | str, car: CarParams, step_m: float, max_iter: int = 3000, *,
                     tol: float = 1e-6, degree: int = 2, compile: bool = True, warm_start=None,
                     ipopt_options: dict | None = None) -> int:
    """Refuse inputs that would make a lap meaningless or its work unbounded, before any work.

    Checks the step (a finite number in :data:`STEP_RANGE_M`), the number of intervals it makes
    (at most :data:`MAX_INTERVALS`, the memory it would need named), the iteration limit
    (a whole number from 0 to :data:`MAX_ITER`), the solver's settings (:func:`check_solver_settings`), and the problem
    itself (``LapProblem``: a track wider than the car, tyres with a Magic-Formula peak). Returns
    the number of intervals; raises ``ValueError`` (``TypeError`` for an argument of the wrong kind).
    """
    track = as_track(track)
    if not is_real_number(step_m):
        raise ValueError(f"the step must be a number of m, got {step_m!r}")
    step = float(step_m)
    lo, hi = STEP_RANGE_M
    if not (np.isfinite(step) and lo <= step <= hi):
        raise ValueError(f"the step must be between {lo:g} m and {hi:g} m, got {step:g} m: longer "
                         f"intervals than {hi:g} m cut corners (the lap comes out too fast), shorter ones "
                         f"than {lo:g} m only cost time")
    whole_number(max_iter, "the iteration limit max_iter", 0, MAX_ITER)
    validate_track(track)   # again: its arrays or length may have changed since it was made
    n = max(int(round(track.length / step)), 8)
    if n > MAX_INTERVALS:
        need = int(np.ceil(track.length / MAX_INTERVALS * 10)) / 10
        raise ValueError(f"a {step:g} m step splits the {track.length / 1e3:.1f} km lap into {n:,} intervals, "
                         f"more than the {MAX_INTERVALS:,} allowed (it would need about "
                         f"{memory_estimate_gb(n):.1f} GB of memory); use a step of at least {need:g} m")
    if not isinstance(car, CarParams):
        raise TypeError(f"car must be a CarParams, got {type(car).__name__}")
    check_solver_settings(tol=tol, degree=degree, compile=compile, warm_start=warm_start, ipopt_options=ipopt_options)
    LapProblem(track, car)
    return n


def check_solver_settings(*, tol: float = 1e-6, degree: int = 2, compile: bool = True, warm_start=None,
                          ipopt_options: dict | None = None) -> None:
    """The solver's settings of :func:`solve_lap`, checked before any work: IPOPT's tolerance (a
    finite number > 0), the collocation degree (1 to 9), ``compile`` (True or False), the warm
    start (None, a ``LapResult`` or another object with a ``racing_line``, a ``RacingLine`` or the
    path of a ``racing_line.json``) and the extra IPOPT options (a dict that IPOPT itself
    accepts: an unknown option or a value outside its range is named in IPOPT's own words)."""
    if not (is_real_number(tol) and np.isfinite(tol) and tol > 0):
        raise ValueError(f"IPOPT's tolerance must be a finite number > 0, got {tol!r}")
    RadauCollocation(degree=degree)
    if not isinstance(compile, (bool, np.bool_)):
        raise TypeError(f"compile must be True or False, got {compile!r}")
    if not (warm_start is None or isinstance(warm_start, (RacingLine, str, os.PathLike))
            or isinstance(getattr(warm_start, "racing_line", None), RacingLine)):
        raise TypeError(f"warm_start must be None, a LapResult, a RacingLine or the path of a racing_line.json, "
                        f"got {type(warm_start).__name__}")
    if ipopt_options is not None:
        refusal = ipopt_refusal(ipopt_options)
        if refusal:
            raise ValueError(f"ipopt_options: {refusal}")


def _check_lap_options(*, slip_limit, progress, should_stop) -> None:
    """``slip_limit`` True or False (the text "no" was taken for True), the callbacks callables
    or None (an integer failed once the solve had started)."""
    if not isinstance(slip_limit, (bool, np.bool_)):
        raise TypeError(f"slip_limit must be True or False, got {slip_limit!r}")
    for name, fn in (("progress", progress), ("should_stop", should_stop)):
        if fn is not None and not callable(fn):
            raise TypeError(f"{name} must be a callable or None, got {type(fn).__name__} {fn!r}")


@dataclass(eq=False)
class LapResult:
    """The outcome of :func:`solve_lap`.

    ``status`` is IPOPT's return status, ``success`` whether it converged to its tolerance;
    ``lap_time_s`` the lap time of the returned (on failure: best) iterate; ``violations`` the
    worst constraint violations, each ``{"kind", "s_m", "value"}`` (empty when feasible);
    ``max_violation`` the largest. ``solve_s`` is the time inside IPOPT, ``build_s`` building and
    compiling the NLP, ``wall_s`` the whole call.
    """

    status: str
    success: bool
    lap_time_s: float
    iterations: int
    racing_line: RacingLine
    violations: list
    max_violation: float
    track: Track
    car: CarParams
    car_name: str
    step_m: float
    n_intervals: int
    solve_s: float
    build_s: float
    wall_s: float
    load_transfer: str
    nlp: NLPSolution = field(repr=False)
    stopped: bool = False
    car_source: str | None = None
    slip_limit: bool = True

    def summary(self) -> dict:
        """The figures of ``summary.json`` (plain Python numbers)."""
        return {"lap_time_s": float(self.lap_time_s), "status": self.status, "success": bool(self.success),
                "stopped": bool(self.stopped), "iterations": int(self.iterations), "solve_s": float(self.solve_s),
                "build_s": float(self.build_s), "wall_s": float(self.wall_s), "n_intervals": int(self.n_intervals),
                "step_m": float(self.step_m), "track": self.track.name, "track_length_m": float(self.track.length),
                "car": self.car_name, "car_file": self.car_source, "load_transfer": self.load_transfer,
                "max_violation": float(self.max_violation), "violations": self.violations}


def wheel_channels(problem: LapProblem, sol: NLPSolution) -> dict[str, np.ndarray]:
    """Per-wheel ``Fz_N``, ``Fx_N``, ``Fy_N``, ``alpha_rad`` and ``util`` (4 x N, rows FL, FR, RL,
    RR) at the nodes, as the NLP constrained them.

    Node ``k`` is the last collocation point of interval ``k - 1``: there the NLP imposed the
    friction ellipses and the peak slip with node ``k``'s state, interval ``k - 1``'s control and
    (exact load transfer) that point's solved accelerations ``a_lt``. The same Functions are
    evaluated there: the registry's ``car_ocp_forces`` (``car_ocp_diagnostics`` for the fixed
    point) for the forces, ``lap_model`` for the slip angles and ``util = sqrt(grip2)``, the
    used share of the ellipse ``|F| / D``.
    """
    N = sol.s.size
    u = np.roll(sol.u, 1, axis=1)
    a_lt = np.roll(sol.a_lt[:, :, -1], 1, axis=1) if sol.a_lt is not None else np.zeros((2, N))
    p = np.tile(problem.car.vector()[:, None], (1, N))
    kappa = problem.track.at(sol.s)["curvature"][None, :]
    z = ca.SX.sym("z", 5)
    x6 = ca.Function("body_state", [z], [body_state(z)]).map(N)(sol.z)
    if problem.load_transfer == "exact":
        out = car_ocp_forces().map(N)(x=x6, u=u, a_lt=a_lt, p=p)
    else:
        out = car_ocp_diagnostics().map(N)(x=x6, u=u, p=p)
    lap = lap_model(problem.load_transfer).map(N)(z=sol.z, u=u, a_lt=a_lt, kappa=kappa, p=p)
    return {"Fz_N": np.array(out["Fz"]), "Fx_N": np.array(out["Fx"]), "Fy_N": np.array(out["Fy"]),
            "alpha_rad": np.array(lap["alpha"]), "util": np.sqrt(np.array(lap["grip2"]))}


def pedal_channels(problem: LapProblem, sol: NLPSolution, accel) -> dict:
    """``throttle`` and ``brake`` (0 to 1) at the nodes: the pedal of the car's one actuator layer
    that asks for the net of the interval's drive and brake forces. A limited powertrain (brake)
    takes the share of its own force at the node's speed (``mphub_sym.powertrain.pedals_of_forces``);
    an unlimited one the share of what a full pedal gives at the node's state (``pedal_capacity``
    of the registry's ``car_forces`` with the load transfer of ``accel``)."""
    import casadi as ca

    from mphub_sym import registry
    from mphub_sym.params import ParamView
    from mphub_sym.powertrain import pedals_of_forces
    car, N = problem.car, sol.s.size
    x = np.vstack([np.zeros((3, N)), sol.z[:3]])
    P = np.tile(car.vector()[:, None], (1, N))
    cap = np.array(registry.car_forces().map(N)(x=x, u=np.vstack([sol.u[0], np.zeros((2, N))]), a_lt=accel,
                                                 p=P)["pedal_capacity"])
    fd, fb, vx, pv = ca.SX.sym("fd"), ca.SX.sym("fb"), ca.SX.sym("vx"), ca.SX.sym("p", car.size())
    pedal_of = ca.Function("pedal_of", [fd, fb, vx, pv], [pedals_of_forces(fd, fb, vx, ParamView(type(car), pv))])
    limited = np.array(pedal_of.map(N)(sol.u[1], sol.u[2], sol.z[0], P)).ravel()
    net = sol.u[1] - sol.u[2]
    drive = limited if np.isfinite(min(car.F_drive_max, car.P_max)) else net / np.maximum(cap[0], 1e-9)
    brake = limited if np.isfinite(car.F_brake_max) else net / np.maximum(cap[1], 1e-9)
    return {"throttle": np.clip(np.where(net > 0, drive, 0.0), 0, 1),
            "brake": np.clip(np.where(net < 0, -brake, 0.0), 0, 1)}


def racing_line_of(problem: LapProblem, sol: NLPSolution) -> RacingLine:
    """Per-node racing line from the NLP solution (accelerations from the model at each node with
    the control of the interval that starts there, load transfer by the fixed point; the per-wheel
    channels of :func:`wheel_channels`)."""
    tr = problem.track
    d = tr.at(sol.s)
    vx, vy, r, n, xi = sol.z
    nx, ny = -np.sin(d["heading"]), np.cos(d["heading"])
    x = d["x"] + n * nx
    y = d["y"] + n * ny
    model = lap_model("fixed_point").map(sol.s.size)
    out = model(z=sol.z, u=sol.u, a_lt=np.zeros((2, sol.s.size)), kappa=d["curvature"][None, :],
                p=np.tile(problem.car.vector()[:, None], (1, sol.s.size)))
    acc = np.array(out["a"])
    t = np.concatenate([[0.0], np.cumsum(sol.dt)[:-1]])
    return RacingLine(s_m=sol.s.copy(), t_s=t, x_m=x, y_m=y, psi_rad=d["heading"] + xi,
                      kappa_radpm=line_curvature(x, y), vx_mps=vx.copy(), vy_mps=vy.copy(),
                      r_radps=r.copy(), ax_mps2=acc[0], ay_mps2=acc[1], n_m=n.copy(), xi_rad=xi.copy(),
                      delta_rad=sol.u[0].copy(), F_drive_N=sol.u[1].copy(), F_brake_N=sol.u[2].copy(),
                      lap_time_s=float(sol.dt.sum()), **wheel_channels(problem, sol),
                      **pedal_channels(problem, sol, acc))


def _car_name(car: CarParams) -> str:
    from mphub_sym.params import seed_car, tum_racecar
    for name, make in (("seed", seed_car), ("tum-racecar", tum_racecar)):
        if np.array_equal(car.vector(), make().vector()):
            return name
    return "custom"


def solve_lap(track: Track | str, car: CarParams, step_m: float = 3.0, warm_start=None, progress=None, *,
              car_name: str | None = None, load_transfer: str = "exact", slip_limit: bool = True,
              degree: int = 2,
              compile: bool = True, max_iter: int = 3000, tol: float = 1e-6,
              ipopt_options: dict | None = None, should_stop=None, car_source: str | None = None) -> LapResult:
    """Minimum-lap-time racing line of ``car`` on ``track``.

    Parameters
    ----------
    track : closed :class:`~ocp.formats.track.Track`, or a circuit's name (``ocp.load_track``; another type
        raises ``TypeError``). car : ``CarParams``.
    step_m : collocation interval length in m.
    warm_start : an earlier ``LapResult`` or ``RacingLine`` (any grid), or the path of a
        ``racing_line.json``, as the initial guess; None starts cold from a quasi-steady speed
        profile on the centre line.
    progress : callable receiving a dict per IPOPT iteration (``iteration``, ``objective``,
        ``inf``, ``elapsed_s``) and ``{"stage": text}`` messages; None is silent.
    car_name : name written to the outputs (default: recognised named set or ``"custom"``).
    load_transfer : ``"exact"`` or ``"fixed_point"`` (see :class:`~ocp.solver.problem.LapProblem`).
    slip_limit : keep the tyres at or below their peak slip angle (see ``LapProblem``).
    degree : Radau collocation degree. compile : compile the NLP to C (cached).
    max_iter, tol : IPOPT's iteration limit and tolerance. ipopt_options : extra IPOPT options.
    should_stop : callable checked after every IPOPT iteration; when it returns true the solve
        stops and returns its best iterate (``stopped`` is True, ``success`` False).
    car_source : where the car came from (a TOML file's path), recorded in the summary.

    The inputs are checked first (:func:`check_lap_inputs`): a step outside :data:`STEP_RANGE_M`,
    too many intervals, a track not wider than the car, a tolerance, degree or IPOPT option
    IPOPT would refuse raise ``ValueError`` before any work.

    Returns
    -------
    LapResult
        On failure (iteration limit, infeasible, NaN) the best iterate with IPOPT's status and the
        worst violations; ``success`` is False. Never raises for a solver failure.
    """
    t0 = time.perf_counter()
    track = as_track(track)
    check_lap_inputs(track, car, step_m, max_iter, tol=tol, degree=degree, compile=compile, warm_start=warm_start,
                     ipopt_options=ipopt_options)
    _check_lap_options(slip_limit=slip_limit, progress=progress, should_stop=should_stop)
    if isinstance(warm_start, (str, os.PathLike)):
        warm_start = RacingLine.from_json(warm_start)
    problem = LapProblem(track, car, load_transfer=load_transfer, slip_limit=slip_limit)
    method = RadauCollocation(step_m=step_m, degree=degree, compile=compile, max_iter=max_iter, tol=tol)
    sol = method.solve(problem, warm_start=warm_start, progress=progress, ipopt_options=ipopt_options,
                       should_stop=should_stop)
    line = racing_line_of(problem, sol)
    lap = line.lap_time_s if np.isfinite(line.lap_time_s) else float("nan")
    return LapResult(status=sol.status, success=sol.success, lap_time_s=lap, iterations=sol.iterations,
                     racing_line=line, violations=sol.violations if not sol.success or sol.max_violation > 1e-4 else [],
                     max_violation=sol.max_violation, track=track, car=car,
                     car_name=car_name or _car_name(car), step_m=float(sol.h), n_intervals=int(sol.s.size),
                     solve_s=sol.solve_s, build_s=sol.build_s, wall_s=time.perf_counter() - t0,
                     load_transfer=load_transfer, nlp=sol, stopped=sol.stopped, car_source=car_source,
                     slip_limit=bool(slip_limit))
