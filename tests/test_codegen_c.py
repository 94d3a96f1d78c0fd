"""Generated C (codegen.c) against the CasADi SX virtual machine, and its build cache.

References: the registry's SX Functions evaluated by CasADi's VM, to the ulp tolerances of
``tests/ulp.py`` (another compiler or libm may round a transcendental call differently: bit
identity with the VM, which this machine's glibc gives, is recorded, not required); the exactly
rounded IEEE operations (fmax, comparisons, signed zeros, NaN) bit for bit; the generated C against
itself (a batch against a single call, one thread against two) bit for bit, which the emitter
promises; the compiler's own messages for faults, and the cache folder's contents for the cache
behaviour.
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
import textwrap

import casadi as ca
import numpy as np
import pytest

import mphub_sym as ms
from codegen import c as cc
from codegen.bench import demanding_inputs
from mphub_sym.c_build import BuildOptions, compile_cached
from ulp import DIAGNOSTIC_ULP, ROLLOUT_ULP, STEP_ULP, assert_within_ulp

N_STEPS = 10_000


@pytest.fixture(scope="session")
def c_cache(tmp_path_factory):
    """One cache folder for the session (shared with test_bench.py): compile each library once."""
    folder = tmp_path_factory.getbasetemp() / "mphub-c-cache"
    folder.mkdir(exist_ok=True)
    return folder


@pytest.fixture(scope="session")
def stepper(c_cache):
    return cc.Stepper(cache=c_cache)


@pytest.fixture(scope="session")
def vector_stepper(c_cache):
    return cc.Stepper(math="vector", cache=c_cache)


@pytest.fixture(scope="session")
def vm_trajectory():
    """10,000 SX-VM steps under the demanding input programme."""
    x0, U = demanding_inputs(N_STEPS)
    X = np.array(ms.car_step().mapaccum(N_STEPS)(x0, U.T, ms.seed_car().vector())).T
    return x0, U, X


def _tiny_function(name="tiny"):
    x = ca.SX.sym("x", 2)
    y = ca.SX.sym("y")
    return ca.Function(name, [x, y], [ca.vertcat(ca.fmax(x[0], y) * ca.sin(x[1]), x[0] + y)], ["x", "y"], ["z"])


# ---------------------------------------------------------------- agreement with the SX VM

def test_vm_trajectory_covers_braking_handbrake_standstill_and_reverse(vm_trajectory):
    """The agreement tests below mean something only if the inputs reach these regimes."""
    _, U, X = vm_trajectory
    vx = X[:, 3]
    assert (U[:, 1] == -1.0).any() and (U[:, 2] == 1.0).any()
    assert vx.max() > 15 and vx.min() < -1.0          # forward and reverse
    assert np.abs(vx).min() < 0.05                   # through standstill
    assert np.abs(X[:, 5]).max() > 0.5               # yawing hard in the handbrake turn


def test_generated_c_single_step_matches_sx_vm_to_step_ulp(stepper, record_bit_identity):
    rng = np.random.default_rng(3)
    f, p = ms.car_step(), ms.seed_car().vector()
    kernel, call, ref = [], [], []
    for _ in range(200):
        x = np.array([*rng.normal(0, 50, 2), rng.uniform(-3, 3), rng.uniform(-10, 50), *rng.normal(0, 2, 2)])
        u = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-1, 1), rng.uniform(0, 1) * (rng.random() < 0.3)])
        ref.append(np.array(f(x, u, p)).ravel())
        kernel.append(stepper.step(x, u))                         # the emitted kernel
        call.append(stepper.compiled(x, u, p))                    # CasADi's generated call
    assert_within_ulp(kernel, ref, STEP_ULP, "emitted C kernel vs VM car_step")
    assert_within_ulp(call, ref, STEP_ULP, "CasADi's generated C call vs VM car_step")
    record_bit_identity("C (emitted kernel) vs VM car_step, 200 single steps", kernel, ref)


def test_compiled_rollout_matches_sx_vm_to_rollout_ulp_over_10000_steps(stepper, vm_trajectory, record_bit_identity):
    x0, U, X_vm = vm_trajectory
    X_c = stepper.rollout(x0, U)
    assert X_c.shape == (N_STEPS, 6)
    assert_within_ulp(X_c, X_vm, ROLLOUT_ULP, "C rollout vs VM, 10,000 steps")
    record_bit_identity("C rollout vs VM car_step, 10,000 steps", X_c, X_vm)
    # the compiled step from Python, step after step, is the compiled rollout's (one kernel)
    x, X_steps = x0, []
    for k in range(500):
        x = stepper.step(x, U[k])
        X_steps.append(x)
    assert np.array_equal(X_steps, X_c[:500])


def test_batch_of_identical_cars_is_bit_identical_to_single_step(stepper, vm_trajectory):
    _, U, X = vm_trajectory
    x, u = X[3000], U[3001]
    n = 1003  # 250 groups of four lanes plus a tail of three
    out = stepper.batch(np.tile(x[:, None], (1, n)), np.tile(u[:, None], (1, n)))
    single = stepper.step(x, u)
    assert out.shape == (6, n)
    for k in range(n):
        assert np.array_equal(out[:, k], single)


def test_batch_of_different_cars_and_parameter_sets_matches_sx_vm_map(stepper, vm_trajectory):
    _, U, X = vm_trajectory
    n = 515
    pick = np.linspace(0, N_STEPS - 1, n).astype(int)
    XB, UB = X[pick].T.copy(), U[pick].T.copy()
    cars = [ms.seed_car().replace(mu=mu, m=m) for mu, m in zip(np.linspace(0.6, 1.6, n), np.linspace(900, 1800, n))]
    PB = np.column_stack([c.vector() for c in cars])
    ref = np.array(ms.car_step().map(n)(XB, UB, PB))
    assert_within_ulp(stepper.batch(XB, UB, PB), ref, STEP_ULP, "C batch of cars vs VM map", axis=1)
    # one parameter vector broadcast to every car, and the bound parameters (None): the same bits
    ref_seed = np.array(ms.car_step().map(n)(XB, UB, ms.seed_car().vector()))
    seed = stepper.batch(XB, UB, ms.seed_car().vector())
    assert_within_ulp(seed, ref_seed, STEP_ULP, "C batch of seed cars vs VM map", axis=1)
    assert np.array_equal(stepper.batch(XB, UB), seed)


def test_batch_threads_give_the_same_bits(c_cache, vm_trajectory):
    _, U, X = vm_trajectory
    n = 1000
    pick = np.linspace(0, N_STEPS - 1, n).astype(int)
    XB, UB = X[pick].T.copy(), U[pick].T.copy()
    one = cc.Stepper(threads=1, cache=c_cache).batch(XB, UB)
    two = cc.Stepper(threads=2, cache=c_cache).batch(XB, UB)
    assert np.array_equal(one, two)


def test_vector_math_batch_differs_from_sx_vm_only_by_rounding(vector_stepper, vm_trajectory):
    """libmvec is a few ulp per call (not correctly rounded, like another libm): one step stays within
    ``STEP_ULP`` of the VM, and is not bitwise."""
    _, U, X = vm_trajectory
    n = 1000
    pick = np.linspace(0, N_STEPS - 1, n).astype(int)
    XB, UB = X[pick].T.copy(), U[pick].T.copy()
    ref = np.array(ms.car_step().map(n)(XB, UB, ms.seed_car().vector()))
    out = vector_stepper.batch(XB, UB)
    assert_within_ulp(out, ref, STEP_ULP, "C vector-math batch vs VM map", axis=1)
    assert not np.array_equal(out, ref), "libmvec rounds some calls differently from libm"
    assert vector_stepper.compiled.source.math == "vector"
    assert "_ZGVdN4v_atan" in vector_stepper.compiled.source.source


def test_vector_math_single_car_has_the_batch_bits(vector_stepper, vm_trajectory):
    """In the vector mode the rollout (and so ``step``) calls libmvec too: a batch of identical
    cars, including the padded tail group, returns the single car's bits at every step."""
    x0, U, _ = vm_trajectory
    n_steps, n_cars = 600, 7
    X_one = vector_stepper.rollout(x0, U[:n_steps])
    assert np.array_equal(vector_stepper.step(x0, U[0]), X_one[0])
    XB = np.tile(x0[:, None], (1, n_cars))
    for k in range(n_steps):
        XB = vector_stepper.batch(XB, np.tile(U[k][:, None], (1, n_cars)))
        assert all(np.array_equal(XB[:, j], X_one[k]) for j in range(n_cars)), f"step {k}"
    assert "_ZGVdN4v_atan((mphub_v4d){" in vector_stepper.compiled.source.source  # wheels side by side


def test_emitted_operations_match_sx_vm_on_signed_zeros_nan_and_inf(c_cache):
    """fmax/fmin/sign/fabs/if_else/comparisons and the exactly rounded arithmetic on the edge cases,
    call and batch vs the VM, bitwise; the libm calls (not required to be correctly rounded) with
    the VM's NaNs and to ``STEP_ULP`` of each value."""
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    exact = [ca.fmax(a, b), ca.fmin(a, b), ca.sign(a), ca.fabs(a), ca.if_else(a > b, a, b), a < b,
             a <= b, a == b, a != b, ca.logic_and(a, b), ca.logic_or(a, b), ca.logic_not(a), -a, a * a,
             2 * a, 1 / a, ca.sqrt(a), ca.floor(a), ca.ceil(a),
             ca.fmax(0, a), ca.fmin(0, a), ca.fmax(1.5, b), ca.fmin(-2.25, b), ca.fmax(a, 0), ca.fmin(b, 1.5)]
    libm = [ca.atan2(a, b), ca.exp(a), ca.log(a), ca.tanh(a), ca.power(a, b), ca.tan(a), ca.cos(a)]
    fn = ca.Function("edge", [a, b], [ca.vertcat(*exact, *libm)], ["a", "b"], ["y"])
    specials = [0.0, -0.0, 1.5, -2.25, np.inf, -np.inf, np.nan, 1e-310, 3.0]
    A, B = np.meshgrid(specials, specials)
    A, B = A.ravel(), B.ravel()
    compiled = cc.compile_function(fn, cache=c_cache)
    ref = np.array(fn.map(A.size)(A[None, :], B[None, :]))
    with np.errstate(all="ignore"):
        out = compiled.batch(A[None, :], B[None, :])
    calls = np.column_stack([compiled(A[k], B[k]) for k in range(A.size)])
    n = len(exact)
    for got in (out, calls):
        nan = np.isnan(ref)
        assert np.array_equal(np.isnan(got), nan)
        same = ~nan[:n]
        assert np.array_equal(got[:n][same].view(np.int64), ref[:n][same].view(np.int64))  # signed zeros too
        for g, r in zip(got[n:].ravel(), ref[n:].ravel()):
            assert_within_ulp([g], [r], STEP_ULP, "libm call in C vs VM")


def test_emitter_refuses_an_unknown_opcode():
    x = ca.SX.sym("x")
    fn = ca.Function("uses_erfinv", [x], [ca.erfinv(x)], ["x"], ["y"])
    with pytest.raises(NotImplementedError, match="OP_ERFINV"):
        cc.generate(fn)


def test_any_registry_function_compiles_and_matches_the_vm(c_cache):
    f = ms.car_diagnostics()
    compiled = cc.compile_function("car_diagnostics", cache=c_cache)
    x, u, p = np.array([1.0, 2.0, 0.3, 25.0, 1.0, 0.2]), np.array([0.1, 0.4, 0.0]), ms.seed_car().vector()
    for got, ref in zip(compiled(x, u, p), f(x, u, p)):
        assert_within_ulp(got, np.array(ref).ravel(order="F"), DIAGNOSTIC_ULP, "C car_diagnostics vs VM", axis=None)
    X = np.column_stack([x, x * 0.5])
    for got, ref in zip(compiled.batch(X, u, p), f.map(2)(X, u, p)):
        assert_within_ulp(got, np.array(ref), DIAGNOSTIC_ULP, "C car_diagnostics batch vs VM", axis=1)
    # an MX Function (the registry's mapaccum rollout) gets the single call only
    src = cc.generate(ms.car_rollout(3))
    assert not src.has_batch and not src.has_rollout and "mphub_car_rollout_call" in src.header


def test_vector_math_source_links_libmvec_and_needs_avx2():
    src = cc.generate("car_step", math="vector")
    assert "-lmvec" in src.build_line() and "-lmvec" not in cc.generate("car_step").build_line()
    assert "#error" in src.source and "__AVX2__" in src.source
    with pytest.raises(ValueError, match="math must be one of"):
        cc.generate("car_step", math="fast")


def test_stepper_refuses_a_function_that_is_not_a_step(c_cache):
    with pytest.raises(ValueError, match="not a step|Stepper needs a step"):
        cc.Stepper("car_diagnostics", cache=c_cache)


# ---------------------------------------------------------------- shapes and dtypes

def test_wrong_shapes_and_dtypes_are_refused_with_the_argument_named(stepper):
    x, u = np.zeros(6), np.zeros(3)
    with pytest.raises(ValueError, match=r"x must have shape \(6,\)"):
        stepper.step(np.zeros(5), u)
    with pytest.raises(ValueError, match=r"u must have shape \(3,\)"):
        stepper.step(x, np.zeros((3, 1)))
    with pytest.raises(TypeError, match="x must hold real numbers.*complex"):
        stepper.step(x.astype(complex), u)
    with pytest.raises(TypeError, match="u must hold real numbers"):
        stepper.step(x, np.array(["a", "b", "c"]))
    with pytest.raises(ValueError, match=r"U must have shape \(N, 3\)"):
        stepper.rollout(x, np.zeros((10, 2)))
    with pytest.raises(ValueError, match=r"X must have shape \(6, n\)"):
        stepper.batch(np.zeros((10, 6)), np.zeros((3, 10)))
    with pytest.raises(ValueError, match=r"U .*shape \(3, 10\)"):
        stepper.batch(np.zeros((6, 10)), np.zeros((3, 9)))
    n_p = ms.CarParams.size()
    with pytest.raises(ValueError, match=rf"P .*shape \({n_p}, 10\)"):
        stepper.batch(np.zeros((6, 10)), np.zeros((3, 10)), np.zeros(n_p - 1))
    with pytest.raises(ValueError, match="params"):
        stepper.params = np.zeros(5)
    with pytest.raises(ValueError, match="out for step"):
        stepper.step(x, u, out=np.zeros(6, dtype=np.float32))
    # integer input converts exactly and is accepted
    assert np.array_equal(stepper.step(np.array([0, 0, 0, 20, 0, 0]), u),
                          stepper.step(np.array([0.0, 0, 0, 20, 0, 0]), u))


# ---------------------------------------------------------------- cache and faults

def test_cache_reuses_an_intact_library_and_keys_on_flags(tmp_path):
    src = cc.generate(_tiny_function())
    first = cc.CompiledFunction(_tiny_function(), cache=tmp_path)
    again = cc.CompiledFunction(_tiny_function(), cache=tmp_path)
    assert first.built and not again.built and first.library_path == again.library_path
    assert first.library_path.with_suffix(".sha256").is_file()
    fast = cc.CompiledFunction(_tiny_function(), cache=tmp_path, fast_math=True)
    assert fast.built and fast.library_path != first.library_path
    assert "-ffast-math" in fast.options.flags() and "-ffast-math" not in first.options.flags()
    assert "-ffp-contract=off" in first.options.flags() and "-Werror" in first.options.flags()
    assert src.prefix == "mphub_tiny"


def test_loading_a_fast_math_library_keeps_the_process_ieee_subnormals(tmp_path):
    """GCC links crtfastmath.o into libraries linked with -ffast-math; its constructor would turn on
    flush-to-zero for the whole process. The fast-math build must link without it."""
    script = (
        "import sys, casadi as ca, codegen.c as cc\n"
        "x = ca.SX.sym('x', 2); y = ca.SX.sym('y')\n"
        "f = ca.Function('fm_probe', [x, y], [x * y])\n"
        f"cc.CompiledFunction(f, cache={str(tmp_path)!r}, fast_math=True)\n"
        "tiny = float.fromhex('0x0.0000000000001p-1022')\n"
        "sys.exit(0 if tiny * 1.0 > 0 and tiny / 2 == 0 and (tiny * 3.0) / 3.0 == tiny else 3)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False)
    assert out.returncode == 0, "loading the fast-math library switched the process to flush-to-zero\n" + out.stderr


def test_corrupt_cached_library_is_rebuilt(tmp_path):
    built = cc.CompiledFunction(_tiny_function("tiny_corrupt"), cache=tmp_path)
    path = built.library_path
    expected = built(np.array([1.0, 0.5]), 2.0)
    # replace the cached file by garbage (a new inode: this process keeps its loaded copy)
    garbage = tmp_path / "garbage"
    garbage.write_bytes(b"\x7fELF this is not a shared library" * 10)
    os.replace(garbage, path)
    again = cc.CompiledFunction(_tiny_function("tiny_corrupt"), cache=tmp_path)
    assert again.built and again.library_path == path
    assert np.array_equal(again(np.array([1.0, 0.5]), 2.0), expected)
    # a truncated copy is caught too
    data = path.read_bytes()
    truncated = tmp_path / "truncated"
    truncated.write_bytes(data[: len(data) // 2])
    os.replace(truncated, path)
    third = cc.CompiledFunction(_tiny_function("tiny_corrupt"), cache=tmp_path)
    assert third.built and len(path.read_bytes()) == len(data)
    assert np.array_equal(third(np.array([1.0, 0.5]), 2.0), expected)


def test_unwritable_cache_names_the_folder(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(cc.CacheError, match="not writable.*MPHUB_CACHE_DIR"):
        cc.CompiledFunction(_tiny_function("tiny_nocache"), cache=blocker / "cache")


def test_missing_compiler_is_named(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(cc.CompilerNotFoundError, match="/nonexistent/cc.*not found"):
        cc.CompiledFunction(_tiny_function("tiny_nocc"), cache=tmp_path)


def test_compiler_without_openmp_falls_back_to_one_thread(tmp_path, monkeypatch):
    wrapper = tmp_path / "cc-no-openmp"
    wrapper.write_text('#!/bin/sh\nfor a in "$@"; do [ "$a" = -fopenmp ] && '
                       '{ echo "error: unsupported option -fopenmp" >&2; exit 1; }; done\nexec cc "$@"\n')
    wrapper.chmod(0o755)
    monkeypatch.setenv("CC", str(wrapper))
    f = cc.CompiledFunction(_tiny_function("tiny_noomp"), cache=tmp_path)
    assert not f.options.openmp and "-fopenmp" not in f.options.flags()
    X, Y = np.array([[1.0, 2.0], [0.5, 0.25]]), np.array([[3.0, 1.0]])
    assert np.array_equal(f.batch(X, Y), np.array(_tiny_function().map(2)(X, Y)))


def test_compile_error_carries_the_compiler_message(tmp_path):
    with pytest.raises(cc.CompileError, match=r"(?s)compiling broken failed.*error.*undeclared_thing"):
        compile_cached("int broken(void) { return undeclared_thing; }\n", "broken", BuildOptions(), tmp_path)
    assert not list(tmp_path.glob("*.so")) and not list(tmp_path.glob("*.tmp"))


def test_cache_folder_follows_mphub_cache_dir_then_xdg(monkeypatch, tmp_path):
    from mphub_sym.c_build import cache_dir
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "explicit"))
    assert cache_dir() == tmp_path / "explicit"
    monkeypatch.delenv("MPHUB_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "mphub-sym"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "mphub-sym"


_TWO_PROCESS_SCRIPT = textwrap.dedent("""
    import json, sys, casadi as ca, numpy as np
    from codegen import c as cc
    x = ca.SX.sym("x", 2); y = ca.SX.sym("y")
    fn = ca.Function("tiny_race", [x, y], [ca.vertcat(ca.atan(x[0]) * y, x[1] - y)], ["x", "y"], ["z"])
    f = cc.CompiledFunction(fn, cache=sys.argv[1])
    print(json.dumps({"built": f.built, "path": str(f.library_path), "z": f(np.array([0.3, 2.0]), 1.5).tolist()}))
""")


def test_two_processes_compiling_at_once_leave_one_intact_library(tmp_path):
    procs = [subprocess.Popen([sys.executable, "-c", _TWO_PROCESS_SCRIPT, str(tmp_path)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert results[0]["path"] == results[1]["path"] and results[0]["z"] == results[1]["z"]
    assert results[0]["z"] == [np.arctan(0.3) * 1.5, 0.5]
    assert len(list(tmp_path.glob("*.so"))) == 1 and not list(tmp_path.glob("*.tmp"))
    # the survivor is intact: a third process finds it and does not rebuild
    third = subprocess.run([sys.executable, "-c", _TWO_PROCESS_SCRIPT, str(tmp_path)], capture_output=True,
                           text=True, timeout=120, check=True)
    assert json.loads(third.stdout.strip().splitlines()[-1])["built"] is False


# ---------------------------------------------------------------- the generated files from plain C

def _example_numbers(out: str) -> dict[str, float]:
    """The three numbers the generated car_step example prints."""
    return {"call": float(re.search(r"x_next\[0\] = (\S+)", out).group(1)),
            "rollout": float(re.search(r"rollout of 1000 steps: last x\[0\] = (\S+)", out).group(1)),
            "batch": float(re.search(r"batch of 8: x_next\[0\] of the last = (\S+)", out).group(1))}


def _vm_example_numbers(car) -> dict[str, float]:
    """The same numbers from the SX VM: one step and 1000 steps of the example's state and input."""
    x0, u = [0, 0, 0, 20, 0, 0], [0.05, 0.3, 0]
    first = float(np.array(ms.car_step()(x0, u, car.vector()))[0, 0])
    X = np.array(ms.car_step().mapaccum(1000)(x0, np.tile(np.array(u)[:, None], (1, 1000)), car.vector()))
    return {"call": first, "rollout": float(X[0, -1]), "batch": first}


def test_mphub_codegen_writes_files_that_build_and_run_from_plain_c(tmp_path):
    from mphub_sym.cli import main
    out_dir = tmp_path / "my project" / "c"           # a path with a space: the build script quotes it
    assert main(["codegen", "--out", str(out_dir), "--function", "car_step"]) == 0
    for name in ("mphub_car_step.c", "mphub_car_step.h", "mphub_car_step_example.c", "mphub_car_step_build.sh"):
        assert (out_dir / name).is_file()
    header = (out_dir / "mphub_car_step.h").read_text()
    for entry in ("mphub_car_step_call(", "mphub_car_step_rollout(", "mphub_car_step_batch(",
                  "mphub_car_step_set_threads("):
        assert entry in header
    script = out_dir / "mphub_car_step_build.sh"
    assert "-Werror" in script.read_text()
    subprocess.run(["sh", str(script)], cwd=tmp_path, check=True, capture_output=True)   # from another folder
    out = subprocess.run([str(out_dir / "mphub_car_step_example")], check=True, capture_output=True, text=True).stdout
    assert _example_numbers(out) == _vm_example_numbers(ms.seed_car())


def test_printed_build_line_runs_in_a_shell_for_a_folder_with_spaces(tmp_path, capsys):
    from mphub_sym.cli import main
    out_dir = tmp_path / "a b" / "it's c"
    assert main(["codegen", "--out", str(out_dir)]) == 0
    printed = capsys.readouterr().out
    build = re.search(r"^  build: (.+)$", printed, re.M).group(1)
    which = re.search(r"^    which runs: (.+)$", printed, re.M).group(1)
    subprocess.run(build, shell=True, cwd=tmp_path, check=True, capture_output=True)
    assert (out_dir / "mphub_car_step_example").is_file()
    (out_dir / "mphub_car_step_example").unlink()
    subprocess.run(which, shell=True, cwd=tmp_path, check=True, capture_output=True)
    assert (out_dir / "mphub_car_step_example").is_file()


_INDEX_MACRO = re.compile(r"^#define (MPHUB_\w+?)_(X|U|P|PB)_(\w+)\s+(\d+)\s+/\* \[([^\]]*)\]", re.M)


def _header_indices(header: str, prefix: str, vector: str) -> dict[str, tuple[int, str]]:
    return {m.group(3): (int(m.group(4)), m.group(5)) for m in _INDEX_MACRO.finditer(header)
            if m.group(1) == prefix and m.group(2) == vector}


@pytest.mark.parametrize("cls, function, vector", [(ms.CarParams, "car_step", "P"), (ms.CarParams, "coupled_step", "P"),
                                                   (ms.BridgeParams, "coupled_step", "PB")])
def test_header_names_every_parameter_index_where_the_field_sits_in_the_vector(cls, function, vector):
    """Reference: the dataclass itself. Changing field f of a parameter set changes exactly the entry
    at the header's index for f, and the unit is the field's own."""
    header = cc.generate(function).header
    found = _header_indices(header, f"MPHUB_{function.upper()}", vector)
    assert set(found) == {f.name for f in dataclasses.fields(cls)}
    base = ms.seed_car() if cls is ms.CarParams else ms.seed_bridge()
    for f in dataclasses.fields(cls):
        index, unit = found[f.name]
        value = getattr(base, f.name)
        other = 1e6 if value == np.inf else 0.05 if value == 0 else 0.9 * value   # in range, different
        changed = base.replace(**{f.name: other}).vector() != base.vector()
        assert np.flatnonzero(changed).tolist() == [index], f.name
        assert unit == f.metadata["unit"], f.name


def test_header_names_the_state_and_input_entries_with_units():
    found_x = _header_indices(cc.generate("car_step").header, "MPHUB_CAR_STEP", "X")
    found_u = _header_indices(cc.generate("car_step").header, "MPHUB_CAR_STEP", "U")
    assert found_x == {"X": (0, "m"), "Y": (1, "m"), "psi": (2, "rad"), "vx": (3, "m/s"), "vy": (4, "m/s"),
                       "r": (5, "rad/s")}
    assert found_u == {"delta": (0, "rad"), "thr": (1, "-"), "hb": (2, "-")}
    ocp_u = _header_indices(cc.generate("car_ocp_step").header, "MPHUB_CAR_OCP_STEP", "U")
    assert ocp_u == {"delta": (0, "rad"), "F_drive": (1, "N"), "F_brake": (2, "N")}


def test_example_sets_the_car_by_name_so_one_edited_line_changes_the_car(tmp_path):
    """Reference: the SX VM with the car m = 1500 kg, Cl = 2.0 (what the two edited lines say)."""
    src = cc.generate("car_step")
    paths = src.write(tmp_path)
    text = paths["example"].read_text()
    text, n_m = re.subn(r"(p\[MPHUB_CAR_STEP_P_m\] = )1300\.0;", r"\g<1>1500.0;", text)
    text, n_cl = re.subn(r"(p\[MPHUB_CAR_STEP_P_Cl\] = )1\.0;", r"\g<1>2.0;", text)
    assert n_m == 1 and n_cl == 1
    paths["example"].write_text(text)
    subprocess.run(["sh", str(paths["build"])], check=True, capture_output=True)
    out = subprocess.run([str(tmp_path / "mphub_car_step_example")], check=True, capture_output=True, text=True).stdout
    heavy = ms.seed_car().replace(m=1500.0, Cl=2.0)
    assert _example_numbers(out) == _vm_example_numbers(heavy)
    assert _example_numbers(out)["rollout"] != _vm_example_numbers(ms.seed_car())["rollout"]
