"""Bad input refused by the library itself (not only by the command line): time steps, parameter
vectors, booleans, lap steps and interval counts, and an untrusted compile cache.

References: the admitted ranges documented with each check (``registry.check_dt``: 1e-6 to 0.1 s;
``ocp.check_lap_inputs``: 0.5–20 m and 20,000 intervals; ``CarParams`` field metadata) and the
ssh-like trust rule of ``mphub_sym.c_build`` (a cache folder or library that another user could
have written is never loaded).
"""
from __future__ import annotations

import os
import re
import stat

import numpy as np
import pytest

import mphub_sym as ms
import ocp
from mphub_sym import c_build
from codegen.c import Stepper
from mphub_sym import registry


@pytest.mark.parametrize("dt", [-1.0, 0.0, 1e-300, 9.9e-7, 0.1000001, 10.0, float("nan"), float("inf"), True, "0.004"])
@pytest.mark.parametrize("builder", [ms.car_step, registry.bridge_step, registry.coupled_step, ms.bicycle_step])
def test_a_time_step_outside_1_us_to_0_1_s_is_refused(builder, dt):
    with pytest.raises(ValueError, match="time step dt"):
        builder(dt)


def test_rollout_needs_a_positive_whole_number_of_steps_and_a_valid_dt():
    for n in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="n_steps"):
            ms.car_rollout(n)
    with pytest.raises(ValueError, match="time step dt"):
        ms.car_rollout(10, float("nan"))
    assert ms.car_step(0.1) is not None and ms.car_step(np.float64(0.004)) is not None
    assert ms.car_step(registry.MIN_DT) is not None


@pytest.mark.parametrize("field, value", [("m", True), ("mu", False), ("Cl", np.True_)])
def test_booleans_are_not_numbers(field, value):
    with pytest.raises(ValueError, match=rf"CarParams\.{field} must be a real number .* boolean"):
        ms.seed_car().replace(**{field: value})


@pytest.fixture(scope="module")
def stepper(tmp_path_factory):
    return Stepper(cache=tmp_path_factory.mktemp("c-cache"))


@pytest.mark.parametrize("field, value", [("m", -5.0), ("m", 0.0), ("Iz", float("nan")), ("tllt_f", 1.5),
                                          ("v_min", 100.0)])
def test_stepper_parameters_go_through_the_cars_own_checks(stepper, field, value):
    good = stepper.params
    p = good.copy()
    p[ms.CarParams.names().index(field)] = value
    with pytest.raises(ValueError, match=field):
        stepper.params = p
    assert np.array_equal(stepper.params, good), "a refused vector must leave the bound one in place"
    P = np.tile(good[:, None], (1, 5))
    P[:, 3] = p
    with pytest.raises(ValueError, match=rf"{field}.*column 3|v_min"):
        stepper.batch(np.zeros((6, 5)), np.zeros((3, 5)), P)


def test_check_vectors_agrees_with_construction_on_random_vectors():
    """The vectorised check refuses exactly what the dataclass refuses (one per-field rule,
    ``params._not_finite`` and ``params._outside``, applied to a float and to a row; the cross-field
    check and the vector handling are each path's own)."""
    rng = np.random.default_rng(5)
    base = ms.seed_car().vector()
    names = ms.CarParams.names()
    for _ in range(300):
        p = base.copy()
        i = rng.integers(len(names))
        factor = rng.choice([-1.0, 0.0, 0.5, 2.0, 1e3])
        with np.errstate(invalid="ignore"):       # 0 * inf for the unlimited fields: NaN, also refused
            p[i] = rng.choice([np.inf, np.nan]) if rng.random() < 0.2 else factor * (1 if rng.random() < 0.5 else base[i])
        try:
            ms.CarParams.from_vector(p)
            ok = True
        except ValueError:
            ok = False
        try:
            ms.CarParams.check_vectors(p)
            ok_vec = True
        except ValueError:
            ok_vec = False
        assert ok == ok_vec, (names[i], p[i])


@pytest.mark.parametrize("step, message", [(0.49, "between 0.5 m and 20 m"), (20.5, "between 0.5 m and 20 m"),
                                           (float("nan"), "between"), (True, "must be a number")])
def test_solve_lap_refuses_a_step_that_makes_the_lap_meaningless(step, message):
    with pytest.raises(ValueError, match=message):
        ocp.solve_lap(ocp.default_track(), ms.seed_car(), step_m=step)


@pytest.mark.parametrize("setting, error, message", [
    ({"tol": 0.0}, ValueError, r"tolerance must be a finite number > 0, got 0\.0"),
    ({"tol": float("nan")}, ValueError, "tolerance must be a finite number > 0, got nan"),
    ({"tol": float("inf")}, ValueError, "tolerance must be a finite number > 0, got inf"),
    ({"tol": "1e-6"}, ValueError, "tolerance must be a finite number > 0, got '1e-6'"),
    ({"degree": 0}, ValueError, "collocation degree must be a whole number from 1 to 9, got 0"),
    ({"compile": "no"}, TypeError, "compile must be True or False, got 'no'"),
    ({"warm_start": 3}, TypeError, "warm_start must be None, a LapResult, a RacingLine or the path .*got int"),
    ({"ipopt_options": [1]}, ValueError, r"ipopt_options: a dict of option names to values, got \[1\]"),
    ({"ipopt_options": {"ipopt.bogus": 1}}, ValueError, "ipopt_options: ipopt.bogus = 1: No such IPOPT option: bogus"),
    ({"ipopt_options": {"ipopt.tol": 1e-8, "ipopt.mu_strategy": "fast"}}, ValueError,
     'ipopt_options: ipopt.mu_strategy = \'fast\': Setting: "fast" is not a valid setting for Option: mu_strategy'),
    ({"ipopt_options": {"print_time": "x"}}, ValueError, "print_time = 'x': Illegal type for print_time"),
    ({"ipopt_options": {"ipopt.linear_solver": "ma27"}}, ValueError, "linear_solver = 'ma27': .*libhsl"),
    ({"ipopt_options": {"ipopt.linear_solver": "ma97"}}, ValueError, "linear_solver = 'ma97': .*libhsl"),
    ({"ipopt_options": {"ipopt.linear_solver": "ma97", "ipopt.hsllib": "libc.so.6"}}, ValueError,
     "linear_solver = 'ma97': 'libc.so.6' is not an HSL library with MA97 \\(no ma97_factor_d\\)"),
    ({"ipopt_options": {"ipopt.tol": float("nan")}}, ValueError, "ipopt.tol = nan: not a finite number"),
    ({"max_iter": 2 ** 31}, ValueError, "iteration limit max_iter must be a whole number between 0 and 100000, got 2147483648"),
    ({"max_iter": -1}, ValueError, "iteration limit max_iter must be a whole number between 0 and 100000, got -1"),
    ({"slip_limit": "no"}, TypeError, "slip_limit must be True or False, got 'no'"),
    ({"progress": 5}, TypeError, "progress must be a callable or None, got int 5"),
    ({"should_stop": 5}, TypeError, "should_stop must be a callable or None, got int 5"),
    ({"ipopt_options": {"ipopt.bound_push": float("inf")}}, ValueError, "ipopt.bound_push = inf: not a finite number"),
    ({"ipopt_options": {"ipopt.linear_solver": "ma57", "ipopt.hsllib": "/nowhere/libcoinhsl.so"}}, ValueError,
     "linear_solver = 'ma57': the HSL library '/nowhere/libcoinhsl.so' does not load"),
])
def test_solve_lap_refuses_solver_settings_ipopt_would_refuse_naming_them_before_any_work(setting, error, message,
                                                                                        monkeypatch):
    """Each used to end, after the NLP was built (or compiled), in CasADi's assertion, IPOPT's
    'Invalid options were detected' without the option's name, or an AttributeError; a NaN
    tolerance and ``compile="no"`` were accepted. The linear solver MA27 is IPOPT's but its HSL
    library is not in CasADi's wheel: IPOPT only finds that out when it solves, and for MA97 the
    trial solve ended the process with a segmentation fault."""
    from ocp.solver.transcription import RadauCollocation

    def no_work(*args, **kwargs):
        raise AssertionError("the NLP was built before the settings were checked")
    monkeypatch.setattr(RadauCollocation, "build", no_work)
    with pytest.raises(error, match=message):
        ocp.solve_lap("rounded_rectangle", ms.tum_racecar(), step_m=8.0, **setting)


def test_solver_settings_ipopt_accepts_pass_the_check():
    ocp.check_solver_settings(tol=1e-8, degree=3, compile=False, warm_start=None,
                              ipopt_options={"ipopt.mu_strategy": "monotone", "ipopt.max_iter": 5, "print_time": True})


def test_too_many_intervals_are_refused_with_the_memory_they_would_need():
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    R = 15_000 / (2 * np.pi)
    track = ocp.track_from_points(R * np.cos(t), R * np.sin(t), 6.0, 6.0, smoothing=0)
    with pytest.raises(ValueError, match=r"30,000 intervals.*about 4\.\d GB"):
        ocp.check_lap_inputs(track, ms.seed_car(), 0.5)
    assert ocp.check_lap_inputs(track, ms.seed_car(), 1.0) == 15_000


def test_a_magic_formula_without_a_peak_is_refused_by_the_lap_problem():
    car = ms.seed_car().replace(C_r=0.9)
    with pytest.raises(ValueError, match=r"rear tyre.*C = 0\.9 <= 1"):
        ocp.LapProblem(ocp.default_track(), car)


# ---------------------------------------------------------------- the compile cache
SOURCE = "double mphub_trust_probe(double x) { return 2.0 * x; }\n"


def test_a_new_cache_folder_is_private(tmp_path, monkeypatch):
    folder = tmp_path / "fresh" / "cache"
    path, _, built = c_build.compile_cached(SOURCE, "probe", c_build.BuildOptions(openmp=False), folder=folder)
    assert built and stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert stat.S_IMODE((tmp_path / "fresh").stat().st_mode) == 0o700       # the parents it made too
    from ocp.solver import line_cache
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "user-cache"))
    line_cache.store("k" * 64, {"schema": "x"})
    for p in (tmp_path / "user-cache", tmp_path / "user-cache" / "lines"):
        assert stat.S_IMODE(p.stat().st_mode) == 0o700, p
    assert not stat.S_IMODE(path.stat().st_mode) & 0o022


def test_a_cache_folder_others_can_write_is_refused(tmp_path):
    folder = tmp_path / "shared-cache"
    folder.mkdir()
    folder.chmod(0o777)
    with pytest.raises(c_build.CacheError, match="other users can write it"):
        c_build.compile_cached(SOURCE, "probe", c_build.BuildOptions(openmp=False), folder=folder)


def test_a_planted_library_is_not_loaded(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    opts = c_build.BuildOptions(openmp=False)
    path, key, _ = c_build.compile_cached(SOURCE, "probe", opts, folder=folder)
    path.chmod(0o777)                                   # writable by anyone: refused
    with pytest.raises(c_build.CacheError, match="other users can write it"):
        c_build.compile_cached(SOURCE, "probe", opts, folder=folder)
    path.chmod(0o700)
    assert c_build.compile_cached(SOURCE, "probe", opts, folder=folder)[2] is False   # trusted again
    owner = path.stat().st_uid
    monkeypatch.setattr(os, "getuid", lambda: owner + 1)   # as seen by another user
    with pytest.raises(c_build.CacheError, match="belongs to another user"):
        c_build.compile_cached(SOURCE, "probe", opts, folder=folder)


@pytest.mark.parametrize("track", [42, None, ["rounded_rectangle"], b"rounded_rectangle"])
def test_entry_points_that_take_a_track_refuse_other_types_naming_the_accepted_ones(track):
    for call in (lambda: ocp.solve_lap(track, ms.seed_car(), step_m=10),
                 lambda: ocp.check_lap_inputs(track, ms.seed_car(), 10),
                 lambda: ocp.LapProblem(track, ms.seed_car())):
        with pytest.raises(TypeError, match=r"track must be a Track or a circuit's name \(str"):
            call()


def test_a_circuits_name_is_accepted_wherever_a_track_is():
    from ocp.formats.circuits import corner_spans
    track = ocp.load_track("rounded_rectangle")
    assert ocp.check_lap_inputs("rounded_rectangle", ms.seed_car(), 10) == ocp.check_lap_inputs(track, ms.seed_car(), 10)
    assert ocp.LapProblem("rounded_rectangle", ms.seed_car()).track.length == track.length
    assert corner_spans("rounded_rectangle") == corner_spans(track)
    result = ocp.solve_lap("rounded_rectangle", ms.seed_car(), step_m=20, max_iter=0, compile=False)
    assert result.track.name == track.name and result.iterations == 0


def test_sensitivities_refuse_what_is_not_a_lap_result():
    with pytest.raises(TypeError, match="must be a LapResult"):
        ocp.sensitivities("rounded_rectangle")


# ---------------------------------------------------------------- telemetry and re-simulation
@pytest.fixture(scope="module")
def short_lap():
    return ocp.solve_lap("rounded_rectangle", ms.tum_racecar(), step_m=8.0)


@pytest.mark.parametrize("rate, length, message", [
    (-5.0, None, "telemetry rate must be a number of Hz > 0 and at most 10000, got -5.0"),
    (float("nan"), None, "telemetry rate must be a number of Hz > 0 and at most 10000, got nan"),
    (0.0, None, "got 0.0"), (2e4, None, "got 20000.0"), (True, None, "got True"),
    (100.0, float("nan"), "track length must be a finite number of m > 0, got nan"),
    (100.0, -1.0, "got -1.0"),
])
def test_telemetry_refuses_a_rate_or_length_it_cannot_sample_naming_it(short_lap, rate, length, message):
    """A negative rate gave no samples (an empty file), NaN NumPy's "cannot convert float NaN to
    integer"; the upper bound is the command line's (``mphub lap --rate``, which also keeps the
    rate above 1 Hz)."""
    from ocp.output.telemetry import time_channels
    with pytest.raises(ValueError, match=message):
        time_channels(short_lap.racing_line, rate, short_lap.track.length if length is None else length)


def test_telemetry_needs_a_racing_line_and_an_existing_folder(short_lap, tmp_path):
    from ocp.output.telemetry import time_channels, write_telemetry
    with pytest.raises(TypeError, match="sampled from a RacingLine .*got LapResult"):
        time_channels(short_lap, 100.0, short_lap.track.length)
    with pytest.raises(NotADirectoryError, match="is not an existing folder"):
        write_telemetry(short_lap.racing_line, 100.0, short_lap.track.length, tmp_path / "missing")
    assert not (tmp_path / "missing").exists()
    assert set(write_telemetry(short_lap.racing_line, 1.0, short_lap.track.length, tmp_path)) == \
        {"telemetry.csv", "telemetry.mf4"}


@pytest.mark.parametrize("name, content", [("telemetry.csv", b"my own log\n"), ("telemetry.mf4", b"MDF     4.10 mine"),
                                           ("telemetry.csv", None)])
def test_telemetry_keeps_a_users_file_of_its_names_and_replaces_its_own(short_lap, tmp_path, name, content):
    """``write_telemetry`` replaced whatever ``telemetry.csv`` / ``.mf4`` the folder held (a user's
    own log, another program's MDF file, a folder of that name)."""
    from ocp.output.telemetry import write_telemetry
    line, length = short_lap.racing_line, short_lap.track.length
    mine = tmp_path / name
    if content is None:
        mine.mkdir()
    else:
        mine.write_bytes(content)
    with pytest.raises(FileExistsError, match=f"{name} is not a telemetry file this project wrote: it is kept"):
        write_telemetry(line, 1.0, length, tmp_path)
    assert (mine.is_dir() if content is None else mine.read_bytes() == content)
    other = tmp_path / "other"
    other.mkdir()
    first = {n: p.read_bytes() for n, p in write_telemetry(line, 1.0, length, other).items()}
    again = write_telemetry(line, 2.0, length, other)          # its own files: replaced
    assert all(again[n].read_bytes() != first[n] for n in first)


def test_resimulate_names_what_it_drives():
    with pytest.raises(TypeError, match="resimulate drives a solved lap: a LapResult .*got int"):
        ocp.resimulate(3)


@pytest.mark.parametrize("reader, message", [
    (lambda p: ms.load_car_toml(p), "car file {p} is not a regular file"),
    (lambda p: ms.car_by_name(str(p)), "car file {p} is not a regular file"),
    (lambda p: ocp.load_racing_line(p), "racing line {p} is not a regular file"),
    (lambda p: ocp.RacingLine.from_json(p), "racing line {p} is not a regular file"),
    (lambda p: ocp.solve_lap("rounded_rectangle", ms.seed_car(), step_m=8.0, warm_start=p),
     "racing line {p} is not a regular file"),
    (lambda p: __import__("ocp.studies.sweep.spec", fromlist=["x"]).read_spec_file(p),
     "sweep file {p} is not a regular file"),
])
def test_the_api_refuses_a_fifo_or_an_oversized_file_as_an_input_unread(tmp_path, reader, message):
    """A FIFO given as a car, racing-line or sweep file blocked the reader for ever (the CLI
    refused it, the Python API did not), and /dev/zero filled the memory."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(Exception, match=re.escape(message.format(p=fifo))):
        reader(fifo)
    big = tmp_path / "big"
    with open(big, "wb") as f:
        f.truncate(600 * 2 ** 20)                      # sparse: larger than any input of these kinds
    with pytest.raises(Exception, match=r"big is 600\.0 MiB, larger than any"):
        reader(big)


def test_an_empty_car_or_racing_line_name_is_refused_as_empty():
    with pytest.raises(ValueError, match="the car's name is empty"):
        ms.car_by_name("")
    with pytest.raises(ValueError, match="car file is empty: name a file"):
        ms.load_car_toml("")
    with pytest.raises(ValueError, match="racing line is empty: name a file"):
        ocp.load_racing_line("")


@pytest.mark.parametrize("args, message", [
    ({"result": None}, "result must be a LapResult .*got NoneType"),
    ({"out_dir": None}, "out_dir must be a folder's path, got NoneType None"),
    ({"plots": "no"}, "plots must be True or False, got 'no'"),
    ({"extra_summary": 5}, "extra_summary must be None or a dict, got int"),
])
def test_write_outputs_refuses_what_it_cannot_write_before_any_work(tmp_path, monkeypatch, args, message):
    """None as the result ended in an AttributeError, None as the folder in a TypeError inside the
    folder check, plots="no" drew the plots and a number as extra_summary failed after the files
    were staged."""
    from ocp.output import lap_files
    lap = ocp.solve_lap("rounded_rectangle", ms.seed_car(), step_m=8.0)

    def no_work(*a, **k):
        raise AssertionError("files were written before the arguments were checked")
    monkeypatch.setattr(lap_files, "check_lap_folder", no_work)
    kwargs = {"result": lap, "out_dir": tmp_path / "out", **args}
    with pytest.raises(TypeError, match=message):
        ocp.write_outputs(kwargs.pop("result"), kwargs.pop("out_dir"), **kwargs)
