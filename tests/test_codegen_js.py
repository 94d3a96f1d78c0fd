"""Generated JavaScript (codegen.js) against the CasADi SX evaluation, run in node.

The emitted module runs its own closed-loop rollouts (each step fed with the previous JS state), so
round-off differences would grow if the translation were not faithful. Every comparison runs twice:
on this node as it is (whose bit identity with CasADi is recorded, not required) and with every
transcendental Math result one ulp off (``tests/ulp.py``), an engine that is not correctly rounded;
both must hold the tolerances of ``tests/ulp.py`` (in ulp of each component's magnitude).
"""
from __future__ import annotations

import json
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

import mphub_sym as ms
from codegen import js
from codegen.web.crosscheck import varied_inputs
from ulp import DIAGNOSTIC_ULP, ROLLOUT_ULP, SLOPPY_MATH_JS, STEP_ULP, assert_within_ulp

NODE = shutil.which("node")
N_STEPS = 5000
ENGINES = {"node": "", "node-math-1-ulp-off": SLOPPY_MATH_JS}


@pytest.fixture(params=sorted(ENGINES))
def engine(request):
    """The name of the JS engine a test runs on: this node, or this node with Math one ulp off."""
    return request.param


def _run_node(tmp_path, module_src: str, driver: str, data: dict, engine: str = "node"):
    assert NODE is not None, "these tests need node (v18 or later) on PATH"
    (tmp_path / "physics.mjs").write_text(module_src)
    (tmp_path / "data.json").write_text(json.dumps(data))
    (tmp_path / "driver.mjs").write_text(
        ENGINES[engine] + "import * as P from './physics.mjs';\nimport { readFileSync } from 'node:fs';\n"
        "const D = JSON.parse(readFileSync(new URL('./data.json', import.meta.url)));\n"
        "function fix(a) { return a.map(v => v === null ? NaN : v); }\n" + driver)
    res = subprocess.run([NODE, str(tmp_path / "driver.mjs")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def _car_reference(U, x0, pv):
    X = ms.car_rollout(U.shape[1])(x0, U, pv)
    return np.array(X)


ROLLOUT_DRIVER = """
const p = D.p.map(v => v === null ? Infinity : v);
let x = D.x0;
const X = [];
for (let k = 0; k < D.U.length; k++) { x = P.car_step(x, D.U[k], p).x_next; X.push(Array.from(x)); }
console.log(JSON.stringify(X));
"""


def test_generated_js_car_step_matches_casadi_over_5000_closed_loop_steps(tmp_path, engine, record_bit_identity):
    pv = ms.seed_car().vector()
    U = varied_inputs()
    x0 = np.zeros(6)
    ref = _car_reference(U, x0, pv)
    assert np.all(np.isfinite(ref))
    assert np.ptp(ref[3]) > 20.0, "the input sequence must reach speed"
    assert np.min(ref[3]) < -0.5, "the input sequence must also reverse"
    src = js.emit_module({"car_step": ms.car_step()})
    data = {"p": [None if not np.isfinite(v) else v for v in pv], "x0": x0.tolist(), "U": U.T.tolist()}
    X = np.array(_run_node(tmp_path, src, ROLLOUT_DRIVER, data, engine)).T
    assert_within_ulp(X, ref, ROLLOUT_ULP, f"{engine} vs CasADi car_step, {N_STEPS} closed-loop steps", axis=1)
    if engine == "node":
        record_bit_identity(f"node {_node_version()} car_step rollout, {N_STEPS} steps", X, ref, axis=1)


def _node_version() -> str:
    return subprocess.run([NODE, "--version"], capture_output=True, text=True).stdout.strip()


def test_generated_js_car_step_from_identical_states_is_casadis_to_step_ulp(tmp_path, engine):
    """One step from each state of a CasADi trajectory (no closed loop): the per-step bound."""
    pv = ms.seed_car().vector()
    U = varied_inputs()
    ref = _car_reference(U, np.zeros(6), pv)
    X0 = np.column_stack([np.zeros(6), ref[:, :-1]])
    driver = """
const p = D.p.map(v => v === null ? Infinity : v);
console.log(JSON.stringify(D.X0.map((x, k) => Array.from(P.car_step(x, D.U[k], p).x_next))));
"""
    data = {"p": [None if not np.isfinite(v) else v for v in pv], "X0": X0.T.tolist(), "U": U.T.tolist()}
    X = np.array(_run_node(tmp_path, js.emit_module({"car_step": ms.car_step()}), driver, data, engine)).T
    ref_step = np.array(ms.car_step().map(N_STEPS)(X0, U, pv))
    assert_within_ulp(X, ref_step, STEP_ULP, f"{engine} vs CasADi car_step, one step", axis=1)


def test_generated_js_on_grass_params_matches_casadi(tmp_path, engine):
    pv = ms.seed_car().replace(mu=0.55).vector()
    U = varied_inputs(1500, seed=3)
    x0 = np.array([10.0, -5.0, 0.3, 25.0, 0.0, 0.0])
    ref = _car_reference(U, x0, pv)
    src = js.emit_module({"car_step": ms.car_step()})
    data = {"p": [None if not np.isfinite(v) else v for v in pv], "x0": x0.tolist(), "U": U.T.tolist()}
    X = np.array(_run_node(tmp_path, src, ROLLOUT_DRIVER, data, engine)).T
    assert_within_ulp(X, ref, ROLLOUT_ULP, f"{engine} vs CasADi car_step on grass", axis=1)


def test_generated_js_coupled_car_bridge_step_matches_casadi_over_5000_steps(tmp_path, engine):
    """The car and the viaduct together; the car's position along the viaduct sweeps across
    all three spans and beyond, so the if_else (on span / off span) logic is exercised."""
    pv, pbv = ms.seed_car().vector(), ms.seed_bridge().vector()
    f = ms.coupled_step()
    U = varied_inputs()
    nz = f.size1_in(3)
    x = np.array([0.0, 0.0, 0.0, 30.0, 0.0, 0.0])
    z = np.zeros(nz)
    ref_x, ref_z = [], []
    for k in range(N_STEPS):
        s_k = -20.0 + 150.0 * ((k % 2500) / 2500.0)    # sweep, then restart before the viaduct
        xn, _, zn = f(x, U[:, k], s_k, z, pv, pbv)
        x, z = np.array(xn).ravel(), np.array(zn).ravel()
        ref_x.append(x)
        ref_z.append(z)
    driver = """
const p = D.p.map(v => v === null ? Infinity : v), pb = D.pb;
let x = D.x0, z = new Float64Array(D.nz);
const X = [], Z = [];
for (let k = 0; k < D.U.length; k++) {
  const s = -20.0 + 150.0 * ((k % 2500) / 2500.0);
  const o = P.coupled_step(x, D.U[k], s, z, p, pb);
  x = o.x_next; z = o.z_next; X.push(Array.from(x)); Z.push(Array.from(z));
}
console.log(JSON.stringify({X, Z}));
"""
    data = {"p": [None if not np.isfinite(v) else v for v in pv], "pb": pbv.tolist(),
            "x0": [0.0, 0.0, 0.0, 30.0, 0.0, 0.0], "nz": nz, "U": U.T.tolist()}
    out = _run_node(tmp_path, js.emit_module({"coupled_step": f}), driver, data, engine)
    ref_z = np.array(ref_z)
    assert np.max(np.abs(ref_z)) > 1e-5, "the viaduct must be deflected"
    assert_within_ulp(out["X"], ref_x, ROLLOUT_ULP, f"{engine} vs CasADi coupled_step, car states")
    # modal coordinates are tiny (mm) and many are zero at times: one magnitude for all of them
    assert_within_ulp(out["Z"], ref_z, ROLLOUT_ULP, f"{engine} vs CasADi coupled_step, modal states", axis=None)


def test_generated_js_diagnostics_bridge_step_and_response_match_casadi(tmp_path, engine):
    """Each output on its own magnitude over the 300 samples: the states' functions to
    ``STEP_ULP``, the diagnostics to ``DIAGNOSTIC_ULP`` (the friction-ellipse headroom near the
    ellipse's edge and the load-transfer residual, a difference of nearly equal terms, amplify an
    ulp of their inputs)."""
    pv, pbv = ms.seed_car().vector(), ms.seed_bridge().vector()
    rng = np.random.default_rng(7)
    n = 300
    Xs = np.column_stack([rng.uniform(-100, 100, n), rng.uniform(-100, 100, n), rng.uniform(-4, 4, n),
                          rng.uniform(-5, 70, n), rng.uniform(-5, 5, n), rng.uniform(-2, 2, n)])
    Xs[:20, 3:] = 0.0                                   # standstill
    Us = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-1, 1, n), rng.uniform(0, 1, n)])
    Us[20:40, 2] = 1.0                                  # full handbrake
    diag = ms.car_diagnostics()
    bstep, bresp = ms.bridge_step(), ms.bridge_response()
    nz = bstep.size1_in(0)
    Zs = rng.normal(0, 1e-3, (n, nz))
    S = rng.uniform(-10, 130, n)
    ref_d = [[np.array(o).ravel(order="F").tolist() for o in diag(Xs[i], Us[i], pv)] for i in range(n)]
    ref_b = [np.array(bstep(Zs[i], S[i], 40.0, 14000.0, pbv)).ravel().tolist() for i in range(n)]
    ref_r = [[np.array(o).ravel(order="F").tolist() for o in bresp(Zs[i], pbv)] for i in range(n)]
    driver = """
const p = D.p.map(v => v === null ? Infinity : v);
const names = P.signatures.car_diagnostics.outputs.map(o => o.name);
const rnames = P.signatures.bridge_response.outputs.map(o => o.name);
const d = [], b = [], r = [];
for (let i = 0; i < D.X.length; i++) {
  const o = P.car_diagnostics(D.X[i], D.U[i], p); d.push(names.map(k => Array.from(o[k])));
  b.push(Array.from(P.bridge_step(D.Z[i], D.S[i], 40.0, 14000.0, D.pb).z_next));
  const q = P.bridge_response(D.Z[i], D.pb); r.push(rnames.map(k => Array.from(q[k])));
}
console.log(JSON.stringify({d, b, r}));
"""
    data = {"p": [None if not np.isfinite(v) else v for v in pv], "pb": pbv.tolist(), "X": Xs.tolist(),
            "U": Us.tolist(), "Z": Zs.tolist(), "S": S.tolist()}
    out = _run_node(tmp_path, js.emit_module([diag, bstep, bresp]), driver, data, engine)
    for j in range(diag.n_out()):
        assert_within_ulp([d[j] for d in out["d"]], [d[j] for d in ref_d], DIAGNOSTIC_ULP,
                          f"{engine} vs CasADi car_diagnostics {diag.name_out(j)}")
    assert_within_ulp(out["b"], ref_b, STEP_ULP, f"{engine} vs CasADi bridge_step", axis=None)
    for j in range(bresp.n_out()):
        assert_within_ulp([r[j] for r in out["r"]], [r[j] for r in ref_r], STEP_ULP,
                          f"{engine} vs CasADi bridge_response {bresp.name_out(j)}", axis=None)


def test_fmax_fmin_keep_c_nan_semantics_and_constants_round_trip(tmp_path):
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    consts = [0.1, 1e-300, np.pi, 2.0 ** -1074, 1.0 / 3.0, -0.0, 6.02214076e23]
    f = ca.Function("f", [x, y], [ca.vertcat(ca.fmax(x, y), ca.fmin(x, y), ca.atan2(y, x),
                                             ca.if_else(x > y, x, y), ca.sign(x),
                                             *[x * 0 + c for c in consts])], ["x", "y"], ["o"])
    cases = [(1.0, 2.0), (np.nan, 2.0), (3.0, np.nan), (0.0, 0.0), (-1.0, 0.5), (2.0, -7.0)]
    driver = """
const out = D.cases.map(c => Array.from(P.f(fix([c[0]])[0], fix([c[1]])[0]).o).map(v => Number.isNaN(v) ? 'nan' : v));
console.log(JSON.stringify(out));
"""
    data = {"cases": [[None if np.isnan(a) else a, None if np.isnan(b) else b] for a, b in cases]}
    out = _run_node(tmp_path, js.emit_module([f]), driver, data)
    for (a, b), got in zip(cases, out):
        ref = np.array(f(a, b)).ravel()
        for i, (g, r) in enumerate(zip(got, ref)):
            if np.isnan(r):
                assert g == "nan"
            elif i == 2:                      # atan2: Math.atan2 need not be correctly rounded
                assert_within_ulp([g], [r], STEP_ULP, f"atan2({b}, {a})")
            else:
                assert g == r, (a, b, g, r)   # exact IEEE operations and constants: bit-exact
    assert "Math.max" not in js.emit_function(f)


def test_unknown_opcode_raises_and_mx_function_is_rejected():
    x = ca.SX.sym("x")
    with pytest.raises(js.UnknownOpcodeError, match="OP_ERF"):
        js.emit_function(ca.Function("g", [x], [ca.erf(x)]))
    xm = ca.MX.sym("x")
    with pytest.raises(ValueError, match="only SX Functions"):
        js.emit_function(ca.Function("h", [xm], [ca.sin(xm)]))
    with pytest.raises(ValueError, match="style"):
        js.emit_module([ca.Function("k", [x], [x])], style="umd")


def test_classic_and_module_variants_share_the_generated_body():
    fs = {"car_step": ms.car_step()}
    esm, classic = js.emit_module(fs, "esm"), js.emit_module(fs, "classic", global_name="mphubPhysics")
    body = js.emit_function(ms.car_step())
    assert body in esm
    assert "\n".join("  " + ln if ln else "" for ln in body.splitlines()) in classic
    assert "globalThis.mphubPhysics" in classic and "export" not in classic
