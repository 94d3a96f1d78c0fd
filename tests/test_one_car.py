"""One car in every consumer: the actuator and powertrain layer, wheel loads that conserve the
total when a wheel lifts, the full yaw moment, and the lap-time problem's forces driven back
through the time-domain car.

References are closed forms written here (the powertrain's top speed, the moment of four forces
at their positions, weight plus downforce), not the model's relations.
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import brentq

import mphub_sym as ms
import ocp
from mphub_sym import registry
from mphub_sym.car import wheel_loads
from mphub_sym.powertrain import pedals_of_forces

CARS = {"seed": ms.seed_car(), "tum-racecar": ms.tum_racecar()}


def powertrain_top_speed(car) -> float:
    """Where ``min(F_drive_max, P_max / v)`` meets drag plus rolling resistance on the downforce-
    loaded wheels, ``1/2 rho A (Cd v^2) + c_roll (m g + 1/2 rho A Cl v^2)``, or ``v_max`` if lower."""
    q = 0.5 * car.rho * car.A

    def excess(v):
        return min(car.F_drive_max, car.P_max / v) - q * car.Cd * v ** 2 - car.c_roll * (car.m * car.g + q * car.Cl * v ** 2)

    return min(brentq(excess, 1.0, 500.0), car.v_max)


def _full_throttle(car, seconds=60.0, v0=20.0):
    n = int(round(seconds / ms.DT))
    U = np.vstack([np.zeros(n), np.ones(n), np.zeros(n)])
    x0 = np.array([0, 0, 0, v0, 0, 0.0])
    X = np.array(registry.car_rollout(n)(x0, U, car.vector()))
    return np.hstack([x0[:, None], X[:, :-1]]), U, X


def _wheel_power(X, U, car):
    """Drive power at the wheels (W) at each state: forward speed times the sum of the wheels'
    longitudinal forces that push (from the car's diagnostics)."""
    diag = registry.car_diagnostics().map(X.shape[1])
    Fx = np.array(diag(X, U, np.tile(car.vector()[:, None], (1, X.shape[1])))[1])
    return X[3] * np.clip(Fx, 0, None).sum(axis=0)


def test_tum_racecar_at_full_throttle_never_exceeds_P_max_and_tops_out_where_power_meets_drag():
    car = CARS["tum-racecar"]
    X_before, U, X = _full_throttle(car)
    power = _wheel_power(X_before, U, car)
    assert power.max() <= car.P_max * (1 + 1e-12)
    assert power.max() >= 0.97 * car.P_max          # reached, less the rolling resistance at the wheels
    v_top = powertrain_top_speed(car)
    assert 60 < v_top < car.v_max                    # power-limited (66.9 m/s), below the rev limiter
    assert X[3, -1] == pytest.approx(v_top, rel=5e-3)


def test_a_powerful_car_stops_at_the_rev_limiter():
    car = CARS["tum-racecar"].replace(P_max=600e3, v_max=60.0)
    _, _, X = _full_throttle(car, seconds=30.0)
    assert X[3].max() <= 60.0 + 0.1                  # a 4 ms step past the cut at most
    assert X[3, -1] == pytest.approx(60.0, abs=0.2)


def _grid(car):
    """States and inputs over speed, side-slip, yaw rate, steer, pedal and handbrake."""
    rows = []
    for v, beta, r, delta, thr, hb in itertools.product((-5.0, 1.0, 12.0, 35.0, 65.0), (-0.3, 0.0, 0.25),
                                                        (-1.0, 0.0, 0.8), (-0.5, 0.0, 0.45),
                                                        (-1.0, -0.4, 0.0, 0.6, 1.0), (0.0, 0.435, 1.0)):
        rows.append([0, 0, 0, v * np.cos(beta), v * np.sin(beta), r, delta, thr, hb])
    G = np.array(rows).T
    return G[:6], G[6:]


@pytest.mark.parametrize("name", CARS)
def test_no_wheel_force_leaves_its_friction_ellipse_for_any_input(name):
    """``|F| <= R`` at every wheel: R is the ellipse's radius, the peak force D for the seed car
    (a fully load-sensitive ellipse) and TUM's mu Fz for tum-racecar."""
    car = CARS[name]
    X, U = _grid(car)
    out = registry.car_diagnostics().map(X.shape[1])(x=X, u=U, p=np.tile(car.vector()[:, None], (1, X.shape[1])))
    Fx, Fy, R, D = (np.array(out[k]) for k in ("Fx", "Fy", "R", "D"))
    resultant = np.hypot(Fx, Fy)
    assert np.all(resultant <= R * (1 + 1e-12) + 1e-9)
    if name == "seed":
        np.testing.assert_array_equal(R, D)
    # the handbrake with the brake, the seed application's worst case (1.077 D before)
    assert np.abs(Fx).max() > 0.5 * R.max()


def test_sum_of_wheel_loads_is_weight_plus_downforce_where_wheels_lift():
    car = ms.seed_car().replace(h=1.2)
    lifted = 0
    for ax, ay, Fd in itertools.product((-14.0, -6.0, 0.0, 8.0), (-20.0, -12.0, 0.0, 15.0, 25.0), (0.0, 3000.0)):
        Fz = np.array([float(f) for f in wheel_loads(ax, ay, Fd, car)])
        assert np.all(Fz >= 0)
        assert Fz.sum() == pytest.approx(car.m * car.g + Fd, rel=1e-9)
        lifted += int(np.any(Fz == 0))
    assert lifted >= 10


def test_a_lifted_inner_wheel_gives_its_load_to_the_outer_wheel_not_more():
    car = ms.seed_car().replace(h=1.2)
    FL, FR, RL, RR = (float(f) for f in wheel_loads(0.0, 20.0, 0.0, car))
    front = car.m * car.g * car.b / car.L
    assert FL == 0.0 and FR == pytest.approx(front, rel=1e-12)
    assert RL == 0.0 and RR == pytest.approx(car.m * car.g - front, rel=1e-12)


def four_wheel_moment(Fx, Fy, delta, car):
    """Moment about the CoG (N m) of the four wheel forces (wheel frame; the front ones turned by
    delta) at the wheels' positions (a, +tf/2), (a, -tf/2), (-b, +tr/2), (-b, -tr/2)."""
    pos = [(car.a, car.track_f / 2), (car.a, -car.track_f / 2), (-car.b, car.track_r / 2), (-car.b, -car.track_r / 2)]
    Mz = 0.0
    for i, (px, py) in enumerate(pos):
        d = delta if i < 2 else 0.0
        fx = Fx[i] * np.cos(d) - Fy[i] * np.sin(d)
        fy = Fx[i] * np.sin(d) + Fy[i] * np.cos(d)
        Mz += px * fy - py * fx
    return Mz


def test_yaw_acceleration_of_tum_racecar_is_the_moment_of_its_four_wheel_forces():
    car = CARS["tum-racecar"]
    X, U = _grid(car)
    keep = np.abs(U[0]) > 0   # the steered states, where the steer-track term acts
    X, U = X[:, keep], U[:, keep]
    n = X.shape[1]
    P = np.tile(car.vector()[:, None], (1, n))
    out = registry.car_diagnostics().map(n)(x=X, u=U, p=P)
    Fx, Fy = np.array(out["Fx"]), np.array(out["Fy"])
    r_dot = np.array(registry.car_rhs().map(n)(X, U, P))[5]
    Mz = np.array([four_wheel_moment(Fx[:, k], Fy[:, k], U[0, k], car) for k in range(n)])
    assert np.abs(r_dot * car.Iz - Mz).max() <= 1e-12 * np.abs(Mz).max()
    # the seed car keeps the seed application's moment: without the steer-track term
    seed = car.replace(steer_track_yaw=0.0)
    r_seed = np.array(registry.car_rhs().map(n)(X, U, np.tile(seed.vector()[:, None], (1, n))))[5]
    term = 0.5 * car.track_f * (Fy[0] - Fy[1]) * np.sin(U[0])
    assert np.abs(r_seed * car.Iz - (Mz - term)).max() <= 1e-9 * np.abs(Mz).max()
    assert np.abs(term).max() > 1e-3 * np.abs(Mz).max()


HEIGHTS_M = (0.5, 0.8, 1.2)
"""Centre-of-gravity heights of the seed car on the rounded rectangle: at 1.2 m its inner wheels
reach the lift rows in the corners."""


@pytest.fixture(scope="module")
def seed_laps_by_height():
    track = ocp.load_track("rounded_rectangle")
    return {h: ocp.solve_lap(track, ms.seed_car().replace(h=h), step_m=5.0) for h in HEIGHTS_M}


def test_a_taller_seed_car_is_never_faster(seed_laps_by_height):
    laps = [seed_laps_by_height[h] for h in HEIGHTS_M]
    assert all(r.success for r in laps), [r.status for r in laps]
    times = [r.lap_time_s for r in laps]
    assert times[0] <= times[1] + 1e-6 and times[1] <= times[2] + 1e-6, times


def test_a_tall_cars_lap_rides_its_wheel_lift_limit_and_never_below_it(seed_laps_by_height):
    """The lift rows bind: the 1.2 m car's lightest wheel carries the margin (2 % of m g / 4) at
    some node of the lap, and no wheel less anywhere (the racing line's Fz channels, from the
    registry's forces)."""
    from ocp.solver.problem import LIFT_MARGIN
    lap = seed_laps_by_height[1.2]
    car = ms.seed_car().replace(h=1.2)
    lightest = lap.racing_line.Fz_N.min(axis=0)
    margin = LIFT_MARGIN * car.m * car.g / 4
    assert lightest.min() >= margin * (1 - 1e-6), (lightest.min(), margin)
    assert lightest.min() <= margin * 1.01, (lightest.min(), margin)


@pytest.fixture(scope="module")
def tum_lap():
    """A tum-racecar lap solved to a constraint violation of 1e-10 (IPOPT's default 1e-4 leaves the
    power row up to 2e-8 over 1 where it binds: a pedal 2e-8 past full, which the car clips)."""
    return ocp.solve_lap(ocp.load_track("rounded_rectangle"), CARS["tum-racecar"], step_m=4.0,
                         ipopt_options={"ipopt.constr_viol_tol": 1e-10})


def test_a_solved_laps_controls_as_pedals_give_the_laps_wheel_forces_back(tum_lap):
    """At every collocation point, the lap's per-wheel forces (the lap-time layer, drive and brake
    forces) equal the time-domain car's (car_step's force layer) under the pedal of their net
    force, also where the lap drives and brakes at once (tum-racecar's splits differ)."""
    assert tum_lap.success and tum_lap.max_violation <= 1e-9, (tum_lap.status, tum_lap.max_violation)
    sol, car = tum_lap.nlp, CARS["tum-racecar"]
    N, d = sol.s.size, sol.degree
    Z = np.concatenate([sol.zc[:, :, j] for j in range(d - 1)] + [np.roll(sol.z, -1, axis=1)], axis=1)
    U = np.tile(sol.u, (1, d))
    A = np.concatenate([sol.a_lt[:, :, j] for j in range(d)], axis=1)
    X = np.vstack([np.zeros((3, Z.shape[1])), Z[:3]])
    n = X.shape[1]
    P = np.tile(car.vector()[:, None], (1, n))
    for both in (0.0, 500.0):   # the lap's controls, and 500 N more of both (the same net force)
        Ub = U + np.array([[0.0], [both], [both]])
        lap = registry.car_ocp_forces().map(n)(x=X, u=Ub, a_lt=A, p=P)
        thr = np.array([float(pedals_of_forces(Ub[1, k], Ub[2, k], X[3, k], car)) for k in range(n)])
        assert np.abs(thr).max() <= 1 + 1e-9
        pedal = np.vstack([U[0], np.clip(thr, -1, 1), np.zeros(n)])
        drive = registry.car_forces().map(n)(x=X, u=pedal, a_lt=A, p=P)
        scale = np.abs(np.array(lap["R"])).max()
        for key in ("Fx", "Fy", "Fz"):
            assert np.abs(np.array(drive[key]) - np.array(lap[key])).max() <= 1e-9 * scale, (key, both)
        # and the body derivative with it
        np.testing.assert_allclose(np.array(drive["xdot"]), np.array(lap["xdot"]), rtol=0, atol=1e-9 * 50)


def test_every_wheel_of_a_solved_lap_stays_on_the_ground(tum_lap):
    sol, car = tum_lap.nlp, CARS["tum-racecar"]
    out = registry.car_ocp_forces().map(sol.s.size)(
        x=np.vstack([np.zeros((3, sol.s.size)), np.roll(sol.z, -1, axis=1)[:3]]), u=sol.u, a_lt=sol.a_lt[:, :, -1],
        p=np.tile(car.vector()[:, None], (1, sol.s.size)))
    assert np.array(out["Fz"]).min() >= 0.02 * car.m * car.g / 4 * (1 - 1e-6)


def test_the_grip_limit_of_a_tall_car_stops_at_wheel_lift_and_says_so():
    from mphub_sym.handling import grip_limit
    tall = ms.seed_car().replace(h=1.2)
    lim = grip_limit(tall, 20.0)
    assert "wheel lift" in lim.binding
    assert min(lim.trim.Fz) == pytest.approx(0.0, abs=1e-3 * tall.m * tall.g)
    # the same car with its inner wheels on the ground: the transfer of that lateral acceleration
    # is at most what the lighter axle side carries, m g / 2 ~ h m ay / track at lift
    assert lim.ay_max < tall.g * tall.track_f / (2 * tall.h) * 1.2
    low = grip_limit(ms.seed_car(), 20.0)
    assert "wheel lift" not in low.binding and low.ay_max > lim.ay_max


def test_the_fmu_of_tum_racecar_at_full_throttle_never_exceeds_P_max_and_tops_out_where_power_meets_drag(tmp_path):
    fmpy = pytest.importorskip("fmpy")
    from codegen.fmu import build_fmu
    car = CARS["tum-racecar"]
    path = tmp_path / "tum.fmu"
    build_fmu(path, "car_step", car=car, car_label="tum-racecar")
    signal = np.array([(0.0, 0.0, 1.0, 0.0), (60.0, 0.0, 1.0, 0.0)],
                      dtype=[("time", float), ("delta", float), ("thr", float), ("hb", float)])
    out = fmpy.simulate_fmu(str(path), stop_time=60.0, output_interval=0.1, input=signal,
                            start_values={"vx0": 20.0}, output=["vx", "Fx_FL", "Fx_FR", "Fx_RL", "Fx_RR"])
    Fx = np.column_stack([out[f"Fx_{w}"] for w in ("FL", "FR", "RL", "RR")])
    power = out["vx"] * np.clip(Fx, 0, None).sum(axis=1)
    assert power.max() <= car.P_max * (1 + 1e-12)
    assert out["vx"][-1] == pytest.approx(powertrain_top_speed(car), rel=5e-3)


def test_the_racing_lines_pedal_channels_stay_in_0_1_one_at_a_time_and_ask_for_the_lines_net_force(tum_lap):
    line, car = tum_lap.racing_line, CARS["tum-racecar"]
    assert np.all((line.throttle >= 0) & (line.throttle <= 1) & (line.brake >= 0) & (line.brake <= 1))
    assert np.all(line.throttle * line.brake == 0)
    assert line.throttle.max() == pytest.approx(1.0) and line.brake.max() > 0.3
    # where the powertrain is not tyre-limited, the throttle is the drive force over the powertrain's
    # force min(F_drive_max, P_max / v)
    net = line.F_drive_N - line.F_brake_N
    pt = np.minimum(car.F_drive_max, car.P_max / line.vx_mps)
    gentle = (net > 100) & (net < 0.5 * pt)
    assert gentle.sum() > 3
    np.testing.assert_allclose(line.throttle[gentle], net[gentle] / pt[gentle], rtol=1e-9)


SELF_DRIVE_JS = r"""
const fs = require('fs'), vm = require('vm');
globalThis.window = globalThis;
for (const f of ['physics.js', 'data.js', 'racing_line.js', 'sim.js']) vm.runInThisContext(fs.readFileSync(process.argv[1] + '/' + f, 'utf8'));
const sim = new MphubSim.Sim(window.mphubPhysics, MPHUB_DATA, MPHUB_RACING_LINE, {stale: MPHUB_DATA.line_stale});
while (sim.lapTimes.length < 1 && sim.t < 300) sim.step();
process.stdout.write(JSON.stringify({laps: sim.lapTimes, limits: sim.lapLimits, optimal: sim.optimalLap,
                                     onTrack: sim.lapsOnTrack}));
"""


def test_the_demo_self_drives_tum_racecars_berlin_line_within_half_a_percent_on_track(tmp_path):
    """The generated physics and the page's driver layer (sim.js, in node) lap Berlin with
    tum-racecar within 0.5 % of the optimiser's lap, its centre never more than 1 m past the
    optimiser's margin (the margin is half the car's 3.4 m width: it stays on the track)."""
    import json
    import shutil
    import subprocess

    from codegen import web
    from mphub_sym.cli.demo import racing_line_for
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is needed for the demo's JavaScript (the README's test command installs it)")
    doc, _ = racing_line_for(ocp.load_track("berlin_2018"), CARS["tum-racecar"], 3.0, label="tum-racecar")
    site = web.build(tmp_path / "demo", doc).parent
    out = subprocess.run([node, "-e", SELF_DRIVE_JS, str(site)], capture_output=True, text=True, timeout=600, check=True)
    res = json.loads(out.stdout)
    assert len(res["laps"]) == 1, res
    assert res["laps"][0] <= 1.005 * doc["lap_time_s"], (res["laps"][0], doc["lap_time_s"])
    assert res["limits"][0]["beyondMarginM"] < 1.0, res["limits"]
