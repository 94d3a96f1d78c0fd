"""Track construction and validation (issue 4: tracks)."""
from __future__ import annotations

import copy
from dataclasses import MISSING, fields

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import ocp
from ocp.formats.track import TrackError, read_track_csv, track_from_points

def ellipse(n=40, a=120.0, b=70.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return a * np.cos(t), b * np.sin(t)


def test_circle_length_heading_and_curvature_match_the_circle():
    R = 100.0
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    tr = track_from_points(R * np.cos(t), R * np.sin(t), 5.0, 5.0, smoothing=0)
    assert tr.length == pytest.approx(2 * np.pi * R, rel=1e-5)
    assert np.allclose(tr.curvature, 1 / R, rtol=1e-3)
    assert np.allclose(np.diff(tr.heading), 2 * np.pi / tr.s.size * (tr.length / (2 * np.pi * R)), rtol=1e-3)


def test_default_circuit_has_a_straight_for_the_viaduct():
    tr = ocp.default_track()
    assert 1500 < tr.length < 4000
    s0 = tr.viaduct_start_s(120.0)
    d = tr.at(np.linspace(s0, s0 + 120.0, 121))
    assert np.abs(d["curvature"]).max() < 1e-3          # radius > 1 km over the three 40 m spans
    radii = 1 / np.abs(tr.curvature[np.abs(tr.curvature) > 1e-3])
    assert radii.min() < 40 and np.percentile(radii, 90) > 80   # corners of several radii


def test_csv_round_trip_with_and_without_repeated_end_point(tmp_path):
    tr = ocp.default_track()
    p = tr.to_csv(tmp_path / "t.csv", step_m=5.0)
    again = ocp.load_track(p, smoothing=0)
    assert again.length == pytest.approx(tr.length, rel=1e-3)
    x, y, wr, wl = read_track_csv(p)
    closed = tmp_path / "closed.csv"
    rows = np.column_stack([np.append(x, x[0]), np.append(y, y[0]), np.append(wr, wr[0]), np.append(wl, wl[0])])
    closed.write_text("# x_m;y_m;w_tr_right_m;w_tr_left_m\n" + "\n".join(";".join(map(str, r)) for r in rows))
    assert ocp.load_track(closed, smoothing=0).length == pytest.approx(again.length, rel=1e-6)


class _FailsToFormat(float):
    """A number whose formatting fails: a write interrupted half-way through."""

    def __format__(self, spec):
        raise KeyboardInterrupt


def _a_racing_line():
    from ocp.formats.racing_line import RacingLine
    return RacingLine(**{f.name: np.linspace(0.0, 4.0, 5) for f in fields(RacingLine)
                         if f.name != "lap_time_s" and f.default is MISSING},
                      lap_time_s=4.0)


@pytest.mark.parametrize("make, column", [(ocp.default_track, "x"), (_a_racing_line, "x_m")],
                         ids=["Track.to_csv", "RacingLine.to_csv"])
def test_an_interrupted_csv_export_leaves_the_earlier_file_whole(tmp_path, make, column):
    path = tmp_path / "out.csv"
    good = make()
    good.to_csv(path)
    before = path.read_bytes()
    x = getattr(good, column).astype(object)
    x[len(x) // 2] = _FailsToFormat(x[len(x) // 2])
    broken = copy.copy(good)
    object.__setattr__(broken, column, x)
    with pytest.raises(KeyboardInterrupt):
        broken.to_csv(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]      # no temporary left


def test_three_column_csv_splits_the_total_width_evenly(tmp_path):
    x, y = ellipse()
    p = tmp_path / "three.csv"
    p.write_text("\n".join(f"{a},{b},8.0" for a, b in zip(x, y)))
    tr = ocp.load_track(p, smoothing=0)
    assert np.allclose(tr.w_left, 4.0) and np.allclose(tr.w_right, 4.0)


def test_berlin_smoothing_gives_the_reference_grid():
    tr = ocp.load_track("berlin_2018")                    # shipped with the package
    assert tr.nodes(3.0)[0].size == 776                  # TUM's 776 intervals at 3 m
    rough = ocp.load_track("berlin_2018", smoothing=0.0)
    variation = lambda k: np.abs(np.diff(k)).sum()      # 1/m: the survey noise shows in curvature
    assert variation(rough.curvature) > 5 * variation(tr.curvature)


@pytest.mark.parametrize("make, message", [
    (lambda: track_from_points([0, 1, 0], [0, 0, 1], 5.0, smoothing=0), "at least 4 distinct"),
    (lambda: track_from_points([0, 10, 10, 10, 0], [0, 0, 10, 10, 10], 5.0, smoothing=0), "repeated consecutive"),
    (lambda: track_from_points([0, 10, np.nan, 0], [0, 0, 10, 10], 5.0, smoothing=0), "non-finite"),
    (lambda: track_from_points(*ellipse(), 5.0, -1.0, smoothing=0), "must be positive"),
    (lambda: track_from_points(*ellipse(), 0.0, 3.0, smoothing=0), "must be positive"),
    (lambda: track_from_points(*ellipse(a=30.0, b=6.0), 8.0, 8.0, smoothing=0), "corner radius"),
])
def test_invalid_tracks_raise_a_clear_error(make, message):
    with pytest.raises(TrackError, match=message):
        make()


def test_figure_eight_is_rejected_as_self_intersecting():
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    with pytest.raises(TrackError, match="intersects itself"):
        track_from_points(200 * np.sin(t), 100 * np.sin(2 * t), 3.0, 3.0, smoothing=0)


def test_track_narrower_than_the_car_is_rejected():
    tr = track_from_points(*ellipse(), 1.0, 1.0, smoothing=0)
    with pytest.raises(TrackError, match="not wider than the car"):
        ocp.LapProblem(tr, ocp.solver.problem.CarParams.from_vector(__import__("mphub_sym").seed_car().vector()))


def test_missing_file_and_bad_rows_raise(tmp_path):
    with pytest.raises(FileNotFoundError):
        ocp.load_track(tmp_path / "nope.csv")
    p = tmp_path / "bad.csv"
    p.write_text("0,0,5,5\n1,2\n")
    with pytest.raises(TrackError, match="3 or 4 columns"):
        ocp.load_track(p)


@settings(max_examples=25, deadline=None)
@given(a=st.floats(60, 400), aspect=st.floats(1.0, 3.0), valid=st.booleans(), q_ok=st.floats(0.1, 0.75),
       q_bad=st.floats(1.3, 3.0), n=st.integers(80, 160), rot=st.floats(0, 2 * np.pi))
def test_property_any_wide_enough_ellipse_is_valid_and_closed(a, aspect, valid, q_ok, q_bad, n, rot):
    """Ellipses of aspect ratio 1 to 3 drawn with 80 to 160 points, whose half-width is below
    75 % or above 130 % of the sharpest corner radius: the condition holds by construction with a
    margin far beyond the spline's curvature error (a few per cent at these samplings)."""
    b = aspect * a
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x, y = a * np.cos(t), b * np.sin(t)
    x, y = x * np.cos(rot) - y * np.sin(rot), x * np.sin(rot) + y * np.cos(rot)
    kmax = b / a ** 2                                    # the ellipse's sharpest curvature, 1/m
    w = (q_ok if valid else q_bad) / kmax                # half-width as a share of the sharpest radius
    if not valid:
        with pytest.raises(TrackError, match="corner radius"):
            track_from_points(x, y, w, w, smoothing=0)
        return
    tr = track_from_points(x, y, w, w, smoothing=0)
    # a closed convex loop turns once: total heading change 2 pi, integral of curvature 2 pi
    ds = tr.length / tr.s.size
    assert np.sum(tr.curvature) * ds == pytest.approx(2 * np.pi, rel=2e-3)
    assert tr.length > 2 * np.pi * a * 0.999 and tr.length < 2 * np.pi * b * 1.001


@settings(max_examples=25, deadline=None)
@given(i=st.integers(0, 39), bad=st.sampled_from([np.nan, np.inf, -np.inf]), col=st.integers(0, 3))
def test_property_any_non_finite_value_is_named(i, bad, col):
    x, y = ellipse()
    cols = [x.copy(), y.copy(), np.full(40, 5.0), np.full(40, 5.0)]
    cols[col][i] = bad
    with pytest.raises(TrackError, match="non-finite"):
        track_from_points(*cols, smoothing=0)


@settings(max_examples=20, deadline=None)
@given(i=st.integers(0, 38))
def test_property_any_repeated_point_is_named(i):
    x, y = ellipse()
    x = np.insert(x, i + 1, x[i])
    y = np.insert(y, i + 1, y[i])
    with pytest.raises(TrackError, match=f"repeated consecutive centre-line points at index \\[{i}"):
        track_from_points(x, y, 5.0, 5.0, smoothing=0)


def test_figure_eight_is_accepted_when_crossings_are_allowed():
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    tr = track_from_points(200 * np.sin(t), 100 * np.sin(2 * t), 3.0, 3.0, smoothing=0, allow_crossings=True)
    assert tr.length > 800


def test_an_open_line_is_refused_as_not_closed_and_a_loop_with_a_short_gap_is_not():
    """Three quarters of a circle (R = 100 m, 90 points 5.3 m apart) used to be closed by a straight
    of its own, 141 m = 100 sqrt(2), and solved."""
    t = np.linspace(0, 1.5 * np.pi, 90)
    with pytest.raises(TrackError, match=r"not closed: its last point is 141\.4 m from its first"):
        track_from_points(100 * np.cos(t), 100 * np.sin(t), 5.0, 5.0)
    t = np.linspace(0, 2 * np.pi, 90, endpoint=False)[:-2]   # two points left out: a gap of 3 steps
    assert track_from_points(100 * np.cos(t), 100 * np.sin(t), 5.0, 5.0).length > 600


@pytest.mark.parametrize("waist, overlaps", [(0.03, True), (0.08, False)])
def test_a_track_whose_surface_overlaps_itself_is_refused(waist, overlaps):
    """A peanut, x = 200 cos t, y = 100 sin t (waist + cos^2 t): at t = pi/2 the two sides of the
    waist are 200 waist apart, 6 m or 16 m, with 5 m to each side of the centre line: the two
    10 m wide surfaces overlap by 4 m, or are 6 m apart. The curvature is gentle there (no corner
    is tighter than its inner half-width), and the centre line does not cross itself."""
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    x, y = 200 * np.cos(t), 100 * np.sin(t) * (waist + np.cos(t) ** 2)
    if not overlaps:
        assert track_from_points(x, y, 5.0, 5.0, smoothing=0).length > 800
        return
    with pytest.raises(TrackError, match=r"surface overlaps itself: near s = .* passes [56]\.\d m from itself"):
        track_from_points(x, y, 5.0, 5.0, smoothing=0)
    # a circuit that crosses itself on a bridge says so, and is then taken as it is
    assert track_from_points(x, y, 5.0, 5.0, smoothing=0, allow_crossings=True).length > 800


def test_a_track_file_that_is_not_a_regular_file_or_has_no_name_is_refused_unread(tmp_path):
    """A FIFO blocked the reader forever and /dev/zero filled the memory; an empty name was read as
    the folder '.'."""
    fifo = tmp_path / "pipe.csv"
    __import__("os").mkfifo(fifo)
    with pytest.raises(TrackError, match="pipe.csv is not a regular file"):
        read_track_csv(fifo)
    with pytest.raises(TrackError, match="track file is empty: name a file"):
        read_track_csv("")
    big = tmp_path / "big.csv"
    with open(big, "wb") as f:
        f.truncate(65 * 2 ** 20)                       # sparse: nothing is written
    with pytest.raises(TrackError, match=r"big.csv is 65\.0 MiB, larger than any track file \(64 MiB at most\)"):
        read_track_csv(big)


def test_clipping_the_inner_width_of_a_tight_corner_keeps_the_normals_apart():
    x, y = ellipse(a=60.0, b=20.0)            # ends of radius b^2 / a = 6.7 m, the sides 40 m apart
    tr = track_from_points(x, y, 8.0, 8.0, smoothing=0, clip_inner_width=True)
    inner = np.where(tr.curvature > 0, tr.w_left, tr.w_right)
    assert np.all(inner * np.abs(tr.curvature) <= 0.9 + 1e-12)
    assert tr.w_right.max() == pytest.approx(8.0)            # the outer edge is untouched


# --- the smoothed centre line kept in the cache (issue 23: a warm lap without the fit) -------------

def _fields(tr):
    return {f: getattr(tr, f) for f in ("s", "x", "y", "heading", "curvature", "w_right", "w_left", "length")}


def test_a_cached_fit_gives_the_same_track_and_a_changed_cache_file_is_fitted_again(tmp_path, monkeypatch):
    from ocp.formats import track_cache
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path))
    first = ocp.load_track("berlin_2018")
    files = list((tmp_path / "tracks").glob("*.npz"))
    assert len(files) == 1
    again = ocp.load_track("berlin_2018")
    for f, v in _fields(first).items():
        assert np.array_equal(v, getattr(again, f)), f
    files[0].write_bytes(b"not a numpy archive")
    refit = ocp.load_track("berlin_2018")
    assert np.array_equal(refit.curvature, first.curvature)
    assert track_cache.find(files[0].stem) is not None       # replaced by a readable one
    data = dict(np.load(files[0]))
    data["x"] = data["x"][:-1]                                # arrays of different sizes: not used
    np.savez(files[0], **data)
    assert track_cache.find(files[0].stem) is None
    assert np.array_equal(ocp.load_track("berlin_2018").x, first.x)


def test_a_warm_load_does_not_import_scipy_interpolate(tmp_path):
    import subprocess
    import sys
    code = ("import sys, ocp; t = ocp.load_track('berlin_2018'); "
            "print(int('scipy.interpolate' in sys.modules), round(t.length, 6))")
    env = {**__import__("os").environ, "MPHUB_CACHE_DIR": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout.split()
            for _ in range(2)]
    assert runs[0][0] == "1" and runs[1][0] == "0"            # fitted, then read back
    assert runs[0][1] == runs[1][1]


def test_every_input_of_the_fit_is_in_its_key(monkeypatch):
    from ocp.formats import track_cache
    x, y = ellipse()
    w = np.full(x.size, 5.0)
    base = track_cache.key((x, y, w, w), (10.0, 0.5, False))
    moved = x.copy()
    moved[3] += 1e-9
    changed = [track_cache.key((moved, y, w, w), (10.0, 0.5, False)),
               track_cache.key((x, y, w, w + 1e-9), (10.0, 0.5, False)),
               track_cache.key((x, y, w + 1e-9, w), (10.0, 0.5, False)),
               track_cache.key((y, x, w, w), (10.0, 0.5, False)),
               track_cache.key((x, y, w, w), (10.0 + 1e-9, 0.5, False)),
               track_cache.key((x, y, w, w), (10.0, 0.25, False)),
               track_cache.key((x, y, w, w), (10.0, 0.5, True))]
    assert base == track_cache.key((x.copy(), y.copy(), w, w), (10.0, 0.5, False))
    assert len({base, *changed}) == 1 + len(changed)
    monkeypatch.setattr(track_cache, "_code_digest", lambda: b"another fit")   # the code is in it too
    assert track_cache.key((x, y, w, w), (10.0, 0.5, False)) != base


def test_an_unwritable_cache_only_costs_the_fit(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("in the way")
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(blocker))
    tr = track_from_points(*ellipse(), 5.0, 5.0, smoothing=0)
    assert tr.length == pytest.approx(track_from_points(*ellipse(), 5.0, 5.0, smoothing=0).length)
    assert blocker.read_text() == "in the way"


@pytest.mark.parametrize("field, value, message", [
    ("s", np.nan, "non-finite s"), ("length", -10.0, "its length must be a finite number of m > 0, got -10.0"),
    ("length", float("nan"), "its length must be a finite number of m > 0, got nan"),
    ("length", 0.0, "its length must be a finite number of m > 0"),
    ("length", 100.0, "arc lengths s must increase from 0 to below the length 100 m"),
])
def test_a_track_changed_after_construction_is_refused_by_the_lap_problem(field, value, message):
    """A track whose arrays or length were changed after it was checked (its length set to -10 m
    with ``object.__setattr__`` gave a lap of -10 s; NaN in ``s`` a RuntimeWarning; 0 a
    ZeroDivisionError) is checked again by the lap problem."""
    tr = copy.deepcopy(ocp.load_track("rounded_rectangle"))
    if field == "s":
        tr.s[3] = value
    else:
        object.__setattr__(tr, field, value)
    with pytest.raises(TrackError, match=message):
        ocp.LapProblem(tr, __import__("mphub_sym").seed_car())
    with pytest.raises(TrackError, match=message):
        ocp.solve_lap(tr, __import__("mphub_sym").seed_car(), step_m=8.0)
