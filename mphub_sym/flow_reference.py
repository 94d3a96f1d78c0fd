"""Numpy reference of the browser's aero flow panel: 2D incompressible flow around the car.

Stam's stable fluids ("Stable Fluids", SIGGRAPH 1999) on a staggered MAC grid, written so that the
hand-written JavaScript in ``codegen/web/static/flow.js`` performs the same IEEE-754 operations in
the same order (elementwise arithmetic; the only reductions whose order differs are the coarsest
grid's matrix-vector product, BLAS here and a loop there, and diagnostic sums), so the two agree to
round-off on identical inputs (about 1e-14 after 200 steps, with the same multigrid cycle count in
every step).

One step of length ``dt`` (lattice units: cell size 1, time in steps):

1. **semi-Lagrangian advection** of ``u``, ``v`` and a dye (first-order backtrace, bilinear
   interpolation, sample points clamped into the domain);
2. **boundary conditions**: inflow ``u = U`` on the left face, free-slip walls ``v = 0`` on the top
   and bottom faces, a dye streak pattern at the inlet; the outflow face is advected;
3. **volume penalisation** (Brinkman) of the body: ``u <- u / (1 + K chi)`` with the solid fraction
   ``chi`` in [0, 1] (one-cell linear ramp of the signed distance) and ``K = dt / eta``; the
   momentum removed is the force on the body;
4. **pressure projection**: solve ``L phi = div u`` (5-point Laplacian, Neumann on inflow and walls,
   ``phi = 0`` on the outflow face) by geometric multigrid V-cycles (red-black Gauss-Seidel,
   4-cell average restriction, bilinear prolongation, sawtooth cycles with two post-smoothing
   sweeps, dense inverse on the coarsest grid of at most 128 cells) until
   ``max |div u - L phi|`` is below ``tol * velocity_scale``; then ``u <- u - grad phi``, so the discrete divergence of the new
   field is that residual.

Model units and the map from the car: see :func:`lattice_inflow` and :func:`car_body`.

The flow is two-dimensional (a plan-view slice) at a low model Reynolds number set mostly by the
numerical viscosity of the semi-Lagrangian step (:func:`effective_reynolds_number`): it is a
qualitative picture of the wake, not a prediction of the car's drag or downforce.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import seed_car

__all__ = [
    "Body", "FlowSolver", "car_body", "cylinder_body", "lattice_inflow", "numerical_viscosity",
    "effective_reynolds_number", "strouhal_number", "drag_coefficient", "V_MAX_MPS", "U_LAT_MAX",
    "CELL_M",
]

#: Demo's highest car speed in m/s, mapped to :data:`U_LAT_MAX`: the seed car's ``v_max`` (the
#: browser panel takes the built car's ``v_max`` from ``data.js``; neither types the number).
V_MAX_MPS = seed_car().v_max
#: Lattice inflow speed (cells per step) at :data:`V_MAX_MPS`.
U_LAT_MAX = 0.8
#: Panel cell size in metres (the car body is 4.6 m x 2.0 m = 23 x 10 cells).
CELL_M = 0.2
#: Multigrid stops halving at this many cells and inverts the coarsest operator exactly.
_COARSEST_CELLS = 128


def lattice_inflow(speed_mps, v_max_mps=V_MAX_MPS, u_lat_max=U_LAT_MAX):
    """Map the car's speed to the solver's inflow speed.

    Parameters
    ----------
    speed_mps : float
        Car speed over ground in m/s (the air speed in the car's frame), ``0 <= speed``.
    v_max_mps : float
        Speed in m/s that maps to ``u_lat_max``.
    u_lat_max : float
        Lattice inflow speed in cells per step at ``v_max_mps``.

    Returns
    -------
    float
        Inflow speed in cells per step, ``u_lat_max * min(speed, v_max) / v_max``. Flow time is thus
        slowed: one step stands for ``CELL_M * u_lat / speed`` seconds of air travel.
    """
    speed = float(speed_mps)
    if not np.isfinite(speed) or speed < 0:
        raise ValueError(f"speed_mps must be finite and >= 0, got {speed_mps!r}")
    if not v_max_mps > 0 or not u_lat_max > 0:
        raise ValueError(f"v_max_mps and u_lat_max must be > 0, got {v_max_mps!r}, {u_lat_max!r}")
    return u_lat_max * min(speed, v_max_mps) / v_max_mps


def numerical_viscosity(u_lat, dt=1.0):
    """Numerical viscosity of bilinear semi-Lagrangian advection in uniform flow, cells^2/step.

    Interpolating at the fractional offset ``a = frac(u dt)`` of a cell is the modified equation's
    diffusion ``nu = a (1 - a) / (2 dt)`` (streamwise, free stream). Near the body and in the wake
    the offsets differ, so this is an estimate of the dominant dissipation, not an exact value.
    """
    a = (abs(u_lat) * dt) % 1.0
    return a * (1.0 - a) / (2.0 * dt)


def effective_reynolds_number(u_lat, length_cells, dt=1.0, nu_explicit=0.0):
    """Model Reynolds number ``U L / (nu_explicit + nu_numerical)`` (lattice units, dimensionless)."""
    nu = nu_explicit + numerical_viscosity(u_lat, dt)
    if u_lat == 0:
        return 0.0
    if nu <= 0:
        return float("inf")
    return abs(u_lat) * length_cells / nu


@dataclass(frozen=True)
class Body:
    """Rounded rectangle (plan view), rotated by ``angle`` (rad) about its centre, lattice units.

    ``half_length`` and ``half_width`` are the half extents in cells along the body axes,
    ``corner`` the corner radius (``<= min`` of the two; equal to both for a circle).
    """

    cx: float
    cy: float
    half_length: float
    half_width: float
    corner: float
    angle: float = 0.0

    def __post_init__(self) -> None:
        for name in ("cx", "cy", "half_length", "half_width", "corner", "angle"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"Body.{name} must be finite, got {value!r}")
        if not (self.half_length > 0 and self.half_width > 0):
            raise ValueError(f"Body half extents must be > 0, got {self.half_length!r}, {self.half_width!r}")
        if not 0 <= self.corner <= min(self.half_length, self.half_width):
            raise ValueError(f"Body.corner = {self.corner!r} must lie in [0, min(half extents)]")

    def frontal_width(self):
        """Extent across the (x-directed) flow, cells: the reference length of the drag coefficient."""
        c, s = abs(np.cos(self.angle)), abs(np.sin(self.angle))
        a, b, r = self.half_length - self.corner, self.half_width - self.corner, self.corner
        return 2.0 * (a * s + b * c + r)

    def signed_distance(self, x, y):
        """Signed distance in cells (negative inside) at points ``x, y`` (cell units)."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        dx = x - self.cx
        dy = y - self.cy
        bx = c * dx + s * dy
        by = c * dy - s * dx
        qx = np.abs(bx) - (self.half_length - self.corner)
        qy = np.abs(by) - (self.half_width - self.corner)
        mx = np.maximum(qx, 0.0)
        my = np.maximum(qy, 0.0)
        outside = np.sqrt(mx * mx + my * my)
        inside = np.minimum(np.maximum(qx, qy), 0.0)
        return (outside + inside) - self.corner

    def solid_fraction(self, x, y):
        """``chi = clamp(0.5 - d, 0, 1)``: one-cell ramp across the surface."""
        return np.minimum(np.maximum(0.5 - self.signed_distance(x, y), 0.0), 1.0)


def car_body(beta_rad, nx=128, ny=64, length_m=4.6, width_m=2.0, corner_m=0.6, cell_m=CELL_M,
             x_centre_frac=0.28):
    """The car's plan view in the car's frame, air arriving along +x.

    The body axis points at ``-beta`` from the air velocity (side-slip ``beta = atan(vy / vx)``,
    y to the car's left), centred at ``x_centre_frac * nx`` and a quarter cell above the centre line
    (breaks the mirror symmetry deterministically).
    """
    if not np.isfinite(beta_rad):
        raise ValueError(f"beta_rad must be finite, got {beta_rad!r}")
    return Body(cx=x_centre_frac * nx, cy=0.5 * ny + 0.25, half_length=0.5 * length_m / cell_m,
                half_width=0.5 * width_m / cell_m, corner=corner_m / cell_m, angle=-float(beta_rad))


def cylinder_body(diameter, cx, cy):
    """Circular cylinder of ``diameter`` cells centred at ``(cx, cy)``."""
    r = 0.5 * diameter
    return Body(cx=cx, cy=cy, half_length=r, half_width=r, corner=r)


def _sample(f, gx, gy):
    """Bilinear interpolation of ``f[i, j]`` at grid coordinates ``gx, gy`` (clamped into the grid).

    ``(1 - tx) ((1 - ty) f00 + ty f01) + tx ((1 - ty) f10 + ty f11)``, the order flow.js uses.
    """
    mx, my = f.shape
    gx = np.minimum(np.maximum(gx, 0.0), mx - 1.0)
    gy = np.minimum(np.maximum(gy, 0.0), my - 1.0)
    fi = np.minimum(np.floor(gx), mx - 2.0)
    fj = np.minimum(np.floor(gy), my - 2.0)
    tx = gx - fi
    ty = gy - fj
    k = (fi * my + fj).astype(np.intp)
    flat = f.ravel()
    a = flat.take(k)
    b = flat.take(k + 1)
    c = flat.take(k + my)
    d = flat.take(k + (my + 1))
    sy = 1.0 - ty
    return (1.0 - tx) * (sy * a + ty * b) + tx * (sy * c + ty * d)


def _v_at_u_faces(v):
    """``v`` averaged to the u faces, ``0.25 ((v_SW + v_NW) + (v_SE + v_NE))``, edge-replicated in x."""
    p = np.concatenate((v[:1], v, v[-1:]), axis=0)
    return 0.25 * ((p[:-1, :-1] + p[:-1, 1:]) + (p[1:, :-1] + p[1:, 1:]))


def _u_at_v_faces(u):
    """``u`` averaged to the v faces, ``0.25 ((u_SW + u_SE) + (u_NW + u_NE))``, edge-replicated in y."""
    p = np.concatenate((u[:, :1], u, u[:, -1:]), axis=1)
    return 0.25 * ((p[:-1, :-1] + p[1:, :-1]) + (p[:-1, 1:] + p[1:, 1:]))


class _Level:
    """One multigrid level: cell-centred Poisson on an ``mx x my`` grid of spacing ``H``."""

    def __init__(self, mx, my, H):
        self.mx, self.my, self.H2 = mx, my, H * H
        self.P = np.zeros((mx + 2, my + 2))  # unknown with zero ghosts
        self.e = self.P[1:-1, 1:-1]
        self.f = np.zeros((mx, my))
        d = np.full((mx, my), 4.0)
        d[0, :] -= 1.0  # Neumann (inflow)
        d[:, 0] -= 1.0  # Neumann (wall)
        d[:, -1] -= 1.0  # Neumann (wall)
        d[-1, :] += 1.0  # Dirichlet phi = 0 on the outflow face: ghost = -phi
        self.d = d
        self.inv_d = 1.0 / d
        self.inv_H2 = 1.0 / self.H2  # exact: H is a power of 2
        self.r = self.f
        self.g = np.zeros((mx, my))
        # red cells (i + j even) are the sub-lattices (0, 0) and (1, 1), black (1, 0) and (0, 1)
        self._colours = [[self._sublattice(a, b) for a, b in pairs]
                         for pairs in (((0, 0), (1, 1)), ((1, 0), (0, 1)))]

    def _sublattice(self, a, b):
        """Views of one sub-lattice ``i = a mod 2, j = b mod 2`` and its four neighbours."""
        P = self.P
        cols = slice(1 + b, P.shape[1] - 1, 2)
        rows = slice(1 + a, P.shape[0] - 1, 2)
        return (P[rows, cols], P[a:P.shape[0] - 2:2, cols], P[2 + a::2, cols],
                P[rows, b:P.shape[1] - 2:2], P[rows, 2 + b::2], self.g[a::2, b::2], self.inv_d[a::2, b::2])

    def neighbour_sum(self):
        """``((W + E) + S) + N`` with zero ghosts (the boundary rows of ``d`` carry the conditions)."""
        P = self.P
        S = P[:-2, 1:-1] + P[2:, 1:-1]
        S += P[1:-1, :-2]
        S += P[1:-1, 2:]
        return S

    def smooth(self, sweeps):
        """Red-black Gauss-Seidel: ``e = ((((W + E) + S) + N) - H^2 f) * (1 / d)`` on red, then black cells."""
        np.multiply(self.H2, self.f, out=self.g)
        for _ in range(sweeps):
            for colour in self._colours:
                for c, W, E, S, N, g, d in colour:
                    t = W + E
                    t += S
                    t += N
                    t -= g
                    t *= d
                    c[...] = t

    def residual(self):
        """``f - (sum of neighbours - d e) / H^2``."""
        S = self.neighbour_sum()
        S -= self.d * self.e
        S *= self.inv_H2
        return self.f - S

    def operator_matrix(self):
        """Dense matrix of the level's operator (row-major cell index ``i * my + j``), lists."""
        mx, my, n = self.mx, self.my, self.mx * self.my
        A = [[0.0] * n for _ in range(n)]
        for i in range(mx):
            for j in range(my):
                r = i * my + j
                A[r][r] = -float(self.d[i, j]) / self.H2
                for ni, nj in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)):
                    if 0 <= ni < mx and 0 <= nj < my:
                        A[r][ni * my + nj] = 1.0 / self.H2
        return A


def _gauss_jordan_inverse(A):
    """Inverse of a small nonsingular matrix by Gauss-Jordan elimination without pivoting.

    Row operations ``B[i, j] - B[i, k] B[k, j]`` in a fixed order, so that flow.js reproduces the
    matrix bit for bit; used on the coarsest multigrid level, whose (negative definite) matrix
    needs no pivoting.
    """
    B = np.array(A, dtype=float)
    n = B.shape[0]
    M = np.eye(n)
    for k in range(n):
        piv = B[k, k]
        B[k] = B[k] / piv
        M[k] = M[k] / piv
        fac = B[:, k].copy()
        fac[k] = 0.0
        B = B - np.outer(fac, B[k])
        M = M - np.outer(fac, M[k])
    return M


def _restrict(r):
    return 0.25 * ((r[0::2, 0::2] + r[1::2, 0::2]) + (r[0::2, 1::2] + r[1::2, 1::2]))


def _prolong_add(e_fine, e):
    """``e_fine += bilinear(e)``, with the boundary ghosts of the homogeneous problem.

    Each fine cell gets ``(((9 c + 3 x) + 3 y) + diagonal) / 16`` of its coarse parent ``c``, the
    nearer x and y neighbours and the diagonal one; ghosts copy (Neumann) or negate (outflow).
    """
    mx, my = e.shape
    G = np.empty((mx + 2, my + 2))
    G[1:-1, 1:-1] = e
    G[0, 1:-1] = e[0]
    G[-1, 1:-1] = -e[-1]
    G[:, 0] = G[:, 1]
    G[:, -1] = G[:, -2]
    T = 3.0 * G
    c9 = 9.0 * e
    for a in (0, 1):
        cx = c9 + T[2 * a:2 * a + mx, 1:-1]
        for b in (0, 1):
            t = cx + T[1:-1, 2 * b:2 * b + my]
            t += G[2 * a:2 * a + mx, 2 * b:2 * b + my]
            t *= 0.0625
            e_fine[a::2, b::2] += t


class FlowSolver:
    """Stable fluids on a MAC grid with a penalised body and a multigrid pressure solve.

    Parameters
    ----------
    nx, ny : int
        Cells along x (flow direction) and y; both divisible by 4 (multigrid coarsening).
    dt : float
        Time step in steps (lattice time unit), > 0.
    u_in : float
        Inflow speed in cells per step (see :func:`lattice_inflow`), >= 0.
    body : Body or None
        Penalised solid.
    penalty : float
        ``K = dt / eta`` of the Brinkman term (solid velocity divided by ``1 + K`` per step).
    tol : float
        Projection tolerance: ``max |div u| <= tol * velocity_scale`` per cell after each step.
    u_ref : float
        Reference speed (cells/step); ``velocity_scale = max(u_in, 0.01 u_ref)``.
    max_cycles : int
        Cap on V-cycles per step (``converged`` reports whether the tolerance was met).
    dye_spacing : int
        Rows between the inlet's dye streaks (a streak is one cell wide).
    """

    def __init__(self, nx=128, ny=64, dt=1.0, u_in=U_LAT_MAX, body=None, penalty=1.0e4, tol=5.0e-9,
                 u_ref=U_LAT_MAX, max_cycles=40, dye_spacing=6):
        if int(nx) != nx or int(ny) != ny or nx < 8 or ny < 8 or nx % 4 or ny % 4:
            raise ValueError(f"nx, ny must be integers >= 8 divisible by 4, got {nx!r}, {ny!r}")
        for name, value in (("dt", dt), ("penalty", penalty), ("tol", tol), ("u_ref", u_ref)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if int(max_cycles) != max_cycles or max_cycles < 1 or int(dye_spacing) != dye_spacing or dye_spacing < 2:
            raise ValueError(f"max_cycles >= 1 and dye_spacing >= 2 must be integers, got {max_cycles!r}, {dye_spacing!r}")
        self.nx, self.ny, self.dt = int(nx), int(ny), float(dt)
        self.penalty, self.tol, self.u_ref = float(penalty), float(tol), float(u_ref)
        self.max_cycles = int(max_cycles)
        self.dye_spacing = int(dye_spacing)
        nx, ny = self.nx, self.ny
        self.u = np.zeros((nx + 1, ny))
        self.v = np.zeros((nx, ny + 1))
        self.phi = np.zeros((nx, ny))
        self.phi_old = np.zeros((nx, ny))
        self.dye = np.zeros((nx, ny))
        # sample points of the three grids (cell units)
        self._xu, self._yu = np.meshgrid(np.arange(nx + 1) + 0.0, np.arange(ny) + 0.5, indexing="ij")
        self._xv, self._yv = np.meshgrid(np.arange(nx) + 0.5, np.arange(ny + 1) + 0.0, indexing="ij")
        self._xc, self._yc = np.meshgrid(np.arange(nx) + 0.5, np.arange(ny) + 0.5, indexing="ij")
        self._dye_inlet = ((np.arange(ny) % self.dye_spacing) == self.dye_spacing // 2) * 1.0
        self.levels = [_Level(nx, ny, 1.0)]
        mx, my, H = nx, ny, 1.0
        while mx * my > _COARSEST_CELLS and mx % 2 == 0 and my % 2 == 0:
            mx, my, H = mx // 2, my // 2, 2.0 * H
            self.levels.append(_Level(mx, my, H))
        if mx * my > _COARSEST_CELLS:
            raise ValueError(f"nx x ny = {nx} x {ny} halves to a {mx} x {my} coarsest grid; it must reach "
                             f"<= {_COARSEST_CELLS} cells (e.g. 128 x 64, 96 x 48, 160 x 80)")
        self._coarse_inverse = np.array(_gauss_jordan_inverse(self.levels[-1].operator_matrix()))
        self.post_sweeps = 2
        self.steps = 0
        self.cycles = 0
        self.max_divergence = 0.0
        self.converged = True
        self.body_force = 0.0  # x force on the body per unit depth, lattice units (rho = 1)
        self.body_force_y = 0.0
        self.set_inflow(u_in)
        self.set_body(body)
        self.u[0, :] = self.u_in
        self.u[1:, :] = self.u_in * (1.0 - self._chi_u[1:, :])  # impulsive start

    # ------------------------------------------------------------------ set-up
    def set_inflow(self, u_in):
        """Set the inflow speed (cells per step, >= 0)."""
        if not (np.isfinite(u_in) and u_in >= 0):
            raise ValueError(f"u_in must be finite and >= 0, got {u_in!r}")
        self.u_in = float(u_in)

    def set_body(self, body):
        """Set (or remove, with ``None``) the penalised body."""
        if body is None:
            self._chi_u = np.zeros_like(self.u)
            self._chi_v = np.zeros_like(self.v)
            self._chi_c = np.zeros_like(self.dye)
        else:
            self._chi_u = body.solid_fraction(self._xu, self._yu)
            self._chi_v = body.solid_fraction(self._xv, self._yv)
            self._chi_c = body.solid_fraction(self._xc, self._yc)
        self.body = body
        self._fac_u = 1.0 / (1.0 + self.penalty * self._chi_u)
        self._fac_v = 1.0 / (1.0 + self.penalty * self._chi_v)

    @property
    def velocity_scale(self):
        """Velocity scale of the divergence tolerance, cells per step."""
        return max(self.u_in, 0.01 * self.u_ref)

    # ------------------------------------------------------------------ pieces of a step
    def advect(self):
        """Semi-Lagrangian advection of u, v and dye (first-order backtrace, bilinear)."""
        dt, u, v = self.dt, self.u, self.v
        xu, yu, xv, yv, xc, yc = self._xu, self._yu, self._xv, self._yv, self._xc, self._yc
        # velocities at each grid's points
        vu = _v_at_u_faces(v)
        uv = _u_at_v_faces(u)
        uc = 0.5 * (u[:-1, :] + u[1:, :])
        vc = 0.5 * (v[:, :-1] + v[:, 1:])
        xb = xu - dt * u
        yb = yu - dt * vu
        u_new = _sample(u, xb, yb - 0.5)
        xb = xv - dt * uv
        yb = yv - dt * v
        v_new = _sample(v, xb - 0.5, yb)
        xb = xc - dt * uc
        yb = yc - dt * vc
        dye_new = _sample(self.dye, xb - 0.5, yb - 0.5)
        self.u, self.v, self.dye = u_new, v_new, dye_new

    def apply_boundaries(self):
        """Inflow ``u = u_in``, free-slip walls ``v = 0``, dye streaks at the inlet."""
        self.u[0, :] = self.u_in
        self.v[:, 0] = 0.0
        self.v[:, -1] = 0.0
        self.dye[0, :] = self._dye_inlet

    def penalise(self):
        """Brinkman penalisation; stores the force on the body (momentum removed / dt)."""
        du = self.u - self.u * self._fac_u
        dv = self.v - self.v * self._fac_v
        self.u = self.u - du
        self.v = self.v - dv
        self.body_force = float(np.sum(du)) / self.dt
        self.body_force_y = float(np.sum(dv)) / self.dt
        self.dye = self.dye * (1.0 - self._chi_c)

    def divergence(self):
        """Discrete divergence per cell, ``(u_E - u_W) + (v_N - v_S)`` (cells per step / cell)."""
        return (self.u[1:, :] - self.u[:-1, :]) + (self.v[:, 1:] - self.v[:, :-1])

    def _v_cycle(self, k):
        """Sawtooth V-cycle on level ``k`` whose residual is in ``levels[k].r``.

        Restrict the residual, solve the coarse correction recursively (from zero, so the coarse
        residual is its right-hand side), add its bilinear prolongation, then smooth.
        """
        lev = self.levels[k]
        if k == len(self.levels) - 1:
            lev.e[...] = (self._coarse_inverse @ lev.f.ravel()).reshape(lev.mx, lev.my)
            return
        nxt = self.levels[k + 1]
        nxt.f[...] = _restrict(lev.r)
        nxt.e[...] = 0.0
        nxt.r = nxt.f
        self._v_cycle(k + 1)
        _prolong_add(lev.e, nxt.e)
        lev.smooth(self.post_sweeps)

    def solve_pressure(self, div):
        """Multigrid V-cycles on ``L phi = div`` from ``2 phi_n - phi_(n-1)``; returns cycles used."""
        fine = self.levels[0]
        fine.f[...] = div
        fine.e[...] = 2.0 * self.phi - self.phi_old  # linear extrapolation in time
        limit = self.tol * self.velocity_scale
        cycles = 0
        while True:
            fine.r = fine.residual()
            res = float(np.max(np.abs(fine.r)))
            if not res > limit or cycles >= self.max_cycles:
                break
            self._v_cycle(0)
            cycles += 1
        self.phi_old = self.phi
        self.phi = fine.e.copy()
        self.converged = res <= limit
        return cycles

    def project(self):
        """Make the field discretely divergence-free (to ``tol``): ``u <- u - grad phi``."""
        self.cycles = self.solve_pressure(self.divergence())
        phi = self.phi
        u = self.u.copy()
        v = self.v.copy()
        u[1:-1, :] = u[1:-1, :] - (phi[1:, :] - phi[:-1, :])
        u[-1, :] = u[-1, :] - (-phi[-1, :] - phi[-1, :])
        v[:, 1:-1] = v[:, 1:-1] - (phi[:, 1:] - phi[:, :-1])
        self.u, self.v = u, v

    def step(self, project=True):
        """Advance one step; ``project=False`` skips the projection (for tests only)."""
        self.advect()
        self.apply_boundaries()
        self.penalise()
        if project:
            self.project()
        self.max_divergence = float(np.max(np.abs(self.divergence())))
        self.steps += 1

    # ------------------------------------------------------------------ diagnostics
    def kinetic_energy(self):
        """``1/2 sum u^2 + v^2`` over the faces (lattice units, rho = 1)."""
        return 0.5 * (float(np.sum(self.u * self.u)) + float(np.sum(self.v * self.v)))

    def cell_velocity(self):
        """Velocities averaged to the cell centres, arrays ``(nx, ny)``."""
        return 0.5 * (self.u[1:, :] + self.u[:-1, :]), 0.5 * (self.v[:, 1:] + self.v[:, :-1])

    def vorticity(self):
        """Vorticity ``dv/dx - du/dy`` at the interior grid nodes, ``(nx - 1, ny - 1)``, 1/step."""
        return (self.v[1:, 1:-1] - self.v[:-1, 1:-1]) - (self.u[1:-1, 1:] - self.u[1:-1, :-1])


def drag_coefficient(force, u_in, reference_length):
    """2D drag coefficient ``F / (1/2 rho U^2 D)`` with rho = 1 (lattice units, per unit depth)."""
    if not (u_in > 0 and reference_length > 0):
        raise ValueError(f"u_in and reference_length must be > 0, got {u_in!r}, {reference_length!r}")
    return force / (0.5 * u_in * u_in * reference_length)


def strouhal_number(signal, dt, u_in, length):
    """Strouhal number ``f L / U`` of a periodic probe signal from its mean-crossing period.

    Parameters
    ----------
    signal : array_like
        Probe samples (e.g. transverse velocity in the wake) at a constant interval ``dt``.
    dt : float
        Sampling interval (steps).
    u_in, length : float
        Velocity and length scales (cells per step, cells).

    Returns
    -------
    float
        ``L / (T U)`` with ``T`` the mean interval between upward mean crossings (linear
        interpolation); raises ``ValueError`` if fewer than three crossings (no periodic signal).
    """
    s = np.asarray(signal, dtype=float)
    if s.ndim != 1 or not np.all(np.isfinite(s)):
        raise ValueError("signal must be a finite 1-D array")
    s = s - np.mean(s)
    k = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    if k.size < 3:
        raise ValueError(f"signal has {k.size} upward mean crossings: not periodic enough for a Strouhal number")
    t = (k + s[k] / (s[k] - s[k + 1])) * dt
    period = (t[-1] - t[0]) / (t.size - 1)
    return length / (period * u_in)
