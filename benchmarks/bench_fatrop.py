"""FATROP against IPOPT on the same lap: a stage-wise transcription of the lap NLP, solved in one process.

    python3 benchmarks/bench_fatrop.py --track rounded_rectangle --step 8
    python3 benchmarks/bench_fatrop.py --max-iter 300                 # berlin_2018, tum-racecar, 3 m
    python3 benchmarks/bench_fatrop.py --track rounded_rectangle --step 8 --warm
    python3 benchmarks/bench_fatrop.py --track rounded_rectangle --step 8 --stagewise-ipopt

The lap NLP of ``ocp.solve_lap`` (the interval Function of ``RadauCollocation``: the same model,
Radau IIA collocation, constraints, objective and regularisation) is rewritten in the form FATROP
needs, ``x_{k+1} = F(x_k, w_k)`` with every other row local to one stage:

- stage state ``x_k = [z_k (5), u_k (3), c_k (8)]``: the node's state, the interval's control as
  a state, and a copy ``c`` of ``[z_0, u_0]``;
- stage control ``w_k = [interior collocation state (5), end collocation state z_e (5), next
  control u_n (3), load-transfer accelerations (4)]``;
- dynamics (linear): ``z_{k+1} = z_e``, ``u_{k+1} = u_n``, ``c_{k+1} = c_k``;
- stage rows: the interval's collocation, load-transfer, ellipse, slip, lift, power and rate rows
  and its objective with ``v = [z_k, zc, u_k, a, z_e, u_n]``: the same numbers as the interval of
  the IPOPT NLP, whose next node is ``(z_e, u_n)``;
- simple bounds on the stage controls only (``z_e`` and ``u_n`` carry the next node's): the
  stage states are free, so no barrier term enters the Riccati recursion's state blocks (the
  same results as with the bounds on ``z_k``, ``u_k`` and ``du`` as a control, tried first);
- the closed lap: ``c_0 = [z_0, u_0]`` at stage 0 and ``[z_N, u_N] = c_N`` at the terminal stage.

Rows are ordered gap rows first in each stage (stage 0's copy rows after its gap rows) and given
to casadi's ``fatrop`` plugin with ``structure_detection: auto`` and the ``equality`` flags. The
plugin has no ``grad_f``/``jac_g``/``hess_lag`` options: it differentiates the NLP itself (here a
``map`` of the SX stage Function, evaluated in CasADi's virtual machine), evaluates the whole
NLP's Jacobian and Hessian every iteration and copies their stage blocks. The report splits
FATROP's time into its linear algebra (``compute_sd_time``, the Riccati recursions) and the
evaluations, so that its time per iteration can be compared with IPOPT's on the project's path
(compiled interval functions, MUMPS), solved first in the same process. Results:
docs/lap-time.md, "The lap in seconds", FATROP.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import casadi as ca
import numpy as np


def stage_function(method, structure) -> ca.Function:
    """``stage(x, w, q) -> (obj, F, g, dt)``: one stage's objective, dynamics ``F`` (the next stage
    state), path rows (the interval's, in its order) and time, from the interval Function of
    ``method`` (a ``RadauCollocation``): ``x = [z, u, c]``, ``w = [zc, z_e, u_n, a]``."""
    d = method.degree
    f_int = method.interval_function(structure)[0]
    na = f_int.size1_in(0) - (5 * d + 11)  # v = [zk, zc, uk, a, zn, un]
    x = ca.SX.sym("x", 16)
    w = ca.SX.sym("w", 5 * d + 3 + na)
    q = ca.SX.sym("q", f_int.size1_in(1))
    z, u, c = x[0:5], x[5:8], x[8:16]
    zc, ze = w[0:5 * (d - 1)], w[5 * (d - 1):5 * d]
    un, a = w[5 * d:5 * d + 3], w[5 * d + 3:]
    obj, g, dt = f_int(ca.vertcat(z, zc, u, a, ze, un), q)
    return ca.Function("lap_stage", [x, w, q], [obj, ca.vertcat(ze, un, c), g, dt],
                       ["x", "w", "q"], ["obj", "F", "g", "dt"], {"cse": True})


def stagewise_nlp(method, problem) -> dict:
    """The stage-wise NLP of ``problem`` for ``method`` (a ``RadauCollocation``): ``nlp``, bounds,
    the ``equality`` flags, the first guess (``ocp.solve_lap``'s), ``pack`` (an IPOPT variable
    vector to a stage-wise one) and ``lap_time`` (the lap of a stage-wise vector, s)."""
    d = method.degree
    base = method.build(problem)
    N, nw = base["N"], base["nw"]
    _, lbg1, ubg1, _ = method.interval_function(problem.structure)
    stage = stage_function(method, problem.structure)
    nx, nu = 16, stage.size1_in(1)
    V = ca.MX.sym("V", (nx + nu) * N + nx)
    P = ca.MX.sym("p", base["p"].size)
    XW = ca.reshape(V[:(nx + nu) * N], nx + nu, N)
    X = ca.horzcat(XW[:nx, :], V[(nx + nu) * N:])
    W = XW[nx:, :]
    O, F, G, DT = stage.map(N)(X[:, :N], W, method.interval_parameters(P, N))
    gap = X[:, 1:] - F
    g = ca.vertcat(gap[:, 0], X[8:16, 0] - X[0:8, 0], G[:, 0],
                   ca.vec(ca.vertcat(gap[:, 1:], G[:, 1:])), X[0:8, N] - X[8:16, N])
    zeros = np.zeros(nx)
    lbg = np.concatenate([zeros, np.zeros(8), lbg1] + [zeros, lbg1] * (N - 1) + [np.zeros(8)])
    ubg = np.concatenate([zeros, np.zeros(8), ubg1] + [zeros, ubg1] * (N - 1) + [np.zeros(8)])

    lbw = base["lbx"].reshape(nw, N, order="F")
    ubw = base["ubx"].reshape(nw, N, order="F")
    free = lambda n: np.full((n, N), np.inf)  # noqa: E731

    def stage_bounds(b, sign):
        # every simple bound on a stage control: the end state z_e and the next control u_n carry
        # the next node's bounds; the stage states (z_k = z_e and u_k = u_n of the stage before,
        # the copy) are free
        nxt = np.roll(b, -1, 1)
        return np.vstack([sign * free(16), b[5:5 * d], nxt[0:5], nxt[5 * d:5 * d + 3], b[5 * d + 3:]])

    lbx = np.concatenate([stage_bounds(lbw, -1).ravel(order="F"), -np.inf * np.ones(16)])
    ubx = np.concatenate([stage_bounds(ubw, 1).ravel(order="F"), np.inf * np.ones(16)])

    def pack(w):
        Wm = w.reshape(nw, N, order="F")
        Z, U, ZC, A = Wm[0:5], Wm[5 * d:5 * d + 3], Wm[5:5 * d], Wm[5 * d + 3:]
        first = np.concatenate([Z[:, 0], U[:, 0]])
        Xk = np.vstack([Z, U, np.tile(first[:, None], (1, N))])
        Wk = np.vstack([ZC, np.roll(Z, -1, 1), np.roll(U, -1, 1), A])
        return np.clip(np.concatenate([np.vstack([Xk, Wk]).ravel(order="F"), first, first]), lbx, ubx)

    lap = ca.Function("lap_time", [V, P], [ca.sum2(DT)])
    return {"nlp": {"x": V, "p": P, "f": ca.sum2(O), "g": g}, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg,
            "equality": (lbg == ubg).tolist(), "x0": pack(method.initial_guess(problem, base)), "p": base["p"],
            "pack": pack, "lap_time": lambda v: float(lap(v, base["p"]))}


def solve_fatrop(sw: dict, x0, max_iter: int, tol: float, fatrop_options: dict | None = None,
                 jit: bool = False) -> dict:
    """FATROP on the stage-wise NLP: status, iterations, times (s) and the lap. ``jit`` compiles
    the plugin's NLP Functions (gradient, Jacobian, Hessian: C generated for this grid) at
    ``-O1`` instead of evaluating them in the virtual machine."""
    opts = {"structure_detection": "auto", "equality": sw["equality"], "print_time": False,
            "fatrop": {"tol": tol, "max_iter": max_iter, "print_level": 0, **(fatrop_options or {})}}
    if jit:
        opts.update({"jit": True, "compiler": "shell", "jit_cleanup": False,  # the folder goes as a whole
                     "jit_options": {"flags": ["-O1"], "compiler": "cc"}})
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="mphub-fatrop-") as tmp:
        os.chdir(tmp)  # the plugin writes nlp_hess_l.casadi into the working folder
        try:
            t0 = time.perf_counter()
            solver = ca.nlpsol("lap_fatrop", "fatrop", sw["nlp"], opts)
            build = time.perf_counter() - t0
            t0 = time.perf_counter()
            sol = solver(x0=x0, p=sw["p"], lbx=sw["lbx"], ubx=sw["ubx"], lbg=sw["lbg"], ubg=sw["ubg"])
            solve = time.perf_counter() - t0
        finally:
            os.chdir(cwd)
    st = solver.stats()
    fs = st["fatrop"]
    it = int(st["iter_count"])
    evals = sum(fs[k] for k in ("eval_hess_time", "eval_jac_time", "eval_grad_time", "eval_obj_time",
                                "eval_cv_time"))
    return {"solver": "fatrop", "status": str(st["return_status"]), "success": bool(st["success"]),
            "iterations": it, "build_s": build, "solve_s": solve, "s_per_iteration": solve / max(it, 1),
            "linear_algebra_s": fs["compute_sd_time"], "linear_algebra_s_per_iteration": fs["compute_sd_time"] / max(it, 1),
            "evaluations_s": evals, "lap_time_s": sw["lap_time"](np.array(sol["x"]).ravel()),
            "stages": int(st["N"]), "nx": sorted(set(st["nx"])), "nu": sorted(set(st["nu"])),
            "ng": sorted(set(st["ng"]))}


def solve_stagewise_ipopt(sw: dict, x0, tol: float) -> dict:
    """IPOPT (monotone barrier, FATROP's strategy) on the same stage-wise NLP, CasADi's own
    derivatives: whether the NLP or FATROP's algorithm sets the iteration count."""
    solver = ca.nlpsol("lap_stagewise", "ipopt", sw["nlp"],
                       {"ipopt.tol": tol, "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                        "ipopt.mu_strategy": "monotone"})
    t0 = time.perf_counter()
    sol = solver(x0=x0, p=sw["p"], lbx=sw["lbx"], ubx=sw["ubx"], lbg=sw["lbg"], ubg=sw["ubg"])
    solve = time.perf_counter() - t0
    st = solver.stats()
    return {"solver": "ipopt (stage-wise NLP, monotone)", "status": str(st["return_status"]),
            "success": bool(st["success"]), "iterations": int(st["iter_count"]), "solve_s": solve,
            "lap_time_s": sw["lap_time"](np.array(sol["x"]).ravel())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default="berlin_2018")
    ap.add_argument("--car", default="tum-racecar")
    ap.add_argument("--step", type=float, default=3.0)
    ap.add_argument("--max-iter", type=int, default=1000, help="FATROP's iteration limit")
    ap.add_argument("--tol", type=float, default=1e-6, help="FATROP's tolerance (IPOPT's is 1e-6)")
    ap.add_argument("--warm", action="store_true", help="start FATROP at IPOPT's optimum (mu_init 1e-6)")
    ap.add_argument("--jit", action="store_true", help="compile FATROP's NLP Functions (C for this grid)")
    ap.add_argument("--stagewise-ipopt", action="store_true",
                    help="also solve the stage-wise NLP with IPOPT (monotone barrier)")
    args = ap.parse_args()

    import ocp
    from mphub_sym.params import car_by_name
    from ocp.solver.problem import LapProblem
    from ocp.solver.transcription import RadauCollocation
    problem = LapProblem(ocp.load_track(args.track), car_by_name(args.car))
    method = RadauCollocation(step_m=args.step)
    ref = method.solve(problem)
    print(json.dumps({"solver": "ipopt (ocp.solve_lap's NLP, compiled)", "status": ref.status,
                      "iterations": ref.iterations, "solve_s": ref.solve_s,
                      "s_per_iteration": ref.solve_s / max(ref.iterations, 1), "lap_time_s": ref.objective,
                      "n_intervals": int(ref.s.size)}), flush=True)
    sw = stagewise_nlp(method, problem)
    x0, extra = sw["x0"], {}
    if args.warm:
        x0 = sw["pack"](ref.w)
        extra = {"mu_init": 1e-6, "bound_push": 1e-6, "bound_frac": 1e-6}
    out = solve_fatrop(sw, x0, args.max_iter, args.tol, extra, jit=args.jit)
    out["lap_relative_to_ipopt"] = out["lap_time_s"] / ref.objective - 1
    out["warm"] = bool(args.warm)
    out["jit"] = bool(args.jit)
    print(json.dumps(out), flush=True)
    if args.stagewise_ipopt:
        out = solve_stagewise_ipopt(sw, sw["x0"], 1e-6)
        out["lap_relative_to_ipopt"] = out["lap_time_s"] / ref.objective - 1
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
