"""The setup that wins: free car parameters as decision variables of the minimum-lap-time problem.

The joint method (the default): the free parameters become NLP variables of the lap problem
itself (scaled to ``[0, 1]`` over their box; :class:`SetupCollocation`, the lap's collocation with
the parameters moved from ``q`` into each interval's variables), and one IPOPT solve finds the
laps and the setup together. One track is its own lap NLP; several tracks are one NLP holding
every track's lap side by side, sharing the free variables, its objective the weighted sum of the
laps' objectives (:mod:`ocp.studies.optimize_tracks`). The outer method (``method="outer"``, and
the only one for a free parameter that enters the NLP as a variable bound, such as
``F_brake_max``): a bound-constrained optimiser (scipy's L-BFGS-B) on the weighted sum of lap
times, each lap solved warm-started from the track's previous lap and differentiated exactly by
:func:`ocp.sensitivities` (the envelope theorem), so the gradient costs no extra solve.
docs/optimize.md measures the two on two tracks.

Either way, the optimum's laps are solved once more as plain laps of the optimum car (warm, a few
iterations), so the reported lap times are those that ``mphub lap --car car.toml`` gives, and
their ``dT/dp`` at the optimum comes from those solves.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import casadi as ca
import numpy as np

from mphub_sym.arguments import whole_number
from mphub_sym.params import CarParams, is_real_number

from ..solver.lap import LapResult, check_lap_inputs, solve_lap
from ..solver.problem import LapProblem
from ..formats.circuits import as_track
from ..solver.transcription import NLPSolution, RadauCollocation

__all__ = ["SCHEMA", "SetupOptimum", "optimize_setup", "check_free", "resolve_method", "SetupCollocation",
           "JOINT_PARAMETERS"]

SCHEMA = "mphub.optimize/1"
_BOUND_PARAMETERS = ("v_min", "v_max", "delta_max", "F_drive_max", "F_brake_max", "width")
"""Car parameters that enter the lap NLP as variable bounds (``ocp.sensitivities``), not through
the interval's parameters: they are optimised by the outer optimiser."""
GRADIENT_TOLERANCE_S = 1e-3
"""The outer method's optimum is stationary when its projected gradient times each box's width is
at most this (s): well below the 2e-3 s to which the checks hold an interior optimum."""
JOINT_PARAMETERS = tuple(n for n, k in CarParams.kinds().items() if k == "setup" and n not in _BOUND_PARAMETERS)
"""The setup fields that one joint NLP can hold as variables (all but the bound-type ones)."""


def check_free(free: dict, car: CarParams) -> dict[str, tuple[float, float]]:
    """The free parameters ``{NAME: (lo, hi)}``, checked: a ``setup`` field of ``CarParams``
    (``wing`` for the aero map's level), ``lo < hi``, both finite and in the field's range.
    Raises ``ValueError`` with one line naming the parameter."""
    from mphub_sym.params import _outside, field_suggestion, range_text
    docs = CarParams.field_docs()
    if not free:
        raise ValueError("no free parameter: give at least one NAME=LO:HI")
    out = {}
    for name, bounds in free.items():
        if name not in docs:
            raise ValueError(f"unknown car parameter {name!r}{field_suggestion(name)}")
        meta = docs[name]
        if meta["kind"] != "setup":
            article = "an" if meta["kind"][0] in "aeiou" else "a"
            raise ValueError(f"{name} is {article} {meta['kind']} parameter, not a setup one: only what the team sets "
                             f"on the car can be optimised")
        if name == "wing" and not car.has_aero_map():
            raise ValueError("wing is free but the car has no aero map: its wing level changes nothing")
        if not (isinstance(bounds, (tuple, list, np.ndarray)) and len(bounds) == 2
                and all(is_real_number(b) for b in bounds)):
            raise ValueError(f"{name}: the bounds must be two numbers (LO, HI), got {bounds!r}")
        lo, hi = (float(b) for b in bounds)
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(f"{name}={lo:g}:{hi:g}: the bounds must be finite")
        if lo >= hi:
            raise ValueError(f"{name}={lo:g}:{hi:g}: LO must be below HI")
        for b in (lo, hi):
            if _outside(meta, b):
                raise ValueError(f"{name}={lo:g}:{hi:g}: {b:g} {meta['unit']} is outside the field's range "
                                 f"{range_text(meta)}")
        out[name] = (lo, hi)
    return out


def _check_search_settings(free: dict, start, outer_iterations) -> None:
    """``start`` None or ``{NAME: number}`` for free parameters only (an unknown key was ignored),
    ``outer_iterations`` a whole number from 1 to 1,000 (-1 was accepted)."""
    if start is not None:
        if not isinstance(start, dict):
            raise TypeError(f"start must be None or a dict of the free parameters' values, got {type(start).__name__}")
        for name, value in start.items():
            if name not in free:
                raise ValueError(f"start: {name!r} is not a free parameter (free: {', '.join(free)})")
            if not (is_real_number(value) and np.isfinite(value)):
                raise ValueError(f"start: {name} must be a finite number, got {value!r}")
    whole_number(outer_iterations, "outer_iterations", 1, 1000)


def resolve_method(method: str, names) -> str:
    """``"joint"`` or ``"outer"`` for ``method`` (``"auto"``: joint when every free parameter in
    ``names`` can be an NLP variable, outer otherwise). Raises ``ValueError`` with one line for an
    unknown method, or the joint one with a parameter that enters the lap NLP as a variable bound."""
    if method == "auto":
        return "joint" if all(n in JOINT_PARAMETERS for n in names) else "outer"
    if method not in ("joint", "outer"):
        raise ValueError(f"method must be 'joint', 'outer' or 'auto', got {method!r}")
    bound = [n for n in names if n not in JOINT_PARAMETERS]
    if method == "joint" and bound:
        raise ValueError(f"the joint method cannot free {bound[0]}: it enters the lap NLP as a variable bound "
                         f"(use the outer method)")
    return method


@dataclass(frozen=True)
class SetupCollocation(RadauCollocation):
    """:class:`~ocp.transcription.RadauCollocation` with some car parameters as NLP variables.

    ``free`` holds ``(index in CarParams, lo, hi)`` per free parameter; the variable is
    ``y in [0, 1]``, the parameter ``lo + (hi - lo) y``, one variable shared by every interval
    (appended after the nodes' variables). ``start`` holds the starting ``y``.
    """

    free: tuple = ()
    start: tuple = ()

    def _interval(self, problem: LapProblem):
        # rows that a free split may need (front Fx) are kept for the whole box
        structure = problem.structure
        names = CarParams.names()
        splits = [hi for i, lo, hi in self.free if names[i] in ("drive_split_f", "brake_split_f", "c_roll")]
        if splits and max(splits) > 0:
            structure = replace(structure, front_fx=True)
        if any(names[i] == "P_max" for i, _, _ in self.free):
            structure = replace(structure, power_limit=True)
        return self.interval_function(structure)

    def interval_function(self, structure):
        f, lbg, ubg, rows = super().interval_function(structure)
        nv, nq, nf = f.size1_in(0), f.size1_in(1), len(self.free)
        v = ca.SX.sym("v", nv + nf)
        q = ca.SX.sym("q", nq)
        entries = [q[i] for i in range(nq)]
        for j, (i, lo, hi) in enumerate(self.free):
            entries[self.degree + 1 + i] = lo + (hi - lo) * v[nv + j]
        out = f(v[:nv], ca.vertcat(*entries))
        g = ca.Function("lap_interval_setup", [v, q], list(out), ["v", "q"], ["obj", "g", "dt"], {"cse": True})
        return g, lbg, ubg, rows

    def local_index(self, problem, N: int) -> np.ndarray:
        base = super().local_index(problem, N)
        extra = self.node_size(problem) * N + np.arange(len(self.free))
        return np.vstack([base, np.tile(extra[:, None], (1, N))])

    def build(self, problem: LapProblem, progress=None) -> dict:
        nlp = super().build(problem, progress)
        nf = len(self.free)
        nlp["lbx"] = np.concatenate([nlp["lbx"], np.zeros(nf)])
        nlp["ubx"] = np.concatenate([nlp["ubx"], np.ones(nf)])
        return nlp

    def initial_guess(self, problem: LapProblem, nlp: dict, warm_start=None) -> np.ndarray:
        nf = len(self.free)
        plain = {**nlp, "lbx": nlp["lbx"][:-nf], "ubx": nlp["ubx"][:-nf]}
        return np.concatenate([super().initial_guess(problem, plain, warm_start), np.asarray(self.start, float)])

    def extra_variable_names(self) -> list[str]:
        """The free variables' names in the violation report: ``bound NAME (free, LO:HI UNIT)``
        (a violation of ``y``'s box ``[0, 1]``, in that box's share)."""
        names, units = CarParams.names(), CarParams.units()
        return [f"bound {names[i]} (free, {lo:g}:{hi:g} {units[names[i]]})" for i, lo, hi in self.free]

    def values(self, w: np.ndarray) -> np.ndarray:
        """The free parameters' values (SI) in a solution vector ``w``."""
        y = np.asarray(w)[-len(self.free):]
        return np.array([lo + (hi - lo) * yj for (_, lo, hi), yj in zip(self.free, y)])


def _joint_warm_start(result: LapResult, y0) -> SimpleNamespace:
    """A plain lap's solution as the primal-dual start of the joint NLP (the free variables at
    ``y0`` with zero multipliers)."""
    sol = result.nlp
    nlp = replace(sol, w=np.concatenate([sol.w, y0]), lam_x=np.concatenate([sol.lam_x, np.zeros(len(y0))]))
    return SimpleNamespace(racing_line=result.racing_line, nlp=nlp)


def _plain_warm_start(sol: NLPSolution, line, nf: int) -> SimpleNamespace:
    """The joint NLP's solution as the primal-dual start of a plain lap of the optimum car."""
    nlp = replace(sol, w=sol.w[:-nf], lam_x=None if sol.lam_x is None else sol.lam_x[:-nf])
    return SimpleNamespace(racing_line=line, nlp=nlp)


@dataclass(eq=False)
class SetupOptimum:
    """The outcome of :func:`optimize_setup`.

    ``car`` the optimum car; ``free`` per name ``{lo, hi, start, optimum, dT_dp}`` (``dT_dp``
    the weighted sum's derivative at the optimum, s per unit); ``tracks`` per track
    ``{track, weight, lap_time_s_start, lap_time_s_optimum}`` (None where that lap did not
    converge, e.g. after an interrupt); ``objective_s`` NaN unless converged; ``start_laps`` and ``laps`` the
    plain laps of the start and the optimum car; ``method`` ``"joint"`` or ``"outer"``.
    """

    converged: bool
    objective_s: float
    car: CarParams
    free: dict
    tracks: list
    start_laps: list
    laps: list
    method: str
    iterations: int
    times: dict
    stopped: bool = False
    history: list = field(default_factory=list)
    joint_lap_time_s: float | None = None
    """The joint NLP's own weighted sum of lap times at its optimum (``method="joint"``; one
    track: its lap time), before the optimum car's plain laps re-solve it."""

    def as_json(self) -> dict:
        """The ``mphub.optimize/1`` document."""
        return {"schema": SCHEMA, "converged": bool(self.converged), "stopped": bool(self.stopped),
                "objective_s": float(self.objective_s) if np.isfinite(self.objective_s) else None,
                "method": self.method, "free": self.free,
                "tracks": self.tracks, "iterations": int(self.iterations), "times": self.times,
                "history": self.history}


def _weights(tracks, weights) -> np.ndarray:
    if weights is None:
        return np.ones(len(tracks))
    w = np.asarray(weights, dtype=float)
    if w.shape != (len(tracks),) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ValueError(f"give one positive weight per track ({len(tracks)}), got {list(np.atleast_1d(weights))}")
    return w


def optimize_setup(tracks, car: CarParams, free: dict, weights=None, step_m: float = 3.0, start: dict | None = None,
                   method: str = "auto", progress=None, should_stop=None, max_iter: int = 3000,
                   outer_iterations: int = 30, client=None) -> SetupOptimum:
    """The setup of ``car`` that minimises the weighted sum of lap times on ``tracks``.

    Parameters
    ----------
    tracks : a track or a list of tracks (``Track`` or a circuit's name).
    car : the starting car (``CarParams``); its other fields stay as they are.
    free : ``{NAME: (lo, hi)}``: setup fields of ``CarParams`` (:func:`check_free`), ``wing`` for
        the level of the car's aero map.
    weights : one positive weight per track (default all 1): the objective is ``sum w_i T_i``.
    step_m : the laps' collocation step (m).
    start : ``{NAME: value}`` to start from (default: the car's values, clipped into the box).
    method : ``"joint"`` (the parameters as variables of one NLP holding every track's lap, one
        solve), ``"outer"`` (L-BFGS-B on the exact sensitivities, each evaluation a warm lap per
        track) or ``"auto"`` (joint when every free parameter can be a variable, outer otherwise).
    progress : callable receiving a dict per outer iteration (``iteration``, ``objective_s``,
        ``values``, ``elapsed_s``; per IPOPT iteration for the joint solve) and ``{"stage": text}``.
    should_stop : callable; when true the search stops and returns the best point found
        (``stopped`` True, ``converged`` False).
    client : a ``dask.distributed.Client`` on which the outer method solves each evaluation's
        laps in parallel (one task per track); None solves them here, one after the other. The
        joint method solves its one NLP here.

    Returns
    -------
    SetupOptimum
    """
    t0 = time.perf_counter()
    tracks = [as_track(t) for t in (tracks if isinstance(tracks, (list, tuple)) else [tracks])]
    if not tracks:
        raise ValueError("give at least one track")
    w = _weights(tracks, weights)
    free = check_free(free, car)
    _check_search_settings(free, start, outer_iterations)
    for tr in tracks:
        check_lap_inputs(tr, car, step_m, max_iter)
    names = list(free)
    lo = np.array([free[n][0] for n in names])
    hi = np.array([free[n][1] for n in names])
    x0 = np.array([(start or {}).get(n, getattr(car, n)) for n in names], dtype=float)
    x0 = np.clip(x0, lo, hi)
    method = resolve_method(method, names)
    car0 = car.replace(**dict(zip(names, x0)))
    say = progress or (lambda info: None)
    say({"stage": f"start laps of the start car ({len(tracks)} track{'s' * (len(tracks) > 1)})"})
    start_laps = []
    for tr in tracks:
        if not (start_laps and start_laps[-1].stopped):
            start_laps.append(solve_lap(tr, car0, step_m=step_m, max_iter=max_iter, should_stop=should_stop))
    if len(start_laps) < len(tracks) or start_laps[-1].stopped:   # interrupted before the search began
        found = _Search(x0, 0, False, True, [], start_laps)
        tracks = tracks[:len(start_laps)]
    else:
        run = _joint if method == "joint" else _outer
        found = run(tracks, car0, names, lo, hi, x0, w, step_m, start_laps, say, should_stop, max_iter,
                    outer_iterations, client)
    x, iterations, converged, stopped, history, laps = (found.x, found.iterations, found.converged, found.stopped,
                                                        found.history, found.laps)
    best = car0.replace(**dict(zip(names, x.tolist())))
    dT = np.zeros(len(names))
    if all(lap.success for lap in laps) and not stopped:
        from .sensitivities import sensitivities
        for wi, lap in zip(w, laps):
            dT += wi * np.asarray(sensitivities(lap, params=names).dT_dp)
    converged = converged and all(lap.success for lap in laps) and len(laps) == len(w)
    objective = float(sum(wi * lap.lap_time_s for wi, lap in zip(w, laps))) if converged else float("nan")
    out_free = {n: {"lo": float(lo[i]), "hi": float(hi[i]), "start": float(x0[i]), "optimum": float(x[i]),
                    "dT_dp": float(dT[i]), "unit": CarParams.units()[n]} for i, n in enumerate(names)}
    time_of = lambda lap: float(lap.lap_time_s) if lap.success else None
    out_tracks = [{"track": tr.name, "weight": float(wi), "lap_time_s_start": time_of(a),
                   "lap_time_s_optimum": time_of(b)} for tr, wi, a, b in zip(tracks, w, start_laps, laps)]
    times = {"wall_s": time.perf_counter() - t0, "start_laps_s": float(sum(l.wall_s for l in start_laps))}
    return SetupOptimum(converged=converged, objective_s=objective, car=best, free=out_free, tracks=out_tracks,
                        start_laps=start_laps, laps=laps, method=method, iterations=iterations, times=times,
                        stopped=stopped, history=history, joint_lap_time_s=found.joint_lap_time_s)


@dataclass
class _Search:
    """What a search found: the best point ``x``, its laps and how the search went."""

    x: np.ndarray
    iterations: int
    converged: bool
    stopped: bool
    history: list
    laps: list
    joint_lap_time_s: float | None = None


def _joint(tracks, car0, names, lo, hi, x0, w, step_m, start_laps, say, should_stop, max_iter, outer_iterations,
           client):
    """The parameters as variables of one NLP holding every track's lap (one IPOPT solve,
    :func:`~ocp.studies.optimize_tracks.solve_tracks`), then the optimum car's plain laps."""
    from ..solver.lap import racing_line_of
    from .optimize_tracks import solve_tracks
    index = [CarParams.names().index(n) for n in names]
    y0 = (x0 - lo) / (hi - lo)
    method = SetupCollocation(step_m=step_m, max_iter=max_iter, free=tuple(zip(index, lo, hi)), start=tuple(y0))
    history = []

    def report(info):
        if "iteration" in info:
            history.append({"iteration": info["iteration"], "objective_s": info["objective"]})
        say(info)

    warm = [_joint_warm_start(lap, y0) if lap.nlp.lam_g is not None else lap for lap in start_laps]
    say({"stage": f"joint NLP: {', '.join(names)} as variables of the {', '.join(t.name for t in tracks)} "
                  f"lap{'s' * (len(tracks) > 1)}"})
    sols, run = solve_tracks(method, [LapProblem(tr, car0) for tr in tracks], w, warm, report, should_stop)
    x = np.clip(method.values(run.w), lo, hi)
    best = car0.replace(**dict(zip(names, x.tolist())))
    say({"stage": "the optimum car's lap" + "s" * (len(tracks) > 1) + ", warm"})
    laps = []
    for tr, sol in zip(tracks, sols):
        line = racing_line_of(LapProblem(tr, best), replace(sol, w=sol.w[:-len(names)]))
        laps.append(solve_lap(tr, best, step_m=step_m, max_iter=max_iter, should_stop=should_stop,
                              warm_start=_plain_warm_start(sol, line, len(names)) if sol.lam_g is not None else line))
    own = float(sum(wi * sol.dt.sum() for wi, sol in zip(w, sols)))
    return _Search(x, run.iterations, run.success, run.stopped or any(lap.stopped for lap in laps), history, laps,
                   own)


def _solve_task(track, car, step_m, max_iter, warm, names):
    """One lap of an outer evaluation and its ``dT/dp`` (on a Dask worker or here)."""
    from .sensitivities import sensitivities
    lap = solve_lap(track, car, step_m=step_m, max_iter=max_iter, warm_start=warm)
    grad = np.asarray(sensitivities(lap, params=names).dT_dp) if lap.success else np.full(len(names), np.nan)
    return lap, grad


def _projected(y, g):
    """The gradient ``g`` (s per box) projected on the box ``[0, 1]`` at ``y``: what is left where
    a bound is active and the slope points out of the box is dropped."""
    g = np.asarray(g, dtype=float)
    return np.where(y <= 1e-9, np.minimum(g, 0.0), np.where(y >= 1 - 1e-9, np.maximum(g, 0.0), g))


def _outer(tracks, car0, names, lo, hi, x0, w, step_m, start_laps, say, should_stop, max_iter, outer_iterations,
           client):
    """The outer method: L-BFGS-B on ``sum w_i T_i(p)`` with the exact sensitivities as gradient."""
    from scipy.optimize import minimize

    from .sensitivities import sensitivities
    scale = hi - lo
    warm = list(start_laps)
    cache = {}
    t0 = time.perf_counter()
    best = {"f": np.inf, "x": x0.copy(), "laps": list(start_laps), "g": np.full(len(names), np.inf)}
    history = []

    class Stop(Exception):
        pass

    def laps_at(x, warm_laps):
        """Each track's lap of the car with the free values ``x`` and its ``dT/dp``, warm from
        ``warm_laps`` (on the client's workers when there is one)."""
        car = car0.replace(**dict(zip(names, x.tolist())))
        if client is not None:
            return client.gather([client.submit(_solve_task, tr, car, step_m, max_iter, wm, names, pure=False)
                                  for tr, wm in zip(tracks, warm_laps)])
        return [_solve_task(tr, car, step_m, max_iter, wm, names) for tr, wm in zip(tracks, warm_laps)]

    def gradient_at(x):
        """The weighted ``dT/dp`` (s per unit) at ``x``, warm from the best point's laps (None if a lap fails)."""
        out = laps_at(x, best["laps"])
        return sum(wi * gr for wi, (_, gr) in zip(w, out)) if all(lap.success for lap, _ in out) else None

    def evaluate(y):
        key = tuple(np.round(y, 14))
        if key in cache:
            return cache[key]
        x = lo + scale * np.clip(y, 0, 1)
        if np.allclose(x, x0, rtol=0, atol=0) and all(l.success for l in start_laps):
            out = [(l, np.asarray(sensitivities(l, params=names).dT_dp)) for l in start_laps]
        else:
            out = laps_at(x, warm)
        laps = [lap for lap, _ in out]
        ok = all(lap.success for lap in laps)
        f = float(sum(wi * lap.lap_time_s for wi, lap in zip(w, laps))) if ok else np.inf
        g = sum(wi * gr for wi, (_, gr) in zip(w, out)) * scale if ok else np.zeros(len(names))
        if ok:
            warm[:] = laps
            if f < best["f"]:
                best.update(f=f, x=x.copy(), laps=laps, g=g)
        history.append({"iteration": len(history), "objective_s": f, "values": dict(zip(names, x.tolist())),
                        "elapsed_s": time.perf_counter() - t0})
        say(history[-1])
        cache[key] = (f if ok else 1e9, g)
        if should_stop is not None and should_stop():
            raise Stop
        return cache[key]

    stopped = False
    try:
        res = minimize(evaluate, (x0 - lo) / scale, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * len(names),
                       options={"maxiter": outer_iterations, "ftol": 1e-10, "gtol": 1e-5})
        # the laps' own tolerance makes the objective noisy at 1e-7 s: a line search that ends
        # there at a point that is stationary within GRADIENT_TOLERANCE_S is converged too
        stationary = np.abs(_projected((best["x"] - lo) / scale, best["g"])).max() <= GRADIENT_TOLERANCE_S
        if not (res.success or stationary):
            stationary = _kink_minimum(best["x"], best["g"], lo, hi, names, gradient_at, say)
        converged, iterations = bool(res.success) or bool(stationary), int(res.nit)
    except Stop:
        stopped, converged, iterations = True, False, len(history)
    return _Search(best["x"], iterations, converged, stopped, history, best["laps"])


KINK_SHARE = 2.5e-3
"""How far either side of a point (a share of the box) :func:`_kink_minimum` takes its slopes."""


def _kink_minimum(x, g, lo, hi, names, gradient_at, say) -> bool:
    """Whether the point ``x`` (free values; ``g`` its projected slopes, s per box, not all zero)
    is a minimum at a kink of the weighted lap time (the brake split at which front and rear
    brakes saturate together): for every free value whose slope exceeds the tolerance, the
    one-sided slopes :data:`KINK_SHARE` of the box either side (``gradient_at``: the weighted
    ``dT/dp`` in s per unit at other values, None where a lap fails) bracket zero, the left one at
    most and the right one at least ``-+GRADIENT_TOLERANCE_S`` per box."""
    scale = hi - lo
    for i in np.flatnonzero(np.abs(_projected((x - lo) / scale, g)) > GRADIENT_TOLERANCE_S):
        slopes = []
        for sign in (-1.0, 1.0):
            xi = x.copy()
            xi[i] = np.clip(x[i] + sign * KINK_SHARE * scale[i], lo[i], hi[i])
            grad = gradient_at(xi)
            if grad is None:
                return False
            slopes.append(float(grad[i]) * scale[i])
        left, right = slopes
        minimum = left <= GRADIENT_TOLERANCE_S and right >= -GRADIENT_TOLERANCE_S
        say({"stage": f"{names[i]}: one-sided slopes {left:+.2e} and {right:+.2e} s per box "
                      f"{100 * KINK_SHARE:g} % of the box either side of the best point: "
                      f"{'a minimum at a kink' if minimum else 'not a minimum'}"})
        if not minimum:
            return False
    return True
