"""What the plots show a race engineer: numbered corners whose labels do not overlap (boxes from
matplotlib's renderer), the start/finish line and the driving direction on the maps, one name
each for the track edge and the car's limit."""
from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

import ocp
from mphub_sym.params import CarParams, seed_car
from mphub_sym.plotting import pyplot
from ocp.formats.circuits import count_corners
from ocp.formats.racing_line import RacingLine
from ocp.output.plots import CAR_LIMIT, TRACK_EDGE, plot_line, plot_profiles
from ocp.studies.sensitivities import Sensitivities
from ocp.studies.sensitivity_plots import plot_sensitivity_distance

DENSE_TRACK = "Austin"
"""The shipped circuit with the most corners (22): labels of neighbouring corners collide on one row."""


@pytest.fixture(scope="module")
def dense_track():
    return ocp.load_track(DENSE_TRACK)


def _corner_texts(ax):
    return [t for t in ax.texts if t.get_text().startswith("T") and t.get_text()[1:].isdigit()]


def _overlapping(texts, renderer):
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in texts]
    return [(a, b) for (a, ba), (b, bb) in itertools.combinations(boxes, 2) if ba.overlaps(bb)]


def _synthetic_sensitivities(track, n=400):
    """A Sensitivities of made-up numbers on ``track`` (the plot's layout is under test, not them)."""
    names = CarParams.names()
    rng = np.random.default_rng(3)
    per = rng.normal(0, 1e-4, (len(names), n))
    car = seed_car()
    values = np.where(np.isfinite(car.vector()), car.vector(), 1.0)
    dT = per.sum(axis=1)
    return Sensitivities(lap_time_s=100.0, names=names, values=values, units=CarParams.units(), dT_dp=dT,
                         dT_per_percent_s=dT * values / 100, per_interval=per,
                         s_m=np.linspace(0, track.length, n, endpoint=False), dJ_dp=dT, regularisation=0 * dT,
                         zero_reason={}, notes={}, kkt={}, warnings=[], reliable=True, track=track.name, car="test")


def test_corner_labels_of_the_sensitivity_distance_plot_do_not_overlap(dense_track):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(12, 5))            # the size plot_sensitivities draws it at
    plot_sensitivity_distance(_synthetic_sensitivities(dense_track), SimpleNamespace(track=dense_track), ax)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = _corner_texts(ax)
    assert sorted(int(t.get_text()[1:]) for t in texts) == list(range(1, count_corners(dense_track) + 1))
    assert _overlapping(texts, renderer) == []
    rows = {t.xyann[1] for t in texts}
    assert len(rows) > 1, "on this track one row of labels would overlap"
    title = ax.title.get_window_extent(renderer)
    assert not any(title.overlaps(t.get_window_extent(renderer)) for t in texts)
    plt.close(fig)


def _line_on_centre(track, n=300):
    """A racing line on the centre line at 40 m/s (per-wheel channels left out)."""
    s = np.linspace(0, track.length, n, endpoint=False)
    d = track.at(s)
    z = np.zeros(n)
    v = np.full(n, 40.0)
    return RacingLine(s_m=s, t_s=s / 40.0, x_m=d["x"], y_m=d["y"], psi_rad=d["heading"], kappa_radpm=d["curvature"],
                      vx_mps=v, vy_mps=z, r_radps=40.0 * d["curvature"], ax_mps2=z, ay_mps2=40.0 ** 2 * d["curvature"],
                      n_m=z, xi_rad=z, delta_rad=z, F_drive_N=z, F_brake_N=z, lap_time_s=track.length / 40.0)


def test_track_map_numbers_the_corners_and_marks_start_finish_and_direction(dense_track):
    plt = pyplot()
    result = SimpleNamespace(track=dense_track, racing_line=_line_on_centre(dense_track), lap_time_s=1.0,
                             car_name="test", car=seed_car())
    fig, ax = plt.subplots(figsize=(8, 7))
    plot_line(result, ax)
    fig.canvas.draw()
    texts = _corner_texts(ax)
    assert len(texts) == count_corners(dense_track)
    assert _overlapping(texts, fig.canvas.get_renderer()) == []
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == [TRACK_EDGE, "start/finish", "driving direction"]
    arrow = [c for c in ax.texts if c.arrow_patch is not None and c.get_text() == ""]
    assert len(arrow) == 1
    tail, head = np.array(arrow[0].xyann), np.array(arrow[0].xy)
    heading = dense_track.at(np.array([0.0]))["heading"][0]
    assert np.dot(head - tail, [np.cos(heading), np.sin(heading)]) > 0      # along the driving direction
    plt.close(fig)


def test_profiles_show_steer_and_forces_and_name_the_edge_and_the_limit(dense_track):
    plt = pyplot()
    result = SimpleNamespace(track=dense_track, racing_line=_line_on_centre(dense_track), lap_time_s=1.0,
                             car_name="test", car=seed_car())
    fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    plot_profiles(result, axes)
    legends = [[t.get_text() for t in a.get_legend().get_texts()] for a in axes]
    assert CAR_LIMIT in legends[1] and TRACK_EDGE in legends[1]
    assert any("steer" in t for t in legends[2]) and {"drive force", "brake force (down)"} <= set(legends[3])
    fig.canvas.draw()
    assert _overlapping(_corner_texts(axes[0]), fig.canvas.get_renderer()) == []
    plt.close(fig)


@pytest.fixture
def sweep_table():
    import pandas as pd
    rows = [{"track": "default", "Cl": cl, "m": m, "lap_time_s": 60 + 2 * (m - 1300) / 100 - 3 * (cl - 1.0)}
            for cl in (0.9, 1.0, 1.1) for m in (1200.0, 1300.0)]
    return pd.DataFrame(rows)


def _captured(monkeypatch):
    import ocp.studies.sweep.plots as sp
    figs = []
    monkeypatch.setattr(sp, "save_png", lambda fig, path: figs.append(fig))
    return sp, figs


def test_sweep_heatmap_has_units_and_the_lap_time_in_every_cell(monkeypatch, sweep_table):
    sp, figs = _captured(monkeypatch)
    sp._heatmap(pyplot(), sweep_table, ("Cl", "m"), "default", None)
    ax = figs[0].axes[0]
    assert ax.get_xlabel() == "Cl (-)" and ax.get_ylabel() == "m (kg)"
    cells = sorted(float(t.get_text()) for t in ax.texts)
    assert cells == sorted(round(v, 3) for v in sweep_table["lap_time_s"])
    assert figs[0].axes[1].get_ylabel() == "lap time (s)"


def test_sweep_line_plot_tells_the_other_parameters_values_apart(monkeypatch, sweep_table):
    sp, figs = _captured(monkeypatch)
    sp._vs_parameter(pyplot(), sweep_table, ("Cl", "m"), "Cl", None)
    ax = figs[0].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["default, m = 1200 kg", "default, m = 1300 kg"]
    assert [len(line.get_xdata()) for line in ax.get_lines()] == [3, 3]
    assert ax.get_xlabel() == "Cl (-)"
