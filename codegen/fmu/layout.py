"""The variables of an FMU made from a registry step Function: names, value references, units,
ranges and start values, and which generated Function fills which of them.

Every Real variable of the FMU is one entry of an array ``r`` whose index is its value reference.
The array is laid out in five blocks, each contiguous:

* ``state``: the stepped state, outputs (car ``X, Y, psi, vx, vy, r``; for ``coupled_step`` also
  the car's position ``s`` along the viaduct and the viaduct's modal state);
* ``input``: the car's inputs ``delta, thr, hb``;
* ``parameter``: every car parameter (the fields of ``CarParams``, in vector order, so that the
  value reference of a field is the block's first reference plus the field's index in the
  generated header, ``codegen.c_source.vector_fields``), then for ``coupled_step`` the viaduct's
  (``bridge_L, bridge_EI, ...``); tunable;
* ``initial``: the initial state ``X0 .. r0`` (and ``s0``), fixed parameters;
* ``derived``: diagnostics computed from the state, the inputs and the parameters (wheel loads and
  forces, accelerations, drag, downforce; the viaduct's mid-span deflections and the DAF).

Names, units and ranges come from the parameter dataclasses' field metadata and the registry's
state and input names; nothing here is physics.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca

from mphub_sym import registry
from mphub_sym.registry import viaduct_outputs
from mphub_sym.car import WHEELS
from mphub_sym.integrate import DT
from mphub_sym.params import BridgeParams, CarParams

from ..c_source import vector_fields

__all__ = ["FMU_FUNCTIONS", "Variable", "Call", "Layout", "fmu_layout", "viaduct_outputs", "CONSISTENCY",
           "KINDS", "INITIAL_STATE", "DIAGNOSTICS"]

FMU_FUNCTIONS = ("car_step", "coupled_step")
"""The registry step Functions an FMU can be made from."""

KINDS = ("state", "input", "parameter", "initial", "derived")
"""The blocks of the value-reference array, in order."""

INITIAL_STATE = {"X": 0.0, "Y": 0.0, "psi": 0.0, "vx": 20.0, "vy": 0.0, "r": 0.0, "s": 0.0}
"""Start values of the initial-state parameters ``X0 .. r0`` (and ``s0``): at the origin, heading
along X at 20 m/s (``s0 = 0``: at the start of the viaduct's first span)."""

DIAGNOSTICS = {
    "Fz": ("N", "wheel load"), "Fx": ("N", "longitudinal tyre force"), "Fy": ("N", "lateral tyre force"),
    "alpha": ("rad", "slip angle"), "grip": ("-", "used share of the friction ellipse, sqrt(Fx^2 + Fy^2) / R"),
    "ax": ("m/s^2", "longitudinal acceleration in the body frame"),
    "ay": ("m/s^2", "lateral acceleration in the body frame, positive to the left"),
    "drag": ("N", "aerodynamic drag"), "downforce": ("N", "aerodynamic downforce"),
    "lt_residual": ("m/s^2", "residual of the exact load-transfer equation after the fixed point"),
    "D": ("N", "peak tyre force mu_eff(Fz) Fz"),
    "headroom": ("N", "friction-ellipse headroom left for a longitudinal force, sqrt(max(0, R^2 - Fy^2))"),
    "R": ("N", "friction-ellipse radius (the peak force D for a fully load-sensitive ellipse)"),
    "pedal_capacity": ("N", "total longitudinal force of a full pedal at this state"),
}
"""Unit and meaning of each output of ``registry.car_diagnostics`` (per wheel where it has four)."""

_VIADUCT_OUTPUTS = {"w_mid": ("m", "mid-span deflection (positive down)"),
                    "daf": ("-", "dynamic amplification: the deflection at mid-span of the span the car is on over "
                                 "the static mid-span deflection under its load, P L^3 / 48 EI (0 off the viaduct)"),
                    "load": ("N", "the car's load on the viaduct: weight plus downforce")}

CONSISTENCY = {CarParams: (("v_min", "v_max"),)}
"""Cross-field rules of the parameter sets, checked by the FMU before stepping: each pair
``(a, b)`` must satisfy ``a < b`` (``CarParams._check_consistency``)."""


@dataclass(frozen=True)
class Variable:
    """One Real variable of the FMU.

    ``kind`` is one of :data:`KINDS`; ``lo``/``hi`` the admissible range (``lo_open``: ``lo`` itself
    is refused; ``allow_inf``: ``+inf`` is admitted, meaning no limit); ``declared_min``/``max``
    the range written into modelDescription.xml (None: none).
    """

    name: str
    vr: int
    kind: str
    unit: str
    description: str
    start: float
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    allow_inf: bool = False
    declared_min: float | None = None
    declared_max: float | None = None


@dataclass(frozen=True)
class Call:
    """One generated Function called by the FMU: ``args`` are C expressions for its inputs and
    ``outs`` for its outputs (pointers into the state, input, parameter or output arrays)."""

    function: ca.Function
    args: tuple[str, ...]
    outs: tuple[str, ...]


@dataclass(frozen=True)
class Layout:
    """The variables of one FMU and the Functions that compute them.

    ``function`` is the registry name, ``step`` the step Function (one internal step), ``derived``
    the Functions of the derived outputs, ``init_target`` the state index each initial-value
    parameter sets, ``consistency`` the value-reference pairs ``(a, b)`` with ``r[a] < r[b]``.
    """

    function: str
    dt: float
    car_label: str
    variables: tuple[Variable, ...]
    step: Call
    derived: tuple[Call, ...]
    init_target: tuple[int, ...]
    consistency: tuple[tuple[int, int, str], ...]

    def block(self, kind: str) -> tuple[int, int]:
        """``(first value reference, count)`` of a block."""
        vrs = [v.vr for v in self.variables if v.kind == kind]
        return (vrs[0] if vrs else self.block_start(kind), len(vrs))

    def block_start(self, kind: str) -> int:
        before = KINDS[:KINDS.index(kind)]
        return sum(1 for v in self.variables if v.kind in before)

    def by_name(self) -> dict[str, Variable]:
        return {v.name: v for v in self.variables}


def _state_entries(fn: ca.Function, i: int) -> list[tuple[str, str, str]]:
    """``(name, unit, description)`` of each entry of the stepped input i (x, s or z)."""
    name, n = fn.name_in(i), fn.nnz_in(i)
    fields = vector_fields(fn, i)
    if fields is not None:
        return [(f.name, f.unit, f.doc) for f in fields]
    if name == "s" and n == 1:
        return [("s", "m", "the car's position along the viaduct (arc length from the start of the first span)")]
    if name == "z":
        n_modes, n_spans = registry.N_MODES, registry.N_SPANS
        if n != 2 * n_modes * n_spans:
            raise ValueError(f"{fn.name()}: the viaduct state has {n} entries, not 2 x {n_modes} modes x {n_spans} spans")
        out = []
        for k in range(1, n_spans + 1):
            out += [(f"span{k}_q{j}", "m", f"modal amplitude of mode {j} of span {k}") for j in range(1, n_modes + 1)]
            out += [(f"span{k}_qd{j}", "m/s", f"modal velocity of mode {j} of span {k}") for j in range(1, n_modes + 1)]
        return out
    raise ValueError(f"{fn.name()}: no names for the stepped input {name!r}")


def _output_entries(fn: ca.Function, j: int, table: dict) -> list[tuple[str, str, str]]:
    """``(name, unit, description)`` of each entry of output j of a derived Function."""
    name, n = fn.name_out(j), fn.nnz_out(j)
    unit, doc = table[name]
    if n == 1:
        return [(name, unit, doc)]
    if n == len(WHEELS):
        return [(f"{name}_{w}", unit, f"{doc}, wheel {w}") for w in WHEELS]
    if name == "lt_residual" and n == 2:
        return [(f"{name}_{a}", unit, f"{doc}, in {a}") for a in ("ax", "ay")]
    if name == "pedal_capacity" and n == 2:
        return [(f"{name}_{k}", unit, f"{doc}: the {k} pedal") for k in ("drive", "brake")]
    if name == "w_mid":
        return [(f"w_mid_{k}", unit, f"{doc} of span {k}") for k in range(1, n + 1)]
    raise ValueError(f"{fn.name()}: no names for output {name!r} of {n} entries")


def _parameter_prefix(name: str) -> str:
    return {"p": "", "pb": "bridge_"}[name]


def _used_entries(functions, name: str) -> set[int]:
    """Entries of the input ``name`` that some output of ``functions`` depends on."""
    used: set[int] = set()
    for fn in functions:
        if name not in fn.name_in():
            continue
        i = fn.index_in(name)
        for j in range(fn.n_out()):
            sp = fn.sparsity_jac(i, j)
            used |= set(sp.get_col())
    return used


def _parameter_variables(fns, step: ca.Function, car: CarParams, bridge: BridgeParams | None, vr0: int):
    values = {"p": car.vector(), "pb": None if bridge is None else bridge.vector()}
    out, offsets = [], {}
    for i in range(step.n_in()):
        name = step.name_in(i)
        if name not in values:
            continue
        fields = vector_fields(step, i)
        cls = CarParams if name == "p" else BridgeParams
        meta = cls.field_docs()
        used = _used_entries(fns, name)
        offsets[name] = len(out)   # position in the parameter block
        for f in fields:
            m = meta[f.name]
            note = "" if f.index in used else "; not used by this FMU (a lap-time parameter)"
            out.append(Variable(
                name=_parameter_prefix(name) + f.name, vr=vr0 + len(out), kind="parameter", unit=f.unit,
                description=f"{f.doc}, range {f.range}{note}", start=float(values[name][f.index]),
                lo=m["lo"], hi=m["hi"], lo_open=m["lo_open"], allow_inf=m["allow_inf"],
                declared_min=m["lo"] if math.isfinite(m["lo"]) else None,
                declared_max=m["hi"] if math.isfinite(m["hi"]) else None))
    return out, offsets


def _consistency(variables) -> tuple[tuple[int, int, str], ...]:
    by_name = {v.name: v for v in variables if v.kind == "parameter"}
    rules = []
    for cls, pairs in CONSISTENCY.items():
        prefix = "" if cls is CarParams else "bridge_"
        for a, b in pairs:
            if prefix + a in by_name and prefix + b in by_name:
                rules.append((by_name[prefix + a].vr, by_name[prefix + b].vr,
                              f"{cls.__name__}.{a} must be below {b}"))
    return tuple(rules)


def _state_variables(step: ca.Function) -> tuple[list[Variable], dict[str, int]]:
    """The stepped state: the inputs that the step advances (x -> x_next, s -> s_next, z -> z_next),
    and where each starts in the state block."""
    variables: list[Variable] = []
    state_at: dict[str, int] = {}
    for i in range(step.n_in()):
        if f"{step.name_in(i)}_next" in step.name_out():
            state_at[step.name_in(i)] = len(variables)
            for name, unit, doc in _state_entries(step, i):
                variables.append(Variable(name, len(variables), "state", unit, doc, 0.0))
    return variables, state_at


def _input_variables(step: ca.Function, car: CarParams, vr0: int) -> list[Variable]:
    """The car's inputs with their declared ranges (the model clips thr and hb, not delta)."""
    ranges = {"delta": (-car.delta_max, car.delta_max), "thr": (-1.0, 1.0), "hb": (0.0, 1.0)}
    out = []
    for f in vector_fields(step, step.index_in("u")):
        lo, hi = ranges[f.name]
        doc = f.doc + ("; not limited by the model: min/max are the car's steering limit delta_max"
                       if f.name == "delta" else "")
        out.append(Variable(f.name, vr0 + len(out), "input", f.unit, doc, 0.0, declared_min=lo, declared_max=hi))
    return out


def _initial_variables(states: list[Variable], vr0: int) -> tuple[list[Variable], list[int]]:
    """``X0 .. r0`` (and ``s0``): fixed parameters, and the state entry each one sets."""
    out, targets = [], []
    for v in states:
        if v.name in INITIAL_STATE:
            out.append(Variable(f"{v.name}0", vr0 + len(out), "initial", v.unit,
                                f"initial value of {v.name}: {v.description}", INITIAL_STATE[v.name]))
            targets.append(v.vr)
    return out, targets


def _derived_variables(fns, vr0: int, state_at, par_offsets) -> tuple[list[Variable], list[Call]]:
    """The outputs of the derived Functions, each entry named, and the calls that fill them."""
    table = {**DIAGNOSTICS, **_VIADUCT_OUTPUTS}
    out, calls = [], []
    for fn in fns:
        outs = []
        for j in range(fn.n_out()):
            outs.append(f"out + {len(out)}")
            for name, unit, doc in _output_entries(fn, j, table):
                out.append(Variable(name, vr0 + len(out), "derived", unit, doc, 0.0))
        calls.append(Call(fn, _args(fn, state_at, par_offsets), tuple(outs)))
    return out, calls


def fmu_layout(function: str = "car_step", car: CarParams | None = None, bridge: BridgeParams | None = None,
               dt: float = DT, car_label: str = "seed") -> Layout:
    """The variables of the FMU of registry Function ``function`` (``car_step`` or ``coupled_step``)
    for ``car`` (default ``seed_car()``) and, for ``coupled_step``, ``bridge`` (default
    ``seed_bridge()``), stepping with the internal step ``dt`` in s (default 0.004)."""
    from mphub_sym.params import seed_bridge, seed_car
    if function not in FMU_FUNCTIONS:
        raise ValueError(f"an FMU is made from one of {FMU_FUNCTIONS}, not {function!r}")
    car = seed_car() if car is None else car
    if not isinstance(car, CarParams):
        raise TypeError(f"car must be a CarParams, got {type(car).__name__}")
    coupled = function == "coupled_step"
    bridge = (seed_bridge() if bridge is None else bridge) if coupled else None
    dt = registry.check_dt(dt)
    step = registry.get(function, dt=dt)
    derived_fns = [registry.car_diagnostics()] + ([viaduct_outputs()] if coupled else [])

    variables, state_at = _state_variables(step)
    states = list(variables)
    variables += _input_variables(step, car, len(variables))
    params, par_offsets = _parameter_variables([step] + derived_fns, step, car, bridge, len(variables))
    variables += params
    initial, init_target = _initial_variables(states, len(variables))
    variables += initial
    derived, derived_calls = _derived_variables(derived_fns, len(variables), state_at, par_offsets)
    variables += derived

    names = [v.name for v in variables]
    if len(set(names)) != len(names):
        raise ValueError(f"FMU variable names used twice: {sorted({n for n in names if names.count(n) > 1})}")
    step_call = Call(step, _args(step, state_at, par_offsets),
                     tuple(f"next + {state_at[step.name_out(j)[:-len('_next')]]}" for j in range(step.n_out())))
    return Layout(function=function, dt=dt, car_label=car_label, variables=tuple(variables), step=step_call,
                  derived=tuple(derived_calls), init_target=tuple(init_target),
                  consistency=_consistency(variables))


def _args(fn: ca.Function, state_at: dict[str, int], par_offsets: dict[str, int]) -> tuple[str, ...]:
    """C expressions for the inputs of ``fn`` inside ``substep``/``derived`` (x, u, par are the
    state, input and parameter arrays)."""
    args = []
    for i in range(fn.n_in()):
        name = fn.name_in(i)
        if name in state_at:
            args.append(f"x + {state_at[name]}")
        elif name == "u":
            args.append("u")
        elif name in par_offsets:
            args.append(f"par + {par_offsets[name]}")
        else:
            raise ValueError(f"{fn.name()}: the FMU has no array for input {name!r}")
    return tuple(args)
