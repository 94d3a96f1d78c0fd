"""Mutation check of the physics: each relation perturbed by a few percent or a sign must make the
default suite fail.

Not a test module (pytest does not collect it: its name does not start with ``test_``); run it
before stopping work on the physics::

    PYTHONPATH=$PWD python3 tests/mutants.py            # every mutant, a Markdown table at the end
    PYTHONPATH=$PWD python3 tests/mutants.py --list     # the mutants and the tests each one runs
    PYTHONPATH=$PWD python3 tests/mutants.py --only yaw # mutants whose name contains "yaw"

Each mutant is one textual change of one source file, applied to a fresh copy of the source tree
(the files git tracks plus untracked ones not ignored; never the working tree), after which the
default suite's test files relevant to that relation run in the copy (``PYTHONPATH`` set to it, a
private compile cache). A mutant is *killed* when a test fails; the script names the failing tests.
A change whose text is not found exactly once is an error (the source moved on: update the mutant).
The unmutated copy is run first and must pass, or the run stops.

The test files are the independent ones: ``test_bench.py`` (whose numpy model is a copy of the
relations) and the code-generation tests (which compare generated code with the same, mutated,
model) are deliberately left out.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CAR_TESTS = ("tests/test_references.py", "tests/test_car.py", "tests/test_params.py")
BRIDGE_TESTS = ("tests/test_references.py", "tests/test_bridge.py")
VERIFY_TESTS = CAR_TESTS + ("tests/test_bridge.py",)
OCP_TESTS = ("tests/test_ocp_references.py", "tests/test_ocp.py")
ONE_CAR_TESTS = ("tests/test_one_car.py",)


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


MUTANTS = [
    # ---- tyre
    Mutant("Magic Formula: Ba - E(...) -> Ba + E(...)", "mphub_sym/tyre.py",
           "ca.atan(Ba - E * (Ba - ca.atan(Ba)))", "ca.atan(Ba + E * (Ba - ca.atan(Ba)))", CAR_TESTS),
    Mutant("Magic Formula: E -> 0.9 E", "mphub_sym/tyre.py",
           "ca.atan(Ba - E * (Ba - ca.atan(Ba)))", "ca.atan(Ba - 0.9 * E * (Ba - ca.atan(Ba)))", CAR_TESTS),
    Mutant("Magic Formula: C -> 1.02 C", "mphub_sym/tyre.py",
           "return ca.sin(C * ca.atan(", "return ca.sin(1.02 * C * ca.atan(", CAR_TESTS),
    Mutant("Magic Formula: B -> 1.02 B", "mphub_sym/tyre.py", "Ba = B * alpha", "Ba = 1.02 * B * alpha", CAR_TESTS),
    Mutant("load sensitivity: k_load slope x 1.1", "mphub_sym/tyre.py",
           "(mu * k_load / Fz0) * Fz)", "(mu * 1.1 * k_load / Fz0) * Fz)", CAR_TESTS),
    Mutant("peak slip angle: tan(pi/(2C)) -> tan(pi/(2.04C))", "mphub_sym/tyre.py",
           "ca.tan(ca.pi / (2 * C))", "ca.tan(ca.pi / (2.04 * C))",
           CAR_TESTS + OCP_TESTS[:1]),
    Mutant("demo friction-ellipse headroom: 1 - s^2 -> 1 - 0.9 s^2", "mphub_sym/tyre.py",
           "return ca.sqrt(ca.fmax(0, 1 - utilisation * utilisation))",
           "return ca.sqrt(ca.fmax(0, 1 - 0.9 * utilisation * utilisation))", CAR_TESTS),
    Mutant("ellipse radius: (1 - s) -> (1 - 0.9 s)", "mphub_sym/tyre.py",
           "peak + (1 - load_sensitivity) *", "peak + (1 - 0.9 * load_sensitivity) *", CAR_TESTS + OCP_TESTS),
    # ---- aero
    Mutant("downforce x 1.03", "mphub_sym/aero.py", "* Cl * (vx * vx + vy * vy)", "* 1.03 * Cl * (vx * vx + vy * vy)",
           VERIFY_TESTS),
    Mutant("drag x 1.03", "mphub_sym/aero.py", "* Cd * vx * ca.fabs(vx)", "* 1.03 * Cd * vx * ca.fabs(vx)", VERIFY_TESTS),
    Mutant("drag sign in reverse: vx |vx| -> vx^2", "mphub_sym/aero.py", "* Cd * vx * ca.fabs(vx)", "* Cd * vx * vx",
           VERIFY_TESTS),
    Mutant("aero balance x 1.05", "mphub_sym/aero.py",
           "return balance * F_down, (1 - balance) * F_down", "return 1.05 * balance * F_down, (1 - 1.05 * balance) * F_down",
           VERIFY_TESTS),
    # ---- car: kinematics, loads, actuator layers, body
    Mutant("front-left forward speed sign: vx - t/2 r -> vx + t/2 r", "mphub_sym/car.py",
           "fl = ca.fmax(vx - 0.5 * p.track_f * r, p.vx_min_slip)", "fl = ca.fmax(vx + 0.5 * p.track_f * r, p.vx_min_slip)",
           VERIFY_TESTS),
    Mutant("rear slip: vy - b r -> vy - 1.05 b r", "mphub_sym/car.py", "vr = vy - p.b * r", "vr = vy - 1.05 * p.b * r",
           VERIFY_TESTS),
    Mutant("static axle loads: a and b swapped", "mphub_sym/car.py",
           "return p.m * p.g * p.b / L, p.m * p.g * p.a / L", "return p.m * p.g * p.a / L, p.m * p.g * p.b / L",
           VERIFY_TESTS),
    Mutant("longitudinal load transfer x 1.05", "mphub_sym/car.py",
           "dlong = ax * (p.m * p.h / L)", "dlong = ax * (1.05 * p.m * p.h / L)", VERIFY_TESTS),
    Mutant("front lateral load transfer x 1.05", "mphub_sym/car.py",
           "return (ay * (p.tllt_f * p.m * p.h / p.track_f),", "return (ay * (1.05 * p.tllt_f * p.m * p.h / p.track_f),",
           VERIFY_TESTS),
    Mutant("rear lateral load transfer over the front track", "mphub_sym/car.py",
           "ay * ((1 - p.tllt_f) * p.m * p.h / p.track_r))", "ay * ((1 - p.tllt_f) * p.m * p.h / p.track_f))",
           VERIFY_TESTS),
    Mutant("handbrake lateral loss x 0.9", "mphub_sym/powertrain.py",
           "lat_keep = 1 - p.hb_lat_loss * hb", "lat_keep = 1 - 0.9 * p.hb_lat_loss * hb", VERIFY_TESTS),
    Mutant("handbrake lock force ignores the direction of travel", "mphub_sym/powertrain.py",
           "- ca.sign(vx) * hb * R[i] for i in (2, 3)]", "- hb * R[i] for i in (2, 3)]", VERIFY_TESTS),
    Mutant("pedal: (1 - hb) P -> P", "mphub_sym/powertrain.py",
           "[(1 - hb) * P[i] -", "[P[i] -", VERIFY_TESTS),
    Mutant("rolling resistance sign", "mphub_sym/powertrain.py", "return p.c_roll * Fz * ca.fmin(",
           "return -p.c_roll * Fz * ca.fmin(", CAR_TESTS + OCP_TESTS[:1]),
    Mutant("a split's front share on one wheel", "mphub_sym/powertrain.py",
           "return [0.5 * front_share, 0.5 * front_share,", "return [front_share, 0,", CAR_TESTS + OCP_TESTS[:1]),
    Mutant("drive split ignored (the front share always the brake split's)", "mphub_sym/powertrain.py",
           "return 0.5 * ((d + b) + (d - b) * ca.tanh(F_net / SPLIT_BLEND_N))", "return b",
           CAR_TESTS + OCP_TESTS[:1]),
    Mutant("split blend x 10 wider", "mphub_sym/powertrain.py",
           "(d - b) * ca.tanh(F_net / SPLIT_BLEND_N))", "(d - b) * ca.tanh(F_net / (10 * SPLIT_BLEND_N)))",
           CAR_TESTS + OCP_TESTS[:1]),
    Mutant("power limit x 1.1", "mphub_sym/powertrain.py",
           "return ca.fmin(p.P_max, UNLIMITED_W) / ca.fmax", "return 1.1 * ca.fmin(p.P_max, UNLIMITED_W) / ca.fmax",
           ONE_CAR_TESTS + OCP_TESTS[:1]),
    Mutant("rev limiter removed", "mphub_sym/powertrain.py",
           "return ca.if_else(vx <= p.v_max, force, 0)", "return force", ONE_CAR_TESTS),
    Mutant("friction limit of the resultant removed", "mphub_sym/powertrain.py",
           "scale = ca.if_else(F2 > R * R, R / ca.sqrt(F2), 1)", "scale = 1", CAR_TESTS + ONE_CAR_TESTS),
    Mutant("wheel loads: a wheel may carry more than its axle", "mphub_sym/car.py",
           "return ca.fmin(ca.fmax(load, 0), axle)", "return ca.fmax(load, 0)", CAR_TESTS + ONE_CAR_TESTS),
    Mutant("yaw moment: steer-track term dropped", "mphub_sym/car.py",
           "+ p.steer_track_yaw * steer_track_yaw_moment(Fy, delta, p))", "+ 0 * steer_track_yaw_moment(Fy, delta, p))",
           CAR_TESTS + ONE_CAR_TESTS + OCP_TESTS[:1]),
    Mutant("wheel-lift rows deleted", "ocp/solver/transcription.py",
           'add(out["lift"][i], LIFT_MARGIN, np.inf, f"wheel lift {wname} (point {j})")', "pass", ONE_CAR_TESTS),
    Mutant("body ax: - Fy_front sin d -> +", "mphub_sym/car.py",
           "ax = (fxf * c + fxr - fyf * s - F_drag) * inv_m", "ax = (fxf * c + fxr + fyf * s - F_drag) * inv_m", VERIFY_TESTS),
    Mutant("body ay: Fx_front sin d dropped", "mphub_sym/car.py",
           "ay = (fxf * s + fyf * c + fyr) * inv_m", "ay = (fyf * c + fyr) * inv_m", CAR_TESTS + OCP_TESTS[:1]),
    Mutant("yaw moment: track terms deleted", "mphub_sym/car.py",
           "+ 0.5 * p.track_f * (Fx[1] - Fx[0]) * c + 0.5 * p.track_r * (Fx[3] - Fx[2])\n",
           "\n", VERIFY_TESTS),
    Mutant("yaw moment: b -> 1.03 b", "mphub_sym/car.py", "- p.b * fyr\n", "- 1.03 * p.b * fyr\n", VERIFY_TESTS),
    Mutant("yaw moment: Fx_front sin d dropped", "mphub_sym/car.py",
           "return (p.a * (fyf * c + fxf * s)", "return (p.a * (fyf * c)", CAR_TESTS + OCP_TESTS[:1]),
    Mutant("Newton-Euler: vx' = ax + vy r -> ax - vy r", "mphub_sym/car.py", "ax + vy * r, ay - vx * r",
           "ax - vy * r, ay - vx * r", VERIFY_TESTS),
    Mutant("load-transfer residual: ax - ax_lt -> ax - 1.05 ax_lt", "mphub_sym/car.py",
           "lt_residual_ax=ax - ax_lt", "lt_residual_ax=ax - 1.05 * ax_lt", VERIFY_TESTS + OCP_TESTS[:1]),
    # ---- integrator
    Mutant("RK4 weights (1, 2, 2, 1) -> (1, 2.1, 1.9, 1)", "mphub_sym/integrate.py",
           "k1 + 2 * k2 + 2 * k3 + k4", "k1 + 2.1 * k2 + 1.9 * k3 + k4", VERIFY_TESTS),
    Mutant("RK4 second stage at t instead of t + dt/2", "mphub_sym/integrate.py",
           "k2 = f(t + dt / 2, x + dt / 2 * k1)", "k2 = f(t, x + dt / 2 * k1)", BRIDGE_TESTS),
    # ---- bridge
    Mutant("bridge modal force x 1.03", "mphub_sym/bridge.py",
           "ca.if_else(on_span, P * mode_shape(n, a, pb), 0)", "ca.if_else(on_span, 1.03 * P * mode_shape(n, a, pb), 0)",
           BRIDGE_TESTS),
    Mutant("bridge modal frequency x 1.02", "mphub_sym/bridge.py",
           "return mode_wavenumber(n, pb) ** 2 * ca.sqrt(pb.EI / pb.mbar)",
           "return 1.02 * mode_wavenumber(n, pb) ** 2 * ca.sqrt(pb.EI / pb.mbar)", BRIDGE_TESTS),
    Mutant("bridge damping: 2 zeta -> 2.2 zeta", "mphub_sym/bridge.py",
           "- 2 * pb.zeta * w * qd[k]", "- 2.2 * pb.zeta * w * qd[k]", BRIDGE_TESTS),
    Mutant("bridge modal mass x 1.04", "mphub_sym/bridge.py",
           "return 0.5 * pb.mbar * pb.L", "return 0.52 * pb.mbar * pb.L", BRIDGE_TESTS),
    Mutant("bridge bending moment x 1.02", "mphub_sym/bridge.py",
           "return pb.EI * sum(q[k]", "return 1.02 * pb.EI * sum(q[k]", BRIDGE_TESTS),
    Mutant("car on the bridge: downforce left out of the load", "mphub_sym/registry.py",
           "return p.m * p.g + car_downforce(x[3], x[4], p)", "return p.m * p.g", BRIDGE_TESTS),
    # ---- parameters
    Mutant("CarParams: v_min < v_max check disabled", "mphub_sym/params.py",
           "if self.v_min >= self.v_max:", "if False:", CAR_TESTS),
    Mutant("CarParams.check_vectors: v_min < v_max check disabled", "mphub_sym/params.py",
           'return np.flatnonzero(P[names.index("v_min")] >= P[names.index("v_max")]).tolist()', "return []",
           CAR_TESTS),
    # ---- lap-time problem (ocp/solver/problem.py, ocp/solver/transcription.py)
    Mutant("OCP dn/ds: side-slip term x 0.9", "ocp/solver/problem.py",
           "sf * (vx * ca.sin(xi) + vy * ca.cos(xi))", "sf * (vx * ca.sin(xi) + 0.9 * vy * ca.cos(xi))", OCP_TESTS),
    Mutant("OCP dxi/ds: kappa -> 0.9 kappa", "ocp/solver/problem.py", "sf * r - kappa)", "sf * r - 0.9 * kappa)", OCP_TESTS),
    Mutant("time_per_distance: beta -> 0.9 beta", "ocp/solver/problem.py",
           "beta = ca.atan2(vy, vx)", "beta = 0.9 * ca.atan2(vy, vx)", OCP_TESTS),
    Mutant("time_per_distance: (1 - n kappa) -> (1 - 0.9 n kappa)", "ocp/solver/problem.py",
           "return (1 - n * kappa) / (v * ca.fmax(ca.cos(xi + beta), COS_FLOOR))",
           "return (1 - 0.9 * n * kappa) / (v * ca.fmax(ca.cos(xi + beta), COS_FLOOR))",
           OCP_TESTS),
    Mutant("time_per_distance: speed |v| -> vx", "ocp/solver/problem.py",
           "v = ca.sqrt(vx * vx + vy * vy)", "v = vx", OCP_TESTS),
    Mutant("lap-time friction ellipse: headroom u -> 1.1 u", "mphub_sym/tyre.py",
           "return ca.sqrt(1 + eps) * u / ca.sqrt(u + eps)", "return ca.sqrt(1 + eps) * 1.1 * u / ca.sqrt(u + eps)",
           OCP_TESTS),
    Mutant("friction ellipse: fx = Fx / D -> Fx / (1.05 D)", "ocp/solver/problem.py", "fx = Fx / D", "fx = Fx / (1.05 * D)",
           OCP_TESTS),
    Mutant("friction ellipse: braking side deleted", "ocp/solver/transcription.py",
           'add(out["fx"][i] + out["headroom"][i], 0.0, np.inf, f"friction ellipse {wname} brake (point {j})")',
           "pass", OCP_TESTS),
    Mutant("power constraint x 0.9", "ocp/solver/transcription.py",
           'add(out["power"], -np.inf, 1.0, f"power (point {j})")',
           'add(0.9 * out["power"], -np.inf, 1.0, f"power (point {j})")', OCP_TESTS),
    Mutant("power constraint deleted", "ocp/solver/transcription.py",
           "if structure.power_limit:", "if False:", OCP_TESTS),
    Mutant("peak slip limit x 1.05", "ocp/solver/transcription.py",
           'add(out["alpha"][i] / alpha_peak[0 if i < 2 else 1], -1.0, 1.0,',
           'add(out["alpha"][i] / (1.05 * alpha_peak[0 if i < 2 else 1]), -1.0, 1.0,', OCP_TESTS),
]


def source_files() -> list[str]:
    """The files of the source tree: tracked by git, or untracked and not ignored."""
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True,
                         text=True, check=True)
    return [f for f in out.stdout.splitlines() if (REPO / f).is_file()]


def copy_tree(dest: Path, files: list[str]) -> None:
    for rel in files:
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, target)


def apply(mutant: Mutant, tree: Path) -> None:
    path = tree / mutant.path
    text = path.read_text()
    count = text.count(mutant.old)
    if count != 1:
        raise SystemExit(f"mutant {mutant.name!r}: its text occurs {count} times in {mutant.path} (expected once): "
                         f"update the mutant to the current source")
    path.write_text(text.replace(mutant.old, mutant.new))


def run_tests(tree: Path, tests, cache: Path) -> tuple[int, list[str], float]:
    """Run pytest on ``tests`` in ``tree``; returns the exit status, the failing tests, seconds."""
    env = dict(os.environ, PYTHONPATH=str(tree), MPHUB_CACHE_DIR=str(cache), MPLBACKEND="Agg",
               PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests], cwd=tree, env=env,
                         capture_output=True, text=True, check=False)
    failed = [m.group(1) for m in re.finditer(r"^(?:FAILED|ERROR) (\S+)", out.stdout, re.M)]
    return out.returncode, failed, time.perf_counter() - t0


def check_copy_is_imported(tree: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", "import mphub_sym, ocp, codegen; "
                          "print(mphub_sym.__file__, ocp.__file__, codegen.__file__)"],
                         cwd=tree, env=env, capture_output=True, text=True, check=True)
    paths = out.stdout.split()
    if not all(Path(p).resolve().is_relative_to(tree.resolve()) for p in paths):
        raise SystemExit(f"the copy's packages are not the ones imported: {paths}")


def short(name: str) -> str:
    return name.replace("tests/", "").split("[")[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append", default=[], help="run mutants whose name contains this text")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or any(s.lower() in m.name.lower() for s in args.only)]
    if args.list:
        for m in chosen:
            count = (REPO / m.path).read_text().count(m.old)
            print(f"{m.name}  [{m.path}{'' if count == 1 else f', TEXT FOUND {count} TIMES'}]  -> "
                  f"{' '.join(short(t) for t in m.tests)}")
        return 0
    files = source_files()
    results = []
    with tempfile.TemporaryDirectory(prefix="mphub-mutants-") as tmp:
        tmp = Path(tmp)
        cache = tmp / "cache"
        baseline = tmp / "baseline"
        copy_tree(baseline, files)
        check_copy_is_imported(baseline)
        union = sorted({t for m in chosen for t in m.tests})
        code, failed, secs = run_tests(baseline, union, cache)
        print(f"unmutated copy: exit {code} in {secs:.0f} s ({' '.join(short(t) for t in union)})", flush=True)
        if code != 0:
            print("the unmutated tree fails: " + ", ".join(failed), file=sys.stderr)
            return 2
        shutil.rmtree(baseline)
        for i, m in enumerate(chosen, 1):
            tree = tmp / f"mutant{i}"
            copy_tree(tree, files)
            apply(m, tree)
            code, failed, secs = run_tests(tree, m.tests, cache)
            outcome = "killed" if failed else ("survived" if code == 0 else f"error (exit {code})")
            results.append((m, outcome, failed))
            print(f"[{i}/{len(chosen)}] {outcome:9s} {secs:5.0f} s  {m.name}: "
                  f"{', '.join(short(f) for f in failed[:3])}{' ...' if len(failed) > 3 else ''}", flush=True)
            shutil.rmtree(tree)
    print("\n| mutant | file | outcome | failing tests: how many per file, and the first |\n|---|---|---|---|")
    for m, outcome, failed in results:
        per_file = {}
        for f in failed:
            per_file.setdefault(short(f).split("::")[0], []).append(f)
        counts = ", ".join(f"{name} {len(tests)}" for name, tests in per_file.items())
        first = f"; `{short(failed[0]).split('::')[1]}`" if failed else ""
        print(f"| {m.name.replace('|', chr(92) + '|')} | `{m.path}` | {outcome} | {counts}{first} |")
    survived = [m.name for m, outcome, _ in results if outcome != "killed"]
    print(f"\n{len(results) - len(survived)} of {len(results)} mutants killed" +
          (f"; not killed: {'; '.join(survived)}" if survived else ""))
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
