"""``mphub optimize`` and ``ocp.optimize_setup``: free setup parameters as decision variables."""
import json

import casadi as ca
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


def test_the_joint_method_refuses_a_variable_bound_in_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["optimize", "--track", "rounded_rectangle", "--track", "handling_track", "--car", "tum-racecar",
                 "--free", "F_brake_max=15000:20000", "--method", "joint", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--method joint: the joint method cannot free F_brake_max" in err and len(err.splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.parametrize("kwargs, error, message", [
    ({"free": {"wing": "0:1"}}, ValueError, r"wing: the bounds must be two numbers \(LO, HI\), got '0:1'"),
    ({"free": {"wing": (0.0, 0.5, 1.0)}}, ValueError, "wing: the bounds must be two numbers"),
    ({"start": {"bogus": 1.0}}, ValueError, "start: 'bogus' is not a free parameter"),
    ({"start": {"wing": float("nan")}}, ValueError, "start: wing must be a finite number, got nan"),
    ({"start": [0.5]}, TypeError, "start must be None or a dict"),
    ({"outer_iterations": -1}, ValueError, "outer_iterations must be a whole number between 1 and 1000, got -1"),
    ({"outer_iterations": 2.5}, ValueError, "outer_iterations must be a whole number between 1 and 1000, got 2.5"),
])
def test_optimize_setup_refuses_bad_settings_before_any_lap(kwargs, error, message, monkeypatch):
    """A bound given as text failed inside float() ("could not convert string to float: ':'"), an
    unknown start key was ignored and outer_iterations=-1 accepted."""
    import ocp.studies.optimize as opt

    def no_lap(*a, **k):
        raise AssertionError("a lap was solved before the settings were checked")
    monkeypatch.setattr(opt, "solve_lap", no_lap)
    args = {"free": FREE, **kwargs}
    with pytest.raises(error, match=message):
        optimize_setup("rounded_rectangle", CAR, args.pop("free"), step_m=STEP, **args)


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


# --- one NLP over several tracks ------------------------------------------------------------------
def _scipy(m) -> "sp.csc_matrix":
    import scipy.sparse as sp
    m = ca.DM(m)
    r, c = m.sparsity().get_triplet()
    return sp.csc_matrix((np.array(m.nonzeros()), (r, c)), shape=m.shape)


def test_the_joint_nlp_is_the_weighted_sum_of_the_tracks_own_lap_nlps():
    """Reference: each track's own setup NLP (its objective, gradient, constraint Jacobian and
    Lagrangian Hessian at its part of the point), weighted and placed by hand (numpy and scipy)
    onto ``[w_1, w_2, y]``: the joint NLP's objective is ``sum c_i f_i``, its gradient and Hessian
    the weighted sums, its Jacobian the tracks' stacked, ``y`` shared by both."""
    import scipy.sparse as sp

    from ocp.solver.problem import LapProblem
    from ocp.studies.optimize import SetupCollocation
    from ocp.studies.optimize_tracks import joint_nlp
    names = ms.CarParams.names()
    free = tuple((names.index(n), lo, hi) for n, (lo, hi) in FREE.items())
    method = SetupCollocation(step_m=16.0, free=free, start=(0.5, 0.5))
    problems = [LapProblem(ocp.load_track(t), CAR) for t in ("rounded_rectangle", "handling_track")]
    parts = [method.build(p) for p in problems]
    c, y = [1.0, 3.0], np.array([0.3, 0.7])
    joint = joint_nlp(parts, c, 2)
    rng = np.random.default_rng(22)
    own = [np.concatenate([method.initial_guess(p, part)[:-2], y]) for p, part in zip(problems, parts)]
    w = np.concatenate([v[:-2] for v in own] + [y])
    n1, n = own[0].size - 2, w.size
    lam = [rng.normal(size=part["lbg"].size) for part in parts]
    cols = [np.r_[0:n1, n - 2:n], np.r_[n1:n - 2, n - 2:n]]           # where each track's [w_i, y] sits

    f_ref, grad_ref, H_ref, J_rows = 0.0, np.zeros(n), sp.csc_matrix((n, n)), []
    for part, ci, v, col, lg in zip(parts, c, own, cols, lam):
        d = part["derivatives"]
        fi, gi = d["grad_f"](v, part["p"])
        f_ref += ci * float(fi)
        np.add.at(grad_ref, col, ci * np.array(gi).ravel())
        P = sp.csc_matrix((np.ones(col.size), (np.arange(col.size), col)), shape=(col.size, n))
        J_rows.append(_scipy(d["jac_g"](v, part["p"])[1]) @ P)
        H_ref = H_ref + P.T @ _scipy(d["hess_lag"](v, part["p"], ci, lg)) @ P
    jd = joint["derivatives"]
    f, grad = jd["grad_f"](w, joint["p"])
    assert float(f) == pytest.approx(f_ref, rel=1e-13)
    value = ca.Function("f", [joint["nlp"]["x"], joint["nlp"]["p"]], [joint["nlp"]["f"]])   # IPOPT's f
    assert float(value(w, joint["p"])) == pytest.approx(f_ref, rel=1e-13)
    assert np.allclose(np.array(grad).ravel(), grad_ref, rtol=1e-13, atol=1e-13)
    J = _scipy(jd["jac_g"](w, joint["p"])[1])
    assert abs(J - sp.vstack(J_rows)).max() <= 1e-12 * abs(J).max()
    H = _scipy(jd["hess_lag"](w, joint["p"], 1.0, np.concatenate(lam)))
    assert abs(H - H_ref).max() <= 1e-12 * abs(H_ref).max()
    assert sp.tril(H, -1).nnz == 0                                     # IPOPT's upper triangle
    assert f_ref != pytest.approx(sum(float(part["derivatives"]["grad_f"](v, part["p"])[0])
                                      for part, v in zip(parts, own)))  # the weights matter here


def test_stopped_inside_the_joint_nlp_of_two_tracks_the_start_car_is_the_best_point_kept(tmp_path):
    """Stopped after a few iterations of the two-track joint NLP: its least infeasible iterate is
    the start (the start cars' converged laps), so the point kept is the start car's, written as
    unconverged, and a re-run starts from it; no optimum lap is claimed."""
    iterations = []

    def progress(info):
        if "objective" in info:
            iterations.append(info["iteration"])

    def stop():
        return len(iterations) >= 3

    opt = optimize_setup(["rounded_rectangle", "handling_track"], CAR, FREE, weights=[1.0, 3.0], step_m=16.0,
                         should_stop=stop, progress=progress)
    assert opt.method == "joint" and opt.stopped and not opt.converged
    assert {n: v["optimum"] for n, v in opt.free.items()} == {n: getattr(CAR, n) for n in FREE}
    assert all(t["lap_time_s_optimum"] is None and t["lap_time_s_start"] is not None for t in opt.tracks)
    where = write_optimum(opt, tmp_path / "out", "tum-racecar", plots=False)
    assert where == tmp_path / "out" / "unconverged"
    assert resume_point(tmp_path / "out", list(FREE)) == {n: getattr(CAR, n) for n in FREE}


AGREE = {"tracks": ["default", "rounded_rectangle"], "weights": [1.0, 3.0], "step": 16.0}
"""Two circuits that pull the wing apart (the default circuit's best wing alone is about 0.65,
the rounded rectangle's the bound 1), weighted 1 and 3: ignoring a weight moves the wing by
about 0.06."""


@pytest.mark.slow
def test_the_joint_and_the_outer_method_agree_on_two_tracks():
    """Two methods, one answer: the joint NLP over both laps and L-BFGS-B on the exact
    sensitivities reach the same weighted objective (2e-3 s) and the same free values (within
    1 % of each box); the joint objective is the weighted sum of the optimum car's separate laps."""
    a = AGREE
    joint = optimize_setup(a["tracks"], CAR, FREE, weights=a["weights"], step_m=a["step"], method="joint")
    outer = optimize_setup(a["tracks"], CAR, FREE, weights=a["weights"], step_m=a["step"], method="outer")
    assert joint.converged and outer.converged and (joint.method, outer.method) == ("joint", "outer")
    assert abs(joint.objective_s - outer.objective_s) <= 2e-3
    for name, (lo, hi) in FREE.items():
        assert abs(joint.free[name]["optimum"] - outer.free[name]["optimum"]) <= 0.01 * (hi - lo), name
    laps = [ocp.solve_lap(t, joint.car, step_m=a["step"]).lap_time_s for t in a["tracks"]]
    assert joint.objective_s == pytest.approx(float(np.dot(a["weights"], laps)), abs=2e-3)


# --- the checks of the optimum on two short circuits (a 5 x 5 sweep each: slow) -------------------
STEPS = {"rounded_rectangle": STEP, "default": 16.0}
"""The circuits of the checks and their steps (the default circuit at 16 m keeps its 5 x 5 sweep to
about a minute)."""
TRACKS = list(STEPS)
KINKED = {"brake_split_f"}
"""Parameters at whose optimum the lap time has a kink: the brake split at which the front and the
rear brakes reach their friction limits together (test_the_brake_split_optimum_is_a_kink)."""


def _sweep(track):
    """The lap times of the 5 x 5 grid of the box (warm-started along the grid)."""
    prev, times = None, []
    for w in np.linspace(*FREE["wing"], 5):
        for b in np.linspace(*FREE["brake_split_f"], 5):
            prev = ocp.solve_lap(track, CAR.replace(wing=w, brake_split_f=b), step_m=STEPS[track], warm_start=prev)
            assert prev.success
            times.append(prev.lap_time_s)
    return np.array(times)


@pytest.fixture(scope="module", params=TRACKS)
def optima(request):
    starts = [None, {"wing": 0.1, "brake_split_f": 0.75}, {"wing": 0.9, "brake_split_f": 0.45}]
    return request.param, [optimize_setup(request.param, CAR, FREE, step_m=STEPS[request.param], start=s)
                           for s in starts]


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


def _slopes(track, opt, name, share):
    """``dT/dp`` (s per unit) of plain laps at the optimum with ``name`` moved by ``-+share`` of its
    box."""
    from ocp.studies.sensitivities import sensitivities
    v = opt.free[name]
    out = []
    for sign in (-1, 1):
        car = opt.car.replace(**{name: v["optimum"] + sign * share * (v["hi"] - v["lo"])})
        lap = ocp.solve_lap(track, car, step_m=STEPS[track], warm_start=opt.laps[0])
        out.append(float(sensitivities(lap, params=[name]).dT_dp[0]))
    return out


@pytest.mark.slow
def test_an_interior_optimum_has_no_slope_left(optima):
    """Reference: a minimum inside its bounds is stationary. Where the lap time is smooth there,
    ``|dT/dp| (HI - LO) <= 2e-3 s`` (the issue's check); at a kink (``KINKED``) the one-sided
    slopes a quarter of a per cent of the box either side bracket zero to the same 2e-3 s."""
    track, opts = optima
    interior = 0
    for name, v in opts[0].free.items():
        span = v["hi"] - v["lo"]
        if not v["lo"] + 1e-3 * span < v["optimum"] < v["hi"] - 1e-3 * span:
            continue
        interior += 1
        if name in KINKED:
            left, right = _slopes(track, opts[0], name, 2.5e-3)
            assert left * span <= 2e-3 and right * span >= -2e-3, (name, left, right)
        else:
            assert abs(v["dT_dp"]) * span <= 2e-3, (name, v)
    assert interior >= 1


@pytest.mark.slow
def test_the_brake_split_optimum_is_a_kink(optima):
    """Why the brake split gets the one-sided check: 5 % of its box either side of the optimum,
    the lap time's slopes have opposite signs and each is far from zero (front-limited braking on
    one side, rear-limited on the other)."""
    track, opts = optima
    left, right = _slopes(track, opts[0], "brake_split_f", 0.05)
    span = FREE["brake_split_f"][1] - FREE["brake_split_f"][0]
    assert left * span < -1e-2 and right * span > 1e-2, (left, right)


@pytest.mark.parametrize("track", ["default"])
def test_separate_mphub_lap_runs_of_car_toml_reproduce_the_optimum_on_the_second_circuit(track, tmp_path):
    out = tmp_path / "opt"
    step = str(STEPS[track])
    assert main(["optimize", "--track", track, "--car", "tum-racecar", "--step", step, "--quiet", "--no-plots",
                 "--out", str(out)] + [a for n, (lo, hi) in FREE.items() for a in ("--free", f"{n}={lo}:{hi}")]) == 0
    doc = json.loads((out / "optimize.json").read_text())
    assert main(["lap", "--track", track, "--car", str(out / "car.toml"), "--step", step, "--quiet", "--no-plots",
                 "--out", str(tmp_path / "lap")]) == 0
    lap = json.loads((tmp_path / "lap" / "summary.json").read_text())["lap_time_s"]
    assert lap == pytest.approx(doc["tracks"][0]["lap_time_s_optimum"], abs=2e-3)
    assert lap < doc["tracks"][0]["lap_time_s_start"] - 5e-3      # the car file is the optimum, not the start


@pytest.mark.slow
def test_the_outer_method_on_one_track_ends_at_the_joint_nlps_optimum():
    """One track: L-BFGS-B's best point is the joint NLP's optimum (its lap to 2e-3 s, each free
    value to 1 % of its box). The rounded rectangle's brake split optimum is a kink, where the
    gradient is not zero, and L-BFGS-B's best point is within 1e-3 of the box of it without the
    one-sided slopes bracketing zero (-8.0e-2 and -4.6e-3 s per box): the outer method need not
    call it converged."""
    joint = optimize_setup("rounded_rectangle", CAR, FREE, step_m=STEP)
    outer = optimize_setup("rounded_rectangle", CAR, FREE, step_m=STEP, method="outer")
    assert (joint.method, outer.method) == ("joint", "outer") and joint.converged
    assert outer.laps[0].success
    assert abs(outer.laps[0].lap_time_s - joint.objective_s) <= 2e-3
    for name, (lo, hi) in FREE.items():
        assert abs(joint.free[name]["optimum"] - outer.free[name]["optimum"]) <= 0.01 * (hi - lo), name


def test_ctrl_c_in_the_joint_nlp_of_two_tracks_exits_130_and_a_rerun_continues(tmp_path):
    """A real SIGINT while the two-track joint NLP iterates: exit 130, the best point (the start
    car's, the least infeasible iterate) written to ``unconverged/``; the same command again says it
    continues from it and converges."""
    import signal
    import subprocess
    import sys
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "mphub_sym.cli", "optimize", "--track", "rounded_rectangle", "--track",
            "handling_track", "--weights", "1,3", "--car", "tum-racecar", "--step", "20", "--no-plots", "--out",
            str(out)] + [a for n, (lo, hi) in FREE.items() for a in ("--free", f"{n}={lo}:{hi}")]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    for line in p.stdout:
        seen.append(line)
        if "joint iter    5" in line:
            p.send_signal(signal.SIGINT)
            break
    rest, err = p.communicate(timeout=300)
    assert p.returncode == 130, ("".join(seen) + rest, err)
    assert "Traceback" not in err
    doc = json.loads((out / "unconverged" / "optimize.json").read_text())
    assert doc["stopped"] is True and doc["converged"] is False and doc["method"] == "joint"
    assert {n: v["optimum"] for n, v in doc["free"].items()} == {n: getattr(CAR, n) for n in FREE}
    again = subprocess.run(argv + ["--quiet"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert "continuing from" in again.stdout
    assert json.loads((out / "optimize.json").read_text())["converged"] is True


@pytest.mark.parametrize("value, expected", [
    (lambda p: 2.0 * abs(p - 0.55) + 0.1 * p ** 2, True),     # a kink with its minimum at the best point
    (lambda p: 0.5 * p, False),                               # a slope: no minimum
    (lambda p: 2.0 * abs(p - 0.56), False),                   # a kink 2.5 % of the box away: still falling
])
def test_a_kink_minimum_is_told_from_a_slope_by_its_one_sided_slopes(value, expected):
    """The outer method's check at a point with a non-zero gradient (``_kink_minimum``): on made-up
    lap times of one free value ``p`` (box 0.4 to 0.8, best point 0.55), whose slopes either side
    are known in closed form, it calls a kink's minimum a minimum and a slope not."""
    from ocp.studies import optimize as om

    def gradient_at(x):
        h = 1e-7
        return np.array([(value(x[0] + h) - value(x[0] - h)) / (2 * h)])

    lo, hi = np.array([0.4]), np.array([0.8])
    seen = []
    assert om._kink_minimum(np.array([0.55]), np.array([2.0 * 0.4]), lo, hi, ["brake_split_f"], gradient_at,
                            seen.append) is expected
    assert seen[-1]["stage"].endswith("a minimum at a kink" if expected else "not a minimum")


# --- a free parameter at a bound of its box ------------------------------------------------------
SEED = ms.params.seed_car()


def test_the_violation_report_names_a_free_parameter_outside_its_box():
    """The joint NLP's free variables follow the nodes' in ``w``: at the seed car's converged lap
    with m a quarter of its box (100 kg) below it, the worst violation is m's, reported under its
    name, with no arc length (it has no place on the lap) and the violation of ``y``'s box
    ``[0, 1]`` as its value; h, inside its box, is not reported."""
    from ocp.solver.problem import LapProblem
    from ocp.studies.optimize import SetupCollocation
    names = ms.CarParams.names()
    free = ((names.index("h"), 0.3, 0.6), (names.index("m"), 1000.0, 1400.0))
    method = SetupCollocation(step_m=STEP, free=free, start=(0.5, 0.5), compile=False)
    problem = LapProblem(ocp.load_track("rounded_rectangle"), SEED)
    lap = ocp.solve_lap(problem.track, SEED.replace(h=0.45, m=900.0), step_m=STEP)
    assert lap.success
    nlp = method.build(problem)
    w = np.concatenate([lap.nlp.w, [0.5, -0.25]])
    sol = method.unpack(problem, nlp, w, "test", False, 0, 0.0, 0.0)
    mass = [v for v in sol.violations if v["kind"].startswith("bound m ")]
    assert mass == [{"kind": "bound m (free, 1000:1400 kg)", "s_m": None, "value": pytest.approx(0.25)}]
    assert sol.violations[0] == mass[0] and sol.max_violation == pytest.approx(0.25)
    assert not any(v["kind"].startswith("bound h ") for v in sol.violations)   # inside its box
    assert all(0 <= v["s_m"] < problem.track.length for v in sol.violations if v is not mass[0])


@pytest.mark.parametrize("name, lo, hi, at", [("m", 1000, 1400, "lo"), ("h", 0.3, 0.6, "lo"), ("a", 1.2, 1.5, None)])
def test_the_joint_method_ends_a_lighter_lower_car_at_its_boxs_bound(name, lo, hi, at, tmp_path):
    """The fuzzer's commands (the seed car, the joint method): IPOPT ends a free value at a bound
    of its box up to its relaxed bound (1e-8 of the box), which the violation report must name.
    The lap is fastest with the least mass and the lowest centre of gravity: both end at their
    lower bounds; any value at a bound has its lap time's slope pointing out of the box."""
    out = tmp_path / "out"
    assert main(["optimize", "--track", "rounded_rectangle", "--step", str(STEP), "--no-plots", "--quiet",
                 "--free", f"{name}={lo}:{hi}", "--out", str(out)]) == 0
    doc = json.loads((out / "optimize.json").read_text())
    v = doc["free"][name]
    assert doc["converged"] and doc["method"] == "joint" and lo <= v["optimum"] <= hi
    if at is not None:
        assert v["optimum"] == pytest.approx({"lo": lo, "hi": hi}[at], abs=1e-6 * (hi - lo))
    if v["optimum"] <= lo + 1e-6 * (hi - lo):
        assert v["dT_dp"] > 0
    if v["optimum"] >= hi - 1e-6 * (hi - lo):
        assert v["dT_dp"] < 0
    assert doc["tracks"][0]["lap_time_s_optimum"] < doc["tracks"][0]["lap_time_s_start"]
