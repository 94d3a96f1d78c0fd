"""Comparison of racing lines (ocp.studies.compare, mphub compare) against closed forms of constant-speed
laps, and on the outputs of two TOML cars."""
from __future__ import annotations

import json

import numpy as np
import pytest

import ocp
from mphub_sym.cli import main as mphub_main
from ocp.studies.compare import TrackMismatch, compare_lines, load_line_record
from ocp.formats.racing_line import READ_SCHEMAS

TRACK = "rounded_rectangle"


def constant_speed_line(track, v: float, n_nodes: int, car: str) -> dict:
    """A ``mphub.racing_line/1`` document (no per-wheel channels: the old files are read too) of a
    lap on the centre line at constant speed ``v``."""
    s = np.arange(n_nodes) * track.length / n_nodes
    d = track.at(s)
    z = np.zeros_like(s)
    line = {"s_m": s, "t_s": s / v, "x_m": d["x"], "y_m": d["y"], "psi_rad": d["heading"],
            "kappa_radpm": d["curvature"], "vx_mps": z + v, "vy_mps": z, "r_radps": v * d["curvature"],
            "ax_mps2": z, "ay_mps2": v * v * d["curvature"], "n_m": z, "xi_rad": z, "delta_rad": z,
            "F_drive_N": z, "F_brake_N": z}
    return {"schema": READ_SCHEMAS[0], "lap_time_s": track.length / v, "status": "Solve_Succeeded", "car": car, "car_params": {},
            "track": {"name": track.name, "x_m": d["x"].tolist(), "y_m": d["y"].tolist(),
                      "w_tr_right_m": d["w_right"].tolist(), "w_tr_left_m": d["w_left"].tolist()},
            "viaduct": None, "line": {k: np.asarray(v_).tolist() for k, v_ in line.items()}}


def _write(tmp_path, name, doc):
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc))
    return path


def test_constant_speed_laps_give_the_closed_form_delta_and_segment_times(tmp_path):
    """A at 20 m/s on 100 nodes, B at 25 m/s on 77 nodes: the delta is s/25 - s/20 and every
    segment of A takes its length over the speed."""
    tr = ocp.load_track(TRACK)
    a = load_line_record(_write(tmp_path, "a", constant_speed_line(tr, 20.0, 100, "A")))
    b = load_line_record(_write(tmp_path, "b", constant_speed_line(tr, 25.0, 77, "B")))
    cmp = compare_lines([a, b])
    s = cmp.s_m
    assert cmp.delta_s["B"] == pytest.approx(s / 25.0 - s / 20.0, abs=1e-9)
    assert cmp.speed_mps["B"] == pytest.approx(np.full(s.size, 25.0))
    kinds = {seg["kind"] for seg in cmp.segments}
    assert kinds == {"corner", "straight"}          # constant speed: no braking zone
    for seg in cmp.segments:
        length = (seg["s_end_m"] - seg["s_start_m"]) % cmp.length_m
        assert seg["time_s"]["A"] == pytest.approx(length / 20.0, rel=1e-9)
        assert seg["time_s"]["B"] == pytest.approx(length / 25.0, rel=1e-9)
    for lb, v in (("A", 20.0), ("B", 25.0)):
        assert sum(t[lb] for t in cmp.totals.values()) == pytest.approx(tr.length / v, rel=1e-9)
    lengths = [(seg["s_end_m"] - seg["s_start_m"]) % cmp.length_m for seg in cmp.segments]
    assert sum(lengths) == pytest.approx(cmp.length_m, rel=1e-12)


def test_lines_of_different_tracks_are_refused_naming_the_files(tmp_path, capsys):
    a = _write(tmp_path, "a", constant_speed_line(ocp.load_track(TRACK), 20.0, 100, "A"))
    b = _write(tmp_path, "b", constant_speed_line(ocp.load_track("handling_track"), 20.0, 100, "B"))
    with pytest.raises(TrackMismatch, match="compare lines of one track"):
        compare_lines([load_line_record(a), load_line_record(b)])
    code = mphub_main(["compare", str(a), str(b), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert str(a) in err and str(b) in err and "one track" in err
    assert not (tmp_path / "out").exists()


def test_a_track_of_the_same_length_elsewhere_is_refused(tmp_path):
    """Same length, same shape, 10 m to the side: not the same track."""
    tr = ocp.load_track(TRACK)
    doc = constant_speed_line(tr, 20.0, 100, "B")
    doc["track"]["x_m"] = (np.array(doc["track"]["x_m"]) + 10.0).tolist()
    a = load_line_record(_write(tmp_path, "a", constant_speed_line(tr, 20.0, 100, "A")))
    with pytest.raises(TrackMismatch, match="m apart"):
        compare_lines([a, load_line_record(_write(tmp_path, "b", doc))])


def test_compare_on_the_outputs_of_two_toml_cars(tmp_path, capsys):
    grippy = tmp_path / "grippy.toml"
    grippy.write_text('base = "tum-racecar"\nmu = 1.0\n')
    plain = tmp_path / "plain.toml"
    plain.write_text('base = "tum-racecar"\n')
    for car in (plain, grippy):
        assert mphub_main(["lap", "--track", TRACK, "--car", str(car), "--step", "8", "--quiet", "--no-plots",
                           "--out", str(tmp_path / car.stem)]) == 0
    capsys.readouterr()
    out = tmp_path / "cmp"
    code = mphub_main(["compare", str(tmp_path / "plain"), str(tmp_path / "grippy" / "racing_line.json"),
                       "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    doc = json.loads((out / "compare.json").read_text())
    assert doc["schema"] == "mphub.compare/1" and doc["reference"] == "plain"
    laps = {ln["label"]: ln["lap_time_s"] for ln in doc["lines"]}
    assert laps["grippy"] < laps["plain"]
    delta = np.array(doc["delta_t_s"]["grippy"])
    assert delta[0] == 0 and delta[-1] < 0
    # the segments partition the lap: their times add up to each lap time
    for lb, lap in laps.items():
        assert sum(t[lb] for t in doc["totals"].values()) == pytest.approx(lap, rel=1e-9)
    for name in ("compare_delta.png", "compare_speed.png", "compare_offset.png", "summary.json"):
        assert (out / name).is_file()
    assert "where the time goes" in text and "braking" in text


def test_corner_spans_are_the_corners_mphub_tracks_counts():
    from ocp.formats.circuits import circuits, count_corners
    from ocp.studies.compare import corner_spans
    for name in ("default", *list(circuits())[:6]):
        track = ocp.load_track(name)
        assert len(corner_spans(track)) == count_corners(track), name


# ---------------------------------------------------------------- what cannot be compared is refused
def _mphub(*args, cwd=None):
    """``mphub`` in a subprocess (exit status, stdout, stderr)."""
    import os
    import subprocess
    import sys
    res = subprocess.run([sys.executable, "-m", "mphub_sym.cli", *map(str, args)], capture_output=True, text=True,
                         env=dict(os.environ, MPLBACKEND="Agg"), timeout=300, cwd=cwd)
    return res.returncode, res.stdout, res.stderr


def _reversed(doc: dict) -> dict:
    """The same lap driven the other way round: node i of the reverse lies at s = L - s_i of the
    forward lap, its right-hand side is the forward lap's left."""
    out = json.loads(json.dumps(doc))
    n = len(doc["track"]["x_m"])
    order = [(-i) % n for i in range(n)]
    for k, src in (("x_m", "x_m"), ("y_m", "y_m"), ("w_tr_right_m", "w_tr_left_m"), ("w_tr_left_m", "w_tr_right_m")):
        out["track"][k] = [doc["track"][src][j] for j in order]
    return out


def test_a_circuit_and_its_reverse_are_refused_as_two_tracks(tmp_path):
    """The same centre line (every point on the other's polyline) and the same name, driven the
    other way: the lines cannot be compared by distance."""
    doc = constant_speed_line(ocp.load_track(TRACK), 20.0, 100, "A")
    a = load_line_record(_write(tmp_path, "a", doc))
    b = load_line_record(_write(tmp_path, "b", _reversed(constant_speed_line(ocp.load_track(TRACK), 25.0, 100, "B"))))
    assert b.track_name == a.track_name
    with pytest.raises(TrackMismatch, match="other way round"):
        compare_lines([a, b])
    code, _, err = _mphub("compare", a.path, b.path, "--out", tmp_path / "out")
    assert code == 2 and "other way round" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


def test_the_same_circuit_from_another_start_line_is_refused(tmp_path):
    doc = constant_speed_line(ocp.load_track(TRACK), 20.0, 100, "A")
    shifted = json.loads(json.dumps(doc))
    shifted["car"] = "B"
    for k in ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m"):
        shifted["track"][k] = doc["track"][k][25:] + doc["track"][k][:25]   # a quarter lap on
    a = load_line_record(_write(tmp_path, "a", doc))
    b = load_line_record(_write(tmp_path, "b", shifted))
    with pytest.raises(TrackMismatch, match="starts its lap"):
        compare_lines([a, b])


def test_lines_of_another_step_on_the_same_circuit_are_still_accepted(tmp_path):
    tr = ocp.load_track(TRACK)
    a = load_line_record(_write(tmp_path, "a", constant_speed_line(tr, 20.0, 100, "A")))
    b = load_line_record(_write(tmp_path, "b", constant_speed_line(tr, 25.0, 263, "B")))
    assert compare_lines([a, b]).labels == ["A", "B"]


def test_an_unconverged_line_is_refused_unless_allowed_and_then_marked(tmp_path):
    tr = ocp.load_track(TRACK)
    a = _write(tmp_path, "a", constant_speed_line(tr, 20.0, 100, "A"))
    bad = constant_speed_line(tr, 25.0, 100, "B")
    bad["status"] = "Maximum_Iterations_Exceeded"
    b = _write(tmp_path, "b", bad)
    with pytest.raises(ocp.studies.compare.UnconvergedLine, match="Maximum_Iterations_Exceeded"):
        compare_lines([a, b])
    code, _, err = _mphub("compare", a, b, "--out", tmp_path / "out", "--no-plots")
    assert code == 2 and str(b) in err and "Maximum_Iterations_Exceeded" in err and "--allow-unconverged" in err
    assert not (tmp_path / "out").exists()
    code, out, err = _mphub("compare", a, b, "--out", tmp_path / "out", "--no-plots", "--allow-unconverged")
    assert code == 0, err
    assert "UNCONVERGED (Maximum_Iterations_Exceeded)" in out
    assert "wrote compare.json, summary.json to" in out and "(no plots: --no-plots)" in out
    table = out[out.index("where the time goes"):]
    assert "B*" in table and "* B: UNCONVERGED" in table
    doc = json.loads((tmp_path / "out" / "compare.json").read_text())
    assert {ln["label"]: ln["converged"] for ln in doc["lines"]} == {"A": True, "B": False}
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [ln["status"] for ln in summary["lines"]] == ["Solve_Succeeded", "Maximum_Iterations_Exceeded"]


def test_duplicate_labels_are_refused(tmp_path):
    tr = ocp.load_track(TRACK)
    a = _write(tmp_path, "a", constant_speed_line(tr, 20.0, 100, "A"))
    b = _write(tmp_path, "b", constant_speed_line(tr, 25.0, 100, "B"))
    code, _, err = _mphub("compare", a, b, "--labels", "x", "x", "--out", tmp_path / "out")
    assert code == 2 and "'x' is given twice" in err, err
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError, match="label 'same'"):
        compare_lines([load_line_record(a, "same"), load_line_record(b, "same")])


def test_compare_lines_takes_records_or_paths_and_refuses_other_types(tmp_path):
    tr = ocp.load_track(TRACK)
    a = _write(tmp_path, "a", constant_speed_line(tr, 20.0, 100, "A"))
    b = _write(tmp_path, "b", constant_speed_line(tr, 25.0, 100, "B"))
    assert compare_lines([a, str(b)]).labels == ["A", "B"]
    with pytest.raises(TypeError, match="LineRecord or the path"):
        compare_lines([a, 42])
    with pytest.raises(TypeError, match="list of lines"):
        compare_lines(str(a))


@pytest.mark.parametrize("change, message", [
    (lambda line: line["n_m"].__setitem__(3, 1e6), r"line n_m = 1e\+06 m at node 3 is off its track"),
    (lambda line: line["n_m"].__setitem__(5, -7.5), r"line n_m = -7\.5 m at node 5 is off its track"),
    (lambda line: line["vx_mps"].__setitem__(2, -50.0), r"line vx_mps is -50 m/s at node 2: a lap drives forward"),
    (lambda line: line["t_s"].__setitem__(4, 0.0), r"line t_s must increase along the lap"),
])
def test_a_line_off_its_track_or_driving_backwards_is_refused_in_one_line(tmp_path, capsys, change, message):
    """A line 1,000 km off a track 5 m to either side, or at -50 m/s, was compared as if it were a
    lap (+0.000 s, the offset plot at 1e6 m)."""
    tr = ocp.load_track(TRACK)
    good = constant_speed_line(tr, 20.0, 40, "A")
    bad = json.loads(json.dumps(good))
    change(bad["line"])
    a, b = _write(tmp_path, "a", good), _write(tmp_path, "b", bad)
    assert mphub_main(["compare", str(a), str(b), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and __import__("re").search(message, err[0]), err
    assert not (tmp_path / "out").exists()
    # the half-width itself is on the track
    bad = json.loads(json.dumps(good))
    bad["line"]["n_m"][5] = -max(bad["track"]["w_tr_right_m"])
    load_line_record(_write(tmp_path, "edge", bad))
