"""``mphub optimize`` and ``ocp.optimize_setup``: free setup parameters as decision variables."""
import json

import numpy as np
import pytest

import mphub_sym as ms
import ocp
from mphub_sym.cli import main
from ocp.studies.optimize import check_free, optimize_setup
from ocp.studies.optimize_output import resume_point, write_optimum

STEP = 8.0
FREE = {"wing": (0.0, 1.0), "brake_split_f": (0.4, 0.8)}
CAR = ms.tum_racecar()


@pytest.mark.parametrize("free, words", [
    (["wing=0:1", "wingz=0:1"], "--free: unknown car parameter 'wingz'; did you mean 'wing'?"),
    (["mu=1:2"], "--free: mu is a model parameter, not a setup one"),
    (["rho=1:2"], "--free: rho is an environment parameter, not a setup one"),
    (["brake_split_f=0.5:1.2"], "--free: brake_split_f=0.5:1.2: 1.2 - is outside the field's range [0, 1]"),
    (["wing=0.6:0.6"], "--free: wing=0.6:0.6: LO must be below HI"),
    (["wing=0.8:0.2"], "--free: wing=0.8:0.2: LO must be below HI"),
    (["wing=0to1"], "'wing=0to1' is not NAME=LO:HI"),
])
def test_bad_free_parameters_are_refused_in_one_line_before_any_work(free, words, tmp_path, capsys):
    out = tmp_path / "out"
    args = ["optimize", "--track", "rounded_rectangle", "--car", "tum-racecar", "--step", "8", "--out", str(out)]
    for f in free:
        args += ["--free", f]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_weights_must_match_the_tracks(tmp_path, capsys):
    args = ["optimize", "--track", "rounded_rectangle", "--track", "default", "--weights", "1", "--free", "wing=0:1",
            "--car", "tum-racecar", "--out", str(tmp_path / "o")]
    assert main(args) == 2
    assert "--weights 1: 1 weights for 2 tracks" in capsys.readouterr().err


def test_wing_needs_an_aero_map():
    bare = CAR.replace(**{k: 0.0 for k in ms.params.AERO_MAP_FIELDS})
    with pytest.raises(ValueError, match="the car has no aero map"):
        check_free({"wing": (0, 1)}, bare)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("opt") / "out"
    args = ["optimize", "--track", "rounded_rectangle", "--car", "tum-racecar", "--step", str(STEP), "--quiet",
            "--out", str(out)] + [a for n, (lo, hi) in FREE.items() for a in ("--free", f"{n}={lo}:{hi}")]
    assert main(args) == 0
    return out


def test_optimize_json_follows_its_schema(cli_run):
    doc = json.loads((cli_run / "optimize.json").read_text())
    assert doc["schema"] == "mphub.optimize/1" and doc["converged"] is True
    assert set(doc["free"]) == set(FREE)
    for name, v in doc["free"].items():
        assert {"lo", "hi", "start", "optimum", "dT_dp"} <= set(v) and v["lo"] <= v["optimum"] <= v["hi"]
    (t,) = doc["tracks"]
    assert t["track"] == "rounded_rectangle" and t["weight"] == 1.0
    assert t["lap_time_s_optimum"] < t["lap_time_s_start"]
    assert doc["objective_s"] == pytest.approx(t["lap_time_s_optimum"], abs=1e-12)
    for f in ("car.toml", "optimize_gain.png", "laps/rounded_rectangle/racing_line.json"):
        assert (cli_run / f).is_file(), f


def test_a_separate_mphub_lap_of_car_toml_reproduces_the_optimum_lap_time(cli_run, tmp_path, capsys):
    doc = json.loads((cli_run / "optimize.json").read_text())
    car = ms.params.load_car_toml(cli_run / "car.toml")
    for name, v in doc["free"].items():
        assert getattr(car, name) == pytest.approx(v["optimum"], rel=1e-12)
    assert main(["lap", "--track", "rounded_rectangle", "--car", str(cli_run / "car.toml"), "--step", str(STEP),
                 "--quiet", "--no-plots", "--out", str(tmp_path / "lap")]) == 0
    lap = json.loads((tmp_path / "lap" / "summary.json").read_text())["lap_time_s"]
    assert lap == pytest.approx(doc["tracks"][0]["lap_time_s_optimum"], abs=2e-3)


def test_the_joint_nlps_own_lap_is_the_optimum_cars_lap_and_beats_the_start():
    """The parameters as NLP variables: the joint solution's lap time is the plain lap of the car
    it chose (re-solved), and it is faster than the start car's lap."""
    opt = optimize_setup("rounded_rectangle", CAR, FREE, step_m=STEP)
    assert opt.method == "joint" and opt.converged
    assert opt.joint_lap_time_s == pytest.approx(opt.laps[0].lap_time_s, abs=2e-3)
    assert opt.laps[0].lap_time_s < opt.start_laps[0].lap_time_s - 5e-3


def test_an_interrupted_search_keeps_its_best_point_and_a_rerun_continues_from_it(tmp_path):
    """Stopped in the optimum car's own lap (after the joint NLP): the joint NLP's optimum is the best
    point found, kept as unconverged, and a re-run starts from it. (Stopped inside the joint NLP,
    the best point is the start car's: its lap is the least infeasible iterate.)"""
    stages = []

    def progress(info):
        stages.append(str(info.get("stage", "")))

    def stop():
        return any(st.startswith("the optimum car's lap") for st in stages)

    opt = optimize_setup("rounded_rectangle", CAR, FREE, step_m=STEP, should_stop=stop, progress=progress)
    assert opt.stopped and not opt.converged
    where = write_optimum(opt, tmp_path / "out", "tum-racecar", plots=False)
    assert where == tmp_path / "out" / "unconverged"
    start = resume_point(tmp_path / "out", list(FREE))
    assert start == {n: v["optimum"] for n, v in opt.free.items()}
    assert start != {n: getattr(CAR, n) for n in FREE}        # it moved before it was stopped
    assert resume_point(tmp_path / "out", ["wing"]) is None  # another set of free parameters starts afresh


# --- the checks of the optimum on two short circuits (a 5 x 5 sweep each: slow) -------------------
TRACKS = ["rounded_rectangle", "default"]


def _sweep(track):
    """The lap times of the 5 x 5 grid of the box (warm-started along the grid)."""
    prev, times = None, []
    for w in np.linspace(*FREE["wing"], 5):
        for b in np.linspace(*FREE["brake_split_f"], 5):
            prev = ocp.solve_lap(track, CAR.replace(wing=w, brake_split_f=b), step_m=STEP, warm_start=prev)
            assert prev.success
            times.append(prev.lap_time_s)
    return np.array(times)


@pytest.fixture(scope="module", params=TRACKS)
def optima(request):
    starts = [None, {"wing": 0.1, "brake_split_f": 0.75}, {"wing": 0.9, "brake_split_f": 0.45}]
    return request.param, [optimize_setup(request.param, CAR, FREE, step_m=STEP, start=s) for s in starts]


@pytest.mark.slow
def test_the_optimum_is_no_worse_than_the_best_point_of_a_5x5_sweep(optima):
    track, opts = optima
    assert opts[0].converged
    assert opts[0].objective_s <= _sweep(track).min() + 1e-3


@pytest.mark.slow
def test_three_starts_reach_the_same_lap_time(optima):
    _, opts = optima
    times = [o.objective_s for o in opts]
    assert all(o.converged for o in opts) and max(times) - min(times) <= 2e-3, times


@pytest.mark.slow
def test_an_interior_optimum_has_no_slope_left(optima):
    """Reference: a minimum inside its bounds is stationary, dT/dp (HI - LO) within 2e-3 s."""
    _, opts = optima
    interior = 0
    for name, v in opts[0].free.items():
        span = v["hi"] - v["lo"]
        if v["lo"] + 1e-3 * span < v["optimum"] < v["hi"] - 1e-3 * span:
            interior += 1
            assert abs(v["dT_dp"]) * span <= 2e-3, (name, v)
    assert interior >= 1


@pytest.mark.slow
def test_the_outer_method_on_two_tracks_agrees_with_the_weighted_joint_laps():
    """Two tracks under L-BFGS-B on the exact sensitivities; one track's outer optimum agrees with
    the joint NLP's (two methods, one answer)."""
    joint = optimize_setup("rounded_rectangle", CAR, FREE, step_m=STEP)
    outer = optimize_setup("rounded_rectangle", CAR, FREE, step_m=STEP, method="outer")
    assert outer.converged and abs(outer.objective_s - joint.objective_s) <= 2e-3
    both = optimize_setup(TRACKS, CAR, FREE, weights=[2.0, 1.0], step_m=STEP)
    assert both.method == "outer" and both.converged
    laps = [ocp.solve_lap(t, both.car, step_m=STEP).lap_time_s for t in TRACKS]
    assert both.objective_s == pytest.approx(2 * laps[0] + laps[1], abs=2e-3)
