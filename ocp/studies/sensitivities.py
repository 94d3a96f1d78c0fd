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
from dataclasses import dataclass, field
from functools import lru_cache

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


def _classify(value, lo, hi, lam):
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
    return dist, sigma, upper, eq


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

    Raises ``TypeError`` for another type than ``LapResult``, ``ValueError`` when the result carries no multipliers (a failed solve's best iterate
    that was not IPOPT's last one) or names an unknown parameter.
    """
    from ..solver.lap import LapResult
    if not isinstance(result, LapResult):
        raise TypeError(f"result must be a LapResult of ocp.solve_lap, got {type(result).__name__}")
    t0 = time.perf_counter()
    timings = {}
    sol = result.nlp
    names = tuple(CarParams.names()) if params is None else tuple(params)
    unknown = [n for n in names if n not in CarParams.names()]
    if unknown:
        raise ValueError(f"unknown car parameter(s) {', '.join(unknown)}; the car has {', '.join(CarParams.names())}")
    if sol.lam_g is None or sol.lam_x is None or sol.par is None:
        raise ValueError("this result carries no multipliers (the best iterate of a failed solve): "
                         "sensitivities need IPOPT's final primal-dual point")
    car = result.car
    structure = LapStructure.of(car, result.load_transfer, bool(getattr(result, "slip_limit", True)))
    param_fun, reg_grad_fun, method, f_int, row_names = _sensitivity_functions(structure, sol.degree,
                                                                               tuple(sol.regularisation))
    N = sol.s.size
    live = sol.live
    if live is not None:
        funs, index = live["funs"], live["index"]
    else:
        funs = assembly.interval_functions(f_int)
        index = method.local_index(result.load_transfer, N)
    w, lam_x, lam_g = sol.w, sol.lam_x, sol.lam_g
    lbx, ubx, lbg, ubg = (sol.bounds[k] for k in ("lbx", "ubx", "lbg", "ubg"))
    n_w = w.size
    V = w[index]
    Q = method.interval_parameters(sol.par, N)
    ng1 = lbg.size // N
    LAM = lam_g.reshape((ng1, N), order="F")
    timings["setup_s"] = time.perf_counter() - t0

    # --- the interval evaluations at the solution ------------------------------------------
    t1 = time.perf_counter()
    _, GO = funs.grad.map(N)(V, Q)
    G, JNZ = funs.jac.map(N)(V, Q)
    HNZ = funs.hess.map(N)(V, Q, np.ones((1, N)), LAM)
    GO, G, JNZ, HNZ = (np.array(a) for a in (GO, G, JNZ, HNZ))
    RG = np.array(reg_grad_fun.map(N)(V, Q))
    timings["evaluate_s"] = time.perf_counter() - t1

    # global vectors and sparse matrices (scaled variables)
    t1 = time.perf_counter()
    flat = index.ravel(order="F")
    grad_J = np.bincount(flat, weights=GO.ravel(order="F"), minlength=n_w)
    grad_R = np.bincount(flat, weights=RG.ravel(order="F"), minlength=n_w)
    g = G.ravel(order="F")
    J = sp.csr_matrix((JNZ.ravel(order="F"), assembly.jacobian_entries(funs, index)), shape=(ng1 * N, n_w))
    H = sp.csr_matrix((HNZ.ravel(order="F"), assembly.hessian_entries(funs, index)), shape=(n_w, n_w))

    # --- optimality measures -----------------------------------------------------------------
    stationarity = grad_J + J.T @ lam_g + lam_x
    kkt_res = float(np.abs(stationarity).max() / (1 + np.abs(grad_J).max()))
    viol = max(float(np.maximum(np.maximum(lbg - g, g - ubg), 0).max(initial=0)),
               float(np.maximum(np.maximum(lbx - w, w - ubx), 0).max(initial=0)))
    gd, g_sigma, g_upper, g_eq = _classify(g, lbg, ubg, lam_g)
    xd, x_sigma, x_upper, _ = _classify(w, lbx, ubx, lam_x)
    finite_or_0 = lambda a: np.where(np.isfinite(a), a, 0.0)
    comp = max(float(np.max(np.where(g_eq, 0, np.abs(lam_g) * finite_or_0(gd)), initial=0)),
               float(np.max(np.abs(lam_x) * finite_or_0(xd), initial=0)))
    weak_g = ~g_eq & (gd < WEAK_DISTANCE) & (np.abs(lam_g) < WEAK_MULTIPLIER)
    weak_x = np.isfinite(xd) & (xd < WEAK_DISTANCE) & (np.abs(lam_x) < WEAK_MULTIPLIER)

    # --- the adjoint of the regularisation: K y = [grad R; 0] --------------------------------
    # rows kept in K: equalities, inequalities and bounds with Sigma > 1 (active: their
    # -1/Sigma is small); the others condensed into the Hessian (Sigma <= 1)
    keep_g = g_eq | (g_sigma > 1)
    cond_g = ~keep_g & (g_sigma > 0)
    keep_x = x_sigma > 1
    cond_x = ~keep_x & (x_sigma > 0)
    Jc = J[np.flatnonzero(cond_g)]
    Hc = H + sp.diags(np.where(cond_x, x_sigma, 0.0)) + Jc.T @ sp.diags(g_sigma[cond_g]) @ Jc
    Jk = J[np.flatnonzero(keep_g)]
    kx = np.flatnonzero(keep_x)
    E = sp.csr_matrix((np.ones(kx.size), (np.arange(kx.size), kx)), shape=(kx.size, n_w))
    with np.errstate(divide="ignore"):
        Dg = np.where(g_eq[keep_g], 0.0, 1 / g_sigma[keep_g])
    A = sp.vstack([Jk, E]).tocsr()
    Dm = np.concatenate([Dg, 1 / x_sigma[kx]])
    K = sp.bmat([[Hc, A.T], [A, -sp.diags(Dm)]], format="csc")
    timings["assemble_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    rhs = np.concatenate([grad_R, np.zeros(A.shape[0])])
    try:
        lu = spla.splu(K, permc_spec="COLAMD", options={"SymmetricMode": False})
        y = lu.solve(rhs)
        scale = max(1.0, np.abs(rhs).max())
        kkt_solve_res = float(np.abs(K @ y - rhs).max() / scale)
        if kkt_solve_res > 1e-12:              # one step of iterative refinement where it helps
            y = y + lu.solve(rhs - K @ y)
            kkt_solve_res = float(np.abs(K @ y - rhs).max() / scale)
    except RuntimeError:                       # exactly singular: dependent active constraints
        y, kkt_solve_res = np.full(K.shape[0], np.nan), float("inf")
    if not np.all(np.isfinite(y)):
        y = np.zeros(K.shape[0])               # the regularisation part left out (warned below)
    timings["kkt_solve_s"] = time.perf_counter() - t1
    y_w = y[:n_w]
    y_lam = np.zeros(lam_g.size)
    y_lam[keep_g] = y[n_w:n_w + Jk.shape[0]]
    y_lam[cond_g] = g_sigma[cond_g] * (Jc @ y_w)
    y_bound = np.zeros(n_w)
    y_bound[kx] = y[n_w + Jk.shape[0]:]
    y_bound[cond_x] = x_sigma[cond_x] * y_w[cond_x]

    # --- parameter derivatives per interval ---------------------------------------------------
    t1 = time.perf_counter()
    YV = y_w[index]
    YL = y_lam.reshape((ng1, N), order="F")
    dL_dq, dphi_dq = (np.array(a) for a in param_fun.map(N)(V, Q, LAM, YV, YL))
    timings["param_jacobian_s"] = time.perf_counter() - t1
    d = method.degree
    npar = CarParams.size()
    all_names = CarParams.names()
    p_rows = slice(d + 1, d + 1 + npar)
    a_rows = slice(d + 1 + npar, d + 3 + npar)
    dalpha = np.zeros((2, npar))                         # peak slip angles' derivatives
    if structure.slip_limit:
        for axle, tyre in ((0, ("B_f", "C_f", "E_f")), (1, ("B_r", "C_r", "E_r"))):
            vals = [getattr(car, n) for n in tyre]
            for n, dv in zip(tyre, peak_slip_angle_derivatives(*vals)):
                dalpha[axle, all_names.index(n)] = dv
    shares_J = dL_dq[p_rows] + dalpha.T @ dL_dq[a_rows]          # (npar, N)
    interval_total = shares_J.sum(axis=1)
    shares_R = -(dphi_dq[p_rows] + dalpha.T @ dphi_dq[a_rows])
    # bound-type parameters: -lam_x db/dp (envelope), + y_bound db/dp (regularisation)
    bd = _bound_derivatives(method, result.load_transfer, N)
    LX = lam_x.reshape((-1, N), order="F")
    YB = y_bound.reshape((-1, N), order="F")
    UP = x_upper.reshape((-1, N), order="F")
    for name, (dlo, dhi) in bd.items():
        db = np.where(UP, dhi, dlo)
        i = all_names.index(name)
        shares_J[i] -= np.sum(LX * db, axis=0)
        shares_R[i] += np.sum(YB * db, axis=0)
    shares_T = shares_J - shares_R

    # the interval part of the envelope derivative from CasADi's own lam_p of the whole NLP
    # (reverse AD through the mapped NLP, not this assembly): an independent total
    lam_p_total = None
    if sol.lam_p is not None:
        lp = -np.asarray(sol.lam_p)
        lam_p_total = lp[d * N + 1:d * N + 1 + npar] + dalpha.T @ lp[d * N + 1 + npar:]

    sel = [all_names.index(n) for n in names]
    values = car.vector()[sel]
    dT = shares_T[sel].sum(axis=1)
    zero_reason = _zero_reasons(car, structure, names)
    for n, why in zero_reason.items():
        i = names.index(n)
        dT[i] = 0.0
    per = shares_T[sel].copy()
    for n in zero_reason:
        per[names.index(n)] = 0.0
    with np.errstate(invalid="ignore"):
        pct = np.where(np.isfinite(values), dT * np.where(np.isfinite(values), values, 0) / 100, 0.0)

    warnings = []
    if not result.success:
        warnings.append(f"the solve did not converge ({result.status}): the envelope theorem needs an optimum, "
                        "these derivatives may be wrong")
    if kkt_res > KKT_RESIDUAL_LIMIT:
        warnings.append(f"KKT stationarity residual {kkt_res:.1e} above {KKT_RESIDUAL_LIMIT:g}: not at an optimum")
    if viol > 1e-5:
        warnings.append(f"constraint violation {viol:.1e}: not at a feasible point")
    if not kkt_solve_res <= 1e-6:
        warnings.append(f"the KKT matrix is singular or ill-conditioned (solve residual {kkt_solve_res:.1e}): "
                        "the active constraints may be dependent (the multipliers not unique), and the "
                        "regularisation part is doubtful or left out")
    n_weak = int(weak_g.sum() + weak_x.sum())
    kinds = {}
    if n_weak:
        for i in np.flatnonzero(weak_g):
            kind = row_names[i % ng1].split(" (")[0]
            kinds[kind] = kinds.get(kind, 0) + 1
        for i in np.flatnonzero(weak_x):
            kinds["bound"] = kinds.get("bound", 0) + 1
    kkt = {"stationarity": kkt_res, "max_violation": viol, "complementarity": comp,
           "kkt_solve_residual": kkt_solve_res, "weakly_active": n_weak, "weakly_active_kinds": kinds,
           "active_inequalities": int((~g_eq & keep_g).sum()), "active_bounds": int(kx.size)}
    if lam_p_total is not None:
        kkt["interval_part_vs_casadi_lam_p"] = float(np.max(np.abs(interval_total - lam_p_total))
                                                     / max(1e-30, np.max(np.abs(lam_p_total))))
    reliable = not warnings
    out = Sensitivities(
        lap_time_s=float(result.lap_time_s), names=names, values=values,
        units={n: CarParams.units()[n] for n in names}, kinds={n: CarParams.kinds()[n] for n in names}, dT_dp=dT, dT_per_percent_s=pct, per_interval=per,
        s_m=sol.s.copy(), dJ_dp=shares_J[sel].sum(axis=1), regularisation=shares_R[sel].sum(axis=1),
        zero_reason=zero_reason, notes=_notes(structure, names), kkt=kkt, warnings=warnings, reliable=reliable, track=result.track.name,
        car=result.car_name, timings=timings)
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


def _zero_reasons(car: CarParams, structure: LapStructure, names) -> dict:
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
