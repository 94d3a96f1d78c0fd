"""Parameter sets: validation, vector round trip, named sets, TOML loading."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import mphub_sym as ms
from mphub_sym.params import AERO_MAP_FIELDS, CarParams, BridgeParams


def test_seed_car_has_the_reference_figures():
    p = ms.seed_car()
    assert (p.m, p.Iz, p.a, p.b, p.h, p.track_f, p.g) == (1300, 1700, 1.35, 1.35, 0.5, 1.6, 9.81)
    assert (p.B_f, p.C_f, p.E_f, p.mu, p.k_load) == (10, 1.9, 0.97, 1.3, 0.10)
    assert p.Fz0 == pytest.approx(1300 * 9.81 / 4)
    assert (p.rho, p.Cd, p.Cl, p.A, p.aero_balance, p.tllt_f) == (1.225, 0.9, 1.0, 1.8, 0.45, 0.5)


def test_seed_car_downforce_at_60_mps_is_about_30_percent_of_weight():
    p = ms.seed_car()
    from mphub_sym.aero import downforce
    assert downforce(60.0, 0.0, p.rho, p.Cl, p.A) / (p.m * p.g) == pytest.approx(0.31, abs=0.02)


def test_tum_racecar_friction_equals_its_published_form():
    p = ms.tum_racecar()
    from mphub_sym.tyre import peak_force
    for Fz in (1000.0, 3000.0, 5000.0):
        assert float(peak_force(Fz, p.mu, p.k_load, p.Fz0)) == pytest.approx(1.0 * Fz * (1 - 0.1 * Fz / 3000), rel=1e-13)
    q = 0.5 * p.rho * p.A
    assert q * p.Cd == pytest.approx(0.75) and q * p.Cl * p.aero_balance == pytest.approx(0.45)
    assert q * p.Cl * (1 - p.aero_balance) == pytest.approx(0.75)


def test_vector_round_trip():
    for p in (ms.seed_car(), ms.tum_racecar()):
        assert CarParams.from_vector(p.vector()) == p
    assert BridgeParams.from_vector(ms.seed_bridge().vector()) == ms.seed_bridge()


@pytest.mark.parametrize("field, value", [("m", 0.0), ("m", -5.0), ("mu", 0.0), ("tllt_f", 1.2),
                                          ("tllt_f", -0.1), ("aero_balance", 2.0), ("Iz", float("nan")),
                                          ("h", float("inf")), ("a", -1.0)])
def test_non_physical_car_parameter_raises_naming_field_and_value(field, value):
    with pytest.raises(ValueError, match=rf"CarParams\.{field}") as err:
        ms.seed_car().replace(**{field: value})
    assert "nan" in str(err.value) or "inf" in str(err.value) or repr(value) in str(err.value)


@pytest.mark.parametrize("field, value, limit", [
    ("m", 1e300, r"\[1, 100000\]"), ("m", 1e-300, r"\[1, 100000\]"), ("mu", 1e9, r"\[0\.01, 5\]"),
    ("mu", 1e-9, r"\[0\.01, 5\]"), ("h", 100.0, r"\[0, 5\]"), ("a", 21.0, r"\(0, 20\]"), ("Cl", 25.0, r"\[0, 20\]"),
    ("v_max", 500.0, r"\(0, 400\]"), ("g", 1e4, r"\(0, 100\]")])
def test_a_car_far_outside_any_cars_range_is_refused_by_name(field, value, limit):
    """A finite but absurd value (a car of 1e300 kg, a CoG 100 m high, a friction coefficient of
    1e9) used to pass and end in NaN derivatives, a failed restoration or a 177 s lap of a car no
    one builds; each field now has a physical range, named in the message."""
    with pytest.raises(ValueError, match=rf"CarParams\.{field} = .* outside the physical range {limit}"):
        ms.seed_car().replace(**{field: value})
    for car in (ms.seed_car(), ms.tum_racecar()):     # the named cars lie well inside
        assert car.replace(**{field: getattr(car, field)}) == car


@pytest.mark.parametrize("value", ["1300", b"1300", " 1e3 ", 1300 + 0j])
def test_a_car_value_given_as_text_or_complex_is_refused(value):
    """float() read '1300', b'1300' and ' 1e3 ' as numbers: a car built from text that was never
    checked as a number."""
    with pytest.raises(ValueError, match=r"CarParams\.m must be a real number in kg, got"):
        ms.seed_car().replace(m=value)


@pytest.mark.parametrize("field, value", [("L", 0.0), ("L", -40.0), ("EI", 0.0), ("mbar", -1.0), ("zeta", 1.5)])
def test_non_physical_bridge_parameter_raises(field, value):
    with pytest.raises(ValueError, match=rf"BridgeParams\.{field} = {value!r}"):
        ms.seed_bridge().replace(**{field: value})


def test_wrong_length_vector_raises():
    with pytest.raises(ValueError, match="needs"):
        CarParams.from_vector(np.ones(3))


@settings(max_examples=50, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(CarParams.names()))
def test_any_car_value_is_either_accepted_in_range_or_rejected_by_name(value, field):
    try:
        p = ms.seed_car().replace(**{field: value})
    except ValueError as err:
        assert f"CarParams.{field}" in str(err) or "v_min" in str(err)
    else:
        assert np.isfinite(getattr(p, field)) or getattr(p, field) == float("inf")


def test_car_from_toml_overrides_and_rejects_unknown_keys(tmp_path):
    good = tmp_path / "car.toml"
    good.write_text('base = "tum-racecar"\nm = 1250.0\n')
    assert ms.load_car_toml(good) == ms.tum_racecar().replace(m=1250.0)
    bad = tmp_path / "bad.toml"
    bad.write_text("mass = 1250.0\n")
    with pytest.raises(ValueError, match="unknown car parameter"):
        ms.load_car_toml(bad)
    assert ms.car_by_name("seed") == ms.seed_car()
    with pytest.raises(ValueError, match="unknown car"):
        ms.car_by_name("formula-e")


@pytest.mark.parametrize("name", ["seed", "tum-racecar"])
def test_every_value_mphub_car_show_prints_is_the_short_decimal_it_was_meant_to_be(name, capsys):
    """Reference: what a person writes. Each printed value reads back to the car's float, is that
    float's shortest repr, and has at most 8 significant digits (no 1.7499999999999998)."""
    from mphub_sym.cli import main
    assert main(["car", "--show", name]) == 0
    top, table = capsys.readouterr().out.split("[aero_map]\n")
    values = dict(line.split(" = ") for line in top.splitlines()
                  if line and not line.startswith("#") and not line.startswith("base"))
    car = ms.car_by_name(name)
    assert set(values) == set(CarParams.names()) - {"Cl", "Cd", "aero_balance", *AERO_MAP_FIELDS}
    for line in table.splitlines():   # the map's levels and values as written: short decimals too
        key, text = line.split(" = ")
        for item in text.strip("[]").split(", "):
            assert repr(float(item)) == item and len(item.replace("0.", "").strip("0")) <= 8, (key, item)
    for key, text in values.items():
        if text == "inf":
            assert getattr(car, key) == float("inf"), key
            continue
        assert float(text) == getattr(car, key) and repr(float(text)) == text, (key, text)
        mantissa = text.lower().split("e")[0].replace("-", "").replace(".", "").strip("0")
        assert len(mantissa) <= 8, (key, text)


def test_tum_racecar_aero_and_rates_are_tums_figures_exactly():
    """Reference: TUM's racecar.ini: drag 0.75 v^2, downforce 1.2 v^2 (0.45 of it front), steer
    0.35 rad in 0.2 s, drive 7 kN and brake 20 kN in 0.05 s, friction 1.0 - Fz / 30000."""
    p = ms.tum_racecar()
    q = 0.5 * p.rho * p.A
    assert (q * p.Cd, q * p.Cl, q * p.Cl * p.aero_balance) == pytest.approx((0.75, 1.2, 0.45), rel=1e-15)
    assert (p.delta_rate_max, p.F_drive_rate_max, p.F_brake_rate_max) == pytest.approx(
        (0.35 / 0.2, 7e3 / 0.05, 20e3 / 0.05), rel=1e-15)
    assert (p.mu * (1 + p.k_load), p.mu * p.k_load / p.Fz0) == pytest.approx((1.0, 0.1 / 3000), rel=1e-15)


@pytest.mark.parametrize("key, hint", [("mass", "'m'"), ("Mass", "'m'"), ("yaw_inertia", "'Iz'"),
                                       ("inertia", "'Iz'"), ("cog_height", "'h'"), ("wheelbase", "'a' or 'b'"),
                                       ("friction", "'mu'"), ("drag", "'Cd'"), ("downforce", "'Cl'"),
                                       ("lift", "'Cl'"), ("area", "'A'"), ("power", "'P_max'"),
                                       ("cd", "'Cd'"), ("MU", "'mu'"), ("p_max", "'P_max'"), ("delta_mx", "'delta_max'")])
def test_an_unknown_car_key_suggests_the_field_meant(tmp_path, key, hint):
    path = tmp_path / "car.toml"
    path.write_text(f"{key} = 1.0\n")
    with pytest.raises(ValueError, match=f"car.toml:1: unknown car parameter '{key}'; did you mean {hint}"):
        ms.load_car_toml(path)


def test_an_unknown_car_key_far_from_every_field_gets_no_guess(tmp_path):
    path = tmp_path / "car.toml"
    path.write_text("colour = 1.0\n")
    with pytest.raises(ValueError, match=r"unknown car parameter 'colour' \(mphub car --show seed lists them\)"):
        ms.load_car_toml(path)


def test_car_names_are_case_insensitive_in_car_by_name_base_and_car_toml(tmp_path):
    assert ms.car_by_name("SEED") == ms.car_by_name("Seed") == ms.seed_car()
    assert ms.car_by_name("TUM-RACECAR") == ms.tum_racecar()
    path = tmp_path / "car.toml"
    path.write_text('base = "Tum-Racecar"\nm = 1250.0\n')
    assert ms.load_car_toml(path) == ms.tum_racecar().replace(m=1250.0)
    from mphub_sym.params import car_toml
    assert car_toml("SEED") == car_toml("seed")
    with pytest.raises(ValueError, match="unknown car 'seeds'"):
        ms.car_by_name("seeds")


def test_v_min_at_or_above_v_max_is_refused_on_construction_and_in_raw_vectors():
    with pytest.raises(ValueError, match=r"v_min = 90 m/s must be below v_max = 90 m/s"):
        ms.seed_car().replace(v_min=90.0)
    P = np.column_stack([ms.seed_car().vector(), ms.seed_car().replace(v_max=5.0).vector()])
    P[CarParams.names().index("v_min"), 1] = 6.0
    with pytest.raises(ValueError, match="v_min"):
        CarParams.check_vectors(P)
    CarParams.check_vectors(P[:, :1])


@pytest.mark.parametrize("cls", [CarParams, BridgeParams], ids=["CarParams", "BridgeParams"])
def test_every_parameter_names_its_kind(cls):
    from mphub_sym.params import KINDS
    kinds = cls.kinds()
    assert set(kinds) == set(cls.names()) and set(kinds.values()) <= set(KINDS)


def test_the_kinds_follow_the_rule_in_the_field_docs():
    """What a team sets is setup; gravity and air are environment; tyre and numerical
    coefficients (mu included: the tyre-road friction is fitted, not set) and the aero reference
    area are model."""
    kinds = CarParams.kinds()
    for name in ("m", "Cl", "Cd", "aero_balance", "tllt_f", "brake_split_f", "drive_split_f", "h"):
        assert kinds[name] == "setup", name
    assert kinds["g"] == kinds["rho"] == "environment"
    for name in ("B_f", "C_r", "E_f", "mu", "k_load", "Fz0", "vx_min_slip", "A", "ellipse_load_sensitivity"):
        assert kinds[name] == "model", name


def test_a_field_without_a_kind_fails_loudly():
    from mphub_sym.params import _p
    with pytest.raises(TypeError, match="kind"):
        _p("kg", "a new mass")
    with pytest.raises(ValueError, match="kind must be one of"):
        _p("kg", "a new mass", kind="tuning")
