"""Direct collocation (Radau IIA) of a :class:`~ocp.solver.problem.LapProblem` and its IPOPT solve.

The NLP is built from one interval's equations, an SX Function of that interval's local
variables, ``map``-ped over all intervals; its gradient, Jacobian and Lagrangian Hessian are the
interval's, assembled by :mod:`ocp.solver.assembly` and (by default) compiled once per model structure
by :mod:`ocp.solver.compiled`, whatever the grid. The track curvature, the step and the car parameters
are NLP parameters. Variables are scaled to order one. Controls are piecewise constant per
interval; with the exact load transfer the accelerations that set the wheel loads are algebraic
variables at each collocation point.
"""
from __future__ import annotations

import contextlib
import ctypes
import io
import re
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from mphub_sym.aero import car_drag

from mphub_sym.params import CarParams, ParamView

from .problem import CONTROL_NAMES, LIFT_MARGIN, STATE_NAMES, LapProblem, LapStructure, ellipse_share, lap_model
from . import assembly, compiled
from ..formats.track import periodic_interp

__all__ = ["RadauCollocation", "NLPSolution", "IpoptRun", "collocation_matrices", "ipopt_refusal", "STATE_SCALES", "CONTROL_SCALES",
           "ACCEL_SCALES"]

_WHEELS = ("FL", "FR", "RL", "RR")
STATE_SCALES = np.array([50.0, 2.0, 1.0, 5.0, 0.2])
"""Scale (SI per unit) of ``[vx, vy, r, n, xi]``: m/s, m/s, rad/s, m, rad."""
CONTROL_SCALES = np.array([0.2, 11772.0, 11772.0])
"""Scale of ``[delta, F_drive, F_brake]``: rad, N, N. The forces' scale is tum-racecar's weight
(1200 kg x 9.81 m/s^2, the scale it had when the scales were derived from the car). The control
regularisation acts on the scaled changes, so these also set its weights in SI units; IPOPT's path
is sensitive to them (Catalunya with tum-racecar: 45 iterations at 11,772 N, 436 at 12,000 N, the
same lap)."""
ACCEL_SCALES = np.array([9.81, 9.81])
"""Scale of the load-transfer accelerations ``[ax, ay]`` (m/s^2)."""


MAX_DEGREE = 9
"""The highest Radau degree CasADi's ``collocation_points`` gives."""


def collocation_matrices(degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radau IIA points ``tau`` (with 0 first), derivative matrix ``C`` and quadrature ``B``.

    ``C[r, j]`` is the derivative at ``tau_j`` of the Lagrange polynomial of point ``r`` (through
    all ``d + 1`` points), so ``sum_r C[r, j] z_r = h dz/ds(tau_j)``. ``B[j]`` (``B[0] = 0``) are
    Radau IIA's quadrature weights over the unit interval, the integrals of the Lagrange
    polynomials through the ``d`` collocation points alone (exact to degree ``2 d - 2``). For
    ``d >= 2`` the polynomials through all ``d + 1`` points integrate to the same weights (and 0,
    to round-off, for ``tau_0``: the quadrature is exact to a degree ``>= d``), and those, to the
    bit the transcription's constants since the start, are used; for ``d = 1`` (backward Euler)
    they are 1/2 and 1/2, and the time quadrature, which sums over the collocation points only,
    counted half of each interval, so there the one weight is 1.
    """
    tau = np.array([0.0] + ca.collocation_points(degree, "radau"))
    d = degree
    C = np.zeros((d + 1, d + 1))
    B = np.zeros(d + 1)
    for r in range(d + 1):
        poly = _lagrange(tau, r)
        dpoly = np.polyder(poly)
        for j in range(d + 1):
            C[r, j] = dpoly(tau[j])
        ipoly = np.polyint(poly)
        B[r] = ipoly(1.0) - ipoly(0.0)
    if d == 1:
        B[1] = 1.0
    B[0] = 0.0
    return tau, C, B


def _lagrange(points: np.ndarray, r: int) -> np.poly1d:
    """The Lagrange polynomial of ``points[r]``: 1 there, 0 at the other points."""
    coeff = np.array([1.0])
    for m, t in enumerate(points):
        if m != r:
            coeff = np.convolve(coeff, [1.0, -t]) / (points[r] - t)
    return np.poly1d(coeff)


def ipopt_refusal(options) -> str | None:
    """Why IPOPT (through CasADi's ``nlpsol``) would refuse the extra ``options`` of a lap solve
    (keys such as ``"ipopt.tol"`` or CasADi's own ``"print_time"``), in its own words, or None.

    Each option is tried alone on a one-variable problem (a few ms; IPOPT's own options are also
    solved with, since some fail only then), IPOPT's printed complaint captured, so that the
    message names the option at fault."""
    if not isinstance(options, dict) or not all(isinstance(k, str) for k in options):
        return f"a dict of option names to values, got {options!r}"
    for key, value in options.items():
        if isinstance(value, (float, np.floating)) and not np.isfinite(value):
            return f"{key} = {value!r}: not a finite number (IPOPT's options take 1e20 for no limit)"
    missing = _missing_hsl_library(options)
    if missing:
        return missing
    x = ca.SX.sym("x")
    for key, value in options.items():
        error, printed = "", io.StringIO()
        with contextlib.redirect_stdout(printed):   # CasADi hands IPOPT's messages to Python's stdout
            try:
                check = ca.nlpsol("check", "ipopt", {"x": x, "f": (x - 1) ** 2},
                                  {"print_time": False, "ipopt.sb": "yes", key: value})
                if not key.startswith("ipopt."):
                    continue   # CasADi's own (e.g. a callback of the user's): checked by the construction
                check(x0=0)   # some IPOPT options (a linear solver that cannot be loaded) fail only here
                if check.stats().get("return_status") not in ("Invalid_Option", "Invalid_Problem_Definition"):
                    continue
            except (RuntimeError, TypeError, NotImplementedError) as exc:
                error = str(exc)
        lines = [ln.strip() for ln in printed.getvalue().splitlines()]
        said = ([ln.split("Exception message:", 1)[1].strip() for ln in lines if "Exception message:" in ln]
                or [ln for ln in lines if "valid setting" in ln or "No such" in ln or "Unknown" in ln])
        if not said:   # CasADi's own words, without its source file's place (".../x.cpp:320: ")
            lines = [re.sub(r"^.*?\.(cpp|hpp):\d+:\s*", "", ln).strip() for ln in error.splitlines()]
            said = [ln for ln in lines if ln and not ln.endswith(":") and not ln.startswith("Assertion")] or \
                   ["IPOPT refused it"]
        return f"{key} = {value!r}: {said[0]}"
    return None


HSL_SOLVERS = {"ma27": "ma27ad_", "ma57": "ma57ad_", "ma77": "ma77_factor_d", "ma86": "ma86_factor_d",
               "ma97": "ma97_factor_d"}
"""IPOPT's HSL linear solvers and a routine each one calls in its library."""


def _missing_hsl_library(options) -> str | None:
    """Why an HSL linear solver of ``options`` cannot be used (its library, ``hsllib``, does not
    load or lacks the solver's routine), or None. Checked before IPOPT is asked: CasADi's IPOPT
    ends the process with a segmentation fault for MA97 without the library or with another
    library in its place (MA27, MA57 fail with a message)."""
    solver = options.get("ipopt.linear_solver")
    if not isinstance(solver, str) or solver.lower() not in HSL_SOLVERS:
        return None
    library = options.get("ipopt.hsllib", "libhsl.so")
    try:
        lib = ctypes.CDLL(library)
    except (OSError, TypeError) as exc:
        return f"ipopt.linear_solver = {solver!r}: the HSL library {library!r} does not load ({exc})"
    routine = HSL_SOLVERS[solver.lower()]
    if not hasattr(lib, routine):
        return f"ipopt.linear_solver = {solver!r}: {library!r} is not an HSL library with {solver.upper()} (no {routine})"
    return None


@dataclass
class NLPSolution:
    """Raw result of the NLP on the collocation grid (SI units).

    ``z`` (5 x N) node states, ``zc`` (5 x N x (d-1)) interior collocation states, ``u`` (3 x N)
    interval controls, ``a_lt`` (2 x N x d) or None, ``dt`` (N) interval times in s, ``s`` node arc
    lengths (m), ``h`` the step (m), ``stats`` IPOPT's statistics, ``violations`` the worst
    constraint violations as dicts (kind, s_m, value; the value in the NLP's scaled units, ``s_m``
    None for a variable with no place along the lap, such as a free car parameter's).
    """

    z: np.ndarray
    zc: np.ndarray
    u: np.ndarray
    a_lt: np.ndarray | None
    dt: np.ndarray
    s: np.ndarray
    h: float
    tau: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_s: float
    build_s: float
    objective: float
    max_violation: float
    violations: list = field(default_factory=list)
    w: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    stopped: bool = False
    """Whether ``should_stop`` ended the solve (an interrupt, a time limit, a client gone)."""
    par: np.ndarray | None = None
    """The NLP's parameter vector (see :meth:`RadauCollocation.parameter_vector`)."""
    bounds: dict | None = None
    """``lbx``, ``ubx`` (scaled variables), ``lbg``, ``ubg`` of the NLP, as arrays."""
    degree: int = 2
    regularisation: tuple = (0.03, 1e-3, 1e-3)
    """The transcription's collocation degree and control regularisation (to rebuild its
    interval Functions, e.g. for :func:`ocp.sensitivities`)."""
    lam_p: np.ndarray | None = None
    """IPOPT's (CasADi's) parameter multipliers ``-d(f + lam_g' g)/dp`` at the solution, from
    CasADi's own derivative of the whole NLP (not the interval assembly)."""
    live: dict | None = field(default=None, repr=False, compare=False)
    """This process's interval Functions of the solve (compiled or not) and their layout, reused
    by :func:`ocp.sensitivities`; not pickled (a pickled solution rebuilds them)."""

    def __getstate__(self):
        state = dict(self.__dict__)
        state["live"] = None
        return state


@dataclass
class IpoptRun:
    """What one IPOPT run returned (:meth:`RadauCollocation.run_ipopt`): the (best) point ``w``,
    its multipliers (None for an earlier, less infeasible iterate), IPOPT's status, iterations,
    the time inside IPOPT (``solve_s``) and building it (``build_s``), and whether ``should_stop``
    ended it."""

    w: np.ndarray
    lam_x: np.ndarray | None
    lam_g: np.ndarray | None
    lam_p: np.ndarray | None
    status: str
    success: bool
    iterations: int
    solve_s: float
    build_s: float
    stopped: bool


class _Progress(ca.Callback):
    """IPOPT iteration callback: reports objective, lap time and constraint violation, keeps the
    least infeasible iterate (the best iterate returned when the solve fails) and asks IPOPT to
    stop (``User_Requested_Stop``) when ``should_stop()`` is true. A ``KeyboardInterrupt`` raised
    while it runs (a second Ctrl-C) stops IPOPT too and is raised again once IPOPT has returned."""

    def __init__(self, nx, ng, lbx, ubx, lbg, ubg, report, should_stop=None, lap_time=None):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.lbx, self.ubx, self.lbg, self.ubg = lbx, ubx, lbg, ubg
        self.report = report
        self.should_stop = should_stop
        self.lap_time = lap_time
        self.iteration = 0
        self.best = None
        self.best_inf = np.inf
        self.stopped = False
        self.aborted = False
        self.t0 = time.perf_counter()
        self.construct("lap_progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        try:
            x = np.array(arg[0]).ravel()
            f = float(arg[1])
            g = np.array(arg[2]).ravel()
            inf = float(max(_violation(g, self.lbg, self.ubg).max(initial=0.0),
                            _violation(x, self.lbx, self.ubx).max(initial=0.0)))
            if inf <= self.best_inf:
                self.best_inf, self.best = inf, x.copy()
            if self.report is not None:
                lap = float(self.lap_time(x)) if self.lap_time is not None else None
                self.report({"iteration": self.iteration, "objective": f, "lap_time_s": lap, "inf": inf,
                             "elapsed_s": time.perf_counter() - self.t0})
            self.iteration += 1
            if self.should_stop is not None and self.should_stop():
                self.stopped = True
                return [1]
            return [0]
        except KeyboardInterrupt:
            self.aborted = True
            return [1]


def _violation(v, lo, hi):
    return np.maximum(np.maximum(lo - v, v - hi), 0.0)


def _worst(viol: np.ndarray, place, count: int = 8) -> list[dict]:
    """The ``count`` largest violations in ``viol`` (and any NaN among them) as
    ``{"kind", "s_m", "value"}``, ``place(idx)`` giving ``(kind, s_m)``."""
    out = []
    for idx in np.argsort(viol)[::-1][:count]:
        if np.isnan(viol[idx]) or (np.isfinite(viol[idx]) and viol[idx] > 0):
            kind, s_m = place(int(idx))
            out.append({"kind": kind, "s_m": s_m, "value": float(viol[idx])})
    return out


@dataclass(frozen=True)
class RadauCollocation:
    """Radau IIA collocation of degree ``degree`` on intervals of about ``step_m`` metres.

    Parameters
    ----------
    step_m : interval length in m (the lap is split into ``round(length / step_m)`` equal ones).
    degree : collocation points per interval (2: third order, the measured best trade-off).
    tol : IPOPT's convergence tolerance.
    max_iter : IPOPT's iteration limit.
    regularisation : weights (s m) of the squared scaled control changes per metre,
        ``sum_i r_i (du_i / S_i)^2 / h``, added to the lap time: they stop the piecewise-constant
        controls from chattering between intervals (the seed car has no rate limits). The force
        weight also multiplies ``F_drive F_brake / S^2``, which removes driving and braking at once.
    compile : compile the interval's Functions to C (cached by their source's hash, see
        :mod:`ocp.solver.compiled`) instead of evaluating them in CasADi's virtual machine.
    """

    step_m: float = 3.0
    degree: int = 2
    tol: float = 1e-6
    max_iter: int = 3000
    regularisation: tuple = (0.03, 1e-3, 1e-3)
    compile: bool = True

    def __post_init__(self):
        d = self.degree
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or not 1 <= d <= MAX_DEGREE:
            raise ValueError(f"the collocation degree must be a whole number from 1 to {MAX_DEGREE}, got {d!r}")

    # --- scaling ----------------------------------------------------------------------------
    @staticmethod
    def scales(problem: LapProblem | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Scale factors (SI per unit) of the states ``[vx, vy, r, n, xi]``, the controls and the
        load-transfer accelerations: :data:`STATE_SCALES`, :data:`CONTROL_SCALES`,
        :data:`ACCEL_SCALES`. They are constants of the transcription, the same for every car, so
        that the compiled interval library and a same-grid warm start (primal and dual point) do
        not depend on the car's values (``problem`` is accepted and ignored)."""
        return STATE_SCALES.copy(), CONTROL_SCALES.copy(), ACCEL_SCALES.copy()

    # --- construction -----------------------------------------------------------------------
    def _interval(self, problem: LapProblem):
        """One interval's objective, constraints and time as an SX Function ``(v, q)`` of its
        scaled local variables ``v = [zk, zc, uk, ak, zn, un]`` (this node's state, interior
        collocation states, control and load-transfer accelerations, the next node's state and
        control) and its parameters ``q = [kappa (d), h, car parameters, peak slip angles]``.

        Only the problem's :class:`~ocp.solver.problem.LapStructure` shapes it: every value, the power and
        rate limits included, enters through ``q``."""
        return self.interval_function(problem.structure)

    def interval_function(self, structure: LapStructure):
        """:meth:`_interval` for a structure: ``(Function, lbg, ubg, row names)``."""
        d = self.degree
        tau, C, B = collocation_matrices(d)
        Sz, Su, Sa = self.scales()
        exact = structure.load_transfer == "exact"
        model = lap_model(structure.load_transfer)
        npar = CarParams.size()

        na = 2 * d if exact else 0
        v = ca.SX.sym("v", 5 * d + 3 + na + 8)  # [zk, zc, uk, ak, zn, un]
        q = ca.SX.sym("q", d + 1 + npar + 2)  # [kappa, h, p, alpha_peak]
        zk, zc = v[0:5], v[5:5 * d]
        uk, ak = v[5 * d:5 * d + 3], v[5 * d + 3:5 * d + 3 + na]
        zn, un = v[5 * d + 3 + na:5 * d + 8 + na], v[5 * d + 8 + na:]
        kap, h, p, alpha_peak = q[0:d], q[d], q[d + 1:d + 1 + npar], q[d + 1 + npar:]
        car = ParamView(CarParams, p)
        rates = (car.delta_rate_max, car.F_drive_rate_max, car.F_brake_rate_max)

        pts = [zk] + [zc[5 * i:5 * i + 5] for i in range(d - 1)] + [zn]
        u = uk * Su
        g, lbg, ubg, names = [], [], [], []

        def add(expr, lo, hi, name):
            g.append(expr)
            lbg.append(lo)
            ubg.append(hi)
            names.append(name)

        dt = 0
        for j in range(1, d + 1):
            zj = pts[j] * Sz
            aj = ak[2 * (j - 1):2 * j] * Sa if exact else ca.DM.zeros(2)
            out = model(z=zj, u=u, a_lt=aj, kappa=kap[j - 1], p=p)
            slope = sum(C[r, j] * pts[r] for r in range(d + 1))
            coll = slope - h * out["dz_ds"] / Sz
            for i, nm in enumerate(STATE_NAMES):
                add(coll[i], 0.0, 0.0, f"collocation {nm} (point {j})")
            if exact:
                for i, nm in enumerate(("ax", "ay")):
                    add(out["lt_residual"][i] / Sa[i], 0.0, 0.0, f"load transfer {nm} (point {j})")
            for i, wname in enumerate(_WHEELS if structure.slip_limit else ()):
                add(out["alpha"][i] / alpha_peak[0 if i < 2 else 1], -1.0, 1.0, f"peak slip {wname} (point {j})")
            for i, wname in enumerate(_WHEELS):
                if i < 2 and not structure.front_fx:
                    continue  # no front Fx: the Magic Formula alone keeps |Fy| <= D
                if structure.one_ellipse_row:
                    add(ellipse_share(out["fx"][i], out["headroom"][i]), -1.0, 1.0,
                        f"friction ellipse {wname} (point {j})")
                    continue
                add(out["fx"][i] - out["headroom"][i], -np.inf, 0.0, f"friction ellipse {wname} drive (point {j})")
                add(out["fx"][i] + out["headroom"][i], 0.0, np.inf, f"friction ellipse {wname} brake (point {j})")
            for i, wname in enumerate(_WHEELS):
                add(out["lift"][i], LIFT_MARGIN, np.inf, f"wheel lift {wname} (point {j})")
            if structure.power_limit:
                add(out["power"], -np.inf, 1.0, f"power (point {j})")
            dt = dt + h * B[j] * out["dt_ds"]
        du = un - uk
        for i, nm in enumerate(CONTROL_NAMES):
            if structure.rate_limits[i]:
                add(du[i] * Su[i] / (rates[i] * dt), -1.0, 1.0, f"rate {nm}")
        obj = dt + self.regularisation_term(uk, du, h)
        f = ca.Function("lap_interval", [v, q], [obj, ca.vertcat(*g), dt], ["v", "q"], ["obj", "g", "dt"],
                        {"cse": True})
        return f, np.array(lbg, dtype=float), np.array(ubg, dtype=float), names

    def regularisation_term(self, uk, du, h):
        """The interval's control regularisation (s): ``sum_i r_i du_i^2 / h`` on the scaled
        control changes ``du`` (to the next interval), plus ``r_1 F_drive F_brake / h`` on the
        scaled forces ``uk``: driving and braking at once only waste, and the product removes that
        degenerate direction (both act on the same wheels for a rear-braked car)."""
        reg = np.asarray(self.regularisation, dtype=float) * np.ones(3)
        return (sum(reg[i] * du[i] ** 2 for i in range(3)) + reg[1] * uk[1] * uk[2]) / h

    def grid(self, problem: LapProblem):
        """Node arc lengths ``s`` (N), step ``h`` (m) and the collocation points' arc lengths
        (d x N)."""
        s, h = problem.track.nodes(self.step_m)
        tau, _, _ = collocation_matrices(self.degree)
        return s, h, s[None, :] + tau[1:, None] * h

    def local_index(self, problem, N: int) -> np.ndarray:
        """``(nv, N)`` positions in the NLP's variable vector of each interval's local variables:
        column ``k`` of ``W`` (``nw x N``, column-major in ``w``), then the next node's state and
        control (``problem``: a :class:`~ocp.solver.problem.LapProblem` or its ``load_transfer``)."""
        d = self.degree
        nw = self.node_size(problem)
        node = np.arange(N)
        nxt = (node + 1) % N
        return np.vstack([np.arange(nw)[:, None] + nw * node[None, :],
                          np.arange(5)[:, None] + nw * nxt[None, :],
                          np.arange(5 * d, 5 * d + 3)[:, None] + nw * nxt[None, :]])

    def node_size(self, problem) -> int:
        """Variables per node: states at the node and interior points, control, accelerations
        (``problem``: a :class:`~ocp.solver.problem.LapProblem` or its ``load_transfer``)."""
        d = self.degree
        load_transfer = getattr(problem, "load_transfer", problem)
        return 5 * d + 3 + (2 * d if load_transfer == "exact" else 0)

    def parameter_vector(self, problem: LapProblem, s, h) -> np.ndarray:
        """The NLP's parameter vector ``[kappa (d x N, column-major), h, car vector, peak slip
        angles (front, rear)]``; :meth:`interval_parameters` spreads it over the intervals."""
        kap = np.tile(problem.track.interval_curvature(s, h)[None, :], (self.degree, 1))
        return np.concatenate([kap.ravel(order="F"), [h], problem.car.vector(), problem.peak_slip_angles()])

    def interval_parameters(self, par, N: int):
        """``(nq, N)`` interval parameters ``q_k = [kappa_k (d), h, car, alpha_peak]`` from the NLP
        parameter vector (an MX, or a numpy vector)."""
        d = self.degree
        if isinstance(par, np.ndarray):
            return np.vstack([par[0:d * N].reshape((d, N), order="F"), np.tile(par[d * N:, None], (1, N))])
        K = ca.reshape(par[0:d * N], d, N)
        return ca.vertcat(K, ca.repmat(par[d * N], 1, N), ca.repmat(par[d * N + 1:], 1, N))

    def variable_bounds(self, problem: LapProblem, s, s_pts) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``(lbw, ubw)`` of the scaled variables, each ``(nw, N)``: speed, heading and
        track limits on the states at every collocation point, force and steering limits on the
        controls, +-10 (scaled) on the load-transfer accelerations."""
        d = self.degree
        N = s.size
        nw = self.node_size(problem)
        Sz, Su, Sa = self.scales()
        zlo, zhi = problem.state_bounds()
        ulo, uhi = problem.control_bounds()
        lbw = np.zeros((nw, N))
        ubw = np.zeros((nw, N))
        for j in range(d):
            s_j = s if j == 0 else s_pts[j - 1]
            nlo, nhi = problem.n_bounds(s_j)
            lo = np.tile(zlo[:, None], (1, N))
            hi = np.tile(zhi[:, None], (1, N))
            lo[3], hi[3] = nlo, nhi
            lbw[5 * j:5 * j + 5] = lo / Sz[:, None]
            ubw[5 * j:5 * j + 5] = hi / Sz[:, None]
        lbw[5 * d:5 * d + 3] = (ulo / Su)[:, None]
        ubw[5 * d:5 * d + 3] = (uhi / Su)[:, None]
        if problem.load_transfer == "exact":
            lbw[5 * d + 3:] = -10.0
            ubw[5 * d + 3:] = 10.0
        return lbw, ubw

    def build(self, problem: LapProblem, progress=None) -> dict:
        """The NLP: symbolic variables, parameters, bounds and the helper Functions."""
        t0 = time.perf_counter()
        d = self.degree
        s, h, s_pts = self.grid(problem)
        N = s.size
        f_int, lbg1, ubg1, names = self._interval(problem)
        nw = self.node_size(problem)
        index = self.local_index(problem, N)
        npar = CarParams.size() + 2
        funs = assembly.interval_functions(f_int)
        if self.compile:
            funs = compiled.compiled_interval_functions(funs, progress)
        nlp = assembly.assemble(funs, index, int(index.max()) + 1, lambda par: self.interval_parameters(par, N),
                                d * N + 1 + npar)
        lbw, ubw = self.variable_bounds(problem, s, s_pts)
        par_val = self.parameter_vector(problem, s, h)
        lbg = np.tile(lbg1, N)
        ubg = np.tile(ubg1, N)
        return {"nlp": nlp.nlp, "derivatives": nlp.options(), "dt_fun": nlp.dt, "g_fun": nlp.g, "lbx": lbw.ravel(order="F"),
                "ubx": ubw.ravel(order="F"), "lbg": lbg, "ubg": ubg, "p": par_val, "names": names,
                "s": s, "h": h, "s_pts": s_pts, "N": N, "nw": nw, "index": index, "funs": funs,
                "build_s": time.perf_counter() - t0}

    # --- initial guess ----------------------------------------------------------------------
    def initial_guess(self, problem: LapProblem, nlp: dict, warm_start=None) -> np.ndarray:
        """Scaled initial guess: a quasi-steady speed profile on the centre line, or the states and
        controls of ``warm_start`` (a :class:`~ocp.formats.racing_line.RacingLine` or ``LapResult``)
        interpolated onto this grid."""
        d = self.degree
        N, nw = nlp["N"], nlp["nw"]
        Sz, Su, Sa = self.scales(problem)
        s_all = np.vstack([nlp["s"][None, :], nlp["s_pts"][:-1]])  # node and interior points
        line = getattr(warm_start, "racing_line", warm_start)
        Wg = np.zeros((nw, N))
        if line is not None:
            L = problem.track.length
            per = lambda v, sq: periodic_interp(sq, line.s_m, v, L)
            for j in range(d):
                sj = s_all[j]
                zj = np.vstack([per(line.vx_mps, sj), per(line.vy_mps, sj), per(line.r_radps, sj),
                                per(line.n_m, sj), per(line.xi_rad, sj)])
                Wg[5 * j:5 * j + 5] = zj / Sz[:, None]
            smid = nlp["s"] + 0.5 * nlp["h"]
            Wg[5 * d:5 * d + 3] = np.vstack([per(line.delta_rad, smid), per(line.F_drive_N, smid),
                                             per(line.F_brake_N, smid)]) / Su[:, None]
            if problem.load_transfer == "exact":
                for j in range(d):
                    sj = nlp["s_pts"][j]
                    Wg[5 * d + 3 + 2 * j:5 * d + 5 + 2 * j] = np.vstack(
                        [per(line.ax_mps2, sj), per(line.ay_mps2, sj)]) / Sa[:, None]
        else:
            samples = quasi_steady_speeds(problem)
            speed = lambda sq: periodic_interp(sq, problem.track.s, samples, problem.track.length)   # noqa: E731
            for j in range(d):
                sj = s_all[j]
                kap = problem.track.at(sj)["curvature"]
                v = speed(sj)
                Wg[5 * j:5 * j + 5] = np.vstack([v, 0 * v, v * kap, 0 * v, 0 * v]) / Sz[:, None]
            kap = problem.track.at(nlp["s"] + 0.5 * nlp["h"])["curvature"]
            v = speed(nlp["s"] + 0.5 * nlp["h"])
            c = problem.car
            drag = np.array(car_drag(v, c)).ravel() + c.c_roll * c.m * c.g
            delta = np.clip(c.L * kap, -0.9 * c.delta_max, 0.9 * c.delta_max)
            Wg[5 * d:5 * d + 3] = np.vstack([delta, np.minimum(drag, 0.9 * c.F_drive_max), 0 * v]) / Su[:, None]
            if problem.load_transfer == "exact":
                for j in range(d):
                    sj = nlp["s_pts"][j]
                    vj = speed(sj)
                    kj = problem.track.at(sj)["curvature"]
                    Wg[5 * d + 3 + 2 * j:5 * d + 5 + 2 * j] = np.vstack([0 * vj, vj ** 2 * kj]) / Sa[:, None]
        w0 = Wg.ravel(order="F")
        return np.clip(w0, nlp["lbx"], nlp["ubx"])

    # --- solve ------------------------------------------------------------------------------
    def solve(self, problem: LapProblem, warm_start=None, progress=None, ipopt_options=None,
              should_stop=None) -> NLPSolution:
        """Build, (compile,) and solve the NLP with IPOPT.

        ``progress`` is called after every IPOPT iteration with a dict of plain floats
        (``iteration``, ``objective`` in s: the lap time plus the control regularisation,
        ``lap_time_s`` the iterate's lap time, ``inf`` the largest constraint violation,
        ``elapsed_s``), and with ``{"stage": ...}`` messages before the solve. ``should_stop``,
        called after every iteration, stops IPOPT (status ``User_Requested_Stop``) when it
        returns true; the best iterate is returned as for any other failure.
        """
        nlp = self.build(problem, progress)
        if progress is not None:
            progress({"stage": f"built NLP: {nlp['N']} intervals, {nlp['lbx'].size} variables, "
                               f"{nlp['lbg'].size} constraints ({nlp['build_s']:.2f} s)"})
        w0, duals = self.start_point(problem, nlp, warm_start)
        run = self.run_ipopt(nlp, w0, duals, warm_start is not None, progress, should_stop, ipopt_options)
        out = self.unpack(problem, nlp, run.w, run.status, run.success, run.iterations, run.solve_s, run.build_s)
        out.lam_x, out.lam_g, out.lam_p = run.lam_x, run.lam_g, run.lam_p
        out.live = {"funs": nlp["funs"], "index": nlp["index"], "names": nlp["names"]}
        out.stopped = run.stopped
        return out

    def start_point(self, problem: LapProblem, nlp: dict, warm_start=None) -> tuple[np.ndarray, dict]:
        """IPOPT's start ``(w0, duals)``: :meth:`initial_guess`, or, when ``warm_start`` solved the
        same grid, its primal-dual point itself (``duals``: ``lam_x0``, ``lam_g0``; else empty)."""
        w0 = self.initial_guess(problem, nlp, warm_start)
        prev = getattr(warm_start, "nlp", None)
        same_grid = (prev is not None and prev.w is not None and prev.w.size == w0.size
                     and prev.lam_g is not None and prev.lam_g.size == nlp["lbg"].size)
        if not same_grid:
            return w0, {}
        return np.clip(prev.w, nlp["lbx"], nlp["ubx"]), {"lam_x0": prev.lam_x, "lam_g0": prev.lam_g}

    def run_ipopt(self, nlp: dict, w0, duals: dict, warm: bool, progress=None, should_stop=None,
                  ipopt_options=None) -> "IpoptRun":
        """IPOPT on a built NLP (``nlp``: :meth:`build`'s keys ``nlp``, ``derivatives``, ``dt_fun``,
        ``g_fun``, ``p``, the bounds and ``build_s``) from ``w0`` (and ``duals``; ``warm``: a warm
        start's barrier). On failure the least infeasible iterate is returned (without multipliers)
        when it is less infeasible than IPOPT's last one."""
        lap_time = (lambda x: float(ca.sum1(nlp["dt_fun"](x, nlp["p"])))) if progress is not None else None
        cb = _Progress(nlp["lbx"].size, nlp["lbg"].size, nlp["lbx"], nlp["ubx"], nlp["lbg"], nlp["ubg"], progress,
                       should_stop, lap_time)
        opts = {"ipopt.tol": self.tol, "ipopt.max_iter": self.max_iter, "ipopt.print_level": 0,
                "ipopt.linear_solver": "mumps", "ipopt.mu_strategy": "adaptive",
                "ipopt.fast_step_computation": "yes",   # no residual check of MUMPS's solves: same iterates
                # the constraint multipliers' step is the one of the primal and bound-multiplier
                # steps that leaves the smaller dual infeasibility: 0.86 of the CPU on 29 circuits
                "ipopt.alpha_for_y": "safer-min-dual-infeas",
                "print_time": False, "ipopt.sb": "yes", "iteration_callback": cb}
        if warm:
            opts["ipopt.mu_init"] = 1e-6 if duals else 1e-3
            opts["ipopt.warm_start_init_point"] = "yes"
            opts["ipopt.warm_start_bound_push"] = 1e-6
            opts["ipopt.warm_start_mult_bound_push"] = 1e-6
        opts.update(ipopt_options or {})
        t0 = time.perf_counter()
        solver = ca.nlpsol("lap", "ipopt", nlp["nlp"], {**opts, **nlp["derivatives"]})
        build_s = nlp["build_s"] + time.perf_counter() - t0
        compiled.keep_freed_memory()
        t1 = time.perf_counter()
        with compiled.single_blas_thread():
            sol = solver(x0=w0, p=nlp["p"], lbx=nlp["lbx"], ubx=nlp["ubx"], lbg=nlp["lbg"], ubg=nlp["ubg"], **duals)
        solve_s = time.perf_counter() - t1
        if cb.aborted:
            raise KeyboardInterrupt
        stats = solver.stats()
        run = IpoptRun(w=np.array(sol["x"]).ravel(), lam_x=np.array(sol["lam_x"]).ravel(),
                       lam_g=np.array(sol["lam_g"]).ravel(), lam_p=np.array(sol["lam_p"]).ravel(),
                       status=str(stats.get("return_status", "unknown")), success=bool(stats.get("success", False)),
                       iterations=int(stats.get("iter_count", cb.iteration)), solve_s=solve_s, build_s=build_s,
                       stopped=cb.stopped)
        if not run.success and cb.best is not None:
            # the best iterate: IPOPT's last one unless an earlier one was less infeasible (or the
            # last is not finite)
            w = run.w
            g_last = np.array(nlp["g_fun"](w, nlp["p"])).ravel() if np.all(np.isfinite(w)) else None
            inf_last = (np.inf if g_last is None or not np.all(np.isfinite(g_last)) else
                        max(_violation(g_last, nlp["lbg"], nlp["ubg"]).max(initial=0.0),
                            _violation(w, nlp["lbx"], nlp["ubx"]).max(initial=0.0)))
            if cb.best_inf < inf_last:
                # no multipliers of that iterate: warm starts use the primal only
                run.w, run.lam_x, run.lam_g, run.lam_p = cb.best, None, None, None
        return run

    def extra_variable_names(self) -> list[str]:
        """Names of the NLP's variables after the nodes' (``w[nw N:]``), for the violation report:
        none here; a transcription that appends variables (:class:`~ocp.studies.optimize.SetupCollocation`'s
        free car parameters) names them."""
        return []

    @staticmethod
    def _constraint_place(nlp: dict, idx: int) -> tuple[str, float]:
        """``(kind, s_m)`` of the constraint ``g[idx]``: its row's name and its interval's arc length."""
        per = len(nlp["names"])
        return nlp["names"][idx % per], float(nlp["s"][idx // per])

    def _variable_place(self, nlp: dict, idx: int) -> tuple[str, float | None]:
        """``(kind, s_m)`` of the variable ``w[idx]``: the bound of a node's state, control or
        acceleration and its node's arc length, or, beyond the nodes' variables, the name of an
        extra variable (:meth:`extra_variable_names`), which has no place along the lap (None)."""
        d, N, nw = self.degree, nlp["N"], nlp["nw"]
        if idx >= nw * N:
            return self.extra_variable_names()[idx - nw * N], None
        names = ([f"bound {nm}" for nm in STATE_NAMES]
                 + [f"bound {nm} (point {j})" for j in range(1, d) for nm in STATE_NAMES]
                 + [f"bound {nm}" for nm in CONTROL_NAMES]
                 + [f"bound a_lt {nm} (point {j})" for j in range(1, d + 1) for nm in ("ax", "ay")][: nw - 5 * d - 3])
        return names[idx % nw], float(nlp["s"][idx // nw])

    def unpack(self, problem, nlp, w, status, success, iterations, solve_s, build_s) -> NLPSolution:
        """The :class:`NLPSolution` of the point ``w`` of the built NLP ``nlp`` (:meth:`build`), in SI
        units, with its worst constraint violations; IPOPT's figures as given."""
        d = self.degree
        N, nw = nlp["N"], nlp["nw"]
        Sz, Su, Sa = self.scales(problem)
        Wm = w[:nw * N].reshape((nw, N), order="F")   # (variables beyond the nodes': see ocp.studies.optimize)
        z = Wm[0:5] * Sz[:, None]
        zc = np.stack([Wm[5 * j:5 * j + 5] * Sz[:, None] for j in range(1, d)], axis=2) if d > 1 else np.zeros((5, N, 0))
        u = Wm[5 * d:5 * d + 3] * Su[:, None]
        a_lt = None
        if problem.load_transfer == "exact":
            a_lt = np.stack([Wm[5 * d + 3 + 2 * j:5 * d + 5 + 2 * j] * Sa[:, None] for j in range(d)], axis=2)
        dt = np.array(nlp["dt_fun"](w, nlp["p"])).ravel()
        g = np.array(nlp["g_fun"](w, nlp["p"])).ravel()
        viol_g = _violation(g, nlp["lbg"], nlp["ubg"])
        viol_x = _violation(w, nlp["lbx"], nlp["ubx"])
        worst = (_worst(viol_g, lambda i: self._constraint_place(nlp, i))
                 + _worst(viol_x, lambda i: self._variable_place(nlp, i)))
        worst.sort(key=lambda v: -v["value"] if np.isfinite(v["value"]) else -np.inf)
        max_v = float(max(viol_g.max(initial=0.0), viol_x.max(initial=0.0)))
        if np.isnan(g).any() or np.isnan(w).any():
            max_v = float("nan")
        return NLPSolution(z=z, zc=zc, u=u, a_lt=a_lt, dt=dt, s=nlp["s"], h=nlp["h"],
                           tau=collocation_matrices(d)[0], status=status, success=success,
                           iterations=iterations, solve_s=solve_s, build_s=build_s,
                           objective=float(dt.sum()), max_violation=max_v, violations=worst[:8], w=w,
                           par=np.asarray(nlp["p"], dtype=float).copy(),
                           bounds={k: np.asarray(nlp[k], dtype=float).copy() for k in ("lbx", "ubx", "lbg", "ubg")},
                           degree=d, regularisation=tuple(self.regularisation))


def quasi_steady_speeds(problem: LapProblem) -> np.ndarray:
    """Quasi-steady speed (m/s) on the centre line at the track's samples: the cornering speed
    ``sqrt(mu g / |kappa|)`` capped by ``v_max``, limited by constant acceleration and braking
    (``0.5 mu g`` and ``0.8 mu g``) in forward and backward passes around the closed lap."""
    c = problem.car
    tr = problem.track
    ds = tr.length / tr.s.size
    kap = np.abs(tr.curvature)
    v = np.minimum(c.v_max * 0.95, np.sqrt(c.mu * c.g / np.maximum(kap, 1e-6)))
    v = np.maximum(v, c.v_min * 1.5)
    acc = min(0.5 * c.mu * c.g, c.F_drive_max / c.m)
    brk = min(0.8 * c.mu * c.g, c.F_brake_max / c.m)
    n = v.size
    for _ in range(2):
        for i in range(2 * n):
            k, km = i % n, (i - 1) % n
            v[k] = min(v[k], np.sqrt(v[km] ** 2 + 2 * acc * ds))
        for i in range(2 * n, 0, -1):
            k, kp = i % n, (i + 1) % n
            v[k] = min(v[k], np.sqrt(v[kp] ** 2 + 2 * brk * ds))
    return v
