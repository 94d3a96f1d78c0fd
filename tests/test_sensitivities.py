"""Lap-time sensitivities (ocp.sensitivities) against central finite differences of re-solved laps.

The reference is independent of the envelope theorem: the lap is re-solved (warm-started from the
solution, IPOPT tolerance 1e-9) at ``p (1 +- 1e-3)`` and ``(T+ - T-) / (2 dp)`` is the derivative
of the reported lap time (one-sided, second order, for a value at its upper limit, e.g.
tum-racecar's ``C = 2.5``). The acceptance is 2 % or 1e-3 s per +1 %, whichever is larger; the
measured agreement is 1e-7 to 1e-3, so the tests also hold a tolerance near it (2e-3 relative or
1e-6 s per +1 %), which a dropped regularisation term (errors up to 4 %) fails.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

import ocp
from mphub_sym import seed_car, tum_racecar
from mphub_sym.tyre import peak_slip_angle, peak_slip_angle_derivatives
import ocp.studies.sensitivities as sens_mod
from ocp.studies.sensitivities import SCHEMA, sensitivities

FD_REL = 1e-4
"""Relative step of the finite differences. (At 1e-3 the truncation error of the central
difference reaches 3e-3 of dT/dm on the short lap, where the drive/brake split's blend through
coasting bends the lap time; at 1e-4 and 1e-5 the difference agrees with dT/dm to 4e-6 and 1e-7.)"""
FD_TOL = 1e-9
"""IPOPT tolerance of the base and the re-solved laps."""
TIGHT_REL, TIGHT_PER_PERCENT_S = 2e-3, 1e-6
"""The tolerance held near the measured agreement (relative, or absolute in s per +1 %)."""
ACCEPT_REL, ACCEPT_PER_PERCENT_S = 0.02, 1e-3
"""The acceptance: 2 % or 1e-3 s per +1 %."""

SHORT_TRACK, SHORT_STEP_M = "rounded_rectangle", 4.0
SHORT_PARAMS = ("m", "mu", "Cl", "Cd", "h", "P_max", "aero_balance", "width", "F_drive_max", "C_r")


def short_track_car():
    """tum-racecar with 120 kW instead of 230 kW, so that its power limit binds on the 315 m
    rounded rectangle (with 230 kW the 7 kN drive-force limit alone acts there)."""
    return tum_racecar().replace(P_max=120e3)


def finite_difference(base, name: str) -> float:
    """Central difference of the re-solved lap time in ``name`` (one-sided, second order, at
    the parameter's upper limit)."""
    car, v = base.car, getattr(base.car, name)
    dv = FD_REL * abs(v)
    hi = type(car).field_docs()[name]["hi"]
    points = (1, -1) if v + dv <= hi else (-1, -2)
    T = [ocp.solve_lap(base.track, car.replace(**{name: v + k * dv}), step_m=base.step_m, warm_start=base,
                       tol=FD_TOL).lap_time_s for k in points]
    if points == (1, -1):
        return (T[0] - T[1]) / (2 * dv)
    return (3 * base.lap_time_s - 4 * T[0] + T[1]) / (2 * dv)


def compare_with_fd(sens, fd: dict, rel: float, per_percent_s: float, values=None) -> list[str]:
    """Print both columns; return the parameters outside the tolerance (``values``: the
    derivatives to check, default ``sens.dT_dp``)."""
    bad = []
    print(f"\n{'parameter':14s} {'analytic dT/dp':>15s} {'finite diff.':>15s} {'rel':>9s} {'per +1 % (s)':>13s}")
    for name, ref in fd.items():
        i = sens.index(name)
        got = sens.dT_dp[i] if values is None else values[i]
        scale = abs(sens.values[i]) / 100
        err = abs(got - ref)
        print(f"{name:14s} {got:15.6e} {ref:15.6e} {err / max(abs(ref), 1e-300):9.1e} {got * scale:+13.6f}")
        if not (err <= rel * abs(ref) or err * scale <= per_percent_s):
            bad.append(name)
    return bad


@pytest.fixture(scope="module")
def short_lap():
    lap = ocp.solve_lap(ocp.load_track(SHORT_TRACK), short_track_car(), step_m=SHORT_STEP_M, tol=FD_TOL)
    assert lap.success, lap.status
    return lap


@pytest.fixture(scope="module")
def short_fd(short_lap):
    return {name: finite_difference(short_lap, name) for name in SHORT_PARAMS}


def test_sensitivities_match_finite_differences_of_re_solved_laps_on_a_short_track(short_lap, short_fd):
    sens = sensitivities(short_lap)
    assert sens.reliable, sens.warnings
    assert abs(sens.dT_per_percent_s[sens.index("P_max")]) > 1e-3, "the power limit must bind on this lap"
    assert compare_with_fd(sens, short_fd, ACCEPT_REL, ACCEPT_PER_PERCENT_S) == []
    assert compare_with_fd(sens, short_fd, TIGHT_REL, TIGHT_PER_PERCENT_S) == []


def test_a_dropped_multiplier_term_fails_the_finite_difference_check(short_lap, short_fd, monkeypatch):
    """The assembly with the constraints' multiplier term left out of the interval Lagrangian
    (dL/dq = d obj/dq only) must fail the same check."""
    monkeypatch.setattr(sens_mod, "_interval_lagrangian", lambda obj, g, lam: obj)
    sens_mod._sensitivity_functions.cache_clear()
    try:
        wrong = sensitivities(short_lap)
    finally:
        monkeypatch.undo()
        sens_mod._sensitivity_functions.cache_clear()
    # the acceptance (2 % or 1e-3 s per +1 %) catches the parameters with a large effect ...
    assert {"m", "mu", "Cl", "h", "P_max"} <= set(compare_with_fd(wrong, short_fd, ACCEPT_REL, ACCEPT_PER_PERCENT_S))
    # ... the tight tolerance every one but the bound-only ones (width, F_drive_max: no interval term)
    bound_only = {"width", "F_drive_max"}
    assert set(SHORT_PARAMS) - bound_only <= set(compare_with_fd(wrong, short_fd, TIGHT_REL, TIGHT_PER_PERCENT_S))


def test_the_regularisation_part_is_needed(short_lap, short_fd):
    """The derivative of the regularised objective (without the adjoint correction) is off by
    up to 4 % on this lap (C_r; P_max 1.8 %): it fails the tight tolerance, the corrected one
    passes it."""
    sens = sensitivities(short_lap)
    assert compare_with_fd(sens, short_fd, TIGHT_REL, TIGHT_PER_PERCENT_S, values=sens.dJ_dp) != []


def test_per_interval_shares_add_up_and_match_casadis_parameter_multipliers(short_lap):
    """The shares add up to the total (1e-9), and their envelope part equals -lam_p of CasADi's
    own derivative of the whole NLP (reverse AD through the map, not the interval assembly)."""
    sens = sensitivities(short_lap)
    total = sens.per_interval.sum(axis=1)
    assert np.all(np.abs(total - sens.dT_dp) <= 1e-9 * np.maximum(np.abs(sens.dT_dp), 1e-12))
    assert sens.kkt["interval_part_vs_casadi_lam_p"] < 1e-9
    assert sens.per_interval.shape == (len(sens.names), short_lap.n_intervals)


def test_peak_slip_angle_derivatives_match_finite_differences_of_the_root():
    B, C, E = 10.0, 1.9, 0.97
    got = peak_slip_angle_derivatives(B, C, E)
    for k, (dB, dC, dE) in enumerate(((1e-6, 0, 0), (0, 1e-6, 0), (0, 0, 1e-6))):
        h = dB + dC + dE
        fd = (peak_slip_angle(B + dB, C + dC, E + dE) - peak_slip_angle(B - dB, C - dC, E - dE)) / (2 * h)
        assert got[k] == pytest.approx(fd, rel=1e-6)


def test_sensitivities_json_follows_the_schema_and_infinite_limits_report_zero():
    lap = ocp.solve_lap(ocp.load_track(SHORT_TRACK), seed_car(), step_m=8.0)
    sens = sensitivities(lap)
    doc = json.loads(sens.to_json())
    assert doc["schema"] == SCHEMA == "mphub.sensitivities/1"
    assert doc["lap_time_s"] == pytest.approx(lap.lap_time_s)
    assert set(doc["parameters"]) == set(lap.car.names())
    for name, entry in doc["parameters"].items():
        assert set(entry) == {"value", "unit", "kind", "dT_dp", "dT_per_percent_s"}
        assert entry["kind"] == type(lap.car).field_docs()[name]["kind"]
        assert entry["dT_per_percent_s"] == pytest.approx(entry["dT_dp"] * (entry["value"] or 0) / 100, abs=1e-15)
    assert len(doc["per_interval"]["s_m"]) == lap.n_intervals
    assert set(doc["per_interval"]) == {"s_m", *lap.car.names()}
    for name in ("P_max", "F_drive_max", "F_brake_max", "delta_rate_max"):     # infinite on the seed car
        assert doc["parameters"][name]["dT_dp"] == 0 and doc["parameters"][name]["value"] is None
        assert "inf" in doc["zero_reasons"][name]
    assert "drive_split_f" in doc["notes"]            # no front Fx: the derivative without that constraint
    assert sens.reliable and doc["reliable"]


def test_an_unconverged_solve_is_marked_unreliable():
    lap = ocp.solve_lap(ocp.load_track(SHORT_TRACK), seed_car(), step_m=8.0, max_iter=3)
    assert not lap.success
    if lap.nlp.lam_g is None:
        with pytest.raises(ValueError, match="no multipliers"):
            sensitivities(lap)
        return
    sens = sensitivities(lap)
    assert not sens.reliable
    assert any("did not converge" in w for w in sens.warnings)


def test_mphub_lap_sensitivities_writes_the_files_and_prints_the_top_ten(tmp_path, capsys):
    from mphub_sym.cli import main as mphub_main
    out = tmp_path / "lap"
    code = mphub_main(["lap", "--track", SHORT_TRACK, "--car", "tum-racecar", "--step", "8", "--quiet",
                       "--sensitivities", "Cl", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    for name in ("sensitivities.json", "sensitivities.csv", "sensitivities.png", "sensitivities_distance.png",
                 "sensitivity_map.png", "racing_line.json", "summary.json"):
        assert (out / name).is_file(), name
    doc = json.loads((out / "sensitivities.json").read_text())
    setup = [n for n in doc["parameters"] if doc["parameters"][n]["kind"] == "setup"]
    top = sorted(setup, key=lambda n: -abs(doc["parameters"][n]["dT_per_percent_s"]))[:10]
    table = text[text.index("lap-time sensitivities"):]
    rows = [ln.split()[0] for ln in table.splitlines()[2:12]]
    assert rows == top                                          # the setup parameters by default
    assert "kg" in table and " s" in table                      # units of the values and of the change
    csv_rows = (out / "sensitivities.csv").read_text().splitlines()
    assert csv_rows[0].startswith("parameter,kind,unit,value,dT_dp") and len(csv_rows) == 1 + len(doc["parameters"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sensitivities"]["reliable"] is True
    from ocp.output.lap_files import LAP_FILES                            # the names a lap claims in its folder
    files = json.loads((out / ".mphub_manifest.json").read_text())["files"]
    assert "sensitivity_map.png" in files and set(files) <= set(LAP_FILES)


def test_an_unknown_map_parameter_is_refused_before_any_work(tmp_path, capsys):
    from mphub_sym.cli import main as mphub_main
    code = mphub_main(["lap", "--sensitivities", "downforce", "--out", str(tmp_path / "x")])
    assert code == 2
    assert "unknown car parameter 'downforce'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.perf
def test_sensitivities_cost_at_most_a_tenth_of_the_solve():
    """berlin_2018, tum-racecar, 3 m: measured 0.035 of solve_lap's time (0.040 of IPOPT's); on
    the default circuit, whose solve takes 28 iterations, 0.08 (0.096)."""
    import time
    t0 = time.perf_counter()
    lap = ocp.solve_lap(ocp.load_track("berlin_2018"), tum_racecar(), step_m=3.0)
    solve_s = time.perf_counter() - t0
    first = sensitivities(lap).cost_s          # builds the SX functions once per process
    costs = [sensitivities(lap).cost_s for _ in range(3)]
    assert np.median(costs) <= 0.1 * solve_s and first <= 0.1 * solve_s, (first, costs, solve_s)


FULL_PARAMS = ("m", "mu", "Cl", "Cd", "h", "P_max", "aero_balance")


@pytest.mark.slow
@pytest.mark.parametrize("track", ["default", "berlin_2018"])
def test_sensitivities_match_finite_differences_on_full_circuits(track):
    lap = ocp.solve_lap(ocp.load_track(track), tum_racecar(), step_m=3.0, tol=FD_TOL)
    assert lap.success
    sens = sensitivities(lap)
    assert sens.reliable, sens.warnings
    fd = {name: finite_difference(lap, name) for name in FULL_PARAMS}
    assert compare_with_fd(sens, fd, ACCEPT_REL, ACCEPT_PER_PERCENT_S) == []
    assert compare_with_fd(sens, fd, TIGHT_REL, TIGHT_PER_PERCENT_S) == []


def test_ranking_puts_setup_parameters_first_and_shows_the_others_on_request(short_lap):
    """Each kind's parameters by size, setup first; the printed ranking shows setup only unless
    asked (g and rho, which no team sets, ranked among them before)."""
    from mphub_sym.params import KINDS
    sens = sensitivities(short_lap)
    ranked = sens.ranked()
    kinds = [sens.kinds[n] for n in ranked]
    assert kinds == sorted(kinds, key=KINDS.index)                 # setup, then environment, then model
    for kind in KINDS:
        mine = [n for n in ranked if sens.kinds[n] == kind]
        size = [abs(sens.dT_per_percent_s[sens.index(n)]) for n in mine]
        assert size == sorted(size, reverse=True), kind
    assert abs(sens.dT_per_percent_s[sens.index("g")]) > abs(sens.dT_per_percent_s[sens.index("Cl")])
    printed = [ln.split()[0] for ln in sens_mod.report_lines(sens)[2:] if ln.startswith("  ") and not ln.startswith("  (")]
    assert printed and all(sens.kinds[n] == "setup" for n in printed if n in sens.names)
    assert "g" not in printed and "rho" not in printed and "A" not in printed
    every = [ln.split()[0] for ln in sens_mod.report_lines(sens, kinds=KINDS)[2:] if ln.split()[0] in sens.names]
    assert every.index("g") > max(every.index(n) for n in every if sens.kinds[n] == "setup")
    assert sens_mod.parse_kinds("all") == KINDS and sens_mod.parse_kinds("model, setup") == ("model", "setup")
    with pytest.raises(ValueError, match="unknown parameter kind 'weather'"):
        sens_mod.parse_kinds("setup,weather")


def test_the_parameters_asked_for_are_names_of_the_car():
    """``[5]`` ended in "sequence item 0: expected str instance" and ``"mu"`` was read as the
    parameters 'm' and 'u'."""
    from ocp.studies.sensitivities import _checked_names
    with pytest.raises(ValueError, match="unknown car parameter\\(s\\) 5; the car has m, Iz"):
        _checked_names([5])
    assert _checked_names("mu") == ("mu",)
