"""The FMI 2.0 co-simulation FMU (codegen.fmu, ``mphub fmu``) run by a real FMI importer, FMPy.

References: FMPy's own validation of modelDescription.xml; CasADi's SX virtual machine stepping
the registry's ``car_step`` / ``coupled_step`` (the trajectory an FMU must reproduce, to the ulp
tolerances of ``tests/ulp.py``: bit identity with the VM, which this machine gives, is recorded, not
required; the FMU against itself, rebuilt or restored, bit for bit); ``CarParams``' own validation (which parameter
values an FMU must refuse); the parameter dataclasses' field metadata (names, units, ranges);
the generated header's index macros (the same positions as the FMU's value references).
"""
from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import zipfile
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

import mphub_sym as ms

fmpy = pytest.importorskip("fmpy")
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,  # noqa: E402
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from codegen.fmu import build_fmu, fmu_files  # noqa: E402
from mphub_sym.registry import viaduct_outputs  # noqa: E402
from codegen.fmu.description import fmi_unit  # noqa: E402
from ulp import DIAGNOSTIC_ULP, ROLLOUT_ULP, STEP_ULP, assert_within_ulp  # noqa: E402

DT = 0.004
STATES = ("X", "Y", "psi", "vx", "vy", "r")
SEGMENTS = [  # (start time s, delta rad, thr, hb): each change between two 4 ms grid points
    (0.0, 0.02, 0.6, 0.0), (5.002, -0.05, 0.6, 0.0), (10.002, 0.3, -1.0, 0.0), (15.002, 0.3, 0.3, 0.0),
    (17.002, 0.3, 0.3, 1.0), (18.502, 0.3, 0.3, 0.0), (20.002, 0.05, 0.8, 0.0), (30.002, -0.2, 1.0, 0.0)]


# ---------------------------------------------------------------- fixtures and helpers
@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fmu")


@pytest.fixture(scope="session")
def car_fmu(fmu_dir):
    """The seed car's FMU, written by the command line."""
    from mphub_sym.cli import main
    path = fmu_dir / "car.fmu"
    assert main(["fmu", "--out", str(path)]) == 0
    return path


@pytest.fixture(scope="session")
def coupled_fmu(fmu_dir):
    path = fmu_dir / "coupled.fmu"
    build_fmu(path, "coupled_step")
    return path


def _signal(segments, stop: float):
    """FMPy's input table of piecewise-constant segments (a repeated time marks a jump)."""
    rows = []
    for i, seg in enumerate(segments):
        if i > 0:
            rows.append((seg[0], *segments[i - 1][1:]))
        rows.append(seg)
    rows.append((stop, *segments[-1][1:]))
    return np.array(rows, dtype=[("time", float), ("delta", float), ("thr", float), ("hb", float)])


def _scripted_inputs(segments, n_steps: int) -> np.ndarray:
    """The input held over each 4 ms step k (from t = k dt): the segment that has started by then."""
    starts = np.array([round(seg[0] / DT, 6) for seg in segments])
    index = np.searchsorted(starts, np.arange(n_steps), side="right") - 1
    return np.array([segments[i][1:] for i in index])


def _vm_rollout(x0, U, car) -> np.ndarray:
    """The SX VM's car_step trajectory: row k the state after step k + 1."""
    return np.array(ms.car_step().mapaccum(len(U))(x0, U.T, car.vector())).T


def _columns(result, names) -> np.ndarray:
    return np.column_stack([result[n] for n in names])


class Slave:
    """An FMU instantiated through FMPy's FMU2Slave, with the log messages collected."""

    def __init__(self, fmu_path, unzipdir=None, guid=None, instance_name="car"):
        self.path = fmu_path
        self.md = fmpy.read_model_description(str(fmu_path))
        self.unzipdir = unzipdir or fmpy.extract(str(fmu_path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(self.callbacks))
        self.fmu = FMU2Slave(guid=guid or self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self.fmu.instantiate(callbacks=self.callbacks)
        self.t = 0.0

    def _log(self, env, name, status, category, message):
        self.messages.append((status, message.decode()))

    def start(self, **values):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**values)
        self.fmu.exitInitializationMode()
        return self

    def set(self, **values):
        if values:
            self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def get(self, *names) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, h=DT):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def refused(self, call, *args, **kwargs) -> str:
        """Run a call that must fail with fmi2Error; returns the error message it logged."""
        before = len(self.messages)
        with pytest.raises(FMICallException) as info:
            call(*args, **kwargs)
        assert info.value.status == 3, info.value     # fmi2Error, not fmi2Fatal or a crash
        errors = [m for s, m in self.messages[before:] if s == 3]
        assert errors, "no error was logged"
        return errors[-1]

    def close(self):
        self.fmu.freeInstance()


@pytest.fixture
def slave(car_fmu, fmu_dir):
    unzipdir = fmu_dir / "car_unzipped"
    if not unzipdir.exists():
        fmpy.extract(str(car_fmu), str(unzipdir))
    s = Slave(car_fmu, unzipdir=str(unzipdir))
    yield s
    s.close()


# ---------------------------------------------------------------- modelDescription.xml
@pytest.mark.parametrize("which", ["car_fmu", "coupled_fmu"])
def test_fmpy_validation_reports_no_problems(which, request):
    path = request.getfixturevalue(which)
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path), validate=True)
    assert md.fmiVersion == "2.0" and md.coSimulation is not None and md.modelExchange is None
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    ident = md.coSimulation.modelIdentifier
    assert f"binaries/linux64/{ident}.so" in names
    assert {f"sources/{f}" for f in md.buildConfigurations[0].sourceFileSets[0].sourceFiles} <= set(names)


def _description(tmp_path_factory, car, label):
    """An FMU's modelDescription.xml (read back by FMPy) and its files (no compile needed)."""
    files = fmu_files("car_step", car, car_label=label)
    path = tmp_path_factory.mktemp(label) / "modelDescription.xml"
    path.write_text(files.model_description)
    return fmpy.read_model_description(str(path), validate=True), files


@pytest.fixture(scope="session")
def tum_description(tmp_path_factory):
    return _description(tmp_path_factory, ms.tum_racecar(), "tum-racecar")


def _number(text):
    return None if text is None else float(text)


@pytest.mark.parametrize("label", ["seed", "tum-racecar"])
def test_every_car_parameter_is_a_tunable_parameter_with_the_fields_unit_range_and_the_cars_value(
        label, tmp_path_factory):
    car = ms.car_by_name(label)
    md, _ = _description(tmp_path_factory, car, label)
    variables = {v.name: v for v in md.modelVariables}
    for f in fields(ms.CarParams):
        v = variables[f.name]
        meta = f.metadata
        assert (v.causality, v.variability, v.initial) == ("parameter", "tunable", "exact"), f.name
        assert v.unit == fmi_unit(meta["unit"]), f.name
        assert float(v.start) == getattr(car, f.name), f.name
        assert _number(v.min) == (meta["lo"] if np.isfinite(meta["lo"]) else None), f.name
        assert _number(v.max) == (meta["hi"] if np.isfinite(meta["hi"]) else None), f.name
        assert meta["doc"] in v.description, f.name


def test_inputs_states_diagnostics_and_initial_values_are_declared_with_units(tum_description):
    md, _ = tum_description
    v = {x.name: x for x in md.modelVariables}
    assert [(n, v[n].causality, v[n].unit) for n in ("delta", "thr", "hb")] == [
        ("delta", "input", "rad"), ("thr", "input", "1"), ("hb", "input", "1")]
    assert [_number(v[n].min) for n in ("thr", "hb", "delta")] == [-1.0, 0.0, -0.35]     # tum-racecar's
    assert [_number(v[n].max) for n in ("thr", "hb", "delta")] == [1.0, 1.0, 0.35]       # delta_max 0.35
    units = dict(zip(STATES, ("m", "m", "rad", "m/s", "m/s", "rad/s")))
    for name, unit in {**units, "Fz_FL": "N", "Fz_FR": "N", "Fz_RL": "N", "Fz_RR": "N", "ax": "m/s^2",
                       "ay": "m/s^2", "drag": "N", "downforce": "N"}.items():
        assert (v[name].causality, v[name].unit) == ("output", unit), name
    for name in STATES:
        init = v[name + "0"]
        assert (init.causality, init.variability, init.unit) == ("parameter", "fixed", units[name]), name
    assert float(v["vx0"].start) == 20.0
    unit_names = {u.name for u in md.unitDefinitions}
    assert {x.unit for x in md.modelVariables} <= unit_names


def test_parameter_value_references_are_the_generated_headers_indices(tum_description):
    """One definition: value reference of field f = first parameter reference + MPHUB_CAR_STEP_P_f."""
    md, files = tum_description
    header = files.sources["mphub_car_step.h"]
    index = {m.group(1): int(m.group(2)) for m in re.finditer(r"#define MPHUB_CAR_STEP_P_(\w+)\s+(\d+)", header)}
    vr = {v.name: v.valueReference for v in md.modelVariables}
    base = vr["m"] - index["m"]
    assert {name: vr[name] - base for name in index} == index
    assert sorted(index, key=index.get) == [f.name for f in fields(ms.CarParams)]


# ---------------------------------------------------------------- trajectories against the SX VM
def test_simulate_fmu_over_40_s_matches_the_sx_vm_car_step_trajectory(car_fmu, record_bit_identity):
    """Steer, throttle, braking and a handbrake turn: the FMU's states against the VM's to
    ``ROLLOUT_ULP`` with the scripted inputs and with the inputs FMPy actually set (its interpolation
    of the input table rounds some values by an ulp); bit identity with the latter is recorded."""
    n = 10_000
    result = fmpy.simulate_fmu(str(car_fmu), stop_time=40.0, output_interval=DT, input=_signal(SEGMENTS, 40.0),
                               output=[*STATES, "delta", "thr", "hb"])
    assert len(result) == n + 1 and result["time"][-1] == pytest.approx(40.0)
    X = _columns(result, STATES)
    U_set = _columns(result, ("delta", "thr", "hb"))[1:]     # recorded after each step: its input
    U = _scripted_inputs(SEGMENTS, n)
    np.testing.assert_allclose(U_set, U, rtol=0, atol=1e-15)
    x0 = np.array([0.0, 0.0, 0.0, 20.0, 0.0, 0.0])
    np.testing.assert_array_equal(X[0], x0)
    ref = _vm_rollout(x0, U, ms.seed_car())
    assert_within_ulp(X[1:], ref, ROLLOUT_ULP, "FMU vs VM, scripted inputs")
    ref_set = _vm_rollout(x0, U_set, ms.seed_car())
    assert_within_ulp(X[1:], ref_set, ROLLOUT_ULP, "FMU vs VM, the inputs FMPy set")
    record_bit_identity("FMU vs VM car_step, 10,000 steps", X[1:], ref_set)
    assert ref[:, 5].min() < -0.5 and ref[:, 3].max() > 30 and ref[:, 3].min() < 0   # it turns, speeds, reverses


def test_diagnostic_outputs_are_the_vms_car_diagnostics_of_the_state_and_input(car_fmu):
    result = fmpy.simulate_fmu(str(car_fmu), stop_time=20.0, output_interval=20 * DT, input=_signal(SEGMENTS, 20.0),
                               output=[*STATES, "delta", "thr", "hb", "Fz_FL", "Fz_FR", "Fz_RL", "Fz_RR", "ax",
                                       "ay", "drag", "downforce", "grip_RR", "headroom_RL", "lt_residual_ay"])
    diag = ms.car_diagnostics()
    names = ms.registry.DIAGNOSTIC_NAMES
    got, ref = [], []
    for row in result[1::10]:
        out = dict(zip(names, (np.array(o).ravel() for o in diag([row[s] for s in STATES], [row["delta"], row["thr"],
                                                                                            row["hb"]],
                                                                   ms.seed_car().vector()))))
        got.append([*(row[f"Fz_{w}"] for w in ms.WHEELS), row["ax"], row["ay"], row["drag"], row["downforce"],
                    row["grip_RR"], row["headroom_RL"], row["lt_residual_ay"]])
        ref.append([*out["Fz"], out["ax"][0], out["ay"][0], out["drag"][0], out["downforce"][0],
                    out["grip"][3], out["headroom"][2], out["lt_residual"][1]])
    assert len(got) >= 10
    assert_within_ulp(got, ref, DIAGNOSTIC_ULP, "FMU diagnostic outputs vs VM car_diagnostics")


def test_diagnostics_follow_the_state_after_each_step_and_each_new_input(slave):
    """Reference: the VM's car_diagnostics at the VM's state, read after steps with the inputs held
    and after an input change without a step."""
    slave.start(delta=0.2, thr=0.7)
    diag = ms.car_diagnostics()
    x = np.array([0, 0, 0, 20.0, 0, 0])
    for u in ([0.2, 0.7, 0.0], [0.2, 0.7, 0.0], [-0.1, 0.7, 1.0]):
        if u[0] != 0.2:
            slave.set(delta=u[0], hb=u[2])
        else:
            slave.step()
            x = _vm_rollout(x, np.array([u]), ms.seed_car())[-1]
        Fz = np.array(diag(x, u, ms.seed_car().vector())[0]).ravel()
        assert_within_ulp(slave.get(*(f"Fz_{w}" for w in ms.WHEELS)), Fz, STEP_ULP, "FMU Fz vs VM", axis=None)


def test_parameters_and_throttle_changed_through_fmpy_match_the_vm_with_that_car(car_fmu):
    segments = [(0.0, 0.1, 0.2, 0.0), (3.002, -0.1, 1.0, 0.0), (6.002, 0.0, -0.5, 0.0)]
    n = 2500
    result = fmpy.simulate_fmu(str(car_fmu), stop_time=n * DT, output_interval=DT, input=_signal(segments, n * DT),
                               start_values={"m": 1500.0, "Cl": 2.0, "vx0": 25.0, "psi0": 0.5},
                               output=[*STATES, "delta", "thr", "hb"])
    X = _columns(result, STATES)[1:]
    U_set = _columns(result, ("delta", "thr", "hb"))[1:]
    np.testing.assert_allclose(U_set, _scripted_inputs(segments, n), rtol=0, atol=1e-15)
    heavy = ms.seed_car().replace(m=1500.0, Cl=2.0)
    x0 = np.array([0.0, 0.0, 0.5, 25.0, 0.0, 0.0])
    ref = _vm_rollout(x0, _scripted_inputs(segments, n), heavy)
    assert_within_ulp(X, ref, ROLLOUT_ULP, "FMU with m, Cl set vs VM, scripted inputs")
    assert_within_ulp(X, _vm_rollout(x0, U_set, heavy), ROLLOUT_ULP, "FMU with m, Cl set vs VM")
    seed = _vm_rollout(x0, U_set, ms.seed_car())
    assert np.abs(X - seed).max() > 1.0                       # the changed car is another car


def test_coupled_fmu_matches_coupled_step_in_the_vm(coupled_fmu):
    """The car crossing the viaduct: car, position and modal states the VM's ``coupled_step`` to
    ``ROLLOUT_ULP``; deflections the VM's ``bridge_response`` to ``STEP_ULP``; DAF and load against
    numpy."""
    n = 1500
    segments = [(0.0, 0.0, 0.3, 0.0), (2.002, 0.02, -0.3, 0.0)]
    md = fmpy.read_model_description(str(coupled_fmu))
    z_names = [v.name for v in md.modelVariables if v.name.startswith("span")]
    assert len(z_names) == 36
    out_names = [*STATES, "s", *z_names, "delta", "thr", "hb", "w_mid_1", "w_mid_2", "w_mid_3", "daf", "load"]
    result = fmpy.simulate_fmu(str(coupled_fmu), stop_time=n * DT, output_interval=DT,
                               input=_signal(segments, n * DT), start_values={"s0": -10.0, "vx0": 30.0},
                               output=out_names)
    U = _columns(result, ("delta", "thr", "hb"))[1:]
    step = ms.registry.coupled_step().mapaccum("crossing", n, [0, 2, 3], [0, 1, 2])
    x0 = np.array([0.0, 0.0, 0.0, 30.0, 0.0, 0.0])
    Xr, Sr, Zr = (np.array(a).T for a in step(x0, U.T, -10.0, np.zeros(36), ms.seed_car().vector(),
                                              ms.seed_bridge().vector()))
    assert_within_ulp(_columns(result, STATES)[1:], Xr, ROLLOUT_ULP, "coupled FMU car states vs VM")
    assert_within_ulp(result["s"][1:], Sr.ravel(), ROLLOUT_ULP, "coupled FMU position vs VM")
    assert_within_ulp(_columns(result, z_names)[1:], Zr, ROLLOUT_ULP, "coupled FMU modal states vs VM", axis=None)
    assert Sr.max() > 3 * ms.seed_bridge().L and Zr.std() > 0       # it crossed all three spans, they rang
    pb = ms.seed_bridge()
    response = ms.registry.bridge_response()
    daf_seen = []
    for k in range(0, n, 50):
        row = result[k + 1]
        w_mid = np.array(response(Zr[k], pb.vector())[2]).ravel()
        assert_within_ulp([row["w_mid_1"], row["w_mid_2"], row["w_mid_3"]], w_mid, ROLLOUT_ULP,
                          "coupled FMU mid-span deflections vs VM", axis=None)
        car = ms.seed_car()
        v2 = row["vx"] ** 2 + row["vy"] ** 2
        load = car.m * car.g + 0.5 * car.rho * car.Cl * car.A * v2
        assert row["load"] == pytest.approx(load, rel=1e-12)
        span = int(np.floor(row["s"] / pb.L))
        daf = w_mid[span] / pb.static_midspan_deflection(load) if 0 <= row["s"] < 3 * pb.L else 0.0
        assert row["daf"] == pytest.approx(daf, rel=1e-12, abs=1e-15)
        daf_seen.append(row["daf"])
    assert 0.5 < max(daf_seen) < 2.0


# ---------------------------------------------------------------- rebuilding the source FMU
def _reference_run(path, unzipdir=None):
    return fmpy.simulate_fmu(str(unzipdir or path), stop_time=2.0, output_interval=DT,
                             input=_signal(SEGMENTS[:1], 2.0), output=list(STATES))


def _unzip_without_binary(car_fmu, folder):
    shutil.rmtree(folder, ignore_errors=True)
    fmpy.extract(str(car_fmu), str(folder))
    shutil.rmtree(folder / "binaries")
    return folder


def test_source_fmu_rebuilds_through_fmpys_compile_path_with_the_same_bits(car_fmu, tmp_path):
    """FMPy compiles a source FMU with CMake and its own copy of the standard FMI headers (which
    mphub_fmi2.h then includes, so the compiler checks every FMI definition against them)."""
    from fmpy.build import build_platform_binary
    folder = _unzip_without_binary(car_fmu, tmp_path / "unzipped")
    (tmp_path / "build").mkdir()
    build_platform_binary(folder, build_dir=tmp_path / "build")
    assert (folder / "binaries" / "linux64" / "mphub_car.so").is_file()
    rebuilt = _reference_run(car_fmu, folder)
    np.testing.assert_array_equal(_columns(rebuilt, STATES), _columns(_reference_run(car_fmu), STATES))


def _has_fma() -> bool:
    try:
        return " fma " in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


@pytest.mark.parametrize("extra", ["", "-O3 -march=native -ffp-contract=fast -std=gnu99"], ids=["as-written", "fma"])
def test_source_fmu_builds_with_the_system_compiler_alone(car_fmu, tmp_path, extra):
    """The build line written at the top of the glue source, run as it is in sources/; and with the
    flags of a tool that lets the compiler fuse multiply-adds on this CPU (the sources switch that
    off themselves, so the bits stay the VM's)."""
    if extra and not _has_fma():
        pytest.skip("this CPU has no fused multiply-add")
    folder = _unzip_without_binary(car_fmu, tmp_path / "unzipped")
    (folder / "binaries" / "linux64").mkdir(parents=True)
    glue = (folder / "sources" / "mphub_car.c").read_text()
    line = re.search(r"Rebuild with the system compiler alone.*\n\s+(cc .+)\n", glue).group(1)
    if extra:
        line = f"{line.replace(' -ffp-contract=off', '')} {extra}"
    subprocess.run(line, shell=True, cwd=folder / "sources", check=True, capture_output=True)
    rebuilt = _reference_run(car_fmu, folder)
    np.testing.assert_array_equal(_columns(rebuilt, STATES), _columns(_reference_run(car_fmu), STATES))


def test_fmi_definitions_compile_against_the_standard_headers_at_strict_warnings(car_fmu, tmp_path):
    headers = Path(fmpy.__file__).parent / "c-code"
    assert (headers / "fmi2Functions.h").is_file()
    folder = _unzip_without_binary(car_fmu, tmp_path / "unzipped")
    cmd = ["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-fsyntax-only", "-I", str(headers),
           "-DMPHUB_REQUIRE_STANDARD_FMI2_HEADERS", str(folder / "sources" / "mphub_car.c")]
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


# ---------------------------------------------------------------- the step rule
def test_a_communication_step_of_k_times_4_ms_equals_k_internal_steps_of_the_vm(slave):
    """Reference: 25 VM steps. One doStep of 0.1 s = 25 doSteps of 4 ms, bit for bit (one FMU); the
    VM's to ``STEP_ULP`` (another engine)."""
    slave.start(delta=0.1, thr=0.5)
    slave.step(0.1)
    one = slave.get(*STATES)
    other = Slave(slave.path, unzipdir=slave.unzipdir, instance_name="other")
    try:
        other.start(delta=0.1, thr=0.5)
        for _ in range(25):
            other.step(DT)
        many = other.get(*STATES)
    finally:
        other.close()
    ref = _vm_rollout([0, 0, 0, 20, 0, 0], np.tile([0.1, 0.5, 0.0], (25, 1)), ms.seed_car())[-1]
    assert one == many
    assert_within_ulp([one], [ref], STEP_ULP, "FMU after 25 steps vs VM")


def test_a_communication_step_not_a_multiple_of_4_ms_is_refused_and_the_state_kept(slave):
    slave.start(thr=0.4)
    slave.step(0.008)
    before = slave.get(*STATES)
    for h in (0.006, 0.001, 0.004 * (1 + 1e-5), 0.0, -0.004, float("nan")):
        message = slave.refused(slave.fmu.doStep, currentCommunicationPoint=slave.t, communicationStepSize=h)
        assert "communicationStepSize" in message
        assert slave.get(*STATES) == before and slave.fmu.getRealStatus(2) == pytest.approx(0.008)
    assert "not a whole multiple of the internal step 0.004" in slave.refused(
        slave.fmu.doStep, currentCommunicationPoint=slave.t, communicationStepSize=0.01)
    slave.step(0.004 * (1 + 1e-9))        # floating-point noise on a whole multiple is accepted
    slave.step(0.012)
    ref = _vm_rollout([0, 0, 0, 20, 0, 0], np.tile([0.0, 0.4, 0.0], (6, 1)), ms.seed_car())[-1]
    assert_within_ulp([slave.get(*STATES)], [ref], STEP_ULP, "FMU after 6 steps vs VM")
    message = slave.refused(slave.fmu.doStep, currentCommunicationPoint=1.0, communicationStepSize=DT)
    assert "is not this FMU's time" in message


# ---------------------------------------------------------------- saved states
def _drive(slave, seconds: float, t0: float) -> np.ndarray:
    rows = []
    for k in range(int(round(seconds / DT))):
        t = t0 + k * DT
        slave.set(delta=0.3 * np.sin(0.7 * t), thr=0.8 if t < 12 else -0.6, hb=1.0 if 16 < t < 17 else 0.0)
        slave.step()
        rows.append(slave.get(*STATES, "Fz_FL", "ay"))
    return np.array(rows)


def test_get_and_set_fmu_state_roll_back_to_an_identical_continuation(slave):
    slave.start()
    _drive(slave, 10.0, 0.0)
    saved = slave.fmu.getFMUstate()
    first = _drive(slave, 5.0, 10.0)
    slave.fmu.setFMUstate(saved)
    slave.t = 10.0
    assert slave.fmu.getRealStatus(2) == pytest.approx(10.0)
    second = _drive(slave, 5.0, 10.0)
    np.testing.assert_array_equal(first, second)
    serialized = slave.fmu.serializeFMUstate(saved)
    slave.fmu.freeFMUstate(saved)
    other = Slave(slave.path, unzipdir=slave.unzipdir, instance_name="restored")
    try:
        other.start()
        state = other.fmu.deSerializeFMUstate(serialized)
        other.fmu.setFMUstate(state)
        other.t = 10.0
        np.testing.assert_array_equal(_drive(other, 5.0, 10.0), first)
        other.fmu.freeFMUstate(state)
    finally:
        other.close()
    assert np.abs(first[-1] - _drive(slave, 0.004, 15.0)[0]).max() > 0    # the drive goes on from 15 s


@pytest.fixture
def coupled_state(coupled_fmu) -> bytes:
    """A serialized state of the car-on-viaduct FMU (its Slave closed before the test's own starts:
    FMPy's logger proxy serves the newest instance)."""
    coupled = Slave(coupled_fmu, instance_name="coupled")
    try:
        coupled.start()
        coupled.step()
        return bytes(coupled.fmu.serializeFMUstate(coupled.fmu.getFMUstate()))
    finally:
        coupled.close()


def test_a_damaged_or_foreign_serialized_state_is_refused(coupled_state, slave):
    slave.start()
    slave.step()
    good = slave.fmu.serializeFMUstate(slave.fmu.getFMUstate())
    for bad in (good[:-1], good[:40], b"x" * len(good), good[:16] + b"{other-guid}" + good[28:]):
        message = slave.refused(slave.fmu.deSerializeFMUstate, bad)
        assert "fmi2DeSerializeFMUstate" in message
    assert "not a state of this FMU" in slave.refused(slave.fmu.setFMUstate, None)
    assert "fmi2DeSerializeFMUstate" in slave.refused(slave.fmu.deSerializeFMUstate, coupled_state)


# A serialized state, as docs/fmu.md describes it: magic (8 bytes), format version (uint32), 0 (uint32), GUID
# (48), the state's size (uint64), the state (its magic, 8 bytes, then r[value reference] as doubles, ...), then
# the FNV-1a 64 hash of every byte before it; native byte order.
_R_AT = 72 + 8


def _fnv1a64(data: bytes) -> int:
    """FNV-1a, 64 bits, from its definition (offset basis 0xcbf29ce484222325, prime 2^40 + 2^8 + 0xb3)."""
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) % 2 ** 64
    return h


def _resealed(state: bytes) -> bytes:
    """``state`` (already changed) with its checksum made to match again."""
    import sys
    body = bytes(state[:-8])
    return body + _fnv1a64(body).to_bytes(8, sys.byteorder)


def _with(state: bytes, at: int, new: bytes) -> bytes:
    return _resealed(bytes(state[:at]) + new + bytes(state[at + len(new):]))


def test_every_one_byte_change_of_a_serialized_state_is_refused_and_the_untouched_one_continues(slave):
    slave.start()
    _drive(slave, 2.0, 0.0)
    saved = slave.fmu.getFMUstate()
    good = bytes(slave.fmu.serializeFMUstate(saved))
    assert good[-8:] == _resealed(good)[-8:]    # the checksum is FNV-1a 64 of the bytes before it
    first = _drive(slave, 1.0, 2.0)
    rng = np.random.default_rng(25)
    refused = 0
    for i in range(len(good)):
        for mask in (0xFF, 0x01, 0x80, int(rng.integers(1, 255))):
            bad = bytearray(good)
            bad[i] ^= mask
            assert "fmi2DeSerializeFMUstate" in slave.refused(slave.fmu.deSerializeFMUstate, bytes(bad)), (i, mask)
            refused += 1
    assert refused == 4 * len(good)
    state = slave.fmu.deSerializeFMUstate(good)
    slave.fmu.setFMUstate(state)
    slave.t = 2.0
    np.testing.assert_array_equal(_drive(slave, 1.0, 2.0), first)    # bit-identical continuation
    slave.fmu.freeFMUstate(state)
    slave.fmu.freeFMUstate(saved)


def test_a_state_of_another_version_or_fmu_or_with_values_out_of_range_is_refused_though_its_checksum_holds(slave):
    import struct
    import sys
    slave.start()
    slave.step()
    good = bytes(slave.fmu.serializeFMUstate(slave.fmu.getFMUstate()))
    order = "<" if sys.byteorder == "little" else ">"
    refused = lambda bad: slave.refused(slave.fmu.deSerializeFMUstate, bad)
    assert "format version 1; this FMU reads version 2" in refused(_with(good, 8, struct.pack(order + "I", 1)))
    assert "saved by another FMU" in refused(_with(good, 16, b"{00000000-0000-0000-0000-000000000000}\0"))
    assert "saved by another FMU (GUID ??, this one" in refused(_with(good, 16, b"\xff\x84\x00\x01"))   # logged as text
    double = lambda value: struct.pack(order + "d", value)
    m_at = _R_AT + 8 * slave.vr["m"]
    assert "m = -1300 [kg] is outside its range" in refused(_with(good, m_at, double(-1300.0)))
    assert "m = NaN is not a number" in refused(_with(good, m_at, double(float("nan"))))
    vx_at = _R_AT + 8 * slave.vr["vx"]
    assert "vx = inf [m/s] must be finite" in refused(_with(good, vx_at, double(float("inf"))))
    thr_at = _R_AT + 8 * slave.vr["thr"]
    assert "thr" in refused(_with(good, thr_at, double(float("nan"))))
    assert slave.get("m") == [float(slave.md.modelVariables[slave.vr["m"]].start)]   # nothing was applied


# ---------------------------------------------------------------- bad calls
def test_wrong_value_references_nan_inputs_outputs_and_late_initial_values_are_errors(slave):
    assert "no Real variable has the value reference 9999" in slave.refused(slave.fmu.getReal, [9999])
    assert "fmi2DoStep is not allowed in instantiated" in slave.refused(slave.fmu.doStep, 0.0, DT)
    slave.start()
    assert "delta = NaN is not a number" in slave.refused(slave.set, delta=float("nan"))
    assert "thr = inf [-] must be finite" in slave.refused(slave.set, thr=float("inf"))
    assert "X (value reference 0) is an output" in slave.refused(slave.set, X=1.0)
    assert "fixed parameter" in slave.refused(slave.set, vx0=1.0)
    assert "no Integer variables" in slave.refused(slave.fmu.setInteger, [0], [1])
    assert "not provided" in slave.refused(slave.fmu.getDirectionalDerivative, [0], [6], [1.0])
    assert slave.get("delta", "thr") == [0.0, 0.0]
    slave.set(delta=0.2, thr=2.0)             # outside thr's range the model clips: accepted
    assert slave.get("delta", "thr") == [0.2, 2.0]


def _accepted_by_car_params(name: str, value: float) -> bool:
    v = ms.seed_car().vector()
    v[ms.CarParams.names().index(name)] = value
    try:
        ms.CarParams.check_vectors(v)
    except ValueError:
        return False
    return True


def test_parameter_values_are_refused_exactly_where_car_params_refuses_them(slave):
    """Reference: ``CarParams.check_vectors``. Each field at and beyond its bounds, NaN, +-inf."""
    slave.start()
    checked = 0
    for f in fields(ms.CarParams):
        lo, hi = f.metadata["lo"], f.metadata["hi"]
        start = slave.get(f.name)[0]
        for value in {lo, lo - 0.5, np.nextafter(lo, np.inf), hi, hi + 0.5, float("nan"), np.inf, -np.inf, 0.0}:
            if f.name in ("v_min", "v_max") and np.isfinite(value) and value > 0:
                continue            # the cross-field rule of these two is checked before stepping (below)
            expected = _accepted_by_car_params(f.name, value)
            if expected:
                slave.set(**{f.name: value})
                slave.set(**{f.name: start})
            else:
                message = slave.refused(slave.set, **{f.name: value})
                assert f.name in message and slave.get(f.name) == [start]
            checked += 1
    assert checked > 250


def test_inconsistent_speeds_are_refused_before_initialisation_ends_and_before_a_step(slave):
    slave.fmu.setupExperiment(startTime=0.0)
    slave.fmu.enterInitializationMode()
    slave.set(v_min=95.0)                     # above v_max = 90: CarParams refuses it
    with pytest.raises(ValueError, match="v_min"):
        ms.seed_car().replace(v_min=95.0)
    assert "v_min must be below v_max" in slave.refused(slave.fmu.exitInitializationMode)
    slave.set(v_max=100.0)
    slave.fmu.exitInitializationMode()
    slave.step()
    slave.set(v_max=50.0)
    assert "v_min must be below v_max" in slave.refused(slave.fmu.doStep, slave.t, DT)


def test_instantiating_with_another_guid_fails_with_a_logged_message(car_fmu, fmu_dir):
    unzipdir = fmu_dir / "car_unzipped"
    if not unzipdir.exists():
        fmpy.extract(str(car_fmu), str(unzipdir))
    with pytest.raises(Exception, match="Failed to instantiate"):
        Slave(car_fmu, unzipdir=str(unzipdir), guid="{00000000-0000-0000-0000-000000000000}")


def test_debug_logging_traces_calls_and_refuses_unknown_categories(slave):
    slave.fmu.setDebugLogging(True, ["logCalls"])
    slave.start(thr=0.5)
    slave.step()
    texts = [m for s, m in slave.messages if s == 0]
    assert any("fmi2SetReal: thr = 0.5 [-]" in m for m in texts)
    assert any("fmi2DoStep: 0 s -> 0.004 s in 1 internal steps" in m for m in texts)
    assert "unknown log category 'chatty'" in slave.refused(slave.fmu.setDebugLogging, True, ["chatty"])


# ---------------------------------------------------------------- the command line
def test_mphub_fmu_refuses_bad_inputs_with_one_line_before_any_work(tmp_path, capsys):
    from mphub_sym.cli import main
    existing = tmp_path / "folder"
    existing.mkdir()
    cases = [(["--out", str(existing)], "is a folder"), (["--out", str(tmp_path / "car.zip")], "must end in .fmu"),
             (["--out", "/proc/car.fmu"], "cannot be written"), (["--function", "car_rhs"], "car_step or coupled_step"),
             (["--car", str(tmp_path / "missing.toml")], "no such file"), (["--dt", "0.5"], "--dt"),
             (["--car", "nope"], "unknown car")]
    for argv, what in cases:
        out = argv if "--out" in argv else [*argv, "--out", str(tmp_path / "x.fmu")]
        assert main(["fmu", *out]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("mphub fmu: ") and what in err and "\n" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder"]


def test_mphub_fmu_writes_a_toml_cars_fmu_whole_replacing_an_old_one(tmp_path):
    from mphub_sym.cli import main
    car = tmp_path / "heavy car.toml"
    car.write_text('base = "seed"\nm = 1500.0\n')
    out = tmp_path / "out dir" / "heavy.fmu"
    out.parent.mkdir()
    import zipfile
    with zipfile.ZipFile(out, "w") as z:   # an older FMU of mphub fmu (a file of the user's is refused)
        z.writestr("modelDescription.xml", '<fmiModelDescription generationTool="mphub-sym 0.0 (codegen.fmu)"/>')
    assert main(["fmu", "--car", str(car), "--out", str(out)]) == 0
    md = fmpy.read_model_description(str(out))
    assert {v.name: v.start for v in md.modelVariables}["m"] in ("1500.0", 1500.0)
    assert "heavy car" in md.modelName
    assert [p.name for p in out.parent.iterdir()] == ["heavy.fmu"]      # no temporary file left
    assert main(["fmu", "--out", str(out)]) == 0                         # the FMU just built is ours to replace
    assert "heavy car" not in fmpy.read_model_description(str(out)).modelName


def test_viaduct_outputs_are_built_from_the_registry_pieces():
    f = viaduct_outputs()
    assert f.name_in() == ["x", "s", "z", "p", "pb"] and f.name_out() == ["w_mid", "daf", "load"]
    x = [0, 0, 0, 30.0, 0, 0]
    car, pb = ms.seed_car(), ms.seed_bridge()
    z = np.zeros(36)
    z[0] = 1e-3                                # span 1, mode 1: w_mid_1 = q1 sin(pi / 2)
    w_mid, daf, load = (np.array(o).ravel() for o in f(x, 20.0, z, car.vector(), pb.vector()))
    static = load[0] * pb.L ** 3 / (48 * pb.EI)
    assert w_mid.tolist() == [1e-3, 0.0, 0.0] and daf[0] == pytest.approx(1e-3 / static, rel=1e-14)
    assert float(f(x, -1.0, z, car.vector(), pb.vector())[1]) == 0.0


def test_fmu_benchmark_runs_and_its_fmu_rows_have_the_rollouts_bits(car_fmu, repo_root):
    """The benchmark's own correctness (not its timings): every FMU path it times reproduces the
    compiled rollout bit for bit."""
    import json
    import os
    import sys
    out = subprocess.run([sys.executable, str(repo_root / "benchmarks" / "bench_fmu.py"), "--steps", "40",
                          "--repeats", "1", "--json", "--fmu", str(car_fmu)], capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONPATH": str(repo_root)}, timeout=600)
    rows = {r["path"]: r for r in json.loads(out.stdout)}
    assert set(rows) == {"c_rollout", "c_rollout_held", "fmu_inside", "fmpy_dostep", "fmpy_cosim", "fmpy_simulate"}
    assert [rows[p]["max_abs_vs_rollout"] for p in ("fmu_inside", "fmpy_dostep", "fmpy_cosim")] == [0.0, 0.0, 0.0]
    # each row's bookkeeping: the steps and repeats asked for, the baseline its docstring names,
    # with one repeat the median time is the only one, and the ratio is over the baseline's row
    assert {p: r["baseline"] for p, r in rows.items()} == {
        "c_rollout": "c_rollout", "c_rollout_held": "c_rollout_held", "fmu_inside": "c_rollout_held",
        "fmpy_dostep": "c_rollout_held", "fmpy_cosim": "c_rollout", "fmpy_simulate": "c_rollout"}
    for r in rows.values():
        assert (r["n_steps"], r["repeats"]) == (40, 1)
        assert r["best_ns_per_step"] == r["ns_per_step"]
        assert r["ratio_to_rollout"] == pytest.approx(r["ns_per_step"] / rows[r["baseline"]]["ns_per_step"], rel=1e-15)
    assert rows["c_rollout"]["ratio_to_rollout"] == rows["c_rollout_held"]["ratio_to_rollout"] == 1.0


def test_an_fmu_with_a_2_ms_internal_step_takes_10_ms_communication_steps(tmp_path):
    """``mphub fmu --dt 0.002``: reference, the VM's ``car_step(dt=0.002)``, 5 steps per 10 ms."""
    from mphub_sym.cli import main
    path = tmp_path / "fine.fmu"
    assert main(["fmu", "--dt", "0.002", "--out", str(path)]) == 0
    md = fmpy.read_model_description(str(path))
    assert md.defaultExperiment.stepSize == "0.002"
    s = Slave(path)
    try:
        s.start(delta=0.1, thr=0.5)
        for _ in range(10):
            s.step(0.01)
        got = s.get(*STATES)
        assert "multiple of the internal step 0.002" in s.refused(s.fmu.doStep, s.t, 0.003)
    finally:
        s.close()
    step = ms.registry.car_step(0.002)
    ref = np.array(step.mapaccum(50)([0, 0, 0, 20, 0, 0], np.tile([[0.1], [0.5], [0.0]], (1, 50)),
                                     ms.seed_car().vector()))[:, -1]
    assert_within_ulp([got], [ref], STEP_ULP, "FMU at 2 ms after 50 steps vs VM")


def test_null_pointers_and_a_null_instance_are_errors_not_crashes(slave):
    """Calls straight into the binary (no FMPy wrapper) with NULL where an array or the instance
    belongs: each returns fmi2Error (3), or fmi2OK for an empty request."""
    lib = ctypes.CDLL(str(Path(slave.unzipdir) / "binaries" / "linux64" / "mphub_car.so"))
    c = slave.fmu.component
    P, N = ctypes.c_void_p, None
    calls = {"fmi2GetReal": (P, P, ctypes.c_size_t, P), "fmi2SetReal": (P, P, ctypes.c_size_t, P),
             "fmi2DoStep": (P, ctypes.c_double, ctypes.c_double, ctypes.c_int), "fmi2GetFMUstate": (P, P),
             "fmi2SetFMUstate": (P, P), "fmi2SerializedFMUstateSize": (P, P, P),
             "fmi2DeSerializeFMUstate": (P, P, ctypes.c_size_t, P), "fmi2SetDebugLogging": (P, ctypes.c_int,
                                                                                             ctypes.c_size_t, P)}
    for name, argtypes in calls.items():
        getattr(lib, name).argtypes = argtypes
        getattr(lib, name).restype = ctypes.c_int
    assert lib.fmi2GetReal(c, N, 3, N) == 3 and lib.fmi2SetReal(c, N, 2, N) == 3
    assert lib.fmi2GetReal(c, N, 0, N) == 0                  # nothing asked, nothing wrong
    assert lib.fmi2GetReal(N, N, 0, N) == 3 and lib.fmi2DoStep(N, 0.0, DT, 1) == 3
    assert lib.fmi2GetFMUstate(c, N) == 3 and lib.fmi2SetFMUstate(c, N) == 3
    assert lib.fmi2SerializedFMUstateSize(c, N, N) == 3
    assert lib.fmi2DeSerializeFMUstate(c, N, 10, N) == 3
    assert lib.fmi2SetDebugLogging(c, 1, 2, N) == 3
    lib.fmi2Instantiate.restype = P
    lib.fmi2Instantiate.argtypes = (P, ctypes.c_int, P, P, P, ctypes.c_int, ctypes.c_int)
    assert lib.fmi2Instantiate(b"x", 1, slave.md.guid.encode(), N, N, 0, 0) is None
    assert lib.fmi2Instantiate(b"x", 0, slave.md.guid.encode(), N, ctypes.byref(slave.callbacks), 0, 0) is None
    lib.fmi2FreeInstance.argtypes = (P,)
    lib.fmi2FreeInstance(N)
    assert "co-simulation only" in slave.messages[-1][1]
