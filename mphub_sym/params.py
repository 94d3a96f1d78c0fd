"""Parameter sets as frozen dataclasses, convertible to a vector and back.

Every field carries its SI unit and the physical range it must lie in (``metadata``). Values are
validated on construction: a non-finite or out-of-range value raises ``ValueError`` naming the
field and the value. A parameter set converts to a flat vector (``vector()``) so that a generated
function can take the parameters as an input, and a symbolic vector can be viewed through the same
field names (``symbolic_view``) so that the physics reads ``p.m``, ``p.mu`` whatever the backend.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from typing import Any, Sequence

import casadi as ca
import numpy as np

__all__ = [
    "CarParams",
    "BridgeParams",
    "ParamView",
    "seed_car",
    "seed_bridge",
    "tum_racecar",
    "load_car_toml",
    "car_by_name",
    "car_toml",
    "CAR_NAMES",
    "named_car",
    "field_suggestion",
    "is_real_number",
    "KINDS",
    "fit_aero_map",
    "AERO_MAP_FIELDS",
    "AERO_MAP_LEVELS",
]

_INF = float("inf")


KINDS = ("setup", "environment", "model")
"""The kinds of a parameter, named in every field's metadata (``kind``), by one rule:

* ``setup``: a property of the car that its team chooses, at the track or in its design: mass and
  its distribution (``m``, ``Iz``, ``a``, ``b``, ``h``), track widths, the aero coefficients
  ``Cd``, ``Cl`` and ``aero_balance``, the roll-moment split ``tllt_f``, the brake and drive
  splits, the power, force and steering limits, the car's width with its margin;
* ``environment``: what the car meets and no one on the team changes: gravity ``g``, air density
  ``rho``, the structure it crosses (a viaduct's span, stiffness, mass and damping);
* ``model``: a coefficient of how the model describes the car, fitted or chosen by the modeller
  rather than set on the car: the tyre's Magic Formula and friction (``B``, ``C``, ``E``, ``mu``,
  ``k_load``, ``Fz0``, ``c_roll``; ``mu`` is the tyre-road friction, which a team cannot set at
  the track and a tyre model fits), the aero reference area ``A`` (a convention: a wing changes the
  products ``Cl A`` and ``Cd A``, and ``Cl``, ``Cd`` carry the change), the slip-angle floor
  ``vx_min_slip``, the handbrake's loss, the friction ellipse's load sensitivity, the actuators'
  and driver's rate limits, and the lap-time problem's speed bounds.
"""


def _p(unit: str, doc: str, lo: float = -_INF, hi: float = _INF, *, kind: str, lo_open: bool = False,
       allow_inf: bool = False, default: float | None = None):
    """A parameter field with its unit, documentation, admissible range and ``kind`` (one of
    :data:`KINDS`; no default, so a new field must name its kind)."""
    if kind not in KINDS:
        raise ValueError(f"a parameter's kind must be one of {KINDS}, got {kind!r}")
    meta = {"unit": unit, "doc": doc, "lo": lo, "hi": hi, "lo_open": lo_open, "allow_inf": allow_inf,
            "kind": kind}
    if default is None:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def range_text(meta) -> str:
    """A field's admissible range as text, e.g. ``(0, inf]`` or ``[0, 1]``."""
    left = "(" if meta["lo_open"] else "["
    hi = meta["hi"]
    right = "]" if (np.isfinite(hi) or meta["allow_inf"]) else ")"
    fmt = lambda v: "inf" if v == _INF else ("-inf" if v == -_INF else f"{v:g}")
    return f"{left}{fmt(meta['lo'])}, {fmt(hi)}{right}"


def field_table(cls) -> str:
    """The fields of a parameter set as a numpydoc ``Parameters`` list (name, unit, range, meaning)."""
    lines = ["Parameters", "----------"]
    for f in fields(cls):
        m = f.metadata
        lines.append(f"{f.name} : float, {m['unit']}, {range_text(m)}, {m['kind']}")
        lines.append(f"    {m['doc']}")
    return "\n".join(lines)


def is_real_number(value) -> bool:
    """Whether ``value`` is a real number, finite or not: an ``int``, a ``float`` or a NumPy
    integer or floating scalar, and not a ``bool`` (which Python counts as an ``int``)."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))


# The admissible values of a field, written once for a float (construction) and for a numpy array
# of them (``check_vectors``): plain comparisons, which give a bool for a float and run without numpy.
def _not_finite(meta, v):
    """Where ``v`` is NaN, or infinite where the field does not admit it (``allow_inf`` admits
    ``+inf`` only)."""
    return (v != v) | (v == -_INF) | ((v == _INF) & (not meta["allow_inf"]))


def _outside(meta, v):
    """Where ``v`` lies outside the field's range ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    below = v <= meta["lo"] if meta["lo_open"] else v < meta["lo"]
    return below | (v > meta["hi"])


class _ParamSet:
    """Mixin: validation, vector conversion, symbolic views."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            meta = f.metadata
            if isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{type(self).__name__}.{f.name} must be a real number in {meta['unit']}, "
                                 f"got the boolean {bool(value)}")
            if isinstance(value, (str, bytes, complex, np.complexfloating)):
                raise ValueError(f"{type(self).__name__}.{f.name} must be a real number in {meta['unit']}, "
                                 f"got {value!r}")
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{type(self).__name__}.{f.name} must be a real number, got {value!r}") from None
            if _not_finite(meta, value):
                raise ValueError(f"{type(self).__name__}.{f.name} must be finite, got {value!r}")
            if _outside(meta, value):
                raise ValueError(
                    f"{type(self).__name__}.{f.name} = {value!r} {meta['unit']} is outside the physical "
                    f"range {range_text(meta)}: {meta['doc']}"
                )
            object.__setattr__(self, f.name, value)
        self._check_consistency()

    def _check_consistency(self) -> None:
        """Cross-field checks; overridden where needed."""

    @classmethod
    def _inconsistent_columns(cls, P: np.ndarray) -> list[int]:
        """Columns of ``P`` that fail the cross-field checks; overridden where needed."""
        return []

    @classmethod
    def field_docs(cls) -> dict[str, dict]:
        """Every field's metadata by name: ``unit``, ``doc``, ``lo``, ``hi``, ``lo_open``, ``allow_inf``,
        ``kind``."""
        return {f.name: dict(f.metadata) for f in fields(cls)}

    @classmethod
    def kinds(cls) -> dict[str, str]:
        """Every field's kind by name (``setup``, ``environment`` or ``model``: :data:`KINDS`)."""
        return {f.name: f.metadata["kind"] for f in fields(cls)}

    @classmethod
    def check_vectors(cls, P) -> None:
        """Validate parameter vectors without building objects: ``P`` is ``(size,)`` or
        ``(size, n)`` (one column a set). Raises ``ValueError`` naming the field, the column and
        the value, like construction does (cross-field checks included)."""
        P = np.asarray(P, dtype=float)
        if P.ndim == 1:
            P = P[:, None]
        if P.ndim != 2 or P.shape[0] != cls.size():
            raise ValueError(f"{cls.__name__} vectors must have {cls.size()} rows, got shape {P.shape}")
        for i, f in enumerate(fields(cls)):
            m, row = f.metadata, P[i]
            bad = _not_finite(m, row) | _outside(m, row)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise ValueError(f"{cls.__name__}.{f.name} = {float(row[k])!r} {m['unit']} (column {k}) is outside "
                                 f"the physical range {range_text(m)}: {m['doc']}")
        for k in cls._inconsistent_columns(P):
            cls.from_vector(P[:, k])   # raises with the cross-field message

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Field names in vector order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def units(cls) -> dict[str, str]:
        return {f.name: f.metadata["unit"] for f in fields(cls)}

    def vector(self) -> np.ndarray:
        """The parameters as a flat float vector, in field order."""
        return np.array([getattr(self, n) for n in self.names()], dtype=float)

    @classmethod
    def from_vector(cls, v: Sequence[float]):
        """Rebuild (and validate) a parameter set from ``vector()``."""
        v = np.asarray(v, dtype=float).ravel()
        if v.size != len(cls.names()):
            raise ValueError(f"{cls.__name__}.from_vector needs {len(cls.names())} values, got {v.size}")
        return cls(**dict(zip(cls.names(), v.tolist())))

    @classmethod
    def size(cls) -> int:
        return len(cls.names())

    @classmethod
    def symbolic(cls, name: str = "p", sym=ca.SX) -> tuple[Any, "ParamView"]:
        """A symbolic parameter vector and a view of it with the field names."""
        v = sym.sym(name, cls.size())
        return v, ParamView(cls, v)

    def replace(self, **changes):
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return {n: getattr(self, n) for n in self.names()}


class ParamView:
    """Attribute access to a (symbolic or numeric) parameter vector by field name."""

    def __init__(self, cls: type, vector) -> None:
        names = cls.names()
        if vector.shape[0] != len(names):
            raise ValueError(f"{cls.__name__} vector must have {len(names)} entries, got {vector.shape[0]}")
        self._cls = cls
        self._vector = vector
        self._index = {n: i for i, n in enumerate(names)}

    def __getattr__(self, name: str):
        try:
            return self._vector[self._index[name]]
        except KeyError:
            raise AttributeError(f"{self._cls.__name__} has no parameter {name!r}") from None


AERO_MAP_OUTPUTS = ("Cl", "Cd", "aero_balance")
"""The coefficients an aero map gives as functions of the wing level."""
AERO_MAP_FIELDS = tuple(f"{c}_map{k}" for c in ("Cl", "Cd", "balance") for k in (1, 2, 3))
"""The CarParams fields that hold the aero map's cubics (``mphub_sym.aero.aero_coefficients``)."""
AERO_MAP_LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)
"""The wing levels at which a car file prints its aero map."""
MAP_COEFFICIENT_LIMIT = 20.0
"""Largest magnitude of an aero map coefficient (the map's exponent then stays below 18 on [0, 1])."""


def _map_coefficient(k: int, what: str):
    """A field of the aero map: the coefficient of ``(wing - 0.5)^k`` in ``what`` (``model`` kind,
    0 without a map)."""
    power = "" if k == 1 else f"^{k}"
    return _p("-", f"aero map: coefficient of (wing - 0.5){power} in {what}", -MAP_COEFFICIENT_LIMIT,
              MAP_COEFFICIENT_LIMIT, default=0.0, kind="model")


def _map_columns(table: dict) -> dict[str, np.ndarray]:
    """The columns of an aero map table as float arrays, checked (``ValueError`` naming the column)."""
    unknown = sorted(set(table) - {"wing", *AERO_MAP_OUTPUTS})
    if unknown:
        raise ValueError(f"unknown aero map column {unknown[0]!r}; it has wing, {', '.join(AERO_MAP_OUTPUTS)}")
    cols = {}
    for key in ("wing", *AERO_MAP_OUTPUTS):
        if key not in table:
            raise ValueError(f"aero map: no column {key} (it needs wing, {', '.join(AERO_MAP_OUTPUTS)})")
        v = table[key]
        if not isinstance(v, list) or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
            raise ValueError(f"aero map column {key} must be a list of numbers, got {v!r}")
        cols[key] = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(cols[key])):
            raise ValueError(f"aero map column {key} must be finite, got {v!r}")
    w = cols["wing"]
    if w.size < 2 or any(cols[k].size != w.size for k in AERO_MAP_OUTPUTS):
        raise ValueError(f"aero map: wing, {', '.join(AERO_MAP_OUTPUTS)} must be lists of one length, at least 2")
    if not (w[0] >= 0 and w[-1] <= 1 and np.all(np.diff(w) > 0)):
        raise ValueError(f"aero map: wing levels must increase within [0, 1], got {w.tolist()}")
    return cols


def _fit_cubic(d: np.ndarray, y: np.ndarray) -> list[float]:
    """``[c0, c1, c2, c3]`` of the least-squares polynomial of degree ``min(3, n - 1)`` in ``d``
    through ``y``, through the value at ``d = 0`` exactly when ``d`` holds 0."""
    degree = min(3, d.size - 1)
    V = np.vander(d, degree + 1, increasing=True)
    at0 = np.flatnonzero(d == 0)
    if at0.size:
        c0 = float(y[at0[0]])
        coef = [c0, *np.linalg.lstsq(V[:, 1:], y - c0, rcond=None)[0]]
    else:
        coef = list(np.linalg.lstsq(V, y, rcond=None)[0])
    return [float(c) for c in coef] + [0.0] * (4 - len(coef))


def fit_aero_map(table: dict) -> dict[str, float]:
    """The car fields of an aero map given as a table ``{"wing": [...], "Cl": [...], "Cd": [...],
    "aero_balance": [...]}`` (wing levels in [0, 1], increasing, at least two).

    ``ln Cl``, ``ln Cd`` (every value positive, or a column of zeros: no downforce or drag at any
    level) and the log-odds of the balance (every value in (0, 1)) are each fitted by least squares
    with a polynomial of degree ``min(3, n - 1)`` in ``wing - 0.5`` (``n`` levels), through the
    table's value at 0.5 exactly when it has that level. The value at 0.5 is the field ``Cl``,
    ``Cd`` or ``aero_balance``, the other coefficients ``Cl_map1..3``, ``Cd_map1..3`` and
    ``balance_map1..3``, as :func:`mphub_sym.aero.aero_coefficients` reads them. Raises
    ``ValueError`` naming the column.
    """
    cols = _map_columns(table)
    d = cols["wing"] - 0.5
    out = {}
    for col, key in zip(AERO_MAP_OUTPUTS, ("Cl", "Cd", "balance")):
        y = cols[col]
        if key == "balance":
            if not np.all((y > 0) & (y < 1)):
                raise ValueError(f"aero map column {col} must lie within (0, 1) at every level, got {y.tolist()}")
            coef = _fit_cubic(d, np.log(y / (1 - y)))
            mid = 1 / (1 + np.exp(-coef[0]))
        elif np.all(y == 0):
            coef, mid = [0.0] * 4, 0.0
        elif np.all(y > 0):
            coef = _fit_cubic(d, np.log(y))
            mid = np.exp(coef[0])
        else:
            raise ValueError(f"aero map column {col} must be positive at every level (or zero at all), "
                             f"got {y.tolist()}")
        at_mid = np.flatnonzero(d == 0)
        out[col] = float(y[at_mid[0]]) if at_mid.size else float(mid)
        out.update({f"{key}_map{k}": coef[k] for k in (1, 2, 3)})
    return out


@dataclass(frozen=True)
class CarParams(_ParamSet):
    """Double-track race car: body, tyres, aero, load transfer and actuator limits (SI units).

    One actuator and powertrain layer (:mod:`mphub_sym.powertrain`) reads the force and power
    limits, splits, rolling resistance and the friction ellipse for every consumer; the rate,
    steering and speed limits and ``width`` bound the lap-time problem. Each field's kind (last in
    its line below: ``setup``, ``environment`` or ``model``) follows the rule of :data:`KINDS`: what
    the team sets on the car, what the car meets, what the model fits.
    """

    m: float = _p("kg", "vehicle mass", 1, 1e5, kind="setup")
    Iz: float = _p("kg m^2", "yaw moment of inertia", 0, 1e7, lo_open=True, kind="setup")
    a: float = _p("m", "CoG to front axle", 0, 20, lo_open=True, kind="setup")
    b: float = _p("m", "CoG to rear axle", 0, 20, lo_open=True, kind="setup")
    h: float = _p("m", "CoG height", 0, 5, kind="setup")
    track_f: float = _p("m", "front track width", 0, 5, lo_open=True, kind="setup")
    track_r: float = _p("m", "rear track width", 0, 5, lo_open=True, kind="setup")
    g: float = _p("m/s^2", "gravitational acceleration", 0, 100, lo_open=True, kind="environment")
    # tyres (Magic Formula, per axle) and load-sensitive friction
    B_f: float = _p("1/rad", "front Magic Formula stiffness factor B", 0, 1000, lo_open=True, kind="model")
    C_f: float = _p("-", "front Magic Formula shape factor C", 0, 2.5 + 1e-12, lo_open=True, kind="model")
    E_f: float = _p("-", "front Magic Formula curvature factor E", -10, 1, kind="model")
    B_r: float = _p("1/rad", "rear Magic Formula stiffness factor B", 0, 1000, lo_open=True, kind="model")
    C_r: float = _p("-", "rear Magic Formula shape factor C", 0, 2.5 + 1e-12, lo_open=True, kind="model")
    E_r: float = _p("-", "rear Magic Formula curvature factor E", -10, 1, kind="model")
    mu: float = _p("-", "peak friction coefficient at the nominal load Fz0", 0.01, 5, kind="model")
    k_load: float = _p("-", "load sensitivity: mu_eff = mu (1 - k_load (Fz/Fz0 - 1))", 0, 1, kind="model")
    Fz0: float = _p("N", "nominal wheel load of the load sensitivity", 0, 1e6, lo_open=True, kind="model")
    # aero
    rho: float = _p("kg/m^3", "air density", 0, 20, lo_open=True, kind="environment")
    Cd: float = _p("-", "drag coefficient (on area A)", 0, 20, kind="setup")
    Cl: float = _p("-", "downforce (negative lift) coefficient (on area A)", 0, 20, kind="setup")
    A: float = _p("m^2", "aerodynamic reference area", 0, 100, lo_open=True, kind="model")
    aero_balance: float = _p("-", "front share of the downforce", 0, 1, kind="setup")
    # load transfer and handbrake
    tllt_f: float = _p("-", "front share of the lateral load transfer (roll-moment split)", 0, 1, kind="setup")
    hb_lat_loss: float = _p("-", "fraction of rear lateral force lost with the handbrake fully on", 0, 1, kind="model")
    vx_min_slip: float = _p("m/s", "floor of the wheel's forward speed in the slip angle", 0, lo_open=True, kind="model")
    # lap-time actuator layer (defaults keep the reference car's behaviour)
    P_max: float = _p("W", "maximum drive power", 0, lo_open=True, allow_inf=True, kind="setup")
    F_drive_max: float = _p("N", "maximum total drive force", 0, lo_open=True, allow_inf=True, kind="setup")
    F_brake_max: float = _p("N", "maximum total brake force", 0, lo_open=True, allow_inf=True, kind="setup")
    brake_split_f: float = _p("-", "front share of the brake force", 0, 1, kind="setup")
    drive_split_f: float = _p("-", "front share of the drive force (0 = rear-wheel drive)", 0, 1, kind="setup")
    c_roll: float = _p("-", "rolling resistance coefficient (force / normal load)", 0, 0.1, kind="model")
    delta_max: float = _p("rad", "steering angle limit", 0, 1.2, lo_open=True, kind="setup")
    delta_rate_max: float = _p("rad/s", "steering rate limit", 0, lo_open=True, allow_inf=True, kind="model")
    F_drive_rate_max: float = _p("N/s", "rate limit of the drive force", 0, lo_open=True, allow_inf=True, kind="model")
    F_brake_rate_max: float = _p("N/s", "rate limit of the brake force", 0, lo_open=True, allow_inf=True, kind="model")
    v_min: float = _p("m/s", "lowest speed allowed in the lap-time problem", 0, lo_open=True, kind="model")
    v_max: float = _p("m/s", "highest speed allowed in the lap-time problem", 0, 400, lo_open=True, kind="model")
    width: float = _p("m", "vehicle width including the margin kept to each track edge", 0, 20, lo_open=True, kind="setup")
    ellipse_load_sensitivity: float = _p(
        "-", "share of the tyre's load sensitivity in the radius of the lap-time friction ellipse: "
        "1 = the peak force mu_eff(Fz) Fz, 0 = mu_eff(0) Fz (TUM's mu Fz)", 0, 1, default=1.0, kind="model")
    steer_track_yaw: float = _p(
        "-", "weight of the steered front wheels' lateral forces across the front track, "
        "(track_f/2)(Fy_FL - Fy_FR) sin(delta), in the yaw moment: 1 = the full moment of the four wheel "
        "forces, 0 = the seed application's moment without it", 0, 1, default=1.0, kind="model")
    # aero map: Cl, Cd, aero_balance above are its values at wing = 0.5 (mphub_sym.aero.aero_coefficients)
    wing: float = _p("-", "wing level of the aero map (0 least, 1 most downforce); no effect without a map",
                     0, 1, default=0.5, kind="setup")
    Cl_map1: float = _map_coefficient(1, "ln(Cl / Cl at wing 0.5)")
    Cl_map2: float = _map_coefficient(2, "ln(Cl / Cl at wing 0.5)")
    Cl_map3: float = _map_coefficient(3, "ln(Cl / Cl at wing 0.5)")
    Cd_map1: float = _map_coefficient(1, "ln(Cd / Cd at wing 0.5)")
    Cd_map2: float = _map_coefficient(2, "ln(Cd / Cd at wing 0.5)")
    Cd_map3: float = _map_coefficient(3, "ln(Cd / Cd at wing 0.5)")
    balance_map1: float = _map_coefficient(1, "the log-odds of aero_balance over its value at wing 0.5")
    balance_map2: float = _map_coefficient(2, "the log-odds of aero_balance over its value at wing 0.5")
    balance_map3: float = _map_coefficient(3, "the log-odds of aero_balance over its value at wing 0.5")

    def _check_consistency(self) -> None:
        if self.v_min >= self.v_max:
            raise ValueError(f"CarParams.v_min = {self.v_min:g} m/s must be below v_max = {self.v_max:g} m/s")

    @classmethod
    def _inconsistent_columns(cls, P: np.ndarray) -> list[int]:
        names = cls.names()
        return np.flatnonzero(P[names.index("v_min")] >= P[names.index("v_max")]).tolist()

    def has_aero_map(self) -> bool:
        """Whether the car's Cl, Cd or aero_balance change with its wing level."""
        return any(getattr(self, n) != 0.0 for n in AERO_MAP_FIELDS)

    def aero_map_table(self, levels=AERO_MAP_LEVELS) -> dict[str, list[float]]:
        """The aero map at the wing ``levels``: ``{"wing", "Cl", "Cd", "aero_balance"}`` lists."""
        from .aero import aero_coefficients
        rows = [aero_coefficients(self.replace(wing=float(w))) for w in levels]
        return {"wing": [float(w) for w in levels], **{k: [float(r[i]) for r in rows]
                                                         for i, k in enumerate(AERO_MAP_OUTPUTS)}}

    @property
    def L(self) -> float:
        """Wheelbase a + b in m."""
        return self.a + self.b


@dataclass(frozen=True)
class BridgeParams(_ParamSet):
    """Simply-supported Euler–Bernoulli span (one span of a viaduct), SI units."""

    L: float = _p("m", "span length", 0, lo_open=True, kind="environment")
    EI: float = _p("N m^2", "bending stiffness", 0, lo_open=True, kind="environment")
    mbar: float = _p("kg/m", "mass per unit length", 0, lo_open=True, kind="environment")
    zeta: float = _p("-", "modal damping ratio (all modes)", 0, 1, lo_open=False, kind="environment")

    def omega(self, n: int) -> float:
        """Circular frequency of mode n in rad/s: (n pi / L)^2 sqrt(EI / mbar)."""
        return (n * np.pi / self.L) ** 2 * np.sqrt(self.EI / self.mbar)

    def static_midspan_deflection(self, P: float) -> float:
        """Exact static mid-span deflection under a mid-span point load P (N): P L^3 / (48 EI)."""
        return P * self.L ** 3 / (48.0 * self.EI)


CarParams.__doc__ += "\n" + field_table(CarParams)
BridgeParams.__doc__ += "\n" + field_table(BridgeParams)


SEED_AERO_MAP = {"wing": [0.0, 0.25, 0.5, 0.75, 1.0], "Cl": [0.6, 0.82, 1.0, 1.14, 1.25],
                 "Cd": [0.72, 0.80, 0.9, 1.02, 1.16], "aero_balance": [0.52, 0.48, 0.45, 0.43, 0.41]}
"""The seed car's aero map: ILLUSTRATIVE, not measured. Through the seed's Cl = 1.0, Cd = 0.9,
balance 0.45 at wing 0.5; downforce gains shrink and drag grows faster towards the top (a wing's
induced drag grows with the square of its lift), and more rear wing moves the balance rearward."""
TUM_AERO_MAP = {"wing": [0.0, 0.25, 0.5, 0.75, 1.0], "Cl": [1.0, 1.35, 1.6, 1.78, 1.9],
                "Cd": [0.70, 0.84, 1.0, 1.18, 1.38], "aero_balance": [0.43, 0.40, 0.375, 0.355, 0.34]}
"""tum-racecar's aero map: ILLUSTRATIVE, not TUM's data (their car has one fixed aero setting).
Through its Cl = 1.6, Cd = 1.0, balance 0.375 at wing 0.5, shaped as :data:`SEED_AERO_MAP`."""


def seed_car() -> CarParams:
    """The reference car of the Multiphysics Hub (its seed application's figures).

    Source: the Multiphysics Hub seed application (a 1,300 kg road-racing car, rear-wheel drive,
    Pacejka B = 10, C = 1.9, E = 0.97, mu = 1.3 with 10 % load sensitivity, aero Cd = 0.9,
    Cl = 1.0 on 1.8 m^2 with 45 % front balance). Its powertrain and brakes are unlimited in force
    and power and act on the rear wheels only, so the pedal is a share of the rear tyres'
    friction-ellipse headroom, and its yaw moment leaves out the steered front wheels' track term
    (``steer_track_yaw = 0``): the seed application's relations.
    """
    m, g = 1300.0, 9.81
    return CarParams(
        m=m, Iz=1700.0, a=1.35, b=1.35, h=0.50, track_f=1.6, track_r=1.6, g=g,
        B_f=10.0, C_f=1.9, E_f=0.97, B_r=10.0, C_r=1.9, E_r=0.97,
        mu=1.3, k_load=0.10, Fz0=m * g / 4.0,
        rho=1.225, Cd=0.9, Cl=1.0, A=1.8, aero_balance=0.45,
        tllt_f=0.50, hb_lat_loss=0.85, vx_min_slip=0.5,
        P_max=_INF, F_drive_max=_INF, F_brake_max=_INF, brake_split_f=0.0, drive_split_f=0.0,
        c_roll=0.0, delta_max=0.6, delta_rate_max=_INF, F_drive_rate_max=_INF, F_brake_rate_max=_INF,
        v_min=1.0, v_max=90.0, width=2.0, ellipse_load_sensitivity=1.0, steer_track_yaw=0.0,
    ).replace(**fit_aero_map(SEED_AERO_MAP))


def tum_racecar() -> CarParams:
    """The race car of TUM's open minimum-time optimiser (TUMFTM global_racetrajectory_optimization,
    ``racecar.ini``), for a head-to-head on the same problem.

    Its peak friction ``mu Fz (1 - 0.1 Fz / 3000 N)`` with mu = 1.0 is written in this model's form
    ``mu' (1 - k (Fz/Fz0 - 1))`` with mu' = 0.8, k = 0.25, Fz0 = 6000 N: ``mu' (1 + k) = 1.0`` and
    ``mu' k / Fz0 = 0.1 / 3000 N``. Drag 0.75 v^2 N and downforce 0.45 / 0.75 v^2 N front / rear
    become 1/2 rho A = 0.75 kg/m with rho = 1.2 kg/m^3 and A = 1.25 m^2, so Cd = 1.0, Cl = 1.6 and
    an aero balance of 0.45 / 1.2 = 0.375. Steer rate 0.35 rad in 0.2 s = 1.75 rad/s, force rates
    7 kN and 20 kN in 0.05 s = 140 kN/s and 400 kN/s. Every value is the decimal written here (the
    TOML file of ``mphub car --show tum-racecar`` prints them as they are). Its friction ellipse
    has radius ``mu' (1 + k) Fz`` while its Magic Formula peaks lower: ``ellipse_load_sensitivity
    = 0``.
    """
    return CarParams(
        m=1200.0, Iz=1200.0, a=1.6, b=1.4, h=0.38, track_f=1.6, track_r=1.6, g=9.81,
        B_f=10.0, C_f=2.5, E_f=1.0, B_r=10.0, C_r=2.5, E_r=1.0,
        mu=0.8, k_load=0.25, Fz0=6000.0,
        rho=1.2, Cd=1.0, Cl=1.6, A=1.25, aero_balance=0.375,
        tllt_f=0.5, hb_lat_loss=0.85, vx_min_slip=0.5,
        P_max=230e3, F_drive_max=7e3, F_brake_max=20e3, brake_split_f=0.6, drive_split_f=0.0,
        c_roll=0.013, delta_max=0.35, delta_rate_max=1.75,
        F_drive_rate_max=140e3, F_brake_rate_max=400e3,
        v_min=1.0, v_max=70.0, width=3.4, ellipse_load_sensitivity=0.0, steer_track_yaw=1.0,
    ).replace(**fit_aero_map(TUM_AERO_MAP))


def seed_bridge() -> BridgeParams:
    """The reference viaduct span of the Multiphysics Hub's seed application: L = 40 m, EI = 8.4e10 N m^2,
    mbar = 12,000 kg/m, zeta = 2 %; first frequency about 2.60 Hz."""
    return BridgeParams(L=40.0, EI=8.4e10, mbar=12000.0, zeta=0.02)


_CAR_SETS = {"seed": seed_car, "tum-racecar": tum_racecar}
_CAR_MAPS = {"seed": SEED_AERO_MAP, "tum-racecar": TUM_AERO_MAP}
CAR_NAMES = tuple(_CAR_SETS)
"""The named cars."""

_FIELD_SYNONYMS = {
    "mass": ("m",), "weight": ("m",), "inertia": ("Iz",), "yaw_inertia": ("Iz",), "moment_of_inertia": ("Iz",),
    "cog_height": ("h",), "cg_height": ("h",), "height": ("h",), "wheelbase": ("a", "b"), "lf": ("a",),
    "lr": ("b",), "track": ("track_f", "track_r"), "track_width": ("track_f", "track_r"), "gravity": ("g",),
    "friction": ("mu",), "grip": ("mu",), "load_sensitivity": ("k_load",), "drag": ("Cd",), "cx": ("Cd",),
    "downforce": ("Cl",), "lift": ("Cl",), "cz": ("Cl",), "area": ("A",), "frontal_area": ("A",),
    "density": ("rho",), "air_density": ("rho",), "power": ("P_max",), "max_power": ("P_max",),
    "balance": ("aero_balance",), "brake_balance": ("brake_split_f",), "steer_max": ("delta_max",),
    "max_steer": ("delta_max",), "top_speed": ("v_max",), "rolling_resistance": ("c_roll",),
}
"""Names a newcomer may write for a car field (``mass`` for ``m``), lower case, for the hint of
an unknown key."""


def named_car(name) -> str | None:
    """The named car that ``name`` stands for in any case (``"SEED"`` is ``"seed"``), or None."""
    key = str(name).lower()
    return key if key in _CAR_SETS else None


def field_suggestion(key: str) -> str:
    """``"; did you mean 'm'?"`` for an unknown car field ``key``: its common synonyms (``mass``)
    and the field names closest to it in spelling, in any case; ``""`` when none is close."""
    import difflib
    names = CarParams.names()
    lower = {n.lower(): n for n in names}
    k = str(key).lower().replace("-", "_").replace(" ", "_")
    if k in lower:
        return f"; did you mean {lower[k]!r}?"
    close = list(_FIELD_SYNONYMS.get(k, ()))
    close += [lower[c] for c in difflib.get_close_matches(k, list(lower), n=2, cutoff=0.6)]
    close = list(dict.fromkeys(c for c in close if c != key))
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def toml_key_line(text: str, key: str) -> int | None:
    """The line (1-based) where ``key = ...`` or ``[key]`` is written in a TOML text, if found."""
    import re
    pat = re.compile(rf"""^\s*(\[\s*{re.escape(key)}\s*\]|(["']?){re.escape(key)}\2\s*=)""")
    for i, line in enumerate(text.splitlines(), 1):
        if pat.match(line):
            return i
    return None


MAX_TOML_BYTES = 16 * 2 ** 20
"""Largest car, sweep or manifest TOML file read (16 MiB; an aero map of 1,000 levels is 100 kB)."""


def read_toml_file(path, what: str) -> tuple[dict, str]:
    """``(data, text)`` of a TOML file (UTF-8, a BOM allowed); ``ValueError`` naming the file (and
    the line of a syntax error) for an empty name, a folder, a missing file, one that is not a
    regular file or is larger than :data:`MAX_TOML_BYTES`, bytes that are not UTF-8 or invalid TOML. ``what`` names the kind of file in the messages (``"car file"``)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    from .atomic import read_input_file
    try:
        text = read_input_file(path, what, MAX_TOML_BYTES, missing=ValueError, folder=ValueError).decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text (a {what} is TOML)") from None
    except OSError as exc:
        raise ValueError(f"{what} {path} cannot be read: {exc.strerror}") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None


def load_car_toml(path) -> CarParams:
    """Read a car from a TOML file.

    The file is either flat (``base = "seed"`` or ``"tum-racecar"`` and field overrides at top
    level) or holds everything in one ``[car]`` table, never both. Unknown keys or tables, values
    that are not numbers (``true`` is not 1 kg) and values outside a field's range raise
    ``ValueError`` naming the file, the line and the key (``mphub car --show seed`` prints a
    complete file to start from).
    """
    from pathlib import Path

    data, text = read_toml_file(path, "car file")
    path = Path(path)

    def where(key: str) -> str:
        line = toml_key_line(text, key)
        return f"{path}:{line}" if line else str(path)

    tables = [k for k, v in data.items() if isinstance(v, dict) and k != "aero_map"]
    if tables:
        if tables != ["car"]:
            other = next(k for k in tables if k != "car")
            raise ValueError(f"{where(other)}: unknown table [{other}]: a car file holds its fields at top level "
                             f"or in one [car] table (and its aero map in [aero_map])")
        flat = [k for k in data if k != "car"]
        if flat:
            raise ValueError(f"{where(flat[0])}: {', '.join(flat)} at top level and a [car] table: write the car "
                             f"either flat or in one [car] table, not both")
        data = dict(data["car"])
        nested = [k for k, v in data.items() if isinstance(v, dict) and k != "aero_map"]
        if nested:
            raise ValueError(f"{where(nested[0])}: unknown table [car.{nested[0]}]")
    data = dict(data)
    table = data.pop("aero_map", None)
    if table is not None:
        set_twice = [k for k in (*AERO_MAP_OUTPUTS, *AERO_MAP_FIELDS) if k in data]
        if set_twice:
            raise ValueError(f"{where(set_twice[0])}: {set_twice[0]} is set by the [aero_map] table (its value at "
                             f"wing 0.5): give it in one place")
        if not isinstance(table, dict):
            raise ValueError(f"{where('aero_map')}: aero_map must be a table of wing, {', '.join(AERO_MAP_OUTPUTS)}")
        try:
            data.update(fit_aero_map(table))
        except ValueError as exc:
            raise ValueError(f"{where('aero_map')}: {exc}") from None
    base = data.pop("base", "seed")
    if not isinstance(base, str) or named_car(base) is None:
        raise ValueError(f"{where('base')}: unknown base car {base!r}; choose one of {sorted(_CAR_SETS)}")
    names = CarParams.names()
    for key, value in data.items():
        if key not in names:
            raise ValueError(f"{where(key)}: unknown car parameter {key!r}{field_suggestion(key)} "
                             f"(mphub car --show seed lists them)")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            unit = CarParams.field_docs()[key]["unit"]
            raise ValueError(f"{where(key)}: {key} must be a number in {unit}, got {value!r}")
    try:
        return _CAR_SETS[named_car(base)]().replace(**data)
    except ValueError as exc:
        bad = next((k for k in data if f"CarParams.{k} " in str(exc) or f"CarParams.{k} =" in str(exc)), None)
        raise ValueError(f"{where(bad) if bad else path}: {exc}") from None


def car_by_name(name: str) -> CarParams:
    """A named car (``seed``, ``tum-racecar``, in any case) or a TOML file path."""
    from pathlib import Path
    text = str(name)
    if named_car(text):
        return _CAR_SETS[named_car(text)]()
    if not text.strip():
        raise ValueError(f"the car's name is empty: use one of {sorted(_CAR_SETS)} or a .toml file")
    if text.endswith(".toml") or "/" in text or Path(text).exists():
        return load_car_toml(text)
    raise ValueError(f"unknown car {text!r}: use one of {sorted(_CAR_SETS)} or a .toml file")


def car_toml(name: str = "seed") -> str:
    """A complete TOML file of a named car, every field with its unit, range, meaning and kind as
    a comment, ready to edit and load with ``load_car_toml`` (``mphub car --show NAME``, in any
    case)."""
    if named_car(name) is None:
        raise ValueError(f"unknown car {name!r}: use one of {sorted(_CAR_SETS)}")
    name = named_car(name)
    return car_file_text(_CAR_SETS[name](), name, [f"# mphub-sym car: {name} (every field of mphub_sym.CarParams, "
                                                 "SI units)."])


def car_file_text(car: CarParams, base: str, header: list[str]) -> str:
    """A complete car file of ``car`` on the named ``base`` car, after the comment lines ``header``:
    every field with its unit, range, meaning and kind as a comment; an aero map as an
    ``[aero_map]`` table at the wing levels :data:`AERO_MAP_LEVELS` (in place of ``Cl``, ``Cd``,
    ``aero_balance`` and the map's coefficient fields)."""
    docs = CarParams.field_docs()
    mapped = car.has_aero_map()
    lines = [*header,
             "# Load it with `mphub lap --car THIS_FILE.toml`; fields left out keep the base car's values.",
             "# `inf` means no limit where a field allows it.", "", f'base = "{base}"', ""]
    for key in CarParams.names():
        if mapped and key in (*AERO_MAP_OUTPUTS, *AERO_MAP_FIELDS):
            continue
        m = docs[key]
        v = getattr(car, key)
        value = "inf" if v == _INF else repr(float(v))
        lines.append(f"# {m['doc']} [{m['unit']}], range {range_text(m)}, {m['kind']}")
        lines.append(f"{key} = {value}")
    if mapped:
        base_car = _CAR_SETS[base]()
        shipped = all(getattr(car, k) == getattr(base_car, k) for k in (*AERO_MAP_OUTPUTS, *AERO_MAP_FIELDS))
        lines += ["", "# Aero map: Cl, Cd and aero_balance at wing levels 0 (least) to 1 (most downforce),",
                  "# fitted on load by a cubic in (wing - 0.5) through the value at 0.5 (docs/model.md).",
                  *([f"# ILLUSTRATIVE: a plausible shape, not measured data ({base}'s own Cl, Cd, balance at 0.5)."]
                    if shipped else []),
                  "[aero_map]"]
        table = _CAR_MAPS[base] if shipped else car.aero_map_table()
        for key, values in table.items():
            lines.append(f"{key} = [{', '.join(repr(float(v)) for v in values)}]")
    return "\n".join(lines) + "\n"
