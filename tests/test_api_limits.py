"""Bad numeric input to the public Python API is refused up front, with one line naming the
argument, its value and the admitted range: never a hang, unbounded memory, a traceback from
NumPy's or CasADi's internals, or a silently NaN or empty result.

References: the ranges documented with each check (``mphub_sym.registry.check_counts`` and
``check_dt``, ``mphub_sym.simulate.check_car_state``, ``ocp.solver.checks.RESIM_GAINS``,
``ocp.solver.ggv.MAX_LATERAL``/``MAX_SPEEDS`` shared with ``mphub ggv``, ``codegen.c.MAX_THREADS``,
``codegen.web.STEER_TABLE_MAX_SPEED_MPS``).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import mphub_sym as ms
from mphub_sym import registry


# ---------------------------------------------------------------- viaduct counts (one checker)
COUNT = {"n_modes": "n_modes .*between 1 and 100", "n_spans": "n_spans .*between 1 and 10",
         "n_points": "n_points .*between 2 and 101"}


@pytest.mark.parametrize("builder, option, value, error", [
    (ms.bridge_rhs, "n_modes", 100000, ValueError),
    (ms.bridge_rhs, "n_modes", 0, ValueError),
    (ms.bridge_rhs, "n_modes", -1, ValueError),
    (ms.bridge_rhs, "n_spans", -3, ValueError),
    (ms.bridge_rhs, "n_modes", 2.5, TypeError),
    (ms.bridge_rhs, "n_modes", "6", TypeError),
    (ms.bridge_rhs, "n_modes", None, TypeError),
    (ms.bridge_rhs, "n_spans", True, TypeError),
    (ms.bridge_response, "n_points", 10 ** 7, ValueError),
    (ms.bridge_response, "n_points", 1, ValueError),
    (ms.bridge_response, "n_points", 0, ValueError),
    (ms.bridge_response, "n_points", -5, ValueError),
    (ms.bridge_response, "n_points", 21.0, TypeError),
    (registry.viaduct_outputs, "n_modes", 0, ValueError),
    (ms.coupled_step, "n_spans", 10 ** 5, ValueError),
    (ms.coupled_step, "n_modes", 101, ValueError),
    (ms.bridge_step, "n_spans", 0, ValueError),
])
def test_viaduct_builders_take_whole_counts_in_their_range(builder, option, value, error):
    """``n_modes = 100000`` and ``coupled_step(n_spans=10**5)`` did not return, ``n_points = 1``
    gave a symbolic 0/0 (NaN), 0 an empty model, -1 a CasADi sparsity assertion, 2.5 SWIG's
    NotImplementedError."""
    with pytest.raises(error, match=rf"{COUNT[option]}, got {value!r}"):
        builder(**{option: value})


def test_a_response_of_too_many_mode_shapes_is_refused_naming_the_product():
    with pytest.raises(ValueError, match=r"n_modes x n_spans x n_points must be at most 21,000 .*"
                                         r"got 100 x 10 x 22 = 22,000"):
        ms.bridge_response(100, 10, 22)


def test_viaduct_counts_at_their_limits_build():
    assert ms.bridge_response(n_modes=1, n_spans=1, n_points=2).size_out(0) == (2, 1)
    assert ms.bridge_rhs(n_modes=registry.MAX_MODES, n_spans=1).size1_in(0) == 2 * registry.MAX_MODES
    assert ms.bridge_rhs(np.int64(6), 3) is ms.bridge_rhs()


# ---------------------------------------------------------------- a time step is a real number
@pytest.mark.parametrize("dt", [np.array([0.004]), np.array(0.004), ca.DM(0.004), ca.MX.sym("dt"),
                                ca.SX.sym("dt"), [0.004], None, "0.004", True])
@pytest.mark.parametrize("builder", [ms.car_step, registry.car_ocp_step, ms.bicycle_step, ms.bridge_step,
                                     ms.coupled_step])
def test_a_time_step_that_is_not_a_real_number_is_a_type_error(builder, dt):
    """An array gave lru_cache's 'unhashable type', a DM SWIG's NotImplementedError, an MX symbol
    'to_double', an SX symbol a misleading 'got nan s'."""
    with pytest.raises(TypeError, match=r"time step dt must be a real number between 1e-06 s and 0.1 s, got "):
        builder(dt)


def test_rollout_refuses_an_array_step_by_name():
    with pytest.raises(TypeError, match="time step dt must be a real number"):
        ms.rollout(np.zeros(6), np.zeros((3, 5)), ms.seed_car(), dt=np.array([0.004]))


def test_equal_steps_of_any_real_type_share_one_function():
    assert ms.car_step(np.float64(0.004)) is ms.car_step(0.004) is ms.car_step()
    assert ms.car_rollout(np.int64(4), dt=0.004) is ms.car_rollout(4)


# ---------------------------------------------------------------- states no car is in
@pytest.mark.parametrize("x0, message", [
    ([0, 0, 0, 1e6, 0, 0], r"speed sqrt\(vx\^2 \+ vy\^2\) must be at most 400 m/s, got 1e\+06 m/s"),
    ([0, 0, 0, -1e6, 0, 0], r"at most 400 m/s, got 1e\+06 m/s \(vx = -1e\+06"),
    ([0, 0, 0, 300, 300, 0], r"at most 400 m/s, got 424\.264 m/s"),
    ([0, 0, 0, 20, 0, 1e6], r"yaw rate r must be between -20 and 20 rad/s, got 1e\+06 rad/s"),
    ([0, 0, 0, 20, 0, -25], r"yaw rate r must be between -20 and 20 rad/s, got -25 rad/s"),
])
def test_rollout_refuses_a_state_no_car_is_in(x0, message):
    """``x0`` with ``vx = 1e6`` (or ``r = 1e6``) returned a trajectory of NaNs."""
    with pytest.raises(ValueError, match=r"x0 = \[X, Y, psi, vx, vy, r\]: .*" + message):
        ms.rollout(x0, np.zeros((3, 5)), ms.seed_car())


def test_rollout_at_the_limits_of_the_state_stays_finite():
    X = ms.rollout([0, 0, 0, 400.0, 0, 20.0], np.zeros((3, 250)), ms.seed_car())
    assert np.isfinite(X).all()


def test_rollout_names_the_first_step_where_the_trajectory_turns_non_finite(monkeypatch):
    from mphub_sym import simulate

    def diverging(n_steps, dt):
        def run(x0, U, p):
            X = np.tile(np.asarray(x0, float)[:, None], (1, n_steps))
            X[3, 6:] = np.inf
            X[4, 7:] = np.nan
            return X
        return run

    monkeypatch.setattr(simulate, "car_rollout", diverging)
    with pytest.raises(ValueError, match=r"becomes non-finite at step 7 of 10 \(t = 0.028 s\)"):
        ms.rollout([0, 0, 0, 20, 0, 0], np.zeros((3, 10)), ms.seed_car())


@pytest.fixture(scope="module")
def stepper(tmp_path_factory):
    from codegen.c import Stepper
    return Stepper(cache=tmp_path_factory.mktemp("c-cache"))


@pytest.mark.parametrize("x, u, message", [
    ([0, 0, 0, 1e6, 0, 0], [0, 0, 0], r"x = \[X, Y, psi, vx, vy, r\]: the speed .* at most 400 m/s, got 1e\+06"),
    ([0, 0, 0, 20, 0, 100], [0, 0, 0], r"yaw rate r must be between -20 and 20 rad/s, got 100"),
    ([0, 0, 0, np.nan, 0, 0], [0, 0, 0], r"x = \[X, Y, psi, vx, vy, r\] contains a non-finite value nan at index \(3,\)"),
    ([np.inf, 0, 0, 20, 0, 0], [0, 0, 0], r"non-finite value inf at index \(0,\)"),
    ([0, 0, 0, 20, 0, 0], [0, np.nan, 0], r"u contains a non-finite value nan at index \(1,\)"),
])
def test_the_compiled_step_checks_its_state_like_rollout(stepper, x, u, message):
    """The generated C returned finite junk at ``vx = 1e6`` and NaN, silently, for a NaN state."""
    with pytest.raises(ValueError, match=message):
        stepper.step(np.array(x, float), np.array(u, float))


def test_the_compiled_rollout_and_batch_check_their_states(stepper):
    with pytest.raises(ValueError, match=r"x0 = .*speed .*at most 400 m/s"):
        stepper.rollout([0, 0, 0, 1e6, 0, 0], np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"U contains a non-finite value nan at index \(2, 0\)"):
        stepper.rollout([0, 0, 0, 20, 0, 0], np.vstack([np.zeros((2, 3)), [np.nan, 0, 0]]))
    X = np.tile(np.array([0, 0, 0, 20.0, 0, 0])[:, None], (1, 4))
    X[5, 2] = 50.0
    with pytest.raises(ValueError, match=r"X column 2 = .*yaw rate r .*got 50 rad/s"):
        stepper.batch(X, np.zeros((3, 4)))
    assert np.isfinite(stepper.step(np.array([0, 0, 0, 20.0, 0, 0]), np.zeros(3))).all()


# ---------------------------------------------------------------- generated C: threads, prefix, car
@pytest.mark.parametrize("threads, error, message", [
    (-1, ValueError, "-1"), (0, ValueError, "0"), (10 ** 6, ValueError, "1000000"),
    (2.5, TypeError, "2.5"), ("2", TypeError, "'2'"), (True, TypeError, "True"),
])
def test_stepper_threads_are_a_whole_number_from_1_to_the_cap_refused_before_compiling(tmp_path, threads, error,
                                                                                      message):
    from codegen.c import Stepper
    with pytest.raises(error, match=r"threads \(OpenMP threads of the batch\) must be a whole number between 1 "
                                    rf"and 1024, got {message} \(or None"):
        Stepper(threads=threads, cache=tmp_path)
    assert not any(tmp_path.iterdir()), "refused before compiling"


def test_stepper_threads_can_be_set_within_the_cap(stepper):
    from codegen.c import MAX_THREADS
    compiled = stepper.compiled
    compiled.threads = MAX_THREADS
    compiled.threads = None
    assert compiled.threads == 0
    with pytest.raises(ValueError, match="threads"):
        compiled.threads = -4
    assert compiled.threads == 0


@pytest.mark.parametrize("prefix, error", [("a b;", ValueError), ("a_b_", ValueError), ("a__b", ValueError),
                                           ("_x", ValueError), ("1x", ValueError), ("", ValueError),
                                           ("x" * 49, ValueError), (5, TypeError)])
def test_a_c_prefix_must_be_an_identifier_casadi_accepts(prefix, error):
    """``prefix="a b;"`` failed CasADi's code_generator assertion ``Function::check_name``."""
    from codegen import c
    with pytest.raises(error, match="the C prefix must be"):
        c.generate("car_step", prefix=prefix)


def test_a_valid_prefix_names_the_symbols():
    from codegen import c
    assert "int my_car_call(" in c.generate("car_step", prefix="my_car").source


@pytest.mark.parametrize("car", [5, "seed", ms.seed_bridge()])
def test_generate_names_car_when_it_is_not_a_car(car):
    """``car=5`` was an ``AttributeError`` ('int' object has no attribute 'vector')."""
    from codegen import c
    with pytest.raises(TypeError, match=rf"car must be a CarParams \(or None for the seed car\), got {type(car).__name__}"):
        c.generate("car_step", car=car)


def test_a_car_label_cannot_close_the_c_comment():
    from codegen import c
    example = c.generate("car_step", car_label="x */ int oops; /*").example
    assert "* / int oops" in example and "x */" not in example


# ---------------------------------------------------------------- the page's steer-limit table
@pytest.mark.parametrize("v_mps, error, message", [
    ([float("nan")], ValueError, "got nan m/s"), ([0.0], ValueError, "got 0 m/s"),
    ([-10.0], ValueError, "got -10 m/s"), ([1e9], ValueError, r"got 1e\+09 m/s"),
    ([20.0, float("inf")], ValueError, "got inf m/s"),
    ("20", TypeError, "got '20'"), ([True], TypeError, r"got \[True\]"), ([], TypeError, r"got \[\]"),
    ([[10.0]], TypeError, r"got \[\[10.0\]\]"),
])
def test_steer_limit_table_takes_speeds_above_0_up_to_20_mps_above_v_max(v_mps, error, message):
    """NaN gave ``[0.6]``, 0 and -10 m/s gave values, 1e9 m/s a ZeroDivisionError, ``"20"`` a raw
    TypeError."""
    from codegen import web
    rng = r"each speed of v_mps must be a finite number in \(0, 110\] m/s, " if error is ValueError else \
        "v_mps must be a speed or a list of speeds in m/s, "
    with pytest.raises(error, match=rng + message):
        web.steer_limit_table(ms.seed_car(), v_mps=v_mps)


def test_steer_limit_tables_default_speeds_are_all_admitted():
    from codegen import web
    table = web.steer_limit_table(ms.seed_car())
    assert table["v_mps"][0] == 0.5 and table["v_mps"][-1] == ms.seed_car().v_max + 20
    assert table["delta_rad"][0] == ms.seed_car().delta_max
    assert web.steer_limit_table(ms.seed_car(), v_mps=110.0)["v_mps"] == [110.0]
    with pytest.raises(ValueError, match=r"in \(0, 110\] m/s, got 110.5 m/s \(a moving car, at most 20 m/s above its "
                                         r"v_max 90 m/s and 400 m/s\)"):
        web.steer_limit_table(ms.seed_car(), v_mps=110.5)


# ---------------------------------------------------------------- the g-g-V envelope's counts
@pytest.mark.parametrize("speeds, n_lateral, error, message", [
    ([20.0], 10 ** 9, ValueError, r"n_lateral \(lateral points per speed\) must be a whole number between 3 and "
                                  r"400, got 1000000000 \(as mphub ggv --points\)"),
    ([20.0], 401, ValueError, "between 3 and 400, got 401"),
    ([20.0], 2, ValueError, "between 3 and 400, got 2"),
    ([20.0], 9.0, TypeError, "between 3 and 400, got 9.0"),
    ([20.0], True, TypeError, "between 3 and 400, got True"),
    (list(np.linspace(2.0, 60.0, 201)), 9, ValueError, r"at most 200 speeds \(as mphub ggv --speeds\), got 201"),
    ("20", 9, TypeError, "speeds must be a speed or a list of speeds in m/s, got '20'"),
    ([True], 9, TypeError, r"speeds must be numbers in m/s, got True in \[True\]"),
    ([20.0, "30"], 9, TypeError, r"speeds must be numbers in m/s, got '30'"),
    ([[20.0], [30.0, 40.0]], 9, TypeError, r"speeds must be numbers in m/s, got \[20.0\]"),
    ([[20.0, 30.0]], 9, TypeError, "speeds must be a speed or a list of speeds"),
])
def test_ggv_envelope_refuses_counts_and_speeds_before_any_work(speeds, n_lateral, error, message):
    """``n_lateral=10**9`` allocated GBs, a string or a bool was read as a speed (``"20"``, 1 m/s)."""
    import ocp
    from ocp.solver import ggv
    with pytest.raises(error, match=message):
        ocp.ggv_envelope(ms.tum_racecar(), speeds, n_lateral=n_lateral)
    if error is ValueError:
        with pytest.raises(ggv.GGVError):
            ocp.ggv_envelope(ms.tum_racecar(), speeds, n_lateral=n_lateral)


def test_mphub_ggv_caps_its_counts_with_the_librarys_constants():
    import argparse

    from mphub_sym.cli import ggv as cli_ggv
    from ocp.solver import ggv
    parser = argparse.ArgumentParser()
    cli_ggv.add_arguments(parser)
    points = next(a for a in parser._actions if a.dest == "points")
    assert points.type(str(ggv.MAX_LATERAL)) == ggv.MAX_LATERAL
    with pytest.raises(argparse.ArgumentTypeError, match=f"between 3 and {ggv.MAX_LATERAL}"):
        points.type(str(ggv.MAX_LATERAL + 1))
    assert cli_ggv.speed_range(f"10:60:{ggv.MAX_SPEEDS}")[2] == ggv.MAX_SPEEDS
    with pytest.raises(argparse.ArgumentTypeError, match=f"between 1 and {ggv.MAX_SPEEDS}"):
        cli_ggv.speed_range(f"10:60:{ggv.MAX_SPEEDS + 1}")


# ---------------------------------------------------------------- checks of a solved lap
@pytest.fixture(scope="module")
def tiny_lap():
    import ocp
    return ocp.solve_lap("rounded_rectangle", ms.seed_car(), step_m=8.0)


@pytest.mark.parametrize("options, error, message", [
    ({"k_v": -1.0, "max_factor": 1e6}, ValueError, r"the gain k_v must be a finite number between 0 1/s and 100 1/s, "
                                                   r"got -1 1/s"),
    ({"max_factor": 1e6}, ValueError, r"max_factor must be a finite number between 1 and 10, got 1e\+06"),
    ({"max_factor": float("nan")}, ValueError, "max_factor must be a finite number between 1 and 10, got nan"),
    ({"max_factor": 0.0}, ValueError, "max_factor .* got 0 "),
    ({"max_factor": -1.0}, ValueError, "max_factor .* got -1 "),
    ({"k_xi": float("nan")}, ValueError, "the gain k_xi must be a finite number between 0 rad/rad and 10 rad/rad, got nan"),
    ({"k_xi": -0.5}, ValueError, "the gain k_xi .* got -0.5 rad/rad"),
    ({"k_n": float("inf")}, ValueError, "the gain k_n .* got inf 1/s"),
    ({"k_r": 5.0}, ValueError, "the gain k_r must be a finite number between 0 s and 2 s, got 5 s"),
    ({"k_n": "1.5"}, TypeError, "the gain k_n must be a real number between 0 1/s and 100 1/s, got '1.5'"),
    ({"k_v": None}, TypeError, "the gain k_v must be a real number .* got None"),
    ({"max_factor": True}, TypeError, "max_factor must be a real number between 1 and 10, got True"),
])
def test_resimulate_refuses_gains_and_time_limits_outside_their_ranges(tiny_lap, options, error, message):
    """``k_v=-1, max_factor=1e6`` never finished (memory grew ~1.5 MB/s); a NaN or non-positive
    ``max_factor`` or a NaN gain returned ``lap_time_s = None`` silently; ``k_n="1.5"`` a raw
    TypeError in checks.py."""
    import ocp
    with pytest.raises(error, match=message):
        ocp.resimulate(tiny_lap, **options)


@pytest.mark.parametrize("substeps, error, message", [
    (10 ** 6, ValueError, "got 1000000"), (0, ValueError, "got 0"), (-1, ValueError, "got -1"),
    (257, ValueError, "got 257"), (2.7, TypeError, "got 2.7"), ("4", TypeError, "got '4'"),
    (True, TypeError, "got True"),
])
@pytest.mark.parametrize("check", ["interval_defects", "time_domain_defects"])
def test_defects_take_a_whole_number_of_substeps_from_1_to_256(tiny_lap, check, substeps, error, message):
    """``substeps=10**6`` hung, 0 was a ZeroDivisionError, -1 a CasADi sparsity assertion, 2.7 and
    ``"4"`` were silently rounded."""
    from ocp.solver import checks
    with pytest.raises(error, match=r"substeps \(RK4 steps per interval\) must be a whole number between 1 and 256, "
                                    + message):
        getattr(checks, check)(tiny_lap, substeps=substeps)


@pytest.mark.parametrize("check", ["interval_defects", "time_domain_defects"])
def test_defects_need_a_solved_lap(check):
    """``interval_defects(None)`` was an AttributeError."""
    from ocp.solver import checks
    with pytest.raises(TypeError, match=rf"{check} checks a solved lap: a LapResult \(ocp.solve_lap\), got NoneType"):
        getattr(checks, check)(None)


def test_defects_and_resimulation_at_admitted_settings_run(tiny_lap):
    import ocp
    assert ocp.interval_defects(tiny_lap, substeps=np.int64(1))["relative"] >= 0
    assert ocp.resimulate(tiny_lap, k_xi=0.0, k_n=0, k_r=0.05, k_v=np.float64(2.0), max_factor=1).max_offset_error_m >= 0
