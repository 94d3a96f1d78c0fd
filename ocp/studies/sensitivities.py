"""Lap-time sensitivities to the car's parameters from one solved NLP (the envelope theorem).

At a regular optimum the derivative of the optimal objective with respect to a parameter is the
partial derivative of the Lagrangian at the solution. Here the Lagrangian of the transcribed NLP
(scaled variables ``w``, interval parameters ``q_k``) is

    L = sum_k [obj_k(v_k, q_k) + lam_k' g_k(v_k, q_k)] + lam_x' w  with bounds  lbx(p) <= w <= ubx(p),

so ``dJ*/dp = sum_k dL_k/dq_k dq_k/dp - sum_i lam_x,i db_i/dp`` (``b_i`` the bound on the side its
multiplier says is active). The first term is evaluated interval by interval with a parameter
Jacobian of the interval Function (assembled as the rest of the NLP is); the second holds the
bound-type parameters (speed, steering and force limits, the car's width on the track limits).
The peak slip angles of the slip limit are functions of ``B, C, E`` (implicit derivative of
``x - E (x - atan x) = tan(pi/(2C))``), chained in.

The objective ``J = T + R`` holds the control regularisation ``R``; the reported lap time is ``T``.
``dT*/dp = dJ*/dp - dR*/dp`` with ``dR*/dp = grad R' dw*/dp``, computed with one adjoint solve of
the KKT system at the solution (the interior-point form: each inequality and bound enters with
``Sigma = |multiplier| / distance``, so no active set has to be guessed): ``K y = [grad R; 0]``,
``dR*/dp = -d/dp [y_w' grad_w L + y_lam' g] + sum_i y_bound,i db_i/dp``. Both terms split over
the intervals, so every interval has its share of ``dT*/dp``; the shares add up to the total.

The claim needs a converged, regular optimum: :func:`sensitivities` reports the KKT residual
(recomputed from the solution), the constraint violation, the residual of the KKT solve (a singular
matrix: dependent active constraints) and the weakly active constraints, and marks the result
unreliable instead of presenting it as fact when the solve did not converge or one of them fails.
"""
from __future__ import annotations

import csv
import io
import json
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mphub_sym.json_data import json_safe
from mphub_sym.params import KINDS, CarParams
from mphub_sym.tyre import peak_slip_angle_derivatives

from ..solver import assembly
from ..solver.problem import LapStructure
from ..solver.transcription import RadauCollocation

__all__ = ["Sensitivities", "sensitivities", "SCHEMA", "BOUND_PARAMETERS",
           "KKT_RESIDUAL_LIMIT", "DEFAULT_KINDS", "parse_kinds"]

SCHEMA = "mphub.sensitivities/1"
BOUND_PARAMETERS = ("v_min", "v_max", "delta_max", "F_drive_max", "F_brake_max", "width")
"""Car parameters that enter the NLP as variable bounds (through the bound multipliers)."""
KKT_RESIDUAL_LIMIT = 1e-5
"""Largest scaled stationarity residual ``|grad J + J' lam + lam_x|_inf / (1 + |grad J|_inf)``
for which the envelope theorem is trusted (IPOPT's tolerance is 1e-6 on its own scaled measure)."""
WEAK_MULTIPLIER = 1e-7
"""A constraint is weakly active when it is at its bound (distance below ``WEAK_DISTANCE``) with a
multiplier below this (s per scaled unit): strict complementarity fails there, and the active
set (so the solution's derivative, though not the envelope value) is ambiguous."""
WEAK_DISTANCE = 1e-6
_DEAD = 1e-300
DEFAULT_KINDS = ("setup",)
"""The parameter kinds that the printed ranking and the plots show unless asked for others: what a
team changes (``mphub_sym.params.KINDS``)."""


def parse_kinds(text: str) -> tuple[str, ...]:
    """``"setup,environment"`` as a tuple of kinds (``"all"``: every kind, setup first); raises
    ``ValueError`` naming an unknown kind."""
    if text.strip() == "all":
        return KINDS
    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise ValueError(f"unknown parameter kind {bad[0]!r}" if bad else "no parameter kind given"
                         + f" (use a comma-separated list of {', '.join(KINDS)}, or all)")
    return tuple(dict.fromkeys(kinds))


def _interval_lagrangian(obj, g, lam):
    """An interval's share of the Lagrangian, ``obj + lam' g`` (the bound terms are added apart)."""
    return obj + ca.dot(lam, g)


@lru_cache(maxsize=16)
def _sensitivity_functions(structure: LapStructure, degree: int, regularisation: tuple):
    """The interval Functions the sensitivities need, SX (evaluated in CasADi's VM; built once a
    process per structure): ``param(v, q, lam, yv, ylam) -> (dL/dq, dphi/dq)`` with
    ``L = obj + lam' g`` and ``phi = (dL/dv) yv + ylam' g``, ``reg_grad(v, q)``, the gradient of
    the regularisation ``obj - dt`` in ``v``, the transcription ``method``, and the interval
    Function ``f`` with its row ``names`` (for a result without its solve's live Functions)."""
    method = RadauCollocation(degree=degree, regularisation=regularisation, compile=False)
    f, lbg, ubg, names = method.interval_function(structure)
    v = ca.SX.sym("v", f.sparsity_in(0))
    q = ca.SX.sym("q", f.sparsity_in(1))
    obj, g, dt = f(v, q)
    lam = ca.SX.sym("lam", g.shape[0])
    yv = ca.SX.sym("yv", v.shape[0])
    ylam = ca.SX.sym("ylam", g.shape[0])
    L = _interval_lagrangian(obj, g, lam)
    phi = ca.jtimes(L, v, yv) + ca.dot(ylam, g)
    param = ca.Function("lap_interval_param", [v, q, lam, yv, ylam], [ca.gradient(L, q), ca.gradient(phi, q)],
                        ["v", "q", "lam", "yv", "ylam"], ["dL_dq", "dphi_dq"], {"cse": True})
    reg_grad = ca.Function("lap_interval_reg_grad", [v, q], [ca.gradient(obj - dt, v)], ["v", "q"], ["grad_R"],
                           {"cse": True})
    return param, reg_grad, method, f, names


@dataclass
class Sensitivities:
    """Lap-time sensitivities of one solved lap (see :func:`sensitivities`).

    ``names`` the parameters, ``values`` their values, ``units`` and ``kinds`` (``setup``,
    ``environment``, ``model``: ``mphub_sym.params.KINDS``) by name; ``dT_dp`` the derivative
    of the reported lap time (s per unit), ``dT_per_percent_s`` the change for +1 % of the value;
    ``per_interval`` (n_params x N) each interval's share of ``dT_dp`` (they add up to it), ``s_m``
    the intervals' start; ``dJ_dp`` the derivative of the regularised objective and
    ``regularisation`` its part ``dR/dp`` (``dT_dp = dJ_dp - regularisation``); ``zero_reason``
    why a parameter reports 0 (an infinite limit has no constraint); ``kkt`` the optimality
    measures; ``warnings`` what makes the values doubtful; ``reliable`` whether none does.
    """

    lap_time_s: float
    names: tuple
    values: np.ndarray
    units: dict
    dT_dp: np.ndarray
    dT_per_percent_s: np.ndarray
    per_interval: np.ndarray
    s_m: np.ndarray
    dJ_dp: np.ndarray
    regularisation: np.ndarray
    zero_reason: dict
    notes: dict
    kkt: dict
    warnings: list
    reliable: bool
    track: str = ""
    car: str = ""
    cost_s: float = 0.0
    timings: dict = field(default_factory=dict)
    kinds: dict = field(default_factory=CarParams.kinds)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def ranked(self, kinds=KINDS) -> list[str]:
        """Names of the parameters of ``kinds``, kind by kind in that order (setup first by
        default), each kind's by decreasing ``|dT_per_percent_s|``."""
        order = np.argsort(-np.abs(self.dT_per_percent_s), kind="stable")
        return [self.names[i] for k in kinds for i in order if self.kinds[self.names[i]] == k]

    def as_json(self) -> dict:
        """The ``mphub.sensitivities/1`` document."""
        fin = lambda x: float(x) if np.isfinite(x) else None
        params = {}
        for i, name in enumerate(self.names):
            params[name] = {"value": fin(self.values[i]), "unit": self.units[name], "kind": self.kinds[name],
                            "dT_dp": float(self.dT_dp[i]), "dT_per_percent_s": float(self.dT_per_percent_s[i])}
        per = {"s_m": self.s_m.tolist()}
        per.update({name: self.per_interval[i].tolist() for i, name in enumerate(self.names)})
        return {"schema": SCHEMA, "lap_time_s": float(self.lap_time_s), "parameters": params, "per_interval": per,
                "track": self.track, "car": self.car, "reliable": bool(self.reliable),
                "warnings": list(self.warnings), "zero_reasons": dict(self.zero_reason), "notes": dict(self.notes),
                "kkt": self.kkt}

    def to_json(self) -> str:
        return json.dumps(json_safe(self.as_json()), indent=1)

    def to_csv(self) -> str:
        """One row per parameter, ranked kind by kind (:meth:`ranked`, setup first): name, kind,
        unit, value, dT_dp, dT_per_percent_s, regularisation part, zero reason."""
        buf = io.StringIO()
        wr = csv.writer(buf, lineterminator="\n")
        wr.writerow(["parameter", "kind", "unit", "value", "dT_dp_s_per_unit", "dT_per_percent_s",
                     "dR_dp_s_per_unit", "zero_reason"])
        for name in self.ranked():
            i = self.index(name)
            wr.writerow([name, self.kinds[name], self.units[name], repr(float(self.values[i])), repr(float(self.dT_dp[i])),
                         repr(float(self.dT_per_percent_s[i])), repr(float(self.regularisation[i])),
                         self.zero_reason.get(name, "")])
        return buf.getvalue()


class _Activity(NamedTuple):
    """Where each constraint row (or variable bound) stands at the solution (:func:`_classify`):
    ``distance`` to the bound its multiplier points at (inf where that bound is infinite),
    ``sigma = |multiplier| / distance`` (the interior-point weight; inf for an equality, 0 for
    an infinite bound), ``upper`` whether the multiplier points at the upper bound, ``equality``
    whether the row is an equality (``lo == hi``)."""

    distance: np.ndarray
    sigma: np.ndarray
    upper: np.ndarray
    equality: np.ndarray


def _classify(value, lo, hi, lam) -> _Activity:
    """Distance to the bound a multiplier points at, and ``Sigma = |lam| / distance`` (0 where
    the bound is infinite); equalities (``lo == hi``) get ``Sigma = inf``."""
    upper = lam > 0
    bound = np.where(upper, hi, lo)
    dist = np.where(upper, hi - value, value - lo)
    finite = np.isfinite(bound)
    dist = np.where(finite, np.maximum(dist, 0.0), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.where(finite, np.abs(lam) / np.maximum(dist, _DEAD), 0.0)
    eq = lo == hi
    sigma = np.where(eq, np.inf, sigma)
    return _Activity(dist, sigma, upper, eq)


def _bound_derivatives(method: RadauCollocation, load_transfer: str, N: int) -> dict:
    """``{name: (dlbx/dp, dubx/dp)}`` (each ``(nw, N)``, scaled units) of the bound-type car
    parameters: the speed limits on ``vx``, the steering and force limits on the controls, the
    car's width on the track limits (``n_max = w_left - width/2``, ``n_min = -(w_right - width/2)``)."""
    d = method.degree
    nw = method.node_size(load_transfer)
    Sz, Su, _ = method.scales()
    out = {name: (np.zeros((nw, N)), np.zeros((nw, N))) for name in BOUND_PARAMETERS}
    for j in range(d):
        out["v_min"][0][5 * j] = 1 / Sz[0]
        out["v_max"][1][5 * j] = 1 / Sz[0]
        out["width"][0][5 * j + 3] = 0.5 / Sz[3]
        out["width"][1][5 * j + 3] = -0.5 / Sz[3]
    out["delta_max"][0][5 * d] = -1 / Su[0]
    out["delta_max"][1][5 * d] = 1 / Su[0]
    out["F_drive_max"][1][5 * d + 1] = 1 / Su[1]
    out["F_brake_max"][1][5 * d + 2] = 1 / Su[2]
    return out


@dataclass(frozen=True)
class _Intervals:
    """The solved NLP seen interval by interval.

    Attributes
    ----------
    funs : assembly.IntervalFunctions
        One interval's value, gradient, Jacobian and Lagrangian-Hessian Functions.
    index : ndarray of int, (nv, N)
        ``index[i, k]``: the position in ``w`` of interval ``k``'s local variable ``i``.
    w : ndarray, (nv, N)
        Each interval's variables at the solution, ``w[index]`` (scaled).
    q : ndarray, (nq, N)
        Each interval's parameters ``[kappa_k, h, car, alpha_peak]``.
    lam : ndarray, (rows, N)
        Each interval's constraint multipliers.
    """

    funs: assembly.IntervalFunctions
    index: np.ndarray
    w: np.ndarray
    q: np.ndarray
    lam: np.ndarray

    @property
    def count(self) -> int:
        """The number of intervals ``N``."""
        return self.index.shape[1]

    @property
    def rows(self) -> int:
        """Constraint rows per interval."""
        return self.lam.shape[0]


def _solved_intervals(sol, method: RadauCollocation, f_int: ca.Function, load_transfer: str) -> _Intervals:
    """The solution ``sol`` laid out by interval, with the solve's own interval Functions where
    this process still has them (``sol.live``), else rebuilt from ``f_int``."""
    N = sol.s.size
    if sol.live is not None:
        funs, index = sol.live["funs"], sol.live["index"]
    else:
        funs = assembly.interval_functions(f_int)
        index = method.local_index(load_transfer, N)
    rows = sol.bounds["lbg"].size // N
    return _Intervals(funs=funs, index=index, w=sol.w[index], q=method.interval_parameters(sol.par, N),
                      lam=sol.lam_g.reshape((rows, N), order="F"))


@dataclass(frozen=True)
class _IntervalDerivatives:
    """Every interval's derivatives at the solution, one column per interval: ``objective_grad``
    (nv, N), ``constraints`` (rows, N), ``jacobian_nz`` and ``hessian_nz`` (the nonzeros of
    ``dg/dv`` and of the Lagrangian's Hessian, in the order of the interval Functions'
    sparsities), ``regularisation_grad`` (nv, N) the gradient of ``R = obj - dt``."""

    objective_grad: np.ndarray
    constraints: np.ndarray
    jacobian_nz: np.ndarray
    hessian_nz: np.ndarray
    regularisation_grad: np.ndarray


def _interval_derivatives(iv: _Intervals, reg_grad_fun: ca.Function) -> _IntervalDerivatives:
    """Evaluate the interval Functions (mapped over the ``N`` intervals) at the solution; the
    Lagrangian's Hessian is that of ``obj + lam' g`` (objective multiplier 1)."""
    N = iv.count
    _, objective_grad = iv.funs.grad.map(N)(iv.w, iv.q)
    constraints, jacobian_nz = iv.funs.jac.map(N)(iv.w, iv.q)
    hessian_nz = iv.funs.hess.map(N)(iv.w, iv.q, np.ones((1, N)), iv.lam)
    return _IntervalDerivatives(np.array(objective_grad), np.array(constraints), np.array(jacobian_nz),
                                np.array(hessian_nz), np.array(reg_grad_fun.map(N)(iv.w, iv.q)))


@dataclass(frozen=True)
class _NlpDerivatives:
    """The NLP's derivatives at the solution in its scaled variables ``w`` (``n_w`` of them):
    ``objective_grad`` of ``J = T + R``, ``regularisation_grad`` of ``R``, the ``constraints``
    ``g``, their ``jacobian`` ``dg/dw`` and the ``hessian`` of the Lagrangian ``J + lam' g``
    (both triangles)."""

    objective_grad: np.ndarray
    regularisation_grad: np.ndarray
    constraints: np.ndarray
    jacobian: sp.csr_matrix
    hessian: sp.csr_matrix


def _assemble(iv: _Intervals, local: _IntervalDerivatives, n_w: int) -> _NlpDerivatives:
    """Scatter the intervals' derivatives into the NLP's (a variable shared by two intervals
    sums their parts), as :mod:`ocp.assembly` does for the solve."""
    flat = iv.index.ravel(order="F")
    gather = lambda a: np.bincount(flat, weights=a.ravel(order="F"), minlength=n_w)
    jacobian = sp.csr_matrix((local.jacobian_nz.ravel(order="F"), assembly.jacobian_entries(iv.funs, iv.index)),
                             shape=(iv.rows * iv.count, n_w))
    hessian = sp.csr_matrix((local.hessian_nz.ravel(order="F"), assembly.hessian_entries(iv.funs, iv.index)),
                            shape=(n_w, n_w))
    return _NlpDerivatives(gather(local.objective_grad), gather(local.regularisation_grad),
                           local.constraints.ravel(order="F"), jacobian, hessian)


def _optimality(sol, nlp: _NlpDerivatives, rows: _Activity, bounds: _Activity) -> dict:
    """The optimality measures of the solution: ``stationarity`` (the scaled KKT residual
    ``|grad J + J' lam + lam_x|_inf / (1 + |grad J|_inf)``), ``max_violation`` of the
    constraints and bounds, ``complementarity`` (the largest ``|multiplier| distance``)."""
    w, g = sol.w, nlp.constraints
    lbx, ubx, lbg, ubg = (sol.bounds[k] for k in ("lbx", "ubx", "lbg", "ubg"))
    stationarity = nlp.objective_grad + nlp.jacobian.T @ sol.lam_g + sol.lam_x
    residual = float(np.abs(stationarity).max() / (1 + np.abs(nlp.objective_grad).max()))
    violation = max(float(np.maximum(np.maximum(lbg - g, g - ubg), 0).max(initial=0)),
                    float(np.maximum(np.maximum(lbx - w, w - ubx), 0).max(initial=0)))
    finite_or_0 = lambda a: np.where(np.isfinite(a), a, 0.0)
    complementarity = max(
        float(np.max(np.where(rows.equality, 0, np.abs(sol.lam_g) * finite_or_0(rows.distance)), initial=0)),
        float(np.max(np.abs(sol.lam_x) * finite_or_0(bounds.distance), initial=0)))
    return {"stationarity": residual, "max_violation": violation, "complementarity": complementarity}


def _weakly_active(sol, rows: _Activity, bounds: _Activity, row_names, rows_per_interval: int) -> tuple[int, dict]:
    """The number of weakly active constraints and bounds (at the bound, distance below
    :data:`WEAK_DISTANCE`, with a multiplier below :data:`WEAK_MULTIPLIER`) and their count by
    kind (the constraint row's name, ``bound`` for a variable bound)."""
    weak_g = ~rows.equality & (rows.distance < WEAK_DISTANCE) & (np.abs(sol.lam_g) < WEAK_MULTIPLIER)
    weak_x = np.isfinite(bounds.distance) & (bounds.distance < WEAK_DISTANCE) & (np.abs(sol.lam_x) < WEAK_MULTIPLIER)
    kinds = {}
    for i in np.flatnonzero(weak_g):
        kind = row_names[i % rows_per_interval].split(" (")[0]
        kinds[kind] = kinds.get(kind, 0) + 1
    if weak_x.any():
        kinds["bound"] = int(weak_x.sum())
    return int(weak_g.sum() + weak_x.sum()), kinds


@dataclass(frozen=True)
class _KKTSystem:
    """The interior-point KKT matrix ``[[H_c, A'], [A, -D]]`` at the solution.

    The rows kept in ``A`` are the equalities and the inequalities and bounds with ``Sigma > 1``
    (active: their ``-1/Sigma`` in ``D`` is small); the others with ``Sigma > 0`` are condensed
    into ``H_c = H + Sigma_x + J_c' Sigma_g J_c``.

    Attributes
    ----------
    matrix : scipy.sparse.csc_matrix
        The KKT matrix, ``n_w + kept_rows.sum() + kept_bounds.size`` square.
    kept_rows, condensed_rows : ndarray of bool
        The constraint rows in ``A`` and those condensed into ``H_c``.
    kept_bounds : ndarray of int
        The variables whose bound is in ``A``, in the order of ``A``'s last rows.
    condensed_bounds : ndarray of bool
        The variables whose bound is condensed into ``H_c``.
    condensed_jacobian : scipy.sparse.csr_matrix
        ``J_c``, the condensed rows of ``dg/dw``.
    """

    matrix: sp.csc_matrix
    kept_rows: np.ndarray
    condensed_rows: np.ndarray
    kept_bounds: np.ndarray
    condensed_bounds: np.ndarray
    condensed_jacobian: sp.csr_matrix

    @property
    def n_w(self) -> int:
        """The number of NLP variables."""
        return self.matrix.shape[0] - int(self.kept_rows.sum()) - self.kept_bounds.size


def _kkt_system(nlp: _NlpDerivatives, rows: _Activity, bounds: _Activity) -> _KKTSystem:
    """The KKT matrix of the solution (see :class:`_KKTSystem`): no active set is guessed, each
    inequality and bound enters with its interior-point weight ``Sigma``."""
    n_w = nlp.hessian.shape[0]
    kept_rows = rows.equality | (rows.sigma > 1)
    condensed_rows = ~kept_rows & (rows.sigma > 0)
    kept_bounds_mask = bounds.sigma > 1
    condensed_bounds = ~kept_bounds_mask & (bounds.sigma > 0)
    Jc = nlp.jacobian[np.flatnonzero(condensed_rows)]
    Hc = (nlp.hessian + sp.diags(np.where(condensed_bounds, bounds.sigma, 0.0))
          + Jc.T @ sp.diags(rows.sigma[condensed_rows]) @ Jc)
    Jk = nlp.jacobian[np.flatnonzero(kept_rows)]
    kept_bounds = np.flatnonzero(kept_bounds_mask)
    selection = sp.csr_matrix((np.ones(kept_bounds.size), (np.arange(kept_bounds.size), kept_bounds)),
                              shape=(kept_bounds.size, n_w))
    with np.errstate(divide="ignore"):
        row_weights = np.where(rows.equality[kept_rows], 0.0, 1 / rows.sigma[kept_rows])
    A = sp.vstack([Jk, selection]).tocsr()
    D = np.concatenate([row_weights, 1 / bounds.sigma[kept_bounds]])
    matrix = sp.bmat([[Hc, A.T], [A, -sp.diags(D)]], format="csc")
    return _KKTSystem(matrix, kept_rows, condensed_rows, kept_bounds, condensed_bounds, Jc)


def _solve_kkt(K: sp.csc_matrix, rhs: np.ndarray) -> tuple[np.ndarray, float]:
    """``y`` with ``K y = rhs`` by sparse LU (one step of iterative refinement where the
    residual is above 1e-12), and the residual ``|K y - rhs|_inf / max(1, |rhs|_inf)``. An
    exactly singular ``K`` (dependent active constraints) gives ``y = 0`` and an infinite residual;
    a non-finite ``y`` is replaced by 0 (the regularisation part left out, and warned of)."""
    try:
        lu = spla.splu(K, permc_spec="COLAMD", options={"SymmetricMode": False})
        y = lu.solve(rhs)
        scale = max(1.0, np.abs(rhs).max())
        residual = float(np.abs(K @ y - rhs).max() / scale)
        if residual > 1e-12:
            y = y + lu.solve(rhs - K @ y)
            residual = float(np.abs(K @ y - rhs).max() / scale)
    except RuntimeError:
        y, residual = np.full(K.shape[0], np.nan), float("inf")
    if not np.all(np.isfinite(y)):
        y = np.zeros(K.shape[0])
    return y, residual


@dataclass(frozen=True)
class _Adjoint:
    """The adjoint of the regularisation, ``K y = [grad R; 0]``, spread back over the NLP:
    ``w`` its variable part (n_w), ``lam`` one value per constraint row, ``bound`` one per
    variable bound (a condensed row or bound gets ``Sigma`` times its row of ``J y_w``)."""

    w: np.ndarray
    lam: np.ndarray
    bound: np.ndarray


def _regularisation_adjoint(system: _KKTSystem, y: np.ndarray, rows: _Activity, bounds: _Activity) -> _Adjoint:
    """The solution ``y`` of the KKT system split into its parts (see :class:`_Adjoint`)."""
    n_w = system.n_w
    n_kept = int(system.kept_rows.sum())
    y_w = y[:n_w]
    y_lam = np.zeros(system.kept_rows.size)
    y_lam[system.kept_rows] = y[n_w:n_w + n_kept]
    y_lam[system.condensed_rows] = rows.sigma[system.condensed_rows] * (system.condensed_jacobian @ y_w)
    y_bound = np.zeros(n_w)
    y_bound[system.kept_bounds] = y[n_w + n_kept:]
    cb = system.condensed_bounds
    y_bound[cb] = bounds.sigma[cb] * y_w[cb]
    return _Adjoint(y_w, y_lam, y_bound)


def _peak_slip_angle_jacobian(car: CarParams, structure: LapStructure) -> np.ndarray:
    """``(2, n_params)``: the derivatives of the front and rear peak slip angles (interval
    parameters of the slip limit) with respect to the car's parameters (``B, C, E`` of that
    axle); zero without a slip limit."""
    all_names = CarParams.names()
    dalpha = np.zeros((2, CarParams.size()))
    if structure.slip_limit:
        for axle, tyre in ((0, ("B_f", "C_f", "E_f")), (1, ("B_r", "C_r", "E_r"))):
            for n, dv in zip(tyre, peak_slip_angle_derivatives(*(getattr(car, n) for n in tyre))):
                dalpha[axle, all_names.index(n)] = dv
    return dalpha


def _car_rows(degree: int) -> tuple[slice, slice]:
    """Where the car's vector and the peak slip angles sit in the interval parameters
    ``q = [kappa (degree), h, car, alpha_peak (2)]``."""
    start = degree + 1 + CarParams.size()
    return slice(degree + 1, start), slice(start, start + 2)


def _interval_shares(param_fun: ca.Function, iv: _Intervals, adjoint: _Adjoint, dalpha: np.ndarray,
                     degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Each interval's share (n_params, N) of ``dJ*/dp`` (``dL_k/dq_k dq_k/dp``, the envelope
    theorem) and of ``dR*/dp`` (``-d/dp [y_w' grad_w L + y_lam' g]`` of the interval), from the
    intervals' parameter Jacobians; the bound terms are added by :func:`_with_bound_shares`."""
    adjoint_w = adjoint.w[iv.index]
    adjoint_lam = adjoint.lam.reshape((iv.rows, iv.count), order="F")
    dL_dq, dphi_dq = (np.array(a) for a in param_fun.map(iv.count)(iv.w, iv.q, iv.lam, adjoint_w, adjoint_lam))
    car, alpha = _car_rows(degree)
    envelope = dL_dq[car] + dalpha.T @ dL_dq[alpha]
    regularisation = -(dphi_dq[car] + dalpha.T @ dphi_dq[alpha])
    return envelope, regularisation


def _with_bound_shares(envelope: np.ndarray, regularisation: np.ndarray, bound_derivs: dict, sol,
                       adjoint: _Adjoint, bounds: _Activity) -> tuple[np.ndarray, np.ndarray]:
    """The interval shares with the bound-type parameters' terms added: ``-lam_x db/dp``
    (envelope) and ``+ y_bound db/dp`` (regularisation), ``b`` the bound on the side its
    multiplier points at (copies; the arguments are left as they are)."""
    envelope, regularisation = envelope.copy(), regularisation.copy()
    N = envelope.shape[1]
    lam_x = sol.lam_x.reshape((-1, N), order="F")
    y_bound = adjoint.bound.reshape((-1, N), order="F")
    upper = bounds.upper.reshape((-1, N), order="F")
    all_names = CarParams.names()
    for name, (dlo, dhi) in bound_derivs.items():
        db = np.where(upper, dhi, dlo)
        i = all_names.index(name)
        envelope[i] -= np.sum(lam_x * db, axis=0)
        regularisation[i] += np.sum(y_bound * db, axis=0)
    return envelope, regularisation


def _casadi_interval_part(sol, dalpha: np.ndarray, degree: int) -> np.ndarray | None:
    """The interval part of ``dJ*/dp`` from CasADi's own ``lam_p`` of the whole NLP (reverse AD
    through the mapped NLP, not this assembly): an independent total, None without ``lam_p``."""
    if sol.lam_p is None:
        return None
    start = degree * sol.s.size + 1                  # after the curvatures and h
    minus_lam_p = -np.asarray(sol.lam_p)
    npar = CarParams.size()
    return minus_lam_p[start:start + npar] + dalpha.T @ minus_lam_p[start + npar:]


def _reliability_warnings(result, kkt: dict) -> list[str]:
    """What makes the sensitivities doubtful: no convergence, a KKT residual above
    :data:`KKT_RESIDUAL_LIMIT`, a constraint violation, a singular KKT matrix."""
    warnings = []
    if not result.success:
        warnings.append(f"the solve did not converge ({result.status}): the envelope theorem needs an optimum, "
                        "these derivatives may be wrong")
    if kkt["stationarity"] > KKT_RESIDUAL_LIMIT:
        warnings.append(f"KKT stationarity residual {kkt['stationarity']:.1e} above {KKT_RESIDUAL_LIMIT:g}: "
                        "not at an optimum")
    if kkt["max_violation"] > 1e-5:
        warnings.append(f"constraint violation {kkt['max_violation']:.1e}: not at a feasible point")
    if not kkt["kkt_solve_residual"] <= 1e-6:
        warnings.append(f"the KKT matrix is singular or ill-conditioned (solve residual "
                        f"{kkt['kkt_solve_residual']:.1e}): the active constraints may be dependent (the "
                        "multipliers not unique), and the regularisation part is doubtful or left out")
    return warnings


def _checked_names(params) -> tuple:
    """The parameter names asked for (every car parameter by default); raises ``ValueError``
    naming an unknown one."""
    if isinstance(params, str):
        params = (params,)
    names = tuple(CarParams.names()) if params is None else tuple(params)
    unknown = [repr(n) if not isinstance(n, str) else n for n in names if n not in CarParams.names()]
    if unknown:
        raise ValueError(f"unknown car parameter(s) {', '.join(unknown)}; the car has {', '.join(CarParams.names())}")
    return names


@contextmanager
def _timed(timings: dict, key: str):
    """Add the wall time of the block to ``timings[key]`` (s)."""
    t0 = time.perf_counter()
    yield
    timings[key] = timings.get(key, 0.0) + time.perf_counter() - t0


def sensitivities(result, params=None) -> Sensitivities:
    """Derivatives of the lap time of a solved lap with respect to the car's parameters.

    Parameters
    ----------
    result : a :class:`~ocp.solver.lap.LapResult` of :func:`ocp.solve_lap` (with its multipliers).
    params : parameter names (default: every field of ``CarParams``; the track and the step are
        not car parameters).

    Returns
    -------
    Sensitivities
        ``dT_dp`` in s per unit and ``dT_per_percent_s`` in s per +1 % of the value, each
        interval's share, the optimality measures and warnings. A parameter whose limit is
        infinite (no constraint row, or an infinite bound) reports 0 with the reason.

    Raises
    ------
    TypeError
        For another type than ``LapResult``.
    ValueError
        When the result carries no multipliers (a failed solve's best iterate that was not
        IPOPT's last one) or names an unknown parameter.
    """
    from ..solver.lap import LapResult
    if not isinstance(result, LapResult):
        raise TypeError(f"result must be a LapResult of ocp.solve_lap, got {type(result).__name__}")
    t0 = time.perf_counter()
    timings = {}
    sol = result.nlp
    names = _checked_names(params)
    if sol.lam_g is None or sol.lam_x is None or sol.par is None:
        raise ValueError("this result carries no multipliers (the best iterate of a failed solve): "
                         "sensitivities need IPOPT's final primal-dual point")
    with _timed(timings, "setup_s"):
        structure = LapStructure.of(result.car, result.load_transfer, bool(getattr(result, "slip_limit", True)))
        param_fun, reg_grad_fun, method, f_int, row_names = _sensitivity_functions(structure, sol.degree,
                                                                                   tuple(sol.regularisation))
        iv = _solved_intervals(sol, method, f_int, result.load_transfer)
    with _timed(timings, "evaluate_s"):
        local = _interval_derivatives(iv, reg_grad_fun)
    with _timed(timings, "assemble_s"):
        nlp = _assemble(iv, local, sol.w.size)
        rows = _classify(nlp.constraints, sol.bounds["lbg"], sol.bounds["ubg"], sol.lam_g)
        bounds = _classify(sol.w, sol.bounds["lbx"], sol.bounds["ubx"], sol.lam_x)
        kkt = _optimality(sol, nlp, rows, bounds)
        system = _kkt_system(nlp, rows, bounds)
    with _timed(timings, "kkt_solve_s"):
        y, kkt["kkt_solve_residual"] = _solve_kkt(system.matrix, np.concatenate(
            [nlp.regularisation_grad, np.zeros(system.matrix.shape[0] - sol.w.size)]))
    adjoint = _regularisation_adjoint(system, y, rows, bounds)
    with _timed(timings, "param_jacobian_s"):
        dalpha = _peak_slip_angle_jacobian(result.car, structure)
        interval_envelope, interval_regularisation = _interval_shares(param_fun, iv, adjoint, dalpha, method.degree)
    shares_J, shares_R = _with_bound_shares(interval_envelope, interval_regularisation,
                                            _bound_derivatives(method, result.load_transfer, iv.count),
                                            sol, adjoint, bounds)
    kkt["weakly_active"], kkt["weakly_active_kinds"] = _weakly_active(sol, rows, bounds, row_names, iv.rows)
    kkt["active_inequalities"] = int((~rows.equality & system.kept_rows).sum())
    kkt["active_bounds"] = int(system.kept_bounds.size)
    casadi_part = _casadi_interval_part(sol, dalpha, method.degree)
    if casadi_part is not None:
        kkt["interval_part_vs_casadi_lam_p"] = float(np.max(np.abs(interval_envelope.sum(axis=1) - casadi_part))
                                                     / max(1e-30, np.max(np.abs(casadi_part))))
    return _result(result, names, shares_J, shares_R, kkt, structure, timings, t0)


def _result(result, names: tuple, shares_J: np.ndarray, shares_R: np.ndarray, kkt: dict,
            structure: LapStructure, timings: dict, t0: float) -> Sensitivities:
    """The :class:`Sensitivities` of ``names`` from all the car parameters' interval shares of
    ``dJ*/dp`` and ``dR*/dp`` (``dT*/dp = dJ*/dp - dR*/dp``); a parameter with an infinite
    limit reports 0 (:func:`_zero_reasons`)."""
    car = result.car
    sel = [CarParams.names().index(n) for n in names]
    values = car.vector()[sel]
    per = (shares_J - shares_R)[sel]
    dT = per.sum(axis=1)
    zero_reason = _zero_reasons(car, names)
    for n in zero_reason:
        dT[names.index(n)] = 0.0
        per[names.index(n)] = 0.0
    with np.errstate(invalid="ignore"):
        pct = np.where(np.isfinite(values), dT * np.where(np.isfinite(values), values, 0) / 100, 0.0)
    warnings = _reliability_warnings(result, kkt)
    out = Sensitivities(
        lap_time_s=float(result.lap_time_s), names=names, values=values,
        units={n: CarParams.units()[n] for n in names}, kinds={n: CarParams.kinds()[n] for n in names},
        dT_dp=dT, dT_per_percent_s=pct, per_interval=per, s_m=result.nlp.s.copy(),
        dJ_dp=shares_J[sel].sum(axis=1), regularisation=shares_R[sel].sum(axis=1), zero_reason=zero_reason,
        notes=_notes(structure, names), kkt=kkt, warnings=warnings, reliable=not warnings,
        track=result.track.name, car=result.car_name, timings=timings)
    out.cost_s = time.perf_counter() - t0
    return out


def _notes(structure: LapStructure, names) -> dict:
    """Parameters at a structural switch: the derivative is the one-sided one of this structure."""
    notes = {}
    if not structure.front_fx:
        for n in ("drive_split_f", "brake_split_f", "c_roll"):
            if n in names:
                notes[n] = (f"{n} = 0 and the front wheels carry no longitudinal force, so they have no "
                            "friction-ellipse constraint: this is the derivative without it; a positive value "
                            "adds that constraint (near the tyre's peak it binds at once), so the lap may lose "
                            "more than this says")
    return notes


def _zero_reasons(car: CarParams, names) -> dict:
    """Why a parameter's derivative is zero by construction: an infinite limit has no constraint."""
    reasons = {}
    inf = {"P_max": "P_max = inf: no power constraint",
           "F_drive_max": "F_drive_max = inf: no drive-force bound",
           "F_brake_max": "F_brake_max = inf: no brake-force bound",
           "delta_rate_max": "delta_rate_max = inf: no steering-rate constraint",
           "F_drive_rate_max": "F_drive_rate_max = inf: no drive-rate constraint",
           "F_brake_rate_max": "F_brake_rate_max = inf: no brake-rate constraint"}
    for n in names:
        if n in inf and not np.isfinite(getattr(car, n)):
            reasons[n] = inf[n]
    return reasons


def report_lines(sens: Sensitivities, top: int = 10, kinds=DEFAULT_KINDS) -> list[str]:
    """The ``top`` parameters of each of ``kinds`` (setup only by default) by ``|dT per +1 %|`` as
    text lines with units, kind by kind, the warnings first; a last line names the kinds left out."""
    lines = []
    if not sens.reliable:
        lines.append("WARNING: these sensitivities may be wrong:")
        lines.extend(f"  {w}" for w in sens.warnings)
    lines.append(f"lap-time sensitivities (lap {sens.lap_time_s:.3f} s; KKT residual {sens.kkt['stationarity']:.1e}):")
    lines.append(f"  {'parameter':20s} {'kind':11s} {'value':>12s} {'unit':8s} {'dT/dp (s/unit)':>15s} {'dT for +1 %':>12s}")
    for kind in kinds:
        for name in sens.ranked((kind,))[:top]:
            i = sens.index(name)
            lines.append(f"  {name:20s} {kind:11s} {sens.values[i]:12.5g} {sens.units[name]:8s} {sens.dT_dp[i]:15.4e} "
                         f"{sens.dT_per_percent_s[i]:+10.4f} s")
    hidden = [k for k in KINDS if k not in kinds]
    if hidden:
        lines.append(f"  ({', '.join(hidden)} parameters not shown: --kinds {','.join(KINDS)}; all are in "
                     f"sensitivities.csv)")
    zero = [n for n in sens.names if n in sens.zero_reason and sens.kinds[n] in kinds]
    if zero:
        lines.append("  0 by construction: " + "; ".join(sens.zero_reason[n] for n in zero))
    return lines


def write_sensitivity_files(sens: Sensitivities, result, folder, plots: bool = True,
                            map_parameter: str | None = None, kinds=DEFAULT_KINDS) -> dict:
    """Write ``sensitivities.json``, ``sensitivities.csv`` (every parameter) and (``plots``) the
    three sensitivity plots of the parameters of ``kinds`` into the existing ``folder``. Returns
    the paths by name."""
    from pathlib import Path

    from mphub_sym.atomic import atomic_write_text
    out = Path(folder)
    paths = {"sensitivities.json": atomic_write_text(out / "sensitivities.json", sens.to_json()),
             "sensitivities.csv": atomic_write_text(out / "sensitivities.csv", sens.to_csv())}
    if plots:
        from .sensitivity_plots import plot_sensitivities
        paths.update(plot_sensitivities(sens, result, out, map_parameter, kinds=kinds))
    return paths


def write_outputs_with_sensitivities(result, out_dir, plots: bool = True, extra_summary: dict | None = None,
                                     map_parameter: str | None = None, telemetry_hz: float | None = None,
                                     kinds=DEFAULT_KINDS):
    """:func:`ocp.output.lap_files.write_outputs` plus the sensitivity files, published as one set (the
    same staging folder and rename). Returns ``(paths, sensitivities)``; the sensitivities are
    None (and not written) when the result carries no multipliers. The summary gains
    ``sensitivities_reliable`` and the KKT measures."""
    from ..output.lap_files import write_outputs
    sens = sensitivities(result) if result.nlp.lam_g is not None else None
    extra = dict(extra_summary or {})
    if sens is not None:
        extra["sensitivities"] = {"reliable": sens.reliable, "warnings": sens.warnings, "kkt": sens.kkt,
                                  "cost_s": sens.cost_s}
    files = (lambda folder: write_sensitivity_files(sens, result, folder, plots, map_parameter, kinds)) if sens else None
    return (write_outputs(result, out_dir, plots=plots, extra_summary=extra, extra_files=files,
                          telemetry_hz=telemetry_hz), sens)
