"""The NLP's derivatives assembled from one collocation interval's.

Interval ``k``'s objective and constraints depend only on its local variables ``v_k``: its own
node state, interior collocation states, control and load-transfer accelerations, and the next
node's state and control (about 25 numbers). Their gradient, Jacobian and Lagrangian Hessian are
small SX Functions of ``v_k`` (a few thousand instructions); the NLP's gradient, constraint
Jacobian and upper-triangular Hessian of the Lagrangian are assembled from them by constant
sparse gather and scatter matrices. CasADi therefore never differentiates through the ``map`` over
intervals (whose forward and reverse sweeps generated tens of MB of C per grid size), and the
compiled code is the same for every grid and every track.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["IntervalFunctions", "interval_functions", "NLPAssembly", "assemble", "jacobian_entries",
           "hessian_entries"]


@dataclass(frozen=True)
class IntervalFunctions:
    """One interval's value and derivative Functions of ``(v, q)``.

    ``value(v, q) -> (obj, g, dt)``; ``grad(v, q) -> (obj, grad_obj)``; ``jac(v, q) -> (g, jac_nz)``
    with the nonzeros of ``dg/dv`` in the order of ``jac_sp`` (IPOPT asks for the gradient and the
    Jacobian separately, so neither computes the other); ``hess(v, q, lam_f, lam_g) -> hess_nz``,
    the nonzeros of the Lagrangian's Hessian ``d2(lam_f obj + lam_g' g)/dv2`` (both triangles) in
    the order of ``hess_sp``.
    """

    value: ca.Function
    grad: ca.Function
    jac: ca.Function
    hess: ca.Function
    jac_sp: ca.Sparsity
    hess_sp: ca.Sparsity

    def functions(self) -> list[ca.Function]:
        return [self.value, self.grad, self.jac, self.hess]

    def replaced(self, functions: list[ca.Function]) -> "IntervalFunctions":
        """The same with ``value``, ``grad``, ``jac``, ``hess`` replaced (e.g. by compiled externals)."""
        return IntervalFunctions(*functions, self.jac_sp, self.hess_sp)


def interval_functions(value: ca.Function) -> IntervalFunctions:
    """Gradient, Jacobian and Lagrangian-Hessian Functions of an SX interval Function
    ``value(v, q) -> (obj, g, dt)`` (exact AD, common subexpressions eliminated)."""
    if not value.is_a("SXFunction"):
        raise TypeError("the interval Function must be an SX Function")
    v = ca.SX.sym("v", value.sparsity_in(0))
    q = ca.SX.sym("q", value.sparsity_in(1))
    obj, g, _ = value(v, q)
    J = ca.jacobian(g, v)
    grad = ca.Function("lap_interval_grad", [v, q], [obj, ca.gradient(obj, v)], ["v", "q"], ["obj", "grad_obj"],
                       {"cse": True})
    jac = ca.Function("lap_interval_jac", [v, q], [g, ca.vertcat(*J.nonzeros())], ["v", "q"], ["g", "jac_nz"],
                      {"cse": True})
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", g.shape[0])
    H, _ = ca.hessian(lam_f * obj + ca.dot(lam_g, g), v)
    hess = ca.Function("lap_interval_hess", [v, q, lam_f, lam_g], [ca.vertcat(*H.nonzeros())],
                       ["v", "q", "lam_f", "lam_g"], ["hess_nz"], {"cse": True})
    return IntervalFunctions(value, grad, jac, hess, J.sparsity(), H.sparsity())


def jacobian_entries(funs: IntervalFunctions, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global ``(rows, cols)`` of every interval's constraint-Jacobian nonzeros, interval by
    interval in the order of ``jac_sp`` (the order of ``jac``'s mapped output, column-major):
    row ``r`` of interval ``k`` is global row ``k ng1 + r``, column ``c`` its variable ``index[c, k]``."""
    N = index.shape[1]
    ng1 = funs.value.size1_out(1)
    jr, jc = (np.asarray(t, dtype=np.int64) for t in funs.jac_sp.get_triplet())
    ks = np.repeat(np.arange(N), jr.size)
    return np.tile(jr, N) + ng1 * ks, index[np.tile(jc, N), ks]


def hessian_entries(funs: IntervalFunctions, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global ``(rows, cols)`` of every interval's Lagrangian-Hessian nonzeros (both triangles),
    interval by interval in the order of ``hess_sp``."""
    N = index.shape[1]
    hr, hc = (np.asarray(t, dtype=np.int64) for t in funs.hess_sp.get_triplet())
    ks = np.repeat(np.arange(N), hr.size)
    return index[np.tile(hr, N), ks], index[np.tile(hc, N), ks]


def _scatter(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int],
             entries: np.ndarray, n_local: int) -> tuple[ca.Sparsity, ca.DM]:
    """Global sparsity of the entries ``(rows[e], cols[e])`` and the 0/1 matrix ``A`` that maps
    the local nonzeros onto it: global nonzero ``j`` is the sum of the local nonzeros
    ``entries[e]`` of all ``e`` that land on it (``n_local`` columns)."""
    sp, nz = ca.Sparsity.triplet(shape[0], shape[1], rows.tolist(), cols.tolist(), True)
    A = ca.DM(ca.Sparsity.triplet(sp.nnz(), n_local, list(nz), entries.tolist()), 1.0)
    return sp, A


@dataclass
class NLPAssembly:
    """The NLP (``nlp`` for ``nlpsol``) and the ``grad_f``, ``jac_g`` and ``hess_lag`` options."""

    nlp: dict
    grad_f: ca.Function
    jac_g: ca.Function
    hess_lag: ca.Function
    dt: ca.Function
    g: ca.Function

    def options(self) -> dict:
        return {"grad_f": self.grad_f, "jac_g": self.jac_g, "hess_lag": self.hess_lag}


def assemble(funs: IntervalFunctions, index: np.ndarray, n_w: int, q_of, n_p: int) -> NLPAssembly:
    """Assemble the NLP over ``N`` intervals.

    Parameters
    ----------
    funs : the interval Functions.
    index : (nv, N) integer array, ``index[i, k]`` the position in the NLP's variable vector of
        interval ``k``'s local variable ``i``. Within an interval the positions are distinct.
    n_w : number of NLP variables. n_p : number of NLP parameters.
    q_of : callable ``q_of(par) -> Q`` giving the (nq, N) interval parameters from the NLP
        parameter vector (an MX).
    """
    nv, N = index.shape
    if nv != funs.value.size1_in(0):
        raise ValueError(f"index has {nv} rows, the interval has {funs.value.size1_in(0)} variables")
    repeated = [k for k in range(N) if np.unique(index[:, k]).size != nv]
    if repeated:
        raise ValueError(f"interval {repeated[0]} refers to one NLP variable twice (a lap needs at least "
                         "two intervals); the Hessian assembly needs distinct positions per interval")
    w = ca.MX.sym("w", n_w)
    par = ca.MX.sym("p", n_p)
    lam_f = ca.MX.sym("lam_f")
    ng1 = funs.value.size1_out(1)
    lam_g = ca.MX.sym("lam_g", ng1 * N)
    V = ca.reshape(w[index.ravel(order="F").tolist()], nv, N)
    Q = q_of(par)

    obj, G, DT = funs.value.map(N)(V, Q)
    f = ca.sum2(obj)
    g = ca.vec(G)

    # gradient: each interval's gradient scattered (and summed) onto the global variables
    flat = index.ravel(order="F")
    A_grad = ca.DM(ca.Sparsity.triplet(n_w, nv * N, flat.tolist(), list(range(nv * N))), 1.0)
    obj_j, GO = funs.grad.map(N)(V, Q)
    grad = ca.densify(ca.mtimes(A_grad, ca.vec(GO)))

    # Jacobian: row r of interval k is global row k ng1 + r; column c its variable index[c, k]
    rows, cols = jacobian_entries(funs, index)
    J_sp, A_jac = _scatter(rows, cols, (ng1 * N, n_w), np.arange(rows.size), rows.size)
    G_j, JNZ = funs.jac.map(N)(V, Q)
    J = ca.MX(J_sp, ca.mtimes(A_jac, ca.vec(JNZ)))

    # Hessian: both triangles of every interval's Hessian, kept where the global row <= column
    # (an interval's positions are distinct, so each symmetric pair is kept once per interval)
    rows, cols = hessian_entries(funs, index)
    keep = np.flatnonzero(rows <= cols)
    H_sp, A_hess = _scatter(rows[keep], cols[keep], (n_w, n_w), keep, rows.size)
    HNZ = funs.hess.map(N)(V, Q, ca.repmat(lam_f, 1, N), ca.reshape(lam_g, ng1, N))
    H = ca.MX(H_sp, ca.mtimes(A_hess, ca.vec(HNZ)))

    nlp = {"x": w, "p": par, "f": f, "g": g}
    return NLPAssembly(
        nlp=nlp,
        grad_f=ca.Function("lap_grad_f", [w, par], [ca.sum2(obj_j), grad], ["x", "p"], ["f", "grad_f_x"]),
        jac_g=ca.Function("lap_jac_g", [w, par], [ca.vec(G_j), J], ["x", "p"], ["g", "jac_g_x"]),
        hess_lag=ca.Function("lap_hess_lag", [w, par, lam_f, lam_g], [H],
                             ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        dt=ca.Function("lap_dt", [w, par], [ca.vec(DT)]),
        g=ca.Function("lap_g", [w, par], [g]))
