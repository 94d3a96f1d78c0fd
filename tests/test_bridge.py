"""Layer-1 checks of the modal bridge against P L^3/48EI, a beam FEM and Frýba's solution."""
import json
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

import mphub_sym as ms
from mphub_sym import registry, verify
from mphub_sym.bridge_reference import fem_simply_supported_frequencies, fryba_midspan_deflection

PB = ms.seed_bridge()


def test_static_midspan_deflection_matches_the_truncated_series_and_PL3_48EI():
    series, truncation = verify.check_static_midspan_deflection()
    assert series.passed and series.value <= 1e-13, series
    assert truncation.passed and truncation.value < 1e-3, truncation


def test_first_frequency_is_2_60_Hz_and_modes_match_hermite_fem():
    assert PB.omega(1) / (2 * np.pi) == pytest.approx(2.60, abs=0.005)
    for row in verify.check_frequencies_vs_fem():
        assert row.passed, row


def test_fem_reference_converges_to_the_analytic_frequency():
    coarse = fem_simply_supported_frequencies(PB, 4, 1)[0]
    fine = fem_simply_supported_frequencies(PB, 40, 1)[0]
    assert abs(fine / PB.omega(1) - 1) < abs(coarse / PB.omega(1) - 1) < 1e-2


def test_moving_load_crossing_matches_fryba_closed_form():
    row, = verify.check_fryba_crossings(alphas=(0.05, 0.2, 0.5))
    assert row.passed and row.value < 1e-9


def test_dynamic_amplification_at_0_5_and_60_mps_matches_fryba():
    slow, fast = verify.check_dynamic_amplification()
    assert slow.passed, slow       # 0.99928 both: the 6-mode static truncation, quasi-static
    assert fast.passed, fast       # model 1.35089, Frýba 1.35097 (250 Hz samples miss the peak)


def test_midspan_bending_moment_matches_the_truncated_series_and_tends_to_PL_over_4():
    for row in verify.check_bending_moment():
        assert row.passed, row


def test_load_off_the_span_applies_no_force_and_spans_are_independent():
    rhs = registry.bridge_rhs(6, 3)
    z0 = np.zeros(36)
    for s in (-1.0, 121.0):
        assert np.abs(np.array(rhs(z0, s, 1e4, PB.vector()))).max() == 0
    zdot = np.array(rhs(z0, 60.0, 1e4, PB.vector())).ravel()
    assert np.abs(zdot[:12]).max() == 0 and np.abs(zdot[24:]).max() == 0 and np.abs(zdot[12:24]).max() > 0


def test_coupled_step_loads_the_span_with_weight_plus_downforce():
    P = ms.seed_car()
    step = registry.coupled_step()
    x = np.array([0, 0, 0, 50.0, 0, 0])
    _, s1, z1 = step(x, [0, 0.2, 0], 58.0, np.zeros(36), P.vector(), PB.vector())
    assert float(s1) == pytest.approx(58.0 + 50.0 * 0.004, rel=1e-3)
    # the middle span's first-mode acceleration after one step matches the total load
    from mphub_sym.aero import downforce
    load = P.m * P.g + float(downforce(50.0, 0.0, P.rho, P.Cl, P.A))
    qd1 = float(z1[12 + 6])
    expected = load * np.sin(np.pi * (58.0 + 25 * 0.004 - 40) / 40) / (0.5 * PB.mbar * PB.L) * 0.004
    assert qd1 == pytest.approx(expected, rel=2e-2)


def test_bridge_step_rejects_wrong_state_length():
    with pytest.raises(RuntimeError):
        registry.bridge_step()(np.zeros(5), 0.0, 1.0, 1.0, PB.vector())


def test_mphub_verify_passes_every_row_and_prints_json():
    out = subprocess.run([sys.executable, "-m", "mphub_sym.cli", "verify", "--json"],
                         capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stdout + out.stderr
    rows = json.loads(out.stdout)
    assert len(rows) >= 20 and all(r["passed"] for r in rows)
    assert {"check", "reference", "value", "tolerance", "sense", "passed"} <= set(rows[0])
    # every row's verdict is its value against its tolerance in its sense (no row passes by fiat)
    for r in rows:
        assert r["passed"] == (r["value"] <= r["tolerance"] if r["sense"] == "<=" else r["value"] >= r["tolerance"]), r


def test_mphub_verify_exits_nonzero_when_a_row_fails(monkeypatch, capsys):
    failing = lambda: [verify.Row.error("deliberately failing", "reference", 1.0, 0.5),
                       verify.Row.at_least("effect too small", "bound", 0.4, 0.5)]
    assert [r.passed for r in failing()] == [False, False]
    assert verify.Row.at_least("effect", "bound", 0.6, 0.5).passed
    monkeypatch.setattr(verify, "CHECKS", [failing])
    from mphub_sym.cli import verify as verify_command
    assert verify_command.run(type("Args", (), {"json": False})()) == 1
    assert "FAIL" in capsys.readouterr().out
