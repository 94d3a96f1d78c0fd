"""One NLP over several tracks' laps that share the free setup parameters.

Each track's part is its own one-track setup NLP (:class:`~ocp.studies.optimize.SetupCollocation`
built for that track: its lap variables, constraints, bounds and parameters, its interval
Functions compiled and assembled as a lap's are), the free variables ``y`` appended to it. The
joint NLP holds every track's lap variables side by side and one ``y`` shared by all,
``[w_1, ..., w_T, y]``; its objective is ``sum_i c_i f_i(w_i, y)`` (``c_i`` the tracks' weights,
``f_i`` a lap's objective), its constraints every track's ``g_i(w_i, y)`` stacked. Its gradient,
constraint Jacobian and Lagrangian Hessian are the tracks' own, moved onto the joint vector by
constant selection matrices, so the only rows and columns that couple two tracks are those of ``y``.
"""
from __future__ import annotations

import time
from dataclasses import replace

import casadi as ca
import numpy as np

__all__ = ["joint_nlp", "solve_tracks"]


def _selection(offset: int, n: int, n_w: int, nf: int) -> ca.DM:
    """The 0/1 matrix that picks a track's ``[w_i, y]`` (``n + nf``) out of the joint vector
    (``n_w``): ``w_i`` at ``offset``, ``y`` at the end."""
    cols = list(range(offset, offset + n)) + list(range(n_w - nf, n_w))
    return ca.DM(ca.Sparsity.triplet(n + nf, n_w, list(range(n + nf)), cols), 1.0)


def joint_nlp(parts: list[dict], weights, nf: int) -> dict:
    """The joint NLP of the tracks' built setup NLPs ``parts`` (each as
    :meth:`~ocp.solver.transcription.RadauCollocation.build` returns it, its last ``nf``
    variables the free ones), weighted by ``weights``.

    Returns the keys that :meth:`~ocp.solver.transcription.RadauCollocation.run_ipopt` takes
    (``nlp``, ``derivatives``, ``dt_fun`` (every interval's time times its track's weight, so their
    sum is the weighted sum of lap times), ``g_fun``, ``p``, ``lbx``, ``ubx``, ``lbg``, ``ubg``,
    ``build_s``) and ``offsets`` (where each track's lap variables start).
    """
    t0 = time.perf_counter()
    c = [float(x) for x in weights]
    sizes = [part["lbx"].size - nf for part in parts]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
    n_w = int(sum(sizes)) + nf
    n_p = [part["p"].size for part in parts]
    n_g = [part["lbg"].size for part in parts]
    w, par, lam_f = ca.MX.sym("w", n_w), ca.MX.sym("p", sum(n_p)), ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", sum(n_g))
    f = f_g = 0
    grad = ca.MX(n_w, 1)
    H = ca.MX(n_w, n_w)
    g, g_j, J, dt = [], [], [], []
    p_at, g_at = np.cumsum([0] + n_p), np.cumsum([0] + n_g)
    for i, (part, ci, off, n) in enumerate(zip(parts, c, offsets, sizes)):
        S = _selection(int(off), n, n_w, nf)
        wi, pi = ca.mtimes(S, w), par[int(p_at[i]):int(p_at[i + 1])]
        value = ca.Function("lap_value", [part["nlp"]["x"], part["nlp"]["p"]], [part["nlp"]["f"], part["nlp"]["g"]])
        fi, gi = value(wi, pi)
        f, g = f + ci * fi, g + [gi]
        d = part["derivatives"]
        fj, gradi = d["grad_f"](wi, pi)
        f_g, grad = f_g + ci * fj, grad + ci * ca.mtimes(S.T, gradi)
        gj, Ji = d["jac_g"](wi, pi)
        g_j, J = g_j + [gj], J + [ca.mtimes(Ji, S)]
        Hi = d["hess_lag"](wi, pi, ci * lam_f, lam_g[int(g_at[i]):int(g_at[i + 1])])
        H = H + ca.mtimes(S.T, ca.mtimes(Hi, S))      # the order of the variables is kept: upper stays upper
        dt.append(ci * part["dt_fun"](wi, pi))
    g, g_j, J = ca.vertcat(*g), ca.vertcat(*g_j), ca.vertcat(*J)
    derivatives = {
        "grad_f": ca.Function("tracks_grad_f", [w, par], [f_g, grad], ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("tracks_jac_g", [w, par], [g_j, J], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function("tracks_hess_lag", [w, par, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"],
                                ["triu_hess_gamma_x_x"])}
    cat = lambda key: np.concatenate([part[key] for part in parts])
    nodes = lambda key: np.concatenate([part[key][:-nf] for part in parts] + [parts[0][key][-nf:]])
    return {"nlp": {"x": w, "p": par, "f": f, "g": g}, "derivatives": derivatives,
            "dt_fun": ca.Function("tracks_dt", [w, par], [ca.vertcat(*dt)]),
            "g_fun": ca.Function("tracks_g", [w, par], [g]), "p": cat("p"), "lbx": nodes("lbx"),
            "ubx": nodes("ubx"), "lbg": cat("lbg"), "ubg": cat("ubg"), "offsets": offsets,
            "build_s": sum(part["build_s"] for part in parts) + time.perf_counter() - t0}


def _joint_start(starts: list, weights, nf: int) -> tuple[np.ndarray, dict]:
    """The joint start from the tracks' own ``(w0, duals)``: the lap variables side by side, the
    shared ``y`` of the first; the multipliers (when every track has them) times the track's
    weight, since the weighted objective's Lagrangian is ``sum_i c_i (f_i + lam_i' g_i)``."""
    w0 = np.concatenate([w[:-nf] for w, _ in starts] + [starts[0][0][-nf:]])
    if not all(duals for _, duals in starts):
        return w0, {}
    lam_x = [c * d["lam_x0"] for c, (_, d) in zip(weights, starts)]
    return w0, {"lam_x0": np.concatenate([lx[:-nf] for lx in lam_x] + [sum(lx[-nf:] for lx in lam_x)]),
                "lam_g0": np.concatenate([c * d["lam_g0"] for c, (_, d) in zip(weights, starts)])}


def solve_tracks(method, problems: list, weights, warm_starts: list, progress=None, should_stop=None):
    """Solve the joint NLP of ``problems`` (one :class:`~ocp.solver.problem.LapProblem` per track)
    under ``method`` (a :class:`~ocp.studies.optimize.SetupCollocation`), each track warm-started
    from its ``warm_starts`` entry.

    One track is its own NLP (a weight does not move its optimum). Returns ``(solutions, run)``:
    per track an :class:`~ocp.solver.transcription.NLPSolution` whose ``w`` ends with the shared
    free variables (its multipliers divided by the track's weight, those of ``y`` zero: a plain
    lap's), and the :class:`~ocp.solver.transcription.IpoptRun`.
    """
    nf = len(method.free)
    weights = np.ones(1) if len(problems) == 1 else np.asarray(weights, dtype=float)
    parts = [method.build(p, progress) for p in problems]
    starts = [method.start_point(p, part, ws) for p, part, ws in zip(problems, parts, warm_starts)]
    if len(parts) == 1:
        joint, (w0, duals) = {**parts[0], "offsets": np.zeros(1, dtype=int)}, starts[0]
    else:
        joint = joint_nlp(parts, weights, nf)
        w0, duals = _joint_start(starts, weights, nf)
    if progress is not None:
        progress({"stage": f"built the joint NLP: {len(parts)} track{'s' * (len(parts) > 1)}, {joint['lbx'].size} "
                           f"variables, {joint['lbg'].size} constraints ({joint['build_s']:.2f} s)"})
    run = method.run_ipopt(joint, w0, duals, True, progress, should_stop)
    g_at = np.cumsum([0] + [part["lbg"].size for part in parts])
    solutions = []
    for i, (problem, part, c, off) in enumerate(zip(problems, parts, weights, joint["offsets"])):
        n = part["lbx"].size - nf
        w_i = np.concatenate([run.w[off:off + n], run.w[-nf:]])
        sol = method.unpack(problem, part, w_i, run.status, run.success, run.iterations, run.solve_s, run.build_s)
        lam_x = None if run.lam_x is None else np.concatenate([run.lam_x[off:off + n] / c, np.zeros(nf)])
        lam_g = None if run.lam_g is None else run.lam_g[g_at[i]:g_at[i + 1]] / c
        solutions.append(replace(sol, lam_x=lam_x, lam_g=lam_g, stopped=run.stopped))
    return solutions, run
