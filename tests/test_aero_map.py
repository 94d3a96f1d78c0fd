"""The aero map: a table from the wing level to Cl, Cd and aero balance in the car file."""
import casadi as ca
import numpy as np
import pytest

import mphub_sym as ms
from mphub_sym.aero import aero_coefficients
from mphub_sym.params import AERO_MAP_FIELDS, CarParams, car_toml, fit_aero_map, load_car_toml

LEVELS = [0.0, 0.25, 0.5, 0.75, 1.0]


def shape(d, c):
    return c[0] * d + c[1] * d ** 2 + c[2] * d ** 3


# hand-chosen maps: Cl = 1.2 exp(s), Cd = 0.8 exp(s), balance odds 0.44/0.56 exp(s) with cubics s
# in d = wing - 0.5; a table of 5 levels of such a map is fitted exactly
CL, CD, BAL = (0.5, -0.3, 0.2), (0.3, 0.4, -0.1), (-0.4, 0.1, 0.05)


def cl(w):
    return 1.2 * np.exp(shape(w - 0.5, CL))


def cd(w):
    return 0.8 * np.exp(shape(w - 0.5, CD))


def bal(w):
    odds = 0.44 / 0.56 * np.exp(shape(w - 0.5, BAL))
    return odds / (1 + odds)


TABLE = {"wing": LEVELS, "Cl": [float(cl(w)) for w in LEVELS], "Cd": [float(cd(w)) for w in LEVELS],
         "aero_balance": [float(bal(w)) for w in LEVELS]}


def test_map_of_a_log_cubic_table_gives_the_map_between_its_levels():
    """Reference: the closed forms the table was written from, at wing levels between the table's."""
    car = ms.seed_car().replace(**fit_aero_map(TABLE))
    for w in (0.1, 0.33, 0.5, 0.9):
        Cl, Cd, b = aero_coefficients(car.replace(wing=w))
        assert float(Cl) == pytest.approx(cl(w), rel=1e-13)
        assert float(Cd) == pytest.approx(cd(w), rel=1e-13)
        assert float(b) == pytest.approx(bal(w), rel=1e-13)


def test_map_slope_in_the_wing_level_is_the_closed_form_derivative_symbolically():
    """Reference: d/dw of 1.2 exp(s), Cl(w) (c1 + 2 c2 d + 3 c3 d^2), against CasADi's derivative
    through the car's parameter vector (the map is differentiable where the NLP needs it)."""
    car = ms.seed_car().replace(**fit_aero_map(TABLE))
    pv, view = CarParams.symbolic("p")
    dCl = ca.Function("dCl", [pv], [ca.jacobian(aero_coefficients(view)[0], pv)[CarParams.names().index("wing")]])
    for w in (0.0, 0.3, 0.8):
        d = w - 0.5
        slope = cl(w) * (CL[0] + 2 * CL[1] * d + 3 * CL[2] * d ** 2)
        assert float(dCl(car.replace(wing=w).vector())) == pytest.approx(slope, rel=1e-12)


def test_every_wing_level_of_any_map_is_admissible():
    """Log-cubics: Cl, Cd >= 0 and the balance within [0, 1] at every level, even for the largest
    coefficients a car admits."""
    steep = ms.seed_car().replace(**{k: (20.0 if i % 2 else -20.0) for i, k in enumerate(AERO_MAP_FIELDS)})
    for w in np.linspace(0, 1, 21):
        Cl, Cd, b = (float(c) for c in aero_coefficients(steep.replace(wing=w)))
        assert Cl >= 0 and Cd >= 0 and 0 <= b <= 1 and np.isfinite(Cl + Cd)


def test_a_car_without_map_sees_its_fields_exactly_at_every_wing_level():
    bare = ms.seed_car().replace(**{k: 0.0 for k in AERO_MAP_FIELDS})
    for w in (0.0, 0.37, 1.0):
        assert tuple(float(c) for c in aero_coefficients(bare.replace(wing=w))) == (1.0, 0.9, 0.45)


@pytest.mark.parametrize("make", [ms.seed_car, ms.tum_racecar])
def test_shipped_cars_at_wing_half_move_exactly_as_without_their_map(make):
    """The shipped cars' maps pass through their own Cl, Cd, balance at wing 0.5: the car's
    derivative and its lap-time forces are the same bits with and without the map."""
    car = make()
    bare = car.replace(**{k: 0.0 for k in AERO_MAP_FIELDS})
    assert car.has_aero_map() and not bare.has_aero_map()
    x, u = [0.0, 0.0, 0.1, 40.0, 0.5, 0.2], [0.05, 0.6, 0.0]
    rhs = ms.registry.car_rhs()
    assert np.array_equal(np.array(rhs(x, u, car.vector())), np.array(rhs(x, u, bare.vector())))
    low = np.array(rhs(x, u, car.replace(wing=0.0).vector()))
    assert not np.array_equal(low, np.array(rhs(x, u, car.vector())))   # the wing does act


def test_wheel_loads_add_up_to_weight_plus_the_maps_downforce():
    """Reference: m g + 1/2 rho Cl(w) A v^2 with Cl(w) the hand map."""
    car = ms.seed_car().replace(**fit_aero_map(TABLE), wing=0.2)
    x, u = [0.0, 0.0, 0.0, 50.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    Fz = np.array(ms.registry.car_diagnostics()(x, u, car.vector())[0]).ravel()
    assert Fz.sum() == pytest.approx(car.m * car.g + 0.5 * car.rho * cl(0.2) * car.A * 50.0 ** 2, rel=1e-12)


def test_car_file_aero_map_table_loads_fits_and_prints(tmp_path):
    path = tmp_path / "car.toml"
    rows = "\n".join(f"{k} = {v!r}" for k, v in TABLE.items())
    path.write_text(f'base = "seed"\nwing = 0.2\n[aero_map]\n{rows}\n')
    car = load_car_toml(path)
    assert car.wing == 0.2 and float(aero_coefficients(car)[0]) == pytest.approx(cl(0.2), rel=1e-13)
    again = tmp_path / "again.toml"
    from mphub_sym.params import car_file_text
    again.write_text(car_file_text(car, "seed", ["# test"]))
    assert np.allclose(load_car_toml(again).vector()[:-len(AERO_MAP_FIELDS)], car.vector()[:-len(AERO_MAP_FIELDS)],
                       rtol=1e-14)
    assert np.allclose(load_car_toml(again).aero_map_table()["Cl"], car.aero_map_table()["Cl"], rtol=1e-14)


@pytest.mark.parametrize("name", ["seed", "tum-racecar"])
def test_mphub_car_show_prints_the_illustrative_map_and_reads_back_the_same_car(name, tmp_path):
    text = car_toml(name)
    assert "[aero_map]" in text and "ILLUSTRATIVE" in text
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert load_car_toml(path) == ms.car_by_name(name)


@pytest.mark.parametrize("body, words", [
    ('Cl = 1.0\n[aero_map]\nwing = [0.0, 1.0]\nCl = [1.0, 2.0]\nCd = [1.0, 1.0]\naero_balance = [0.4, 0.4]',
     "car.toml:1: Cl is set by the [aero_map] table"),
    ('[aero_map]\nwing = [0.0, 1.0]\nCl = [1.0, 2.0]\nCd = [1.0, 1.0]', "aero map: no column aero_balance"),
    ('[aero_map]\nwing = [0.5, 0.2]\nCl = [1.0, 2.0]\nCd = [1.0, 1.0]\naero_balance = [0.4, 0.4]',
     "wing levels must increase within [0, 1]"),
    ('[aero_map]\nwing = [0.0, 0.5, 1.0]\nCl = [-0.5, 1.0, 2.0]\nCd = [1.0, 1.0, 1.0]\naero_balance = [0.4, 0.4, 0.4]',
     "aero map column Cl must be positive at every level"),
    ('[aero_map]\nwing = [0.0, 0.5, 1.0]\nCl = [1.0, 1.0, 2.0]\nCd = [1.0, 1.0, 1.0]\naero_balance = [0.4, 1.0, 0.4]',
     "aero map column aero_balance must lie within (0, 1)"),
    ('[aero_map]\nwing = [0.0, 1.0]\nCl = [1.0, 2.0]\nCd = [1.0, 1.0]\naero_balance = [0.4, 0.4]\nCx = [1, 2]',
     "unknown aero map column 'Cx'"),
])
def test_a_bad_aero_map_is_refused_naming_the_file_and_what(body, words, tmp_path):
    path = tmp_path / "car.toml"
    path.write_text(body + "\n")
    with pytest.raises(ValueError) as err:
        load_car_toml(path)
    assert words in str(err.value) and str(path) in str(err.value)
