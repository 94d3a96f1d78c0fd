"""The NLP's derivatives assembled from one interval's (ocp.solver.assembly) against CasADi's own AD of
the whole NLP, and the compiled interval library against the SX Functions."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import ocp
from mphub_sym import seed_car, tum_racecar
from ocp.solver import assembly, compiled
from ocp.solver.problem import LapProblem
from ocp.solver.transcription import RadauCollocation

STEP_M = 40.0


def _nlp(car, compile: bool, **problem):
    pb = LapProblem(ocp.default_track(), car, **problem)
    method = RadauCollocation(step_m=STEP_M, compile=compile)
    nlp = method.build(pb)
    rng = np.random.default_rng(7)
    w0 = method.initial_guess(pb, nlp)
    w = w0 * (1 + 0.05 * rng.standard_normal(w0.size)) + 0.01 * rng.standard_normal(w0.size)
    lam_g = rng.standard_normal(nlp["lbg"].size)
    return nlp, w, lam_g


def _reference(nlp):
    """CasADi's AD through the map of the interval Function (what nlpsol would derive itself)."""
    x, p, f, g = (nlp["nlp"][k] for k in ("x", "p", "f", "g"))
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", g.shape[0])
    H = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])
    return ca.Function("ref", [x, p, lam_f, lam_g], [f, ca.gradient(f, x), g, ca.jacobian(g, x), H])


@pytest.mark.parametrize("car, problem", [(seed_car(), {}),
                                          (tum_racecar(), {}),
                                          (seed_car(), {"load_transfer": "fixed_point", "slip_limit": False})])
def test_assembled_derivatives_equal_ad_of_the_whole_nlp(car, problem):
    nlp, w, lam_g = _nlp(car, compile=False, **problem)
    d = nlp["derivatives"]
    f_ref, grad_ref, g_ref, J_ref, H_ref = _reference(nlp)(w, nlp["p"], 0.7, lam_g)
    f, grad = d["grad_f"](w, nlp["p"])
    g, J = d["jac_g"](w, nlp["p"])
    H = d["hess_lag"](w, nlp["p"], 0.7, lam_g)
    assert float(f) == pytest.approx(float(f_ref), rel=1e-14)
    scale = lambda M: max(1.0, float(ca.mmax(ca.fabs(M))))
    assert float(ca.mmax(ca.fabs(grad - grad_ref))) <= 1e-12 * scale(grad_ref)
    assert float(ca.mmax(ca.fabs(g - g_ref))) <= 1e-13 * scale(g_ref)
    assert float(ca.mmax(ca.fabs(ca.densify(J - J_ref)))) <= 1e-12 * scale(J_ref)
    assert float(ca.mmax(ca.fabs(ca.densify(H - H_ref)))) <= 1e-11 * scale(H_ref)
    # the patterns: no structural entry missing (the reference's zeros may be structural too)
    assert set(zip(*J_ref.sparsity().get_triplet())) <= set(zip(*J.sparsity().get_triplet()))
    assert set(zip(*H_ref.sparsity().get_triplet())) <= set(zip(*H.sparsity().get_triplet()))
    assert H.sparsity().is_triu()


def test_compiled_interval_library_matches_the_sx_functions(tmp_path, monkeypatch):
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path))
    ref, w, lam_g = _nlp(seed_car(), compile=False)
    got, _, _ = _nlp(seed_car(), compile=True)
    libs = sorted((tmp_path / "ocp").glob("lap_interval*.so"))
    assert [lib.name.split("-")[0] for lib in libs] == ["lap_interval", "lap_interval_hess"], \
        "two libraries for the interval functions (compiled in parallel), in the cache folder"
    for name, args in (("grad_f", (w, ref["p"])), ("jac_g", (w, ref["p"])),
                       ("hess_lag", (w, ref["p"], 0.3, lam_g))):
        for a, b in zip(ref["derivatives"][name].call(list(args)), got["derivatives"][name].call(list(args))):
            a, b = np.array(ca.densify(a)), np.array(ca.densify(b))
            assert np.max(np.abs(a - b)) <= 1e-13 * max(1.0, np.max(np.abs(a))), name
    # a grid of another size reuses the library: it depends on the model, not on the grid
    pb = LapProblem(ocp.default_track(), seed_car())
    RadauCollocation(step_m=2 * STEP_M, compile=True).build(pb)
    assert sorted((tmp_path / "ocp").glob("lap_interval*.so")) == libs


def test_one_compiled_library_serves_another_power_limit(tmp_path, monkeypatch):
    """P_max is an NLP parameter: a lower power limit reuses the library compiled for the first
    (same C source, no compile), and its lap equals the virtual machine's lap of that car, with
    the power limit binding at the new value."""
    from ocp.solver.checks import limit_report
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path))
    track = ocp.default_track()
    base, lower = tum_racecar(), tum_racecar().replace(P_max=150e3)
    method = RadauCollocation(step_m=STEP_M)
    src = [compiled.interval_sources(assembly.interval_functions(method._interval(LapProblem(track, c))[0]))
           for c in (base, lower)]
    assert src[0] == src[1], "no car value may be baked into the interval functions"
    stages = []
    fast = ocp.solve_lap(track, base, step_m=20.0, progress=lambda e: stages.append(e.get("stage", "")))
    assert any(s.startswith("compiled the interval functions") for s in stages)
    libs = sorted((tmp_path / "ocp").glob("lap_interval*.so"))
    assert len(libs) == 2
    stages.clear()
    slow = ocp.solve_lap(track, lower, step_m=20.0, progress=lambda e: stages.append(e.get("stage", "")))
    assert not any(s.startswith("compiled") for s in stages), "a new P_max compiled again"
    assert sorted((tmp_path / "ocp").glob("lap_interval*.so")) == libs
    ref = ocp.solve_lap(track, lower, step_m=20.0, compile=False)
    assert fast.success and slow.success and ref.success
    assert slow.lap_time_s == pytest.approx(ref.lap_time_s, rel=1e-8)
    assert slow.lap_time_s > fast.lap_time_s + 0.5
    assert limit_report(slow)["power"] == pytest.approx(1.0, abs=1e-6)


def test_interval_functions_refuse_mx():
    v, q = ca.MX.sym("v", 2), ca.MX.sym("q")
    with pytest.raises(TypeError, match="SX"):
        assembly.interval_functions(ca.Function("f", [v, q], [v[0], v, q]))


def test_interval_library_folder_is_under_the_compile_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path))
    assert compiled.library_folder() == tmp_path / "ocp"


def test_missing_compiler_is_named_and_points_to_the_virtual_machine(tmp_path, monkeypatch, capsys):
    from mphub_sym.cli import main as mphub_main
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    code = mphub_main(["lap", "--step", "20", "--no-plots", "--quiet", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert "no C compiler" in err and "no-such-cc" in err and "--no-compile" in err


def test_ipopt_runs_with_one_blas_thread_and_restores_the_setting():
    import ctypes
    import os
    path = os.path.join(os.path.dirname(ca.__file__), "libcasadi-tp-openblas.so.0")
    if not os.path.exists(path):
        pytest.skip("this CasADi wheel has no bundled OpenBLAS")
    lib = ctypes.CDLL(path)
    before = lib.openblas_get_num_threads()
    with compiled.single_blas_thread():
        assert lib.openblas_get_num_threads() == 1
    assert lib.openblas_get_num_threads() == before


def test_an_interval_that_uses_one_variable_twice_is_refused():
    pb = LapProblem(ocp.default_track(), seed_car())
    funs = assembly.interval_functions(RadauCollocation(step_m=STEP_M)._interval(pb)[0])
    nv = funs.value.size1_in(0)
    index = np.tile(np.arange(nv)[:, None], (1, 3))
    index[1, 2] = index[0, 2]
    with pytest.raises(ValueError, match="interval 2 refers to one NLP variable twice"):
        assembly.assemble(funs, index, nv, lambda par: ca.repmat(par, 1, 3), funs.value.size1_in(1))


def test_demo_without_a_compiler_solves_in_the_virtual_machine_and_says_so(tmp_path, monkeypatch, capsys):
    from mphub_sym.cli import demo
    monkeypatch.setenv("MPHUB_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    doc, result = demo.racing_line_for(ocp.default_track(), seed_car(), step_m=20.0)
    out = capsys.readouterr()
    assert "virtual machine instead" in out.out + out.err and "no-such-cc" in out.out + out.err
    assert result is not None and doc["schema"] == "mphub.racing_line/2"
