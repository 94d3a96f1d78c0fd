"""The cost of a 4 ms step of the car inside its FMU, called from FMPy, against the compiled rollout
(the same generated step with the loop in C), measured in one run.

    python3 benchmarks/bench_fmu.py [--steps 25000] [--repeats 9] [--json]

Rows (medians over the repeats, taken in turns, per 4 ms car step, on the same demanding input programme as
``mphub bench``: steering, throttle, braking to a standstill, a handbrake turn, reversing):

* ``c_rollout``: ``codegen.c.Stepper.rollout``, the N-step loop in C (the baseline of the rows
  that follow the programme); ``c_rollout_held``: the same with the first input held throughout
  (the baseline of the rows that hold it: the step's cost depends a little on its inputs);
* ``fmu_inside``: one ``fmi2DoStep`` over the whole run with the inputs held (the FMU's own cost
  per internal step: the glue's checks and copies around the same generated step);
* ``fmpy_dostep``: ``FMU2Slave.doStep(t, 0.004)`` once per step from Python, inputs held;
* ``fmpy_cosim``: what a co-simulation master does each step: ``setReal`` of the three inputs,
  ``doStep`` of 4 ms, ``getReal`` of the six states;
* ``fmpy_simulate``: ``fmpy.simulate_fmu`` with a 4 ms output interval and the inputs as a table
  (FMPy's own loop: input interpolation, recording).

Each row gives ``ns_per_step``, ``ratio_to_rollout`` (how many times its baseline rollout's time)
and ``max_abs_vs_rollout`` where the row's states are compared (0: the FMU's trajectory has the
rollout's bits).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DT = 0.004
STATES = ("X", "Y", "psi", "vx", "vy", "r")


def _times(runs: dict, repeats: int) -> dict[str, list[float]]:
    """Wall times of each run, ``repeats`` rounds taking every run in turn (so that a change in the
    machine's load hits all paths alike)."""
    times = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            t0 = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - t0)
    return times


class _Slave:
    """An FMPy FMU2Slave of the extracted FMU, initialised at x0."""

    def __init__(self, unzipdir: str, md) -> None:
        from fmpy.fmi2 import FMU2Slave
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.state = self.fmu.getFMUstate()     # rewound before each repeat

    def rewind(self) -> None:
        self.fmu.setFMUstate(self.state)

    def close(self) -> None:
        self.fmu.freeFMUstate(self.state)
        self.fmu.terminate()
        self.fmu.freeInstance()


def measure(n_steps: int = 25_000, repeats: int = 9, fmu_path: str | None = None) -> list[dict]:
    """The rows above, measured in this process."""
    import fmpy

    from codegen.bench import demanding_inputs
    from codegen.c import Stepper
    from codegen.fmu import build_fmu

    x0, U = demanding_inputs(n_steps)
    with tempfile.TemporaryDirectory(prefix="mphub-bench-fmu-") as tmp:
        path = fmu_path or str(Path(tmp) / "car.fmu")
        if fmu_path is None:
            build_fmu(path)
        md = fmpy.read_model_description(path)
        unzipdir = fmpy.extract(path, str(Path(tmp) / "unzipped"))

        stepper = Stepper()
        ref = stepper.rollout(x0, U)
        held = np.tile(U[0], (n_steps, 1))
        rows = [("c_rollout", lambda: stepper.rollout(x0, U), None, None),
                ("c_rollout_held", lambda: stepper.rollout(x0, held), None, None)]

        slave = _Slave(unzipdir, md)
        u_vr = [slave.vr[n] for n in ("delta", "thr", "hb")]
        x_vr = [slave.vr[n] for n in STATES]
        ref_held = stepper.rollout(x0, held)

        def inside():
            slave.rewind()
            slave.fmu.setReal(u_vr, list(U[0]))
            slave.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=n_steps * DT)
            return np.array([slave.fmu.getReal(x_vr)])

        def dostep():
            slave.rewind()
            slave.fmu.setReal(u_vr, list(U[0]))
            do = slave.fmu.doStep
            for k in range(n_steps):
                do(currentCommunicationPoint=k * DT, communicationStepSize=DT)
            return np.array([slave.fmu.getReal(x_vr)])

        def cosim():
            slave.rewind()
            out = np.empty((n_steps, 6))
            set_real, do, get_real = slave.fmu.setReal, slave.fmu.doStep, slave.fmu.getReal
            for k in range(n_steps):
                set_real(u_vr, U[k].tolist())
                do(currentCommunicationPoint=k * DT, communicationStepSize=DT)
                out[k] = get_real(x_vr)
            return out

        table = np.array([(k * DT, *U[k]) for k in range(n_steps)] + [(n_steps * DT, *U[-1])],
                         dtype=[("time", float), ("delta", float), ("thr", float), ("hb", float)])

        def simulate():
            res = fmpy.simulate_fmu(unzipdir, stop_time=n_steps * DT, output_interval=DT, input=table,
                                    output=list(STATES), model_description=md)
            return np.column_stack([res[n] for n in STATES])[1:]

        rows += [("fmu_inside", inside, ref_held[-1:], "c_rollout_held"),
                 ("fmpy_dostep", dostep, ref_held[-1:], "c_rollout_held"),
                 ("fmpy_cosim", cosim, ref, "c_rollout"), ("fmpy_simulate", simulate, None, "c_rollout")]
        results = {}
        for name, fn, expected, baseline in rows:
            got = fn()
            results[name] = {"path": name, "baseline": baseline or name, "repeats": repeats, "n_steps": n_steps,
                             "max_abs_vs_rollout": None if expected is None else float(np.abs(got - expected).max())}
        for name, times in _times({name: fn for name, fn, _, _ in rows}, repeats).items():
            results[name]["ns_per_step"] = statistics.median(times) / n_steps * 1e9
            results[name]["best_ns_per_step"] = min(times) / n_steps * 1e9
        slave.close()
    for row in results.values():
        row["ratio_to_rollout"] = row["ns_per_step"] / results[row["baseline"]]["ns_per_step"]
    return list(results.values())


def format_table(rows: list[dict]) -> str:
    lines = [f"{'path':<15} {'ns/step':>10} {'best':>10} {'x rollout':>10} {'of':<15} {'max |diff|':>11}"]
    for r in rows:
        diff = "-" if r["max_abs_vs_rollout"] is None else f"{r['max_abs_vs_rollout']:.1e}"
        lines.append(f"{r['path']:<15} {r['ns_per_step']:>10.0f} {r['best_ns_per_step']:>10.0f} "
                     f"{r['ratio_to_rollout']:>10.2f} {r['baseline']:<15} {diff:>11}")
    by = {r["path"]: r for r in rows}
    lines.append(f"FMI call overhead per 4 ms step from FMPy: doStep {by['fmpy_dostep']['ratio_to_rollout']:.1f}x, "
                 f"set+doStep+get {by['fmpy_cosim']['ratio_to_rollout']:.1f}x, simulate_fmu "
                 f"{by['fmpy_simulate']['ratio_to_rollout']:.1f}x the compiled rollout; inside the FMU "
                 f"{by['fmu_inside']['ratio_to_rollout']:.2f}x")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=25_000,
                        help="4 ms steps per repeat (default 25000, 100 s: long enough that a shared machine's "
                             "interruptions average out)")
    parser.add_argument("--repeats", type=int, default=9, help="repeats of each path, in turns (default 9; medians)")
    parser.add_argument("--fmu", default=None, help="an FMU of car_step to measure (default: build the seed car's)")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be at least 1")
    rows = measure(args.steps, args.repeats, args.fmu)
    print(json.dumps(rows, indent=1) if args.json else format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
