"""The aero flow panel's numpy reference (mphub_sym.flow_reference): stable fluids on a MAC grid.

References: the discrete divergence after an exact projection is zero (to the multigrid tolerance);
a direct sparse solve of the same Poisson problem; the circular cylinder's Strouhal number
(0.164-0.166 at Re = 100, Williamson 1996, blockage and numerical viscosity shift it); a synthetic
sine's known frequency; the coefficient model's Cd (a comparison, not a claim).
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import mphub_sym as ms
from mphub_sym import flow_reference as fr

NX, NY = 128, 64  # the panel's resolution
U_MAX = fr.lattice_inflow(ms.seed_car().v_max)  # highest inflow the demo uses (90 m/s)
LONG_STEPS = 10_000
CYL_D, CYL_X, CYL_Y = 10.0, 32.0, 32.25  # a quarter cell off the centre line breaks the symmetry
CYL_STEPS, CYL_TRANSIENT = 1200, 500


@pytest.fixture(scope="module")
def car_run():
    """10,000 steps of the panel's car at the highest demo inflow and a 0.2 rad side-slip."""
    s = fr.FlowSolver(NX, NY, u_in=U_MAX, body=fr.car_body(0.2, NX, NY))
    ke = np.empty(LONG_STEPS)
    div = np.empty(LONG_STEPS)
    force = np.empty(LONG_STEPS)
    umax = np.empty(LONG_STEPS)
    converged = True
    for n in range(LONG_STEPS):
        s.step()
        ke[n] = s.kinetic_energy()
        div[n] = s.max_divergence / s.velocity_scale
        force[n] = s.body_force
        umax[n] = max(float(np.max(np.abs(s.u))), float(np.max(np.abs(s.v))))
        converged = converged and s.converged
    return {"solver": s, "ke": ke, "div": div, "force": force, "umax": umax, "converged": converged}


@pytest.fixture(scope="module")
def cylinder_run():
    """Circular cylinder (10 cells) at the panel's resolution and the highest demo inflow."""
    s = fr.FlowSolver(NX, NY, u_in=U_MAX, body=fr.cylinder_body(CYL_D, CYL_X, CYL_Y))
    probe_i, probe_j = int(CYL_X + 2 * CYL_D), int(CYL_Y)
    probe = np.empty(CYL_STEPS)
    force = np.empty(CYL_STEPS)
    u_mean = np.zeros_like(s.u)
    for n in range(CYL_STEPS):
        s.step()
        probe[n] = s.v[probe_i, probe_j]
        force[n] = s.body_force
        if n >= CYL_TRANSIENT:
            u_mean += s.u
    return {"solver": s, "probe": probe, "force": force, "u_mean": u_mean / (CYL_STEPS - CYL_TRANSIENT)}


def test_lattice_inflow_maps_demo_top_speed_linearly():
    assert fr.lattice_inflow(90.0) == fr.U_LAT_MAX
    assert fr.lattice_inflow(45.0) == pytest.approx(0.5 * fr.U_LAT_MAX, rel=1e-15)
    assert fr.lattice_inflow(200.0) == fr.U_LAT_MAX  # clamped to the demo's range
    assert fr.lattice_inflow(0.0) == 0.0
    with pytest.raises(ValueError, match="speed_mps"):
        fr.lattice_inflow(-1.0)
    with pytest.raises(ValueError, match="speed_mps"):
        fr.lattice_inflow(float("nan"))


def test_bad_inputs_raise_errors_that_name_the_problem():
    with pytest.raises(ValueError, match="divisible by 4"):
        fr.FlowSolver(130, 64)
    with pytest.raises(ValueError, match="coarsest grid"):
        fr.FlowSolver(4 * 37, 4 * 17)
    with pytest.raises(ValueError, match="u_in"):
        fr.FlowSolver(64, 32, u_in=-0.1)
    with pytest.raises(ValueError, match="beta_rad"):
        fr.car_body(float("inf"))
    with pytest.raises(ValueError, match="corner"):
        fr.Body(10, 10, 5, 2, 3)
    with pytest.raises(ValueError, match="not periodic"):
        fr.strouhal_number(np.linspace(0, 1, 100), 1.0, 1.0, 1.0)


def test_multigrid_pressure_matches_sparse_direct_solve():
    """The V-cycles converge to the solution of the same 5-point Poisson problem (Neumann on the
    inflow and walls, phi = 0 on the outflow face) that scipy's sparse LU solves."""
    nx, ny = 64, 32
    s = fr.FlowSolver(nx, ny, u_in=0.5)
    rng = np.random.default_rng(3)
    rhs = rng.standard_normal((nx, ny))
    s.tol = 1e-11
    cycles = s.solve_pressure(rhs)
    assert s.converged and 0 < cycles < 20
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, vals = [], [], []
    for i in range(nx):
        for j in range(ny):
            diag = 0.0
            for ni, nj in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)):
                if 0 <= ni < nx and 0 <= nj < ny:
                    rows.append(idx[i, j]); cols.append(idx[ni, nj]); vals.append(1.0)
                    diag -= 1.0
                elif ni == nx:  # outflow face, phi = 0 there: ghost = -phi
                    diag -= 2.0
            rows.append(idx[i, j]); cols.append(idx[i, j]); vals.append(diag)
    A = sp.csc_matrix((vals, (rows, cols)), shape=(nx * ny, nx * ny))
    phi = spla.spsolve(A, rhs.ravel()).reshape(nx, ny)
    assert np.max(np.abs(s.phi - phi)) <= 1e-9 * np.max(np.abs(phi))


def test_divergence_after_projection_below_1e8_of_velocity_scale_and_not_without():
    body = fr.car_body(0.3, NX, NY)
    with_p = fr.FlowSolver(NX, NY, u_in=U_MAX, body=body)
    without = fr.FlowSolver(NX, NY, u_in=U_MAX, body=body)
    for _ in range(20):
        with_p.step()
        without.step(project=False)
        assert with_p.max_divergence < 1e-8 * with_p.velocity_scale  # cell size is 1
    assert without.max_divergence > 1e-2 * without.velocity_scale


def test_projection_holds_every_step_for_10000_steps(car_run):
    assert car_run["converged"]
    assert np.max(car_run["div"]) < 1e-8


def test_stable_for_10000_steps_at_highest_demo_inflow(car_run):
    ke, umax = car_run["ke"], car_run["umax"]
    ke_uniform = 0.5 * U_MAX ** 2 * (NX + 1) * NY  # the undisturbed stream on the u faces
    assert np.all(np.isfinite(ke)) and np.all(np.isfinite(car_run["solver"].u))
    assert np.max(ke) < 1.5 * ke_uniform
    assert np.max(umax) < 3.0 * U_MAX
    # no drift: the last thousand steps' energy is within 5 % of the energy two thousand steps in
    late, early = np.mean(ke[-1000:]), np.mean(ke[2000:3000])
    assert abs(late / early - 1.0) < 0.05


def test_bluff_body_wake_has_clear_velocity_deficit(cylinder_run):
    """Time-averaged u three diameters behind the cylinder: a deficit on the axis, not at the walls."""
    u_mean = cylinder_run["u_mean"]
    i = int(CYL_X + 3 * CYL_D)
    axis = u_mean[i, int(CYL_Y) - 2:int(CYL_Y) + 3]
    assert np.max(axis) < 0.6 * U_MAX
    assert u_mean[i, 2] > U_MAX and u_mean[i, NY - 3] > U_MAX  # displaced flow passes beside the wake
    upstream = u_mean[4, :]
    assert np.allclose(upstream, U_MAX, rtol=0.05)


def test_cylinder_sheds_vortices_with_strouhal_number_015_022(cylinder_run, capsys):
    probe = cylinder_run["probe"][CYL_TRANSIENT:]
    assert np.ptp(probe) > 0.5 * U_MAX  # a periodic wake, not a steady one
    st = fr.strouhal_number(probe, 1.0, U_MAX, CYL_D)
    re = fr.effective_reynolds_number(U_MAX, CYL_D)
    cd = fr.drag_coefficient(np.mean(cylinder_run["force"][CYL_TRANSIENT:]), U_MAX, CYL_D)
    with capsys.disabled():
        print(f"\ncylinder D = {CYL_D:g} cells, blockage {CYL_D / NY:.0%}: St = {st:.3f}, "
              f"effective Re = {re:.0f} (numerical viscosity), Cd(2D) = {cd:.2f}")
    assert 0.15 <= st <= 0.22
    assert 50 <= re <= 200
    assert 1.0 < cd < 2.5  # 2D cylinder near Re = 100: 1.3-1.4 unconfined, more with blockage


def test_drag_coefficient_from_penalisation_force_beside_coefficient_model(car_run, capsys):
    s = car_run["solver"]
    force = np.mean(car_run["force"][LONG_STEPS // 2:])
    cd = fr.drag_coefficient(force, U_MAX, s.body.frontal_width())
    cd_model = ms.seed_car().Cd
    with capsys.disabled():
        print(f"\ncar plan view at beta = 0.2 rad, 2D penalisation-force Cd = {cd:.2f} "
              f"(on the frontal width) beside seed_car().Cd = {cd_model:.2f} (3D, on A): comparison only")
    assert 0.2 < cd < 5.0


def test_strouhal_helper_recovers_a_known_frequency():
    t = np.arange(4000.0)
    f = 1.0 / 73.0
    st = fr.strouhal_number(np.sin(2 * np.pi * f * t + 0.3) + 0.2, 1.0, 0.8, 10.0)
    assert st == pytest.approx(f * 10.0 / 0.8, rel=1e-4)
