"""The circuits shipped as package data: every CSV has a manifest whose length and corner count
are those of the loaded track, every circuit loads by name (any case) with its own options, the
licence and attribution travel with the data, and no test reads outside the repository.

References: the manifests' recorded figures (written once from the TUM files, see
ocp/formats/track_data/README.md), recomputed here from the spline fit; a circle's single corner."""
from __future__ import annotations

import numpy as np
import pytest

import ocp
from ocp.formats.circuits import DATA_DIR, circuits, corner_spans, count_corners, find_circuit
from ocp.formats.track import TrackError, load_track_file

NAMES = sorted(circuits())


def test_29_circuits_each_with_a_manifest_licence_and_attribution():
    csvs = sorted(p for p in DATA_DIR.glob("*/*.csv"))
    assert len(csvs) == 29 == len(NAMES)
    for p in csvs:
        assert p.with_suffix(".toml").is_file(), p
    assert (DATA_DIR / "LICENSE.LGPL-3.0").read_text().startswith("                   GNU LESSER GENERAL PUBLIC LICENSE")
    readme = (DATA_DIR / "README.md").read_text()
    assert "TUMFTM/racetrack-database" in readme and "TUMFTM/global_racetrajectory_optimization" in readme
    assert "OpenStreetMap" in readme
    assert len(list((DATA_DIR / "rtdb" / "racelines").glob("*.csv"))) == 25


@pytest.mark.parametrize("name", NAMES)
def test_each_circuit_loads_by_name_with_its_manifests_length_and_corners(name):
    c = circuits()[name]
    track = ocp.load_track(name.upper())                      # names are case-insensitive
    assert track.name == name
    assert track.length == pytest.approx(c.length_m, abs=0.06)
    assert count_corners(track) == c.corners
    assert c.raceline is None or c.raceline.is_file()


def test_the_loading_options_are_the_ones_the_files_need():
    """Without its options a circuit that needs them is refused with the advice that works."""
    needs = {n: (c.allow_crossings, c.clip_inner_width) for n, c in circuits().items() if c.allow_crossings or c.clip_inner_width}
    assert needs == {"Suzuka": (True, False), "Austin": (False, True), "MexicoCity": (False, True),
                     "Norisring": (False, True), "Shanghai": (False, True)}
    with pytest.raises(TrackError, match="intersects itself"):
        load_track_file(find_circuit("suzuka").path)
    with pytest.raises(TrackError, match="clip_inner_width"):
        load_track_file(find_circuit("austin").path, smoothing=1000.0)   # more smoothing does not help
    assert ocp.load_track("Austin").length > 5000


def test_unknown_names_suggest_the_closest_and_paths_stay_paths(tmp_path):
    with pytest.raises(TrackError, match=r"did you mean (\w+ or )?Spa\?"):
        ocp.load_track("Spaa")
    with pytest.raises(FileNotFoundError):
        ocp.load_track(tmp_path / "Spa.csv")                  # a path is never taken for a name


def test_a_circle_is_one_corner_and_a_stadium_two():
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    circle = ocp.track_from_points(100 * np.cos(t), 100 * np.sin(t), 5.0, 5.0, smoothing=0)
    assert corner_spans(circle) == [(0.0, pytest.approx(circle.length))]
    # two 50 m half-circles joined by 200 m straights: two corners of about pi * 50 m each
    a = np.linspace(-np.pi / 2, np.pi / 2, 30)
    x = np.concatenate([np.linspace(0, 200, 20, endpoint=False), 200 + 50 * np.cos(a),
                        np.linspace(200, 0, 20, endpoint=False)[1:], -50 * np.cos(a)])
    y = np.concatenate([np.zeros(20), 50 + 50 * np.sin(a), np.full(19, 100.0), 50 - 50 * np.sin(a)])
    stadium = ocp.track_from_points(x, y, 5.0, 5.0, smoothing=0)
    spans = corner_spans(stadium)
    assert len(spans) == 2
    for a0, a1 in spans:
        assert (a1 - a0) % stadium.length == pytest.approx(np.pi * 50, rel=0.15)


def test_mphub_tracks_lists_every_circuit(capsys):
    from mphub_sym.cli import main
    assert main(["tracks"]) == 0
    out = capsys.readouterr().out
    for name in NAMES + ["default"]:
        assert f"\n{name} " in out
    assert "29 circuits" in out
